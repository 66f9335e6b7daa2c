//! The cell model: SPMe (Moura et al. 2017, as extended by TUM, Wassiliadis et al. 2022) with a
//! two-node lumped thermal model (Perez 2017 / Lin 2014). Current > 0 charges the cell.
//!
//! This module holds the physics only: the right-hand side f(x, u), its exact Jacobian
//! ∂f/∂x, ∂f/∂u, and the outputs y = g(x, u) with their gradients. Time integration lives in
//! [`crate::integrate`]; one model serves the plant and the controllers' prediction.
//!
//! The model is a set of submodels over one named state layout ([`StateLayout`]): each file
//! holds one physical role and contributes its rows of f, its Jacobian entries and its outputs.
//! - [`kinetics`]: OCPs, Butler–Volmer, film and electrolyte drops → U, φ⁻;
//! - [`transport`]: solid diffusion in the two particles, electrolyte diffusion;
//! - [`thermal`]: the two-node core/surface model and its heat source;
//! - [`side_reactions`]: SEI growth and lithium plating on the negative particles;
//! - [`outputs`]: y = g(x, u), the constrained outputs' gradients, the validity check.

pub mod grid;
mod kinetics;
pub use kinetics::{added_entropic_knots, added_entropic_line};
mod layout;
mod outputs;
mod regrid;
pub mod side_reactions;
mod thermal;
mod transport;

pub use layout::StateLayout;
pub use regrid::StateMap;

use crate::linalg::BandedLowRank;
use crate::params::functions::PropertyAt;
use crate::params::{CellParameters, CoefValue, VoltageForm};
use grid::{ElectrolyteGrid, GridSpec, ParticleGrid, RegionGeometry};
use kinetics::{clip_slope, OcpParts, Partials};
use serde::{Deserialize, Serialize};

/// How the surface temperature is determined.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ThermalMode {
    /// Two-node core/surface model with the actuated outer resistance R_out:
    /// C_c dT_c/dt = (T_s − T_c)/R_in + P,
    /// C_s dT_s/dt = (T_amb − T_s)/R_out − (T_s − T_c)/R_in     (Perez 2017 / Lin 2014).
    ///
    /// The paper's eq. (3b) as printed, dT_s/dt = (T_amb − T_s + P R_in)/(C_s (R_in + R_out)),
    /// has the steady state T_s = T_amb + P R_in whatever R_out is, so R_out could not cool the
    /// cell; we implement the cited sources' model instead, whose steady state is
    /// T_c = T_amb + P (R_in + R_out).
    #[default]
    TwoNode,
    /// Temperature held at its initial value (like-for-like comparison with isothermal models).
    Isothermal,
    /// The surface temperature is a measured input (TUM validation): the core node carries the
    /// whole-cell heat capacity and exchanges heat with the given surface through R_in.
    MeasuredSurface,
}

/// Inputs held over a step. Temperatures in K, current in A (> 0 charges), R_out in K/W.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inputs {
    pub current_a: f64,
    pub r_out_k_per_w: f64,
    pub ambient_k: f64,
}

impl Inputs {
    /// These inputs with the actuator `k` (0: current, 1: R_out, the order of ∂f/∂u) moved by
    /// `delta` in its unit (A or K/W): the perturbation of a finite-difference check.
    pub fn nudged(&self, k: usize, delta: f64) -> Inputs {
        let mut u = *self;
        match k {
            0 => u.current_a += delta,
            _ => u.r_out_k_per_w += delta,
        }
        u
    }
}

/// Linear change of the inputs over a step (measured profiles are piecewise linear).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Ramp {
    /// dI/dt in A/s.
    pub current_a_per_s: f64,
    /// dT_s/dt in K/s (measured-surface mode only).
    pub surface_k_per_s: f64,
}

/// Outputs at one instant. SI units.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize)]
pub struct Outputs {
    /// Terminal voltage U in V.
    pub voltage_v: f64,
    /// Anode potential φ⁻ = U_n(θ_ss) + η_n + F R_f j_n in V vs Li/Li⁺ (paper eq. 1).
    pub anode_potential_v: f64,
    pub core_temperature_k: f64,
    pub surface_temperature_k: f64,
    /// State of charge from the negative electrode's bulk stoichiometry, fraction 0..1.
    pub soc: f64,
    /// Heat generation P = I (U − U_OCV) in W (paper eq. 4), plus the reversible heat
    /// I T ∂U_OCV/∂T where the OCPs have an entropic change.
    pub heat_w: f64,
    /// Open-circuit voltage in V at the stoichiometries the heat uses (bulk for the TUM form,
    /// surface for the PyBaMM form) and the core temperature.
    pub ocv_v: f64,
    /// Surface stoichiometries θ_ss of the negative and positive particles.
    pub theta_surface_negative: f64,
    pub theta_surface_positive: f64,
    /// Lowest electrolyte concentration in mol/m³ (nodes and boundaries).
    pub min_electrolyte_mol_per_m3: f64,
    /// φ⁻ at the negative electrode's separator interface in V vs Li/Li⁺, where it is lowest:
    /// φ⁻ corrected by the SPMe's solid and electrolyte potential profiles (PyBaMM's
    /// "Negative electrode surface potential difference at separator interface").
    pub anode_potential_separator_v: f64,
    /// Lithium lost to SEI since the initial SEI thickness L_sei,0, in A h (0 without SEI).
    pub sei_loss_ah: f64,
    /// Lithium lost to plating (plated + dead) in A h (0 without plating; PyBaMM's "Loss of
    /// capacity to negative lithium plating").
    pub plating_loss_ah: f64,
    /// Reversibly plated lithium on the anode now, A h (it may strip back).
    pub plated_lithium_ah: f64,
    /// SEI thickness in m (its initial value without SEI growth).
    pub sei_thickness_m: f64,
}

/// Temperatures the model's parameter fits are evaluated at, K: beyond them the Arrhenius fits
/// and the thermal model are not meant to be used (a run leaving the range is a model event).
pub const TEMPERATURE_RANGE_K: std::ops::RangeInclusive<f64> = 200.0..=450.0;

