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

/// Bayes' rule with a log-likelihood per cell computed ahead: copies `logs` into `scratch` and
/// weighs `mass` by them as [`weigh_logs_in_place`] does (the slice form of a filter's
/// `update_log_likelihood`). `logs` not as long as `mass` is `ShapeMismatch`, with `scratch`
/// untouched.
pub fn weigh_log_slice(
    mass: &[f64],
    logs: &[f64],
    scratch: &mut [f64],
) -> crate::Result<(f64, f64)> {
    check_len("log-likelihood", mass.len(), logs.len())?;
    scratch.copy_from_slice(logs);
    weigh_logs_in_place(mass, scratch)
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
    let (z, smallest, _) = weigh_linear(mass, out, likelihood);
    if smallest < 0.0 || !z.is_finite() {
        check_likelihoods(likelihood)?;
    } else if z > 0.0 && !any_product_lost(mass, likelihood, out) {
        return Ok((z, 0.0));
    }
    weigh_in_log_space(mass, out, likelihood)
}

/// Bayes' rule over a mass vector with a linear likelihood per cell, normalised:
/// `out[i] = mass[i] * likelihood[i] / Z`, returning `ln Z`. The same posterior as
/// [`weigh_by_likelihood`] followed by [`divide_by_normaliser`], with the same errors and the
/// same exactness for tiny likelihoods, in two passes over the cells (products and their sum,
/// then the scaling); this is the per-reading path of the grid filters.
///
/// The check for products that lost precision rides on the first pass: a positive product
/// below the normal range is a subnormal number, caught by the smallest positive product, and
/// one that underflowed to zero would normalise below the normal range unless `Z` is tiny,
/// which is then checked cell by cell.
pub fn bayes_rule(mass: &[f64], out: &mut [f64], likelihood: &[f64]) -> crate::Result<f64> {
    check_len("likelihood", mass.len(), likelihood.len())?;
    check_len("output", mass.len(), out.len())?;
    let (z, smallest, smallest_product) = weigh_linear(mass, out, likelihood);
    if smallest < 0.0 || !z.is_finite() {
        check_likelihoods(likelihood)?;
    } else if smallest_product >= f64::MIN_POSITIVE
        && (z > TINY_SUM || (z > 0.0 && !any_product_lost(mass, likelihood, out)))
    {
        divide_by_normaliser(out, z);
        return Ok(z.ln());
    }
    let (z, log_scale) = weigh_in_log_space(mass, out, likelihood)?;
    divide_by_normaliser(out, z);
    Ok(log_scale + z.ln())
}

/// Below this sum a product that underflowed to zero (below `2^-1075`) could have a
/// normalised share in the normal range (`2^-1075 / 2^-53 = 2^-1022`).
const TINY_SUM: f64 = 1.0 / (1u64 << 53) as f64;

/// `InvalidLikelihood` naming the first likelihood that is negative, NaN or infinite.
fn check_likelihoods(likelihood: &[f64]) -> crate::Result<()> {
    match likelihood
        .iter()
        .position(|l| !(l.is_finite() && *l >= 0.0))
    {
        Some(index) => Err(crate::Error::InvalidLikelihood {
            index,
            value: likelihood[index],
        }),
        None => Ok(()),
    }
}

/// The products `mass[i] * likelihood[i]` formed in log space ([`weigh_logs_in_place`]).
fn weigh_in_log_space(
    mass: &[f64],
    out: &mut [f64],
    likelihood: &[f64],
) -> crate::Result<(f64, f64)> {
    for (o, &l) in out.iter_mut().zip(likelihood) {
        *o = l.ln();
    }
    weigh_logs_in_place(mass, out)
}

/// Whether some product `out[i] = mass[i] * likelihood[i]` of a positive mass and a positive
/// likelihood fell below the normal range ([`product_lost`]).
fn any_product_lost(mass: &[f64], likelihood: &[f64], out: &[f64]) -> bool {
    let mut lost = false;
    for ((&v, &p), &l) in out.iter().zip(mass).zip(likelihood) {
        lost |= product_lost(v, p, l);
    }
    lost
}

