//! `fastcharge fit`: identify parameters from measured charges (issue 11); fitted.toml,
//! report.md, report.json and the held-out charges' surface temperature before and after.

use crate::output::{job_pool, ResultDir};
use crate::plot::{figure, Panel, Series, COLORS};
use anyhow::{anyhow, bail, Result};
use fastcharge::error::num;
use fastcharge::fit::calorimetry::{self, cell_coefficient, EntropicReading};
use fastcharge::fit::data::{split_train_test, MeasuredCharge};
use fastcharge::fit::parameters::FitParameter;
use fastcharge::fit::simulate::{charge_model, simulate};
use fastcharge::fit::{chamber_by_temperature, fit, CaseFit, FitReport, FitSpec, Surface};
use fastcharge::CellParameters;
use std::path::{Path, PathBuf};

/// The fit's settings from the command line.
pub struct FitOptions {
    pub params: String,
    pub train_every: usize,
    pub weights: Option<String>,
    pub from_s: f64,
    pub max_evaluations: usize,
    pub jobs: Option<usize>,
    /// Where each channel's surface temperature comes from (measured: the voltage alone is
    /// fitted; split: the voltage on the measured surface, the temperature modelled).
    pub surface: Surface,
    /// Calibrate the chamber's R_out per chamber temperature after the fit.
    pub chamber_by_temperature: bool,
}

/// Parses `--weights v=W,t=W` (per mV, per K).
fn weights(spec: &mut FitSpec, s: &str) -> Result<()> {
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (k, v) = part.split_once('=').ok_or_else(|| {
            anyhow!("--weights: value {part:?} (allowed: v=W,t=W with W per mV and per K)")
        })?;
        let w: f64 = v
            .trim()
            .parse()
            .map_err(|_| anyhow!("--weights: {k}: value {v:?} (allowed: a number ≥ 0)"))?;
        match k.trim() {
            "v" | "voltage" => spec.voltage_weight_per_mv = w,
            "t" | "temperature" => spec.temperature_weight_per_k = w,
            o => bail!("--weights: {o:?} (allowed: v (per mV), t (per K))"),
        }
    }
    Ok(())
}

