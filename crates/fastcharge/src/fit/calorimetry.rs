//! The reversible heat read from a measured charge as a calorimeter reads it (issue 11): the
//! heat that the measured surface temperature implies through the cell's two-node network,
//! less the irreversible heat that the measured voltage implies, per unit of I T. That is the
//! OCV's entropic coefficient ∂U/∂T by SOC, independent of the one the model carries. It is a
//! check on a fitted coefficient and a guide to its shape.
//!
//! The network C_c Ṫ_c = P − (T_c − T_s)/R_in, C_s Ṫ_s = (T_c − T_s)/R_in − (T_s − T_amb)/R_out
//! ([`crate::model::ThermalMode::TwoNode`]) solved for what the surface does not show:
//!   T_c = T_s + R_in (C_s Ṫ_s + (T_s − T_amb)/R_out),   P = C_c Ṫ_c + (T_c − T_s)/R_in;
//! and P = I (U − U_OCV) + I T_c ∂U/∂T (Bernardi 1985, the model's heat), so
//!   ∂U/∂T = (P − I (U_m − U_OCV)) / (I T_c),
//! U_OCV the model's at its SOC along the measured current. T_s is smoothed over ±[`SMOOTH_S`]
//! and differentiated over ±[`SLOPE_S`], twice (T_c's slope from T_s's): the reading is for
//! slow charges (1C), where the reversible heat is largest beside the overpotential's and the
//! network's lag is short beside the charge. It inherits the network's error: R_in, C_c, C_s
//! and R_out are the cell's and the chamber's as given.

use super::data::MeasuredCharge;
use super::simulate::{charge_model, simulate_partial};
use crate::model::grid::GridSpec;
use crate::params::CellParameters;
use serde::Serialize;

/// Half-width of the surface temperature's moving mean, s (short beside the slope's window:
/// it only takes the sensor's steps out before the differences).
pub const SMOOTH_S: f64 = 15.0;
/// Half-width of the central differences of T_s and T_c, s: a third of a 10 % SOC bin of a
/// 1C charge (360 s). The network's own lag (R_in C_c ≈ 107 s on the VTC5A) is in the heat
/// balance itself, so the window need not cover it.
pub const SLOPE_S: f64 = 60.0;
/// SOC bins of the reading (10 % each).
pub const BINS: usize = 10;
/// Time the rows read in a bin must span to be read, s (a tenth of a 1C charge is 360 s;
/// time, not a row count, so a file sampled every 30 s is read as one sampled every second).
const MIN_BIN_S: f64 = 120.0;
/// Currents below this are not read (a rest or a pulse has no I T to divide by), A.
const MIN_CURRENT_A: f64 = 0.5;

/// One charge's reading.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EntropicReading {
    pub case: String,
    /// The chamber temperature the charge was read in (its first surface reading, shifted by
    /// the fitted chamber offset where [`slow_readings`] read it), °C.
    pub chamber_c: f64,
    /// Mean charging current, A.
    pub mean_current_a: f64,
    /// ∂U/∂T per 10 % of SOC (bin k: SOC in [k/10, (k+1)/10)), V/K; None where the rows read
    /// in the bin span less than 120 s.
    pub dudt_v_per_k: Vec<Option<f64>>,
    /// The SOC span (fractions, 0–1) of the rows read in each bin (the first and last bins
    /// are read only partly: the differences need full windows).
    pub soc_span: Vec<Option<(f64, f64)>>,
    /// Why the charge could not be read at all (its bins then all None).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failed: Option<String>,
}

impl EntropicReading {
    /// `charge`'s reading with no bin read (yet), `failed` saying why where it cannot be.
    fn unread(charge: &MeasuredCharge, mean_current_a: f64, failed: Option<String>) -> Self {
        Self {
            case: charge.name.clone(),
            chamber_c: charge.chamber_k - 273.15,
            mean_current_a,
            dudt_v_per_k: vec![None; BINS],
            soc_span: vec![None; BINS],
            failed,
        }
    }
}