/// Ambient (and initial) temperatures a run may ask for, K: −70 … 150 °C, inside
/// [`TEMPERATURE_RANGE_K`] with room for the cell's self-heating. The CLI, the Python package
/// and the model's input check all read this one range.
pub const AMBIENT_RANGE_K: std::ops::RangeInclusive<f64> =
    (AMBIENT_MIN_C + 273.15 - 1e-9)..=(AMBIENT_MAX_C + 273.15 + 1e-9);
/// The ambient range in °C (the K range is these plus 273.15, with 1 nK of slack so that a
/// value given in °C at the bound converts inside).
pub const AMBIENT_MIN_C: f64 = -70.0;
pub const AMBIENT_MAX_C: f64 = 150.0;

/// Why the model cannot continue from a state.
#[derive(Debug, Clone, PartialEq, thiserror::Error, Serialize)]
pub enum ModelError {
    #[error("{electrode} surface stoichiometry {value:.5} left [0, 1]")]
    StoichiometryOutOfRange { electrode: &'static str, value: f64 },
    #[error("electrolyte concentration {value:.3e} mol/m³ is not positive (electrolyte depleted)")]
    ElectrolyteDepleted { value: f64 },
    #[error("temperature {value:.3} K outside the model's range [200, 450] K")]
    TemperatureOutOfRange { value: f64 },
    #[error("terminal voltage {value:.5} V outside the model's physical range [{low:.2}, {high:.2}] V (the cell's voltage window ± {margin} V): the inputs or parameters are beyond what the model describes", margin = VOLTAGE_MARGIN_V)]
    VoltageOutOfRange { value: f64, low: f64, high: f64 },
    /// An input outside its range (the caller's value, not the model's state).
    #[error("input {0}")]
    InvalidInput(crate::error::Invalid),
    #[error("solver failure: {0}")]
    Solver(String),
}

/// How far outside the cell's voltage window [min, max] the terminal voltage may go before the
/// model is outside what it describes, V (a plausibility margin chosen here: a charge
/// controller stops at the limit, and the overshoot of a 15 A step on the cold VTC5A stays
/// well below it).
pub const VOLTAGE_MARGIN_V: f64 = 1.0;

/// Gradients of the constrained outputs with respect to the state and the inputs.
#[derive(Clone, Debug)]
pub struct OutputGradients {
    /// ∂U/∂x, ∂φ⁻/∂x (length n); ∂T_c/∂x is the unit vector at [`Model::core_index`].
    pub voltage: Vec<f64>,
    pub anode_potential: Vec<f64>,
    /// ∂U/∂I, ∂φ⁻/∂I in V/A (R_out does not enter them directly).
    pub voltage_d_current: f64,
    pub anode_potential_d_current: f64,
}

/// Constants derived once from the parameter set.
#[derive(Clone, Debug)]
struct Derived {
    f: f64,
    r: f64,
    /// R/(α F) in V/K.
    rt_af: f64,
    cmax: [f64; 2],
    theta0: [f64; 2],
    theta100: [f64; 2],
    /// Pore-wall flux per ampere, mol/(m² s A): j⁻ = −I/(F a⁻ A L⁻), j⁺ = I/(F a⁺ A L⁺).
    j_per_a: [f64; 2],
    /// Butler–Volmer argument numerator per ampere, (A/m²)/A: ∓1/(2 a A L).
    x_per_a: [f64; 2],
    /// Film resistances R_f/(a L A) in Ω (negative includes the ageing multiplier).
    r_film: [f64; 2],
    /// Solid-phase ohmic resistance (L⁻/σ⁻ + L⁺/σ⁺)/(3A) in Ω (0 for an ideal matrix).
    r_solid: f64,
    /// Contact resistance R_c in Ω (in series, outside the electrodes).
    r_contact: f64,
    /// Electrolyte source (1 − t⁺) a j/ε per ampere in each region, mol/(m³ s A).
    ce_src_per_a: [f64; 3],
    /// (L⁻/2, L_s, L⁺/2)/(A ε^brug) in 1/m: V_cond = I Σ geom/κ(c̄).
    cond_geom: [f64; 3],
    one_minus_t: f64,
    /// Solid volume ε_s A L in m³ (lithium inventory).
    solid_volume: [f64; 2],
    r_in: f64,
    c_core: f64,
    c_surface: f64,
    /// Factor on the heat that reaches the core node (1: the model's own heat; an estimator
    /// carries it for the heat its model misses, [`Factor::Heat`]).
    heat_factor: f64,
    /// Entropic coefficient added to the positive OCP's, V/K: at its window's SOC-0 and
    /// SOC-100 stoichiometries, and the departures from the line between at 25 and 50 % SOC
    /// ([`Factor::PositiveEntropicLow`], [`Factor::PositiveEntropic25`]).
    added_entropic_v_per_k: [f64; 4],
    /// Its knots (θ⁺, V/K) where a departure is set ([`added_entropic_knots`]): built when a
    /// factor changes, not at each OCP evaluation.
    added_entropic_table: ([f64; 6], [f64; 6]),
    /// Negative electrode: surface area a⁻ in 1/m and volume L⁻ A in m³.
    a_neg: f64,
    volume_neg: f64,
    /// The SPMe's potential profile across the negative electrode (research §1.4, PyBaMM's
    /// composite SPMe): L⁻/(A σ⁻) in Ω m² / m² (0 for an ideal matrix) and L⁻/(A ε^brug) in 1/m.
    solid_geom_neg: f64,
    electrolyte_geom_neg: f64,
}

/// The SPMe + thermal model on one grid.
#[derive(Clone, Debug)]
pub struct Model {
    pub params: CellParameters,
    pub grid_spec: GridSpec,
    pub thermal_mode: ThermalMode,
    particles: [ParticleGrid; 2],
    electrolyte: ElectrolyteGrid,
    regions: [RegionGeometry; 3],
    d: Derived,
    layout: StateLayout,
    /// The side reactions' constants (None: no side reaction enabled).
    side: Option<side_reactions::SideDerived>,
    /// The SPMe's potential profile across the negative electrode.
    profile: side_reactions::Profile,
    /// The values [`Factor`]s scale, as built.
    nominal: Nominal,
}

/// A parameter an estimator or a fit may carry as a factor on the model's own value (those a
/// [`crate::mismatch::Mismatch`] scales, the fit's, and the heat an estimator's model may
/// have wrong).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Factor {
    /// Core-to-surface thermal resistance R_in.
    RIn,
    /// Core heat capacity C_c.
    CoreHeatCapacity,
    /// Surface heat capacity C_s.
    SurfaceHeatCapacity,
    /// Both electrodes' solid diffusivity D_s.
    SolidDiffusivity,
    /// Both electrodes' reaction rate constant k.
    RateConstant,
    /// Both electrodes' film resistance R_f.
    FilmResistance,
    /// One electrode's solid diffusivity D_s (negative, positive).
    NegativeSolidDiffusivity,
    PositiveSolidDiffusivity,
    /// One electrode's rate constant k (negative, positive).
    NegativeRateConstant,
    PositiveRateConstant,
    /// The electrolyte's salt diffusivity D_e and conductivity κ.
    ElectrolyteDiffusivity,
    ElectrolyteConductivity,
    /// The heat, I (U − U_H): not a cell parameter but the model's error in it (an
    /// overpotential or an entropic coefficient the model has wrong heats the cell
    /// differently), for an estimator to carry (the Monte Carlo does not draw it).
    Heat,
    /// An OCV offset, additive: a factor f shifts the positive OCP by ln f volts from the set's
    /// (so that a fit's ln θ is the offset in V, and f = 1 is the set itself).
    PositiveOcpShift,
    /// The contact resistance, additive: a factor f adds [`CONTACT_OHM_PER_LN`] × ln f Ω.
    ContactResistance,
    /// Factors on the activation energies E_a of the Arrhenius laws (the temperature
    /// dependence: a factor f makes a coefficient k_ref · exp(f E_a/R (1/T_ref − 1/T)), its
    /// value at T_ref kept): each electrode's rate constant and solid diffusivity, and the
    /// electrolyte's D_e and κ together.
    NegativeRateActivation,
    PositiveRateActivation,
    NegativeDiffusivityActivation,
    PositiveDiffusivityActivation,
    ElectrolyteActivation,
    /// An entropic coefficient ∂U⁺/∂T added to the positive OCP's, additive: a factor f adds
    /// [`ENTROPIC_V_PER_K_PER_LN`] × ln f V/K at the positive window's SOC-0 end (`Low`) or its
    /// SOC-100 end (`High`), linear in θ⁺ between (the reversible heat I T ∂U/∂T, and the OCV's
    /// own temperature dependence; φ⁻ does not move). A cell's data set rarely has one (the
    /// VTC5A's sources set it to 0, research §6): a fit can find it from the temperatures.
    PositiveEntropicLow,
    PositiveEntropicHigh,
    /// The same coefficient's departure from that line at 25 % and at 50 % SOC (additive as
    /// above): the line becomes piecewise linear through knots at 0, 25, 50 and 100 % SOC,
    /// which a graphite cell's coefficient needs — it changes sign in the first quarter of
    /// the window, where lithium fills graphite's dilute stage (Thomas & Newman 2003;
    /// inferred from the VTC5A's 1C surface temperatures, `examples/thermal_heat_split.rs`:
    /// −0.2 to −0.5 mV/K below 10 % SOC, +0.3 to +0.45 from 30 % on).
    PositiveEntropic25,
    PositiveEntropic50,
    /// The slope ∂H/∂T of the OCV's hysteresis ([`crate::params::Hysteresis`]), additive: a
    /// factor f adds [`HYSTERESIS_V_PER_K_PER_LN`] × ln f V/K to the set's (a set without one
    /// gets one with H_ref = 0): the voltage's own temperature dependence, which the
    /// reversible heat does not share.
    HysteresisSlope,
    /// The hysteresis' H_ref, additive: a factor f adds [`HYSTERESIS_V_PER_LN`] × ln f V to
    /// the set's (a set without one gets one with a zero slope).
    HysteresisRef,
    /// The Butler–Volmer charge-transfer coefficient α (both electrodes, in the symmetric
    /// form η = (RT/αF) asinh(j/2i₀)): how the overpotential grows with current and with T.
    ChargeTransfer,
}

