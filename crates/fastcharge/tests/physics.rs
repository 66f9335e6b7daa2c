//! Physics checks of the model and its integrators; each can fail.
use fastcharge::integrate::{CellState, Stepper};
use fastcharge::{CellParameters, GridSpec, Inputs, Model, ThermalMode};

fn stepper(grid: GridSpec) -> Stepper {
    Stepper::new(Model::new(CellParameters::vtc5a(), grid, ThermalMode::TwoNode).unwrap())
}

fn charge(
    st: &mut Stepper,
    s: &mut CellState,
    u: &Inputs,
    seconds: usize,
) -> Vec<fastcharge::Outputs> {
    let mut out = vec![];
    for _ in 0..seconds {
        let (ns, y) = st.step(s, u, 1.0).unwrap();
        *s = ns;
        out.push(y);
    }
    out
}

const U6: Inputs = Inputs {
    current_a: 6.0,
    r_out_k_per_w: 14.0,
    ambient_k: 293.15,
};

/// Finite volumes conserve cyclable lithium in the two solid phases to solver round-off; the
/// TUM finite differences do not exactly: their drift is measured (3.9e-3 relative over 900 s
/// at 6 A, the trapezoidal inventory of a steepening profile) and bounded.
#[test]
fn lithium_is_conserved() {
    for (grid, bound) in [
        (GridSpec::converged(), 1e-9),
        (GridSpec::paper(), 1e-9),
        (GridSpec::tum(), 5e-3),
    ] {
        let mut st = stepper(grid);
        let mut s = st.initial_state(0.1, 293.15).unwrap();
        let n0 = st.model.solid_lithium_mol(&s.x, &U6);
        let salt0 = st.model.electrolyte_salt_mol_per_m2(&s.x);
        charge(&mut st, &mut s, &U6, 900);
        let drift = (st.model.solid_lithium_mol(&s.x, &U6) - n0).abs() / n0;
        println!(
            "{:?}: relative lithium drift over 900 s at 6 A: {drift:.3e}",
            grid.scheme
        );
        assert!(
            drift <= bound,
            "{:?}: drift {drift:e} > {bound:e}",
            grid.scheme
        );
        if grid.scheme == fastcharge::model::grid::Scheme::FiniteVolume {
            let salt = st.model.electrolyte_salt_mol_per_m2(&s.x);
            assert!(
                ((salt - salt0) / salt0).abs() < 1e-9,
                "salt {salt} vs {salt0}"
            );
        } else {
            // the TUM drift is real, not zero: the bound is measured, not vacuous
            assert!(drift > 1e-7, "TUM drift {drift:e} unexpectedly small");
        }
    }
}

/// SOC by coulomb counting (∫I dt / capacity) equals the model's SOC.
#[test]
fn soc_matches_coulomb_counting() {
    let mut st = stepper(GridSpec::converged());
    let mut s = st.initial_state(0.1, 293.15).unwrap();
    let cap = st.model.capacity_ah();
    let mut q = 0.0;
    let mut u = U6;
    for k in 0..1000 {
        u.current_a = 4.0 + 3.0 * ((k as f64) / 50.0).sin(); // a varying current
        let (ns, y) = st.step(&s, &u, 1.0).unwrap();
        s = ns;
        q += u.current_a / 3600.0;
        let soc_cc = 0.1 + q / cap;
        assert!(
            (y.soc - soc_cc).abs() < 1e-6,
            "t {k}: model {} vs coulomb {soc_cc}",
            y.soc
        );
    }
}

/// After a charge, at rest the voltage relaxes to U_p(θ̄_p) − U_n(θ̄_n) at bulk stoichiometry.
#[test]
fn rest_voltage_relaxes_to_ocv() {
    let mut st = stepper(GridSpec::converged());
    let mut s = st.initial_state(0.2, 293.15).unwrap();
    charge(
        &mut st,
        &mut s,
        &Inputs {
            current_a: 10.0,
            ..U6
        },
        300,
    );
    let rest = Inputs {
        current_a: 0.0,
        ..U6
    };
    let y0 = st.outputs(&s.x, &rest);
    assert!(
        (y0.voltage_v - y0.ocv_v).abs() > 5e-3,
        "not polarised at the start of rest"
    );
    let (_, y) = st.step(&s, &rest, 3.0 * 3600.0).unwrap();
    assert!(
        (y.voltage_v - y.ocv_v).abs() < 2e-4,
        "U {} vs OCV {}",
        y.voltage_v,
        y.ocv_v
    );
    // and that OCV is the cell's OCV at the SOC reached (both electrodes at bulk stoichiometry)
    let p = &st.model.params;
    let th_n = p.negative.stoichiometry_at_soc(y.soc);
    let th_p = p.positive.stoichiometry_at_soc(y.soc);
    let ocv = p.positive.ocp.eval(th_p).0 - p.negative.ocp.eval(th_n).0;
    assert!(
        (y.voltage_v - ocv).abs() < 5e-4,
        "U {} vs OCV(SOC) {ocv}",
        y.voltage_v
    );
}

