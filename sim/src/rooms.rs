//! The workloads of the manifold-proposal studies, generation only: seeded agent-only rooms
//! whose four walls are read by contact after every move ([`HardContactRoom`]), and the SE(2)
//! scene of a disc robot with a bumper turning to and fro against a wall ([`BumperScene`]).
//!
//! ```
//! use haptic_core::{ContactSensor, Wall};
//! use haptic_sim::rooms::{BumperScene, HardContactRoom};
//! use rand::SeedableRng;
//!
//! // A room of the particle filter's study, its walls read exactly after every move.
//! let room = HardContactRoom::generate(200, ContactSensor::perfect(0));
//! assert!((20..=40).contains(&room.grid.width()) && (15..=30).contains(&room.grid.height()));
//! assert!((20..=60).contains(&room.steps.len()));
//! // A perfect sensor reads the truth: the left wall is felt exactly in the first column.
//! for (step, cell) in room.steps.iter().zip(&room.truth) {
//!     assert_eq!(step.reading.walls.get(Wall::LEFT), Some(cell.x() == 0));
//! }
//! // The same seed, the same room.
//! assert_eq!(HardContactRoom::generate(200, ContactSensor::perfect(0)), room);
//!
//! // The SE(2) scene: the truth turns in place, its left side against the wall all along.
//! let scene = BumperScene::standard();
//! let mut truth = scene.start;
//! for step in &scene.steps {
//!     truth = scene.world.move_pose_until_blocked(&truth, step, scene.radius)?;
//!     let felt = scene.world.pose_bumper_expected(&truth, scene.radius, scene.bumper.reach());
//!     assert_eq!(felt, [false, true, false, false]);
//! }
//! // A prior of 50 poses about the start, every disc free.
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
//! let prior = scene.prior(50, &mut rng);
//! assert_eq!(prior.len(), 50);
//! assert!(prior.iter().all(|p| scene.world.is_free_disc(p.translation.vector.into(), 0.2)));
//! # Ok::<(), haptic_core::Error>(())
//! ```
//!
//! Both are the workloads of the particle filter's tests (`tests/manifold_rooms.rs`,
//! `tests/manifold_se2.rs`) and of the bench report's
//! `--manifold-sweep`, so that the numbers of one can be read against the other: the same seed
//! gives the same room, draw for draw.

use std::f64::consts::PI;

use haptic_core::replay::Step;
use haptic_core::sensing::AxisBox;
use haptic_core::world_map::{Bumper, WorldMap};
use haptic_core::{Cell, ContactSensor, Grid2, GridMove, Isometry2, Point2, Reading, Vector2};
use haptic_core::{GridFrame, GridMarginal};
use haptic_core::{heading, wrap_angle};
use haptic_particle::{ParticleConfig, ParticleFilter, PointFilter, Proposal};
use haptic_policy::random::normal_pair;
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// An agent-only room of unit cells, a true random walk through it and the four walls read
/// after every move: the rooms on which the particle filter's marginal is compared with the
/// exact histogram.
///
/// From a [`ChaCha8Rng`] seeded with the seed, in this order: the width (20 to 40 cells) and
/// the height (15 to 30), the number of moves (20 to 60), the start cell (uniform), then per
/// attempted move a direction (right, left, up, down, uniform); a move that would leave the
/// room is drawn again, and after each move that stays inside, the left, right, bottom and top
/// walls are read by the sensor ([`ContactSensor::sample`], one draw each).
#[derive(Clone, Debug, PartialEq)]
pub struct HardContactRoom {
    /// The room.
    pub grid: Grid2,
    /// The agent's start cell (unknown to the filters: they start uniform).
    pub start: Cell<2>,
    /// The agent's cell after each step.
    pub truth: Vec<Cell<2>>,
    /// The steps: a measured one-cell move, then the four wall readings.
    pub steps: Vec<Step<2>>,
}

