//! # haptic-policy
//!
//! Search policies driven by beliefs: belief compression to (MAP, entropy), Gaussian mixture
//! policies learned from demonstrations, Gaussian mixture regression, greedy and
//! coastal-navigation planners, and value-weighted EM (thesis, chapters 3 and 4).
//!
//! **Status: not yet implemented.** This crate holds no policy yet.
//!
//! ```
//! // Policies will read beliefs only through the query trait:
//! use haptic_core::Belief;
//! fn _reads_any_belief<const D: usize, B: Belief<D>>(_b: &B) {}
//! ```
