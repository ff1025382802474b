//! One-dimensional motion kernels and their application along the rows or columns of a grid.

use std::sync::Arc;

use realfft::num_complex::Complex;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};

/// A 1D kernel: weight `taps[i]` moves mass by `start + i` cells.
#[derive(Clone, Debug, PartialEq)]
pub struct Kernel1d {
    /// Displacement of the first tap.
    pub start: i64,
    /// The weights (summing to 1).
    pub taps: Vec<f64>,
}

impl Kernel1d {
    /// The kernel of a shift by `u` cells (linear interpolation between the two nearest whole
    /// shifts) followed by a sampled Gaussian of standard deviation `sigma` cells, truncated at
    /// `floor(truncate * sigma + 0.5)` cells and normalised. `sigma = 0` is no blur.
    pub fn shift_and_blur(u: f64, sigma: f64, truncate: f64) -> Self {
        let n = u.floor();
        let f = u - n;
        let shift: Vec<f64> = if f == 0.0 {
            vec![1.0]
        } else {
            vec![1.0 - f, f]
        };
        let r = if sigma > 0.0 {
            (truncate * sigma + 0.5).floor() as i64
        } else {
            0
        };
        let mut gauss: Vec<f64> = (-r..=r)
            .map(|j| {
                if sigma > 0.0 {
                    (-0.5 * (j as f64 / sigma).powi(2)).exp()
                } else {
                    1.0
                }
            })
            .collect();
        let gs: f64 = gauss.iter().sum();
        gauss.iter_mut().for_each(|g| *g /= gs);
        let mut taps = vec![0.0; shift.len() + gauss.len() - 1];
        for (i, s) in shift.iter().enumerate() {
            for (j, g) in gauss.iter().enumerate() {
                taps[i + j] += s * g;
            }
        }
        Kernel1d {
            start: n as i64 - r,
            taps,
        }
    }

    /// The kernel that moves nothing.
    pub fn identity() -> Self {
        Kernel1d {
            start: 0,
            taps: vec![1.0],
        }
    }

    /// Whether the kernel moves all mass by one whole number of cells.
    pub fn is_whole_shift(&self) -> bool {
        self.taps.len() == 1
    }
}

/// What happens to mass a kernel carries past the edge.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Boundary {
    /// It is dropped: the edges are walls, and the lost mass is evidence (the default).
    #[default]
    Drop,
    /// It is kept at the edge cell it would have crossed.
    Clamp,
}

/// `dst = sum_k w_k src[s_k..s_k + n]` for the terms `(w_k, s_k)`, `n = dst.len()`: up to
/// eight terms per pass, so that each pass reads and writes `dst` once for eight taps.
fn weighted_sum(dst: &mut [f64], src: &[f64], terms: &[(f64, usize)]) {
    if terms.is_empty() {
        dst.fill(0.0);
    }
    for (g, group) in terms.chunks(8).enumerate() {
        match *group {
            [a] => sum_pass([a], dst, src, g == 0),
            [a, b] => sum_pass([a, b], dst, src, g == 0),
            [a, b, c] => sum_pass([a, b, c], dst, src, g == 0),
            [a, b, c, d] => sum_pass([a, b, c, d], dst, src, g == 0),
            [a, b, c, d, e] => sum_pass([a, b, c, d, e], dst, src, g == 0),
            [a, b, c, d, e, f] => sum_pass([a, b, c, d, e, f], dst, src, g == 0),
            [a, b, c, d, e, f, h] => sum_pass([a, b, c, d, e, f, h], dst, src, g == 0),
            [a, b, c, d, e, f, h, i] => sum_pass([a, b, c, d, e, f, h, i], dst, src, g == 0),
            _ => {
                for (k, &t) in group.iter().enumerate() {
                    sum_pass([t], dst, src, g == 0 && k == 0);
                }
            }
        }
    }
}

/// One pass of [`weighted_sum`] over `N` terms, writing (`first`) or adding to `dst`.
#[inline(always)]
fn sum_pass<const N: usize>(terms: [(f64, usize); N], dst: &mut [f64], src: &[f64], first: bool) {
    let n = dst.len();
    let w = terms.map(|t| t.0);
    let x = terms.map(|t| &src[t.1..t.1 + n]);
    let term = |i: usize| {
        let mut s = w[0] * x[0][i];
        for k in 1..N {
            s += w[k] * x[k][i];
        }
        s
    };
    if first {
        for (i, d) in dst.iter_mut().enumerate() {
            *d = term(i);
        }
    } else {
        for (i, d) in dst.iter_mut().enumerate() {
            *d += term(i);
        }
    }
}

/// The sum of a slice with four running sums (no single chain of dependent additions).
fn sum4(xs: &[f64]) -> f64 {
    let mut s = [0.0; 4];
    let mut quads = xs.chunks_exact(4);
    for q in quads.by_ref() {
        for k in 0..4 {
            s[k] += q[k];
        }
    }
    let rest: f64 = quads.remainder().iter().sum();
    (s[0] + s[1]) + (s[2] + s[3]) + rest
}

