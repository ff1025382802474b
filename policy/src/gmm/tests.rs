use super::*;
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand::{Rng, RngExt};
use rand_chacha::ChaCha8Rng;

/// A standard normal: the first of a Box-Muller pair.
pub(crate) fn normal(rng: &mut dyn Rng) -> f64 {
    crate::random::normal_pair(rng).0
}

/// `n` draws from a mixture, row-major.
pub(crate) fn sample(g: &Gmm, n: usize, rng: &mut dyn Rng) -> Vec<f64> {
    let d = g.dim();
    let chols: Vec<DMatrix<f64>> = g
        .covariances()
        .iter()
        .map(|s| s.clone().cholesky().unwrap().l())
        .collect();
    let mut out = Vec::with_capacity(n * d);
    for _ in 0..n {
        let u: f64 = rng.random();
        let mut acc = 0.0;
        let mut k = g.len() - 1;
        for (c, w) in g.weights().iter().enumerate() {
            acc += w;
            if u < acc {
                k = c;
                break;
            }
        }
        let z = DVector::from_fn(d, |_, _| normal(rng));
        let x = &g.means()[k] + &chols[k] * z;
        out.extend(x.iter());
    }
    out
}

use std::f64::consts::PI;

fn two_blobs() -> Gmm {
    Gmm::new(
        vec![0.3, 0.7],
        vec![
            DVector::from_vec(vec![0.0, 0.0]),
            DVector::from_vec(vec![4.0, 1.0]),
        ],
        vec![
            DMatrix::from_row_slice(2, 2, &[1.0, 0.3, 0.3, 0.5]),
            DMatrix::from_row_slice(2, 2, &[0.4, -0.1, -0.1, 0.8]),
        ],
    )
    .unwrap()
}

fn config(k: usize) -> EmConfig {
    EmConfig::new(k, 300, 1e-10, 1e-9).unwrap()
}

#[test]
fn log_pdf_matches_the_closed_form() {
    let g = two_blobs();
    let x = [1.0, -0.5];
    let mut total = 0.0;
    for k in 0..2 {
        let s = &g.covariances()[k];
        let diff = DVector::from_column_slice(&x) - &g.means()[k];
        let q = (diff.transpose() * s.clone().try_inverse().unwrap() * &diff)[(0, 0)];
        let p = (-0.5 * q).exp() / (2.0 * PI * s.determinant().sqrt());
        assert!((g.component_log_pdf(k, &x).unwrap() - p.ln()).abs() < 1e-12);
        total += g.weights()[k] * p;
    }
    assert!((g.log_pdf(&x).unwrap() - total.ln()).abs() < 1e-12);
    let mut r = [0.0; 2];
    g.responsibilities(&x, &mut r).unwrap();
    assert!((r[0] + r[1] - 1.0).abs() < 1e-12 && r[0] > 0.5);
}

#[test]
fn em_never_decreases_the_weighted_log_likelihood() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let data = sample(&two_blobs(), 600, &mut rng);
    let w: Vec<f64> = (0..600).map(|i| 0.5 + (i % 7) as f64).collect();
    let cfg = EmConfig::new(4, 100, 0.0, 0.0).unwrap();
    let (g, report) = Gmm::fit(Samples::new(&data, 2).unwrap(), Some(&w), &cfg, &mut rng).unwrap();
    assert!(report.log_likelihood.len() > 10);
    for pair in report.log_likelihood.windows(2) {
        assert!(pair[1] >= pair[0] - 1e-9 * pair[0].abs(), "{pair:?}");
    }
    let ll = g
        .log_likelihood(Samples::new(&data, 2).unwrap(), Some(&w))
        .unwrap();
    assert!((ll - report.log_likelihood.last().unwrap()).abs() < 1e-8 * ll.abs());
}

