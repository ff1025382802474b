//! Log-space helpers: the one log-sum-exp of the library, and entropy.
//!
//! Weights, likelihoods and evidence are carried as natural logarithms wherever products of
//! many small numbers occur. `-inf` stands for probability zero.

/// `ln(sum(exp(x)))`, computed without overflow or underflow.
///
/// Returns `-inf` for an empty slice or when every term is `-inf`, and NaN if any term is NaN.
pub fn log_sum_exp(values: &[f64]) -> f64 {
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if values.iter().any(|v| v.is_nan()) {
        return f64::NAN;
    }
    if max == f64::NEG_INFINITY {
        return f64::NEG_INFINITY;
    }
    if max == f64::INFINITY {
        return f64::INFINITY;
    }
    let s: f64 = values.iter().map(|v| (v - max).exp()).sum();
    max + s.ln()
}

/// `ln(exp(a) + exp(b))`.
pub fn log_add_exp(a: f64, b: f64) -> f64 {
    let (hi, lo) = if a >= b { (a, b) } else { (b, a) };
    if lo == f64::NEG_INFINITY {
        return hi;
    }
    hi + (lo - hi).exp().ln_1p()
}

/// Normalises log-weights in place so that their exponentials sum to 1, returning the log of
/// the normaliser, or `None` (weights untouched) if every weight is `-inf` or any is NaN/`+inf`.
pub fn normalize_log_weights(log_weights: &mut [f64]) -> Option<f64> {
    let z = log_sum_exp(log_weights);
    if !z.is_finite() {
        return None;
    }
    log_weights.iter_mut().for_each(|w| *w -= z);
    Some(z)
}

/// Bayes' rule over a mass vector with log-likelihoods: `out[i] = mass[i] * exp(l(i) - max)`,
/// where `max` is the largest `l(i)` over the cells with mass. Returns `(sum of out, max)`, so
/// the log of the normaliser is `max + ln(sum)`.
///
/// `-inf` marks an impossible cell. Errors: `out` not as long as `mass` (`ShapeMismatch`), NaN
/// or `+inf` (`InvalidLikelihood`, naming the index), or no cell with mass possible
/// (`ZeroEvidence`); `out` is scratch either way.
pub fn weigh_by_log_likelihood(
    mass: &[f64],
    out: &mut [f64],
    log_likelihood: impl Fn(usize) -> f64,
) -> crate::Result<(f64, f64)> {
    check_len("output", mass.len(), out.len())?;
    for (i, o) in out.iter_mut().enumerate() {
        *o = log_likelihood(i);
    }
    weigh_logs_in_place(mass, out)
}

/// [`weigh_by_log_likelihood`] with the log-likelihoods already in `logs`: overwrites them with
/// `mass[i] * exp(logs[i] - shift)` and returns `(sum, shift)`. On error `logs` is scratch.
///
/// The shift is the largest log-likelihood over the entries with mass, unless some product
/// `mass[i] * exp(logs[i] - max)` falls below the normal range (a tiny mass times a small
/// factor): then it is the log of the largest product, so that every product whose share of
/// the sum is representable keeps full precision.
pub fn weigh_logs_in_place(mass: &[f64], logs: &mut [f64]) -> crate::Result<(f64, f64)> {
    let max = max_log_likelihood(mass, logs)?;
    let mut z = 0.0;
    let mut lost = false;
    for (o, &p) in logs.iter_mut().zip(mass) {
        let v = if p == 0.0 { 0.0 } else { p * (*o - max).exp() };
        if v < f64::MIN_POSITIVE && p > 0.0 && *o > f64::NEG_INFINITY {
            // Kept as the product's logarithm, below ln(MIN_POSITIVE) < 0, so it cannot be
            // mistaken for a product (which is never negative).
            *o = p.ln() + (*o - max);
            lost = true;
        } else {
            *o = v;
            z += v;
        }
    }
    if !lost {
        return Ok((z, max));
    }
    // Shift everything by the largest product, found among both kinds of entries.
    let log_of = |o: f64| if o < 0.0 { o } else { o.ln() };
    let c = logs
        .iter()
        .map(|&o| log_of(o))
        .fold(f64::NEG_INFINITY, f64::max);
    let mut z = 0.0;
    for o in logs.iter_mut() {
        *o = (log_of(*o) - c).exp();
        z += *o;
    }
    Ok((z, max + c))
}

