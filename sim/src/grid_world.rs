//! The simulated contact world on a grid, in one to three dimensions: the true agent and object
//! cells behind the readings a grid filter is given, and a seeded random walk through it.
//!
//! ```
//! use haptic_core::{Cell, ContactSensor, Grid2, GridMove, Wall};
//! use haptic_sim::grid_world::{GridWorld, RandomWalk};
//! use rand::SeedableRng;
//!
//! // An agent in the corner of a 6 x 4 room with one object, read by a perfect sensor.
//! let grid = Grid2::new(6, 4)?;
//! let sensor = ContactSensor::perfect(1);
//! let mut world = GridWorld::new(grid, sensor, Cell::new(0, 0), vec![Cell::new(2, 1)])?;
//! // Into the wall: the agent stays and the measured move is zero.
//! assert_eq!(world.try_move([-1, 0]), GridMove::stay());
//! // One cell east: it moves, and now touches the object and the bottom wall.
//! assert_eq!(world.try_move([1, 0]), GridMove::shift(1, 0));
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
//! let reading = world.sense(&mut rng);
//! assert_eq!(reading.contacts, vec![Some(true)]);
//! assert_eq!(reading.walls.get(Wall::DOWN), Some(true));
//! assert_eq!(reading.walls.get(Wall::LEFT), Some(false));
//!
//! // A seeded random walk among three objects, its start known to the corner box.
//! let mut walk = RandomWalk::new(Grid2::new(10, 10)?, 3, 5)?;
//! let (agent, objects) = walk.priors()?;
//! assert!(agent.at(walk.world().agent()) > 0.0 && objects.len() == 3);
//! let (mv, reading) = walk.step();
//! assert!(mv.delta != [0, 0] && reading.contacts.len() == 3);
//! # Ok::<(), haptic_sim::Error>(())
//! ```
//!
//! [`GridWorld`] holds the truth: the grid, the sensor, the agent's cell and the objects'
//! cells. The agent moves by whole cells and stays put when a move would leave the grid
//! ([`GridWorld::try_move`]); a reading ([`GridWorld::sense`]) draws every object's contact
//! and then every wall's with `rng.random_bool(p)`, `p` the sensor's detection probability
//! when touching and its false-alarm probability when not. [`RandomWalk`] owns a world and
//! its generator and walks it at random, one cell per step, reading the objects with the sensor
//! and the walls exactly; it is the history the filters are timed on.

use haptic_core::{
    BayesFilter, Cell, ContactSensor, Grid, GridMarginal, GridMove, Reading, Wall, WallReadings,
};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{Error, Result};

/// The true world a simulated agent lives in: a grid, a contact sensor, the agent's cell and
/// the objects' cells (static).
#[derive(Clone, Debug, PartialEq)]
pub struct GridWorld<const D: usize> {
    grid: Grid<D>,
    sensor: ContactSensor,
    agent: Cell<D>,
    objects: Vec<Cell<D>>,
}

impl<const D: usize> GridWorld<D> {
    /// The agent at `agent` among `objects` on `grid`, read by `sensor`;
    /// [`OutOfGrid`](haptic_core::Error::OutOfGrid) if the agent or an object lies outside the
    /// grid.
    pub fn new(
        grid: Grid<D>,
        sensor: ContactSensor,
        agent: Cell<D>,
        objects: Vec<Cell<D>>,
    ) -> Result<Self> {
        grid.index(agent)?;
        for &o in &objects {
            grid.index(o)?;
        }
        Ok(GridWorld {
            grid,
            sensor,
            agent,
            objects,
        })
    }

    /// The grid.
    pub fn grid(&self) -> Grid<D> {
        self.grid
    }

    /// The sensor the readings are drawn from.
    pub fn sensor(&self) -> ContactSensor {
        self.sensor
    }

    /// The agent's cell.
    pub fn agent(&self) -> Cell<D> {
        self.agent
    }

    /// The objects' cells.
    pub fn objects(&self) -> &[Cell<D>] {
        &self.objects
    }

