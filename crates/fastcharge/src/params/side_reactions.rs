//! Side-reaction parameters: SEI growth and lithium plating on the negative electrode.
//!
//! The VTC5A has no published side-reaction kinetics; the defaults are O'Kane et al. 2022's
//! for the LG M50 (PyBaMM's `OKane2022` set, "Lithium-ion battery degradation: how to model
//! it", Phys. Chem. Chem. Phys. 24, 7909), as its PyBaMM export lists them
//! (`shared/reference/pybamm-degradation/OKane2022/parameters.json`). They are a borrowed,
//! deliberately plating-prone set: use them to compare protocols, not to predict a VTC5A's life.
//! Every value can be overridden in a TOML set.

use super::functions::in_range;
use serde::{Deserialize, Serialize};

/// Which side reactions run. Parsed from and written as `none`, `sei`, `plating` or
/// `sei,plating` (the CLI's `--side-reactions` takes the same words).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct SideReactionSet {
    pub sei: bool,
    pub plating: bool,
}

impl SideReactionSet {
    pub const NONE: SideReactionSet = SideReactionSet {
        sei: false,
        plating: false,
    };
    pub const ALL: SideReactionSet = SideReactionSet {
        sei: true,
        plating: true,
    };

    /// Parses `none`, `sei`, `plating`, `sei,plating` (either order, spaces allowed).
    pub fn parse(s: &str) -> Result<Self, String> {
        let mut set = SideReactionSet::NONE;
        let t = s.trim();
        if t.eq_ignore_ascii_case("none") {
            return Ok(set);
        }
        for w in t.split(',').map(str::trim) {
            match w.to_ascii_lowercase().as_str() {
                "sei" if !set.sei => set.sei = true,
                "plating" if !set.plating => set.plating = true,
                _ => {
                    return Err(format!(
                        "side reactions: value {s:?} (allowed: none, sei, plating or sei,plating)"
                    ))
                }
            }
        }
        Ok(set)
    }

    pub fn any(&self) -> bool {
        self.sei || self.plating
    }
}

impl std::fmt::Display for SideReactionSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match (self.sei, self.plating) {
            (false, false) => "none",
            (true, false) => "sei",
            (false, true) => "plating",
            (true, true) => "sei,plating",
        })
    }
}

impl TryFrom<String> for SideReactionSet {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        Self::parse(&s)
    }
}

impl From<SideReactionSet> for String {
    fn from(s: SideReactionSet) -> String {
        s.to_string()
    }
}

/// Where along the negative electrode the side reactions' potential is taken. The SPMe has one
/// x-averaged particle, but its electrolyte and solid potentials vary across the electrode
/// (the composite solution of Moura 2017 / PyBaMM's SPMe): φ⁻ is lowest at the separator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SidePotential {
    /// At the x-averaged potential (one evaluation; underestimates plating, whose rate is
    /// convex in the potential). Also read as `x-average`, the CLI's spelling.
    #[serde(alias = "x-average")]
    XAverage,
    /// The x-average of the local rates over the SPMe's potential profile across the
    /// electrode — what PyBaMM's SPMe computes with "x-average side reactions" (its plating
    /// submodel reads the distributed "Negative electrode surface potential difference" and
    /// averages the current). The default: it is the SPMe's own estimate of the total rate.
    #[default]
    Distributed,
    /// At the separator interface, where φ⁻ is lowest: the worst case (an upper bound on the
    /// rate, as if the whole electrode sat at the separator's potential).
    Separator,
}

impl SidePotential {
    /// The setting's word as TOML and Python write it.
    pub fn name(self) -> &'static str {
        match self {
            SidePotential::Distributed => "distributed",
            SidePotential::XAverage => "x_average",
            SidePotential::Separator => "separator",
        }
    }

    /// Reads a setting's word, case-insensitive, `-` or `_` alike (the CLI writes
    /// `x-average`); None for another word.
    pub fn parse(s: &str) -> Option<Self> {
        let w = s.trim().to_ascii_lowercase().replace('-', "_");
        [Self::Distributed, Self::XAverage, Self::Separator]
            .into_iter()
            .find(|p| p.name() == w)
    }
}

