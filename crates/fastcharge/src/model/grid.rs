//! Spatial discretisations of the SPMe: solid diffusion in a sphere and electrolyte diffusion
//! across negative electrode | separator | positive electrode.
//!
//! Two schemes, chosen per grid:
//! - [`Scheme::Tum`]: the finite differences of Moura's SPMeT exactly as the TUM VTC5A code uses
//!   them (research §1.2, §1.3, §7): interior nodes of a uniform grid, second-order one-sided
//!   boundary conditions, trapezoidal bulk averages. Used to prove the equations against the
//!   published model.
//! - [`Scheme::FiniteVolume`]: conservative finite volumes (lithium and salt conserved to solver
//!   round-off), optionally surface-refined in r. The plant's default.
//!
//! Both give the same linear structure for a particle, dc/dt = D_s·L·c + s·j, which the model
//! and the Jacobian use without knowing the scheme.

use crate::error::{in_range, Invalid};
use crate::linalg::band_add;
use crate::params::functions::OfConcentration;
use serde::{Deserialize, Serialize};

/// Which discretisation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scheme {
    Tum,
    FiniteVolume,
}

/// Grid specification; counts are intervals as the TUM code counts them
/// (Nr = 20 intervals → 19 interior radial nodes in the TUM scheme, 20 cells in finite volumes).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridSpec {
    pub scheme: Scheme,
    pub radial_intervals: usize,
    pub negative_intervals: usize,
    pub separator_intervals: usize,
    pub positive_intervals: usize,
    /// Finite volumes only: ratio of neighbouring radial cell widths from the surface inwards
    /// (1 = uniform; > 1 refines towards the surface where the current steps act).
    pub radial_growth: f64,
}

impl GridSpec {
    /// The TUM scheme exactly: Nr = 20, Nx = 10/5/10 (research §2.1).
    pub fn tum() -> Self {
        Self {
            scheme: Scheme::Tum,
            radial_intervals: 20,
            negative_intervals: 10,
            separator_intervals: 5,
            positive_intervals: 10,
            radial_growth: 1.0,
        }
    }

    /// The converged plant default: finite volumes, 20 radial cells refined towards the
    /// surface (each 1.15× the width of its outer neighbour), 10/5/10 electrolyte cells.
    /// Halving every spacing changes U by ≤ 0.7 mV and φ⁻ by ≤ 0.2 mV from 10 s after the
    /// current step on 3C and 6C charges (test `grid_convergence`, `docs/architecture.md`).
    pub fn converged() -> Self {
        Self {
            scheme: Scheme::FiniteVolume,
            radial_intervals: 20,
            negative_intervals: 10,
            separator_intervals: 5,
            positive_intervals: 10,
            radial_growth: 1.15,
        }
    }

    /// The paper's prediction grid, about 20 radial × 20 x (paper §IV), finite volumes.
    pub fn paper() -> Self {
        Self {
            scheme: Scheme::FiniteVolume,
            radial_intervals: 20,
            negative_intervals: 8,
            separator_intervals: 4,
            positive_intervals: 8,
            radial_growth: 1.0,
        }
    }

    /// Finite-volume grid with the given counts (uniform radial cells).
    pub fn finite_volume(nr: usize, nxn: usize, nxs: usize, nxp: usize) -> Self {
        Self {
            scheme: Scheme::FiniteVolume,
            radial_intervals: nr,
            negative_intervals: nxn,
            separator_intervals: nxs,
            positive_intervals: nxp,
            radial_growth: 1.0,
        }
    }

    /// Parses a grid name: `tum`, `converged` (or `default`), `paper`, or `NR,NXN,NXS,NXP`
    /// interval counts for uniform finite volumes. Errors name the value and what is allowed.
    pub fn parse(s: &str) -> Result<Self, Invalid> {
        let g = match s {
            "tum" => Self::tum(),
            "converged" | "default" => Self::converged(),
            "paper" => Self::paper(),
            _ => {
                let v: Vec<usize> = s
                    .split(',')
                    .map(|x| x.trim().parse::<usize>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| {
                        Invalid::new(
                            "grid",
                            format!("{s:?}"),
                            "tum, converged, paper, or NR,NXN,NXS,NXP as positive integers",
                        )
                    })?;
                if v.len() != 4 {
                    return Err(Invalid::new(
                        "grid",
                        format!("{s:?} ({} numbers)", v.len()),
                        "4 numbers NR,NXN,NXS,NXP",
                    ));
                }
                Self::finite_volume(v[0], v[1], v[2], v[3])
            }
        };
        g.validate()?;
        Ok(g)
    }

