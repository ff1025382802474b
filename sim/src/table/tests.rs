//! Tests of the table search.

use super::episode::*;
use super::world::*;
use haptic_core::sensing::{AxisBox, Feature, FeatureVector};
use haptic_core::{Point3, Vector3};
use haptic_policy::BeliefFeatures;
use haptic_policy::compress::{Compress, CompressConfig, Compressor};
use haptic_policy::{Greedy, SpeedLaw};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

#[test]
fn recovery_draws_points_on_the_felt_feature() {
    let t = TableTask::standard();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for felt in [Feature::Corner, Feature::Edge, Feature::Surface] {
        for _ in 0..300 {
            let p = t.feature_point(felt, &mut rng);
            assert_eq!(Feature::strongest(&t.sense(p)), felt, "{felt} at {p:?}");
            assert!(p.z > 0.0 && !t.solids().iter().any(|s| s.interior_contains(p)));
        }
    }
    // Near the belief: of points on the table's surfaces, those chosen near a spot on the
    // top are closer to it than uniform draws are on average.
    let around = Point3::new(1.0, 1.0, 0.75);
    let mean = |near: bool, rng: &mut ChaCha8Rng| {
        (0..400)
            .map(|_| {
                let p = if near {
                    t.feature_point_near(Feature::Surface, around, 0.1, rng)
                } else {
                    t.feature_point(Feature::Surface, rng)
                };
                (p - around).norm()
            })
            .sum::<f64>()
            / 400.0
    };
    let (near, far) = (mean(true, &mut rng), mean(false, &mut rng));
    assert!(near < 0.75 * far, "{near} vs {far}");
}

#[test]
fn task_validation() {
    let t = TableTask::standard();
    let b = |a: [f64; 3], c: [f64; 3]| AxisBox::new(Point3::from(a), Point3::from(c)).unwrap();
    let floating = b([1.6, 1.2, 0.8], [1.65, 1.25, 0.85]);
    assert!(TableTask::new(t.room, t.table, floating, t.start, 250.0, 0.015).is_err());
    let into_table = b([0.35, 0.2, 0.7], [2.25, 0.9, 1.0]);
    assert!(TableTask::new(t.room, t.table, t.block, into_table, 250.0, 0.015).is_err());
    assert!(TableTask::new(t.room, t.table, t.block, t.start, 250.0, 0.0).is_err());
    assert!(TableTask::new(t.room, t.table, t.block, t.start, -1.0, 0.01).is_err());
    assert!((t.goal() - Point3::new(1.625, 1.225, 0.75)).norm() < 1e-12);
    assert!(t.reached(Point3::new(1.625, 1.19, 0.76)));
    assert!(!t.reached(Point3::new(1.625, 1.18, 0.76)));
}

#[test]
fn the_hand_never_enters_a_solid_and_slides_along_the_top() {
    let t = TableTask::standard();
    // Down onto the top, then along it: z stays on the top.
    let p = t.slide(Point3::new(1.0, 1.0, 0.9), Vector3::new(0.05, 0.0, -0.3));
    assert!((p - Point3::new(1.05, 1.0, 0.75)).norm() < 1e-12, "{p:?}");
    let q = t.slide(p, Vector3::new(0.1, 0.05, -0.02));
    assert!((q - Point3::new(1.15, 1.05, 0.75)).norm() < 1e-12, "{q:?}");
    // Into the block's side from the top: stopped on its face x = 1.6, sliding in y.
    let r = t.slide(Point3::new(1.5, 1.22, 0.75), Vector3::new(0.2, 0.01, -0.01));
    assert!((r - Point3::new(1.6, 1.23, 0.75)).norm() < 1e-12, "{r:?}");
    // Diagonally into the front top edge, exactly at it: both axes blocked, on the edge.
    let e = t.slide(
        Point3::new(1.0, 0.59, 0.76),
        Vector3::new(0.03, 0.02, -0.02),
    );
    assert!((e - Point3::new(1.03, 0.6, 0.75)).norm() < 1e-9, "{e:?}");
    assert_eq!(t.sense(e)[1], 1.0);
    // Into the front-left corner region from outside: ends on the faces, not inside.
    let c = t.slide(Point3::new(0.5, 0.55, 0.8), Vector3::new(0.2, 0.2, -0.2));
    assert!(!t.sensor().world().in_solid(c));
    // The room's walls stop the hand.
    let w = t.slide(Point3::new(0.1, 0.1, 1.5), Vector3::new(-1.0, 0.0, 1.0));
    assert_eq!(w, Point3::new(0.0, 0.1, 1.6));
    // A particle jittered into the table is put back on its nearest face.
    let s = t.slide(Point3::new(1.0, 1.0, 0.74), Vector3::zeros());
    assert!((s - Point3::new(1.0, 1.0, 0.75)).norm() < 1e-12);
    // Random moves from random points: never inside a solid, always inside the room.
    let mut r = rng(3);
    let room = t.room();
    let mut p = Point3::new(1.0, 0.4, 0.9);
    for _ in 0..20_000 {
        let d =
            Vector3::from_fn(|_, _| r.random::<f64>() - 0.5) * 0.3 - Vector3::new(0.0, 0.0, 0.05);
        let q = t.slide(p, d);
        assert!(!t.sensor().world().in_solid(q), "{p:?} + {d:?} -> {q:?}");
        assert!(room.contains(q));
        // The move never goes further than commanded.
        assert!((q - p).norm() <= d.norm() + 1e-9);
        p = q;
    }
}

