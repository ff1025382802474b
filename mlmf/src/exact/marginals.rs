//! The marginals: the agent's from `w`, and each object's as a correlation of the weights
//! `W_m` (every factor of the start cell's weight but object m's) with its memory, direct, over
//! the memory's support or by FFT, with a log-space fallback.

use super::logmode::LogSum;
use super::object::Object;
use super::{Exact, axpy_shifted_in};
use crate::correlate::Correlator;
use haptic_core::Grid;

use crate::memory::{Region, index_shift, shifted_box, translate};

/// Start cells with posterior weight below this fraction of `1 / N` are skipped by the object
/// marginals' correlation.
const SUPPORT_CUTOFF: f64 = 1e-16;

/// How an object marginal's correlation `C(o) = sum_a W(a) rho(o - a)` is computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Correlation {
    /// Pick the cheapest of the three by their operation counts; the FFT only when the
    /// memory's likelihood ratios span at most [`FFT_MAX_RANGE`], where it is exact to rounding.
    #[default]
    Auto,
    /// Over the start cells with weight: `O(|supp W| N)`, all terms positive.
    Direct,
    /// Over the memory's support (offsets some reading touched): `O(|S| N)`.
    Sparse,
    /// Zero-padded FFT convolution over every axis: `O(P log P)` for `P ~ 2^D N`. Its error is
    /// absolute, about `1e-16 max(rho) sum(W)` per cell: cells whose correlation is far below
    /// the largest term (memories of many confident readings) lose their relative precision.
    Fft,
}

/// The largest rounding-error bound, relative to the result's total, that the sparse and FFT
/// correlations may have before the direct one replaces them. The bound (`4 eps` times the
/// number of terms times their largest magnitude) is pessimistic by orders of magnitude: with
/// ordinary memories it stays below about `1e-10`; under cancellation it exceeds 1.
const CANCELLATION: f64 = 1e-6;

/// The largest ratio `max(rho) / min(rho > 0)` of a memory for which [`Correlation::Auto`] may
/// choose the FFT: its absolute error then stays below about `1e-12` of every cell's value.
pub const FFT_MAX_RANGE: f64 = 1e4;

impl<const D: usize> Exact<D> {
    /// The agent's marginal at time t: `P(A_t = a + d) = w(a) / E`.
    pub fn agent_mass(&self) -> Vec<f64> {
        let g = self.grid;
        let mut out = vec![0.0; g.len()];
        let shift = index_shift(g.strides(), self.d);
        g.for_each_run_in(&shifted_box(g, self.d), |a| {
            let t = (a.start as isize + shift) as usize;
            out[t..t + a.len()].copy_from_slice(&self.w[a]);
        });
        // A subnormal total (a move that kept only subnormal masses) has no finite inverse.
        haptic_core::logspace::divide_by_normaliser(&mut out, self.w_total);
        out
    }

