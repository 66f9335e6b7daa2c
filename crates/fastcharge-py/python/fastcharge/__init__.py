"""fastcharge: degradation-aware fast charging of Li-ion cells.

SPMe + two-node thermal model of the Sony/Murata VTC5A (or your own parameter set), a cell you
step from your own controller, and the CCCV / MIMO PID / MPC controllers of Fabry et al.
SI units everywhere (A, V, K, s, W; SOC as a fraction); current > 0 charges; temperatures
given in degrees Celsius are named ``*_c``.

>>> import fastcharge
>>> cell = fastcharge.Cell(soc=0.1, ambient_c=20.0)
>>> y = cell.step(current_a=6.0, r_out_k_per_w=14.0, dt_s=1.0)
>>> round(y["soc"], 4) > 0.1
True
"""

from __future__ import annotations

import os
from typing import Any, Dict, Optional, Tuple

import numpy as np

from ._core import (
    Cell,
    Parameters,
    _charge,
    _bdf_columns,
    _cycle,
    _experiment_check,
    _fit,
    _montecarlo_default_spec,
    _montecarlo_run,
    _montecarlo_summary,
    _simulate,
)

__all__ = [
    "Experiment",
    "fit",
    "Fit",
    "Cell",
    "Parameters",
    "Result",
    "COLUMNS",
    "COLUMN_UNITS",
    "simulate",
    "charge",
    "cycle",
    "Cycles",
    "vtc5a",
    "export_pybamm",
    "from_pybamm",
    "montecarlo_spec",
    "sweep",
    "Sweep",
]

from ._core import COLUMNS as _COLUMN_TABLE

#: Time-series columns of a result, with their units in the names: the one table of the
#: compiled core (``COLUMN_UNITS`` and ``COLUMN_DOCS`` give each one's unit and meaning).
COLUMNS = tuple(c[0] for c in _COLUMN_TABLE)
COLUMN_UNITS = {c[0]: c[1] for c in _COLUMN_TABLE}
COLUMN_DOCS = {c[0]: c[2] for c in _COLUMN_TABLE}


def vtc5a() -> Parameters:
    """The built-in Sony/Murata US18650VTC5A parameter set (Wassiliadis et al. 2022)."""
    return Parameters.vtc5a()


class Result:
    """A finished run: every column of ``COLUMNS`` as a numpy array attribute, plus
    ``summary`` (end reason, charge time in s, extremes, and for ``charge`` the controller's
    compute time per step in ms)."""

    def __init__(self, raw: Dict[str, Any]):
        self.summary: Dict[str, Any] = raw["summary"]
        for c in COLUMNS:
            # the core hands each column over as little-endian float64 bytes
            setattr(self, c, np.frombuffer(raw[c], dtype="<f8").copy())

    def __len__(self) -> int:
        return len(self.time_s)

    def __repr__(self) -> str:
        s = self.summary
        return (
            f"Result({s['end_reason_text']}, charge time {s['charge_time_s']:.0f} s, "
            f"SOC {s['soc_start']:.3f} -> {s['soc_end']:.3f})"
        )

    def to_pandas(self):
        """The columns as a ``pandas.DataFrame`` (needs pandas)."""
        import pandas as pd

        return pd.DataFrame({c: getattr(self, c) for c in COLUMNS})

    def to_bdf(self):
        """The run as a Battery Data Format table (``pandas.DataFrame``, needs pandas):
        "Test Time / s", "Current / A", "Voltage / V", "Power / W", "Surface Temperature /
        degC", cumulative charge and energy (Ah, Wh), "Record Index / 1", then the model's own
        outputs under fastcharge's names (BDF has no term for them). BDF's current is > 0
        charging, as ours."""
        import pandas as pd

        cols = _bdf_columns(
            self.time_s.tolist(),
            self.current_a.tolist(),
            self.voltage_v.tolist(),
            self.surface_temperature_k.tolist(),
        )
        data = {label: np.asarray(v) for label, v in cols}
        mapped = ("time_s", "current_a", "voltage_v", "surface_temperature_k")
        for c in COLUMNS:
            if c not in mapped:
                data[c] = getattr(self, c)
        return pd.DataFrame(data)


