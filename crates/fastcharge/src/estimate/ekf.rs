//! Extended Kalman filter on the SPMe (issue 10): the state of the controller's own model,
//! predicted with the discrete map the MPC predicts with and corrected by the voltage and
//! surface-temperature readings.
//!
//! Prediction over an interval Δt under the measured current I_m and the commanded R_out
//! (Simon, *Optimal State Estimation*, 2006, eq. 13.47):
//!
//!   x̂⁻ = h(x̂, u),   P⁻ = F P Fᵀ + σ_I² b bᵀ + diag((q s_i)² Δt),
//!
//! with F = ∂h/∂x and b = ∂h/∂I the exact Jacobians of the TR-BDF2 map
//! ([`crate::integrate::TrBdf2::step_with_jacobians`]), σ_I the current's uncertainty (sensor
//! noise and offset enter the model through its input) and q a small process noise per state
//! relative to its scale s_i (the model's own error). Correction with y = [U, T_s] (eq. 13.48):
//!
//!   S = H P⁻ Hᵀ + R,   K = P⁻ Hᵀ S⁻¹,   x̂ = x̂⁻ + K (y_m − g(x̂⁻)),   P = P⁻ − K S Kᵀ,
//!
//! H = [∂U/∂x; e_Ts] from the model's exact output gradients, R from the sensors' datasheet
//! (σ² plus the quantisation's q²/12) plus a model-error floor. The corrected state is
//! projected onto the model's range ([`crate::Model::clamp_state`]).
//!
//! The initial covariance is built along the directions an initial error actually takes: a
//! SOC error moves both particles' uniform concentrations together (∂x₀/∂SOC), a temperature
//! error moves core and surface together (∂x₀/∂T), plus a small independent part per state.
//!
//! Dense n × n algebra (n = 67 on the converged grid) with nalgebra.

use super::{Estimate, Estimator, InitialGuess, Measurement, OutputStd};
use crate::error::{in_range, Invalid};
use crate::integrate::Stepper;
use crate::model::{Inputs, ModelError};
use crate::sensors::{Channel, SensorSpec};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// EKF tuning: what the filter assumes about its errors (SI units).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EkfSettings {
    /// 1σ of the initial SOC guess, fraction (0.1: a 10 % error is one σ).
    pub initial_soc_std: f64,
    /// 1σ of the initial temperature guess, K.
    pub initial_temperature_std_k: f64,
    /// 1σ of the current that drives the prediction, A: the current sensor's noise and offset
    /// (0.05 A: 2.5 × a 20 mA offset).
    pub current_std_a: f64,
    /// Process noise per √s as a fraction of each state's scale (the model's own error).
    pub state_noise_per_sqrt_s: f64,
    /// Model-error floor added to the voltage sensor's noise, V.
    pub voltage_model_std_v: f64,
    /// Model-error floor added to the surface-temperature sensor's noise, K.
    pub temperature_model_std_k: f64,
}

impl Default for EkfSettings {
    fn default() -> Self {
        Self {
            initial_soc_std: 0.1,
            initial_temperature_std_k: 3.0,
            current_std_a: 0.05,
            state_noise_per_sqrt_s: 1e-5,
            voltage_model_std_v: 1e-3,
            temperature_model_std_k: 0.05,
        }
    }
}

impl EkfSettings {
    pub fn validate(&self) -> Result<(), Invalid> {
        let chk = |f: &str, v: f64, lo: f64, hi: f64| in_range(&format!("ekf.{f}"), v, lo, hi);
        chk("initial_soc_std", self.initial_soc_std, 1e-6, 1.0)?;
        chk(
            "initial_temperature_std_k",
            self.initial_temperature_std_k,
            1e-6,
            50.0,
        )?;
        chk("current_std_a", self.current_std_a, 0.0, 50.0)?;
        chk(
            "state_noise_per_sqrt_s",
            self.state_noise_per_sqrt_s,
            0.0,
            1.0,
        )?;
        chk("voltage_model_std_v", self.voltage_model_std_v, 0.0, 1.0)?;
        chk(
            "temperature_model_std_k",
            self.temperature_model_std_k,
            0.0,
            50.0,
        )?;
        Ok(())
    }
}

/// The filter.
#[derive(Clone, Debug)]
pub struct Ekf {
    settings: EkfSettings,
    stepper: Stepper,
    x: Vec<f64>,
    p: DMatrix<f64>,
    /// Measurement variances of U (V²) and T_s (K²).
    r: [f64; 2],
    /// ∂SOC/∂x (SOC is linear in the negative particle's concentrations).
    soc_weights: DVector<f64>,
    scale: Vec<f64>,
    tmp: DMatrix<f64>,
    last_sample_s: Option<f64>,
    estimate: Option<Estimate>,
    corrections: usize,
}

