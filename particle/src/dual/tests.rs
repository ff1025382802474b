use haptic_core::replay::{ScenarioStep, Step};
use haptic_core::{
    Belief, Cell, ContactSensor, Grid2, GridFrame, GridMap, GridMarginal, GridMove, Point2,
    Reading, WallReadings,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::ParticleConfig;

/// A room of `w x h` unit cells, a true walk of `steps` random one-cell moves that stay inside,
/// and the four walls read by `sensor` after every move.
struct Room {
    grid: Grid2,
    steps: Vec<Step<2>>,
}

fn room(seed: u64, sensor: ContactSensor) -> Room {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (w, h) = (
        rng.random_range(20..=40usize),
        rng.random_range(15..=30usize),
    );
    let n = rng.random_range(20..=60usize);
    let grid = Grid2::new(w, h).unwrap();
    let (mut x, mut y) = (rng.random_range(0..w) as i64, rng.random_range(0..h) as i64);
    let mut steps = Vec::new();
    while steps.len() < n {
        let [dx, dy] = [[1, 0], [-1, 0], [0, 1], [0, -1]][rng.random_range(0..4usize)];
        let (nx, ny) = (x + dx, y + dy);
        if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
            continue;
        }
        (x, y) = (nx, ny);
        let touch = [x == 0, x + 1 == w as i64, y == 0, y + 1 == h as i64];
        let walls = touch.map(|t| Some(sensor.sample(t, &mut rng)));
        steps.push(Step {
            motion: GridMove::by([dx, dy]),
            reading: Reading::walls(walls),
        });
    }
    Room { grid, steps }
}

/// The exact agent marginal of the room's steps from a uniform prior.
fn exact(r: &Room, sensor: ContactSensor) -> Vec<f64> {
    let (w, h) = (r.grid.width(), r.grid.height());
    let mut m = vec![1.0 / (w * h) as f64; w * h];
    for s in &r.steps {
        let [dx, dy] = s.motion.delta;
        let mut next = vec![0.0; w * h];
        for y in 0..h {
            for x in 0..w {
                let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                if nx >= 0 && ny >= 0 && (nx as usize) < w && (ny as usize) < h {
                    let c = Cell([nx as usize, ny as usize]);
                    let l = sensor.wall_likelihood(r.grid, &s.reading.walls, c);
                    next[ny as usize * w + nx as usize] = m[y * w + x] * l;
                }
            }
        }
        let z: f64 = next.iter().sum();
        m = next.into_iter().map(|v| v / z).collect();
    }
    m
}

fn filter(
    r: &Room,
    particles: usize,
    proposal: Proposal,
    seed: u64,
) -> crate::PointFilter<ChaCha8Rng> {
    let frame = GridFrame::unit(r.grid);
    let config = ParticleConfig {
        particles,
        proposal,
        ..ParticleConfig::default()
    }
    .bounded_by(frame);
    let rng = ChaCha8Rng::seed_from_u64(seed);
    ParticleFilter::from_prior(frame, GridMarginal::uniform(r.grid), config, rng).unwrap()
}

/// The total variation from the exact marginal after the room's steps (`None`: the run failed).
fn tv(
    r: &Room,
    sensor: ContactSensor,
    particles: usize,
    proposal: Proposal,
    seed: u64,
) -> Option<f64> {
    let mut f = filter(r, particles, proposal, seed);
    for s in &r.steps {
        f.apply_step(s, sensor).ok()?;
    }
    let m = f.marginal();
    Some(
        0.5 * m
            .mass()
            .iter()
            .zip(exact(r, sensor))
            .map(|(a, b)| (a - b).abs())
            .sum::<f64>(),
    )
}

#[test]
fn a_dual_fraction_of_zero_is_the_motion_filter_bit_for_bit() {
    let sensor = ContactSensor::perfect(0);
    for seed in 0..3 {
        let r = room(seed, sensor);
        let mut a = filter(&r, 500, Proposal::Motion, 9);
        let zero = Proposal::Manifold {
            dual_fraction: 0.0,
            bandwidth: None,
            min_ess: f64::INFINITY,
        };
        let mut b = filter(&r, 500, zero, 9);
        for s in &r.steps {
            let (ra, rb) = (a.apply_step(s, sensor), b.apply_step(s, sensor));
            assert_eq!(ra.is_ok(), rb.is_ok());
            assert_eq!(a.particles(), b.particles());
            assert_eq!(a.weights(), b.weights());
            assert_eq!(a.log_evidence().to_bits(), b.log_evidence().to_bits());
        }
    }
}

