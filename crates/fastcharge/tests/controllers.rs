//! Controllers on the plant: the SQP against a known optimum, limits kept, warm start, an
//! end-to-end scenario, bad settings named.
use fastcharge::closed_loop::{run, ClosedLoopSpec, Environment};
use fastcharge::control::cccv::Cccv;
use fastcharge::control::mpc::{Mpc, MpcMode, MpcSettings};
use fastcharge::control::{Action, Controller, Estimate, Limits};
use fastcharge::paper::{run_scenario, ControllerSpec, Scenario};
use fastcharge::{CellParameters, CellState, GridSpec, Inputs, Model, Stepper, ThermalMode};

fn plant() -> Stepper {
    Stepper::new(
        Model::new(
            CellParameters::vtc5a(),
            GridSpec::paper(),
            ThermalMode::TwoNode,
        )
        .unwrap(),
    )
}

/// A plant state after `secs` at 10 A from `soc` (20 °C, natural convection).
fn warmed(st: &mut Stepper, soc: f64, secs: usize) -> CellState {
    let mut s = st.initial_state(soc, 293.15).unwrap();
    let u = Inputs {
        current_a: 10.0,
        r_out_k_per_w: 14.0,
        ambient_k: 293.15,
    };
    for _ in 0..secs {
        s = st.step(&s, &u, 1.0).unwrap().0;
    }
    s
}

fn measurement(st: &Stepper, s: &CellState, last: Action) -> Estimate {
    Estimate::exact(st, 0.0, &s.x, last, 293.15)
}

/// With one 1 s interval and no smoothing, the optimum is the largest current that keeps
/// φ⁻(end) ≥ φ⁻_lim (the binding limit here): found independently by bisection on the same
/// prediction model, the SQP must agree.
#[test]
fn sqp_finds_the_known_optimum() {
    let mut st = plant();
    let s = warmed(&mut st, 0.55, 60);
    let limits = Limits {
        max_voltage_v: 4.5,
        max_core_temperature_k: 400.0,
        ..Limits::default()
    };
    let settings = MpcSettings {
        n_fine: 1,
        n_coarse: 0,
        beta: 0.0,
        gamma: 0.0,
        limits,
        voltage_bias_correction: false,
        ..Default::default()
    };
    let last = Action {
        current_a: 10.0,
        r_out_k_per_w: 14.0,
    };
    let mut mpc = Mpc::new(settings, st.clone()).unwrap();
    let (a, info) = mpc.control(&measurement(&st, &s, last), 1.0).unwrap();
    assert!(!info.softened);
    // bisection on φ⁻(i) − φ_lim at the end of the interval (R_out does not matter in 1 s)
    let phi = |st: &mut Stepper, i: f64| {
        let u = Inputs {
            current_a: i,
            r_out_k_per_w: a.r_out_k_per_w,
            ambient_k: 293.15,
        };
        st.step_discrete(&s, &u, 1.0).unwrap().1.anode_potential_v
    };
    let (mut lo, mut hi) = (0.0, 15.0);
    assert!(
        phi(&mut st, hi) < limits.min_anode_potential_v,
        "the limit must bind for this test"
    );
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if phi(&mut st, mid) >= limits.min_anode_potential_v {
            lo = mid
        } else {
            hi = mid
        }
    }
    println!(
        "SQP {:.6} A, bisection {lo:.6} A, {} SQP iterations",
        a.current_a, mpc.last_iterations
    );
    assert!(
        (a.current_a - lo).abs() < 1e-3,
        "SQP {} A vs bisection {lo} A",
        a.current_a
    );
}

