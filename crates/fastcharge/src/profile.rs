//! Current (and surface-temperature) profiles: read from CSV, driven open loop through the plant.
//!
//! The CSV format is that of the measured VTC5A charges: `#` comment lines, a header, columns
//! `time_s,current_A[,voltage_V][,T_surf_C]` (any order, extra columns ignored). Only `time_s`
//! and `current_A` are required. Between the given times the current is piecewise linear.

use crate::integrate::{CellState, Stepper};
use crate::model::{Inputs, ModelError, Outputs, Ramp, ThermalMode};

/// A time series of inputs. Times in s (strictly increasing), current in A (> 0 charges).
#[derive(Clone, Debug, Default)]
pub struct Profile {
    pub time_s: Vec<f64>,
    pub current_a: Vec<f64>,
    /// Measured terminal voltage in V, when the file has it.
    pub voltage_v: Option<Vec<f64>>,
    /// Measured surface temperature in K, when the file has it (`T_surf_C` or `T_surf_meas_K`).
    pub surface_temperature_k: Option<Vec<f64>>,
    /// `key=value` pairs found in the comment lines.
    pub header: Vec<(String, String)>,
    /// Data rows (1-based) dropped because they repeated the previous row's time with another
    /// current: a step written as two rows at one time. The measured files' logger repeats
    /// are dropped as the TUM preprocessing does; a simulation refuses a profile that has
    /// such a step (it would silently become a ramp).
    pub repeated_time_rows: Vec<usize>,
    /// The file line (1-based) of each kept data row, for errors that name a row.
    pub lines: Vec<usize>,
}

/// Errors reading a profile: they name the file, line and column.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    #[error("cannot read profile {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("profile {path}: {message}")]
    Format { path: String, message: String },
}

impl Profile {
    pub fn load(path: &std::path::Path) -> Result<Self, ProfileError> {
        let text = crate::error::read_input_file(path).map_err(|e| ProfileError::Io {
            path: path.display().to_string(),
            source: e,
        })?;
        Self::parse(&text).map_err(|message| ProfileError::Format {
            path: path.display().to_string(),
            message,
        })
    }

    /// Parses the CSV text.
    pub fn parse(text: &str) -> Result<Self, String> {
        // a byte-order mark (spreadsheet programs write one) is not part of the first name
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut header = Vec::new();
        let mut columns: Option<Vec<String>> = None;
        let mut rows: Vec<Vec<f64>> = Vec::new();
        // the file line of each data row, for errors
        let mut lines: Vec<usize> = Vec::new();
        for (ln, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() {
                continue;
            }
            if let Some(c) = line.strip_prefix('#') {
                for part in c.split([';', ',']) {
                    if let Some((k, v)) = part.split_once('=') {
                        header.push((k.trim().to_string(), v.trim().to_string()));
                    }
                }
                continue;
            }
            match &columns {
                None => columns = Some(line.split(',').map(|s| s.trim().to_string()).collect()),
                Some(cols) => {
                    let vals = line
                        .split(',')
                        .enumerate()
                        .map(|(i, s)| {
                            s.trim().parse::<f64>().map_err(|_| {
                                let col = cols.get(i).map_or("(past the header)", |c| c);
                                format!(
                                    "line {}: {col}: value {:?} (allowed: a number) in {line:?}",
                                    ln + 1,
                                    s.trim()
                                )
                            })
                        })
                        .collect::<Result<Vec<f64>, String>>()?;
                    if vals.len() != cols.len() {
                        return Err(format!(
                            "line {}: {} fields, header has {}",
                            ln + 1,
                            vals.len(),
                            cols.len()
                        ));
                    }
                    if let Some((i, v)) = vals.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                        return Err(format!(
                            "line {}: {}: value {v} (allowed: finite numbers)",
                            ln + 1,
                            cols[i]
                        ));
                    }
                    rows.push(vals);
                    lines.push(ln + 1);
                }
            }
        }
        let cols = columns.ok_or("no header line")?;
        // names are matched without regard to case: `current_A` (the measured files) and
        // `current_a` (fastcharge's own time series) are the same column
        let find = |name: &str| cols.iter().position(|c| c.eq_ignore_ascii_case(name));
        let ti = find("time_s")
            .ok_or_else(|| format!("missing column time_s (the header has {cols:?})"))?;
        let ci = find("current_A")
            .ok_or_else(|| format!("missing column current_A (the header has {cols:?})"))?;
        // rows with a repeated time stamp (logger artefacts in some measured files) are
        // dropped, keeping the first, as the TUM preprocessing does with unique(…, 'first')
        let mut keep = vec![true; rows.len()];
        let mut repeated_time_rows = vec![];
        for k in 1..rows.len() {
            if rows[k][ti] == rows[k - 1][ti] {
                keep[k] = false;
                if rows[k][ci] != rows[k - 1][ci] {
                    repeated_time_rows.push(k + 1);
                }
            }
        }
        let mut it = keep.iter();
        rows.retain(|_| *it.next().unwrap_or(&true));
        let mut it = keep.iter();
        lines.retain(|_| *it.next().unwrap_or(&true));
        let col = |i: usize| rows.iter().map(|r| r[i]).collect::<Vec<f64>>();
        let time_s = col(ti);
        if time_s.len() < 2 {
            return Err(format!("{} data rows (allowed: at least 2)", time_s.len()));
        }
        for k in 1..time_s.len() {
            if time_s[k] <= time_s[k - 1] {
                return Err(format!(
                    "line {}: time_s value {} not after {} (times must increase strictly)",
                    lines[k],
                    crate::error::num(time_s[k]),
                    crate::error::num(time_s[k - 1])
                ));
            }
        }
        let surface_temperature_k: Option<Vec<f64>> = if let Some(i) = find("T_surf_C") {
            Some(col(i).iter().map(|c| c + 273.15).collect())
        } else {
            find("T_surf_meas_K").map(col)
        };
        if let Some(ts) = &surface_temperature_k {
            let amb = crate::model::AMBIENT_RANGE_K;
            if let Some((k, t)) = ts.iter().enumerate().find(|(_, t)| !amb.contains(t)) {
                return Err(format!(
                    "line {}: surface temperature value {} °C (allowed: [{}, {}] °C)",
                    lines[k],
                    crate::error::num(t - 273.15),
                    crate::model::AMBIENT_MIN_C,
                    crate::model::AMBIENT_MAX_C
                ));
            }
        }
        let voltage_v = find("voltage_V").or(find("voltage_meas_V")).map(col);
        Ok(Self {
            time_s,
            current_a: col(ci),
            voltage_v,
            surface_temperature_k,
            header,
            repeated_time_rows,
            lines,
        })
    }

    /// A header value parsed as a number (e.g. `capacity_Ah_from_preceding_discharge`).
    pub fn header_number(&self, key: &str) -> Option<f64> {
        self.header
            .iter()
            .find(|(k, _)| k == key)
            .and_then(|(_, v)| v.parse().ok())
    }
}

