//! MIMO parallel PID (paper §III-B, eq. 8, Table I): three current loops on
//! e_U = U_lim − U, e_φ = φ⁻ − φ⁻_lim and e_T = T_c,lim − T_c, the applied current
//! i = clamp(min(i_U, i_φ, i_T), I_min, I_max), and a fourth loop setting R_out from the core
//! temperature.
//!
//! Interpretation of Table I (the paper gives no units), chosen because it makes the loops
//! behave with the printed gains:
//! - positional form u = K_P e + K_I ∫e dt + K_D de/dt, dt = 1 s;
//! - errors in mV for the voltage and anode-potential loops, in K for the temperature loops;
//!   outputs in A (current loops) and K/W (R_out loop);
//! - anti-windup by integrator tracking: after the min-selection every current loop with
//!   integral action has its integrator reset so that its output equals the applied current
//!   whenever it is not the one setting it (or the current is clamped), so no loop winds up and
//!   a take-over is bumpless (P/PD loops hold no state and are left alone); tracking never
//!   makes an integral negative ([`Loop::track`]), so a loop whose P term alone exceeds the
//!   applied current cannot command below zero when that P term falls;
//! - the R_out loop is r = R_max + K_P e_R + K_D de_R/dt with e_R = T_target − T_c: natural
//!   convection below the target, forced convection from ~1 K above it. The target is
//!   T_c,lim − 3 K = 42 °C: a warm cell has faster kinetics (more anode-potential margin), and
//!   3 K is what the core overshoots by after cooling starts (core–surface lag C_c R_in ≈ 107 s).

use super::{Action, ControlInfo, Controller, Estimate, Limits};
use crate::error::{in_range, num, Invalid};
use crate::model::ModelError;
use serde::{Deserialize, Serialize};

/// Gains of one loop (units in the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
}

/// Settings of the parallel PID; the defaults are the paper's Table I with the voltage loop
/// retuned (see [`PidSettings::paper_table1`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PidSettings {
    /// PID_U,I: A per mV of e_U.
    pub voltage: Gains,
    /// PID_φ,I: A per mV of e_φ.
    pub anode_potential: Gains,
    /// PID_T,I: A per K of e_T.
    pub temperature: Gains,
    /// PID_T,R: K/W per K of e_R.
    pub r_out: Gains,
    /// Core-temperature target of the R_out loop in K.
    pub core_temperature_target_k: f64,
    pub limits: Limits,
}

impl PidSettings {
    /// The gains exactly as printed in the paper's Table I. With the voltage loop's
    /// K_D = 3 acting on a voltage that jumps with the current (ohmic feed-through), every
    /// current step kicks the derivative and the current chatters between 0 and 15 A: the
    /// 10 → 80 % charge at 20 °C takes 1881 s instead of ≈ 570 s (`fastcharge paper`
    /// reports it as the `PID-Table-I` run). In volts instead of millivolts the voltage loop
    /// would command 0.04 A. Hence the retuned [`Default`].
    pub fn paper_table1() -> Self {
        Self {
            voltage: Gains {
                kp: 0.05,
                ki: 0.0,
                kd: 3.0,
            },
            ..Self::default()
        }
    }
}

impl Default for PidSettings {
    /// Table I with the voltage loop retuned to PI (K_P 0.05 A/mV, K_I 0.01 A/(mV s),
    /// K_D 0): the integral removes the P-only offset below 4.2 V, and no derivative acts on
    /// the voltage's direct feed-through. The other three loops are as printed.
    fn default() -> Self {
        Self {
            voltage: Gains {
                kp: 0.05,
                ki: 0.01,
                kd: 0.0,
            },
            anode_potential: Gains {
                kp: 0.05,
                ki: 0.05,
                kd: 0.001,
            },
            temperature: Gains {
                kp: 30.0,
                ki: 0.0,
                kd: 0.0,
            },
            r_out: Gains {
                kp: 10.0,
                ki: 0.0,
                kd: 1.0,
            },
            core_temperature_target_k: 273.15 + 42.0,
            limits: Limits::default(),
        }
    }
}

