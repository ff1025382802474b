//! A range sensor's likelihood ([`RangeLikelihood`]) and the log of the standard normal CDF
//! it needs far into the tails ([`ln_normal_cdf`]).
//!
//! A range sensor (a LIDAR beam, a sonar, a depth ray) reads the distance to the first
//! obstacle along a beam, up to a maximum range. Its likelihood given the range that a
//! hypothesis expects is the usual beam model: a Gaussian of `sigma` around the expected range,
//! mixed with a uniform outlier floor of weight `outlier` over `[0, max_range]`, and a reading
//! at the maximum range (nothing seen) has the probability that the Gaussian reaches past it
//! (a censored Gaussian).
//!
//! ```
//! use haptic_core::sensing::RangeLikelihood;
//!
//! // sigma 0.1, 2 % outliers, 5 units of range.
//! let beam = RangeLikelihood::new(0.1, 0.02, 5.0)?;
//! // A reading of 2.0 is far more likely where 2.0 is expected than where 3.0 is.
//! assert!(beam.log_likelihood(2.0, false, 2.0) > beam.log_likelihood(2.0, false, 3.0) + 6.0);
//! // Far from every expectation only the outlier floor is left: ln(0.02 / 5).
//! assert!((beam.log_likelihood(2.0, false, 4.5) - (0.02f64 / 5.0).ln()).abs() < 1e-12);
//! // Nothing within range where nothing is expected (an infinite expected range): the whole
//! // Gaussian is past the maximum, ln(0.98 + 0.004).
//! let nothing = beam.log_likelihood(5.0, true, f64::INFINITY);
//! assert!((nothing - 0.984f64.ln()).abs() < 1e-12);
//! // The readings of several beams multiply: their log-likelihoods add.
//! let ll = beam.log_likelihood_beams(&[2.0, 5.0], &[false, true], &[2.0, f64::INFINITY])?;
//! assert!((ll - beam.log_likelihood(2.0, false, 2.0) - nothing).abs() < 1e-12);
//! # Ok::<(), haptic_core::Error>(())
//! ```

// The coefficients of erfc are fdlibm's and the test references are written to 17 or 18
// digits, as published; their rounding to f64 is the value meant.
#![allow(clippy::excessive_precision)]

use crate::error::{Error, Result};

/// `ln Phi(x)`, the natural log of the standard normal CDF, accurate in both tails.
///
/// Three regions, much as in SciPy's `log_ndtr` (equal to it to 2e-14 relative, 1e-16
/// absolute): above 0, `ln_1p(-Phi(-x))` from the upper tail (SciPy takes the log of a number
/// near 1 between 0 and 6, which is accurate only absolutely); between -20 and 0,
/// `ln(erfc(-x / sqrt 2) / 2)`; below -20 (where `Phi` nears the smallest doubles), the
/// asymptotic series
/// `ln Phi(x) = -x^2/2 - ln(-x) - ln(2 pi)/2 + ln(1 - 1/x^2 + 3/x^4 - 15/x^6 + ...)`, summed
/// until a term is below the double precision epsilon. `ln_normal_cdf(-10)` is
/// `-53.23128515051247`, `ln_normal_cdf(-30)` is `-454.3212439563432`, and it stays finite to
/// `x = -1e150`. NaN gives NaN, `+inf` gives 0 and `-inf` gives `-inf`.
pub fn ln_normal_cdf(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x > 0.0 {
        return (-0.5 * erfc(x * std::f64::consts::FRAC_1_SQRT_2)).ln_1p();
    }
    if x > -20.0 {
        return (0.5 * erfc(-x * std::f64::consts::FRAC_1_SQRT_2)).ln();
    }
    if x == f64::NEG_INFINITY {
        return f64::NEG_INFINITY;
    }
    // The asymptotic series of Mills' ratio: sum_i (-1)^i (2i - 1)!! / x^(2i).
    let lead = -0.5 * x * x - (-x).ln() - 0.5 * (2.0 * std::f64::consts::PI).ln();
    let inv2 = 1.0 / (x * x);
    let (mut total, mut term, mut i) = (1.0f64, 1.0f64, 0u32);
    loop {
        i += 1;
        term *= -f64::from(2 * i - 1) * inv2;
        let next = total + term;
        if (next - total).abs() <= f64::EPSILON || i >= 64 {
            total = next;
            break;
        }
        total = next;
    }
    lead + total.ln()
}

