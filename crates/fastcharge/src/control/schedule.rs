//! An open-loop schedule: a base current and R_out with pulses that start when the SOC first
//! reaches a threshold (the paper's system characterisation, Fig. 2).

use super::{Action, ControlInfo, Controller, Estimate};
use crate::model::ModelError;
use serde::{Deserialize, Serialize};

/// A pulse of current and/or R_out lasting `duration_s` from when SOC ≥ `from_soc`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pulse {
    pub from_soc: f64,
    pub duration_s: f64,
    pub current_a: Option<f64>,
    pub r_out_k_per_w: Option<f64>,
}

#[derive(Clone, Debug)]
pub struct Schedule {
    pub base: Action,
    pub pulses: Vec<Pulse>,
    started: Vec<Option<f64>>,
}

impl Schedule {
    pub fn new(base: Action, pulses: Vec<Pulse>) -> Self {
        let started = vec![None; pulses.len()];
        Self {
            base,
            pulses,
            started,
        }
    }
}

impl Controller for Schedule {
    fn name(&self) -> &str {
        "schedule"
    }

    fn control(&mut self, e: &Estimate, _dt_s: f64) -> Result<(Action, ControlInfo), ModelError> {
        let mut a = self.base;
        for (k, p) in self.pulses.iter().enumerate() {
            if self.started[k].is_none() && e.outputs.soc >= p.from_soc {
                self.started[k] = Some(e.time_s);
            }
            if let Some(t0) = self.started[k] {
                if e.time_s < t0 + p.duration_s {
                    if let Some(i) = p.current_a {
                        a.current_a = i;
                    }
                    if let Some(r) = p.r_out_k_per_w {
                        a.r_out_k_per_w = r;
                    }
                }
            }
        }
        Ok((a, ControlInfo::default()))
    }
}
