//! `fastcharge`: command-line front end. Units at the edges: °C for temperatures given on the
//! command line and shown in tables and plots; SI (A, V, K, s) in result files.

/// Writes a line of the report to stdout (see [`emit`]).
macro_rules! say {
    ($($t:tt)*) => {
        $crate::emit(&format!($($t)*))
    };
}

mod cycle_cmd;
mod fit_cmd;
mod montecarlo_cmd;
mod output;
mod paper_cmd;
mod plot;

use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use fastcharge::model::grid::GridSpec;
use fastcharge::profile::Profile;
use fastcharge::sim::{simulate, Protocol, SimulationSpec};
use fastcharge::{CellParameters, Model, Stepper, ThermalMode};
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(
    name = "fastcharge",
    version,
    about = "Degradation-aware fast charging of Li-ion cells: SPMe + two-node thermal model (current > 0 charges; A, V, K, s inside, °C on the command line)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the paper's whole study on the built-in cell (CCCV 6 A / 15 A, PID and MPC at 20, 0
    /// and 35 °C; ageing; β sweep; system characterisation), in parallel; write summary.csv,
    /// summary.md, runs/*.csv and the figures (PNG + SVG) into --out.
    Paper {
        #[command(flatten)]
        cell: CellArgs,
        /// Run the scenarios of this file (the format of `--write-scenarios`) instead of the
        /// paper's; writes the runs, summaries and fig_runs.
        #[arg(long, value_name = "FILE.toml")]
        scenarios: Option<PathBuf>,
        /// Write the paper's scenarios as a scenario file, DIR/paper.toml, and stop.
        #[arg(long, value_name = "DIR")]
        write_scenarios: Option<PathBuf>,
        /// Output directory.
        #[arg(long, default_value = "out/paper")]
        out: PathBuf,
        /// Runs in parallel, 1..=256 (default: one per core). With --jobs 1 the per-step
        /// controller timings are not disturbed by a second run sharing the cores.
        #[arg(long, value_parser = parse_jobs)]
        jobs: Option<usize>,
    },
    /// Simulate a charge (constant current, CCCV or a current profile) and write
    /// timeseries.csv, summary.json and plot.png into --out.
    Simulate(SimulateArgs),
    /// Cycle charging protocols to capacity fade (fast charge, rest, discharge, rest; SEI and
    /// plating carried from cycle to cycle), one protocol per job; write cycles.csv,
    /// summary.md and fig_capacity_fade.png/svg into --out.
    Cycle(CycleArgs),
    /// Monte Carlo robustness: closed loops (controller + estimator) on plants drawn around the
    /// model, seen through noisy sensors from a wrong initial guess; write samples.csv,
    /// summary.csv, summary.md (violation probability with its 95 % interval), timing.md and
    /// fig_mc_*.png/svg into --out. `--shard i/n` runs every n-th sample; `--merge DIR,...`
    /// joins shards into the whole sweep's summary.
    Montecarlo(Box<MontecarloArgs>),
    /// Run every measured charge of the reference data (measured current and surface
    /// temperature as inputs) and write per-case errors (CSV, Markdown) and overlay figures.
    Validate(ValidateArgs),
    /// Run a scenario file (TOML: optional `cell` and `grid`, then `[[scenario]]` runs, each
    /// its ambient, SOC window, ageing and controller with its settings); write runs/*.csv,
    /// summary.csv/md, degradation.csv/md and fig_runs.png/svg into --out.
    Run(RunArgs),
    /// Fit parameters to measured charges (current, voltage, surface temperature; the
    /// chamber at the first surface reading) by Levenberg–Marquardt with exact sensitivities;
    /// write fitted.toml, report.md, report.json and fig_fit_surface_temperature.png/svg (with
    /// an entropic coefficient fitted, fig_fit_entropic.png/svg: the readings of the slow
    /// charges as by a calorimeter beside it).
    Fit(FitArgs),
    /// Write a parameter set as TOML (to edit and load with --cell FILE.toml) or as a BPX file
    /// (JSON, the Battery Parameter eXchange format; load with --cell bpx:FILE.json).
    ExportCell {
        /// The set: a built-in name (vtc5a), a TOML file, pybamm:FILE.json or bpx:FILE.json.
        #[arg(long, default_value = "vtc5a")]
        cell: String,
        /// toml or bpx (default: bpx for an --out ending in .json, else toml).
        #[arg(long)]
        format: Option<String>,
        /// Output file.
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(Args, Clone)]
struct CellArgs {
    /// Cell parameters: a built-in set (vtc5a), a TOML file, a PyBaMM JSON export as
    /// `pybamm:FILE.json` or a BPX file as `bpx:FILE.json` (for both, --soc-start is on the
    /// set's stoichiometry window, 1C its nominal capacity).
    #[arg(long, default_value = "vtc5a")]
    cell: String,
    /// Spatial grid: `tum` (the published TUM finite-difference scheme, Nr 20, Nx 10/5/10),
    /// `converged` (default: finite volumes, surface-refined), `paper` (20 × 20 finite volumes),
    /// or NR,NXN,NXS,NXP interval counts for uniform finite volumes.
    #[arg(long, default_value = "converged")]
    grid: String,
    /// Usable capacity of the fresh cell in A h (scales the electrode thicknesses).
    #[arg(long, allow_negative_numbers = true)]
    capacity_ah: Option<f64>,
    /// Side reactions on the anode: none, sei, plating or sei,plating (default: the set's
    /// own; the built-in vtc5a has none, with O'Kane 2022's kinetics ready).
    #[arg(long, value_parser = parse_side_reactions, value_name = "none|sei|plating|sei,plating")]
    side_reactions: Option<fastcharge::params::SideReactionSet>,
    /// Where the side reactions take their potential across the anode: distributed (the
    /// x-average of the local rates, PyBaMM's SPMe; default), x-average, or separator (worst case).
    #[arg(long, value_parser = parse_side_potential, value_name = "distributed|x-average|separator")]
    side_potential: Option<fastcharge::params::SidePotential>,
}

fn parse_side_reactions(
    s: &str,
) -> std::result::Result<fastcharge::params::SideReactionSet, String> {
    fastcharge::params::SideReactionSet::parse(s)
}

fn parse_side_potential(s: &str) -> std::result::Result<fastcharge::params::SidePotential, String> {
    fastcharge::params::SidePotential::parse(s)
        .ok_or_else(|| format!("value {s:?} (allowed: distributed, x-average, separator)"))
}

#[derive(Args)]
struct SimulateArgs {
    #[command(flatten)]
    cell: CellArgs,
    /// Initial state of charge, fraction 0..1.
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    soc_start: f64,
    /// Ambient (coolant) temperature in °C; the cell starts at it.
    #[arg(long, default_value_t = 20.0, allow_negative_numbers = true)]
    ambient_c: f64,
    /// Outer thermal resistance R_out in K/W (default: the cell's natural convection, its
    /// largest R_out — 14 K/W for the VTC5A, whose forced convection is 4.2; 1/(h A) for a
    /// lumped PyBaMM or BPX cell).
    #[arg(long, allow_negative_numbers = true)]
    r_out: Option<f64>,
    /// Constant current in A (> 0 charges, < 0 discharges).
    #[arg(long, group = "protocol", allow_negative_numbers = true)]
    current: Option<f64>,
    /// CCCV: constant current A until V volts, then constant voltage: `--cccv 6,4.2`.
    #[arg(
        long,
        group = "protocol",
        value_name = "A,V",
        allow_hyphen_values = true
    )]
    cccv: Option<String>,
    /// Current profile CSV (`time_s,current_A[,T_surf_C]`, `#` comments); piecewise linear.
    #[arg(long, group = "protocol", value_name = "FILE.csv")]
    profile: Option<PathBuf>,
    /// A step in PyBaMM's experiment words, repeatable, run in order: "Charge at 6 A until
    /// 4.2 V", "Hold at 4.2 V until C/50", "Rest for 10 minutes", "Discharge at 1C for 30
    /// minutes or until 3 V (10 second period)", "Discharge at 8 W for 5 minutes", "... at
    /// 25oC". The verb gives the direction (the current is > 0 charging).
    #[arg(long, value_name = "STEP", conflicts_with_all = ["current", "cccv", "profile", "until_soc", "until_voltage", "duration", "cv_cutoff_c_rate", "measured_surface_temperature"])]
    experiment: Vec<String>,
    /// Run the experiment's steps this many times (PyBaMM's `[...] * N`).
    #[arg(long, default_value_t = 1, requires = "experiment")]
    repeat: usize,
    /// Take the surface temperature from the profile's T_surf_C column (TUM validation mode).
    #[arg(long)]
    measured_surface_temperature: bool,
    /// Hold the temperature at the ambient (for like-for-like comparisons with isothermal
    /// models).
    #[arg(long, conflicts_with = "measured_surface_temperature")]
    isothermal: bool,
    /// Stop at this SOC (fraction).
    #[arg(long, allow_negative_numbers = true)]
    until_soc: Option<f64>,
    /// Stop at this voltage in V (every protocol; a constant current stops at the cell's
    /// maximum, 4.2 V, when this is not given).
    #[arg(long, allow_negative_numbers = true)]
    until_voltage: Option<f64>,
    /// Stop after this many seconds (default: 48 h, named in the end reason when reached).
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
    /// CCCV: end the CV phase when the current falls below this C-rate (1C = the cell's
    /// nominal capacity in A).
    #[arg(long, default_value_t = 0.05, allow_negative_numbers = true)]
    cv_cutoff_c_rate: f64,
    /// Time-series format: fastcharge (timeseries.csv, our names, SI), bdf (timeseries.csv with
    /// Battery Data Format labels and units) or bdf-parquet (timeseries.parquet, BDF labels).
    #[arg(long, value_enum, default_value = "fastcharge")]
    format: output::SeriesFormat,
    /// Output directory.
    #[arg(long, default_value = "out/simulate")]
    out: PathBuf,
}

