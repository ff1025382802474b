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
//! Every scheme takes non-negative weights with their total (so unnormalised weights need no
//! normalisation pass) and fills the slots with the ancestors in increasing order.

use rand::{Rng, RngExt};

/// A resampling scheme: draws ancestors from weights.
///
/// ```
/// use haptic_particle::{Resampler, Systematic};
/// use rand::SeedableRng;
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
/// let mut out = Vec::new();
/// Systematic.resample(&[0.5, 0.25, 0.25], 4, &mut rng, &mut out);
/// assert_eq!(out.len(), 4);
/// assert_eq!(out.iter().filter(|&&i| i == 0).count(), 2); // systematic: exactly N w_0 = 2
///
/// // Straight into a buffer of particles, from unnormalised weights.
/// let particles = ['a', 'b', 'c'];
/// let mut next = ['-'; 4];
/// Systematic.fill(&[2.0, 1.0, 1.0], 4.0, &mut rng, &mut next, |i| particles[i]);
/// assert_eq!(next.iter().filter(|&&p| p == 'a').count(), 2);
/// ```
pub trait Resampler {
    /// Fills every slot of `out` with `item(i)` for its ancestor `i`, drawn from `weights`
    /// (non-negative, summing to `total`), in increasing order of `i`.
    fn fill<R: Rng + ?Sized, T: Copy>(
        &self,
        weights: &[f64],
        total: f64,
        rng: &mut R,
        out: &mut [T],
        item: impl Fn(usize) -> T,
    );

    /// Writes `n` ancestor indices drawn from normalised `weights` into `out` (cleared first),
    /// in increasing order.
    fn resample<R: Rng + ?Sized>(
        &self,
        weights: &[f64],
        n: usize,
        rng: &mut R,
        out: &mut Vec<usize>,
    ) {
        out.clear();
        out.resize(n, 0);
        self.fill(weights, 1.0, rng, out, |i| i);
    }
}

/// Walks the cumulative weights once for increasing positions in `[0, total)`, one per slot.
fn inverse_cdf<T: Copy>(
    weights: &[f64],
    positions: impl Iterator<Item = f64>,
    out: &mut [T],
    item: impl Fn(usize) -> T,
) {
    let last = weights.iter().rposition(|&w| w > 0.0).unwrap_or(0);
    let mut i = 0;
    let mut cum = weights.first().copied().unwrap_or(0.0);
    for (slot, u) in out.iter_mut().zip(positions) {
        while u >= cum && i < last {
            i += 1;
            cum += weights[i];
        }
        *slot = item(i);
    }
}

/// Independent draws from the categorical distribution.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Multinomial;

impl Resampler for Multinomial {
    fn fill<R: Rng + ?Sized, T: Copy>(
        &self,
        weights: &[f64],
        total: f64,
        rng: &mut R,
        out: &mut [T],
        item: impl Fn(usize) -> T,
    ) {
        let n = out.len();
        // n + 1 exponential spacings give n sorted uniforms: u_k = S_k / S_{n+1}.
        let mut e: Vec<f64> = (0..=n).map(|_| -(1.0 - rng.random::<f64>()).ln()).collect();
        let mut acc = 0.0;
        for v in e.iter_mut() {
            acc += *v;
            *v = acc;
        }
        let scale = total / e[n];
        inverse_cdf(weights, e[..n].iter().map(|s| s * scale), out, item);
    }
}

/// One uniform draw in each of the `n` strata.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stratified;