    /// The same grid with every spacing halved (geometric radial ratio → its square root):
    /// the reference of a grid-convergence check.
    pub fn halved(&self) -> Self {
        Self {
            radial_intervals: 2 * self.radial_intervals,
            negative_intervals: 2 * self.negative_intervals,
            separator_intervals: 2 * self.separator_intervals,
            positive_intervals: 2 * self.positive_intervals,
            radial_growth: self.radial_growth.sqrt(),
            ..*self
        }
    }

    /// Checks the counts; the error names the field, value and allowed range.
    pub fn validate(&self) -> Result<(), Invalid> {
        let min = match self.scheme {
            // the TUM boundary conditions need two interior nodes on each side of a boundary
            Scheme::Tum => 3,
            Scheme::FiniteVolume => 2,
        };
        for (name, v) in [
            ("radial_intervals", self.radial_intervals),
            ("negative_intervals", self.negative_intervals),
            ("separator_intervals", self.separator_intervals),
            ("positive_intervals", self.positive_intervals),
        ] {
            if !(min..=2000).contains(&v) {
                return Err(Invalid::new(
                    format!("grid.{name}"),
                    v,
                    format!("{min}..=2000 for the {:?} scheme", self.scheme),
                ));
            }
        }
        in_range("grid.radial_growth", self.radial_growth, 1.0, 1.5)?;
        if self.scheme == Scheme::Tum && self.radial_growth != 1.0 {
            return Err(Invalid::number(
                "grid.radial_growth",
                self.radial_growth,
                "1 for the TUM scheme, which is uniform",
            ));
        }
        Ok(())
    }
}

/// Discretised spherical particle: dc/dt = D_s·(L c) + src·j on the last state,
/// c_ss = Σ surf·c + surf_j·j/D_s, bulk·c = θ̄·c_max.
#[derive(Clone, Debug)]
pub struct ParticleGrid {
    pub n: usize,
    /// Tridiagonal L in 1/m² (D_s in m²/s multiplies it).
    pub lower: Vec<f64>,
    pub diag: Vec<f64>,
    pub upper: Vec<f64>,
    /// Coefficient of the pore-wall flux j (mol/(m² s)) in the last state's equation, 1/m.
    pub src: f64,
    /// Surface concentration: two weights on the last two states (index n−2, n−1) …
    pub surf: [f64; 2],
    /// … plus this coefficient (m) times j/D_s.
    pub surf_j: f64,
    /// Weights of the bulk average that sets D_s and k (θ̄ c_max = bulk_kin·c).
    pub bulk_kin: Vec<f64>,
    /// Weights of the bulk average used for the heat source, SOC and lithium inventory,
    /// plus a weight on c_ss (the TUM trapezoid uses c_ss as its surface node).
    pub bulk_heat: Vec<f64>,
    pub bulk_heat_ss: f64,
    /// Finite volumes: the cells' faces in r/R, centre (0) to surface (1), n + 1 of them
    /// (empty for the TUM scheme, whose states are nodes, not cells).
    pub faces: Vec<f64>,
}

impl ParticleGrid {
    pub fn new(scheme: Scheme, intervals: usize, growth: f64, radius_m: f64) -> Self {
        match scheme {
            Scheme::Tum => Self::tum(intervals, radius_m),
            Scheme::FiniteVolume => Self::finite_volume(intervals, growth, radius_m),
        }
    }

