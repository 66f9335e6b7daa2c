//! Controller benchmarks: one MPC step (converged SQP and RTI) from a mid-charge state near the
//! limits (also with SEI and plating on, `+side`), one PID step, and (group `paper`, run with `cargo bench --bench control -- paper`)
//! the whole `fastcharge paper` study; one estimator update (EKF, open loop).
use criterion::{criterion_group, criterion_main, Criterion};
use fastcharge::control::mpc::{Mpc, MpcMode, MpcSettings};
use fastcharge::control::pid::{ParallelPid, PidSettings};
use fastcharge::control::{Action, Controller, Estimate};
use fastcharge::paper::{run_scenario, scenarios};
use fastcharge::{CellParameters, GridSpec, Model, Stepper, ThermalMode};
use rayon::prelude::*;
use std::hint::black_box;

/// A state 5 min into an MPC charge at 20 °C (thermal and anode-potential limits near) and the
/// MPC that got there.
fn mid_charge(mode: MpcMode) -> (Mpc, Estimate) {
    mid_charge_with(CellParameters::vtc5a(), mode)
}

/// [`mid_charge`] for a given set (the MPC predicts with the same set, side reactions too).
fn mid_charge_with(p: CellParameters, mode: MpcMode) -> (Mpc, Estimate) {
    let mut plant =
        Stepper::new(Model::new(p, GridSpec::converged(), ThermalMode::TwoNode).unwrap());
    let mut s = plant.initial_state(0.1, 293.15).unwrap();
    let mut mpc = Mpc::new(
        MpcSettings {
            mode,
            ..Default::default()
        },
        plant.clone(),
    )
    .unwrap();
    let mut last = Action {
        current_a: 0.0,
        r_out_k_per_w: 14.0,
    };
    let mut m = None;
    for t in 0..300 {
        let meas = Estimate::exact(&plant, t as f64, &s.x, last, 293.15);
        let (a, _) = mpc.control(&meas, 1.0).unwrap();
        let u = a.inputs(293.15);
        s = plant.step(&s, &u, 1.0).unwrap().0;
        last = a;
        m = Some(meas);
    }
    (mpc, m.unwrap())
}

fn bench(c: &mut Criterion) {
    for (name, mode) in [("sqp", MpcMode::Sqp), ("rti", MpcMode::Rti)] {
        let (mpc, m) = mid_charge(mode);
        // each iteration starts from the same controller state (plan, estimate)
        c.bench_function(&format!("mpc_step/{name}"), |b| {
            b.iter_batched(
                || mpc.clone(),
                |mut c| black_box(c.control(black_box(&m), 1.0).unwrap()),
                criterion::BatchSize::SmallInput,
            )
        });
    }
    let mut p = CellParameters::vtc5a();
    p.side_reactions.enabled = fastcharge::params::SideReactionSet::ALL;
    for (name, mode) in [("sqp", MpcMode::Sqp), ("rti", MpcMode::Rti)] {
        let (mpc, m) = mid_charge_with(p.clone(), mode);
        c.bench_function(&format!("mpc_step/{name}+side"), |b| {
            b.iter_batched(
                || mpc.clone(),
                |mut c| black_box(c.control(black_box(&m), 1.0).unwrap()),
                criterion::BatchSize::SmallInput,
            )
        });
    }
    let (_, m) = mid_charge(MpcMode::Rti);
    let mut pid = ParallelPid::new(PidSettings::default()).unwrap();
    c.bench_function("pid_step", |b| {
        b.iter(|| black_box(pid.control(black_box(&m), 1.0).unwrap()))
    });
}

