//! The integration suite of haptic, one crate organised by topic.

mod common;

mod checkpoint;
mod cli;
mod conformance;
mod extreme;
mod fuzz_corpus;
mod golden;
mod histogram;
mod joint;
mod mlmf;
mod particle;
mod particle_states;
mod pmf;
mod properties;
mod scenario_format;
mod soak;
