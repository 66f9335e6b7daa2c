//! The stable fuzz engine for long runs where no nightly toolchain is at hand (with one, use
//! `cargo fuzz`): seeded mutations of the committed corpus, each input run under
//! `catch_unwind`; a crash is written to `fuzz/artifacts/TARGET/` and counted, the slowest input
//! is reported (a hang shows as one that never returns: the run is watched by `timeout`).
//!
//! `cargo run --release -p fastcharge --example fuzz_stable -- TARGET INPUTS [SEED]`
//! prints one JSON line: target, inputs, crashes, slowest input in ms, wall time;
//! `… -- TARGET --input FILE…` runs and times given inputs (a fuzzer's artifacts).
use fastcharge::fuzzing::{mutate, TARGETS};
use std::path::PathBuf;

/// An input slower than this is written to `fuzz/artifacts/TARGET/slow-*` (libFuzzer's
/// `-timeout=10` calls 10 s a hang; this keeps what comes near it).
const SLOW_MS: f64 = 1000.0;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map(String::as_str).unwrap_or("scenario");
    let inputs: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(10_000);
    let seed: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1);
    let Some((_, target)) = TARGETS.iter().find(|(n, _)| *n == name) else {
        eprintln!(
            "target: value {name:?} (allowed: toml_cell, profile_csv, pybamm_json, scenario)"
        );
        std::process::exit(2);
    };
    // `fuzz_stable TARGET --input FILE...`: run these inputs once each and time them
    if args.get(2).map(String::as_str) == Some("--input") {
        for f in &args[3..] {
            let data = std::fs::read(f).expect("input file");
            let t = std::time::Instant::now();
            target(&data);
            println!("{f}: {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
        }
        return;
    }
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fuzz");
    let mut corpus: Vec<Vec<u8>> = std::fs::read_dir(root.join("corpus").join(name))
        .expect("corpus directory")
        .filter_map(|e| e.ok())
        .map(|e| std::fs::read(e.path()).expect("corpus file"))
        .collect();
    corpus.sort();
    std::panic::set_hook(Box::new(|_| {}));
    let t0 = std::time::Instant::now();
    let (mut crashes, mut slowest_ms) = (0u64, 0.0f64);
    for k in 0..inputs {
        let base = &corpus[(k % corpus.len() as u64) as usize];
        // a mutation of a mutation now and then reaches further from the corpus
        let mut input = mutate(base, seed.wrapping_mul(1_000_003).wrapping_add(k));
        if k % 3 == 0 {
            input = mutate(&input, k.rotate_left(17) ^ seed);
        }
        let t = std::time::Instant::now();
        if std::panic::catch_unwind(|| target(&input)).is_err() {
            crashes += 1;
            let dir = root.join("artifacts").join(name);
            std::fs::create_dir_all(&dir).ok();
            std::fs::write(dir.join(format!("crash-{seed}-{k}")), &input).ok();
        }
        let ms = t.elapsed().as_secs_f64() * 1e3;
        if ms > SLOW_MS {
            let dir = root.join("artifacts").join(name);
            std::fs::create_dir_all(&dir).ok();
            std::fs::write(dir.join(format!("slow-{seed}-{k}")), &input).ok();
        }
        slowest_ms = slowest_ms.max(ms);
    }
    println!(
        "{{\"target\": \"{name}\", \"inputs\": {inputs}, \"seed\": {seed}, \"crashes\": {crashes}, \"slowest_input_ms\": {slowest_ms:.1}, \"wall_s\": {:.1}}}",
        t0.elapsed().as_secs_f64()
    );
}