/// Runs the fit and writes its result directory.
pub fn run(
    cell: &CellParameters,
    grid: fastcharge::GridSpec,
    data: &[PathBuf],
    o: &FitOptions,
    out: &Path,
) -> Result<()> {
    let params = FitParameter::parse_list(&o.params)
        .map_err(|e| anyhow!("--{}", e.to_string().trim_start_matches("fit.")))?;
    if params.iter().any(|p| p.is_entropic()) {
        // before the data load: the cell alone decides it; named as asked
        let asked: Vec<&str> = params
            .iter()
            .filter(|p| p.is_entropic())
            .map(|p| p.name())
            .collect();
        fastcharge::fit::parameters::check_no_entropic(cell).map_err(|e| {
            anyhow!(
                "--params: value {} (allowed: {})",
                asked.join(","),
                e.allowed
            )
        })?;
    }
    fastcharge::fit::parameters::check_hysteresis(cell, &params)
        .map_err(|e| anyhow!("--params: value {} (allowed: {})", e.value, e.allowed))?;
    let mut spec = FitSpec::new(cell, &params);
    spec.grid = grid;
    spec.from_s = o.from_s;
    spec.max_evaluations = o.max_evaluations;
    spec.surface = o.surface;
    if o.surface == Surface::Measured {
        spec.voltage_weight_per_mv = 1.0;
        spec.temperature_weight_per_k = 0.0;
    }
    if let Some(w) = &o.weights {
        weights(&mut spec, w)?;
    }
    spec.validate().map_err(|e| {
        let t = e.to_string();
        let t = t.trim_start_matches("fit.");
        match t.split_once(':') {
            Some(("voltage_weight_per_mv", r)) => anyhow!("--weights v:{r}"),
            Some(("temperature_weight_per_k", r)) => anyhow!("--weights t:{r}"),
            Some((f, r)) => anyhow!("--{}:{r}", f.replace('_', "-")),
            None => anyhow!("--{t}"),
        }
    })?;
    fastcharge::error::count_in_range(
        "train-every",
        i64::try_from(o.train_every).unwrap_or(i64::MAX),
        1,
        10_000,
    )
    .map_err(|e| anyhow!("--{e}"))?;
    if o.chamber_by_temperature && !spec.chamber_enters() {
        let given = if !spec.surface.models_the_surface() {
            "--surface measured"
        } else {
            "a temperature weight of 0 (--weights t=0)"
        };
        bail!("--chamber-by-temperature: needs a modelled or split surface temperature with a positive temperature weight (the chamber enters only there); given {given}");
    }
    let all = MeasuredCharge::load_all(data)?;
    let (train, test) = split_train_test(all, o.train_every);
    let pool = job_pool(o.jobs)?;
    let dir = ResultDir::create(out)?;
    say!(
        "fitting {} on {} ({} held out) …",
        o.params,
        charges(train.len()),
        test.len()
    );
    let mut rep = pool.install(|| fit(cell, &train, &test, &spec))?;
    if o.chamber_by_temperature {
        say!("calibrating the chamber by its temperature …");
        rep.chamber_by_temperature =
            Some(pool.install(|| chamber_by_temperature(&rep, &train, &test))?);
    }
    rep.entropic_readings = calorimetry::readings_of_fit(&rep, &train, &test);
    let toml = format!(
        "# fitted by `fastcharge fit --params {}` on {} measured charges ({}): see report.md\n{}",
        o.params,
        train.len(),
        rep.termination,
        rep.fitted.to_toml_string()?
    );
    dir.write("fitted.toml", toml.as_bytes())?;
    dir.write(
        "report.json",
        serde_json::to_string_pretty(&rep)?.as_bytes(),
    )?;
    let mut md = report_md(&rep, &train, &test);
    readings_md(&mut md, &rep.fitted, rep.entropic_readings.as_deref());
    let readings: Vec<EntropicReading> = rep
        .entropic_readings
        .iter()
        .flatten()
        .filter(|r| r.dudt_v_per_k.iter().any(Option::is_some))
        .cloned()
        .collect();
    dir.write("report.md", md.as_bytes())?;
    plot_cases(&dir, cell, &rep, (&train, &test), &spec)?;
    if !readings.is_empty() {
        plot_readings(&dir, &rep.fitted, &readings)?;
    }
    dir.commit()?;
    say!("{}", md.trim_end());
    say!(
        "\nwrote {}/fitted.toml, report.md, report.json, fig_fit_surface_temperature{}.png/svg",
        out.display(),
        if readings.is_empty() {
            ""
        } else {
            ", fig_fit_entropic"
        }
    );
    Ok(())
}

/// Mean over the charges the model ran to their end (a failed one is listed, not averaged).
fn mean(v: &[CaseFit], f: impl Fn(&CaseFit) -> f64) -> f64 {
    let ok: Vec<f64> = v.iter().filter(|c| c.failed.is_none()).map(f).collect();
    ok.iter().sum::<f64>() / ok.len().max(1) as f64
}

fn worst(v: &[CaseFit], f: impl Fn(&CaseFit) -> f64) -> f64 {
    v.iter()
        .filter(|c| c.failed.is_none())
        .map(f)
        .fold(0.0, f64::max)
}

/// A number for the report: "unbounded" beyond 1e6 (an interval the data do not close).
fn short(v: f64) -> String {
    if v.is_finite() && v.abs() < 1e6 {
        format!("{v:.4}")
    } else {
        "unbounded".into()
    }
}

/// "1 charge", "n charges".
fn charges(n: usize) -> String {
    if n == 1 {
        "1 charge".into()
    } else {
        format!("{n} charges")
    }
}

