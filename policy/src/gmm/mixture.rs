//! The mixture: parameters, cached factors, densities, sampling and persistence.

use super::linalg::{cholesky, invert_lower_in_place, log_sum_exp, mahalanobis};
use super::{Em, LN_2PI, Samples, checked_weights, free_parameters, invalid, param};
use crate::error::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A Gaussian mixture `sum_k pi_k N(x; mu_k, Sigma_k)` (eq. 3.4, 3.7) of `K` components of
/// dimension `d`, with full covariances; the Cholesky factors and log-determinants are cached.
///
/// Serialised (serde, JSON) as its weights, means and covariances; loading validates them
/// (weights finite, non-negative, summing to 1 within `1e-6`, then renormalised; covariances
/// finite, symmetric within `1e-9` relative and positive definite) and rebuilds the cache.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "GmmFile", into = "GmmFile")]
pub struct Gmm {
    weights: Vec<f64>,
    pub(super) means: Vec<DVector<f64>>,
    pub(super) covariances: Vec<DMatrix<f64>>,
    // Cache: flat row-major means, Cholesky factors (for sampling) and their inverses,
    // log-normalisers, log weights.
    flat_means: Vec<f64>,
    chol: Vec<f64>,
    linv: Vec<f64>,
    log_dets: Vec<f64>,
    log_norm: Vec<f64>,
    pub(super) log_weights: Vec<f64>,
}

/// The saved form of a [`Gmm`].
#[derive(Clone, Debug, Serialize, Deserialize)]
struct GmmFile {
    weights: Vec<f64>,
    means: Vec<Vec<f64>>,
    covariances: Vec<Vec<Vec<f64>>>,
}

impl TryFrom<GmmFile> for Gmm {
    type Error = Error;

    fn try_from(f: GmmFile) -> Result<Gmm> {
        let d = f.means.first().map_or(0, Vec::len);
        let means = f
            .means
            .iter()
            .enumerate()
            .map(|(k, m)| {
                if m.len() == d {
                    Ok(DVector::from_column_slice(m))
                } else {
                    Err(invalid(
                        "mixture",
                        format!("mean {k} has {} entries, mean 0 has {d}", m.len()),
                    ))
                }
            })
            .collect::<Result<Vec<_>>>()?;
        let covariances = f
            .covariances
            .iter()
            .enumerate()
            .map(|(k, rows)| {
                if rows.len() != d || rows.iter().any(|r| r.len() != d) {
                    return Err(invalid(
                        "mixture",
                        format!("covariance {k} is not {d} x {d}"),
                    ));
                }
                Ok(DMatrix::from_fn(d, d, |i, j| rows[i][j]))
            })
            .collect::<Result<Vec<_>>>()?;
        Gmm::with_weights(f.weights, means, covariances, Normalise::UnlessRounding)
    }
}

/// When [`Gmm::with_weights`] divides the weights by their sum.
#[derive(Clone, Copy)]
enum Normalise {
    /// Always ([`Gmm::new`]).
    Always,
    /// Unless the sum is 1 to within rounding (`1e-12`): a saved mixture loads as it was.
    UnlessRounding,
}

impl From<Gmm> for GmmFile {
    fn from(g: Gmm) -> GmmFile {
        GmmFile {
            weights: g.weights,
            means: g
                .means
                .iter()
                .map(|m| m.iter().copied().collect())
                .collect(),
            covariances: g
                .covariances
                .iter()
                .map(|c| c.row_iter().map(|r| r.iter().copied().collect()).collect())
                .collect(),
        }
    }
}

impl Gmm {
    /// A mixture from its parameters: `K >= 1` weights (finite, non-negative, summing to 1
    /// within `1e-6`; renormalised), `K` means of one dimension `d >= 1` and `K` covariances
    /// `d x d` (finite, symmetric within `1e-9` relative, positive definite; symmetrised).
    pub fn new(
        weights: Vec<f64>,
        means: Vec<DVector<f64>>,
        covariances: Vec<DMatrix<f64>>,
    ) -> Result<Gmm> {
        Self::with_weights(weights, means, covariances, Normalise::Always)
    }

