//! The offline actor-critic iteration (thesis, section 4.5).

use super::fpe::{FittedPolicyEvaluation, Transitions};
use super::lwr::Lwr;
use super::qem::{q_em, rescale_unit, td_errors};
use super::{invalid, param};
use crate::error::{Error, Result};
use crate::gmm::{Conditioner, EmConfig, Gmm, Samples};
use haptic_core::logspace::log_sum_exp;

/// `ln(2 pi)`.
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// The conditional density of the action given the belief of a mixture over `(u, b)`
/// (eq. 3.10): `ln pi(u | b) = ln sum_k pi_k|b N(u; mu_k|b, Sigma_k|b)`, from a
/// [`Conditioner`] with the inverse Cholesky factors of the conditional covariances (which
/// do not depend on `b`) computed once.
pub(super) struct ActionDensity {
    conditioner: Conditioner,
    /// Per component, the inverse Cholesky factor of `Sigma_k|b` (row-major) and
    /// `-1/2 (d_u ln 2 pi + ln |Sigma_k|b|)`, filled by the first query.
    factors: Option<(Vec<f64>, Vec<f64>)>,
    diff: Vec<f64>,
    log_terms: Vec<f64>,
}

impl ActionDensity {
    pub(super) fn new(gmm: &Gmm, belief: &[usize], action: &[usize]) -> Result<Self> {
        Ok(ActionDensity {
            conditioner: Conditioner::with_output(gmm, belief, action)?,
            factors: None,
            diff: vec![0.0; action.len()],
            log_terms: vec![0.0; gmm.len()],
        })
    }

    /// `ln pi(u | b)`, the action `u` and the belief `b` in the order of the output and given
    /// dimensions.
    pub(super) fn log_density(&mut self, u: &[f64], b: &[f64]) -> Result<f64> {
        let c = self.conditioner.condition(b)?;
        let du = c.dim();
        let factors = match &mut self.factors {
            Some(f) => f,
            none => {
                let mut linv = vec![0.0; c.len() * du * du];
                let mut log_norm = Vec::with_capacity(c.len());
                for (k, l) in linv.chunks_exact_mut(du * du).enumerate() {
                    let cov = c.covariance(k);
                    let flat: Vec<f64> = (0..du * du).map(|e| cov[(e / du, e % du)]).collect();
                    let logdet = crate::gmm::cholesky(&flat, du, l)
                        .ok_or(Error::Singular { component: k })?;
                    crate::gmm::invert_lower_in_place(l, du);
                    log_norm.push(-0.5 * (du as f64 * LN_2PI + logdet));
                }
                none.insert((linv, log_norm))
            }
        };
        let (linv, log_norm) = (&factors.0, &factors.1);
        for (k, t) in self.log_terms.iter_mut().enumerate() {
            for ((d, a), m) in self.diff.iter_mut().zip(u).zip(c.mean(k)) {
                *d = a - m;
            }
            let m = crate::gmm::mahalanobis(&linv[k * du * du..(k + 1) * du * du], du, &self.diff);
            *t = c.log_weights()[k] + log_norm[k] - 0.5 * m;
        }
        Ok(log_sum_exp(&self.log_terms))
    }
}

