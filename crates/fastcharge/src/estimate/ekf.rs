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
//!   s = hᵀ P⁻ h + r,   k = P⁻ h / s,   x̂ = x̂⁻ + k (y_m − g(x̂⁻)),
//!   P = P⁻ − k cᵀ − c kᵀ + s k kᵀ   (c = P⁻ h; = P⁻ − c cᵀ/s for the optimal k),
//!
//! one scalar channel after the other (T_s, then U re-linearised at the corrected state; with
//! independent sensor errors and no frozen rows this is the joint update), h = e_Ts and ∂U/∂x
//! from the model's exact
//! output gradients, r from the sensors' datasheet (σ² plus the quantisation's q²/12) plus a
//! model-error floor. The voltage's gain on the two temperatures is held at zero (see
//! [`Ekf::correct`]); the covariance update above stays exact for that gain. The corrected
//! state is projected onto the model's range ([`crate::Model::clamp_state`]).
//!
//! **Uncertain parameters.** The filter may carry parameters of the cell as factor states θ_k
//! on the model's values ([`Factor`]: R_in, the heat capacities, D_s, k, R_f), with prior 1σ
//! from the expected cell-to-model spread; their columns of F are exact tangents of the map
//! forced by ∂f/∂θ (central differences of the right-hand side). A parameter is either *considered* (Schmidt–Kalman: its gain row
//! is zero, so it is never corrected, but its uncertainty widens the covariance of every
//! output it moves — the core temperature, which no sensor reads, above all — and so the
//! MPC's back-off), or *identified* (corrected like a state; the estimate passes it to the
//! controller). With T_s the only thermal reading, R_in and C_c trade against each other:
//! identifying R_in alone mistakes a lighter core for a higher resistance (measured in the
//! Monte Carlo, docs/architecture.md). Identifying the three jointly ([`Identify::Thermal`])
//! works where R_out moves (with R_out fixed, T_s's response to the heat fixes only
//! C_c + C_s + C_c R_in/R_out and C_c C_s R_in) and the electrochemistry is the model's
//! (`tests/estimation.rs`); with the electrochemical factors off too the heat the model has
//! wrong biases them unless the heat's factor ([`Factor::Heat`]) is identified with them, and
//! while R_out is pinned the filter can be overconfident (the README's Monte Carlo, which
//! identifies the four; [`EkfSettings`]'s default considers).
//!
//! **Analysed parameters** (consider-covariance analysis, [`EkfSettings::analysed`]). A
//! parameter the filter does not carry still makes an error, e = e₀ + S δθ with δθ the cell's
//! factor minus 1; the filter tracks S = ∂e/∂δθ beside P, S⁻ = F S − ∂h/∂θ over a step and
//! S⁺ = (I − k h) S⁻ + k ∂y/∂θ at a scalar update with its own gain k (so the estimate is the
//! same to the bit), and adds Σ σ_θ² (g S − ∂y/∂θ)² to each output's variance. Why: the MPC
//! backs off by the σ, and a plant whose film, kinetics or diffusivity differ moves φ⁻ by more
//! than P alone knows (at 0 °C by 10–17 mV near the graphite's stage change at 40 % SOC, where
//! φ⁻ falls fastest), while carrying them as considered states changes the gain and spoils the
//! SOC (the README's Monte Carlo).
//!
//! The initial covariance is built along the directions an initial error actually takes: a
//! SOC error moves both particles' uniform concentrations together (∂x₀/∂SOC), a temperature
//! error moves core and surface together (∂x₀/∂T), plus a small independent part per state.
//!
//! Dense algebra (n = 67 on the converged grid, plus the parameters) with nalgebra.

use super::{Estimate, Estimator, InitialGuess, Measurement, OutputStd};
use crate::error::{in_range, Invalid};
use crate::integrate::{FactorForcing, ParameterForcing, Stepper};
use crate::model::{Factor, Inputs, ModelError};
use crate::sensors::{Channel, SensorSpec};
use nalgebra::{DMatrix, DMatrixView, DVector};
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
    /// 1σ of each parameter's relative error (0: not carried), fraction.
    pub parameter_std: ParameterStd,
    /// Carried parameters the surface temperature corrects as states (identified) instead of
    /// only considering their uncertainty (each needs its `parameter_std` > 0).
    pub identify: Identify,
    /// 1σ of parameters the filter does not carry but whose effect on its error it tracks
    /// (consider-covariance analysis, 0: not tracked): the gain stays the filter's own, so the
    /// estimate is what it would be without them, and the outputs' σ — the MPC's back-off —
    /// include what their spread does to the estimate (see [`Ekf`]). A parameter is carried or
    /// analysed, not both.
    #[serde(default)]
    pub analysed: ParameterStd,
}

