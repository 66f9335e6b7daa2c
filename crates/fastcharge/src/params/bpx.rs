//! BPX, the Battery Parameter eXchange format (Faraday Institution; schema v1.1, read by
//! PyBaMM's `ParameterValues.create_from_bpx` and checked by the `bpx` package), read into and
//! written from fastcharge's parameters.
//!
//! Conventions the standard fixes and how they map (BPX docs, "Notes"; PyBaMM `bpx.py`):
//! - Butler–Volmer j = 2 j₀ sinh(F η / 2RT) with j₀ = F K √((c_e/c_e0)(c_s/c_max)(1 − c_s/c_max)),
//!   K the "Reaction rate constant [mol.m-2.s-1]": our i₀ = k √(c_e c_s (c_max − c_s)) with
//!   k = K F / (c_max √c_e0) and α = 0.5 (the symmetric 2 sinh).
//! - Transport efficiency τ = ε^b (Bruggeman): b = ln τ / ln ε per region.
//! - Active-material fraction ε_s = a R / 3 from the surface area per unit volume a.
//! - Electrode conductivities are already effective (no Bruggeman on the solid).
//! - Area = "Electrode area" × "Number of electrode pairs connected in parallel".
//! - Functions: a number, a formula in x (see [`super::expression`]) or a table {x, y}; of
//!   the stoichiometry for particle properties, of c_e in mol/m³ for the electrolyte, each
//!   with an Arrhenius factor exp(E/R (1/T_ref − 1/T)) about the cell's reference temperature.
//! - Thermal: a lumped cell, C = ρ c_p V, cooled through h × the external area (h from
//!   `State` → `Thermal environment`; 10 W/(m² K), natural convection, when absent). The
//!   two-node model gets a negligible inner resistance, as for PyBaMM sets.
//!
//! What the model reads differently: a particle diffusivity that is a function of the
//! stoichiometry is evaluated at the bulk stoichiometry θ̄ (the SPMe's polynomial profile),
//! not locally in the particle. What is refused, by name: blended electrodes, OCP hysteresis,
//! a degraded `State`, an SPM file (no electrolyte) and fields outside the schema.
//!
//! On export, what BPX has no field for but the model needs (the two-node thermal model, film
//! resistances, a rate constant that varies with θ̄, α ≠ 0.5, the TUM voltage form, the
//! thermodynamic factor, the constants) goes into `User-defined` under names starting with
//! `fastcharge: `, so that a set read back gives the same outputs; other readers ignore them,
//! and the description says what they miss.

use super::expression::{number, Expression};
use super::*;
use serde_json::{json, Map, Value};

/// CODATA 2018 (PyBaMM's `constants`): what a BPX reader uses when the file does not say.
const FARADAY: f64 = 96485.33212;
const GAS: f64 = 8.314462618;
/// h when `Thermal environment` gives none: natural convection in still air, W/(m² K) (the
/// 5–25 W/(m² K) of free convection in air; PyBaMM's sets use 10, as Chen2020).
const DEFAULT_H: f64 = 10.0;
const DEFAULT_T_REF: f64 = 298.15;
/// The density written for the lumped cell of an exported set, kg/m³ (an 18650's 47 g in
/// 16.5 cm³ is 2850; only ρ c_p V matters to a lumped model).
const LUMPED_DENSITY: f64 = 2500.0;
/// The path of the file's top level in messages.
const TOP: &str = "file";
/// Our keys in `User-defined`.
const OURS: &str = "fastcharge: ";
/// The BPX version written (the schema with the `State` section).
pub const BPX_VERSION: &str = "1.1.0";

/// Parses the JSON text of a BPX file into a validated parameter set.
pub fn from_bpx_json(text: &str, origin: &str) -> Result<CellParameters, ParameterError> {
    let v: Value = serde_json::from_str(text).map_err(|e| ParameterError::Parse {
        path: origin.into(),
        message: e.to_string(),
    })?;
    let p =
        read(&v, origin).map_err(|m| ParameterError::Bpx(format!("{m} (BPX file {origin})")))?;
    p.validate().map_err(|e| match e {
        ParameterError::Invalid(m) => ParameterError::Bpx(match bpx_key_of(&m) {
            Some(k) => format!("BPX {k} (mapped to {m}) in {origin}"),
            None => format!("{m} (mapped from the BPX file {origin})"),
        }),
        e => e,
    })?;
    Ok(p)
}

/// The BPX field a mapped field comes from, for a refusal of the mapped set (the user edits
/// the file's field, not ours). `message` starts with our field.
fn bpx_key_of(message: &str) -> Option<String> {
    let field = message.split([':', ' ']).next()?;
    let (side, rest) = match field.split_once('.') {
        Some(("negative", r)) => ("Negative electrode", r),
        Some(("positive", r)) => ("Positive electrode", r),
        _ => ("", field),
    };
    let cell = |k: &str| format!("Parameterisation.Cell.{k:?}");
    let key = match (side, rest) {
        ("", "electrode_area_m2") => cell("Electrode area [m2]"),
        ("", f) if f.starts_with("separator.") => {
            "Parameterisation.Separator (\"Thickness [m]\", \"Porosity\")".into()
        }
        ("", "electrolyte.transference_number") => {
            "Parameterisation.Electrolyte.\"Cation transference number\"".into()
        }
        ("", f) if f.starts_with("electrolyte.bruggeman") => {
            "\"Transport efficiency\" and \"Porosity\" of the electrodes and separator (b = ln τ / ln ε)".into()
        }
        ("", f) if f.starts_with("electrolyte.diffusivity") => {
            "Parameterisation.Electrolyte.\"Diffusivity [m2.s-1]\"".into()
        }
        ("", f) if f.starts_with("electrolyte.conductivity") => {
            "Parameterisation.Electrolyte.\"Conductivity [S.m-1]\"".into()
        }
        ("", f) if f.starts_with("electrolyte.thermodynamic_factor") => {
            format!("Parameterisation.User-defined.\"{OURS}Thermodynamic factor\"")
        }
        ("", "capacity.nominal_capacity_ah") => cell("Nominal cell capacity [A.h]"),
        ("", f) if f.starts_with("capacity.") => {
            "the electrodes' geometry and stoichiometry window (the capacity they give)".into()
        }
        ("", f) if f.starts_with("thermal.") => {
            "Parameterisation.Cell (\"Density [kg.m-3]\", \"Specific heat capacity [J.K-1.kg-1]\", \"Volume [m3]\", \"External surface area [m2]\") and State.\"Thermal environment\"".into()
        }
        ("", "limits.max_voltage_v") => cell("Upper voltage cut-off [V]"),
        ("", "limits.min_voltage_v") => cell("Lower voltage cut-off [V]"),
        ("", _) => return None,
        (_, f) => {
            let k = match f {
                "thickness_m" => "Thickness [m]",
                "particle_radius_m" => "Particle radius [m]",
                "active_volume_fraction" => "Surface area per unit volume [m-1]",
                "porosity" => "Porosity",
                "max_concentration_mol_per_m3" => "Maximum concentration [mol.m-3]",
                "conductivity_s_per_m" => "Conductivity [S.m-1]",
                f if f.starts_with("stoichiometry_at_soc") => "Minimum stoichiometry",
                f if f.starts_with("ocp") => "OCP [V]",
                f if f.starts_with("entropic_change") => "Entropic change coefficient [V.K-1]",
                f if f.starts_with("diffusivity") => "Diffusivity [m2.s-1]",
                f if f.starts_with("rate_constant") => "Reaction rate constant [mol.m-2.s-1]",
                _ => return None,
            };
            format!("Parameterisation.{side}.{k:?}")
        }
    };
    Some(key)
}

/// Loads a BPX file.
pub fn load_bpx(path: &Path) -> Result<CellParameters, ParameterError> {
    from_bpx_json(&read_param_file(path)?, &path.display().to_string())
}

/// A JSON object of the file with its path, for messages ("Parameterisation.Cell").
struct Section<'a> {
    path: String,
    obj: &'a Map<String, Value>,
}

/// A BPX "FloatFunctionTable".
enum Fft {
    Number(f64),
    Formula(Expression),
    Table(Vec<f64>, Vec<f64>),
}

