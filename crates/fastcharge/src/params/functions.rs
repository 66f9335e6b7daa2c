//! Material functions given as data: a fitted formula of the kind the published cell sets use,
//! or a table with linear interpolation (the form PyBaMM exports use).
//!
//! Every function returns its value together with its first (and where the model needs it,
//! second) derivative, because the model's Jacobian is exact (analytic), not finite-differenced.

use super::expression::Expression;
use serde::{Deserialize, Serialize};

/// Which variable a function of stoichiometry θ is written in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StoichVariable {
    /// x = θ.
    Stoichiometry,
    /// x = 1 − θ (the TUM cathode fits are written in the lithium-free fraction).
    OneMinusStoichiometry,
}

impl StoichVariable {
    fn map(self, theta: f64) -> (f64, f64) {
        match self {
            StoichVariable::Stoichiometry => (theta, 1.0),
            StoichVariable::OneMinusStoichiometry => (1.0 - theta, -1.0),
        }
    }
}

/// A dimensionless function of a stoichiometry θ ∈ [0, 1] (OCP in V, or the SOC-dependent
/// base of a diffusivity / rate constant in their SI units).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum StoichFunction {
    /// Σ c_i x^(n−i), coefficients highest power first, evaluated with Horner's scheme
    /// (the degree-14 TUM cathode OCP has large cancelling coefficients, research §2.4).
    Polynomial {
        variable: StoichVariable,
        coefficients: Vec<f64>,
    },
    /// The TUM anode OCP form (research §2.4):
    /// U = p1 + p2·exp(p3·θ) + Σ_{k=0..3} p(4+3k)·tanh((θ + p(5+3k))/p(6+3k)).
    ExpTanh { p: Vec<f64> },
    /// Interpolation in a table, flat outside the table (x strictly increasing).
    Table {
        variable: StoichVariable,
        x: Vec<f64>,
        y: Vec<f64>,
        /// Linear (default) or a cubic spline.
        #[serde(default, skip_serializing_if = "Interpolation::is_linear")]
        interpolation: Interpolation,
        #[serde(skip)]
        lookup: TableLookup,
    },
    /// A formula in x = θ (BPX's expression syntax, see [`Expression`]).
    Expression { expression: Expression },
}

impl StoichFunction {
    /// Value and derivative d/dθ at θ.
    pub fn eval(&self, theta: f64) -> (f64, f64) {
        match self {
            StoichFunction::Polynomial {
                variable,
                coefficients,
            } => {
                let (x, dxdt) = variable.map(theta);
                let (v, d) = horner(coefficients, x);
                (v, d * dxdt)
            }
            StoichFunction::ExpTanh { p } => exp_tanh(p, theta),
            StoichFunction::Table {
                variable,
                x,
                y,
                interpolation,
                lookup,
            } => {
                let (xx, dxdt) = variable.map(theta);
                let (v, d) = match interpolation {
                    Interpolation::Linear => lookup.interp(x, y, xx),
                    Interpolation::Cubic => {
                        let (v, d, _) = lookup.cubic(x, y, xx);
                        (v, d)
                    }
                };
                (v, d * dxdt)
            }
            StoichFunction::Expression { expression } => expression.eval(theta),
        }
    }

    /// Checks the structural validity (lengths, ordering, finiteness); `field` names it in errors.
    pub fn check(&self, field: &str) -> Result<(), String> {
        match self {
            StoichFunction::Polynomial { coefficients, .. } => {
                if coefficients.is_empty() {
                    return Err(format!(
                        "{field}.coefficients: value [] (allowed: at least 1 coefficient)"
                    ));
                }
                check_finite(&format!("{field}.coefficients"), coefficients)
            }
            StoichFunction::ExpTanh { p } => {
                if p.len() != 15 {
                    return Err(format!(
                        "{field}.p: value of length {} (allowed: exactly 15 entries)",
                        p.len()
                    ));
                }
                check_finite(&format!("{field}.p"), p)?;
                for k in 0..4 {
                    if p[5 + 3 * k] == 0.0 {
                        return Err(format!(
                            "{field}.p[{}]: value 0 (a tanh width must be non-zero)",
                            5 + 3 * k
                        ));
                    }
                }
                Ok(())
            }
            StoichFunction::Table { x, y, .. } => check_table(field, x, y),
            StoichFunction::Expression { expression } => {
                // finite on the stoichiometry range (midpoints of 100 intervals: a formula
                // with log(x) is singular at 0 only)
                check_formula(
                    field,
                    expression,
                    (0..100).map(|k| (k as f64 + 0.5) / 100.0),
                )
            }
        }
    }
}

/// A formula must be finite (with its slope) where the model evaluates it.
fn check_formula(field: &str, e: &Expression, xs: impl Iterator<Item = f64>) -> Result<(), String> {
    for x in xs {
        let (v, d) = e.eval(x);
        if !(v.is_finite() && d.is_finite()) {
            return Err(format!(
                "{field}.expression: value {} (slope {}) at x = {x} (allowed: finite; formula {})",
                crate::error::num(v),
                crate::error::num(d),
                super::expression::excerpt(e.text())
            ));
        }
    }
    Ok(())
}

