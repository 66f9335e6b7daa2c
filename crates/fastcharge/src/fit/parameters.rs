//! What a fit can move: multipliers on the cell's own parameters and the test chamber's outer
//! thermal resistance, each with bounds.

use crate::error::{in_range, Invalid};
use crate::model::{
    Factor, ADDED_ENTROPIC_REFERENCE_K, CONTACT_OHM_PER_LN, ENTROPIC_V_PER_K_PER_LN,
    HYSTERESIS_V_PER_K_PER_LN, HYSTERESIS_V_PER_LN,
};
use crate::params::{CellParameters, HYSTERESIS_CHECKED_K, HYSTERESIS_MAX_V};
use serde::{Deserialize, Serialize};

/// The largest H_ref a fit gives a cell, V (a gap beyond that is not a hysteresis).
const HYSTERESIS_FIT_MAX_V: f64 = 0.1;

/// The largest move of a fitted hysteresis slope from the cell's, V/K.
const HYSTERESIS_SLOPE_MOVE: f64 = 1e-3;

/// A fitted quantity. Cell parameters are fitted as multipliers on the starting set's values
/// (the same ones [`Mismatch`] scales); the chamber's R_out is the test's, in K/W.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FitParameter {
    /// Core-to-surface thermal resistance R_in (multiplier).
    RIn,
    /// Core heat capacity C_c (multiplier).
    CoreHeatCapacity,
    /// Surface heat capacity C_s (multiplier).
    SurfaceHeatCapacity,
    /// The test chamber's outer resistance R_out, K/W (not a cell parameter: reported, and
    /// used to validate, but not written into the fitted cell).
    ChamberROut,
    /// Both electrodes' solid diffusivity D_s (multiplier).
    SolidDiffusivity,
    /// Both electrodes' reaction rate constant k (multiplier).
    RateConstant,
    /// Both electrodes' film resistance R_f (multiplier).
    FilmResistance,
    /// One electrode's solid diffusivity D_s (multiplier).
    NegativeSolidDiffusivity,
    PositiveSolidDiffusivity,
    /// One electrode's rate constant k (multiplier).
    NegativeRateConstant,
    PositiveRateConstant,
    /// The electrolyte's salt diffusivity D_e and conductivity κ (multipliers).
    ElectrolyteDiffusivity,
    ElectrolyteConductivity,
    /// An offset of the open-circuit voltage, V (the positive OCP shifted; the anode potential
    /// is not moved). Fitted as θ = e^offset so that ln θ is the offset itself: the fit's
    /// sensitivities, intervals and correlations, all in ln θ, are then in volts; reported in V.
    OcvOffset,
    /// A contact resistance in series, Ω, within [0, 50 mΩ] (θ = e^{R_c/10 mΩ}, as the
    /// offset). Not in the `electrochemical` set: the terminal voltage cannot tell it from the
    /// film resistance (both are constant resistances in series; only φ⁻ differs).
    ContactResistance,
    /// A shift Δθ of the negative electrode's stoichiometry window (both ends, so its width —
    /// and the capacity scaling — stays): where the cell's 0 % SOC sits on the graphite's OCP,
    /// the electrodes' balancing that a loss of lithium moves. Fitted as θ = e^{Δθ/0.01}
    /// ([`WINDOW_PER_LN`]); it enters only the initial state (the charges start at 0 % SOC).
    NegativeWindowShift,
    /// The same for the positive electrode's window.
    PositiveWindowShift,
    /// Multipliers on the activation energies E_a of each electrode's rate constant and solid
    /// diffusivity and of the electrolyte's D_e and κ (together): how the kinetics and the
    /// transport follow the temperature, each one's value at its reference temperature kept.
    /// The other multipliers scale a coefficient at every temperature alike; charges from
    /// −10 to 50 °C speak to these.
    NegativeRateActivation,
    PositiveRateActivation,
    NegativeDiffusivityActivation,
    PositiveDiffusivityActivation,
    ElectrolyteActivation,
    /// The chamber's temperature relative to the first surface reading, K (θ = e^{ΔT/1 K},
    /// within ±5 K; the test's, not the cell's). The cell starts at its first reading; a cell
    /// that has not settled to the chamber since the discharge before it (or a chamber off
    /// its set point) starts away from the ambient it then relaxes to.
    ChamberOffset,
    /// An entropic coefficient ∂U/∂T of the cell's OCV (reported in mV/K) at 0 % SOC (`Low`)
    /// and at 100 % (`High`), linear in the positive stoichiometry between (put on the
    /// positive OCP, so φ⁻ does not move; θ = e^{∂U/∂T / 0.1 mV/K}, within ±1 mV/K). It is the
    /// reversible heat I T ∂U/∂T, which the temperatures see (it grows as I where the
    /// overpotential's heat grows as I², and at 1C the two can be alike), and the OCV's move
    /// with temperature, (T − T_ref) ∂U/∂T with T_ref = 20 °C, which the voltage sees. For a
    /// cell whose positive OCP has no entropic change of its own, with a modelled or split surface.
    EntropicLow,
    EntropicHigh,
    /// The coefficient's departure from that line at 25 % and at 50 % SOC (mV/K, the same
    /// θ and bounds): piecewise linear through 0, 25, 50 and 100 % SOC. A graphite cell's
    /// coefficient changes sign in the first quarter of its window (inferred from the VTC5A's
    /// 1C surface temperatures: `examples/thermal_heat_split.rs`), which one line cannot follow.
    Entropic25,
    Entropic50,
    /// The slope ∂H/∂T of the OCV's hysteresis (mV/K, θ = e^{∂H/∂T / 0.1 mV/K}, within
    /// ±1 mV/K and as far as keeps the cell's within ±5 mV/K; [`crate::params::Hysteresis`]),
    /// added to the cell's: the voltage's own move with temperature, dissipated, which the
    /// reversible heat does not share. Not in `all`.
    HysteresisSlope,
    /// The hysteresis' H_ref at its reference temperature, V, added to the cell's (θ =
    /// e^{ΔH/10 mV}; the cell's within [0, 0.1 V]). On charges alone it is the OCV offset's
    /// twin but where H(T) reaches 0 and is held there. Not in `all`.
    HysteresisRef,
    /// The charge-transfer coefficient α of both electrodes (multiplier, within [0.5, 1.6]:
    /// α from 0.25 to 0.8 on a set's 0.5; narrower where the cell's α would leave [0.05,
    /// 0.95]). Not in `all`.
    ChargeTransfer,
}

