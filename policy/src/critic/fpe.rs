//! Fitted policy evaluation (algorithm 4.1) on a batch of transitions.

use super::lwr::{Lwr, Scratch, Smoother};
use super::{check_points, check_regression, invalid, param};
use crate::error::Result;
use crate::gmm::checked_weights;

/// A batch of transitions `(b_t, r_{t+1}, b_{t+1}, terminal)`: the compressed belief
/// features before and after a step (row-major, `dim` values each), the reward received
/// (in the thesis -1 per step and 0 at the goal, section 4.5.2) and whether the step ended
/// the episode (the value after it is then 0).
#[derive(Clone, Copy, Debug)]
pub struct Transitions<'a> {
    dim: usize,
    beliefs: &'a [f64],
    rewards: &'a [f64],
    next: &'a [f64],
    terminal: &'a [bool],
}

impl<'a> Transitions<'a> {
    /// Transitions from their parts: `m >= 1` beliefs and next beliefs of dimension `dim`,
    /// `m` rewards and `m` terminal flags. Errors (`InvalidData`) on mismatched lengths,
    /// ragged rows or non-finite values.
    pub fn new(
        dim: usize,
        beliefs: &'a [f64],
        rewards: &'a [f64],
        next: &'a [f64],
        terminal: &'a [bool],
    ) -> Result<Self> {
        let m = check_points(beliefs, dim, "transitions")?;
        let m_next = check_points(next, dim, "transitions")?;
        if m_next != m || rewards.len() != m || terminal.len() != m {
            return Err(invalid(
                "transitions",
                format!(
                    "{m} beliefs, {m_next} next beliefs, {} rewards, {} terminal flags",
                    rewards.len(),
                    terminal.len()
                ),
            ));
        }
        if let Some(i) = rewards.iter().position(|v| !v.is_finite()) {
            return Err(invalid(
                "transitions",
                format!("reward {i} is {}", rewards[i]),
            ));
        }
        Ok(Transitions {
            dim,
            beliefs,
            rewards,
            next,
            terminal,
        })
    }

    /// The number of transitions.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether there is no transition (never, since construction needs one).
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// The dimension of the belief features.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The belief features before each transition (row-major, `dim` per transition).
    pub fn beliefs(&self) -> &'a [f64] {
        self.beliefs
    }

    /// The belief features after each transition (row-major, `dim` per transition).
    pub fn successors(&self) -> &'a [f64] {
        self.next
    }

    /// The rewards.
    pub fn rewards(&self) -> &'a [f64] {
        self.rewards
    }

    /// Whether each transition ended its episode.
    pub fn terminals(&self) -> &'a [bool] {
        self.terminal
    }

    /// The belief features before transition `i` (`i < len()`).
    pub(super) fn belief(&self, i: usize) -> &'a [f64] {
        &self.beliefs[i * self.dim..(i + 1) * self.dim]
    }

    /// The belief features after transition `i` (`i < len()`).
    pub(super) fn next(&self, i: usize) -> &'a [f64] {
        &self.next[i * self.dim..(i + 1) * self.dim]
    }

    /// The reward of transition `i` (`i < len()`).
    pub(super) fn reward(&self, i: usize) -> f64 {
        self.rewards[i]
    }

    /// Whether transition `i` (`i < len()`) ended its episode.
    pub(super) fn terminal(&self, i: usize) -> bool {
        self.terminal[i]
    }
}

/// Fitted policy evaluation (thesis, algorithm 4.1; batch reinforcement learning after
/// Ernst et al. 2005): sweeps of the Bellman backup `V(b_t) <- r_{t+1} + gamma V(b_{t+1})`
/// over a fixed batch of transitions, with a [`Lwr`] over the beliefs `b_t` as the
/// regressor.
///
/// `V_0 = 0`; sweep `k` sets the targets `y_i = r_i + gamma V_k(b'_i)` (`r_i` alone after a
/// terminal transition) and refits the regression on the same points, giving `V_{k+1}`.
/// `V_k(b'_i)` is clipped to the range of the targets of sweep `k`: the local linear fit is
/// not a non-expansion where it extrapolates (a successor beyond the data), and unclipped
/// sweeps can grow without bound there; inside the data's range the clip changes nothing. The
/// sweeps stop when the Bellman residual `max_i |V_{k+1}(b_i) - V_k(b_i)|` is below
/// `epsilon`, or after `max_sweeps`.
#[derive(Clone, Debug, PartialEq)]
pub struct FittedPolicyEvaluation {
    gamma: f64,
    epsilon: f64,
    max_sweeps: usize,
    bandwidths: Vec<f64>,
    neighbours: usize,
}

/// The result of [`FittedPolicyEvaluation::evaluate`] and
/// [`FittedPolicyEvaluation::evaluate_weighted`].
#[derive(Clone, Debug)]
pub struct ValueFit {
    /// The value function `V^pi(b)`: the regression over the beliefs with the last targets.
    pub value: Lwr,
    /// The number of sweeps taken.
    pub sweeps: usize,
    /// The Bellman residual of the last sweep, `max_i |V_{k+1}(b_i) - V_k(b_i)|`.
    pub residual: f64,
    /// Whether the residual fell below `epsilon` within `max_sweeps`.
    pub converged: bool,
}

