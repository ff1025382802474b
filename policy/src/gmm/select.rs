//! Model selection by the Bayesian information criterion.

use super::{EmConfig, Gmm, Samples, checked_weights, param};
use crate::error::{Error, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The free parameters of a mixture of `k >= 1` full-covariance Gaussians in `d` dimensions:
/// `k - 1` weights, `k d` means and `k d (d + 1) / 2` covariances (the `p` of the BIC);
/// `usize::MAX` where that overflows.
///
/// ```
/// assert_eq!(haptic_policy::gmm::free_parameters(2, 3), 1 + 6 + 12);
/// ```
pub fn free_parameters(k: usize, d: usize) -> usize {
    let count = || -> Option<usize> {
        let per_component = d.checked_add(d.checked_mul(d.checked_add(1)?)? / 2)?;
        k.checked_mul(per_component)?
            .checked_add(k.saturating_sub(1))
    };
    count().unwrap_or(usize::MAX)
}

/// The most components of dimension `d` with fewer free parameters than `size` (0 if even one
/// has too many).
fn most_supported(size: f64, d: usize) -> usize {
    // free(k) = k (c + 1) - 1 with c the parameters of one component: an estimate, then exact.
    let c = free_parameters(1, d) as f64;
    let mut k = ((size + 1.0) / (c + 1.0)).floor().max(0.0) as usize;
    while k > 0 && free_parameters(k, d) as f64 >= size {
        k -= 1;
    }
    while k < usize::MAX && (free_parameters(k + 1, d) as f64) < size {
        k += 1;
    }
    k
}

/// Why [`select_by_bic`] left a candidate out, unfitted.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[non_exhaustive]
pub enum SkipReason {
    /// The candidate has at least as many free parameters ([`free_parameters`]) as the data
    /// has samples: the BIC's `n`, the number of samples, or the total sample weight of
    /// weighted data.
    TooManyParameters {
        /// The candidate's free parameters.
        parameters: usize,
        /// The BIC's `n`.
        sample_size: f64,
        /// Whether `sample_size` is a total sample weight (weights were passed).
        weighted: bool,
    },
    /// Fewer samples of positive weight than components (possible only with weights).
    TooFewSamples {
        /// The samples of positive weight.
        positive: usize,
    },
}

impl std::fmt::Display for SkipReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            SkipReason::TooManyParameters {
                parameters,
                sample_size,
                weighted: false,
            } => write!(
                f,
                "{parameters} free parameters, not fewer than the {sample_size} samples"
            ),
            SkipReason::TooManyParameters {
                parameters,
                sample_size,
                weighted: true,
            } => write!(
                f,
                "{parameters} free parameters, not fewer than the total sample weight {sample_size}"
            ),
            SkipReason::TooFewSamples { positive } => {
                write!(f, "only {positive} samples of positive weight")
            }
        }
    }
}

/// A candidate [`select_by_bic`] did not fit, and why.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SkippedCandidate {
    /// The candidate number of components.
    pub components: usize,
    /// Why it was not fitted.
    pub reason: SkipReason,
}

impl std::fmt::Display for SkippedCandidate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "K = {}: {}", self.components, self.reason)
    }
}

/// Where the choice of [`select_by_bic`] lies among the candidates it fitted, when that
/// suggests looking further.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum CandidateEdge {
    /// The largest candidate fitted won: the BIC was still falling (or flat) there, and a
    /// larger candidate, if the data supports it, may score better.
    Largest,
    /// The smallest candidate fitted won, and it is more than one component: a smaller
    /// candidate may score better.
    Smallest,
    /// Only one number of components was fitted: the BIC compared nothing.
    Only,
}

/// What [`select_by_bic`] did, besides the mixture it chose.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct BicReport {
    /// The candidate number of components of the chosen fit. The mixture may have fewer:
    /// components that die during EM are removed ([`Gmm::parameters`] counts what is left).
    pub chosen: usize,
    /// `(K, BIC)` of every candidate fitted, in the order of the candidates.
    pub scores: Vec<(usize, f64)>,
    /// The candidates not fitted, in the order of the candidates, with the reason.
    pub skipped: Vec<SkippedCandidate>,
    /// `Some` when the choice is at the edge of the candidates fitted (the largest, or the
    /// smallest one if it is above one component), or only one was fitted.
    pub at_edge: Option<CandidateEdge>,
}

/// The result of [`select_by_bic`]: the mixture of least BIC and the report of the selection.
#[derive(Clone, Debug, PartialEq)]
pub struct BicSelection {
    /// The mixture of least BIC.
    pub gmm: Gmm,
    /// The chosen number of components, the score of every candidate fitted, the candidates
    /// skipped, and whether the choice is at an edge.
    pub report: BicReport,
}

