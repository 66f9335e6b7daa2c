"""Tests of the Python package (run with pytest after `maturin develop` or installing the wheel)."""

import math

import numpy as np
import pytest

import fastcharge


def test_cell_steps_and_counts_charge():
    cell = fastcharge.Cell(soc=0.2, ambient_c=20.0)
    cap = cell.capacity_ah
    y = None
    for _ in range(60):
        y = cell.step(current_a=5.0, r_out_k_per_w=14.0, dt_s=1.0)
    assert cell.time_s == 60.0
    assert abs(y["soc"] - (0.2 + 5.0 * 60 / 3600 / cap)) < 1e-6
    assert 3.4 < y["voltage_v"] < 4.2
    assert 0.0 < y["anode_potential_v"] < 0.3
    assert y["core_temperature_k"] > 293.15


def test_state_round_trip_reproduces_the_future():
    cell = fastcharge.Cell(soc=0.5)
    cell.step(8.0)
    snap = cell.state()
    a = [cell.step(8.0)["voltage_v"] for _ in range(5)]
    cell.set_state(snap)
    b = [cell.step(8.0)["voltage_v"] for _ in range(5)]
    assert a == b
    with pytest.raises(ValueError, match="length"):
        cell.set_state({**snap, "x": [1.0, 2.0]})
    with pytest.raises(ValueError, match="step_hint_s"):
        cell.set_state({**snap, "step_hint_s": float("nan")})
    with pytest.raises(ValueError, match="jump_step"):
        cell.set_state({**snap, "jump_step": -1.0})


def test_parameters_get_set_and_errors():
    p = fastcharge.vtc5a()
    assert p.get("negative.particle_radius_m") == 7e-6
    assert "thermal.r_in_k_per_w" in p.fields()
    p.set("ageing.capacity_fraction", 0.9)
    assert abs(p.usable_capacity_ah - 0.9 * 2.52) < 1e-12
    with pytest.raises(ValueError, match="negative.thickness_m"):
        p.set("negative.thickness_m", -1.0)
    # unchanged after a rejected set
    assert p.get("negative.thickness_m") > 0
    with pytest.raises(ValueError, match="no such field"):
        p.get("negative.nope")
    q = fastcharge.Parameters.from_toml_str(p.to_toml())
    assert q.get("ageing.capacity_fraction") == 0.9


def test_bad_input_is_a_value_error_naming_the_field():
    with pytest.raises(ValueError, match="soc"):
        fastcharge.Cell(soc=1.5)
    with pytest.raises(ValueError, match="grid"):
        fastcharge.Cell(grid="1,2")
    cell = fastcharge.Cell()
    with pytest.raises(ValueError, match="current_a"):
        cell.step(float("nan"))
    with pytest.raises(ValueError, match="dt_s"):
        cell.step(1.0, dt_s=-1.0)
    with pytest.raises(ValueError, match="controller"):
        fastcharge.charge("bang-bang")
    with pytest.raises(ValueError, match="rtol"):
        fastcharge.Cell(rtol=0.5)
    with pytest.raises(ValueError, match="ambient_c"):
        fastcharge.Cell(ambient_c=float("nan"))
    with pytest.raises(ValueError, match="ambient_c"):
        fastcharge.charge("pid", ambient_c=-300.0)


def test_default_tolerance_is_close_to_a_tight_run_under_jumping_current():
    # a new current every second, as a user's own controller steps the cell
    currents = [3.0 + 4.0 * ((k * 7919) % 101) / 100.0 for k in range(60)]
    loose, tight = fastcharge.Cell(soc=0.3), fastcharge.Cell(soc=0.3, rtol=1e-9)
    worst = max(
        abs(loose.step(i)["voltage_v"] - tight.step(i)["voltage_v"]) for i in currents
    )
    assert worst < 5e-5


def test_simulate_returns_numpy_columns():
    r = fastcharge.simulate(current_a=6.0, until_soc=0.3, grid="paper")
    assert isinstance(r.voltage_v, np.ndarray) and len(r) == len(r.time_s) > 100
    assert r.summary["end_reason"]["reason"] == "soc_target"
    assert np.all(np.isfinite(r.voltage_v))
    assert abs(r.soc[-1] - 0.3) < 2e-3


def test_cccv_holds_the_voltage():
    r = fastcharge.simulate(cccv=(15.0, 4.2), until_soc=0.8, grid="paper")
    # the CV current comes from the controller's own prediction model; the plant integrates
    # with its own error control, so the hold is exact to integration error (µV)
    assert r.voltage_v.max() <= 4.2 + 1e-4
    assert r.voltage_v[-1] >= 4.2 - 1e-4
    assert r.current_a[-1] < 15.0


def test_mpc_and_pid_charge_within_limits():
    mpc = fastcharge.charge("mpc", grid="paper", soc_start=0.5, soc_target=0.6, mode="rti")
    pid = fastcharge.charge("pid", grid="paper", soc_start=0.5, soc_target=0.6)
    for r in (mpc, pid):
        assert r.summary["end_reason"]["reason"] == "soc_target"
    assert mpc.anode_potential_v.min() >= 0.044
    assert mpc.voltage_v.max() <= 4.201
    assert mpc.summary["step_ms_median"] > 0.0
    # from rest the MPC ramps (β = 10) while the PID jumps to 15 A: on so short a charge the
    # PID is a few seconds faster; both end at the target
    assert pid.summary["charge_time_s"] < 200 and mpc.summary["charge_time_s"] < 200


