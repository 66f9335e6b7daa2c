//! Issue 11: parameter identification. The sensitivities against finite differences of the
//! whole simulation, recovery of known parameters from synthetic charges, bad data named by
//! file and line, and the thermal validation of the built-in cell on the measured charges.

use fastcharge::fit::data::MeasuredCharge;
use fastcharge::fit::parameters::{apply, Bounded, FitParameter};
use fastcharge::fit::simulate::{charge_model, simulate};
use fastcharge::fit::{case_errors, fit, CaseFit, FitSpec, Surface};
use fastcharge::{CellParameters, GridSpec};

fn grid() -> GridSpec {
    GridSpec::paper()
}

/// A fit of `params` from `base` on the tests' grid.
fn spec_on_grid(base: &CellParameters, params: &[FitParameter]) -> FitSpec {
    let mut spec = FitSpec::new(base, params);
    spec.grid = grid();
    spec
}

/// A constant-current charge of `secs` s at `current` A from 0 % SOC at `t_c` °C, rows at 1 s,
/// with the measured columns from the model under `truth` (chamber R_out `r_out`).
fn synthetic(
    name: &str,
    current: f64,
    secs: usize,
    t_c: f64,
    truth: &CellParameters,
    r_out: f64,
) -> MeasuredCharge {
    synthetic_in_chamber(name, current, secs, t_c, truth, r_out, 0.0)
}

/// [`synthetic`] in a chamber `offset_k` K from the cell's start temperature.
fn synthetic_in_chamber(
    name: &str,
    current: f64,
    secs: usize,
    t_c: f64,
    truth: &CellParameters,
    r_out: f64,
    offset_k: f64,
) -> MeasuredCharge {
    let t: Vec<f64> = (0..=secs).map(|k| k as f64).collect();
    let i = vec![current; t.len()];
    let k = t_c + 273.15;
    let blank = MeasuredCharge::from_columns(
        name,
        t.clone(),
        i.clone(),
        vec![3.0; t.len()],
        vec![k; t.len()],
        None,
    )
    .unwrap();
    let sim = simulate(
        charge_model(truth, &blank, grid()).unwrap(),
        &blank.chamber_shifted(offset_k),
        r_out,
        None,
    )
    .unwrap();
    MeasuredCharge::from_columns(name, t, i, sim.voltage_v, sim.surface_temperature_k, None)
        .unwrap()
}

/// The cell's own entropic coefficient averaged over SOC in [lo, hi] (fractions), V/K: what a
/// reading of a constant-current charge, uniform in SOC, should give.
fn mean_coefficient(cell: &CellParameters, lo: f64, hi: f64) -> f64 {
    use fastcharge::fit::calorimetry::cell_coefficient;
    (0..100)
        .map(|j| cell_coefficient(cell, lo + (hi - lo) * (j as f64 + 0.5) / 100.0))
        .sum::<f64>()
        / 100.0
}

/// A fitted parameter of a report, by name.
fn fitted<'a>(
    r: &'a fastcharge::fit::FitReport,
    name: &str,
) -> &'a fastcharge::fit::FittedParameter {
    r.parameters
        .iter()
        .find(|p| p.name == name)
        .unwrap_or_else(|| panic!("no {name} in the report"))
}

/// The worst training charge's voltage RMSE after a fit, mV.
fn worst_voltage_mv(r: &fastcharge::fit::FitReport) -> f64 {
    r.train_after
        .iter()
        .map(|e| e.voltage_rmse_mv)
        .fold(0.0, f64::max)
}

/// The worst training charge's surface-temperature RMSE after a fit, K.
fn worst_temperature_k(r: &fastcharge::fit::FitReport) -> f64 {
    r.train_after
        .iter()
        .map(|e| e.surface_temperature_rmse_k)
        .fold(0.0, f64::max)
}

#[test]
fn parameter_sensitivities_match_finite_differences() {
    // with a contact resistance to move both ways from (r_contact's θ = 1 is R_c + 0), and a
    // hysteresis whose H(T) stays above 0 (where it is held at 0, the slope is 0)
    let cell = CellParameters {
        contact_resistance_ohm: 0.005,
        hysteresis: Some(fastcharge::params::Hysteresis {
            charge_v: 0.01,
            slope_v_per_k: -1e-4,
            ..Default::default()
        }),
        ..CellParameters::vtc5a()
    };
    let c = synthetic("s", 12.0, 240, 10.0, &cell, 14.0);
    let params = FitParameter::ALL;
    let n = params.len();
    let s = simulate(
        charge_model(&cell, &c, grid()).unwrap(),
        &c,
        14.0,
        Some(&params),
    )
    .unwrap();
    let h = 1e-4;
    for (j, p) in params.iter().enumerate() {
        let run = |f: f64| {
            let cp = apply(&cell, &[(*p, f)]).unwrap();
            let r = if *p == FitParameter::ChamberROut {
                14.0 * f
            } else {
                14.0
            };
            let off = if *p == FitParameter::ChamberOffset {
                f.ln()
            } else {
                0.0
            };
            let c = c.chamber_shifted(off);
            simulate(charge_model(&cp, &c, grid()).unwrap(), &c, r, None).unwrap()
        };
        let (a, b) = (run(1.0 + h), run(1.0 - h));
        for k in [60, 240] {
            let fd_v = (a.voltage_v[k] - b.voltage_v[k]) / (2.0 * h);
            let fd_t = (a.surface_temperature_k[k] - b.surface_temperature_k[k]) / (2.0 * h);
            let (dv, dt) = (s.d_voltage[k * n + j], s.d_surface_temperature[k * n + j]);
            assert!(
                (dv - fd_v).abs() <= 1e-3 * fd_v.abs() + 1e-7,
                "{} row {k}: dU/dlnθ {dv:e} vs {fd_v:e}",
                p.name()
            );
            assert!(
                (dt - fd_t).abs() <= 1e-3 * fd_t.abs() + 1e-6,
                "{} row {k}: dT_s/dlnθ {dt:e} vs {fd_t:e}",
                p.name()
            );
        }
    }
}

#[test]
fn a_fit_recovers_known_thermal_parameters() {
    let base = CellParameters::vtc5a();
    let truth_vals = [
        (FitParameter::RIn, 1.4),
        (FitParameter::CoreHeatCapacity, 1.3),
        (FitParameter::SurfaceHeatCapacity, 0.8),
    ];
    let truth = apply(&base, &truth_vals).unwrap();
    let r_out = 9.0;
    let data = vec![
        synthetic("a", 7.5, 600, 20.0, &truth, r_out),
        synthetic("b", 15.0, 300, 0.0, &truth, r_out),
    ];
    let spec = spec_on_grid(&base, &FitParameter::THERMAL);
    let r = fit(&base, &data, &[], &spec).unwrap();
    assert!(r.success, "{}", r.termination);
    for e in &r.train_after {
        assert!(
            e.surface_temperature_rmse_k < 0.02 && e.voltage_rmse_mv < 0.2,
            "{e:?}"
        );
    }
    let v = |name: &str| fitted(&r, name).value;
    // what the surface temperature and voltage fix: the chamber, the heat capacities, R_in
    assert!(
        (v("r_out_chamber") / r_out - 1.0).abs() < 0.01,
        "R_out {}",
        v("r_out_chamber")
    );
    assert!(
        (v("c_core") / 1.3 - 1.0).abs() < 0.02,
        "C_c {}",
        v("c_core")
    );
    assert!(
        (v("c_surface") / 0.8 - 1.0).abs() < 0.05,
        "C_s {}",
        v("c_surface")
    );
    assert!((v("r_in") / 1.4 - 1.0).abs() < 0.05, "R_in {}", v("r_in"));
    // the written set carries the fitted cell values
    let t = &r.fitted.thermal;
    assert!(
        (t.core_heat_capacity_j_per_k / truth.thermal.core_heat_capacity_j_per_k - 1.0).abs()
            < 0.02
    );
}