impl HardContactRoom {
    /// The room of seed `seed`, its walls read by `sensor`.
    pub fn generate(seed: u64, sensor: ContactSensor) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (w, h) = (
            rng.random_range(20..=40usize),
            rng.random_range(15..=30usize),
        );
        let n = rng.random_range(20..=60usize);
        let grid = Grid2::new(w, h).expect("20..=40 by 15..=30 cells is a valid grid");
        let (mut x, mut y) = (rng.random_range(0..w) as i64, rng.random_range(0..h) as i64);
        let start = Cell([x as usize, y as usize]);
        let (mut truth, mut steps) = (Vec::with_capacity(n), Vec::with_capacity(n));
        while steps.len() < n {
            let [dx, dy] = [[1, 0], [-1, 0], [0, 1], [0, -1]][rng.random_range(0..4usize)];
            let (nx, ny) = (x + dx, y + dy);
            if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                continue;
            }
            (x, y) = (nx, ny);
            let touch = [x == 0, x + 1 == w as i64, y == 0, y + 1 == h as i64];
            let walls = touch.map(|t| Some(sensor.sample(t, &mut rng)));
            truth.push(Cell([x as usize, y as usize]));
            steps.push(Step {
                motion: GridMove::by([dx, dy]),
                reading: Reading::walls(walls),
            });
        }
        HardContactRoom {
            grid,
            start,
            truth,
            steps,
        }
    }

    /// Whether some reading reports a wall contact (true or false alarm). Where none does, no
    /// contact proposal acts: every reading is "no contact".
    pub fn touches_a_wall(&self) -> bool {
        self.steps
            .iter()
            .any(|s| s.reading.walls.0.iter().flatten().any(|r| *r == Some(true)))
    }

    /// The particle filter the studies run on the room: `particles` points from the uniform
    /// prior over the room's unit cells (the frame's bounds its walls), proposing by
    /// `proposal`, its generator seeded with `seed`. Errors: a configuration the filter
    /// rejects.
    pub fn particle_filter(
        &self,
        particles: usize,
        proposal: Proposal,
        seed: u64,
    ) -> haptic_core::Result<PointFilter<ChaCha8Rng>> {
        let frame = GridFrame::unit(self.grid);
        let config = ParticleConfig {
            particles,
            proposal,
            ..ParticleConfig::default()
        }
        .bounded_by(frame);
        let rng = ChaCha8Rng::seed_from_u64(seed);
        ParticleFilter::from_prior(frame, GridMarginal::uniform(self.grid), config, rng)
    }
}

/// The radius of [`BumperScene::standard`]'s disc robot, in metres.
pub const BUMPER_RADIUS: f64 = 0.2;

/// A disc robot with a bumper in a walled room with boxes, turning to and fro in place with
/// its left side against a wall: the SE(2) case where particles proposed by the motion alone
/// rarely land in the thin band where the side touches.
#[derive(Clone, Debug, PartialEq)]
pub struct BumperScene {
    /// The room and its boxes.
    pub world: WorldMap<2>,
    /// The bumper.
    pub bumper: Bumper,
    /// The robot's radius, in metres.
    pub radius: f64,
    /// The truth's start pose.
    pub start: Isometry2,
    /// The commanded body-frame steps.
    pub steps: Vec<Isometry2>,
}

impl BumperScene {
    /// The scene of `tests/manifold_se2.rs`: a 4 m x 3 m room with a box in the middle
    /// (`[1.5, 2.5] x [1, 2]`) and one in the bottom right corner (`[3.2, 4] x [0, 0.6]`); a
    /// bumper feeling 1 cm beyond the disc of [`BUMPER_RADIUS`], firing with probability 0.98
    /// on contact and 0.001 without (a sharp likelihood); the truth half a centimetre clear of
    /// the left wall at `(0.205, 0.8)`, facing up (its left side towards the wall); and three
    /// turns in place, by 0.1, -0.1 and -0.1 rad.
    pub fn standard() -> Self {
        let room = AxisBox::new(Point2::new(0.0, 0.0), Point2::new(4.0, 3.0))
            .expect("the room is a valid box");
        let boxes = vec![
            AxisBox::new(Point2::new(1.5, 1.0), Point2::new(2.5, 2.0)).expect("a valid box"),
            AxisBox::new(Point2::new(3.2, 0.0), Point2::new(4.0, 0.6)).expect("a valid box"),
        ];
        BumperScene {
            world: WorldMap::new(room, boxes).expect("the boxes lie in the room"),
            bumper: Bumper::new(0.01, 0.98, 0.001).expect("valid bumper parameters"),
            radius: BUMPER_RADIUS,
            start: Isometry2::new(Vector2::new(0.205, 0.8), PI / 2.0),
            steps: [0.1, -0.1, -0.1]
                .map(|a| Isometry2::new(Vector2::zeros(), a))
                .to_vec(),
        }
    }

