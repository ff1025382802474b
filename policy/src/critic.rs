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

use crate::error::{Error, Result};
use crate::gmm::{Conditioner, EmConfig, FitReport, Gmm, Samples, checked_weights};

/// Leaves of the [`KdTree`] hold at most this many points (scanned linearly).
const LEAF: usize = 8;

/// The relative ridge added to the slope entries of the local normal equations.
const RIDGE: f64 = 1e-12;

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

// ---------------------------------------------------------------------------------------------
// kd-tree

/// A static kd-tree over `n` points of dimension `d` for exact `p`-nearest-neighbour queries
/// in the Euclidean distance.
///
/// The tree is implicit: the points are permuted so that every node is a contiguous range
/// whose middle element is the splitting point (a median along the axis of widest spread of
/// the range); ranges of at most 8 points are leaves.
#[derive(Clone, Debug)]
pub struct KdTree {
    dim: usize,
    /// The points in tree order, row-major.
    points: Vec<f64>,
    /// The original index of every point in tree order.
    index: Vec<usize>,
    /// The tree position of every original index.
    position: Vec<usize>,
    /// The splitting axis of the node whose middle element is at this position.
    axis: Vec<usize>,
}

impl KdTree {
    /// Builds the tree over row-major `points` of dimension `dim`. Errors (`InvalidData`) on
    /// no point, ragged rows, a zero dimension or a non-finite value.
    pub fn new(points: &[f64], dim: usize) -> Result<KdTree> {
        let n = check_points(points, dim, "kd-tree")?;
        let mut order: Vec<usize> = (0..n).collect();
        let mut axis = vec![0; n];
        build(points, dim, &mut order, 0, &mut axis);
        let mut sorted = Vec::with_capacity(n * dim);
        let mut position = vec![0; n];
        for (t, &i) in order.iter().enumerate() {
            sorted.extend_from_slice(&points[i * dim..(i + 1) * dim]);
            position[i] = t;
        }
        Ok(KdTree {
            dim,
            points: sorted,
            index: order,
            position,
            axis,
        })
    }

    /// The dimension of the points.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The number of points.
    pub fn len(&self) -> usize {
        self.index.len()
    }

    /// Whether the tree holds no point (never, since construction needs one).
    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// The `p` points nearest to `query` (all of them if there are fewer), written to `out`
    /// as `(index, squared distance)` in increasing distance; `out` is cleared first. Exact.
    /// Errors (`InvalidData`) on a query of the wrong dimension or with a non-finite value.
    pub fn nearest(&self, query: &[f64], p: usize, out: &mut Vec<(usize, f64)>) -> Result<()> {
        if query.len() != self.dim {
            return Err(invalid(
                "nearest neighbours",
                format!(
                    "a query of dimension {} for points of {}",
                    query.len(),
                    self.dim
                ),
            ));
        }
        if !query.iter().all(|v| v.is_finite()) {
            return Err(invalid("nearest neighbours", "non-finite query".into()));
        }
        out.clear();
        if p == 0 {
            return Ok(());
        }
        self.search(query, p, 0, self.len(), out);
        for e in out.iter_mut() {
            e.0 = self.index[e.0];
        }
        Ok(())
    }

    /// Squared distance from `q` to the point at tree position `i`.
    fn dist2(&self, q: &[f64], i: usize) -> f64 {
        self.points[i * self.dim..(i + 1) * self.dim]
            .iter()
            .zip(q)
            .map(|(a, b)| (a - b) * (a - b))
            .sum()
    }

    /// Offers the point at tree position `i` to the sorted candidate list of at most `p`.
    fn offer(&self, q: &[f64], i: usize, p: usize, out: &mut Vec<(usize, f64)>) {
        let s = self.dist2(q, i);
        if out.len() == p {
            if s >= out[p - 1].1 {
                return;
            }
            out.pop();
        }
        let at = out.partition_point(|e| e.1 <= s);
        out.insert(at, (i, s));
    }

    /// Searches the node over tree positions `lo..hi`.
    fn search(&self, q: &[f64], p: usize, lo: usize, hi: usize, out: &mut Vec<(usize, f64)>) {
        if hi - lo <= LEAF {
            for i in lo..hi {
                self.offer(q, i, p, out);
            }
            return;
        }
        let m = lo + (hi - lo) / 2;
        let a = self.axis[m];
        let diff = q[a] - self.points[m * self.dim + a];
        let (first, second) = if diff < 0.0 {
            ((lo, m), (m + 1, hi))
        } else {
            ((m + 1, hi), (lo, m))
        };
        self.search(q, p, first.0, first.1, out);
        self.offer(q, m, p, out);
        if out.len() < p || diff * diff < out[p - 1].1 {
            self.search(q, p, second.0, second.1, out);
        }
    }
}

