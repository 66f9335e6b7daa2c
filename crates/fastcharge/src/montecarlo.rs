//! Monte Carlo robustness (issue 10): closed loops on plants that differ from their model,
//! seen through noisy sensors and an estimator started from a wrong guess.
//!
//! Sample i draws, from its own seeded stream (ChaCha8, seed `seed`, stream i — the same
//! draw whatever shard or machine runs it): a [`Mismatch`] within the ranges, an initial SOC
//! and temperature error of the estimator, and the sensors' noise seed. Every candidate (a
//! controller and the estimator it reads) charges the same drawn plant (paired comparison).
//! A sample whose plant fails records its reason and the sweep goes on.
//!
//! The summary is a function of the sample rows alone, in index order: the same samples give
//! the same summary bit for bit, whether run at once, in shards merged later, or on a
//! distributed engine. Wall times (compute per step) are reported apart from it.

use crate::closed_loop::{run_with, Bms, ClosedLoopSpec, Environment};
use crate::control::mpc::{Backoff, MpcMode, MpcSettings};
use crate::control::pid::PidSettings;
use crate::control::{Action, Limits};
use crate::error::{count_in_range, in_range, num, Error, Invalid};
use crate::estimate::{
    build, EkfSettings, Estimator, EstimatorSpec, InitialGuess, ParameterStd, Regridded,
};
use crate::mismatch::{Mismatch, MismatchRanges};
use crate::paper::{controller, ControllerSpec};
use crate::run::{EndReason, SimulationResult, StepTimes};
use crate::sensors::{SensorSpec, Sensors};
use crate::{CellParameters, GridSpec, Model, Stepper, ThermalMode};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// A closed loop under test: a controller and the estimator it reads.
#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    /// `<controller>+<estimator>`, e.g. `mpc+ekf`.
    pub label: String,
    pub controller: ControllerSpec,
    /// The estimator the controller reads, or none for `<controller>+oracle`: the controller
    /// knows the plant — it predicts with the plant's own parameters on the plant's grid and
    /// reads its true state through ideal sensors, without back-off. No BMS can do this; it is
    /// what the plants themselves cost this controller (a plant with a higher R_in takes
    /// longer to charge however well it is known), against which the estimator's price is
    /// measured. It is not the fastest charge there is: the PID, for one, charges some plants
    /// faster than the MPC's own oracle and overshoots its limits to do so.
    pub estimator: Option<EstimatorSpec>,
}

impl Candidate {
    /// Parses `mpc+ekf`, `mpc+open-loop`, `mpc+oracle`, `pid+ekf`, `pid+open-loop`,
    /// `pid+oracle`, and `mpc-rti+…` (the MPC in real-time-iteration mode: one QP per control
    /// step instead of the SQP to its cap); the MPC gets `backoff` (but for the oracle, which
    /// needs none).
    pub fn parse(s: &str, backoff: Backoff, ekf: EkfSettings) -> Result<Self, Invalid> {
        let allowed = "mpc, mpc-rti or pid, then +ekf, +open-loop or +oracle";
        let (c, e) = s
            .split_once('+')
            .ok_or_else(|| Invalid::new("controller", format!("{s:?}"), allowed))?;
        let oracle = e == "oracle";
        let mpc = |mode| {
            ControllerSpec::Mpc(MpcSettings {
                backoff: if oracle { Backoff::default() } else { backoff },
                mode,
                ..Default::default()
            })
        };
        let controller = match c {
            "mpc" => mpc(MpcMode::Sqp),
            "mpc-rti" => mpc(MpcMode::Rti),
            "pid" => ControllerSpec::Pid(PidSettings::default()),
            _ => return Err(Invalid::new("controller", format!("{s:?}"), allowed)),
        };
        let estimator = match e {
            "ekf" => Some(EstimatorSpec::Ekf(ekf)),
            "open-loop" => Some(EstimatorSpec::OpenLoop),
            "oracle" => None,
            _ => return Err(Invalid::new("controller", format!("{s:?}"), allowed)),
        };
        Ok(Self {
            label: s.to_string(),
            controller,
            estimator,
        })
    }
}

/// The limits a sample is judged by (issue 10: a little outside the controllers' own 45 mV,
/// 4.2 V and 45 °C, the tolerance a BMS engineer accepts for estimation error).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Judge {
    pub min_anode_potential_v: f64,
    pub max_voltage_v: f64,
    pub max_core_temperature_k: f64,
}

impl Default for Judge {
    fn default() -> Self {
        Self {
            min_anode_potential_v: 0.040,
            max_voltage_v: 4.205,
            max_core_temperature_k: 273.15 + 45.5,
        }
    }
}

