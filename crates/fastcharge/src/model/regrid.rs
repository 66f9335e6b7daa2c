//! A state of one finite-volume grid carried onto another of the same cell, conserving the
//! lithium in each particle and the salt in the electrolyte.
//!
//! Why: an estimator is cheapest on a coarse grid (its update is dense in the state), a
//! controller most accurate on the converged one, and the two must agree on one state. The map
//! is linear and built once: each source cell's profile is taken linear about its centroid
//! (r²-weighted in the sphere), its slope from its neighbours' means and, in the particle's
//! last cell, towards the surface concentration at r = R; so every source cell keeps its own
//! average — the lithium and the salt are kept cell by cell, and a grid onto itself is the
//! identity. Each target cell takes the exact average of that profile over it.
//! Temperatures and side-reaction states are copied.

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

/// A value as a sparse combination of the source's columns.
type Combo = Vec<(usize, f64)>;

/// One source cell of a reconstruction: its faces (a, b), its centroid x̄ (weighted by
/// x^power), and its profile c(x) = c̄ + s (x − x̄) with c̄ and the slope s as combinations of
/// the source's columns. Any slope keeps the cell's own average (the profile is linear about
/// the centroid), so the reconstruction conserves what the source holds, cell by cell.
struct Piece {
    a: f64,
    b: f64,
    centroid: f64,
    mean: Combo,
    slope: Combo,
}

/// ∫ x^(power + k) dx over [lo, hi].
fn moment(power: i32, k: i32, lo: f64, hi: f64) -> f64 {
    let q = power + k + 1;
    (hi.powi(q) - lo.powi(q)) / q as f64
}

/// The centroid of [a, b] weighted by x^power.
fn centroid(power: i32, a: f64, b: f64) -> f64 {
    moment(power, 1, a, b) / moment(power, 0, a, b)
}

/// A known value at a face: its position and the value as a combination of the columns.
type Anchor = Option<(f64, Combo)>;

/// The slope through a cell's mean at its centroid `xc` and the value at an anchor.
fn slope_to(k: usize, xc: f64, (edge, value): &(f64, Combo)) -> Combo {
    let d = edge - xc;
    let mut v: Combo = value.iter().map(|&(j, c)| (j, c / d)).collect();
    v.push((k, -1.0 / d));
    v
}

/// The cells on `faces` with their slopes: towards an anchor where the cell has one on one
/// side (the particle's surface concentration, the electrolyte's values at the walls and at
/// the region interfaces, where its gradient has a kink), the mean of the two where it has
/// both, else between its neighbours' centroids (one-sided at the ends).
fn pieces(faces: &[f64], power: i32, anchors: &[(Anchor, Anchor)]) -> Vec<Piece> {
    let n = faces.len() - 1;
    let xc: Vec<f64> = (0..n)
        .map(|k| centroid(power, faces[k], faces[k + 1]))
        .collect();
    let diff = |i: usize, j: usize| -> Combo {
        let d = xc[j] - xc[i];
        vec![(j, 1.0 / d), (i, -1.0 / d)]
    };
    (0..n)
        .map(|k| {
            let slope = match &anchors[k] {
                (Some(l), Some(r)) => {
                    let mut v = slope_to(k, xc[k], l);
                    v.extend(slope_to(k, xc[k], r));
                    v.iter_mut().for_each(|t| t.1 *= 0.5);
                    v
                }
                (Some(a), None) | (None, Some(a)) => slope_to(k, xc[k], a),
                (None, None) if n == 1 => Vec::new(),
                (None, None) if k == 0 => diff(0, 1),
                (None, None) if k == n - 1 => diff(n - 2, n - 1),
                (None, None) => diff(k - 1, k + 1),
            };
            Piece {
                a: faces[k],
                b: faces[k + 1],
                centroid: xc[k],
                mean: vec![(k, 1.0)],
                slope,
            }
        })
        .collect()
}