#[test]
fn wall_draws_follow_the_likelihood() {
    let frame = GridFrame::new(Grid2::new(6, 4).unwrap(), 0.5, Point2::new(-1.0, 2.0)).unwrap();
    let sensor = ContactSensor::new(0, 0.9, 0.1).unwrap();
    let walls = WallReadings::new([Some(true), Some(false), None, Some(true)]);
    let map = GridMap::from_boxes(frame.grid(), &[(Cell([2, 1]), Cell([3, 2]))]).unwrap();
    for q in [
        WallContact::new(sensor, frame, &walls),
        WallContact::on_map(sensor, frame, &map, &walls).unwrap(),
    ] {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 200_000;
        let mut counts = [0usize; 24];
        for _ in 0..20 {
            // q is proportional to the likelihood, constant on the cell: its density is the
            // likelihood over its integral (cells of 0.25 m^2).
            let (p, log_q) = q.sample(rng.random(), &mut rng).unwrap();
            let z: f64 = frame
                .grid()
                .cells()
                .map(|c| q.log_likelihood(&frame.world_from_cell(c)).exp() * 0.25)
                .sum();
            assert!((log_q - (q.log_likelihood(&p) - z.ln())).abs() < 1e-9);
        }
        let z: f64 = frame
            .grid()
            .cells()
            .map(|c| q.log_likelihood(&frame.world_from_cell(c)).exp())
            .sum();
        for _ in 0..n {
            let (p, _) = q.sample(rng.random(), &mut rng).unwrap();
            counts[frame
                .grid()
                .index_inside(frame.cell_from_world(&p).unwrap())] += 1;
        }
        for c in frame.grid().cells() {
            let want = q.log_likelihood(&frame.world_from_cell(c)).exp() / z;
            let got = counts[frame.grid().index_inside(c)] as f64 / n as f64;
            assert!(
                (got - want).abs() < 4.0 * (want / n as f64).sqrt() + 1e-4,
                "{c:?}: {got} {want}"
            );
        }
        assert!((q.contact_probability() - 0.9).abs() < 1e-12);
    }
    // Nothing felt: no contact. An impossible reading: nothing to draw.
    let none = WallContact::new(sensor, frame, &WallReadings::new([Some(false); 4]));
    assert_eq!(none.contact_probability(), 0.0);
    let both = WallReadings::new([Some(true), Some(true), None, None]);
    let q = WallContact::new(ContactSensor::perfect(0), frame, &both);
    assert!(q.sample(0.5, &mut ChaCha8Rng::seed_from_u64(1)).is_none());
}

#[test]
fn the_proposal_is_validated() {
    let r = room(1, ContactSensor::perfect(0));
    let frame = GridFrame::unit(r.grid);
    for bad in [
        Proposal::Manifold {
            dual_fraction: 1.5,
            bandwidth: None,
            min_ess: 1.0,
        },
        Proposal::Manifold {
            dual_fraction: 0.5,
            bandwidth: Some(0.0),
            min_ess: 1.0,
        },
        Proposal::Manifold {
            dual_fraction: f64::NAN,
            bandwidth: None,
            min_ess: 1.0,
        },
        Proposal::Manifold {
            dual_fraction: 0.5,
            bandwidth: None,
            min_ess: f64::NAN,
        },
        Proposal::Manifold {
            dual_fraction: 0.5,
            bandwidth: None,
            min_ess: -1.0,
        },
    ] {
        let config = ParticleConfig {
            particles: 10,
            proposal: bad,
            ..ParticleConfig::default()
        };
        let rng = ChaCha8Rng::seed_from_u64(0);
        assert!(
            ParticleFilter::from_prior(frame, GridMarginal::uniform(r.grid), config, rng).is_err()
        );
    }
}

/// The mean total variation over `rooms` rooms (filter seed `seeds + room`), and the number
/// of failed runs.
fn mean_tv(
    rooms: std::ops::Range<u64>,
    seeds: u64,
    sensor: ContactSensor,
    n: usize,
    p: Proposal,
) -> (f64, usize) {
    let (mut sum, mut failed, mut count) = (0.0, 0, 0);
    for seed in rooms {
        let r = room(seed, sensor);
        match tv(&r, sensor, n, p, seeds + seed) {
            Some(t) => {
                sum += t;
                count += 1;
            }
            None => failed += 1,
        }
    }
    (sum / count.max(1) as f64, failed)
}

