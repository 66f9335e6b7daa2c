//! fastcharge's SPMe on PyBaMM's Chen2020 set against PyBaMM's SPMe and DFN runs.
use fastcharge::params::pybamm::load_pybamm;
use fastcharge::reference::{compare_pybamm, reference_dir};
use fastcharge::GridSpec;
fn main() {
    let dir = reference_dir(std::path::Path::new("../shared/reference")).join("pybamm/Chen2020");
    let p = load_pybamm(&dir.join("parameters.json")).unwrap();
    println!("capacity {:.4} Ah, C_th {:.2} J/K, R_out {:.2} K/W", p.capacity.capacity_ah, p.thermal.whole_cell_heat_capacity_j_per_k, p.thermal.r_out_min_k_per_w);
    for tag in ["SPMe_isothermal", "DFN_isothermal", "SPMe_lumped", "DFN_lumped"] {
        for case in ["a_cc_charge_1C", "b_cc_charge_2C", "d_cccv_charge_1C", "e_cc_discharge_1C", "f_cc_charge_2C_0degC"] {
            let run = format!("{tag}_{case}");
            if !dir.join(format!("{run}.csv")).exists() { continue; }
            match compare_pybamm(&dir, &p, &run, GridSpec::converged()) {
                Ok(c) => println!("{run:40} n {:5} U rmse {:6.2} max {:6.2} mV | phi rmse {:6.2} max {:6.2} mV | T max {:.2} K", c.samples, c.voltage_rmse_v*1e3, c.voltage_max_error_v*1e3, c.anode_potential_rmse_v*1e3, c.anode_potential_max_error_v*1e3, c.temperature_max_error_k),
                Err(e) => println!("{run}: ERROR {e}"),
            }
        }
    }
}
