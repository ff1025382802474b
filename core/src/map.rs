//! Known maps: the occupied cells of a grid, the free cells an agent can be in, and the contact
//! an agent feels there.
//!
//! A [`GridMap`] marks cells as occupied (from inclusive boxes of cells, from an occupancy
//! array, or both). Occupied cells never hold the agent or an object; an agent touches the
//! direction `d` (a [`Wall`]) when its neighbour that way is outside the grid or occupied, so
//! the room's edges and the obstacles' faces are felt alike ([`GridMap::touches`]). Moves on a
//! map follow one of two [`MotionModel`]s, for which the map gives the per-cell rule
//! ([`GridMap::measured_destination`], [`GridMap::commanded_destination`]); the fast passes of
//! the grid backends are in [`motion`](crate::motion).
//!
//! ```
//! use haptic_core::map::GridMap;
//! use haptic_core::{Cell, Grid2, Wall};
//!
//! // A 6 x 4 room with one box of occupied cells, x in 2..=3, y in 1..=2.
//! let map = GridMap::from_boxes(Grid2::new(6, 4)?, &[(Cell::new(2, 1), Cell::new(3, 2))])?;
//! assert!(map.is_occupied(Cell::new(3, 2)) && map.is_free(Cell::new(1, 1)));
//! // At (1, 1) the agent feels the box on its right, and no wall below.
//! assert!(map.touches(Cell::new(1, 1), Wall::RIGHT));
//! assert!(!map.touches(Cell::new(1, 1), Wall::DOWN));
//! // Commanded four cells right from (0, 1), it stops against the box.
//! assert_eq!(map.commanded_destination(Cell::new(0, 1), [4, 0]), Cell::new(1, 1));
//! // Measured three cells right, it would end in an occupied cell: impossible. A measured
//! // move says nothing of the path: four cells right ends on a free cell past the box.
//! assert_eq!(map.measured_destination(Cell::new(0, 1), [3, 0]), None);
//! assert_eq!(map.measured_destination(Cell::new(0, 1), [4, 0]), Some(Cell::new(4, 1)));
//! # Ok::<(), haptic_core::Error>(())
//! ```

use std::ops::Range;

use crate::error::{Error, Result};
use crate::grid::{Cell, Grid, GridMarginal, Wall};

/// How a move's displacement is read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum MotionModel {
    /// The displacement was measured (odometry): the agent moved by exactly that much. A
    /// hypothesis whose destination is outside the grid or occupied is impossible, and the
    /// mass it held is evidence against it.
    #[default]
    Measured,
    /// The displacement was commanded: the agent tried it in unit steps, all of x first, then
    /// y, then z, and a step into an occupied or outside cell was not taken and ended that
    /// axis's steps. Nothing is dropped: pushing against a wall leaves the agent at the wall.
    Commanded,
}

impl MotionModel {
    /// The model's name in the scenario format: `"measured"` or `"commanded"`.
    pub fn name(self) -> &'static str {
        match self {
            MotionModel::Measured => "measured",
            MotionModel::Commanded => "commanded",
        }
    }
}

/// A free cell with an occupied neighbour along some axis: the cells where the wall reading
/// differs from the bare room's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BorderCell<const D: usize> {
    /// The cell's index on the grid.
    pub index: usize,
    /// The cell.
    pub cell: Cell<D>,
}

/// The lines along one axis `k` of a map that cross an obstacle, by the index of their cell at
/// coordinate 0 along `k`.
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct AxisLines {
    /// The index at coordinate 0 along `k` of each line that crosses an occupied cell.
    pub blocked: Vec<usize>,
}

