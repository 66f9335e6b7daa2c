//! A state of one finite-volume grid carried onto another of the same cell, conserving the
//! lithium in each particle and the salt in the electrolyte.
//!
//! Why: an estimator is cheapest on a coarse grid (its update is dense in the state), a
//! controller most accurate on the converged one, and the two must agree on one state. The map
//! is linear and built once: each profile is taken piecewise linear through the source's cell
//! centres (with the particle's surface concentration at r = R and a flat centre; the
//! electrolyte's boundary and interface values from its own flux-matching combinations),
//! averaged over each target cell (with r² in the sphere), then shifted uniformly so that the
//! total is the source's exactly. Temperatures and side-reaction states are copied.

use super::grid::{ElectrolyteGrid, ParticleGrid, Scheme};
use super::{Model, ModelError, Outputs};
use crate::error::Invalid;
use std::ops::Range;

/// A dense row-major linear map y = M v (the blocks are small: ≤ 25 × 26).
#[derive(Clone, Debug)]
struct Linear {
    cols: usize,
    m: Vec<f64>,
}

impl Linear {
    fn apply(&self, v: &[f64], y: &mut [f64]) {
        for (yr, row) in y.iter_mut().zip(self.m.chunks_exact(self.cols)) {
            *yr = row.iter().zip(v).map(|(a, b)| a * b).sum();
        }
    }
}

/// Carries a state of one model's grid onto another's (same cell, both finite volumes).
#[derive(Clone, Debug)]
pub struct StateMap {
    from_n: usize,
    to_n: usize,
    /// Per electrode: columns are the source particle's cells, then its surface concentration.
    particles: [Linear; 2],
    electrolyte: Linear,
    from_blocks: [Range<usize>; 3],
    to_blocks: [Range<usize>; 3],
    /// (source index, target index) of the states copied as they are.
    copies: Vec<(usize, usize)>,
    cmax: [f64; 2],
}

/// A profile's node: position and its value as a combination of the source's columns.
type Node = (f64, Vec<(usize, f64)>);

/// Averages of the piecewise-linear profile through `nodes` (sorted by position) over each
/// target cell (a, b), weighted by x^`power` (2: a sphere in r, 0: a slab), as rows over
/// `cols` source columns.
fn cell_averages(nodes: &[Node], cols: usize, cells: &[(f64, f64)], power: i32) -> Vec<f64> {
    let moment = |k: i32, lo: f64, hi: f64| {
        let q = power + k + 1;
        (hi.powi(q) - lo.powi(q)) / q as f64
    };
    let mut m = vec![0.0; cells.len() * cols];
    for (r, &(a, b)) in cells.iter().enumerate() {
        let row = &mut m[r * cols..(r + 1) * cols];
        let vol = moment(0, a, b);
        for pair in nodes.windows(2) {
            let ((p0, c0), (p1, c1)) = (&pair[0], &pair[1]);
            let (lo, hi) = (a.max(*p0), b.min(*p1));
            let h = p1 - p0;
            if hi <= lo || h <= 0.0 {
                continue;
            }
            // c(x) = c0 (p1 − x)/h + c1 (x − p0)/h, integrated against x^power over [lo, hi]
            let (m0, m1) = (moment(0, lo, hi), moment(1, lo, hi));
            let w0 = (p1 * m0 - m1) / (h * vol);
            let w1 = (m1 - p0 * m0) / (h * vol);
            for &(j, c) in c0 {
                row[j] += w0 * c;
            }
            for &(j, c) in c1 {
                row[j] += w1 * c;
            }
        }
    }
    m
}

/// Adds to `m` a correction of the given shape over the target's rows so that
/// Σ w_to·(M v) = Σ w_from·v for every v (the total the weights measure is conserved).
fn conserve(m: &mut [f64], cols: usize, w_to: &[f64], w_from: &[f64], shape: &[f64]) {
    let total: f64 = w_to.iter().zip(shape).map(|(w, s)| w * s).sum();
    let mut kept = vec![0.0; cols];
    for (w, row) in w_to.iter().zip(m.chunks_exact(cols)) {
        kept.iter_mut().zip(row).for_each(|(k, a)| *k += w * a);
    }
    for (row, s) in m.chunks_exact_mut(cols).zip(shape) {
        for (c, a) in row.iter_mut().enumerate() {
            *a += s * (w_from.get(c).copied().unwrap_or(0.0) - kept[c]) / total;
        }
    }
}

fn particle_map(from: &ParticleGrid, to: &ParticleGrid) -> Linear {
    let n = from.n;
    let mut nodes: Vec<Node> = vec![(0.0, vec![(0, 1.0)])];
    nodes.extend((0..n).map(|k| (0.5 * (from.faces[k] + from.faces[k + 1]), vec![(k, 1.0)])));
    nodes.push((1.0, vec![(n, 1.0)]));
    let cells: Vec<(f64, f64)> = to.faces.windows(2).map(|f| (f[0], f[1])).collect();
    let cols = n + 1;
    let mut m = cell_averages(&nodes, cols, &cells, 2);
    // the correction vanishes towards the surface, so the surface concentration (φ⁻, U) is
    // the source's
    let shape: Vec<f64> = cells
        .iter()
        .map(|&(a, b)| 1.0 - (0.5 * (a + b)).powi(2))
        .collect();
    conserve(&mut m, cols, &to.bulk_heat, &from.bulk_heat, &shape);
    Linear { cols, m }
}

