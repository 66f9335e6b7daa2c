//! Simulation of charging protocols on the plant: the simulator owns time, applies the
//! protocol's inputs every control interval, records the outputs and stops with a reason.

use crate::error::{in_range, num, Error, Invalid};
use crate::integrate::{CellState, Stepper};
use crate::model::{Inputs, Outputs};
use crate::profile::{run_profile_sampled, Profile, ProfileRun, ProfileStop};
pub(crate) use crate::run::end_or_error;
pub use crate::run::{
    EndReason, Record, SimulationResult, Summary, DEFAULT_HORIZON_S, MAX_HORIZON_S, MAX_RECORDS,
};

/// What drives the current.
#[derive(Clone, Debug)]
pub enum Protocol {
    /// Constant current in A (> 0 charges).
    ConstantCurrent { current_a: f64 },
    /// Constant current until `voltage_v`, then the current that holds `voltage_v`.
    Cccv { current_a: f64, voltage_v: f64 },
    /// A measured or designed current profile, piecewise linear.
    Profile(Profile),
}

/// A simulation: initial condition, environment, protocol and stopping rules. SI units.
#[derive(Clone, Debug)]
pub struct SimulationSpec {
    pub soc_start: f64,
    pub ambient_k: f64,
    /// Initial cell temperature in K (default: ambient).
    pub initial_temperature_k: Option<f64>,
    pub r_out_k_per_w: f64,
    pub protocol: Protocol,
    /// Stop when the SOC reaches this fraction.
    pub until_soc: Option<f64>,
    /// Stop when the voltage reaches this (default the cell's maximum for constant current;
    /// CCCV and profiles stop only when it is given).
    pub until_voltage_v: Option<f64>,
    /// Stop after this many seconds (default [`DEFAULT_HORIZON_S`], for profiles too; a
    /// profile also ends with its last row).
    pub duration_s: Option<f64>,
    /// Control / output interval in s.
    pub dt_s: f64,
    /// CCCV ends when the CV current falls below this C-rate (1C = the cell's nominal capacity
    /// in A); default C/20.
    pub cv_cutoff_c_rate: f64,
    /// The CCCV current is only a bound (an experiment's hold: the voltage is the set point
    /// from the start); a bound the model cannot take for one interval goes to the CV phase
    /// instead of ending the run.
    pub cccv_current_is_bound: bool,
}

impl SimulationSpec {
    pub fn new(protocol: Protocol) -> Self {
        Self {
            soc_start: 0.1,
            ambient_k: 293.15,
            initial_temperature_k: None,
            r_out_k_per_w: 14.0,
            protocol,
            until_soc: None,
            until_voltage_v: None,
            duration_s: None,
            dt_s: 1.0,
            cv_cutoff_c_rate: 0.05,
            cccv_current_is_bound: false,
        }
    }

    /// The horizon: the given duration or the default one, s.
    pub fn horizon_s(&self) -> f64 {
        self.duration_s.unwrap_or(DEFAULT_HORIZON_S)
    }

