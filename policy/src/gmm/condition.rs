//! Conditioning (eq. 3.10) and Gaussian mixture regression (eq. 3.11).

use super::linalg::{cholesky, invert_lower_in_place, mahalanobis};
use super::{Gmm, LN_2PI, invalid, param};
use crate::error::{Error, Result};
use nalgebra::{DMatrix, DVector};

impl Gmm {
    /// Conditions on the values of the dimensions `given` (eq. 3.10): the mixture over the
    /// other dimensions, in increasing order. Builds a [`Conditioner`]; to condition often on
    /// one split, keep one.
    pub fn condition(&self, given: &[usize], values: &[f64]) -> Result<Gmm> {
        let mut c = Conditioner::new(self, given)?;
        c.condition(values)?.to_gmm()
    }

    /// Gaussian mixture regression (eq. 3.11): the expectation of the other dimensions given
    /// the values of `given`.
    pub fn regress(&self, given: &[usize], values: &[f64]) -> Result<DVector<f64>> {
        let mut c = Conditioner::new(self, given)?;
        Ok(c.condition(values)?.expectation())
    }

    /// Gaussian mixture regression with its uncertainty: the expectation `E[y | x_g]`
    /// (eq. 3.11, as [`Gmm::regress`]) and the covariance `Cov[y | x_g]` of the other
    /// dimensions `y` (in increasing order) given the values of `given`: the covariance of
    /// the whole conditional mixture, by the law of total covariance
    /// ([`Conditional::mixture_covariance`]). Builds a [`Conditioner`]; to regress often on
    /// one split, keep one.
    ///
    /// ```
    /// use haptic_policy::gmm::Gmm;
    /// use nalgebra::{DMatrix, DVector};
    ///
    /// // One Gaussian: the Schur complement, 2 - 1 * 1 / 1 = 1, whatever the given value.
    /// let s = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 2.0]);
    /// let g = Gmm::new(vec![1.0], vec![DVector::zeros(2)], vec![s])?;
    /// let (mean, cov) = g.regress_with_covariance(&[0], &[3.0])?;
    /// assert!((mean[0] - 3.0).abs() < 1e-12 && (cov[(0, 0)] - 1.0).abs() < 1e-12);
    /// # Ok::<(), haptic_policy::Error>(())
    /// ```
    pub fn regress_with_covariance(
        &self,
        given: &[usize],
        values: &[f64],
    ) -> Result<(DVector<f64>, DMatrix<f64>)> {
        let mut c = Conditioner::new(self, given)?;
        let c = c.condition(values)?;
        Ok((c.expectation(), c.mixture_covariance()))
    }
}

/// Conditioning of a mixture on a fixed split of its dimensions (eq. 3.10), precomputed: the
/// Cholesky factors of the given blocks `Sigma_gg`, the regression matrices
/// `A_k = Sigma_og Sigma_gg^-1` and the conditional covariances
/// `Sigma_oo - A_k Sigma_go`. [`Conditioner::condition`] then allocates nothing:
///
/// `pi_k|g ~ pi_k N(x_g; mu_g, Sigma_gg)` (normalised in log space), `mu_k|g = mu_o + A_k (x_g - mu_g)`.
#[derive(Clone, Debug)]
pub struct Conditioner {
    given: Vec<usize>,
    output: Vec<usize>,
    k: usize,
    log_weights: Vec<f64>,
    mean_g: Vec<f64>,
    mean_o: Vec<f64>,
    linv_g: Vec<f64>,
    log_norm_g: Vec<f64>,
    regression: Vec<f64>,
    covariances: Vec<DMatrix<f64>>,
    // Per call.
    diff: Vec<f64>,
    out_log_weights: Vec<f64>,
    out_weights: Vec<f64>,
    out_means: Vec<f64>,
}

impl Conditioner {
    /// Conditioning on the dimensions `given` (distinct, in range, not all), the output
    /// being the other dimensions in increasing order.
    pub fn new(gmm: &Gmm, given: &[usize]) -> Result<Self> {
        let output: Vec<usize> = (0..gmm.dim()).filter(|i| !given.contains(i)).collect();
        Self::with_output(gmm, given, &output)
    }

