//! Readings: the wall readings staged on `v`, each object's reading staged in its memory with
//! the tentative `Z_m` (incrementally over the reading's footprint, recomputed under a new hard
//! constraint or in log mode), then the whole committed, or undone when the evidence is zero or
//! linear space cannot hold it.

use haptic_core::{Error, EvidenceSource, Grid, Reading, Result};

use super::logmode::z_log_exact;
use super::object::{Z_FLOOR, exact_cost, undo, z_exact};
use super::{Exact, RESCALE, axpy_shifted_in, cells_of};
use crate::kernels::add_scaled_pair;
use crate::memory::{
    Region, for_each_line_in, full_region, index_shift, intersect, shifted_box, zero_outside,
};
use crate::onmap::MapIndex;

/// Relative error bound past which an incrementally updated `Z_m(a)` is recomputed exactly.
const REFRESH_RELATIVE_ERROR: f64 = 1e-11;

impl<const D: usize> Exact<D> {
    /// A reading: walls (agent-only) and one contact entry per object.
    #[cfg(test)]
    pub fn update(&mut self, reading: &Reading<D>) -> Result<()> {
        self.update_on(reading, None)
    }

    /// A reading on a known map (`None`: the bare room): walls (agent-only, felt at the
    /// map's obstacles too) and one contact entry per object.
    pub fn update_on(&mut self, reading: &Reading<D>, map: Option<&MapIndex<D>>) -> Result<()> {
        reading.ensure_objects(self.objects.len())?;
        if reading.is_empty() {
            return Ok(());
        }
        if self.try_update(reading, map)? {
            return Ok(());
        }
        self.retry_in_log_mode(|f| f.try_update(reading, map).map(|_| ()))
    }

    /// [`Exact::update_on`] in the current mode: `Ok(false)` (nothing changed) when linear
    /// mode cannot hold the result.
    fn try_update(&mut self, reading: &Reading<D>, map: Option<&MapIndex<D>>) -> Result<bool> {
        let walls = !reading.walls.is_empty();
        if walls {
            match map {
                None => self.stage_walls(&reading.walls),
                Some(map) => self.stage_walls_on(&reading.walls, map)?,
            }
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

    /// Adds reading `y` of object `m` at displacement index `di` to its memory (with an undo
    /// record) and computes the tentative `Z_m` into `z_next`.
    fn stage_object(&mut self, m: usize, y: bool, di: usize) {
        let (became_hard, underflow) =
            self.objects[m].record(y, di, self.sensor, self.off, &self.foot, &mut self.deltas);
        if self.log_mode {
            return self.stage_z_log(m);
        }
        self.clear_z_next(m, underflow);
        // The largest live `Z`, for the rescaling.
        let max = if became_hard {
            self.stage_z_recomputed(m)
        } else {
            self.stage_z_incremental(m)
        };
        self.rescale_z(m, max);
    }

    #[allow(clippy::needless_range_loop)] // indexes several per-cell arrays at once
    /// The tentative `Z_m` in log mode: from scratch in log space, over the start cells still
    /// possible.
    fn stage_z_log(&mut self, m: usize) {
        let (grid, off, foot, live) = (self.grid, self.off, &self.foot, &self.live);
        let work = &mut self.work;
        let o = &mut self.objects[m];
        let n = grid.len();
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
        self.z_boxes[m][1] = full_region(grid);
    }

    /// Prepares object `m`'s `z_next` and `err_next` for a linear tentative `Z_m`: dead start
    /// cells keep `Z = 0`, so all the per-cell work stays in the live region, and what the
    /// buffers held outside it is cleared. `underflow`: whether some `rho_rel` may underflow.
    fn clear_z_next(&mut self, m: usize, underflow: bool) {
        let (grid, lb, deltas) = (self.grid, &self.live_box, &self.deltas);
        let o = &mut self.objects[m];
        let boxes = &mut self.z_boxes[m];
        let n = grid.len();
        self.work += 2 * cells_of(lb) + deltas.len() as u64 * self.foot.len() as u64;
        zero_outside(grid, &mut o.z_next, &boxes[1], lb);
        zero_outside(grid, &mut o.err_next, &boxes[1], lb);
        boxes[1] = lb.clone();
        // Once some `rho_rel` may underflow, every term of a step (the footprint's changes,
        // or a recomputation of up to `N` terms) may drop a `pi rho_rel` below the normal
        // range.
        if underflow {
            o.slack += (n + deltas.len() + 1) as f64 * f64::MIN_POSITIVE;
        }
    }

    /// The tentative `Z_m` after a reading that became a hard constraint: only offsets inside
    /// its footprint can survive, so it is recomputed exactly from them. Returns the largest
    /// live `Z`.
    fn stage_z_recomputed(&mut self, m: usize) -> f64 {
        let (grid, off, lb, live) = (self.grid, self.off, &self.live_box, &self.live);
        let deltas = &self.deltas;
        let o = &mut self.objects[m];
        grid.for_each_run_in(lb, |r| o.z_next[r].fill(0.0));
        self.work += cells_of(lb) * (2 + deltas.len() as u64);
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
        zero_dead_and_max(grid, lb, live, &mut o.z_next, &mut o.err_next)
    }

    /// The tentative `Z_m` from `Z_m` and the footprint's changes, each a shifted copy of the
    /// prior on the part of the live region it reaches; a cell whose error bound grows past
    /// [`REFRESH_RELATIVE_ERROR`] (or whose value rounds below zero) is recomputed from the
    /// memory. Returns the largest live `Z`.
    fn stage_z_incremental(&mut self, m: usize) -> f64 {
        let (grid, off, foot) = (self.grid, self.off, &self.foot);
        let (lb, live, deltas) = (&self.live_box, &self.live, &self.deltas);
        let (terms, work) = (&mut self.terms, &mut self.work);
        let o = &mut self.objects[m];
        let n = grid.len();
        let old_hard = o.undo.hard;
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
        // One line of the live region at a time, while it is in cache: each cell gets the
        // changes in the footprint's order, then its refresh check, then the clearing of dead
        // cells.
        *work += cells_of(lb) * (3 + terms.len() as u64);
        let xs = lb[0].clone();
        let mut max = 0.0f64;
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
        max
    }

    /// Keeps the magnitudes of object `m`'s tentative `Z_m` (the largest live one `max`) in
    /// range by moving a factor into the object's scale.
    fn rescale_z(&mut self, m: usize, max: f64) {
        let (grid, off, foot) = (self.grid, self.off, &self.foot);
        let (lb, live, work) = (&self.live_box, &self.live, &mut self.work);
        let o = &mut self.objects[m];
        let n = grid.len();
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

/// One change of a reading's footprint to an object's `Z`: `z += dz pi(a + shift)` and
/// `err += de pi(a + shift)` on the start cells `a` of `region`.
#[derive(Clone, Debug)]
pub(super) struct Term<const D: usize> {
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