impl<'a> Section<'a> {
    fn child(&self, key: &str) -> Result<Option<Section<'a>>, String> {
        match self.obj.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::Object(o)) => Ok(Some(Section {
                // the top level's sections are named alone ("Parameterisation.Cell")
                path: if self.path == TOP {
                    key.to_string()
                } else {
                    format!("{}.{key}", self.path)
                },
                obj: o,
            })),
            Some(v) => Err(format!(
                "BPX {}.{key:?}: expected an object, found {}",
                self.path,
                kind(v)
            )),
        }
    }

    fn required(&self, key: &str) -> Result<Section<'a>, String> {
        self.child(key)?
            .ok_or_else(|| format!("BPX {}: the section {key:?} is missing", self.path))
    }

    /// Every key must be one the schema has here; `refused` ones are named with the reason.
    fn keys(&self, allowed: &[&str], refused: &[(&str, &str)]) -> Result<(), String> {
        for k in self.obj.keys() {
            if let Some((_, why)) = refused.iter().find(|(r, _)| r == k) {
                return Err(format!("BPX {}.{k:?}: {why}", self.path));
            }
            if !allowed.contains(&k.as_str()) {
                return Err(format!(
                    "BPX {}.{k:?}: not a field of this section (allowed: {})",
                    self.path,
                    allowed
                        .iter()
                        .map(|a| format!("{a:?}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
        }
        Ok(())
    }

    fn num_opt(&self, key: &str) -> Result<Option<f64>, String> {
        match self.obj.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(v) => match v.as_f64() {
                Some(x) if x.is_finite() => Ok(Some(x)),
                _ => Err(format!(
                    "BPX {}.{key:?}: expected a number, found {}",
                    self.path,
                    kind(v)
                )),
            },
        }
    }

    fn num(&self, key: &str) -> Result<f64, String> {
        self.num_opt(key)?
            .ok_or_else(|| format!("BPX {}.{key:?}: missing", self.path))
    }

    fn positive(&self, key: &str) -> Result<f64, String> {
        let v = self.num(key)?;
        if v > 0.0 {
            Ok(v)
        } else {
            Err(format!(
                "BPX {}.{key:?}: value {v} (allowed: > 0)",
                self.path
            ))
        }
    }

    fn fft_opt(&self, key: &str) -> Result<Option<Fft>, String> {
        let at = || format!("BPX {}.{key:?}", self.path);
        match self.obj.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::String(s)) => Expression::parse(s)
                .map(|e| Some(Fft::Formula(e)))
                .map_err(|m| format!("{}: {m}", at())),
            Some(Value::Object(o)) => {
                let list = |k: &str| -> Result<Vec<f64>, String> {
                    let a = o.get(k).and_then(|v| v.as_array()).ok_or_else(|| {
                        format!("{}: a table needs the lists \"x\" and \"y\"", at())
                    })?;
                    a.iter()
                        .enumerate()
                        .map(|(i, v)| {
                            v.as_f64().filter(|x| x.is_finite()).ok_or_else(|| {
                                format!(
                                    "{}: {k}[{i}] is {} (allowed: a finite number)",
                                    at(),
                                    kind(v)
                                )
                            })
                        })
                        .collect()
                };
                if let Some(k) = o.keys().find(|k| *k != "x" && *k != "y") {
                    return Err(format!(
                        "{}: a table has only \"x\" and \"y\", not {k:?}",
                        at()
                    ));
                }
                let (x, y) = (list("x")?, list("y")?);
                if x.len() != y.len() || x.len() < 2 {
                    return Err(format!(
                        "{}: a table with {} x and {} y values (allowed: as many y as x, at least 2)",
                        at(),
                        x.len(),
                        y.len()
                    ));
                }
                // sorted by x, as PyBaMM's reader does
                let mut idx: Vec<usize> = (0..x.len()).collect();
                idx.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
                let xs: Vec<f64> = idx.iter().map(|&i| x[i]).collect();
                let ys: Vec<f64> = idx.iter().map(|&i| y[i]).collect();
                if xs.windows(2).any(|w| w[1] <= w[0]) {
                    return Err(format!("{}: the table repeats an x value", at()));
                }
                Ok(Some(Fft::Table(xs, ys)))
            }
            Some(v) => match v.as_f64() {
                Some(x) if x.is_finite() => Ok(Some(Fft::Number(x))),
                _ => Err(format!(
                    "{}: expected a number, a formula or a table, found {}",
                    at(),
                    kind(v)
                )),
            },
        }
    }

    fn fft(&self, key: &str) -> Result<Fft, String> {
        self.fft_opt(key)?
            .ok_or_else(|| format!("BPX {}.{key:?}: missing", self.path))
    }
}

use super::json_kind as kind;

impl Fft {
    fn stoich(self) -> StoichFunction {
        match self {
            Fft::Number(v) => StoichFunction::Polynomial {
                variable: StoichVariable::Stoichiometry,
                coefficients: vec![v],
            },
            Fft::Formula(expression) => StoichFunction::Expression { expression },
            // linear, as PyBaMM reads a BPX table
            Fft::Table(x, y) => StoichFunction::Table {
                variable: StoichVariable::Stoichiometry,
                x,
                y,
                interpolation: Interpolation::Linear,
                lookup: Default::default(),
            },
        }
    }

    fn concentration(self) -> ConcentrationFunction {
        match self {
            Fft::Number(v) => ConcentrationFunction::Polynomial {
                coefficients: vec![v],
            },
            Fft::Formula(expression) => ConcentrationFunction::Expression { expression },
            Fft::Table(x, y) => ConcentrationFunction::Table {
                x_mol_per_m3: x,
                y,
                interpolation: Interpolation::Linear,
                lookup: Default::default(),
            },
        }
    }
}

const CELL_KEYS: &[&str] = &[
    "Electrode area [m2]",
    "External surface area [m2]",
    "Volume [m3]",
    "Number of electrode pairs connected in parallel to make a cell",
    "Lower voltage cut-off [V]",
    "Upper voltage cut-off [V]",
    "Nominal cell capacity [A.h]",
    "Reference temperature [K]",
    "Density [kg.m-3]",
    "Specific heat capacity [J.K-1.kg-1]",
];
/// v0.x fields of the cell that v1 moved to `State` or dropped (read from old files).
const CELL_KEYS_V0: &[&str] = &[
    "Ambient temperature [K]",
    "Initial temperature [K]",
    "Thermal conductivity [W.m-1.K-1]",
];
const ELECTROLYTE_KEYS: &[&str] = &[
    "Cation transference number",
    "Diffusivity [m2.s-1]",
    "Diffusivity activation energy [J.mol-1]",
    "Conductivity [S.m-1]",
    "Conductivity activation energy [J.mol-1]",
];
const ELECTRODE_KEYS: &[&str] = &[
    "Thickness [m]",
    "Porosity",
    "Transport efficiency",
    "Conductivity [S.m-1]",
    "Minimum stoichiometry",
    "Maximum stoichiometry",
    "Maximum concentration [mol.m-3]",
    "Particle radius [m]",
    "Surface area per unit volume [m-1]",
    "Diffusivity [m2.s-1]",
    "Diffusivity activation energy [J.mol-1]",
    "OCP [V]",
    "Entropic change coefficient [V.K-1]",
    "Reaction rate constant [mol.m-2.s-1]",
    "Reaction rate constant activation energy [J.mol-1]",
];
const HYSTERESIS: &str = "an electrode's two OCP branches are not modelled (one OCP per electrode; the cell-level hysteresis of fastcharge's `hysteresis` is a User-defined entry)";
const ELECTRODE_REFUSED: &[(&str, &str)] = &[
    (
        "Particle",
        "blended electrodes (several active materials) are not modelled",
    ),
    ("OCP (lithiation) [V]", HYSTERESIS),
    ("OCP (delithiation) [V]", HYSTERESIS),
    ("OCP hysteresis decay constant", HYSTERESIS),
];

/// Our `User-defined` entries.
struct Extras<'a> {
    obj: Option<&'a Map<String, Value>>,
}

impl Extras<'_> {
    fn num(&self, name: &str) -> Result<Option<f64>, String> {
        let key = format!("{OURS}{name}");
        match self.obj.and_then(|o| o.get(&key)) {
            None => Ok(None),
            Some(v) => v
                .as_f64()
                .filter(|x| x.is_finite())
                .map(Some)
                .ok_or_else(|| {
                    format!(
                        "BPX Parameterisation.User-defined.{key:?}: expected a number, found {}",
                        kind(v)
                    )
                }),
        }
    }

    fn fft(&self, name: &str) -> Result<Option<Fft>, String> {
        match self.obj {
            None => Ok(None),
            Some(o) => Section {
                path: "Parameterisation.User-defined".into(),
                obj: o,
            }
            .fft_opt(&format!("{OURS}{name}")),
        }
    }

    fn flag(&self, name: &str) -> Result<bool, String> {
        Ok(self.num(name)?.is_some_and(|v| v != 0.0))
    }
}

