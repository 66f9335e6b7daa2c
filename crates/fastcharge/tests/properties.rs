//! Properties over random valid inputs (proptest): whatever a user's controller asks within
//! the allowed ranges, the model conserves lithium, salt and charge, keeps every output finite
//! (or ends with a named error), and stepping from a saved state repeats itself.
use fastcharge::{CellParameters, GridSpec, Inputs, Model, Stepper, ThermalMode};
use proptest::prelude::*;

fn stepper(thermal: ThermalMode) -> Stepper {
    Stepper::new(Model::new(CellParameters::vtc5a(), GridSpec::paper(), thermal).unwrap())
}

/// A short random protocol: (current A, R_out K/W, dt s) per interval.
fn protocol() -> impl Strategy<Value = Vec<(f64, f64, f64)>> {
    prop::collection::vec((-10.0..15.0f64, 4.2..14.0f64, 0.2..30.0f64), 1..12)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, .. ProptestConfig::default() })]

    /// Lithium in the solids and salt in the electrolyte are conserved; the SOC moves by the
    /// charge passed; every output is finite. A step that reaches a physical end of the cell
    /// (a particle full or empty) is a named error, and the run stops there.
    #[test]
    fn conservation_and_finite_outputs(
        soc0 in 0.05..0.9f64,
        ambient_c in -10.0..45.0f64,
        steps in protocol(),
    ) {
        let mut st = stepper(ThermalMode::TwoNode);
        let amb = ambient_c + 273.15;
        let mut s = st.initial_state(soc0, amb).unwrap();
        let u0 = Inputs { current_a: 0.0, r_out_k_per_w: 14.0, ambient_k: amb };
        let li0 = st.model.solid_lithium_mol(&s.x, &u0);
        let salt0 = st.model.electrolyte_salt_mol_per_m2(&s.x);
        let cap = st.model.capacity_ah();
        let mut q_ah = 0.0;
        for (i, r, dt) in steps {
            let u = Inputs { current_a: i, r_out_k_per_w: r, ambient_k: amb };
            match st.step(&s, &u, dt) {
                Ok((ns, y)) => {
                    s = ns;
                    q_ah += i * dt / 3600.0;
                    for v in [y.voltage_v, y.anode_potential_v, y.core_temperature_k,
                              y.surface_temperature_k, y.soc, y.heat_w, y.ocv_v] {
                        prop_assert!(v.is_finite(), "{y:?}");
                    }
                    prop_assert!((y.soc - (soc0 + q_ah / cap)).abs() < 1e-6,
                        "SOC {} vs coulomb {}", y.soc, soc0 + q_ah / cap);
                }
                Err(e) => {
                    prop_assert!(!e.to_string().is_empty());
                    break;
                }
            }
        }
        let li = st.model.solid_lithium_mol(&s.x, &u0);
        prop_assert!(((li - li0) / li0).abs() < 1e-9, "lithium {li} vs {li0}");
        let salt = st.model.electrolyte_salt_mol_per_m2(&s.x);
        prop_assert!(((salt - salt0) / salt0).abs() < 1e-9, "salt {salt} vs {salt0}");
    }

    /// Stepping on from a saved state gives bit-identical results, whatever came before.
    #[test]
    fn stepping_from_a_saved_state_repeats(
        soc0 in 0.1..0.7f64,
        before in protocol(),
        after in protocol(),
    ) {
        let mut st = stepper(ThermalMode::TwoNode);
        let mut s = st.initial_state(soc0, 293.15).unwrap();
        for (i, r, dt) in before {
            let u = Inputs { current_a: i.abs(), r_out_k_per_w: r, ambient_k: 293.15 };
            match st.step(&s, &u, dt) {
                Ok((ns, _)) => s = ns,
                Err(_) => break,
            }
        }
        let saved = s.clone();
        let run = |st: &mut Stepper, mut s: fastcharge::CellState| {
            let mut out = vec![];
            for &(i, r, dt) in &after {
                let u = Inputs { current_a: i.abs(), r_out_k_per_w: r, ambient_k: 293.15 };
                match st.step(&s, &u, dt) {
                    Ok((ns, y)) => { s = ns; out.push(y.voltage_v.to_bits()); }
                    Err(e) => { out.push(e.to_string().len() as u64); break; }
                }
            }
            out
        };
        let first = run(&mut st, saved.clone());
        let second = run(&mut st, saved);
        prop_assert_eq!(first, second);
    }
}
