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
        Ok(Walk {
            grid,
            sensor,
            agent,
            objects,
            rng,
        })
    }

    /// The agent's start known to a 24-cell box, the objects anywhere.
    pub fn priors(&self) -> Res<(GridMarginal<D>, Vec<GridMarginal<D>>)> {
        let hi = Cell(self.grid.dims().map(|n| n.min(24) - 1));
        let agent = GridMarginal::uniform_box(self.grid, Cell([0; D]), hi)?;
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
            if d != [0; D] && self.grid.offset(self.agent, d).is_some() {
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