/// Thermal steady state T_c = T_amb + P (R_in + R_out): the thermal rows of the right-hand side
/// vanish there, and with P = 0 both nodes relax to ambient.
#[test]
fn thermal_steady_state() {
    let st = stepper(GridSpec::converged());
    let m = &st.model;
    let mut x = m.initial_state(0.5, 300.0).unwrap();
    let u = Inputs {
        current_a: 8.0,
        r_out_k_per_w: 9.0,
        ambient_k: 290.0,
    };
    let r_in = m.params.thermal.r_in_k_per_w;
    // fixed point in T: P depends weakly on T, iterate
    for _ in 0..50 {
        let pt = m.point(&x, &u);
        let p = m.outputs(&x, &pt).heat_w;
        x[m.core_index()] = u.ambient_k + p * (r_in + u.r_out_k_per_w);
        x[m.surface_index()] = u.ambient_k + p * u.r_out_k_per_w;
    }
    let pt = m.point(&x, &u);
    let p = m.outputs(&x, &pt).heat_w;
    assert!(p > 0.1, "heat {p} W");
    let mut f = vec![0.0; m.n_states()];
    m.rhs(&x, &u, &Default::default(), &pt, &mut f);
    assert!(
        f[m.core_index()].abs() < 1e-9 && f[m.surface_index()].abs() < 1e-9,
        "{} {}",
        f[m.core_index()],
        f[m.surface_index()]
    );
    // a different R_out moves the steady state (R_out cools: the paper's eq. 3b could not)
    let u2 = Inputs {
        r_out_k_per_w: 4.2,
        ..u
    };
    m.rhs(&x, &u2, &Default::default(), &pt, &mut f);
    assert!(f[m.surface_index()] < -1e-3);
    // relaxation to ambient without current
    let mut st = stepper(GridSpec::converged());
    let s = CellState::new(x);
    let (_, y) = st
        .step(
            &s,
            &Inputs {
                current_a: 0.0,
                ..u
            },
            4.0 * 3600.0,
        )
        .unwrap();
    assert!(
        (y.core_temperature_k - 290.0).abs() < 1e-3
            && (y.surface_temperature_k - 290.0).abs() < 1e-3
    );
}

fn run_cc(grid: GridSpec, current: f64) -> Vec<(f64, f64)> {
    let mut st = stepper(grid);
    let mut s = st.initial_state(0.0, 293.15).unwrap();
    let u = Inputs {
        current_a: current,
        ..U6
    };
    let mut out = vec![];
    for _ in 0..4000 {
        let Ok((ns, y)) = st.step(&s, &u, 1.0) else {
            break;
        };
        s = ns;
        out.push((y.voltage_v, y.anode_potential_v));
        if y.voltage_v >= 4.2 {
            break;
        }
    }
    out
}

/// The default grid is converged: halving every spacing changes U by ≤ 2 mV and φ⁻ by ≤ 1 mV
/// from 10 s after the current step on, on 3C and 6C charges (0 % SOC to 4.2 V, 20 °C).
#[test]
fn default_grid_is_converged() {
    let g = GridSpec::converged();
    let fine = g.halved();
    for current in [7.5, 15.0] {
        let a = run_cc(g, current);
        let b = run_cc(fine, current);
        assert!(a.len() > 300 && a.len().abs_diff(b.len()) <= 1);
        let n = a.len().min(b.len());
        let dv = (9..n).map(|k| (a[k].0 - b[k].0).abs()).fold(0.0, f64::max);
        let dp = (9..n).map(|k| (a[k].1 - b[k].1).abs()).fold(0.0, f64::max);
        println!(
            "{current} A: max |dU| {:.3} mV, max |dphi| {:.3} mV",
            dv * 1e3,
            dp * 1e3
        );
        assert!(dv <= 2e-3 && dp <= 1e-3, "{current} A: dU {dv}, dphi {dp}");
    }
}