/// Variance of a channel's reading error: noise, quantisation (uniform: q²/12), and a floor.
fn channel_variance(c: &Channel, floor: f64) -> f64 {
    c.sigma * c.sigma + c.quantum * c.quantum / 12.0 + floor * floor
}

impl Ekf {
    /// The filter on `stepper`'s model from the initial guess `guess`, reading `sensors`.
    pub fn new(
        settings: EkfSettings,
        stepper: Stepper,
        guess: InitialGuess,
        sensors: &SensorSpec,
    ) -> Result<Self, Invalid> {
        settings.validate()?;
        sensors.validate()?;
        guess.validate()?;
        let model = &stepper.model;
        let n = model.n_states();
        let x = model.initial_state(guess.soc, guess.temperature_k)?;
        // directions of an initial SOC and temperature error (central differences of the
        // initial state: exact, the initial state is linear in both)
        let h = 1e-3;
        let (lo, hi) = ((guess.soc - h).max(0.0), (guess.soc + h).min(1.0));
        let (xl, xh) = (
            model.initial_state(lo, guess.temperature_k)?,
            model.initial_state(hi, guess.temperature_k)?,
        );
        let d_soc = DVector::from_iterator(n, (0..n).map(|i| (xh[i] - xl[i]) / (hi - lo)));
        let mut d_t = DVector::zeros(n);
        d_t[model.core_index()] = 1.0;
        d_t[model.surface_index()] = 1.0;
        let scale = model.state_scale();
        let mut p = d_soc.clone() * d_soc.transpose() * settings.initial_soc_std.powi(2)
            + &d_t * d_t.transpose() * settings.initial_temperature_std_k.powi(2);
        for i in 0..n {
            // an independent 0.1 % of each state's scale: room for the shape of the profiles
            p[(i, i)] += (1e-3 * scale[i]).powi(2);
        }
        // SOC is linear in x: its weights from one difference per negative-particle state
        let u0 = Inputs {
            current_a: 0.0,
            r_out_k_per_w: 10.0,
            ambient_k: guess.temperature_k,
        };
        let soc_of = |x: &[f64]| model.outputs(x, &model.point(x, &u0)).soc;
        let s0 = soc_of(&x);
        let mut soc_weights = DVector::zeros(n);
        let mut xp = x.clone();
        for i in model.layout().particles[0].clone() {
            let dx = 1e-3 * scale[i];
            xp[i] += dx;
            soc_weights[i] = (soc_of(&xp) - s0) / dx;
            xp[i] = x[i];
        }
        let r = [
            channel_variance(&sensors.voltage, settings.voltage_model_std_v),
            channel_variance(
                &sensors.surface_temperature,
                settings.temperature_model_std_k,
            ),
        ];
        Ok(Self {
            settings,
            stepper,
            x,
            p,
            r,
            soc_weights,
            scale,
            tmp: DMatrix::zeros(n, n),
            last_sample_s: None,
            estimate: None,
            corrections: 0,
        })
    }

    /// Corrections made so far (one per new sample).
    pub fn corrections(&self) -> usize {
        self.corrections
    }

    /// x̂⁻ = h(x̂, u), P⁻ = F P Fᵀ + Q over `dt_s`.
    fn predict(&mut self, u: &Inputs, dt_s: f64) -> Result<(), ModelError> {
        crate::integrate::check_inputs(&self.stepper.model, u)?;
        let n = self.x.len();
        let j = self
            .stepper
            .map
            .step_with_jacobians(&self.stepper.model, &mut self.x, u, dt_s)?;
        // F from its row-major form; Fᵀ is the same numbers read column-major
        let f = DMatrix::from_row_slice(n, n, &j.dx_dx);
        let ft = DMatrix::from_column_slice(n, n, &j.dx_dx);
        self.tmp.gemm(1.0, &f, &self.p, 0.0);
        self.p.gemm(1.0, &self.tmp, &ft, 0.0);
        let b = DVector::from_column_slice(&j.dx_du[0]);
        self.p.ger(self.settings.current_std_a.powi(2), &b, &b, 1.0);
        let q = self.settings.state_noise_per_sqrt_s.powi(2) * dt_s;
        for (i, s) in self.scale.iter().enumerate() {
            self.p[(i, i)] += q * s * s;
        }
        Ok(())
    }