def simulate(
    current_a: Optional[float] = None,
    cccv: Optional[Tuple[float, float]] = None,
    profile: Optional[str] = None,
    parameters: Optional[Parameters] = None,
    grid: str = "converged",
    soc_start: float = 0.1,
    ambient_c: float = 20.0,
    r_out_k_per_w: Optional[float] = None,
    measured_surface_temperature: bool = False,
    until_soc: Optional[float] = None,
    until_voltage_v: Optional[float] = None,
    duration_s: Optional[float] = None,
    isothermal: bool = False,
    side_reactions: Optional[str] = None,
    experiment: Any = None,
) -> Result:
    """Open-loop simulation, as ``fastcharge simulate``: a constant current (A), CCCV
    ``(A, V)``, a profile CSV (``time_s,current_A[,T_surf_C]``) or an ``experiment``
    (:class:`Experiment` or a list of PyBaMM-style step strings). ``side_reactions``:
    ``"none"``, ``"sei"``, ``"plating"`` or ``"sei,plating"`` (default: the set's own).
    ``r_out_k_per_w`` defaults to the set's natural convection (its largest R_out: 14 K/W for
    the VTC5A, 1/(h A) for a lumped PyBaMM or BPX cell).
    Raises ``ValueError`` naming the bad field."""
    return Result(
        _simulate(
            current_a=current_a,
            cccv=cccv,
            profile=profile,
            parameters=parameters,
            grid=grid,
            soc_start=soc_start,
            ambient_c=ambient_c,
            r_out_k_per_w=r_out_k_per_w,
            measured_surface_temperature=measured_surface_temperature,
            until_soc=until_soc,
            until_voltage_v=until_voltage_v,
            duration_s=duration_s,
            isothermal=isothermal,
            side_reactions=side_reactions,
            experiment=None if experiment is None else list(Experiment(experiment).steps),
        )
    )


class Experiment:
    """A protocol in PyBaMM's experiment words, checked on construction (a string that
    cannot be read is refused naming its index and position): ``Experiment(["Charge at 6 A
    until 4.2 V", "Hold at 4.2 V until C/50", "Rest for 10 minutes"])``. The verb gives the
    direction (fastcharge's current is > 0 charging; PyBaMM's "Discharge at 1 A" is −1 A
    here). ``Experiment(steps) * 3`` and ``Experiment(steps * 3)`` repeat the steps."""

    def __init__(self, steps: Any):
        if isinstance(steps, Experiment):
            steps = steps.steps
        if isinstance(steps, str):
            steps = [steps]
        self.steps = tuple(str(s) for s in steps)
        _experiment_check(list(self.steps))

    def __mul__(self, n: int) -> "Experiment":
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"repeat: value {n!r} (allowed: a whole number ≥ 1)")
        return Experiment(list(self.steps) * n)

    def __len__(self) -> int:
        return len(self.steps)

    def __repr__(self) -> str:
        return f"Experiment({list(self.steps)!r})"


def charge(controller: str = "mpc", **settings: Any) -> Result:
    """Closed-loop charge with one of the paper's controllers, ``"cccv"``, ``"pid"`` or
    ``"mpc"``. Settings (keyword, SI unless ``_c``): ``parameters``, ``grid``, ``ambient_c``,
    ``soc_start``, ``soc_target``; CCCV ``current_a``, ``r_out_k_per_w``; MPC ``mode``
    (``"sqp"``/``"rti"``), ``beta``, ``gamma``, ``n_fine``, ``n_coarse``, ``dt_coarse_s``;
    PID ``core_temperature_target_c``; the side reactions ``side_reactions`` (``"none"``,
    ``"sei"``, ``"plating"``, ``"sei,plating"``); the anode-potential constraint of the PID and
    the MPC ``min_anode_potential_v`` (0.045 V) and ``anode_potential_at`` (``"x_average"``,
    the paper's, or ``"separator"``, the interface where it is lowest)."""
    return Result(_charge(controller, **settings))


