//! Capacity fade over cycles for one protocol, printed per simulated cycle.
//! `cargo run --release --example cycle_fade -- [cccv6|cccv15|pid|mpc|mpc-rti] [CYCLES] [SKIP] [AMBIENT_C]`
use fastcharge::cycling::{protocol, run_cycles, CycleSpec};
use fastcharge::{CellParameters, GridSpec};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let name = a.first().map_or("cccv6", |s| s.as_str());
    let cycles = a.get(1).map_or(Ok(20), |s| s.parse())?;
    let skip = a.get(2).map_or(Ok(1), |s| s.parse())?;
    let ambient_c = a.get(3).map_or(Ok(25.0), |s| s.parse())?;
    let mut spec = CycleSpec::new(protocol(name)?, ambient_c, cycles);
    spec.skip = skip;
    let t0 = std::time::Instant::now();
    let r = run_cycles(
        &CellParameters::vtc5a(),
        GridSpec::converged(),
        &spec,
        &|_| true,
    )?;
    println!("fresh capacity {:.3} mAh", r.initial_capacity_ah * 1e3);
    println!("cycle capacity_mAh discharge_mAh SEI_mAh plating_mAh dead_mAh charge_s");
    for c in &r.rows {
        println!(
            "{:5} {:9.3} {:9.3} {:8.4} {:8.4} {:8.5} {:6.0}",
            c.cycle,
            c.capacity_ah * 1e3,
            c.discharge_ah * 1e3,
            c.capacity_loss_sei_ah * 1e3,
            c.capacity_loss_plating_ah * 1e3,
            c.dead_lithium_ah * 1e3,
            c.charge_time_s
        );
    }
    if let Some(s) = &r.stopped {
        println!("stopped: {s}");
    }
    println!("wall {:.2} s", t0.elapsed().as_secs_f64());
    Ok(())
}
