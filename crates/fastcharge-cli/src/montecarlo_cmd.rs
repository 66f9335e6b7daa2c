//! `fastcharge montecarlo`: closed loops on drawn plants through noisy sensors and an
//! estimator (issue 10), in parallel with a progress bar; samples.csv, summary.csv/md,
//! timing.md, spec.json and the figures. `--shard i/n` runs every n-th sample; `--merge`
//! joins shard directories into the summary the whole sweep would have written.

use crate::output::{job_pool, progress_bar, ResultDir};
use crate::plot::{figure, scatter, Panel, Series, COLORS};
use anyhow::{anyhow, bail, Context, Result};
use fastcharge::montecarlo::{
    check_coverage, nominal_mpc_time_s, parse_samples_csv, run_sample, samples_csv, summarise,
    summary_csv, summary_md, MonteCarloSpec, SampleResult, Shard,
};
use fastcharge::run::StepTimes;
use fastcharge::CellParameters;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What `spec.json` holds: the sweep, the shard and the cell it ran on.
#[derive(Serialize, Deserialize)]
struct SpecFile {
    spec: MonteCarloSpec,
    shard: Shard,
    cell: String,
}

/// Runs shard `shard` of `spec` on the cell `params` (named `cell`) into `out`.
pub fn run(
    spec: &MonteCarloSpec,
    shard: Shard,
    params: &CellParameters,
    cell: &str,
    out: &Path,
    jobs: Option<usize>,
) -> Result<()> {
    spec.validate().map_err(|e| anyhow!("--{e}"))?;
    let pool = job_pool(jobs)?;
    let indices: Vec<usize> = shard.samples(spec.samples).collect();
    let pb = progress_bar(indices.len() as u64, "plants");
    let dir = ResultDir::create(out)?;
    let t0 = std::time::Instant::now();
    let nominal = nominal_mpc_time_s(spec, params).context("the nominal MPC charge")?;
    let rows: Vec<SampleResult> = pool
        .install(|| {
            indices
                .par_iter()
                .map(|&i| {
                    let r = run_sample(spec, params, spec.draw(i));
                    pb.inc(1);
                    r
                })
                .collect::<std::result::Result<Vec<_>, _>>()
        })?
        .into_iter()
        .flatten()
        .collect();
    pb.finish_and_clear();
    let wall = t0.elapsed().as_secs_f64();
    let file = SpecFile {
        spec: spec.clone(),
        shard,
        cell: cell.to_string(),
    };
    dir.write("spec.json", serde_json::to_string_pretty(&file)?.as_bytes())?;
    dir.write("samples.csv", samples_csv(spec, &rows).as_bytes())?;
    let md = write_summary(&dir, spec, nominal, &rows, shard)?;
    dir.write(
        "timing.md",
        timing_md(spec, &rows, wall, pool.current_num_threads()).as_bytes(),
    )?;
    dir.commit()?;
    say!("{}", md.trim_end());
    say!(
        "\nwrote {}/samples.csv, summary.csv, summary.md, timing.md, spec.json, fig_mc_*.png/svg ({} × {} candidates, wall {wall:.1} s)",
        out.display(),
        fastcharge::montecarlo::plants(indices.len()),
        spec.candidates.len()
    );
    Ok(())
}

/// The summary files and figures of `rows` (all samples, or one shard's); returns the Markdown.
fn write_summary(
    dir: &ResultDir,
    spec: &MonteCarloSpec,
    nominal: f64,
    rows: &[SampleResult],
    shard: Shard,
) -> Result<String> {
    let s = summarise(spec, nominal, rows);
    dir.write("summary.csv", summary_csv(&s).as_bytes())?;
    let mut md = summary_md(spec, &s);
    if shard != Shard::ALL {
        md += &format!(
            "\nShard {}/{}: these rows only ({} of {} samples); `fastcharge montecarlo --merge` joins the shards.\n",
            shard.index,
            shard.count,
            rows.len() / spec.candidates.len().max(1),
            spec.samples
        );
    }
    dir.write("summary.md", md.as_bytes())?;
    figures(dir, spec, rows)?;
    Ok(md)
}

