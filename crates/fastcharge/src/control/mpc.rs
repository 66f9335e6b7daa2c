//! Nonlinear MPC with a dual-resolution horizon (paper §III-C, problem 9).
//!
//! Decision variables: i_n and r_n over N = N_fine + N_coarse intervals of Δt_fine and
//! Δt_coarse (default 4 × 1 s + 4 × 15 s). Constraints: input bounds; U ≤ U_lim and
//! φ⁻ ≥ φ⁻_lim on the fine intervals; T_c ≤ T_c,lim on all, each evaluated at the end of its
//! interval (where U and T_c peak and φ⁻ dips under a charging current), softened by penalised
//! slacks so the QP is always feasible.
//!
//! **Weights.** Taken literally (i in A) β = 10 outweighs the current reward and the optimum
//! from rest is zero current. We therefore read the cost on scaled inputs ĩ = i/I_max,
//! r̃ = r/R_max:
//!
//!   J = Σ_n [ −(2/N) ĩ_n + β (ĩ_n − ĩ_{n−1})² + γ (r̃_n − r̃_{n−1})² ]  (ĩ_{−1} = last applied)
//!
//! The reward −(2/N)ĩ is the tangent of the paper's −α i² = −ĩ²/N at full current (same
//! value and slope there, same ordering of currents). Unlike −ĩ² it has no stationary point at
//! zero current and keeps every SQP subproblem a convex QP. With β = 10 the controller ramps
//! from rest by ≈ 1.5 A per second (shifting all N currents by δ gains 2δ/I_max and costs
//! β(δ/I_max)²); `fastcharge paper` reports the charge time against β. γ defaults to 1e-2,
//! ten times the paper's, which keeps R_out from chattering where T_c is near its limit and
//! R_out hardly moves the cost (see [`MpcSettings::default`]).
//!
//! **Solver.** SQP: each iteration simulates the horizon with the discrete map and its exact
//! tangents ([`crate::integrate::TrBdf2::step_tangents`]), condenses the linearised
//! constraints onto the 2N inputs and solves the QP with clarabel; a merit line search
//! (cost + penalty on violation) globalises it, and it stops when the scaled step is below
//! `sqp_tolerance` (the paper's fmincon step tolerance 1e-5). RTI mode does one QP per
//! control step. Warm start: the previous solution shifted by one interval.

use super::qp::DenseQp;
use super::{Action, ControlInfo, Controller, Estimate, Limits};
use crate::error::{count_in_range, in_range, Invalid};
use crate::integrate::Stepper;
use crate::model::{Inputs, ModelError, Outputs};
use serde::{Deserialize, Serialize};

/// SQP to its tolerance (or its iteration cap), or one QP per control step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MpcMode {
    Sqp,
    Rti,
}

/// MPC settings; defaults from the paper (§IV) where it gives them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MpcSettings {
    pub n_fine: usize,
    pub n_coarse: usize,
    pub dt_fine_s: f64,
    pub dt_coarse_s: f64,
    /// Weight on (Δĩ)² (scaled current increments).
    pub beta: f64,
    /// Weight on (Δr̃)² (scaled R_out increments).
    pub gamma: f64,
    pub mode: MpcMode,
    pub sqp_max_iterations: usize,
    /// Stop when the largest scaled input step is below this.
    pub sqp_tolerance: f64,
    /// Slack penalties per unit of scaled violation (10 mV for U and φ⁻, 1 K for T_c).
    pub slack_linear_weight: f64,
    pub slack_quadratic_weight: f64,
    /// Shift the predicted voltage by the measured-minus-estimated voltage (offset-free).
    pub voltage_bias_correction: bool,
    /// TR-BDF2 substeps per coarse interval.
    pub coarse_substeps: usize,
    pub limits: Limits,
    /// Tightening of the output limits (none by default: the paper's MPC).
    #[serde(default)]
    pub backoff: Backoff,
}

