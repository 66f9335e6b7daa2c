//! Outputs y = g(x, u) and their gradients, the model's validity check and its inventories.

use super::kinetics::Partials;
use super::{
    Inputs, Model, ModelError, OutputGradients, Outputs, Point, TEMPERATURE_RANGE_K,
    VOLTAGE_MARGIN_V,
};
use crate::model::grid::ParticleGrid;
use crate::params::VoltageForm;

impl Model {
    /// Adds `scale` × the gradient of one output w.r.t. the full state into `out` and returns
    /// `scale` × its derivative w.r.t. I. Written into the caller's vector, so the Jacobian's
    /// heat row is assembled in place (no allocation on the plant's hot path).
    pub(super) fn add_gradient(&self, pt: &Point, which: Grad, scale: f64, out: &mut [f64]) -> f64 {
        let part = match which {
            Grad::Voltage => Some(&pt.v),
            Grad::AnodePotential => Some(&pt.phi),
            Grad::HeatOcv => None,
        };
        self.add_partials(pt, part, scale, out)
    }

    /// [`Self::add_gradient`] for any partials in the reduced variables (`None`: the heat's
    /// enthalpic OCV, whose dependence is through the heat stoichiometries): the chain rule
    /// through c_ss = lin(c) + surf_j j/D_s(θ̄, T), the rate constants' θ̄ and T, the c_e
    /// averages and boundaries, and the SEI thickness.
    pub(super) fn add_partials(
        &self,
        pt: &Point,
        part: Option<&Partials>,
        scale: f64,
        out: &mut [f64],
    ) -> f64 {
        let d = &self.d;
        let ic = self.layout.core;
        let mut d_current = 0.0;
        for e in 0..2 {
            let grid = &self.particles[e];
            let r = self.block(e);
            let ds = pt.d_s[e];
            let kk = pt.k[e];
            // css = lin(c) + surf_j j / D(θ̄, T)
            let dcss_dd = -grid.surf_j * pt.j[e] / (ds.value * ds.value);
            let dcss_dth = dcss_dd * ds.d_theta;
            let dcss_dt = dcss_dd * ds.d_temperature;
            let dcss_di = grid.surf_j * d.j_per_a[e] / ds.value;
            match part {
                Some(part) => {
                    let a = scale * part.css[e];
                    let b = (a * dcss_dth + scale * part.k[e] * kk.d_theta) / d.cmax[e];
                    for (k, row) in r.clone().enumerate() {
                        out[row] += b * grid.bulk_kin[k];
                    }
                    out[r.end - 2] += a * grid.surf[0];
                    out[r.end - 1] += a * grid.surf[1];
                    out[ic] += a * dcss_dt + scale * part.k[e] * kk.d_temperature;
                    d_current += a * dcss_di;
                }
                None => {
                    // U_H(heat bulk): θ_h = (bulk_heat·c + ss css)/cmax, sign −/+ for n/p;
                    // weights: bulk (+ c_ss in the TUM trapezoid) or c_ss (PyBaMM form)
                    let sgn = if e == 0 { -1.0 } else { 1.0 };
                    let du = scale * sgn * pt.du_heat[e] / d.cmax[e];
                    let (ocv_coef, ocv_css) = match self.params.voltage_form {
                        VoltageForm::Tum => (du, du * grid.bulk_heat_ss),
                        VoltageForm::Pybamm => (0.0, du),
                    };
                    let b = ocv_css * dcss_dth / d.cmax[e];
                    for (k, row) in r.clone().enumerate() {
                        out[row] += ocv_coef * grid.bulk_heat[k] + b * grid.bulk_kin[k];
                    }
                    out[r.end - 2] += ocv_css * grid.surf[0];
                    out[r.end - 1] += ocv_css * grid.surf[1];
                    out[ic] += ocv_css * dcss_dt;
                    d_current += ocv_css * dcss_di;
                }
            }
        }
        let Some(part) = part else {
            return d_current;
        };
        let r = self.ce_range();
        for k in 0..3 {
            if part.ce_avg[k] != 0.0 {
                for (j, w) in self.electrolyte.averages[k].iter().enumerate() {
                    out[r.start + j] += scale * part.ce_avg[k] * w;
                }
            }
        }
        for b in 0..4 {
            if part.ce_b[b] != 0.0 {
                for &(j, w) in &self.electrolyte.boundaries[b] {
                    out[r.start + j] += scale * part.ce_b[b] * w;
                }
            }
        }
        out[ic] += scale * part.t;
        if let Some(k) = self.layout.sei {
            out[k] += scale * part.sei;
        }
        d_current + scale * part.i
    }

