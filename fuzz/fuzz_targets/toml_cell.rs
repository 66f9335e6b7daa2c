//! cargo-fuzz target: `fastcharge::fuzzing::toml_cell` (panics on a broken property).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| fastcharge::fuzzing::toml_cell(data));
