//! Known maps and commanded moves.
//!
//! A filter on a known map ([`MeasurementMemoryFilter::with_map`]) keeps its priors on the free
//! cells, rules out the start cells that a measured move would take onto an occupied cell (as
//! those that leave the grid), and feels the walls at the map's obstacles as well as at the
//! room's edges.
//!
//! A commanded move realises, from each current cell, the displacement the map lets it take
//! ([`GridMap::commanded_destination`]): every trajectory splits into one per realised
//! displacement, each keeping the start cells that realise it (ruled out in the others, which
//! is no evidence: the classes' masses sum to the trajectory's). The mixture of the
//! trajectories is the joint posterior exactly. Under noise each realised tap offset (from the
//! post-shift cell) is a noise path of its own, weighed per start cell by the taps that realise
//! it, and only [`MlmfConfig::max_branches`](crate::MlmfConfig::max_branches) noise paths are
//! kept; the trajectories a deterministic commanded move creates are not counted against it.

use std::collections::HashMap;
use std::sync::Arc;

use haptic_core::{
    Cell, ContactSensor, Error, EvidenceSource, GridMap, GridMarginal, GridMove, Result,
    WallReadings,
};

use crate::exact::{Exact, Split, TapSplit};
use crate::memory::index_shift;
use crate::{Branch, MAX_TAPS, MeasurementMemoryFilter};

/// A known map and the lookups the filter's passes need on it.
#[derive(Clone, Debug)]
pub(crate) struct MapIndex<const D: usize> {
    map: GridMap<D>,
    /// Per cell, one more than its slot among the map's border cells (0: not a border cell);
    /// empty for an empty map.
    slots: Vec<u32>,
}

impl<const D: usize> MapIndex<D> {
    pub fn new(map: GridMap<D>) -> Self {
        let mut slots = Vec::new();
        if !map.is_empty() {
            slots = vec![0u32; map.grid().len()];
            for (s, b) in map.border_cells().iter().enumerate() {
                slots[b.index] = s as u32 + 1;
            }
        }
        MapIndex { map, slots }
    }

    pub fn map(&self) -> &GridMap<D> {
        &self.map
    }

    /// Bytes of the lookups (the map's own tables not counted).
    pub fn bytes(&self) -> usize {
        self.slots.capacity() * std::mem::size_of::<u32>()
    }

    /// The map where it has obstacles, `None` for the bare room.
    pub fn obstacles(&self) -> Option<&GridMap<D>> {
        (!self.map.is_empty()).then_some(&self.map)
    }

    /// The index for the wall readings where the map has obstacles, `None` for the bare room.
    pub fn walls(&self) -> Option<&Self> {
        (!self.map.is_empty()).then_some(self)
    }

    /// The slot of the cell of index `i` among the map's border cells.
    #[inline]
    pub fn border_slot(&self, i: usize) -> Option<usize> {
        match self.slots.get(i) {
            Some(&s) if s > 0 => Some(s as usize - 1),
            _ => None,
        }
    }

    /// The log-likelihood of `walls` at each border cell, in the order of
    /// [`GridMap::border_cells`].
    pub fn border_log_likelihoods(
        &self,
        sensor: ContactSensor,
        walls: &WallReadings<D>,
    ) -> Vec<f64> {
        self.map
            .border_cells()
            .iter()
            .map(|b| sensor.wall_log_likelihood_on(&self.map, walls, b.cell))
            .collect()
    }

    /// The displacement a commanded move by `delta` realises from `c`.
    pub fn realise(&self, c: Cell<D>, delta: [i64; D]) -> [i64; D] {
        if self.map.is_empty() {
            // The bare room: each axis stops at its edge.
            let dims = self.map.grid().dims();
            return std::array::from_fn(|k| {
                let x = c.0[k] as i64;
                x.saturating_add(delta[k]).clamp(0, dims[k] as i64 - 1) - x
            });
        }
        let t = self.map.commanded_destination(c, delta);
        std::array::from_fn(|k| t.0[k] as i64 - c.0[k] as i64)
    }
}