#[test]
fn integer_weights_equal_repeated_data() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let data = sample(&two_blobs(), 200, &mut rng);
    let w: Vec<f64> = (0..200).map(|i| (i % 3) as f64).collect();
    let mut repeated = Vec::new();
    for (i, &wi) in w.iter().enumerate() {
        for _ in 0..wi as usize {
            repeated.extend_from_slice(&data[2 * i..2 * i + 2]);
        }
    }
    let init = [0.0, 0.0, 4.0, 1.0, 2.0, 2.0];
    let cfg = config(3);
    let (a, ra) =
        Gmm::fit_from_means(Samples::new(&data, 2).unwrap(), Some(&w), &init, &cfg).unwrap();
    let (b, rb) =
        Gmm::fit_from_means(Samples::new(&repeated, 2).unwrap(), None, &init, &cfg).unwrap();
    assert_eq!(ra.iterations, rb.iterations);
    for k in 0..3 {
        assert!((a.weights()[k] - b.weights()[k]).abs() < 1e-9);
        assert!((&a.means()[k] - &b.means()[k]).norm() < 1e-9);
        assert!((&a.covariances()[k] - &b.covariances()[k]).norm() < 1e-9);
    }
    // And model selection scores the weighted data as the repeated data (one component, so
    // that the seeding cannot differ): the BIC counts the total weight as the samples.
    let cfg1 = config(1);
    let score = |d: &[f64], w: Option<&[f64]>| {
        let mut r = ChaCha8Rng::seed_from_u64(5);
        select_by_bic(Samples::new(d, 2).unwrap(), w, &[1], &cfg1, &mut r)
            .unwrap()
            .report
            .scores[0]
            .1
    };
    let (sa, sb) = (score(&data, Some(&w)), score(&repeated, None));
    assert!((sa - sb).abs() < 1e-6 * sb.abs(), "{sa} vs {sb}");
    // Normalised weights are not frequencies: an error, not a penalty-free score.
    let total: f64 = w.iter().sum();
    let normalised: Vec<f64> = w.iter().map(|v| v / total).collect();
    let mut r = ChaCha8Rng::seed_from_u64(5);
    let data = Samples::new(&data, 2).unwrap();
    assert!(select_by_bic(data, Some(&normalised), &[1], &cfg1, &mut r).is_err());
}

#[test]
fn one_component_is_the_weighted_mean_and_covariance_plus_floor() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let data = sample(&two_blobs(), 300, &mut rng);
    let w: Vec<f64> = (0..300).map(|i| ((i * 7919) % 13) as f64 * 0.1).collect();
    let floor = 0.01;
    let cfg = EmConfig::new(1, 10, 1e-12, floor).unwrap();
    let (g, _) = Gmm::fit(Samples::new(&data, 2).unwrap(), Some(&w), &cfg, &mut rng).unwrap();
    let total: f64 = w.iter().sum();
    let mut mean = [0.0; 2];
    for i in 0..300 {
        mean[0] += w[i] * data[2 * i] / total;
        mean[1] += w[i] * data[2 * i + 1] / total;
    }
    let mut cov = [[0.0; 2]; 2];
    for i in 0..300 {
        for a in 0..2 {
            for b in 0..2 {
                cov[a][b] +=
                    w[i] * (data[2 * i + a] - mean[a]) * (data[2 * i + b] - mean[b]) / total;
            }
        }
    }
    assert_eq!(g.len(), 1);
    assert!((g.means()[0][0] - mean[0]).abs() < 1e-12);
    assert!((g.means()[0][1] - mean[1]).abs() < 1e-12);
    for a in 0..2 {
        for b in 0..2 {
            let expect = cov[a][b] + if a == b { floor } else { 0.0 };
            assert!((g.covariances()[0][(a, b)] - expect).abs() < 1e-12);
        }
    }
}

#[test]
fn conditioning_two_components_matches_hand_derived_values() {
    // 2D mixture, condition on x1 = 1.
    let g = two_blobs();
    let c = g.condition(&[1], &[1.0]).unwrap();
    // Component 0: mu = 0 + 0.3/0.5 * (1 - 0) = 0.6, var = 1 - 0.09/0.5 = 0.82,
    //   evidence N(1; 0, 0.5). Component 1: mu = 4 + (-0.1/0.8) * (1 - 1) = 4,
    //   var = 0.4 - 0.01/0.8 = 0.3875, evidence N(1; 1, 0.8).
    let n = |x: f64, m: f64, v: f64| (-(x - m) * (x - m) / (2.0 * v)).exp() / (2.0 * PI * v).sqrt();
    let (e0, e1) = (0.3 * n(1.0, 0.0, 0.5), 0.7 * n(1.0, 1.0, 0.8));
    assert!((c.weights()[0] - e0 / (e0 + e1)).abs() < 1e-12);
    assert!((c.means()[0][0] - 0.6).abs() < 1e-12);
    assert!((c.means()[1][0] - 4.0).abs() < 1e-12);
    assert!((c.covariances()[0][(0, 0)] - 0.82).abs() < 1e-12);
    assert!((c.covariances()[1][(0, 0)] - 0.3875).abs() < 1e-12);
    let r = g.regress(&[1], &[1.0]).unwrap();
    let expect = (e0 * 0.6 + e1 * 4.0) / (e0 + e1);
    assert!((r[0] - expect).abs() < 1e-12);
    // Far from everything: still finite, the nearest component wins.
    let far = g.condition(&[1], &[1e4]).unwrap();
    assert!(far.weights().iter().all(|w| w.is_finite()));
    assert!((far.weights().iter().sum::<f64>() - 1.0).abs() < 1e-12);
    assert!(g.condition(&[1], &[f64::NAN]).is_err());
    assert!(g.condition(&[2], &[0.0]).is_err());
    assert!(g.condition(&[1], &[0.0, 1.0]).is_err());
}

