//! The open-loop estimator: the paper's virtual sensor (§II-C). A second instance of the model,
//! integrated with the plant's own adaptive integrator under the measured current and the
//! commanded R_out, never corrected. Given the plant's state, ideal sensors and no mismatch it
//! reproduces the plant exactly (the paper's assumption; the paper study's summary came out the
//! same in every number as with the TR-BDF2 predictor it replaced); with a current offset or a
//! wrong model it drifts, which is what the EKF is for.

use super::{past_interval, store, Estimate, Estimator, Measurement, OutputStd};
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
        let (u, dt) = past_interval(self.estimate.as_ref(), m);
        let outputs = if dt > 1e-9 {
            let (s, y) = self.stepper.step(&self.state, &u, dt)?;
            self.state = s;
            y
        } else {
            self.stepper.checked_outputs(&self.state.x, &u)?
        };
        let x = &self.state.x;
        Ok(store(
            &mut self.estimate,
            m,
            x,
            outputs,
            OutputStd::default(),
            Vec::new(),
        ))
    }
}