/// The occupied cells of a grid of dimension 1 to 3, and what they imply for motion and contact.
///
/// Built once (its derived tables are computed at construction, in `O(N)`); the queries are
/// `O(1)` per cell. An empty map is the bare room of the grid.
#[derive(Clone, Debug, PartialEq)]
pub struct GridMap<const D: usize = 2> {
    grid: Grid<D>,
    boxes: Vec<(Cell<D>, Cell<D>)>,
    /// One flag per cell (empty for a map without obstacles).
    occupied: Vec<bool>,
    occupied_runs: Vec<Range<usize>>,
    border: Vec<BorderCell<D>>,
    /// Per axis: the lines along it (along x only `blocked`, the rows that hold an obstacle).
    lines: Vec<AxisLines>,
    /// Cells with an outside or occupied cell among their `3^D - 1` neighbours, and the runs
    /// along x of the free cells without one.
    near: Vec<usize>,
    inner_runs: Vec<Range<usize>>,
}

impl<const D: usize> GridMap<D> {
    /// The bare room: no occupied cell.
    pub fn empty(grid: Grid<D>) -> Self {
        Self::build(grid, Vec::new(), Vec::new())
    }

    /// Occupied cells from inclusive boxes `(lo, hi)` of cells. A box with `lo > hi` on an
    /// axis, or one reaching past the grid, is [`Error::InvalidParameter`].
    pub fn from_boxes(grid: Grid<D>, boxes: &[(Cell<D>, Cell<D>)]) -> Result<Self> {
        let mut occupied = vec![false; grid.len()];
        for (i, &(lo, hi)) in boxes.iter().enumerate() {
            Self::check_box(grid, i, lo, hi)?;
            let ranges = std::array::from_fn(|k| lo.0[k]..hi.0[k] + 1);
            grid.for_each_run_in(&ranges, |r| occupied[r].fill(true));
        }
        Ok(Self::build(grid, boxes.to_vec(), occupied))
    }

    /// Occupied cells from an occupancy array, one flag per cell (x fastest); a slice of the
    /// wrong length is [`Error::ShapeMismatch`].
    pub fn from_occupancy(grid: Grid<D>, occupied: &[bool]) -> Result<Self> {
        crate::logspace::check_len("occupancy", grid.len(), occupied.len())?;
        Ok(Self::build(grid, Vec::new(), occupied.to_vec()))
    }

    /// This map with the cells of one more inclusive box occupied (errors as in
    /// [`GridMap::from_boxes`]).
    pub fn with_box(self, lo: Cell<D>, hi: Cell<D>) -> Result<Self> {
        Self::check_box(self.grid, self.boxes.len(), lo, hi)?;
        let mut occupied = if self.occupied.is_empty() {
            vec![false; self.grid.len()]
        } else {
            self.occupied
        };
        let ranges = std::array::from_fn(|k| lo.0[k]..hi.0[k] + 1);
        self.grid
            .for_each_run_in(&ranges, |r| occupied[r].fill(true));
        let mut boxes = self.boxes;
        boxes.push((lo, hi));
        Ok(Self::build(self.grid, boxes, occupied))
    }

    fn check_box(grid: Grid<D>, i: usize, lo: Cell<D>, hi: Cell<D>) -> Result<()> {
        if (0..D).any(|k| lo.0[k] > hi.0[k]) {
            return Err(Error::InvalidParameter {
                name: "map box",
                reason: format!("box {i} has a low corner {lo} above its high corner {hi}"),
            });
        }
        if !grid.contains(hi) {
            return Err(Error::InvalidParameter {
                name: "map box",
                reason: format!("box {i} ({lo} to {hi}) reaches past the {grid} grid"),
            });
        }
        Ok(())
    }

    fn build(grid: Grid<D>, boxes: Vec<(Cell<D>, Cell<D>)>, mut occupied: Vec<bool>) -> Self {
        if !occupied.iter().any(|&o| o) {
            occupied = Vec::new();
        }
        let mut map = GridMap {
            grid,
            boxes,
            occupied,
            occupied_runs: Vec::new(),
            border: Vec::new(),
            lines: vec![AxisLines::default(); D],
            near: Vec::new(),
            inner_runs: Vec::new(),
        };
        map.index_obstacles();
        map.index_lines();
        map.index_near();
        map
    }

