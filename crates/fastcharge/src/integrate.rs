//! Time integration of the model: two integrators from the same right-hand side and Jacobian.
//!
//! - [`Rosenbrock23`]: adaptive, error-controlled, linearly implicit Rosenbrock 2(3) method of
//!   Shampine & Reichelt (1997), the formula of MATLAB's `ode23s` that the TUM model uses.
//!   The plant integrates with it. One structured factorisation per step, no Newton iteration.
//! - [`TrBdf2`]: the fixed-step TR-BDF2 map x_{k+1} = h(x_k, u_k) (Bank et al. 1985; L-stable,
//!   second order), solved by Newton to a tight tolerance, with the exact Jacobians of the
//!   discrete map by the implicit-function theorem. The controllers predict with it.
//!
//! Why not diffsol (the recommended crate): its BDF would serve the plant, but the MPC needs the
//! derivatives of a *discrete* map reusing the model's structured factorisation, and the
//! microsecond step budget needs the O(n) banded-plus-low-rank solve of [`crate::linalg`];
//! both integrators are short (≈300 lines) and are tested against each other and against the
//! Jacobian by finite differences.

use crate::linalg::{BandedLowRank, ShiftedFactor};
use crate::model::{Factor, Inputs, Model, ModelError, Outputs, Point, Ramp};

/// A model state plus the adaptive integrator's step-size memory (not physics). The memory
/// lives here, not in the integrator, so that stepping on from a saved state repeats itself.
#[derive(Clone, Debug, PartialEq)]
pub struct CellState {
    pub x: Vec<f64>,
    /// Step size the adaptive integrator will try next, s.
    pub step_hint_s: f64,
    /// Current at the end of the last interval, A (NaN before the first).
    pub last_current_a: f64,
    /// First step after the last change of current, scaled to a unit change:
    /// h·|ΔI|^(2/3) in s·A^(2/3) (NaN until a change has been seen). See `JUMP_ORDER`.
    pub jump_step: f64,
}

/// First step of a state without a usable step-size memory, s (the error control takes over
/// from the first attempt).
const FIRST_STEP_S: f64 = 0.05;

impl CellState {
    /// A state with no step-size memory yet.
    pub fn new(x: Vec<f64>) -> Self {
        Self {
            x,
            step_hint_s: FIRST_STEP_S,
            last_current_a: f64::NAN,
            jump_step: f64::NAN,
        }
    }
}

/// Local order of the error of the first step after a jump of the current: the surface
/// concentration starts as √t, and the error estimate grows like |ΔI|·h^p with p ≈ 1–1.5 over
/// the steps that matter (measured on Chen2020 and the VTC5A, `examples/jump_steps.rs`), not
/// like the asymptotic h³.
const JUMP_ORDER: f64 = 1.5;
/// Error fraction the first step after a jump aims at (a rejection costs a whole step; 0.5,
/// 0.8 and 1.0 gave 4.22 + 0, 4.04 + 0.01 and 4.01 + 0.07 accepted + rejected steps per jump).
const JUMP_TARGET: f64 = 0.8;

/// Shared work buffers.
#[derive(Clone, Debug, Default)]
struct Work {
    jac: BandedLowRank,
    fu: [Vec<f64>; 2],
    factor: ShiftedFactor,
}

impl Default for BandedLowRank {
    fn default() -> Self {
        BandedLowRank::zeros(0, 0)
    }
}

/// Adaptive Rosenbrock 2(3) (`ode23s`) plant integrator.
#[derive(Clone, Debug)]
pub struct Rosenbrock23 {
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance relative to each state's scale (c_max, c_e0, 300 K).
    pub atol: f64,
    /// Largest internal step in s.
    pub max_step_s: f64,
    scale: Vec<f64>,
    w: Work,
    y1: Vec<f64>,
    f0: Vec<f64>,
    f1: Vec<f64>,
    f2: Vec<f64>,
    k1: Vec<f64>,
    k2: Vec<f64>,
    k3: Vec<f64>,
    tmp: Vec<f64>,
    domain_error: Option<ModelError>,
    /// The point at the last accepted y (with f2 = f there), reused by the next step.
    fsal: Option<Point>,
    /// Statistics of the last call.
    pub steps: usize,
    pub rejected: usize,
}

const D: f64 = 0.292_893_218_813_452_5; // 1/(2 + √2)
const E32: f64 = 7.414_213_562_373_095; // 6 + √2

impl Rosenbrock23 {
    pub fn new(model: &Model) -> Self {
        let n = model.n_states();
        let z = || vec![0.0; n];
        Self {
            // 1e-4: U within 0.03 mV and φ⁻ within 0.02 mV of a 1e-9 reference on the
            // 10 → 80 % 6 A charge (examples/full_charge.rs), far below the grid's 0.7 mV
            rtol: 1e-4,
            atol: 1e-7,
            // bounds the step across slow thermal transients; the error control decides below it
            max_step_s: 50.0,
            scale: model.state_scale(),
            w: Work::default(),
            y1: z(),
            f0: z(),
            f1: z(),
            f2: z(),
            k1: z(),
            k2: z(),
            k3: z(),
            tmp: z(),
            domain_error: None,
            fsal: None,
            steps: 0,
            rejected: 0,
        }
    }