/// The report's line on the chamber: its temperature and R_out, or that the measured surface
/// temperature was the input (then neither enters, and the T_s errors only echo the input).
fn chamber_line(r: &FitReport) -> String {
    let split = if r.spec.surface == Surface::Split {
        "Surface: split — the voltage is fitted on a run with the measured surface temperature as input (as `validate` runs it), the surface temperature on the two-node run. "
    } else {
        ""
    };
    if r.spec.surface == Surface::Measured {
        return "Surface: the measured surface temperature is the model's input (the chamber does not enter; the surface-temperature errors below only echo that input).".into();
    }
    let off = if r.chamber_offset_k != 0.0 {
        format!(" {:+.2} K", r.chamber_offset_k)
    } else {
        String::new()
    };
    // validate takes the chamber's R_out (it would otherwise take the cell's natural one),
    // not an offset
    let validate = if r.chamber_offset_k != 0.0 {
        "its R_out, not its offset"
    } else {
        "it"
    };
    format!(
        "{split}Chamber: the first measured surface temperature{off}, R_out {r:.2} K/W (`fastcharge validate --cell fitted.toml --chamber-r-out {r:.2}` validates the fitted cell in {validate}).",
        r = r.chamber_r_out_k_per_w
    )
}

/// report.md: the parameters with their intervals and identifiability, correlations, and the
/// errors on the training and held-out charges before and after.
pub fn report_md(r: &FitReport, train: &[MeasuredCharge], test: &[MeasuredCharge]) -> String {
    let mut s = format!(
        "# Fit of {} on {} ({} held out)\n\nLevenberg–Marquardt (MINPACK) with exact forward sensitivities: {} residual evaluations, {} Jacobians, {} residuals, {:.1} s wall; termination {}.\nWeights: {} per mV of voltage, {} per K of surface temperature, from t = {} s. {}\n\n",
        r.parameters.iter().map(|p| p.name.as_str()).collect::<Vec<_>>().join(", "),
        charges(train.len()),
        test.len(),
        r.evaluations,
        r.jacobians,
        r.residuals,
        r.wall_s,
        r.termination,
        num(r.spec.voltage_weight_per_mv),
        num(r.spec.temperature_weight_per_k),
        num(r.spec.from_s),
        chamber_line(r),
    );
    for c in &r.shortened {
        s.push_str(&format!(
            "Fitted on part of a charge: {} up to {:.0} s of {:.0} s, where the start cell stopped ({}); its errors below are over that part.\n\n",
            c.case, c.fitted_to_s, c.file_end_s, c.reason
        ));
    }
    s.push_str("| parameter | start | fitted | 95 % interval | bounds | move tried | RMSE +% at that move | identified |\n|---|---|---|---|---|---|---|---|\n");
    for p in &r.parameters {
        let step = &p.verdict_move;
        s.push_str(&format!(
            "| {} [{}] | {:.4} | {:.4} | {} to {} | {} to {} | ±{step} | {:.2} | {} |\n",
            p.name,
            p.unit,
            p.start,
            p.value,
            short(p.ci95.0),
            short(p.ci95.1),
            short(p.lower),
            short(p.upper),
            100.0 * p.rmse_increase_at_10_percent,
            if p.identified {
                "yes".to_string()
            } else if p.no_effect {
                "no (the charges do not depend on it: e.g. an activation energy of 0 in the cell)"
                    .to_string()
            } else if p.at_bound {
                "no (at a bound)".to_string()
            } else if p.rmse_increase_at_10_percent >= 0.001 {
                format!("weakly (a {step} move costs 0.1–1 % of the RMSE)")
            } else {
                format!("no (a {step} move costs < 0.1 % of the RMSE)")
            }
        ));
    }
    if r.parameters.iter().any(|p| p.name == "ocv_offset") {
        s.push_str("\n`ocv_offset` shifts the positive electrode's OCP, so the cell's OCV by the same (> 0: the model's voltage up); the anode potential does not move. In `fitted.toml` it is `positive.ocp_shift_v`.\n");
    }
    if r.parameters.iter().any(|p| p.name.starts_with("entropic_")) {
        s.push_str("\n`entropic_low` and `entropic_high` are the cell's ∂U_OCV/∂T at 0 and 100 % SOC (mV/K), `entropic_25` and `entropic_50` its departures from the line between them at 25 and 50 % SOC (mV/K), piecewise linear in the positive stoichiometry through the four: the reversible heat I T ∂U/∂T of a charge (> 0 heats), and the OCV's own move with temperature from 20 °C. In `fitted.toml` they are `positive.entropic_change` (V/K: a line, or a table through the knots); the anode potential does not move.\n");
    }
    let hysteresis = r
        .parameters
        .iter()
        .any(|p| p.name.starts_with("hysteresis_"));
    if let Some(h) = r.fitted.hysteresis.filter(|_| hysteresis) {
        s.push_str(&format!("\n`hysteresis_ref` (V) and `hysteresis_slope` (mV/K), where fitted, are added to the OCV hysteresis' H_ref and ∂H/∂T of the starting cell: while charging the voltage sits H(T) = H_ref + ∂H/∂T (T − T_ref) above the OCV (held at ≥ 0), dissipated as heat I H; the reversible heat does not see it, so the slope is the voltage's own move with temperature beside the entropic one. On charges alone H_ref is the OCV offset's twin. The fitted cell's: H_ref {:.2} mV at {:.2} K, ∂H/∂T {:+.3} mV/K (`hysteresis` in `fitted.toml`, V and V/K); the anode potential does not move.\n", 1e3 * h.charge_v, h.reference_temperature_k, 1e3 * h.slope_v_per_k));
    }
    if r.parameters.iter().any(|p| p.name.starts_with("window_")) {
        s.push_str("\n`window_neg` and `window_pos` shift an electrode's stoichiometry window (both ends, its width kept): > 0 starts the charge with more lithium in that electrode. They enter only the charges' start at 0 % SOC; in `fitted.toml` they move `stoichiometry_at_soc0` and `stoichiometry_at_soc100`, and so where every SOC sits on the OCPs.\n");
    }
    s.push_str("\nThe intervals assume independent residuals; a time series' residuals are not, so they are optimistic. The RMSE column is the practical test: how much worse the fit gets when the parameter makes the move tried and the others follow (linearised).\n\nCorrelations:\n\n|  |");
    for p in &r.parameters {
        s.push_str(&format!(" {} |", p.name));
    }
    s.push_str("\n|---|");
    s.push_str(&"---|".repeat(r.parameters.len()));
    s.push('\n');
    for (a, p) in r.parameters.iter().enumerate() {
        s.push_str(&format!("| {} |", p.name));
        for (c, q) in r.parameters.iter().enumerate() {
            // a parameter the data do not fix has no correlation (its variance is infinite)
            if p.ci95.1.is_finite() && q.ci95.1.is_finite() {
                s.push_str(&format!(" {:+.2} |", r.correlations[a][c]));
            } else {
                s.push_str(" — |");
            }
        }
        s.push('\n');
    }
    let table = |s: &mut String, title: &str, before: &[CaseFit], after: &[CaseFit]| {
        if before.is_empty() {
            return;
        }
        // before and after over the same charges: those the model ran to their end in both
        let both = |v: &[CaseFit]| -> Vec<CaseFit> {
            v.iter()
                .zip(before.iter().zip(after))
                .filter(|(_, (b, a))| b.failed.is_none() && a.failed.is_none())
                .map(|(c, _)| c.clone())
                .collect()
        };
        let (b2, a2) = (both(before), both(after));
        s.push_str(&format!(
            "\n## {title}: surface temperature RMSE mean {:.2} → {:.2} K (worst {:.2} → {:.2} K), voltage RMSE mean {:.1} → {:.1} mV (over the {} of {} charges the model ran to their end before and after)\n\n| case | T_s RMSE before [K] | after [K] | rise measured [K] | rise before [K] | after [K] | U RMSE before [mV] | after [mV] |\n|---|---|---|---|---|---|---|---|\n",
            mean(&b2, |c| c.surface_temperature_rmse_k),
            mean(&a2, |c| c.surface_temperature_rmse_k),
            worst(&b2, |c| c.surface_temperature_rmse_k),
            worst(&a2, |c| c.surface_temperature_rmse_k),
            mean(&b2, |c| c.voltage_rmse_mv),
            mean(&a2, |c| c.voltage_rmse_mv),
            b2.len(),
            before.len(),
        ));
        let cell = |c: &CaseFit, v: f64, digits: usize| {
            if c.failed.is_some() && c.compared_rows == 0 {
                "—".to_string()
            } else {
                format!("{v:.digits$}")
            }
        };
        for (b, a) in before.iter().zip(after) {
            let why = |c: &CaseFit, when: &str| {
                c.failed
                    .as_deref()
                    .map(|f| format!(" {when} stopped: {f}"))
                    .unwrap_or_default()
            };
            s.push_str(&format!(
                "| {} | {} | {} | {:.1} | {} | {} | {} | {} |{}{}\n",
                b.case,
                cell(b, b.surface_temperature_rmse_k, 2),
                cell(a, a.surface_temperature_rmse_k, 2),
                b.measured_rise_k,
                cell(b, b.simulated_rise_k, 1),
                cell(a, a.simulated_rise_k, 1),
                cell(b, b.voltage_rmse_mv, 1),
                cell(a, a.voltage_rmse_mv, 1),
                why(b, "before"),
                why(a, "after"),
            ));
        }
    };
    table(&mut s, "Training charges", &r.train_before, &r.train_after);
    table(&mut s, "Held-out charges", &r.test_before, &r.test_after);
    if let Some(groups) = &r.chamber_by_temperature {
        chamber_md(&mut s, r, groups);
    }
    s
}