impl Default for MpcSettings {
    fn default() -> Self {
        Self {
            n_fine: 4,
            n_coarse: 4,
            dt_fine_s: 1.0,
            dt_coarse_s: 15.0,
            beta: 10.0,
            // the paper's γ is 1e-3; on scaled inputs that leaves R_out almost free wherever
            // T_c is near but not on its limit, and the capped SQP made it chatter between
            // 4.2 and 9 K/W (fig5_20C 490–525 s, fig5_0C, fig7). 1e-2 cuts R_out's total
            // variation from 59 to 21 K/W at 20 °C and 41 to 23 at 0 °C for +1 and +2 s of
            // charge time (35 °C unchanged); 0.1 costs +8 s at 0 °C
            // (`examples/r_out_smoothing.rs`)
            gamma: 1e-2,
            mode: MpcMode::Sqp,
            // a real-time cap (summary column `sqp_capped_steps` counts the steps that reach
            // it): 4 iterations give the same charge times and limit extremes as 12 at 20, 0
            // and 35 °C (560/527/841 s vs 561/527/841 s) with the slowest step 9.3/5.3/4.4 ms
            // instead of 17/14/(64) ms (`examples/sqp_cap.rs`, one run at a time)
            sqp_max_iterations: 4,
            sqp_tolerance: 1e-5,
            slack_linear_weight: 100.0,
            slack_quadratic_weight: 1e4,
            voltage_bias_correction: true,
            coarse_substeps: 1,
            limits: Limits::default(),
            backoff: Backoff::default(),
        }
    }
}

impl MpcSettings {
    pub fn validate(&self) -> Result<(), Invalid> {
        self.limits.validate()?;
        self.backoff.validate()?;
        let chk = |f: &str, v: f64, lo: f64, hi: f64| in_range(&format!("mpc.{f}"), v, lo, hi);
        let count = |f: &str, n: usize, lo: i64, hi: i64| {
            count_in_range(
                &format!("mpc.{f}"),
                i64::try_from(n).unwrap_or(i64::MAX),
                lo,
                hi,
            )
        };
        count("n_fine", self.n_fine, 1, 50)?;
        count("n_coarse", self.n_coarse, 0, 50)?;
        chk("dt_fine_s", self.dt_fine_s, 0.01, 60.0)?;
        chk("dt_coarse_s", self.dt_coarse_s, self.dt_fine_s, 600.0)?;
        chk("beta", self.beta, 0.0, 1e6)?;
        chk("gamma", self.gamma, 0.0, 1e6)?;
        count("sqp_max_iterations", self.sqp_max_iterations, 1, 1000)?;
        chk("sqp_tolerance", self.sqp_tolerance, 1e-12, 1.0)?;
        chk("slack_linear_weight", self.slack_linear_weight, 0.0, 1e9)?;
        chk(
            "slack_quadratic_weight",
            self.slack_quadratic_weight,
            1e-9,
            1e12,
        )?;
        count("coarse_substeps", self.coarse_substeps, 1, 100)?;
        Ok(())
    }

    fn horizon(&self) -> usize {
        self.n_fine + self.n_coarse
    }

    fn dt(&self, n: usize) -> f64 {
        if n < self.n_fine {
            self.dt_fine_s
        } else {
            self.dt_coarse_s
        }
    }
}

/// Predicted outputs at the end of each interval, with the gradients of the bounded outputs
/// w.r.t. the scaled inputs (`grad[output as usize][interval]`).
struct Prediction {
    y: Vec<Outputs>,
    grad: [Vec<Vec<f64>>; 3],
}

/// An output the MPC bounds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Bounded {
    CoreTemperature = 0,
    Voltage = 1,
    AnodePotential = 2,
}

/// Over which intervals of the horizon a bound holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Span {
    /// The fine intervals (U and φ⁻: their peaks follow the current within seconds).
    Fine,
    /// Every interval (T_c: slow, and what the coarse intervals look ahead for).
    All,
}

/// One row of the constraint table the MPC keeps each step: `output` ≤ `bound` (`upper`) or
/// ≥ `bound`, on `span`, its slack counted in units of `unit`. The violation, the QP's rows
/// and the merit function all read this table.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Constraint {
    pub output: Bounded,
    pub upper: bool,
    /// The bound this step, SI: the limit tightened by its margin and back-off (the voltage's
    /// also shifted by the measured-minus-estimated bias).
    pub bound: f64,
    /// Scaled unit of its slack: 10 mV for U and φ⁻, 1 K for T_c.
    pub unit: f64,
    pub span: Span,
}

