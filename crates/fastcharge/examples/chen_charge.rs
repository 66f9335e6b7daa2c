//! A 1C charge of PyBaMM's Chen2020 cell, 10 → 80 % SOC, repeated (profiling aid).
use fastcharge::params::pybamm::load_pybamm;
use fastcharge::sim::{simulate, Protocol, SimulationSpec};
use fastcharge::{GridSpec, Model, Stepper, ThermalMode};
fn main() {
    let p = load_pybamm(std::path::Path::new(
        "../shared/reference/pybamm/Chen2020/parameters.json",
    ))
    .unwrap();
    let mut st =
        Stepper::new(Model::new(p, GridSpec::converged(), ThermalMode::Isothermal).unwrap());
    let mut spec = SimulationSpec::new(Protocol::ConstantCurrent { current_a: 5.0 });
    spec.until_soc = Some(0.8);
    spec.ambient_k = 298.15;
    spec.r_out_k_per_w = 18.83;
    let t0 = std::time::Instant::now();
    for _ in 0..100 {
        std::hint::black_box(simulate(&mut st, &spec).unwrap());
    }
    println!("{:.3} ms per charge", t0.elapsed().as_secs_f64() * 10.0);
}
