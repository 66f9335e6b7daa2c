//! PyBaMM parameter sets, as exported to JSON (numbers as numbers; functions as tables on 101
//! points at fixed values of their other arguments, T-dependent ones at three temperatures; see
//! `shared/reference/pybamm/README.md`), mapped onto fastcharge's parameters.
//!
//! What maps: geometry (area = electrode width × height), porosities, active fractions, radii,
//! c_max, the eSOH stoichiometry window (PyBaMM's SOC scale), OCPs (tables), particle
//! diffusivities (numbers, or tables in θ with an Arrhenius factor fitted from the three
//! temperatures), exchange-current densities of the form k(T)·√(c_e c_s (c_max − c_s)) (k and
//! its activation energy recovered from the tables and checked), electrolyte D_e and κ (tables
//! in c_e times a fitted Arrhenius factor where separable, else tables at the three exported
//! temperatures interpolated in 1/T), transference number,
//! thermodynamic factor, Bruggeman exponents (one per region where they differ), solid
//! conductivities times PyBaMM's solid transport efficiency (1 − ε)^b_s, voltage cut-offs, nominal
//! capacity, and the lumped thermal model (C_th from the layer densities and heat capacities, h·A
//! from the cooling area) as a two-node model with a negligible inner resistance.
//! The OCP entropic change maps (a number or a function of sto) with PyBaMM's reference
//! temperature. What is refused, naming the parameter: a contact resistance,
//! exchange currents of another form, and particle T-dependences that are not
//! Arrhenius-separable.

use super::*;
use serde_json::Value;

/// Parses the JSON text of a PyBaMM export into a validated parameter set.
pub fn from_pybamm_json(text: &str, origin: &str) -> Result<CellParameters, ParameterError> {
    let v: Value = serde_json::from_str(text).map_err(|e| ParameterError::Parse {
        path: origin.into(),
        message: e.to_string(),
    })?;
    let p = map(&v).map_err(|m| ParameterError::Pybamm(format!("{m} (PyBaMM set {origin})")))?;
    p.validate().map_err(|e| match e {
        ParameterError::Invalid(m) => ParameterError::Pybamm(match pybamm_key_of(&m) {
            Some(k) => format!("PyBaMM parameter {k:?} (mapped to {m}) in {origin}"),
            None => format!("{m} (PyBaMM set {origin})"),
        }),
        e => e,
    })?;
    Ok(p)
}

/// The PyBaMM parameter a mapped field comes from, for a refusal of the mapped set: the user
/// edits the PyBaMM key, not fastcharge's field. `message` starts with the field.
fn pybamm_key_of(message: &str) -> Option<String> {
    let field = message.split([':', ' ']).next()?;
    let (side, rest) = match field.split_once('.') {
        Some(("negative", r)) => ("Negative", r),
        Some(("positive", r)) => ("Positive", r),
        _ => ("", field),
    };
    let lower = side.to_lowercase();
    let key = match (side, rest) {
        ("", "electrode_area_m2") => "Electrode height [m] × Electrode width [m]".into(),
        ("", "charge_transfer_coefficient") => {
            "Negative electrode charge transfer coefficient".into()
        }
        ("", "separator.thickness_m") => "Separator thickness [m]".into(),
        ("", "separator.porosity") => "Separator porosity".into(),
        ("", "electrolyte.initial_concentration_mol_per_m3") => {
            "Initial concentration in electrolyte [mol.m-3]".into()
        }
        ("", "electrolyte.transference_number") => "Cation transference number".into(),
        ("", f) if f.starts_with("electrolyte.bruggeman") => {
            "Negative electrode Bruggeman coefficient (electrolyte) (and the separator's, the positive's)".into()
        }
        ("", f) if f.starts_with("electrolyte.diffusivity") => {
            "Electrolyte diffusivity [m2.s-1]".into()
        }
        ("", f) if f.starts_with("electrolyte.conductivity") => {
            "Electrolyte conductivity [S.m-1]".into()
        }
        ("", f) if f.starts_with("electrolyte.thermodynamic_factor") => {
            "Thermodynamic factor".into()
        }
        ("", "capacity.nominal_capacity_ah") => "Nominal cell capacity [A.h]".into(),
        ("", f) if f.starts_with("capacity.") => {
            "the electrode geometry and eSOH window (the capacity they give)".into()
        }
        ("", f) if f.starts_with("thermal.r_out") => {
            "Total heat transfer coefficient [W.m-2.K-1] × Cell cooling surface area [m2]".into()
        }
        ("", f) if f.starts_with("thermal.") => {
            "Cell volume [m3] and the layers' density [kg.m-3] and specific heat capacity [J.kg-1.K-1]".into()
        }
        ("", "limits.max_voltage_v") => "Upper voltage cut-off [V]".into(),
        ("", "limits.min_voltage_v") => "Lower voltage cut-off [V]".into(),
        (_, "thickness_m") => format!("{side} electrode thickness [m]"),
        (_, "particle_radius_m") => format!("{side} particle radius [m]"),
        (_, "active_volume_fraction") => {
            format!("{side} electrode active material volume fraction")
        }
        (_, "porosity") => format!("{side} electrode porosity"),
        (_, "max_concentration_mol_per_m3") => {
            format!("Maximum concentration in {lower} electrode [mol.m-3]")
        }
        (_, f) if f.starts_with("stoichiometry_at_soc") => {
            format!("the eSOH window of the {lower} electrode (its OCP and the cut-offs)")
        }
        (_, "conductivity_s_per_m") => format!("{side} electrode conductivity [S.m-1]"),
        (_, f) if f.starts_with("ocp") => format!("{side} electrode OCP [V]"),
        (_, f) if f.starts_with("entropic_change") => {
            format!("{side} electrode OCP entropic change [V.K-1]")
        }
        (_, f) if f.starts_with("diffusivity") => format!("{side} particle diffusivity [m2.s-1]"),
        (_, f) if f.starts_with("rate_constant") => {
            format!("{side} electrode exchange-current density [A.m-2]")
        }
        _ => return None,
    };
    Some(key)
}

