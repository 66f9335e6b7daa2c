//! The command line: results written whole, bad input named, nothing written on error.
use std::process::Command;

fn fc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_fastcharge"))
}

#[test]
fn simulate_writes_timeseries_summary_and_plot() {
    let dir = std::env::temp_dir().join(format!("fc-cli-{}", std::process::id()));
    let out = fc()
        .args([
            "simulate",
            "--current",
            "6",
            "--until-soc",
            "0.3",
            "--grid",
            "paper",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next().unwrap(), "time_s,current_A,voltage_V,anode_potential_V,core_temperature_K,surface_temperature_K,soc,r_out_K_per_W,heat_W");
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert!(rows.len() > 250 && rows.iter().all(|r| r.iter().all(|v| v.is_finite())));
    assert!((rows.last().unwrap()[6] - 0.3).abs() < 2e-3);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["summary"]["end_reason"]["reason"], "soc_target");
    assert!(std::fs::metadata(dir.join("plot.png")).unwrap().len() > 10_000);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_input_is_named_and_writes_nothing() {
    let dir = std::env::temp_dir().join(format!("fc-cli-bad-{}", std::process::id()));
    for (args, needle) in [
        (
            vec!["simulate", "--current", "6", "--soc-start", "1.5"],
            "soc_start",
        ),
        (vec!["simulate", "--cccv", "6"], "--cccv"),
        (
            vec!["simulate", "--current", "6", "--grid", "1,2,3,4"],
            "grid.radial_intervals",
        ),
        (
            vec!["simulate", "--current", "6", "--r-out=-3"],
            "r_out_k_per_w",
        ),
        (
            vec!["simulate", "--current", "6", "--cell", "nonexistent.toml"],
            "--cell",
        ),
        (
            vec!["simulate", "--current", "6", "--capacity-ah", "0"],
            "capacity.capacity_ah",
        ),
    ] {
        let out = fc().args(&args).arg("--out").arg(&dir).output().unwrap();
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(!dir.join("timeseries.csv").exists());
    }
}
