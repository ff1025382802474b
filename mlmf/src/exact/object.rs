//! One object's memory of likelihood functions, its dense caches on the offset grid, and its
//! `Z_m(a) = sum_o pi_m(o) rho_m(o - a)` in linear space: the exact sum from the memory with its
//! rounding-error bound, and the undo record of a staged reading.

use haptic_core::{ContactSensor, Error, Grid, Result, try_filled, try_zeroed};

use crate::memory::{Counts, EntryLikelihood, Offsets};

/// A linear `Z_m(a)` is trusted when it is at least this multiple (2^60) of its object's
/// underflow slack: what underflow may have dropped is then below `1e-18` of it.
const SLACK_MARGIN: f64 = (1u64 << 60) as f64;
/// ... and at least this (`2^53 f64::MIN_POSITIVE`): far enough above the subnormals to keep
/// full relative precision.
pub(super) const Z_FLOOR: f64 = f64::MIN_POSITIVE * (1u64 << 53) as f64;

/// Undo record of one staged object reading.
#[derive(Clone, Debug, Default)]
pub(super) struct Undo {
    pub(super) active: bool,
    pub(super) displacement: usize,
    pub(super) counts: Counts,
    pub(super) ratio: f64,
    pub(super) hard_here: bool,
    pub(super) hard: u32,
    pub(super) log_const: f64,
    pub(super) visited: usize,
    pub(super) touched: usize,
    pub(super) hard_list: usize,
    pub(super) scale: f64,
    pub(super) slack: f64,
    /// `(offset, acc, hits)` of the footprint before the change.
    pub(super) footprint: Vec<(usize, f64, u32)>,
    pub(super) z_swapped: bool,
}

/// One object's memory, its dense caches and its `Z_m`.
#[derive(Clone, Debug)]
pub(super) struct Object {
    pub(super) prior: Vec<f64>,
    /// The largest prior mass.
    pub(super) prior_max: f64,
    /// Reading counts per displacement (offset grid).
    pub(super) counts: Vec<Counts>,
    /// Cached per displacement: soft log-ratio, and whether it is a hard constraint.
    pub(super) ratio: Vec<f64>,
    pub(super) is_hard: Vec<bool>,
    /// Displacements with readings, in the order first seen (the K entries of the memory).
    pub(super) visited: Vec<u32>,
    /// Per offset: sum of soft log-ratios over the displacements whose footprint covers it, and
    /// the number of hard displacements covering it.
    pub(super) acc: Vec<f64>,
    pub(super) hits: Vec<u32>,
    pub(super) hard: u32,
    pub(super) hard_list: Vec<u32>,
    /// Offsets some reading's footprint covers (the support of `rho - base`), with a flag.
    pub(super) touched: Vec<u32>,
    pub(super) touched_flag: Vec<bool>,
    /// `sum_soft ln g(y, 0) + sum_hard ln g(y, 1)`: the part of `ln rho` common to all offsets.
    pub(super) log_const: f64,
    /// `rho_rel = rho / exp(log_const + scale)`; `z` holds `Z_m / exp(log_const + scale)`, or
    /// in log mode its logarithm `ln Z_m - log_const - scale` (`scale` is then 0).
    pub(super) scale: f64,
    /// Linear mode: a bound on what underflow (terms `pi_m(o) rho_rel` below
    /// `f64::MIN_POSITIVE`) may have dropped from any `z[a]`, in the units of `z`; 0 as long
    /// as no `rho_rel` of a possible offset has fallen below `rho_floor`.
    pub(super) slack: f64,
    /// `2^53 f64::MIN_POSITIVE / min_o pi_m(o > 0)`: a `rho_rel` at least this keeps every
    /// product with a prior mass far from underflow.
    pub(super) rho_floor: f64,
    /// `ln prior`, filled on entering log mode (empty before): log mode's `Z` sums over it.
    pub(super) log_prior: Vec<f64>,
    pub(super) z: Vec<f64>,
    pub(super) z_err: Vec<f64>,
    pub(super) z_next: Vec<f64>,
    pub(super) err_next: Vec<f64>,
    pub(super) undo: Undo,
}

/// Bytes per offset-grid entry of one object: counts, ratio, hard flag, acc, hits, touched flag.
pub(super) const PER_OFFSET: usize = std::mem::size_of::<Counts>() + 8 + 1 + 8 + 4 + 1;
/// Bytes per footprint entry of an object's undo record.
pub(super) const UNDO_ENTRY: usize = std::mem::size_of::<(usize, f64, u32)>();