/// One output row of an open-loop run.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    pub time_s: f64,
    pub current_a: f64,
    pub r_out_k_per_w: f64,
    pub outputs: Outputs,
}

/// How a profile run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum ProfileStop {
    /// The last row was reached.
    End,
    /// `stop` asked to stop at the last sample.
    Stopped,
    /// The end time was reached.
    Horizon,
    /// The model could not continue (the samples end at its last good state).
    Error(ModelError),
}

/// Drives `stepper` through the profile from `state`, sampling at the profile's rows only; with
/// [`ThermalMode::MeasuredSurface`] the surface temperature follows the profile's. Stops early
/// (returning what it has and the reason) when `stop` says so or the model cannot continue.
pub fn run_profile(
    stepper: &mut Stepper,
    state: &mut CellState,
    profile: &Profile,
    r_out_k_per_w: f64,
    ambient_k: f64,
    stop: impl FnMut(&Sample) -> bool,
) -> (Vec<Sample>, Option<ModelError>) {
    let opts = ProfileRun {
        r_out_k_per_w,
        ambient_k,
        sample_every_s: f64::INFINITY,
        end_time_s: f64::INFINITY,
    };
    let (samples, how) = run_profile_sampled(stepper, state, profile, &opts, stop);
    let err = match how {
        ProfileStop::Error(e) => Some(e),
        _ => None,
    };
    (samples, err)
}

/// Settings of [`run_profile_sampled`].
#[derive(Clone, Copy, Debug)]
pub struct ProfileRun {
    pub r_out_k_per_w: f64,
    pub ambient_k: f64,
    /// A sample at least this often between rows, s (from the plant's dense output; every
    /// sample is offered to `stop`, so a stop rule is seen inside a long row too).
    pub sample_every_s: f64,
    /// Stop at this profile time, s.
    pub end_time_s: f64,
}