def test_to_pandas_when_available():
    pd = pytest.importorskip("pandas")
    r = fastcharge.simulate(current_a=2.0, duration_s=10.0, grid="paper")
    df = r.to_pandas()
    assert list(df.columns) == list(fastcharge.COLUMNS)
    assert math.isclose(df["time_s"].iloc[-1], 10.0)


def test_own_controller_example_runs():
    import pathlib
    import subprocess
    import sys

    ex = pathlib.Path(__file__).resolve().parents[3] / "examples" / "own_controller.py"
    out = subprocess.run([sys.executable, str(ex)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "to SOC" in out.stdout


def test_fixed_map_method_agrees_with_adaptive():
    a = fastcharge.Cell(soc=0.3)
    b = fastcharge.Cell(soc=0.3, method="map")
    for i in [2.0, 10.0, 5.0, 12.0, 0.0, 7.0]:
        ya, yb = a.step(i), b.step(i)
        assert abs(ya["voltage_v"] - yb["voltage_v"]) < 2e-3
        assert abs(ya["anode_potential_v"] - yb["anode_potential_v"]) < 2e-3
    with pytest.raises(ValueError, match="method"):
        fastcharge.Cell(method="euler")


import os
import pathlib

_REF = pathlib.Path(os.environ.get("FASTCHARGE_REFERENCE", pathlib.Path(__file__).resolve().parents[4] / "shared" / "reference"))
_CHEN = _REF / "pybamm" / "Chen2020"


@pytest.mark.skipif(not (_CHEN / "parameters.json").exists(), reason="PyBaMM reference data absent")
def test_chen2020_export_matches_pybamm_spme_csv():
    """Reads the reference CSV (always runs where the data are): PyBaMM's SPMe, isothermal, 1C
    charge; fastcharge driven by the same current stays within 5 mV RMSE."""
    import csv

    p = fastcharge.Parameters.from_pybamm_json(str(_CHEN / "parameters.json"))
    rows = list(csv.DictReader(open(_CHEN / "SPMe_isothermal_a_cc_charge_1C.csv")))
    cell = fastcharge.Cell(parameters=p, soc=0.1, ambient_c=25.0, thermal="isothermal")
    err = []
    for r0, r1 in zip(rows[:-2], rows[1:-1]):
        i = 0.5 * (float(r0["current_A"]) + float(r1["current_A"]))
        y = cell.step(i, r_out_k_per_w=p.get("thermal.r_out_min_k_per_w"), dt_s=float(r1["time_s"]) - float(r0["time_s"]))
        err.append(y["voltage_v"] - float(r1["voltage_V"]))
    rmse = float(np.sqrt(np.mean(np.square(err))))
    assert len(err) > 2000 and rmse < 5e-3, rmse


def test_from_pybamm_when_pybamm_is_importable():
    pybamm = pytest.importorskip("pybamm")
    p = fastcharge.from_pybamm(pybamm.ParameterValues("Chen2020"))
    assert abs(p.get("capacity.capacity_ah") - 5.1532) < 1e-3
    assert p.get("voltage_form") == "pybamm"
    pv = pybamm.ParameterValues("Chen2020")
    pv["Negative electrode OCP entropic change [V.K-1]"] = -1e-4
    q = fastcharge.from_pybamm(pv)
    assert q.get("negative.entropic_change.reference_temperature_k") == 298.15
    assert "entropic_change" in q.to_toml()
    with pytest.raises(ValueError, match="Contact resistance"):
        pv = pybamm.ParameterValues("Chen2020")
        pv["Contact resistance [Ohm]"] = 0.01
        fastcharge.from_pybamm(pv)


@pytest.mark.parametrize("name,ambient_k,thermal", [
    ("Ecker2015", 298.15, "isothermal"),   # per-region electrolyte Bruggeman; D_e calls its kappa
    ("OKane2022", 298.15, "isothermal"),   # solid transport efficiency (1 - eps)^b_s
    ("Marquis2019", 283.15, "isothermal"),  # entropic change: the OCP away from T_ref
    ("Mohtat2020", 298.15, "lumped"),      # entropic change: reversible heat (it cools here)
    ("NCA_Kim2011", 283.15, "isothermal"),  # D_e(c, T) not separable: tables in 1/T
])
def test_other_pybamm_sets_match_pybamm_spme(name, ambient_k, thermal):
    """fastcharge's SPMe against PyBaMM's on sets that need more of the mapping than Chen2020:
    1C charge from 10 % SOC, voltage within 5 mV RMSE and, lumped, temperature within 0.05 K."""
    pybamm = pytest.importorskip("pybamm")
    pv = pybamm.ParameterValues(name)
    pv["Ambient temperature [K]"] = ambient_k
    pv["Initial temperature [K]"] = ambient_k
    p = fastcharge.from_pybamm(pv)
    i_1c = pv["Nominal cell capacity [A.h]"]
    cut = pv["Upper voltage cut-off [V]"]
    exp = pybamm.Experiment([f"Charge at {i_1c} A for 1800 seconds or until {cut} V"], period="10 seconds")
    # no heat of mixing: the model has none (PyBaMM 26.12 turned it on by default, which
    # moved Mohtat2020's lumped temperature by 0.06 K)
    model = pybamm.lithium_ion.SPMe(options={"thermal": thermal, "heat of mixing": "false"})
    sol = pybamm.Simulation(model, parameter_values=pv, experiment=exp).solve(initial_soc=0.1)
    t, v = sol["Time [s]"].entries, sol["Voltage [V]"].entries
    temp = sol["Volume-averaged cell temperature [K]"].entries
    r = fastcharge.simulate(current_a=i_1c, parameters=p, soc_start=0.1, ambient_c=ambient_k - 273.15,
                            isothermal=(thermal == "isothermal"),
                            r_out_k_per_w=p.get("thermal.r_out_min_k_per_w"), duration_s=float(t[-1]))
    keep = t >= 10.0
    err = np.interp(t[keep], r.time_s, r.voltage_v) - v[keep]
    rmse = float(np.sqrt(np.mean(err**2)))
    assert t[-1] > 1000.0 and rmse < 5e-3, rmse
    if thermal == "lumped":
        d_temp = np.interp(t, r.time_s, r.core_temperature_k) - temp
        assert abs(temp[-1] - temp[0]) > 0.1 and np.abs(d_temp).max() < 0.05, d_temp
    # the mapped set survives a TOML round trip exactly (entropic change, tables and all)
    q = fastcharge.Parameters.from_toml_str(p.to_toml())
    r2 = fastcharge.simulate(current_a=i_1c, parameters=q, soc_start=0.1, ambient_c=ambient_k - 273.15,
                             isothermal=(thermal == "isothermal"),
                             r_out_k_per_w=q.get("thermal.r_out_min_k_per_w"), duration_s=float(t[-1]))
    assert np.array_equal(r2.voltage_v, r.voltage_v)


def test_unmappable_pybamm_sets_are_refused_by_name():
    pybamm = pytest.importorskip("pybamm")
    # Ai2020's thermodynamic factor varies with temperature; fastcharge's is a function of c_e
    with pytest.raises(ValueError, match="Thermodynamic factor"):
        fastcharge.from_pybamm(pybamm.ParameterValues("Ai2020"))
    # a composite electrode (two phases) is not mapped
    with pytest.raises(ValueError, match="not mapped"):
        fastcharge.from_pybamm(pybamm.ParameterValues("Chen2020_composite"))


# --- issue 8: hardening (each case is the reproduction) -------------------------


@pytest.mark.parametrize("duration", [float("inf"), float("nan"), -1.0, 1e12])
def test_charge_needs_a_finite_horizon(duration):
    with pytest.raises(ValueError, match="max_duration_s"):
        fastcharge.charge("cccv", current_a=1.0, max_duration_s=duration)


def test_charge_that_cannot_end_names_its_horizon():
    r = fastcharge.charge("cccv", current_a=1.0, max_duration_s=20.0)
    assert r.summary["end_reason"]["reason"] == "duration"
    assert "duration reached (20 s)" in r.summary["end_reason_text"]


def test_a_long_call_honours_ctrl_c():
    import signal
    import time

    def interrupt(*_):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGALRM, interrupt)
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.2)
        t0 = time.perf_counter()
        with pytest.raises(KeyboardInterrupt):
            # ~1 h of MPC steps at 0 A: far longer than 0.2 s
            fastcharge.charge("mpc", soc_target=1.0, max_duration_s=3600.0, ambient_c=0.0)
        assert time.perf_counter() - t0 < 5.0
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


