use super::actor_critic::ActionDensity;
use super::*;
use crate::gmm::tests::normal;
use crate::gmm::{EmConfig, Gmm, Samples};
use nalgebra::{DMatrix, DVector};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn uniform(n: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
    (0..n).map(|_| rng.random::<f64>()).collect()
}

#[test]
fn critic_kd_tree_matches_brute_force() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for &(n, d) in &[(1, 2), (7, 1), (500, 3), (300, 5)] {
        let pts = uniform(n * d, &mut rng);
        let tree = KdTree::new(&pts, d).unwrap();
        assert_eq!(tree.len(), n);
        let mut out = Vec::new();
        for _ in 0..40 {
            let q: Vec<f64> = (0..d).map(|_| 1.4 * rng.random::<f64>() - 0.2).collect();
            let mut brute: Vec<(usize, f64)> = pts
                .chunks_exact(d)
                .enumerate()
                .map(|(i, x)| (i, x.iter().zip(&q).map(|(a, b)| (a - b) * (a - b)).sum()))
                .collect();
            brute.sort_by(|a, b| a.1.total_cmp(&b.1));
            for p in [1, 5, 17, n + 3] {
                tree.nearest(&q, p, &mut out).unwrap();
                let want = &brute[..p.min(n)];
                assert_eq!(out.len(), want.len());
                for (a, b) in out.iter().zip(want) {
                    assert_eq!(a.0, b.0);
                    assert!((a.1 - b.1).abs() < 1e-15);
                }
            }
        }
    }
}

#[test]
fn critic_kd_tree_rejects_bad_input() {
    assert!(matches!(
        KdTree::new(&[], 2),
        Err(Error::InvalidData { .. })
    ));
    assert!(KdTree::new(&[1.0, 2.0, 3.0], 2).is_err());
    assert!(KdTree::new(&[1.0, f64::NAN], 2).is_err());
    let tree = KdTree::new(&[0.0, 0.0, 1.0, 1.0], 2).unwrap();
    let mut out = Vec::new();
    assert!(tree.nearest(&[0.0], 1, &mut out).is_err());
    assert!(tree.nearest(&[0.0, f64::INFINITY], 1, &mut out).is_err());
    tree.nearest(&[0.0, 0.0], 0, &mut out).unwrap();
    assert!(out.is_empty());
}

#[test]
fn critic_lwr_reproduces_a_linear_function() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let n = 200;
    let x: Vec<f64> = (0..2 * n)
        .map(|_| 4.0 * rng.random::<f64>() - 2.0)
        .collect();
    let f = |p: &[f64]| 2.0 + 3.0 * p[0] - p[1];
    let y: Vec<f64> = x.chunks_exact(2).map(f).collect();
    let lwr = Lwr::new(&x, 2, &y, &[0.3, 0.5], 12).unwrap();
    for _ in 0..30 {
        let q = [
            3.0 * rng.random::<f64>() - 1.5,
            3.0 * rng.random::<f64>() - 1.5,
        ];
        assert!((lwr.predict(&q).unwrap() - f(&q)).abs() < 1e-9);
    }
    // Far from every sample the weights do not underflow: the estimate stays finite.
    assert!(lwr.predict(&[40.0, -25.0]).unwrap().is_finite());
}

#[test]
fn critic_lwr_fits_a_sine() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let x: Vec<f64> = (0..300)
        .map(|_| 2.0 * std::f64::consts::PI * rng.random::<f64>())
        .collect();
    let y: Vec<f64> = x.iter().map(|v| v.sin()).collect();
    let lwr = Lwr::new(&x, 1, &y, &[0.1], 10).unwrap();
    let mut worst: f64 = 0.0;
    for i in 0..100 {
        let q = 0.5 + 5.0 * i as f64 / 99.0;
        worst = worst.max((lwr.predict(&[q]).unwrap() - q.sin()).abs());
    }
    // The bias of a local linear fit is about h^2 |f''| / 2 = 5e-3 at most.
    assert!(worst < 5e-3, "worst error {worst}");
}

#[test]
fn critic_lwr_degenerate_neighbourhoods_do_not_fail() {
    // One neighbour, and collinear points in 2D: the ridge keeps the fit defined.
    let x = [0.0, 0.0, 1.0, 1.0, 2.0, 2.0];
    let y = [1.0, 2.0, 3.0];
    let one = Lwr::new(&x, 2, &y, &[1.0, 1.0], 1).unwrap();
    let v = one.predict(&[1.1, 0.9]).unwrap();
    assert!((v - 2.0).abs() < 1e-9, "{v}");
    let line = Lwr::new(&x, 2, &y, &[1.0, 1.0], 3).unwrap();
    let v = line.predict(&[1.5, 1.5]).unwrap();
    assert!((v - 2.5).abs() < 1e-6, "{v}");
}

