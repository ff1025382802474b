//! Resampling schemes and the particle filter.

use haptic::core::{GridFrame, Point2, Vector2, WallReadings};
use haptic::particle::{
    Multinomial, ParticleConfig, ParticleFilter, Resampler, Residual, Scheme, Stratified,
    Systematic,
};
use haptic::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const WEIGHTS: [f64; 6] = [0.31, 0.02, 0.17, 0.0, 0.4, 0.1];

fn copies(scheme: &impl Resampler, trials: usize, seed: u64) -> Vec<Vec<usize>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    (0..trials)
        .map(|_| {
            scheme.resample(&WEIGHTS, 10, &mut rng, &mut out);
            assert_eq!(out.len(), 10);
            assert!(out.windows(2).all(|w| w[0] <= w[1]), "indices come sorted");
            let mut c = vec![0; WEIGHTS.len()];
            out.iter().for_each(|&i| c[i] += 1);
            c
        })
        .collect()
}

/// Mean copies of particle i over many trials equals N w_i within 5 standard errors.
fn check_unbiased(scheme: &impl Resampler, name: &str) {
    let trials = 20_000;
    let counts = copies(scheme, trials, 99);
    for (i, &w) in WEIGHTS.iter().enumerate() {
        let xs: Vec<f64> = counts.iter().map(|c| c[i] as f64).collect();
        let mean = xs.iter().sum::<f64>() / trials as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (trials - 1) as f64;
        let se = (var / trials as f64).sqrt().max(1e-3);
        assert!(
            (mean - 10.0 * w).abs() < 5.0 * se,
            "{name}: particle {i}: mean {mean} vs {} (se {se})",
            10.0 * w
        );
    }
}

#[test]
fn every_scheme_is_unbiased() {
    check_unbiased(&Multinomial, "multinomial");
    check_unbiased(&Stratified, "stratified");
    check_unbiased(&Systematic, "systematic");
    check_unbiased(&Residual, "residual");
}

#[test]
fn schemes_have_their_structure() {
    // Systematic: floor or ceil of N w_i copies; residual: at least floor(N w_i).
    for c in copies(&Systematic, 2000, 5) {
        for (i, &w) in WEIGHTS.iter().enumerate() {
            let x = 10.0 * w;
            assert!(
                c[i] as f64 >= x.floor() - 1e-9 && c[i] as f64 <= x.ceil() + 1e-9,
                "{c:?}"
            );
        }
    }
    for c in copies(&Residual, 2000, 6) {
        for (i, &w) in WEIGHTS.iter().enumerate() {
            assert!(c[i] >= (10.0 * w).floor() as usize, "{c:?}");
        }
        assert_eq!(c[3], 0, "a zero weight is never drawn");
    }
    // Multinomial has the largest spread, systematic the smallest.
    let var = |s: &dyn Fn() -> Vec<Vec<usize>>| {
        let c = s();
        let m = c.iter().map(|c| c[0] as f64).sum::<f64>() / c.len() as f64;
        c.iter().map(|c| (c[0] as f64 - m).powi(2)).sum::<f64>() / c.len() as f64
    };
    let vm = var(&|| copies(&Multinomial, 4000, 1));
    let vs = var(&|| copies(&Systematic, 4000, 1));
    assert!(vm > 1.5 && vs < 0.3, "multinomial {vm}, systematic {vs}");
}

#[test]
fn schemes_are_value_stable() {
    // Fixed seed, fixed weights: the exact indices (ChaCha8, seed 42).
    let expected: [(Scheme, [usize; 10]); 4] = [
        (Scheme::Multinomial, MULTINOMIAL),
        (Scheme::Stratified, STRATIFIED),
        (Scheme::Systematic, SYSTEMATIC),
        (Scheme::Residual, RESIDUAL),
    ];
    for (scheme, want) in expected {
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let mut out = Vec::new();
        scheme.resample(&WEIGHTS, 10, &mut rng, &mut out);
        assert_eq!(out, want, "{scheme:?}");
    }
}

// Recorded from this implementation (ChaCha8Rng, seed 42): a change to any of these is a
// change of the schemes' output streams and must be deliberate.
const MULTINOMIAL: [usize; 10] = [0, 2, 2, 4, 4, 4, 4, 4, 5, 5];
const STRATIFIED: [usize; 10] = [0, 0, 0, 2, 2, 4, 4, 4, 4, 5];
const SYSTEMATIC: [usize; 10] = [0, 0, 0, 2, 2, 4, 4, 4, 4, 5];
const RESIDUAL: [usize; 10] = [0, 0, 0, 1, 2, 4, 4, 4, 4, 5];