impl<const D: usize> MeasurementMemoryFilter<D> {
    /// The same filter on a known map, a builder to apply right after construction (before
    /// any step; [`Error::InvalidParameter`] otherwise): the agent and object priors lose
    /// their mass on the occupied cells and are renormalised (which is not evidence; a prior
    /// with no mass on a free cell is [`Error::InvalidParameter`]), measured moves rule out
    /// the start cells they would take onto an occupied cell, commanded moves stop at the
    /// obstacles, and wall readings are felt at them ([`GridMap::touches`]). A map on another
    /// grid is [`Error::GridMismatch`]. With an empty map the filter is unchanged.
    pub fn with_map(mut self, map: GridMap<D>) -> Result<Self> {
        self.grid.ensure_same(&map.grid())?;
        if !self.fresh {
            return Err(Error::InvalidParameter {
                name: "map",
                reason: "a map is given right after construction, before any step".into(),
            });
        }
        if !map.is_empty() {
            let first = &self.branches[0].exact;
            let restrict =
                |mass: &[f64]| map.restrict(&GridMarginal::from_weights(self.grid, mass.to_vec())?);
            let agent = restrict(first.agent_prior())?;
            let objects = (0..first.num_objects())
                .map(|m| restrict(first.object_prior(m)))
                .collect::<Result<Vec<_>>>()?;
            let mut exact = Exact::new(&agent, &objects, first.sensor())?;
            self.work += exact.take_work();
            self.branches = vec![Branch {
                exact,
                log_prior: 0.0,
                path: 0,
            }];
        }
        self.map = Arc::new(MapIndex::new(map));
        Ok(self)
    }

    /// The known map (empty unless given by [`MeasurementMemoryFilter::with_map`] or
    /// restored with a checkpoint).
    pub fn map(&self) -> &GridMap<D> {
        self.map.map()
    }

    /// A commanded move: the shift splits every trajectory by the displacement it realises,
    /// then the noise (if any) splits every one by the offsets its taps realise.
    pub(crate) fn commanded_predict(&mut self, mv: &GridMove<D>) -> Result<()> {
        let noisy = !mv.is_deterministic();
        let map = Arc::clone(&self.map);
        let mut splits = Vec::with_capacity(self.branches.len());
        for b in &mut self.branches {
            splits.push(b.exact.split_by(|c| map.realise(c, mv.delta)));
            self.work += b.exact.take_work();
        }
        self.check_split_budget(&splits)?;
        let before = if noisy {
            self.branches.clone()
        } else {
            Vec::new()
        };
        let mut out = Vec::with_capacity(self.branches.len());
        let mut failed = Vec::new();
        for (b, split) in std::mem::take(&mut self.branches).into_iter().zip(splits) {
            self.split_shift(b, split, &mut out, &mut failed);
        }
        if out.is_empty() {
            // Every branch failed unchanged (it cannot happen to a branch with mass).
            self.branches = failed;
            return Err(Error::ZeroEvidence {
                during: EvidenceSource::Motion,
            });
        }
        self.branches = out;
        if !noisy {
            return Ok(());
        }
        let r = self.commanded_noise(mv, &map);
        if r.is_err() {
            self.branches = before;
        }
        r
    }

    /// [`Error::MemoryBudget`] if the trajectories a split makes would take some noise path
    /// past the memory budget (each trajectory holds an exact memory of its own).
    fn check_split_budget(&self, splits: &[Split<D>]) -> Result<()> {
        let mut per_path: HashMap<u64, u128> = HashMap::new();
        for (b, split) in self.branches.iter().zip(splits) {
            let parts = match split {
                Split::One(_) => 1,
                Split::Many { moves, .. } => moves.len() as u128,
            };
            *per_path.entry(b.path).or_insert(0) += parts;
        }
        let first = &self.branches[0].exact;
        let each = Exact::bytes_needed(self.grid, first.num_objects(), first.sensor().radius());
        let most = per_path.values().copied().max().unwrap_or(1);
        let bytes = most.saturating_mul(each);
        if bytes > u128::from(self.config.memory_budget) {
            return Err(Error::MemoryBudget {
                what: "the trajectories of a commanded move",
                bytes,
                budget: self.config.memory_budget,
            });
        }
        Ok(())
    }

