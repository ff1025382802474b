//! Coastal navigation (section 3.5.2, eq. 3.8 and 3.9; Roy et al. 1999): a path planner whose
//! cost trades the length of a path against the information its states give.
//!
//! - [`InformationGainMap`]: the information gain `I(x)` of every cell of a voxel grid over a
//!   room (eq. 3.9), as in figure 3.6 (right): from a uniform prior, the entropy removed by
//!   sensing the maximum-likelihood sensation of the cell. Touching anything is worth far more
//!   than the air far from every box, which gives almost nothing (it rules out only the few
//!   cells in contact).
//!
//!   With the likelihood `1 - JSD` of section 3.4, corners, edges and surfaces differ far less
//!   than contact and air do: one sensed vector rules out the air, but the contact types keep
//!   likelihoods of about 0.5 to 0.8 for one another. Their order then follows how many cells
//!   of each type the prior holds. Figure 3.6's order (corners, then edges, then surfaces)
//!   appears when surfaces are many and sensing is crisp (a table in a room, the prior over
//!   the whole room: the unit tests), by about 0.2%; over a 50 cm cube of 1 cm cells around a
//!   table's corner region (125,000 cells, `beta = 300 / m`, the table of the
//!   `table_localisation_3d` example) the surfaces come out 0.06% above the corners.
//! - [`Coastal`]: a [`Policy`] that follows the cheapest path to a goal under the cost of
//!   eq. 3.8, found once for every cell by Dijkstra's algorithm ([`CostToGo`]).
//!
//! ```
//! use haptic_core::sensing::{AxisBox, BoxWorld, FeatureSensor};
//! use haptic_core::{Point2, Vector2};
//! use haptic_policy::coastal::{Coastal, InformationGainMap};
//! use haptic_policy::{BeliefFeatures, Policy, SpeedLaw};
//! use rand::SeedableRng;
//!
//! // A 1 m x 0.6 m room of 5 cm cells, seen from above, with a table whose edges run through
//! // cell centres.
//! let table = AxisBox::new(Point2::new(0.325, -0.5), Point2::new(0.675, 0.225))?;
//! let sensor = FeatureSensor::new(BoxWorld::new(vec![table]), 40.0)?;
//! let room = AxisBox::new(Point2::new(0.0, 0.0), Point2::new(1.0, 0.6))?;
//! let map = InformationGainMap::new(&sensor, room, 0.05)?;
//! // The table's corner is worth more than the open room.
//! assert!(map.gain_at(&Point2::new(0.675, 0.225))? > map.gain_at(&Point2::new(0.5, 0.55))?);
//!
//! let speed = SpeedLaw::new(Point2::new(0.9, 0.1), 1.0, 0.05, 0.05)?;
//! let mut coastal = Coastal::new(&map, speed, 1.0, 5.0)?;
//! let belief = BeliefFeatures { map: Point2::new(0.1, 0.5), entropy: 0.0 };
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let v = coastal.velocity(&belief, &Vector2::zeros(), &mut rng)?;
//! assert!((v.norm() - 0.05).abs() < 1e-12); // one axis step of 5 cm
//! # Ok::<(), haptic_policy::Error>(())
//! ```
//!
//! ## The cost
//! Eq. 3.8 scores a path `x_0..x_T` by `sum_t lambda_1 c(x_t) + lambda_2 I(x_t)` with the step
//! cost `c = 1`, and the planner prefers informative states. Dijkstra's algorithm needs
//! non-negative costs that a good path makes small, so here the information term is written as
//! the information a cell lacks, relative to the most informative cell:
//!
//! `cost(x) = lambda_1 + lambda_2 * (1 - I(x) / I_max)`,
//!
//! the cost of entering `x`. Paths through informative cells are cheaper; with `lambda_2 = 0`
//! every step costs `lambda_1` and the planner takes a shortest path on the grid (greedy on
//! the grid, with axis moves); as `lambda_2 / lambda_1` grows it follows edges and corners
//! ("the coast") even when that is longer. Cells inside a solid box are blocked.
//!
//! ## References
//! - N. Roy, W. Burgard, D. Fox, S. Thrun, "Coastal navigation - mobile robot navigation with
//!   uncertainty in dynamic environments", IEEE International Conference on Robotics and
//!   Automation (ICRA), 1999.

