//! Measured charges to fit and validate against: current, voltage, surface and chamber
//! temperature, read from the measured files' CSV (`time_s,current_A,voltage_V,T_surf_C`, a
//! `capacity_Ah_from_preceding_discharge=…` comment).

use crate::error::num;
use crate::profile::Profile;
use std::path::{Path, PathBuf};

/// One measured charge.
#[derive(Clone, Debug)]
pub struct MeasuredCharge {
    /// File stem, e.g. `US18650VTC5A_6C_0deg`.
    pub name: String,
    pub path: PathBuf,
    /// Time s, current A (> 0 charges), voltage V and surface temperature K per row.
    pub profile: Profile,
    pub voltage_v: Vec<f64>,
    pub surface_temperature_k: Vec<f64>,
    /// Chamber temperature, K: the surface temperature at the first row (the cell rested in
    /// the chamber before the charge; the files give no separate chamber reading).
    pub chamber_k: f64,
    /// Capacity the charge is run with, A h (the file's preceding discharge, if it says).
    pub capacity_ah: Option<f64>,
}

/// A file that cannot be used, named with its path (and line where a row is at fault).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{path}: {message}")]
pub struct DataError {
    pub path: String,
    pub message: String,
}

impl MeasuredCharge {
    /// Reads a measured charge. Refuses, naming the file and line: a file without `time_s`,
    /// `current_A`, `voltage_V` or `T_surf_C`; non-finite values; times that do not increase;
    /// voltages outside 1.5–5 V.
    pub fn load(path: &Path) -> Result<Self, DataError> {
        let err = |message: String| DataError {
            path: path.display().to_string(),
            message,
        };
        let profile = Profile::load(path).map_err(|e| match e {
            crate::profile::ProfileError::Io { source, .. } => err(source.to_string()),
            crate::profile::ProfileError::Format { message, .. } => err(message),
        })?;
        let voltage_v = profile
            .voltage_v
            .clone()
            .ok_or_else(|| err("no voltage_V column (a fit needs the measured voltage)".into()))?;
        let surface_temperature_k = profile.surface_temperature_k.clone().ok_or_else(|| {
            err("no T_surf_C column (a fit needs the measured surface temperature)".into())
        })?;
        if let Some((k, v)) = voltage_v
            .iter()
            .enumerate()
            .find(|(_, v)| !(1.5..=5.0).contains(*v))
        {
            return Err(err(format!(
                "line {}: voltage_V value {} V (allowed: [1.5, 5] V)",
                profile.lines[k],
                num(*v)
            )));
        }
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let capacity_ah = profile.header_number("capacity_Ah_from_preceding_discharge");
        Ok(Self {
            name,
            path: path.to_path_buf(),
            chamber_k: surface_temperature_k[0],
            voltage_v,
            surface_temperature_k,
            capacity_ah,
            profile,
        })
    }

    /// A charge from its columns (a simulated one, or data read elsewhere): time s, current A,
    /// voltage V, surface temperature K; checked as a file is.
    pub fn from_columns(
        name: &str,
        time_s: Vec<f64>,
        current_a: Vec<f64>,
        voltage_v: Vec<f64>,
        surface_temperature_k: Vec<f64>,
        capacity_ah: Option<f64>,
    ) -> Result<Self, DataError> {
        let mut csv = String::from("time_s,current_A,voltage_V,T_surf_C\n");
        let n = time_s.len();
        if [
            current_a.len(),
            voltage_v.len(),
            surface_temperature_k.len(),
        ] != [n; 3]
        {
            return Err(DataError {
                path: name.into(),
                message: "columns of different lengths".into(),
            });
        }
        for k in 0..n {
            csv.push_str(&format!(
                "{:e},{:e},{:e},{:e}\n",
                time_s[k],
                current_a[k],
                voltage_v[k],
                surface_temperature_k[k] - 273.15
            ));
        }
        let err = |message: String| DataError {
            path: name.into(),
            message,
        };
        let profile = Profile::parse(&csv).map_err(err)?;
        Ok(Self {
            name: name.into(),
            path: PathBuf::from(name),
            chamber_k: surface_temperature_k[0],
            voltage_v,
            surface_temperature_k,
            capacity_ah,
            profile,
        })
    }

