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

use crate::error::{Error, Result};
use crate::gmm::{EmConfig, FitReport, Gmm, Samples};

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

/// Checks a row-major point set: positive dimension, whole rows, finite values, at least one
/// point. Returns the number of points.
fn check_points(values: &[f64], dim: usize, what: &'static str) -> Result<usize> {
    if dim == 0 {
        return Err(invalid(what, "the dimension is zero".into()));
    }
    if values.is_empty() || values.len() % dim != 0 {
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
#[derive(Clone, Debug)]
pub struct Lwr {
    tree: KdTree,
    /// `1 / h_j`.
    inv_bandwidth: Vec<f64>,
    targets: Vec<f64>,
    neighbours: usize,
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
        if let Some(h) = bandwidths.iter().find(|h| !(h.is_finite() && **h > 0.0)) {
            return Err(param(
                "bandwidths",
                format!("must be positive and finite, got {h}"),
            ));
        }
        if neighbours == 0 {
            return Err(param("neighbours", "must be at least 1".into()));
        }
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
        })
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
        // Weights (eq. 4.3) relative to the nearest neighbour.
        s.index.clear();
        s.coefficient.clear();
        let mut total = 0.0;
        for &(i, s2) in near {
            let w = (-0.5 * (s2 - d0)).exp();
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
/// terminal transition) and refits the regression on the same points, giving `V_{k+1}`. The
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

/// The result of [`FittedPolicyEvaluation::evaluate`].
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
        if let Some(h) = bandwidths.iter().find(|h| !(h.is_finite() && **h > 0.0)) {
            return Err(param(
                "bandwidths",
                format!("must be positive and finite, got {h}"),
            ));
        }
        if neighbours == 0 {
            return Err(param("neighbours", "must be at least 1".into()));
        }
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

    /// Runs algorithm 4.1 on `data`. Errors (`InvalidParameter`) when the data's dimension is
    /// not that of the bandwidths.
    pub fn evaluate(&self, data: &Transitions<'_>) -> Result<ValueFit> {
        let m = data.len();
        let mut value = Lwr::new(
            data.beliefs,
            data.dim,
            &vec![0.0; m],
            &self.bandwidths,
            self.neighbours,
        )?;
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
            for i in 0..m {
                next_y[i] = data.reward(i) + self.gamma * after[i].apply(&y);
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
/// This is [`Gmm::fit_from_means`] with `td_weights` as the sample weights, started from the
/// means of `initial`: its E step is the responsibility eq. 4.20 and its M step, with
/// sample weights `q_m`, is exactly the weighted update of eq. 4.19 (means), eq. 4.21
/// (covariances, about the updated means) and eq. 4.22 (weights, normalised by the total
/// weight), plus `config.covariance_floor` on the diagonal of every covariance. The initial
/// mixture enters through its means only (every sample is first assigned to its nearest
/// mean, as in [`Gmm::fit_from_means`]); its weights and covariances are not used, and
/// `config.components` is ignored (the number of components is that of `initial`).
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
    let means: Vec<f64> = initial
        .means()
        .iter()
        .flat_map(|m| m.iter().copied())
        .collect();
    Gmm::fit_from_means(data, Some(td_weights), &means, config)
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
        let feature = |s: usize| [s as f64, if s % 2 == 0 { 0.0 } else { 0.5 }];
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
        let config = EmConfig::default();
        let means = [-1.0, 0.0, 1.0, 0.0];
        let (em, _) = Gmm::fit_from_means(data, None, &means, &config).unwrap();
        for w in [1.0, 0.5] {
            let (q, report) = q_em(data, &vec![w; 200], &init, &config).unwrap();
            assert!(report.iterations >= 1);
            for k in 0..2 {
                assert!((q.weights()[k] - em.weights()[k]).abs() < 1e-9);
                assert!((&q.means()[k] - &em.means()[k]).norm() < 1e-9);
                assert!((&q.covariances()[k] - &em.covariances()[k]).norm() < 1e-9);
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
}