/// Reusable buffers of [`apply_separable`], so that the pass allocates nothing once the filter
/// has run one.
#[derive(Clone, Debug, Default)]
pub struct SeparableScratch {
    /// The zero-padded intermediate row.
    row: Vec<f64>,
    /// Non-zero taps `(weight, offset)` per axis.
    tx: Vec<(f64, i64)>,
    ty: Vec<(f64, i64)>,
    /// Terms `(weight, start)` of the row and column passes.
    row_terms: Vec<(f64, usize)>,
    col_terms: Vec<(f64, usize)>,
}

/// The non-zero taps of `k` as `(weight, offset)` into `out`.
fn nonzero_taps(k: &Kernel1d, out: &mut Vec<(f64, i64)>) {
    out.clear();
    out.extend(
        k.taps
            .iter()
            .enumerate()
            .filter(|t| *t.1 != 0.0)
            .map(|(i, &w)| (w, k.start + i as i64)),
    );
}

/// Applies `ky` along columns and then `kx` along rows in one pass over the grid: for each
/// output row, the column taps are gathered into the middle of a zero-padded row (which stays
/// in L1), and the row taps are gathered from it into the output row, up to eight taps per
/// pass in both directions. Returns the total mass written.
#[allow(clippy::too_many_arguments)]
pub fn apply_separable(
    kx: &Kernel1d,
    ky: &Kernel1d,
    width: usize,
    height: usize,
    boundary: Boundary,
    inp: &[f64],
    out: &mut [f64],
    scratch: &mut SeparableScratch,
) -> f64 {
    let (h, n) = (height as i64, width as i64);
    let SeparableScratch {
        row,
        tx,
        ty,
        row_terms,
        col_terms,
    } = scratch;
    nonzero_taps(kx, tx);
    nonzero_taps(ky, ty);
    // Output cell x of a row reads padded cell pad + x - o; taps reaching past the row only
    // spill (with a clamped boundary).
    let pad = tx
        .iter()
        .map(|t| t.1.unsigned_abs())
        .max()
        .unwrap_or(0)
        .min(width as u64) as usize;
    row_terms.clear();
    row_terms.extend(
        tx.iter()
            .filter(|t| t.1.abs() < n)
            .map(|&(w, o)| (w, (pad as i64 - o) as usize)),
    );
    row.clear();
    row.resize(width + 2 * pad, 0.0);
    let mut total = 0.0;
    for t in 0..h {
        col_terms.clear();
        for &(w, o) in ty.iter() {
            // Source rows landing on output row t: y = t - o, and with a clamped boundary also
            // every row carried past the edge t sits on.
            let (lo, hi) = match boundary {
                Boundary::Clamp if t == 0 && t == h - 1 => (0, h - 1),
                Boundary::Clamp if t == 0 => (0, (-o).min(h - 1)),
                Boundary::Clamp if t == h - 1 => ((h - 1 - o).max(0), h - 1),
                _ => (t - o, t - o),
            };
            for y in lo.max(0)..=hi.min(h - 1) {
                col_terms.push((w, y as usize * width));
            }
        }
        weighted_sum(&mut row[pad..pad + width], inp, col_terms);
        let dst = &mut out[t as usize * width..(t as usize + 1) * width];
        weighted_sum(dst, row, row_terms);
        if boundary == Boundary::Clamp {
            let mid = &row[pad..pad + width];
            for &(w, o) in tx.iter() {
                if o < 0 {
                    dst[0] += w * mid[..(-o).min(n) as usize].iter().sum::<f64>();
                } else if o > 0 {
                    dst[width - 1] += w * mid[(n - o).max(0) as usize..].iter().sum::<f64>();
                }
            }
        }
        total += sum4(dst);
    }
    total
}

/// FFT convolution of lines with a fixed kernel: planned once per (line length, kernel).
#[derive(Clone)]
pub struct FftLine {
    len: usize,
    fft_len: usize,
    r2c: Arc<dyn RealToComplex<f64>>,
    c2r: Arc<dyn ComplexToReal<f64>>,
    kernel_spectrum: Vec<Complex<f64>>,
    start: i64,
    taps: usize,
}

impl std::fmt::Debug for FftLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "FftLine(len {}, fft {})", self.len, self.fft_len)
    }
}

/// Smallest `n' >= n` with prime factors 2, 3 and 5 only.
fn smooth_at_least(n: usize) -> usize {
    (n.max(1)..)
        .find(|&m| {
            let mut k = m;
            for p in [2, 3, 5] {
                while k % p == 0 {
                    k /= p;
                }
            }
            k == 1
        })
        .expect("smooth numbers are unbounded")
}

/// Reusable buffers of the FFT line convolution: one line in and out, and the transform's.
#[derive(Clone, Debug, Default)]
pub struct LineScratch {
    /// The line read from the grid.
    pub inp: Vec<f64>,
    /// Its convolution.
    pub out: Vec<f64>,
    /// The padded real signal.
    pub buf: Vec<f64>,
    /// Its spectrum.
    pub spec: Vec<Complex<f64>>,
}

/// A forward and an inverse real FFT of one length.
type Plan = (Arc<dyn RealToComplex<f64>>, Arc<dyn ComplexToReal<f64>>);

