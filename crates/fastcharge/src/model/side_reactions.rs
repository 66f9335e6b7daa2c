//! Side reactions on the negative particles: SEI growth and lithium plating (PyBaMM's
//! `SEIGrowth` and `Plating` submodels with "x-average side reactions", O'Kane et al. 2022),
//! and the SPMe's potential profile across the negative electrode that drives them.
//!
//! States (see [`StateLayout`]): the SEI thickness L_sei in m, the reversibly plated lithium
//! c_Li and the dead lithium c_dead in mol per m³ of negative electrode. Currents are
//! interfacial current densities in A/m² in PyBaMM's sign (< 0: lithium taken from the cell).
//!
//! - SEI (Marquis 2020 §5.6.4 eqs. 5.91–5.92, Yang et al. 2017), Arrhenius in T:
//!   solvent-diffusion limited j_sei = −F D_sol c_sol/L_sei; reaction limited
//!   j_sei = −j0_sei exp(−α F (η − U_sei)/(R T)); EC reaction limited, the two in series.
//!   dL_sei/dt = −V̄ j_sei/(F z_sei); its film adds ρ_sei ΔL/(a L A) to R_f.
//! - Plating (O'Kane 2020 eq. 3, 2022): j_Li = F k_Li [c_Li e^{(1−α) F η/RT} − c_e e^{−α F η/RT}],
//!   η = φ_s − φ_e − U_Li less the film drop (PyBaMM: Δφ + η_film; U_Li = 0),
//!   dc_Li/dt = −a j_Li/F − γ c_Li, dc_dead/dt = γ c_Li, γ = γ₀ L_sei,0/L_sei.
//! - Both take their lithium from the negative particle's flux: the intercalation flux is
//!   j_int = j_tot − (j_sei + j_Li)/F, so cyclable plus lost lithium is conserved. The
//!   electrolyte's source keeps the total current (every reaction consumes Li⁺), and the
//!   overpotential keeps j_tot, as PyBaMM's SPMe ("eta_r is calculated using j_tot_av instead
//!   of j", `CurrentForInverseKinetics`). The surface concentration differs from PyBaMM's:
//!   PyBaMM extrapolates it from the particle's states alone (whose boundary flux is j_int);
//!   the finite-volume scheme here adds the boundary flux's sub-cell gradient, with j_tot
//!   (j_int would make c_ss depend on the plating rate that depends on c_ss: an implicit loop
//!   in every evaluation). The surface value is then off by the side current's share of that
//!   sub-cell term — within the 3–4 % by which the plating loss differs from PyBaMM's.
//!
//! Deviations chosen here, not in PyBaMM: κ and the thermodynamic factor of the potential
//! profile at c̄_e⁻ (PyBaMM: the whole-cell average; the kinetics here use c̄_e⁻ too); without
//! SEI growth the dead-lithium decay is γ₀ (PyBaMM's L_sei would be 0); the plated lithium is
//! floored at 0 in the stripping term (PyBaMM floors it at a small tolerance).
//!
//! The potential η the reactions see across the electrode (research §1.4; PyBaMM's composite
//! SPMe, `composite_conductivity.py` and `composite_ohm.py`) is, at ξ = x/L⁻,
//! η(ξ) = η̄ − (I/A) [L⁻/σ (ξ²/2 − ξ + 1/3) + L⁻/(κ ε^b) (ξ²/2 − 1/6)]
//!        − 2 (1 − t⁺) χ R T/F (ln c_e(ξ) − ⟨ln c_e⟩⁻),
//! whose x-average is η̄; at ξ = 1 (the separator) it is lowest on charge.

use super::kinetics::Partials;
use super::{Model, Point, StateLayout};
use crate::linalg::BandedLowRank;
use crate::model::grid::ElectrolyteGrid;
use crate::params::{CellParameters, PlatingModel, SeiFilm, SeiModel, SidePotential};

/// Largest exponent a Butler–Volmer term is evaluated at (e^300 ≈ 2e130: finite, and far
/// beyond any rate a step can resolve).
const MAX_EXPONENT: f64 = 300.0;

/// A point of the negative electrode's quadrature: ξ, weight, c_e there as a combination of
/// electrolyte states.
#[derive(Clone, Debug)]
struct Sample {
    xi: f64,
    weight: f64,
    combo: Vec<(usize, f64)>,
}

/// Points of the quadrature across the negative electrode.
const NG: usize = 4;