/// V/K per unit of ln f for [`Factor::HysteresisSlope`] (0.1 mV/K, as the entropic ones).
pub const HYSTERESIS_V_PER_K_PER_LN: f64 = 1e-4;

/// V per unit of ln f for [`Factor::HysteresisRef`] (10 mV, a hysteresis' size).
pub const HYSTERESIS_V_PER_LN: f64 = 0.01;

/// Ω per unit of ln f for [`Factor::ContactResistance`] (a fit's ln θ in units of 10 mΩ).
pub const CONTACT_OHM_PER_LN: f64 = 0.01;

/// V/K per unit of ln f for [`Factor::PositiveEntropicLow`] and `High` (a fit's ln θ in units
/// of 0.1 mV/K, the size of measured full-cell coefficients).
pub const ENTROPIC_V_PER_K_PER_LN: f64 = 1e-4;

/// Reference temperature of an added entropic coefficient where the positive OCP has none of
/// its own, K: the VTC5A's OCPs are GITT fits at 20 °C (research §2.5), so there the OCV
/// stays the data's.
pub const ADDED_ENTROPIC_REFERENCE_K: f64 = 293.15;

impl Factor {
    /// Its name in settings and errors.
    pub fn name(self) -> &'static str {
        match self {
            Factor::RIn => "r_in",
            Factor::CoreHeatCapacity => "core_heat_capacity",
            Factor::SurfaceHeatCapacity => "surface_heat_capacity",
            Factor::SolidDiffusivity => "solid_diffusivity",
            Factor::RateConstant => "rate_constant",
            Factor::FilmResistance => "film_resistance",
            Factor::NegativeSolidDiffusivity => "negative_solid_diffusivity",
            Factor::PositiveSolidDiffusivity => "positive_solid_diffusivity",
            Factor::NegativeRateConstant => "negative_rate_constant",
            Factor::PositiveRateConstant => "positive_rate_constant",
            Factor::ElectrolyteDiffusivity => "electrolyte_diffusivity",
            Factor::ElectrolyteConductivity => "electrolyte_conductivity",
            Factor::PositiveOcpShift => "positive_ocp_shift",
            Factor::ContactResistance => "contact_resistance",
            Factor::Heat => "heat",
            Factor::NegativeRateActivation => "negative_rate_activation",
            Factor::PositiveRateActivation => "positive_rate_activation",
            Factor::NegativeDiffusivityActivation => "negative_diffusivity_activation",
            Factor::PositiveDiffusivityActivation => "positive_diffusivity_activation",
            Factor::ElectrolyteActivation => "electrolyte_activation",
            Factor::PositiveEntropicLow => "positive_entropic_low",
            Factor::PositiveEntropicHigh => "positive_entropic_high",
            Factor::PositiveEntropic25 => "positive_entropic_25",
            Factor::PositiveEntropic50 => "positive_entropic_50",
            Factor::HysteresisSlope => "hysteresis_slope",
            Factor::HysteresisRef => "hysteresis_ref",
            Factor::ChargeTransfer => "charge_transfer",
        }
    }

    pub const ALL: [Factor; 12] = [
        Factor::RIn,
        Factor::CoreHeatCapacity,
        Factor::SurfaceHeatCapacity,
        Factor::SolidDiffusivity,
        Factor::RateConstant,
        Factor::FilmResistance,
        Factor::NegativeSolidDiffusivity,
        Factor::PositiveSolidDiffusivity,
        Factor::NegativeRateConstant,
        Factor::PositiveRateConstant,
        Factor::ElectrolyteDiffusivity,
        Factor::ElectrolyteConductivity,
    ];
}