impl Resampler for Stratified {
    fn fill<R: Rng + ?Sized, T: Copy>(
        &self,
        weights: &[f64],
        total: f64,
        rng: &mut R,
        out: &mut [T],
        item: impl Fn(usize) -> T,
    ) {
        let scale = total / out.len() as f64;
        let positions = (0..out.len()).map(|i| (i as f64 + rng.random::<f64>()) * scale);
        inverse_cdf(weights, positions, out, item);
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

impl Resampler for Systematic {
    fn fill<R: Rng + ?Sized, T: Copy>(
        &self,
        weights: &[f64],
        total: f64,
        rng: &mut R,
        out: &mut [T],
        item: impl Fn(usize) -> T,
    ) {
        let v = systematic_offset(rng);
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

/// The sum of `values` in eight running sums combined in a fixed order (no chain of
/// dependent additions as long as the slice).
fn lane_sum(values: &[f64]) -> f64 {
    let mut s = [0.0; 8];
    let (chunks, tail) = values.as_chunks::<8>();
    for c in chunks {
        for k in 0..8 {
            s[k] += c[k];
        }
    }
    for (k, &v) in tail.iter().enumerate() {
        s[k] += v;
    }
    ((s[0] + s[4]) + (s[2] + s[6])) + ((s[1] + s[5]) + (s[3] + s[7]))
}

/// [`Systematic`] resampling over fixed chunks of `chunk` weights, in parallel with the
/// `rayon` feature: the cumulative weight at the start of each chunk comes from the chunks'
/// sums, added in order, and every chunk then fills its own run of `out`. The chunks do not
/// depend on the thread count, so neither does the result; with one chunk it is
/// [`Systematic::fill`] bit for bit.
pub(crate) fn systematic_chunked<T, R>(
    weights: &[f64],
    total: f64,
    rng: &mut R,
    chunk: usize,
    out: &mut [T],
    item: impl Fn(usize) -> T + Sync,
) where
    T: Copy + Send,
    R: Rng + ?Sized,
{
    systematic_chunked_at(systematic_offset(rng), weights, total, chunk, out, item);
}

/// The one draw of a systematic resampling from `rng`: the offset `v = 1 - u` of its evenly
/// spaced points, uniform on the midpoints `(j + 1/2) 2^-52` of `(0, 1)`: never 0 (which would
/// give a particle of weight zero at the front a slot) and never 1.
pub(crate) fn systematic_offset<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    ((rng.next_u64() >> 12) as f64 + 0.5) * f64::EPSILON
}

/// [`systematic_chunked`] at the offset `v` ([`systematic_offset`]): the same `v` picks the
/// same ancestors, so two calls can fill two outputs (states, and a value per ancestor).
pub(crate) fn systematic_chunked_at<T>(
    v: f64,
    weights: &[f64],
    total: f64,
    chunk: usize,
    out: &mut [T],
    item: impl Fn(usize) -> T + Sync,
) where
    T: Copy + Send,
{
    let n = out.len();
    let Some(last) = weights.iter().rposition(|&w| w > 0.0) else {
        out.fill(item(0));
        return;
    };
    let used = &weights[..=last];
    let chunk = chunk.max(1);
    let (scale, top) = (n as f64 / total, n as i64);
    let slot = |cum: f64| ((cum * scale + v) as i64).clamp(0, top) as usize;
    let chunks = used.len().div_ceil(chunk);
    let fill = |(base, ws, start, first, run): (usize, &[f64], f64, usize, &mut [T])| {
        let (mut cum, mut s, mut kept) = (start, 0, 0);
        for (k, &w) in ws.iter().enumerate() {
            cum += w;
            if w > 0.0 {
                kept = k;
            }
            let e = slot(cum).saturating_sub(first).min(run.len()).max(s);
            // As in `Systematic::fill`: the first two slots written unconditionally (a slot
            // past `e` is overwritten by the next particle or the rest of the run), so most
            // particles cost no call and no branch on their count.
            let x = item(base + k);
            if s + 1 < run.len() {
                run[s] = x;
                run[s + 1] = x;
            } else if s < run.len() {
                run[s] = x;
            }
            if e > s + 2 {
                run[s + 2..e].fill(x);
            }
            s = e;
        }
        // Rounding between the chunk's own running sum and the chunks' sums: the rest of the
        // run goes to its last particle with weight.
        run[s..].fill(item(base + kept));
    };
    // Each chunk's cumulative start and its run of output slots; the last run ends at `n`.
    // Serially each run is filled as soon as it is cut (nothing is allocated); in parallel the
    // runs are collected first.
    #[cfg(feature = "rayon")]
    let mut jobs = crate::in_parallel(chunks).then(|| Vec::with_capacity(chunks));
    let (mut rest, mut start, mut first) = (&mut out[..], 0.0, 0);
    for (c, ws) in used.chunks(chunk).enumerate() {
        let sum = lane_sum(ws);
        let end = if c + 1 == chunks {
            n
        } else {
            slot(start + sum).max(first)
        };
        let (run, tail) = std::mem::take(&mut rest).split_at_mut(end - first);
        let job = (c * chunk, ws, start, first, run);
        #[cfg(feature = "rayon")]
        if let Some(jobs) = jobs.as_mut() {
            jobs.push(job);
            (rest, start, first) = (tail, start + sum, end);
            continue;
        }
        fill(job);
        (rest, start, first) = (tail, start + sum, end);
    }
    #[cfg(feature = "rayon")]
    if let Some(jobs) = jobs {
        use rayon::prelude::*;
        jobs.into_par_iter().for_each(fill);
    }
}

/// `floor(N w_i)` copies of each particle, then multinomial draws on the residuals
/// `N w_i - floor(N w_i)`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Residual;

impl Resampler for Residual {
    fn fill<R: Rng + ?Sized, T: Copy>(
        &self,
        weights: &[f64],
        total: f64,
        rng: &mut R,
        out: &mut [T],
        item: impl Fn(usize) -> T,
    ) {
        let n = out.len();
        let nf = n as f64 / total;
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
        let mut extra = vec![0; n.saturating_sub(assigned)];
        let rs: f64 = residual.iter().sum();
        if extra.is_empty() {
            // Every slot is taken deterministically: nothing to draw.
        } else if rs > 0.0 {
            Multinomial.fill(&residual, rs, rng, &mut extra, |i| i);
        } else {
            // Rounding left no residual mass: give the leftovers to the heaviest particle.
            extra.fill(haptic_core::argmax(weights));
        }
        let mut e = extra.into_iter().peekable();
        let mut slots = out.iter_mut();
        for (i, &k) in copies.iter().enumerate() {
            let extras = std::iter::from_fn(|| e.next_if_eq(&i)).count();
            slots.by_ref().take(k + extras).for_each(|s| *s = item(i));
        }
        for (s, i) in slots.zip(e) {
            *s = item(i);
        }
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
    fn fill<R: Rng + ?Sized, T: Copy>(
        &self,
        weights: &[f64],
        total: f64,
        rng: &mut R,
        out: &mut [T],
        item: impl Fn(usize) -> T,
    ) {
        match self {
            Scheme::Multinomial => Multinomial.fill(weights, total, rng, out, item),
            Scheme::Stratified => Stratified.fill(weights, total, rng, out, item),
            Scheme::Systematic => Systematic.fill(weights, total, rng, out, item),
            Scheme::Residual => Residual.fill(weights, total, rng, out, item),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Weights over many decades with zeros, including leading and trailing runs of zeros.
    fn weights(n: usize, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|i| {
                if i < 3 || i + 5 > n || rng.random_bool(0.2) {
                    0.0
                } else {
                    (-8.0 * rng.random::<f64>()).exp()
                }
            })
            .collect()
    }

    #[test]
    fn chunked_systematic_is_systematic() {
        for (n, seed) in [(1usize, 1u64), (7, 2), (1000, 3), (4099, 4)] {
            let w = weights(n.max(9), seed);
            let total: f64 = w.iter().sum();
            // One chunk: the serial scheme, bit for bit.
            let mut a = vec![0usize; n];
            let mut b = vec![0usize; n];
            Systematic.fill(&w, total, &mut ChaCha8Rng::seed_from_u64(9), &mut a, |i| i);
            let mut r = ChaCha8Rng::seed_from_u64(9);
            systematic_chunked(&w, total, &mut r, w.len(), &mut b, |i| i);
            assert_eq!(a, b);
            // Any chunk size: only particles with weight, each copied floor or ceil of its
            // expected count (up to the rounding of the cumulative sums).
            for chunk in [1usize, 3, 64, 1000] {
                let mut out = vec![usize::MAX; n];
                let mut r = ChaCha8Rng::seed_from_u64(9);
                systematic_chunked(&w, total, &mut r, chunk, &mut out, |i| i);
                let mut count = vec![0usize; w.len()];
                for &i in &out {
                    assert!(w[i] > 0.0, "chunk {chunk}: copied particle {i} of weight 0");
                    count[i] += 1;
                }
                assert!(out.windows(2).all(|p| p[0] <= p[1]), "the order is kept");
                for (i, (&c, &wi)) in count.iter().zip(&w).enumerate() {
                    let expected = n as f64 * wi / total;
                    assert!(
                        (c as f64 - expected).abs() < 1.0 + 1e-9 * n as f64,
                        "chunk {chunk}, particle {i}: {c} copies, {expected} expected"
                    );
                }
            }
        }
        // No weight at all: the first particle everywhere, as the serial scheme does.
        let mut out = vec![5usize; 4];
        systematic_chunked(
            &[0.0; 3],
            1.0,
            &mut ChaCha8Rng::seed_from_u64(1),
            2,
            &mut out,
            |i| i,
        );
        assert_eq!(out, [0; 4]);
    }
}
