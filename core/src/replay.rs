//! Replaying recorded steps: the one way every backend takes a step of a scenario (a measured
//! whole-cell move, then a reading), and the wall log-likelihood on a frame by which the
//! backends whose states are world points weigh a reading.
//!
//! [`ScenarioStep`] is implemented by every backend in its own crate: the grid backends
//! (`HistogramFilter`, `JointHistogram`, `MeasurementMemoryFilter`) predict with the move and
//! update with the reading; the point-mass filter and the point particle filter move by the
//! displacement on their frame, apply the move's noise kernel, and weigh by
//! [`wall_log_likelihood`]. [`Scenario::run`](crate::scenario::Scenario::run) and
//! [`Scenario::replay`](crate::scenario::Scenario::replay) (behind the `serde` feature) drive
//! any of them through a scenario file's steps.
//!
//! ```
//! use haptic_core::replay::{Step, wall_log_likelihood};
//! use haptic_core::{ContactSensor, Grid2, GridFrame, GridMove, Point2, Reading};
//!
//! // A step of a 4x3 room: one cell right, then the right wall is felt.
//! let step = Step {
//!     motion: GridMove::shift(1, 0),
//!     reading: Reading::walls([None, Some(true), None, None]),
//! };
//! let frame = GridFrame::unit(Grid2::new(4, 3)?);
//! let sensor = ContactSensor::new(0, 0.9, 0.05)?;
//! let log_l = wall_log_likelihood(sensor, frame, &step.reading.walls);
//! assert_eq!(log_l(&Point2::new(3.5, 1.5)), 0.9f64.ln()); // in the last column
//! assert_eq!(log_l(&Point2::new(1.5, 1.5)), 0.05f64.ln());
//! assert_eq!(log_l(&Point2::new(4.5, 1.5)), f64::NEG_INFINITY); // off the grid
//! # Ok::<(), haptic_core::Error>(())
//! ```

use crate::error::Result;
use crate::geometry::{GridFrame, Point};
use crate::map::GridMap;
use crate::world::{ContactSensor, GridMove, Reading, WallFactors, WallReadings};

/// One validated step of a scenario: a move, then a reading.
#[derive(Clone, Debug, PartialEq)]
pub struct Step<const D: usize = 2> {
    /// The move (measured or commanded, as [`GridMove::model`] says).
    pub motion: GridMove<D>,
    /// The measurement taken after it.
    pub reading: Reading<D>,
}

/// A filter that takes the steps of a scenario: each step's move, then its reading.
///
/// `sensor` is the scenario's sensor. A filter built with a sensor of its own (the grid
/// backends) weighs the readings by that one, so that recorded steps can be replayed under
/// another sensor model; a filter without one (the point-mass and particle filters, which take
/// likelihoods) weighs the wall readings by `sensor`.
///
/// On error the filter is as it was after its last successful update: the step's move may have
/// been applied when its reading is refused.
///
/// A toy implementation: the agent alone on a corridor of cells, moved by whole cells (a step
/// with a noise kernel is refused), weighed by the wall readings.
///
/// ```
/// use haptic_core::replay::{ScenarioStep, Step};
/// use haptic_core::{
///     Cell, ContactSensor, Error, EvidenceSource, Grid1, GridMove, Reading, Result, WallReadings,
/// };
///
/// struct Corridor {
///     grid: Grid1,
///     mass: Vec<f64>,
/// }
///
/// impl ScenarioStep<1> for Corridor {
///     fn apply_step(&mut self, step: &Step<1>, sensor: ContactSensor) -> Result<()> {
///         if step.motion.noise.is_some() {
///             return Err(Error::InvalidParameter {
///                 name: "noise",
///                 reason: "the corridor moves by whole cells only".into(),
///             });
///         }
///         step.reading.ensure_objects(0)?;
///         let mut next = vec![0.0; self.mass.len()];
///         for (from, &m) in self.mass.iter().enumerate() {
///             let to = from as i64 + step.motion.delta[0];
///             if let Some(to) = usize::try_from(to).ok().filter(|&t| t < next.len()) {
///                 next[to] = m * sensor.wall_likelihood(self.grid, &step.reading.walls, Cell([to]));
///             }
///         }
///         let z: f64 = next.iter().sum();
///         if z <= 0.0 {
///             return Err(Error::ZeroEvidence { during: EvidenceSource::Measurement });
///         }
///         self.mass = next.into_iter().map(|m| m / z).collect();
///         Ok(())
///     }
/// }
///
/// let mut c = Corridor { grid: Grid1::new(3)?, mass: vec![1.0 / 3.0; 3] };
/// let step = Step {
///     motion: GridMove::by([1]),
///     reading: Reading::of_walls(WallReadings([[None, Some(true)]])),
/// };
/// c.apply_step(&step, ContactSensor::perfect(0))?;
/// assert_eq!(c.mass, [0.0, 0.0, 1.0]);
/// # Ok::<(), haptic_core::Error>(())
/// ```
pub trait ScenarioStep<const D: usize> {
    /// Applies `step`: its move, then its reading, read by `sensor` unless the filter has a
    /// sensor of its own. Errors are the filter's (a move or reading that leaves no possible
    /// state is [`Error::ZeroEvidence`](crate::Error::ZeroEvidence)).
    fn apply_step(&mut self, step: &Step<D>, sensor: ContactSensor) -> Result<()>;
}

