//! Cycling to capacity fade: a charging protocol repeated with the side reactions' states
//! carried from cycle to cycle, so the ageing is what SEI growth and lithium plating leave
//! behind (not the paper's ageing knobs).
//!
//! One cycle: recharge at the discharge C-rate to the low SOC (10 %), fast charge with the
//! protocol to the high SOC (80 %), rest, discharge at the C-rate to the lower cut-off, rest.
//! The SOC is the model's (the negative electrode's lithiation, what the controllers see).
//! A discharge from a SOC-defined charge does not show lost lithium (the negative electrode
//! swings over the same window), so each simulated cycle also measures the capacity on a
//! copy of the cell, as a reference performance test would: CCCV at `check_c_rate` to the
//! upper limit (until C/20), rest, discharge at `check_c_rate` to the lower limit. The check
//! does not age the cycled cell.
//!
//! Cycle skipping: with `skip` k > 1 every k-th cycle is simulated and the SEI thickness and
//! dead lithium it added are added k − 1 more times (their lithium taken from the negative
//! particle, [`crate::Model::add_ageing`]) before the next simulated cycle: the ageing rate
//! held across the skipped cycles. Its error against every-cycle runs is measured in the
//! tests and `fastcharge cycle --skip 1`.

use crate::closed_loop::{run_from, ClosedLoopSpec, Environment};
use crate::control::{Action, Limits};
use crate::error::{count_in_range, in_range, Error, Invalid};
use crate::model::grid::GridSpec;
use crate::paper::{controller, ControllerSpec};
use crate::params::SideReactionSet;
use crate::sim::{simulate_from, EndReason, Protocol, SimulationResult, SimulationSpec};
use crate::{CellParameters, CellState, Model, Stepper, ThermalMode};
use serde::Serialize;

/// A cycling study of one protocol.
#[derive(Clone, Debug)]
pub struct CycleSpec {
    pub controller: ControllerSpec,
    pub ambient_c: f64,
    /// Cycles to cover (simulated or skipped), 1..=100 000.
    pub cycles: usize,
    /// Simulate every `skip`-th cycle (1: every cycle).
    pub skip: usize,
    /// The fast charge's SOC window (fractions).
    pub soc_low: f64,
    pub soc_high: f64,
    /// Rest after the charge and after the discharge, s.
    pub rest_s: f64,
    /// Discharge (and recharge to `soc_low`) C-rate, 1C = the nominal capacity in A.
    pub discharge_c_rate: f64,
    /// C-rate of the capacity check.
    pub check_c_rate: f64,
    /// Side reactions (None: the set's own when it enables any, else SEI and plating).
    pub side_reactions: Option<SideReactionSet>,
}

impl CycleSpec {
    pub fn new(controller: ControllerSpec, ambient_c: f64, cycles: usize) -> Self {
        Self {
            controller,
            ambient_c,
            cycles,
            skip: 1,
            soc_low: 0.1,
            soc_high: 0.8,
            rest_s: 600.0,
            discharge_c_rate: 1.0,
            check_c_rate: 1.0 / 3.0,
            side_reactions: None,
        }
    }

    pub fn validate(&self) -> Result<(), Invalid> {
        use crate::model::{AMBIENT_MAX_C, AMBIENT_MIN_C};
        count_in_range("cycles", self.cycles as i64, 1, 100_000)?;
        count_in_range("skip", self.skip as i64, 1, 1000)?;
        in_range("ambient_c", self.ambient_c, AMBIENT_MIN_C, AMBIENT_MAX_C)?;
        in_range("soc_low", self.soc_low, 0.0, 0.95)?;
        in_range("soc_high", self.soc_high, self.soc_low + 0.01, 1.0)?;
        in_range("rest_s", self.rest_s, 0.0, 86400.0)?;
        in_range("discharge_c_rate", self.discharge_c_rate, 0.05, 10.0)?;
        // C/10 … 2C: slower, the check's CCCV current nears its C/20 cut-off
        in_range("check_c_rate", self.check_c_rate, 0.1, 2.0)?;
        Ok(())
    }
}

