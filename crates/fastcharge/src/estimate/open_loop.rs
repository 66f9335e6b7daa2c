//! The open-loop estimator: the paper's virtual sensor (§II-C). A second instance of the model,
//! integrated with the plant's own adaptive integrator under the measured current and the
//! commanded R_out, never corrected. Given the plant's state, ideal sensors and no mismatch it
//! reproduces the plant exactly (the paper's assumption; the paper study's summary came out the
//! same in every number as with the TR-BDF2 predictor it replaced); with a current offset or a
//! wrong model it drifts, which is what the EKF is for.

use super::{Estimate, Estimator, Measurement, OutputStd};
use crate::integrate::{CellState, Stepper};
use crate::model::ModelError;

#[derive(Clone, Debug)]
pub struct OpenLoop {
    stepper: Stepper,
    state: CellState,
    estimate: Option<Estimate>,
}

impl OpenLoop {
    /// The virtual sensor on `stepper`'s model from `state` at time 0.
    pub fn new(stepper: Stepper, state: CellState) -> Self {
        Self {
            stepper,
            state,
            estimate: None,
        }
    }
}

impl Estimator for OpenLoop {
    fn name(&self) -> &str {
        "open-loop"
    }

    fn update(&mut self, m: &Measurement) -> Result<&Estimate, ModelError> {
        let (t0, ambient) = match &self.estimate {
            Some(e) => (e.time_s, e.measurement.ambient_k),
            None => (m.time_s, m.ambient_k),
        };
        // the interval that ended ran at the ambient read when it began (zero-order hold)
        let u = m.past_inputs(ambient);
        let dt = m.time_s - t0;
        let outputs = if dt > 1e-9 {
            let (s, y) = self.stepper.step(&self.state, &u, dt)?;
            self.state = s;
            y
        } else {
            self.stepper.checked_outputs(&self.state.x, &u)?
        };
        let e = self.estimate.get_or_insert_with(|| Estimate {
            time_s: m.time_s,
            x: Vec::new(),
            outputs,
            std: OutputStd::default(),
            measurement: *m,
            identified: Vec::new(),
        });
        e.time_s = m.time_s;
        e.x.clone_from(&self.state.x);
        e.outputs = outputs;
        e.measurement = *m;
        Ok(e)
    }
}
