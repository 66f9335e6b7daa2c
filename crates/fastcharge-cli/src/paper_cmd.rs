//! `fastcharge paper`: every scenario of the paper's study in parallel, then the summary table,
//! one time series per run and the figures (Fig. 2, 5, 6, 7 and the β sweep).

use crate::output::{job_pool, progress_bar, timeseries_csv, ResultDir};
use crate::plot::{bar_chart, figure, protocol_style, Panel, Series, COLORS};
use anyhow::{anyhow, Result};
use fastcharge::control::{AnodePotentialAt, Limits};
use fastcharge::model::grid::GridSpec;
use fastcharge::paper::{run_scenario, scenarios, RunResult, Scenario};
use fastcharge::sim::Record;
use fastcharge::CellParameters;
use plotters::style::RGBColor;
use rayon::prelude::*;
use std::path::Path;

pub fn run_paper(
    params: &CellParameters,
    grid: GridSpec,
    out: &Path,
    jobs: Option<usize>,
) -> Result<()> {
    if let Some(j) = jobs {
        fastcharge::error::count_in_range("--jobs", j as i64, 1, 256)?;
    }
    job_pool(jobs)?.install(|| run_all(params, grid, out))
}

/// Runs every scenario of `list` on `params` in parallel; the runs in the list's order.
fn run_list(
    params: &CellParameters,
    grid: GridSpec,
    list: &[Scenario],
) -> Result<(Vec<RunResult>, f64)> {
    let pb = progress_bar(list.len() as u64, "runs");
    let t0 = std::time::Instant::now();
    let runs: Vec<Result<RunResult>> = list
        .par_iter()
        .map(|s| {
            let r = run_scenario(params, grid, s).map_err(|e| anyhow!("{}: {e}", s.id()));
            pb.set_message(s.id());
            pb.inc(1);
            r
        })
        .collect();
    pb.finish_and_clear();
    let wall = t0.elapsed().as_secs_f64();
    Ok((runs.into_iter().collect::<Result<_>>()?, wall))
}

/// `fastcharge run FILE` and `fastcharge paper --scenarios FILE`: the file's scenarios on
/// `params`; runs/*.csv, summary.csv/md, degradation.csv/md and fig_runs (every run's current,
/// R_out, φ⁻, U and T_c).
pub fn run_scenarios(
    params: &CellParameters,
    grid: GridSpec,
    list: &[Scenario],
    out: &Path,
    jobs: Option<usize>,
) -> Result<()> {
    let pool = job_pool(jobs)?;
    let dir = ResultDir::create(out)?;
    let (runs, wall) = pool.install(|| run_list(params, grid, list))?;
    let (md, _) = write_tables(
        &dir,
        &runs,
        wall,
        &params.side_reactions.enabled.to_string(),
    )?;
    runs_figure(&runs, &dir.path("fig_runs"))?;
    dir.commit()?;
    say!("{}", md.trim_end());
    say!(
        "\nwrote {}/summary.csv, summary.md, degradation.csv, degradation.md, runs/*.csv, fig_runs.png/svg ({} runs, wall {wall:.1} s)",
        out.display(),
        runs.len()
    );
    Ok(())
}

/// Every run's current, R_out, φ⁻, U and T_c over time, one colour per run.
fn runs_figure(runs: &[RunResult], stem: &Path) -> Result<()> {
    let mut panels: Vec<Panel> = [
        "current [A]",
        "R_out [K/W]",
        "anode potential [mV]",
        "voltage [V]",
        "core temperature [°C]",
    ]
    .into_iter()
    .map(Panel::new)
    .collect();
    let time = |p: &Record| p.time_s;
    for (k, r) in runs.iter().enumerate() {
        let c = COLORS[k % COLORS.len()];
        let label = r.scenario.id();
        panels[0]
            .series
            .push(series(r, &label, c, false, &time, &|p| p.current_a));
        panels[1]
            .series
            .push(series(r, &label, c, false, &time, &|p| p.r_out_k_per_w));
        panels[2]
            .series
            .push(series(r, &label, c, false, &time, &|p| {
                p.outputs.anode_potential_v * 1e3
            }));
        panels[3]
            .series
            .push(series(r, &label, c, false, &time, &|p| p.outputs.voltage_v));
        panels[4]
            .series
            .push(series(r, &label, c, false, &time, &|p| {
                p.outputs.core_temperature_k - 273.15
            }));
    }
    figure(stem, "Scenario runs", "time [s]", &panels, true)
}