/// K per unit of ln θ for the chamber offset (a fit's ln θ in kelvin).
pub const CHAMBER_K_PER_LN: f64 = 1.0;

/// Stoichiometry per unit of ln θ for the window shifts (a fit's ln θ in units of 0.01).
pub const WINDOW_PER_LN: f64 = 0.01;

/// Largest window shift a fit tries by default, either way (stoichiometry).
const WINDOW_SHIFT_MAX: f64 = 0.05;

/// How close to empty or full a shifted window may come (stoichiometry): an OCP has no
/// value at θ = 0 or 1, and the model's check stops a particle there.
const WINDOW_EDGE: f64 = 0.001;

/// How a fitted quantity enters a simulated charge.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Enters {
    /// Through the model's equations ([`crate::Model::set_factor`]).
    Model(Factor),
    /// Through the inputs: the chamber's R_out.
    ChamberROut,
    /// Through the inputs: the chamber's temperature ([`CHAMBER_K_PER_LN`] K per ln θ).
    ChamberOffset,
    /// Through the initial state only: electrode 0 (negative) or 1's stoichiometry window.
    InitialWindow(usize),
}

impl FitParameter {
    pub const ALL: [FitParameter; 30] = [
        FitParameter::RIn,
        FitParameter::CoreHeatCapacity,
        FitParameter::SurfaceHeatCapacity,
        FitParameter::ChamberROut,
        FitParameter::SolidDiffusivity,
        FitParameter::RateConstant,
        FitParameter::FilmResistance,
        FitParameter::NegativeSolidDiffusivity,
        FitParameter::PositiveSolidDiffusivity,
        FitParameter::NegativeRateConstant,
        FitParameter::PositiveRateConstant,
        FitParameter::ElectrolyteDiffusivity,
        FitParameter::ElectrolyteConductivity,
        FitParameter::OcvOffset,
        FitParameter::ContactResistance,
        FitParameter::NegativeWindowShift,
        FitParameter::PositiveWindowShift,
        FitParameter::NegativeRateActivation,
        FitParameter::PositiveRateActivation,
        FitParameter::NegativeDiffusivityActivation,
        FitParameter::PositiveDiffusivityActivation,
        FitParameter::ElectrolyteActivation,
        FitParameter::ChamberOffset,
        FitParameter::EntropicLow,
        FitParameter::EntropicHigh,
        FitParameter::Entropic25,
        FitParameter::Entropic50,
        FitParameter::HysteresisSlope,
        FitParameter::HysteresisRef,
        FitParameter::ChargeTransfer,
    ];

