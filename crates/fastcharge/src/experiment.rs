//! Protocols as PyBaMM's experiment strings (issue 12): "Charge at 1C until 4.2 V",
//! "Hold at 4.2 V until C/50", "Rest for 10 minutes", "Discharge at 2 A for 30 minutes or
//! until 3 V", with "(1 minute period)" and "at 25oC" — parsed into steps and run one after
//! the other from the state the last one left.
//!
//! Sign convention: the words say the direction, as in PyBaMM ("Charge at 1 A" charges,
//! "Discharge at 1 A" discharges; PyBaMM's own current is then −1 A and +1 A, ours +1 A and
//! −1 A: fastcharge's current is > 0 charging). A negative magnitude ("Charge at −1 A") is
//! refused rather than read as its opposite.
//!
//! Supported: charge/discharge at a C-rate (1C, 0.5 C, C/3), A, mA, W or mW; hold at V or mV; rest;
//! "for" a duration (s/sec/second(s), m/min/minute(s), h/hr/hour(s), day(s)); "until" a
//! voltage (any step but a hold) or a current (a hold: A, mA or a C-rate); "or" between a
//! duration and a condition; "(N unit period)" for the record interval; "at T oC" (or °C) for
//! the ambient of the step. Refused, with the position in the string: drive cycles ("Run …"),
//! which this model does not run yet, and any other word. A power step holds I·U at the set
//! power at the end of every record interval (Newton on the one-step prediction).

use crate::error::{Error, Invalid};
use crate::integrate::{CellState, Stepper};
use crate::run::{Record, SimulationResult};
use crate::sim::{simulate_from, Protocol, SimulationSpec};

/// What a step drives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Drive {
    /// A current, A (> 0 charges), or a C-rate times the nominal capacity (signed).
    Current {
        amperes: f64,
    },
    CRate {
        c_rate: f64,
    },
    /// Hold the terminal voltage, V.
    Voltage {
        volts: f64,
    },
    /// Hold the terminal power, W (> 0 charges).
    Power {
        watts: f64,
    },
    Rest,
}

/// A current threshold: A, or a C-rate of the nominal capacity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CurrentThreshold {
    Amperes(f64),
    CRate(f64),
}

/// One step.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The string it was read from.
    pub text: String,
    pub drive: Drive,
    /// "for": the step's longest duration, s.
    pub duration_s: Option<f64>,
    /// "until … V": the voltage that ends the step.
    pub until_voltage_v: Option<f64>,
    /// "until … A | C/…": the (magnitude of the) current that ends a hold.
    pub until_current: Option<CurrentThreshold>,
    /// "(… period)": the record interval, s.
    pub period_s: Option<f64>,
    /// "at … oC": the ambient of the step, K.
    pub ambient_k: Option<f64>,
}

/// A sequence of steps.
#[derive(Clone, Debug, PartialEq)]
pub struct Experiment {
    pub steps: Vec<Step>,
}

/// A scanned token: lower-cased text and its byte position in the string.
#[derive(Clone, Debug)]
struct Token {
    text: String,
    at: usize,
}

/// Splits into words, numbers and brackets: "4.2V" → "4.2", "v"; "C/20" → "c/20"; "25oC" →
/// "25", "oc".
fn tokens(s: &str) -> Vec<Token> {
    let mut out: Vec<Token> = Vec::new();
    let b: Vec<(usize, char)> = s.char_indices().collect();
    let mut i = 0;
    while i < b.len() {
        let (at, c) = b[i];
        if c.is_whitespace() {
            i += 1;
            continue;
        }
        if c == '(' || c == ')' {
            out.push(Token {
                text: c.to_string(),
                at,
            });
            i += 1;
            continue;
        }
        if c.is_ascii_digit() || c == '.' || c == '-' || c == '+' || c == '−' {
            // [sign] digits [. digits] [e [sign] digits]
            let mut j = i + 1;
            let digit = |j: usize| j < b.len() && (b[j].1.is_ascii_digit() || b[j].1 == '.');
            while digit(j) {
                j += 1;
            }
            if j < b.len() && (b[j].1 == 'e' || b[j].1 == 'E') {
                let mut e = j + 1;
                if e < b.len() && (b[e].1 == '-' || b[e].1 == '+') {
                    e += 1;
                }
                if e < b.len() && b[e].1.is_ascii_digit() {
                    j = e;
                    while j < b.len() && b[j].1.is_ascii_digit() {
                        j += 1;
                    }
                }
            }
            let end = b.get(j).map_or(s.len(), |x| x.0);
            out.push(Token {
                text: s[at..end].replace('−', "-").to_lowercase(),
                at,
            });
            i = j;
            continue;
        }
        let mut j = i + 1;
        while j < b.len() && !b[j].1.is_whitespace() && b[j].1 != '(' && b[j].1 != ')' {
            j += 1;
        }
        let end = b.get(j).map_or(s.len(), |x| x.0);
        out.push(Token {
            text: s[at..end].to_lowercase(),
            at,
        });
        i = j;
    }
    out
}