class Cycles:
    """The simulated cycles of one protocol: ``columns`` (numpy arrays by name, one entry per
    simulated cycle: ``cycle``, ``capacity_ah`` of the check, ``discharge_ah``,
    ``capacity_loss_sei_ah``, ``capacity_loss_plating_ah``, ``dead_lithium_ah``,
    ``charge_time_s``, the fast charge's extremes), ``protocol``, ``skip`` and ``stopped`` (why
    cycling ended early, or None)."""

    def __init__(self, raw: Dict[str, Any]):
        self.protocol: str = raw["protocol"]
        self.ambient_c: float = raw["ambient_c"]
        self.skip: int = raw["skip"]
        self.initial_capacity_ah: float = raw["initial_capacity_ah"]
        self.stopped: Optional[str] = raw["stopped"]
        self.side_reactions: str = raw["side_reactions"]
        self.side_potential: str = raw["side_potential"]
        self.columns: Dict[str, np.ndarray] = {
            k: (np.asarray(v, dtype=float) if k != "charge_end" else np.asarray(v, dtype=object))
            for k, v in raw["columns"].items()
        }

    def __getattr__(self, name: str) -> np.ndarray:
        try:
            return self.__dict__["columns"][name]
        except KeyError:
            raise AttributeError(name) from None

    def __len__(self) -> int:
        return len(self.columns.get("cycle", ()))

    def __repr__(self) -> str:
        return f"Cycles({self.protocol}, {len(self)} simulated cycles, skip {self.skip})"

    def to_pandas(self):
        """The columns as a ``pandas.DataFrame`` (needs pandas)."""
        import pandas as pd

        return pd.DataFrame(self.columns)


def cycle(controller: str = "cccv6", **settings: Any) -> Cycles:
    """Cycles a protocol (``"cccv6"``, ``"cccv15"``, ``"pid"``, ``"mpc"``, ``"mpc-rti"``) to
    capacity fade, as ``fastcharge cycle``: recharge to ``soc_low``, fast charge to
    ``soc_high``, rest ``rest_s``, discharge at ``discharge_c_rate`` to the cut-off, rest; a
    capacity check (CCCV at ``check_c_rate`` to the upper limit, discharge to the lower) on a
    copy of the cell after each simulated cycle. Settings: ``cycles`` (100), ``skip`` (1:
    every cycle; k: every k-th cycle simulated, its ageing held across the others),
    ``ambient_c`` (25), ``parameters``, ``grid``, ``side_reactions`` (default: the set's own
    when it enables any, else ``"sei,plating"``)."""
    return Cycles(_cycle(controller, **settings))


_T_TABLES_K = (273.15, 298.15, 318.15)


