//! One-step look-ahead: the expected posterior entropy of each of a few actions, for a weighted,
//! discrete set of hypotheses (information-gain action selection).
//!
//! The belief is a set of hypotheses `j` with probabilities `w_j` ([`Hypotheses`]). For an
//! action `a`, a few hypotheses drawn by weight play the truth `i`; the caller's
//! [`Simulator`] predicts the reading that truth `i` would produce after `a` and scores every
//! hypothesis `j` against it, `l_ij = ln p(z_i | j, a)` (every hypothesis moved by the same
//! action). The posterior of that reading is `w_j exp(l_ij)` normalised, and the action's score
//! is the mean over the truths of that posterior's entropy: a Monte Carlo estimate of the
//! expected posterior entropy `E_z[H(b' | a, z)]`, which for exact Bayes is never above the
//! current entropy `H(b)` (the expected information gain `H(b) - E[H(b')]` is a mutual
//! information). [`expected_entropies`] scores every action with the same truths (common random
//! numbers, so that the actions' differences are not noise between draws), and [`Plan::best`]
//! is the lowest.
//!
//! A truth whose action brings no new evidence (a move blocked at once, where a noise-free
//! sensor repeats the reading it gave) is marked [`Batch::no_update`]: its posterior is the
//! prior and its entropy the current one.
//!
//! Everything of the environment (how an action moves a hypothesis, what it reads there, the
//! sensor's likelihood, e.g. [`haptic_core::sensing::RangeLikelihood`]) is the simulator's;
//! weights and likelihoods are natural logs.
//!
//! ```
//! use haptic_policy::lookahead::{Batch, Hypotheses, Lookahead, from_fn};
//! use rand::SeedableRng;
//!
//! // Four equally likely cells in a row, 0 to 3. Action "feel left" tells cell 0 from the
//! // rest; action "feel both" reads which half the agent is in; "wait" reads nothing new.
//! let hyps = Hypotheses::new(&[0.0; 4])?;
//! let actions = ["feel left", "feel both", "wait"];
//! let reading = |action: &str, cell: usize| match action {
//!     "feel left" => usize::from(cell == 0),
//!     "feel both" => cell / 2,
//!     _ => 0,
//! };
//! let mut sim = from_fn(|action: &&str, truths: &[usize], batch: &mut Batch<'_>| {
//!     for (k, &t) in truths.iter().enumerate() {
//!         let z = reading(action, t);
//!         for (j, l) in batch.row_mut(k).iter_mut().enumerate() {
//!             // A noise-free sensor: the hypotheses that read otherwise are ruled out.
//!             *l = if reading(action, j) == z { 0.0 } else { f64::NEG_INFINITY };
//!         }
//!     }
//!     Ok(())
//! });
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let plan = Lookahead::new(2000)?.plan(&hyps, &actions, &mut sim, &mut rng)?;
//! assert!((plan.current - 4f64.ln()).abs() < 1e-12);
//! assert!((plan.expected[1] - 2f64.ln()).abs() < 1e-12); // always halves the set
//! assert!((plan.expected[2] - plan.current).abs() < 1e-12); // learns nothing
//! assert_eq!(plan.best, 1);
//! // "feel left": ln 3 with probability 3/4, 0 with 1/4 (about 0.82 nats, sampled).
//! assert!((plan.expected[0] - 0.75 * 3f64.ln()).abs() < 0.05);
//! # Ok::<(), haptic_policy::Error>(())
//! ```

use std::marker::PhantomData;

use haptic_core::logspace::{entropy, log_sum_exp};
use rand::{Rng, RngExt};

use crate::error::{Error, Result};

/// A weighted, discrete hypothesis set: probabilities from log-weights, validated once.
#[derive(Clone, Debug, PartialEq)]
pub struct Hypotheses {
    /// `ln w_j`, normalised (`-inf` for a hypothesis of weight zero).
    log_probabilities: Vec<f64>,
    /// `w_j`.
    probabilities: Vec<f64>,
    /// `w_0 + ... + w_j`, for sampling.
    cumulative: Vec<f64>,
    /// `H(w)` in nats.
    entropy: f64,
}