/// Which carried thermal parameters the filter identifies.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Identify {
    /// None: every carried parameter is considered.
    #[default]
    None,
    /// R_in alone (reads a lighter core as a higher resistance when C_c is off too).
    RIn,
    /// R_in, C_c and C_s jointly, and the heat's factor where it is carried: with R_out
    /// known, T_s's response to the heat fixes its gain (the heat), C_c + C_s + C_c R_in/R_out
    /// and C_c C_s R_in; a change of R_out separates the second (`model/thermal.rs`).
    Thermal,
    /// The thermal set, and the film resistance R_f from the voltage: a step of the current
    /// moves U by I ΔR at once, where the SOC cannot move, so the voltage tells a resistance
    /// error from a SOC error at the charge's steps. The anode's film drop is all of R_f in
    /// the cell's (the positive has none in the VTC5A set), so φ⁻ follows what is identified.
    ThermalFilm,
}

impl Identify {
    /// Parses `none`, `r_in`, `thermal`.
    pub fn parse(s: &str) -> Result<Self, Invalid> {
        match s.trim() {
            "none" => Ok(Self::None),
            "r_in" | "r-in" => Ok(Self::RIn),
            "thermal" => Ok(Self::Thermal),
            "thermal+film" | "thermal,film" => Ok(Self::ThermalFilm),
            v => Err(Invalid::new(
                "ekf.identify",
                format!("{v:?}"),
                "none, r_in, thermal or thermal+film",
            )),
        }
    }

    /// Its name in settings and errors.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::RIn => "r_in",
            Self::Thermal => "thermal",
            Self::ThermalFilm => "thermal+film",
        }
    }

    /// Whether `f` is identified.
    pub fn includes(self, f: Factor) -> bool {
        match self {
            Self::None => false,
            Self::RIn => f == Factor::RIn,
            Self::Thermal => is_thermal(f),
            Self::ThermalFilm => is_thermal(f) || f == Factor::FilmResistance,
        }
    }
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
            parameter_std: ParameterStd::default(),
            identify: Identify::None,
            analysed: ParameterStd::default(),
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
        for (f, sd) in self.parameter_std.carried() {
            chk(&format!("parameter_std.{}", f.name()), sd, 0.0, 2.0)?;
            // the heat's factor is identified where it is carried, not required
            if self.identify.includes(f) && f != Factor::Heat && sd <= 0.0 {
                return Err(Invalid::new(
                    "ekf.identify",
                    format!(
                        "{} with parameter_std.{} = 0",
                        self.identify.name(),
                        f.name()
                    ),
                    format!(
                        "parameter_std.{} > 0 (the prior of the value it identifies)",
                        f.name()
                    ),
                ));
            }
        }
        let carried = self.parameter_std.carried();
        for (k, (f, sd)) in self.analysed.carried().into_iter().enumerate() {
            chk(&format!("analysed.{}", f.name()), sd, 0.0, 2.0)?;
            if sd > 0.0 && carried[k].1 > 0.0 {
                return Err(Invalid::new(
                    format!("ekf.analysed.{}", f.name()),
                    format!(
                        "{} beside parameter_std.{} = {}",
                        sd,
                        f.name(),
                        carried[k].1
                    ),
                    "0 for a parameter the filter carries (carried or analysed, not both)",
                ));
            }
        }
        Ok(())
    }
}

/// 1σ of the relative error of each parameter the filter may carry (0: not carried).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ParameterStd {
    pub r_in: f64,
    pub core_heat_capacity: f64,
    pub surface_heat_capacity: f64,
    pub solid_diffusivity: f64,
    pub rate_constant: f64,
    pub film_resistance: f64,
    /// The model's heat (its error: not a parameter of the cell, [`Factor::Heat`]).
    pub heat: f64,
}