/// `out[i] = mass[i] * likelihood[i]` (equal lengths), returning the sum of `out`, the
/// smallest likelihood and the smallest positive product. A negative smallest likelihood, or a
/// sum that is not finite, flags a likelihood that may be negative, NaN or infinite
/// (`0 * NaN` and `0 * inf` are NaN).
///
/// In [`LANES`] running lanes (the products, their sum and the minima), combined in a fixed
/// order, so every target gives the same bits; dispatched to the CPU's widest vectors. The minima are comparisons, not `f64::min`, so that each is one
/// vector instruction (a NaN may pass them; the sum catches it).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx512dq", "x86_64+avx2+fma",))]
fn weigh_linear(mass: &[f64], out: &mut [f64], likelihood: &[f64]) -> (f64, f64, f64) {
    let inf = f64::INFINITY;
    let (mut s, mut m, mut q) = ([0.0; LANES], [inf; LANES], [inf; LANES]);
    let (oc, o_tail) = out.as_chunks_mut::<LANES>();
    let (pc, p_tail) = mass.as_chunks::<LANES>();
    let (lc, l_tail) = likelihood.as_chunks::<LANES>();
    for ((o, p), l) in oc.iter_mut().zip(pc).zip(lc) {
        for k in 0..LANES {
            let v = p[k] * l[k];
            o[k] = v;
            s[k] += v;
            m[k] = if l[k] < m[k] { l[k] } else { m[k] };
            let positive = if v > 0.0 { v } else { inf };
            q[k] = if positive < q[k] { positive } else { q[k] };
        }
    }
    let tail = o_tail.iter_mut().zip(p_tail).zip(l_tail);
    for (k, ((o, &p), &l)) in tail.enumerate() {
        let v = p * l;
        *o = v;
        s[k] += v;
        m[k] = if l < m[k] { l } else { m[k] };
        q[k] = if v > 0.0 && v < q[k] { v } else { q[k] };
    }
    let mut half = LANES / 2;
    while half > 0 {
        for k in 0..half {
            s[k] += s[k + half];
            m[k] = m[k].min(m[k + half]);
            q[k] = q[k].min(q[k + half]);
        }
        half /= 2;
    }
    (s[0], m[0], q[0])
}

