//! The manifold particle filter against the exact histogram on the hard-contact rooms of
//! `haptic_sim::rooms` (agent-only rooms, a uniform prior, random one-cell moves, the four
//! walls read after every move), the exact marginal computed here by brute force.

use haptic::core::replay::ScenarioStep;
use haptic::core::{Belief, Cell, ContactSensor, GridMarginal};
use haptic::histogram::HistogramFilter;
use haptic::particle::{PointFilter, Proposal};
use haptic::sim::rooms::HardContactRoom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The exact agent marginal of the room's steps from a uniform prior.
fn exact(r: &HardContactRoom, sensor: ContactSensor) -> Vec<f64> {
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
    r: &HardContactRoom,
    particles: usize,
    proposal: Proposal,
    seed: u64,
) -> PointFilter<ChaCha8Rng> {
    r.particle_filter(particles, proposal, seed).unwrap()
}

/// The total variation from the exact marginal after the room's steps (`None`: the run failed).
fn tv(
    r: &HardContactRoom,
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
fn the_histogram_replay_of_a_room_is_the_brute_force_marginal() {
    // The sweep of the bench report takes its exact marginal from the histogram filter.
    let hard = ContactSensor::perfect(0);
    let noisy = ContactSensor::new(0, 0.95, 0.02).unwrap();
    for sensor in [hard, noisy] {
        for seed in [0, 1, 100, 200, 201, 229] {
            let r = HardContactRoom::generate(seed, sensor);
            let mut f = HistogramFilter::new(GridMarginal::uniform(r.grid), sensor).unwrap();
            for s in &r.steps {
                f.apply_step(s, sensor).unwrap();
            }
            let exact = exact(&r, sensor);
            let diff = f
                .marginal()
                .mass()
                .iter()
                .zip(&exact)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(diff < 1e-12, "room {seed}: {diff}");
        }
    }
}

#[test]
fn a_dual_fraction_of_zero_is_the_motion_filter_bit_for_bit() {
    let sensor = ContactSensor::perfect(0);
    for seed in 0..3 {
        let r = HardContactRoom::generate(seed, sensor);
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
        let r = HardContactRoom::generate(seed, sensor);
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
    use haptic::particle::{Multinomial, Resampler, Systematic};
    let mut floor = [0.0; 2];
    let count = rooms.end - rooms.start;
    for seed in rooms {
        let exact = exact(&HardContactRoom::generate(seed, sensor), sensor);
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
fn under_false_alarms_the_manifold_marginal_converges_to_the_exact_one() {
    // A reading of contact is possible off the walls (a false alarm), where the dual particles
    // never land: the motion particles alone weigh the posterior there. Mixing the dual draws
    // into the whole posterior instead would pile mass on the walls at every count (that
    // error falls by less than 2 from 2,000 to 32,000 particles; here it falls by about 3, the
    // Monte Carlo rate's 4 less the kernel's bias). Half the particles are dual at every
    // reading of contact, starving or not.
    let sensor = ContactSensor::new(0, 0.95, 0.02).unwrap();
    let always = Proposal::Manifold {
        dual_fraction: 0.5,
        bandwidth: None,
        min_ess: f64::INFINITY,
    };
    let (small, f1) = mean_tv(0..6, 1000, sensor, 2000, always);
    let (large, f2) = mean_tv(0..6, 1000, sensor, 32_000, always);
    assert_eq!((f1, f2), (0, 0));
    assert!(large < small / 2.5, "{small} -> {large}");
}

#[test]
fn under_false_alarms_the_manifold_proposal_is_no_worse_than_the_motion_one() {
    // The held-out rooms under detection 0.95 and false alarms 0.02, at the counts where the
    // motion proposal starves now and then (at 3,000 and more neither draws a dual particle).
    let sensor = ContactSensor::new(0, 0.95, 0.02).unwrap();
    for n in [300, 1000] {
        let (motion, f1) = mean_tv(200..230, 7000, sensor, n, Proposal::Motion);
        let (manifold, f2) = mean_tv(200..230, 7000, sensor, n, Proposal::manifold());
        assert_eq!((f1, f2), (0, 0));
        assert!(
            manifold <= motion,
            "{n} particles: {manifold} against {motion}"
        );
    }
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
                        HardContactRoom::generate(s, sensor)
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