#[derive(Args)]
struct CycleArgs {
    #[command(flatten)]
    cell: CellArgs,
    /// Protocols, comma-separated: cccv6, cccv15, pid, mpc, mpc-rti.
    #[arg(long, default_value = "cccv6,cccv15,pid,mpc", value_delimiter = ',')]
    controller: Vec<String>,
    /// Cycles to cover, 1..=100000.
    #[arg(long, default_value_t = 100)]
    cycles: usize,
    /// Simulate every SKIP-th cycle and hold its ageing across the others (1: every cycle;
    /// the error of 10 against every cycle is measured in the README).
    #[arg(long, default_value_t = 1)]
    skip: usize,
    /// Ambient (coolant) temperature in °C.
    #[arg(long, default_value_t = 25.0, allow_negative_numbers = true)]
    ambient_c: f64,
    /// Fast-charge SOC window, fractions.
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    soc_low: f64,
    #[arg(long, default_value_t = 0.8, allow_negative_numbers = true)]
    soc_high: f64,
    /// Rest after the charge and after the discharge, minutes.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    rest_min: f64,
    /// Discharge C-rate (1C = the nominal capacity in A).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    discharge_c_rate: f64,
    /// C-rate of the capacity check (CCCV to the upper limit, discharge to the lower).
    #[arg(long, default_value_t = 1.0 / 3.0, allow_negative_numbers = true)]
    check_c_rate: f64,
    /// Protocols in parallel, 1..=256 (default: one per core).
    #[arg(long, value_parser = parse_jobs)]
    jobs: Option<usize>,
    /// Output directory.
    #[arg(long, default_value = "out/cycle")]
    out: PathBuf,
}