impl Hypotheses {
    /// The hypotheses of the log-weights `log_weights` (natural logs, normalised or not;
    /// `-inf` is weight zero). Errors: `InvalidData` for no hypotheses, NaN or `+inf`, or every
    /// weight `-inf`.
    pub fn new(log_weights: &[f64]) -> Result<Self> {
        let bad = |reason: String| Error::InvalidData {
            what: "hypothesis log-weights",
            reason,
        };
        if log_weights.is_empty() {
            return Err(bad("no hypotheses".into()));
        }
        if let Some(i) = log_weights
            .iter()
            .position(|w| w.is_nan() || *w == f64::INFINITY)
        {
            return Err(bad(format!("value {} at index {i}", log_weights[i])));
        }
        let z = log_sum_exp(log_weights);
        if !z.is_finite() {
            return Err(bad("every weight is zero (-inf)".into()));
        }
        let log_probabilities: Vec<f64> = log_weights.iter().map(|w| w - z).collect();
        let probabilities: Vec<f64> = log_probabilities.iter().map(|l| l.exp()).collect();
        let mut acc = 0.0;
        let cumulative = probabilities
            .iter()
            .map(|p| {
                acc += p;
                acc
            })
            .collect();
        let entropy = entropy(&probabilities);
        Ok(Hypotheses {
            log_probabilities,
            probabilities,
            cumulative,
            entropy,
        })
    }

    /// The number of hypotheses.
    pub fn len(&self) -> usize {
        self.probabilities.len()
    }

    /// Whether there are none (never: [`new`](Self::new) rejects an empty set).
    pub fn is_empty(&self) -> bool {
        self.probabilities.is_empty()
    }

    /// The probabilities `w_j` (summing to 1).
    pub fn probabilities(&self) -> &[f64] {
        &self.probabilities
    }

    /// The normalised log-probabilities `ln w_j`.
    pub fn log_probabilities(&self) -> &[f64] {
        &self.log_probabilities
    }

    /// The entropy `H(w) = -sum_j w_j ln w_j`, in nats.
    pub fn entropy(&self) -> f64 {
        self.entropy
    }

    /// `n` hypothesis indices drawn independently by weight (with replacement), one uniform
    /// draw of `rng` each, in order (inverse CDF; a hypothesis of weight zero is never drawn).
    pub fn sample(&self, n: usize, rng: &mut dyn Rng) -> Vec<usize> {
        let total = self.cumulative.last().copied().unwrap_or(0.0);
        (0..n)
            .map(|_| {
                let u = rng.random::<f64>() * total;
                let i = self.cumulative.partition_point(|&c| c <= u);
                // Rounding can leave u at the total: the last hypothesis with weight.
                i.min(self.last_with_weight())
            })
            .collect()
    }

    fn last_with_weight(&self) -> usize {
        self.probabilities
            .iter()
            .rposition(|&p| p > 0.0)
            .unwrap_or(0)
    }

    /// The entropy (nats) of the posterior `w_j exp(l_j)` normalised, for log-likelihoods
    /// `l_j`, one per hypothesis (`-inf` rules a hypothesis out). Errors: `InvalidData` for a
    /// length that is not [`len`](Self::len), NaN or `+inf`, or a reading that rules out every
    /// hypothesis of weight.
    pub fn posterior_entropy(&self, log_likelihoods: &[f64]) -> Result<f64> {
        let mut scratch = vec![0.0; self.len()];
        self.posterior_entropy_into(log_likelihoods, &mut scratch)
    }