/// The side-reaction kinetics of a set that has them (OKane2022 and its relatives), off as
/// the set's default, with the SEI film counted whole (PyBaMM's "SEI film resistance": its
/// other SPMe parts have no film). Functions are accepted only in the forms the model
/// implements (named by PyBaMM's function name); a set without them gets O'Kane 2022's values.
fn side_reactions(s: &Set, name: &str) -> Result<super::SideReactions, String> {
    let mut sr = super::SideReactions::okane2022();
    sr.sei.film = super::SeiFilm::Thickness;
    if s.p.get("SEI solvent diffusivity [m2.s-1]").is_none()
        && s.p
            .get("Lithium plating kinetic rate constant [m.s-1]")
            .is_none()
    {
        sr.source = format!("{} (the set has none)", sr.source);
        return Ok(sr);
    }
    let e = &mut sr.sei;
    e.initial_thickness_m = s.num_or("Initial SEI thickness [m]", e.initial_thickness_m)?;
    e.partial_molar_volume_m3_per_mol = s.num_or(
        "SEI partial molar volume [m3.mol-1]",
        e.partial_molar_volume_m3_per_mol,
    )?;
    e.lithium_per_sei = s.num_or("Ratio of lithium moles to SEI moles", e.lithium_per_sei)?;
    e.resistivity_ohm_m = s.num_or("SEI resistivity [Ohm.m]", e.resistivity_ohm_m)?;
    e.activation_energy_j_per_mol = s.num_or(
        "SEI growth activation energy [J.mol-1]",
        e.activation_energy_j_per_mol,
    )?;
    e.reference_temperature_k = s.num_or("Reference temperature [K]", e.reference_temperature_k)?;
    e.solvent_diffusivity_m2_per_s = s.num_or(
        "SEI solvent diffusivity [m2.s-1]",
        e.solvent_diffusivity_m2_per_s,
    )?;
    e.solvent_concentration_mol_per_m3 = s.num_or(
        "Bulk solvent concentration [mol.m-3]",
        e.solvent_concentration_mol_per_m3,
    )?;
    e.exchange_current_density_a_per_m2 = s.num_or(
        "SEI reaction exchange current density [A.m-2]",
        e.exchange_current_density_a_per_m2,
    )?;
    e.open_circuit_potential_v =
        s.num_or("SEI open-circuit potential [V]", e.open_circuit_potential_v)?;
    e.ec_rate_constant_m_per_s = s.num_or(
        "SEI kinetic rate constant [m.s-1]",
        e.ec_rate_constant_m_per_s,
    )?;
    e.ec_diffusivity_m2_per_s = s.num_or("EC diffusivity [m2.s-1]", e.ec_diffusivity_m2_per_s)?;
    e.ec_concentration_mol_per_m3 = s.num_or(
        "EC initial concentration in electrolyte [mol.m-3]",
        e.ec_concentration_mol_per_m3,
    )?;
    let p = &mut sr.plating;
    p.rate_constant_m_per_s = s.num_or(
        "Lithium plating kinetic rate constant [m.s-1]",
        p.rate_constant_m_per_s,
    )?;
    p.transfer_coefficient = s.num_or(
        "Lithium plating transfer coefficient",
        p.transfer_coefficient,
    )?;
    p.dead_lithium_decay_constant_per_s = s.num_or(
        "Dead lithium decay constant [s-1]",
        p.dead_lithium_decay_constant_per_s,
    )?;
    p.initial_plated_concentration_mol_per_m3 = s.num_or(
        "Initial plated lithium concentration [mol.m-3]",
        p.initial_plated_concentration_mol_per_m3,
    )?;
    p.reference_temperature_k = e.reference_temperature_k;
    // functions the model implements only in O'Kane's forms: another form (Mohtat2020's
    // constant plating exchange current) keeps O'Kane 2022's plating kinetics, and the set's
    // `source` says so (side reactions are off by default, so the set maps either way)
    let mut foreign = vec![];
    for (k, form) in [
        (
            "Exchange-current density for plating [A.m-2]",
            "plating_exchange_current_density_OKane2020",
        ),
        (
            "Exchange-current density for stripping [A.m-2]",
            "stripping_exchange_current_density_OKane2020",
        ),
        (
            "Dead lithium decay rate [s-1]",
            "SEI_limited_dead_lithium_OKane2022",
        ),
    ] {
        if let Some(v) = s.p.get(k) {
            if v.get("name").and_then(|n| n.as_str()) != Some(form) {
                foreign.push(k);
            }
        }
    }
    if !foreign.is_empty() {
        let okane = super::SideReactions::okane2022().plating;
        sr.plating = okane;
        sr.source = format!(
            "{name} (PyBaMM export): SEI kinetics mapped; plating kinetics O'Kane 2022's (the set's {} not in the forms the model implements, F k c_e and F k c_Li); off by default",
            foreign.join(", ")
        );
        return Ok(sr);
    }
    sr.source = format!("{name} (PyBaMM export): SEI and plating kinetics mapped, off by default");
    Ok(sr)
}