fn run_all(params: &CellParameters, grid: GridSpec, out: &Path) -> Result<()> {
    let dir = ResultDir::create(out)?;
    let (runs, wall) = run_list(params, grid, &scenarios())?;
    let side = if params.side_reactions.enabled.any() {
        params.side_reactions.enabled
    } else {
        fastcharge::params::SideReactionSet::ALL
    };
    let (md, dmd) = write_tables(&dir, &runs, wall, &side.to_string())?;
    figures(&runs, &dir.path(""))?;
    degradation_figures(&runs, &dir.path(""))?;
    dir.commit()?;
    say!("{md}\n{}", dmd.trim_end());
    say!(
        "\nwrote {}/summary.csv, summary.md, degradation.csv, degradation.md, runs/*.csv, fig*.png/svg ({} runs, wall {wall:.1} s)",
        out.display(),
        runs.len()
    );
    Ok(())
}

/// runs/*.csv, summary.csv/md and degradation.csv/md of `runs` into `dir`; the two Markdown
/// tables back.
fn write_tables(
    dir: &ResultDir,
    runs: &[RunResult],
    wall: f64,
    side: &str,
) -> Result<(String, String)> {
    for r in runs {
        dir.write(
            &format!("runs/{}.csv", r.scenario.id()),
            &timeseries_csv(&r.result, true)?,
        )?;
    }
    let (csv, md) = summary_tables(runs, wall);
    dir.write("summary.csv", csv.as_bytes())?;
    dir.write("summary.md", md.as_bytes())?;
    let (dcsv, dmd) = degradation_tables(runs, side);
    dir.write("degradation.csv", dcsv.as_bytes())?;
    dir.write("degradation.md", dmd.as_bytes())?;
    Ok((md, dmd))
}

/// Which of its own limits a run broke (beyond the tolerances: 1 mV, 1 mV, 0.1 K).
fn violations(r: &RunResult, s: &fastcharge::sim::Summary) -> String {
    let l = r.scenario.controller.limits();
    let mut v = vec![];
    if s.max_voltage_v > l.max_voltage_v + 1e-3 {
        v.push(format!("U {:.4} V", s.max_voltage_v));
    }
    let (phi, at) = match l.anode_potential_at {
        AnodePotentialAt::XAverage => (s.min_anode_potential_v, ""),
        AnodePotentialAt::Separator => (s.min_anode_potential_separator_v, " at the separator"),
    };
    if phi < l.min_anode_potential_v - 1e-3 {
        v.push(format!("φ⁻{at} {:.1} mV", phi * 1e3));
    }
    if s.max_core_temperature_k > l.max_core_temperature_k + 0.1 {
        v.push(format!("T_c {:.1} °C", s.max_core_temperature_k - 273.15));
    }
    v.join("; ")
}

/// One row of the summary: (column, CSV value, Markdown value) from one set of numbers, so the
/// two tables cannot drift apart.
fn summary_row(r: &RunResult) -> Vec<(&'static str, String, String)> {
    let s = r.result.summary();
    let t = r.step_ms;
    let ended = matches!(s.end_reason, fastcharge::sim::EndReason::SocTarget { .. });
    let num = |v: f64, csv: usize, md: usize| (format!("{v:.csv$}"), format!("{v:.md$}"));
    // a column written the same in both tables
    let same = |name: &'static str, v: String| (name, v.clone(), v);
    let mut row = vec![
        same("scenario", r.scenario.scenario.clone()),
        same("controller", r.scenario.controller.label()),
        same("variant", r.scenario.variant.clone()),
        same("ambient_C", r.scenario.ambient_c.to_string()),
        (
            "charge_time_s",
            if ended {
                format!("{:.0}", s.charge_time_s)
            } else {
                String::new()
            },
            if ended {
                format!("{:.0}", s.charge_time_s)
            } else {
                format!("not reached ({})", s.end_reason_text)
            },
        ),
    ];
    for (name, v, csv, md) in [
        ("min_anode_potential_V", s.min_anode_potential_v, 5, 4),
        ("max_voltage_V", s.max_voltage_v, 5, 4),
        (
            "max_core_temperature_C",
            s.max_core_temperature_k - 273.15,
            3,
            2,
        ),
        ("mean_current_A", s.mean_current_a, 3, 2),
        ("step_ms_mean", t.mean, 4, 3),
        ("step_ms_median", t.median, 4, 3),
        ("step_ms_p99", t.p99, 4, 3),
        ("step_ms_max", t.max, 4, 3),
    ] {
        let (a, b) = num(v, csv, md);
        row.push((name, a, b));
    }
    row.push(same("softened_steps", s.softened_steps.to_string()));
    // distinct from softened constraints: the optimiser failed (fallback action) or its warm
    // start was applied unchecked (line search failed at the first iteration)
    row.push(same("fallback_steps", s.fallback_steps.to_string()));
    row.push(same(
        "unchecked_warm_start_steps",
        s.unchecked_warm_start_steps.to_string(),
    ));
    let (a, b) = num(r.qp_solves_mean, 2, 2);
    row.push(("qp_solves_mean", a, b));
    row.push(same("sqp_capped_steps", r.sqp_capped_steps.to_string()));
    let paper = r
        .scenario
        .paper_charge_time_s
        .map(|v| format!("{v:.0}"))
        .unwrap_or_default();
    row.push(same("paper_charge_time_s", paper));
    row.push((
        "end_reason",
        format!("\"{}\"", s.end_reason_text.replace('"', "'")),
        s.end_reason_text.clone(),
    ));
    let viol = violations(r, &s);
    row.push(("limit_violations", format!("\"{viol}\""), viol));
    row
}