#[test]
fn critic_lwr_validates() {
    let x = [0.0, 1.0];
    let y = [0.0, 1.0];
    assert!(matches!(
        Lwr::new(&x, 1, &y, &[0.0], 2),
        Err(Error::InvalidParameter {
            name: "bandwidths",
            ..
        })
    ));
    assert!(Lwr::new(&x, 1, &y, &[f64::NAN], 2).is_err());
    assert!(Lwr::new(&x, 1, &y, &[1.0, 1.0], 2).is_err());
    assert!(matches!(
        Lwr::new(&x, 1, &y, &[1.0], 0),
        Err(Error::InvalidParameter {
            name: "neighbours",
            ..
        })
    ));
    assert!(Lwr::new(&x, 1, &[0.0], &[1.0], 2).is_err());
    let mut lwr = Lwr::new(&x, 1, &y, &[1.0], 2).unwrap();
    assert!(lwr.set_targets(&[f64::NAN, 0.0]).is_err());
    assert!(lwr.predict(&[0.0, 0.0]).is_err());
}

/// A chain of states `0..=n` with the goal at 0: every state moves one toward it with
/// reward -1; the goal is absorbing with reward 0.
fn chain(n: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<bool>) {
    let b: Vec<f64> = (0..=n).map(|s| s as f64).collect();
    let next: Vec<f64> = (0..=n).map(|s| s.saturating_sub(1) as f64).collect();
    let r: Vec<f64> = (0..=n).map(|s| if s == 0 { 0.0 } else { -1.0 }).collect();
    let t: Vec<bool> = (0..=n).map(|s| s == 0).collect();
    (b, r, next, t)
}

#[test]
fn critic_fitted_evaluation_on_a_chain() {
    let n = 20;
    let (b, r, next, t) = chain(n);
    let data = Transitions::new(1, &b, &r, &next, &t).unwrap();
    for gamma in [1.0, 0.9] {
        let fpe = FittedPolicyEvaluation::new(gamma, 1e-10, 200, &[0.15], 3).unwrap();
        let fit = fpe.evaluate(&data).unwrap();
        assert!(fit.converged, "gamma {gamma}: residual {}", fit.residual);
        assert!(fit.sweeps <= 200 && fit.residual < 1e-10);
        for s in 0..=n {
            let want = if gamma == 1.0 {
                -(s as f64)
            } else {
                -(1.0 - gamma.powi(s as i32)) / (1.0 - gamma)
            };
            let got = fit.value.predict(&[s as f64]).unwrap();
            // The narrow bandwidth makes the regression interpolate within 1e-6.
            assert!(
                (got - want).abs() < 1e-6,
                "gamma {gamma}, state {s}: {got} vs {want}"
            );
        }
        // The temporal-difference errors of the converged critic vanish.
        let td = td_errors(&fit.value, &data, gamma).unwrap();
        assert!(td.iter().all(|d| d.abs() < 1e-6));
    }
}

#[test]
fn critic_fitted_evaluation_in_two_dimensions() {
    // The chain embedded in 2D on a zigzag, every state visited by two transitions.
    let n = 12;
    let feature = |s: usize| [s as f64, if s.is_multiple_of(2) { 0.0 } else { 0.5 }];
    let (mut b, mut next, mut r, mut t) = (vec![], vec![], vec![], vec![]);
    for _ in 0..2 {
        for s in 0..=n {
            b.extend(feature(s));
            next.extend(feature(s.saturating_sub(1)));
            r.push(if s == 0 { 0.0 } else { -1.0 });
            t.push(s == 0);
        }
    }
    let data = Transitions::new(2, &b, &r, &next, &t).unwrap();
    let fpe = FittedPolicyEvaluation::new(0.95, 1e-10, 200, &[0.1, 0.1], 4).unwrap();
    let fit = fpe.evaluate(&data).unwrap();
    assert!(fit.converged);
    for s in 0..=n {
        let want = -(1.0 - 0.95f64.powi(s as i32)) / 0.05;
        let got = fit.value.predict(&feature(s)).unwrap();
        assert!((got - want).abs() < 1e-6, "state {s}: {got} vs {want}");
    }
}