/// Loads a PyBaMM export file.
pub fn load_pybamm(path: &Path) -> Result<CellParameters, ParameterError> {
    from_pybamm_json(&read_param_file(path)?, &path.display().to_string())
}

/// What a JSON value is, for a message ("a function", "the string \"abc\"").
fn kind(v: &Value) -> String {
    match v {
        Value::Object(o) if o.get("type").and_then(|t| t.as_str()) == Some("function") => {
            "a function (not mapped)".into()
        }
        v => json_kind(v),
    }
}

struct Set<'a> {
    p: &'a serde_json::Map<String, Value>,
}

impl<'a> Set<'a> {
    fn raw(&self, k: &str) -> Result<&'a Value, String> {
        self.p
            .get(k)
            .ok_or_else(|| format!("PyBaMM parameter {k:?}: missing"))
    }

    fn num(&self, k: &str) -> Result<f64, String> {
        let v = self.raw(k)?;
        v.as_f64().ok_or_else(|| {
            format!(
                "PyBaMM parameter {k:?}: expected a number, found {}",
                kind(v)
            )
        })
    }

    fn num_or(&self, k: &str, default: f64) -> Result<f64, String> {
        match self.p.get(k) {
            None => Ok(default),
            Some(_) => self.num(k),
        }
    }

    /// A number that must be > 0 (a density, a heat capacity, a length).
    fn positive(&self, k: &str) -> Result<f64, String> {
        let v = self.num(k)?;
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(format!(
                "PyBaMM parameter {k:?}: value {} (allowed: > 0)",
                crate::error::num(v)
            ))
        }
    }

    /// The tables of a function parameter.
    fn tables(&self, k: &str) -> Result<Vec<Table>, String> {
        // a formula sampled at points is read back by a cubic spline (error O(h⁴): the
        // linear reading of graphite's exp(−39 θ) OCP between 101 points was off by 0.8 mV
        // at θ = 0.1); PyBaMM's own data tables (an Interpolant in the source) are read
        // linearly: the 101 samples do not recover the data's own knots either way (OKane2022's
        // OCP, a cubic Interpolant in PyBaMM, is 18 mV off near θ = 0.04 read so or so)
        let source = self.raw(k)?.get("source").and_then(|v| v.as_str());
        let interpolation = match source {
            Some(src) if !src.contains("Interpolant") => Interpolation::Cubic,
            _ => Interpolation::Linear,
        };
        let t = self
            .raw(k)?
            .get("tables")
            .and_then(|t| t.as_array())
            .ok_or_else(|| format!("PyBaMM parameter {k:?}: a function without tables"))?;
        t.iter()
            .map(|t| {
                let vary = t["vary"].as_str().unwrap_or("").to_string();
                let fixed = |a: &str| t["fixed"].get(a).and_then(|v| v.as_f64());
                let (xs, ys) = (t["x"].as_array(), t["y"].as_array());
                let (nx, ny) = (xs.map_or(0, |a| a.len()), ys.map_or(0, |a| a.len()));
                if nx != ny {
                    return Err(format!(
                        "PyBaMM parameter {k:?}: its table over {vary:?} has {nx} x values and {ny} y values (allowed: as many y as x)"
                    ));
                }
                let mut x = vec![];
                let mut y = vec![];
                for (a, b) in xs.into_iter().flatten().zip(ys.into_iter().flatten()) {
                    if let (Some(a), Some(b)) = (a.as_f64(), b.as_f64()) {
                        if b.is_finite() {
                            x.push(a);
                            y.push(b);
                        }
                    }
                }
                if x.len() >= 2 && x.windows(2).all(|w| w[1] < w[0]) {
                    return Err(format!(
                        "PyBaMM parameter {k:?}: its table over {vary:?} is reversed (x decreases from {} to {}; allowed: increasing x)",
                        x[0],
                        x[x.len() - 1]
                    ));
                }
                // the interpolations below need two points and an increasing argument
                if x.len() < 2 || x.windows(2).any(|w| !(w[1] > w[0])) {
                    return Err(format!(
                        "PyBaMM parameter {k:?}: its table over {vary:?} has {} finite points \
                         (needs at least 2, increasing; the export could not evaluate it)",
                        x.len()
                    ));
                }
                Ok(Table {
                    interpolation,
                    vary,
                    temperature_k: fixed("T"),
                    fixed_ce: fixed("c_e"),
                    fixed_sto: fixed("sto"),
                    x,
                    y,
                })
            })
            .collect()
    }
}