    /// The OCV's hysteresis: its size at the reference temperature and its slope.
    pub const HYSTERESIS: [FitParameter; 2] =
        [FitParameter::HysteresisRef, FitParameter::HysteresisSlope];

    /// The reversible heat: the OCV's entropic coefficient at both ends of the window and its
    /// departures from the line between at 25 and 50 % SOC.
    pub const ENTROPIC: [FitParameter; 4] = [
        FitParameter::EntropicLow,
        FitParameter::EntropicHigh,
        FitParameter::Entropic25,
        FitParameter::Entropic50,
    ];

    /// One of [`Self::ENTROPIC`].
    pub fn is_entropic(self) -> bool {
        Self::ENTROPIC.contains(&self)
    }

    /// V/K per unit of ln θ of a temperature coefficient (an entropic one, the hysteresis'
    /// slope), reported in mV/K; `None` for the others.
    fn v_per_k_per_ln(self) -> Option<f64> {
        if self.is_entropic() {
            Some(ENTROPIC_V_PER_K_PER_LN)
        } else if self == FitParameter::HysteresisSlope {
            Some(HYSTERESIS_V_PER_K_PER_LN)
        } else {
            None
        }
    }

    /// The temperature dependence: the activation energies' multipliers.
    pub const ARRHENIUS: [FitParameter; 5] = [
        FitParameter::NegativeRateActivation,
        FitParameter::PositiveRateActivation,
        FitParameter::NegativeDiffusivityActivation,
        FitParameter::PositiveDiffusivityActivation,
        FitParameter::ElectrolyteActivation,
    ];

    /// The electrodes' balancing: both windows' shifts.
    pub const BALANCING: [FitParameter; 2] = [
        FitParameter::NegativeWindowShift,
        FitParameter::PositiveWindowShift,
    ];

    /// The thermal set: what the surface temperature can speak to.
    pub const THERMAL: [FitParameter; 4] = [
        FitParameter::RIn,
        FitParameter::CoreHeatCapacity,
        FitParameter::SurfaceHeatCapacity,
        FitParameter::ChamberROut,
    ];

    /// The electrochemical multipliers, electrode by electrode, and the OCV offset.
    pub const ELECTROCHEMICAL: [FitParameter; 8] = [
        FitParameter::NegativeSolidDiffusivity,
        FitParameter::PositiveSolidDiffusivity,
        FitParameter::NegativeRateConstant,
        FitParameter::PositiveRateConstant,
        FitParameter::FilmResistance,
        FitParameter::ElectrolyteDiffusivity,
        FitParameter::ElectrolyteConductivity,
        FitParameter::OcvOffset,
    ];