/// Gauss–Legendre, 4 points on [0, 1]: exact for polynomials to degree 7. The integrand, a
/// Butler–Volmer rate of η(ξ), is smooth (η is quadratic in ξ plus ln c_e(ξ)); 4 points
/// instead of every grid node keep the side reactions' cost per evaluation small (measured
/// against the grid's own node quadrature in the tests).
const GAUSS: [(f64, f64); NG] = [
    (0.069_431_844_202_973_7, 0.173_927_422_568_726_9),
    (0.330_009_478_207_571_9, 0.326_072_577_431_273_1),
    (0.669_990_521_792_428_1, 0.326_072_577_431_273_1),
    (0.930_568_155_797_026_3, 0.173_927_422_568_726_9),
];

/// The SPMe's potential profile across the negative electrode. Always built: the separator
/// potential is an output of every run.
#[derive(Clone, Debug)]
pub(super) struct Profile {
    /// The Gauss points, c_e at each interpolated linearly between the grid's values.
    samples: [Sample; NG],
    /// c_e at the negative/separator interface and c̄_e⁻ as combinations of electrolyte states.
    separator: Vec<(usize, f64)>,
    average: Vec<(usize, f64)>,
}

/// c_e at ξ as a combination of states, linear between the grid's knots (ξ ascending).
fn interpolate(knots: &[(f64, Vec<(usize, f64)>)], xi: f64) -> Vec<(usize, f64)> {
    let k = knots
        .windows(2)
        .position(|w| xi <= w[1].0)
        .unwrap_or(knots.len() - 2);
    let ((x0, c0), (x1, c1)) = (&knots[k], &knots[k + 1]);
    let t = (xi - x0) / (x1 - x0);
    let mut out: Vec<(usize, f64)> = vec![];
    for (w, c) in [(1.0 - t, c0), (t, c1)] {
        for &(j, v) in c {
            match out.iter_mut().find(|e| e.0 == j) {
                Some(e) => e.1 += w * v,
                None => out.push((j, w * v)),
            }
        }
    }
    out
}

impl Profile {
    pub(super) fn new(grid: &ElectrolyteGrid) -> Self {
        // the grid's values across the electrode, with its boundary values at ξ = 0 and 1
        let mut knots: Vec<(f64, Vec<(usize, f64)>)> = vec![];
        let samples = grid.negative_samples();
        if samples[0].0 > 0.0 {
            knots.push((0.0, grid.boundaries[0].clone()));
        }
        knots.extend(samples.into_iter().map(|(xi, _, c)| (xi, c)));
        if knots.last().is_some_and(|k| k.0 < 1.0) {
            knots.push((1.0, grid.boundaries[1].clone()));
        }
        Profile {
            samples: GAUSS.map(|(xi, weight)| Sample {
                xi,
                weight,
                combo: interpolate(&knots, xi),
            }),
            separator: grid.boundaries[1].clone(),
            average: grid.averages[0]
                .iter()
                .enumerate()
                .filter(|(_, w)| **w != 0.0)
                .map(|(j, w)| (j, *w))
                .collect(),
        }
    }
}

/// The profile's shared quantities at one point.
struct ProfileAt {
    /// c_e at the Gauss points (floored at 1e-9 mol/m³) and ⟨ln c_e⟩ over the electrode.
    c: [f64; NG],
    ln_avg: f64,
    /// κ(c̄_e⁻, T) in S/m and its slopes in c and T.
    kappa: f64,
    kappa_dc: f64,
    kappa_dt: f64,
    /// 2 (1 − t⁺) R T/F in V, the thermodynamic factor at c̄_e⁻ and its slope.
    rt_f2: f64,
    tf: f64,
    tf_dc: f64,
    current: f64,
    t: f64,
}

/// The profile's correction η(ξ) − η̄ at one ξ, and its partials.
#[derive(Clone, Copy, Default)]
struct Correction {
    value: f64,
    d_i: f64,
    d_t: f64,
    /// ∂/∂c̄_e⁻ (through κ and the thermodynamic factor).
    d_ce_avg: f64,
    /// ∂/∂ln c_e(ξ) and ∂/∂⟨ln c_e⟩.
    d_ln_c: f64,
    d_ln_avg: f64,
}

fn combo(w: &[(usize, f64)], ce: &[f64]) -> f64 {
    ElectrolyteGrid::combo(w, ce)
}