/// The chamber by its temperature: each set point's R_out and its held-out charges' errors.
fn chamber_md(s: &mut String, r: &FitReport, groups: &[fastcharge::fit::ChamberGroup]) {
    let all: Vec<CaseFit> = groups.iter().flat_map(|g| g.test_after.clone()).collect();
    let own = groups
        .iter()
        .any(|g| g.train_charges > 0 && !g.test_after.is_empty());
    let headline = if all.is_empty() {
        "no held-out charges to score".to_string()
    } else if !own {
        "no held-out charge has a set point with a training charge of its own (every one keeps the single fit's chamber)".to_string()
    } else {
        format!(
            "held-out surface temperature RMSE mean {:.2} K (worst {:.2} K) with one R_out per set point (one for all: {:.2} K, worst {:.2} K)",
            mean(&all, |c| c.surface_temperature_rmse_k),
            worst(&all, |c| c.surface_temperature_rmse_k),
            mean(&r.test_after, |c| c.surface_temperature_rmse_k),
            worst(&r.test_after, |c| c.surface_temperature_rmse_k),
        )
    };
    s.push_str(&format!(
        "\n## The chamber by its temperature: {headline}\n\nThe fitted cell held; each chamber temperature's R_out (and offset, where the fit had one) fitted on its own training charges alone (the single fit's {:.2} K/W where it has none: *single*) and its held-out charges scored with it. A set point groups the first surface readings within 2 K of its coldest. The rig's cooling (a climate chamber's airflow, the fixture) is not the cell's, and need not be one number across set points.\n\n| chamber [°C] | range [°C] | trained on | R_out [K/W] | offset [K] | T_s RMSE trained [K] | held out | T_s RMSE mean [K] | worst [K] | U RMSE mean [mV] |\n|---|---|---|---|---|---|---|---|---|---|\n",
        r.chamber_r_out_k_per_w,
    ));
    let (lo, hi) = FitParameter::ChamberROut.default_bounds(&r.fitted);
    for g in groups {
        let none = g.test_after.is_empty();
        let or_dash = |v: f64, d: usize| {
            if none {
                "—".to_string()
            } else {
                format!("{v:.d$}")
            }
        };
        let r_out = if g.train_charges == 0 {
            format!("{:.2} *single*", g.r_out_k_per_w)
        } else if g.r_out_k_per_w <= lo * 1.001 || g.r_out_k_per_w >= hi * 0.999 {
            format!("{:.2} (at a bound)", g.r_out_k_per_w)
        } else {
            format!("{:.2}", g.r_out_k_per_w)
        };
        let trained = if g.train_after.is_empty() {
            "—".to_string()
        } else {
            format!(
                "{:.2}",
                mean(&g.train_after, |c| c.surface_temperature_rmse_k)
            )
        };
        s.push_str(&format!(
            "| {:.1} | {:.1} to {:.1} | {} | {r_out} | {:+.2} | {trained} | {} | {} | {} | {} |\n",
            g.chamber_c,
            g.chamber_range_c.0,
            g.chamber_range_c.1,
            g.train_charges,
            g.offset_k,
            g.test_after.len(),
            or_dash(mean(&g.test_after, |c| c.surface_temperature_rmse_k), 2),
            or_dash(worst(&g.test_after, |c| c.surface_temperature_rmse_k), 2),
            or_dash(mean(&g.test_after, |c| c.voltage_rmse_mv), 1),
        ));
    }
}

