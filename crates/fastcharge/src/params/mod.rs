//! Cell parameter sets as data: a built-in set (`vtc5a`) and TOML files, validated on load.
//!
//! SI units throughout; every field name carries its unit (`_m`, `_m2`, `_k`, `_j_per_mol`, …)
//! or the doc comment says "dimensionless".

pub mod bpx;
pub mod expression;
pub mod functions;
pub mod pybamm;
pub mod side_reactions;
mod vtc5a;

use serde::{Deserialize, Serialize};
use std::path::Path;

pub use functions::{
    ArrheniusFunction, CoefValue, ConcentrationFunction, Interpolation, StoichFunction,
    StoichVariable, TemperatureTables,
};
pub use side_reactions::{
    Plating, PlatingModel, Sei, SeiFilm, SeiModel, SidePotential, SideReactionSet, SideReactions,
};

use functions::in_range;

/// Errors from loading or validating a parameter set.
#[derive(Debug, thiserror::Error)]
pub enum ParameterError {
    /// A field is outside its allowed range; the message names field, value and range.
    #[error("invalid parameter {0}")]
    Invalid(String),
    #[error("cannot read parameter file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("cannot parse parameter file {path}: {message}")]
    Parse { path: String, message: String },
    #[error("cannot write parameters: {0}")]
    Serialize(String),
    /// A PyBaMM export that cannot be mapped; the message names the PyBaMM parameter.
    #[error("{0}")]
    Pybamm(String),
    /// A BPX file that cannot be read or a set that cannot be written as one; the message
    /// names the BPX field (or ours).
    #[error("{0}")]
    Bpx(String),
}

/// Physical constants (kept in the set so a port can match its source bit for bit).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Constants {
    /// Faraday constant F in C/mol.
    pub faraday_c_per_mol: f64,
    /// Gas constant R in J/(mol K).
    pub gas_constant_j_per_mol_k: f64,
}

/// One porous electrode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Electrode {
    /// Electrode thickness L in m before capacity scaling (see [`Capacity`]).
    pub thickness_m: f64,
    /// Particle radius R_s in m.
    pub particle_radius_m: f64,
    /// Active-material volume fraction ε_s, dimensionless.
    pub active_volume_fraction: f64,
    /// Electrolyte volume fraction (porosity) ε_e, dimensionless.
    pub porosity: f64,
    /// Maximum solid concentration c_s,max in mol/m³.
    pub max_concentration_mol_per_m3: f64,
    /// Stoichiometry θ at 0 % SOC, dimensionless.
    pub stoichiometry_at_soc0: f64,
    /// Stoichiometry θ at 100 % SOC, dimensionless.
    pub stoichiometry_at_soc100: f64,
    /// Film (SEI) resistance R_f in Ω m².
    pub film_resistance_ohm_m2: f64,
    /// Effective electronic conductivity of the solid matrix σ in S/m (any transport
    /// efficiency such as PyBaMM's (1 − ε)^b_s included); absent = ideal (no solid-phase ohmic
    /// drop, as in the TUM model). SPMe term: U += I (L⁻/σ⁻ + L⁺/σ⁺)/(3A).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conductivity_s_per_m: Option<f64>,
    /// Open-circuit potential U(θ) in V vs Li/Li⁺ (θ clipped to [0, 1]); at
    /// `entropic_change.reference_temperature_k` when that is given.
    pub ocp: StoichFunction,
    /// Entropic coefficient ∂U/∂T(θ): U(θ, T) = U(θ) + (T − T_ref) ∂U/∂T(θ), and the reversible
    /// heat it brings. Absent = a temperature-independent OCP and no reversible heat (TUM).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub entropic_change: Option<EntropicChange>,
    /// A constant added to the OCP, V (0 for a set as published): a cell whose curve sits
    /// off its model's (plant-model mismatch, `estimate` tests and the Monte Carlo).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub ocp_shift_v: f64,
    /// Solid diffusivity D_s(θ̄, T) in m²/s, θ̄ the bulk stoichiometry.
    pub diffusivity: ArrheniusFunction,
    /// Reaction rate constant k(θ̄, T) in (A/m²)(m³/mol)^1.5.
    pub rate_constant: ArrheniusFunction,
}

/// Temperature dependence of an OCP (PyBaMM's "OCP entropic change" form).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EntropicChange {
    /// ∂U/∂T(θ) in V/K.
    pub dudt_v_per_k: StoichFunction,
    /// Temperature of the tabulated OCP, K.
    pub reference_temperature_k: f64,
}

/// What a JSON value is, for a message ("the string \"abc\"", "a list"): the PyBaMM and BPX
/// readers' refusals share it.
pub(crate) fn json_kind(v: &serde_json::Value) -> String {
    use serde_json::Value;
    match v {
        Value::String(s) => format!("the string {s:?}"),
        Value::Object(_) => "an object".into(),
        Value::Array(_) => "a list".into(),
        Value::Bool(b) => format!("the boolean {b}"),
        Value::Null => "null".into(),
        Value::Number(n) => format!("the number {n}"),
    }
}

/// Reads a parameter file whole (the TOML, PyBaMM and BPX loaders share it).
fn read_param_file(path: &Path) -> Result<String, ParameterError> {
    crate::error::read_input_file(path).map_err(|e| ParameterError::Io {
        path: path.display().to_string(),
        source: e,
    })
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl Electrode {
    /// Stoichiometry at a state of charge (fraction), linear between the balancing points
    /// (TUM `init_SOC.m`).
    pub fn stoichiometry_at_soc(&self, soc: f64) -> f64 {
        self.stoichiometry_at_soc0
            + (self.stoichiometry_at_soc100 - self.stoichiometry_at_soc0) * soc
    }
}

/// Separator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Separator {
    /// Thickness in m.
    pub thickness_m: f64,
    /// Porosity, dimensionless.
    pub porosity: f64,
}

/// A concentration-dependent electrolyte property with an Arrhenius temperature factor, or
/// tabulated over c at several temperatures where it is not separable.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ElectrolyteProperty {
    /// The property over c at the reference temperature.
    pub function: ConcentrationFunction,
    /// Activation energy in J/mol (0 = no temperature dependence).
    pub activation_energy_j_per_mol: f64,
    /// Reference temperature in K.
    pub reference_temperature_k: f64,
    /// When given, the property is these tables (interpolated in c and 1/T) and `function`
    /// with the activation energy is not used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature_tables: Option<TemperatureTables>,
    /// A factor on the property (1 for a set as published; a fit's or a mismatch's).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub multiplier: f64,
}