/// `ShapeMismatch` unless `found == expected`.
pub(crate) fn check_len(what: &'static str, expected: usize, found: usize) -> crate::Result<()> {
    if found == expected {
        Ok(())
    } else {
        Err(crate::Error::ShapeMismatch {
            what,
            expected,
            found,
        })
    }
}

/// The shift for exponentiating log-likelihoods `logs[i]` against masses (or weights)
/// `mass[i]`: the largest log-likelihood over the entries with mass. `-inf` marks an
/// impossible entry. Errors: `logs` not as long as `mass` (`ShapeMismatch`), NaN or `+inf`
/// (`InvalidLikelihood`, naming the first index), or no entry with mass possible
/// (`ZeroEvidence`).
pub fn max_log_likelihood(mass: &[f64], logs: &[f64]) -> crate::Result<f64> {
    check_len("log-likelihood", mass.len(), logs.len())?;
    let mut max = f64::NEG_INFINITY;
    for (i, (&l, &p)) in logs.iter().zip(mass).enumerate() {
        if l.is_nan() || l == f64::INFINITY {
            return Err(crate::Error::InvalidLikelihood { index: i, value: l });
        }
        if p > 0.0 && l > max {
            max = l;
        }
    }
    if max == f64::NEG_INFINITY {
        return Err(crate::Error::ZeroEvidence {
            during: crate::EvidenceSource::Measurement,
        });
    }
    Ok(max)
}

/// Whether the product `v = p * l` of a mass `p` and a likelihood `l` (both non-negative) lost
/// precision: it is positive in exact arithmetic but below the normal range of `f64`.
#[inline(always)]
pub fn product_lost(v: f64, p: f64, l: f64) -> bool {
    (v < f64::MIN_POSITIVE) & (p > 0.0) & (l > 0.0)
}

/// Bayes' rule over a mass vector with a linear likelihood per cell:
/// `out[i] = mass[i] * likelihood[i] * exp(-log_scale)`. Returns `(sum of out, log_scale)`, so
/// the log of the normaliser is `log_scale + ln(sum)`.
///
/// `log_scale` is 0 unless some product of a positive mass and a positive likelihood falls
/// below the normal range of `f64` (tiny likelihoods, say `1e-310`, or tiny masses), or the
/// sum overflows: then the products are formed in log space
/// ([`weigh_logs_in_place`]), so any finite positive evidence gives the exact posterior.
///
/// Errors: `likelihood` or `out` not as long as `mass` (`ShapeMismatch`), a likelihood that is
/// negative, NaN or infinite (`InvalidLikelihood`, naming the first such index), or a
/// likelihood of zero at every cell with mass (`ZeroEvidence`); `out` is scratch either way.
pub fn weigh_by_likelihood(
    mass: &[f64],
    out: &mut [f64],
    likelihood: &[f64],
) -> crate::Result<(f64, f64)> {
    check_len("likelihood", mass.len(), likelihood.len())?;
    check_len("output", mass.len(), out.len())?;
    // No branch per cell: validity and underflow are collected per lane as flags, and the sum
    // runs in four independent chains, so the loop vectorises.
    let (mut s, mut bad, mut lost) = ([0.0; 4], [0u64; 4], [0u64; 4]);
    let mut outs = out.chunks_exact_mut(4);
    let mut masses = mass.chunks_exact(4);
    let mut ls = likelihood.chunks_exact(4);
    for ((o, p), l) in outs.by_ref().zip(masses.by_ref()).zip(ls.by_ref()) {
        for j in 0..4 {
            let v = p[j] * l[j];
            bad[j] |= u64::from(!(0.0..=f64::MAX).contains(&l[j]));
            lost[j] |= u64::from(product_lost(v, p[j], l[j]));
            o[j] = v;
            s[j] += v;
        }
    }
    for ((o, &p), &l) in outs
        .into_remainder()
        .iter_mut()
        .zip(masses.remainder())
        .zip(ls.remainder())
    {
        let v = p * l;
        bad[0] |= u64::from(!(0.0..=f64::MAX).contains(&l));
        lost[0] |= u64::from(product_lost(v, p, l));
        *o = v;
        s[0] += v;
    }
    let (ok, lost) = (bad == [0; 4], lost != [0; 4]);
    if !ok {
        let index = likelihood
            .iter()
            .position(|l| !(l.is_finite() && *l >= 0.0))
            .unwrap_or_default(); // `ok` is false only where such a likelihood exists
        return Err(crate::Error::InvalidLikelihood {
            index,
            value: likelihood[index],
        });
    }
    let z = (s[0] + s[1]) + (s[2] + s[3]);
    if !lost && z > 0.0 && z.is_finite() {
        return Ok((z, 0.0));
    }
    for (o, &l) in out.iter_mut().zip(likelihood) {
        *o = l.ln();
    }
    weigh_logs_in_place(mass, out)
}

