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

use crate::error::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};
use std::path::Path;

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

// ---------------------------------------------------------------------------------------------
// Small dense kernels on row-major flat matrices.

/// The inverse Cholesky factor of component `c`'s covariance (row-major `d x d`) into `linv`,
/// and its log-determinant; a covariance that is not positive definite is
/// [`Error::Singular`].
fn factor(cov: &[f64], d: usize, linv: &mut [f64], c: usize) -> Result<f64> {
    let logdet = cholesky(cov, d, linv).ok_or(Error::Singular { component: c })?;
    invert_lower_in_place(linv, d);
    Ok(logdet)
}

/// Cholesky factor `L` (lower, row-major, zeros above) of the symmetric `d x d` matrix `a`;
/// returns `ln |a|`, or `None` if `a` is not (numerically) positive definite.
pub(crate) fn cholesky(a: &[f64], d: usize, l: &mut [f64]) -> Option<f64> {
    let mut logdet = 0.0;
    for i in 0..d {
        for j in 0..=i {
            let mut s = a[i * d + j];
            for p in 0..j {
                s -= l[i * d + p] * l[j * d + p];
            }
            if i == j {
                if !(s > 0.0 && s.is_finite()) {
                    return None;
                }
                let r = s.sqrt();
                l[i * d + i] = r;
                logdet += 2.0 * r.ln();
            } else {
                l[i * d + j] = s / l[j * d + j];
            }
        }
        for j in i + 1..d {
            l[i * d + j] = 0.0;
        }
    }
    Some(logdet)
}

/// Inverts a lower-triangular factor in place (row by row; each entry is overwritten only
/// once it is no longer needed).
pub(crate) fn invert_lower_in_place(l: &mut [f64], d: usize) {
    for i in 0..d {
        let lii = l[i * d + i];
        for j in 0..i {
            let mut s = 0.0;
            for p in j..i {
                s += l[i * d + p] * l[p * d + j];
            }
            l[i * d + j] = -s / lii;
        }
        l[i * d + i] = 1.0 / lii;
    }
}

/// `|L^-1 v|^2`, the squared Mahalanobis length of `v`, from the inverse factor `L^-1`
/// (lower triangular, row-major): a triangular matrix-vector product, without the chain of
/// dependent divisions of a forward substitution.
#[inline]
pub(crate) fn mahalanobis(linv: &[f64], d: usize, v: &[f64]) -> f64 {
    let mut s = 0.0;
    for i in 0..d {
        let row = &linv[i * d..i * d + i + 1];
        let y: f64 = row.iter().zip(&v[..=i]).map(|(a, b)| a * b).sum();
        s += y * y;
    }
    s
}

/// Runs `$body` with `$d` a compile-time constant for the common dimensions 1 to 8 (so that
/// the per-sample loops unroll), and the runtime dimension otherwise.
macro_rules! with_dim {
    ($self:ident . $f:ident :: <_> ($($arg:expr),*)) => {
        match $self.d {
            1 => $self.$f::<1>($($arg),*),
            2 => $self.$f::<2>($($arg),*),
            3 => $self.$f::<3>($($arg),*),
            4 => $self.$f::<4>($($arg),*),
            5 => $self.$f::<5>($($arg),*),
            6 => $self.$f::<6>($($arg),*),
            7 => $self.$f::<7>($($arg),*),
            8 => $self.$f::<8>($($arg),*),
            _ => $self.$f::<0>($($arg),*),
        }
    };
}

