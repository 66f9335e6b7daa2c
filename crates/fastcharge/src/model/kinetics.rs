//! Kinetics: the OCPs, Butler–Volmer overpotentials, film and electrolyte drops that make the
//! terminal voltage U and the anode potential φ⁻ (research §1.4 / §2.1, paper eq. 1), with
//! their partials in the reduced variables (surface concentrations, rate constants, c_e
//! averages and boundaries, T, I) that [`Model::add_partials`] maps onto the state.

use super::{Model, Point};
use crate::params::functions::OfConcentration;
use crate::params::VoltageForm;

/// An OCP's parts at a stoichiometry (clamped to [0, 1]): U_ref and dU_ref/dθ, the entropic
/// coefficient ∂U/∂T and its θ-slope (zero without one), and the reference temperature.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct OcpParts {
    pub u: f64,
    pub du: f64,
    pub dudt: f64,
    pub ddudt: f64,
    pub t_ref: f64,
}

impl OcpParts {
    /// U(θ, T) = U_ref(θ) + (T − T_ref) ∂U/∂T(θ) and its θ-slope.
    pub fn at(&self, t: f64) -> (f64, f64) {
        (
            self.u + (t - self.t_ref) * self.dudt,
            self.du + (t - self.t_ref) * self.ddudt,
        )
    }

    /// The enthalpic potential U − T ∂U/∂T = U_ref − T_ref ∂U/∂T (independent of T) and its
    /// θ-slope: I (U_cell − ΔU_H) is the irreversible plus the reversible heat (Bernardi 1985).
    pub fn enthalpic(&self) -> (f64, f64) {
        (
            self.u - self.t_ref * self.dudt,
            self.du - self.t_ref * self.ddudt,
        )
    }
}

/// A scalar output and its partials with respect to the reduced variables.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Partials {
    pub value: f64,
    pub css: [f64; 2],
    pub k: [f64; 2],
    pub ce_avg: [f64; 3],
    pub ce_b: [f64; 4],
    pub t: f64,
    /// Direct dependence on I at fixed css (the css path is added in the chain rule).
    pub i: f64,
    /// Dependence on the SEI thickness (through its film resistance), per m.
    pub sei: f64,
}

impl Model {
    /// The OCP of electrode e (0 negative, 1 positive) at θ, clamped to [0, 1].
    pub(super) fn ocp_parts(&self, e: usize, theta: f64) -> OcpParts {
        let el = [&self.params.negative, &self.params.positive][e];
        let th = theta.clamp(0.0, 1.0);
        let (u, du) = el.ocp.eval(th);
        let u = u + el.ocp_shift_v;
        let mut parts = match &el.entropic_change {
            None => OcpParts {
                u,
                du,
                ..Default::default()
            },
            Some(en) => {
                let (dudt, ddudt) = en.dudt_v_per_k.eval(th);
                OcpParts {
                    u,
                    du,
                    dudt,
                    ddudt,
                    t_ref: en.reference_temperature_k,
                }
            }
        };
        if e == 1 && self.d.added_entropic_v_per_k != [0.0; 4] {
            let (add, slope) = self.added_entropic(th);
            parts.dudt += add;
            parts.ddudt += slope;
            if el.entropic_change.is_none() {
                parts.t_ref = super::ADDED_ENTROPIC_REFERENCE_K;
            }
        }
        parts
    }

    /// The added positive entropic coefficient at θ⁺ and its θ-slope, V/K
    /// ([`added_entropic_knots`], tabulated when the factor was set).
    fn added_entropic(&self, theta: f64) -> (f64, f64) {
        let v = self.d.added_entropic_v_per_k;
        if v[2] == 0.0 && v[3] == 0.0 {
            let (slope, at_zero) = added_entropic_line(&self.params.positive, [v[0], v[1]]);
            return (at_zero + slope * theta, slope);
        }
        let (x, y) = &self.d.added_entropic_table;
        crate::params::functions::interp(x, y, theta)
    }
}

/// The added entropic coefficient ∂U/∂T(θ) = slope θ + at_zero (V/K) of electrode `e` that is
/// `v` = [at the window's SOC-0 stoichiometry, at its SOC-100 one]: the model's
/// [`super::Factor::PositiveEntropicLow`] and the fitted cell's written polynomial both.
pub fn added_entropic_line(e: &crate::params::Electrode, v: [f64; 2]) -> (f64, f64) {
    let (t0, t1) = (e.stoichiometry_at_soc0, e.stoichiometry_at_soc100);
    let slope = (v[1] - v[0]) / (t1 - t0);
    (slope, v[0] - slope * t0)
}

