//! The manifold particle filter on SE(2): a disc robot with a bumper in a walled room with
//! boxes, turning to and fro in place with its left side against a wall. Particles proposed by
//! the motion alone rarely land in the thin band where the side touches (1 cm across) and the
//! filter starves; particles drawn on the contact manifold ([`BumperProposal`], near the
//! predicted particles, nine in ten of the particles under a certain contact) keep it
//! populated. Both are judged against a run of 100,000 particles with the motion proposal.
//! The commanded turns go through `WorldMap::move_pose_until_blocked` with noise on the
//! translation and the heading, so a particle pushed into the wall stays clear of it. The
//! scene (the room, the bumper, the start, the turns, their noise and the prior) is
//! [`BumperScene::standard`], shared with the bench report's `--manifold-sweep`.

use haptic::core::{BayesFilter, Grid2, GridFrame, Isometry2, Point2};
use haptic::particle::dual::se2::BumperProposal;
use haptic::particle::{ParticleConfig, ParticleFilter, Proposal, heading, wrap_angle};
use haptic::sim::rooms::BumperScene;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a run ends with: the weighted mean pose, the smallest effective sample size after an
/// update (and its resampling), and the number of distinct poses of positive weight right
/// after the first update (resampled copies are the same pose: the ancestors that survive).
#[derive(Clone, Copy, Debug)]
struct Run {
    mean: Isometry2,
    min_ess: f64,
    distinct: usize,
}

/// The number of distinct poses of positive weight.
fn distinct(pf: &ParticleFilter<Isometry2, ChaCha8Rng>) -> usize {
    pf.particles()
        .iter()
        .zip(pf.weights())
        .filter(|&(_, &w)| w > 0.0)
        .map(|(p, _)| {
            (
                p.translation.x.to_bits(),
                p.translation.y.to_bits(),
                p.rotation.im.to_bits(),
            )
        })
        .collect::<std::collections::HashSet<_>>()
        .len()
}

/// A filter of `n` particles from the prior about the start, through the steps and the
/// readings of the truth, with the motion proposal or the manifold one.
fn run(n: usize, manifold: bool, seed: u64) -> Run {
    let scene = BumperScene::standard();
    let w = &scene.world;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // The prior: 30 cm and 0.15 rad about the start, the disc free.
    let particles = scene.prior(n, &mut rng);
    let frame = GridFrame::new(Grid2::new(40, 30).unwrap(), 0.1, Point2::origin()).unwrap();
    let config = ParticleConfig {
        particles: n,
        bounds: Some(scene.bounds()),
        ..ParticleConfig::default()
    };
    let mut pf = ParticleFilter::from_particles(frame, particles, config, rng).unwrap();
    let (b, radius, mut truth) = (scene.bumper, scene.radius, scene.start);
    let (mut min_ess, mut first) = (f64::INFINITY, None);
    for &step in &scene.steps {
        truth = w.move_pose_until_blocked(&truth, &step, radius).unwrap();
        pf.predict_with(|r, p| {
            w.move_pose_until_blocked(&p, &scene.noisy(&step, r), radius)
                .unwrap_or(p)
        })
        .unwrap();
        let felt = w.pose_bumper_expected(&truth, radius, b.reach()).map(Some);
        if manifold {
            let (lo, hi) = pf.position_box().unwrap();
            let reading = BumperProposal::new(w, radius, b, felt)
                .unwrap()
                .with_window(lo, hi)
                .unwrap();
            pf.update_with_proposal(&reading, Proposal::manifold())
                .unwrap();
        } else {
            pf.update_log_likelihood(&w.pose_bumper_log_likelihood(radius, b, felt))
                .unwrap();
        }
        min_ess = min_ess.min(pf.effective_sample_size());
        first = first.or(Some(distinct(&pf)));
    }
    Run {
        mean: pf.moments().0,
        min_ess,
        distinct: first.unwrap_or(0),
    }
}

/// Position and heading distance between two poses.
fn errors(a: &Isometry2, b: &Isometry2) -> (f64, f64) {
    let d = (a.translation.vector - b.translation.vector).norm();
    (d, wrap_angle(heading(a) - heading(b)).abs())
}

#[test]
fn the_manifold_proposal_localises_where_the_motion_proposal_starves() {
    let scene = BumperScene::standard();
    let w = &scene.world;
    // The truth turns in place, its left side feeling the wall all along.
    let mut truth = scene.start;
    for step in &scene.steps {
        truth = w
            .move_pose_until_blocked(&truth, step, scene.radius)
            .unwrap();
        let felt = w.pose_bumper_expected(&truth, scene.radius, scene.bumper.reach());
        assert_eq!(felt, [false, true, false, false], "{truth:?}");
    }
    let reference = run(100_000, false, 1);
    let (rd, rh) = errors(&reference.mean, &truth);
    println!(
        "reference (100000 particles, motion): position error {rd:.4} m, heading error {rh:.4} rad, min ESS {:.0}",
        reference.min_ess
    );
    // Root mean square errors against the reference, and the least number of surviving
    // ancestors, over eight runs of 1,000 particles per proposal.
    let seeds = 2..10u64;
    let mut sums = [[0.0f64; 2]; 2];
    let mut fewest = [usize::MAX; 2];
    for seed in seeds.clone() {
        for (m, manifold) in [false, true].into_iter().enumerate() {
            let r = run(1000, manifold, seed);
            let (d, h) = errors(&r.mean, &reference.mean);
            let (td, th) = errors(&r.mean, &truth);
            println!(
                "seed {seed} {}: against the reference {d:.4} m {h:.4} rad, against the truth {td:.4} m {th:.4} rad, {} distinct after the first reading",
                if manifold { "manifold" } else { "motion  " },
                r.distinct
            );
            sums[m][0] += d * d;
            sums[m][1] += h * h;
            fewest[m] = fewest[m].min(r.distinct);
        }
    }
    let runs = seeds.count() as f64;
    let rms = sums.map(|s| s.map(|v| (v / runs).sqrt()));
    println!(
        "RMS against the reference: motion {:.4} m {:.4} rad, manifold {:.4} m {:.4} rad; fewest distinct: motion {}, manifold {}",
        rms[0][0], rms[0][1], rms[1][0], rms[1][1], fewest[0], fewest[1]
    );
    // The motion proposal starves: few ancestors survive the first reading. The manifold
    // proposal keeps hundreds of distinct poses on the band.
    assert!(fewest[1] > 250 && fewest[1] > 4 * fewest[0], "{fewest:?}");
    // With 1,000 particles it agrees with 100,000 motion particles, better than the motion
    // proposal of 1,000 does.
    assert!(rms[1][0] < 0.05 && rms[1][1] < 0.02, "{rms:?}");
    assert!(
        rms[1][0] < 0.75 * rms[0][0] && rms[1][1] < rms[0][1],
        "{rms:?}"
    );
}
