//! Locally weighted regression (thesis, eq. 4.3-4.4).

use super::kdtree::KdTree;
use super::{check_points, check_regression, invalid, param};
use crate::error::Result;
use crate::gmm::checked_weights;

/// The relative ridge added to the slope entries of the local normal equations.
const RIDGE: f64 = 1e-12;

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
    pub(super) targets: Vec<f64>,
    neighbours: usize,
    /// The sample weights and their logarithms, if any.
    weights: Option<(Vec<f64>, Vec<f64>)>,
}

/// The estimate at one query as a linear combination of the targets.
#[derive(Clone, Debug, Default)]
pub(super) struct Smoother {
    index: Vec<usize>,
    coefficient: Vec<f64>,
}

impl Smoother {
    pub(super) fn apply(&self, y: &[f64]) -> f64 {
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
    pub(super) fn set_weights(&mut self, weights: &[f64]) -> Result<()> {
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
    pub(super) fn smoother(
        &self,
        x: &[f64],
        scratch: &mut Scratch,
        s: &mut Smoother,
    ) -> Result<()> {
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
pub(super) struct Scratch {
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