    /// The lower and upper corners of the room (the particles' bounds).
    pub fn bounds(&self) -> (Point2, Point2) {
        let room = self.world.room();
        (room.min(), room.max())
    }

    /// The commanded `step` with noise: 3 mm along and across, 0.02 rad of heading (three
    /// [`gauss`] draws, in that order).
    pub fn noisy<R: Rng + ?Sized>(&self, step: &Isometry2, rng: &mut R) -> Isometry2 {
        let t = step.translation.vector + Vector2::new(0.003 * gauss(rng), 0.003 * gauss(rng));
        Isometry2::new(t, step.rotation.angle() + 0.02 * gauss(rng))
    }

    /// `n` poses of the prior: 30 cm of position noise per axis and 0.15 rad of heading about
    /// the start (three [`gauss`] draws per candidate, x, y, heading), keeping the candidates
    /// whose disc is free.
    pub fn prior<R: Rng + ?Sized>(&self, n: usize, rng: &mut R) -> Vec<Isometry2> {
        let start = self.start;
        let mut particles = Vec::with_capacity(n);
        while particles.len() < n {
            let p = Isometry2::new(
                start.translation.vector + Vector2::new(0.3 * gauss(rng), 0.3 * gauss(rng)),
                wrap_angle(heading(&start) + 0.15 * gauss(rng)),
            );
            if self
                .world
                .is_free_disc(Point2::from(p.translation.vector), self.radius)
            {
                particles.push(p);
            }
        }
        particles
    }
}

/// A standard normal: the first of a Box-Muller pair ([`normal_pair`]: two uniforms,
/// `sqrt(-2 ln(1 - u)) cos(2 pi v)`), the second dropped.
pub fn gauss<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    normal_pair(rng).0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rooms_walk_inside_and_a_perfect_sensor_reads_the_truth() {
        let sensor = ContactSensor::perfect(0);
        for seed in 0..20 {
            let r = HardContactRoom::generate(seed, sensor);
            assert_eq!(r.truth.len(), r.steps.len());
            let mut at = r.start;
            for (s, &c) in r.steps.iter().zip(&r.truth) {
                let [dx, dy] = s.motion.delta;
                assert_eq!(dx.abs() + dy.abs(), 1);
                assert_eq!(c.x() as i64, at.x() as i64 + dx);
                assert_eq!(c.y() as i64, at.y() as i64 + dy);
                assert!(r.grid.contains(c));
                for k in 0..2 {
                    for (side, wall) in [(0, 0), (1, r.grid.dims()[k] - 1)] {
                        assert_eq!(s.reading.walls.0[k][side], Some(c.0[k] == wall));
                    }
                }
                at = c;
            }
        }
        // Different seeds, different rooms; some touch a wall, some may not.
        let a = HardContactRoom::generate(1, sensor);
        assert_ne!(a, HardContactRoom::generate(2, sensor));
        assert!((200..230).any(|s| HardContactRoom::generate(s, sensor).touches_a_wall()));
    }

    #[test]
    fn rooms_bumper_scene_noise_and_prior_are_seeded() {
        let scene = BumperScene::standard();
        let (mut a, mut b) = (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(3));
        assert_eq!(scene.prior(20, &mut a), scene.prior(20, &mut b));
        let step = scene.steps[0];
        let (na, nb) = (scene.noisy(&step, &mut a), scene.noisy(&step, &mut b));
        assert_eq!(na, nb);
        assert!((na.rotation.angle() - 0.1).abs() < 0.2);
        assert!(na.translation.vector.norm() < 0.05);
        // `gauss` is the Box-Muller cosine normal, draw for draw.
        let mut c = ChaCha8Rng::seed_from_u64(5);
        let (u, v) = (c.random::<f64>(), c.random::<f64>());
        let want = (-2.0 * (1.0 - u).ln()).sqrt() * (2.0 * PI * v).cos();
        assert_eq!(
            gauss(&mut ChaCha8Rng::seed_from_u64(5)).to_bits(),
            want.to_bits()
        );
    }
}