/// Adds `scale` × the combination's weights into `out` at the electrolyte's offset.
fn spread(w: &[(usize, f64)], scale: f64, offset: usize, out: &mut [f64]) {
    for &(j, c) in w {
        out[offset + j] += scale * c;
    }
}

impl Model {
    fn profile_at(&self, x: &[f64], pt: &Point) -> ProfileAt {
        let ce = &x[self.layout.electrolyte.clone()];
        let t = pt.t_core;
        let c = self
            .profile
            .samples
            .each_ref()
            .map(|s| combo(&s.combo, ce).max(1e-9));
        let ln_avg = self
            .profile
            .samples
            .iter()
            .zip(&c)
            .map(|(s, c)| s.weight * c.ln())
            .sum();
        let [kv, kdc, kdt] = pt.kappa_neg;
        let [tf, tf_dc] = pt.tf_neg;
        ProfileAt {
            c,
            ln_avg,
            kappa: kv,
            kappa_dc: kdc,
            kappa_dt: kdt,
            rt_f2: 2.0 * self.d.r * t / self.d.f * self.d.one_minus_t,
            tf,
            tf_dc,
            current: pt.current_a,
            t,
        }
    }

    /// η(ξ) − η̄ at the electrolyte concentration `c` there (module doc).
    fn correction(&self, at: &ProfileAt, xi: f64, c: f64) -> Correction {
        let d = &self.d;
        let s = xi * xi / 2.0 - xi + 1.0 / 3.0;
        let e = xi * xi / 2.0 - 1.0 / 6.0;
        let ohm = s * d.solid_geom_neg + e * d.electrolyte_geom_neg / at.kappa;
        let dl = c.max(1e-9).ln() - at.ln_avg;
        let chi = at.rt_f2 * at.tf;
        let i = at.current;
        let de_dk = i * e * d.electrolyte_geom_neg / (at.kappa * at.kappa);
        Correction {
            value: -i * ohm - chi * dl,
            d_i: -ohm,
            d_t: de_dk * at.kappa_dt - chi / at.t * dl,
            d_ce_avg: de_dk * at.kappa_dc - at.rt_f2 * at.tf_dc * dl,
            d_ln_c: -chi,
            d_ln_avg: chi,
        }
    }

    /// Adds `scale` × ∂(correction)/∂x into `out` (c at ξ given by `w`, its value `c`);
    /// returns `scale` × ∂/∂I. The parts through c̄_e⁻ and ⟨ln c_e⟩ are summed into `acc`
    /// to be spread once ([`Self::spread_profile`]).
    fn add_correction(
        &self,
        corr: &Correction,
        w: &[(usize, f64)],
        c: f64,
        scale: f64,
        acc: &mut [f64; 2],
        out: &mut [f64],
    ) -> f64 {
        let r = self.layout.electrolyte.clone();
        let c = c.max(1e-9);
        out[self.layout.core] += scale * corr.d_t;
        spread(w, scale * corr.d_ln_c / c, r.start, out);
        acc[0] += scale * corr.d_ce_avg;
        acc[1] += scale * corr.d_ln_avg;
        scale * corr.d_i
    }

    /// Spreads coefficients on c̄_e⁻ and ⟨ln c_e⟩ onto the electrolyte states.
    fn spread_profile(&self, at: &ProfileAt, acc: [f64; 2], out: &mut [f64]) {
        let start = self.layout.electrolyte.start;
        spread(&self.profile.average, acc[0], start, out);
        if acc[1] != 0.0 {
            for (s, c) in self.profile.samples.iter().zip(&at.c) {
                spread(&s.combo, acc[1] * s.weight / c, start, out);
            }
        }
    }

    /// φ⁻ at the separator interface in V (an output of every run) and, with `grad`, its
    /// gradient added into the vector (returning ∂/∂I).
    pub(super) fn separator_potential(
        &self,
        x: &[f64],
        pt: &Point,
        grad: Option<&mut [f64]>,
    ) -> (f64, f64) {
        let at = self.profile_at(x, pt);
        let ce = &x[self.layout.electrolyte.clone()];
        let c = combo(&self.profile.separator, ce);
        let corr = self.correction(&at, 1.0, c);
        let value = pt.phi.value + corr.value;
        let Some(out) = grad else {
            return (value, 0.0);
        };
        let mut d_i = self.add_partials(pt, Some(&pt.phi), 1.0, out);
        let mut acc = [0.0; 2];
        d_i += self.add_correction(&corr, &self.profile.separator, c, 1.0, &mut acc, out);
        self.spread_profile(&at, acc, out);
        (value, d_i)
    }
}

