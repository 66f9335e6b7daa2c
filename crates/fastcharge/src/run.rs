//! What a run leaves behind: its records (one per instant, the columns' source), why it
//! ended, its summary and its controller's step timings, and the limits every run keeps. The
//! simulator (`sim`), the closed loop (`closed_loop`), the study and cycling all produce
//! these; none of them needs the others to read a result.

use crate::error::{num, Error};
use crate::model::{ModelError, Outputs};
use serde::Serialize;

/// Horizon of a run that names none, s (two days: far beyond any charge, short enough that a
/// charge that cannot end — zero current, say — ends with this named reason).
pub const DEFAULT_HORIZON_S: f64 = 48.0 * 3600.0;

/// Longest horizon a run may ask for, s (30 days).
pub const MAX_HORIZON_S: f64 = 30.0 * 86400.0;

/// Most records a run may produce (horizon / interval): bounds a run's memory (≈ 150 MB).
pub const MAX_RECORDS: f64 = 1e6;

/// One recorded instant.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Record {
    pub time_s: f64,
    /// Current applied over the interval that ends here, A.
    pub current_a: f64,
    pub r_out_k_per_w: f64,
    pub outputs: Outputs,
    /// Wall time of the controller call that chose this interval's inputs, ms (0 open loop).
    pub controller_ms: f64,
    /// The same call's thread CPU time, ms ([`crate::clock`]: without preemption).
    pub controller_cpu_ms: f64,
    /// The controller softened an output constraint for this interval.
    pub softened: bool,
    /// QPs the controller solved for this interval (MPC SQP iterations; 0 otherwise).
    pub qp_solves: u32,
    /// The optimiser failed and the controller applied its safe fallback action.
    pub fallback: bool,
    /// The MPC applied its warm start although its line search accepted no step.
    pub unchecked_warm_start: bool,
    /// Lithium lost to SEI and to plating at the run's start, A h (the columns report the
    /// losses since then; set by [`SimulationResult::new`]).
    pub loss_at_start_ah: [f64; 2],
    /// What the sensors read and the estimator believed at this instant.
    pub estimate: EstimateRecord,
}

/// The BMS's view of one instant: the sensors' reading and the estimator's belief. Without an
/// estimator (open-loop runs) both are the truth.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct EstimateRecord {
    pub measured_voltage_v: f64,
    pub measured_surface_temperature_k: f64,
    pub measured_current_a: f64,
    pub soc: f64,
    pub anode_potential_v: f64,
    pub core_temperature_k: f64,
    /// 1σ of the estimated core temperature, K (0 without a covariance).
    pub core_temperature_std_k: f64,
    /// 1σ of the estimated anode potential, V (0 without a covariance).
    pub anode_potential_std_v: f64,
    /// Wall time of the estimator's update, ms.
    pub estimator_ms: f64,
    /// Its thread CPU time, ms.
    pub estimator_cpu_ms: f64,
}

impl EstimateRecord {
    /// The truth as its own estimate (a run without sensors or estimator).
    pub fn exact(current_a: f64, y: &Outputs) -> Self {
        Self {
            measured_voltage_v: y.voltage_v,
            measured_surface_temperature_k: y.surface_temperature_k,
            measured_current_a: current_a,
            soc: y.soc,
            anode_potential_v: y.anode_potential_v,
            core_temperature_k: y.core_temperature_k,
            core_temperature_std_k: 0.0,
            anode_potential_std_v: 0.0,
            estimator_ms: 0.0,
            estimator_cpu_ms: 0.0,
        }
    }

    /// An estimator's estimate and the measurement it used.
    /// The estimate with the update's (wall, CPU) time in ms.
    pub fn of(e: &crate::estimate::Estimate, (estimator_ms, estimator_cpu_ms): (f64, f64)) -> Self {
        let m = &e.measurement;
        Self {
            measured_voltage_v: m.voltage_v,
            measured_surface_temperature_k: m.surface_temperature_k,
            measured_current_a: m.current_a,
            soc: e.outputs.soc,
            anode_potential_v: e.outputs.anode_potential_v,
            core_temperature_k: e.outputs.core_temperature_k,
            core_temperature_std_k: e.std.core_temperature_k,
            anode_potential_std_v: e.std.anode_potential_v,
            estimator_ms,
            estimator_cpu_ms,
        }
    }
}

impl Record {
    /// A record without controller diagnostics (open loop, or the first instant).
    pub fn at(time_s: f64, current_a: f64, r_out_k_per_w: f64, outputs: Outputs) -> Self {
        Self {
            time_s,
            current_a,
            r_out_k_per_w,
            outputs,
            controller_ms: 0.0,
            controller_cpu_ms: 0.0,
            softened: false,
            qp_solves: 0,
            fallback: false,
            unchecked_warm_start: false,
            loss_at_start_ah: [0.0; 2],
            estimate: EstimateRecord::exact(current_a, &outputs),
        }
    }