/// The knots (θ increasing, ∂U/∂T V/K) of the added coefficient that is `v` = [at 0 % SOC,
/// at 100 %, its departure from the line between at 25 %, at 50 %], linear between them and
/// continued past the window's ends (the surface stoichiometry leaves the window in a fast
/// charge) by two outer knots at θ = −1 and 2: the model's
/// [`super::Factor::PositiveEntropic25`] and the fitted cell's written table both (the table is
/// flat only beyond the outer knots, where no θ goes).
pub fn added_entropic_knots(e: &crate::params::Electrode, v: [f64; 4]) -> [(f64, f64); 6] {
    let (t0, t1) = (e.stoichiometry_at_soc0, e.stoichiometry_at_soc100);
    let line = |s: f64| v[0] + s * (v[1] - v[0]);
    let mut inner = [
        (0.0, line(0.0)),
        (0.25, line(0.25) + v[2]),
        (0.5, line(0.5) + v[3]),
        (1.0, line(1.0)),
    ]
    .map(|(s, value)| (t0 + s * (t1 - t0), value));
    inner.sort_by(|a, b| a.0.total_cmp(&b.0));
    let extend = |x: f64, (xa, ya): (f64, f64), (xb, yb): (f64, f64)| {
        (x, ya + (x - xa) * (yb - ya) / (xb - xa))
    };
    [
        extend(-1.0, inner[0], inner[1]),
        inner[0],
        inner[1],
        inner[2],
        inner[3],
        extend(2.0, inner[2], inner[3]),
    ]
}