/// Merges shard directories (their spec.json must agree but for the shard) into `out`.
pub fn merge(dirs: &[PathBuf], params: &CellParameters, cell: &str, out: &Path) -> Result<()> {
    let mut spec: Option<MonteCarloSpec> = None;
    let mut rows = vec![];
    for d in dirs {
        let path = d.join("spec.json");
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {} (a montecarlo shard?)", path.display()))?;
        let f: SpecFile = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a montecarlo spec.json", path.display()))?;
        if f.cell != cell {
            bail!(
                "--merge: {} ran on cell {:?}, this merge on {:?} (pass the shards' --cell)",
                d.display(),
                f.cell,
                cell
            );
        }
        match &spec {
            None => spec = Some(f.spec),
            Some(s) if *s != f.spec => bail!(
                "--merge: {} ran another sweep than {} (every setting but --shard must agree)",
                d.display(),
                dirs[0].display()
            ),
            Some(_) => {}
        }
        let p = d.join("samples.csv");
        let text =
            std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
        rows.extend(parse_samples_csv(&text, &p.display().to_string())?);
    }
    let spec = spec.ok_or_else(|| anyhow!("--merge: no shard directories given"))?;
    check_coverage(&spec, &rows).map_err(|e| anyhow!("--merge: {e}"))?;
    rows.sort_by(|a, b| {
        (a.draw.index, candidate_rank(&spec, &a.candidate))
            .cmp(&(b.draw.index, candidate_rank(&spec, &b.candidate)))
    });
    let nominal = nominal_mpc_time_s(&spec, params).context("the nominal MPC charge")?;
    let dir = ResultDir::create(out)?;
    let file = SpecFile {
        spec: spec.clone(),
        shard: Shard::ALL,
        cell: cell.to_string(),
    };
    dir.write("spec.json", serde_json::to_string_pretty(&file)?.as_bytes())?;
    dir.write("samples.csv", samples_csv(&spec, &rows).as_bytes())?;
    let md = write_summary(&dir, &spec, nominal, &rows, Shard::ALL)?;
    dir.commit()?;
    say!("{}", md.trim_end());
    say!(
        "\nmerged {} shards into {}/samples.csv, summary.csv, summary.md, fig_mc_*.png/svg",
        dirs.len(),
        out.display()
    );
    Ok(())
}

fn candidate_rank(spec: &MonteCarloSpec, c: &str) -> usize {
    spec.candidates
        .iter()
        .position(|x| x == c)
        .unwrap_or(usize::MAX)
}

/// Compute per control step (wall time: varies run to run, so apart from the summary).
fn timing_md(spec: &MonteCarloSpec, rows: &[SampleResult], wall: f64, threads: usize) -> String {
    let mut s = format!(
        "# Compute per control step\n\nWall {wall:.1} s on {threads} threads for {} closed loops. Per step: median over the samples of each run's median, and the largest step of any run, ms. A step is the estimator's update and the controller's call after it; its CPU time is the thread's own (without what the OS ran in between: the other worker, other processes), its wall time all of it.\n\n| candidate | controller median | controller max | estimator median | estimator max | controller + estimator median | step max, wall | step max, CPU | runs with a step > 10 ms, wall / CPU |\n|---|---|---|---|---|---|---|---|---|\n",
        rows.len()
    );
    for c in &spec.candidates {
        let mine: Vec<&SampleResult> = rows
            .iter()
            .filter(|r| &r.candidate == c && r.failure.is_empty())
            .collect();
        let med = |f: fn(&SampleResult) -> f64| {
            StepTimes::of(&mine.iter().map(|r| f(r)).collect::<Vec<_>>()).median
        };
        let max = |f: fn(&SampleResult) -> f64| mine.iter().map(|r| f(r)).fold(0.0, f64::max);
        let over = |f: fn(&SampleResult) -> f64| mine.iter().filter(|r| f(r) > 10.0).count();
        s += &format!(
            "| {c} | {:.3} | {:.2} | {:.4} | {:.3} | {:.3} | {:.2} | {:.2} | {} / {} of {} |\n",
            med(|r| r.controller_ms_median),
            max(|r| r.controller_ms_max),
            med(|r| r.estimator_ms_median),
            max(|r| r.estimator_ms_max),
            med(|r| r.controller_ms_median + r.estimator_ms_median),
            max(|r| r.step_ms_max),
            max(|r| r.step_cpu_ms_max),
            over(|r| r.step_ms_max),
            over(|r| r.step_cpu_ms_max),
            mine.len(),
        );
    }
    s
}