    #[allow(clippy::needless_range_loop)] // indexes several per-cell arrays at once
    /// `W_m(a) = v pi_a prod_{k != m} Z_k(a)` for every m at once (prefix and suffix products,
    /// never `w / Z_m`) at the start cells `cells` (every live one: `W_m` is zero elsewhere),
    /// each scaled so that its largest `W_m Z_m` is 1. Falls back to log space when the plain
    /// product underflows. `only`: just that object's (the others come back empty).
    fn weights_excluding(&self, cells: &[usize], only: Option<usize>) -> Vec<Vec<f64>> {
        let m = self.objects.len();
        let len = cells.len();
        let wanted = |k: usize| only.is_none_or(|j| j == k);
        let mut out: Vec<Vec<f64>> = (0..m)
            .map(|k| {
                if wanted(k) {
                    vec![0.0; len]
                } else {
                    Vec::new()
                }
            })
            .collect();
        let mut prefix = vec![0.0; m + 1];
        let mut log_mode = false;
        for (j, &a) in cells.iter().enumerate() {
            let base = self.v[a] * self.agent_prior[a];
            // `v pi_a` below the normal range for a start cell with weight (a subnormal prior
            // mass, say): its digits are gone, only log space holds it.
            log_mode |= base < f64::MIN_POSITIVE && self.w[a] != 0.0;
            if base == 0.0 {
                continue;
            }
            prefix[0] = base;
            for k in 0..m {
                prefix[k + 1] = prefix[k] * self.objects[k].z[a];
            }
            let mut suffix = 1.0;
            for k in (0..m).rev() {
                if let Some(w) = out[k].get_mut(j) {
                    *w = prefix[k] * suffix;
                }
                suffix *= self.objects[k].z[a];
            }
        }
        for (k, wk) in out.iter_mut().enumerate().filter(|(k, _)| wanted(*k)) {
            let max = wk.iter().copied().fold(0.0, f64::max);
            if max > 0.0 && max < 1e-250 {
                log_mode = true;
            }
            if max == 0.0 {
                // `z` is zero outside its region.
                let z = &self.objects[k].z;
                let mut any = false;
                self.grid.for_each_run_in(&self.z_boxes[k][0], |r| {
                    any |= z[r].iter().any(|&z| z > 0.0);
                });
                log_mode |= any;
            }
        }
        let z = &self.objects;
        if !log_mode {
            // Scale each `W_m` so that its largest `W_m Z_m` (a start cell's weight) is 1: the
            // correlation's terms `W_m(a) rho(o - a)` of the start cells that matter are then
            // far from underflow.
            for (k, wk) in out.iter_mut().enumerate().filter(|(k, _)| wanted(*k)) {
                let top = wk
                    .iter()
                    .zip(cells)
                    .map(|(w, &a)| w * z[k].z[a])
                    .fold(0.0, f64::max);
                let ok = top >= f64::MIN_POSITIVE && top.is_finite() && {
                    let inv = 1.0 / top;
                    wk.iter().all(|&w| (w * inv).is_finite())
                };
                if !ok {
                    log_mode = true;
                    break;
                }
                wk.iter_mut().for_each(|w| *w /= top);
            }
        }
        if log_mode {
            for (k, wk) in out.iter_mut().enumerate().filter(|(k, _)| wanted(*k)) {
                let mut max = f64::NEG_INFINITY;
                for (w, &a) in wk.iter_mut().zip(cells) {
                    let mut lp = log_base(self.v[a], self.agent_prior[a]);
                    for (j, o) in self.objects.iter().enumerate() {
                        if j != k {
                            lp += o.z[a].ln();
                        }
                    }
                    *w = lp;
                    max = max.max(lp + z[k].z[a].ln());
                }
                for w in wk.iter_mut() {
                    *w = if max == f64::NEG_INFINITY {
                        0.0
                    } else {
                        (*w - max).exp()
                    };
                }
            }
        }
        out
    }

    /// The marginal of object `m` (row-major masses), with the chosen correlation.
    ///
    /// Start cells whose posterior weight `w(a) / E` is below `1e-16 / N` are left out of the
    /// correlation: object m's marginal is `sum_a (w(a) / E) P(O_m | A_0 = a)`, so together they
    /// move it by less than 1e-16 in total variation.
    ///
    /// `only`: compute just that object's marginal (the others come back empty).
    pub fn object_masses(
        &self,
        how: Correlation,
        corr: &Correlator<D>,
        only: Option<usize>,
    ) -> Vec<Vec<f64>> {
        if self.log_mode || self.objects.iter().any(Object::rho_may_overflow) {
            return self.object_masses_log(only);
        }
        // Every weight lives in the live region: the start cells there, in index order.
        let g = self.grid;
        let n = g.len();
        let mut cells = Vec::new();
        g.for_each_run_in(&self.live_box, |r| cells.extend(r));
        let weights = self.weights_excluding(&cells, only);
        let threshold = SUPPORT_CUTOFF * self.w_total / n as f64;
        let support: Vec<usize> = cells
            .iter()
            .copied()
            .filter(|&a| self.w[a] > threshold)
            .collect();
        let region = region_of(g, &support);
        // One `W_m` at a time on the whole grid, zero outside the live region.
        let mut wm = vec![0.0; n];
        let mut out = Vec::with_capacity(weights.len());
        for (m, wk) in weights.iter().enumerate() {
            if only.is_some_and(|k| k != m) {
                out.push(Vec::new());
                continue;
            }
            for (&a, &w) in cells.iter().zip(wk) {
                wm[a] = if self.w[a] > threshold { w } else { 0.0 };
            }
            out.push(self.object_mass(m, &wm, &support, &region, how, corr));
        }
        out
    }