/// [`run_profile`] with samples between rows and an end time.
pub fn run_profile_sampled(
    stepper: &mut Stepper,
    state: &mut CellState,
    profile: &Profile,
    opts: &ProfileRun,
    mut stop: impl FnMut(&Sample) -> bool,
) -> (Vec<Sample>, ProfileStop) {
    let measured = stepper.model.thermal_mode == ThermalMode::MeasuredSurface;
    let ts_idx = stepper.model.surface_index();
    let tsurf = profile.surface_temperature_k.as_deref();
    let r_out_k_per_w = opts.r_out_k_per_w;
    let ambient_k = opts.ambient_k;
    let mut out = Vec::with_capacity(profile.time_s.len());
    let sample = |stepper: &Stepper, x: &[f64], t: f64, i: f64| {
        let u = Inputs {
            current_a: i,
            r_out_k_per_w,
            ambient_k,
        };
        Sample {
            time_s: t,
            current_a: i,
            r_out_k_per_w,
            outputs: stepper.outputs(x, &u),
        }
    };
    let s0 = sample(stepper, &state.x, profile.time_s[0], profile.current_a[0]);
    out.push(s0);
    if stop(&s0) {
        return (out, ProfileStop::Stopped);
    }
    for k in 0..profile.time_s.len() - 1 {
        let t_k = profile.time_s[k];
        if t_k >= opts.end_time_s {
            return (out, ProfileStop::Horizon);
        }
        let row_dt = profile.time_s[k + 1] - t_k;
        let dt = row_dt.min(opts.end_time_s - t_k);
        let (i0, i1) = (profile.current_a[k], profile.current_a[k + 1]);
        let mut ramp = Ramp {
            current_a_per_s: (i1 - i0) / row_dt,
            surface_k_per_s: 0.0,
        };
        if measured {
            if let Some(ts) = tsurf {
                state.x[ts_idx] = ts[k];
                ramp.surface_k_per_s = (ts[k + 1] - ts[k]) / row_dt;
            }
        }
        let u = Inputs {
            current_a: i0,
            r_out_k_per_w,
            ambient_k,
        };
        // observation times inside the row (the row's end is always one), integrated in
        // chunks of at most CHUNK samples so that a long row never needs a long vector
        const CHUNK: usize = crate::integrate::OBSERVATIONS_PER_CALL;
        let every = opts.sample_every_s;
        let n_row = if every.is_finite() && every > 0.0 {
            (dt / every).ceil().clamp(1.0, 1e15) as usize
        } else {
            1
        };
        let at_sample = |j: usize| {
            if j >= n_row {
                dt
            } else {
                (j as f64 * every).min(dt)
            }
        };
        let (mut done, mut tau0) = (0usize, 0.0f64);
        while done < n_row {
            let n = (n_row - done).min(CHUNK);
            let obs: Vec<f64> = (done + 1..=done + n).map(|j| at_sample(j) - tau0).collect();
            let span = obs.last().copied().unwrap_or(dt - tau0);
            let u_chunk = Inputs {
                current_a: i0 + ramp.current_a_per_s * tau0,
                ..u
            };
            let mut stopped = false;
            let mut observed_error = None;
            let model = &stepper.model;
            let r = stepper.plant.advance_observed(
                model,
                state,
                &u_chunk,
                &ramp,
                span,
                &obs,
                |tau, x| {
                    let i = i0 + ramp.current_a_per_s * (tau0 + tau);
                    let uu = Inputs { current_a: i, ..u };
                    let pt = model.point(x, &uu);
                    // an observed instant outside the model's range ends the run
                    if let Err(e) = model.check(&pt) {
                        observed_error = Some(e);
                        return false;
                    }
                    let s = Sample {
                        time_s: t_k + tau0 + tau,
                        current_a: i,
                        r_out_k_per_w,
                        outputs: model.outputs(x, &pt),
                    };
                    out.push(s);
                    stopped = stop(&s);
                    !stopped
                },
            );
            if let Some(e) = observed_error {
                return (out, ProfileStop::Error(e));
            }
            if stopped {
                return (out, ProfileStop::Stopped);
            }
            if let Err(e) = r {
                return (out, ProfileStop::Error(e));
            }
            done += n;
            tau0 += span;
        }
        if dt < row_dt {
            return (out, ProfileStop::Horizon);
        }
    }
    (out, ProfileStop::End)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_measured_format_and_rejects_bad_rows() {
        let text = "# source: x\n# capacity_Ah_from_preceding_discharge=2.483363; current positive = charge\ntime_s,current_A,voltage_V,T_surf_C\n0,0,2.8,20\n1,15,3.3,20.5\n";
        let p = Profile::parse(text).unwrap();
        assert_eq!(p.time_s, vec![0.0, 1.0]);
        assert_eq!(p.current_a, vec![0.0, 15.0]);
        assert!((p.surface_temperature_k.as_ref().unwrap()[1] - 293.65).abs() < 1e-12);
        assert_eq!(
            p.header_number("capacity_Ah_from_preceding_discharge"),
            Some(2.483363)
        );
        let p = Profile::parse("time_s,current_A\n0,1\n0,2\n1,3\n").unwrap();
        assert_eq!(p.current_a, vec![1.0, 3.0]);
        let e = Profile::parse("time_s,current_A\n0,1\n2,2\n1,3\n").unwrap_err();
        assert!(e.contains("time_s") && e.contains("increase"), "{e}");
        let e = Profile::parse("time_s,voltage_V\n0,1\n1,2\n").unwrap_err();
        assert!(e.contains("current_A"), "{e}");
        let e = Profile::parse("time_s,current_A\n0,abc\n1,2\n").unwrap_err();
        assert!(e.contains("line 2: current_A: value \"abc\""), "{e}");
        // an empty field names its column too
        let e = Profile::parse("time_s,current_A,T_surf_C\n0,1,20\n1,2,\n").unwrap_err();
        assert!(
            e.contains("line 3: T_surf_C: value \"\" (allowed: a number)"),
            "{e}"
        );
    }
}
