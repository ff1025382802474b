//! The exact MLMF for deterministic motion: one trajectory of displacements `d_t`.

use haptic_core::{
    Cell, ContactSensor, Error, EvidenceSource, Grid, GridMarginal, LogLikelihood, Reading, Result,
    WallFactors, WallReadings, try_filled, try_zeroed,
};

use crate::correlate::Correlator;
use crate::kernels::{add_scaled, add_scaled_pair};
use crate::memory::{
    Counts, EntryLikelihood, Offsets, Region, fill_outside, footprint, footprint_len,
    for_each_line_in, full_region, index_shift, intersect, shifted_box, support_region,
    support_region_in, translate, zero_outside,
};

#[cfg(feature = "serde")]
mod checkpoint;

/// Relative error bound past which an incrementally updated `Z_m(a)` is recomputed exactly.
const REFRESH_RELATIVE_ERROR: f64 = 1e-11;
/// Start cells with posterior weight below this fraction of `1 / N` are skipped by the object
/// marginals' correlation.
const SUPPORT_CUTOFF: f64 = 1e-16;
/// Magnitudes outside `[1 / RESCALE, RESCALE]` trigger a rescale of `Z_m` (and its scale).
const RESCALE: f64 = 1e150;
/// In linear mode a live start cell's `v_rel` below this is not stored: the staged value holds
/// its logarithm instead (a negative number, below `ln V_FLOOR`), and the step then either
/// rules the cell out (its posterior is below `f64::MIN_POSITIVE`) or moves to log mode.
const V_FLOOR: f64 = 1e-270;
/// A linear `Z_m(a)` is trusted when it is at least this multiple (2^60) of its object's
/// underflow slack: what underflow may have dropped is then below `1e-18` of it.
const SLACK_MARGIN: f64 = (1u64 << 60) as f64;
/// ... and at least this (`2^53 f64::MIN_POSITIVE`): far enough above the subnormals to keep
/// full relative precision.
const Z_FLOOR: f64 = f64::MIN_POSITIVE * (1u64 << 53) as f64;
/// Per-axis wall factors below this (relative to the axis's largest) are multiplied in log
/// space: a product of two of them could otherwise underflow.
const WALL_FLOOR: f64 = 1e-100;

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

/// Undo record of one staged object reading.
#[derive(Clone, Debug, Default)]
struct Undo {
    active: bool,
    displacement: usize,
    counts: Counts,
    ratio: f64,
    hard_here: bool,
    hard: u32,
    log_const: f64,
    visited: usize,
    touched: usize,
    hard_list: usize,
    scale: f64,
    slack: f64,
    /// `(offset, acc, hits)` of the footprint before the change.
    footprint: Vec<(usize, f64, u32)>,
    z_swapped: bool,
}

/// One object's memory, its dense caches and its `Z_m`.
#[derive(Clone, Debug)]
struct Object {
    prior: Vec<f64>,
    /// The largest prior mass.
    prior_max: f64,
    /// Reading counts per displacement (offset grid).
    counts: Vec<Counts>,
    /// Cached per displacement: soft log-ratio, and whether it is a hard constraint.
    ratio: Vec<f64>,
    is_hard: Vec<bool>,
    /// Displacements with readings, in the order first seen (the K entries of the memory).
    visited: Vec<u32>,
    /// Per offset: sum of soft log-ratios over the displacements whose footprint covers it, and
    /// the number of hard displacements covering it.
    acc: Vec<f64>,
    hits: Vec<u32>,
    hard: u32,
    hard_list: Vec<u32>,
    /// Offsets some reading's footprint covers (the support of `rho - base`), with a flag.
    touched: Vec<u32>,
    touched_flag: Vec<bool>,
    /// `sum_soft ln g(y, 0) + sum_hard ln g(y, 1)`: the part of `ln rho` common to all offsets.
    log_const: f64,
    /// `rho_rel = rho / exp(log_const + scale)`; `z` holds `Z_m / exp(log_const + scale)`, or
    /// in log mode its logarithm `ln Z_m - log_const - scale` (`scale` is then 0).
    scale: f64,
    /// Linear mode: a bound on what underflow (terms `pi_m(o) rho_rel` below
    /// `f64::MIN_POSITIVE`) may have dropped from any `z[a]`, in the units of `z`; 0 as long
    /// as no `rho_rel` of a possible offset has fallen below `rho_floor`.
    slack: f64,
    /// `2^53 f64::MIN_POSITIVE / min_o pi_m(o > 0)`: a `rho_rel` at least this keeps every
    /// product with a prior mass far from underflow.
    rho_floor: f64,
    /// `ln prior`, filled on entering log mode (empty before): log mode's `Z` sums over it.
    log_prior: Vec<f64>,
    z: Vec<f64>,
    z_err: Vec<f64>,
    z_next: Vec<f64>,
    err_next: Vec<f64>,
    undo: Undo,
}

/// Bytes per offset-grid entry of one object: counts, ratio, hard flag, acc, hits, touched flag.
const PER_OFFSET: usize = std::mem::size_of::<Counts>() + 8 + 1 + 8 + 4 + 1;
/// Bytes per footprint entry of an object's undo record.
const UNDO_ENTRY: usize = std::mem::size_of::<(usize, f64, u32)>();

/// The `rho_floor` of an object with this prior: `Z_FLOOR` over its smallest positive mass.
fn rho_floor_of(prior: &[f64]) -> f64 {
    let p_min = prior
        .iter()
        .copied()
        .filter(|&p| p > 0.0)
        .fold(f64::INFINITY, f64::min);
    Z_FLOOR / p_min
}

