//! The tests of the `haptic` binary: the workspace's `tests/cli.rs` with the shared helpers of
//! `tests/common`. They live with the integration suite; Cargo gives the path of the binary
//! (`CARGO_BIN_EXE_haptic`) to this package's tests only.

#[allow(dead_code)]
#[path = "../../tests/common/mod.rs"]
mod common;

#[path = "../../tests/cli.rs"]
mod cli;
