//! Built-in Sony/Murata US18650VTC5A (graphite-SiOx | NCA) parameter set.
//!
//! Source of every electrochemical value: Wassiliadis et al., J. Energy Storage 2022,
//! doi 10.1016/j.est.2022.105951, public repository TUMFTM/EA_Battery_SPMparameterization
//! @ 077d114 (`parameter/parameter.m` and the decoded `.mat` fits), as collected in
//! `shared/research/vtc5a-spmet.md` §2 and `vtc5a-parameters.json`.
//! The two-node thermal split is an assumption (no public source gives it), see `thermal.note`.

use super::*;

const SOURCE: &str = "Wassiliadis et al. 2022 (doi 10.1016/j.est.2022.105951), TUMFTM/EA_Battery_SPMparameterization @ 077d114: parameter.m, OCV_anode/OCV_cathode.mat, kinetics_*.mat, B_A.mat";

/// TUM anode OCP fit coefficients p1..p15 (research §2.4, `parameter/OCV_anode.mat`).
const ANODE_OCP: [f64; 15] = [
    64.58908284108735,
    0.5275151713729264,
    -95.3203626086542,
    0.02383341211607086,
    -0.2290758897035539,
    -0.03614053358774111,
    -0.17740651279272993,
    -1.0360496005630186,
    0.056659596805419946,
    -64.63632525741328,
    0.43125759726816365,
    0.14217955653879621,
    -0.0176524689914916,
    -0.5327499291981039,
    0.02846511860662367,
];

/// TUM cathode OCP, degree-14 polynomial in (1 − θ), highest power first
/// (research §2.4, `parameter/OCV_cathode.mat`).
const CATHODE_OCP: [f64; 15] = [
    -63606.434605586976,
    396881.33446955716,
    -1087294.1364170099,
    1718162.8407599153,
    -1728735.7646971268,
    1151449.104429065,
    -509520.51682427374,
    145123.3967748312,
    -24361.91598742948,
    1977.6086053794324,
    -107.92137962114731,
    38.59428554768316,
    -6.151685724904845,
    0.7579674695664846,
    3.50259983314345,
];

/// T_ref of the TUM solid kinetics fits in K (research §2.6).
const T_REF_SOLID_K: f64 = 293.15;
/// T_ref of the TUM electrolyte functions in K (research §2.1).
const T_REF_ELECTROLYTE_K: f64 = 296.15;

