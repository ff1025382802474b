//! Statistics of a policy study (thesis, section 3.6): the mean and variance of the distance
//! to the goal, one-way analysis of variance (tables 3.3-3.4), Welch's two-sample t-test (two
//! policies compared without assuming equal variances) and the risk factor of a trajectory
//! (table 3.1).
//!
//! ```
//! use haptic_sim::study::{one_way_anova, welch_t_test, Summary};
//!
//! let greedy = [1.4, 1.6, 1.5, 1.7];
//! let gmm = [1.0, 0.9, 1.1, 1.0];
//! let s = Summary::of(&greedy)?;
//! assert!((s.mean - 1.55).abs() < 1e-12 && s.runs == 4);
//! let a = one_way_anova(&[&greedy, &gmm])?;
//! assert!(a.p < 1e-3 && a.f > 30.0); // clearly different
//! let w = welch_t_test(&greedy, &gmm)?;
//! assert!(w.t > 0.0 && w.p < 1e-3); // the greedy runs end farther from the goal
//! # Ok::<(), haptic_sim::Error>(())
//! ```

use crate::{Error, Result};
use statrs::distribution::{ContinuousCDF, FisherSnedecor, StudentsT};

/// The mean and the unbiased sample variance of a set of runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Summary {
    /// The mean.
    pub mean: f64,
    /// The sample variance (divided by `runs - 1`; 0 for one run).
    pub var: f64,
    /// The number of runs.
    pub runs: usize,
}

impl Summary {
    /// The summary of finite values (at least one).
    pub fn of(values: &[f64]) -> Result<Self> {
        check_values("a summary", values)?;
        let n = values.len();
        let mean = values.iter().sum::<f64>() / n as f64;
        let ss: f64 = values.iter().map(|v| (v - mean).powi(2)).sum();
        let var = if n > 1 { ss / (n - 1) as f64 } else { 0.0 };
        Ok(Summary { mean, var, runs: n })
    }
}

fn check_values(what: &'static str, values: &[f64]) -> Result<()> {
    if values.is_empty() {
        return Err(Error::InvalidData {
            what,
            reason: "no values".into(),
        });
    }
    if let Some(v) = values.iter().find(|v| !v.is_finite()) {
        return Err(Error::InvalidData {
            what,
            reason: format!("values must be finite, got {v}"),
        });
    }
    Ok(())
}

/// The result of a one-way analysis of variance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Anova {
    /// The F statistic: the between-group mean square over the within-group mean square.
    pub f: f64,
    /// The p-value: the probability of an F at least this large if every group had the same
    /// mean (the survival function of the F distribution with `(df_between, df_within)`
    /// degrees of freedom).
    pub p: f64,
    /// Degrees of freedom between groups, `k - 1`.
    pub df_between: usize,
    /// Degrees of freedom within groups, `n - k`.
    pub df_within: usize,
}

/// One-way ANOVA of `k >= 2` groups of finite values, with more values than groups in all.
/// Groups that vary not at all within themselves but differ between them give `F = inf`,
/// `p = 0`; groups that are all identical are an error (the test has no answer).
pub fn one_way_anova(groups: &[&[f64]]) -> Result<Anova> {
    let k = groups.len();
    if k < 2 {
        return Err(Error::InvalidData {
            what: "ANOVA",
            reason: format!("needs at least two groups, got {k}"),
        });
    }
    for g in groups {
        check_values("ANOVA", g)?;
    }
    let n: usize = groups.iter().map(|g| g.len()).sum();
    if n <= k {
        return Err(Error::InvalidData {
            what: "ANOVA",
            reason: format!("needs more values ({n}) than groups ({k})"),
        });
    }
    let grand = groups.iter().flat_map(|g| g.iter()).sum::<f64>() / n as f64;
    let (mut ssb, mut ssw) = (0.0, 0.0);
    for g in groups {
        let m = g.iter().sum::<f64>() / g.len() as f64;
        ssb += g.len() as f64 * (m - grand).powi(2);
        ssw += g.iter().map(|v| (v - m).powi(2)).sum::<f64>();
    }
    let (df_between, df_within) = (k - 1, n - k);
    let msb = ssb / df_between as f64;
    let msw = ssw / df_within as f64;
    // Degenerate when the spread is at the rounding level of the values themselves.
    let scale = groups
        .iter()
        .flat_map(|g| g.iter())
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(f64::MIN_POSITIVE);
    let noise = (1e-12 * scale).powi(2);
    if msw <= noise {
        if msb <= noise {
            return Err(Error::InvalidData {
                what: "ANOVA",
                reason: "every value is the same: the test is undefined".into(),
            });
        }
        return Ok(Anova {
            f: f64::INFINITY,
            p: 0.0,
            df_between,
            df_within,
        });
    }
    let f = msb / msw;
    if !f.is_finite() {
        return Err(Error::InvalidData {
            what: "ANOVA",
            reason: format!("the values are too large for the sums of squares (F = {f})"),
        });
    }
    let dist = FisherSnedecor::new(df_between as f64, df_within as f64).map_err(|e| {
        Error::InvalidData {
            what: "ANOVA",
            reason: e.to_string(),
        }
    })?;
    Ok(Anova {
        f,
        p: dist.sf(f),
        df_between,
        df_within,
    })
}

