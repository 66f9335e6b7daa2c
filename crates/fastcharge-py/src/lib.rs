//! `fastcharge._core`: the Python bindings. The pure-Python package `fastcharge` wraps these
//! in numpy-backed results; see `python/fastcharge/__init__.py` and the type stubs.
//!
//! Errors become `ValueError` (bad input: the message names the field, value and range) or
//! `RuntimeError` (the model cannot continue: stoichiometry, electrolyte, solver).

use fastcharge::closed_loop::{run_observed, ClosedLoopSpec, Environment};
use fastcharge::columns::COLUMNS;
use fastcharge::control::cccv::Cccv;
use fastcharge::control::mpc::{Mpc, MpcMode, MpcSettings};
use fastcharge::control::pid::{ParallelPid, PidSettings};
use fastcharge::control::{Action, Controller, Limits};
use fastcharge::error::{count_in_range, in_range};
use fastcharge::model::{Inputs, ModelError};
use fastcharge::profile::Profile;
use fastcharge::sim::{
    simulate_interruptible, EndReason, Protocol, Record, SimulationResult, SimulationSpec,
};
use fastcharge::{
    CellParameters, CellState, Error, GridSpec, Invalid, Model, Stepper, ThermalMode,
};
use pyo3::exceptions::{PyKeyboardInterrupt, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The library's error as a Python exception, by variant: the caller's bad value or file →
/// `ValueError`, a model that cannot go on → `RuntimeError` (an interrupted run ends with
/// `EndReason::Interrupted`, raised as `KeyboardInterrupt` by `SignalCheck::finish`).
fn py_error(e: Error) -> PyErr {
    if e.is_input() {
        PyValueError::new_err(e.to_string())
    } else {
        PyRuntimeError::new_err(e.to_string())
    }
}

fn model_error(e: ModelError) -> PyErr {
    py_error(Error::Model(e))
}

fn invalid(e: Invalid) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// Asks Python, every `every`-th call, whether a signal (Ctrl-C) is pending; remembers the
/// exception it raised. Used from inside `detach` (the GIL is taken back for the check).
struct SignalCheck {
    calls: u64,
    every: u64,
    raised: Option<PyErr>,
}

impl SignalCheck {
    fn new(every: u64) -> Self {
        Self {
            calls: 0,
            every,
            raised: None,
        }
    }

    fn interrupted(&mut self) -> bool {
        self.calls += 1;
        if self.raised.is_none() && self.calls % self.every == 0 {
            if let Err(e) = Python::attach(|py| py.check_signals()) {
                self.raised = Some(e);
            }
        }
        self.raised.is_some()
    }

    /// The run's result, or the exception the signal handler raised.
    fn finish(self, r: Result<SimulationResult, Error>) -> PyResult<SimulationResult> {
        if let Some(e) = self.raised {
            return Err(e);
        }
        let r = r.map_err(py_error)?;
        if r.end == EndReason::Interrupted {
            return Err(PyKeyboardInterrupt::new_err("interrupted"));
        }
        r.checked().map_err(py_error)
    }
}

/// A cell parameter set. Fields are addressed by their dotted TOML path with the unit in the
/// name, e.g. `"negative.thickness_m"`, `"thermal.r_in_k_per_w"`, `"ageing.capacity_fraction"`.
#[pyclass(name = "Parameters", module = "fastcharge")]
#[derive(Clone)]
struct PyParameters {
    inner: CellParameters,
}

#[pymethods]
impl PyParameters {
    /// The built-in Sony/Murata US18650VTC5A set (Wassiliadis et al. 2022).
    #[staticmethod]
    fn vtc5a() -> Self {
        Self {
            inner: CellParameters::vtc5a(),
        }
    }

    /// Loads and validates a TOML file.
    #[staticmethod]
    fn from_toml(path: &str) -> PyResult<Self> {
        CellParameters::load(std::path::Path::new(path))
            .map(|inner| Self { inner })
            .map_err(value_error)
    }

    /// Parses and validates TOML text.
    #[staticmethod]
    fn from_toml_str(text: &str) -> PyResult<Self> {
        CellParameters::from_toml_str(text, "<string>")
            .map(|inner| Self { inner })
            .map_err(value_error)
    }

    /// Maps a PyBaMM parameter-set export (JSON: numbers, and functions as tables; the format of
    /// `fastcharge.export_pybamm`). Refuses, naming the parameter, what cannot be mapped.
    #[staticmethod]
    fn from_pybamm_json(path: &str) -> PyResult<Self> {
        fastcharge::params::pybamm::load_pybamm(std::path::Path::new(path))
            .map(|inner| Self { inner })
            .map_err(value_error)
    }

    /// As `from_pybamm_json`, from the JSON text.
    #[staticmethod]
    fn from_pybamm_json_str(text: &str) -> PyResult<Self> {
        fastcharge::params::pybamm::from_pybamm_json(text, "<string>")
            .map(|inner| Self { inner })
            .map_err(value_error)
    }

    /// Reads a BPX file (the Battery Parameter eXchange format, JSON; SPMe/DFN content, v0.x
    /// and v1.x). Refuses, naming the BPX field, what the model has not (blended electrodes,
    /// hysteresis, a degraded state).
    #[staticmethod]
    fn from_bpx(path: &str) -> PyResult<Self> {
        fastcharge::params::bpx::load_bpx(std::path::Path::new(path))
            .map(|inner| Self { inner })
            .map_err(value_error)
    }

    /// As `from_bpx`, from the JSON text.
    #[staticmethod]
    fn from_bpx_str(text: &str) -> PyResult<Self> {
        fastcharge::params::bpx::from_bpx_json(text, "<string>")
            .map(|inner| Self { inner })
            .map_err(value_error)
    }

    /// The set as BPX JSON text (v1.1; what BPX has no field for is under `User-defined`
    /// with names starting "fastcharge: ", so that `from_bpx_str` gives the same set back).
    fn to_bpx(&self) -> PyResult<String> {
        fastcharge::params::bpx::to_bpx_json(&self.inner).map_err(value_error)
    }

    /// The set as TOML text (round trip exact).
    fn to_toml(&self) -> PyResult<String> {
        self.inner.to_toml_string().map_err(value_error)
    }

    /// The value at a dotted path (numbers, strings, lists, tables as dicts).
    fn get<'py>(&self, py: Python<'py>, field: &str) -> PyResult<Bound<'py, PyAny>> {
        let v = serde_json::to_value(&self.inner).map_err(value_error)?;
        let mut cur = &v;
        for part in field.split('.') {
            cur = cur.get(part).ok_or_else(|| {
                PyValueError::new_err(format!("parameter {field:?}: no such field"))
            })?;
        }
        json_to_py(py, cur)
    }

    /// Sets a numeric field and re-validates the whole set (the error names field, value and
    /// allowed range; the set is unchanged on error).
    fn set(&mut self, field: &str, value: f64) -> PyResult<()> {
        if !value.is_finite() {
            return Err(invalid(Invalid::number(
                format!("parameter {field}"),
                value,
                "a finite number (each field's range is checked on set)",
            )));
        }
        let mut v = serde_json::to_value(&self.inner).map_err(value_error)?;
        let mut cur = &mut v;
        for part in field.split('.') {
            cur = cur.get_mut(part).ok_or_else(|| {
                PyValueError::new_err(format!("parameter {field:?}: no such field"))
            })?;
        }
        if !cur.is_number() {
            return Err(PyValueError::new_err(format!(
                "parameter {field:?} is not a number (set the whole set through TOML)"
            )));
        }
        *cur = serde_json::Value::from(value);
        let p: CellParameters = serde_json::from_value(v)
            .map_err(|e| PyValueError::new_err(format!("parameter {field}: value {value}: {e}")))?;
        // the check may name another field (a range set by two fields, a derived quantity):
        // say which value was set as well
        p.validate().map_err(|e| {
            PyValueError::new_err(format!(
                "parameter {field} = {}: the set would not be valid: {e}",
                fastcharge::error::num(value)
            ))
        })?;
        self.inner = p;
        Ok(())
    }

    /// Dotted paths of every numeric field.
    fn fields(&self) -> PyResult<Vec<String>> {
        let v = serde_json::to_value(&self.inner).map_err(value_error)?;
        let mut out = vec![];
        collect_numeric(&v, String::new(), &mut out);
        Ok(out)
    }

    /// Usable capacity of the (possibly aged) cell in A h.
    #[getter]
    fn usable_capacity_ah(&self) -> f64 {
        self.inner.usable_capacity_ah()
    }

    /// Side reactions on the anode: "none", "sei", "plating" or "sei,plating" (the
    /// kinetics are the set's `side_reactions.sei` and `.plating` tables).
    #[getter]
    fn get_side_reactions(&self) -> String {
        self.inner.side_reactions.enabled.to_string()
    }

    #[setter]
    fn set_side_reactions(&mut self, value: &str) -> PyResult<()> {
        self.inner.side_reactions.enabled =
            fastcharge::params::SideReactionSet::parse(value).map_err(PyValueError::new_err)?;
        Ok(())
    }

    /// Where the side reactions take their potential: "distributed" (the x-average of the
    /// local rates across the anode, PyBaMM's SPMe), "x_average" or "separator".
    #[getter]
    fn get_side_potential(&self) -> String {
        self.inner.side_reactions.potential.name().into()
    }

    #[setter]
    fn set_side_potential(&mut self, value: &str) -> PyResult<()> {
        self.inner.side_reactions.potential = parse_side_potential(value)?;
        Ok(())
    }

    fn __repr__(&self) -> String {
        format!(
            "Parameters({:?}, capacity {:.4} A h)",
            self.inner.name,
            self.inner.usable_capacity_ah()
        )
    }
}

