//! Parameter identification from measured charges (issue 11).
//!
//! Weighted least squares on the measured voltage and surface temperature of CC charges:
//! r = [w_U (U − U_meas) in mV; w_T (T_s − T_s,meas) in K] over every row from `from_s` on, the
//! model the two-node SPMe driven by the measured current and the chamber temperature
//! ([`simulate`]). The solver is MINPACK's Levenberg–Marquardt (the `levenberg-marquardt`
//! crate, a faithful port with a trust region and column scaling: the problem is small and
//! dense — a handful of parameters against ~10⁴ residuals — which is what LM is for). The
//! Jacobian is exact: forward sensitivities ∂x/∂θ carried through the same TR-BDF2 map the
//! residuals come from ([`crate::integrate::TrBdf2::step_parameter_tangents`]), ∂f/∂θ by
//! central differences of the right-hand side (O(ε²)).
//!
//! Bounds: each parameter is fitted in ln θ, mapped into [ln lower, ln upper] by
//! u = a + (b − a)(1 + sin p)/2 (MINUIT's transform), so LM runs unconstrained. Uncertainty:
//! the covariance s² (JᵀJ)⁻¹ in ln θ at the optimum (J the weighted residuals' Jacobian,
//! s² = SSR/(m − n)), correlations from it, and — because the residuals of a time series are
//! far from independent, so that this σ is optimistic — a practical test: how much the fit
//! gets worse when θ_j moves by 10 % and the other parameters follow (linearised). A
//! parameter whose 10 % move costs less than 1 % of the RMSE, or that ends at a bound, is
//! reported as not identified by the data.

pub mod calorimetry;
pub mod data;
pub mod parameters;
pub mod simulate;

use crate::error::{in_range, Invalid};
use crate::model::grid::GridSpec;
use crate::params::CellParameters;
use data::MeasuredCharge;
use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{DMatrix, DVector, Dyn, Owned};
use parameters::{Bounded, FitParameter};
use rayon::prelude::*;
use serde::Serialize;

/// What to fit and how the channels are weighed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FitSpec {
    pub parameters: Vec<Bounded>,
    /// Residual weight per mV of voltage error (0: the voltage is not fitted).
    pub voltage_weight_per_mv: f64,
    /// Residual weight per K of surface-temperature error (0: not fitted).
    pub temperature_weight_per_k: f64,
    /// Residuals from this long after each charge's first row on, s (the first seconds'
    /// contact transient is left out; a file's clock may start anywhere).
    pub from_s: f64,
    /// Residual evaluations the solver may make, rounded up to a multiple of n + 1 for n
    /// parameters (MINPACK's budget is its patience × (n + 1): 60 for 17 parameters allows
    /// 72; the Jacobians, from the exact sensitivities, are counted apart).
    pub max_evaluations: usize,
    pub grid: GridSpec,
    /// Where each channel's surface temperature comes from ([`Surface`]).
    pub surface: Surface,
}

/// Where the surface temperature of a fit's runs comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Surface {
    /// Both channels on the two-node model driven by the measured current and the chamber
    /// (what the thermal validation runs).
    Modelled,
    /// The measured surface temperature is the model's input (TUM's protocol, what
    /// `validate` runs for the voltage): a voltage fit of the electrochemistry that the
    /// thermal model cannot disturb; the temperature's weight must be 0.
    Measured,
    /// Each channel as it is validated: the voltage on a run with the measured surface as
    /// input, the surface temperature on the two-node run. Two runs per charge; one cell
    /// fitted for both validations (on the modelled surface alone, an error of the thermal
    /// model's core temperature is booked on the kinetics, and the voltage fit alone leaves
    /// the heat to whatever the electrochemistry does).
    Split,
}

impl Surface {
    /// Every surface, in the order of [`Surface::NAMES`].
    pub const ALL: [Surface; 3] = [Self::Modelled, Self::Measured, Self::Split];
    /// The values [`Surface::parse`] takes.
    pub const NAMES: [&'static str; 3] = ["modelled", "measured", "split"];

    pub fn parse(s: &str) -> Result<Self, Invalid> {
        Self::ALL
            .into_iter()
            .find(|x| x.name() == s)
            .ok_or_else(|| Invalid::new("fit.surface", s, "modelled, measured or split"))
    }

    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }

    /// The thermal modes of a charge's runs, each once: the voltage's first, then the surface
    /// temperature's where it has a run of its own (with the measured surface as input the
    /// surface temperature only echoes it).
    pub fn modes(self) -> &'static [crate::ThermalMode] {
        use crate::ThermalMode::{MeasuredSurface, TwoNode};
        match self {
            Self::Modelled => &[TwoNode],
            Self::Measured => &[MeasuredSurface],
            Self::Split => &[MeasuredSurface, TwoNode],
        }
    }

    /// The surface is simulated by the two-node model in some run (the chamber, C_s and
    /// the reversible heat's effect on T_s enter).
    pub fn models_the_surface(self) -> bool {
        self != Self::Measured
    }
}

