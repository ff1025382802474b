//! Resampling schemes behind one [`Resampler`] trait.
//!
//! All four are unbiased: the expected number of copies of particle `i` is `N w_i`. They differ
//! in variance and cost (Douc, Cappé and Moulines, "Comparison of resampling schemes for particle
//! filtering", ISPA 2005, doi:10.1109/ISPA.2005.195385):
//!
//! | scheme | draws | variance of the copy counts | note |
//! |---|---|---|---|
//! | [`Multinomial`] | N uniforms (sorted in O(N) by exponential spacings) | highest: `N w (1 - w)` | the textbook reference |
//! | [`Stratified`] | N uniforms, one per stratum `[i/N, (i+1)/N)` | lower | |
//! | [`Systematic`] | 1 uniform, shared by all strata | lowest in practice | the default; not always dominated by stratified in theory; no search |
//! | [`Residual`] | `floor(N w_i)` copies deterministically, the rest multinomial on `N w_i - floor(N w_i)` | low | deterministic part costs nothing random |
//!
//! Every scheme takes normalised weights and writes `n` ancestor indices in increasing order.

use rand::{Rng, RngExt};

/// A resampling scheme: draws `n` ancestor indices from normalised `weights`.
///
/// ```
/// use haptic_particle::{Resampler, Systematic};
/// use rand::SeedableRng;
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
/// let mut out = Vec::new();
/// Systematic.resample(&[0.5, 0.25, 0.25], 4, &mut rng, &mut out);
/// assert_eq!(out.len(), 4);
/// assert_eq!(out.iter().filter(|&&i| i == 0).count(), 2); // systematic: exactly N w_0 = 2
/// ```
pub trait Resampler {
    /// Writes `n` indices into `out` (cleared first), in increasing order.
    fn resample<R: Rng + ?Sized>(
        &self,
        weights: &[f64],
        n: usize,
        rng: &mut R,
        out: &mut Vec<usize>,
    );
}

/// Walks the cumulative weights once for increasing positions in `[0, 1)`.
fn inverse_cdf(weights: &[f64], positions: impl Iterator<Item = f64>, out: &mut Vec<usize>) {
    let last = weights.iter().rposition(|&w| w > 0.0).unwrap_or(0);
    let mut i = 0;
    let mut cum = weights.first().copied().unwrap_or(0.0);
    for u in positions {
        while u >= cum && i < last {
            i += 1;
            cum += weights[i];
        }
        out.push(i);
    }
}

/// Independent draws from the categorical distribution.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Multinomial;

impl Resampler for Multinomial {
    fn resample<R: Rng + ?Sized>(
        &self,
        weights: &[f64],
        n: usize,
        rng: &mut R,
        out: &mut Vec<usize>,
    ) {
        out.clear();
        // n + 1 exponential spacings give n sorted uniforms: u_k = S_k / S_{n+1}.
        let mut e: Vec<f64> = (0..=n).map(|_| -(1.0 - rng.random::<f64>()).ln()).collect();
        let mut acc = 0.0;
        for v in e.iter_mut() {
            acc += *v;
            *v = acc;
        }
        let total = e[n];
        inverse_cdf(weights, e[..n].iter().map(|s| s / total), out);
    }
}

/// One uniform draw in each of the `n` strata.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stratified;

impl Resampler for Stratified {
    fn resample<R: Rng + ?Sized>(
        &self,
        weights: &[f64],
        n: usize,
        rng: &mut R,
        out: &mut Vec<usize>,
    ) {
        out.clear();
        let inv = 1.0 / n as f64;
        inverse_cdf(
            weights,
            (0..n).map(|i| (i as f64 + rng.random::<f64>()) * inv),
            out,
        );
    }
}

/// One uniform draw shared by the `n` strata: slot `k` takes the particle whose cumulative
/// weight interval holds `(k + u) / n`, for one offset `u` uniform on `(0, 1)`.
///
/// There is no search and almost no branch. With `C_i` the cumulative weights (total `W`) and
/// `v = 1 - u`, particle `i`'s slots end at `e_i = min(floor(C_i n / W + v), n)`, so it owns
/// the slots `e_{i-1} .. e_i`. One pass over the particles writes each into its first two
/// slots unconditionally (a particle with fewer slots has the rest overwritten by the
/// particles after it) and loops only for a third copy and beyond. A particle of weight zero
/// has `C_i = C_{i-1}` exactly and keeps no slot; should rounding leave the last cumulative
/// weight a hair below `W`, the last slots go to the last particle with weight.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Systematic;

