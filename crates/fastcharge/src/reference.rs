//! Validation against reference data kept outside the project (`shared/reference`): the 48
//! measured CC charges of the VTC5A and the published TUM model's own output on nine of them.
//! Nothing here is copied into the project; the files are read where they lie.

use crate::integrate::Stepper;
use crate::model::{grid::GridSpec, ModelError, ThermalMode};
use crate::params::CellParameters;
use crate::profile::{run_profile, Profile, Sample};
use crate::Model;
use std::path::{Path, PathBuf};

/// The reference directory: `$FASTCHARGE_REFERENCE` if set, else `default`.
pub fn reference_dir(default: &Path) -> PathBuf {
    resolve_reference_dir(None, default)
}

/// The reference directory a user asked for: an explicit `flag` wins, then
/// `$FASTCHARGE_REFERENCE`, then `default`.
pub fn resolve_reference_dir(flag: Option<&Path>, default: &Path) -> PathBuf {
    match flag {
        Some(f) => f.to_path_buf(),
        None => std::env::var_os("FASTCHARGE_REFERENCE")
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
            .unwrap_or_else(|| default.to_path_buf()),
    }
}

/// C-rate and chamber temperature (°C) from a name like `US18650VTC5A_6C_m10deg`.
pub fn parse_case_name(name: &str) -> Option<(u32, i32)> {
    let stem = name.trim_end_matches(".csv");
    let mut parts = stem.split('_').skip(1);
    let c = parts.next()?.strip_suffix('C')?.parse().ok()?;
    let t = parts.next()?.strip_suffix("deg")?;
    let t: i32 = match t.strip_prefix('m') {
        Some(v) => -v.parse::<i32>().ok()?,
        None => t.parse().ok()?,
    };
    // chamber temperatures the model can run at, and C-rates a cell can take
    let ok_t = (crate::model::AMBIENT_MIN_C..=crate::model::AMBIENT_MAX_C).contains(&(t as f64));
    (ok_t && (1..=20).contains(&c)).then_some((c, t))
}

/// Result of one validation case.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CaseResult {
    pub case: String,
    pub c_rate: u32,
    pub ambient_c: i32,
    pub capacity_ah: f64,
    /// Voltage RMSE against the measurement over t ≥ 5 s, V.
    pub rmse_v: f64,
    /// Largest absolute voltage error over t ≥ 5 s, V.
    pub max_error_v: f64,
    /// Model end time (4.2 V reached) minus measured end time, s.
    pub end_time_error_s: f64,
    pub measured_end_s: f64,
    /// The model left its range (a particle's stoichiometry, the electrolyte, the voltage or
    /// temperature window) before it reached 4.2 V, at this time (s): the errors are over what
    /// ran and say nothing of the rest; the end-time error is unknown.
    pub stopped_at_s: Option<f64>,
    /// Why it stopped (the model's error), where it did.
    pub stop_reason: Option<String>,
    /// Time series for plots: (t, measured V, model V) where the model ran.
    #[serde(skip)]
    pub trace: Vec<(f64, f64, f64)>,
    /// The whole measured charge for plots: (t, V), s and V (the model's run may end first).
    #[serde(skip)]
    pub measured: Vec<(f64, f64)>,
}

/// A model for a case: the built-in cell with the case's capacity, measured-surface thermal
/// mode.
pub fn case_model(grid: GridSpec, capacity_ah: f64) -> Result<Model, String> {
    case_model_of(&CellParameters::vtc5a(), grid, capacity_ah)
}

/// [`case_model`] of another cell (a fitted one).
pub fn case_model_of(
    cell: &CellParameters,
    grid: GridSpec,
    capacity_ah: f64,
) -> Result<Model, String> {
    let mut p = cell.clone();
    p.capacity.capacity_ah = capacity_ah;
    Model::new(p, grid, ThermalMode::MeasuredSurface).map_err(|e| e.to_string())
}

/// Runs a measured profile with its measured current and surface temperature as inputs, from
/// 0 % SOC and the measured initial temperature, until the profile ends or U reaches 4.2 V
/// (then continues at the last current if the model has not reached 4.2 V, to find its end).
/// Errors name the file.
pub fn validate_measured(path: &Path, grid: GridSpec) -> Result<CaseResult, String> {
    validate_measured_with(path, grid, &CellParameters::vtc5a())
}

/// [`validate_measured`] with another cell (a fitted one).
pub fn validate_measured_with(
    path: &Path,
    grid: GridSpec,
    cell: &CellParameters,
) -> Result<CaseResult, String> {
    validate_measured_file(path, grid, cell).map_err(|e| format!("{}: {e}", path.display()))
}