    /// Moura / TUM finite differences (research §1.2).
    fn tum(nr: usize, r: f64) -> Self {
        let n = nr - 1;
        let dr = 1.0 / nr as f64;
        let s = 1.0 / (r * r * dr * dr);
        let mut lower = vec![0.0; n];
        let mut diag = vec![0.0; n];
        let mut upper = vec![0.0; n];
        for k in 0..n {
            let i = (k + 1) as f64;
            lower[k] = s * (i - 1.0) / i;
            diag[k] = -2.0 * s;
            upper[k] = s * (i + 1.0) / i;
        }
        // last interior node: eliminate c_Nr = (4c_{N−1} − c_{N−2})/3 + σ j/D
        let kap = upper[n - 1];
        upper[n - 1] = 0.0;
        diag[n - 1] += kap * 4.0 / 3.0;
        lower[n - 1] -= kap / 3.0;
        let sigma = -2.0 * dr * r / 3.0;
        // first node: the centre value has weight (i−1)/i = 0
        lower[0] = 0.0;
        let mut bulk_kin = vec![0.0; n];
        for (k, w) in bulk_kin.iter_mut().enumerate() {
            let ri = (k + 1) as f64 * dr;
            *w = 3.0 * dr * ri * ri;
        }
        let bulk_heat = bulk_kin.clone();
        bulk_kin[n - 1] += 3.0 * dr / 2.0;
        Self {
            n,
            lower,
            diag,
            upper,
            src: kap * sigma,
            surf: [-1.0 / 3.0, 4.0 / 3.0],
            surf_j: sigma,
            bulk_kin,
            bulk_heat,
            bulk_heat_ss: 3.0 * dr / 2.0,
            faces: Vec::new(),
        }
    }

    /// Conservative finite volumes on faces refined geometrically towards the surface.
    fn finite_volume(nr: usize, growth: f64, r: f64) -> Self {
        // widths from the surface inwards: h, h q, h q², … summing to 1
        let mut widths: Vec<f64> = (0..nr).map(|k| growth.powi(k as i32)).collect();
        let total: f64 = widths.iter().sum();
        widths.iter_mut().for_each(|w| *w /= total);
        widths.reverse(); // now from the centre outwards
        let mut faces = vec![0.0; nr + 1];
        for k in 0..nr {
            faces[k + 1] = faces[k] + widths[k];
        }
        faces[nr] = 1.0;
        let vol: Vec<f64> = (0..nr)
            .map(|k| (faces[k + 1].powi(3) - faces[k].powi(3)) / 3.0)
            .collect();
        let centre: Vec<f64> = (0..nr).map(|k| 0.5 * (faces[k] + faces[k + 1])).collect();
        let s = 1.0 / (r * r);
        let mut lower = vec![0.0; nr];
        let mut diag = vec![0.0; nr];
        let mut upper = vec![0.0; nr];
        for k in 0..nr - 1 {
            let f = faces[k + 1];
            let g = s * f * f / (centre[k + 1] - centre[k]);
            // flux between k and k+1
            diag[k] -= g / vol[k];
            upper[k] += g / vol[k];
            diag[k + 1] -= g / vol[k + 1];
            lower[k + 1] += g / vol[k + 1];
        }
        let d1 = 1.0 - centre[nr - 1];
        let d2 = 1.0 - centre[nr - 2];
        let den = d2 * d2 - d1 * d1;
        let bulk: Vec<f64> = vol.iter().map(|v| 3.0 * v).collect();
        Self {
            n: nr,
            lower,
            diag,
            upper,
            src: -1.0 / (r * vol[nr - 1]),
            surf: [-d1 * d1 / den, d2 * d2 / den],
            surf_j: -r * d1 * d2 / (d1 + d2),
            bulk_kin: bulk.clone(),
            bulk_heat: bulk,
            bulk_heat_ss: 0.0,
            faces,
        }
    }

    /// y = L c (1/m² · mol/m³).
    pub fn apply(&self, c: &[f64], y: &mut [f64]) {
        let n = self.n;
        for i in 0..n {
            let mut v = self.diag[i] * c[i];
            if i > 0 {
                v += self.lower[i] * c[i - 1];
            }
            if i + 1 < n {
                v += self.upper[i] * c[i + 1];
            }
            y[i] = v;
        }
    }

    /// Linear part of c_ss (without the flux term).
    pub fn surface_linear(&self, c: &[f64]) -> f64 {
        self.surf[0] * c[self.n - 2] + self.surf[1] * c[self.n - 1]
    }

    pub fn dot(w: &[f64], c: &[f64]) -> f64 {
        w.iter().zip(c).map(|(a, b)| a * b).sum()
    }
}