    /// [`Gmm::new`], with the weights renormalised as `normalise` says.
    fn with_weights(
        weights: Vec<f64>,
        means: Vec<DVector<f64>>,
        covariances: Vec<DMatrix<f64>>,
        normalise: Normalise,
    ) -> Result<Gmm> {
        let k = weights.len();
        if k == 0 {
            return Err(invalid("mixture", "no component".into()));
        }
        if means.len() != k || covariances.len() != k {
            return Err(invalid(
                "mixture",
                format!(
                    "{k} weights, {} means and {} covariances",
                    means.len(),
                    covariances.len()
                ),
            ));
        }
        let d = means[0].len();
        if d == 0 {
            return Err(invalid("mixture", "dimension zero".into()));
        }
        if let Some(i) = weights.iter().position(|w| !(w.is_finite() && *w >= 0.0)) {
            return Err(invalid("mixture", format!("weight {i} is {}", weights[i])));
        }
        let total: f64 = weights.iter().sum();
        if (total - 1.0).abs() > 1e-6 {
            return Err(invalid(
                "mixture",
                format!("the weights sum to {total}, not 1"),
            ));
        }
        // A saved mixture was normalised when it was made: dividing again by a sum that is 1
        // only to within rounding would move its weights by an ulp, and the loaded mixture
        // would not be the one saved.
        let weights: Vec<f64> = match normalise {
            Normalise::UnlessRounding if (total - 1.0).abs() <= 1e-12 => weights,
            _ => weights.iter().map(|w| w / total).collect(),
        };
        for (c, (m, s)) in means.iter().zip(&covariances).enumerate() {
            if m.len() != d || s.nrows() != d || s.ncols() != d {
                return Err(invalid(
                    "mixture",
                    format!("component {c} is not of dimension {d}"),
                ));
            }
            if !m.iter().chain(s.iter()).all(|v| v.is_finite()) {
                return Err(invalid(
                    "mixture",
                    format!("component {c} has a non-finite entry"),
                ));
            }
            let scale = s.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            if (s - s.transpose()).iter().any(|v| v.abs() > 1e-9 * scale) {
                return Err(invalid(
                    "mixture",
                    format!("covariance {c} is not symmetric"),
                ));
            }
        }
        let covariances: Vec<DMatrix<f64>> = covariances
            .into_iter()
            .map(|s| (&s + s.transpose()) * 0.5)
            .collect();
        let mut g = Gmm {
            flat_means: means.iter().flat_map(|m| m.iter().copied()).collect(),
            weights,
            means,
            covariances,
            chol: vec![0.0; k * d * d],
            linv: vec![0.0; k * d * d],
            log_dets: vec![0.0; k],
            log_norm: vec![0.0; k],
            log_weights: vec![0.0; k],
        };
        g.rebuild()?;
        Ok(g)
    }

    fn rebuild(&mut self) -> Result<()> {
        let d = self.dim();
        let dd = d * d;
        let mut flat = vec![0.0; dd];
        for c in 0..self.len() {
            for i in 0..d {
                for j in 0..d {
                    flat[i * d + j] = self.covariances[c][(i, j)];
                }
            }
            // As `factor`, keeping the factor itself for sampling.
            let chol = &mut self.chol[c * dd..(c + 1) * dd];
            let logdet = cholesky(&flat, d, chol).ok_or(Error::Singular { component: c })?;
            let linv = &mut self.linv[c * dd..(c + 1) * dd];
            linv.copy_from_slice(chol);
            invert_lower_in_place(linv, d);
            self.log_dets[c] = logdet;
            self.log_norm[c] = -0.5 * (d as f64 * LN_2PI + logdet);
            self.log_weights[c] = self.weights[c].ln();
        }
        Ok(())
    }

    /// A mixture from the flat parameters of the EM engine, without dead components.
    pub(crate) fn from_em(em: &Em) -> Result<Gmm> {
        let (d, dd) = (em.d, em.d * em.d);
        let live: Vec<usize> = (0..em.k).filter(|&c| em.weights[c] > 0.0).collect();
        let total: f64 = live.iter().map(|&c| em.weights[c]).sum();
        Gmm::new(
            live.iter().map(|&c| em.weights[c] / total).collect(),
            live.iter()
                .map(|&c| DVector::from_column_slice(&em.means[c * d..(c + 1) * d]))
                .collect(),
            live.iter()
                .map(|&c| DMatrix::from_row_slice(d, d, &em.covs[c * dd..(c + 1) * dd]))
                .collect(),
        )
    }

    /// The dimension `d`.
    pub fn dim(&self) -> usize {
        self.means[0].len()
    }

    /// The number of components `K`.
    pub fn len(&self) -> usize {
        self.weights.len()
    }

