//! The closed loop through sensors and an estimator: the open-loop virtual sensor is the plant
//! under ideal sensors, the EKF recovers from a wrong start under noisy sensors where the
//! virtual sensor cannot, held samples, and bad settings named.
use fastcharge::closed_loop::{run_with, Bms, ClosedLoopSpec, Environment};
use fastcharge::control::cccv::Cccv;
use fastcharge::control::mpc::{Mpc, MpcSettings};
use fastcharge::control::Action;
use fastcharge::estimate::{
    build, Ekf, EkfSettings, Estimator, EstimatorSpec, InitialGuess, OpenLoop,
};
use fastcharge::run::SimulationResult;
use fastcharge::sensors::{SensorSpec, Sensors};
use fastcharge::{CellParameters, GridSpec, Model, Stepper, ThermalMode};

const AMB: f64 = 293.15;

fn stepper(grid: GridSpec) -> Stepper {
    Stepper::new(Model::new(CellParameters::vtc5a(), grid, ThermalMode::TwoNode).unwrap())
}

/// σ_U = 2 mV, σ_T = 0.2 K, a 20 mA current offset (the sensors).
fn noisy(seed: u64) -> SensorSpec {
    SensorSpec {
        seed,
        ..SensorSpec::noisy_bms()
    }
}

fn spec(max_duration_s: f64) -> ClosedLoopSpec {
    ClosedLoopSpec {
        environment: Environment::constant(AMB),
        soc_target: 0.8,
        dt_s: 1.0,
        max_duration_s,
        initial_action: Action {
            current_a: 0.0,
            r_out_k_per_w: 14.0,
        },
    }
}

/// A 10 A CCCV charge from `soc` with `estimator` reading `sensors`.
fn charge(
    soc: f64,
    estimator: &mut dyn Estimator,
    sensors: SensorSpec,
    max_duration_s: f64,
) -> SimulationResult {
    let mut plant = stepper(GridSpec::converged());
    let mut state = plant.initial_state(soc, AMB).unwrap();
    let mut s = Sensors::new(sensors).unwrap();
    let mut ctl = Cccv::new(10.0, 4.2, 14.0, plant.clone()).unwrap();
    let bms = Bms {
        sensors: &mut s,
        estimator,
        controller: &mut ctl,
    };
    run_with(
        &mut plant,
        &mut state,
        bms,
        &spec(max_duration_s),
        &mut |_| None,
    )
    .unwrap()
}

/// Largest |estimate − truth| from `from_s` on: SOC (fraction), φ⁻ (V), T_c (K).
fn worst_errors(r: &SimulationResult, from_s: f64) -> [f64; 3] {
    r.worst_estimation_errors(from_s)
}

/// With ideal sensors the open-loop virtual sensor started at the plant's state is the plant:
/// every estimated output equals the truth exactly (the paper's perfect-knowledge setting).
#[test]
fn open_loop_with_ideal_sensors_is_the_plant() {
    let plant = stepper(GridSpec::converged());
    let state = plant.initial_state(0.1, AMB).unwrap();
    let mut est = OpenLoop::new(plant, state);
    let r = charge(0.1, &mut est, SensorSpec::default(), 3600.0);
    assert!(r.records.len() > 300);
    for rec in &r.records {
        assert_eq!(rec.estimate.soc, rec.outputs.soc, "t = {}", rec.time_s);
        assert_eq!(
            rec.estimate.anode_potential_v, rec.outputs.anode_potential_v,
            "t = {}",
            rec.time_s
        );
        assert_eq!(rec.estimate.measured_voltage_v, rec.outputs.voltage_v);
    }
}