/// Side-reaction constants derived from the parameter set.
#[derive(Clone, Debug)]
pub(super) struct SideDerived {
    sei: Option<SeiDerived>,
    plating: Option<PlatingDerived>,
    potential: SidePotential,
    /// Initial SEI thickness in m (the dead-lithium decay's reference even without SEI).
    l0: f64,
    /// a⁻ in 1/m, the negative electrode's volume L⁻ A in m³, the particle's surface source.
    a: f64,
    volume: f64,
    src: f64,
    f: f64,
    r: f64,
}

#[derive(Clone, Debug)]
struct SeiDerived {
    model: SeiModel,
    vbar: f64,
    z: f64,
    /// ρ_sei/(a L A) in Ω/m and the thickness its film counts from (L_sei,0 or 0).
    film_per_m: f64,
    film_from: f64,
    e_act: f64,
    t_ref: f64,
    d_sol_c_sol: f64,
    j0: f64,
    u_sei: f64,
    alpha: f64,
    k_ec: f64,
    d_ec: f64,
    c_ec: f64,
}

#[derive(Clone, Debug)]
struct PlatingDerived {
    model: PlatingModel,
    k: f64,
    alpha_p: f64,
    gamma0: f64,
    c0: f64,
    e_act: f64,
    t_ref: f64,
}

/// The side reactions' rates at one point (A/m², < 0: lithium taken from the cell).
#[derive(Clone, Copy, Debug, Default)]
pub struct SidePoint {
    pub sei_a_per_m2: f64,
    pub plating_a_per_m2: f64,
}

/// One local rate and its partials: in η (V), c_e (mol/m³), T at fixed η (K), its own state.
#[derive(Clone, Copy, Default)]
struct Local {
    j: f64,
    d_eta: f64,
    d_c: f64,
    d_t: f64,
    d_s: f64,
}

/// exp(E/R (1/T_ref − 1/T)) and d ln/dT = E/(R T²).
fn arrhenius(e: f64, t_ref: f64, t: f64, r: f64) -> (f64, f64) {
    if e == 0.0 {
        return (1.0, 0.0);
    }
    ((e / r * (1.0 / t_ref - 1.0 / t)).exp(), e / (r * t * t))
}

/// e^a with a capped at [`MAX_EXPONENT`], and 1 or 0: whether a is below the cap (the slope
/// of the capped value).
fn bounded_exp(a: f64) -> (f64, f64) {
    if a < MAX_EXPONENT {
        (a.exp(), 1.0)
    } else {
        (MAX_EXPONENT.exp(), 0.0)
    }
}

impl SideDerived {
    pub(super) fn new(
        p: &CellParameters,
        a: f64,
        volume: f64,
        src: f64,
        layout: &StateLayout,
    ) -> Option<Self> {
        let sr = &p.side_reactions;
        if !sr.enabled.any() {
            return None;
        }
        let s = &sr.sei;
        let sei = layout.sei.map(|_| SeiDerived {
            model: s.model,
            vbar: s.partial_molar_volume_m3_per_mol,
            z: s.lithium_per_sei,
            film_per_m: s.resistivity_ohm_m / (a * volume),
            film_from: match s.film {
                SeiFilm::Growth => s.initial_thickness_m,
                SeiFilm::Thickness => 0.0,
            },
            e_act: s.activation_energy_j_per_mol,
            t_ref: s.reference_temperature_k,
            d_sol_c_sol: s.solvent_diffusivity_m2_per_s * s.solvent_concentration_mol_per_m3,
            j0: s.exchange_current_density_a_per_m2,
            u_sei: s.open_circuit_potential_v,
            alpha: s.transfer_coefficient,
            k_ec: s.ec_rate_constant_m_per_s,
            d_ec: s.ec_diffusivity_m2_per_s,
            c_ec: s.ec_concentration_mol_per_m3,
        });
        let q = &sr.plating;
        let plating = layout.plating.map(|_| PlatingDerived {
            model: q.model,
            k: q.rate_constant_m_per_s,
            alpha_p: q.transfer_coefficient,
            gamma0: q.dead_lithium_decay_constant_per_s,
            c0: q.initial_plated_concentration_mol_per_m3,
            e_act: q.activation_energy_j_per_mol,
            t_ref: q.reference_temperature_k,
        });
        Some(SideDerived {
            sei,
            plating,
            potential: sr.potential,
            l0: s.initial_thickness_m,
            a,
            volume,
            src,
            f: p.constants.faraday_c_per_mol,
            r: p.constants.gas_constant_j_per_mol_k,
        })
    }