/// Orders `order` (original indices, the node starting at tree position `start`) into an
/// implicit kd-tree, recording the splitting axes.
fn build(points: &[f64], d: usize, order: &mut [usize], start: usize, axis: &mut [usize]) {
    let n = order.len();
    if n <= LEAF {
        return;
    }
    // The axis of widest spread.
    let mut best = (f64::NEG_INFINITY, 0);
    for a in 0..d {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for &i in order.iter() {
            let v = points[i * d + a];
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if hi - lo > best.0 {
            best = (hi - lo, a);
        }
    }
    let a = best.1;
    let m = n / 2;
    order.select_nth_unstable_by(m, |&i, &j| points[i * d + a].total_cmp(&points[j * d + a]));
    axis[start + m] = a;
    let (left, rest) = order.split_at_mut(m);
    build(points, d, left, start, axis);
    build(points, d, &mut rest[1..], start + m + 1, axis);
}

// ---------------------------------------------------------------------------------------------
// Locally weighted regression

/// Locally weighted regression (thesis, eq. 4.3-4.4; Atkeson et al. 1997): a memory-based
/// estimate of a scalar function from samples `(x_i, y_i)`.
///
/// A query at `x` takes the `p` nearest samples in the metric of the bandwidths
/// `h_1, ..., h_d` and weighs them by `w_i = exp(-1/2 (x - x_i)^T D^-1 (x - x_i))` with
/// `D = diag(h_1^2, ..., h_d^2)` (eq. 4.3). The estimate is the intercept `beta_0` of the
/// local linear model `y = beta_0 + beta^T (x_i - x)` fitted by weighted least squares
/// (eq. 4.4, with the inputs centred on the query so that the intercept is the estimate).
///
/// The weights are taken relative to the nearest neighbour (a common factor cancels in the
/// least squares), so that a query far from every sample does not underflow. The slopes are
/// solved for with the scaled inputs centred on their weighted mean (the intercept then
/// follows from the weighted means), and a ridge of `1e-12` times the total weight plus the
/// trace of the weighted scatter on the slope system keeps it solvable for fewer than
/// `d + 1` neighbours or neighbours on a lower-dimensional set (a single neighbour gives its
/// own target). Should it still fail, the estimate is the weighted mean of the neighbours.
///
/// ## Sample weights
/// A regression built by [`Lwr::with_weights`] multiplies the kernel weight of every sample
/// `i` by its own weight `c_i >= 0` in every local fit: `w_i = c_i exp(-1/2 (x - x_i)^T D^-1
/// (x - x_i))`, formed in log space relative to the largest `w_i` of the neighbourhood. The
/// neighbours are still the `p` nearest samples whatever their weights, so a sample of weight
/// zero takes a neighbour's place without contributing to the fit; a neighbourhood whose
/// weights are all zero falls back to the unweighted estimate over the same neighbours. With
/// all weights one the estimates are exactly those of [`Lwr::new`].
#[derive(Clone, Debug)]
pub struct Lwr {
    tree: KdTree,
    /// `1 / h_j`.
    inv_bandwidth: Vec<f64>,
    targets: Vec<f64>,
    neighbours: usize,
    /// The sample weights and their logarithms, if any.
    weights: Option<(Vec<f64>, Vec<f64>)>,
}

/// The estimate at one query as a linear combination of the targets.
#[derive(Clone, Debug, Default)]
struct Smoother {
    index: Vec<usize>,
    coefficient: Vec<f64>,
}

impl Smoother {
    fn apply(&self, y: &[f64]) -> f64 {
        self.index
            .iter()
            .zip(&self.coefficient)
            .map(|(&i, c)| c * y[i])
            .sum()
    }
}

impl Lwr {
    /// A regression over the row-major `inputs` (dimension `dim`) and their `targets`, with
    /// the bandwidths `h_j` (one per dimension, positive and finite, in input units) and
    /// `neighbours = p >= 1` (more than the samples means all of them). Errors:
    /// `InvalidParameter` on a bad bandwidth or `p`, `InvalidData` on bad inputs or targets.
    pub fn new(
        inputs: &[f64],
        dim: usize,
        targets: &[f64],
        bandwidths: &[f64],
        neighbours: usize,
    ) -> Result<Lwr> {
        let n = check_points(inputs, dim, "locally weighted regression")?;
        if bandwidths.len() != dim {
            return Err(param(
                "bandwidths",
                format!("{} bandwidths for dimension {dim}", bandwidths.len()),
            ));
        }
        check_regression(bandwidths, neighbours)?;
        check_targets(targets, n)?;
        let inv_bandwidth: Vec<f64> = bandwidths.iter().map(|h| 1.0 / h).collect();
        let scaled: Vec<f64> = inputs
            .chunks_exact(dim)
            .flat_map(|x| x.iter().zip(&inv_bandwidth).map(|(v, s)| v * s))
            .collect();
        let tree = KdTree::new(&scaled, dim)?;
        Ok(Lwr {
            tree,
            inv_bandwidth,
            targets: targets.to_vec(),
            neighbours,
            weights: None,
        })
    }

    /// A regression as [`Lwr::new`] with one weight per sample multiplying its kernel weight
    /// in every local fit (see the type's docs: a neighbourhood of weights all zero falls back
    /// to the unweighted estimate). The weights are finite and non-negative with a positive
    /// total; errors (`InvalidData`) otherwise or on a number of weights other than that of
    /// the samples, and as [`Lwr::new`].
    pub fn with_weights(
        inputs: &[f64],
        dim: usize,
        targets: &[f64],
        bandwidths: &[f64],
        neighbours: usize,
        weights: &[f64],
    ) -> Result<Lwr> {
        let mut lwr = Lwr::new(inputs, dim, targets, bandwidths, neighbours)?;
        lwr.set_weights(weights)?;
        Ok(lwr)
    }

    /// Sets the sample weights (checked as in [`Lwr::with_weights`]).
    fn set_weights(&mut self, weights: &[f64]) -> Result<()> {
        let (w, _) = checked_weights(self.len(), Some(weights), "locally weighted regression")?;
        let log: Vec<f64> = w.iter().map(|v| v.ln()).collect();
        self.weights = Some((w, log));
        Ok(())
    }

    /// The sample weights of a regression built by [`Lwr::with_weights`] (`None` when
    /// unweighted), in the order of the inputs.
    pub fn weights(&self) -> Option<&[f64]> {
        self.weights.as_ref().map(|(w, _)| w.as_slice())
    }

    /// The input dimension.
    pub fn dim(&self) -> usize {
        self.tree.dim()
    }

    /// The number of samples.
    pub fn len(&self) -> usize {
        self.targets.len()
    }

    /// Whether there is no sample (never, since construction needs one).
    pub fn is_empty(&self) -> bool {
        self.targets.is_empty()
    }

    /// The targets `y_i`, in the order of the inputs.
    pub fn targets(&self) -> &[f64] {
        &self.targets
    }

    /// Replaces the targets, keeping the inputs (and the neighbour structure). Errors
    /// (`InvalidData`) on a wrong number of targets or a non-finite one.
    pub fn set_targets(&mut self, targets: &[f64]) -> Result<()> {
        check_targets(targets, self.len())?;
        self.targets.copy_from_slice(targets);
        Ok(())
    }

    /// The estimate at `x` (eq. 4.4). Errors (`InvalidData`) on a query of the wrong
    /// dimension or with a non-finite value.
    pub fn predict(&self, x: &[f64]) -> Result<f64> {
        let mut scratch = Scratch::default();
        let mut s = Smoother::default();
        self.smoother(x, &mut scratch, &mut s)?;
        Ok(s.apply(&self.targets))
    }

    /// The estimate at `x` as a linear combination of the targets, into `s`.
    fn smoother(&self, x: &[f64], scratch: &mut Scratch, s: &mut Smoother) -> Result<()> {
        let d = self.dim();
        if x.len() != d {
            return Err(invalid(
                "locally weighted regression",
                format!("a query of dimension {} for inputs of {d}", x.len()),
            ));
        }
        scratch.query.clear();
        scratch
            .query
            .extend(x.iter().zip(&self.inv_bandwidth).map(|(v, s)| v * s));
        self.tree
            .nearest(&scratch.query, self.neighbours, &mut scratch.near)?;
        let near = &scratch.near;
        let d0 = near.first().map_or(0.0, |e| e.1);
        // Weights (eq. 4.3) relative to the nearest neighbour; with sample weights, the log
        // kernel plus the log sample weight relative to the largest of the neighbourhood
        // (all ones leave the kernel weights bit for bit: ln 1 = 0 and the largest is the
        // nearest's 0).
        s.index.clear();
        s.coefficient.clear();
        let log_sample = self.weights.as_ref().map(|(_, l)| l.as_slice());
        let largest = log_sample.map_or(f64::NEG_INFINITY, |l| {
            near.iter()
                .map(|&(i, s2)| -0.5 * (s2 - d0) + l[i])
                .fold(f64::NEG_INFINITY, f64::max)
        });
        let mut total = 0.0;
        for &(i, s2) in near {
            let w = match log_sample {
                // A neighbourhood of weights all zero falls back to the unweighted kernel.
                Some(l) if largest > f64::NEG_INFINITY => (-0.5 * (s2 - d0) + l[i] - largest).exp(),
                _ => (-0.5 * (s2 - d0)).exp(),
            };
            s.index.push(i);
            s.coefficient.push(w);
            total += w;
        }
        // The local linear model in the scaled inputs z_i = (x_i - x) / h, centred on their
        // weighted mean zbar: y = ybar + beta^T (z - zbar), so the intercept at the query is
        // beta_0 = ybar - beta^T zbar with beta = S^-1 sum_i w_i (z_i - zbar) y_i and S the
        // weighted scatter (plus the ridge). As a combination of the targets:
        // coefficient_i = w_i (1 / W - g^T (z_i - zbar)), g = S^-1 zbar.
        let z = &mut scratch.z;
        z.clear();
        let zbar = &mut scratch.g;
        zbar.clear();
        zbar.resize(d, 0.0);
        for (&i, &w) in s.index.iter().zip(&s.coefficient) {
            let xi = &self.tree.points[self.tree_position(i) * d..][..d];
            for ((zb, p), q) in zbar.iter_mut().zip(xi).zip(&scratch.query) {
                z.push(p - q);
                *zb += w * (p - q) / total;
            }
        }
        for zi in z.chunks_exact_mut(d) {
            zi.iter_mut().zip(zbar.iter()).for_each(|(v, b)| *v -= b);
        }
        let a = &mut scratch.a;
        a.clear();
        a.resize(d * d, 0.0);
        for (ci, &w) in z.chunks_exact(d).zip(&s.coefficient) {
            for r in 0..d {
                for c in 0..=r {
                    a[r * d + c] += w * ci[r] * ci[c];
                }
            }
        }
        let trace: f64 = (0..d).map(|r| a[r * d + r]).sum();
        for r in 0..d {
            a[r * d + r] += RIDGE * (total + trace);
            for c in 0..r {
                a[c * d + r] = a[r * d + c];
            }
        }
        scratch.l.clear();
        scratch.l.resize(d * d, 0.0);
        let solved = crate::gmm::cholesky(a, d, &mut scratch.l).is_some() && {
            // g = S^-1 zbar by forward and back substitution, in place.
            let (l, g) = (&scratch.l, &mut *zbar);
            for r in 0..d {
                let mut v = g[r];
                for c in 0..r {
                    v -= l[r * d + c] * g[c];
                }
                g[r] = v / l[r * d + r];
            }
            for r in (0..d).rev() {
                let mut v = g[r];
                for c in r + 1..d {
                    v -= l[c * d + r] * g[c];
                }
                g[r] = v / l[r * d + r];
            }
            g.iter().all(|v| v.is_finite())
        };
        for (k, w) in s.coefficient.iter_mut().enumerate() {
            let slope = if solved {
                z[k * d..(k + 1) * d]
                    .iter()
                    .zip(zbar.iter())
                    .map(|(a, b)| a * b)
                    .sum::<f64>()
            } else {
                // The weighted mean.
                0.0
            };
            *w *= 1.0 / total - slope;
        }
        Ok(())
    }

    /// The tree position of the sample of original index `i`.
    fn tree_position(&self, i: usize) -> usize {
        self.tree.position[i]
    }
}

/// Scratch buffers of one local fit.
#[derive(Clone, Debug, Default)]
struct Scratch {
    query: Vec<f64>,
    near: Vec<(usize, f64)>,
    a: Vec<f64>,
    l: Vec<f64>,
    z: Vec<f64>,
    g: Vec<f64>,
}

fn check_targets(targets: &[f64], n: usize) -> Result<()> {
    if targets.len() != n {
        return Err(invalid(
            "locally weighted regression",
            format!("{} targets for {n} inputs", targets.len()),
        ));
    }
    if let Some(i) = targets.iter().position(|v| !v.is_finite()) {
        return Err(invalid(
            "locally weighted regression",
            format!("target {i} is {}", targets[i]),
        ));
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Fitted policy evaluation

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
    fn belief(&self, i: usize) -> &'a [f64] {
        &self.beliefs[i * self.dim..(i + 1) * self.dim]
    }

    /// The belief features after transition `i` (`i < len()`).
    fn next(&self, i: usize) -> &'a [f64] {
        &self.next[i * self.dim..(i + 1) * self.dim]
    }

    /// The reward of transition `i` (`i < len()`).
    fn reward(&self, i: usize) -> f64 {
        self.rewards[i]
    }

    /// Whether transition `i` (`i < len()`) ended its episode.
    fn terminal(&self, i: usize) -> bool {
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

// ---------------------------------------------------------------------------------------------
// Temporal-difference errors and Q-EM

/// The temporal-difference errors of the critic (section 4.5.3, eq. 4.8):
/// `delta_i = r_i + gamma V(b'_i) - V(b_i)` (`V(b'_i) = 0` after a terminal transition), the
/// estimates of the advantage `A^pi(b_i, u_i)`. Errors (`InvalidParameter`) on `gamma` outside
/// `(0, 1]`, (`InvalidData`) on a belief dimension other than the value function's.
pub fn td_errors(value: &Lwr, data: &Transitions<'_>, gamma: f64) -> Result<Vec<f64>> {
    if !(gamma > 0.0 && gamma <= 1.0) {
        return Err(param("gamma", format!("must be in (0, 1], got {gamma}")));
    }
    let (mut scratch, mut s) = (Scratch::default(), Smoother::default());
    let mut at = |x: &[f64]| -> Result<f64> {
        value.smoother(x, &mut scratch, &mut s)?;
        Ok(s.apply(&value.targets))
    };
    (0..data.len())
        .map(|i| {
            let after = if data.terminal(i) {
                0.0
            } else {
                at(data.next(i))?
            };
            Ok(data.reward(i) + gamma * after - at(data.belief(i))?)
        })
        .collect()
}

/// Rescales values (temporal-difference errors) linearly to `[0, 1]`: the least to 0, the
/// greatest to 1, so that they can weigh the Q-EM update, which allows no negative weight
/// (section 4.5.3). When all are equal they all map to 1 (every sample keeps its full
/// weight). Errors (`InvalidData`) on no value or a non-finite one.
pub fn rescale_unit(values: &[f64]) -> Result<Vec<f64>> {
    if values.is_empty() {
        return Err(invalid("rescaling", "no value".into()));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(invalid("rescaling", format!("value {i} is {}", values[i])));
    }
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let span = hi - lo;
    if span <= 0.0 {
        return Ok(vec![1.0; values.len()]);
    }
    Ok(values
        .iter()
        .map(|v| ((v - lo) / span).clamp(0.0, 1.0))
        .collect())
}

/// Q-EM (section 4.5.3, appendix eq. 4.19-4.22): EM on the samples `x = (x_dot, b)` of a
/// mixture policy with every sample weighted by its (rescaled) temporal-difference error in
/// place of `Q^pi`.
///
/// This is [`Gmm::fit_from_mixture`] with `td_weights` as the sample weights, started from
/// `initial` (the policy being improved): the first E step takes the responsibilities
/// eq. 4.20 of `initial`, and every M step, with sample weights `q_m`, is exactly the
/// weighted update of eq. 4.19 (means), eq. 4.21 (covariances, about the updated means) and
/// eq. 4.22 (weights, normalised by the total weight), plus `config.covariance_floor` on the
/// diagonal of every covariance; E and M steps then alternate until the weighted
/// log-likelihood settles. `config.components` is ignored (the number of components is that
/// of `initial`). Equal weights leave a mixture that EM has converged on where it is.
///
/// `td_weights` are one per sample, finite and non-negative with a positive total (the output
/// of [`rescale_unit`]); errors (`InvalidData`) otherwise or when the data's dimension is not
/// that of `initial`.
pub fn q_em(
    data: Samples<'_>,
    td_weights: &[f64],
    initial: &Gmm,
    config: &EmConfig,
) -> Result<(Gmm, FitReport)> {
    if data.dim() != initial.dim() {
        return Err(invalid(
            "Q-EM",
            format!(
                "samples of dimension {} for a mixture of {}",
                data.dim(),
                initial.dim()
            ),
        ));
    }
    Gmm::fit_from_mixture(data, Some(td_weights), initial, config)
}

// ---------------------------------------------------------------------------------------------
// Offline actor-critic iteration

/// `ln(2 pi)`.
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// `ln sum_k exp(v_k)` (`-inf` for no value or all `-inf`).
fn log_sum_exp(v: &[f64]) -> f64 {
    let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !m.is_finite() {
        return m;
    }
    m + v.iter().map(|x| (x - m).exp()).sum::<f64>().ln()
}

/// The conditional density of the action given the belief of a mixture over `(u, b)`
/// (eq. 3.10): `ln pi(u | b) = ln sum_k pi_k|b N(u; mu_k|b, Sigma_k|b)`, from a
/// [`Conditioner`] with the inverse Cholesky factors of the conditional covariances (which
/// do not depend on `b`) computed once.
struct ActionDensity {
    conditioner: Conditioner,
    /// Per component, the inverse Cholesky factor of `Sigma_k|b` (row-major) and
    /// `-1/2 (d_u ln 2 pi + ln |Sigma_k|b|)`, filled by the first query.
    factors: Option<(Vec<f64>, Vec<f64>)>,
    diff: Vec<f64>,
    log_terms: Vec<f64>,
}

impl ActionDensity {
    fn new(gmm: &Gmm, belief: &[usize], action: &[usize]) -> Result<Self> {
        Ok(ActionDensity {
            conditioner: Conditioner::with_output(gmm, belief, action)?,
            factors: None,
            diff: vec![0.0; action.len()],
            log_terms: vec![0.0; gmm.len()],
        })
    }

    /// `ln pi(u | b)`, the action `u` and the belief `b` in the order of the output and given
    /// dimensions.
    fn log_density(&mut self, u: &[f64], b: &[f64]) -> Result<f64> {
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
    /// the first round): the last entry of the Q-EM [`FitReport`].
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
        let du = self.action.len();
        let action = |i: usize| &actions[i * du..(i + 1) * du];

        // ln pi_behaviour(u_i | b_i), once.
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

            // The importance ratios of the new policy, clipped in log space, mean one.
            let mut density = ActionDensity::new(&next, &self.belief, &self.action)?;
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gmm::tests::normal;
    use nalgebra::{DMatrix, DVector};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn uniform(n: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
        (0..n).map(|_| rng.random::<f64>()).collect()
    }

    #[test]
    fn critic_kd_tree_matches_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for &(n, d) in &[(1, 2), (7, 1), (500, 3), (300, 5)] {
            let pts = uniform(n * d, &mut rng);
            let tree = KdTree::new(&pts, d).unwrap();
            assert_eq!(tree.len(), n);
            let mut out = Vec::new();
            for _ in 0..40 {
                let q: Vec<f64> = (0..d).map(|_| 1.4 * rng.random::<f64>() - 0.2).collect();
                let mut brute: Vec<(usize, f64)> = pts
                    .chunks_exact(d)
                    .enumerate()
                    .map(|(i, x)| (i, x.iter().zip(&q).map(|(a, b)| (a - b) * (a - b)).sum()))
                    .collect();
                brute.sort_by(|a, b| a.1.total_cmp(&b.1));
                for p in [1, 5, 17, n + 3] {
                    tree.nearest(&q, p, &mut out).unwrap();
                    let want = &brute[..p.min(n)];
                    assert_eq!(out.len(), want.len());
                    for (a, b) in out.iter().zip(want) {
                        assert_eq!(a.0, b.0);
                        assert!((a.1 - b.1).abs() < 1e-15);
                    }
                }
            }
        }
    }

    #[test]
    fn critic_kd_tree_rejects_bad_input() {
        assert!(matches!(
            KdTree::new(&[], 2),
            Err(Error::InvalidData { .. })
        ));
        assert!(KdTree::new(&[1.0, 2.0, 3.0], 2).is_err());
        assert!(KdTree::new(&[1.0, f64::NAN], 2).is_err());
        let tree = KdTree::new(&[0.0, 0.0, 1.0, 1.0], 2).unwrap();
        let mut out = Vec::new();
        assert!(tree.nearest(&[0.0], 1, &mut out).is_err());
        assert!(tree.nearest(&[0.0, f64::INFINITY], 1, &mut out).is_err());
        tree.nearest(&[0.0, 0.0], 0, &mut out).unwrap();
        assert!(out.is_empty());
    }

    #[test]
    fn critic_lwr_reproduces_a_linear_function() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 200;
        let x: Vec<f64> = (0..2 * n)
            .map(|_| 4.0 * rng.random::<f64>() - 2.0)
            .collect();
        let f = |p: &[f64]| 2.0 + 3.0 * p[0] - p[1];
        let y: Vec<f64> = x.chunks_exact(2).map(f).collect();
        let lwr = Lwr::new(&x, 2, &y, &[0.3, 0.5], 12).unwrap();
        for _ in 0..30 {
            let q = [
                3.0 * rng.random::<f64>() - 1.5,
                3.0 * rng.random::<f64>() - 1.5,
            ];
            assert!((lwr.predict(&q).unwrap() - f(&q)).abs() < 1e-9);
        }
        // Far from every sample the weights do not underflow: the estimate stays finite.
        assert!(lwr.predict(&[40.0, -25.0]).unwrap().is_finite());
    }

    #[test]
    fn critic_lwr_fits_a_sine() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let x: Vec<f64> = (0..300)
            .map(|_| 2.0 * std::f64::consts::PI * rng.random::<f64>())
            .collect();
        let y: Vec<f64> = x.iter().map(|v| v.sin()).collect();
        let lwr = Lwr::new(&x, 1, &y, &[0.1], 10).unwrap();
        let mut worst: f64 = 0.0;
        for i in 0..100 {
            let q = 0.5 + 5.0 * i as f64 / 99.0;
            worst = worst.max((lwr.predict(&[q]).unwrap() - q.sin()).abs());
        }
        // The bias of a local linear fit is about h^2 |f''| / 2 = 5e-3 at most.
        assert!(worst < 5e-3, "worst error {worst}");
    }

    #[test]
    fn critic_lwr_degenerate_neighbourhoods_do_not_fail() {
        // One neighbour, and collinear points in 2D: the ridge keeps the fit defined.
        let x = [0.0, 0.0, 1.0, 1.0, 2.0, 2.0];
        let y = [1.0, 2.0, 3.0];
        let one = Lwr::new(&x, 2, &y, &[1.0, 1.0], 1).unwrap();
        let v = one.predict(&[1.1, 0.9]).unwrap();
        assert!((v - 2.0).abs() < 1e-9, "{v}");
        let line = Lwr::new(&x, 2, &y, &[1.0, 1.0], 3).unwrap();
        let v = line.predict(&[1.5, 1.5]).unwrap();
        assert!((v - 2.5).abs() < 1e-6, "{v}");
    }

    #[test]
    fn critic_lwr_validates() {
        let x = [0.0, 1.0];
        let y = [0.0, 1.0];
        assert!(matches!(
            Lwr::new(&x, 1, &y, &[0.0], 2),
            Err(Error::InvalidParameter {
                name: "bandwidths",
                ..
            })
        ));
        assert!(Lwr::new(&x, 1, &y, &[f64::NAN], 2).is_err());
        assert!(Lwr::new(&x, 1, &y, &[1.0, 1.0], 2).is_err());
        assert!(matches!(
            Lwr::new(&x, 1, &y, &[1.0], 0),
            Err(Error::InvalidParameter {
                name: "neighbours",
                ..
            })
        ));
        assert!(Lwr::new(&x, 1, &[0.0], &[1.0], 2).is_err());
        let mut lwr = Lwr::new(&x, 1, &y, &[1.0], 2).unwrap();
        assert!(lwr.set_targets(&[f64::NAN, 0.0]).is_err());
        assert!(lwr.predict(&[0.0, 0.0]).is_err());
    }

    /// A chain of states `0..=n` with the goal at 0: every state moves one toward it with
    /// reward -1; the goal is absorbing with reward 0.
    fn chain(n: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<bool>) {
        let b: Vec<f64> = (0..=n).map(|s| s as f64).collect();
        let next: Vec<f64> = (0..=n).map(|s| s.saturating_sub(1) as f64).collect();
        let r: Vec<f64> = (0..=n).map(|s| if s == 0 { 0.0 } else { -1.0 }).collect();
        let t: Vec<bool> = (0..=n).map(|s| s == 0).collect();
        (b, r, next, t)
    }

    #[test]
    fn critic_fitted_evaluation_on_a_chain() {
        let n = 20;
        let (b, r, next, t) = chain(n);
        let data = Transitions::new(1, &b, &r, &next, &t).unwrap();
        for gamma in [1.0, 0.9] {
            let fpe = FittedPolicyEvaluation::new(gamma, 1e-10, 200, &[0.15], 3).unwrap();
            let fit = fpe.evaluate(&data).unwrap();
            assert!(fit.converged, "gamma {gamma}: residual {}", fit.residual);
            assert!(fit.sweeps <= 200 && fit.residual < 1e-10);
            for s in 0..=n {
                let want = if gamma == 1.0 {
                    -(s as f64)
                } else {
                    -(1.0 - gamma.powi(s as i32)) / (1.0 - gamma)
                };
                let got = fit.value.predict(&[s as f64]).unwrap();
                // The narrow bandwidth makes the regression interpolate within 1e-6.
                assert!(
                    (got - want).abs() < 1e-6,
                    "gamma {gamma}, state {s}: {got} vs {want}"
                );
            }
            // The temporal-difference errors of the converged critic vanish.
            let td = td_errors(&fit.value, &data, gamma).unwrap();
            assert!(td.iter().all(|d| d.abs() < 1e-6));
        }
    }

    #[test]
    fn critic_fitted_evaluation_in_two_dimensions() {
        // The chain embedded in 2D on a zigzag, every state visited by two transitions.
        let n = 12;
        let feature = |s: usize| [s as f64, if s.is_multiple_of(2) { 0.0 } else { 0.5 }];
        let (mut b, mut next, mut r, mut t) = (vec![], vec![], vec![], vec![]);
        for _ in 0..2 {
            for s in 0..=n {
                b.extend(feature(s));
                next.extend(feature(s.saturating_sub(1)));
                r.push(if s == 0 { 0.0 } else { -1.0 });
                t.push(s == 0);
            }
        }
        let data = Transitions::new(2, &b, &r, &next, &t).unwrap();
        let fpe = FittedPolicyEvaluation::new(0.95, 1e-10, 200, &[0.1, 0.1], 4).unwrap();
        let fit = fpe.evaluate(&data).unwrap();
        assert!(fit.converged);
        for s in 0..=n {
            let want = -(1.0 - 0.95f64.powi(s as i32)) / 0.05;
            let got = fit.value.predict(&feature(s)).unwrap();
            assert!((got - want).abs() < 1e-6, "state {s}: {got} vs {want}");
        }
    }

    #[test]
    fn critic_fitted_evaluation_stays_bounded_where_the_fit_extrapolates() {
        // Two beliefs, a local line through both, and a successor at 3: unclipped, the sweep
        // is y0 <- -1 + g (3 y1 - 2 y0), y1 <- -1 + g y0, whose matrix has the eigenvalue
        // -3 g and diverges. Clipped to the targets' range it converges inside
        // [-1 / (1 - g), 0].
        let g = 0.99;
        let b = [0.0, 1.0];
        let next = [3.0, 0.0];
        let data = Transitions::new(1, &b, &[-1.0, -1.0], &next, &[false, false]).unwrap();
        let fit = FittedPolicyEvaluation::new(g, 1e-9, 100_000, &[1.0], 2)
            .unwrap()
            .evaluate(&data)
            .unwrap();
        assert!(
            fit.converged,
            "{} sweeps, residual {}",
            fit.sweeps, fit.residual
        );
        for x in [0.0, 1.0] {
            let v = fit.value.predict(&[x]).unwrap();
            assert!(
                v.is_finite() && (-1.0 / (1.0 - g) - 1e-6..=0.0).contains(&v),
                "{v}"
            );
        }
    }

    #[test]
    fn critic_fitted_evaluation_validates() {
        for g in [0.0, 1.5, f64::NAN] {
            assert!(matches!(
                FittedPolicyEvaluation::new(g, 1e-6, 10, &[1.0], 3),
                Err(Error::InvalidParameter { name: "gamma", .. })
            ));
        }
        assert!(FittedPolicyEvaluation::new(1.0, 0.0, 10, &[1.0], 3).is_err());
        assert!(FittedPolicyEvaluation::new(1.0, 1e-6, 0, &[1.0], 3).is_err());
        assert!(FittedPolicyEvaluation::new(1.0, 1e-6, 10, &[], 3).is_err());
        assert!(FittedPolicyEvaluation::new(1.0, 1e-6, 10, &[-1.0], 3).is_err());
        assert!(FittedPolicyEvaluation::new(1.0, 1e-6, 10, &[1.0], 0).is_err());
        let (b, r, next, t) = chain(3);
        assert!(Transitions::new(1, &b, &r[..2], &next, &t).is_err());
        assert!(Transitions::new(1, &b, &r, &next[..2], &t).is_err());
        let data = Transitions::new(1, &b, &r, &next, &t).unwrap();
        let fpe = FittedPolicyEvaluation::new(1.0, 1e-6, 10, &[1.0, 1.0], 3).unwrap();
        assert!(fpe.evaluate(&data).is_err());
    }

    #[test]
    fn critic_td_errors_and_rescaling() {
        // A value function V(s) = -s on a chain where state 2 jumps to the goal.
        let b = [1.0, 2.0, 3.0];
        let next = [0.0, 0.0, 2.0];
        let r = [-1.0, -1.0, -1.0];
        let t = [true, true, false];
        let data = Transitions::new(1, &b, &r, &next, &t).unwrap();
        let value = Lwr::new(
            &[0.0, 1.0, 2.0, 3.0],
            1,
            &[0.0, -1.0, -2.0, -3.0],
            &[0.5],
            2,
        )
        .unwrap();
        let td = td_errors(&value, &data, 1.0).unwrap();
        let want = [0.0, 1.0, 0.0];
        for (a, b) in td.iter().zip(want) {
            assert!((a - b).abs() < 1e-9, "{td:?}");
        }
        assert!(td_errors(&value, &data, 0.0).is_err());

        let u = rescale_unit(&[-3.0, 0.5, 2.0, -1.0]).unwrap();
        assert_eq!(u[0], 0.0);
        assert_eq!(u[2], 1.0);
        assert!((u[1] - 0.7).abs() < 1e-12 && (u[3] - 0.4).abs() < 1e-12);
        assert_eq!(rescale_unit(&[0.3, 0.3]).unwrap(), vec![1.0, 1.0]);
        assert!(rescale_unit(&[]).is_err());
        assert!(rescale_unit(&[1.0, f64::NAN]).is_err());
    }

    /// `n` points around each of `(-3, 0)` and `(3, 1)`, the first cluster first.
    fn two_clusters(n: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
        let mut x = Vec::with_capacity(4 * n);
        for c in [(-3.0, 0.0), (3.0, 1.0)] {
            for _ in 0..n {
                x.push(c.0 + 0.7 * normal(rng));
                x.push(c.1 + 0.5 * normal(rng));
            }
        }
        x
    }

    fn initial(means: &[[f64; 2]]) -> Gmm {
        let k = means.len();
        Gmm::new(
            vec![1.0 / k as f64; k],
            means.iter().map(|m| DVector::from_row_slice(m)).collect(),
            vec![DMatrix::identity(2, 2); k],
        )
        .unwrap()
    }

    #[test]
    fn critic_q_em_with_uniform_weights_is_em() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let x = two_clusters(100, &mut rng);
        let data = Samples::new(&x, 2).unwrap();
        let init = initial(&[[-1.0, 0.0], [1.0, 0.0]]);
        let config = EmConfig {
            tolerance: 1e-14,
            max_iterations: 5000,
            ..EmConfig::default()
        };
        let means = [-1.0, 0.0, 1.0, 0.0];
        let (em, _) = Gmm::fit_from_means(data, None, &means, &config).unwrap();
        for w in [1.0, 0.5] {
            // From a rough start, equal weights give EM: the same fixed point.
            let (q, report) = q_em(data, &vec![w; 200], &init, &config).unwrap();
            assert!(report.iterations >= 1);
            // From EM's own fit, equal weights stay there.
            let (same, _) = q_em(data, &vec![w; 200], &em, &config).unwrap();
            for k in 0..2 {
                assert!((q.weights()[k] - em.weights()[k]).abs() < 1e-7);
                assert!((&q.means()[k] - &em.means()[k]).norm() < 1e-7);
                assert!((&q.covariances()[k] - &em.covariances()[k]).norm() < 1e-7);
                assert!((same.weights()[k] - em.weights()[k]).abs() < 1e-9);
                assert!((&same.means()[k] - &em.means()[k]).norm() < 1e-9);
                assert!((&same.covariances()[k] - &em.covariances()[k]).norm() < 1e-9);
            }
        }
        // A dimension mismatch and bad weights are errors.
        let bad = Gmm::new(
            vec![1.0],
            vec![DVector::zeros(3)],
            vec![DMatrix::identity(3, 3)],
        )
        .unwrap();
        assert!(q_em(data, &vec![1.0; 200], &bad, &config).is_err());
        assert!(q_em(data, &vec![0.0; 200], &init, &config).is_err());
        assert!(q_em(data, &vec![-1.0; 200], &init, &config).is_err());
        assert!(q_em(data, &[1.0; 3], &init, &config).is_err());
    }

    #[test]
    fn critic_q_em_moves_toward_the_high_weight_cluster() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let n = 100;
        let x = two_clusters(n, &mut rng);
        let data = Samples::new(&x, 2).unwrap();
        let config = EmConfig::default();
        // The second cluster led to gains: weight 1 against 0.1.
        let q: Vec<f64> = (0..2 * n).map(|i| if i < n { 0.1 } else { 1.0 }).collect();

        // One component: the mean moves toward the second cluster.
        let one = initial(&[[0.0, 0.0]]);
        let (em, _) = Gmm::fit_from_means(data, None, &[0.0, 0.0], &config).unwrap();
        let (qem, _) = q_em(data, &q, &one, &config).unwrap();
        assert!(em.means()[0][0].abs() < 0.3);
        assert!(qem.means()[0][0] > 2.0, "{}", qem.means()[0]);

        // Two components: the second cluster's component gains the mass.
        let two = initial(&[[-1.0, 0.0], [1.0, 0.0]]);
        let (em, _) = Gmm::fit_from_means(data, None, &[-1.0, 0.0, 1.0, 0.0], &config).unwrap();
        let (qem, _) = q_em(data, &q, &two, &config).unwrap();
        let high = |g: &Gmm| (0..2).max_by(|&a, &b| g.means()[a][0].total_cmp(&g.means()[b][0]));
        let (ke, kq) = (high(&em).unwrap(), high(&qem).unwrap());
        assert!((em.weights()[ke] - 0.5).abs() < 0.05);
        assert!((qem.weights()[kq] - 1.0 / 1.1).abs() < 0.05);
        assert!(qem.weights()[kq] > em.weights()[ke] + 0.3);
    }

    /// Bit-for-bit equality of two value fits, at the data and at queries between the points.
    fn assert_same_fit(a: &ValueFit, b: &ValueFit, queries: &[Vec<f64>]) {
        assert_eq!(a.sweeps, b.sweeps);
        assert_eq!(a.residual.to_bits(), b.residual.to_bits());
        assert_eq!(a.converged, b.converged);
        assert_eq!(a.value.targets(), b.value.targets());
        for q in queries {
            let (x, y) = (a.value.predict(q).unwrap(), b.value.predict(q).unwrap());
            assert_eq!(x.to_bits(), y.to_bits(), "at {q:?}: {x} vs {y}");
        }
    }

    #[test]
    fn critic_weighted_evaluation_with_unit_weights_is_evaluate() {
        // The chain, and a noisy 2D set of transitions.
        let (b, r, next, t) = chain(15);
        let data = Transitions::new(1, &b, &r, &next, &t).unwrap();
        let fpe = FittedPolicyEvaluation::new(0.9, 1e-10, 200, &[0.7], 4).unwrap();
        let plain = fpe.evaluate(&data).unwrap();
        let ones = fpe.evaluate_weighted(&data, &[1.0; 16]).unwrap();
        let queries: Vec<Vec<f64>> = (0..40).map(|i| vec![0.37 * i as f64 - 0.5]).collect();
        assert_same_fit(&plain, &ones, &queries);
        assert!(plain.value.weights().is_none());
        assert_eq!(ones.value.weights(), Some(&[1.0; 16][..]));

        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let m = 150;
        let b = uniform(2 * m, &mut rng);
        let next: Vec<f64> = b
            .iter()
            .map(|v| 0.8 * v + 0.05 * normal(&mut rng))
            .collect();
        let r: Vec<f64> = (0..m).map(|_| -1.0 + 0.1 * normal(&mut rng)).collect();
        let t: Vec<bool> = (0..m).map(|i| i % 17 == 0).collect();
        let data = Transitions::new(2, &b, &r, &next, &t).unwrap();
        let fpe = FittedPolicyEvaluation::new(0.8, 1e-9, 300, &[0.2, 0.3], 9).unwrap();
        let plain = fpe.evaluate(&data).unwrap();
        let ones = fpe.evaluate_weighted(&data, &vec![1.0; m]).unwrap();
        let queries: Vec<Vec<f64>> = (0..30).map(|_| uniform(2, &mut rng)).collect();
        assert_same_fit(&plain, &ones, &queries);
        let (x, y) = (
            td_errors(&plain.value, &data, 0.8).unwrap(),
            td_errors(&ones.value, &data, 0.8).unwrap(),
        );
        assert_eq!(x, y);
        // Other weights do change the fit.
        let w: Vec<f64> = (0..m).map(|i| if i % 2 == 0 { 1.0 } else { 3.0 }).collect();
        let other = fpe.evaluate_weighted(&data, &w).unwrap();
        assert_ne!(plain.value.targets(), other.value.targets());
    }

    #[test]
    fn critic_lwr_sample_weights() {
        // A weight of 2 is a duplicated sample when the neighbourhood is every sample.
        let x = [0.0, 1.0, 2.0, 3.0, 4.5];
        let y = [0.0, 1.0, 0.0, 3.0, 2.0];
        let weighted = Lwr::with_weights(&x, 1, &y, &[0.8], 5, &[1.0, 2.0, 1.0, 1.0, 0.5]).unwrap();
        // Weight 0.5 on the last sample against 1 elsewhere: the others duplicated instead.
        let xd = [0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.5];
        let yd = [0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 3.0, 3.0, 2.0];
        let dup = Lwr::new(&xd, 1, &yd, &[0.8], 11).unwrap();
        for i in 0..30 {
            let q = [0.2 * i as f64 - 0.7];
            let (a, b) = (weighted.predict(&q).unwrap(), dup.predict(&q).unwrap());
            assert!((a - b).abs() < 1e-9, "at {q:?}: {a} vs {b}");
        }

        // Samples of weight zero do not count; a neighbourhood of zeros is unweighted.
        let x = [0.0, 1.0, 10.0, 11.0];
        let y = [0.0, 1.0, 5.0, 7.0];
        let w = [0.0, 0.0, 1.0, 1.0];
        let all = Lwr::with_weights(&x, 1, &y, &[100.0], 4, &w).unwrap();
        // The line through (10, 5) and (11, 7), extrapolated to 0.5.
        let v = all.predict(&[0.5]).unwrap();
        assert!((v + 14.0).abs() < 1e-6, "{v}");
        let two = Lwr::with_weights(&x, 1, &y, &[100.0], 2, &w).unwrap();
        let v = two.predict(&[0.5]).unwrap();
        assert!((v - 0.5).abs() < 1e-9, "{v}");
        let v = two.predict(&[10.5]).unwrap();
        assert!((v - 6.0).abs() < 1e-9, "{v}");

        // Bad weights.
        for bad in [
            &[1.0, 1.0, 1.0][..],
            &[1.0, 1.0, 1.0, -1.0],
            &[1.0, f64::NAN, 1.0, 1.0],
            &[1.0, f64::INFINITY, 1.0, 1.0],
            &[0.0; 4],
        ] {
            assert!(matches!(
                Lwr::with_weights(&x, 1, &y, &[1.0], 2, bad),
                Err(Error::InvalidData { .. })
            ));
        }
    }

    #[test]
    fn critic_weighted_evaluation_follows_the_weighted_copy() {
        // Two copies of the chain at the same states: copy A costs 1 per step, copy B 2.
        let n = 12;
        let (b, r, next, t) = chain(n);
        let (b2, next2, t2) = (
            [&b[..], &b].concat(),
            [&next[..], &next].concat(),
            [&t[..], &t].concat(),
        );
        let r2: Vec<f64> = r
            .iter()
            .chain(r.iter().map(|v| 2.0 * v).collect::<Vec<_>>().iter())
            .copied()
            .collect();
        let data = Transitions::new(1, &b2, &r2, &next2, &t2).unwrap();
        let fpe = FittedPolicyEvaluation::new(1.0, 1e-10, 300, &[0.15], 6).unwrap();
        let m = 2 * (n + 1);
        let on =
            |a: f64, bw: f64| -> Vec<f64> { (0..m).map(|i| if i <= n { a } else { bw }).collect() };
        for (w, cost) in [
            (on(1.0, 0.0), 1.0),
            (on(0.0, 1.0), 2.0),
            (on(1.0, 1.0), 1.5),
            (on(1.0, 3.0), 1.75),
        ] {
            let fit = fpe.evaluate_weighted(&data, &w).unwrap();
            assert!(fit.converged);
            for s in 0..=n {
                let got = fit.value.predict(&[s as f64]).unwrap();
                let want = -cost * s as f64;
                assert!(
                    (got - want).abs() < 1e-6,
                    "cost {cost}, state {s}: {got} vs {want}"
                );
            }
        }
        // Bad weights.
        for bad in [
            vec![1.0; m - 1],
            on(0.0, 0.0),
            on(1.0, -0.5),
            on(1.0, f64::NAN),
        ] {
            assert!(matches!(
                fpe.evaluate_weighted(&data, &bad),
                Err(Error::InvalidData { .. })
            ));
        }
    }

    /// Demonstrations on a 1D line toward the goal at 0: from every state `s = 1..=20` a fast
    /// velocity `u ~ -20` and a slow one `u ~ -10` (slightly jittered), applied for 0.1 s:
    /// `b' = max(s + u / 10, 0)`, reward -1 per step, terminal at 0; the samples `(u, b)`, fast
    /// actions at even indices, the behaviour fitted to them by EM and a single-round
    /// iteration. (The two velocities are farther apart than the states spread, so that
    /// Q-EM's nearest-mean start separates them by the action in every round.)
    struct FastAndSlow {
        b: Vec<f64>,
        r: Vec<f64>,
        next: Vec<f64>,
        t: Vec<bool>,
        x: Vec<f64>,
        initial: Gmm,
        ac: ActorCritic,
    }

    impl FastAndSlow {
        fn new() -> Self {
            let (mut b, mut r, mut next, mut t, mut x) = (vec![], vec![], vec![], vec![], vec![]);
            for s in 1..=20 {
                for (k, base) in [-2.0, -1.0].into_iter().enumerate() {
                    let u = 10.0 * (base + 0.1 * ((3 * s + 7 * k) as f64).sin());
                    let s = s as f64;
                    let after = (s + u / 10.0).max(0.0);
                    b.push(s);
                    next.push(after);
                    r.push(-1.0);
                    t.push(after == 0.0);
                    x.extend([u, s]);
                }
            }
            let fpe = FittedPolicyEvaluation::new(1.0, 1e-9, 500, &[0.5], 8).unwrap();
            let config = EmConfig::default();
            let samples = Samples::new(&x, 2).unwrap();
            let (initial, _) =
                Gmm::fit_from_means(samples, None, &[-20.0, 10.0, -10.0, 10.0], &config).unwrap();
            let ac = ActorCritic::new(fpe, config, 1, &[0], &[1], 20.0).unwrap();
            FastAndSlow {
                b,
                r,
                next,
                t,
                x,
                initial,
                ac,
            }
        }

        fn data(&self) -> Transitions<'_> {
            Transitions::new(1, &self.b, &self.r, &self.next, &self.t).unwrap()
        }

        fn samples(&self) -> Samples<'_> {
            Samples::new(&self.x, 2).unwrap()
        }
    }

    #[test]
    fn critic_actor_critic_single_round_is_the_manual_pipeline() {
        let toy = FastAndSlow::new();
        let (ac, initial) = (&toy.ac, &toy.initial);
        let (data, samples) = (toy.data(), toy.samples());
        let fit = ac.improve(&data, samples, initial).unwrap();

        let value = ac.evaluation().evaluate(&data).unwrap();
        let td = td_errors(&value.value, &data, 1.0).unwrap();
        let q = rescale_unit(&td).unwrap();
        let (policy, report) = q_em(samples, &q, initial, ac.em_config()).unwrap();

        assert_eq!(fit.policy.weights(), policy.weights());
        assert_eq!(fit.policy.means(), policy.means());
        assert_eq!(fit.policy.covariances(), policy.covariances());
        assert_eq!(fit.value.targets(), value.value.targets());
        assert!(fit.value.weights().is_none());
        let [round] = &fit.rounds[..] else {
            panic!("{} rounds", fit.rounds.len())
        };
        assert_eq!(
            (round.sweeps, round.residual, round.converged),
            (value.sweeps, value.residual, value.converged)
        );
        let lo = td.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = td.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert_eq!((round.td_min, round.td_max), (lo, hi));
        assert_eq!(Some(&round.log_likelihood), report.log_likelihood.last());
        assert_eq!(round.em_iterations, report.iterations);
        let m = data.len() as f64;
        assert!(round.effective_sample_size > 1.0 && round.effective_sample_size < m);
    }

    #[test]
    fn critic_actor_critic_iterates_toward_the_fast_actions() {
        let toy = FastAndSlow::new();
        let (one, initial) = (&toy.ac, &toy.initial);
        let (b, r, next, t) = (&toy.b, &toy.r, &toy.next, &toy.t);
        let (data, samples) = (toy.data(), toy.samples());
        let rounds = |k: usize, max_ratio: f64| {
            let ac = ActorCritic::new(
                one.evaluation().clone(),
                *one.em_config(),
                k,
                &[0],
                &[1],
                max_ratio,
            )
            .unwrap();
            ac.improve(&data, samples, initial).unwrap()
        };
        let f1 = one.improve(&data, samples, initial).unwrap();
        let f2 = rounds(2, one.max_ratio());
        assert_eq!(f2.rounds.len(), 2);
        assert_eq!(f1.rounds[0], f2.rounds[0]);
        assert!(f2.rounds.iter().all(|r| r.converged));
        // The weight of the component of the fast actions (the lower mean action).
        let fast = |g: &Gmm| {
            let k = (0..g.len())
                .min_by(|&a, &c| g.means()[a][0].total_cmp(&g.means()[c][0]))
                .unwrap();
            assert!((g.means()[k][0] + 20.0).abs() < 2.0, "{}", g.means()[k]);
            g.weights()[k]
        };
        // Measured: 0.5, 0.833, 0.928.
        let (w0, w1, w2) = (fast(initial), fast(&f1.policy), fast(&f2.policy));
        assert!((w0 - 0.5).abs() < 1e-6, "{w0}");
        assert!(w1 > 0.7, "{w1}");
        assert!(w2 > w1 + 0.05, "{w0} {w1} {w2}");

        // The second round's critic evaluates the improved policy: it is closer to the value
        // of the fast actions alone than the behaviour's value is (measured: a mean gap of
        // 1.71 after one round, 0.45 after two).
        let fast_only: Vec<usize> = (0..b.len()).step_by(2).collect();
        let pick = |v: &[f64]| -> Vec<f64> { fast_only.iter().map(|&i| v[i]).collect() };
        let tf: Vec<bool> = fast_only.iter().map(|&i| t[i]).collect();
        let (bf, rf, nf) = (pick(b), pick(r), pick(next));
        let fast_data = Transitions::new(1, &bf, &rf, &nf, &tf).unwrap();
        let v_fast = one.evaluation().evaluate(&fast_data).unwrap().value;
        let gap = |v: &Lwr| -> f64 {
            (1..=20)
                .map(|s| {
                    let s = [s as f64];
                    (v.predict(&s).unwrap() - v_fast.predict(&s).unwrap()).abs()
                })
                .sum::<f64>()
                / 20.0
        };
        let (g1, g2) = (gap(&f1.value), gap(&f2.value));
        assert!(
            g2 < 0.5 * g1,
            "gap to the fast value: one round {g1}, two {g2}"
        );
        // The second round's evaluation weighs the fast transitions more, at mean one.
        let w = f2.value.weights().unwrap();
        let mean = |i0: usize| (i0..w.len()).step_by(2).map(|i| w[i]).sum::<f64>() / 20.0;
        assert!(mean(0) > 1.5 && mean(1) < 0.5, "{} {}", mean(0), mean(1));
        assert!((w.iter().sum::<f64>() / w.len() as f64 - 1.0).abs() < 1e-12);

        // A tight clip binds at both ends: the ratios span exactly max_ratio^2.
        let tight = rounds(2, 1.5);
        let w = tight.value.weights().unwrap();
        let lo = w.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert!((hi / lo - 2.25).abs() < 1e-12, "{lo} {hi}");
        assert!((w.iter().sum::<f64>() / w.len() as f64 - 1.0).abs() < 1e-12);
        assert!(tight.rounds[0].effective_sample_size > f2.rounds[0].effective_sample_size);
    }

    #[test]
    fn critic_action_density_is_the_conditional_density() {
        // ln pi(u | b) = ln p(u, b) - ln p(b), the marginal over the belief dimensions.
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        let x: Vec<f64> = (0..3 * 300)
            .map(|_| normal(&mut rng))
            .collect::<Vec<_>>()
            .chunks_exact(3)
            .flat_map(|z| {
                [
                    z[0],
                    0.5 * z[0] + z[1],
                    z[2] - 0.3 * z[1] + 2.0 * (z[0] > 0.0) as u8 as f64,
                ]
            })
            .collect();
        let data = Samples::new(&x, 3).unwrap();
        let (gmm, _) = Gmm::fit_from_means(
            data,
            None,
            &[-1.0, 0.0, 0.0, 1.0, 0.0, 2.0],
            &EmConfig::default(),
        )
        .unwrap();
        // Action dimension 2 given the belief dimensions 0 and 1, and action 0 given (2, 1).
        for (action, belief) in [(vec![2], vec![0, 1]), (vec![0], vec![2, 1])] {
            let mut density = ActionDensity::new(&gmm, &belief, &action).unwrap();
            let marginal = Gmm::new(
                gmm.weights().to_vec(),
                gmm.means()
                    .iter()
                    .map(|m| DVector::from_iterator(2, belief.iter().map(|&j| m[j])))
                    .collect(),
                gmm.covariances()
                    .iter()
                    .map(|c| DMatrix::from_fn(2, 2, |a, b| c[(belief[a], belief[b])]))
                    .collect(),
            )
            .unwrap();
            for row in x.chunks_exact(3).take(50) {
                let u: Vec<f64> = action.iter().map(|&j| row[j]).collect();
                let b: Vec<f64> = belief.iter().map(|&j| row[j]).collect();
                let got = density.log_density(&u, &b).unwrap();
                let want = gmm.log_pdf(row).unwrap() - marginal.log_pdf(&b).unwrap();
                assert!((got - want).abs() < 1e-9, "{got} vs {want}");
                let conditional = gmm.condition(&belief, &b).unwrap().log_pdf(&u).unwrap();
                assert!((got - conditional).abs() < 1e-9, "{got} vs {conditional}");
            }
        }
    }

    #[test]
    fn critic_actor_critic_validates() {
        let toy = FastAndSlow::new();
        let (ac, initial, x) = (&toy.ac, &toy.initial, &toy.x);
        let fpe = ac.evaluation().clone();
        let em = *ac.em_config();
        let new = |rounds, a: &[usize], bd: &[usize], max| {
            ActorCritic::new(fpe.clone(), em, rounds, a, bd, max)
        };
        assert!(new(3, &[0], &[1], 5.0).is_ok());
        assert!(new(1, &[1], &[0], 1.5).is_ok());
        let bad_param = |res: Result<ActorCritic>, which: &str| match res {
            Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, which),
            other => panic!("{which}: {other:?}"),
        };
        bad_param(new(0, &[0], &[1], 5.0), "rounds");
        for max in [1.0, 0.5, f64::INFINITY, f64::NAN] {
            bad_param(new(1, &[0], &[1], max), "max_ratio");
        }
        bad_param(new(1, &[], &[1], 5.0), "dimensions");
        bad_param(new(1, &[0], &[], 5.0), "dimensions");
        bad_param(new(1, &[0], &[0], 5.0), "dimensions");
        bad_param(new(1, &[0], &[2], 5.0), "dimensions");
        // Two belief dimensions for an evaluator of one bandwidth.
        bad_param(new(1, &[0], &[1, 2], 5.0), "dimensions");
        let bad_em = EmConfig {
            max_iterations: 0,
            ..em
        };
        assert!(ActorCritic::new(fpe.clone(), bad_em, 1, &[0], &[1], 5.0).is_err());

        let (data, samples) = (toy.data(), toy.samples());
        let bad_data = |res: Result<ActorCriticFit>| {
            assert!(matches!(res, Err(Error::InvalidData { .. })), "{res:?}")
        };
        // Fewer samples than transitions.
        bad_data(ac.improve(&data, Samples::new(&x[..x.len() - 2], 2).unwrap(), initial));
        // A belief part that is not the transition's belief.
        let mut shifted = x.clone();
        shifted[7] += 0.5;
        bad_data(ac.improve(&data, Samples::new(&shifted, 2).unwrap(), initial));
        // Samples or a mixture of the wrong dimension.
        let wide: Vec<f64> = x.chunks_exact(2).flat_map(|z| [z[0], z[1], 0.0]).collect();
        bad_data(ac.improve(&data, Samples::new(&wide, 3).unwrap(), initial));
        let flat = Gmm::new(
            vec![1.0],
            vec![DVector::zeros(3)],
            vec![DMatrix::identity(3, 3)],
        )
        .unwrap();
        bad_data(ac.improve(&data, samples, &flat));
        // The action and belief swapped: the belief parts do not match.
        let swapped = new(1, &[1], &[0], 5.0).unwrap();
        bad_data(swapped.improve(&data, samples, initial));
    }
}