/// What a Monte Carlo sweep runs (data: written beside its results as `spec.json`, read back
/// to merge shards).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonteCarloSpec {
    /// Closed loops under test, `<controller>+<estimator>` (see [`Candidate::parse`]).
    pub candidates: Vec<String>,
    /// The MPC's back-off (every MPC candidate).
    pub backoff: Backoff,
    /// The EKF's tuning (every EKF candidate).
    pub ekf: EkfSettings,
    pub samples: usize,
    pub seed: u64,
    pub ambient_c: f64,
    pub soc_start: f64,
    pub soc_target: f64,
    /// The sensors' errors (their seed is drawn per sample).
    pub sensors: SensorSpec,
    pub mismatch: MismatchRanges,
    /// Half-width of the uniform initial SOC error of the estimator, fraction.
    pub initial_soc_error: f64,
    /// Half-width of the uniform initial temperature error of the estimator, K.
    pub initial_temperature_error_k: f64,
    /// The plant's grid and the controller's and estimator's model grid.
    pub plant_grid: GridSpec,
    pub model_grid: GridSpec,
    /// The estimator's own grid where it differs from `model_grid`: a reduced-state filter,
    /// its estimate carried onto `model_grid` for the controller by a conservative state map
    /// ([`crate::model::StateMap`]; both finite volumes). None: `model_grid`.
    #[serde(default)]
    pub estimator_grid: Option<GridSpec>,
    pub judge: Judge,
}

impl MonteCarloSpec {
    /// Issue 10's study: MPC + EKF with back-off beside the MPC on the open-loop virtual sensor
    /// and the paper's PID, the MPC in real-time iteration (one QP per step: the SQP's limits
    /// broken and charge time on the same 1000 plants at a quarter of its compute), 1000 plants at 20 °C from 10 to 80 % SOC; σ_U = 2 mV, σ_T = 0.2 K,
    /// a 20 mA current offset (σ 10 mA), the default mismatch ranges, ±10 % SOC and ±3 K
    /// initial errors. The EKF carries the thermal parameters' spread (R_in, C_c, C_s: the
    /// core is not measured) and a 3 % error of its model's heat, and identifies the four from
    /// the surface temperature; the MPC predicts with them and backs off 2.5σ and 4 mV on φ⁻, 2.25σ
    /// on T_c.
    pub fn issue10() -> Self {
        // 2.5σ of the estimate (which carries the thermal parameters) and 4 mV on φ⁻ for the
        // electrochemical ones, 2.25σ on the core: 99.4 % of 1000 plants within the limits at
        // +6.9 % charge time with the iterated voltage update (+7.8 % before it) (the README's Monte Carlo; 2.5σ on all and 5 mV: 99.7 % at +9.1 %,
        // 1.75σ on T_c and 3 mV: 97.8 % at +6.2 %)
        let backoff = Backoff {
            sigmas: 2.5,
            anode_potential_margin_v: 0.004,
            core_temperature_sigmas: Some(2.25),
            ..Default::default()
        };
        let mismatch = MismatchRanges::default();
        Self {
            candidates: vec![
                "mpc-rti+ekf".into(),
                "mpc-rti+open-loop".into(),
                "pid+open-loop".into(),
            ],
            backoff,
            ekf: EkfSettings {
                parameter_std: ParameterStd {
                    // the drawn kinetics and film make a plant heat 2–5 % more or less than
                    // the model (measured: examples/thermal_identification.rs, sample 27;
                    // R_f ×1.5 in tests/estimation.rs)
                    heat: 0.03,
                    ..ParameterStd::of_uniform(&mismatch).thermal()
                },
                identify: crate::estimate::Identify::Thermal,
                ..EkfSettings::default()
            },
            samples: 1000,
            seed: 1,
            ambient_c: 20.0,
            soc_start: 0.1,
            soc_target: 0.8,
            sensors: SensorSpec::noisy_bms(),
            mismatch,
            initial_soc_error: 0.10,
            initial_temperature_error_k: 3.0,
            plant_grid: GridSpec::converged(),
            model_grid: GridSpec::converged(),
            estimator_grid: None,
            judge: Judge::default(),
        }
    }

    /// The candidates as closed loops (the labels parsed, back-off and EKF tuning applied).
    pub fn parsed_candidates(&self) -> Result<Vec<Candidate>, Invalid> {
        let mut seen = std::collections::HashSet::new();
        self.candidates
            .iter()
            .map(|c| {
                if !seen.insert(c.as_str()) {
                    return Err(Invalid::new(
                        "controller",
                        format!("{c:?} given twice"),
                        "each candidate once",
                    ));
                }
                Candidate::parse(c, self.backoff, self.ekf)
            })
            .collect()
    }