/// SEI growth law (PyBaMM `SEIGrowth`; Marquis 2020 §5.6.4, Yang et al. 2017).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SeiModel {
    /// j_sei = −F D_sol c_sol / L_sei (Marquis 2020 eq. 5.91; O'Kane 2022's choice).
    #[default]
    SolventDiffusionLimited,
    /// j_sei = −j0_sei exp(−α_sei F η_sei/(R T)), η_sei = φ_surface − U_sei (eq. 5.92).
    ReactionLimited,
    /// EC reaction limited (Yang et al. 2017): the two above in series,
    /// j_sei = −F c_EC,0 k e/(1 + L k e/D_EC), e = exp(−α_sei F η_sei/(R T)).
    EcReactionLimited,
}

/// How the SEI film's resistance enters the negative film resistance R_f.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SeiFilm {
    /// R_f + ρ_sei (L_sei − L_sei,0): the set's R_f already is the fresh cell's film (the
    /// TUM fit of the VTC5A), the SEI adds its growth.
    #[default]
    Growth,
    /// R_f + ρ_sei L_sei: the whole film (PyBaMM's "SEI film resistance", for mapped sets
    /// whose R_f is zero).
    Thickness,
}

/// SEI on the negative particles (x-averaged, one thickness as state).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sei {
    pub model: SeiModel,
    /// L_sei,0 in m (O'Kane 2022: 5 nm).
    pub initial_thickness_m: f64,
    /// V̄_sei in m³/mol (9.585e-5).
    pub partial_molar_volume_m3_per_mol: f64,
    /// z_sei: lithium atoms per SEI molecule, dimensionless (O'Kane 2022: 1).
    pub lithium_per_sei: f64,
    /// ρ_sei in Ω m (2e5): the film's area resistance is ρ_sei L_sei.
    pub resistivity_ohm_m: f64,
    #[serde(default)]
    pub film: SeiFilm,
    /// E_sei in J/mol (38 kJ/mol), Arrhenius on every growth law.
    pub activation_energy_j_per_mol: f64,
    /// T_ref in K of the rate constants (298.15).
    pub reference_temperature_k: f64,
    /// D_sol in m²/s (2.5e-22) and c_sol in mol/m³ (2636): solvent-diffusion limited.
    pub solvent_diffusivity_m2_per_s: f64,
    pub solvent_concentration_mol_per_m3: f64,
    /// j0_sei in A/m² (1.5e-7), U_sei in V (0.4), α_sei (0.5): reaction limited.
    pub exchange_current_density_a_per_m2: f64,
    pub open_circuit_potential_v: f64,
    pub transfer_coefficient: f64,
    /// EC reaction limited: k_sei in m/s (1e-12), D_EC in m²/s and c_EC,0 in mol/m³.
    /// O'Kane 2022 gives no EC diffusivity; 2e-18 m²/s and 4541 mol/m³ are Yang et al. 2017's.
    #[serde(default = "default_k_sei")]
    pub ec_rate_constant_m_per_s: f64,
    #[serde(default = "default_d_ec")]
    pub ec_diffusivity_m2_per_s: f64,
    #[serde(default = "default_c_ec")]
    pub ec_concentration_mol_per_m3: f64,
}

fn default_k_sei() -> f64 {
    1e-12
}
fn default_d_ec() -> f64 {
    2e-18
}
fn default_c_ec() -> f64 {
    4541.0
}

/// Lithium plating law (PyBaMM `Plating`; O'Kane et al. 2020, 2022).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlatingModel {
    /// Plated lithium strips back; none turns dead.
    Reversible,
    /// Plated lithium strips back or decays into dead lithium at γ(L_sei) = γ₀ L_sei,0/L_sei.
    #[default]
    PartiallyReversible,
    /// Everything plated is dead at once (no stripping term).
    Irreversible,
}