/// The model's own values of the [`Factor`] parameters.
#[derive(Clone, Copy, Debug)]
struct Nominal {
    r_in: f64,
    c_core: f64,
    c_surface: f64,
    ds_multiplier: [f64; 2],
    k_multiplier: [f64; 2],
    r_film: [f64; 2],
    /// The electrolyte's D_e and κ multipliers.
    electrolyte_multiplier: [f64; 2],
    /// The positive OCP's shift, V.
    positive_ocp_shift_v: f64,
    /// The contact resistance, Ω.
    r_contact: f64,
    /// Activation energies, J/mol: rate constants, solid diffusivities (negative, positive),
    /// the electrolyte's D_e and κ.
    ea_k: [f64; 2],
    ea_ds: [f64; 2],
    ea_electrolyte: [f64; 2],
    /// The set's hysteresis (a default, zero one where it has none).
    hysteresis: crate::params::Hysteresis,
    /// The charge-transfer coefficient α.
    alpha: f64,
}

/// Intermediate quantities at one (x, u), shared by the right-hand side, the Jacobian and the
/// outputs so that each is computed once.
#[derive(Clone, Debug, Default)]
pub struct Point {
    current_a: f64,
    t_core: f64,
    t_surface: f64,
    d_s: [CoefValue; 2],
    k: [CoefValue; 2],
    j: [f64; 2],
    css: [f64; 2],
    theta_heat: [f64; 2],
    ce_avg: [f64; 3],
    ce_b: [f64; 4],
    /// D_e's Arrhenius factor and its T-derivative (1, 0 for a tabulated D_e(c, T)).
    arr_de: (f64, f64),
    v: Partials,
    phi: Partials,
    /// The OCPs' parts at θ_ss, kept for the heat's potential when that is taken at the
    /// surface (PyBaMM form): the same table lookups are not made twice.
    ocp_surface: [OcpParts; 2],
    /// Enthalpic potential difference ΔU_H = ΔU − T ∂ΔU/∂T at the heat stoichiometries (the
    /// OCV itself without an entropic change) and dU_H,k/dθ_k: P = I (U − ΔU_H).
    uocv: f64,
    /// OCV at the heat stoichiometries and the core temperature, V (an output).
    ocv_at_t: f64,
    du_heat: [f64; 2],
    heat_w: f64,
    min_ce: f64,
    /// Negative film resistance in Ω: R_f plus the SEI film, and its slope per m of SEI.
    r_film_neg: f64,
    r_film_neg_d_sei: f64,
    /// SEI and plating rates (zero without them).
    side: side_reactions::SidePoint,
    /// κ(c̄_e⁻, T) in S/m with its c- and T-slopes, and the thermodynamic factor at c̄_e⁻
    /// with its slope (from the kinetics, for the potential profile).
    kappa_neg: [f64; 3],
    tf_neg: [f64; 2],
}