/// Fits one mixture per candidate number of components and keeps the one of least BIC,
/// `BIC = -2 ln L + p ln n`, with `p` the free parameters of the fitted mixture
/// ([`Gmm::parameters`], dead components not counted) and `n` the total sample weight (the
/// number of samples when unweighted, so that integer weights score as the repeated data).
///
/// Candidates are fitted in their order, from one stream `rng` (each fit continues it; no
/// candidate is re-seeded), and the first of least BIC wins. A candidate of `K` components
/// that the data cannot support is skipped, not fitted, and reported in
/// [`BicReport::skipped`]:
/// - when its free parameters ([`free_parameters`]`(K, d)`) are not fewer than `n`
///   ([`SkipReason::TooManyParameters`]). So a fitted candidate has on average more than
///   `(d + 1)(d + 2) / 2 - 1 >= d + 1` samples per component, enough for a full covariance;
/// - when fewer than `K` samples have a positive weight ([`SkipReason::TooFewSamples`]).
///
/// Weights are frequencies here: normalised weights (a total of 1, whose `ln n` is 0 and
/// would take the penalty away) leave every candidate skipped; scale them by the number of
/// samples. Check [`BicReport::at_edge`]: a choice at the largest candidate fitted means the
/// BIC was still falling there.
///
/// Errors: `InvalidParameter` on no candidate, a candidate of zero components or a bad
/// `config` (its `components` is ignored); `InvalidData` on bad weights, or when every
/// candidate is skipped (the message lists them and the most components the data supports);
/// the errors of [`Gmm::fit`] for a candidate fitted.
pub fn select_by_bic(
    data: Samples<'_>,
    weights: Option<&[f64]>,
    candidates: &[usize],
    config: &EmConfig,
    rng: &mut dyn Rng,
) -> Result<BicSelection> {
    fit_candidates(data, weights, candidates, config, |_, cfg| {
        best_of(data, weights, cfg, 1, rng)
    })
}

/// The selection among `candidates` (see [`select_by_bic`]), each fitted by `fit(K, config
/// with K components)`, which returns the mixture and its final log-likelihood.
fn fit_candidates(
    data: Samples<'_>,
    weights: Option<&[f64]>,
    candidates: &[usize],
    config: &EmConfig,
    mut fit: impl FnMut(usize, &EmConfig) -> Result<(Gmm, f64)>,
) -> Result<BicSelection> {
    if candidates.is_empty() {
        return Err(param(
            "candidates",
            "no candidate number of components".into(),
        ));
    }
    if candidates.contains(&0) {
        return Err(param(
            "candidates",
            format!("{candidates:?}: a mixture has at least one component"),
        ));
    }
    EmConfig {
        components: 1,
        ..*config
    }
    .validate()?;
    let (w, total) = checked_weights(data.len(), weights, "model selection")?;
    let d = data.dim();
    let weighted = weights.is_some();
    let positive = w.iter().filter(|&&v| v > 0.0).count();
    let mut best: Option<(f64, usize, Gmm)> = None;
    let mut scores = Vec::with_capacity(candidates.len());
    let mut skipped = Vec::new();
    for &k in candidates {
        let parameters = free_parameters(k, d);
        let reason = if total <= parameters as f64 {
            Some(SkipReason::TooManyParameters {
                parameters,
                sample_size: total,
                weighted,
            })
        } else if positive < k {
            Some(SkipReason::TooFewSamples { positive })
        } else {
            None
        };
        if let Some(reason) = reason {
            skipped.push(SkippedCandidate {
                components: k,
                reason,
            });
            continue;
        }
        let cfg = EmConfig {
            components: k,
            ..*config
        };
        let (g, ll) = fit(k, &cfg)?;
        let bic = -2.0 * ll + g.parameters() as f64 * total.ln();
        scores.push((k, bic));
        if best.as_ref().is_none_or(|(b, _, _)| bic < *b) {
            best = Some((bic, k, g));
        }
    }
    let Some((_, chosen, gmm)) = best else {
        return Err(all_skipped(&skipped, total, positive, d, weighted));
    };
    let smallest = scores.iter().map(|s| s.0).min().unwrap_or(chosen);
    let largest = scores.iter().map(|s| s.0).max().unwrap_or(chosen);
    let at_edge = if smallest == largest {
        Some(CandidateEdge::Only)
    } else if chosen == largest {
        Some(CandidateEdge::Largest)
    } else if chosen == smallest && chosen > 1 {
        Some(CandidateEdge::Smallest)
    } else {
        None
    };
    Ok(BicSelection {
        gmm,
        report: BicReport {
            chosen,
            scores,
            skipped,
            at_edge,
        },
    })
}

/// The error of a selection whose every candidate was skipped.
fn all_skipped(
    skipped: &[SkippedCandidate],
    total: f64,
    positive: usize,
    d: usize,
    weighted: bool,
) -> Error {
    let list = skipped
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("; ");
    let most = most_supported(total, d).min(positive);
    let supported = if most == 0 {
        format!(
            "not even one component of dimension {d} ({} free parameters)",
            free_parameters(1, d)
        )
    } else {
        format!("at most {most} components of dimension {d}")
    };
    let reason = if weighted {
        format!(
            "no candidate can be fitted ({list}); a total sample weight of {total} supports \
             {supported}. The weights are frequencies here (the BIC's n is their total): \
             scale normalised weights by the number of samples"
        )
    } else {
        format!(
            "no candidate can be fitted ({list}); {total} samples support {supported} \
             (a candidate needs fewer free parameters than samples)"
        )
    };
    Error::InvalidData {
        what: "model selection",
        reason,
    }
}