#[test]
fn critic_fitted_evaluation_stays_bounded_where_the_fit_extrapolates() {
    // Two beliefs, a local line through both, and a successor at 3: unclipped, the sweep
    // is y0 <- -1 + g (3 y1 - 2 y0), y1 <- -1 + g y0, whose matrix has the eigenvalue
    // -3 g and diverges. Clipped to the targets' range it converges inside
    // [-1 / (1 - g), 0].
    let g = 0.99;
    let b = [0.0, 1.0];
    let next = [3.0, 0.0];
    let data = Transitions::new(1, &b, &[-1.0, -1.0], &next, &[false, false]).unwrap();
    let fit = FittedPolicyEvaluation::new(g, 1e-9, 100_000, &[1.0], 2)
        .unwrap()
        .evaluate(&data)
        .unwrap();
    assert!(
        fit.converged,
        "{} sweeps, residual {}",
        fit.sweeps, fit.residual
    );
    for x in [0.0, 1.0] {
        let v = fit.value.predict(&[x]).unwrap();
        assert!(
            v.is_finite() && (-1.0 / (1.0 - g) - 1e-6..=0.0).contains(&v),
            "{v}"
        );
    }
}

#[test]
fn critic_fitted_evaluation_validates() {
    for g in [0.0, 1.5, f64::NAN] {
        assert!(matches!(
            FittedPolicyEvaluation::new(g, 1e-6, 10, &[1.0], 3),
            Err(Error::InvalidParameter { name: "gamma", .. })
        ));
    }
    assert!(FittedPolicyEvaluation::new(1.0, 0.0, 10, &[1.0], 3).is_err());
    assert!(FittedPolicyEvaluation::new(1.0, 1e-6, 0, &[1.0], 3).is_err());
    assert!(FittedPolicyEvaluation::new(1.0, 1e-6, 10, &[], 3).is_err());
    assert!(FittedPolicyEvaluation::new(1.0, 1e-6, 10, &[-1.0], 3).is_err());
    assert!(FittedPolicyEvaluation::new(1.0, 1e-6, 10, &[1.0], 0).is_err());
    let (b, r, next, t) = chain(3);
    assert!(Transitions::new(1, &b, &r[..2], &next, &t).is_err());
    assert!(Transitions::new(1, &b, &r, &next[..2], &t).is_err());
    let data = Transitions::new(1, &b, &r, &next, &t).unwrap();
    let fpe = FittedPolicyEvaluation::new(1.0, 1e-6, 10, &[1.0, 1.0], 3).unwrap();
    assert!(fpe.evaluate(&data).is_err());
}

#[test]
fn critic_td_errors_and_rescaling() {
    // A value function V(s) = -s on a chain where state 2 jumps to the goal.
    let b = [1.0, 2.0, 3.0];
    let next = [0.0, 0.0, 2.0];
    let r = [-1.0, -1.0, -1.0];
    let t = [true, true, false];
    let data = Transitions::new(1, &b, &r, &next, &t).unwrap();
    let value = Lwr::new(
        &[0.0, 1.0, 2.0, 3.0],
        1,
        &[0.0, -1.0, -2.0, -3.0],
        &[0.5],
        2,
    )
    .unwrap();
    let td = td_errors(&value, &data, 1.0).unwrap();
    let want = [0.0, 1.0, 0.0];
    for (a, b) in td.iter().zip(want) {
        assert!((a - b).abs() < 1e-9, "{td:?}");
    }
    assert!(td_errors(&value, &data, 0.0).is_err());

    let u = rescale_unit(&[-3.0, 0.5, 2.0, -1.0]).unwrap();
    assert_eq!(u[0], 0.0);
    assert_eq!(u[2], 1.0);
    assert!((u[1] - 0.7).abs() < 1e-12 && (u[3] - 0.4).abs() < 1e-12);
    assert_eq!(rescale_unit(&[0.3, 0.3]).unwrap(), vec![1.0, 1.0]);
    assert!(rescale_unit(&[]).is_err());
    assert!(rescale_unit(&[1.0, f64::NAN]).is_err());
}

/// `n` points around each of `(-3, 0)` and `(3, 1)`, the first cluster first.
fn two_clusters(n: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let mut x = Vec::with_capacity(4 * n);
    for c in [(-3.0, 0.0), (3.0, 1.0)] {
        for _ in 0..n {
            x.push(c.0 + 0.7 * normal(rng));
            x.push(c.1 + 0.5 * normal(rng));
        }
    }
    x
}

fn initial(means: &[[f64; 2]]) -> Gmm {
    let k = means.len();
    Gmm::new(
        vec![1.0 / k as f64; k],
        means.iter().map(|m| DVector::from_row_slice(m)).collect(),
        vec![DMatrix::identity(2, 2); k],
    )
    .unwrap()
}