impl PidSettings {
    pub fn validate(&self) -> Result<(), Invalid> {
        self.limits.validate()?;
        for (name, g) in [
            ("voltage", self.voltage),
            ("anode_potential", self.anode_potential),
            ("temperature", self.temperature),
            ("r_out", self.r_out),
        ] {
            for (k, v) in [("kp", g.kp), ("ki", g.ki), ("kd", g.kd)] {
                in_range(&format!("pid.{name}.{k}"), v, 0.0, 1e6)?;
            }
        }
        let t = self.core_temperature_target_k;
        let hi = self.limits.max_core_temperature_k;
        if !(t.is_finite() && t > 200.0 && t <= hi) {
            return Err(Invalid::number(
                "pid.core_temperature_target_k",
                t,
                format!("(200, limits.max_core_temperature_k = {}]", num(hi)),
            ));
        }
        Ok(())
    }
}

/// One PID loop in positional form.
#[derive(Clone, Copy, Debug, Default)]
pub struct Loop {
    pub integral: f64,
    prev_error: Option<f64>,
    p: f64,
    d: f64,
}

impl Loop {
    /// Output for error e over dt (integrates first, derivative on the error).
    pub fn update(&mut self, g: &Gains, e: f64, dt: f64) -> f64 {
        let de = self.prev_error.map(|p| (e - p) / dt).unwrap_or(0.0);
        self.prev_error = Some(e);
        self.integral += g.ki * e * dt;
        self.p = g.kp * e;
        self.d = g.kd * de;
        self.p + self.integral + self.d
    }

    /// Anti-windup for a loop that does not set the current: its integral is reset so that its
    /// output equals `applied` (bumpless take-over), but tracking never drives the integral
    /// below zero. A loop whose proportional (and derivative) action alone exceeds the applied
    /// current keeps a zero integral instead of a negative one: otherwise, when its P term
    /// falls (the ohmic voltage jump after a current step on a cold cell cut e_U from 839 to
    /// 380 mV in one second), the negative integral left by the clamp made it command below
    /// zero and the current chattered 15 A ↔ 0 A (fig5_0C). Only the loop's own integration
    /// of a negative error can make its integral negative.
    pub fn track(&mut self, applied: f64) {
        self.integral = (applied - self.p - self.d).max(0.0);
    }
}

/// The parallel PID controller.
#[derive(Clone, Debug)]
pub struct ParallelPid {
    pub settings: PidSettings,
    loops: [Loop; 3],
    r_loop: Loop,
    /// Which loop set the current last (0 = U, 1 = φ, 2 = T, 3 = a bound).
    pub active: usize,
    /// The three loops' outputs at the last call, A.
    pub outputs: [f64; 3],
}

impl ParallelPid {
    pub fn new(settings: PidSettings) -> Result<Self, Invalid> {
        settings.validate()?;
        Ok(Self {
            settings,
            loops: [Loop::default(); 3],
            r_loop: Loop::default(),
            active: 3,
            outputs: [0.0; 3],
        })
    }

    /// The min-selection with anti-windup, given the three errors (mV, mV, K).
    pub fn select(&mut self, errors: [f64; 3], dt: f64) -> f64 {
        let s = &self.settings;
        let gains = [s.voltage, s.anode_potential, s.temperature];
        let mut outs = [0.0; 3];
        for k in 0..3 {
            outs[k] = self.loops[k].update(&gains[k], errors[k], dt);
        }
        let (mut kmin, mut umin) = (0, outs[0]);
        for k in 1..3 {
            if outs[k] < umin {
                kmin = k;
                umin = outs[k];
            }
        }
        self.outputs = outs;
        let applied = umin.clamp(s.limits.min_current_a, s.limits.max_current_a);
        self.active = if applied == umin { kmin } else { 3 };
        // only loops with integral action carry state that can wind up
        for k in 0..3 {
            if k != self.active && gains[k].ki > 0.0 {
                self.loops[k].track(applied);
            }
        }
        applied
    }

    pub fn integrals(&self) -> [f64; 3] {
        [
            self.loops[0].integral,
            self.loops[1].integral,
            self.loops[2].integral,
        ]
    }
}

impl Controller for ParallelPid {
    fn name(&self) -> &str {
        "PID"
    }