    /// Checks every setting (field, value, range named).
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.candidates.is_empty() {
            return Err(Invalid::new("controller", "none", "at least one"));
        }
        let candidates = self.parsed_candidates()?;
        self.backoff.validate()?;
        // the filter's settings matter only to a candidate that runs it
        if candidates
            .iter()
            .any(|c| matches!(c.estimator, Some(EstimatorSpec::Ekf(_))))
        {
            self.ekf.validate()?;
        }
        count_in_range(
            "samples",
            i64::try_from(self.samples).unwrap_or(i64::MAX),
            1,
            10_000_000,
        )?;
        let amb = crate::model::AMBIENT_RANGE_K;
        in_range(
            "ambient_c",
            self.ambient_c,
            amb.start() - 273.15,
            amb.end() - 273.15,
        )?;
        in_range("soc_start", self.soc_start, 0.0, 1.0)?;
        if !(self.soc_target > self.soc_start) {
            return Err(Invalid::number(
                "soc_target",
                self.soc_target,
                format!(
                    "above soc_start = {} (a charge), up to 1",
                    num(self.soc_start)
                ),
            ));
        }
        in_range("soc_target", self.soc_target, self.soc_start, 1.0)?;
        for (name, g) in [
            ("plant_grid", Some(&self.plant_grid)),
            ("model_grid", Some(&self.model_grid)),
            ("estimator_grid", self.estimator_grid.as_ref()),
        ] {
            let Some(g) = g else { continue };
            g.validate().map_err(|e| Invalid {
                field: format!("{name}.{}", e.field.trim_start_matches("grid.")),
                ..e
            })?;
        }
        if let Some(g) = self.estimator_grid {
            let fv = crate::model::grid::Scheme::FiniteVolume;
            if g != self.model_grid && (g.scheme != fv || self.model_grid.scheme != fv) {
                let name = |s: crate::model::grid::Scheme| match s {
                    crate::model::grid::Scheme::Tum => "the TUM scheme",
                    crate::model::grid::Scheme::FiniteVolume => "finite volumes",
                };
                return Err(Invalid::new(
                    "estimator_grid",
                    format!("{} beside a model grid of {}", name(g.scheme), name(self.model_grid.scheme)),
                    "finite volumes for both (the state map between them conserves finite-volume cells)",
                ));
            }
        }
        let j = &self.judge;
        in_range(
            "judge.min_anode_potential_v",
            j.min_anode_potential_v,
            -0.5,
            0.5,
        )?;
        in_range("judge.max_voltage_v", j.max_voltage_v, 2.0, 5.0)?;
        in_range(
            "judge.max_core_temperature_k",
            j.max_core_temperature_k,
            250.0,
            400.0,
        )?;
        self.sensors.validate()?;
        self.mismatch.validate()?;
        in_range("initial_soc_error", self.initial_soc_error, 0.0, 0.5)?;
        // the estimator's start stays in the model's temperature range
        let t0 = self.ambient_c + 273.15;
        in_range(
            "initial_temperature_error_k",
            self.initial_temperature_error_k,
            0.0,
            (t0 - amb.start()).min(amb.end() - t0).clamp(0.0, 20.0),
        )?;
        Ok(())
    }

    /// The draw of sample `index`.
    pub fn draw(&self, index: usize) -> Draw {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(index as u64);
        let mismatch = self.mismatch.draw(&mut rng);
        let mut sym = |w: f64| w * (2.0 * rng.random::<f64>() - 1.0);
        let soc_error = sym(self.initial_soc_error);
        let temperature_error_k = sym(self.initial_temperature_error_k);
        Draw {
            index,
            mismatch,
            soc_error,
            temperature_error_k,
            sensor_seed: rng.random(),
        }
    }
}

/// What sample `index` drew.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Draw {
    pub index: usize,
    pub mismatch: Mismatch,
    /// Estimator's initial SOC minus the plant's, fraction (before clamping into [0, 1]).
    pub soc_error: f64,
    /// Estimator's initial temperature minus the plant's, K.
    pub temperature_error_k: f64,
    pub sensor_seed: u64,
}

/// One candidate on one drawn plant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleResult {
    pub draw: Draw,
    pub candidate: String,
    /// Why the sample has no result (the plant or the estimator failed), empty when it ran.
    pub failure: String,
    /// Why the charge ended (`soc_target` when it reached the estimated target).
    pub end: String,
    pub charge_time_s: f64,
    /// The plant's SOC at the end and what the estimator believed, fractions.
    pub soc_end: f64,
    pub estimated_soc_end: f64,
    /// The plant's extremes over the charge.
    pub min_anode_potential_v: f64,
    pub min_anode_potential_separator_v: f64,
    pub max_voltage_v: f64,
    pub max_core_temperature_k: f64,
    /// Largest estimation errors from 120 s on: SOC (fraction), φ⁻ (V), T_c (K).
    pub soc_error_max: f64,
    pub anode_potential_error_max_v: f64,
    pub core_temperature_error_max_k: f64,
    /// Wall time per control step, ms (controller and estimator): not part of the summary.
    pub controller_ms_median: f64,
    pub controller_ms_max: f64,
    pub estimator_ms_median: f64,
    pub estimator_ms_max: f64,
    /// The slowest control step of the run (estimator update + the controller call after
    /// it), wall and thread CPU time, ms ([`crate::clock`]: the CPU time leaves out what the
    /// OS ran in between).
    pub step_ms_max: f64,
    pub step_cpu_ms_max: f64,
}

/// Time from which the estimation errors are judged, s (the EKF's convergence allowance).
pub const ESTIMATION_SETTLE_S: f64 = 120.0;

impl SampleResult {
    fn failed(draw: Draw, candidate: &str, reason: String) -> Self {
        Self {
            draw,
            candidate: candidate.to_string(),
            failure: reason,
            end: String::new(),
            charge_time_s: 0.0,
            soc_end: 0.0,
            estimated_soc_end: 0.0,
            min_anode_potential_v: 0.0,
            min_anode_potential_separator_v: 0.0,
            max_voltage_v: 0.0,
            max_core_temperature_k: 0.0,
            soc_error_max: 0.0,
            anode_potential_error_max_v: 0.0,
            core_temperature_error_max_k: 0.0,
            controller_ms_median: 0.0,
            controller_ms_max: 0.0,
            estimator_ms_median: 0.0,
            estimator_ms_max: 0.0,
            step_ms_max: 0.0,
            step_cpu_ms_max: 0.0,
        }
    }

