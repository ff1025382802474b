//! Shortest paths to a goal on a grid with axis moves (Dijkstra's algorithm), as the coastal
//! navigation planner uses them (section 3.5.2: "given a cost map, computes the shortest path
//! to a specific target from all the states").
//!
//! The agent moves between face neighbours (4 moves in 2D, 6 in 3D: one step along one axis).
//! Entering a cell `x` costs `c(x) >= 0`; blocked cells cannot be entered. The cost-to-go of a
//! cell is the least total entering cost of a path from it to the goal (the start cell itself
//! costs nothing, the goal counts), infinite where no path exists:
//! `V(goal) = 0`, `V(u) = min over free neighbours v of c(v) + V(v)`.
//!
//! ```
//! use haptic_core::{Cell, Grid2};
//! use haptic_policy::dijkstra::CostToGo;
//!
//! // A 5 x 3 corridor with a wall at x = 2 that has a gap at the top (y = 2).
//! let grid = Grid2::new(5, 3)?;
//! let blocked: Vec<bool> = grid.cells().map(|c| c.x() == 2 && c.y() < 2).collect();
//! let ctg = CostToGo::new(grid, &vec![1.0; grid.len()], &blocked, Cell::new(4, 0))?;
//! // From (0, 0): up two, across four, down two.
//! assert_eq!(ctg.value(Cell::new(0, 0))?, 8.0);
//! let path = ctg.path(Cell::new(0, 0))?;
//! assert_eq!(path.len(), 9);
//! assert!(path.contains(&Cell::new(2, 2))); // through the gap
//! # Ok::<(), haptic_policy::Error>(())
//! ```

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use haptic_core::{Cell, Grid};

use crate::error::{Error, Result};

/// No move from a cell: it is the goal, blocked, or cannot reach the goal.
const NO_MOVE: u8 = u8::MAX;

/// The axis move with index `a`: axis `a / 2`, towards `-` for even `a`, `+` for odd `a`.
fn action_delta<const D: usize>(a: u8) -> [i64; D] {
    let mut d = [0i64; D];
    d[usize::from(a / 2)] = if a.is_multiple_of(2) { -1 } else { 1 };
    d
}

/// A heap entry ordered so that [`BinaryHeap`] pops the smallest cost first (by `total_cmp`).
#[derive(Clone, Copy, Debug)]
struct Entry {
    cost: f64,
    index: usize,
}

impl PartialEq for Entry {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Entry {}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .cost
            .total_cmp(&self.cost)
            .then_with(|| other.index.cmp(&self.index))
    }
}

/// The cost-to-go of every cell of a grid to one goal cell, and the best axis move from each.
#[derive(Clone, Debug, PartialEq)]
pub struct CostToGo<const D: usize> {
    grid: Grid<D>,
    goal: Cell<D>,
    values: Vec<f64>,
    /// The best action per cell (see [`action_delta`]), or [`NO_MOVE`].
    next: Vec<u8>,
}