/// [`select_by_bic`] with the candidates widened until the choice is interior, each
/// candidate fitted from its own stream and from several seedings.
///
/// - **Own streams**: one draw of `rng` seeds the search; candidate `K` is fitted from a
///   stream of its own, seeded by that draw and `K`, so that adding or removing a candidate
///   changes no other candidate's fit.
/// - **Seedings**: each candidate is fitted `restarts` times (at least 1) from its stream, and
///   the fit of the largest final log-likelihood is kept.
/// - **Bracketing**: the candidates are sorted; while the least BIC is at the largest
///   candidate fitted, a larger one is added (half as large again, at least one more, up to
///   the most the data supports), and while it is at the smallest one above a single
///   component, a smaller one (two thirds of it); a single candidate fitted gets a larger one,
///   or a smaller one if the data supports no larger. The search stops when the choice is
///   interior or the candidates cannot grow the way it points. [`BicReport::at_edge`] says
///   where it stopped; [`BicReport::scores`] lists every candidate fitted, in increasing `K`.
///
/// Errors: as [`select_by_bic`]; `InvalidParameter` on `restarts` of 0.
///
/// ```
/// use haptic_policy::gmm::{EmConfig, Samples, select_by_bic_bracketed};
/// use rand::{RngExt, SeedableRng};
///
/// // Three well separated blobs in 2D, offered one and two components only.
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
/// let mut x = Vec::new();
/// for c in [[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]] {
///     for _ in 0..200 {
///         x.extend([c[0] + rng.random::<f64>() - 0.5, c[1] + rng.random::<f64>() - 0.5]);
///     }
/// }
/// let data = Samples::new(&x, 2)?;
/// let sel = select_by_bic_bracketed(data, None, &[1, 2], &EmConfig::default(), 3, &mut rng)?;
/// assert_eq!(sel.report.chosen, 3);
/// assert_eq!(sel.report.at_edge, None); // 4 was tried and lost
/// # Ok::<(), haptic_policy::Error>(())
/// ```
pub fn select_by_bic_bracketed(
    data: Samples<'_>,
    weights: Option<&[f64]>,
    candidates: &[usize],
    config: &EmConfig,
    restarts: usize,
    rng: &mut dyn Rng,
) -> Result<BicSelection> {
    if restarts == 0 {
        return Err(param("restarts", "must be at least 1".into()));
    }
    let (w, total) = checked_weights(data.len(), weights, "model selection")?;
    let positive = w.iter().filter(|&&v| v > 0.0).count();
    let base = rng.next_u64();
    let mut ks: Vec<usize> = candidates.to_vec();
    ks.sort_unstable();
    ks.dedup();
    let most = most_supported(total, data.dim()).min(positive);
    // The fits so far: a widened search refits nothing.
    let mut fitted: Vec<(usize, Gmm, f64)> = Vec::new();
    loop {
        let sel = fit_candidates(data, weights, &ks, config, |k, cfg| {
            if let Some((_, g, ll)) = fitted.iter().find(|f| f.0 == k) {
                return Ok((g.clone(), *ll));
            }
            let mut stream = candidate_stream(base, k);
            let (g, ll) = best_of(data, weights, cfg, restarts, &mut stream)?;
            fitted.push((k, g.clone(), ll));
            Ok((g, ll))
        })?;
        let (lo, hi) = (ks[0], ks[ks.len() - 1]);
        let (larger, smaller) = (
            (hi < most).then(|| (hi + 1).max(hi * 3 / 2).min(most)),
            (lo > 1).then(|| (lo * 2 / 3).clamp(1, lo - 1)),
        );
        let next = match sel.report.at_edge {
            Some(CandidateEdge::Largest) => larger,
            Some(CandidateEdge::Smallest) => smaller,
            Some(CandidateEdge::Only) => larger.or(smaller),
            None => None,
        };
        match next {
            Some(k) if !ks.contains(&k) => {
                ks.push(k);
                ks.sort_unstable();
            }
            _ => return Ok(sel),
        }
    }
}

/// The stream of candidate `k` of a bracketed search seeded with `base`.
fn candidate_stream(base: u64, k: usize) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(base);
    r.set_stream(k as u64);
    r
}

/// The best of `restarts` fits from `rng` by final log-likelihood (the first of the largest).
fn best_of(
    data: Samples<'_>,
    weights: Option<&[f64]>,
    config: &EmConfig,
    restarts: usize,
    rng: &mut dyn Rng,
) -> Result<(Gmm, f64)> {
    let mut best: Option<(Gmm, f64)> = None;
    for _ in 0..restarts {
        let (g, report) = Gmm::fit(data, weights, config, rng)?;
        let ll = report
            .log_likelihood
            .last()
            .copied()
            .unwrap_or(f64::NEG_INFINITY);
        if best.as_ref().is_none_or(|(_, b)| ll > *b) {
            best = Some((g, ll));
        }
    }
    best.ok_or_else(|| param("restarts", "must be at least 1".into()))
}