    /// Low-rank terms the side reactions add to the Jacobian: one per potential-driven rate
    /// (the solvent-diffusion-limited SEI depends on L_sei and T only: its entries sit in the
    /// band, next to the particle's surface row, and in the temperature column).
    pub(super) fn rank(&self) -> usize {
        self.sei_is_low_rank() as usize + self.plating.is_some() as usize
    }

    fn sei_is_low_rank(&self) -> bool {
        self.sei
            .as_ref()
            .is_some_and(|s| s.model != SeiModel::SolventDiffusionLimited)
    }

    /// Their supports: rows from the negative particle's surface row to the side states,
    /// columns the concentrations (the rates' T-dependence goes into the temperature column).
    pub(super) fn supports(&self, layout: &StateLayout) -> Vec<Option<[(usize, usize); 2]>> {
        let rows = (layout.particles[0].end - 1, layout.side().end);
        vec![Some([rows, (0, layout.electrolyte.end)]); self.rank()]
    }

    /// The SEI film's resistance in Ω (beyond the set's R_f) and its slope per m.
    pub(super) fn film_resistance_ohm(&self, layout: &StateLayout, x: &[f64]) -> (f64, f64) {
        match (&self.sei, layout.sei) {
            (Some(s), Some(k)) => (s.film_per_m * (x[k] - s.film_from), s.film_per_m),
            _ => (0.0, 0.0),
        }
    }

    pub(super) fn initial_state(&self, layout: &StateLayout, x: &mut [f64]) {
        if let Some(k) = layout.sei {
            x[k] = self.l0;
        }
        if let (Some(k), Some(p)) = (layout.plating, &self.plating) {
            x[k] = p.c0;
            x[k + 1] = 0.0;
        }
    }

    pub(super) fn state_scale(&self, layout: &StateLayout, s: &mut [f64]) {
        if let Some(k) = layout.sei {
            s[k] = self.l0;
        }
        if let Some(k) = layout.plating {
            // PyBaMM's "Typical plated lithium concentration" (1000 mol/m³)
            s[k] = 1000.0;
            s[k + 1] = 1000.0;
        }
    }

    pub(super) fn check_state(
        &self,
        layout: &StateLayout,
        x: &[f64],
    ) -> Result<(), crate::error::Invalid> {
        use crate::error::in_range;
        if let Some(k) = layout.sei {
            in_range(
                &format!("state x[{k}] (SEI thickness, m)"),
                x[k],
                1e-12,
                1e-3,
            )?;
        }
        if let Some(k) = layout.plating {
            for (i, name) in [(k, "plated"), (k + 1, "dead")] {
                in_range(
                    &format!("state x[{i}] ({name} lithium concentration, mol/m³)"),
                    x[i],
                    -1.0,
                    1e6,
                )?;
            }
        }
        Ok(())
    }

    /// Dead-lithium decay γ = γ₀ L_sei,0/L_sei in 1/s and dγ/dL_sei (γ₀ without SEI growth).
    fn gamma(&self, p: &PlatingDerived, layout: &StateLayout, x: &[f64]) -> (f64, f64) {
        match layout.sei {
            Some(k) => {
                let g = p.gamma0 * self.l0 / x[k];
                (g, -g / x[k])
            }
            None => (p.gamma0, 0.0),
        }
    }

    /// The plating law at one point of the electrode.
    fn plating_local(&self, p: &PlatingDerived, eta: f64, c: f64, t: f64, c_pl: f64) -> Local {
        let f = self.f / (self.r * t);
        let (arr, dlnarr) = arrhenius(p.e_act, p.t_ref, t, self.r);
        let fk = self.f * p.k * arr;
        let alpha_s = 1.0 - p.alpha_p;
        let strip = if p.model == PlatingModel::Irreversible {
            0.0
        } else {
            1.0
        };
        let (es, ks) = bounded_exp(alpha_s * f * eta);
        let (ep, kp) = bounded_exp(-p.alpha_p * f * eta);
        let es = strip * es;
        // a plated concentration the integrator left slightly below 0 strips nothing
        let (c_strip, d_strip) = if c_pl > 0.0 { (c_pl, 1.0) } else { (0.0, 0.0) };
        let (t1, t2) = (c_strip * es, c * ep);
        let j = fk * (t1 - t2);
        // dj/df at fixed η (the capped exponentials have no slope)
        let dj_df = fk * eta * (alpha_s * t1 * ks + p.alpha_p * t2 * kp);
        Local {
            j,
            d_eta: fk * f * (alpha_s * t1 * ks + p.alpha_p * t2 * kp),
            d_c: -fk * ep,
            d_t: dlnarr * j - f / t * dj_df,
            d_s: fk * es * d_strip,
        }
    }