/// Lithium plating on the negative particles (x-averaged plated and dead lithium as states).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plating {
    pub model: PlatingModel,
    /// k_Li in m/s (1e-9): j0,plating = F k_Li c_e, j0,stripping = F k_Li c_Li (O'Kane 2020).
    pub rate_constant_m_per_s: f64,
    /// α_plating (0.65); stripping uses 1 − α_plating (PyBaMM).
    pub transfer_coefficient: f64,
    /// γ₀ in 1/s (1e-6): decay of plated into dead lithium, scaled by L_sei,0/L_sei.
    pub dead_lithium_decay_constant_per_s: f64,
    /// Plated lithium at the start of life, mol per m³ of negative electrode (0).
    pub initial_plated_concentration_mol_per_m3: f64,
    /// E_Li in J/mol on k_Li (O'Kane 2022: none, 0) at `reference_temperature_k`.
    #[serde(default)]
    pub activation_energy_j_per_mol: f64,
    #[serde(default = "default_t_ref")]
    pub reference_temperature_k: f64,
}

fn default_t_ref() -> f64 {
    298.15
}

/// The side reactions of a set: which run, where their potential is taken, their kinetics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SideReactions {
    /// `none` (the VTC5A's default: the paper's study is without them), `sei`, `plating` or
    /// `sei,plating`.
    pub enabled: SideReactionSet,
    #[serde(default)]
    pub potential: SidePotential,
    pub sei: Sei,
    pub plating: Plating,
    /// Where the values come from.
    #[serde(default)]
    pub source: String,
}

impl Default for SideReactions {
    fn default() -> Self {
        Self::okane2022()
    }
}

impl SideReactions {
    /// O'Kane et al. 2022 (LG M50, PyBaMM `OKane2022`), side reactions off.
    pub fn okane2022() -> Self {
        SideReactions {
            enabled: SideReactionSet::NONE,
            potential: SidePotential::Distributed,
            sei: Sei {
                model: SeiModel::SolventDiffusionLimited,
                initial_thickness_m: 5e-9,
                partial_molar_volume_m3_per_mol: 9.585e-5,
                lithium_per_sei: 1.0,
                resistivity_ohm_m: 2e5,
                film: SeiFilm::Growth,
                activation_energy_j_per_mol: 38000.0,
                reference_temperature_k: 298.15,
                solvent_diffusivity_m2_per_s: 2.5e-22,
                solvent_concentration_mol_per_m3: 2636.0,
                exchange_current_density_a_per_m2: 1.5e-7,
                open_circuit_potential_v: 0.4,
                transfer_coefficient: 0.5,
                ec_rate_constant_m_per_s: default_k_sei(),
                ec_diffusivity_m2_per_s: default_d_ec(),
                ec_concentration_mol_per_m3: default_c_ec(),
            },
            plating: Plating {
                model: PlatingModel::PartiallyReversible,
                rate_constant_m_per_s: 1e-9,
                transfer_coefficient: 0.65,
                dead_lithium_decay_constant_per_s: 1e-6,
                initial_plated_concentration_mol_per_m3: 0.0,
                activation_energy_j_per_mol: 0.0,
                reference_temperature_k: 298.15,
            },
            source: "O'Kane et al. 2022, PCCP 24, 7909 (PyBaMM OKane2022, LG M50): SEI solvent-diffusion limited, partially reversible plating".into(),
        }
    }