#[derive(Args)]
struct MontecarloArgs {
    #[command(flatten)]
    cell: CellArgs,
    /// Closed loops, comma-separated: mpc+ekf, mpc+open-loop, pid+ekf, pid+open-loop, and
    /// mpc+oracle / pid+oracle (knows the plant: its parameters and true state; what the drawn
    /// plants themselves cost that controller, without an estimator's price); mpc-rti+… is the
    /// MPC with one QP per control step (real-time iteration) instead of the SQP.
    #[arg(long, default_value = "mpc-rti+ekf,mpc-rti+open-loop,pid+open-loop")]
    controller: String,
    /// Plants to draw, 1..=10000000.
    #[arg(long, default_value_t = 1000)]
    samples: usize,
    /// Seed of the draws (sample i always draws the same plant, sensors and start).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Run every n-th sample from the i-th (0 ≤ i < n); merge the shards with --merge.
    #[arg(long, value_name = "i/n")]
    shard: Option<String>,
    /// Shard directories to merge (comma-separated) instead of running. A merge takes the
    /// shards' own settings (their spec.json): a run setting given beside it is refused.
    #[arg(long, value_delimiter = ',', value_name = "DIR,...", conflicts_with_all = [
        "controller", "samples", "seed", "shard", "ambient_c", "soc_start", "soc_target",
        "mismatch", "sigma_voltage_v", "sigma_temperature_k", "sigma_current_a",
        "current_offset_a", "sample_period_s", "initial_soc_error", "initial_temperature_error_k",
        "backoff_sigmas", "voltage_margin_v", "anode_potential_margin_v",
        "core_temperature_margin_k", "core_temperature_relative", "voltage_sigmas",
        "anode_potential_sigmas", "core_temperature_sigmas", "consider", "identify", "analyse",
        "heat_std", "model_grid", "estimator_grid",
    ])]
    merge: Vec<PathBuf>,
    /// Ambient (coolant) temperature in °C.
    #[arg(long, default_value_t = 20.0, allow_negative_numbers = true)]
    ambient_c: f64,
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    soc_start: f64,
    #[arg(long, default_value_t = 0.8, allow_negative_numbers = true)]
    soc_target: f64,
    /// Half-widths of the uniform mismatch draws, name=width,... over the defaults
    /// (solid_diffusivity=0.15, rate_constant=0.2, film_resistance=0.2, capacity=0.03, r_in=0.2,
    /// core_heat_capacity=0.2, surface_heat_capacity=0.2, ocv_shift_v=0), or `none`.
    #[arg(long, default_value = "")]
    mismatch: String,
    /// Sensor noise (1σ): voltage in V, surface temperature in K, current in A; the current
    /// sensor's offset in A; the sample period in s.
    #[arg(long, default_value_t = 0.002, allow_negative_numbers = true)]
    sigma_voltage_v: f64,
    #[arg(long, default_value_t = 0.2, allow_negative_numbers = true)]
    sigma_temperature_k: f64,
    #[arg(long, default_value_t = 0.01, allow_negative_numbers = true)]
    sigma_current_a: f64,
    #[arg(long, default_value_t = 0.02, allow_negative_numbers = true)]
    current_offset_a: f64,
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    sample_period_s: f64,
    /// Half-widths of the estimator's initial errors: SOC (fraction) and temperature (K).
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    initial_soc_error: f64,
    #[arg(long, default_value_t = 3.0, allow_negative_numbers = true)]
    initial_temperature_error_k: f64,
    /// MPC back-off: multiples of the estimate's σ, fixed margins (V below 4.2 V, V above
    /// φ⁻_lim, K below T_c,lim) and the fraction of T_c − T_s taken off T_c,lim.
    #[arg(long, default_value_t = 2.5, allow_negative_numbers = true)]
    backoff_sigmas: f64,
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    voltage_margin_v: f64,
    #[arg(long, default_value_t = 0.004, allow_negative_numbers = true)]
    anode_potential_margin_v: f64,
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    core_temperature_margin_k: f64,
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    core_temperature_relative: f64,
    /// Multiple of the voltage's σ taken off U_lim, within [0, 10] (default --backoff-sigmas).
    #[arg(long, allow_negative_numbers = true)]
    voltage_sigmas: Option<f64>,
    /// Multiple of φ⁻'s σ added to φ⁻_lim, within [0, 10] (default --backoff-sigmas).
    #[arg(long, allow_negative_numbers = true)]
    anode_potential_sigmas: Option<f64>,
    /// Multiple of the core temperature's σ taken off T_c,lim, within [0, 10] (default 2.25:
    /// the study's measured choice with --backoff-sigmas 2.5 and a 4 mV φ⁻ margin, README).
    #[arg(long, allow_negative_numbers = true)]
    core_temperature_sigmas: Option<f64>,
    /// Parameter spreads the EKF carries as considered states (their σ from --mismatch):
    /// thermal (R_in, C_c, C_s: the core is not measured), thermal+film (and R_f), all, or
    /// none.
    #[arg(
        long,
        default_value = "thermal",
        value_name = "thermal|thermal+film|all|none"
    )]
    consider: String,
    /// Parameter spreads the EKF's σ tracks without carrying them (consider-covariance
    /// analysis: the estimate is unchanged, the outputs' σ and so the MPC's back-off include
    /// what the spread does to it): none, or electrochemical (D_s, k and R_f, their σ from
    /// --mismatch; a carried one is refused).
    #[arg(long, default_value = "none", value_name = "none|electrochemical")]
    analyse: String,
    /// Carried thermal parameters the EKF identifies from the surface temperature (corrected as
    /// states; the MPC predicts with them) instead of only considering: none, r_in, thermal
    /// (R_in, C_c, C_s and, with --heat-std > 0, the model's heat jointly), thermal+film (and
    /// R_f from the voltage). Each needs what it identifies carried: --consider thermal,
    /// thermal+film or all, with a nonzero --mismatch.
    #[arg(
        long,
        default_value = "thermal",
        value_name = "none|r_in|thermal|thermal+film"
    )]
    identify: String,
    /// 1σ of the relative error of the EKF model's heat, carried (considered, or identified
    /// with --identify thermal) beside the thermal parameters; 0: not carried.
    #[arg(long, default_value_t = 0.03, allow_negative_numbers = true)]
    heat_std: f64,
    /// Grid of the controller's and estimator's model (the plant runs --grid).
    #[arg(long, default_value = "converged")]
    model_grid: String,
    /// The estimator's own grid (a reduced-state filter, coarser than --model-grid: e.g.
    /// 8,4,3,4), its estimate carried onto --model-grid for the controller by a state map that
    /// keeps the lithium and the salt; finite volumes only. Default: --model-grid.
    #[arg(long)]
    estimator_grid: Option<String>,
    /// Plants in parallel, 1..=256 (default: one per core).
    #[arg(long, value_parser = parse_jobs)]
    jobs: Option<usize>,
    /// Output directory.
    #[arg(long, default_value = "out/montecarlo")]
    out: PathBuf,
}