/// The filter's own resampling (straight into its particle buffer, on unnormalised weights)
/// picks exactly the ancestors of its scheme on the normalised weights, never a particle of
/// weight zero: zeros at the front, in runs inside and at the end.
#[test]
fn the_filter_resamples_by_its_scheme() {
    let frame = GridFrame::unit(Grid2::new(4, 4).expect("grid"));
    let schemes = [
        Scheme::Systematic,
        Scheme::Stratified,
        Scheme::Multinomial,
        Scheme::Residual,
    ];
    for (seed, n) in [(1u64, 1000usize), (2, 1001), (3, 7), (4, 2), (5, 4097)] {
        let mut g = ChaCha8Rng::seed_from_u64(seed + 100);
        let mut lik: Vec<f64> = (0..n)
            .map(|i| {
                let edge = i < n / 10 || i >= n - n / 10;
                if edge || g.random::<f64>() < 0.3 {
                    0.0
                } else {
                    // Over twelve orders of magnitude, in the scale of a likelihood.
                    1e-3 * g.random::<f64>().powi(12)
                }
            })
            .collect();
        lik[n / 2] = 2e-3;
        let total: f64 = lik.iter().sum();
        let w: Vec<f64> = lik.iter().map(|l| l / total).collect();
        for scheme in schemes {
            let particles = (0..n).map(|i| Point2::new(i as f64, 0.0)).collect();
            let config = ParticleConfig {
                ess_fraction: 1.0,
                scheme,
                ..ParticleConfig::default()
            };
            let rng = ChaCha8Rng::seed_from_u64(seed);
            let mut pf = ParticleFilter::from_particles(frame, particles, config, rng).expect("pf");
            pf.update_likelihood(|p| lik[p.x as usize]).expect("update");
            assert_eq!(pf.resamplings(), 1);
            let mut want = Vec::new();
            scheme.resample(&w, n, &mut ChaCha8Rng::seed_from_u64(seed), &mut want);
            let got: Vec<usize> = pf.particles().iter().map(|p| p.x as usize).collect();
            assert_eq!(got, want, "{scheme:?}, n = {n}");
            assert!(got.iter().all(|&i| lik[i] > 0.0), "{scheme:?}, n = {n}");
            if scheme == Scheme::Systematic {
                // Every particle gets floor or ceil of N w_i copies.
                let mut copies = vec![0usize; n];
                got.iter().for_each(|&i| copies[i] += 1);
                for (c, w) in copies.iter().zip(&w) {
                    let x = n as f64 * w;
                    assert!(*c as f64 >= x.floor() - 1e-9 && *c as f64 <= x.ceil() + 1e-9);
                }
            }
        }
    }
}

/// A move and the wall readings after it.
type StepSpec = ((i64, i64), [Option<bool>; 4]);

/// A scenario on a unit grid: moves and wall readings, replayed through both filters.
fn converge(grid: Grid2, prior: GridMarginal, steps: &[StepSpec], seed: u64) -> f64 {
    let sensor = ContactSensor::new(0, 0.85, 0.1).unwrap();
    let mut hist = HistogramFilter::new(prior.clone(), sensor).unwrap();
    let (w, h) = (grid.width() as f64, grid.height() as f64);
    let config = ParticleConfig {
        particles: 200_000,
        bounds: Some((Point2::new(0.0, 0.0), Point2::new(w - 1e-9, h - 1e-9))),
        ..ParticleConfig::default()
    };
    let frame = GridFrame::unit(grid);
    let mut pf = ParticleFilter::from_prior(
        frame,
        prior.clone(),
        config,
        ChaCha8Rng::seed_from_u64(seed),
    )
    .unwrap();
    for &((dx, dy), walls) in steps {
        hist.predict(&GridMove::shift(dx, dy)).unwrap();
        hist.update(&Reading::walls(walls)).unwrap();
        pf.predict(&Vector2::new(dx as f64, dy as f64)).unwrap();
        let readings = WallReadings::new(walls);
        let like = move |p: &Point2| {
            let c = Cell::new(p.x.floor() as usize, p.y.floor() as usize);
            sensor.wall_likelihood(grid, &readings, c)
        };
        pf.update_likelihood(like).unwrap();
    }
    let tv = pf.marginal().total_variation(&hist.marginal()).unwrap();
    // The evidence estimate converges too.
    assert!(
        (pf.log_evidence() - hist.log_evidence()).abs() < 0.05,
        "{} vs {}",
        pf.log_evidence(),
        hist.log_evidence()
    );
    tv
}