/// Horner evaluation of p(x) = Σ c_i x^(n−i) and p'(x), coefficients highest power first.
pub fn horner(c: &[f64], x: f64) -> (f64, f64) {
    let mut v = 0.0;
    let mut d = 0.0;
    for &ci in c {
        d = d * x + v;
        v = v * x + ci;
    }
    (v, d)
}

fn exp_tanh(p: &[f64], t: f64) -> (f64, f64) {
    let e = p[1] * (p[2] * t).exp();
    let mut v = p[0] + e;
    let mut d = p[2] * e;
    for k in 0..4 {
        let a = p[3 + 3 * k];
        let b = p[4 + 3 * k];
        let w = p[5 + 3 * k];
        let th = ((t + b) / w).tanh();
        v += a * th;
        d += a * (1.0 - th * th) / w;
    }
    (v, d)
}

/// Linear interpolation with flat extrapolation; returns value and slope.
pub fn interp(x: &[f64], y: &[f64], xx: f64) -> (f64, f64) {
    let n = x.len();
    if xx <= x[0] {
        return (y[0], 0.0);
    }
    if xx >= x[n - 1] {
        return (y[n - 1], 0.0);
    }
    // the interval [x[i], x[i+1]] containing xx: guessed as for a uniform table (exported
    // tables are uniform, so this is O(1)), else found by binary search
    let g = (((xx - x[0]) / (x[n - 1] - x[0])) * (n - 1) as f64) as usize;
    let i = if g < n - 1 && x[g] <= xx && xx < x[g + 1] {
        g
    } else {
        interval(x, xx)
    };
    let s = (y[i + 1] - y[i]) / (x[i + 1] - x[i]);
    (y[i] + s * (xx - x[i]), s)
}

/// How a table is read between its points.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Interpolation {
    /// Straight lines (PyBaMM's default for measured data; a kink at every point).
    #[default]
    Linear,
    /// A not-a-knot cubic spline (C², error O(h⁴) for a smooth function): for a formula
    /// sampled densely, as PyBaMM's exports of its sets' functions are (101 points). Linear
    /// below [`CUBIC_MIN_POINTS`]: through a few points a spline overshoots (an OCP table of 4
    /// points went to −20 mV between them).
    Cubic,
}

/// The fewest points a table is read by a cubic spline from.
pub const CUBIC_MIN_POINTS: usize = 21;

impl Interpolation {
    pub fn is_linear(&self) -> bool {
        *self == Interpolation::Linear
    }
}

/// The knot slopes of the not-a-knot cubic spline through (x, y), n ≥ 4 (the tridiagonal
/// system of C² continuity, closed by a continuous third derivative at x₁ and x_{n−2}; SciPy
/// `CubicSpline(bc_type="not-a-knot")` solves the same), by the Thomas algorithm. By hand:
/// a dozen lines, where a spline crate would add a dependency for one function.
fn spline_slopes(x: &[f64], y: &[f64]) -> Vec<f64> {
    let n = x.len();
    let h: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
    let del: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / h[i]).collect();
    // rows: a s_{i-1} + b s_i + c s_{i+1} = r
    let (mut a, mut b, mut c, mut r) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let d0 = x[2] - x[0];
    b[0] = h[1];
    c[0] = d0;
    r[0] = ((h[0] + 2.0 * d0) * h[1] * del[0] + h[0] * h[0] * del[1]) / d0;
    for i in 1..n - 1 {
        a[i] = h[i];
        b[i] = 2.0 * (h[i - 1] + h[i]);
        c[i] = h[i - 1];
        r[i] = 3.0 * (h[i] * del[i - 1] + h[i - 1] * del[i]);
    }
    let dn = x[n - 1] - x[n - 3];
    a[n - 1] = dn;
    b[n - 1] = h[n - 3];
    r[n - 1] =
        (h[n - 2] * h[n - 2] * del[n - 3] + (2.0 * dn + h[n - 2]) * h[n - 3] * del[n - 2]) / dn;
    for i in 1..n {
        let w = a[i] / b[i - 1];
        b[i] -= w * c[i - 1];
        r[i] -= w * r[i - 1];
    }
    let mut s = vec![0.0; n];
    s[n - 1] = r[n - 1] / b[n - 1];
    for i in (0..n - 1).rev() {
        s[i] = (r[i] - c[i] * s[i + 1]) / b[i];
    }
    s
}

/// What a table lookup derives from the points (not parameter data; filled on the first
/// evaluation): each interval's slope and, for a uniform table, the inverse spacing. The model
/// evaluates its tables ~100 times per internal step; this takes the two divisions of
/// [`interp`] out of each. A table's points are not to be changed in place after it has been
/// evaluated (build a new function; serde, TOML and the Python setter all do).
#[derive(Clone, Debug, Default)]
pub struct TableLookup(std::sync::OnceLock<Lookup>);