pub(super) fn vtc5a() -> CellParameters {
    let faraday = 96485.33289;
    CellParameters {
        name: "vtc5a".into(),
        source: SOURCE.into(),
        constants: Constants {
            faraday_c_per_mol: faraday,
            gas_constant_j_per_mol_k: 8.314472,
        },
        // Lain (2019) teardown, parameter.m
        electrode_area_m2: 0.1024,
        charge_transfer_coefficient: 0.5,
        negative: Electrode {
            // L = Q·3600/(ε_s A c_max F) with the balanced Q_n = 3.126259 Ah (research §2.2),
            // before capacity scaling
            thickness_m: 5.704293075898162e-05,
            particle_radius_m: 7e-6,
            // 0.73 · 95 % active (Lain 2019)
            active_volume_fraction: 0.6935,
            porosity: 0.27,
            // 3.6e3 · q_n · ρ_sn / F with q_n = 343 mAh/g, ρ = 2250 kg/m³
            max_concentration_mol_per_m3: 28795.050157182493,
            // B_A.mat Q_anode_SP / Q_anode_EP (research §2.5)
            stoichiometry_at_soc0: 0.004232371881376179,
            stoichiometry_at_soc100: 0.8300559070467192,
            film_resistance_ohm_m2: 4.4e-3,
            conductivity_s_per_m: None,
            ocp_shift_v: 0.0,
            entropic_change: None,
            ocp: StoichFunction::ExpTanh {
                p: ANODE_OCP.to_vec(),
            },
            // kinetics_anode.mat poly3 in θ̄_n (fit range 0…0.95, extrapolated above) ×
            // kinetics_fullcell.mat multiplier and activation energy (research §2.6)
            diffusivity: ArrheniusFunction {
                base: StoichFunction::Polynomial {
                    variable: StoichVariable::Stoichiometry,
                    coefficients: vec![
                        -1.2273164781254364e-14,
                        2.7679281989411907e-14,
                        -1.925654512595319e-14,
                        5.2048074298936055e-15,
                    ],
                },
                multiplier: 8.364409123578744,
                activation_energy_j_per_mol: 22514.57658177215,
                reference_temperature_k: T_REF_SOLID_K,
                minimum: 1e-18,
            },
            rate_constant: ArrheniusFunction {
                base: StoichFunction::Polynomial {
                    variable: StoichVariable::Stoichiometry,
                    coefficients: vec![
                        8.603280916419706e-06,
                        -9.880455109031443e-06,
                        3.164523578937602e-06,
                    ],
                },
                multiplier: 21.51764987315717,
                activation_energy_j_per_mol: 36080.12741487914,
                reference_temperature_k: T_REF_SOLID_K,
                minimum: 1e-12,
            },
        },
        separator: Separator {
            thickness_m: 8e-6,
            porosity: 0.4,
        },
        positive: Electrode {
            // balanced Q_p = 2.966182 Ah, before capacity scaling (research §2.2)
            thickness_m: 4.300875256957825e-05,
            particle_radius_m: 2.5e-6,
            // 0.87 · 96 % active (Lain 2019)
            active_volume_fraction: 0.8351999999999999,
            porosity: 0.13,
            // 3.6e3 · 168 mAh/g · 4800 kg/m³ / F (practical capacity, research §2.5)
            max_concentration_mol_per_m3: 30087.889143831504,
            // θ_p = 1 − Q_cathode_SP / 1 − Q_cathode_EP (B_A.mat)
            stoichiometry_at_soc0: 0.8776537182375312,
            stoichiometry_at_soc100: 0.007262824387559652,
            film_resistance_ohm_m2: 0.0,
            conductivity_s_per_m: None,
            ocp_shift_v: 0.0,
            entropic_change: None,
            ocp: StoichFunction::Polynomial {
                variable: StoichVariable::OneMinusStoichiometry,
                coefficients: CATHODE_OCP.to_vec(),
            },
            // kinetics_cathode.mat poly3 in 1 − θ̄_p (fit range 0…0.852). The fit is negative
            // for 1 − θ̄_p < 0.013 (θ̄_p > 0.987, outside the 0–100 % window): clamped at
            // `minimum` there.
            diffusivity: ArrheniusFunction {
                base: StoichFunction::Polynomial {
                    variable: StoichVariable::OneMinusStoichiometry,
                    coefficients: vec![
                        4.8713272894318276e-15,
                        -9.28101400305763e-15,
                        6.241509763109307e-15,
                        -8.019558082395287e-17,
                    ],
                },
                multiplier: 1.0406052636477483,
                activation_energy_j_per_mol: 28833.37877974291,
                reference_temperature_k: T_REF_SOLID_K,
                minimum: 1e-18,
            },
            rate_constant: ArrheniusFunction {
                base: StoichFunction::Polynomial {
                    variable: StoichVariable::OneMinusStoichiometry,
                    coefficients: vec![
                        7.4561296627561504e-06,
                        -1.9636683805550276e-07,
                        2.1000990933819122e-07,
                    ],
                },
                multiplier: 4.679745422661273,
                activation_energy_j_per_mol: 56042.16037333588,
                reference_temperature_k: T_REF_SOLID_K,
                minimum: 1e-12,
            },
        },
        electrolyte: Electrolyte {
            initial_concentration_mol_per_m3: 1000.0,
            // Valøen 2005
            transference_number: 0.38,
            bruggeman: 1.5,
            bruggeman_by_region: None,
            // electrolyteDe.m: 6.5e-10·exp(−0.7 c̃) (Albertus 2009 / Ecker 2015)
            diffusivity: ElectrolyteProperty {
                function: ConcentrationFunction::Exponential {
                    prefactor: 6.5e-10,
                    rate_per_mol_per_l: -0.7,
                },
                activation_energy_j_per_mol: 17120.0,
                reference_temperature_k: T_REF_ELECTROLYTE_K,
                temperature_tables: None,
                multiplier: 1.0,
            },
            // electrolyteCond.m (Capiglia 1999)
            conductivity: ElectrolyteProperty {
                function: ConcentrationFunction::Polynomial {
                    coefficients: vec![0.1554, -1.052, 1.9101, 0.0911],
                },
                activation_energy_j_per_mol: 17120.0,
                reference_temperature_k: T_REF_ELECTROLYTE_K,
                temperature_tables: None,
                multiplier: 1.0,
            },
            // electrolyteAct.m (Lundgren et al. 2014), returned as 1 + d ln f / d ln c
            thermodynamic_factor: ConcentrationFunction::Rational {
                numerator: vec![0.2731, 0.6352, 0.4577],
                denominator: vec![0.1291, -0.3517, 0.4893, 0.5713],
            },
        },
        capacity: Capacity {
            // spmet.m default measured capacity (research §2.1)
            capacity_ah: 2.52,
            // manufacturer nominal (paper §IV)
            nominal_capacity_ah: 2.5,
        },
        thermal: Thermal {
            r_in_k_per_w: 1.0 / 0.23,
            core_heat_capacity_j_per_k: 28.139475579101234 - 3.5,
            surface_heat_capacity_j_per_k: 3.5,
            whole_cell_heat_capacity_j_per_k: 28.139475579101234,
            r_out_min_k_per_w: 4.2,
            r_out_max_k_per_w: 14.0,
            note: "ASSUMED two-node split (no public source gives the paper's values): R_in = 1/h12 with TUM's h12 = 0.23 W/K; whole-cell C = 590 J/(kg K) x 47.69 g = 28.139 J/K (TUM parameter.m HEAD), split into C_s = 3.5 J/K (steel can, assumption) and C_c = the rest. R_out range 4.2 (forced, 3.1 m/s) to 14 K/W (natural, 0.6 m/s): Steinhardt et al. 2021 as cited by the paper.".into(),
        },
        ageing: Ageing {
            capacity_fraction: 1.0,
            film_resistance_multiplier: 1.0,
        },
        voltage_form: VoltageForm::Tum,
        // no published VTC5A side-reaction kinetics: O'Kane 2022's (LG M50), off by default so
        // the paper's study is unchanged; the TUM film R_f is the fresh cell's SEI, so the
        // SEI's film adds its growth only
        side_reactions: super::SideReactions::okane2022(),
        contact_resistance_ohm: 0.0,
        hysteresis: None,
        limits: Limits {
            max_voltage_v: 4.2,
            // manufacturer discharge cut-off
            min_voltage_v: 2.5,
        },
    }
}
