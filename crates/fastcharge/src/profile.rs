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
        let text = std::fs::read_to_string(path).map_err(|e| ProfileError::Io {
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
        let mut header = Vec::new();
        let mut columns: Option<Vec<String>> = None;
        let mut rows: Vec<Vec<f64>> = Vec::new();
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
                    let vals: Result<Vec<f64>, _> =
                        line.split(',').map(|s| s.trim().parse::<f64>()).collect();
                    let vals = vals.map_err(|e| format!("line {}: {e} in {line:?}", ln + 1))?;
                    if vals.len() != cols.len() {
                        return Err(format!(
                            "line {}: {} fields, header has {}",
                            ln + 1,
                            vals.len(),
                            cols.len()
                        ));
                    }
                    if let Some(v) = vals.iter().find(|v| !v.is_finite()) {
                        return Err(format!(
                            "line {}: value {v} (allowed: finite numbers)",
                            ln + 1
                        ));
                    }
                    rows.push(vals);
                }
            }
        }
        let cols = columns.ok_or("no header line")?;
        let find = |name: &str| cols.iter().position(|c| c == name);
        let ti = find("time_s").ok_or("missing column time_s")?;
        let ci = find("current_A").ok_or("missing column current_A")?;
        // rows with a repeated time stamp (logger artefacts in some measured files) are
        // dropped, keeping the first, as the TUM preprocessing does with unique(…, 'first')
        let mut keep = vec![true; rows.len()];
        for k in 1..rows.len() {
            if rows[k][ti] == rows[k - 1][ti] {
                keep[k] = false;
            }
        }
        let mut it = keep.iter();
        rows.retain(|_| *it.next().unwrap_or(&true));
        let col = |i: usize| rows.iter().map(|r| r[i]).collect::<Vec<f64>>();
        let time_s = col(ti);
        if time_s.len() < 2 {
            return Err(format!("{} data rows (allowed: at least 2)", time_s.len()));
        }
        for k in 1..time_s.len() {
            if time_s[k] <= time_s[k - 1] {
                return Err(format!(
                    "time_s at data row {}: value {} not after {} (times must increase strictly)",
                    k + 1,
                    time_s[k],
                    time_s[k - 1]
                ));
            }
        }
        let surface_temperature_k = if let Some(i) = find("T_surf_C") {
            Some(col(i).iter().map(|c| c + 273.15).collect())
        } else {
            find("T_surf_meas_K").map(col)
        };
        let voltage_v = find("voltage_V").or(find("voltage_meas_V")).map(col);
        Ok(Self {
            time_s,
            current_a: col(ci),
            voltage_v,
            surface_temperature_k,
            header,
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

/// Drives `stepper` through the profile from `state`; with [`ThermalMode::MeasuredSurface`]
/// the surface temperature follows the profile's. Stops early (returning what it has and the
/// reason) when `stop` says so or the model cannot continue.
pub fn run_profile(
    stepper: &mut Stepper,
    state: &mut CellState,
    profile: &Profile,
    r_out_k_per_w: f64,
    ambient_k: f64,
    mut stop: impl FnMut(&Sample) -> bool,
) -> (Vec<Sample>, Option<ModelError>) {
    let measured = stepper.model.thermal_mode == ThermalMode::MeasuredSurface;
    let ts_idx = stepper.model.surface_index();
    let tsurf = profile.surface_temperature_k.as_deref();
    let mut out = Vec::with_capacity(profile.time_s.len());
    let u0 = Inputs {
        current_a: profile.current_a[0],
        r_out_k_per_w,
        ambient_k,
    };
    out.push(Sample {
        time_s: profile.time_s[0],
        current_a: u0.current_a,
        r_out_k_per_w,
        outputs: stepper.outputs(&state.x, &u0),
    });
    for k in 0..profile.time_s.len() - 1 {
        let dt = profile.time_s[k + 1] - profile.time_s[k];
        let (i0, i1) = (profile.current_a[k], profile.current_a[k + 1]);
        let mut ramp = Ramp {
            current_a_per_s: (i1 - i0) / dt,
            surface_k_per_s: 0.0,
        };
        if measured {
            if let Some(ts) = tsurf {
                state.x[ts_idx] = ts[k];
                ramp.surface_k_per_s = (ts[k + 1] - ts[k]) / dt;
            }
        }
        let u = Inputs {
            current_a: i0,
            r_out_k_per_w,
            ambient_k,
        };
        if let Err(e) = stepper.plant.advance(&stepper.model, state, &u, &ramp, dt) {
            return (out, Some(e));
        }
        let u1 = Inputs { current_a: i1, ..u };
        let s = Sample {
            time_s: profile.time_s[k + 1],
            current_a: i1,
            r_out_k_per_w,
            outputs: stepper.outputs(&state.x, &u1),
        };
        out.push(s);
        if stop(&s) {
            break;
        }
    }
    (out, None)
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
        assert!(e.contains("line 2"), "{e}");
    }
}