    /// Lithium lost to SEI since the run's start, A h.
    pub fn capacity_loss_sei_ah(&self) -> f64 {
        self.outputs.sei_loss_ah - self.loss_at_start_ah[0]
    }

    /// Lithium lost to plating (plated + dead) since the run's start, A h.
    pub fn capacity_loss_plating_ah(&self) -> f64 {
        self.outputs.plating_loss_ah - self.loss_at_start_ah[1]
    }
}

/// Why a run ended.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum EndReason {
    SocTarget {
        soc: f64,
    },
    VoltageLimit {
        voltage_v: f64,
    },
    CvCurrentCutoff {
        current_a: f64,
    },
    /// The horizon was reached: the one given, or the default one.
    Duration {
        limit_s: f64,
        default_horizon: bool,
    },
    ProfileEnd,
    /// The cell reached a physical end of its range (a particle full or empty, electrolyte
    /// depleted): the message says which.
    ModelEvent {
        message: String,
    },
    /// The caller stopped the run (a binding's interrupt).
    Interrupted,
    /// A closed loop applied no current for this long before reaching its target (the
    /// controller cannot charge: a core temperature at its limit, a voltage at its limit).
    Stalled {
        seconds: f64,
    },
}

impl std::fmt::Display for EndReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EndReason::SocTarget { soc } => write!(f, "SOC target reached ({:.1} %)", soc * 100.0),
            EndReason::VoltageLimit { voltage_v } => {
                write!(f, "voltage limit reached ({voltage_v:.4} V)")
            }
            EndReason::CvCurrentCutoff { current_a } => {
                write!(f, "CV current below cut-off ({current_a:.3} A)")
            }
            EndReason::Duration {
                limit_s,
                default_horizon,
            } => {
                write!(f, "duration reached ({} s", num(*limit_s))?;
                if *default_horizon {
                    write!(f, ", the default horizon")?;
                }
                write!(f, ")")
            }
            EndReason::ProfileEnd => write!(f, "end of profile"),
            EndReason::ModelEvent { message } => write!(f, "model event: {message}"),
            EndReason::Interrupted => write!(f, "interrupted"),
            EndReason::Stalled { seconds } => write!(
                f,
                "stalled: no current for {} s before the target (the controller cannot charge)",
                num(*seconds)
            ),
        }
    }
}

/// A finished run.
#[derive(Clone, Debug)]
pub struct SimulationResult {
    pub records: Vec<Record>,
    pub end: EndReason,
}

/// What the plant's error means for a run: a physical end of the cell's range ends it with a
/// reason; anything else (outputs outside the model's physical range, a solver failure, a bad
/// input) is an error, so nonsense never becomes a result.
/// `started`: the run has records beyond its first (an end at the first step is an error: the
/// run never ran).
pub(crate) fn end_or_error(e: ModelError, started: bool) -> Result<EndReason, Error> {
    match e {
        ModelError::StoichiometryOutOfRange { .. } | ModelError::ElectrolyteDepleted { .. }
            if started =>
        {
            Ok(EndReason::ModelEvent {
                message: e.to_string(),
            })
        }
        e => Err(Error::Model(e)),
    }
}

/// Extremes and totals of a run, for summaries.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub end_reason: EndReason,
    pub end_reason_text: String,
    /// Time from the first to the last record, s.
    pub charge_time_s: f64,
    pub soc_start: f64,
    pub soc_end: f64,
    pub charge_ah: f64,
    pub max_voltage_v: f64,
    pub min_anode_potential_v: f64,
    pub max_core_temperature_k: f64,
    pub max_surface_temperature_k: f64,
    pub mean_current_a: f64,
    pub max_current_a: f64,
    /// Intervals in which the controller softened an output constraint.
    pub softened_steps: usize,
    /// Intervals in which the controller applied its safe fallback action.
    pub fallback_steps: usize,
    /// Intervals in which the MPC applied an unchecked warm start.
    pub unchecked_warm_start_steps: usize,
    /// Lowest φ⁻ at the separator interface, V.
    pub min_anode_potential_separator_v: f64,
    /// Lithium lost in this run to SEI and to plating (plated + dead), A h.
    pub capacity_loss_sei_ah: f64,
    pub capacity_loss_plating_ah: f64,
    /// Reversibly plated lithium left on the anode at the end, A h.
    pub plated_lithium_end_ah: f64,
    /// Dead (irreversible) lithium formed in this run, A h: the plating loss less the change
    /// of the reversibly plated lithium.
    pub dead_lithium_ah: f64,
}

impl SimulationResult {
    /// A run's result: its records, with the losses counted from its first record.
    pub fn new(mut records: Vec<Record>, end: EndReason) -> Self {
        if let Some(first) = records.first() {
            let start = [first.outputs.sei_loss_ah, first.outputs.plating_loss_ah];
            records.iter_mut().for_each(|r| r.loss_at_start_ah = start);
        }
        Self { records, end }
    }