/// The discrete map's Jacobians match finite differences of the map itself, and the map
/// agrees with the adaptive plant.
#[test]
fn discrete_map_jacobians_match_finite_differences() {
    for grid in [GridSpec::paper(), GridSpec::tum()] {
        let mut st = stepper(grid);
        let mut s = st.initial_state(0.4, 298.15).unwrap();
        let u = Inputs {
            current_a: 9.0,
            r_out_k_per_w: 7.0,
            ambient_k: 293.15,
        };
        charge(&mut st, &mut s, &u, 20);
        for dt in [1.0, 15.0] {
            let (_, y1, jac, _) = st.step_with_jacobians(&s, &u, dt).unwrap();
            let n = s.x.len();
            let scale = st.model.state_scale();
            let map = |st: &mut Stepper, x: &[f64], u: &Inputs| {
                st.step_discrete(&CellState::new(x.to_vec()), u, dt)
                    .unwrap()
                    .0
                    .x
            };
            for j in 0..n {
                let h = 1e-5 * scale[j];
                let mut xp = s.x.clone();
                let mut xm = s.x.clone();
                xp[j] += h;
                xm[j] -= h;
                let fp = map(&mut st, &xp, &u);
                let fm = map(&mut st, &xm, &u);
                for i in 0..n {
                    let fd = (fp[i] - fm[i]) / (2.0 * h);
                    let a = jac.dx_dx[i * n + j];
                    let tol = 1e-4 * (fd.abs() + a.abs()) + 1e-6 * scale[i] / scale[j];
                    assert!(
                        (fd - a).abs() <= tol,
                        "{:?} dt {dt}: dx[{i}]/dx[{j}] = {a:e}, fd {fd:e}",
                        grid.scheme
                    );
                }
            }
            for (k, h) in [(0usize, 1e-4), (1, 1e-4)] {
                let (up, um) = (u.nudged(k, h), u.nudged(k, -h));
                let fp = map(&mut st, &s.x, &up);
                let fm = map(&mut st, &s.x, &um);
                for i in 0..n {
                    let fd = (fp[i] - fm[i]) / (2.0 * h);
                    let a = jac.dx_du[k][i];
                    assert!(
                        (fd - a).abs() <= 1e-4 * (fd.abs() + a.abs()) + 1e-9 * scale[i],
                        "du{k}: [{i}] {a:e} vs {fd:e}"
                    );
                }
            }
            // the map and the plant agree to integration error
            let (_, yp) = st.step(&s, &u, dt).unwrap();
            assert!(
                (yp.voltage_v - y1.voltage_v).abs() < 2e-3
                    && (yp.anode_potential_v - y1.anode_potential_v).abs() < 2e-3,
                "dt {dt}: plant {} map {}",
                yp.voltage_v,
                y1.voltage_v
            );
        }
    }
}

/// Bad inputs are errors that name the input, never a panic or NaN.
#[test]
fn bad_inputs_are_named_errors() {
    let mut st = stepper(GridSpec::paper());
    let s = st.initial_state(0.5, 293.15).unwrap();
    for (u, field) in [
        (
            Inputs {
                current_a: f64::NAN,
                ..U6
            },
            "current_a",
        ),
        (
            Inputs {
                r_out_k_per_w: 0.0,
                ..U6
            },
            "r_out_k_per_w",
        ),
        (
            Inputs {
                ambient_k: -5.0,
                ..U6
            },
            "ambient_k",
        ),
    ] {
        let e = st.step(&s, &u, 1.0).unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }
    assert!(st
        .initial_state(1.5, 293.15)
        .unwrap_err()
        .to_string()
        .contains("soc"));
    // driving past full charge ends with a stoichiometry event, not a panic
    let mut s = st.initial_state(0.95, 293.15).unwrap();
    let mut ended = None;
    for _ in 0..2000 {
        match st.step(
            &s,
            &Inputs {
                current_a: 15.0,
                ..U6
            },
            1.0,
        ) {
            Ok((ns, y)) => {
                assert!(y.voltage_v.is_finite());
                s = ns;
            }
            Err(e) => {
                ended = Some(e);
                break;
            }
        }
    }
    let e = ended.expect("overcharge must end with an event");
    assert!(
        matches!(e, fastcharge::ModelError::StoichiometryOutOfRange { .. }),
        "{e}"
    );
}

/// 120 one-second intervals with a new current each (2.5..7.5 A from a fixed sequence), as a
/// user's controller steps the plant.
fn jumping_currents() -> Vec<Inputs> {
    let mut x: u64 = 7;
    (0..120)
        .map(|_| {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            Inputs {
                current_a: 2.5 + 5.0 * ((x >> 11) as f64 / (1u64 << 53) as f64),
                ..U6
            }
        })
        .collect()
}