/// The `rho_floor` of an object with this prior: `Z_FLOOR` over its smallest positive mass.
pub(super) fn rho_floor_of(prior: &[f64]) -> f64 {
    let p_min = prior
        .iter()
        .copied()
        .filter(|&p| p > 0.0)
        .fold(f64::INFINITY, f64::min);
    Z_FLOOR / p_min
}

impl Object {
    pub(super) fn new<const D: usize>(
        grid: Grid<D>,
        prior: Vec<f64>,
        offsets: usize,
        footprint: usize,
    ) -> Result<Self> {
        let n = prior.len();
        // Summed as `Z` is recomputed, with the same error bound.
        let total = nested_sum(grid, &prior);
        let rho_floor = rho_floor_of(&prior);
        let k = offsets;
        let what = "an object's memory";
        let mut undo_footprint = Vec::new();
        undo_footprint
            .try_reserve_exact(footprint)
            .map_err(|_| Error::OutOfMemory {
                what,
                bytes: footprint as u128 * UNDO_ENTRY as u128,
            })?;
        Ok(Object {
            prior_max: prior.iter().copied().fold(0.0, f64::max),
            prior,
            counts: try_filled(k, Counts::default(), what)?,
            ratio: try_zeroed(k, what)?,
            is_hard: try_filled(k, false, what)?,
            visited: Vec::new(),
            acc: try_zeroed(k, what)?,
            hits: try_filled(k, 0u32, what)?,
            hard: 0,
            hard_list: Vec::new(),
            touched: Vec::new(),
            touched_flag: try_filled(k, false, what)?,
            log_const: 0.0,
            scale: 0.0,
            // `rho_rel` starts at 1 everywhere.
            slack: if rho_floor > 1.0 {
                (n + 1) as f64 * f64::MIN_POSITIVE
            } else {
                0.0
            },
            rho_floor,
            log_prior: Vec::new(),
            z: try_filled(n, total, what)?,
            z_err: try_filled(n, nested_sum_error(grid.dims()) * total, what)?,
            z_next: try_zeroed(n, what)?,
            err_next: try_zeroed(n, what)?,
            undo: Undo {
                footprint: undo_footprint,
                ..Undo::default()
            },
        })
    }

    /// Records reading `y` at displacement index `di` in the memory (with an undo record of
    /// everything it changes) and recomputes the caches of its footprint `d + B` on the offset
    /// grid, whose offsets it leaves in `deltas`. Returns whether the entry became a hard
    /// constraint, and whether some `rho_rel` may now underflow.
    pub(super) fn record<const D: usize>(
        &mut self,
        y: bool,
        di: usize,
        sensor: ContactSensor,
        off: Offsets<D>,
        foot: &[[i64; D]],
        deltas: &mut Vec<usize>,
    ) -> (bool, bool) {
        let (pd, pf) = (sensor.p_detect(), sensor.p_false());
        let c0 = self.counts[di];
        let old = EntryLikelihood::of(c0, pd, pf);
        self.undo = Undo {
            active: true,
            displacement: di,
            counts: c0,
            ratio: self.ratio[di],
            hard_here: self.is_hard[di],
            hard: self.hard,
            log_const: self.log_const,
            visited: self.visited.len(),
            touched: self.touched.len(),
            hard_list: self.hard_list.len(),
            scale: self.scale,
            slack: self.slack,
            footprint: std::mem::take(&mut self.undo.footprint),
            z_swapped: true,
        };
        self.undo.footprint.clear();
        let mut c1 = c0;
        if y {
            c1.ones += 1;
        } else {
            c1.zeros += 1;
        }
        if c0 == Counts::default() {
            self.visited.push(di as u32);
        }
        self.counts[di] = c1;
        let new = EntryLikelihood::of(c1, pd, pf);
        self.log_const = self.log_const - old.constant() + new.constant();
        if new.constant() == f64::NEG_INFINITY {
            self.log_const = f64::NEG_INFINITY;
        }
        let became_hard = !old.is_hard() && new.is_hard();
        self.ratio[di] = new.log_ratio();
        self.is_hard[di] = new.is_hard();
        if became_hard {
            self.hard += 1;
            self.hard_list.push(di as u32);
        }
        // The footprint d + B on the offset grid: recompute its caches from the memory.
        let dd = off.offset(di);
        deltas.clear();
        for e in foot {
            if let Some(i) = off.index(std::array::from_fn(|k| dd[k] + e[k])) {
                deltas.push(i);
            }
        }
        let mut underflow = self.slack > 0.0;
        for &i in deltas.iter() {
            self.undo.footprint.push((i, self.acc[i], self.hits[i]));
            let s = off.offset(i);
            let (mut acc, mut hits) = (0.0, 0u32);
            for e in foot {
                if let Some(j) = off.index(std::array::from_fn(|k| s[k] - e[k])) {
                    if self.is_hard[j] {
                        hits += 1;
                    } else {
                        acc += self.ratio[j];
                    }
                }
            }
            self.acc[i] = acc;
            self.hits[i] = hits;
            underflow |= self.below_floor(acc, hits);
            if !self.touched_flag[i] {
                self.touched_flag[i] = true;
                self.touched.push(i as u32);
            }
        }
        (became_hard, underflow)
    }

