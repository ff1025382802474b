//! The particle filter over its three built-in states: value stability of 2D points against recorded
//! streams, 3D points against a Gaussian closed form, SE(2) localisation in a known room, the
//! per-dimension bandwidth, and bit-identical runs for any thread count.

use std::f64::consts::PI;

use haptic::core::{
    BayesFilter, Belief, Cell, Error, Grid2, Grid3, GridFrame, GridMarginal, Isometry2, Point2,
    Point3, Position, Vector2, Vector3,
};
use haptic::particle::{
    ParticleConfig, ParticleFilter, PoseFilter, Scheme, heading, silverman_bandwidth, wrap_angle,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn fnv(h: &mut u64, x: u64) {
    for b in x.to_le_bytes() {
        *h ^= u64::from(b);
        *h = h.wrapping_mul(0x100000001b3);
    }
}

/// A standard normal (the first of a Box-Muller pair), for test data only.
fn gauss(r: &mut ChaCha8Rng) -> f64 {
    haptic::policy::random::normal_pair(r).0
}

/// (scheme, bounded, hash of particles and weights, log evidence, entropy, MAP x, MAP y,
/// resamplings), recorded when the prior's draw became a systematic sample of its cells: any
/// change to how the filter consumes its random streams moves a particle and shows here.
type Pin = (Scheme, bool, u64, u64, u64, u64, u64, usize);
const PINS: [Pin; 8] = [
    (
        Scheme::Systematic,
        false,
        0xf37b7095eb8d79f1,
        0xc0149b681cfd99c9,
        0x3ff8175fabec981a,
        0x4015f1c3f8478895,
        0x4004d92b6a6fb79e,
        3,
    ),
    (
        Scheme::Systematic,
        true,
        0x9909557b09853822,
        0xc0149c40ac536e12,
        0x3ff7b495013c48ec,
        0x4015f7ef1a0bdbbe,
        0x4004bf09a9d74a6f,
        3,
    ),
    (
        Scheme::Stratified,
        false,
        0xb6d9968d563cf9db,
        0xc014a6542d58b078,
        0x3ff8d36ecd460114,
        0x40160610a58e06e7,
        0x4004b77294b6e0fe,
        3,
    ),
    (
        Scheme::Stratified,
        true,
        0x974e08126405a252,
        0xc014b61179bf2860,
        0x3ff8beb5780cc010,
        0x4015ff723cb39968,
        0x4004cae38f5251a1,
        3,
    ),
    (
        Scheme::Multinomial,
        false,
        0xa02e3c8e4f065ee5,
        0xc014a00a0715f4c2,
        0x3ff851d59aff4e63,
        0x4015e93aee55a911,
        0x4004d4e0996ae8d8,
        3,
    ),
    (
        Scheme::Multinomial,
        true,
        0xf693c83930b328a8,
        0xc014b3c2c8a8ca1a,
        0x3ff89b3dcc21c244,
        0x4015ecb479ee7dc8,
        0x4004cae6ca346150,
        3,
    ),
    (
        Scheme::Residual,
        false,
        0x6df8775414d2f8ee,
        0xc014edc7b31d57b3,
        0x3ff89803fed71ba4,
        0x401606fc15007711,
        0x4004a9f5bca62463,
        3,
    ),
    (
        Scheme::Residual,
        true,
        0x2fe36d3071c601da,
        0xc014ba470446a7c8,
        0x3ff78d9308ebd43d,
        0x4015fbbe0656a04e,
        0x4004c94a0c7b92ef,
        3,
    ),
];

#[test]
fn points_in_the_plane_are_value_stable() {
    for (k, (scheme, bounded, hash, evidence, entropy, mx, my, resamplings)) in
        PINS.into_iter().enumerate()
    {
        let k = k / 2;
        let grid = Grid2::new(10, 8).unwrap();
        let w: Vec<f64> = (0..80).map(|i| 1.0 + (i % 8) as f64).collect();
        let prior = GridMarginal::from_weights(grid, w).unwrap();
        let config = ParticleConfig {
            particles: 5000,
            motion_sigma: 0.2,
            regularise: true,
            scheme,
            chunk: 700,
            bounds: bounded.then(|| (Point2::new(0.0, 0.0), Point2::new(10.0, 8.0))),
            ..ParticleConfig::default()
        };
        let frame = GridFrame::new(grid, 1.0, Point2::new(0.0, 0.0)).unwrap();
        let rng = ChaCha8Rng::seed_from_u64(11 + k as u64);
        let mut pf = ParticleFilter::from_prior(frame, prior.clone(), config, rng).unwrap();
        for s in 0..6 {
            pf.predict(&Vector2::new(0.3, -0.1)).unwrap();
            if s % 2 == 0 {
                let c = s as f64 * 0.3;
                pf.update(&move |p: &Point2| -((p.x - 4.0 - c).powi(2)) / 0.5)
                    .unwrap();
            } else {
                pf.update_likelihood(|p: &Point2| (-(p.y - 3.0).powi(2)).exp() + 1e-3)
                    .unwrap();
            }
        }
        let mut h = 0xcbf29ce484222325u64;
        for p in pf.particles() {
            fnv(&mut h, p.x.to_bits());
            fnv(&mut h, p.y.to_bits());
        }
        for w in pf.weights() {
            fnv(&mut h, w.to_bits());
        }
        let name = format!("{scheme:?}, bounded {bounded}");
        assert_eq!(h, hash, "{name}: particles or weights");
        assert_eq!(pf.log_evidence().to_bits(), evidence, "{name}");
        // The histogram is normalised by the core's marginal (which now scales by the largest
        // weight first): the entropy is the same to rounding.
        assert!(
            (pf.entropy() - f64::from_bits(entropy)).abs() < 1e-12,
            "{name}"
        );
        assert_eq!(pf.resamplings(), resamplings, "{name}");
        // The MAP estimate is the in-cell mean, now computed with normalised weights: the
        // same to rounding.
        let m = pf.map_estimate();
        assert!((m.x - f64::from_bits(mx)).abs() < 1e-12, "{name}: {m}");
        assert!((m.y - f64::from_bits(my)).abs() < 1e-12, "{name}: {m}");
    }
}

/// A Gaussian prior in 3D, moved with Gaussian noise and weighed by a Gaussian likelihood:
/// the posterior mean, spread and evidence have closed forms. The marginal on a 3D frame is
/// the brute-force binning of the weighted particles and sums to one.
#[test]
fn points_in_3d_match_the_gaussian_closed_form() {
    let (s0, sm, sz) = (0.2, 0.1, 0.15);
    let (m0, v) = (Vector3::new(1.0, 0.9, 1.1), Vector3::new(0.1, 0.0, -0.05));
    let z = Vector3::new(1.25, 0.8, 1.0);
    let n = 200_000;
    let mut g = ChaCha8Rng::seed_from_u64(31);
    let particles: Vec<Point3> = (0..n)
        .map(|_| Point3::from(m0 + s0 * Vector3::new(gauss(&mut g), gauss(&mut g), gauss(&mut g))))
        .collect();
    let grid = Grid3::new(20, 20, 20).unwrap();
    let frame = GridFrame::new(grid, 0.1, Point3::origin()).unwrap();
    let config = ParticleConfig {
        motion_sigma: sm,
        ess_fraction: 0.0,
        ..ParticleConfig::default()
    };
    let mut pf = ParticleFilter::from_particles(frame, particles, config, g).unwrap();
    pf.predict(&v).unwrap();
    let like = move |p: &Point3| -(p.coords - z).norm_squared() / (2.0 * sz * sz);
    pf.update_log_likelihood(&like).unwrap();

    let vp = s0 * s0 + sm * sm;
    let mean = (sz * sz * (m0 + v) + vp * z) / (vp + sz * sz);
    let sd = (vp * sz * sz / (vp + sz * sz)).sqrt();
    let (m, spread) = pf.moments();
    // Standard error about sd / sqrt(ESS) = 0.125 / sqrt(1.2e5) = 3.6e-4 per axis.
    assert!((m.coords - mean).amax() < 2e-3, "{m} vs {mean}");
    for s in spread {
        assert!((s / sd - 1.0).abs() < 0.02, "{s} vs {sd}");
    }
    // ln p(z) with z ~ N(m0 + v, (vp + sz^2) I), up to the likelihood's missing constant.
    let var = vp + sz * sz;
    let want = -(z - m0 - v).norm_squared() / (2.0 * var) + 1.5 * (sz * sz / var).ln();
    assert!(
        (pf.log_evidence() - want).abs() < 0.01,
        "{} vs {want}",
        pf.log_evidence()
    );

    let marginal = pf.marginal();
    assert!((marginal.mass().iter().sum::<f64>() - 1.0).abs() < 1e-12);
    let mut brute = vec![0.0; grid.len()];
    for (p, w) in pf.particles().iter().zip(pf.weights()) {
        let c = (0..3).map(|k| (p[k] / 0.1).floor()).collect::<Vec<_>>();
        if c.iter().all(|&c| (0.0..20.0).contains(&c)) {
            brute[c[0] as usize + 20 * (c[1] as usize + 20 * c[2] as usize)] += w;
        }
    }
    let brute = GridMarginal::from_weights(grid, brute).unwrap();
    assert!(marginal.max_abs_diff(&brute).unwrap() < 1e-15);
    let map = pf.map_estimate();
    assert_eq!(frame.cell_from_world(&map), Some(marginal.map_cell()));
    assert!((map.coords - mean).amax() < 0.1, "{map}");
}

/// A room `[0, 4] x [0, 3]` with walls all round.
const ROOM: (f64, f64) = (4.0, 3.0);

/// The distance from `pose` to the wall straight ahead.
fn range_ahead(pose: &Isometry2) -> f64 {
    let (x, y) = (pose.translation.x, pose.translation.y);
    let (c, s) = (pose.rotation.re, pose.rotation.im);
    let along = |p: f64, d: f64, hi: f64| {
        if d > 1e-12 {
            (hi - p) / d
        } else if d < -1e-12 {
            -p / d
        } else {
            f64::INFINITY
        }
    };
    along(x, c, ROOM.0).min(along(y, s, ROOM.1))
}

/// The smallest angle between two headings.
fn angle_error(a: f64, b: f64) -> f64 {
    wrap_angle(a - b).abs()
}

/// One run of a robot driving a circle of radius 0.6 m in the room (0.15 m forward and a
/// 0.25 rad left turn per step, in the body frame), measuring the range to the wall ahead
/// with noise of 5 cm. It starts in the left half, which the prior says (the room's half-turn
/// symmetry would leave two modes otherwise), with no idea of its heading.
/// Returns the filter and, per step, the true pose and the MAP estimate.
fn localise(
    particles: usize,
    steps: usize,
    seed: u64,
) -> (PoseFilter<ChaCha8Rng>, Vec<(Isometry2, Isometry2)>) {
    let grid = Grid2::new(40, 30).unwrap();
    let frame = GridFrame::new(grid, 0.1, Point2::origin()).unwrap();
    let prior = GridMarginal::uniform_box(grid, Cell::new(0, 0), Cell::new(19, 29)).unwrap();
    let config = ParticleConfig {
        particles,
        motion_sigma: 0.01,
        heading_sigma: 0.01,
        regularise: true,
        bounds: Some((Point2::origin(), Point2::new(ROOM.0, ROOM.1))),
        chunk: 2048,
        ..ParticleConfig::default()
    };
    let rng = ChaCha8Rng::seed_from_u64(seed);
    let mut pf =
        ParticleFilter::from_prior_with_headings(frame, prior.clone(), -PI..PI, config, rng)
            .unwrap();
    let mut noise = ChaCha8Rng::seed_from_u64(seed + 1000);
    let delta = Isometry2::new(Vector2::new(0.15, 0.0), 0.25);
    let mut truth = Isometry2::new(Vector2::new(1.2, 1.0), 0.3);
    let sigma = 0.05;
    let mut out = Vec::new();
    for _ in 0..steps {
        truth *= delta;
        pf.predict(&delta).unwrap();
        let z = range_ahead(&truth) + sigma * gauss(&mut noise);
        pf.update_log_likelihood(&move |p: &Isometry2| {
            -(z - range_ahead(p)).powi(2) / (2.0 * sigma * sigma)
        })
        .unwrap();
        out.push((truth, pf.map_estimate()));
    }
    (pf, out)
}

#[test]
fn se2_filter_localises_a_robot_in_a_known_room() {
    let (pf, run) = localise(30_000, 75, 5);
    let errors: Vec<(f64, f64)> = run
        .iter()
        .map(|(t, e)| {
            (
                angle_error(heading(e), heading(t)),
                (e.translation.vector - t.translation.vector).norm(),
            )
        })
        .collect();
    let mean_heading_error = |r: std::ops::Range<usize>| {
        errors[r.clone()].iter().map(|e| e.0).sum::<f64>() / r.len() as f64
    };
    let (early, late) = (mean_heading_error(0..5), mean_heading_error(50..75));
    // From no idea (a mean error of pi / 2 for a uniform heading) to a few degrees.
    assert!(early > 0.3, "early heading error {early}");
    assert!(late < 0.05, "late heading error {late}");
    assert!(
        errors[50..].iter().all(|e| e.0 < 0.15 && e.1 < 0.15),
        "{errors:?}"
    );
    // The run crosses the wrap at +-pi three times; near it, the circular mean is right
    // (a linear mean of headings on both sides of pi would point the opposite way).
    let near_wrap: Vec<usize> = (30..75)
        .filter(|&k| heading(&run[k].0).abs() > PI - 0.2)
        .collect();
    assert!(near_wrap.len() >= 2, "{near_wrap:?}");
    for &k in &near_wrap {
        assert!(errors[k].0 < 0.1, "step {k}: {errors:?}");
    }
    // Every particle's heading stays wrapped.
    assert!(pf.particles().iter().all(|p| {
        let (h, a) = (heading(p), p.rotation.angle());
        h > -PI && h <= PI && h == a
    }));
    assert!(pf.resamplings() > 10);
    // Most of the weight is near the truth, and so is the circular mean of all.
    let truth = run[74].0;
    let near: f64 = pf
        .particles()
        .iter()
        .zip(pf.weights())
        .filter(|(p, _)| {
            angle_error(heading(p), heading(&truth)) < 0.15
                && (p.translation.vector - truth.translation.vector).norm() < 0.2
        })
        .map(|(_, w)| w)
        .sum();
    assert!(near > 0.8, "{near}");
    assert!(angle_error(heading(&pf.moments().0), heading(&truth)) < 0.1);
    // The marginal is the poses' positions binned.
    let m = pf.marginal();
    assert_eq!(
        m.map_cell(),
        pf.frame()
            .cell_from_world(&pf.map_estimate().position())
            .unwrap()
    );
}

/// Silverman's bandwidth, `N^(-1/(d+4))` for a tangent of dimension `d`, and the jitter it
/// scales: with equal weights systematic resampling keeps every particle once, in place, so
/// the jitter is the difference and its spread is `h` times the particles' per axis.
#[test]
fn the_bandwidth_follows_the_tangent_dimension() {
    let n = 20_000;
    let mut g = ChaCha8Rng::seed_from_u64(2);
    fn config<const D: usize>() -> ParticleConfig<D> {
        ParticleConfig {
            regularise: true,
            ..ParticleConfig::default()
        }
    }
    let frame2 = GridFrame::unit(Grid2::new(4, 4).unwrap());
    let frame3 = GridFrame::unit(Grid3::new(4, 4, 4).unwrap());
    let points2: Vec<Point2> = (0..n)
        .map(|_| Point2::new(gauss(&mut g), 2.0 * gauss(&mut g)))
        .collect();
    let points3: Vec<Point3> = (0..n)
        .map(|_| Point3::new(gauss(&mut g), 2.0 * gauss(&mut g), 0.5 * gauss(&mut g)))
        .collect();
    let poses: Vec<Isometry2> = (0..n)
        .map(|_| {
            Isometry2::new(
                Vector2::new(gauss(&mut g), 2.0 * gauss(&mut g)),
                0.3 * gauss(&mut g),
            )
        })
        .collect();
    let rng = || ChaCha8Rng::seed_from_u64(3);
    let mut p2 = ParticleFilter::from_particles(frame2, points2.clone(), config(), rng()).unwrap();
    let mut p3 = ParticleFilter::from_particles(frame3, points3.clone(), config(), rng()).unwrap();
    let mut se2 = ParticleFilter::from_particles(frame2, poses.clone(), config(), rng()).unwrap();
    let nf = n as f64;
    assert_eq!(p2.bandwidth(), nf.powf(-1.0 / 6.0));
    assert_eq!(p3.bandwidth(), nf.powf(-1.0 / 7.0));
    assert_eq!(se2.bandwidth(), nf.powf(-1.0 / 7.0));
    assert_eq!(silverman_bandwidth(n, 4), nf.powf(-1.0 / 8.0));
    let fixed = ParticleConfig {
        bandwidth: Some(0.25),
        ..config()
    };
    let p = ParticleFilter::from_particles(frame3, points3.clone(), fixed, rng()).unwrap();
    assert_eq!(p.bandwidth(), 0.25);

    // The jitter's spread per axis against `h` times the particles' spread on that axis.
    let check = |want: f64, jitter: Vec<f64>| {
        let got = (jitter.iter().map(|x| x * x).sum::<f64>() / jitter.len() as f64).sqrt();
        assert!((got / want - 1.0).abs() < 0.03, "{got} vs {want}");
    };
    let (s2, s3, sp) = (p2.moments().1, p3.moments().1, se2.moments().1);
    p2.resample();
    p3.resample();
    se2.resample();
    for (k, s) in s2.iter().enumerate() {
        let d = p2
            .particles()
            .iter()
            .zip(&points2)
            .map(|(a, b)| a[k] - b[k]);
        check(p2.bandwidth() * s, d.collect());
    }
    for (k, s) in s3.iter().enumerate() {
        let d = p3
            .particles()
            .iter()
            .zip(&points3)
            .map(|(a, b)| a[k] - b[k]);
        check(p3.bandwidth() * s, d.collect());
    }
    for (k, s) in sp.iter().enumerate() {
        let d = se2.particles().iter().zip(&poses).map(|(a, b)| {
            if k < 2 {
                a.translation.vector[k] - b.translation.vector[k]
            } else {
                wrap_angle(heading(a) - heading(b))
            }
        });
        check(se2.bandwidth() * s, d.collect());
    }
    // The heading spread is the circular one: close to 0.3 for a narrow Gaussian.
    assert!((sp[2] - 0.3).abs() < 0.01, "{sp:?}");
}

#[test]
fn se2_input_is_checked_and_bounds_weigh_by_position() {
    let frame = GridFrame::unit(Grid2::new(4, 3).unwrap());
    let prior = GridMarginal::uniform(frame.grid());
    let config = ParticleConfig {
        particles: 1000,
        bounds: Some((Point2::origin(), Point2::new(4.0, 3.0))),
        ..ParticleConfig::default()
    };
    let rng = || ChaCha8Rng::seed_from_u64(4);
    for bad in [f64::NAN..0.0, 1.0..0.0, 0.0..f64::INFINITY] {
        assert!(
            ParticleFilter::from_prior_with_headings(
                frame,
                prior.clone(),
                bad.clone(),
                config,
                rng()
            )
            .is_err(),
            "{bad:?}"
        );
    }
    let mut pf =
        ParticleFilter::from_prior_with_headings(frame, prior.clone(), 0.0..0.0, config, rng())
            .unwrap();
    assert!(pf.particles().iter().all(|p| heading(p) == 0.0));
    let before = pf.particles().to_vec();
    let bad = Isometry2::new(Vector2::new(f64::NAN, 0.0), 0.0);
    assert!(matches!(
        pf.predict(&bad),
        Err(Error::InvalidParameter { .. })
    ));
    assert_eq!(pf.particles(), &before[..]);
    // Facing +x, one metre forward: the particles with x in [3, 4) leave the room.
    pf.predict(&Isometry2::new(Vector2::new(1.0, 0.0), 0.0))
        .unwrap();
    for (p, (q, w)) in before.iter().zip(pf.particles().iter().zip(pf.weights())) {
        assert!((q.translation.x - p.translation.x - 1.0).abs() < 1e-12);
        assert_eq!(*w == 0.0, q.translation.x > 4.0, "{q:?}");
    }
    // Everyone out: refused, nothing changed.
    let moved = pf.particles().to_vec();
    assert!(matches!(
        pf.predict(&Isometry2::new(Vector2::new(9.0, 0.0), 0.0)),
        Err(Error::ZeroEvidence { .. })
    ));
    assert_eq!(pf.particles(), &moved[..]);
    // The still motion with no noise draws nothing and changes nothing.
    let mut a = pf.clone();
    a.predict(&Isometry2::identity()).unwrap();
    assert_eq!(a.particles(), pf.particles());
    a.resample();
    pf.resample();
    assert_eq!(a.particles(), pf.particles());
}

mod threads {
    use super::*;

    fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(f)
    }

    #[test]
    fn points_in_3d_are_bit_identical_on_one_and_two_threads() {
        let run = || {
            let grid = Grid3::new(8, 8, 8).unwrap();
            let config = ParticleConfig {
                particles: 20_000,
                motion_sigma: 0.3,
                regularise: true,
                chunk: 1024,
                bounds: Some((Point3::origin(), Point3::new(8.0, 8.0, 8.0))),
                ..ParticleConfig::default()
            };
            let rng = ChaCha8Rng::seed_from_u64(3);
            let prior = GridMarginal::uniform(grid);
            let mut pf =
                ParticleFilter::from_prior(GridFrame::unit(grid), prior.clone(), config, rng)
                    .unwrap();
            for k in 0..5 {
                pf.predict(&Vector3::new(0.5, -0.2, 0.1)).unwrap();
                let c = 3.0 + k as f64;
                pf.update_log_likelihood(&move |p: &Point3| {
                    -(p.x - c).powi(2) / 2.0 - (p.z - 4.0).powi(2)
                })
                .unwrap();
            }
            (
                pf.particles().to_vec(),
                pf.weights().to_vec(),
                pf.log_evidence().to_bits(),
                pf.resamplings(),
            )
        };
        let (one, two) = (on_threads(1, run), on_threads(2, run));
        assert!(one.3 > 0, "the run resampled");
        assert_eq!(one, two);
    }

    #[test]
    fn poses_are_bit_identical_on_one_and_two_threads() {
        let run = || {
            let (pf, estimates) = localise(10_000, 20, 9);
            (
                pf.particles().to_vec(),
                pf.weights().to_vec(),
                pf.log_evidence().to_bits(),
                estimates,
            )
        };
        let (one, two) = (on_threads(1, run), on_threads(2, run));
        assert_eq!(one, two);
    }
}