/// One simulated cycle. Losses are cumulative since the start of cycling, A h.
#[derive(Clone, Debug, Serialize)]
pub struct CycleRow {
    /// The last cycle this row covers (1-based): the simulated cycle plus the skipped ones
    /// after it, whose ageing its losses and capacity include.
    pub cycle: usize,
    /// The cycle that was simulated (its charge and discharge figures are this cycle's).
    pub simulated_cycle: usize,
    /// Capacity of the check (CCCV to the upper limit, discharge to the lower), A h.
    pub capacity_ah: f64,
    /// Charge the cycle's discharge delivered (from the high SOC to the cut-off), A h.
    pub discharge_ah: f64,
    pub capacity_loss_sei_ah: f64,
    /// Plated plus dead lithium, and of it the dead (irreversible) part.
    pub capacity_loss_plating_ah: f64,
    pub dead_lithium_ah: f64,
    /// The fast charge: time, how it ended, its extremes.
    pub charge_time_s: f64,
    pub charge_end: String,
    pub max_voltage_v: f64,
    pub min_anode_potential_v: f64,
    pub min_anode_potential_separator_v: f64,
    pub max_core_temperature_k: f64,
}

/// The cycles of one protocol.
#[derive(Clone, Debug, Serialize)]
pub struct CycleResult {
    pub protocol: String,
    pub ambient_c: f64,
    pub skip: usize,
    /// The capacity check of the fresh cell (before cycle 1), A h: the fade's reference.
    pub initial_capacity_ah: f64,
    pub rows: Vec<CycleRow>,
    /// Why cycling stopped before the last cycle (None: every cycle ran).
    pub stopped: Option<String>,
    /// The side reactions that ran and where their potential was taken.
    pub side_reactions: String,
    pub side_potential: crate::params::SidePotential,
}

/// A ready-made protocol by its short name: cccv6, cccv15, pid, mpc, mpc-rti.
pub fn protocol(name: &str) -> Result<ControllerSpec, Invalid> {
    use crate::control::mpc::{MpcMode, MpcSettings};
    use crate::control::pid::PidSettings;
    let natural = Limits::default().max_r_out_k_per_w;
    Ok(match name {
        "cccv6" => ControllerSpec::Cccv {
            current_a: 6.0,
            r_out_k_per_w: natural,
        },
        "cccv15" => ControllerSpec::Cccv {
            current_a: 15.0,
            r_out_k_per_w: natural,
        },
        "pid" => ControllerSpec::Pid(PidSettings::default()),
        "mpc" => ControllerSpec::Mpc(MpcSettings::default()),
        "mpc-rti" => ControllerSpec::Mpc(MpcSettings {
            mode: MpcMode::Rti,
            ..Default::default()
        }),
        _ => {
            return Err(Invalid::new(
                "controller",
                format!("{name:?}"),
                "cccv6, cccv15, pid, mpc, mpc-rti",
            ))
        }
    })
}

/// A constant current from `state` until a stop rule (None: the horizon `duration_s`).
#[allow(clippy::too_many_arguments)]
fn constant_current(
    plant: &mut Stepper,
    state: &mut CellState,
    current_a: f64,
    ambient_k: f64,
    until_soc: Option<f64>,
    until_voltage_v: Option<f64>,
    duration_s: f64,
    dt_s: f64,
) -> Result<SimulationResult, Error> {
    let mut spec = SimulationSpec::new(Protocol::ConstantCurrent { current_a });
    // the run starts from `state`: its SOC is what the stop rules are framed by
    spec.soc_start = s_soc(plant, state, ambient_k);
    spec.ambient_k = ambient_k;
    spec.r_out_k_per_w = Limits::default().max_r_out_k_per_w;
    spec.until_soc = until_soc;
    spec.until_voltage_v = until_voltage_v;
    spec.duration_s = Some(duration_s);
    spec.dt_s = dt_s;
    simulate_from(plant, state, &spec, &mut || false)?.checked()
}