fn major_version(header: &Section) -> Result<u32, String> {
    let v = header
        .obj
        .get("BPX")
        .ok_or_else(|| "BPX Header.\"BPX\": missing (the format version)".to_string())?;
    let text = match v {
        Value::String(s) => s.clone(),
        Value::Number(n) => n.to_string(),
        v => {
            return Err(format!(
                "BPX Header.\"BPX\": expected a version such as \"1.1.0\", found {}",
                kind(v)
            ))
        }
    };
    let major: u32 = text
        .trim()
        .split('.')
        .next()
        .and_then(|m| m.parse().ok())
        .ok_or_else(|| {
            format!("BPX Header.\"BPX\": value {text:?} (allowed: a version such as \"1.1.0\")")
        })?;
    if major > 1 {
        return Err(format!(
            "BPX Header.\"BPX\": version {text:?} (allowed: 0.x and 1.x, the versions this reader knows)"
        ));
    }
    Ok(major)
}

fn read(v: &Value, origin: &str) -> Result<CellParameters, String> {
    let top = Section {
        path: TOP.into(),
        obj: v
            .as_object()
            .ok_or("not a BPX file: the top level is not an object")?,
    };
    if top.obj.get("Header").is_none() && top.obj.get("parameters").is_some() {
        return Err(
            "not a BPX file: this looks like a PyBaMM export (give it as pybamm:FILE)".into(),
        );
    }
    top.keys(&["Header", "Parameterisation", "State", "Validation"], &[])?;
    let header = top.required("Header")?;
    header.keys(&["BPX", "Title", "Description", "References", "Model"], &[])?;
    let major = major_version(&header)?;
    let model = header
        .obj
        .get("Model")
        .and_then(|m| m.as_str())
        .unwrap_or("");
    if !["SPMe", "DFN", "SPM", "Partial"].contains(&model) {
        return Err(format!(
            "BPX Header.\"Model\": value {:?} (allowed: \"SPM\", \"SPMe\", \"DFN\", \"Partial\")",
            header
                .obj
                .get("Model")
                .map(kind)
                .unwrap_or("missing".into())
        ));
    }
    let par = top.required("Parameterisation")?;
    par.keys(
        &[
            "Cell",
            "Electrolyte",
            "Negative electrode",
            "Positive electrode",
            "Separator",
            "User-defined",
        ],
        &[],
    )?;
    for s in ["Electrolyte", "Separator"] {
        if par.obj.get(s).is_none() {
            return Err(format!(
                "BPX Parameterisation: the section {s:?} is missing (Model {model:?}; fastcharge's SPMe needs the electrolyte and separator of an SPMe or DFN parameterisation)"
            ));
        }
    }
    let extras = Extras {
        obj: match par.obj.get("User-defined") {
            None | Some(Value::Null) => None,
            Some(Value::Object(u)) => Some(u),
            Some(v) => {
                return Err(format!(
                    "BPX Parameterisation.\"User-defined\": expected an object, found {}",
                    kind(v)
                ))
            }
        },
    };
    let mut notes = vec![];
    if let Some(u) = extras.obj {
        let foreign: Vec<&String> = u
            .keys()
            .filter(|k| !k.starts_with(OURS) && *k != "description")
            .collect();
        // ours without the prefix: say what it needs
        if let Some(k) = foreign
            .iter()
            .find(|k| HYSTERESIS_KEYS.contains(&k.as_str()))
        {
            return Err(format!(
                "BPX Parameterisation.User-defined.{k:?}: fastcharge's hysteresis entries are named with the prefix {OURS:?}: {}",
                hysteresis_names()
            ));
        }
        // one of ours that names a hysteresis but is none of its four: refused, not left out
        // (a misspelt field would fall back to its default and change the cell without a word)
        if let Some(k) = u.keys().find(|k| {
            k.strip_prefix(OURS).is_some_and(|n| {
                n.to_lowercase().contains("hysteresis") && !HYSTERESIS_KEYS.contains(&n)
            })
        }) {
            return Err(format!(
                "BPX Parameterisation.User-defined.{k:?}: not a hysteresis entry (allowed: {})",
                hysteresis_names()
            ));
        }
        // a file that keeps its OCP branches here (BPX's user-defined hysteresis example)
        // means a cell the model would get wrong
        if let Some(k) = foreign.iter().find(|k| {
            let l = k.to_lowercase();
            l.contains("hysteresis") || l.contains("lithiation ocp") || l.contains("ocp (")
        }) {
            return Err(format!(
                "BPX Parameterisation.User-defined.{k:?}: {HYSTERESIS}"
            ));
        }
        if !foreign.is_empty() {
            notes.push(format!("User-defined entries not used: {foreign:?}"));
        }
    }
    let cell = par.required("Cell")?;
    let mut allowed: Vec<&str> = CELL_KEYS.to_vec();
    if major == 0 {
        allowed.extend(CELL_KEYS_V0);
    }
    cell.keys(&allowed, &[])?;
    let state = top.child("State")?;
    let (initial, environment) = read_state(state.as_ref())?;
    let electrolyte_s = par.required("Electrolyte")?;
    let mut allowed = ELECTROLYTE_KEYS.to_vec();
    if major == 0 {
        allowed.push("Initial concentration [mol.m-3]");
    }
    electrolyte_s.keys(&allowed, &[])?;
    let ce0 = match initial
        .as_ref()
        .map(|i| i.num_opt("Initial electrolyte concentration [mol.m-3]"))
    {
        Some(Err(e)) => return Err(e),
        Some(Ok(Some(c))) => c,
        _ => match electrolyte_s.num_opt("Initial concentration [mol.m-3]")? {
            Some(c) => c,
            None => {
                notes.push(
                    "initial electrolyte concentration 1000 mol/m³ (the file gives none)".into(),
                );
                1000.0
            }
        },
    };
    if !(ce0 > 0.0) {
        return Err(format!(
            "BPX State.\"Initial conditions\".\"Initial electrolyte concentration [mol.m-3]\": value {ce0} (allowed: > 0)"
        ));
    }
    let f = extras.num("Faraday constant [C.mol-1]")?.unwrap_or(FARADAY);
    let r = extras.num("Gas constant [J.mol-1.K-1]")?.unwrap_or(GAS);
    let t_ref = match cell.num_opt("Reference temperature [K]")? {
        Some(t) => t,
        None => {
            notes.push(format!(
                "reference temperature {DEFAULT_T_REF} K (the file gives none)"
            ));
            DEFAULT_T_REF
        }
    };
    if !(150.0..=500.0).contains(&t_ref) {
        return Err(format!(
            "BPX Parameterisation.Cell.\"Reference temperature [K]\": value {t_ref} (allowed: [150, 500] K)"
        ));
    }
    let (v_lo, v_hi) = (
        cell.num("Lower voltage cut-off [V]")?,
        cell.num("Upper voltage cut-off [V]")?,
    );
    if !(v_lo < v_hi) {
        return Err(format!(
            "BPX Parameterisation.Cell: \"Lower voltage cut-off [V]\" {v_lo} and \"Upper voltage cut-off [V]\" {v_hi} (allowed: lower < upper)"
        ));
    }
    let ctx = Ctx { f, t_ref, ce0 };
    let negative = read_electrode(
        &par.required("Negative electrode")?,
        "Negative",
        &ctx,
        &extras,
    )?;
    let positive = read_electrode(
        &par.required("Positive electrode")?,
        "Positive",
        &ctx,
        &extras,
    )?;
    let sep_s = par.required("Separator")?;
    sep_s.keys(&["Thickness [m]", "Porosity", "Transport efficiency"], &[])?;
    let separator = Separator {
        thickness_m: sep_s.positive("Thickness [m]")?,
        porosity: sep_s.positive("Porosity")?,
    };
    let brug = [
        bruggeman(&par.required("Negative electrode")?)?,
        bruggeman(&sep_s)?,
        bruggeman(&par.required("Positive electrode")?)?,
    ];
    let by_region = brug
        .iter()
        .any(|b| (b - brug[0]).abs() > 1e-12)
        .then_some(brug);
    let property = |key: &str, ea: &str| -> Result<ElectrolyteProperty, String> {
        Ok(ElectrolyteProperty {
            function: electrolyte_s.fft(key)?.concentration(),
            activation_energy_j_per_mol: electrolyte_s.num_opt(ea)?.unwrap_or(0.0),
            reference_temperature_k: t_ref,
            temperature_tables: None,
            multiplier: 1.0,
        })
    };
    let electrolyte = Electrolyte {
        initial_concentration_mol_per_m3: ce0,
        transference_number: electrolyte_s.num("Cation transference number")?,
        bruggeman: brug[0],
        bruggeman_by_region: by_region,
        diffusivity: property(
            "Diffusivity [m2.s-1]",
            "Diffusivity activation energy [J.mol-1]",
        )?,
        conductivity: property(
            "Conductivity [S.m-1]",
            "Conductivity activation energy [J.mol-1]",
        )?,
        thermodynamic_factor: extras
            .fft("Thermodynamic factor")?
            .map(Fft::concentration)
            .unwrap_or(ConcentrationFunction::Polynomial {
                coefficients: vec![1.0],
            }),
    };
    let pairs = match cell.num_opt("Number of electrode pairs connected in parallel to make a cell")? {
        Some(n) if n >= 1.0 && n.fract() == 0.0 => n,
        Some(n) => {
            return Err(format!(
                "BPX Parameterisation.Cell.\"Number of electrode pairs connected in parallel to make a cell\": value {n} (allowed: a whole number ≥ 1)"
            ))
        }
        None => {
            return Err("BPX Parameterisation.Cell.\"Number of electrode pairs connected in parallel to make a cell\": missing".into())
        }
    };
    let thermal = read_thermal(&cell, environment.as_ref(), &extras)?;
    let name = header
        .obj
        .get("Title")
        .and_then(|t| t.as_str())
        .map(str::to_string)
        .unwrap_or_else(|| {
            Path::new(origin)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "bpx".into())
        });
    let description = header
        .obj
        .get("Description")
        .and_then(|t| t.as_str())
        .unwrap_or("");
    let version = match header.obj.get("BPX") {
        Some(Value::String(v)) => v.clone(),
        Some(v) => v.to_string(),
        None => String::new(),
    };
    // the file's own description first (what a re-export writes back), then where it came
    // from, by file name only (a path of this machine does not belong in a shared file)
    let file = Path::new(origin)
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut source = if description.is_empty() {
        format!("from the BPX file {file} (BPX {version}, model {model})")
    } else {
        format!("{description} [from the BPX file {file}, BPX {version}, model {model}]")
    };
    if !notes.is_empty() {
        source.push_str(&format!(" [read with {}]", notes.join("; ")));
    }
    let mut p = CellParameters {
        name,
        source,
        constants: Constants {
            faraday_c_per_mol: f,
            gas_constant_j_per_mol_k: r,
        },
        electrode_area_m2: {
            let a = cell.positive("Electrode area [m2]")? * pairs;
            if !(a <= 100.0) {
                return Err(format!(
                    "BPX Parameterisation.Cell: \"Electrode area [m2]\" × electrode pairs = {} m² (allowed: ≤ 100 m²)",
                    crate::error::num(a)
                ));
            }
            a
        },
        charge_transfer_coefficient: extras.num("Charge transfer coefficient")?.unwrap_or(0.5),
        negative,
        separator,
        positive,
        electrolyte,
        capacity: Capacity {
            capacity_ah: 1.0,
            nominal_capacity_ah: cell.positive("Nominal cell capacity [A.h]")?,
        },
        thermal,
        ageing: Ageing {
            capacity_fraction: 1.0,
            film_resistance_multiplier: 1.0,
        },
        limits: Limits {
            max_voltage_v: cell.num("Upper voltage cut-off [V]")?,
            min_voltage_v: cell.num("Lower voltage cut-off [V]")?,
        },
        voltage_form: if extras.flag("TUM voltage form")? {
            VoltageForm::Tum
        } else {
            VoltageForm::Pybamm
        },
        side_reactions: SideReactions::default(),
        contact_resistance_ohm: extras.num("Contact resistance [Ohm]")?.unwrap_or(0.0),
        hysteresis: hysteresis_of(&extras)?,
    };
    // the capacity is what the geometry and the stoichiometry window give (no scaling)
    p.capacity.capacity_ah = p.geometric_capacity_ah();
    if let Some(c) = extras
        .obj
        .and_then(|u| u.get(&format!("{OURS}cubic spline tables")))
    {
        let Some(c) = c.as_object() else {
            return Err(format!(
                "BPX Parameterisation.User-defined.\"{OURS}cubic spline tables\": expected an object of table names, found {}",
                kind(c)
            ));
        };
        for path in c.keys() {
            make_cubic(&mut p, path)?;
        }
    }
    Ok(p)
}