/// The offline actor-critic iteration (section 4.5: "multiple policy evaluation and policy
/// improvement iterations") on the demonstrations alone; see the module docs.
///
/// Every round evaluates the current policy with [`FittedPolicyEvaluation::evaluate_weighted`]
/// (the first round: all weights one, the demonstrators' behaviour), takes the
/// temporal-difference errors under that value ([`td_errors`]), rescales them to `[0, 1]`
/// ([`rescale_unit`]) and runs [`q_em`] from the current mixture to the next. The weights of
/// the next round are the importance ratios
/// `rho_i = pi_new(u_i | b_i) / pi_behaviour(u_i | b_i)` of the conditional densities of the
/// demonstrated actions given their beliefs (eq. 3.10), computed in log space, clipped to
/// `[1 / max_ratio, max_ratio]` and rescaled to mean one; the behaviour policy is the
/// mixture fitted to the demonstrations by plain EM.
///
/// The ratios weigh both steps of the next round: the transitions in the evaluation, and
/// the samples in Q-EM, whose weights are then `rho_i` times the rescaled errors. Q-EM fits
/// the samples it is given, which are the behaviour's; weighted by `rho_i` they stand for
/// samples of the current policy, so that the update improves on the current policy
/// (`pi_new ~ pi_current * q`) instead of refitting the behaviour with new weights each round
/// (`pi_new ~ pi_behaviour * q`, which forgets the previous rounds' improvements). In the
/// first round `rho = 1` and both steps are the thesis's.
///
/// Q-EM starts every round from the current mixture's means by nearest-mean assignment in
/// the unscaled sample space (see [`q_em`]): when the beliefs spread much farther than the
/// action clusters lie apart, a later round may split the samples along the belief instead
/// of the action. Scale the features so that the actions separate (the transitions' beliefs
/// and the samples' belief parts alike).
///
/// A sample row is the action `u_i` and the belief `b_i`, `x_i = (x_dot, b)` (eq. 4.9), at
/// the action and belief dimensions given here, which together are all the row's
/// dimensions; the belief part of row `i` is transition `i`'s belief.
#[derive(Clone, Debug, PartialEq)]
pub struct ActorCritic {
    evaluation: FittedPolicyEvaluation,
    em: EmConfig,
    rounds: usize,
    action: Vec<usize>,
    belief: Vec<usize>,
    max_ratio: f64,
}

/// One round of [`ActorCritic::improve`].
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Round {
    /// The sweeps of the round's policy evaluation.
    pub sweeps: usize,
    /// The Bellman residual of the evaluation's last sweep.
    pub residual: f64,
    /// Whether the evaluation converged.
    pub converged: bool,
    /// The least temporal-difference error under the round's value (before rescaling).
    pub td_min: f64,
    /// The greatest temporal-difference error under the round's value (before rescaling).
    pub td_max: f64,
    /// The log-likelihood of the samples under the round's new mixture, weighted by the Q-EM
    /// weights (the rescaled temporal-difference errors, times the importance ratios after
    /// the first round): the last entry of the Q-EM [`FitReport`](crate::gmm::FitReport).
    pub log_likelihood: f64,
    /// The M steps of the round's Q-EM.
    pub em_iterations: usize,
    /// The effective sample size `(sum rho)^2 / sum rho^2` of the clipped importance ratios
    /// of the round's new mixture against the behaviour (the weights of the next round's
    /// evaluation): the number of transitions the demonstrations are worth for evaluating the
    /// new policy, from the number of transitions (the new policy acts as the behaviour) down
    /// to 1.
    pub effective_sample_size: f64,
}

/// The result of [`ActorCritic::improve`].
#[derive(Clone, Debug)]
pub struct ActorCriticFit {
    /// The mixture policy after the last round's Q-EM.
    pub policy: Gmm,
    /// The last round's value function: the critic of the policy the last round improved on
    /// (the behaviour itself for a single round), predicting with that round's weights.
    pub value: Lwr,
    /// What every round did, in order.
    pub rounds: Vec<Round>,
}

impl ActorCritic {
    /// A validated iteration: the evaluator, the EM configuration of the Q-EM updates
    /// (validated; its number of components is ignored, see [`q_em`]), `rounds >= 1`, the
    /// action and belief dimensions of a sample row (each non-empty, all distinct, together
    /// `0..d` for rows of dimension `d`; as many belief dimensions as the evaluator has
    /// bandwidths) and the clip bound `max_ratio > 1` (finite) of the importance ratios.
    /// Errors: `InvalidParameter`.
    pub fn new(
        evaluation: FittedPolicyEvaluation,
        em: EmConfig,
        rounds: usize,
        action: &[usize],
        belief: &[usize],
        max_ratio: f64,
    ) -> Result<Self> {
        em.validate()?;
        if rounds == 0 {
            return Err(param("rounds", "must be at least 1".into()));
        }
        if action.is_empty() || belief.is_empty() {
            return Err(param(
                "dimensions",
                "the action and belief dimensions must both be non-empty".into(),
            ));
        }
        let d = action.len() + belief.len();
        let mut seen = vec![false; d];
        for &i in action.iter().chain(belief) {
            if i >= d || seen[i] {
                return Err(param(
                    "dimensions",
                    format!(
                        "action {action:?} and belief {belief:?} must be distinct and together \
                         the dimensions 0..{d} of a sample"
                    ),
                ));
            }
            seen[i] = true;
        }
        if belief.len() != evaluation.bandwidths().len() {
            return Err(param(
                "dimensions",
                format!(
                    "{} belief dimensions for an evaluator of {} bandwidths",
                    belief.len(),
                    evaluation.bandwidths().len()
                ),
            ));
        }
        if !(max_ratio.is_finite() && max_ratio > 1.0) {
            return Err(param(
                "max_ratio",
                format!("must be finite and greater than 1, got {max_ratio}"),
            ));
        }
        Ok(ActorCritic {
            evaluation,
            em,
            rounds,
            action: action.to_vec(),
            belief: belief.to_vec(),
            max_ratio,
        })
    }

