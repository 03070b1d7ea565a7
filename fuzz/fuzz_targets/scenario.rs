//! Fuzz target: scenario parsing and validation, then the DS-RMPC design, must never panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    dsmpc::fuzz::scenario_and_design(data);
});
