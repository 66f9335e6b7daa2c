//! Result files. A result directory holds one run's complete set or nothing new: every file is
//! written into a temporary directory beside it, which is renamed into place when all are
//! written ([`ResultDir`]); single files go through a temporary file and a rename
//! ([`write_atomic`]). Temporaries are removed on every error path, nothing that is not a
//! regular file (or a result directory) is replaced, and every I/O error names its file.

use crate::plot::{figure, Panel, Series, COLORS};
use anyhow::{anyhow, bail, Context, Result};
use fastcharge::columns;
use fastcharge::model::grid::GridSpec;
use fastcharge::reference::{
    compare_tum, parse_case_name, validate_measured_with, CaseResult, TUM_CASES,
};
use fastcharge::sim::SimulationResult;
use fastcharge::Model;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The file that marks a directory as one fastcharge wrote (so it may be replaced).
const MARKER: &str = ".fastcharge-result";

/// A name beside `path` for a temporary of this process (hidden, unique per call).
fn temporary_beside(path: &Path, what: &str) -> PathBuf {
    static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let name = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    path.with_file_name(format!(".{name}.{what}-{}-{n}", std::process::id()))
}

fn parent_of(path: &Path) -> Option<&Path> {
    path.parent().filter(|d| !d.as_os_str().is_empty())
}

/// Writes `bytes` to a new file at `path` (the parent must exist); the error names the file.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(path)?;
        f.write_all(bytes)?;
        f.sync_all()
    };
    write().with_context(|| format!("writing {}", path.display()))
}

/// Writes `bytes` to `path` via a temporary file in the same directory and a rename. Refuses
/// to replace anything but a regular file (a directory, a symlink, a device); the temporary is
/// removed on every error.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Ok(m) = std::fs::symlink_metadata(path) {
        if !m.file_type().is_file() {
            bail!(
                "{}: exists and is not a regular file (a directory, symlink or device); refusing to replace it",
                path.display()
            );
        }
    }
    if let Some(d) = parent_of(path) {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let tmp = temporary_beside(path, "tmp-write");
    let r = write_file(&tmp, bytes).and_then(|_| {
        std::fs::rename(&tmp, path)
            .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
    });
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r
}

/// A result directory being written: files go into a temporary directory beside `out`, which
/// [`commit`](Self::commit) renames into place (replacing an earlier result directory as a
/// whole). Dropped without a commit, the temporary directory is removed. The directory's
/// marker file lists every file of the result, so that a later run replaces it only while it
/// holds nothing else (a user's notes in it are never deleted).
pub struct ResultDir {
    out: PathBuf,
    tmp: PathBuf,
    committed: bool,
}

