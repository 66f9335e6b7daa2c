//! A measured charge simulated for a fit: the two-node model driven by the measured current
//! and the chamber temperature, on the TR-BDF2 map over the file's own rows, with (when asked)
//! the exact forward sensitivities of U and T_s to the fitted parameters.

use super::data::MeasuredCharge;
use super::parameters::{Enters, FitParameter, CHAMBER_K_PER_LN, WINDOW_PER_LN};
use crate::integrate::{ParameterForcing, Stepper};
use crate::model::{grid::GridSpec, Inputs, Model, ModelError, Ramp, ThermalMode};
use crate::params::CellParameters;
use std::cell::RefCell;

/// Relative step of the central differences of f and g in a parameter (their error is
/// O(ε²) ≈ 1e-10 relative; the map's tangents themselves are exact).
const EPS: f64 = 1e-5;

/// One simulated charge: U and T_s at every row, and ∂/∂ ln θ of both (row-major rows × m)
/// when sensitivities were asked for; the model's OCV (at the heat's stoichiometries and the
/// core temperature, V) and SOC at every row beside them.
#[derive(Clone, Debug, Default)]
pub struct Simulated {
    pub voltage_v: Vec<f64>,
    pub surface_temperature_k: Vec<f64>,
    pub ocv_v: Vec<f64>,
    /// State of charge, a fraction (0–1).
    pub soc: Vec<f64>,
    pub d_voltage: Vec<f64>,
    pub d_surface_temperature: Vec<f64>,
}

/// The parameters' right-hand-side and voltage partials by central differences on a copy of
/// the model (multipliers through [`Model::set_factor`], the chamber's R_out through the
/// inputs), per ln θ.
struct Forcing {
    model: RefCell<Model>,
    params: Vec<FitParameter>,
    plus: RefCell<Vec<f64>>,
    minus: RefCell<Vec<f64>>,
}

impl Forcing {
    fn new(model: &Model, params: &[FitParameter]) -> Self {
        let n = model.n_states();
        Self {
            model: RefCell::new(model.clone()),
            params: params.to_vec(),
            plus: RefCell::new(vec![0.0; n]),
            minus: RefCell::new(vec![0.0; n]),
        }
    }

    /// Evaluates `eval` at θ_j (1 ± ε) and differences it into `diff`; a parameter that
    /// enters only the initial state has no partial here (`false`, nothing evaluated).
    fn central<R>(
        &self,
        j: usize,
        u: &Inputs,
        mut eval: impl FnMut(&Model, &Inputs) -> R,
        mut diff: impl FnMut(R, R),
    ) -> bool {
        let mut m = self.model.borrow_mut();
        match self.params[j].enters() {
            Enters::Model(f) => {
                m.set_factor(f, 1.0 + EPS);
                let a = eval(&m, u);
                m.set_factor(f, 1.0 - EPS);
                let b = eval(&m, u);
                m.set_factor(f, 1.0);
                diff(a, b);
            }
            Enters::ChamberROut => {
                let side = |s: f64| Inputs {
                    r_out_k_per_w: u.r_out_k_per_w * (1.0 + s * EPS),
                    ..*u
                };
                let a = eval(&m, &side(1.0));
                let b = eval(&m, &side(-1.0));
                diff(a, b);
            }
            Enters::ChamberOffset => {
                let side = |s: f64| Inputs {
                    ambient_k: u.ambient_k + s * EPS * CHAMBER_K_PER_LN,
                    ..*u
                };
                let a = eval(&m, &side(1.0));
                let b = eval(&m, &side(-1.0));
                diff(a, b);
            }
            Enters::InitialWindow(_) => return false,
        }
        true
    }

    /// ∂U/∂ ln θ_j at (x, u) with the state held.
    fn voltage_partial(&self, j: usize, x: &[f64], u: &Inputs) -> f64 {
        let mut d = 0.0;
        self.central(
            j,
            u,
            |m, u| m.outputs(x, &m.point(x, u)).voltage_v,
            |a, b| d = (a - b) / (2.0 * EPS),
        );
        d
    }
}

impl ParameterForcing for Forcing {
    fn count(&self) -> usize {
        self.params.len()
    }

    fn rhs_partials(&self, _model: &Model, x: &[f64], u: &Inputs, out: &mut [f64]) {
        let m = self.params.len();
        let ramp = Ramp::default();
        for j in 0..m {
            let (mut plus, mut minus) = (self.plus.borrow_mut(), self.minus.borrow_mut());
            let evaluated = self.central(
                j,
                u,
                |model, u| {
                    let pt = model.point(x, u);
                    model.rhs(x, u, &ramp, &pt, &mut plus);
                    std::mem::swap(&mut *plus, &mut *minus);
                },
                |_, _| {},
            );
            for i in 0..x.len() {
                // after the two swaps `plus` holds the +ε side again
                out[i * m + j] = if evaluated {
                    (plus[i] - minus[i]) / (2.0 * EPS)
                } else {
                    0.0
                };
            }
        }
    }
}

/// The model a charge is simulated with: `cell` (its capacity the file's, if it gives one),
/// two-node thermal.
pub fn charge_model(
    cell: &CellParameters,
    charge: &MeasuredCharge,
    grid: GridSpec,
) -> Result<Model, crate::Error> {
    charge_model_in(cell, charge, grid, ThermalMode::TwoNode)
}

