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
/// `-inf` marks an impossible cell. Errors: NaN or `+inf` (`InvalidLikelihood`, naming the
/// index), or no cell with mass possible (`ZeroEvidence`); `out` is scratch either way.
pub fn weigh_by_log_likelihood(
    mass: &[f64],
    out: &mut [f64],
    log_likelihood: impl Fn(usize) -> f64,
) -> crate::Result<(f64, f64)> {
    for (i, o) in out.iter_mut().enumerate().take(mass.len()) {
        *o = log_likelihood(i);
    }
    weigh_logs_in_place(mass, out)
}

/// [`weigh_by_log_likelihood`] with the log-likelihoods already in `logs`: overwrites them with
/// `mass[i] * exp(logs[i] - max)` and returns `(sum, max)`. On error `logs` is scratch.
pub fn weigh_logs_in_place(mass: &[f64], logs: &mut [f64]) -> crate::Result<(f64, f64)> {
    let max = max_log_likelihood(mass, logs)?;
    let mut z = 0.0;
    for (o, &p) in logs.iter_mut().zip(mass) {
        *o = if p == 0.0 { 0.0 } else { p * (*o - max).exp() };
        z += *o;
    }
    Ok((z, max))
}

/// The shift for exponentiating log-likelihoods `logs[i]` against masses (or weights)
/// `mass[i]`: the largest log-likelihood over the entries with mass. `-inf` marks an
/// impossible entry. Errors: NaN or `+inf` (`InvalidLikelihood`, naming the first index), or
/// no entry with mass possible (`ZeroEvidence`).
pub fn max_log_likelihood(mass: &[f64], logs: &[f64]) -> crate::Result<f64> {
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

/// Bayes' rule over a mass vector with a linear likelihood per cell:
/// `out[i] = mass[i] * likelihood[i]`. Returns the sum of `out` (the normaliser).
///
/// Errors: a length that is not the mass's (`ShapeMismatch`), or a likelihood that is negative,
/// NaN or infinite (`InvalidLikelihood`, naming the index); `out` is scratch either way.
pub fn weigh_by_likelihood(
    mass: &[f64],
    out: &mut [f64],
    likelihood: &[f64],
) -> crate::Result<f64> {
    if likelihood.len() != mass.len() {
        return Err(crate::Error::ShapeMismatch {
            what: "likelihood",
            expected: mass.len(),
            found: likelihood.len(),
        });
    }
    let mut z = 0.0;
    for (i, ((o, &p), &l)) in out.iter_mut().zip(mass).zip(likelihood).enumerate() {
        if !(l.is_finite() && l >= 0.0) {
            return Err(crate::Error::InvalidLikelihood { index: i, value: l });
        }
        *o = p * l;
        z += *o;
    }
    Ok(z)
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
}