#[test]
fn critic_q_em_with_uniform_weights_is_em() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let x = two_clusters(100, &mut rng);
    let data = Samples::new(&x, 2).unwrap();
    let init = initial(&[[-1.0, 0.0], [1.0, 0.0]]);
    let config = EmConfig {
        tolerance: 1e-14,
        max_iterations: 5000,
        ..EmConfig::default()
    };
    let means = [-1.0, 0.0, 1.0, 0.0];
    let (em, _) = Gmm::fit_from_means(data, None, &means, &config).unwrap();
    for w in [1.0, 0.5] {
        // From a rough start, equal weights give EM: the same fixed point.
        let (q, report) = q_em(data, &vec![w; 200], &init, &config).unwrap();
        assert!(report.iterations >= 1);
        // From EM's own fit, equal weights stay there.
        let (same, _) = q_em(data, &vec![w; 200], &em, &config).unwrap();
        for k in 0..2 {
            assert!((q.weights()[k] - em.weights()[k]).abs() < 1e-7);
            assert!((&q.means()[k] - &em.means()[k]).norm() < 1e-7);
            assert!((&q.covariances()[k] - &em.covariances()[k]).norm() < 1e-7);
            assert!((same.weights()[k] - em.weights()[k]).abs() < 1e-9);
            assert!((&same.means()[k] - &em.means()[k]).norm() < 1e-9);
            assert!((&same.covariances()[k] - &em.covariances()[k]).norm() < 1e-9);
        }
    }
    // A dimension mismatch and bad weights are errors.
    let bad = Gmm::new(
        vec![1.0],
        vec![DVector::zeros(3)],
        vec![DMatrix::identity(3, 3)],
    )
    .unwrap();
    assert!(q_em(data, &vec![1.0; 200], &bad, &config).is_err());
    assert!(q_em(data, &vec![0.0; 200], &init, &config).is_err());
    assert!(q_em(data, &vec![-1.0; 200], &init, &config).is_err());
    assert!(q_em(data, &[1.0; 3], &init, &config).is_err());
}

#[test]
fn critic_q_em_moves_toward_the_high_weight_cluster() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let n = 100;
    let x = two_clusters(n, &mut rng);
    let data = Samples::new(&x, 2).unwrap();
    let config = EmConfig::default();
    // The second cluster led to gains: weight 1 against 0.1.
    let q: Vec<f64> = (0..2 * n).map(|i| if i < n { 0.1 } else { 1.0 }).collect();

    // One component: the mean moves toward the second cluster.
    let one = initial(&[[0.0, 0.0]]);
    let (em, _) = Gmm::fit_from_means(data, None, &[0.0, 0.0], &config).unwrap();
    let (qem, _) = q_em(data, &q, &one, &config).unwrap();
    assert!(em.means()[0][0].abs() < 0.3);
    assert!(qem.means()[0][0] > 2.0, "{}", qem.means()[0]);

    // Two components: the second cluster's component gains the mass.
    let two = initial(&[[-1.0, 0.0], [1.0, 0.0]]);
    let (em, _) = Gmm::fit_from_means(data, None, &[-1.0, 0.0, 1.0, 0.0], &config).unwrap();
    let (qem, _) = q_em(data, &q, &two, &config).unwrap();
    let high = |g: &Gmm| (0..2).max_by(|&a, &b| g.means()[a][0].total_cmp(&g.means()[b][0]));
    let (ke, kq) = (high(&em).unwrap(), high(&qem).unwrap());
    assert!((em.weights()[ke] - 0.5).abs() < 0.05);
    assert!((qem.weights()[kq] - 1.0 / 1.1).abs() < 0.05);
    assert!(qem.weights()[kq] > em.weights()[ke] + 0.3);
}

/// Bit-for-bit equality of two value fits, at the data and at queries between the points.
fn assert_same_fit(a: &ValueFit, b: &ValueFit, queries: &[Vec<f64>]) {
    assert_eq!(a.sweeps, b.sweeps);
    assert_eq!(a.residual.to_bits(), b.residual.to_bits());
    assert_eq!(a.converged, b.converged);
    assert_eq!(a.value.targets(), b.value.targets());
    for q in queries {
        let (x, y) = (a.value.predict(q).unwrap(), b.value.predict(q).unwrap());
        assert_eq!(x.to_bits(), y.to_bits(), "at {q:?}: {x} vs {y}");
    }
}

