//! An estimator on one grid serving a controller on another (a reduced-state filter).
//!
//! Why: the EKF's update is dense in its state (the map Jacobian and F P Fᵀ), so on the
//! converged grid (67 states) it costs about 3.7× what it costs on 8/4/3/4 (29 states), whose
//! estimate is as good within the targets (README, `examples/ekf_convergence.rs`); the MPC
//! predicts best on the converged grid. [`Regridded`] runs the filter on its grid and hands
//! the controller its estimate carried onto the controller's grid by a conservative
//! [`StateMap`], with the outputs recomputed there (so the MPC's voltage-bias correction
//! compares the measurement with its own model), the filter's σ and identified factors kept.

use super::{store, Estimate, Estimator, Measurement};
use crate::integrate::Stepper;
use crate::model::{ModelError, StateMap};

pub struct Regridded {
    inner: Box<dyn Estimator>,
    /// The controller's model, on the grid the estimate is carried to.
    target: Stepper,
    map: StateMap,
    y: Vec<f64>,
    estimate: Option<Estimate>,
}

impl Regridded {
    /// `inner` estimates on `source`'s grid; its estimates are carried onto `target`'s.
    pub fn new(
        inner: Box<dyn Estimator>,
        source: &Stepper,
        target: Stepper,
    ) -> Result<Self, ModelError> {
        let map = StateMap::new(&source.model, &target.model)?;
        Ok(Self {
            inner,
            y: vec![0.0; map.target_len()],
            target,
            map,
            estimate: None,
        })
    }
}

impl Estimator for Regridded {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn update(&mut self, m: &Measurement) -> Result<&Estimate, ModelError> {
        let e = self.inner.update(m)?;
        self.map.apply(&e.x, &e.outputs, &mut self.y);
        for &(f, v) in &e.identified {
            self.target.model.set_factor(f, v);
        }
        let outputs = self.target.outputs(&self.y, &m.past_inputs(m.ambient_k));
        let (std, identified) = (e.std, e.identified.clone());
        Ok(store(
            &mut self.estimate,
            m,
            &self.y,
            outputs,
            std,
            identified,
        ))
    }
    // no covariance: the inner filter's is over its own grid's states
}
