//! The paper's study (§V) as data: scenarios, controllers, and a runner that returns results
//! with per-step controller timings. `fastcharge paper` runs them all.

use crate::closed_loop::{run, AmbientStep, ClosedLoopSpec, Environment};
use crate::control::cccv::Cccv;
use crate::control::mpc::{Mpc, MpcMode, MpcSettings};
use crate::control::pid::{ParallelPid, PidSettings};
use crate::control::schedule::{Pulse, Schedule};
use crate::control::{Action, Controller, Limits};
use crate::error::Invalid;
use crate::model::grid::GridSpec;
use crate::params::SideReactionSet;
pub use crate::run::StepTimes;
use crate::sim::SimulationResult;
use crate::{CellParameters, Model, Stepper, ThermalMode};
use serde::{Deserialize, Serialize};

/// Which controller a run uses (in a scenario file: `type = "cccv" | "pid" | "mpc" |
/// "schedule"` with its settings beside; PID and MPC settings not given take their defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ControllerSpec {
    /// CCCV at this current, 4.2 V, fixed R_out (natural convection unless stated).
    Cccv {
        current_a: f64,
        r_out_k_per_w: f64,
    },
    Pid(PidSettings),
    Mpc(MpcSettings),
    /// Open-loop base action with pulses (system characterisation).
    Schedule {
        base: Action,
        pulses: Vec<Pulse>,
    },
}

impl ControllerSpec {
    /// The limits the controller keeps (the defaults for CCCV and schedules).
    pub fn limits(&self) -> Limits {
        match self {
            ControllerSpec::Pid(s) => s.limits,
            ControllerSpec::Mpc(s) => s.limits,
            _ => Limits::default(),
        }
    }

    pub fn label(&self) -> String {
        match self {
            ControllerSpec::Cccv { current_a, .. } => format!("CCCV-{current_a:.0}A"),
            ControllerSpec::Pid(s) if *s == PidSettings::paper_table1() => "PID-Table-I".into(),
            ControllerSpec::Pid(_) => "PID".into(),
            ControllerSpec::Mpc(s) if s.mode == MpcMode::Rti => "MPC-RTI".into(),
            ControllerSpec::Mpc(_) => "MPC".into(),
            ControllerSpec::Schedule { .. } => "schedule".into(),
        }
    }
}

/// One run of the study (a `[[scenario]]` of a scenario file; fields not given take the
/// defaults of [`Scenario::new`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Group name (`ambient_20C`, `ageing_soh90`, `beta_sweep`, `characterisation`).
    pub scenario: String,
    /// Distinguishes runs of a group with the same controller (e.g. `beta10`).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub variant: String,
    pub controller: ControllerSpec,
    /// Ambient (coolant) temperature, °C; the cell starts at it.
    pub ambient_c: f64,
    #[serde(default = "defaults::soc_start")]
    pub soc_start: f64,
    #[serde(default = "defaults::soc_target")]
    pub soc_target: f64,
    /// Ageing: the fraction of the capacity left and the factor on the anode film resistance.
    #[serde(default = "defaults::one")]
    pub capacity_fraction: f64,
    #[serde(default = "defaults::one")]
    pub film_resistance_multiplier: f64,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ambient_steps: Vec<AmbientStep>,
    /// The paper's charge time for this run where it gives one, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper_charge_time_s: Option<f64>,
    /// Side reactions for this run when the cell enables none (None: the cell's own setting;
    /// a cell that enables some — `--side-reactions sei` — keeps its own).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub side_reactions: Option<SideReactionSet>,
    /// What the controller sees: the sensors (default ideal) and the estimator (default the
    /// paper's open-loop virtual sensor, started at the plant's state).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensors: Option<crate::sensors::SensorSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimator: Option<crate::estimate::EstimatorSpec>,
}