#[derive(Clone, Debug)]
struct Lookup {
    /// (n − 1)/(x_last − x_0) when the points are uniform to 1e-9 of the spacing, else 0.
    inv_dx: f64,
    slopes: Vec<f64>,
    /// The cubic spline's [s_i, c2, c3] of each interval (p = y_i + s_i u + c2 u² + c3 u³,
    /// u = x − x_i), filled on the first cubic evaluation.
    cubic: std::sync::OnceLock<Vec<[f64; 3]>>,
}

/// Derived data carries no information of its own: two tables are equal when their points are.
impl PartialEq for TableLookup {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl TableLookup {
    /// [`interp`] with the derived data: the same interval and the same slope, bit for bit.
    pub fn interp(&self, x: &[f64], y: &[f64], xx: f64) -> (f64, f64) {
        let n = x.len();
        let lk = self.derived(x, y);
        if lk.slopes.len() + 1 != n {
            return interp(x, y, xx);
        }
        if xx <= x[0] {
            return (y[0], 0.0);
        }
        if xx >= x[n - 1] {
            return (y[n - 1], 0.0);
        }
        let i = lk.interval(x, xx);
        let s = lk.slopes[i];
        (y[i] + s * (xx - x[i]), s)
    }

    /// The derived data, filled on the first evaluation.
    fn derived(&self, x: &[f64], y: &[f64]) -> &Lookup {
        let n = x.len();
        self.0.get_or_init(|| {
            let slopes: Vec<f64> = (0..n.saturating_sub(1))
                .map(|i| (y[i + 1] - y[i]) / (x[i + 1] - x[i]))
                .collect();
            let dx = (x[n - 1] - x[0]) / (n - 1) as f64;
            let uniform = x
                .windows(2)
                .all(|w| ((w[1] - w[0]) - dx).abs() <= 1e-9 * dx.abs());
            Lookup {
                inv_dx: if uniform { 1.0 / dx } else { 0.0 },
                slopes,
                cubic: std::sync::OnceLock::new(),
            }
        })
    }

    /// The not-a-knot cubic spline at xx: value, slope, second derivative; flat outside the
    /// table (value of the end point, zero slope); linear below [`CUBIC_MIN_POINTS`].
    pub fn cubic(&self, x: &[f64], y: &[f64], xx: f64) -> (f64, f64, f64) {
        let n = x.len();
        if n < CUBIC_MIN_POINTS {
            let (v, d) = self.interp(x, y, xx);
            return (v, d, 0.0);
        }
        let lk = self.derived(x, y);
        if lk.slopes.len() + 1 != n {
            let (v, d) = interp(x, y, xx);
            return (v, d, 0.0);
        }
        if xx <= x[0] {
            return (y[0], 0.0, 0.0);
        }
        if xx >= x[n - 1] {
            return (y[n - 1], 0.0, 0.0);
        }
        let coef = lk.cubic.get_or_init(|| {
            let s = spline_slopes(x, y);
            (0..n - 1)
                .map(|i| {
                    let h = x[i + 1] - x[i];
                    let del = (y[i + 1] - y[i]) / h;
                    [
                        s[i],
                        (3.0 * del - 2.0 * s[i] - s[i + 1]) / h,
                        (s[i] + s[i + 1] - 2.0 * del) / (h * h),
                    ]
                })
                .collect()
        });
        let i = lk.interval(x, xx);
        let [s, c2, c3] = coef[i];
        let u = xx - x[i];
        (
            y[i] + u * (s + u * (c2 + u * c3)),
            s + u * (2.0 * c2 + 3.0 * c3 * u),
            2.0 * c2 + 6.0 * c3 * u,
        )
    }
}

impl Lookup {
    /// The interval [x[i], x[i+1]) holding xx, x[0] < xx < x[n−1]: guessed for a uniform
    /// table (O(1)), else by binary search.
    fn interval(&self, x: &[f64], xx: f64) -> usize {
        let n = x.len();
        let g = ((xx - x[0]) * self.inv_dx) as usize;
        if self.inv_dx > 0.0 && g < n - 1 && x[g] <= xx && xx < x[g + 1] {
            g
        } else {
            interval(x, xx)
        }
    }
}

/// The interval [x[i], x[i+1]) holding xx, x[0] < xx < x[n−1], by binary search.
fn interval(x: &[f64], xx: f64) -> usize {
    match x.binary_search_by(|v| v.partial_cmp(&xx).unwrap_or(std::cmp::Ordering::Less)) {
        Ok(i) => i.min(x.len() - 2),
        Err(i) => i - 1,
    }
}

fn check_finite(field: &str, v: &[f64]) -> Result<(), String> {
    for (i, a) in v.iter().enumerate() {
        if !a.is_finite() {
            return Err(format!(
                "{field}[{i}]: value {} (allowed: finite)",
                crate::error::num(*a)
            ));
        }
    }
    Ok(())
}

fn check_table(field: &str, x: &[f64], y: &[f64]) -> Result<(), String> {
    if x.len() < 2 {
        return Err(format!(
            "{field}.x: value of length {} (allowed: at least 2 points)",
            x.len()
        ));
    }
    if x.len() != y.len() {
        return Err(format!(
            "{field}.y: value of length {} (allowed: the length of x, {})",
            y.len(),
            x.len()
        ));
    }
    check_finite(&format!("{field}.x"), x)?;
    check_finite(&format!("{field}.y"), y)?;
    for i in 1..x.len() {
        if x[i] <= x[i - 1] {
            return Err(format!(
                "{field}.x[{i}]: value {} not above x[{}] = {} (x must increase strictly)",
                x[i],
                i - 1,
                x[i - 1]
            ));
        }
    }
    Ok(())
}

/// A stoichiometry- and temperature-dependent transport or kinetic coefficient:
/// value(θ̄, T) = max(multiplier · base(θ̄) · exp(E_a/R · (1/T_ref − 1/T)), minimum).
///
/// The TUM VTC5A fits (research §2.6) are of this form. The floor `minimum` is where a fit turns
/// negative (the cathode D_s poly3 at θ_p → 1) and must stay positive.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArrheniusFunction {
    pub base: StoichFunction,
    /// Dimensionless factor on the base fit (TUM "ref_factors").
    pub multiplier: f64,
    /// Activation energy E_a in J/mol.
    pub activation_energy_j_per_mol: f64,
    /// Reference temperature T_ref in K at which the Arrhenius factor is 1.
    pub reference_temperature_k: f64,
    /// Lower clamp of the value, same unit as the value (must be > 0).
    pub minimum: f64,
}