/// A refusal of the string `k` at byte `at`.
fn refuse(k: usize, s: &str, at: usize, allowed: &str) -> Invalid {
    let word: String = s[at.min(s.len())..]
        .split_whitespace()
        .next()
        .unwrap_or("(end)")
        .to_string();
    Invalid::new(
        format!("experiment[{k}] {s:?} at position {}", at + 1),
        word,
        allowed,
    )
}

struct Parser<'a> {
    k: usize,
    s: &'a str,
    t: Vec<Token>,
    i: usize,
}

/// A quantity: a value and its unit (lower case).
struct Quantity {
    value: f64,
    unit: String,
    at: usize,
    /// Where the unit starts.
    unit_at: usize,
}

impl Parser<'_> {
    fn peek(&self) -> Option<&str> {
        self.t.get(self.i).map(|t| t.text.as_str())
    }

    fn at(&self) -> usize {
        self.t.get(self.i).map_or(self.s.len(), |t| t.at)
    }

    fn expect(&mut self, word: &str, allowed: &str) -> Result<(), Invalid> {
        if self.peek() == Some(word) {
            self.i += 1;
            Ok(())
        } else {
            Err(refuse(self.k, self.s, self.at(), allowed))
        }
    }

    /// A number and its unit: "1c", "c/20", "0.5 c", "4.2 v", "200 ma", "10 minutes", "25 oc".
    fn quantity(&mut self, allowed: &str) -> Result<Quantity, Invalid> {
        let at = self.at();
        let Some(first) = self.peek().map(str::to_string) else {
            return Err(refuse(self.k, self.s, at, allowed));
        };
        // C/n
        if let Some(d) = first.strip_prefix("c/") {
            let n: f64 = d.parse().map_err(|_| refuse(self.k, self.s, at, allowed))?;
            self.i += 1;
            return Ok(Quantity {
                value: 1.0 / n,
                unit: "c".into(),
                at,
                unit_at: at,
            });
        }
        let value: f64 = first
            .parse()
            .map_err(|_| refuse(self.k, self.s, at, allowed))?;
        self.i += 1;
        let unit_at = self.at();
        let unit = self
            .peek()
            .map(str::to_string)
            .ok_or_else(|| refuse(self.k, self.s, unit_at, allowed))?;
        self.i += 1;
        Ok(Quantity {
            value,
            unit,
            at,
            unit_at,
        })
    }
}

fn seconds(unit: &str) -> Option<f64> {
    Some(match unit {
        "s" | "sec" | "secs" | "second" | "seconds" => 1.0,
        "m" | "min" | "mins" | "minute" | "minutes" => 60.0,
        "h" | "hr" | "hrs" | "hour" | "hours" => 3600.0,
        "day" | "days" => 86400.0,
        _ => return None,
    })
}

const DURATION: &str = "a duration: N seconds, minutes, hours or days";

impl Experiment {
    /// Reads the steps; a string that cannot be read is refused naming its index, the
    /// position (1-based) and what would be accepted there.
    pub fn parse<S: AsRef<str>>(strings: &[S]) -> Result<Self, Invalid> {
        if strings.is_empty() {
            return Err(Invalid::new("experiment", "no step", "at least one step"));
        }
        let steps = strings
            .iter()
            .enumerate()
            .map(|(k, s)| parse_step(k, s.as_ref()))
            .collect::<Result<_, _>>()?;
        Ok(Self { steps })
    }

    /// The steps `n` times over (PyBaMM's `[...] * n`).
    pub fn repeated(&self, n: usize) -> Self {
        let mut steps = Vec::with_capacity(self.steps.len() * n);
        for _ in 0..n {
            steps.extend(self.steps.iter().cloned());
        }
        Self { steps }
    }
}

