//! Transport: Fickian diffusion in the two x-averaged particles (flux boundary from the
//! pore-wall flux j) and electrolyte diffusion with its reaction source (research §1.2–1.3).

use super::grid::ParticleGrid;
use super::{Inputs, Model, Point};
use crate::linalg::BandedLowRank;

impl Model {
    /// Particle and electrolyte rows of f: D_s L c + src j at each particle's surface node,
    /// the electrolyte's transport plus (1 − t⁺) a j/ε per region.
    pub(super) fn transport_rhs(&self, x: &[f64], u: &Inputs, pt: &Point, out: &mut [f64]) {
        let d = &self.d;
        for e in 0..2 {
            let g: &ParticleGrid = &self.particles[e];
            let r = self.block(e);
            g.apply(&x[r.clone()], &mut out[r.clone()]);
            let ds = pt.d_s[e].value;
            out[r.clone()].iter_mut().for_each(|v| *v *= ds);
            out[r.end - 1] += g.src * pt.j[e];
        }
        let r = self.ce_range();
        let de = self.de_at(pt);
        self.electrolyte
            .transport(&x[r.clone()], &de, &mut out[r.clone()]);
        for (o, reg) in out[r.clone()].iter_mut().zip(&self.electrolyte.region) {
            *o += d.ce_src_per_a[*reg as usize] * u.current_a;
        }
    }

    /// Their Jacobian entries: particles D_s L (band), rank 1 through D_s(θ̄), column through
    /// D_s(T) (L c is computed into the temperature column itself: no scratch allocation on
    /// this hot path); electrolyte band and its ∂/∂T into the column (the transport times
    /// d ln arr/dT for a separable D_e).
    pub(super) fn transport_jacobian(
        &self,
        x: &[f64],
        pt: &Point,
        jac: &mut BandedLowRank,
        fu: &mut [Vec<f64>; 2],
    ) {
        let d = &self.d;
        let ic = self.layout.core;
        for e in 0..2 {
            let g = &self.particles[e];
            let r = self.block(e);
            let ds = pt.d_s[e];
            for (k, row) in r.clone().enumerate() {
                if k > 0 {
                    jac.add(row, row - 1, ds.value * g.lower[k]);
                }
                jac.add(row, row, ds.value * g.diag[k]);
                if k + 1 < g.n {
                    jac.add(row, row + 1, ds.value * g.upper[k]);
                }
            }
            g.apply(&x[r.clone()], &mut jac.low_rank[2].0[r.clone()]);
            for (k, row) in r.clone().enumerate() {
                let lc = jac.low_rank[2].0[row];
                jac.low_rank[e].0[row] = lc * ds.d_theta / d.cmax[e];
                jac.low_rank[e].1[row] = g.bulk_kin[k];
                jac.low_rank[2].0[row] = lc * ds.d_temperature;
            }
            fu[0][r.end - 1] = g.src * d.j_per_a[e];
        }
        let r = self.ce_range();
        let de = self.de_at(pt);
        let (band, column) = (&mut jac.band, &mut jac.low_rank[2].0);
        let column = &mut column[r.clone()];
        self.electrolyte
            .add_jacobian(&x[r.clone()], &de, band, r.start, column);
        match de.separable_log_slope() {
            Some(s) => column.iter_mut().for_each(|c| *c *= s),
            None => self.electrolyte.transport(&x[r.clone()], &de.dt(), column),
        }
        for (k, row) in r.clone().enumerate() {
            fu[0][row] = d.ce_src_per_a[self.electrolyte.region[k] as usize];
        }
        jac.low_rank[2].1[ic] = 1.0;
    }
}