    pub fn name(self) -> &'static str {
        match self {
            FitParameter::RIn => "r_in",
            FitParameter::CoreHeatCapacity => "c_core",
            FitParameter::SurfaceHeatCapacity => "c_surface",
            FitParameter::ChamberROut => "r_out_chamber",
            FitParameter::SolidDiffusivity => "d_s",
            FitParameter::RateConstant => "k",
            FitParameter::FilmResistance => "r_film",
            FitParameter::NegativeSolidDiffusivity => "d_s_neg",
            FitParameter::PositiveSolidDiffusivity => "d_s_pos",
            FitParameter::NegativeRateConstant => "k_neg",
            FitParameter::PositiveRateConstant => "k_pos",
            FitParameter::ElectrolyteDiffusivity => "d_e",
            FitParameter::ElectrolyteConductivity => "kappa",
            FitParameter::OcvOffset => "ocv_offset",
            FitParameter::ContactResistance => "r_contact",
            FitParameter::NegativeWindowShift => "window_neg",
            FitParameter::PositiveWindowShift => "window_pos",
            FitParameter::NegativeRateActivation => "ea_k_neg",
            FitParameter::PositiveRateActivation => "ea_k_pos",
            FitParameter::NegativeDiffusivityActivation => "ea_d_s_neg",
            FitParameter::PositiveDiffusivityActivation => "ea_d_s_pos",
            FitParameter::ElectrolyteActivation => "ea_electrolyte",
            FitParameter::ChamberOffset => "chamber_offset",
            FitParameter::EntropicLow => "entropic_low",
            FitParameter::EntropicHigh => "entropic_high",
            FitParameter::Entropic25 => "entropic_25",
            FitParameter::Entropic50 => "entropic_50",
            FitParameter::HysteresisSlope => "hysteresis_slope",
            FitParameter::HysteresisRef => "hysteresis_ref",
            FitParameter::ChargeTransfer => "alpha",
        }
    }

    /// What the fitted value is: a multiplier, K/W for the chamber, V for the OCV offset, Ω
    /// for the contact resistance, a stoichiometry for a window shift, mV/K for an entropic
    /// coefficient or the hysteresis' slope.
    pub fn unit(self) -> &'static str {
        if self.v_per_k_per_ln().is_some() {
            return "mV/K";
        }
        match self {
            FitParameter::ChamberROut => "K/W",
            FitParameter::ChamberOffset => "K",
            FitParameter::OcvOffset | FitParameter::HysteresisRef => "V",
            FitParameter::ContactResistance => "Ω",
            FitParameter::NegativeWindowShift | FitParameter::PositiveWindowShift => {
                "stoichiometry"
            }
            _ => "×",
        }
    }

    /// The value as reported, from the fit's θ: θ itself, or ln θ for the offset (V).
    pub fn reported(self, theta: f64) -> f64 {
        if let Some(s) = self.v_per_k_per_ln() {
            // in mV/K, the size of measured coefficients (written to the cell in V/K)
            return (1e3 * s * theta.ln() * 1e12).round() / 1e12;
        }
        match self {
            // to 1e-12 V: ln(e^0.05) is 0.05000000000000007
            FitParameter::OcvOffset => (theta.ln() * 1e12).round() / 1e12,
            FitParameter::HysteresisRef => (HYSTERESIS_V_PER_LN * theta.ln() * 1e12).round() / 1e12,
            FitParameter::ContactResistance => {
                (CONTACT_OHM_PER_LN * theta.ln() * 1e12).round() / 1e12
            }
            FitParameter::NegativeWindowShift | FitParameter::PositiveWindowShift => {
                (WINDOW_PER_LN * theta.ln() * 1e12).round() / 1e12
            }
            FitParameter::ChamberOffset => (CHAMBER_K_PER_LN * theta.ln() * 1e12).round() / 1e12,
            _ => theta,
        }
    }

    /// The move of ln θ the identifiability verdict tries: 10 % for a multiplier, 10 mV for
    /// the offset, 1 mΩ for the contact resistance, 0.01 for a window shift, 0.5 K for the
    /// chamber's offset.
    pub fn verdict_step(self) -> f64 {
        if let Some(s) = self.v_per_k_per_ln() {
            return 0.1e-3 / s;
        }
        match self {
            FitParameter::ChamberOffset => 0.5 / CHAMBER_K_PER_LN,
            FitParameter::OcvOffset => 0.01,
            FitParameter::HysteresisRef => 0.01 / HYSTERESIS_V_PER_LN,
            FitParameter::ContactResistance => 1e-3 / CONTACT_OHM_PER_LN,
            FitParameter::NegativeWindowShift | FitParameter::PositiveWindowShift => {
                0.01 / WINDOW_PER_LN
            }
            _ => 1.1f64.ln(),
        }
    }

    /// [`Self::verdict_step`] in words, for reports.
    pub fn verdict_move(self) -> &'static str {
        if self.v_per_k_per_ln().is_some() {
            return "0.1 mV/K";
        }
        match self {
            FitParameter::OcvOffset | FitParameter::HysteresisRef => "10 mV",
            FitParameter::ContactResistance => "1 mΩ",
            FitParameter::NegativeWindowShift | FitParameter::PositiveWindowShift => "0.01",
            FitParameter::ChamberOffset => "0.5 K",
            _ => "10 %",
        }
    }

    /// How it enters a simulated charge.
    pub fn enters(self) -> Enters {
        let f = match self {
            FitParameter::ChamberROut => return Enters::ChamberROut,
            FitParameter::ChamberOffset => return Enters::ChamberOffset,
            FitParameter::NegativeWindowShift => return Enters::InitialWindow(0),
            FitParameter::PositiveWindowShift => return Enters::InitialWindow(1),
            FitParameter::RIn => Factor::RIn,
            FitParameter::CoreHeatCapacity => Factor::CoreHeatCapacity,
            FitParameter::SurfaceHeatCapacity => Factor::SurfaceHeatCapacity,
            FitParameter::SolidDiffusivity => Factor::SolidDiffusivity,
            FitParameter::RateConstant => Factor::RateConstant,
            FitParameter::FilmResistance => Factor::FilmResistance,
            FitParameter::NegativeSolidDiffusivity => Factor::NegativeSolidDiffusivity,
            FitParameter::PositiveSolidDiffusivity => Factor::PositiveSolidDiffusivity,
            FitParameter::NegativeRateConstant => Factor::NegativeRateConstant,
            FitParameter::PositiveRateConstant => Factor::PositiveRateConstant,
            FitParameter::ElectrolyteDiffusivity => Factor::ElectrolyteDiffusivity,
            FitParameter::ElectrolyteConductivity => Factor::ElectrolyteConductivity,
            FitParameter::OcvOffset => Factor::PositiveOcpShift,
            FitParameter::ContactResistance => Factor::ContactResistance,
            FitParameter::NegativeRateActivation => Factor::NegativeRateActivation,
            FitParameter::PositiveRateActivation => Factor::PositiveRateActivation,
            FitParameter::NegativeDiffusivityActivation => Factor::NegativeDiffusivityActivation,
            FitParameter::PositiveDiffusivityActivation => Factor::PositiveDiffusivityActivation,
            FitParameter::ElectrolyteActivation => Factor::ElectrolyteActivation,
            FitParameter::EntropicLow => Factor::PositiveEntropicLow,
            FitParameter::EntropicHigh => Factor::PositiveEntropicHigh,
            FitParameter::Entropic25 => Factor::PositiveEntropic25,
            FitParameter::Entropic50 => Factor::PositiveEntropic50,
            FitParameter::HysteresisSlope => Factor::HysteresisSlope,
            FitParameter::HysteresisRef => Factor::HysteresisRef,
            FitParameter::ChargeTransfer => Factor::ChargeTransfer,
        };
        Enters::Model(f)
    }

    /// Default bounds: multipliers within [1/4, 4] (k, D_s within [1/10, 10], activation
    /// energies within [1/10, 4]: 0 would be no temperature dependence at all); the chamber's
    /// R_out within [1, 50] K/W (forced air to still air around an 18650); the OCV offset
    /// within ±50 mV (as θ = e^offset); a window shift within ±0.05 and as far as keeps the
    /// window inside [0.001, 0.999] (as θ = e^{Δθ/0.01}); the hysteresis as
    /// [`hysteresis_bounds`] keeps the cell valid; a temperature coefficient within ±1 mV/K.
    pub fn default_bounds(self, cell: &CellParameters) -> (f64, f64) {
        if let Some(b) = hysteresis_bounds(self, cell) {
            return b;
        }
        if let Some(s) = self.v_per_k_per_ln() {
            let w = 1e-3 / s;
            return ((-w).exp(), w.exp());
        }
        match self {
            FitParameter::ChamberROut => (1.0, 50.0),
            // and as far as keeps the cell's α within the allowed [0.05, 0.95]
            FitParameter::ChargeTransfer => {
                let a = cell.charge_transfer_coefficient;
                ((0.05 / a).clamp(0.5, 1.0), (0.95 / a).clamp(1.0, 1.6))
            }
            FitParameter::ChamberOffset => ((-5.0f64).exp(), 5.0f64.exp()),
            FitParameter::OcvOffset => ((-0.05f64).exp(), 0.05f64.exp()),
            FitParameter::ContactResistance => (1.0, (0.05 / CONTACT_OHM_PER_LN).exp()),
            FitParameter::NegativeWindowShift | FitParameter::PositiveWindowShift => {
                let e = if self == FitParameter::NegativeWindowShift {
                    &cell.negative
                } else {
                    &cell.positive
                };
                let lo = e.stoichiometry_at_soc0.min(e.stoichiometry_at_soc100);
                let hi = e.stoichiometry_at_soc0.max(e.stoichiometry_at_soc100);
                let down = (lo - WINDOW_EDGE).clamp(0.0, WINDOW_SHIFT_MAX);
                let up = (1.0 - WINDOW_EDGE - hi).clamp(0.0, WINDOW_SHIFT_MAX);
                ((-down / WINDOW_PER_LN).exp(), (up / WINDOW_PER_LN).exp())
            }
            FitParameter::SolidDiffusivity
            | FitParameter::RateConstant
            | FitParameter::NegativeSolidDiffusivity
            | FitParameter::PositiveSolidDiffusivity
            | FitParameter::NegativeRateConstant
            | FitParameter::PositiveRateConstant => (0.1, 10.0),
            FitParameter::NegativeRateActivation
            | FitParameter::PositiveRateActivation
            | FitParameter::NegativeDiffusivityActivation
            | FitParameter::PositiveDiffusivityActivation
            | FitParameter::ElectrolyteActivation => (0.1, 4.0),
            _ => (0.25, 4.0),
        }
    }

    /// The starting value: multiplier 1, the chamber at the cell's natural-convection R_out,
    /// the contact resistance 5 mΩ above the cell's and H_ref at 5 mV at least (a start on
    /// the bound cannot move).
    pub fn start(self, cell: &CellParameters) -> f64 {
        match self {
            FitParameter::ChamberROut => cell.thermal.r_out_max_k_per_w,
            FitParameter::ContactResistance => (0.005 / CONTACT_OHM_PER_LN).exp(),
            FitParameter::HysteresisRef => {
                let h0 = cell.hysteresis.map_or(0.0, |h| h.charge_v);
                ((0.005 - h0).max(0.0) / HYSTERESIS_V_PER_LN).exp()
            }
            _ => 1.0,
        }
    }

    /// Parses `thermal`, `electrochemical`, `balancing`, `arrhenius`, `all` or a comma list of
    /// names.
    pub fn parse_list(s: &str) -> Result<Vec<FitParameter>, Invalid> {
        let mut out = Vec::new();
        for w in s.split(',').map(str::trim).filter(|w| !w.is_empty()) {
            match w {
                "thermal" => out.extend(Self::THERMAL),
                "electrochemical" => out.extend(Self::ELECTROCHEMICAL),
                "balancing" => out.extend(Self::BALANCING),
                "entropic" => out.extend(Self::ENTROPIC),
                "arrhenius" => out.extend(Self::ARRHENIUS),
                "hysteresis" => out.extend(Self::HYSTERESIS),
                // d_s and k move both electrodes at once: beside d_s_neg, d_s_pos, k_neg and
                // k_pos they would only add directions the data cannot tell apart; the
                // temperature coefficients (entropic, the hysteresis slope) are asked for by name
                "all" => out.extend(Self::ALL.into_iter().filter(|p| {
                    !matches!(
                        p,
                        FitParameter::SolidDiffusivity | FitParameter::RateConstant
                    ) && p.v_per_k_per_ln().is_none()
                        && *p != FitParameter::HysteresisRef
                        && *p != FitParameter::ChargeTransfer
                })),
                _ => out.push(
                    Self::ALL
                        .into_iter()
                        .find(|p| p.name() == w)
                        .ok_or_else(|| {
                            Invalid::new(
                                "fit.params",
                                w,
                                format!(
                                    "thermal, electrochemical, balancing, arrhenius, entropic, hysteresis, all or names among {}",
                                    Self::ALL.map(|p| p.name()).join(", ")
                                ),
                            )
                        })?,
                ),
            }
        }
        let mut seen = Vec::new();
        out.retain(|p| {
            let new = !seen.contains(p);
            seen.push(*p);
            new
        });
        if out.is_empty() {
            return Err(Invalid::new("fit.params", s, "at least one parameter"));
        }
        Ok(out)
    }
}

