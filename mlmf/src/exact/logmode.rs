//! Log space: the product `w = v pi_a prod Z` formed from logarithms, the check that rules out
//! start cells below the normal range, the move to log mode (for good) with the retry of a
//! step that linear mode cannot hold, and the log-space `Z_m`.

use haptic_core::{Grid, Result};

use super::Exact;
use super::object::{Object, staged_z};
use crate::memory::{Offsets, full_region};

impl<const D: usize> Exact<D> {
    /// `ln v` of a start cell, in either mode (a linear-mode suspect holds its logarithm).
    #[inline]
    pub(super) fn log_v(&self, va: f64) -> f64 {
        if self.log_mode || va < 0.0 {
            va
        } else {
            va.ln()
        }
    }

    /// `ln Z_m(a)` (relative to the object's constant and scale) in either mode.
    #[inline]
    pub(super) fn log_z(&self, z: f64) -> f64 {
        if self.log_mode { z } else { z.ln() }
    }

    /// [`Exact::combine`] in log space: `ln w = ln v + ln pi_a + sum ln Z`, shifted by its
    /// largest value.
    pub(super) fn combine_log(&mut self, walls: bool) -> f64 {
        let n = self.grid.len();
        self.work += n as u64 * (2 + self.objects.len() as u64);
        self.w_boxes[1] = full_region(self.grid);
        let mut max = f64::NEG_INFINITY;
        for a in 0..n {
            let va = if walls { self.v_next[a] } else { self.v[a] };
            let mut lp = self.log_v(va) + self.agent_prior[a].ln();
            if lp != f64::NEG_INFINITY {
                for o in &self.objects {
                    lp += self.log_z(staged_z(o, a));
                }
            }
            self.w_next[a] = lp;
            max = max.max(lp);
        }
        self.shift_w_next(max)
    }

    /// Turns the logarithms in `w_next` into weights relative to `max` (their largest) and
    /// returns their sum (0 when `max` is `-inf` or NaN).
    fn shift_w_next(&mut self, max: f64) -> f64 {
        if max == f64::NEG_INFINITY || max.is_nan() {
            self.w_next.fill(0.0);
            return 0.0;
        }
        let mut total = 0.0;
        for w in self.w_next.iter_mut() {
            *w = (*w - max).exp();
            total += *w;
        }
        self.w_next_scale = max;
        total
    }

    /// [`Exact::combine`] with suspect start cells (linear mode): every cell in log space, the
    /// suspects bounded from above (`Z + slack` for an imprecise `Z`, the exact logarithm for
    /// a tiny `v`) against the sum of the others; all ruled out if each is below
    /// `f64::MIN_POSITIVE` of it, else `None`.
    pub(super) fn combine_suspects(&mut self, walls: bool) -> Option<f64> {
        let n = self.grid.len();
        self.work += n as u64 * (2 + self.objects.len() as u64);
        self.w_boxes[1] = full_region(self.grid);
        let mut suspects: Vec<(usize, f64)> = Vec::new();
        let mut max = f64::NEG_INFINITY;
        for a in 0..n {
            let va = if walls { self.v_next[a] } else { self.v[a] };
            let pa = self.agent_prior[a];
            if va == 0.0 || pa == 0.0 {
                self.w_next[a] = f64::NEG_INFINITY;
                continue;
            }
            let base = self.log_v(va) + pa.ln();
            let (mut lp, mut up, mut suspect) = (base, base, va < 0.0);
            for o in &self.objects {
                let z = staged_z(o, a);
                if z.is_nan() || z == f64::INFINITY {
                    return None;
                }
                if z < o.floor() {
                    suspect = true;
                    up += (z + o.slack).ln();
                } else {
                    up += z.ln();
                }
                lp += z.ln();
            }
            if suspect {
                suspects.push((a, up));
                self.w_next[a] = f64::NEG_INFINITY;
            } else {
                self.w_next[a] = lp;
                max = max.max(lp);
            }
        }
        if max == f64::NEG_INFINITY || max.is_nan() {
            return None;
        }
        let sum: f64 = self.w_next.iter().map(|&l| (l - max).exp()).sum();
        let log_total = max + sum.ln();
        let flush = f64::MIN_POSITIVE.ln();
        // NaN counts as not negligible.
        if suspects
            .iter()
            .any(|&(_, up)| (up - log_total).partial_cmp(&flush) != Some(std::cmp::Ordering::Less))
        {
            return None;
        }
        for &(a, _) in &suspects {
            if walls {
                self.v_next[a] = 0.0;
            } else {
                self.v[a] = 0.0;
                self.live[a] = 0.0;
            }
        }
        if !walls && !suspects.is_empty() {
            self.shrink_live_box(self.live_box.clone());
        }
        Some(self.shift_w_next(max))
    }