impl Constraint {
    fn sign(&self) -> f64 {
        if self.upper {
            1.0
        } else {
            -1.0
        }
    }

    fn applies(&self, interval: usize, n_fine: usize) -> bool {
        self.span == Span::All || interval < n_fine
    }

    /// Scaled violation at value v: max(0, ±(v − bound))/unit.
    fn violation(&self, v: f64) -> f64 {
        (self.sign() * (v - self.bound) / self.unit).max(0.0)
    }
}

/// Tightened output limits: robustness to the estimate's error and to a cell that differs from
/// the model. Each limit moves inwards by its margin plus its multiple of the estimate's 1σ of
/// that output (0 for the open-loop estimator, which has no covariance).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Backoff {
    /// Multiples of the estimate's standard deviation (2: ≈ 97.7 % one-sided for a Gaussian).
    pub sigmas: f64,
    /// Fixed margins: V below U_lim, V above φ⁻_lim, K below T_c,lim.
    pub voltage_margin_v: f64,
    pub anode_potential_margin_v: f64,
    pub core_temperature_margin_k: f64,
    /// Fraction of the estimated core-to-surface difference T_c − T_s also taken off T_c,lim:
    /// the core is not measured, and its estimate's error scales with that difference times
    /// the relative error of R_in and of the heat (0.2 for a ±20 % R_in).
    pub core_temperature_relative: f64,
    /// Per-limit multiples of σ in place of `sigmas` (None: `sigmas`). The limits' errors
    /// differ in kind — the core temperature's from a core no sensor reads and the model's
    /// heat, φ⁻'s from kinetics the voltage cannot place on an electrode — and so does the
    /// multiple each needs for the same share of plants within it.
    pub voltage_sigmas: Option<f64>,
    pub anode_potential_sigmas: Option<f64>,
    pub core_temperature_sigmas: Option<f64>,
}

impl Backoff {
    /// The multiple of σ taken off the limit on `output`.
    pub fn sigmas_of(&self, output: Bounded) -> f64 {
        match output {
            Bounded::Voltage => self.voltage_sigmas,
            Bounded::AnodePotential => self.anode_potential_sigmas,
            Bounded::CoreTemperature => self.core_temperature_sigmas,
        }
        .unwrap_or(self.sigmas)
    }

    pub fn validate(&self) -> Result<(), Invalid> {
        in_range("mpc.backoff.sigmas", self.sigmas, 0.0, 10.0)?;
        for (name, v) in [
            ("voltage_sigmas", self.voltage_sigmas),
            ("anode_potential_sigmas", self.anode_potential_sigmas),
            ("core_temperature_sigmas", self.core_temperature_sigmas),
        ] {
            if let Some(v) = v {
                in_range(&format!("mpc.backoff.{name}"), v, 0.0, 10.0)?;
            }
        }
        in_range(
            "mpc.backoff.voltage_margin_v",
            self.voltage_margin_v,
            0.0,
            0.5,
        )?;
        in_range(
            "mpc.backoff.anode_potential_margin_v",
            self.anode_potential_margin_v,
            0.0,
            0.5,
        )?;
        in_range(
            "mpc.backoff.core_temperature_margin_k",
            self.core_temperature_margin_k,
            0.0,
            50.0,
        )?;
        in_range(
            "mpc.backoff.core_temperature_relative",
            self.core_temperature_relative,
            0.0,
            1.0,
        )?;
        Ok(())
    }
}

/// The MPC controller.
#[derive(Clone, Debug)]
pub struct Mpc {
    pub settings: MpcSettings,
    /// The prediction model (the controller's own parameters and grid).
    model: Stepper,
    /// The estimated state the horizon starts from.
    x0: Vec<f64>,
    /// Scaled plan [ĩ_0..ĩ_{N−1}, r̃_0..r̃_{N−1}].
    z: Vec<f64>,
    warm: bool,
    /// SQP iterations of the last call.
    pub last_iterations: usize,
    /// Use the shifted previous solution as the initial guess (disable to measure its effect).
    pub warm_start: bool,
    /// The constraint table of the current step.
    table: Vec<Constraint>,
    /// Measured minus estimated voltage at the last fresh sample, V.
    bias_v: f64,
}