/// The surface temperature of up to six held-out charges (else training ones): measured,
/// before and after the fit.
fn plot_cases(
    dir: &ResultDir,
    cell: &CellParameters,
    r: &FitReport,
    (train, test): (&[MeasuredCharge], &[MeasuredCharge]),
    spec: &FitSpec,
) -> Result<()> {
    let from = if test.is_empty() { train } else { test };
    let pick: Vec<&MeasuredCharge> = {
        let step = (from.len() / 6).max(1);
        from.iter().step_by(step).take(6).collect()
    };
    if pick.is_empty() {
        return Ok(());
    }
    let r0 = spec
        .parameters
        .iter()
        .find(|b| b.parameter == FitParameter::ChamberROut)
        .map_or(cell.thermal.r_out_max_k_per_w, |b| b.start);
    let mut panel = Panel::new("surface temperature [°C]");
    for (k, c) in pick.iter().enumerate() {
        let run = |p: &CellParameters, ro: f64, off: f64| {
            charge_model(p, c, spec.grid)
                .ok()
                .and_then(|m| simulate(m, &c.chamber_shifted(off), ro, None).ok())
                .map(|s| s.surface_temperature_k)
                .unwrap_or_default()
        };
        let before = run(cell, r0, 0.0);
        let after = run(&r.fitted, r.chamber_r_out_k_per_w, r.chamber_offset_k);
        let t = &c.profile.time_s;
        let pts = |v: &[f64]| {
            t.iter()
                .zip(v)
                .map(|(a, b)| (*a, b - 273.15))
                .collect::<Vec<_>>()
        };
        let col = COLORS[k % COLORS.len()];
        panel.series.push(Series {
            label: format!("{} measured", c.name.trim_start_matches("US18650VTC5A_")),
            points: pts(&c.surface_temperature_k),
            color: col,
            dashed: false,
        });
        let once = |l: &str| if k == 0 { l.to_string() } else { String::new() };
        panel.series.push(Series {
            label: once("fitted (dashed)"),
            points: pts(&after),
            color: col,
            dashed: true,
        });
        if !before.is_empty() {
            panel.series.push(Series {
                label: once("start (grey)"),
                points: pts(&before),
                color: RGB_GREY,
                dashed: true,
            });
        }
    }
    let which = if test.is_empty() {
        "Training charges (none held out)"
    } else {
        "Held-out charges"
    };
    figure(
        &dir.path("fig_fit_surface_temperature"),
        &format!("{which}: measured T_s, fitted (dashed), start (grey)"),
        "time [s]",
        &[panel],
        true,
    )
}