impl FitSpec {
    /// Defaults for `params`: both channels, 0.1 per mV and 1 per K (10 mV weigh as 1 K).
    /// A thermal fit needs the voltage too: the core temperature, which no sensor reads,
    /// moves the voltage through the kinetics and transport, and a fit to T_s alone (held-out
    /// T_s RMSE 1.40 K) made the core too hot for the electrochemistry (U RMSE 33 → 51 mV);
    /// with both it reached 1.57 K and 23 mV on the VTC5A's held-out charges.
    pub fn new(cell: &CellParameters, params: &[FitParameter]) -> Self {
        Self {
            parameters: params.iter().map(|&p| Bounded::new(p, cell)).collect(),
            voltage_weight_per_mv: 0.1,
            temperature_weight_per_k: 1.0,
            from_s: 5.0,
            max_evaluations: 60,
            grid: GridSpec::converged(),
            surface: Surface::Modelled,
        }
    }

    pub fn validate(&self) -> Result<(), Invalid> {
        if self.parameters.is_empty() {
            return Err(Invalid::new("fit.params", "none", "at least one parameter"));
        }
        for b in &self.parameters {
            b.validate()?;
        }
        in_range(
            "fit.voltage_weight_per_mv",
            self.voltage_weight_per_mv,
            0.0,
            1e6,
        )?;
        in_range(
            "fit.temperature_weight_per_k",
            self.temperature_weight_per_k,
            0.0,
            1e6,
        )?;
        if self.voltage_weight_per_mv == 0.0 && self.temperature_weight_per_k == 0.0 {
            return Err(Invalid::new(
                "fit.weights",
                "0 and 0",
                "a positive weight on the voltage or the temperature",
            ));
        }
        if self.surface == Surface::Measured {
            if let Some(b) = self.parameters.iter().find(|b| {
                matches!(
                    b.parameter,
                    FitParameter::ChamberROut
                        | FitParameter::ChamberOffset
                        | FitParameter::SurfaceHeatCapacity
                ) || b.parameter.is_entropic()
            }) {
                return Err(Invalid::new(
                    "fit.params",
                    b.parameter.name(),
                    "no surface-node parameter or reversible heat with the measured surface temperature as input (the surface does not follow the heat then)",
                ));
            }
        }
        if self.surface == Surface::Measured && self.temperature_weight_per_k != 0.0 {
            return Err(Invalid::number(
                "fit.temperature_weight_per_k",
                self.temperature_weight_per_k,
                "0 with the measured surface temperature as input (it is not fitted then)",
            ));
        }
        if self.surface == Surface::Split {
            for (field, w) in [
                ("fit.voltage_weight_per_mv", self.voltage_weight_per_mv),
                (
                    "fit.temperature_weight_per_k",
                    self.temperature_weight_per_k,
                ),
            ] {
                if w == 0.0 {
                    return Err(Invalid::number(
                        field,
                        w,
                        "> 0 with the surface split (each channel has a run of its own; with one weight 0 use modelled or measured)",
                    ));
                }
            }
        }
        in_range("fit.from_s", self.from_s, 0.0, 1e6)?;
        crate::error::count_in_range(
            "fit.max_evaluations",
            i64::try_from(self.max_evaluations).unwrap_or(i64::MAX),
            1,
            100_000,
        )?;
        self.grid.validate()
    }

    /// Whether the test chamber enters the fit's residuals (a run models the surface and the
    /// surface temperature is weighted): what calibrating it by temperature needs.
    pub fn chamber_enters(&self) -> bool {
        self.surface.models_the_surface() && self.temperature_weight_per_k > 0.0
    }

    fn names(&self) -> Vec<FitParameter> {
        self.parameters.iter().map(|b| b.parameter).collect()
    }
}

/// Errors of a fit: bad settings, bad data, or a model that cannot run the starting point.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error(transparent)]
    Invalid(#[from] Invalid),
    #[error(transparent)]
    Data(#[from] data::DataError),
    #[error("{case}: the model cannot run it at the starting parameters: {message}")]
    Start { case: String, message: String },
}

/// Errors of one charge under one parameter set.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CaseFit {
    pub case: String,
    /// RMSE over t ≥ from_s: voltage in mV, surface temperature in K; rise of the measured
    /// and simulated surface temperature, K (end minus start).
    pub voltage_rmse_mv: f64,
    pub surface_temperature_rmse_k: f64,
    pub measured_rise_k: f64,
    pub simulated_rise_k: f64,
    /// The model stopped before the file's end (the reason); the errors are over what ran.
    pub failed: Option<String>,
    /// Measured rows the errors are over (t ≥ from_s, where the model ran): 0 means the
    /// errors say nothing.
    pub compared_rows: usize,
}