#[test]
fn sensing_at_corner_edge_surface_and_air() {
    let t = TableTask::standard();
    let top = t.top();
    let corner = t.sense(Point3::new(0.55, 0.6, top));
    assert_eq!(corner, [1.0, 1.0, 1.0, 0.0]);
    let edge = t.sense(Point3::new(1.0, 0.6, top));
    assert_eq!(edge, [0.0, 1.0, 1.0, 0.0]);
    let surface = t.sense(Point3::new(1.0, 1.0, top));
    assert_eq!(surface, [0.0, 0.0, 1.0, 0.0]);
    let air = t.sense(Point3::new(1.0, 0.3, 0.9));
    assert_eq!(air, [0.0, 0.0, 0.0, 1.0]);
    // 1 cm above the top the surface is almost never sensed; 4 mm above, with 1/e.
    let y = t.sense(Point3::new(1.0, 1.0, top + 0.01));
    assert!(y[2] < 0.002 && y[3] > 0.998, "{y:?}");
    let y = t.sense(Point3::new(1.0, 1.0, top + 0.004));
    assert!((y[2] - (-1.0f64).exp()).abs() < 1e-12);
    // The block is part of the world: its top corner is a corner.
    let b = t.block().max();
    assert_eq!(t.sense(b)[0], 1.0);
}

#[test]
fn experiments_and_priors() {
    let t = TableTask::standard();
    let table = t.table();
    for k in 1..=4 {
        let s = Start::experiment(&t, k).unwrap();
        let b = s.believed(&t);
        let over = |p: Point3| table.min().x < p.x && p.x < table.max().x && p.y > table.min().y;
        match k {
            1 => assert!(!over(s.truth) && !over(b) && (s.truth - b).norm() > 1.2),
            2 => assert!(over(s.truth) && over(b) && (s.truth - b).norm() > 0.8),
            3 => assert!(!over(s.truth) && over(b)),
            _ => assert!((s.truth - b).norm() < 0.1),
        }
        // The MAP of the prior is at the believed start.
        let ps = s.prior.sample(&t, 2000, &mut rng(k as u64)).unwrap();
        let near = ps.iter().filter(|p| (*p - b).norm() < 0.05).count();
        assert!(near > 300, "{near}");
        assert!(ps.iter().all(|p| t.start_region().contains(*p)));
    }
    assert!(Start::experiment(&t, 0).is_err() && Start::experiment(&t, 5).is_err());
    // A true start outside the prior's support is an error.
    let prior = Prior::Mixture {
        centre: Point3::new(1.0, 0.5, 0.9),
        sigma: 0.03,
        weight: 0.5,
    };
    assert!(Start::new(&t, Point3::new(1.0, 0.3, 0.9), prior).is_err());
    // Inside the block is no start either, though the start region holds it.
    let inside = Point3::new(1.62, 1.22, 0.77);
    assert!(t.start_region().contains(inside) && !t.is_start(inside));
    assert!(Start::new(&t, inside, Prior::Uniform).is_err());
    // The demonstrations' starting areas: in front, left end, right end, on the top.
    let table = t.table();
    for k in 0..4 {
        let s = Start::demonstration(&t, k, &mut rng(9)).unwrap();
        let p = s.truth;
        match k {
            0 => assert!(p.y < table.min().y && p.z > table.max().z),
            1 => assert!(p.x < table.min().x + 0.3 && p.y > table.min().y),
            2 => assert!(p.x > table.max().x - 0.3 && p.y > table.min().y),
            _ => assert!(p.z == table.max().z && t.sense(p)[2] == 1.0),
        }
        assert_eq!(s.prior, Prior::Uniform);
    }
    assert!(Start::demonstration(&t, 4, &mut rng(9)).is_err());
    let bad = Prior::Mixture {
        centre: Point3::new(1.0, 0.5, 0.9),
        sigma: 0.03,
        weight: 1.0,
    };
    assert!(Start::new(&t, Point3::new(1.0, 0.5, 0.9), bad).is_err());
}