    /// [`Exact::object_masses`] in log space, over every possible start cell:
    /// `ln P(O_m = o) = ln pi_m(o) + LSE_a (ln W_m(a) + ln rho_m(o - a))`, normalised.
    fn object_masses_log(&self, only: Option<usize>) -> Vec<Vec<f64>> {
        let g = self.grid;
        let n = g.len();
        let base: Vec<f64> = (0..n)
            .map(|a| self.log_v(self.v[a]) + self.agent_prior[a].ln())
            .collect();
        (0..self.objects.len())
            .map(|m| {
                if only.is_some_and(|k| k != m) {
                    return Vec::new();
                }
                let starts: Vec<([usize; D], f64)> = (0..n)
                    .filter_map(|a| {
                        let mut l = base[a];
                        if l == f64::NEG_INFINITY {
                            return None;
                        }
                        for (k, o) in self.objects.iter().enumerate() {
                            if k != m {
                                l += self.log_z(o.z[a]);
                            }
                        }
                        (l > f64::NEG_INFINITY).then(|| (g.cell_inside(a).0, l))
                    })
                    .collect();
                let o = &self.objects[m];
                let mut out: Vec<f64> = (0..n)
                    .map(|c| {
                        let p = o.prior[c];
                        if p == 0.0 {
                            return f64::NEG_INFINITY;
                        }
                        let co = g.cell_inside(c).0;
                        let mut sum = LogSum::EMPTY;
                        for (ca, l) in &starts {
                            let d = std::array::from_fn(|k| co[k] as i64 - ca[k] as i64);
                            if let Some(i) = self.off.index(d) {
                                sum.add(l + o.log_rho(i));
                            }
                        }
                        p.ln() + sum.ln()
                    })
                    .collect();
                let mut total = LogSum::EMPTY;
                out.iter().for_each(|&l| total.add(l));
                let total = total.ln();
                if total.is_finite() {
                    out.iter_mut().for_each(|l| *l = (*l - total).exp());
                } else {
                    out.fill(0.0);
                }
                out
            })
            .collect()
    }

    /// `region` holds every start cell of `support`, outside which `wm` is zero.
    fn object_mass(
        &self,
        m: usize,
        wm: &[f64],
        support: &[usize],
        region: &Region<D>,
        how: Correlation,
        corr: &Correlator<D>,
    ) -> Vec<f64> {
        let o = &self.objects[m];
        let g = self.grid;
        let off = self.off;
        let n = g.len();
        let how = match how {
            Correlation::Auto => self.cheapest_correlation(o, support.len(), region, corr),
            h => h,
        };
        let mut c = vec![0.0; n];
        // The sparse and FFT correlations' rounding errors are absolute: a bound on the largest
        // term they add or subtract in a cell, and on the number of terms.
        let mut magnitude = 0.0;
        let mut terms = 0usize;
        let mut clamp = false;
        match how {
            Correlation::Direct | Correlation::Auto => {
                let rho = o.rho_all(off.len());
                let w = g.width();
                for &a in support {
                    let ac = g.cell_inside(a);
                    let wa = wm[a];
                    // The x-line of objects at `outer` meets the offsets `(0 - a_x .., outer - a)`,
                    // consecutive on the offset grid.
                    g.for_each_line(|s, outer| {
                        let mut r0 = w - 1 - ac[0];
                        for k in 1..D {
                            r0 += (outer[k] + g.extent(k) - 1 - ac[k]) * off.strides[k];
                        }
                        for (cv, &r) in c[s..s + w].iter_mut().zip(&rho[r0..r0 + w]) {
                            *cv += wa * r;
                        }
                    });
                }
            }
            Correlation::Sparse => {
                let base = o.base();
                // `wm` is zero outside `region`: the same sum without those zeros.
                let mut total = 0.0;
                g.for_each_run_in(region, |r| {
                    total = wm[r].iter().fold(total, |t, &w| t + w);
                });
                c.fill(base * total);
                magnitude = base;
                terms = o.touched.len() + 1;
                for &i in &o.touched {
                    let i = i as usize;
                    let delta = o.rho(i) - base;
                    magnitude += delta.abs();
                    if delta != 0.0 {
                        // C(o) += delta * W(o - offset), nonzero only on `region + offset`.
                        let d = off.offset(i);
                        let out = translate(g, region, d);
                        axpy_shifted_in(g, d.map(|v| -v), delta, wm, &mut c, &out);
                    }
                }
                magnitude *= total;
                clamp = true;
            }
            Correlation::Fft => {
                let rho = o.rho_all(off.len());
                magnitude = rho.iter().copied().fold(0.0, f64::max) * wm.iter().sum::<f64>();
                terms = n;
                corr.correlate(wm, &rho, &mut c);
                clamp = true;
            }
        }
        let mut total = 0.0;
        if clamp {
            // The sparse and FFT sums may round below zero.
            for (cv, &p) in c.iter_mut().zip(&o.prior) {
                *cv = cv.max(0.0) * p;
                total += *cv;
            }
        } else {
            for (cv, &p) in c.iter_mut().zip(&o.prior) {
                *cv *= p;
                total += *cv;
            }
        }
        // Cancellation: when the result is not well above the rounding of its terms (a memory
        // whose likelihood ratios span many orders, say), the direct sum of positive terms.
        let p_max = o.prior_max;
        let noise = 4.0 * f64::EPSILON * terms as f64 * magnitude * p_max;
        let clean = noise <= CANCELLATION * total; // false for NaN
        if how != Correlation::Direct && !clean {
            return self.object_mass(m, wm, support, region, Correlation::Direct, corr);
        }
        if total > 0.0 && total.is_finite() {
            c.iter_mut().for_each(|v| *v /= total);
        } else {
            // Every product underflowed: in log space.
            return self.object_masses_log(Some(m)).swap_remove(m);
        }
        c
    }