impl Mpc {
    /// The MPC predicting with `model` (its state comes from the estimate each step).
    pub fn new(settings: MpcSettings, mut model: Stepper) -> Result<Self, Invalid> {
        settings.validate()?;
        model.map.max_substep_s = settings
            .dt_fine_s
            .max(settings.dt_coarse_s / settings.coarse_substeps as f64);
        let n = settings.horizon();
        Ok(Self {
            settings,
            model,
            x0: Vec::new(),
            z: vec![0.0; 2 * n],
            warm: false,
            last_iterations: 0,
            warm_start: true,
            table: Vec::new(),
            bias_v: 0.0,
        })
    }

    fn scale(&self) -> (f64, f64) {
        (
            self.settings.limits.max_current_a,
            self.settings.limits.max_r_out_k_per_w,
        )
    }

    /// Simulates the horizon from the current estimate; with `grad`, also the tangents.
    fn predict(&mut self, z: &[f64], ambient_k: f64, grad: bool) -> Result<Prediction, ModelError> {
        let nh = self.settings.horizon();
        let (imax, rmax) = self.scale();
        let model = &self.model.model;
        let nx = model.n_states();
        let ic = model.core_index();
        let cols = 2 * nh;
        let mut x = self.x0.clone();
        let mut s = vec![0.0; if grad { nx * cols } else { 0 }];
        let mut p = Prediction {
            y: Vec::with_capacity(nh),
            grad: [vec![], vec![], vec![]],
        };
        for n in 0..nh {
            let u = Inputs {
                current_a: z[n] * imax,
                r_out_k_per_w: z[nh + n] * rmax,
                ambient_k,
            };
            let dt = self.settings.dt(n);
            let map = &mut self.model.map;
            if grad {
                map.step_tangents(model, &mut x, &u, dt, &mut s, cols, Some([n, nh + n]))?;
            } else {
                map.step(model, &mut x, &u, dt)?;
            }
            let pt = model.point(&x, &u);
            model.check(&pt)?;
            p.y.push(model.outputs(&x, &pt));
            if grad {
                let g = model.output_gradients(&x, &pt);
                let row = |w: &[f64], direct: f64| {
                    let mut r = vec![0.0; cols];
                    for (i, wi) in w.iter().enumerate() {
                        if *wi != 0.0 {
                            for c in 0..cols {
                                r[c] += wi * s[i * cols + c];
                            }
                        }
                    }
                    r[n] += direct;
                    // to scaled inputs
                    for c in 0..nh {
                        r[c] *= imax;
                        r[nh + c] *= rmax;
                    }
                    r
                };
                p.grad[Bounded::Voltage as usize].push(row(&g.voltage, g.voltage_d_current));
                // the x-averaged gradient borrowed from g; the separator's computed only here
                let (gp, gp_i) = self
                    .settings
                    .limits
                    .anode_potential_gradient(model, &x, &pt, &g);
                p.grad[Bounded::AnodePotential as usize].push(row(&gp, gp_i));
                let mut t = vec![0.0; cols];
                for c in 0..nh {
                    t[c] = s[ic * cols + c] * imax;
                    t[nh + c] = s[ic * cols + nh + c] * rmax;
                }
                p.grad[Bounded::CoreTemperature as usize].push(t);
            }
        }
        Ok(p)
    }

    /// Cost of a plan (without slacks).
    fn cost(&self, z: &[f64], prev: (f64, f64)) -> f64 {
        let nh = self.settings.horizon();
        let (b, g) = (self.settings.beta, self.settings.gamma);
        let mut j = 0.0;
        for n in 0..nh {
            let (pi, pr) = if n == 0 {
                prev
            } else {
                (z[n - 1], z[nh + n - 1])
            };
            j += -2.0 / nh as f64 * z[n] + b * (z[n] - pi).powi(2) + g * (z[nh + n] - pr).powi(2);
        }
        j
    }