/// Histograms of the worst φ⁻ and the worst T_c per candidate, and scatters of them against
/// the drawn factors that move them most (D_s, R_in).
fn figures(dir: &ResultDir, spec: &MonteCarloSpec, rows: &[SampleResult]) -> Result<()> {
    let j = &spec.judge;
    let ok: Vec<&SampleResult> = rows.iter().filter(|r| r.failure.is_empty()).collect();
    let colour = |k: usize| COLORS[[1, 3, 0, 2, 4, 5, 6, 7][k % 8]];
    let hist = |f: fn(&SampleResult) -> f64, limit: f64, unit: &str| -> Panel {
        let vals = ok.iter().map(|r| f(r));
        let (lo, hi) = vals.fold((limit, limit), |(a, b), v| (a.min(v), b.max(v)));
        let bins = 40;
        let w = ((hi - lo) / bins as f64).max(1e-9);
        let mut p = Panel::new("plants");
        let mut top: f64 = 1.0;
        for (k, c) in spec.candidates.iter().enumerate() {
            let mut n = vec![0usize; bins];
            for r in ok.iter().filter(|r| &r.candidate == c) {
                n[(((f(r) - lo) / w) as usize).min(bins - 1)] += 1;
            }
            top = top.max(*n.iter().max().unwrap_or(&0) as f64);
            // a step outline per candidate, one empty bin either side: the extreme bars
            // stand clear of the frame
            let mut pts = vec![(lo - w, 0.0), (lo, 0.0)];
            for (b, &m) in n.iter().enumerate() {
                let x = lo + b as f64 * w;
                pts.extend([(x, m as f64), (x + w, m as f64)]);
            }
            pts.extend([(hi, 0.0), (hi + w, 0.0)]);
            p.series.push(Series {
                label: c.clone(),
                points: pts,
                color: colour(k),
                dashed: false,
            });
        }
        p.series.push(Series {
            label: format!("judged limit {limit} {unit}"),
            // above the tallest bar by a third: room for the legend over the bars
            points: vec![(limit, 0.0), (limit, 1.35 * top)],
            color: RGBColor(90, 90, 90),
            dashed: true,
        });
        p
    };
    use plotters::style::RGBColor;
    let phi = hist(
        |r| r.min_anode_potential_v * 1e3,
        j.min_anode_potential_v * 1e3,
        "mV",
    );
    figure(
        &dir.path("fig_mc_anode_potential"),
        &format!(
            "Worst anode potential per charge, {} drawn (φ⁻ vs Li/Li⁺)",
            fastcharge::montecarlo::plants(spec.samples)
        ),
        "minimum φ⁻ over the charge, mV",
        &[phi],
        true,
    )?;
    let tc = hist(
        |r| r.max_core_temperature_k - 273.15,
        j.max_core_temperature_k - 273.15,
        "°C",
    );
    figure(
        &dir.path("fig_mc_core_temperature"),
        &format!(
            "Hottest core per charge, {} drawn",
            fastcharge::montecarlo::plants(spec.samples)
        ),
        "maximum core temperature over the charge, °C",
        &[tc],
        true,
    )?;
    let cloud = |x: fn(&SampleResult) -> f64,
                 y: fn(&SampleResult) -> f64,
                 y_label: &str,
                 limit: (f64, String)| {
        let mut p = Panel::new(y_label);
        for (k, c) in spec.candidates.iter().enumerate() {
            p.series.push(Series {
                label: c.clone(),
                points: ok
                    .iter()
                    .filter(|r| &r.candidate == c)
                    .map(|r| (x(r), y(r)))
                    .collect(),
                color: colour(k),
                dashed: false,
            });
        }
        p.limits.push(limit);
        p
    };
    // φ⁻ against the film: of the drawn factors its strongest driver (correlation with the
    // worst φ⁻ −0.78 at 20 °C and −0.71 at 0 °C over 1000 plants, against +0.07 and +0.27 for
    // D_s), as R_in is the core's
    scatter(
        &dir.path("fig_mc_scatter"),
        "Worst φ⁻ against the plant's R_f, hottest core against its R_in (factor on the model's)",
        &[
            (
                "R_f factor (plant / model)".into(),
                cloud(
                    |r| r.draw.mismatch.film_resistance,
                    |r| r.min_anode_potential_v * 1e3,
                    "minimum φ⁻, mV",
                    (j.min_anode_potential_v * 1e3, "judged limit".into()),
                ),
            ),
            (
                "R_in factor (plant / model)".into(),
                cloud(
                    |r| r.draw.mismatch.r_in,
                    |r| r.max_core_temperature_k - 273.15,
                    "maximum T_c, °C",
                    (j.max_core_temperature_k - 273.15, "judged limit".into()),
                ),
            ),
        ],
    )?;
    Ok(())
}