/// One fitted parameter.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FittedParameter {
    pub name: String,
    pub unit: String,
    pub start: f64,
    pub value: f64,
    pub lower: f64,
    pub upper: f64,
    /// 95 % interval from the Jacobian at the optimum (multiplicative, in ln θ).
    pub ci95: (f64, f64),
    /// RMSE increase (fraction) when this parameter moves by `verdict_move` (10 % for a
    /// multiplier) and the others follow.
    pub rmse_increase_at_10_percent: f64,
    /// The move tried: "10 %", "10 mV", "1 mΩ", "0.01" (a stoichiometry).
    pub verdict_move: String,
    pub at_bound: bool,
    /// The simulated charges do not depend on it at all (its column of the Jacobian is 0: an
    /// activation energy of 0 in the cell, a parameter the mode does not use).
    pub no_effect: bool,
    /// At a bound, or a 10 % move costs < 1 % of the RMSE: the data do not fix it.
    pub identified: bool,
}

/// What a fit found.
#[derive(Clone, Debug, Serialize)]
pub struct FitReport {
    pub parameters: Vec<FittedParameter>,
    /// Correlations of the fitted parameters (in ln θ), row-major.
    pub correlations: Vec<Vec<f64>>,
    pub train_before: Vec<CaseFit>,
    pub train_after: Vec<CaseFit>,
    pub test_before: Vec<CaseFit>,
    pub test_after: Vec<CaseFit>,
    pub evaluations: usize,
    pub jacobians: usize,
    pub termination: String,
    pub success: bool,
    pub residuals: usize,
    pub wall_s: f64,
    pub spec: FitSpec,
    /// The fitted chamber R_out, K/W (the start's where it was not fitted).
    pub chamber_r_out_k_per_w: f64,
    /// The fitted chamber offset from the first surface reading, K (0 where not fitted).
    pub chamber_offset_k: f64,
    /// The chamber calibrated by its temperature ([`chamber_by_temperature`]), when asked.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chamber_by_temperature: Option<Vec<ChamberGroup>>,
    /// The reversible heat read from the slow charges on the fitted cell
    /// ([`calorimetry::slow_readings`]), when an entropic coefficient was fitted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub entropic_readings: Option<Vec<calorimetry::EntropicReading>>,
    /// Training charges the start cell could not follow to their end, fitted up to 30 s
    /// before it stopped (in every channel: the errors before and after are over that part).
    pub shortened: Vec<Shortened>,
    #[serde(skip)]
    pub fitted: CellParameters,
}

/// A training charge fitted on its first part only ([`FitReport::shortened`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Shortened {
    pub case: String,
    /// Fitted from the first row to this time, s (from the file's first row).
    pub fitted_to_s: f64,
    /// The file's own length, s.
    pub file_end_s: f64,
    /// Why the start cell stopped.
    pub reason: String,
}

/// One chamber temperature's calibration ([`chamber_by_temperature`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ChamberGroup {
    /// The group's mean chamber temperature, °C, and its coldest and warmest.
    pub chamber_c: f64,
    pub chamber_range_c: (f64, f64),
    /// Training charges at this temperature its R_out was fitted on (0: none, and the
    /// single fit's R_out is kept).
    pub train_charges: usize,
    /// The chamber's R_out at this temperature, K/W.
    pub r_out_k_per_w: f64,
    /// The chamber's offset from the first surface reading at this temperature, K (fitted
    /// per set point where the fit had one, else 0).
    pub offset_k: f64,
    /// The training charges' errors with it (the fit's own residuals).
    pub train_after: Vec<CaseFit>,
    /// The held-out charges at this temperature, scored with it.
    pub test_after: Vec<CaseFit>,
}

/// Chamber temperatures within this of a group's coldest share the group, K (a set point
/// read from the first surface reading scatters by a few tenths; a group spans at most this).
const CHAMBER_GROUP_GAP_K: f64 = 2.0;

/// The chamber temperatures `chamber_k` grouped into set points, coldest first: each group
/// holds the temperatures within [`CHAMBER_GROUP_GAP_K`] of its coldest (sorted).
pub fn set_points(chamber_k: &[f64]) -> Vec<Vec<f64>> {
    let mut temps = chamber_k.to_vec();
    temps.sort_by(f64::total_cmp);
    let mut groups: Vec<Vec<f64>> = vec![];
    for t in temps {
        match groups.last_mut() {
            Some(g) if t - g[0] <= CHAMBER_GROUP_GAP_K => g.push(t),
            _ => groups.push(vec![t]),
        }
    }
    groups
}

