//! The exact MLMF for deterministic motion: one trajectory of displacements `d_t`.
//!
//! [`Exact`] holds the agent's factors `v` (feasibility and agent-only likelihoods), the live
//! start cells, one [`Object`] per object (its memory and `Z_m`) and the product
//! `w = v pi_a prod Z`. Its parts:
//! - `object`: one object's memory, its caches and its linear `Z_m`;
//! - `motion`: the measured move;
//! - `commanded`: known maps and commanded moves (the split of the start cells by the
//!   displacement a move realises);
//! - `agent`: agent-only likelihoods on `v` (walls, known-map features);
//! - `update`: readings, staged then committed or undone;
//! - `logmode`: the log-space forms and the move to log mode;
//! - `marginals`: the agent and object marginals;
//! - `checkpoint` (feature `serde`): saving and restoring the state.

use haptic_core::{ContactSensor, Error, Grid, GridMarginal, Result, WallFactors};

use crate::kernels::add_scaled;
use crate::memory::{
    Offsets, Region, footprint, footprint_len, full_region, index_shift, intersect, shifted_box,
    support_region, zero_outside,
};

mod agent;
#[cfg(feature = "serde")]
mod checkpoint;
mod commanded;
mod logmode;
mod marginals;
mod motion;
mod object;
#[cfg(test)]
mod tests;
mod update;

pub(crate) use commanded::{Split, TapSplit};
pub use marginals::{Correlation, FFT_MAX_RANGE};

use object::{Object, PER_OFFSET, UNDO_ENTRY, staged_z};
use update::Term;
// What the checkpoint module reads through `super`.
#[cfg(feature = "serde")]
use crate::memory::{Counts, EntryLikelihood};
#[cfg(feature = "serde")]
use object::rho_floor_of;

/// Magnitudes outside `[1 / RESCALE, RESCALE]` trigger a rescale of `Z_m` (and its scale).
const RESCALE: f64 = 1e150;
/// In linear mode a live start cell's `v_rel` below this is not stored: the staged value holds
/// its logarithm instead (a negative number, below `ln V_FLOOR`), and the step then either
/// rules the cell out (its posterior is below `f64::MIN_POSITIVE`) or moves to log mode.
const V_FLOOR: f64 = 1e-270;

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
    /// `v(a) * pi_a(a)`: nonzero exactly for the start cells still possible (in log mode
    /// `pi_a(a)`; in linear mode at least the smallest positive `f64`, see
    /// `agent::live_mass`).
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

    /// The sensor.
    pub fn sensor(&self) -> ContactSensor {
        self.sensor
    }

    /// The agent's prior over its start cell, as given (normalised).
    pub fn agent_prior(&self) -> &[f64] {
        &self.agent_prior
    }

    /// Object `m`'s prior, as given (normalised).
    pub fn object_prior(&self, m: usize) -> &[f64] {
        &self.objects[m].prior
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
        // Whether a partial product of a live start cell's factors fell below the normal
        // range before its last factor (a subnormal prior mass, say): its digits are then gone,
        // and only log space holds its weight.
        let mut early = false;
        let (w_next, prior, objects) = (&mut self.w_next, &self.agent_prior, &self.objects);
        g.for_each_run_in(lb, |r| {
            for a in r {
                let (va, pa) = (v[a], prior[a]);
                let mut p = va * pa;
                if p != 0.0 || (va != 0.0 && pa != 0.0) {
                    suspect |= va < 0.0;
                    // (A factor of exactly 0 makes the weight exactly 0: nothing is lost.)
                    let (mut tiny, mut zero) = (false, false);
                    for o in objects {
                        let z = staged_z(o, a);
                        suspect |= !(o.floor() <= z && z < f64::INFINITY);
                        tiny |= p < f64::MIN_POSITIVE;
                        zero |= z == 0.0;
                        p *= z;
                    }
                    early |= tiny && !zero;
                    lost |= p < f64::MIN_POSITIVE;
                }
                w_next[a] = p;
                total += p;
            }
        });
        if suspect {
            return self.combine_suspects(walls);
        }
        if total.is_finite() && !early && (!lost || total >= 1.0) {
            return Some(total);
        }
        Some(self.combine_log(walls))
    }

    fn commit_w(&mut self, total: f64) {
        std::mem::swap(&mut self.w, &mut self.w_next);
        self.w_boxes.swap(0, 1);
        self.w_scale = self.w_next_scale;
        self.w_total = total;
    }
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
