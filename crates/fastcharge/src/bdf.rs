//! Time series in the Battery Data Format (Battery Data Alliance, BDF ontology 1.0): its
//! column labels and units ("Test Time / s", "Voltage / V", "Current / A", "Surface
//! Temperature / degC", cumulative charge and energy in Ah and Wh, step counters), then the
//! model's own outputs under fastcharge's names (BDF has no term for a core temperature or an
//! anode potential). BDF's current is > 0 charging, as ours.
//!
//! Derived quantities follow the BDF definitions: Q_chg = ∫ max(I, 0) dt / 3600, Q_dchg =
//! ∫ max(−I, 0) dt / 3600, Q_net = Q_chg − Q_dchg, the energies with P = U I. A record's
//! current is the one applied over the interval that ends at it (fastcharge's runs hold it
//! over the interval), so each interval counts I_k (t_k − t_{k−1}) and, for the energy,
//! I_k (U_{k−1} + U_k)/2: exact for the charge, a step change counted in the right interval.

use crate::columns::{self, Column};
use crate::run::SimulationResult;

/// One column: its label (BDF's, or fastcharge's name for a model output) and values.
#[derive(Clone, Debug, PartialEq)]
pub struct BdfColumn {
    pub label: String,
    pub values: Vec<f64>,
}

/// fastcharge's columns that BDF columns replace (the rest follow under their own names).
const MAPPED: [&str; 4] = ["time_s", "current_a", "voltage_v", "surface_temperature_k"];

/// The BDF table of a run. `steps`: the step each record belongs to (an experiment's), for
/// the step counters; `closed_loop`: whether the controller's and estimator's columns are
/// appended.
pub fn table(res: &SimulationResult, steps: Option<&[usize]>, closed_loop: bool) -> Vec<BdfColumn> {
    let r = &res.records;
    let own: Vec<(String, Vec<f64>)> = columns::of_run(closed_loop)
        .filter(|c| !MAPPED.contains(&c.name))
        .map(|c: &Column| (c.name.to_string(), r.iter().map(|x| (c.get)(x)).collect()))
        .collect();
    from_series(
        &Series {
            time_s: r.iter().map(|x| x.time_s).collect(),
            current_a: r.iter().map(|x| x.current_a).collect(),
            voltage_v: r.iter().map(|x| x.outputs.voltage_v).collect(),
            surface_temperature_k: r.iter().map(|x| x.outputs.surface_temperature_k).collect(),
        },
        steps,
        own,
    )
}

/// The measured (or simulated) series a BDF table is made of.
#[derive(Clone, Debug, Default)]
pub struct Series {
    pub time_s: Vec<f64>,
    pub current_a: Vec<f64>,
    pub voltage_v: Vec<f64>,
    pub surface_temperature_k: Vec<f64>,
}