impl ParameterStd {
    /// Every parameter the filter can carry with its σ (carried or not).
    pub fn carried(&self) -> [(Factor, f64); 7] {
        [
            (Factor::RIn, self.r_in),
            (Factor::CoreHeatCapacity, self.core_heat_capacity),
            (Factor::SurfaceHeatCapacity, self.surface_heat_capacity),
            (Factor::SolidDiffusivity, self.solid_diffusivity),
            (Factor::RateConstant, self.rate_constant),
            (Factor::FilmResistance, self.film_resistance),
            (Factor::Heat, self.heat),
        ]
    }

    /// Only the thermal parameters (R_in, C_c, C_s, the heat) of these.
    pub fn thermal(self) -> Self {
        Self {
            solid_diffusivity: 0.0,
            rate_constant: 0.0,
            film_resistance: 0.0,
            ..self
        }
    }

    /// The σ of a uniform spread of ± these half-widths (w/√3), for the parameters the
    /// mismatch draws (the heat's is not drawn: 0).
    pub fn of_uniform(r: &crate::mismatch::MismatchRanges) -> Self {
        let s = |w: f64| w / 3f64.sqrt();
        Self {
            r_in: s(r.r_in),
            core_heat_capacity: s(r.core_heat_capacity),
            surface_heat_capacity: s(r.surface_heat_capacity),
            solid_diffusivity: s(r.solid_diffusivity),
            rate_constant: s(r.rate_constant),
            film_resistance: s(r.film_resistance),
            heat: 0.0,
        }
    }
}

/// A parameter the filter carries: which, its factor estimate, and whether it is corrected.
#[derive(Clone, Copy, Debug)]
struct Carried {
    factor: Factor,
    value: f64,
    identified: bool,
}

