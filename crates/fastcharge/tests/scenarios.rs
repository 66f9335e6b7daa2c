//! Issue 12 item 3: scenario files. The paper's study is a scenario file; files round-trip;
//! bad files are named with the line or the scenario and field; sensors and an estimator in a
//! scenario put the loop through them.

use fastcharge::paper::{run_scenario, scenarios, ScenarioFile, BUILTIN_SCENARIOS};
use fastcharge::{CellParameters, GridSpec};

#[test]
fn the_paper_is_a_scenario_file_that_round_trips() {
    let list = scenarios();
    assert_eq!(list.len(), 54);
    assert!(list.iter().any(|s| s.id() == "ambient_20C_MPC"));
    let f = ScenarioFile {
        cell: Some("vtc5a".into()),
        grid: Some("paper".into()),
        scenarios: list.clone(),
    };
    let text = f.to_toml().unwrap();
    let back = ScenarioFile::parse(&text, "written").unwrap();
    assert_eq!(back, f);
    // the built-in file is the one the study reads
    assert_eq!(
        ScenarioFile::parse(BUILTIN_SCENARIOS, "b")
            .unwrap()
            .scenarios,
        list
    );
}

#[test]
fn bad_scenario_files_are_named() {
    let cases = [
        (
            "[[scenario]]\nscenario = \"x\"\nambient_c = 20.0\nsoc_targt = 0.7\n[scenario.controller]\ntype = \"mpc\"\n",
            &["soc_targt", "soc_target", "line 4"][..],
        ),
        (
            "[[scenario]]\nscenario = \"x\"\nambient_c = 20.0\n[scenario.controller]\ntype = \"mpcc\"\n",
            &["mpcc", "cccv", "line 5"][..],
        ),
        (
            "[[scenario]]\nscenario = \"a\"\nambient_c = 20.0\n[scenario.controller]\ntype = \"pid\"\n[[scenario]]\nscenario = \"b\"\nambient_c = 190.0\n[scenario.controller]\ntype = \"pid\"\n",
            &["scenario[1].ambient_c", "190"][..],
        ),
        (
            "[[scenario]]\nscenario = \"a\"\nambient_c = 20.0\n[scenario.controller]\ntype = \"mpc\"\nbta = 1.0\n",
            &["bta", "beta"][..],
        ),
        ("cell = \"vtc5a\"\nscenario = []\n", &["at least one scenario"][..]),
        // names become file names: no paths; each run its own id
        (
            "[[scenario]]\nscenario = \"../../escape\"\nambient_c = 20.0\n[scenario.controller]\ntype = \"pid\"\n",
            &["scenario[0].scenario", "no path"][..],
        ),
        (
            "[[scenario]]\nscenario = \"a\"\nambient_c = 20.0\n[scenario.controller]\ntype = \"pid\"\n[[scenario]]\nscenario = \"a\"\nambient_c = 30.0\n[scenario.controller]\ntype = \"pid\"\n",
            &["scenario[1]", "a_PID", "scenario[0]"][..],
        ),
    ];
    for (text, want) in cases {
        let e = ScenarioFile::parse(text, "f.toml").unwrap_err().to_string();
        for w in want {
            assert!(e.contains(w), "{w:?} not in {e}");
        }
    }
}

/// Sensors and an EKF in a scenario: the loop runs through them (the estimate is not the
/// truth); the open-loop estimator with ideal sensors written out gives the paper's run.
#[test]
fn scenarios_with_sensors_and_an_estimator() {
    let text = r#"
[[scenario]]
scenario = "bms"
ambient_c = 20.0
soc_target = 0.3

[scenario.controller]
type = "cccv"
current_a = 10.0
r_out_k_per_w = 14.0

[scenario.sensors]
sample_period_s = 1.0
seed = 7
voltage = { sigma = 0.002 }
surface_temperature = { sigma = 0.2 }
current = { sigma = 0.01, bias = 0.02 }

[scenario.estimator]
kind = "ekf"

[[scenario]]
scenario = "plain"
ambient_c = 20.0
soc_target = 0.3

[scenario.controller]
type = "cccv"
current_a = 10.0
r_out_k_per_w = 14.0

[[scenario]]
scenario = "plain"
variant = "open-loop"
ambient_c = 20.0
soc_target = 0.3

[scenario.controller]
type = "cccv"
current_a = 10.0
r_out_k_per_w = 14.0

[scenario.estimator]
kind = "open_loop"
"#;
    let f = ScenarioFile::parse(text, "bms.toml").unwrap();
    let cell = CellParameters::vtc5a();
    let r: Vec<_> = f
        .scenarios
        .iter()
        .map(|s| run_scenario(&cell, GridSpec::paper(), s).unwrap())
        .collect();
    let e = &r[0].result.records;
    let meas_diff = e
        .iter()
        .map(|q| (q.estimate.measured_voltage_v - q.outputs.voltage_v).abs())
        .fold(0.0, f64::max);
    assert!(
        meas_diff > 1e-3,
        "the noisy voltage reads the truth: {meas_diff}"
    );
    assert!(e.iter().any(|q| q.estimate.soc != q.outputs.soc));
    // the open-loop estimator and ideal sensors, written out, are the default loop
    assert_eq!(r[1].result.records.len(), r[2].result.records.len());
    for (a, b) in r[1].result.records.iter().zip(&r[2].result.records) {
        assert_eq!(a.outputs.voltage_v, b.outputs.voltage_v);
        assert_eq!(a.current_a, b.current_a);
    }
}
