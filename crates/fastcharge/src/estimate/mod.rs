//! State estimation: the piece between the sensors and the controller (do-mpc's estimator).
//!
//! The closed loop runs plant → sensors → estimator → controller. A [`Measurement`] holds only
//! what a BMS measures (terminal voltage, surface temperature, current, ambient, time) and what
//! it knows it commanded; the estimator turns it into an [`Estimate`] — a state of its own model,
//! the outputs at that state and their uncertainty — that every controller reads. Two
//! estimators:
//!
//! - [`OpenLoop`]: the paper's virtual sensor (§II-C): a second instance of the model driven by
//!   the measured inputs and never corrected. With ideal sensors and no mismatch it is the plant
//!   itself (same integrator, same inputs: the paper's perfect-knowledge assumption).
//! - [`Ekf`]: an extended Kalman filter on the exact Jacobians of the discrete map the MPC
//!   predicts with, corrected by the voltage and surface-temperature readings.

pub mod ekf;
pub mod open_loop;
pub mod regrid;

pub use ekf::{Ekf, EkfSettings, Identify, ParameterStd};
pub use open_loop::OpenLoop;
pub use regrid::Regridded;

use crate::control::Action;
use crate::error::{in_range, Invalid};
use crate::integrate::Stepper;
use crate::model::{Inputs, ModelError, Outputs};
use crate::sensors::{Reading, SensorSpec};
use serde::{Deserialize, Serialize};

/// What the BMS knows at an instant: the sensors' reading and the action it commanded over the
/// interval that just ended. Never the plant's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measurement {
    /// Time of this measurement, s.
    pub time_s: f64,
    /// Time of the voltage and surface-temperature sample, s (≤ `time_s`: a held one is older).
    pub sampled_at_s: f64,
    /// Terminal voltage, V.
    pub voltage_v: f64,
    /// Surface (can) temperature, K.
    pub surface_temperature_k: f64,
    /// Current over the interval that just ended, A (> 0 charges).
    pub current_a: f64,
    /// Ambient (coolant) temperature now, K.
    pub ambient_k: f64,
    /// The action commanded over the interval that just ended (its R_out is the actuator's
    /// own setting, known exactly).
    pub last_action: Action,
}

impl Measurement {
    pub fn new(time_s: f64, r: &Reading, last_action: Action) -> Self {
        Self {
            time_s,
            sampled_at_s: r.sampled_at_s,
            voltage_v: r.voltage_v,
            surface_temperature_k: r.surface_temperature_k,
            current_a: r.current_a,
            ambient_k: r.ambient_k,
            last_action,
        }
    }

    /// The inputs of the interval that just ended as the BMS knows them (measured current,
    /// commanded R_out) at ambient `ambient_k`.
    pub fn past_inputs(&self, ambient_k: f64) -> Inputs {
        Inputs {
            current_a: self.current_a,
            r_out_k_per_w: self.last_action.r_out_k_per_w,
            ambient_k,
        }
    }
}

/// One standard deviation of the estimated outputs (0 where the estimator has no covariance).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct OutputStd {
    pub voltage_v: f64,
    pub anode_potential_v: f64,
    pub anode_potential_separator_v: f64,
    pub core_temperature_k: f64,
    pub soc: f64,
}

/// What an estimator hands the controller.
#[derive(Clone, Debug)]
pub struct Estimate {
    /// Time of the estimate, s.
    pub time_s: f64,
    /// State of the estimator's model (its layout, not necessarily the plant's).
    pub x: Vec<f64>,
    /// Outputs at `x` under the inputs of the interval that just ended.
    pub outputs: Outputs,
    /// Their uncertainty (1σ).
    pub std: OutputStd,
    /// The measurement this estimate used.
    pub measurement: Measurement,
    /// Parameters the estimator identified, as factors on the model's values (a controller
    /// predicting with the same model takes them over).
    pub identified: Vec<(crate::model::Factor, f64)>,
}

impl Estimate {
    /// The exact estimate of state `x` of `model` at `time_s` after `last_action` at ambient
    /// `ambient_k`: ideal sensors and the plant's own state (tests, benchmarks, a controller
    /// driven by hand).
    pub fn exact(
        model: &Stepper,
        time_s: f64,
        x: &[f64],
        last_action: Action,
        ambient_k: f64,
    ) -> Self {
        let outputs = model.outputs(x, &last_action.inputs(ambient_k));
        Self {
            time_s,
            x: x.to_vec(),
            outputs,
            std: OutputStd::default(),
            measurement: Measurement {
                time_s,
                sampled_at_s: time_s,
                voltage_v: outputs.voltage_v,
                surface_temperature_k: outputs.surface_temperature_k,
                current_a: last_action.current_a,
                ambient_k,
                last_action,
            },
            identified: Vec::new(),
        }
    }
}

