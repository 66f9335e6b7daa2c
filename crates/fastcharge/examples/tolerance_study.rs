//! Plant tolerance study: internal steps, wall time and accuracy of a 10→80 % 6 A charge.
use fastcharge::{CellParameters, GridSpec, Inputs, Model, Stepper, ThermalMode};
fn run(grid: GridSpec, rtol: f64) -> (Vec<f64>, usize, f64) {
    let m = Model::new(CellParameters::vtc5a(), grid, ThermalMode::TwoNode).unwrap();
    let mut st = Stepper::new(m);
    st.plant.rtol = rtol;
    st.plant.atol = rtol * 1e-3;
    let mut s = st.initial_state(0.1, 293.15).unwrap();
    let u = Inputs {
        current_a: 6.0,
        r_out_k_per_w: 14.0,
        ambient_k: 293.15,
    };
    let mut v = vec![];
    let mut steps = 0;
    let t0 = std::time::Instant::now();
    loop {
        let (ns, y) = st.step(&s, &u, 1.0).unwrap();
        steps += st.plant.steps + st.plant.rejected;
        s = ns;
        v.push(y.voltage_v);
        if y.soc >= 0.8 {
            break;
        }
    }
    (v, steps, t0.elapsed().as_secs_f64() * 1e3)
}
fn main() {
    for g in [GridSpec::converged(), GridSpec::paper()] {
        let (r, _, _) = run(g, 1e-9);
        for rtol in [1e-3, 1e-4, 1e-5, 1e-6] {
            let (v, steps, ms) = run(g, rtol);
            let e = v
                .iter()
                .zip(&r)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            println!(
                "Nr {} rtol {rtol:e}: {} s, {steps} steps, {ms:.2} ms, max |dU| vs 1e-9: {:.4} mV",
                g.radial_intervals,
                v.len(),
                e * 1e3
            );
        }
    }
}
