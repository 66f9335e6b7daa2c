//! Constant power: the current whose end-of-interval power I·U(I) is the set power, by
//! Newton on the controller's own one-step prediction (g(I) = I U(I) − P, g' = U + I dU/dI,
//! dU/dI exact from the discrete map), as the CV hold of [`super::cccv`] finds its current.

use super::{one_step, Action, ControlInfo, Controller, Estimate};
use crate::error::{in_range, Invalid};
use crate::integrate::Stepper;
use crate::model::{Inputs, ModelError};

#[derive(Clone, Debug)]
pub struct ConstantPower {
    name: String,
    /// Power at the terminals, W (> 0 charges).
    pub power_w: f64,
    pub r_out_k_per_w: f64,
    model: Stepper,
}

impl ConstantPower {
    pub fn new(power_w: f64, r_out_k_per_w: f64, model: Stepper) -> Result<Self, Invalid> {
        in_range("power_w", power_w, -1e4, 1e4)?;
        in_range("r_out_k_per_w", r_out_k_per_w, 1e-3, 1e4)?;
        Ok(Self {
            name: format!("constant power {power_w} W"),
            power_w,
            r_out_k_per_w,
            model,
        })
    }
}

impl Controller for ConstantPower {
    fn name(&self) -> &str {
        &self.name
    }

    fn control(&mut self, e: &Estimate, dt_s: f64) -> Result<(Action, ControlInfo), ModelError> {
        let m = &e.measurement;
        let mut u = Inputs {
            current_a: self.power_w / e.outputs.voltage_v.max(0.5),
            r_out_k_per_w: self.r_out_k_per_w,
            ambient_k: m.ambient_k,
        };
        for _ in 0..8 {
            let p = one_step(&mut self.model, &e.x, &u, dt_s)?;
            let g = u.current_a * p.outputs.voltage_v - self.power_w;
            let dg = p.outputs.voltage_v + u.current_a * p.voltage_d_current;
            if g.abs() < 1e-9 * self.power_w.abs().max(1.0) || dg <= 0.0 {
                break;
            }
            let next = u.current_a - g / dg;
            let done = (next - u.current_a).abs() < 1e-7;
            u.current_a = next;
            if done {
                break;
            }
        }
        Ok((
            Action {
                current_a: u.current_a,
                r_out_k_per_w: self.r_out_k_per_w,
            },
            ControlInfo::default(),
        ))
    }
}
