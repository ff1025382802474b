//! Gaussian samplers for tests and simulations: a standard normal ([`standard_normal`]), a
//! normal of given mean and standard deviation ([`gaussian`]) and a vector of independent
//! normals with a standard deviation per axis ([`gaussian_vector`]).
//!
//! The draws are [`rand_distr`]'s `StandardNormal` (a ziggurat; `Normal` is `mean + sd * z`
//! of it), from a generator you pass in as `&mut R` with `R: Rng + ?Sized`, so a seeded
//! generator gives reproducible draws. Each scalar consumes one standard normal and a vector
//! one per axis, in axis order, whatever the standard deviations (zero included), so changing
//! a standard deviation does not shift the rest of a stream. The values are fixed for a given
//! version of `rand_distr` (a test pins them); a new major version of it may change them.
//! Nothing in the filters draws from here: the particle filter has its own, faster, normals.
//!
//! ```
//! use haptic_core::random::{gaussian, gaussian_vector, standard_normal};
//! use haptic_core::{Point2, Vector2};
//! use rand::SeedableRng;
//!
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
//! let z = standard_normal(&mut rng);
//! let reading = gaussian(0.5, 0.01, &mut rng)?; // a range reading of 0.5 m, 1 cm of noise
//! // A noisy observation of a point: 2 cm of noise along x, none along y.
//! let truth = Point2::new(1.0, 2.0);
//! let seen = truth + gaussian_vector(&Vector2::zeros(), &Vector2::new(0.02, 0.0), &mut rng)?;
//! assert!(z.is_finite() && (reading - 0.5).abs() < 0.1);
//! assert_eq!(seen.y, 2.0);
//!
//! // A negative or non-finite standard deviation is an error, not a panic.
//! assert!(gaussian(0.0, -1.0, &mut rng).is_err());
//! assert!(gaussian_vector(&Vector2::zeros(), &Vector2::new(1.0, f64::NAN), &mut rng).is_err());
//! # Ok::<(), haptic_core::Error>(())
//! ```

use rand::Rng;
use rand_distr::{Distribution, Normal, StandardNormal};

use crate::error::{Error, Result};
use crate::geometry::Vector;

/// A draw of the standard normal distribution `N(0, 1)`.
pub fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    StandardNormal.sample(rng)
}

/// A draw of the normal distribution of mean `mean` and standard deviation `sd`:
/// `mean + sd * z`, `z` a [`standard_normal`] draw (`sd = 0` gives `mean`, and still consumes
/// the draw).
///
/// [`Error::InvalidParameter`] unless `mean` is finite and `sd` finite and non-negative.
pub fn gaussian<R: Rng + ?Sized>(mean: f64, sd: f64, rng: &mut R) -> Result<f64> {
    Ok(checked_normal(mean, sd, None)?.sample(rng))
}

/// A vector of independent normal draws: axis `k` has mean `mean[k]` and standard deviation
/// `sd[k]` (a diagonal covariance), drawn in axis order as [`gaussian`] draws them.
///
/// [`Error::InvalidParameter`] unless every mean is finite and every standard deviation finite
/// and non-negative; nothing is drawn then.
pub fn gaussian_vector<const D: usize, R: Rng + ?Sized>(
    mean: &Vector<D>,
    sd: &Vector<D>,
    rng: &mut R,
) -> Result<Vector<D>> {
    // Every axis is checked before anything is drawn.
    let mut normals = Vec::with_capacity(D);
    for k in 0..D {
        normals.push(checked_normal(mean[k], sd[k], Some(k))?);
    }
    let mut out = Vector::<D>::zeros();
    for (o, n) in out.iter_mut().zip(&normals) {
        *o = n.sample(rng);
    }
    Ok(out)
}