/// From a 10 % SOC and 3 K temperature error, under σ_U = 2 mV, σ_T = 0.2 K and a 20 mA
/// offset, the EKF's SOC is within 1 % after 120 s of charging and φ⁻ within 3 mV and T_c
/// within 0.5 K from then on (issue 10's targets); the open-loop virtual sensor from the same
/// wrong start keeps its SOC error.
#[test]
fn ekf_recovers_from_a_wrong_start_the_virtual_sensor_does_not() {
    for (soc, guess) in [(0.1, 0.2), (0.3, 0.2)] {
        let wrong = InitialGuess {
            soc: guess,
            temperature_k: AMB + 3.0,
        };
        let model = stepper(GridSpec::converged());
        let mut ekf = Ekf::new(EkfSettings::default(), model.clone(), wrong, &noisy(11)).unwrap();
        let r = charge(soc, &mut ekf, noisy(11), 3600.0);
        let w = worst_errors(&r, 120.0);
        println!("true SOC {soc}, guess {guess}: worst from 120 s {w:?}");
        assert!(w[0] <= 0.01, "SOC error {} after 120 s", w[0]);
        assert!(w[1] <= 3e-3, "φ⁻ error {} V after 120 s", w[1]);
        assert!(w[2] <= 0.5, "T_c error {} K after 120 s", w[2]);
        // the error shrank from the start (the first estimate is already corrected once)
        assert!(worst_errors(&r, 0.0)[0] > 2.0 * w[0]);
        // the covariance stays symmetric with positive variances
        let n = model.model.n_states();
        let p = ekf.covariance().unwrap();
        for i in 0..n {
            assert!(p[i * n + i] > 0.0, "variance {i} = {}", p[i * n + i]);
            for j in 0..i {
                assert_eq!(p[i * n + j], p[j * n + i]);
            }
        }
        // the same wrong start without correction
        let mut open = build(&EstimatorSpec::OpenLoop, model, wrong, &noisy(11)).unwrap();
        let r = charge(soc, open.as_mut(), noisy(11), 300.0);
        let e = worst_errors(&r, 120.0)[0];
        assert!(e > 0.05, "open-loop SOC error {e} (its 10 % start stays)");
    }
}

/// A start at the OCV's steep end: the cell at 10 % SOC, the filter's guess 0.3 % (the Monte
/// Carlo's sample 200 at 0 °C). At rest the voltage is the OCV, and the iterated voltage
/// update finds the SOC from one reading within 0.5 %, with a σ that covers its error (a
/// single linearisation at the guess moved it to 2.3 % and claimed σ = 0.13 %, then kept a
/// 5.5 % error through the whole charge with φ⁻ 35 mV high). Through a 10 A charge from the
/// same start the SOC stays within 1 % from 120 s on.
#[test]
fn the_iterated_voltage_update_finds_the_soc_from_the_steep_end_of_the_ocv() {
    use fastcharge::estimate::Measurement;
    let model = stepper(GridSpec::converged());
    let wrong = InitialGuess {
        soc: 0.003,
        temperature_k: AMB,
    };
    let rest = Action {
        current_a: 0.0,
        r_out_k_per_w: 14.0,
    };
    let truth = model.initial_state(0.1, AMB).unwrap();
    let y = model.outputs(&truth.x, &rest.inputs(AMB));
    let m = Measurement {
        time_s: 0.0,
        sampled_at_s: 0.0,
        voltage_v: y.voltage_v,
        surface_temperature_k: AMB,
        current_a: 0.0,
        ambient_k: AMB,
        last_action: rest,
    };
    let mut ekf = Ekf::new(EkfSettings::default(), model.clone(), wrong, &noisy(11)).unwrap();
    let e = ekf.update(&m).unwrap();
    let err = (e.outputs.soc - 0.1).abs();
    println!("SOC {:.4} (σ {:.4}) for 0.1", e.outputs.soc, e.std.soc);
    assert!(
        err < 0.005 && err < 3.0 * e.std.soc,
        "SOC {} σ {}",
        e.outputs.soc,
        e.std.soc
    );
    let mut ekf = Ekf::new(EkfSettings::default(), model, wrong, &noisy(11)).unwrap();
    let r = charge(0.1, &mut ekf, noisy(11), 600.0);
    let w = worst_errors(&r, 120.0);
    assert!(w[0] <= 0.01, "SOC error {} after 120 s", w[0]);
}