/// Value and partial derivatives of a coefficient: (value, ∂/∂θ̄, ∂/∂T).
#[derive(Clone, Copy, Debug, Default)]
pub struct CoefValue {
    pub value: f64,
    pub d_theta: f64,
    pub d_temperature: f64,
}

impl ArrheniusFunction {
    pub fn eval(&self, theta: f64, temperature_k: f64, gas_constant: f64) -> CoefValue {
        let (b, db) = self.base.eval(theta);
        let arr = arrhenius(
            self.activation_energy_j_per_mol,
            self.reference_temperature_k,
            temperature_k,
            gas_constant,
        );
        let v = self.multiplier * b * arr.0;
        if v <= self.minimum {
            return CoefValue {
                value: self.minimum,
                d_theta: 0.0,
                d_temperature: 0.0,
            };
        }
        CoefValue {
            value: v,
            d_theta: self.multiplier * db * arr.0,
            d_temperature: self.multiplier * b * arr.1,
        }
    }

    pub fn check(&self, field: &str) -> Result<(), String> {
        self.base.check(&format!("{field}.base"))?;
        positive(&format!("{field}.multiplier"), self.multiplier)?;
        in_range(
            &format!("{field}.activation_energy_j_per_mol"),
            self.activation_energy_j_per_mol,
            0.0,
            5e5,
        )?;
        in_range(
            &format!("{field}.reference_temperature_k"),
            self.reference_temperature_k,
            150.0,
            500.0,
        )?;
        positive(&format!("{field}.minimum"), self.minimum)
    }
}

/// Arrhenius factor exp(E/R (1/T_ref − 1/T)) and its derivative d/dT.
pub fn arrhenius(e_j_per_mol: f64, t_ref_k: f64, t_k: f64, gas_constant: f64) -> (f64, f64) {
    let a = e_j_per_mol / gas_constant * (1.0 / t_ref_k - 1.0 / t_k);
    // exactly 1 without the exp for a temperature-independent value or at T_ref (isothermal
    // runs at the reference temperature evaluate this a few times per model evaluation)
    let f = if a == 0.0 { 1.0 } else { a.exp() };
    (f, f * e_j_per_mol / (gas_constant * t_k * t_k))
}

/// A function of the electrolyte concentration c (mol/m³), written in c̃ = c / 1000 (mol/L)
/// as the published fits are.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ConcentrationFunction {
    /// a · exp(b · c̃) (D_e, Albertus 2009 / Ecker 2015 form).
    Exponential {
        prefactor: f64,
        rate_per_mol_per_l: f64,
    },
    /// Σ c_i c̃^(n−i), highest power first (κ, Capiglia 1999 form).
    Polynomial { coefficients: Vec<f64> },
    /// num(c̃)/den(c̃), both highest power first (thermodynamic factor, Lundgren 2014 form).
    Rational {
        numerator: Vec<f64>,
        denominator: Vec<f64>,
    },
    /// Interpolation over c in mol/m³ (not c̃), flat outside.
    Table {
        x_mol_per_m3: Vec<f64>,
        y: Vec<f64>,
        /// Linear (default) or a cubic spline.
        #[serde(default, skip_serializing_if = "Interpolation::is_linear")]
        interpolation: Interpolation,
        #[serde(skip)]
        lookup: TableLookup,
    },
    /// A formula in x = c in mol/m³ (not c̃: BPX's convention, see [`Expression`]).
    Expression { expression: Expression },
}