fn validate_measured_file(
    path: &Path,
    grid: GridSpec,
    cell: &CellParameters,
) -> Result<CaseResult, String> {
    let name = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let (c_rate, ambient_c) = parse_case_name(&name).ok_or("not a case name (NC_TT.csv)")?;
    let text = crate::error::read_input_file(path).map_err(|e| e.to_string())?;
    let prof = Profile::parse(&text)?;
    let cap = prof
        .header_number("capacity_Ah_from_preceding_discharge")
        .ok_or("no capacity_Ah_from_preceding_discharge in the header")?;
    let meas_v = prof.voltage_v.clone().ok_or("no voltage_V column")?;
    let ts = prof
        .surface_temperature_k
        .clone()
        .ok_or("no T_surf_C column")?;
    let model = case_model_of(cell, grid, cap)?;
    let vmax = model.params.limits.max_voltage_v;
    let mut st = Stepper::new(model);
    let mut state = st.initial_state(0.0, ts[0]).map_err(|e| e.to_string())?;
    // the whole measured charge is compared (the model may pass 4.2 V before the cell does)
    // R_out and ambient do not enter the measured-surface mode (T_s is the input)
    // a run the model cannot follow to its end is a result (where and why it stopped), not a
    // failure of the whole validation
    let (samples, err) = run_profile(&mut st, &mut state, &prof, 14.0, ts[0], |_| false);
    let measured_end = *prof.time_s.last().unwrap_or(&0.0);
    let crossing = samples.iter().find(|s| s.outputs.voltage_v >= vmax);
    let stopped_at_s =
        (err.is_some() && crossing.is_none()).then(|| samples.last().map_or(0.0, |s| s.time_s));
    let stop_reason = stopped_at_s.and(err.as_ref().map(ModelError::to_string));
    let mut model_end = crossing.map(|s| s.time_s).unwrap_or(measured_end);
    if crossing.is_none() && err.is_none() {
        // hold the last current and surface temperature until 4.2 V (at most 20 min)
        let last_i = *prof.current_a.last().unwrap_or(&0.0);
        let u = crate::Inputs {
            current_a: last_i,
            r_out_k_per_w: 14.0,
            ambient_k: ts[0],
        };
        for k in 1..=1200 {
            match st.step(&state, &u, 1.0) {
                Ok((s, y)) => {
                    state = s;
                    if y.voltage_v >= vmax {
                        model_end = measured_end + k as f64;
                        break;
                    }
                }
                Err(_) => {
                    model_end = measured_end + k as f64;
                    break;
                }
            }
            model_end = measured_end + k as f64;
        }
    }
    let (rmse, maxe, trace) = errors(&samples, &prof.time_s, &meas_v, 5.0);
    Ok(CaseResult {
        case: name.trim_end_matches(".csv").to_string(),
        c_rate,
        ambient_c,
        capacity_ah: cap,
        rmse_v: rmse,
        max_error_v: maxe,
        end_time_error_s: model_end - measured_end,
        measured_end_s: measured_end,
        stopped_at_s,
        stop_reason,
        trace,
        measured: prof
            .time_s
            .iter()
            .copied()
            .zip(meas_v.iter().copied())
            .collect(),
    })
}

/// RMSE and max error of the model voltage against the measured voltage at the sample times.
fn errors(
    samples: &[Sample],
    time_s: &[f64],
    meas_v: &[f64],
    from_s: f64,
) -> (f64, f64, Vec<(f64, f64, f64)>) {
    let mut se = 0.0;
    let mut n = 0usize;
    let mut maxe: f64 = 0.0;
    let mut trace = Vec::with_capacity(samples.len());
    for (k, s) in samples.iter().enumerate() {
        let e = s.outputs.voltage_v - meas_v[k];
        debug_assert!((time_s[k] - s.time_s).abs() < 1e-9);
        trace.push((s.time_s, meas_v[k], s.outputs.voltage_v));
        if s.time_s >= from_s {
            se += e * e;
            n += 1;
            maxe = maxe.max(e.abs());
        }
    }
    ((se / n.max(1) as f64).sqrt(), maxe, trace)
}

/// Comparison with the TUM model's own output on one case.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TumComparison {
    pub case: String,
    /// Largest |U_fastcharge − U_TUM| and |φ_fastcharge − φ_TUM| over every second, V.
    pub max_voltage_diff_v: f64,
    pub max_anode_potential_diff_v: f64,
    /// Voltage RMSE against the measurement (t ≥ 5 s): ours and TUM's, V.
    pub rmse_v: f64,
    pub tum_rmse_v: f64,
}