/// The log-likelihood of the wall readings `walls` by `sensor` at a world point of `frame`:
/// that of the cell containing the point, `-inf` off the grid.
///
/// It is formed in log space from [`ContactSensor::wall_log_factors`], so that products of
/// tiny sensor probabilities do not underflow: the log-likelihood at a cell is the sum over
/// axes `k` of the factor of its coordinate along `k`.
pub fn wall_log_likelihood<const D: usize>(
    sensor: ContactSensor,
    frame: GridFrame<D>,
    walls: &WallReadings<D>,
) -> impl Fn(&Point<D>) -> f64 + Clone + Send + Sync + use<D> {
    let mut factors = WallFactors::new(frame.grid());
    sensor.wall_log_factors(frame.grid(), walls, &mut factors);
    move |p: &Point<D>| {
        frame.cell_from_world(p).map_or(f64::NEG_INFINITY, |c| {
            (0..D)
                .map(|k| {
                    factors
                        .axis(k)
                        .get(c.0[k])
                        .copied()
                        .unwrap_or(f64::NEG_INFINITY)
                })
                .sum()
        })
    }
}

/// [`wall_log_likelihood`] on a known map: the log-likelihood of `walls` at the cell of `frame`
/// that contains the point, read against the map's obstacles as well as the room's edges
/// ([`ContactSensor::wall_log_likelihood_on`]); `-inf` off the grid and on occupied cells.
///
/// Cells away from every obstacle take the separable form of [`wall_log_likelihood`]; the
/// cells next to one are looked up in a table of the map's border cells built here, once per
/// reading. Building it costs the border cells and the runs of occupied cells, not the grid;
/// a look-up is a binary search in each.
pub fn wall_log_likelihood_on<const D: usize>(
    sensor: ContactSensor,
    frame: GridFrame<D>,
    map: &GridMap<D>,
    walls: &WallReadings<D>,
) -> impl Fn(&Point<D>) -> f64 + Clone + Send + Sync + use<D> {
    let bare = wall_log_likelihood(sensor, frame, walls);
    let grid = frame.grid();
    let occupied: Vec<std::ops::Range<usize>> = map.occupied_runs().to_vec();
    // In index order, as the map lists its border cells.
    let border: Vec<(usize, f64)> = map
        .border_cells()
        .iter()
        .map(|b| (b.index, sensor.wall_log_likelihood_on(map, walls, b.cell)))
        .collect();
    move |p: &Point<D>| {
        let Some(c) = frame.cell_from_world(p) else {
            return f64::NEG_INFINITY;
        };
        let i = grid.index_inside(c);
        // The last run starting at or before `i`, if it holds `i`.
        let runs_before = occupied.partition_point(|r| r.start <= i);
        if runs_before > 0 && occupied[runs_before - 1].contains(&i) {
            return f64::NEG_INFINITY;
        }
        match border.binary_search_by_key(&i, |&(j, _)| j) {
            Ok(k) => border[k].1,
            Err(_) => bare(p),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Point3;
    use crate::grid::Grid3;

    /// Two walls felt by a sensor that detects a contact with probability `1e-310` (a
    /// subnormal: the product of two such underflows to zero): the log-likelihood is the sum of
    /// the logarithms, one per wall.
    #[test]
    fn tiny_probabilities_do_not_underflow() {
        let sensor = ContactSensor::new(0, 1e-310, 0.5).unwrap();
        let frame = GridFrame::new(
            Grid3::new(3, 2, 2).unwrap(),
            0.5,
            Point3::new(1.0, 0.0, 0.0),
        )
        .unwrap();
        let walls = WallReadings([[Some(true), None], [Some(true), None], [None, None]]);
        let log_l = wall_log_likelihood(sensor, frame, &walls);
        let at = |x: f64, y: f64, z: f64| log_l(&Point3::new(x, y, z));
        assert_eq!(1e-310f64 * 1e-310, 0.0);
        // Cell (0, 0, 1) touches both walls; cell (1, 0, 0) the y_min wall only.
        assert_eq!(at(1.1, 0.1, 0.6), 2.0 * 1e-310f64.ln());
        assert_eq!(at(1.6, 0.1, 0.1), 0.5f64.ln() + 1e-310f64.ln());
        // Off the frame (below its origin, past its far edge): impossible.
        assert_eq!(at(0.9, 0.1, 0.1), f64::NEG_INFINITY);
        assert_eq!(at(1.1, 0.1, 1.0), f64::NEG_INFINITY);
    }

    /// On a map, every cell centre takes the per-cell rule of the sensor, and occupied cells
    /// and points off the grid are impossible.
    #[test]
    fn map_walls_follow_the_per_cell_rule() {
        use crate::grid::{Cell, Grid2, Wall};
        let grid = Grid2::new(7, 5).unwrap();
        let map = GridMap::from_boxes(
            grid,
            &[
                (Cell::new(2, 1), Cell::new(3, 2)),
                (Cell::new(6, 4), Cell::new(6, 4)),
                (Cell::new(0, 4), Cell::new(1, 4)),
            ],
        )
        .unwrap();
        let frame = GridFrame::new(grid, 0.5, crate::geometry::Point2::new(-1.0, 2.0)).unwrap();
        let sensor = ContactSensor::new(0, 0.9, 0.05).unwrap();
        let mut walls = WallReadings::NONE;
        walls.set(Wall::X_MIN, Some(false));
        walls.set(Wall::X_MAX, Some(true));
        walls.set(Wall::Y_MAX, Some(true));
        let log_l = wall_log_likelihood_on(sensor, frame, &map, &walls);
        let mut touched_an_obstacle = 0;
        for c in grid.cells() {
            let got = log_l(&frame.world_from_cell(c));
            if map.is_occupied(c) {
                assert_eq!(got, f64::NEG_INFINITY, "{c}");
                continue;
            }
            let want = sensor.wall_log_likelihood_on(&map, &walls, c);
            assert_eq!(got, want, "{c}");
            touched_an_obstacle += usize::from(
                want != sensor.wall_log_likelihood_on(&GridMap::empty(grid), &walls, c),
            );
        }
        assert!(touched_an_obstacle >= 4);
        assert_eq!(
            log_l(&crate::geometry::Point2::new(-1.1, 2.1)),
            f64::NEG_INFINITY
        );
    }
}