/// Reads `charge` on `cell` (its network and OCV) in a chamber at `chamber_r_out` K/W. Rows the
/// model does not reach (it stopped) are not read.
pub fn entropic_reading(
    cell: &CellParameters,
    charge: &MeasuredCharge,
    chamber_r_out: f64,
    grid: GridSpec,
) -> Result<EntropicReading, crate::Error> {
    // any resistance a rig could have (the fit's chamber bounds, 1–50 K/W, are a search range)
    crate::error::in_range(
        "calorimetry.chamber_r_out_k_per_w",
        chamber_r_out,
        1e-3,
        1e3,
    )?;
    let model = charge_model(cell, charge, grid)?;
    let (sim, _stopped) = simulate_partial(model, charge, chamber_r_out, None);
    let th = &cell.thermal;
    let (r_in, cc, cs) = (
        th.r_in_k_per_w,
        th.core_heat_capacity_j_per_k,
        th.surface_heat_capacity_j_per_k,
    );
    let t = &charge.profile.time_s;
    let i = &charge.profile.current_a;
    let n = sim.soc.len().min(t.len());
    let mut reading =
        EntropicReading::unread(charge, mean_charging_current_a(charge).unwrap_or(0.0), None);
    if n < 2 {
        return Ok(reading); // the model stopped at the start: nothing to read
    }
    let t = &t[..n];
    let smooth: Vec<f64> = (0..n)
        .map(|k| {
            let (a, b) = window(t, k, SMOOTH_S);
            charge.surface_temperature_k[a..=b].iter().sum::<f64>() / (b - a + 1) as f64
        })
        .collect();
    let amb = charge.chamber_k;
    let tc: Vec<f64> = (0..n)
        .map(|k| {
            let flow_out = cs * slope(t, &smooth, k) + (smooth[k] - amb) / chamber_r_out;
            smooth[k] + r_in * flow_out
        })
        .collect();
    // per bin: Σ ∂U/∂T, rows, SOC span, time span
    let mut bins = vec![
        (
            0.0,
            0usize,
            (f64::INFINITY, f64::NEG_INFINITY),
            (f64::INFINITY, f64::NEG_INFINITY)
        );
        BINS
    ];
    // both differences need full windows: 2 w from either end
    let full = |k: usize| t[k] - t[0] >= 2.0 * SLOPE_S && t[n - 1] - t[k] >= 2.0 * SLOPE_S;
    for k in (0..n).filter(|&k| full(k) && i[k] >= MIN_CURRENT_A) {
        let heat = cc * slope(t, &tc, k) + (tc[k] - smooth[k]) / r_in;
        let irreversible = i[k] * (charge.voltage_v[k] - sim.ocv_v[k]);
        let dudt = (heat - irreversible) / (i[k] * tc[k]);
        let b = ((sim.soc[k] * BINS as f64).floor().max(0.0) as usize).min(BINS - 1);
        let bin = &mut bins[b];
        bin.0 += dudt;
        bin.1 += 1;
        bin.2 = (bin.2 .0.min(sim.soc[k]), bin.2 .1.max(sim.soc[k]));
        bin.3 = (bin.3 .0.min(t[k]), bin.3 .1.max(t[k]));
    }
    for (k, (sum, count, soc, time)) in bins.into_iter().enumerate() {
        if count > 0 && time.1 - time.0 >= MIN_BIN_S {
            reading.dudt_v_per_k[k] = Some(sum / count as f64);
            reading.soc_span[k] = Some(soc);
        }
    }
    Ok(reading)
}

