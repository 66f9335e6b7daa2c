//! One plant of the Monte Carlo study again, with its time series: the MPC (RTI) + EKF of
//! issue 10 on sample `i` at an ambient, printed every `every` s — current, R_out, the plant's
//! and the estimate's SOC (with its σ), OCV and φ⁻ (with its σ), the voltage, T_c.
//!
//! `cargo run --release --example montecarlo_trace [sample] [ambient °C] [every s]`
//! (default 0, 20, 10). The environment may set the drawn factors (D_S, K, R_F, CAPACITY,
//! R_IN, C_CORE, C_SURFACE) to see which one moves the estimate.
use fastcharge::closed_loop::{run_with, Bms};
use fastcharge::estimate::{Ekf, Estimate, Estimator, Measurement};
use fastcharge::montecarlo::{Candidate, MonteCarloSpec};
use fastcharge::paper::controller;
use fastcharge::sensors::Sensors;
use fastcharge::{CellParameters, Model, ModelError, Outputs, Stepper, ThermalMode};

/// The EKF, keeping each estimate's outputs and σ.
struct Traced {
    ekf: Ekf,
    kept: Vec<(Outputs, f64)>,
}

impl Estimator for Traced {
    fn name(&self) -> &str {
        "EKF (traced)"
    }
    fn update(&mut self, m: &Measurement) -> Result<&Estimate, ModelError> {
        let e = self.ekf.update(m)?;
        self.kept.push((e.outputs, e.std.soc));
        Ok(e)
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let sample: usize = args.next().map_or(Ok(0), |s| s.parse())?;
    let mut spec = MonteCarloSpec::issue10();
    spec.ambient_c = args.next().map_or(Ok(20.0), |s| s.parse())?;
    let every: f64 = args.next().map_or(Ok(10.0), |s| s.parse())?;
    spec.validate()?;
    let mut draw = spec.draw(sample);
    // the environment may set a drawn factor: D_S, K, R_F, CAPACITY, R_IN, C_CORE, C_SURFACE
    let set = |k: &str, v: &mut f64| {
        if let Some(x) = std::env::var(k).ok().and_then(|s| s.parse().ok()) {
            *v = x
        }
    };
    let d = &mut draw.mismatch;
    set("D_S", &mut d.solid_diffusivity);
    set("K", &mut d.rate_constant);
    set("R_F", &mut d.film_resistance);
    set("CAPACITY", &mut d.capacity);
    set("R_IN", &mut d.r_in);
    set("C_CORE", &mut d.core_heat_capacity);
    set("C_SURFACE", &mut d.surface_heat_capacity);
    let m = &draw.mismatch;
    println!(
        "sample {sample} at {} °C: D_s ×{:.3}, k ×{:.3}, R_f ×{:.3}, capacity ×{:.3}, R_in ×{:.3}, C_c ×{:.3}, C_s ×{:.3}; start {:+.1} % SOC, {:+.2} K",
        spec.ambient_c,
        m.solid_diffusivity,
        m.rate_constant,
        m.film_resistance,
        m.capacity,
        m.r_in,
        m.core_heat_capacity,
        m.surface_heat_capacity,
        100.0 * draw.soc_error,
        draw.temperature_error_k
    );
    let params = CellParameters::vtc5a();
    let mut plant = Stepper::new(Model::new(
        m.apply(&params)?,
        spec.plant_grid,
        ThermalMode::TwoNode,
    )?);
    let model = Stepper::new(Model::new(params, spec.model_grid, ThermalMode::TwoNode)?);
    let mut state = plant.initial_state(spec.soc_start, spec.ambient_c + 273.15)?;
    let sensors = spec.sensors_of(&draw);
    let mut ekf = Traced {
        ekf: Ekf::new(spec.ekf, model.clone(), spec.initial_guess(&draw), &sensors)?,
        kept: Vec::new(),
    };
    // the study's own candidate (its back-off), with the EKF traced here instead of built by
    // `run_candidate`, which keeps only the records
    let candidate = Candidate::parse("mpc-rti+ekf", spec.backoff, spec.ekf)?;
    let mut ctl = controller(&candidate.controller, &model)?;
    let mut sensor = Sensors::new(sensors)?;
    let bms = Bms {
        sensors: &mut sensor,
        estimator: &mut ekf,
        controller: ctl.as_mut(),
    };
    let r = run_with(
        &mut plant,
        &mut state,
        bms,
        &spec.closed_loop(),
        &mut |_| None,
    )?;
    println!(
        "   t s    I A  R_out  SOC %   est %  σ %   OCV V   est V   φ⁻ mV  est mV  σ mV  U V     read V   T_c °C est °C"
    );
    let mut next = 0.0;
    for (rec, (eo, soc_sd)) in r.records.iter().zip(&ekf.kept) {
        if rec.time_s + 1e-9 < next {
            continue;
        }
        next += every;
        let (o, e) = (&rec.outputs, &rec.estimate);
        println!(
            "{:6.0} {:6.2} {:6.2} {:6.2} {:6.2} {:5.2} {:7.4} {:7.4} {:7.1} {:7.1} {:5.1} {:7.4} {:7.4} {:6.2} {:6.2}",
            rec.time_s,
            rec.current_a,
            rec.r_out_k_per_w,
            100.0 * o.soc,
            100.0 * e.soc,
            100.0 * soc_sd,
            o.ocv_v,
            eo.ocv_v,
            1e3 * o.anode_potential_v,
            1e3 * e.anode_potential_v,
            1e3 * e.anode_potential_std_v,
            o.voltage_v,
            e.measured_voltage_v,
            o.core_temperature_k - 273.15,
            e.core_temperature_k - 273.15,
        );
    }
    let s = r.summary();
    println!(
        "charge time {:.0} s, lowest φ⁻ {:.1} mV, hottest core {:.2} °C",
        s.charge_time_s,
        1e3 * s.min_anode_potential_v,
        s.max_core_temperature_k - 273.15
    );
    Ok(())
}