    /// Splits one branch as `split` says (by the displacement the move realises from each
    /// current cell), pushing its parts to `out` (or the branch, unchanged, to `failed` if
    /// none has mass).
    fn split_shift(
        &mut self,
        mut b: Branch<D>,
        split: Split<D>,
        out: &mut Vec<Branch<D>>,
        failed: &mut Vec<Branch<D>>,
    ) {
        match split {
            Split::One(e) => {
                let r = b.exact.predict(e);
                self.work += b.exact.take_work();
                if r.is_ok() {
                    out.push(b)
                } else {
                    failed.push(b)
                }
            }
            Split::Many { moves, class } => {
                let last = moves.len() - 1;
                for (k, &e) in moves[..last].iter().enumerate() {
                    let mut child = b.clone();
                    let r = child
                        .exact
                        .predict_where(e, Some(|a: usize| class[a] == k as u32));
                    self.work += child.exact.take_work();
                    if r.is_ok() {
                        out.push(child);
                    }
                }
                let r = b
                    .exact
                    .predict_where(moves[last], Some(|a: usize| class[a] == last as u32));
                self.work += b.exact.take_work();
                if r.is_ok() {
                    out.push(b)
                } else {
                    failed.push(b)
                }
            }
        }
    }

    /// The noise of a commanded move, after its shift: each branch becomes one child per
    /// offset its taps realise (from the post-shift cells), a noise path of its own.
    fn commanded_noise(&mut self, mv: &GridMove<D>, map: &MapIndex<D>) -> Result<()> {
        let kernel = mv.noise.as_ref().expect("called with noise");
        let mut buf = [([0i64; D], 0.0); MAX_TAPS];
        let mut count = 0;
        for (slot, tap) in buf.iter_mut().zip(kernel.taps()) {
            *slot = tap;
            count += 1;
        }
        let taps = &buf[..count];
        let mut paths: HashMap<(u64, [i64; D]), u64> = HashMap::new();
        let mut children = Vec::new();
        let g = self.grid;
        for mut b in std::mem::take(&mut self.branches) {
            let split = b.exact.split_taps(taps, |c, o| map.realise(c, o));
            self.work += b.exact.take_work();
            let mut path_of = |e: [i64; D], next: &mut u64| {
                *paths.entry((b.path, e)).or_insert_with(|| {
                    *next += 1;
                    *next - 1
                })
            };
            match split {
                TapSplit::Plain => {
                    for &(o, k) in taps {
                        let mut child = b.clone();
                        let moved = child.exact.predict(o);
                        self.work += child.exact.take_work();
                        if moved.is_ok() {
                            child.log_prior += k.ln();
                            child.path = path_of(o, &mut self.next_path);
                            children.push(child);
                        }
                    }
                }
                TapSplit::Groups(groups) => {
                    for (e, weights) in groups {
                        let mut child = b.clone();
                        let shift = index_shift(g.strides(), child.exact.displacement());
                        let weigh = |c: &Cell<D>| {
                            let x = weights[(g.index_inside(*c) as isize - shift) as usize];
                            if x > 0.0 { x.ln() } else { f64::NEG_INFINITY }
                        };
                        let moved = child
                            .exact
                            .update_agent(&weigh)
                            .and_then(|()| child.exact.predict(e));
                        self.work += child.exact.take_work();
                        if moved.is_ok() {
                            child.path = path_of(e, &mut self.next_path);
                            children.push(child);
                        }
                    }
                }
            }
        }
        self.adopt(children)
    }
}

#[cfg(test)]
mod tests;