#[derive(Args)]
struct ValidateArgs {
    /// Reference data directory (holds vtc5a-measured/ and tum-model/); default
    /// $FASTCHARGE_REFERENCE, else ../shared/reference.
    #[arg(long)]
    reference: Option<PathBuf>,
    /// Grid for the second column of errors (the TUM scheme is always run too).
    #[arg(long, default_value = "converged")]
    grid: String,
    /// Cell to validate: vtc5a or a TOML file (a `fastcharge fit` result); the comparison
    /// with the published TUM model's own output always runs the built-in set.
    #[arg(long, default_value = "vtc5a")]
    cell: String,
    /// The test chamber's outer thermal resistance, K/W (default: the cell's natural
    /// convection, R_out max; `fastcharge fit` reports a fitted one).
    #[arg(long, allow_negative_numbers = true)]
    chamber_r_out: Option<f64>,
    /// Output directory.
    #[arg(long, default_value = "out/validate")]
    out: PathBuf,
}

#[derive(Args)]
struct RunArgs {
    /// The scenario file.
    file: PathBuf,
    /// Cell (a built-in name or a TOML file); wins over the file's `cell` (default vtc5a).
    #[arg(long)]
    cell: Option<String>,
    /// Grid; wins over the file's `grid` (default converged).
    #[arg(long)]
    grid: Option<String>,
    /// Runs in parallel, 1..=256 (default: one per core).
    #[arg(long, value_parser = parse_jobs)]
    jobs: Option<usize>,
    /// Output directory.
    #[arg(long, default_value = "out/run")]
    out: PathBuf,
}

/// Reads a scenario file, naming it in every error.
fn read_scenarios(path: &Path) -> Result<fastcharge::paper::ScenarioFile> {
    let text = fastcharge::error::read_input_file(path)
        .with_context(|| format!("reading {}", path.display()))?;
    Ok(fastcharge::paper::ScenarioFile::parse(
        &text,
        &path.display().to_string(),
    )?)
}

fn run_run(a: RunArgs) -> Result<()> {
    let f = read_scenarios(&a.file)?;
    // a cell file named in the scenario file is relative to it
    let cell = match (&a.cell, &f.cell) {
        (Some(c), _) => c.clone(),
        (None, Some(c)) => relative_cell(c, a.file.parent()),
        (None, None) => "vtc5a".into(),
    };
    let grid = a
        .grid
        .clone()
        .or(f.grid.clone())
        .unwrap_or_else(|| "converged".into());
    let params = load_cell(&CellArgs {
        cell,
        grid: grid.clone(),
        capacity_ah: None,
        side_reactions: None,
        side_potential: None,
    })?;
    paper_cmd::run_scenarios(&params, parse_grid(&grid)?, &f.scenarios, &a.out, a.jobs)
}

fn run_paper_cmd(
    cell: &CellArgs,
    scenarios: Option<&Path>,
    write: Option<&Path>,
    out: &Path,
    jobs: Option<usize>,
) -> Result<()> {
    if let Some(dir) = write {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let p = dir.join("paper.toml");
        output::write_atomic(&p, fastcharge::paper::BUILTIN_SCENARIOS.as_bytes())?;
        say!(
            "wrote {} ({} scenarios)",
            p.display(),
            fastcharge::paper::scenarios().len()
        );
        return Ok(());
    }
    let p = load_cell(cell)?;
    let grid = parse_grid(&cell.grid)?;
    match scenarios {
        Some(f) => paper_cmd::run_scenarios(&p, grid, &read_scenarios(f)?.scenarios, out, jobs),
        None => paper_cmd::run_paper(&p, grid, out, jobs),
    }
}

#[derive(Args)]
struct FitArgs {
    #[command(flatten)]
    cell: CellArgs,
    /// Measured charges: directories of *.csv files or files, comma-separated (default
    /// $FASTCHARGE_REFERENCE/vtc5a-measured, else ../shared/reference/vtc5a-measured).
    #[arg(long, value_delimiter = ',')]
    data: Vec<PathBuf>,
    /// What to fit: thermal (r_in, c_core, c_surface, r_out_chamber), electrochemical (d_s_neg,
    /// d_s_pos, k_neg, k_pos, r_film, d_e, kappa and ocv_offset, in V, within ±50 mV), all (every
    /// name here but d_s and k, which the per-electrode ones cover, the entropic and the
    /// hysteresis ones and alpha), or
    /// names, comma-separated (also d_s and k: both electrodes at once; r_contact, a contact
    /// resistance in Ω within [0, 50 mΩ], which the voltage cannot tell from r_film), balancing
    /// (window_neg, window_pos: shifts of each electrode's stoichiometry window, within ±0.05),
    /// arrhenius (ea_k_neg, ea_k_pos, ea_d_s_neg, ea_d_s_pos, ea_electrolyte: multipliers on
    /// the activation energies, within [0.1, 4]: the temperature dependence), entropic
    /// (entropic_low, entropic_high: the OCV's ∂U/∂T in mV/K at 0 and 100 % SOC, within
    /// ±1 mV/K; entropic_25, entropic_50: its departures from the line between at 25 and
    /// 50 % SOC, mV/K; piecewise linear in the positive stoichiometry, in V/K in fitted.toml: the reversible
    /// heat and the OCV's move with temperature; for a cell without an entropic change of its
    /// own, with a modelled or split surface), hysteresis (hysteresis_ref, the OCV
    /// hysteresis' H_ref in V, the cell's within [0, 0.1 V]; hysteresis_slope, its ∂H/∂T in
    /// mV/K within ±1, added to the cell's: the voltage's move with temperature that is
    /// dissipated, not reversible heat; H(T) is held at ≥ 0), or alpha (a multiplier on the
    /// charge-transfer coefficient α of both electrodes, within [0.5, 1.6]: the Tafel slope
    /// RT/αF; by name).
    #[arg(long, default_value = "thermal")]
    params: String,
    /// Train on one charge in this many (spread over C-rate and temperature: the charges
    /// whose C-rate and temperature ranks sum to a multiple of it), test on the rest; 1
    /// trains on all, and one above the largest rank sum (12 on the VTC5A's 6 × 8 grid)
    /// trains on the lowest C-rate at the coldest temperature alone.
    #[arg(long, default_value_t = 4)]
    train_every: usize,
    /// Residual weights `v=W,t=W`: per mV of voltage and per K of surface temperature
    /// (default v=0.1,t=1: 10 mV weigh as 1 K; the voltage carries the core temperature).
    #[arg(long)]
    weights: Option<String>,
    /// Residuals from this time on, s.
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    from_s: f64,
    /// Residual evaluations of the solver, rounded up to a multiple of the parameter count
    /// plus one (MINPACK's patience: 60 for 17 parameters allows 72).
    #[arg(long, default_value_t = 60)]
    max_evaluations: usize,
    /// The surface temperature: `modelled` (the two-node model on the measured current and
    /// the chamber; default), `measured` (an input, as TUM's model takes it: a voltage fit
    /// of the electrochemistry, weights v=1,t=0) or `split` (each channel as it is
    /// validated: the voltage on a run with the measured surface as input, the surface
    /// temperature on the two-node run; two runs per charge).
    #[arg(long, value_parser = fastcharge::fit::Surface::NAMES, default_value = "modelled")]
    surface: String,
    /// After the fit, calibrate the test chamber by its temperature: the fitted cell held, one
    /// chamber R_out per chamber temperature fitted on that temperature's training charges,
    /// and its held-out charges scored with it (report.md's last table; a modelled or split
    /// surface).
    #[arg(long)]
    chamber_by_temperature: bool,
    /// Threads, 1..=256 (default: one per core).
    #[arg(long, value_parser = parse_jobs)]
    jobs: Option<usize>,
    /// Output directory.
    #[arg(long, default_value = "out/fit")]
    out: PathBuf,
}