@pytest.mark.parametrize(
    "key,value",
    [
        ("time_s", float("nan")),
        ("last_current_a", float("nan")),
        ("last_current_a", 1e300),
        ("ambient_k", float("nan")),
        ("ambient_k", -10.0),
    ],
)
def test_set_state_checks_every_field(key, value):
    cell = fastcharge.Cell(soc=0.3)
    snap = cell.state()
    snap[key] = value
    with pytest.raises(ValueError, match=key):
        cell.set_state(snap)


@pytest.mark.parametrize("index,value", [(0, -5.0), (-1, -10.0), (-2, 1e4)])
def test_set_state_checks_the_state_vector(index, value):
    cell = fastcharge.Cell(soc=0.3)
    snap = cell.state()
    x = list(snap["x"])
    x[index] = value
    snap["x"] = x
    with pytest.raises(ValueError, match="state x"):
        cell.set_state(snap)
    # the cell is unchanged and steps on
    y = cell.step(6.0)
    assert all(math.isfinite(v) for v in y.values())


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_parameters_set_non_finite_names_the_field(value):
    p = fastcharge.vtc5a()
    with pytest.raises(ValueError, match="negative.thickness_m"):
        p.set("negative.thickness_m", value)


def test_measured_surface_temperature_needs_a_profile():
    with pytest.raises(ValueError, match="measured_surface_temperature"):
        fastcharge.simulate(current_a=6.0, measured_surface_temperature=True)