/// Marks the table at a BPX path (as our export names it) as read by a cubic spline.
fn make_cubic(p: &mut CellParameters, path: &str) -> Result<(), String> {
    let at = || format!("BPX Parameterisation.User-defined.\"{OURS}cubic spline tables\".{path:?}");
    let not_table = || format!("{}: not a table", at());
    let stoich = |f: &mut StoichFunction| match f {
        StoichFunction::Table { interpolation, .. } => {
            *interpolation = Interpolation::Cubic;
            Ok(())
        }
        _ => Err(not_table()),
    };
    let conc = |f: &mut ConcentrationFunction| match f {
        ConcentrationFunction::Table { interpolation, .. } => {
            *interpolation = Interpolation::Cubic;
            Ok(())
        }
        _ => Err(not_table()),
    };
    let tdf = format!("User-defined.{OURS}Thermodynamic factor");
    if path == "Electrolyte.Diffusivity [m2.s-1]" {
        return conc(&mut p.electrolyte.diffusivity.function);
    }
    if path == "Electrolyte.Conductivity [S.m-1]" {
        return conc(&mut p.electrolyte.conductivity.function);
    }
    if path == tdf {
        return conc(&mut p.electrolyte.thermodynamic_factor);
    }
    for (side, e) in [("Negative", &mut p.negative), ("Positive", &mut p.positive)] {
        let rate = format!(
            "User-defined.{OURS}{side} electrode rate constant of the bulk stoichiometry [A.m-2.(m3.mol-1)1.5]"
        );
        if path == format!("{side} electrode.OCP [V]") {
            return stoich(&mut e.ocp);
        }
        if path == format!("{side} electrode.Diffusivity [m2.s-1]") {
            return stoich(&mut e.diffusivity.base);
        }
        if path == rate {
            return stoich(&mut e.rate_constant.base);
        }
        if path == format!("{side} electrode.Entropic change coefficient [V.K-1]") {
            return match &mut e.entropic_change {
                Some(ec) => stoich(&mut ec.dudt_v_per_k),
                None => Err(not_table()),
            };
        }
    }
    Err(format!("{}: not a table this reader knows", at()))
}

/// The file's reference temperature, constants and c_e0, which the functions are written about.
struct Ctx {
    f: f64,
    t_ref: f64,
    ce0: f64,
}

fn bruggeman(s: &Section) -> Result<f64, String> {
    let eps = s.positive("Porosity")?;
    let tau = s.positive("Transport efficiency")?;
    if !(eps < 1.0 && tau < 1.0) {
        return Err(format!(
            "BPX {}: porosity {eps} and transport efficiency {tau} (allowed: both in (0, 1))",
            s.path
        ));
    }
    if tau > eps {
        return Err(format!(
            "BPX {}: transport efficiency {tau} above the porosity {eps} (allowed: τ ≤ ε, a Bruggeman exponent b = ln τ / ln ε ≥ 1)",
            s.path
        ));
    }
    Ok(tau.ln() / eps.ln())
}

/// `State`: the initial conditions and the thermal environment; a degraded state is refused.
fn read_state<'a>(
    state: Option<&Section<'a>>,
) -> Result<(Option<Section<'a>>, Option<Section<'a>>), String> {
    let Some(state) = state else {
        return Ok((None, None));
    };
    state.keys(
        &["Initial conditions", "Thermal environment", "Degradation"],
        &[],
    )?;
    let initial = state.child("Initial conditions")?;
    if let Some(i) = &initial {
        i.keys(
            &[
                "Initial state-of-charge",
                "Initial temperature [K]",
                "Initial electrolyte concentration [mol.m-3]",
                "Initial hysteresis state: Positive electrode",
                "Initial hysteresis state: Negative electrode",
            ],
            &[],
        )?;
    }
    let environment = state.child("Thermal environment")?;
    if let Some(e) = &environment {
        e.keys(
            &[
                "Ambient temperature [K]",
                "Heat transfer coefficient [W.m-2.K-1]",
            ],
            &[],
        )?;
    }
    if let Some(d) = state.child("Degradation")? {
        d.keys(
            &["LLI", "LAM: Positive electrode", "LAM: Negative electrode"],
            &[],
        )?;
        for k in ["LLI", "LAM: Positive electrode", "LAM: Negative electrode"] {
            let v = d.obj.get(k).and_then(|v| v.as_f64());
            if v.is_none_or(|v| v != 0.0) {
                return Err(format!(
                    "BPX {}.{k:?}: value {} (allowed: 0; a degraded state is not mapped — give the aged cell's own parameters, or fastcharge's ageing settings)",
                    d.path,
                    d.obj.get(k).map(kind).unwrap_or("missing".into())
                ));
            }
        }
    }
    Ok((initial, environment))
}

