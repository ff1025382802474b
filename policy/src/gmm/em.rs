//! The EM engine on flat buffers, shared by `Gmm::fit*` and the belief compression; the
//! weighted k-means++ seeding and Lloyd refinement; the fitting entry points of [`Gmm`].

use super::linalg::{factor, mahalanobis};
use super::{
    DEAD, EmConfig, FitReport, Gmm, LLOYD_ITERATIONS, LN_2PI, Samples, checked_weights, invalid,
};
use crate::error::Result;
use rand::{Rng, RngExt};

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
pub(super) fn nearest(x: &[f64], means: &[f64], d: usize) -> usize {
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
pub(super) fn kmeans(x: &[f64], w: &[f64], d: usize, k: usize, rng: &mut dyn Rng) -> Vec<f64> {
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

impl Gmm {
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