#[test]
fn critic_weighted_evaluation_with_unit_weights_is_evaluate() {
    // The chain, and a noisy 2D set of transitions.
    let (b, r, next, t) = chain(15);
    let data = Transitions::new(1, &b, &r, &next, &t).unwrap();
    let fpe = FittedPolicyEvaluation::new(0.9, 1e-10, 200, &[0.7], 4).unwrap();
    let plain = fpe.evaluate(&data).unwrap();
    let ones = fpe.evaluate_weighted(&data, &[1.0; 16]).unwrap();
    let queries: Vec<Vec<f64>> = (0..40).map(|i| vec![0.37 * i as f64 - 0.5]).collect();
    assert_same_fit(&plain, &ones, &queries);
    assert!(plain.value.weights().is_none());
    assert_eq!(ones.value.weights(), Some(&[1.0; 16][..]));

    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let m = 150;
    let b = uniform(2 * m, &mut rng);
    let next: Vec<f64> = b
        .iter()
        .map(|v| 0.8 * v + 0.05 * normal(&mut rng))
        .collect();
    let r: Vec<f64> = (0..m).map(|_| -1.0 + 0.1 * normal(&mut rng)).collect();
    let t: Vec<bool> = (0..m).map(|i| i % 17 == 0).collect();
    let data = Transitions::new(2, &b, &r, &next, &t).unwrap();
    let fpe = FittedPolicyEvaluation::new(0.8, 1e-9, 300, &[0.2, 0.3], 9).unwrap();
    let plain = fpe.evaluate(&data).unwrap();
    let ones = fpe.evaluate_weighted(&data, &vec![1.0; m]).unwrap();
    let queries: Vec<Vec<f64>> = (0..30).map(|_| uniform(2, &mut rng)).collect();
    assert_same_fit(&plain, &ones, &queries);
    let (x, y) = (
        td_errors(&plain.value, &data, 0.8).unwrap(),
        td_errors(&ones.value, &data, 0.8).unwrap(),
    );
    assert_eq!(x, y);
    // Other weights do change the fit.
    let w: Vec<f64> = (0..m).map(|i| if i % 2 == 0 { 1.0 } else { 3.0 }).collect();
    let other = fpe.evaluate_weighted(&data, &w).unwrap();
    assert_ne!(plain.value.targets(), other.value.targets());
}

#[test]
fn critic_lwr_sample_weights() {
    // A weight of 2 is a duplicated sample when the neighbourhood is every sample.
    let x = [0.0, 1.0, 2.0, 3.0, 4.5];
    let y = [0.0, 1.0, 0.0, 3.0, 2.0];
    let weighted = Lwr::with_weights(&x, 1, &y, &[0.8], 5, &[1.0, 2.0, 1.0, 1.0, 0.5]).unwrap();
    // Weight 0.5 on the last sample against 1 elsewhere: the others duplicated instead.
    let xd = [0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.5];
    let yd = [0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 3.0, 3.0, 2.0];
    let dup = Lwr::new(&xd, 1, &yd, &[0.8], 11).unwrap();
    for i in 0..30 {
        let q = [0.2 * i as f64 - 0.7];
        let (a, b) = (weighted.predict(&q).unwrap(), dup.predict(&q).unwrap());
        assert!((a - b).abs() < 1e-9, "at {q:?}: {a} vs {b}");
    }

    // Samples of weight zero do not count; a neighbourhood of zeros is unweighted.
    let x = [0.0, 1.0, 10.0, 11.0];
    let y = [0.0, 1.0, 5.0, 7.0];
    let w = [0.0, 0.0, 1.0, 1.0];
    let all = Lwr::with_weights(&x, 1, &y, &[100.0], 4, &w).unwrap();
    // The line through (10, 5) and (11, 7), extrapolated to 0.5.
    let v = all.predict(&[0.5]).unwrap();
    assert!((v + 14.0).abs() < 1e-6, "{v}");
    let two = Lwr::with_weights(&x, 1, &y, &[100.0], 2, &w).unwrap();
    let v = two.predict(&[0.5]).unwrap();
    assert!((v - 0.5).abs() < 1e-9, "{v}");
    let v = two.predict(&[10.5]).unwrap();
    assert!((v - 6.0).abs() < 1e-9, "{v}");

    // Bad weights.
    for bad in [
        &[1.0, 1.0, 1.0][..],
        &[1.0, 1.0, 1.0, -1.0],
        &[1.0, f64::NAN, 1.0, 1.0],
        &[1.0, f64::INFINITY, 1.0, 1.0],
        &[0.0; 4],
    ] {
        assert!(matches!(
            Lwr::with_weights(&x, 1, &y, &[1.0], 2, bad),
            Err(Error::InvalidData { .. })
        ));
    }
}