/// Natural log of the sum of the exponentials, `-inf` for none (or all `-inf`).
fn log_sum_exp(v: &[f64]) -> f64 {
    let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !m.is_finite() {
        return m;
    }
    m + v.iter().map(|x| (x - m).exp()).sum::<f64>().ln()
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

// ---------------------------------------------------------------------------------------------
// The EM engine on flat buffers, shared by `Gmm::fit*` and the belief compression.

/// EM state and scratch: parameters of `k` components of dimension `d`, flat and row-major.
#[derive(Clone, Debug, Default)]
pub(crate) struct Em {
    pub(crate) d: usize,
    pub(crate) k: usize,
    pub(crate) weights: Vec<f64>,
    log_weights: Vec<f64>,
    pub(crate) means: Vec<f64>,
    pub(crate) covs: Vec<f64>,
    linv: Vec<f64>,
    pub(crate) log_dets: Vec<f64>,
    log_norm: Vec<f64>,
    resp: Vec<f64>,
    acc_n: Vec<f64>,
    acc_mean: Vec<f64>,
    acc_cov: Vec<f64>,
    diff: Vec<f64>,
    global: Vec<f64>,
    pub(crate) trace: Vec<f64>,
}

/// Sets `v` to `len` zeros, reusing its capacity.
pub(crate) fn zeroed(v: &mut Vec<f64>, len: usize) {
    v.clear();
    v.resize(len, 0.0);
}

impl Em {
    /// Sizes the buffers for `k` components of dimension `d` on `n` points.
    pub(crate) fn reset(&mut self, d: usize, k: usize, n: usize) {
        self.d = d;
        self.k = k;
        zeroed(&mut self.weights, k);
        zeroed(&mut self.log_weights, k);
        zeroed(&mut self.means, k * d);
        zeroed(&mut self.covs, k * d * d);
        zeroed(&mut self.linv, k * d * d);
        zeroed(&mut self.log_dets, k);
        zeroed(&mut self.log_norm, k);
        zeroed(&mut self.resp, n * k);
        zeroed(&mut self.acc_n, k);
        zeroed(&mut self.acc_mean, k * d);
        zeroed(&mut self.acc_cov, k * d * d);
        zeroed(&mut self.diff, d);
    }

    /// Recomputes the Cholesky factors, log-determinants and log weights.
    fn refresh(&mut self) -> Result<()> {
        let (d, dd) = (self.d, self.d * self.d);
        for c in 0..self.k {
            if self.weights[c] <= 0.0 {
                self.log_weights[c] = f64::NEG_INFINITY;
                continue;
            }
            let logdet = factor(
                &self.covs[c * dd..(c + 1) * dd],
                d,
                &mut self.linv[c * dd..(c + 1) * dd],
                c,
            )?;
            self.log_dets[c] = logdet;
            self.log_norm[c] = -0.5 * (d as f64 * LN_2PI + logdet);
            self.log_weights[c] = self.weights[c].ln();
        }
        Ok(())
    }

    /// E step: responsibilities of every point, and the weighted log-likelihood.
    fn e_step(&mut self, x: &[f64], w: &[f64]) -> f64 {
        with_dim!(self.e_step_n::<_>(x, w))
    }

    /// The E step with the dimension `N` known at compile time (`0`: at run time).
    #[allow(clippy::needless_range_loop)] // `c` indexes five parallel arrays.
    fn e_step_n<const N: usize>(&mut self, x: &[f64], w: &[f64]) -> f64 {
        let d = if N == 0 { self.d } else { N };
        let (k, dd) = (self.k, d * d);
        let mut ll = 0.0;
        for (i, (xi, row)) in x
            .chunks_exact(d)
            .zip(self.resp.chunks_exact_mut(k))
            .enumerate()
        {
            if w[i] == 0.0 {
                row.fill(0.0);
                continue;
            }
            let mut mx = f64::NEG_INFINITY;
            for c in 0..k {
                let lw = self.log_weights[c];
                if lw == f64::NEG_INFINITY {
                    row[c] = lw;
                    continue;
                }
                let mu = &self.means[c * d..(c + 1) * d];
                for ((t, a), b) in self.diff.iter_mut().zip(xi).zip(mu) {
                    *t = a - b;
                }
                let m = mahalanobis(&self.linv[c * dd..(c + 1) * dd], d, &self.diff);
                let lp = lw + self.log_norm[c] - 0.5 * m;
                row[c] = lp;
                mx = mx.max(lp);
            }
            let mut s = 0.0;
            for r in row.iter_mut() {
                // Components more than e^-40 below the best get no responsibility.
                let e = if *r - mx > -40.0 {
                    (*r - mx).exp()
                } else {
                    0.0
                };
                *r = e;
                s += e;
            }
            let inv = 1.0 / s;
            row.iter_mut().for_each(|r| *r *= inv);
            ll += w[i] * (mx + s.ln());
        }
        ll
    }

    /// M step from the responsibilities; `scatter` (`d * d` per point) is added to the
    /// covariance sums in proportion to the responsibility. One pass: the moments are taken
    /// about the previous means (numerically as stable as two passes, since the new means are
    /// close to them) and shifted to the new ones.
    fn m_step(
        &mut self,
        x: &[f64],
        w: &[f64],
        scatter: Option<&[f64]>,
        total: f64,
        floor: f64,
    ) -> Result<()> {
        with_dim!(self.m_step_n::<_>(x, w, scatter, total, floor))
    }

    /// The M step with the dimension `N` known at compile time (`0`: at run time).
    fn m_step_n<const N: usize>(
        &mut self,
        x: &[f64],
        w: &[f64],
        scatter: Option<&[f64]>,
        total: f64,
        floor: f64,
    ) -> Result<()> {
        let d = if N == 0 { self.d } else { N };
        let (k, dd) = (self.k, d * d);
        self.acc_n.fill(0.0);
        self.acc_mean.fill(0.0);
        self.acc_cov.fill(0.0);
        for (i, (xi, row)) in x.chunks_exact(d).zip(self.resp.chunks_exact(k)).enumerate() {
            let wi = w[i];
            if wi == 0.0 {
                continue;
            }
            for (c, &r) in row.iter().enumerate() {
                if r == 0.0 {
                    continue;
                }
                let rw = r * wi;
                let mu = &self.means[c * d..(c + 1) * d];
                for ((t, a), b) in self.diff.iter_mut().zip(xi).zip(mu) {
                    *t = a - b;
                }
                self.acc_n[c] += rw;
                for (m, t) in self.acc_mean[c * d..(c + 1) * d].iter_mut().zip(&self.diff) {
                    *m += rw * t;
                }
                let acc = &mut self.acc_cov[c * dd..(c + 1) * dd];
                for (acc_row, &da) in acc.chunks_exact_mut(d).zip(&self.diff) {
                    let t = rw * da;
                    for (v, &db) in acc_row.iter_mut().zip(&self.diff) {
                        *v += t * db;
                    }
                }
                if let Some(s) = scatter {
                    for (v, sv) in acc.iter_mut().zip(&s[i * dd..(i + 1) * dd]) {
                        *v += r * sv;
                    }
                }
            }
        }
        let dead = DEAD * total;
        for c in 0..k {
            let n = self.acc_n[c];
            if n <= dead {
                self.weights[c] = 0.0;
                continue;
            }
            self.weights[c] = n / total;
            let inv = 1.0 / n;
            for j in 0..d {
                self.diff[j] = self.acc_mean[c * d + j] * inv;
                self.means[c * d + j] += self.diff[j];
            }
            let cov = &mut self.covs[c * dd..(c + 1) * dd];
            let acc = &self.acc_cov[c * dd..(c + 1) * dd];
            for a in 0..d {
                for b in a..d {
                    let v = 0.5 * (acc[a * d + b] + acc[b * d + a]) * inv
                        - self.diff[a] * self.diff[b]
                        + if a == b { floor } else { 0.0 };
                    cov[a * d + b] = v;
                    cov[b * d + a] = v;
                }
            }
        }
        self.refresh()
    }

    /// Assigns every point to its nearest mean of `init` (`k * d`) and takes the M step from
    /// those hard assignments. A mean that receives no point keeps its position and the
    /// overall covariance, with weight zero.
    pub(crate) fn hard_init(
        &mut self,
        x: &[f64],
        w: &[f64],
        init: &[f64],
        scatter: Option<&[f64]>,
        total: f64,
        floor: f64,
    ) -> Result<()> {
        let (d, k, dd) = (self.d, self.k, self.d * self.d);
        self.means.copy_from_slice(init);
        // The overall weighted covariance, for means that get no point.
        zeroed(&mut self.acc_mean, d);
        for (xi, &wi) in x.chunks_exact(d).zip(w) {
            for (m, v) in self.acc_mean.iter_mut().zip(xi) {
                *m += wi * v;
            }
        }
        self.acc_mean.iter_mut().for_each(|m| *m /= total);
        let mut global = std::mem::take(&mut self.global);
        zeroed(&mut global, dd);
        for (i, (xi, &wi)) in x.chunks_exact(d).zip(w).enumerate() {
            for a in 0..d {
                for b in 0..d {
                    global[a * d + b] +=
                        wi * (xi[a] - self.acc_mean[a]) * (xi[b] - self.acc_mean[b]);
                }
            }
            if let Some(s) = scatter {
                for (g, v) in global.iter_mut().zip(&s[i * dd..(i + 1) * dd]) {
                    *g += v;
                }
            }
        }
        for a in 0..d {
            for b in 0..d {
                global[a * d + b] = global[a * d + b] / total + if a == b { floor } else { 0.0 };
            }
        }
        zeroed(&mut self.acc_mean, k * d);
        for c in 0..k {
            self.covs[c * dd..(c + 1) * dd].copy_from_slice(&global);
        }
        self.global = global;
        for (xi, row) in x.chunks_exact(d).zip(self.resp.chunks_exact_mut(k)) {
            row.fill(0.0);
            row[nearest(xi, &self.means, d)] = 1.0;
        }
        self.m_step(x, w, scatter, total, floor)
    }

    /// EM from the current parameters: at most `max_iterations` M steps; the log-likelihood
    /// trace is left in `trace`. Returns the M steps taken and whether EM converged.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn run(
        &mut self,
        x: &[f64],
        w: &[f64],
        scatter: Option<&[f64]>,
        total: f64,
        max_iterations: usize,
        tolerance: f64,
        floor: f64,
    ) -> Result<(usize, bool)> {
        self.trace.clear();
        let mut prev = self.e_step(x, w);
        self.trace.push(prev);
        let mut converged = false;
        let mut iterations = 0;
        while iterations < max_iterations {
            self.m_step(x, w, scatter, total, floor)?;
            iterations += 1;
            let ll = self.e_step(x, w);
            self.trace.push(ll);
            if (ll - prev).abs() <= tolerance * total {
                converged = true;
                break;
            }
            prev = ll;
        }
        Ok((iterations, converged))
    }
}

/// Index of the mean (`d` values each) nearest to `x`.
fn nearest(x: &[f64], means: &[f64], d: usize) -> usize {
    let mut best = (f64::INFINITY, 0);
    for (c, mu) in means.chunks_exact(d).enumerate() {
        let s: f64 = x.iter().zip(mu).map(|(a, b)| (a - b) * (a - b)).sum();
        if s < best.0 {
            best = (s, c);
        }
    }
    best.1
}