/// The filter.
#[derive(Clone, Debug)]
pub struct Ekf {
    settings: EkfSettings,
    stepper: Stepper,
    x: Vec<f64>,
    /// The carried parameters: states n.. of the filter.
    params: Vec<Carried>,
    /// Covariance of [x, θ] ((n + m) square for m carried parameters).
    p: DMatrix<f64>,
    /// Measurement variances of U (V²) and T_s (K²).
    r: [f64; 2],
    /// ∂SOC/∂x (SOC is linear in the negative particle's concentrations).
    soc_weights: DVector<f64>,
    scale: Vec<f64>,
    /// F P of the prediction (na × na).
    tmp: DMatrix<f64>,
    /// F = ∂[x⁺, θ]/∂[x, θ], row-major na × na (the map's rows, then the parameters' identity).
    f_rows: Vec<f64>,
    /// ∂f/∂θ of the carried parameters, for their columns of F, then of the analysed ones.
    forcing: FactorForcing,
    /// The analysed parameters and their σ.
    analysed: Vec<(Factor, f64)>,
    /// S = ∂e/∂δθ_a, (n + m) × a: the estimation error's sensitivity to each analysed
    /// parameter's error δθ = θ_cell − 1 (the error is e₀ + S δθ).
    sens: DMatrix<f64>,
    /// F S of the prediction, (n + m) × a.
    sens_next: DMatrix<f64>,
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
        let params: Vec<Carried> = settings
            .parameter_std
            .carried()
            .into_iter()
            .filter(|(_, s)| *s > 0.0)
            .map(|(factor, _)| Carried {
                factor,
                value: 1.0,
                identified: settings.identify.includes(factor),
            })
            .collect();
        let na = n + params.len();
        let mut p = DMatrix::zeros(na, na);
        let px = d_soc.clone() * d_soc.transpose() * settings.initial_soc_std.powi(2)
            + &d_t * d_t.transpose() * settings.initial_temperature_std_k.powi(2);
        p.view_mut((0, 0), (n, n)).copy_from(&px);
        for i in 0..n {
            // an independent 0.1 % of each state's scale: room for the shape of the profiles
            p[(i, i)] += (1e-3 * scale[i]).powi(2);
        }
        let stds = settings.parameter_std.carried();
        for (k, c) in params.iter().enumerate() {
            let sd = stds
                .iter()
                .find(|(f, _)| *f == c.factor)
                .map_or(0.0, |x| x.1);
            p[(n + k, n + k)] = sd * sd;
        }
        // SOC is linear in x: its weights from one difference per negative-particle state
        let u0 = Inputs {
            current_a: 0.0,
            r_out_k_per_w: 10.0,
            ambient_k: guess.temperature_k,
        };
        let soc_of = |x: &[f64]| model.outputs(x, &model.point(x, &u0)).soc;
        let s0 = soc_of(&x);
        let mut soc_weights = DVector::zeros(na);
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
        let analysed: Vec<(Factor, f64)> = settings
            .analysed
            .carried()
            .into_iter()
            .filter(|(_, s)| *s > 0.0)
            .collect();
        let forcing = FactorForcing::new(
            &stepper.model,
            params
                .iter()
                .map(|c| (c.factor, c.value))
                .chain(analysed.iter().map(|&(f, _)| (f, 1.0)))
                .collect(),
        );
        Ok(Self {
            settings,
            stepper,
            x,
            params,
            p,
            r,
            soc_weights,
            scale,
            tmp: DMatrix::zeros(na, na),
            f_rows: vec![0.0; na * na],
            forcing,
            sens: DMatrix::zeros(na, analysed.len()),
            sens_next: DMatrix::zeros(na, analysed.len()),
            analysed,
            last_sample_s: None,
            estimate: None,
            corrections: 0,
        })
    }

    /// Corrections made so far (one per new sample).
    pub fn corrections(&self) -> usize {
        self.corrections
    }

    /// Sets the model's carried parameters to their estimates.
    fn apply_parameters(&mut self) {
        for c in &self.params {
            self.stepper.model.set_factor(c.factor, c.value);
        }
    }

    /// x̂⁻ = h(x̂, u), P⁻ = F P Fᵀ + Q over `dt_s`, F with a column ∂h/∂θ_k per carried
    /// parameter (from the same tangent pass, [`FactorForcing`]). The filter moves only when
    /// the step succeeded.
    fn predict(&mut self, u: &Inputs, dt_s: f64) -> Result<(), ModelError> {
        crate::integrate::check_inputs(&self.stepper.model, u)?;
        let n = self.x.len();
        let na = self.p.nrows();
        self.apply_parameters();
        for (k, c) in self.params.iter().enumerate() {
            self.forcing.set_value(k, c.value);
        }
        let mut x1 = self.x.clone();
        let forced = !(self.params.is_empty() && self.analysed.is_empty());
        let forcing = forced.then_some(&self.forcing as &dyn ParameterForcing);
        let (j, dx_dp) = self.stepper.map.step_with_jacobians_in(
            &self.stepper.model,
            &mut x1,
            u,
            dt_s,
            forcing,
        )?;
        let m = self.params.len();
        let ma = m + self.analysed.len();
        let f = &mut self.f_rows;
        for r in 0..n {
            f[r * na..r * na + n].copy_from_slice(&j.dx_dx[r * n..(r + 1) * n]);
            f[r * na + n..(r + 1) * na].copy_from_slice(&dx_dp[r * ma..r * ma + m]);
        }
        for k in 0..m {
            f[(n + k) * na + n + k] = 1.0;
        }
        // F P Fᵀ from the row-major F as two strided views, no copy or transpose: F is the
        // buffer read with row stride na, Fᵀ the same buffer read column-major
        let fv = DMatrixView::from_slice_with_strides(f, na, na, na, 1);
        let ftv = DMatrixView::from_slice(f, na, na);
        self.tmp.gemm(1.0, &fv, &self.p, 0.0);
        self.p.gemm(1.0, &self.tmp, &ftv, 0.0);
        if !self.analysed.is_empty() {
            // S⁻ = F S − ∂h/∂θ_a: the filter predicts with the model's value, the cell with its own
            // by rows of the row-major F: nalgebra 0.33's `&view * &matrix` on this strided view
            // failed its own unchecked-index precondition (found with debug assertions)
            let na_a = self.analysed.len();
            let s = &mut self.sens_next;
            for a in 0..na_a {
                let col = self.sens.column(a);
                for r in 0..na {
                    let row = &f[r * na..(r + 1) * na];
                    let g = if r < n { dx_dp[r * ma + m + a] } else { 0.0 };
                    s[(r, a)] = row.iter().zip(col.iter()).map(|(x, y)| x * y).sum::<f64>() - g;
                }
            }
            std::mem::swap(&mut self.sens, &mut self.sens_next);
        }
        let mut b = DVector::zeros(na);
        b.rows_mut(0, n).copy_from_slice(&j.dx_du[0]);
        self.p.ger(self.settings.current_std_a.powi(2), &b, &b, 1.0);
        let q = self.settings.state_noise_per_sqrt_s.powi(2) * dt_s;
        for (i, s) in self.scale.iter().enumerate() {
            self.p[(i, i)] += q * s * s;
        }
        self.x = x1;
        Ok(())
    }

    /// P ← (P + Pᵀ)/2: round-off in F P Fᵀ and the correction leaves P slightly asymmetric.
    fn symmetrise(&mut self) {
        let n = self.p.nrows();
        let p = self.p.as_mut_slice();
        for c in 0..n {
            for r in c + 1..n {
                let v = 0.5 * (p[c * n + r] + p[r * n + c]);
                p[c * n + r] = v;
                p[r * n + c] = v;
            }
        }
    }

    /// The correction with the surface-temperature and then the voltage reading of `m`
    /// (sequential scalar updates: each channel may keep out of states it cannot tell apart;
    /// without that they would equal one joint update). The voltage does not correct the
    /// temperatures or the thermal parameters: its temperature sensitivity (Arrhenius kinetics and
    /// transport) is small beside that of the SOC and of the model's error, and with the
    /// temperatures uncertain (considered thermal parameters) a SOC error's voltage residual
    /// would be read as a core-temperature error (measured: a −10 % SOC start put the core
    /// estimate 4 K low). The surface sensor corrects them.
    fn correct(&mut self, m: &Measurement, u: &Inputs) -> Result<(), ModelError> {
        let model = &self.stepper.model;
        let (ic, is) = (model.core_index(), model.surface_index());
        let ts = self.x[is];
        // h = e_Ts: c = P h is P's column, s = P_ss + r
        let c = self.p.column(is).clone_owned();
        let s = self.p[(is, is)] + self.r[1];
        // likewise the surface temperature corrects only the temperatures and the thermal
        // parameters (an identified film is the voltage's)
        let n = self.x.len();
        let mut chemistry: Vec<usize> = (0..n).filter(|&i| i != ic && i != is).collect();
        chemistry.extend(
            (0..self.params.len())
                .filter(|&k| !is_thermal(self.params[k].factor))
                .map(|k| n + k),
        );
        let k = self.gain_update(c, s, m.surface_temperature_k - ts, &chemistry)?;
        // h = e_Ts, and T_s does not depend on the analysed parameters at a given state
        let d: Vec<f64> = (0..self.analysed.len())
            .map(|a| self.sens[(is, a)])
            .collect();
        self.update_sensitivity(&k, &d);
        self.apply_parameters();
        // nor the thermal parameters (an identified R_in would take a SOC residual in)
        let n = self.x.len();
        let mut frozen = vec![ic, is];
        frozen.extend(
            (0..self.params.len())
                .filter(|&k| is_thermal(self.params[k].factor))
                .map(|k| n + k),
        );
        self.correct_voltage(m.voltage_v, u, &frozen)?;
        self.stepper.model.clamp_state(&mut self.x);
        Ok(())
    }

    /// The voltage's correction, iterated where one linearisation is not enough (the iterated
    /// EKF: Gauss–Newton on the posterior, Bell & Cathey 1993; Simon 2006 §13.4). Each
    /// iterate x_i is linearised anew, H_i = ∂U/∂x at x_i, and the update is taken from the
    /// prior x⁻ with the innovation ν_i = U_m − U(x_i) − H_i (x⁻ − x_i); the covariance is
    /// updated once, with the last H. Why: near an empty cell the OCV is so steep in the SOC
    /// that a start 9 % SOC low moved one update only 2 % and took the SOC's σ from 10 % to
    /// 0.13 %, at the steep slope of the wrong state; the filter then kept a 5.5 % error for
    /// the whole charge, its φ⁻ 35 mV high with a σ of 0.4 mV (the Monte Carlo's sample 200
    /// at 0 °C, `examples/montecarlo_trace.rs`). Most updates are linear enough: one more
    /// evaluation of U at the corrected state checks that (within a tenth of the voltage's
    /// σ) and ends it. The carried parameters are held at their prior while iterating.
    fn correct_voltage(&mut self, z: f64, u: &Inputs, frozen: &[usize]) -> Result<(), ModelError> {
        let n = self.x.len();
        let prior = self.x.clone();
        let held = self.held(frozen);
        let tolerance = 0.1 * self.r[0].sqrt();
        let mut xi = prior.clone();
        let mut lin = self.voltage_linearisation(&xi, u)?;
        // c = P h, s = hᵀ P h + r and ν of the linearisation at x_i
        let r = self.r[0];
        let scalar = |p: &DMatrix<f64>, (y, h, _): &VoltageLinearisation, xi: &[f64]| {
            let c = p * h;
            let s = h.dot(&c) + r;
            let nu = z - y - (0..n).map(|k| h[k] * (prior[k] - xi[k])).sum::<f64>();
            (c, s, nu)
        };
        let mut step = scalar(&self.p, &lin, &xi);
        for _ in 0..VOLTAGE_ITERATIONS {
            let (y, h, _) = &lin;
            let (c, s, nu) = (&step.0, step.1, step.2);
            // the iterate the update would reach, and U there against its linear prediction
            let mut next = prior.clone();
            for (k, v) in next.iter_mut().enumerate() {
                if !held.contains(&k) {
                    *v += c[k] / s * nu;
                }
            }
            self.stepper.model.clamp_state(&mut next);
            let predicted = y + (0..n).map(|k| h[k] * (next[k] - xi[k])).sum::<f64>();
            let model = &self.stepper.model;
            let pt = model.point(&next, u);
            // linear enough, or beyond the model's range (then the last linearisation stands)
            if model.check(&pt).is_err()
                || (model.outputs(&next, &pt).voltage_v - predicted).abs() <= tolerance
            {
                break;
            }
            let Ok(at_next) = self.voltage_linearisation(&next, u) else {
                break;
            };
            (xi, lin) = (next, at_next);
            step = scalar(&self.p, &lin, &xi);
        }
        let (_, h, h_analysed) = lin;
        let (c, s, nu) = step;
        let k = self.gain_update(c, s, nu, frozen)?;
        let d: Vec<f64> = (0..self.analysed.len())
            .map(|a| h.dot(&self.sens.column(a)) - h_analysed[a])
            .collect();
        self.update_sensitivity(&k, &d);
        Ok(())
    }

    /// S ← S − k dᵀ: a scalar update's gain k on the analysed parameters' sensitivities, with
    /// d_a = h S_a − ∂y/∂θ_a (S⁺ = (I − k h) S⁻ + k ∂y/∂θ: the residual the cell's own value
    /// makes, taken in through the gain).
    fn update_sensitivity(&mut self, k: &DVector<f64>, d: &[f64]) {
        for (a, &da) in d.iter().enumerate() {
            self.sens.column_mut(a).axpy(-da, k, 1.0);
        }
    }

    /// U at state `x` (the carried parameters at their estimate), its gradient over [x, θ]
    /// and its direct partials in the analysed parameters, checked against the model's range.
    fn voltage_linearisation(
        &mut self,
        x: &[f64],
        u: &Inputs,
    ) -> Result<VoltageLinearisation, ModelError> {
        let model = &self.stepper.model;
        let pt = model.point(x, u);
        model.check(&pt)?;
        let y = model.outputs(x, &pt);
        let g = model.output_gradients(x, &pt);
        let mut h = self.padded(&g.voltage);
        let n = x.len();
        for (k, d) in self.output_parameter_partials(x, u).into_iter().enumerate() {
            h[n + k] = d[0];
        }
        let analysed = self.analysed_partials(x, u).iter().map(|d| d[0]).collect();
        Ok((y.voltage_v, h, analysed))
    }

    /// ∂[U, φ⁻, φ⁻ at the separator]/∂θ_k at the estimate with the state held, per carried
    /// parameter: D_s, k and R_f move the outputs directly (through the surface
    /// concentrations, the overpotentials and the film drop), not only through the state;
    /// the thermal ones do not (central differences; zero for those without evaluating).
    fn output_parameter_partials(&mut self, x: &[f64], u: &Inputs) -> Vec<[f64; 3]> {
        let factors: Vec<(Factor, f64)> = self.params.iter().map(|c| (c.factor, c.value)).collect();
        direct_partials(&mut self.stepper.model, x, u, &factors)
    }

    /// The same for the analysed parameters (at the model's own values).
    fn analysed_partials(&mut self, x: &[f64], u: &Inputs) -> Vec<[f64; 3]> {
        let factors: Vec<(Factor, f64)> = self.analysed.iter().map(|&(f, _)| (f, 1.0)).collect();
        direct_partials(&mut self.stepper.model, x, u, &factors)
    }

    /// One scalar measurement with c = P h and innovation variance s = hᵀ c + r, its gain
    /// k = c/s held at zero on the states `frozen` and on the considered parameters (the set
    /// Z): x += k ν and P ← P − k cᵀ − c kᵀ + s k kᵀ, exact for any gain, which for this
    /// one is P − (c cᵀ − c_Z c_Zᵀ)/s: one rank-1 update and the Z × Z block put back.
    fn gain_update(
        &mut self,
        c: DVector<f64>,
        s: f64,
        nu: f64,
        frozen: &[usize],
    ) -> Result<DVector<f64>, ModelError> {
        if !(s.is_finite() && s > 0.0) {
            return Err(ModelError::Solver(format!(
                "EKF innovation variance is not positive ({s:e})"
            )));
        }
        let n = self.x.len();
        let zero = self.held(frozen);
        let mut k = &c / s;
        for &i in &zero {
            k[i] = 0.0;
        }
        for (i, x) in self.x.iter_mut().enumerate() {
            *x += k[i] * nu;
        }
        for (j, p) in self.params.iter_mut().enumerate() {
            // a factor outside [1/4, 4] is a diverging filter, not a cell
            p.value = (p.value + k[n + j] * nu).clamp(0.25, 4.0);
        }
        held_gain_covariance(&mut self.p, &c, s, &zero);
        Ok(k)
    }

    /// The gain's rows held at zero: `frozen` and the considered (Schmidt) parameters, which
    /// are never corrected; sorted, once each (the block is put back once).
    fn held(&self, frozen: &[usize]) -> Vec<usize> {
        let n = self.x.len();
        let mut zero: Vec<usize> = frozen.to_vec();
        zero.extend(
            (0..self.params.len())
                .filter(|&j| !self.params[j].identified)
                .map(|j| n + j),
        );
        zero.sort_unstable();
        zero.dedup();
        zero
    }

    /// A gradient in x padded with zeros to the filter's dimension.
    fn padded(&self, g: &[f64]) -> DVector<f64> {
        let mut v = DVector::zeros(self.p.nrows());
        v.rows_mut(0, g.len()).copy_from_slice(g);
        v
    }

    /// The identified parameters' factors on the model's values.
    pub fn identified(&self) -> Vec<(Factor, f64)> {
        self.params
            .iter()
            .filter(|c| c.identified)
            .map(|c| (c.factor, c.value))
            .collect()
    }

    /// 1σ of the outputs at the current estimate (gᵀ P g for each, g over [x, θ]).
    fn output_std(&mut self, u: &Inputs) -> OutputStd {
        let x = self.x.clone();
        let d = self.output_parameter_partials(&x, u);
        let model = &self.stepper.model;
        let pt = model.point(&self.x, u);
        let g = model.output_gradients(&self.x, &pt);
        let (gs, _) = model.separator_potential_gradient(&self.x, &pt);
        let n = self.x.len();
        let quad = |w: &DVector<f64>| w.dot(&(&self.p * w)).max(0.0).sqrt();
        let v = |w: &[f64], which: usize| {
            let mut p = self.padded(w);
            for (k, dk) in d.iter().enumerate() {
                p[n + k] = dk[which];
            }
            p
        };
        let ic = model.core_index();
        let mut std = OutputStd {
            voltage_v: quad(&v(&g.voltage, 0)),
            anode_potential_v: quad(&v(&g.anode_potential, 1)),
            anode_potential_separator_v: quad(&v(&gs, 2)),
            core_temperature_k: self.p[(ic, ic)].max(0.0).sqrt(),
            soc: quad(&self.soc_weights),
        };
        if self.analysed.is_empty() {
            return std;
        }
        // the analysed parameters' part: ŷ − y = (g S − ∂y/∂θ) δθ, δθ_a independent with σ_a
        let (gu, gp, gsep) = (
            self.padded(&g.voltage),
            self.padded(&g.anode_potential),
            self.padded(&gs),
        );
        let direct = self.analysed_partials(&x, u);
        let mut add = [0.0; 5];
        for (a, &(_, sd)) in self.analysed.iter().enumerate() {
            let col = self.sens.column(a);
            let terms = [
                gu.dot(&col) - direct[a][0],
                gp.dot(&col) - direct[a][1],
                gsep.dot(&col) - direct[a][2],
                col[ic],
                self.soc_weights.dot(&col),
            ];
            for (t, v) in add.iter_mut().zip(terms) {
                *t += (sd * v).powi(2);
            }
        }
        let widen = |s: &mut f64, v: f64| *s = (*s * *s + v).sqrt();
        widen(&mut std.voltage_v, add[0]);
        widen(&mut std.anode_potential_v, add[1]);
        widen(&mut std.anode_potential_separator_v, add[2]);
        widen(&mut std.core_temperature_k, add[3]);
        widen(&mut std.soc, add[4]);
        std
    }
}

