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
    /// The CC current is only a bound (an experiment's hold): a CC step the prediction model
    /// cannot take goes to the CV phase. Otherwise it is the user's CC current, and the error
    /// ends the run (the plant would leave the model's range too).
    pub current_is_bound: bool,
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
            current_is_bound: false,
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
            // a bound that drives the prediction out of the model's range (the electrolyte
            // depleted in one interval, as a hold's 10C bound can on a large cell) is past the
            // voltage limit too: the CV phase finds the current that holds it
            match one_step(&mut self.model, &e.x, &u, dt_s) {
                Ok(p) if p.outputs.voltage_v <= self.voltage_v => {
                    return Ok((self.action(u.current_a), ControlInfo::default()));
                }
                Ok(_) => self.cv = true,
                Err(_) if self.current_is_bound => self.cv = true,
                Err(err) => return Err(err),
            }
        }
        // CV: Newton on U(I) = U_lim from the last applied current; a trial current the
        // prediction cannot take is halved back towards the last one it could
        u.current_a = m.last_action.current_a.min(self.current_a);
        let mut good: Option<f64> = None;
        let (mut newton, mut failed_last) = (0, false);
        for _ in 0..24 {
            if newton == 8 {
                break;
            }
            let p = match one_step(&mut self.model, &e.x, &u, dt_s) {
                Ok(p) => p,
                Err(err) => {
                    let back = good.unwrap_or(0.0);
                    if (u.current_a - back).abs() < 1e-6 {
                        return Err(err);
                    }
                    u.current_a = 0.5 * (u.current_a + back);
                    failed_last = true;
                    continue;
                }
            };
            newton += 1;
            failed_last = false;
            good = Some(u.current_a);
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
        if failed_last {
            u.current_a = good.unwrap_or(0.0);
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