impl FittedPolicyEvaluation {
    /// A validated evaluator: discount `gamma` in `(0, 1]`, tolerance `epsilon` positive and
    /// finite, `max_sweeps >= 1`, and the regression's bandwidths (positive, finite, one per
    /// belief dimension) and `neighbours >= 1` (see [`Lwr`]). Errors: `InvalidParameter`.
    pub fn new(
        gamma: f64,
        epsilon: f64,
        max_sweeps: usize,
        bandwidths: &[f64],
        neighbours: usize,
    ) -> Result<Self> {
        if !(gamma > 0.0 && gamma <= 1.0) {
            return Err(param("gamma", format!("must be in (0, 1], got {gamma}")));
        }
        if !(epsilon.is_finite() && epsilon > 0.0) {
            return Err(param(
                "epsilon",
                format!("must be positive and finite, got {epsilon}"),
            ));
        }
        if max_sweeps == 0 {
            return Err(param("max_sweeps", "must be at least 1".into()));
        }
        if bandwidths.is_empty() {
            return Err(param("bandwidths", "no bandwidth".into()));
        }
        check_regression(bandwidths, neighbours)?;
        Ok(FittedPolicyEvaluation {
            gamma,
            epsilon,
            max_sweeps,
            bandwidths: bandwidths.to_vec(),
            neighbours,
        })
    }

    /// The discount `gamma`.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    /// The bandwidths of the regression, one per belief dimension.
    pub fn bandwidths(&self) -> &[f64] {
        &self.bandwidths
    }

    /// The number of neighbours of every local regression.
    pub fn neighbours(&self) -> usize {
        self.neighbours
    }

    /// Runs algorithm 4.1 on `data`. Errors (`InvalidParameter`) when the data's dimension is
    /// not that of the bandwidths.
    pub fn evaluate(&self, data: &Transitions<'_>) -> Result<ValueFit> {
        self.run(data, None)
    }

    /// Algorithm 4.1 with sample weights: the kernel weight of transition `i` in every local
    /// regression (at the beliefs and at their successors, in every sweep) is multiplied by
    /// `weights[i]`, so that the backups `r_i + gamma V(b'_i)` of the transitions of larger
    /// weight count for more wherever their beliefs are neighbours (see [`Lwr`]'s sample
    /// weights: a neighbourhood of weights all zero falls back to the unweighted estimate).
    /// The returned value function predicts with the same weights. All weights one give
    /// exactly [`evaluate`](Self::evaluate).
    ///
    /// Errors (`InvalidData`) on a number of weights other than that of the transitions, a
    /// negative or non-finite weight or a zero total, and as [`evaluate`](Self::evaluate).
    pub fn evaluate_weighted(&self, data: &Transitions<'_>, weights: &[f64]) -> Result<ValueFit> {
        checked_weights(data.len(), Some(weights), "weighted policy evaluation")?;
        self.run(data, Some(weights))
    }

    /// Algorithm 4.1, unweighted or with (checked) sample weights.
    fn run(&self, data: &Transitions<'_>, weights: Option<&[f64]>) -> Result<ValueFit> {
        let m = data.len();
        let zeros = vec![0.0; m];
        let mut value = Lwr::new(
            data.beliefs,
            data.dim,
            &zeros,
            &self.bandwidths,
            self.neighbours,
        )?;
        if let Some(w) = weights {
            value.set_weights(w)?;
        }
        // The estimates at the points and at their successors as linear smoothers of the
        // targets, computed once.
        let mut scratch = Scratch::default();
        let mut at = Vec::with_capacity(m);
        let mut after = Vec::with_capacity(m);
        for i in 0..m {
            let mut s = Smoother::default();
            value.smoother(data.belief(i), &mut scratch, &mut s)?;
            at.push(s);
            let mut s = Smoother::default();
            if !data.terminal(i) {
                value.smoother(data.next(i), &mut scratch, &mut s)?;
            }
            after.push(s);
        }
        let mut y = vec![0.0; m];
        let mut next_y = vec![0.0; m];
        let mut v = vec![0.0; m];
        let (mut sweeps, mut residual, mut converged) = (0, f64::INFINITY, false);
        while sweeps < self.max_sweeps {
            // The successors' estimates clipped to the targets' range: a local linear fit
            // that extrapolates is not a non-expansion, and unclipped sweeps can diverge.
            let lo = y.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            for i in 0..m {
                let ahead = if data.terminal(i) {
                    0.0
                } else {
                    after[i].apply(&y).clamp(lo, hi)
                };
                next_y[i] = data.reward(i) + self.gamma * ahead;
            }
            std::mem::swap(&mut y, &mut next_y);
            sweeps += 1;
            residual = 0.0;
            for (vi, s) in v.iter_mut().zip(&at) {
                let new = s.apply(&y);
                residual = f64::max(residual, (new - *vi).abs());
                *vi = new;
            }
            if !residual.is_finite() {
                return Err(invalid(
                    "fitted policy evaluation",
                    format!("the value diverged at sweep {sweeps}"),
                ));
            }
            if residual < self.epsilon {
                converged = true;
                break;
            }
        }
        value.set_targets(&y)?;
        Ok(ValueFit {
            value,
            sweeps,
            residual,
            converged,
        })
    }
}