impl Systematic {
    /// The offset `v = 1 - u`, uniform on the midpoints `(j + 1/2) 2^-52` of `(0, 1)`: never 0
    /// (which would give a particle of weight zero at the front a slot) and never 1.
    pub(crate) fn offset<R: Rng + ?Sized>(rng: &mut R) -> f64 {
        ((rng.next_u64() >> 12) as f64 + 0.5) * f64::EPSILON
    }

    /// Fills `out` with `item(i)` for the ancestors `i` drawn from `weights` (of total `total`)
    /// with offset `v` from [`Systematic::offset`]; with no positive weight, every slot gets
    /// `item(0)`.
    pub(crate) fn fill<T: Copy>(
        weights: &[f64],
        total: f64,
        v: f64,
        out: &mut [T],
        item: impl Fn(usize) -> T,
    ) {
        let n = out.len();
        let Some(last) = weights.iter().rposition(|&w| w > 0.0) else {
            out.fill(item(0));
            return;
        };
        let (scale, top) = (n as f64 / total, n as i64);
        let mut cum = 0.0;
        let mut s = 0;
        for (i, &w) in weights[..=last].iter().enumerate() {
            cum += w;
            // `floor`, as the argument is positive; `as` saturates, so `e <= n` always.
            let e = ((cum * scale + v) as i64).min(top) as usize;
            let x = item(i);
            if s + 1 < n {
                out[s] = x;
                out[s + 1] = x;
            } else if s < n {
                out[s] = x;
            }
            if e > s + 2 {
                out[s + 2..e].fill(x);
            }
            s = e;
        }
        out[s..].fill(item(last));
    }
}

impl Resampler for Systematic {
    fn resample<R: Rng + ?Sized>(
        &self,
        weights: &[f64],
        n: usize,
        rng: &mut R,
        out: &mut Vec<usize>,
    ) {
        out.clear();
        let v = Systematic::offset(rng);
        out.resize(n, 0);
        Systematic::fill(weights, 1.0, v, out, |i| i);
    }
}

/// `floor(N w_i)` copies of each particle, then multinomial draws on the residuals
/// `N w_i - floor(N w_i)`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Residual;

impl Resampler for Residual {
    fn resample<R: Rng + ?Sized>(
        &self,
        weights: &[f64],
        n: usize,
        rng: &mut R,
        out: &mut Vec<usize>,
    ) {
        out.clear();
        let nf = n as f64;
        let mut residual = Vec::with_capacity(weights.len());
        let mut copies = Vec::with_capacity(weights.len());
        let mut assigned = 0usize;
        for &w in weights {
            let x = nf * w;
            let k = (x.floor() as usize).min(n - assigned.min(n));
            copies.push(k);
            assigned += k;
            residual.push((x - k as f64).max(0.0));
        }
        let rest = n.saturating_sub(assigned);
        let mut extra = Vec::with_capacity(rest);
        let rs: f64 = residual.iter().sum();
        if rest > 0 && rs > 0.0 {
            residual.iter_mut().for_each(|r| *r /= rs);
            Multinomial.resample(&residual, rest, rng, &mut extra);
        } else if rest > 0 {
            // Rounding left no residual mass: give the leftovers to the heaviest particle.
            let best = haptic_core::argmax(weights);
            extra.resize(rest, best);
        }
        let mut e = extra.into_iter().peekable();
        for (i, &k) in copies.iter().enumerate() {
            out.extend(std::iter::repeat_n(i, k));
            while e.peek() == Some(&i) {
                out.push(i);
                e.next();
            }
        }
        out.extend(e);
    }
}

/// The schemes as a value, for configuration.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Scheme {
    /// [`Multinomial`].
    Multinomial,
    /// [`Stratified`].
    Stratified,
    /// [`Systematic`] (the default).
    #[default]
    Systematic,
    /// [`Residual`].
    Residual,
}

impl Resampler for Scheme {
    fn resample<R: Rng + ?Sized>(
        &self,
        weights: &[f64],
        n: usize,
        rng: &mut R,
        out: &mut Vec<usize>,
    ) {
        match self {
            Scheme::Multinomial => Multinomial.resample(weights, n, rng, out),
            Scheme::Stratified => Stratified.resample(weights, n, rng, out),
            Scheme::Systematic => Systematic.resample(weights, n, rng, out),
            Scheme::Residual => Residual.resample(weights, n, rng, out),
        }
    }
}
