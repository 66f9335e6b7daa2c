//! A short seeded fuzz run of every target inside CI (the stable engine): each corpus input,
//! then seeded mutations of them. The long runs (≥ 10⁶ inputs per target) are outside CI:
//! `cargo fuzz run TARGET` on nightly, or `cargo run --release --example fuzz_stable`.
use fastcharge::fuzzing::{mutate, TARGETS};
use std::path::PathBuf;

fn corpus(target: &str) -> Vec<Vec<u8>> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fuzz/corpus")
        .join(target);
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .collect();
    files.sort();
    files.iter().map(|p| std::fs::read(p).unwrap()).collect()
}

#[test]
fn every_target_survives_its_corpus_and_seeded_mutations() {
    for (name, target) in TARGETS {
        let seeds = corpus(name);
        assert!(!seeds.is_empty(), "{name}: empty corpus");
        let mut n = 0;
        for s in &seeds {
            target(s);
            n += 1;
        }
        for k in 0..150u64 {
            let base = &seeds[k as usize % seeds.len()];
            target(&mutate(base, k ^ 0x5eed));
            n += 1;
        }
        println!("{name}: {n} inputs, 0 crashes");
    }
}
