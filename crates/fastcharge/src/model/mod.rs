//! The cell model: SPMe (Moura et al. 2017, as extended by TUM, Wassiliadis et al. 2022) with a
//! two-node lumped thermal model (Perez 2017 / Lin 2014). Current > 0 charges the cell.
//!
//! This module holds the physics only: the right-hand side f(x, u), its exact Jacobian
//! ∂f/∂x, ∂f/∂u, and the outputs y = g(x, u) with their gradients. Time integration lives in
//! [`crate::integrate`]; one model serves the plant and the controllers' prediction.
//!
//! State layout: `[c_s⁻ (n⁻), c_s⁺ (n⁺), c_e (n_e), T_core, T_surface]`, concentrations in
//! mol/m³, temperatures in K.

pub mod grid;

use crate::linalg::BandedLowRank;
use crate::params::functions::{OfConcentration, PropertyAt};
use crate::params::{CellParameters, CoefValue, VoltageForm};
use grid::{ElectrolyteGrid, GridSpec, ParticleGrid, RegionGeometry};
use serde::{Deserialize, Serialize};

/// How the surface temperature is determined.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ThermalMode {
    /// Two-node core/surface model with the actuated outer resistance R_out:
    /// C_c dT_c/dt = (T_s − T_c)/R_in + P,
    /// C_s dT_s/dt = (T_amb − T_s)/R_out − (T_s − T_c)/R_in     (Perez 2017 / Lin 2014).
    ///
    /// The paper's eq. (3b) as printed, dT_s/dt = (T_amb − T_s + P R_in)/(C_s (R_in + R_out)),
    /// has the steady state T_s = T_amb + P R_in whatever R_out is, so R_out could not cool the
    /// cell; we implement the cited sources' model instead, whose steady state is
    /// T_c = T_amb + P (R_in + R_out).
    #[default]
    TwoNode,
    /// Temperature held at its initial value (like-for-like comparison with isothermal models).
    Isothermal,
    /// The surface temperature is a measured input (TUM validation): the core node carries the
    /// whole-cell heat capacity and exchanges heat with the given surface through R_in.
    MeasuredSurface,
}

/// Inputs held over a step. Temperatures in K, current in A (> 0 charges), R_out in K/W.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inputs {
    pub current_a: f64,
    pub r_out_k_per_w: f64,
    pub ambient_k: f64,
}

impl Inputs {
    /// These inputs with the actuator `k` (0: current, 1: R_out, the order of ∂f/∂u) moved by
    /// `delta` in its unit (A or K/W): the perturbation of a finite-difference check.
    pub fn nudged(&self, k: usize, delta: f64) -> Inputs {
        let mut u = *self;
        match k {
            0 => u.current_a += delta,
            _ => u.r_out_k_per_w += delta,
        }
        u
    }
}

/// Linear change of the inputs over a step (measured profiles are piecewise linear).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Ramp {
    /// dI/dt in A/s.
    pub current_a_per_s: f64,
    /// dT_s/dt in K/s (measured-surface mode only).
    pub surface_k_per_s: f64,
}

/// Outputs at one instant. SI units.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize)]
pub struct Outputs {
    /// Terminal voltage U in V.
    pub voltage_v: f64,
    /// Anode potential φ⁻ = U_n(θ_ss) + η_n + F R_f j_n in V vs Li/Li⁺ (paper eq. 1).
    pub anode_potential_v: f64,
    pub core_temperature_k: f64,
    pub surface_temperature_k: f64,
    /// State of charge from the negative electrode's bulk stoichiometry, fraction 0..1.
    pub soc: f64,
    /// Heat generation P = I (U − U_OCV) in W (paper eq. 4), plus the reversible heat
    /// I T ∂U_OCV/∂T where the OCPs have an entropic change.
    pub heat_w: f64,
    /// Open-circuit voltage in V at the stoichiometries the heat uses (bulk for the TUM form,
    /// surface for the PyBaMM form) and the core temperature.
    pub ocv_v: f64,
    /// Surface stoichiometries θ_ss of the negative and positive particles.
    pub theta_surface_negative: f64,
    pub theta_surface_positive: f64,
    /// Lowest electrolyte concentration in mol/m³ (nodes and boundaries).
    pub min_electrolyte_mol_per_m3: f64,
}

/// Temperatures the model's parameter fits are evaluated at, K: beyond them the Arrhenius fits
/// and the thermal model are not meant to be used (a run leaving the range is a model event).
pub const TEMPERATURE_RANGE_K: std::ops::RangeInclusive<f64> = 200.0..=450.0;

/// Ambient (and initial) temperatures a run may ask for, K: −70 … 150 °C, inside
/// [`TEMPERATURE_RANGE_K`] with room for the cell's self-heating. The CLI, the Python package
/// and the model's input check all read this one range.
pub const AMBIENT_RANGE_K: std::ops::RangeInclusive<f64> =
    (AMBIENT_MIN_C + 273.15 - 1e-9)..=(AMBIENT_MAX_C + 273.15 + 1e-9);
/// The ambient range in °C (the K range is these plus 273.15, with 1 nK of slack so that a
/// value given in °C at the bound converts inside).
pub const AMBIENT_MIN_C: f64 = -70.0;
pub const AMBIENT_MAX_C: f64 = 150.0;