#[test]
fn gmr_recovers_a_linear_gaussian_regression_line() {
    // y = 2 x - 1 + noise(0.1), x ~ N(0.5, 1).
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut data = Vec::new();
    for _ in 0..4000 {
        let x = 0.5 + normal(&mut rng);
        data.push(x);
        data.push(2.0 * x - 1.0 + 0.1 * normal(&mut rng));
    }
    let (g, _) = Gmm::fit(Samples::new(&data, 2).unwrap(), None, &config(1), &mut rng).unwrap();
    let mut c = Conditioner::new(&g, &[0]).unwrap();
    for x in [-1.0, 0.0, 2.0] {
        let y = c.condition(&[x]).unwrap().expectation()[0];
        assert!((y - (2.0 * x - 1.0)).abs() < 0.03, "{x}: {y}");
    }
    let var = c.condition(&[0.0]).unwrap().covariance(0)[(0, 0)];
    assert!((var - 0.01).abs() < 0.002, "{var}");
}

#[test]
fn bic_picks_the_true_number_of_well_separated_clusters() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let data = three_clusters(&mut rng, 900);
    let BicSelection { gmm: g, report } = select_by_bic(
        Samples::new(&data, 2).unwrap(),
        None,
        &[1, 2, 3, 4, 5],
        &config(1),
        &mut rng,
    )
    .unwrap();
    assert_eq!(g.len(), 3, "{report:?}");
    assert_eq!(report.chosen, 3);
    assert_eq!(report.scores.len(), 5);
    assert!(report.skipped.is_empty());
    assert_eq!(report.at_edge, None);
}

#[test]
fn a_saved_mixture_loads_bit_for_bit_even_when_its_weights_sum_to_1_only_within_rounding() {
    // Normalised weights whose sum is 1 only to within an ulp: dividing by that sum again on
    // load would move them, and the loaded mixture would differ from the saved one.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut found = 0;
    for _ in 0..200 {
        let raw: Vec<f64> = (0..7).map(|_| rng.random::<f64>() + 0.01).collect();
        let total: f64 = raw.iter().sum();
        let weights = raw.iter().map(|w| w / total).collect();
        let means = (0..7)
            .map(|k| DVector::from_vec(vec![k as f64, 0.5]))
            .collect();
        let covs = (0..7).map(|_| DMatrix::identity(2, 2) * 0.3).collect();
        let g = Gmm::new(weights, means, covs).unwrap();
        if g.weights().iter().sum::<f64>() == 1.0 {
            continue;
        }
        found += 1;
        let back = Gmm::from_json(&g.to_json().unwrap()).unwrap();
        assert_eq!(back, g);
        assert_eq!(back.to_json().unwrap(), g.to_json().unwrap());
    }
    assert!(found > 20, "only {found} mixtures with a sum off 1");
    // A file whose weights are off 1 by more than rounding is still renormalised.
    let g = Gmm::from_json(
        r#"{"weights":[0.5,0.5000001],"means":[[0],[1]],"covariances":[[[1]],[[1]]]}"#,
    )
    .unwrap();
    assert!((g.weights().iter().sum::<f64>() - 1.0).abs() < 1e-15);
}

#[test]
fn serde_round_trip_and_bad_files() {
    let g = two_blobs();
    let back = Gmm::from_json(&g.to_json().unwrap()).unwrap();
    assert_eq!(back, g);
    let path = std::env::temp_dir().join(format!("gmm-test-{}.json", std::process::id()));
    g.save(&path).unwrap();
    assert_eq!(Gmm::load(&path).unwrap(), g);
    std::fs::remove_file(&path).ok();
    let bad = [
        r#"{"weights":[0.5,0.6],"means":[[0],[1]],"covariances":[[[1]],[[1]]]}"#,
        r#"{"weights":[1.5,-0.5],"means":[[0],[1]],"covariances":[[[1]],[[1]]]}"#,
        r#"{"weights":[1.0],"means":[[0,0]],"covariances":[[[1,0.5],[0.4,1]]]}"#,
        r#"{"weights":[1.0],"means":[[0,0]],"covariances":[[[1,2],[2,1]]]}"#,
        r#"{"weights":[1.0],"means":[[0,0]],"covariances":[[[1,0]]]}"#,
        r#"{"weights":[],"means":[],"covariances":[]}"#,
        r#"{"weights":[1.0]}"#,
    ];
    for b in bad {
        assert!(Gmm::from_json(b).is_err(), "{b}");
    }
}

