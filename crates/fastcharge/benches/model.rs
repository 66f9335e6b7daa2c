//! Model benchmarks: one 1 s plant step, one 1 s plant step right after the current changed
//! (6 → 9 A, as a controller steps the cell), one 1 s discrete step with Jacobians, and a full
//! 10 → 80 % SOC 6 A CC charge at 20 °C with 1 s output, at the paper's grid (20 radial × 20 x,
//! finite volumes), the TUM grid and the converged default grid; the 1 s step also with SEI and
//! plating on (`+side`, the distributed potential: the costliest setting).
use criterion::{criterion_group, criterion_main, Criterion};
use fastcharge::sim::{simulate, Protocol, SimulationSpec};
use fastcharge::{CellParameters, CellState, GridSpec, Inputs, Model, Stepper, ThermalMode};
use std::hint::black_box;

const U: Inputs = Inputs {
    current_a: 6.0,
    r_out_k_per_w: 14.0,
    ambient_k: 293.15,
};

fn mid_charge(grid: GridSpec) -> (Stepper, CellState) {
    mid_charge_with(CellParameters::vtc5a(), grid)
}

fn mid_charge_with(p: CellParameters, grid: GridSpec) -> (Stepper, CellState) {
    let mut st = Stepper::new(Model::new(p, grid, ThermalMode::TwoNode).unwrap());
    let mut s = st.initial_state(0.3, 293.15).unwrap();
    for _ in 0..120 {
        s = st.step(&s, &U, 1.0).unwrap().0;
    }
    (st, s)
}

fn grids() -> [(&'static str, GridSpec); 3] {
    [
        ("paper", GridSpec::paper()),
        ("tum", GridSpec::tum()),
        ("converged", GridSpec::converged()),
    ]
}

fn bench(c: &mut Criterion) {
    for (name, grid) in grids() {
        let mut p = CellParameters::vtc5a();
        p.side_reactions.enabled = fastcharge::params::SideReactionSet::ALL;
        let (mut st, s) = mid_charge_with(p, grid);
        c.bench_function(&format!("step_1s/{name}+side"), |b| {
            b.iter(|| black_box(st.step(black_box(&s), &U, 1.0).unwrap()))
        });
        c.bench_function(&format!("step_1s_with_jacobians/{name}+side"), |b| {
            b.iter(|| black_box(st.step_with_jacobians(black_box(&s), &U, 1.0).unwrap()))
        });
    }
    for (name, grid) in grids() {
        let (mut st, s) = mid_charge(grid);
        c.bench_function(&format!("step_1s/{name}"), |b| {
            b.iter(|| black_box(st.step(black_box(&s), &U, 1.0).unwrap()))
        });
        let jump = Inputs {
            current_a: 9.0,
            ..U
        };
        // a state that has seen a change of current before (as under a controller), so the
        // plant's step memory holds a first step for one
        let up = st.step(&s, &jump, 1.0).unwrap().0;
        let seen = st.step(&up, &U, 1.0).unwrap().0;
        c.bench_function(&format!("step_1s_new_current/{name}"), |b| {
            b.iter(|| black_box(st.step(black_box(&seen), &jump, 1.0).unwrap()))
        });
        c.bench_function(&format!("step_1s_with_jacobians/{name}"), |b| {
            b.iter(|| black_box(st.step_with_jacobians(black_box(&s), &U, 1.0).unwrap()))
        });
        let mut spec = SimulationSpec::new(Protocol::ConstantCurrent { current_a: 6.0 });
        spec.soc_start = 0.1;
        spec.until_soc = Some(0.8);
        c.bench_function(&format!("full_charge_6A_10_80/{name}"), |b| {
            b.iter(|| {
                let r = simulate(&mut st, &spec).unwrap();
                assert!(r.records.len() > 1000);
                black_box(r)
            })
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(3)).warm_up_time(std::time::Duration::from_secs(1));
    targets = bench
}
criterion_main!(benches);