/// Why the model cannot continue from a state.
#[derive(Debug, Clone, PartialEq, thiserror::Error, Serialize)]
pub enum ModelError {
    #[error("{electrode} surface stoichiometry {value:.5} left [0, 1]")]
    StoichiometryOutOfRange { electrode: &'static str, value: f64 },
    #[error("electrolyte concentration {value:.3e} mol/m³ is not positive (electrolyte depleted)")]
    ElectrolyteDepleted { value: f64 },
    #[error("temperature {value:.2} K outside the model's range [200, 450] K")]
    TemperatureOutOfRange { value: f64 },
    #[error("terminal voltage {value:.4} V outside the model's physical range [{low:.2}, {high:.2}] V (the cell's voltage window ± {margin} V): the inputs or parameters are beyond what the model describes", margin = VOLTAGE_MARGIN_V)]
    VoltageOutOfRange { value: f64, low: f64, high: f64 },
    /// An input outside its range (the caller's value, not the model's state).
    #[error("input {0}")]
    InvalidInput(crate::error::Invalid),
    #[error("solver failure: {0}")]
    Solver(String),
}

/// How far outside the cell's voltage window [min, max] the terminal voltage may go before the
/// model is outside what it describes, V (a plausibility margin chosen here: a charge
/// controller stops at the limit, and the overshoot of a 15 A step on the cold VTC5A stays
/// well below it).
pub const VOLTAGE_MARGIN_V: f64 = 1.0;

/// Gradients of the constrained outputs with respect to the state and the inputs.
#[derive(Clone, Debug)]
pub struct OutputGradients {
    /// ∂U/∂x, ∂φ⁻/∂x (length n); ∂T_c/∂x is the unit vector at [`Model::core_index`].
    pub voltage: Vec<f64>,
    pub anode_potential: Vec<f64>,
    /// ∂U/∂I, ∂φ⁻/∂I in V/A (R_out does not enter them directly).
    pub voltage_d_current: f64,
    pub anode_potential_d_current: f64,
}

/// Constants derived once from the parameter set.
#[derive(Clone, Debug)]
struct Derived {
    f: f64,
    r: f64,
    /// R/(α F) in V/K.
    rt_af: f64,
    cmax: [f64; 2],
    theta0: [f64; 2],
    theta100: [f64; 2],
    /// Pore-wall flux per ampere, mol/(m² s A): j⁻ = −I/(F a⁻ A L⁻), j⁺ = I/(F a⁺ A L⁺).
    j_per_a: [f64; 2],
    /// Butler–Volmer argument numerator per ampere, (A/m²)/A: ∓1/(2 a A L).
    x_per_a: [f64; 2],
    /// Film resistances R_f/(a L A) in Ω (negative includes the ageing multiplier).
    r_film: [f64; 2],
    /// Solid-phase ohmic resistance (L⁻/σ⁻ + L⁺/σ⁺)/(3A) in Ω (0 for an ideal matrix).
    r_solid: f64,
    /// Electrolyte source (1 − t⁺) a j/ε per ampere in each region, mol/(m³ s A).
    ce_src_per_a: [f64; 3],
    /// (L⁻/2, L_s, L⁺/2)/(A ε^brug) in 1/m: V_cond = I Σ geom/κ(c̄).
    cond_geom: [f64; 3],
    one_minus_t: f64,
    /// Solid volume ε_s A L in m³ (lithium inventory).
    solid_volume: [f64; 2],
    r_in: f64,
    c_core: f64,
    c_surface: f64,
}

/// The SPMe + thermal model on one grid.
#[derive(Clone, Debug)]
pub struct Model {
    pub params: CellParameters,
    pub grid_spec: GridSpec,
    pub thermal_mode: ThermalMode,
    particles: [ParticleGrid; 2],
    electrolyte: ElectrolyteGrid,
    regions: [RegionGeometry; 3],
    d: Derived,
    offsets: [usize; 3],
    n: usize,
}

/// Intermediate quantities at one (x, u), shared by the right-hand side, the Jacobian and the
/// outputs so that each is computed once.
#[derive(Clone, Debug, Default)]
pub struct Point {
    current_a: f64,
    t_core: f64,
    t_surface: f64,
    d_s: [CoefValue; 2],
    k: [CoefValue; 2],
    j: [f64; 2],
    css: [f64; 2],
    theta_heat: [f64; 2],
    ce_avg: [f64; 3],
    ce_b: [f64; 4],
    /// D_e's Arrhenius factor and its T-derivative (1, 0 for a tabulated D_e(c, T)).
    arr_de: (f64, f64),
    v: Partials,
    phi: Partials,
    /// The OCPs' parts at θ_ss, kept for the heat's potential when that is taken at the
    /// surface (PyBaMM form): the same table lookups are not made twice.
    ocp_surface: [OcpParts; 2],
    /// Enthalpic potential difference ΔU_H = ΔU − T ∂ΔU/∂T at the heat stoichiometries (the
    /// OCV itself without an entropic change) and dU_H,k/dθ_k: P = I (U − ΔU_H).
    uocv: f64,
    /// OCV at the heat stoichiometries and the core temperature, V (an output).
    ocv_at_t: f64,
    du_heat: [f64; 2],
    heat_w: f64,
    min_ce: f64,
}

/// An OCP's parts at a stoichiometry (clamped to [0, 1]): U_ref and dU_ref/dθ, the entropic
/// coefficient ∂U/∂T and its θ-slope (zero without one), and the reference temperature.
#[derive(Clone, Copy, Debug, Default)]
struct OcpParts {
    u: f64,
    du: f64,
    dudt: f64,
    ddudt: f64,
    t_ref: f64,
}

impl OcpParts {
    /// U(θ, T) = U_ref(θ) + (T − T_ref) ∂U/∂T(θ) and its θ-slope.
    fn at(&self, t: f64) -> (f64, f64) {
        (
            self.u + (t - self.t_ref) * self.dudt,
            self.du + (t - self.t_ref) * self.ddudt,
        )
    }

