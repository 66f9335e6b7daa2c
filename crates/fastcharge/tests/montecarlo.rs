//! The Monte Carlo sweep: shards merge into the same summary bit for bit, a failed sample is
//! recorded and counted, the interval is Wilson's, bad settings are named.
use fastcharge::montecarlo::{
    parse_samples_csv, run_sample, samples_csv, summarise, summary_csv, wilson_interval,
    MonteCarloSpec, SampleResult, Shard,
};
use fastcharge::{CellParameters, GridSpec};

/// A quick sweep: PID on both estimators, coarse grids, 10 → 30 % SOC.
fn small() -> MonteCarloSpec {
    let mut s = MonteCarloSpec::issue10();
    s.candidates = vec!["pid+open-loop".into(), "pid+ekf".into()];
    s.samples = 4;
    s.soc_target = 0.3;
    s.plant_grid = GridSpec::finite_volume(8, 4, 2, 4);
    s.model_grid = GridSpec::finite_volume(8, 4, 2, 4);
    s
}

fn run(spec: &MonteCarloSpec, shard: Shard) -> Vec<SampleResult> {
    let p = CellParameters::vtc5a();
    shard
        .samples(spec.samples)
        .flat_map(|i| run_sample(spec, &p, spec.draw(i)).unwrap())
        .collect()
}