fn run_validate(a: ValidateArgs) -> Result<()> {
    let g = parse_grid(&a.grid)?;
    let cell = load_cell(&CellArgs {
        cell: a.cell.clone(),
        grid: a.grid.clone(),
        capacity_ah: None,
        side_reactions: None,
        side_potential: None,
    })?;
    if let Some(r) = a.chamber_r_out {
        fastcharge::error::in_range("chamber-r-out", r, 1e-3, 1e4).map_err(|e| anyhow!("--{e}"))?;
    }
    output::run_validate(a.reference.as_deref(), &g, &a.out, &cell, a.chamber_r_out)
}

fn run_fit(a: FitArgs) -> Result<()> {
    let cell = load_cell(&a.cell)?;
    let grid = parse_grid(&a.cell.grid)?;
    let data = if a.data.is_empty() {
        vec![
            fastcharge::reference::reference_dir(Path::new("../shared/reference"))
                .join("vtc5a-measured"),
        ]
    } else {
        a.data.clone()
    };
    let o = fit_cmd::FitOptions {
        params: a.params.clone(),
        train_every: a.train_every,
        weights: a.weights.clone(),
        from_s: a.from_s,
        max_evaluations: a.max_evaluations,
        jobs: a.jobs,
        surface: fastcharge::fit::Surface::parse(&a.surface)?,
        chamber_by_temperature: a.chamber_by_temperature,
    };
    fit_cmd::run(&cell, grid, &data, &o, &a.out)
}

fn main() {
    let cli = Cli::parse();
    let r = match cli.command {
        Command::Paper {
            cell,
            scenarios,
            write_scenarios,
            out,
            jobs,
        } => run_paper_cmd(
            &cell,
            scenarios.as_deref(),
            write_scenarios.as_deref(),
            &out,
            jobs,
        ),
        Command::Run(a) => run_run(a),
        Command::Simulate(a) => run_simulate(a),
        Command::Cycle(a) => run_cycle(a),
        Command::Montecarlo(a) => run_montecarlo(*a),
        Command::Validate(a) => run_validate(a),
        Command::Fit(a) => run_fit(a),
        Command::ExportCell { cell, format, out } => export_cell(&cell, format.as_deref(), &out),
    };
    if let Err(e) = r {
        fail(e);
    }
}

/// Writes `text` and a newline to stdout. The results are already on disk when a command
/// reports: a closed pipe (`| head`) ends the report quietly; any other write error (a full
/// disk) is named and exits 2. (`println!` panics on both.)
pub fn emit(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    if let Err(e) = writeln!(out, "{text}").and_then(|_| out.flush()) {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        eprintln!("error: writing the report to stdout: {e}");
        std::process::exit(2);
    }
}

fn fail(e: anyhow::Error) -> ! {
    eprintln!("error: {}", error_chain(&e));
    std::process::exit(2)
}

/// The error and its causes, each once: a cause whose text its parent already shows (an I/O
/// error a library error names in its own message) is not repeated.
fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !out.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
    }
    out
}

/// Parses `--jobs`: a count in 1..=256, refused by value and range (a huge count spawned
/// thousands of threads).
fn parse_jobs(s: &str) -> std::result::Result<usize, String> {
    let n: i64 = s.trim().parse().unwrap_or(i64::MAX);
    fastcharge::error::count_in_range("jobs", n, 1, 256)
        .map_err(|_| format!("value {s} (allowed: integers in [1, 256])"))
}

/// Parses `--grid` (see [`GridSpec::parse`]).
pub fn parse_grid(s: &str) -> Result<GridSpec> {
    GridSpec::parse(s).map_err(|e| anyhow!("--{e}"))
}

/// Reads a cell given as a built-in name, a TOML file, `pybamm:FILE.json` or `bpx:FILE.json`.
fn read_cell(spec: &str) -> Result<CellParameters> {
    if let Some(p) = CellParameters::builtin(spec) {
        return Ok(p);
    }
    if let Some(f) = spec.strip_prefix("pybamm:") {
        return Ok(fastcharge::params::pybamm::load_pybamm(Path::new(f))?);
    }
    if let Some(f) = spec.strip_prefix("bpx:") {
        return Ok(fastcharge::params::bpx::load_bpx(Path::new(f))?);
    }
    let path = Path::new(spec);
    if !path.exists() {
        bail!("--cell: value {spec:?} is neither a built-in set (vtc5a) nor an existing file (TOML; pybamm:FILE.json or bpx:FILE.json for the JSON formats)");
    }
    if path
        .extension()
        .is_some_and(|x| x.eq_ignore_ascii_case("json"))
    {
        bail!(
            "--cell: value {spec:?} is a JSON file; give a BPX file as bpx:{spec}, a PyBaMM export as pybamm:{spec} (a fastcharge parameter set is TOML)"
        );
    }
    Ok(CellParameters::load(path)?)
}