impl ResultDir {
    /// Starts a result directory at `out`. Refuses an `out` that exists and is not a directory
    /// fastcharge wrote (a file, a symlink, a directory with other content). Temporaries that
    /// runs killed before they finished left beside `out` are removed.
    pub fn create(out: &Path) -> Result<Self> {
        check_replaceable(out)?;
        if let Some(d) = parent_of(out) {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        remove_stale_temporaries(out);
        let tmp = temporary_beside(out, "partial");
        std::fs::create_dir(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        Ok(Self {
            out: out.to_path_buf(),
            tmp,
            committed: false,
        })
    }

    /// Where a file of the result is written now (inside the temporary directory).
    pub fn path(&self, name: &str) -> PathBuf {
        self.tmp.join(name)
    }

    /// Writes one file of the result (sub-directories are made as needed).
    pub fn write(&self, name: &str, bytes: &[u8]) -> Result<()> {
        let p = self.path(name);
        if let Some(d) = p.parent() {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        write_file(&p, bytes)
    }

    /// Renames the complete result into place; an earlier result directory is replaced.
    pub fn commit(mut self) -> Result<()> {
        // the list: every file now in the temporary directory (figures add .png and .svg)
        let mut files = vec![];
        list_files(&self.tmp, Path::new(""), &mut files)
            .with_context(|| format!("reading {}", self.tmp.display()))?;
        files.sort();
        let mut marker = String::from(MARKER_HEADER);
        for f in &files {
            marker.push_str(f);
            marker.push('\n');
        }
        write_file(&self.tmp.join(MARKER), marker.as_bytes())?;
        check_replaceable(&self.out)?;
        let old = temporary_beside(&self.out, "old");
        let had_old = self.out.exists();
        if had_old {
            std::fs::rename(&self.out, &old).with_context(|| {
                format!("moving the earlier result {} aside", self.out.display())
            })?;
        }
        if let Err(e) = std::fs::rename(&self.tmp, &self.out) {
            if had_old {
                let _ = std::fs::rename(&old, &self.out);
            }
            return Err(e).with_context(|| {
                format!("renaming {} to {}", self.tmp.display(), self.out.display())
            });
        }
        self.committed = true;
        if had_old {
            std::fs::remove_dir_all(&old)
                .with_context(|| format!("removing the earlier result {}", old.display()))?;
        }
        Ok(())
    }
}

impl Drop for ResultDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
    }
}

const MARKER_HEADER: &str =
    "# written by fastcharge: the files of this result (the next run replaces them as a whole)\n";

/// Relative paths of the regular files under `dir` (directories are walked; anything that is
/// neither a file nor a directory is listed too, so that it is never taken for ours).
fn list_files(dir: &Path, rel: &Path, out: &mut Vec<String>) -> std::io::Result<()> {
    for e in std::fs::read_dir(dir.join(rel))? {
        let e = e?;
        let r = rel.join(e.file_name());
        if e.file_type()?.is_dir() {
            list_files(dir, &r, out)?;
        } else {
            out.push(r.to_string_lossy().into_owned());
        }
    }
    Ok(())
}

/// Removes `.NAME.partial-PID-*` and `.NAME.old-PID-*` beside `out` whose process is gone
/// (a run killed before it finished); those of live processes (a concurrent run) are kept.
fn remove_stale_temporaries(out: &Path) {
    let (Some(dir), Some(name)) = (
        parent_of(out).or(Some(Path::new("."))),
        out.file_name().map(|n| n.to_string_lossy().into_owned()),
    ) else {
        return;
    };
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.filter_map(|e| e.ok()) {
        let f = e.file_name().to_string_lossy().into_owned();
        let rest = ["partial-", "old-"]
            .iter()
            .find_map(|k| f.strip_prefix(&format!(".{name}.{k}")));
        let Some(pid) = rest.and_then(|r| r.split('-').next()?.parse::<u32>().ok()) else {
            continue;
        };
        let alive = Path::new("/proc").join(pid.to_string()).exists();
        if Path::new("/proc/self").exists() && !alive {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// Whether `out` may be replaced by a result directory: absent, an empty directory, or a
/// directory holding exactly the files its marker lists (or, from versions before the marker,
/// a summary of fastcharge's and nothing but its files).
fn check_replaceable(out: &Path) -> Result<()> {
    let Ok(m) = std::fs::symlink_metadata(out) else {
        return Ok(());
    };
    if !m.file_type().is_dir() {
        bail!(
            "--out {}: exists and is not a directory (a file, symlink or device); refusing to replace it",
            out.display()
        );
    }
    let mut names = vec![];
    list_files(out, Path::new(""), &mut names)
        .with_context(|| format!("reading {}", out.display()))?;
    if names.is_empty() {
        return Ok(());
    }
    let marker = std::fs::read_to_string(out.join(MARKER)).unwrap_or_default();
    // the list of this version's marker (an earlier marker held one line of prose)
    let listed: std::collections::HashSet<&str> = marker
        .strip_prefix(MARKER_HEADER)
        .unwrap_or("")
        .lines()
        .filter(|l| !l.is_empty())
        .collect();
    let foreign: Vec<&String> = match listed.is_empty() {
        false => names
            .iter()
            .filter(|n| n.as_str() != MARKER && !listed.contains(n.as_str()))
            .collect(),
        true => {
            // a result of a version whose marker listed no files, or that had none: only
            // its own kinds of file
            let ours = |n: &String| {
                let top = n.split('/').next().unwrap_or("");
                top == MARKER
                    || top == "runs"
                    || [
                        "summary.",
                        "timeseries.",
                        "validation.",
                        "plot.",
                        "fig",
                        "overlay_",
                    ]
                    .iter()
                    .any(|p| top.starts_with(p))
            };
            let has_summary = names
                .iter()
                .any(|n| n.starts_with("summary.") || n.starts_with("validation."));
            if has_summary {
                names.iter().filter(|n| !ours(n)).collect()
            } else {
                names.iter().collect()
            }
        }
    };
    match foreign.first() {
        None => Ok(()),
        Some(f) => bail!(
            "--out {}: holds {} that fastcharge did not write{}; move it or choose another directory (a result directory is replaced as a whole)",
            out.display(),
            out.join(f).display(),
            if foreign.len() > 1 {
                format!(" (and {} more)", foreign.len() - 1)
            } else {
                String::new()
            }
        ),
    }
}

/// The time-series CSV (SI units, 1 row per record, the columns of [`columns::COLUMNS`]);
/// closed-loop runs add the controller's columns.
pub fn timeseries_csv(res: &SimulationResult, closed_loop: bool) -> Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let cols: Vec<_> = columns::of_run(closed_loop).collect();
    w.write_record(cols.iter().map(|c| c.name))?;
    for r in &res.records {
        w.write_record(cols.iter().map(|c| c.format(r)))?;
    }
    w.into_inner().map_err(|e| anyhow!("{e}"))
}

/// How a run's time series is written.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SeriesFormat {
    /// timeseries.csv with fastcharge's column names (SI units).
    Fastcharge,
    /// timeseries.csv with Battery Data Format labels ("Test Time / s", "Voltage / V", …).
    Bdf,
    /// timeseries.parquet with Battery Data Format labels.
    BdfParquet,
}

/// The BDF table as a Parquet file (one float64 column per label; uncompressed).
pub fn bdf_parquet(table: &[fastcharge::bdf::BdfColumn]) -> Result<Vec<u8>> {
    use arrow_array::{ArrayRef, Float64Array, RecordBatch};
    use arrow_schema::{DataType, Field, Schema};
    use std::sync::Arc;
    let fields: Vec<Field> = table
        .iter()
        .map(|c| Field::new(c.label.as_str(), DataType::Float64, false))
        .collect();
    let arrays: Vec<ArrayRef> = table
        .iter()
        .map(|c| Arc::new(Float64Array::from(c.values.clone())) as ArrayRef)
        .collect();
    let schema = Arc::new(Schema::new(fields));
    let batch = RecordBatch::try_new(schema.clone(), arrays).map_err(|e| anyhow!("{e}"))?;
    let mut buf = Vec::new();
    let mut w =
        parquet::arrow::ArrowWriter::try_new(&mut buf, schema, None).map_err(|e| anyhow!("{e}"))?;
    w.write(&batch).map_err(|e| anyhow!("{e}"))?;
    w.close().map_err(|e| anyhow!("{e}"))?;
    Ok(buf)
}

/// timeseries (in `format`), summary.json and plot.png (+ .svg) of one run, and `extra` files
/// (name, bytes), as one result directory (`steps`: each record's step, for BDF's step
/// counters).
pub fn write_simulation_as(
    dir: &Path,
    res: &SimulationResult,
    model: &Model,
    wall_s: f64,
    extra: &[(&str, &[u8])],
    format: SeriesFormat,
    steps: Option<&[usize]>,
) -> Result<()> {
    let out = ResultDir::create(dir)?;
    for (name, bytes) in extra {
        out.write(name, bytes)?;
    }
    match format {
        SeriesFormat::Fastcharge => out.write("timeseries.csv", &timeseries_csv(res, false)?)?,
        SeriesFormat::Bdf => out.write(
            "timeseries.csv",
            fastcharge::bdf::csv(&fastcharge::bdf::table(res, steps, false)).as_bytes(),
        )?,
        SeriesFormat::BdfParquet => out.write(
            "timeseries.parquet",
            &bdf_parquet(&fastcharge::bdf::table(res, steps, false))?,
        )?,
    }
    let s = res.summary();
    let json = serde_json::json!({
        "summary": s,
        "cell": model.params.name,
        "capacity_ah": model.capacity_ah(),
        "side_reactions": model.params.side_reactions.enabled.to_string(),
        "side_potential": model.params.side_reactions.potential,
        "grid": model.grid_spec,
        "thermal_mode": model.thermal_mode,
        "n_states": model.n_states(),
        "wall_time_s": wall_s,
        "units": "SI: s, A, V, K, W; soc fraction",
        "columns": columns::of_run(false)
            .map(|c| serde_json::json!({"name": c.name, "unit": c.unit, "doc": c.doc}))
            .collect::<Vec<_>>(),
    });
    out.write(
        "summary.json",
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    let title = format!("{} — {}", model.params.name, s.end_reason_text);
    figure(
        &out.path("plot"),
        &title,
        "time [s]",
        &simulation_panels(res, model),
        true,
    )?;
    out.commit()
}

fn simulation_panels(res: &SimulationResult, model: &Model) -> Vec<Panel> {
    let r = &res.records;
    let pts = |f: &dyn Fn(&fastcharge::sim::Record) -> f64| {
        r.iter().map(|x| (x.time_s, f(x))).collect::<Vec<_>>()
    };
    let line = |label: &str, points, k: usize| Series {
        label: label.into(),
        points,
        color: COLORS[k],
        dashed: false,
    };
    let vmax = model.params.limits.max_voltage_v;
    // the plating margin the paper's controllers keep (control::Limits), in mV
    let phi_min_mv = fastcharge::control::Limits::default().min_anode_potential_v * 1e3;
    vec![
        Panel {
            y_label: "current [A]".into(),
            series: vec![line("", pts(&|x| x.current_a), 0)],
            limits: vec![],
        },
        Panel {
            y_label: "voltage [V]".into(),
            series: vec![line("", pts(&|x| x.outputs.voltage_v), 1)],
            limits: vec![(vmax, format!("{vmax} V"))],
        },
        Panel {
            y_label: "anode potential [mV]".into(),
            series: vec![line("", pts(&|x| x.outputs.anode_potential_v * 1e3), 2)],
            limits: vec![
                (phi_min_mv, format!("{phi_min_mv:.0} mV")),
                (0.0, "0 V (plating)".into()),
            ],
        },
        Panel {
            y_label: "temperature [°C]".into(),
            series: vec![
                line("core", pts(&|x| x.outputs.core_temperature_k - 273.15), 1),
                line(
                    "surface",
                    pts(&|x| x.outputs.surface_temperature_k - 273.15),
                    0,
                ),
            ],
            limits: vec![],
        },
    ]
}

/// `fastcharge validate`.
/// `fastcharge validate`: `reference` is the `--reference` flag (it wins over
/// `$FASTCHARGE_REFERENCE`, which wins over `../shared/reference`).
pub fn run_validate(
    reference: Option<&Path>,
    grid: &GridSpec,
    out: &Path,
    cell: &fastcharge::CellParameters,
    chamber_r_out: Option<f64>,
) -> Result<()> {
    let reference =
        fastcharge::reference::resolve_reference_dir(reference, Path::new("../shared/reference"));
    let mdir = reference.join("vtc5a-measured");
    if !mdir.is_dir() {
        bail!(
            "--reference: {} has no vtc5a-measured/ directory",
            reference.display()
        );
    }
    let mut files: Vec<_> = std::fs::read_dir(&mdir)
        .with_context(|| format!("reading {}", mdir.display()))?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .and_then(parse_case_name)
                .is_some()
        })
        .collect();
    files.sort_by_key(|p| {
        let (c, t) =
            parse_case_name(p.file_name().and_then(|n| n.to_str()).unwrap_or("")).unwrap_or((0, 0));
        (t, c)
    });
    if files.is_empty() {
        bail!(
            "--reference: {} holds no measured charges (files named like US18650VTC5A_3C_25deg.csv)",
            mdir.display()
        );
    }
    let out_dir = ResultDir::create(out)?;
    let pb = progress_bar(2 * files.len() as u64, "cases");
    let t0 = std::time::Instant::now();
    let results: Vec<Result<(CaseResult, CaseResult)>> = files
        .par_iter()
        .map(|f| {
            let a = validate_measured_with(f, GridSpec::tum(), cell).map_err(|e| anyhow!(e));
            pb.inc(1);
            let b = validate_measured_with(f, *grid, cell).map_err(|e| anyhow!(e));
            pb.inc(1);
            Ok((a?, b?))
        })
        .collect();
    pb.finish_and_clear();
    let results: Vec<(CaseResult, CaseResult)> = results.into_iter().collect::<Result<_>>()?;
    // the thermal half: the two-node model driven by the measured current and the chamber
    // temperature, its surface temperature against the measured one
    let charges: Vec<fastcharge::fit::data::MeasuredCharge> = files
        .iter()
        .map(|f| fastcharge::fit::data::MeasuredCharge::load(f))
        .collect::<std::result::Result<_, _>>()?;
    let r_out = chamber_r_out.unwrap_or(cell.thermal.r_out_max_k_per_w);
    let thermal = fastcharge::fit::case_errors(cell, &charges, r_out, *grid, 5.0);
    let tdir = reference.join("tum-model");
    let tum: Vec<_> = if tdir.join("summary.json").exists() {
        TUM_CASES
            .iter()
            .map(|c| compare_tum(&tdir, c, GridSpec::tum()).map_err(|e| anyhow!(e)))
            .collect::<Result<_>>()?
    } else {
        eprintln!(
            "NOTICE: {} has no summary.json: the comparison with the published TUM model is skipped",
            tdir.display()
        );
        vec![]
    };
    let tum_rmse = |case: &str| tum.iter().find(|t| t.case == case).map(|t| t.tum_rmse_v);
    // CSV
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "case",
        "c_rate",
        "ambient_C",
        "capacity_Ah",
        "rmse_tum_scheme_mV",
        "rmse_default_grid_mV",
        "max_error_default_grid_mV",
        "end_time_error_default_grid_s",
        "tum_published_rmse_mV",
        "target_mV",
        "within_target",
        "two_node_surface_temperature_rmse_K",
        "two_node_rise_measured_K",
        "two_node_rise_model_K",
        "two_node_voltage_rmse_mV",
        "tum_scheme_stopped_at_s",
        "default_grid_stopped_at_s",
        "tum_scheme_stop_reason",
        "default_grid_stop_reason",
        "two_node_stop_reason",
    ])?;
    let mut md = format!(
        "# Validation against the {} measured CC charges of the VTC5A\n\nMeasured",
        results.len()
    );
    md.push_str(" current and surface temperature as inputs, capacity from each file's header, start at 0 % SOC. Voltage errors over t ≥ 5 s. `TUM scheme` = the published finite differences (Nr 20, Nx 10/5/10); `default grid` = ");
    md.push_str(&format!("{grid:?}.\nTarget: the TUM model's RMSE + 3 mV on its nine cases; else ≤ 30 mV at 1C–4C and 10–50 °C, ≤ 60 mV elsewhere.\n\n| case | C-rate | T [°C] | RMSE TUM scheme [mV] | RMSE default grid [mV] | max error [mV] | end-time error [s] | TUM published RMSE [mV] | target [mV] | within |\n|---|---|---|---|---|---|---|---|---|---|\n"));
    let mut within = 0;
    for ((a, b), th) in results.iter().zip(&thermal) {
        debug_assert_eq!(a.case, th.case);
        let pub_rmse = tum_rmse(&a.case);
        let target = match pub_rmse {
            Some(r) => r * 1e3 + 3.0,
            None if (1..=4).contains(&a.c_rate) && (10..=50).contains(&a.ambient_c) => 30.0,
            None => 60.0,
        };
        // a run that stopped before its end has errors over part of the charge only
        let ok = b.rmse_v * 1e3 <= target && b.stopped_at_s.is_none();
        within += ok as usize;
        let pr = pub_rmse
            .map(|r| format!("{:.2}", r * 1e3))
            .unwrap_or_default();
        w.write_record(&[
            a.case.clone(),
            a.c_rate.to_string(),
            a.ambient_c.to_string(),
            format!("{:.4}", a.capacity_ah),
            ran(a, format!("{:.2}", a.rmse_v * 1e3)),
            ran(b, format!("{:.2}", b.rmse_v * 1e3)),
            ran(b, format!("{:.1}", b.max_error_v * 1e3)),
            end_time(b),
            pr.clone(),
            format!("{target:.1}"),
            ok.to_string(),
            // a run that compared no row has no error to give (empty, not 0)
            compared(th, format!("{:.3}", th.surface_temperature_rmse_k)),
            format!("{:.2}", th.measured_rise_k),
            compared(th, format!("{:.2}", th.simulated_rise_k)),
            compared(th, format!("{:.2}", th.voltage_rmse_mv)),
            a.stopped_at_s
                .map(|t| format!("{t:.1}"))
                .unwrap_or_default(),
            b.stopped_at_s
                .map(|t| format!("{t:.1}"))
                .unwrap_or_default(),
            a.stop_reason.clone().unwrap_or_default(),
            b.stop_reason.clone().unwrap_or_default(),
            th.failed.clone().unwrap_or_default(),
        ])?;
        md.push_str(&format!(
            "| {} | {}C | {} | {} | {} | {} | {} | {} | {:.1} | {} |\n",
            a.case,
            a.c_rate,
            a.ambient_c,
            rmse_md(a),
            rmse_md(b),
            ran(b, format!("{:.1}", b.max_error_v * 1e3)),
            if b.stopped_at_s.is_some() {
                "unknown".to_string()
            } else {
                format!("{:+.0}", b.end_time_error_s)
            },
            pr,
            target,
            if ok { "yes" } else { "**no**" }
        ));
    }
    md.push_str(&format!(
        "\n{within} of {} cases within target.\n",
        results.len()
    ));
    if results
        .iter()
        .any(|(a, b)| a.stopped_at_s.is_some() || b.stopped_at_s.is_some())
    {
        md.push_str("\n*stopped at t*: the model left its range before it reached 4.2 V; the RMSE is over what ran (— when nothing ran past 5 s). A case whose default-grid run stopped does not count as within target; the TUM scheme's column is for comparison only. Why each stopped:\n\n");
        for (a, b) in &results {
            for (scheme, c) in [("TUM scheme", a), ("default grid", b)] {
                if let (Some(t), Some(why)) = (c.stopped_at_s, &c.stop_reason) {
                    md.push_str(&format!("- {} ({scheme}) at {t:.1} s: {why}\n", c.case));
                }
            }
        }
    }
    md.push_str(&thermal_md(&thermal, r_out));
    if !tum.is_empty() {
        md.push_str("\n## Same equations as the published model (TUM scheme vs the TUM model's own output)\n\n| case | max abs ΔU [mV] | max abs Δφ⁻ [mV] |\n|---|---|---|\n");
        for t in &tum {
            md.push_str(&format!(
                "| {} | {:.3} | {:.3} |\n",
                t.case,
                t.max_voltage_diff_v * 1e3,
                t.max_anode_potential_diff_v * 1e3
            ));
        }
    }
    out_dir.write(
        "validation.csv",
        &w.into_inner().map_err(|e| anyhow!("{e}"))?,
    )?;
    out_dir.write("validation.md", md.as_bytes())?;
    // one overlay figure per temperature: measured (dashed) and model voltage per C-rate
    let mut temps: Vec<i32> = results.iter().map(|r| r.1.ambient_c).collect();
    temps.dedup();
    for t in temps {
        let mut series = vec![];
        for (k, (_, b)) in results.iter().filter(|r| r.1.ambient_c == t).enumerate() {
            series.push(Series {
                label: format!("{}C measured", b.c_rate),
                // the whole measurement, where the model's run may have ended before it
                points: b.measured.clone(),
                color: COLORS[k % 8],
                dashed: true,
            });
            series.push(Series {
                label: format!("{}C model", b.c_rate),
                points: b.trace.iter().map(|p| (p.0, p.2)).collect(),
                color: COLORS[k % 8],
                dashed: false,
            });
        }
        let name = if t < 0 {
            format!("overlay_m{}C", -t)
        } else {
            format!("overlay_{t}C")
        };
        figure(
            &out_dir.path(&name),
            &format!("VTC5A CC charges at {t} °C: measured (dashed) vs model"),
            "time [s]",
            &[Panel {
                y_label: "voltage [V]".into(),
                series,
                limits: vec![],
            }],
            false,
        )?;
    }
    surface_figures(&out_dir, cell, &charges, r_out, *grid)?;
    out_dir.commit()?;
    say!("{within}/{} cases within target; wall {:.1} s; wrote {}/validation.md, validation.csv, overlay_*.png, surface_temperature_*.png", results.len(), t0.elapsed().as_secs_f64(), out.display());
    Ok(())
}