def test_negative_horizon_counts_are_value_errors():
    with pytest.raises(ValueError, match="n_fine"):
        fastcharge.charge("mpc", n_fine=-1)


def test_ambient_range_is_the_models_one():
    # the one range, −70 … 150 °C, everywhere; the upper end runs
    fastcharge.Cell(ambient_c=150.0).step(1.0)
    with pytest.raises(ValueError, match="ambient_c"):
        fastcharge.Cell(ambient_c=150.1)


def test_nonsense_inputs_are_errors_not_results():
    with pytest.raises((ValueError, RuntimeError)):
        fastcharge.simulate(current_a=1000.0)


def test_columns_are_the_one_table():
    r = fastcharge.simulate(current_a=6.0, until_soc=0.2)
    names = [c[0] for c in fastcharge._core.COLUMNS]
    assert list(fastcharge.COLUMNS) == names
    for c in names:
        assert len(getattr(r, c)) == len(r)
    y = fastcharge.Cell().step(2.0)
    groups = {c[0]: c[3] for c in fastcharge._core.COLUMNS}
    assert set(y) == {n for n, g in groups.items() if g not in ("controller", "estimator")}
    m = fastcharge.charge("mpc", soc_target=0.15)
    for k in ("softened_steps", "fallback_steps", "unchecked_warm_start_steps"):
        assert m.summary[k] >= 0
    assert m.summary["fallback_steps"] == int(m.fallback.sum())


# --- found by a second hostile probe ------------------------------------------------------


def test_map_steps_outside_the_range_are_errors():
    # a 20 A step from 85 % took the fixed map to 6.96 V; now the step is refused
    c = fastcharge.Cell(soc=0.85, method="map")
    with pytest.raises(RuntimeError):
        c.step(20.0, dt_s=10.0)
    # random stepping never returns a voltage outside the cell's window ± 1 V
    rng = np.random.default_rng(3)
    for method in ("map", "adaptive"):
        c = fastcharge.Cell(soc=0.5, method=method)
        for _ in range(400):
            try:
                y = c.step(float(rng.uniform(-20, 20)), dt_s=float(rng.uniform(0.1, 30)))
            except RuntimeError:
                break
            assert 1.5 <= y["voltage_v"] <= 5.2, y


def test_outputs_report_the_last_r_out_and_state_is_json_safe():
    import json

    c = fastcharge.Cell()
    c.step(5.0, r_out_k_per_w=4.2)
    assert c.outputs()["r_out_k_per_w"] == 4.2
    snap = json.loads(json.dumps(fastcharge.Cell().state(), allow_nan=False))
    c2 = fastcharge.Cell()
    c2.set_state(snap)
    bad = dict(snap)
    bad["time_S"] = 1.0
    with pytest.raises(ValueError, match="time_S"):
        c2.set_state(bad)


def test_charge_targets_and_ambients_that_cannot_charge_are_refused():
    with pytest.raises(ValueError, match="soc_target"):
        fastcharge.charge("mpc", soc_start=0.5, soc_target=0.3)
    with pytest.raises(ValueError, match="ambient_c"):
        fastcharge.charge("pid", ambient_c=45.0)
    with pytest.raises(ValueError, match="current_a"):
        fastcharge.charge("cccv", current_a=0.0)


def test_a_step_written_as_two_rows_at_one_time_is_refused(tmp_path):
    p = tmp_path / "step.csv"
    p.write_text("time_s,current_A\n0,5\n100,5\n100,-5\n200,-5\n")
    with pytest.raises(ValueError, match="data row 3"):
        fastcharge.simulate(profile=str(p))


def test_side_reactions_switch_and_report_lithium_lost():
    p = fastcharge.Parameters.vtc5a()
    assert p.side_reactions == "none"
    off = fastcharge.simulate(current_a=12.0, ambient_c=0.0, parameters=p, until_soc=0.6)
    assert np.all(off.capacity_loss_sei_ah == 0.0) and np.all(off.plated_lithium_ah == 0.0)
    # the separator potential is an output of every run, below the x-average on charge
    assert np.all(off.anode_potential_separator_v[1:] < off.anode_potential_v[1:])
    p.side_reactions = "sei,plating"
    assert p.side_reactions == "sei,plating"
    with pytest.raises(ValueError, match="allowed: none, sei, plating"):
        p.side_reactions = "lam"
    on = fastcharge.simulate(current_a=12.0, ambient_c=0.0, parameters=p, until_soc=0.6)
    assert on.capacity_loss_sei_ah[0] == 0.0 and on.capacity_loss_sei_ah[-1] > 0.0
    assert on.capacity_loss_plating_ah[-1] > 1e-4
    assert np.all(np.diff(on.capacity_loss_sei_ah) >= 0.0)
    s = on.summary
    assert s["capacity_loss_plating_ah"] == pytest.approx(on.capacity_loss_plating_ah[-1])
    # the keyword does the same as the property
    kw = fastcharge.simulate(current_a=12.0, ambient_c=0.0, until_soc=0.6, side_reactions="sei,plating")
    assert kw.summary["capacity_loss_sei_ah"] == pytest.approx(s["capacity_loss_sei_ah"])
    p.side_potential = "separator"
    worst = fastcharge.simulate(current_a=12.0, ambient_c=0.0, parameters=p, until_soc=0.6)
    assert worst.summary["capacity_loss_plating_ah"] > s["capacity_loss_plating_ah"]
    with pytest.raises(ValueError, match="side_potential"):
        p.side_potential = "middle"