    /// Checks the settings; the error names the field, value and range.
    pub fn validate(&self, stepper: &Stepper) -> Result<(), Invalid> {
        let p = &stepper.model.params;
        in_range("soc_start", self.soc_start, 0.0, 1.0)?;
        let amb = crate::model::AMBIENT_RANGE_K;
        in_range("ambient_k", self.ambient_k, *amb.start(), *amb.end())?;
        if let Some(t) = self.initial_temperature_k {
            in_range("initial_temperature_k", t, *amb.start(), *amb.end())?;
        }
        in_range(
            "r_out_k_per_w",
            self.r_out_k_per_w,
            p.thermal.r_out_min_k_per_w.min(0.01),
            1e4,
        )?;
        in_range("dt_s", self.dt_s, 1e-3, 3600.0)?;
        if let Some(s) = self.until_soc {
            in_range("until_soc", s, 0.0, 1.0)?;
            // a charge only rises to its target, a discharge only falls to it
            let charge = match &self.protocol {
                Protocol::ConstantCurrent { current_a } => Some(*current_a >= 0.0),
                Protocol::Cccv { .. } => Some(true),
                Protocol::Profile(_) => None,
            };
            match charge {
                Some(true) if s <= self.soc_start => {
                    return Err(Invalid::number(
                        "until_soc",
                        s,
                        format!("above soc_start = {} for a charge", num(self.soc_start)),
                    ))
                }
                Some(false) if s >= self.soc_start => {
                    return Err(Invalid::number(
                        "until_soc",
                        s,
                        format!("below soc_start = {} for a discharge", num(self.soc_start)),
                    ))
                }
                _ => {}
            }
        }
        if let Some(v) = self.until_voltage_v {
            in_range("until_voltage_v", v, 0.0, 10.0)?;
        }
        if let Some(d) = self.duration_s {
            // at most MAX_RECORDS records at this interval
            in_range(
                "duration_s",
                d,
                0.0,
                MAX_HORIZON_S.min(MAX_RECORDS * self.dt_s),
            )?;
        }
        // a profile runs for its own length unless the horizon is shorter
        let span = match &self.protocol {
            Protocol::Profile(p) => {
                let t = &p.time_s;
                (t[t.len() - 1] - t[0]).min(self.horizon_s())
            }
            _ => self.horizon_s(),
        };
        if span / self.dt_s > MAX_RECORDS {
            return Err(Invalid::number(
                if matches!(self.protocol, Protocol::Profile(_)) && self.duration_s.is_none() {
                    "profile time_s span"
                } else {
                    "duration_s"
                },
                span,
                format!(
                    "at most {} records: ≤ {} s at dt_s = {} s",
                    num(MAX_RECORDS),
                    num(MAX_RECORDS * self.dt_s),
                    num(self.dt_s)
                ),
            ));
        }
        in_range("cv_cutoff_c_rate", self.cv_cutoff_c_rate, 1e-4, 1.0)?;
        let imax = crate::integrate::MAX_CURRENT_A;
        match &self.protocol {
            Protocol::ConstantCurrent { current_a } => {
                in_range("current_a", *current_a, -imax, imax)?;
            }
            Protocol::Cccv {
                current_a,
                voltage_v,
            } => {
                let cutoff = self.cv_cutoff_a(stepper);
                if !(current_a.is_finite() && *current_a > cutoff && *current_a <= imax) {
                    return Err(Invalid::number(
                        "cccv current_a",
                        *current_a,
                        format!(
                            "({}, {}] A: above the CV cut-off {} A",
                            num(cutoff),
                            num(imax),
                            num(cutoff)
                        ),
                    ));
                }
                in_range(
                    "cccv voltage_v",
                    *voltage_v,
                    p.limits.min_voltage_v,
                    p.limits.max_voltage_v + 0.5,
                )?;
            }
            Protocol::Profile(pr) => {
                if let Some(&row) = pr.repeated_time_rows.first() {
                    return Err(Invalid::new(
                        "profile time_s",
                        format!("data row {row} repeats the previous row's time with another current"),
                        "strictly increasing times; write a step as two times, e.g. 100 and 100.001",
                    ));
                }
                if let Some((k, v)) = pr
                    .current_a
                    .iter()
                    .enumerate()
                    .find(|(_, v)| !(v.abs() <= imax))
                {
                    return Err(Invalid::number(
                        format!("profile current_a at row {}", k + 1),
                        *v,
                        format!("|I| ≤ {} A", num(imax)),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The CV cut-off current in A.
    pub fn cv_cutoff_a(&self, stepper: &Stepper) -> f64 {
        self.cv_cutoff_c_rate * stepper.model.params.capacity.nominal_capacity_ah
    }
}

/// A value a run stops at when it reaches it from the side it starts on (a charge stops when
/// the voltage rises to it, a discharge when it falls to it).
#[derive(Clone, Copy, Debug)]
struct Threshold {
    value: f64,
    rising: bool,
}

impl Threshold {
    fn reached(&self, y: f64) -> bool {
        if self.rising {
            y >= self.value
        } else {
            y <= self.value
        }
    }
}

/// The stop rules every protocol checks at every record.
#[derive(Clone, Copy, Debug, Default)]
struct StopRules {
    soc: Option<Threshold>,
    voltage: Option<Threshold>,
    /// The cell's voltage window [min, max] V: a profile without its own voltage stop stops
    /// at either end, as a cycler's safety limits do.
    window: Option<(f64, f64)>,
}

impl StopRules {
    fn check(&self, y: &Outputs) -> Option<EndReason> {
        if self.soc.is_some_and(|t| t.reached(y.soc)) {
            return Some(EndReason::SocTarget { soc: y.soc });
        }
        let v = y.voltage_v;
        let outside = self.window.is_some_and(|(lo, hi)| v <= lo || v >= hi);
        if outside || self.voltage.is_some_and(|t| t.reached(v)) {
            return Some(EndReason::VoltageLimit { voltage_v: v });
        }
        None
    }

    /// The rules of a run from its specification and its first outputs.
    fn of(spec: &SimulationSpec, stepper: &Stepper, first: &Outputs) -> Self {
        let lim = &stepper.model.params.limits;
        match &spec.protocol {
            Protocol::ConstantCurrent { current_a } => {
                let charge = *current_a >= 0.0;
                let default = if charge {
                    lim.max_voltage_v
                } else {
                    lim.min_voltage_v
                };
                Self {
                    soc: spec.until_soc.map(|value| Threshold {
                        value,
                        rising: charge,
                    }),
                    voltage: Some(Threshold {
                        value: spec.until_voltage_v.unwrap_or(default),
                        rising: charge,
                    }),
                    window: None,
                }
            }
            Protocol::Cccv { .. } => Self {
                soc: None, // the closed loop's own target
                voltage: spec.until_voltage_v.map(|value| Threshold {
                    value,
                    rising: true,
                }),
                window: None,
            },
            Protocol::Profile(_) => Self {
                soc: spec.until_soc.map(|value| Threshold {
                    value,
                    rising: first.soc < value,
                }),
                voltage: spec.until_voltage_v.map(|value| Threshold {
                    value,
                    rising: first.voltage_v < value,
                }),
                window: spec
                    .until_voltage_v
                    .is_none()
                    .then_some((lim.min_voltage_v, lim.max_voltage_v)),
            },
        }
    }
}

/// Runs the specification on the stepper's model. `interrupt` is asked between intervals
/// whether the caller wants to stop (a binding's Ctrl-C); `|| false` never stops.
pub fn simulate(stepper: &mut Stepper, spec: &SimulationSpec) -> Result<SimulationResult, Error> {
    simulate_interruptible(stepper, spec, &mut || false)
}

/// [`simulate`], asking `interrupt()` every record whether to stop (then the run ends with
/// [`EndReason::Interrupted`]).
pub fn simulate_interruptible(
    stepper: &mut Stepper,
    spec: &SimulationSpec,
    interrupt: &mut dyn FnMut() -> bool,
) -> Result<SimulationResult, Error> {
    spec.validate(stepper)?;
    let t0 = spec.initial_temperature_k.unwrap_or(spec.ambient_k);
    let mut state = stepper.initial_state(spec.soc_start, t0)?;
    run_validated(stepper, &mut state, spec, interrupt)
}

/// [`simulate_interruptible`] from `state` (its `soc_start` and initial temperature unused),
/// which is left at the run's end: the end of the plant's internal step in which the run
/// ended, at or just after the last record (a cycle's next step continues from it).
pub fn simulate_from(
    stepper: &mut Stepper,
    state: &mut CellState,
    spec: &SimulationSpec,
    interrupt: &mut dyn FnMut() -> bool,
) -> Result<SimulationResult, Error> {
    spec.validate(stepper)?;
    run_validated(stepper, state, spec, interrupt)
}

/// [`simulate_from`] for a specification already validated.
fn run_validated(
    stepper: &mut Stepper,
    state: &mut CellState,
    spec: &SimulationSpec,
    interrupt: &mut dyn FnMut() -> bool,
) -> Result<SimulationResult, Error> {
    if let Protocol::Profile(p) = &spec.protocol {
        return simulate_profile(stepper, state, spec, p, interrupt);
    }
    let u = Inputs {
        current_a: match spec.protocol {
            Protocol::ConstantCurrent { current_a } => current_a,
            _ => 0.0,
        },
        r_out_k_per_w: spec.r_out_k_per_w,
        ambient_k: spec.ambient_k,
    };
    let y = stepper.checked_outputs(&state.x, &u)?;
    let rules = StopRules::of(spec, stepper, &y);
    if let Protocol::ConstantCurrent { .. } = spec.protocol {
        let mut records = vec![Record::at(0.0, u.current_a, u.r_out_k_per_w, y)];
        if let Some(end) = rules.check(&y) {
            return Ok(SimulationResult::new(records, end));
        }
        let end = constant_current_dense(stepper, state, spec, &u, rules, &mut records, interrupt)?;
        return Ok(SimulationResult::new(records, end));
    }
    // CCCV: the closed loop with the CCCV controller on its own prediction model
    let Protocol::Cccv {
        current_a,
        voltage_v,
    } = spec.protocol
    else {
        unreachable!("profile and constant current handled above")
    };
    let predictor = stepper.clone();
    let mut ctl =
        crate::control::cccv::Cccv::new(current_a, voltage_v, spec.r_out_k_per_w, predictor)?;
    ctl.current_is_bound = spec.cccv_current_is_bound;
    let cl = crate::closed_loop::ClosedLoopSpec {
        environment: crate::closed_loop::Environment::constant(spec.ambient_k),
        soc_target: spec.until_soc.unwrap_or(crate::closed_loop::NO_SOC_TARGET),
        dt_s: spec.dt_s,
        max_duration_s: spec.horizon_s(),
        initial_action: crate::control::Action {
            current_a: 0.0,
            r_out_k_per_w: spec.r_out_k_per_w,
        },
    };
    let cutoff = spec.cv_cutoff_a(stepper);
    let default_horizon = spec.duration_s.is_none();
    let mut res = crate::closed_loop::run_from(stepper, state, &mut ctl, &cl, &mut |r| {
        if interrupt() {
            return Some(EndReason::Interrupted);
        }
        // the current falls below the CC current only in the CV phase
        if r.time_s > 0.0 && r.current_a < cutoff && r.current_a < current_a {
            return Some(EndReason::CvCurrentCutoff {
                current_a: r.current_a,
            });
        }
        rules.check(&r.outputs)
    })?;
    if let EndReason::Duration { limit_s, .. } = res.end {
        res.end = EndReason::Duration {
            limit_s,
            default_horizon,
        };
    }
    Ok(res)
}

/// Constant current with records every `dt_s` from the plant's dense output: the integrator
/// takes its own (larger) steps instead of restarting at every record.
fn constant_current_dense(
    stepper: &mut Stepper,
    state: &mut CellState,
    spec: &SimulationSpec,
    u: &Inputs,
    rules: StopRules,
    records: &mut Vec<Record>,
    interrupt: &mut dyn FnMut() -> bool,
) -> Result<EndReason, Error> {
    let dt = spec.dt_s;
    let max_t = spec.horizon_s();
    let mut t = 0.0;
    let mut end = None;
    while end.is_none() {
        if t >= max_t - 1e-9 {
            break;
        }
        if interrupt() {
            return Ok(EndReason::Interrupted);
        }
        // chunks of records (the observation times are a vector; an interrupt is
        // seen between chunks); the integrator stops at the end of the internal step in which
        // the run ends
        let n = crate::integrate::OBSERVATIONS_PER_CALL
            .min(((max_t - t) / dt).ceil().max(1.0) as usize);
        let obs: Vec<f64> = (1..=n).map(|k| (k as f64 * dt).min(max_t - t)).collect();
        let span = *obs.last().unwrap_or(&dt);
        let model = &stepper.model;
        let t_chunk = t;
        let mut observed_error = None;
        let r = stepper.plant.advance_observed(
            model,
            state,
            u,
            &crate::model::Ramp::default(),
            span,
            &obs,
            |tau, x| {
                let pt = model.point(x, u);
                // an observed instant outside the model's range ends the run with its error
                if let Err(e) = model.check(&pt) {
                    observed_error = Some(e);
                    return false;
                }
                let y = model.outputs(x, &pt);
                records.push(Record::at(t_chunk + tau, u.current_a, u.r_out_k_per_w, y));
                end = rules.check(&y);
                end.is_none()
            },
        );
        let r = match observed_error.take() {
            Some(e) => Err(e),
            None => r,
        };
        if let Err(e) = r {
            // keep the records up to the event (those after its last good step are dropped)
            return match end {
                Some(end) => Ok(end),
                None => end_or_error(e, records.len() > 1),
            };
        }
        t += span;
    }
    Ok(end.unwrap_or(EndReason::Duration {
        limit_s: max_t,
        default_horizon: spec.duration_s.is_none(),
    }))
}

/// A profile driven open loop: records at every profile row and every `dt_s` between rows
/// (from the plant's dense output), so that every stop rule is checked inside long rows too.
fn simulate_profile(
    stepper: &mut Stepper,
    state: &mut CellState,
    spec: &SimulationSpec,
    profile: &Profile,
    interrupt: &mut dyn FnMut() -> bool,
) -> Result<SimulationResult, Error> {
    let t_first = profile.time_s[0];
    let u0 = Inputs {
        current_a: profile.current_a[0],
        r_out_k_per_w: spec.r_out_k_per_w,
        ambient_k: spec.ambient_k,
    };
    let y0 = stepper.checked_outputs(&state.x, &u0)?;
    let rules = StopRules::of(spec, stepper, &y0);
    let opts = ProfileRun {
        r_out_k_per_w: spec.r_out_k_per_w,
        ambient_k: spec.ambient_k,
        sample_every_s: spec.dt_s,
        end_time_s: t_first + spec.horizon_s(),
    };
    let mut end = None;
    let (samples, how) = run_profile_sampled(stepper, state, profile, &opts, |s| {
        end = rules.check(&s.outputs);
        if end.is_none() && interrupt() {
            end = Some(EndReason::Interrupted);
        }
        end.is_some()
    });
    let records: Vec<Record> = samples
        .iter()
        .map(|s| Record::at(s.time_s, s.current_a, s.r_out_k_per_w, s.outputs))
        .collect();
    let end = match (end, how) {
        (Some(end), _) => end,
        (None, ProfileStop::Error(e)) => end_or_error(e, records.len() > 1)?,
        (None, ProfileStop::Horizon) => EndReason::Duration {
            limit_s: spec.horizon_s(),
            default_horizon: spec.duration_s.is_none(),
        },
        (None, _) => EndReason::ProfileEnd,
    };
    Ok(SimulationResult::new(records, end))
}