struct Table {
    /// How the points are read between them (cubic for a sampled formula).
    interpolation: Interpolation,
    vary: String,
    temperature_k: Option<f64>,
    /// The electrolyte concentration the table was taken at (mol/m³), where it says.
    fixed_ce: Option<f64>,
    /// The stoichiometry the table was taken at, where it says.
    fixed_sto: Option<f64>,
    x: Vec<f64>,
    y: Vec<f64>,
}

const T_REF: f64 = 298.15;

fn pick<'t>(tables: &'t [Table], vary: &str, t: f64) -> Option<&'t Table> {
    tables.iter().find(|x| {
        x.vary == vary
            && x.temperature_k
                .map(|v| (v - t).abs() < 1e-6)
                .unwrap_or(true)
    })
}

/// Activation energy from the ratio of a function at 273.15 and 318.15 K at the same argument,
/// checked against the 298.15 K value (Arrhenius-separable within 0.5 %); an error when the
/// data are not separable.
fn arrhenius_energy(
    name: &str,
    tables: &[Table],
    vary: &str,
    at: f64,
    r: f64,
) -> Result<f64, String> {
    arrhenius_fit(name, tables, vary, at, r)?
}

/// As [`arrhenius_energy`], with the outer error for missing or non-positive data and the
/// inner one for data that are not an Arrhenius factor times a function of `vary`.
fn arrhenius_fit(
    name: &str,
    tables: &[Table],
    vary: &str,
    at: f64,
    r: f64,
) -> Result<Result<f64, String>, String> {
    let val = |t: f64| -> Result<f64, String> {
        let tab = pick(tables, vary, t)
            .ok_or_else(|| format!("PyBaMM parameter {name:?}: no table at {t} K"))?;
        Ok(functions::interp(&tab.x, &tab.y, at).0)
    };
    let (a, b, c) = (val(273.15)?, val(T_REF)?, val(318.15)?);
    if !(a > 0.0 && b > 0.0 && c > 0.0) {
        return Err(format!(
            "PyBaMM parameter {name:?}: not positive at {vary} = {at}"
        ));
    }
    let e = r * (c / a).ln() / (1.0 / 273.15 - 1.0 / 318.15);
    let predicted = a * (e / r * (1.0 / 273.15 - 1.0 / T_REF)).exp();
    if ((predicted - b) / b).abs() > 5e-3 {
        return Ok(Err(format!(
            "PyBaMM parameter {name:?}: temperature dependence is not Arrhenius (not mapped)"
        )));
    }
    // separability: the same factor at other arguments
    for t in [273.15, 318.15] {
        let tab = pick(tables, vary, t)
            .ok_or_else(|| format!("PyBaMM parameter {name:?}: no table at {t} K"))?;
        let tr = pick(tables, vary, T_REF)
            .ok_or_else(|| format!("PyBaMM parameter {name:?}: no table at {T_REF} K"))?;
        let f = (e / r * (1.0 / T_REF - 1.0 / t)).exp();
        for (x, y) in tab.x.iter().zip(&tab.y) {
            let yr = functions::interp(&tr.x, &tr.y, *x).0;
            if yr.abs() > 1e-30 && ((y - f * yr) / yr).abs() > 1e-2 {
                return Ok(Err(format!("PyBaMM parameter {name:?}: its temperature factor depends on {vary} (not mapped)")));
            }
        }
    }
    Ok(Ok(e.max(0.0)))
}

/// The c_e tables at every exported temperature on their shared points where all are positive
/// (a D_e(c, T) or κ(c, T) that is not separable).
fn temperature_tables(k: &str, tables: &[Table]) -> Result<TemperatureTables, String> {
    let mut at_t: Vec<&Table> = tables
        .iter()
        .filter(|t| t.vary == "c_e" && t.temperature_k.is_some())
        .collect();
    at_t.sort_by(|a, b| a.temperature_k.partial_cmp(&b.temperature_k).unwrap());
    let x0 = &at_t
        .first()
        .ok_or_else(|| format!("PyBaMM parameter {k:?}: no c_e tables at temperatures"))?
        .x;
    let keep: Vec<usize> = (0..x0.len())
        .filter(|&i| {
            at_t.iter()
                .all(|t| t.x.get(i) == Some(&x0[i]) && t.y.get(i).is_some_and(|v| *v > 0.0))
        })
        .collect();
    let t = TemperatureTables {
        temperatures_k: at_t.iter().map(|t| t.temperature_k.unwrap()).collect(),
        x_mol_per_m3: keep.iter().map(|&i| x0[i]).collect(),
        y: at_t
            .iter()
            .map(|t| keep.iter().map(|&i| t.y[i]).collect())
            .collect(),
    };
    t.check(&format!("PyBaMM parameter {k:?} as temperature tables"))?;
    Ok(t)
}