    /// The evaluator.
    pub fn evaluation(&self) -> &FittedPolicyEvaluation {
        &self.evaluation
    }

    /// The EM configuration of the Q-EM updates.
    pub fn em_config(&self) -> &EmConfig {
        &self.em
    }

    /// The number of rounds.
    pub fn rounds(&self) -> usize {
        self.rounds
    }

    /// The action dimensions of a sample row.
    pub fn action_dims(&self) -> &[usize] {
        &self.action
    }

    /// The belief dimensions of a sample row.
    pub fn belief_dims(&self) -> &[usize] {
        &self.belief
    }

    /// The clip bound of the importance ratios.
    pub fn max_ratio(&self) -> f64 {
        self.max_ratio
    }

    /// Runs the rounds on the transitions `data` and the samples `(u_i, b_i)` of the same
    /// demonstrations, one per transition, starting from `initial`, the mixture fitted to the
    /// samples by plain EM (the behaviour policy). A single round is exactly
    /// [`FittedPolicyEvaluation::evaluate`], [`td_errors`], [`rescale_unit`] and [`q_em`] from
    /// `initial`. Each round costs an evaluation, a Q-EM fit and one conditioning of the new
    /// mixture per transition.
    ///
    /// Errors (`InvalidData`) on samples of a dimension other than the action and belief
    /// dimensions together or than `initial`'s, a number of samples other than of
    /// transitions, a sample whose belief part is not its transition's belief, or an action
    /// whose density under the behaviour vanishes; and the errors of the steps.
    pub fn improve(
        &self,
        data: &Transitions<'_>,
        samples: Samples<'_>,
        initial: &Gmm,
    ) -> Result<ActorCriticFit> {
        let actions = self.sample_actions(data, samples, initial)?;
        let m = data.len();
        let log_behaviour = self.log_behaviour(data, initial, &actions)?;

        let gamma = self.evaluation.gamma();
        let log_max = self.max_ratio.ln();
        let mut weights: Option<Vec<f64>> = None;
        let mut policy = initial.clone();
        let mut rounds = Vec::with_capacity(self.rounds);
        let mut value = None;
        for _ in 0..self.rounds {
            let fit = match &weights {
                None => self.evaluation.evaluate(data)?,
                Some(w) => self.evaluation.evaluate_weighted(data, w)?,
            };
            let td = td_errors(&fit.value, data, gamma)?;
            // The Q-EM weights: the rescaled errors, times the importance ratios of the
            // current policy after the first round (its samples are the behaviour's).
            let mut q = rescale_unit(&td)?;
            if let Some(w) = &weights {
                q.iter_mut().zip(w).for_each(|(q, rho)| *q *= rho);
            }
            let (next, report) = q_em(samples, &q, &policy, &self.em)?;
            let log_likelihood = match report.log_likelihood.last() {
                Some(&l) => l,
                None => next.log_likelihood(samples, Some(&q))?,
            };

            let rho = self.importance_ratios(data, &next, &actions, &log_behaviour, log_max)?;
            let squares: f64 = rho.iter().map(|r| r * r).sum();

            rounds.push(Round {
                sweeps: fit.sweeps,
                residual: fit.residual,
                converged: fit.converged,
                td_min: td.iter().copied().fold(f64::INFINITY, f64::min),
                td_max: td.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                log_likelihood,
                em_iterations: report.iterations,
                effective_sample_size: (m as f64).powi(2) / squares,
            });
            policy = next;
            value = Some(fit.value);
            weights = Some(rho);
        }
        let value = value.ok_or_else(|| param("rounds", "must be at least 1".into()))?;
        Ok(ActorCriticFit {
            policy,
            value,
            rounds,
        })
    }