/// Weighted k-means++ seeding and Lloyd refinement: `k * d` means.
fn kmeans(x: &[f64], w: &[f64], d: usize, k: usize, rng: &mut dyn Rng) -> Vec<f64> {
    let n = w.len();
    let mut means = Vec::with_capacity(k * d);
    let mut dist = vec![f64::INFINITY; n];
    let draw = |scores: &mut dyn Iterator<Item = f64>, total: f64, rng: &mut dyn Rng| -> usize {
        let u = rng.random::<f64>() * total;
        let mut acc = 0.0;
        let mut last = 0;
        for (i, s) in scores.enumerate() {
            if s > 0.0 {
                last = i;
                acc += s;
                if acc > u {
                    return i;
                }
            }
        }
        last
    };
    let total: f64 = w.iter().sum();
    let first = draw(&mut w.iter().copied(), total, rng);
    means.extend_from_slice(&x[first * d..(first + 1) * d]);
    while means.len() < k * d {
        let c = means.len() / d - 1;
        let mu = &means[c * d..(c + 1) * d];
        for (i, xi) in x.chunks_exact(d).enumerate() {
            let s: f64 = xi.iter().zip(mu).map(|(a, b)| (a - b) * (a - b)).sum();
            dist[i] = dist[i].min(s);
        }
        let score_total: f64 = w.iter().zip(&dist).map(|(a, b)| a * b).sum();
        let next = if score_total > 0.0 {
            draw(
                &mut w.iter().zip(&dist).map(|(a, b)| a * b),
                score_total,
                rng,
            )
        } else {
            // Fewer distinct points than means: repeat one (it will get no weight).
            draw(&mut w.iter().copied(), total, rng)
        };
        means.extend_from_slice(&x[next * d..(next + 1) * d]);
    }
    // Lloyd iterations.
    let mut assign = vec![usize::MAX; n];
    let mut sums = vec![0.0; k * d];
    let mut mass = vec![0.0; k];
    for _ in 0..LLOYD_ITERATIONS {
        let mut changed = false;
        for (i, xi) in x.chunks_exact(d).enumerate() {
            let c = nearest(xi, &means, d);
            if assign[i] != c {
                assign[i] = c;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        sums.fill(0.0);
        mass.fill(0.0);
        for (i, xi) in x.chunks_exact(d).enumerate() {
            let c = assign[i];
            mass[c] += w[i];
            for (s, v) in sums[c * d..(c + 1) * d].iter_mut().zip(xi) {
                *s += w[i] * v;
            }
        }
        for c in 0..k {
            if mass[c] > 0.0 {
                for j in 0..d {
                    means[c * d + j] = sums[c * d + j] / mass[c];
                }
            }
        }
    }
    means
}

// ---------------------------------------------------------------------------------------------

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
    means: Vec<DVector<f64>>,
    covariances: Vec<DMatrix<f64>>,
    // Cache: flat row-major means, Cholesky factors (for sampling) and their inverses,
    // log-normalisers, log weights.
    flat_means: Vec<f64>,
    chol: Vec<f64>,
    linv: Vec<f64>,
    log_dets: Vec<f64>,
    log_norm: Vec<f64>,
    log_weights: Vec<f64>,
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
        Gmm::new(f.weights, means, covariances)
    }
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
        let weights: Vec<f64> = weights.iter().map(|w| w / total).collect();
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

    /// Fits `config.components` components to `data` by EM (module docs: weighted k-means++
    /// seeding from `rng`, Lloyd refinement, then EM). `weights` are per-sample, finite and
    /// non-negative (ones when absent). Errors (`InvalidData`) on a zero total weight, fewer
    /// samples of positive weight than components, a wrong number of weights; `Singular` if a
    /// covariance is not positive definite (only possible with a zero floor).
    pub fn fit(
        data: Samples<'_>,
        weights: Option<&[f64]>,
        config: &EmConfig,
        rng: &mut dyn Rng,
    ) -> Result<(Gmm, FitReport)> {
        config.validate()?;
        let (w, total) = checked_weights(data.len(), weights, "mixture fit")?;
        let live = w.iter().filter(|&&v| v > 0.0).count();
        if live < config.components {
            return Err(invalid(
                "mixture fit",
                format!(
                    "{live} samples of positive weight for {} components",
                    config.components
                ),
            ));
        }
        let init = kmeans(data.values(), &w, data.dim(), config.components, rng);
        fit_flat(data, &w, total, &init, config)
    }

    /// Fits by EM from the given initial means (row-major, `m * dim` values: `m` components;
    /// `config.components` is ignored): every sample is assigned to its nearest mean, one M
    /// step from these assignments, then EM. Deterministic.
    pub fn fit_from_means(
        data: Samples<'_>,
        weights: Option<&[f64]>,
        initial_means: &[f64],
        config: &EmConfig,
    ) -> Result<(Gmm, FitReport)> {
        let d = data.dim();
        if initial_means.is_empty() || !initial_means.len().is_multiple_of(d) {
            return Err(invalid(
                "mixture fit",
                format!(
                    "{} initial mean values are not rows of {d}",
                    initial_means.len()
                ),
            ));
        }
        if !initial_means.iter().all(|v| v.is_finite()) {
            return Err(invalid("mixture fit", "non-finite initial mean".into()));
        }
        let config = EmConfig {
            components: initial_means.len() / d,
            ..*config
        };
        config.validate()?;
        let (w, total) = checked_weights(data.len(), weights, "mixture fit")?;
        fit_flat(data, &w, total, initial_means, &config)
    }

    /// Fits by EM started from a whole mixture: the first E step takes the responsibilities
    /// of `initial` (its weights, means and covariances), then EM runs as in
    /// [`Gmm::fit`] (`config.components` is ignored: the number of components is that of
    /// `initial`). With weighted samples every M step is the weighted update; from a mixture
    /// that EM has converged on, unweighted, EM stays where it is. Deterministic. Errors
    /// (`InvalidData`) on data of another dimension than `initial` or bad weights.
    pub fn fit_from_mixture(
        data: Samples<'_>,
        weights: Option<&[f64]>,
        initial: &Gmm,
        config: &EmConfig,
    ) -> Result<(Gmm, FitReport)> {
        let (d, k) = (data.dim(), initial.len());
        if initial.dim() != d {
            return Err(invalid(
                "mixture fit",
                format!(
                    "samples of dimension {d} for a mixture of {}",
                    initial.dim()
                ),
            ));
        }
        let config = EmConfig {
            components: k,
            ..*config
        };
        config.validate()?;
        let (w, total) = checked_weights(data.len(), weights, "mixture fit")?;
        let mut em = Em::default();
        em.reset(d, k, data.len());
        let dd = d * d;
        for c in 0..k {
            em.weights[c] = initial.weights()[c];
            em.means[c * d..(c + 1) * d].copy_from_slice(initial.means()[c].as_slice());
            // Symmetric: the column-major storage is also the row-major matrix.
            em.covs[c * dd..(c + 1) * dd].copy_from_slice(initial.covariances()[c].as_slice());
        }
        em.refresh()?;
        run_to_mixture(&mut em, data, &w, total, &config)
    }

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

fn fit_flat(
    data: Samples<'_>,
    w: &[f64],
    total: f64,
    init: &[f64],
    config: &EmConfig,
) -> Result<(Gmm, FitReport)> {
    let (d, k) = (data.dim(), init.len() / data.dim());
    let mut em = Em::default();
    em.reset(d, k, data.len());
    em.hard_init(data.values(), w, init, None, total, config.covariance_floor)?;
    run_to_mixture(&mut em, data, w, total, config)
}

/// Runs EM from the engine's current parameters and returns the mixture and its report.
fn run_to_mixture(
    em: &mut Em,
    data: Samples<'_>,
    w: &[f64],
    total: f64,
    config: &EmConfig,
) -> Result<(Gmm, FitReport)> {
    let (iterations, converged) = em.run(
        data.values(),
        w,
        None,
        total,
        config.max_iterations,
        config.tolerance,
        config.covariance_floor,
    )?;
    let gmm = Gmm::from_em(em)?;
    let report = FitReport {
        iterations,
        log_likelihood: std::mem::take(&mut em.trace),
        converged,
        components: gmm.len(),
    };
    Ok((gmm, report))
}

/// The free parameters of a mixture of `k >= 1` full-covariance Gaussians in `d` dimensions:
/// `k - 1` weights, `k d` means and `k d (d + 1) / 2` covariances (the `p` of the BIC);
/// `usize::MAX` where that overflows.
///
/// ```
/// assert_eq!(haptic_policy::gmm::free_parameters(2, 3), 1 + 6 + 12);
/// ```
pub fn free_parameters(k: usize, d: usize) -> usize {
    let count = || -> Option<usize> {
        let per_component = d.checked_add(d.checked_mul(d.checked_add(1)?)? / 2)?;
        k.checked_mul(per_component)?
            .checked_add(k.saturating_sub(1))
    };
    count().unwrap_or(usize::MAX)
}

/// The most components of dimension `d` with fewer free parameters than `size` (0 if even one
/// has too many).
fn most_supported(size: f64, d: usize) -> usize {
    // free(k) = k (c + 1) - 1 with c the parameters of one component: an estimate, then exact.
    let c = free_parameters(1, d) as f64;
    let mut k = ((size + 1.0) / (c + 1.0)).floor().max(0.0) as usize;
    while k > 0 && free_parameters(k, d) as f64 >= size {
        k -= 1;
    }
    while k < usize::MAX && (free_parameters(k + 1, d) as f64) < size {
        k += 1;
    }
    k
}

/// Why [`select_by_bic`] left a candidate out, unfitted.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum SkipReason {
    /// The candidate has at least as many free parameters ([`free_parameters`]) as the data
    /// has samples: the BIC's `n`, the number of samples, or the total sample weight of
    /// weighted data.
    TooManyParameters {
        /// The candidate's free parameters.
        parameters: usize,
        /// The BIC's `n`.
        sample_size: f64,
        /// Whether `sample_size` is a total sample weight (weights were passed).
        weighted: bool,
    },
    /// Fewer samples of positive weight than components (possible only with weights).
    TooFewSamples {
        /// The samples of positive weight.
        positive: usize,
    },
}