/// ∂[U, φ⁻, φ⁻ at the separator]/∂θ at state `x` for each (factor, value), the model left at
/// those values (central differences; zero for the thermal ones, which do not move the
/// outputs at a given state).
fn direct_partials(
    model: &mut crate::Model,
    x: &[f64],
    u: &Inputs,
    factors: &[(Factor, f64)],
) -> Vec<[f64; 3]> {
    factors
        .iter()
        .map(|&(f, value)| {
            if is_thermal(f) {
                return [0.0; 3];
            }
            let d = 1e-5 * value;
            let mut side = |v: f64| {
                model.set_factor(f, v);
                let pt = model.point(x, u);
                let y = model.outputs(x, &pt);
                [
                    y.voltage_v,
                    y.anode_potential_v,
                    y.anode_potential_separator_v,
                ]
            };
            let (a, b) = (side(value + d), side(value - d));
            model.set_factor(f, value);
            std::array::from_fn(|i| (a[i] - b[i]) / (2.0 * d))
        })
        .collect()
}

/// P ← P − (c cᵀ − c_Z c_Zᵀ)/s: the covariance after a scalar update whose gain c/s is held
/// at zero on the indices `zero` (distinct), equal to the general P − k cᵀ − c kᵀ + s k kᵀ
/// for that gain at a third of its cost.
fn held_gain_covariance(p: &mut DMatrix<f64>, c: &DVector<f64>, s: f64, zero: &[usize]) {
    p.ger(-1.0 / s, c, c, 1.0);
    for &a in zero {
        for &b in zero {
            p[(a, b)] += c[a] * c[b] / s;
        }
    }
}