    /// Always `false`: a mixture has at least one component.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The weights `pi_k`.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// The means `mu_k`.
    pub fn means(&self) -> &[DVector<f64>] {
        &self.means
    }

    /// The covariances `Sigma_k`.
    pub fn covariances(&self) -> &[DMatrix<f64>] {
        &self.covariances
    }

    /// `ln |Sigma_k|` for every component.
    pub fn log_determinants(&self) -> &[f64] {
        &self.log_dets
    }

    fn check_point(&self, x: &[f64]) -> Result<()> {
        if x.len() != self.dim() {
            return Err(invalid(
                "mixture query",
                format!(
                    "a point of {} values for a mixture of dimension {}",
                    x.len(),
                    self.dim()
                ),
            ));
        }
        if !x.iter().all(|v| v.is_finite()) {
            return Err(invalid("mixture query", format!("non-finite point {x:?}")));
        }
        Ok(())
    }

    fn component_log_pdf_unchecked(&self, c: usize, x: &[f64], buf: &mut [f64]) -> f64 {
        let (d, dd) = (self.dim(), self.dim() * self.dim());
        for ((t, a), b) in buf
            .iter_mut()
            .zip(x)
            .zip(&self.flat_means[c * d..(c + 1) * d])
        {
            *t = a - b;
        }
        self.log_norm[c] - 0.5 * mahalanobis(&self.linv[c * dd..(c + 1) * dd], d, buf)
    }

    /// `ln N(x; mu_k, Sigma_k)` of component `k`.
    pub fn component_log_pdf(&self, k: usize, x: &[f64]) -> Result<f64> {
        self.check_point(x)?;
        if k >= self.len() {
            return Err(invalid(
                "mixture query",
                format!("component {k} of {}", self.len()),
            ));
        }
        let mut buf = vec![0.0; self.dim()];
        Ok(self.component_log_pdf_unchecked(k, x, &mut buf))
    }

    /// `ln p(x)`, by log-sum-exp over the components.
    pub fn log_pdf(&self, x: &[f64]) -> Result<f64> {
        self.check_point(x)?;
        let mut buf = vec![0.0; self.dim()];
        let lp: Vec<f64> = (0..self.len())
            .map(|c| self.log_weights[c] + self.component_log_pdf_unchecked(c, x, &mut buf))
            .collect();
        Ok(log_sum_exp(&lp))
    }

    /// The responsibilities `p(k | x)` of every component for `x`, written to `out`
    /// (`len()` values), by log-sum-exp; returns `ln p(x)`.
    pub fn responsibilities(&self, x: &[f64], out: &mut [f64]) -> Result<f64> {
        self.check_point(x)?;
        if out.len() != self.len() {
            return Err(invalid(
                "responsibilities",
                format!("{} slots for {} components", out.len(), self.len()),
            ));
        }
        let mut buf = vec![0.0; self.dim()];
        for (c, o) in out.iter_mut().enumerate() {
            *o = self.log_weights[c] + self.component_log_pdf_unchecked(c, x, &mut buf);
        }
        let l = log_sum_exp(out);
        out.iter_mut().for_each(|o| *o = (*o - l).exp());
        Ok(l)
    }

    /// The weighted log-likelihood `sum_i w_i ln p(x_i)` of a data set (weights one when
    /// absent).
    pub fn log_likelihood(&self, data: Samples<'_>, weights: Option<&[f64]>) -> Result<f64> {
        if data.dim() != self.dim() {
            return Err(invalid(
                "log-likelihood",
                format!(
                    "samples of dimension {} for a mixture of {}",
                    data.dim(),
                    self.dim()
                ),
            ));
        }
        let (w, _) = checked_weights(data.len(), weights, "log-likelihood")?;
        let mut buf = vec![0.0; self.dim()];
        let mut lp = vec![0.0; self.len()];
        let mut ll = 0.0;
        for (i, &wi) in w.iter().enumerate() {
            if wi == 0.0 {
                continue;
            }
            let x = data.row(i);
            for (c, l) in lp.iter_mut().enumerate() {
                *l = self.log_weights[c] + self.component_log_pdf_unchecked(c, x, &mut buf);
            }
            ll += wi * log_sum_exp(&lp);
        }
        Ok(ll)
    }

    /// The number of free parameters, `K - 1 + K d + K d (d + 1) / 2`.
    pub fn parameters(&self) -> usize {
        free_parameters(self.len(), self.dim())
    }