impl std::fmt::Display for SkipReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            SkipReason::TooManyParameters {
                parameters,
                sample_size,
                weighted: false,
            } => write!(
                f,
                "{parameters} free parameters, not fewer than the {sample_size} samples"
            ),
            SkipReason::TooManyParameters {
                parameters,
                sample_size,
                weighted: true,
            } => write!(
                f,
                "{parameters} free parameters, not fewer than the total sample weight {sample_size}"
            ),
            SkipReason::TooFewSamples { positive } => {
                write!(f, "only {positive} samples of positive weight")
            }
        }
    }
}

/// A candidate [`select_by_bic`] did not fit, and why.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SkippedCandidate {
    /// The candidate number of components.
    pub components: usize,
    /// Why it was not fitted.
    pub reason: SkipReason,
}

impl std::fmt::Display for SkippedCandidate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "K = {}: {}", self.components, self.reason)
    }
}

/// Where the choice of [`select_by_bic`] lies among the candidates it fitted, when that
/// suggests looking further.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CandidateEdge {
    /// The largest candidate fitted won: the BIC was still falling (or flat) there, and a
    /// larger candidate, if the data supports it, may score better.
    Largest,
    /// The smallest candidate fitted won, and it is more than one component: a smaller
    /// candidate may score better.
    Smallest,
    /// Only one number of components was fitted: the BIC compared nothing.
    Only,
}

/// What [`select_by_bic`] did, besides the mixture it chose.
#[derive(Clone, Debug, PartialEq)]
pub struct BicReport {
    /// The candidate number of components of the chosen fit. The mixture may have fewer:
    /// components that die during EM are removed ([`Gmm::parameters`] counts what is left).
    pub chosen: usize,
    /// `(K, BIC)` of every candidate fitted, in the order of the candidates.
    pub scores: Vec<(usize, f64)>,
    /// The candidates not fitted, in the order of the candidates, with the reason.
    pub skipped: Vec<SkippedCandidate>,
    /// `Some` when the choice is at the edge of the candidates fitted (the largest, or the
    /// smallest one if it is above one component), or only one was fitted.
    pub at_edge: Option<CandidateEdge>,
}

/// The result of [`select_by_bic`]: the mixture of least BIC and the report of the selection.
#[derive(Clone, Debug, PartialEq)]
pub struct BicSelection {
    /// The mixture of least BIC.
    pub gmm: Gmm,
    /// The chosen number of components, the score of every candidate fitted, the candidates
    /// skipped, and whether the choice is at an edge.
    pub report: BicReport,
}

/// Fits one mixture per candidate number of components and keeps the one of least BIC,
/// `BIC = -2 ln L + p ln n`, with `p` the free parameters of the fitted mixture
/// ([`Gmm::parameters`], dead components not counted) and `n` the total sample weight (the
/// number of samples when unweighted, so that integer weights score as the repeated data).
///
/// Candidates are fitted in their order, from one stream `rng` (each fit continues it; no
/// candidate is re-seeded), and the first of least BIC wins. A candidate of `K` components
/// that the data cannot support is skipped, not fitted, and reported in
/// [`BicReport::skipped`]:
/// - when its free parameters ([`free_parameters`]`(K, d)`) are not fewer than `n`
///   ([`SkipReason::TooManyParameters`]). So a fitted candidate has on average more than
///   `(d + 1)(d + 2) / 2 - 1 >= d + 1` samples per component, enough for a full covariance;
/// - when fewer than `K` samples have a positive weight ([`SkipReason::TooFewSamples`]).
///
/// Weights are frequencies here: normalised weights (a total of 1, whose `ln n` is 0 and
/// would take the penalty away) leave every candidate skipped; scale them by the number of
/// samples. Check [`BicReport::at_edge`]: a choice at the largest candidate fitted means the
/// BIC was still falling there.
///
/// Errors: `InvalidParameter` on no candidate, a candidate of zero components or a bad
/// `config` (its `components` is ignored); `InvalidData` on bad weights, or when every
/// candidate is skipped (the message lists them and the most components the data supports);
/// the errors of [`Gmm::fit`] for a candidate fitted.
pub fn select_by_bic(
    data: Samples<'_>,
    weights: Option<&[f64]>,
    candidates: &[usize],
    config: &EmConfig,
    rng: &mut dyn Rng,
) -> Result<BicSelection> {
    if candidates.is_empty() {
        return Err(param(
            "candidates",
            "no candidate number of components".into(),
        ));
    }
    if candidates.contains(&0) {
        return Err(param(
            "candidates",
            format!("{candidates:?}: a mixture has at least one component"),
        ));
    }
    EmConfig {
        components: 1,
        ..*config
    }
    .validate()?;
    let (w, total) = checked_weights(data.len(), weights, "model selection")?;
    let d = data.dim();
    let weighted = weights.is_some();
    let positive = w.iter().filter(|&&v| v > 0.0).count();
    let mut best: Option<(f64, usize, Gmm)> = None;
    let mut scores = Vec::with_capacity(candidates.len());
    let mut skipped = Vec::new();
    for &k in candidates {
        let parameters = free_parameters(k, d);
        let reason = if total <= parameters as f64 {
            Some(SkipReason::TooManyParameters {
                parameters,
                sample_size: total,
                weighted,
            })
        } else if positive < k {
            Some(SkipReason::TooFewSamples { positive })
        } else {
            None
        };
        if let Some(reason) = reason {
            skipped.push(SkippedCandidate {
                components: k,
                reason,
            });
            continue;
        }
        let cfg = EmConfig {
            components: k,
            ..*config
        };
        let (g, report) = Gmm::fit(data, weights, &cfg, rng)?;
        let ll = report
            .log_likelihood
            .last()
            .copied()
            .unwrap_or(f64::NEG_INFINITY);
        let bic = -2.0 * ll + g.parameters() as f64 * total.ln();
        scores.push((k, bic));
        if best.as_ref().is_none_or(|(b, _, _)| bic < *b) {
            best = Some((bic, k, g));
        }
    }
    let Some((_, chosen, gmm)) = best else {
        return Err(all_skipped(&skipped, total, positive, d, weighted));
    };
    let smallest = scores.iter().map(|s| s.0).min().unwrap_or(chosen);
    let largest = scores.iter().map(|s| s.0).max().unwrap_or(chosen);
    let at_edge = if smallest == largest {
        Some(CandidateEdge::Only)
    } else if chosen == largest {
        Some(CandidateEdge::Largest)
    } else if chosen == smallest && chosen > 1 {
        Some(CandidateEdge::Smallest)
    } else {
        None
    };
    Ok(BicSelection {
        gmm,
        report: BicReport {
            chosen,
            scores,
            skipped,
            at_edge,
        },
    })
}

/// The error of a selection whose every candidate was skipped.
fn all_skipped(
    skipped: &[SkippedCandidate],
    total: f64,
    positive: usize,
    d: usize,
    weighted: bool,
) -> Error {
    let list = skipped
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("; ");
    let most = most_supported(total, d).min(positive);
    let supported = if most == 0 {
        format!(
            "not even one component of dimension {d} ({} free parameters)",
            free_parameters(1, d)
        )
    } else {
        format!("at most {most} components of dimension {d}")
    };
    let reason = if weighted {
        format!(
            "no candidate can be fitted ({list}); a total sample weight of {total} supports \
             {supported}. The weights are frequencies here (the BIC's n is their total): \
             scale normalised weights by the number of samples"
        )
    } else {
        format!(
            "no candidate can be fitted ({list}); {total} samples support {supported} \
             (a candidate needs fewer free parameters than samples)"
        )
    };
    Error::InvalidData {
        what: "model selection",
        reason,
    }
}