/// The complementary error function, `erfc(x) = 1 - erf(x)`, to within about an ulp: FreeBSD's
/// `s_erf.c` (via the `libm` crate's port).
///
/// Copyright (C) 1993 by Sun Microsystems, Inc. All rights reserved. Developed at SunPro, a
/// Sun Microsystems, Inc. business. Permission to use, copy, modify, and distribute this
/// software is freely granted, provided that this notice is preserved.
fn erfc(x: f64) -> f64 {
    const ERX: f64 = 8.45062911510467529297e-01;
    const PP0: f64 = 1.28379167095512558561e-01;
    const PP1: f64 = -3.25042107247001499370e-01;
    const PP2: f64 = -2.84817495755985104766e-02;
    const PP3: f64 = -5.77027029648944159157e-03;
    const PP4: f64 = -2.37630166566501626084e-05;
    const QQ1: f64 = 3.97917223959155352819e-01;
    const QQ2: f64 = 6.50222499887672944485e-02;
    const QQ3: f64 = 5.08130628187576562776e-03;
    const QQ4: f64 = 1.32494738004321644526e-04;
    const QQ5: f64 = -3.96022827877536812320e-06;
    const PA0: f64 = -2.36211856075265944077e-03;
    const PA1: f64 = 4.14856118683748331666e-01;
    const PA2: f64 = -3.72207876035701323847e-01;
    const PA3: f64 = 3.18346619901161753674e-01;
    const PA4: f64 = -1.10894694282396677476e-01;
    const PA5: f64 = 3.54783043256182359371e-02;
    const PA6: f64 = -2.16637559486879084300e-03;
    const QA1: f64 = 1.06420880400844228286e-01;
    const QA2: f64 = 5.40397917702171048937e-01;
    const QA3: f64 = 7.18286544141962662868e-02;
    const QA4: f64 = 1.26171219808761642112e-01;
    const QA5: f64 = 1.36370839120290507362e-02;
    const QA6: f64 = 1.19844998467991074170e-02;
    const RA0: f64 = -9.86494403484714822705e-03;
    const RA1: f64 = -6.93858572707181764372e-01;
    const RA2: f64 = -1.05586262253232909814e+01;
    const RA3: f64 = -6.23753324503260060396e+01;
    const RA4: f64 = -1.62396669462573470355e+02;
    const RA5: f64 = -1.84605092906711035994e+02;
    const RA6: f64 = -8.12874355063065934246e+01;
    const RA7: f64 = -9.81432934416914548592e+00;
    const SA1: f64 = 1.96512716674392571292e+01;
    const SA2: f64 = 1.37657754143519042600e+02;
    const SA3: f64 = 4.34565877475229228821e+02;
    const SA4: f64 = 6.45387271733267880336e+02;
    const SA5: f64 = 4.29008140027567833386e+02;
    const SA6: f64 = 1.08635005541779435134e+02;
    const SA7: f64 = 6.57024977031928170135e+00;
    const SA8: f64 = -6.04244152148580987438e-02;
    const RB0: f64 = -9.86494292470009928597e-03;
    const RB1: f64 = -7.99283237680523006574e-01;
    const RB2: f64 = -1.77579549177547519889e+01;
    const RB3: f64 = -1.60636384855821916062e+02;
    const RB4: f64 = -6.37566443368389627722e+02;
    const RB5: f64 = -1.02509513161107724954e+03;
    const RB6: f64 = -4.83519191608651397019e+02;
    const SB1: f64 = 3.03380607434824582924e+01;
    const SB2: f64 = 3.25792512996573918826e+02;
    const SB3: f64 = 1.53672958608443695994e+03;
    const SB4: f64 = 3.19985821950859553908e+03;
    const SB5: f64 = 2.55305040643316442583e+03;
    const SB6: f64 = 4.74528541206955367215e+02;
    const SB7: f64 = -2.24409524465858183362e+01;

    let high = (x.to_bits() >> 32) as u32;
    let negative = high >> 31 != 0;
    let ix = high & 0x7fff_ffff;
    if ix >= 0x7ff0_0000 {
        // NaN stays NaN; erfc(+inf) = 0, erfc(-inf) = 2.
        return if x.is_nan() {
            x
        } else if negative {
            2.0
        } else {
            0.0
        };
    }
    if ix < 0x3feb_0000 {
        // |x| < 0.84375
        if ix < 0x3c70_0000 {
            return 1.0 - x;
        }
        let z = x * x;
        let r = PP0 + z * (PP1 + z * (PP2 + z * (PP3 + z * PP4)));
        let s = 1.0 + z * (QQ1 + z * (QQ2 + z * (QQ3 + z * (QQ4 + z * QQ5))));
        let y = r / s;
        return if negative || ix < 0x3fd0_0000 {
            1.0 - (x + x * y)
        } else {
            0.5 - (x - 0.5 + x * y)
        };
    }
    if ix >= 0x403c_0000 {
        // |x| >= 28
        return if negative { 2.0 } else { 0.0 };
    }
    let upper = if ix < 0x3ff4_0000 {
        // 0.84375 <= |x| < 1.25: erf near 1 is c + P1/Q1.
        let s = x.abs() - 1.0;
        let p = PA0 + s * (PA1 + s * (PA2 + s * (PA3 + s * (PA4 + s * (PA5 + s * PA6)))));
        let q = 1.0 + s * (QA1 + s * (QA2 + s * (QA3 + s * (QA4 + s * (QA5 + s * QA6)))));
        1.0 - ERX - p / q
    } else {
        let a = x.abs();
        let s = 1.0 / (a * a);
        let (r, big_s) = if ix < 0x4006_db6d {
            // 1.25 <= |x| < 1 / 0.35
            (
                RA0 + s
                    * (RA1 + s * (RA2 + s * (RA3 + s * (RA4 + s * (RA5 + s * (RA6 + s * RA7)))))),
                1.0 + s
                    * (SA1
                        + s * (SA2
                            + s * (SA3 + s * (SA4 + s * (SA5 + s * (SA6 + s * (SA7 + s * SA8))))))),
            )
        } else {
            (
                RB0 + s * (RB1 + s * (RB2 + s * (RB3 + s * (RB4 + s * (RB5 + s * RB6))))),
                1.0 + s
                    * (SB1 + s * (SB2 + s * (SB3 + s * (SB4 + s * (SB5 + s * (SB6 + s * SB7)))))),
            )
        };
        // a with its low 32 bits cleared, so that z * z is exact.
        let z = f64::from_bits(a.to_bits() & 0xffff_ffff_0000_0000);
        (-z * z - 0.5625).exp() * ((z - a) * (z + a) + r / big_s).exp() / a
    };
    if negative { 2.0 - upper } else { upper }
}