    /// Moves the agent by `delta` cells if the destination is on the grid; otherwise the agent
    /// stays where it is. Returns the measured move: `delta`, or the zero move when it stayed.
    pub fn try_move(&mut self, delta: [i64; D]) -> GridMove<D> {
        match self.grid.offset(self.agent, delta) {
            Some(c) => {
                self.agent = c;
                GridMove::by(delta)
            }
            None => GridMove::stay(),
        }
    }

    /// One reading of every object and then of every wall, each drawn with
    /// `rng.random_bool(p)` (`p` the detection probability when touching, the false-alarm
    /// probability when not).
    pub fn sense<R: Rng + ?Sized>(&self, rng: &mut R) -> Reading<D> {
        let contacts = self.sense_contacts(rng);
        let mut walls = WallReadings::NONE;
        for w in Wall::all(D) {
            walls.set(w, self.read(self.grid.touches(self.agent, w), rng));
        }
        Reading { contacts, walls }
    }

    /// One reading of every object, in order, each drawn as in [`GridWorld::sense`].
    pub fn sense_contacts<R: Rng + ?Sized>(&self, rng: &mut R) -> Vec<Option<bool>> {
        self.objects
            .iter()
            .map(|&o| self.read(self.sensor.in_contact(self.agent, o), rng))
            .collect()
    }

    /// The walls read exactly: each says whether the agent's cell lies along it.
    pub fn exact_walls(&self) -> WallReadings<D> {
        let mut walls = WallReadings::NONE;
        for w in Wall::all(D) {
            walls.set(w, Some(self.grid.touches(self.agent, w)));
        }
        walls
    }

    /// A reading drawn from the sensor given whether the agent touches what it reads.
    fn read<R: Rng + ?Sized>(&self, touching: bool, rng: &mut R) -> Option<bool> {
        let p = if touching {
            self.sensor.p_detect()
        } else {
            self.sensor.p_false()
        };
        Some(rng.random_bool(p))
    }
}

/// A box of cells, its lowest and highest corners.
type CellBox<const D: usize> = (Cell<D>, Cell<D>);

/// Whether `c` lies in the box `(lo, hi)`.
fn in_box<const D: usize>(c: Cell<D>, (lo, hi): CellBox<D>) -> bool {
    (0..D).all(|k| (lo.0[k]..=hi.0[k]).contains(&c.0[k]))
}

/// A seeded random walk of a simulated agent among objects at random cells: each step moves one
/// cell along every axis by -1, 0 or +1 (never all 0, never off the grid nor out of its
/// confinement, if any) and reads every object with the sensor and the walls exactly.
#[derive(Clone, Debug)]
pub struct RandomWalk<const D: usize> {
    world: GridWorld<D>,
    /// The box the start is known to.
    start: CellBox<D>,
    /// The box the agent stays in, if any.
    confined: Option<CellBox<D>>,
    rng: ChaCha8Rng,
}

impl<const D: usize> RandomWalk<D> {
    /// The side of the corner box the start of [`RandomWalk::new`] is known to (clipped to the
    /// grid).
    pub const CORNER_BOX: usize = 24;

