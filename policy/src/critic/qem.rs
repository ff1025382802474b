//! Temporal-difference errors (eq. 4.8) and the Q-EM update (eq. 4.19-4.22).

use super::fpe::Transitions;
use super::lwr::{Lwr, Scratch, Smoother};
use super::{invalid, param};
use crate::error::Result;
use crate::gmm::{EmConfig, FitReport, Gmm, Samples};

/// The temporal-difference errors of the critic (section 4.5.3, eq. 4.8):
/// `delta_i = r_i + gamma V(b'_i) - V(b_i)` (`V(b'_i) = 0` after a terminal transition), the
/// estimates of the advantage `A^pi(b_i, u_i)`. Errors (`InvalidParameter`) on `gamma` outside
/// `(0, 1]`, (`InvalidData`) on a belief dimension other than the value function's.
pub fn td_errors(value: &Lwr, data: &Transitions<'_>, gamma: f64) -> Result<Vec<f64>> {
    if !(gamma > 0.0 && gamma <= 1.0) {
        return Err(param("gamma", format!("must be in (0, 1], got {gamma}")));
    }
    let (mut scratch, mut s) = (Scratch::default(), Smoother::default());
    let mut at = |x: &[f64]| -> Result<f64> {
        value.smoother(x, &mut scratch, &mut s)?;
        Ok(s.apply(&value.targets))
    };
    (0..data.len())
        .map(|i| {
            let after = if data.terminal(i) {
                0.0
            } else {
                at(data.next(i))?
            };
            Ok(data.reward(i) + gamma * after - at(data.belief(i))?)
        })
        .collect()
}

/// Rescales values (temporal-difference errors) linearly to `[0, 1]`: the least to 0, the
/// greatest to 1, so that they can weigh the Q-EM update, which allows no negative weight
/// (section 4.5.3). When all are equal they all map to 1 (every sample keeps its full
/// weight). Errors (`InvalidData`) on no value or a non-finite one.
pub fn rescale_unit(values: &[f64]) -> Result<Vec<f64>> {
    if values.is_empty() {
        return Err(invalid("rescaling", "no value".into()));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(invalid("rescaling", format!("value {i} is {}", values[i])));
    }
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let span = hi - lo;
    if span <= 0.0 {
        return Ok(vec![1.0; values.len()]);
    }
    Ok(values
        .iter()
        .map(|v| ((v - lo) / span).clamp(0.0, 1.0))
        .collect())
}

/// Q-EM (section 4.5.3, appendix eq. 4.19-4.22): EM on the samples `x = (x_dot, b)` of a
/// mixture policy with every sample weighted by its (rescaled) temporal-difference error in
/// place of `Q^pi`.
///
/// This is [`Gmm::fit_from_mixture`] with `td_weights` as the sample weights, started from
/// `initial` (the policy being improved): the first E step takes the responsibilities
/// eq. 4.20 of `initial`, and every M step, with sample weights `q_m`, is exactly the
/// weighted update of eq. 4.19 (means), eq. 4.21 (covariances, about the updated means) and
/// eq. 4.22 (weights, normalised by the total weight), plus `config.covariance_floor` on the
/// diagonal of every covariance; E and M steps then alternate until the weighted
/// log-likelihood settles. `config.components` is ignored (the number of components is that
/// of `initial`). Equal weights leave a mixture that EM has converged on where it is.
///
/// `td_weights` are one per sample, finite and non-negative with a positive total (the output
/// of [`rescale_unit`]); errors (`InvalidData`) otherwise or when the data's dimension is not
/// that of `initial`.
pub fn q_em(
    data: Samples<'_>,
    td_weights: &[f64],
    initial: &Gmm,
    config: &EmConfig,
) -> Result<(Gmm, FitReport)> {
    if data.dim() != initial.dim() {
        return Err(invalid(
            "Q-EM",
            format!(
                "samples of dimension {} for a mixture of {}",
                data.dim(),
                initial.dim()
            ),
        ));
    }
    Gmm::fit_from_mixture(data, Some(td_weights), initial, config)
}