/// The mean current of a charge's charging rows (≥ 0.5 A), A; None for a rest or a discharge.
fn mean_charging_current_a(charge: &MeasuredCharge) -> Option<f64> {
    let charging = charge
        .profile
        .current_a
        .iter()
        .filter(|&&x| x >= MIN_CURRENT_A);
    let (sum, n) = charging.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// The rows of `t` (increasing: checked on load) within ±`w` s of row `k`, first and last.
fn window(t: &[f64], k: usize, w: f64) -> (usize, usize) {
    let a = t.partition_point(|&x| x < t[k] - w);
    let b = t.partition_point(|&x| x <= t[k] + w) - 1;
    (a, b)
}

/// The central difference of `v` over ±[`SLOPE_S`] about row `k`, per s (0 on a lone row).
fn slope(t: &[f64], v: &[f64], k: usize) -> f64 {
    let (a, b) = window(t, k, SLOPE_S);
    if b > a {
        (v[b] - v[a]) / (t[b] - t[a])
    } else {
        0.0
    }
}

/// The cell's own entropic coefficient ∂U/∂T = ∂U⁺/∂T − ∂U⁻/∂T at `soc` (a fraction, 0–1; each electrode's at
/// its stoichiometry in the window), V/K: what a reading is compared with.
pub fn cell_coefficient(cell: &CellParameters, soc: f64) -> f64 {
    let of = |e: &crate::params::Electrode| {
        let theta = e.stoichiometry_at_soc(soc);
        e.entropic_change
            .as_ref()
            .map_or(0.0, |en| en.dudt_v_per_k.eval(theta).0)
    };
    of(&cell.positive) - of(&cell.negative)
}

/// Charges of at most this C-rate are read (the reversible heat is largest beside the
/// overpotential's at low rates): the 1C charges with a margin for a file's measured
/// capacity, not the 2C ones.
pub const SLOW_C_RATE: f64 = 1.5;

/// The readings of the slow charges of a fit (trained and held out, coldest first) on its
/// fitted cell, each in the fitted chamber: the chamber's R_out and offset at its set point
/// where the fit was calibrated by temperature ([`super::chamber_by_temperature`]), else the
/// fit's. A charge is slow by its mean charging current against its capacity (a rest or a
/// discharge is not read); one the fitted cell cannot run is listed with why.
pub fn slow_readings(
    r: &super::FitReport,
    train: &[MeasuredCharge],
    test: &[MeasuredCharge],
) -> Vec<EntropicReading> {
    let mut out = vec![];
    for c in train.iter().chain(test) {
        let capacity = c.capacity_ah.unwrap_or(r.fitted.capacity.capacity_ah);
        let Some(mean) = mean_charging_current_a(c) else {
            continue;
        };
        if !(capacity > 0.0 && mean <= SLOW_C_RATE * capacity) {
            continue;
        }
        let chamber_c = c.chamber_k - 273.15;
        let (r_out, offset) = r
            .chamber_by_temperature
            .as_deref()
            .unwrap_or_default()
            .iter()
            .find(|g| {
                (g.chamber_range_c.0 - 1e-6..=g.chamber_range_c.1 + 1e-6).contains(&chamber_c)
            })
            .map_or((r.chamber_r_out_k_per_w, r.chamber_offset_k), |g| {
                (g.r_out_k_per_w, g.offset_k)
            });
        let shifted = c.chamber_shifted(offset);
        out.push(
            entropic_reading(&r.fitted, &shifted, r_out, r.spec.grid)
                .unwrap_or_else(|e| EntropicReading::unread(&shifted, mean, Some(e.to_string()))),
        );
    }
    out.sort_by(|a, b| a.chamber_c.total_cmp(&b.chamber_c));
    out
}

/// [`slow_readings`] where the fit `r` fitted an entropic coefficient with the surface modelled
/// in some run (modelled or split: the readings are its check), None otherwise: what the CLI and Python attach to the report.
pub fn readings_of_fit(
    r: &super::FitReport,
    train: &[MeasuredCharge],
    test: &[MeasuredCharge],
) -> Option<Vec<EntropicReading>> {
    let entropic = r.spec.parameters.iter().any(|b| b.parameter.is_entropic());
    (entropic && r.spec.surface.models_the_surface()).then(|| slow_readings(r, train, test))
}