/// The result of Welch's two-sample t-test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Welch {
    /// The t statistic `(mean_a - mean_b) / sqrt(s_a^2 / n_a + s_b^2 / n_b)` with the unbiased
    /// sample variances `s^2`: positive when the first group's mean is the larger.
    pub t: f64,
    /// The Welch-Satterthwaite degrees of freedom
    /// `(v_a + v_b)^2 / (v_a^2 / (n_a - 1) + v_b^2 / (n_b - 1))`, `v = s^2 / n`; between
    /// `min(n_a, n_b) - 1` and `n_a + n_b - 2` (the latter when both variances vanish).
    pub df: f64,
    /// The two-sided p-value: the probability of a `|t|` at least this large if both groups
    /// had the same mean (twice the survival function of Student's t with `df` degrees of
    /// freedom at `|t|`).
    pub p: f64,
}

/// Welch's t-test of the difference of the means of two groups of finite values (at least
/// two each), not assuming equal variances. A variance at the rounding level of the values
/// counts as zero; when both vanish, different means give `t = +-inf`, `p = 0` (and
/// `df = n_a + n_b - 2`), while equal means are an error (the test has no answer). Values so
/// large that their squares overflow are an error.
pub fn welch_t_test(a: &[f64], b: &[f64]) -> Result<Welch> {
    const WHAT: &str = "Welch's t-test";
    for g in [a, b] {
        check_values(WHAT, g)?;
        if g.len() < 2 {
            return Err(Error::InvalidData {
                what: WHAT,
                reason: format!("needs at least two values per group, got {}", g.len()),
            });
        }
    }
    let scale = a
        .iter()
        .chain(b)
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(f64::MIN_POSITIVE);
    // Spreads at the rounding level of the values are no spreads (compared as standard
    // deviations, so that the threshold itself cannot overflow).
    let noise = 1e-12 * scale;
    let (sa, sb) = (Summary::of(a)?, Summary::of(b)?);
    if !(sa.var.is_finite() && sb.var.is_finite()) {
        return Err(Error::InvalidData {
            what: WHAT,
            reason: "the values are too large for the variances".into(),
        });
    }
    let var = |s: &Summary| if s.var.sqrt() <= noise { 0.0 } else { s.var };
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (va, vb) = (var(&sa) / na, var(&sb) / nb);
    let diff = sa.mean - sb.mean;
    let se2 = va + vb;
    if se2 == 0.0 {
        if diff.abs() <= noise {
            return Err(Error::InvalidData {
                what: WHAT,
                reason: "both groups are constant with the same value: the test is undefined"
                    .into(),
            });
        }
        return Ok(Welch {
            t: f64::INFINITY.copysign(diff),
            df: na + nb - 2.0,
            p: 0.0,
        });
    }
    let t = diff / se2.sqrt();
    let df = se2 * se2 / (va * va / (na - 1.0) + vb * vb / (nb - 1.0));
    if !(t.is_finite() && df.is_finite() && df > 0.0) {
        return Err(Error::InvalidData {
            what: WHAT,
            reason: format!("the values are too large for the variances (t = {t}, df = {df})"),
        });
    }
    let dist = StudentsT::new(0.0, 1.0, df).map_err(|e| Error::InvalidData {
        what: WHAT,
        reason: e.to_string(),
    })?;
    // Twice the upper tail at |t|, clamped against rounding above 1 at t = 0.
    let p = (2.0 * dist.sf(t.abs())).min(1.0);
    Ok(Welch { t, df, p })
}