/// ∂U/∂T as a number or a function of the stoichiometry; zero = none. PyBaMM's OCP is then
/// U_ref(θ) + (T − T_ref) ∂U/∂T(θ), with T_ref its "Reference temperature [K]".
fn entropic_change(s: &Set, k: &str) -> Result<Option<EntropicChange>, String> {
    let reference_temperature_k = s.num_or("Reference temperature [K]", T_REF)?;
    let dudt_v_per_k = match s.p.get(k) {
        None => return Ok(None),
        Some(v) => match v.as_f64() {
            Some(0.0) => return Ok(None),
            Some(x) => StoichFunction::Polynomial {
                variable: StoichVariable::Stoichiometry,
                coefficients: vec![x],
            },
            None => {
                let tables = s.tables(k)?;
                let t = tables
                    .iter()
                    .find(|t| t.vary == "sto" && t.temperature_k.is_none())
                    .ok_or_else(|| {
                        format!("PyBaMM parameter {k:?}: not a function of sto alone (not mapped)")
                    })?;
                stoich_table(t)
            }
        },
    };
    Ok(Some(EntropicChange {
        dudt_v_per_k,
        reference_temperature_k,
    }))
}

fn stoich_table(t: &Table) -> StoichFunction {
    StoichFunction::Table {
        variable: StoichVariable::Stoichiometry,
        x: t.x.clone(),
        y: t.y.clone(),
        interpolation: t.interpolation,
        lookup: Default::default(),
    }
}

fn particle_diffusivity(s: &Set, k: &str, r: f64) -> Result<ArrheniusFunction, String> {
    let raw = s.raw(k)?;
    if let Some(d) = raw.as_f64() {
        return Ok(ArrheniusFunction {
            base: StoichFunction::Polynomial {
                variable: StoichVariable::Stoichiometry,
                coefficients: vec![d],
            },
            multiplier: 1.0,
            activation_energy_j_per_mol: 0.0,
            reference_temperature_k: T_REF,
            minimum: d * 1e-6,
        });
    }
    let tables = s.tables(k)?;
    let tr = pick(&tables, "sto", T_REF)
        .ok_or_else(|| format!("PyBaMM parameter {k:?}: no sto table at {T_REF} K"))?;
    let e = if tables.iter().any(|t| t.temperature_k.is_some()) {
        arrhenius_energy(k, &tables, "sto", 0.5, r)?
    } else {
        0.0
    };
    let min =
        tr.y.iter()
            .cloned()
            .fold(f64::INFINITY, f64::min)
            .max(1e-20)
            * 1e-3;
    Ok(ArrheniusFunction {
        base: stoich_table(tr),
        multiplier: 1.0,
        activation_energy_j_per_mol: e,
        reference_temperature_k: T_REF,
        minimum: min,
    })
}

/// k(T) of i0 = k √(c_e c_s (c_max − c_s)), recovered from the tables and checked.
fn rate_constant(s: &Set, k: &str, cmax: f64, r: f64) -> Result<ArrheniusFunction, String> {
    let tables = s.tables(k)?;
    let tr = pick(&tables, "sto", T_REF)
        .ok_or_else(|| format!("PyBaMM parameter {k:?}: no sto table at {T_REF} K"))?;
    // the tables say at which c_e they were taken (older exports: 1000 mol/m³)
    let ce = tr.fixed_ce.unwrap_or(1000.0);
    if !(ce.is_finite() && ce > 0.0) {
        return Err(format!(
            "PyBaMM parameter {k:?}: its sto table was taken at c_e = {ce} mol/m³ (allowed: > 0)"
        ));
    }
    let mut ks = vec![];
    for (x, y) in tr.x.iter().zip(&tr.y) {
        if *x > 0.02 && *x < 0.98 {
            let c = x * cmax;
            ks.push(y / (ce * c * (cmax - c)).sqrt());
        }
    }
    let k0 = ks.iter().sum::<f64>() / ks.len().max(1) as f64;
    if ks.is_empty() || ks.iter().any(|v| ((v - k0) / k0).abs() > 1e-3) {
        return Err(format!(
            "PyBaMM parameter {k:?}: not of the form k·√(c_e c_s (c_max − c_s)) (not mapped)"
        ));
    }
    // c_e dependence must be √c_e
    if let Some(tc) = pick(&tables, "c_e", T_REF) {
        let c = tc.fixed_sto.unwrap_or(0.5) * cmax;
        for (x, y) in tc.x.iter().zip(&tc.y) {
            if *x > 10.0 {
                let pred = k0 * (x * c * (cmax - c)).sqrt();
                if ((y - pred) / pred).abs() > 1e-3 {
                    return Err(format!(
                        "PyBaMM parameter {k:?}: electrolyte dependence is not √c_e (not mapped)"
                    ));
                }
            }
        }
    }
    let e = arrhenius_energy(k, &tables, "sto", 0.5, r)?;
    Ok(ArrheniusFunction {
        base: StoichFunction::Polynomial {
            variable: StoichVariable::Stoichiometry,
            coefficients: vec![k0],
        },
        multiplier: 1.0,
        activation_energy_j_per_mol: e,
        reference_temperature_k: T_REF,
        minimum: k0 * 1e-6,
    })
}