/// Averages of the reconstruction over each target cell (a, b), weighted by x^power, as rows
/// over `cols` source columns: exact integrals of each piece over its overlap with the cell.
fn cell_averages(pieces: &[Piece], cols: usize, cells: &[(f64, f64)], power: i32) -> Vec<f64> {
    let mut m = vec![0.0; cells.len() * cols];
    for (r, &(a, b)) in cells.iter().enumerate() {
        let row = &mut m[r * cols..(r + 1) * cols];
        let vol = moment(power, 0, a, b);
        for p in pieces {
            let (lo, hi) = (a.max(p.a), b.min(p.b));
            if hi <= lo {
                continue;
            }
            let (m0, m1) = (moment(power, 0, lo, hi), moment(power, 1, lo, hi));
            // ∫ (c̄ + s (x − x̄)) x^power over [lo, hi]
            for &(j, c) in &p.mean {
                row[j] += c * m0 / vol;
            }
            for &(j, c) in &p.slope {
                row[j] += c * (m1 - p.centroid * m0) / vol;
            }
        }
    }
    m
}

fn particle_map(from: &ParticleGrid, to: &ParticleGrid) -> Linear {
    let n = from.n;
    // the last cell's profile reaches the surface concentration (column n) at r = R
    let mut anchors: Vec<(Anchor, Anchor)> = vec![(None, None); n];
    anchors[n - 1].1 = Some((1.0, vec![(n, 1.0)]));
    let pieces = pieces(&from.faces, 2, &anchors);
    let cells: Vec<(f64, f64)> = to.faces.windows(2).map(|f| (f[0], f[1])).collect();
    Linear {
        cols: n + 1,
        m: cell_averages(&pieces, n + 1, &cells, 2),
    }
}

fn electrolyte_map(from: &ElectrolyteGrid, to: &ElectrolyteGrid) -> Result<Linear, ModelError> {
    let (Some(fc), Some(tc)) = (from.cells(), to.cells()) else {
        return Err(not_finite_volume());
    };
    // both grids put the region boundaries at the same x: every overlap lies in one region
    // (one porosity), so the salt is kept as the concentration is
    let bounds = |c: &[(f64, f64, f64)], region: &[u8]| -> Vec<f64> {
        (0..c.len() - 1)
            .filter(|&k| region[k] != region[k + 1])
            .map(|k| c[k].0 + c[k].1)
            .chain(std::iter::once(c[c.len() - 1].0 + c[c.len() - 1].1))
            .collect()
    };
    let (bf, bt) = (bounds(&fc, &from.region), bounds(&tc, &to.region));
    if bf.len() != bt.len()
        || bf
            .iter()
            .zip(&bt)
            .any(|(a, b)| (a - b).abs() > 1e-9 * a.max(*b))
    {
        return Err(ModelError::InvalidInput(Invalid::new(
            "grid",
            format!("electrolyte regions ending at {bt:.4?} m onto ones ending at {bf:.4?} m"),
            "two grids of the same cell",
        )));
    }
    let mut faces: Vec<f64> = fc.iter().map(|&(x, _, _)| x).collect();
    faces.push(bf[bf.len() - 1]);
    // the walls' and the interfaces' values, from the grid's own flux-matching combinations
    let n = fc.len();
    let mut anchors: Vec<(Anchor, Anchor)> = vec![(None, None); n];
    anchors[0].0 = Some((0.0, from.boundaries[0].clone()));
    anchors[n - 1].1 = Some((faces[n], from.boundaries[3].clone()));
    for (i, k) in (0..n - 1)
        .filter(|&k| from.region[k] != from.region[k + 1])
        .enumerate()
    {
        let at = Some((faces[k + 1], from.boundaries[i + 1].clone()));
        anchors[k].1 = at.clone();
        anchors[k + 1].0 = at;
    }
    let pieces = pieces(&faces, 0, &anchors);
    let cells: Vec<(f64, f64)> = tc.iter().map(|&(x, dx, _)| (x, x + dx)).collect();
    Ok(Linear {
        cols: fc.len(),
        m: cell_averages(&pieces, fc.len(), &cells, 0),
    })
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
    /// solids, the salt and the SOC are kept to round-off and the temperatures copied; a grid
    /// onto itself is the identity. Onto the reduced grid φ⁻ and U move by that grid's own
    /// error (≤ 2 mV; measured 0.68 and 1.63 mV); back onto the converged grid — the direction
    /// a reduced-state filter serves the MPC — the converged model reads the reduced
    /// estimate's φ⁻ and U within 0.5 mV (measured 0.00 and 0.30 mV: the last cell's profile
    /// reaches the surface concentration). A state at rest (uniform profiles) is carried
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
        // a grid onto itself is the identity (every cell keeps its average)
        let same = carry(&fine, &fine, &x, &CHARGE);
        for (a, b) in same.iter().zip(&x) {
            assert!((a - b).abs() <= 1e-9 * b.abs(), "{a} against {b}");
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