fn collect_numeric(v: &serde_json::Value, prefix: String, out: &mut Vec<String>) {
    if let serde_json::Value::Object(m) = v {
        for (k, x) in m {
            let p = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            if x.is_number() {
                out.push(p);
            } else {
                collect_numeric(x, p, out);
            }
        }
    }
}

fn json_to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        serde_json::Value::Null => py.None().into_bound(py),
        serde_json::Value::Bool(b) => b.into_pyobject(py)?.to_owned().into_any(),
        serde_json::Value::Number(n) => {
            n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any()
        }
        serde_json::Value::String(s) => s.into_pyobject(py)?.into_any(),
        serde_json::Value::Array(a) => {
            let l = PyList::empty(py);
            for x in a {
                l.append(json_to_py(py, x)?)?;
            }
            l.into_any()
        }
        serde_json::Value::Object(m) => {
            let d = PyDict::new(py);
            for (k, x) in m {
                d.set_item(k, json_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

fn parse_side_potential(s: &str) -> PyResult<fastcharge::params::SidePotential> {
    fastcharge::params::SidePotential::parse(s).ok_or_else(|| {
        PyValueError::new_err(format!(
            "side_potential: value {s:?} (allowed: \"distributed\", \"x_average\", \"separator\")"
        ))
    })
}

/// The parameters with the `side_reactions` keyword applied (None: the set's own).
fn with_side_reactions(
    mut p: CellParameters,
    side_reactions: Option<&str>,
) -> PyResult<CellParameters> {
    if let Some(s) = side_reactions {
        p.side_reactions.enabled = fastcharge::params::SideReactionSet::parse(s)
            .map_err(|e| PyValueError::new_err(format!("side_reactions: {e}")))?;
    }
    Ok(p)
}

fn params_or_default(p: Option<PyRef<'_, PyParameters>>) -> CellParameters {
    p.map(|p| p.inner.clone())
        .unwrap_or_else(CellParameters::vtc5a)
}

fn thermal_mode(s: &str) -> PyResult<ThermalMode> {
    match s {
        "two_node" => Ok(ThermalMode::TwoNode),
        "measured_surface" => Ok(ThermalMode::MeasuredSurface),
        "isothermal" => Ok(ThermalMode::Isothermal),
        _ => Err(PyValueError::new_err(format!(
            "thermal: value {s:?} (allowed: \"two_node\", \"measured_surface\", \"isothermal\")"
        ))),
    }
}

/// An ambient temperature given in °C, checked against the one ambient range of the model
/// (the CLI's too).
fn ambient_kelvin(ambient_c: f64) -> PyResult<f64> {
    use fastcharge::model::{AMBIENT_MAX_C, AMBIENT_MIN_C};
    in_range("ambient_c", ambient_c, AMBIENT_MIN_C, AMBIENT_MAX_C).map_err(invalid)?;
    Ok(ambient_c + 273.15)
}

/// The inputs and outputs of one instant as a dict keyed by the columns of the one table
/// ([`COLUMNS`]; the controller's columns do not apply to a step).
fn outputs_dict<'py>(py: Python<'py>, r: &Record) -> PyResult<Bound<'py, PyDict>> {
    // the key strings are made once (a step builds this dict every call)
    type Keys = Vec<(Py<pyo3::types::PyString>, fn(&Record) -> f64)>;
    static KEYS: pyo3::sync::PyOnceLock<Keys> = pyo3::sync::PyOnceLock::new();
    let keys = KEYS.get_or_init(py, || {
        COLUMNS
            .iter()
            .filter(|c| !c.group.closed_loop_only())
            .map(|c| (pyo3::types::PyString::intern(py, c.name).unbind(), c.get))
            .collect()
    });
    let d = PyDict::new(py);
    for (k, get) in keys {
        d.set_item(k.bind(py), get(r))?;
    }
    Ok(d)
}

/// The keys of a `Cell.state()` snapshot.
const STATE_KEYS: &[&str] = &[
    "x",
    "step_hint_s",
    "jump_step",
    "plant_last_current_a",
    "time_s",
    "ambient_k",
    "last_current_a",
    "last_r_out_k_per_w",
];

/// A cell you step yourself, one control interval at a time.
#[pyclass(name = "Cell", module = "fastcharge")]
struct PyCell {
    stepper: Stepper,
    state: CellState,
    time_s: f64,
    ambient_k: f64,
    last_current_a: f64,
    /// R_out of the last step, K/W (what `outputs()` reports).
    last_r_out_k_per_w: f64,
    /// Adaptive error-controlled plant integration, or the fixed TR-BDF2 map.
    fixed_map: bool,
}

#[pymethods]
impl PyCell {
    /// `Cell(parameters=None, grid="converged", soc=0.1, ambient_c=20.0, thermal="two_node",
    /// method="adaptive")`. The cell starts at rest at `soc` (fraction) and the ambient
    /// temperature. `thermal`: "two_node", "isothermal" or "measured_surface". `method`:
    /// "adaptive" (error-controlled Rosenbrock, the plant) or "map" (the fixed TR-BDF2 map the
    /// MPC predicts with: 1 s substeps, within ≈ 1 mV of "adaptive", faster when the current
    /// changes every step). `rtol`: the adaptive plant's relative tolerance (max norm; the
    /// default 1e-4 keeps U within ≈ 0.01 mV of a 1e-9 run when the current jumps every second).
    #[new]
    #[pyo3(signature = (parameters=None, grid="converged", soc=0.1, ambient_c=20.0, thermal="two_node", method="adaptive", rtol=1e-4))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        parameters: Option<PyRef<'_, PyParameters>>,
        grid: &str,
        soc: f64,
        ambient_c: f64,
        thermal: &str,
        method: &str,
        rtol: f64,
    ) -> PyResult<Self> {
        in_range("rtol", rtol, 1e-12, 1e-2).map_err(invalid)?;
        let fixed_map = match method {
            "adaptive" => false,
            "map" => true,
            _ => {
                return Err(PyValueError::new_err(format!(
                    "method: value {method:?} (allowed: \"adaptive\" error-controlled, \"map\" the fixed TR-BDF2 map)"
                )))
            }
        };
        let g = GridSpec::parse(grid).map_err(invalid)?;
        let model = Model::new(params_or_default(parameters), g, thermal_mode(thermal)?)
            .map_err(py_error)?;
        let mut stepper = Stepper::new(model);
        stepper.plant.rtol = rtol;
        let ambient_k = ambient_kelvin(ambient_c)?;
        let state = stepper.initial_state(soc, ambient_k).map_err(invalid)?;
        Ok(Self {
            stepper,
            state,
            time_s: 0.0,
            ambient_k,
            last_current_a: 0.0,
            last_r_out_k_per_w: 14.0,
            fixed_map,
        })
    }

    /// Advances by `dt_s` with constant `current_a` (A, > 0 charges) and `r_out_k_per_w`
    /// (K/W); returns the outputs at the end (dict, SI units). `ambient_c` changes the
    /// ambient from now on (in the two-node mode; an isothermal cell stays at its initial
    /// temperature and a measured-surface cell at its surface temperature). A step whose end
    /// lies outside the model's range raises `RuntimeError` and leaves the cell as it was.
    /// `r_out_k_per_w` defaults to the set's natural convection (its largest R_out: 14 K/W for
    /// the VTC5A, 1/(h A) for a lumped PyBaMM or BPX cell).
    #[pyo3(signature = (current_a, r_out_k_per_w=None, dt_s=1.0, ambient_c=None))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        current_a: f64,
        r_out_k_per_w: Option<f64>,
        dt_s: f64,
        ambient_c: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let r_out_k_per_w =
            r_out_k_per_w.unwrap_or(self.stepper.model.params.thermal.r_out_max_k_per_w);
        if !(dt_s.is_finite() && dt_s > 0.0 && dt_s <= 86400.0) {
            return Err(invalid(Invalid::number("dt_s", dt_s, "(0, 86400] s")));
        }
        if let Some(a) = ambient_c {
            self.ambient_k = ambient_kelvin(a)?;
        }
        let u = Inputs {
            current_a,
            r_out_k_per_w,
            ambient_k: self.ambient_k,
        };
        let (s, y) = py
            .detach(|| {
                if self.fixed_map {
                    self.stepper.step_discrete(&self.state, &u, dt_s)
                } else {
                    self.stepper.step(&self.state, &u, dt_s)
                }
            })
            .map_err(model_error)?;
        self.state = s;
        self.time_s += dt_s;
        self.last_current_a = current_a;
        self.last_r_out_k_per_w = r_out_k_per_w;
        outputs_dict(py, &Record::at(self.time_s, current_a, r_out_k_per_w, y))
    }

    /// The outputs now, evaluated at the last applied current.
    fn outputs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let u = Inputs {
            current_a: self.last_current_a,
            r_out_k_per_w: self.last_r_out_k_per_w,
            ambient_k: self.ambient_k,
        };
        let y = self.stepper.outputs(&self.state.x, &u);
        outputs_dict(
            py,
            &Record::at(self.time_s, u.current_a, u.r_out_k_per_w, y),
        )
    }

    /// A snapshot to restore with `set_state` (dict: `x` state vector, `time_s`, …).
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("x", self.state.x.clone())?;
        d.set_item("step_hint_s", self.state.step_hint_s)?;
        // "not known yet" is None (JSON-safe), not NaN
        let known = |v: f64| (!v.is_nan()).then_some(v);
        d.set_item("jump_step", known(self.state.jump_step))?;
        d.set_item("plant_last_current_a", known(self.state.last_current_a))?;
        d.set_item("time_s", self.time_s)?;
        d.set_item("ambient_k", self.ambient_k)?;
        d.set_item("last_current_a", self.last_current_a)?;
        d.set_item("last_r_out_k_per_w", self.last_r_out_k_per_w)?;
        Ok(d)
    }

    /// Restores a snapshot from `state()`.
    fn set_state(&mut self, state: &Bound<'_, PyDict>) -> PyResult<()> {
        let get = |k: &str| -> PyResult<Bound<'_, PyAny>> {
            state
                .get_item(k)?
                .ok_or_else(|| PyValueError::new_err(format!("state: missing key {k:?}")))
        };
        let x: Vec<f64> = get("x")?.extract()?;
        self.stepper.model.check_state(&x).map_err(invalid)?;
        // the integrator's memory is optional (a snapshot without it steps on from scratch)
        // every key must be one of a snapshot's (a misspelled key is not silently ignored)
        for k in state.keys() {
            let k: String = k.extract()?;
            if !STATE_KEYS.contains(&k.as_str()) {
                return Err(invalid(Invalid::new(
                    "state",
                    format!("key {k:?}"),
                    format!("the keys of Cell.state(): {}", STATE_KEYS.join(", ")),
                )));
            }
        }
        // the integrator's memory: None (or absent) is "not known yet"
        let opt = |k: &str| -> PyResult<f64> {
            match state.get_item(k)? {
                Some(v) if v.is_none() => Ok(f64::NAN),
                Some(v) => v.extract(),
                None => Ok(f64::NAN),
            }
        };
        let mut s = CellState::new(x);
        s.step_hint_s = get("step_hint_s")?.extract()?;
        s.jump_step = opt("jump_step")?;
        s.last_current_a = opt("plant_last_current_a")?;
        if !(s.step_hint_s.is_finite() && s.step_hint_s > 0.0) {
            return Err(PyValueError::new_err(format!(
                "state step_hint_s: value {} (allowed: > 0, finite)",
                s.step_hint_s
            )));
        }
        // NaN is "not known yet"; anything else must be a usable number
        let imax = fastcharge::integrate::MAX_CURRENT_A;
        if !(s.jump_step.is_nan() || (s.jump_step > 0.0 && s.jump_step <= 1e7)) {
            return Err(invalid(Invalid::number(
                "state jump_step",
                s.jump_step,
                "None or in (0, 1e7] s",
            )));
        }
        if !(s.last_current_a.is_nan() || s.last_current_a.abs() <= imax) {
            return Err(invalid(Invalid::number(
                "state plant_last_current_a",
                s.last_current_a,
                format!("None or |I| ≤ {imax} A"),
            )));
        }
        let time_s: f64 = get("time_s")?.extract()?;
        in_range("state time_s", time_s, 0.0, 1e10).map_err(invalid)?;
        let amb = fastcharge::model::AMBIENT_RANGE_K;
        let ambient_k: f64 = get("ambient_k")?.extract()?;
        in_range("state ambient_k", ambient_k, *amb.start(), *amb.end()).map_err(invalid)?;
        let last_current_a: f64 = get("last_current_a")?.extract()?;
        in_range("state last_current_a", last_current_a, -imax, imax).map_err(invalid)?;
        self.state = s;
        self.time_s = time_s;
        self.ambient_k = ambient_k;
        self.last_current_a = last_current_a;
        if let Some(r) = state.get_item("last_r_out_k_per_w")? {
            let r: f64 = r.extract()?;
            self.last_r_out_k_per_w =
                in_range("state last_r_out_k_per_w", r, 1e-3, 1e4).map_err(invalid)?;
        }
        Ok(())
    }

    #[getter]
    fn time_s(&self) -> f64 {
        self.time_s
    }

    #[getter]
    fn n_states(&self) -> usize {
        self.stepper.model.n_states()
    }

    #[getter]
    fn capacity_ah(&self) -> f64 {
        self.stepper.model.capacity_ah()
    }
}