    fn of(draw: Draw, candidate: &str, r: &SimulationResult) -> Self {
        let s = r.summary();
        let err = r.worst_estimation_errors(ESTIMATION_SETTLE_S);
        let times = |f: fn(&crate::run::Record) -> f64| {
            let v: Vec<f64> = r.records.iter().skip(1).map(f).collect();
            StepTimes::of(&v)
        };
        let ctl = times(|r| r.controller_ms);
        let est = times(|r| r.estimate.estimator_ms);
        // a step: the update at record k, then the controller call recorded at k + 1
        let step = |e: fn(&crate::run::Record) -> f64, c: fn(&crate::run::Record) -> f64| {
            r.records
                .windows(2)
                .map(|w| e(&w[0]) + c(&w[1]))
                .fold(0.0, f64::max)
        };
        let step_ms_max = step(|r| r.estimate.estimator_ms, |r| r.controller_ms);
        let step_cpu_ms_max = step(|r| r.estimate.estimator_cpu_ms, |r| r.controller_cpu_ms);
        let last = r.records.last().expect("a run has a first record");
        Self {
            draw,
            candidate: candidate.to_string(),
            failure: String::new(),
            end: match &r.end {
                EndReason::SocTarget { .. } => "soc_target".into(),
                e => e.to_string(),
            },
            charge_time_s: s.charge_time_s,
            soc_end: last.outputs.soc,
            estimated_soc_end: last.estimate.soc,
            min_anode_potential_v: s.min_anode_potential_v,
            min_anode_potential_separator_v: s.min_anode_potential_separator_v,
            max_voltage_v: s.max_voltage_v,
            max_core_temperature_k: s.max_core_temperature_k,
            soc_error_max: err[0],
            anode_potential_error_max_v: err[1],
            core_temperature_error_max_k: err[2],
            controller_ms_median: ctl.median,
            controller_ms_max: ctl.max,
            estimator_ms_median: est.median,
            estimator_ms_max: est.max,
            step_ms_max,
            step_cpu_ms_max,
        }
    }

    /// The judged limits this sample broke: `phi`, `U`, `T_c` (empty when none or failed).
    pub fn limits_broken(&self, j: &Judge) -> Vec<&'static str> {
        let mut v = vec![];
        if !self.failure.is_empty() {
            return v;
        }
        if self.min_anode_potential_v < j.min_anode_potential_v {
            v.push("phi");
        }
        if self.max_voltage_v > j.max_voltage_v {
            v.push("U");
        }
        if self.max_core_temperature_k > j.max_core_temperature_k {
            v.push("T_c");
        }
        v
    }
}

fn model(p: CellParameters, grid: GridSpec) -> Result<Stepper, Error> {
    Ok(Stepper::new(Model::new(p, grid, ThermalMode::TwoNode)?))
}

/// Runs every candidate on the plant of sample `draw` (the cell `params` is the model's).
pub fn run_sample(
    spec: &MonteCarloSpec,
    params: &CellParameters,
    draw: Draw,
) -> Result<Vec<SampleResult>, Invalid> {
    Ok(spec
        .parsed_candidates()?
        .iter()
        .map(|c| match run_candidate(spec, params, &draw, c) {
            Ok(r) => SampleResult::of(draw, &c.label, &r),
            Err(e) => SampleResult::failed(draw, &c.label, e.to_string()),
        })
        .collect())
}

/// One candidate's closed loop on the plant of sample `draw`, with its whole time series (the
/// sweep keeps only its summary row): to look at one plant of a sweep again.
pub fn run_candidate(
    spec: &MonteCarloSpec,
    params: &CellParameters,
    draw: &Draw,
    c: &Candidate,
) -> Result<SimulationResult, Error> {
    let plant_params = draw.mismatch.apply(params)?;
    let mut plant = model(plant_params.clone(), spec.plant_grid)?;
    let mut state = plant.initial_state(spec.soc_start, spec.ambient_c + 273.15)?;
    let Some(estimator_spec) = &c.estimator else {
        // the oracle: the plant itself, on its own grid, reading the plant's state
        let mut ctl = controller(&c.controller, &model(plant_params, spec.plant_grid)?)?;
        let mut r = crate::closed_loop::run(&mut plant, state, ctl.as_mut(), &spec.closed_loop())?
            .checked()?;
        // no BMS estimator runs: the loop's virtual sensor is the plant itself, and its model
        // step is not an estimation cost (samples.csv's estimator columns read 0)
        for rec in &mut r.records {
            rec.estimate.estimator_ms = 0.0;
            rec.estimate.estimator_cpu_ms = 0.0;
        }
        return Ok(r);
    };
    let ctl_model = model(params.clone(), spec.model_grid)?;
    let sensor_spec = spec.sensors_of(draw);
    let mut sensors = Sensors::new(sensor_spec)?;
    let guess = spec.initial_guess(draw);
    let mut estimator: Box<dyn Estimator> = match spec.estimator_grid {
        Some(g) if g != spec.model_grid => {
            let own = model(params.clone(), g)?;
            let inner = build(estimator_spec, own.clone(), guess, &sensor_spec)?;
            Box::new(Regridded::new(inner, &own, ctl_model.clone())?)
        }
        _ => build(estimator_spec, ctl_model.clone(), guess, &sensor_spec)?,
    };
    let mut ctl = controller(&c.controller, &ctl_model)?;
    let bms = Bms {
        sensors: &mut sensors,
        estimator: estimator.as_mut(),
        controller: ctl.as_mut(),
    };
    let r = run_with(
        &mut plant,
        &mut state,
        bms,
        &spec.closed_loop(),
        &mut |_| None,
    )?;
    r.checked()
}

