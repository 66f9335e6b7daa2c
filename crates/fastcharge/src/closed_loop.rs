//! The closed-loop simulator: owns time. Every control interval the sensors read the plant,
//! the estimator turns the reading into an estimate, the controller turns the estimate into an
//! action (never seeing the plant's state), and the plant is stepped under it; estimator and
//! controller calls are timed and everything is recorded. Stops at the target SOC or with a
//! reason.

use crate::clock::StepClock;
use crate::control::{Action, ControlInfo, Controller};
use crate::error::{in_range, num, Error, Invalid};
use crate::estimate::{Estimator, Measurement, OpenLoop};
use crate::integrate::{CellState, Stepper};
use crate::model::{ModelError, Outputs};
use crate::run::{
    end_or_error, EndReason, EstimateRecord, Record, SimulationResult, MAX_HORIZON_S, MAX_RECORDS,
};
use crate::sensors::{SensorSpec, Sensors};
use serde::Serialize;

/// A step of the ambient temperature that starts when the SOC first reaches `from_soc`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AmbientStep {
    pub from_soc: f64,
    pub duration_s: f64,
    pub ambient_k: f64,
}

/// The cell's surroundings over a run.
#[derive(Clone, Debug, Serialize)]
pub struct Environment {
    pub ambient_k: f64,
    pub steps: Vec<AmbientStep>,
}

impl Environment {
    pub fn constant(ambient_k: f64) -> Self {
        Self {
            ambient_k,
            steps: vec![],
        }
    }
}

/// What to run.
#[derive(Clone, Debug)]
pub struct ClosedLoopSpec {
    pub environment: Environment,
    /// Stop when the SOC reaches this fraction.
    pub soc_target: f64,
    /// Control interval in s (the paper: 1 s).
    pub dt_s: f64,
    /// Give up after this long, s.
    pub max_duration_s: f64,
    /// The action "applied" before the first interval (the charger at rest).
    pub initial_action: Action,
}

impl ClosedLoopSpec {
    /// Checks the settings; the error names the field, value and range.
    pub fn validate(&self) -> Result<(), Invalid> {
        in_range("soc_target", self.soc_target, 0.0, NO_SOC_TARGET)?;
        in_range("dt_s", self.dt_s, 1e-3, 3600.0)?;
        in_range(
            "max_duration_s",
            self.max_duration_s,
            0.0,
            MAX_HORIZON_S.min(MAX_RECORDS * self.dt_s),
        )?;
        let amb = crate::model::AMBIENT_RANGE_K;
        in_range(
            "ambient_k",
            self.environment.ambient_k,
            *amb.start(),
            *amb.end(),
        )?;
        for (k, s) in self.environment.steps.iter().enumerate() {
            in_range(
                &format!("ambient_steps[{k}].ambient_k"),
                s.ambient_k,
                *amb.start(),
                *amb.end(),
            )?;
            in_range(
                &format!("ambient_steps[{k}].from_soc"),
                s.from_soc,
                0.0,
                1.0,
            )?;
            in_range(
                &format!("ambient_steps[{k}].duration_s"),
                s.duration_s,
                0.0,
                MAX_HORIZON_S,
            )?;
        }
        Ok(())
    }
}

/// A SOC target no charge reaches (the largest allowed): a loop that should end by its own
/// rule only (a CCCV's cut-off current on an aged cell, whose SOC at the voltage limit is
/// below 100 %) uses it.
pub const NO_SOC_TARGET: f64 = 1.5;

/// How long a closed loop may apply no current before it ends as stalled, s.
pub const STALL_S: f64 = 600.0;

/// Runs `controller` on the plant from `state` until the target SOC, the horizon or an event.
pub fn run(
    plant: &mut Stepper,
    state: CellState,
    controller: &mut dyn Controller,
    spec: &ClosedLoopSpec,
) -> Result<SimulationResult, Error> {
    run_observed(plant, state, controller, spec, &mut |_| None)
}

/// [`run`], offering every new record to `observe`, which may end the run with a reason (a
/// protocol's own stop rule, a binding's interrupt).
pub fn run_observed(
    plant: &mut Stepper,
    mut state: CellState,
    controller: &mut dyn Controller,
    spec: &ClosedLoopSpec,
    observe: &mut dyn FnMut(&Record) -> Option<EndReason>,
) -> Result<SimulationResult, Error> {
    run_from(plant, &mut state, controller, spec, observe)
}

/// [`run_observed`] from `state`, which is left at the run's end (a cycle's next step
/// continues from it). The controller sees the plant through ideal sensors and the open-loop
/// virtual sensor started at the plant's own state (the paper's setting).
pub fn run_from(
    plant: &mut Stepper,
    state: &mut CellState,
    controller: &mut dyn Controller,
    spec: &ClosedLoopSpec,
    observe: &mut dyn FnMut(&Record) -> Option<EndReason>,
) -> Result<SimulationResult, Error> {
    let mut sensors = Sensors::new(SensorSpec::default())?;
    let mut estimator = OpenLoop::new(plant.clone(), state.clone());
    let bms = Bms {
        sensors: &mut sensors,
        estimator: &mut estimator,
        controller,
    };
    run_with(plant, state, bms, spec, observe)
}

/// What sees the plant: its sensors, the estimator that reads them and the controller that
/// reads the estimate.
pub struct Bms<'a> {
    pub sensors: &'a mut Sensors,
    pub estimator: &'a mut dyn Estimator,
    pub controller: &'a mut dyn Controller,
}