/// A cell spec named in a file, with its path taken relative to that file's directory.
fn relative_cell(spec: &str, dir: Option<&Path>) -> String {
    if CellParameters::builtin(spec).is_some() {
        return spec.to_string();
    }
    let (prefix, file) = match spec.split_once(':') {
        Some((p @ ("pybamm" | "bpx"), f)) => (format!("{p}:"), f),
        _ => (String::new(), spec),
    };
    let path = dir
        .map(|d| d.join(file))
        .unwrap_or_else(|| PathBuf::from(file));
    format!("{prefix}{}", path.display())
}

/// Loads `--cell`.
fn load_cell(a: &CellArgs) -> Result<CellParameters> {
    let mut p = read_cell(&a.cell)?;
    if let Some(c) = a.capacity_ah {
        p.capacity.capacity_ah = c;
        p.validate().map_err(|e| anyhow!("--capacity-ah: {e}"))?;
    }
    if let Some(s) = a.side_reactions {
        p.side_reactions.enabled = s;
    }
    if let Some(z) = a.side_potential {
        p.side_reactions.potential = z;
    }
    Ok(p)
}

fn run_simulate(a: SimulateArgs) -> Result<()> {
    if !a.experiment.is_empty() {
        return run_experiment(&a);
    }
    if a.repeat != 1 {
        bail!(
            "--repeat: value {} (allowed: only with --experiment)",
            a.repeat
        );
    }
    let params = load_cell(&a.cell)?;
    let grid = parse_grid(&a.cell.grid)?;
    let mode = if a.measured_surface_temperature {
        ThermalMode::MeasuredSurface
    } else if a.isothermal {
        ThermalMode::Isothermal
    } else {
        ThermalMode::TwoNode
    };
    let protocol = if let Some(i) = a.current {
        Protocol::ConstantCurrent { current_a: i }
    } else if let Some(s) = &a.cccv {
        let v: Vec<f64> = s
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| {
                anyhow!("--cccv: value {s:?} (allowed: CURRENT_A,VOLTAGE_V, e.g. 6,4.2)")
            })?;
        if v.len() != 2 {
            bail!("--cccv: value {s:?} (allowed: two numbers CURRENT_A,VOLTAGE_V)");
        }
        Protocol::Cccv {
            current_a: v[0],
            voltage_v: v[1],
        }
    } else if let Some(p) = &a.profile {
        let prof = Profile::load(p)?;
        if a.measured_surface_temperature && prof.surface_temperature_k.is_none() {
            bail!(
                "--measured-surface-temperature: profile {} has no T_surf_C column",
                p.display()
            );
        }
        Protocol::Profile(prof)
    } else {
        bail!("one of --current A, --cccv A,V or --profile FILE.csv is required");
    };
    if a.measured_surface_temperature && !matches!(protocol, Protocol::Profile(_)) {
        bail!("--measured-surface-temperature needs --profile with a T_surf_C column");
    }
    use fastcharge::model::{AMBIENT_MAX_C, AMBIENT_MIN_C};
    fastcharge::error::in_range("--ambient-c", a.ambient_c, AMBIENT_MIN_C, AMBIENT_MAX_C)?;
    let ambient_k = a.ambient_c + 273.15;
    let mut spec = SimulationSpec::new(protocol);
    spec.soc_start = a.soc_start;
    spec.ambient_k = ambient_k;
    spec.r_out_k_per_w = a.r_out.unwrap_or(params.thermal.r_out_max_k_per_w);
    spec.until_soc = a.until_soc;
    spec.until_voltage_v = a.until_voltage;
    spec.duration_s = a.duration;
    spec.cv_cutoff_c_rate = a.cv_cutoff_c_rate;
    if let Protocol::Profile(p) = &spec.protocol {
        if let Some(ts) = &p.surface_temperature_k {
            if a.measured_surface_temperature {
                spec.initial_temperature_k = Some(ts[0]);
            }
        }
    }
    let model = Model::new(params, grid, mode)?;
    let mut stepper = Stepper::new(model);
    let t0 = std::time::Instant::now();
    let res = simulate(&mut stepper, &spec)
        .and_then(|r| r.checked())
        .context("nothing written")?;
    let wall = t0.elapsed().as_secs_f64();
    output::write_simulation_as(&a.out, &res, &stepper.model, wall, &[], a.format, None)?;
    let s = res.summary();
    let ageing = if stepper.model.params.side_reactions.enabled.any() {
        format!(
            "; lithium lost: SEI {:.3} mAh, plating {:.3} mAh (plated {:.3} mAh left), min φ⁻ at the separator {:.1} mV",
            s.capacity_loss_sei_ah * 1e3,
            s.capacity_loss_plating_ah * 1e3,
            s.plated_lithium_end_ah * 1e3,
            s.min_anode_potential_separator_v * 1e3
        )
    } else {
        String::new()
    };
    say!(
        "{}: {:.0} s ({:.2} min), SOC {:.1} → {:.1} %, max U {:.4} V, min φ⁻ {:.1} mV, max T_core {:.2} °C{ageing}; wall {:.1} ms\nwrote {}/{}, summary.json, plot.png",
        s.end_reason_text,
        s.charge_time_s,
        s.charge_time_s / 60.0,
        s.soc_start * 100.0,
        s.soc_end * 100.0,
        s.max_voltage_v,
        s.min_anode_potential_v * 1e3,
        s.max_core_temperature_k - 273.15,
        wall * 1e3,
        a.out.display(),
        series_file(a.format)
    );
    Ok(())
}