/// Columns (every column of the one table, as little-endian f64 bytes: numpy reads them
/// without one Python float per value) and summary of a run, as a dict. The run has been
/// checked for non-finite values.
fn result_dict<'py>(
    py: Python<'py>,
    r: &SimulationResult,
    extra: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for c in COLUMNS {
        let bytes: Vec<u8> = r
            .records
            .iter()
            .flat_map(|x| (c.get)(x).to_le_bytes())
            .collect();
        d.set_item(c.name, pyo3::types::PyBytes::new(py, &bytes))?;
    }
    let s = serde_json::to_value(r.summary()).map_err(value_error)?;
    let summary = json_to_py(py, &s)?;
    if let Some(e) = extra {
        summary.cast::<PyDict>()?.update(e.as_mapping())?;
    }
    d.set_item("summary", summary)?;
    Ok(d)
}

/// Open-loop simulation (the protocols of `fastcharge simulate`). Exactly one of
/// `current_a`, `cccv` = (A, V) or `profile` (CSV path) is required.
#[pyfunction]
#[pyo3(signature = (current_a=None, cccv=None, profile=None, parameters=None, grid="converged", soc_start=0.1, ambient_c=20.0, r_out_k_per_w=None, measured_surface_temperature=false, until_soc=None, until_voltage_v=None, duration_s=None, isothermal=false, side_reactions=None, experiment=None))]
#[allow(clippy::too_many_arguments)]
fn _simulate<'py>(
    py: Python<'py>,
    current_a: Option<f64>,
    cccv: Option<(f64, f64)>,
    profile: Option<String>,
    parameters: Option<PyRef<'_, PyParameters>>,
    grid: &str,
    soc_start: f64,
    ambient_c: f64,
    r_out_k_per_w: Option<f64>,
    measured_surface_temperature: bool,
    until_soc: Option<f64>,
    until_voltage_v: Option<f64>,
    duration_s: Option<f64>,
    isothermal: bool,
    side_reactions: Option<&str>,
    experiment: Option<Vec<String>>,
) -> PyResult<Bound<'py, PyDict>> {
    let n = current_a.is_some() as u8
        + cccv.is_some() as u8
        + profile.is_some() as u8
        + experiment.is_some() as u8;
    if n != 1 {
        return Err(PyValueError::new_err(
            "exactly one of current_a, cccv=(A, V), profile=PATH or experiment=[...] is required",
        ));
    }
    if let Some(steps) = experiment {
        use fastcharge::experiment::{combined, run, Conditions, Experiment};
        let ex = Experiment::parse(&steps).map_err(invalid)?;
        let mode = if isothermal {
            ThermalMode::Isothermal
        } else {
            ThermalMode::TwoNode
        };
        let model = Model::new(
            with_side_reactions(params_or_default(parameters), side_reactions)?,
            GridSpec::parse(grid).map_err(invalid)?,
            mode,
        )
        .map_err(py_error)?;
        in_range("soc_start", soc_start, 0.0, 1.0).map_err(invalid)?;
        let ambient_k = ambient_kelvin(ambient_c)?;
        let mut st = Stepper::new(model);
        let mut x = st.initial_state(soc_start, ambient_k).map_err(invalid)?;
        let env = Conditions {
            ambient_k,
            r_out_k_per_w: r_out_k_per_w.unwrap_or(st.model.params.thermal.r_out_max_k_per_w),
            dt_s: 1.0,
        };
        let r = py
            .detach(|| run(&mut st, &mut x, &ex, &env))
            .map_err(py_error)?;
        let c = combined(&r).ok_or_else(|| PyValueError::new_err("experiment: no step"))?;
        return result_dict(py, &c, None);
    }
    let protocol = if let Some(i) = current_a {
        Protocol::ConstantCurrent { current_a: i }
    } else if let Some((i, v)) = cccv {
        Protocol::Cccv {
            current_a: i,
            voltage_v: v,
        }
    } else {
        let path = profile.unwrap_or_default();
        Protocol::Profile(Profile::load(std::path::Path::new(&path)).map_err(value_error)?)
    };
    let mode = match (measured_surface_temperature, isothermal) {
        (true, true) => {
            return Err(PyValueError::new_err(
                "isothermal: cannot be combined with measured_surface_temperature",
            ))
        }
        (true, false) => ThermalMode::MeasuredSurface,
        (false, true) => ThermalMode::Isothermal,
        _ => ThermalMode::TwoNode,
    };
    if measured_surface_temperature && !matches!(protocol, Protocol::Profile(_)) {
        return Err(PyValueError::new_err(
            "measured_surface_temperature: needs profile=PATH with a T_surf_C column (the measured surface temperature is an input)",
        ));
    }
    let model = Model::new(
        with_side_reactions(params_or_default(parameters), side_reactions)?,
        GridSpec::parse(grid).map_err(invalid)?,
        mode,
    )
    .map_err(py_error)?;
    let mut spec = SimulationSpec::new(protocol);
    spec.soc_start = soc_start;
    spec.ambient_k = ambient_kelvin(ambient_c)?;
    // default: the set's natural convection (its largest R_out)
    spec.r_out_k_per_w = r_out_k_per_w.unwrap_or(model.params.thermal.r_out_max_k_per_w);
    spec.until_soc = until_soc;
    spec.until_voltage_v = until_voltage_v;
    spec.duration_s = duration_s;
    if let (Protocol::Profile(p), true) = (&spec.protocol, measured_surface_temperature) {
        let ts = p.surface_temperature_k.as_ref().ok_or_else(|| {
            PyValueError::new_err(
                "measured_surface_temperature: the profile has no T_surf_C column",
            )
        })?;
        spec.initial_temperature_k = Some(ts[0]);
    }
    let mut st = Stepper::new(model);
    let mut signals = SignalCheck::new(64);
    let r = py.detach(|| simulate_interruptible(&mut st, &spec, &mut || signals.interrupted()));
    let r = signals.finish(r)?;
    result_dict(py, &r, None)
}