/// Binned on the grid, 2 * 10^5 particles come within 0.03 total variation of the exact
/// histogram filter on three scenarios (the Monte Carlo error is about 0.5 sum_c sqrt(p_c / N)).
#[test]
fn particles_converge_to_the_histogram() {
    let none = [None; 4];
    let g1 = Grid2::new(8, 6).unwrap();
    let s1 = [
        ((1, 0), [Some(false), None, None, None]),
        ((1, 1), none),
        ((0, 1), [None, None, None, Some(true)]),
        ((1, 0), none),
    ];
    let g2 = Grid2::new(15, 1).unwrap();
    let s2 = [((2, 0), [Some(false), Some(false), None, None]); 5];
    let g3 = Grid2::new(6, 6).unwrap();
    let w3: Vec<f64> = (0..36).map(|i| 1.0 + (i % 7) as f64).collect();
    let s3 = [
        ((-1, -1), [None, None, Some(true), None]),
        ((0, 2), [Some(true), None, None, None]),
        ((1, 0), none),
    ];
    let tvs = [
        converge(g1, GridMarginal::uniform(g1), &s1, 1),
        converge(g2, GridMarginal::uniform(g2), &s2, 2),
        converge(g3, GridMarginal::from_weights(g3, w3).unwrap(), &s3, 3),
    ];
    for tv in tvs {
        assert!(tv < 0.03, "total variation {tv}");
    }
}

#[test]
fn serial_and_parallel_runs_are_bit_identical() {
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let grid = Grid2::new(10, 10).unwrap();
            let config = ParticleConfig {
                particles: 20_000,
                motion_sigma: 0.3,
                regularise: true,
                chunk: 1024,
                ..ParticleConfig::default()
            };
            let mut pf = ParticleFilter::from_prior(
                GridFrame::unit(grid),
                GridMarginal::uniform(grid),
                config,
                ChaCha8Rng::seed_from_u64(3),
            )
            .unwrap();
            for k in 0..5 {
                pf.predict(&Vector2::new(0.5, -0.2)).unwrap();
                pf.update_log_likelihood(&move |p: &Point2| {
                    -((p.x - 3.0 - k as f64).powi(2)) / 2.0
                })
                .unwrap();
            }
            (
                pf.particles().to_vec(),
                pf.weights().to_vec(),
                pf.log_evidence(),
                pf.resamplings(),
            )
        })
    };
    let one = run(1);
    let two = run(2);
    assert!(one.3 > 0, "the run resampled");
    assert_eq!(one.0, two.0);
    assert_eq!(one.1, two.1);
    assert_eq!(one.2.to_bits(), two.2.to_bits());
}

#[test]
fn regularised_resampling_fights_depletion() {
    let grid = Grid2::new(10, 10).unwrap();
    let frame = GridFrame::unit(grid);
    let prior = GridMarginal::uniform(grid);
    let distinct = |regularise: bool| {
        let config = ParticleConfig {
            particles: 5000,
            regularise,
            ..ParticleConfig::default()
        };
        let mut pf =
            ParticleFilter::from_prior(frame, prior.clone(), config, ChaCha8Rng::seed_from_u64(9))
                .unwrap();
        pf.update_log_likelihood(&|p: &Point2| -((p.x - 5.0).powi(2) + (p.y - 5.0).powi(2)))
            .unwrap();
        assert_eq!(pf.resamplings(), 1);
        let mut xs: Vec<(u64, u64)> = pf
            .particles()
            .iter()
            .map(|p| (p.x.to_bits(), p.y.to_bits()))
            .collect();
        xs.sort_unstable();
        xs.dedup();
        (xs.len(), pf.moments())
    };
    let (plain, _) = distinct(false);
    let (jittered, (mean, _)) = distinct(true);
    assert!(
        plain < 3500,
        "plain SIR duplicates particles ({plain} distinct)"
    );
    assert_eq!(jittered, 5000);
    assert!((mean.x - 5.0).abs() < 0.05 && (mean.y - 5.0).abs() < 0.05);
}