fn one() -> f64 {
    1.0
}

fn is_one(v: &f64) -> bool {
    *v == 1.0
}

impl ElectrolyteProperty {
    /// The property at temperature `t_k` as a function of c (gas constant `r`).
    pub fn at(&self, t_k: f64, r: f64) -> functions::PropertyAt<'_> {
        match &self.temperature_tables {
            None => {
                let (arr, darr) = functions::arrhenius(
                    self.activation_energy_j_per_mol,
                    self.reference_temperature_k,
                    t_k,
                    r,
                );
                functions::PropertyAt::Separable {
                    f: &self.function,
                    arr: arr * self.multiplier,
                    darr: darr * self.multiplier,
                }
            }
            Some(tables) => match tables.at(t_k) {
                functions::PropertyAt::Tables {
                    tables,
                    segment,
                    w,
                    dw_dt,
                    dt,
                    ..
                } => functions::PropertyAt::Tables {
                    tables,
                    segment,
                    w,
                    dw_dt,
                    dt,
                    scale: self.multiplier,
                },
                other => other,
            },
        }
    }
}

/// Electrolyte.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Electrolyte {
    /// Initial (and equilibrium) salt concentration c_e,0 in mol/m³.
    pub initial_concentration_mol_per_m3: f64,
    /// Cation transference number t⁺, dimensionless.
    pub transference_number: f64,
    /// Bruggeman exponent, dimensionless (effective property = ε^brug · bulk).
    pub bruggeman: f64,
    /// Exponents (dimensionless) of the negative electrode, separator and positive electrode
    /// when they differ (PyBaMM sets such as Ecker2015 give one per region); absent =
    /// `bruggeman` everywhere.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bruggeman_by_region: Option<[f64; 3]>,
    /// Salt diffusivity D_e(c, T) in m²/s.
    pub diffusivity: ElectrolyteProperty,
    /// Ionic conductivity κ(c, T) in S/m.
    pub conductivity: ElectrolyteProperty,
    /// Thermodynamic factor 1 + d ln f/d ln c, dimensionless (no temperature dependence).
    pub thermodynamic_factor: ConcentrationFunction,
}

impl Electrolyte {
    /// Bruggeman exponents of the negative electrode, separator and positive electrode.
    pub fn bruggeman_by_region(&self) -> [f64; 3] {
        self.bruggeman_by_region.unwrap_or([self.bruggeman; 3])
    }
}

/// Capacity scaling (TUM `spmet.m`): the electrode thicknesses are scaled so that the usable
/// capacity of the balanced cell equals `capacity_ah` × `ageing.capacity_fraction`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Capacity {
    /// Usable capacity of the fresh cell in A h (measured; scales L_n and L_p).
    pub capacity_ah: f64,
    /// Nominal capacity for C-rates in A h (1C = this many amperes).
    pub nominal_capacity_ah: f64,
}

/// Two-node lumped thermal model (Perez 2017 / Lin 2014, the sources the paper cites).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Thermal {
    /// Core-to-surface thermal resistance R_in in K/W.
    pub r_in_k_per_w: f64,
    /// Core heat capacity C_c in J/K.
    pub core_heat_capacity_j_per_k: f64,
    /// Surface (can) heat capacity C_s in J/K.
    pub surface_heat_capacity_j_per_k: f64,
    /// Whole-cell heat capacity in J/K used by the core node when the surface temperature is a
    /// measured input (TUM's C1).
    pub whole_cell_heat_capacity_j_per_k: f64,
    /// Allowed range of the actuated outer resistance R_out in K/W: [forced, natural convection].
    pub r_out_min_k_per_w: f64,
    pub r_out_max_k_per_w: f64,
    /// Where the numbers come from and what is assumed.
    #[serde(default)]
    pub note: String,
}

/// Ageing knobs (the paper's sweep, Fig. 7).
///
/// `capacity_fraction` models loss of active material: both electrodes are thinned (the TUM
/// capacity scaling), so the interfacial area a L A falls by the same fraction. The film
/// resistance is an area-specific R_f in Ω m², so its resistance in ohms, R_f/(a L A), rises by
/// 1/SOH on top of `film_resistance_multiplier`: at 80 % SOH and ×2, 2.5× the fresh cell's
/// ohms. This is intended (a film of the same thickness on less surface costs more), so the
/// multiplier means what its name says — a factor on R_f in Ω m² — and the two knobs compose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ageing {
    /// State of health: usable capacity as a fraction of the fresh cell's, (0, 1].
    pub capacity_fraction: f64,
    /// Multiplier on the negative film resistance R_f⁻, ≥ 1 for an aged cell.
    pub film_resistance_multiplier: f64,
}

/// Operating window of the cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Upper voltage limit in V.
    pub max_voltage_v: f64,
    /// Lower voltage limit in V.
    pub min_voltage_v: f64,
}

/// Which SPMe voltage formulation the set was made for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VoltageForm {
    /// Moura / TUM: electrolyte ohmic drop with L/2 per electrode, concentration
    /// overpotential from collector to collector (the VTC5A set was fitted with it).
    #[default]
    Tum,
    /// PyBaMM's SPMe: L/3 per electrode and the concentration overpotential between the
    /// electrode averages of c_e.
    Pybamm,
}

/// A complete cell parameter set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellParameters {
    pub name: String,
    /// Where the values come from.
    #[serde(default)]
    pub source: String,
    pub constants: Constants,
    /// Electrode plate area A in m².
    pub electrode_area_m2: f64,
    /// Charge-transfer coefficient α of Butler–Volmer, dimensionless.
    pub charge_transfer_coefficient: f64,
    pub negative: Electrode,
    pub separator: Separator,
    pub positive: Electrode,
    pub electrolyte: Electrolyte,
    pub capacity: Capacity,
    pub thermal: Thermal,
    pub ageing: Ageing,
    pub limits: Limits,
    /// SPMe voltage formulation (default `tum`).
    #[serde(default, skip_serializing_if = "is_tum")]
    pub voltage_form: VoltageForm,
    /// SEI growth and lithium plating (off by default; O'Kane 2022's kinetics when a set
    /// does not give its own).
    #[serde(default)]
    pub side_reactions: SideReactions,
    /// Contact (tab and collector) resistance R_c in Ω, in series with the cell: U += I R_c,
    /// its heat I² R_c with the cell's; outside the electrodes, so φ⁻ does not see it (a fit
    /// tells it from the film resistance only through the anode potential, which is not
    /// measured). 0 for the published sets.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub contact_resistance_ohm: f64,
    /// The OCV's hysteresis on the charge branch (none for the published sets).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hysteresis: Option<Hysteresis>,
}