fn localising_run(
    seed: u64,
    bw: Option<f64>,
    n: usize,
    sigma: f64,
    floor: f64,
) -> (Episode, Vec<BeliefFeatures<3>>) {
    // The standard room, table and block, with a prior over the air in front of the table and
    // over its first 30 cm (the block, and the physics that piles particles against its faces,
    // out of the prior's reach): the belief is about the table's front edge and corners.
    let s = TableTask::standard();
    let front = AxisBox::new(Point3::new(0.35, 0.2, 0.8), Point3::new(2.25, 0.9, 1.0)).unwrap();
    let t = TableTask::new(s.room(), s.table(), s.block(), front, 250.0, 0.015).unwrap();
    // The truth over the table, 20 cm behind the front edge at x = 1.2.
    let start = Start::new(&t, Point3::new(1.2, 0.8, 0.85), Prior::Uniform).unwrap();
    let mut compressor = Compressor::new(CompressConfig::default()).unwrap();
    let mut seen = Vec::new();
    let (mut touched, mut left) = (false, 0usize);
    let mut script = |b: &BeliefFeatures<3>, y: &FeatureVector, _: &Vector3, _: &mut dyn Rng| {
        seen.push(*b);
        touched |= y[3] < 0.5;
        if y[0] > 0.5 || left > 0 {
            left += 1; // at the corner: stay
        }
        let (along, out) = if left > 0 {
            (Vector3::y(), -Vector3::x())
        } else {
            (-Vector3::x(), -Vector3::y())
        };
        Ok(if !touched {
            Vector3::new(0.0, 0.0, -0.015) // down to the top
        } else if left > 0 {
            Vector3::zeros()
        } else if y[1] > 0.3 {
            along * 0.006 + out * 0.001 // along the edge
        } else if y[2] > 0.5 {
            out * 0.01 - Vector3::z() * 0.002 // on the top: out to the edge
        } else {
            -out * 0.006 // just over the edge: back onto the top
        })
    };
    let config = EpisodeConfig {
        particles: n,
        max_steps: 200,
        bandwidth: bw,
        motion_sigma: sigma,
        likelihood_floor: floor,
        ..EpisodeConfig::default()
    };
    let ep = run_with(
        &t,
        &start,
        &mut script,
        &mut |pf| pf.compress_with(&mut compressor),
        &config,
        &mut rng(seed),
    )
    .unwrap();
    (ep, seen)
}

/// The narrow regularisation kernel of the edge-to-corner runs. The default kernel
/// ([`EpisodeConfig::bandwidth`], 0.16) keeps the truth over long searches, but a hand that
/// rests on a corner under it keeps a belief split between the corner and the edge: the
/// final MAP of these runs is 26 to 85 cm off at 0.16 and at 0.1, over seeds 0..12.
const NARROW: Option<f64> = Some(0.01);

/// One edge-to-corner run (under [`NARROW`]): the hand ends on the front-left corner, having felt it, and the
/// entropy has fallen by more than 5 nats. Returns the error of the final MAP (metres).
fn edge_to_corner_error(seed: u64) -> f64 {
    let d = EpisodeConfig::default();
    let (ep, seen) = localising_run(seed, NARROW, 2000, d.motion_sigma, d.likelihood_floor);
    let last = ep.path.last().unwrap();
    assert!(
        (last - Point3::new(0.55, 0.6, 0.75)).norm() < 0.01,
        "{last:?}"
    );
    assert!(ep.sensed.iter().any(|y| y[0] > 0.5));
    let (first, end) = (seen[0], seen.last().unwrap());
    assert!(
        end.entropy < first.entropy - 5.0,
        "{} -> {}",
        first.entropy,
        end.entropy
    );
    (end.map - last).norm()
}

#[test]
fn the_belief_localises_after_following_an_edge_to_a_corner() {
    // Seed 0 ends within 2 cm of the truth (0.5 cm measured).
    let e = edge_to_corner_error(0);
    assert!(e < 0.02, "{e}");
}

#[test]
#[cfg_attr(debug_assertions, ignore = "statistical: run with --release")]
fn edge_to_corner_localisation_rate() {
    // A few survivors of a 3D prior (the sensor's range is millimetres) often all miss the
    // corner, and the belief settles on the wrong place along the edge: over seeds 0..12,
    // 5 of 12 runs end within 3 cm under the manifold proposal (3 of 12 with the motion
    // proposal, the likelihood floor and the resets that were the default before; over
    // seeds 0..24, 8 against 4), every run with the entropy down by more than 5 nats.
    let localised = (0..12).filter(|&s| edge_to_corner_error(s) < 0.03).count();
    assert!(localised >= 4, "{localised} of 12");
}