#[test]
fn critic_weighted_evaluation_follows_the_weighted_copy() {
    // Two copies of the chain at the same states: copy A costs 1 per step, copy B 2.
    let n = 12;
    let (b, r, next, t) = chain(n);
    let (b2, next2, t2) = (
        [&b[..], &b].concat(),
        [&next[..], &next].concat(),
        [&t[..], &t].concat(),
    );
    let r2: Vec<f64> = r
        .iter()
        .chain(r.iter().map(|v| 2.0 * v).collect::<Vec<_>>().iter())
        .copied()
        .collect();
    let data = Transitions::new(1, &b2, &r2, &next2, &t2).unwrap();
    let fpe = FittedPolicyEvaluation::new(1.0, 1e-10, 300, &[0.15], 6).unwrap();
    let m = 2 * (n + 1);
    let on =
        |a: f64, bw: f64| -> Vec<f64> { (0..m).map(|i| if i <= n { a } else { bw }).collect() };
    for (w, cost) in [
        (on(1.0, 0.0), 1.0),
        (on(0.0, 1.0), 2.0),
        (on(1.0, 1.0), 1.5),
        (on(1.0, 3.0), 1.75),
    ] {
        let fit = fpe.evaluate_weighted(&data, &w).unwrap();
        assert!(fit.converged);
        for s in 0..=n {
            let got = fit.value.predict(&[s as f64]).unwrap();
            let want = -cost * s as f64;
            assert!(
                (got - want).abs() < 1e-6,
                "cost {cost}, state {s}: {got} vs {want}"
            );
        }
    }
    // Bad weights.
    for bad in [
        vec![1.0; m - 1],
        on(0.0, 0.0),
        on(1.0, -0.5),
        on(1.0, f64::NAN),
    ] {
        assert!(matches!(
            fpe.evaluate_weighted(&data, &bad),
            Err(Error::InvalidData { .. })
        ));
    }
}

/// Demonstrations on a 1D line toward the goal at 0: from every state `s = 1..=20` a fast
/// velocity `u ~ -20` and a slow one `u ~ -10` (slightly jittered), applied for 0.1 s:
/// `b' = max(s + u / 10, 0)`, reward -1 per step, terminal at 0; the samples `(u, b)`, fast
/// actions at even indices, the behaviour fitted to them by EM and a single-round
/// iteration. (The two velocities are farther apart than the states spread, so that
/// Q-EM's nearest-mean start separates them by the action in every round.)
struct FastAndSlow {
    b: Vec<f64>,
    r: Vec<f64>,
    next: Vec<f64>,
    t: Vec<bool>,
    x: Vec<f64>,
    initial: Gmm,
    ac: ActorCritic,
}

impl FastAndSlow {
    fn new() -> Self {
        let (mut b, mut r, mut next, mut t, mut x) = (vec![], vec![], vec![], vec![], vec![]);
        for s in 1..=20 {
            for (k, base) in [-2.0, -1.0].into_iter().enumerate() {
                let u = 10.0 * (base + 0.1 * ((3 * s + 7 * k) as f64).sin());
                let s = s as f64;
                let after = (s + u / 10.0).max(0.0);
                b.push(s);
                next.push(after);
                r.push(-1.0);
                t.push(after == 0.0);
                x.extend([u, s]);
            }
        }
        let fpe = FittedPolicyEvaluation::new(1.0, 1e-9, 500, &[0.5], 8).unwrap();
        let config = EmConfig::default();
        let samples = Samples::new(&x, 2).unwrap();
        let (initial, _) =
            Gmm::fit_from_means(samples, None, &[-20.0, 10.0, -10.0, 10.0], &config).unwrap();
        let ac = ActorCritic::new(fpe, config, 1, &[0], &[1], 20.0).unwrap();
        FastAndSlow {
            b,
            r,
            next,
            t,
            x,
            initial,
            ac,
        }
    }

    fn data(&self) -> Transitions<'_> {
        Transitions::new(1, &self.b, &self.r, &self.next, &self.t).unwrap()
    }

    fn samples(&self) -> Samples<'_> {
        Samples::new(&self.x, 2).unwrap()
    }
}

#[test]
fn critic_actor_critic_single_round_is_the_manual_pipeline() {
    let toy = FastAndSlow::new();
    let (ac, initial) = (&toy.ac, &toy.initial);
    let (data, samples) = (toy.data(), toy.samples());
    let fit = ac.improve(&data, samples, initial).unwrap();

    let value = ac.evaluation().evaluate(&data).unwrap();
    let td = td_errors(&value.value, &data, 1.0).unwrap();
    let q = rescale_unit(&td).unwrap();
    let (policy, report) = q_em(samples, &q, initial, ac.em_config()).unwrap();

    assert_eq!(fit.policy.weights(), policy.weights());
    assert_eq!(fit.policy.means(), policy.means());
    assert_eq!(fit.policy.covariances(), policy.covariances());
    assert_eq!(fit.value.targets(), value.value.targets());
    assert!(fit.value.weights().is_none());
    let [round] = &fit.rounds[..] else {
        panic!("{} rounds", fit.rounds.len())
    };
    assert_eq!(
        (round.sweeps, round.residual, round.converged),
        (value.sweeps, value.residual, value.converged)
    );
    let lo = td.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = td.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert_eq!((round.td_min, round.td_max), (lo, hi));
    assert_eq!(Some(&round.log_likelihood), report.log_likelihood.last());
    assert_eq!(round.em_iterations, report.iterations);
    let m = data.len() as f64;
    assert!(round.effective_sample_size > 1.0 && round.effective_sample_size < m);
}