use std::collections::HashMap;

use haptic_core::sensing::{AxisBox, FeatureSensor, FeatureVector, jensen_shannon};
use haptic_core::{Cell, Grid, GridFrame, Point, Vector};
use rand::Rng;

use crate::dijkstra::CostToGo;
use crate::error::{Error, Result};
use crate::{BeliefFeatures, Policy, SpeedLaw};

/// Expected sensations closer than this (per entry) are one group of the gain computation.
const QUANTUM: f64 = 1e-9;

/// The information-gain map of a room (eq. 3.9, figure 3.6): for every free cell `x` (its
/// centre not inside a solid box), the entropy in nats that sensing `y(x)`, the sensation
/// expected at `x`'s centre, removes from a uniform prior.
///
/// The prior is uniform over the free cells of a prior region (by default every free cell);
/// after sensing `y(x)` the posterior of a cell `x'` is proportional to the likelihood
/// `1 - JSD(y(x) || y(x'))` (section 3.4), and `I(x) = H(prior) - H(posterior)`, which is
/// non-negative (the uniform distribution has the largest entropy on its support; rounding is
/// clamped to 0). Cells inside a solid hold 0, and so does a cell whose sensation is impossible
/// under the prior (every prior cell has likelihood 0).
///
/// Most cells sense only air, and symmetric cells sense the same vector, so the cells are
/// grouped by their expected vector (entries equal to within `1e-9`) and the posterior entropy
/// is computed once per group, over the groups of the prior region with their cell counts:
/// `O(N + G G_prior)` for `N` cells, `G` groups and `G_prior` groups in the prior region,
/// instead of `O(N^2)`.
#[derive(Clone, Debug, PartialEq)]
pub struct InformationGainMap<const D: usize> {
    frame: GridFrame<D>,
    gains: Vec<f64>,
    blocked: Vec<bool>,
    prior_entropy: f64,
    groups: usize,
    max_gain: f64,
}

impl<const D: usize> InformationGainMap<D> {
    /// The map of `room` (the grid's extent; the last cell along an axis may reach past it) at
    /// `cell_size` metres per cell, with the prior uniform over every free cell.
    pub fn new(sensor: &FeatureSensor<D>, room: AxisBox<D>, cell_size: f64) -> Result<Self> {
        Self::with_prior(sensor, room, cell_size, room)
    }