/// The test chamber calibrated by its temperature: the fitted cell held, one chamber R_out
/// (and offset, where the fit had one) fitted per chamber temperature on that temperature's
/// training charges alone, and the
/// held-out charges at that temperature scored with it. A climate chamber's airflow and a
/// fixture's contact set the rig's cooling, which need not be one number across its set
/// points; a cell parameter should not absorb it. Only where the surface is modelled (the
/// chamber does not enter a run with the measured surface temperature as input).
pub fn chamber_by_temperature(
    report: &FitReport,
    train: &[MeasuredCharge],
    test: &[MeasuredCharge],
) -> Result<Vec<ChamberGroup>, FitError> {
    if !report.spec.chamber_enters() {
        return Err(Invalid::new(
            "fit.chamber_by_temperature",
            "the measured surface temperature as input, or a temperature weight of 0",
            "a fit of the modelled surface temperature (the chamber enters only there)",
        )
        .into());
    }
    let temps: Vec<f64> = train.iter().chain(test).map(|c| c.chamber_k).collect();
    let groups = set_points(&temps);
    let fitted = &report.fitted;
    let with_offset = report
        .spec
        .parameters
        .iter()
        .any(|b| b.parameter == FitParameter::ChamberOffset);
    groups
        .iter()
        .map(|g| {
            let (lo, hi) = (g[0], g[g.len() - 1]);
            let of = |d: &[MeasuredCharge]| -> Vec<MeasuredCharge> {
                d.iter()
                    .filter(|c| (lo..=hi).contains(&c.chamber_k))
                    .cloned()
                    .collect()
            };
            let (tr, te) = (of(train), of(test));
            let chamber_c = g.iter().sum::<f64>() / g.len() as f64 - 273.15;
            if tr.is_empty() {
                let (r_out, off) = (report.chamber_r_out_k_per_w, report.chamber_offset_k);
                let s = &report.spec;
                let te = MeasuredCharge::all_chamber_shifted(&te, off);
                return Ok(ChamberGroup {
                    chamber_c,
                    chamber_range_c: (lo - 273.15, hi - 273.15),
                    train_charges: 0,
                    r_out_k_per_w: r_out,
                    offset_k: off,
                    train_after: vec![],
                    test_after: case_errors_in(fitted, &te, r_out, s.grid, s.from_s, s.surface),
                });
            }
            let mut chamber = vec![FitParameter::ChamberROut];
            if with_offset {
                chamber.push(FitParameter::ChamberOffset);
            }
            let mut spec = FitSpec {
                parameters: chamber.iter().map(|&p| Bounded::new(p, fitted)).collect(),
                ..report.spec.clone()
            };
            let b = &mut spec.parameters[0];
            b.start = report
                .chamber_r_out_k_per_w
                .clamp(b.lower * 1.01, b.upper / 1.01);
            if let Some(b) = spec.parameters.get_mut(1) {
                let start = (report.chamber_offset_k / parameters::CHAMBER_K_PER_LN).exp();
                b.start = start.clamp(b.lower * 1.01, b.upper / 1.01);
            }
            let r = fit(fitted, &tr, &te, &spec)?;
            Ok(ChamberGroup {
                chamber_c,
                chamber_range_c: (lo - 273.15, hi - 273.15),
                train_charges: tr.len(),
                r_out_k_per_w: r.chamber_r_out_k_per_w,
                offset_k: r.chamber_offset_k,
                train_after: r.train_after,
                test_after: r.test_after,
            })
        })
        .collect()
}

/// The solver's variable is q = p + this: MINPACK sizes its first trust region by ‖D q₀‖, and
/// a start at the middle of its bounds (p₀ = 0: multipliers 1 within [1/4, 4]) left it a
/// region of zero size (the fit stopped at the start after two steps of 1e-14).
const Q_OFFSET: f64 = 1.0;

/// θ from the unconstrained q (per parameter, in its unit) and du/dq (u = ln θ).
fn transform(b: &Bounded, q: f64) -> (f64, f64) {
    let p = q - Q_OFFSET;
    let (a, c) = (b.lower.ln(), b.upper.ln());
    let u = a + (c - a) * (1.0 + p.sin()) / 2.0;
    (u.exp(), (c - a) * p.cos() / 2.0)
}

/// The q whose θ is `v` (v inside the bounds).
fn inverse(b: &Bounded, v: f64) -> f64 {
    let (a, c) = (b.lower.ln(), b.upper.ln());
    let s = (2.0 * (v.ln() - a) / (c - a) - 1.0).clamp(-1.0, 1.0);
    s.asin() + Q_OFFSET
}

