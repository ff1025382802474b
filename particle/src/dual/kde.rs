//! A binned Gaussian kernel density: the weighted points binned on a grid of cells about half a
//! bandwidth wide, the bins convolved axis by axis with a Gaussian truncated at four
//! bandwidths, and the density read by multilinear interpolation between bin centres. The cost
//! is one pass over the points plus one over the bins per axis (a few dozen operations per
//! bin), whatever the number of points a kernel covers.

use crate::Tangent;

/// The kernel's reach, in bandwidths.
const REACH: f64 = 4.0;

/// One axis of the bin grid.
#[derive(Clone, Debug)]
struct Axis {
    /// The lower edge of the first bin, the bin width and the number of bins.
    lo: f64,
    step: f64,
    bins: usize,
    /// Whether the density is reflected at the lower and the upper edge (a wall: no mass
    /// leaks past it) rather than zero past it.
    reflect: [bool; 2],
}

impl Axis {
    /// Bin `i` of a grid extended past the edges: reflected at a reflecting edge, `None` past
    /// another one.
    fn fold(&self, mut i: i64) -> Option<usize> {
        let n = self.bins as i64;
        loop {
            if i < 0 {
                if !self.reflect[0] {
                    return None;
                }
                i = -1 - i;
            } else if i >= n {
                if !self.reflect[1] {
                    return None;
                }
                i = 2 * n - 1 - i;
            } else {
                return Some(i as usize);
            }
        }
    }
}

/// A kernel density estimate on a bin grid (see the module docs).
#[derive(Clone, Debug)]
pub(crate) struct BinnedKde {
    axes: Vec<Axis>,
    strides: Vec<usize>,
    /// The density at each bin centre.
    values: Vec<f64>,
}

impl BinnedKde {
    /// The density of the weighted points `coords(i)` (`None`: no weight; `i` below `n`) with
    /// weights `weight(i)` summing to `total`, under a product Gaussian kernel of bandwidth
    /// `bw[k]` on axis `k`; the density is reflected at `walls[k]` (an interval that holds
    /// every point) where the kernels reach it. At most `max_bins` bins.
    pub(crate) fn new<T: Tangent>(
        n: usize,
        coords: impl Fn(usize) -> Option<(T, f64)>,
        bw: &[f64],
        walls: &[Option<(f64, f64)>],
        max_bins: usize,
    ) -> Self {
        let d = bw.len();
        let (mut lo, mut hi) = (vec![f64::INFINITY; d], vec![f64::NEG_INFINITY; d]);
        let mut total = 0.0;
        for i in 0..n {
            if let Some((t, w)) = coords(i) {
                let t = t.as_slice();
                total += w;
                for k in 0..d {
                    lo[k] = lo[k].min(t[k]);
                    hi[k] = hi[k].max(t[k]);
                }
            }
        }
        let bw: Vec<f64> = bw.iter().map(|&b| b.max(1e-12)).collect();
        let mut axes = layout(&lo, &hi, &bw, walls, max_bins);
        if !(total > 0.0 && total.is_finite()) {
            axes.iter_mut().for_each(|a| a.bins = 1);
        }
        let mut strides = vec![1; d];
        for k in 1..d {
            strides[k] = strides[k - 1] * axes[k - 1].bins;
        }
        let len = strides.last().map_or(1, |s| s * axes[d - 1].bins);
        let mut values = vec![0.0; len];
        if total > 0.0 && total.is_finite() {
            for i in 0..n {
                if let Some((t, w)) = coords(i) {
                    let t = t.as_slice();
                    let mut at = 0;
                    for (k, a) in axes.iter().enumerate() {
                        let j = ((t[k] - a.lo) / a.step)
                            .floor()
                            .clamp(0.0, (a.bins - 1) as f64);
                        at += j as usize * strides[k];
                    }
                    values[at] += w / total;
                }
            }
            for (k, &b) in bw.iter().enumerate() {
                smooth_axis(&mut values, &axes, &strides, k, b);
            }
        }
        BinnedKde {
            axes,
            strides,
            values,
        }
    }

    /// The density at `t`: multilinear between the bin centres, reflected at a wall, zero past
    /// the grid elsewhere.
    pub(crate) fn density(&self, t: &[f64]) -> f64 {
        let d = self.axes.len();
        let mut base = [(0i64, 0.0); 8];
        for (k, a) in self.axes.iter().enumerate().take(8) {
            let f = (t[k] - a.lo) / a.step - 0.5;
            if !f.is_finite() {
                return 0.0;
            }
            let i = f.floor();
            base[k] = (i as i64, f - i);
        }
        let mut sum = 0.0;
        'corners: for corner in 0..(1usize << d.min(8)) {
            let (mut at, mut w) = (0, 1.0);
            for (k, &(i, frac)) in base.iter().enumerate().take(d.min(8)) {
                let up = (corner >> k) & 1 == 1;
                let i = if up { i + 1 } else { i };
                w *= if up { frac } else { 1.0 - frac };
                let a = &self.axes[k];
                // Between the last bin centre and a reflecting edge the density is flat.
                let i = i.clamp(
                    if a.reflect[0] { 0 } else { i64::MIN },
                    if a.reflect[1] {
                        a.bins as i64 - 1
                    } else {
                        i64::MAX
                    },
                );
                match usize::try_from(i).ok().filter(|&i| i < a.bins) {
                    Some(i) => at += i * self.strides[k],
                    None => continue 'corners,
                }
            }
            sum += w * self.values[at];
        }
        sum.max(0.0)
    }
}

