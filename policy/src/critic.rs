//! The critic and the actor update of the actor-critic search policy (thesis, section 4.5):
//! a value function of the compressed belief learned by fitted policy evaluation
//! (algorithm 4.1) with locally weighted regression (eq. 4.3-4.4) as the function
//! approximator, temporal-difference errors (eq. 4.8) and the Q-EM update of a Gaussian
//! mixture policy (appendix, eq. 4.19-4.22).
//!
//! ```
//! use haptic_policy::critic::{FittedPolicyEvaluation, Transitions};
//!
//! // A chain 0..5 with the goal at 0: every step moves one state toward it.
//! let b: Vec<f64> = (0..6).map(f64::from).collect();
//! let next: Vec<f64> = (0..6).map(|s| f64::from((s - 1).max(0))).collect();
//! let reward: Vec<f64> = (0..6).map(|s| if s == 0 { 0.0 } else { -1.0 }).collect();
//! let terminal: Vec<bool> = (0..6).map(|s| s == 0).collect();
//! let data = Transitions::new(1, &b, &reward, &next, &terminal)?;
//! let fpe = FittedPolicyEvaluation::new(1.0, 1e-9, 100, &[0.1], 3)?;
//! let fit = fpe.evaluate(&data)?;
//! assert!((fit.value.predict(&[4.0])? + 4.0).abs() < 1e-6);
//! # Ok::<(), haptic_policy::Error>(())
//! ```
//!
//! ## Neighbours
//! The locally weighted regression looks up its `p` nearest neighbours in a [`KdTree`]
//! (median splits on the widest axis, built once); a query costs about `O(log n + p)` for
//! well-spread points instead of the `O(n)` of a scan.
//!
//! ## Fitted evaluation as a linear smoother
//! The local linear estimate at a query point is a fixed linear combination of the targets
//! of its neighbours (the row `e_1^T (Z^T W Z)^-1 Z^T W` of eq. 4.4). Fitted policy
//! evaluation keeps the points and changes only the targets from sweep to sweep, so these
//! combinations are computed once, at the points and at their successors, and each sweep
//! costs `O(M p)`.
//!
//! ## Offline actor-critic iteration
//! The thesis alternates policy evaluation and policy improvement (section 4.5).
//! [`ActorCritic`] does so on the demonstrations alone, without a single new rollout. The
//! first round evaluates the demonstrators' behaviour, the policy that generated the
//! transitions, and improves the mixture by Q-EM weighted with the temporal-difference
//! errors under that value; this is the thesis's single iteration. Every later round has to
//! evaluate the improved policy `pi_new`, which produced none of the transitions. It
//! reweights them instead: transition `i` counts in the regression in proportion to the
//! importance ratio `rho_i = pi_new(u_i | b_i) / pi_behaviour(u_i | b_i)` of the action taken
//! (the conditional densities of eq. 3.10, the behaviour being the mixture fitted to the
//! demonstrations by plain EM). Where several demonstrated actions start from neighbouring
//! beliefs, the weighted local regression of their backups `r_i + gamma V(b'_i)` is then an
//! importance-weighted estimate of the backup of `pi_new`
//! ([`FittedPolicyEvaluation::evaluate_weighted`]). The same ratios weigh the samples of the
//! next Q-EM update (times the rescaled temporal-difference errors), so that it improves on
//! `pi_new` rather than on the behaviour again. The ratios are clipped to
//! `[1 / max_ratio, max_ratio]` and rescaled to mean one (self-normalised), which bounds the
//! variance of the estimates at the price of a bias toward the behaviour, and bounds how far
//! the policy can move away from the demonstrations.
//!
//! The iteration stays offline because everything it touches comes from the recorded
//! demonstrations: the transitions (beliefs, rewards, successors) never change, and only
//! their weights in the critic and in Q-EM do. It therefore cannot learn the outcome of an
//! action no demonstrator took. A policy that drifts away from the demonstrated actions gets
//! small ratios on most transitions; the clipping keeps them from vanishing, and
//! [`Round::effective_sample_size`] reports how much of the data still speaks for the new
//! policy.

mod actor_critic;
mod fpe;
mod kdtree;
mod lwr;
mod qem;
#[cfg(test)]
mod tests;

pub use actor_critic::{ActorCritic, ActorCriticFit, Round};
pub use fpe::{FittedPolicyEvaluation, Transitions, ValueFit};
pub use kdtree::KdTree;
pub use lwr::Lwr;
pub use qem::{q_em, rescale_unit, td_errors};

use crate::error::{Error, Result};

fn param(name: &'static str, reason: String) -> Error {
    Error::InvalidParameter { name, reason }
}

fn invalid(what: &'static str, reason: String) -> Error {
    Error::InvalidData { what, reason }
}

/// Checks a regression's bandwidths (positive, finite) and number of neighbours (at least 1).
fn check_regression(bandwidths: &[f64], neighbours: usize) -> Result<()> {
    if let Some(h) = bandwidths.iter().find(|h| !(h.is_finite() && **h > 0.0)) {
        return Err(param(
            "bandwidths",
            format!("must be positive and finite, got {h}"),
        ));
    }
    if neighbours == 0 {
        return Err(param("neighbours", "must be at least 1".into()));
    }
    Ok(())
}

/// Checks a row-major point set: positive dimension, whole rows, finite values, at least one
/// point. Returns the number of points.
fn check_points(values: &[f64], dim: usize, what: &'static str) -> Result<usize> {
    if dim == 0 {
        return Err(invalid(what, "the dimension is zero".into()));
    }
    if values.is_empty() || !values.len().is_multiple_of(dim) {
        return Err(invalid(
            what,
            format!(
                "{} values are not a non-empty set of rows of {dim}",
                values.len()
            ),
        ));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(invalid(
            what,
            format!("value {} of point {} is {}", i % dim, i / dim, values[i]),
        ));
    }
    Ok(values.len() / dim)
}