#[test]
fn episodes_are_seeded_deterministic_and_greedy_runs() {
    let t = TableTask::standard();
    let start = Start::experiment(&t, 4).unwrap();
    let config = EpisodeConfig {
        particles: 400,
        max_steps: 60,
        ..EpisodeConfig::default()
    };
    let run = |seed| {
        let mut g = Greedy::new(SpeedLaw::new(t.goal(), 0.5, 0.005, 0.015).unwrap());
        let mut m = Compressor::new(CompressConfig::default()).unwrap();
        run_episode(
            &t,
            &start,
            &mut g,
            &mut |pf| pf.compress_with(&mut m),
            &config,
            &mut rng(seed),
        )
        .unwrap()
    };
    let (a, b, c) = (run(1), run(1), run(2));
    assert_eq!(a, b);
    assert_ne!(a.features, c.features);
    assert_eq!(a.path.len(), a.steps + 1);
    assert_eq!(a.sensed.len(), a.steps + 1);
    assert_eq!(a.features.len(), a.steps);
    let along: f64 = a.path.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    assert!((along - a.distance).abs() < 1e-9);
    for p in &a.path {
        assert!(!t.sensor().world().in_solid(*p));
    }
    // A bad configuration is an error, not a panic.
    let bad = EpisodeConfig {
        likelihood_floor: 1.0,
        ..config
    };
    let mut g = Greedy::new(SpeedLaw::new(t.goal(), 0.5, 0.005, 0.015).unwrap());
    let mut m = Compressor::new(CompressConfig::default()).unwrap();
    assert!(
        run_episode(
            &t,
            &start,
            &mut g,
            &mut |pf| pf.compress_with(&mut m),
            &bad,
            &mut rng(1)
        )
        .is_err()
    );
}

#[test]
fn a_reading_that_contradicts_most_particles_keeps_the_belief_finite() {
    let t = TableTask::standard();
    // Every particle in the air in front of the table, the truth on the top: the first
    // reading contradicts them all.
    let start = Start::new(&t, Point3::new(1.0, 0.85, 0.8), Prior::Uniform).unwrap();
    let mut script = |_: &BeliefFeatures<3>, _: &FeatureVector, _: &Vector3, _: &mut dyn Rng| {
        Ok(Vector3::new(0.0, 0.0, -0.1))
    };
    let config = EpisodeConfig {
        particles: 300,
        max_steps: 3,
        ..EpisodeConfig::default()
    };
    let mut m = Compressor::new(CompressConfig::default()).unwrap();
    let ep = run_with(
        &t,
        &start,
        &mut script,
        &mut |pf| pf.compress_with(&mut m),
        &config,
        &mut rng(4),
    )
    .unwrap();
    assert_eq!(ep.steps, 3);
    // The hand lands on the top in the first step; the reset puts the belief there (on the
    // felt surface) instead of leaving it in the air it had ruled out.
    let last = ep.features[2].map;
    assert!((last.z - t.top()).abs() < 0.03, "{last:?}");
}

#[test]
fn a_reset_then_the_reading_is_the_reading_applied_once() {
    // The recovery refreshes the belief as it was before the reading, and the reading is then
    // applied once: the same particles and weights as doing exactly that by hand. Refreshing
    // the belief after the reading, then applying it again, counts it twice.
    let t = TableTask::standard();
    let config = EpisodeConfig {
        particles: 3000,
        reset_below: 0.999,
        proposal: haptic_particle::Proposal::Motion,
        ..EpisodeConfig::default()
    };
    // A slab of particles just over the table top, 0 to 4 cm above it.
    let mut g = rng(8);
    let particles: Vec<Point3> = (0..config.particles)
        .map(|_| {
            let u = [g.random::<f64>(), g.random::<f64>(), g.random::<f64>()];
            Point3::new(0.6 + 1.4 * u[0], 0.65 + 0.8 * u[1], 0.75 + 0.04 * u[2])
        })
        .collect();
    let pconfig = haptic_particle::ParticleConfig {
        particles: config.particles,
        bounds: Some((t.room().min(), t.room().max())),
        ..haptic_particle::ParticleConfig::default()
    };
    let frame = t.frame(0.05).unwrap();
    let pf: TableFilter =
        haptic_particle::ParticleFilter::from_particles(frame, particles, pconfig, rng(9)).unwrap();
    // The top felt: the particles more than a centimetre above it can hardly explain it.
    let y = t.sense(Point3::new(1.2, 0.8, 0.75));
    assert!(y[2] > 0.5, "{y:?}");
    let mut absorbed = pf.clone();
    assert!(absorb(&t, &mut absorbed, y, &config, &mut rng(10)).unwrap());
    let mut by_hand = recover(&t, &pf, &y, &mut rng(10)).unwrap();
    assert!(weigh(&t, &mut by_hand, y, &config).unwrap());
    assert_eq!(absorbed.particles(), by_hand.particles());
    assert_eq!(absorbed.weights(), by_hand.weights());
    // Counting it twice gives another belief.
    let mut once = pf.clone();
    assert!(weigh(&t, &mut once, y, &config).unwrap());
    let mut twice = recover(&t, &once, &y, &mut rng(10)).unwrap();
    assert!(weigh(&t, &mut twice, y, &config).unwrap());
    assert_ne!(absorbed.particles(), twice.particles());
}