/// The mean information gain along a trajectory, weighted by the distance travelled:
/// `sum_t I(x_t) |x_t - x_(t-1)| / sum_t |x_t - x_(t-1)|`, `I` the information-gain map of
/// eq. 3.9 evaluated by `gain` at the points of the path. A path that does not move has the
/// gain of its first point.
pub fn mean_path_gain<const D: usize>(
    path: &[haptic_core::Point<D>],
    mut gain: impl FnMut(&haptic_core::Point<D>) -> f64,
) -> Result<f64> {
    let Some(first) = path.first() else {
        return Err(Error::InvalidData {
            what: "a path's information gain",
            reason: "the path is empty".into(),
        });
    };
    let (mut sum, mut length) = (0.0, 0.0);
    for w in path.windows(2) {
        let step = (w[1] - w[0]).norm();
        sum += gain(&w[1]) * step;
        length += step;
    }
    let g = if length > 0.0 {
        sum / length
    } else {
        gain(first)
    };
    if !(g.is_finite() && g >= 0.0) {
        return Err(Error::InvalidData {
            what: "a path's information gain",
            reason: format!("gains must be finite and non-negative, got a mean of {g}"),
        });
    }
    Ok(g)
}

/// The risk factor of trajectories (section 3.6.1): inversely related to the information a
/// trajectory gathers, in [0, 1]. For the mean path gains `g_i` ([`mean_path_gain`]) of all
/// the trajectories compared, `risk_i = 1 - g_i / max_j g_j`: the most informative
/// trajectory has risk 0, one that never passes an informative state has risk 1. A
/// trajectory is risk-prone when its risk exceeds 0.5 ([`RISK_THRESHOLD`]).
pub fn risk_factors(gains: &[f64]) -> Result<Vec<f64>> {
    check_values("risk factors", gains)?;
    if let Some(g) = gains.iter().find(|g| **g < 0.0) {
        return Err(Error::InvalidData {
            what: "risk factors",
            reason: format!("gains must be non-negative, got {g}"),
        });
    }
    let max = gains.iter().copied().fold(0.0, f64::max);
    if max <= 0.0 {
        return Ok(vec![1.0; gains.len()]);
    }
    Ok(gains.iter().map(|g| 1.0 - g / max).collect())
}

/// The risk above which a trajectory counts as risk-prone (section 3.6.1).
pub const RISK_THRESHOLD: f64 = 0.5;

/// An `InvalidParameter` error naming `name`.
pub(crate) fn invalid(name: &'static str, reason: impl Into<String>) -> Error {
    Error::InvalidParameter {
        name,
        reason: reason.into(),
    }
}

/// Checks that a study's `range` of work lies within `0..count` (`what`: the work, in the
/// plural).
pub(crate) fn check_range(range: &std::ops::Range<usize>, count: usize, what: &str) -> Result<()> {
    if range.start > range.end || range.end > count {
        return Err(invalid(
            "range",
            format!("{range:?} is not within the study's {count} {what}"),
        ));
    }
    Ok(())
}

