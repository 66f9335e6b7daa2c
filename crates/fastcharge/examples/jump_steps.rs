//! Internal steps of the adaptive plant when the current changes every second (development aid).
use fastcharge::params::pybamm::load_pybamm;
use fastcharge::{GridSpec, Inputs, Model, Stepper, ThermalMode};
fn main() {
    let p = load_pybamm(std::path::Path::new(
        "../shared/reference/pybamm/Chen2020/parameters.json",
    ))
    .unwrap();
    let mut st =
        Stepper::new(Model::new(p, GridSpec::converged(), ThermalMode::Isothermal).unwrap());
    let mut s = st.initial_state(0.1, 298.15).unwrap();
    let (mut steps, mut rej) = (0, 0);
    let t0 = std::time::Instant::now();
    let mut x: u64 = 1;
    for _ in 0..600 {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let i = 2.5 + 5.0 * ((x >> 11) as f64 / (1u64 << 53) as f64);
        let u = Inputs {
            current_a: i,
            r_out_k_per_w: 18.8,
            ambient_k: 298.15,
        };
        s = st.step(&s, &u, 1.0).unwrap().0;
        steps += st.plant.steps;
        rej += st.plant.rejected;
    }
    println!(
        "{:.1} µs/step, {:.2} accepted + {:.2} rejected internal steps per second",
        t0.elapsed().as_secs_f64() / 600.0 * 1e6,
        steps as f64 / 600.0,
        rej as f64 / 600.0
    );
}
