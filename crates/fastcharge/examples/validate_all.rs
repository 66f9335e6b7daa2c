//! Runs every measured charge in the reference directory with a grid; prints RMSEs.
use fastcharge::reference::{reference_dir, validate_measured};
use fastcharge::GridSpec;
fn main() {
    let dir = reference_dir(std::path::Path::new("../shared/reference")).join("vtc5a-measured");
    let grid = match std::env::args().nth(1).as_deref() {
        Some("tum") => GridSpec::tum(),
        _ => GridSpec::converged(),
    };
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("US"))
        .collect();
    files.sort();
    let t0 = std::time::Instant::now();
    for f in files {
        match validate_measured(&f, grid) {
            Ok(r) => println!(
                "{:28} C{} {:4}°C rmse {:6.2} mV max {:6.1} mV end {:+6.0} s",
                r.case,
                r.c_rate,
                r.ambient_c,
                r.rmse_v * 1e3,
                r.max_error_v * 1e3,
                r.end_time_error_s
            ),
            Err(e) => println!("{}: ERROR {e}", f.display()),
        }
    }
    println!("wall {:.2} s", t0.elapsed().as_secs_f64());
}
