//! Gaussian mixture models with full covariances: weighted EM, BIC model selection
//! ([`select_by_bic`], which reports what it skipped and whether its choice is at the edge of
//! the candidates), sampling ([`Gmm::sample`]), conditioning (eq. 3.10) and Gaussian mixture
//! regression (eq. 3.11) with its conditional covariance ([`Gmm::regress_with_covariance`]).
//!
//! ## Data layout
//! A data set is a [`Samples`]: a row-major `&[f64]` of `n * dim` values, sample `i` being
//! `values[i * dim..(i + 1) * dim]`. Every per-sample loop of the fit reads it contiguously
//! and writes into buffers sized once per fit (the responsibilities, `n * K`, sample-major),
//! so nothing is allocated per sample or per iteration.
//!
//! ## Fitting
//! [`Gmm::fit`] seeds the means by weighted k-means++ (the first mean drawn by weight, each
//! next one by weight times the squared distance to the nearest mean so far), refines them
//! by at most [`LLOYD_ITERATIONS`] weighted Lloyd (k-means) iterations, assigns every sample
//! to its nearest mean, takes one M step from these hard assignments (weights, means,
//! covariances plus the floor), then runs EM until the gain of the log-likelihood per unit
//! of sample weight falls below [`EmConfig::tolerance`] or [`EmConfig::max_iterations`] M steps
//! were taken. [`Gmm::fit_from_means`] starts from given means (the hard-assignment M step,
//! then EM) and draws nothing. The E step works in log space (log-sum-exp per sample).
//!
//! The per-sample loops run with the dimension as a compile-time constant for `d <= 8`
//! (unrolled), and Mahalanobis distances come from the inverse Cholesky factors (a
//! triangular product, no chain of divisions). On one core of a shared two-core machine
//! (release build, under load), EM on 20,000 samples of dimension 7 with `K = 40` takes about
//! 20 ms per iteration: 2.0 s for 100 iterations.
//!
//! A component whose total responsibility falls to (almost) zero keeps its parameters with
//! weight zero during the fit and is removed from the returned mixture.
//!
//! EM never decreases the likelihood when the floor is zero; the floor added to each
//! covariance (a regulariser against collapsing components) makes the M step a close
//! approximation of the maximiser, so with a floor tiny decreases of the order of the floor
//! are possible.

mod condition;
mod em;
mod linalg;
mod mixture;
mod select;
#[cfg(test)]
#[allow(clippy::needless_range_loop)]
pub(crate) mod tests;

pub use condition::{Conditional, Conditioner};
pub(crate) use em::Em;
pub(crate) use linalg::{cholesky, invert_lower_in_place, mahalanobis};
pub use mixture::Gmm;
pub use select::{
    BicReport, BicSelection, CandidateEdge, SkipReason, SkippedCandidate, free_parameters,
    select_by_bic, select_by_bic_bracketed,
};

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// The most weighted Lloyd iterations [`Gmm::fit`] runs after the k-means++ seeding.
pub const LLOYD_ITERATIONS: usize = 10;

/// Relative total responsibility (of the total sample weight) below which a component is
/// considered dead during EM.
const DEAD: f64 = 1e-12;

/// `ln(2 pi)`.
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// A data set: `n` samples of dimension `dim`, row-major.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Samples<'a> {
    values: &'a [f64],
    dim: usize,
}

impl<'a> Samples<'a> {
    /// Samples of dimension `dim` from a row-major slice. Errors on `dim == 0`, a length that
    /// is not a multiple of `dim` (ragged rows) or a non-finite value.
    pub fn new(values: &'a [f64], dim: usize) -> Result<Self> {
        if dim == 0 {
            return Err(invalid("samples", "the dimension is zero".into()));
        }
        if !values.len().is_multiple_of(dim) {
            return Err(invalid(
                "samples",
                format!("{} values are not rows of {dim}", values.len()),
            ));
        }
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(invalid(
                "samples",
                format!("value {} of sample {} is {}", i % dim, i / dim, values[i]),
            ));
        }
        Ok(Samples { values, dim })
    }

    /// The number of samples.
    pub fn len(&self) -> usize {
        self.values.len() / self.dim
    }

    /// Whether there is no sample.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// The dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Sample `i`.
    pub fn row(&self, i: usize) -> &'a [f64] {
        &self.values[i * self.dim..(i + 1) * self.dim]
    }

    /// The values, row-major.
    pub fn values(&self) -> &'a [f64] {
        self.values
    }
}

