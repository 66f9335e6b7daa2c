//! The paper's study (§V) as data: scenarios, controllers, and a runner that returns results
//! with per-step controller timings. `fastcharge paper` runs them all.

use crate::closed_loop::{run, AmbientStep, ClosedLoopSpec, Environment};
use crate::control::cccv::Cccv;
use crate::control::mpc::{Mpc, MpcMode, MpcSettings};
use crate::control::pid::{ParallelPid, PidSettings};
use crate::control::schedule::{Pulse, Schedule};
use crate::control::{Action, Controller, Limits};
use crate::model::grid::GridSpec;
use crate::params::SideReactionSet;
pub use crate::run::StepTimes;
use crate::sim::SimulationResult;
use crate::{CellParameters, Model, Stepper, ThermalMode};
use serde::Serialize;

/// Which controller a run uses.
#[derive(Clone, Debug, Serialize)]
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

/// One run of the study.
#[derive(Clone, Debug, Serialize)]
pub struct Scenario {
    /// Group name (`ambient_20C`, `ageing_soh90`, `beta_sweep`, `characterisation`).
    pub scenario: String,
    /// Distinguishes runs of a group with the same controller (e.g. `beta10`).
    pub variant: String,
    pub controller: ControllerSpec,
    pub ambient_c: f64,
    pub soc_start: f64,
    pub soc_target: f64,
    pub capacity_fraction: f64,
    pub film_resistance_multiplier: f64,
    pub ambient_steps: Vec<AmbientStep>,
    /// The paper's charge time for this run where it gives one, s.
    pub paper_charge_time_s: Option<f64>,
    /// Side reactions for this run when the cell enables none (None: the cell's own setting;
    /// a cell that enables some — `--side-reactions sei` — keeps its own).
    pub side_reactions: Option<SideReactionSet>,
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
        }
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

/// Every run of `fastcharge paper`.
pub fn scenarios() -> Vec<Scenario> {
    let natural = Limits::default().max_r_out_k_per_w;
    let mut v = vec![];
    // §V, Fig. 5: CCCV 6 A / 15 A, PID and MPC at 20, 0 and 35 °C, 10 → 80 % SOC
    for (amb, paper) in [
        (
            20.0,
            [
                Some(16.6 * 60.0),
                None,
                Some(9.63 * 60.0),
                Some(9.08 * 60.0),
            ],
        ),
        (0.0, [None; 4]),
        (35.0, [None, None, Some(780.0), Some(628.0)]),
    ] {
        let name = format!("ambient_{amb:.0}C");
        let ctl = [
            ControllerSpec::Cccv {
                current_a: 6.0,
                r_out_k_per_w: natural,
            },
            ControllerSpec::Cccv {
                current_a: 15.0,
                r_out_k_per_w: natural,
            },
            ControllerSpec::Pid(PidSettings::default()),
            ControllerSpec::Mpc(MpcSettings::default()),
            ControllerSpec::Mpc(MpcSettings {
                mode: MpcMode::Rti,
                ..Default::default()
            }),
        ];
        for (k, c) in ctl.into_iter().enumerate() {
            let mut s = Scenario::new(&name, c, amb);
            s.paper_charge_time_s = paper.get(k).copied().flatten();
            v.push(s);
        }
    }
    // the PID gains exactly as printed (Table I), to document why the voltage loop is retuned
    v.push(Scenario::new(
        "ambient_20C",
        ControllerSpec::Pid(PidSettings::paper_table1()),
        20.0,
    ));
    // a PID that starts cooling only 1 K below the limit (the paper's "reactive" PID): how much
    // of the MPC's advantage is the PID's thermal target
    for amb in [20.0, 35.0] {
        let pid = PidSettings {
            core_temperature_target_k: 273.15 + 44.0,
            ..PidSettings::default()
        };
        let mut s = Scenario::new(&format!("ambient_{amb:.0}C"), ControllerSpec::Pid(pid), amb);
        s.variant = "target44C".into();
        v.push(s);
    }
    v.extend(degradation_scenarios());
    // Fig. 7: ageing at 20 °C with MPC
    for (q, rf) in [
        (1.0, 1.0),
        (0.95, 1.25),
        (0.9, 1.5),
        (0.85, 1.75),
        (0.8, 2.0),
    ] {
        let mut s = Scenario::new(
            &format!("ageing_soh{:.0}", q * 100.0),
            ControllerSpec::Mpc(MpcSettings::default()),
            20.0,
        );
        s.capacity_fraction = q;
        s.film_resistance_multiplier = rf;
        v.push(s);
    }
    // charge time against β (the smoothing weight, scaled increments)
    for beta in [0.1, 1.0, 10.0, 100.0] {
        let mut s = Scenario::new(
            "beta_sweep",
            ControllerSpec::Mpc(MpcSettings {
                beta,
                ..Default::default()
            }),
            20.0,
        );
        s.variant = format!("beta{beta}");
        v.push(s);
    }
    // Fig. 2: 1C charge at 25 °C; current steps at 30 % SOC; ambient steps to −20 / +60 °C with
    // forced convection at 70 % SOC
    let one_c = CellParameters::vtc5a().capacity.nominal_capacity_ah;
    let base = Action {
        current_a: one_c,
        r_out_k_per_w: natural,
    };
    let mut add = |variant: &str, pulses: Vec<Pulse>, steps: Vec<AmbientStep>| {
        let mut s = Scenario::new(
            "characterisation",
            ControllerSpec::Schedule { base, pulses },
            25.0,
        );
        s.variant = variant.into();
        s.soc_start = 0.0;
        s.soc_target = 0.9;
        s.ambient_steps = steps;
        v.push(s);
    };
    add("baseline", vec![], vec![]);
    for c in [2.0, 4.0, 6.0] {
        add(
            &format!("current{c:.0}C"),
            vec![Pulse {
                from_soc: 0.3,
                duration_s: 60.0,
                current_a: Some(c * one_c),
                r_out_k_per_w: None,
            }],
            vec![],
        );
    }
    for t in [-20.0, 60.0] {
        add(
            &format!("ambient{t:.0}C"),
            vec![Pulse {
                from_soc: 0.7,
                duration_s: 300.0,
                current_a: None,
                r_out_k_per_w: Some(Limits::default().min_r_out_k_per_w),
            }],
            vec![AmbientStep {
                from_soc: 0.7,
                duration_s: 300.0,
                ambient_k: t + 273.15,
            }],
        );
    }
    v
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
    let result = run(&mut plant, state, ctl.as_mut(), &spec)?.checked()?;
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