    /// The map with the prior uniform over the free cells whose centre lies in `prior` (the
    /// closed box), for example the volume above a table.
    pub fn with_prior(
        sensor: &FeatureSensor<D>,
        room: AxisBox<D>,
        cell_size: f64,
        prior: AxisBox<D>,
    ) -> Result<Self> {
        if !(cell_size.is_finite() && cell_size > 0.0) {
            return Err(Error::InvalidParameter {
                name: "cell_size",
                reason: format!("must be positive and finite, got {cell_size}"),
            });
        }
        let mut dims = [1usize; D];
        for (k, d) in dims.iter_mut().enumerate() {
            let cells = ((room.max()[k] - room.min()[k]) / cell_size - 1e-9).ceil();
            if !cells.is_finite() || cells > 1e12 {
                return Err(Error::InvalidParameter {
                    name: "cell_size",
                    reason: format!("{cell_size} m cells give too many cells along axis {k}"),
                });
            }
            *d = (cells as usize).max(1);
        }
        let frame = GridFrame::new(Grid::from_dims(dims)?, cell_size, room.min())?;
        let grid = frame.grid();
        let world = sensor.world();
        // Group the free cells by their expected sensation.
        let mut blocked = vec![true; grid.len()];
        let mut group_of = vec![0u32; grid.len()];
        let mut keys: HashMap<[i64; 4], u32> = HashMap::new();
        let mut vectors: Vec<FeatureVector> = Vec::new();
        let mut in_prior: Vec<usize> = Vec::new();
        grid.for_each_cell(|i, c| {
            let p = frame.world_from_cell(c);
            if world.in_solid(p) {
                return;
            }
            blocked[i] = false;
            let y = sensor.expected(p);
            let key = y.map(|v| (v / QUANTUM).round() as i64);
            let g = *keys.entry(key).or_insert_with(|| {
                vectors.push(y);
                in_prior.push(0);
                (vectors.len() - 1) as u32
            });
            group_of[i] = g;
            if prior.contains(p) {
                in_prior[g as usize] += 1;
            }
        });
        let n_prior: usize = in_prior.iter().sum();
        if n_prior == 0 {
            return Err(Error::InvalidData {
                what: "information gain map",
                reason: "the prior region holds no free cell centre".to_string(),
            });
        }
        let prior_entropy = (n_prior as f64).ln();
        let support: Vec<(f64, &FeatureVector)> = in_prior
            .iter()
            .zip(&vectors)
            .filter(|(n, _)| **n > 0)
            .map(|(n, y)| (*n as f64, y))
            .collect();
        let group_gain: Vec<f64> = vectors
            .iter()
            .map(|y| {
                // Posterior p(x') = w(x') / Z, w = 1 - JSD; H = ln Z - (sum w ln w) / Z.
                let (mut z, mut s) = (0.0, 0.0);
                for &(n, y2) in &support {
                    let w = 1.0 - jensen_shannon(y, y2);
                    if w > 0.0 {
                        z += n * w;
                        s += n * w * w.ln();
                    }
                }
                if z > 0.0 {
                    (prior_entropy - (z.ln() - s / z)).max(0.0)
                } else {
                    0.0
                }
            })
            .collect();
        let gains: Vec<f64> = (0..grid.len())
            .map(|i| {
                if blocked[i] {
                    0.0
                } else {
                    group_gain[group_of[i] as usize]
                }
            })
            .collect();
        let max_gain = gains.iter().copied().fold(0.0, f64::max);
        Ok(InformationGainMap {
            frame,
            gains,
            blocked,
            prior_entropy,
            groups: vectors.len(),
            max_gain,
        })
    }

    /// The voxel grid in the world.
    pub fn frame(&self) -> GridFrame<D> {
        self.frame
    }

    /// The gain of every cell in nats, in grid index order (0 inside solids).
    pub fn values(&self) -> &[f64] {
        &self.gains
    }

    /// Which cells lie inside a solid box (their centre does), in grid index order.
    pub fn blocked(&self) -> &[bool] {
        &self.blocked
    }

    /// The gain of a cell in nats; an error for a cell off the grid.
    pub fn gain(&self, cell: Cell<D>) -> Result<f64> {
        Ok(self.gains[self.frame.grid().index(cell)?])
    }

    /// The gain of the cell nearest a world point (the point clamped into the grid); an error
    /// for a non-finite point.
    pub fn gain_at(&self, p: &Point<D>) -> Result<f64> {
        let c = clamped_cell(&self.frame, p)?;
        Ok(self.gains[self.frame.grid().index_inside(c)])
    }

    /// The largest gain, `I_max` (nats).
    pub fn max_gain(&self) -> f64 {
        self.max_gain
    }

    /// The entropy of the uniform prior, `ln` of its number of cells (nats): the largest gain
    /// possible.
    pub fn prior_entropy(&self) -> f64 {
        self.prior_entropy
    }

    /// How many distinct expected sensations (groups) the free cells have.
    pub fn groups(&self) -> usize {
        self.groups
    }
}

impl InformationGainMap<3> {
    /// The largest gain over z of every `(x, y)` column, `width x height` values with x
    /// fastest (a top view, as figure 3.6 draws the table).
    pub fn max_over_z(&self) -> Vec<f64> {
        let grid = self.frame.grid();
        let layer = grid.width() * grid.height();
        let mut top = vec![0.0f64; layer];
        for z in self.gains.chunks(layer) {
            top.iter_mut().zip(z).for_each(|(a, b)| *a = a.max(*b));
        }
        top
    }