    /// Advances `state` by `dt_s` with inputs `u` (current ramping by `ramp`).
    pub fn advance(
        &mut self,
        model: &Model,
        state: &mut CellState,
        u: &Inputs,
        ramp: &Ramp,
        dt_s: f64,
    ) -> Result<(), ModelError> {
        self.advance_observed(model, state, u, ramp, dt_s, &[], |_, _| true)
            .map(|_| ())
    }

    /// As [`advance`](Self::advance), calling `observe(t, x)` at each of the times `obs_s`
    /// (relative to the start, increasing, within (0, dt]) from the dense output. When
    /// `observe` returns false the integration stops there: `state` becomes the dense output
    /// at that instant (what was observed; a charge that reached its target is not
    /// integrated further, and a cycle's next step continues from the instant its last record
    /// shows); returns the time reached (dt_s unless stopped).
    #[allow(clippy::too_many_arguments)]
    pub fn advance_observed(
        &mut self,
        model: &Model,
        state: &mut CellState,
        u: &Inputs,
        ramp: &Ramp,
        dt_s: f64,
        obs_s: &[f64],
        mut observe: impl FnMut(f64, &[f64]) -> bool,
    ) -> Result<f64, ModelError> {
        self.steps = 0;
        self.rejected = 0;
        self.domain_error = None;
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(ModelError::Solver(format!(
                "dt_s: value {dt_s} (allowed: ≥ 0, finite)"
            )));
        }
        let n = model.n_states();
        let mut t = 0.0;
        // the memory is a hint: a restored state may carry anything
        let mut h = if state.step_hint_s.is_finite() {
            state.step_hint_s.clamp(1e-6, self.max_step_s)
        } else {
            FIRST_STEP_S
        };
        // a change of current restarts the surface transient: start from the step that the
        // last change, scaled to this one, could take
        let jump = (u.current_a - state.last_current_a).abs();
        let jumped = jump > 0.0 && jump.is_finite();
        if jumped && state.jump_step.is_finite() && state.jump_step > 0.0 {
            h = h
                .min(state.jump_step / jump.powf(1.0 / JUMP_ORDER))
                .max(1e-6);
        }
        let mut first = jumped;
        let mut next_obs = 0;
        let mut stop = false;
        let mut stop_at = 0.0;
        let y = &mut state.x;
        self.fsal = None;
        // f(y) and J(y) are valid for the current y (a rejected step keeps them)
        let mut linearised = false;
        // the last rejected attempt at this t (its step and error), for the order estimate
        let mut rejected_at: Option<(f64, f64)> = None;
        while t < dt_s * (1.0 - 1e-12) {
            // a bound on one call's work (≈ 1 s): a set the step control cannot get through is
            // an error, not a hang
            if self.steps + self.rejected > MAX_STEPS_PER_CALL {
                return Err(ModelError::Solver(format!(
                    "more than {MAX_STEPS_PER_CALL} internal steps in one interval of {} s (the parameters make the model too stiff or too fast to follow)",
                    crate::error::num(dt_s)
                )));
            }
            // tile what is left evenly instead of ending on a sliver; a piece may be up to 10 %
            // over the proposal when that saves one
            let rest = dt_s - t;
            let pieces = (rest / (1.1 * h)).ceil().max(1.0);
            let last = pieces == 1.0;
            let hh = if last { rest } else { rest / pieces };
            if !linearised {
                let ui = at(u, ramp, t);
                // first same as last: the accepted step already evaluated f at the new y
                let pt = match self.fsal.take() {
                    Some(pt) => {
                        std::mem::swap(&mut self.f0, &mut self.f2);
                        pt
                    }
                    None => {
                        let pt = model.point(y, &ui);
                        model.rhs(y, &ui, ramp, &pt, &mut self.f0);
                        pt
                    }
                };
                model.check(&pt)?;
                model.jacobian(y, &ui, &pt, &mut self.w.jac, &mut self.w.fu);
                linearised = true;
            }
            if self.w.factor.factor(&self.w.jac, hh * D).is_err() {
                h = hh / 4.0;
                self.rejected += 1;
                if !(h >= 1e-9) {
                    return Err(ModelError::Solver("singular iteration matrix".into()));
                }
                continue;
            }
            let ok = self.attempt(model, y, u, ramp, t, hh);
            let err = ok.unwrap_or(f64::INFINITY);
            if err <= 1.0 {
                // dense output for observations inside (t, t + hh]
                while next_obs < obs_s.len() && obs_s[next_obs] <= t + hh + 1e-12 {
                    let s = ((obs_s[next_obs] - t) / hh).clamp(0.0, 1.0);
                    let c1 = s * (1.0 - s) / (1.0 - 2.0 * D);
                    let c2 = s * (s - 2.0 * D) / (1.0 - 2.0 * D);
                    let (k1, k2) = (&self.k1[..n], &self.k2[..n]);
                    let y1 = &self.y1[..n];
                    for (i, o) in self.tmp[..n].iter_mut().enumerate() {
                        // within the values at the step's ends: the interpolant's overshoot
                        // (an electrolyte near depletion dipped below 0 between two valid
                        // states) never takes an observation out of the model's domain
                        let (lo, hi) = (y[i].min(y1[i]), y[i].max(y1[i]));
                        *o = (y[i] + hh * (c1 * k1[i] + c2 * k2[i])).clamp(lo, hi);
                    }
                    let go_on = observe(obs_s[next_obs], &self.tmp);
                    next_obs += 1;
                    if !go_on {
                        stop = true;
                        stop_at = obs_s[next_obs - 1];
                        break;
                    }
                }
                if first {
                    // remember this jump's first step, scaled to the target error (by at most 4×:
                    // one error says little about a far larger step) and to a unit jump
                    let fit = (JUMP_TARGET / err.max(1e-3))
                        .powf(1.0 / JUMP_ORDER)
                        .min(4.0);
                    state.jump_step = hh * fit * jump.powf(1.0 / JUMP_ORDER);
                    first = false;
                }
                if stop {
                    y.copy_from_slice(&self.tmp[..n]);
                    t = stop_at;
                    self.fsal = None;
                } else {
                    y.copy_from_slice(&self.y1);
                    t += hh;
                }
                linearised = false;
                rejected_at = None;
                self.steps += 1;
                let fac = if err > 0.0 {
                    0.8 * err.powf(-1.0 / 3.0)
                } else {
                    5.0
                };
                let hn = hh * fac.clamp(0.2, 5.0);
                if !last || hn < h {
                    h = hn.min(self.max_step_s);
                }
                if stop {
                    break;
                }
            } else {
                self.rejected += 1;
                self.fsal = None;
                // after a jump of the input the error grows like h^p with p ≈ 1–1.5, not the
                // asymptotic h³ (the surface concentration's √t start): estimate p from two
                // rejections at the same t, assume p = 1.5 at the first
                let p = match rejected_at {
                    Some((h0, e0)) if e0 > err && h0 > hh => {
                        ((e0 / err).ln() / (h0 / hh).ln()).clamp(1.0, 3.0)
                    }
                    _ => 1.5,
                };
                let fac = if err.is_finite() {
                    0.8 * err.powf(-1.0 / p)
                } else {
                    0.25
                };
                rejected_at = err.is_finite().then_some((hh, err));
                h = hh * fac.clamp(0.05, 0.5);
                if !(h >= 1e-9) {
                    // a step that keeps leaving the model's domain is that event, not a
                    // solver failure
                    if let Some(e) = self.domain_error.take() {
                        return Err(e);
                    }
                    return Err(ModelError::Solver(format!(
                        "step size underflow at t = {t:.3} s (error estimate {err:.3e})"
                    )));
                }
            }
        }
        state.step_hint_s = h;
        let u_end = at(u, ramp, t.min(dt_s));
        state.last_current_a = u_end.current_a;
        let pt = model.point(y, &u_end);
        model.check(&pt)?;
        Ok(if stop { t } else { dt_s })
    }

    /// One Rosenbrock step of size h from y at time t (factor already at y); y1 ← result.
    /// Returns the scaled error norm, or None when a stage was not finite.
    fn attempt(
        &mut self,
        model: &Model,
        y: &[f64],
        u: &Inputs,
        ramp: &Ramp,
        t: f64,
        h: f64,
    ) -> Option<f64> {
        let n = y.len();
        // ∂f/∂t = ∂f/∂I · dI/dt (the surface ramp is already constant in f)
        let hdt = h * D * ramp.current_a_per_s;
        // the vectors sliced to n once, so the loops below carry no bounds checks
        let fu = &self.w.fu[0][..n];
        let (f0, k1) = (&self.f0[..n], &mut self.k1[..n]);
        for i in 0..n {
            k1[i] = f0[i] + hdt * fu[i];
        }
        self.w.factor.solve(k1);
        let tmp = &mut self.tmp[..n];
        for i in 0..n {
            tmp[i] = y[i] + 0.5 * h * k1[i];
        }
        let u1 = at(u, ramp, t + 0.5 * h);
        let pt = model.point(tmp, &u1);
        model.rhs(tmp, &u1, ramp, &pt, &mut self.f1);
        let (f1, k2, y1) = (&self.f1[..n], &mut self.k2[..n], &mut self.y1[..n]);
        for i in 0..n {
            k2[i] = f1[i] - k1[i];
        }
        self.w.factor.solve(k2);
        for i in 0..n {
            k2[i] += k1[i];
            y1[i] = y[i] + h * k2[i];
        }
        let u2 = at(u, ramp, t + h);
        let pt = model.point(y1, &u2);
        model.rhs(y1, &u2, ramp, &pt, &mut self.f2);
        let (f2, k3) = (&self.f2[..n], &mut self.k3[..n]);
        for i in 0..n {
            k3[i] = f2[i] - E32 * (k2[i] - f1[i]) - 2.0 * (k1[i] - f0[i]) + hdt * fu[i];
        }
        self.w.factor.solve(k3);
        let scale = &self.scale[..n];
        let mut err: f64 = 0.0;
        for i in 0..n {
            let e = h / 6.0 * (k1[i] - 2.0 * k2[i] + k3[i]);
            let w = self.atol * scale[i] + self.rtol * y[i].abs().max(y1[i].abs());
            let r = (e / w).abs();
            if !r.is_finite() || !y1[i].is_finite() {
                return None;
            }
            err = err.max(r);
        }
        // a step that lands outside the model's domain is rejected
        if let Err(e) = model.check(&pt) {
            self.domain_error = Some(e);
            return None;
        }
        self.fsal = Some(pt);
        Some(err)
    }
}