mod defaults {
    pub fn soc_start() -> f64 {
        0.1
    }
    pub fn soc_target() -> f64 {
        0.8
    }
    pub fn one() -> f64 {
        1.0
    }
}

impl Scenario {
    /// A scenario from 10 to 80 % SOC on the fresh cell, no ambient step, no side reactions.
    pub fn new(scenario: &str, controller: ControllerSpec, ambient_c: f64) -> Self {
        Self {
            scenario: scenario.into(),
            variant: String::new(),
            controller,
            ambient_c,
            soc_start: 0.1,
            soc_target: 0.8,
            capacity_fraction: 1.0,
            film_resistance_multiplier: 1.0,
            ambient_steps: vec![],
            paper_charge_time_s: None,
            side_reactions: None,
            sensors: None,
            estimator: None,
        }
    }

    /// Checks the run's own values (the controller's settings are checked when it is built).
    pub fn validate(&self) -> Result<(), Invalid> {
        use crate::error::in_range;
        // names become file names (runs/<id>.csv) and CSV cells: a plain word only
        for (field, v) in [("scenario", &self.scenario), ("variant", &self.variant)] {
            let ok = v
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "_-.+".contains(c))
                && !v.contains("..")
                && v.len() <= 64;
            if !ok || (field == "scenario" && v.is_empty()) {
                return Err(Invalid::new(
                    field,
                    format!("{v:?}"),
                    "a name of letters, digits, _ - . + (at most 64; no path)",
                ));
            }
        }
        let amb = crate::model::AMBIENT_MIN_C..=crate::model::AMBIENT_MAX_C;
        in_range("ambient_c", self.ambient_c, *amb.start(), *amb.end())?;
        in_range("soc_start", self.soc_start, 0.0, 1.0)?;
        in_range("soc_target", self.soc_target, self.soc_start, 1.0)?;
        in_range("capacity_fraction", self.capacity_fraction, 0.5, 1.0)?;
        in_range(
            "film_resistance_multiplier",
            self.film_resistance_multiplier,
            1.0,
            10.0,
        )?;
        for (k, a) in self.ambient_steps.iter().enumerate() {
            in_range(
                &format!("ambient_steps[{k}].from_soc"),
                a.from_soc,
                0.0,
                1.0,
            )?;
            in_range(
                &format!("ambient_steps[{k}].duration_s"),
                a.duration_s,
                0.0,
                1e6,
            )?;
            let k_range = crate::model::AMBIENT_RANGE_K;
            in_range(
                &format!("ambient_steps[{k}].ambient_k"),
                a.ambient_k,
                *k_range.start(),
                *k_range.end(),
            )?;
        }
        Ok(())
    }

    /// File-name stem `<scenario>_<controller>[_<variant>]`.
    pub fn id(&self) -> String {
        let mut s = format!("{}_{}", self.scenario, self.controller.label());
        if !self.variant.is_empty() {
            s.push('_');
            s.push_str(&self.variant);
        }
        s
    }
}

/// The degradation study: the Fig. 5 protocols again at 20, 0 and 35 °C with SEI growth and
/// lithium plating on (O'Kane 2022's kinetics on the VTC5A), plus the MPC with a 20 mV
/// anode-potential margin instead of 45 mV and the MPC holding 45 mV at the separator
/// interface instead of the x-average: what each protocol costs the cell per charge.
pub fn degradation_scenarios() -> Vec<Scenario> {
    let natural = Limits::default().max_r_out_k_per_w;
    let mut v = vec![];
    for amb in [20.0, 0.0, 35.0] {
        let name = format!("degradation_{amb:.0}C");
        let mpc = |limits: Limits| {
            ControllerSpec::Mpc(MpcSettings {
                limits,
                ..Default::default()
            })
        };
        let pid = |limits: Limits| {
            ControllerSpec::Pid(PidSettings {
                limits,
                ..Default::default()
            })
        };
        let margin20 = Limits {
            min_anode_potential_v: 0.020,
            ..Limits::default()
        };
        let separator = Limits {
            anode_potential_at: crate::control::AnodePotentialAt::Separator,
            ..Limits::default()
        };
        for (c, variant) in [
            (
                ControllerSpec::Cccv {
                    current_a: 6.0,
                    r_out_k_per_w: natural,
                },
                "",
            ),
            (
                ControllerSpec::Cccv {
                    current_a: 15.0,
                    r_out_k_per_w: natural,
                },
                "",
            ),
            (pid(Limits::default()), ""),
            (mpc(Limits::default()), ""),
            (pid(margin20), "phi20mV"),
            (mpc(margin20), "phi20mV"),
            (mpc(separator), "separator45mV"),
        ] {
            let mut s = Scenario::new(&name, c, amb);
            s.variant = variant.into();
            s.side_reactions = Some(SideReactionSet::ALL);
            v.push(s);
        }
    }
    v
}