fn parse_step(k: usize, s: &str) -> Result<Step, Invalid> {
    let mut p = Parser {
        k,
        s,
        t: tokens(s),
        i: 0,
    };
    let verbs = "Charge, Discharge, Hold or Rest";
    let verb = p
        .peek()
        .map(str::to_string)
        .ok_or_else(|| refuse(k, s, 0, verbs))?;
    p.i += 1;
    let drive = match verb.as_str() {
        "charge" | "discharge" => {
            p.expect("at", "at")?;
            let q = p.quantity("a current or power: N C, C/N, N A, N mA, N W or N mW")?;
            let sign = if verb == "charge" { 1.0 } else { -1.0 };
            if !(q.value.is_finite() && q.value > 0.0) {
                return Err(refuse(
                    k,
                    s,
                    q.at,
                    "a positive magnitude (the verb gives the direction)",
                ));
            }
            match q.unit.as_str() {
                "c" => Drive::CRate {
                    c_rate: sign * q.value,
                },
                "a" => Drive::Current {
                    amperes: sign * q.value,
                },
                "ma" => Drive::Current {
                    amperes: sign * q.value * 1e-3,
                },
                "w" => Drive::Power {
                    watts: sign * q.value,
                },
                "mw" => Drive::Power {
                    watts: sign * q.value * 1e-3,
                },
                _ => {
                    return Err(refuse(
                        k,
                        s,
                        q.unit_at,
                        "a current or power: N C, C/N, N A, N mA, N W or N mW",
                    ))
                }
            }
        }
        "hold" => {
            p.expect("at", "at")?;
            let q = p.quantity("a voltage: N V or N mV")?;
            let v = match q.unit.as_str() {
                "v" => q.value,
                "mv" => q.value * 1e-3,
                _ => return Err(refuse(k, s, q.at, "a voltage: N V or N mV")),
            };
            if !(v.is_finite() && v > 0.0) {
                return Err(refuse(k, s, q.at, "a positive voltage"));
            }
            Drive::Voltage { volts: v }
        }
        "rest" => Drive::Rest,
        "run" => {
            return Err(refuse(
                k,
                s,
                0,
                "Charge, Discharge, Hold or Rest (drive cycles are not supported yet)",
            ))
        }
        _ => return Err(refuse(k, s, 0, verbs)),
    };
    let mut step = Step {
        text: s.to_string(),
        drive,
        duration_s: None,
        until_voltage_v: None,
        until_current: None,
        period_s: None,
        ambient_k: None,
    };
    let clauses = "for, until, or, (… period) or at … oC";
    while let Some(w) = p.peek().map(str::to_string) {
        let at = p.at();
        p.i += 1;
        match w.as_str() {
            "or" => {}
            "for" => {
                let q = p.quantity(DURATION)?;
                let f = seconds(&q.unit).ok_or_else(|| refuse(k, s, q.unit_at, DURATION))?;
                if step.duration_s.is_some() || !(q.value > 0.0 && q.value.is_finite()) {
                    return Err(refuse(k, s, q.at, "one positive duration"));
                }
                step.duration_s = Some(q.value * f);
            }
            "until" => {
                let q =
                    p.quantity("a voltage (N V, N mV) or, for a hold, a current (N A, N mA, C/N)")?;
                match (q.unit.as_str(), step.drive) {
                    ("v" | "mv", Drive::Voltage { .. }) => {
                        return Err(refuse(k, s, q.at, "a current for a hold (N A, N mA, C/N)"))
                    }
                    ("v", _) => step.until_voltage_v = Some(q.value),
                    ("mv", _) => step.until_voltage_v = Some(q.value * 1e-3),
                    ("a" | "ma" | "c", Drive::Voltage { .. }) => {
                        let m = if q.unit == "ma" { 1e-3 } else { 1.0 };
                        if !(q.value > 0.0 && q.value.is_finite()) {
                            return Err(refuse(k, s, q.at, "a positive current"));
                        }
                        step.until_current = Some(if q.unit == "c" {
                            CurrentThreshold::CRate(q.value)
                        } else {
                            CurrentThreshold::Amperes(q.value * m)
                        });
                    }
                    ("a" | "ma" | "c", _) => {
                        return Err(refuse(k, s, q.at, "a voltage (a current ends only a hold)"))
                    }
                    _ => {
                        return Err(refuse(
                            k,
                            s,
                            q.at,
                            "a voltage (N V, N mV) or, for a hold, a current (N A, N mA, C/N)",
                        ))
                    }
                }
            }
            "(" => {
                let q = p.quantity(DURATION)?;
                let f = seconds(&q.unit).ok_or_else(|| refuse(k, s, q.unit_at, DURATION))?;
                p.expect("period", "period")?;
                p.expect(")", ")")?;
                step.period_s = Some(q.value * f);
            }
            "at" => {
                let q = p.quantity("a temperature: N oC")?;
                if !matches!(q.unit.as_str(), "oc" | "°c" | "degc") {
                    return Err(refuse(k, s, q.unit_at, "a temperature: N oC"));
                }
                step.ambient_k = Some(q.value + 273.15);
            }
            _ => return Err(refuse(k, s, at, clauses)),
        }
    }
    let ends =
        step.duration_s.is_some() || step.until_voltage_v.is_some() || step.until_current.is_some();
    if !ends {
        return Err(refuse(
            k,
            s,
            s.len(),
            "an end: for a duration or until a condition",
        ));
    }
    if matches!(step.drive, Drive::Rest) && step.until_voltage_v.is_some() {
        return Err(refuse(
            k,
            s,
            s.len(),
            "a rest ends after a duration (for …)",
        ));
    }
    Ok(step)
}