#[test]
fn bad_input_is_an_error() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let data = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
    assert!(Samples::new(&data, 4).is_err()); // ragged
    assert!(Samples::new(&[0.0, f64::NAN], 2).is_err());
    assert!(Samples::new(&data, 0).is_err());
    let s = Samples::new(&data, 2).unwrap();
    assert!(Gmm::fit(s, Some(&[0.0; 3]), &config(1), &mut rng).is_err());
    assert!(Gmm::fit(s, Some(&[1.0, f64::NAN, 1.0]), &config(1), &mut rng).is_err());
    assert!(Gmm::fit(s, Some(&[1.0, -1.0, 1.0]), &config(1), &mut rng).is_err());
    assert!(Gmm::fit(s, Some(&[1.0, 1.0]), &config(1), &mut rng).is_err());
    assert!(Gmm::fit(s, None, &config(4), &mut rng).is_err());
    assert!(Gmm::fit(s, Some(&[1.0, 0.0, 0.0]), &config(2), &mut rng).is_err());
    assert!(EmConfig::new(0, 10, 0.0, 0.0).is_err());
    assert!(EmConfig::new(1, 10, f64::NAN, 0.0).is_err());
    assert!(EmConfig::new(1, 10, 0.0, -1.0).is_err());
    let g = two_blobs();
    assert!(g.log_pdf(&[0.0]).is_err());
    assert!(g.log_pdf(&[0.0, f64::INFINITY]).is_err());
    assert!(
        g.log_likelihood(Samples::new(&data, 3).unwrap(), None)
            .is_err()
    );
    assert!(Gmm::fit_from_means(s, None, &[0.0, 0.0, 1.0], &config(1)).is_err());
    // Two identical points with a zero floor cannot be fitted.
    let same = [1.0, 1.0, 1.0, 1.0];
    let zero_floor = EmConfig::new(1, 10, 0.0, 0.0).unwrap();
    assert!(matches!(
        Gmm::fit(Samples::new(&same, 2).unwrap(), None, &zero_floor, &mut rng),
        Err(Error::Singular { .. })
    ));
}

#[test]
fn dimensions_beyond_the_unrolled_ones_fit_the_same_way() {
    // d = 9 runs the loops with the dimension known at run time only.
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let d = 9;
    let data: Vec<f64> = (0..400 * d)
        .map(|i| normal(&mut rng) * (1.0 + (i % d) as f64))
        .collect();
    let cfg = EmConfig::new(1, 5, 0.0, 0.0).unwrap();
    let (g, _) = Gmm::fit(Samples::new(&data, d).unwrap(), None, &cfg, &mut rng).unwrap();
    let n = 400.0;
    for a in 0..d {
        let ma: f64 = (0..400).map(|i| data[i * d + a]).sum::<f64>() / n;
        assert!((g.means()[0][a] - ma).abs() < 1e-12);
        for b in 0..d {
            let mb: f64 = (0..400).map(|i| data[i * d + b]).sum::<f64>() / n;
            let c: f64 = (0..400)
                .map(|i| (data[i * d + a] - ma) * (data[i * d + b] - mb))
                .sum::<f64>()
                / n;
            assert!((g.covariances()[0][(a, b)] - c).abs() < 1e-9 * (1.0 + c.abs()));
        }
    }
    let x = &data[..d];
    let s = &g.covariances()[0];
    let diff = DVector::from_column_slice(x) - &g.means()[0];
    let q = (diff.transpose() * s.clone().try_inverse().unwrap() * &diff)[(0, 0)];
    let expect = -0.5 * (q + d as f64 * (2.0 * PI).ln() + s.determinant().ln());
    assert!((g.log_pdf(x).unwrap() - expect).abs() < 1e-9);
}

/// A 3D mixture with correlated components and a zero-weight one far away (never drawn).
fn three_d() -> Gmm {
    Gmm::new(
        vec![0.2, 0.5, 0.0, 0.3],
        vec![
            DVector::from_vec(vec![0.0, 1.0, -1.0]),
            DVector::from_vec(vec![3.0, -1.0, 0.5]),
            DVector::from_vec(vec![1e3, 1e3, 1e3]),
            DVector::from_vec(vec![-2.0, 2.0, 2.0]),
        ],
        vec![
            DMatrix::from_row_slice(3, 3, &[1.0, 0.4, 0.1, 0.4, 0.8, -0.2, 0.1, -0.2, 0.5]),
            DMatrix::from_row_slice(3, 3, &[0.3, -0.1, 0.0, -0.1, 0.6, 0.2, 0.0, 0.2, 0.9]),
            DMatrix::identity(3, 3),
            DMatrix::from_row_slice(3, 3, &[2.0, 0.5, 0.5, 0.5, 1.0, 0.3, 0.5, 0.3, 0.7]),
        ],
    )
    .unwrap()
}