    /// The enthalpic potential U − T ∂U/∂T = U_ref − T_ref ∂U/∂T (independent of T) and its
    /// θ-slope: I (U_cell − ΔU_H) is the irreversible plus the reversible heat (Bernardi 1985).
    fn enthalpic(&self) -> (f64, f64) {
        (
            self.u - self.t_ref * self.dudt,
            self.du - self.t_ref * self.ddudt,
        )
    }
}

/// A scalar output and its partials with respect to the reduced variables.
#[derive(Clone, Copy, Debug, Default)]
struct Partials {
    value: f64,
    css: [f64; 2],
    k: [f64; 2],
    ce_avg: [f64; 3],
    ce_b: [f64; 4],
    t: f64,
    /// Direct dependence on I at fixed css (the css path is added in the chain rule).
    i: f64,
}

impl Model {
    /// Builds the model; errors name the bad parameter or grid field.
    pub fn new(
        params: CellParameters,
        grid_spec: GridSpec,
        thermal_mode: ThermalMode,
    ) -> Result<Self, crate::error::Error> {
        params.validate()?;
        grid_spec.validate()?;
        let scale = params.thickness_scale();
        let ln = params.negative.thickness_m * scale;
        let lp = params.positive.thickness_m * scale;
        let ls = params.separator.thickness_m;
        let area = params.electrode_area_m2;
        let f = params.constants.faraday_c_per_mol;
        let r = params.constants.gas_constant_j_per_mol_k;
        let neg = &params.negative;
        let pos = &params.positive;
        let a_n = 3.0 * neg.active_volume_fraction / neg.particle_radius_m;
        let a_p = 3.0 * pos.active_volume_fraction / pos.particle_radius_m;
        let brug = params.electrolyte.bruggeman_by_region();
        let tplus = params.electrolyte.transference_number;
        let regions = [
            RegionGeometry {
                thickness_m: ln,
                porosity: neg.porosity,
                bruggeman: brug[0],
                intervals: grid_spec.negative_intervals,
            },
            RegionGeometry {
                thickness_m: ls,
                porosity: params.separator.porosity,
                bruggeman: brug[1],
                intervals: grid_spec.separator_intervals,
            },
            RegionGeometry {
                thickness_m: lp,
                porosity: pos.porosity,
                bruggeman: brug[2],
                intervals: grid_spec.positive_intervals,
            },
        ];
        let j_per_a = [-1.0 / (f * a_n * area * ln), 1.0 / (f * a_p * area * lp)];
        let (r_in, c_core, c_surface) = match thermal_mode {
            ThermalMode::TwoNode => (
                params.thermal.r_in_k_per_w,
                params.thermal.core_heat_capacity_j_per_k,
                params.thermal.surface_heat_capacity_j_per_k,
            ),
            ThermalMode::Isothermal => (f64::INFINITY, f64::INFINITY, f64::INFINITY),
            ThermalMode::MeasuredSurface => (
                params.thermal.r_in_k_per_w,
                params.thermal.whole_cell_heat_capacity_j_per_k,
                f64::INFINITY,
            ),
        };
        let d = Derived {
            f,
            r,
            rt_af: r / (params.charge_transfer_coefficient * f),
            cmax: [
                neg.max_concentration_mol_per_m3,
                pos.max_concentration_mol_per_m3,
            ],
            theta0: [neg.stoichiometry_at_soc0, pos.stoichiometry_at_soc0],
            theta100: [neg.stoichiometry_at_soc100, pos.stoichiometry_at_soc100],
            j_per_a,
            x_per_a: [
                -1.0 / (2.0 * a_n * area * ln),
                1.0 / (2.0 * a_p * area * lp),
            ],
            r_film: [
                neg.film_resistance_ohm_m2 * params.ageing.film_resistance_multiplier
                    / (a_n * ln * area),
                pos.film_resistance_ohm_m2 / (a_p * lp * area),
            ],
            r_solid: [
                (neg.conductivity_s_per_m, ln),
                (pos.conductivity_s_per_m, lp),
            ]
            .iter()
            .map(|(s, l)| s.map(|s| l / s).unwrap_or(0.0))
            .sum::<f64>()
                / (3.0 * area),
            ce_src_per_a: [
                (1.0 - tplus) * a_n * j_per_a[0] / neg.porosity,
                0.0,
                (1.0 - tplus) * a_p * j_per_a[1] / pos.porosity,
            ],
            // electrode regions weigh L/2 in the TUM/Moura form and L/3 in PyBaMM's SPMe
            // (the x-average of the electrolyte potential across an electrode)
            cond_geom: {
                let w = match params.voltage_form {
                    VoltageForm::Tum => 0.5,
                    VoltageForm::Pybamm => 1.0 / 3.0,
                };
                [
                    ln * w / (area * regions[0].efficiency()),
                    ls / (area * regions[1].efficiency()),
                    lp * w / (area * regions[2].efficiency()),
                ]
            },
            one_minus_t: 1.0 - tplus,
            solid_volume: [
                neg.active_volume_fraction * area * ln,
                pos.active_volume_fraction * area * lp,
            ],
            r_in,
            c_core,
            c_surface,
        };
        let particles = [
            ParticleGrid::new(
                grid_spec.scheme,
                grid_spec.radial_intervals,
                grid_spec.radial_growth,
                neg.particle_radius_m,
            ),
            ParticleGrid::new(
                grid_spec.scheme,
                grid_spec.radial_intervals,
                grid_spec.radial_growth,
                pos.particle_radius_m,
            ),
        ];
        let electrolyte = ElectrolyteGrid::new(grid_spec.scheme, regions);
        let offsets = [0, particles[0].n, particles[0].n + particles[1].n];
        let n = offsets[2] + electrolyte.n + 2;
        Ok(Self {
            params,
            grid_spec,
            thermal_mode,
            particles,
            electrolyte,
            regions,
            d,
            offsets,
            n,
        })
    }

