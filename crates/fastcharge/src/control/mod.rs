//! Charging controllers: CCCV, the MIMO parallel PID (paper §III-B) and the nonlinear MPC with
//! a dual-resolution horizon (paper §III-C).
//!
//! A controller sees the plant only through the estimator's [`Estimate`] (state of the
//! controller's own model, outputs, their uncertainty, the measurement) and, where it needs
//! one, its own prediction model (a [`Stepper`] it predicts with from the estimated state). It
//! never reads the plant's state.

pub mod cccv;
pub mod mpc;
pub mod pid;
pub mod power;
pub mod qp;
pub mod schedule;

use crate::error::{in_range, Invalid};
pub use crate::estimate::{Estimate, Measurement};
use crate::integrate::Stepper;
use crate::model::{Inputs, ModelError, OutputGradients, Outputs};
use serde::{Deserialize, Serialize};

/// Which anode potential the controllers keep above `min_anode_potential_v`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AnodePotentialAt {
    /// The x-averaged φ⁻ of the single particle (paper eq. 1, the paper's constraint).
    #[default]
    XAverage,
    /// φ⁻ at the separator interface, where it is lowest (the SPMe's potential profile):
    /// stricter, the plating onset's worst case.
    Separator,
}

/// Operating limits (paper §IV): SI units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Upper terminal voltage U_lim in V (4.2 V).
    pub max_voltage_v: f64,
    /// Lower anode potential φ⁻_lim in V vs Li/Li⁺ (45 mV, Wassiliadis 2023).
    pub min_anode_potential_v: f64,
    /// Where along the anode that limit holds (default the x-average, as the paper).
    #[serde(default)]
    pub anode_potential_at: AnodePotentialAt,
    /// Upper core temperature T_c,lim in K (45 °C).
    pub max_core_temperature_k: f64,
    /// Current range in A (0 … 15 A = 6C).
    pub min_current_a: f64,
    pub max_current_a: f64,
    /// Outer thermal resistance range in K/W (4.2 forced … 14 natural convection).
    pub min_r_out_k_per_w: f64,
    pub max_r_out_k_per_w: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_voltage_v: 4.2,
            min_anode_potential_v: 0.045,
            anode_potential_at: AnodePotentialAt::XAverage,
            max_core_temperature_k: 273.15 + 45.0,
            min_current_a: 0.0,
            max_current_a: 15.0,
            min_r_out_k_per_w: 4.2,
            max_r_out_k_per_w: 14.0,
        }
    }
}

impl Limits {
    /// The constrained anode potential of `y`, V.
    pub fn anode_potential(&self, y: &Outputs) -> f64 {
        match self.anode_potential_at {
            AnodePotentialAt::XAverage => y.anode_potential_v,
            AnodePotentialAt::Separator => y.anode_potential_separator_v,
        }
    }

    /// The constrained anode potential's gradient in x and its direct slope in I at (x, pt)
    /// (the x-averaged one taken from `g`, the separator's computed here).
    pub fn anode_potential_gradient<'a>(
        &self,
        model: &crate::Model,
        x: &[f64],
        pt: &crate::model::Point,
        g: &'a OutputGradients,
    ) -> (std::borrow::Cow<'a, [f64]>, f64) {
        match self.anode_potential_at {
            AnodePotentialAt::XAverage => (
                std::borrow::Cow::Borrowed(g.anode_potential.as_slice()),
                g.anode_potential_d_current,
            ),
            AnodePotentialAt::Separator => {
                let (v, d) = model.separator_potential_gradient(x, pt);
                (std::borrow::Cow::Owned(v), d)
            }
        }
    }

    /// Checks the limits; the error names the field, value and allowed range.
    pub fn validate(&self) -> Result<(), Invalid> {
        let chk = |f: &str, v: f64, lo: f64, hi: f64| in_range(&format!("limits.{f}"), v, lo, hi);
        chk("max_voltage_v", self.max_voltage_v, 2.0, 5.0)?;
        chk(
            "min_anode_potential_v",
            self.min_anode_potential_v,
            -0.1,
            0.5,
        )?;
        chk(
            "max_core_temperature_k",
            self.max_core_temperature_k,
            250.0,
            400.0,
        )?;
        chk("min_current_a", self.min_current_a, 0.0, 1e3)?;
        chk("max_current_a", self.max_current_a, self.min_current_a, 1e3)?;
        chk("min_r_out_k_per_w", self.min_r_out_k_per_w, 1e-3, 1e4)?;
        chk(
            "max_r_out_k_per_w",
            self.max_r_out_k_per_w,
            self.min_r_out_k_per_w,
            1e4,
        )?;
        Ok(())
    }
}

/// What a controller applies for the next interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Action {
    pub current_a: f64,
    pub r_out_k_per_w: f64,
}

impl Action {
    /// The model inputs this action applies at ambient temperature `ambient_k` (K).
    pub fn inputs(&self, ambient_k: f64) -> Inputs {
        Inputs {
            current_a: self.current_a,
            r_out_k_per_w: self.r_out_k_per_w,
            ambient_k,
        }
    }
}

/// Per-call diagnostics.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct ControlInfo {
    /// QP solves (MPC) in this call.
    pub qp_solves: usize,
    /// An output constraint needed its slack (MPC) in this call.
    pub softened: bool,
    /// Largest constraint slack used (scaled: 10 mV for U and φ⁻, 1 K for T_c).
    pub max_slack: f64,
    /// The optimiser failed and the safe fallback action was applied.
    pub fallback: bool,
    /// The MPC applied its warm start although its line search accepted no step at the first
    /// iteration (the plan was not improved or checked by a QP step).
    pub unchecked_warm_start: bool,
}

/// A charging controller.
pub trait Controller: Send {
    fn name(&self) -> &str;
    /// The action for the interval [t, t + dt] given the estimate at t (its state, outputs and
    /// their uncertainty, and the measurement it was made from).
    fn control(&mut self, e: &Estimate, dt_s: f64) -> Result<(Action, ControlInfo), ModelError>;
}

/// A one-step prediction with the sensitivities of U and φ⁻ to the current.
#[derive(Clone, Copy, Debug)]
pub struct OneStep {
    pub outputs: Outputs,
    /// dU/dI and dφ⁻/dI at the end of the step, V/A.
    pub voltage_d_current: f64,
    pub anode_potential_d_current: f64,
}

/// Predicts the outputs at the end of the next interval from state `x` under `u`, with their
/// derivatives with respect to the current (exact, through the discrete map).
pub fn one_step(
    model_: &mut Stepper,
    x: &[f64],
    u: &Inputs,
    dt_s: f64,
) -> Result<OneStep, ModelError> {
    let model = &model_.model;
    let n = model.n_states();
    let mut x = x.to_vec();
    let mut s = vec![0.0; n * 2];
    model_
        .map
        .step_tangents(model, &mut x, u, dt_s, &mut s, 2, Some([0, 1]))?;
    let pt = model.point(&x, u);
    model.check(&pt)?;
    let y = model.outputs(&x, &pt);
    let g = model.output_gradients(&x, &pt);
    let dot = |w: &[f64]| (0..n).map(|i| w[i] * s[i * 2]).sum::<f64>();
    Ok(OneStep {
        outputs: y,
        voltage_d_current: dot(&g.voltage) + g.voltage_d_current,
        anode_potential_d_current: dot(&g.anode_potential) + g.anode_potential_d_current,
    })
}
