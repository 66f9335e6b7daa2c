//! Where the surface-temperature error of a fitted cell comes from: its heat or its thermal
//! network (issue 11). Each measured charge is run on the cell with the chamber's R_out; then
//! the two-node network alone (the cell's R_in, C_c, C_s and the same R_out) is driven again
//! by two heats:
//! - the model's own, P = I (U − U_H) — a check that this integration reproduces the model's
//!   T_s;
//! - the heat the *measured* voltage implies, P + I (U_m − U): the overpotential's heat with
//!   the voltage error taken out (the entropic part stays the model's).
//!
//! If the second is within 1 K where the first is not, the heat is at fault (the voltage model
//! in the cold); if both miss alike, the network or the chamber is. `PROFILE=1C` also prints
//! each matching charge's calorimetric reading of ∂U/∂T by SOC ([`entropic_reading`]).
//!
//! `cargo run --release --example thermal_heat_split -- [cell.toml|vtc5a] [chamber R_out K/W]
//! [data dir]` (default: vtc5a, 14 K/W, `../shared/reference/vtc5a-measured`).
use fastcharge::fit::calorimetry::entropic_reading;
use fastcharge::fit::data::MeasuredCharge;
use fastcharge::fit::simulate::charge_model;
use fastcharge::{CellParameters, GridSpec, Inputs, Stepper};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// One charge's rows: current A, measured U V and T_s K, the model's U V, T_s K and heat W.
struct Rows {
    time_s: Vec<f64>,
    current_a: Vec<f64>,
    measured_v: Vec<f64>,
    measured_ts_k: Vec<f64>,
    model_v: Vec<f64>,
    model_ts_k: Vec<f64>,
    heat_w: Vec<f64>,
}

fn run(cell: &CellParameters, c: &MeasuredCharge, r_out: f64) -> Result<Rows, String> {
    let model = charge_model(cell, c, GridSpec::converged()).map_err(|e| e.to_string())?;
    let is = model.surface_index();
    let mut st = Stepper::new(model);
    let (t, i) = (&c.profile.time_s, &c.profile.current_a);
    let u = |current_a: f64| Inputs {
        current_a,
        r_out_k_per_w: r_out,
        ambient_k: c.chamber_k,
    };
    let mut x = st
        .model
        .initial_state(0.0, c.surface_temperature_k[0])
        .map_err(|e| e.to_string())?;
    let mut rows = Rows {
        time_s: vec![],
        current_a: vec![],
        measured_v: vec![],
        measured_ts_k: vec![],
        model_v: vec![],
        model_ts_k: vec![],
        heat_w: vec![],
    };
    for k in 0..t.len() {
        if k > 0 {
            let ui = u(0.5 * (i[k - 1] + i[k]));
            if st
                .map
                .step(&st.model, &mut x, &ui, t[k] - t[k - 1])
                .is_err()
            {
                break; // the model stops: keep the rows it reached
            }
        }
        let o = st.model.outputs(&x, &st.model.point(&x, &u(i[k])));
        rows.time_s.push(t[k]);
        rows.current_a.push(i[k]);
        rows.measured_v.push(c.voltage_v[k]);
        rows.measured_ts_k.push(c.surface_temperature_k[k]);
        rows.model_v.push(o.voltage_v);
        rows.model_ts_k.push(x[is]);
        rows.heat_w.push(o.heat_w);
    }
    Ok(rows)
}

/// The two-node network driven by `heat_w` per row (linear between rows), Crank–Nicolson in
/// sub-steps of at most 0.25 s; returns T_s per row.
fn network(
    cell: &CellParameters,
    r_out: f64,
    ambient_k: f64,
    t: &[f64],
    heat_w: &[f64],
) -> Vec<f64> {
    let th = &cell.thermal;
    let (r_in, cc, cs) = (
        th.r_in_k_per_w,
        th.core_heat_capacity_j_per_k,
        th.surface_heat_capacity_j_per_k,
    );
    // deviations from the ambient: d/dt [a, b] = A [a, b] + [P/C_c, 0]
    let a = [
        [-1.0 / (r_in * cc), 1.0 / (r_in * cc)],
        [1.0 / (r_in * cs), -(1.0 / r_in + 1.0 / r_out) / cs],
    ];
    let mut y = [0.0f64, 0.0];
    // the cell starts at its first surface reading, the ambient is the chamber
    let start = ambient_k;
    let mut out = vec![start + y[1]];
    for k in 1..t.len() {
        let dt_row = t[k] - t[k - 1];
        let n = (dt_row / 0.25).ceil().max(1.0) as usize;
        let h = dt_row / n as f64;
        for s in 0..n {
            let f0 = (s as f64) / n as f64;
            let f1 = (s as f64 + 1.0) / n as f64;
            let p0 = heat_w[k - 1] + f0 * (heat_w[k] - heat_w[k - 1]);
            let p1 = heat_w[k - 1] + f1 * (heat_w[k] - heat_w[k - 1]);
            // (I − h/2 A) y1 = (I + h/2 A) y0 + h/2 (b0 + b1)
            let r = [
                y[0] + 0.5 * h * (a[0][0] * y[0] + a[0][1] * y[1]) + 0.5 * h * (p0 + p1) / cc,
                y[1] + 0.5 * h * (a[1][0] * y[0] + a[1][1] * y[1]),
            ];
            let m = [
                [1.0 - 0.5 * h * a[0][0], -0.5 * h * a[0][1]],
                [-0.5 * h * a[1][0], 1.0 - 0.5 * h * a[1][1]],
            ];
            let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
            y = [
                (r[0] * m[1][1] - m[0][1] * r[1]) / det,
                (m[0][0] * r[1] - m[1][0] * r[0]) / det,
            ];
        }
        out.push(start + y[1]);
    }
    out
}