/// The paper's runs: the built-in scenario file ([`BUILTIN_SCENARIOS`]).
pub fn scenarios() -> Vec<Scenario> {
    ScenarioFile::parse(BUILTIN_SCENARIOS, "scenarios/paper.toml")
        .expect("the built-in scenario file parses (tested)")
        .scenarios
}

/// A scenario file: optionally the cell and grid, and its `[[scenario]]` runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// A built-in set name or a TOML parameter file (relative to the scenario file); the
    /// command line's `--cell` when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cell: Option<String>,
    /// `converged`, `paper`, `tum` or NR,NXN,NXS,NXP; the command line's when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid: Option<String>,
    #[serde(rename = "scenario")]
    pub scenarios: Vec<Scenario>,
}

impl ScenarioFile {
    /// Reads and checks a scenario file's text; errors name the origin, the line and the
    /// field (an unknown key, a value out of range, `scenario[i].…`).
    pub fn parse(text: &str, origin: &str) -> Result<Self, Invalid> {
        let f: Self = toml::from_str(text).map_err(|e| {
            Invalid::new(
                origin.to_string(),
                e.message().trim(),
                match e.span() {
                    Some(sp) => format!(
                        "a scenario file (at line {})",
                        text[..sp.start.min(text.len())].matches('\n').count() + 1
                    ),
                    None => "a scenario file".to_string(),
                },
            )
        })?;
        if f.scenarios.is_empty() {
            return Err(Invalid::new(
                origin,
                "no [[scenario]]",
                "at least one scenario",
            ));
        }
        for (k, sc) in f.scenarios.iter().enumerate() {
            sc.validate().map_err(|e| Invalid {
                field: format!("{origin}: scenario[{k}].{}", e.field),
                ..e
            })?;
            // each run has its own file: ids are unique
            if let Some(j) = f.scenarios[..k].iter().position(|o| o.id() == sc.id()) {
                return Err(Invalid::new(
                    format!("{origin}: scenario[{k}]"),
                    sc.id(),
                    format!("an id (scenario_controller_variant) unlike scenario[{j}]'s: give a variant"),
                ));
            }
        }
        Ok(f)
    }

    /// The file's TOML text.
    pub fn to_toml(&self) -> Result<String, Invalid> {
        toml::to_string(self).map_err(|e| Invalid::new("scenarios", e, "a serialisable set"))
    }
}

/// The built-in scenario file: the paper's study as data.
pub const BUILTIN_SCENARIOS: &str = include_str!("../scenarios/paper.toml");

/// A finished run.
#[derive(Clone, Debug)]
pub struct RunResult {
    pub scenario: Scenario,
    pub result: SimulationResult,
    pub step_ms: StepTimes,
    /// Mean QPs per control step (SQP iterations for the MPC).
    pub qp_solves_mean: f64,
    /// Steps where the SQP stopped at its iteration cap before the step tolerance.
    pub sqp_capped_steps: usize,
}