def test_mpc_can_hold_the_separator_potential():
    r = fastcharge.charge("mpc", ambient_c=0.0, soc_target=0.4, anode_potential_at="separator")
    assert r.summary["min_anode_potential_separator_v"] >= 0.044
    with pytest.raises(ValueError, match="anode_potential_at"):
        fastcharge.charge("mpc", anode_potential_at="middle")


def test_cycle_returns_dataframe_ready_columns():
    c = fastcharge.cycle("cccv15", cycles=3, skip=2, grid="8,4,3,4", rest_s=300.0)
    assert c.protocol == "CCCV-15A" and c.stopped is None and len(c) == 2
    assert list(c.cycle) == [2.0, 3.0] and list(c.simulated_cycle) == [1.0, 3.0]
    assert np.all(np.diff(c.capacity_loss_sei_ah) > 0.0)
    assert c.capacity_ah[-1] < c.initial_capacity_ah
    assert set(["capacity_ah", "dead_lithium_ah", "charge_time_s"]) <= set(c.columns)
    with pytest.raises(ValueError, match="controller"):
        fastcharge.cycle("lqr", cycles=1)
    with pytest.raises(ValueError, match="cycles"):
        fastcharge.cycle("cccv6", cycles=0)


def test_side_reaction_settings_are_consistent():
    p = fastcharge.Parameters.vtc5a()
    p.side_potential = "x-average"  # the CLI's spelling
    assert p.side_potential == "x_average"
    assert "x_average" in p.to_toml()
    assert fastcharge.Parameters.from_toml_str(p.to_toml()).side_potential == "x_average"
    with pytest.raises(ValueError, match="apply to"):
        fastcharge.charge("cccv", anode_potential_at="separator")
    with pytest.raises(ValueError, match="initial_plated_concentration_mol_per_m3"):
        p.set("side_reactions.plating.initial_plated_concentration_mol_per_m3", 1e5)
    # a cycle run records which side reactions ran: the set's own when it enables some
    p.side_reactions = "sei"
    c = fastcharge.cycle("cccv15", cycles=1, grid="8,4,3,4", rest_s=60.0, parameters=p)
    assert c.side_reactions == "sei" and np.all(c.dead_lithium_ah == 0.0)


_COARSE = {
    "radial_intervals": 8,
    "negative_intervals": 4,
    "separator_intervals": 2,
    "positive_intervals": 4,
    "radial_growth": 1.0,
}


def _small_sweep_spec():
    return fastcharge.montecarlo_spec(
        candidates=["pid+ekf", "pid+open-loop"],
        samples=6,
        soc_target=0.3,
        plant_grid=_COARSE,
        model_grid=_COARSE,
    )


def test_sweep_runs_locally_and_reports_per_candidate():
    s = fastcharge.sweep(_small_sweep_spec())
    assert [c["candidate"] for c in s.summary] == ["pid+ekf", "pid+open-loop"]
    for c in s.summary:
        assert c["samples"] == 6
        assert 0.0 <= c["violation_ci_low"] <= c["violation_probability"] <= c["violation_ci_high"] <= 1.0
        assert all(math.isfinite(v) for k, v in c.items() if k != "candidate")
    assert s.samples_csv.count("\n") == 1 + 12
    assert "violation probability" in s.summary_md


def test_sweep_on_a_local_ray_instance_gives_the_same_summary():
    ray = pytest.importorskip("ray")
    spec = _small_sweep_spec()
    local = fastcharge.sweep(spec)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        for tasks in (None, 4):
            r = fastcharge.sweep(spec, engine="ray", tasks=tasks)
            assert r.summary_csv == local.summary_csv
            assert r.summary_md == local.summary_md
    finally:
        ray.shutdown()


def test_sweep_on_a_local_dask_cluster_gives_the_same_summary():
    pytest.importorskip("dask.distributed")
    spec = _small_sweep_spec()
    local = fastcharge.sweep(spec)
    for tasks in (None, 5):
        # no address and no client: a local cluster of 2 worker processes, closed afterwards
        r = fastcharge.sweep(spec, engine="dask", tasks=tasks)
        assert r.summary_csv == local.summary_csv
        assert r.summary_md == local.summary_md
    with pytest.raises(ValueError, match="tasks"):
        fastcharge.sweep(spec, engine="dask", tasks=0)
    with pytest.raises(ValueError, match="tasks"):
        fastcharge.sweep(spec, engine="dask", tasks=True)
    # the sweep closes what it opened: no client is left behind as the default
    from dask.distributed import Client

    with pytest.raises(ValueError):
        Client.current()