/// `simulate --experiment …`: the steps in order from `--soc-start`; timeseries.csv (one
/// table, times from the start), steps.csv (each step's span and end), summary.json, plot.png.
fn run_experiment(a: &SimulateArgs) -> Result<()> {
    use fastcharge::experiment::{combined, record_steps, run, Conditions, Experiment};
    let params = load_cell(&a.cell)?;
    let grid = parse_grid(&a.cell.grid)?;
    fastcharge::error::count_in_range(
        "repeat",
        i64::try_from(a.repeat).unwrap_or(i64::MAX),
        1,
        100_000,
    )
    .map_err(|e| anyhow!("--{e}"))?;
    let ex = Experiment::parse(&a.experiment)
        .map_err(|e| anyhow!("--{e}"))?
        .repeated(a.repeat);
    use fastcharge::model::{AMBIENT_MAX_C, AMBIENT_MIN_C};
    fastcharge::error::in_range("--ambient-c", a.ambient_c, AMBIENT_MIN_C, AMBIENT_MAX_C)?;
    fastcharge::error::in_range("--soc-start", a.soc_start, 0.0, 1.0)?;
    let ambient_k = a.ambient_c + 273.15;
    let mode = if a.isothermal {
        ThermalMode::Isothermal
    } else {
        ThermalMode::TwoNode
    };
    let mut stepper = Stepper::new(Model::new(params, grid, mode)?);
    let mut state = stepper.initial_state(a.soc_start, ambient_k)?;
    let env = Conditions {
        ambient_k,
        r_out_k_per_w: a
            .r_out
            .unwrap_or(stepper.model.params.thermal.r_out_max_k_per_w),
        dt_s: 1.0,
    };
    let t0 = std::time::Instant::now();
    let steps = run(&mut stepper, &mut state, &ex, &env).context("nothing written")?;
    let wall = t0.elapsed().as_secs_f64();
    let res = combined(&steps).ok_or_else(|| anyhow!("the experiment has no step"))?;
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "step",
        "text",
        "start_s",
        "end_s",
        "end_reason",
        "voltage_end_v",
        "current_end_a",
        "soc_end",
    ])?;
    let mut table = String::new();
    for (k, s) in steps.iter().enumerate() {
        let last = s.result.records.last();
        let end = s.start_s + last.map_or(0.0, |r| r.time_s);
        let y = last
            .map(|r| (r.outputs.voltage_v, r.current_a, r.outputs.soc))
            .unwrap_or_default();
        w.write_record([
            k.to_string(),
            s.text.clone(),
            format!("{}", s.start_s),
            format!("{end}"),
            s.result.end.to_string(),
            format!("{}", y.0),
            format!("{}", y.1),
            format!("{}", y.2),
        ])?;
        table.push_str(&format!(
            "  {k}: {:<44} {:>8.0} → {:>8.0} s  {} (U {:.4} V, I {:.3} A, SOC {:.1} %)\n",
            s.text,
            s.start_s,
            end,
            s.result.end,
            y.0,
            y.1,
            y.2 * 100.0
        ));
    }
    let steps_csv = w.into_inner().map_err(|e| anyhow!("{e}"))?;
    let of_record = record_steps(&steps);
    output::write_simulation_as(
        &a.out,
        &res,
        &stepper.model,
        wall,
        &[("steps.csv", &steps_csv)],
        a.format,
        Some(&of_record),
    )?;
    say!(
        "{} steps; wall {:.1} ms\n{}wrote {}/{}, steps.csv, summary.json, plot.png",
        steps.len(),
        wall * 1e3,
        table,
        a.out.display(),
        series_file(a.format)
    );
    Ok(())
}

fn series_file(f: output::SeriesFormat) -> &'static str {
    match f {
        output::SeriesFormat::BdfParquet => "timeseries.parquet",
        _ => "timeseries.csv",
    }
}

fn run_cycle(a: CycleArgs) -> Result<()> {
    let params = load_cell(&a.cell)?;
    let grid = parse_grid(&a.cell.grid)?;
    let mut spec = fastcharge::cycling::CycleSpec::new(
        fastcharge::cycling::protocol("cccv6")?,
        a.ambient_c,
        a.cycles,
    );
    spec.skip = a.skip;
    spec.soc_low = a.soc_low;
    spec.soc_high = a.soc_high;
    spec.rest_s = a.rest_min * 60.0;
    spec.discharge_c_rate = a.discharge_c_rate;
    spec.check_c_rate = a.check_c_rate;
    // the flag, else the set's own when it enables any, else SEI and plating
    spec.side_reactions = a.cell.side_reactions;
    fastcharge::error::in_range("--rest-min", a.rest_min, 0.0, 1440.0)?;
    spec.validate()
        .map_err(|e| anyhow!("--{}", e.to_string().replace('_', "-")))?;
    cycle_cmd::run_cycle(&params, grid, &a.controller, &spec, &a.out, a.jobs)
}

fn run_montecarlo(a: MontecarloArgs) -> Result<()> {
    use fastcharge::montecarlo::Shard;
    let params = load_cell(&a.cell)?;
    if !a.merge.is_empty() {
        // clap refuses a run setting beside --merge (conflicts_with_all)
        return montecarlo_cmd::merge(&a.merge, &params, &a.cell.cell, &a.out);
    }
    let shard = match &a.shard {
        Some(s) => Shard::parse(s).map_err(montecarlo_flag)?,
        None => Shard::ALL,
    };
    let spec = montecarlo_spec(&a)?;
    montecarlo_cmd::run(&spec, shard, &params, &a.cell.cell, &a.out, a.jobs)
}