fn read_electrode(
    s: &Section,
    side: &str,
    ctx: &Ctx,
    extras: &Extras,
) -> Result<Electrode, String> {
    s.keys(ELECTRODE_KEYS, ELECTRODE_REFUSED)?;
    let cmax = s.positive("Maximum concentration [mol.m-3]")?;
    let radius = s.positive("Particle radius [m]")?;
    let (lo, hi) = (
        s.num("Minimum stoichiometry")?,
        s.num("Maximum stoichiometry")?,
    );
    if !(0.0 <= lo && lo < hi && hi <= 1.0) {
        return Err(format!(
            "BPX {}: \"Minimum stoichiometry\" {lo} and \"Maximum stoichiometry\" {hi} (allowed: 0 ≤ minimum < maximum ≤ 1)",
            s.path
        ));
    }
    // the negative lithiates on charge (100 % SOC at its maximum), the positive delithiates
    let (soc0, soc100) = if side == "Negative" {
        (lo, hi)
    } else {
        (hi, lo)
    };
    let arrhenius =
        |base: StoichFunction, ea: &str, minimum: f64| -> Result<ArrheniusFunction, String> {
            Ok(ArrheniusFunction {
                base,
                multiplier: 1.0,
                activation_energy_j_per_mol: s.num_opt(ea)?.unwrap_or(0.0),
                reference_temperature_k: ctx.t_ref,
                minimum,
            })
        };
    // k = K F / (c_max √c_e0) (module doc); a θ̄-dependent k from our own export wins
    let kk = s.positive("Reaction rate constant [mol.m-2.s-1]")?;
    let rate_base = match extras.fft(&format!(
        "{side} electrode rate constant of the bulk stoichiometry [A.m-2.(m3.mol-1)1.5]"
    ))? {
        Some(f) => f.stoich(),
        None => StoichFunction::Polynomial {
            variable: StoichVariable::Stoichiometry,
            coefficients: vec![kk * ctx.f / (cmax * ctx.ce0.sqrt())],
        },
    };
    let d_min = extras
        .num(&format!("{side} particle diffusivity minimum [m2.s-1]"))?
        .unwrap_or(1e-30);
    let k_min = extras
        .num(&format!(
            "{side} electrode rate constant minimum [A.m-2.(m3.mol-1)1.5]"
        ))?
        .unwrap_or(1e-30);
    let sigma = s.positive("Conductivity [S.m-1]")?;
    let ocp = s.fft("OCP [V]")?;
    if let Fft::Number(v) = ocp {
        return Err(format!(
            "BPX {}.\"OCP [V]\": the constant {v} (allowed: a function of the stoichiometry; a file that keeps its OCP branches elsewhere, as for hysteresis, is not modelled)",
            s.path
        ));
    }
    let ocp = ocp.stoich();
    let window = (lo, hi);
    // an OCP that does not vary over the window (a formula "0", a flat table) is no OCP:
    // a file that keeps its branches elsewhere, as for hysteresis, under other names
    let span = (0..=50)
        .map(|k| ocp.eval(lo + (hi - lo) * k as f64 / 50.0).0)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if span.1 - span.0 < 0.01 {
        return Err(format!(
            "BPX {}.\"OCP [V]\": varies by {:.3} V over the stoichiometry window [{lo}, {hi}] (allowed: ≥ 10 mV; an OCP kept elsewhere, as for hysteresis, is not modelled)",
            s.path,
            span.1 - span.0
        ));
    }
    covers(s, "OCP [V]", &ocp, window)?;
    finite_on(s, "OCP [V]", &ocp, window)?;
    let dudt = s
        .fft_opt("Entropic change coefficient [V.K-1]")?
        .map(Fft::stoich);
    if let Some(f) = &dudt {
        covers(s, "Entropic change coefficient [V.K-1]", f, window)?;
        finite_on(s, "Entropic change coefficient [V.K-1]", f, window)?;
    }
    let diffusivity = s.fft("Diffusivity [m2.s-1]")?.stoich();
    positive_on(s, "Diffusivity [m2.s-1]", &diffusivity, window)?;
    Ok(Electrode {
        thickness_m: s.positive("Thickness [m]")?,
        particle_radius_m: radius,
        active_volume_fraction: s.positive("Surface area per unit volume [m-1]")? * radius / 3.0,
        porosity: s.positive("Porosity")?,
        max_concentration_mol_per_m3: cmax,
        stoichiometry_at_soc0: soc0,
        stoichiometry_at_soc100: soc100,
        film_resistance_ohm_m2: extras
            .num(&format!("{side} electrode film resistance [Ohm.m2]"))?
            .unwrap_or(0.0),
        conductivity_s_per_m: (!extras.flag(&format!("{side} electrode conductivity is ideal"))?)
            .then_some(sigma),
        ocp,
        entropic_change: dudt.map(|f| EntropicChange {
            dudt_v_per_k: f,
            reference_temperature_k: ctx.t_ref,
        }),
        ocp_shift_v: 0.0,
        diffusivity: arrhenius(
            diffusivity,
            "Diffusivity activation energy [J.mol-1]",
            d_min,
        )?,
        rate_constant: arrhenius(
            rate_base,
            "Reaction rate constant activation energy [J.mol-1]",
            k_min,
        )?,
    })
}

/// A table of θ must cover the electrode's stoichiometry window: outside its points it is held
/// flat here but extended linearly by PyBaMM, so a short table would mean two different cells.
fn covers(s: &Section, key: &str, f: &StoichFunction, (lo, hi): (f64, f64)) -> Result<(), String> {
    if let StoichFunction::Table { x, .. } = f {
        let (a, b) = (x[0], x[x.len() - 1]);
        if a > lo + 1e-9 || b < hi - 1e-9 {
            return Err(format!(
                "BPX {}.{key:?}: a table over x in [{a}, {b}] (allowed: covering the stoichiometry window [{lo}, {hi}])",
                s.path
            ));
        }
    }
    Ok(())
}

/// A formula must be finite on the window (its ends included: the model reaches them).
fn finite_on(
    s: &Section,
    key: &str,
    f: &StoichFunction,
    (lo, hi): (f64, f64),
) -> Result<(), String> {
    for k in 0..=200 {
        let x = lo + (hi - lo) * k as f64 / 200.0;
        let (v, d) = f.eval(x);
        if !(v.is_finite() && d.is_finite()) {
            return Err(format!(
                "BPX {}.{key:?}: value {} at x = {x} (allowed: finite on the stoichiometry window [{lo}, {hi}])",
                s.path,
                crate::error::num(v)
            ));
        }
    }
    Ok(())
}

/// A particle diffusivity must be positive where the model evaluates it, the window with 5 %
/// margin (it clamps to a floor, which would hide a zero or negative one; our own export's
/// polynomial fits may dip below zero outside, as the floor in `User-defined` says).
fn positive_on(
    s: &Section,
    key: &str,
    f: &StoichFunction,
    (lo, hi): (f64, f64),
) -> Result<(), String> {
    let m = 0.05 * (hi - lo);
    let (a, b) = ((lo - m).max(0.0), (hi + m).min(1.0));
    for k in 0..=200 {
        let x = a + (b - a) * k as f64 / 200.0;
        let v = f.eval(x).0;
        if !(v.is_finite() && v > 0.0) {
            return Err(format!(
                "BPX {}.{key:?}: value {} at x = {x} (allowed: > 0 on the stoichiometry window [{lo}, {hi}] and 5 % beyond)",
                s.path,
                crate::error::num(v)
            ));
        }
    }
    Ok(())
}