    /// The gains of layer `z`, `width x height` values with x fastest; an error past the top.
    pub fn layer_z(&self, z: usize) -> Result<&[f64]> {
        let grid = self.frame.grid();
        let layer = grid.width() * grid.height();
        if z >= grid.depth() {
            return Err(Error::InvalidParameter {
                name: "z",
                reason: format!("layer {z} is past the grid's depth {}", grid.depth()),
            });
        }
        Ok(&self.gains[z * layer..(z + 1) * layer])
    }
}

/// The cell containing `p`, clamped into the grid along every axis.
fn clamped_cell<const D: usize>(frame: &GridFrame<D>, p: &Point<D>) -> Result<Cell<D>> {
    haptic_core::ensure_finite(&p.coords, "position")?;
    let grid = frame.grid();
    let mut c = [0usize; D];
    for (k, ck) in c.iter_mut().enumerate() {
        let f = ((p[k] - frame.origin()[k]) / frame.cell_size()).floor();
        *ck = f.clamp(0.0, (grid.extent(k) - 1) as f64) as usize;
    }
    Ok(Cell(c))
}

/// The coastal-navigation policy (section 3.5.2): from the cell of the believed position, the
/// axis move along the cheapest path to the goal under `cost(x) = lambda_1 + lambda_2 * (1 -
/// I(x) / I_max)` (eq. 3.8; see the [module docs](self) for how its terms map to this cost),
/// at the speed of the speed law (eq. 3.14).
///
/// The cost-to-go and the best move of every cell are computed once, at construction; a step
/// is a lookup. A believed position off the grid is clamped into it; one inside a solid moves
/// towards its free neighbour with the least cost-to-go. In the goal's cell it heads straight
/// for the goal point (or keeps its direction there).
#[derive(Clone, Debug, PartialEq)]
pub struct Coastal<const D: usize> {
    frame: GridFrame<D>,
    blocked: Vec<bool>,
    ctg: CostToGo<D>,
    speed: SpeedLaw<D>,
    goal: Point<D>,
    lambda: (f64, f64),
}

impl<const D: usize> Coastal<D> {
    /// A coastal planner to the speed law's goal, with weights `lambda_1` (path length) and
    /// `lambda_2` (information): both finite and non-negative, not both 0.
    pub fn new(
        map: &InformationGainMap<D>,
        speed: SpeedLaw<D>,
        lambda_1: f64,
        lambda_2: f64,
    ) -> Result<Self> {
        Self::with_goal(map, speed, speed.goal(), lambda_1, lambda_2)
    }

    /// A coastal planner to `goal` (which may differ from the speed law's). A goal off the grid
    /// is clamped into it; a goal in a solid (a block on a table) is planned to the free cell
    /// whose centre is nearest to it (the cell just above the block).
    pub fn with_goal(
        map: &InformationGainMap<D>,
        speed: SpeedLaw<D>,
        goal: Point<D>,
        lambda_1: f64,
        lambda_2: f64,
    ) -> Result<Self> {
        for (name, l) in [("lambda_1", lambda_1), ("lambda_2", lambda_2)] {
            if !(l.is_finite() && l >= 0.0) {
                return Err(Error::InvalidParameter {
                    name,
                    reason: format!("must be finite and non-negative, got {l}"),
                });
            }
        }
        if lambda_1 == 0.0 && lambda_2 == 0.0 {
            return Err(Error::InvalidParameter {
                name: "lambda_1, lambda_2",
                reason: "at least one weight must be positive".to_string(),
            });
        }
        let frame = map.frame();
        let grid = frame.grid();
        let blocked = map.blocked().to_vec();
        let mut goal_cell = clamped_cell(&frame, &goal)?;
        if blocked[grid.index_inside(goal_cell)] {
            let mut best = (f64::INFINITY, None);
            grid.for_each_cell(|i, c| {
                let d = (frame.world_from_cell(c) - goal).norm_squared();
                if !blocked[i] && d < best.0 {
                    best = (d, Some(c));
                }
            });
            goal_cell = best.1.ok_or_else(|| Error::InvalidData {
                what: "coastal navigation",
                reason: "every cell of the map is inside a solid".to_string(),
            })?;
        }
        let i_max = map.max_gain();
        let cost: Vec<f64> = map
            .values()
            .iter()
            .map(|&i| {
                let lacking = if i_max > 0.0 { 1.0 - i / i_max } else { 1.0 };
                lambda_1 + lambda_2 * lacking.clamp(0.0, 1.0)
            })
            .collect();
        let ctg = CostToGo::new(grid, &cost, &blocked, goal_cell)?;
        Ok(Coastal {
            frame,
            blocked,
            ctg,
            speed,
            goal,
            lambda: (lambda_1, lambda_2),
        })
    }

