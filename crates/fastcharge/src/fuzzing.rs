//! Fuzz targets: what a user can hand the library — a TOML cell, a profile CSV, a PyBaMM
//! export, a BPX file, a scenario of settings (every value a CLI flag or Python argument reaches) — fed
//! arbitrary bytes. Each target panics when a property is broken (a panic inside the library,
//! a result holding a non-finite number, an error without a message); anything else (a
//! refusal, a result) is fine. Hangs are the engine's to detect (a time limit per input).
//!
//! The targets are run by `cargo fuzz` (coverage-guided libFuzzer, nightly toolchain; see
//! `fuzz/`) and by a stable, seeded mutation engine ([`mutate`], `tests/fuzz_smoke.rs` in CI,
//! `examples/fuzz_stable.rs` for long runs) over the committed corpus `fuzz/corpus/`.

use crate::model::grid::GridSpec;
use crate::params::CellParameters;
use crate::profile::Profile;
use crate::sim::{simulate, Protocol, SimulationResult, SimulationSpec};
use crate::{Model, Stepper, ThermalMode};

/// A fuzz target: arbitrary bytes in, a panic when a property is broken.
pub type Target = fn(&[u8]);

/// The targets by name (the corpus directories and the engines use these names).
pub const TARGETS: &[(&str, Target)] = &[
    ("toml_cell", toml_cell),
    ("profile_csv", profile_csv),
    ("pybamm_json", pybamm_json),
    ("bpx_json", bpx_json),
    ("scenario", scenario),
];

/// A run's result must be finite; an error must say something.
fn check(r: Result<SimulationResult, crate::Error>) {
    match r {
        Ok(res) => {
            assert!(!res.records.is_empty(), "a result without records");
            if let Some((t, c)) = res.first_non_finite() {
                panic!("non-finite {c} at t = {t} s in a result");
            }
            assert!(!res.end.to_string().is_empty());
        }
        Err(e) => assert!(!e.to_string().is_empty(), "an error without a message"),
    }
}

/// A short charge on a parameter set that loaded (cheap enough for millions of inputs).
fn short_charge(p: CellParameters) {
    let Ok(model) = Model::new(p, GridSpec::paper(), ThermalMode::TwoNode) else {
        return;
    };
    let mut st = Stepper::new(model);
    let mut spec = SimulationSpec::new(Protocol::ConstantCurrent {
        current_a: st.model.params.capacity.nominal_capacity_ah,
    });
    spec.duration_s = Some(120.0);
    spec.dt_s = 10.0;
    check(simulate(&mut st, &spec));
}

/// A TOML parameter set: parse, validate, and a short charge when it loads.
pub fn toml_cell(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match CellParameters::from_toml_str(text, "fuzz.toml") {
        Ok(p) => short_charge(p),
        Err(e) => assert!(!e.to_string().is_empty()),
    }
}

/// A PyBaMM export: map, validate, and a short charge when it maps.
pub fn pybamm_json(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match crate::params::pybamm::from_pybamm_json(text, "fuzz.json") {
        Ok(p) => short_charge(p),
        Err(e) => assert!(!e.to_string().is_empty()),
    }
}

/// A BPX file: read, validate, and a short charge when it maps; a set that maps is written
/// back as BPX and must read again.
pub fn bpx_json(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match crate::params::bpx::from_bpx_json(text, "fuzz.json") {
        Ok(p) => {
            if let Ok(out) = crate::params::bpx::to_bpx_json(&p) {
                if let Err(e) = crate::params::bpx::from_bpx_json(&out, "fuzz-again.json") {
                    panic!("a set read from BPX, written back, does not read again: {e}");
                }
            }
            short_charge(p)
        }
        Err(e) => assert!(!e.to_string().is_empty()),
    }
}