impl ConcentrationFunction {
    /// Value, d/dc and d²/dc² with c in mol/m³.
    pub fn eval2(&self, c: f64) -> (f64, f64, f64) {
        const S: f64 = 1e-3; // dc̃/dc
        match self {
            ConcentrationFunction::Exponential {
                prefactor,
                rate_per_mol_per_l,
            } => {
                let v = prefactor * (rate_per_mol_per_l * c * S).exp();
                let k = rate_per_mol_per_l * S;
                (v, k * v, k * k * v)
            }
            ConcentrationFunction::Polynomial { coefficients } => {
                let (v, d, dd) = horner2(coefficients, c * S);
                (v, d * S, dd * S * S)
            }
            ConcentrationFunction::Rational {
                numerator,
                denominator,
            } => {
                let (n, dn, ddn) = horner2(numerator, c * S);
                let (d, dd, ddd) = horner2(denominator, c * S);
                let v = n / d;
                let dv = (dn * d - n * dd) / (d * d);
                let ddv = (ddn - 2.0 * dv * dd - v * ddd) / d;
                (v, dv * S, ddv * S * S)
            }
            ConcentrationFunction::Table {
                x_mol_per_m3,
                y,
                interpolation,
                lookup,
            } => match interpolation {
                Interpolation::Linear => {
                    let (v, d) = lookup.interp(x_mol_per_m3, y, c);
                    (v, d, 0.0)
                }
                Interpolation::Cubic => lookup.cubic(x_mol_per_m3, y, c),
            },
            ConcentrationFunction::Expression { expression } => expression.eval2(c),
        }
    }

    pub fn eval(&self, c: f64) -> (f64, f64) {
        let (v, d, _) = self.eval2(c);
        (v, d)
    }

    pub fn check(&self, field: &str) -> Result<(), String> {
        match self {
            ConcentrationFunction::Exponential {
                prefactor,
                rate_per_mol_per_l,
            } => {
                positive(&format!("{field}.prefactor"), *prefactor)?;
                check_finite(
                    &format!("{field}.rate_per_mol_per_l"),
                    &[*rate_per_mol_per_l],
                )
            }
            ConcentrationFunction::Polynomial { coefficients } => {
                if coefficients.is_empty() {
                    return Err(format!(
                        "{field}.coefficients: value [] (allowed: at least 1 coefficient)"
                    ));
                }
                check_finite(&format!("{field}.coefficients"), coefficients)
            }
            ConcentrationFunction::Rational {
                numerator,
                denominator,
            } => {
                if numerator.is_empty() || denominator.is_empty() {
                    return Err(format!(
                        "{field}: value with an empty numerator or denominator (allowed: at least 1 coefficient each)"
                    ));
                }
                check_finite(&format!("{field}.numerator"), numerator)?;
                check_finite(&format!("{field}.denominator"), denominator)
            }
            ConcentrationFunction::Table {
                x_mol_per_m3, y, ..
            } => check_table(field, x_mol_per_m3, y),
            // 10 to 4000 mol/m³: the range an electrolyte sees in a charge
            ConcentrationFunction::Expression { expression } => {
                check_formula(field, expression, (1..=400).map(|k| k as f64 * 10.0))
            }
        }
    }
}

/// A function of the electrolyte concentration c in mol/m³: value, d/dc and d²/dc². The
/// electrolyte transport is written against this, so it takes a property at one temperature
/// or the temperature derivative of one alike.
pub trait OfConcentration {
    fn eval2(&self, c: f64) -> (f64, f64, f64);

    fn eval(&self, c: f64) -> (f64, f64) {
        let (v, d, _) = self.eval2(c);
        (v, d)
    }
}

impl OfConcentration for ConcentrationFunction {
    fn eval2(&self, c: f64) -> (f64, f64, f64) {
        ConcentrationFunction::eval2(self, c)
    }
}

/// Tables over c at several temperatures, for a property that is not an Arrhenius factor times
/// one function of c (PyBaMM's NCA_Kim2011 and Ai2020 electrolytes). Between the temperatures
/// ln(value) is interpolated linearly in 1/T, outside them extrapolated with the end
/// segment's slope: exact for Arrhenius data, an activation energy varying piecewise else.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemperatureTables {
    /// Temperatures of the tables, K (increasing, at least 2).
    pub temperatures_k: Vec<f64>,
    /// Concentrations shared by the tables, mol/m³ (increasing).
    pub x_mol_per_m3: Vec<f64>,
    /// One row of positive values per temperature, in the property's SI unit.
    pub y: Vec<Vec<f64>>,
}

impl TemperatureTables {
    pub fn check(&self, field: &str) -> Result<(), String> {
        let t = &self.temperatures_k;
        if t.len() < 2 || t.windows(2).any(|w| !(w[1] > w[0])) {
            return Err(format!(
                "{field}.temperatures_k: value {t:?} (allowed: at least 2, increasing)"
            ));
        }
        in_range(&format!("{field}.temperatures_k[0]"), t[0], 150.0, 500.0)?;
        in_range(
            &format!("{field}.temperatures_k[{}]", t.len() - 1),
            t[t.len() - 1],
            150.0,
            500.0,
        )?;
        if self.y.len() != t.len() {
            return Err(format!(
                "{field}.y: value with {} rows (allowed: one per temperature, {})",
                self.y.len(),
                t.len()
            ));
        }
        for (k, row) in self.y.iter().enumerate() {
            check_table(&format!("{field}.y[{k}]"), &self.x_mol_per_m3, row)?;
            if let Some(v) = row.iter().find(|v| !(**v > 0.0)) {
                return Err(format!(
                    "{field}.y[{k}]: value {} (allowed: > 0)",
                    crate::error::num(*v)
                ));
            }
        }
        Ok(())
    }