/// U at a state (V), its gradient over [x, θ] (V per state unit, per unit factor) and its
/// direct partials in the analysed parameters (V per unit factor).
type VoltageLinearisation = (f64, DVector<f64>, Vec<f64>);

/// Linearisations of the voltage's correction at most (the iterated EKF; most updates stop at
/// the first, linear enough).
const VOLTAGE_ITERATIONS: usize = 8;

/// R_in, C_c, C_s and the heat: what the voltage does not correct and what does not move the
/// outputs at a given state.
fn is_thermal(f: Factor) -> bool {
    matches!(
        f,
        Factor::RIn | Factor::CoreHeatCapacity | Factor::SurfaceHeatCapacity | Factor::Heat
    )
}

impl Estimator for Ekf {
    fn name(&self) -> &str {
        "EKF"
    }

    fn update(&mut self, m: &Measurement) -> Result<&Estimate, ModelError> {
        let (u, dt) = super::past_interval(self.estimate.as_ref(), m);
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
        let identified = self.identified();
        Ok(super::store(
            &mut self.estimate,
            m,
            &self.x,
            outputs,
            std,
            identified,
        ))
    }

    /// The covariance of [x, θ] ((n + m) square with m carried parameters).
    fn covariance(&self) -> Option<&[f64]> {
        // symmetric: column-major storage is its row-major form
        Some(self.p.as_slice())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The one-rank form equals the general update for the held gain on a random SPD P.
    #[test]
    fn held_gain_covariance_is_the_general_update() {
        let n = 7;
        let a = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 11) as f64 / 11.0 - 0.4);
        let p0 = &a * a.transpose() + DMatrix::identity(n, n);
        let h = DVector::from_fn(n, |i, _| (i as f64 - 2.5) / 3.0);
        let c = &p0 * &h;
        let s = h.dot(&c) + 0.3;
        let zero = [1, 4, 6];
        let mut k = &c / s;
        for &i in &zero {
            k[i] = 0.0;
        }
        let general = &p0 - &k * c.transpose() - &c * k.transpose() + &k * k.transpose() * s;
        let mut p = p0.clone();
        held_gain_covariance(&mut p, &c, s, &zero);
        assert!(
            (&p - &general).abs().max() < 1e-12,
            "{}",
            (&p - &general).abs().max()
        );
        // and the held block is the prior's
        for &i in &zero {
            for &j in &zero {
                assert!((p[(i, j)] - p0[(i, j)]).abs() < 1e-12);
            }
        }
    }
}