/// The interval an estimator brings its estimate across for measurement `m`: the inputs it
/// ran under as the BMS knows them (measured current, commanded R_out, the ambient read when it
/// began: zero-order hold) and its length in s (0 at the first measurement).
fn past_interval(last: Option<&Estimate>, m: &Measurement) -> (Inputs, f64) {
    let (t0, ambient) = last.map_or((m.time_s, m.ambient_k), |e| {
        (e.time_s, e.measurement.ambient_k)
    });
    (m.past_inputs(ambient), m.time_s - t0)
}

/// Writes an estimate into `slot` (reusing its state buffer) and returns it.
fn store<'a>(
    slot: &'a mut Option<Estimate>,
    m: &Measurement,
    x: &[f64],
    outputs: Outputs,
    std: OutputStd,
    identified: Vec<(crate::model::Factor, f64)>,
) -> &'a Estimate {
    let e = slot.get_or_insert_with(|| Estimate {
        time_s: m.time_s,
        x: Vec::new(),
        outputs,
        std,
        measurement: *m,
        identified: Vec::new(),
    });
    e.time_s = m.time_s;
    e.x.clear();
    e.x.extend_from_slice(x);
    e.outputs = outputs;
    e.std = std;
    e.measurement = *m;
    e.identified = identified;
    e
}

/// An estimator: turns each measurement into an estimate of its model's state.
pub trait Estimator: Send {
    fn name(&self) -> &str;
    /// Brings the estimate to `m.time_s` (prediction over the interval since the last call
    /// under the measured inputs) and corrects it with `m` where it corrects.
    fn update(&mut self, m: &Measurement) -> Result<&Estimate, ModelError>;
    /// Covariance, row-major, where the estimator has one: (n + m) square for its n states
    /// and m carried parameters.
    fn covariance(&self) -> Option<&[f64]> {
        None
    }
}

/// Which estimator a closed loop runs, as data.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EstimatorSpec {
    /// The paper's virtual sensor: the model open loop.
    #[default]
    OpenLoop,
    /// Extended Kalman filter.
    Ekf(EkfSettings),
}

impl EstimatorSpec {
    /// Parses `open-loop` or `ekf` (default settings).
    pub fn parse(s: &str) -> Result<Self, Invalid> {
        match s {
            "open-loop" | "open_loop" => Ok(Self::OpenLoop),
            "ekf" => Ok(Self::Ekf(EkfSettings::default())),
            _ => Err(Invalid::new(
                "estimator",
                format!("{s:?}"),
                "open-loop or ekf",
            )),
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Self::OpenLoop => "open-loop",
            Self::Ekf(_) => "ekf",
        }
    }
}

/// What the estimator believes at the start: SOC and a uniform temperature (the plant's own
/// with no initial error).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct InitialGuess {
    /// SOC, fraction.
    pub soc: f64,
    /// Temperature of core and surface, K.
    pub temperature_k: f64,
}

impl InitialGuess {
    pub fn validate(&self) -> Result<(), Invalid> {
        in_range("initial_guess.soc", self.soc, 0.0, 1.0)?;
        let t = crate::model::AMBIENT_RANGE_K;
        in_range(
            "initial_guess.temperature_k",
            self.temperature_k,
            *t.start(),
            *t.end(),
        )?;
        Ok(())
    }
}

/// Builds the estimator `spec` on the model `model` (the controller's), starting from `guess`
/// and reading sensors `sensors` (the EKF's measurement noise comes from their datasheet).
pub fn build(
    spec: &EstimatorSpec,
    model: Stepper,
    guess: InitialGuess,
    sensors: &SensorSpec,
) -> Result<Box<dyn Estimator>, crate::Error> {
    guess.validate()?;
    let state = model.initial_state(guess.soc, guess.temperature_k)?;
    Ok(match spec {
        EstimatorSpec::OpenLoop => Box::new(OpenLoop::new(model, state)),
        EstimatorSpec::Ekf(s) => Box::new(Ekf::new(*s, model, guess, sensors)?),
    })
}