    /// The cheapest correlation for object `o`'s marginal by its operation count, from the
    /// number of start cells with weight and `region`, which holds them; the FFT only when the
    /// memory's likelihood ratios span at most [`FFT_MAX_RANGE`].
    fn cheapest_correlation(
        &self,
        o: &Object,
        starts: usize,
        region: &Region<D>,
        corr: &Correlator<D>,
    ) -> Correlation {
        let n = self.grid.len();
        let off = self.off;
        let direct = starts as f64 * n as f64;
        // Each touched offset adds `W` shifted: over the region of its support.
        let cells: usize = region.iter().map(|r| r.len()).product();
        let sparse = o.touched.len() as f64 * cells as f64;
        // Offsets no reading touched all hold the base.
        let untouched = (o.touched.len() < off.len()).then(|| o.base());
        let (lo, hi) = o
            .touched
            .iter()
            .map(|&i| o.rho(i as usize))
            .chain(untouched)
            .filter(|&r| r > 0.0)
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), r| {
                (lo.min(r), hi.max(r))
            });
        let fft = if hi <= FFT_MAX_RANGE * lo {
            corr.cost()
        } else {
            f64::INFINITY
        };
        if direct <= sparse && direct <= fft {
            Correlation::Direct
        } else if sparse <= fft {
            Correlation::Sparse
        } else {
            Correlation::Fft
        }
    }
}

/// `ln (v pi_a)` of a start cell in linear mode, from the factors' logarithms where their
/// product is below the normal range.
fn log_base(v: f64, prior: f64) -> f64 {
    let base = v * prior;
    if base < f64::MIN_POSITIVE && v > 0.0 && prior > 0.0 {
        v.ln() + prior.ln()
    } else {
        base.ln()
    }
}

/// The smallest region holding the cells `cells`.
fn region_of<const D: usize>(grid: Grid<D>, cells: &[usize]) -> Region<D> {
    let mut lo = [usize::MAX; D];
    let mut hi = [0; D];
    for &a in cells {
        let c = grid.cell_inside(a);
        for k in 0..D {
            lo[k] = lo[k].min(c[k]);
            hi[k] = hi[k].max(c[k] + 1);
        }
    }
    std::array::from_fn(|k| if lo[k] < hi[k] { lo[k]..hi[k] } else { 0..0 })
}