#[test]
fn samples_have_the_mixture_mean_and_covariance() {
    let g = three_d();
    let d = 3;
    // Closed form: m = sum_k w_k mu_k, C = sum_k w_k (S_k + (mu_k - m)(mu_k - m)^T).
    let mut m = DVector::zeros(d);
    for (w, mu) in g.weights().iter().zip(g.means()) {
        m += mu * *w;
    }
    let mut c = DMatrix::zeros(d, d);
    for k in 0..g.len() {
        let diff = &g.means()[k] - &m;
        c += (&g.covariances()[k] + &diff * diff.transpose()) * g.weights()[k];
    }
    let n = 40_000;
    let x = g.sample_n(n, &mut ChaCha8Rng::seed_from_u64(11)).unwrap();
    assert_eq!(x.len(), n * d);
    let nf = n as f64;
    let mean: Vec<f64> = (0..d)
        .map(|a| (0..n).map(|i| x[i * d + a]).sum::<f64>() / nf)
        .collect();
    for a in 0..d {
        let se = (c[(a, a)] / nf).sqrt();
        assert!(
            (mean[a] - m[a]).abs() < 4.0 * se,
            "mean {a}: {} vs {}",
            mean[a],
            m[a]
        );
    }
    for a in 0..d {
        for b in 0..d {
            let prod: Vec<f64> = (0..n)
                .map(|i| (x[i * d + a] - mean[a]) * (x[i * d + b] - mean[b]))
                .collect();
            let cab = prod.iter().sum::<f64>() / nf;
            // The standard error of the sample covariance, from the draws' fourth moments.
            let var = prod.iter().map(|p| (p - cab) * (p - cab)).sum::<f64>() / nf;
            let se = (var / nf).sqrt();
            assert!(
                (cab - c[(a, b)]).abs() < 4.0 * se,
                "cov ({a}, {b}): {cab} vs {} (se {se})",
                c[(a, b)]
            );
        }
    }
    // The zero-weight component at 1e3 was never drawn.
    assert!(x.iter().all(|v| v.abs() < 100.0));
}

#[test]
fn sample_n_reads_the_stream_of_repeated_samples() {
    use rand::distr::Distribution;
    for g in [three_d(), two_blobs()] {
        let many = g.sample_n(50, &mut ChaCha8Rng::seed_from_u64(12)).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let one_by_one: Vec<f64> = (0..50)
            .flat_map(|_| g.sample(&mut rng).as_slice().to_vec())
            .collect();
        assert_eq!(many, one_by_one);
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let by_trait: Vec<f64> = (0..50)
            .flat_map(|_| Distribution::sample(&g, &mut rng).as_slice().to_vec())
            .collect();
        assert_eq!(many, by_trait);
        // Through `dyn Rng` as well.
        let dynamic: &mut dyn Rng = &mut ChaCha8Rng::seed_from_u64(12);
        assert_eq!(g.sample(dynamic).as_slice(), &many[..g.dim()]);
    }
    let g = two_blobs();
    assert!(
        g.sample_n(0, &mut ChaCha8Rng::seed_from_u64(0))
            .unwrap()
            .is_empty()
    );
    assert!(
        g.sample_n(usize::MAX, &mut ChaCha8Rng::seed_from_u64(0))
            .is_err()
    );
}

/// `Sigma[rows, cols]`.
fn block(s: &DMatrix<f64>, rows: &[usize], cols: &[usize]) -> DMatrix<f64> {
    DMatrix::from_fn(rows.len(), cols.len(), |a, b| s[(rows[a], cols[b])])
}

#[test]
fn regression_covariance_of_one_gaussian_is_the_schur_complement() {
    let s = DMatrix::from_row_slice(3, 3, &[2.0, 0.6, -0.4, 0.6, 1.0, 0.3, -0.4, 0.3, 1.5]);
    let mu = DVector::from_vec(vec![1.0, -2.0, 0.5]);
    let g = Gmm::new(vec![1.0], vec![mu.clone()], vec![s.clone()]).unwrap();
    for (given, output, values) in [
        (vec![1], vec![0, 2], vec![0.7]),
        (vec![0, 2], vec![1], vec![-1.0, 3.0]),
    ] {
        let sgg_inv = block(&s, &given, &given).try_inverse().unwrap();
        let sog = block(&s, &output, &given);
        let xg =
            DVector::from_vec(values.clone()) - DVector::from_fn(given.len(), |a, _| mu[given[a]]);
        let mean = DVector::from_fn(output.len(), |a, _| mu[output[a]]) + &sog * &sgg_inv * xg;
        let cov = block(&s, &output, &output) - &sog * &sgg_inv * sog.transpose();
        let (m, c) = g.regress_with_covariance(&given, &values).unwrap();
        assert!((&m - &mean).amax() < 1e-12, "{m} vs {mean}");
        assert!((&c - &cov).amax() < 1e-12, "{c} vs {cov}");
        assert_eq!(c, c.transpose());
        assert_eq!(m, g.regress(&given, &values).unwrap());
    }
    assert!(g.regress_with_covariance(&[3], &[0.0]).is_err());
    assert!(g.regress_with_covariance(&[0], &[f64::NAN]).is_err());
}