/// A profile CSV: parse, then run it (at most 2 h of it) open loop, with the surface
/// temperature as an input where the profile has one.
pub fn profile_csv(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let prof = match Profile::parse(text) {
        Ok(p) => p,
        Err(e) => {
            assert!(!e.is_empty());
            return;
        }
    };
    let measured = prof.surface_temperature_k.is_some();
    let t0 = prof.surface_temperature_k.as_ref().map(|t| t[0]);
    let mode = if measured {
        ThermalMode::MeasuredSurface
    } else {
        ThermalMode::TwoNode
    };
    let Ok(model) = Model::new(CellParameters::vtc5a(), GridSpec::paper(), mode) else {
        return;
    };
    let mut st = Stepper::new(model);
    let mut spec = SimulationSpec::new(Protocol::Profile(prof));
    spec.duration_s = Some(7200.0);
    spec.dt_s = 10.0;
    spec.initial_temperature_k = t0;
    check(simulate(&mut st, &spec));
}

/// Reads settings from bytes: each number is either raw bits (any f64: NaN, inf, 1e308,
/// subnormals) or a value near the useful range, so that both refusals and real runs are hit.
struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    fn byte(&mut self) -> u8 {
        let b = self.data.get(self.pos).copied().unwrap_or(0);
        self.pos += 1;
        b
    }

    /// A number: raw bits (1 in 4), a special value, or `lo + (hi − lo)·u16/65535`.
    fn num(&mut self, lo: f64, hi: f64) -> f64 {
        match self.byte() % 8 {
            0 | 1 => {
                let mut b = [0u8; 8];
                b.iter_mut().for_each(|x| *x = self.byte());
                f64::from_le_bytes(b)
            }
            2 => [
                0.0,
                -0.0,
                -1.0,
                1e308,
                -1e308,
                f64::NAN,
                f64::INFINITY,
                1e-300,
            ][self.byte() as usize % 8],
            _ => {
                let u = u16::from_le_bytes([self.byte(), self.byte()]) as f64 / 65535.0;
                lo + (hi - lo) * u
            }
        }
    }

    fn option(&mut self, lo: f64, hi: f64) -> Option<f64> {
        (self.byte() % 3 != 0).then(|| self.num(lo, hi))
    }
}

/// A scenario of settings, as the CLI's `simulate` flags and Python's `simulate` reach the
/// library: SOC window, ambient, R_out, protocol (CC, CCCV, a two-row profile), stop rules,
/// interval, grid, thermal mode, cell capacity.
pub fn scenario(data: &[u8]) {
    let mut r = Reader { data, pos: 0 };
    let mut p = CellParameters::vtc5a();
    if r.byte() % 4 == 0 {
        p.capacity.capacity_ah = r.num(0.5, 5.0);
    }
    let grid = match r.byte() % 4 {
        0 => GridSpec::tum(),
        1 => GridSpec::converged(),
        2 => GridSpec::paper(),
        _ => GridSpec::finite_volume(
            (r.byte() % 24) as usize,
            (r.byte() % 12) as usize,
            (r.byte() % 8) as usize,
            (r.byte() % 12) as usize,
        ),
    };
    let mode = match r.byte() % 3 {
        0 => ThermalMode::TwoNode,
        1 => ThermalMode::Isothermal,
        _ => ThermalMode::TwoNode,
    };
    let protocol = match r.byte() % 3 {
        0 => Protocol::ConstantCurrent {
            current_a: r.num(-20.0, 20.0),
        },
        1 => Protocol::Cccv {
            current_a: r.num(0.0, 20.0),
            voltage_v: r.num(3.5, 4.5),
        },
        _ => {
            let (a, b) = (r.num(-20.0, 20.0), r.num(-20.0, 20.0));
            let t1 = r.num(1.0, 3600.0);
            let text = format!("time_s,current_A\n0,{a}\n{t1},{b}\n");
            match Profile::parse(&text) {
                Ok(pr) => Protocol::Profile(pr),
                Err(_) => return,
            }
        }
    };
    let mut spec = SimulationSpec::new(protocol);
    spec.soc_start = r.num(0.0, 1.0);
    spec.ambient_k = r.num(-80.0, 160.0) + 273.15;
    spec.r_out_k_per_w = r.num(0.0, 20.0);
    spec.until_soc = r.option(0.0, 1.0);
    spec.until_voltage_v = r.option(3.0, 4.5);
    // the horizon is kept to 30 intervals for throughput (a closed loop costs ≈ 0.1 ms an
    // interval; long runs are the tests' and the other targets' work) unless the bytes ask
    // for a refusal
    spec.dt_s = r.num(1.0, 120.0);
    let d = r.option(0.0, 3600.0).unwrap_or(3600.0);
    spec.duration_s = Some(if spec.dt_s.is_finite() && d.is_finite() && d >= 0.0 {
        d.min(30.0 * spec.dt_s)
    } else {
        d
    });
    spec.cv_cutoff_c_rate = r.num(0.01, 0.2);
    let Ok(model) = Model::new(p, grid, mode) else {
        return;
    };
    let mut st = Stepper::new(model);
    check(simulate(&mut st, &spec));
}