    /// Checks the samples against the transitions and `initial` (see [`ActorCritic::improve`])
    /// and returns the action parts of the samples, row-major.
    fn sample_actions(
        &self,
        data: &Transitions<'_>,
        samples: Samples<'_>,
        initial: &Gmm,
    ) -> Result<Vec<f64>> {
        let d = self.action.len() + self.belief.len();
        if samples.dim() != d || initial.dim() != d {
            return Err(invalid(
                "actor-critic",
                format!(
                    "samples of dimension {} and a mixture of {} for {} action and {} belief \
                     dimensions",
                    samples.dim(),
                    initial.dim(),
                    self.action.len(),
                    self.belief.len()
                ),
            ));
        }
        if samples.len() != data.len() {
            return Err(invalid(
                "actor-critic",
                format!("{} samples for {} transitions", samples.len(), data.len()),
            ));
        }
        if data.dim() != self.belief.len() {
            return Err(invalid(
                "actor-critic",
                format!(
                    "beliefs of dimension {} for {} belief dimensions",
                    data.dim(),
                    self.belief.len()
                ),
            ));
        }
        let m = data.len();
        let mut actions = Vec::with_capacity(m * self.action.len());
        for i in 0..m {
            let row = samples.row(i);
            if self
                .belief
                .iter()
                .zip(data.belief(i))
                .any(|(&j, &b)| row[j] != b)
            {
                return Err(invalid(
                    "actor-critic",
                    format!("the belief part of sample {i} is not the belief of transition {i}"),
                ));
            }
            actions.extend(self.action.iter().map(|&j| row[j]));
        }
        Ok(actions)
    }

    /// `ln pi_behaviour(u_i | b_i)` of every transition's action under `initial`.
    fn log_behaviour(
        &self,
        data: &Transitions<'_>,
        initial: &Gmm,
        actions: &[f64],
    ) -> Result<Vec<f64>> {
        let m = data.len();
        let du = self.action.len();
        let action = |i: usize| &actions[i * du..(i + 1) * du];
        let mut behaviour = ActionDensity::new(initial, &self.belief, &self.action)?;
        let mut log_behaviour = Vec::with_capacity(m);
        for i in 0..m {
            let l = behaviour.log_density(action(i), data.belief(i))?;
            if !l.is_finite() {
                return Err(invalid(
                    "actor-critic",
                    format!("the behaviour's density of action {i} is {l}"),
                ));
            }
            log_behaviour.push(l);
        }
        Ok(log_behaviour)
    }

    /// The importance ratios of the new policy `next` against the behaviour, clipped in log
    /// space to `[-log_max, log_max]`, scaled to mean one.
    fn importance_ratios(
        &self,
        data: &Transitions<'_>,
        next: &Gmm,
        actions: &[f64],
        log_behaviour: &[f64],
        log_max: f64,
    ) -> Result<Vec<f64>> {
        let m = data.len();
        let du = self.action.len();
        let action = |i: usize| &actions[i * du..(i + 1) * du];
        let mut density = ActionDensity::new(next, &self.belief, &self.action)?;
        let mut rho = Vec::with_capacity(m);
        for (i, lb) in log_behaviour.iter().enumerate() {
            let ln = density.log_density(action(i), data.belief(i))?;
            if ln.is_nan() {
                return Err(invalid(
                    "actor-critic",
                    format!("the new policy's density of action {i} is undefined"),
                ));
            }
            rho.push((ln - lb).clamp(-log_max, log_max).exp());
        }
        let total: f64 = rho.iter().sum();
        let scale = m as f64 / total;
        rho.iter_mut().for_each(|r| *r *= scale);
        Ok(rho)
    }
}