    /// The value of a bounded output in `y`.
    fn value(&self, output: Bounded, y: &Outputs) -> f64 {
        match output {
            Bounded::CoreTemperature => y.core_temperature_k,
            Bounded::Voltage => y.voltage_v,
            Bounded::AnodePotential => self.settings.limits.anode_potential(y),
        }
    }

    /// The constraint table of this step: the limits, tightened by the back-off (margins,
    /// `sigmas` × the estimate's 1σ, the relative core-temperature term), the voltage's shifted
    /// by the bias.
    pub fn constraint_table(&self, e: &Estimate, bias: f64) -> Vec<Constraint> {
        let std = &e.std;
        let gap = (e.outputs.core_temperature_k - e.outputs.surface_temperature_k).max(0.0);
        let l = &self.settings.limits;
        let b = &self.settings.backoff;
        let phi_std = match l.anode_potential_at {
            super::AnodePotentialAt::XAverage => std.anode_potential_v,
            super::AnodePotentialAt::Separator => std.anode_potential_separator_v,
        };
        // in the order the rows enter the QP for each interval
        vec![
            Constraint {
                output: Bounded::CoreTemperature,
                upper: true,
                bound: l.max_core_temperature_k
                    - b.core_temperature_margin_k
                    - b.sigmas_of(Bounded::CoreTemperature) * std.core_temperature_k
                    - b.core_temperature_relative * gap,
                unit: 1.0,
                span: Span::All,
            },
            Constraint {
                output: Bounded::Voltage,
                upper: true,
                bound: l.max_voltage_v
                    - bias
                    - b.voltage_margin_v
                    - b.sigmas_of(Bounded::Voltage) * std.voltage_v,
                unit: 0.01,
                span: Span::Fine,
            },
            Constraint {
                output: Bounded::AnodePotential,
                upper: false,
                bound: l.min_anode_potential_v
                    + b.anode_potential_margin_v
                    + b.sigmas_of(Bounded::AnodePotential) * phi_std,
                unit: 0.01,
                span: Span::Fine,
            },
        ]
    }

    /// Scaled constraint violations of a prediction: Σ max(0, ·) and the largest.
    fn violation(&self, p: &Prediction) -> (f64, f64) {
        let mut sum = 0.0;
        let mut max: f64 = 0.0;
        for (n, y) in p.y.iter().enumerate() {
            for c in &self.table {
                if c.applies(n, self.settings.n_fine) {
                    let a = c.violation(self.value(c.output, y));
                    sum += a;
                    max = max.max(a);
                }
            }
        }
        (sum, max)
    }

    /// Slack variables of the table over the horizon.
    fn slack_count(&self) -> usize {
        let st = &self.settings;
        (0..st.horizon())
            .map(|n| {
                self.table
                    .iter()
                    .filter(|c| c.applies(n, st.n_fine))
                    .count()
            })
            .sum()
    }