/// Divides `values` by their normaliser `z` (finite and positive): by one multiplication with
/// `1 / z` when that is finite, else by a division per value, so a subnormal `z` still gives
/// the exact quotients. Quotients below the normal range of `f64` become zero
/// ([`flush_subnormal`]): a normalised belief holds no subnormal numbers.
// Dispatched to the CPU's widest vectors: the same operations, so the same bits everywhere.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx512dq", "x86_64+avx2+fma",))]
pub fn divide_by_normaliser(values: &mut [f64], z: f64) {
    let inv = 1.0 / z;
    if inv.is_finite() {
        for v in values.iter_mut() {
            *v = flush_subnormal(*v * inv);
        }
    } else {
        for v in values.iter_mut() {
            *v = flush_subnormal(*v / z);
        }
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

/// Shannon entropy in nats of a probability vector (terms with `p == 0` contribute 0, and so
/// do subnormal `p`, whose terms are below `1e-305`).
///
/// The terms `p ln p` are formed a block at a time with fdlibm's logarithm (within an ulp of
/// `f64::ln`) in a loop the compiler vectorises, at the widest vectors the CPU has (runtime
/// dispatch), and summed in [`LANES`] running sums combined in a fixed order
/// ([`add_to_lanes`]): the same bits on every target.
pub fn entropy(p: &[f64]) -> f64 {
    // A point mass whose value rounds to just above 1 would give -0.0 or -1e-17.
    (-sum_p_ln_p(p)).max(0.0)
}

/// The number of running sums of [`add_to_lanes`]: a few vectors of them at any width, so no
/// long chain of dependent additions.
pub const LANES: usize = 32;

/// Adds `xs` to the running sums `s`, element `k` of every run of [`LANES`] to `s[k]`: a sum
/// whose order does not depend on the vector width. Inlined, so that it vectorises at the
/// width of the (dispatched) caller.
#[inline(always)]
pub fn add_to_lanes(s: &mut [f64; LANES], xs: &[f64]) {
    let (chunks, tail) = xs.as_chunks::<LANES>();
    for c in chunks {
        for k in 0..LANES {
            s[k] += c[k];
        }
    }
    for (k, &x) in tail.iter().enumerate() {
        s[k] += x;
    }
}

/// The total of running sums ([`add_to_lanes`]), combined pairwise in a fixed order.
#[inline(always)]
pub fn sum_of_lanes(mut s: [f64; LANES]) -> f64 {
    let mut half = LANES / 2;
    while half > 0 {
        for k in 0..half {
            s[k] += s[k + half];
        }
        half /= 2;
    }
    s[0]
}

/// `sum p ln p` over the normal `p` ([`entropy`]).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx512dq", "x86_64+avx2+fma",))]
fn sum_p_ln_p(p: &[f64]) -> f64 {
    const BLOCK: usize = 8 * LANES;
    let mut terms = [0.0; BLOCK];
    let mut s = [0.0; LANES];
    for block in p.chunks(BLOCK) {
        let t = &mut terms[..block.len()];
        for (t, &v) in t.iter_mut().zip(block) {
            // ln(0) is -inf and 0 * -inf NaN: masses out of the normal range are replaced by 1
            // (ln 1 = 0), and their terms by 0.
            let kept = v >= f64::MIN_POSITIVE;
            let l = ln_normal(if kept { v } else { 1.0 });
            *t = if kept { v * l } else { 0.0 };
        }
        add_to_lanes(&mut s, t);
    }
    sum_of_lanes(s)
}

/// The natural logarithm of a positive normal number (finite, at least `f64::MIN_POSITIVE`),
/// as in fdlibm's `e_log.c`: `x = 2^k (1 + f)` with `1 + f` in `[sqrt(2)/2, sqrt(2))`,
/// `ln(1 + f) = 2s + s R(s^2)` for `s = f / (2 + f)` and a minimax polynomial `R`, and `k ln 2`
/// in two parts. Error below 1 ulp. Branch-free, so that a loop over it vectorises.
#[inline(always)]
fn ln_normal(x: f64) -> f64 {
    const LG: [f64; 7] = [
        6.666_666_666_666_735e-1,
        3.999_999_999_940_942e-1,
        2.857_142_874_366_239e-1,
        2.222_219_843_214_978_4e-1,
        1.818_357_216_161_805e-1,
        1.531_383_769_920_937_3e-1,
        1.479_819_860_511_658_6e-1,
    ];
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    const TWO_52: f64 = 4_503_599_627_370_496.0;
    let bits = x.to_bits();
    // The biased exponent as a double: its bits under those of 2^52, minus 2^52 and the bias.
    let k = f64::from_bits((bits >> 52) | TWO_52.to_bits()) - (TWO_52 + 1023.0);
    let m = f64::from_bits((bits & ((1 << 52) - 1)) | 1f64.to_bits());
    let big = m > std::f64::consts::SQRT_2;
    let m = if big { m * 0.5 } else { m };
    let k = if big { k + 1.0 } else { k };
    let f = m - 1.0;
    let hfsq = 0.5 * f * f;
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG[1] + w * (LG[3] + w * LG[5]));
    let t2 = z * (LG[0] + w * (LG[2] + w * (LG[4] + w * LG[6])));
    let r = t2 + t1;
    k * LN2_HI - ((hfsq - (s * (hfsq + r) + k * LN2_LO)) - f)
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
    fn vectorised_ln_is_within_an_ulp() {
        let mut worst = 0.0f64;
        let mut x = f64::MIN_POSITIVE;
        // Every binade from the smallest normal to 2^1023, at irregular points within each.
        while x < f64::MAX / 3.0 {
            for t in [
                1.0,
                1.0 + 1e-15,
                1.1,
                1.3,
                1.414,
                std::f64::consts::SQRT_2,
                1.5,
                1.9,
                1.999_999,
            ] {
                let v = x * t;
                let got = ln_normal(v);
                let exact = v.ln();
                let ulp = f64::EPSILON * exact.abs().max(f64::MIN_POSITIVE);
                worst = worst.max((got - exact).abs() / ulp);
            }
            x *= 2.0;
        }
        assert_eq!(ln_normal(1.0), 0.0);
        assert!(worst <= 1.0, "worst error {worst} ulp");
    }

    #[test]
    fn entropy_matches_the_scalar_sum() {
        // Masses over many decades, zeros among them, and a length that leaves a tail.
        let mut p: Vec<f64> = (0..1003)
            .map(|i| match i % 7 {
                0 => 0.0,
                k => (-(i as f64) * 0.7 / k as f64).exp(),
            })
            .collect();
        p.push(f64::MIN_POSITIVE);
        let z: f64 = p.iter().sum();
        p.iter_mut().for_each(|v| *v /= z);
        let exact: f64 = -p
            .iter()
            .filter(|&&v| v > 0.0)
            .map(|&v| v * v.ln())
            .sum::<f64>();
        let h = entropy(&p);
        assert!((h - exact).abs() <= 1e-13 * exact, "{h} vs {exact}");
        let n = 1000;
        let uniform = vec![1.0 / n as f64; n];
        assert!((entropy(&uniform) - (n as f64).ln()).abs() < 1e-12);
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