/// Geometry of one electrolyte region for the grid builder.
#[derive(Clone, Copy, Debug)]
pub struct RegionGeometry {
    pub thickness_m: f64,
    pub porosity: f64,
    /// Bruggeman exponent b of this region: effective transport = ε^b · bulk.
    pub bruggeman: f64,
    pub intervals: usize,
}

impl RegionGeometry {
    /// Transport efficiency ε^b.
    pub fn efficiency(&self) -> f64 {
        self.porosity.powf(self.bruggeman)
    }
}

/// Discretised electrolyte. States are the TUM interior nodes or the finite-volume cells.
#[derive(Clone, Debug)]
pub struct ElectrolyteGrid {
    pub scheme: Scheme,
    pub n: usize,
    /// Region (0 = negative, 1 = separator, 2 = positive) of each state.
    pub region: Vec<u8>,
    /// Finite differences: each full node (0..=Nx) as a sparse combination of states.
    nodes: Vec<Vec<(usize, f64)>>,
    /// Finite differences: full node index of each state; spacing and ε^(brug−1) per state.
    node_of: Vec<usize>,
    dx: Vec<f64>,
    eps_factor: Vec<f64>,
    /// Finite volumes: face transmissivities (ε^brug/distance, 1/m) between state i and i+1,
    /// and 1/(ε Δx) per cell.
    trans: Vec<f64>,
    inv_cap: Vec<f64>,
    /// Region averages as weight vectors over states.
    pub averages: [Vec<f64>; 3],
    /// c_e at x = 0, n|s, s|p, x = L as sparse combinations of states.
    pub boundaries: [Vec<(usize, f64)>; 4],
}

/// A point of a quadrature across an electrode: (ξ = x/L, weight, c_e there as a sparse
/// combination of electrolyte states).
pub type Sample = (f64, f64, Vec<(usize, f64)>);

impl ElectrolyteGrid {
    pub fn new(scheme: Scheme, regions: [RegionGeometry; 3]) -> Self {
        match scheme {
            Scheme::Tum => Self::tum(regions),
            Scheme::FiniteVolume => Self::finite_volume(regions),
        }
    }

    fn tum(regions: [RegionGeometry; 3]) -> Self {
        let nk: Vec<usize> = regions.iter().map(|r| r.intervals).collect();
        let n = nk.iter().map(|k| k - 1).sum();
        let nx: usize = nk.iter().sum();
        let dx: Vec<f64> = regions
            .iter()
            .map(|r| r.thickness_m / r.intervals as f64)
            .collect();
        let a: Vec<f64> = regions
            .iter()
            .zip(&dx)
            .map(|(r, d)| r.efficiency() / (2.0 * d))
            .collect();
        // full node index of region starts: 0, Nn, Nn+Ns, Nx
        let starts = [0, nk[0], nk[0] + nk[1], nx];
        let mut nodes: Vec<Vec<(usize, f64)>> = vec![Vec::new(); nx + 1];
        let mut node_of = Vec::with_capacity(n);
        let mut region = Vec::with_capacity(n);
        let mut sdx = Vec::with_capacity(n);
        let mut eps_factor = Vec::with_capacity(n);
        let mut s = 0;
        for k in 0..3 {
            for m in starts[k] + 1..starts[k + 1] {
                nodes[m] = vec![(s, 1.0)];
                node_of.push(m);
                region.push(k as u8);
                sdx.push(dx[k]);
                eps_factor.push(regions[k].porosity.powf(regions[k].bruggeman - 1.0));
                s += 1;
            }
        }
        let st = |m: usize| nodes[m][0].0;
        // zero flux at x = 0 and x = L (second-order one-sided)
        let c0 = vec![(st(1), 4.0 / 3.0), (st(2), -1.0 / 3.0)];
        let cl = vec![(st(nx - 1), 4.0 / 3.0), (st(nx - 2), -1.0 / 3.0)];
        // continuity of ε^brug ∂c/∂x at the interfaces
        let iface = |m: usize, kl: usize, kr: usize| {
            let d = 3.0 * (a[kl] + a[kr]);
            vec![
                (st(m - 1), 4.0 * a[kl] / d),
                (st(m - 2), -a[kl] / d),
                (st(m + 1), 4.0 * a[kr] / d),
                (st(m + 2), -a[kr] / d),
            ]
        };
        let cns = iface(starts[1], 0, 1);
        let csp = iface(starts[2], 1, 2);
        nodes[0] = c0.clone();
        nodes[starts[1]] = cns.clone();
        nodes[starts[2]] = csp.clone();
        nodes[nx] = cl.clone();
        // region averages: node means including both end nodes (TUM)
        let averages: [Vec<f64>; 3] = std::array::from_fn(|k| {
            let mut w = vec![0.0; n];
            let cnt = (starts[k + 1] - starts[k] + 1) as f64;
            for node in &nodes[starts[k]..=starts[k + 1]] {
                for &(j, c) in node {
                    w[j] += c / cnt;
                }
            }
            w
        });
        Self {
            scheme: Scheme::Tum,
            n,
            region,
            nodes,
            node_of,
            dx: sdx,
            eps_factor,
            trans: Vec::new(),
            inv_cap: Vec::new(),
            averages,
            boundaries: [c0, cns, csp, cl],
        }
    }