/// `Normal(mean, sd)`, checked: a finite mean, a finite non-negative standard deviation
/// (`axis` says which, for a vector).
fn checked_normal(mean: f64, sd: f64, axis: Option<usize>) -> Result<Normal<f64>> {
    let on = || axis.map_or(String::new(), |k| format!(" on axis {k}"));
    if !mean.is_finite() {
        return Err(Error::InvalidParameter {
            name: "mean",
            reason: format!("must be finite, got {mean}{}", on()),
        });
    }
    if !(sd.is_finite() && sd >= 0.0) {
        return Err(Error::InvalidParameter {
            name: "sd",
            reason: format!("must be finite and non-negative, got {sd}{}", on()),
        });
    }
    Normal::new(mean, sd).map_err(|e| Error::InvalidParameter {
        name: "sd",
        reason: format!("{e}{}", on()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Vector3;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Sample mean and (unbiased) variance.
    fn moments(xs: &[f64]) -> (f64, f64) {
        let n = xs.len() as f64;
        let m = xs.iter().sum::<f64>() / n;
        let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
        (m, v)
    }

    /// Checks the sample mean and variance of `n` draws of `N(mean, sd^2)` against five
    /// standard errors: `sd / sqrt(n)` for the mean, `sd^2 sqrt(2 / (n - 1))` for the variance
    /// (normal data). A correct sampler fails one of them with probability about 1e-6; the
    /// seeds are fixed, so the outcome is too.
    fn check_moments(xs: &[f64], mean: f64, sd: f64) {
        let n = xs.len() as f64;
        let (m, v) = moments(xs);
        let se_mean = sd / n.sqrt();
        let se_var = sd * sd * (2.0 / (n - 1.0)).sqrt();
        assert!(
            (m - mean).abs() < 5.0 * se_mean,
            "mean {m}, want {mean} +- {se_mean}"
        );
        assert!(
            (v - sd * sd).abs() < 5.0 * se_var,
            "variance {v}, want {} +- {se_var}",
            sd * sd
        );
    }

    #[test]
    fn standard_normal_has_unit_moments() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let xs: Vec<f64> = (0..100_000).map(|_| standard_normal(&mut rng)).collect();
        check_moments(&xs, 0.0, 1.0);
        // The tails: P(|z| > 2) = 0.0455 (erfc(2 / sqrt 2)), binomial standard error.
        let n = xs.len() as f64;
        let tail = xs.iter().filter(|x| x.abs() > 2.0).count() as f64 / n;
        let p = 0.045_500_263_896_358_4;
        assert!(
            (tail - p).abs() < 5.0 * (p * (1.0 - p) / n).sqrt(),
            "{tail}"
        );
    }

    #[test]
    fn gaussian_has_its_mean_and_sd() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let xs: Vec<f64> = (0..100_000)
            .map(|_| gaussian(-3.0, 0.25, &mut rng).unwrap())
            .collect();
        check_moments(&xs, -3.0, 0.25);
        // sd = 0 is the mean, and consumes one draw like any other.
        let (mut a, mut b) = (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(3));
        assert_eq!(gaussian(1.5, 0.0, &mut a).unwrap(), 1.5);
        let _ = standard_normal(&mut b);
        assert_eq!(standard_normal(&mut a), standard_normal(&mut b));
    }

    #[test]
    fn gaussian_vector_has_per_axis_moments() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (mean, sd) = (Vector3::new(1.0, -2.0, 0.0), Vector3::new(0.5, 2.0, 0.0));
        let draws: Vec<Vector3> = (0..100_000)
            .map(|_| gaussian_vector(&mean, &sd, &mut rng).unwrap())
            .collect();
        for k in 0..2 {
            let xs: Vec<f64> = draws.iter().map(|v| v[k]).collect();
            check_moments(&xs, mean[k], sd[k]);
        }
        assert!(draws.iter().all(|v| v[2] == 0.0));
        // The axes are independent: the sample correlation of x and y is within five standard
        // errors (1 / sqrt(n)) of zero.
        let n = draws.len() as f64;
        let cxy = draws
            .iter()
            .map(|v| (v[0] - mean[0]) * (v[1] - mean[1]))
            .sum::<f64>()
            / n;
        assert!((cxy / (sd[0] * sd[1])).abs() < 5.0 / n.sqrt(), "{cxy}");
        // Axis k takes the k-th standard normal of the stream.
        let (mut a, mut b) = (ChaCha8Rng::seed_from_u64(5), ChaCha8Rng::seed_from_u64(5));
        let v = gaussian_vector(&mean, &sd, &mut a).unwrap();
        for k in 0..3 {
            assert_eq!(v[k], mean[k] + sd[k] * standard_normal(&mut b));
        }
    }

    /// Value stability: the first draws of a fixed seed. Reference values from this
    /// implementation (rand_distr 0.6.0 on rand_chacha 0.10.1); a change means that seeded
    /// tests and studies built on these samplers see other numbers.
    #[test]
    fn draws_are_stable_for_a_seed() {
        let mut rng = ChaCha8Rng::seed_from_u64(2024);
        let got: Vec<f64> = (0..4).map(|_| standard_normal(&mut rng)).collect();
        let want = [
            -0.6944943615633552,
            1.3842309356194527,
            0.4394312270914235,
            1.5123619710948333,
        ];
        assert_eq!(got, want);
    }

    #[test]
    fn bad_parameters_are_errors() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        for (m, s) in [
            (0.0, -1e-300),
            (0.0, f64::NAN),
            (0.0, f64::INFINITY),
            (f64::NAN, 1.0),
            (f64::NEG_INFINITY, 1.0),
        ] {
            assert!(
                matches!(
                    gaussian(m, s, &mut rng),
                    Err(Error::InvalidParameter { .. })
                ),
                "{m}, {s}"
            );
        }
        let zero = Vector3::zeros();
        let mut before = rng.clone();
        for sd in [
            Vector3::new(1.0, -1.0, 1.0),
            Vector3::new(1.0, 1.0, f64::INFINITY),
        ] {
            assert!(gaussian_vector(&zero, &sd, &mut rng).is_err());
        }
        assert!(gaussian_vector(&Vector3::new(f64::NAN, 0.0, 0.0), &zero, &mut rng).is_err());
        // Nothing was drawn.
        assert_eq!(standard_normal(&mut rng), standard_normal(&mut before));
    }
}