/// A 5 s sample period: readings are held between samples, the filter corrects once per
/// sample and still converges.
#[test]
fn held_samples_correct_once_and_the_filter_converges() {
    let sensors = SensorSpec {
        sample_period_s: 5.0,
        ..noisy(5)
    };
    let wrong = InitialGuess {
        soc: 0.2,
        temperature_k: AMB,
    };
    let mut ekf = Ekf::new(
        EkfSettings::default(),
        stepper(GridSpec::converged()),
        wrong,
        &sensors,
    )
    .unwrap();
    let r = charge(0.1, &mut ekf, sensors, 400.0);
    let rec = &r.records;
    for k in 1..rec.len() {
        let same_window = (rec[k].time_s / 5.0).floor() == (rec[k - 1].time_s / 5.0).floor();
        if same_window {
            assert_eq!(
                rec[k].estimate.measured_voltage_v,
                rec[k - 1].estimate.measured_voltage_v
            );
        }
    }
    let samples = rec.iter().filter(|r| r.time_s % 5.0 == 0.0).count();
    assert_eq!(ekf.corrections(), samples);
    assert!(worst_errors(&r, 200.0)[0] <= 0.01);
}

/// The MPC refuses an estimate of another model's state by name (estimator and controller
/// share one model).
#[test]
fn a_controller_on_another_model_is_refused() {
    let mut plant = stepper(GridSpec::converged());
    let mut state = plant.initial_state(0.1, AMB).unwrap();
    let coarse = stepper(GridSpec::finite_volume(8, 4, 2, 4));
    let mut est = OpenLoop::new(plant.clone(), state.clone());
    let mut mpc = Mpc::new(MpcSettings::default(), coarse).unwrap();
    let mut s = Sensors::new(SensorSpec::default()).unwrap();
    let bms = Bms {
        sensors: &mut s,
        estimator: &mut est,
        controller: &mut mpc,
    };
    let e = run_with(&mut plant, &mut state, bms, &spec(60.0), &mut |_| None).unwrap_err();
    assert!(e.to_string().contains("share a model"), "{e}");
}

/// The core is not measured: on a cell whose core heat capacity is 20 % below the model's,
/// the plain EKF's core estimate is off by more than a kelvin while its σ claims a few
/// hundredths. Considering the thermal parameters' spread (Schmidt–Kalman) does not correct
/// them, so the error stays, but the filter now knows it: the error is within its own 2σ
/// (what the MPC backs off by). Identifying R_in on a cell whose only error is R_in (+20 %)
/// moves it more than half-way there in one 12 A charge (1.0 → 1.15 measured: the surface
/// temperature alone carries it).
#[test]
fn considered_thermal_parameters_cover_the_unmeasured_core() {
    use fastcharge::mismatch::Mismatch;
    let run = |m: Mismatch, settings: EkfSettings| {
        let p = CellParameters::vtc5a();
        let mut plant = Stepper::new(
            Model::new(
                m.apply(&p).unwrap(),
                GridSpec::converged(),
                ThermalMode::TwoNode,
            )
            .unwrap(),
        );
        let model = stepper(GridSpec::converged());
        let mut state = plant.initial_state(0.1, AMB).unwrap();
        let guess = InitialGuess {
            soc: 0.1,
            temperature_k: AMB,
        };
        let mut ekf = Ekf::new(settings, model.clone(), guess, &noisy(2)).unwrap();
        let mut s = Sensors::new(noisy(2)).unwrap();
        let mut ctl = Cccv::new(12.0, 4.2, 4.2, model).unwrap();
        let bms = Bms {
            sensors: &mut s,
            estimator: &mut ekf,
            controller: &mut ctl,
        };
        let r = run_with(&mut plant, &mut state, bms, &spec(1200.0), &mut |_| None).unwrap();
        // the worst core error, and the filter's own σ of the core at the end
        let p = ekf.covariance().unwrap();
        let dim = (p.len() as f64).sqrt().round() as usize;
        let ic = plant.model.core_index();
        let sigma = p[ic * dim + ic].sqrt();
        let worst = r
            .records
            .iter()
            .map(|rec| (rec.estimate.core_temperature_k - rec.outputs.core_temperature_k).abs())
            .fold(0.0, f64::max);
        (worst, sigma, ekf.identified())
    };
    let light_core = Mismatch {
        core_heat_capacity: 0.8,
        ..Mismatch::NONE
    };
    let (plain, plain_sigma, _) = run(light_core, EkfSettings::default());
    let thermal = thermal_spread();
    let considering = EkfSettings {
        parameter_std: thermal,
        ..Default::default()
    };
    let (cons, cons_sigma, _) = run(light_core, considering);
    println!("plain: worst T_c error {plain} K (σ at the end {plain_sigma}); considering: {cons} K (σ {cons_sigma})");
    assert!(plain > 1.0, "{plain}");
    assert!(plain > 10.0 * plain_sigma);
    assert!(
        cons <= 2.0 * cons_sigma,
        "{cons} K beyond 2σ = {}",
        2.0 * cons_sigma
    );
    let (_, _, found) = run(
        Mismatch {
            r_in: 1.2,
            ..Mismatch::NONE
        },
        EkfSettings {
            identify: fastcharge::estimate::Identify::RIn,
            ..considering
        },
    );
    let r_in = found
        .iter()
        .find(|(f, _)| *f == fastcharge::model::Factor::RIn)
        .unwrap()
        .1;
    // from T_s alone (the voltage keeps out of the thermal states) one charge carries it
    // more than half-way from the model's 1.0 to the cell's 1.2, never past it
    assert!(r_in > 1.1 && r_in < 1.21, "R_in factor found {r_in}");
}