/// The time at which a discharge ended, s: the first crossing of `v` (linear between the two
/// records around it) or, where the run ended by a particle's stoichiometry limit before
/// the voltage did (the VTC5A's negative electrode empties just above 2.5 V), the instant
/// its surface stoichiometry reached 0 (extrapolated from the last two records).
fn end_time(r: &SimulationResult, v: f64) -> f64 {
    let rec = &r.records;
    if let Some(w) = rec.windows(2).find(|w| w[1].outputs.voltage_v <= v) {
        let (v0, v1) = (w[0].outputs.voltage_v, w[1].outputs.voltage_v);
        let f = if v0 > v1 { (v0 - v) / (v0 - v1) } else { 1.0 };
        return w[0].time_s + f * (w[1].time_s - w[0].time_s);
    }
    match rec.as_slice() {
        [.., a, b] if matches!(r.end, EndReason::ModelEvent { .. }) => {
            let (t0, t1) = (
                a.outputs.theta_surface_negative,
                b.outputs.theta_surface_negative,
            );
            let rate = (t0 - t1) / (b.time_s - a.time_s);
            if rate > 0.0 {
                b.time_s + (t1 / rate).min(b.time_s - a.time_s)
            } else {
                b.time_s
            }
        }
        _ => rec.last().map_or(0.0, |x| x.time_s),
    }
}

/// Discharges at `current_a` (> 0) from `state` to the lower limit `vmin` and returns the
/// charge delivered, A h: 2 s records to 0.2 V above the limit, then 0.05 s records to the
/// end (the capacity to ≈ 0.01 mA h).
fn discharge(
    plant: &mut Stepper,
    state: &mut CellState,
    current_a: f64,
    amb: f64,
    vmin: f64,
) -> Result<f64, Error> {
    let horizon =
        (1.5 * plant.model.params.capacity.nominal_capacity_ah / current_a + 2.0) * 3600.0;
    let coarse = constant_current(
        plant,
        state,
        -current_a,
        amb,
        None,
        Some(vmin + 0.2),
        horizon,
        2.0,
    )?;
    let t0 = end_time(&coarse, vmin + 0.2);
    if !matches!(coarse.end, EndReason::VoltageLimit { .. }) {
        return Ok(current_a * t0 / 3600.0);
    }
    // the coarse run's state is at its last record (where the stop rule fired)
    let t_state = coarse.records.last().map_or(0.0, |x| x.time_s);
    let fine = constant_current(
        plant,
        state,
        -current_a,
        amb,
        None,
        Some(vmin),
        40_000.0,
        0.05,
    )?;
    Ok(current_a * (t_state.max(t0) + end_time(&fine, vmin)) / 3600.0)
}

/// Temperature of the capacity check, K (25 °C, the usual reference performance test's).
pub const CHECK_TEMPERATURE_K: f64 = 298.15;