    /// The SEI's potential-driven laws at one point (reaction and EC reaction limited).
    fn sei_local(&self, s: &SeiDerived, eta: f64, t: f64, l: f64) -> Local {
        let f = self.f / (self.r * t);
        let (arr, dlnarr) = arrhenius(s.e_act, s.t_ref, t, self.r);
        let over = eta - s.u_sei;
        let (e, k) = bounded_exp(-s.alpha * f * over);
        // d ln e/dη and d ln e/dT at fixed η
        let (dle_deta, dle_dt) = (-s.alpha * f * k, s.alpha * f / t * over * k);
        match s.model {
            SeiModel::ReactionLimited => {
                let j = -arr * s.j0 * e;
                Local {
                    j,
                    d_eta: j * dle_deta,
                    d_c: 0.0,
                    d_t: j * (dlnarr + dle_dt),
                    d_s: 0.0,
                }
            }
            _ => {
                // j = −arr F c₀ K/(1 + L K/D), K = k e
                let kk = s.k_ec * e;
                let den = 1.0 + l * kk / s.d_ec;
                let j = -arr * self.f * s.c_ec * kk / den;
                let dj_dk = -arr * self.f * s.c_ec / (den * den);
                Local {
                    j,
                    d_eta: dj_dk * kk * dle_deta,
                    d_c: 0.0,
                    d_t: dlnarr * j + dj_dk * kk * dle_dt,
                    d_s: arr * self.f * s.c_ec * kk * kk / s.d_ec / (den * den),
                }
            }
        }
    }

    /// A rate taken over the electrode as the potential setting says (x-averaged, the
    /// x-average of the local rates, or at the separator), with its gradient (into `grad`,
    /// T at the core index) when asked; returns (j, ∂j/∂I).
    fn sampled(
        &self,
        m: &Model,
        x: &[f64],
        pt: &Point,
        local: &dyn Fn(f64, f64) -> Local,
        own: Option<usize>,
        mut grad: Option<&mut [f64]>,
    ) -> (f64, f64) {
        let ce_r = m.layout.electrolyte.clone();
        // U + η_r: φ⁻ without the film drop (PyBaMM's Δφ + η_film)
        let base = pt.phi.value + pt.r_film_neg * pt.current_a;
        let ic = m.layout.core;
        let (mut j, mut d_i, mut g_eta, mut acc) = (0.0, 0.0, 0.0, [0.0; 2]);
        let at = match self.potential {
            SidePotential::XAverage => None,
            _ => Some(m.profile_at(x, pt)),
        };
        // one point of the electrode: (ξ with its correction, or none), weight, c_e there
        let mut one = |xi: Option<f64>, w: f64, cw: &[(usize, f64)], c: f64| {
            let corr = match (xi, &at) {
                (Some(xi), Some(at)) => m.correction(at, xi, c),
                _ => Correction::default(),
            };
            let l = local(base + corr.value, c);
            j += w * l.j;
            if let Some(out) = grad.as_deref_mut() {
                let se = w * l.d_eta;
                g_eta += se;
                if xi.is_some() {
                    d_i += m.add_correction(&corr, cw, c, se, &mut acc, out);
                }
                spread(cw, w * l.d_c, ce_r.start, out);
                out[ic] += w * l.d_t;
                if let Some(k) = own {
                    out[k] += w * l.d_s;
                }
            }
        };
        let ce = &x[ce_r.clone()];
        match (self.potential, &at) {
            (SidePotential::Separator, Some(_)) => {
                let c = combo(&m.profile.separator, ce);
                one(Some(1.0), 1.0, &m.profile.separator, c)
            }
            (SidePotential::Distributed, Some(at)) => {
                for (s, c) in m.profile.samples.iter().zip(at.c) {
                    one(Some(s.xi), s.weight, &s.combo, c);
                }
            }
            _ => one(None, 1.0, &m.profile.average, pt.ce_avg[0]),
        }
        if let Some(out) = grad {
            let mut b: Partials = pt.phi;
            b.i += pt.r_film_neg;
            b.sei = 0.0;
            d_i += m.add_partials(pt, Some(&b), g_eta, out);
            if let Some(at) = &at {
                m.spread_profile(at, acc, out);
            }
        }
        (j, d_i)
    }