def test_sweep_runs_the_real_time_mpc_on_a_reduced_state_filter():
    """The study's MPC is the real-time one; a reduced-state filter (its own grid, carried onto
    the MPC's) and analysed parameters pass through the spec; a state map onto the TUM scheme
    is refused by name."""
    assert fastcharge.montecarlo_spec()["candidates"][0] == "mpc-rti+ekf"
    coarser = dict(fastcharge.montecarlo_spec(model_grid=_COARSE)["model_grid"])
    coarser.update(radial_intervals=6, negative_intervals=3, positive_intervals=3)
    spec = fastcharge.montecarlo_spec(
        candidates=["mpc-rti+ekf"],
        samples=2,
        soc_target=0.3,
        plant_grid=_COARSE,
        model_grid=_COARSE,
        estimator_grid=coarser,
        ekf={"analysed": {"film_resistance": 0.115}},
    )
    (c,) = fastcharge.sweep(spec).summary
    assert c["candidate"] == "mpc-rti+ekf" and c["samples"] == 2 and c["failed"] == 0
    with pytest.raises(ValueError, match="estimator_grid"):
        fastcharge.sweep(fastcharge.montecarlo_spec(estimator_grid=dict(coarser, scheme="tum")))


def test_sweep_settings_are_named():
    with pytest.raises(ValueError, match="bogus"):
        fastcharge.montecarlo_spec(bogus=1)
    with pytest.raises(ValueError, match="sensors.noise"):
        fastcharge.montecarlo_spec(sensors={"noise": 1})
    # nested overrides keep their siblings; a mismatch override moves the EKF's considered σ
    s = fastcharge.montecarlo_spec(sensors={"current": {"sigma": 0.03}}, mismatch={"r_in": 0.1})
    assert s["sensors"]["current"]["bias"] == 0.02 and s["sensors"]["current"]["sigma"] == 0.03
    assert abs(s["ekf"]["parameter_std"]["r_in"] - 0.1 / 3**0.5) < 1e-12
    with pytest.raises(ValueError, match="samples"):
        fastcharge.sweep(fastcharge.montecarlo_spec(samples=0), engine="ray")
    with pytest.raises(ValueError, match="samples"):
        fastcharge.sweep(fastcharge.montecarlo_spec(samples=0))
    with pytest.raises(ValueError, match="engine"):
        fastcharge.sweep(_small_sweep_spec(), engine="spark")
    with pytest.raises(ValueError, match="plant_grid"):
        fastcharge.montecarlo_spec(plant_grid="8,4,2,4")
    with pytest.raises(ValueError, match="controller"):
        fastcharge.sweep(fastcharge.montecarlo_spec(candidates=["lqr+ekf"]))


_MEASURED = _REF / "vtc5a-measured"