impl MonteCarloSpec {
    /// The closed loop every sample runs: the ambient, the SOC target, 1 s steps, at most 4 h,
    /// starting at rest with R_out at its maximum.
    pub fn closed_loop(&self) -> ClosedLoopSpec {
        ClosedLoopSpec {
            environment: Environment::constant(self.ambient_c + 273.15),
            soc_target: self.soc_target,
            dt_s: 1.0,
            max_duration_s: 4.0 * 3600.0,
            initial_action: Action {
                current_a: 0.0,
                r_out_k_per_w: Limits::default().max_r_out_k_per_w,
            },
        }
    }

    /// The estimator's initial guess of sample `draw` (its SOC and temperature errors added).
    pub fn initial_guess(&self, draw: &Draw) -> InitialGuess {
        InitialGuess {
            soc: (self.soc_start + draw.soc_error).clamp(0.0, 1.0),
            temperature_k: self.ambient_c + 273.15 + draw.temperature_error_k,
        }
    }

    /// The sensors of sample `draw` (the study's, seeded by the draw).
    pub fn sensors_of(&self, draw: &Draw) -> SensorSpec {
        SensorSpec {
            seed: draw.sensor_seed,
            ..self.sensors
        }
    }
}

/// The nominal MPC's charge time: the paper's MPC on the model itself with perfect knowledge
/// (open-loop virtual sensor at the plant's state, ideal sensors), s.
pub fn nominal_mpc_time_s(spec: &MonteCarloSpec, params: &CellParameters) -> Result<f64, Error> {
    let mut plant = model(params.clone(), spec.plant_grid)?;
    let state = plant.initial_state(spec.soc_start, spec.ambient_c + 273.15)?;
    let mut ctl = controller(&ControllerSpec::Mpc(MpcSettings::default()), &plant)?;
    let r =
        crate::closed_loop::run(&mut plant, state, ctl.as_mut(), &spec.closed_loop())?.checked()?;
    Ok(r.summary().charge_time_s)
}

/// Which samples shard `index` of `count` runs: every `count`-th from `index`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    pub const ALL: Self = Self { index: 0, count: 1 };

    /// Parses `i/n` (0 ≤ i < n).
    pub fn parse(s: &str) -> Result<Self, Invalid> {
        let bad = || Invalid::new("shard", format!("{s:?}"), "i/n with 0 ≤ i < n, e.g. 0/4");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (i, n): (usize, usize) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if n == 0 || i >= n {
            return Err(bad());
        }
        Ok(Self { index: i, count: n })
    }

    pub fn samples(&self, total: usize) -> impl Iterator<Item = usize> + '_ {
        (self.index..total).step_by(self.count)
    }
}

/// Per-candidate statistics over the samples (a pure function of the rows).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CandidateSummary {
    pub candidate: String,
    pub samples: usize,
    /// Samples whose plant or estimator failed (counted as not kept within limits).
    pub failed: usize,
    /// Charges that ended before the target (stalled, horizon), counted apart.
    pub incomplete: usize,
    /// Samples that broke any judged limit, or failed.
    pub violations: usize,
    pub violation_probability: f64,
    /// Wilson score 95 % interval of the violation probability.
    pub violation_ci_low: f64,
    pub violation_ci_high: f64,
    pub anode_potential_violations: usize,
    pub voltage_violations: usize,
    pub core_temperature_violations: usize,
    /// Over the charges that reached their target.
    pub charge_time_mean_s: f64,
    pub charge_time_std_s: f64,
    /// Mean charge time over the nominal MPC's.
    pub charge_time_ratio_to_nominal: f64,
    pub min_anode_potential_worst_v: f64,
    /// 1st percentile of the per-sample minimum φ⁻ (the worst 1 %'s boundary), V.
    pub min_anode_potential_p01_v: f64,
    pub max_voltage_worst_v: f64,
    pub max_core_temperature_worst_k: f64,
    pub soc_end_mean: f64,
    pub soc_error_max_mean: f64,
    pub soc_error_max_worst: f64,
    pub anode_potential_error_max_worst_v: f64,
    pub core_temperature_error_max_worst_k: f64,
}

/// The sweep's summary.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub nominal_mpc_charge_time_s: f64,
    pub judge: Judge,
    pub candidates: Vec<CandidateSummary>,
}

/// Wilson score interval (95 %) of k successes in n trials.
pub fn wilson_interval(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n) = (k as f64, n as f64);
    let z = 1.959_963_984_540_054;
    let p = k / n;
    let d = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / d;
    let h = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / d;
    // exact ends at none and all (c − h is 0 there but for round-off)
    let lo = if k == 0.0 { 0.0 } else { (c - h).max(0.0) };
    let hi = if k == n { 1.0 } else { (c + h).min(1.0) };
    (lo, hi)
}