    /// The SEI rate j_sei in A/m² and ∂j_sei/∂I, its gradient into `grad` when asked.
    fn sei_rate(
        &self,
        s: &SeiDerived,
        m: &Model,
        x: &[f64],
        pt: &Point,
        grad: Option<&mut [f64]>,
    ) -> (f64, f64) {
        let k = m.layout.sei.expect("SEI state");
        let l = x[k];
        let t = pt.t_core;
        match s.model {
            SeiModel::SolventDiffusionLimited => {
                let (arr, dlnarr) = arrhenius(s.e_act, s.t_ref, t, self.r);
                let j = -arr * s.d_sol_c_sol * self.f / l;
                if let Some(out) = grad {
                    out[k] += -j / l;
                    out[m.layout.core] += dlnarr * j;
                }
                (j, 0.0)
            }
            _ => self.sampled(
                m,
                x,
                pt,
                &|eta, _c| self.sei_local(s, eta, t, l),
                Some(k),
                grad,
            ),
        }
    }

    /// The plating rate j_Li in A/m² and ∂j_Li/∂I, its gradient into `grad` when asked.
    fn plating_rate(
        &self,
        p: &PlatingDerived,
        m: &Model,
        x: &[f64],
        pt: &Point,
        grad: Option<&mut [f64]>,
    ) -> (f64, f64) {
        let k = m.layout.plating.expect("plating states");
        let (t, c_pl) = (pt.t_core, x[k]);
        self.sampled(
            m,
            x,
            pt,
            &|eta, c| self.plating_local(p, eta, c, t, c_pl),
            Some(k),
            grad,
        )
    }

    pub(super) fn rates(&self, m: &Model, x: &[f64], pt: &Point) -> SidePoint {
        SidePoint {
            sei_a_per_m2: self
                .sei
                .as_ref()
                .map_or(0.0, |s| self.sei_rate(s, m, x, pt, None).0),
            plating_a_per_m2: self
                .plating
                .as_ref()
                .map_or(0.0, |p| self.plating_rate(p, m, x, pt, None).0),
        }
    }

    /// Rows of f: the particle's share, dL_sei/dt, dc_Li/dt, dc_dead/dt.
    pub(super) fn rhs(&self, m: &Model, x: &[f64], pt: &Point, out: &mut [f64]) {
        let side = pt.side;
        let last = m.layout.particles[0].end - 1;
        out[last] -= self.src * (side.sei_a_per_m2 + side.plating_a_per_m2) / self.f;
        if let (Some(s), Some(k)) = (&self.sei, m.layout.sei) {
            out[k] = -s.vbar * side.sei_a_per_m2 / (self.f * s.z);
        }
        if let (Some(p), Some(k)) = (&self.plating, m.layout.plating) {
            let plated = -self.a * side.plating_a_per_m2 / self.f;
            let (g, _) = self.gamma(p, &m.layout, x);
            let (to_plated, to_dead) = match p.model {
                PlatingModel::Reversible => (plated, 0.0),
                PlatingModel::PartiallyReversible => (plated - g * x[k], g * x[k]),
                PlatingModel::Irreversible => (0.0, plated),
            };
            out[k] = to_plated;
            out[k + 1] = to_dead;
        }
    }

