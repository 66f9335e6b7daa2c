//! cargo-fuzz target: `fastcharge::fuzzing::bpx_json` (panics on a broken property).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| fastcharge::fuzzing::bpx_json(data));
