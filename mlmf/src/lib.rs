//! # haptic-mlmf
//!
//! The Measurement Likelihood Memory Filter: SLAM over an agent and many objects under
//! negative information, with the exact marginals of the joint histogram in space linear in the
//! number of objects.
//!
//! **Status: not yet implemented.** Until it is, `haptic_histogram::JointHistogram` gives the
//! same marginals on small grids.
//!
//! ```
//! // The trait family the MLMF will implement:
//! use haptic_core::{BayesFilter, SlamBelief};
//! fn _accepts_any_slam_filter<F: BayesFilter + SlamBelief>(_f: &F) {}
//! ```
