//! FFT correlation of start-cell weights with an object's likelihood memory.

use std::sync::Arc;

use haptic_core::Grid2;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

/// The smallest `n' >= n` whose prime factors are all 2, 3 or 5 (fast FFT lengths).
fn smooth_at_least(n: usize) -> usize {
    let mut m = n.max(1);
    loop {
        let mut k = m;
        for p in [2, 3, 5] {
            while k % p == 0 {
                k /= p;
            }
        }
        if k == 1 {
            return m;
        }
        m += 1;
    }
}

/// Computes `C(o) = sum_a W(a) rho(o - a)` for every cell `o` by a zero-padded 2D FFT
/// convolution of size `P_x x P_y >= (2W - 1) x (2H - 1)`, enough to keep the cells needed free
/// of wrap-around.
#[derive(Clone)]
pub(crate) struct Correlator {
    w: usize,
    h: usize,
    px: usize,
    py: usize,
    r2c: Arc<dyn RealToComplex<f64>>,
    c2r: Arc<dyn ComplexToReal<f64>>,
    fwd: Arc<dyn Fft<f64>>,
    inv: Arc<dyn Fft<f64>>,
}

impl std::fmt::Debug for Correlator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Correlator({}x{} padded to {}x{})",
            self.w, self.h, self.px, self.py
        )
    }
}

impl Correlator {
    pub fn new(grid: Grid2) -> Self {
        let (w, h) = (grid.width(), grid.height());
        let px = smooth_at_least(2 * w - 1).max(2);
        let py = smooth_at_least(2 * h - 1);
        let mut real = RealFftPlanner::<f64>::new();
        let mut cplx = FftPlanner::<f64>::new();
        Correlator {
            w,
            h,
            px,
            py,
            r2c: real.plan_fft_forward(px),
            c2r: real.plan_fft_inverse(px),
            fwd: cplx.plan_fft_forward(py),
            inv: cplx.plan_fft_inverse(py),
        }
    }

    /// Operation count estimate, comparable to `N * k` multiply-adds.
    pub fn cost(&self) -> f64 {
        let p = (self.px * self.py) as f64;
        8.0 * p * p.log2().max(1.0)
    }

    fn forward(&self, real: &mut [f64], spec: &mut [Complex<f64>], col: &mut [Complex<f64>]) {
        let cx = self.px / 2 + 1;
        for (row, srow) in real
            .chunks_exact_mut(self.px)
            .zip(spec.chunks_exact_mut(cx))
        {
            self.r2c
                .process(row, srow)
                .expect("buffer lengths match the plan");
        }
        for k in 0..cx {
            for y in 0..self.py {
                col[y] = spec[y * cx + k];
            }
            self.fwd.process(col);
            for y in 0..self.py {
                spec[y * cx + k] = col[y];
            }
        }
    }

    /// `out[o] = sum_a wm[a] rho[o - a]`; `rho` is laid out on the offset grid
    /// `(2W - 1) x (2H - 1)`, index `(dy + H - 1) * (2W - 1) + dx + W - 1`.
    pub fn correlate(&self, wm: &[f64], rho: &[f64], out: &mut [f64]) {
        let (w, h, px, py) = (self.w, self.h, self.px, self.py);
        let (ow, oh) = (2 * w - 1, 2 * h - 1);
        let cx = px / 2 + 1;
        let mut a = vec![0.0; px * py];
        let mut b = vec![0.0; px * py];
        for y in 0..h {
            a[y * px..y * px + w].copy_from_slice(&wm[y * w..(y + 1) * w]);
        }
        for y in 0..oh {
            b[y * px..y * px + ow].copy_from_slice(&rho[y * ow..(y + 1) * ow]);
        }
        let zero = Complex::new(0.0, 0.0);
        let mut sa = vec![zero; cx * py];
        let mut sb = vec![zero; cx * py];
        let mut col = vec![zero; py];
        self.forward(&mut a, &mut sa, &mut col);
        self.forward(&mut b, &mut sb, &mut col);
        for (x, y) in sa.iter_mut().zip(&sb) {
            *x *= y;
        }
        for k in 0..cx {
            for y in 0..py {
                col[y] = sa[y * cx + k];
            }
            self.inv.process(&mut col);
            for y in 0..py {
                sa[y * cx + k] = col[y];
            }
        }
        for (srow, row) in sa.chunks_exact_mut(cx).zip(a.chunks_exact_mut(px)) {
            // The spectrum of a real signal has real DC and Nyquist bins; clear rounding residue.
            srow[0].im = 0.0;
            if px % 2 == 0 {
                srow[cx - 1].im = 0.0;
            }
            self.c2r
                .process(srow, row)
                .expect("buffer lengths match the plan");
        }
        let scale = 1.0 / (px * py) as f64;
        for oy in 0..h {
            for ox in 0..w {
                out[oy * w + ox] = a[(oy + h - 1) * px + ox + w - 1] * scale;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_sizes() {
        assert_eq!(smooth_at_least(7), 8);
        assert_eq!(smooth_at_least(191), 192);
        assert_eq!(smooth_at_least(11), 12);
        assert_eq!(smooth_at_least(1), 1);
    }

    #[test]
    fn fft_correlation_equals_brute_force() {
        for (w, h) in [(1, 1), (3, 1), (4, 5), (7, 3)] {
            let g = Grid2::new(w, h).unwrap();
            let (ow, oh) = (2 * w - 1, 2 * h - 1);
            let wm: Vec<f64> = (0..w * h)
                .map(|i| ((i * 7 + 3) % 11) as f64 / 10.0)
                .collect();
            let rho: Vec<f64> = (0..ow * oh)
                .map(|i| ((i * 5 + 1) % 13) as f64 / 12.0)
                .collect();
            let mut out = vec![0.0; w * h];
            Correlator::new(g).correlate(&wm, &rho, &mut out);
            for oy in 0..h {
                for ox in 0..w {
                    let mut c = 0.0;
                    for ay in 0..h {
                        for ax in 0..w {
                            let i = (oy + h - 1 - ay) * ow + (ox + w - 1 - ax);
                            c += wm[ay * w + ax] * rho[i];
                        }
                    }
                    assert!(
                        (out[oy * w + ox] - c).abs() < 1e-12,
                        "{w}x{h} at ({ox}, {oy})"
                    );
                }
            }
        }
    }
}
