//! A simulated agent on a seeded random walk among objects on a grid, reading them with the
//! sensor model, shared by the MLMF benches and the bench report.

use haptic::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Errors of the walk's setup and of the filters it drives.
pub type Res<T = ()> = Result<T, Box<dyn std::error::Error>>;

/// A simulated agent on a random walk among objects, reading them with the sensor model.
pub struct Walk<const D: usize> {
    grid: Grid<D>,
    /// The sensor the readings are drawn from.
    pub sensor: ContactSensor,
    agent: Cell<D>,
    objects: Vec<Cell<D>>,
    /// The box the start is known to, as its lowest and highest cells.
    start: (Cell<D>, Cell<D>),
    /// The box the agent stays in, if any.
    confined: Option<(Cell<D>, Cell<D>)>,
    rng: ChaCha8Rng,
}

impl<const D: usize> Walk<D> {
    /// A walk on `grid` among `m` objects at random cells, the agent starting in the corner box
    /// of side 24 (the whole grid if smaller); `seed` fixes every draw.
    pub fn new(grid: Grid<D>, m: usize, seed: u64) -> Res<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let dims = grid.dims();
        let agent = Cell(std::array::from_fn(|k| {
            rng.random_range(0..dims[k].min(24))
        }));
        let objects = (0..m)
            .map(|_| Cell(std::array::from_fn(|k| rng.random_range(0..dims[k]))))
            .collect();
        let sensor = ContactSensor::new(1, 0.9, 0.02)?;
        let start = (Cell([0; D]), Cell(dims.map(|n| n.min(24) - 1)));
        Ok(Walk {
            grid,
            sensor,
            agent,
            objects,
            start,
            confined: None,
            rng,
        })
    }

    /// A walk whose start is known to the centred box of `side` cells per axis and that stays
    /// within `reach` cells of its start, among `m` objects at random cells. The box must lie
    /// more than `reach` cells from every wall, so that no start cell's trajectory comes near
    /// one: the walls then tell the start cells nothing, and the live region of an MLMF that
    /// follows the walk stays the box.
    pub fn centred(grid: Grid<D>, m: usize, side: usize, reach: usize, seed: u64) -> Res<Self> {
        let dims = grid.dims();
        if dims.iter().any(|&n| n < side + 2 * (reach + 1)) {
            return Err(format!(
                "a box of {side} cells more than {reach} cells from the walls does not fit inside {dims:?}"
            )
            .into());
        }
        let mut walk = Self::new(grid, m, seed)?;
        let lo = Cell(dims.map(|n| (n - side) / 2));
        let hi = Cell(lo.0.map(|l| l + side - 1));
        let agent = Cell(std::array::from_fn(|k| {
            walk.rng.random_range(lo.0[k]..=hi.0[k])
        }));
        walk.agent = agent;
        walk.start = (lo, hi);
        walk.confined = Some((
            Cell(agent.0.map(|c| c - reach)),
            Cell(agent.0.map(|c| c + reach)),
        ));
        Ok(walk)
    }

    /// The agent's start known to its box (the 24-cell corner box of [`Walk::new`]), the objects
    /// anywhere.
    pub fn priors(&self) -> Res<(GridMarginal<D>, Vec<GridMarginal<D>>)> {
        let agent = GridMarginal::uniform_box(self.grid, self.start.0, self.start.1)?;
        Ok((
            agent,
            vec![GridMarginal::uniform(self.grid); self.objects.len()],
        ))
    }

    /// One step of the walk: the measured move and the readings after it (every object read,
    /// the walls read exactly).
    pub fn step(&mut self) -> Res<(GridMove<D>, Reading<D>)> {
        let delta = loop {
            let d: [i64; D] = std::array::from_fn(|_| self.rng.random_range(-1i64..=1));
            let to = self.grid.offset(self.agent, d);
            let kept = to.is_some_and(|c| {
                self.confined
                    .is_none_or(|(lo, hi)| (0..D).all(|k| (lo.0[k]..=hi.0[k]).contains(&c.0[k])))
            });
            if d != [0; D] && kept {
                break d;
            }
        };
        self.agent = self.grid.offset(self.agent, delta).ok_or("off the grid")?;
        let contacts = self
            .objects
            .iter()
            .map(|&o| {
                let p = if self.sensor.in_contact(self.agent, o) {
                    self.sensor.p_detect()
                } else {
                    self.sensor.p_false()
                };
                Some(self.rng.random_bool(p))
            })
            .collect();
        let mut walls = WallReadings::NONE;
        for w in Wall::all(D) {
            walls.set(w, Some(self.grid.touches(self.agent, w)));
        }
        Ok((GridMove::by(delta), Reading { contacts, walls }))
    }

    /// Drives `f` along `steps` steps of the walk.
    pub fn drive<F>(&mut self, f: &mut F, steps: usize) -> Res
    where
        F: BayesFilter<D, Control = GridMove<D>, Measurement = Reading<D>>,
    {
        for _ in 0..steps {
            let (mv, reading) = self.step()?;
            f.predict(&mv)?;
            f.update(&reading)?;
        }
        Ok(())
    }
}

/// A step that keeps the displacements seen fixed: there and back again, then a reading.
pub fn back_and_forth<const D: usize, F>(f: &mut F, sign: &mut i64, m: usize) -> Res
where
    F: BayesFilter<D, Control = GridMove<D>, Measurement = Reading<D>>,
{
    *sign = -*sign;
    let mut d = [0; D];
    d[0] = *sign;
    f.predict(&GridMove::by(d))?;
    f.update(&Reading::contacts(vec![Some(false); m]))?;
    Ok(())
}