/// [`charge_model`] in a thermal mode: `MeasuredSurface` takes the measured surface
/// temperature as an input (the TUM protocol: only the core is modelled).
pub fn charge_model_in(
    cell: &CellParameters,
    charge: &MeasuredCharge,
    grid: GridSpec,
    mode: ThermalMode,
) -> Result<Model, crate::Error> {
    let mut p = cell.clone();
    if let Some(c) = charge.capacity_ah {
        p.capacity.capacity_ah = c;
    }
    Model::new(p, grid, mode)
}

/// Simulates `charge` from 0 % SOC at the first measured temperature, each row interval one
/// map step at the interval's mean current, the chamber at `chamber_r_out` K/W (a model in
/// the measured-surface mode instead holds T_s over each row at the mean of its two readings,
/// second-order like the current, and T_s then carries no sensitivity). With `params`, also
/// the sensitivities to them.
pub fn simulate(
    model: Model,
    charge: &MeasuredCharge,
    chamber_r_out: f64,
    params: Option<&[FitParameter]>,
) -> Result<Simulated, ModelError> {
    match simulate_partial(model, charge, chamber_r_out, params) {
        (s, None) => Ok(s),
        (_, Some(e)) => Err(e),
    }
}

/// [`simulate`] that keeps the rows it reached when the model stops (with why).
pub fn simulate_partial(
    model: Model,
    charge: &MeasuredCharge,
    chamber_r_out: f64,
    params: Option<&[FitParameter]>,
) -> (Simulated, Option<ModelError>) {
    let mut out = Simulated::default();
    let r = run_rows(model, charge, chamber_r_out, params, &mut out);
    (out, r.err())
}

fn run_rows(
    model: Model,
    charge: &MeasuredCharge,
    chamber_r_out: f64,
    params: Option<&[FitParameter]>,
    out: &mut Simulated,
) -> Result<(), ModelError> {
    let n = model.n_states();
    let is = model.surface_index();
    let measured = model.thermal_mode == ThermalMode::MeasuredSurface;
    let forcing = params.map(|p| Forcing::new(&model, p));
    let m = params.map_or(0, |p| p.len());
    let mut st = Stepper::new(model);
    let t = &charge.profile.time_s;
    let i = &charge.profile.current_a;
    let mut x = st
        .model
        .initial_state(0.0, charge.surface_temperature_k[0])
        .map_err(ModelError::InvalidInput)?;
    let mut s = vec![0.0; n * m];
    // a window shift moves the start: ∂x₀/∂ ln θ = 0.01 × ∂x₀/∂Δθ
    for (j, p) in params.unwrap_or(&[]).iter().enumerate() {
        if let Enters::InitialWindow(e) = p.enters() {
            for (r, d) in st
                .model
                .initial_state_window_tangent(e)
                .into_iter()
                .enumerate()
            {
                s[r * m + j] = WINDOW_PER_LN * d;
            }
        }
    }
    let rows = t.len();
    *out = Simulated {
        voltage_v: Vec::with_capacity(rows),
        surface_temperature_k: Vec::with_capacity(rows),
        ocv_v: Vec::with_capacity(rows),
        soc: Vec::with_capacity(rows),
        d_voltage: Vec::with_capacity(rows * m),
        d_surface_temperature: Vec::with_capacity(rows * m),
    };
    let inputs = |current_a: f64| Inputs {
        current_a,
        r_out_k_per_w: chamber_r_out,
        ambient_k: charge.chamber_k,
    };
    let record = |st: &Stepper, x: &[f64], s: &[f64], u: &Inputs, out: &mut Simulated| {
        let pt = st.model.point(x, u);
        st.model.check(&pt)?;
        let o = st.model.outputs(x, &pt);
        out.voltage_v.push(o.voltage_v);
        out.ocv_v.push(o.ocv_v);
        out.soc.push(o.soc);
        out.surface_temperature_k.push(x[is]);
        if let Some(f) = &forcing {
            let g = st.model.output_gradients(x, &pt);
            for j in 0..m {
                let mut dv = f.voltage_partial(j, x, u);
                for r in 0..n {
                    dv += g.voltage[r] * s[r * m + j];
                }
                out.d_voltage.push(dv);
                out.d_surface_temperature.push(s[is * m + j]);
            }
        }
        Ok::<(), ModelError>(())
    };
    record(&st, &x, &s, &inputs(i[0]), out)?;
    for k in 0..rows - 1 {
        let u = inputs(0.5 * (i[k] + i[k + 1]));
        crate::integrate::check_inputs(&st.model, &u)?;
        let dt = t[k + 1] - t[k];
        if measured {
            let ts = &charge.surface_temperature_k;
            x[is] = 0.5 * (ts[k] + ts[k + 1]);
            s[is * m..(is + 1) * m].iter_mut().for_each(|v| *v = 0.0);
        }
        match &forcing {
            Some(f) => st
                .map
                .step_parameter_tangents(&st.model, &mut x, &u, dt, &mut s, f)?,
            None => st.map.step(&st.model, &mut x, &u, dt)?,
        }
        record(&st, &x, &s, &inputs(i[k + 1]), out)?;
    }
    Ok(())
}