#[test]
fn bad_estimator_settings_are_named() {
    let model = stepper(GridSpec::finite_volume(8, 4, 2, 4));
    let guess = InitialGuess {
        soc: 0.2,
        temperature_k: AMB,
    };
    let cases = [
        (
            EkfSettings {
                initial_soc_std: -0.1,
                ..Default::default()
            },
            guess,
            "ekf.initial_soc_std",
        ),
        (
            EkfSettings {
                current_std_a: f64::NAN,
                ..Default::default()
            },
            guess,
            "ekf.current_std_a",
        ),
        (
            EkfSettings::default(),
            InitialGuess { soc: 1.5, ..guess },
            "initial_guess.soc",
        ),
        (
            EkfSettings {
                identify: fastcharge::estimate::Identify::RIn,
                ..Default::default()
            },
            guess,
            "ekf.identify",
        ),
        (
            // the heat's factor is optional, the three thermal parameters are not
            EkfSettings {
                identify: fastcharge::estimate::Identify::Thermal,
                parameter_std: fastcharge::estimate::ParameterStd {
                    r_in: 0.1,
                    core_heat_capacity: 0.1,
                    heat: 0.03,
                    ..Default::default()
                },
                ..Default::default()
            },
            guess,
            "ekf.identify",
        ),
    ];
    for (s, g, field) in cases {
        let e = Ekf::new(s, model.clone(), g, &SensorSpec::default()).unwrap_err();
        assert_eq!(e.field, field, "{e}");
        assert!(e.to_string().contains("value"), "{e}");
    }
    let e = fastcharge::estimate::Identify::parse("core").unwrap_err();
    assert!(
        e.to_string()
            .contains("none, r_in, thermal or thermal+film"),
        "{e}"
    );
    let e = EstimatorSpec::parse("kalman").unwrap_err();
    assert!(e.to_string().contains("open-loop or ekf"), "{e}");
}

/// The MPC + EKF charge of a plant `m` (converged model and plant, the Monte Carlo's back-off)
/// from a 3 % SOC and 2.5 K wrong start: the run and the filter's identified factors.
/// 1σ of a uniform ±20 % spread, 0.2/√3 rounded (the Monte Carlo's R_in, C_c, C_s and R_f).
const SPREAD_20_PERCENT: f64 = 0.115;

/// The thermal parameters' spread, carried: R_in, C_c and C_s at ±20 % uniform.
fn thermal_spread() -> fastcharge::estimate::ParameterStd {
    fastcharge::estimate::ParameterStd {
        r_in: SPREAD_20_PERCENT,
        core_heat_capacity: SPREAD_20_PERCENT,
        surface_heat_capacity: SPREAD_20_PERCENT,
        ..Default::default()
    }
}