/// Builds the controller of a scenario on its own prediction model `model`.
pub fn controller(
    spec: &ControllerSpec,
    model: &Stepper,
) -> Result<Box<dyn Controller>, crate::Error> {
    let predictor = || model.clone();
    Ok(match spec {
        ControllerSpec::Cccv {
            current_a,
            r_out_k_per_w,
        } => Box::new(Cccv::new(
            *current_a,
            Limits::default().max_voltage_v,
            *r_out_k_per_w,
            predictor(),
        )?),
        ControllerSpec::Pid(s) => Box::new(ParallelPid::new(*s)?),
        ControllerSpec::Mpc(s) => Box::new(Mpc::new(*s, predictor())?),
        ControllerSpec::Schedule { base, pulses } => Box::new(Schedule::new(*base, pulses.clone())),
    })
}

/// Runs one scenario on the cell `params` (aged as the scenario says) with the plant `grid`.
pub fn run_scenario(
    params: &CellParameters,
    grid: GridSpec,
    s: &Scenario,
) -> Result<RunResult, crate::Error> {
    let mut p = params.clone();
    if let Some(sr) = s.side_reactions {
        if !p.side_reactions.enabled.any() {
            p.side_reactions.enabled = sr;
        }
    }
    p.ageing.capacity_fraction = s.capacity_fraction;
    p.ageing.film_resistance_multiplier = s.film_resistance_multiplier;
    let mut plant = Stepper::new(Model::new(p, grid, ThermalMode::TwoNode)?);
    let amb = s.ambient_c + 273.15;
    let state = plant.initial_state(s.soc_start, amb)?;
    let mut ctl = controller(&s.controller, &plant)?;
    let spec = ClosedLoopSpec {
        environment: Environment {
            ambient_k: amb,
            steps: s.ambient_steps.clone(),
        },
        soc_target: s.soc_target,
        dt_s: 1.0,
        max_duration_s: 4.0 * 3600.0,
        initial_action: Action {
            current_a: 0.0,
            r_out_k_per_w: Limits::default().max_r_out_k_per_w,
        },
    };
    let result = if s.sensors.is_none() && s.estimator.is_none() {
        run(&mut plant, state, ctl.as_mut(), &spec)?.checked()?
    } else {
        // the loop through the scenario's sensors and estimator (on the plant's own model)
        let sensor_spec = s.sensors.unwrap_or_default();
        let mut sensors = crate::sensors::Sensors::new(sensor_spec)?;
        let guess = crate::estimate::InitialGuess {
            soc: s.soc_start,
            temperature_k: amb,
        };
        let mut estimator = crate::estimate::build(
            &s.estimator.unwrap_or_default(),
            plant.clone(),
            guess,
            &sensor_spec,
        )?;
        let bms = crate::closed_loop::Bms {
            sensors: &mut sensors,
            estimator: estimator.as_mut(),
            controller: ctl.as_mut(),
        };
        let mut state = state;
        crate::closed_loop::run_with(&mut plant, &mut state, bms, &spec, &mut |_| None)?
            .checked()?
    };
    let ms: Vec<f64> = result
        .records
        .iter()
        .skip(1)
        .map(|r| r.controller_ms)
        .collect();
    let qp: Vec<u32> = result.records.iter().skip(1).map(|r| r.qp_solves).collect();
    let qp_solves_mean = qp.iter().map(|&q| q as f64).sum::<f64>() / qp.len().max(1) as f64;
    let sqp_capped_steps = match &s.controller {
        ControllerSpec::Mpc(m) if m.mode == MpcMode::Sqp => qp
            .iter()
            .filter(|&&q| q as usize >= m.sqp_max_iterations)
            .count(),
        _ => 0,
    };
    Ok(RunResult {
        scenario: s.clone(),
        step_ms: StepTimes::of(&ms),
        qp_solves_mean,
        sqp_capped_steps,
        result,
    })
}
