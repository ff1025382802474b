//! Standard normal draws for the motion noise: the 256-layer ziggurat of Marsaglia and Tsang
//! ("The Ziggurat Method for Generating Random Variables", J. Stat. Software 5(8), 2000,
//! doi:10.18637/jss.v005.i08) on 32 bits per draw, so one 64-bit word of the stream gives two
//! normals. Each draw uses 8 bits for the layer and a separate 24-bit signed value (the
//! original shares bits between the two, a correlation Doornik pointed out in 2005); values are
//! resolved to 2^-23 of a layer's width, far finer than any motion noise needs. With 256 layers
//! 98.5% of draws take the fast path (97.2% with 128), which is what the extra 2.5 KiB of
//! tables buy.

use std::sync::OnceLock;

use rand::{Rng, RngExt};

const LAYERS: usize = 256;
/// Start of the tail, and the area of each layer (Marsaglia and Tsang's constants).
const R: f64 = 3.654_152_885_361_009;
const V: f64 = 4.928_673_233_99e-3;
/// Scale of the 24-bit signed values: `|j| < 2^23`.
const M: f64 = 8_388_608.0;

struct Tables {
    k: [u32; LAYERS],
    w: [f64; LAYERS],
    f: [f64; LAYERS],
}

fn tables() -> &'static Tables {
    static T: OnceLock<Tables> = OnceLock::new();
    T.get_or_init(|| {
        let (mut k, mut w, mut f) = ([0u32; LAYERS], [0.0; LAYERS], [0.0; LAYERS]);
        let mut dn = R;
        let mut tn = dn;
        let q = V / (-0.5 * dn * dn).exp();
        k[0] = ((dn / q) * M) as u32;
        k[1] = 0;
        w[0] = q / M;
        w[LAYERS - 1] = dn / M;
        f[0] = 1.0;
        f[LAYERS - 1] = (-0.5 * dn * dn).exp();
        for i in (1..LAYERS - 1).rev() {
            dn = (-2.0 * (V / dn + (-0.5 * dn * dn).exp()).ln()).sqrt();
            k[i + 1] = ((dn / tn) * M) as u32;
            tn = dn;
            f[i] = (-0.5 * dn * dn).exp();
            w[i] = dn / M;
        }
        Tables { k, w, f }
    })
}

/// One normal from 32 random bits: the fast path (98.5% of draws) inline, the rest cold.
#[inline(always)]
fn from_bits<R: Rng + ?Sized>(t: &Tables, bits: u32, rng: &mut R) -> f64 {
    let iz = (bits & 255) as usize;
    let j = ((bits >> 8) as i32) - (1 << 23);
    if j.unsigned_abs() < t.k[iz] {
        return j as f64 * t.w[iz];
    }
    slow(t, j, iz, rng)
}

/// The wedges and the tail.
#[cold]
#[inline(never)]
fn slow<R: Rng + ?Sized>(t: &Tables, mut j: i32, mut iz: usize, rng: &mut R) -> f64 {
    loop {
        let x = j as f64 * t.w[iz];
        if iz == 0 {
            // The tail beyond R (Marsaglia's method).
            loop {
                let a = -(1.0 - rng.random::<f64>()).ln() / R;
                let b = -(1.0 - rng.random::<f64>()).ln();
                if b + b >= a * a {
                    return if j > 0 { R + a } else { -R - a };
                }
            }
        }
        if t.f[iz] + rng.random::<f64>() * (t.f[iz - 1] - t.f[iz]) < (-0.5 * x * x).exp() {
            return x;
        }
        let bits = rng.next_u32();
        iz = (bits & 255) as usize;
        j = ((bits >> 8) as i32) - (1 << 23);
        if j.unsigned_abs() < t.k[iz] {
            return j as f64 * t.w[iz];
        }
    }
}

/// A handle on the ziggurat tables, to draw many normals without looking them up each time.
#[derive(Clone, Copy)]
pub struct Normals(&'static Tables);

impl Normals {
    /// The tables (built once per process).
    pub fn new() -> Self {
        Normals(tables())
    }

    /// Two independent standard normal draws from one 64-bit word (and rarely a few more).
    #[inline(always)]
    pub fn pair<R: Rng + ?Sized>(self, rng: &mut R) -> (f64, f64) {
        let u = rng.next_u64();
        (
            from_bits(self.0, u as u32, rng),
            from_bits(self.0, (u >> 32) as u32, rng),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// The standard normal CDF (Abramowitz and Stegun 7.1.26 erf, |error| < 1.5e-7).
    fn phi(x: f64) -> f64 {
        let z = x.abs() / std::f64::consts::SQRT_2;
        let t = 1.0 / (1.0 + 0.327_591_1 * z);
        let poly = t
            * (0.254_829_592
                + t * (-0.284_496_736
                    + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
        let erf = 1.0 - poly * (-z * z).exp();
        0.5 * (1.0 + if x >= 0.0 { erf } else { -erf })
    }

    #[test]
    fn kolmogorov_smirnov_and_moments() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2024);
        let n = 200_000;
        let mut xs: Vec<f64> = (0..n / 2)
            .flat_map(|_| {
                let (a, b) = Normals::new().pair(&mut rng);
                [a, b]
            })
            .collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        let kurt = xs.iter().map(|x| (x - mean).powi(4)).sum::<f64>() / n as f64 / (var * var);
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.01, "{var}");
        assert!((kurt - 3.0).abs() < 0.05, "{kurt}");
        xs.sort_by(f64::total_cmp);
        let d = xs
            .iter()
            .enumerate()
            .map(|(i, &x)| {
                let c = phi(x);
                (c - i as f64 / n as f64)
                    .abs()
                    .max(((i + 1) as f64 / n as f64 - c).abs())
            })
            .fold(0.0, f64::max);
        // The 1% critical value of the KS statistic is 1.63 / sqrt(n) = 0.00364.
        assert!(d < 1.63 / (n as f64).sqrt(), "KS statistic {d}");
        // The tail beyond R = 3.654 appears with its probability 2 * (1 - Phi(R)) = 2.58e-4
        // (binomial standard deviation 3.6e-5 at this n; the bound is 3.5 of them).
        let tail = xs.iter().filter(|x| x.abs() > R).count() as f64 / n as f64;
        assert!((tail - 2.58e-4).abs() < 1.26e-4, "{tail}");
        // Both sides of the tail: the sign bit is used there too.
        let right = xs.iter().filter(|&&x| x > R).count() as f64 / n as f64;
        assert!((right - 1.29e-4).abs() < 0.9e-4, "{right}");
    }

    /// The layer recurrence closes: the top layer, from 0 to x_1, has area V like the others,
    /// which holds only when R and V are a matching pair for this number of layers.
    #[test]
    fn tables_close_at_the_top() {
        let t = tables();
        assert!(t.w.iter().chain(&t.f).all(|v| v.is_finite() && *v > 0.0));
        let x1 = t.w[1] * M;
        let top = x1 * (1.0 - t.f[1]);
        assert!(
            (top / V - 1.0).abs() < 1e-8,
            "top layer area {top} against {V}"
        );
        assert!(t.k.iter().all(|&k| f64::from(k) <= M));
    }

    #[test]
    fn halves_are_uncorrelated() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let n = 100_000;
        let c: f64 = (0..n)
            .map(|_| {
                let (a, b) = Normals::new().pair(&mut rng);
                a * b
            })
            .sum::<f64>()
            / n as f64;
        assert!(c.abs() < 0.015, "{c}");
    }
}
