//! BPX files: our sets round-trip through them (TOML → BPX → TOML gives the same outputs), a
//! BPX of PyBaMM's Chen2020 set (tests/data/chen2020.bpx.json, written and checked against
//! PyBaMM by tools/chen2020_bpx.py) gives the voltage of our mapping of PyBaMM's own export
//! of that set, and what BPX has but the model has not is refused by name.
use fastcharge::experiment::{combined, run, Conditions, Experiment};
use fastcharge::params::bpx::{from_bpx_json, to_bpx_json};
use fastcharge::params::pybamm::load_pybamm;
use fastcharge::reference::reference_dir;
use fastcharge::{CellParameters, GridSpec, Model, Stepper, ThermalMode};
use serde_json::Value;
use std::path::PathBuf;

/// (time s, U V, φ⁻ V, T_core K) of a protocol from `soc0` at 25 °C.
fn trace(p: &CellParameters, steps: &[&str], soc0: f64) -> Vec<[f64; 4]> {
    let m = Model::new(p.clone(), GridSpec::paper(), ThermalMode::TwoNode).unwrap();
    let mut st = Stepper::new(m);
    let mut x = st.initial_state(soc0, 298.15).unwrap();
    let env = Conditions {
        ambient_k: 298.15,
        r_out_k_per_w: p.thermal.r_out_max_k_per_w,
        dt_s: 5.0,
    };
    let ex = Experiment::parse(steps).unwrap();
    let r = combined(&run(&mut st, &mut x, &ex, &env).unwrap()).unwrap();
    r.records
        .iter()
        .map(|q| {
            [
                q.time_s,
                q.outputs.voltage_v,
                q.outputs.anode_potential_v,
                q.outputs.core_temperature_k,
            ]
        })
        .collect()
}

/// Largest |difference| of U, φ⁻ and T between two traces on the same clock.
fn worst(a: &[[f64; 4]], b: &[[f64; 4]]) -> [f64; 3] {
    assert_eq!(a.len(), b.len(), "the runs end at different records");
    let mut w = [0.0f64; 3];
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x[0], y[0]);
        for k in 0..3 {
            w[k] = w[k].max((x[k + 1] - y[k + 1]).abs());
        }
    }
    w
}

const PROTOCOL: [&str; 4] = [
    "Charge at 3C until 4.2 V",
    "Hold at 4.2 V until C/10",
    "Rest for 10 minutes",
    "Discharge at 1C for 20 minutes",
];

fn round_trip(p: &CellParameters) -> CellParameters {
    let text = to_bpx_json(p).unwrap();
    let back = from_bpx_json(&text, "roundtrip.json").unwrap();
    // and through TOML, as a user keeps it
    CellParameters::from_toml_str(&back.to_toml_string().unwrap(), "back.toml").unwrap()
}

/// TOML → BPX → TOML gives the same outputs (the built-in VTC5A: TUM voltage form, an
/// Arrhenius reference of its own for the electrolyte, polynomials in 1 − θ, rate constants
/// varying with θ̄, a film, a clamped diffusivity, the two-node thermal model).
#[test]
fn vtc5a_round_trips_through_bpx() {
    // with a contact resistance and a hysteresis, which BPX has no field for either
    let p = CellParameters {
        contact_resistance_ohm: 0.004,
        hysteresis: Some(fastcharge::params::Hysteresis {
            charge_v: 0.01,
            slope_v_per_k: -2e-4,
            reference_temperature_k: 298.15,
            current_scale_a: 0.2,
        }),
        ..CellParameters::vtc5a()
    };
    let back = round_trip(&p);
    let w = worst(&trace(&p, &PROTOCOL, 0.1), &trace(&back, &PROTOCOL, 0.1));
    println!(
        "VTC5A through BPX: max |dU| {:.2e} V, |dφ⁻| {:.2e} V, |dT| {:.2e} K",
        w[0], w[1], w[2]
    );
    assert!(w[0] < 1e-6 && w[1] < 1e-6 && w[2] < 1e-6, "{w:?}");
    assert_eq!(back.contact_resistance_ohm, 0.004);
    assert_eq!(back.hysteresis, p.hysteresis);
    // a second trip changes nothing in the parameterisation
    let once: Value = serde_json::from_str(&to_bpx_json(&back).unwrap()).unwrap();
    let twice: Value = serde_json::from_str(&to_bpx_json(&round_trip(&back)).unwrap()).unwrap();
    assert_close(
        &once["Parameterisation"],
        &twice["Parameterisation"],
        "Parameterisation",
    );
}