/// The bounds of a hysteresis parameter (ln θ as exp), `None` for the others: H_ref's total
/// within [0, [`HYSTERESIS_FIT_MAX_V`]], the slope within ±[`HYSTERESIS_SLOPE_MOVE`] of the
/// cell's and its total within ±S, S = (0.2 V − that H_ref) over the farthest checked
/// temperature from T_ref — so that every corner of the box is a cell whose H(T) stays
/// within [`HYSTERESIS_MAX_V`] from −40 to 80 °C, as [`CellParameters::validate`] asks. A
/// starting cell outside the box starts on its edge.
fn hysteresis_bounds(p: FitParameter, cell: &CellParameters) -> Option<(f64, f64)> {
    let own = cell.hysteresis.unwrap_or_default();
    let (lo, hi, per_ln) = match p {
        FitParameter::HysteresisRef => {
            let h0 = own.charge_v;
            (
                -h0.min(HYSTERESIS_FIT_MAX_V),
                (HYSTERESIS_FIT_MAX_V - h0).max(0.0),
                HYSTERESIS_V_PER_LN,
            )
        }
        FitParameter::HysteresisSlope => {
            let (t_lo, t_hi) = HYSTERESIS_CHECKED_K;
            let reach =
                (own.reference_temperature_k - t_lo).max(t_hi - own.reference_temperature_k);
            let total = (HYSTERESIS_MAX_V - HYSTERESIS_FIT_MAX_V) / reach;
            let s0 = own.slope_v_per_k;
            (
                (-HYSTERESIS_SLOPE_MOVE).max(-total - s0).min(0.0),
                HYSTERESIS_SLOPE_MOVE.min(total - s0).max(0.0),
                HYSTERESIS_V_PER_K_PER_LN,
            )
        }
        _ => return None,
    };
    Some(((lo / per_ln).exp(), (hi / per_ln).exp()))
}