/// The thermal section of validation.md.
/// A case's voltage RMSE in mV for validation.md, with where it stopped if it did.
fn rmse_md(c: &CaseResult) -> String {
    let rmse = ran(c, format!("{:.2}", c.rmse_v * 1e3));
    match c.stopped_at_s {
        Some(t) if rmse.is_empty() => format!("— (*stopped at {t:.0} s*)"),
        Some(t) => format!("{rmse} (*stopped at {t:.0} s*)"),
        None => rmse,
    }
}

/// `value` where the run compared some row (the errors are over t ≥ 5 s), else empty.
fn ran(c: &CaseResult, value: String) -> String {
    if c.stopped_at_s.is_none_or(|t| t >= 5.0) {
        value
    } else {
        String::new()
    }
}

/// A case's end-time error for validation.csv: empty where the model stopped before 4.2 V.
fn end_time(c: &CaseResult) -> String {
    match c.stopped_at_s {
        Some(_) => String::new(),
        None => format!("{:.0}", c.end_time_error_s),
    }
}

/// `value` where the two-node run compared some row, else empty.
fn compared(c: &fastcharge::fit::CaseFit, value: String) -> String {
    if c.compared_rows > 0 {
        value
    } else {
        String::new()
    }
}

fn thermal_md(thermal: &[fastcharge::fit::CaseFit], r_out: f64) -> String {
    // over the runs that reached their end (a stopped run's errors cover part of it only)
    let ran: Vec<f64> = thermal
        .iter()
        .filter(|c| c.failed.is_none())
        .map(|c| c.surface_temperature_rmse_k)
        .collect();
    let stats = if ran.is_empty() {
        "no run reached its end".to_string()
    } else {
        format!(
            "mean {:.2} K, worst {:.2} K over the {} of {} runs that reached their end",
            ran.iter().sum::<f64>() / ran.len() as f64,
            ran.iter().cloned().fold(0.0, f64::max),
            ran.len(),
            thermal.len()
        )
    };
    let mut s = format!(
        "\n## Thermal: the two-node model against the measured surface temperature\n\nThe two-node model driven by the measured current only, the chamber at the first measured surface temperature and R_out = {r_out:.2} K/W (`--chamber-r-out`); nothing measured enters it but the current. Surface-temperature RMSE: {stats}. Only the surface is measured: the core temperature, R_in and the core/surface split of the heat capacity show in it only through the surface's lag and, weakly, through the voltage (`fastcharge fit` reports what the data fix).\n\n| case | T_s RMSE [K] | rise measured [K] | rise model [K] | U RMSE (two-node) [mV] | stopped |\n|---|---|---|---|---|---|\n"
    );
    for c in thermal {
        s.push_str(&format!(
            "| {} | {} | {:.1} | {} | {} |{} |\n",
            c.case,
            compared(c, format!("{:.2}", c.surface_temperature_rmse_k)),
            c.measured_rise_k,
            compared(c, format!("{:.1}", c.simulated_rise_k)),
            compared(c, format!("{:.1}", c.voltage_rmse_mv)),
            c.failed
                .as_deref()
                .map(|f| format!(" {f}"))
                .unwrap_or_default()
        ));
    }
    s
}