/// MPC on the plant over a charge through the anode-potential and thermal limits keeps every
/// limit within the tolerances (1 mV, 1 mV, 0.1 K).
#[test]
fn mpc_keeps_the_limits_on_the_plant() {
    let st = plant();
    let s = st.initial_state(0.35, 303.15).unwrap();
    for mode in [MpcMode::Sqp, MpcMode::Rti] {
        let mut mpc = Mpc::new(
            MpcSettings {
                mode,
                ..Default::default()
            },
            st.clone(),
        )
        .unwrap();
        let spec = ClosedLoopSpec {
            environment: Environment::constant(303.15),
            soc_target: 0.6,
            dt_s: 1.0,
            max_duration_s: 1200.0,
            initial_action: Action {
                current_a: 0.0,
                r_out_k_per_w: 14.0,
            },
        };
        let r = run(&mut st.clone(), s.clone(), &mut mpc, &spec).unwrap();
        let sm = r.summary();
        println!(
            "{mode:?}: {:.0} s, min phi {:.2} mV, max U {:.4} V, max Tc {:.2} °C",
            sm.charge_time_s,
            sm.min_anode_potential_v * 1e3,
            sm.max_voltage_v,
            sm.max_core_temperature_k - 273.15
        );
        assert!(
            matches!(sm.end_reason, fastcharge::sim::EndReason::SocTarget { .. }),
            "{}",
            sm.end_reason_text
        );
        assert!(
            sm.min_anode_potential_v >= 0.044,
            "{mode:?}: phi {}",
            sm.min_anode_potential_v
        );
        assert!(sm.max_voltage_v <= 4.201);
        assert!(sm.max_core_temperature_k <= 318.25);
        // and it is not trivially safe: it charges near the limits
        assert!(
            sm.min_anode_potential_v < 0.047 || sm.max_core_temperature_k > 317.0,
            "no limit was approached"
        );
    }
}

/// Warm starting from the shifted previous plan needs fewer SQP iterations than a cold start.
#[test]
fn warm_start_lowers_iterations() {
    let mut st = plant();
    let s = warmed(&mut st, 0.5, 30);
    let mut total = [0usize; 2];
    for (k, warm) in [true, false].into_iter().enumerate() {
        let mut mpc = Mpc::new(MpcSettings::default(), st.clone()).unwrap();
        mpc.warm_start = warm;
        let mut state = s.clone();
        let mut last = Action {
            current_a: 10.0,
            r_out_k_per_w: 14.0,
        };
        let mut plant = st.clone();
        for t in 0..80 {
            let m = Estimate::exact(&plant, t as f64, &state.x, last, 293.15);
            let (a, info) = mpc.control(&m, 1.0).unwrap();
            total[k] += info.qp_solves;
            let u = a.inputs(293.15);
            state = plant.step(&state, &u, 1.0).unwrap().0;
            last = a;
        }
    }
    println!(
        "SQP iterations over 80 steps: warm {} vs cold {}",
        total[0], total[1]
    );
    assert!(
        total[0] < total[1],
        "warm {} vs cold {}",
        total[0],
        total[1]
    );
}

/// A short end-to-end scenario through the study's runner.
#[test]
fn short_scenario_end_to_end() {
    let s = Scenario {
        scenario: "test".into(),
        variant: String::new(),
        controller: ControllerSpec::Mpc(MpcSettings::default()),
        ambient_c: 20.0,
        soc_start: 0.5,
        soc_target: 0.55,
        capacity_fraction: 0.9,
        film_resistance_multiplier: 1.5,
        ambient_steps: vec![],
        paper_charge_time_s: None,
        side_reactions: Some(fastcharge::params::SideReactionSet::ALL),
        sensors: None,
        estimator: None,
    };
    let r = run_scenario(&CellParameters::vtc5a(), GridSpec::paper(), &s).unwrap();
    let sm = r.result.summary();
    assert!(matches!(
        sm.end_reason,
        fastcharge::sim::EndReason::SocTarget { .. }
    ));
    assert!(r.step_ms.median > 0.0 && r.step_ms.max >= r.step_ms.median);
    assert!(sm.mean_current_a > 3.0, "{}", sm.mean_current_a);
    assert!(sm.min_anode_potential_v >= 0.044);
    // the side reactions ran in the closed loop: SEI grew, the losses start at 0
    assert!(sm.capacity_loss_sei_ah > 0.0, "{}", sm.capacity_loss_sei_ah);
    assert!(sm.capacity_loss_plating_ah >= 0.0);
    assert_eq!(r.result.records[0].capacity_loss_sei_ah(), 0.0);
}