    /// The tables at temperature t as a function of c.
    pub fn at(&self, t: f64) -> PropertyAt<'_> {
        let (segment, w, dw_dt) = self.segment(t);
        PropertyAt::Tables {
            tables: self,
            segment,
            w,
            dw_dt,
            dt: false,
            scale: 1.0,
        }
    }

    /// The segment [T_a, T_b] used at t, the weight w of T_b in 1/T and dw/dT.
    fn segment(&self, t: f64) -> (usize, f64, f64) {
        let ts = &self.temperatures_k;
        let a = ts.windows(2).position(|w| t < w[1]).unwrap_or(ts.len() - 2);
        let (ua, ub) = (1.0 / ts[a], 1.0 / ts[a + 1]);
        (a, (1.0 / t - ua) / (ub - ua), -1.0 / (t * t * (ub - ua)))
    }
}

/// An electrolyte property at one temperature T as a function of c, and (`dt`) its
/// temperature derivative as a function of c.
#[derive(Clone, Copy, Debug)]
pub enum PropertyAt<'a> {
    /// f(c) · arr(T), with arr and d arr/dT at T.
    Separable {
        f: &'a ConcentrationFunction,
        arr: f64,
        darr: f64,
    },
    /// [`TemperatureTables`] at T: segment, weight of its upper table, dw/dT; `dt` selects ∂/∂T;
    /// `scale` multiplies the tables (the property's multiplier).
    Tables {
        tables: &'a TemperatureTables,
        segment: usize,
        w: f64,
        dw_dt: f64,
        dt: bool,
        scale: f64,
    },
}

impl PropertyAt<'_> {
    /// The temperature derivative ∂/∂T of the property, as a function of c.
    pub fn dt(&self) -> Self {
        match *self {
            PropertyAt::Separable { f, darr, .. } => PropertyAt::Separable {
                f,
                arr: darr,
                darr: 0.0,
            },
            PropertyAt::Tables {
                tables,
                segment,
                w,
                dw_dt,
                scale,
                ..
            } => PropertyAt::Tables {
                tables,
                segment,
                w,
                dw_dt,
                dt: true,
                scale,
            },
        }
    }

    /// (∂/∂T)/value, independent of c for a separable property (d ln arr/dT), else None.
    pub fn separable_log_slope(&self) -> Option<f64> {
        match *self {
            PropertyAt::Separable { arr, darr, .. } => Some(darr / arr),
            PropertyAt::Tables { .. } => None,
        }
    }
}

impl OfConcentration for PropertyAt<'_> {
    /// Inlined into the transport's loop over faces: the separable case is one lookup and a
    /// multiply; the tables' logarithms are out of line.
    #[inline]
    fn eval2(&self, c: f64) -> (f64, f64, f64) {
        match *self {
            PropertyAt::Separable { f, arr, .. } => {
                let (v, d, dd) = f.eval2(c);
                (v * arr, d * arr, dd * arr)
            }
            PropertyAt::Tables {
                tables,
                segment,
                w,
                dw_dt,
                dt,
                scale,
            } => {
                let (v, d, dd) = tables_eval2(tables, segment, w, dw_dt, dt, c);
                (v * scale, d * scale, dd * scale)
            }
        }
    }
}

/// [`PropertyAt::Tables`] at c: the value (or, with `dt`, its ∂/∂T) and two c-derivatives.
#[inline(never)]
fn tables_eval2(
    tables: &TemperatureTables,
    segment: usize,
    w: f64,
    dw_dt: f64,
    dt: bool,
    c: f64,
) -> (f64, f64, f64) {
    let x = &tables.x_mol_per_m3;
    let (ya, da) = interp(x, &tables.y[segment], c);
    let (yb, db) = interp(x, &tables.y[segment + 1], c);
    // ln v = (1 − w) ln y_a + w ln y_b, each y piecewise linear in c
    let (ga, gb) = (da / ya, db / yb);
    let (la, lb) = (ya.ln(), yb.ln());
    let v = ((1.0 - w) * la + w * lb).exp();
    let g = (1.0 - w) * ga + w * gb;
    let dg = -(1.0 - w) * ga * ga - w * gb * gb;
    if !dt {
        return (v, v * g, v * (g * g + dg));
    }
    // ∂/∂T of (v, v g, v (g² + g')) with ∂ ln v/∂T = q, ∂g/∂T = (g_b − g_a) w'
    let q = (lb - la) * dw_dt;
    let gt = (gb - ga) * dw_dt;
    let dgt = (ga * ga - gb * gb) * dw_dt;
    (
        v * q,
        v * (q * g + gt),
        v * (q * (g * g + dg) + 2.0 * g * gt + dgt),
    )
}