fn at(u: &Inputs, ramp: &Ramp, t: f64) -> Inputs {
    Inputs {
        current_a: u.current_a + ramp.current_a_per_s * t,
        ..*u
    }
}

/// Jacobians of one discrete step x_{k+1} = h(x_k, u_k).
#[derive(Clone, Debug)]
pub struct StepJacobians {
    /// ∂x_{k+1}/∂x_k, row-major n × n.
    pub dx_dx: Vec<f64>,
    /// ∂x_{k+1}/∂I_k and ∂x_{k+1}/∂R_out,k (length n each).
    pub dx_du: [Vec<f64>; 2],
}

/// Fixed-step TR-BDF2 discrete map with exact sensitivities.
#[derive(Clone, Debug)]
pub struct TrBdf2 {
    /// Largest substep in s (a step of dt uses ceil(dt/max_substep) equal substeps).
    pub max_substep_s: f64,
    /// Newton tolerance on the scaled update.
    pub newton_tol: f64,
    scale: Vec<f64>,
    wg: Work,
    w1: Work,
    fac_n: ShiftedFactor,
    jn: BandedLowRank,
    fun: [Vec<f64>; 2],
    fn_: Vec<f64>,
    f: Vec<f64>,
    yg: Vec<f64>,
    rhs_c: Vec<f64>,
    dy: Vec<f64>,
    js: Vec<f64>,
    sg: Vec<f64>,
    /// ∂f/∂θ at y_n, y_g and y_1 of a substep (parameter tangents only).
    fp: Vec<f64>,
    /// Newton iterations of the last call.
    pub newton_iterations: usize,
    /// States saved before substeps that may be split, one per depth.
    saves: Vec<Vec<f64>>,
}