    fn posterior_entropy_into(&self, ll: &[f64], scratch: &mut [f64]) -> Result<f64> {
        let bad = |reason: String| Error::InvalidData {
            what: "log-likelihoods",
            reason,
        };
        if ll.len() != self.len() {
            return Err(bad(format!(
                "expected {} values (one per hypothesis), got {}",
                self.len(),
                ll.len()
            )));
        }
        let mut max = f64::NEG_INFINITY;
        for (j, (s, (&w, &l))) in scratch
            .iter_mut()
            .zip(self.log_probabilities.iter().zip(ll))
            .enumerate()
        {
            if l.is_nan() || l == f64::INFINITY {
                return Err(bad(format!("value {l} at index {j}")));
            }
            *s = w + l;
            max = max.max(*s);
        }
        if max == f64::NEG_INFINITY {
            return Err(bad(
                "the reading rules out every hypothesis (a truth must be possible)".into(),
            ));
        }
        let mut sum = 0.0;
        for s in scratch.iter_mut() {
            *s = (*s - max).exp();
            sum += *s;
        }
        scratch.iter_mut().for_each(|s| *s /= sum);
        Ok(entropy(scratch))
    }
}

/// The log-likelihoods of one action for a batch of truths: row `k` holds, for the `k`-th
/// truth, `ln p(z_k | j)` of every hypothesis `j` given the reading `z_k` that truth produces;
/// or the row is marked [`no_update`](Self::no_update) (the posterior stays the prior).
///
/// Every row starts informative and filled with zeros (a reading that tells nothing).
#[derive(Debug)]
pub struct Batch<'a> {
    values: &'a mut [f64],
    informative: &'a mut [bool],
    hypotheses: usize,
}

impl Batch<'_> {
    /// The number of rows (truths).
    pub fn rows(&self) -> usize {
        self.informative.len()
    }

    /// The number of hypotheses (the length of every row).
    pub fn hypotheses(&self) -> usize {
        self.hypotheses
    }

    /// Row `k`: the log-likelihood of every hypothesis given truth `k`'s reading. Panics if
    /// `k >= rows()` (the rows are those of the truths passed with the batch).
    pub fn row_mut(&mut self, k: usize) -> &mut [f64] {
        let n = self.hypotheses;
        &mut self.values[k * n..(k + 1) * n]
    }

    /// All rows, row-major (`rows() * hypotheses()` values, row `k` from `k * hypotheses()`).
    pub fn values_mut(&mut self) -> &mut [f64] {
        self.values
    }

    /// Marks truth `k` as bringing no evidence under this action: its posterior is the prior
    /// and its row is not read (the simulator's `None`). Panics if `k >= rows()`.
    pub fn no_update(&mut self, k: usize) {
        self.informative[k] = false;
    }

    /// Sets whether truth `k` brings evidence under this action (rows are informative until
    /// marked otherwise). Panics if `k >= rows()`.
    pub fn set_informative(&mut self, k: usize, informative: bool) {
        self.informative[k] = informative;
    }

    /// Whether truth `k` brings evidence. Panics if `k >= rows()`.
    pub fn is_informative(&self, k: usize) -> bool {
        self.informative[k]
    }
}

/// The environment of a look-ahead: for an action and a batch of truths (hypothesis indices),
/// the log-likelihood of every hypothesis given the reading each truth would produce after the
/// action. Called once per action with all the truths, so that an implementation can batch
/// the work.
pub trait Simulator {
    /// An action.
    type Action;

    /// Fills `batch` (row `k` for truth `truths[k]`, see [`Batch`]). Randomness (a noisy
    /// reading) is the simulator's own: seed it, or draw it once, for common random numbers
    /// across actions.
    fn log_likelihoods(
        &mut self,
        action: &Self::Action,
        truths: &[usize],
        batch: &mut Batch<'_>,
    ) -> Result<()>;
}

impl<S: Simulator + ?Sized> Simulator for &mut S {
    type Action = S::Action;

    fn log_likelihoods(
        &mut self,
        action: &Self::Action,
        truths: &[usize],
        batch: &mut Batch<'_>,
    ) -> Result<()> {
        (**self).log_likelihoods(action, truths, batch)
    }
}

/// A [`Simulator`] from a closure `f(action, truths, batch)`; see [`from_fn`].
pub struct FromFn<A, F> {
    f: F,
    action: PhantomData<fn(&A)>,
}

impl<A, F> std::fmt::Debug for FromFn<A, F> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("FromFn")
    }
}

