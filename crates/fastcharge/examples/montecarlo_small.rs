//! A small Monte Carlo sweep (issue 10's study on N plants, default 20) printed as Markdown,
//! with the wall time. `cargo run --release --example montecarlo_small [N] [model-grid]`
//!
//! Tuning runs change the study's settings from the environment: MC_SIGMAS, MC_PHI_MARGIN_V,
//! MC_TC_MARGIN_K, MC_U_MARGIN_V, MC_TC_REL, MC_U_SIGMAS, MC_PHI_SIGMAS, MC_TC_SIGMAS (the back-off), MC_CONSIDER (1: every drawn
//! parameter's spread, 2: the thermal ones), MC_IDENTIFY (none, r_in, thermal, thermal+film), MC_HEAT_STD
//! (σ of the EKF model's heat), MC_FILM_STD (σ of R_f, carried), MC_CANDIDATES (a comma
//! list), MC_ESTIMATOR_GRID (the filter's own grid: a reduced-state filter), MC_AMBIENT_C,
//! MC_U_MODEL_STD (the EKF's voltage model-error floor, V), MC_SOC_STD (its initial SOC σ),
//! MC_ANALYSE (1: the EKF's σ tracks D_s, k and R_f's spread, consider-covariance analysis).
use fastcharge::montecarlo::{
    nominal_mpc_time_s, run_sample, summarise, summary_md, MonteCarloSpec,
};
use fastcharge::{CellParameters, GridSpec};
use rayon::prelude::*;

fn main() {
    let mut args = std::env::args().skip(1);
    let mut spec = MonteCarloSpec::issue10();
    spec.samples = args.next().map(|n| n.parse().unwrap()).unwrap_or(20);
    if let Some(g) = args.next() {
        spec.model_grid = GridSpec::parse(&g).unwrap();
    }
    // back-off margins and candidates from the environment (tuning runs)
    let env = |k: &str, d: f64| std::env::var(k).ok().map_or(d, |v| v.parse().unwrap());
    let opt = |k: &str| std::env::var(k).ok().map(|v| v.parse::<f64>().unwrap());
    let b = spec.backoff;
    let backoff = fastcharge::control::mpc::Backoff {
        sigmas: env("MC_SIGMAS", b.sigmas),
        anode_potential_margin_v: env("MC_PHI_MARGIN_V", b.anode_potential_margin_v),
        core_temperature_margin_k: env("MC_TC_MARGIN_K", b.core_temperature_margin_k),
        voltage_margin_v: env("MC_U_MARGIN_V", b.voltage_margin_v),
        core_temperature_relative: env("MC_TC_REL", b.core_temperature_relative),
        voltage_sigmas: opt("MC_U_SIGMAS").or(b.voltage_sigmas),
        anode_potential_sigmas: opt("MC_PHI_SIGMAS").or(b.anode_potential_sigmas),
        core_temperature_sigmas: opt("MC_TC_SIGMAS").or(b.core_temperature_sigmas),
    };
    spec.backoff = backoff;
    if env("MC_CONSIDER", 0.0) > 0.0 {
        spec.ekf.parameter_std = fastcharge::estimate::ParameterStd::of_uniform(&spec.mismatch);
        if env("MC_CONSIDER", 0.0) > 1.5 {
            // thermal parameters only
            let p = &mut spec.ekf.parameter_std;
            (p.solid_diffusivity, p.rate_constant, p.film_resistance) = (0.0, 0.0, 0.0);
        }
    }
    if let Ok(i) = std::env::var("MC_IDENTIFY") {
        spec.ekf.identify = fastcharge::estimate::Identify::parse(&i).unwrap();
    }
    spec.ekf.parameter_std.heat = env("MC_HEAT_STD", spec.ekf.parameter_std.heat);
    spec.ekf.parameter_std.film_resistance =
        env("MC_FILM_STD", spec.ekf.parameter_std.film_resistance);
    spec.ambient_c = env("MC_AMBIENT_C", spec.ambient_c);
    if env("MC_ANALYSE", 0.0) > 0.0 {
        // D_s, k, R_f's spread tracked in the σ, not in the gain
        let u = fastcharge::estimate::ParameterStd::of_uniform(&spec.mismatch);
        spec.ekf.analysed = fastcharge::estimate::ParameterStd {
            solid_diffusivity: u.solid_diffusivity,
            rate_constant: u.rate_constant,
            film_resistance: u.film_resistance,
            ..Default::default()
        };
    }
    spec.ekf.voltage_model_std_v = env("MC_U_MODEL_STD", spec.ekf.voltage_model_std_v);
    spec.ekf.initial_soc_std = env("MC_SOC_STD", spec.ekf.initial_soc_std);
    if let Ok(g) = std::env::var("MC_ESTIMATOR_GRID") {
        spec.estimator_grid = Some(GridSpec::parse(&g).unwrap());
    }
    if let Ok(c) = std::env::var("MC_CANDIDATES") {
        spec.candidates = c.split(',').map(str::to_string).collect();
    }
    let p = CellParameters::vtc5a();
    let t0 = std::time::Instant::now();
    let nominal = nominal_mpc_time_s(&spec, &p).unwrap();
    let rows: Vec<_> = (0..spec.samples)
        .into_par_iter()
        .flat_map(|i| run_sample(&spec, &p, spec.draw(i)).unwrap())
        .collect();
    let s = summarise(&spec, nominal, &rows);
    print!("{}", summary_md(&spec, &s));
    for r in rows.iter().filter(|r| !r.failure.is_empty()) {
        println!("sample {} {}: {}", r.draw.index, r.candidate, r.failure);
    }
    for c in &spec.candidates {
        let mut med: Vec<f64> = rows
            .iter()
            .filter(|r| &r.candidate == c)
            .map(|r| r.controller_ms_median + r.estimator_ms_median)
            .collect();
        med.sort_by(f64::total_cmp);
        let max = rows
            .iter()
            .filter(|r| &r.candidate == c)
            .map(|r| r.controller_ms_max + r.estimator_ms_max)
            .fold(0.0, f64::max);
        println!(
            "{}: controller+estimator per step median of medians {:.3} ms, max {:.2} ms",
            c,
            med[med.len() / 2],
            max
        );
    }
    println!("wall {:.1} s", t0.elapsed().as_secs_f64());
}
