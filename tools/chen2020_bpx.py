"""Writes PyBaMM's Chen2020 set (LG M50) as a BPX file, checked three ways.

PyBaMM reads BPX (`ParameterValues.create_from_bpx`) but does not write it, so this script
writes the set's numbers and formulas in BPX terms and then checks that
 1. every formula equals PyBaMM's own function at many points (relative 1e-12),
 2. the `bpx` package validates the file,
 3. PyBaMM's SPMe on the file gives the voltage of PyBaMM's SPMe on Chen2020 itself.
The file is test data for fastcharge (crates/fastcharge/tests/bpx.rs): the voltage of the
model on it and on fastcharge's mapping of the Chen2020 export must agree within 0.5 mV.

Run in a scratch venv with `pip install pybamm bpx`:
    python tools/chen2020_bpx.py crates/fastcharge/tests/data/chen2020.bpx.json
"""

import json
import math
import sys

import bpx
import numpy as np
import pybamm

F = pybamm.constants.F.value
pv = pybamm.ParameterValues("Chen2020")
ce0 = pv["Initial concentration in electrolyte [mol.m-3]"]
T_REF = 298.15

# the set's functions, as written in pybamm/input/parameters/lithium_ion/Chen2020.py
OCP_N = (
    "1.9793 * exp(-39.3631 * x) + 0.2482 - 0.0909 * tanh(29.8538 * (x - 0.1234))"
    " - 0.04478 * tanh(14.9159 * (x - 0.2769)) - 0.0205 * tanh(30.4444 * (x - 0.6103))"
)
OCP_P = (
    "-0.8090 * x + 4.4875 - 0.0428 * tanh(18.5138 * (x - 0.5542))"
    " - 17.7326 * tanh(15.7890 * (x - 0.3117)) + 17.5842 * tanh(15.9308 * (x - 0.3120))"
)
D_E = "8.794e-11 * (x / 1000) ** 2 - 3.972e-10 * (x / 1000) + 4.862e-10"
KAPPA = "0.1297 * (x / 1000) ** 3 - 2.51 * (x / 1000) ** 1.5 + 3.329 * (x / 1000)"
M_REF = {"Negative": (6.48e-7, 35000.0), "Positive": (3.42e-6, 17800.0)}


def evaluate(formula, x):
    return eval(formula, {"exp": math.exp, "tanh": math.tanh, "cosh": math.cosh}, {"x": x})


def check(formula, fn, xs):
    for x in xs:
        value = fn(x)
        want = float(value.evaluate()) if hasattr(value, "evaluate") else float(value)
        got = evaluate(formula, x)
        assert abs(got - want) <= 1e-12 * max(abs(want), 1e-30), (formula, x, got, want)


sto = np.linspace(0.001, 0.999, 199)
check(OCP_N, pv["Negative electrode OCP [V]"], sto)
check(OCP_P, pv["Positive electrode OCP [V]"], sto)
ce = np.linspace(10.0, 4000.0, 200)
check(D_E, lambda c: pv["Electrolyte diffusivity [m2.s-1]"](c, T_REF), ce)
check(KAPPA, lambda c: pv["Electrolyte conductivity [S.m-1]"](c, T_REF), ce)
for side, (m_ref, e_r) in M_REF.items():
    j0 = pv[f"{side} electrode exchange-current density [A.m-2]"]
    cmax = pv[f"Maximum concentration in {side.lower()} electrode [mol.m-3]"]
    for T in (273.15, 298.15, 318.15):
        got = float(j0(1200.0, 0.4 * cmax, cmax, T).evaluate())
        want = m_ref * math.exp(e_r / pybamm.constants.R.value * (1 / T_REF - 1 / T)) * math.sqrt(1200.0 * 0.4 * cmax * 0.6 * cmax)
        assert abs(got - want) <= 1e-12 * want, (side, T, got, want)

x0, x100, y100, y0 = pybamm.lithium_ion.get_min_max_stoichiometries(pv)


def electrode(side, lo, hi, ocp):
    d = f"{side} electrode "
    eps = pv[d + "porosity"]
    radius = pv[f"{side} particle radius [m]"]
    cmax = pv[f"Maximum concentration in {side.lower()} electrode [mol.m-3]"]
    m_ref, e_r = M_REF[side]
    b_s = pv[d + "Bruggeman coefficient (electrode)"]
    return {
        "Thickness [m]": pv[d + "thickness [m]"],
        "Porosity": eps,
        "Transport efficiency": eps ** pv[d + "Bruggeman coefficient (electrolyte)"],
        "Conductivity [S.m-1]": pv[d + "conductivity [S.m-1]"] * (1 - eps) ** b_s,
        "Minimum stoichiometry": lo,
        "Maximum stoichiometry": hi,
        "Maximum concentration [mol.m-3]": cmax,
        "Particle radius [m]": radius,
        "Surface area per unit volume [m-1]": 3 * pv[d + "active material volume fraction"] / radius,
        "Diffusivity [m2.s-1]": pv[f"{side} particle diffusivity [m2.s-1]"],
        "OCP [V]": ocp,
        "Entropic change coefficient [V.K-1]": pv[d + "OCP entropic change [V.K-1]"],
        # BPX: j0 = F K sqrt((ce/ce0)(cs/cmax)(1 - cs/cmax)); PyBaMM: m_ref sqrt(ce cs (cmax - cs))
        "Reaction rate constant [mol.m-2.s-1]": m_ref * cmax * math.sqrt(ce0) / F,
        "Reaction rate constant activation energy [J.mol-1]": e_r,
    }