impl Model {
    /// Builds the model; errors name the bad parameter or grid field.
    pub fn new(
        params: CellParameters,
        grid_spec: GridSpec,
        thermal_mode: ThermalMode,
    ) -> Result<Self, crate::error::Error> {
        params.validate()?;
        grid_spec.validate()?;
        let scale = params.thickness_scale();
        let ln = params.negative.thickness_m * scale;
        let lp = params.positive.thickness_m * scale;
        let ls = params.separator.thickness_m;
        let area = params.electrode_area_m2;
        let f = params.constants.faraday_c_per_mol;
        let r = params.constants.gas_constant_j_per_mol_k;
        let neg = &params.negative;
        let pos = &params.positive;
        let a_n = 3.0 * neg.active_volume_fraction / neg.particle_radius_m;
        let a_p = 3.0 * pos.active_volume_fraction / pos.particle_radius_m;
        let brug = params.electrolyte.bruggeman_by_region();
        let tplus = params.electrolyte.transference_number;
        let regions = [
            RegionGeometry {
                thickness_m: ln,
                porosity: neg.porosity,
                bruggeman: brug[0],
                intervals: grid_spec.negative_intervals,
            },
            RegionGeometry {
                thickness_m: ls,
                porosity: params.separator.porosity,
                bruggeman: brug[1],
                intervals: grid_spec.separator_intervals,
            },
            RegionGeometry {
                thickness_m: lp,
                porosity: pos.porosity,
                bruggeman: brug[2],
                intervals: grid_spec.positive_intervals,
            },
        ];
        let j_per_a = [-1.0 / (f * a_n * area * ln), 1.0 / (f * a_p * area * lp)];
        let (r_in, c_core, c_surface) = match thermal_mode {
            ThermalMode::TwoNode => (
                params.thermal.r_in_k_per_w,
                params.thermal.core_heat_capacity_j_per_k,
                params.thermal.surface_heat_capacity_j_per_k,
            ),
            ThermalMode::Isothermal => (f64::INFINITY, f64::INFINITY, f64::INFINITY),
            ThermalMode::MeasuredSurface => (
                params.thermal.r_in_k_per_w,
                params.thermal.whole_cell_heat_capacity_j_per_k,
                f64::INFINITY,
            ),
        };
        let d = Derived {
            f,
            r,
            rt_af: r / (params.charge_transfer_coefficient * f),
            cmax: [
                neg.max_concentration_mol_per_m3,
                pos.max_concentration_mol_per_m3,
            ],
            theta0: [neg.stoichiometry_at_soc0, pos.stoichiometry_at_soc0],
            theta100: [neg.stoichiometry_at_soc100, pos.stoichiometry_at_soc100],
            j_per_a,
            x_per_a: [
                -1.0 / (2.0 * a_n * area * ln),
                1.0 / (2.0 * a_p * area * lp),
            ],
            r_film: [
                neg.film_resistance_ohm_m2 * params.ageing.film_resistance_multiplier
                    / (a_n * ln * area),
                pos.film_resistance_ohm_m2 / (a_p * lp * area),
            ],
            r_solid: [
                (neg.conductivity_s_per_m, ln),
                (pos.conductivity_s_per_m, lp),
            ]
            .iter()
            .map(|(s, l)| s.map(|s| l / s).unwrap_or(0.0))
            .sum::<f64>()
                / (3.0 * area),
            r_contact: params.contact_resistance_ohm,
            ce_src_per_a: [
                (1.0 - tplus) * a_n * j_per_a[0] / neg.porosity,
                0.0,
                (1.0 - tplus) * a_p * j_per_a[1] / pos.porosity,
            ],
            // electrode regions weigh L/2 in the TUM/Moura form and L/3 in PyBaMM's SPMe
            // (the x-average of the electrolyte potential across an electrode)
            cond_geom: {
                let w = match params.voltage_form {
                    VoltageForm::Tum => 0.5,
                    VoltageForm::Pybamm => 1.0 / 3.0,
                };
                [
                    ln * w / (area * regions[0].efficiency()),
                    ls / (area * regions[1].efficiency()),
                    lp * w / (area * regions[2].efficiency()),
                ]
            },
            one_minus_t: 1.0 - tplus,
            solid_volume: [
                neg.active_volume_fraction * area * ln,
                pos.active_volume_fraction * area * lp,
            ],
            r_in,
            c_core,
            c_surface,
            heat_factor: 1.0,
            added_entropic_v_per_k: [0.0; 4],
            added_entropic_table: ([0.0; 6], [0.0; 6]),
            a_neg: a_n,
            volume_neg: ln * area,
            solid_geom_neg: neg.conductivity_s_per_m.map_or(0.0, |s| ln / (area * s)),
            electrolyte_geom_neg: ln / (area * regions[0].efficiency()),
        };
        let particles = [
            ParticleGrid::new(
                grid_spec.scheme,
                grid_spec.radial_intervals,
                grid_spec.radial_growth,
                neg.particle_radius_m,
            ),
            ParticleGrid::new(
                grid_spec.scheme,
                grid_spec.radial_intervals,
                grid_spec.radial_growth,
                pos.particle_radius_m,
            ),
        ];
        let electrolyte = ElectrolyteGrid::new(grid_spec.scheme, regions);
        let sr = &params.side_reactions.enabled;
        let layout = StateLayout::new(
            [particles[0].n, particles[1].n],
            electrolyte.n,
            sr.sei,
            sr.plating,
        );
        let side = side_reactions::SideDerived::new(
            &params,
            d.a_neg,
            d.volume_neg,
            particles[0].src,
            &layout,
        );
        let profile = side_reactions::Profile::new(&electrolyte);
        // a value of each electrode, negative then positive
        let electrodes =
            |f: fn(&crate::params::Electrode) -> f64| [f(&params.negative), f(&params.positive)];
        let el = &params.electrolyte;
        let nominal = Nominal {
            r_in: d.r_in,
            c_core: d.c_core,
            c_surface: d.c_surface,
            ds_multiplier: electrodes(|e| e.diffusivity.multiplier),
            k_multiplier: electrodes(|e| e.rate_constant.multiplier),
            r_film: d.r_film,
            positive_ocp_shift_v: params.positive.ocp_shift_v,
            r_contact: d.r_contact,
            electrolyte_multiplier: [el.diffusivity.multiplier, el.conductivity.multiplier],
            ea_k: electrodes(|e| e.rate_constant.activation_energy_j_per_mol),
            ea_ds: electrodes(|e| e.diffusivity.activation_energy_j_per_mol),
            ea_electrolyte: [
                el.diffusivity.activation_energy_j_per_mol,
                el.conductivity.activation_energy_j_per_mol,
            ],
            hysteresis: params.hysteresis.unwrap_or_default(),
            alpha: params.charge_transfer_coefficient,
        };
        Ok(Self {
            params,
            grid_spec,
            thermal_mode,
            particles,
            electrolyte,
            regions,
            d,
            layout,
            side,
            profile,
            nominal,
        })
    }