/// Cycles one protocol to capacity fade (see `fastcharge::cycling`); returns the rows as
/// columns (lists) with the protocol's name and why it stopped early (None: every cycle ran).
#[pyfunction]
#[pyo3(signature = (controller="cccv6", cycles=100, skip=1, ambient_c=25.0, parameters=None, grid="converged", soc_low=0.1, soc_high=0.8, rest_s=600.0, discharge_c_rate=1.0, check_c_rate=1.0/3.0, side_reactions=None))]
#[allow(clippy::too_many_arguments)]
fn _cycle<'py>(
    py: Python<'py>,
    controller: &str,
    cycles: i64,
    skip: i64,
    ambient_c: f64,
    parameters: Option<PyRef<'_, PyParameters>>,
    grid: &str,
    soc_low: f64,
    soc_high: f64,
    rest_s: f64,
    discharge_c_rate: f64,
    check_c_rate: f64,
    side_reactions: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    use fastcharge::cycling::{protocol, run_cycles, CycleSpec};
    let c = protocol(controller).map_err(invalid)?;
    let mut spec = CycleSpec::new(
        c,
        ambient_c,
        count_in_range("cycles", cycles, 1, 100_000).map_err(invalid)?,
    );
    spec.skip = count_in_range("skip", skip, 1, 1000).map_err(invalid)?;
    spec.soc_low = soc_low;
    spec.soc_high = soc_high;
    spec.rest_s = rest_s;
    spec.discharge_c_rate = discharge_c_rate;
    spec.check_c_rate = check_c_rate;
    spec.side_reactions = side_reactions
        .map(|s| {
            fastcharge::params::SideReactionSet::parse(s)
                .map_err(|e| PyValueError::new_err(format!("side_reactions: {e}")))
        })
        .transpose()?;
    spec.validate().map_err(invalid)?;
    let params = params_or_default(parameters);
    let g = GridSpec::parse(grid).map_err(invalid)?;
    // Ctrl-C is seen between cycles (a cycle is a few seconds at most)
    let signals = std::sync::Mutex::new(SignalCheck::new(1));
    let r = py.detach(|| {
        run_cycles(&params, g, &spec, &|_| {
            signals.lock().is_ok_and(|mut s| !s.interrupted())
        })
    });
    if let Some(e) = signals.into_inner().ok().and_then(|s| s.raised) {
        return Err(e);
    }
    let r = r.map_err(py_error)?;
    let v = serde_json::to_value(&r).map_err(value_error)?;
    let d = PyDict::new(py);
    d.set_item("protocol", &r.protocol)?;
    d.set_item("ambient_c", r.ambient_c)?;
    d.set_item("skip", r.skip)?;
    d.set_item("initial_capacity_ah", r.initial_capacity_ah)?;
    d.set_item("stopped", r.stopped.clone())?;
    d.set_item("side_reactions", &r.side_reactions)?;
    d.set_item("side_potential", r.side_potential.name())?;
    let cols = PyDict::new(py);
    if let Some(first) = v["rows"].as_array().and_then(|a| a.first()) {
        if let Some(obj) = first.as_object() {
            for k in obj.keys() {
                let col: Vec<serde_json::Value> = v["rows"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .map(|row| row[k].clone())
                    .collect();
                cols.set_item(k, json_to_py(py, &serde_json::Value::Array(col))?)?;
            }
        }
    }
    d.set_item("columns", cols)?;
    Ok(d)
}