    /// Number of states.
    pub fn n_states(&self) -> usize {
        self.n
    }

    /// Index of the core temperature in the state.
    pub fn core_index(&self) -> usize {
        self.n - 2
    }

    /// Index of the surface temperature in the state.
    pub fn surface_index(&self) -> usize {
        self.n - 1
    }

    /// Usable capacity in A h (after capacity scaling and ageing).
    pub fn capacity_ah(&self) -> f64 {
        self.params.usable_capacity_ah()
    }

    fn block(&self, e: usize) -> std::ops::Range<usize> {
        self.offsets[e]..self.offsets[e] + self.particles[e].n
    }

    /// Checks a state vector given from outside (a restored snapshot): its length, solid
    /// concentrations within (0, c_max], electrolyte concentrations > 0, temperatures in
    /// [`TEMPERATURE_RANGE_K`]. The error names the entry, its value and the range.
    pub fn check_state(&self, x: &[f64]) -> Result<(), crate::error::Invalid> {
        use crate::error::{in_range, num, Invalid};
        if x.len() != self.n {
            return Err(Invalid::new(
                "state x",
                format!("length {}", x.len()),
                format!("{} for this cell and grid", self.n),
            ));
        }
        for (e, name) in [(0, "negative particle"), (1, "positive particle")] {
            let cmax = self.d.cmax[e];
            for i in self.block(e) {
                let v = x[i];
                if !(v.is_finite() && v > 0.0 && v <= cmax) {
                    return Err(Invalid::number(
                        format!("state x[{i}] ({name} concentration, mol/m³)"),
                        v,
                        format!("(0, c_max = {}]", num(cmax)),
                    ));
                }
            }
        }
        for i in self.ce_range() {
            let v = x[i];
            if !(v.is_finite() && v > 0.0 && v <= 1e5) {
                return Err(Invalid::number(
                    format!("state x[{i}] (electrolyte concentration, mol/m³)"),
                    v,
                    "(0, 1e5]",
                ));
            }
        }
        let t = TEMPERATURE_RANGE_K;
        for (i, name) in [(self.n - 2, "core"), (self.n - 1, "surface")] {
            in_range(
                &format!("state x[{i}] ({name} temperature, K)"),
                x[i],
                *t.start(),
                *t.end(),
            )?;
        }
        Ok(())
    }

    fn ce_range(&self) -> std::ops::Range<usize> {
        self.offsets[2]..self.offsets[2] + self.electrolyte.n
    }

    /// Uniform state at a given SOC (fraction) and temperature (K), electrolyte at rest
    /// (TUM `init_SOC.m`: stoichiometries interpolated linearly between the balancing points).
    pub fn initial_state(
        &self,
        soc: f64,
        temperature_k: f64,
    ) -> Result<Vec<f64>, crate::error::Invalid> {
        crate::error::in_range("soc_start", soc, 0.0, 1.0)?;
        let t = TEMPERATURE_RANGE_K;
        crate::error::in_range("initial_temperature_k", temperature_k, *t.start(), *t.end())?;
        let mut x = vec![0.0; self.n];
        let electrodes = [&self.params.negative, &self.params.positive];
        for e in 0..2 {
            let c = electrodes[e].stoichiometry_at_soc(soc) * self.d.cmax[e];
            x[self.block(e)].iter_mut().for_each(|v| *v = c);
        }
        let ce0 = self.params.electrolyte.initial_concentration_mol_per_m3;
        x[self.ce_range()].iter_mut().for_each(|v| *v = ce0);
        x[self.n - 2] = temperature_k;
        x[self.n - 1] = temperature_k;
        Ok(x)
    }

    /// Evaluates the intermediates at (x, u).
    pub fn point(&self, x: &[f64], u: &Inputs) -> Point {
        let d = &self.d;
        let p = &self.params;
        let t = x[self.n - 2];
        let mut pt = Point {
            current_a: u.current_a,
            t_core: t,
            t_surface: x[self.n - 1],
            ..Default::default()
        };
        let electrodes = [&p.negative, &p.positive];
        for e in 0..2 {
            let g = &self.particles[e];
            let c = &x[self.block(e)];
            let th_kin = ParticleGrid::dot(&g.bulk_kin, c) / d.cmax[e];
            pt.d_s[e] = electrodes[e].diffusivity.eval(th_kin, t, d.r);
            pt.k[e] = electrodes[e].rate_constant.eval(th_kin, t, d.r);
            pt.j[e] = d.j_per_a[e] * u.current_a;
            pt.css[e] = g.surface_linear(c) + g.surf_j * pt.j[e] / pt.d_s[e].value;
            pt.theta_heat[e] =
                (ParticleGrid::dot(&g.bulk_heat, c) + g.bulk_heat_ss * pt.css[e]) / d.cmax[e];
        }
        let ce = &x[self.ce_range()];
        let mut min_ce = ce.iter().cloned().fold(f64::INFINITY, f64::min);
        for k in 0..3 {
            pt.ce_avg[k] = ParticleGrid::dot(&self.electrolyte.averages[k], ce);
        }
        for b in 0..4 {
            pt.ce_b[b] = ElectrolyteGrid::combo(&self.electrolyte.boundaries[b], ce);
            min_ce = min_ce.min(pt.ce_b[b]);
        }
        pt.min_ce = min_ce;
        pt.arr_de = match p.electrolyte.diffusivity.at(t, d.r) {
            PropertyAt::Separable { arr, darr, .. } => (arr, darr),
            PropertyAt::Tables { .. } => (1.0, 0.0),
        };
        self.electrochemistry(&mut pt);
        // heat P = I (U − U_OCV): U_OCV at the bulk stoichiometry (TUM, paper eq. 4), or at the
        // surface (PyBaMM's heat: the concentration gradient's energy is not heat yet)
        let th_ocv: [f64; 2] = match p.voltage_form {
            VoltageForm::Tum => pt.theta_heat,
            VoltageForm::Pybamm => [pt.css[0] / d.cmax[0], pt.css[1] / d.cmax[1]],
        };
        let parts = match p.voltage_form {
            VoltageForm::Tum => [self.ocp_parts(0, th_ocv[0]), self.ocp_parts(1, th_ocv[1])],
            VoltageForm::Pybamm => pt.ocp_surface,
        };
        let [(un, dun), (up, dup)] = parts.map(|q| q.enthalpic());
        pt.uocv = up - un;
        pt.ocv_at_t = parts[1].at(t).0 - parts[0].at(t).0;
        pt.du_heat = [clip_slope(th_ocv[0], dun), clip_slope(th_ocv[1], dup)];
        pt.heat_w = u.current_a * (pt.v.value - pt.uocv);
        pt
    }