def export_pybamm(parameter_values) -> Dict[str, Any]:
    """A ``pybamm.ParameterValues`` as the JSON-able export that
    ``Parameters.from_pybamm_json_str`` reads: numbers as numbers, functions as tables on 101
    points (sto in [0, 1] with c_s_surf = sto c_s_max; c_e in [0, 4000] mol/m3), each table saying
    in ``fixed`` at which values the other arguments were held (c_e at the set's initial
    electrolyte concentration, sto at 0.5), functions of T
    at 273.15, 298.15 and 318.15 K, plus PyBaMM's eSOH stoichiometry window. Needs pybamm."""
    import inspect
    import json
    import numbers

    import pybamm

    pv = parameter_values
    sto = np.linspace(0.0, 1.0, 101)
    ce = np.linspace(0.0, 4000.0, 101)

    def required(fn):
        # the arguments PyBaMM passes (Ai2020's thermodynamic factor adds ones with defaults)
        return [n for n, q in inspect.signature(fn).parameters.items() if q.default is q.empty]

    def value(fn, **kw):
        # kw names exactly the required arguments (tables() dispatches on them)
        try:
            v = fn(**{a: pybamm.Scalar(float(x)) for a, x in kw.items()})
            # functions may call other parameters of the set (Ecker2015's D_e uses its kappa)
            v = pv.process_symbol(v).evaluate() if isinstance(v, pybamm.Symbol) else v
            v = float(np.asarray(v).reshape(-1)[0])
            return v if np.isfinite(v) else None
        except Exception:
            return None

    def tables(key, fn):
        names = required(fn)
        side = "negative" if key.startswith("Negative") else "positive"
        cmax = pv.get(f"Maximum concentration in {side} electrode [mol.m-3]", 1.0)
        out = []
        if names == ["sto"]:
            out.append({"vary": "sto", "fixed": {}, "x": sto.tolist(), "y": [value(fn, sto=x) for x in sto]})
        elif names == ["sto", "T"]:
            for t in _T_TABLES_K:
                out.append({"vary": "sto", "fixed": {"T": t}, "x": sto.tolist(), "y": [value(fn, sto=x, T=t) for x in sto]})
        elif names == ["c_e", "c_s_surf", "c_s_max", "T"]:
            # at the set's initial electrolyte concentration (the mapper reads it from "fixed")
            ce0 = float(pv.get("Initial concentration in electrolyte [mol.m-3]", 1000.0))
            for t in _T_TABLES_K:
                out.append({"vary": "sto", "fixed": {"T": t, "c_e": ce0}, "x": sto.tolist(),
                            "y": [value(fn, c_e=ce0, c_s_surf=x * cmax, c_s_max=cmax, T=t) for x in sto]})
            for t in _T_TABLES_K:
                out.append({"vary": "c_e", "fixed": {"T": t, "sto": 0.5}, "x": ce.tolist(),
                            "y": [value(fn, c_e=c, c_s_surf=0.5 * cmax, c_s_max=cmax, T=t) for c in ce]})
        elif names == ["c_e", "T"]:
            for t in _T_TABLES_K:
                out.append({"vary": "c_e", "fixed": {"T": t}, "x": ce.tolist(), "y": [value(fn, c_e=c, T=t) for c in ce]})
        elif names == ["c_e"]:
            out.append({"vary": "c_e", "fixed": {}, "x": ce.tolist(), "y": [value(fn, c_e=c) for c in ce]})
        return out

    params: Dict[str, Any] = {}
    for key in pv.keys():
        v = pv[key]
        if isinstance(v, numbers.Number):
            params[key] = float(v)
        elif callable(v):
            params[key] = {"type": "function", "name": getattr(v, "__name__", ""), "tables": tables(key, v)}
    x0, x100, y100, y0 = (float(a) for a in pybamm.lithium_ion.get_min_max_stoichiometries(pv))
    export = {
        "parameter_set": "pybamm",
        "pybamm_version": pybamm.__version__,
        "esoh": {
            "x_0 (negative sto at 0% SOC)": x0,
            "x_100 (negative sto at 100% SOC)": x100,
            "y_0 (positive sto at 0% SOC)": y0,
            "y_100 (positive sto at 100% SOC)": y100,
        },
        "parameters": params,
    }
    json.dumps(export)  # fail here, not later, if anything is not serialisable
    return export


def from_pybamm(parameter_values) -> Parameters:
    """fastcharge parameters from a ``pybamm.ParameterValues`` (e.g.
    ``pybamm.ParameterValues("Chen2020")``): exported with ``export_pybamm`` and mapped;
    ``ValueError`` names any parameter that cannot be mapped."""
    import json

    try:
        export = export_pybamm(parameter_values)
    except KeyError as e:
        # PyBaMM's own lookup (e.g. the eSOH of a composite or MSMR electrode) found no such
        # parameter: those electrode models are not mapped
        raise ValueError(f"PyBaMM parameter set: {e.args[0] if e.args else e} (not mapped)") from e
    return Parameters.from_pybamm_json_str(json.dumps(export))


def _merge(base: Dict[str, Any], over: Dict[str, Any], path: str) -> Dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if k not in base:
            raise ValueError(f"{path}{k}: not a setting (allowed: {', '.join(sorted(base))})")
        if isinstance(base[k], dict) and isinstance(v, dict):
            out[k] = _merge(base[k], v, f"{path}{k}.")
        else:
            out[k] = v
    return out