/// Closed-loop charge with one of the paper's controllers: "cccv", "pid" or "mpc".
#[pyfunction]
#[pyo3(signature = (controller, parameters=None, grid="converged", ambient_c=20.0, soc_start=0.1, soc_target=0.8, current_a=6.0, r_out_k_per_w=None, mode="sqp", beta=None, gamma=None, n_fine=4, n_coarse=4, dt_coarse_s=15.0, core_temperature_target_c=42.0, max_duration_s=14400.0, side_reactions=None, anode_potential_at="x_average", min_anode_potential_v=0.045))]
#[allow(clippy::too_many_arguments)]
fn _charge<'py>(
    py: Python<'py>,
    controller: &str,
    parameters: Option<PyRef<'_, PyParameters>>,
    grid: &str,
    ambient_c: f64,
    soc_start: f64,
    soc_target: f64,
    current_a: f64,
    r_out_k_per_w: Option<f64>,
    mode: &str,
    beta: Option<f64>,
    gamma: Option<f64>,
    n_fine: i64,
    n_coarse: i64,
    dt_coarse_s: f64,
    core_temperature_target_c: f64,
    max_duration_s: f64,
    side_reactions: Option<&str>,
    anode_potential_at: &str,
    min_anode_potential_v: f64,
) -> PyResult<Bound<'py, PyDict>> {
    in_range("soc_target", soc_target, 0.0, 1.0).map_err(invalid)?;
    // the PID and the MPC hold T_c ≤ its limit: from an ambient at or above it they could
    // never charge
    let t_lim_c = Limits::default().max_core_temperature_k - 273.15;
    if controller != "cccv" && ambient_c >= t_lim_c {
        return Err(invalid(Invalid::number(
            "ambient_c",
            ambient_c,
            format!(
                "below the core temperature limit {t_lim_c} °C for the {controller} controller"
            ),
        )));
    }
    if controller == "cccv" && (current_a.is_nan() || current_a <= 0.0) {
        return Err(invalid(Invalid::number(
            "current_a",
            current_a,
            "> 0 A (the CC phase of a charge)",
        )));
    }
    let n_fine = count_in_range("n_fine", n_fine, 1, 50).map_err(invalid)?;
    let n_coarse = count_in_range("n_coarse", n_coarse, 0, 50).map_err(invalid)?;
    let limits = Limits {
        anode_potential_at: match anode_potential_at {
            "x_average" => fastcharge::control::AnodePotentialAt::XAverage,
            "separator" => fastcharge::control::AnodePotentialAt::Separator,
            _ => {
                return Err(PyValueError::new_err(format!(
                    "anode_potential_at: value {anode_potential_at:?} (allowed: \"x_average\", \"separator\")"
                )))
            }
        },
        min_anode_potential_v,
        ..Limits::default()
    };
    limits.validate().map_err(invalid)?;
    if controller == "cccv" && limits != Limits::default() {
        return Err(PyValueError::new_err(
            "anode_potential_at, min_anode_potential_v: apply to \"pid\" and \"mpc\" (a CCCV charge has no anode-potential limit)",
        ));
    }
    let model = Model::new(
        with_side_reactions(params_or_default(parameters), side_reactions)?,
        GridSpec::parse(grid).map_err(invalid)?,
        ThermalMode::TwoNode,
    )
    .map_err(py_error)?;
    let mut plant = Stepper::new(model);
    let amb = ambient_kelvin(ambient_c)?;
    let state = plant.initial_state(soc_start, amb).map_err(invalid)?;
    let predictor = plant.clone();
    let mut ctl: Box<dyn Controller> = match controller {
        "cccv" => Box::new(
            Cccv::new(
                current_a,
                Limits::default().max_voltage_v,
                r_out_k_per_w.unwrap_or(plant.model.params.thermal.r_out_max_k_per_w),
                predictor,
            )
            .map_err(value_error)?,
        ),
        "pid" => Box::new(
            ParallelPid::new(PidSettings {
                core_temperature_target_k: core_temperature_target_c + 273.15,
                limits,
                ..PidSettings::default()
            })
            .map_err(value_error)?,
        ),
        "mpc" => {
            let mode = match mode {
                "sqp" => MpcMode::Sqp,
                "rti" => MpcMode::Rti,
                _ => {
                    return Err(PyValueError::new_err(format!(
                        "mode: value {mode:?} (allowed: \"sqp\", \"rti\")"
                    )))
                }
            };
            // the library's defaults (γ = 1e-2 against R_out chatter, not the paper's 1e-3)
            let d = MpcSettings::default();
            let s = MpcSettings {
                mode,
                beta: beta.unwrap_or(d.beta),
                gamma: gamma.unwrap_or(d.gamma),
                n_fine,
                n_coarse,
                dt_coarse_s,
                limits,
                ..Default::default()
            };
            Box::new(Mpc::new(s, predictor).map_err(invalid)?)
        }
        _ => {
            return Err(PyValueError::new_err(format!(
                "controller: value {controller:?} (allowed: \"cccv\", \"pid\", \"mpc\")"
            )))
        }
    };
    let spec = ClosedLoopSpec {
        environment: Environment::constant(amb),
        soc_target,
        dt_s: 1.0,
        max_duration_s,
        initial_action: Action {
            current_a: 0.0,
            r_out_k_per_w: Limits::default().max_r_out_k_per_w,
        },
    };
    // the closed loop checks the settings (a bad one is a ValueError through `finish`)
    let mut signals = SignalCheck::new(16);
    let r = py.detach(|| {
        run_observed(&mut plant, state, ctl.as_mut(), &spec, &mut |_| {
            signals.interrupted().then_some(EndReason::Interrupted)
        })
    });
    let r = signals.finish(r)?;
    let ms: Vec<f64> = r.records.iter().skip(1).map(|x| x.controller_ms).collect();
    let t = fastcharge::paper::StepTimes::of(&ms);
    let extra = PyDict::new(py);
    extra.set_item("step_ms_mean", t.mean)?;
    extra.set_item("step_ms_median", t.median)?;
    extra.set_item("step_ms_p99", t.p99)?;
    extra.set_item("step_ms_max", t.max)?;
    result_dict(py, &r, Some(&extra))
}