    /// D_e at the point's temperature as a function of c (its Arrhenius factor from the point).
    fn de_at(&self, pt: &Point) -> PropertyAt<'_> {
        let de = &self.params.electrolyte.diffusivity;
        match &de.temperature_tables {
            None => PropertyAt::Separable {
                f: &de.function,
                arr: pt.arr_de.0,
                darr: pt.arr_de.1,
            },
            Some(t) => t.at(pt.t_core),
        }
    }

    /// The OCP of electrode e (0 negative, 1 positive) at θ, clamped to [0, 1].
    fn ocp_parts(&self, e: usize, theta: f64) -> OcpParts {
        let el = [&self.params.negative, &self.params.positive][e];
        let th = theta.clamp(0.0, 1.0);
        let (u, du) = el.ocp.eval(th);
        match &el.entropic_change {
            None => OcpParts {
                u,
                du,
                ..Default::default()
            },
            Some(en) => {
                let (dudt, ddudt) = en.dudt_v_per_k.eval(th);
                OcpParts {
                    u,
                    du,
                    dudt,
                    ddudt,
                    t_ref: en.reference_temperature_k,
                }
            }
        }
    }

    /// Voltage and anode potential with partials (research §1.4 / §2.1; current > 0 charges).
    fn electrochemistry(&self, pt: &mut Point) {
        let d = &self.d;
        let p = &self.params;
        let t = pt.t_core;
        let i = pt.current_a;
        let rt = d.rt_af * t;
        let mut v = Partials::default();
        let mut phi = Partials::default();
        // sign of each electrode in U = φ⁺ − φ⁻
        let sign = [-1.0, 1.0];
        for e in 0..2 {
            let cmax = d.cmax[e];
            let css = pt.css[e];
            let theta = css / cmax;
            let parts = self.ocp_parts(e, theta);
            pt.ocp_surface[e] = parts;
            let (uo, duo) = parts.at(t);
            let duo = clip_slope(theta, duo);
            let ce = pt.ce_avg[2 * e].max(1e-9);
            // i0 = k ((c_max − c_ss) c_ss c_e)^0.5
            let q = ((cmax - css) * css * ce).max(1e-30);
            let sq = q.sqrt();
            let k = pt.k[e].value;
            let i0 = k * sq;
            let di0_dcss = k / (2.0 * sq) * (cmax - 2.0 * css) * ce;
            let di0_dce = k / (2.0 * sq) * (cmax - css) * css;
            // η = (RT/αF) asinh(X/i0)
            let xx = d.x_per_a[e] * i;
            let z = xx / i0;
            let sz = (1.0 + z * z).sqrt();
            // asinh z = sign(z) ln(1 + |z| + z²/(1 + √(1 + z²))), reusing √(1 + z²) (std's
            // asinh computes it again through hypot)
            let eta = rt * (z.abs() + z * z / (1.0 + sz)).ln_1p().copysign(z);
            let deta_di0 = -rt * z / (i0 * sz);
            let deta_di = rt * d.x_per_a[e] / (i0 * sz);
            // film: −η_sei⁻ = +R_f⁻ I/(a L A); the cathode film also raises the charge voltage
            // (TUM writes + η_sei⁺ with η_sei⁺ = −R_f⁺ I/(…), zero for the VTC5A where R_f⁺ = 0)
            let s = sign[e];
            v.value += s * (uo + eta);
            v.css[e] = s * (duo / cmax + deta_di0 * di0_dcss);
            v.k[e] = s * deta_di0 * sq;
            v.ce_avg[2 * e] = s * deta_di0 * di0_dce;
            v.t += s * (eta / t + parts.dudt);
            v.i += s * deta_di + d.r_film[e];
            v.value += d.r_film[e] * i;
            if e == 0 {
                // φ⁻ = U_n(θ_ss) + η_n + F R_f j_n   (paper eq. 1)
                phi.value = uo + eta - d.r_film[0] * i;
                phi.css[0] = duo / cmax + deta_di0 * di0_dcss;
                phi.k[0] = deta_di0 * sq;
                phi.ce_avg[0] = deta_di0 * di0_dce;
                phi.t = eta / t + parts.dudt;
                phi.i = deta_di - d.r_film[0];
            }
        }
        // electrolyte ohmic drop: I Σ geom_k/κ_k(c̄_k, T)
        let kap = p.electrolyte.conductivity.at(t, d.r);
        let mut res = 0.0;
        for k in 0..3 {
            let c = pt.ce_avg[k].max(1e-9);
            let (kv, dk) = kap.eval(c);
            let kv = kv.max(1e-12);
            let dkt = match kap.separable_log_slope() {
                Some(s) => s * kv,
                None => kap.dt().eval(c).0,
            };
            let term = d.cond_geom[k] / kv;
            res += term;
            v.ce_avg[k] += -i * term * dk / kv;
            v.t += -i * term * dkt / kv;
        }
        v.value += (res + d.r_solid) * i;
        v.i += res + d.r_solid;
        // concentration overpotential (2RT/F)(1 − t⁺) Σ tf_k Δ ln c_e: across the whole cell
        // (collector to collector, TUM) or between the electrode averages (PyBaMM's SPMe)
        let tf = &p.electrolyte.thermodynamic_factor;
        let pref = 2.0 * d.r * t / d.f * d.one_minus_t;
        let mut pol = 0.0;
        match p.voltage_form {
            VoltageForm::Tum => {
                let lc: [f64; 4] = std::array::from_fn(|b| pt.ce_b[b].max(1e-9).ln());
                for k in 0..3 {
                    let (f, df) = tf.eval(pt.ce_avg[k].max(1e-9));
                    let dl = lc[k + 1] - lc[k];
                    pol += f * dl;
                    v.ce_avg[k] += pref * df * dl;
                    v.ce_b[k + 1] += pref * f / pt.ce_b[k + 1].max(1e-9);
                    v.ce_b[k] -= pref * f / pt.ce_b[k].max(1e-9);
                }
            }
            VoltageForm::Pybamm => {
                let (cn, cp) = (pt.ce_avg[0].max(1e-9), pt.ce_avg[2].max(1e-9));
                let (fnn, dfn) = tf.eval(cn);
                let (fp, dfp) = tf.eval(cp);
                let fm = 0.5 * (fnn + fp);
                let dl = cp.ln() - cn.ln();
                pol = fm * dl;
                v.ce_avg[0] += pref * (0.5 * dfn * dl - fm / cn);
                v.ce_avg[2] += pref * (0.5 * dfp * dl + fm / cp);
            }
        }
        v.value += pref * pol;
        v.t += pref * pol / t;
        pt.v = v;
        pt.phi = phi;
    }

