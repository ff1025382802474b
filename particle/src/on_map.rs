//! A known map of occupied cells held by a filter: the prior restricted to the free cells, and
//! the particles a move or a map rules out.

use haptic_core::map::GridMap;
use haptic_core::{Error, EvidenceSource, GridFrame, GridMarginal, Point, Result};
use rand::Rng;

use crate::{ParticleConfig, ParticleFilter, ParticleState, sample_prior};

impl<R: Rng, const D: usize> ParticleFilter<Point<D>, R, D> {
    /// `config.particles` points drawn from a grid prior restricted to the free cells of `map`
    /// ([`GridMap::restrict`]: the mass on occupied cells removed, the rest renormalised, as
    /// [`ParticleFilter::from_prior`] then draws), the filter holding the map
    /// ([`ParticleFilter::with_map`]). The restriction is a statement about the prior, not
    /// evidence. Errors: a map or a prior on another grid than the frame's
    /// ([`Error::GridMismatch`]), a prior with no mass on a free cell
    /// ([`Error::InvalidParameter`]), and those of [`ParticleFilter::from_prior`].
    ///
    /// ```
    /// use haptic_core::map::GridMap;
    /// use haptic_core::{Belief, Cell, Grid2, GridFrame, GridMarginal};
    /// use haptic_particle::{ParticleConfig, ParticleFilter};
    /// use rand::SeedableRng;
    ///
    /// let frame = GridFrame::unit(Grid2::new(4, 3)?);
    /// let map = GridMap::from_boxes(frame.grid(), &[(Cell::new(1, 0), Cell::new(2, 2))])?;
    /// let config = ParticleConfig { particles: 500, ..ParticleConfig::default() }.bounded_by(frame);
    /// let rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    /// let prior = GridMarginal::uniform(frame.grid());
    /// let pf = ParticleFilter::from_prior_on_map(frame, prior, map, config, rng)?;
    /// // Only the columns x = 0 and x = 3 are free.
    /// let m = pf.marginal();
    /// assert!(m.mass().iter().enumerate().all(|(i, &p)| p == 0.0 || i % 4 == 0 || i % 4 == 3));
    /// # Ok::<(), haptic_core::Error>(())
    /// ```
    pub fn from_prior_on_map(
        frame: GridFrame<D>,
        prior: GridMarginal<D>,
        map: GridMap<D>,
        config: ParticleConfig<D>,
        mut rng: R,
    ) -> Result<Self> {
        frame.grid().ensure_same(&map.grid())?;
        let prior = map.restrict(&prior)?;
        let particles = sample_prior(&frame, &prior, &config, &mut rng, |p, _| p)?;
        let mut f = Self::from_particles(frame, particles, config, rng)?;
        f.map = map;
        Ok(f)
    }
}

impl<S: ParticleState<D>, R: Rng, const D: usize> ParticleFilter<S, R, D> {
    /// This filter on a known map of occupied cells of its frame's grid (a builder, called
    /// after construction). The particles whose position lies on an occupied cell get weight
    /// zero and the others are renormalised; that restricts the prior and is no evidence (the
    /// log evidence is unchanged). The filter then resamples if the effective sample size
    /// fell below the threshold ([`ParticleConfig::ess_fraction`]), drawing the lost
    /// particles again from the free ones; to draw every particle from the restricted prior
    /// instead, use [`ParticleFilter::from_prior_on_map`].
    ///
    /// The map is followed by the scenario steps of point filters
    /// ([`ScenarioStep`](haptic_core::replay::ScenarioStep)); [`BayesFilter::predict`](haptic_core::BayesFilter::predict)
    /// and the likelihood updates do not read it (give them likelihoods that know the world,
    /// such as those of [`haptic_core::world_map`]).
    ///
    /// Errors: a map on another grid than the frame's ([`Error::GridMismatch`]); a map with
    /// every weighted particle on an occupied cell ([`Error::InvalidParameter`]). With an
    /// empty map the filter is unchanged.
    pub fn with_map(mut self, map: GridMap<D>) -> Result<Self> {
        self.frame.grid().ensure_same(&map.grid())?;
        if !map.is_empty() {
            let frame = self.frame;
            let blocked = |p: &S| {
                frame
                    .cell_from_world(&p.position())
                    .is_some_and(|c| map.is_occupied(c))
            };
            let log_evidence = self.log_evidence;
            let r = self.drop_particles(blocked);
            self.log_evidence = log_evidence;
            if let Err(Error::ZeroEvidence { .. }) = r {
                return Err(Error::InvalidParameter {
                    name: "map",
                    reason: "every weighted particle lies on an occupied cell".into(),
                });
            }
            r?;
        }
        self.map = map;
        Ok(self)
    }