/// Linear-interpolated quantile q of sorted values (0 for none).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// Summarises the rows (any order: they are put in index order first).
pub fn summarise(
    spec: &MonteCarloSpec,
    nominal_mpc_charge_time_s: f64,
    rows: &[SampleResult],
) -> Summary {
    let mut candidates = vec![];
    for label in &spec.candidates {
        let mut mine: Vec<&SampleResult> = rows.iter().filter(|r| &r.candidate == label).collect();
        mine.sort_by_key(|r| r.draw.index);
        let ok: Vec<&SampleResult> = mine
            .iter()
            .copied()
            .filter(|r| r.failure.is_empty())
            .collect();
        let failed = mine.len() - ok.len();
        let broken: Vec<Vec<&str>> = ok.iter().map(|r| r.limits_broken(&spec.judge)).collect();
        let count = |l: &str| broken.iter().filter(|b| b.contains(&l)).count();
        let violations = failed + broken.iter().filter(|b| !b.is_empty()).count();
        let n = mine.len();
        let (lo, hi) = wilson_interval(violations, n);
        let mean = |f: fn(&SampleResult) -> f64| {
            if ok.is_empty() {
                0.0
            } else {
                ok.iter().map(|r| f(r)).sum::<f64>() / ok.len() as f64
            }
        };
        let worst = |f: fn(&SampleResult) -> f64, max: bool| {
            ok.iter()
                .map(|r| f(r))
                .reduce(|a, b| if max { a.max(b) } else { a.min(b) })
                .unwrap_or(0.0)
        };
        // charge times of the charges that reached their target (a stalled one has none)
        let times: Vec<f64> = ok
            .iter()
            .filter(|r| r.end == "soc_target")
            .map(|r| r.charge_time_s)
            .collect();
        let t_mean = if times.is_empty() {
            0.0
        } else {
            times.iter().sum::<f64>() / times.len() as f64
        };
        let t_var = if times.len() > 1 {
            times.iter().map(|t| (t - t_mean).powi(2)).sum::<f64>() / (times.len() - 1) as f64
        } else {
            0.0
        };
        let mut phi: Vec<f64> = ok.iter().map(|r| r.min_anode_potential_v).collect();
        phi.sort_by(f64::total_cmp);
        candidates.push(CandidateSummary {
            candidate: label.clone(),
            samples: n,
            failed,
            incomplete: ok.iter().filter(|r| r.end != "soc_target").count(),
            violations,
            violation_probability: if n > 0 {
                violations as f64 / n as f64
            } else {
                0.0
            },
            violation_ci_low: lo,
            violation_ci_high: hi,
            anode_potential_violations: count("phi"),
            voltage_violations: count("U"),
            core_temperature_violations: count("T_c"),
            charge_time_mean_s: t_mean,
            charge_time_std_s: t_var.sqrt(),
            charge_time_ratio_to_nominal: if nominal_mpc_charge_time_s > 0.0 {
                t_mean / nominal_mpc_charge_time_s
            } else {
                0.0
            },
            min_anode_potential_worst_v: worst(|r| r.min_anode_potential_v, false),
            min_anode_potential_p01_v: quantile(&phi, 0.01),
            max_voltage_worst_v: worst(|r| r.max_voltage_v, true),
            max_core_temperature_worst_k: worst(|r| r.max_core_temperature_k, true),
            soc_end_mean: mean(|r| r.soc_end),
            soc_error_max_mean: mean(|r| r.soc_error_max),
            soc_error_max_worst: worst(|r| r.soc_error_max, true),
            anode_potential_error_max_worst_v: worst(|r| r.anode_potential_error_max_v, true),
            core_temperature_error_max_worst_k: worst(|r| r.core_temperature_error_max_k, true),
        });
    }
    Summary {
        nominal_mpc_charge_time_s,
        judge: spec.judge,
        candidates,
    }
}

/// The columns of `samples.csv`, in order.
pub const SAMPLE_COLUMNS: &[&str] = &[
    "sample",
    "candidate",
    "solid_diffusivity",
    "rate_constant",
    "film_resistance",
    "capacity",
    "r_in",
    "core_heat_capacity",
    "surface_heat_capacity",
    "ocv_shift_v",
    "initial_soc_error",
    "initial_temperature_error_k",
    "sensor_seed",
    "failure",
    "end",
    "charge_time_s",
    "soc_end",
    "estimated_soc_end",
    "min_anode_potential_v",
    "min_anode_potential_separator_v",
    "max_voltage_v",
    "max_core_temperature_k",
    "limits_broken",
    "soc_error_max",
    "anode_potential_error_max_v",
    "core_temperature_error_max_k",
    "controller_ms_median",
    "controller_ms_max",
    "estimator_ms_median",
    "estimator_ms_max",
    "step_ms_max",
    "step_cpu_ms_max",
];