/// The MPC holding 45 mV at the separator interface instead of the x-average keeps that
/// potential (to the 1 mV the paper's constraints are checked with) and charges slower than
/// the MPC on the x-average, whose separator potential goes below it.
#[test]
fn mpc_holds_the_separator_potential_when_asked() {
    use fastcharge::control::AnodePotentialAt;
    let run = |at: AnodePotentialAt| {
        let s = Scenario {
            scenario: "test".into(),
            variant: String::new(),
            controller: ControllerSpec::Mpc(MpcSettings {
                limits: Limits {
                    anode_potential_at: at,
                    ..Limits::default()
                },
                ..Default::default()
            }),
            ambient_c: 0.0,
            soc_start: 0.1,
            soc_target: 0.4,
            capacity_fraction: 1.0,
            film_resistance_multiplier: 1.0,
            ambient_steps: vec![],
            paper_charge_time_s: None,
            side_reactions: None,
            sensors: None,
            estimator: None,
        };
        run_scenario(&CellParameters::vtc5a(), GridSpec::converged(), &s)
            .unwrap()
            .result
            .summary()
    };
    let avg = run(AnodePotentialAt::XAverage);
    let sep = run(AnodePotentialAt::Separator);
    assert!(
        sep.min_anode_potential_separator_v >= 0.044,
        "{}",
        sep.min_anode_potential_separator_v
    );
    assert!(avg.min_anode_potential_separator_v < 0.044);
    assert!(sep.charge_time_s > avg.charge_time_s);
}

/// Back-off margins move the limits the MPC holds: 5 mV on φ⁻ and 1 K on T_c keep φ⁻ ≥ 50 mV
/// and T_c ≤ 44 °C (to the 1 mV / 0.05 K the constraints are met with) and cost charge time;
/// the table tightens each limit by the margin plus `sigmas` × the estimate's σ (and T_c by a
/// fraction of the core-to-surface gap).
#[test]
fn mpc_backoff_tightens_the_limits_it_holds() {
    use fastcharge::control::mpc::{Backoff, Bounded};
    use fastcharge::estimate::OutputStd;
    let run = |backoff: Backoff| {
        let mut s = Scenario::new(
            "test",
            ControllerSpec::Mpc(MpcSettings {
                backoff,
                ..Default::default()
            }),
            20.0,
        );
        s.soc_target = 0.6;
        run_scenario(&CellParameters::vtc5a(), GridSpec::converged(), &s)
            .unwrap()
            .result
            .summary()
    };
    let backoff = Backoff {
        anode_potential_margin_v: 0.005,
        core_temperature_margin_k: 1.0,
        ..Default::default()
    };
    let nominal = run(Backoff::default());
    let tight = run(backoff);
    println!(
        "nominal {} s, φ⁻ {} V, T_c {} K; backed off {} s, φ⁻ {} V, T_c {} K",
        nominal.charge_time_s,
        nominal.min_anode_potential_v,
        nominal.max_core_temperature_k,
        tight.charge_time_s,
        tight.min_anode_potential_v,
        tight.max_core_temperature_k
    );
    assert!(nominal.min_anode_potential_v < 0.0455);
    assert!(
        tight.min_anode_potential_v >= 0.049,
        "{}",
        tight.min_anode_potential_v
    );
    assert!(
        tight.max_core_temperature_k <= 273.15 + 44.05,
        "{}",
        tight.max_core_temperature_k
    );
    assert!(tight.charge_time_s > nominal.charge_time_s);
    // the table: margin plus 2σ
    let mpc = Mpc::new(
        MpcSettings {
            backoff: Backoff {
                sigmas: 2.0,
                core_temperature_relative: 0.2,
                ..backoff
            },
            ..Default::default()
        },
        plant(),
    )
    .unwrap();
    let mut e = Estimate::exact(
        &plant(),
        0.0,
        &plant().initial_state(0.5, 293.15).unwrap().x,
        Action {
            current_a: 0.0,
            r_out_k_per_w: 14.0,
        },
        293.15,
    );
    e.std = OutputStd {
        voltage_v: 0.001,
        anode_potential_v: 0.002,
        core_temperature_k: 0.25,
        ..Default::default()
    };
    e.outputs.core_temperature_k = 313.15;
    e.outputs.surface_temperature_k = 308.15;
    let t = mpc.constraint_table(&e, 0.003);
    let bound = |o: Bounded| t.iter().find(|c| c.output == o).unwrap().bound;
    assert!((bound(Bounded::AnodePotential) - (0.045 + 0.005 + 0.004)).abs() < 1e-12);
    assert!((bound(Bounded::Voltage) - (4.2 - 0.003 - 0.002)).abs() < 1e-12);
    // 1 K margin, 2 × 0.25 K, 0.2 × the 5 K core-to-surface gap
    assert!((bound(Bounded::CoreTemperature) - (318.15 - 1.0 - 0.5 - 1.0)).abs() < 1e-9);
    // a limit's own multiple replaces `sigmas` for it alone
    let own = Mpc::new(
        MpcSettings {
            backoff: Backoff {
                sigmas: 2.0,
                core_temperature_relative: 0.2,
                core_temperature_sigmas: Some(1.0),
                anode_potential_sigmas: Some(3.0),
                ..backoff
            },
            ..Default::default()
        },
        plant(),
    )
    .unwrap();
    let t = own.constraint_table(&e, 0.003);
    let bound = |o: Bounded| t.iter().find(|c| c.output == o).unwrap().bound;
    assert!((bound(Bounded::AnodePotential) - (0.045 + 0.005 + 0.006)).abs() < 1e-12);
    assert!((bound(Bounded::Voltage) - (4.2 - 0.003 - 0.002)).abs() < 1e-12);
    assert!((bound(Bounded::CoreTemperature) - (318.15 - 1.0 - 0.25 - 1.0)).abs() < 1e-9);
}