    fn finite_volume(regions: [RegionGeometry; 3]) -> Self {
        let mut region = Vec::new();
        let mut dx = Vec::new();
        let mut eps = Vec::new();
        // transport efficiency ε^b of each cell
        let mut tau = Vec::new();
        for (k, r) in regions.iter().enumerate() {
            for _ in 0..r.intervals {
                region.push(k as u8);
                dx.push(r.thickness_m / r.intervals as f64);
                eps.push(r.porosity);
                tau.push(r.efficiency());
            }
        }
        let n = region.len();
        // series resistance of the two half cells: 1/T = Δx_L/(2 ε_L^b_L) + Δx_R/(2 ε_R^b_R)
        let trans: Vec<f64> = (0..n - 1)
            .map(|i| 1.0 / (dx[i] / (2.0 * tau[i]) + dx[i + 1] / (2.0 * tau[i + 1])))
            .collect();
        let inv_cap: Vec<f64> = (0..n).map(|i| 1.0 / (eps[i] * dx[i])).collect();
        let averages: [Vec<f64>; 3] = std::array::from_fn(|k| {
            let cnt = regions[k].intervals as f64;
            region
                .iter()
                .map(|&r| if r as usize == k { 1.0 / cnt } else { 0.0 })
                .collect()
        });
        let nn = regions[0].intervals;
        let ns = regions[1].intervals;
        // x = 0, L: zero-slope quadratic through the first two cell centres
        let c0 = vec![(0, 9.0 / 8.0), (1, -1.0 / 8.0)];
        let cl = vec![(n - 1, 9.0 / 8.0), (n - 2, -1.0 / 8.0)];
        // interfaces: the value that makes the two half-cell fluxes equal
        let iface = |l: usize| {
            let wl = 2.0 * tau[l] / dx[l];
            let wr = 2.0 * tau[l + 1] / dx[l + 1];
            vec![(l, wl / (wl + wr)), (l + 1, wr / (wl + wr))]
        };
        let boundaries = [c0, iface(nn - 1), iface(nn + ns - 1), cl];
        Self {
            scheme: Scheme::FiniteVolume,
            n,
            region,
            nodes: Vec::new(),
            node_of: Vec::new(),
            dx,
            eps_factor: Vec::new(),
            trans,
            inv_cap,
            averages,
            boundaries,
        }
    }

    /// Finite volumes: each cell's left face and width in m from x = 0 (the negative current
    /// collector) and its porosity ε (None for the TUM scheme, whose states are nodes).
    pub fn cells(&self) -> Option<Vec<(f64, f64, f64)>> {
        (self.scheme == Scheme::FiniteVolume).then(|| {
            let mut x = 0.0;
            self.dx
                .iter()
                .zip(&self.inv_cap)
                .map(|(&dx, &ic)| {
                    let cell = (x, dx, 1.0 / (ic * dx));
                    x += dx;
                    cell
                })
                .collect()
        })
    }