fn summary_tables(runs: &[RunResult], wall: f64) -> (String, String) {
    let head: Vec<&str> = runs
        .first()
        .map(|r| summary_row(r).iter().map(|c| c.0).collect())
        .unwrap_or_default();
    let mut csv = head.join(",") + "\n";
    let mut md = format!("| {} |\n|{}\n", head.join(" | "), "---|".repeat(head.len()));
    for r in runs {
        let row = summary_row(r);
        csv.push_str(
            &row.iter()
                .map(|c| c.1.as_str())
                .collect::<Vec<_>>()
                .join(","),
        );
        csv.push('\n');
        md.push_str(&format!(
            "| {} |\n",
            row.iter()
                .map(|c| c.2.as_str())
                .collect::<Vec<_>>()
                .join(" | ")
        ));
    }
    md.push_str(&format!("\nWall time of the whole study: {wall:.1} s. Limits: U ≤ 4.2 V, φ⁻ ≥ 45 mV, T_c ≤ 45 °C (a run is flagged beyond 1 mV, 1 mV, 0.1 K). Times in s, potentials in V, temperatures in °C, controller compute per step in ms.\n"));
    (csv, md)
}

/// The degradation study's table: per ambient and protocol, what one 10 → 80 % charge costs
/// the cell in lithium (CSV in A h, Markdown in mA h).
fn degradation_tables(runs: &[RunResult], side: &str) -> (String, String) {
    let mut csv = String::from("ambient_C,controller,variant,charge_time_s,capacity_loss_sei_Ah,capacity_loss_plating_Ah,plated_lithium_end_Ah,dead_lithium_Ah,min_anode_potential_V,min_anode_potential_separator_V,max_core_temperature_C,limit_violations\n");
    let mut md = format!("### Degradation per charge (10 → 80 % SOC, side reactions {side}; O'Kane 2022 kinetics on the VTC5A)\n\n| ambient °C | controller | variant | charge time s | SEI loss mAh | plating loss mAh | of it still plated mAh | dead Li µAh | min φ⁻ mV | min φ⁻ at separator mV | max T_c °C |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in runs
        .iter()
        .filter(|r| r.scenario.scenario.starts_with("degradation_"))
    {
        let s = r.result.summary();
        let sc = &r.scenario;
        let ended = matches!(s.end_reason, fastcharge::sim::EndReason::SocTarget { .. });
        let time = if ended {
            format!("{:.0}", s.charge_time_s)
        } else {
            format!("not reached ({})", s.end_reason_text)
        };
        csv.push_str(&format!(
            "{},{},{},{},{:e},{:e},{:e},{:e},{:.5},{:.5},{:.3},\"{}\"\n",
            sc.ambient_c,
            sc.controller.label(),
            sc.variant,
            if ended {
                format!("{:.0}", s.charge_time_s)
            } else {
                String::new()
            },
            s.capacity_loss_sei_ah,
            s.capacity_loss_plating_ah,
            s.plated_lithium_end_ah,
            s.dead_lithium_ah,
            s.min_anode_potential_v,
            s.min_anode_potential_separator_v,
            s.max_core_temperature_k - 273.15,
            violations(r, &s)
        ));
        md.push_str(&format!(
            "| {} | {} | {} | {time} | {:.4} | {:.3} | {:.3} | {:.2} | {:.1} | {:.1} | {:.2} |\n",
            sc.ambient_c,
            sc.controller.label(),
            sc.variant,
            s.capacity_loss_sei_ah * 1e3,
            s.capacity_loss_plating_ah * 1e3,
            s.plated_lithium_end_ah * 1e3,
            s.dead_lithium_ah * 1e6,
            s.min_anode_potential_v * 1e3,
            s.min_anode_potential_separator_v * 1e3,
            s.max_core_temperature_k - 273.15,
        ));
    }
    md.push_str("\nPlating loss counts plated and dead lithium (PyBaMM's \"Loss of capacity to negative lithium plating\"). In O'Kane's partially reversible model lithium plates at any potential, exponentially less the higher φ⁻ is, and strips back towards an equilibrium amount c_e exp(−F φ/RT): what is still plated at the end of a charge is set mostly by the last minutes' potential and strips back at rest; the irreversible part is the dead lithium, which grows with the time lithium stays plated. Variants: `phi20mV` keeps φ⁻ ≥ 20 mV instead of 45 mV; `separator45mV` keeps 45 mV at the separator interface instead of the x-average.\n");
    (csv, md)
}

/// The degradation study's figures: per ambient, current, φ⁻ at the separator and the lithium
/// lost against time; and the loss per charge by protocol.
fn degradation_figures(runs: &[RunResult], out: &Path) -> Result<()> {
    let time = |p: &Record| p.time_s;
    let set: Vec<(&str, &str, RGBColor, bool)> = [
        ("CCCV-6A", ""),
        ("CCCV-15A", ""),
        ("PID", ""),
        ("MPC", ""),
        ("MPC", "phi20mV"),
        ("MPC", "separator45mV"),
    ]
    .into_iter()
    .map(|(l, v)| {
        let (c, d) = protocol_style(l, v);
        (l, v, c, d)
    })
    .collect();
    let mut per_charge: Vec<(String, Vec<f64>, RGBColor)> = set
        .iter()
        .map(|(l, v, c, _)| {
            let name = if v.is_empty() {
                l.to_string()
            } else {
                format!("{l} {v}")
            };
            (name, vec![], *c)
        })
        .collect();
    let ambients = ["20", "0", "35"];
    let mut sei_per_charge: Vec<Vec<f64>> = vec![vec![]; set.len()];
    for amb in ambients {
        let sc = format!("degradation_{amb}C");
        let mut panels: Vec<Panel> = [
            "current [A]",
            "anode potential at separator [mV]",
            "plating loss [mAh]",
            "SEI loss [mAh]",
        ]
        .into_iter()
        .map(Panel::new)
        .collect();
        panels[1].limits.push((0.0, "0 V".into()));
        for (k, (label, variant, c, dashed)) in set.iter().enumerate() {
            let Some(r) = pick(runs, &sc, label, variant) else {
                per_charge[k].1.push(0.0);
                sei_per_charge[k].push(0.0);
                continue;
            };
            let name = &per_charge[k].0;
            let (c, dashed) = (*c, *dashed);
            panels[0]
                .series
                .push(series(r, name, c, dashed, &time, &|p| p.current_a));
            panels[1]
                .series
                .push(series(r, name, c, dashed, &time, &|p| {
                    p.outputs.anode_potential_separator_v * 1e3
                }));
            panels[2]
                .series
                .push(series(r, name, c, dashed, &time, &|p| {
                    p.capacity_loss_plating_ah() * 1e3
                }));
            panels[3]
                .series
                .push(series(r, name, c, dashed, &time, &|p| {
                    p.capacity_loss_sei_ah() * 1e3
                }));
            let sm = r.result.summary();
            per_charge[k].1.push(sm.capacity_loss_plating_ah * 1e3);
            sei_per_charge[k].push(sm.capacity_loss_sei_ah * 1e3);
        }
        figure(
            &out.join(format!("fig_degradation_{amb}C")),
            &format!("Lithium lost per charge at {amb} °C (SEI + plating, 10 → 80 % SOC)"),
            "time [s]",
            &panels,
            true,
        )?;
    }
    // SEI in µAh beside the plating in mAh: one chart each (their values differ by 10³, and
    // labels of a mixed log chart overlap)
    let cats = ambients.map(|a| format!("{a} °C"));
    bar_chart(
        &out.join("fig_degradation_per_charge"),
        "Lithium lost to plating per 10 → 80 % charge (plated + dead)",
        "plating loss [mAh] (log scale)",
        &cats,
        &per_charge,
    )?;
    let sei: Vec<(String, Vec<f64>, RGBColor)> = per_charge
        .iter()
        .zip(sei_per_charge)
        .map(|((name, _, c), v)| (name.clone(), v.iter().map(|x| x * 1e3).collect(), *c))
        .collect();
    bar_chart(
        &out.join("fig_degradation_sei_per_charge"),
        "Lithium lost to SEI per 10 → 80 % charge",
        "SEI loss [µAh] (log scale)",
        &cats,
        &sei,
    )
}

fn pick<'a>(
    runs: &'a [RunResult],
    scenario: &str,
    label: &str,
    variant: &str,
) -> Option<&'a RunResult> {
    runs.iter().find(|r| {
        r.scenario.scenario == scenario
            && r.scenario.controller.label() == label
            && r.scenario.variant == variant
    })
}