    /// This charge with the chamber `offset_k` K from its own (a fit's chamber offset; the
    /// cell still starts at its first surface reading). Borrowed when the offset is 0.
    pub fn chamber_shifted(&self, offset_k: f64) -> std::borrow::Cow<'_, Self> {
        if offset_k == 0.0 {
            return std::borrow::Cow::Borrowed(self);
        }
        std::borrow::Cow::Owned(Self {
            chamber_k: self.chamber_k + offset_k,
            ..self.clone()
        })
    }

    /// [`Self::chamber_shifted`] for a set of charges: borrowed (no copy) when the offset is 0.
    pub fn all_chamber_shifted(charges: &[Self], offset_k: f64) -> std::borrow::Cow<'_, [Self]> {
        if offset_k == 0.0 {
            return std::borrow::Cow::Borrowed(charges);
        }
        charges
            .iter()
            .map(|c| c.chamber_shifted(offset_k).into_owned())
            .collect()
    }

    /// Time of row `k` since the first row, s (a file's clock may start anywhere).
    pub fn elapsed_s(&self, k: usize) -> f64 {
        self.profile.time_s[k] - self.profile.time_s[0]
    }

    /// The charge's first `rows` rows (at least 2).
    pub fn truncated(&self, rows: usize) -> Result<Self, DataError> {
        let n = rows.clamp(2, self.profile.time_s.len());
        let mut c = Self::from_columns(
            &self.name,
            self.profile.time_s[..n].to_vec(),
            self.profile.current_a[..n].to_vec(),
            self.voltage_v[..n].to_vec(),
            self.surface_temperature_k[..n].to_vec(),
            self.capacity_ah,
        )?;
        c.path = self.path.clone();
        Ok(c)
    }

    /// Every `*.csv` measured charge under `dir` (sorted by name), or the files given.
    /// Files that are not charges (no current column, e.g. an OCV table) are refused by name
    /// when given explicitly and skipped in a directory only when their name says so
    /// (`ocv…`).
    pub fn load_all(paths: &[PathBuf]) -> Result<Vec<Self>, DataError> {
        let mut files = Vec::new();
        for p in paths {
            if p.is_dir() {
                let rd = std::fs::read_dir(p).map_err(|e| DataError {
                    path: p.display().to_string(),
                    message: e.to_string(),
                })?;
                let mut v: Vec<PathBuf> = rd
                    .filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|f| {
                        f.extension().is_some_and(|x| x == "csv")
                            && !f
                                .file_name()
                                .is_some_and(|n| n.to_string_lossy().starts_with("ocv"))
                    })
                    .collect();
                v.sort();
                files.extend(v);
            } else {
                files.push(p.clone());
            }
        }
        if files.is_empty() {
            return Err(DataError {
                path: paths
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(","),
                message: "no measured charge (*.csv) found".into(),
            });
        }
        // a file given twice (or inside a directory also given) would be fitted twice
        let mut seen = std::collections::HashSet::new();
        for f in &files {
            let key = std::fs::canonicalize(f).unwrap_or_else(|_| f.clone());
            if !seen.insert(key) {
                return Err(DataError {
                    path: f.display().to_string(),
                    message: "given twice (each measured charge counts once)".into(),
                });
            }
        }
        files.iter().map(|f| Self::load(f)).collect()
    }
}

/// Splits charges into train and test: one in `every`, spread over C-rate and temperature
/// where the names say them (the diagonal of the C-rate × temperature table: every C-rate
/// and every temperature is in the training set), else every `every`-th by name.
pub fn split_train_test(
    data: Vec<MeasuredCharge>,
    every: usize,
) -> (Vec<MeasuredCharge>, Vec<MeasuredCharge>) {
    if every <= 1 {
        return (data, vec![]);
    }
    let keys: Option<Vec<(u32, i32)>> = data
        .iter()
        .map(|c| crate::reference::parse_case_name(&c.name))
        .collect();
    let pick: Vec<bool> = match keys {
        Some(k) => {
            let mut cs: Vec<u32> = k.iter().map(|x| x.0).collect();
            let mut ts: Vec<i32> = k.iter().map(|x| x.1).collect();
            cs.sort();
            cs.dedup();
            ts.sort();
            ts.dedup();
            k.iter()
                .map(|(c, t)| {
                    let ic = cs.iter().position(|x| x == c).unwrap_or(0);
                    let it = ts.iter().position(|x| x == t).unwrap_or(0);
                    (ic + it) % every == 0
                })
                .collect()
        }
        None => (0..data.len()).map(|i| i % every == 0).collect(),
    };
    let (mut train, mut test) = (vec![], vec![]);
    for (c, p) in data.into_iter().zip(pick) {
        if p {
            train.push(c)
        } else {
            test.push(c)
        }
    }
    (train, test)
}