    /// The cost-to-go of every cell and the best move from it.
    pub fn cost_to_go(&self) -> &CostToGo<D> {
        &self.ctg
    }

    /// The goal cell the paths lead to.
    pub fn goal_cell(&self) -> Cell<D> {
        self.ctg.goal()
    }

    /// The weights `(lambda_1, lambda_2)`.
    pub fn lambdas(&self) -> (f64, f64) {
        self.lambda
    }

    /// The planned path of cells from a world point (clamped into the grid) to the goal cell.
    pub fn path(&self, from: &Point<D>) -> Result<Vec<Cell<D>>> {
        self.ctg.path(clamped_cell(&self.frame, from)?)
    }

    /// The axis move to take from `cell`, `None` in the goal's cell.
    fn step(&self, cell: Cell<D>) -> Result<Option<[i64; D]>> {
        let grid = self.frame.grid();
        let unreachable = || Error::InvalidData {
            what: "coastal navigation",
            reason: format!("no free path from cell {cell} to the goal"),
        };
        if cell == self.ctg.goal() {
            return Ok(None);
        }
        if !self.blocked[grid.index_inside(cell)] {
            return self.ctg.best_move(cell)?.map(Some).ok_or_else(unreachable);
        }
        // Inside a solid: out through the free neighbour nearest the goal.
        let mut best = (f64::INFINITY, None);
        for k in 0..D {
            for s in [-1i64, 1] {
                let mut d = [0i64; D];
                d[k] = s;
                if let Some(u) = grid.offset(cell, d) {
                    let v = self.ctg.values()[grid.index_inside(u)];
                    if v < best.0 {
                        best = (v, Some(d));
                    }
                }
            }
        }
        if best.1.is_some() {
            return Ok(best.1);
        }
        // Deeper inside: towards the nearest cell (in axis steps) from which the goal can be
        // reached, found by a breadth-first search through the solid.
        self.out_of_solid(cell).map(Some).ok_or_else(unreachable)
    }

    /// The first axis move of a shortest axis path from `cell` to a cell with a finite
    /// cost-to-go, if there is one.
    fn out_of_solid(&self, cell: Cell<D>) -> Option<[i64; D]> {
        let grid = self.frame.grid();
        let start = grid.index_inside(cell);
        let mut seen = std::collections::HashSet::from([start]);
        // Each cell to visit, with the first move of the path that reached it.
        let mut queue = std::collections::VecDeque::from([(cell, None::<[i64; D]>)]);
        while let Some((c, via)) = queue.pop_front() {
            for k in 0..D {
                for s in [-1i64, 1] {
                    let mut d = [0i64; D];
                    d[k] = s;
                    let Some(u) = grid.offset(c, d) else {
                        continue;
                    };
                    let i = grid.index_inside(u);
                    if !seen.insert(i) {
                        continue;
                    }
                    let move_ = via.unwrap_or(d);
                    if self.ctg.values()[i].is_finite() {
                        return Some(move_);
                    }
                    queue.push_back((u, Some(move_)));
                }
            }
        }
        None
    }
}