# PyBaMM's lumped model: C = V × thickness-weighted ρ c_p of the layers
layers = ["Negative current collector", "Negative electrode", "Separator", "Positive electrode", "Positive current collector"]
L = [pv[f"{layer} thickness [m]"] for layer in layers]
rho = [pv[f"{layer} density [kg.m-3]"] for layer in layers]
cp = [pv[f"{layer} specific heat capacity [J.kg-1.K-1]"] for layer in layers]
rho_bar = sum(l * r for l, r in zip(L, rho)) / sum(L)
cp_bar = sum(l * r * c for l, r, c in zip(L, rho, cp)) / sum(l * r for l, r in zip(L, rho))

doc = {
    "Header": {
        "BPX": "1.1.0",
        "Title": "Chen2020 (LG M50) from PyBaMM",
        "Description": f"PyBaMM {pybamm.__version__} parameter set Chen2020 (Chen et al. 2020, doi:10.1149/1945-7111/ab9050) written as BPX by fastcharge's tools/chen2020_bpx.py; stoichiometry window from PyBaMM's eSOH at the cut-offs.",
        "References": "Chang-Hui Chen et al 2020 J. Electrochem. Soc. 167 080534",
        "Model": "SPMe",
    },
    "Parameterisation": {
        "Cell": {
            "Electrode area [m2]": pv["Electrode height [m]"] * pv["Electrode width [m]"],
            "External surface area [m2]": pv["Cell cooling surface area [m2]"],
            "Volume [m3]": pv["Cell volume [m3]"],
            "Number of electrode pairs connected in parallel to make a cell": int(pv["Number of electrodes connected in parallel to make a cell"]),
            "Lower voltage cut-off [V]": pv["Lower voltage cut-off [V]"],
            "Upper voltage cut-off [V]": pv["Upper voltage cut-off [V]"],
            "Nominal cell capacity [A.h]": pv["Nominal cell capacity [A.h]"],
            "Reference temperature [K]": T_REF,
            "Density [kg.m-3]": rho_bar,
            "Specific heat capacity [J.K-1.kg-1]": cp_bar,
        },
        "Electrolyte": {
            "Cation transference number": pv["Cation transference number"],
            "Diffusivity [m2.s-1]": D_E,
            "Diffusivity activation energy [J.mol-1]": 0.0,
            "Conductivity [S.m-1]": KAPPA,
            "Conductivity activation energy [J.mol-1]": 0.0,
        },
        "Negative electrode": electrode("Negative", x0, x100, OCP_N),
        "Positive electrode": electrode("Positive", y100, y0, OCP_P),
        "Separator": {
            "Thickness [m]": pv["Separator thickness [m]"],
            "Porosity": pv["Separator porosity"],
            "Transport efficiency": pv["Separator porosity"] ** pv["Separator Bruggeman coefficient (electrolyte)"],
        },
    },
    "State": {
        "Initial conditions": {"Initial electrolyte concentration [mol.m-3]": ce0, "Initial temperature [K]": T_REF},
        "Thermal environment": {
            "Ambient temperature [K]": T_REF,
            "Heat transfer coefficient [W.m-2.K-1]": pv["Total heat transfer coefficient [W.m-2.K-1]"],
        },
    },
}
text = json.dumps(doc, indent=2)
bpx.parse_bpx_str(text)  # raises on an invalid file

# PyBaMM's SPMe on the file against PyBaMM's SPMe on the set (1C discharge from full)
with open(sys.argv[1], "w") as f:
    f.write(text + "\n")
runs = {}
for tag, values in {"set": pv, "bpx": pybamm.ParameterValues.create_from_bpx(sys.argv[1])}.items():
    sim = pybamm.Simulation(pybamm.lithium_ion.SPMe(), parameter_values=values, experiment=pybamm.Experiment(["Discharge at 1C until 3.0 V"]))
    sol = sim.solve(initial_soc=1.0)
    runs[tag] = (sol["Time [s]"].entries, sol["Voltage [V]"].entries)
t = runs["set"][0]
dv = np.abs(np.interp(t, *runs["bpx"]) - runs["set"][1])
dv = dv[t <= min(runs["set"][0][-1], runs["bpx"][0][-1])]
print(f"wrote {sys.argv[1]}; PyBaMM SPMe 1C discharge, BPX vs set: max |dU| = {dv.max() * 1e3:.3f} mV")
assert dv.max() < 1e-3