impl Model {
    /// Voltage and anode potential with partials (research §1.4 / §2.1; current > 0 charges).
    pub(super) fn electrochemistry(&self, pt: &mut Point) {
        let d = &self.d;
        let p = &self.params;
        let t = pt.t_core;
        let i = pt.current_a;
        let rt = d.rt_af * t;
        let mut v = Partials::default();
        let mut phi = Partials::default();
        // sign of each electrode in U = φ⁺ − φ⁻
        let sign = [-1.0, 1.0];
        for e in 0..2 {
            let cmax = d.cmax[e];
            let css = pt.css[e];
            let theta = css / cmax;
            let parts = self.ocp_parts(e, theta);
            pt.ocp_surface[e] = parts;
            let (uo, duo) = parts.at(t);
            let duo = clip_slope(theta, duo);
            let ce = pt.ce_avg[2 * e].max(1e-9);
            // i0 = k ((c_max − c_ss) c_ss c_e)^0.5
            let q = ((cmax - css) * css * ce).max(1e-30);
            let sq = q.sqrt();
            let k = pt.k[e].value;
            let i0 = k * sq;
            let di0_dcss = k / (2.0 * sq) * (cmax - 2.0 * css) * ce;
            let di0_dce = k / (2.0 * sq) * (cmax - css) * css;
            // η = (RT/αF) asinh(X/i0)
            let xx = d.x_per_a[e] * i;
            let z = xx / i0;
            let sz = (1.0 + z * z).sqrt();
            // asinh z = sign(z) ln(1 + |z| + z²/(1 + √(1 + z²))), reusing √(1 + z²) (std's
            // asinh computes it again through hypot)
            let eta = rt * (z.abs() + z * z / (1.0 + sz)).ln_1p().copysign(z);
            let deta_di0 = -rt * z / (i0 * sz);
            let deta_di = rt * d.x_per_a[e] / (i0 * sz);
            // film: −η_sei⁻ = +R_f⁻ I/(a L A); the cathode film also raises the charge voltage
            // (TUM writes + η_sei⁺ with η_sei⁺ = −R_f⁺ I/(…), zero for the VTC5A where R_f⁺ = 0)
            let s = sign[e];
            let r_film = if e == 0 { pt.r_film_neg } else { d.r_film[1] };
            v.value += s * (uo + eta);
            v.css[e] = s * (duo / cmax + deta_di0 * di0_dcss);
            v.k[e] = s * deta_di0 * sq;
            v.ce_avg[2 * e] = s * deta_di0 * di0_dce;
            v.t += s * (eta / t + parts.dudt);
            v.i += s * deta_di + r_film;
            v.value += r_film * i;
            if e == 0 {
                // φ⁻ = U_n(θ_ss) + η_n + F R_f j_n   (paper eq. 1)
                phi.value = uo + eta - r_film * i;
                phi.css[0] = duo / cmax + deta_di0 * di0_dcss;
                phi.k[0] = deta_di0 * sq;
                phi.ce_avg[0] = deta_di0 * di0_dce;
                phi.t = eta / t + parts.dudt;
                phi.i = deta_di - r_film;
                v.sei = pt.r_film_neg_d_sei * i;
                phi.sei = -pt.r_film_neg_d_sei * i;
            }
        }
        // electrolyte ohmic drop: I Σ geom_k/κ_k(c̄_k, T)
        let kap = p.electrolyte.conductivity.at(t, d.r);
        let mut res = 0.0;
        for k in 0..3 {
            let c = pt.ce_avg[k].max(1e-9);
            let (kv, dk) = kap.eval(c);
            let kv = kv.max(1e-12);
            let dkt = match kap.separable_log_slope() {
                Some(s) => s * kv,
                None => kap.dt().eval(c).0,
            };
            if k == 0 {
                pt.kappa_neg = [kv, dk, dkt];
            }
            let term = d.cond_geom[k] / kv;
            res += term;
            v.ce_avg[k] += -i * term * dk / kv;
            v.t += -i * term * dkt / kv;
        }
        // solid-phase and contact resistances in series (neither is seen by φ⁻)
        v.value += (res + d.r_solid + d.r_contact) * i;
        v.i += res + d.r_solid + d.r_contact;
        // concentration overpotential (2RT/F)(1 − t⁺) Σ tf_k Δ ln c_e: across the whole cell
        // (collector to collector, TUM) or between the electrode averages (PyBaMM's SPMe)
        let tf = &p.electrolyte.thermodynamic_factor;
        let pref = 2.0 * d.r * t / d.f * d.one_minus_t;
        let mut pol = 0.0;
        match p.voltage_form {
            VoltageForm::Tum => {
                let lc: [f64; 4] = std::array::from_fn(|b| pt.ce_b[b].max(1e-9).ln());
                for k in 0..3 {
                    let (f, df) = tf.eval(pt.ce_avg[k].max(1e-9));
                    if k == 0 {
                        pt.tf_neg = [f, df];
                    }
                    let dl = lc[k + 1] - lc[k];
                    pol += f * dl;
                    v.ce_avg[k] += pref * df * dl;
                    v.ce_b[k + 1] += pref * f / pt.ce_b[k + 1].max(1e-9);
                    v.ce_b[k] -= pref * f / pt.ce_b[k].max(1e-9);
                }
            }
            VoltageForm::Pybamm => {
                let (cn, cp) = (pt.ce_avg[0].max(1e-9), pt.ce_avg[2].max(1e-9));
                let (fnn, dfn) = tf.eval(cn);
                let (fp, dfp) = tf.eval(cp);
                pt.tf_neg = [fnn, dfn];
                let fm = 0.5 * (fnn + fp);
                let dl = cp.ln() - cn.ln();
                pol = fm * dl;
                v.ce_avg[0] += pref * (0.5 * dfn * dl - fm / cn);
                v.ce_avg[2] += pref * (0.5 * dfp * dl + fm / cp);
            }
        }
        v.value += pref * pol;
        v.t += pref * pol / t;
        // OCV hysteresis: U += H(T) tanh(I/I_h), dissipated (it is in U, not in the heat's
        // enthalpic potential) and not seen by φ⁻ ([`crate::params::Hysteresis`])
        if let Some(h) = &p.hysteresis {
            let (hv, dhv) = h.at(t);
            let th = (i / h.current_scale_a).tanh();
            v.value += hv * th;
            v.t += dhv * th;
            v.i += hv * (1.0 - th * th) / h.current_scale_a;
        }
        pt.v = v;
        pt.phi = phi;
    }
}

/// The OCPs clip θ to [0, 1]; the slope is zero outside.
pub(super) fn clip_slope(theta: f64, slope: f64) -> f64 {
    if (0.0..=1.0).contains(&theta) {
        slope
    } else {
        0.0
    }
}