    /// Sets parameter `f` to `factor` × the model's own value (as built). An estimator that
    /// carries the parameter as a state moves it; a controller predicting with the same model
    /// takes the estimate over.
    pub fn set_factor(&mut self, f: Factor, factor: f64) {
        let n = self.nominal;
        match f {
            Factor::RIn => {
                self.d.r_in = n.r_in * factor;
                self.params.thermal.r_in_k_per_w = self.d.r_in;
            }
            Factor::CoreHeatCapacity => self.d.c_core = n.c_core * factor,
            Factor::SurfaceHeatCapacity => self.d.c_surface = n.c_surface * factor,
            Factor::SolidDiffusivity => {
                self.params.negative.diffusivity.multiplier = n.ds_multiplier[0] * factor;
                self.params.positive.diffusivity.multiplier = n.ds_multiplier[1] * factor;
            }
            Factor::RateConstant => {
                self.params.negative.rate_constant.multiplier = n.k_multiplier[0] * factor;
                self.params.positive.rate_constant.multiplier = n.k_multiplier[1] * factor;
            }
            Factor::FilmResistance => {
                self.d.r_film = [n.r_film[0] * factor, n.r_film[1] * factor];
            }
            Factor::NegativeSolidDiffusivity => {
                self.params.negative.diffusivity.multiplier = n.ds_multiplier[0] * factor;
            }
            Factor::PositiveSolidDiffusivity => {
                self.params.positive.diffusivity.multiplier = n.ds_multiplier[1] * factor;
            }
            Factor::NegativeRateConstant => {
                self.params.negative.rate_constant.multiplier = n.k_multiplier[0] * factor;
            }
            Factor::PositiveRateConstant => {
                self.params.positive.rate_constant.multiplier = n.k_multiplier[1] * factor;
            }
            Factor::ElectrolyteDiffusivity => {
                self.params.electrolyte.diffusivity.multiplier =
                    n.electrolyte_multiplier[0] * factor;
            }
            Factor::ElectrolyteConductivity => {
                self.params.electrolyte.conductivity.multiplier =
                    n.electrolyte_multiplier[1] * factor;
            }
            Factor::PositiveOcpShift => {
                self.params.positive.ocp_shift_v = n.positive_ocp_shift_v + factor.ln();
            }
            Factor::ContactResistance => {
                self.d.r_contact = n.r_contact + CONTACT_OHM_PER_LN * factor.ln();
                self.params.contact_resistance_ohm = self.d.r_contact;
            }
            Factor::Heat => self.d.heat_factor = factor,
            // the set's own is in its OCP: the added one starts at 0 in every model
            Factor::PositiveEntropicLow
            | Factor::PositiveEntropicHigh
            | Factor::PositiveEntropic25
            | Factor::PositiveEntropic50 => {
                // [low, high, at 25 %, at 50 %], as `added_entropic_knots` takes them
                let k = match f {
                    Factor::PositiveEntropicLow => 0,
                    Factor::PositiveEntropicHigh => 1,
                    Factor::PositiveEntropic25 => 2,
                    _ => 3,
                };
                self.d.added_entropic_v_per_k[k] = ENTROPIC_V_PER_K_PER_LN * factor.ln();
                let knots =
                    added_entropic_knots(&self.params.positive, self.d.added_entropic_v_per_k);
                self.d.added_entropic_table = (knots.map(|k| k.0), knots.map(|k| k.1));
            }
            Factor::NegativeRateActivation => {
                self.params
                    .negative
                    .rate_constant
                    .activation_energy_j_per_mol = n.ea_k[0] * factor;
            }
            Factor::PositiveRateActivation => {
                self.params
                    .positive
                    .rate_constant
                    .activation_energy_j_per_mol = n.ea_k[1] * factor;
            }
            Factor::NegativeDiffusivityActivation => {
                self.params.negative.diffusivity.activation_energy_j_per_mol = n.ea_ds[0] * factor;
            }
            Factor::PositiveDiffusivityActivation => {
                self.params.positive.diffusivity.activation_energy_j_per_mol = n.ea_ds[1] * factor;
            }
            Factor::ElectrolyteActivation => {
                let e = &mut self.params.electrolyte;
                e.diffusivity.activation_energy_j_per_mol = n.ea_electrolyte[0] * factor;
                e.conductivity.activation_energy_j_per_mol = n.ea_electrolyte[1] * factor;
            }
            Factor::HysteresisSlope => {
                let h = self.params.hysteresis.get_or_insert(n.hysteresis);
                h.slope_v_per_k =
                    n.hysteresis.slope_v_per_k + HYSTERESIS_V_PER_K_PER_LN * factor.ln();
            }
            Factor::ChargeTransfer => {
                let alpha = n.alpha * factor;
                self.params.charge_transfer_coefficient = alpha;
                self.d.rt_af = self.d.r / (alpha * self.d.f);
            }
            Factor::HysteresisRef => {
                let h = self.params.hysteresis.get_or_insert(n.hysteresis);
                h.charge_v = n.hysteresis.charge_v + HYSTERESIS_V_PER_LN * factor.ln();
            }
        }
    }

    /// Number of states.
    pub fn n_states(&self) -> usize {
        self.layout.n
    }

    /// The state's named blocks.
    pub fn layout(&self) -> &StateLayout {
        &self.layout
    }

    /// Index of the core temperature in the state.
    pub fn core_index(&self) -> usize {
        self.layout.core
    }

    /// Index of the surface temperature in the state.
    pub fn surface_index(&self) -> usize {
        self.layout.surface
    }

    /// Rank of the Jacobian's low-rank part: one per particle (D_s(θ̄)), the temperature
    /// column, the heat row, and one per side-reaction rate (its gradient feeds the negative
    /// particle's surface row and the reaction's own state).
    pub fn jacobian_rank(&self) -> usize {
        4 + self.side.as_ref().map_or(0, |s| s.rank())
    }

    /// Usable capacity in A h (after capacity scaling and ageing).
    pub fn capacity_ah(&self) -> f64 {
        self.params.usable_capacity_ah()
    }

    fn block(&self, e: usize) -> std::ops::Range<usize> {
        self.layout.particles[e].clone()
    }