#[test]
fn bad_controller_settings_are_named() {
    let st = plant();
    let p = || st.clone();
    let cases: Vec<(MpcSettings, &str)> = vec![
        (
            MpcSettings {
                n_fine: 0,
                ..Default::default()
            },
            "mpc.n_fine",
        ),
        (
            MpcSettings {
                beta: -1.0,
                ..Default::default()
            },
            "mpc.beta",
        ),
        (
            MpcSettings {
                dt_coarse_s: 0.5,
                ..Default::default()
            },
            "mpc.dt_coarse_s",
        ),
        (
            MpcSettings {
                sqp_tolerance: 0.0,
                ..Default::default()
            },
            "mpc.sqp_tolerance",
        ),
        (
            MpcSettings {
                limits: Limits {
                    max_r_out_k_per_w: 1.0,
                    ..Limits::default()
                },
                ..Default::default()
            },
            "limits.max_r_out_k_per_w",
        ),
        (
            MpcSettings {
                backoff: fastcharge::control::mpc::Backoff {
                    sigmas: -1.0,
                    ..Default::default()
                },
                ..Default::default()
            },
            "mpc.backoff.sigmas",
        ),
        (
            MpcSettings {
                backoff: fastcharge::control::mpc::Backoff {
                    core_temperature_sigmas: Some(f64::NAN),
                    ..Default::default()
                },
                ..Default::default()
            },
            "mpc.backoff.core_temperature_sigmas",
        ),
    ];
    for (settings, field) in cases {
        let e = Mpc::new(settings, p()).unwrap_err();
        assert_eq!(e.field, field, "{e}");
        assert!(e.to_string().contains("value"), "{e}");
    }
    let e = Cccv::new(f64::NAN, 4.2, 14.0, p()).unwrap_err();
    assert_eq!(e.field, "cccv.current_a", "{e}");
}

/// When no input can satisfy the output constraints the MPC softens them, records it, and still
/// returns a safe, finite action inside the input bounds.
#[test]
fn infeasible_limits_are_softened_with_a_safe_action() {
    let mut st = plant();
    let s = warmed(&mut st, 0.5, 30);
    // φ⁻ ≥ 0.5 V cannot hold at any current
    let limits = Limits {
        min_anode_potential_v: 0.5,
        ..Limits::default()
    };
    let mut mpc = Mpc::new(
        MpcSettings {
            limits,
            ..Default::default()
        },
        st.clone(),
    )
    .unwrap();
    let (a, info) = mpc
        .control(
            &measurement(
                &st,
                &s,
                Action {
                    current_a: 10.0,
                    r_out_k_per_w: 14.0,
                },
            ),
            1.0,
        )
        .unwrap();
    assert!(info.softened && info.max_slack > 1.0, "{info:?}");
    assert!(a.current_a.is_finite() && (0.0..=15.0).contains(&a.current_a));
    assert!((4.2..=14.0).contains(&a.r_out_k_per_w));
    // the least-violating action is to stop charging quickly (within the smoothing allowed)
    assert!(a.current_a < 10.0, "{}", a.current_a);
}