    /// P ← (P + Pᵀ)/2: round-off in F P Fᵀ and the correction leaves P slightly asymmetric.
    fn symmetrise(&mut self) {
        let n = self.x.len();
        let p = self.p.as_mut_slice();
        for c in 0..n {
            for r in c + 1..n {
                let v = 0.5 * (p[c * n + r] + p[r * n + c]);
                p[c * n + r] = v;
                p[r * n + c] = v;
            }
        }
    }

    /// The correction with the voltage and surface-temperature readings of `m`.
    fn correct(&mut self, m: &Measurement, u: &Inputs) -> Result<(), ModelError> {
        let model = &self.stepper.model;
        let pt = model.point(&self.x, u);
        model.check(&pt)?;
        let y = model.outputs(&self.x, &pt);
        let g = model.output_gradients(&self.x, &pt);
        let h_u = DVector::from_column_slice(&g.voltage);
        let is = model.surface_index();
        // P Hᵀ = [P h_U, P e_Ts]
        let c1 = &self.p * &h_u;
        let c2 = self.p.column(is).clone_owned();
        let s11 = h_u.dot(&c1) + self.r[0];
        let s12 = c1[is];
        let s22 = self.p[(is, is)] + self.r[1];
        let det = s11 * s22 - s12 * s12;
        if !(det.is_finite() && det > 0.0) {
            return Err(ModelError::Solver(format!(
                "EKF innovation covariance is not positive definite (det {det:e})"
            )));
        }
        // S⁻¹ = [s22 −s12; −s12 s11] / det
        let (i11, i12, i22) = (s22 / det, -s12 / det, s11 / det);
        let nu = [
            m.voltage_v - y.voltage_v,
            m.surface_temperature_k - y.surface_temperature_k,
        ];
        let k1 = &c1 * i11 + &c2 * i12;
        let k2 = &c1 * i12 + &c2 * i22;
        for (i, x) in self.x.iter_mut().enumerate() {
            *x += k1[i] * nu[0] + k2[i] * nu[1];
        }
        // P −= K S Kᵀ = [c1 c2] S⁻¹ [c1 c2]ᵀ = k1 c1ᵀ + k2 c2ᵀ
        self.p.ger(-1.0, &k1, &c1, 1.0);
        self.p.ger(-1.0, &k2, &c2, 1.0);
        self.stepper.model.clamp_state(&mut self.x);
        Ok(())
    }

    /// 1σ of the outputs at the current estimate (gᵀ P g for each).
    fn output_std(&self, u: &Inputs) -> OutputStd {
        let model = &self.stepper.model;
        let pt = model.point(&self.x, u);
        let g = model.output_gradients(&self.x, &pt);
        let (gs, _) = model.separator_potential_gradient(&self.x, &pt);
        let quad = |w: &DVector<f64>| w.dot(&(&self.p * w)).max(0.0).sqrt();
        let v = |w: &[f64]| DVector::from_column_slice(w);
        let ic = model.core_index();
        OutputStd {
            voltage_v: quad(&v(&g.voltage)),
            anode_potential_v: quad(&v(&g.anode_potential)),
            anode_potential_separator_v: quad(&v(&gs)),
            core_temperature_k: self.p[(ic, ic)].max(0.0).sqrt(),
            soc: quad(&self.soc_weights),
        }
    }
}

impl Estimator for Ekf {
    fn name(&self) -> &str {
        "EKF"
    }

    fn update(&mut self, m: &Measurement) -> Result<&Estimate, ModelError> {
        let (t0, ambient) = match &self.estimate {
            Some(e) => (e.time_s, e.measurement.ambient_k),
            None => (m.time_s, m.ambient_k),
        };
        let u = m.past_inputs(ambient);
        let dt = m.time_s - t0;
        if dt > 1e-9 {
            self.predict(&u, dt)?;
        }
        // a held sample corrects once
        if self.last_sample_s.is_none_or(|t| m.sampled_at_s > t + 1e-9) {
            self.correct(m, &u)?;
            self.last_sample_s = Some(m.sampled_at_s);
            self.corrections += 1;
        }
        self.symmetrise();
        let outputs = self.stepper.checked_outputs(&self.x, &u)?;
        let std = self.output_std(&u);
        let e = self.estimate.get_or_insert_with(|| Estimate {
            time_s: m.time_s,
            x: Vec::new(),
            outputs,
            std,
            measurement: *m,
        });
        e.time_s = m.time_s;
        e.x.clone_from(&self.x);
        e.outputs = outputs;
        e.std = std;
        e.measurement = *m;
        Ok(e)
    }

    fn covariance(&self) -> Option<&[f64]> {
        // symmetric: column-major storage is its row-major form
        Some(self.p.as_slice())
    }
}