fn series(
    r: &RunResult,
    label: &str,
    color: RGBColor,
    dashed: bool,
    x: &dyn Fn(&Record) -> f64,
    y: &dyn Fn(&Record) -> f64,
) -> Series {
    Series {
        label: label.into(),
        points: r.result.records.iter().map(|p| (x(p), y(p))).collect(),
        color,
        dashed,
    }
}

fn figures(runs: &[RunResult], out: &Path) -> Result<()> {
    let l = Limits::default();
    let time = |p: &Record| p.time_s;
    let soc = |p: &Record| p.outputs.soc * 100.0;
    // Fig. 5: per ambient, CCCV vs PID vs MPC
    for amb in ["20", "0", "35"] {
        let sc = format!("ambient_{amb}C");
        let set: Vec<(&str, RGBColor, bool)> = vec![
            ("CCCV-6A", protocol_style("CCCV-6A", "").0, true),
            ("CCCV-15A", protocol_style("CCCV-15A", "").0, false),
            ("PID", protocol_style("PID", "").0, false),
            ("MPC", protocol_style("MPC", "").0, false),
        ];
        let mut panels: Vec<Panel> = [
            "current [A]",
            "R_out [K/W]",
            "anode potential [mV]",
            "voltage [V]",
            "core temperature [°C]",
        ]
        .into_iter()
        .map(Panel::new)
        .collect();
        panels[2]
            .limits
            .push((l.min_anode_potential_v * 1e3, "45 mV".into()));
        panels[3].limits.push((l.max_voltage_v, "4.2 V".into()));
        panels[4]
            .limits
            .push((l.max_core_temperature_k - 273.15, "45 °C".into()));
        for (label, c, dashed) in set {
            if let Some(r) = pick(runs, &sc, label, "") {
                panels[0]
                    .series
                    .push(series(r, label, c, dashed, &time, &|p| p.current_a));
                panels[1]
                    .series
                    .push(series(r, label, c, dashed, &time, &|p| p.r_out_k_per_w));
                panels[2]
                    .series
                    .push(series(r, label, c, dashed, &time, &|p| {
                        p.outputs.anode_potential_v * 1e3
                    }));
                panels[3]
                    .series
                    .push(series(r, label, c, dashed, &time, &|p| p.outputs.voltage_v));
                panels[4]
                    .series
                    .push(series(r, label, c, dashed, &time, &|p| {
                        p.outputs.core_temperature_k - 273.15
                    }));
            }
        }
        figure(
            &out.join(format!("fig5_{amb}C")),
            &format!("CCCV, PID and MPC at {amb} °C, 10 → 80 % SOC"),
            "time [s]",
            &panels,
            true,
        )?;
    }
    // Fig. 6: charge and compute time at 20 °C, paper beside fastcharge (minutes, log axis)
    let mut bars = vec![];
    let cats = vec![
        "charge time [min]".to_string(),
        "compute time per charge [min]".to_string(),
    ];
    bars.push((
        "PID (paper)".to_string(),
        vec![9.63, 0.12],
        RGBColor(120, 160, 220),
    ));
    bars.push((
        "MPC (paper)".to_string(),
        vec![9.08, 77.12],
        RGBColor(230, 130, 130),
    ));
    for (label, c) in [
        ("PID", protocol_style("PID", "").0),
        ("MPC", protocol_style("MPC", "").0),
        ("MPC-RTI", protocol_style("MPC-RTI", "").0),
    ] {
        if let Some(r) = pick(runs, "ambient_20C", label, "") {
            let s = r.result.summary();
            bars.push((
                format!("{label} (fastcharge)"),
                vec![s.charge_time_s / 60.0, r.step_ms.total_s / 60.0],
                c,
            ));
        }
    }
    bar_chart(
        &out.join("fig6_times"),
        "Charge and computation time at 20 °C",
        "minutes (log scale)",
        &cats,
        &bars,
    )?;
    // Fig. 7: ageing
    let mut panels: Vec<Panel> = [
        "current [A]",
        "R_out [K/W]",
        "anode potential [mV]",
        "core temperature [°C]",
    ]
    .into_iter()
    .map(Panel::new)
    .collect();
    panels[2]
        .limits
        .push((l.min_anode_potential_v * 1e3, "45 mV".into()));
    panels[3]
        .limits
        .push((l.max_core_temperature_k - 273.15, "45 °C".into()));
    for (k, soh) in [100, 95, 90, 85, 80].iter().enumerate() {
        if let Some(r) = pick(runs, &format!("ageing_soh{soh}"), "MPC", "") {
            let fade = 60 + 35 * k as u8;
            let c = RGBColor(220, fade.saturating_sub(40), fade.saturating_sub(40));
            let label = format!(
                "SOH {soh} %, R_f ×{:.2}",
                r.scenario.film_resistance_multiplier
            );
            panels[0]
                .series
                .push(series(r, &label, c, false, &soc, &|p| p.current_a));
            panels[1]
                .series
                .push(series(r, &label, c, false, &soc, &|p| p.r_out_k_per_w));
            panels[2]
                .series
                .push(series(r, &label, c, false, &soc, &|p| {
                    p.outputs.anode_potential_v * 1e3
                }));
            panels[3]
                .series
                .push(series(r, &label, c, false, &soc, &|p| {
                    p.outputs.core_temperature_k - 273.15
                }));
        }
    }
    figure(
        &out.join("fig7_ageing"),
        "MPC on aged cells at 20 °C",
        "SOC [%]",
        &panels,
        true,
    )?;
    // Fig. 2: characterisation
    let mut panels: Vec<Panel> = [
        "current [A]",
        "core temperature [°C]",
        "anode potential [mV]",
    ]
    .into_iter()
    .map(Panel::new)
    .collect();
    panels[2].limits.push((0.0, "0 V (plating)".into()));
    for (k, v) in [
        "baseline",
        "current2C",
        "current4C",
        "current6C",
        "ambient-20C",
        "ambient60C",
    ]
    .iter()
    .enumerate()
    {
        if let Some(r) = pick(runs, "characterisation", "schedule", v) {
            // from 5 % SOC on: the first minutes' high anode potential would flatten the plot
            let mut r = r.clone();
            r.result.records.retain(|p| p.outputs.soc >= 0.05);
            let r = &r;
            let c = COLORS[k % 8];
            panels[0]
                .series
                .push(series(r, v, c, false, &soc, &|p| p.current_a));
            panels[1].series.push(series(r, v, c, false, &soc, &|p| {
                p.outputs.core_temperature_k - 273.15
            }));
            panels[2].series.push(series(r, v, c, false, &soc, &|p| {
                p.outputs.anode_potential_v * 1e3
            }));
        }
    }
    figure(&out.join("fig2_characterisation"), "System characterisation: 1C at 25 °C with current steps (30 % SOC) and ambient steps (70 % SOC)", "SOC [%]", &panels, true)?;
    // charge time against β
    let pts: Vec<(f64, f64)> = runs
        .iter()
        .filter(|r| r.scenario.scenario == "beta_sweep")
        .filter_map(|r| match &r.scenario.controller {
            fastcharge::paper::ControllerSpec::Mpc(s) => {
                Some((s.beta.log10(), r.result.summary().charge_time_s))
            }
            _ => None,
        })
        .collect();
    let mut pts = pts;
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    figure(
        &out.join("fig_beta"),
        "MPC charge time against the smoothing weight β (20 °C)",
        "log10 β",
        &[Panel {
            y_label: "charge time [s]".into(),
            series: vec![Series {
                label: "MPC".into(),
                points: pts,
                color: COLORS[1],
                dashed: false,
            }],
            limits: vec![],
        }],
        true,
    )?;
    Ok(())
}