/// One figure per chamber temperature: measured (dashed) and two-node surface temperature.
fn surface_figures(
    dir: &ResultDir,
    cell: &fastcharge::CellParameters,
    charges: &[fastcharge::fit::data::MeasuredCharge],
    r_out: f64,
    grid: GridSpec,
) -> Result<()> {
    use fastcharge::fit::simulate::{charge_model, simulate_partial};
    let mut temps: Vec<i32> = charges
        .iter()
        .filter_map(|c| parse_case_name(&c.name).map(|x| x.1))
        .collect();
    temps.sort();
    temps.dedup();
    for t in temps {
        let mut series = vec![];
        let at_t = charges
            .iter()
            .filter(|c| parse_case_name(&c.name).is_some_and(|x| x.1 == t));
        for (k, c) in at_t.enumerate() {
            let c_rate = parse_case_name(&c.name).map_or(0, |x| x.0);
            let pts = |v: &[f64]| -> Vec<(f64, f64)> {
                c.profile
                    .time_s
                    .iter()
                    .zip(v)
                    .map(|(a, b)| (*a, b - 273.15))
                    .collect()
            };
            series.push(Series {
                label: format!("{c_rate}C measured"),
                points: pts(&c.surface_temperature_k),
                color: COLORS[k % 8],
                dashed: true,
            });
            // a run the model cannot follow to its end is drawn as far as it got, and says so
            if let Ok(m) = charge_model(cell, c, grid) {
                let (sim, stopped) = simulate_partial(m, c, r_out, None);
                let label = match (stopped, sim.surface_temperature_k.last()) {
                    (None, _) => format!("{c_rate}C model"),
                    (Some(_), Some(_)) => format!(
                        "{c_rate}C model (stopped at {:.0} s)",
                        c.profile.time_s[sim.surface_temperature_k.len() - 1]
                    ),
                    (Some(_), None) => format!("{c_rate}C model (did not start)"),
                };
                series.push(Series {
                    label,
                    points: pts(&sim.surface_temperature_k),
                    color: COLORS[k % 8],
                    dashed: false,
                });
            }
        }
        let name = if t < 0 {
            format!("surface_temperature_m{}C", -t)
        } else {
            format!("surface_temperature_{t}C")
        };
        figure(
            &dir.path(&name),
            &format!("VTC5A CC charges at {t} °C: measured surface temperature (dashed) vs the two-node model"),
            "time [s]",
            &[Panel {
                y_label: "surface temperature [°C]".into(),
                series,
                limits: vec![],
            }],
            false,
        )?;
    }
    Ok(())
}

/// A progress bar over `len` items called `what` (runs, cases, simulated cycles).
pub fn progress_bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template(&format!(
            "{{bar:40}} {{pos}}/{{len}} {what} {{elapsed}} {{msg}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb
}

/// The worker pool of `--jobs` (None: one thread per core).
pub fn job_pool(jobs: Option<usize>) -> Result<rayon::ThreadPool> {
    Ok(rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.unwrap_or(0))
        .build()?)
}