    /// A walk on `grid` among `objects` objects at random cells, the agent starting at a random
    /// cell of the corner box of side [`RandomWalk::CORNER_BOX`] (clipped to the grid), read by
    /// a radius-1 sensor (detection 0.9, false alarm 0.02); `seed` fixes every draw.
    /// [`InvalidParameter`](Error::InvalidParameter) if the grid has a single cell (the agent
    /// could never move).
    pub fn new(grid: Grid<D>, objects: usize, seed: u64) -> Result<Self> {
        let dims = grid.dims();
        if dims.iter().all(|&n| n < 2) {
            return Err(Error::InvalidParameter {
                name: "grid",
                reason: format!("a walk needs room to move, not a single cell ({grid})"),
            });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let corner = |n: usize| n.min(Self::CORNER_BOX);
        let agent = Cell(std::array::from_fn(|k| {
            rng.random_range(0..corner(dims[k]))
        }));
        let objects = (0..objects)
            .map(|_| Cell(std::array::from_fn(|k| rng.random_range(0..dims[k]))))
            .collect();
        let sensor = ContactSensor::new(1, 0.9, 0.02)?;
        Ok(RandomWalk {
            world: GridWorld::new(grid, sensor, agent, objects)?,
            start: (Cell([0; D]), Cell(dims.map(|n| corner(n) - 1))),
            confined: None,
            rng,
        })
    }

    /// A walk whose start is known to the centred box of `side` cells per axis and that stays
    /// within `reach` cells of its start, among `objects` objects at random cells (the draws of
    /// [`RandomWalk::new`], then the start). The box must lie more than `reach` cells from every
    /// wall, so that no start cell's trajectory comes near one: the walls then tell the start
    /// cells nothing, and the live region of a filter that keeps only the cells the start can
    /// be in stays the box. [`InvalidParameter`](Error::InvalidParameter) if the box does not
    /// fit, if `side` is 0, or if `reach` is 0 (the agent could never move).
    pub fn centred(
        grid: Grid<D>,
        objects: usize,
        side: usize,
        reach: usize,
        seed: u64,
    ) -> Result<Self> {
        let dims = grid.dims();
        let invalid = |name, reason: String| Err(Error::InvalidParameter { name, reason });
        if side == 0 {
            return invalid("side", "the start box needs at least one cell".into());
        }
        if reach == 0 {
            return invalid("reach", "a walk confined to its start cannot move".into());
        }
        if dims.iter().any(|&n| n < side + 2 * (reach + 1)) {
            return invalid(
                "side",
                format!(
                    "a box of {side} cells more than {reach} cells from the walls does not fit inside {grid}"
                ),
            );
        }
        let mut walk = Self::new(grid, objects, seed)?;
        let lo = Cell(dims.map(|n| (n - side) / 2));
        let hi = Cell(lo.0.map(|l| l + side - 1));
        let agent = Cell(std::array::from_fn(|k| {
            walk.rng.random_range(lo.0[k]..=hi.0[k])
        }));
        walk.world.agent = agent;
        walk.start = (lo, hi);
        walk.confined = Some((
            Cell(agent.0.map(|c| c - reach)),
            Cell(agent.0.map(|c| c + reach)),
        ));
        Ok(walk)
    }

    /// The true world the walk moves through.
    pub fn world(&self) -> &GridWorld<D> {
        &self.world
    }

    /// The sensor the readings are drawn from.
    pub fn sensor(&self) -> ContactSensor {
        self.world.sensor
    }

    /// The box the agent stays in, as its lowest and highest cells; `None` if it roams the
    /// whole grid.
    pub fn confinement(&self) -> Option<(Cell<D>, Cell<D>)> {
        self.confined
    }

    /// The priors of a filter that follows the walk: the agent uniform over the box its start
    /// is known to, every object uniform over the grid.
    pub fn priors(&self) -> Result<(GridMarginal<D>, Vec<GridMarginal<D>>)> {
        let grid = self.world.grid;
        let agent = GridMarginal::uniform_box(grid, self.start.0, self.start.1)?;
        Ok((
            agent,
            vec![GridMarginal::uniform(grid); self.world.objects.len()],
        ))
    }

    /// One step of the walk: the measured move and the reading after it (every object read
    /// with the sensor, the walls read exactly).
    pub fn step(&mut self) -> (GridMove<D>, Reading<D>) {
        let delta = loop {
            let d: [i64; D] = std::array::from_fn(|_| self.rng.random_range(-1i64..=1));
            let to = self.world.grid.offset(self.world.agent, d);
            let kept = to.is_some_and(|c| self.confined.is_none_or(|b| in_box(c, b)));
            if d != [0; D] && kept {
                break d;
            }
        };
        let mv = self.world.try_move(delta);
        let contacts = self.world.sense_contacts(&mut self.rng);
        let walls = self.world.exact_walls();
        (mv, Reading { contacts, walls })
    }

    /// Drives `filter` along `steps` steps of the walk: each step's move, then its reading.
    pub fn drive<F>(&mut self, filter: &mut F, steps: usize) -> Result<()>
    where
        F: BayesFilter<D, Control = GridMove<D>, Measurement = Reading<D>>,
    {
        for _ in 0..steps {
            let (mv, reading) = self.step();
            filter.predict(&mv)?;
            filter.update(&reading)?;
        }
        Ok(())
    }
}

/// A step that keeps the set of displacements a filter has seen fixed: one cell along x, the
/// other way each call (`sign` flips and gives the direction), then a no-contact reading of all
/// `objects` objects.
pub fn back_and_forth<const D: usize, F>(
    filter: &mut F,
    sign: &mut i64,
    objects: usize,
) -> Result<()>
where
    F: BayesFilter<D, Control = GridMove<D>, Measurement = Reading<D>>,
{
    *sign = -*sign;
    let mut d = [0; D];
    d[0] = *sign;
    filter.predict(&GridMove::by(d))?;
    filter.update(&Reading::contacts(vec![Some(false); objects]))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::{Belief, Grid2, Grid3, SlamBelief};
    use haptic_histogram::JointHistogram;

    fn corner_world(sensor: ContactSensor) -> GridWorld<2> {
        let grid = Grid2::new(5, 4).unwrap();
        GridWorld::new(
            grid,
            sensor,
            Cell::new(0, 0),
            vec![Cell::new(1, 1), Cell::new(4, 3)],
        )
        .unwrap()
    }

    #[test]
    fn cells_off_the_grid_are_errors() {
        let grid = Grid2::new(5, 4).unwrap();
        let sensor = ContactSensor::perfect(0);
        let off = Cell::new(5, 0);
        for (agent, objects) in [(off, vec![]), (Cell::new(0, 0), vec![Cell::new(1, 1), off])] {
            let e = GridWorld::new(grid, sensor, agent, objects).unwrap_err();
            assert!(
                matches!(e, Error::Core(haptic_core::Error::OutOfGrid { .. })),
                "{e}"
            );
        }
        assert!(RandomWalk::new(Grid2::new(1, 1).unwrap(), 1, 0).is_err());
        let big = Grid2::new(40, 40).unwrap();
        assert!(RandomWalk::centred(big, 1, 16, 12, 0).is_err()); // 16 + 2 * 13 > 40
        assert!(RandomWalk::centred(big, 1, 16, 0, 0).is_err());
        assert!(RandomWalk::centred(big, 1, 0, 4, 0).is_err());
        assert!(RandomWalk::centred(big, 1, 16, 11, 0).is_ok());
    }

    #[test]
    fn a_move_off_the_grid_leaves_the_agent_and_measures_zero() {
        let mut world = corner_world(ContactSensor::perfect(0));
        for delta in [[-1, 0], [0, -1], [-1, -1], [5, 0], [0, 4]] {
            assert_eq!(world.try_move(delta), GridMove::stay(), "{delta:?}");
            assert_eq!(world.agent(), Cell::new(0, 0));
        }
        assert_eq!(world.try_move([4, 3]), GridMove::shift(4, 3));
        assert_eq!(world.agent(), Cell::new(4, 3));
        assert_eq!(world.try_move([1, 0]), GridMove::stay());
        assert_eq!(world.try_move([-1, -1]), GridMove::shift(-1, -1));
        assert_eq!(world.agent(), Cell::new(3, 2));
    }

    #[test]
    fn a_perfect_sensor_reads_the_truth() {
        let mut world = corner_world(ContactSensor::perfect(0));
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let truth = |world: &GridWorld<2>| {
            let contacts = world
                .objects()
                .iter()
                .map(|&o| Some(o == world.agent()))
                .collect();
            Reading {
                contacts,
                walls: world.exact_walls(),
            }
        };
        for delta in [[0, 0], [1, 1], [1, 0], [2, 2], [0, -1]] {
            world.try_move(delta);
            assert_eq!(world.sense(&mut rng), truth(&world), "at {}", world.agent());
        }
        assert_eq!(world.agent(), Cell::new(4, 2));
        let walls = world.exact_walls();
        assert_eq!(walls.get(Wall::RIGHT), Some(true));
        assert_eq!(walls.get(Wall::UP), Some(false));
    }

    #[test]
    fn readings_follow_the_sensor_probabilities() {
        let world = corner_world(ContactSensor::new(1, 0.8, 0.1).unwrap());
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let n = 4000;
        let mut hits = [0usize; 2];
        for _ in 0..n {
            let reading = world.sense(&mut rng);
            for (h, c) in hits.iter_mut().zip(&reading.contacts) {
                *h += usize::from(c.unwrap());
            }
        }
        // Object 0 is touched (p 0.8), object 1 is not (p 0.1).
        let freq = hits.map(|h| h as f64 / n as f64);
        assert!(
            (freq[0] - 0.8).abs() < 0.03 && (freq[1] - 0.1).abs() < 0.03,
            "{freq:?}"
        );
    }

    #[test]
    fn the_walk_stays_on_the_grid_and_in_its_confinement() {
        let grid = Grid2::new(40, 40).unwrap();
        let mut walk = RandomWalk::centred(grid, 2, 6, 3, 9).unwrap();
        let (lo, hi) = walk.confinement().unwrap();
        assert_eq!(
            lo.0.iter()
                .zip(hi.0)
                .map(|(l, h)| h - l)
                .collect::<Vec<_>>(),
            [6, 6]
        );
        let (agent, _) = walk.priors().unwrap();
        assert!(
            agent.at(walk.world().agent()) > 0.0,
            "the start lies in its box"
        );
        for _ in 0..2000 {
            let before = walk.world().agent();
            let (mv, reading) = walk.step();
            let after = walk.world().agent();
            assert!(mv.delta != [0, 0] && mv.delta.iter().all(|d| d.abs() <= 1));
            assert_eq!(grid.offset(before, mv.delta), Some(after));
            assert!(in_box(after, (lo, hi)), "{after} left {lo}..{hi}");
            assert_eq!(reading.walls, walk.world().exact_walls());
            assert!(reading.walls.to_flat().iter().all(|w| *w == Some(false)));
        }
        let mut free = RandomWalk::new(Grid3::new(3, 4, 5).unwrap(), 1, 2).unwrap();
        assert_eq!(free.confinement(), None);
        for _ in 0..500 {
            free.step();
            assert!(free.world().grid().contains(free.world().agent()));
        }
    }

    #[test]
    fn the_same_seed_walks_the_same_way() {
        let grid = Grid2::new(30, 30).unwrap();
        let (mut a, mut b) = (
            RandomWalk::new(grid, 3, 5).unwrap(),
            RandomWalk::new(grid, 3, 5).unwrap(),
        );
        assert_eq!(a.world(), b.world());
        for _ in 0..100 {
            assert_eq!(a.step(), b.step());
        }
        let c = RandomWalk::new(grid, 3, 6).unwrap();
        assert_ne!(a.world().objects(), c.world().objects());
    }

    #[test]
    fn a_filter_driven_along_the_walk_keeps_the_truth_possible() {
        let grid = Grid2::new(6, 6).unwrap();
        let mut walk = RandomWalk::new(grid, 1, 8).unwrap();
        let (agent, objects) = walk.priors().unwrap();
        let mut joint = JointHistogram::new(agent, objects, walk.sensor()).unwrap();
        for _ in 0..10 {
            walk.drive(&mut joint, 5).unwrap();
            assert!(joint.agent_marginal().at(walk.world().agent()) > 0.0);
            assert!(joint.log_evidence().is_finite());
        }
        let mut sign = 1;
        back_and_forth(&mut joint, &mut sign, 1).unwrap();
        assert_eq!(sign, -1);
        back_and_forth(&mut joint, &mut sign, 1).unwrap();
        assert_eq!(sign, 1);
    }
}
