//! Long runs: a million steps of mostly negative readings through every backend.
//!
//! Ignored by default. The steps come from `HAPTIC_SOAK_STEPS` (default 1,000,000):
//!
//! ```text
//! cargo test --release --test integration soak -- --ignored                           # full size
//! HAPTIC_SOAK_STEPS=20000 cargo test --release --test integration soak -- --ignored   # small
//! ```
//!
//! The agent circles a fixed loop, so its displacements repeat; the objects stand still and are
//! rarely touched, so most readings are "nothing here". Every step the log evidence must stay
//! finite; every `CHECK_EVERY` steps (and at the end) the belief must hold no NaN or infinity
//! and sum to 1 within 1e-12, and the MLMF's memory must not grow after the first loop.

use haptic::prelude::*;
use haptic::sim::grid_world::GridWorld;
use haptic_mlmf::MeasurementMemoryFilter;
use haptic_particle::{ParticleConfig, ParticleFilter};
use haptic_pmf::{PmfConfig, PointMassFilter};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// How often the whole belief is checked.
const CHECK_EVERY: usize = 1000;

fn steps() -> usize {
    std::env::var("HAPTIC_SOAK_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000_000)
}

/// The loop the agent drives: `side` cells east, north, west and south.
fn loop_move(t: usize, side: usize) -> [i64; 2] {
    match (t / side) % 4 {
        0 => [1, 0],
        1 => [0, 1],
        2 => [-1, 0],
        _ => [0, -1],
    }
}

/// The soak's true world: the agent at (1, 1) among `objects`, read by a radius-0 sensor
/// (detection 0.9, false alarm 0.05), and the generator of its readings.
fn soak_world(grid: Grid2, objects: Vec<Cell>) -> (GridWorld<2>, ChaCha8Rng) {
    let sensor = ContactSensor::new(0, 0.9, 0.05).unwrap();
    let world = GridWorld::new(grid, sensor, Cell::new(1, 1), objects).unwrap();
    (world, ChaCha8Rng::seed_from_u64(7))
}

/// Step `t` of the loop: the measured move, and a reading of every object and wall after it.
fn step(
    world: &mut GridWorld<2>,
    rng: &mut ChaCha8Rng,
    t: usize,
    side: usize,
) -> (GridMove<2>, Reading<2>) {
    let mv = world.try_move(loop_move(t, side));
    (mv, world.sense(rng))
}

/// Asserts a probability vector is finite, non-negative and sums to 1 within 1e-12.
fn assert_normalised(what: &str, t: usize, mass: &[f64]) {
    assert!(
        mass.iter().all(|p| p.is_finite() && *p >= 0.0),
        "{what}, step {t}: a mass is not finite or negative"
    );
    let total: f64 = mass.iter().sum();
    assert!(
        (total - 1.0).abs() < 1e-12,
        "{what}, step {t}: total {total}"
    );
}

fn assert_evidence(what: &str, t: usize, ev: f64) {
    assert!(ev.is_finite(), "{what}, step {t}: log evidence {ev}");
}

/// The grid the soak runs on, and the loop's side.
fn setup() -> (Grid2, usize) {
    (Grid2::new(12, 10).unwrap(), 6)
}

#[test]
#[ignore = "long run: see the module docs"]
fn soak_histogram_and_joint() {
    let (grid, side) = setup();
    let u = GridMarginal::uniform(grid);
    let (mut world, mut rng) = soak_world(grid, vec![Cell::new(9, 8)]);
    let sensor = world.sensor();
    let noise = NoiseKernel::new([[0.0, 0.02, 0.0], [0.02, 0.92, 0.02], [0.0, 0.02, 0.0]]).unwrap();
    let mut h = HistogramFilter::new(u.clone(), sensor).unwrap();
    let mut j = JointHistogram::new(u.clone(), vec![u], sensor).unwrap();
    for t in 0..steps() {
        let (mut mv, reading) = step(&mut world, &mut rng, t, side);
        mv.noise = Some(noise);
        h.predict(&mv).unwrap();
        h.update(&Reading::of_walls(reading.walls)).unwrap();
        j.predict(&mv).unwrap();
        j.update(&reading).unwrap();
        assert_evidence("histogram", t, h.log_evidence());
        assert_evidence("joint", t, j.log_evidence());
        if t % CHECK_EVERY == 0 {
            assert_normalised("histogram", t, h.mass());
            assert_normalised("joint", t, j.table());
        }
    }
    assert_normalised("histogram", steps(), h.mass());
    assert_normalised("joint", steps(), j.table());
    eprintln!(
        "soak: {} steps, log evidence histogram {:.6e}, joint {:.6e}",
        steps(),
        h.log_evidence(),
        j.log_evidence()
    );
}

#[test]
#[ignore = "long run: see the module docs"]
fn soak_mlmf() {
    let (grid, side) = setup();
    let u = GridMarginal::uniform(grid);
    let objects = vec![Cell::new(9, 8), Cell::new(4, 5), Cell::new(10, 1)];
    let (mut world, mut rng) = soak_world(grid, objects);
    let mut f =
        MeasurementMemoryFilter::new(u.clone(), vec![u.clone(), u.clone(), u], world.sensor())
            .unwrap();
    let one_loop = 4 * side;
    let mut memory_after_first_loop = None;
    for t in 0..steps() {
        let (mv, reading) = step(&mut world, &mut rng, t, side);
        f.predict(&mv).unwrap();
        f.update(&reading).unwrap();
        assert_evidence("mlmf", t, f.log_evidence());
        if t + 1 == one_loop {
            memory_after_first_loop = Some(f.memory_bytes());
        }
        if t % CHECK_EVERY == 0 || t + 1 == steps() {
            assert_normalised("mlmf agent", t, f.marginal().mass());
            for o in f.object_marginals().unwrap() {
                assert_normalised("mlmf object", t, o.mass());
            }
            if let Some(m) = memory_after_first_loop {
                assert_eq!(f.memory_bytes(), m, "mlmf memory grew at step {t}");
            }
        }
    }
    eprintln!(
        "soak: {} steps, mlmf log evidence {:.6e}, memory {} bytes",
        steps(),
        f.log_evidence(),
        f.memory_bytes()
    );
}

#[test]
#[ignore = "long run: see the module docs"]
fn soak_pmf_and_particles() {
    let (grid, side) = setup();
    let u = GridMarginal::uniform(grid);
    let frame = GridFrame::unit(grid);
    let (mut world, mut rng) = soak_world(grid, Vec::new());
    let sensor = world.sensor();
    let config = PmfConfig {
        sigma0: 0.0,
        k: 0.1,
        ..PmfConfig::default()
    };
    let mut p = PointMassFilter::new(frame, u, config).unwrap();
    let particle_config = ParticleConfig {
        particles: 2000,
        motion_sigma: 0.1,
        bounds: Some((Point2::new(0.0, 0.0), Point2::new(11.999, 9.999))),
        ..ParticleConfig::default()
    };
    let mut pf: ParticleFilter<Point2, ChaCha8Rng> = ParticleFilter::from_prior(
        frame,
        GridMarginal::uniform(grid),
        particle_config,
        world_rng(),
    )
    .unwrap();
    for t in 0..steps() {
        let (mv, reading) = step(&mut world, &mut rng, t, side);
        let v = Vector2::new(mv.delta[0] as f64, mv.delta[1] as f64);
        let walls = reading.walls;
        let log_wall = |q: &Point2| {
            frame.cell_from_world(q).map_or(f64::NEG_INFINITY, |c| {
                sensor.wall_likelihood(grid, &walls, c).ln()
            })
        };
        p.predict(&v).unwrap();
        p.update_log_likelihood(&log_wall).unwrap();
        pf.predict(&v).unwrap();
        pf.update_log_likelihood(&log_wall).unwrap();
        assert_evidence("pmf", t, p.log_evidence());
        assert_evidence("particle", t, pf.log_evidence());
        if t % CHECK_EVERY == 0 {
            assert_normalised("pmf", t, p.mass());
            assert_normalised("particle", t, pf.weights());
            assert!(
                pf.particles()
                    .iter()
                    .all(|q| q.x.is_finite() && q.y.is_finite())
            );
        }
    }
    assert_normalised("pmf", steps(), p.mass());
    assert_normalised("particle", steps(), pf.weights());
    eprintln!(
        "soak: {} steps, log evidence pmf {:.6e}, particle {:.6e} ({} resamplings)",
        steps(),
        p.log_evidence(),
        pf.log_evidence(),
        pf.resamplings()
    );
}

fn world_rng() -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(11)
}

/// The soak's agent stays on the grid and comes back to its start after every loop, so its
/// displacements repeat (what the MLMF's memory check relies on).
#[test]
fn the_soak_loop_closes_on_the_grid() {
    let (grid, side) = setup();
    let (mut world, mut rng) = soak_world(grid, vec![Cell::new(9, 8)]);
    for t in 0..8 * side {
        let (mv, _) = step(&mut world, &mut rng, t, side);
        // A move off the grid would leave the agent where it is, measured as the zero move.
        assert_eq!(
            mv,
            GridMove::by(loop_move(t, side)),
            "step {t} left the grid"
        );
        if (t + 1) % (4 * side) == 0 {
            assert_eq!(world.agent(), Cell::new(1, 1), "step {t}");
        }
    }
}