fn invalid(what: &'static str, reason: String) -> Error {
    Error::InvalidData { what, reason }
}

fn param(name: &'static str, reason: String) -> Error {
    Error::InvalidParameter { name, reason }
}

/// Parameters of EM.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EmConfig {
    /// The number of components `K` (at least 1). [`Gmm::fit_from_means`] and
    /// [`select_by_bic`] set it themselves.
    pub components: usize,
    /// The most M steps (at least 1).
    pub max_iterations: usize,
    /// EM stops when the log-likelihood gains less than this per unit of sample weight in one
    /// iteration (non-negative, finite).
    pub tolerance: f64,
    /// Added to the diagonal of every covariance at each M step (non-negative, finite; in
    /// squared data units): the regularisation floor that keeps the covariances positive
    /// definite.
    pub covariance_floor: f64,
}

impl Default for EmConfig {
    /// One component, 200 iterations, tolerance `1e-6`, floor `1e-6`.
    fn default() -> Self {
        EmConfig {
            components: 1,
            max_iterations: 200,
            tolerance: 1e-6,
            covariance_floor: 1e-6,
        }
    }
}

impl EmConfig {
    /// A validated configuration.
    pub fn new(
        components: usize,
        max_iterations: usize,
        tolerance: f64,
        covariance_floor: f64,
    ) -> Result<Self> {
        let c = EmConfig {
            components,
            max_iterations,
            tolerance,
            covariance_floor,
        };
        c.validate()?;
        Ok(c)
    }

    /// Checks the ranges documented on the fields.
    pub fn validate(&self) -> Result<()> {
        if self.components == 0 {
            return Err(param("components", "must be at least 1".into()));
        }
        if self.max_iterations == 0 {
            return Err(param("max_iterations", "must be at least 1".into()));
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return Err(param(
                "tolerance",
                format!("must be non-negative and finite, got {}", self.tolerance),
            ));
        }
        if !(self.covariance_floor.is_finite() && self.covariance_floor >= 0.0) {
            return Err(param(
                "covariance_floor",
                format!(
                    "must be non-negative and finite, got {}",
                    self.covariance_floor
                ),
            ));
        }
        Ok(())
    }
}

/// What a fit did.
#[derive(Clone, Debug, PartialEq)]
pub struct FitReport {
    /// The number of M steps taken.
    pub iterations: usize,
    /// The weighted log-likelihood after the initialisation and after every M step (the last
    /// entry is that of the returned mixture).
    pub log_likelihood: Vec<f64>,
    /// Whether the tolerance was met before `max_iterations`.
    pub converged: bool,
    /// The number of components of the returned mixture (dead components removed).
    pub components: usize,
}

/// Checks sample weights (one per sample, finite, non-negative, positive total) and returns
/// them (ones when absent) with their total.
pub(crate) fn checked_weights(
    n: usize,
    weights: Option<&[f64]>,
    what: &'static str,
) -> Result<(Vec<f64>, f64)> {
    let w = match weights {
        Some(w) => {
            if w.len() != n {
                return Err(invalid(
                    what,
                    format!("{} weights for {n} samples", w.len()),
                ));
            }
            if let Some(i) = w.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
                return Err(invalid(
                    what,
                    format!(
                        "weight {i} is {}; weights must be finite and non-negative",
                        w[i]
                    ),
                ));
            }
            w.to_vec()
        }
        None => vec![1.0; n],
    };
    let total: f64 = w.iter().sum();
    if !(total > 0.0 && total.is_finite()) {
        return Err(invalid(what, format!("the total sample weight is {total}")));
    }
    Ok((w, total))
}