/// `ln(exp(a) + exp(b))` in NumPy's `logaddexp` order of operations (so that the range
/// likelihood matches a NumPy implementation to the last bits where it can).
fn log_add_exp(a: f64, b: f64) -> f64 {
    if a == b {
        return a + std::f64::consts::LN_2;
    }
    let d = a - b;
    if d > 0.0 {
        a + (-d).exp().ln_1p()
    } else if d <= 0.0 {
        b + d.exp().ln_1p()
    } else {
        d
    }
}

/// The beam model of a range sensor: a Gaussian of standard deviation `sigma` around the
/// expected range, mixed with a uniform floor of weight `outlier` over `[0, max_range]`; a
/// reading at the maximum range has the probability that the Gaussian reaches past
/// `max_range` (a censored Gaussian). All ranges are in the same unit.
///
/// For one beam, with `e = min(expected, max_range + 10 sigma)` (an expected range of `inf`
/// means nothing in range; past `max_range + 10 sigma` the censored mass is 1 to double
/// precision, so the clamp changes nothing but keeps the arithmetic finite):
///
/// ```text
/// l_hit  = ln N(z; e, sigma^2)                       (a reading short of the maximum)
/// l_max  = ln Phi((e - max_range) / sigma)           (a maximum-range reading)
/// ln p   = ln((1 - outlier) exp(l) + outlier / max_range)
/// ```
///
/// The floor keeps every reading possible (a wall the map misses, a reflection): no single
/// beam can rule a hypothesis out, and the log-likelihood is never `-inf` for `outlier > 0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RangeLikelihood {
    sigma: f64,
    outlier: f64,
    max_range: f64,
    /// `ln(sigma sqrt(2 pi))`.
    log_norm: f64,
    /// `ln(1 - outlier)`.
    log_keep: f64,
    /// `ln(outlier / max_range)`.
    log_floor: f64,
}