/// Refuses `hysteresis_slope` without `hysteresis_ref` on a cell whose H_ref is 0: there the
/// line H(T) is 0 at T_ref and held at 0 on one side of it, so the slope's fit would start on
/// that kink and act on one side only.
pub fn check_hysteresis(cell: &CellParameters, params: &[FitParameter]) -> Result<(), Invalid> {
    let h_ref = cell.hysteresis.map_or(0.0, |h| h.charge_v);
    if params.contains(&FitParameter::HysteresisSlope)
        && !params.contains(&FitParameter::HysteresisRef)
        && h_ref == 0.0
    {
        return Err(Invalid::new(
            "fit.params",
            "hysteresis_slope",
            "hysteresis_slope with hysteresis_ref (`hysteresis`) on a cell whose hysteresis has H_ref = 0 (there H(T) is held at 0 on one side of T_ref)",
        ));
    }
    Ok(())
}

/// The positive OCP's entropic change that is `v` = [∂U/∂T at 0 % SOC, at 100 %, its
/// departures from the line between at 25 and 50 %] (V/K), for a cell without one of its own:
/// the model's [`Factor::PositiveEntropicLow`] … [`Factor::PositiveEntropic50`] written as
/// data — a polynomial (the line) where both departures are 0, a table through the knots
/// otherwise.
pub fn added_entropic(
    cell: &CellParameters,
    v: [f64; 4],
) -> Result<crate::params::EntropicChange, Invalid> {
    use crate::params::functions::{StoichFunction, StoichVariable};
    check_no_entropic(cell)?;
    let dudt_v_per_k = if v[2] == 0.0 && v[3] == 0.0 {
        let (slope, at_zero) = crate::model::added_entropic_line(&cell.positive, [v[0], v[1]]);
        StoichFunction::Polynomial {
            variable: StoichVariable::Stoichiometry,
            coefficients: vec![slope, at_zero],
        }
    } else {
        let knots = crate::model::added_entropic_knots(&cell.positive, v);
        StoichFunction::Table {
            variable: StoichVariable::Stoichiometry,
            x: knots.iter().map(|k| k.0).collect(),
            y: knots.iter().map(|k| k.1).collect(),
            interpolation: Default::default(),
            lookup: Default::default(),
        }
    };
    Ok(crate::params::EntropicChange {
        reference_temperature_k: ADDED_ENTROPIC_REFERENCE_K,
        dudt_v_per_k,
    })
}