/// The lumped cell of BPX as two nodes, or our own two-node model from `User-defined`.
fn read_thermal(cell: &Section, env: Option<&Section>, extras: &Extras) -> Result<Thermal, String> {
    let ours = [
        "Core-to-surface thermal resistance [K.W-1]",
        "Core heat capacity [J.K-1]",
        "Surface heat capacity [J.K-1]",
        "Whole-cell heat capacity [J.K-1]",
        "Minimum outer thermal resistance [K.W-1]",
        "Maximum outer thermal resistance [K.W-1]",
    ];
    let v: Vec<Option<f64>> = ours
        .iter()
        .map(|k| extras.num(k))
        .collect::<Result<_, _>>()?;
    if v.iter().any(Option::is_some) && !v.iter().all(Option::is_some) {
        let missing: Vec<String> = ours
            .iter()
            .zip(&v)
            .filter(|(_, x)| x.is_none())
            .map(|(k, _)| format!("{OURS}{k}"))
            .collect();
        return Err(format!(
            "BPX Parameterisation.User-defined: fastcharge's two-node thermal model needs all six entries; missing {missing:?}"
        ));
    }
    if v.iter().all(Option::is_some) {
        let v: Vec<f64> = v.into_iter().flatten().collect();
        return Ok(Thermal {
            r_in_k_per_w: v[0],
            core_heat_capacity_j_per_k: v[1],
            surface_heat_capacity_j_per_k: v[2],
            whole_cell_heat_capacity_j_per_k: v[3],
            r_out_min_k_per_w: v[4],
            r_out_max_k_per_w: v[5],
            note: "fastcharge's two-node model, from the BPX file's User-defined entries".into(),
        });
    }
    let missing: Vec<&str> = [
        "Density [kg.m-3]",
        "Specific heat capacity [J.K-1.kg-1]",
        "Volume [m3]",
        "External surface area [m2]",
    ]
    .into_iter()
    .filter(|k| cell.obj.get(*k).is_none())
    .collect();
    if !missing.is_empty() {
        return Err(format!(
            "BPX {}: {} missing (fastcharge's thermal model needs the cell's heat capacity ρ c_p V and its cooled area)",
            cell.path,
            missing.iter().map(|m| format!("{m:?}")).collect::<Vec<_>>().join(", ")
        ));
    }
    let c_th = cell.positive("Density [kg.m-3]")?
        * cell.positive("Specific heat capacity [J.K-1.kg-1]")?
        * cell.positive("Volume [m3]")?;
    let area = cell.positive("External surface area [m2]")?;
    let (h, said) = match env.map(|e| e.num_opt("Heat transfer coefficient [W.m-2.K-1]")) {
        Some(Err(e)) => return Err(e),
        Some(Ok(Some(h))) if h > 0.0 => (h, "the file's"),
        // adiabatic (PyBaMM's default): the largest outer resistance the model takes
        Some(Ok(Some(0.0))) => (1.0 / (1e4 * area), "adiabatic in the file: R_out 1e4 K/W"),
        Some(Ok(Some(h))) => {
            return Err(format!(
                "BPX State.\"Thermal environment\".\"Heat transfer coefficient [W.m-2.K-1]\": value {h} (allowed: ≥ 0)"
            ))
        }
        _ => (DEFAULT_H, "natural convection, the file gives none"),
    };
    let r_out = 1.0 / (h * area);
    Ok(Thermal {
        r_in_k_per_w: 1e-3,
        core_heat_capacity_j_per_k: c_th * (1.0 - 1e-3),
        surface_heat_capacity_j_per_k: c_th * 1e-3,
        whole_cell_heat_capacity_j_per_k: c_th,
        r_out_min_k_per_w: r_out,
        r_out_max_k_per_w: r_out,
        note: format!(
            "BPX lumped cell: C = ρ c_p V = {c_th:.4} J/K, h = {h} W/(m² K) ({said}) on {area} m² (R_out = {r_out:.4} K/W), as two nodes with R_in = 1e-3 K/W"
        ),
    })
}

// ---------------------------------------------------------------------------------------
// Export

/// Writes `p` as a BPX v1.1 file (pretty JSON). Refuses, naming the field, what BPX cannot
/// carry even in `User-defined`: electrolyte tables at several temperatures, side reactions
/// other than the defaults.
pub fn to_bpx_json(p: &CellParameters) -> Result<String, ParameterError> {
    let v = write(p).map_err(ParameterError::Bpx)?;
    serde_json::to_string_pretty(&v).map_err(|e| ParameterError::Serialize(e.to_string()))
}

/// The description a set read from a file had, without what this reader and writer added
/// (so that a file read and written again does not grow).
fn original_description(source: &str) -> &str {
    let cut = [
        " Written by fastcharge",
        " [from the BPX file",
        " [read with",
        "from the BPX file",
    ]
    .iter()
    .filter_map(|m| source.find(m))
    .min()
    .unwrap_or(source.len());
    source[..cut].trim()
}

/// Our number in JSON: finite always (the set is validated).
fn jnum(v: f64) -> Value {
    json!(v)
}

/// A formula scaled by a factor (1 = as is).
fn scaled(text: String, factor: f64) -> String {
    if factor == 1.0 {
        text
    } else {
        format!("{} * ({text})", number(factor))
    }
}

/// Horner form in `u` of coefficients highest power first: the same operations our
/// evaluation does, so that a read-back formula gives the same numbers bit for bit.
fn horner_text(c: &[f64], u: &str) -> String {
    let mut s = number(c[0]);
    for ci in &c[1..] {
        s = format!("({s}) * {u} + {}", number(*ci));
    }
    s
}

/// A function of θ as BPX's number, formula in x or table, times `factor`, plus `shift`.
fn stoich_fft(f: &StoichFunction, factor: f64, shift: f64) -> Value {
    let formula = |t: String| {
        let t = scaled(t, factor);
        Value::String(if shift == 0.0 {
            t
        } else {
            format!("{t} + {}", number(shift))
        })
    };
    match f {
        StoichFunction::Polynomial {
            variable,
            coefficients,
        } => {
            if coefficients.len() == 1 {
                return jnum(coefficients[0] * factor + shift);
            }
            let u = match variable {
                StoichVariable::Stoichiometry => "x",
                StoichVariable::OneMinusStoichiometry => "(1 - x)",
            };
            formula(horner_text(coefficients, u))
        }
        StoichFunction::ExpTanh { p } => {
            let mut s = format!(
                "{} + {} * exp({} * x)",
                number(p[0]),
                number(p[1]),
                number(p[2])
            );
            for k in 0..4 {
                s.push_str(&format!(
                    " + {} * tanh((x + {}) / {})",
                    number(p[3 + 3 * k]),
                    number(p[4 + 3 * k]),
                    number(p[5 + 3 * k])
                ));
            }
            formula(s)
        }
        StoichFunction::Table { variable, x, y, .. } => {
            let (mut xs, mut ys): (Vec<f64>, Vec<f64>) = (x.clone(), y.clone());
            if *variable == StoichVariable::OneMinusStoichiometry {
                xs = x.iter().rev().map(|v| 1.0 - v).collect();
                ys = y.iter().rev().copied().collect();
            }
            let ys: Vec<f64> = ys.iter().map(|v| v * factor + shift).collect();
            json!({"x": xs, "y": ys})
        }
        StoichFunction::Expression { expression } => formula(expression.text().to_string()),
    }
}

/// A function of c_e in mol/m³ as BPX's number, formula in x or table, times `factor`.
fn concentration_fft(f: &ConcentrationFunction, factor: f64) -> Value {
    const U: &str = "(x * 1e-3)"; // c̃ = c/1000 as our evaluation computes it
    match f {
        ConcentrationFunction::Exponential {
            prefactor,
            rate_per_mol_per_l,
        } => Value::String(scaled(
            format!(
                "{} * exp({} * x * 1e-3)",
                number(*prefactor),
                number(*rate_per_mol_per_l)
            ),
            factor,
        )),
        ConcentrationFunction::Polynomial { coefficients } if coefficients.len() == 1 => {
            jnum(coefficients[0] * factor)
        }
        ConcentrationFunction::Polynomial { coefficients } => {
            Value::String(scaled(horner_text(coefficients, U), factor))
        }
        ConcentrationFunction::Rational {
            numerator,
            denominator,
        } => Value::String(scaled(
            format!(
                "({}) / ({})",
                horner_text(numerator, U),
                horner_text(denominator, U)
            ),
            factor,
        )),
        ConcentrationFunction::Table {
            x_mol_per_m3, y, ..
        } => json!({"x": x_mol_per_m3, "y": y.iter().map(|v| v * factor).collect::<Vec<_>>()}),
        ConcentrationFunction::Expression { expression } => {
            Value::String(scaled(expression.text().to_string(), factor))
        }
    }
}

/// A property's own multiplier times the factor that moves its Arrhenius reference from
/// `own` to the file's `to` (what the exported function is scaled by).
fn scale_to(multiplier: f64, e: f64, own: f64, to: f64, r: f64) -> f64 {
    multiplier * rereference(e, own, to, r)
}

/// The factor that moves an Arrhenius function's reference temperature from `own` to `to`:
/// f(T) = f_own exp(E/R (1/own − 1/T)) = [f_own exp(E/R (1/own − 1/to))] exp(E/R (1/to − 1/T)).
fn rereference(e: f64, own: f64, to: f64, r: f64) -> f64 {
    if e == 0.0 || own == to {
        1.0
    } else {
        (e / r * (1.0 / own - 1.0 / to)).exp()
    }
}

/// Whether a θ-function times `factor` stays above `minimum` on [lo, hi] (1001 points).
fn stays_above(f: &StoichFunction, factor: f64, minimum: f64, lo: f64, hi: f64) -> bool {
    (0..=1000).all(|k| f.eval(lo + (hi - lo) * k as f64 / 1000.0).0 * factor > minimum)
}

/// A θ̄-function with the floor the model clamps it to: the formula where it stays above the
/// floor on the electrode's window (with 5 % margin; `floor_outside` is set where it dips
/// below the floor outside it), else a 1001-point table of the clamped values (exact at
/// the points; BPX's grammar has no max()).
fn floored(
    f: &StoichFunction,
    factor: f64,
    minimum: f64,
    window: (f64, f64),
    floor_outside: &mut bool,
) -> (Value, bool) {
    if stays_above(f, factor, minimum, 0.0, 1.0) {
        return (stoich_fft(f, factor, 0.0), true);
    }
    let (a, b) = (window.0.min(window.1), window.0.max(window.1));
    let m = 0.05 * (b - a);
    if stays_above(f, factor, minimum, (a - m).max(0.0), (b + m).min(1.0)) {
        *floor_outside = true;
        return (stoich_fft(f, factor, 0.0), true);
    }
    (clamped_table(f, factor, minimum), false)
}