/// OCV hysteresis seen at the terminals: while charging the cell sits H(T) above its
/// (mean) OCV and while discharging H(T) below, U += H(T) tanh(I/I_h), with
/// H(T) = H_ref + ∂H/∂T (T − T_ref), the cell's (core) temperature T. Graphite's staging
/// leaves a gap between its lithiation and delithiation OCPs, of the order of 10 mV, of which
/// a residual persists even above 50 °C (Mercer et al. 2021, J. Mater. Chem. A,
/// doi:10.1039/D0TA10403E, from temperature-controlled measurements; Dreyer et al. 2010, Nat.
/// Mater. 9 448, on why insertion materials have one at all). How it varies with temperature
/// is the cell's: here a line.
///
/// H(T) is held at ≥ 0: a gap that has closed does not open the other way, and I H ≥ 0 is
/// dissipated (I H heats the cell). It is not an entropic change: the reversible heat
/// I T ∂U/∂T is the OCV's own. So a fit can tell the two apart
/// by the surface temperature where both move the voltage with temperature. On charges
/// alone H_ref cannot be told from an OCV offset; ∂H/∂T is what they fix, and a fitted
/// slope far beyond a hysteresis' size says the model lacks some other temperature
/// dependence. The cell voltage takes it, φ⁻ does not (the anode's share is not measured).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hysteresis {
    /// H_ref, V (≥ 0: the charge branch above the OCV).
    #[serde(default)]
    pub charge_v: f64,
    /// ∂H/∂T, V/K (< 0: the gap narrows as the cell warms).
    #[serde(default)]
    pub slope_v_per_k: f64,
    /// T_ref, K.
    #[serde(default = "hysteresis_reference_k")]
    pub reference_temperature_k: f64,
    /// I_h, A: the current over which the branch changes (a rest sits on the mean OCV).
    #[serde(default = "hysteresis_current_a")]
    pub current_scale_a: f64,
}

/// The default T_ref of a [`Hysteresis`], K (20 °C, the added entropic coefficient's).
pub const HYSTERESIS_REFERENCE_K: f64 = 293.15;
/// The default I_h of a [`Hysteresis`], A (a charge's first 0.1 A reaches tanh 0.96).
pub const HYSTERESIS_CURRENT_A: f64 = 0.05;
/// The largest H(T) a set may have, V, over [`HYSTERESIS_CHECKED_K`] (−40 to 80 °C).
pub const HYSTERESIS_MAX_V: f64 = 0.2;
/// The temperatures over which H(T) is checked, K.
pub const HYSTERESIS_CHECKED_K: (f64, f64) = (233.15, 353.15);

fn hysteresis_reference_k() -> f64 {
    HYSTERESIS_REFERENCE_K
}

fn hysteresis_current_a() -> f64 {
    HYSTERESIS_CURRENT_A
}

impl Default for Hysteresis {
    fn default() -> Self {
        Self {
            charge_v: 0.0,
            slope_v_per_k: 0.0,
            reference_temperature_k: HYSTERESIS_REFERENCE_K,
            current_scale_a: HYSTERESIS_CURRENT_A,
        }
    }
}

impl Hysteresis {
    /// H(T) and ∂H/∂T at temperature `t_k` (K), V and V/K: the line, held at ≥ 0 (zero, with
    /// a zero slope, where the line is below).
    pub fn at(&self, t_k: f64) -> (f64, f64) {
        let line = self.charge_v + self.slope_v_per_k * (t_k - self.reference_temperature_k);
        if line > 0.0 {
            (line, self.slope_v_per_k)
        } else {
            (0.0, 0.0)
        }
    }

    fn check(&self) -> Result<(), String> {
        in_range("hysteresis.charge_v", self.charge_v, 0.0, 0.2)?;
        in_range("hysteresis.slope_v_per_k", self.slope_v_per_k, -5e-3, 5e-3)?;
        in_range(
            "hysteresis.reference_temperature_k",
            self.reference_temperature_k,
            200.0,
            400.0,
        )?;
        in_range(
            "hysteresis.current_scale_a",
            self.current_scale_a,
            1e-4,
            100.0,
        )?;
        // the line's largest value over the temperatures a cell sees
        let (lo, hi) = HYSTERESIS_CHECKED_K;
        let t = if self.slope_v_per_k < 0.0 { lo } else { hi };
        let most = self.at(t).0;
        if most > HYSTERESIS_MAX_V {
            return Err(format!(
                "hysteresis: H(T) = charge_v + slope_v_per_k (T − reference_temperature_k) has the value {most} V at {t} K (allowed: ≤ {HYSTERESIS_MAX_V} V from {lo} to {hi} K)"
            ));
        }
        Ok(())
    }
}

fn is_tum(v: &VoltageForm) -> bool {
    *v == VoltageForm::Tum
}

impl CellParameters {
    /// The built-in Sony/Murata US18650VTC5A set (Wassiliadis et al. 2022).
    pub fn vtc5a() -> Self {
        vtc5a::vtc5a()
    }

    /// A built-in set by name.
    pub fn builtin(name: &str) -> Option<Self> {
        match name {
            "vtc5a" => Some(Self::vtc5a()),
            _ => None,
        }
    }

