//! PID and MPC on the plant at an ambient (°C, first argument), 10 → 80 % SOC.
use fastcharge::closed_loop::{run, ClosedLoopSpec, Environment};
use fastcharge::control::mpc::{Mpc, MpcMode, MpcSettings};
use fastcharge::control::pid::{ParallelPid, PidSettings};
use fastcharge::control::{Action, Controller};
use fastcharge::{CellParameters, GridSpec, Model, Stepper, ThermalMode};
fn main() {
    let amb_c: f64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(20.0);
    let amb = amb_c + 273.15;
    let plant = Stepper::new(
        Model::new(
            CellParameters::vtc5a(),
            GridSpec::converged(),
            ThermalMode::TwoNode,
        )
        .unwrap(),
    );
    let s0 = plant.initial_state(0.1, amb).unwrap();
    let spec = ClosedLoopSpec {
        environment: Environment::constant(amb),
        soc_target: 0.8,
        dt_s: 1.0,
        max_duration_s: 7200.0,
        initial_action: Action {
            current_a: 0.0,
            r_out_k_per_w: 14.0,
        },
    };
    let mut tuned = PidSettings::default();
    if let Ok(v) = std::env::var("PID_U") {
        let g: Vec<f64> = v.split(',').map(|x| x.parse().unwrap()).collect();
        tuned.voltage = fastcharge::control::pid::Gains {
            kp: g[0],
            ki: g[1],
            kd: g[2],
        };
    }
    if let Ok(v) = std::env::var("PID_TARGET_C") {
        tuned.core_temperature_target_k = 273.15 + v.parse::<f64>().unwrap();
    }
    let mut ctls: Vec<Box<dyn Controller>> = vec![
        Box::new(ParallelPid::new(tuned).unwrap()),
        Box::new(Mpc::new(MpcSettings::default(), plant.clone()).unwrap()),
        Box::new(
            Mpc::new(
                MpcSettings {
                    mode: MpcMode::Rti,
                    ..Default::default()
                },
                plant.clone(),
            )
            .unwrap(),
        ),
    ];
    for c in ctls.iter_mut() {
        let mut p = plant.clone();
        let t0 = std::time::Instant::now();
        let r = run(&mut p, s0.clone(), c.as_mut(), &spec).expect("closed loop");
        let s = r.summary();
        let mut ms: Vec<f64> = r.records.iter().skip(1).map(|r| r.controller_ms).collect();
        ms.sort_by(|a, b| a.partial_cmp(b).unwrap());
        println!("{:8} {}: {:.0} s, min phi {:.2} mV, max U {:.4} V, max Tc {:.2} C, mean I {:.2} A; ctl median {:.3} ms max {:.2} ms; softened {}; wall {:.2} s",
            c.name(), s.end_reason_text, s.charge_time_s, s.min_anode_potential_v * 1e3, s.max_voltage_v, s.max_core_temperature_k - 273.15, s.mean_current_a,
            ms[ms.len() / 2], ms[ms.len() - 1], r.records.iter().filter(|r| r.softened).count(), t0.elapsed().as_secs_f64());
        for k in [1usize, 2, 5, 10, 20, 60, 120, 240, 400, 500] {
            if let Some(rec) = r.records.get(k) {
                print!(
                    "  t{}: I {:.2} R {:.1} phi {:.1} U {:.3} Tc {:.1} |",
                    k,
                    rec.current_a,
                    rec.r_out_k_per_w,
                    rec.outputs.anode_potential_v * 1e3,
                    rec.outputs.voltage_v,
                    rec.outputs.core_temperature_k - 273.15
                );
            }
        }
        println!();
    }
}