#[test]
fn the_highest_probability_region_takes_the_most_probable_cells_first() {
    // 60, 30 and 10 equal particles in three 5 cm cells of the belief's frame.
    let t = TableTask::standard();
    let frame = t.frame(0.05).unwrap();
    let centre = |k: f64| Point3::new(0.525 + 0.05 * k, 0.525, 1.025);
    let mut particles = vec![centre(0.0); 60];
    particles.extend(vec![centre(2.0); 30]);
    particles.extend(vec![centre(4.0); 10]);
    let config = haptic_particle::ParticleConfig {
        particles: 100,
        ..haptic_particle::ParticleConfig::default()
    };
    let pf: TableFilter =
        haptic_particle::ParticleFilter::from_particles(frame, particles, config, rng(1)).unwrap();
    let mut bins = Vec::new();
    let inside = |p: Point3, level: f64, bins: &mut Vec<(usize, f64)>| {
        in_highest_region(&pf, p, level, bins)
    };
    // 95 %: the three cells (the two most probable hold 90 %).
    assert!(inside(centre(0.0), 0.95, &mut bins));
    assert!(inside(
        centre(2.0) + Vector3::new(0.02, 0.0, 0.0),
        0.95,
        &mut bins
    ));
    assert!(inside(centre(4.0), 0.95, &mut bins));
    // 85 %: the first two only; an empty cell and a point off the frame never.
    assert!(inside(centre(2.0), 0.85, &mut bins));
    assert!(!inside(centre(4.0), 0.85, &mut bins));
    assert!(!inside(centre(1.0), 0.999, &mut bins));
    assert!(!inside(Point3::new(-1.0, 0.5, 1.0), 0.999, &mut bins));
}

#[test]
fn a_truth_drawn_from_the_belief_is_in_its_highest_region_as_often_as_the_level_says() {
    // 300 particles uniform over the start region (a cell of 5 cm holds 0.12 of a particle
    // on average) and the truth drawn from the same distribution: inside the 95 % region at
    // least 95 % of the time, up to the sampling error of 2000 trials. A rule that asks for a
    // particle in the truth's own cell would put it inside about one time in nine.
    let t = TableTask::standard();
    let frame = t.frame(0.05).unwrap();
    let config = haptic_particle::ParticleConfig {
        particles: 300,
        ..haptic_particle::ParticleConfig::default()
    };
    let mut g = rng(21);
    let mut bins = Vec::new();
    let (mut inside, mut lost) = (0, 0);
    for _ in 0..2000 {
        let ps: Vec<Point3> = (0..300).map(|_| t.uniform_start(&mut g)).collect();
        let pf: TableFilter =
            haptic_particle::ParticleFilter::from_particles(frame, ps, config, rng(1)).unwrap();
        inside += usize::from(in_highest_region(
            &pf,
            t.uniform_start(&mut g),
            0.95,
            &mut bins,
        ));
        // The same belief gathered into a 3 cm blob: a truth 30 cm away is outside.
        let blob: Vec<Point3> = (0..300)
            .map(|_| {
                Point3::new(1.0, 1.0, 0.8)
                    + (t.uniform_start(&mut g) - Point3::new(1.3, 0.975, 0.85)) * 0.02
            })
            .collect();
        let pf: TableFilter =
            haptic_particle::ParticleFilter::from_particles(frame, blob, config, rng(1)).unwrap();
        lost += usize::from(in_highest_region(
            &pf,
            Point3::new(1.3, 1.0, 0.8),
            0.95,
            &mut bins,
        ));
    }
    assert!(inside >= 1870, "{inside} of 2000 inside");
    assert_eq!(lost, 0);
}