/// Numbers within 1e-12 relative, everything else equal.
fn assert_close(a: &Value, b: &Value, at: &str) {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            assert_eq!(
                x.keys().collect::<Vec<_>>(),
                y.keys().collect::<Vec<_>>(),
                "{at}"
            );
            for (k, v) in x {
                assert_close(v, &y[k], &format!("{at}.{k}"));
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{at}");
            for (k, (u, v)) in x.iter().zip(y).enumerate() {
                assert_close(u, v, &format!("{at}[{k}]"));
            }
        }
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (x - y).abs() <= 1e-12 * x.abs().max(y.abs()),
                "{at}: {x} vs {y}"
            );
        }
        _ => assert_eq!(a, b, "{at}"),
    }
}

fn chen2020_export() -> Option<PathBuf> {
    let f =
        reference_dir(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/reference"))
            .join("pybamm/Chen2020/parameters.json");
    if !f.exists() {
        eprintln!(
            "NOTICE: PyBaMM reference data not found at {}: test skipped",
            f.display()
        );
        return None;
    }
    Some(f)
}

/// A set mapped from a PyBaMM export (tables, PyBaMM voltage form, lumped thermal) round-trips.
#[test]
fn a_pybamm_set_round_trips_through_bpx() {
    let Some(f) = chen2020_export() else { return };
    let p = load_pybamm(&f).unwrap();
    let protocol = [
        "Charge at 1C until 4.2 V",
        "Hold at 4.2 V until C/10",
        "Rest for 10 minutes",
        "Discharge at 1C for 20 minutes",
    ];
    let w = worst(
        &trace(&p, &protocol, 0.1),
        &trace(&round_trip(&p), &protocol, 0.1),
    );
    assert!(w[0] < 1e-6 && w[1] < 1e-6 && w[2] < 1e-6, "{w:?}");
}

/// The BPX of Chen2020 that PyBaMM reads as its own set (tools/chen2020_bpx.py checks that
/// PyBaMM's SPMe gives the same voltage on both) against our mapping of PyBaMM's export of
/// that set, within 0.5 mV at every record (0.010 mV measured). The two differ only in the
/// functions' form — the file has the set's formulas, the export their values on 101 points,
/// read by a cubic spline (read by straight lines they were 0.87 mV off near θ⁻ = 0.1, where
/// graphite's OCP has its exp(−39 θ) term) — and with the export's OCP and electrolyte tables
/// replaced by the file's formulas the two mappings give the same outputs (≤ 1e-9 V).
#[test]
fn pybamms_chen2020_as_bpx_gives_the_mapped_sets_voltage() {
    let Some(f) = chen2020_export() else { return };
    let text = include_str!("data/chen2020.bpx.json");
    let from_bpx = from_bpx_json(text, "chen2020.bpx.json").unwrap();
    let mapped = load_pybamm(&f).unwrap();
    // the same cell: capacity, window, thermal
    assert!((from_bpx.geometric_capacity_ah() / mapped.geometric_capacity_ah() - 1.0).abs() < 1e-9);
    assert!(
        (from_bpx.thermal.whole_cell_heat_capacity_j_per_k
            / mapped.thermal.whole_cell_heat_capacity_j_per_k
            - 1.0)
            .abs()
            < 1e-9
    );
    let mut same_functions = mapped.clone();
    same_functions.negative.ocp = from_bpx.negative.ocp.clone();
    same_functions.positive.ocp = from_bpx.positive.ocp.clone();
    same_functions.electrolyte = from_bpx.electrolyte.clone();
    for (steps, soc0) in [
        (
            &["Charge at 1C until 4.2 V", "Hold at 4.2 V until C/20"][..],
            0.1,
        ),
        (&["Charge at 2C for 20 minutes"][..], 0.1),
        (&["Discharge at 1C until 3.0 V"][..], 1.0),
    ] {
        let a = trace(&from_bpx, steps, soc0);
        let w = worst(&a, &trace(&same_functions, steps, soc0));
        assert!(
            w[0] < 1e-9 && w[1] < 1e-9 && w[2] < 1e-9,
            "{steps:?}: {w:?}"
        );
        let b = trace(&mapped, steps, soc0);
        let n = a.len().min(b.len());
        let w = worst(&a[..n], &b[..n]);
        let rms = (a[..n]
            .iter()
            .zip(&b[..n])
            .map(|(x, y)| (x[1] - y[1]).powi(2))
            .sum::<f64>()
            / n as f64)
            .sqrt();
        println!(
            "{steps:?}: BPX vs mapped export: U RMS {:.3} mV, max |dU| {:.3} mV, |dφ⁻| {:.3} mV, |dT| {:.4} K",
            rms * 1e3,
            w[0] * 1e3,
            w[1] * 1e3,
            w[2]
        );
        assert!(
            w[0] <= 0.5e-3,
            "{steps:?}: {} mV (RMS {} mV)",
            w[0] * 1e3,
            rms * 1e3
        );
        assert!(
            a.len().abs_diff(b.len()) <= 1,
            "{steps:?}: {} vs {} records",
            a.len(),
            b.len()
        );
    }
}

/// A hold after a charge on a large cell (5 A h: the hold's 10C bound depletes its
/// electrolyte in one interval) holds the voltage and ends on its current.
#[test]
fn a_hold_on_a_large_cell_holds() {
    let p = from_bpx_json(include_str!("data/chen2020.bpx.json"), "chen2020.bpx.json").unwrap();
    let t = trace(
        &p,
        &["Charge at 1C until 4.2 V", "Hold at 4.2 V until C/20"],
        0.1,
    );
    let last = t.last().unwrap();
    assert!((last[1] - 4.2).abs() < 1e-3, "{last:?}");
    assert!(t.len() > 500, "{} records", t.len());
}

fn chen() -> Value {
    serde_json::from_str(include_str!("data/chen2020.bpx.json")).unwrap()
}

fn refusal(v: &Value) -> String {
    from_bpx_json(&v.to_string(), "test.json")
        .expect_err("refused")
        .to_string()
}

/// What the model has not is refused, naming the BPX field.
#[test]
fn what_the_model_has_not_is_refused_by_name() {
    let mut v = chen();
    v["Parameterisation"]["Negative electrode"]["Particle"] = serde_json::json!({"Primary": {}});
    let e = refusal(&v);
    assert!(
        e.contains("Negative electrode") && e.contains("\"Particle\"") && e.contains("blended"),
        "{e}"
    );
    let mut v = chen();
    v["Parameterisation"]["Positive electrode"]["OCP (lithiation) [V]"] =
        serde_json::json!("4 - x");
    let e = refusal(&v);
    assert!(
        e.contains("OCP (lithiation) [V]") && e.contains("hysteresis"),
        "{e}"
    );
    let mut v = chen();
    v["State"]["Degradation"] = serde_json::json!({"LLI": 0.05, "LAM: Positive electrode": 0.0, "LAM: Negative electrode": 0.0});
    let e = refusal(&v);
    assert!(e.contains("\"LLI\"") && e.contains("0.05"), "{e}");
    let mut v = chen();
    v["Parameterisation"]["Cell"]["Electrode aera [m2]"] = serde_json::json!(1.0);
    let e = refusal(&v);
    assert!(
        e.contains("Electrode aera") && e.contains("not a field"),
        "{e}"
    );
    let mut v = chen();
    v["Parameterisation"]
        .as_object_mut()
        .unwrap()
        .remove("Electrolyte");
    v["Header"]["Model"] = serde_json::json!("SPM");
    let e = refusal(&v);
    assert!(e.contains("\"Electrolyte\"") && e.contains("SPM"), "{e}");
    let mut v = chen();
    v["Parameterisation"]["Cell"]
        .as_object_mut()
        .unwrap()
        .remove("Volume [m3]");
    let e = refusal(&v);
    assert!(
        e.contains("Volume [m3]") && e.contains("heat capacity"),
        "{e}"
    );
    // our hysteresis: without its prefix the refusal says so; a misspelt entry is refused, not
    // left to its default
    let mut v = chen();
    v["Parameterisation"]["User-defined"] = serde_json::json!({"OCV hysteresis [V]": 0.01});
    let e = refusal(&v);
    assert!(
        e.contains("named with the prefix \"fastcharge: \"")
            && e.contains("\"fastcharge: OCV hysteresis temperature slope [V.K-1]\""),
        "{e}"
    );
    for key in [
        "fastcharge: OCV hysteresis [mV]",
        "fastcharge: ocv hysteresis [V]",
    ] {
        let mut v = chen();
        v["Parameterisation"]["User-defined"] = serde_json::json!({ key: 0.01 });
        let e = refusal(&v);
        assert!(
            e.contains(&format!("{key:?}: not a hysteresis entry"))
                && e.contains("\"fastcharge: OCV hysteresis [V]\""),
            "{e}"
        );
    }
}

/// Bad values get errors naming the field and, in a formula, the character.
#[test]
fn bad_values_are_named() {
    let mut v = chen();
    v["Parameterisation"]["Negative electrode"]["OCP [V]"] =
        serde_json::json!("0.2 + 1.5 * exp(-40 * x) + foo(x)");
    let e = refusal(&v);
    assert!(
        e.contains("Negative electrode")
            && e.contains("OCP [V]")
            && e.contains("position 28")
            && e.contains("foo"),
        "{e}"
    );
    let mut v = chen();
    v["Parameterisation"]["Electrolyte"]["Conductivity [S.m-1]"] =
        serde_json::json!({"x": [0, 1000, 2000], "y": [0.1, 1.0]});
    let e = refusal(&v);
    assert!(
        e.contains("Conductivity [S.m-1]") && e.contains("3 x and 2 y"),
        "{e}"
    );
    let mut v = chen();
    v["Parameterisation"]["Separator"]["Porosity"] = serde_json::json!("half");
    let e = refusal(&v);
    assert!(e.contains("Separator") && e.contains("Porosity"), "{e}");
    let mut v = chen();
    v["Parameterisation"]["Negative electrode"]["Thickness [m]"] = serde_json::json!(1.0);
    let e = refusal(&v);
    assert!(e.contains("thickness_m") && e.contains("BPX"), "{e}");
    // a formula that is not finite where the model evaluates it
    let mut v = chen();
    v["Parameterisation"]["Positive electrode"]["Diffusivity [m2.s-1]"] =
        serde_json::json!("1e-14 * (1 + x)");
    assert!(from_bpx_json(&v.to_string(), "t.json").is_ok());
    v["Parameterisation"]["Positive electrode"]["Diffusivity [m2.s-1]"] =
        serde_json::json!("1e-14 * (x - 0.5) ** 0.5");
    let e = refusal(&v);
    assert!(
        e.contains("Positive electrode") && e.contains("Diffusivity") && e.contains("> 0"),
        "{e}"
    );
    assert!(from_bpx_json("{\"Header\": 3}", "t.json")
        .unwrap_err()
        .to_string()
        .contains("Header"));
    assert!(from_bpx_json("[1, 2]", "t.json")
        .unwrap_err()
        .to_string()
        .contains("not a BPX file"));
}

/// A v0.x file (temperatures and c_e0 in the Parameterisation, no State) reads as its v1 form.
#[test]
fn legacy_files_read() {
    let v1 = from_bpx_json(include_str!("data/chen2020.bpx.json"), "v1.json").unwrap();
    let mut v = chen();
    v["Header"]["BPX"] = serde_json::json!(0.5);
    let h = v["State"]["Thermal environment"]["Heat transfer coefficient [W.m-2.K-1]"].clone();
    v.as_object_mut().unwrap().remove("State");
    v["Parameterisation"]["Cell"]["Ambient temperature [K]"] = serde_json::json!(298.15);
    v["Parameterisation"]["Cell"]["Thermal conductivity [W.m-1.K-1]"] = serde_json::json!(2.0);
    v["Parameterisation"]["Electrolyte"]["Initial concentration [mol.m-3]"] =
        serde_json::json!(1000);
    let v0 = from_bpx_json(&v.to_string(), "v0.json").unwrap();
    // v0 has no heat transfer coefficient: natural convection (10 W/(m² K)), said in the note
    assert_eq!(h, serde_json::json!(10.0));
    assert_eq!(v0.thermal.r_out_max_k_per_w, v1.thermal.r_out_max_k_per_w);
    assert!(
        v0.thermal.note.contains("natural convection"),
        "{}",
        v0.thermal.note
    );
    assert_eq!(v0.electrolyte, v1.electrolyte);
    assert_eq!(v0.negative, v1.negative);
    // but v1 fields in the wrong place are refused
    let mut v = chen();
    v["Parameterisation"]["Cell"]["Ambient temperature [K]"] = serde_json::json!(298.15);
    assert!(refusal(&v).contains("Ambient temperature"));
}

/// What a hostile probe found: each is refused naming the BPX field (and nothing overflows
/// the stack), or read as the standard means.
#[test]
fn hostile_files_are_refused_by_name() {
    type Edit = Box<dyn Fn(&mut Value)>;
    let cases: Vec<(Edit, &[&str])> = vec![
        (
            Box::new(|v| {
                v["Parameterisation"]["Negative electrode"]["Diffusivity [m2.s-1]"] = Value::String(
                    format!("{}3.3e-14{}", "(".repeat(100_000), ")".repeat(100_000)),
                )
            }),
            &["Diffusivity", "levels"],
        ),
        (
            Box::new(|v| {
                v["Parameterisation"]["User-defined"] = serde_json::json!({
                    "Negative electrode lithiation OCP [V]": "0.1 + x"})
            }),
            &["lithiation OCP", "hysteresis"],
        ),
        (
            Box::new(|v| {
                v["Parameterisation"]["Negative electrode"]["OCP [V]"] = serde_json::json!(0)
            }),
            &["OCP [V]", "constant"],
        ),
        (
            Box::new(|v| {
                v["Parameterisation"]["Negative electrode"]["OCP [V]"] =
                    serde_json::json!("0.1 + 0 * x")
            }),
            &["OCP [V]", "varies by 0.000 V"],
        ),
        (
            Box::new(|v| {
                v["Parameterisation"]["Positive electrode"]["OCP [V]"] =
                    Value::String(format!("4 - 0.5 * x{}", " + x - x".repeat(5000)))
            }),
            &["Positive electrode", "OCP [V]", "at most 2000"],
        ),
        (
            Box::new(|v| {
                v["Parameterisation"]["Negative electrode"]["OCP [V]"] =
                    serde_json::json!({"x": [0.3, 0.5], "y": [0.2, 0.1]})
            }),
            &["OCP [V]", "covering the stoichiometry window"],
        ),
        (
            Box::new(|v| {
                v["Parameterisation"]["Negative electrode"]["Diffusivity [m2.s-1]"] =
                    serde_json::json!(-3.3e-14)
            }),
            &["Negative electrode", "Diffusivity", "> 0"],
        ),
        (
            Box::new(|v| {
                v["State"]["Initial conditions"]["Initial electrolyte concentration [mol.m-3]"] =
                    serde_json::json!(-5)
            }),
            &["Initial electrolyte concentration", "-5"],
        ),
        (
            Box::new(|v| {
                v["Parameterisation"]["Separator"]["Transport efficiency"] = serde_json::json!(0.6)
            }),
            &["Separator", "transport efficiency 0.6 above the porosity"],
        ),
        (
            Box::new(|v| {
                v["Parameterisation"]["Positive electrode"]["Minimum stoichiometry"] =
                    serde_json::json!(0.99)
            }),
            &[
                "Positive electrode",
                "Minimum stoichiometry",
                "minimum < maximum",
            ],
        ),
        (
            Box::new(|v| {
                v["Parameterisation"]["Cell"]["Lower voltage cut-off [V]"] = serde_json::json!(4.3)
            }),
            &["Lower voltage cut-off", "lower < upper"],
        ),
        (
            Box::new(|v| {
                v["Parameterisation"]["Cell"]["Electrode area [m2]"] = serde_json::json!(1e308)
            }),
            &["Electrode area", "≤ 100"],
        ),
        (
            Box::new(|v| {
                v["Parameterisation"]["Cell"]["Reference temperature [K]"] = serde_json::json!(0)
            }),
            &["Reference temperature", "[150, 500]"],
        ),
        (
            Box::new(|v| v["Parameterisation"]["User-defined"] = serde_json::json!([1, 2])),
            &["User-defined", "expected an object"],
        ),
        (
            Box::new(|v| {
                v["Parameterisation"]["User-defined"] = serde_json::json!({
                    "fastcharge: Core heat capacity [J.K-1]": 40.0})
            }),
            &["all six", "Surface heat capacity"],
        ),
        (
            Box::new(|v| {
                v["Parameterisation"]["Positive electrode"]["Particle radius [m]"] =
                    serde_json::json!(1.0)
            }),
            &[
                "Parameterisation.Positive electrode.\"Particle radius [m]\"",
                "mapped to positive.particle_radius_m",
            ],
        ),
    ];
    for (k, (edit, needles)) in cases.iter().enumerate() {
        let mut v = chen();
        edit(&mut v);
        let e = refusal(&v);
        for n in *needles {
            assert!(
                e.contains(n),
                "case {k}: {n:?} not in {}",
                &e[..e.len().min(400)]
            );
        }
        assert!(
            e.len() < 1000,
            "case {k}: a message of {} characters",
            e.len()
        );
    }
    // adiabatic (h = 0, PyBaMM's default) reads as the largest outer resistance
    let mut v = chen();
    v["State"]["Thermal environment"]["Heat transfer coefficient [W.m-2.K-1]"] =
        serde_json::json!(0);
    let p = from_bpx_json(&v.to_string(), "adiabatic.json").unwrap();
    assert!(
        (p.thermal.r_out_max_k_per_w - 1e4).abs() < 1e-6,
        "{}",
        p.thermal.r_out_max_k_per_w
    );
}

/// A file read and written again keeps its description (no growth, no local path), writes
/// what PyBaMM needs (an entropic change, the lumped cell) and a conductivity the model takes.
#[test]
fn exports_are_stable_and_complete() {
    let p = CellParameters::vtc5a();
    let once = to_bpx_json(&p).unwrap();
    let back = from_bpx_json(&once, "/some/where/vtc5a.json").unwrap();
    let twice = to_bpx_json(&back).unwrap();
    let thrice = to_bpx_json(&from_bpx_json(&twice, "/else/where/x.json").unwrap()).unwrap();
    let d = |t: &str| {
        let v: Value = serde_json::from_str(t).unwrap();
        v["Header"]["Description"].as_str().unwrap().to_string()
    };
    assert_eq!(d(&once), d(&twice));
    assert_eq!(d(&twice), d(&thrice));
    assert!(!d(&twice).contains("/some/where"), "{}", d(&twice));
    let v: Value = serde_json::from_str(&once).unwrap();
    for side in ["Negative electrode", "Positive electrode"] {
        let e = &v["Parameterisation"][side];
        assert_eq!(
            e["Entropic change coefficient [V.K-1]"],
            serde_json::json!(0.0)
        );
        assert!(e["Conductivity [S.m-1]"].as_f64().unwrap() <= 1e9);
    }
    for k in [
        "Volume [m3]",
        "Density [kg.m-3]",
        "Specific heat capacity [J.K-1.kg-1]",
        "External surface area [m2]",
    ] {
        assert!(
            v["Parameterisation"]["Cell"][k].as_f64().unwrap() > 0.0,
            "{k}"
        );
    }
    assert!(d(&once).contains("TUM voltage form"), "{}", d(&once));
    // without our User-defined entries the file is still a valid cell for us
    let mut bare = v.clone();
    bare["Parameterisation"]
        .as_object_mut()
        .unwrap()
        .remove("User-defined");
    let q = from_bpx_json(&bare.to_string(), "bare.json").unwrap();
    assert_eq!(q.voltage_form, fastcharge::params::VoltageForm::Pybamm);
    let c = p.thermal.whole_cell_heat_capacity_j_per_k;
    assert!((q.thermal.whole_cell_heat_capacity_j_per_k / c - 1.0).abs() < 1e-12);
    assert!((q.thermal.r_out_max_k_per_w / p.thermal.r_out_max_k_per_w - 1.0).abs() < 1e-12);
}