    /// Parses and validates a TOML text.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ParameterError> {
        let p: CellParameters = toml::from_str(text).map_err(|e| ParameterError::Parse {
            path: origin.to_string(),
            message: with_suggestion(&e.to_string()),
        })?;
        p.validate()?;
        Ok(p)
    }

    /// Loads and validates a TOML file.
    pub fn load(path: &Path) -> Result<Self, ParameterError> {
        let text = read_param_file(path)?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Serialises to TOML (round trip exact: f64 are written in shortest round-trip form).
    pub fn to_toml_string(&self) -> Result<String, ParameterError> {
        toml::to_string_pretty(self).map_err(|e| ParameterError::Serialize(e.to_string()))
    }

    /// Usable full-cell capacity in A h implied by the unscaled negative-electrode geometry and
    /// balancing: ε_s A L c_max F (θ100 − θ0) / 3600 (TUM's q_n = 2.5817 Ah for the VTC5A).
    pub fn geometric_capacity_ah(&self) -> f64 {
        let n = &self.negative;
        n.active_volume_fraction
            * self.electrode_area_m2
            * n.thickness_m
            * n.max_concentration_mol_per_m3
            * self.constants.faraday_c_per_mol
            * (n.stoichiometry_at_soc100 - n.stoichiometry_at_soc0).abs()
            / 3600.0
    }

    /// Usable capacity of this (possibly aged) cell in A h.
    pub fn usable_capacity_ah(&self) -> f64 {
        self.capacity.capacity_ah * self.ageing.capacity_fraction
    }

    /// Factor applied to both electrode thicknesses (TUM capacity scaling Q_t, times SOH).
    pub fn thickness_scale(&self) -> f64 {
        self.usable_capacity_ah() / self.geometric_capacity_ah()
    }

    /// Validates every field; the error names the first bad field, its value and allowed range.
    pub fn validate(&self) -> Result<(), ParameterError> {
        self.check().map_err(ParameterError::Invalid)
    }

    fn check(&self) -> Result<(), String> {
        let c = &self.constants;
        in_range(
            "constants.faraday_c_per_mol",
            c.faraday_c_per_mol,
            9.6e4,
            9.7e4,
        )?;
        in_range(
            "constants.gas_constant_j_per_mol_k",
            c.gas_constant_j_per_mol_k,
            8.3,
            8.33,
        )?;
        in_range("electrode_area_m2", self.electrode_area_m2, 1e-6, 100.0)?;
        in_range(
            "charge_transfer_coefficient",
            self.charge_transfer_coefficient,
            0.05,
            0.95,
        )?;
        check_electrode("negative", &self.negative)?;
        check_electrode("positive", &self.positive)?;
        let n = &self.negative;
        let p = &self.positive;
        if n.stoichiometry_at_soc100 <= n.stoichiometry_at_soc0 {
            return Err(format!(
                "negative.stoichiometry_at_soc100: value {} (allowed: above negative.stoichiometry_at_soc0 = {}; the negative electrode lithiates on charge)",
                n.stoichiometry_at_soc100, n.stoichiometry_at_soc0
            ));
        }
        if p.stoichiometry_at_soc100 >= p.stoichiometry_at_soc0 {
            return Err(format!(
                "positive.stoichiometry_at_soc100: value {} (allowed: below positive.stoichiometry_at_soc0 = {}; the positive electrode delithiates on charge)",
                p.stoichiometry_at_soc100, p.stoichiometry_at_soc0
            ));
        }
        let s = &self.separator;
        in_range("separator.thickness_m", s.thickness_m, 1e-7, 1e-3)?;
        in_range("separator.porosity", s.porosity, 0.01, 1.0)?;
        let e = &self.electrolyte;
        in_range(
            "electrolyte.initial_concentration_mol_per_m3",
            e.initial_concentration_mol_per_m3,
            1.0,
            1e4,
        )?;
        in_range(
            "electrolyte.transference_number",
            e.transference_number,
            0.0,
            0.99,
        )?;
        in_range("electrolyte.bruggeman", e.bruggeman, 1.0, 5.0)?;
        if let Some(b) = e.bruggeman_by_region {
            for (k, v) in b.iter().enumerate() {
                in_range(
                    &format!("electrolyte.bruggeman_by_region[{k}]"),
                    *v,
                    1.0,
                    5.0,
                )?;
            }
        }
        check_property("electrolyte.diffusivity", &e.diffusivity)?;
        check_property("electrolyte.conductivity", &e.conductivity)?;
        e.thermodynamic_factor
            .check("electrolyte.thermodynamic_factor")?;
        // the functions must be positive at the initial concentration
        let c0 = e.initial_concentration_mol_per_m3;
        for (field, f) in [
            ("electrolyte.diffusivity", &e.diffusivity.function),
            ("electrolyte.conductivity", &e.conductivity.function),
            ("electrolyte.thermodynamic_factor", &e.thermodynamic_factor),
        ] {
            let v = f.eval(c0).0;
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "{field}: value {} at the initial concentration {c0} mol/m³ (allowed: > 0)",
                    crate::error::num(v)
                ));
            }
        }
        let q = &self.capacity;
        in_range("capacity.capacity_ah", q.capacity_ah, 1e-4, 1e4)?;
        in_range(
            "capacity.nominal_capacity_ah",
            q.nominal_capacity_ah,
            1e-4,
            1e4,
        )?;
        let t = &self.thermal;
        in_range("thermal.r_in_k_per_w", t.r_in_k_per_w, 1e-3, 1e3)?;
        in_range(
            "thermal.core_heat_capacity_j_per_k",
            t.core_heat_capacity_j_per_k,
            1e-3,
            1e6,
        )?;
        in_range(
            "thermal.surface_heat_capacity_j_per_k",
            t.surface_heat_capacity_j_per_k,
            1e-3,
            1e6,
        )?;
        in_range(
            "thermal.whole_cell_heat_capacity_j_per_k",
            t.whole_cell_heat_capacity_j_per_k,
            1e-3,
            1e6,
        )?;
        in_range("thermal.r_out_min_k_per_w", t.r_out_min_k_per_w, 1e-3, 1e4)?;
        in_range(
            "thermal.r_out_max_k_per_w",
            t.r_out_max_k_per_w,
            t.r_out_min_k_per_w,
            1e4,
        )?;
        in_range(
            "contact_resistance_ohm",
            self.contact_resistance_ohm,
            0.0,
            1.0,
        )?;
        if let Some(h) = &self.hysteresis {
            h.check()?;
        }
        let a = &self.ageing;
        in_range("ageing.capacity_fraction", a.capacity_fraction, 0.05, 1.5)?;
        in_range(
            "ageing.film_resistance_multiplier",
            a.film_resistance_multiplier,
            0.0,
            100.0,
        )?;
        let l = &self.limits;
        in_range("limits.min_voltage_v", l.min_voltage_v, 0.0, 6.0)?;
        in_range(
            "limits.max_voltage_v",
            l.max_voltage_v,
            l.min_voltage_v,
            6.0,
        )?;
        self.side_reactions.check()?;
        self.check_derived()
    }

    /// What the fields imply together: the electrode thicknesses the capacity scaling derives,
    /// and OCPs (and their entropic change) within a plausible window over each electrode's
    /// stoichiometry range, so that a set the model cannot describe is refused before a run
    /// rather than giving a 400 V charge.
    fn check_derived(&self) -> Result<(), String> {
        let scale = self.thickness_scale();
        for (name, e) in [("negative", &self.negative), ("positive", &self.positive)] {
            let l = e.thickness_m * scale;
            if !(l.is_finite() && (THICKNESS_RANGE_M.0..=THICKNESS_RANGE_M.1).contains(&l)) {
                return Err(format!(
                    "capacity.capacity_ah: value {} (allowed: a capacity whose scaled {name} electrode thickness lies in [{}, {}] m; it gives {} m, the geometry {} A h)",
                    crate::error::num(self.capacity.capacity_ah),
                    crate::error::num(THICKNESS_RANGE_M.0),
                    crate::error::num(THICKNESS_RANGE_M.1),
                    crate::error::num(l),
                    crate::error::num(self.geometric_capacity_ah()),
                ));
            }
        }
        let window = |name: &str, e: &Electrode, lo: f64, hi: f64| -> Result<(), String> {
            for k in 0..=50 {
                let th = e.stoichiometry_at_soc(k as f64 / 50.0);
                let u = e.ocp.eval(th).0;
                if !(u.is_finite() && (lo..=hi).contains(&u)) {
                    return Err(format!(
                        "{name}.ocp: value {} V at θ = {th:.4} (allowed: [{lo}, {hi}] V vs Li/Li⁺ over the electrode's stoichiometry range)",
                        crate::error::num(u)
                    ));
                }
                if let Some(en) = &e.entropic_change {
                    let d = en.dudt_v_per_k.eval(th).0;
                    let m = ENTROPIC_LIMIT_V_PER_K;
                    if !(d.is_finite() && d.abs() <= m) {
                        return Err(format!(
                            "{name}.entropic_change.dudt_v_per_k: value {} V/K at θ = {th:.4} (allowed: [−{m}, {m}] V/K)",
                            crate::error::num(d)
                        ));
                    }
                }
            }
            Ok(())
        };
        self.check_transport()?;
        window(
            "negative",
            &self.negative,
            NEGATIVE_OCP_RANGE_V.0,
            NEGATIVE_OCP_RANGE_V.1,
        )?;
        window(
            "positive",
            &self.positive,
            POSITIVE_OCP_RANGE_V.0,
            POSITIVE_OCP_RANGE_V.1,
        )?;
        let ocv_at = |soc: f64| {
            self.positive
                .ocp
                .eval(self.positive.stoichiometry_at_soc(soc))
                .0
                - self
                    .negative
                    .ocp
                    .eval(self.negative.stoichiometry_at_soc(soc))
                    .0
        };
        let rise = ocv_at(1.0) - ocv_at(0.0);
        if !(rise >= MIN_OCV_RISE_V) {
            return Err(format!(
                "positive.ocp: rise of the open-circuit voltage from 0 to 100 % SOC, value {} V (allowed: ≥ {MIN_OCV_RISE_V} V; an OCP table or the stoichiometry window runs the wrong way)",
                crate::error::num(rise)
            ));
        }
        // the voltage limits frame the OCV window (at 0 and 100 % SOC the OCV is near them)
        let l = &self.limits;
        let (o0, o1) = (ocv_at(0.0), ocv_at(1.0));
        let m = LIMITS_OCV_MARGIN_V;
        // (the lower end loosely: PyBaMM's eSOH window of NCA_Kim2011 puts 0 % SOC at 2.34 V
        // below its 2.7 V cut-off)
        if !(l.max_voltage_v >= o1 - m && l.min_voltage_v <= o0 + 1.0) {
            return Err(format!(
                "limits.max_voltage_v: value {} with limits.min_voltage_v {} (allowed: a window that frames the OCV, {:.3} V at 0 % and {:.3} V at 100 % SOC: max ≥ the latter − {m} V, min ≤ the former + 1 V)",
                crate::error::num(l.max_voltage_v),
                crate::error::num(l.min_voltage_v),
                o0,
                o1
            ));
        }
        let q = &self.capacity;
        let ratio = q.nominal_capacity_ah / q.capacity_ah;
        if !(0.5..=2.0).contains(&ratio) {
            return Err(format!(
                "capacity.nominal_capacity_ah: value {} (allowed: within [0.5, 2] × capacity.capacity_ah = {} A h; 1C is the nominal capacity in A)",
                crate::error::num(q.nominal_capacity_ah),
                crate::error::num(q.capacity_ah)
            ));
        }
        let th = &self.thermal;
        let two = th.core_heat_capacity_j_per_k + th.surface_heat_capacity_j_per_k;
        let ratio = th.whole_cell_heat_capacity_j_per_k / two;
        if !(0.5..=2.0).contains(&ratio) {
            return Err(format!(
                "thermal.whole_cell_heat_capacity_j_per_k: value {} (allowed: within [0.5, 2] × core + surface = {} J/K; the same cell's heat capacity)",
                crate::error::num(th.whole_cell_heat_capacity_j_per_k),
                crate::error::num(two)
            ));
        }
        for k in 0..=50 {
            let soc = k as f64 / 50.0;
            let un = self
                .negative
                .ocp
                .eval(self.negative.stoichiometry_at_soc(soc))
                .0;
            let up = self
                .positive
                .ocp
                .eval(self.positive.stoichiometry_at_soc(soc))
                .0;
            let ocv = up - un;
            if !(OCV_RANGE_V.0..=OCV_RANGE_V.1).contains(&ocv) {
                return Err(format!(
                    "positive.ocp: open-circuit voltage U⁺ − U⁻ = {} V at SOC {soc:.2} (allowed: [{}, {}] V; check both OCPs and the stoichiometry window)",
                    crate::error::num(ocv),
                    OCV_RANGE_V.0,
                    OCV_RANGE_V.1
                ));
            }
        }
        Ok(())
    }
}