/// Tangents carried through a step: S (row-major n × cols), the columns of this step's
/// inputs and the columns of parameters whose ∂f/∂θ a [`ParameterForcing`] supplies.
struct Tangents<'a> {
    s: &'a mut [f64],
    cols: usize,
    input_cols: Option<[usize; 2]>,
    params: Option<(&'a dyn ParameterForcing, usize)>,
}

/// The right-hand side's derivatives with respect to m parameters, ∂f/∂θ: the forcing term
/// of the parameter sensitivities S_θ = ∂x/∂θ, carried through the map as the inputs' are
/// (a fit's exact gradients through the same discrete map the residuals come from).
pub trait ParameterForcing {
    /// m, the number of parameters.
    fn count(&self) -> usize;
    /// Writes ∂f_i/∂θ_j at (x, u) into `out[i * m + j]` (row-major n × m, overwritten).
    fn rhs_partials(&self, model: &Model, x: &[f64], u: &Inputs, out: &mut [f64]);
}

/// ∂f/∂θ of factors on the model's parameters ([`Model::set_factor`]) at their current
/// values θ, by central differences on a copy of the model (relative ε = 1e-5: O(ε²)): the
/// forcing of the sensitivities to the factors a filter carries.
#[derive(Clone, Debug)]
pub struct FactorForcing {
    model: std::cell::RefCell<Model>,
    factors: Vec<(Factor, f64)>,
    plus: std::cell::RefCell<Vec<f64>>,
    minus: std::cell::RefCell<Vec<f64>>,
}

/// Relative step of [`FactorForcing`]'s differences.
const FACTOR_EPS: f64 = 1e-5;

impl FactorForcing {
    /// The forcing of `factors` (with their values) on a copy of `model`.
    pub fn new(model: &Model, factors: Vec<(Factor, f64)>) -> Self {
        let n = model.n_states();
        let mut m = model.clone();
        for &(f, v) in &factors {
            m.set_factor(f, v);
        }
        Self {
            model: std::cell::RefCell::new(m),
            factors,
            plus: std::cell::RefCell::new(vec![0.0; n]),
            minus: std::cell::RefCell::new(vec![0.0; n]),
        }
    }

    /// Moves factor `j` to `value` (an estimate that was corrected).
    pub fn set_value(&mut self, j: usize, value: f64) {
        let f = self.factors[j].0;
        self.factors[j].1 = value;
        self.model.get_mut().set_factor(f, value);
    }
}

impl ParameterForcing for FactorForcing {
    fn count(&self) -> usize {
        self.factors.len()
    }

    fn rhs_partials(&self, _model: &Model, x: &[f64], u: &Inputs, out: &mut [f64]) {
        let m = self.factors.len();
        let mut model = self.model.borrow_mut();
        let (mut plus, mut minus) = (self.plus.borrow_mut(), self.minus.borrow_mut());
        let ramp = Ramp::default();
        for (j, &(f, v)) in self.factors.iter().enumerate() {
            let d = FACTOR_EPS * v;
            for (side, buf) in [(v + d, &mut *plus), (v - d, &mut *minus)] {
                model.set_factor(f, side);
                let pt = model.point(x, u);
                model.rhs(x, u, &ramp, &pt, buf);
            }
            model.set_factor(f, v);
            for i in 0..x.len() {
                out[i * m + j] = (plus[i] - minus[i]) / (2.0 * d);
            }
        }
    }
}

/// Halvings of a substep whose Newton iteration failed (1 s → 1/64 s).
const MAX_SPLITS: u32 = 6;