/// Writes the rows as `samples.csv` text (floats in their shortest exact form: reading them
/// back gives the same numbers, so a merged summary is the same summary).
pub fn samples_csv(spec: &MonteCarloSpec, rows: &[SampleResult]) -> String {
    let mut w = csv::Writer::from_writer(vec![]);
    let _ = w.write_record(SAMPLE_COLUMNS);
    for r in rows {
        let m = &r.draw.mismatch;
        let mut v: Vec<String> = vec![r.draw.index.to_string(), r.candidate.clone()];
        v.extend(m.factors().iter().map(|(_, f)| f.to_string()));
        v.push(m.ocv_shift_v.to_string());
        v.push(r.draw.soc_error.to_string());
        v.push(r.draw.temperature_error_k.to_string());
        v.push(r.draw.sensor_seed.to_string());
        v.push(r.failure.clone());
        v.push(r.end.clone());
        for f in [
            r.charge_time_s,
            r.soc_end,
            r.estimated_soc_end,
            r.min_anode_potential_v,
            r.min_anode_potential_separator_v,
            r.max_voltage_v,
            r.max_core_temperature_k,
        ] {
            v.push(f.to_string());
        }
        v.push(r.limits_broken(&spec.judge).join(";"));
        for f in [
            r.soc_error_max,
            r.anode_potential_error_max_v,
            r.core_temperature_error_max_k,
            r.controller_ms_median,
            r.controller_ms_max,
            r.estimator_ms_median,
            r.estimator_ms_max,
            r.step_ms_max,
            r.step_cpu_ms_max,
        ] {
            v.push(f.to_string());
        }
        let _ = w.write_record(&v);
    }
    String::from_utf8(w.into_inner().unwrap_or_default()).unwrap_or_default()
}

/// Reads `samples.csv` text back; errors name the line and column.
pub fn parse_samples_csv(text: &str, origin: &str) -> Result<Vec<SampleResult>, Invalid> {
    let mut rd = csv::Reader::from_reader(text.as_bytes());
    let header: Vec<String> = rd
        .headers()
        .map_err(|e| Invalid::new(origin, e.to_string(), "a samples.csv"))?
        .iter()
        .map(str::to_string)
        .collect();
    if header != SAMPLE_COLUMNS {
        return Err(Invalid::new(
            origin,
            "another header",
            format!("the samples.csv columns {}", SAMPLE_COLUMNS.join(",")),
        ));
    }
    let mut rows = vec![];
    for (k, rec) in rd.records().enumerate() {
        let line = k + 2;
        let rec =
            rec.map_err(|e| Invalid::new(format!("{origin}:{line}"), e.to_string(), "CSV"))?;
        let f = |c: usize| -> Result<f64, Invalid> {
            match rec[c].parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(Invalid::new(
                    format!("{origin}:{line} {}", SAMPLE_COLUMNS[c]),
                    format!("{:?}", &rec[c]),
                    "a finite number",
                )),
            }
        };
        let int = |c: usize| -> Result<u64, Invalid> {
            rec[c].parse::<u64>().map_err(|_| {
                Invalid::new(
                    format!("{origin}:{line} {}", SAMPLE_COLUMNS[c]),
                    format!("{:?}", &rec[c]),
                    "a whole number",
                )
            })
        };
        let draw = Draw {
            index: int(0)? as usize,
            mismatch: Mismatch {
                solid_diffusivity: f(2)?,
                rate_constant: f(3)?,
                film_resistance: f(4)?,
                capacity: f(5)?,
                r_in: f(6)?,
                core_heat_capacity: f(7)?,
                surface_heat_capacity: f(8)?,
                ocv_shift_v: f(9)?,
            },
            soc_error: f(10)?,
            temperature_error_k: f(11)?,
            sensor_seed: int(12)?,
        };
        rows.push(SampleResult {
            draw,
            candidate: rec[1].to_string(),
            failure: rec[13].to_string(),
            end: rec[14].to_string(),
            charge_time_s: f(15)?,
            soc_end: f(16)?,
            estimated_soc_end: f(17)?,
            min_anode_potential_v: f(18)?,
            min_anode_potential_separator_v: f(19)?,
            max_voltage_v: f(20)?,
            max_core_temperature_k: f(21)?,
            soc_error_max: f(23)?,
            anode_potential_error_max_v: f(24)?,
            core_temperature_error_max_k: f(25)?,
            controller_ms_median: f(26)?,
            controller_ms_max: f(27)?,
            estimator_ms_median: f(28)?,
            estimator_ms_max: f(29)?,
            step_ms_max: f(30)?,
            step_cpu_ms_max: f(31)?,
        });
    }
    Ok(rows)
}

/// Checks that merged rows cover samples 0..n once per candidate (no shard missing or twice).
pub fn check_coverage(spec: &MonteCarloSpec, rows: &[SampleResult]) -> Result<(), Invalid> {
    if let Some(r) = rows
        .iter()
        .find(|r| !spec.candidates.contains(&r.candidate))
    {
        return Err(Invalid::new(
            "samples",
            format!("candidate {:?} (sample {})", r.candidate, r.draw.index),
            format!("the sweep's candidates {}", spec.candidates.join(", ")),
        ));
    }
    for label in &spec.candidates {
        let mut seen = vec![false; spec.samples];
        for r in rows.iter().filter(|r| &r.candidate == label) {
            let i = r.draw.index;
            if i >= spec.samples || seen[i] {
                return Err(Invalid::new(
                    "samples",
                    format!(
                        "sample {i} of {label} {}",
                        if i >= spec.samples {
                            "beyond the sweep"
                        } else {
                            "twice"
                        }
                    ),
                    format!("each of 0..{} once", spec.samples),
                ));
            }
            seen[i] = true;
        }
        if let Some(i) = seen.iter().position(|s| !s) {
            return Err(Invalid::new(
                "samples",
                format!("sample {i} of {label} missing"),
                format!("each of 0..{} once (a shard missing?)", spec.samples),
            ));
        }
    }
    Ok(())
}

