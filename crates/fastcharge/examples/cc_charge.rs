//! A 6 A constant-current charge of the built-in VTC5A cell from 10 % to 80 % SOC at 20 °C,
//! stepped one second at a time through the step interface.
use fastcharge::{CellParameters, GridSpec, Inputs, Model, Stepper, ThermalMode};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let grid = match std::env::args().nth(1).as_deref() {
        Some("tum") => GridSpec::tum(),
        Some("paper") => GridSpec::paper(),
        _ => GridSpec::converged(),
    };
    let model = Model::new(CellParameters::vtc5a(), grid, ThermalMode::TwoNode)?;
    let mut stepper = Stepper::new(model);
    let mut state = stepper.initial_state(0.10, 293.15)?;
    let u = Inputs {
        current_a: 6.0,
        r_out_k_per_w: 14.0,
        ambient_k: 293.15,
    };
    let t0 = std::time::Instant::now();
    let mut t = 0;
    loop {
        let (s, y) = stepper.step(&state, &u, 1.0)?;
        state = s;
        t += 1;
        if t % 60 == 0 || y.soc >= 0.8 {
            println!(
                "t = {t:5} s  U = {:.4} V  phi = {:.4} V  Tc = {:.2} °C  Ts = {:.2} °C  SOC = {:.4}  P = {:.3} W",
                y.voltage_v,
                y.anode_potential_v,
                y.core_temperature_k - 273.15,
                y.surface_temperature_k - 273.15,
                y.soc,
                y.heat_w
            );
        }
        if y.soc >= 0.8 {
            break;
        }
    }
    println!(
        "{} states, wall {:.2} ms",
        stepper.model.n_states(),
        t0.elapsed().as_secs_f64() * 1e3
    );
    Ok(())
}