/// How one step ran.
#[derive(Clone, Debug)]
pub struct StepOutcome {
    pub text: String,
    /// Time at the step's start, s from the experiment's start.
    pub start_s: f64,
    pub result: SimulationResult,
}

/// The environment of an experiment (what a step's "at … oC" overrides).
#[derive(Clone, Copy, Debug)]
pub struct Conditions {
    pub ambient_k: f64,
    pub r_out_k_per_w: f64,
    /// Record interval, s (a step's period overrides it).
    pub dt_s: f64,
}

/// Runs the steps from `state` one after another (each from the state the last left).
pub fn run(
    stepper: &mut Stepper,
    state: &mut CellState,
    experiment: &Experiment,
    env: &Conditions,
) -> Result<Vec<StepOutcome>, Error> {
    let nominal = stepper.model.params.capacity.nominal_capacity_ah;
    let mut out: Vec<StepOutcome> = Vec::with_capacity(experiment.steps.len());
    let mut t = 0.0;
    for (k, step) in experiment.steps.iter().enumerate() {
        if let Drive::Power { watts } = step.drive {
            let r = run_power(stepper, state, step, watts, env).map_err(|e| named(k, step, e))?;
            let end = r.records.last().map_or(0.0, |x| x.time_s);
            out.push(StepOutcome {
                text: step.text.clone(),
                start_s: t,
                result: r,
            });
            t += end;
            continue;
        }
        let protocol = match step.drive {
            Drive::Current { amperes } => Protocol::ConstantCurrent { current_a: amperes },
            Drive::CRate { c_rate } => Protocol::ConstantCurrent {
                current_a: c_rate * nominal,
            },
            Drive::Rest => Protocol::ConstantCurrent { current_a: 0.0 },
            Drive::Power { .. } => unreachable!("run above"),
            // the hold's current is bounded at 10C (the CCCV controller's CC phase)
            Drive::Voltage { volts } => Protocol::Cccv {
                current_a: 10.0 * nominal,
                voltage_v: volts,
            },
        };
        let mut spec = SimulationSpec::new(protocol);
        spec.cccv_current_is_bound = matches!(step.drive, Drive::Voltage { .. });
        spec.ambient_k = step.ambient_k.unwrap_or(env.ambient_k);
        spec.r_out_k_per_w = env.r_out_k_per_w;
        // the period only samples the output (PyBaMM's meaning): the step runs at the
        // experiment's interval, so its ends land where they would without it
        spec.dt_s = env.dt_s;
        spec.duration_s = step.duration_s;
        spec.until_voltage_v = step.until_voltage_v;
        if let Some(c) = step.until_current {
            spec.cv_cutoff_c_rate = match c {
                CurrentThreshold::Amperes(a) => a / nominal,
                CurrentThreshold::CRate(r) => r,
            };
        } else if matches!(step.drive, Drive::Voltage { .. }) {
            // a hold without a current end runs its duration (the smallest cut-off allowed)
            spec.cv_cutoff_c_rate = 1e-4;
        }
        let at = |e: Error| -> Error {
            match e {
                Error::Invalid(i) => Error::Invalid(Invalid::new(
                    format!("experiment[{k}] {:?}: {}", step.text, i.field),
                    i.value,
                    i.allowed,
                )),
                other => other,
            }
        };
        let r = simulate_from(stepper, state, &spec, &mut || false)
            .map_err(at)
            .and_then(|r| r.checked())
            .map_err(|e| match e {
                // already named by `at`
                Error::Invalid(i) => Error::Invalid(i),
                e => named(k, step, e),
            })?;
        let r = match step.period_s {
            Some(p) => thinned(r, p),
            None => r,
        };
        let end = r.records.last().map_or(0.0, |x| x.time_s);
        out.push(StepOutcome {
            text: step.text.clone(),
            start_s: t,
            result: r,
        });
        t += end;
    }
    Ok(out)
}