/// The [`Simulator`] whose [`log_likelihoods`](Simulator::log_likelihoods) is the closure `f`,
/// for actions of type `A`.
pub fn from_fn<A, F>(f: F) -> FromFn<A, F>
where
    F: FnMut(&A, &[usize], &mut Batch<'_>) -> Result<()>,
{
    FromFn {
        f,
        action: PhantomData,
    }
}

impl<A, F> Simulator for FromFn<A, F>
where
    F: FnMut(&A, &[usize], &mut Batch<'_>) -> Result<()>,
{
    type Action = A;

    fn log_likelihoods(
        &mut self,
        action: &A,
        truths: &[usize],
        batch: &mut Batch<'_>,
    ) -> Result<()> {
        (self.f)(action, truths, batch)
    }
}

/// The scores of a look-ahead.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// The entropy of the hypotheses now, nats.
    pub current: f64,
    /// The expected posterior entropy of every action, in the order of the actions: the mean
    /// over the truths of the posterior's entropy.
    pub expected: Vec<f64>,
    /// The action of the lowest expected entropy (ties to the lowest index).
    pub best: usize,
    /// The truths (hypothesis indices) that every action was scored with.
    pub truths: Vec<usize>,
}

impl Plan {
    /// The expected information gain of every action, `current - expected`.
    pub fn gains(&self) -> Vec<f64> {
        self.expected.iter().map(|h| self.current - h).collect()
    }
}

/// The one-step look-ahead with a number of sampled truths (validated once).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Lookahead {
    samples: usize,
}

impl Lookahead {
    /// A look-ahead drawing `samples >= 1` truths per plan. Errors: `InvalidParameter`.
    pub fn new(samples: usize) -> Result<Self> {
        if samples == 0 {
            return Err(Error::InvalidParameter {
                name: "samples",
                reason: "must be at least 1".into(),
            });
        }
        Ok(Lookahead { samples })
    }

    /// The number of truths drawn per plan.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Draws the truths from `hypotheses` by weight ([`Hypotheses::sample`], with `rng`) and
    /// scores every action with them ([`expected_entropies`]).
    pub fn plan<S: Simulator>(
        &self,
        hypotheses: &Hypotheses,
        actions: &[S::Action],
        simulator: &mut S,
        rng: &mut dyn Rng,
    ) -> Result<Plan> {
        let truths = hypotheses.sample(self.samples, rng);
        expected_entropies(hypotheses, &truths, actions, simulator)
    }
}

/// The expected posterior entropy of every action for the given truths (hypothesis indices,
/// drawn by weight by the caller, repeats allowed): for each action one call of the
/// simulator with all the truths, then the mean over the truths of the entropy of
/// `w_j exp(l_kj)` normalised (the current entropy for a row marked
/// [`Batch::no_update`]).
///
/// Errors: `InvalidData` for no actions, no truths, a truth out of range, or a row of the
/// simulator's with NaN or `+inf` or that rules out every hypothesis; the simulator's own
/// errors as they are.
pub fn expected_entropies<S: Simulator>(
    hypotheses: &Hypotheses,
    truths: &[usize],
    actions: &[S::Action],
    simulator: &mut S,
) -> Result<Plan> {
    let bad = |reason: String| Error::InvalidData {
        what: "look-ahead",
        reason,
    };
    if actions.is_empty() {
        return Err(bad("no actions".into()));
    }
    if truths.is_empty() {
        return Err(bad("no truths".into()));
    }
    let n = hypotheses.len();
    if let Some(&t) = truths.iter().find(|&&t| t >= n) {
        return Err(bad(format!(
            "truth {t} is not a hypothesis (there are {n})"
        )));
    }
    let k = truths.len();
    let mut values = vec![0.0; k * n];
    let mut informative = vec![true; k];
    let mut scratch = vec![0.0; n];
    let current = hypotheses.entropy();
    let mut expected = Vec::with_capacity(actions.len());
    for (a, action) in actions.iter().enumerate() {
        values.iter_mut().for_each(|v| *v = 0.0);
        informative.iter_mut().for_each(|i| *i = true);
        let mut batch = Batch {
            values: &mut values,
            informative: &mut informative,
            hypotheses: n,
        };
        simulator.log_likelihoods(action, truths, &mut batch)?;
        let mut sum = 0.0;
        for (row, (ll, &inf)) in values.chunks_exact(n).zip(&informative).enumerate() {
            sum += if inf {
                hypotheses
                    .posterior_entropy_into(ll, &mut scratch)
                    .map_err(|e| match e {
                        Error::InvalidData { reason, .. } => {
                            bad(format!("action {a}, truth {row}: {reason}"))
                        }
                        other => other,
                    })?
            } else {
                current
            };
        }
        expected.push(sum / k as f64);
    }
    let best = expected
        .iter()
        .enumerate()
        .fold(0, |b, (i, &h)| if h < expected[b] { i } else { b });
    Ok(Plan {
        current,
        expected,
        best,
        truths: truths.to_vec(),
    })
}