    /// Conditioning on `given` with the output dimensions `output`, in that order (the two
    /// disjoint, distinct, in range, neither empty).
    pub fn with_output(gmm: &Gmm, given: &[usize], output: &[usize]) -> Result<Self> {
        let d = gmm.dim();
        let mut seen = vec![false; d];
        for &i in given.iter().chain(output) {
            if i >= d || seen[i] {
                return Err(param(
                    "dimensions",
                    format!(
                        "given {given:?} and output {output:?} must be distinct dimensions below {d}"
                    ),
                ));
            }
            seen[i] = true;
        }
        if given.is_empty() || output.is_empty() {
            return Err(param(
                "dimensions",
                "the given and output dimensions must both be non-empty".into(),
            ));
        }
        let (dg, dout, k) = (given.len(), output.len(), gmm.len());
        let mut c = Conditioner {
            given: given.to_vec(),
            output: output.to_vec(),
            k,
            log_weights: gmm.log_weights.clone(),
            mean_g: Vec::with_capacity(k * dg),
            mean_o: Vec::with_capacity(k * dout),
            linv_g: vec![0.0; k * dg * dg],
            log_norm_g: vec![0.0; k],
            regression: Vec::with_capacity(k * dout * dg),
            covariances: Vec::with_capacity(k),
            diff: vec![0.0; dg],
            out_log_weights: vec![0.0; k],
            out_weights: vec![0.0; k],
            out_means: vec![0.0; k * dout],
        };
        for comp in 0..k {
            let mu = &gmm.means[comp];
            let s = &gmm.covariances[comp];
            c.mean_g.extend(given.iter().map(|&i| mu[i]));
            c.mean_o.extend(output.iter().map(|&i| mu[i]));
            let sgg = DMatrix::from_fn(dg, dg, |a, b| s[(given[a], given[b])]);
            let sog = DMatrix::from_fn(dout, dg, |a, b| s[(output[a], given[b])]);
            let soo = DMatrix::from_fn(dout, dout, |a, b| s[(output[a], output[b])]);
            let flat: Vec<f64> = sgg.transpose().iter().copied().collect(); // row-major
            let logdet = cholesky(
                &flat,
                dg,
                &mut c.linv_g[comp * dg * dg..(comp + 1) * dg * dg],
            )
            .ok_or(Error::Singular { component: comp })?;
            invert_lower_in_place(&mut c.linv_g[comp * dg * dg..(comp + 1) * dg * dg], dg);
            c.log_norm_g[comp] = -0.5 * (dg as f64 * LN_2PI + logdet);
            let chol = sgg
                .clone()
                .cholesky()
                .ok_or(Error::Singular { component: comp })?;
            // A = Sigma_og Sigma_gg^-1  <=>  Sigma_gg A^T = Sigma_go.
            let a = chol.solve(&sog.transpose()).transpose();
            let cov = &soo - &a * sog.transpose();
            let cov = (&cov + cov.transpose()) * 0.5;
            c.regression.extend(a.transpose().iter().copied()); // row-major dout x dg
            c.covariances.push(cov);
        }
        Ok(c)
    }

    /// The given dimensions.
    pub fn given(&self) -> &[usize] {
        &self.given
    }

    /// The output dimensions.
    pub fn output(&self) -> &[usize] {
        &self.output
    }

    /// Conditions on the values of the given dimensions (in the order of [`given`](Self::given)).
    ///
    /// The weights are computed in log space and normalised by log-sum-exp, so a point far
    /// from every component still gets finite weights (the component nearest in Mahalanobis
    /// terms, weighted by its prior, wins). Errors on a wrong length or a non-finite value, or
    /// if the point is so far that every log density overflows.
    pub fn condition(&mut self, values: &[f64]) -> Result<Conditional<'_>> {
        let (dg, dout) = (self.given.len(), self.output.len());
        if values.len() != dg {
            return Err(invalid(
                "conditioning",
                format!("{} values for {dg} given dimensions", values.len()),
            ));
        }
        if !values.iter().all(|v| v.is_finite()) {
            return Err(invalid(
                "conditioning",
                format!("non-finite values {values:?}"),
            ));
        }
        let mut mx = f64::NEG_INFINITY;
        for comp in 0..self.k {
            for ((t, a), b) in self
                .diff
                .iter_mut()
                .zip(values)
                .zip(&self.mean_g[comp * dg..(comp + 1) * dg])
            {
                *t = a - b;
            }
            let m = mahalanobis(
                &self.linv_g[comp * dg * dg..(comp + 1) * dg * dg],
                dg,
                &self.diff,
            );
            let lw = self.log_weights[comp] + self.log_norm_g[comp] - 0.5 * m;
            self.out_log_weights[comp] = lw;
            mx = mx.max(lw);
            let a = &self.regression[comp * dout * dg..(comp + 1) * dout * dg];
            for (o, out) in self.out_means[comp * dout..(comp + 1) * dout]
                .iter_mut()
                .enumerate()
            {
                let row = &a[o * dg..(o + 1) * dg];
                *out = self.mean_o[comp * dout + o]
                    + row.iter().zip(&self.diff).map(|(x, y)| x * y).sum::<f64>();
            }
        }
        if !mx.is_finite() {
            return Err(invalid(
                "conditioning",
                format!("{values:?} is too far from every component"),
            ));
        }
        let s: f64 = self.out_log_weights.iter().map(|l| (l - mx).exp()).sum();
        let l = mx + s.ln();
        for (lw, w) in self.out_log_weights.iter_mut().zip(&mut self.out_weights) {
            *lw -= l;
            *w = lw.exp();
        }
        Ok(Conditional {
            dim: dout,
            log_weights: &self.out_log_weights,
            weights: &self.out_weights,
            means: &self.out_means,
            covariances: &self.covariances,
        })
    }
}