/// A jump of the current restarts the surface transient; the plant starts each interval from
/// the step its last jump took, scaled to the new jump, and does not pay for it in accuracy:
/// few rejected steps, and the voltage within 0.05 mV of a 1e-9 run.
#[test]
fn current_jumps_cost_few_rejected_steps() {
    let mut st = stepper(GridSpec::converged());
    let mut tight = stepper(GridSpec::converged());
    tight.plant.rtol = 1e-9;
    let mut s = st.initial_state(0.2, 293.15).unwrap();
    let mut r = s.clone();
    let (mut accepted, mut rejected, mut worst) = (0, 0, 0.0f64);
    for u in jumping_currents() {
        let (ns, y) = st.step(&s, &u, 1.0).unwrap();
        accepted += st.plant.steps;
        rejected += st.plant.rejected;
        let (nr, yr) = tight.step(&r, &u, 1.0).unwrap();
        worst = worst.max((y.voltage_v - yr.voltage_v).abs());
        (s, r) = (ns, nr);
    }
    let per = |k: usize| k as f64 / 120.0;
    println!(
        "per interval: {:.2} accepted, {:.2} rejected; max |ΔU| {:.4} mV",
        per(accepted),
        per(rejected),
        worst * 1e3
    );
    assert!(
        per(rejected) <= 0.1,
        "{} rejected per interval",
        per(rejected)
    );
    assert!(
        per(accepted) <= 6.0,
        "{} accepted per interval",
        per(accepted)
    );
    assert!(worst < 5e-5, "max |ΔU| {worst} V");
}

/// The step-size memory travels with the state: stepping on from a saved state repeats the
/// original run exactly, whatever the integrator did in between.
#[test]
fn stepping_from_a_saved_state_repeats_itself() {
    let mut st = stepper(GridSpec::converged());
    let mut s = st.initial_state(0.3, 293.15).unwrap();
    let seq = jumping_currents();
    for u in &seq[..20] {
        s = st.step(&s, u, 1.0).unwrap().0;
    }
    let saved = s.clone();
    let run = |st: &mut Stepper, mut s: CellState| {
        seq[20..40]
            .iter()
            .map(|u| {
                let (ns, y) = st.step(&s, u, 1.0).unwrap();
                s = ns;
                y.voltage_v
            })
            .collect::<Vec<_>>()
    };
    let first = run(&mut st, saved.clone());
    // other work on the same stepper in between
    let other = st.initial_state(0.8, 300.0).unwrap();
    run(&mut st, other);
    assert_eq!(run(&mut st, saved), first);
}

/// The step memory is only a hint: a state restored with nonsense in it (NaN, negative) steps
/// as a fresh one does, and the same as one with no memory.
#[test]
fn a_bad_step_memory_is_ignored() {
    let mut st = stepper(GridSpec::converged());
    let fresh = st.initial_state(0.4, 293.15).unwrap();
    let mut bad = fresh.clone();
    bad.step_hint_s = f64::NAN;
    bad.jump_step = -3.0;
    bad.last_current_a = 2.0;
    let (_, a) = st.step(&fresh, &U6, 1.0).unwrap();
    let (_, b) = st.step(&bad, &U6, 1.0).unwrap();
    assert!(
        (a.voltage_v - b.voltage_v).abs() < 5e-5,
        "{} vs {}",
        a.voltage_v,
        b.voltage_v
    );
}

/// A profile whose rows reach far beyond any charge runs to the default horizon, named, and
/// no further (found by a hostile probe: such a profile ran for minutes and gigabytes).
#[test]
fn profiles_end_at_the_default_horizon() {
    use fastcharge::profile::Profile;
    use fastcharge::sim::{simulate, EndReason, Protocol, SimulationSpec, DEFAULT_HORIZON_S};
    let mut st = stepper(GridSpec::paper());
    let p = Profile::parse("time_s,current_A\n0,0.001\n1e7,0.001\n").unwrap();
    let spec = SimulationSpec::new(Protocol::Profile(p));
    let r = simulate(&mut st, &spec).unwrap();
    assert_eq!(
        r.end,
        EndReason::Duration {
            limit_s: DEFAULT_HORIZON_S,
            default_horizon: true
        }
    );
    assert!(r.end.to_string().contains("the default horizon"));
    let last = r.records.last().unwrap().time_s;
    assert!((last - DEFAULT_HORIZON_S).abs() < 1e-6, "{last}");
    assert!(r.all_finite());
}