    /// The QP around plan z with prediction p; returns (new plan, slacks).
    fn qp(
        &self,
        z: &[f64],
        p: &Prediction,
        prev: (f64, f64),
    ) -> Result<(Vec<f64>, Vec<f64>), String> {
        let st = &self.settings;
        let l = &st.limits;
        let nh = st.horizon();
        let nz = 2 * nh;
        let ns = self.slack_count();
        let nv = nz + ns;
        let mut q = DenseQp::new(nv);
        // reward and smoothing (scaled inputs)
        let add_sq = |q: &mut DenseQp, w: f64, a: usize, b: Option<usize>, c: f64| {
            // w (z_a − z_b − c)²
            q.h[a * nv + a] += 2.0 * w;
            q.g[a] += -2.0 * w * c;
            if let Some(b) = b {
                q.h[b * nv + b] += 2.0 * w;
                q.h[a * nv + b] -= 2.0 * w;
                q.h[b * nv + a] -= 2.0 * w;
                q.g[b] += 2.0 * w * c;
            }
        };
        for n in 0..nh {
            q.g[n] += -2.0 / nh as f64;
            if n == 0 {
                add_sq(&mut q, st.beta, 0, None, prev.0);
                add_sq(&mut q, st.gamma, nh, None, prev.1);
            } else {
                add_sq(&mut q, st.beta, n, Some(n - 1), 0.0);
                add_sq(&mut q, st.gamma, nh + n, Some(nh + n - 1), 0.0);
            }
        }
        for k in 0..nv {
            // regularisation keeps H positive definite
            q.h[k * nv + k] += if k < nz {
                2e-6
            } else {
                2.0 * st.slack_quadratic_weight
            };
            if k >= nz {
                q.g[k] += st.slack_linear_weight;
            }
        }
        // linearised output constraints: y⁰ + ∇y (z − z⁰) ≤ limit + unit·s
        let mut slack = nz;
        let mut row = vec![0.0; nv];
        let dotz = |g: &[f64]| g.iter().zip(z).map(|(a, b)| a * b).sum::<f64>();
        for n in 0..nh {
            let y = &p.y[n];
            for c in self.table.iter().filter(|c| c.applies(n, st.n_fine)) {
                // sign·(y⁰ + ∇y(z − z⁰)) ≤ sign·bound + unit s
                //   ⇔ sign ∇y z − unit s ≤ sign (bound − y⁰) + sign ∇y z⁰
                let (sign, grad) = (c.sign(), &p.grad[c.output as usize][n]);
                row.iter_mut().for_each(|r| *r = 0.0);
                for k in 0..nz {
                    row[k] = sign * grad[k] / c.unit;
                }
                row[slack] = -1.0;
                let lhs0 = sign * (c.bound - self.value(c.output, y));
                q.push_row(&row, (lhs0 + sign * dotz(grad)) / c.unit);
                slack += 1;
            }
        }
        let (imax, rmax) = self.scale();
        for n in 0..nh {
            q.push_bounds(n, l.min_current_a / imax, l.max_current_a / imax);
            q.push_bounds(
                nh + n,
                l.min_r_out_k_per_w / rmax,
                l.max_r_out_k_per_w / rmax,
            );
        }
        for k in nz..nv {
            let mut r = vec![0.0; nv];
            r[k] = -1.0;
            q.push_row(&r, 0.0);
        }
        let sol = q.solve()?;
        if !sol.solved {
            return Err(format!("QP not solved: {}", sol.status));
        }
        let mut zn = sol.x[..nz].to_vec();
        // clamp round-off outside the bounds
        for n in 0..nh {
            zn[n] = zn[n].clamp(l.min_current_a / imax, l.max_current_a / imax);
            zn[nh + n] = zn[nh + n].clamp(l.min_r_out_k_per_w / rmax, l.max_r_out_k_per_w / rmax);
        }
        Ok((zn, sol.x[nz..].to_vec()))
    }

