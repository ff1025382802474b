#![no_main]
//! Fuzz target: see [`haptic_fuzz::replay`].
libfuzzer_sys::fuzz_target!(|data: &[u8]| haptic_fuzz::replay(data));