/// A Monte Carlo spec from its JSON text, checked (errors name the field).
fn mc_spec(spec_json: &str) -> PyResult<fastcharge::montecarlo::MonteCarloSpec> {
    let spec: fastcharge::montecarlo::MonteCarloSpec =
        serde_json::from_str(spec_json).map_err(|e| PyValueError::new_err(format!("spec: {e}")))?;
    spec.validate().map_err(invalid)?;
    Ok(spec)
}

/// `_montecarlo_default_spec()`: issue 10's sweep as a JSON object string.
#[pyfunction]
fn _montecarlo_default_spec() -> PyResult<String> {
    serde_json::to_string(&fastcharge::montecarlo::MonteCarloSpec::issue10())
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// `_montecarlo_run(spec_json, indices, parameters=None, threads=None)`: runs the samples
/// `indices` (every candidate each) without the GIL on `threads` threads (default: all
/// cores; a distributed engine's task asks for 1); returns their `samples.csv` text.
#[pyfunction]
#[pyo3(signature = (spec_json, indices, parameters=None, threads=None))]
fn _montecarlo_run(
    py: Python<'_>,
    spec_json: &str,
    indices: Vec<usize>,
    parameters: Option<PyRef<'_, PyParameters>>,
    threads: Option<usize>,
) -> PyResult<String> {
    use rayon::prelude::*;
    let spec = mc_spec(spec_json)?;
    if let Some(&i) = indices.iter().find(|&&i| i >= spec.samples) {
        return Err(PyValueError::new_err(format!(
            "indices: value {i} (allowed: 0..{} for a sweep of {} samples)",
            spec.samples, spec.samples
        )));
    }
    let threads = match threads {
        Some(t) => count_in_range("threads", t as i64, 1, 256).map_err(invalid)?,
        None => 0,
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    let p = params_or_default(parameters);
    let rows = py.detach(|| {
        pool.install(|| {
            indices
                .par_iter()
                .map(|&i| fastcharge::montecarlo::run_sample(&spec, &p, spec.draw(i)))
                .collect::<Result<Vec<_>, Invalid>>()
        })
    });
    let rows: Vec<_> = rows.map_err(invalid)?.into_iter().flatten().collect();
    Ok(fastcharge::montecarlo::samples_csv(&spec, &rows))
}

/// `_montecarlo_summary(spec_json, samples_csv_texts, parameters=None)`: the summary of the
/// rows of all the texts (every sample once): (summary.csv, summary.md, samples.csv) texts.
#[pyfunction]
#[pyo3(signature = (spec_json, samples_csv_texts, parameters=None))]
fn _montecarlo_summary(
    py: Python<'_>,
    spec_json: &str,
    samples_csv_texts: Vec<String>,
    parameters: Option<PyRef<'_, PyParameters>>,
) -> PyResult<(String, String, String)> {
    use fastcharge::montecarlo as mc;
    let spec = mc_spec(spec_json)?;
    let mut rows = vec![];
    for (k, t) in samples_csv_texts.iter().enumerate() {
        rows.extend(mc::parse_samples_csv(t, &format!("samples_csv_texts[{k}]")).map_err(invalid)?);
    }
    mc::check_coverage(&spec, &rows).map_err(invalid)?;
    let rank = |c: &str| {
        spec.candidates
            .iter()
            .position(|x| x == c)
            .unwrap_or(usize::MAX)
    };
    rows.sort_by_key(|r| (r.draw.index, rank(&r.candidate)));
    let p = params_or_default(parameters);
    let nominal = py
        .detach(|| mc::nominal_mpc_time_s(&spec, &p))
        .map_err(py_error)?;
    let s = mc::summarise(&spec, nominal, &rows);
    Ok((
        mc::summary_csv(&s),
        mc::summary_md(&spec, &s),
        mc::samples_csv(&spec, &rows),
    ))
}

/// `_fit(data, params, parameters=None, train_every=4, voltage_weight_per_mv=0.1,
/// temperature_weight_per_k=1.0, from_s=5.0, max_evaluations=60, grid="converged",
/// surface="modelled", chamber_by_temperature=False)`: the fit of `fastcharge fit`
/// (issue 11) without the GIL; returns (report JSON, fitted Parameters).
#[pyfunction]
#[pyo3(signature = (data, params, parameters=None, train_every=4, voltage_weight_per_mv=0.1, temperature_weight_per_k=1.0, from_s=5.0, max_evaluations=60, grid="converged", surface="modelled", chamber_by_temperature=false))]
#[allow(clippy::too_many_arguments)]
fn _fit(
    py: Python<'_>,
    data: Vec<String>,
    params: &str,
    parameters: Option<PyRef<'_, PyParameters>>,
    train_every: usize,
    voltage_weight_per_mv: f64,
    temperature_weight_per_k: f64,
    from_s: f64,
    max_evaluations: usize,
    grid: &str,
    surface: &str,
    chamber_by_temperature: bool,
) -> PyResult<(String, PyParameters)> {
    use fastcharge::fit::{data as fd, parameters::FitParameter, FitSpec};
    let cell = params_or_default(parameters);
    let list = FitParameter::parse_list(params).map_err(invalid)?;
    let mut spec = FitSpec::new(&cell, &list);
    spec.grid = GridSpec::parse(grid).map_err(invalid)?;
    spec.voltage_weight_per_mv = voltage_weight_per_mv;
    spec.temperature_weight_per_k = temperature_weight_per_k;
    spec.from_s = from_s;
    spec.max_evaluations = max_evaluations;
    spec.surface = fastcharge::fit::Surface::parse(surface).map_err(invalid)?;
    spec.validate().map_err(invalid)?;
    count_in_range("train_every", train_every as i64, 1, 1000).map_err(invalid)?;
    let paths: Vec<std::path::PathBuf> = data.iter().map(std::path::PathBuf::from).collect();
    let all = fd::MeasuredCharge::load_all(&paths).map_err(value_error)?;
    let (train, test) = fd::split_train_test(all, train_every);
    let rep = py
        .detach(|| {
            let mut rep = fastcharge::fit::fit(&cell, &train, &test, &spec)?;
            if chamber_by_temperature {
                rep.chamber_by_temperature = Some(fastcharge::fit::chamber_by_temperature(
                    &rep, &train, &test,
                )?);
            }
            rep.entropic_readings =
                fastcharge::fit::calorimetry::readings_of_fit(&rep, &train, &test);
            Ok::<_, fastcharge::fit::FitError>(rep)
        })
        .map_err(value_error)?;
    let json = serde_json::to_string(&rep).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    Ok((json, PyParameters { inner: rep.fitted }))
}

/// `_bdf_columns(time_s, current_a, voltage_v, surface_temperature_k)`: the Battery Data
/// Format columns of a series (labels and values; see `fastcharge::bdf`).
#[pyfunction]
fn _bdf_columns(
    time_s: Vec<f64>,
    current_a: Vec<f64>,
    voltage_v: Vec<f64>,
    surface_temperature_k: Vec<f64>,
) -> PyResult<Vec<(String, Vec<f64>)>> {
    let n = time_s.len();
    if [
        current_a.len(),
        voltage_v.len(),
        surface_temperature_k.len(),
    ] != [n; 3]
    {
        return Err(PyValueError::new_err(
            "time_s, current_a, voltage_v, surface_temperature_k: lengths differ",
        ));
    }
    let x = fastcharge::bdf::Series {
        time_s,
        current_a,
        voltage_v,
        surface_temperature_k,
    };
    Ok(fastcharge::bdf::from_series(&x, None, vec![])
        .into_iter()
        .map(|c| (c.label, c.values))
        .collect())
}

/// `_experiment_check(steps)`: parses the steps (naming the string and position of what it
/// cannot read); returns how many there are.
#[pyfunction]
fn _experiment_check(steps: Vec<String>) -> PyResult<usize> {
    fastcharge::experiment::Experiment::parse(&steps)
        .map(|e| e.steps.len())
        .map_err(invalid)
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyParameters>()?;
    m.add_class::<PyCell>()?;
    m.add_function(wrap_pyfunction!(_simulate, m)?)?;
    m.add_function(wrap_pyfunction!(_charge, m)?)?;
    m.add_function(wrap_pyfunction!(_cycle, m)?)?;
    m.add_function(wrap_pyfunction!(_montecarlo_default_spec, m)?)?;
    m.add_function(wrap_pyfunction!(_montecarlo_run, m)?)?;
    m.add_function(wrap_pyfunction!(_montecarlo_summary, m)?)?;
    m.add_function(wrap_pyfunction!(_fit, m)?)?;
    m.add_function(wrap_pyfunction!(_experiment_check, m)?)?;
    m.add_function(wrap_pyfunction!(_bdf_columns, m)?)?;
    // the one table of output columns: (name, unit, meaning, group)
    let cols: Vec<(&str, &str, &str, &str)> = COLUMNS
        .iter()
        .map(|c| (c.name, c.unit, c.doc, c.group.name()))
        .collect();
    m.add("COLUMNS", pyo3::types::PyTuple::new(m.py(), cols)?)?;
    Ok(())
}