/// Runs a TUM reference case (its own 1 Hz inputs: current with sample 0 at 0 A, measured
/// surface temperature) with `grid` and compares with its voltage and anode potential.
/// Errors name the file.
pub fn compare_tum(dir: &Path, case: &str, grid: GridSpec) -> Result<TumComparison, String> {
    let sp = dir.join("summary.json");
    let in_file = |p: &Path, e: String| format!("{}: {e}", p.display());
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&sp).map_err(|e| in_file(&sp, e.to_string()))?,
    )
    .map_err(|e| in_file(&sp, e.to_string()))?;
    let cap = summary["cases"][case]["capacity_Ah"]
        .as_f64()
        .ok_or_else(|| in_file(&sp, format!("no capacity for {case}")))?;
    let cp = dir.join(format!("{case}.csv"));
    compare_tum_case(&cp, case, cap, grid).map_err(|e| in_file(&cp, e))
}

fn compare_tum_case(
    path: &Path,
    case: &str,
    cap: f64,
    grid: GridSpec,
) -> Result<TumComparison, String> {
    let text = crate::error::read_input_file(path).map_err(|e| e.to_string())?;
    let prof = Profile::parse(&text)?;
    let tum = tum_columns(&text)?;
    let ts = prof
        .surface_temperature_k
        .clone()
        .ok_or("no T_surf_meas_K column")?;
    let model = case_model(grid, cap)?;
    let mut st = Stepper::new(model);
    let mut state = st.initial_state(0.0, ts[0]).map_err(|e| e.to_string())?;
    let (samples, err) = run_profile(&mut st, &mut state, &prof, 14.0, ts[0], |_| false);
    if let Some(e) = err {
        return Err(format!("{case}: {e} after {} samples", samples.len()));
    }
    if tum.0.len() < samples.len() {
        return Err(format!(
            "{} TUM model rows for {} profile rows",
            tum.0.len(),
            samples.len()
        ));
    }
    let mut dv: f64 = 0.0;
    let mut dp: f64 = 0.0;
    for (k, s) in samples.iter().enumerate() {
        dv = dv.max((s.outputs.voltage_v - tum.0[k]).abs());
        dp = dp.max((s.outputs.anode_potential_v - tum.1[k]).abs());
    }
    let meas = prof.voltage_v.clone().ok_or("no voltage_meas_V column")?;
    let (rmse, _, _) = errors(&samples, &prof.time_s, &meas, 5.0);
    let (tum_rmse, _) = rmse_of(&tum.0, &meas, &prof.time_s, 5.0);
    Ok(TumComparison {
        case: case.to_string(),
        max_voltage_diff_v: dv,
        max_anode_potential_diff_v: dp,
        rmse_v: rmse,
        tum_rmse_v: tum_rmse,
    })
}

fn rmse_of(a: &[f64], b: &[f64], t: &[f64], from_s: f64) -> (f64, usize) {
    let mut se = 0.0;
    let mut n = 0;
    for k in 0..a.len().min(b.len()) {
        if t[k] >= from_s {
            se += (a[k] - b[k]).powi(2);
            n += 1;
        }
    }
    ((se / n.max(1) as f64).sqrt(), n)
}

/// The TUM model's voltage and anode-potential columns.
fn tum_columns(text: &str) -> Result<(Vec<f64>, Vec<f64>), String> {
    let mut lines = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty());
    let header: Vec<&str> = lines.next().ok_or("empty")?.split(',').collect();
    let iv = header
        .iter()
        .position(|c| *c == "voltage_model_V")
        .ok_or("no voltage_model_V")?;
    let ip = header
        .iter()
        .position(|c| *c == "anode_potential_model_V")
        .ok_or("no anode_potential_model_V")?;
    let mut v = Vec::new();
    let mut p = Vec::new();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let field = |i: usize| {
            f.get(i)
                .ok_or_else(|| format!("row {l:?} has {} fields", f.len()))
                .and_then(|x| x.trim().parse::<f64>().map_err(|e| format!("{e} in {l:?}")))
        };
        v.push(field(iv)?);
        p.push(field(ip)?);
    }
    Ok((v, p))
}

/// The nine cases of the TUM reference.
pub const TUM_CASES: [&str; 9] = [
    "US18650VTC5A_1C_0deg",
    "US18650VTC5A_1C_20deg",
    "US18650VTC5A_1C_35deg",
    "US18650VTC5A_3C_0deg",
    "US18650VTC5A_3C_20deg",
    "US18650VTC5A_3C_35deg",
    "US18650VTC5A_6C_0deg",
    "US18650VTC5A_6C_20deg",
    "US18650VTC5A_6C_35deg",
];

#[cfg(test)]
mod tests {
    #[test]
    fn case_names() {
        assert_eq!(
            super::parse_case_name("US18650VTC5A_6C_m10deg.csv"),
            Some((6, -10))
        );
        assert_eq!(
            super::parse_case_name("US18650VTC5A_1C_20deg"),
            Some((1, 20))
        );
        assert_eq!(super::parse_case_name("ocv-balancing.csv"), None);
    }
}

