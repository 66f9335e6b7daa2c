use fastcharge::cycling::{protocol, run_cycles, CycleSpec};
use fastcharge::{CellParameters, GridSpec};
fn main() {
    for skip in [1, 4] {
        let mut s = CycleSpec::new(protocol("cccv15").unwrap(), 25.0, 12);
        s.skip = skip;
        s.rest_s = 300.0;
        let r = run_cycles(
            &CellParameters::vtc5a(),
            GridSpec::finite_volume(10, 5, 3, 5),
            &s,
            &|_| true,
        )
        .unwrap();
        println!("stopped {:?}", r.stopped);
        for c in &r.rows {
            println!(
                "skip {skip} cycle {} cap {:.4} sei {:.5} dead {:.6} t {}",
                c.cycle,
                c.capacity_ah * 1e3,
                c.capacity_loss_sei_ah * 1e3,
                c.dead_lithium_ah * 1e3,
                c.charge_time_s
            );
        }
    }
}