/// The least-squares problem the LM solver sees.
struct Problem<'a> {
    base: &'a CellParameters,
    data: &'a [MeasuredCharge],
    spec: &'a FitSpec,
    p: DVector<f64>,
    /// Jacobians evaluated (the trait's methods take &self).
    jacobians: std::cell::Cell<usize>,
    m: usize,
}

/// Cell values, chamber R_out (K/W) and chamber offset (K) for the parameter values `theta`.
fn split(
    spec: &FitSpec,
    base: &CellParameters,
    theta: &[f64],
) -> Result<(CellParameters, f64, f64), Invalid> {
    let vals: Vec<(FitParameter, f64)> = spec
        .names()
        .into_iter()
        .zip(theta.iter().copied())
        .collect();
    let cell = parameters::apply(base, &vals)?;
    let find = |q: FitParameter| vals.iter().find(|(p, _)| *p == q).map(|v| v.1);
    let r_out = find(FitParameter::ChamberROut).unwrap_or(base.thermal.r_out_max_k_per_w);
    let offset =
        find(FitParameter::ChamberOffset).map_or(0.0, |v| FitParameter::ChamberOffset.reported(v));
    Ok((cell, r_out, offset))
}

/// Rows of a charge that enter the residuals.
fn fitted_rows(c: &MeasuredCharge, from_s: f64) -> usize {
    (0..c.profile.time_s.len())
        .filter(|&k| c.elapsed_s(k) >= from_s)
        .count()
}

/// Penalty residual of a row the model did not reach (finite: LM rejects the step).
const FAILED_RESIDUAL: f64 = 1e3;

impl Problem<'_> {
    fn theta(&self) -> (Vec<f64>, Vec<f64>) {
        self.spec
            .parameters
            .iter()
            .zip(self.p.iter())
            .map(|(b, &p)| transform(b, p))
            .unzip()
    }

    /// Weighted residuals and (with `jac`) their Jacobian in ln θ, charge by charge in parallel.
    fn evaluate(&self, jac: bool) -> (DVector<f64>, Option<DMatrix<f64>>) {
        let (theta, _) = self.theta();
        let n = theta.len();
        let names = self.spec.names();
        let per: Vec<(Vec<f64>, Vec<f64>)> = self
            .data
            .par_iter()
            .map(|c| case_residuals(self.base, c, self.spec, &theta, jac.then_some(&names[..])))
            .collect();
        let mut r = Vec::with_capacity(self.m);
        let mut j = Vec::with_capacity(if jac { self.m * n } else { 0 });
        for (rc, jc) in per {
            r.extend(rc);
            j.extend(jc);
        }
        let jm = jac.then(|| DMatrix::from_row_slice(self.m, n, &j));
        (DVector::from_vec(r), jm)
    }
}

/// The runs of one charge under `cell`: the voltage's, and the surface temperature's where
/// [`Surface::Split`] gives it a run of its own (None: the voltage's run serves both).
fn runs(
    cell: &CellParameters,
    c: &MeasuredCharge,
    grid: GridSpec,
    surface: Surface,
    r_out: f64,
    params: Option<&[FitParameter]>,
) -> Result<(simulate::Simulated, Option<simulate::Simulated>), String> {
    let run = |mode| {
        simulate::charge_model_in(cell, c, grid, mode)
            .map_err(|e| e.to_string())
            .and_then(|m| simulate::simulate(m, c, r_out, params).map_err(|e| e.to_string()))
    };
    let modes = surface.modes();
    let v = run(modes[0])?;
    let t = modes.get(1).map(|&t| run(t)).transpose()?;
    Ok((v, t))
}