    /// Runs the optimiser from the current estimate; returns the plan and diagnostics.
    fn optimise(&mut self, prev: (f64, f64), ambient_k: f64) -> Result<ControlInfo, String> {
        let st = self.settings;
        let nh = st.horizon();
        let (imax, rmax) = self.scale();
        let l = st.limits;
        let mut z = if self.warm && self.warm_start {
            // shift the fine part by one interval (its last value repeated); the coarse
            // intervals move by 1/15 of their length and are kept
            let mut w = self.z.clone();
            for part in [0, nh] {
                for n in 0..st.n_fine.saturating_sub(1) {
                    w[part + n] = self.z[part + n + 1];
                }
            }
            w
        } else {
            let mut w = vec![prev.0; 2 * nh];
            w[nh..].iter_mut().for_each(|v| *v = prev.1);
            w
        };
        for n in 0..nh {
            z[n] = z[n].clamp(l.min_current_a / imax, l.max_current_a / imax);
            z[nh + n] = z[nh + n].clamp(l.min_r_out_k_per_w / rmax, l.max_r_out_k_per_w / rmax);
        }
        let mut info = ControlInfo::default();
        let mu = st.slack_linear_weight * 2.0;
        let mut slacks = vec![];
        // the linearisation at z; a line-search trial at the full step is computed with its
        // tangents so that, when accepted, it is the next iteration's linearisation
        let mut lin = self
            .predict(&z, ambient_k, true)
            .map_err(|e| e.to_string())?;
        for it in 0..st.sqp_max_iterations {
            self.last_iterations = it + 1;
            let (zq, s) = self.qp(&z, &lin, prev)?;
            info.qp_solves += 1;
            slacks = s;
            if st.mode == MpcMode::Rti {
                z = zq;
                break;
            }
            // merit line search on the nonlinear prediction
            let merit0 = self.cost(&z, prev) + mu * self.violation(&lin).0;
            let mut alpha = 1.0;
            let mut accepted = None;
            for k in 0..6 {
                let zt: Vec<f64> = z
                    .iter()
                    .zip(&zq)
                    .map(|(a, b)| a + alpha * (b - a))
                    .collect();
                if let Ok(pt) = self.predict(&zt, ambient_k, k == 0) {
                    let m = self.cost(&zt, prev) + mu * self.violation(&pt).0;
                    if m <= merit0 + 1e-12 {
                        accepted = Some((zt, pt, k == 0));
                        break;
                    }
                }
                alpha *= 0.5;
            }
            let Some((zt, pt, has_tangents)) = accepted else {
                // no step improved the merit: at the first iteration the plan applied is the
                // shifted warm start, which no QP has checked
                info.unchecked_warm_start = it == 0;
                break;
            };
            let step = zt
                .iter()
                .zip(&z)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            z = zt;
            if step < st.sqp_tolerance {
                break;
            }
            lin = if has_tangents {
                pt
            } else {
                self.predict(&z, ambient_k, true)
                    .map_err(|e| e.to_string())?
            };
        }
        info.max_slack = slacks.iter().cloned().fold(0.0, f64::max);
        info.softened = info.max_slack > 1e-4;
        self.z = z;
        self.warm = true;
        Ok(info)
    }
}

impl Controller for Mpc {
    fn name(&self) -> &str {
        match self.settings.mode {
            MpcMode::Sqp => "MPC",
            MpcMode::Rti => "MPC-RTI",
        }
    }

    fn control(&mut self, e: &Estimate, _dt_s: f64) -> Result<(Action, ControlInfo), ModelError> {
        if e.x.len() != self.model.model.n_states() {
            return Err(ModelError::Solver(format!(
                "MPC: the estimate has {} states, the prediction model {} (estimator and controller must share a model)",
                e.x.len(),
                self.model.model.n_states()
            )));
        }
        self.x0.clone_from(&e.x);
        for &(f, v) in &e.identified {
            // adaptive: predict with what the estimator identified
            self.model.model.set_factor(f, v);
        }
        let m = &e.measurement;
        let (imax, rmax) = self.scale();
        let prev = (
            m.last_action.current_a / imax,
            m.last_action.r_out_k_per_w / rmax,
        );
        // offset-free voltage: the measured minus the estimated voltage shifts the prediction
        // (updated on a fresh voltage sample; a held one is compared with an older state)
        if !self.settings.voltage_bias_correction {
            self.bias_v = 0.0;
        } else if m.sampled_at_s >= m.time_s - 1e-9 {
            self.bias_v = m.voltage_v - e.outputs.voltage_v;
        }
        let bias = self.bias_v;
        self.table = self.constraint_table(e, bias);
        match self.optimise(prev, m.ambient_k) {
            Ok(info) => {
                let nh = self.settings.horizon();
                Ok((
                    Action {
                        current_a: self.z[0] * imax,
                        r_out_k_per_w: self.z[nh] * rmax,
                    },
                    info,
                ))
            }
            Err(_) => {
                // never without a safe action: halve the current, cool as hard as possible
                self.warm = false;
                let l = self.settings.limits;
                let info = ControlInfo {
                    fallback: true,
                    ..ControlInfo::default()
                };
                Ok((
                    Action {
                        current_a: (0.5 * m.last_action.current_a).max(l.min_current_a),
                        r_out_k_per_w: l.min_r_out_k_per_w,
                    },
                    info,
                ))
            }
        }
    }
}