#[test]
fn regression_covariance_of_two_components_by_hand() {
    // As `conditioning_two_components_matches_hand_derived_values`, on x1 = 1: component
    // means 0.6 and 4, variances 0.82 and 0.3875, weights from N(1; 0, 0.5), N(1; 1, 0.8).
    let g = two_blobs();
    let n = |x: f64, m: f64, v: f64| (-(x - m) * (x - m) / (2.0 * v)).exp() / (2.0 * PI * v).sqrt();
    let (e0, e1) = (0.3 * n(1.0, 0.0, 0.5), 0.7 * n(1.0, 1.0, 0.8));
    let (w0, w1) = (e0 / (e0 + e1), e1 / (e0 + e1));
    let m = w0 * 0.6 + w1 * 4.0;
    let var = w0 * (0.82 + (0.6 - m) * (0.6 - m)) + w1 * (0.3875 + (4.0 - m) * (4.0 - m));
    let (mean, cov) = g.regress_with_covariance(&[1], &[1.0]).unwrap();
    assert!((mean[0] - m).abs() < 1e-12);
    assert!(
        (cov[(0, 0)] - var).abs() < 1e-12,
        "{} vs {var}",
        cov[(0, 0)]
    );
    // Larger than either component's own variance: the means are 3.4 apart.
    assert!(var > 0.82);

    // Two 3D components, conditioned on dimension 1: a 2 x 2 conditional covariance,
    // assembled here from each component's Schur complement and its evidence.
    let h = Gmm::new(
        vec![0.4, 0.6],
        vec![
            DVector::from_vec(vec![0.0, 0.0, 1.0]),
            DVector::from_vec(vec![2.0, 1.0, -1.0]),
        ],
        vec![
            DMatrix::from_row_slice(3, 3, &[1.0, 0.5, 0.2, 0.5, 1.0, -0.3, 0.2, -0.3, 0.8]),
            DMatrix::from_row_slice(3, 3, &[0.5, -0.2, 0.1, -0.2, 0.7, 0.25, 0.1, 0.25, 1.2]),
        ],
    )
    .unwrap();
    let (given, output, x) = ([1usize], [0usize, 2], 0.4);
    let mut weights = Vec::new();
    let mut means = Vec::new();
    let mut covs = Vec::new();
    for k in 0..2 {
        let (s, mu) = (&h.covariances()[k], &h.means()[k]);
        let sgg = s[(1, 1)];
        let sog = block(s, &output, &given);
        weights.push(h.weights()[k] * n(x, mu[1], sgg));
        means.push(DVector::from_vec(vec![mu[0], mu[2]]) + &sog * ((x - mu[1]) / sgg));
        covs.push(block(s, &output, &output) - &sog * sog.transpose() / sgg);
    }
    let total: f64 = weights.iter().sum();
    let m = (&means[0] * weights[0] + &means[1] * weights[1]) / total;
    let mut expect = DMatrix::zeros(2, 2);
    for k in 0..2 {
        let diff = &means[k] - &m;
        expect += (&covs[k] + &diff * diff.transpose()) * (weights[k] / total);
    }
    let (mean, cov) = h.regress_with_covariance(&given, &[x]).unwrap();
    assert!((&mean - &m).amax() < 1e-12, "{mean} vs {m}");
    assert!((&cov - &expect).amax() < 1e-12, "{cov} vs {expect}");
    assert!(cov[(0, 1)].abs() > 1e-3); // the off-diagonal is exercised
    let mut c = Conditioner::new(&h, &given).unwrap();
    assert_eq!(c.condition(&[x]).unwrap().mixture_covariance(), cov);
}

/// `n` samples of well-separated clusters around (0, 0), (10, 0) and (0, 10), weighted
/// 0.3, 0.3 and 0.4.
fn three_clusters(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
    let truth = Gmm::new(
        vec![0.3, 0.3, 0.4],
        vec![
            DVector::from_vec(vec![0.0, 0.0]),
            DVector::from_vec(vec![10.0, 0.0]),
            DVector::from_vec(vec![0.0, 10.0]),
        ],
        vec![DMatrix::identity(2, 2); 3],
    )
    .unwrap();
    sample(&truth, n, rng)
}

