//! The two-node thermal model (Perez 2017 / Lin 2014; see [`super::ThermalMode`]):
//! C_c dT_c/dt = (T_s − T_c)/R_in + P, C_s dT_s/dt = (T_amb − T_s)/R_out − (T_s − T_c)/R_in,
//! with the heat P = I (U − U_H) (paper eq. 4 plus the reversible heat; times the factor k_h an
//! estimator may carry for its error, [`super::Factor::Heat`], 1 otherwise).
//!
//! What a surface reading can tell (derived here, for the EKF's identification): in deviations
//! from the ambient at a fixed R_out, eliminating T_c gives
//!   T_s(s) / P(s) = k_h / (C_c C_s R_in s² + (C_c + C_s + C_c R_in/R_out) s + 1/R_out),
//! so T_s fixes three combinations — the heat's gain k_h R_out, C_c + C_s + C_c R_in/R_out and
//! C_c C_s R_in — of the four unknowns k_h, R_in, C_c, C_s; a change of R_out separates the
//! second into C_c + C_s and C_c R_in.

use super::outputs::Grad;
use super::{Inputs, Model, Point, Ramp, ThermalMode};
use crate::linalg::BandedLowRank;

impl Model {
    /// The two temperature rows of f.
    pub(super) fn thermal_rhs(&self, u: &Inputs, ramp: &Ramp, pt: &Point, out: &mut [f64]) {
        let d = &self.d;
        let (ic, is) = (self.layout.core, self.layout.surface);
        let (tc, ts) = (pt.t_core, pt.t_surface);
        if self.thermal_mode == ThermalMode::Isothermal {
            out[ic] = 0.0;
            out[is] = 0.0;
            return;
        }
        out[ic] = ((ts - tc) / d.r_in + d.heat_factor * pt.heat_w) / d.c_core;
        out[is] = match self.thermal_mode {
            ThermalMode::Isothermal => 0.0,
            ThermalMode::TwoNode => {
                ((u.ambient_k - ts) / u.r_out_k_per_w - (ts - tc) / d.r_in) / d.c_surface
            }
            ThermalMode::MeasuredSurface => ramp.surface_k_per_s,
        };
    }

    /// Their Jacobian entries: the heat row ∂/∂x [I (U − U_H)]/C_c assembled in the row itself
    /// (cleared by the caller), the band's temperature couplings and ∂f/∂u.
    pub(super) fn thermal_jacobian(
        &self,
        u: &Inputs,
        pt: &Point,
        jac: &mut BandedLowRank,
        fu: &mut [Vec<f64>; 2],
    ) {
        if self.thermal_mode == ThermalMode::Isothermal {
            // the temperatures are held: no heat row, no thermal entries
            return;
        }
        let d = &self.d;
        let (ic, is) = (self.layout.core, self.layout.surface);
        let i = pt.current_a;
        jac.low_rank[3].0[ic] = 1.0;
        let v = &mut jac.low_rank[3].1;
        let d_current = self.add_gradient(pt, Grad::Voltage, 1.0, v)
            + self.add_gradient(pt, Grad::HeatOcv, -1.0, v);
        let kh = d.heat_factor;
        let dp_dt = kh * i * v[ic];
        v[ic] = 0.0;
        v.iter_mut().for_each(|g| *g *= kh * i / d.c_core);
        jac.add(ic, ic, (-1.0 / d.r_in + dp_dt) / d.c_core);
        jac.add(ic, is, 1.0 / (d.r_in * d.c_core));
        fu[0][ic] = kh * (pt.v.value - pt.uocv + i * d_current) / d.c_core;
        if self.thermal_mode == ThermalMode::TwoNode {
            jac.add(is, ic, 1.0 / (d.r_in * d.c_surface));
            jac.add(
                is,
                is,
                (-1.0 / u.r_out_k_per_w - 1.0 / d.r_in) / d.c_surface,
            );
            fu[1][is] =
                -(u.ambient_k - pt.t_surface) / (u.r_out_k_per_w * u.r_out_k_per_w) / d.c_surface;
        }
    }
}
