//! FFT correlation of start-cell weights with an object's likelihood memory, over every axis of
//! a grid of one to three dimensions.

use std::sync::Arc;

use haptic_core::Grid;

use crate::memory::{for_each_line_of, strides_of};
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

/// The smallest `n' >= n` whose prime factors are all 2, 3 or 5 (fast FFT lengths).
fn smooth_at_least(n: usize) -> usize {
    let mut m = n.max(1);
    loop {
        let mut k = m;
        for p in [2, 3, 5] {
            while k.is_multiple_of(p) {
                k /= p;
            }
        }
        if k == 1 {
            return m;
        }
        m += 1;
    }
}

/// Computes `C(o) = sum_a W(a) rho(o - a)` for every cell `o` by a zero-padded D-dimensional FFT
/// convolution of size `P_0 x ... >= (2 n_0 - 1) x ...`, enough to keep the cells needed free of
/// wrap-around: a real FFT along x, complex FFTs along the other axes.
#[derive(Clone)]
pub(crate) struct Correlator<const D: usize> {
    grid: Grid<D>,
    n: [usize; D],
    p: [usize; D],
    r2c: Arc<dyn RealToComplex<f64>>,
    c2r: Arc<dyn ComplexToReal<f64>>,
    /// Forward and inverse plans along axes 1.. (index `k - 1`).
    fwd: Vec<Arc<dyn Fft<f64>>>,
    inv: Vec<Arc<dyn Fft<f64>>>,
}

impl<const D: usize> std::fmt::Debug for Correlator<D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Correlator({:?} padded to {:?})", self.n, self.p)
    }
}

impl<const D: usize> Correlator<D> {
    pub fn new(grid: Grid<D>) -> Self {
        let n = grid.dims();
        let mut p = n.map(|e| smooth_at_least(2 * e - 1));
        p[0] = p[0].max(2);
        let mut real = RealFftPlanner::<f64>::new();
        let mut cplx = FftPlanner::<f64>::new();
        Correlator {
            grid,
            n,
            p,
            r2c: real.plan_fft_forward(p[0]),
            c2r: real.plan_fft_inverse(p[0]),
            fwd: (1..D).map(|k| cplx.plan_fft_forward(p[k])).collect(),
            inv: (1..D).map(|k| cplx.plan_fft_inverse(p[k])).collect(),
        }
    }

    /// Operation count estimate, comparable to `N * k` multiply-adds.
    pub fn cost(&self) -> f64 {
        let p = self.p.iter().product::<usize>() as f64;
        8.0 * p * p.log2().max(1.0)
    }

    /// The dimensions of the half spectrum, `[P_0 / 2 + 1, P_1, ...]`.
    fn spectrum_dims(&self) -> [usize; D] {
        let mut c = self.p;
        c[0] = self.p[0] / 2 + 1;
        c
    }

    /// Complex FFTs along every axis past x, in place.
    fn along_outer_axes(
        &self,
        spec: &mut [Complex<f64>],
        col: &mut [Complex<f64>],
        plans: &[Arc<dyn Fft<f64>>],
    ) {
        let cdims = self.spectrum_dims();
        let cs = strides_of(cdims);
        let total = spec.len();
        for k in 1..D {
            let (stride, len) = (cs[k], cdims[k]);
            let col = &mut col[..len];
            let block = stride * len;
            for outer in 0..total / block {
                for inner in 0..stride {
                    let b = outer * block + inner;
                    for (j, c) in col.iter_mut().enumerate() {
                        *c = spec[b + j * stride];
                    }
                    plans[k - 1].process(col);
                    for (j, c) in col.iter().enumerate() {
                        spec[b + j * stride] = *c;
                    }
                }
            }
        }
    }

    fn forward(&self, real: &mut [f64], spec: &mut [Complex<f64>], col: &mut [Complex<f64>]) {
        let cx = self.p[0] / 2 + 1;
        for (row, srow) in real
            .chunks_exact_mut(self.p[0])
            .zip(spec.chunks_exact_mut(cx))
        {
            self.r2c
                .process(row, srow)
                .expect("buffer lengths match the plan");
        }
        self.along_outer_axes(spec, col, &self.fwd);
    }

