//! # haptic-pmf
//!
//! The point-mass filter of haptic: a grid belief whose motion update is a sub-cell shift by a
//! measured continuous displacement followed by a Gaussian kernel whose covariance grows with
//! the displacement (thesis, chapter 4).
//!
//! **Status: not yet implemented.** This crate holds no filter yet; until it does, use
//! `haptic_histogram::HistogramFilter` for grid localisation with whole-cell moves.
//!
//! ```
//! // The trait family the point-mass filter will implement:
//! use haptic_core::{BayesFilter, Belief};
//! fn _accepts_any_filter<F: BayesFilter + Belief>(_f: &F) {}
//! ```