fn electrolyte_property(s: &Set, k: &str, r: f64) -> Result<ElectrolyteProperty, String> {
    let raw = s.raw(k)?;
    if let Some(v) = raw.as_f64() {
        return Ok(ElectrolyteProperty {
            function: ConcentrationFunction::Polynomial {
                coefficients: vec![v],
            },
            activation_energy_j_per_mol: 0.0,
            reference_temperature_k: T_REF,
            temperature_tables: None,
            multiplier: 1.0,
        });
    }
    let tables = s.tables(k)?;
    let tr = pick(&tables, "c_e", T_REF)
        .ok_or_else(|| format!("PyBaMM parameter {k:?}: no c_e table at {T_REF} K"))?;
    // drop the non-positive end point (κ(0) = 0) so the interpolant stays positive
    let (x, y): (Vec<f64>, Vec<f64>) =
        tr.x.iter()
            .zip(&tr.y)
            .filter(|(_, y)| **y > 0.0)
            .map(|(a, b)| (*a, *b))
            .unzip();
    // an Arrhenius factor times a function of c where the data are so, else the tables at
    // each temperature (interpolated in 1/T)
    let (e, temperature_tables) = if tables.iter().any(|t| t.temperature_k.is_some()) {
        match arrhenius_fit(k, &tables, "c_e", 1000.0, r)? {
            Ok(e) => (e, None),
            Err(_) => (0.0, Some(temperature_tables(k, &tables)?)),
        }
    } else {
        (0.0, None)
    };
    Ok(ElectrolyteProperty {
        function: ConcentrationFunction::Table {
            x_mol_per_m3: x,
            y,
            interpolation: tr.interpolation,
            lookup: Default::default(),
        },
        activation_energy_j_per_mol: e,
        reference_temperature_k: T_REF,
        temperature_tables,
        multiplier: 1.0,
    })
}

/// The thermodynamic factor, a function of c_e only in fastcharge: one that varies with
/// temperature (Ai2020's) is refused by name.
fn thermodynamic_factor(s: &Set, r: f64) -> Result<ConcentrationFunction, String> {
    let k = "Thermodynamic factor";
    let p = electrolyte_property(s, k, r)?;
    if p.temperature_tables.is_some() || p.activation_energy_j_per_mol.abs() > 1.0 {
        return Err(format!(
            "PyBaMM parameter {k:?}: depends on temperature (mapped: a function of c_e only)"
        ));
    }
    Ok(p.function)
}

fn electrode(s: &Set, side: &str, esoh: &Value, r: f64) -> Result<Electrode, String> {
    let cap = |w: &str| format!("{side} {w}");
    // PyBaMM's solid transport efficiency (1 − ε)^b_s scales the matrix conductivity; the
    // effective value is what the SPMe's solid-phase ohmic term uses
    let b_s = s.num(&cap("electrode Bruggeman coefficient (electrode)"))?;
    let porosity = s.num(&cap("electrode porosity"))?;
    let sigma = s.num(&cap("electrode conductivity [S.m-1]"))? * (1.0 - porosity).powf(b_s);
    let entropic_change = entropic_change(s, &cap("electrode OCP entropic change [V.K-1]"))?;
    let cmax = s.num(&format!(
        "Maximum concentration in {} electrode [mol.m-3]",
        side.to_lowercase()
    ))?;
    let (k0, k100) = if side == "Negative" {
        (
            "x_0 (negative sto at 0% SOC)",
            "x_100 (negative sto at 100% SOC)",
        )
    } else {
        (
            "y_0 (positive sto at 0% SOC)",
            "y_100 (positive sto at 100% SOC)",
        )
    };
    let sto = |k: &str| {
        esoh.get(k)
            .and_then(|v| v.as_f64())
            .ok_or_else(|| format!("PyBaMM export: esoh {k:?} missing"))
    };
    let ocp = s.tables(&cap("electrode OCP [V]"))?;
    let ocp = ocp
        .iter()
        .find(|t| t.vary == "sto")
        .ok_or_else(|| format!("PyBaMM parameter \"{side} electrode OCP [V]\": no sto table"))?;
    Ok(Electrode {
        thickness_m: s.num(&cap("electrode thickness [m]"))?,
        particle_radius_m: s.num(&cap("particle radius [m]"))?,
        active_volume_fraction: s.num(&cap("electrode active material volume fraction"))?,
        porosity,
        max_concentration_mol_per_m3: cmax,
        stoichiometry_at_soc0: sto(k0)?,
        stoichiometry_at_soc100: sto(k100)?,
        film_resistance_ohm_m2: 0.0,
        conductivity_s_per_m: Some(sigma),
        ocp_shift_v: 0.0,
        entropic_change,
        ocp: stoich_table(ocp),
        diffusivity: particle_diffusivity(s, &cap("particle diffusivity [m2.s-1]"), r)?,
        rate_constant: rate_constant(
            s,
            &cap("electrode exchange-current density [A.m-2]"),
            cmax,
            r,
        )?,
    })
}