const GAMMA: f64 = 2.0 - std::f64::consts::SQRT_2;
/// γ/2 = (1 − γ)/(2 − γ): both stages share this coefficient.
const DG: f64 = 1.0 - std::f64::consts::FRAC_1_SQRT_2;

impl TrBdf2 {
    pub fn new(model: &Model) -> Self {
        let n = model.n_states();
        let z = || vec![0.0; n];
        Self {
            max_substep_s: 1.0,
            newton_tol: 1e-10,
            scale: model.state_scale(),
            wg: Work::default(),
            w1: Work::default(),
            fac_n: ShiftedFactor::default(),
            jn: BandedLowRank::zeros(n, 4),
            fun: [z(), z()],
            fn_: z(),
            f: z(),
            yg: z(),
            rhs_c: z(),
            dy: z(),
            js: Vec::new(),
            sg: Vec::new(),
            fp: Vec::new(),
            saves: Vec::new(),
            newton_iterations: 0,
        }
    }

    fn substeps(&self, dt: f64) -> usize {
        ((dt / self.max_substep_s) - 1e-9).ceil().max(1.0) as usize
    }

    /// x ← h(x, u) over dt_s.
    pub fn step(
        &mut self,
        model: &Model,
        x: &mut [f64],
        u: &Inputs,
        dt_s: f64,
    ) -> Result<(), ModelError> {
        self.newton_iterations = 0;
        let m = self.substeps(dt_s);
        let h = dt_s / m as f64;
        for _ in 0..m {
            self.substep_or_split(model, x, u, h, &mut None, 0)?;
        }
        Ok(())
    }

    /// One substep of `h`; where its Newton iteration fails (a stiff transient the 1 s map
    /// cannot take in one go: plated lithium stripping within a fraction of a second at a
    /// high anode potential), the substep is taken as two of `h`/2, down to `h`/64. The map
    /// stays one fixed function of (x, u) and its tangents stay exact: they are carried
    /// through the halves as through any substeps.
    fn substep_or_split(
        &mut self,
        model: &Model,
        x: &mut [f64],
        u: &Inputs,
        h: f64,
        tangents: &mut Option<Tangents<'_>>,
        depth: u32,
    ) -> Result<(), ModelError> {
        // the state before the substep, in a buffer per depth (no allocation once warm)
        let d = depth as usize;
        if self.saves.len() <= d {
            self.saves.resize(d + 1, Vec::new());
        }
        self.saves[d].clear();
        self.saves[d].extend_from_slice(x);
        let r = match tangents {
            None => self.substep(model, x, u, h, false),
            Some(t) => self.tangent_substep(model, x, u, h, t),
        };
        match r {
            Err(ModelError::Solver(_)) if depth < MAX_SPLITS => {
                x.copy_from_slice(&self.saves[d]);
                self.substep_or_split(model, x, u, h / 2.0, tangents, depth + 1)?;
                self.substep_or_split(model, x, u, h / 2.0, tangents, depth + 1)
            }
            r => r,
        }
    }

    /// x ← h(x, u) over dt_s, returning the exact Jacobians of the map.
    pub fn step_with_jacobians(
        &mut self,
        model: &Model,
        x: &mut [f64],
        u: &Inputs,
        dt_s: f64,
    ) -> Result<StepJacobians, ModelError> {
        self.step_with_jacobians_in(model, x, u, dt_s, None)
            .map(|(j, _)| j)
    }

    /// [`Self::step_with_jacobians`] that also returns ∂x⁺/∂θ (row-major n × m) for the m
    /// parameters whose ∂f/∂θ `forcing` supplies, from the same tangent pass: exact for the
    /// map as the state's columns are, at the cost of m more columns and the forcing's
    /// evaluations (instead of one more map step per parameter for a difference).
    pub fn step_with_jacobians_in(
        &mut self,
        model: &Model,
        x: &mut [f64],
        u: &Inputs,
        dt_s: f64,
        forcing: Option<&dyn ParameterForcing>,
    ) -> Result<(StepJacobians, Vec<f64>), ModelError> {
        let n = model.n_states();
        let m = forcing.map_or(0, |f| f.count());
        // seeds S = [I | 0 0 | 0]: columns 0..n for x, n and n+1 for (I, R_out), then θ
        let cols = n + 2 + m;
        let mut s = vec![0.0; n * cols];
        for i in 0..n {
            s[i * cols + i] = 1.0;
        }
        let params = forcing.map(|f| (f, n + 2));
        self.tangent_steps(model, x, u, dt_s, &mut s, cols, Some([n, n + 1]), params)?;
        let mut dx_dx = vec![0.0; n * n];
        let mut dx_dp = vec![0.0; n * m];
        for r in 0..n {
            dx_dx[r * n..(r + 1) * n].copy_from_slice(&s[r * cols..r * cols + n]);
            dx_dp[r * m..(r + 1) * m].copy_from_slice(&s[r * cols + n + 2..(r + 1) * cols]);
        }
        let j = StepJacobians {
            dx_dx,
            dx_du: [
                (0..n).map(|r| s[r * cols + n]).collect(),
                (0..n).map(|r| s[r * cols + n + 1]).collect(),
            ],
        };
        Ok((j, dx_dp))
    }