    /// The runs of occupied cells and the border cells.
    fn index_obstacles(&mut self) {
        if self.occupied.is_empty() {
            return;
        }
        let g = self.grid;
        let mut runs: Vec<Range<usize>> = Vec::new();
        for (i, &o) in self.occupied.iter().enumerate() {
            if !o {
                continue;
            }
            match runs.last_mut() {
                Some(r) if r.end == i && i % g.width() != 0 => r.end = i + 1,
                _ => runs.push(i..i + 1),
            }
        }
        self.occupied_runs = runs;
        let mut border = Vec::new();
        g.for_each_cell(|i, c| {
            if !self.occupied[i] && Wall::all(D).any(|w| self.neighbour_occupied(c, w)) {
                border.push(BorderCell { index: i, cell: c });
            }
        });
        self.border = border;
    }

    /// The lines of each axis that cross an obstacle.
    fn index_lines(&mut self) {
        let g = self.grid;
        let strides = g.strides();
        if self.occupied.is_empty() {
            return;
        }
        let w = g.width();
        g.for_each_line(|start, _| {
            if self.occupied[start..start + w].iter().any(|&o| o) {
                self.lines[0].blocked.push(start);
            }
        });
        for k in 1..D {
            let n = g.extent(k);
            // The lines along k start at the cells with coordinate 0 along k.
            let mut ranges: [Range<usize>; D] = std::array::from_fn(|a| 0..g.extent(a));
            ranges[k] = 0..1;
            let mut blocked = Vec::new();
            g.for_each_run_in(&ranges, |run| {
                for base in run {
                    if (0..n).any(|j| self.occupied[base + j * strides[k]]) {
                        blocked.push(base);
                    }
                }
            });
            self.lines[k].blocked = blocked;
        }
    }

    /// The cells near an outside or occupied cell, and the runs of those that are not.
    fn index_near(&mut self) {
        let g = self.grid;
        let mut near = Vec::new();
        let mut inner: Vec<Range<usize>> = Vec::new();
        g.for_each_cell(|i, c| {
            if self.is_occupied_index(i) {
                return;
            }
            if self.has_blocked_neighbour(c) {
                near.push(i);
            } else {
                match inner.last_mut() {
                    Some(r) if r.end == i && c.0[0] != 0 => r.end = i + 1,
                    _ => inner.push(i..i + 1),
                }
            }
        });
        self.near = near;
        self.inner_runs = inner;
    }

    /// Whether some cell of the `3^D` neighbourhood of `c` is outside or occupied.
    fn has_blocked_neighbour(&self, c: Cell<D>) -> bool {
        let dims = self.grid.dims();
        if (0..D).any(|k| c.0[k] == 0 || c.0[k] + 1 == dims[k]) {
            return true;
        }
        if self.occupied.is_empty() {
            return false;
        }
        let offsets = 3usize.pow(D as u32);
        (0..offsets).any(|o| {
            let mut rest = o;
            let delta: [i64; D] = std::array::from_fn(|_| {
                let d = (rest % 3) as i64 - 1;
                rest /= 3;
                d
            });
            self.grid
                .offset(c, delta)
                .is_some_and(|n| self.is_occupied(n))
        })
    }

    /// The grid.
    pub fn grid(&self) -> Grid<D> {
        self.grid
    }

    /// The boxes the map was built from, in order (an occupancy array adds none).
    pub fn boxes(&self) -> &[(Cell<D>, Cell<D>)] {
        &self.boxes
    }

    /// Whether no cell is occupied.
    pub fn is_empty(&self) -> bool {
        self.occupied.is_empty()
    }

    /// The number of occupied cells.
    pub fn occupied_count(&self) -> usize {
        self.occupied_runs.iter().map(|r| r.len()).sum()
    }