    /// Reads the estimated outputs (the open-loop virtual sensor's are the paper's).
    fn control(&mut self, e: &Estimate, dt_s: f64) -> Result<(Action, ControlInfo), ModelError> {
        let l = self.settings.limits;
        let y = &e.outputs;
        let errors = [
            (l.max_voltage_v - y.voltage_v) * 1e3,
            (l.anode_potential(y) - l.min_anode_potential_v) * 1e3,
            l.max_core_temperature_k - y.core_temperature_k,
        ];
        let current_a = self.select(errors, dt_s);
        let er = self.settings.core_temperature_target_k - y.core_temperature_k;
        let g = self.settings.r_out;
        let r = l.max_r_out_k_per_w + self.r_loop.update(&g, er, dt_s);
        let r_out_k_per_w = r.clamp(l.min_r_out_k_per_w, l.max_r_out_k_per_w);
        Ok((
            Action {
                current_a,
                r_out_k_per_w,
            },
            ControlInfo::default(),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Toy plant: y' = (i − y)/τ per loop; checks min-selection and that the loops not
    /// selected do not wind up.
    #[test]
    fn min_selection_and_anti_windup() {
        let mut pid = ParallelPid::new(PidSettings::default()).unwrap();
        // voltage far from its limit, anode potential close, temperature far: φ loop selects
        let mut applied = 0.0;
        for _ in 0..50 {
            applied = pid.select([500.0, 2.0, 20.0], 1.0);
        }
        assert_eq!(
            pid.active, 1,
            "the anode-potential loop must set the current"
        );
        // the φ loop's integral grows with its positive error; the applied current is its output
        assert!(applied > 0.0 && applied < 15.0, "{applied}");
        let phi_out = 0.05 * 2.0 + pid.integrals()[1];
        assert!((applied - phi_out).abs() < 1e-9);
        // the not-selected loop with integral action does not wind up: its P term alone (25 A)
        // exceeds the applied current, so its integral is held at zero, not driven negative;
        // the P-only temperature loop holds no state …
        let [iu, _, it] = pid.integrals();
        assert_eq!(iu, 0.0);
        assert_eq!(it, 0.0);
        // … a smaller voltage error whose P term still exceeds the applied current leaves the
        // φ loop in charge (a negative integral would have made the U loop command < 0 A) …
        let held = pid.select([100.0, 2.0, 20.0], 1.0);
        assert_eq!(pid.active, 1, "{:?}", pid.outputs);
        assert!(held > applied, "{held} vs {applied}");
        // … and when the voltage error collapses the U loop takes over at once (bumpless:
        // no accumulated integral to unwind first)
        let applied = held;
        let next = pid.select([20.0, 2.0, 20.0], 1.0);
        assert!(
            pid.outputs[0] < pid.outputs[1] && pid.outputs[0] < pid.outputs[2],
            "{:?}",
            pid.outputs
        );
        assert!(next < applied, "{next} vs {applied}");
        // a saturated loop does not wind up either: huge errors clamp at I_max and, as soon as
        // the error turns negative, the current drops below I_max in one step
        let mut pid = ParallelPid::new(PidSettings::default()).unwrap();
        for _ in 0..500 {
            assert_eq!(pid.select([500.0, 300.0, 20.0], 1.0), 15.0);
        }
        let after = pid.select([500.0, -5.0, 20.0], 1.0);
        assert!(after < 15.0, "{after}");
    }

    #[test]
    fn toy_plant_settles_at_the_anode_limit() {
        // φ = 0.1 − 0.005 i (V; dφ/dI of the VTC5A is a few mV/A), a static plant: the φ loop
        // must settle at φ = 45 mV (11 A) without wind-up from the saturated start
        let mut pid = ParallelPid::new(PidSettings::default()).unwrap();
        let mut i = 0.0;
        for _ in 0..300 {
            let phi_mv = (0.1 - 0.005 * i) * 1e3;
            i = pid.select([500.0, phi_mv - 45.0, 20.0], 1.0);
        }
        assert!((0.1 - 0.005 * i - 0.045).abs() < 1e-5, "i = {i}");
        assert_eq!(pid.active, 1);
    }

    #[test]
    fn bad_settings_are_named() {
        let mut s = PidSettings::default();
        s.anode_potential.ki = -1.0;
        assert!(ParallelPid::new(s)
            .unwrap_err()
            .to_string()
            .contains("pid.anode_potential.ki"));
        let s = PidSettings {
            core_temperature_target_k: 400.0,
            ..Default::default()
        };
        assert!(ParallelPid::new(s)
            .unwrap_err()
            .to_string()
            .contains("core_temperature_target_k"));
        let mut s = PidSettings::default();
        s.limits.max_current_a = -1.0;
        assert!(ParallelPid::new(s)
            .unwrap_err()
            .to_string()
            .contains("limits.max_current_a"));
    }
}