    /// x ← h(x, u) over dt_s while carrying tangents: S (row-major n × m, the derivative of x
    /// with respect to m parameters) becomes ∂x⁺/∂x · S, plus ∂x⁺/∂I and ∂x⁺/∂R_out added to
    /// the columns `input_cols` (when this step's inputs are among the parameters). This is
    /// the forward sensitivity of a horizon that the MPC condenses.
    #[allow(clippy::too_many_arguments)]
    pub fn step_tangents(
        &mut self,
        model: &Model,
        x: &mut [f64],
        u: &Inputs,
        dt_s: f64,
        s: &mut [f64],
        cols: usize,
        input_cols: Option<[usize; 2]>,
    ) -> Result<(), ModelError> {
        self.tangent_steps(model, x, u, dt_s, s, cols, input_cols, None)
    }

    /// x ← h(x, u; θ) over dt_s while carrying parameter sensitivities: S (row-major
    /// n × m, m = `forcing.count()`, ∂x/∂θ) becomes ∂x⁺/∂x · S + ∂x⁺/∂θ, with ∂f/∂θ from
    /// `forcing` at each stage's converged point (TR-BDF2 differentiated exactly, as for the
    /// inputs in [`Self::step_tangents`]).
    pub fn step_parameter_tangents(
        &mut self,
        model: &Model,
        x: &mut [f64],
        u: &Inputs,
        dt_s: f64,
        s: &mut [f64],
        forcing: &dyn ParameterForcing,
    ) -> Result<(), ModelError> {
        let cols = forcing.count();
        self.tangent_steps(model, x, u, dt_s, s, cols, None, Some((forcing, 0)))
    }

    /// The substeps of a step carrying S (row-major n × cols): the inputs' columns
    /// `input_cols`, the parameters' from column `params.1` on.
    #[allow(clippy::too_many_arguments)]
    fn tangent_steps(
        &mut self,
        model: &Model,
        x: &mut [f64],
        u: &Inputs,
        dt_s: f64,
        s: &mut [f64],
        cols: usize,
        input_cols: Option<[usize; 2]>,
        params: Option<(&dyn ParameterForcing, usize)>,
    ) -> Result<(), ModelError> {
        let n = model.n_states();
        debug_assert_eq!(s.len(), n * cols);
        self.newton_iterations = 0;
        let m = self.substeps(dt_s);
        let h = dt_s / m as f64;
        self.js.resize(n * cols, 0.0);
        self.sg.resize(n * cols, 0.0);
        let mut t = Some(Tangents {
            s,
            cols,
            input_cols,
            params,
        });
        for _ in 0..m {
            self.substep_or_split(model, x, u, h, &mut t, 0)?;
        }
        Ok(())
    }

    /// One substep carrying the tangents (they change only once the substep succeeded).
    fn tangent_substep(
        &mut self,
        model: &Model,
        x: &mut [f64],
        u: &Inputs,
        h: f64,
        t: &mut Tangents<'_>,
    ) -> Result<(), ModelError> {
        let n = model.n_states();
        let (s, cols, input_cols, params) = (&mut *t.s, t.cols, t.input_cols, t.params);
        let (a, b) = bdf2_coefficients();
        // ∂f/∂θ at the substep's start y_n (before the substep overwrites x)
        let mut fp = std::mem::take(&mut self.fp);
        if let Some((forcing, _)) = params {
            let m = forcing.count();
            fp.resize(3 * n * m, 0.0);
            forcing.rhs_partials(model, x, u, &mut fp[..n * m]);
        }
        {
            if let Err(e) = self.substep(model, x, u, h, true) {
                self.fp = fp;
                return Err(e);
            }
            if let Some((forcing, _)) = params {
                let m = forcing.count();
                let (_, rest) = fp.split_at_mut(n * m);
                let (g, one) = rest.split_at_mut(n * m);
                forcing.rhs_partials(model, &self.yg, u, g);
                forcing.rhs_partials(model, x, u, one);
            }
            self.jn.matmat_rows(s, &mut self.js, cols);
            // stage 1: (I − dh J_g) S_g = (I + dh J_n) S + dh (F_g + F_n) E
            for i in 0..n {
                for c in 0..cols {
                    self.sg[i * cols + c] = s[i * cols + c] + DG * h * self.js[i * cols + c];
                }
                if let Some([ci, cr]) = input_cols {
                    self.sg[i * cols + ci] += DG * h * (self.wg.fu[0][i] + self.fun[0][i]);
                    self.sg[i * cols + cr] += DG * h * (self.wg.fu[1][i] + self.fun[1][i]);
                }
                if let Some((forcing, c0)) = params {
                    let m = forcing.count();
                    for j in 0..m {
                        let (fn_, fg) = (fp[i * m + j], fp[n * m + i * m + j]);
                        self.sg[i * cols + c0 + j] += DG * h * (fg + fn_);
                    }
                }
            }
            self.wg.factor.solve_rows(&mut self.sg, cols);
            // stage 2: (I − dh J_1) S_1 = a S_g − b S + dh F_1 E
            for i in 0..n {
                for c in 0..cols {
                    s[i * cols + c] = a * self.sg[i * cols + c] - b * s[i * cols + c];
                }
                if let Some([ci, cr]) = input_cols {
                    s[i * cols + ci] += DG * h * self.w1.fu[0][i];
                    s[i * cols + cr] += DG * h * self.w1.fu[1][i];
                }
                if let Some((forcing, c0)) = params {
                    let m = forcing.count();
                    for j in 0..m {
                        s[i * cols + c0 + j] += DG * h * fp[2 * n * m + i * m + j];
                    }
                }
            }
            self.w1.factor.solve_rows(s, cols);
        }
        self.fp = fp;
        Ok(())
    }

