//! The library's one error type and its one range check.
//!
//! Every check of a user's value goes through [`in_range`] (or its siblings), so every refusal
//! reads the same way: `field: value V (allowed: RANGE)`. The bindings map the variants onto
//! their own error kinds (Python: [`Error::Invalid`] and parameter errors → `ValueError`, a
//! model that cannot continue → `RuntimeError`) by variant, never by reading the message; an
//! interruption is a run's end reason (`EndReason::Interrupted`), not an error.

use crate::model::ModelError;
use crate::params::ParameterError;
use crate::profile::ProfileError;
use serde::Serialize;

/// A value outside its allowed range: the field, the value and what is allowed.
#[derive(Clone, Debug, PartialEq, Serialize, thiserror::Error)]
#[error("{field}: value {value} (allowed: {allowed})")]
pub struct Invalid {
    pub field: String,
    pub value: String,
    pub allowed: String,
}

impl Invalid {
    /// A refusal of `value` for `field`; `allowed` says what would be accepted.
    pub fn new(
        field: impl Into<String>,
        value: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        Self {
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }

    /// A refusal of the number `v` (written as [`num`] writes it).
    pub fn number(field: impl Into<String>, v: f64, allowed: impl Into<String>) -> Self {
        Self::new(field, num(v), allowed)
    }
}

/// Everything that can go wrong in the library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A setting or input outside its range (the caller's value).
    #[error(transparent)]
    Invalid(#[from] Invalid),
    /// A parameter set that cannot be read or is not valid.
    #[error(transparent)]
    Parameter(#[from] ParameterError),
    /// A profile that cannot be read or is malformed.
    #[error(transparent)]
    Profile(#[from] ProfileError),
    /// The model cannot start or continue (stoichiometry, electrolyte, temperature, voltage,
    /// solver).
    #[error(transparent)]
    Model(#[from] ModelError),
    /// An error in one step of an experiment, named with the step (its index from 0 and text).
    #[error("experiment[{index}] {text:?}: {source}")]
    Step {
        index: usize,
        text: String,
        #[source]
        source: Box<Error>,
    },
}

impl Error {
    /// True when the caller's input is at fault (a bad value, file or parameter set), false
    /// when the model could not go on.
    pub fn is_input(&self) -> bool {
        match self {
            Error::Invalid(_) | Error::Parameter(_) | Error::Profile(_) => true,
            Error::Model(m) => matches!(m, ModelError::InvalidInput(_)),
            Error::Step { source, .. } => source.is_input(),
        }
    }
}

/// A number as a person reads it: plain where that is short, in exponent form where the plain
/// form would be long (1e308 is `1e308`, not a 309-digit integer).
pub fn num(v: f64) -> String {
    let a = v.abs();
    if v.is_finite() && a != 0.0 && !(1e-4..1e7).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// `v` when it is finite and within `[lo, hi]`; else the refusal naming `field`.
pub fn in_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<f64, Invalid> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(v)
    } else {
        Err(Invalid::number(
            field,
            v,
            format!("[{}, {}]", num(lo), num(hi)),
        ))
    }
}

/// `v` when it is finite and > 0.
pub fn positive(field: &str, v: f64) -> Result<f64, Invalid> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(Invalid::number(field, v, "> 0, finite"))
    }
}

/// A count within `[lo, hi]` (threads, grid cells, horizon intervals).
pub fn count_in_range(field: &str, n: i64, lo: i64, hi: i64) -> Result<usize, Invalid> {
    if (lo..=hi).contains(&n) {
        Ok(n as usize)
    } else {
        Err(Invalid::new(field, n, format!("integers in [{lo}, {hi}]")))
    }
}

/// Largest input file read, bytes (a parameter set, a profile, an export: far below this).
pub const MAX_INPUT_BYTES: u64 = 256 << 20;

/// Reads a text input file: a regular file (not a FIFO, a device such as /dev/zero or a
/// directory, which would block or never end) of at most [`MAX_INPUT_BYTES`].
pub fn read_input_file(path: &std::path::Path) -> std::io::Result<String> {
    use std::io::{Error as E, ErrorKind};
    let m = std::fs::metadata(path)?;
    if !m.is_file() {
        return Err(E::new(
            ErrorKind::InvalidInput,
            "not a regular file (a directory, FIFO or device)",
        ));
    }
    if m.len() > MAX_INPUT_BYTES {
        return Err(E::new(
            ErrorKind::InvalidInput,
            format!("{} bytes (allowed: at most {MAX_INPUT_BYTES})", m.len()),
        ));
    }
    std::fs::read_to_string(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_written_short() {
        assert_eq!(num(1e308), "1e308");
        assert_eq!(num(-2.5e-9), "-2.5e-9");
        assert_eq!(num(4.2), "4.2");
        assert_eq!(num(1000.0), "1000");
        assert_eq!(num(0.0), "0");
        assert_eq!(num(f64::NAN), "NaN");
        assert_eq!(num(f64::INFINITY), "inf");
    }

    #[test]
    fn range_refusals_name_field_value_and_range() {
        assert_eq!(in_range("dt_s", 2.0, 1.0, 3.0), Ok(2.0));
        let e = in_range("dt_s", f64::NAN, 1e-3, 3600.0).unwrap_err();
        assert_eq!(e.to_string(), "dt_s: value NaN (allowed: [0.001, 3600])");
        let e = in_range("x", 1e308, 0.0, 1e7).unwrap_err();
        assert_eq!(e.to_string(), "x: value 1e308 (allowed: [0, 1e7])");
        assert!(positive("c", 0.0).is_err() && positive("c", f64::INFINITY).is_err());
        let e = count_in_range("--jobs", i64::MAX, 1, 64).unwrap_err();
        assert!(e.to_string().contains("--jobs") && e.to_string().contains("[1, 64]"));
        assert_eq!(count_in_range("n", 4, 1, 64), Ok(4));
    }
}