// ---------------------------------------------------------------------------------------------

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

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
pub(crate) mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// A standard normal by Box-Muller.
    pub(crate) fn normal(rng: &mut dyn Rng) -> f64 {
        let u: f64 = 1.0 - rng.random::<f64>();
        let v: f64 = rng.random::<f64>();
        (-2.0 * u.ln()).sqrt() * (2.0 * PI * v).cos()
    }

    /// `n` draws from a mixture, row-major.
    pub(crate) fn sample(g: &Gmm, n: usize, rng: &mut dyn Rng) -> Vec<f64> {
        let d = g.dim();
        let chols: Vec<DMatrix<f64>> = g
            .covariances()
            .iter()
            .map(|s| s.clone().cholesky().unwrap().l())
            .collect();
        let mut out = Vec::with_capacity(n * d);
        for _ in 0..n {
            let u: f64 = rng.random();
            let mut acc = 0.0;
            let mut k = g.len() - 1;
            for (c, w) in g.weights().iter().enumerate() {
                acc += w;
                if u < acc {
                    k = c;
                    break;
                }
            }
            let z = DVector::from_fn(d, |_, _| normal(rng));
            let x = &g.means()[k] + &chols[k] * z;
            out.extend(x.iter());
        }
        out
    }

    use std::f64::consts::PI;

    fn two_blobs() -> Gmm {
        Gmm::new(
            vec![0.3, 0.7],
            vec![
                DVector::from_vec(vec![0.0, 0.0]),
                DVector::from_vec(vec![4.0, 1.0]),
            ],
            vec![
                DMatrix::from_row_slice(2, 2, &[1.0, 0.3, 0.3, 0.5]),
                DMatrix::from_row_slice(2, 2, &[0.4, -0.1, -0.1, 0.8]),
            ],
        )
        .unwrap()
    }

    fn config(k: usize) -> EmConfig {
        EmConfig::new(k, 300, 1e-10, 1e-9).unwrap()
    }

    #[test]
    fn log_pdf_matches_the_closed_form() {
        let g = two_blobs();
        let x = [1.0, -0.5];
        let mut total = 0.0;
        for k in 0..2 {
            let s = &g.covariances()[k];
            let diff = DVector::from_column_slice(&x) - &g.means()[k];
            let q = (diff.transpose() * s.clone().try_inverse().unwrap() * &diff)[(0, 0)];
            let p = (-0.5 * q).exp() / (2.0 * PI * s.determinant().sqrt());
            assert!((g.component_log_pdf(k, &x).unwrap() - p.ln()).abs() < 1e-12);
            total += g.weights()[k] * p;
        }
        assert!((g.log_pdf(&x).unwrap() - total.ln()).abs() < 1e-12);
        let mut r = [0.0; 2];
        g.responsibilities(&x, &mut r).unwrap();
        assert!((r[0] + r[1] - 1.0).abs() < 1e-12 && r[0] > 0.5);
    }

    #[test]
    fn em_never_decreases_the_weighted_log_likelihood() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let data = sample(&two_blobs(), 600, &mut rng);
        let w: Vec<f64> = (0..600).map(|i| 0.5 + (i % 7) as f64).collect();
        let cfg = EmConfig::new(4, 100, 0.0, 0.0).unwrap();
        let (g, report) =
            Gmm::fit(Samples::new(&data, 2).unwrap(), Some(&w), &cfg, &mut rng).unwrap();
        assert!(report.log_likelihood.len() > 10);
        for pair in report.log_likelihood.windows(2) {
            assert!(pair[1] >= pair[0] - 1e-9 * pair[0].abs(), "{pair:?}");
        }
        let ll = g
            .log_likelihood(Samples::new(&data, 2).unwrap(), Some(&w))
            .unwrap();
        assert!((ll - report.log_likelihood.last().unwrap()).abs() < 1e-8 * ll.abs());
    }

    #[test]
    fn integer_weights_equal_repeated_data() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let data = sample(&two_blobs(), 200, &mut rng);
        let w: Vec<f64> = (0..200).map(|i| (i % 3) as f64).collect();
        let mut repeated = Vec::new();
        for (i, &wi) in w.iter().enumerate() {
            for _ in 0..wi as usize {
                repeated.extend_from_slice(&data[2 * i..2 * i + 2]);
            }
        }
        let init = [0.0, 0.0, 4.0, 1.0, 2.0, 2.0];
        let cfg = config(3);
        let (a, ra) =
            Gmm::fit_from_means(Samples::new(&data, 2).unwrap(), Some(&w), &init, &cfg).unwrap();
        let (b, rb) =
            Gmm::fit_from_means(Samples::new(&repeated, 2).unwrap(), None, &init, &cfg).unwrap();
        assert_eq!(ra.iterations, rb.iterations);
        for k in 0..3 {
            assert!((a.weights()[k] - b.weights()[k]).abs() < 1e-9);
            assert!((&a.means()[k] - &b.means()[k]).norm() < 1e-9);
            assert!((&a.covariances()[k] - &b.covariances()[k]).norm() < 1e-9);
        }
        // And model selection scores the weighted data as the repeated data (one component, so
        // that the seeding cannot differ): the BIC counts the total weight as the samples.
        let cfg1 = config(1);
        let score = |d: &[f64], w: Option<&[f64]>| {
            let mut r = ChaCha8Rng::seed_from_u64(5);
            select_by_bic(Samples::new(d, 2).unwrap(), w, &[1], &cfg1, &mut r)
                .unwrap()
                .report
                .scores[0]
                .1
        };
        let (sa, sb) = (score(&data, Some(&w)), score(&repeated, None));
        assert!((sa - sb).abs() < 1e-6 * sb.abs(), "{sa} vs {sb}");
        // Normalised weights are not frequencies: an error, not a penalty-free score.
        let total: f64 = w.iter().sum();
        let normalised: Vec<f64> = w.iter().map(|v| v / total).collect();
        let mut r = ChaCha8Rng::seed_from_u64(5);
        let data = Samples::new(&data, 2).unwrap();
        assert!(select_by_bic(data, Some(&normalised), &[1], &cfg1, &mut r).is_err());
    }

    #[test]
    fn one_component_is_the_weighted_mean_and_covariance_plus_floor() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let data = sample(&two_blobs(), 300, &mut rng);
        let w: Vec<f64> = (0..300).map(|i| ((i * 7919) % 13) as f64 * 0.1).collect();
        let floor = 0.01;
        let cfg = EmConfig::new(1, 10, 1e-12, floor).unwrap();
        let (g, _) = Gmm::fit(Samples::new(&data, 2).unwrap(), Some(&w), &cfg, &mut rng).unwrap();
        let total: f64 = w.iter().sum();
        let mut mean = [0.0; 2];
        for i in 0..300 {
            mean[0] += w[i] * data[2 * i] / total;
            mean[1] += w[i] * data[2 * i + 1] / total;
        }
        let mut cov = [[0.0; 2]; 2];
        for i in 0..300 {
            for a in 0..2 {
                for b in 0..2 {
                    cov[a][b] +=
                        w[i] * (data[2 * i + a] - mean[a]) * (data[2 * i + b] - mean[b]) / total;
                }
            }
        }
        assert_eq!(g.len(), 1);
        assert!((g.means()[0][0] - mean[0]).abs() < 1e-12);
        assert!((g.means()[0][1] - mean[1]).abs() < 1e-12);
        for a in 0..2 {
            for b in 0..2 {
                let expect = cov[a][b] + if a == b { floor } else { 0.0 };
                assert!((g.covariances()[0][(a, b)] - expect).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn conditioning_two_components_matches_hand_derived_values() {
        // 2D mixture, condition on x1 = 1.
        let g = two_blobs();
        let c = g.condition(&[1], &[1.0]).unwrap();
        // Component 0: mu = 0 + 0.3/0.5 * (1 - 0) = 0.6, var = 1 - 0.09/0.5 = 0.82,
        //   evidence N(1; 0, 0.5). Component 1: mu = 4 + (-0.1/0.8) * (1 - 1) = 4,
        //   var = 0.4 - 0.01/0.8 = 0.3875, evidence N(1; 1, 0.8).
        let n =
            |x: f64, m: f64, v: f64| (-(x - m) * (x - m) / (2.0 * v)).exp() / (2.0 * PI * v).sqrt();
        let (e0, e1) = (0.3 * n(1.0, 0.0, 0.5), 0.7 * n(1.0, 1.0, 0.8));
        assert!((c.weights()[0] - e0 / (e0 + e1)).abs() < 1e-12);
        assert!((c.means()[0][0] - 0.6).abs() < 1e-12);
        assert!((c.means()[1][0] - 4.0).abs() < 1e-12);
        assert!((c.covariances()[0][(0, 0)] - 0.82).abs() < 1e-12);
        assert!((c.covariances()[1][(0, 0)] - 0.3875).abs() < 1e-12);
        let r = g.regress(&[1], &[1.0]).unwrap();
        let expect = (e0 * 0.6 + e1 * 4.0) / (e0 + e1);
        assert!((r[0] - expect).abs() < 1e-12);
        // Far from everything: still finite, the nearest component wins.
        let far = g.condition(&[1], &[1e4]).unwrap();
        assert!(far.weights().iter().all(|w| w.is_finite()));
        assert!((far.weights().iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(g.condition(&[1], &[f64::NAN]).is_err());
        assert!(g.condition(&[2], &[0.0]).is_err());
        assert!(g.condition(&[1], &[0.0, 1.0]).is_err());
    }

    #[test]
    fn gmr_recovers_a_linear_gaussian_regression_line() {
        // y = 2 x - 1 + noise(0.1), x ~ N(0.5, 1).
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut data = Vec::new();
        for _ in 0..4000 {
            let x = 0.5 + normal(&mut rng);
            data.push(x);
            data.push(2.0 * x - 1.0 + 0.1 * normal(&mut rng));
        }
        let (g, _) = Gmm::fit(Samples::new(&data, 2).unwrap(), None, &config(1), &mut rng).unwrap();
        let mut c = Conditioner::new(&g, &[0]).unwrap();
        for x in [-1.0, 0.0, 2.0] {
            let y = c.condition(&[x]).unwrap().expectation()[0];
            assert!((y - (2.0 * x - 1.0)).abs() < 0.03, "{x}: {y}");
        }
        let var = c.condition(&[0.0]).unwrap().covariance(0)[(0, 0)];
        assert!((var - 0.01).abs() < 0.002, "{var}");
    }

    #[test]
    fn bic_picks_the_true_number_of_well_separated_clusters() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let data = three_clusters(&mut rng, 900);
        let BicSelection { gmm: g, report } = select_by_bic(
            Samples::new(&data, 2).unwrap(),
            None,
            &[1, 2, 3, 4, 5],
            &config(1),
            &mut rng,
        )
        .unwrap();
        assert_eq!(g.len(), 3, "{report:?}");
        assert_eq!(report.chosen, 3);
        assert_eq!(report.scores.len(), 5);
        assert!(report.skipped.is_empty());
        assert_eq!(report.at_edge, None);
    }

    #[test]
    fn serde_round_trip_and_bad_files() {
        let g = two_blobs();
        let back = Gmm::from_json(&g.to_json().unwrap()).unwrap();
        assert_eq!(back, g);
        let path = std::env::temp_dir().join(format!("gmm-test-{}.json", std::process::id()));
        g.save(&path).unwrap();
        assert_eq!(Gmm::load(&path).unwrap(), g);
        std::fs::remove_file(&path).ok();
        let bad = [
            r#"{"weights":[0.5,0.6],"means":[[0],[1]],"covariances":[[[1]],[[1]]]}"#,
            r#"{"weights":[1.5,-0.5],"means":[[0],[1]],"covariances":[[[1]],[[1]]]}"#,
            r#"{"weights":[1.0],"means":[[0,0]],"covariances":[[[1,0.5],[0.4,1]]]}"#,
            r#"{"weights":[1.0],"means":[[0,0]],"covariances":[[[1,2],[2,1]]]}"#,
            r#"{"weights":[1.0],"means":[[0,0]],"covariances":[[[1,0]]]}"#,
            r#"{"weights":[],"means":[],"covariances":[]}"#,
            r#"{"weights":[1.0]}"#,
        ];
        for b in bad {
            assert!(Gmm::from_json(b).is_err(), "{b}");
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let data = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        assert!(Samples::new(&data, 4).is_err()); // ragged
        assert!(Samples::new(&[0.0, f64::NAN], 2).is_err());
        assert!(Samples::new(&data, 0).is_err());
        let s = Samples::new(&data, 2).unwrap();
        assert!(Gmm::fit(s, Some(&[0.0; 3]), &config(1), &mut rng).is_err());
        assert!(Gmm::fit(s, Some(&[1.0, f64::NAN, 1.0]), &config(1), &mut rng).is_err());
        assert!(Gmm::fit(s, Some(&[1.0, -1.0, 1.0]), &config(1), &mut rng).is_err());
        assert!(Gmm::fit(s, Some(&[1.0, 1.0]), &config(1), &mut rng).is_err());
        assert!(Gmm::fit(s, None, &config(4), &mut rng).is_err());
        assert!(Gmm::fit(s, Some(&[1.0, 0.0, 0.0]), &config(2), &mut rng).is_err());
        assert!(EmConfig::new(0, 10, 0.0, 0.0).is_err());
        assert!(EmConfig::new(1, 10, f64::NAN, 0.0).is_err());
        assert!(EmConfig::new(1, 10, 0.0, -1.0).is_err());
        let g = two_blobs();
        assert!(g.log_pdf(&[0.0]).is_err());
        assert!(g.log_pdf(&[0.0, f64::INFINITY]).is_err());
        assert!(
            g.log_likelihood(Samples::new(&data, 3).unwrap(), None)
                .is_err()
        );
        assert!(Gmm::fit_from_means(s, None, &[0.0, 0.0, 1.0], &config(1)).is_err());
        // Two identical points with a zero floor cannot be fitted.
        let same = [1.0, 1.0, 1.0, 1.0];
        let zero_floor = EmConfig::new(1, 10, 0.0, 0.0).unwrap();
        assert!(matches!(
            Gmm::fit(Samples::new(&same, 2).unwrap(), None, &zero_floor, &mut rng),
            Err(Error::Singular { .. })
        ));
    }

    #[test]
    fn dimensions_beyond_the_unrolled_ones_fit_the_same_way() {
        // d = 9 runs the loops with the dimension known at run time only.
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let d = 9;
        let data: Vec<f64> = (0..400 * d)
            .map(|i| normal(&mut rng) * (1.0 + (i % d) as f64))
            .collect();
        let cfg = EmConfig::new(1, 5, 0.0, 0.0).unwrap();
        let (g, _) = Gmm::fit(Samples::new(&data, d).unwrap(), None, &cfg, &mut rng).unwrap();
        let n = 400.0;
        for a in 0..d {
            let ma: f64 = (0..400).map(|i| data[i * d + a]).sum::<f64>() / n;
            assert!((g.means()[0][a] - ma).abs() < 1e-12);
            for b in 0..d {
                let mb: f64 = (0..400).map(|i| data[i * d + b]).sum::<f64>() / n;
                let c: f64 = (0..400)
                    .map(|i| (data[i * d + a] - ma) * (data[i * d + b] - mb))
                    .sum::<f64>()
                    / n;
                assert!((g.covariances()[0][(a, b)] - c).abs() < 1e-9 * (1.0 + c.abs()));
            }
        }
        let x = &data[..d];
        let s = &g.covariances()[0];
        let diff = DVector::from_column_slice(x) - &g.means()[0];
        let q = (diff.transpose() * s.clone().try_inverse().unwrap() * &diff)[(0, 0)];
        let expect = -0.5 * (q + d as f64 * (2.0 * PI).ln() + s.determinant().ln());
        assert!((g.log_pdf(x).unwrap() - expect).abs() < 1e-9);
    }

    /// A 3D mixture with correlated components and a zero-weight one far away (never drawn).
    fn three_d() -> Gmm {
        Gmm::new(
            vec![0.2, 0.5, 0.0, 0.3],
            vec![
                DVector::from_vec(vec![0.0, 1.0, -1.0]),
                DVector::from_vec(vec![3.0, -1.0, 0.5]),
                DVector::from_vec(vec![1e3, 1e3, 1e3]),
                DVector::from_vec(vec![-2.0, 2.0, 2.0]),
            ],
            vec![
                DMatrix::from_row_slice(3, 3, &[1.0, 0.4, 0.1, 0.4, 0.8, -0.2, 0.1, -0.2, 0.5]),
                DMatrix::from_row_slice(3, 3, &[0.3, -0.1, 0.0, -0.1, 0.6, 0.2, 0.0, 0.2, 0.9]),
                DMatrix::identity(3, 3),
                DMatrix::from_row_slice(3, 3, &[2.0, 0.5, 0.5, 0.5, 1.0, 0.3, 0.5, 0.3, 0.7]),
            ],
        )
        .unwrap()
    }

    #[test]
    fn samples_have_the_mixture_mean_and_covariance() {
        let g = three_d();
        let d = 3;
        // Closed form: m = sum_k w_k mu_k, C = sum_k w_k (S_k + (mu_k - m)(mu_k - m)^T).
        let mut m = DVector::zeros(d);
        for (w, mu) in g.weights().iter().zip(g.means()) {
            m += mu * *w;
        }
        let mut c = DMatrix::zeros(d, d);
        for k in 0..g.len() {
            let diff = &g.means()[k] - &m;
            c += (&g.covariances()[k] + &diff * diff.transpose()) * g.weights()[k];
        }
        let n = 40_000;
        let x = g.sample_n(n, &mut ChaCha8Rng::seed_from_u64(11)).unwrap();
        assert_eq!(x.len(), n * d);
        let nf = n as f64;
        let mean: Vec<f64> = (0..d)
            .map(|a| (0..n).map(|i| x[i * d + a]).sum::<f64>() / nf)
            .collect();
        for a in 0..d {
            let se = (c[(a, a)] / nf).sqrt();
            assert!(
                (mean[a] - m[a]).abs() < 4.0 * se,
                "mean {a}: {} vs {}",
                mean[a],
                m[a]
            );
        }
        for a in 0..d {
            for b in 0..d {
                let prod: Vec<f64> = (0..n)
                    .map(|i| (x[i * d + a] - mean[a]) * (x[i * d + b] - mean[b]))
                    .collect();
                let cab = prod.iter().sum::<f64>() / nf;
                // The standard error of the sample covariance, from the draws' fourth moments.
                let var = prod.iter().map(|p| (p - cab) * (p - cab)).sum::<f64>() / nf;
                let se = (var / nf).sqrt();
                assert!(
                    (cab - c[(a, b)]).abs() < 4.0 * se,
                    "cov ({a}, {b}): {cab} vs {} (se {se})",
                    c[(a, b)]
                );
            }
        }
        // The zero-weight component at 1e3 was never drawn.
        assert!(x.iter().all(|v| v.abs() < 100.0));
    }

    #[test]
    fn sample_n_reads_the_stream_of_repeated_samples() {
        use rand::distr::Distribution;
        for g in [three_d(), two_blobs()] {
            let many = g.sample_n(50, &mut ChaCha8Rng::seed_from_u64(12)).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(12);
            let one_by_one: Vec<f64> = (0..50)
                .flat_map(|_| g.sample(&mut rng).as_slice().to_vec())
                .collect();
            assert_eq!(many, one_by_one);
            let mut rng = ChaCha8Rng::seed_from_u64(12);
            let by_trait: Vec<f64> = (0..50)
                .flat_map(|_| Distribution::sample(&g, &mut rng).as_slice().to_vec())
                .collect();
            assert_eq!(many, by_trait);
            // Through `dyn Rng` as well.
            let dynamic: &mut dyn Rng = &mut ChaCha8Rng::seed_from_u64(12);
            assert_eq!(g.sample(dynamic).as_slice(), &many[..g.dim()]);
        }
        let g = two_blobs();
        assert!(
            g.sample_n(0, &mut ChaCha8Rng::seed_from_u64(0))
                .unwrap()
                .is_empty()
        );
        assert!(
            g.sample_n(usize::MAX, &mut ChaCha8Rng::seed_from_u64(0))
                .is_err()
        );
    }

    /// `Sigma[rows, cols]`.
    fn block(s: &DMatrix<f64>, rows: &[usize], cols: &[usize]) -> DMatrix<f64> {
        DMatrix::from_fn(rows.len(), cols.len(), |a, b| s[(rows[a], cols[b])])
    }

    #[test]
    fn regression_covariance_of_one_gaussian_is_the_schur_complement() {
        let s = DMatrix::from_row_slice(3, 3, &[2.0, 0.6, -0.4, 0.6, 1.0, 0.3, -0.4, 0.3, 1.5]);
        let mu = DVector::from_vec(vec![1.0, -2.0, 0.5]);
        let g = Gmm::new(vec![1.0], vec![mu.clone()], vec![s.clone()]).unwrap();
        for (given, output, values) in [
            (vec![1], vec![0, 2], vec![0.7]),
            (vec![0, 2], vec![1], vec![-1.0, 3.0]),
        ] {
            let sgg_inv = block(&s, &given, &given).try_inverse().unwrap();
            let sog = block(&s, &output, &given);
            let xg = DVector::from_vec(values.clone())
                - DVector::from_fn(given.len(), |a, _| mu[given[a]]);
            let mean = DVector::from_fn(output.len(), |a, _| mu[output[a]]) + &sog * &sgg_inv * xg;
            let cov = block(&s, &output, &output) - &sog * &sgg_inv * sog.transpose();
            let (m, c) = g.regress_with_covariance(&given, &values).unwrap();
            assert!((&m - &mean).amax() < 1e-12, "{m} vs {mean}");
            assert!((&c - &cov).amax() < 1e-12, "{c} vs {cov}");
            assert_eq!(c, c.transpose());
            assert_eq!(m, g.regress(&given, &values).unwrap());
        }
        assert!(g.regress_with_covariance(&[3], &[0.0]).is_err());
        assert!(g.regress_with_covariance(&[0], &[f64::NAN]).is_err());
    }

    #[test]
    fn regression_covariance_of_two_components_by_hand() {
        // As `conditioning_two_components_matches_hand_derived_values`, on x1 = 1: component
        // means 0.6 and 4, variances 0.82 and 0.3875, weights from N(1; 0, 0.5), N(1; 1, 0.8).
        let g = two_blobs();
        let n =
            |x: f64, m: f64, v: f64| (-(x - m) * (x - m) / (2.0 * v)).exp() / (2.0 * PI * v).sqrt();
        let (e0, e1) = (0.3 * n(1.0, 0.0, 0.5), 0.7 * n(1.0, 1.0, 0.8));
        let (w0, w1) = (e0 / (e0 + e1), e1 / (e0 + e1));
        let m = w0 * 0.6 + w1 * 4.0;
        let var = w0 * (0.82 + (0.6 - m) * (0.6 - m)) + w1 * (0.3875 + (4.0 - m) * (4.0 - m));
        let (mean, cov) = g.regress_with_covariance(&[1], &[1.0]).unwrap();
        assert!((mean[0] - m).abs() < 1e-12);
        assert!(
            (cov[(0, 0)] - var).abs() < 1e-12,
            "{} vs {var}",
            cov[(0, 0)]
        );
        // Larger than either component's own variance: the means are 3.4 apart.
        assert!(var > 0.82);

        // Two 3D components, conditioned on dimension 1: a 2 x 2 conditional covariance,
        // assembled here from each component's Schur complement and its evidence.
        let h = Gmm::new(
            vec![0.4, 0.6],
            vec![
                DVector::from_vec(vec![0.0, 0.0, 1.0]),
                DVector::from_vec(vec![2.0, 1.0, -1.0]),
            ],
            vec![
                DMatrix::from_row_slice(3, 3, &[1.0, 0.5, 0.2, 0.5, 1.0, -0.3, 0.2, -0.3, 0.8]),
                DMatrix::from_row_slice(3, 3, &[0.5, -0.2, 0.1, -0.2, 0.7, 0.25, 0.1, 0.25, 1.2]),
            ],
        )
        .unwrap();
        let (given, output, x) = ([1usize], [0usize, 2], 0.4);
        let mut weights = Vec::new();
        let mut means = Vec::new();
        let mut covs = Vec::new();
        for k in 0..2 {
            let (s, mu) = (&h.covariances()[k], &h.means()[k]);
            let sgg = s[(1, 1)];
            let sog = block(s, &output, &given);
            weights.push(h.weights()[k] * n(x, mu[1], sgg));
            means.push(DVector::from_vec(vec![mu[0], mu[2]]) + &sog * ((x - mu[1]) / sgg));
            covs.push(block(s, &output, &output) - &sog * sog.transpose() / sgg);
        }
        let total: f64 = weights.iter().sum();
        let m = (&means[0] * weights[0] + &means[1] * weights[1]) / total;
        let mut expect = DMatrix::zeros(2, 2);
        for k in 0..2 {
            let diff = &means[k] - &m;
            expect += (&covs[k] + &diff * diff.transpose()) * (weights[k] / total);
        }
        let (mean, cov) = h.regress_with_covariance(&given, &[x]).unwrap();
        assert!((&mean - &m).amax() < 1e-12, "{mean} vs {m}");
        assert!((&cov - &expect).amax() < 1e-12, "{cov} vs {expect}");
        assert!(cov[(0, 1)].abs() > 1e-3); // the off-diagonal is exercised
        let mut c = Conditioner::new(&h, &given).unwrap();
        assert_eq!(c.condition(&[x]).unwrap().mixture_covariance(), cov);
    }

    /// `n` samples of well-separated clusters around (0, 0), (10, 0) and (0, 10), weighted
    /// 0.3, 0.3 and 0.4.
    fn three_clusters(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
        let truth = Gmm::new(
            vec![0.3, 0.3, 0.4],
            vec![
                DVector::from_vec(vec![0.0, 0.0]),
                DVector::from_vec(vec![10.0, 0.0]),
                DVector::from_vec(vec![0.0, 10.0]),
            ],
            vec![DMatrix::identity(2, 2); 3],
        )
        .unwrap();
        sample(&truth, n, rng)
    }

    #[test]
    fn bic_is_the_sequence_of_fits_from_one_stream() {
        // The selection fits the candidates in their order from one stream and keeps the first
        // of least BIC: the same mixtures, bit for bit, as fitting them by hand.
        let data = three_clusters(&mut ChaCha8Rng::seed_from_u64(20), 300);
        let s = Samples::new(&data, 2).unwrap();
        let w: Vec<f64> = (0..300).map(|i| 1.0 + (i % 4) as f64).collect();
        for weights in [None, Some(&w[..])] {
            let candidates = [2, 1, 4, 3, 3];
            let sel = select_by_bic(
                s,
                weights,
                &candidates,
                &config(1),
                &mut ChaCha8Rng::seed_from_u64(21),
            )
            .unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(21);
            let total: f64 = weights.map_or(300.0, |w| w.iter().sum());
            let mut best: Option<(f64, Gmm)> = None;
            let mut scores = Vec::new();
            for k in candidates {
                let (g, r) = Gmm::fit(s, weights, &config(k), &mut rng).unwrap();
                let bic =
                    -2.0 * r.log_likelihood.last().unwrap() + g.parameters() as f64 * total.ln();
                scores.push((k, bic));
                if best.as_ref().is_none_or(|(b, _)| bic < *b) {
                    best = Some((bic, g));
                }
            }
            assert_eq!(sel.gmm, best.unwrap().1);
            assert_eq!(sel.report.scores, scores);
            assert_eq!(sel.report.chosen, 3);
            assert_eq!(sel.report.at_edge, None);
            assert!(sel.report.skipped.is_empty());
        }
    }

    #[test]
    fn bic_skips_and_reports_candidates_the_data_cannot_support() {
        // 20 samples in 2D: K components have 6 K - 1 free parameters, so K = 4 (23) and
        // K = 5 (29) are skipped, and the rest is fitted as if they were not asked for.
        let data = three_clusters(&mut ChaCha8Rng::seed_from_u64(22), 300);
        let s = Samples::new(&data[..40], 2).unwrap();
        let sel = select_by_bic(
            s,
            None,
            &[1, 4, 2, 5, 3],
            &config(1),
            &mut ChaCha8Rng::seed_from_u64(23),
        )
        .unwrap();
        let only = select_by_bic(
            s,
            None,
            &[1, 2, 3],
            &config(1),
            &mut ChaCha8Rng::seed_from_u64(23),
        )
        .unwrap();
        assert_eq!(sel.gmm, only.gmm);
        assert_eq!(sel.report.scores, only.report.scores);
        let skipped: Vec<_> = sel
            .report
            .skipped
            .iter()
            .map(|c| (c.components, c.reason))
            .collect();
        let too_many = |parameters| SkipReason::TooManyParameters {
            parameters,
            sample_size: 20.0,
            weighted: false,
        };
        assert_eq!(skipped, [(4, too_many(23)), (5, too_many(29))]);
        assert_eq!(
            sel.report.skipped[0].to_string(),
            "K = 4: 23 free parameters, not fewer than the 20 samples"
        );

        // Every candidate skipped: an error that speaks of samples, and says what would fit.
        let err = select_by_bic(
            s,
            None,
            &[4, 5],
            &config(1),
            &mut ChaCha8Rng::seed_from_u64(0),
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("20 samples support at most 3 components"),
            "{err}"
        );
        assert!(!err.contains("weight"), "{err}");
        let tiny = Samples::new(&data[..8], 2).unwrap(); // 4 samples: not even K = 1 (5)
        let err = select_by_bic(
            tiny,
            None,
            &[1],
            &config(1),
            &mut ChaCha8Rng::seed_from_u64(0),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("not even one component"), "{err}");
        assert!(!err.contains("weight"), "{err}");

        // Weighted: fewer samples of positive weight than components is skipped too, and
        // normalised weights leave nothing to fit, with the hint to scale them.
        let heavy = [50.0, 50.0, 50.0, 50.0];
        let sel = select_by_bic(
            tiny,
            Some(&heavy),
            &[1, 5],
            &config(1),
            &mut ChaCha8Rng::seed_from_u64(0),
        )
        .unwrap();
        assert_eq!(
            sel.report.skipped,
            [SkippedCandidate {
                components: 5,
                reason: SkipReason::TooFewSamples { positive: 4 }
            }]
        );
        assert_eq!(sel.report.at_edge, Some(CandidateEdge::Only));
        let normalised = [0.25; 4];
        let err = select_by_bic(
            tiny,
            Some(&normalised),
            &[1, 2],
            &config(1),
            &mut ChaCha8Rng::seed_from_u64(0),
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("total sample weight") && err.contains("scale"),
            "{err}"
        );

        // Bad requests are errors before anything is fitted.
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        assert!(select_by_bic(s, None, &[], &config(1), &mut rng).is_err());
        assert!(select_by_bic(s, None, &[1, 0], &config(1), &mut rng).is_err());
        let bad = EmConfig {
            tolerance: f64::NAN,
            ..config(1)
        };
        assert!(select_by_bic(s, None, &[1], &bad, &mut rng).is_err());
        // A huge candidate is skipped, not an overflow.
        let sel = select_by_bic(s, None, &[1, usize::MAX], &config(1), &mut rng).unwrap();
        assert_eq!(sel.report.skipped[0].components, usize::MAX);
    }

    #[test]
    fn bic_flags_a_choice_at_the_edge_of_the_candidates() {
        let data = three_clusters(&mut ChaCha8Rng::seed_from_u64(24), 300);
        let s = Samples::new(&data, 2).unwrap();
        let edge = |candidates: &[usize]| {
            let sel = select_by_bic(
                s,
                None,
                candidates,
                &config(1),
                &mut ChaCha8Rng::seed_from_u64(25),
            )
            .unwrap();
            assert_eq!(sel.report.chosen, 3, "{candidates:?}: {:?}", sel.report);
            sel.report.at_edge
        };
        // Still falling at the largest candidate: three clusters, at most three components.
        assert_eq!(edge(&[1, 2, 3]), Some(CandidateEdge::Largest));
        assert_eq!(edge(&[5, 4, 3]), Some(CandidateEdge::Smallest));
        assert_eq!(edge(&[3]), Some(CandidateEdge::Only));
        assert_eq!(edge(&[3, 3]), Some(CandidateEdge::Only));
        assert_eq!(edge(&[2, 3, 4]), None);
    }

    #[test]
    fn fits_are_reproducible_from_the_seed() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let data = sample(&two_blobs(), 300, &mut rng);
        let s = Samples::new(&data, 2).unwrap();
        let a = Gmm::fit(s, None, &config(3), &mut ChaCha8Rng::seed_from_u64(9)).unwrap();
        let b = Gmm::fit(s, None, &config(3), &mut ChaCha8Rng::seed_from_u64(9)).unwrap();
        assert_eq!(a, b);
    }
}
