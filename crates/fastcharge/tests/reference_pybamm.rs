//! fastcharge's SPMe on PyBaMM's Chen2020 set against PyBaMM's own SPMe and DFN runs
//! (`shared/reference/pybamm`), driven by PyBaMM's current of each run. Tolerances per case
//! (voltage RMSE over the run): SPMe ≤ 5 mV at 1C and ≤ 10 mV at 2C (isothermal, the issue's
//! targets; lumped 2C ≤ 12 mV), DFN ≤ 20 mV at 1C; the anode potential is compared with PyBaMM's
//! x-average (what φ⁻ = U⁻ + η⁻ of a single particle is), the lumped temperature within
//! 0.5 K at 1C and 1.5 K at 2C.
use fastcharge::params::pybamm::load_pybamm;
use fastcharge::reference::{compare_pybamm, reference_dir};
use fastcharge::GridSpec;
use std::path::PathBuf;

#[test]
fn chen2020_against_pybamm() {
    let dir =
        reference_dir(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/reference"))
            .join("pybamm/Chen2020");
    if !dir.join("parameters.json").exists() {
        eprintln!(
            "NOTICE: PyBaMM reference data not found at {}: test skipped",
            dir.display()
        );
        return;
    }
    let p = load_pybamm(&dir.join("parameters.json")).unwrap();
    // (run, voltage RMSE tolerance V, anode potential RMSE tolerance V, temperature tolerance K)
    let cases: [(&str, f64, f64, f64); 13] = [
        ("SPMe_isothermal_a_cc_charge_1C", 5e-3, 5e-3, 0.0),
        ("SPMe_isothermal_b_cc_charge_2C", 10e-3, 20e-3, 0.0),
        ("SPMe_isothermal_d_cccv_charge_1C", 5e-3, 5e-3, 0.0),
        ("SPMe_isothermal_e_cc_discharge_1C", 5e-3, 5e-3, 0.0),
        ("DFN_isothermal_a_cc_charge_1C", 20e-3, 20e-3, 0.0),
        ("DFN_isothermal_d_cccv_charge_1C", 20e-3, 20e-3, 0.0),
        ("DFN_isothermal_e_cc_discharge_1C", 20e-3, 20e-3, 0.0),
        ("SPMe_lumped_a_cc_charge_1C", 5e-3, 5e-3, 0.5),
        ("SPMe_lumped_b_cc_charge_2C", 12e-3, 20e-3, 1.5),
        ("SPMe_lumped_d_cccv_charge_1C", 5e-3, 5e-3, 0.5),
        ("SPMe_lumped_e_cc_discharge_1C", 5e-3, 5e-3, 0.5),
        ("DFN_lumped_a_cc_charge_1C", 20e-3, 20e-3, 1.0),
        ("DFN_lumped_e_cc_discharge_1C", 20e-3, 20e-3, 1.0),
    ];
    for (run, tv, tp, tt) in cases {
        let c = compare_pybamm(&dir, &p, run, GridSpec::converged()).unwrap();
        println!(
            "{run}: U RMSE {:.2} mV (max {:.2}), φ⁻ RMSE {:.2} mV, T max {:.2} K",
            c.voltage_rmse_v * 1e3,
            c.voltage_max_error_v * 1e3,
            c.anode_potential_rmse_v * 1e3,
            c.temperature_max_error_k
        );
        assert!(c.samples > 100, "{run}: {} samples", c.samples);
        assert!(
            c.voltage_rmse_v <= tv,
            "{run}: voltage RMSE {} > {tv}",
            c.voltage_rmse_v
        );
        assert!(
            c.anode_potential_rmse_v <= tp,
            "{run}: anode potential RMSE {} > {tp}",
            c.anode_potential_rmse_v
        );
        if tt > 0.0 {
            assert!(
                c.temperature_max_error_k <= tt,
                "{run}: temperature error {} > {tt}",
                c.temperature_max_error_k
            );
        }
    }
}

/// The Chen2020 export's text, or None with a notice when the reference data are absent.
fn chen2020_export() -> Option<String> {
    let dir =
        reference_dir(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/reference"))
            .join("pybamm/Chen2020");
    let text = std::fs::read_to_string(dir.join("parameters.json")).ok();
    if text.is_none() {
        eprintln!("NOTICE: PyBaMM reference data not found: test skipped");
    }
    text
}

/// What cannot be mapped is refused with the parameter's name.
#[test]
fn unmappable_pybamm_parameters_are_refused() {
    let Some(text) = chen2020_export() else {
        return;
    };
    for (key, value, needle) in [
        (
            "Contact resistance [Ohm]",
            serde_json::json!(0.01),
            "Contact resistance",
        ),
        (
            "Electrolyte diffusivity [m2.s-1]",
            serde_json::json!({"type": "function", "tables": [
                {"vary": "c_e", "fixed": {"T": 298.15}, "x": [0.0, 1.0], "y": [null, null]}
            ]}),
            "Electrolyte diffusivity",
        ),
    ] {
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["parameters"][key] = value;
        let e = fastcharge::params::pybamm::from_pybamm_json(&v.to_string(), "test")
            .unwrap_err()
            .to_string();
        assert!(e.contains(needle), "{key}: {e}");
    }
}

/// Per-region electrolyte Bruggeman exponents, PyBaMM's solid transport efficiency
/// (1 − ε)^b_s and the OCP entropic change map (Ecker2015, OKane2022, Marquis2019 and
/// Mohtat2020 need them; their voltages are compared with PyBaMM's SPMe by the Python tests
/// where pybamm is installed).
#[test]
fn bruggeman_exponents_and_entropic_change_map() {
    let Some(text) = chen2020_export() else {
        return;
    };
    let base = fastcharge::params::pybamm::from_pybamm_json(&text, "base").unwrap();
    assert_eq!(base.electrolyte.bruggeman_by_region, None);
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["parameters"]["Separator Bruggeman coefficient (electrolyte)"] = serde_json::json!(2.0);
    v["parameters"]["Negative electrode OCP entropic change [V.K-1]"] = serde_json::json!(-1e-4);
    v["parameters"]["Positive electrode Bruggeman coefficient (electrode)"] =
        serde_json::json!(1.5);
    let p = fastcharge::params::pybamm::from_pybamm_json(&v.to_string(), "test").unwrap();
    let b = base.electrolyte.bruggeman;
    assert_eq!(p.electrolyte.bruggeman_by_region, Some([b, 2.0, b]));
    let eps = p.positive.porosity;
    let (s0, s1) = (
        base.positive.conductivity_s_per_m.unwrap(),
        p.positive.conductivity_s_per_m.unwrap(),
    );
    assert!(
        (s1 - s0 * (1.0 - eps).powf(1.5)).abs() < 1e-12 * s0,
        "{s1} vs {s0}"
    );
    // a constant entropic change maps as a constant ∂U/∂T at PyBaMM's reference temperature
    let en = p.negative.entropic_change.as_ref().unwrap();
    assert_eq!(en.dudt_v_per_k.eval(0.4).0, -1e-4);
    assert_eq!(en.reference_temperature_k, 298.15);
    assert!(p.positive.entropic_change.is_none());
    // a tighter separator raises the charging voltage (more electrolyte resistance)
    let volt = |p: fastcharge::CellParameters| {
        let mut st = fastcharge::Stepper::new(
            fastcharge::Model::new(
                p,
                fastcharge::GridSpec::converged(),
                fastcharge::ThermalMode::Isothermal,
            )
            .unwrap(),
        );
        let s = st.initial_state(0.3, 298.15).unwrap();
        let u = fastcharge::Inputs {
            current_a: 10.0,
            r_out_k_per_w: 10.0,
            ambient_k: 298.15,
        };
        st.step(&s, &u, 10.0).unwrap().1.voltage_v
    };
    assert!(volt(p) > volt(base) + 1e-4);
}

/// Side reactions on PyBaMM's OKane2022 set (SEI solvent-diffusion limited, partially
/// reversible plating, isothermal SPMe, 1C charge from 10 % for 2520 s or to 4.4 V) against
/// PyBaMM's own SPMe (`shared/reference/pybamm-degradation`): the capacity lost to plating
/// within 25 % and to SEI within 10 % (the targets) with the distributed potential
/// (what PyBaMM's SPMe computes), φ⁻ at the separator and its x-average within 10 mV at their
/// minima; the x-averaged and separator settings bracket it.
#[test]
fn okane2022_degradation_against_pybamm() {
    use fastcharge::model::{Inputs, Model, ThermalMode};
    use fastcharge::params::{SidePotential, SideReactionSet};
    use fastcharge::Stepper;
    let dir =
        reference_dir(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/reference"))
            .join("pybamm-degradation");
    let Ok(index) = std::fs::read_to_string(dir.join("index.json")) else {
        eprintln!(
            "NOTICE: PyBaMM degradation reference not found at {}: test skipped",
            dir.display()
        );
        return;
    };
    let index: serde_json::Value = serde_json::from_str(&index).unwrap();
    let mut p = load_pybamm(&dir.join("OKane2022/parameters.json")).unwrap();
    p.side_reactions.enabled = SideReactionSet::ALL;
    let mut plated = vec![];
    for (case, potential) in [
        ("spme_1C_25C", SidePotential::XAverage),
        ("spme_1C_25C", SidePotential::Distributed),
        ("spme_1C_25C", SidePotential::Separator),
        ("spme_1C_0C", SidePotential::XAverage),
        ("spme_1C_0C", SidePotential::Distributed),
        ("spme_1C_0C", SidePotential::Separator),
    ] {
        let meta = &index["cases"][case];
        p.side_reactions.potential = potential;
        let t = meta["ambient_C"].as_f64().unwrap() + 273.15;
        let i = meta["c_rate"].as_f64().unwrap() * meta["capacity_Ah"].as_f64().unwrap();
        let model = Model::new(p.clone(), GridSpec::converged(), ThermalMode::Isothermal).unwrap();
        let mut st = Stepper::new(model);
        let mut s = st.initial_state(0.1, t).unwrap();
        let u = Inputs {
            current_a: i,
            r_out_k_per_w: 10.0,
            ambient_k: t,
        };
        let (mut min_sep, mut min_avg) = (f64::INFINITY, f64::INFINITY);
        let mut time = 0.0;
        let mut y = st.outputs(&s.x, &u);
        while time < 2520.0 - 1e-9 && y.voltage_v < 4.4 {
            s = st.step(&s, &u, 5.0).unwrap().0;
            time += 5.0;
            y = st.outputs(&s.x, &u);
            min_sep = min_sep.min(y.anode_potential_separator_v);
            min_avg = min_avg.min(y.anode_potential_v);
        }
        let pl_ref = meta["plating_loss_Ah_end"].as_f64().unwrap();
        let sei_ref = meta["sei_loss_Ah_end"].as_f64().unwrap();
        let sep_ref = meta["phi_n_sep_V_min"].as_f64().unwrap();
        let avg_ref = meta["phi_n_xavg_V_min"].as_f64().unwrap();
        println!(
            "{case} {potential:?}: {time} s; plating {:.4} Ah (PyBaMM {pl_ref:.4}), SEI {:.3e} Ah (PyBaMM {sei_ref:.3e}), min φ⁻ sep {:.1} mV ({:.1}), x-avg {:.1} mV ({:.1})",
            y.plating_loss_ah,
            y.sei_loss_ah,
            min_sep * 1e3,
            sep_ref * 1e3,
            min_avg * 1e3,
            avg_ref * 1e3
        );
        plated.push(y.plating_loss_ah);
        if potential != SidePotential::Distributed {
            continue;
        }
        assert!(
            (y.plating_loss_ah / pl_ref - 1.0).abs() <= 0.25,
            "{case}: plating {} vs {pl_ref}",
            y.plating_loss_ah
        );
        assert!(
            (y.sei_loss_ah / sei_ref - 1.0).abs() <= 0.10,
            "{case}: SEI {} vs {sei_ref}",
            y.sei_loss_ah
        );
        assert!(
            (min_sep - sep_ref).abs() < 10e-3,
            "{case}: φ⁻ sep {min_sep} vs {sep_ref}"
        );
        assert!(
            (min_avg - avg_ref).abs() < 10e-3,
            "{case}: φ⁻ avg {min_avg} vs {avg_ref}"
        );
    }
    // the rate is convex in the potential: the x-average plates least, the separator most
    for c in plated.chunks(3) {
        assert!(
            c[0] < c[1] && c[1] < c[2],
            "plating by potential setting {c:?}"
        );
    }
}