fn electrolyte_map(from: &ElectrolyteGrid, to: &ElectrolyteGrid) -> Result<Linear, ModelError> {
    let (Some(fc), Some(tc)) = (from.cells(), to.cells()) else {
        return Err(not_finite_volume());
    };
    let length = |c: &[(f64, f64, f64)]| c.last().map_or(0.0, |&(x, dx, _)| x + dx);
    let (lf, lt) = (length(&fc), length(&tc));
    if (lf - lt).abs() > 1e-9 * lf.max(lt) {
        return Err(ModelError::InvalidInput(Invalid::new(
            "grid",
            format!("electrolyte of {lt:.4e} m onto one of {lf:.4e} m"),
            "two grids of the same cell",
        )));
    }
    let n = fc.len();
    let mut nodes: Vec<Node> = vec![
        (0.0, from.boundaries[0].clone()),
        (lf, from.boundaries[3].clone()),
    ];
    nodes.extend(
        fc.iter()
            .enumerate()
            .map(|(k, &(x, dx, _))| (x + 0.5 * dx, vec![(k, 1.0)])),
    );
    for (k, b) in [1, 2].into_iter().enumerate() {
        // the face where region k ends
        let last = from
            .region
            .iter()
            .rposition(|&r| r as usize == k)
            .unwrap_or(0);
        nodes.push((fc[last].0 + fc[last].1, from.boundaries[b].clone()));
    }
    nodes.sort_by(|a, b| a.0.total_cmp(&b.0));
    let cells: Vec<(f64, f64)> = tc.iter().map(|&(x, dx, _)| (x, x + dx)).collect();
    let mut m = cell_averages(&nodes, n, &cells, 0);
    let capacity =
        |c: &[(f64, f64, f64)]| c.iter().map(|&(_, dx, eps)| eps * dx).collect::<Vec<_>>();
    conserve(
        &mut m,
        n,
        &capacity(&tc),
        &capacity(&fc),
        &vec![1.0; tc.len()],
    );
    Ok(Linear { cols: n, m })
}

fn not_finite_volume() -> ModelError {
    ModelError::InvalidInput(Invalid::new(
        "grid",
        "tum",
        "finite-volume grids (converged, paper or NR,NXN,NXS,NXP) on both sides of a state map",
    ))
}

impl StateMap {
    /// The map from `from`'s state onto `to`'s: both finite-volume grids of one cell with the
    /// same side reactions.
    pub fn new(from: &Model, to: &Model) -> Result<Self, ModelError> {
        if from.grid_spec.scheme != Scheme::FiniteVolume
            || to.grid_spec.scheme != Scheme::FiniteVolume
        {
            return Err(not_finite_volume());
        }
        let (lf, lt) = (&from.layout, &to.layout);
        if lf.sei.is_some() != lt.sei.is_some() || lf.plating.is_some() != lt.plating.is_some() {
            return Err(ModelError::InvalidInput(Invalid::new(
                "side_reactions",
                "different on the two grids",
                "the same side reactions on both sides of a state map",
            )));
        }
        let particles = [0, 1].map(|e| particle_map(&from.particles[e], &to.particles[e]));
        let electrolyte = electrolyte_map(&from.electrolyte, &to.electrolyte)?;
        let mut copies = vec![(lf.core, lt.core), (lf.surface, lt.surface)];
        if let (Some(a), Some(b)) = (lf.sei, lt.sei) {
            copies.push((a, b));
        }
        if let (Some(a), Some(b)) = (lf.plating, lt.plating) {
            copies.extend([(a, b), (a + 1, b + 1)]);
        }
        let blocks = |l: &super::StateLayout| {
            [
                l.particles[0].clone(),
                l.particles[1].clone(),
                l.electrolyte.clone(),
            ]
        };
        Ok(Self {
            from_n: lf.n,
            to_n: lt.n,
            particles,
            electrolyte,
            from_blocks: blocks(lf),
            to_blocks: blocks(lt),
            copies,
            cmax: to.d.cmax,
        })
    }

    /// Number of states of the target grid.
    pub fn target_len(&self) -> usize {
        self.to_n
    }