    /// One draw from the mixture: a component `k` with probability `pi_k`, then
    /// `mu_k + L_k z`, with `L_k` the (cached) Cholesky factor of `Sigma_k` and `z` standard
    /// normal.
    ///
    /// The stream it reads, for value stability: one `f64` uniform for the component (the
    /// first `k` whose cumulative weight exceeds it; zero-weight components are never drawn),
    /// then `ceil(d / 2)` Box-Muller pairs (two uniforms each) for `z`. [`Gmm::sample_n`]
    /// reads the same stream as that many calls. Also available as
    /// [`Distribution::sample`](rand::distr::Distribution::sample).
    ///
    /// ```
    /// use haptic_policy::gmm::Gmm;
    /// use nalgebra::{DMatrix, DVector};
    /// use rand::SeedableRng;
    ///
    /// let mean = DVector::from_vec(vec![1.0, 2.0]);
    /// let g = Gmm::new(vec![1.0], vec![mean], vec![DMatrix::identity(2, 2)])?;
    /// let x = g.sample(&mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
    /// assert_eq!(x.len(), 2);
    /// # Ok::<(), haptic_policy::Error>(())
    /// ```
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> DVector<f64> {
        let mut out = DVector::zeros(self.dim());
        let mut z = vec![0.0; self.dim()];
        self.sample_into(out.as_mut_slice(), &mut z, rng);
        out
    }

    /// `n` draws from the mixture ([`Gmm::sample`], in turn, from one stream), row-major:
    /// draw `i` is `values[i * dim()..(i + 1) * dim()]`, the layout of [`Samples`]. Errors
    /// on a size that overflows or cannot be allocated.
    pub fn sample_n<R: Rng + ?Sized>(&self, n: usize, rng: &mut R) -> Result<Vec<f64>> {
        let d = self.dim();
        let len = n.checked_mul(d).ok_or_else(|| {
            param(
                "n",
                format!("{n} draws of dimension {d} overflow the address space"),
            )
        })?;
        let mut out = haptic_core::try_zeroed(len, "mixture samples")?;
        let mut z = vec![0.0; d];
        for row in out.chunks_exact_mut(d) {
            self.sample_into(row, &mut z, rng);
        }
        Ok(out)
    }

    /// One draw into `out` (`dim()` values), with `z` (`dim()` values) as scratch.
    fn sample_into<R: Rng + ?Sized>(&self, out: &mut [f64], z: &mut [f64], rng: &mut R) {
        let (d, dd) = (self.dim(), self.dim() * self.dim());
        let u: f64 = rng.random();
        let mut acc = 0.0;
        let mut k = 0;
        for (c, &w) in self.weights.iter().enumerate() {
            if w > 0.0 {
                // The last positive weight takes a `u` that rounding left above the sum.
                k = c;
                acc += w;
                if u < acc {
                    break;
                }
            }
        }
        for pair in z.chunks_mut(2) {
            let (a, b) = crate::random::normal_pair(rng);
            pair[0] = a;
            if let Some(second) = pair.get_mut(1) {
                *second = b;
            }
        }
        let l = &self.chol[k * dd..(k + 1) * dd];
        for (i, (o, m)) in out
            .iter_mut()
            .zip(&self.flat_means[k * d..(k + 1) * d])
            .enumerate()
        {
            let row = &l[i * d..=i * d + i];
            *o = m + row.iter().zip(&z[..=i]).map(|(a, b)| a * b).sum::<f64>();
        }
    }

    /// The mixture as JSON.
    pub fn to_json(&self) -> Result<String> {
        Ok(serde_json::to_string(self)?)
    }

    /// A mixture from JSON, validated (see the type docs).
    pub fn from_json(s: &str) -> Result<Gmm> {
        Ok(serde_json::from_str(s)?)
    }

    /// Writes the mixture as JSON.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        std::fs::write(path, self.to_json()?)?;
        Ok(())
    }

    /// Reads a mixture written by [`Gmm::save`], validated.
    pub fn load(path: impl AsRef<Path>) -> Result<Gmm> {
        Gmm::from_json(&std::fs::read_to_string(path)?)
    }
}

impl rand::distr::Distribution<DVector<f64>> for Gmm {
    /// [`Gmm::sample`].
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> DVector<f64> {
        Gmm::sample(self, rng)
    }
}