/// A conditional mixture (eq. 3.10), borrowed from its [`Conditioner`].
#[derive(Clone, Copy, Debug)]
pub struct Conditional<'a> {
    dim: usize,
    log_weights: &'a [f64],
    weights: &'a [f64],
    means: &'a [f64],
    covariances: &'a [DMatrix<f64>],
}

impl<'a> Conditional<'a> {
    /// The number of components.
    pub fn len(&self) -> usize {
        self.weights.len()
    }

    /// Always `false`.
    pub fn is_empty(&self) -> bool {
        self.weights.is_empty()
    }

    /// The output dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The normalised log weights `ln pi_k|g`.
    pub fn log_weights(&self) -> &'a [f64] {
        self.log_weights
    }

    /// The normalised weights `pi_k|g`.
    pub fn weights(&self) -> &'a [f64] {
        self.weights
    }

    /// The conditional mean of component `k` (panics if `k >= len()`).
    pub fn mean(&self, k: usize) -> &'a [f64] {
        &self.means[k * self.dim..(k + 1) * self.dim]
    }

    /// The conditional covariance of component `k` (independent of the given values).
    pub fn covariance(&self, k: usize) -> &'a DMatrix<f64> {
        &self.covariances[k]
    }

    /// Gaussian mixture regression (eq. 3.11), `sum_k pi_k|g mu_k|g`, written to `out`
    /// (`dim()` values).
    pub fn expectation_into(&self, out: &mut [f64]) {
        out.fill(0.0);
        for (k, w) in self.weights.iter().enumerate() {
            for (o, m) in out.iter_mut().zip(self.mean(k)) {
                *o += w * m;
            }
        }
    }

    /// Gaussian mixture regression (eq. 3.11).
    pub fn expectation(&self) -> DVector<f64> {
        let mut out = DVector::zeros(self.dim);
        self.expectation_into(out.as_mut_slice());
        out
    }

    /// The covariance of the whole conditional mixture, `Cov[y | x_g]`, by the law of total
    /// covariance: `sum_k pi_k|g (Sigma_k|g + (mu_k|g - m)(mu_k|g - m)^T)` with `m` the
    /// [`expectation`](Self::expectation): the components' own spread plus the spread of
    /// their means. Symmetric; a `dim() x dim()` matrix.
    pub fn mixture_covariance(&self) -> DMatrix<f64> {
        let d = self.dim;
        let mut mean = vec![0.0; d];
        self.expectation_into(&mut mean);
        let mut out = DMatrix::zeros(d, d);
        let mut diff = vec![0.0; d];
        for (k, &w) in self.weights.iter().enumerate() {
            for ((t, a), b) in diff.iter_mut().zip(self.mean(k)).zip(&mean) {
                *t = a - b;
            }
            let s = &self.covariances[k];
            for j in 0..d {
                for i in 0..d {
                    out[(i, j)] += w * (s[(i, j)] + diff[i] * diff[j]);
                }
            }
        }
        out
    }

    /// The conditional as a [`Gmm`].
    pub fn to_gmm(&self) -> Result<Gmm> {
        Gmm::new(
            self.weights.to_vec(),
            (0..self.len())
                .map(|k| DVector::from_column_slice(self.mean(k)))
                .collect(),
            self.covariances.to_vec(),
        )
    }
}
