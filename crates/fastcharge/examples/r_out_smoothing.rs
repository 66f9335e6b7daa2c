//! The MPC's R_out smoothing weight γ against charge time and R_out chatter (total variation
//! of R_out, K/W) at 20, 0 and 35 °C. `cargo run --release --example r_out_smoothing [γ,...]`
use fastcharge::control::mpc::MpcSettings;
use fastcharge::paper::{run_scenario, ControllerSpec, Scenario};
use fastcharge::{CellParameters, GridSpec};

fn main() {
    let gammas: Vec<f64> = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "0.001,0.01,0.1,1".into())
        .split(',')
        .map(|c| c.parse().unwrap())
        .collect();
    println!("| ambient | γ | charge time s | min φ⁻ mV | max U V | max T_c °C | R_out total variation K/W | step max ms |");
    println!("|---|---|---|---|---|---|---|---|");
    for amb in [20.0, 0.0, 35.0] {
        for &g in &gammas {
            let s = Scenario::new(
                "gamma",
                ControllerSpec::Mpc(MpcSettings {
                    gamma: g,
                    ..Default::default()
                }),
                amb,
            );
            let r = run_scenario(&CellParameters::vtc5a(), GridSpec::converged(), &s).unwrap();
            let m = r.result.summary();
            let rec = &r.result.records;
            let tv: f64 = rec
                .windows(2)
                .map(|w| (w[1].r_out_k_per_w - w[0].r_out_k_per_w).abs())
                .sum();
            println!(
                "| {amb} | {g} | {} | {:.2} | {:.4} | {:.2} | {:.1} | {:.2} |",
                m.charge_time_s,
                m.min_anode_potential_v * 1e3,
                m.max_voltage_v,
                m.max_core_temperature_k - 273.15,
                tv,
                r.step_ms.max
            );
        }
    }
}