    /// Right-hand side dx/dt = f(x, u) given the precomputed point.
    pub fn rhs(&self, x: &[f64], u: &Inputs, ramp: &Ramp, pt: &Point, out: &mut [f64]) {
        let d = &self.d;
        for e in 0..2 {
            let g = &self.particles[e];
            let r = self.block(e);
            g.apply(&x[r.clone()], &mut out[r.clone()]);
            let ds = pt.d_s[e].value;
            out[r.clone()].iter_mut().for_each(|v| *v *= ds);
            out[r.end - 1] += g.src * pt.j[e];
        }
        let r = self.ce_range();
        let de = self.de_at(pt);
        self.electrolyte
            .transport(&x[r.clone()], &de, &mut out[r.clone()]);
        for (o, reg) in out[r.clone()].iter_mut().zip(&self.electrolyte.region) {
            *o += d.ce_src_per_a[*reg as usize] * u.current_a;
        }
        let (tc, ts) = (pt.t_core, pt.t_surface);
        if self.thermal_mode == ThermalMode::Isothermal {
            out[self.n - 2] = 0.0;
            out[self.n - 1] = 0.0;
            return;
        }
        out[self.n - 2] = ((ts - tc) / d.r_in + pt.heat_w) / d.c_core;
        out[self.n - 1] = match self.thermal_mode {
            ThermalMode::Isothermal => 0.0,
            ThermalMode::TwoNode => {
                ((u.ambient_k - ts) / u.r_out_k_per_w - (ts - tc) / d.r_in) / d.c_surface
            }
            ThermalMode::MeasuredSurface => ramp.surface_k_per_s,
        };
    }