/// Issue 8 item 12: the PID does not chatter at 0 °C. With integrator tracking that drove
/// the voltage loop's integral to 15 − 42 A at t = 0, the ohmic jump's fall of the P term made
/// that loop command below zero one second later, and the current alternated 15 A ↔ 0 A for
/// the first minute. Every scenario's PID (cold, warm, hot) is checked.
#[test]
fn pid_does_not_chatter_in_any_scenario() {
    use fastcharge::paper::scenarios;
    let params = fastcharge::CellParameters::vtc5a();
    for s in scenarios()
        .into_iter()
        .filter(|s| s.controller.label() == "PID" && s.scenario.starts_with("ambient_"))
    {
        let r = run_scenario(&params, GridSpec::converged(), &s).unwrap();
        let i: Vec<f64> = r.result.records.iter().map(|x| x.current_a).collect();
        // a reversal: the current falls by more than 3 A and rises by more than 3 A again
        // within the next two seconds
        let reversals = (1..i.len().saturating_sub(2))
            .filter(|&k| {
                let fall = i[k - 1] - i[k];
                let rise = i[k + 1].max(i[k + 2]) - i[k];
                fall > 3.0 && rise > 3.0
            })
            .count();
        assert_eq!(
            reversals,
            0,
            "{}: {reversals} reversals, first 20 s {:?}",
            s.id(),
            &i[..20]
        );
    }
}

/// The MPC's R_out does not chatter where T_c sits just below its limit: with the paper's
/// γ = 1e-3 on scaled increments R_out wandered 4.2 ↔ 9 K/W at 20 °C (total variation 59 K/W
/// over the charge, 41 at 0 °C); γ = 1e-2 gives 21, 23 and 10 K/W at 20, 0 and 35 °C, against
/// the ≈ 10–15 K/W that going to forced convection and back needs.
#[test]
fn mpc_r_out_does_not_chatter_in_any_scenario() {
    use fastcharge::paper::scenarios;
    let params = fastcharge::CellParameters::vtc5a();
    for s in scenarios()
        .into_iter()
        .filter(|s| s.controller.label() == "MPC" && s.scenario.starts_with("ambient_"))
    {
        let r = run_scenario(&params, GridSpec::converged(), &s).unwrap();
        let tv: f64 = r
            .result
            .records
            .windows(2)
            .map(|w| (w[1].r_out_k_per_w - w[0].r_out_k_per_w).abs())
            .sum();
        assert!(tv < 30.0, "{}: R_out total variation {tv:.1} K/W", s.id());
    }
}

/// Issue 8 item 1: a closed loop cannot run without a finite horizon, and a run that cannot
/// reach its target ends with the horizon named.
#[test]
fn closed_loop_horizon_is_checked_and_named() {
    let mut st = Stepper::new(
        Model::new(
            fastcharge::CellParameters::vtc5a(),
            GridSpec::paper(),
            ThermalMode::TwoNode,
        )
        .unwrap(),
    );
    let s0 = st.initial_state(0.1, 293.15).unwrap();
    let spec = |d: f64| ClosedLoopSpec {
        environment: Environment::constant(293.15),
        soc_target: 0.8,
        dt_s: 1.0,
        max_duration_s: d,
        initial_action: Action {
            current_a: 0.0,
            r_out_k_per_w: 14.0,
        },
    };
    for d in [f64::INFINITY, f64::NAN, -1.0, 1e12] {
        let mut c = Cccv::new(0.0, 4.2, 14.0, st.clone()).unwrap();
        let e = run(&mut st, s0.clone(), &mut c, &spec(d)).unwrap_err();
        assert!(
            e.is_input() && e.to_string().contains("max_duration_s"),
            "{d}: {e}"
        );
    }
    let mut c = Cccv::new(0.0, 4.2, 14.0, st.clone()).unwrap();
    let r = run(&mut st, s0.clone(), &mut c, &spec(30.0)).unwrap();
    assert_eq!(r.records.len(), 31);
    assert_eq!(r.end.to_string(), "duration reached (30 s)");
}