/// The entropic parameters fit the cell's coefficient from zero: refused where either
/// electrode's OCP has one (the added knots would sit on an unknown shape, and the fitted
/// values would not be the cell's ∂U/∂T they are reported as).
pub fn check_no_entropic(cell: &CellParameters) -> Result<(), Invalid> {
    for (side, e) in [("positive", &cell.positive), ("negative", &cell.negative)] {
        if e.entropic_change.is_some() {
            return Err(Invalid::new(
                "fit.params",
                "entropic parameters",
                format!("a cell whose OCPs have no entropic_change of their own (the fit adds one from zero; this cell's {side} has one)"),
            ));
        }
    }
    Ok(())
}

/// A parameter with its bounds, in its own unit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bounded {
    pub parameter: FitParameter,
    pub lower: f64,
    pub upper: f64,
    pub start: f64,
}

impl Bounded {
    pub fn new(parameter: FitParameter, cell: &CellParameters) -> Self {
        let (lower, upper) = parameter.default_bounds(cell);
        Self {
            parameter,
            lower,
            upper,
            start: parameter.start(cell),
        }
    }

    /// 0 < lower < start < upper, finite.
    pub fn validate(&self) -> Result<(), Invalid> {
        let n = self.parameter.name();
        in_range(&format!("fit.{n}.lower"), self.lower, 1e-6, 1e6)?;
        in_range(
            &format!("fit.{n}.upper"),
            self.upper,
            self.lower * (1.0 + 1e-9),
            1e6,
        )?;
        in_range(
            &format!("fit.{n}.start"),
            self.start,
            self.lower,
            self.upper,
        )?;
        Ok(())
    }
}