    /// Checks a state vector given from outside (a restored snapshot): its length, solid
    /// concentrations within (0, c_max], electrolyte concentrations > 0, temperatures in
    /// [`TEMPERATURE_RANGE_K`]. The error names the entry, its value and the range.
    pub fn check_state(&self, x: &[f64]) -> Result<(), crate::error::Invalid> {
        use crate::error::{in_range, num, Invalid};
        let n = self.layout.n;
        if x.len() != n {
            return Err(Invalid::new(
                "state x",
                format!("length {}", x.len()),
                format!("{n} for this cell and grid"),
            ));
        }
        for (e, name) in [(0, "negative particle"), (1, "positive particle")] {
            let cmax = self.d.cmax[e];
            for i in self.block(e) {
                let v = x[i];
                if !(v.is_finite() && v > 0.0 && v <= cmax) {
                    return Err(Invalid::number(
                        format!("state x[{i}] ({name} concentration, mol/m³)"),
                        v,
                        format!("(0, c_max = {}]", num(cmax)),
                    ));
                }
            }
        }
        for i in self.ce_range() {
            let v = x[i];
            if !(v.is_finite() && v > 0.0 && v <= 1e5) {
                return Err(Invalid::number(
                    format!("state x[{i}] (electrolyte concentration, mol/m³)"),
                    v,
                    "(0, 1e5]",
                ));
            }
        }
        if let Some(s) = &self.side {
            s.check_state(&self.layout, x)?;
        }
        let t = TEMPERATURE_RANGE_K;
        for (i, name) in [(self.layout.core, "core"), (self.layout.surface, "surface")] {
            in_range(
                &format!("state x[{i}] ({name} temperature, K)"),
                x[i],
                *t.start(),
                *t.end(),
            )?;
        }
        Ok(())
    }

    fn ce_range(&self) -> std::ops::Range<usize> {
        self.layout.electrolyte.clone()
    }

    /// Projects a state onto the model's range (a Kalman correction is linear and may step
    /// past it): solid stoichiometries into [0.001, 0.999], electrolyte ≥ 1 mol/m³, side-reaction
    /// inventories ≥ 0, temperatures into [`TEMPERATURE_RANGE_K`]. Bounds chosen here: inside
    /// the range `check_state` accepts, away from the OCP curves' singular ends.
    pub fn clamp_state(&self, x: &mut [f64]) {
        for e in 0..2 {
            let c = self.d.cmax[e];
            for v in &mut x[self.block(e)] {
                *v = v.clamp(1e-3 * c, 0.999 * c);
            }
        }
        for v in &mut x[self.ce_range()] {
            *v = v.max(1.0);
        }
        for v in &mut x[self.layout.side()] {
            *v = v.max(0.0);
        }
        let t = TEMPERATURE_RANGE_K;
        for i in [self.layout.core, self.layout.surface] {
            x[i] = x[i].clamp(*t.start(), *t.end());
        }
    }

    /// Uniform state at a given SOC (fraction) and temperature (K), electrolyte at rest
    /// (TUM `init_SOC.m`: stoichiometries interpolated linearly between the balancing points).
    pub fn initial_state(
        &self,
        soc: f64,
        temperature_k: f64,
    ) -> Result<Vec<f64>, crate::error::Invalid> {
        crate::error::in_range("soc_start", soc, 0.0, 1.0)?;
        let t = TEMPERATURE_RANGE_K;
        crate::error::in_range("initial_temperature_k", temperature_k, *t.start(), *t.end())?;
        let mut x = vec![0.0; self.layout.n];
        let electrodes = [&self.params.negative, &self.params.positive];
        for e in 0..2 {
            let c = electrodes[e].stoichiometry_at_soc(soc) * self.d.cmax[e];
            x[self.block(e)].iter_mut().for_each(|v| *v = c);
        }
        let ce0 = self.params.electrolyte.initial_concentration_mol_per_m3;
        x[self.ce_range()].iter_mut().for_each(|v| *v = ce0);
        if let Some(s) = &self.side {
            s.initial_state(&self.layout, &mut x);
        }
        x[self.layout.core] = temperature_k;
        x[self.layout.surface] = temperature_k;
        Ok(x)
    }

    /// ∂x₀/∂Δθ of [`Model::initial_state`] for a shift Δθ of electrode `e`'s stoichiometry
    /// window (both ends; 0 negative, 1 positive): its particle starts uniform at
    /// c_max (θ₀ + Δθ + (θ₁₀₀ − θ₀) SOC), so every node moves by c_max, whatever the SOC.
    pub fn initial_state_window_tangent(&self, e: usize) -> Vec<f64> {
        let mut d = vec![0.0; self.layout.n];
        d[self.block(e)]
            .iter_mut()
            .for_each(|v| *v = self.d.cmax[e]);
        d
    }

    /// Evaluates the intermediates at (x, u).
    pub fn point(&self, x: &[f64], u: &Inputs) -> Point {
        let d = &self.d;
        let p = &self.params;
        let t = x[self.layout.core];
        let mut pt = Point {
            current_a: u.current_a,
            t_core: t,
            t_surface: x[self.layout.surface],
            ..Default::default()
        };
        let electrodes = [&p.negative, &p.positive];
        for e in 0..2 {
            let g = &self.particles[e];
            let c = &x[self.block(e)];
            let th_kin = ParticleGrid::dot(&g.bulk_kin, c) / d.cmax[e];
            pt.d_s[e] = electrodes[e].diffusivity.eval(th_kin, t, d.r);
            pt.k[e] = electrodes[e].rate_constant.eval(th_kin, t, d.r);
            pt.j[e] = d.j_per_a[e] * u.current_a;
            pt.css[e] = g.surface_linear(c) + g.surf_j * pt.j[e] / pt.d_s[e].value;
            pt.theta_heat[e] =
                (ParticleGrid::dot(&g.bulk_heat, c) + g.bulk_heat_ss * pt.css[e]) / d.cmax[e];
        }
        let ce = &x[self.ce_range()];
        let mut min_ce = ce.iter().cloned().fold(f64::INFINITY, f64::min);
        for k in 0..3 {
            pt.ce_avg[k] = ParticleGrid::dot(&self.electrolyte.averages[k], ce);
        }
        for b in 0..4 {
            pt.ce_b[b] = ElectrolyteGrid::combo(&self.electrolyte.boundaries[b], ce);
            min_ce = min_ce.min(pt.ce_b[b]);
        }
        pt.min_ce = min_ce;
        pt.arr_de = match p.electrolyte.diffusivity.at(t, d.r) {
            PropertyAt::Separable { arr, darr, .. } => (arr, darr),
            PropertyAt::Tables { .. } => (1.0, 0.0),
        };
        pt.r_film_neg = d.r_film[0];
        if let Some(s) = &self.side {
            let (r, dr) = s.film_resistance_ohm(&self.layout, x);
            pt.r_film_neg += r;
            pt.r_film_neg_d_sei = dr;
        }
        self.electrochemistry(&mut pt);
        // heat P = I (U − U_OCV): U_OCV at the bulk stoichiometry (TUM, paper eq. 4), or at the
        // surface (PyBaMM's heat: the concentration gradient's energy is not heat yet)
        let th_ocv: [f64; 2] = match p.voltage_form {
            VoltageForm::Tum => pt.theta_heat,
            VoltageForm::Pybamm => [pt.css[0] / d.cmax[0], pt.css[1] / d.cmax[1]],
        };
        let parts = match p.voltage_form {
            VoltageForm::Tum => [self.ocp_parts(0, th_ocv[0]), self.ocp_parts(1, th_ocv[1])],
            VoltageForm::Pybamm => pt.ocp_surface,
        };
        let [(un, dun), (up, dup)] = parts.map(|q| q.enthalpic());
        pt.uocv = up - un;
        pt.ocv_at_t = parts[1].at(t).0 - parts[0].at(t).0;
        pt.du_heat = [clip_slope(th_ocv[0], dun), clip_slope(th_ocv[1], dup)];
        pt.heat_w = u.current_a * (pt.v.value - pt.uocv);
        if let Some(s) = &self.side {
            pt.side = s.rates(self, x, &pt);
        }
        pt
    }