#[test]
fn invalid_configurations_are_rejected() {
    let grid = Grid2::new(3, 3).unwrap();
    let frame = GridFrame::unit(grid);
    let prior = GridMarginal::uniform(grid);
    for bad in [
        ParticleConfig {
            particles: 0,
            ..ParticleConfig::default()
        },
        ParticleConfig {
            motion_sigma: -1.0,
            ..ParticleConfig::default()
        },
        ParticleConfig {
            ess_fraction: 1.5,
            ..ParticleConfig::default()
        },
        ParticleConfig {
            bandwidth: Some(f64::NAN),
            ..ParticleConfig::default()
        },
        ParticleConfig {
            chunk: 0,
            ..ParticleConfig::default()
        },
        ParticleConfig {
            bounds: Some((Point2::new(1.0, 0.0), Point2::new(0.0, 1.0))),
            ..ParticleConfig::default()
        },
    ] {
        assert!(
            ParticleFilter::from_prior(frame, prior.clone(), bad, ChaCha8Rng::seed_from_u64(0))
                .is_err(),
            "{bad:?}"
        );
    }
    assert!(
        ParticleFilter::from_particles(
            frame,
            Vec::<Point2>::new(),
            ParticleConfig::default(),
            ChaCha8Rng::seed_from_u64(0)
        )
        .is_err()
    );
    let config = ParticleConfig {
        particles: 100,
        bounds: Some((Point2::new(0.0, 0.0), Point2::new(3.0, 3.0))),
        ..ParticleConfig::default()
    };
    let mut pf =
        ParticleFilter::from_prior(frame, prior.clone(), config, ChaCha8Rng::seed_from_u64(0))
            .unwrap();
    let before = pf.particles().to_vec();
    assert!(matches!(
        pf.predict(&Vector2::new(10.0, 0.0)),
        Err(Error::ZeroEvidence { .. })
    ));
    assert_eq!(pf.particles(), &before[..]);
    assert!(pf.update_likelihood(|_: &Point2| -1.0).is_err());
    assert!(pf.predict(&Vector2::new(f64::NAN, 0.0)).is_err());
}