    /// A quadrature of the negative electrode for quantities that vary across it (the side
    /// reactions' local rates): (ξ = x/L⁻ in [0, 1], weight, c_e there as a combination of
    /// states). The weights are those of `averages[0]` (the TUM scheme's node means including
    /// both end nodes; finite volumes' cell centres), so the samples' mean of c_e is c̄_e⁻.
    pub fn negative_samples(&self) -> Vec<Sample> {
        let nn = self.region.iter().filter(|&&r| r == 0).count();
        match self.scheme {
            Scheme::Tum => {
                // states 0..nn are the interior nodes 1..=nn of nn + 1 intervals
                let intervals = nn + 1;
                (0..=intervals)
                    .map(|m| {
                        let w = 1.0 / (intervals + 1) as f64;
                        (m as f64 / intervals as f64, w, self.nodes[m].clone())
                    })
                    .collect()
            }
            Scheme::FiniteVolume => (0..nn)
                .map(|j| {
                    (
                        (j as f64 + 0.5) / nn as f64,
                        1.0 / nn as f64,
                        vec![(j, 1.0)],
                    )
                })
                .collect(),
        }
    }

    fn node_value(&self, m: usize, c: &[f64]) -> f64 {
        self.nodes[m].iter().map(|&(j, w)| w * c[j]).sum()
    }

    pub fn combo(w: &[(usize, f64)], c: &[f64]) -> f64 {
        w.iter().map(|&(j, a)| a * c[j]).sum()
    }

    /// Salt transport term without the reaction source, out_i = ∂c_i/∂t, for D_e as a function
    /// of c (at the cell's temperature; or ∂D_e/∂T, which gives the transport's ∂/∂T: it is
    /// linear in D_e).
    pub fn transport(&self, c: &[f64], de: &impl OfConcentration, out: &mut [f64]) {
        match self.scheme {
            Scheme::Tum => {
                for (i, o) in out.iter_mut().enumerate() {
                    let m = self.node_of[i];
                    let cl = self.node_value(m - 1, c);
                    let cr = self.node_value(m + 1, c);
                    let ci = c[i];
                    let h = self.dx[i];
                    let g = (cr - cl) / (2.0 * h);
                    let lap = (cr - 2.0 * ci + cl) / (h * h);
                    let (d, dd) = de.eval(ci);
                    *o = self.eps_factor[i] * (dd * g * g + d * lap);
                }
            }
            Scheme::FiniteVolume => {
                out.iter_mut().for_each(|o| *o = 0.0);
                for f in 0..self.n - 1 {
                    let (d, _) = de.eval(0.5 * (c[f] + c[f + 1]));
                    let flux = self.trans[f] * d * (c[f + 1] - c[f]);
                    out[f] += flux * self.inv_cap[f];
                    out[f + 1] -= flux * self.inv_cap[f + 1];
                }
            }
        }
    }

    /// Adds ∂transport/∂c into the band of `jac` at offset `off`, and writes the transport
    /// itself (as [`transport`](Self::transport)) into `transport`: the Jacobian's temperature
    /// column is made from it for a separable D_e, which is then looked up once per face.
    pub fn add_jacobian(
        &self,
        c: &[f64],
        de: &impl OfConcentration,
        band: &mut [[f64; crate::linalg::W]],
        off: usize,
        transport: &mut [f64],
    ) {
        match self.scheme {
            Scheme::Tum => {
                for i in 0..self.n {
                    let m = self.node_of[i];
                    let cl = self.node_value(m - 1, c);
                    let cr = self.node_value(m + 1, c);
                    let ci = c[i];
                    let h = self.dx[i];
                    let g = (cr - cl) / (2.0 * h);
                    let lap = (cr - 2.0 * ci + cl) / (h * h);
                    let (d, dd, ddd) = de.eval2(ci);
                    transport[i] = self.eps_factor[i] * (dd * g * g + d * lap);
                    let e = self.eps_factor[i];
                    band_add(
                        band,
                        off + i,
                        off + i,
                        e * (ddd * g * g + dd * lap - 2.0 * d / (h * h)),
                    );
                    let dr = e * (dd * 2.0 * g / (2.0 * h) + d / (h * h));
                    let dl = e * (-dd * 2.0 * g / (2.0 * h) + d / (h * h));
                    for &(j, w) in &self.nodes[m + 1] {
                        band_add(band, off + i, off + j, dr * w);
                    }
                    for &(j, w) in &self.nodes[m - 1] {
                        band_add(band, off + i, off + j, dl * w);
                    }
                }
            }
            Scheme::FiniteVolume => {
                transport.iter_mut().for_each(|o| *o = 0.0);
                for f in 0..self.n - 1 {
                    let (d, dd) = de.eval(0.5 * (c[f] + c[f + 1]));
                    let diff = c[f + 1] - c[f];
                    let flux = self.trans[f] * d * diff;
                    transport[f] += flux * self.inv_cap[f];
                    transport[f + 1] -= flux * self.inv_cap[f + 1];
                    let t = self.trans[f];
                    let dfl = t * (0.5 * dd * diff - d);
                    let dfr = t * (0.5 * dd * diff + d);
                    let (a, b) = (self.inv_cap[f], self.inv_cap[f + 1]);
                    band_add(band, off + f, off + f, dfl * a);
                    band_add(band, off + f, off + f + 1, dfr * a);
                    band_add(band, off + f + 1, off + f, -dfl * b);
                    band_add(band, off + f + 1, off + f + 1, -dfr * b);
                }
            }
        }
    }

