#![no_main]
//! Fuzz target: see [`haptic_fuzz::scenario_parse`].
libfuzzer_sys::fuzz_target!(|data: &[u8]| haptic_fuzz::scenario_parse(data));
