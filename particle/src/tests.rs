use super::*;
use haptic_core::ContactSensor;
use haptic_core::replay::{ScenarioStep, Step};
use haptic_core::{Grid2, Point2};
use rand::SeedableRng;

/// Particles at the centres of a 3-cell corridor, equally weighted, no noise, bounded by
/// the corridor, never resampling.
fn corridor() -> ParticleFilter<Point2, ChaCha8Rng> {
    let frame = GridFrame::unit(Grid2::new(3, 1).unwrap());
    let particles = (0..300)
        .map(|i| Point2::new((i % 3) as f64 + 0.5, 0.5))
        .collect();
    let config = ParticleConfig {
        particles: 300,
        motion_sigma: 0.0,
        ess_fraction: 0.0,
        bounds: Some((Point2::new(0.0, 0.0), Point2::new(2.999, 0.999))),
        chunk: 64,
        ..ParticleConfig::default()
    };
    ParticleFilter::from_particles(frame, particles, config, ChaCha8Rng::seed_from_u64(1)).unwrap()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * b.abs().max(1e-300)
}

#[test]
fn tiny_likelihoods_keep_the_exact_weights_and_evidence() {
    for p in [1e-300, 1e-310] {
        let mut pf = corridor();
        pf.predict_with(|_, q| Point2::new(q.x + 1.0, q.y)).unwrap();
        // Two steps of two wall readings, each of likelihood p whatever the cell.
        for _ in 0..4 {
            pf.update_likelihood(|_| p).unwrap();
        }
        for (q, &w) in pf.particles().iter().zip(pf.weights()) {
            let exact = if q.x < 1.0 || q.x > 3.0 {
                0.0
            } else {
                1.0 / 200.0
            };
            assert!(close(w, exact), "{w} at {q:?}");
        }
        let ev = 4.0 * p.ln() + (2.0f64 / 3.0).ln();
        assert!(
            close(pf.log_evidence(), ev),
            "{} vs {ev}",
            pf.log_evidence()
        );
        assert!(close(pf.effective_sample_size(), 200.0));
        let agent = pf.marginal();
        assert!(close(agent.mass()[1], 0.5) && close(agent.mass()[2], 0.5));
    }
}

#[test]
fn a_subnormal_weight_sum_is_normalised_exactly() {
    let mut pf = corridor();
    // One particle left with a subnormal likelihood, the rest impossible.
    pf.update_likelihood(|q| if q.x < 1.0 { 1e-310 } else { 0.0 })
        .unwrap();
    pf.update_log_likelihood(&|q: &Point2| if q.x < 1.0 { 0.0 } else { f64::NEG_INFINITY })
        .unwrap();
    let total: f64 = pf.weights().iter().sum();
    assert!(close(total, 1.0));
    assert!(close(
        pf.log_evidence(),
        1e-310f64.ln() + (1.0f64 / 3.0).ln()
    ));
}

#[test]
fn a_true_contradiction_is_still_zero_evidence() {
    let mut pf = corridor();
    pf.update_likelihood(|q| if q.x < 1.0 { 0.0 } else { 1.0 })
        .unwrap();
    let (w, ev) = (pf.weights().to_vec(), pf.log_evidence());
    let r = pf.update_likelihood(|q| if q.x < 1.0 { 1.0 } else { 0.0 });
    assert!(matches!(
        r,
        Err(Error::ZeroEvidence {
            during: EvidenceSource::Measurement
        })
    ));
    assert!(pf.update_likelihood(|_| 0.0).is_err());
    assert_eq!(pf.weights(), &w[..]);
    assert_eq!(pf.log_evidence(), ev);
}