    /// Whether `cell` is on the grid and occupied.
    pub fn is_occupied(&self, cell: Cell<D>) -> bool {
        self.grid
            .index(cell)
            .is_ok_and(|i| self.is_occupied_index(i))
    }

    /// Whether the cell of index `i` is occupied (false past the grid).
    #[inline]
    pub fn is_occupied_index(&self, i: usize) -> bool {
        self.occupied.get(i).copied().unwrap_or(false)
    }

    /// Whether `cell` is on the grid and free.
    pub fn is_free(&self, cell: Cell<D>) -> bool {
        self.grid.contains(cell) && !self.is_occupied(cell)
    }

    /// The runs along x of occupied cells, as index ranges in index order.
    pub fn occupied_runs(&self) -> &[Range<usize>] {
        &self.occupied_runs
    }

    /// The free cells with an occupied neighbour along some axis, in index order.
    pub fn border_cells(&self) -> &[BorderCell<D>] {
        &self.border
    }

    /// Whether the neighbour of `cell` across `wall` is on the grid and occupied.
    fn neighbour_occupied(&self, cell: Cell<D>, wall: Wall) -> bool {
        let mut delta = [0i64; D];
        delta[wall.axis] = if wall.max { 1 } else { -1 };
        self.grid
            .offset(cell, delta)
            .is_some_and(|n| self.is_occupied(n))
    }

    /// Whether an agent at `cell` touches `wall`'s direction: its neighbour that way is outside
    /// the grid or occupied (never for a wall past the grid's dimension).
    pub fn touches(&self, cell: Cell<D>, wall: Wall) -> bool {
        wall.axis < D && (self.grid.touches(cell, wall) || self.neighbour_occupied(cell, wall))
    }

    /// Where a measured move by `delta` takes an agent at `cell`: `cell + delta` if that is on
    /// the grid and free, otherwise `None` (the hypothesis is impossible).
    pub fn measured_destination(&self, cell: Cell<D>, delta: [i64; D]) -> Option<Cell<D>> {
        self.grid
            .offset(cell, delta)
            .filter(|&c| !self.is_occupied(c))
    }

    /// Where a commanded move by `delta` takes an agent at `cell`: unit steps along x, then y,
    /// then z; a step into an outside or occupied cell is not taken and ends that axis's
    /// steps. This is the per-cell rule that the motion passes implement.
    pub fn commanded_destination(&self, cell: Cell<D>, delta: [i64; D]) -> Cell<D> {
        let mut c = cell;
        for (k, &d) in delta.iter().enumerate() {
            let mut unit = [0i64; D];
            unit[k] = d.signum();
            for _ in 0..d.unsigned_abs() {
                match self.grid.offset(c, unit).filter(|&n| !self.is_occupied(n)) {
                    Some(n) => c = n,
                    None => break,
                }
            }
        }
        c
    }

    /// Zeroes the occupied cells of a per-cell slice (one grid long).
    pub fn clear_occupied(&self, values: &mut [f64]) {
        for r in &self.occupied_runs {
            values[r.clone()].fill(0.0);
        }
    }

    /// A marginal over the free cells: `prior` with its mass on occupied cells removed and the
    /// rest renormalised. A prior on another grid is [`Error::GridMismatch`]; one with no mass
    /// on a free cell is [`Error::InvalidParameter`].
    pub fn restrict(&self, prior: &GridMarginal<D>) -> Result<GridMarginal<D>> {
        self.grid.ensure_same(&prior.grid())?;
        if self.is_empty() {
            return Ok(prior.clone());
        }
        let mut mass = prior.mass().to_vec();
        self.clear_occupied(&mut mass);
        if !mass.iter().any(|&m| m > 0.0) {
            return Err(Error::InvalidParameter {
                name: "prior",
                reason: "it has no mass on a free cell of the map".into(),
            });
        }
        GridMarginal::from_weights(self.grid, mass)
    }

