//! The MPC's SQP iteration cap against charge time, limits and the slowest control step, at
//! 20, 0 and 35 °C (one run at a time: the timings are not shared with a second run).
//! `cargo run --release --example sqp_cap [caps, e.g. 6,8,12]`
use fastcharge::control::mpc::MpcSettings;
use fastcharge::paper::{run_scenario, ControllerSpec, Scenario};
use fastcharge::{CellParameters, GridSpec};

fn main() {
    let caps: Vec<usize> = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "4,6,8,12".into())
        .split(',')
        .map(|c| c.parse().unwrap())
        .collect();
    println!("| ambient | cap | charge time s | min φ⁻ mV | max U V | max T_c °C | step median ms | step max ms | capped steps |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for amb in [20.0, 0.0, 35.0] {
        for &cap in &caps {
            let s = Scenario::new(
                "cap",
                ControllerSpec::Mpc(MpcSettings {
                    sqp_max_iterations: cap,
                    ..Default::default()
                }),
                amb,
            );
            let r = run_scenario(&CellParameters::vtc5a(), GridSpec::converged(), &s).unwrap();
            let m = r.result.summary();
            println!(
                "| {amb} | {cap} | {} | {:.2} | {:.4} | {:.2} | {:.3} | {:.2} | {} |",
                m.charge_time_s,
                m.min_anode_potential_v * 1e3,
                m.max_voltage_v,
                m.max_core_temperature_k - 273.15,
                r.step_ms.median,
                r.step_ms.max,
                r.sqp_capped_steps
            );
        }
    }
}