    /// `rho_rel` at an offset index.
    #[inline]
    pub(super) fn rho(&self, i: usize) -> f64 {
        if self.hits[i] == self.hard {
            (self.acc[i] - self.scale).exp()
        } else {
            0.0
        }
    }

    /// `ln rho_rel` at an offset index (`-inf` where `rho` vanishes).
    #[inline]
    pub(super) fn log_rho(&self, i: usize) -> f64 {
        if self.hits[i] == self.hard {
            self.acc[i] - self.scale
        } else {
            f64::NEG_INFINITY
        }
    }

    /// The smallest linear `z[a]` trusted to full precision (see [`SLACK_MARGIN`]).
    #[inline]
    pub(super) fn floor(&self) -> f64 {
        (self.slack * SLACK_MARGIN).max(Z_FLOOR)
    }

    /// Whether `ln rho_rel` at a possible offset (an `acc` that is finite and counts every
    /// hard constraint) is below `ln rho_floor`, so that its products may underflow.
    #[inline]
    fn below_floor(&self, acc: f64, hits: u32) -> bool {
        hits == self.hard && acc > f64::NEG_INFINITY && acc - self.scale < self.rho_floor.ln()
    }

    /// Whether some possible offset's `rho_rel` is below `rho_floor` (a scan of the touched
    /// offsets and the base).
    pub(super) fn any_below_floor(&self) -> bool {
        (self.hard == 0 && self.below_floor(0.0, 0))
            || self
                .touched
                .iter()
                .any(|&i| self.below_floor(self.acc[i as usize], self.hits[i as usize]))
    }

    /// `rho_rel` at offsets no reading touched.
    pub(super) fn base(&self) -> f64 {
        if self.hard == 0 {
            (-self.scale).exp()
        } else {
            0.0
        }
    }

    /// `rho_rel` at every offset (`len` of them): the base, then the touched offsets.
    pub(super) fn rho_all(&self, len: usize) -> Vec<f64> {
        let mut rho = vec![self.base(); len];
        for &i in &self.touched {
            rho[i as usize] = self.rho(i as usize);
        }
        rho
    }

    /// Whether some `rho_rel` is large enough that a linear correlation could overflow.
    pub(super) fn rho_may_overflow(&self) -> bool {
        let big = 600.0;
        (self.hard == 0 && -self.scale > big)
            || self.touched.iter().any(|&i| {
                let i = i as usize;
                self.hits[i] == self.hard && self.acc[i] - self.scale > big
            })
    }

    pub(super) fn bytes(&self) -> usize {
        self.prior.len() * 8 * 5
            + self.counts.len() * PER_OFFSET
            + (self.visited.capacity() + self.hard_list.capacity() + self.touched.capacity()) * 4
            + self.undo.footprint.capacity() * UNDO_ENTRY
    }
}

/// Object `o`'s `Z(a)` with its staged reading, if any.
#[inline]
pub(super) fn staged_z(o: &Object, a: usize) -> f64 {
    if o.undo.z_swapped {
        o.z_next[a]
    } else {
        o.z[a]
    }
}