/// One estimator update 300 s into a 10 A charge at 20 °C with noisy sensors (σ_U = 2 mV,
/// σ_T = 0.2 K, a 20 mA current offset): the EKF on the converged grid and on a coarse one,
/// each also considering R_in, C_c and C_s (`+thermal`, as the Monte Carlo's), and the
/// open-loop virtual sensor.
fn estimators(c: &mut Criterion) {
    use fastcharge::estimate::{Ekf, EkfSettings, Estimator, InitialGuess, Measurement, OpenLoop};
    use fastcharge::sensors::{SensorSpec, Sensors};
    let sensors = SensorSpec {
        seed: 3,
        ..SensorSpec::noisy_bms()
    };
    // the Monte Carlo's filter also considers R_in, C_c and C_s (σ of a ±20 % spread)
    let thermal = EkfSettings {
        parameter_std: fastcharge::estimate::ParameterStd {
            r_in: 0.2 / 3f64.sqrt(),
            core_heat_capacity: 0.2 / 3f64.sqrt(),
            surface_heat_capacity: 0.2 / 3f64.sqrt(),
            ..Default::default()
        },
        ..EkfSettings::default()
    };
    for (name, grid, settings) in [
        ("converged", GridSpec::converged(), EkfSettings::default()),
        ("converged+thermal", GridSpec::converged(), thermal),
        (
            "10,5,3,5",
            GridSpec::finite_volume(10, 5, 3, 5),
            EkfSettings::default(),
        ),
        (
            "10,5,3,5+thermal",
            GridSpec::finite_volume(10, 5, 3, 5),
            thermal,
        ),
        // the reduced-state filter that meets the convergence targets on the converged plant
        // (examples/ekf_convergence.rs converged 8,4,3,4)
        (
            "8,4,3,4",
            GridSpec::finite_volume(8, 4, 3, 4),
            EkfSettings::default(),
        ),
    ] {
        let mut plant =
            Stepper::new(Model::new(CellParameters::vtc5a(), grid, ThermalMode::TwoNode).unwrap());
        let mut s = plant.initial_state(0.1, 293.15).unwrap();
        let guess = InitialGuess {
            soc: 0.2,
            temperature_k: 296.15,
        };
        let mut ekf = Ekf::new(settings, plant.clone(), guess, &sensors).unwrap();
        let mut open = OpenLoop::new(plant.clone(), s.clone());
        let mut sn = Sensors::new(sensors).unwrap();
        let a = Action {
            current_a: 10.0,
            r_out_k_per_w: 14.0,
        };
        let u = a.inputs(293.15);
        let mut m = None;
        for t in 0..=300 {
            if t > 0 {
                s = plant.step(&s, &u, 1.0).unwrap().0;
            }
            let y = plant.outputs(&s.x, &u);
            let meas = Measurement::new(t as f64, &sn.read(t as f64, &y, &u), a);
            if t < 300 {
                ekf.update(&meas).unwrap();
                open.update(&meas).unwrap();
            }
            m = Some(meas);
        }
        let m = m.unwrap();
        c.bench_function(&format!("ekf_update/{name}"), |b| {
            b.iter_batched(
                || ekf.clone(),
                |mut e| {
                    e.update(black_box(&m)).unwrap();
                    black_box(e)
                },
                criterion::BatchSize::SmallInput,
            )
        });
        if name.contains('+') {
            continue;
        }
        c.bench_function(&format!("open_loop_update/{name}"), |b| {
            b.iter_batched(
                || open.clone(),
                |mut e| {
                    e.update(black_box(&m)).unwrap();
                    black_box(e)
                },
                criterion::BatchSize::SmallInput,
            )
        });
    }
}

fn paper(c: &mut Criterion) {
    let p = CellParameters::vtc5a();
    let list = scenarios();
    let mut g = c.benchmark_group("paper");
    g.sample_size(10);
    g.bench_function("whole_study", |b| {
        b.iter(|| {
            let r: Vec<_> = list
                .par_iter()
                .map(|s| run_scenario(&p, GridSpec::converged(), s).unwrap())
                .collect();
            black_box(r)
        })
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(4)).warm_up_time(std::time::Duration::from_secs(1));
    targets = bench, estimators
}
criterion_group!(study, paper);
criterion_main!(benches, study);