    /// Weight of each state in the salt inventory Σ ε Δx c (mol/m² of plate), finite volumes;
    /// for the TUM scheme the trapezoid over nodes (not exactly conserved).
    pub fn inventory_weights(&self, regions: &[RegionGeometry; 3]) -> Vec<f64> {
        match self.scheme {
            Scheme::FiniteVolume => self.inv_cap.iter().map(|v| 1.0 / v).collect(),
            Scheme::Tum => {
                let mut w = vec![0.0; self.n];
                for (k, r) in regions.iter().enumerate() {
                    let avg = &self.averages[k];
                    for j in 0..self.n {
                        w[j] += avg[j] * r.thickness_m * r.porosity;
                    }
                }
                w
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn particle_operators_conserve_and_keep_constants() {
        for (scheme, g) in [
            (Scheme::Tum, 1.0),
            (Scheme::FiniteVolume, 1.0),
            (Scheme::FiniteVolume, 1.1),
        ] {
            let p = ParticleGrid::new(scheme, 20, g, 5e-6);
            let c = vec![1000.0; p.n];
            let mut y = vec![0.0; p.n];
            p.apply(&c, &mut y);
            // a uniform profile has no diffusion
            for v in &y {
                assert!(
                    v.abs() < 1e-6 * 1000.0 / (5e-6f64 * 5e-6),
                    "{scheme:?}: {v}"
                );
            }
            assert!((p.surface_linear(&c) - 1000.0).abs() < 1e-9);
            if scheme == Scheme::FiniteVolume {
                // Σ V L = 0 : diffusion does not change the inventory
                let s: f64 = (0..p.n)
                    .map(|j| {
                        let mut e = vec![0.0; p.n];
                        e[j] = 1.0;
                        p.apply(&e, &mut y);
                        ParticleGrid::dot(&p.bulk_heat, &y)
                    })
                    .map(f64::abs)
                    .sum();
                assert!(s < 1e-12 / (5e-6f64 * 5e-6), "{s}");
                let w: f64 = p.bulk_heat.iter().sum();
                assert!((w - 1.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn electrolyte_uniform_is_steady() {
        let regions = [
            RegionGeometry {
                thickness_m: 50e-6,
                porosity: 0.3,
                bruggeman: 1.5,
                intervals: 10,
            },
            RegionGeometry {
                thickness_m: 10e-6,
                porosity: 0.5,
                bruggeman: 2.0,
                intervals: 5,
            },
            RegionGeometry {
                thickness_m: 40e-6,
                porosity: 0.2,
                bruggeman: 1.7,
                intervals: 10,
            },
        ];
        let de = crate::params::ConcentrationFunction::Exponential {
            prefactor: 6.5e-10,
            rate_per_mol_per_l: -0.7,
        };
        for scheme in [Scheme::Tum, Scheme::FiniteVolume] {
            let g = ElectrolyteGrid::new(scheme, regions);
            let c = vec![1000.0; g.n];
            let mut out = vec![0.0; g.n];
            g.transport(&c, &de, &mut out);
            assert!(out.iter().all(|v| v.abs() < 1e-9), "{scheme:?}");
            for k in 0..3 {
                let w: f64 = g.averages[k].iter().sum();
                assert!((w - 1.0).abs() < 1e-12);
            }
            for b in &g.boundaries {
                assert!((ElectrolyteGrid::combo(b, &c) - 1000.0).abs() < 1e-9);
            }
        }
    }
}