    /// Writes into `y` (the target's length) the state `x` of the source grid, whose outputs
    /// at `x` are `outputs` (they give each particle's surface concentration, flux term
    /// included).
    pub fn apply(&self, x: &[f64], outputs: &Outputs, y: &mut [f64]) {
        debug_assert_eq!((x.len(), y.len()), (self.from_n, self.to_n));
        let surface = [
            outputs.theta_surface_negative,
            outputs.theta_surface_positive,
        ];
        let mut v =
            Vec::with_capacity(self.from_blocks[0].len().max(self.from_blocks[1].len()) + 1);
        for e in 0..2 {
            v.clear();
            v.extend_from_slice(&x[self.from_blocks[e].clone()]);
            v.push(surface[e] * self.cmax[e]);
            self.particles[e].apply(&v, &mut y[self.to_blocks[e].clone()]);
        }
        self.electrolyte.apply(
            &x[self.from_blocks[2].clone()],
            &mut y[self.to_blocks[2].clone()],
        );
        for &(a, b) in &self.copies {
            y[b] = x[a];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::Stepper;
    use crate::model::{Inputs, ThermalMode};
    use crate::{CellParameters, GridSpec};

    fn stepper(grid: GridSpec) -> Stepper {
        Stepper::new(Model::new(CellParameters::vtc5a(), grid, ThermalMode::TwoNode).unwrap())
    }

    const CHARGE: Inputs = Inputs {
        current_a: 12.0,
        r_out_k_per_w: 14.0,
        ambient_k: 293.15,
    };

    /// A converged-grid state 300 s into a 12 A charge from 10 % (steep surface gradients).
    fn mid_charge(s: &mut Stepper) -> Vec<f64> {
        let mut st = s.initial_state(0.1, 293.15).unwrap();
        for _ in 0..300 {
            st = s.step(&st, &CHARGE, 1.0).unwrap().0;
        }
        st.x
    }

    fn carry(from: &Stepper, to: &Stepper, x: &[f64], u: &Inputs) -> Vec<f64> {
        let map = StateMap::new(&from.model, &to.model).unwrap();
        let mut y = vec![0.0; to.model.n_states()];
        map.apply(x, &from.outputs(x, u), &mut y);
        y
    }

    /// Both ways between the converged grid and a reduced one, mid-charge: the lithium in the
    /// solids, the salt and the SOC are kept to round-off and the temperatures copied. Onto
    /// the reduced grid φ⁻ and U move by that grid's own error (≤ 2 mV; measured 0.66 and
    /// 1.39 mV); back onto the converged grid — the direction a reduced-state filter serves
    /// the MPC — the converged model reads the reduced estimate's φ⁻ and U within 0.5 mV
    /// (measured 0.00 and 0.34 mV: the surface concentration is carried, the conservation's
    /// correction vanishing at the surface). A state at rest (uniform profiles) is carried
    /// exactly.
    #[test]
    fn a_state_map_conserves_lithium_and_salt_and_keeps_the_outputs() {
        let mut fine = stepper(GridSpec::converged());
        let coarse = stepper(GridSpec::finite_volume(8, 4, 3, 4));
        let x = mid_charge(&mut fine);
        let y = carry(&fine, &coarse, &x, &CHARGE);
        let back = carry(&coarse, &fine, &y, &CHARGE);
        for (a, b, ya, yb, tol) in [
            (&fine, &coarse, &x, &y, 2e-3),
            (&coarse, &fine, &y, &back, 0.5e-3),
        ] {
            let (oa, ob) = (a.outputs(ya, &CHARGE), b.outputs(yb, &CHARGE));
            let li = |s: &Stepper, v: &[f64]| s.model.solid_lithium_mol(v, &CHARGE);
            let rel = |p: f64, q: f64| (p - q).abs() / p.abs();
            assert!(rel(li(a, ya), li(b, yb)) < 1e-12, "lithium");
            let salt = |s: &Stepper, v: &[f64]| s.model.electrolyte_salt_mol_per_m2(v);
            assert!(rel(salt(a, ya), salt(b, yb)) < 1e-12, "salt");
            assert!((oa.soc - ob.soc).abs() < 1e-12, "SOC {} {}", oa.soc, ob.soc);
            assert_eq!(oa.core_temperature_k, ob.core_temperature_k);
            assert_eq!(oa.surface_temperature_k, ob.surface_temperature_k);
            let dphi = (oa.anode_potential_v - ob.anode_potential_v).abs();
            let du = (oa.voltage_v - ob.voltage_v).abs();
            println!("φ⁻ {:.2} mV, U {:.2} mV apart", dphi * 1e3, du * 1e3);
            assert!(dphi < tol && du < tol, "φ⁻ {dphi} V, U {du} V apart");
        }
        let rest = fine.initial_state(0.5, 293.15).unwrap().x;
        let at_rest = Inputs {
            current_a: 0.0,
            ..CHARGE
        };
        let y = carry(&fine, &coarse, &rest, &at_rest);
        let want = coarse.initial_state(0.5, 293.15).unwrap().x;
        for (a, b) in y.iter().zip(&want) {
            assert!((a - b).abs() <= 1e-9 * b.abs(), "{a} against {b}");
        }
    }

    #[test]
    fn a_state_map_refuses_the_tum_scheme_by_name() {
        let (fine, tum) = (stepper(GridSpec::converged()), stepper(GridSpec::tum()));
        for (a, b) in [(&fine, &tum), (&tum, &fine)] {
            let e = StateMap::new(&a.model, &b.model).unwrap_err().to_string();
            assert!(e.contains("grid") && e.contains("finite-volume"), "{e}");
        }
    }
}