/// A seed for one piece of a study (a teacher's search, a policy's run), from the study's
/// seed and the piece's coordinates (SplitMix64 over `parts`): every piece draws from its own
/// stream, so a study's result does not depend on the order, the threads or the processes its
/// pieces run in.
///
/// ```
/// use haptic_sim::study::seed_of;
///
/// assert_eq!(seed_of(3, &[5, 0, 1]), seed_of(3, &[5, 0, 1]));
/// assert_ne!(seed_of(3, &[5, 0, 1]), seed_of(3, &[5, 1, 0]));
/// assert_ne!(seed_of(3, &[1]), seed_of(4, &[1]));
/// ```
pub fn seed_of(seed: u64, parts: &[u64]) -> u64 {
    let mut h = seed ^ 0x9e37_79b9_7f4a_7c15;
    for &p in parts {
        h = (h ^ p).wrapping_add(0x9e37_79b9_7f4a_7c15);
        h = (h ^ (h >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        h = (h ^ (h >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        h ^= h >> 31;
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::Point2;

    #[test]
    fn summary_is_the_mean_and_unbiased_variance() {
        let s = Summary::of(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert_eq!((s.mean, s.var, s.runs), (2.5, 5.0 / 3.0, 4));
        assert_eq!(Summary::of(&[7.0]).unwrap().var, 0.0);
        assert!(Summary::of(&[]).is_err());
        assert!(Summary::of(&[1.0, f64::NAN]).is_err());
    }

    #[test]
    fn anova_matches_a_hand_computed_case() {
        // Groups {1,2,3}, {4,5,6}, {7,8,9}: grand mean 5, SSB = 3 (4 + 0 + 4) = 54,
        // SSW = 3 * 2 = 6, F = (54 / 2) / (6 / 6) = 27 with (2, 6) degrees of freedom.
        // The survival function of F(2, m) has the closed form (1 + 2F/m)^(-m/2).
        let a = one_way_anova(&[&[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0], &[7.0, 8.0, 9.0]]).unwrap();
        assert!((a.f - 27.0).abs() < 1e-12);
        assert_eq!((a.df_between, a.df_within), (2, 6));
        let closed = (1.0f64 + 2.0 * 27.0 / 6.0).powf(-3.0);
        assert!(
            (a.p - closed).abs() < 1e-9 * closed.max(1e-12),
            "{} vs {closed}",
            a.p
        );
    }

    #[test]
    fn anova_of_two_groups_is_the_square_of_the_t_test() {
        // With two groups F = t^2 of the pooled two-sample t test.
        let (a, b) = ([2.0, 4.0, 3.0, 5.0], [6.0, 7.0, 9.0]);
        let r = one_way_anova(&[&a, &b]).unwrap();
        let (sa, sb) = (Summary::of(&a).unwrap(), Summary::of(&b).unwrap());
        let pooled = (3.0 * sa.var + 2.0 * sb.var) / 5.0;
        let t = (sa.mean - sb.mean) / (pooled * (1.0 / 4.0 + 1.0 / 3.0)).sqrt();
        assert!((r.f - t * t).abs() < 1e-9);
    }

    #[test]
    fn anova_degenerate_cases() {
        assert!(one_way_anova(&[&[1.0, 2.0]]).is_err());
        assert!(one_way_anova(&[&[1.0], &[2.0]]).is_err()); // no within-group freedom
        assert!(one_way_anova(&[&[1.0, 1.0], &[1.0, 1.0]]).is_err());
        // Differences at the rounding level are no differences.
        assert!(one_way_anova(&[&[0.1 + 0.2; 2], &[0.3; 2]]).is_err());
        // Values whose squares overflow are an error, not a NaN.
        assert!(one_way_anova(&[&[1e200, -1e200], &[3e200, 1e200]]).is_err());
        let r = one_way_anova(&[&[1.0, 1.0], &[2.0, 2.0]]).unwrap();
        assert_eq!((r.f, r.p), (f64::INFINITY, 0.0));
        // Equal means: F = 0, p = 1.
        let r = one_way_anova(&[&[1.0, 3.0], &[3.0, 1.0]]).unwrap();
        assert_eq!(r.f, 0.0);
        assert!((r.p - 1.0).abs() < 1e-12);
    }

    #[test]
    fn welch_matches_an_independent_computation() {
        // Welch's example data (two samples of unequal variance and size); the expected
        // values from scipy.stats.ttest_ind(a, b, equal_var=False).
        let a = [19.8, 20.4, 19.6, 17.8, 18.5, 18.9, 18.3, 18.9, 19.5, 22.0];
        let b = [
            28.2, 26.6, 20.1, 23.3, 25.2, 22.1, 17.7, 27.6, 20.6, 13.7, 23.2, 17.5, 20.6, 18.0,
            23.9, 21.6, 24.3, 20.4, 23.9, 13.3,
        ];
        let rel = |got: f64, want: f64| (got - want).abs() <= 1e-6 * want.abs();
        let w = welch_t_test(&a, &b).unwrap();
        assert!(rel(w.t, -2.225512039969852), "{w:?}");
        assert!(rel(w.df, 24.524634944257343), "{w:?}");
        assert!(rel(w.p, 0.035484530830010394), "{w:?}");
        // Swapping the groups negates t and keeps the degrees of freedom and p.
        let s = welch_t_test(&b, &a).unwrap();
        assert_eq!(s.t, -w.t);
        assert!(rel(s.df, w.df) && rel(s.p, w.p), "{s:?} vs {w:?}");
    }

    #[test]
    fn welch_matches_closed_forms_of_small_degrees_of_freedom() {
        // One constant group: df = n - 1 of the other. Two-sided p of Student's t has closed
        // forms for df = 2, p = 1 - |t| / sqrt(2 + t^2), and for df = 3,
        // p = 1 - 2 / pi (theta + sin theta cos theta), theta = atan(|t| / sqrt 3).
        let w = welch_t_test(&[1.0, 2.0, 3.0], &[7.0, 7.0]).unwrap();
        let t = -5.0 * 3f64.sqrt(); // (2 - 7) / sqrt(1 / 3)
        assert!(
            (w.t - t).abs() < 1e-12 && (w.df - 2.0).abs() < 1e-12,
            "{w:?}"
        );
        let p = 1.0 - t.abs() / (2.0 + t * t).sqrt();
        assert!((w.p - p).abs() < 1e-9 * p, "{} vs {p}", w.p);

        let w = welch_t_test(&[5.0, 5.0, 5.0], &[1.0, 2.0, 3.0, 4.0]).unwrap();
        let t = 2.5 / (5.0f64 / 12.0).sqrt();
        assert!(
            (w.t - t).abs() < 1e-12 && (w.df - 3.0).abs() < 1e-12,
            "{w:?}"
        );
        let th = (t / 3f64.sqrt()).atan();
        let p = 1.0 - 2.0 / std::f64::consts::PI * (th + th.sin() * th.cos());
        assert!((w.p - p).abs() < 1e-9 * p, "{} vs {p}", w.p);
        // scipy: p = 0.030466291662170977.
        assert!((w.p - 0.030466291662170977).abs() < 1e-6 * w.p);

        // Equal variances and sizes: t is the pooled t, df = 2 (n - 1), equal means p = 1.
        let w = welch_t_test(&[1.0, 3.0], &[3.0, 1.0]).unwrap();
        assert_eq!(w.t, 0.0);
        assert!(
            (w.df - 2.0).abs() < 1e-12 && (w.p - 1.0).abs() < 1e-12,
            "{w:?}"
        );
    }

    #[test]
    fn welch_degenerate_cases() {
        assert!(welch_t_test(&[1.0], &[2.0, 3.0]).is_err());
        assert!(welch_t_test(&[1.0, 2.0], &[]).is_err());
        assert!(welch_t_test(&[1.0, f64::NAN], &[2.0, 3.0]).is_err());
        assert!(welch_t_test(&[1.0, 2.0], &[f64::INFINITY, 3.0]).is_err());
        // Both constant with the same value (up to rounding): no answer.
        assert!(welch_t_test(&[2.0, 2.0], &[2.0, 2.0, 2.0]).is_err());
        assert!(welch_t_test(&[0.1 + 0.2; 2], &[0.3; 2]).is_err());
        // Both constant with different values: t = +-inf, p = 0.
        let w = welch_t_test(&[1.0, 1.0], &[2.0, 2.0, 2.0]).unwrap();
        assert_eq!((w.t, w.p, w.df), (f64::NEG_INFINITY, 0.0, 3.0));
        let w = welch_t_test(&[2.0, 2.0, 2.0], &[1.0, 1.0]).unwrap();
        assert_eq!((w.t, w.p), (f64::INFINITY, 0.0));
        // Values whose squares overflow are an error, not a NaN.
        assert!(welch_t_test(&[1e200, -1e200], &[3e200, 1e200]).is_err());
    }

    #[test]
    fn path_gain_weights_by_distance() {
        // 1 m where the gain is 1, then 3 m where it is 0: a mean of 0.25.
        let path = [
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(4.0, 0.0),
        ];
        let g = mean_path_gain(&path, |p| if p.x <= 1.0 { 1.0 } else { 0.0 }).unwrap();
        assert!((g - 0.25).abs() < 1e-12);
        assert_eq!(mean_path_gain(&path[..1], |_| 0.7).unwrap(), 0.7);
        assert!(mean_path_gain::<2>(&[], |_| 0.0).is_err());
        assert!(mean_path_gain(&path, |_| -1.0).is_err());
    }

    #[test]
    fn risk_is_inversely_related_to_gain() {
        let r = risk_factors(&[0.0, 0.5, 2.0]).unwrap();
        assert_eq!(r, vec![1.0, 0.75, 0.0]);
        assert_eq!(risk_factors(&[0.0, 0.0]).unwrap(), vec![1.0, 1.0]);
        assert!(risk_factors(&[1.0, -0.1]).is_err());
    }
}
