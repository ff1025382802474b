#![no_main]
//! Fuzz target: see [`haptic_fuzz::update_api`].
libfuzzer_sys::fuzz_target!(|data: &[u8]| haptic_fuzz::update_api(data));
