//! `fastcharge cycle`: protocols cycled to capacity fade with SEI and plating carried from
//! cycle to cycle, in parallel (one protocol per job); cycles.csv, summary.md and the
//! capacity-fade figure.

use crate::output::{job_pool, progress_bar, ResultDir};
use crate::plot::{figure, protocol_style, Panel, Series};
use anyhow::{anyhow, Result};
use fastcharge::cycling::{protocol, run_cycles, CycleResult, CycleSpec};
use fastcharge::model::grid::GridSpec;
use fastcharge::CellParameters;
use rayon::prelude::*;
use std::path::Path;

/// Runs every protocol of `names` with the settings of `base` (its controller replaced).
pub fn run_cycle(
    params: &CellParameters,
    grid: GridSpec,
    names: &[String],
    base: &CycleSpec,
    out: &Path,
    jobs: Option<usize>,
) -> Result<()> {
    base.validate()?;
    let mut seen = std::collections::HashSet::new();
    if let Some(d) = names.iter().find(|n| !seen.insert(n.trim().to_string())) {
        anyhow::bail!("--controller: value {d:?} given twice (allowed: each protocol once)");
    }
    let specs: Vec<(String, CycleSpec)> = names
        .iter()
        .map(|n| {
            let c = protocol(n.trim()).map_err(|e| anyhow!("--{e}"))?;
            Ok((
                n.trim().to_string(),
                CycleSpec {
                    controller: c,
                    ..base.clone()
                },
            ))
        })
        .collect::<Result<_>>()?;
    let pool = job_pool(jobs)?;
    let per = base.cycles.div_ceil(base.skip) as u64;
    let pb = progress_bar(per * specs.len() as u64, "simulated cycles");
    let dir = ResultDir::create(out)?;
    let t0 = std::time::Instant::now();
    let results: Vec<Result<(CycleResult, f64)>> = pool.install(|| {
        specs
            .par_iter()
            .map(|(name, s)| {
                let t = std::time::Instant::now();
                let r = run_cycles(params, grid, s, &|_| {
                    pb.inc(1);
                    true
                })
                .map_err(|e| anyhow!("{name}: {e}"))?;
                pb.set_message(name.clone());
                Ok((r, t.elapsed().as_secs_f64()))
            })
            .collect()
    });
    pb.finish_and_clear();
    let wall = t0.elapsed().as_secs_f64();
    let results: Vec<(CycleResult, f64)> = results.into_iter().collect::<Result<_>>()?;
    dir.write("cycles.csv", cycles_csv(&results).as_bytes())?;
    let md = summary_md(&results, base, wall);
    dir.write("summary.md", md.as_bytes())?;
    fade_figure(&results, base, &dir.path("fig_capacity_fade"))?;
    dir.commit()?;
    say!("{}", md.trim_end());
    say!(
        "\nwrote {}/cycles.csv, summary.md, fig_capacity_fade.png/svg (wall {wall:.1} s)",
        out.display()
    );
    Ok(())
}

fn cycles_csv(results: &[(CycleResult, f64)]) -> String {
    let mut s = String::from("protocol,cycle,simulated_cycle,capacity_ah,capacity_fade_pct,discharge_ah,capacity_loss_sei_ah,capacity_loss_plating_ah,dead_lithium_ah,charge_time_s,max_voltage_v,min_anode_potential_v,min_anode_potential_separator_v,max_core_temperature_k,charge_end\n");
    for (r, _) in results {
        let first = r.initial_capacity_ah;
        for c in &r.rows {
            s.push_str(&format!(
                "{},{},{},{:.6},{:.5},{:.6},{:e},{:e},{:e},{:.0},{:.5},{:.5},{:.5},{:.3},\"{}\"\n",
                r.protocol,
                c.cycle,
                c.simulated_cycle,
                c.capacity_ah,
                100.0 * (1.0 - c.capacity_ah / first),
                c.discharge_ah,
                c.capacity_loss_sei_ah,
                c.capacity_loss_plating_ah,
                c.dead_lithium_ah,
                c.charge_time_s,
                c.max_voltage_v,
                c.min_anode_potential_v,
                c.min_anode_potential_separator_v,
                c.max_core_temperature_k,
                c.charge_end.replace('"', "'"),
            ));
        }
    }
    s
}

