//! # haptic-particle
//!
//! SIR and regularised particle filters over continuous 2D states, with multinomial,
//! stratified, systematic and residual resampling (thesis, chapter 3).
//!
//! **Status: not yet implemented.** This crate holds no filter yet.
//!
//! ```
//! // The trait family the particle filter will implement:
//! use haptic_core::{BayesFilter, Belief};
//! fn _accepts_any_filter<F: BayesFilter + Belief>(_f: &F) {}
//! ```