/// A cell whose SEI takes all its cyclable lithium ends its run with a named reason (the
/// negative electrode emptied), its losses finite and no larger than the lithium it held.
#[test]
fn a_cell_that_loses_its_lithium_ends_with_a_named_reason() {
    use fastcharge::params::SideReactionSet;
    use fastcharge::sim::{simulate, EndReason, Protocol, SimulationSpec};
    let mut p = CellParameters::vtc5a();
    p.side_reactions.enabled = SideReactionSet::ALL;
    // a solvent-diffusion SEI 4000 × O'Kane's (the largest allowed) on a nearly empty cell
    p.side_reactions.sei.solvent_diffusivity_m2_per_s = 1e-18;
    let mut st = Stepper::new(Model::new(p, GridSpec::converged(), ThermalMode::TwoNode).unwrap());
    let mut spec = SimulationSpec::new(Protocol::ConstantCurrent { current_a: 0.0 });
    spec.soc_start = 0.05;
    spec.dt_s = 600.0;
    spec.duration_s = Some(30.0 * 86400.0);
    let r = simulate(&mut st, &spec).unwrap().checked().unwrap();
    let EndReason::ModelEvent { message } = &r.end else {
        panic!("ended with {:?}", r.end)
    };
    assert!(message.contains("negative"), "{message}");
    let s = r.summary();
    assert!(s.soc_end < 0.001, "SOC {}", s.soc_end);
    // what the negative electrode held at 5 % SOC (and its stoichiometry below 0 % SOC)
    let cap = st.model.capacity_ah();
    assert!(
        s.capacity_loss_sei_ah > 0.04 * cap && s.capacity_loss_sei_ah < 0.2 * cap,
        "{} Ah",
        s.capacity_loss_sei_ah
    );
}

/// The factor columns of the map's Jacobian (a filter's carried parameters: R_in, C_c, C_s,
/// D_s, k, R_f and the heat at values off 1) from the one tangent pass match central differences of the
/// map in the factor, and the state's columns are those of the plain Jacobian.
#[test]
fn factor_columns_of_the_map_match_finite_differences() {
    use fastcharge::integrate::FactorForcing;
    use fastcharge::model::Factor;
    let mut st = stepper(GridSpec::paper());
    let mut s = st.initial_state(0.3, 298.15).unwrap();
    let u = Inputs {
        current_a: 9.0,
        r_out_k_per_w: 7.0,
        ambient_k: 293.15,
    };
    charge(&mut st, &mut s, &u, 30);
    let factors = vec![
        (Factor::RIn, 1.1),
        (Factor::CoreHeatCapacity, 0.9),
        (Factor::SurfaceHeatCapacity, 1.2),
        (Factor::SolidDiffusivity, 0.85),
        (Factor::RateConstant, 1.15),
        (Factor::FilmResistance, 0.8),
        (Factor::Heat, 1.05),
    ];
    let mut model = st.model.clone();
    for &(f, v) in &factors {
        model.set_factor(f, v);
    }
    let forcing = FactorForcing::new(&st.model, factors.clone());
    for dt in [1.0, 15.0] {
        let mut map = fastcharge::integrate::TrBdf2::new(&model);
        let mut x = s.x.clone();
        let (jac, dp) = map
            .step_with_jacobians_in(&model, &mut x, &u, dt, Some(&forcing))
            .unwrap();
        let mut x2 = s.x.clone();
        let plain = map.step_with_jacobians(&model, &mut x2, &u, dt).unwrap();
        assert_eq!(x, x2);
        assert_eq!(jac.dx_dx, plain.dx_dx);
        let n = x.len();
        let m = factors.len();
        let scale = model.state_scale();
        for (j, &(f, v)) in factors.iter().enumerate() {
            let h = 1e-5 * v;
            let side = |fv: f64| {
                let mut mm = model.clone();
                mm.set_factor(f, fv);
                let mut xs = s.x.clone();
                fastcharge::integrate::TrBdf2::new(&mm)
                    .step(&mm, &mut xs, &u, dt)
                    .unwrap();
                xs
            };
            let (fp, fm) = (side(v + h), side(v - h));
            let mut moved = 0.0f64;
            for i in 0..n {
                let fd = (fp[i] - fm[i]) / (2.0 * h);
                let a = dp[i * m + j];
                moved = moved.max(a.abs() / scale[i]);
                assert!(
                    (fd - a).abs() <= 1e-4 * (fd.abs() + a.abs()) + 1e-8 * scale[i],
                    "{} dt {dt}: dx[{i}]/dθ {a:e}, fd {fd:e}",
                    f.name()
                );
            }
            assert!(moved > 1e-9, "{}: no column", f.name());
        }
    }
}