impl CellParameters {
    /// Transport properties within physical bounds where the model runs (−20 … 60 °C; the
    /// electrolyte at ¼ … 2× its initial concentration, the particles over their window): a
    /// diffusivity of 1 m²/s (a table point off by ten orders) is refused, not integrated for
    /// minutes on a stiff electrolyte.
    fn check_transport(&self) -> Result<(), String> {
        use functions::OfConcentration;
        let r = self.constants.gas_constant_j_per_mol_k;
        let c0 = self.electrolyte.initial_concentration_mol_per_m3;
        let e = &self.electrolyte;
        for t in CHECK_TEMPERATURES_K {
            for (field, prop, hi) in [
                (
                    "electrolyte.diffusivity",
                    &e.diffusivity,
                    MAX_ELECTROLYTE_DIFFUSIVITY_M2_PER_S,
                ),
                (
                    "electrolyte.conductivity",
                    &e.conductivity,
                    MAX_CONDUCTIVITY_S_PER_M,
                ),
            ] {
                let at = prop.at(t, r);
                for k in 0..=20 {
                    let c = c0 * (0.25 + 1.75 * k as f64 / 20.0);
                    let v = at.eval(c).0;
                    if !(v.is_finite() && v > 0.0 && v <= hi) {
                        return Err(format!(
                            "{field}: value {} at c = {c:.0} mol/m³, T = {t} K (allowed: (0, {}])",
                            crate::error::num(v),
                            crate::error::num(hi)
                        ));
                    }
                }
            }
            for (name, el) in [("negative", &self.negative), ("positive", &self.positive)] {
                let cmax = el.max_concentration_mol_per_m3;
                for k in 0..=20 {
                    let th = el.stoichiometry_at_soc(k as f64 / 20.0);
                    // i₀ = k ((c_max − c) c c_e)^½ at the electrolyte's initial concentration
                    let kk = el.rate_constant.eval(th, t, r).value;
                    let i0 = kk * ((cmax - th * cmax) * th * cmax * c0).max(0.0).sqrt();
                    let (lo, hi) = EXCHANGE_CURRENT_RANGE_A_PER_M2;
                    if !(i0.is_finite() && (lo..=hi).contains(&i0)) {
                        return Err(format!(
                            "{name}.rate_constant: exchange-current density value {} A/m² at θ = {th:.4}, T = {t} K (allowed: [{}, {}] A/m²)",
                            crate::error::num(i0),
                            crate::error::num(lo),
                            crate::error::num(hi)
                        ));
                    }
                    let d = el.diffusivity.eval(th, t, r).value;
                    let hi = MAX_PARTICLE_DIFFUSIVITY_M2_PER_S;
                    if !(d.is_finite() && d > 0.0 && d <= hi) {
                        return Err(format!(
                            "{name}.diffusivity: value {} m²/s at θ = {th:.4}, T = {t} K (allowed: (0, {}])",
                            crate::error::num(d),
                            crate::error::num(hi)
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}

/// Temperatures at which transport properties are checked, K (−20, 25, 60 °C).
pub const CHECK_TEMPERATURES_K: [f64; 3] = [253.15, 298.15, 333.15];
/// Upper bounds of transport properties: 50× water's self-diffusion, 100× a good liquid
/// electrolyte's conductivity, and 10⁴× the fastest intercalation diffusivities.
pub const MAX_ELECTROLYTE_DIFFUSIVITY_M2_PER_S: f64 = 1e-7;
pub const MAX_CONDUCTIVITY_S_PER_M: f64 = 1e2;
pub const MAX_PARTICLE_DIFFUSIVITY_M2_PER_S: f64 = 1e-8;
/// Exchange-current densities the kinetics may have, A/m² (measured ≈ 0.1 … 100; a zero or
/// negative rate constant would give an infinite overpotential).
pub const EXCHANGE_CURRENT_RANGE_A_PER_M2: (f64, f64) = (1e-6, 1e5);

/// A parse error naming an unknown key, with the nearest known key added ("did you mean …?"):
/// serde lists the keys it expected; the closest by edit distance is named.
fn with_suggestion(message: &str) -> String {
    let Some(rest) = message.split("unknown field `").nth(1) else {
        return message.to_string();
    };
    let Some((unknown, expected)) = rest.split_once('`') else {
        return message.to_string();
    };
    let known: Vec<&str> = expected.split('`').skip(1).step_by(2).collect();
    let best = known
        .iter()
        .map(|k| (edit_distance(unknown, k), *k))
        .min_by_key(|(d, _)| *d);
    match best {
        Some((d, k)) if d <= unknown.len().max(3) / 2 + 1 => {
            format!("{message}\ndid you mean `{k}` instead of `{unknown}`?")
        }
        _ => message.to_string(),
    }
}

/// Levenshtein distance (insertions, deletions, substitutions), for key suggestions: a few
/// lines, not worth a dependency.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + (ca != *cb) as usize)
                .min(prev[j + 1] + 1)
                .min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

// The bounds below are plausibility windows chosen for these checks (wide margins around the
// values of the VTC5A set and PyBaMM's Chen2020, Ecker2015, OKane2022, Marquis2019, Mohtat2020
// and NCA_Kim2011, all of which pass), not values from a source.

/// Electrode thicknesses the capacity scaling may derive, m (1 µm … 1 cm).
pub const THICKNESS_RANGE_M: (f64, f64) = (1e-6, 1e-2);
/// Plausible OCPs vs Li/Li⁺ over an electrode's stoichiometry window, V: anodes from lithium
/// metal to LTO (1.55 V) with margin, cathodes from conversion materials to 5 V spinels.
pub const NEGATIVE_OCP_RANGE_V: (f64, f64) = (-0.05, 2.5);
pub const POSITIVE_OCP_RANGE_V: (f64, f64) = (1.0, 5.5);
/// How far inside the OCV window the voltage limits may lie, V.
pub const LIMITS_OCV_MARGIN_V: f64 = 0.3;
/// Least rise of the OCV from 0 to 100 % SOC, V (a charge raises the OCV).
pub const MIN_OCV_RISE_V: f64 = 0.1;
/// Open-circuit voltages a cell may have over its SOC window, V.
pub const OCV_RANGE_V: (f64, f64) = (0.5, 5.5);
/// Largest entropic coefficient magnitude, V/K (measured values are below ≈ 1 mV/K).
pub const ENTROPIC_LIMIT_V_PER_K: f64 = 5e-3;

fn check_electrode(name: &str, e: &Electrode) -> Result<(), String> {
    in_range(&format!("{name}.thickness_m"), e.thickness_m, 1e-7, 1e-2)?;
    in_range(
        &format!("{name}.particle_radius_m"),
        e.particle_radius_m,
        1e-9,
        1e-3,
    )?;
    in_range(
        &format!("{name}.active_volume_fraction"),
        e.active_volume_fraction,
        0.01,
        0.99,
    )?;
    in_range(&format!("{name}.porosity"), e.porosity, 0.01, 0.99)?;
    if e.active_volume_fraction + e.porosity > 1.0 {
        return Err(format!(
            "{name}.porosity: value {} (allowed: ≤ 1 − active_volume_fraction = {})",
            e.porosity,
            1.0 - e.active_volume_fraction
        ));
    }
    // graphite 31 000, NMC/NCA ≈ 50 000 mol/m³; silicon ≈ 280 000
    in_range(
        &format!("{name}.max_concentration_mol_per_m3"),
        e.max_concentration_mol_per_m3,
        1e2,
        1e6,
    )?;
    in_range(
        &format!("{name}.stoichiometry_at_soc0"),
        e.stoichiometry_at_soc0,
        0.0,
        1.0,
    )?;
    in_range(
        &format!("{name}.stoichiometry_at_soc100"),
        e.stoichiometry_at_soc100,
        0.0,
        1.0,
    )?;
    in_range(
        &format!("{name}.film_resistance_ohm_m2"),
        e.film_resistance_ohm_m2,
        0.0,
        10.0,
    )?;
    in_range(&format!("{name}.ocp_shift_v"), e.ocp_shift_v, -0.5, 0.5)?;
    if let Some(s) = e.conductivity_s_per_m {
        in_range(&format!("{name}.conductivity_s_per_m"), s, 1e-6, 1e9)?;
    }
    e.ocp.check(&format!("{name}.ocp"))?;
    if let Some(en) = &e.entropic_change {
        en.dudt_v_per_k
            .check(&format!("{name}.entropic_change.dudt_v_per_k"))?;
        in_range(
            &format!("{name}.entropic_change.reference_temperature_k"),
            en.reference_temperature_k,
            150.0,
            500.0,
        )?;
    }
    e.diffusivity.check(&format!("{name}.diffusivity"))?;
    e.rate_constant.check(&format!("{name}.rate_constant"))?;
    Ok(())
}

fn check_property(field: &str, p: &ElectrolyteProperty) -> Result<(), String> {
    p.function.check(&format!("{field}.function"))?;
    in_range(&format!("{field}.multiplier"), p.multiplier, 1e-3, 1e3)?;
    if let Some(t) = &p.temperature_tables {
        t.check(&format!("{field}.temperature_tables"))?;
    }
    in_range(
        &format!("{field}.activation_energy_j_per_mol"),
        p.activation_energy_j_per_mol,
        0.0,
        5e5,
    )?;
    in_range(
        &format!("{field}.reference_temperature_k"),
        p.reference_temperature_k,
        150.0,
        500.0,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_is_valid_and_matches_published_derived_values() {
        let p = CellParameters::vtc5a();
        p.validate().unwrap();
        // research §2.5: usable capacity 2.581738 Ah; §2.2: scaled L_n = 55.679 µm at 2.52 Ah
        assert!((p.geometric_capacity_ah() - 2.581738).abs() < 1e-5);
        let ln = p.negative.thickness_m * p.thickness_scale();
        assert!((ln - 55.678845921483304e-6).abs() < 1e-12, "{ln}");
    }

    #[test]
    fn toml_round_trip_is_exact() {
        let p = CellParameters::vtc5a();
        let text = p.to_toml_string().unwrap();
        let q = CellParameters::from_toml_str(&text, "mem").unwrap();
        assert_eq!(p, q);
        assert_eq!(text, q.to_toml_string().unwrap());
        assert!(
            !text.contains("hysteresis"),
            "a set without one writes none"
        );
        // a hysteresis given by its slope alone takes the other fields' defaults
        let with = format!("{text}\n[hysteresis]\nslope_v_per_k = -3e-4\n");
        let h = CellParameters::from_toml_str(&with, "mem")
            .unwrap()
            .hysteresis;
        assert_eq!(
            h,
            Some(Hysteresis {
                slope_v_per_k: -3e-4,
                ..Default::default()
            })
        );
    }

    /// Every invalid value is rejected with the name of its field.
    #[test]
    fn invalid_parameters_are_named() {
        type Edit = fn(&mut CellParameters);
        let cases: Vec<(&str, Edit)> = vec![
            ("electrode_area_m2", |p| p.electrode_area_m2 = -1.0),
            ("charge_transfer_coefficient", |p| {
                p.charge_transfer_coefficient = 1.5
            }),
            ("negative.thickness_m", |p| p.negative.thickness_m = 0.0),
            ("hysteresis.charge_v", |p| {
                p.hysteresis = Some(Hysteresis {
                    charge_v: -0.01,
                    ..Default::default()
                })
            }),
            // the line may not reach past 0.2 V between −40 and 80 °C
            ("hysteresis: H(T)", |p| {
                p.hysteresis = Some(Hysteresis {
                    charge_v: 0.2,
                    slope_v_per_k: 5e-3,
                    ..Default::default()
                })
            }),
            ("hysteresis.current_scale_a", |p| {
                p.hysteresis = Some(Hysteresis {
                    current_scale_a: 0.0,
                    ..Default::default()
                })
            }),
            ("positive.particle_radius_m", |p| {
                p.positive.particle_radius_m = f64::NAN
            }),
            ("negative.porosity", |p| p.negative.porosity = 0.5),
            ("negative.active_volume_fraction", |p| {
                p.negative.active_volume_fraction = 2.0
            }),
            ("positive.max_concentration_mol_per_m3", |p| {
                p.positive.max_concentration_mol_per_m3 = -3.0
            }),
            ("negative.stoichiometry_at_soc100", |p| {
                p.negative.stoichiometry_at_soc100 = 0.001
            }),
            ("positive.stoichiometry_at_soc0", |p| {
                p.positive.stoichiometry_at_soc0 = 1.2
            }),
            ("negative.film_resistance_ohm_m2", |p| {
                p.negative.film_resistance_ohm_m2 = -1e-3
            }),
            ("negative.ocp.p", |p| {
                p.negative.ocp = StoichFunction::ExpTanh { p: vec![1.0; 3] }
            }),
            ("positive.diffusivity.minimum", |p| {
                p.positive.diffusivity.minimum = 0.0
            }),
            ("negative.rate_constant.multiplier", |p| {
                p.negative.rate_constant.multiplier = -2.0
            }),
            ("negative.diffusivity.reference_temperature_k", |p| {
                p.negative.diffusivity.reference_temperature_k = 20.0
            }),
            ("separator.thickness_m", |p| p.separator.thickness_m = 1.0),
            ("separator.porosity", |p| p.separator.porosity = 0.0),
            ("electrolyte.initial_concentration_mol_per_m3", |p| {
                p.electrolyte.initial_concentration_mol_per_m3 = 0.0
            }),
            ("electrolyte.transference_number", |p| {
                p.electrolyte.transference_number = 1.0
            }),
            ("electrolyte.bruggeman", |p| p.electrolyte.bruggeman = 0.2),
            ("electrolyte.bruggeman_by_region[1]", |p| {
                p.electrolyte.bruggeman_by_region = Some([1.5, 9.0, 1.5])
            }),
            ("electrolyte.conductivity", |p| {
                p.electrolyte.conductivity.function = ConcentrationFunction::Polynomial {
                    coefficients: vec![-1.0],
                }
            }),
            ("capacity.capacity_ah", |p| p.capacity.capacity_ah = 0.0),
            ("thermal.r_in_k_per_w", |p| p.thermal.r_in_k_per_w = -4.0),
            ("thermal.surface_heat_capacity_j_per_k", |p| {
                p.thermal.surface_heat_capacity_j_per_k = 0.0
            }),
            ("thermal.r_out_max_k_per_w", |p| {
                p.thermal.r_out_max_k_per_w = 1.0
            }),
            ("ageing.capacity_fraction", |p| {
                p.ageing.capacity_fraction = 0.0
            }),
            ("ageing.film_resistance_multiplier", |p| {
                p.ageing.film_resistance_multiplier = -1.0
            }),
            ("limits.max_voltage_v", |p| p.limits.max_voltage_v = 1.0),
        ];
        for (field, edit) in cases {
            let mut p = CellParameters::vtc5a();
            edit(&mut p);
            let msg = p.validate().unwrap_err().to_string();
            assert!(
                msg.contains(field) && msg.contains("value"),
                "{field}: {msg}"
            );
        }
    }

    /// Unknown keys (a typo, a table that does not exist) are refused by name, with the
    /// nearest known key.
    #[test]
    fn unknown_keys_are_refused_with_the_nearest_known_key() {
        let text = CellParameters::vtc5a().to_toml_string().unwrap();
        for (edit, unknown, nearest) in [
            (
                text.replace("capacity_fraction", "capacity_fractoin"),
                "capacity_fractoin",
                Some("capacity_fraction"),
            ),
            (
                format!("voltage_forms = \"tum\"\n{text}"),
                "voltage_forms",
                Some("voltage_form"),
            ),
            (format!("{text}\n[bogus]\nx = 1\n"), "bogus", None),
        ] {
            let e = CellParameters::from_toml_str(&edit, "cell.toml")
                .unwrap_err()
                .to_string();
            assert!(e.contains(unknown) && e.contains("cell.toml"), "{e}");
            if let Some(k) = nearest {
                assert!(e.contains(&format!("did you mean `{k}`")), "{e}");
            }
        }
        assert_eq!(edit_distance("capacity_fractoin", "capacity_fraction"), 2);
    }

    /// Values the model cannot describe are refused when the set is checked: derived
    /// thicknesses, OCP windows, entropic coefficients, concentrations.
    #[test]
    fn physically_impossible_sets_are_refused() {
        type Edit = fn(&mut CellParameters);
        let cases: Vec<(&str, Edit)> = vec![
            ("capacity.capacity_ah", |p| p.capacity.capacity_ah = 1e-4),
            ("capacity.capacity_ah", |p| p.capacity.capacity_ah = 1e4),
            ("positive.max_concentration_mol_per_m3", |p| {
                p.positive.max_concentration_mol_per_m3 = 1e-300
            }),
            ("negative.ocp", |p| {
                if let StoichFunction::ExpTanh { p: c } = &mut p.negative.ocp {
                    c[0] = 1e308;
                } else {
                    p.negative.ocp = StoichFunction::Polynomial {
                        variable: StoichVariable::Stoichiometry,
                        coefficients: vec![1e308],
                    };
                }
            }),
            ("positive.ocp", |p| {
                p.positive.ocp = StoichFunction::Polynomial {
                    variable: StoichVariable::Stoichiometry,
                    coefficients: vec![0.2],
                }
            }),
            ("electrolyte.diffusivity", |p| {
                p.electrolyte.diffusivity.function = ConcentrationFunction::Polynomial {
                    coefficients: vec![1.0],
                }
            }),
            ("positive.diffusivity", |p| {
                p.positive.diffusivity.multiplier = 1e12;
            }),
            ("positive.ocp", |p| {
                // a cathode OCP that rises with lithiation: the OCV falls on charge
                p.positive.ocp = StoichFunction::Polynomial {
                    variable: StoichVariable::Stoichiometry,
                    coefficients: vec![1.0, 3.0],
                }
            }),
            ("limits.max_voltage_v", |p| p.limits.max_voltage_v = 3.0),
            ("capacity.nominal_capacity_ah", |p| {
                p.capacity.nominal_capacity_ah = 1000.0
            }),
            ("thermal.whole_cell_heat_capacity_j_per_k", |p| {
                p.thermal.whole_cell_heat_capacity_j_per_k = 1000.0
            }),
            ("negative.rate_constant", |p| {
                p.negative.rate_constant.multiplier = 0.0
            }),
            ("negative.entropic_change.dudt_v_per_k", |p| {
                p.negative.entropic_change = Some(EntropicChange {
                    dudt_v_per_k: StoichFunction::Polynomial {
                        variable: StoichVariable::Stoichiometry,
                        coefficients: vec![-1.0],
                    },
                    reference_temperature_k: 298.15,
                })
            }),
        ];
        for (field, edit) in cases {
            let mut p = CellParameters::vtc5a();
            edit(&mut p);
            let msg = p.validate().unwrap_err().to_string();
            assert!(
                msg.contains(field) && msg.contains("value"),
                "{field}: {msg}"
            );
        }
    }

    #[test]
    fn malformed_toml_names_the_file() {
        let err = CellParameters::from_toml_str("name = 3", "cell.toml").unwrap_err();
        assert!(err.to_string().contains("cell.toml"));
    }
}
