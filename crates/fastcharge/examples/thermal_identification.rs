//! How the EKF's thermal identification follows one Monte Carlo plant: the MPC + EKF of issue
//! 10's study on sample `i`, printed every `every` s — current, R_out, the plant's and the
//! estimate's core temperature, the estimate's σ and the identified factors against the drawn.
//!
//! `cargo run --release --example thermal_identification [sample] [identify] [model-grid] [every]`
//! (identify: none, r_in, thermal; default sample 27, thermal, 10,5,3,5, 30 s). The study's
//! EKF and back-off; the environment may change the draw and the filter: HEAT_STD (σ of the
//! heat's factor the EKF carries; the study's 0.03 by default), R_IN, C_CORE, C_SURFACE, R_F, K, D_S (factors), SOC_ERR
//! (the estimator's initial SOC error), KEEP (a comma list of d_s, k, r_f, capacity: the
//! electrochemical factors kept as drawn, the others set to 1).
use fastcharge::closed_loop::{run_with, Bms};
use fastcharge::estimate::{Ekf, Estimate, Estimator, Identify, Measurement};
use fastcharge::model::Factor;
use fastcharge::montecarlo::MonteCarloSpec;
use fastcharge::paper::{controller, ControllerSpec};
use fastcharge::sensors::Sensors;
use fastcharge::{CellParameters, GridSpec, Model, ModelError, Stepper, ThermalMode};

/// What the EKF identified at each estimate, and its model's heat (W) there.
struct Traced {
    ekf: Ekf,
    identified: Vec<(Vec<(Factor, f64)>, f64)>,
}

impl Estimator for Traced {
    fn name(&self) -> &str {
        "EKF (traced)"
    }
    fn update(&mut self, m: &Measurement) -> Result<&Estimate, ModelError> {
        let e = self.ekf.update(m)?;
        self.identified
            .push((e.identified.clone(), e.outputs.heat_w));
        Ok(e)
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let sample: usize = args.next().map_or(Ok(27), |s| s.parse())?;
    let identify = Identify::parse(&args.next().unwrap_or_else(|| "thermal".into()))?;
    let grid = GridSpec::parse(&args.next().unwrap_or_else(|| "10,5,3,5".into()))?;
    let every: f64 = args.next().map_or(Ok(30.0), |s| s.parse())?;
    let mut spec = MonteCarloSpec::issue10();
    spec.ekf.identify = identify;
    spec.ekf.parameter_std.heat = std::env::var("HEAT_STD")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(spec.ekf.parameter_std.heat);
    let params = CellParameters::vtc5a();
    let mut draw = spec.draw(sample);
    if let Ok(keep) = std::env::var("KEEP") {
        // the drawn thermal mismatch and only the electrochemical factors named in KEEP
        let m = &mut draw.mismatch;
        let k = |n: &str, v: &mut f64| {
            if !keep.split(',').any(|x| x == n) {
                *v = 1.0
            }
        };
        k("d_s", &mut m.solid_diffusivity);
        k("k", &mut m.rate_constant);
        k("r_f", &mut m.film_resistance);
        k("capacity", &mut m.capacity);
    }
    let set = |k: &str, v: &mut f64| {
        if let Some(x) = std::env::var(k).ok().and_then(|s| s.parse().ok()) {
            *v = x
        }
    };
    set("R_IN", &mut draw.mismatch.r_in);
    set("C_CORE", &mut draw.mismatch.core_heat_capacity);
    set("C_SURFACE", &mut draw.mismatch.surface_heat_capacity);
    set("R_F", &mut draw.mismatch.film_resistance);
    set("SOC_ERR", &mut draw.soc_error);
    set("K", &mut draw.mismatch.rate_constant);
    set("D_S", &mut draw.mismatch.solid_diffusivity);
    let m = &draw.mismatch;
    println!(
        "D_s ×{:.3}, k ×{:.3}, R_f ×{:.3}, capacity ×{:.3}",
        m.solid_diffusivity, m.rate_constant, m.film_resistance, m.capacity
    );
    println!(
        "sample {sample}: R_in ×{:.3}, C_c ×{:.3}, C_s ×{:.3}; start {:+.1} % SOC, {:+.2} K",
        m.r_in,
        m.core_heat_capacity,
        m.surface_heat_capacity,
        100.0 * draw.soc_error,
        draw.temperature_error_k
    );
    let mut plant = Stepper::new(Model::new(
        m.apply(&params)?,
        spec.plant_grid,
        ThermalMode::TwoNode,
    )?);
    let model = Stepper::new(Model::new(params, grid, ThermalMode::TwoNode)?);
    let mut state = plant.initial_state(spec.soc_start, spec.ambient_c + 273.15)?;
    let sensors = spec.sensors_of(&draw);
    let mut ekf = Traced {
        ekf: Ekf::new(spec.ekf, model.clone(), spec.initial_guess(&draw), &sensors)?,
        identified: Vec::new(),
    };
    let mpc = fastcharge::control::mpc::MpcSettings {
        backoff: spec.backoff,
        ..Default::default()
    };
    let mut ctl = controller(&ControllerSpec::Mpc(mpc), &model)?;
    let mut sensor = Sensors::new(sensors)?;
    let cl = spec.closed_loop();
    let bms = Bms {
        sensors: &mut sensor,
        estimator: &mut ekf,
        controller: ctl.as_mut(),
    };
    let r = run_with(&mut plant, &mut state, bms, &cl, &mut |_| None)?;
    println!(
        "   t s    I A  R_out   T_c °C  est °C   err K   σ K  heat W (model's)  T_s read − true, K  identified"
    );
    let mut next = 0.0;
    for (rec, (id, heat)) in r.records.iter().zip(ekf.identified.iter()) {
        let (t, e) = (rec.time_s, &rec.estimate);
        if t + 1e-9 < next {
            continue;
        }
        let (tc, sd) = (e.core_temperature_k, e.core_temperature_std_k);
        next += every;
        let tc_true = rec.outputs.core_temperature_k;
        let ids: Vec<String> = id
            .iter()
            .map(|(f, v)| format!("{} {v:.3}", f.name()))
            .collect();
        println!(
            "{t:6.0} {:6.2} {:6.2} {:8.2} {:7.2} {:+7.2} {:5.2} {:5.2} ({:5.2}) {:+7.2}   {}",
            rec.current_a,
            rec.r_out_k_per_w,
            tc_true - 273.15,
            tc - 273.15,
            tc - tc_true,
            sd,
            rec.outputs.heat_w,
            heat,
            e.measured_surface_temperature_k - rec.outputs.surface_temperature_k,
            ids.join(", ")
        );
    }
    let worst = r
        .records
        .iter()
        .map(|x| x.outputs.core_temperature_k - 273.15)
        .fold(f64::MIN, f64::max);
    println!(
        "charge time {:.0} s, hottest core {worst:.2} °C",
        r.summary().charge_time_s
    );
    Ok(())
}