#[test]
fn bad_fit_settings_and_data_are_named() {
    let cell = CellParameters::vtc5a();
    let mut spec = FitSpec::new(&cell, &FitParameter::THERMAL);
    spec.parameters[0] = Bounded {
        lower: 2.0,
        upper: 1.0,
        ..spec.parameters[0]
    };
    let e = spec.validate().unwrap_err().to_string();
    assert!(e.contains("fit.r_in.upper"), "{e}");
    let e = FitParameter::parse_list("thermal,c_cor")
        .unwrap_err()
        .to_string();
    assert!(e.contains("c_cor") && e.contains("c_core"), "{e}");
    let d = std::env::temp_dir().join(format!("fastcharge-fit-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let cases = [
        (
            "nov.csv",
            "time_s,current_A,T_surf_C\n0,1,20\n1,1,20\n",
            "voltage_V",
        ),
        (
            "nan.csv",
            "# c\ntime_s,current_A,voltage_V,T_surf_C\n0,1,3.5,20\n1,NaN,3.5,20\n",
            "line 4",
        ),
        (
            "back.csv",
            "time_s,current_A,voltage_V,T_surf_C\n0,1,3.5,20\n2,1,3.5,20\n1,1,3.5,20\n",
            "line 4",
        ),
        (
            "volt.csv",
            "time_s,current_A,voltage_V,T_surf_C\n0,1,3.5,20\n1,1,35,20\n",
            "line 3",
        ),
    ];
    for (name, text, want) in cases {
        let p = d.join(name);
        std::fs::write(&p, text).unwrap();
        let e = MeasuredCharge::load(&p).unwrap_err().to_string();
        assert!(e.contains(name) && e.contains(want), "{name}: {e}");
    }
    std::fs::remove_dir_all(&d).ok();
}

/// Item 2: the two-node model driven by the measured current and the chamber temperature
/// against the measured surface temperature on every measured charge (skips without the
/// reference data). The built-in set's thermal values are TUM's whole-cell C = 28.1 J/K split
/// by assumption; a fit of them is checked to generalise to the held-out charges.
#[test]
fn thermal_validation_on_the_measured_charges() {
    let dir =
        fastcharge::reference::reference_dir(std::path::Path::new("../../../shared/reference"))
            .join("vtc5a-measured");
    if !dir.is_dir() {
        eprintln!(
            "NOTICE: {} not found: thermal validation skipped",
            dir.display()
        );
        return;
    }
    let data = MeasuredCharge::load_all(&[dir]).unwrap();
    assert_eq!(data.len(), 48);
    let cell = CellParameters::vtc5a();
    // the built-in set: T_s RMSE 3.5 K mean (11 K at 6C −10 °C), the rise +20–56 % too high
    // at −10 °C and up to 45 % too low at 50 °C (heat from the electrochemistry's voltage
    // error; `fastcharge fit` moves both)
    let check = |cell: &CellParameters| -> Result<f64, String> {
        let e = case_errors(cell, &data, cell.thermal.r_out_max_k_per_w, grid(), 5.0);
        if let Some(c) = e.iter().find(|c| c.failed.is_some()) {
            return Err(format!("{c:?}"));
        }
        let mean = e.iter().map(|c| c.surface_temperature_rmse_k).sum::<f64>() / e.len() as f64;
        if mean > 4.0 {
            return Err(format!("T_s RMSE mean {mean:.2} K"));
        }
        for c in &e {
            let ratio = c.simulated_rise_k / c.measured_rise_k;
            if !(0.55..1.6).contains(&ratio) {
                return Err(format!(
                    "{}: rise {:.1} vs {:.1} K",
                    c.case, c.simulated_rise_k, c.measured_rise_k
                ));
            }
        }
        Ok(mean)
    };
    let mean = check(&cell).unwrap();
    eprintln!("built-in: T_s RMSE mean {mean:.2} K");
    // halving C_c must fail the same check
    let half = apply(&cell, &[(FitParameter::CoreHeatCapacity, 0.5)]).unwrap();
    let e = check(&half).unwrap_err();
    eprintln!("C_c halved: {e}");
    // a fit of the thermal set on one charge in four lowers the held-out charges' error
    let (train, test) = fastcharge::fit::data::split_train_test(data.clone(), 4);
    assert_eq!((train.len(), test.len()), (12, 36));
    let spec = spec_on_grid(&cell, &FitParameter::THERMAL);
    let r = fit(&cell, &train, &test, &spec).unwrap();
    let m = |v: &[fastcharge::fit::CaseFit]| {
        v.iter().map(|c| c.surface_temperature_rmse_k).sum::<f64>() / v.len() as f64
    };
    let (before, after) = (m(&r.test_before), m(&r.test_after));
    eprintln!("held-out T_s RMSE mean {before:.2} → {after:.2} K");
    assert!(
        after < 0.6 * before,
        "held-out T_s RMSE mean {before:.2} → {after:.2} K"
    );
}

/// The measured-surface mode (the TUM protocol): T_s follows the measured one (held over each
/// row), the voltage's sensitivities still match finite differences, and a temperature
/// weight is refused.
#[test]
fn measured_surface_mode_fits_the_voltage_only() {
    use fastcharge::fit::simulate::charge_model_in;
    use fastcharge::ThermalMode;
    let cell = CellParameters::vtc5a();
    let mut c = synthetic("m", 12.0, 200, 10.0, &cell, 14.0);
    // a surface temperature that rises on its own (not the model's)
    for (k, t) in c.surface_temperature_k.iter_mut().enumerate() {
        *t = 283.15 + 0.02 * k as f64;
    }
    let params = [
        FitParameter::NegativeRateConstant,
        FitParameter::PositiveSolidDiffusivity,
    ];
    let model = |cp: &CellParameters| {
        charge_model_in(cp, &c, grid(), ThermalMode::MeasuredSurface).unwrap()
    };
    let s = simulate(model(&cell), &c, 14.0, Some(&params)).unwrap();
    // held over each row at the mean of its two readings
    let ts = &c.surface_temperature_k;
    for k in 1..s.surface_temperature_k.len() {
        assert!((s.surface_temperature_k[k] - 0.5 * (ts[k - 1] + ts[k])).abs() < 1e-9);
    }
    let h = 1e-4;
    for (j, p) in params.iter().enumerate() {
        let run =
            |f: f64| simulate(model(&apply(&cell, &[(*p, f)]).unwrap()), &c, 14.0, None).unwrap();
        let (a, b) = (run(1.0 + h), run(1.0 - h));
        let k = 150;
        let fd = (a.voltage_v[k] - b.voltage_v[k]) / (2.0 * h);
        let dv = s.d_voltage[k * 2 + j];
        assert!(
            (dv - fd).abs() <= 1e-3 * fd.abs() + 1e-7,
            "{}: {dv:e} vs {fd:e}",
            p.name()
        );
        assert_eq!(s.d_surface_temperature[k * 2 + j], 0.0);
    }
    let mut spec = FitSpec::new(&cell, &params);
    spec.surface = Surface::Measured;
    let e = spec.validate().unwrap_err().to_string();
    assert!(e.contains("fit.temperature_weight_per_k"), "{e}");
    spec.temperature_weight_per_k = 0.0;
    spec.voltage_weight_per_mv = 1.0;
    spec.validate().unwrap();
}

/// The split surface: the voltage is scored on a run with the measured surface temperature as
/// input and the surface temperature on the two-node run, so a chamber the model gets wrong (R_out not fitted, 9 K/W in the data) no longer biases the
/// voltage's residuals through the modelled core temperature; and its errors are each
/// channel's own run's. The temperature's weight is small here so the kinetics are the
/// voltage's to fix (with the default weights an unfitted chamber's T_s error would move k⁻,
/// which heats the cell, in either mode).
#[test]
fn the_split_surface_keeps_the_chambers_error_off_the_kinetics() {
    use fastcharge::fit::case_errors_in;
    use fastcharge::fit::simulate::charge_model_in;
    use fastcharge::ThermalMode;
    let base = CellParameters::vtc5a();
    let truth = apply(&base, &[(FitParameter::NegativeRateConstant, 0.7)]).unwrap();
    let model_r_out = base.thermal.r_out_max_k_per_w;
    assert!((model_r_out - 9.0).abs() > 3.0, "{model_r_out}");
    // the surface from the two-node cell in its chamber, the voltage as `validate` scores it
    // (the TUM protocol: the measured surface as input, the whole cell's heat capacity in the
    // core)
    let data: Vec<MeasuredCharge> = [("cold", 10.0, 400, 0.0), ("warm", 15.0, 300, 25.0)]
        .into_iter()
        .map(|(name, i, secs, t_c)| {
            let mut c = synthetic(name, i, secs, t_c, &truth, 9.0);
            let m = charge_model_in(&truth, &c, grid(), ThermalMode::MeasuredSurface).unwrap();
            c.voltage_v = simulate(m, &c, model_r_out, None).unwrap().voltage_v;
            c
        })
        .collect();
    let params = [FitParameter::NegativeRateConstant];
    let k_of = |surface: Surface| {
        let mut spec = spec_on_grid(&base, &params);
        spec.surface = surface;
        spec.temperature_weight_per_k = 1e-3;
        let r = fit(&base, &data, &[], &spec).unwrap();
        assert!(r.success, "{surface:?}: {}", r.termination);
        r.parameters[0].value
    };
    let (split, modelled) = (k_of(Surface::Split), k_of(Surface::Modelled));
    assert!((split / 0.7 - 1.0).abs() < 0.005, "split: k⁻ ×{split}");
    assert!(
        (modelled / 0.7 - 1.0).abs() > 0.05,
        "modelled: k⁻ ×{modelled}"
    );
    // each channel's errors come from its own run
    let errs = |surface| case_errors_in(&base, &data, model_r_out, grid(), 5.0, surface);
    let (s, me, mo) = (
        errs(Surface::Split),
        errs(Surface::Measured),
        errs(Surface::Modelled),
    );
    for k in 0..data.len() {
        assert_eq!(s[k].voltage_rmse_mv, me[k].voltage_rmse_mv);
        assert_eq!(
            s[k].surface_temperature_rmse_k,
            mo[k].surface_temperature_rmse_k
        );
        assert_ne!(me[k].voltage_rmse_mv, mo[k].voltage_rmse_mv);
        assert!(s[k].surface_temperature_rmse_k > 0.1, "{:?}", s[k]);
    }
    // a split with one channel unweighted is one of the other modes: refused by name
    let mut spec = spec_on_grid(&base, &params);
    spec.surface = Surface::Split;
    spec.temperature_weight_per_k = 0.0;
    let e = spec.validate().unwrap_err().to_string();
    assert!(
        e.contains("fit.temperature_weight_per_k") && e.contains("split"),
        "{e}"
    );
    assert_eq!(Surface::parse("split").unwrap(), Surface::Split);
    assert!(Surface::parse("both")
        .unwrap_err()
        .to_string()
        .contains("fit.surface"));
    for n in Surface::NAMES {
        assert_eq!(Surface::parse(n).unwrap().name(), n);
    }
}

/// Issue 11 item 1's OCV offset: an offset in the data is recovered in volts, with the
/// multipliers it competes with, and the fitted set carries it as the positive OCP's shift.
#[test]
fn a_fit_recovers_an_ocv_offset() {
    let base = CellParameters::vtc5a();
    let truth = apply(
        &base,
        &[
            (FitParameter::OcvOffset, 0.012f64.exp()),
            (FitParameter::FilmResistance, 1.5),
        ],
    )
    .unwrap();
    assert!((truth.positive.ocp_shift_v - 0.012).abs() < 1e-15);
    let data = vec![
        synthetic("a", 5.0, 900, 25.0, &truth, 14.0),
        synthetic("b", 12.0, 400, 10.0, &truth, 14.0),
    ];
    let mut spec = spec_on_grid(
        &base,
        &[FitParameter::OcvOffset, FitParameter::FilmResistance],
    );
    spec.temperature_weight_per_k = 0.0;
    let r = fit(&base, &data, &[], &spec).unwrap();
    assert!(r.success, "{}", r.termination);
    let p = |name: &str| fitted(&r, name).clone();
    let off = p("ocv_offset");
    assert_eq!(off.unit, "V");
    assert!((off.value - 0.012).abs() < 2e-4, "offset {} V", off.value);
    assert!(
        off.ci95.0 <= off.value && off.value <= off.ci95.1,
        "{:?}",
        off.ci95
    );
    assert!((off.lower + 0.05).abs() < 1e-12 && (off.upper - 0.05).abs() < 1e-12);
    assert!(off.identified, "{off:?}");
    assert!(
        (p("r_film").value / 1.5 - 1.0).abs() < 0.02,
        "{}",
        p("r_film").value
    );
    assert!((r.fitted.positive.ocp_shift_v - 0.012).abs() < 2e-4);
    for e in &r.train_after {
        assert!(e.voltage_rmse_mv < 0.2, "{e:?}");
    }
}

/// The contact resistance: U rises by I R_c at once, φ⁻ does not move, and a fit recovers it
/// from the voltage when the film resistance is held (the two are the same to the voltage).
#[test]
fn a_contact_resistance_is_in_series_and_recovered() {
    use fastcharge::{Inputs, Model, ThermalMode};
    let base = CellParameters::vtc5a();
    let with = CellParameters {
        contact_resistance_ohm: 0.012,
        ..base.clone()
    };
    let (m0, m1) = (
        Model::new(base.clone(), grid(), ThermalMode::TwoNode).unwrap(),
        Model::new(with.clone(), grid(), ThermalMode::TwoNode).unwrap(),
    );
    let x = fastcharge::Stepper::new(m0.clone())
        .initial_state(0.4, 298.15)
        .unwrap()
        .x;
    let u = Inputs {
        current_a: 7.5,
        r_out_k_per_w: 14.0,
        ambient_k: 298.15,
    };
    let (y0, y1) = (
        m0.outputs(&x, &m0.point(&x, &u)),
        m1.outputs(&x, &m1.point(&x, &u)),
    );
    assert!((y1.voltage_v - y0.voltage_v - 7.5 * 0.012).abs() < 1e-12);
    assert_eq!(y1.anode_potential_v, y0.anode_potential_v);
    let (g0, g1) = (
        m0.output_gradients(&x, &m0.point(&x, &u)),
        m1.output_gradients(&x, &m1.point(&x, &u)),
    );
    assert!((g1.voltage_d_current - g0.voltage_d_current - 0.012).abs() < 1e-12);
    let data = vec![
        synthetic("a", 5.0, 600, 25.0, &with, 14.0),
        synthetic("b", 12.0, 300, 10.0, &with, 14.0),
    ];
    let mut spec = spec_on_grid(&base, &[FitParameter::ContactResistance]);
    spec.temperature_weight_per_k = 0.0;
    let r = fit(&base, &data, &[], &spec).unwrap();
    let p = &r.parameters[0];
    assert_eq!((p.name.as_str(), p.unit.as_str()), ("r_contact", "Ω"));
    assert!((p.value - 0.012).abs() < 1e-4, "R_c {} Ω", p.value);
    assert!((r.fitted.contact_resistance_ohm - 0.012).abs() < 1e-4);
    assert!(p.lower == 0.0 && (p.upper - 0.05).abs() < 1e-12, "{p:?}");
}

/// Issue 11 item 1's balancing offsets: shifts of both electrodes' stoichiometry windows in
/// the data are recovered from the voltage (they enter only the start of each charge, through
/// the initial-state sensitivities), bounded so that a window stays inside (0, 1), and the
/// fitted set carries them in its windows with the width (so the capacity scaling) kept.
#[test]
fn a_fit_recovers_the_electrodes_balancing() {
    let base = CellParameters::vtc5a();
    let shifts = [
        (FitParameter::NegativeWindowShift, 0.010),
        (FitParameter::PositiveWindowShift, 0.020),
    ];
    let theta: Vec<_> = shifts
        .iter()
        .map(|&(p, d)| (p, (d / 0.01f64).exp()))
        .collect();
    let truth = apply(&base, &theta).unwrap();
    assert!(
        (truth.negative.stoichiometry_at_soc0 - base.negative.stoichiometry_at_soc0 - 0.01).abs()
            < 1e-12
    );
    assert!((truth.thickness_scale() - base.thickness_scale()).abs() < 1e-12);
    let data = vec![
        synthetic("a", 5.0, 900, 25.0, &truth, 14.0),
        synthetic("b", 12.0, 300, 10.0, &truth, 14.0),
    ];
    let mut spec = spec_on_grid(&base, &FitParameter::BALANCING);
    spec.temperature_weight_per_k = 0.0;
    let r = fit(&base, &data, &[], &spec).unwrap();
    assert!(r.success, "{}", r.termination);
    for (p, (q, d)) in r.parameters.iter().zip(shifts) {
        assert_eq!(
            (p.name.as_str(), p.unit.as_str()),
            (q.name(), "stoichiometry")
        );
        assert!(
            (p.value - d).abs() < 2e-4,
            "{}: {} against {d}",
            p.name,
            p.value
        );
        assert!(p.ci95.0 <= p.value && p.value <= p.ci95.1, "{p:?}");
        assert!(p.identified, "{p:?}");
    }
    // the negative window starts at θ = 0.0042: it may move down by no more than to 0.001
    let neg = &r.parameters[0];
    let room = base.negative.stoichiometry_at_soc0 - 0.001;
    assert!(
        (neg.lower + room).abs() < 1e-9 && (neg.upper - 0.05).abs() < 1e-9,
        "{neg:?}"
    );
    let f = &r.fitted;
    assert!(
        (f.positive.stoichiometry_at_soc100 - base.positive.stoichiometry_at_soc100 - 0.02).abs()
            < 2e-4
    );
    for e in &r.train_after {
        assert!(e.voltage_rmse_mv < 0.2, "{e:?}");
    }
}

/// `from_s` counts from each charge's first row: a file whose clock starts at 1000 s is fitted
/// and scored over the same rows as the same charge starting at 0 s.
#[test]
fn from_s_counts_from_the_first_row() {
    let cell = CellParameters::vtc5a();
    let c0 = synthetic("a", 5.0, 120, 25.0, &cell, 14.0);
    // measured 50 mV off in the first 60 s, 10 mV after
    let off: Vec<f64> = (c0.voltage_v.iter().zip(&c0.profile.time_s))
        .map(|(v, t)| v + if *t < 60.0 { 0.05 } else { 0.01 })
        .collect();
    let shifted = MeasuredCharge::from_columns(
        "b",
        c0.profile.time_s.iter().map(|t| t + 1000.0).collect(),
        c0.profile.current_a.clone(),
        off.clone(),
        c0.surface_temperature_k.clone(),
        None,
    )
    .unwrap();
    let moved = MeasuredCharge::from_columns(
        "c",
        c0.profile.time_s.clone(),
        c0.profile.current_a.clone(),
        off.clone(),
        c0.surface_temperature_k.clone(),
        None,
    )
    .unwrap();
    // the first 60 s left out of both: 10 mV
    let e = case_errors(&cell, &[shifted, moved], 14.0, grid(), 60.0);
    assert!((e[0].voltage_rmse_mv - 10.0).abs() < 1e-6, "{:?}", e[0]);
    assert_eq!(
        e[0],
        CaseFit {
            case: "b".into(),
            ..e[1].clone()
        }
    );
}

/// A parameter the data cannot see (a film resistance of 0, multiplied) is reported as not
/// identified, with an unbounded interval, and leaves the others' intervals finite.
#[test]
fn an_inert_parameter_does_not_void_the_report() {
    let mut base = CellParameters::vtc5a();
    base.negative.film_resistance_ohm_m2 = 0.0;
    base.positive.film_resistance_ohm_m2 = 0.0;
    let truth = apply(&base, &[(FitParameter::OcvOffset, 0.012f64.exp())]).unwrap();
    let data = vec![synthetic("a", 5.0, 300, 25.0, &truth, 14.0)];
    let mut spec = spec_on_grid(
        &base,
        &[FitParameter::FilmResistance, FitParameter::OcvOffset],
    );
    spec.temperature_weight_per_k = 0.0;
    let r = fit(&base, &data, &[], &spec).unwrap();
    let (rf, off) = (&r.parameters[0], &r.parameters[1]);
    assert!(!rf.identified && rf.ci95.1.is_infinite(), "{rf:?}");
    assert!((off.value - 0.012).abs() < 2e-4, "{off:?}");
    assert!(off.ci95.0.is_finite() && off.ci95.1.is_finite(), "{off:?}");
    assert!(
        off.ci95.0 <= off.value && off.value <= off.ci95.1,
        "{off:?}"
    );
    assert!(off.identified, "{off:?}");
    assert!(r.correlations.iter().flatten().all(|c| c.is_finite()));
}

/// The temperature dependence: activation energies drawn off the set's are recovered from
/// charges at two chamber temperatures (with the rate constant they trade against at one), and
/// the fitted set carries them in J/mol.
#[test]
fn a_fit_recovers_activation_energies() {
    let base = CellParameters::vtc5a();
    let truth = apply(
        &base,
        &[
            (FitParameter::PositiveRateActivation, 1.4),
            (FitParameter::ElectrolyteActivation, 0.7),
            (FitParameter::PositiveRateConstant, 0.8),
        ],
    )
    .unwrap();
    let ea = |p: &CellParameters| p.positive.rate_constant.activation_energy_j_per_mol;
    assert!((ea(&truth) / ea(&base) - 1.4).abs() < 1e-12);
    let data = vec![
        synthetic("cold", 10.0, 400, 0.0, &truth, 14.0),
        synthetic("warm", 10.0, 400, 40.0, &truth, 14.0),
    ];
    let params = [
        FitParameter::PositiveRateActivation,
        FitParameter::ElectrolyteActivation,
        FitParameter::PositiveRateConstant,
    ];
    let spec = spec_on_grid(&base, &params);
    let r = fit(&base, &data, &[], &spec).unwrap();
    assert!(r.success, "{}", r.termination);
    for (name, want) in [("ea_k_pos", 1.4), ("ea_electrolyte", 0.7), ("k_pos", 0.8)] {
        let p = fitted(&r, name);
        assert!((p.value / want - 1.0).abs() < 0.01, "{name}: {}", p.value);
        assert!(p.ci95.0 <= p.value && p.value <= p.ci95.1, "{p:?}");
    }
    assert!((ea(&r.fitted) / ea(&truth) - 1.0).abs() < 0.01);
    let de = |p: &CellParameters| p.electrolyte.conductivity.activation_energy_j_per_mol;
    assert!((de(&r.fitted) / de(&truth) - 1.0).abs() < 0.01);
    // the rate constant alone, at the set's activation energies, cannot fit both
    // temperatures: what the activation energies add is the temperature dependence
    let k_only = spec_on_grid(&base, &params[2..]);
    let k = fit(&base, &data, &[], &k_only).unwrap();
    assert!(worst_voltage_mv(&r) < 0.1, "{}", worst_voltage_mv(&r));
    assert!(worst_voltage_mv(&k) > 1.0, "{}", worst_voltage_mv(&k));
}

/// The reversible heat: a cell whose OCV has an entropic coefficient (−0.2 mV/K at 0 % SOC,
/// +0.15 mV/K at 100 %, linear in θ⁺) heats differently from the set without one, at a rate
/// proportional to I where the overpotential's heat goes as I². Two charges at two currents,
/// from the surface temperature and the voltage, give both ends back, with the chamber's R_out;
/// the fitted cell carries it as its positive OCP's entropic change, and a cell that already
/// has one is refused by name.
#[test]
fn a_fit_recovers_the_entropic_coefficient() {
    let base = CellParameters::vtc5a();
    let (lo, hi) = (-2e-4, 1.5e-4);
    let per_ln = fastcharge::model::ENTROPIC_V_PER_K_PER_LN;
    let truth = apply(
        &base,
        &[
            (FitParameter::EntropicLow, (lo / per_ln).exp()),
            (FitParameter::EntropicHigh, (hi / per_ln).exp()),
        ],
    )
    .unwrap();
    let data = vec![
        synthetic("slow", 5.0, 1400, 10.0, &truth, 14.0),
        synthetic("fast", 12.0, 500, 10.0, &truth, 14.0),
    ];
    // what the reversible heat is worth here: the set without it misses by > 0.1 K
    let none = &case_errors(&base, &data[..1], 14.0, grid(), 5.0)[0];
    assert!(none.surface_temperature_rmse_k > 0.1, "{none:?}");
    let params = [
        FitParameter::EntropicLow,
        FitParameter::EntropicHigh,
        FitParameter::ChamberROut,
    ];
    let spec = spec_on_grid(&base, &params);
    let r = fit(&base, &data, &[], &spec).unwrap();
    assert!(r.success, "{}", r.termination);
    let v = |name: &str| fitted(&r, name).value;
    // reported in mV/K
    assert!(
        (v("entropic_low") - lo * 1e3).abs() < 5e-3,
        "{}",
        v("entropic_low")
    );
    assert!(
        (v("entropic_high") - hi * 1e3).abs() < 5e-3,
        "{}",
        v("entropic_high")
    );
    assert!((v("r_out_chamber") / 14.0 - 1.0).abs() < 0.01);
    for e in &r.train_after {
        assert!(e.surface_temperature_rmse_k < 0.01, "{e:?}");
    }
    // written as data: the fitted cell's own entropic change runs as the model did
    let again = &case_errors(&r.fitted, &data[1..], 14.0, grid(), 5.0)[0];
    assert!(again.surface_temperature_rmse_k < 0.01, "{again:?}");
    let e = fit(&truth, &data, &[], &spec).unwrap_err();
    assert!(e.to_string().contains("entropic_change"), "{e}");
    // nor a cell whose negative OCP has one (the fitted values would not be the cell's ∂U/∂T)
    let mut neg = base.clone();
    neg.negative.entropic_change = truth.positive.entropic_change.clone();
    let e = fit(&neg, &data, &[], &spec).unwrap_err();
    assert!(e.to_string().contains("negative has one"), "{e}");
}

/// The coefficient of the two tests below (V/K: −0.3 mV/K at 0 % SOC, +0.3 at 100 %, +0.35
/// and +0.1 mV/K above that line at 25 and 50 %) and `base` carrying it.
fn not_a_line(base: &CellParameters) -> ([(FitParameter, f64); 4], CellParameters) {
    let per_ln = fastcharge::model::ENTROPIC_V_PER_K_PER_LN;
    let knots = [
        (FitParameter::EntropicLow, -3e-4),
        (FitParameter::EntropicHigh, 3e-4),
        (FitParameter::Entropic25, 3.5e-4),
        (FitParameter::Entropic50, 1e-4),
    ];
    let truth = apply(base, &knots.map(|(p, v)| (p, (v / per_ln).exp()))).unwrap();
    (knots, truth)
}

/// A coefficient that is not one line (a graphite cell's changes sign early in the charge):
/// −0.3 mV/K at 0 % SOC, +0.3 at 100 %, and +0.35 and +0.1 mV/K above that line at 25 and
/// 50 % SOC. Fitted with the line alone the surface misses; with the two departures it comes
/// back to the knots, and the fitted cell, written as a table through them, runs as the model
/// did.
#[test]
fn a_fit_recovers_an_entropic_coefficient_that_is_not_a_line() {
    let base = CellParameters::vtc5a();
    let (knots, truth) = not_a_line(&base);
    let data = vec![
        synthetic("slow", 5.0, 1400, 10.0, &truth, 14.0),
        synthetic("fast", 12.0, 500, 10.0, &truth, 14.0),
    ];
    let line = spec_on_grid(
        &base,
        &[FitParameter::EntropicLow, FitParameter::EntropicHigh],
    );
    let r_line = fit(&base, &data, &[], &line).unwrap();
    assert!(
        worst_temperature_k(&r_line) > 0.05,
        "{}",
        worst_temperature_k(&r_line)
    );
    let spec = spec_on_grid(&base, &knots.map(|(p, _)| p));
    let r = fit(&base, &data, &[], &spec).unwrap();
    assert!(r.success, "{}", r.termination);
    for (p, want) in knots {
        let got = fitted(&r, p.name()).value;
        // reported in mV/K
        assert!((got - want * 1e3).abs() < 0.01, "{}: {got}", p.name());
    }
    assert!(
        worst_temperature_k(&r) < 0.01,
        "{}",
        worst_temperature_k(&r)
    );
    let again = &case_errors(&r.fitted, &data, 14.0, grid(), 5.0);
    for e in again {
        assert!(e.surface_temperature_rmse_k < 0.01, "{e:?}");
        assert!(e.voltage_rmse_mv < 0.05, "{e:?}");
    }
    assert!(matches!(
        r.fitted
            .positive
            .entropic_change
            .as_ref()
            .unwrap()
            .dudt_v_per_k,
        fastcharge::params::functions::StoichFunction::Table { .. }
    ));
}

/// The calorimetric reading: a slow synthetic charge of a cell with a coefficient that is not
/// a line, read through the cell's own network, gives the coefficient back by SOC (each 10 %
/// bin's mean), and a cell without one reads none.
#[test]
fn the_surface_temperature_reads_the_entropic_coefficient() {
    use fastcharge::fit::calorimetry::{entropic_reading, BINS};
    let base = CellParameters::vtc5a();
    let (_, truth) = not_a_line(&base);
    for (cell, has) in [(&truth, true), (&base, false)] {
        let c = synthetic("1C", 2.5, 3000, 20.0, cell, 14.0);
        let r = entropic_reading(cell, &c, 14.0, grid()).unwrap();
        let read: Vec<(usize, f64)> = r
            .dudt_v_per_k
            .iter()
            .enumerate()
            .filter_map(|(k, v)| v.map(|v| (k, v)))
            .collect();
        // 0 → 83 % SOC in 3000 s, less the windows at both ends
        assert!(read.len() >= 7, "{r:?}");
        // the same charge sampled every 30 s reads the same bins, nearly the same
        let every = |v: &[f64]| v.iter().step_by(30).copied().collect::<Vec<f64>>();
        let coarse = MeasuredCharge::from_columns(
            "1C/30 s",
            every(&c.profile.time_s),
            every(&c.profile.current_a),
            every(&c.voltage_v),
            every(&c.surface_temperature_k),
            None,
        )
        .unwrap();
        let rc = entropic_reading(cell, &coarse, 14.0, grid()).unwrap();
        for (fine, coarse) in r.dudt_v_per_k.iter().zip(&rc.dudt_v_per_k) {
            assert_eq!(fine.is_some(), coarse.is_some(), "{r:?} {rc:?}");
            if let (Some(a), Some(b)) = (fine, coarse) {
                assert!((a - b).abs() < 0.02e-3, "1 s {a}, 30 s {b}");
            }
        }
        for (k, got) in read {
            // the rows are uniform in SOC (a constant current): the cell's mean over the span
            let (lo, hi) = r.soc_span[k].unwrap();
            assert!(lo >= k as f64 / BINS as f64 && hi < (k + 1) as f64 / BINS as f64);
            let want = mean_coefficient(cell, lo, hi);
            assert!(
                (got - want).abs() < 0.01e-3,
                "{} bin {k}: read {:.4} mV/K, the cell's {:.4}",
                if has { "knots" } else { "none" },
                1e3 * got,
                1e3 * want
            );
        }
    }
}

/// A fitted window shift moves where 0 and 100 % SOC sit on the positive electrode: the
/// written coefficient sits on the fitted window (entropic_low and entropic_high are its values
/// at the written cell's own 0 and 100 % SOC, entropic_25 its departure at 25 %), as the
/// model's added coefficient, which the fit's sensitivities come from, sits on its electrode's.
#[test]
fn the_entropic_knots_sit_on_the_fitted_window() {
    use fastcharge::fit::calorimetry::cell_coefficient;
    use fastcharge::fit::parameters::WINDOW_PER_LN;
    let base = CellParameters::vtc5a();
    let per_ln = fastcharge::model::ENTROPIC_V_PER_K_PER_LN;
    let (lo, hi, at25) = (-2e-4, 3e-4, 1e-4);
    let p = apply(
        &base,
        &[
            (
                FitParameter::PositiveWindowShift,
                (0.03 / WINDOW_PER_LN).exp(),
            ),
            (FitParameter::EntropicLow, (lo / per_ln).exp()),
            (FitParameter::EntropicHigh, (hi / per_ln).exp()),
            (FitParameter::Entropic25, (at25 / per_ln).exp()),
        ],
    )
    .unwrap();
    assert!(
        (p.positive.stoichiometry_at_soc0 - base.positive.stoichiometry_at_soc0 - 0.03).abs()
            < 1e-12
    );
    for (soc, want) in [(0.0, lo), (1.0, hi), (0.25, lo + 0.25 * (hi - lo) + at25)] {
        let got = cell_coefficient(&p, soc);
        assert!((got - want).abs() < 1e-12, "at {soc}: {got} against {want}");
    }
}

/// The fit's readings are taken in the fitted chamber: a slow charge in a chamber 1 K above
/// the cell's first reading (fitted as `chamber_offset`) reads the cell's coefficient back; read
/// at the first reading instead, the chamber's extra heat flow would add ≈ 0.1 mV/K. A rest
/// and a fast charge are not read.
#[test]
fn the_fits_readings_are_taken_in_the_fitted_chamber() {
    use fastcharge::fit::calorimetry::slow_readings;
    let base = CellParameters::vtc5a();
    let (knots, truth) = not_a_line(&base);
    // in a chamber 1 K above the cell's start
    let warm = |name: &str, current: f64, secs: usize| {
        synthetic_in_chamber(name, current, secs, 20.0, &truth, 14.0, 1.0)
    };
    let data = vec![
        warm("1C", 2.5, 3000),
        warm("4C", 10.0, 400),
        warm("rest", 0.0, 300),
    ];
    let mut params: Vec<FitParameter> = knots.iter().map(|k| k.0).collect();
    params.push(FitParameter::ChamberOffset);
    let r = fit(&base, &data[..2], &[], &spec_on_grid(&base, &params)).unwrap();
    assert!(
        (r.chamber_offset_k - 1.0).abs() < 0.01,
        "{}",
        r.chamber_offset_k
    );
    let readings = slow_readings(&r, &data, &[]);
    assert_eq!(readings.len(), 1, "{readings:?}");
    let one = &readings[0];
    assert_eq!(one.case, "1C");
    for (v, span) in one.dudt_v_per_k.iter().zip(&one.soc_span) {
        if let (Some(v), Some((lo, hi))) = (v, span) {
            let want = mean_coefficient(&truth, *lo, *hi);
            assert!((v - want).abs() < 0.02e-3, "read {v}, the cell's {want}");
        }
    }
}

/// The chamber by its temperature: charges from a rig that cools differently at its two set
/// points are fitted badly by one chamber R_out; one per set point, fitted on each set point's
/// training charge, recovers both and predicts the held-out charges.
#[test]
fn the_chamber_is_calibrated_by_its_temperature() {
    let cell = CellParameters::vtc5a();
    let train = vec![
        synthetic("cold-a", 10.0, 300, 0.0, &cell, 10.0),
        synthetic("warm-a", 10.0, 300, 40.0, &cell, 20.0),
    ];
    let test = vec![
        synthetic("cold-b", 6.0, 400, 0.5, &cell, 10.0),
        synthetic("warm-b", 6.0, 400, 39.6, &cell, 20.0),
    ];
    let spec = spec_on_grid(&cell, &[FitParameter::ChamberROut]);
    let mut r = fit(&cell, &train, &test, &spec).unwrap();
    let one = r.chamber_r_out_k_per_w;
    assert!(one > 10.5 && one < 19.5, "{one}");
    let groups = fastcharge::fit::chamber_by_temperature(&r, &train, &test).unwrap();
    assert_eq!(groups.len(), 2);
    for (g, want_c, want_r) in [(&groups[0], 0.25, 10.0), (&groups[1], 39.8, 20.0)] {
        assert!((g.chamber_c - want_c).abs() < 1e-9, "{g:?}");
        assert_eq!((g.train_charges, g.test_after.len()), (1, 1));
        assert!((g.r_out_k_per_w / want_r - 1.0).abs() < 0.01, "{g:?}");
        assert!(g.test_after[0].surface_temperature_rmse_k < 0.05, "{g:?}");
    }
    let single = r
        .test_after
        .iter()
        .map(|c| c.surface_temperature_rmse_k)
        .fold(0.0, f64::max);
    assert!(single > 0.3, "{single}");
    // set points group readings within 2 K of their coldest: steps of 1.9 K do not chain
    let g = fastcharge::fit::set_points(&[300.0, 303.8, 301.9, 300.3]);
    assert_eq!(g, vec![vec![300.0, 300.3, 301.9], vec![303.8]]);
    // the chamber does not enter a run on the measured surface temperature: refused by name
    r.spec.surface = Surface::Measured;
    let e = fastcharge::fit::chamber_by_temperature(&r, &train, &test).unwrap_err();
    assert!(e.to_string().contains("chamber_by_temperature"), "{e}");
}

/// A set point with no training charge keeps the fit's chamber, and its held-out charges are
/// scored as the fit scored its own: under the split surface the voltage from the run with
/// the measured surface as input.
#[test]
fn an_untrained_set_point_is_scored_on_the_fits_surface() {
    use fastcharge::fit::case_errors_in;
    let cell = CellParameters::vtc5a();
    let train = vec![synthetic("cold", 10.0, 300, 0.0, &cell, 10.0)];
    let test = vec![synthetic("warm", 6.0, 400, 40.0, &cell, 20.0)];
    let mut spec = spec_on_grid(&cell, &[FitParameter::ChamberROut]);
    spec.surface = Surface::Split;
    let r = fit(&cell, &train, &test, &spec).unwrap();
    let groups = fastcharge::fit::chamber_by_temperature(&r, &train, &test).unwrap();
    let warm = groups.iter().find(|g| g.train_charges == 0).unwrap();
    let want = |surface| {
        let e = case_errors_in(
            &r.fitted,
            &test,
            r.chamber_r_out_k_per_w,
            grid(),
            spec.from_s,
            surface,
        );
        e[0].voltage_rmse_mv
    };
    assert_eq!(warm.test_after[0].voltage_rmse_mv, want(Surface::Split));
    assert_ne!(warm.test_after[0].voltage_rmse_mv, want(Surface::Modelled));
}

/// The chamber's offset: a cell that starts 1.2 K warmer than the chamber it then relaxes to
/// is recovered in kelvin, beside the chamber's R_out; with the measured surface as input it
/// is refused (it does not enter then).
#[test]
fn a_fit_recovers_the_chamber_offset() {
    let cell = CellParameters::vtc5a();
    let make = |name: &str, current: f64, secs: usize, t_c: f64| {
        synthetic_in_chamber(name, current, secs, t_c, &cell, 17.0, -1.2)
    };
    let data = vec![make("a", 5.0, 900, 15.0), make("b", 10.0, 400, 30.0)];
    // the charge's own chamber is its first reading, 1.2 K above the true one
    assert!((data[0].chamber_k - (15.0 + 273.15)).abs() < 1e-12);
    let params = [FitParameter::ChamberOffset, FitParameter::ChamberROut];
    let spec = spec_on_grid(&cell, &params);
    let r = fit(&cell, &data, &[], &spec).unwrap();
    assert!(r.success, "{}", r.termination);
    assert!(
        (r.chamber_offset_k + 1.2).abs() < 0.01,
        "{}",
        r.chamber_offset_k
    );
    assert!((r.chamber_r_out_k_per_w / 17.0 - 1.0).abs() < 0.01);
    let off = fitted(&r, "chamber_offset");
    assert_eq!(off.unit, "K");
    assert!((off.value - r.chamber_offset_k).abs() < 1e-9);
    for e in &r.train_after {
        assert!(e.surface_temperature_rmse_k < 0.01, "{e:?}");
    }
    // without the offset the same data leave a surface-temperature error the R_out cannot take
    let r_only = spec_on_grid(&cell, &params[1..]);
    let r1 = fit(&cell, &data, &[], &r_only).unwrap();
    let worst1 = r1
        .train_after
        .iter()
        .map(|e| e.surface_temperature_rmse_k)
        .fold(0.0, f64::max);
    let worst = r
        .train_after
        .iter()
        .map(|e| e.surface_temperature_rmse_k)
        .fold(0.0, f64::max);
    assert!(worst1 > 0.1 && worst1 > 10.0 * worst, "{worst1} vs {worst}");
    let mut measured = spec.clone();
    measured.parameters.truncate(1);
    measured.surface = Surface::Measured;
    measured.temperature_weight_per_k = 0.0;
    assert!(measured
        .validate()
        .unwrap_err()
        .to_string()
        .contains("chamber_offset"));
}

/// A training charge the start cell cannot follow to its end (here a 15 A charge held on past
/// full) is fitted on its first part, and the report says so: which charge, how far, why.
#[test]
fn a_shortened_training_charge_is_reported() {
    let base = CellParameters::vtc5a();
    let c = synthetic("long", 15.0, 300, 25.0, &base, 14.0);
    // on past full: another 900 s at 15 A, the last readings held
    let n = c.profile.time_s.len();
    let mut t = c.profile.time_s.clone();
    let mut i = c.profile.current_a.clone();
    let mut v = c.voltage_v.clone();
    let mut ts = c.surface_temperature_k.clone();
    for k in 1..=900 {
        t.push(t[n - 1] + k as f64);
        i.push(15.0);
        v.push(v[n - 1]);
        ts.push(ts[n - 1]);
    }
    let long = MeasuredCharge::from_columns("long", t, i, v, ts, None).unwrap();
    let mut spec = spec_on_grid(&base, &[FitParameter::NegativeRateConstant]);
    spec.max_evaluations = 4;
    let r = fit(&base, &[long], &[], &spec).unwrap();
    assert_eq!(r.shortened.len(), 1, "{:?}", r.shortened);
    let s = &r.shortened[0];
    assert_eq!(s.case, "long");
    assert_eq!(s.file_end_s, 1200.0);
    assert!(s.fitted_to_s > 300.0 && s.fitted_to_s < 1170.0, "{s:?}");
    assert!(!s.reason.is_empty());
    // the errors are over the fitted part only
    let rows = r.train_after[0].compared_rows;
    assert!(rows as f64 <= s.fitted_to_s - 4.0, "{rows} rows, {s:?}");
}

/// The hysteresis' slope and the entropic coefficient both move the voltage with temperature,
/// but only the entropic one is reversible heat: from charges at three chamber temperatures
/// the fit tells them apart through the surface temperature and gives back both, with H_ref;
/// the fitted cell carries them as its `hysteresis`.
#[test]
fn a_fit_tells_the_hysteresis_slope_from_the_entropic_coefficient() {
    use fastcharge::model::{HYSTERESIS_V_PER_K_PER_LN, HYSTERESIS_V_PER_LN};
    let base = CellParameters::vtc5a();
    let per_ln = fastcharge::model::ENTROPIC_V_PER_K_PER_LN;
    // H(T) = 10 mV − 0.3 mV/K (T − 20 °C): 16 mV at 0 °C, 4 mV at 40 °C
    let (lo, hi, slope, h_ref) = (-2e-4, 3e-4, -3e-4, 0.01);
    let truth = apply(
        &base,
        &[
            (FitParameter::EntropicLow, (lo / per_ln).exp()),
            (FitParameter::EntropicHigh, (hi / per_ln).exp()),
            (
                FitParameter::HysteresisSlope,
                (slope / HYSTERESIS_V_PER_K_PER_LN).exp(),
            ),
            (
                FitParameter::HysteresisRef,
                (h_ref / HYSTERESIS_V_PER_LN).exp(),
            ),
        ],
    )
    .unwrap();
    let h = truth.hysteresis.unwrap();
    assert!((h.slope_v_per_k - slope).abs() < 1e-15 && (h.charge_v - h_ref).abs() < 1e-15);
    let data = vec![
        synthetic("cold", 5.0, 1200, 0.0, &truth, 14.0),
        synthetic("warm", 5.0, 1200, 40.0, &truth, 14.0),
        synthetic("fast", 12.0, 450, 20.0, &truth, 14.0),
    ];
    let params = [
        FitParameter::EntropicLow,
        FitParameter::EntropicHigh,
        FitParameter::HysteresisSlope,
        FitParameter::HysteresisRef,
        FitParameter::ChamberROut,
    ];
    let r = fit(&base, &data, &[], &spec_on_grid(&base, &params)).unwrap();
    assert!(r.success, "{}", r.termination);
    let v = |name: &str| fitted(&r, name).value;
    for (name, want) in [
        ("entropic_low", lo * 1e3),
        ("entropic_high", hi * 1e3),
        ("hysteresis_slope", slope * 1e3),
        ("hysteresis_ref", h_ref),
    ] {
        // mV/K, and V for H_ref
        let tol = if name == "hysteresis_ref" { 1e-5 } else { 5e-3 };
        assert!((v(name) - want).abs() < tol, "{name}: {}", v(name));
    }
    let fitted = r.fitted.hysteresis.unwrap();
    assert!((fitted.slope_v_per_k - slope).abs() < 5e-6, "{fitted:?}");
    assert!((fitted.charge_v - h_ref).abs() < 1e-5, "{fitted:?}");
    // without the hysteresis, the entropic pair cannot give both the voltage's move with
    // temperature and the heat
    let without = fit(
        &base,
        &data,
        &[],
        &spec_on_grid(&base, &[params[0], params[1], params[4]]),
    )
    .unwrap();
    assert!(
        worst_temperature_k(&r) < 0.01 && worst_voltage_mv(&r) < 0.01,
        "{} K, {} mV",
        worst_temperature_k(&r),
        worst_voltage_mv(&r)
    );
    // measured: 0.30 K and 6.7 mV
    assert!(
        worst_temperature_k(&without) > 0.1 && worst_voltage_mv(&without) > 1.0,
        "{} K, {} mV",
        worst_temperature_k(&without),
        worst_voltage_mv(&without)
    );
}

/// The hysteresis' fitted parts keep the cell valid: H_ref's total within [0, 0.1 V], the
/// slope within ±1 mV/K of the cell's and its total as far as keeps H(T) ≤ 0.2 V from −40 to
/// 80 °C, so that every corner of the box is a valid cell; a cell without one starts H_ref at
/// 5 mV (on its bound it could not move), and the slope alone is refused there.
#[test]
fn the_hysteresis_bounds_keep_the_cell_valid() {
    use fastcharge::model::{HYSTERESIS_V_PER_K_PER_LN, HYSTERESIS_V_PER_LN};
    use fastcharge::params::Hysteresis;
    let with = |charge_v: f64, slope_v_per_k: f64| {
        let c = CellParameters {
            hysteresis: Some(Hysteresis {
                charge_v,
                slope_v_per_k,
                ..Default::default()
            }),
            ..CellParameters::vtc5a()
        };
        c.validate().unwrap();
        c
    };
    let slope = |c: &CellParameters| {
        let (a, b) = FitParameter::HysteresisSlope.default_bounds(c);
        (
            a.ln() * HYSTERESIS_V_PER_K_PER_LN,
            b.ln() * HYSTERESIS_V_PER_K_PER_LN,
        )
    };
    let close =
        |(a, b): (f64, f64), (x, y): (f64, f64)| (a - x).abs() < 1e-12 && (b - y).abs() < 1e-12;
    assert!(close(slope(&CellParameters::vtc5a()), (-1e-3, 1e-3)));
    // the total within ±0.1 V / 60 K about T_ref = 20 °C
    let s = slope(&with(0.0, 1.2e-3));
    assert!(close(s, (-1e-3, 0.1 / 60.0 - 1.2e-3)), "{s:?}");
    let href = |c: &CellParameters| {
        let (a, b) = FitParameter::HysteresisRef.default_bounds(c);
        let s = FitParameter::HysteresisRef.start(c);
        (
            a.ln() * HYSTERESIS_V_PER_LN,
            b.ln() * HYSTERESIS_V_PER_LN,
            s.ln() * HYSTERESIS_V_PER_LN,
        )
    };
    let (a, b, s) = href(&with(0.03, 0.0));
    assert!((a + 0.03).abs() < 1e-12 && (b - 0.07).abs() < 1e-12 && s.abs() < 1e-12);
    let (a, _, s) = href(&CellParameters::vtc5a());
    assert!(a.abs() < 1e-12 && (s - 0.005).abs() < 1e-12, "{a} {s}");
    // every corner of the box is a valid cell, from cells with and without a hysteresis
    for cell in [
        CellParameters::vtc5a(),
        with(0.042, -0.78e-3),
        with(0.0, 1.2e-3),
    ] {
        let (r, s) = (
            FitParameter::HysteresisRef.default_bounds(&cell),
            FitParameter::HysteresisSlope.default_bounds(&cell),
        );
        for (x, y) in [(r.0, s.0), (r.0, s.1), (r.1, s.0), (r.1, s.1)] {
            let at = apply(
                &cell,
                &[
                    (FitParameter::HysteresisRef, x),
                    (FitParameter::HysteresisSlope, y),
                ],
            );
            let h = at.unwrap_or_else(|e| panic!("{cell:?} at ({x}, {y}): {e}"));
            assert!(h.hysteresis.unwrap().charge_v >= 0.0);
        }
    }
    // and `hysteresis` names both, `all` neither
    assert_eq!(
        FitParameter::parse_list("hysteresis").unwrap(),
        FitParameter::HYSTERESIS.to_vec()
    );
    assert!(!FitParameter::parse_list("all")
        .unwrap()
        .iter()
        .any(|p| FitParameter::HYSTERESIS.contains(p)));
    // the slope alone where H_ref is 0 would start on the clamp's kink: refused, by name
    let data = [synthetic(
        "s",
        5.0,
        60,
        20.0,
        &CellParameters::vtc5a(),
        14.0,
    )];
    let base = CellParameters::vtc5a();
    let only = spec_on_grid(&base, &[FitParameter::HysteresisSlope]);
    let e = fit(&base, &data, &[], &only).unwrap_err().to_string();
    assert!(
        e.contains("hysteresis_slope") && e.contains("hysteresis_ref"),
        "{e}"
    );
    assert!(fit(&with(0.01, 0.0), &data, &[], &only).is_ok());
}

/// The charge-transfer coefficient: α sets how the overpotential grows with the current (the
/// Tafel slope RT/αF) where k sets its size, so charges at two currents give both back.
#[test]
fn a_fit_recovers_the_charge_transfer_coefficient() {
    let base = CellParameters::vtc5a();
    let truth = apply(
        &base,
        &[
            (FitParameter::ChargeTransfer, 0.7),
            (FitParameter::PositiveRateConstant, 0.5),
        ],
    )
    .unwrap();
    assert!((truth.charge_transfer_coefficient - 0.35).abs() < 1e-12);
    let data = vec![
        synthetic("slow", 4.0, 300, 10.0, &truth, 14.0),
        synthetic("fast", 12.0, 300, 10.0, &truth, 14.0),
    ];
    let params = [
        FitParameter::ChargeTransfer,
        FitParameter::PositiveRateConstant,
    ];
    let r = fit(&base, &data, &[], &spec_on_grid(&base, &params)).unwrap();
    assert!(r.success, "{}", r.termination);
    for (name, want) in [("alpha", 0.7), ("k_pos", 0.5)] {
        let p = fitted(&r, name);
        assert!((p.value / want - 1.0).abs() < 0.01, "{name}: {}", p.value);
    }
    assert!((r.fitted.charge_transfer_coefficient - 0.35).abs() < 0.0035);
    // a cell whose α is near its allowed top keeps every corner of the box valid
    let high = CellParameters {
        charge_transfer_coefficient: 0.8,
        ..CellParameters::vtc5a()
    };
    let (lo, hi) = FitParameter::ChargeTransfer.default_bounds(&high);
    assert!((hi * 0.8 - 0.95).abs() < 1e-12 && lo == 0.5, "{lo} {hi}");
    for f in [lo, hi] {
        apply(&high, &[(FitParameter::ChargeTransfer, f)]).unwrap();
    }
    // the rate constant alone cannot give both currents
    let k = fit(&base, &data, &[], &spec_on_grid(&base, &params[1..])).unwrap();
    assert!(worst_voltage_mv(&r) < 0.1, "{}", worst_voltage_mv(&r));
    assert!(worst_voltage_mv(&k) > 1.0, "{}", worst_voltage_mv(&k));
}
