//! Normal draws by Box-Muller from any generator, in a fixed draw order: the noise of
//! [`Noisy`](crate::Noisy), the draws of [`Gmm::sample`](crate::gmm::Gmm::sample), and the
//! motion and sensing noise of the simulated search tasks.
//!
//! Each pair costs two uniforms (`u1` then `u2`), so a seeded stream gives the same normals
//! on every platform and the number of uniforms taken is known: [`normal_pair`] takes two,
//! [`gaussian3`] four (two pairs, the last normal dropped). The values depend only on the
//! generator's uniforms; [`haptic_core::random`] draws ziggurat normals instead (one draw per
//! normal, faster on average, values tied to the version of `rand_distr`), so the two give
//! different values from the same stream.
//!
//! ```
//! use haptic_core::Vector3;
//! use haptic_policy::random::{gaussian3, normal_pair};
//! use rand::SeedableRng;
//!
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
//! let (a, b) = normal_pair(&mut rng);
//! assert!(a.is_finite() && b.is_finite());
//! // Zero standard deviation on an axis gives zero there.
//! let v = gaussian3(&mut rng, Vector3::new(0.1, 0.0, 2.0));
//! assert_eq!(v.y, 0.0);
//! ```
//!
//! ## References
//! G. E. P. Box and M. E. Muller, "A note on the generation of random normal deviates",
//! *The Annals of Mathematical Statistics* 29(2), 610-611, 1958, doi:10.1214/aoms/1177706645.

use haptic_core::Vector3;
use rand::{Rng, RngExt};

/// Two independent standard normals (Box-Muller): `u1` in `(0, 1]` and `u2` in `[0, 1)` are
/// drawn in that order, and the pair is `r (cos t, sin t)` with `r = sqrt(-2 ln u1)` and
/// `t = 2 pi u2`.
pub fn normal_pair<R: Rng + ?Sized>(rng: &mut R) -> (f64, f64) {
    let u1 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2 = rng.random::<f64>();
    let r = (-2.0 * u1.ln()).sqrt();
    let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
    (r * c, r * s)
}

/// A vector of independent normals with standard deviations `sd` per axis (three standard
/// normals from two Box-Muller pairs, [`normal_pair`] twice; the fourth normal is dropped).
pub fn gaussian3<R: Rng + ?Sized>(rng: &mut R, sd: Vector3) -> Vector3 {
    let (a, b) = normal_pair(rng);
    let (c, _) = normal_pair(rng);
    Vector3::new(a * sd.x, b * sd.y, c * sd.z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn gaussian3_takes_two_pairs_and_drops_the_last_normal() {
        let mut a = ChaCha8Rng::seed_from_u64(11);
        let mut b = a.clone();
        let v = gaussian3(&mut a, Vector3::new(1.0, 2.0, 3.0));
        let (x, y) = normal_pair(&mut b);
        let (z, _) = normal_pair(&mut b);
        assert_eq!(v, Vector3::new(x, 2.0 * y, 3.0 * z));
        // Both streams are at the same place afterwards.
        assert_eq!(a.random::<u64>(), b.random::<u64>());
    }

    #[test]
    fn seeded_values_are_stable() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let (a, b) = normal_pair(&mut rng);
        let v = gaussian3(&mut rng, Vector3::new(1.0, 0.5, 2.0));
        // The values of this implementation on `ChaCha8Rng` seed 0, pinned: a change of the
        // arithmetic or of the draw order changes them.
        assert_eq!((a, b), (-1.5355413474037047, 0.3339089401215209));
        assert_eq!(
            v,
            Vector3::new(1.4404617263059913, 0.2860559598340066, -3.913832735186944)
        );
    }

    #[test]
    fn normal_pairs_have_unit_variance() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = 20_000;
        let (mut sum, mut sq, mut cross) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let (a, b) = normal_pair(&mut rng);
            sum += a + b;
            sq += a * a + b * b;
            cross += a * b;
        }
        let m = 2.0 * n as f64;
        assert!((sum / m).abs() < 0.02, "{}", sum / m);
        assert!((sq / m - 1.0).abs() < 0.03, "{}", sq / m);
        assert!((cross / n as f64).abs() < 0.03, "{}", cross / n as f64);
    }
}