    /// The lines along axis `k`.
    pub(crate) fn lines(&self, k: usize) -> &AxisLines {
        &self.lines[k]
    }

    /// The free cells near an outside or occupied cell (see [`GridMap::inner_runs`]).
    pub(crate) fn near_cells(&self) -> &[usize] {
        &self.near
    }

    /// The runs along x of the free cells whose `3^D` neighbourhood is free and on the grid:
    /// there a unit move of any direction is a plain shift.
    pub(crate) fn inner_runs(&self) -> &[Range<usize>] {
        &self.inner_runs
    }
}

/// A map's saved form: the grid, the boxes it was built from, and every occupied cell's index.
#[cfg(feature = "serde")]
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct MapState<const D: usize> {
    grid: Grid<D>,
    #[serde(default)]
    boxes: Vec<(Cell<D>, Cell<D>)>,
    #[serde(default)]
    occupied: Vec<usize>,
}

/// `{"grid": ..., "boxes": [[lo, hi], ...], "occupied": [cell indices]}`.
#[cfg(feature = "serde")]
impl<const D: usize> serde::Serialize for GridMap<D> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        MapState {
            grid: self.grid,
            boxes: self.boxes.clone(),
            occupied: self.occupied_runs.iter().flat_map(|r| r.clone()).collect(),
        }
        .serialize(s)
    }
}

/// Restores a saved map, validating it: every box inside the grid and ordered, every
/// occupied index on the grid, every box's cells occupied.
#[cfg(feature = "serde")]
impl<'de, const D: usize> serde::Deserialize<'de> for GridMap<D> {
    fn deserialize<De: serde::Deserializer<'de>>(d: De) -> std::result::Result<Self, De::Error> {
        use serde::de::Error as _;
        let s = MapState::<D>::deserialize(d)?;
        let mut occupied = vec![false; s.grid.len()];
        for &i in &s.occupied {
            *occupied.get_mut(i).ok_or_else(|| {
                De::Error::custom(format!("occupied cell {i} is off the {}", s.grid))
            })? = true;
        }
        for (i, &(lo, hi)) in s.boxes.iter().enumerate() {
            Self::check_box(s.grid, i, lo, hi).map_err(De::Error::custom)?;
            let ranges = std::array::from_fn(|k| lo.0[k]..hi.0[k] + 1);
            let mut all = true;
            s.grid
                .for_each_run_in(&ranges, |r| all &= occupied[r].iter().all(|&o| o));
            if !all {
                return Err(De::Error::custom(format!(
                    "box {i} has cells not marked occupied"
                )));
            }
        }
        Ok(Self::build(s.grid, s.boxes, occupied))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{Grid2, Grid3};

    fn room() -> GridMap<2> {
        GridMap::from_boxes(
            Grid2::new(6, 4).unwrap(),
            &[(Cell::new(2, 1), Cell::new(3, 2))],
        )
        .unwrap()
    }

    #[test]
    fn boxes_outside_or_inverted_are_errors() {
        let g = Grid2::new(6, 4).unwrap();
        assert!(GridMap::from_boxes(g, &[(Cell::new(2, 1), Cell::new(6, 2))]).is_err());
        assert!(GridMap::from_boxes(g, &[(Cell::new(3, 1), Cell::new(2, 2))]).is_err());
        assert!(GridMap::from_occupancy(g, &[false; 23]).is_err());
    }

    #[test]
    fn occupancy_and_boxes_agree() {
        let m = room();
        let occ: Vec<bool> = m.grid().cells().map(|c| m.is_occupied(c)).collect();
        assert_eq!(occ.iter().filter(|&&o| o).count(), 4);
        let n = GridMap::from_occupancy(m.grid(), &occ).unwrap();
        assert_eq!(n.occupied_runs(), m.occupied_runs());
        assert_eq!(n.border_cells(), m.border_cells());
        assert_eq!(m.occupied_runs(), &[8..10, 14..16]);
        // The border: the 8 face neighbours of the 2 x 2 box.
        assert_eq!(m.border_cells().len(), 8);
    }