#[test]
fn critic_actor_critic_iterates_toward_the_fast_actions() {
    let toy = FastAndSlow::new();
    let (one, initial) = (&toy.ac, &toy.initial);
    let (b, r, next, t) = (&toy.b, &toy.r, &toy.next, &toy.t);
    let (data, samples) = (toy.data(), toy.samples());
    let rounds = |k: usize, max_ratio: f64| {
        let ac = ActorCritic::new(
            one.evaluation().clone(),
            *one.em_config(),
            k,
            &[0],
            &[1],
            max_ratio,
        )
        .unwrap();
        ac.improve(&data, samples, initial).unwrap()
    };
    let f1 = one.improve(&data, samples, initial).unwrap();
    let f2 = rounds(2, one.max_ratio());
    assert_eq!(f2.rounds.len(), 2);
    assert_eq!(f1.rounds[0], f2.rounds[0]);
    assert!(f2.rounds.iter().all(|r| r.converged));
    // The weight of the component of the fast actions (the lower mean action).
    let fast = |g: &Gmm| {
        let k = (0..g.len())
            .min_by(|&a, &c| g.means()[a][0].total_cmp(&g.means()[c][0]))
            .unwrap();
        assert!((g.means()[k][0] + 20.0).abs() < 2.0, "{}", g.means()[k]);
        g.weights()[k]
    };
    // Measured: 0.5, 0.833, 0.928.
    let (w0, w1, w2) = (fast(initial), fast(&f1.policy), fast(&f2.policy));
    assert!((w0 - 0.5).abs() < 1e-6, "{w0}");
    assert!(w1 > 0.7, "{w1}");
    assert!(w2 > w1 + 0.05, "{w0} {w1} {w2}");

    // The second round's critic evaluates the improved policy: it is closer to the value
    // of the fast actions alone than the behaviour's value is (measured: a mean gap of
    // 1.71 after one round, 0.45 after two).
    let fast_only: Vec<usize> = (0..b.len()).step_by(2).collect();
    let pick = |v: &[f64]| -> Vec<f64> { fast_only.iter().map(|&i| v[i]).collect() };
    let tf: Vec<bool> = fast_only.iter().map(|&i| t[i]).collect();
    let (bf, rf, nf) = (pick(b), pick(r), pick(next));
    let fast_data = Transitions::new(1, &bf, &rf, &nf, &tf).unwrap();
    let v_fast = one.evaluation().evaluate(&fast_data).unwrap().value;
    let gap = |v: &Lwr| -> f64 {
        (1..=20)
            .map(|s| {
                let s = [s as f64];
                (v.predict(&s).unwrap() - v_fast.predict(&s).unwrap()).abs()
            })
            .sum::<f64>()
            / 20.0
    };
    let (g1, g2) = (gap(&f1.value), gap(&f2.value));
    assert!(
        g2 < 0.5 * g1,
        "gap to the fast value: one round {g1}, two {g2}"
    );
    // The second round's evaluation weighs the fast transitions more, at mean one.
    let w = f2.value.weights().unwrap();
    let mean = |i0: usize| (i0..w.len()).step_by(2).map(|i| w[i]).sum::<f64>() / 20.0;
    assert!(mean(0) > 1.5 && mean(1) < 0.5, "{} {}", mean(0), mean(1));
    assert!((w.iter().sum::<f64>() / w.len() as f64 - 1.0).abs() < 1e-12);

    // A tight clip binds at both ends: the ratios span exactly max_ratio^2.
    let tight = rounds(2, 1.5);
    let w = tight.value.weights().unwrap();
    let lo = w.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!((hi / lo - 2.25).abs() < 1e-12, "{lo} {hi}");
    assert!((w.iter().sum::<f64>() / w.len() as f64 - 1.0).abs() < 1e-12);
    assert!(tight.rounds[0].effective_sample_size > f2.rounds[0].effective_sample_size);
}