    /// One TR-BDF2 substep of size h. Both stages iterate with the factorisation of
    /// I − dh J(y_n) (stage 2, when `exact`, with the one at the converged y_g). With `exact`,
    /// each stage's factorisation is refreshed at its converged value so that the
    /// sensitivities are exact.
    fn substep(
        &mut self,
        model: &Model,
        y: &mut [f64],
        u: &Inputs,
        h: f64,
        exact: bool,
    ) -> Result<(), ModelError> {
        let n = y.len();
        let ramp = Ramp::default();
        let pt = model.point(y, u);
        model.check(&pt)?;
        model.rhs(y, u, &ramp, &pt, &mut self.fn_);
        model.jacobian(y, u, &pt, &mut self.jn, &mut self.fun);
        let mut fac_n = std::mem::take(&mut self.fac_n);
        fac_n
            .factor(&self.jn, DG * h)
            .map_err(|_| ModelError::Solver("singular Newton matrix".into()))?;
        // stage 1 (trapezoid to t + γh): y_g − dh f(y_g) = y + dh f(y)
        for i in 0..n {
            self.rhs_c[i] = y[i] + DG * h * self.fn_[i];
            self.yg[i] = y[i] + GAMMA * h * self.fn_[i];
        }
        let mut yg = std::mem::take(&mut self.yg);
        let mut wg = std::mem::take(&mut self.wg);
        let r = self.newton(model, &mut yg, u, h, &mut wg, exact, &fac_n);
        self.yg = yg;
        if let Err(e) = r {
            self.wg = wg;
            self.fac_n = fac_n;
            return Err(e);
        }
        // stage 2 (BDF2): y1 − dh f(y1) = a y_g − b y
        let (a, b) = bdf2_coefficients();
        for i in 0..n {
            self.rhs_c[i] = a * self.yg[i] - b * y[i];
            // extrapolated predictor
            self.dy[i] = y[i] + (self.yg[i] - y[i]) / GAMMA;
        }
        y.copy_from_slice(&self.dy);
        let mut w1 = std::mem::take(&mut self.w1);
        let start = if exact { &wg.factor } else { &fac_n };
        let r = self.newton(model, y, u, h, &mut w1, exact, start);
        self.w1 = w1;
        self.wg = wg;
        self.fac_n = fac_n;
        r
    }

    /// Solves z − dh f(z) = rhs_c by simplified Newton: it iterates with `start` and
    /// factorises afresh (into `w`) only when the contraction is slow; with `exact` it leaves in
    /// `w` the Jacobian and factorisation at the converged z.
    #[allow(clippy::too_many_arguments)]
    fn newton(
        &mut self,
        model: &Model,
        z: &mut [f64],
        u: &Inputs,
        h: f64,
        w: &mut Work,
        exact: bool,
        start: &ShiftedFactor,
    ) -> Result<(), ModelError> {
        let n = z.len();
        let ramp = Ramp::default();
        let mut own = false;
        let mut prev: f64 = f64::INFINITY;
        for it in 0..25 {
            let pt: Point = model.point(z, u);
            model.rhs(z, u, &ramp, &pt, &mut self.f);
            for i in 0..n {
                self.dy[i] = self.rhs_c[i] + DG * h * self.f[i] - z[i];
            }
            if own {
                w.factor.solve(&mut self.dy)
            } else {
                start.solve(&mut self.dy)
            }
            let mut nrm: f64 = 0.0;
            for i in 0..n {
                z[i] += self.dy[i];
                nrm = nrm.max((self.dy[i] / self.scale[i]).abs());
            }
            self.newton_iterations += 1;
            if !nrm.is_finite() {
                return Err(ModelError::Solver(
                    "Newton iteration diverged (non-finite)".into(),
                ));
            }
            if nrm < self.newton_tol {
                if exact {
                    // refresh J and the factorisation at the converged value
                    let pt = model.point(z, u);
                    model.check(&pt)?;
                    model.jacobian(z, u, &pt, &mut w.jac, &mut w.fu);
                    w.factor
                        .factor(&w.jac, DG * h)
                        .map_err(|_| ModelError::Solver("singular Newton matrix".into()))?;
                }
                return Ok(());
            }
            if it > 6 && nrm > 1e-2 {
                break;
            }
            if nrm > 0.2 * prev {
                // slow contraction: a fresh iteration matrix at the current iterate
                let pt = model.point(z, u);
                model.jacobian(z, u, &pt, &mut w.jac, &mut w.fu);
                w.factor
                    .factor(&w.jac, DG * h)
                    .map_err(|_| ModelError::Solver("singular Newton matrix".into()))?;
                own = true;
            }
            prev = nrm;
        }
        Err(ModelError::Solver(format!(
            "Newton did not converge in the TR-BDF2 stage (step {h} s)"
        )))
    }
}