    /// Jacobian entries: each rate's gradient as one rank-1 term (u: the particle's surface
    /// row and the reaction's state row; v: ∂j/∂x), its T-slope into the temperature column,
    /// the dead-lithium decay in the band, and ∂f/∂I.
    pub(super) fn jacobian(
        &self,
        m: &Model,
        x: &[f64],
        pt: &Point,
        jac: &mut BandedLowRank,
        fu: &mut [Vec<f64>; 2],
    ) {
        let layout = &m.layout;
        let last = layout.particles[0].end - 1;
        let ic = layout.core;
        let mut term = 4;
        let mut add_rate =
            |jac: &mut BandedLowRank, rows: &[(usize, f64)], rate: &dyn Fn(&mut [f64]) -> f64| {
                let mut v = std::mem::take(&mut jac.low_rank[term].1);
                let d_i = rate(&mut v);
                let d_t = v[ic];
                v[ic] = 0.0;
                for &(row, u) in rows {
                    jac.low_rank[term].0[row] = u;
                    jac.low_rank[2].0[row] += u * d_t;
                    fu[0][row] += u * d_i;
                }
                jac.low_rank[term].1 = v;
                term += 1;
            };
        let to_particle = -self.src / self.f;
        if let (Some(s), Some(k)) = (&self.sei, layout.sei) {
            let rows = [(last, to_particle), (k, -s.vbar / (self.f * s.z))];
            if self.sei_is_low_rank() {
                add_rate(jac, &rows, &|v| self.sei_rate(s, m, x, pt, Some(v)).1);
            } else {
                // j = −arr D c F/L: ∂j/∂L = −j/L in the band (k is next to `last`), ∂j/∂T in
                // the temperature column
                let j = pt.side.sei_a_per_m2;
                let (_, dlnarr) = arrhenius(s.e_act, s.t_ref, pt.t_core, self.r);
                for (row, u) in rows {
                    jac.add(row, k, u * (-j / x[k]));
                    jac.low_rank[2].0[row] += u * dlnarr * j;
                }
            }
        }
        if let (Some(p), Some(k)) = (&self.plating, layout.plating) {
            let row = if p.model == PlatingModel::Irreversible {
                k + 1
            } else {
                k
            };
            add_rate(jac, &[(last, to_particle), (row, -self.a / self.f)], &|v| {
                self.plating_rate(p, m, x, pt, Some(v)).1
            });
            if p.model == PlatingModel::PartiallyReversible {
                let (g, dg) = self.gamma(p, layout, x);
                jac.add(k, k, -g);
                jac.add(k + 1, k, g);
                if let Some(ks) = layout.sei {
                    jac.add(k, ks, -dg * x[k]);
                    jac.add(k + 1, ks, dg * x[k]);
                }
            }
        }
    }

    /// Adds SEI thickness (m) and dead lithium (mol per m³ of electrode) to a state and takes
    /// the lithium they hold from the negative particle (a uniform shift of its
    /// concentrations), so cyclable plus lost lithium is unchanged: the ageing of cycles that
    /// are not simulated (cycle skipping).
    pub(super) fn add_ageing(
        &self,
        layout: &StateLayout,
        x: &mut [f64],
        sei_m: f64,
        dead_mol_per_m3: f64,
        inventory_m3: f64,
        cmax_neg: f64,
    ) -> Result<(), crate::error::Invalid> {
        let mut lost_mol = 0.0;
        if let (Some(s), Some(k)) = (&self.sei, layout.sei) {
            x[k] += sei_m;
            lost_mol += sei_m * self.a * self.volume * s.z / s.vbar;
        }
        if let Some(k) = layout.plating {
            x[k + 1] += dead_mol_per_m3;
            lost_mol += dead_mol_per_m3 * self.volume;
        }
        let shift = lost_mol / inventory_m3;
        for c in &mut x[layout.particles[0].clone()] {
            *c -= shift;
            if !(*c > 0.0 && *c <= cmax_neg) {
                return Err(crate::error::Invalid::number(
                    "ageing: negative particle concentration after the skipped cycles' loss",
                    *c,
                    "(0, c_max]: the cell has no cyclable lithium left to lose",
                ));
            }
        }
        Ok(())
    }

    /// Lithium lost in A h: to SEI since L_sei,0; to plating, plated + dead (any initial
    /// plated lithium included, as PyBaMM counts it); plated now; and the SEI thickness in m.
    pub(super) fn losses(&self, layout: &StateLayout, x: &[f64]) -> (f64, f64, f64, f64) {
        let to_ah = self.f / 3600.0;
        let (mut sei, mut plating, mut plated, mut l) = (0.0, 0.0, 0.0, self.l0);
        if let (Some(s), Some(k)) = (&self.sei, layout.sei) {
            l = x[k];
            sei = (l - self.l0) * self.a * self.volume * s.z / s.vbar * to_ah;
        }
        if let Some(k) = layout.plating {
            plating = (x[k] + x[k + 1]) * self.volume * to_ah;
            plated = x[k] * self.volume * to_ah;
        }
        (sei, plating, plated, l)
    }
}
