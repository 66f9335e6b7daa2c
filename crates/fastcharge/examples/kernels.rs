//! Rough per-kernel timings (for development; the benchmarks are in benches/).
//! `cargo run --release --example kernels [PYBAMM_EXPORT.json | side]` (`side`: the VTC5A
//! with SEI and plating on)
use fastcharge::linalg::{BandedLowRank, ShiftedFactor};
use fastcharge::model::Ramp;
use fastcharge::{CellParameters, GridSpec, Inputs, Model, ThermalMode};
use std::time::Instant;
fn main() {
    // optional argument: a PyBaMM export (then isothermal, as the PyBaMM comparison runs)
    let arg = std::env::args().nth(1);
    let m = match arg.as_deref() {
        Some("side") => {
            let mut p = CellParameters::vtc5a();
            p.side_reactions.enabled = fastcharge::params::SideReactionSet::ALL;
            Model::new(p, GridSpec::converged(), ThermalMode::TwoNode)
        }
        Some(path) => Model::new(
            fastcharge::params::pybamm::load_pybamm(std::path::Path::new(&path)).unwrap(),
            GridSpec::converged(),
            ThermalMode::Isothermal,
        ),
        None => Model::new(
            CellParameters::vtc5a(),
            GridSpec::converged(),
            ThermalMode::TwoNode,
        ),
    }
    .unwrap();
    let x = m.initial_state(0.5, 300.0).unwrap();
    let u = Inputs {
        current_a: 6.0,
        r_out_k_per_w: 14.0,
        ambient_k: 293.15,
    };
    let n = m.n_states();
    let k = 20000;
    let t = Instant::now();
    let mut s = 0.0;
    for _ in 0..k {
        let p = m.point(&x, &u);
        s += m.outputs(&x, &p).voltage_v;
    }
    println!(
        "point: {:.3} µs ({s})",
        t.elapsed().as_secs_f64() / k as f64 * 1e6
    );
    let p = m.point(&x, &u);
    let mut f = vec![0.0; n];
    let t = Instant::now();
    for _ in 0..k {
        m.rhs(&x, &u, &Ramp::default(), &p, &mut f);
    }
    println!("rhs: {:.3} µs", t.elapsed().as_secs_f64() / k as f64 * 1e6);
    let mut j = BandedLowRank::zeros(n, m.jacobian_rank());
    let mut fu = [vec![], vec![]];
    let t = Instant::now();
    for _ in 0..k {
        m.jacobian(&x, &u, &p, &mut j, &mut fu);
    }
    println!(
        "jacobian: {:.3} µs",
        t.elapsed().as_secs_f64() / k as f64 * 1e6
    );
    let mut fac = ShiftedFactor::default();
    let t = Instant::now();
    for _ in 0..k {
        fac.factor(&j, 0.3).unwrap();
    }
    println!(
        "factor: {:.3} µs",
        t.elapsed().as_secs_f64() / k as f64 * 1e6
    );
    // a fresh right-hand side each time (repeated solves in place would drift into denormals)
    let f0 = f.clone();
    let t = Instant::now();
    for _ in 0..k {
        f.copy_from_slice(&f0);
        fac.solve(&mut f);
        std::hint::black_box(&f);
    }
    println!(
        "solve: {:.3} µs",
        t.elapsed().as_secs_f64() / k as f64 * 1e6
    );
}