impl<const D: usize> CostToGo<D> {
    /// Runs Dijkstra's algorithm (a binary heap) from `goal` over `grid`.
    ///
    /// `enter_cost[i]` is the cost of entering cell `i` (grid index order); every entry must be
    /// finite and non-negative. `blocked[i]` marks cells that cannot be entered. Both slices
    /// must have one entry per cell; the goal must lie on the grid and be free.
    ///
    /// Cost `O(N log N)` for `N` cells. The best move of every cell is recorded here, so
    /// [`CostToGo::best_move`] is a lookup: it is the move to the neighbour through which the
    /// search first reached the cell's final cost-to-go (cells are settled in increasing
    /// cost-to-go, ties in index order). These moves form a tree rooted at the goal, so
    /// following them reaches the goal even where entering costs are 0.
    pub fn new(grid: Grid<D>, enter_cost: &[f64], blocked: &[bool], goal: Cell<D>) -> Result<Self> {
        let n = grid.len();
        if enter_cost.len() != n || blocked.len() != n {
            return Err(Error::InvalidData {
                what: "cost-to-go",
                reason: format!(
                    "need one cost and one blocked flag per cell ({n}), got {} and {}",
                    enter_cost.len(),
                    blocked.len()
                ),
            });
        }
        if let Some((i, c)) = enter_cost
            .iter()
            .enumerate()
            .find(|(_, c)| !(c.is_finite() && **c >= 0.0))
        {
            return Err(Error::InvalidData {
                what: "cost-to-go",
                reason: format!(
                    "the cost of entering cell {} must be finite and non-negative, got {c}",
                    grid.cell_inside(i)
                ),
            });
        }
        let g = grid.index(goal)?;
        if blocked[g] {
            return Err(Error::InvalidParameter {
                name: "goal",
                reason: format!("cell {goal} is blocked"),
            });
        }
        let strides = grid.strides();
        let mut values = vec![f64::INFINITY; n];
        let mut done = vec![false; n];
        let mut next = vec![NO_MOVE; n];
        let mut heap = BinaryHeap::new();
        values[g] = 0.0;
        heap.push(Entry {
            cost: 0.0,
            index: g,
        });
        while let Some(Entry { cost, index: v }) = heap.pop() {
            if done[v] {
                continue;
            }
            done[v] = true;
            // Any free neighbour u reaches the goal through v at c(v) + V(v).
            let through = cost + enter_cost[v];
            let cell = grid.cell_inside(v);
            for (k, &stride) in strides.iter().enumerate() {
                // u above v along axis k moves to v by `-`, u below v by `+`.
                for positive in [false, true] {
                    let u = if positive {
                        (cell.0[k] + 1 < grid.extent(k)).then(|| v + stride)
                    } else {
                        (cell.0[k] > 0).then(|| v - stride)
                    };
                    let Some(u) = u else { continue };
                    if blocked[u] || done[u] || through >= values[u] {
                        continue;
                    }
                    values[u] = through;
                    next[u] = (2 * k + usize::from(!positive)) as u8;
                    heap.push(Entry {
                        cost: through,
                        index: u,
                    });
                }
            }
        }
        Ok(CostToGo {
            grid,
            goal,
            values,
            next,
        })
    }

    /// The grid.
    pub fn grid(&self) -> Grid<D> {
        self.grid
    }

    /// The goal cell.
    pub fn goal(&self) -> Cell<D> {
        self.goal
    }

    /// The cost-to-go of every cell, in grid index order (infinite where unreachable and at
    /// blocked cells).
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// The cost-to-go of a cell; an error for a cell off the grid.
    pub fn value(&self, cell: Cell<D>) -> Result<f64> {
        Ok(self.values[self.grid.index(cell)?])
    }

    /// The best axis move from a cell (a displacement with one entry `-1` or `+1`): to a free
    /// neighbour `v` with the least `c(v) + V(v)` (see [`CostToGo::new`] for which one among
    /// ties). `None` at the goal, at a blocked cell and where the goal cannot be reached; an
    /// error for a cell off the grid.
    pub fn best_move(&self, cell: Cell<D>) -> Result<Option<[i64; D]>> {
        let a = self.next[self.grid.index(cell)?];
        Ok((a != NO_MOVE).then(|| action_delta::<D>(a)))
    }