/// A model error of step `k`, named with the step (the step's own settings are named by
/// their field already).
fn named(k: usize, step: &Step, e: Error) -> Error {
    match e {
        e @ (Error::Invalid(_) | Error::Step { .. }) => e,
        e => Error::Step {
            index: k,
            text: step.text.clone(),
            source: Box::new(e),
        },
    }
}

/// The records at least `period_s` apart (the first and the last kept).
fn thinned(r: SimulationResult, period_s: f64) -> SimulationResult {
    let n = r.records.len();
    let mut keep = Vec::with_capacity(n);
    let mut next = f64::NEG_INFINITY;
    for (k, q) in r.records.iter().enumerate() {
        if q.time_s >= next - 1e-9 || k + 1 == n {
            keep.push(*q);
            next = q.time_s + period_s;
        }
    }
    SimulationResult { records: keep, ..r }
}

/// A constant-power step: the closed loop with [`crate::control::power::ConstantPower`] on
/// the plant's own prediction model, ended by the step's voltage (the cell's limit in the
/// step's direction when it gives none) or its duration.
fn run_power(
    stepper: &mut Stepper,
    state: &mut CellState,
    step: &Step,
    watts: f64,
    env: &Conditions,
) -> Result<SimulationResult, Error> {
    use crate::closed_loop::{run_from, ClosedLoopSpec, Environment, NO_SOC_TARGET};
    use crate::run::EndReason;
    let lim = stepper.model.params.limits.clone();
    let charge = watts >= 0.0;
    let v_end = step.until_voltage_v.unwrap_or(if charge {
        lim.max_voltage_v
    } else {
        lim.min_voltage_v
    });
    let mut ctl =
        crate::control::power::ConstantPower::new(watts, env.r_out_k_per_w, stepper.clone())?;
    let cl = ClosedLoopSpec {
        environment: Environment::constant(step.ambient_k.unwrap_or(env.ambient_k)),
        soc_target: NO_SOC_TARGET,
        dt_s: env.dt_s,
        max_duration_s: step.duration_s.unwrap_or(crate::sim::DEFAULT_HORIZON_S),
        initial_action: crate::control::Action {
            current_a: 0.0,
            r_out_k_per_w: env.r_out_k_per_w,
        },
    };
    let r = run_from(stepper, state, &mut ctl, &cl, &mut |r| {
        let v = r.outputs.voltage_v;
        let reached = if charge { v >= v_end } else { v <= v_end };
        (r.time_s > 0.0 && reached).then_some(EndReason::VoltageLimit { voltage_v: v })
    })?;
    let r = r.checked()?;
    Ok(match step.period_s {
        Some(p) => thinned(r, p),
        None => r,
    })
}

/// The step (index into `steps`) of each record of [`combined`]'s run.
pub fn record_steps(steps: &[StepOutcome]) -> Vec<usize> {
    let mut out = Vec::new();
    for (k, s) in steps.iter().enumerate() {
        let skip = usize::from(k > 0);
        out.extend(std::iter::repeat_n(
            k,
            s.result.records.len().saturating_sub(skip),
        ));
    }
    out
}