def montecarlo_spec(**overrides: Any) -> Dict[str, Any]:
    """Issue 10's Monte Carlo sweep as a dict (the JSON of the Rust ``MonteCarloSpec``) with
    ``overrides`` merged in at any depth (``sensors={"current": {"sigma": 0.02}}`` keeps the
    current offset). Unknown names are refused. As on the command line, the EKF carries the
    thermal parameters' spread of ``mismatch`` (σ = half-width/√3) unless
    ``ekf={"parameter_std": ...}`` is given, and a 3 % error of its model's heat, and
    identifies the four (``ekf={"identify": "none"}`` considers them only).

    Fields: ``candidates`` (``"mpc-rti+ekf"``, ``"mpc-rti+open-loop"``, ``"mpc+ekf"`` (the
    SQP MPC), ``"pid+ekf"``, ``"pid+open-loop"``, ``"…+oracle"``), ``samples``, ``seed``, ``ambient_c``, ``soc_start``, ``soc_target``,
    ``sensors`` (σ, bias, quantum per channel in V, K, A; ``sample_period_s``), ``mismatch``
    (half-widths of the uniform draws), ``initial_soc_error``, ``initial_temperature_error_k``,
    ``plant_grid``, ``model_grid`` (dicts as the default's: ``{"scheme": "finite_volume",
    "radial_intervals": 10, "negative_intervals": 5, "separator_intervals": 3,
    "positive_intervals": 5, "radial_growth": 1.0}`` is the CLI's ``10,5,3,5``),
    ``estimator_grid`` (None, or such a dict: the EKF on its own coarser grid, its estimate
    carried onto ``model_grid``), ``backoff``,
    ``ekf``, ``judge``."""
    import json

    spec = _merge(json.loads(_montecarlo_default_spec()), overrides, "")
    for k in ("plant_grid", "model_grid"):
        if not isinstance(spec[k], dict):
            raise ValueError(
                f"{k}: value {spec[k]!r} (allowed: a dict of the grid's fields, as the default's "
                f"{json.loads(_montecarlo_default_spec())[k]!r})"
            )
    if "mismatch" in overrides and "parameter_std" not in overrides.get("ekf", {}):
        w = spec["mismatch"]
        std = spec["ekf"]["parameter_std"]
        for k in ("r_in", "core_heat_capacity", "surface_heat_capacity"):
            std[k] = w[k] / 3.0**0.5
    return spec


class Sweep:
    """A finished Monte Carlo sweep: ``summary_csv``, ``summary_md`` and ``samples_csv``
    (the texts ``fastcharge montecarlo`` writes: the same samples give the same summary bit for
    bit, whichever engine ran them), ``summary`` (one dict per candidate), ``spec``."""

    def __init__(self, spec: Dict[str, Any], summary_csv: str, summary_md: str, samples_csv: str):
        import csv
        import io

        self.spec = spec
        self.summary_csv = summary_csv
        self.summary_md = summary_md
        self.samples_csv = samples_csv
        rows = list(csv.DictReader(io.StringIO(summary_csv)))
        self.summary = [
            {k: (v if k == "candidate" else float(v)) for k, v in r.items()} for r in rows
        ]

    def write(self, out_dir: str) -> None:
        """Writes samples.csv, summary.csv and summary.md into ``out_dir`` (created)."""
        import os

        os.makedirs(out_dir, exist_ok=True)
        for name, text in [
            ("samples.csv", self.samples_csv),
            ("summary.csv", self.summary_csv),
            ("summary.md", self.summary_md),
        ]:
            with open(os.path.join(out_dir, name), "w", encoding="utf-8") as f:
                f.write(text)

    def __repr__(self) -> str:
        return self.summary_md


