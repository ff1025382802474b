//! Commanded moves and known maps: the live start cells partitioned by the displacement a
//! commanded move realises from each one's current cell, and the measured move that also rules
//! out the start cells whose destination is occupied.
//!
//! Within one trajectory the agent's cell is `a + d` for every start cell `a`. A commanded move
//! realises, from each current cell, a displacement that depends on the cell (an agent pressed
//! against a wall moves less), so the start cells split into classes, one per realised
//! displacement; each class then continues as a trajectory of its own (see the crate docs).

use haptic_core::{Cell, GridMap, Result};

use super::{Exact, cells_of};
use crate::memory::index_shift;

/// The live start cells of a trajectory partitioned by the displacement a move realises.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Split<const D: usize> {
    /// Every live start cell realises the same displacement.
    One([i64; D]),
    /// Several: the displacement of each class, and per start cell (by index) its class
    /// (dead start cells are in class 0, where they stay dead).
    Many {
        moves: Vec<[i64; D]>,
        class: Vec<u32>,
    },
}

/// The live start cells of a trajectory grouped by what a noise kernel's taps realise.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum TapSplit<const D: usize> {
    /// Every live start cell realises every tap as its own offset.
    Plain,
    /// One group per realised offset: the offset, and per start cell (by index) the sum of the
    /// weights of the taps that realise it from there (0 for the others).
    Groups(Vec<([i64; D], Vec<f64>)>),
}

impl<const D: usize> Exact<D> {
    /// Calls `f(a, c)` for every live start cell `a` (by index), `c` its current cell `a + d`.
    fn for_each_live(&mut self, mut f: impl FnMut(usize, Cell<D>)) {
        let (g, d) = (self.grid, self.d);
        self.work += cells_of(&self.live_box);
        let live = &self.live;
        g.for_each_run_in(&self.live_box, |r| {
            for a in r {
                if live[a] != 0.0 {
                    let s = g.cell_inside(a);
                    f(
                        a,
                        Cell::at(std::array::from_fn(|k| (s.0[k] as i64 + d[k]) as usize)),
                    );
                }
            }
        });
    }

    /// Partitions the live start cells by the displacement `realise(c)` a move realises from
    /// each one's current cell `c`.
    pub fn split_by(&mut self, realise: impl Fn(Cell<D>) -> [i64; D]) -> Split<D> {
        let n = self.grid.len();
        let mut moves: Vec<[i64; D]> = Vec::new();
        let mut class: Vec<u32> = Vec::new();
        self.for_each_live(|a, c| {
            let e = realise(c);
            let k = match moves.iter().position(|m| *m == e) {
                Some(k) => k,
                None => {
                    moves.push(e);
                    moves.len() - 1
                }
            };
            if k > 0 {
                if class.is_empty() {
                    // The cells seen so far are all in class 0.
                    class = vec![0; n];
                }
                class[a] = k as u32;
            }
        });
        match moves.len() {
            0 => Split::One([0; D]),
            1 => Split::One(moves[0]),
            _ => Split::Many { moves, class },
        }
    }

    /// Groups the live start cells by the offset each tap of a noise kernel realises from
    /// their current cell (`realise(c, offset)`), summing the weights of the taps that realise
    /// the same offset.
    pub fn split_taps(
        &mut self,
        taps: &[([i64; D], f64)],
        realise: impl Fn(Cell<D>, [i64; D]) -> [i64; D],
    ) -> TapSplit<D> {
        let mut plain = true;
        self.for_each_live(|_, c| {
            plain = plain && taps.iter().all(|&(o, _)| realise(c, o) == o);
        });
        if plain {
            return TapSplit::Plain;
        }
        let n = self.grid.len();
        let mut groups: Vec<([i64; D], Vec<f64>)> = Vec::new();
        self.for_each_live(|a, c| {
            for &(o, k) in taps {
                let e = realise(c, o);
                let i = match groups.iter().position(|g| g.0 == e) {
                    Some(i) => i,
                    None => {
                        groups.push((e, vec![0.0; n]));
                        groups.len() - 1
                    }
                };
                groups[i].1[a] += k;
            }
        });
        TapSplit::Groups(groups)
    }

    /// The measured move on a known map (`None`: the bare room, [`Exact::predict`] bit for
    /// bit): start cells whose destination leaves the grid or is occupied are ruled out.
    pub fn predict_on(&mut self, delta: [i64; D], map: Option<&GridMap<D>>) -> Result<()> {
        let Some(map) = map else {
            return self.predict(delta);
        };
        let mut nd = [0i64; D];
        for k in 0..D {
            match self.d[k].checked_add(delta[k]) {
                Some(v) => nd[k] = v,
                // Refused there, unchanged.
                None => return self.predict(delta),
            }
        }
        if self.off.index(nd).is_none() {
            return self.predict(delta);
        }
        // Only start cells whose destination is on the grid are asked.
        let shift = index_shift(self.grid.strides(), nd);
        self.predict_where(
            delta,
            Some(|a: usize| !map.is_occupied_index((a as isize + shift) as usize)),
        )
    }
}