#[test]
fn bic_is_the_sequence_of_fits_from_one_stream() {
    // The selection fits the candidates in their order from one stream and keeps the first
    // of least BIC: the same mixtures, bit for bit, as fitting them by hand.
    let data = three_clusters(&mut ChaCha8Rng::seed_from_u64(20), 300);
    let s = Samples::new(&data, 2).unwrap();
    let w: Vec<f64> = (0..300).map(|i| 1.0 + (i % 4) as f64).collect();
    for weights in [None, Some(&w[..])] {
        let candidates = [2, 1, 4, 3, 3];
        let sel = select_by_bic(
            s,
            weights,
            &candidates,
            &config(1),
            &mut ChaCha8Rng::seed_from_u64(21),
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let total: f64 = weights.map_or(300.0, |w| w.iter().sum());
        let mut best: Option<(f64, Gmm)> = None;
        let mut scores = Vec::new();
        for k in candidates {
            let (g, r) = Gmm::fit(s, weights, &config(k), &mut rng).unwrap();
            let bic = -2.0 * r.log_likelihood.last().unwrap() + g.parameters() as f64 * total.ln();
            scores.push((k, bic));
            if best.as_ref().is_none_or(|(b, _)| bic < *b) {
                best = Some((bic, g));
            }
        }
        assert_eq!(sel.gmm, best.unwrap().1);
        assert_eq!(sel.report.scores, scores);
        assert_eq!(sel.report.chosen, 3);
        assert_eq!(sel.report.at_edge, None);
        assert!(sel.report.skipped.is_empty());
    }
}

#[test]
fn bic_skips_and_reports_candidates_the_data_cannot_support() {
    // 20 samples in 2D: K components have 6 K - 1 free parameters, so K = 4 (23) and
    // K = 5 (29) are skipped, and the rest is fitted as if they were not asked for.
    let data = three_clusters(&mut ChaCha8Rng::seed_from_u64(22), 300);
    let s = Samples::new(&data[..40], 2).unwrap();
    let sel = select_by_bic(
        s,
        None,
        &[1, 4, 2, 5, 3],
        &config(1),
        &mut ChaCha8Rng::seed_from_u64(23),
    )
    .unwrap();
    let only = select_by_bic(
        s,
        None,
        &[1, 2, 3],
        &config(1),
        &mut ChaCha8Rng::seed_from_u64(23),
    )
    .unwrap();
    assert_eq!(sel.gmm, only.gmm);
    assert_eq!(sel.report.scores, only.report.scores);
    let skipped: Vec<_> = sel
        .report
        .skipped
        .iter()
        .map(|c| (c.components, c.reason))
        .collect();
    let too_many = |parameters| SkipReason::TooManyParameters {
        parameters,
        sample_size: 20.0,
        weighted: false,
    };
    assert_eq!(skipped, [(4, too_many(23)), (5, too_many(29))]);
    assert_eq!(
        sel.report.skipped[0].to_string(),
        "K = 4: 23 free parameters, not fewer than the 20 samples"
    );

    // Every candidate skipped: an error that speaks of samples, and says what would fit.
    let err = select_by_bic(
        s,
        None,
        &[4, 5],
        &config(1),
        &mut ChaCha8Rng::seed_from_u64(0),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("20 samples support at most 3 components"),
        "{err}"
    );
    assert!(!err.contains("weight"), "{err}");
    let tiny = Samples::new(&data[..8], 2).unwrap(); // 4 samples: not even K = 1 (5)
    let err = select_by_bic(
        tiny,
        None,
        &[1],
        &config(1),
        &mut ChaCha8Rng::seed_from_u64(0),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("not even one component"), "{err}");
    assert!(!err.contains("weight"), "{err}");

    // Weighted: fewer samples of positive weight than components is skipped too, and
    // normalised weights leave nothing to fit, with the hint to scale them.
    let heavy = [50.0, 50.0, 50.0, 50.0];
    let sel = select_by_bic(
        tiny,
        Some(&heavy),
        &[1, 5],
        &config(1),
        &mut ChaCha8Rng::seed_from_u64(0),
    )
    .unwrap();
    assert_eq!(
        sel.report.skipped,
        [SkippedCandidate {
            components: 5,
            reason: SkipReason::TooFewSamples { positive: 4 }
        }]
    );
    assert_eq!(sel.report.at_edge, Some(CandidateEdge::Only));
    let normalised = [0.25; 4];
    let err = select_by_bic(
        tiny,
        Some(&normalised),
        &[1, 2],
        &config(1),
        &mut ChaCha8Rng::seed_from_u64(0),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("total sample weight") && err.contains("scale"),
        "{err}"
    );

    // Bad requests are errors before anything is fitted.
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    assert!(select_by_bic(s, None, &[], &config(1), &mut rng).is_err());
    assert!(select_by_bic(s, None, &[1, 0], &config(1), &mut rng).is_err());
    let bad = EmConfig {
        tolerance: f64::NAN,
        ..config(1)
    };
    assert!(select_by_bic(s, None, &[1], &bad, &mut rng).is_err());
    // A huge candidate is skipped, not an overflow.
    let sel = select_by_bic(s, None, &[1, usize::MAX], &config(1), &mut rng).unwrap();
    assert_eq!(sel.report.skipped[0].components, usize::MAX);
}

#[test]
fn bic_flags_a_choice_at_the_edge_of_the_candidates() {
    let data = three_clusters(&mut ChaCha8Rng::seed_from_u64(24), 300);
    let s = Samples::new(&data, 2).unwrap();
    let edge = |candidates: &[usize]| {
        let sel = select_by_bic(
            s,
            None,
            candidates,
            &config(1),
            &mut ChaCha8Rng::seed_from_u64(25),
        )
        .unwrap();
        assert_eq!(sel.report.chosen, 3, "{candidates:?}: {:?}", sel.report);
        sel.report.at_edge
    };
    // Still falling at the largest candidate: three clusters, at most three components.
    assert_eq!(edge(&[1, 2, 3]), Some(CandidateEdge::Largest));
    assert_eq!(edge(&[5, 4, 3]), Some(CandidateEdge::Smallest));
    assert_eq!(edge(&[3]), Some(CandidateEdge::Only));
    assert_eq!(edge(&[3, 3]), Some(CandidateEdge::Only));
    assert_eq!(edge(&[2, 3, 4]), None);
}

#[test]
fn fits_are_reproducible_from_the_seed() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let data = sample(&two_blobs(), 300, &mut rng);
    let s = Samples::new(&data, 2).unwrap();
    let a = Gmm::fit(s, None, &config(3), &mut ChaCha8Rng::seed_from_u64(9)).unwrap();
    let b = Gmm::fit(s, None, &config(3), &mut ChaCha8Rng::seed_from_u64(9)).unwrap();
    assert_eq!(a, b);
}

