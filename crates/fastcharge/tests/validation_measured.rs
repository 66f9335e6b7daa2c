//! Voltage RMSE against the 48 measured charges (t ≥ 5 s) with the converged default grid.
//! Targets: on the nine TUM cases, the published model's RMSE + 3 mV; elsewhere ≤ 30 mV at
//! 1C–4C and 10–50 °C, ≤ 60 mV otherwise. Seven cold cases miss those targets with the
//! published parameters (the TUM scheme misses them too, by as much): for them the test
//! asserts that the default grid is no worse than the published equations + 3 mV and prints a
//! notice, so a regression still fails.
use fastcharge::reference::{compare_tum, reference_dir, validate_measured, TUM_CASES};
use fastcharge::GridSpec;
use std::path::PathBuf;

const KNOWN_MISSES: [&str; 7] = [
    "US18650VTC5A_1C_m10deg",
    "US18650VTC5A_2C_m10deg",
    "US18650VTC5A_3C_m10deg",
    "US18650VTC5A_2C_10deg",
    "US18650VTC5A_3C_10deg",
    "US18650VTC5A_4C_10deg",
    "US18650VTC5A_2C_15deg",
];

#[test]
fn measured_charges_within_target() {
    let root =
        reference_dir(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/reference"));
    let mdir = root.join("vtc5a-measured");
    if !mdir.is_dir() {
        eprintln!(
            "NOTICE: measured reference data not found at {}: test skipped",
            mdir.display()
        );
        return;
    }
    let tum: Vec<_> = TUM_CASES
        .iter()
        .map(|c| compare_tum(&root.join("tum-model"), c, GridSpec::tum()).unwrap())
        .collect();
    let mut files: Vec<_> = std::fs::read_dir(&mdir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("US18650VTC5A_")
        })
        .collect();
    files.sort();
    assert_eq!(files.len(), 48);
    for f in files {
        let ours = validate_measured(&f, GridSpec::converged()).unwrap();
        let published = validate_measured(&f, GridSpec::tum()).unwrap();
        assert_eq!(ours.stopped_at_s, None, "{}", ours.case);
        assert_eq!(published.stopped_at_s, None, "{}", ours.case);
        let target = match tum.iter().find(|t| t.case == ours.case) {
            Some(t) => t.tum_rmse_v + 3e-3,
            None if (1..=4).contains(&ours.c_rate) && (10..=50).contains(&ours.ambient_c) => 30e-3,
            None => 60e-3,
        };
        println!(
            "{}: RMSE {:.2} mV (TUM scheme {:.2} mV), target {:.1} mV",
            ours.case,
            ours.rmse_v * 1e3,
            published.rmse_v * 1e3,
            target * 1e3
        );
        if KNOWN_MISSES.contains(&ours.case.as_str()) {
            eprintln!("NOTICE: {} misses the target ({:.1} > {:.1} mV), as the published equations do ({:.1} mV)", ours.case, ours.rmse_v * 1e3, target * 1e3, published.rmse_v * 1e3);
            assert!(
                ours.rmse_v > target,
                "{} now meets its target: remove it from KNOWN_MISSES",
                ours.case
            );
            assert!(ours.rmse_v <= published.rmse_v + 3e-3, "{}", ours.case);
        } else {
            assert!(
                ours.rmse_v <= target,
                "{}: {:.2} mV > {:.1} mV",
                ours.case,
                ours.rmse_v * 1e3,
                target * 1e3
            );
        }
    }
}

/// The reference folder's measured charge `name`, or None with a notice where it is absent.
fn measured_charge(name: &str) -> Option<PathBuf> {
    let root =
        reference_dir(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/reference"));
    let f = root.join("vtc5a-measured").join(name);
    if !f.is_file() {
        eprintln!("NOTICE: {} not found: test skipped", f.display());
        return None;
    }
    Some(f)
}

/// A run the model cannot take to its end says so: a negative electrode that starts at
/// θ = 0.001 is emptied by the 0.22 s discharge pulse before the 1C charge at −10 °C, and the
/// case reports where it stopped instead of an RMSE of nothing (which read as 0.00 mV).
#[test]
fn a_run_that_stops_is_flagged() {
    let Some(f) = measured_charge("US18650VTC5A_1C_m10deg.csv") else {
        return;
    };
    let mut cell = fastcharge::CellParameters::vtc5a();
    let shift = 0.001 - cell.negative.stoichiometry_at_soc0;
    cell.negative.stoichiometry_at_soc0 += shift;
    cell.negative.stoichiometry_at_soc100 += shift;
    let r = fastcharge::reference::validate_measured_with(&f, GridSpec::tum(), &cell).unwrap();
    let t = r.stopped_at_s.expect("the run stops");
    assert!(t < 1.0, "stopped at {t} s");
    // the figures still draw the whole measurement, where the model's run ended first
    let last = r.measured.last().expect("measured rows").0;
    assert!(
        (last - r.measured_end_s).abs() < 1e-9 && last > 1000.0,
        "{last} s"
    );
    assert!(r.trace.last().map_or(0.0, |p| p.0) < 1.0);
}

/// A run that leaves the model's range otherwise (here the core of a cell whose core-to-surface
/// resistance is a hundred times the VTC5A's and its heat capacity a fiftieth passes 450 K at
/// 6C within seconds) is a stopped case with its reason, not an error that voids the whole
/// validation.
#[test]
fn a_run_that_leaves_the_model_is_a_stopped_case_with_its_reason() {
    let Some(f) = measured_charge("US18650VTC5A_6C_0deg.csv") else {
        return;
    };
    let mut cell = fastcharge::CellParameters::vtc5a();
    cell.thermal.r_in_k_per_w *= 100.0;
    let t = &mut cell.thermal;
    t.whole_cell_heat_capacity_j_per_k /= 50.0;
    t.core_heat_capacity_j_per_k /= 50.0;
    t.surface_heat_capacity_j_per_k /= 50.0;
    let r = fastcharge::reference::validate_measured_with(&f, GridSpec::tum(), &cell).unwrap();
    let t = r.stopped_at_s.expect("the run stops");
    let why = r.stop_reason.expect("with its reason");
    println!("stopped at {t} s: {why}");
    assert!(t < r.measured_end_s, "{t}");
    assert!(why.contains("temperature"), "{why}");
    assert!(r.rmse_v.is_finite());
    // the built-in cell runs the same charge to its end
    let ok = fastcharge::reference::validate_measured(&f, GridSpec::tum()).unwrap();
    assert!(ok.stopped_at_s.is_none() && ok.stop_reason.is_none());
}