/// BDF2 stage weights a = 1/(γ(2 − γ)), b = (1 − γ)²/(γ(2 − γ)).
fn bdf2_coefficients() -> (f64, f64) {
    let den = GAMMA * (2.0 - GAMMA);
    (1.0 / den, (1.0 - GAMMA) * (1.0 - GAMMA) / den)
}

/// The step interface for controllers and users: one model, one state, a 1 s (or any) step.
#[derive(Clone, Debug)]
pub struct Stepper {
    pub model: Model,
    pub plant: Rosenbrock23,
    pub map: TrBdf2,
}

impl Stepper {
    pub fn new(model: Model) -> Self {
        let plant = Rosenbrock23::new(&model);
        let map = TrBdf2::new(&model);
        Self { model, plant, map }
    }

    /// Initial state at `soc` and uniform temperature.
    pub fn initial_state(
        &self,
        soc: f64,
        temperature_k: f64,
    ) -> Result<CellState, crate::error::Invalid> {
        Ok(CellState::new(
            self.model.initial_state(soc, temperature_k)?,
        ))
    }

    /// Outputs of a state under inputs u, checked against the model's range (the first record
    /// of a run is checked as every step is).
    pub fn checked_outputs(&self, x: &[f64], u: &Inputs) -> Result<Outputs, ModelError> {
        check_inputs(&self.model, u)?;
        let pt = self.model.point(x, u);
        self.model.check(&pt)?;
        Ok(self.model.outputs(x, &pt))
    }

    /// Outputs at the end of a step, checked against the model's range (inputs were checked
    /// when the step began).
    fn checked_end(&self, x: &[f64], u: &Inputs) -> Result<Outputs, ModelError> {
        let pt = self.model.point(x, u);
        self.model.check(&pt)?;
        Ok(self.model.outputs(x, &pt))
    }

    /// Outputs of a state under inputs u.
    pub fn outputs(&self, x: &[f64], u: &Inputs) -> Outputs {
        let pt = self.model.point(x, u);
        self.model.outputs(x, &pt)
    }

    /// Adaptive (error-controlled) step: the plant.
    pub fn step(
        &mut self,
        state: &CellState,
        u: &Inputs,
        dt_s: f64,
    ) -> Result<(CellState, Outputs), ModelError> {
        check_inputs(&self.model, u)?;
        let mut s = state.clone();
        self.plant
            .advance(&self.model, &mut s, u, &Ramp::default(), dt_s)?;
        // the state reached is checked as the next step's start would be (a step that ends
        // outside the model's range is an error, never a result)
        let y = self.checked_end(&s.x, u)?;
        Ok((s, y))
    }

    /// Discrete-map step (TR-BDF2), as the controllers predict.
    pub fn step_discrete(
        &mut self,
        state: &CellState,
        u: &Inputs,
        dt_s: f64,
    ) -> Result<(CellState, Outputs), ModelError> {
        check_inputs(&self.model, u)?;
        let mut s = state.clone();
        self.map.step(&self.model, &mut s.x, u, dt_s)?;
        // the state reached is checked as the next step's start would be (a step that ends
        // outside the model's range is an error, never a result)
        let y = self.checked_end(&s.x, u)?;
        Ok((s, y))
    }

    /// Discrete-map step with ∂x_{k+1}/∂x_k, ∂x_{k+1}/∂(I, R_out) and the output gradients at
    /// the new state.
    #[allow(clippy::type_complexity)]
    pub fn step_with_jacobians(
        &mut self,
        state: &CellState,
        u: &Inputs,
        dt_s: f64,
    ) -> Result<
        (
            CellState,
            Outputs,
            StepJacobians,
            crate::model::OutputGradients,
        ),
        ModelError,
    > {
        check_inputs(&self.model, u)?;
        let mut s = state.clone();
        let j = self
            .map
            .step_with_jacobians(&self.model, &mut s.x, u, dt_s)?;
        let pt = self.model.point(&s.x, u);
        let y = self.model.outputs(&s.x, &pt);
        let g = self.model.output_gradients(&s.x, &pt);
        Ok((s, y, j, g))
    }
}

/// Input sanity (a NaN current must never enter the solver).
pub fn check_inputs(model: &Model, u: &Inputs) -> Result<(), ModelError> {
    use crate::error::{in_range, positive};
    let bad = ModelError::InvalidInput;
    in_range("current_a", u.current_a, -MAX_CURRENT_A, MAX_CURRENT_A).map_err(bad)?;
    if model.thermal_mode == crate::model::ThermalMode::TwoNode {
        positive("r_out_k_per_w", u.r_out_k_per_w).map_err(bad)?;
    }
    let t = crate::model::AMBIENT_RANGE_K;
    in_range("ambient_k", u.ambient_k, *t.start(), *t.end()).map_err(bad)?;
    Ok(())
}

/// Most records one call of the plant observes: long runs are integrated in chunks of this
/// many (the observation times are a vector, and a binding's interrupt is seen between them).
pub const OBSERVATIONS_PER_CALL: usize = 600;

/// Most internal steps of the plant in one call (an interval or a chunk of records).
pub const MAX_STEPS_PER_CALL: usize = 100_000;

/// Largest current magnitude any input may ask for, A (a bound chosen here, beyond any
/// cylindrical cell's rating; the model's own voltage range refuses what is physically out of
/// reach below it).
pub const MAX_CURRENT_A: f64 = 1e3;