/// The steps' records as one run (times from the experiment's start; each later step's
/// first record, the previous one's last, once), ending as the last step ended.
pub fn combined(steps: &[StepOutcome]) -> Option<SimulationResult> {
    let last = steps.last()?;
    let mut records: Vec<Record> = Vec::new();
    for (k, s) in steps.iter().enumerate() {
        let skip = usize::from(k > 0);
        records.extend(s.result.records.iter().skip(skip).map(|r| Record {
            time_s: r.time_s + s.start_s,
            ..*r
        }));
    }
    Some(SimulationResult::new(records, last.result.end.clone()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(s: &str) -> Step {
        Experiment::parse(&[s]).unwrap().steps.remove(0)
    }

    /// PyBaMM's documented strings and what they mean here (current > 0 charges).
    #[test]
    fn strings_pybamm_accepts_mean_the_same() {
        let table: [(&str, Drive, Option<f64>, Option<f64>); 16] = [
            (
                "Discharge at 1W for 0.5 hours",
                Drive::Power { watts: -1.0 },
                Some(1800.0),
                None,
            ),
            (
                "Charge at 200mW for 45 minutes",
                Drive::Power { watts: 0.2 },
                Some(2700.0),
                None,
            ),
            (
                "Discharge at 1C for 0.5 hours",
                Drive::CRate { c_rate: -1.0 },
                Some(1800.0),
                None,
            ),
            (
                "Discharge at C/20 for 0.5 hours",
                Drive::CRate { c_rate: -0.05 },
                Some(1800.0),
                None,
            ),
            (
                "Charge at 0.5 C for 45 minutes",
                Drive::CRate { c_rate: 0.5 },
                Some(2700.0),
                None,
            ),
            (
                "Discharge at 1 A for 0.5 hours",
                Drive::Current { amperes: -1.0 },
                Some(1800.0),
                None,
            ),
            (
                "Charge at 200 mA for 45 minutes",
                Drive::Current { amperes: 0.2 },
                Some(2700.0),
                None,
            ),
            (
                "Charge at 200mA for 45 minutes (1 minute period)",
                Drive::Current { amperes: 0.2 },
                Some(2700.0),
                None,
            ),
            (
                "Rest for 10 minutes (5 minute period)",
                Drive::Rest,
                Some(600.0),
                None,
            ),
            (
                "Hold at 1V for 20 seconds",
                Drive::Voltage { volts: 1.0 },
                Some(20.0),
                None,
            ),
            (
                "Charge at 1 C until 4.1V",
                Drive::CRate { c_rate: 1.0 },
                None,
                Some(4.1),
            ),
            (
                "Hold at 4.1 V until 50mA",
                Drive::Voltage { volts: 4.1 },
                None,
                None,
            ),
            (
                "Hold at 3V until C/50",
                Drive::Voltage { volts: 3.0 },
                None,
                None,
            ),
            (
                "Discharge at C/3 for 2 hours or until 2.5 V",
                Drive::CRate { c_rate: -1.0 / 3.0 },
                Some(7200.0),
                Some(2.5),
            ),
            (
                "Charge at 6 A until 4200 mV",
                Drive::Current { amperes: 6.0 },
                None,
                Some(4.2),
            ),
            ("Rest for 1 hour at 25oC", Drive::Rest, Some(3600.0), None),
        ];
        for (s, drive, dur, v) in table {
            let st = one(s);
            assert_eq!(st.drive, drive, "{s}");
            assert_eq!(st.duration_s, dur, "{s}");
            assert_eq!(st.until_voltage_v, v, "{s}");
        }
        assert_eq!(
            one("Hold at 4.1 V until 50mA").until_current,
            Some(CurrentThreshold::Amperes(0.05))
        );
        assert_eq!(
            one("Hold at 3V until C/50").until_current,
            Some(CurrentThreshold::CRate(0.02))
        );
        assert_eq!(
            one("Rest for 10 minutes (5 minute period)").period_s,
            Some(300.0)
        );
        assert_eq!(one("Rest for 1 hour at 25oC").ambient_k, Some(298.15));
        let e = Experiment::parse(&["Charge at 1C until 4.2 V", "Rest for 1 hour"]).unwrap();
        assert_eq!(e.repeated(3).steps.len(), 6);
    }

    #[test]
    fn unsupported_words_are_refused_with_their_position() {
        for (s, pos, want) in [
            ("Charge at 6 A untl 4.2 V", 15, "until"),
            ("Charge at 5 kW until 4.2 V", 13, "N W or N mW"),
            ("Run US06 (A)", 1, "drive cycles"),
            ("Charge at -1 A until 4.2 V", 11, "positive magnitude"),
            ("Hold at 4.2 V", 14, "an end"),
            ("Hold at 4.2 V until 4.1 V", 21, "current for a hold"),
            ("Charge at 1C until 1 A", 20, "ends only a hold"),
            ("Rest for 10 fortnights", 13, "duration"),
            ("Jump at 1C for 1 hour", 1, "Charge, Discharge"),
            ("Rest for 1 hour at 25 K", 23, "temperature"),
        ] {
            let e = Experiment::parse(&["Rest for 1 s", s])
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(&format!("experiment[1] {s:?} at position {pos}")) && e.contains(want),
                "{s}: {e}"
            );
        }
        assert!(Experiment::parse::<&str>(&[]).is_err());
    }

    /// The built-in cell on the paper's grid at 20 % SOC and 25 °C.
    fn vtc5a_at_20_percent() -> (Stepper, CellState) {
        use crate::model::{grid::GridSpec, Model, ThermalMode};
        let m = Model::new(
            crate::CellParameters::vtc5a(),
            GridSpec::paper(),
            ThermalMode::TwoNode,
        )
        .unwrap();
        let st = Stepper::new(m);
        let x = st.initial_state(0.2, 298.15).unwrap();
        (st, x)
    }

    /// A step the model cannot start is named in the error with its index and text.
    #[test]
    fn a_failing_step_is_named() {
        let (mut st, mut x) = vtc5a_at_20_percent();
        let ex = Experiment::parse(&["Rest for 10 s", "Charge at 400 A for 10 s"]).unwrap();
        let env = Conditions {
            ambient_k: 298.15,
            r_out_k_per_w: 14.0,
            dt_s: 1.0,
        };
        let e = run(&mut st, &mut x, &ex, &env).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.starts_with("experiment[1] \"Charge at 400 A for 10 s\": "),
            "{msg}"
        );
        assert!(
            !e.is_input(),
            "a model that cannot go on, not a bad input: {msg}"
        );
    }

    /// A CCCV charge, a rest and a discharge written as steps run as the steps say.
    #[test]
    fn steps_run_in_order_from_the_state_the_last_left() {
        let (mut st, mut x) = vtc5a_at_20_percent();
        let ex = Experiment::parse(&[
            "Charge at 6 A until 4.2 V",
            "Hold at 4.2 V until 1 A",
            "Rest for 10 minutes (10 second period)",
            "Discharge at 1C for 5 minutes or until 2.5 V",
        ])
        .unwrap();
        let env = Conditions {
            ambient_k: 298.15,
            r_out_k_per_w: 14.0,
            dt_s: 1.0,
        };
        let r = run(&mut st, &mut x, &ex, &env).unwrap();
        let last = |k: usize| *r[k].result.records.last().unwrap();
        assert!((last(0).outputs.voltage_v - 4.2).abs() < 2e-3 && last(0).current_a == 6.0);
        assert!((last(1).outputs.voltage_v - 4.2).abs() < 1e-3 && last(1).current_a <= 1.0 + 1e-9);
        let rest = &r[2].result.records;
        assert!((rest.last().unwrap().time_s - 600.0).abs() < 1e-9 && rest.len() == 61);
        assert!(rest.iter().all(|q| q.current_a == 0.0));
        assert!(rest.last().unwrap().outputs.voltage_v < rest[0].outputs.voltage_v);
        let d = last(3);
        assert!((d.time_s - 300.0).abs() < 1e-9 && (d.current_a + 2.5).abs() < 1e-12);
        // constant power: I·U at the set power at every record after the first
        let p = Experiment::parse(&[
            "Discharge at 8 W for 2 minutes",
            "Charge at 10 W until 4.1 V",
        ])
        .unwrap();
        let rp = run(&mut st, &mut x, &p, &env).unwrap();
        for (k, watts) in [(0, -8.0), (1, 10.0)] {
            let recs = &rp[k].result.records;
            assert!(recs.len() > 10, "{}", rp[k].text);
            for q in &recs[1..] {
                let w = q.current_a * q.outputs.voltage_v;
                assert!(
                    (w - watts).abs() < 1e-3 * watts.abs(),
                    "{}: {w} W at {} s",
                    rp[k].text,
                    q.time_s
                );
            }
        }
        assert!((rp[0].result.records.last().unwrap().time_s - 120.0).abs() < 1e-9);
        assert!(rp[1].result.records.last().unwrap().outputs.voltage_v >= 4.1);
        // one table: times increase through the steps, each step starts where the last ended
        let c = combined(&r).unwrap();
        assert!(c.records.windows(2).all(|w| w[1].time_s > w[0].time_s));
        assert!((r[3].start_s - (r[2].start_s + 600.0)).abs() < 1e-9);
    }
}