/// Comparison with one PyBaMM reference run (`shared/reference/pybamm/<set>/<tag>_<case>.csv`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct PybammComparison {
    pub run: String,
    pub samples: usize,
    pub voltage_rmse_v: f64,
    pub voltage_max_error_v: f64,
    /// Against PyBaMM's x-averaged anode potential (φ_s − φ_e over the negative electrode),
    /// which is what the single-particle φ⁻ = U⁻ + η⁻ represents.
    pub anode_potential_rmse_v: f64,
    pub anode_potential_max_error_v: f64,
    pub temperature_max_error_k: f64,
}

/// Runs our SPMe on the PyBaMM set `params` with PyBaMM's own current of the run (piecewise
/// linear at 1 s) from its initial SOC and temperature; isothermal runs hold the temperature,
/// lumped runs use the lumped-equivalent two-node model.
pub fn compare_pybamm(
    dir: &Path,
    params: &CellParameters,
    run: &str,
    grid: GridSpec,
) -> Result<PybammComparison, String> {
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join(format!("{run}.json")))
            .map_err(|e| format!("{run}.json: {e}"))?,
    )
    .map_err(|e| e.to_string())?;
    let soc0 = meta["initial_soc"].as_f64().ok_or("no initial_soc")?;
    let t0 = meta["initial_temperature_K"]
        .as_f64()
        .ok_or("no initial_temperature_K")?;
    let amb = meta["ambient_temperature_K"].as_f64().unwrap_or(t0);
    let text = std::fs::read_to_string(dir.join(format!("{run}.csv")))
        .map_err(|e| format!("{run}.csv: {e}"))?;
    let prof = Profile::parse(&text)?;
    let cols = column_values(
        &text,
        &["voltage_V", "anode_potential_xavg_V", "temperature_K"],
    )?;
    let mode = if run.contains("isothermal") {
        ThermalMode::Isothermal
    } else {
        ThermalMode::TwoNode
    };
    let model = Model::new(params.clone(), grid, mode).map_err(|e| e.to_string())?;
    let r_out = params.thermal.r_out_min_k_per_w;
    let mut st = Stepper::new(model);
    let mut state = st.initial_state(soc0, t0).map_err(|e| e.to_string())?;
    let (samples, err) = run_profile(&mut st, &mut state, &prof, r_out, amb, |_| false);
    if let Some(e) = err {
        if samples.len() + 2 < prof.time_s.len() {
            return Err(format!(
                "{run}: {e} after {} of {} samples",
                samples.len(),
                prof.time_s.len()
            ));
        }
    }
    let (mut sv, mut sp, mut mv, mut mp, mut mt) = (0.0, 0.0, 0.0f64, 0.0f64, 0.0f64);
    for (k, s) in samples.iter().enumerate() {
        let dv = s.outputs.voltage_v - cols[0][k];
        let dp = s.outputs.anode_potential_v - cols[1][k];
        sv += dv * dv;
        sp += dp * dp;
        mv = mv.max(dv.abs());
        mp = mp.max(dp.abs());
        mt = mt.max((s.outputs.core_temperature_k - cols[2][k]).abs());
    }
    let n = samples.len().max(1) as f64;
    Ok(PybammComparison {
        run: run.to_string(),
        samples: samples.len(),
        voltage_rmse_v: (sv / n).sqrt(),
        voltage_max_error_v: mv,
        anode_potential_rmse_v: (sp / n).sqrt(),
        anode_potential_max_error_v: mp,
        temperature_max_error_k: mt,
    })
}

/// Named numeric columns of a CSV (`#` comments skipped).
fn column_values(text: &str, names: &[&str]) -> Result<Vec<Vec<f64>>, String> {
    let mut lines = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty());
    let header: Vec<&str> = lines.next().ok_or("empty")?.split(',').collect();
    let idx: Vec<usize> = names
        .iter()
        .map(|n| {
            header
                .iter()
                .position(|h| h == n)
                .ok_or_else(|| format!("no column {n}"))
        })
        .collect::<Result<_, _>>()?;
    let mut out = vec![vec![]; names.len()];
    let mut last_t = f64::NEG_INFINITY;
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        // keep the rows the profile reader keeps (strictly increasing time)
        let t: f64 = f[0].trim().parse().map_err(|e| format!("{e} in {l:?}"))?;
        if t <= last_t {
            continue;
        }
        last_t = t;
        for (k, &i) in idx.iter().enumerate() {
            out[k].push(
                f.get(i)
                    .and_then(|x| x.trim().parse().ok())
                    .unwrap_or(f64::NAN),
            );
        }
    }
    Ok(out)
}