/// Horner with value, first and second derivative.
fn horner2(c: &[f64], x: f64) -> (f64, f64, f64) {
    let mut v = 0.0;
    let mut d = 0.0;
    let mut dd = 0.0;
    for &ci in c {
        dd = dd * x + 2.0 * d;
        d = d * x + v;
        v = v * x + ci;
    }
    (v, d, dd)
}

/// [`crate::error::positive`] with the message as the parameter checks carry it.
pub(crate) fn positive(field: &str, v: f64) -> Result<(), String> {
    crate::error::positive(field, v)
        .map(|_| ())
        .map_err(|e| e.to_string())
}

/// [`crate::error::in_range`] with the message as the parameter checks carry it.
pub(crate) fn in_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), String> {
    crate::error::in_range(field, v, lo, hi)
        .map(|_| ())
        .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn horner_derivatives_match_finite_differences() {
        let c = [3.0, -2.0, 0.5, 1.0];
        let x = 0.37;
        let h = 1e-6;
        let (_, d) = horner(&c, x);
        let fd = (horner(&c, x + h).0 - horner(&c, x - h).0) / (2.0 * h);
        assert!((d - fd).abs() < 1e-8);
        let (_, d1, d2) = horner2(&c, x);
        let fd2 = (horner2(&c, x + h).1 - horner2(&c, x - h).1) / (2.0 * h);
        assert!((d1 - d).abs() < 1e-12);
        assert!((d2 - fd2).abs() < 1e-6);
    }

    #[test]
    fn rational_second_derivative() {
        let f = ConcentrationFunction::Rational {
            numerator: vec![0.2731, 0.6352, 0.4577],
            denominator: vec![0.1291, -0.3517, 0.4893, 0.5713],
        };
        let c = 1200.0;
        let h = 1e-2;
        let (_, d, dd) = f.eval2(c);
        let fd = (f.eval(c + h).0 - f.eval(c - h).0) / (2.0 * h);
        let fdd = (f.eval(c + h).1 - f.eval(c - h).1) / (2.0 * h);
        assert!((d - fd).abs() < 1e-9 * (1.0 + d.abs()));
        assert!((dd - fdd).abs() < 1e-8);
    }

    /// The not-a-knot spline reproduces a cubic exactly, reads graphite's exp(−39 θ) OCP
    /// from 101 points to a few µV where straight lines are off by 0.8 mV, and its slope and
    /// curvature are its value's derivatives.
    #[test]
    fn cubic_tables_are_splines() {
        let x: Vec<f64> = (0..=24).map(|k| (k as f64 / 24.0).powf(1.3)).collect();
        let p = |t: f64| 2.0 - t + 3.0 * t * t - 1.5 * t * t * t;
        let f = ConcentrationFunction::Table {
            x_mol_per_m3: x.clone(),
            y: x.iter().map(|&t| p(t)).collect(),
            interpolation: Interpolation::Cubic,
            lookup: Default::default(),
        };
        for t in [0.013, 0.37, 0.5, 0.91, 0.999] {
            let (v, d, dd) = f.eval2(t);
            assert!((v - p(t)).abs() < 1e-12, "{t}: {v}");
            assert!(
                (d - (-1.0 + 6.0 * t - 4.5 * t * t)).abs() < 1e-10,
                "{t}: {d}"
            );
            assert!((dd - (6.0 - 9.0 * t)).abs() < 1e-8, "{t}: {dd}");
        }
        assert_eq!(f.eval2(-1.0), (2.0, 0.0, 0.0));
        let ocp = |t: f64| {
            1.9793 * (-39.3631 * t).exp() + 0.2482
                - 0.0909 * (29.8538 * (t - 0.1234)).tanh()
                - 0.04478 * (14.9159 * (t - 0.2769)).tanh()
                - 0.0205 * (30.4444 * (t - 0.6103)).tanh()
        };
        let xs: Vec<f64> = (0..=100).map(|k| k as f64 / 100.0).collect();
        let ys: Vec<f64> = xs.iter().map(|&t| ocp(t)).collect();
        let table = |interpolation| StoichFunction::Table {
            variable: StoichVariable::Stoichiometry,
            x: xs.clone(),
            y: ys.clone(),
            interpolation,
            lookup: Default::default(),
        };
        let (lin, cub) = (table(Interpolation::Linear), table(Interpolation::Cubic));
        let worst = |f: &StoichFunction| {
            (0..=2000)
                .map(|k| 0.08 + 0.9 * k as f64 / 2000.0)
                .map(|t| (f.eval(t).0 - ocp(t)).abs())
                .fold(0.0, f64::max)
        };
        let (el, ec) = (worst(&lin), worst(&cub));
        assert!(el > 5e-4 && ec < 2e-5, "linear {el} V, cubic {ec} V");
        let (v, d) = cub.eval(0.1234);
        let h = 1e-6;
        let fd = (cub.eval(0.1234 + h).0 - cub.eval(0.1234 - h).0) / (2.0 * h);
        assert!((d - fd).abs() < 1e-6 * d.abs().max(1.0), "{d} vs {fd}");
        assert!((v - ocp(0.1234)).abs() < 2e-5);
    }

    #[test]
    fn table_interpolates_and_clamps() {
        let f = StoichFunction::Table {
            variable: StoichVariable::Stoichiometry,
            x: vec![0.0, 0.5, 1.0],
            y: vec![1.0, 2.0, 0.0],
            interpolation: Interpolation::Linear,
            lookup: Default::default(),
        };
        assert_eq!(f.eval(0.25), (1.5, 2.0));
        assert_eq!(f.eval(0.75), (1.0, -4.0));
        assert_eq!(f.eval(1.5).0, 0.0);
        // a non-uniform table falls back to the search
        let (v, d) = interp(&[0.0, 0.1, 1.0], &[0.0, 1.0, 10.0], 0.55);
        assert!((v - 5.5).abs() < 1e-12 && (d - 10.0).abs() < 1e-12);
        assert_eq!(interp(&[0.0, 0.1, 1.0], &[0.0, 1.0, 10.0], 0.1).0, 1.0);
        assert!(f.check("t").is_ok());
        let bad = StoichFunction::Table {
            variable: StoichVariable::Stoichiometry,
            x: vec![0.0, 0.0],
            y: vec![1.0, 2.0],
            interpolation: Interpolation::Linear,
            lookup: Default::default(),
        };
        assert!(bad.check("ocp").unwrap_err().contains("ocp.x[1]"));
    }

    #[test]
    fn table_lookup_matches_interp_bit_for_bit() {
        // a uniform table (the guessed interval), a non-uniform one (the search), and
        // points on the nodes, between them and outside
        let uniform: Vec<f64> = (0..101).map(|i| i as f64 * 0.01).collect();
        let graded: Vec<f64> = (0..101).map(|i| (i as f64 * 0.01).powi(2)).collect();
        for x in [uniform, graded] {
            let y: Vec<f64> = x.iter().map(|v| (3.0 * v).sin() + v * v).collect();
            let lookup = TableLookup::default();
            for k in 0..=1000 {
                let xx = -0.05 + 1.1 * k as f64 / 1000.0;
                assert_eq!(lookup.interp(&x, &y, xx), interp(&x, &y, xx), "at {xx}");
            }
            for &xx in &x {
                assert_eq!(lookup.interp(&x, &y, xx), interp(&x, &y, xx), "node {xx}");
            }
        }
    }

    /// Tables made from Arrhenius data reproduce it between and beyond their temperatures, and
    /// the c- and T-derivatives of a non-separable table match finite differences.
    #[test]
    fn temperature_tables_interpolate_in_inverse_temperature() {
        let x: Vec<f64> = (0..41).map(|i| 100.0 * i as f64).collect();
        let f = |c: f64| 1e-10 * (1.0 + 0.5 * (c / 1000.0) - 0.1 * (c / 1000.0).powi(2));
        let arr = |t: f64| arrhenius(3e4, 298.15, t, 8.314).0;
        let temps = vec![273.15, 298.15, 318.15];
        let tables = TemperatureTables {
            temperatures_k: temps.clone(),
            x_mol_per_m3: x.clone(),
            y: temps
                .iter()
                .map(|t| x.iter().map(|c| f(*c) * arr(*t)).collect())
                .collect(),
        };
        assert!(tables.check("t").is_ok());
        for t in [260.0, 285.0, 310.0, 330.0] {
            // on the nodes the c-interpolation is exact, so only the T-interpolation shows
            let v = tables.at(t).eval(1200.0).0;
            assert!((v / (f(1200.0) * arr(t)) - 1.0).abs() < 1e-12, "{t}: {v}");
        }
        // non-separable: a c-dependent activation energy
        let y: Vec<Vec<f64>> = temps
            .iter()
            .map(|t| {
                x.iter()
                    .map(|c| f(*c) * arrhenius(2e4 + 5.0 * c, 298.15, *t, 8.314).0)
                    .collect()
            })
            .collect();
        let tab = TemperatureTables { y, ..tables };
        let (c, t) = (1234.0, 301.0);
        let (v, dv, _) = tab.at(t).eval2(c);
        let h = 1e-3;
        let fd_c = (tab.at(t).eval(c + h).0 - tab.at(t).eval(c - h).0) / (2.0 * h);
        assert!((dv - fd_c).abs() < 1e-6 * dv.abs(), "{dv} vs {fd_c}");
        let (vt, dvt, _) = tab.at(t).dt().eval2(c);
        let ht = 1e-4;
        let fd_t = (tab.at(t + ht).eval(c).0 - tab.at(t - ht).eval(c).0) / (2.0 * ht);
        let fd_ct = (tab.at(t + ht).eval(c).1 - tab.at(t - ht).eval(c).1) / (2.0 * ht);
        assert!((vt - fd_t).abs() < 1e-6 * vt.abs(), "{vt} vs {fd_t}");
        assert!((dvt - fd_ct).abs() < 1e-5 * dvt.abs(), "{dvt} vs {fd_ct}");
        assert!(v > 0.0);
        // bad tables are named
        let bad = TemperatureTables {
            temperatures_k: vec![300.0, 290.0],
            ..tab.clone()
        };
        assert!(bad.check("d").unwrap_err().contains("d.temperatures_k"));
    }
}