    /// Outputs at (x, u).
    pub fn outputs(&self, x: &[f64], pt: &Point) -> Outputs {
        let d = &self.d;
        let soc = (pt.theta_heat[0] - d.theta0[0]) / (d.theta100[0] - d.theta0[0]);
        let (sei_loss_ah, plating_loss_ah, plated_lithium_ah, sei_thickness_m) = match &self.side {
            Some(s) => s.losses(&self.layout, x),
            None => (
                0.0,
                0.0,
                0.0,
                self.params.side_reactions.sei.initial_thickness_m,
            ),
        };
        Outputs {
            voltage_v: pt.v.value,
            anode_potential_v: pt.phi.value,
            core_temperature_k: pt.t_core,
            surface_temperature_k: pt.t_surface,
            soc,
            heat_w: pt.heat_w,
            ocv_v: pt.ocv_at_t,
            theta_surface_negative: pt.css[0] / d.cmax[0],
            theta_surface_positive: pt.css[1] / d.cmax[1],
            min_electrolyte_mol_per_m3: pt.min_ce,
            anode_potential_separator_v: self.separator_potential(x, pt, None).0,
            sei_loss_ah,
            plating_loss_ah,
            plated_lithium_ah,
            sei_thickness_m,
        }
    }

    /// Gradients of U and φ⁻ w.r.t. x and I at (x, u).
    pub fn output_gradients(&self, x: &[f64], pt: &Point) -> OutputGradients {
        let n = self.layout.n;
        let (mut voltage, mut anode_potential) = (vec![0.0; n], vec![0.0; n]);
        let voltage_d_current = self.add_gradient(pt, Grad::Voltage, 1.0, &mut voltage);
        let anode_potential_d_current =
            self.add_gradient(pt, Grad::AnodePotential, 1.0, &mut anode_potential);
        let _ = x;
        OutputGradients {
            voltage,
            anode_potential,
            voltage_d_current,
            anode_potential_d_current,
        }
    }

    /// Gradient of φ⁻ at the separator interface w.r.t. x and I (computed only for a
    /// controller that constrains it).
    pub fn separator_potential_gradient(&self, x: &[f64], pt: &Point) -> (Vec<f64>, f64) {
        let mut g = vec![0.0; self.layout.n];
        let (_, d_i) = self.separator_potential(x, pt, Some(&mut g));
        (g, d_i)
    }

    /// Checks that the model can continue from this point (stopping events).
    pub fn check(&self, pt: &Point) -> Result<(), ModelError> {
        for (e, name) in [(0, "negative"), (1, "positive")] {
            let th = pt.css[e] / self.d.cmax[e];
            if !th.is_finite() {
                return Err(ModelError::Solver(format!(
                    "{name} surface stoichiometry is not a number (the solver diverged)"
                )));
            }
            if !(th > 0.0 && th < 1.0) {
                return Err(ModelError::StoichiometryOutOfRange {
                    electrode: name,
                    value: th,
                });
            }
        }
        if !(pt.min_ce > 0.0) {
            return Err(ModelError::ElectrolyteDepleted { value: pt.min_ce });
        }
        for t in [pt.t_core, pt.t_surface] {
            if !TEMPERATURE_RANGE_K.contains(&t) {
                return Err(ModelError::TemperatureOutOfRange { value: t });
            }
        }
        if !pt.v.value.is_finite() || !pt.phi.value.is_finite() {
            return Err(ModelError::Solver("non-finite output".into()));
        }
        let high = self.params.limits.max_voltage_v + VOLTAGE_MARGIN_V;
        let low = (self.params.limits.min_voltage_v - VOLTAGE_MARGIN_V).max(0.0);
        if !(pt.v.value >= low && pt.v.value <= high) {
            return Err(ModelError::VoltageOutOfRange {
                value: pt.v.value,
                low,
                high,
            });
        }
        Ok(())
    }

    /// Cyclable lithium in the two solid phases in mol (heat-bulk weights: exact for finite
    /// volumes, the TUM trapezoid otherwise).
    pub fn solid_lithium_mol(&self, x: &[f64], u: &Inputs) -> f64 {
        let pt = self.point(x, u);
        (0..2)
            .map(|e| pt.theta_heat[e] * self.d.cmax[e] * self.d.solid_volume[e])
            .sum()
    }

    /// Salt in the electrolyte per plate area in mol/m².
    pub fn electrolyte_salt_mol_per_m2(&self, x: &[f64]) -> f64 {
        let w = self.electrolyte.inventory_weights(&self.regions);
        ParticleGrid::dot(&w, &x[self.ce_range()])
    }
}

/// The outputs [`Model::add_gradient`] differentiates: U, φ⁻, and the heat's U_H.
#[derive(Clone, Copy)]
pub(super) enum Grad {
    Voltage,
    AnodePotential,
    HeatOcv,
}