/// report.md's table of the readings beside the fitted coefficient, mV/K by 10 % of SOC
/// (nothing where no entropic coefficient was fitted).
fn readings_md(s: &mut String, fitted: &CellParameters, readings: Option<&[EntropicReading]>) {
    let Some(readings) = readings else {
        return;
    };
    s.push_str("\n## The reversible heat read from the slow charges\n\n");
    if readings.is_empty() {
        s.push_str(&format!(
            "No charge of at most {}C to read (the reading needs a slow charge: the reversible heat is largest beside the overpotential's at low rates).\n",
            calorimetry::SLOW_C_RATE
        ));
        return;
    }
    s.push_str(&format!(
        "Each charge of at most {}C read as by a calorimeter: the heat its measured surface temperature implies through the fitted network and chamber (the chamber's R_out and offset at its set point where calibrated by temperature; T_s smoothed over ±{} s, differentiated over ±{} s), less I (U_m − U_OCV), over I T_c — the OCV's ∂U/∂T by 10 % of SOC, mV/K. It does not use the fitted coefficient's heat (its move of the OCV with temperature enters U_OCV), but it inherits the fitted network's error.\n\n| case | chamber [°C] |",
        calorimetry::SLOW_C_RATE,
        calorimetry::SMOOTH_S,
        calorimetry::SLOPE_S
    ));
    for k in 0..calorimetry::BINS {
        s.push_str(&format!(" {}–{} % |", 10 * k, 10 * (k + 1)));
    }
    s.push_str("\n|---|---|");
    s.push_str(&"---|".repeat(calorimetry::BINS));
    s.push('\n');
    // mV/K to 0.01, "+0.00" for a value that rounds to zero (not "-0.00")
    let mv = |v: f64| {
        let r = (1e5 * v).round() / 100.0;
        format!("{:+.2}", if r == 0.0 { 0.0 } else { r })
    };
    for r in readings {
        s.push_str(&format!("| {} | {:.1} |", r.case, r.chamber_c));
        if let Some(why) = &r.failed {
            s.push_str(&format!(" not read: {why} |"));
            s.push_str(&" |".repeat(calorimetry::BINS - 1));
        } else {
            for v in &r.dudt_v_per_k {
                match v {
                    Some(v) => s.push_str(&format!(" {} |", mv(*v))),
                    None => s.push_str(" — |"),
                }
            }
        }
        s.push('\n');
    }
    s.push_str("| fitted (at the bin's centre) | |");
    for k in 0..calorimetry::BINS {
        let soc = (k as f64 + 0.5) / calorimetry::BINS as f64;
        s.push_str(&format!(" {} |", mv(cell_coefficient(fitted, soc))));
    }
    s.push('\n');
}

