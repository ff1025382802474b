//! The integration suite of haptic, one crate organised by topic.

mod common;

mod cli;
mod golden;
mod histogram;
mod joint;
mod mlmf;
mod properties;
mod scenario_format;