/// A motion that leaves a particle at an infinite or NaN position is refused, names the
/// particle, and changes nothing; so is a likelihood that is invalid at a particle of weight
/// zero (where the product with the weight would hide it).
#[test]
fn bad_motion_and_hidden_bad_likelihoods_are_named() {
    let frame = GridFrame::unit(Grid2::new(3, 3).unwrap());
    let particles: Vec<Point2> = (0..10_000).map(|i| Point2::new(i as f64, 0.5)).collect();
    let config = ParticleConfig {
        motion_sigma: 0.01,
        ess_fraction: 0.0,
        chunk: 1000,
        ..ParticleConfig::default()
    };
    let rng = ChaCha8Rng::seed_from_u64(4);
    let mut pf = ParticleFilter::from_particles(frame, particles, config, rng).unwrap();
    let (before, weights) = (pf.particles().to_vec(), pf.weights().to_vec());
    let err = pf
        .predict_with(|_, p| {
            if p.x == 7000.0 {
                Point2::new(f64::NAN, p.y)
            } else {
                p
            }
        })
        .unwrap_err();
    assert!(err.to_string().contains("particle 7000"), "{err}");
    assert_eq!(pf.particles(), &before[..]);
    // Overflow in the Gaussian motion itself.
    let mut far = ParticleFilter::from_particles(
        frame,
        vec![Point2::new(0.0, 0.0), Point2::new(f64::MAX, 0.0)],
        config,
        ChaCha8Rng::seed_from_u64(5),
    )
    .unwrap();
    let err = far.predict(&Vector2::new(f64::MAX, 0.0)).unwrap_err();
    assert!(err.to_string().contains("particle 1"), "{err}");
    assert_eq!(far.particles()[1].x, f64::MAX);
    // Particle 4321 gets weight zero, then a negative likelihood there alone.
    pf.update_likelihood(|p| if p.x == 4321.0 { 0.0 } else { 1.0 })
        .unwrap();
    assert_eq!(pf.weights()[4321], 0.0);
    assert_ne!(pf.weights(), &weights[..]);
    let weights = pf.weights().to_vec();
    match pf.update_likelihood(|p| if p.x == 4321.0 { -0.5 } else { 1.0 }) {
        Err(Error::InvalidLikelihood { index, value }) => {
            assert_eq!((index, value), (4321, -0.5));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(pf.weights(), &weights[..]);
}

/// Systematic copies are floor or ceil of `n w_i` for any weights, heavy ones included (many
/// copies of one particle), with as many slots as asked for, whatever the number of weights.
#[test]
fn systematic_copies_are_floor_or_ceil() {
    let mut g = ChaCha8Rng::seed_from_u64(77);
    let mut out = Vec::new();
    for trial in 0..300 {
        let m = 1 + trial % 37;
        let n = 1 + (trial * 7) % 101;
        let mut w: Vec<f64> = (0..m)
            .map(|_| {
                if g.random::<f64>() < 0.25 {
                    0.0
                } else {
                    g.random::<f64>()
                }
            })
            .collect();
        w[trial % m] += if trial % 3 == 0 { 40.0 } else { 0.5 };
        let total: f64 = w.iter().sum();
        w.iter_mut().for_each(|x| *x /= total);
        Systematic.resample(&w, n, &mut g, &mut out);
        assert_eq!(out.len(), n);
        assert!(out.windows(2).all(|p| p[0] <= p[1]));
        let mut c = vec![0usize; m];
        out.iter().for_each(|&i| c[i] += 1);
        for (i, (&c, &w)) in c.iter().zip(&w).enumerate() {
            let x = n as f64 * w;
            assert!(
                c as f64 >= x.floor() - 1e-9 && c as f64 <= x.ceil() + 1e-9,
                "trial {trial}: particle {i} has {c} copies for n w = {x}"
            );
            assert!(w > 0.0 || c == 0);
        }
    }
}

/// A particle of weight zero may have any log-likelihood, however far above the others: it
/// stays at weight zero and the update goes through (no `0 * inf`).
#[test]
fn zero_weight_particles_take_any_log_likelihood() {
    let frame = GridFrame::unit(Grid2::new(3, 3).unwrap());
    let particles: Vec<Point2> = (0..100).map(|i| Point2::new(i as f64, 0.0)).collect();
    let config = ParticleConfig {
        ess_fraction: 0.0,
        ..ParticleConfig::default()
    };
    let rng = ChaCha8Rng::seed_from_u64(8);
    let mut pf = ParticleFilter::from_particles(frame, particles, config, rng).unwrap();
    pf.update_likelihood(|p| if p.x < 10.0 { 0.0 } else { 1.0 })
        .unwrap();
    let before = pf.weights().to_vec();
    let far_above = |p: &Point2| if p.x < 10.0 { 1e4 } else { -3.0 };
    pf.update_log_likelihood(&far_above).unwrap();
    for (a, b) in pf.weights().iter().zip(&before) {
        assert!(
            (a - b).abs() < 1e-15 && (*b > 0.0 || *a == 0.0),
            "{a} vs {b}"
        );
    }
    assert!((pf.log_evidence() - (0.9f64.ln() - 3.0)).abs() < 1e-12);
}

/// The particle filter's world-unit mean and covariance are the weighted moments of its
/// particles' positions, whatever the frame's cells.
#[test]
fn mean_and_covariance_are_the_particles_weighted_moments() {
    let frame = GridFrame::new(Grid2::new(10, 10).unwrap(), 0.5, Point2::new(-1.0, 2.0)).unwrap();
    let particles = vec![
        Point2::new(0.0, 3.0),
        Point2::new(1.0, 3.5),
        Point2::new(2.0, 5.0),
    ];
    let config = ParticleConfig {
        ess_fraction: 0.0,
        ..ParticleConfig::default()
    };
    let rng = ChaCha8Rng::seed_from_u64(1);
    let mut pf = ParticleFilter::from_particles(frame, particles.clone(), config, rng).unwrap();
    // Weights 1 : 2 : 1.
    pf.update_likelihood(|p: &Point2| if p.x == 1.0 { 2.0 } else { 1.0 })
        .unwrap();
    let m = pf.mean_position().unwrap();
    let w = [0.25, 0.5, 0.25];
    let mx: f64 = particles.iter().zip(w).map(|(p, w)| w * p.x).sum();
    let my: f64 = particles.iter().zip(w).map(|(p, w)| w * p.y).sum();
    assert!((m.x - mx).abs() < 1e-12 && (m.y - my).abs() < 1e-12);
    let c = pf.position_covariance().unwrap();
    let cxy: f64 = particles
        .iter()
        .zip(w)
        .map(|(p, w)| w * (p.x - mx) * (p.y - my))
        .sum();
    assert!((c[(0, 1)] - cxy).abs() < 1e-12 && (c[(1, 0)] - cxy).abs() < 1e-12);
    assert!((c[(0, 0)] - 0.5).abs() < 1e-12);
}