/// The mean total variation over `rooms` of `n` states drawn from the exact marginal itself,
/// independently and systematically: what no sampler of `n` particles beats.
fn sampling_floor(rooms: std::ops::Range<u64>, sensor: ContactSensor, n: usize) -> [f64; 2] {
    use crate::resample::{Multinomial, Resampler, Systematic};
    let mut floor = [0.0; 2];
    let count = rooms.end - rooms.start;
    for seed in rooms {
        let exact = exact(&room(seed, sensor), sensor);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for (k, f) in floor.iter_mut().enumerate() {
            let mut cells = Vec::new();
            match k {
                0 => Multinomial.resample(&exact, n, &mut rng, &mut cells),
                _ => Systematic.resample(&exact, n, &mut rng, &mut cells),
            }
            let mut m = vec![0.0; exact.len()];
            cells.iter().for_each(|&i| m[i] += 1.0 / n as f64);
            *f += 0.5
                * m.iter()
                    .zip(&exact)
                    .map(|(a, b)| (a - b).abs())
                    .sum::<f64>();
        }
    }
    floor.map(|f| f / count as f64)
}

#[test]
fn the_manifold_marginal_converges_to_the_exact_one() {
    // Hard contact: the error falls about as the Monte Carlo rate 1/sqrt(N) says (16 times the
    // particles, a quarter of the error, with room for the kernel's bias) and no run fails.
    let sensor = ContactSensor::perfect(0);
    let (small, f1) = mean_tv(0..6, 1000, sensor, 500, Proposal::manifold());
    let (large, f2) = mean_tv(0..6, 1000, sensor, 8000, Proposal::manifold());
    assert_eq!((f1, f2), (0, 0));
    assert!(large < small / 2.5, "{small} -> {large}");
}

#[test]
fn on_hard_contact_rooms_the_manifold_proposal_keeps_within_five_percent() {
    // Thirty rooms the proposal's defaults were not chosen on, 3,000 particles: no run fails
    // and the mean total variation to the exact marginal is at most 0.05.
    let sensor = ContactSensor::perfect(0);
    let (t, failed) = mean_tv(200..230, 7000, sensor, 3000, Proposal::manifold());
    assert_eq!(failed, 0);
    assert!(t <= 0.05, "mean TV {t}");
}

#[test]
#[ignore = "slow in debug builds: the measured table of the manifold proposal"]
fn manifold_against_motion_on_thirty_rooms() {
    let hard = ContactSensor::perfect(0);
    let noisy = ContactSensor::new(0, 0.95, 0.02).unwrap();
    // Rooms 100-129 are the ones the defaults were chosen on; 200-229 are held out.
    for (rooms, seeds) in [(100..130, 1000), (200..230, 7000)] {
        for (name, sensor) in [("hard", hard), ("noisy", noisy)] {
            for n in [300, 1000, 3000, 10_000] {
                let [iid, sys] = sampling_floor(rooms.clone(), sensor, n);
                println!(
                    "rooms {rooms:?} {name} {n}: floor {iid:.4} independent, {sys:.4} systematic"
                );
                for (pname, p) in [
                    ("motion", Proposal::Motion),
                    ("manifold", Proposal::manifold()),
                ] {
                    let (t, failed) = mean_tv(rooms.clone(), seeds, sensor, n, p);
                    println!("rooms {rooms:?} {name} {n} {pname}: mean TV {t:.4}, failed {failed}");
                    // Apart: the rooms where the agent touches a wall, and those where it never
                    // does (there no proposal acts: every reading is "no contact").
                    let touched = |s: u64| {
                        room(s, sensor)
                            .steps
                            .iter()
                            .any(|s| s.reading.walls.0.iter().flatten().any(|r| *r == Some(true)))
                    };
                    for (part, keep) in [("touched", true), ("untouched", false)] {
                        let (mut sum, mut floor, mut count) = (0.0, 0.0, 0);
                        for s in rooms.clone().filter(|&s| touched(s) == keep) {
                            let one = s..s + 1;
                            sum += mean_tv(one.clone(), seeds, sensor, n, p).0;
                            floor += sampling_floor(one, sensor, n)[1];
                            count += 1;
                        }
                        let c = count.max(1) as f64;
                        println!(
                            "    {part} rooms {count}: mean TV {:.4} (systematic floor {:.4})",
                            sum / c,
                            floor / c
                        );
                    }
                }
            }
        }
    }
}