/// The cell with the fitted multipliers applied (the chamber's R_out is not the cell's): each
/// multiplies its field; the whole-cell heat capacity follows the two nodes'.
pub fn apply(
    cell: &CellParameters,
    values: &[(FitParameter, f64)],
) -> Result<CellParameters, Invalid> {
    let mut p = cell.clone();
    let mut entropic = [0.0; 4];
    for &(q, v) in values {
        in_range(&format!("fit.{}", q.name()), v, 1e-6, 1e6)?;
        let t = &mut p.thermal;
        match q {
            FitParameter::RIn => t.r_in_k_per_w *= v,
            FitParameter::CoreHeatCapacity | FitParameter::SurfaceHeatCapacity => {
                let before = t.core_heat_capacity_j_per_k + t.surface_heat_capacity_j_per_k;
                if q == FitParameter::CoreHeatCapacity {
                    t.core_heat_capacity_j_per_k *= v;
                } else {
                    t.surface_heat_capacity_j_per_k *= v;
                }
                t.whole_cell_heat_capacity_j_per_k *=
                    (t.core_heat_capacity_j_per_k + t.surface_heat_capacity_j_per_k) / before;
            }
            FitParameter::ChamberROut | FitParameter::ChamberOffset => {}
            FitParameter::SolidDiffusivity => {
                p.negative.diffusivity.multiplier *= v;
                p.positive.diffusivity.multiplier *= v;
            }
            FitParameter::RateConstant => {
                p.negative.rate_constant.multiplier *= v;
                p.positive.rate_constant.multiplier *= v;
            }
            FitParameter::FilmResistance => {
                p.negative.film_resistance_ohm_m2 *= v;
                p.positive.film_resistance_ohm_m2 *= v;
            }
            FitParameter::NegativeSolidDiffusivity => p.negative.diffusivity.multiplier *= v,
            FitParameter::PositiveSolidDiffusivity => p.positive.diffusivity.multiplier *= v,
            FitParameter::NegativeRateConstant => p.negative.rate_constant.multiplier *= v,
            FitParameter::PositiveRateConstant => p.positive.rate_constant.multiplier *= v,
            FitParameter::ElectrolyteDiffusivity => p.electrolyte.diffusivity.multiplier *= v,
            FitParameter::ElectrolyteConductivity => p.electrolyte.conductivity.multiplier *= v,
            FitParameter::OcvOffset => p.positive.ocp_shift_v += v.ln(),
            FitParameter::ContactResistance => {
                p.contact_resistance_ohm += CONTACT_OHM_PER_LN * v.ln()
            }
            FitParameter::NegativeWindowShift | FitParameter::PositiveWindowShift => {
                let e = if q == FitParameter::NegativeWindowShift {
                    &mut p.negative
                } else {
                    &mut p.positive
                };
                e.stoichiometry_at_soc0 += WINDOW_PER_LN * v.ln();
                e.stoichiometry_at_soc100 += WINDOW_PER_LN * v.ln();
            }
            FitParameter::NegativeRateActivation => {
                p.negative.rate_constant.activation_energy_j_per_mol *= v
            }
            FitParameter::PositiveRateActivation => {
                p.positive.rate_constant.activation_energy_j_per_mol *= v
            }
            FitParameter::NegativeDiffusivityActivation => {
                p.negative.diffusivity.activation_energy_j_per_mol *= v
            }
            FitParameter::PositiveDiffusivityActivation => {
                p.positive.diffusivity.activation_energy_j_per_mol *= v
            }
            FitParameter::ElectrolyteActivation => {
                p.electrolyte.diffusivity.activation_energy_j_per_mol *= v;
                p.electrolyte.conductivity.activation_energy_j_per_mol *= v;
            }
            FitParameter::EntropicLow => entropic[0] = ENTROPIC_V_PER_K_PER_LN * v.ln(),
            FitParameter::EntropicHigh => entropic[1] = ENTROPIC_V_PER_K_PER_LN * v.ln(),
            FitParameter::Entropic25 => entropic[2] = ENTROPIC_V_PER_K_PER_LN * v.ln(),
            FitParameter::Entropic50 => entropic[3] = ENTROPIC_V_PER_K_PER_LN * v.ln(),
            FitParameter::HysteresisSlope => {
                p.hysteresis
                    .get_or_insert_with(Default::default)
                    .slope_v_per_k += HYSTERESIS_V_PER_K_PER_LN * v.ln()
            }
            FitParameter::ChargeTransfer => p.charge_transfer_coefficient *= v,
            FitParameter::HysteresisRef => {
                // at its lower bound ln(e^{−H/10 mV}) can leave −1e-18 V: the bound is 0
                let h = p.hysteresis.get_or_insert_with(Default::default);
                h.charge_v = (h.charge_v + HYSTERESIS_V_PER_LN * v.ln()).max(0.0)
            }
        }
    }
    if values.iter().any(|(q, _)| q.is_entropic()) {
        // on the fitted window (a window shift moves where 0 and 100 % SOC sit), as the
        // model's added coefficient is on its own electrode's
        p.positive.entropic_change = Some(added_entropic(&p, entropic)?);
    }
    p.validate()
        .map_err(|e| Invalid::new("fit", e, "a valid parameter set"))?;
    Ok(p)
}