fn mpc_ekf_charge(
    m: fastcharge::mismatch::Mismatch,
    ekf: EkfSettings,
) -> (SimulationResult, Vec<(fastcharge::model::Factor, f64)>) {
    use fastcharge::control::mpc::Backoff;
    let p = CellParameters::vtc5a();
    let plant_model = Model::new(
        m.apply(&p).unwrap(),
        GridSpec::converged(),
        ThermalMode::TwoNode,
    );
    let mut plant = Stepper::new(plant_model.unwrap());
    let model = stepper(GridSpec::converged());
    let mut state = plant.initial_state(0.1, AMB).unwrap();
    let guess = InitialGuess {
        soc: 0.07,
        temperature_k: AMB + 2.5,
    };
    let mut est = Ekf::new(ekf, model.clone(), guess, &noisy(3)).unwrap();
    let settings = MpcSettings {
        backoff: Backoff {
            sigmas: 2.0,
            anode_potential_margin_v: 0.004,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut mpc = Mpc::new(settings, model).unwrap();
    let mut s = Sensors::new(noisy(3)).unwrap();
    let bms = Bms {
        sensors: &mut s,
        estimator: &mut est,
        controller: &mut mpc,
    };
    let r = run_with(&mut plant, &mut state, bms, &spec(1500.0), &mut |_| None).unwrap();
    let found = est.identified();
    (r, found)
}

/// Identifying R_in, C_c and C_s jointly (`Identify::Thermal`) under the MPC, which switches
/// R_out (the change that separates the heat capacities from R_in: with R_out fixed, T_s's
/// response to the heat fixes only two combinations of the three): on a cell with R_in 20 %
/// above and C_c 15 % below the model, one charge takes both more than half-way from the
/// model's 1.0 (within 0.1 and 0.075; measured: 1.19 and 0.85 on the Monte Carlo's sample 27
/// with this cell, 1.27 and 0.80 here), where considering them keeps 1.0. (With the electrochemical factors drawn too they can be biased: on sample
/// 27, D_s ×0.91, k ×0.90, R_f ×1.06, R_in came out 0.90 for a true 1.05 and the core 1.5 K
/// hotter than estimated, beyond 3σ: `examples/thermal_identification.rs`.)
#[test]
fn joint_thermal_identification_finds_r_in_and_the_core_heat_capacity() {
    use fastcharge::estimate::Identify;
    use fastcharge::mismatch::Mismatch;
    use fastcharge::model::Factor;
    let cell = Mismatch {
        r_in: 1.2,
        core_heat_capacity: 0.85,
        ..Mismatch::NONE
    };
    let settings = EkfSettings {
        parameter_std: thermal_spread(),
        identify: Identify::Thermal,
        ..Default::default()
    };
    let (r, found) = mpc_ekf_charge(cell, settings);
    let of = |f: Factor| found.iter().find(|(g, _)| *g == f).unwrap().1;
    let (r_in, c_core) = (of(Factor::RIn), of(Factor::CoreHeatCapacity));
    println!(
        "found R_in ×{r_in:.3}, C_c ×{c_core:.3}, C_s ×{:.3}",
        of(Factor::SurfaceHeatCapacity)
    );
    assert!((r_in - 1.2).abs() < 0.1, "R_in factor found {r_in}");
    assert!((c_core - 0.85).abs() < 0.075, "C_c factor found {c_core}");
    // the R_out actuator did move (the excitation this relies on)
    let r_out =
        |f: fn(f64, f64) -> f64, init: f64| r.records.iter().map(|x| x.r_out_k_per_w).fold(init, f);
    assert!(r_out(f64::max, 0.0) - r_out(f64::min, f64::MAX) > 3.0);
}

/// The heat the model misses biases the thermal identification, and carrying the heat's
/// factor (identified with the others) removes that: on a cell with R_f 50 % above the
/// model's (it heats 2–5 % more than the model says) and R_in ×1.2, C_c ×0.85, identifying
/// R_in, C_c, C_s alone takes the extra heat for a lower R_in (measured 1.11) and leaves the
/// core up to 0.9 K above the estimate + 2σ (what the MPC backs off by); with the heat carried
/// (σ 3 %) R_in comes within 0.08 (1.24) and the core within 2σ + 0.2 K of the estimate from
/// 300 s on (measured: 0.19 K inside it).
#[test]
fn carrying_the_heat_keeps_the_thermal_identification_honest() {
    use fastcharge::estimate::{Identify, ParameterStd};
    use fastcharge::mismatch::Mismatch;
    use fastcharge::model::Factor;
    let cell = Mismatch {
        film_resistance: 1.5,
        r_in: 1.2,
        core_heat_capacity: 0.85,
        ..Mismatch::NONE
    };
    let run = |heat: f64| {
        let settings = EkfSettings {
            parameter_std: ParameterStd {
                heat,
                ..thermal_spread()
            },
            identify: Identify::Thermal,
            ..Default::default()
        };
        let (r, found) = mpc_ekf_charge(cell, settings);
        let r_in = found.iter().find(|(f, _)| *f == Factor::RIn).unwrap().1;
        // the core's worst excess over its estimate plus 2σ from 300 s on (what the MPC's
        // back-off does not cover)
        assert!(r.records.last().unwrap().time_s > 500.0);
        let excess = r
            .records
            .iter()
            .filter(|x| x.time_s >= 300.0)
            .map(|x| {
                x.outputs.core_temperature_k
                    - x.estimate.core_temperature_k
                    - 2.0 * x.estimate.core_temperature_std_k
            })
            .fold(f64::MIN, f64::max);
        (r_in, excess, found)
    };
    let (r_in_alone, excess_alone, _) = run(0.0);
    let (r_in, excess, found) = run(0.03);
    println!("alone: R_in ×{r_in_alone:.3}, core above its estimate + 2σ by up to {excess_alone:.2} K; with the heat: {found:?}, {excess:.2} K");
    assert!(excess_alone > 0.5, "{excess_alone}");
    // alone, R_in is read low (the extra heat taken for a faster core-to-surface flow)
    assert!(r_in_alone < 1.15, "{r_in_alone}");
    assert!((r_in - 1.2).abs() < 0.08, "{r_in}");
    // the extra heat is found (the plant heats 2–5 % more than the model)
    let heat = found.iter().find(|(f, _)| *f == Factor::Heat).unwrap().1;
    assert!(heat > 1.005 && heat < 1.1, "{heat}");
    assert!(excess < 0.2, "{excess}");
}

/// The film resistance from the voltage (`Identify::ThermalFilm`): on a cell whose R_f is 20 %
/// above the model's, the charge's current steps move U by I ΔR where the SOC cannot move,
/// so the filter finds the film (within 0.06 of 1.2) and its φ⁻ follows the plant's: the
/// worst φ⁻ error after 120 s is less than half of what it is when the film is only
/// considered (whose σ covers the error but whose estimate keeps the model's film).
#[test]
fn the_voltage_identifies_the_film_resistance() {
    use fastcharge::estimate::{Identify, ParameterStd};
    use fastcharge::mismatch::Mismatch;
    use fastcharge::model::Factor;
    let cell = Mismatch {
        film_resistance: 1.2,
        ..Mismatch::NONE
    };
    let run = |identify: Identify| {
        let settings = EkfSettings {
            parameter_std: ParameterStd {
                film_resistance: SPREAD_20_PERCENT,
                ..thermal_spread()
            },
            identify,
            ..Default::default()
        };
        let (r, found) = mpc_ekf_charge(cell, settings);
        let phi_error = r
            .records
            .iter()
            .filter(|x| x.time_s >= 120.0)
            .map(|x| (x.estimate.anode_potential_v - x.outputs.anode_potential_v).abs())
            .fold(0.0, f64::max);
        let film = found
            .iter()
            .find(|(f, _)| *f == Factor::FilmResistance)
            .map(|f| f.1);
        (phi_error, film)
    };
    let (identified, film) = run(Identify::ThermalFilm);
    let (considered, none) = run(Identify::Thermal);
    println!("φ⁻ error after 120 s: {identified:.5} V identified (R_f ×{film:?}), {considered:.5} V considered");
    assert_eq!(none, None);
    let film = film.unwrap();
    assert!((film - 1.2).abs() < 0.06, "R_f factor found {film}");
    assert!(
        identified < 0.5 * considered,
        "{identified} vs {considered}"
    );
}

/// Consider-covariance analysis (`EkfSettings::analysed`): tracking D_s, k and R_f's spread
/// in the σ leaves the estimate bit for bit what it was (the gain is the filter's own) and
/// widens φ⁻'s σ until it covers the error their mismatch makes. On a cell with R_f ×1.2,
/// k ×0.85 and D_s ×0.9 (1.7, 1.3 and 1.2 of the spreads' σ) under a 10 A charge, the plain
/// filter's φ⁻ error from 120 s on reaches hundreds of its own σ (measured 507); the
/// analysed σ keeps it within 3σ (measured 2.3).
#[test]
fn analysed_parameters_widen_the_sigma_and_leave_the_estimate() {
    use fastcharge::estimate::ParameterStd;
    let p = CellParameters::vtc5a();
    let cell = fastcharge::mismatch::Mismatch {
        film_resistance: 1.2,
        rate_constant: 0.85,
        solid_diffusivity: 0.9,
        ..Default::default()
    };
    let run = |settings: EkfSettings| {
        let mut plant = Stepper::new(
            Model::new(
                cell.apply(&p).unwrap(),
                GridSpec::converged(),
                ThermalMode::TwoNode,
            )
            .unwrap(),
        );
        let mut state = plant.initial_state(0.1, AMB).unwrap();
        let guess = InitialGuess {
            soc: 0.1,
            temperature_k: AMB,
        };
        let model = stepper(GridSpec::converged());
        let mut ekf = Ekf::new(settings, model, guess, &noisy(5)).unwrap();
        let mut s = Sensors::new(noisy(5)).unwrap();
        let mut ctl = Cccv::new(10.0, 4.2, 14.0, plant.clone()).unwrap();
        let bms = Bms {
            sensors: &mut s,
            estimator: &mut ekf,
            controller: &mut ctl,
        };
        run_with(&mut plant, &mut state, bms, &spec(600.0), &mut |_| None).unwrap()
    };
    let plain = run(EkfSettings::default());
    let spread = ParameterStd {
        solid_diffusivity: 0.087,
        rate_constant: 0.115,
        film_resistance: 0.115,
        ..Default::default()
    };
    let analysed = run(EkfSettings {
        analysed: spread,
        ..Default::default()
    });
    // the worst |φ⁻ error| / σ from 120 s on
    let worst = |r: &SimulationResult| {
        r.records
            .iter()
            .filter(|x| x.time_s >= 120.0)
            .map(|x| {
                let e = &x.estimate;
                (e.anode_potential_v - x.outputs.anode_potential_v).abs() / e.anode_potential_std_v
            })
            .fold(0.0, f64::max)
    };
    for (a, b) in plain.records.iter().zip(&analysed.records) {
        assert_eq!(a.estimate.soc, b.estimate.soc, "t = {}", a.time_s);
        assert_eq!(a.estimate.anode_potential_v, b.estimate.anode_potential_v);
        assert!(b.estimate.anode_potential_std_v >= a.estimate.anode_potential_std_v);
    }
    let (wp, wa) = (worst(&plain), worst(&analysed));
    println!("worst φ⁻ error / σ from 120 s: plain {wp:.1}, analysed {wa:.2}");
    assert!(wp > 50.0 && wa < 3.0, "plain {wp}, analysed {wa}");
    // a parameter carried and analysed at once is refused by name
    let both = EkfSettings {
        parameter_std: ParameterStd {
            film_resistance: 0.1,
            ..Default::default()
        },
        analysed: spread,
        ..Default::default()
    };
    assert_eq!(
        both.validate().unwrap_err().field,
        "ekf.analysed.film_resistance"
    );
}