/// The summary as CSV (one row per candidate; deterministic: no wall times).
pub fn summary_csv(s: &Summary) -> String {
    let mut out = String::from(
        "candidate,samples,failed,incomplete,violations,violation_probability,violation_ci_low,violation_ci_high,anode_potential_violations,voltage_violations,core_temperature_violations,charge_time_mean_s,charge_time_std_s,charge_time_ratio_to_nominal,nominal_mpc_charge_time_s,min_anode_potential_worst_v,min_anode_potential_p01_v,max_voltage_worst_v,max_core_temperature_worst_k,soc_end_mean,soc_error_max_mean,soc_error_max_worst,anode_potential_error_max_worst_v,core_temperature_error_max_worst_k\n",
    );
    for c in &s.candidates {
        out += &format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            c.candidate,
            c.samples,
            c.failed,
            c.incomplete,
            c.violations,
            c.violation_probability,
            c.violation_ci_low,
            c.violation_ci_high,
            c.anode_potential_violations,
            c.voltage_violations,
            c.core_temperature_violations,
            c.charge_time_mean_s,
            c.charge_time_std_s,
            c.charge_time_ratio_to_nominal,
            s.nominal_mpc_charge_time_s,
            c.min_anode_potential_worst_v,
            c.min_anode_potential_p01_v,
            c.max_voltage_worst_v,
            c.max_core_temperature_worst_k,
            c.soc_end_mean,
            c.soc_error_max_mean,
            c.soc_error_max_worst,
            c.anode_potential_error_max_worst_v,
            c.core_temperature_error_max_worst_k,
        );
    }
    out
}

/// "1 plant", "1000 plants".
pub fn plants(n: usize) -> String {
    format!("{n} plant{}", if n == 1 { "" } else { "s" })
}

/// The summary as a Markdown table for people (deterministic).
pub fn summary_md(spec: &MonteCarloSpec, s: &Summary) -> String {
    let j = &s.judge;
    let mut out = format!(
        "# Monte Carlo: {} at {} °C, SOC {} → {} %\n\nJudged limits: φ⁻ ≥ {} mV, U ≤ {} V, T_c ≤ {} °C. Nominal MPC (the model itself, perfect knowledge): {} s.\n\n",
        plants(spec.samples),
        num(spec.ambient_c),
        num(spec.soc_start * 100.0),
        num(spec.soc_target * 100.0),
        num(j.min_anode_potential_v * 1e3),
        num(j.max_voltage_v),
        num(j.max_core_temperature_k - 273.15),
        num(s.nominal_mpc_charge_time_s),
    );
    out += "| candidate | violation probability (95 % CI) | φ⁻ / U / T_c broken | failed | incomplete | charge time, s (vs nominal) | worst φ⁻, mV (1 % quantile) | worst U, V | worst T_c, °C | SOC error after 120 s, worst |\n|---|---|---|---|---|---|---|---|---|---|\n";
    for c in &s.candidates {
        out += &format!(
            "| {} | {:.2} % ({:.2}–{:.2} %) | {} / {} / {} | {} | {} | {:.0} ± {} ({:+.1} %) | {:.1} ({:.1}) | {:.4} | {:.2} | {:.2} % |\n",
            c.candidate,
            c.violation_probability * 100.0,
            c.violation_ci_low * 100.0,
            c.violation_ci_high * 100.0,
            c.anode_potential_violations,
            c.voltage_violations,
            c.core_temperature_violations,
            c.failed,
            c.incomplete,
            c.charge_time_mean_s,
            // one charge has no spread to show (the CSV's 0 is the estimator of it)
            if c.samples.saturating_sub(c.failed + c.incomplete) > 1 {
                format!("{:.0}", c.charge_time_std_s)
            } else {
                "—".into()
            },
            (c.charge_time_ratio_to_nominal - 1.0) * 100.0,
            c.min_anode_potential_worst_v * 1e3,
            c.min_anode_potential_p01_v * 1e3,
            c.max_voltage_worst_v,
            c.max_core_temperature_worst_k - 273.15,
            c.soc_error_max_worst * 100.0,
        );
    }
    out += &format!(
        "\nMismatch drawn uniformly: D_s ±{} %, k ±{} %, R_f ±{} %, capacity ±{} %, R_in ±{} %, C_core ±{} %, C_surface ±{} %, OCV ±{} mV; estimator start ±{} % SOC, ±{} K; sensors σ_U = {} mV, σ_T = {} K, current offset {} mA (σ {} mA), sample period {} s. Seed {}.\n",
        num(spec.mismatch.solid_diffusivity * 100.0),
        num(spec.mismatch.rate_constant * 100.0),
        num(spec.mismatch.film_resistance * 100.0),
        num(spec.mismatch.capacity * 100.0),
        num(spec.mismatch.r_in * 100.0),
        num(spec.mismatch.core_heat_capacity * 100.0),
        num(spec.mismatch.surface_heat_capacity * 100.0),
        num(spec.mismatch.ocv_shift_v * 1e3),
        num(spec.initial_soc_error * 100.0),
        num(spec.initial_temperature_error_k),
        num(spec.sensors.voltage.sigma * 1e3),
        num(spec.sensors.surface_temperature.sigma),
        num(spec.sensors.current.bias * 1e3),
        num(spec.sensors.current.sigma * 1e3),
        num(spec.sensors.sample_period_s),
        spec.seed,
    );
    out
}