#[test]
fn a_bracketed_search_widens_until_interior_and_fits_each_candidate_on_its_own() {
    // Four separated Gaussian blobs offered 1 and 2 components: the search adds larger
    // candidates and stops with 4 interior.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut x = Vec::new();
    for c in [[0.0, 0.0], [6.0, 0.0], [0.0, 6.0], [6.0, 6.0]] {
        for _ in 0..150 {
            let (a, b) = crate::random::normal_pair(&mut rng);
            x.extend([c[0] + 0.4 * a, c[1] + 0.4 * b]);
        }
    }
    let data = Samples::new(&x, 2).unwrap();
    let cfg = EmConfig::default();
    let sel = select_by_bic_bracketed(
        data,
        None,
        &[1, 2],
        &cfg,
        3,
        &mut ChaCha8Rng::seed_from_u64(7),
    )
    .unwrap();
    assert_eq!(sel.report.chosen, 4);
    assert_eq!(sel.report.at_edge, None);
    let ks: Vec<usize> = sel.report.scores.iter().map(|s| s.0).collect();
    assert!(
        ks.windows(2).all(|w| w[0] < w[1]) && *ks.last().unwrap() > 4,
        "{ks:?}"
    );
    // Another list fits each shared candidate the same, bit for bit.
    let other = select_by_bic_bracketed(
        data,
        None,
        &[2, 4, 9],
        &cfg,
        3,
        &mut ChaCha8Rng::seed_from_u64(7),
    )
    .unwrap();
    for (k, bic) in &sel.report.scores {
        if let Some((_, b)) = other.report.scores.iter().find(|s| s.0 == *k) {
            assert_eq!(bic.to_bits(), b.to_bits(), "K = {k}");
        }
    }
    // More seedings never end with a worse fit.
    let one = select_by_bic_bracketed(data, None, &[4], &cfg, 1, &mut ChaCha8Rng::seed_from_u64(7))
        .unwrap();
    let five =
        select_by_bic_bracketed(data, None, &[4], &cfg, 5, &mut ChaCha8Rng::seed_from_u64(7))
            .unwrap();
    assert!(five.report.scores[0].1 <= one.report.scores[0].1);
    assert!(
        select_by_bic_bracketed(data, None, &[4], &cfg, 0, &mut ChaCha8Rng::seed_from_u64(7))
            .is_err()
    );
}