    /// D_e at the point's temperature as a function of c (its Arrhenius factor from the point).
    fn de_at(&self, pt: &Point) -> PropertyAt<'_> {
        let de = &self.params.electrolyte.diffusivity;
        match &de.temperature_tables {
            None => PropertyAt::Separable {
                f: &de.function,
                arr: pt.arr_de.0,
                darr: pt.arr_de.1,
            },
            // the tables with the property's multiplier
            Some(_) => de.at(pt.t_core, self.d.r),
        }
    }

    /// Right-hand side dx/dt = f(x, u) given the precomputed point: each submodel fills its
    /// rows (the side reactions also take their share of the negative particle's flux).
    pub fn rhs(&self, x: &[f64], u: &Inputs, ramp: &Ramp, pt: &Point, out: &mut [f64]) {
        self.transport_rhs(x, u, pt, out);
        if let Some(s) = &self.side {
            s.rhs(self, x, pt, out);
        }
        self.thermal_rhs(u, ramp, pt, out);
    }

    /// Exact Jacobians ∂f/∂x (structured: band + low rank) and ∂f/∂u = [∂f/∂I, ∂f/∂R_out].
    pub fn jacobian(
        &self,
        x: &[f64],
        u: &Inputs,
        pt: &Point,
        jac: &mut BandedLowRank,
        fu: &mut [Vec<f64>; 2],
    ) {
        let n = self.layout.n;
        let rank = self.jacobian_rank();
        if jac.n != n || jac.low_rank.len() != rank {
            *jac = BandedLowRank::zeros(n, rank);
        } else {
            jac.clear();
        }
        if jac.blocks.len() <= 1 || jac.blocks != self.layout.band_blocks() {
            jac.blocks = self.layout.band_blocks();
            jac.supports = self.low_rank_supports();
        }
        for f in fu.iter_mut() {
            f.clear();
            f.resize(n, 0.0);
        }
        self.transport_jacobian(x, pt, jac, fu);
        if let Some(s) = &self.side {
            s.jacobian(self, x, pt, jac, fu);
        }
        self.thermal_jacobian(u, pt, jac, fu);
    }

    /// Supports of the low-rank terms: each particle's rank-1 term in its block, the
    /// temperature column (every state's Arrhenius factors) and the heat row (from every
    /// state), then the side reactions' terms.
    fn low_rank_supports(&self) -> Vec<Option<[(usize, usize); 2]>> {
        let (b0, b1) = (self.block(0), self.block(1));
        let ic = self.layout.core;
        let mut s = vec![
            Some([(b0.start, b0.end), (b0.start, b0.end)]),
            Some([(b1.start, b1.end), (b1.start, b1.end)]),
            Some([(0, ic), (ic, ic + 1)]),
            Some([(ic, ic + 1), (0, ic)]),
        ];
        if let Some(side) = &self.side {
            s.extend(side.supports(&self.layout));
        }
        s
    }

    /// Adds the ageing of cycles that were not simulated to a state: `sei_m` of SEI
    /// thickness and `dead_mol_per_m3` of dead lithium, their lithium taken from the negative
    /// particle (lithium conserved). Zero for reactions that are off; an error when the
    /// particle would run out of lithium.
    pub fn add_ageing(
        &self,
        x: &mut [f64],
        sei_m: f64,
        dead_mol_per_m3: f64,
    ) -> Result<(), crate::error::Invalid> {
        // the inventory a uniform shift of the particle's concentrations moves, m³ (the
        // heat-bulk weights and the surface extrapolation they include: exact in both schemes)
        let g = &self.particles[0];
        let weight = g.bulk_heat.iter().sum::<f64>() + g.bulk_heat_ss * (g.surf[0] + g.surf[1]);
        match &self.side {
            Some(s) => s.add_ageing(
                &self.layout,
                x,
                sei_m,
                dead_mol_per_m3,
                self.d.solid_volume[0] * weight,
                self.d.cmax[0],
            ),
            None => Ok(()),
        }
    }

    /// Per-state absolute tolerance scale (concentrations vs temperatures).
    pub fn state_scale(&self) -> Vec<f64> {
        let mut s = vec![0.0; self.layout.n];
        for e in 0..2 {
            s[self.block(e)]
                .iter_mut()
                .for_each(|v| *v = self.d.cmax[e]);
        }
        let ce0 = self.params.electrolyte.initial_concentration_mol_per_m3;
        s[self.ce_range()].iter_mut().for_each(|v| *v = ce0);
        if let Some(side) = &self.side {
            side.state_scale(&self.layout, &mut s);
        }
        s[self.layout.core] = 300.0;
        s[self.layout.surface] = 300.0;
        s
    }
}

#[cfg(test)]
mod tests;