fn summary_md(results: &[(CycleResult, f64)], base: &CycleSpec, wall: f64) -> String {
    let side = results.first().map_or(String::new(), |(r, _)| {
        format!(
            "; side reactions {} ({:?} potential)",
            r.side_reactions, r.side_potential
        )
    });
    let mut md = format!(
        "### Cycling at {} °C: {} cycles (every {}{} simulated), fast charge {:.0} → {:.0} % SOC, rest {:.0} min, {:.2}C discharge; capacity checked at {:.2}C{side}\n\n| protocol | cycles | capacity fresh mAh | capacity last mAh | fade % | SEI mAh | dead Li mAh | charge time first s | last s | max T_c °C | stopped | wall s |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
        base.ambient_c,
        base.cycles,
        if base.skip == 1 { String::new() } else { format!("{}", base.skip) },
        match base.skip {
            1 => "cycle",
            2 => "nd",
            3 => "rd",
            _ => "th",
        },
        base.soc_low * 100.0,
        base.soc_high * 100.0,
        base.rest_s / 60.0,
        base.discharge_c_rate,
        base.check_c_rate
    );
    for (r, t) in results {
        let (Some(a), Some(b)) = (r.rows.first(), r.rows.last()) else {
            let _ = r.initial_capacity_ah;
            md.push_str(&format!(
                "| {} | 0 | | | | | | | | | {} | {t:.1} |\n",
                r.protocol,
                r.stopped.clone().unwrap_or_default()
            ));
            continue;
        };
        let tmax = r
            .rows
            .iter()
            .map(|c| c.max_core_temperature_k)
            .fold(f64::NEG_INFINITY, f64::max);
        md.push_str(&format!(
            "| {} | {} | {:.2} | {:.2} | {:.3} | {:.3} | {:.4} | {:.0} | {:.0} | {:.2} | {} | {t:.1} |\n",
            r.protocol,
            b.cycle,
            r.initial_capacity_ah * 1e3,
            b.capacity_ah * 1e3,
            100.0 * (1.0 - b.capacity_ah / r.initial_capacity_ah),
            b.capacity_loss_sei_ah * 1e3,
            b.dead_lithium_ah * 1e3,
            a.charge_time_s,
            b.charge_time_s,
            tmax - 273.15,
            r.stopped.clone().unwrap_or_default(),
        ));
    }
    md.push_str(&format!("\nFade is relative to the fresh cell's check (before cycle 1); a row covers its simulated cycle and the skipped ones after it. Losses are cumulative lithium lost since the start of cycling. Wall time {wall:.1} s.\n"));
    md
}

fn fade_figure(results: &[(CycleResult, f64)], base: &CycleSpec, stem: &Path) -> Result<()> {
    let mut panels: Vec<Panel> = [
        "capacity [mAh]",
        "lithium lost to SEI [mAh]",
        "dead lithium [mAh]",
        "fast-charge time [s]",
    ]
    .into_iter()
    .map(Panel::new)
    .collect();
    for (r, _) in results {
        let (color, dashed) = protocol_style(&r.protocol, "");
        // from cycle 0: the fresh cell's check and no losses (the charge time has no cycle 0)
        let pts = |at0: Option<f64>, f: &dyn Fn(&fastcharge::cycling::CycleRow) -> f64| {
            let start = at0.map(|v| (0.0, v));
            start
                .into_iter()
                .chain(r.rows.iter().map(|x| (x.cycle as f64, f(x))))
                .collect::<Vec<(f64, f64)>>()
        };
        for (p, points) in panels.iter_mut().zip([
            pts(Some(r.initial_capacity_ah * 1e3), &|x| x.capacity_ah * 1e3),
            pts(Some(0.0), &|x| x.capacity_loss_sei_ah * 1e3),
            pts(Some(0.0), &|x| x.dead_lithium_ah * 1e3),
            pts(None, &|x| x.charge_time_s),
        ]) {
            p.series.push(Series {
                label: r.protocol.clone(),
                points,
                color,
                dashed,
            });
        }
    }
    figure(
        stem,
        &format!(
            "Capacity fade at {} °C: SEI and plating carried over cycles ({:.0} → {:.0} % fast charge, {:.2}C discharge)",
            base.ambient_c,
            base.soc_low * 100.0,
            base.soc_high * 100.0,
            base.discharge_c_rate
        ),
        "cycle",
        &panels,
        true,
    )
}