/// The capacity check on a copy of the cell, as a reference performance test at 25 °C: rest 2 h,
/// discharge at `check_c_rate` to the lower limit, rest 1 h, CCCV at `check_c_rate` to the
/// upper limit until C/20, rest 30 min, discharge at `check_c_rate` to the lower limit: the
/// last discharge's charge, A h.
fn capacity_check(plant: &Stepper, state: &CellState, spec: &CycleSpec) -> Result<f64, Error> {
    let mut p = plant.clone();
    let mut s = state.clone();
    let p0 = &p.model.params;
    let one_c = p0.capacity.nominal_capacity_ah;
    let (vmax, vmin) = (p0.limits.max_voltage_v, p0.limits.min_voltage_v);
    // at the reference temperature of a reference performance test, whatever the cycling
    // ambient (a capacity measured at −30 °C moves with the cell's temperature history)
    let amb = CHECK_TEMPERATURE_K;
    // from a defined start: rested to the reference temperature, emptied to the lower limit
    constant_current(&mut p, &mut s, 0.0, amb, None, None, 2.0 * 3600.0, 300.0)?;
    discharge(&mut p, &mut s, spec.check_c_rate * one_c, amb, vmin)?;
    constant_current(&mut p, &mut s, 0.0, amb, None, None, 3600.0, 300.0)?;
    let mut cccv = SimulationSpec::new(Protocol::Cccv {
        current_a: spec.check_c_rate * one_c,
        voltage_v: vmax,
    });
    cccv.soc_start = s_soc(&p, &s, amb);
    cccv.ambient_k = amb;
    cccv.r_out_k_per_w = Limits::default().max_r_out_k_per_w;
    cccv.dt_s = 1.0;
    cccv.duration_s = Some((1.5 / spec.check_c_rate + 6.0) * 3600.0);
    let c = simulate_from(&mut p, &mut s, &cccv, &mut || false)?.checked()?;
    if !matches!(c.end, EndReason::CvCurrentCutoff { .. }) {
        return Err(Error::Model(crate::ModelError::Solver(format!(
            "the check's CCCV charge ended with {} (not its C/20 cut-off)",
            c.end
        ))));
    }
    constant_current(&mut p, &mut s, 0.0, amb, None, None, 1800.0, 60.0)?;
    discharge(&mut p, &mut s, spec.check_c_rate * one_c, amb, vmin)
}

fn s_soc(plant: &Stepper, state: &CellState, ambient_k: f64) -> f64 {
    plant
        .outputs(&state.x, &rest(ambient_k))
        .soc
        .clamp(0.0, 1.0)
}

/// Inputs at rest (no current, natural convection).
fn rest(ambient_k: f64) -> crate::Inputs {
    Action {
        current_a: 0.0,
        r_out_k_per_w: Limits::default().max_r_out_k_per_w,
    }
    .inputs(ambient_k)
}

/// The losses of a state since the start of life: (SEI, plated + dead, dead) in A h.
fn losses(plant: &Stepper, state: &CellState) -> (f64, f64, f64) {
    let y = plant.outputs(&state.x, &rest(293.15));
    (
        y.sei_loss_ah,
        y.plating_loss_ah,
        y.plating_loss_ah - y.plated_lithium_ah,
    )
}

/// The side states a cycle adds to: SEI thickness (m) and dead lithium (mol/m³).
fn side_states(model: &Model, x: &[f64]) -> (f64, f64) {
    let l = model.layout();
    (
        l.sei.map_or(0.0, |k| x[k]),
        l.plating.map_or(0.0, |k| x[k + 1]),
    )
}