#[cfg(test)]
// Index loops read as the sums they compute.
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn rng(seed: u64) -> rand_chacha::ChaCha8Rng {
        rand_chacha::ChaCha8Rng::seed_from_u64(seed)
    }

    /// A simulator from a table `p[a][j][r]` of reading probabilities, with the readings of
    /// the truths given per row (`readings[k]`): exact Bayes when the rows enumerate the
    /// readings in proportion to their probability.
    fn table_sim<'a>(
        p: &'a [Vec<Vec<f64>>],
        readings: &'a [Vec<usize>],
    ) -> impl Simulator<Action = usize> + 'a {
        from_fn(move |&a: &usize, truths: &[usize], batch: &mut Batch<'_>| {
            for k in 0..truths.len() {
                let r = readings[a][k];
                for (j, l) in batch.row_mut(k).iter_mut().enumerate() {
                    *l = p[a][j][r].ln();
                }
            }
            Ok(())
        })
    }

    #[test]
    fn informative_and_uninformative_actions_of_two_hypotheses() {
        // Two hypotheses 1/4, 3/4. Action 0 reads which one is true (perfectly informative),
        // action 1 reads the same for both (uninformative).
        let h = Hypotheses::new(&[0.25f64.ln(), 0.75f64.ln()]).unwrap();
        let prior = -(0.25 * 0.25f64.ln() + 0.75 * 0.75f64.ln());
        assert!((h.entropy() - prior).abs() < 1e-15);
        let mut sim = from_fn(|&a: &u8, truths: &[usize], batch: &mut Batch<'_>| {
            for (k, &t) in truths.iter().enumerate() {
                let row = batch.row_mut(k);
                if a == 0 {
                    row[1 - t] = f64::NEG_INFINITY;
                } else {
                    row.copy_from_slice(&[-0.7, -0.7]);
                }
            }
            Ok(())
        });
        let plan = expected_entropies(&h, &[0, 1, 1, 1], &[0u8, 1], &mut sim).unwrap();
        assert_eq!(plan.expected[0], 0.0);
        assert!((plan.expected[1] - prior).abs() < 1e-15);
        assert_eq!(plan.best, 0);
        assert!((plan.gains()[0] - prior).abs() < 1e-15 && plan.gains()[1].abs() < 1e-15);
        assert_eq!(plan.truths, vec![0, 1, 1, 1]);
    }

    #[test]
    fn a_noisy_two_hypothesis_reading_has_its_closed_form() {
        // Equal prior, a binary reading right with probability 0.9: every posterior is
        // (0.9, 0.1), whatever is read, so the expected entropy is H(0.9) exactly.
        let h = Hypotheses::new(&[0.0, 0.0]).unwrap();
        let p = vec![vec![vec![0.9, 0.1], vec![0.1, 0.9]]];
        let readings = vec![vec![0, 1, 0, 1]];
        let mut sim = table_sim(&p, &readings);
        let plan = expected_entropies(&h, &[0, 0, 1, 1], &[0], &mut sim).unwrap();
        let h09 = -(0.9 * 0.9f64.ln() + 0.1 * 0.1f64.ln());
        assert!((plan.expected[0] - h09).abs() < 1e-15);
        assert!((plan.current - 2f64.ln()).abs() < 1e-15);
    }

    #[test]
    fn exact_expected_entropy_never_exceeds_the_prior() {
        // Integer weights and reading probabilities on a grid of 1/10, enumerated exactly:
        // truth j with reading r appears w_j * 10 p(r | j) times, so the mean over the rows is
        // the exact expectation E_z[H(posterior)], which is at most H(prior) and equals the
        // direct sum over readings.
        let mut g = rng(11);
        for _case in 0..200 {
            let n = g.random_range(2..6usize);
            let readings = g.random_range(2..4usize);
            let w: Vec<usize> = (0..n).map(|_| g.random_range(1..5)).collect();
            let mut p = vec![vec![vec![0.0; readings]; n]];
            let mut counts = vec![vec![0usize; readings]; n];
            for j in 0..n {
                // Ten tenths spread over the readings.
                for _ in 0..10 {
                    counts[j][g.random_range(0..readings)] += 1;
                }
                for r in 0..readings {
                    p[0][j][r] = counts[j][r] as f64 / 10.0;
                }
            }
            let (mut truths, mut rows) = (Vec::new(), Vec::new());
            for j in 0..n {
                for r in 0..readings {
                    for _ in 0..w[j] * counts[j][r] {
                        truths.push(j);
                        rows.push(r);
                    }
                }
            }
            let lw: Vec<f64> = w.iter().map(|&v| (v as f64).ln()).collect();
            let h = Hypotheses::new(&lw).unwrap();
            let rows = vec![rows];
            let mut sim = table_sim(&p, &rows);
            let plan = expected_entropies(&h, &truths, &[0], &mut sim).unwrap();
            assert!(plan.expected[0] <= plan.current + 1e-12, "{plan:?}");
            // The direct sum: sum_r P(r) H(post_r).
            let total: usize = w.iter().sum();
            let mut direct = 0.0;
            for r in 0..readings {
                let joint: Vec<f64> = (0..n)
                    .map(|j| w[j] as f64 / total as f64 * p[0][j][r])
                    .collect();
                let pr: f64 = joint.iter().sum();
                if pr > 0.0 {
                    let post: Vec<f64> = joint.iter().map(|v| v / pr).collect();
                    direct += pr * entropy(&post);
                }
            }
            assert!(
                (plan.expected[0] - direct).abs() < 1e-12,
                "{} {direct}",
                plan.expected[0]
            );
        }
    }

    #[test]
    fn sampled_expected_entropy_converges_below_the_prior() {
        // Noisy readings drawn by the simulator: with many truths the estimate is close to the
        // exact value and below the prior entropy.
        let lw = [0.5f64.ln(), 0.3f64.ln(), 0.2f64.ln()];
        let h = Hypotheses::new(&lw).unwrap();
        let p = [[0.8, 0.2], [0.5, 0.5], [0.1, 0.9]];
        let mut noise = rng(5);
        let mut sim = from_fn(|_: &(), truths: &[usize], batch: &mut Batch<'_>| {
            for (k, &t) in truths.iter().enumerate() {
                let r = usize::from(noise.random::<f64>() >= p[t][0]);
                for (j, l) in batch.row_mut(k).iter_mut().enumerate() {
                    *l = p[j][r].ln();
                }
            }
            Ok(())
        });
        let plan = Lookahead::new(40_000)
            .unwrap()
            .plan(&h, &[()], &mut sim, &mut rng(6))
            .unwrap();
        let mut exact = 0.0;
        for r in 0..2 {
            let joint: Vec<f64> = (0..3).map(|j| lw[j].exp() * p[j][r]).collect();
            let pr: f64 = joint.iter().sum();
            exact += pr * entropy(&joint.iter().map(|v| v / pr).collect::<Vec<_>>());
        }
        assert!(exact < plan.current - 0.05);
        assert!(
            (plan.expected[0] - exact).abs() < 0.01,
            "{} {exact}",
            plan.expected[0]
        );
    }

    #[test]
    fn blocked_truths_keep_the_prior_and_ties_go_to_the_lowest_index() {
        let h = Hypotheses::new(&[0.0, 0.0, 0.0, 0.0]).unwrap();
        // Actions 0 and 2 identical and informative for truths 0 and 1 only (blocked for the
        // others); action 1 blocked for every truth.
        let mut sim = from_fn(|&a: &usize, truths: &[usize], batch: &mut Batch<'_>| {
            for (k, &t) in truths.iter().enumerate() {
                if a == 1 || t >= 2 {
                    batch.no_update(k);
                    // Whatever is in a blocked row is not read.
                    batch.row_mut(k).fill(f64::NAN);
                } else {
                    for (j, l) in batch.row_mut(k).iter_mut().enumerate() {
                        *l = if j == t { 0.0 } else { f64::NEG_INFINITY };
                    }
                }
            }
            Ok(())
        });
        let plan = expected_entropies(&h, &[0, 1, 2, 3], &[0, 1, 2], &mut sim).unwrap();
        let prior = 4f64.ln();
        assert!((plan.expected[0] - prior / 2.0).abs() < 1e-15);
        assert_eq!(plan.expected[1], plan.current);
        assert_eq!(plan.expected[0], plan.expected[2]);
        assert_eq!(plan.best, 0);
    }

    #[test]
    fn sampling_follows_the_weights_and_skips_zero_weights() {
        let h = Hypotheses::new(&[f64::NEG_INFINITY, 0.0, 2f64.ln(), f64::NEG_INFINITY]).unwrap();
        let draws = h.sample(30_000, &mut rng(2));
        let mut c = [0usize; 4];
        draws.iter().for_each(|&i| c[i] += 1);
        assert_eq!((c[0], c[3]), (0, 0));
        let f = c[2] as f64 / 30_000.0;
        assert!((f - 2.0 / 3.0).abs() < 0.01, "{f}");
        // The same generator state gives the same draws.
        assert_eq!(h.sample(50, &mut rng(9)), h.sample(50, &mut rng(9)));
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(Hypotheses::new(&[]).is_err());
        assert!(Hypotheses::new(&[0.0, f64::NAN]).is_err());
        assert!(Hypotheses::new(&[0.0, f64::INFINITY]).is_err());
        assert!(Hypotheses::new(&[f64::NEG_INFINITY; 3]).is_err());
        assert!(matches!(
            Lookahead::new(0),
            Err(Error::InvalidParameter {
                name: "samples",
                ..
            })
        ));
        let h = Hypotheses::new(&[0.0, -1.0]).unwrap();
        assert!(h.posterior_entropy(&[0.0]).is_err());
        assert!(h.posterior_entropy(&[f64::NEG_INFINITY; 2]).is_err());
        assert!(h.posterior_entropy(&[0.0, f64::INFINITY]).is_err());
        assert_eq!(h.posterior_entropy(&[0.0, f64::NEG_INFINITY]).unwrap(), 0.0);
        let fill = |v: f64| {
            from_fn(move |_: &(), _: &[usize], batch: &mut Batch<'_>| {
                batch.values_mut().fill(v);
                Ok(())
            })
        };
        for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let e = expected_entropies(&h, &[0], &[()], &mut fill(v));
            assert!(matches!(e, Err(Error::InvalidData { .. })), "{v}: {e:?}");
        }
        assert!(expected_entropies(&h, &[], &[()], &mut fill(0.0)).is_err());
        assert!(expected_entropies(&h, &[2], &[()], &mut fill(0.0)).is_err());
        assert!(expected_entropies::<FromFn<(), _>>(&h, &[0], &[], &mut fill(0.0)).is_err());
        // The simulator's own error comes back as it is.
        let mut failing = from_fn(|_: &(), _: &[usize], _: &mut Batch<'_>| {
            Err(Error::InvalidParameter {
                name: "action",
                reason: "unknown".into(),
            })
        });
        assert!(matches!(
            expected_entropies(&h, &[0], &[()], &mut failing),
            Err(Error::InvalidParameter { name: "action", .. })
        ));
    }
}