impl RangeLikelihood {
    /// The model with noise `sigma > 0`, outlier weight `0 <= outlier <= 1` and maximum range
    /// `max_range > 0`, all finite. Errors: `InvalidParameter`.
    pub fn new(sigma: f64, outlier: f64, max_range: f64) -> Result<Self> {
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(Error::InvalidParameter {
                name: "sigma",
                reason: format!("must be positive and finite, got {sigma}"),
            });
        }
        if !(0.0..=1.0).contains(&outlier) {
            return Err(Error::InvalidParameter {
                name: "outlier",
                reason: format!("must be in [0, 1], got {outlier}"),
            });
        }
        if !(max_range.is_finite() && max_range > 0.0) {
            return Err(Error::InvalidParameter {
                name: "max_range",
                reason: format!("must be positive and finite, got {max_range}"),
            });
        }
        Ok(RangeLikelihood {
            sigma,
            outlier,
            max_range,
            log_norm: (sigma * (2.0 * std::f64::consts::PI).sqrt()).ln(),
            log_keep: (-outlier).ln_1p(),
            log_floor: (outlier / max_range).ln(),
        })
    }

    /// The noise's standard deviation.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// The weight of the uniform floor.
    pub fn outlier(&self) -> f64 {
        self.outlier
    }

    /// The maximum range.
    pub fn max_range(&self) -> f64 {
        self.max_range
    }

    /// `ln p(z | expected)` of one beam: the reading `z`, whether it is the maximum-range
    /// reading (`at_max`; then `z` is not read), and the range the hypothesis expects
    /// (`inf`: nothing within range). NaN in gives NaN out.
    pub fn log_likelihood(&self, z: f64, at_max: bool, expected: f64) -> f64 {
        let s = self.sigma;
        let e = expected.min(self.max_range + 10.0 * s);
        let l = if at_max {
            ln_normal_cdf((e - self.max_range) / s)
        } else {
            let u = (z - e) / s;
            -0.5 * (u * u) - self.log_norm
        };
        log_add_exp(self.log_keep + l, self.log_floor)
    }

    /// The log-likelihood of the readings of several beams, the sum of
    /// [`log_likelihood`](Self::log_likelihood) over them (the beams' noise independent).
    /// Errors: slices of different lengths (`ShapeMismatch`).
    pub fn log_likelihood_beams(
        &self,
        z: &[f64],
        at_max: &[bool],
        expected: &[f64],
    ) -> Result<f64> {
        if z.len() != expected.len() || at_max.len() != expected.len() {
            return Err(Error::ShapeMismatch {
                what: "range readings",
                expected: expected.len(),
                found: if z.len() != expected.len() {
                    z.len()
                } else {
                    at_max.len()
                },
            });
        }
        Ok(z.iter()
            .zip(at_max)
            .zip(expected)
            .map(|((&z, &m), &e)| self.log_likelihood(z, m, e))
            .sum())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_normal_cdf_matches_reference_values_in_both_tails() {
        // Reference values to 17 digits from the Mills-ratio continued fraction in 60-digit
        // decimal arithmetic (SciPy's log_ndtr agrees with every one to 2e-16 relative).
        let cases = [
            (0.0, -std::f64::consts::LN_2),
            (1.0, -0.172753779023449866),
            (-1.0, -1.8410216450092635),
            (-5.0, -15.064998393988726),
            (-10.0, -53.231285150512471),
            (-19.5, -194.01696577749750),
            (-20.5, -214.06672896326380),
            (-30.0, -454.32124395634320),
            (-40.0, -804.60844201375379),
            (7.0, -1.2798125438866540e-12),
            (10.0, -7.6198530241605261e-24),
        ];
        for (x, want) in cases {
            let got = ln_normal_cdf(x);
            assert!(
                (got - want).abs() <= 1e-14 * want.abs().max(1e-300) + 1e-300,
                "ln Phi({x}) = {got}, want {want}"
            );
        }
        assert_eq!(ln_normal_cdf(f64::INFINITY), 0.0);
        assert_eq!(ln_normal_cdf(f64::NEG_INFINITY), f64::NEG_INFINITY);
        assert!(ln_normal_cdf(f64::NAN).is_nan());
        assert!(ln_normal_cdf(-1e150).is_finite());
    }

    #[test]
    fn ln_normal_cdf_is_continuous_at_its_region_boundaries_and_increasing() {
        for b in [-20.0f64, 0.0] {
            let (lo, hi) = (ln_normal_cdf(b - 1e-9), ln_normal_cdf(b + 1e-9));
            assert!(
                hi > lo && (hi - lo).abs() <= 1e-9 * (b.abs() + 1.0) * 2.0,
                "{b}"
            );
        }
        let mut last = f64::NEG_INFINITY;
        for k in 0..4000 {
            let x = -60.0 + 0.02 * f64::from(k);
            let v = ln_normal_cdf(x);
            assert!(v >= last && v <= 0.0, "{x}");
            last = v;
        }
    }

    #[test]
    fn erfc_matches_known_values() {
        let cases = [
            (0.0, 1.0),
            (0.5, 0.4795001221869535),
            (1.0, 0.157299207050285131),
            (2.0, 0.00467773498104726584),
            (5.0, 1.5374597944280349e-12),
            (-1.0, 1.8427007929497149),
            (20.0, 5.3958656116079010e-176),
        ];
        for (x, want) in cases {
            let got = erfc(x);
            assert!(
                (got - want).abs() <= 4.0 * f64::EPSILON * want,
                "erfc({x}) = {got}"
            );
        }
    }

    #[test]
    fn range_likelihood_matches_hand_computed_values() {
        let m = RangeLikelihood::new(0.1, 0.02, 5.0).unwrap();
        let floor = (0.02f64 / 5.0).ln();
        // A hit where it is expected: ln(0.98 / (0.1 sqrt(2 pi)) + 0.004).
        let peak = 0.98 / (0.1 * (2.0 * std::f64::consts::PI).sqrt()) + 0.004;
        assert!((m.log_likelihood(2.0, false, 2.0) - peak.ln()).abs() < 1e-14);
        // One sigma off: the Gaussian's density falls by exp(-1/2).
        let one = 0.98 * (-0.5f64).exp() / (0.1 * (2.0 * std::f64::consts::PI).sqrt()) + 0.004;
        assert!((m.log_likelihood(2.1, false, 2.0) - one.ln()).abs() < 1e-13);
        // Max range where the hypothesis expects a wall exactly at the maximum: half censored.
        assert!((m.log_likelihood(5.0, true, 5.0) - (0.98f64 * 0.5 + 0.004).ln()).abs() < 1e-14);
        // Max range where a wall is expected 2 sigma short of it: 0.98 Phi(-2) + 0.004.
        let phi_m2 = 0.022750131948179207;
        let want = (0.98 * phi_m2 + 0.004f64).ln();
        assert!((m.log_likelihood(0.0, true, 4.8) - want).abs() < 1e-13);
        // No hit expected: the censored mass is 1 to double precision.
        assert!((m.log_likelihood(5.0, true, f64::INFINITY) - 0.984f64.ln()).abs() < 1e-15);
        // A reading far from the expectation, or max range where a near wall is expected:
        // the floor alone (the Gaussian part underflows relative to it).
        assert!((m.log_likelihood(1.0, false, 4.0) - floor).abs() < 1e-15);
        assert!((m.log_likelihood(5.0, true, 1.0) - floor).abs() < 1e-15);
        assert!(m.log_likelihood(f64::NAN, false, 1.0).is_nan());
        // Without outliers the beam is the plain (censored) Gaussian.
        let pure = RangeLikelihood::new(0.5, 0.0, 5.0).unwrap();
        let u: f64 = (2.0 - 3.0) / 0.5;
        let want = -0.5 * u * u - (0.5 * (2.0 * std::f64::consts::PI).sqrt()).ln();
        assert!((pure.log_likelihood(2.0, false, 3.0) - want).abs() < 1e-14);
        assert!((pure.log_likelihood(5.0, true, 4.0) - ln_normal_cdf(-2.0)).abs() < 1e-14);
        // Far in the censored tail the log stays finite and exact (no log of an underflow).
        assert!((pure.log_likelihood(5.0, true, 0.0) - ln_normal_cdf(-10.0)).abs() < 1e-12);
    }

    #[test]
    fn range_likelihood_sums_beams_and_rejects_bad_input() {
        let m = RangeLikelihood::new(0.1, 0.02, 5.0).unwrap();
        let (z, at, e) = (
            [1.0, 5.0, 2.5],
            [false, true, false],
            [1.05, 4.9, f64::INFINITY],
        );
        let sum: f64 = (0..3).map(|i| m.log_likelihood(z[i], at[i], e[i])).sum();
        assert_eq!(m.log_likelihood_beams(&z, &at, &e).unwrap(), sum);
        assert!(m.log_likelihood_beams(&z[..2], &at, &e).is_err());
        assert!(m.log_likelihood_beams(&z, &at[..1], &e).is_err());
        for (s, o, r) in [
            (0.0, 0.02, 5.0),
            (f64::NAN, 0.02, 5.0),
            (0.1, -0.1, 5.0),
            (0.1, 1.5, 5.0),
            (0.1, f64::NAN, 5.0),
            (0.1, 0.02, 0.0),
            (0.1, 0.02, f64::INFINITY),
        ] {
            assert!(
                matches!(
                    RangeLikelihood::new(s, o, r),
                    Err(Error::InvalidParameter { .. })
                ),
                "{s} {o} {r}"
            );
        }
    }
}