/// Runs the cycles of one protocol; `progress(k)` after each simulated cycle (k cycles
/// covered) says whether to go on (false: stop, "interrupted"). Ends early, with the reason
/// in `stopped`, when a step of the cycle cannot go on (the cell's lithium or voltage window
/// exhausted, a charge that no longer reaches its SOC).
pub fn run_cycles(
    params: &CellParameters,
    grid: GridSpec,
    spec: &CycleSpec,
    progress: &(dyn Fn(usize) -> bool + Sync),
) -> Result<CycleResult, Error> {
    spec.validate()?;
    if grid.scheme == crate::model::grid::Scheme::Tum {
        // the published TUM finite differences do not conserve the electrolyte's salt (+18 %
        // over a 6C charge of the VTC5A): harmless for one charge, not over hundreds
        return Err(Error::Invalid(Invalid::new(
            "grid",
            "tum",
            "a finite-volume grid (converged, paper or NR,NXN,NXS,NXP): the TUM scheme does not conserve the electrolyte's salt over cycles",
        )));
    }
    let mut p = params.clone();
    p.side_reactions.enabled =
        spec.side_reactions
            .unwrap_or(if params.side_reactions.enabled.any() {
                params.side_reactions.enabled
            } else {
                SideReactionSet::ALL
            });
    let mut plant = Stepper::new(Model::new(p, grid, ThermalMode::TwoNode)?);
    let amb = spec.ambient_c + 273.15;
    let mut state = plant.initial_state(spec.soc_low, amb)?;
    let one_c = plant.model.params.capacity.nominal_capacity_ah;
    let vmin = plant.model.params.limits.min_voltage_v;
    let start = losses(&plant, &state);
    let mut out = CycleResult {
        protocol: spec.controller.label(),
        ambient_c: spec.ambient_c,
        skip: spec.skip,
        initial_capacity_ah: capacity_check(&plant, &state, spec)?,
        rows: vec![],
        stopped: None,
        side_reactions: plant.model.params.side_reactions.enabled.to_string(),
        side_potential: plant.model.params.side_reactions.potential,
    };
    let mut cycle = 1;
    while cycle <= spec.cycles {
        // this cycle stands for itself and the skipped ones after it (to the last cycle)
        let skipped = (spec.skip - 1).min(spec.cycles - cycle);
        let ran = one_cycle(&mut plant, &mut state, spec, skipped, amb, one_c, vmin).and_then(
            |(charge, discharge_ah)| {
                let capacity_ah = capacity_check(&plant, &state, spec)
                    .map_err(|e| format!("capacity check: {e}"))?;
                Ok((charge, discharge_ah, capacity_ah))
            },
        );
        let (charge, discharge_ah, capacity_ah) = match ran {
            Ok(v) => v,
            Err(e) => {
                out.stopped = Some(format!("cycle {cycle}, {e}"));
                break;
            }
        };
        let s = charge.summary();
        let (sei, plating, dead) = losses(&plant, &state);
        out.rows.push(CycleRow {
            cycle: cycle + skipped,
            simulated_cycle: cycle,
            capacity_ah,
            discharge_ah,
            capacity_loss_sei_ah: sei - start.0,
            capacity_loss_plating_ah: plating - start.1,
            dead_lithium_ah: dead - start.2,
            charge_time_s: s.charge_time_s,
            charge_end: s.end_reason_text.clone(),
            max_voltage_v: s.max_voltage_v,
            min_anode_potential_v: s.min_anode_potential_v,
            min_anode_potential_separator_v: s.min_anode_potential_separator_v,
            max_core_temperature_k: s.max_core_temperature_k,
        });
        if !progress(cycle + skipped) {
            out.stopped = Some(format!("interrupted after cycle {}", cycle + skipped));
            break;
        }
        cycle += spec.skip;
    }
    Ok(out)
}

/// The ageing of `skipped` cycles after one simulated cycle took the side states from
/// `before` to `after` ((SEI thickness m, dead lithium mol/m³)), each law's rate held in the
/// variable it is constant in over identical cycles:
/// - solvent-diffusion-limited SEI grows as L dL/dt = const: L² at its per-cycle rate (a
///   plain thickness rate overestimated the fade by 3.7 % at 100 cycles); the reaction- and
///   EC-limited laws barely depend on L: the thickness at its per-cycle rate;
/// - partially reversible plating's dead lithium forms at γ₀ L_sei,0/L_sei: its per-cycle
///   amount scaled by L/L_j; irreversible plating's (plated dead at once) held as it is.
fn skipped_ageing(
    p: &CellParameters,
    before: (f64, f64),
    after: (f64, f64),
    skipped: usize,
) -> (f64, f64) {
    use crate::params::{PlatingModel, SeiModel};
    let (l0, l1) = (before.0, after.0);
    let dead = after.1 - before.1;
    let k = skipped as f64;
    if !(l1 > 0.0 && l0 > 0.0) {
        return (0.0, k * dead);
    }
    let lj = |j: f64| match p.side_reactions.sei.model {
        SeiModel::SolventDiffusionLimited => (l1 * l1 + j * (l1 * l1 - l0 * l0)).max(0.0).sqrt(),
        _ => l1 + j * (l1 - l0),
    };
    let dead_total: f64 = match p.side_reactions.plating.model {
        PlatingModel::PartiallyReversible => (1..=skipped).map(|j| dead * l1 / lj(j as f64)).sum(),
        _ => k * dead,
    };
    (lj(k) - l1, dead_total)
}