/// The BDF table of a series, `others` appended under their own names.
pub fn from_series(
    x: &Series,
    steps: Option<&[usize]>,
    others: Vec<(String, Vec<f64>)>,
) -> Vec<BdfColumn> {
    let n = x.time_s.len();
    let t = &x.time_s;
    let i = &x.current_a;
    let u = &x.voltage_v;
    let p: Vec<f64> = i.iter().zip(u).map(|(a, b)| a * b).collect();
    // the interval (t_{k−1}, t_k] at the record's current; its power at the mean voltage
    let cumulate = |f: &dyn Fn(f64) -> f64, y: &dyn Fn(usize) -> f64| {
        let mut out = Vec::with_capacity(n);
        let mut acc = 0.0;
        for k in 0..n {
            if k > 0 {
                acc += f(y(k)) * (t[k] - t[k - 1]) / 3600.0;
            }
            out.push(acc);
        }
        out
    };
    let pos = |v: f64| v.max(0.0);
    let neg = |v: f64| (-v).max(0.0);
    let current = |k: usize| i[k];
    let power = |k: usize| i[k] * 0.5 * (u[k] + u[k - 1]);
    let q_chg = cumulate(&pos, &current);
    let q_dchg = cumulate(&neg, &current);
    let e_chg = cumulate(&pos, &power);
    let e_dchg = cumulate(&neg, &power);
    let diff = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x - y).collect::<Vec<_>>();
    let sum = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x + y).collect::<Vec<_>>();
    let col = |label: &str, values: Vec<f64>| BdfColumn {
        label: label.to_string(),
        values,
    };
    let mut out = vec![
        col("Test Time / s", t.clone()),
        col("Current / A", i.clone()),
        col("Voltage / V", u.clone()),
        col("Power / W", p.clone()),
        col(
            "Surface Temperature / degC",
            x.surface_temperature_k.iter().map(|k| k - 273.15).collect(),
        ),
        col("Charging Capacity / Ah", q_chg.clone()),
        col("Discharging Capacity / Ah", q_dchg.clone()),
        col("Net Capacity / Ah", diff(&q_chg, &q_dchg)),
        col("Cumulative Capacity / Ah", sum(&q_chg, &q_dchg)),
        col("Charging Energy / Wh", e_chg.clone()),
        col("Discharging Energy / Wh", e_dchg.clone()),
        col("Net Energy / Wh", diff(&e_chg, &e_dchg)),
        col("Record Index / 1", (0..n).map(|k| k as f64).collect()),
    ];
    if let Some(s) = steps {
        // Step Count: one per step execution; Step Index: 1-based within the step; Step
        // Time: since the step began (at the record before its first, where it continues one)
        let mut index = Vec::with_capacity(n);
        let mut time = Vec::with_capacity(n);
        let (mut start, mut k_in) = (t.first().copied().unwrap_or(0.0), 0usize);
        for k in 0..n {
            if k > 0 && s[k] != s[k - 1] {
                start = t[k - 1];
                k_in = 0;
            }
            k_in += 1;
            index.push(k_in as f64);
            time.push(t[k] - start);
        }
        out.push(col("Step Count / 1", s.iter().map(|&v| v as f64).collect()));
        out.push(col("Step Index / 1", index));
        out.push(col("Step Time / s", time));
    }
    for (name, values) in others {
        out.push(BdfColumn {
            label: name,
            values,
        });
    }
    out
}

/// The table as CSV text (header of labels; numbers in their shortest exact form).
pub fn csv(table: &[BdfColumn]) -> String {
    let mut s = table
        .iter()
        .map(|c| c.label.as_str())
        .collect::<Vec<_>>()
        .join(",");
    s.push('\n');
    let n = table.first().map_or(0, |c| c.values.len());
    for k in 0..n {
        let row: Vec<String> = table.iter().map(|c| format!("{}", c.values[k])).collect();
        s.push_str(&row.join(","));
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cumulative_charge_and_energy_follow_the_bdf_definitions() {
        // 6 A for 600 s, rest 60 s, −3 A for 600 s, at a constant 4 V
        let mut x = Series::default();
        for k in 0..=1260 {
            let t = k as f64;
            x.time_s.push(t);
            x.current_a.push(if t < 600.0 {
                6.0
            } else if t < 660.0 {
                0.0
            } else {
                -3.0
            });
            x.voltage_v.push(4.0);
            x.surface_temperature_k.push(298.15);
        }
        let steps: Vec<usize> = x
            .time_s
            .iter()
            .map(|&t| {
                if t <= 600.0 {
                    0
                } else if t <= 660.0 {
                    1
                } else {
                    2
                }
            })
            .collect();
        let tab = from_series(&x, Some(&steps), vec![("soc".into(), vec![0.5; 1261])]);
        let get = |l: &str| &tab.iter().find(|c| c.label == l).unwrap().values;
        let last = |l: &str| *get(l).last().unwrap();
        // each record's current over the interval ending at it: 6 A over (0, 599] … exactly
        assert!((last("Charging Capacity / Ah") - 6.0 * 599.0 / 3600.0).abs() < 1e-12);
        assert!((last("Discharging Capacity / Ah") - 3.0 * 601.0 / 3600.0).abs() < 1e-12);
        assert!((last("Net Capacity / Ah") - (6.0 * 599.0 - 3.0 * 601.0) / 3600.0).abs() < 1e-12);
        assert!((last("Net Energy / Wh") - 4.0 * last("Net Capacity / Ah")).abs() < 1e-12);
        assert_eq!(get("Surface Temperature / degC")[0], 25.0);
        assert_eq!(last("Step Count / 1"), 2.0);
        assert_eq!(get("Step Index / 1")[661], 1.0);
        assert_eq!(get("Step Time / s")[661], 1.0);
        assert_eq!(tab.last().unwrap().label, "soc");
        let text = csv(&tab);
        assert!(text.starts_with("Test Time / s,Current / A,Voltage / V,"));
        assert_eq!(text.lines().count(), 1262);
    }
}