/// One charge's weighted residuals (and Jacobian rows in ln θ, row-major).
fn case_residuals(
    base: &CellParameters,
    c: &MeasuredCharge,
    spec: &FitSpec,
    theta: &[f64],
    params: Option<&[FitParameter]>,
) -> (Vec<f64>, Vec<f64>) {
    let n = theta.len();
    let rows = fitted_rows(c, spec.from_s);
    let channels = usize::from(spec.voltage_weight_per_mv > 0.0)
        + usize::from(spec.temperature_weight_per_k > 0.0);
    let failed = || {
        (
            vec![FAILED_RESIDUAL; rows * channels],
            if params.is_some() {
                vec![0.0; rows * channels * n]
            } else {
                vec![]
            },
        )
    };
    let Ok((cell, r_out, offset)) = split(spec, base, theta) else {
        return failed();
    };
    let c = &*c.chamber_shifted(offset);
    let Ok((sim, sim_t)) = runs(&cell, c, spec.grid, spec.surface, r_out, params) else {
        return failed();
    };
    let sim_t = sim_t.as_ref().unwrap_or(&sim);
    let mut r = Vec::with_capacity(rows * channels);
    let mut jr = Vec::new();
    let (wv, wt) = (spec.voltage_weight_per_mv, spec.temperature_weight_per_k);
    for k in 0..c.profile.time_s.len() {
        if c.elapsed_s(k) < spec.from_s {
            continue;
        }
        if wv > 0.0 {
            r.push(wv * 1e3 * (sim.voltage_v[k] - c.voltage_v[k]));
            if params.is_some() {
                jr.extend(
                    sim.d_voltage[k * n..(k + 1) * n]
                        .iter()
                        .map(|d| wv * 1e3 * d),
                );
            }
        }
        if wt > 0.0 {
            r.push(wt * (sim_t.surface_temperature_k[k] - c.surface_temperature_k[k]));
            if params.is_some() {
                jr.extend(
                    sim_t.d_surface_temperature[k * n..(k + 1) * n]
                        .iter()
                        .map(|d| wt * d),
                );
            }
        }
    }
    (r, jr)
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, p: &DVector<f64>) {
        self.p.copy_from(p);
    }

    fn params(&self) -> DVector<f64> {
        self.p.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        let r = self.evaluate(false).0;
        Some(r)
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let (_, j) = self.evaluate(true);
        let (_, du) = self.theta();
        let mut j = j?;
        for (c, d) in du.iter().enumerate() {
            j.column_mut(c).scale_mut(*d);
        }
        self.jacobians.set(self.jacobians.get() + 1);
        Some(j)
    }
}

/// Errors of each charge under `cell` with the chamber at `r_out` (what `validate` reports
/// for the surface temperature, and a fit before and after).
pub fn case_errors(
    cell: &CellParameters,
    data: &[MeasuredCharge],
    r_out: f64,
    grid: GridSpec,
    from_s: f64,
) -> Vec<CaseFit> {
    case_errors_in(cell, data, r_out, grid, from_s, Surface::Modelled)
}

/// [`case_errors`] with each channel's surface as `surface` gives it (the voltage's errors
/// from its run, the surface temperature's from its own where it is split).
pub fn case_errors_in(
    cell: &CellParameters,
    data: &[MeasuredCharge],
    r_out: f64,
    grid: GridSpec,
    from_s: f64,
    surface: Surface,
) -> Vec<CaseFit> {
    data.par_iter()
        .map(|c| {
            let (sim, sim_t, failed) = match runs(cell, c, grid, surface, r_out, None) {
                Ok((v, t)) => (v, t, None),
                Err(e) => (simulate::Simulated::default(), None, Some(e)),
            };
            let sim_t = sim_t.as_ref().unwrap_or(&sim);
            let (mut sv, mut st, mut nk) = (0.0, 0.0, 0usize);
            for k in 0..sim.voltage_v.len() {
                if c.elapsed_s(k) >= from_s {
                    sv += (1e3 * (sim.voltage_v[k] - c.voltage_v[k])).powi(2);
                    st += (sim_t.surface_temperature_k[k] - c.surface_temperature_k[k]).powi(2);
                    nk += 1;
                }
            }
            let last = sim_t.surface_temperature_k.len();
            let nkf = nk.max(1) as f64;
            CaseFit {
                case: c.name.clone(),
                voltage_rmse_mv: if nk > 0 { (sv / nkf).sqrt() } else { 0.0 },
                surface_temperature_rmse_k: if nk > 0 { (st / nkf).sqrt() } else { 0.0 },
                measured_rise_k: c.surface_temperature_k[c.surface_temperature_k.len() - 1]
                    - c.surface_temperature_k[0],
                simulated_rise_k: if last > 0 {
                    sim_t.surface_temperature_k[last - 1] - sim_t.surface_temperature_k[0]
                } else {
                    0.0
                },
                failed: failed.or_else(|| {
                    (last < c.profile.time_s.len()).then(|| "stopped early".to_string())
                }),
                compared_rows: nk,
            }
        })
        .collect()
}