impl<const D: usize> Policy<D> for Coastal<D> {
    fn velocity(
        &mut self,
        belief: &BeliefFeatures<D>,
        direction: &Vector<D>,
        _rng: &mut dyn Rng,
    ) -> Result<Vector<D>> {
        let cell = clamped_cell(&self.frame, &belief.map)?;
        let d = match self.step(cell)? {
            Some(d) => Vector::<D>::from_fn(|k, _| d[k] as f64),
            None => {
                let to_goal = self.goal - belief.map;
                if to_goal.norm() > 1e-12 {
                    to_goal
                } else {
                    *direction
                }
            }
        };
        Ok(self.speed.velocity(&d, &belief.map))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::sensing::BoxWorld;
    use haptic_core::{Point2, Point3, Vector2};
    use rand::SeedableRng;

    /// A 1 m cube room of 5 cm cells with a table 0.35 m x 0.35 m in its middle, its top at
    /// 0.425 m; its faces, edges and corners run through cell centres (its legs reach below
    /// the room), and sensing is crisp: a feature one cell away is not felt, as with the
    /// thesis's 1 cm range at 1 cm cells.
    fn table_room() -> (FeatureSensor<3>, AxisBox<3>) {
        let table = AxisBox::new(
            Point3::new(0.325, 0.325, -1.0),
            Point3::new(0.675, 0.675, 0.425),
        )
        .unwrap();
        let sensor = FeatureSensor::new(BoxWorld::new(vec![table]), 1000.0).unwrap();
        let room = AxisBox::new(Point3::origin(), Point3::new(1.0, 1.0, 1.0)).unwrap();
        (sensor, room)
    }

    #[test]
    fn gain_ranks_corners_then_edges_then_surfaces_then_air() {
        let (sensor, room) = table_room();
        let map = InformationGainMap::new(&sensor, room, 0.05).unwrap();
        assert_eq!(map.frame().grid().dims(), [20, 20, 20]);
        // The cells at a top corner, at the middle of a top edge, at the middle of the top,
        // and high in a far corner of the room.
        let g = |x, y, z| map.gain_at(&Point3::new(x, y, z)).unwrap();
        let corner = g(0.675, 0.675, 0.425);
        let edge = g(0.525, 0.675, 0.425);
        let surface = g(0.525, 0.525, 0.425);
        let air = g(0.025, 0.025, 0.975);
        assert!(
            corner > edge && edge > surface && surface > air,
            "{corner} {edge} {surface} {air}"
        );
        // Air rules out every contact cell (their vectors share no entry with air's, JSD = 1
        // bit) and nothing else: I = ln(N_free / N_air). The table's boundary holds 8 x 8 top
        // cells and 8 layers of a 28-cell ring, its interior 6 x 6 x 8 cells.
        let (contact, inside): (f64, f64) = (64.0 + 8.0 * 28.0, 6.0 * 6.0 * 8.0);
        let free = 8000.0 - inside;
        assert!(
            (air - (free / (free - contact)).ln()).abs() < 1e-12,
            "{air}"
        );
        // The contact types differ far less than contact and air do.
        assert!(air < 0.02 * surface, "{air} vs {surface}");
        assert_eq!(corner, map.max_gain());
        assert!(corner <= map.prior_entropy());
        // Inside the table: blocked, no gain.
        assert_eq!(g(0.5, 0.5, 0.2), 0.0);
        assert!(map.blocked()[map.frame().grid().index_inside(Cell::at([10, 10, 4]))]);
        // The top view holds the corner's value at the corner's column.
        assert_eq!(map.max_over_z()[13 + 20 * 13], corner);
        assert_eq!(map.layer_z(8).unwrap()[13 + 20 * 13], corner);
        assert!(map.layer_z(20).is_err());
    }

    /// `I(x)` by the definition: the posterior over every prior cell, `O(N^2)`.
    fn direct<const D: usize>(
        sensor: &FeatureSensor<D>,
        frame: &GridFrame<D>,
        prior: &AxisBox<D>,
    ) -> Vec<f64> {
        let world = sensor.world();
        let cells: Vec<Point<D>> = frame
            .grid()
            .cells()
            .map(|c| frame.world_from_cell(c))
            .collect();
        let support: Vec<&Point<D>> = cells
            .iter()
            .filter(|p| !world.in_solid(**p) && prior.contains(**p))
            .collect();
        cells
            .iter()
            .map(|p| {
                if world.in_solid(*p) {
                    return 0.0;
                }
                let reading = sensor.reading(sensor.expected(*p));
                let w: Vec<f64> = support.iter().map(|q| reading.likelihood(**q)).collect();
                let z: f64 = w.iter().sum();
                let post: Vec<f64> = w.iter().map(|w| w / z).collect();
                (support.len() as f64).ln() - haptic_core::logspace::entropy(&post)
            })
            .collect()
    }

    #[test]
    fn grouping_matches_the_direct_computation() {
        let table = AxisBox::new(Point2::new(0.325, 0.225), Point2::new(0.775, 0.425)).unwrap();
        let sensor = FeatureSensor::new(BoxWorld::new(vec![table]), 30.0).unwrap();
        let room = AxisBox::new(Point2::origin(), Point2::new(1.2, 0.8)).unwrap();
        for prior in [
            room,
            AxisBox::new(Point2::new(0.0, 0.3), Point2::new(1.2, 0.8)).unwrap(),
        ] {
            let map = InformationGainMap::with_prior(&sensor, room, 0.05, prior).unwrap();
            assert_eq!(map.frame().grid().dims(), [24, 16]);
            assert!(map.groups() < 200, "{} groups", map.groups()); // symmetry pays
            let reference = direct(&sensor, &map.frame(), &prior);
            for (a, b) in map.values().iter().zip(&reference) {
                // Grouping replaces vectors by one within 1e-9 of them.
                assert!((a - b).abs() < 1e-6, "{a} vs {b}");
            }
            assert!(map.max_gain() > 1.0, "{}", map.max_gain());
        }
        let nowhere = AxisBox::new(Point2::new(0.4, 0.25), Point2::new(0.7, 0.4)).unwrap();
        assert!(InformationGainMap::with_prior(&sensor, room, 0.05, nowhere).is_err());
        assert!(InformationGainMap::new(&sensor, room, 0.0).is_err());
        assert!(InformationGainMap::new(&sensor, room, f64::NAN).is_err());
    }

    /// A 2D room 2 m x 1 m of 5 cm cells with a table against the lower wall, its top edge on
    /// the cell centres of row 8 from x = 10 to 29.
    fn corridor() -> InformationGainMap<2> {
        let table = AxisBox::new(Point2::new(0.525, -0.5), Point2::new(1.475, 0.425)).unwrap();
        let sensor = FeatureSensor::new(BoxWorld::new(vec![table]), 40.0).unwrap();
        let room = AxisBox::new(Point2::origin(), Point2::new(2.0, 1.0)).unwrap();
        InformationGainMap::new(&sensor, room, 0.05).unwrap()
    }

    /// Runs the policy from `start` with one-cell steps until it reaches the goal cell.
    fn run(policy: &mut Coastal<2>, start: Point2) -> Vec<Cell> {
        let frame = policy.frame;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut at = start;
        let mut cells = vec![frame.cell_from_world(&at).unwrap()];
        for _ in 0..200 {
            let belief = BeliefFeatures {
                map: at,
                entropy: 0.0,
            };
            let v = policy
                .velocity(&belief, &Vector2::zeros(), &mut rng)
                .unwrap();
            at += v;
            let c = frame.cell_from_world(&at).unwrap();
            cells.push(c);
            if c == policy.goal_cell() {
                break;
            }
        }
        cells
    }

    #[test]
    fn without_information_it_takes_a_shortest_path() {
        let map = corridor();
        let speed = SpeedLaw::new(Point2::new(1.775, 0.625), 1.0, 0.05, 0.05).unwrap();
        let mut coastal = Coastal::new(&map, speed, 1.0, 0.0).unwrap();
        // Start and goal share the row y = 12; the only shortest path is that row.
        let cells = run(&mut coastal, Point2::new(0.225, 0.625));
        assert_eq!(cells.len(), 1 + 31);
        assert!(cells.iter().all(|c| c.y() == 12));
        assert_eq!(*cells.last().unwrap(), Cell::new(35, 12));
        assert_eq!(coastal.cost_to_go().value(Cell::new(4, 12)).unwrap(), 31.0);
    }

    #[test]
    fn with_much_information_it_follows_the_table_edge() {
        let map = corridor();
        let speed = SpeedLaw::new(Point2::new(1.775, 0.625), 1.0, 0.05, 0.05).unwrap();
        let mut coastal = Coastal::new(&map, speed, 0.01, 1.0).unwrap();
        let cells = run(&mut coastal, Point2::new(0.225, 0.625));
        assert_eq!(*cells.last().unwrap(), Cell::new(35, 12));
        // It goes down to the row just above the table top (y = 8) and along it.
        let along_top = cells
            .iter()
            .filter(|c| c.y() == 8 && (10..30).contains(&c.x()))
            .count();
        assert_eq!(along_top, 20, "{cells:?}");
        assert!(cells.len() > 1 + 31);
        // The straight route costs more under this weighting than the one taken.
        let cost = |path: &[Cell]| -> f64 {
            path[1..]
                .iter()
                .map(|c| 0.01 + (1.0 - map.gain(*c).unwrap() / map.max_gain()))
                .sum()
        };
        let straight: Vec<Cell> = (4..=35).map(|x| Cell::new(x, 12)).collect();
        assert!(cost(&cells) < cost(&straight));
        let v = coastal.cost_to_go().value(Cell::new(4, 12)).unwrap();
        assert!((v - cost(&cells)).abs() < 1e-9);
    }

    #[test]
    fn goals_in_solids_and_believed_positions_in_solids() {
        let map = corridor();
        // The goal on the table top: planned to the free cell just above it.
        let speed = SpeedLaw::new(Point2::new(1.01, 0.39), 1.0, 0.05, 0.05).unwrap();
        let mut coastal = Coastal::new(&map, speed, 1.0, 0.0).unwrap();
        assert_eq!(coastal.goal_cell(), Cell::new(20, 8));
        // Believed inside the table at (0.575, 0.225), cell (11, 4): its one free neighbour,
        // (10, 4) on the table's side, is the way out. Deep inside, at cell (20, 4), no
        // neighbour is free: the way out is the shortest through the table.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let belief = BeliefFeatures {
            map: Point2::new(0.575, 0.225),
            entropy: 0.0,
        };
        let v = coastal
            .velocity(&belief, &Vector2::zeros(), &mut rng)
            .unwrap();
        assert_eq!(v, Vector2::new(-0.05, 0.0));
        let deep = BeliefFeatures {
            map: Point2::new(1.01, 0.225),
            entropy: 0.0,
        };
        // Deep inside it heads out the shortest way: up to the table top, four cells away.
        let mut at = deep;
        for _ in 0..4 {
            let v = coastal.velocity(&at, &Vector2::zeros(), &mut rng).unwrap();
            assert_eq!(v, Vector2::new(0.0, 0.05));
            at.map += v;
        }
        let blocked = map.blocked()[map.frame().grid().index(Cell::new(20, 8)).unwrap()];
        assert!(!blocked, "the cell above the table top is free");
        // Off the grid: clamped.
        let off = BeliefFeatures {
            map: Point2::new(-3.0, 0.625),
            entropy: 0.0,
        };
        let v = coastal.velocity(&off, &Vector2::zeros(), &mut rng).unwrap();
        assert!((v.norm() - 0.05).abs() < 1e-12);
        let nan = BeliefFeatures {
            map: Point2::new(f64::NAN, 0.0),
            entropy: 0.0,
        };
        assert!(coastal.velocity(&nan, &Vector2::zeros(), &mut rng).is_err());
        // Bad weights.
        for (a, b) in [
            (0.0, 0.0),
            (-1.0, 1.0),
            (1.0, f64::NAN),
            (f64::INFINITY, 0.0),
        ] {
            assert!(Coastal::new(&map, speed, a, b).is_err());
        }
    }
}