def sweep(
    spec: Optional[Dict[str, Any]] = None,
    *,
    engine: str = "local",
    tasks: Optional[int] = None,
    address: Optional[str] = None,
    parameters: Optional[Parameters] = None,
    **overrides: Any,
) -> Sweep:
    """Runs a Monte Carlo sweep (``spec`` from :func:`montecarlo_spec`, else issue 10's with
    ``overrides``) and summarises it.

    ``engine="local"``: this process, every core (the compiled core's threads, no GIL).
    ``engine="ray"``: the samples split into ``tasks`` Ray tasks (default 4 per CPU of the
    cluster), one thread each, on the Ray cluster at ``address`` (``None``: the one
    ``ray.init()`` finds or starts; ``"auto"`` or ``"ray://host:10001"`` for a cluster).
    ``engine="dask"``: the same split into ``tasks`` Dask tasks (default 4 per worker thread)
    on the Dask distributed scheduler at ``address`` (``None``: the current client's, else a
    local cluster of one single-threaded worker process per core, closed afterwards;
    ``"tcp://host:8786"`` for a cluster). Every sample draws from its own seeded stream, so
    any split on any engine gives the same summary bit for bit.
    ``parameters``: the cell (default the built-in VTC5A)."""
    import json

    if spec is None:
        spec = montecarlo_spec(**overrides)
    elif overrides:
        raise ValueError("give either spec or overrides, not both")
    text = json.dumps(spec)
    _montecarlo_run(text, [], parameters)  # checks the spec (naming the field) before any work
    n = int(spec["samples"])
    if engine == "local":
        parts = [_montecarlo_run(text, list(range(n)), parameters)]
    elif engine == "ray":
        parts = _ray_run(text, n, tasks, address, parameters)
    elif engine == "dask":
        parts = _dask_run(text, n, tasks, address, parameters)
    else:
        raise ValueError(f'engine: value {engine!r} (allowed: "local", "ray", "dask")')
    summary_csv, summary_md, samples_csv = _montecarlo_summary(text, parts, parameters)
    return Sweep(spec, summary_csv, summary_md, samples_csv)


def _check_tasks(tasks: Any, n: int) -> None:
    if not (isinstance(tasks, int) and not isinstance(tasks, bool) and 1 <= tasks <= n):
        raise ValueError(f"tasks: value {tasks!r} (allowed: a whole number in 1..={n})")


def _shard(text: str, indices: list, cell: Optional[str]) -> str:
    """One engine task: the samples ``indices`` on one thread (the engine owns the cores)."""
    import fastcharge as fc

    p = fc.Parameters.from_toml_str(cell) if cell is not None else None
    return fc._core._montecarlo_run(text, indices, p, 1)


def _dask_run(text: str, n: int, tasks: Optional[int], address: Optional[str], parameters) -> list:
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as e:
        raise ImportError('engine="dask" needs Dask distributed: pip install "dask[distributed]"') from e
    if tasks is not None:
        _check_tasks(tasks, n)  # before any cluster starts
    cluster, own = None, True
    if address is not None:
        client = Client(address, set_as_default=False)
    else:
        try:
            client, own = Client.current(), False
        except ValueError:
            cluster = LocalCluster(threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster, set_as_default=False)
    try:
        if tasks is None:
            tasks = max(1, min(n, 4 * sum(client.nthreads().values())))
        _check_tasks(tasks, n)
        cell = parameters.to_toml() if parameters is not None else None
        futures = [
            client.submit(_shard, text, list(range(i, n, tasks)), cell, pure=False)
            for i in range(tasks)
        ]
        return client.gather(futures)
    finally:
        # what this call opened it closes (a cluster at `address` keeps running)
        if own:
            client.close()
        if cluster is not None:
            cluster.close()


def _ray_run(text: str, n: int, tasks: Optional[int], address: Optional[str], parameters) -> list:
    try:
        import ray
    except ImportError as e:
        raise ImportError('engine="ray" needs Ray: pip install "ray>=2"') from e
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    if tasks is None:
        tasks = max(1, min(n, 4 * int(ray.cluster_resources().get("CPU", 1))))
    _check_tasks(tasks, n)
    cell = parameters.to_toml() if parameters is not None else None
    shard = ray.remote(num_cpus=1)(_shard)
    refs = [shard.remote(text, list(range(i, n, tasks)), cell) for i in range(tasks)]
    return ray.get(refs)