fn map(v: &Value) -> Result<CellParameters, String> {
    let p = v
        .get("parameters")
        .and_then(|p| p.as_object())
        .ok_or("not a PyBaMM export: no \"parameters\" object")?;
    let esoh = v
        .get("esoh")
        .ok_or("not a PyBaMM export: no \"esoh\" window")?;
    let name = v
        .get("parameter_set")
        .and_then(|s| s.as_str())
        .unwrap_or("pybamm")
        .to_string();
    let s = Set { p };
    // PyBaMM's constants (pybamm.constants)
    let (f, r) = (96485.33212, 8.314462618);
    let contact = s.num_or("Contact resistance [Ohm]", 0.0)?;
    if contact != 0.0 {
        return Err(format!(
            "PyBaMM parameter \"Contact resistance [Ohm]\": value {contact} (mapped: 0 only)"
        ));
    }
    let brug: Vec<f64> = ["Negative electrode", "Separator", "Positive electrode"]
        .iter()
        .map(|r| s.num(&format!("{r} Bruggeman coefficient (electrolyte)")))
        .collect::<Result<_, _>>()?;
    let by_region = brug
        .iter()
        .any(|b| (b - brug[0]).abs() > 1e-12)
        .then(|| [brug[0], brug[1], brug[2]]);
    let negative = electrode(&s, "Negative", esoh, r)?;
    let positive = electrode(&s, "Positive", esoh, r)?;
    let area = s.num("Electrode width [m]")? * s.num("Electrode height [m]")?;
    // lumped thermal: C_th = V_cell × thickness-weighted ρ c_p of the layers (PyBaMM's lumped
    // model), h A with the cooling area
    let layers = [
        (
            "Negative current collector",
            "Negative current collector thickness [m]",
        ),
        ("Negative electrode", "Negative electrode thickness [m]"),
        ("Separator", "Separator thickness [m]"),
        ("Positive electrode", "Positive electrode thickness [m]"),
        (
            "Positive current collector",
            "Positive current collector thickness [m]",
        ),
    ];
    let mut rho_cp_l = 0.0;
    let mut l_tot = 0.0;
    for (layer, thick) in layers {
        let l = s.positive(thick)?;
        rho_cp_l += l
            * s.positive(&format!("{layer} density [kg.m-3]"))?
            * s.positive(&format!("{layer} specific heat capacity [J.kg-1.K-1]"))?;
        l_tot += l;
    }
    let c_th = s.positive("Cell volume [m3]")? * rho_cp_l / l_tot;
    let ha = s.positive("Total heat transfer coefficient [W.m-2.K-1]")?
        * s.positive("Cell cooling surface area [m2]")?;
    let r_out = 1.0 / ha;
    let mut cell = CellParameters {
        name: name.clone(),
        source: format!("PyBaMM parameter set {name} (JSON export, {})", v.get("pybamm_version").and_then(|x| x.as_str()).unwrap_or("?")),
        constants: Constants { faraday_c_per_mol: f, gas_constant_j_per_mol_k: r },
        electrode_area_m2: area,
        charge_transfer_coefficient: s.num_or("Negative electrode charge transfer coefficient", 0.5)?,
        negative,
        separator: Separator { thickness_m: s.num("Separator thickness [m]")?, porosity: s.num("Separator porosity")? },
        positive,
        electrolyte: Electrolyte {
            initial_concentration_mol_per_m3: s.num("Initial concentration in electrolyte [mol.m-3]")?,
            transference_number: s.num("Cation transference number")?,
            bruggeman: brug[0],
            bruggeman_by_region: by_region,
            diffusivity: electrolyte_property(&s, "Electrolyte diffusivity [m2.s-1]", r)?,
            conductivity: electrolyte_property(&s, "Electrolyte conductivity [S.m-1]", r)?,
            thermodynamic_factor: thermodynamic_factor(&s, r)?,
        },
        capacity: Capacity { capacity_ah: 1.0, nominal_capacity_ah: s.num("Nominal cell capacity [A.h]")? },
        thermal: Thermal {
            // the lumped model as two nodes: negligible core–surface resistance and can
            r_in_k_per_w: 1e-3,
            core_heat_capacity_j_per_k: c_th * (1.0 - 1e-3),
            surface_heat_capacity_j_per_k: c_th * 1e-3,
            whole_cell_heat_capacity_j_per_k: c_th,
            r_out_min_k_per_w: r_out,
            r_out_max_k_per_w: r_out,
            note: format!("PyBaMM lumped thermal model: C_th = {c_th:.3} J/K, h A = {ha:.5} W/K (R_out = {r_out:.3} K/W), as two nodes with R_in = 1e-3 K/W"),
        },
        ageing: Ageing { capacity_fraction: 1.0, film_resistance_multiplier: 1.0 },
        limits: Limits { max_voltage_v: s.num("Upper voltage cut-off [V]")?, min_voltage_v: s.num("Lower voltage cut-off [V]")? },
        voltage_form: VoltageForm::Pybamm,
        side_reactions: side_reactions(&s, &name)?,
        contact_resistance_ohm: 0.0,
        hysteresis: None,
    };
    let pa = s.num_or("Positive electrode charge transfer coefficient", 0.5)?;
    if (pa - cell.charge_transfer_coefficient).abs() > 1e-12 {
        return Err(format!("PyBaMM parameter \"Positive electrode charge transfer coefficient\": value {pa} (mapped: equal to the negative's)"));
    }
    // no capacity scaling: the capacity is the one the geometry and window give (Q_esoh)
    cell.capacity.capacity_ah = cell.geometric_capacity_ah();
    Ok(cell)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A function the exporter could not evaluate (all values null, as Ecker2015's D_e was
    /// before the exporter processed nested parameters) is an error naming it, not a panic.
    #[test]
    fn unusable_tables_are_named_errors() {
        let v: Value = serde_json::json!({
            "D": {"type": "function", "tables": [
                {"vary": "c_e", "fixed": {"T": 298.15}, "x": [0.0, 1.0, 2.0], "y": [null, null, null]}
            ]},
            "E": {"type": "function", "tables": [
                {"vary": "c_e", "fixed": {}, "x": [0.0, 2.0, 1.0], "y": [1.0, 2.0, 3.0]}
            ]},
            "F": {"type": "function", "tables": [
                {"vary": "c_e", "fixed": {}, "x": [0.0, 1.0, 2.0], "y": [1.0, null, 3.0]}
            ]}
        });
        let s = Set {
            p: v.as_object().unwrap(),
        };
        let e = s.tables("D").err().unwrap();
        assert!(e.contains("\"D\"") && e.contains("0 finite points"), "{e}");
        assert!(s.tables("E").err().unwrap().contains("increasing"));
        // a single unevaluable point is dropped
        assert_eq!(s.tables("F").unwrap()[0].x, vec![0.0, 2.0]);
    }

    /// Tables whose lengths differ or whose x runs backwards, and strings where numbers
    /// belong, are refused saying exactly that.
    #[test]
    fn malformed_tables_and_values_are_named() {
        let x: Vec<f64> = (0..101).map(|k| k as f64 / 100.0).collect();
        let rev: Vec<f64> = x.iter().rev().copied().collect();
        let v: Value = serde_json::json!({
            "Short": {"type": "function", "tables": [
                {"vary": "sto", "fixed": {}, "x": x, "y": [1.0, 2.0, 3.0]}
            ]},
            "Reversed": {"type": "function", "tables": [
                {"vary": "sto", "fixed": {}, "x": rev, "y": x}
            ]},
            "Name": "abc",
            "Density": -3.0,
            "Rate": {"type": "function", "tables": [
                {"vary": "sto", "fixed": {"T": 298.15, "c_e": 1200.0}, "x": x, "y": x}
            ]}
        });
        let s = Set {
            p: v.as_object().unwrap(),
        };
        let e = s.tables("Short").err().unwrap();
        assert!(e.contains("101 x values and 3 y values"), "{e}");
        let e = s.tables("Reversed").err().unwrap();
        assert!(e.contains("reversed"), "{e}");
        let e = s.num("Name").err().unwrap();
        assert!(
            e.contains("the string \"abc\"") && !e.contains("function"),
            "{e}"
        );
        let e = s.positive("Density").err().unwrap();
        assert!(e.contains("\"Density\"") && e.contains("-3"), "{e}");
        assert_eq!(s.tables("Rate").unwrap()[0].fixed_ce, Some(1200.0));
    }

    /// The exchange-current rate constant is recovered at the c_e its tables were taken at
    /// (their `fixed` values), not at an assumed 1000 mol/m³.
    #[test]
    fn rate_constant_uses_the_tables_fixed_concentration() {
        let (k0, cmax, ce) = (2e-11, 30_000.0f64, 1200.0f64);
        let sto: Vec<f64> = (0..=100).map(|k| k as f64 / 100.0).collect();
        let ce_x: Vec<f64> = (0..=100).map(|k| k as f64 * 40.0).collect();
        let i0 = |x: f64, c: f64| k0 * (c * x * cmax * (cmax - x * cmax)).sqrt();
        let mut tables = vec![];
        for t in [273.15, 298.15, 318.15] {
            tables.push(
                serde_json::json!({"vary": "sto", "fixed": {"T": t, "c_e": ce},
                "x": sto, "y": sto.iter().map(|&x| i0(x, ce)).collect::<Vec<_>>()}),
            );
            tables.push(
                serde_json::json!({"vary": "c_e", "fixed": {"T": t, "sto": 0.3},
                "x": ce_x, "y": ce_x.iter().map(|&c| i0(0.3, c)).collect::<Vec<_>>()}),
            );
        }
        let v = serde_json::json!({"i0": {"type": "function", "tables": tables}});
        let s = Set {
            p: v.as_object().unwrap(),
        };
        let k = rate_constant(&s, "i0", cmax, 8.314).unwrap();
        let StoichFunction::Polynomial { coefficients, .. } = &k.base else {
            panic!("{k:?}")
        };
        assert!(
            ((coefficients[0] - k0) / k0).abs() < 1e-9,
            "{coefficients:?}"
        );
    }

    /// A refusal of a mapped field names the PyBaMM key it comes from.
    #[test]
    fn refusals_name_the_pybamm_key() {
        let k = pybamm_key_of("negative.max_concentration_mol_per_m3: value 1e-300 (allowed: …)");
        assert_eq!(
            k.as_deref(),
            Some("Maximum concentration in negative electrode [mol.m-3]")
        );
        let k = pybamm_key_of("positive.ocp: value 1e308 V at θ = 0.5 (allowed: …)");
        assert_eq!(k.as_deref(), Some("Positive electrode OCP [V]"));
        assert!(pybamm_key_of("nonsense").is_none());
    }
}
