//! One plant of the Monte Carlo study again, with its time series: the MPC (RTI) + EKF of
//! issue 10 on sample `i` at an ambient, printed every `every` s — current, R_out, the plant's
//! and the estimate's SOC (with its σ), OCV and φ⁻ (with its σ), the voltage, T_c.
//!
//! `cargo run --release --example montecarlo_trace [sample] [ambient °C] [every s]`
//! (default 0, 20, 10). The environment may set the drawn factors (D_S, K, R_F, CAPACITY,
//! R_IN, C_CORE, C_SURFACE) to see which one moves the estimate.
use fastcharge::closed_loop::{run_with, Bms};
use fastcharge::control::{Action, ControlInfo, Controller};
use fastcharge::estimate::{Ekf, Estimate, Estimator, Measurement};
use fastcharge::model::Factor;
use fastcharge::montecarlo::{Candidate, MonteCarloSpec};
use fastcharge::paper::controller;
use fastcharge::sensors::Sensors;
use fastcharge::{CellParameters, Model, ModelError, Outputs, Stepper, ThermalMode};

/// The EKF, keeping each estimate's outputs and σ.
struct Traced {
    ekf: Ekf,
    /// Per update: outputs, σ(SOC), σ(T_c) in K, identified (R_in, C_c) factors.
    kept: Vec<(Outputs, f64, f64, [f64; 2])>,
}

impl Estimator for Traced {
    fn name(&self) -> &str {
        "EKF (traced)"
    }
    fn update(&mut self, m: &Measurement) -> Result<&Estimate, ModelError> {
        let e = self.ekf.update(m)?;
        let factor = |f: Factor| {
            e.identified
                .iter()
                .find(|(g, _)| *g == f)
                .map_or(1.0, |(_, v)| *v)
        };
        let thermal = [factor(Factor::RIn), factor(Factor::CoreHeatCapacity)];
        self.kept
            .push((e.outputs, e.std.soc, e.std.core_temperature_k, thermal));
        Ok(e)
    }
}

/// A controller whose R_out is overridden over a window of time.
struct Probed {
    inner: Box<dyn Controller>,
    probe: Option<[f64; 3]>,
}

impl Controller for Probed {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn control(&mut self, e: &Estimate, dt_s: f64) -> Result<(Action, ControlInfo), ModelError> {
        let (mut a, info) = self.inner.control(e, dt_s)?;
        if let Some([t0, t1, r]) = self.probe {
            if (t0..t1).contains(&e.time_s) {
                a.r_out_k_per_w = r;
            }
        }
        Ok((a, info))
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
    let ctl = controller(&candidate.controller, &model)?;
    // PROBE="t0,t1,r_out": R_out held at r_out K/W over [t0, t1) s whatever the MPC asks (an
    // excitation of the thermal network for the filter)
    let probe: Option<[f64; 3]> = std::env::var("PROBE").ok().map(|v| {
        let p: Vec<f64> = v.split(',').map(|x| x.parse().unwrap()).collect();
        [p[0], p[1], p[2]]
    });
    let mut probed = Probed { inner: ctl, probe };
    let ctl = &mut probed;
    let mut sensor = Sensors::new(sensors)?;
    let bms = Bms {
        sensors: &mut sensor,
        estimator: &mut ekf,
        controller: ctl,
    };
    let r = run_with(
        &mut plant,
        &mut state,
        bms,
        &spec.closed_loop(),
        &mut |_| None,
    )?;
    println!(
        "   t s    I A  R_out  SOC %   est %  σ %   OCV V   est V   φ⁻ mV  est mV  σ mV  U V     read V   T_c °C est °C  σ K  R_in C_c"
    );
    let mut next = 0.0;
    for (rec, (eo, soc_sd, tc_sd, thermal)) in r.records.iter().zip(&ekf.kept) {
        if rec.time_s + 1e-9 < next {
            continue;
        }
        next += every;
        let (o, e) = (&rec.outputs, &rec.estimate);
        println!(
            "{:6.0} {:6.2} {:6.2} {:6.2} {:6.2} {:5.2} {:7.4} {:7.4} {:7.1} {:7.1} {:5.1} {:7.4} {:7.4} {:6.2} {:6.2} {:4.2} {:4.2} {:4.2}",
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
            tc_sd,
            thermal[0],
            thermal[1],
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