/// fig_fit_entropic: the fitted ∂U/∂T against SOC (black) and each slow charge's reading.
fn plot_readings(
    dir: &ResultDir,
    fitted: &CellParameters,
    readings: &[EntropicReading],
) -> Result<()> {
    let mut panel = Panel::new("∂U/∂T [mV/K]");
    for (k, r) in readings.iter().enumerate() {
        let points: Vec<(f64, f64)> = r
            .dudt_v_per_k
            .iter()
            .zip(&r.soc_span)
            .filter_map(|(v, s)| Some((50.0 * (s.as_ref()?.0 + s.as_ref()?.1), 1e3 * (*v)?)))
            .collect();
        panel.series.push(Series {
            label: format!(
                "{} ({:.0} °C)",
                r.case.trim_start_matches("US18650VTC5A_"),
                r.chamber_c
            ),
            points,
            color: COLORS[k % COLORS.len()],
            dashed: false,
        });
    }
    panel.series.push(Series {
        label: "fitted".into(),
        points: (0..=100)
            .map(|s| (s as f64, 1e3 * cell_coefficient(fitted, s as f64 / 100.0)))
            .collect(),
        color: plotters::style::RGBColor(0, 0, 0),
        dashed: true,
    });
    figure(
        &dir.path("fig_fit_entropic"),
        "Entropic coefficient: fitted (dashed) and read from each slow charge's surface temperature",
        "SOC [%]",
        &[panel],
        true,
    )
}

const RGB_GREY: plotters::style::RGBColor = plotters::style::RGBColor(150, 150, 150);