    /// Moves to log mode (for good), keeping the posterior: `v` becomes `ln v`, and each
    /// object's `Z` is recomputed in log space from its memory (its scale and slack set to 0).
    /// Leaves `w` stale: the caller combines next.
    pub(super) fn enter_log_mode(&mut self) {
        self.log_mode = true;
        let live = self.live.iter().filter(|&&l| l != 0.0).count() as u64;
        let n = self.grid.len() as u64;
        self.work += n + self.objects.len() as u64 * (n + live * n);
        self.v.iter_mut().for_each(|v| *v = v.ln());
        for o in &mut self.objects {
            o.scale = 0.0;
            o.slack = 0.0;
            o.z_err.fill(0.0);
            o.log_prior = o.prior.iter().map(|p| p.ln()).collect();
            for a in 0..self.grid.len() {
                let z = if self.live[a] == 0.0 {
                    f64::NEG_INFINITY
                } else {
                    z_log_exact(o, self.grid, self.off, &self.foot, a)
                };
                o.z_next[a] = z;
            }
            std::mem::swap(&mut o.z, &mut o.z_next);
        }
        let full = full_region(self.grid);
        self.z_boxes.fill([full.clone(), full]);
    }

    /// Runs `step` again after moving to log mode; on error the filter is restored as it was.
    pub(super) fn retry_in_log_mode(
        &mut self,
        step: impl FnOnce(&mut Self) -> Result<()>,
    ) -> Result<()> {
        let before = self.clone();
        self.enter_log_mode();
        let r = step(self);
        if r.is_err() {
            *self = before;
        }
        r
    }
}

/// A log-sum-exp accumulated one term at a time.
#[derive(Clone, Copy)]
pub(super) struct LogSum {
    max: f64,
    sum: f64,
}

impl LogSum {
    pub(super) const EMPTY: LogSum = LogSum {
        max: f64::NEG_INFINITY,
        sum: 0.0,
    };

    #[inline]
    pub(super) fn add(&mut self, t: f64) {
        if t == f64::NEG_INFINITY {
        } else if t > self.max {
            self.sum = self.sum * (self.max - t).exp() + 1.0;
            self.max = t;
        } else {
            self.sum += (t - self.max).exp();
        }
    }

    pub(super) fn ln(self) -> f64 {
        if self.max == f64::NEG_INFINITY {
            f64::NEG_INFINITY
        } else {
            self.max + self.sum.ln()
        }
    }
}

/// `ln Z_m(a) = ln sum_o pi_m(o) rho_rel(o - a)` in log space (over `o.log_prior`), exact for
/// any magnitudes; [`z_exact`](super::object::z_exact)'s terms.
pub(super) fn z_log_exact<const D: usize>(
    o: &Object,
    grid: Grid<D>,
    off: Offsets<D>,
    foot: &[[i64; D]],
    a: usize,
) -> f64 {
    let lp = &o.log_prior;
    let c = grid.cell_inside(a);
    let mut z = LogSum::EMPTY;
    if let Some(&first) = o.hard_list.first() {
        let h = off.offset(first as usize);
        for e in foot {
            let d: [i64; D] = std::array::from_fn(|k| h[k] + e[k]);
            if let (Some(i), Some(t)) = (off.index(d), grid.offset(c, d)) {
                z.add(lp[grid.index_inside(t)] + o.log_rho(i));
            }
        }
    } else {
        let w = grid.width();
        grid.for_each_line(|s, outer| {
            let mut first = [0i64; D];
            for k in 1..D {
                first[k] = outer[k] as i64 - c[k] as i64;
            }
            first[0] = -(c[0] as i64);
            if let Some(i0) = off.index(first) {
                for (x, &l) in lp[s..s + w].iter().enumerate() {
                    z.add(l + o.log_rho(i0 + x));
                }
            }
        });
    }
    z.ln()
}