/// The study the flags describe: issue 10's ([`MonteCarloSpec::issue10`]) with each flag's
/// value in place (a flag left out is the study's default: `montecarlo_flags_default_to_the_study`).
fn montecarlo_spec(a: &MontecarloArgs) -> Result<fastcharge::montecarlo::MonteCarloSpec> {
    let mut spec = fastcharge::montecarlo::MonteCarloSpec::issue10();
    let study = spec.backoff;
    spec.candidates = a
        .controller
        .split(',')
        .map(|c| c.trim().to_string())
        .collect();
    if spec.candidates.iter().any(String::is_empty) {
        return Err(montecarlo_flag(fastcharge::Invalid::new(
            "controller",
            format!("{:?} (an empty entry)", a.controller),
            "candidates separated by single commas, e.g. mpc+ekf,pid+open-loop",
        )));
    }
    spec.samples = a.samples;
    spec.seed = a.seed;
    spec.ambient_c = a.ambient_c;
    spec.soc_start = a.soc_start;
    spec.soc_target = a.soc_target;
    if !a.mismatch.trim().is_empty() {
        spec.mismatch =
            fastcharge::mismatch::MismatchRanges::parse(&a.mismatch).map_err(montecarlo_flag)?;
    }
    let ch = |sigma: f64, bias: f64| fastcharge::sensors::Channel {
        sigma,
        bias,
        quantum: 0.0,
    };
    spec.sensors.voltage = ch(a.sigma_voltage_v, 0.0);
    spec.sensors.surface_temperature = ch(a.sigma_temperature_k, 0.0);
    spec.sensors.current = ch(a.sigma_current_a, a.current_offset_a);
    spec.sensors.sample_period_s = a.sample_period_s;
    spec.initial_soc_error = a.initial_soc_error;
    spec.initial_temperature_error_k = a.initial_temperature_error_k;
    spec.backoff = fastcharge::control::mpc::Backoff {
        sigmas: a.backoff_sigmas,
        voltage_margin_v: a.voltage_margin_v,
        anode_potential_margin_v: a.anode_potential_margin_v,
        core_temperature_margin_k: a.core_temperature_margin_k,
        core_temperature_relative: a.core_temperature_relative,
        voltage_sigmas: a.voltage_sigmas.or(study.voltage_sigmas),
        anode_potential_sigmas: a.anode_potential_sigmas.or(study.anode_potential_sigmas),
        core_temperature_sigmas: a.core_temperature_sigmas.or(study.core_temperature_sigmas),
    };
    let spread = fastcharge::estimate::ParameterStd::of_uniform(&spec.mismatch);
    spec.ekf.parameter_std = match a.consider.as_str() {
        "thermal" => spread.thermal(),
        "thermal+film" => fastcharge::estimate::ParameterStd {
            film_resistance: spread.film_resistance,
            ..spread.thermal()
        },
        "all" => spread,
        "none" => Default::default(),
        v => bail!("--consider: value {v:?} (allowed: thermal, thermal+film, all, none)"),
    };
    spec.ekf.analysed = match a.analyse.as_str() {
        "none" => Default::default(),
        "electrochemical" => fastcharge::estimate::ParameterStd {
            solid_diffusivity: spread.solid_diffusivity,
            rate_constant: spread.rate_constant,
            film_resistance: spread.film_resistance,
            ..Default::default()
        },
        v => bail!("--analyse: value {v:?} (allowed: none, electrochemical)"),
    };
    spec.ekf.parameter_std.heat = a.heat_std;
    spec.ekf.identify = fastcharge::estimate::Identify::parse(&a.identify)
        .map_err(|e| anyhow!("--identify: value {} (allowed: {})", e.value, e.allowed))?;
    spec.plant_grid = parse_grid(&a.cell.grid)?;
    spec.model_grid = parse_grid(&a.model_grid)
        .map_err(|e| anyhow!("{}", e.to_string().replace("--grid", "--model-grid")))?;
    spec.estimator_grid = match &a.estimator_grid {
        Some(g) => Some(
            parse_grid(g)
                .map_err(|e| anyhow!("{}", e.to_string().replace("--grid", "--estimator-grid")))?,
        )
        // the model's own grid is no estimator grid (and merges with shards run without it)
        .filter(|g| *g != spec.model_grid),
        None => None,
    };
    spec.validate().map_err(montecarlo_flag)?;
    Ok(spec)
}

/// A Monte Carlo setting's refusal under the flag that sets it (the value and what is allowed
/// unchanged): `sensors.voltage.sigma` → `--sigma-voltage-v`, `mismatch.r_in` →
/// `--mismatch (r_in)`, `model_grid.*` → `--model-grid (…)`, others by name.
fn montecarlo_flag(e: fastcharge::Invalid) -> anyhow::Error {
    let f = e.field.as_str();
    let named = [
        ("sensors.voltage.sigma", "sigma-voltage-v"),
        ("sensors.surface_temperature.sigma", "sigma-temperature-k"),
        ("sensors.current.sigma", "sigma-current-a"),
        ("sensors.current.bias", "current-offset-a"),
        ("sensors.sample_period_s", "sample-period-s"),
        ("mpc.backoff.sigmas", "backoff-sigmas"),
        ("ekf.parameter_std.heat", "heat-std"),
    ];
    if f == "ekf.identify" {
        // what is missing is a flag's doing, not the library's parameter_std
        return anyhow!(
            "--identify: value {} (allowed: none, or the parameters it identifies carried: --consider thermal, thermal+film or all, with a nonzero --mismatch r_in, core_heat_capacity, surface_heat_capacity and, for the film, film_resistance)",
            e.value.split(' ').next().unwrap_or_default()
        );
    }
    let flag = if let Some((_, n)) = named.iter().find(|(k, _)| *k == f) {
        n.to_string()
    } else if let Some(rest) = f.strip_prefix("mpc.backoff.") {
        rest.replace('_', "-")
    } else if let Some(rest) = f.strip_prefix("ekf.analysed.") {
        format!("analyse ({rest}: carried by --consider)")
    } else if let Some(rest) = f.strip_prefix("mismatch.") {
        format!("mismatch ({rest})")
    } else if let Some(rest) = f.strip_prefix("model_grid.") {
        format!("model-grid ({rest})")
    } else if let Some(rest) = f.strip_prefix("estimator_grid.") {
        format!("estimator-grid ({rest})")
    } else if let Some(rest) = f.strip_prefix("plant_grid.") {
        format!("grid ({rest})")
    } else {
        f.replace('_', "-")
    };
    anyhow!("--{flag}: value {} (allowed: {})", e.value, e.allowed)
}

fn export_cell(spec: &str, format: Option<&str>, out: &Path) -> Result<()> {
    let json = out
        .extension()
        .is_some_and(|x| x.eq_ignore_ascii_case("json"));
    let bpx = match format {
        Some("bpx") => true,
        Some("toml") => false,
        None => json,
        Some(f) => bail!("--format: value {f:?} (allowed: toml, bpx)"),
    };
    let p = read_cell(spec)?;
    let text = if bpx {
        fastcharge::params::bpx::to_bpx_json(&p)? + "\n"
    } else {
        p.to_toml_string()?
    };
    output::write_atomic(out, text.as_bytes())?;
    say!("wrote {}", out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `fastcharge montecarlo` with no flag runs issue 10's study as the library defines it:
    /// the flags' defaults and `MonteCarloSpec::issue10` cannot drift apart.
    #[test]
    fn montecarlo_flags_default_to_the_study() {
        let cli = Cli::try_parse_from(["fastcharge", "montecarlo"]).unwrap();
        let Command::Montecarlo(a) = cli.command else {
            panic!("not the montecarlo command")
        };
        let from_flags = serde_json::to_value(montecarlo_spec(&a).unwrap()).unwrap();
        let study =
            serde_json::to_value(fastcharge::montecarlo::MonteCarloSpec::issue10()).unwrap();
        assert_eq!(from_flags, study);
    }
}
