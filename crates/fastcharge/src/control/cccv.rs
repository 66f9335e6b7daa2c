//! Constant current, then constant voltage: the current that holds U_lim, found by Newton on
//! the controller's own one-step prediction (exact dU/dI from the discrete map).

use super::{one_step, Action, ControlInfo, Controller, Estimate};
use crate::error::{in_range, Invalid};
use crate::integrate::Stepper;
use crate::model::{Inputs, ModelError};

#[derive(Clone, Debug)]
pub struct Cccv {
    name: String,
    /// CC current in A.
    pub current_a: f64,
    /// CV voltage in V.
    pub voltage_v: f64,
    /// Fixed outer thermal resistance in K/W.
    pub r_out_k_per_w: f64,
    /// The prediction model (its state comes from the estimate).
    model: Stepper,
    /// In the CV phase.
    pub cv: bool,
}

impl Cccv {
    pub fn new(
        current_a: f64,
        voltage_v: f64,
        r_out_k_per_w: f64,
        model: Stepper,
    ) -> Result<Self, Invalid> {
        in_range(
            "cccv.current_a",
            current_a,
            0.0,
            crate::integrate::MAX_CURRENT_A,
        )?;
        in_range("cccv.voltage_v", voltage_v, 2.0, 5.0)?;
        in_range("cccv.r_out_k_per_w", r_out_k_per_w, 1e-3, 1e4)?;
        Ok(Self {
            name: format!("CCCV {current_a:.0} A"),
            current_a,
            voltage_v,
            r_out_k_per_w,
            model,
            cv: false,
        })
    }
}

impl Controller for Cccv {
    fn name(&self) -> &str {
        &self.name
    }

    fn control(&mut self, e: &Estimate, dt_s: f64) -> Result<(Action, ControlInfo), ModelError> {
        let m = &e.measurement;
        let mut u = Inputs {
            current_a: self.current_a,
            r_out_k_per_w: self.r_out_k_per_w,
            ambient_k: m.ambient_k,
        };
        if !self.cv {
            let p = one_step(&mut self.model, &e.x, &u, dt_s)?;
            if p.outputs.voltage_v <= self.voltage_v {
                return Ok((self.action(u.current_a), ControlInfo::default()));
            }
            self.cv = true;
        }
        // CV: Newton on U(I) = U_lim from the last applied current
        u.current_a = m.last_action.current_a.min(self.current_a);
        for _ in 0..8 {
            let p = one_step(&mut self.model, &e.x, &u, dt_s)?;
            let f = p.outputs.voltage_v - self.voltage_v;
            if f.abs() < 1e-7 || p.voltage_d_current <= 0.0 {
                break;
            }
            let next = (u.current_a - f / p.voltage_d_current).clamp(0.0, self.current_a);
            let done = (next - u.current_a).abs() < 1e-6;
            u.current_a = next;
            if done {
                break;
            }
        }
        Ok((self.action(u.current_a), ControlInfo::default()))
    }
}

impl Cccv {
    fn action(&self, current_a: f64) -> Action {
        Action {
            current_a,
            r_out_k_per_w: self.r_out_k_per_w,
        }
    }
}
