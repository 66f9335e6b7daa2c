//! The EKF from a wrong start: a 10 % SOC error and a 3 K temperature error, no mismatch,
//! noisy sensors (σ_U = 2 mV, σ_T = 0.2 K, 20 mA current offset), a 10 A charge at 20 °C.
//! Prints the estimation errors over time and the update's wall time.
//!
//! `cargo run --release --example ekf_convergence [grid] [ekf-grid]`: the plant on `grid`
//! (default converged), the filter on `ekf-grid` (default the plant's; a coarser one is a
//! reduced-state filter, its errors then including its model's discretisation).
use fastcharge::closed_loop::{run_with, Bms, ClosedLoopSpec, Environment};
use fastcharge::control::cccv::Cccv;
use fastcharge::control::Action;
use fastcharge::estimate::{Ekf, EkfSettings, InitialGuess};
use fastcharge::sensors::{SensorSpec, Sensors};
use fastcharge::{CellParameters, GridSpec, Model, Stepper, ThermalMode};

fn main() {
    let grid = std::env::args()
        .nth(1)
        .map(|g| GridSpec::parse(&g).unwrap())
        .unwrap_or(GridSpec::converged());
    let ekf_grid = std::env::args()
        .nth(2)
        .map(|g| GridSpec::parse(&g).unwrap())
        .unwrap_or(grid);
    let amb = 293.15;
    let sensors = SensorSpec {
        seed: 7,
        ..SensorSpec::noisy_bms()
    };
    for (soc, guess_soc, dt_k) in [(0.1, 0.2, 3.0), (0.3, 0.2, -3.0), (0.2, 0.1, 3.0)] {
        let model = Model::new(CellParameters::vtc5a(), grid, ThermalMode::TwoNode).unwrap();
        let mut plant = Stepper::new(model);
        let mut state = plant.initial_state(soc, amb).unwrap();
        let guess = InitialGuess {
            soc: guess_soc,
            temperature_k: amb + dt_k,
        };
        let filter = Stepper::new(
            Model::new(CellParameters::vtc5a(), ekf_grid, ThermalMode::TwoNode).unwrap(),
        );
        let mut ekf = Ekf::new(EkfSettings::default(), filter.clone(), guess, &sensors).unwrap();
        let mut s = Sensors::new(sensors).unwrap();
        let mut ctl = Cccv::new(10.0, 4.2, 14.0, filter).unwrap();
        let spec = ClosedLoopSpec {
            environment: Environment::constant(amb),
            soc_target: 0.8,
            dt_s: 1.0,
            max_duration_s: 3600.0,
            initial_action: Action {
                current_a: 0.0,
                r_out_k_per_w: 14.0,
            },
        };
        let bms = Bms {
            sensors: &mut s,
            estimator: &mut ekf,
            controller: &mut ctl,
        };
        let r = run_with(&mut plant, &mut state, bms, &spec, &mut |_| None).unwrap();
        println!("true SOC {soc}, guess {guess_soc}, ΔT {dt_k} K: {}", r.end);
        let mut worst = [0.0f64; 3];
        for rec in &r.records {
            let e = [
                (rec.estimate.soc - rec.outputs.soc) * 100.0,
                (rec.estimate.anode_potential_v - rec.outputs.anode_potential_v) * 1e3,
                rec.estimate.core_temperature_k - rec.outputs.core_temperature_k,
            ];
            if rec.time_s >= 120.0 {
                for k in 0..3 {
                    worst[k] = worst[k].max(e[k].abs());
                }
            }
            if [0.0, 1.0, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0].contains(&rec.time_s) {
                println!(
                    "  t {:>4} s  SOC err {:>7.3} %  φ⁻ err {:>7.3} mV (σ {:.3})  T_c err {:>6.3} K",
                    rec.time_s,
                    e[0],
                    e[1],
                    rec.estimate.anode_potential_std_v * 1e3,
                    e[2]
                );
            }
        }
        let mut ms: Vec<f64> = r.records.iter().map(|r| r.estimate.estimator_ms).collect();
        ms.sort_by(f64::total_cmp);
        println!(
            "  from 120 s: |SOC err| ≤ {:.3} %, |φ⁻ err| ≤ {:.3} mV, |T_c err| ≤ {:.3} K; update median {:.1} µs",
            worst[0],
            worst[1],
            worst[2],
            ms[ms.len() / 2] * 1e3
        );
    }
}