    /// The cells visited from `start` following [`CostToGo::best_move`], `start` first and the
    /// goal last; just `start` if it cannot reach the goal (or is the goal).
    pub fn path(&self, start: Cell<D>) -> Result<Vec<Cell<D>>> {
        let mut path = vec![start];
        let mut at = start;
        // The moves form a tree rooted at the goal: at most one visit per cell.
        while let Some(d) = self.best_move(at)? {
            let Some(next) = self.grid.offset(at, d) else {
                break;
            };
            at = next;
            path.push(at);
            if path.len() > self.grid.len() {
                break;
            }
        }
        Ok(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::{Grid2, Grid3};
    use rand::{RngExt, SeedableRng};

    /// Bellman-Ford by brute force: relax every edge until nothing changes.
    fn bellman_ford<const D: usize>(
        grid: Grid<D>,
        cost: &[f64],
        blocked: &[bool],
        goal: Cell<D>,
    ) -> Vec<f64> {
        let n = grid.len();
        let mut v = vec![f64::INFINITY; n];
        v[grid.index_inside(goal)] = 0.0;
        for _ in 0..n {
            let mut changed = false;
            for i in 0..n {
                if blocked[i] {
                    continue;
                }
                let c = grid.cell_inside(i);
                for a in 0..(2 * D) as u8 {
                    if let Some(u) = grid.offset(c, action_delta::<D>(a)) {
                        let u = grid.index_inside(u);
                        if !blocked[u] && cost[u] + v[u] < v[i] {
                            v[i] = cost[u] + v[u];
                            changed = true;
                        }
                    }
                }
            }
            if !changed {
                break;
            }
        }
        v
    }

    #[test]
    fn a_wall_with_a_gap_is_passed_through_the_gap() {
        // 7 x 5, wall at x = 3 except (3, 4); goal at (6, 0).
        let grid = Grid2::new(7, 5).unwrap();
        let blocked: Vec<bool> = grid.cells().map(|c| c.x() == 3 && c.y() < 4).collect();
        let ctg = CostToGo::new(grid, &vec![1.0; grid.len()], &blocked, Cell::new(6, 0)).unwrap();
        // (0, 0) -> up 4 -> across 6 -> down 4: 14 steps.
        assert_eq!(ctg.value(Cell::new(0, 0)).unwrap(), 14.0);
        // Same side as the goal: Manhattan distance.
        assert_eq!(ctg.value(Cell::new(4, 3)).unwrap(), 5.0);
        assert_eq!(ctg.value(Cell::new(3, 0)).unwrap(), f64::INFINITY); // blocked
        let path = ctg.path(Cell::new(0, 0)).unwrap();
        assert_eq!(path.len(), 15);
        assert!(path.contains(&Cell::new(3, 4)));
        assert!(path.iter().all(|c| !blocked[grid.index_inside(*c)]));
        assert_eq!(*path.last().unwrap(), Cell::new(6, 0));
        assert_eq!(ctg.best_move(Cell::new(6, 0)).unwrap(), None);
    }

    #[test]
    fn an_expensive_band_makes_a_detour_cheaper() {
        // 5 x 5, entering the middle column costs 10 except at its top cell (y = 4).
        let grid = Grid2::new(5, 5).unwrap();
        let cost: Vec<f64> = grid
            .cells()
            .map(|c| if c.x() == 2 && c.y() < 4 { 10.0 } else { 1.0 })
            .collect();
        let ctg = CostToGo::new(grid, &cost, &vec![false; grid.len()], Cell::new(4, 0)).unwrap();
        // Straight across costs 1 + 10 + 1 + 1 = 13; the detour up and over costs 4 + 4 + 4 = 12.
        assert_eq!(ctg.value(Cell::new(0, 0)).unwrap(), 12.0);
        // Right then up, or up then right (equally good; -x, +x, -y, +y breaks the tie).
        assert_eq!(ctg.best_move(Cell::new(0, 0)).unwrap(), Some([1, 0]));
        let path = ctg.path(Cell::new(0, 0)).unwrap();
        assert_eq!(path.len(), 13);
        assert!(path.contains(&Cell::new(2, 4)));
        // From (1, 0): straight costs 12, the detour 4 + 3 + 4 = 11.
        assert_eq!(ctg.value(Cell::new(1, 0)).unwrap(), 11.0);
        // An enclosed cell cannot reach the goal.
        let mut blocked = vec![false; grid.len()];
        for c in [Cell::new(0, 3), Cell::new(1, 4)] {
            blocked[grid.index_inside(c)] = true;
        }
        let ctg = CostToGo::new(grid, &cost, &blocked, Cell::new(4, 0)).unwrap();
        assert_eq!(ctg.value(Cell::new(0, 4)).unwrap(), f64::INFINITY);
        assert_eq!(ctg.best_move(Cell::new(0, 4)).unwrap(), None);
        assert_eq!(ctg.path(Cell::new(0, 4)).unwrap(), vec![Cell::new(0, 4)]);
    }

    #[test]
    fn bad_costs_and_goals_are_errors() {
        let grid = Grid2::new(3, 2).unwrap();
        let free = vec![false; 6];
        let mut cost = vec![1.0; 6];
        assert!(CostToGo::new(grid, &cost, &free, Cell::new(3, 0)).is_err());
        assert!(CostToGo::new(grid, &cost[..5], &free, Cell::new(0, 0)).is_err());
        let mut blocked = free.clone();
        blocked[0] = true;
        assert!(CostToGo::new(grid, &cost, &blocked, Cell::new(0, 0)).is_err());
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            cost[4] = bad;
            assert!(CostToGo::new(grid, &cost, &free, Cell::new(0, 0)).is_err());
        }
        let ctg = CostToGo::new(grid, &[1.0; 6], &free, Cell::new(0, 0)).unwrap();
        assert!(ctg.value(Cell::new(0, 2)).is_err());
        assert!(ctg.best_move(Cell::new(5, 0)).is_err());
    }

    #[test]
    fn zero_costs_still_lead_to_the_goal() {
        // Every cell free to enter: every cost-to-go is 0, yet the moves reach the goal.
        let grid = Grid3::new(4, 3, 3).unwrap();
        let goal = Cell::at([3, 2, 1]);
        let ctg =
            CostToGo::new(grid, &vec![0.0; grid.len()], &vec![false; grid.len()], goal).unwrap();
        for start in grid.cells() {
            assert_eq!(ctg.value(start).unwrap(), 0.0);
            let path = ctg.path(start).unwrap();
            assert_eq!(*path.last().unwrap(), goal, "from {start}");
            // No cell twice: the moves form a tree rooted at the goal.
            let distinct: std::collections::HashSet<_> = path.iter().collect();
            assert_eq!(distinct.len(), path.len(), "from {start}");
        }
    }

    fn check_against_bellman_ford<const D: usize>(grid: Grid<D>, seed: u64) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n = grid.len();
        let cost: Vec<f64> = (0..n)
            .map(|_| {
                if rng.random_bool(0.2) {
                    0.0
                } else {
                    rng.random_range(0.1..5.0)
                }
            })
            .collect();
        let mut blocked: Vec<bool> = (0..n).map(|_| rng.random_bool(0.25)).collect();
        let goal = grid.cell_inside(rng.random_range(0..n));
        blocked[grid.index_inside(goal)] = false;
        let ctg = CostToGo::new(grid, &cost, &blocked, goal).unwrap();
        let reference = bellman_ford(grid, &cost, &blocked, goal);
        let mut reachable = 0;
        for i in 0..n {
            let (a, b) = (ctg.values()[i], reference[i]);
            if blocked[i] {
                assert_eq!(a, f64::INFINITY);
                continue;
            }
            assert!(a == b || (a - b).abs() < 1e-9, "cell {i}: {a} vs {b}");
            if a.is_finite() && i != grid.index_inside(goal) {
                reachable += 1;
                // The best move realises the value.
                let c = grid.cell_inside(i);
                let d = ctg.best_move(c).unwrap().unwrap();
                let u = grid.index_inside(grid.offset(c, d).unwrap());
                assert!((cost[u] + reference[u] - b).abs() < 1e-9);
            }
        }
        assert!(
            reachable > n / 4,
            "too few reachable cells to test: {reachable}"
        );
    }

    #[test]
    fn agrees_with_bellman_ford_on_random_grids() {
        for seed in 0..6 {
            check_against_bellman_ford(Grid2::new(9, 7).unwrap(), seed);
            check_against_bellman_ford(Grid3::new(5, 4, 4).unwrap(), 100 + seed);
        }
    }
}