#[test]
fn shards_merge_into_the_same_summary_bit_for_bit() {
    let spec = small();
    spec.validate().unwrap();
    let all = run(&spec, Shard::ALL);
    assert_eq!(all.len(), 8);
    assert!(all.iter().all(|r| r.failure.is_empty()), "{all:?}");
    // shards in reverse order, through their CSV files
    let mut merged = vec![];
    for i in [2, 1, 0] {
        let shard = Shard { index: i, count: 3 };
        let text = samples_csv(&spec, &run(&spec, shard));
        merged.extend(parse_samples_csv(&text, "shard").unwrap());
    }
    fastcharge::montecarlo::check_coverage(&spec, &merged).unwrap();
    let a = summary_csv(&summarise(&spec, 500.0, &all));
    let b = summary_csv(&summarise(&spec, 500.0, &merged));
    assert_eq!(a, b);
    // a step's CPU time is its own, within its wall time (and the EKF's steps take some)
    for r in &all {
        assert!(r.step_cpu_ms_max <= r.step_ms_max + 0.5, "{r:?}");
        if r.candidate == "pid+ekf" {
            assert!(r.step_cpu_ms_max > 0.0, "{r:?}");
        }
    }
    // the numbers survive the CSV exactly (the wall times too)
    let back = parse_samples_csv(&samples_csv(&spec, &all), "all").unwrap();
    assert_eq!(back, all);
    // a non-finite number or a stranger's candidate in a shard file is refused by name
    let text = samples_csv(&spec, &all[..1]);
    let field = format!(",soc_target,{},", all[0].charge_time_s);
    assert!(text.contains(&field));
    let bad = text.replace(&field, ",soc_target,NaN,");
    let e = parse_samples_csv(&bad, "bad.csv").unwrap_err();
    assert!(e.to_string().contains("charge_time_s"), "{e}");
    let mut stranger = all[0].clone();
    stranger.candidate = "mpc+ekf".into();
    let e = fastcharge::montecarlo::check_coverage(&spec, &[stranger]).unwrap_err();
    assert!(e.to_string().contains("mpc+ekf"), "{e}");
    // a missing shard is named
    let part: Vec<_> = merged.into_iter().filter(|r| r.draw.index != 2).collect();
    let e = fastcharge::montecarlo::check_coverage(&spec, &part).unwrap_err();
    assert!(e.to_string().contains("sample 2"), "{e}");
    // the draws differ from sample to sample and repeat for the same index
    assert_ne!(spec.draw(0), spec.draw(1));
    assert_eq!(spec.draw(3), spec.draw(3));
    // the EKF removes the initial SOC error the open-loop estimator keeps to the end (and
    // stops the charge on)
    let mean = |c: &str| {
        let v: Vec<f64> = all
            .iter()
            .filter(|r| r.candidate == c)
            .map(|r| (r.estimated_soc_end - r.soc_end).abs())
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    assert!(mean("pid+open-loop") > 0.05, "{}", mean("pid+open-loop"));
    assert!(mean("pid+ekf") < 0.3 * mean("pid+open-loop"));
}

#[test]
fn a_failed_sample_is_recorded_counted_and_leaves_no_nan() {
    let spec = small();
    let mut rows = run(&spec, Shard { index: 0, count: 4 });
    let mut bad = rows[0].clone();
    bad.draw = spec.draw(1);
    bad.failure = "plant: the negative particle is full".into();
    rows.push(bad);
    let text = samples_csv(&spec, &rows);
    let back = parse_samples_csv(&text, "t").unwrap();
    assert_eq!(back[2].failure, "plant: the negative particle is full");
    let s = summarise(&spec, 500.0, &back);
    let c = &s.candidates[0];
    assert_eq!((c.samples, c.failed), (2, 1));
    assert!(c.violations >= 1);
    let csv = summary_csv(&s);
    assert!(!csv.to_lowercase().contains("nan"), "{csv}");
    // a sweep of nothing still summarises to numbers
    let empty = summary_csv(&summarise(&spec, 500.0, &[]));
    assert!(!empty.to_lowercase().contains("nan"), "{empty}");
}

#[test]
fn wilson_interval_matches_known_values() {
    let (lo, hi) = wilson_interval(0, 1000);
    assert_eq!(lo, 0.0);
    assert!((hi - 0.003825).abs() < 2e-6, "{hi}");
    let (lo, hi) = wilson_interval(5, 100);
    assert!(
        (lo - 0.02154).abs() < 1e-4 && (hi - 0.11175).abs() < 1e-4,
        "{lo} {hi}"
    );
}

#[test]
fn bad_montecarlo_settings_are_named() {
    for (s, field) in [
        ("3/2", "shard"),
        ("a/b", "shard"),
        ("1", "shard"),
        ("0/0", "shard"),
    ] {
        assert_eq!(Shard::parse(s).unwrap_err().field, field, "{s}");
    }
    assert_eq!(Shard::parse("1/4").unwrap(), Shard { index: 1, count: 4 });
    type Edit = Box<dyn Fn(&mut MonteCarloSpec)>;
    let cases: Vec<(Edit, &str)> = vec![
        (Box::new(|s| s.samples = 0), "samples"),
        (
            Box::new(|s| s.candidates = vec!["lqr+ekf".into()]),
            "controller",
        ),
        (
            Box::new(|s| s.candidates = vec!["pid+ekf".into(), "pid+ekf".into()]),
            "controller",
        ),
        (Box::new(|s| s.candidates.clear()), "controller"),
        (Box::new(|s| s.mismatch.r_in = -0.2), "mismatch.r_in"),
        (Box::new(|s| s.mismatch.capacity = 0.8), "mismatch.capacity"),
        (Box::new(|s| s.soc_target = s.soc_start), "soc_target"),
        (
            // at the top of the ambient range, a 3 K hotter guess is outside the model's
            Box::new(|s| s.ambient_c = 149.0),
            "initial_temperature_error_k",
        ),
        (
            Box::new(|s| s.judge.max_voltage_v = f64::NAN),
            "judge.max_voltage_v",
        ),
        (
            Box::new(|s| s.model_grid.radial_intervals = 0),
            "model_grid.radial_intervals",
        ),
        (
            Box::new(|s| s.sensors.voltage.sigma = -1.0),
            "sensors.voltage.sigma",
        ),
        (
            Box::new(|s| s.initial_soc_error = f64::NAN),
            "initial_soc_error",
        ),
        (Box::new(|s| s.backoff.sigmas = -1.0), "mpc.backoff.sigmas"),
        (Box::new(|s| s.soc_target = 0.05), "soc_target"),
    ];
    for (f, field) in cases {
        let mut s = small();
        f(&mut s);
        let e = s.validate().unwrap_err();
        assert_eq!(e.field, field, "{e}");
    }
}

/// `mpc+oracle` is the MPC that knows the plant: on the model's own cell it is the nominal
/// MPC to the last bit; on a plant with a higher R_in it keeps the core at its limit where the
/// MPC predicting with the nominal cell (open loop, no back-off) overheats it, and pays for it
/// in charge time.
#[test]
fn the_oracle_knows_the_plant() {
    let mut spec = small();
    spec.candidates = vec!["mpc+oracle".into(), "mpc+open-loop".into()];
    spec.soc_target = 0.8;
    spec.ekf = Default::default();
    // the others' model coarser than the plant: the oracle still predicts with the plant's own
    spec.model_grid = GridSpec::finite_volume(6, 3, 2, 3);
    spec.validate().unwrap();
    let p = CellParameters::vtc5a();
    let nominal = fastcharge::montecarlo::nominal_mpc_time_s(&spec, &p).unwrap();
    let mut draw = spec.draw(0);
    draw.mismatch = Default::default();
    draw.soc_error = 0.0;
    let exact = run_sample(&spec, &p, draw).unwrap();
    assert_eq!(exact[0].charge_time_s, nominal);
    draw.mismatch.r_in = 1.3;
    let hot = run_sample(&spec, &p, draw).unwrap();
    let (oracle, blind) = (&hot[0], &hot[1]);
    assert!(oracle.failure.is_empty() && blind.failure.is_empty());
    let limit_k = 45.0 + 273.15;
    assert!(
        oracle.max_core_temperature_k <= limit_k + 0.05,
        "{oracle:?}"
    );
    assert!(blind.max_core_temperature_k > limit_k + 0.5, "{blind:?}");
    assert!(
        oracle.charge_time_s > nominal + 10.0,
        "{} vs {nominal}",
        oracle.charge_time_s
    );
    // the oracle reads the true state: no estimation error
    assert_eq!(oracle.soc_error_max, 0.0);
}

/// The real-time MPC (`mpc-rti`: one QP per control step) and a reduced-state filter (the EKF
/// on a coarser grid than the MPC's, its estimate carried onto the MPC's grid by the state
/// map) run the sweep: every charge completes on both plants, the RTI charge is the SQP's
/// within 1 %, and the reduced filter (8/4/3/4 for the converged MPC) keeps its φ⁻ error
/// from 120 s on (the drawn mismatch's included) within 1.5 mV of the full filter's
/// (measured 4.6 and 3.7 mV against 4.1 and 3.2 mV) and its SOC error within 2.5 % (measured
/// 0.9 and 1.2 %, where the full filter's is 0.2 %: at 120 s the coarse model's own voltage
/// error under 11 A still sits partly in its SOC). A state map onto the TUM scheme is refused
/// by name.
#[test]
fn the_real_time_mpc_and_a_reduced_state_filter_run_the_sweep() {
    use fastcharge::control::mpc::MpcMode;
    use fastcharge::paper::ControllerSpec;
    let mut spec = small();
    spec.candidates = vec!["mpc+ekf".into(), "mpc-rti+ekf".into()];
    spec.samples = 2;
    // the README's reduced-state filter beside the converged MPC on the converged plant
    spec.plant_grid = GridSpec::converged();
    spec.model_grid = GridSpec::converged();
    spec.estimator_grid = Some(GridSpec::finite_volume(8, 4, 3, 4));
    spec.validate().unwrap();
    let c = spec.parsed_candidates().unwrap();
    assert!(matches!(&c[1].controller, ControllerSpec::Mpc(m) if m.mode == MpcMode::Rti));
    let rows = run(&spec, Shard::ALL);
    assert_eq!(rows.len(), 4);
    for r in &rows {
        println!(
            "{} sample {}: {} s, SOC error {:.4}, φ⁻ error {:.2} mV",
            r.candidate,
            r.draw.index,
            r.charge_time_s,
            r.soc_error_max,
            r.anode_potential_error_max_v * 1e3
        );
        assert!(r.failure.is_empty() && r.end == "soc_target", "{r:?}");
        assert!(
            r.soc_error_max < 0.05 && r.anode_potential_error_max_v < 5e-3,
            "{r:?}"
        );
    }
    for pair in rows.chunks(2) {
        let (sqp, rti) = (&pair[0], &pair[1]);
        assert!(
            (rti.charge_time_s / sqp.charge_time_s - 1.0).abs() < 0.01,
            "{pair:?}"
        );
    }
    let mut full = spec.clone();
    full.estimator_grid = None;
    for (a, b) in rows.iter().zip(run(&full, Shard::ALL)) {
        println!(
            "  full filter: SOC error {:.4}, φ⁻ error {:.2} mV",
            b.soc_error_max,
            b.anode_potential_error_max_v * 1e3
        );
        assert!(a.soc_error_max < 0.025, "{a:?} {b:?}");
        let dphi = a.anode_potential_error_max_v - b.anode_potential_error_max_v;
        assert!(dphi.abs() < 1.5e-3, "{a:?} {b:?}");
    }
    spec.estimator_grid = Some(GridSpec::tum());
    assert_eq!(spec.validate().unwrap_err().field, "estimator_grid");
}