fn is_cubic_stoich(f: &StoichFunction) -> bool {
    matches!(
        f,
        StoichFunction::Table {
            interpolation: Interpolation::Cubic,
            ..
        }
    )
}

fn is_cubic_concentration(f: &ConcentrationFunction) -> bool {
    matches!(
        f,
        ConcentrationFunction::Table {
            interpolation: Interpolation::Cubic,
            ..
        }
    )
}

fn clamped_table(f: &StoichFunction, factor: f64, minimum: f64) -> Value {
    let x: Vec<f64> = (0..=1000).map(|k| k as f64 / 1000.0).collect();
    let y: Vec<f64> = x
        .iter()
        .map(|&t| (f.eval(t).0 * factor).max(minimum))
        .collect();
    json!({"x": x, "y": y})
}

fn write(p: &CellParameters) -> Result<Value, String> {
    // BPX has no side reactions: a set that runs them cannot be written faithfully; kinetics
    // that are off change no output, and are left out (the description says so)
    if p.side_reactions.enabled != SideReactionSet::NONE {
        return Err(format!(
            "side_reactions.enabled: value {:?} (allowed for BPX: none — BPX has no fields for SEI growth or plating; export the set as TOML, or turn them off)",
            p.side_reactions.enabled
        ));
    }
    let kinetics_dropped = p.side_reactions != SideReactions::default();
    let r = p.constants.gas_constant_j_per_mol_k;
    let f = p.constants.faraday_c_per_mol;
    // the file's reference temperature: the OCPs' (they are written at it), else the
    // negative diffusivity's; the Arrhenius functions are re-referenced to it
    let t_ref = p
        .negative
        .entropic_change
        .as_ref()
        .or(p.positive.entropic_change.as_ref())
        .map(|e| e.reference_temperature_k)
        .unwrap_or(p.negative.diffusivity.reference_temperature_k);
    for (side, e) in [("negative", &p.negative), ("positive", &p.positive)] {
        if let Some(ec) = &e.entropic_change {
            if ec.reference_temperature_k != t_ref {
                return Err(format!(
                    "{side}.entropic_change.reference_temperature_k: value {} (allowed for BPX: the same as the other electrode's, {t_ref} K — BPX has one reference temperature)",
                    ec.reference_temperature_k
                ));
            }
        }
    }
    let scale = p.thickness_scale();
    let ce0 = p.electrolyte.initial_concentration_mol_per_m3;
    let brug = p.electrolyte.bruggeman_by_region();
    // tables read by a cubic spline here (sampled formulas of PyBaMM's exports): named in
    // User-defined so that they read back so (other readers take them linearly)
    let cubic: std::cell::RefCell<Vec<String>> = Default::default();
    let mut user = Map::new();
    let mut put = |k: &str, v: Value| {
        user.insert(format!("{OURS}{k}"), v);
    };
    let mut missed: Vec<&str> = vec![];
    put("Faraday constant [C.mol-1]", jnum(f));
    put("Gas constant [J.mol-1.K-1]", jnum(r));
    if p.charge_transfer_coefficient != 0.5 {
        put(
            "Charge transfer coefficient",
            jnum(p.charge_transfer_coefficient),
        );
        missed.push("a charge-transfer coefficient other than 0.5");
    }
    if p.contact_resistance_ohm != 0.0 {
        put("Contact resistance [Ohm]", jnum(p.contact_resistance_ohm));
        missed.push("the contact resistance");
    }
    if let Some(h) = &p.hysteresis {
        for (k, v) in HYSTERESIS_KEYS.iter().zip(hysteresis_values(h)) {
            put(k, jnum(v));
        }
        missed.push("the OCV hysteresis");
    }
    if p.voltage_form == VoltageForm::Tum {
        put("TUM voltage form", jnum(1.0));
        missed.push("the TUM voltage form (L/2 electrolyte ohmic drop per electrode, concentration overpotential collector to collector)");
    }
    let t = &p.thermal;
    for (k, v) in [
        ("Core-to-surface thermal resistance [K.W-1]", t.r_in_k_per_w),
        ("Core heat capacity [J.K-1]", t.core_heat_capacity_j_per_k),
        (
            "Surface heat capacity [J.K-1]",
            t.surface_heat_capacity_j_per_k,
        ),
        (
            "Whole-cell heat capacity [J.K-1]",
            t.whole_cell_heat_capacity_j_per_k,
        ),
        (
            "Minimum outer thermal resistance [K.W-1]",
            t.r_out_min_k_per_w,
        ),
        (
            "Maximum outer thermal resistance [K.W-1]",
            t.r_out_max_k_per_w,
        ),
    ] {
        put(k, jnum(v));
    }
    let tdf = &p.electrolyte.thermodynamic_factor;
    if *tdf
        != (ConcentrationFunction::Polynomial {
            coefficients: vec![1.0],
        })
    {
        put("Thermodynamic factor", concentration_fft(tdf, 1.0));
        if is_cubic_concentration(tdf) {
            cubic
                .borrow_mut()
                .push(format!("User-defined.{OURS}Thermodynamic factor"));
        }
        missed.push("the thermodynamic factor");
    }
    let mut electrode = |side: &str, e: &Electrode, b: f64| -> Result<Value, String> {
        let film = e.film_resistance_ohm_m2
            * if side == "Negative" {
                p.ageing.film_resistance_multiplier
            } else {
                1.0
            };
        if film != 0.0 {
            put(
                &format!("{side} electrode film resistance [Ohm.m2]"),
                jnum(film),
            );
            missed.push("the film resistance");
        }
        let sigma = match e.conductivity_s_per_m {
            Some(s) => s,
            None => {
                put(
                    &format!("{side} electrode conductivity is ideal"),
                    jnum(1.0),
                );
                // the largest conductivity the model takes (L/σ is then 1e-13 Ω m²)
                1e9
            }
        };
        let d = &e.diffusivity;
        let d_factor = scale_to(
            d.multiplier,
            d.activation_energy_j_per_mol,
            d.reference_temperature_k,
            t_ref,
            r,
        );
        put(
            &format!("{side} particle diffusivity minimum [m2.s-1]"),
            jnum(d.minimum),
        );
        let window = (e.stoichiometry_at_soc0, e.stoichiometry_at_soc100);
        let mut outside = false;
        let (diffusivity, as_is) = floored(&d.base, d_factor, d.minimum, window, &mut outside);
        if as_is && is_cubic_stoich(&d.base) {
            cubic
                .borrow_mut()
                .push(format!("{side} electrode.Diffusivity [m2.s-1]"));
        }
        let k = &e.rate_constant;
        let k_factor = scale_to(
            k.multiplier,
            k.activation_energy_j_per_mol,
            k.reference_temperature_k,
            t_ref,
            r,
        );
        put(
            &format!("{side} electrode rate constant minimum [A.m-2.(m3.mol-1)1.5]"),
            jnum(k.minimum),
        );
        // BPX's K is a number: k at mid-window θ̄ where ours varies (the function goes along)
        let constant = matches!(&k.base, StoichFunction::Polynomial { coefficients, .. } if coefficients.len() == 1);
        let theta_mid = e.stoichiometry_at_soc(0.5);
        let k_mid = (k.base.eval(theta_mid).0 * k_factor).max(k.minimum);
        if !constant {
            let (fun, as_is) = floored(&k.base, k_factor, k.minimum, window, &mut outside);
            if as_is && is_cubic_stoich(&k.base) {
                cubic.borrow_mut().push(format!(
                    "User-defined.{OURS}{side} electrode rate constant of the bulk stoichiometry [A.m-2.(m3.mol-1)1.5]"
                ));
            }
            put(
                &format!("{side} electrode rate constant of the bulk stoichiometry [A.m-2.(m3.mol-1)1.5]"),
                fun,
            );
            missed.push(
                "a rate constant that varies with the stoichiometry (K is given at 50 % SOC)",
            );
        }
        if outside {
            missed.push("the floor of a diffusivity or rate constant whose formula dips below it outside the stoichiometry window");
        }
        let kk = k_mid * e.max_concentration_mol_per_m3 * ce0.sqrt() / f;
        let (lo, hi) = if side == "Negative" {
            (e.stoichiometry_at_soc0, e.stoichiometry_at_soc100)
        } else {
            (e.stoichiometry_at_soc100, e.stoichiometry_at_soc0)
        };
        let mut o = Map::new();
        let mut set = |k: &str, v: Value| {
            o.insert(k.to_string(), v);
        };
        set("Thickness [m]", jnum(e.thickness_m * scale));
        set("Porosity", jnum(e.porosity));
        set("Transport efficiency", jnum(e.porosity.powf(b)));
        set("Conductivity [S.m-1]", jnum(sigma));
        set("Minimum stoichiometry", jnum(lo));
        set("Maximum stoichiometry", jnum(hi));
        set(
            "Maximum concentration [mol.m-3]",
            jnum(e.max_concentration_mol_per_m3),
        );
        set("Particle radius [m]", jnum(e.particle_radius_m));
        set(
            "Surface area per unit volume [m-1]",
            jnum(3.0 * e.active_volume_fraction / e.particle_radius_m),
        );
        set("Diffusivity [m2.s-1]", diffusivity);
        set(
            "Diffusivity activation energy [J.mol-1]",
            jnum(d.activation_energy_j_per_mol),
        );
        set("OCP [V]", stoich_fft(&e.ocp, 1.0, e.ocp_shift_v));
        if is_cubic_stoich(&e.ocp) {
            cubic.borrow_mut().push(format!("{side} electrode.OCP [V]"));
        }
        if e.entropic_change
            .as_ref()
            .is_some_and(|ec| is_cubic_stoich(&ec.dudt_v_per_k))
        {
            cubic.borrow_mut().push(format!(
                "{side} electrode.Entropic change coefficient [V.K-1]"
            ));
        }
        // 0 when the set has none: PyBaMM's SPMe needs the field even isothermal (the
        // reversible heat and the OCP's temperature dependence it gives are then nil, as here)
        set(
            "Entropic change coefficient [V.K-1]",
            match &e.entropic_change {
                Some(ec) => stoich_fft(&ec.dudt_v_per_k, 1.0, 0.0),
                None => jnum(0.0),
            },
        );
        set("Reaction rate constant [mol.m-2.s-1]", jnum(kk));
        set(
            "Reaction rate constant activation energy [J.mol-1]",
            jnum(k.activation_energy_j_per_mol),
        );
        Ok(Value::Object(o))
    };
    let negative = electrode("Negative", &p.negative, brug[0])?;
    let positive = electrode("Positive", &p.positive, brug[2])?;
    let el = &p.electrolyte;
    let property = |name: &str, q: &ElectrolyteProperty| -> Result<Value, String> {
        if q.temperature_tables.is_some() {
            return Err(format!(
                "electrolyte.{name}.temperature_tables: tables at several temperatures (not an Arrhenius factor times a function of c) have no BPX form"
            ));
        }
        let factor = scale_to(
            q.multiplier,
            q.activation_energy_j_per_mol,
            q.reference_temperature_k,
            t_ref,
            r,
        );
        if is_cubic_concentration(&q.function) {
            let key = if name == "diffusivity" {
                "Diffusivity [m2.s-1]"
            } else {
                "Conductivity [S.m-1]"
            };
            cubic.borrow_mut().push(format!("Electrolyte.{key}"));
        }
        Ok(concentration_fft(&q.function, factor))
    };
    let electrolyte = json!({
        "Cation transference number": el.transference_number,
        "Diffusivity [m2.s-1]": property("diffusivity", &el.diffusivity)?,
        "Diffusivity activation energy [J.mol-1]": el.diffusivity.activation_energy_j_per_mol,
        "Conductivity [S.m-1]": property("conductivity", &el.conductivity)?,
        "Conductivity activation energy [J.mol-1]": el.conductivity.activation_energy_j_per_mol,
    });
    let cubic = cubic.into_inner();
    if !cubic.is_empty() {
        let m: Map<String, Value> = cubic.iter().map(|k| (k.clone(), jnum(1.0))).collect();
        user.insert(format!("{OURS}cubic spline tables"), Value::Object(m));
        missed.push("the cubic-spline reading of some tables (they are read linearly elsewhere)");
    }
    missed.sort();
    missed.dedup();
    // BPX's lumped cell for other readers (PyBaMM needs it even isothermal): the set has no
    // volume, area or mass, only their products, so V is the electrode stack's A (L⁻ + L_s +
    // L⁺), ρ a typical cell's, c_p what gives ρ c_p V = the whole-cell heat capacity, and the
    // external area what gives h A = 1/R_out,max at natural convection's h
    let volume = p.electrode_area_m2
        * (scale * (p.negative.thickness_m + p.positive.thickness_m) + p.separator.thickness_m);
    let density = LUMPED_DENSITY;
    let cp = t.whole_cell_heat_capacity_j_per_k / (density * volume);
    let area = 1.0 / (DEFAULT_H * t.r_out_max_k_per_w);
    let mut description = format!(
        "{} Written by fastcharge {} from its parameter set {:?}. fastcharge's two-node thermal model is in User-defined; the lumped cell of the Cell section has its heat capacity ({:.4} J/K) and its cooling at the largest outer resistance ({:.4} K/W), with the volume the electrode stack's and the density {density} kg/m³ assumed.",
        original_description(&p.source),
        env!("CARGO_PKG_VERSION"),
        p.name,
        t.whole_cell_heat_capacity_j_per_k,
        t.r_out_max_k_per_w,
    );
    if !missed.is_empty() {
        description.push_str(&format!(
            " Other BPX readers miss what is in User-defined only: {}.",
            missed.join(", ")
        ));
    }
    if kinetics_dropped {
        description.push_str(" The set's side-reaction kinetics (off) are not carried.");
    }
    if p.ageing.capacity_fraction != 1.0 || p.ageing.film_resistance_multiplier != 1.0 {
        description.push_str(&format!(
            " Aged as set: {} of the capacity (in the thicknesses), film ×{}.",
            p.ageing.capacity_fraction, p.ageing.film_resistance_multiplier
        ));
    }
    // no "description" entry: BPX allows one, but PyBaMM's reader takes every User-defined
    // entry as a parameter and fails on the string
    Ok(json!({
        "Header": {
            "BPX": BPX_VERSION,
            "Title": p.name,
            "Description": description,
            "Model": "SPMe",
        },
        "Parameterisation": {
            "Cell": {
                "Electrode area [m2]": p.electrode_area_m2,
                "Number of electrode pairs connected in parallel to make a cell": 1,
                "Lower voltage cut-off [V]": p.limits.min_voltage_v,
                "Upper voltage cut-off [V]": p.limits.max_voltage_v,
                "Nominal cell capacity [A.h]": p.capacity.nominal_capacity_ah,
                "Reference temperature [K]": t_ref,
                "Volume [m3]": volume,
                "Density [kg.m-3]": density,
                "Specific heat capacity [J.K-1.kg-1]": cp,
                "External surface area [m2]": area,
            },
            "Electrolyte": electrolyte,
            "Negative electrode": negative,
            "Positive electrode": positive,
            "Separator": {
                "Thickness [m]": p.separator.thickness_m,
                "Porosity": p.separator.porosity,
                "Transport efficiency": p.separator.porosity.powf(brug[1]),
            },
            "User-defined": Value::Object(user),
        },
        "State": {
            "Initial conditions": {
                "Initial electrolyte concentration [mol.m-3]": ce0,
            },
            "Thermal environment": {
                "Heat transfer coefficient [W.m-2.K-1]": DEFAULT_H,
            },
        },
    }))
}