/// A seeded mutation of `input` (the stable engine): byte flips, insertions of bytes and of
/// tokens that matter to these formats, deletions, duplications of a span.
pub fn mutate(input: &[u8], seed: u64) -> Vec<u8> {
    const TOKENS: &[&str] = &[
        "nan",
        "inf",
        "-inf",
        "1e308",
        "-1e308",
        "1e-300",
        "0",
        "-0",
        "-1",
        "\u{feff}",
        "\r\n",
        ",",
        "\n",
        "=",
        "[",
        "]",
        "{",
        "}",
        "\"",
        "null",
        "true",
        "#",
        "e",
        ".",
        "999999999999",
        "time_s",
        "current_A",
        "T_surf_C",
        "kind",
        "tables",
        "x",
        "y",
        "vary",
        "fixed",
    ];
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    let mut v = input.to_vec();
    for _ in 0..1 + next() % 4 {
        let at = if v.is_empty() {
            0
        } else {
            (next() % v.len() as u64) as usize
        };
        match next() % 6 {
            0 if !v.is_empty() => v[at] ^= 1 << (next() % 8),
            1 => v.insert(at, next() as u8),
            2 => {
                let t = TOKENS[(next() % TOKENS.len() as u64) as usize].as_bytes();
                v.splice(at..at, t.iter().copied());
            }
            3 if !v.is_empty() => {
                let end = (at + 1 + (next() % 16) as usize).min(v.len());
                v.drain(at..end);
            }
            4 if !v.is_empty() => {
                let end = (at + 1 + (next() % 64) as usize).min(v.len());
                let span: Vec<u8> = v[at..end].to_vec();
                v.splice(at..at, span);
            }
            _ => {
                // replace a number-like run with a token
                let t = TOKENS[(next() % 10) as usize].as_bytes();
                let mut end = at;
                while end < v.len() && (v[end].is_ascii_digit() || b".-+e".contains(&v[end])) {
                    end += 1;
                }
                v.splice(at..end, t.iter().copied());
            }
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutation_is_seeded_and_changes_input() {
        let a = mutate(b"time_s,current_A\n0,1\n1,2\n", 7);
        assert_eq!(a, mutate(b"time_s,current_A\n0,1\n1,2\n", 7));
        assert!((0..20).any(|s| mutate(b"abc", s) != b"abc"));
    }

    #[test]
    fn the_scenario_target_reaches_runs_and_refusals() {
        // all zero bytes: a valid TUM-grid run; a NaN soc: a refusal; neither panics
        scenario(&[0u8; 64]);
        scenario(&[0xff; 64]);
        toml_cell(CellParameters::vtc5a().to_toml_string().unwrap().as_bytes());
        profile_csv(b"time_s,current_A\n0,6\n600,6\n");
    }
}