    /// The known map (empty unless set by [`ParticleFilter::with_map`] or
    /// [`ParticleFilter::from_prior_on_map`]).
    pub fn map(&self) -> &GridMap<D> {
        &self.map
    }

    /// Gives the particles for which `blocked` holds weight zero and renormalises (the lost
    /// weight counted as motion evidence), then resamples if the effective sample size fell
    /// below the threshold. If every weighted particle is blocked the filter is unchanged and
    /// the error is [`Error::ZeroEvidence`].
    pub(crate) fn drop_particles(&mut self, blocked: impl Fn(&S) -> bool) -> Result<()> {
        let (mut sum, mut sq, mut any) = (0.0, 0.0, false);
        for ((nw, &w), p) in self.next_w.iter_mut().zip(&self.w).zip(&self.particles) {
            *nw = if w > 0.0 && blocked(p) {
                any = true;
                0.0
            } else {
                w
            };
            sum += *nw;
            sq += *nw * *nw;
        }
        if !any {
            return Ok(());
        }
        self.commit_weights(sum, sq, 0.0, EvidenceSource::Motion, false)?;
        if self.config.should_resample(self.effective_sample_size()) {
            self.resample();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use haptic_core::map::{GridMap, MotionModel};
    use haptic_core::replay::{ScenarioStep, Step};
    use haptic_core::{
        Belief, Cell, ContactSensor, Grid, Grid2, Grid3, GridFrame, GridMarginal, GridMove,
        NoiseKernel, Reading, Wall, WallReadings, motion,
    };
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use crate::{ParticleConfig, ParticleFilter};

    /// A noise kernel: most of the weight at the centre, the rest spread at random.
    fn kernel<const D: usize>(r: &mut ChaCha8Rng) -> NoiseKernel<D> {
        let n = 3usize.pow(D as u32);
        let w: Vec<f64> = (0..n)
            .map(|i| {
                if i == n / 2 {
                    3.0
                } else {
                    r.random::<f64>() * 0.4
                }
            })
            .collect();
        let t: f64 = w.iter().sum();
        NoiseKernel::from_weights(&w.iter().map(|v| v / t).collect::<Vec<_>>()).unwrap()
    }

    /// Steps of a true agent walking the map under `model` (the truth never takes a noise
    /// offset, so that its path stays possible), each followed by its wall readings flipped
    /// with probability 0.1 and one direction in three unread.
    fn walk<const D: usize>(
        map: &GridMap<D>,
        model: MotionModel,
        steps: usize,
        r: &mut ChaCha8Rng,
    ) -> Vec<Step<D>> {
        let g = map.grid();
        let free: Vec<Cell<D>> = g.cells().filter(|&c| map.is_free(c)).collect();
        let mut truth = free[r.random_range(0..free.len())];
        (0..steps)
            .map(|t| {
                let (delta, next) = loop {
                    let d: [i64; D] = std::array::from_fn(|_| r.random_range(-2..=2i64));
                    let next = match model {
                        MotionModel::Measured => map.measured_destination(truth, d),
                        MotionModel::Commanded => Some(map.commanded_destination(truth, d)),
                    };
                    if let Some(n) = next {
                        break (d, n);
                    }
                };
                truth = next;
                let mut mv = GridMove::by(delta).with_model(model);
                if t % 2 == 0 {
                    mv = mv.with_noise(kernel(r));
                }
                let mut walls = WallReadings::<D>::default();
                for w in Wall::all(D) {
                    if r.random::<f64>() < 1.0 / 3.0 {
                        continue;
                    }
                    let flip = r.random::<f64>() < 0.1;
                    walls.set(w, Some(map.touches(truth, w) != flip));
                }
                Step {
                    motion: mv,
                    reading: Reading::of_walls(walls),
                }
            })
            .collect()
    }

    /// The mean total variation distance, over the steps, between the particle filter's
    /// marginal and the exact grid filter's, on a uniform prior restricted to the map.
    fn mean_tv<const D: usize>(
        grid: Grid<D>,
        boxes: &[(Cell<D>, Cell<D>)],
        model: MotionModel,
        particles: usize,
        seed: u64,
    ) -> f64 {
        let map = GridMap::from_boxes(grid, boxes).unwrap();
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        let steps = walk(&map, model, 10, &mut r);
        let sensor = ContactSensor::new(0, 0.9, 0.1).unwrap();
        let frame = GridFrame::unit(grid);
        let prior = GridMarginal::uniform(grid);
        let config = ParticleConfig {
            particles,
            ..ParticleConfig::default()
        }
        .bounded_by(frame);
        let rng = ChaCha8Rng::seed_from_u64(seed + 1);
        let mut pf =
            ParticleFilter::from_prior_on_map(frame, prior.clone(), map.clone(), config, rng)
                .unwrap();
        let mut exact = map.restrict(&prior).unwrap().mass().to_vec();
        let (mut tmp, mut next) = (vec![0.0; grid.len()], vec![0.0; grid.len()]);
        let mut total = 0.0;
        for step in &steps {
            motion::apply_move_on(&map, &step.motion, &exact, &mut next, &mut tmp).unwrap();
            for (i, v) in next.iter_mut().enumerate() {
                *v *= sensor.wall_likelihood_on(&map, &step.reading.walls, grid.cell_inside(i));
            }
            let z: f64 = next.iter().sum();
            exact = next.iter().map(|v| v / z).collect();
            pf.apply_step(step, sensor).unwrap();
            let m = pf.marginal();
            let tv: f64 = m
                .mass()
                .iter()
                .zip(&exact)
                .map(|(a, b)| (a - b).abs())
                .sum();
            total += tv / 2.0;
        }
        total / steps.len() as f64
    }

    fn room_2d() -> (Grid2, Vec<(Cell, Cell)>) {
        let g = Grid2::new(8, 6).unwrap();
        let boxes = vec![
            (Cell::new(2, 1), Cell::new(3, 3)),
            (Cell::new(6, 4), Cell::new(7, 5)),
            (Cell::new(5, 0), Cell::new(5, 0)),
        ];
        (g, boxes)
    }

    fn room_3d() -> (Grid3, Vec<(Cell<3>, Cell<3>)>) {
        let g = Grid3::new(6, 5, 4).unwrap();
        let boxes = vec![
            (Cell::at([1, 1, 0]), Cell::at([2, 3, 1])),
            (Cell::at([4, 0, 3]), Cell::at([5, 4, 3])),
        ];
        (g, boxes)
    }

    fn check_all(particles: usize, bound: f64) {
        let (g2, b2) = room_2d();
        let (g3, b3) = room_3d();
        for model in [MotionModel::Measured, MotionModel::Commanded] {
            for seed in [1, 2] {
                let tv = mean_tv(g2, &b2, model, particles, seed);
                println!("2D {model:?} seed {seed}: mean TV {tv:.4} at {particles} particles");
                assert!(tv <= bound, "2D {model:?} seed {seed}: {tv}");
                let tv = mean_tv(g3, &b3[..1 + seed as usize % 2], model, particles, seed);
                println!("3D {model:?} seed {seed}: mean TV {tv:.4} at {particles} particles");
                assert!(tv <= bound, "3D {model:?} seed {seed}: {tv}");
            }
        }
    }

    /// At 4000 particles the Monte Carlo error of a 48- or 120-cell histogram is about
    /// `sqrt(cells / N)` times a constant below 1: the bound allows three times that.
    #[test]
    fn scenario_steps_on_a_map_track_the_exact_filter() {
        check_all(4000, 0.15);
    }

    /// The stated accuracy: at 10^5 particles, within a mean total variation of 0.05.
    #[test]
    #[ignore = "slow in debug builds: run with --ignored (or --release)"]
    fn scenario_steps_on_a_map_track_the_exact_filter_at_1e5_particles() {
        check_all(100_000, 0.05);
    }

    #[test]
    fn measured_moves_into_obstacles_and_walls_are_impossible() {
        // A 5 x 1 corridor, a pillar at x = 2; particles at x = 0 and x = 3.
        let g = Grid2::new(5, 1).unwrap();
        let frame = GridFrame::unit(g);
        let map = GridMap::from_boxes(g, &[(Cell::new(2, 0), Cell::new(2, 0))]).unwrap();
        let pts = (0..100)
            .map(|i| haptic_core::Point2::new(if i % 2 == 0 { 0.5 } else { 3.5 }, 0.5))
            .collect();
        let config = ParticleConfig {
            ess_fraction: 0.0,
            ..ParticleConfig::default()
        };
        let rng = ChaCha8Rng::seed_from_u64(3);
        let pf = ParticleFilter::from_particles(frame, pts, config, rng).unwrap();
        let mut pf = pf.with_map(map.clone()).unwrap();
        let sensor = ContactSensor::perfect(0);
        // Measured 2 right: from x = 0 into the pillar, from x = 3 off the grid.
        let step = Step {
            motion: GridMove::by([2, 0]),
            reading: Reading::of_walls(WallReadings::default()),
        };
        let before = pf.clone();
        assert!(pf.apply_step(&step, sensor).is_err());
        assert_eq!(pf.particles(), before.particles());
        assert_eq!(pf.weights(), before.weights());
        // Measured 4 right: only x = 0 -> 4 survives (past the pillar), evidence ln 0.5.
        let step = Step {
            motion: GridMove::by([4, 0]),
            ..step
        };
        pf.apply_step(&step, sensor).unwrap();
        assert_eq!(pf.marginal().mass(), &[0.0, 0.0, 0.0, 0.0, 1.0]);
        assert!((pf.log_evidence() - 0.5f64.ln()).abs() < 1e-12);
        // Commanded 3 right from the start: x = 0 stops at 1, x = 3 at 4; the left wall of
        // the pillar is felt at x = 1 and the right wall of the room at x = 4.
        let mut pf = before;
        let felt = WallReadings([[None, Some(true)], [None, None]]);
        let step = Step {
            motion: GridMove::commanded_by([3, 0]),
            reading: Reading::of_walls(felt),
        };
        pf.apply_step(&step, sensor).unwrap();
        let m = pf.marginal();
        assert!((m.mass()[1] - 0.5).abs() < 1e-12 && (m.mass()[4] - 0.5).abs() < 1e-12);
        assert!(pf.log_evidence().abs() < 1e-12);
    }

    #[test]
    fn with_map_drops_particles_on_obstacles_without_evidence() {
        let g = Grid2::new(4, 1).unwrap();
        let frame = GridFrame::unit(g);
        let pts = (0..40)
            .map(|i| haptic_core::Point2::new((i % 4) as f64 + 0.5, 0.5))
            .collect();
        let config = ParticleConfig {
            ess_fraction: 0.0,
            ..ParticleConfig::default()
        };
        let pf = ParticleFilter::from_particles(frame, pts, config, ChaCha8Rng::seed_from_u64(1))
            .unwrap();
        let map = GridMap::from_boxes(g, &[(Cell::new(1, 0), Cell::new(1, 0))]).unwrap();
        let on = pf.clone().with_map(map.clone()).unwrap();
        assert_eq!(on.log_evidence(), 0.0);
        assert_eq!(on.map(), &map);
        let m = on.marginal();
        assert_eq!(m.mass()[1], 0.0);
        assert!((m.mass()[0] - 1.0 / 3.0).abs() < 1e-12);
        assert!(
            pf.clone()
                .with_map(GridMap::empty(Grid2::new(4, 2).unwrap()))
                .is_err()
        );
        let full = GridMap::from_boxes(g, &[(Cell::new(0, 0), Cell::new(3, 0))]).unwrap();
        assert!(pf.with_map(full).is_err());
    }
}