/// The User-defined names of a [`crate::params::Hysteresis`]'s fields, in its order.
const HYSTERESIS_KEYS: [&str; 4] = [
    "OCV hysteresis [V]",
    "OCV hysteresis temperature slope [V.K-1]",
    "OCV hysteresis reference temperature [K]",
    "OCV hysteresis current scale [A]",
];

/// The four hysteresis entries' full names, for a refusal.
fn hysteresis_names() -> String {
    HYSTERESIS_KEYS
        .map(|k| format!("{:?}", format!("{OURS}{k}")))
        .join(", ")
}

fn hysteresis_values(h: &crate::params::Hysteresis) -> [f64; 4] {
    [
        h.charge_v,
        h.slope_v_per_k,
        h.reference_temperature_k,
        h.current_scale_a,
    ]
}

/// The hysteresis a file of ours wrote among its extras (none where it wrote no field of it;
/// the fields it left out take their defaults).
fn hysteresis_of(extras: &Extras<'_>) -> Result<Option<crate::params::Hysteresis>, String> {
    let mut v = hysteresis_values(&Default::default());
    let mut any = false;
    for (k, slot) in HYSTERESIS_KEYS.iter().zip(v.iter_mut()) {
        if let Some(x) = extras.num(k)? {
            *slot = x;
            any = true;
        }
    }
    Ok(any.then_some(crate::params::Hysteresis {
        charge_v: v[0],
        slope_v_per_k: v[1],
        reference_temperature_k: v[2],
        current_scale_a: v[3],
    }))
}