    /// Largest |estimate − truth| from `from_s` on: SOC (fraction), x-averaged φ⁻ (V) and core
    /// temperature (K).
    pub fn worst_estimation_errors(&self, from_s: f64) -> [f64; 3] {
        let mut w = [0.0f64; 3];
        for r in self.records.iter().filter(|r| r.time_s >= from_s) {
            let e = [
                r.estimate.soc - r.outputs.soc,
                r.estimate.anode_potential_v - r.outputs.anode_potential_v,
                r.estimate.core_temperature_k - r.outputs.core_temperature_k,
            ];
            for k in 0..3 {
                w[k] = w[k].max(e[k].abs());
            }
        }
        w
    }

    pub fn summary(&self) -> Summary {
        let r = &self.records;
        let first = r.first().map(|x| x.time_s).unwrap_or(0.0);
        let last = r.last().map(|x| x.time_s).unwrap_or(0.0);
        let mut ah = 0.0;
        for w in r.windows(2) {
            ah += 0.5 * (w[0].current_a + w[1].current_a) * (w[1].time_s - w[0].time_s) / 3600.0;
        }
        let fold = |f: &dyn Fn(&Record) -> f64, init: f64, max: bool| {
            r.iter()
                .map(f)
                .fold(init, |a, b| if max { a.max(b) } else { a.min(b) })
        };
        let dur = (last - first).max(1e-12);
        Summary {
            end_reason: self.end.clone(),
            end_reason_text: self.end.to_string(),
            charge_time_s: last - first,
            soc_start: r.first().map(|x| x.outputs.soc).unwrap_or(0.0),
            soc_end: r.last().map(|x| x.outputs.soc).unwrap_or(0.0),
            charge_ah: ah,
            max_voltage_v: fold(&|x| x.outputs.voltage_v, f64::NEG_INFINITY, true),
            min_anode_potential_v: fold(&|x| x.outputs.anode_potential_v, f64::INFINITY, false),
            max_core_temperature_k: fold(
                &|x| x.outputs.core_temperature_k,
                f64::NEG_INFINITY,
                true,
            ),
            max_surface_temperature_k: fold(
                &|x| x.outputs.surface_temperature_k,
                f64::NEG_INFINITY,
                true,
            ),
            mean_current_a: ah * 3600.0 / dur,
            max_current_a: fold(&|x| x.current_a, f64::NEG_INFINITY, true),
            softened_steps: r.iter().filter(|x| x.softened).count(),
            fallback_steps: r.iter().filter(|x| x.fallback).count(),
            unchecked_warm_start_steps: r.iter().filter(|x| x.unchecked_warm_start).count(),
            min_anode_potential_separator_v: fold(
                &|x| x.outputs.anode_potential_separator_v,
                f64::INFINITY,
                false,
            ),
            capacity_loss_sei_ah: r.last().map_or(0.0, |x| x.capacity_loss_sei_ah()),
            capacity_loss_plating_ah: r.last().map_or(0.0, |x| x.capacity_loss_plating_ah()),
            plated_lithium_end_ah: r.last().map_or(0.0, |x| x.outputs.plated_lithium_ah),
            dead_lithium_ah: match (r.first(), r.last()) {
                (Some(a), Some(b)) => {
                    b.capacity_loss_plating_ah()
                        - (b.outputs.plated_lithium_ah - a.outputs.plated_lithium_ah)
                }
                _ => 0.0,
            },
        }
    }

    /// True when every recorded number is finite (a NaN never reaches a result file).
    pub fn all_finite(&self) -> bool {
        self.first_non_finite().is_none()
    }

    /// The first record and column holding a non-finite number, for the error that says so.
    pub fn first_non_finite(&self) -> Option<(f64, &'static str)> {
        self.records
            .iter()
            .find_map(|r| crate::columns::first_non_finite(r).map(|c| (r.time_s, c.name)))
    }

    /// The run, or an error naming where it holds a non-finite number.
    pub fn checked(self) -> Result<Self, Error> {
        match self.first_non_finite() {
            None => Ok(self),
            Some((t, c)) => Err(Error::Model(ModelError::Solver(format!(
                "the run produced a non-finite {c} at t = {} s",
                num(t)
            )))),
        }
    }
}

/// Compute-time statistics of a run, ms.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct StepTimes {
    pub mean: f64,
    pub median: f64,
    pub p99: f64,
    pub max: f64,
    pub total_s: f64,
}

impl StepTimes {
    pub fn of(ms: &[f64]) -> Self {
        if ms.is_empty() {
            return Self::default();
        }
        let mut v = ms.to_vec();
        v.sort_by(|a, b| a.total_cmp(b));
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        let sum: f64 = v.iter().sum();
        Self {
            mean: sum / v.len() as f64,
            median: q(0.5),
            p99: q(0.99),
            max: v[v.len() - 1],
            total_s: sum / 1e3,
        }
    }
}