#[test]
fn critic_action_density_is_the_conditional_density() {
    // ln pi(u | b) = ln p(u, b) - ln p(b), the marginal over the belief dimensions.
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let x: Vec<f64> = (0..3 * 300)
        .map(|_| normal(&mut rng))
        .collect::<Vec<_>>()
        .chunks_exact(3)
        .flat_map(|z| {
            [
                z[0],
                0.5 * z[0] + z[1],
                z[2] - 0.3 * z[1] + 2.0 * (z[0] > 0.0) as u8 as f64,
            ]
        })
        .collect();
    let data = Samples::new(&x, 3).unwrap();
    let (gmm, _) = Gmm::fit_from_means(
        data,
        None,
        &[-1.0, 0.0, 0.0, 1.0, 0.0, 2.0],
        &EmConfig::default(),
    )
    .unwrap();
    // Action dimension 2 given the belief dimensions 0 and 1, and action 0 given (2, 1).
    for (action, belief) in [(vec![2], vec![0, 1]), (vec![0], vec![2, 1])] {
        let mut density = ActionDensity::new(&gmm, &belief, &action).unwrap();
        let marginal = Gmm::new(
            gmm.weights().to_vec(),
            gmm.means()
                .iter()
                .map(|m| DVector::from_iterator(2, belief.iter().map(|&j| m[j])))
                .collect(),
            gmm.covariances()
                .iter()
                .map(|c| DMatrix::from_fn(2, 2, |a, b| c[(belief[a], belief[b])]))
                .collect(),
        )
        .unwrap();
        for row in x.chunks_exact(3).take(50) {
            let u: Vec<f64> = action.iter().map(|&j| row[j]).collect();
            let b: Vec<f64> = belief.iter().map(|&j| row[j]).collect();
            let got = density.log_density(&u, &b).unwrap();
            let want = gmm.log_pdf(row).unwrap() - marginal.log_pdf(&b).unwrap();
            assert!((got - want).abs() < 1e-9, "{got} vs {want}");
            let conditional = gmm.condition(&belief, &b).unwrap().log_pdf(&u).unwrap();
            assert!((got - conditional).abs() < 1e-9, "{got} vs {conditional}");
        }
    }
}

#[test]
fn critic_actor_critic_validates() {
    let toy = FastAndSlow::new();
    let (ac, initial, x) = (&toy.ac, &toy.initial, &toy.x);
    let fpe = ac.evaluation().clone();
    let em = *ac.em_config();
    let new = |rounds, a: &[usize], bd: &[usize], max| {
        ActorCritic::new(fpe.clone(), em, rounds, a, bd, max)
    };
    assert!(new(3, &[0], &[1], 5.0).is_ok());
    assert!(new(1, &[1], &[0], 1.5).is_ok());
    let bad_param = |res: Result<ActorCritic>, which: &str| match res {
        Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, which),
        other => panic!("{which}: {other:?}"),
    };
    bad_param(new(0, &[0], &[1], 5.0), "rounds");
    for max in [1.0, 0.5, f64::INFINITY, f64::NAN] {
        bad_param(new(1, &[0], &[1], max), "max_ratio");
    }
    bad_param(new(1, &[], &[1], 5.0), "dimensions");
    bad_param(new(1, &[0], &[], 5.0), "dimensions");
    bad_param(new(1, &[0], &[0], 5.0), "dimensions");
    bad_param(new(1, &[0], &[2], 5.0), "dimensions");
    // Two belief dimensions for an evaluator of one bandwidth.
    bad_param(new(1, &[0], &[1, 2], 5.0), "dimensions");
    let bad_em = EmConfig {
        max_iterations: 0,
        ..em
    };
    assert!(ActorCritic::new(fpe.clone(), bad_em, 1, &[0], &[1], 5.0).is_err());

    let (data, samples) = (toy.data(), toy.samples());
    let bad_data = |res: Result<ActorCriticFit>| {
        assert!(matches!(res, Err(Error::InvalidData { .. })), "{res:?}")
    };
    // Fewer samples than transitions.
    bad_data(ac.improve(&data, Samples::new(&x[..x.len() - 2], 2).unwrap(), initial));
    // A belief part that is not the transition's belief.
    let mut shifted = x.clone();
    shifted[7] += 0.5;
    bad_data(ac.improve(&data, Samples::new(&shifted, 2).unwrap(), initial));
    // Samples or a mixture of the wrong dimension.
    let wide: Vec<f64> = x.chunks_exact(2).flat_map(|z| [z[0], z[1], 0.0]).collect();
    bad_data(ac.improve(&data, Samples::new(&wide, 3).unwrap(), initial));
    let flat = Gmm::new(
        vec![1.0],
        vec![DVector::zeros(3)],
        vec![DMatrix::identity(3, 3)],
    )
    .unwrap();
    bad_data(ac.improve(&data, samples, &flat));
    // The action and belief swapped: the belief parts do not match.
    let swapped = new(1, &[1], &[0], 5.0).unwrap();
    bad_data(swapped.improve(&data, samples, initial));
}