    /// `out[o] = sum_a wm[a] rho[o - a]`; `rho` is laid out on the offset grid of extents
    /// `2 n_k - 1`, x fastest, the offset `delta` at coordinates `delta_k + n_k - 1`.
    pub fn correlate(&self, wm: &[f64], rho: &[f64], out: &mut [f64]) {
        let (n, p) = (self.n, self.p);
        let od = n.map(|e| 2 * e - 1);
        let ps = strides_of(p);
        let len: usize = p.iter().product();
        let padded = |outer: [usize; D]| (1..D).map(|k| outer[k] * ps[k]).sum::<usize>();
        let mut a = vec![0.0; len];
        let mut b = vec![0.0; len];
        self.grid.for_each_line(|s, outer| {
            let t = padded(outer);
            a[t..t + n[0]].copy_from_slice(&wm[s..s + n[0]]);
        });
        // The offset grid may hold more than a `Grid`'s cells.
        for_each_line_of(od, |s, outer| {
            let t = padded(outer);
            b[t..t + od[0]].copy_from_slice(&rho[s..s + od[0]]);
        });
        let cx = p[0] / 2 + 1;
        let clen = len / p[0] * cx;
        let zero = Complex::new(0.0, 0.0);
        let mut sa = vec![zero; clen];
        let mut sb = vec![zero; clen];
        let mut col = vec![zero; p.iter().copied().max().unwrap_or(1)];
        self.forward(&mut a, &mut sa, &mut col);
        self.forward(&mut b, &mut sb, &mut col);
        for (x, y) in sa.iter_mut().zip(&sb) {
            *x *= y;
        }
        self.along_outer_axes(&mut sa, &mut col, &self.inv);
        for (srow, row) in sa.chunks_exact_mut(cx).zip(a.chunks_exact_mut(p[0])) {
            // The spectrum of a real signal has real DC and Nyquist bins; clear rounding residue.
            srow[0].im = 0.0;
            if p[0] % 2 == 0 {
                srow[cx - 1].im = 0.0;
            }
            self.c2r
                .process(srow, row)
                .expect("buffer lengths match the plan");
        }
        let scale = 1.0 / len as f64;
        self.grid.for_each_line(|s, outer| {
            let shifted: [usize; D] = std::array::from_fn(|k| outer[k] + n[k] - 1);
            let t = padded(shifted) + n[0] - 1;
            for (o, v) in out[s..s + n[0]].iter_mut().zip(&a[t..t + n[0]]) {
                *o = v * scale;
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::memory::Offsets;
    use haptic_core::{Grid1, Grid2, Grid3};

    #[test]
    fn smooth_sizes() {
        assert_eq!(smooth_at_least(7), 8);
        assert_eq!(smooth_at_least(191), 192);
        assert_eq!(smooth_at_least(11), 12);
        assert_eq!(smooth_at_least(1), 1);
    }

    fn check<const D: usize>(g: Grid<D>) {
        let off = Offsets::new(g);
        let wm: Vec<f64> = (0..g.len())
            .map(|i| ((i * 7 + 3) % 11) as f64 / 10.0)
            .collect();
        let rho: Vec<f64> = (0..off.len())
            .map(|i| ((i * 5 + 1) % 13) as f64 / 12.0)
            .collect();
        let mut out = vec![0.0; g.len()];
        Correlator::new(g).correlate(&wm, &rho, &mut out);
        for o in g.cells() {
            let mut c = 0.0;
            for a in g.cells() {
                let d: [i64; D] = std::array::from_fn(|k| o[k] as i64 - a[k] as i64);
                c += wm[g.index(a).unwrap()] * rho[off.index(d).unwrap()];
            }
            let got = out[g.index(o).unwrap()];
            assert!((got - c).abs() < 1e-12, "{g} at {o}: {got} vs {c}");
        }
    }

    #[test]
    fn fft_correlation_equals_brute_force() {
        for (w, h) in [(1, 1), (3, 1), (4, 5), (7, 3)] {
            check(Grid2::new(w, h).unwrap());
        }
        for w in [1, 2, 6] {
            check(Grid1::new(w).unwrap());
        }
        for (w, h, d) in [(1, 1, 1), (3, 2, 2), (2, 4, 3), (1, 1, 5)] {
            check(Grid3::new(w, h, d).unwrap());
        }
    }
}