/// The closed loop plant → sensors → estimator → controller from `state` (left at the run's
/// end). The run stops when the *estimated* SOC reaches the target (a charger knows no other);
/// the records hold the plant's truth beside the measurement and the estimate.
pub fn run_with(
    plant: &mut Stepper,
    state: &mut CellState,
    bms: Bms<'_>,
    spec: &ClosedLoopSpec,
    observe: &mut dyn FnMut(&Record) -> Option<EndReason>,
) -> Result<SimulationResult, Error> {
    let Bms {
        sensors,
        estimator,
        controller,
    } = bms;
    spec.validate()?;
    let mut t = 0.0;
    let mut last = spec.initial_action;
    let mut started: Vec<Option<f64>> = vec![None; spec.environment.steps.len()];
    let ambient_at = |t: f64, soc: f64, started: &mut Vec<Option<f64>>| {
        let mut a = spec.environment.ambient_k;
        for (k, s) in spec.environment.steps.iter().enumerate() {
            if started[k].is_none() && soc >= s.from_soc {
                started[k] = Some(t);
            }
            if let Some(t0) = started[k] {
                if t < t0 + s.duration_s {
                    a = s.ambient_k;
                }
            }
        }
        a
    };
    let u0 = last.inputs(spec.environment.ambient_k);
    let mut y = plant.checked_outputs(&state.x, &u0)?;
    // a charge to a target it already holds is a caller's mistake, not a zero-second run
    if y.soc >= spec.soc_target {
        return Err(Error::Invalid(Invalid::number(
            "soc_target",
            spec.soc_target,
            format!("above the initial SOC {} (a charge)", num(y.soc)),
        )));
    }
    // the ambient of the interval that starts now (the environment follows the true SOC)
    let mut ambient_k = ambient_at(t, y.soc, &mut started);
    let read = |sensors: &mut Sensors, t: f64, y: &Outputs, last: &Action, amb: f64| {
        let r = sensors.read(t, y, &last.inputs(amb));
        Measurement::new(t, &r, *last)
    };
    let mut m = read(sensors, t, &y, &last, ambient_k);
    let mut records: Vec<Record> = Vec::new();
    let (mut info, mut ctl_ms) = (ControlInfo::default(), (0.0, 0.0));
    let mut idle_since: Option<f64> = None;
    let end = loop {
        let clock = StepClock::start();
        let e = match estimator.update(&m) {
            Ok(e) => e,
            Err(err) => {
                let end = end_or_error(err, !records.is_empty())?;
                // the plant's last interval is recorded (its extremes count) with the last
                // estimate the estimator gave
                if let Some(prev) = records.last().map(|r| r.estimate) {
                    records.push(Record {
                        controller_ms: ctl_ms.0,
                        controller_cpu_ms: ctl_ms.1,
                        estimate: prev,
                        ..Record::at(t, last.current_a, last.r_out_k_per_w, y)
                    });
                }
                break match end {
                    EndReason::ModelEvent { message } => EndReason::ModelEvent {
                        message: format!("estimator {}: {message}", estimator.name()),
                    },
                    end => end,
                };
            }
        };
        let est_ms = clock.ms();
        let rec = Record {
            controller_ms: ctl_ms.0,
            controller_cpu_ms: ctl_ms.1,
            softened: info.softened,
            qp_solves: info.qp_solves as u32,
            fallback: info.fallback,
            unchecked_warm_start: info.unchecked_warm_start,
            estimate: EstimateRecord::of(e, est_ms),
            ..Record::at(t, last.current_a, last.r_out_k_per_w, y)
        };
        records.push(rec);
        if t > 0.0 {
            if let Some(end) = observe(&rec) {
                break end;
            }
            // a controller that applies nothing for long will not reach the target
            if last.current_a.abs() < 1e-9 {
                let since = *idle_since.get_or_insert(t - spec.dt_s);
                if t - since >= STALL_S {
                    break EndReason::Stalled { seconds: t - since };
                }
            } else {
                idle_since = None;
            }
        }
        if e.outputs.soc >= spec.soc_target {
            break EndReason::SocTarget { soc: e.outputs.soc };
        }
        if t >= spec.max_duration_s {
            break EndReason::Duration {
                limit_s: spec.max_duration_s,
                default_horizon: false,
            };
        }
        let clock = StepClock::start();
        let r = controller.control(e, spec.dt_s);
        ctl_ms = clock.ms();
        // the controller's own prediction failing: a physical end of the cell's range ends
        // the run with the reason; a prediction outside the model's range is an error
        let action;
        (action, info) = match r {
            Ok(v) => v,
            Err(e) => match end_or_error(e, records.len() > 1)? {
                EndReason::ModelEvent { message } => {
                    break EndReason::ModelEvent {
                        message: format!("controller {}: {message}", controller.name()),
                    }
                }
                end => break end,
            },
        };
        if !(action.current_a.is_finite()
            && action.r_out_k_per_w.is_finite()
            && action.r_out_k_per_w > 0.0)
        {
            return Err(Error::Model(ModelError::Solver(format!(
                "controller {} returned a non-finite action {action:?} at t = {} s",
                controller.name(),
                num(t)
            ))));
        }
        let u = action.inputs(ambient_k);
        match plant.step(state, &u, spec.dt_s) {
            Ok((s, yy)) => {
                *state = s;
                y = yy;
            }
            Err(e) => break end_or_error(e, records.len() > 1)?,
        }
        t += spec.dt_s;
        last = action;
        ambient_k = ambient_at(t, y.soc, &mut started);
        m = read(sensors, t, &y, &last, ambient_k);
    };
    Ok(SimulationResult::new(records, end))
}