    /// Exact Jacobians ∂f/∂x (structured) and ∂f/∂u = [∂f/∂I, ∂f/∂R_out].
    pub fn jacobian(
        &self,
        x: &[f64],
        u: &Inputs,
        pt: &Point,
        jac: &mut BandedLowRank,
        fu: &mut [Vec<f64>; 2],
    ) {
        let d = &self.d;
        let n = self.n;
        let ic = n - 2;
        let is = n - 1;
        if jac.n != n || jac.low_rank.len() != 4 {
            *jac = BandedLowRank::zeros(n, 4);
        } else {
            jac.clear();
        }
        // particle, particle, electrolyte and thermal blocks are not coupled in the band; the
        // low-rank terms' supports: each particle's rank-1 term in its block, the temperature
        // column (every state's Arrhenius factors) and the heat row (from every state)
        if jac.blocks.len() != 5 {
            jac.blocks = vec![0, self.offsets[1], self.offsets[2], ic, n];
            let (b0, b1) = (self.block(0), self.block(1));
            jac.supports = vec![
                Some([(b0.start, b0.end), (b0.start, b0.end)]),
                Some([(b1.start, b1.end), (b1.start, b1.end)]),
                Some([(0, ic), (ic, ic + 1)]),
                Some([(ic, ic + 1), (0, ic)]),
            ];
        }
        for f in fu.iter_mut() {
            f.clear();
            f.resize(n, 0.0);
        }
        // particles: D_s L (band), rank-1 through D_s(θ̄), column through D_s(T); L c is
        // computed into the temperature column itself (no scratch allocation on this hot path)
        for e in 0..2 {
            let g = &self.particles[e];
            let r = self.block(e);
            let ds = pt.d_s[e];
            for (k, row) in r.clone().enumerate() {
                if k > 0 {
                    jac.add(row, row - 1, ds.value * g.lower[k]);
                }
                jac.add(row, row, ds.value * g.diag[k]);
                if k + 1 < g.n {
                    jac.add(row, row + 1, ds.value * g.upper[k]);
                }
            }
            g.apply(&x[r.clone()], &mut jac.low_rank[2].0[r.clone()]);
            for (k, row) in r.clone().enumerate() {
                let lc = jac.low_rank[2].0[row];
                jac.low_rank[e].0[row] = lc * ds.d_theta / d.cmax[e];
                jac.low_rank[e].1[row] = g.bulk_kin[k];
                jac.low_rank[2].0[row] = lc * ds.d_temperature;
            }
            fu[0][r.end - 1] = g.src * d.j_per_a[e];
        }
        // electrolyte: band, and the transport's ∂/∂T into the column (the transport times
        // d ln arr/dT for a separable D_e)
        let r = self.ce_range();
        let de = self.de_at(pt);
        let (band, column) = (&mut jac.band, &mut jac.low_rank[2].0);
        let column = &mut column[r.clone()];
        self.electrolyte
            .add_jacobian(&x[r.clone()], &de, band, r.start, column);
        match de.separable_log_slope() {
            Some(s) => column.iter_mut().for_each(|c| *c *= s),
            None => self.electrolyte.transport(&x[r.clone()], &de.dt(), column),
        }
        for (k, row) in r.clone().enumerate() {
            fu[0][row] = d.ce_src_per_a[self.electrolyte.region[k] as usize];
        }
        jac.low_rank[2].1[ic] = 1.0;
        if self.thermal_mode == ThermalMode::Isothermal {
            // the temperatures are held: no heat row, no thermal entries
            return;
        }
        // heat row: ∂/∂x [I (U − U_H)]/C_c, assembled in the row itself (cleared above)
        let i = pt.current_a;
        jac.low_rank[3].0[ic] = 1.0;
        let v = &mut jac.low_rank[3].1;
        let d_current = self.add_gradient(pt, Grad::Voltage, 1.0, v)
            + self.add_gradient(pt, Grad::HeatOcv, -1.0, v);
        let dp_dt = i * v[ic];
        v[ic] = 0.0;
        v.iter_mut().for_each(|g| *g *= i / d.c_core);
        jac.add(ic, ic, (-1.0 / d.r_in + dp_dt) / d.c_core);
        jac.add(ic, is, 1.0 / (d.r_in * d.c_core));
        fu[0][ic] = (pt.v.value - pt.uocv + i * d_current) / d.c_core;
        if self.thermal_mode == ThermalMode::TwoNode {
            jac.add(is, ic, 1.0 / (d.r_in * d.c_surface));
            jac.add(
                is,
                is,
                (-1.0 / u.r_out_k_per_w - 1.0 / d.r_in) / d.c_surface,
            );
            fu[1][is] =
                -(u.ambient_k - pt.t_surface) / (u.r_out_k_per_w * u.r_out_k_per_w) / d.c_surface;
        }
    }

    /// Adds `scale` × the gradient of one output w.r.t. the full state into `out` and returns
    /// `scale` × its derivative w.r.t. I. Written into the caller's vector, so the Jacobian's
    /// heat row is assembled in place (no allocation on the plant's hot path).
    fn add_gradient(&self, pt: &Point, which: Grad, scale: f64, out: &mut [f64]) -> f64 {
        let d = &self.d;
        let ic = self.n - 2;
        let part = match which {
            Grad::Voltage => Some(&pt.v),
            Grad::AnodePotential => Some(&pt.phi),
            Grad::HeatOcv => None,
        };
        let mut d_current = 0.0;
        for e in 0..2 {
            let grid = &self.particles[e];
            let r = self.block(e);
            let ds = pt.d_s[e];
            let kk = pt.k[e];
            // css = lin(c) + surf_j j / D(θ̄, T)
            let dcss_dd = -grid.surf_j * pt.j[e] / (ds.value * ds.value);
            let dcss_dth = dcss_dd * ds.d_theta;
            let dcss_dt = dcss_dd * ds.d_temperature;
            let dcss_di = grid.surf_j * d.j_per_a[e] / ds.value;
            match part {
                Some(part) => {
                    let a = scale * part.css[e];
                    let b = (a * dcss_dth + scale * part.k[e] * kk.d_theta) / d.cmax[e];
                    for (k, row) in r.clone().enumerate() {
                        out[row] += b * grid.bulk_kin[k];
                    }
                    out[r.end - 2] += a * grid.surf[0];
                    out[r.end - 1] += a * grid.surf[1];
                    out[ic] += a * dcss_dt + scale * part.k[e] * kk.d_temperature;
                    d_current += a * dcss_di;
                }
                None => {
                    // U_H(heat bulk): θ_h = (bulk_heat·c + ss css)/cmax, sign −/+ for n/p;
                    // weights: bulk (+ c_ss in the TUM trapezoid) or c_ss (PyBaMM form)
                    let sgn = if e == 0 { -1.0 } else { 1.0 };
                    let du = scale * sgn * pt.du_heat[e] / d.cmax[e];
                    let (ocv_coef, ocv_css) = match self.params.voltage_form {
                        VoltageForm::Tum => (du, du * grid.bulk_heat_ss),
                        VoltageForm::Pybamm => (0.0, du),
                    };
                    let b = ocv_css * dcss_dth / d.cmax[e];
                    for (k, row) in r.clone().enumerate() {
                        out[row] += ocv_coef * grid.bulk_heat[k] + b * grid.bulk_kin[k];
                    }
                    out[r.end - 2] += ocv_css * grid.surf[0];
                    out[r.end - 1] += ocv_css * grid.surf[1];
                    out[ic] += ocv_css * dcss_dt;
                    d_current += ocv_css * dcss_di;
                }
            }
        }
        let Some(part) = part else {
            return d_current;
        };
        let r = self.ce_range();
        for k in 0..3 {
            if part.ce_avg[k] != 0.0 {
                for (j, w) in self.electrolyte.averages[k].iter().enumerate() {
                    out[r.start + j] += scale * part.ce_avg[k] * w;
                }
            }
        }
        for b in 0..4 {
            if part.ce_b[b] != 0.0 {
                for &(j, w) in &self.electrolyte.boundaries[b] {
                    out[r.start + j] += scale * part.ce_b[b] * w;
                }
            }
        }
        out[ic] += scale * part.t;
        d_current + scale * part.i
    }

