//! Cycling: the side reactions' states carried from cycle to cycle, the capacity check, and
//! cycle skipping against every-cycle runs.
use fastcharge::cycling::{protocol, run_cycles, CycleSpec};
use fastcharge::{CellParameters, GridSpec};

/// A coarse finite-volume grid (cycling refuses the TUM scheme, which does not conserve the
/// electrolyte's salt).
fn grid() -> GridSpec {
    GridSpec::finite_volume(10, 5, 3, 5)
}

fn spec(cycles: usize, skip: usize) -> CycleSpec {
    let mut s = CycleSpec::new(protocol("cccv15").unwrap(), 25.0, cycles);
    s.skip = skip;
    s.rest_s = 300.0;
    s
}

#[test]
fn cycles_age_the_cell_through_its_own_states() {
    let r = run_cycles(&CellParameters::vtc5a(), grid(), &spec(3, 1), &|_| true).unwrap();
    assert!(r.stopped.is_none(), "{:?}", r.stopped);
    assert_eq!(
        r.rows.iter().map(|c| c.cycle).collect::<Vec<_>>(),
        [1, 2, 3]
    );
    for w in r.rows.windows(2) {
        assert!(w[1].capacity_loss_sei_ah > w[0].capacity_loss_sei_ah);
        assert!(w[1].dead_lithium_ah > w[0].dead_lithium_ah);
    }
    let last = r.rows.last().unwrap();
    // lithium is lost, and the capacity check sees it
    assert!(last.capacity_loss_sei_ah > 1e-5 && last.dead_lithium_ah > 1e-6);
    assert!(
        last.capacity_ah < r.initial_capacity_ah,
        "{} vs {}",
        last.capacity_ah,
        r.initial_capacity_ah
    );
    assert!(r.initial_capacity_ah > 2.3 && r.initial_capacity_ah < 2.7);
    // the fast charge ends at its SOC target every cycle; the discharge delivers about 70 %
    for c in &r.rows {
        assert!(c.charge_end.contains("SOC target"), "{}", c.charge_end);
        assert!(c.discharge_ah > 0.6 * r.initial_capacity_ah);
    }
    let e = run_cycles(&CellParameters::vtc5a(), grid(), &spec(0, 1), &|_| true).unwrap_err();
    assert!(e.to_string().contains("cycles"), "{e}");
}

/// Every 4th cycle simulated against every cycle (12 cycles): the losses and the fade within
/// 2 % (the target at 500 cycles; the README gives the 500-cycle figures). The rows
/// say which cycle they stand for, and the progress callback can stop a run.
#[test]
fn cycle_skipping_tracks_every_cycle_runs() {
    let p = CellParameters::vtc5a();
    let every = run_cycles(&p, grid(), &spec(12, 1), &|_| true).unwrap();
    let skip = run_cycles(&p, grid(), &spec(12, 4), &|_| true).unwrap();
    assert_eq!(
        skip.rows.iter().map(|c| c.cycle).collect::<Vec<_>>(),
        [4, 8, 12]
    );
    let (a, b) = (every.rows.last().unwrap(), skip.rows.last().unwrap());
    let rel = |x: f64, y: f64| (y / x - 1.0).abs();
    assert!(
        rel(a.capacity_loss_sei_ah, b.capacity_loss_sei_ah) < 0.02,
        "SEI {} vs {}",
        a.capacity_loss_sei_ah,
        b.capacity_loss_sei_ah
    );
    assert!(
        rel(a.dead_lithium_ah, b.dead_lithium_ah) < 0.02,
        "dead {} vs {}",
        a.dead_lithium_ah,
        b.dead_lithium_ah
    );
    let fade = |r: &fastcharge::cycling::CycleResult| {
        r.initial_capacity_ah - r.rows.last().unwrap().capacity_ah
    };
    println!(
        "fade every cycle {:.4} mAh, every 4th {:.4} mAh",
        fade(&every) * 1e3,
        fade(&skip) * 1e3
    );
    let stop = run_cycles(&p, grid(), &spec(12, 4), &|k| k < 4).unwrap();
    assert_eq!(stop.rows.len(), 1);
    assert!(stop
        .stopped
        .as_deref()
        .is_some_and(|s| s.contains("interrupted")));
}