/// `Z_m(a) = sum_o pi_m(o) rho_rel(o - a)`, summed from scratch (all terms non-negative), and a
/// bound on its rounding error.
///
/// The terms are summed in nested runs (each x-line, then each xy-plane, then the whole), so
/// that the error of the sum of positive terms is below `(n_0 + n_1 + n_2) u` of it (`u` the
/// unit roundoff, `n_k` the extents of the summed box), not `N u`: a bound that grew with the
/// number of cells would reach the refresh threshold on large grids, and every refreshed value
/// would be refreshed again at every step.
pub(super) fn z_exact<const D: usize>(
    o: &Object,
    grid: Grid<D>,
    off: Offsets<D>,
    foot: &[[i64; D]],
    a: usize,
) -> (f64, f64) {
    let c = grid.cell_inside(a);
    if let Some(&first) = o.hard_list.first() {
        let (mut z, mut plane, mut line) = (0.0, 0.0, 0.0);
        // Every surviving offset lies in the footprint of each hard displacement. The footprint
        // is a box stored x fastest: its runs along x, then its planes, are summed apart.
        let h = off.offset(first as usize);
        let side: [usize; D] = std::array::from_fn(|k| (2 * -foot[0][k] + 1) as usize);
        let plane_len = side[0] * if D > 1 { side[1] } else { 1 };
        for (j, e) in foot.iter().enumerate() {
            let d: [i64; D] = std::array::from_fn(|k| h[k] + e[k]);
            if let (Some(i), Some(t)) = (off.index(d), grid.offset(c, d)) {
                line += o.prior[grid.index_inside(t)] * o.rho(i);
            }
            if (j + 1) % side[0] == 0 {
                plane += line;
                line = 0.0;
                if (j + 1) % plane_len == 0 {
                    z += plane;
                    plane = 0.0;
                }
            }
        }
        (z, nested_sum_error(side) * z)
    } else {
        // Offsets `o - a` of the cells of one x-line are consecutive on the offset grid.
        let w = grid.width();
        let z = sum_lines(grid, |s, outer| {
            let mut first = [0i64; D];
            for k in 1..D {
                first[k] = outer[k] as i64 - c[k] as i64;
            }
            first[0] = -(c[0] as i64);
            let i0 = off
                .index(first)
                .expect("offsets between cells lie on the offset grid");
            let mut line = 0.0;
            for (x, &p) in o.prior[s..s + w].iter().enumerate() {
                if p != 0.0 {
                    line += p * o.rho(i0 + x);
                }
            }
            line
        });
        (z, nested_sum_error(grid.dims()) * z)
    }
}

/// The terms [`z_exact`] (or [`z_log_exact`](super::logmode::z_log_exact)) sums: the
/// footprint's under a hard constraint, every cell's otherwise.
pub(super) fn exact_cost(o: &Object, foot: usize, n: usize) -> u64 {
    (if o.hard_list.is_empty() { n } else { foot }) as u64
}

/// The relative rounding-error bound of a sum of non-negative terms `p rho` over a box of
/// extents `side`, summed in nested runs as [`z_exact`] does: `n - 1` additions along each
/// axis, each within `u = f64::EPSILON / 2` of its exact value, plus the rounding of each
/// product and of `rho` (an `exp`, within one ulp): below `(sum_k n_k + 2) f64::EPSILON`.
fn nested_sum_error<const D: usize>(side: [usize; D]) -> f64 {
    (side.iter().sum::<usize>() + 2) as f64 * f64::EPSILON
}

/// The sum of a per-cell buffer in the nested runs of [`z_exact`] (lines, then planes), whose
/// relative error is below [`nested_sum_error`] of the grid.
fn nested_sum<const D: usize>(grid: Grid<D>, values: &[f64]) -> f64 {
    let w = grid.width();
    sum_lines(grid, |s, _| values[s..s + w].iter().sum::<f64>())
}

/// `sum` of `line(start, outer)` over the grid's x-lines (see [`Grid::for_each_line`]) in
/// nested runs: each xy-plane's lines, then the planes.
fn sum_lines<const D: usize>(grid: Grid<D>, mut line: impl FnMut(usize, [usize; D]) -> f64) -> f64 {
    let (mut total, mut plane) = (0.0, 0.0);
    let mut layer = usize::MAX;
    grid.for_each_line(|s, outer| {
        if D > 2 && outer[2] != layer {
            total += plane;
            plane = 0.0;
            layer = outer[2];
        }
        plane += line(s, outer);
    });
    total + plane
}

/// Reverts a staged reading (no-op when none is staged).
pub(super) fn undo(o: &mut Object) {
    if !o.undo.active {
        return;
    }
    let u = &mut o.undo;
    let di = u.displacement;
    o.counts[di] = u.counts;
    o.ratio[di] = u.ratio;
    o.is_hard[di] = u.hard_here;
    o.hard = u.hard;
    o.log_const = u.log_const;
    o.scale = u.scale;
    o.slack = u.slack;
    o.visited.truncate(u.visited);
    o.hard_list.truncate(u.hard_list);
    for &i in &o.touched[u.touched..] {
        o.touched_flag[i as usize] = false;
    }
    o.touched.truncate(u.touched);
    for &(i, acc, hits) in &u.footprint {
        o.acc[i] = acc;
        o.hits[i] = hits;
    }
    u.active = false;
    u.z_swapped = false;
}
