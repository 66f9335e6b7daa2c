//! The 10 → 80 % 6 A charge at several plant tolerances: wall time and voltage error against a
//! tight-tolerance run (for profiling and for choosing the default; benchmarks in benches/).
use fastcharge::sim::{simulate, Protocol, SimulationSpec};
use fastcharge::{CellParameters, GridSpec, Model, Stepper, ThermalMode};
fn main() {
    for grid in [GridSpec::paper(), GridSpec::converged()] {
        let mut st =
            Stepper::new(Model::new(CellParameters::vtc5a(), grid, ThermalMode::TwoNode).unwrap());
        let mut spec = SimulationSpec::new(Protocol::ConstantCurrent { current_a: 6.0 });
        spec.until_soc = Some(0.8);
        st.plant.rtol = 1e-9;
        st.plant.atol = 1e-12;
        let reference = simulate(&mut st, &spec).unwrap();
        for rtol in [1e-3, 1e-4, 1e-5] {
            st.plant.rtol = rtol;
            st.plant.atol = rtol * 1e-3;
            let t0 = std::time::Instant::now();
            let mut r = None;
            for _ in 0..100 {
                r = Some(simulate(&mut st, &spec).unwrap());
            }
            let r = r.unwrap();
            let (mut dv, mut dp) = (0.0f64, 0.0f64);
            for (a, b) in r.records.iter().zip(&reference.records) {
                dv = dv.max((a.outputs.voltage_v - b.outputs.voltage_v).abs());
                dp = dp.max((a.outputs.anode_potential_v - b.outputs.anode_potential_v).abs());
            }
            println!("Nr {} rtol {rtol:e}: {:.3} ms per charge, max |dU| {:.4} mV, max |dphi| {:.4} mV, records {} vs {}",
                grid.radial_intervals, t0.elapsed().as_secs_f64() * 10.0, dv * 1e3, dp * 1e3, r.records.len(), reference.records.len());
        }
    }
}