/// Planned real FFTs by length, kept across motion updates (planning is the costly part).
#[derive(Clone, Default)]
pub struct FftPlans {
    plans: Vec<(usize, Plan)>,
}

impl std::fmt::Debug for FftPlans {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let lens: Vec<usize> = self.plans.iter().map(|p| p.0).collect();
        write!(f, "FftPlans({lens:?})")
    }
}

impl FftPlans {
    fn get(&mut self, len: usize) -> Plan {
        if let Some((_, plan)) = self.plans.iter().find(|p| p.0 == len) {
            return plan.clone();
        }
        let mut planner = RealFftPlanner::<f64>::new();
        let plan: Plan = (planner.plan_fft_forward(len), planner.plan_fft_inverse(len));
        self.plans.push((len, plan.clone()));
        plan
    }
}

impl FftLine {
    /// Plans the convolution of lines of `len` cells with `k`.
    pub fn new(k: &Kernel1d, len: usize, plans: &mut FftPlans) -> Self {
        let fft_len = smooth_at_least(len + k.taps.len() - 1);
        let (r2c, c2r) = plans.get(fft_len);
        let mut buf = vec![0.0; fft_len];
        buf[..k.taps.len()].copy_from_slice(&k.taps);
        let mut spec = r2c.make_output_vec();
        r2c.process(&mut buf, &mut spec)
            .expect("lengths match the plan");
        FftLine {
            len,
            fft_len,
            r2c,
            c2r,
            kernel_spectrum: spec,
            start: k.start,
            taps: k.taps.len(),
        }
    }

    /// `out = inp (*) kernel` with the boundary; `buf` and `spec` are scratch of the plan's sizes.
    pub fn apply(
        &self,
        inp: &[f64],
        out: &mut [f64],
        boundary: Boundary,
        buf: &mut Vec<f64>,
        spec: &mut Vec<Complex<f64>>,
    ) {
        buf.resize(self.fft_len, 0.0);
        buf.fill(0.0);
        buf[..self.len].copy_from_slice(inp);
        spec.resize(self.fft_len / 2 + 1, Complex::new(0.0, 0.0));
        self.r2c.process(buf, spec).expect("lengths match the plan");
        for (s, k) in spec.iter_mut().zip(&self.kernel_spectrum) {
            *s *= k;
        }
        spec[0].im = 0.0;
        if self.fft_len % 2 == 0 {
            let last = spec.len() - 1;
            spec[last].im = 0.0;
        }
        self.c2r.process(spec, buf).expect("lengths match the plan");
        let scale = 1.0 / self.fft_len as f64;
        // Linear convolution index j holds the mass moved to cell j + start.
        let n = self.len as i64;
        out.fill(0.0);
        for (j, &b) in buf[..self.len + self.taps - 1].iter().enumerate() {
            let t = j as i64 + self.start;
            let v = b * scale;
            if (0..n).contains(&t) {
                out[t as usize] += v;
            } else if boundary == Boundary::Clamp {
                out[t.clamp(0, n - 1) as usize] += v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernels() {
        let k = Kernel1d::shift_and_blur(2.0, 0.0, 4.0);
        assert_eq!(
            k,
            Kernel1d {
                start: 2,
                taps: vec![1.0]
            }
        );
        let k = Kernel1d::shift_and_blur(-0.25, 0.0, 4.0);
        assert_eq!(k.start, -1);
        assert!((k.taps[0] - 0.25).abs() < 1e-15 && (k.taps[1] - 0.75).abs() < 1e-15);
        // scipy's truncation: sigma 1.5, truncate 4 -> radius 6 -> 13 taps (+1 for the shift).
        let k = Kernel1d::shift_and_blur(1.35, 1.5, 4.0);
        assert_eq!(k.taps.len(), 14);
        assert_eq!(k.start, 1 - 6);
        assert!((k.taps.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        let mean: f64 = k
            .taps
            .iter()
            .enumerate()
            .map(|(i, w)| w * (k.start + i as i64) as f64)
            .sum();
        assert!((mean - 1.35).abs() < 1e-12, "{mean}");
    }

    #[test]
    fn fft_lines_equal_direct() {
        let k = Kernel1d::shift_and_blur(-3.4, 5.0, 4.0);
        let inp: Vec<f64> = (0..57).map(|i| ((i * 13) % 7) as f64).collect();
        let line = FftLine::new(&k, inp.len(), &mut FftPlans::default());
        for boundary in [Boundary::Drop, Boundary::Clamp] {
            let mut direct = vec![0.0; inp.len()];
            let id = Kernel1d::identity();
            let (w, mut scratch) = (inp.len(), SeparableScratch::default());
            apply_separable(&k, &id, w, 1, boundary, &inp, &mut direct, &mut scratch);
            let (mut out, mut buf, mut spec) = (vec![0.0; inp.len()], Vec::new(), Vec::new());
            line.apply(&inp, &mut out, boundary, &mut buf, &mut spec);
            for (a, b) in out.iter().zip(&direct) {
                assert!((a - b).abs() < 1e-12);
            }
        }
    }
}
