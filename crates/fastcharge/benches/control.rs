//! Controller benchmarks: one MPC step (converged SQP and RTI) from a mid-charge state near the
//! limits (also with SEI and plating on, `+side`), one PID step, and (group `paper`, run with `cargo bench --bench control -- paper`)
//! the whole `fastcharge paper` study.
use criterion::{criterion_group, criterion_main, Criterion};
use fastcharge::control::mpc::{Mpc, MpcMode, MpcSettings};
use fastcharge::control::pid::{ParallelPid, PidSettings};
use fastcharge::control::{Action, Controller, Measurement, Predictor};
use fastcharge::paper::{run_scenario, scenarios};
use fastcharge::{CellParameters, GridSpec, Model, Stepper, ThermalMode};
use rayon::prelude::*;
use std::hint::black_box;

/// A state 5 min into an MPC charge at 20 °C (thermal and anode-potential limits near) and the
/// MPC that got there.
fn mid_charge(mode: MpcMode) -> (Mpc, Measurement) {
    mid_charge_with(CellParameters::vtc5a(), mode)
}

/// [`mid_charge`] for a given set (the MPC predicts with the same set, side reactions too).
fn mid_charge_with(p: CellParameters, mode: MpcMode) -> (Mpc, Measurement) {
    let mut plant =
        Stepper::new(Model::new(p, GridSpec::converged(), ThermalMode::TwoNode).unwrap());
    let mut s = plant.initial_state(0.1, 293.15).unwrap();
    let mut mpc = Mpc::new(
        MpcSettings {
            mode,
            ..Default::default()
        },
        Predictor::new(plant.clone(), s.clone()),
    )
    .unwrap();
    let mut last = Action {
        current_a: 0.0,
        r_out_k_per_w: 14.0,
    };
    let mut m = None;
    for t in 0..300 {
        let u = last.inputs(293.15);
        let meas = Measurement {
            time_s: t as f64,
            outputs: plant.outputs(&s.x, &u),
            last_action: last,
            ambient_k: 293.15,
        };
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
    targets = bench
}
criterion_group!(study, paper);
criterion_main!(benches, study);