class Fit:
    """What :func:`fit` found: ``report`` (the dict of ``report.json``: ``parameters`` with
    values, 95 % intervals and the identifiability verdict, ``correlations``, errors per charge
    before and after on the training and held-out charges), ``parameters`` (the fitted cell as
    :class:`Parameters`) and ``chamber_r_out_k_per_w``."""

    def __init__(self, report: Dict[str, Any], parameters: "Parameters"):
        self.report = report
        self.parameters = parameters
        self.chamber_r_out_k_per_w = report["chamber_r_out_k_per_w"]

    def values(self) -> Dict[str, float]:
        """The fitted values by name (multipliers; the chamber's R_out in K/W)."""
        return {p["name"]: p["value"] for p in self.report["parameters"]}

    def __repr__(self) -> str:
        rows = ", ".join(f"{k}={v:.4g}" for k, v in self.values().items())
        return f"Fit({rows}; {self.report['termination']})"


def fit(
    data: Any,
    params: str = "thermal",
    *,
    parameters: Optional["Parameters"] = None,
    train_every: int = 4,
    weights: Optional[Dict[str, float]] = None,
    from_s: float = 5.0,
    max_evaluations: int = 60,
    grid: str = "converged",
    surface: str = "modelled",
    chamber_by_temperature: bool = False,
) -> Fit:
    """Fits ``params`` ("thermal": r_in, c_core, c_surface, r_out_chamber; "electrochemical":
    d_s_neg, d_s_pos, k_neg, k_pos, r_film, d_e, kappa, ocv_offset; "balancing": window_neg,
    window_pos; "arrhenius": ea_k_neg, ea_k_pos, ea_d_s_neg, ea_d_s_pos, ea_electrolyte
    (multipliers on the activation energies); "entropic": entropic_low, entropic_high (the
    OCV's ∂U/∂T in mV/K at 0 and 100 % SOC: the reversible heat), entropic_25, entropic_50 (its
    departures from the line between at 25 and 50 % SOC); "hysteresis": hysteresis_ref (the OCV
    hysteresis' H_ref, V) and hysteresis_slope (its ∂H/∂T, mV/K: the voltage's move with
    temperature that is not reversible heat); alpha (a multiplier on the charge-transfer
    coefficient α, within [0.5, 1.6]); "all"; or names, comma-separated, as ``fastcharge fit --params``) of
    ``parameters`` (default the built-in VTC5A) to measured charges: ``data`` a directory or
    file path, or a list of them (CSV with ``time_s, current_A, voltage_V, T_surf_C``). The options are those of ``fastcharge fit``:
    one charge in ``train_every`` is trained on, the rest held out; ``weights`` per mV of
    voltage and per K of surface temperature, ``{"v": 0.1, "t": 1.0}`` by default;
    ``surface="measured"`` takes the measured surface temperature as the model's input (TUM's
    protocol: the voltage alone is fitted, weights ``{"v": 1.0, "t": 0.0}``); ``surface="split"``
    fits each channel as it is validated: the voltage on a run with the measured surface as
    input, the surface temperature on the two-node run (two runs per charge);
    ``chamber_by_temperature=True`` then calibrates the test chamber's R_out per chamber
    temperature on the training charges, the fitted cell held (``report["chamber_by_temperature"]``:
    each set point's R_out and its held-out charges' errors). With an entropic coefficient
    fitted (modelled or split surface), ``report["entropic_readings"]`` holds each charge of at most
    1.5C read as by a calorimeter: ∂U/∂T in V/K by 10 % of SOC from its measured surface
    temperature through the fitted network, independent of the fitted coefficient."""
    import json

    paths = [str(data)] if isinstance(data, (str, os.PathLike)) else [str(d) for d in data]
    # the value itself is checked by the core (one list of the allowed values)
    w = {"v": 1.0, "t": 0.0} if surface == "measured" else {"v": 0.1, "t": 1.0}
    for k, v in (weights or {}).items():
        if k not in ("v", "t"):
            raise ValueError(f"weights: key {k!r} (allowed: 'v' per mV, 't' per K)")
        w[k] = float(v)
    text, fitted = _fit(
        paths,
        params,
        parameters,
        train_every,
        w["v"],
        w["t"],
        from_s,
        max_evaluations,
        grid,
        surface,
        chamber_by_temperature,
    )
    return Fit(json.loads(text), fitted)