/// (JᵀJ)⁻¹ where the data fix the parameters, and an infinite variance (no correlation) for
/// those they do not: a parameter that moves nothing (a film resistance of 0 multiplied) or
/// that moves only along a direction the others also take (d_s beside d_s_neg and d_s_pos).
/// On the correlation scale S = D^{-1/2} JᵀJ D^{-1/2} = V Λ Vᵀ, directions with
/// λ ≤ 1e-10 λ_max are null; a parameter with more than 1 % of its weight on them is not
/// fixed, and the rest of the inverse is the pseudo-inverse over the other directions (one
/// such parameter no longer voids every interval of the report).
fn unscaled_covariance(jtj: &DMatrix<f64>) -> DMatrix<f64> {
    let n = jtj.nrows();
    let d: Vec<f64> = (0..n).map(|k| jtj[(k, k)]).collect();
    let top = d.iter().cloned().fold(0.0, f64::max);
    let live: Vec<usize> = (0..n)
        .filter(|&k| d[k].is_finite() && d[k] > 1e-14 * top)
        .collect();
    let mut cov = DMatrix::zeros(n, n);
    for k in 0..n {
        cov[(k, k)] = f64::INFINITY;
    }
    if live.is_empty() || !top.is_finite() {
        return cov;
    }
    let m = live.len();
    let sc = DMatrix::from_fn(m, m, |a, b| {
        jtj[(live[a], live[b])] / (d[live[a]] * d[live[b]]).sqrt()
    });
    let eig = nalgebra::SymmetricEigen::new(sc);
    let lmax = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
    let null: Vec<bool> = eig.eigenvalues.iter().map(|&l| l <= 1e-10 * lmax).collect();
    let v = &eig.eigenvectors;
    let fixed: Vec<bool> = (0..m)
        .map(|a| {
            let w: f64 = (0..m).filter(|&i| null[i]).map(|i| v[(a, i)].powi(2)).sum();
            w <= 0.01
        })
        .collect();
    for a in 0..m {
        for b in 0..m {
            if !(fixed[a] && fixed[b]) {
                continue;
            }
            let c: f64 = (0..m)
                .filter(|&i| !null[i])
                .map(|i| v[(a, i)] * v[(b, i)] / eig.eigenvalues[i])
                .sum();
            cov[(live[a], live[b])] = c / (d[live[a]] * d[live[b]]).sqrt();
        }
    }
    cov
}