/// A scenario's step moves every particle by the whole-cell displacement in metres, then by
/// one offset of the noise kernel, and weighs the walls in log space.
#[test]
fn scenario_steps_move_by_cells_and_kernel_offsets() {
    use haptic_core::{GridMove, NoiseKernel, Reading};
    // Cells of 0.5 m: one cell right is 0.5 m.
    let frame = GridFrame::new(Grid2::new(4, 1).unwrap(), 0.5, Point2::new(0.0, 0.0)).unwrap();
    let particles = vec![Point2::new(0.25, 0.25); 100];
    let config = ParticleConfig {
        particles: 100,
        motion_sigma: 1.0, // not applied: the kernel is the step's noise
        chunk: 16,
        ..ParticleConfig::default()
    }
    .bounded_by(frame);
    let rng = ChaCha8Rng::seed_from_u64(3);
    let mut f = ParticleFilter::from_particles(frame, particles, config, rng).unwrap();
    let sensor = ContactSensor::perfect(0);
    let still = Step {
        motion: GridMove::shift(1, 0),
        reading: Reading::walls([None; 4]),
    };
    f.apply_step(&still, sensor).unwrap();
    assert!(f.particles().iter().all(|p| *p == Point2::new(0.75, 0.25)));
    // Half the mass one cell further right, half where the shift leaves it.
    let mut k = [[0.0; 3]; 3];
    k[1][1] = 0.5;
    k[1][2] = 0.5;
    let noisy = Step {
        motion: GridMove {
            delta: [1, 0],
            noise: Some(NoiseKernel::new(k).unwrap()),
            model: haptic_core::MotionModel::Measured,
        },
        reading: Reading::walls([None; 4]),
    };
    f.apply_step(&noisy, sensor).unwrap();
    let right = f.particles().iter().filter(|p| p.x == 1.75).count();
    assert!(f.particles().iter().all(|p| p.x == 1.25 || p.x == 1.75));
    assert!((30..=70).contains(&right), "{right} of 100 moved right");
    // Touching the right wall keeps the particles in the last cell; a contact is refused.
    let wall = Step {
        motion: GridMove::shift(0, 0),
        reading: Reading::walls([None, Some(true), None, None]),
    };
    f.apply_step(&wall, sensor).unwrap();
    assert_eq!(f.marginal().mass(), &[0.0, 0.0, 0.0, 1.0]);
    let contact = Step {
        motion: GridMove::shift(0, 0),
        reading: Reading::contacts(vec![None]),
    };
    let err = f.apply_step(&contact, sensor).unwrap_err();
    assert!(matches!(err, Error::ShapeMismatch { .. }), "{err}");
}

#[test]
fn batch_likelihoods_give_the_closures_weights_and_evidence_bit_for_bit() {
    // A regularised filter that resamples, so that the commit path is exercised too.
    let frame = GridFrame::unit(Grid2::new(8, 8).unwrap());
    let prior = haptic_core::GridMarginal::uniform(frame.grid());
    let config = ParticleConfig {
        particles: 500,
        regularise: true,
        ..ParticleConfig::default()
    };
    let fresh = || {
        ParticleFilter::from_prior(frame, prior.clone(), config, ChaCha8Rng::seed_from_u64(3))
            .unwrap()
    };
    let lik = |p: &Point2| (-(p.x - 5.0).powi(2)).exp();
    let tiny = |p: &Point2| 1e-310 * (1.0 + p.y.abs());
    let (mut by_closure, mut by_batch) = (fresh(), fresh());
    for _ in 0..3 {
        by_closure.update_likelihood(lik).unwrap();
        let values: Vec<f64> = by_batch.particles().iter().map(lik).collect();
        by_batch.update_likelihoods(&values).unwrap();
        by_closure.update_likelihood(tiny).unwrap();
        let values: Vec<f64> = by_batch.particles().iter().map(tiny).collect();
        by_batch.update_likelihoods(&values).unwrap();
        let log = |p: &Point2| -0.5 * p.y;
        by_closure.update_log_likelihood(&log).unwrap();
        let values: Vec<f64> = by_batch.particles().iter().map(log).collect();
        by_batch.update_log_likelihoods(&values).unwrap();
    }
    assert_eq!(by_closure.particles(), by_batch.particles());
    assert_eq!(by_closure.weights(), by_batch.weights());
    assert_eq!(
        by_closure.log_evidence().to_bits(),
        by_batch.log_evidence().to_bits()
    );
    assert!(by_closure.resamplings() > 0);
}

#[test]
fn bad_batches_are_errors_that_leave_the_filter_as_it_was() {
    let mut pf = corridor();
    let before = (pf.weights().to_vec(), pf.log_evidence());
    let n = pf.particles().len();
    assert!(matches!(
        pf.update_likelihoods(&vec![1.0; n - 1]),
        Err(Error::ShapeMismatch { expected, found, .. }) if expected == n && found == n - 1
    ));
    assert!(pf.update_log_likelihoods(&vec![0.0; n + 1]).is_err());
    let mut nan = vec![1.0; n];
    nan[7] = f64::NAN;
    assert!(matches!(
        pf.update_likelihoods(&nan),
        Err(Error::InvalidLikelihood { index: 7, .. })
    ));
    assert!(pf.update_log_likelihoods(&nan).is_err());
    assert!(matches!(
        pf.update_likelihoods(&vec![0.0; n]),
        Err(Error::ZeroEvidence { .. })
    ));
    assert!(
        pf.update_log_likelihoods(&vec![f64::NEG_INFINITY; n])
            .is_err()
    );
    assert_eq!((pf.weights().to_vec(), pf.log_evidence()), before);
}