    #[test]
    fn commanded_moves_stop_at_obstacles_axis_by_axis() {
        let m = room();
        // From (0, 0): 5 right to (5, 0), then 3 up to (5, 3).
        assert_eq!(
            m.commanded_destination(Cell::new(0, 0), [5, 3]),
            Cell::new(5, 3)
        );
        // From (0, 2): right is stopped at (1, 2); then up to (1, 3).
        assert_eq!(
            m.commanded_destination(Cell::new(0, 2), [5, 3]),
            Cell::new(1, 3)
        );
        // From (2, 0): up is stopped at once by the box.
        assert_eq!(
            m.commanded_destination(Cell::new(2, 0), [0, 3]),
            Cell::new(2, 0)
        );
        // Far past the edges: the agent ends at the wall.
        assert_eq!(
            m.commanded_destination(Cell::new(4, 3), [-99, -99]),
            Cell::new(0, 0)
        );
    }

    #[test]
    fn touches_reads_edges_and_obstacles() {
        let m = room();
        let c = Cell::new(2, 3); // above the box, at the top wall
        assert!(m.touches(c, Wall::UP) && m.touches(c, Wall::DOWN));
        assert!(!m.touches(c, Wall::LEFT) && !m.touches(c, Wall::RIGHT));
        let e = GridMap::empty(m.grid());
        for c in m.grid().cells() {
            for w in Wall::all(2) {
                assert_eq!(e.touches(c, w), m.grid().touches(c, w));
            }
        }
    }

    #[test]
    fn restrict_renormalises_on_free_cells() {
        let m = room();
        let p = m.restrict(&GridMarginal::uniform(m.grid())).unwrap();
        assert!((p.at(Cell::new(0, 0)) - 1.0 / 20.0).abs() < 1e-15);
        assert_eq!(p.at(Cell::new(2, 2)), 0.0);
        let only_box =
            GridMarginal::uniform_box(m.grid(), Cell::new(2, 1), Cell::new(3, 2)).unwrap();
        assert!(m.restrict(&only_box).is_err());
    }

    #[cfg(feature = "serde")]
    #[test]
    fn maps_round_trip_and_bad_ones_are_refused() {
        let m = room().with_box(Cell::new(5, 3), Cell::new(5, 3)).unwrap();
        let json = serde_json::to_string(&m).unwrap();
        assert_eq!(serde_json::from_str::<GridMap<2>>(&json).unwrap(), m);
        let off = r#"{"grid": {"width": 2, "height": 2}, "occupied": [4]}"#;
        assert!(serde_json::from_str::<GridMap<2>>(off).is_err());
        let hollow =
            r#"{"grid": {"width": 2, "height": 2}, "boxes": [[[0, 0], [1, 0]]], "occupied": [0]}"#;
        assert!(serde_json::from_str::<GridMap<2>>(hollow).is_err());
    }

    #[test]
    fn lines_that_cross_obstacles() {
        let g = Grid3::new(4, 3, 2).unwrap();
        let m = GridMap::from_boxes(g, &[(Cell::at([1, 1, 0]), Cell::at([1, 1, 0]))]).unwrap();
        // Along x: the row (y, z) = (1, 0); along y: lines (x, z), only (1, 0) crosses the box;
        // along z: lines (x, y), only (1, 1).
        assert_eq!(m.lines(0).blocked, vec![4]);
        assert_eq!(m.lines(1).blocked, vec![1]);
        assert_eq!(m.lines(2).blocked, vec![5]);
        let e = GridMap::empty(g);
        assert!((0..3).all(|k| e.lines(k).blocked.is_empty()));
        // Every free cell of a 4 x 3 x 2 grid is on its boundary.
        assert!(e.inner_runs().is_empty());
        assert_eq!(e.near_cells().len(), 24);
    }
}