def test_fit_refuses_bad_options_and_data_by_name(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,current_A,voltage_V\n0,1,3.5\n1,1,3.6\n")
    with pytest.raises(ValueError, match="c_cor"):
        fastcharge.fit(str(bad), "thermal,c_cor")
    with pytest.raises(ValueError, match="T_surf_C"):
        fastcharge.fit(str(bad))
    with pytest.raises(ValueError, match="weights"):
        fastcharge.fit(str(bad), weights={"x": 1.0})
    with pytest.raises(ValueError, match="voltage_weight_per_mv"):
        fastcharge.fit(str(bad), weights={"v": -1.0})
    with pytest.raises(ValueError, match="fit.surface.*split"):
        fastcharge.fit(str(bad), surface="guessed")
    # a split scores both channels: an unweighted one is refused by name
    with pytest.raises(ValueError, match="temperature_weight_per_k.*split"):
        fastcharge.fit(str(bad), weights={"v": 0.1, "t": 0.0}, surface="split")
    # the measured surface as input fits no surface-node parameter
    with pytest.raises(ValueError, match="no surface-node parameter"):
        fastcharge.fit(str(bad), "thermal", surface="measured")
    # the hysteresis' slope alone, on a cell without a hysteresis, would start on the kink
    # where H(T) is held at 0: refused, naming what to add
    good = tmp_path / "good.csv"
    good.write_text("time_s,current_A,voltage_V,T_surf_C\n0,1,3.5,20\n1,1,3.6,20\n2,1,3.6,20\n")
    with pytest.raises(ValueError, match="hysteresis_slope.*hysteresis_ref"):
        fastcharge.fit(str(good), "hysteresis_slope", train_every=1)


@pytest.mark.skipif(not _MEASURED.is_dir(), reason="measured VTC5A charges absent")
def test_fit_calibrates_the_chamber_by_its_temperature():
    files = sorted(_MEASURED.glob("US18650VTC5A_[12]C_*deg.csv"))
    f = fastcharge.fit(files, "r_in", train_every=2, grid="paper", chamber_by_temperature=True)
    groups = f.report["chamber_by_temperature"]
    assert len(groups) == 8
    assert [g["chamber_c"] for g in groups] == sorted(g["chamber_c"] for g in groups)
    for g in groups:
        assert 1.0 <= g["r_out_k_per_w"] <= 50.0
        assert g["train_charges"] + len(g["test_after"]) == 2


@pytest.mark.skipif(not _MEASURED.is_dir(), reason="measured VTC5A charges absent")
def test_fit_of_the_entropic_coefficient_reads_the_slow_charges():
    files = [_MEASURED / f"US18650VTC5A_{c}.csv" for c in ("1C_0deg", "1C_20deg", "3C_20deg")]
    f = fastcharge.fit(files, "entropic", train_every=1, grid="paper", max_evaluations=10)
    readings = f.report["entropic_readings"]
    # the two 1C charges are read, the 3C one is not (at most 1.5C), coldest first
    assert [r["case"] for r in readings] == ["US18650VTC5A_1C_0deg", "US18650VTC5A_1C_20deg"]
    for r in readings:
        assert len(r["dudt_v_per_k"]) == 10
        read = [v for v in r["dudt_v_per_k"] if v is not None]
        assert len(read) >= 6 and all(abs(v) < 2e-3 for v in read)
    # a fit without an entropic coefficient reads none
    assert "entropic_readings" not in fastcharge.fit(files[:1], "r_in", train_every=1, grid="paper").report


@pytest.mark.skipif(not _MEASURED.is_dir(), reason="measured VTC5A charges absent")
def test_fit_thermal_returns_report_and_parameters():
    f = fastcharge.fit(_MEASURED, "thermal", train_every=8, grid="paper")
    names = [p["name"] for p in f.report["parameters"]]
    assert names == ["r_in", "c_core", "c_surface", "r_out_chamber"]
    assert f.report["success"]
    before = np.mean([c["surface_temperature_rmse_k"] for c in f.report["test_before"]])
    after = np.mean([c["surface_temperature_rmse_k"] for c in f.report["test_after"]])
    assert after < 0.7 * before
    # the fitted set carries the fitted heat capacity and runs
    c0 = fastcharge.Parameters.vtc5a().get("thermal.core_heat_capacity_j_per_k")
    c1 = f.parameters.get("thermal.core_heat_capacity_j_per_k")
    assert c1 == pytest.approx(c0 * f.values()["c_core"], rel=1e-9)
    r = fastcharge.simulate(current_a=6.0, parameters=f.parameters, until_soc=0.3, grid="paper")
    assert np.all(np.isfinite(r.voltage_v))
    assert "chamber_by_temperature" not in f.report


def test_experiment_strings_run_with_their_meaning():
    ex = fastcharge.Experiment(["Charge at 6 A until 4.2 V", "Hold at 4.2 V until C/20", "Rest for 5 minutes"])
    assert len(ex) == 3 and len(ex * 2) == 6
    r = fastcharge.simulate(experiment=ex, soc_start=0.3, grid="paper")
    assert np.all(np.isfinite(r.voltage_v))
    assert r.voltage_v.max() <= 4.2 + 2e-3
    assert np.all(np.diff(r.time_s) > 0)
    # the rest: the last 5 minutes carry no current
    rest = r.time_s >= r.time_s[-1] - 300 + 1e-9
    assert np.all(r.current_a[rest] == 0.0)
    # a discharge is negative here (PyBaMM's "Discharge" current is positive in its own sign)
    d = fastcharge.simulate(experiment=["Discharge at 1C for 2 minutes"], soc_start=0.5, grid="paper")
    assert d.current_a[-1] == pytest.approx(-2.5)


def test_experiment_refuses_unknown_words_with_their_position():
    with pytest.raises(ValueError, match=r'experiment\[1\] "Charge at 6 A untl 4.2 V" at position 15'):
        fastcharge.Experiment(["Rest for 1 minute", "Charge at 6 A untl 4.2 V"])
    with pytest.raises(ValueError, match="drive cycles"):
        fastcharge.Experiment("Run US06 (A)")
    assert len(fastcharge.Experiment("Discharge at 5 W for 1 hour")) == 1
    with pytest.raises(ValueError, match="exactly one"):
        fastcharge.simulate(current_a=1.0, experiment=["Rest for 1 minute"])


def test_results_convert_to_a_bdf_table_and_round_trip_through_parquet(tmp_path):
    pd = pytest.importorskip("pandas")
    r = fastcharge.simulate(current_a=5.0, soc_start=0.2, until_soc=0.4, grid="paper")
    df = r.to_bdf()
    assert list(df.columns[:3]) == ["Test Time / s", "Current / A", "Voltage / V"]
    assert np.array_equal(df["Voltage / V"].to_numpy(), r.voltage_v)
    assert np.allclose(df["Surface Temperature / degC"], r.surface_temperature_k - 273.15)
    # 5 A for the run's time, in A h (the current is constant from the first record)
    assert df["Charging Capacity / Ah"].iloc[-1] == pytest.approx(5.0 * r.time_s[-1] / 3600, rel=1e-9)
    assert df["Discharging Capacity / Ah"].iloc[-1] == 0.0
    assert "core_temperature_k" in df.columns
    pytest.importorskip("pyarrow")
    p = tmp_path / "run.parquet"
    df.to_parquet(p)
    back = pd.read_parquet(p)
    assert list(back.columns) == list(df.columns) and np.array_equal(back.to_numpy(), df.to_numpy())


_BPX_CHEN = pathlib.Path(__file__).resolve().parents[2] / "fastcharge" / "tests" / "data" / "chen2020.bpx.json"


def _voltages(p, n=120, current_a=5.0):
    cell = fastcharge.Cell(parameters=p, soc=0.2, ambient_c=25.0)
    return [cell.step(current_a, r_out_k_per_w=p.get("thermal.r_out_max_k_per_w"), dt_s=5.0)["voltage_v"] for _ in range(n)]


def test_bpx_export_is_valid_bpx_and_reads_back():
    """Issue 12 item 1: our BPX files pass the `bpx` package's validation (CI installs it) and
    read back as the same cell; the PyBaMM-made Chen2020 BPX reads, writes and validates too."""
    bpx = pytest.importorskip("bpx")
    import warnings

    p = fastcharge.Parameters.vtc5a()
    text = p.to_bpx()
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        parsed = bpx.parse_bpx_str(text)
    assert parsed.header.model == "SPMe"
    assert parsed.parameterisation.cell.nominal_cell_capacity == p.get("capacity.nominal_capacity_ah")
    q = fastcharge.Parameters.from_bpx_str(text)
    assert max(abs(a - b) for a, b in zip(_voltages(p), _voltages(q))) < 1e-9
    chen = fastcharge.Parameters.from_bpx(str(_BPX_CHEN))
    assert abs(chen.get("capacity.capacity_ah") - 5.15) < 0.05
    bpx.parse_bpx_str(chen.to_bpx())
    again = fastcharge.Parameters.from_bpx_str(chen.to_bpx())
    assert max(abs(a - b) for a, b in zip(_voltages(chen), _voltages(again))) < 1e-9


def test_bpx_refusals_name_the_field():
    import json

    doc = json.loads(_BPX_CHEN.read_text())
    doc["Parameterisation"]["Positive electrode"]["Particle"] = {"Primary": {}, "Secondary": {}}
    with pytest.raises(ValueError, match="Positive electrode.*Particle.*blended"):
        fastcharge.Parameters.from_bpx_str(json.dumps(doc))
    doc = json.loads(_BPX_CHEN.read_text())
    doc["Parameterisation"]["Negative electrode"]["OCP [V]"] = "0.1 + exp(-x"
    with pytest.raises(ValueError, match="OCP.*position 13"):
        fastcharge.Parameters.from_bpx_str(json.dumps(doc))
    with pytest.raises(ValueError, match="cannot read"):
        fastcharge.Parameters.from_bpx("/nonexistent.json")


def test_our_bpx_runs_in_pybamm_when_importable():
    """PyBaMM reads our BPX of its own Chen2020 as it reads the file it came from (same voltage
    to 1 µV), and its SPMe gives the voltage of ours within 2 mV RMS over a 1C charge."""
    pybamm = pytest.importorskip("pybamm")
    import tempfile
    import warnings

    chen = fastcharge.Parameters.from_bpx(str(_BPX_CHEN))

    def pybamm_voltage(path):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # PyBaMM's defaulted State fields
            pv = pybamm.ParameterValues.create_from_bpx(str(path))
        sim = pybamm.Simulation(pybamm.lithium_ion.SPMe(), parameter_values=pv,
                                experiment=pybamm.Experiment(["Charge at 1C for 10 minutes (5 second period)"]))
        return np.array(sim.solve(initial_soc=0.2)["Voltage [V]"].entries)

    with tempfile.TemporaryDirectory() as d:
        f = pathlib.Path(d) / "chen.json"
        f.write_text(chen.to_bpx())
        v_ours_file = pybamm_voltage(f)
    v_their_file = pybamm_voltage(_BPX_CHEN)
    assert len(v_ours_file) == len(v_their_file) == 121
    assert np.max(np.abs(v_ours_file - v_their_file)) < 1e-6
    cell = fastcharge.Cell(parameters=chen, soc=0.2, ambient_c=25.0, thermal="isothermal")
    # PyBaMM's first sample is with the current on; compare from the first interval's end
    v_ours = np.array([cell.step(5.0, r_out_k_per_w=chen.get("thermal.r_out_max_k_per_w"), dt_s=5.0)["voltage_v"] for _ in range(120)])
    rmse = float(np.sqrt(np.mean((v_their_file[1:] - v_ours) ** 2)))
    assert rmse < 2e-3, rmse


def test_r_out_defaults_to_the_cells_natural_convection():
    """Without r_out_k_per_w, simulate, charge("cccv") and Cell.step cool a BPX/PyBaMM cell by
    its own h A (R_out max), not the VTC5A's 14 K/W."""
    chen = fastcharge.Parameters.from_bpx(str(_BPX_CHEN))
    r = chen.get("thermal.r_out_max_k_per_w")
    assert abs(r - 1.0 / (10.0 * 0.00531)) < 1e-9
    res = fastcharge.simulate(current_a=5.0, parameters=chen, grid="paper", duration_s=60.0)
    assert np.all(res.r_out_k_per_w == r)
    c = fastcharge.charge("cccv", parameters=chen, grid="paper", current_a=5.0, soc_target=0.2)
    assert np.all(c.r_out_k_per_w[1:] == r)
    cell = fastcharge.Cell(parameters=chen, soc=0.2)
    assert cell.step(5.0)["r_out_k_per_w"] == r
