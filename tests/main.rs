//! The integration suite of haptic, one crate organised by topic.
//!
//! `cli.rs`, the tests of the `haptic` binary, is compiled by the CLI package's tests
//! (`cli/tests/cli.rs`), the only ones Cargo builds the binary for.

mod common;

mod checkpoint;
mod conformance;
mod extreme;
mod fuzz_corpus;
mod golden;
mod histogram;
mod joint;
mod manifold_rooms;
mod manifold_se2;
mod maps;
mod mlmf;
mod particle;
mod particle_states;
mod pmf;
mod properties;
mod scenario_format;
mod soak;