    /// Range checks; the error names the field, its value and the allowed range. The upper
    /// bounds of the rates are plausibility bounds chosen here, 10²–10⁴ × O'Kane 2022's
    /// values: beyond them the reactions consume the cell's lithium within minutes (a 1e-12
    /// m²/s solvent diffusivity emptied the negative electrode in one step); the initial
    /// plated lithium at most PyBaMM's typical 1000 mol/m³ (≈ 7 % of the VTC5A's capacity).
    pub fn check(&self) -> Result<(), String> {
        let s = &self.sei;
        let f = |k: &str| format!("side_reactions.sei.{k}");
        in_range(
            &f("initial_thickness_m"),
            s.initial_thickness_m,
            1e-11,
            1e-5,
        )?;
        in_range(
            &f("partial_molar_volume_m3_per_mol"),
            s.partial_molar_volume_m3_per_mol,
            1e-6,
            1e-2,
        )?;
        in_range(&f("lithium_per_sei"), s.lithium_per_sei, 0.1, 10.0)?;
        in_range(&f("resistivity_ohm_m"), s.resistivity_ohm_m, 0.0, 1e10)?;
        in_range(
            &f("activation_energy_j_per_mol"),
            s.activation_energy_j_per_mol,
            0.0,
            2e5,
        )?;
        in_range(
            &f("reference_temperature_k"),
            s.reference_temperature_k,
            200.0,
            450.0,
        )?;
        in_range(
            &f("solvent_diffusivity_m2_per_s"),
            s.solvent_diffusivity_m2_per_s,
            0.0,
            1e-18,
        )?;
        in_range(
            &f("solvent_concentration_mol_per_m3"),
            s.solvent_concentration_mol_per_m3,
            0.0,
            1e5,
        )?;
        in_range(
            &f("exchange_current_density_a_per_m2"),
            s.exchange_current_density_a_per_m2,
            0.0,
            1e-3,
        )?;
        in_range(
            &f("open_circuit_potential_v"),
            s.open_circuit_potential_v,
            0.0,
            0.8,
        )?;
        in_range(
            &f("transfer_coefficient"),
            s.transfer_coefficient,
            0.05,
            0.95,
        )?;
        in_range(
            &f("ec_rate_constant_m_per_s"),
            s.ec_rate_constant_m_per_s,
            0.0,
            1e-8,
        )?;
        in_range(
            &f("ec_diffusivity_m2_per_s"),
            s.ec_diffusivity_m2_per_s,
            1e-30,
            1e-8,
        )?;
        in_range(
            &f("ec_concentration_mol_per_m3"),
            s.ec_concentration_mol_per_m3,
            0.0,
            1e5,
        )?;
        let p = &self.plating;
        let g = |k: &str| format!("side_reactions.plating.{k}");
        in_range(
            &g("rate_constant_m_per_s"),
            p.rate_constant_m_per_s,
            0.0,
            1e-7,
        )?;
        in_range(
            &g("transfer_coefficient"),
            p.transfer_coefficient,
            0.05,
            0.95,
        )?;
        in_range(
            &g("dead_lithium_decay_constant_per_s"),
            p.dead_lithium_decay_constant_per_s,
            0.0,
            1.0,
        )?;
        in_range(
            &g("initial_plated_concentration_mol_per_m3"),
            p.initial_plated_concentration_mol_per_m3,
            0.0,
            1000.0,
        )?;
        in_range(
            &g("activation_energy_j_per_mol"),
            p.activation_energy_j_per_mol,
            0.0,
            2e5,
        )?;
        in_range(
            &g("reference_temperature_k"),
            p.reference_temperature_k,
            200.0,
            450.0,
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_words_parse_and_print_back() {
        for (w, set) in [
            ("none", SideReactionSet::NONE),
            (
                "sei",
                SideReactionSet {
                    sei: true,
                    plating: false,
                },
            ),
            (
                "plating",
                SideReactionSet {
                    sei: false,
                    plating: true,
                },
            ),
            ("sei,plating", SideReactionSet::ALL),
            (" plating , SEI ", SideReactionSet::ALL),
        ] {
            assert_eq!(SideReactionSet::parse(w).unwrap(), set, "{w}");
            assert_eq!(SideReactionSet::parse(&set.to_string()).unwrap(), set);
        }
        for bad in ["", "sei,sei", "lam", "none,sei", "sei;plating"] {
            let e = SideReactionSet::parse(bad).unwrap_err();
            assert!(e.contains("allowed: none, sei, plating"), "{bad}: {e}");
        }
    }

    #[test]
    fn defaults_pass_their_checks_and_bad_values_are_named() {
        let s = SideReactions::okane2022();
        s.check().unwrap();
        let mut b = s.clone();
        b.sei.initial_thickness_m = -1.0;
        assert!(b
            .check()
            .unwrap_err()
            .contains("side_reactions.sei.initial_thickness_m"));
        let mut b = s;
        b.plating.transfer_coefficient = 1.5;
        assert!(b
            .check()
            .unwrap_err()
            .contains("side_reactions.plating.transfer_coefficient"));
    }
}