impl Object {
    fn new<const D: usize>(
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

    /// `rho_rel` at an offset index.
    #[inline]
    fn rho(&self, i: usize) -> f64 {
        if self.hits[i] == self.hard {
            (self.acc[i] - self.scale).exp()
        } else {
            0.0
        }
    }

    /// `ln rho_rel` at an offset index (`-inf` where `rho` vanishes).
    #[inline]
    fn log_rho(&self, i: usize) -> f64 {
        if self.hits[i] == self.hard {
            self.acc[i] - self.scale
        } else {
            f64::NEG_INFINITY
        }
    }

    /// The smallest linear `z[a]` trusted to full precision (see [`SLACK_MARGIN`]).
    #[inline]
    fn floor(&self) -> f64 {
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
    fn any_below_floor(&self) -> bool {
        (self.hard == 0 && self.below_floor(0.0, 0))
            || self
                .touched
                .iter()
                .any(|&i| self.below_floor(self.acc[i as usize], self.hits[i as usize]))
    }

    /// `rho_rel` at offsets no reading touched.
    fn base(&self) -> f64 {
        if self.hard == 0 {
            (-self.scale).exp()
        } else {
            0.0
        }
    }

    /// `rho_rel` at every offset (`len` of them): the base, then the touched offsets.
    fn rho_all(&self, len: usize) -> Vec<f64> {
        let mut rho = vec![self.base(); len];
        for &i in &self.touched {
            rho[i as usize] = self.rho(i as usize);
        }
        rho
    }

    /// Whether some `rho_rel` is large enough that a linear correlation could overflow.
    fn rho_may_overflow(&self) -> bool {
        let big = 600.0;
        (self.hard == 0 && -self.scale > big)
            || self.touched.iter().any(|&i| {
                let i = i as usize;
                self.hits[i] == self.hard && self.acc[i] - self.scale > big
            })
    }

    fn bytes(&self) -> usize {
        self.prior.len() * 8 * 5
            + self.counts.len() * PER_OFFSET
            + (self.visited.capacity() + self.hard_list.capacity() + self.touched.capacity()) * 4
            + self.undo.footprint.capacity() * UNDO_ENTRY
    }
}

/// The exact filter over one trajectory.
#[derive(Clone, Debug)]
pub(crate) struct Exact<const D: usize> {
    grid: Grid<D>,
    off: Offsets<D>,
    sensor: ContactSensor,
    /// The footprint `B` (the sensor's Chebyshev box, clipped per axis to what a grid can hold).
    foot: Vec<[i64; D]>,
    agent_prior: Vec<f64>,
    /// Cumulative displacement `d_t`.
    d: [i64; D],
    /// `v_rel(a)`: feasibility and agent-only likelihoods, scaled by `exp(v_scale)`; in log
    /// mode `ln v_rel(a)` (`-inf` for impossible start cells). In linear mode `v` and `v_next`
    /// are kept only on the live region and are 0 outside it (the cells there are dead or have
    /// no prior mass), so that no per-step pass visits the whole grid.
    v: Vec<f64>,
    v_next: Vec<f64>,
    v_scale: f64,
    v_next_scale: f64,
    /// `v(a) * pi_a(a)`: nonzero exactly for the start cells still possible.
    live: Vec<f64>,
    /// A region outside which every start cell is impossible (`v` impossible, `w` and `live`
    /// zero): the intersection of the boxes the moves so far kept.
    feasible: Region<D>,
    /// A region holding every live start cell (linear mode's per-cell work on `Z` stays in it).
    live_box: Region<D>,
    /// Per object, the regions outside which `[z and z_err, z_next and err_next]` are zero
    /// (linear mode; log mode works on the whole grid).
    z_boxes: Vec<[Region<D>; 2]>,
    /// The regions outside which `[w, w_next]` are zero.
    w_boxes: [Region<D>; 2],
    objects: Vec<Object>,
    /// `w_rel(a) = v pi_a prod Z`, scaled by `exp(w_scale)`, and its sum.
    w: Vec<f64>,
    w_next: Vec<f64>,
    w_scale: f64,
    w_next_scale: f64,
    w_total: f64,
    walls: WallFactors<D>,
    /// Scratch: the offsets of one reading's footprint.
    deltas: Vec<usize>,
    /// Scratch: the footprint's changes to one object's `Z`.
    terms: Vec<Term<D>>,
    /// Log mode: `v` and every `z` hold logarithms, so that factors spanning more than the
    /// range of `f64` stay exact. Entered (for good) when the linear form would lose a start
    /// cell whose posterior is representable.
    log_mode: bool,
    /// Cells visited by the per-cell passes of the moves and readings so far: a deterministic
    /// measure of their cost (see [`cells_of`]).
    work: u64,
}

/// The number of cells of a region, as a count of work.
fn cells_of<const D: usize>(r: &Region<D>) -> u64 {
    r.iter().map(|x| x.len() as u64).product()
}

/// The sensor's footprint radii on a grid: `r_k = min(r, n_k - 1)` per axis (an object and the
/// agent are never further apart on a grid).
fn footprint_radii<const D: usize>(grid: Grid<D>, radius: usize) -> [i64; D] {
    grid.dims().map(|n| radius.min(n - 1) as i64)
}

impl<const D: usize> Exact<D> {
    pub fn new(
        agent_prior: &GridMarginal<D>,
        object_priors: &[GridMarginal<D>],
        sensor: ContactSensor,
    ) -> Result<Self> {
        let grid = agent_prior.grid();
        for p in object_priors {
            grid.ensure_same(&p.grid())?;
        }
        let off = Offsets::new(grid);
        // Without objects no reading touches a memory: no footprint.
        let foot = if object_priors.is_empty() {
            Vec::new()
        } else {
            footprint(footprint_radii(grid, sensor.radius()))?
        };
        let mut deltas = Vec::new();
        deltas
            .try_reserve_exact(foot.len())
            .map_err(|_| Error::OutOfMemory {
                what: "the sensor footprint",
                bytes: foot.len() as u128 * 8,
            })?;
        let mut terms = Vec::new();
        terms
            .try_reserve_exact(foot.len())
            .map_err(|_| Error::OutOfMemory {
                what: "the sensor footprint",
                bytes: foot.len() as u128 * std::mem::size_of::<Term<D>>() as u128,
            })?;
        let n = grid.len();
        let live_box = support_region(grid, agent_prior.mass());
        let mut v = vec![1.0; n];
        zero_outside(grid, &mut v, &full_region(grid), &live_box);
        let mut f = Exact {
            grid,
            off,
            sensor,
            agent_prior: agent_prior.mass().to_vec(),
            d: [0; D],
            v,
            v_next: vec![0.0; n],
            v_scale: 0.0,
            v_next_scale: 0.0,
            live: agent_prior.mass().to_vec(),
            feasible: full_region(grid),
            live_box,
            w_boxes: [full_region(grid), full_region(grid)],
            z_boxes: vec![[full_region(grid), full_region(grid)]; object_priors.len()],
            objects: object_priors
                .iter()
                .map(|p| Object::new(grid, p.mass().to_vec(), off.len(), foot.len()))
                .collect::<Result<_>>()?,
            w: vec![0.0; n],
            w_next: vec![0.0; n],
            w_scale: 0.0,
            w_next_scale: 0.0,
            w_total: 0.0,
            walls: WallFactors::new(grid),
            deltas,
            terms,
            foot,
            log_mode: false,
            work: 0,
        };
        let total = match f.combine(false) {
            Some(total) => total,
            None => {
                f.enter_log_mode();
                f.combine(false).unwrap_or(0.0)
            }
        };
        if total.is_nan() || total <= 0.0 {
            return Err(Error::EmptyPrior {
                what: "the joint prior".into(),
            });
        }
        f.commit_w(total);
        Ok(f)
    }

    pub fn num_objects(&self) -> usize {
        self.objects.len()
    }

    pub fn displacement(&self) -> [i64; D] {
        self.d
    }

    /// Number of distinct displacements in each object's memory.
    pub fn memory_entries(&self) -> Vec<usize> {
        self.objects.iter().map(|o| o.visited.len()).collect()
    }

    /// The bytes a filter on `grid` with `m` objects and a sensor of `radius` allocates up front
    /// (its memory then grows only by the lists of visited displacements, at most the offset
    /// grid): the per-cell buffers, each object's offset-grid caches, and, with objects, the
    /// footprint, its scratch offsets and each object's undo record of it.
    pub fn bytes_needed(grid: Grid<D>, m: usize, radius: usize) -> u128 {
        let n = grid.len() as u128;
        let k = Offsets::len_u128(grid);
        let foot = if m == 0 {
            0
        } else {
            footprint_len(footprint_radii(grid, radius))
        };
        let per_object = n * 8 * 5 + k * PER_OFFSET as u128 + foot * UNDO_ENTRY as u128;
        let per_foot = 8 * D as u128 + 8 + std::mem::size_of::<Term<D>>() as u128;
        n * 8 * 6 + foot * per_foot + m as u128 * per_object
    }

    /// Cells visited by the per-cell passes of the moves and readings since the last call, and
    /// resets the count.
    pub fn take_work(&mut self) -> u64 {
        std::mem::take(&mut self.work)
    }

    pub fn memory_bytes(&self) -> usize {
        let n = self.grid.len();
        let extents: usize = self.grid.dims().iter().sum();
        8 * (n * 5 + extents)
            + self.foot.capacity() * 8 * D
            + self.deltas.capacity() * 8
            + self.terms.capacity() * std::mem::size_of::<Term<D>>()
            + self.objects.iter().map(Object::bytes).sum::<usize>()
    }

    /// `ln P(data)`.
    pub fn log_evidence(&self) -> f64 {
        self.v_scale
            + self
                .objects
                .iter()
                .map(|o| o.log_const + o.scale)
                .sum::<f64>()
            + self.w_scale
            + self.w_total.ln()
    }

    /// Computes `w_next = v' pi_a prod Z'` (with `v'` = `v_next` when `walls`, and `z_next` for
    /// each object with a staged reading) and returns its sum; redoes the product in log space
    /// when a product of positive factors leaves the normal range and the sum is below 1 (the
    /// lost products could then hold a representable posterior), so that only a true zero
    /// reports zero evidence.
    ///
    /// In linear mode a live start cell whose `v'` is held as a logarithm (below [`V_FLOOR`])
    /// or whose `Z'_m` is below its object's trusted floor is *suspect*: if every suspect cell's
    /// posterior is provably below `f64::MIN_POSITIVE` they are ruled out (what a flush of
    /// unrepresentable masses does), otherwise `None`: the step needs log mode.
    fn combine(&mut self, walls: bool) -> Option<f64> {
        self.w_next_scale = 0.0;
        if self
            .objects
            .iter()
            .any(|o| o.log_const == f64::NEG_INFINITY)
        {
            return Some(0.0);
        }
        if self.log_mode {
            return Some(self.combine_log(walls));
        }
        let v = if walls { &self.v_next } else { &self.v };
        // `v pi_a` vanishes outside the live region: `w_next` is zero there (and the total
        // the same sum without those zeros).
        let (g, lb) = (self.grid, &self.live_box);
        self.work += cells_of(lb) * (1 + self.objects.len() as u64);
        zero_outside(g, &mut self.w_next, &self.w_boxes[1], lb);
        self.w_boxes[1] = lb.clone();
        let (mut total, mut lost, mut suspect) = (0.0, false, false);
        let (w_next, prior, objects) = (&mut self.w_next, &self.agent_prior, &self.objects);
        g.for_each_run_in(lb, |r| {
            for a in r {
                let va = v[a];
                let mut p = va * prior[a];
                if p != 0.0 {
                    suspect |= va < 0.0;
                    for o in objects {
                        let z = staged_z(o, a);
                        suspect |= !(o.floor() <= z && z < f64::INFINITY);
                        p *= z;
                    }
                    lost |= p < f64::MIN_POSITIVE;
                }
                w_next[a] = p;
                total += p;
            }
        });
        if suspect {
            return self.combine_suspects(walls);
        }
        if total.is_finite() && (!lost || total >= 1.0) {
            return Some(total);
        }
        Some(self.combine_log(walls))
    }

    /// `ln v` of a start cell, in either mode (a linear-mode suspect holds its logarithm).
    #[inline]
    fn log_v(&self, va: f64) -> f64 {
        if self.log_mode || va < 0.0 {
            va
        } else {
            va.ln()
        }
    }

    /// `ln Z_m(a)` (relative to the object's constant and scale) in either mode.
    #[inline]
    fn log_z(&self, z: f64) -> f64 {
        if self.log_mode { z } else { z.ln() }
    }

    /// [`Exact::combine`] in log space: `ln w = ln v + ln pi_a + sum ln Z`, shifted by its
    /// largest value.
    fn combine_log(&mut self, walls: bool) -> f64 {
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
    fn combine_suspects(&mut self, walls: bool) -> Option<f64> {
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
    fn enter_log_mode(&mut self) {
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

    fn commit_w(&mut self, total: f64) {
        std::mem::swap(&mut self.w, &mut self.w_next);
        self.w_boxes.swap(0, 1);
        self.w_scale = self.w_next_scale;
        self.w_total = total;
    }

    /// The measured move: `d <- d + delta`; start cells whose trajectory leaves the grid drop.
    pub fn predict(&mut self, delta: [i64; D]) -> Result<()> {
        let zero = Error::ZeroEvidence {
            during: EvidenceSource::Motion,
        };
        let mut nd = [0i64; D];
        for k in 0..D {
            match self.d[k].checked_add(delta[k]) {
                Some(v) => nd[k] = v,
                None => return Err(zero),
            }
        }
        if self.off.index(nd).is_none() {
            return Err(zero);
        }
        let g = self.grid;
        let inside = shifted_box(g, nd);
        self.work += cells_of(&self.live_box);
        // `w` is zero outside the live region: the same sum over fewer zeros.
        let mut kept = 0.0;
        g.for_each_run_in(&intersect(&inside, &self.live_box), |r| {
            kept += self.w[r].iter().sum::<f64>();
        });
        if kept.is_nan() || kept <= 0.0 {
            return Err(zero);
        }
        // Every start cell outside the box becomes impossible; outside the feasible region
        // they already are (in linear mode, outside the live region too: `v`, `w` and `live`
        // are zero there).
        let (impossible, dirty) = if self.log_mode {
            (f64::NEG_INFINITY, self.feasible.clone())
        } else {
            (0.0, self.live_box.clone())
        };
        self.work += 3 * cells_of(&dirty);
        fill_outside(g, &mut self.v, &dirty, &inside, impossible);
        fill_outside(g, &mut self.w, &dirty, &inside, 0.0);
        fill_outside(g, &mut self.live, &dirty, &inside, 0.0);
        self.feasible = intersect(&self.feasible, &inside);
        self.w_total = kept;
        if kept < 1.0 / RESCALE {
            // What is left may be far below the normal range: renormalise (`w` is zero outside
            // its region).
            let w = &mut self.w;
            g.for_each_run_in(&self.w_boxes[0], |r| {
                w[r].iter_mut().for_each(|w| *w /= kept)
            });
            self.w_scale += kept.ln();
            self.w_total = 1.0;
        }
        self.shrink_live_box(intersect(&self.live_box, &inside));
        self.d = nd;
        self.rescale_v();
        Ok(())
    }

    /// The region of the per-cell passes on `v` and `v_next`: the live region in linear mode
    /// (they are zero outside it), the whole grid in log mode.
    fn v_region(&self) -> Region<D> {
        if self.log_mode {
            full_region(self.grid)
        } else {
            self.live_box.clone()
        }
    }

    /// Makes the live region the smallest box holding the live start cells inside `within` (a
    /// region holding all of them). In linear mode `v` and `v_next` are cleared on the cells it
    /// loses, which are dead or have no prior mass: outside the live region both stay zero.
    fn shrink_live_box(&mut self, within: Region<D>) {
        let g = self.grid;
        self.work += 3 * cells_of(&self.live_box);
        let new = support_region_in(g, &self.live, &within);
        if !self.log_mode {
            zero_outside(g, &mut self.v, &self.live_box, &new);
            zero_outside(g, &mut self.v_next, &self.live_box, &new);
        }
        self.live_box = new;
    }

    /// Keeps `v` in range by moving a factor into its scale (linear mode; `v` lives in the
    /// live region).
    fn rescale_v(&mut self) {
        if self.log_mode {
            return;
        }
        let (g, region) = (self.grid, self.live_box.clone());
        self.work += cells_of(&region);
        let mut max = 0.0f64;
        g.for_each_run_in(&region, |r| {
            max = self.v[r].iter().copied().fold(max, f64::max);
        });
        if max > 0.0 && !(1.0 / RESCALE..=RESCALE).contains(&max) {
            let v = &mut self.v;
            g.for_each_run_in(&region, |r| v[r].iter_mut().for_each(|v| *v /= max));
            self.v_scale += max.ln();
            // `w` (still `v pi_a prod Z` in the old units) keeps its value.
            self.w_scale -= max.ln();
        }
    }

    /// Fills `v_next` with `v(a) * walls(a + d)` for the separable wall factors in `self.walls`.
    fn stage_walls(&mut self, walls: &WallReadings<D>) {
        let g = self.grid;
        // The factors' logarithms first: whether some are too small to multiply linearly.
        self.sensor.wall_log_factors(g, walls, &mut self.walls);
        let tiny = WALL_FLOOR.ln();
        let spread = (0..D).any(|k| {
            let axis = self.walls.axis(k);
            let m = axis.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            axis.iter().any(|&l| l > f64::NEG_INFINITY && l - m < tiny)
        });
        if self.log_mode || spread {
            return self.stage_walls_logs();
        }
        // Scaled per axis, in log space: tiny wall probabilities must not underflow.
        let log_scale = self.sensor.scaled_wall_factors(g, walls, &mut self.walls);
        let d = self.d;
        let inside = shifted_box(g, d);
        // Linear mode: `v` and `v_next` live in the live region (which the shifted box holds).
        let region = self.live_box.clone();
        self.work += cells_of(&region);
        let rx = region[0].clone();
        let x = intersect(&inside, &region)[0].clone();
        let (v, vn, f, live) = (&self.v, &mut self.v_next, &self.walls, &self.live);
        let fx = f.axis(0);
        for_each_line_in(g, &region, |s, outer| {
            let line = &mut vn[s..s + rx.end];
            if x.is_empty() || !(1..D).all(|k| inside[k].contains(&outer[k])) {
                line[rx.clone()].fill(0.0);
                return;
            }
            let mut outer_factor = 1.0;
            for k in 1..D {
                outer_factor *= f.axis(k)[(outer[k] as i64 + d[k]) as usize];
            }
            line[rx.start..x.start].fill(0.0);
            line[x.end..].fill(0.0);
            let tx = (x.start as i64 + d[0]) as usize;
            for (j, ((o, &vv), &fv)) in line[x.clone()]
                .iter_mut()
                .zip(&v[s + x.start..s + x.end])
                .zip(&fx[tx..tx + x.len()])
                .enumerate()
            {
                let p = vv * outer_factor * fv;
                *o = p;
                if p < V_FLOOR && vv > 0.0 && outer_factor > 0.0 && fv > 0.0 {
                    // Each factor is normal: their product's logarithm is exact.
                    *o = if live[s + x.start + j] == 0.0 {
                        0.0
                    } else {
                        vv.ln() + outer_factor.ln() + fv.ln()
                    };
                }
            }
        });
        self.v_next_scale = self.v_scale + log_scale;
        self.rescale_v_next();
    }

    /// [`Exact::stage_walls`] from the log factors in `self.walls`: in log mode `v_next` is
    /// `v + ln walls`; in linear mode each product is formed in log space (shifted by the
    /// axes' largest factors) and kept linear unless it falls below [`V_FLOOR`].
    fn stage_walls_logs(&mut self) {
        let g = self.grid;
        let d = self.d;
        let inside = shifted_box(g, d);
        let log_mode = self.log_mode;
        let mut shift = [0.0; D];
        if !log_mode {
            for (k, m) in shift.iter_mut().enumerate() {
                let top = self
                    .walls
                    .axis(k)
                    .iter()
                    .copied()
                    .fold(f64::NEG_INFINITY, f64::max);
                *m = if top.is_finite() { top } else { 0.0 };
            }
        }
        let zero = if log_mode { f64::NEG_INFINITY } else { 0.0 };
        let region = self.v_region();
        self.work += cells_of(&region);
        let rx = region[0].clone();
        let x = intersect(&inside, &region)[0].clone();
        let (v, vn, f, live) = (&self.v, &mut self.v_next, &self.walls, &self.live);
        let fx = f.axis(0);
        for_each_line_in(g, &region, |s, outer| {
            let line = &mut vn[s..s + rx.end];
            if x.is_empty() || !(1..D).all(|k| inside[k].contains(&outer[k])) {
                line[rx.clone()].fill(zero);
                return;
            }
            let mut outer_log = 0.0;
            for k in 1..D {
                outer_log += f.axis(k)[(outer[k] as i64 + d[k]) as usize] - shift[k];
            }
            line[rx.start..x.start].fill(zero);
            line[x.end..].fill(zero);
            let tx = (x.start as i64 + d[0]) as usize;
            for (j, ((o, &vv), &fv)) in line[x.clone()]
                .iter_mut()
                .zip(&v[s + x.start..s + x.end])
                .zip(&fx[tx..tx + x.len()])
                .enumerate()
            {
                let l = outer_log + fv - shift[0];
                *o = if log_mode {
                    vv + l
                } else if vv == 0.0 || l == f64::NEG_INFINITY || live[s + x.start + j] == 0.0 {
                    0.0
                } else {
                    let lp = vv.ln() + l;
                    if lp < V_FLOOR.ln() { lp } else { lp.exp() }
                };
            }
        });
        self.v_next_scale = self.v_scale + shift.iter().sum::<f64>();
        self.rescale_v_next();
    }

    /// Keeps `v_next` in range by moving a factor into its scale (linear mode; logarithms of
    /// tiny values, negative, are shifted, and values falling below [`V_FLOOR`] become them).
    fn rescale_v_next(&mut self) {
        if self.log_mode {
            return;
        }
        // `v_next` lives in the live region.
        let (g, region) = (self.grid, self.live_box.clone());
        self.work += cells_of(&region);
        let mut max = 0.0f64;
        g.for_each_run_in(&region, |r| {
            max = self.v_next[r].iter().copied().fold(max, f64::max);
        });
        if max > 0.0 && !(1.0 / RESCALE..=RESCALE).contains(&max) {
            let ln_max = max.ln();
            let floor = V_FLOOR.ln();
            let vn = &mut self.v_next;
            g.for_each_run_in(&region, |r| {
                vn[r].iter_mut().for_each(|v| {
                    if *v > 0.0 {
                        let scaled = *v / max;
                        *v = if scaled < V_FLOOR {
                            v.ln() - ln_max
                        } else {
                            scaled
                        };
                    } else if *v < 0.0 {
                        let l = *v - ln_max;
                        *v = if l < floor { l } else { l.exp() };
                    }
                })
            });
            self.v_next_scale += ln_max;
        }
    }

    /// An agent-only log-likelihood (a known-map feature, say), evaluated at the agent's cell.
    pub fn update_agent<L>(&mut self, model: &L) -> Result<()>
    where
        L: LogLikelihood<Cell<D>> + ?Sized,
    {
        if self.try_update_agent(model)? {
            return Ok(());
        }
        self.retry_in_log_mode(|f| f.try_update_agent(model).map(|_| ()))
    }

    /// Runs `step` again after moving to log mode; on error the filter is restored as it was.
    fn retry_in_log_mode(&mut self, step: impl FnOnce(&mut Self) -> Result<()>) -> Result<()> {
        let before = self.clone();
        self.enter_log_mode();
        let r = step(self);
        if r.is_err() {
            *self = before;
        }
        r
    }

    /// [`Exact::update_agent`] in the current mode: `Ok(false)` (nothing changed) when linear
    /// mode cannot hold the result.
    fn try_update_agent<L>(&mut self, model: &L) -> Result<bool>
    where
        L: LogLikelihood<Cell<D>> + ?Sized,
    {
        let g = self.grid;
        let d = self.d;
        let log_mode = self.log_mode;
        let dead = if log_mode { f64::NEG_INFINITY } else { 0.0 };
        // v' (a) = v(a) * exp(l(a + d) - max), over the start cells still possible: the
        // log-likelihoods first, line by line over the start cells whose agent cell `a + d` is
        // on the grid (`-inf` elsewhere), then weighed in place. Only the region of `v` is
        // visited (in linear mode `v` and `v_next` are zero outside it).
        let inside = shifted_box(g, d);
        let region = self.v_region();
        self.work += 3 * cells_of(&region);
        let rx = region[0].clone();
        let x = intersect(&inside, &region)[0].clone();
        let (v, vn) = (&self.v, &mut self.v_next);
        for_each_line_in(g, &region, |s, outer| {
            let line = &mut vn[s..s + rx.end];
            if x.is_empty() || !(1..D).all(|k| inside[k].contains(&outer[k])) {
                line[rx.clone()].fill(f64::NEG_INFINITY);
                return;
            }
            line[rx.start..x.start].fill(f64::NEG_INFINITY);
            line[x.end..].fill(f64::NEG_INFINITY);
            let mut agent = Cell::at(std::array::from_fn(|k| (outer[k] as i64 + d[k]) as usize));
            for (ax, (l, &va)) in x
                .clone()
                .zip(line[x.clone()].iter_mut().zip(&v[s + x.start..]))
            {
                *l = if va == dead {
                    f64::NEG_INFINITY
                } else {
                    agent.0[0] = (ax as i64 + d[0]) as usize;
                    model.log_likelihood(&agent)
                };
            }
        });
        let mass = if log_mode { &self.live } else { &self.v };
        let (mut max, mut failed) = (f64::NEG_INFINITY, None);
        g.for_each_run_in(&region, |r| {
            if failed.is_some() {
                return;
            }
            let start = r.start;
            match haptic_core::logspace::max_log_likelihood(&mass[r.clone()], &self.v_next[r]) {
                Ok(m) => max = max.max(m),
                // No mass on this run.
                Err(Error::ZeroEvidence { .. }) => {}
                // Name the agent's cell, not the start cell: only start cells inside the
                // shifted box were asked, so `a + d` is on the grid.
                Err(Error::InvalidLikelihood { index, value }) => {
                    failed = Some(Error::InvalidLikelihood {
                        index: ((start + index) as isize + index_shift(g.strides(), d)) as usize,
                        value,
                    })
                }
                Err(e) => failed = Some(e),
            }
        });
        if let Some(e) = failed {
            return Err(e);
        }
        if max == f64::NEG_INFINITY {
            return Err(Error::ZeroEvidence {
                during: EvidenceSource::Measurement,
            });
        }
        // Log-likelihoods near `f64::MAX` can push the log scale past it: the evidence is then
        // no number, and the marginals would be NaN.
        if !(self.v_scale + max).is_finite() {
            return Err(Error::InvalidParameter {
                name: "log-likelihood",
                reason: format!(
                    "a largest value of {max} on top of the evidence so far ({}) overflows",
                    self.v_scale
                ),
            });
        }
        let (vn, v, live) = (&mut self.v_next, &self.v, &self.live);
        if log_mode {
            for (l, &va) in vn.iter_mut().zip(v) {
                *l += va;
            }
            self.v_next_scale = self.v_scale;
        } else {
            g.for_each_run_in(&region, |r| {
                let (vn, v, live) = (&mut vn[r.clone()], &v[r.clone()], &live[r]);
                for ((l, &va), &live) in vn.iter_mut().zip(v).zip(live) {
                    *l = if va == 0.0 || *l == f64::NEG_INFINITY {
                        0.0
                    } else {
                        let e = *l - max;
                        let p = va * e.exp();
                        if p >= V_FLOOR {
                            p
                        } else if live == 0.0 {
                            0.0
                        } else {
                            // Kept as the product's logarithm (negative): see `V_FLOOR`.
                            va.ln() + e
                        }
                    };
                }
            });
            self.v_next_scale = self.v_scale + max;
        }
        self.rescale_v_next();
        let Some(total) = self.combine(true) else {
            return Ok(false);
        };
        if !(total > 0.0 && total.is_finite()) {
            return Err(Error::ZeroEvidence {
                during: EvidenceSource::Measurement,
            });
        }
        self.commit_v();
        self.commit_w(total);
        Ok(true)
    }

    fn commit_v(&mut self) {
        std::mem::swap(&mut self.v, &mut self.v_next);
        self.v_scale = self.v_next_scale;
        let log_mode = self.log_mode;
        // Outside the live region `live` is zero and stays so.
        let region = self.live_box.clone();
        self.work += cells_of(&region);
        let (live, v, prior) = (&mut self.live, &self.v, &self.agent_prior);
        self.grid.for_each_run_in(&region, |r| {
            let (live, v, prior) = (&mut live[r.clone()], &v[r.clone()], &prior[r]);
            for ((l, &v), &p) in live.iter_mut().zip(v).zip(prior) {
                *l = if !log_mode {
                    v * p
                } else if v == f64::NEG_INFINITY {
                    0.0
                } else {
                    p
                };
            }
        });
        self.shrink_live_box(region);
    }

    /// A reading: walls (agent-only) and one contact entry per object.
    pub fn update(&mut self, reading: &Reading<D>) -> Result<()> {
        reading.ensure_objects(self.objects.len())?;
        if reading.is_empty() {
            return Ok(());
        }
        if self.try_update(reading)? {
            return Ok(());
        }
        self.retry_in_log_mode(|f| f.try_update(reading).map(|_| ()))
    }

    /// [`Exact::update`] in the current mode: `Ok(false)` (nothing changed) when linear mode
    /// cannot hold the result.
    fn try_update(&mut self, reading: &Reading<D>) -> Result<bool> {
        let walls = !reading.walls.is_empty();
        if walls {
            self.stage_walls(&reading.walls);
        }
        let di = self
            .off
            .index(self.d)
            .expect("the displacement of a live filter lies on the offset grid");
        for (m, y) in reading.contacts.iter().enumerate() {
            if let Some(y) = *y {
                self.stage_object(m, y, di);
            }
        }
        let total = self.combine(walls);
        if !total.is_some_and(|t| t > 0.0 && t.is_finite()) {
            for o in &mut self.objects {
                undo(o);
            }
            return match total {
                None => Ok(false),
                Some(_) => Err(Error::ZeroEvidence {
                    during: EvidenceSource::Measurement,
                }),
            };
        }
        let total = total.unwrap_or_default();
        for (o, boxes) in self.objects.iter_mut().zip(&mut self.z_boxes) {
            if o.undo.z_swapped {
                std::mem::swap(&mut o.z, &mut o.z_next);
                std::mem::swap(&mut o.z_err, &mut o.err_next);
                boxes.swap(0, 1);
            }
            o.undo.active = false;
            o.undo.z_swapped = false;
        }
        if walls {
            self.commit_v();
        }
        self.commit_w(total);
        Ok(true)
    }

    #[allow(clippy::needless_range_loop)] // indexes several per-cell arrays at once
    /// Adds reading `y` of object `m` at displacement index `di` to its memory (with an undo
    /// record) and computes the tentative `Z_m` into `z_next`.
    fn stage_object(&mut self, m: usize, y: bool, di: usize) {
        let (pd, pf) = (self.sensor.p_detect(), self.sensor.p_false());
        let off = self.off;
        let grid = self.grid;
        let foot = &self.foot;
        let live = &self.live;
        let deltas = &mut self.deltas;
        let terms = &mut self.terms;
        let work = &mut self.work;
        let o = &mut self.objects[m];
        let c0 = o.counts[di];
        let old = EntryLikelihood::of(c0, pd, pf);
        o.undo = Undo {
            active: true,
            displacement: di,
            counts: c0,
            ratio: o.ratio[di],
            hard_here: o.is_hard[di],
            hard: o.hard,
            log_const: o.log_const,
            visited: o.visited.len(),
            touched: o.touched.len(),
            hard_list: o.hard_list.len(),
            scale: o.scale,
            slack: o.slack,
            footprint: std::mem::take(&mut o.undo.footprint),
            z_swapped: true,
        };
        o.undo.footprint.clear();
        let mut c1 = c0;
        if y {
            c1.ones += 1;
        } else {
            c1.zeros += 1;
        }
        if c0 == Counts::default() {
            o.visited.push(di as u32);
        }
        o.counts[di] = c1;
        let new = EntryLikelihood::of(c1, pd, pf);
        o.log_const = o.log_const - old.constant() + new.constant();
        if new.constant() == f64::NEG_INFINITY {
            o.log_const = f64::NEG_INFINITY;
        }
        let became_hard = !old.is_hard() && new.is_hard();
        o.ratio[di] = new.log_ratio();
        o.is_hard[di] = new.is_hard();
        if became_hard {
            o.hard += 1;
            o.hard_list.push(di as u32);
        }
        // The footprint d + B on the offset grid: recompute its caches from the memory.
        let dd = off.offset(di);
        deltas.clear();
        for e in foot {
            if let Some(i) = off.index(std::array::from_fn(|k| dd[k] + e[k])) {
                deltas.push(i);
            }
        }
        let old_hard = o.undo.hard;
        let mut underflow = o.slack > 0.0;
        for &i in deltas.iter() {
            o.undo.footprint.push((i, o.acc[i], o.hits[i]));
            let s = off.offset(i);
            let (mut acc, mut hits) = (0.0, 0u32);
            for e in foot {
                if let Some(j) = off.index(std::array::from_fn(|k| s[k] - e[k])) {
                    if o.is_hard[j] {
                        hits += 1;
                    } else {
                        acc += o.ratio[j];
                    }
                }
            }
            o.acc[i] = acc;
            o.hits[i] = hits;
            underflow |= o.below_floor(acc, hits);
            if !o.touched_flag[i] {
                o.touched_flag[i] = true;
                o.touched.push(i as u32);
            }
        }
        // Tentative Z.
        let n = grid.len();
        let boxes = &mut self.z_boxes[m];
        if self.log_mode {
            // From scratch in log space, over the start cells still possible.
            for a in 0..n {
                *work += 1;
                let z = if live[a] == 0.0 {
                    f64::NEG_INFINITY
                } else {
                    *work += exact_cost(o, foot.len(), n);
                    z_log_exact(o, grid, off, foot, a)
                };
                o.z_next[a] = z;
            }
            // Log space keeps no error bounds: `Z` is recomputed exactly.
            o.err_next.fill(0.0);
            boxes[1] = full_region(grid);
            return;
        }
        // Dead start cells keep `Z = 0`, so all the per-cell work stays in the live region:
        // clear what the buffers held outside it.
        let lb = &self.live_box;
        *work += 2 * cells_of(lb) + deltas.len() as u64 * foot.len() as u64;
        zero_outside(grid, &mut o.z_next, &boxes[1], lb);
        zero_outside(grid, &mut o.err_next, &boxes[1], lb);
        boxes[1] = lb.clone();
        // Once some `rho_rel` may underflow, every term of a step (the footprint's changes,
        // or a recomputation of up to `N` terms) may drop a `pi rho_rel` below the normal
        // range.
        if underflow {
            o.slack += (n + deltas.len() + 1) as f64 * f64::MIN_POSITIVE;
        }
        // The largest live `Z`, for the rescaling below.
        let mut max = 0.0f64;
        if became_hard {
            // Only offsets inside this footprint can survive: recompute exactly.
            grid.for_each_run_in(lb, |r| o.z_next[r].fill(0.0));
            *work += cells_of(lb) * (2 + deltas.len() as u64);
            for &i in deltas.iter() {
                let rho = o.rho(i);
                if rho != 0.0 {
                    axpy_shifted_in(grid, off.offset(i), rho, &o.prior, &mut o.z_next, lb);
                }
            }
            let bound = 4.0 * deltas.len() as f64 * f64::EPSILON;
            grid.for_each_run_in(lb, |r| {
                for (e, z) in o.err_next[r.clone()].iter_mut().zip(&o.z_next[r]) {
                    *e = bound * z;
                }
            });
            max = zero_dead_and_max(grid, lb, live, &mut o.z_next, &mut o.err_next);
        } else {
            // The footprint's changes, each a shifted copy of the prior on the part of the live
            // region it reaches.
            terms.clear();
            for (k, &i) in deltas.iter().enumerate() {
                let (_, acc_old, hits_old) = o.undo.footprint[k];
                let rho_old = if hits_old == old_hard {
                    (acc_old - o.scale).exp()
                } else {
                    0.0
                };
                let delta = o.rho(i) - rho_old;
                if delta != 0.0 {
                    let off_i = off.offset(i);
                    terms.push(Term {
                        region: intersect(&shifted_box(grid, off_i), lb),
                        shift: index_shift(grid.strides(), off_i),
                        dz: delta,
                        de: 2.0 * f64::EPSILON * delta.abs(),
                    });
                }
            }
            // One line of the live region at a time, while it is in cache: each cell gets
            // the changes in the footprint's order, then its refresh check, then the clearing
            // of dead cells.
            *work += cells_of(lb) * (3 + terms.len() as u64);
            let xs = lb[0].clone();
            for_each_line_in(grid, lb, |line, outer| {
                let run = line + xs.start..line + xs.end;
                o.z_next[run.clone()].copy_from_slice(&o.z[run.clone()]);
                o.err_next[run.clone()].copy_from_slice(&o.z_err[run.clone()]);
                for t in terms.iter() {
                    if t.region[0].is_empty() || !(1..D).all(|k| t.region[k].contains(&outer[k])) {
                        continue;
                    }
                    let cells = line + t.region[0].start..line + t.region[0].end;
                    let s0 = (cells.start as isize + t.shift) as usize;
                    let src = &o.prior[s0..s0 + cells.len()];
                    add_scaled_pair(
                        &mut o.z_next[cells.clone()],
                        &mut o.err_next[cells],
                        src,
                        t.dz,
                        t.de,
                    );
                }
                for a in run.clone() {
                    if live[a] == 0.0 {
                        continue;
                    }
                    o.err_next[a] += 2.0 * f64::EPSILON * o.z_next[a].abs();
                    if o.z_next[a] < 0.0 || o.err_next[a] > REFRESH_RELATIVE_ERROR * o.z_next[a] {
                        *work += exact_cost(o, foot.len(), n);
                        (o.z_next[a], o.err_next[a]) = z_exact(o, grid, off, foot, a);
                    }
                }
                max = max.max(zero_dead_and_max_run(
                    &live[run.clone()],
                    &mut o.z_next[run.clone()],
                    &mut o.err_next[run],
                ));
            });
        }
        // Keep the magnitudes of Z in range by moving a factor into the object's scale.
        if max > 0.0 && !(1.0 / RESCALE..=RESCALE).contains(&max) {
            *work += cells_of(lb);
            let mut lost = false;
            grid.for_each_run_in(lb, |r| {
                for z in o.z_next[r.clone()].iter_mut() {
                    let scaled = *z / max;
                    lost |= *z > 0.0 && scaled < Z_FLOOR;
                    *z = scaled;
                }
                o.err_next[r].iter_mut().for_each(|e| *e /= max);
            });
            o.scale += max.ln();
            // A larger scale shrinks every `rho_rel`: some may now fall below the floor.
            lost |= max > 1.0 && o.slack == 0.0 && o.any_below_floor();
            if o.slack > 0.0 && max < 1.0 {
                // What underflow dropped grows with `1 / max` in the new units: recompute the
                // live cells from the memory instead, which drops at most `N` terms below the
                // normal range.
                grid.for_each_run_in(lb, |r| {
                    for a in r {
                        if live[a] != 0.0 {
                            *work += exact_cost(o, foot.len(), n);
                            (o.z_next[a], o.err_next[a]) = z_exact(o, grid, off, foot, a);
                        }
                    }
                });
                o.slack = (n + 1) as f64 * f64::MIN_POSITIVE;
            } else if o.slack > 0.0 || lost {
                o.slack = o.slack / max + (n + 1) as f64 * f64::MIN_POSITIVE;
            }
        }
    }
}

/// Object `o`'s `Z(a)` with its staged reading, if any.
#[inline]
fn staged_z(o: &Object, a: usize) -> f64 {
    if o.undo.z_swapped {
        o.z_next[a]
    } else {
        o.z[a]
    }
}

/// A log-sum-exp accumulated one term at a time.
#[derive(Clone, Copy)]
struct LogSum {
    max: f64,
    sum: f64,
}

impl LogSum {
    const EMPTY: LogSum = LogSum {
        max: f64::NEG_INFINITY,
        sum: 0.0,
    };

    #[inline]
    fn add(&mut self, t: f64) {
        if t == f64::NEG_INFINITY {
        } else if t > self.max {
            self.sum = self.sum * (self.max - t).exp() + 1.0;
            self.max = t;
        } else {
            self.sum += (t - self.max).exp();
        }
    }

    fn ln(self) -> f64 {
        if self.max == f64::NEG_INFINITY {
            f64::NEG_INFINITY
        } else {
            self.max + self.sum.ln()
        }
    }
}

/// `ln Z_m(a) = ln sum_o pi_m(o) rho_rel(o - a)` in log space (over `o.log_prior`), exact for
/// any magnitudes; [`z_exact`]'s terms.
fn z_log_exact<const D: usize>(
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

/// One change of a reading's footprint to an object's `Z`: `z += dz pi(a + shift)` and
/// `err += de pi(a + shift)` on the start cells `a` of `region`.
#[derive(Clone, Debug)]
struct Term<const D: usize> {
    region: Region<D>,
    shift: isize,
    dz: f64,
    de: f64,
}

/// Start cells already ruled out never come back: their `Z` (and its error bound) is kept at
/// zero, so that only live cells steer the rescaling. Returns the largest `Z` of the run.
#[inline]
fn zero_dead_and_max_run(live: &[f64], z: &mut [f64], err: &mut [f64]) -> f64 {
    let mut max = 0.0f64;
    for ((z, e), &l) in z.iter_mut().zip(err.iter_mut()).zip(live) {
        if l == 0.0 {
            *z = 0.0;
            *e = 0.0;
        }
        max = max.max(*z);
    }
    max
}

/// [`zero_dead_and_max_run`] over a region.
fn zero_dead_and_max<const D: usize>(
    grid: Grid<D>,
    region: &Region<D>,
    live: &[f64],
    z: &mut [f64],
    err: &mut [f64],
) -> f64 {
    let mut max = 0.0f64;
    grid.for_each_run_in(region, |r| {
        let m = zero_dead_and_max_run(&live[r.clone()], &mut z[r.clone()], &mut err[r]);
        max = max.max(m);
    });
    max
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

/// `out[a] += alpha * src[a + delta]` for every cell `a` of `region` with `a + delta` on the
/// grid.
fn axpy_shifted_in<const D: usize>(
    grid: Grid<D>,
    delta: [i64; D],
    alpha: f64,
    src: &[f64],
    out: &mut [f64],
    region: &Region<D>,
) {
    let shift = index_shift(grid.strides(), delta);
    grid.for_each_run_in(&intersect(&shifted_box(grid, delta), region), |a| {
        let s = (a.start as isize + shift) as usize;
        add_scaled(&mut out[a.clone()], &src[s..s + a.len()], alpha);
    });
}

/// `Z_m(a) = sum_o pi_m(o) rho_rel(o - a)`, summed from scratch (all terms non-negative), and a
/// bound on its rounding error.
///
/// The terms are summed in nested runs (each x-line, then each xy-plane, then the whole), so
/// that the error of the sum of positive terms is below `(n_0 + n_1 + n_2) u` of it (`u` the
/// unit roundoff, `n_k` the extents of the summed box), not `N u`: a bound that grew with the
/// number of cells would reach the refresh threshold on large grids, and every refreshed value
/// would be refreshed again at every step.
fn z_exact<const D: usize>(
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

/// The terms [`z_exact`] (or [`z_log_exact`]) sums: the footprint's under a hard constraint,
/// every cell's otherwise.
fn exact_cost(o: &Object, foot: usize, n: usize) -> u64 {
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
fn undo(o: &mut Object) {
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
                    let mut lp = (self.v[a] * self.agent_prior[a]).ln();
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
            Correlation::Auto => {
                let direct = support.len() as f64 * n as f64;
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::Grid3;

    #[test]
    fn the_footprint_is_budgeted_and_only_built_for_objects() {
        let g = Grid3::new(6, 5, 4).unwrap();
        let foot = |r| footprint_len(footprint_radii(g, r));
        assert_eq!(foot(1), 27);
        // Clipped per axis to what the grid holds: 11 x 9 x 7.
        assert_eq!(foot(100), 693);
        let (small, big) = (Exact::bytes_needed(g, 2, 1), Exact::bytes_needed(g, 2, 100));
        let per_entry = (8 * 3 + 8 + std::mem::size_of::<Term<3>>() + 2 * UNDO_ENTRY) as u128;
        assert_eq!(big - small, (693 - 27) * per_entry);
        assert_eq!(Exact::bytes_needed(g, 0, 1), Exact::bytes_needed(g, 0, 100));
        let u = GridMarginal::uniform(g);
        let sensor = ContactSensor::perfect(100);
        let none = Exact::new(&u, &[], sensor).unwrap();
        assert!(none.foot.is_empty() && none.deltas.capacity() == 0);
        let two = Exact::new(&u, &[u.clone(), u.clone()], sensor).unwrap();
        assert_eq!(two.foot.len(), 693);
        assert!(two.memory_bytes() as u128 <= big + 4096);
        assert!(two.memory_bytes() as u128 >= big - 4096);
    }

    /// Per-cell work stays in regions: every live start cell lies in the live region, the
    /// buffers hold zeros (and impossible start cells) outside theirs, and the incremental `Z`
    /// agree with a recomputation from the memory at every live start cell, while moves and
    /// wall readings shrink the live set.
    #[test]
    fn regions_hold_every_live_start_cell_and_zeros_outside() {
        let g = haptic_core::Grid2::new(9, 7).unwrap();
        let agent = GridMarginal::uniform_box(g, Cell::at([0, 0]), Cell::at([7, 5])).unwrap();
        let u = GridMarginal::uniform(g);
        let sensor = ContactSensor::new(1, 0.9, 0.05).unwrap();
        let mut f = Exact::new(&agent, &[u.clone(), u], sensor).unwrap();
        let within = |r: &Region<2>, a: usize| {
            let c = g.cell_inside(a);
            (0..2).all(|k| r[k].contains(&c[k]))
        };
        // Each cycle of moves returns to the start; the walk reaches x + 3 and y + 2.
        let moves = [
            [1, 0],
            [1, 1],
            [0, 1],
            [-1, 0],
            [2, 0],
            [0, -1],
            [-3, 0],
            [0, -1],
        ];
        for (t, mv) in moves.iter().cycle().take(40).enumerate() {
            f.predict(*mv).unwrap();
            let mut walls = WallReadings::NONE;
            if t % 4 == 1 {
                walls.set(haptic_core::Wall::X_MAX, Some(false));
            }
            f.update(&Reading {
                contacts: vec![Some(t % 3 == 0), Some(t % 5 == 1)],
                walls,
            })
            .unwrap();
            assert!(!f.log_mode);
            for a in 0..g.len() {
                if f.live[a] != 0.0 {
                    assert!(within(&f.live_box, a), "step {t}: live {a} outside");
                }
                if !within(&f.feasible, a) {
                    assert_eq!((f.v[a], f.w[a], f.live[a]), (0.0, 0.0, 0.0), "step {t}");
                }
                if f.w[a] != 0.0 || f.w_next[a] != 0.0 {
                    let b = if f.w[a] != 0.0 { 0 } else { 1 };
                    assert!(within(&f.w_boxes[b], a), "step {t}: w at {a}");
                }
                for (o, boxes) in f.objects.iter().zip(&f.z_boxes) {
                    if o.z[a] != 0.0 || o.z_err[a] != 0.0 {
                        assert!(within(&boxes[0], a), "step {t}: z at {a}");
                    }
                    if o.z_next[a] != 0.0 || o.err_next[a] != 0.0 {
                        assert!(within(&boxes[1], a), "step {t}: z_next at {a}");
                    }
                    if f.live[a] != 0.0 {
                        let (z, _) = z_exact(o, g, f.off, &f.foot, a);
                        assert!(close(o.z[a], z, 1e-9), "step {t} at {a}: {} vs {z}", o.z[a]);
                    }
                }
            }
        }
        // The moves kept only starts with x <= 5 and y <= 4 of the prior's 8 x 6.
        assert_eq!(f.live_box, [0..6, 0..5]);
        let total: f64 = f.agent_mass().iter().sum();
        assert!((total - 1.0).abs() < 1e-12);
    }

    fn corridor(n: usize) -> Grid<2> {
        haptic_core::Grid2::new(n, 1).unwrap()
    }

    fn mass(g: Grid<2>, w: Vec<f64>) -> GridMarginal<2> {
        GridMarginal::from_weights(g, w).unwrap()
    }

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs().max(f64::MIN_POSITIVE)
    }

    /// Two objects whose evidence about the start cell cancels: object 0's `Z` spans `e^758`
    /// over the start cells and object 1's `e^-379`, so no single scale per object holds them,
    /// yet the posterior is `[pf / pd, 1]` (normalised), about `[2.3e-165, 1]`.
    #[test]
    fn opposing_objects_beyond_one_scale_are_exact_in_log_mode() {
        let g = corridor(2);
        let (pd, pf) = (1.6840942122573299e-12, 3.9475811236998625e-177);
        let sensor = ContactSensor::new(0, pd, pf).unwrap();
        let objects = [mass(g, vec![0.0, 1.0]), mass(g, vec![1.0, 0.0])];
        let mut f = Exact::new(&GridMarginal::uniform(g), &objects, sensor).unwrap();
        f.update(&Reading::contacts(vec![Some(true), None]))
            .unwrap();
        assert!(!f.log_mode, "one reading fits the linear form");
        f.update(&Reading::contacts(vec![Some(true), Some(true)]))
            .unwrap();
        assert!(f.log_mode);
        // Start 0: pf (step 0) * pf pd (step 1); start 1: pd * pd pf.
        let ratio = pf / pd;
        let m = f.agent_mass();
        assert!(close(m[0], ratio / (1.0 + ratio), 1e-12), "{m:?}");
        assert!(close(m[1], 1.0 / (1.0 + ratio), 1e-12), "{m:?}");
        let evidence = 0.5f64.ln() + pd.ln() + pf.ln() + (pd + pf).ln();
        assert!(
            close(f.log_evidence(), evidence, 1e-13),
            "{}",
            f.log_evidence()
        );
        // The object marginals keep their one-cell priors, by every correlation.
        let corr = Correlator::new(g);
        for how in [Correlation::Auto, Correlation::Direct, Correlation::Sparse] {
            let o = f.object_masses(how, &corr, None);
            assert_eq!(o, vec![vec![0.0, 1.0], vec![1.0, 0.0]], "{how:?}");
        }
    }

    /// A wall reading of probability `p` at the left end of a 3-cell corridor, then a move of 2
    /// that only the leftmost start survives: `P(data) = p / 2 / 3`, the agent surely at the
    /// right end. With `p = 1e-200` the linear form holds it (and the move's rescale of `v`
    /// keeps the evidence); with `p = 1e-300` the start cell's `v` falls below the linear floor
    /// while its posterior (`~7e-301`) is representable: log mode.
    #[test]
    fn a_tiny_wall_likelihood_survives_a_move_that_keeps_only_it() {
        let g = corridor(3);
        for (p, log_mode) in [(1e-200, false), (1e-300, true)] {
            let sensor = ContactSensor::new(0, p, 0.5).unwrap();
            let mut f = Exact::new(&GridMarginal::uniform(g), &[], sensor).unwrap();
            let mut walls = WallReadings::NONE;
            walls.set(haptic_core::Wall::X_MIN, Some(true)); // touching at x = 0: p, else 0.5
            walls.set(haptic_core::Wall::X_MAX, Some(false)); // 1 - p at x = 2, else 0.5
            f.update(&Reading::of_walls(walls)).unwrap();
            assert_eq!(f.log_mode, log_mode, "p = {p:e}");
            f.predict([2, 0]).unwrap();
            assert_eq!(f.agent_mass(), vec![0.0, 0.0, 1.0], "p = {p:e}");
            let evidence = p.ln() + 0.5f64.ln() - 3f64.ln();
            assert!(
                close(f.log_evidence(), evidence, 1e-13),
                "p = {p:e}: {} vs {evidence}",
                f.log_evidence()
            );
        }
    }

    /// The same with the tiny factor from an agent-only log-likelihood: `-700` at the left
    /// end, below the linear floor, the start cell's posterior `e^-700 / 2` representable.
    #[test]
    fn a_tiny_agent_likelihood_survives_a_move_that_keeps_only_it() {
        let g = corridor(3);
        let mut f = Exact::new(&GridMarginal::uniform(g), &[], ContactSensor::perfect(0)).unwrap();
        f.update_agent(&|c: &Cell<2>| if c.x() == 0 { -700.0 } else { 0.0 })
            .unwrap();
        assert!(f.log_mode);
        assert!(close(f.agent_mass()[0], (-700f64).exp() / 2.0, 1e-12));
        f.predict([2, 0]).unwrap();
        assert_eq!(f.agent_mass(), vec![0.0, 0.0, 1.0]);
        assert!(close(f.log_evidence(), -700.0 - 3f64.ln(), 1e-13));
    }

    /// The smallest subnormal as `p_detect`, exact on the linear path: one object surely at
    /// the left end of a 3-cell corridor, a contact reading (`5e-324` there, `1e-300`
    /// elsewhere), then a move of 2 that only the left start survives: `P(data) = 5e-324 / 3`.
    #[test]
    fn the_smallest_subnormal_p_detect_is_exact() {
        let g = corridor(3);
        let sensor = ContactSensor::new(0, 5e-324, 1e-300).unwrap();
        let object = mass(g, vec![1.0, 0.0, 0.0]);
        let mut f = Exact::new(&GridMarginal::uniform(g), &[object], sensor).unwrap();
        f.update(&Reading::contacts(vec![Some(true)])).unwrap();
        assert!(!f.log_mode);
        // Start 0 weighs 5e-324 against 1e-300 for each of the others.
        let ratio = 5e-324f64.ln() - 1e-300f64.ln();
        assert!(
            close(f.agent_mass()[0], ratio.exp() / 2.0, 1e-12),
            "{:?}",
            f.agent_mass()
        );
        f.predict([2, 0]).unwrap();
        assert_eq!(f.agent_mass(), vec![0.0, 0.0, 1.0]);
        let evidence = 5e-324f64.ln() - 3f64.ln();
        assert!(
            close(f.log_evidence(), evidence, 1e-13),
            "{}",
            f.log_evidence()
        );
    }

    /// A start cell whose posterior is below the normal range is ruled out (as a flush of
    /// unrepresentable masses does), without leaving linear mode: `e^-800` against 1.
    #[test]
    fn an_unrepresentable_start_cell_is_ruled_out_in_linear_mode() {
        let g = corridor(3);
        let mut f = Exact::new(&GridMarginal::uniform(g), &[], ContactSensor::perfect(0)).unwrap();
        f.update_agent(&|c: &Cell<2>| match c.x() {
            0 => -800.0,
            1 => -720.0,
            _ => 0.0,
        })
        .unwrap();
        assert!(!f.log_mode);
        assert_eq!(f.live[0], 0.0);
        assert_eq!(f.live[1], 0.0);
        assert!(close(f.log_evidence(), -(3f64.ln()), 1e-15));
        // Which the move then shows: nothing is left where only those starts could go.
        let err = f.predict([2, 0]).unwrap_err();
        assert!(matches!(err, Error::ZeroEvidence { .. }), "{err:?}");
    }

    /// A hard contradiction that linear mode cannot tell from underflow (every `Z` is 0): the
    /// log-space retry finds it true, reports it, and leaves the filter as it was (linear).
    #[test]
    fn a_true_contradiction_after_the_log_retry_leaves_the_filter_unchanged() {
        let g = corridor(3);
        let agent = mass(g, vec![0.0, 0.5, 0.5]);
        let object = mass(g, vec![1.0, 0.0, 0.0]);
        let mut f = Exact::new(&agent, &[object], ContactSensor::perfect(0)).unwrap();
        let (before, ev) = (f.agent_mass(), f.log_evidence());
        let err = f.update(&Reading::contacts(vec![Some(true)])).unwrap_err();
        assert!(matches!(err, Error::ZeroEvidence { .. }), "{err:?}");
        assert!(!f.log_mode);
        assert_eq!(f.agent_mass(), before);
        assert_eq!(f.log_evidence(), ev);
        assert_eq!(f.objects[0].visited.len(), 0);
        assert_eq!(f.objects[0].z, vec![1.0; 3]);
    }

    /// The sparse correlation's cancellation: `W` sits where `rho` is `e^-122` of the memory's
    /// base, so `base sum W - (nearly all of it)` is rounding noise; the direct sum replaces it.
    /// The object's prior holds one cell: its marginal is that cell.
    #[test]
    fn sparse_cancellation_falls_back_to_the_direct_sum() {
        let g = corridor(2);
        let sensor = ContactSensor::new(0, 8.57687971518653e-309, 1.8122554614247458e-255).unwrap();
        let agent = mass(g, vec![0.9040378319139066, 0.09596216808609347]);
        let mut f = Exact::new(&agent, &[mass(g, vec![0.0, 1.0])], sensor).unwrap();
        let walls = |w: [bool; 4]| WallReadings::from_flat(&w.map(Some)).unwrap();
        let steps = [
            (Some(false), walls([true, false, true, true])),
            (Some(false), WallReadings::NONE),
            (Some(true), walls([true; 4])),
            (Some(false), WallReadings::NONE),
        ];
        for (c, w) in steps {
            f.update(&Reading {
                contacts: vec![c],
                walls: w,
            })
            .unwrap();
        }
        let corr = Correlator::new(g);
        for how in [Correlation::Sparse, Correlation::Fft, Correlation::Auto] {
            assert_eq!(
                f.object_masses(how, &corr, None),
                vec![vec![0.0, 1.0]],
                "{how:?}"
            );
        }
    }

    /// A sensor whose footprint covers the whole grid says nothing about where the object is:
    /// its marginal stays its prior, even when the start cell's weight (`~1e-214`) times the
    /// memory's ratios (`~1e-107`) would underflow unless the weights are scaled first.
    #[test]
    fn object_marginals_scale_their_weights_before_correlating() {
        let g = haptic_core::Grid3::new(1, 2, 2).unwrap();
        let agent = GridMarginal::from_weights(g, vec![0.0, 0.27, 0.52, 0.21]).unwrap();
        let prior = vec![0.0, 0.33, 0.26, 0.41];
        let object = GridMarginal::from_weights(g, prior.clone()).unwrap();
        let sensor =
            ContactSensor::new(1, 2.2250738585072014e-308, 4.974642524998127e-255).unwrap();
        let mut f = Exact::new(&agent, &[object], sensor).unwrap();
        let b = |v: i8| match v {
            0 => Some(false),
            1 => Some(true),
            _ => None,
        };
        let steps: [([i64; 3], i8, [i8; 6]); 5] = [
            ([0, 0, 0], 1, [1, 1, 2, 2, 0, 1]),
            ([0, 1, 0], 0, [1, 1, 2, 0, 0, 1]),
            ([0, 0, 0], 2, [2; 6]),
            ([0, 0, 0], 1, [1, 1, 0, 1, 2, 2]),
            ([0, 0, 0], 2, [1, 2, 0, 2, 0, 1]),
        ];
        let corr = Correlator::new(g);
        for (mv, c, w) in steps {
            f.predict(mv).unwrap();
            let walls = WallReadings::from_flat(&w.map(b)).unwrap();
            f.update(&Reading {
                contacts: vec![b(c)],
                walls,
            })
            .unwrap();
            for how in [Correlation::Direct, Correlation::Sparse, Correlation::Fft] {
                let o = &f.object_masses(how, &corr, None)[0];
                for (x, p) in o.iter().zip(&prior) {
                    assert!((x - p).abs() < 1e-13, "{how:?}: {o:?}");
                }
            }
        }
    }

    /// A long history of negative readings (the agent sweeping a 6-cell corridor) drives some
    /// `rho_rel` below the floor and rescales `Z` down many times: the live `Z` are then
    /// recomputed instead of the underflow slack growing with each rescale, so the filter stays
    /// in linear mode. `P(data) = (1/6) (1/6) sum_o 0.1^n_o 0.95^(T - n_o)`, `n_o` the visits
    /// of cell `o` (only the start at the left end survives the sweeps).
    #[test]
    fn a_long_negative_history_stays_linear_and_exact() {
        let g = corridor(6);
        let sensor = ContactSensor::new(0, 0.9, 0.05).unwrap();
        let u = GridMarginal::uniform(g);
        let mut f = Exact::new(&u, std::slice::from_ref(&u), sensor).unwrap();
        let (mut x, mut visits, steps) = (0i64, [0u64; 6], 20_000);
        for k in 0..steps {
            let dx = if (k / 5) % 2 == 0 { 1 } else { -1 };
            f.predict([dx, 0]).unwrap();
            f.update(&Reading::contacts(vec![Some(false)])).unwrap();
            x += dx;
            visits[x as usize] += 1;
        }
        assert!(!f.log_mode);
        let terms: Vec<f64> = visits
            .iter()
            .map(|&n| n as f64 * 0.1f64.ln() + (steps - n) as f64 * 0.95f64.ln())
            .collect();
        let evidence = haptic_core::logspace::log_sum_exp(&terms) - 2.0 * 6f64.ln();
        assert!(
            close(f.log_evidence(), evidence, 1e-10),
            "{} vs {evidence}",
            f.log_evidence()
        );
    }
}