/// The bin grid: about two bins per bandwidth, spanning the points and the kernels' reach
/// (snapped to a wall the reach crosses), widened evenly if it would hold more than `max_bins`.
fn layout(
    lo: &[f64],
    hi: &[f64],
    bw: &[f64],
    walls: &[Option<(f64, f64)>],
    max_bins: usize,
) -> Vec<Axis> {
    let d = bw.len();
    let mut span = Vec::with_capacity(d);
    for k in 0..d {
        let (mut a, mut b) = (lo[k] - REACH * bw[k], hi[k] + REACH * bw[k]);
        let mut reflect = [false; 2];
        if let Some((wl, wh)) = walls.get(k).copied().flatten()
            && wl < wh
        {
            if a <= wl {
                (a, reflect[0]) = (wl, true);
            }
            if b >= wh {
                (b, reflect[1]) = (wh, true);
            }
        }
        if !(a.is_finite() && b.is_finite() && a < b) {
            (a, b) = (-1.0, 1.0);
        }
        span.push((a, b, reflect));
    }
    let mut step: Vec<f64> = bw.iter().map(|b| b / 2.0).collect();
    let count = |step: &[f64]| -> f64 {
        span.iter()
            .zip(step)
            .map(|((a, b, _), s)| ((b - a) / s).ceil().max(1.0))
            .product()
    };
    let cap = max_bins.max(1) as f64;
    while count(&step) > cap {
        let grow = (count(&step) / cap).powf(1.0 / d as f64).max(1.01);
        step.iter_mut().for_each(|s| *s *= grow);
    }
    span.into_iter()
        .zip(step)
        .map(|((a, b, reflect), s)| {
            let bins = ((b - a) / s).ceil().max(1.0) as usize;
            // Both edges walls: the bins tile the interval exactly. The upper edge alone: the
            // grid ends on it.
            let (lo, step) = match reflect {
                [true, true] => (a, (b - a) / bins as f64),
                [false, true] => (b - bins as f64 * s, s),
                _ => (a, s),
            };
            Axis {
                lo,
                step,
                bins,
                reflect,
            }
        })
        .collect()
}

/// Convolves every line of `values` along axis `k` with the Gaussian of bandwidth `bw`
/// truncated at [`REACH`] bandwidths, its taps normalised to integrate to one.
fn smooth_axis(values: &mut [f64], axes: &[Axis], strides: &[usize], k: usize, bw: f64) {
    let a = &axes[k];
    let r = ((REACH * bw / a.step).ceil() as i64).clamp(0, 4096);
    let taps: Vec<f64> = (-r..=r)
        .map(|j| (-0.5 * (j as f64 * a.step / bw).powi(2)).exp())
        .collect();
    let norm = taps.iter().sum::<f64>() * a.step;
    let taps: Vec<f64> = taps.iter().map(|t| t / norm).collect();
    let (n, stride) = (a.bins, strides[k]);
    let mut line = vec![0.0; n];
    let mut out = vec![0.0; n];
    for base in 0..values.len() {
        if (base / stride) % n != 0 {
            continue;
        }
        for (j, l) in line.iter_mut().enumerate() {
            *l = values[base + j * stride];
        }
        if line.iter().all(|&v| v == 0.0) {
            continue;
        }
        out.fill(0.0);
        for (i, &m) in line.iter().enumerate() {
            if m == 0.0 {
                continue;
            }
            // Scatter bin i's mass to the bins it reaches (reflected at the walls).
            for (t, &g) in taps.iter().enumerate() {
                if let Some(o) = a.fold(i as i64 + t as i64 - r) {
                    out[o] += m * g;
                }
            }
        }
        for (j, &o) in out.iter().enumerate() {
            values[base + j * stride] = o;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    #[test]
    fn binned_density_is_the_kernel_sum() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let pts: Vec<[f64; 2]> = (0..2000)
            .map(|_| [rng.random::<f64>() * 3.0, rng.random::<f64>() * 2.0])
            .collect();
        let bw = [0.2, 0.15];
        let kde = BinnedKde::new(
            pts.len(),
            |i| Some((pts[i], 1.0)),
            &bw,
            &[None, None],
            1 << 16,
        );
        let exact = |x: &[f64]| {
            let c = 1.0 / (2.0 * std::f64::consts::PI * bw[0] * bw[1]) / pts.len() as f64;
            pts.iter()
                .map(|p| {
                    let (a, b) = ((x[0] - p[0]) / bw[0], (x[1] - p[1]) / bw[1]);
                    c * (-0.5 * (a * a + b * b)).exp()
                })
                .sum::<f64>()
        };
        for x in [[1.5, 1.0], [0.7, 0.3], [2.2, 1.8]] {
            let (a, b) = (kde.density(&x), exact(&x));
            assert!((a - b).abs() < 0.05 * b, "{x:?}: {a} against {b}");
        }
        assert_eq!(kde.density(&[10.0, 1.0]), 0.0);
        // Reflected at the walls of [0, 3] x [0, 2]: about the uniform density 1/6 everywhere,
        // at the walls and corners too.
        let walls = [Some((0.0, 3.0)), Some((0.0, 2.0))];
        let kde = BinnedKde::new(pts.len(), |i| Some((pts[i], 1.0)), &bw, &walls, 1 << 16);
        for x in [[1.5, 1.0], [0.0, 1.0], [3.0, 2.0], [0.01, 0.01]] {
            let p = kde.density(&x);
            assert!((p - 1.0 / 6.0).abs() < 0.04, "{x:?}: {p}");
        }
    }
}