    /// Outputs at (x, u).
    pub fn outputs(&self, _x: &[f64], pt: &Point) -> Outputs {
        let d = &self.d;
        let soc = (pt.theta_heat[0] - d.theta0[0]) / (d.theta100[0] - d.theta0[0]);
        Outputs {
            voltage_v: pt.v.value,
            anode_potential_v: pt.phi.value,
            core_temperature_k: pt.t_core,
            surface_temperature_k: pt.t_surface,
            soc,
            heat_w: pt.heat_w,
            ocv_v: pt.ocv_at_t,
            theta_surface_negative: pt.css[0] / d.cmax[0],
            theta_surface_positive: pt.css[1] / d.cmax[1],
            min_electrolyte_mol_per_m3: pt.min_ce,
        }
    }

    /// Gradients of U and φ⁻ w.r.t. x and I at (x, u).
    pub fn output_gradients(&self, _x: &[f64], pt: &Point) -> OutputGradients {
        let (mut voltage, mut anode_potential) = (vec![0.0; self.n], vec![0.0; self.n]);
        let voltage_d_current = self.add_gradient(pt, Grad::Voltage, 1.0, &mut voltage);
        let anode_potential_d_current =
            self.add_gradient(pt, Grad::AnodePotential, 1.0, &mut anode_potential);
        OutputGradients {
            voltage,
            anode_potential,
            voltage_d_current,
            anode_potential_d_current,
        }
    }

    /// Checks that the model can continue from this point (stopping events).
    pub fn check(&self, pt: &Point) -> Result<(), ModelError> {
        for (e, name) in [(0, "negative"), (1, "positive")] {
            let th = pt.css[e] / self.d.cmax[e];
            if !th.is_finite() {
                return Err(ModelError::Solver(format!(
                    "{name} surface stoichiometry is not a number (the solver diverged)"
                )));
            }
            if !(th > 0.0 && th < 1.0) {
                return Err(ModelError::StoichiometryOutOfRange {
                    electrode: name,
                    value: th,
                });
            }
        }
        if !(pt.min_ce > 0.0) {
            return Err(ModelError::ElectrolyteDepleted { value: pt.min_ce });
        }
        for t in [pt.t_core, pt.t_surface] {
            if !TEMPERATURE_RANGE_K.contains(&t) {
                return Err(ModelError::TemperatureOutOfRange { value: t });
            }
        }
        if !pt.v.value.is_finite() || !pt.phi.value.is_finite() {
            return Err(ModelError::Solver("non-finite output".into()));
        }
        let high = self.params.limits.max_voltage_v + VOLTAGE_MARGIN_V;
        let low = (self.params.limits.min_voltage_v - VOLTAGE_MARGIN_V).max(0.0);
        if !(pt.v.value >= low && pt.v.value <= high) {
            return Err(ModelError::VoltageOutOfRange {
                value: pt.v.value,
                low,
                high,
            });
        }
        Ok(())
    }

    /// Cyclable lithium in the two solid phases in mol (heat-bulk weights: exact for finite
    /// volumes, the TUM trapezoid otherwise).
    pub fn solid_lithium_mol(&self, x: &[f64], u: &Inputs) -> f64 {
        let pt = self.point(x, u);
        (0..2)
            .map(|e| pt.theta_heat[e] * self.d.cmax[e] * self.d.solid_volume[e])
            .sum()
    }

    /// Salt in the electrolyte per plate area in mol/m².
    pub fn electrolyte_salt_mol_per_m2(&self, x: &[f64]) -> f64 {
        let w = self.electrolyte.inventory_weights(&self.regions);
        ParticleGrid::dot(&w, &x[self.ce_range()])
    }

    /// Per-state absolute tolerance scale (concentrations vs temperatures).
    pub fn state_scale(&self) -> Vec<f64> {
        let mut s = vec![0.0; self.n];
        for e in 0..2 {
            s[self.block(e)]
                .iter_mut()
                .for_each(|v| *v = self.d.cmax[e]);
        }
        let ce0 = self.params.electrolyte.initial_concentration_mol_per_m3;
        s[self.ce_range()].iter_mut().for_each(|v| *v = ce0);
        s[self.n - 2] = 300.0;
        s[self.n - 1] = 300.0;
        s
    }
}

/// The outputs [`Model::add_gradient`] differentiates: U, φ⁻, and the heat's U_H.
#[derive(Clone, Copy)]
enum Grad {
    Voltage,
    AnodePotential,
    HeatOcv,
}

/// The OCPs clip θ to [0, 1]; the slope is zero outside.
fn clip_slope(theta: f64, slope: f64) -> f64 {
    if (0.0..=1.0).contains(&theta) {
        slope
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests;