/// Fits `spec`'s parameters of `base` to the `train` charges, and reports the errors on
/// `test` charges (held out) before and after.
pub fn fit(
    base: &CellParameters,
    train: &[MeasuredCharge],
    test: &[MeasuredCharge],
    spec: &FitSpec,
) -> Result<FitReport, FitError> {
    spec.validate()?;
    if train.is_empty() {
        return Err(Invalid::new("fit.train", "no file", "at least one measured charge").into());
    }
    if spec
        .parameters
        .iter()
        .any(|b| FitParameter::ENTROPIC.contains(&b.parameter))
    {
        parameters::check_no_entropic(base)?;
    }
    let asked: Vec<FitParameter> = spec.parameters.iter().map(|b| b.parameter).collect();
    parameters::check_hysteresis(base, &asked)?;
    let clock = std::time::Instant::now();
    let start: Vec<f64> = spec.parameters.iter().map(|b| b.start).collect();
    let (cell0, r_out0, offset0) = split(spec, base, &start)?;
    // the start must run: a charge the model cannot follow to its end (a particle full or
    // empty in the last seconds of a charge to 4.2 V) is fitted up to 30 s before where it
    // stopped; one it cannot start is named
    let mut kept = Vec::with_capacity(train.len());
    let mut shortened = Vec::new();
    for c in train {
        // the rows every run of the charge reaches, and why the first that stopped did
        let mut reached = c.profile.time_s.len();
        let mut stop = None;
        for &mode in spec.surface.modes() {
            let m = simulate::charge_model_in(&cell0, c, spec.grid, mode).map_err(|e| {
                FitError::Start {
                    case: c.name.clone(),
                    message: e.to_string(),
                }
            })?;
            if let (s, Some(e)) =
                simulate::simulate_partial(m, &c.chamber_shifted(offset0), r_out0, None)
            {
                if s.voltage_v.len() < reached {
                    reached = s.voltage_v.len();
                    stop = Some(e);
                }
            }
        }
        match stop {
            None => kept.push(c.clone()),
            Some(e) => {
                let t_end = c.profile.time_s[reached.saturating_sub(1)] - 30.0;
                let rows = c.profile.time_s.iter().take_while(|&&t| t <= t_end).count();
                if rows < 10 || c.elapsed_s(rows - 1) < spec.from_s + 60.0 {
                    return Err(FitError::Start {
                        case: c.name.clone(),
                        message: e.to_string(),
                    });
                }
                shortened.push(Shortened {
                    case: c.name.clone(),
                    fitted_to_s: c.elapsed_s(rows - 1),
                    file_end_s: c.elapsed_s(c.profile.time_s.len() - 1),
                    reason: e.to_string(),
                });
                kept.push(c.truncated(rows)?);
            }
        }
    }
    let train = &kept[..];
    let m: usize = train
        .iter()
        .map(|c| fitted_rows(c, spec.from_s))
        .sum::<usize>()
        * (usize::from(spec.voltage_weight_per_mv > 0.0)
            + usize::from(spec.temperature_weight_per_k > 0.0));
    if m == 0 {
        return Err(Invalid::new(
            "fit.from_s",
            crate::error::num(spec.from_s),
            "a time before the training charges end (no residual is left)",
        )
        .into());
    }
    let n = spec.parameters.len();
    let p0 = DVector::from_iterator(n, spec.parameters.iter().map(|b| inverse(b, b.start)));
    let problem = Problem {
        base,
        data: train,
        spec,
        p: p0,
        jacobians: std::cell::Cell::new(0),
        m,
    };
    let patience = spec.max_evaluations.div_ceil(n + 1).max(1);
    let (problem, report) = LevenbergMarquardt::new()
        .with_patience(patience)
        .with_ftol(1e-8)
        .with_xtol(1e-8)
        .minimize(problem);
    let jacobians = problem.jacobians.get();
    let (theta, _) = problem.theta();
    // uncertainty at the optimum, in ln θ
    let (r, j) = problem.evaluate(true);
    let j = j.unwrap_or_else(|| DMatrix::zeros(m, n));
    let ssr = r.norm_squared();
    let dof = (m.saturating_sub(n)).max(1) as f64;
    let cov_unscaled = unscaled_covariance(&(j.transpose() * &j));
    let s2 = ssr / dof;
    let mut params = Vec::with_capacity(n);
    for (k, b) in spec.parameters.iter().enumerate() {
        let v = theta[k];
        let var = (cov_unscaled[(k, k)] * s2).max(0.0);
        let sd = var.sqrt();
        let at_bound = (v / b.lower).ln().abs() < 1e-3 || (b.upper / v).ln().abs() < 1e-3;
        let no_effect = j.column(k).iter().all(|&x| x == 0.0);
        // linearised: moving ln θ_k by δ with the others re-fitted raises SSR by δ²/C_kk
        let d = b.parameter.verdict_step();
        let inc = if cov_unscaled[(k, k)].is_finite() && cov_unscaled[(k, k)] > 0.0 {
            ((ssr + d * d / cov_unscaled[(k, k)]) / ssr.max(1e-300)).sqrt() - 1.0
        } else {
            0.0
        };
        let ci = if sd.is_finite() {
            (v * (-1.96 * sd).exp(), v * (1.96 * sd).exp())
        } else {
            (0.0, f64::INFINITY)
        };
        let shown = |x: f64| b.parameter.reported(x);
        params.push(FittedParameter {
            name: b.parameter.name().into(),
            unit: b.parameter.unit().into(),
            start: shown(b.start),
            value: shown(v),
            lower: shown(b.lower),
            upper: shown(b.upper),
            ci95: (shown(ci.0), shown(ci.1)),
            rmse_increase_at_10_percent: inc,
            verdict_move: b.parameter.verdict_move().into(),
            at_bound,
            no_effect,
            identified: !no_effect && !at_bound && inc >= 0.01,
        });
    }
    let mut corr = vec![vec![0.0; n]; n];
    for a in 0..n {
        for c in 0..n {
            let d = (cov_unscaled[(a, a)] * cov_unscaled[(c, c)]).sqrt();
            corr[a][c] = if d.is_finite() && d > 0.0 {
                cov_unscaled[(a, c)] / d
            } else {
                0.0
            };
        }
    }
    let (fitted, r_out, offset) = split(spec, base, &theta)?;
    let errs = |cell: &CellParameters, r: f64, off: f64, d: &[MeasuredCharge]| {
        let d = MeasuredCharge::all_chamber_shifted(d, off);
        case_errors_in(cell, &d, r, spec.grid, spec.from_s, spec.surface)
    };
    Ok(FitReport {
        parameters: params,
        correlations: corr,
        // "before" is the cell as given (a start off the cell's own value, as r_contact's
        // 5 mΩ, is the solver's business, not the user's baseline)
        train_before: errs(base, r_out0, offset0, train),
        train_after: errs(&fitted, r_out, offset, train),
        test_before: errs(base, r_out0, offset0, test),
        test_after: errs(&fitted, r_out, offset, test),
        evaluations: report.number_of_evaluations,
        jacobians,
        termination: format!("{:?}", report.termination),
        success: report.termination.was_successful(),
        residuals: m,
        wall_s: clock.elapsed().as_secs_f64(),
        spec: spec.clone(),
        chamber_r_out_k_per_w: r_out,
        chamber_offset_k: offset,
        chamber_by_temperature: None,
        entropic_readings: None,
        shortened,
        fitted,
    })
}
