//! Prints fastcharge and PyBaMM voltage / anode potential side by side for one run.
use fastcharge::params::pybamm::load_pybamm;
use fastcharge::profile::{run_profile, Profile};
use fastcharge::reference::reference_dir;
use fastcharge::{GridSpec, Model, Stepper, ThermalMode};
fn main() {
    let run = std::env::args()
        .nth(1)
        .unwrap_or("SPMe_isothermal_a_cc_charge_1C".into());
    let dir = reference_dir(std::path::Path::new("../shared/reference")).join("pybamm/Chen2020");
    let p = load_pybamm(&dir.join("parameters.json")).unwrap();
    let text = std::fs::read_to_string(dir.join(format!("{run}.csv"))).unwrap();
    let prof = Profile::parse(&text).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|v| v.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    let mode = if run.contains("lumped") {
        ThermalMode::TwoNode
    } else {
        ThermalMode::Isothermal
    };
    let r_out = p.thermal.r_out_min_k_per_w;
    let mut st = Stepper::new(Model::new(p, GridSpec::converged(), mode).unwrap());
    let mut s = st.initial_state(0.1, 298.15).unwrap();
    let (samples, _) = run_profile(&mut st, &mut s, &prof, r_out, 298.15, |_| false);
    for k in [0usize, 1, 10, 100, 500, 1000, 1500, 2000] {
        if let Some(x) = samples.get(k) {
            let r = &rows[k];
            println!("T {:.2} vs {:.2} P {:.3} vs {:.3} | t {:5}: U {:.4} vs {:.4} (d {:+.1} mV) phi {:.4} vs xavg {:.4} (d {:+.1} mV) sto_surf_n {:.4} vs {:.4}", x.outputs.core_temperature_k, r[5], x.outputs.heat_w, r[15], x.time_s, x.outputs.voltage_v, r[2], (x.outputs.voltage_v - r[2]) * 1e3, x.outputs.anode_potential_v, r[4], (x.outputs.anode_potential_v - r[4]) * 1e3, x.outputs.theta_surface_negative, r[13]);
        }
    }
}