/// One cycle from the state after the last one (with the skipped cycles' ageing added):
/// recharge to the low SOC, fast charge, rest, discharge, rest, then the ageing of the
/// `skipped` cycles after it. Returns the fast charge and the discharge's charge in A h; an
/// error names the stage that failed.
#[allow(clippy::too_many_arguments)]
fn one_cycle(
    plant: &mut Stepper,
    state: &mut CellState,
    spec: &CycleSpec,
    skipped: usize,
    amb: f64,
    one_c: f64,
    vmin: f64,
) -> Result<(SimulationResult, f64), String> {
    fn at(stage: &'static str) -> impl Fn(Error) -> String {
        move |e| format!("{stage}: {e}")
    }
    let before = side_states(&plant.model, &state.x);
    if s_soc(plant, state, amb) < spec.soc_low - 1e-6 {
        let i = spec.discharge_c_rate * one_c;
        let r = constant_current(
            plant,
            state,
            i,
            amb,
            Some(spec.soc_low),
            None,
            24.0 * 3600.0,
            5.0,
        )
        .map_err(at("recharge to the low SOC"))?;
        if !matches!(r.end, EndReason::SocTarget { .. }) {
            return Err(format!("recharge to the low SOC: ended with {}", r.end));
        }
    }
    let cl = ClosedLoopSpec {
        environment: Environment::constant(amb),
        soc_target: spec.soc_high,
        dt_s: 1.0,
        max_duration_s: 4.0 * 3600.0,
        initial_action: Action {
            current_a: 0.0,
            r_out_k_per_w: Limits::default().max_r_out_k_per_w,
        },
    };
    let charge = controller(&spec.controller, plant)
        .and_then(|mut ctl| run_from(plant, state, ctl.as_mut(), &cl, &mut |_| None))
        .and_then(|r| r.checked())
        .map_err(at("fast charge"))?;
    // a charge that no longer reaches its target ends cycling (before any extrapolation)
    if !matches!(charge.end, EndReason::SocTarget { .. }) {
        return Err(format!("fast charge: ended with {}", charge.end));
    }
    let rest = spec.rest_s.max(1.0);
    constant_current(plant, state, 0.0, amb, None, None, rest, 60.0)
        .map_err(at("rest after the charge"))?;
    let discharge_ah = discharge(plant, state, spec.discharge_c_rate * one_c, amb, vmin)
        .map_err(at("discharge"))?;
    // a discharge that stops above the window's low end (the voltage drop of a high C-rate,
    // the horizon of a very low one) would leave the next charge a different window
    let soc = s_soc(plant, state, amb);
    if soc > spec.soc_low {
        return Err(format!(
            "discharge: ended at SOC {:.3}, above the charge window's low end {} (discharge_c_rate {} cannot empty the window)",
            soc, spec.soc_low, spec.discharge_c_rate
        ));
    }
    constant_current(plant, state, 0.0, amb, None, None, rest, 60.0)
        .map_err(at("rest after the discharge"))?;
    if skipped > 0 {
        let after = side_states(&plant.model, &state.x);
        let (sei, dead) = skipped_ageing(&plant.model.params, before, after, skipped);
        plant
            .model
            .add_ageing(&mut state.x, sei, dead)
            .map_err(|e| format!("the skipped cycles' ageing: {e}"))?;
    }
    Ok((charge, discharge_ah))
}
