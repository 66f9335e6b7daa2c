//! Grid convergence: a grid against one with half its spacing on CC charges (max |ΔU|, |Δφ|
//! from 10 s after the current step on).
use fastcharge::{CellParameters, GridSpec, Inputs, Model, Stepper, ThermalMode};

fn run(grid: GridSpec, current: f64) -> Vec<(f64, f64)> {
    let m = Model::new(CellParameters::vtc5a(), grid, ThermalMode::TwoNode).unwrap();
    let mut st = Stepper::new(m);
    let mut s = st.initial_state(0.0, 293.15).unwrap();
    let u = Inputs {
        current_a: current,
        r_out_k_per_w: 14.0,
        ambient_k: 293.15,
    };
    let mut out = vec![];
    for _ in 0..4000 {
        match st.step(&s, &u, 1.0) {
            Ok((ns, y)) => {
                s = ns;
                out.push((y.voltage_v, y.anode_potential_v));
                if y.voltage_v >= 4.2 {
                    break;
                }
            }
            Err(_) => break,
        }
    }
    out
}

fn main() {
    let grids = [
        GridSpec::converged(),
        GridSpec {
            radial_intervals: 30,
            radial_growth: 1.1,
            ..GridSpec::converged()
        },
        GridSpec {
            radial_intervals: 24,
            radial_growth: 1.15,
            ..GridSpec::converged()
        },
        GridSpec {
            radial_intervals: 20,
            radial_growth: 1.15,
            ..GridSpec::converged()
        },
        GridSpec::finite_volume(80, 10, 5, 10),
        GridSpec::finite_volume(40, 10, 5, 10),
        GridSpec::paper(),
    ];
    for g in grids {
        for i in [7.5, 15.0] {
            let a = run(g, i);
            let b = run(g.halved(), i);
            let n = a.len().min(b.len());
            let (mut dv, mut dp) = (0.0f64, 0.0f64);
            for k in 9..n {
                dv = dv.max((a[k].0 - b[k].0).abs());
                dp = dp.max((a[k].1 - b[k].1).abs());
            }
            println!("Nr {:3} q {:.3} Nx {}/{}/{} I {:4} A: max dU {:.2} mV, max dphi {:.3} mV (n {} vs {})",
                g.radial_intervals, g.radial_growth, g.negative_intervals, g.separator_intervals, g.positive_intervals, i, dv*1e3, dp*1e3, a.len(), b.len());
        }
    }
}