/// Divides `values` by their normaliser `z` (finite and positive): by one multiplication with
/// `1 / z` when that is finite, else by a division per value, so a subnormal `z` still gives
/// the exact quotients. Quotients below the normal range of `f64` become zero
/// ([`flush_subnormal`]): a normalised belief holds no subnormal numbers.
pub fn divide_by_normaliser(values: &mut [f64], z: f64) {
    let inv = 1.0 / z;
    if inv.is_finite() {
        values
            .iter_mut()
            .for_each(|v| *v = flush_subnormal(*v * inv));
    } else {
        values.iter_mut().for_each(|v| *v = flush_subnormal(*v / z));
    }
}

/// `v`, or zero if `v` is below the normal range of `f64` (`f64::MIN_POSITIVE`, about
/// `2.2e-308`).
///
/// Every backend flushes the normalised masses (or weights) of its belief this way: a mass
/// that small holds fewer digits than the others, and carried on it could later dominate the
/// belief with a large relative error. A belief is therefore exact up to rounding, with
/// masses below `f64::MIN_POSITIVE` of the total treated as zero.
#[inline(always)]
pub fn flush_subnormal(v: f64) -> f64 {
    if v < f64::MIN_POSITIVE { 0.0 } else { v }
}

/// Shannon entropy in nats of a probability vector (terms with `p == 0` contribute 0).
pub fn entropy(p: &[f64]) -> f64 {
    let h = -p
        .iter()
        .filter(|&&p| p > 0.0)
        .map(|&p| p * p.ln())
        .sum::<f64>();
    // A point mass whose value rounds to just above 1 would give -0.0 or -1e-17.
    h.max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_sum_exp_is_stable() {
        // ln(e^1000 + e^1000) = 1000 + ln 2, where the naive sum overflows.
        assert!((log_sum_exp(&[1000.0, 1000.0]) - (1000.0 + 2f64.ln())).abs() < 1e-12);
        // ln(e^-1000 * 3) = -1000 + ln 3, where the naive sum underflows to ln 0.
        let v = log_sum_exp(&[-1000.0; 3]);
        assert!((v - (-1000.0 + 3f64.ln())).abs() < 1e-12);
        assert_eq!(log_sum_exp(&[]), f64::NEG_INFINITY);
        assert_eq!(log_sum_exp(&[f64::NEG_INFINITY; 2]), f64::NEG_INFINITY);
        assert!(log_sum_exp(&[0.0, f64::NAN]).is_nan());
        assert!((log_add_exp(0.0, 0.0) - 2f64.ln()).abs() < 1e-15);
        assert_eq!(log_add_exp(f64::NEG_INFINITY, -3.0), -3.0);
    }

    #[test]
    fn normalise_and_entropy() {
        let mut w = [0.0, 0.0, f64::NEG_INFINITY, 0.0];
        let z = normalize_log_weights(&mut w).unwrap();
        assert!((z - 3f64.ln()).abs() < 1e-15);
        assert!((w[0].exp() - 1.0 / 3.0).abs() < 1e-15);
        let mut dead = [f64::NEG_INFINITY; 3];
        assert_eq!(normalize_log_weights(&mut dead), None);
        assert!((entropy(&[0.5, 0.5, 0.0]) - 2f64.ln()).abs() < 1e-15);
        assert_eq!(entropy(&[1.0, 0.0]), 0.0);
    }
    #[test]
    fn lengths_are_checked() {
        let mass = [0.5, 0.5];
        let mut short = [0.0; 1];
        let mut long = [0.0; 3];
        let shape =
            |r: crate::Result<(f64, f64)>| matches!(r, Err(crate::Error::ShapeMismatch { .. }));
        assert!(shape(weigh_by_likelihood(&mass, &mut short, &[1.0, 1.0])));
        assert!(shape(weigh_by_likelihood(&mass, &mut long, &[1.0, 1.0])));
        assert!(shape(weigh_by_likelihood(&mass, &mut [0.0; 2], &[1.0])));
        assert!(shape(weigh_by_log_likelihood(&mass, &mut short, |_| 0.0)));
        assert!(shape(weigh_by_log_likelihood(&mass, &mut long, |_| 0.0)));
        assert!(shape(weigh_logs_in_place(&mass, &mut long)));
        assert!(max_log_likelihood(&mass, &[0.0]).is_err());
        assert_eq!(
            weigh_by_log_likelihood(&mass, &mut [0.0; 2], |i| i as f64).unwrap(),
            (0.5 * (-1f64).exp() + 0.5, 1.0)
        );
    }

    #[test]
    fn tiny_likelihoods_keep_the_exact_posterior() {
        let mass = [0.25, 0.75, 0.0];
        let mut out = [0.0; 3];
        // 1e-310 is subnormal: the plain products lose digits, and 1 / sum overflows.
        let (z, scale) = weigh_by_likelihood(&mass, &mut out, &[1e-310, 2e-310, 1.0]).unwrap();
        let ln_z = scale + z.ln();
        let exact = 1.75f64.ln() + 1e-310f64.ln();
        assert!((ln_z - exact).abs() < 1e-12 * exact.abs());
        divide_by_normaliser(&mut out, z);
        assert!((out[0] - 1.0 / 7.0).abs() < 1e-12 && (out[1] - 6.0 / 7.0).abs() < 1e-12);
        assert_eq!(out[2], 0.0);
        // Products that underflow to zero are recovered too.
        let (z, scale) =
            weigh_by_likelihood(&[0.5, 0.5], &mut [0.0; 2], &[1e-200, 1e-200]).unwrap();
        assert!((scale + z.ln() - 1e-200f64.ln()).abs() < 1e-12 * 460.0);
        // A true contradiction is still no evidence.
        assert!(matches!(
            weigh_by_likelihood(&mass, &mut out, &[0.0, 0.0, 1.0]),
            Err(crate::Error::ZeroEvidence { .. })
        ));
        let mut v = [5e-324, 0.0];
        divide_by_normaliser(&mut v, 5e-324);
        assert_eq!(v, [1.0, 0.0]);
        // Quotients below the normal range are flushed; the smallest normal is kept.
        let mut v = [1e-300, 1.0, f64::MIN_POSITIVE];
        divide_by_normaliser(&mut v, 1e10);
        assert_eq!(v, [0.0, 1e-10, 0.0]);
        let mut v = [f64::MIN_POSITIVE, 1.0];
        divide_by_normaliser(&mut v, 1.0);
        assert_eq!(v, [f64::MIN_POSITIVE, 1.0]);
    }
}
