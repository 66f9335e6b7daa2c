//! Same equations as the published model: with the TUM grid and the TUM run's own inputs,
//! voltage and anode potential within 0.3 mV of the TUM model's output at every second (what
//! `docs/architecture.md` claims, 0.2 mV measured, with margin for other machines' rounding).
use fastcharge::reference::{compare_tum, reference_dir, TUM_CASES};
use fastcharge::GridSpec;
use std::path::PathBuf;

fn tum_dir() -> Option<PathBuf> {
    let d =
        reference_dir(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/reference"))
            .join("tum-model");
    if d.join("summary.json").exists() {
        Some(d)
    } else {
        eprintln!(
            "NOTICE: TUM reference data not found at {}: test skipped",
            d.display()
        );
        None
    }
}

#[test]
fn tum_scheme_matches_published_model_within_0_3_mv() {
    let Some(dir) = tum_dir() else { return };
    for case in TUM_CASES {
        let c = compare_tum(&dir, case, GridSpec::tum()).unwrap();
        println!(
            "{case}: max |dU| = {:.3} mV, max |dphi| = {:.3} mV, RMSE vs measured {:.2} mV (TUM {:.2} mV)",
            c.max_voltage_diff_v * 1e3,
            c.max_anode_potential_diff_v * 1e3,
            c.rmse_v * 1e3,
            c.tum_rmse_v * 1e3
        );
        assert!(c.max_voltage_diff_v < 0.3e-3, "{case}: {c:?}");
        assert!(c.max_anode_potential_diff_v < 0.3e-3, "{case}: {c:?}");
    }
}