fn rmse(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / n as f64).sqrt()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let cell = match args.next().as_deref() {
        None | Some("vtc5a") => CellParameters::vtc5a(),
        Some(p) => CellParameters::load(std::path::Path::new(p))?,
    };
    let r_out: f64 = args.next().map_or(Ok(14.0), |s| s.parse())?;
    let dir = args.next().map_or_else(
        || {
            fastcharge::reference::reference_dir(std::path::Path::new("../shared/reference"))
                .join("vtc5a-measured")
        },
        PathBuf::from,
    );
    let mut files: Vec<_> = std::fs::read_dir(&dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("US"))
        })
        .collect();
    files.sort();
    println!("| case | T_s RMSE model K | network, model heat K | network, measured-voltage heat K | rise measured K | model K | measured-voltage heat K | U RMSE mV |");
    println!("|---|---|---|---|---|---|---|---|");
    // per set point (°C): worst of the model and of the measured-voltage heat
    let mut by_temp: BTreeMap<i64, (f64, f64)> = BTreeMap::new();
    for f in files {
        let c = MeasuredCharge::load(&f)?;
        let r = run(&cell, &c, r_out)?;
        let own = network(&cell, r_out, c.chamber_k, &r.time_s, &r.heat_w);
        let corrected: Vec<f64> = (0..r.heat_w.len())
            .map(|k| r.heat_w[k] + r.current_a[k] * (r.measured_v[k] - r.model_v[k]))
            .collect();
        let meas = network(&cell, r_out, c.chamber_k, &r.time_s, &corrected);
        let m = &r.measured_ts_k;
        let rise = |v: &[f64]| v.iter().cloned().fold(f64::MIN, f64::max) - v[0];
        let (e_model, e_own, e_meas) = (rmse(&r.model_ts_k, m), rmse(&own, m), rmse(&meas, m));
        println!(
            "| {} | {:.2} | {:.2} | {:.2} | {:.1} | {:.1} | {:.1} | {:.1} |",
            c.name,
            e_model,
            e_own,
            e_meas,
            rise(&m[..r.time_s.len()]),
            rise(&r.model_ts_k),
            rise(&meas),
            1e3 * rmse(&r.model_v, &r.measured_v)
        );
        if std::env::var("TRACE").is_ok_and(|v| c.name.contains(&v)) {
            let n = r.time_s.len();
            for k in (0..n).step_by((n / 20).max(1)) {
                println!(
                    "    t {:6.0} s  I {:5.2} A  T_s meas {:6.2}  model {:6.2}  meas-heat {:6.2} °C  heat {:5.2} W  ΔU {:+5.1} mV",
                    r.time_s[k],
                    r.current_a[k],
                    m[k] - 273.15,
                    r.model_ts_k[k] - 273.15,
                    meas[k] - 273.15,
                    r.heat_w[k],
                    1e3 * (r.measured_v[k] - r.model_v[k])
                );
            }
        }
        if std::env::var("PROFILE").is_ok_and(|v| c.name.contains(&v)) {
            // the calorimetric reading of the reversible heat (fit::calorimetry)
            let e = entropic_reading(&cell, &c, r_out, GridSpec::converged())?;
            let cells: Vec<String> = e
                .dudt_v_per_k
                .iter()
                .map(|v| v.map_or("  –  ".into(), |v| format!("{:+.2}", 1e3 * v)))
                .collect();
            println!("    ∂U/∂T mV/K by SOC 0–10 … 90–100 %: {}", cells.join(" "));
        }
        let key = (c.chamber_k - 273.15).round() as i64;
        let e = by_temp.entry(key).or_insert((0.0, 0.0));
        *e = (e.0.max(e_model), e.1.max(e_meas));
    }
    println!("\n| set point (first reading) °C | worst T_s RMSE, model heat K | measured-voltage heat K |");
    println!("|---|---|---|");
    for (t, (a, b)) in by_temp {
        println!("| {t} | {a:.2} | {b:.2} |");
    }
    Ok(())
}
