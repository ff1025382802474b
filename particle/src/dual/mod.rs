//! The manifold particle filter: a proposal that can sample the measurement.
//!
//! Under hard contact the likelihood of a touch is non-zero only on a thin set of states (the
//! contact manifold), where a filter that proposes from the motion model alone puts almost no
//! particles. While in contact, the manifold particle filter (Koval, Pollard and Srinivasa,
//! "Pose estimation for planar contact manipulation with manifold particle filters", IJRR
//! 2015; the same idea as Thrun, Fox and Burgard's Mixture Monte Carlo, "Robust Monte Carlo
//! localization for mobile robots", AIJ 2001) draws a part of the particles from the
//! measurement itself, restricted to the manifold (the *dual* proposal, [`DualProposal`]), and
//! the rest from the motion.
//!
//! # The step
//! [`ParticleFilter::update_with_proposal`] takes the filter after its motion step: its
//! particles `x_i` with weights `w_i` are the previous particles pushed through the motion, a
//! weighted sample of the predicted density `p(x)`.
//!
//! - **How many dual particles.** The dual proposal pays for its reach with the kernel's
//!   smoothing, so it is used where the motion proposal starves: when the effective sample
//!   size `E` of the motion weights `w_i p(z | x_i)` falls below `min_ess`
//!   ([`Proposal::Manifold`]). The share of dual particles is then
//!   `phi = dual_fraction * c * (1 - E / min_ess)`, with `c` the reading's
//!   [contact probability](DualProposal::contact_probability) (0 when it reports no contact),
//!   and `M = round(phi N)` of the `N` particles are dual.
//! - **Motion particles**: `N - M` ancestors resampled (systematically) from the `w_i`, already
//!   moved, each with the unnormalised weight `u = p(z | x)`.
//! - **Dual particles**: a stratified sample `x ~ q(x | z)`
//!   ([`DualProposal::sample`]), with `u = p(z | x) p̂(x) / q(x | z)`, where `p̂` is a kernel
//!   density estimate of the predicted density over the moved particles.
//!
//! The dual draws land only on the manifold `C` where `q(x | z) > 0`
//! ([`DualProposal::log_density`] finite), while the posterior may have mass off it (a
//! reading of contact off the walls is a false alarm, possible under a noisy sensor). The
//! posterior is split there: `p(x | z) ∝ p(z | x) p(x)` on `C` and off it.
//!
//! - **On `C`** both subsets estimate the same thing: for motion particles on `C`,
//!   `E[u 1_C] = ∫_C p(z|x) p(x) dx = Z_C`, and for dual particles `E[u] = ∫_C p(z|x) p̂(x) dx`,
//!   which is `Z_C` up to the kernel's smoothing; each, its weights normalised, is a
//!   self-normalised importance sampler of the posterior on `C`. The two are mixed by their
//!   effective sample sizes on `C` (the usual stand-in for weighing two consistent estimators
//!   by their inverse variances): a subset whose weights fall on a few particles gets a small
//!   share, so a badly matched dual proposal cannot drown a good motion sample nor the
//!   reverse. `Z_C` is estimated by the subsets' mean unnormalised weights there, mixed by
//!   the same shares.
//! - **Off `C`** only the motion particles reach: they keep their weights `u` (over the
//!   `N - M` motion particles), and estimate the mass `Z_off` there.
//!
//! The two parts get the masses `Z_C` and `Z_off`, and their sum is the evidence estimate
//! added to [`Belief::log_evidence`](haptic_core::Belief::log_evidence) (each mean is an
//! unbiased estimate; the shares depend on the weights, so the mixture is consistent rather
//! than unbiased). Under hard wall contact every possible state is on `C` and the off part is
//! empty. With `M = 0` (no contact reported, a dual fraction of 0, or a motion proposal that
//! does not starve) the step is [`BayesFilter::update_log_likelihood`] by the reading's
//! likelihood, bit for bit. The usual resampling threshold then applies.
//!
//! # The kernel density
//! A product Gaussian on the tangent coordinates ([`ParticleState::tangent_to`]) about the
//! weighted mean, of bandwidth `h * sd_k` on tangent axis `k` (`sd_k` the weighted standard
//! deviation, [`ParticleState::moments`]; `h` the configured bandwidth, or Silverman's rule
//! [`silverman_bandwidth`] for the effective sample size). It is binned (bins of half a
//! bandwidth, at most about one per particle), convolved axis by axis with the Gaussian
//! truncated at four bandwidths, and read by multilinear interpolation, so its cost is a pass
//! over the particles and one over the bins. With bounds ([`ParticleConfig::bounds`]) the
//! density is reflected at them on the first `D` tangent axes (the position, for the built-in
//! states): a kernel does not leak mass through a wall, which would under-weigh exactly the
//! states in contact with it.
//!
//! ```
//! use haptic_core::{
//!     BayesFilter, Belief, ContactSensor, Grid2, GridFrame, GridMarginal, Vector2, WallReadings,
//! };
//! use haptic_particle::{ParticleConfig, ParticleFilter, Proposal, WallContact};
//! use rand::SeedableRng;
//!
//! let frame = GridFrame::unit(Grid2::new(30, 20)?);
//! let config = ParticleConfig { particles: 300, ..ParticleConfig::default() }.bounded_by(frame);
//! let rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
//! let prior = GridMarginal::uniform(frame.grid());
//! let mut pf = ParticleFilter::from_prior(frame, prior, config, rng)?;
//! pf.predict(&Vector2::new(-1.0, 0.0))?;
//! // The left wall is felt: about one particle in 30 of the motion proposal survives, far
//! // below the starvation threshold, so most particles are drawn on the first column.
//! let walls = WallReadings::new([Some(true), Some(false), None, None]);
//! let felt = WallContact::new(ContactSensor::perfect(0), frame, &walls);
//! pf.update_with_proposal(&felt, Proposal::manifold())?;
//! assert!(pf.particles().iter().zip(pf.weights()).all(|(p, &w)| w == 0.0 || p.x < 1.0));
//! // Many distinct particles remain on the manifold.
//! let distinct = pf.particles().iter().filter(|p| p.x < 1.0).map(|p| p.y.to_bits())
//!     .collect::<std::collections::HashSet<_>>().len();
//! assert!(distinct > 60);
//! assert!((pf.log_evidence() - (1.0f64 / 30.0).ln()).abs() < 0.5); // about 1 column in 30
//! # Ok::<(), haptic_core::Error>(())
//! ```

pub mod features;
mod kde;
pub mod se2;
mod walls;

use haptic_core::{BayesFilter, Error, EvidenceSource, Point, Result};
use rand::{Rng, RngExt};

#[cfg(doc)]
use crate::ParticleConfig;
use crate::{
    ParticleFilter, ParticleState, Tangent, chunk_stream, for_chunks, silverman_bandwidth,
};

pub use walls::WallContact;

/// The largest `f64` below 1.
const ONE_BELOW: f64 = 1.0f64.next_down();

/// A measurement model that can also draw states consistent with its reading: the dual
/// proposal of a manifold particle filter.
pub trait DualProposal<S> {
    /// `ln p(z | state)` of the reading (`-inf` where impossible).
    fn log_likelihood(&self, state: &S) -> f64;
    /// The probability that the reading reports a contact, in [0, 1]: 0 draws no dual particle.
    fn contact_probability(&self) -> f64;
    /// A draw from `q(state | z)`, and `ln q(state | z)` (a density on the same base measure as
    /// the kernel density of the predicted particles: Lebesgue on positions, and on the heading
    /// in radians for SE(2)); `None` if the reading leaves nothing to draw from.
    ///
    /// `u`, uniform on `[0, 1)`, is the draw's first uniform: the one that picks where on the
    /// manifold the state lies (a cell, a face, a piece), by inverting a cumulative
    /// distribution, so that evenly spread `u`s give evenly spread states; `rng` gives the
    /// rest. The filter passes stratified `u`s (for its `M` dual draws, draw `j` uniform on
    /// `[j / M, (j + 1) / M)`), so the set is a stratified sample of `q`: its weighted averages
    /// are unbiased as for independent draws, and it spreads over the manifold as evenly as
    /// the strata allow.
    fn sample(&self, u: f64, rng: &mut rand_chacha::ChaCha8Rng) -> Option<(S, f64)>;
    /// `ln q(state | z)` at any state, as [`DualProposal::sample`] returns it for its draws;
    /// `-inf` where no draw lands. Where it is finite is the manifold the dual particles
    /// cover: there the filter mixes them with its motion particles, and elsewhere it weighs
    /// the posterior by the motion particles alone (a reading of contact off the manifold, a
    /// false alarm, is still possible there).
    fn log_density(&self, state: &S) -> f64;
}

/// How a filter proposes its particles at a measurement (see the [module docs](self)).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Proposal {
    /// From the motion alone: the particles are moved, then weighed (the default).
    #[default]
    Motion,
    /// The manifold mixture: under a reported contact that starves the motion proposal, a
    /// share of the particles drawn from the reading, weighed by a kernel density of the
    /// predicted particles.
    Manifold {
        /// The largest share of dual particles, in `[0, 1]`: the share under a certain contact
        /// on which no predicted particle is possible.
        dual_fraction: f64,
        /// The kernel bandwidth (finite, positive), a multiple of the weighted standard
        /// deviation per tangent axis, or `None`: Silverman's rule.
        bandwidth: Option<f64>,
        /// The effective sample size of the motion proposal on the reading (in particles) at
        /// and above which no dual particle is drawn: below it the share of dual particles
        /// grows linearly to `dual_fraction` at an effective sample size of 0. Not NaN, not
        /// negative; `f64::INFINITY` draws the full share at every contact.
        min_ess: f64,
    },
}

impl Proposal {
    /// The dual fraction of [`Proposal::manifold`].
    pub const DEFAULT_DUAL_FRACTION: f64 = 0.9;
    /// The effective sample size below which [`Proposal::manifold`] draws dual particles.
    pub const DEFAULT_MIN_ESS: f64 = 100.0;

    /// The manifold mixture with the default dual fraction and starvation threshold and
    /// Silverman's bandwidth.
    ///
    /// ```
    /// use haptic_particle::Proposal;
    /// let p = Proposal::Manifold { dual_fraction: 0.9, bandwidth: None, min_ess: 100.0 };
    /// assert_eq!(Proposal::manifold(), p);
    /// ```
    pub fn manifold() -> Self {
        Proposal::Manifold {
            dual_fraction: Self::DEFAULT_DUAL_FRACTION,
            bandwidth: None,
            min_ess: Self::DEFAULT_MIN_ESS,
        }
    }

    /// Checks the parameters.
    pub(crate) fn validate(&self) -> Result<()> {
        if let Proposal::Manifold {
            dual_fraction,
            bandwidth,
            min_ess,
        } = *self
        {
            if !(0.0..=1.0).contains(&dual_fraction) {
                return Err(Error::InvalidProbability {
                    name: "dual_fraction",
                    value: dual_fraction,
                });
            }
            if let Some(h) = bandwidth
                && !(h.is_finite() && h > 0.0)
            {
                return Err(Error::InvalidParameter {
                    name: "proposal bandwidth",
                    reason: format!("must be finite and positive, got {h}"),
                });
            }
            if min_ess.is_nan() || min_ess < 0.0 {
                return Err(Error::InvalidParameter {
                    name: "min_ess",
                    reason: format!("must be zero or more, got {min_ess}"),
                });
            }
        }
        Ok(())
    }

    /// The share of dual particles for a reading of contact probability `contact` on which
    /// the motion proposal's effective sample size is `ess`.
    fn dual_share(&self, contact: f64, ess: f64) -> f64 {
        match *self {
            Proposal::Motion => 0.0,
            Proposal::Manifold {
                dual_fraction,
                min_ess,
                ..
            } => {
                let starving = if ess >= min_ess {
                    0.0
                } else if min_ess == f64::INFINITY {
                    1.0
                } else {
                    1.0 - ess / min_ess
                };
                dual_fraction * contact * starving
            }
        }
    }
}

impl<S: ParticleState<D>, R: Rng, const D: usize> ParticleFilter<S, R, D> {
    /// Weighs the reading `reading` under `proposal`, after the motion step: the
    /// [module docs](self) give the weights. With [`Proposal::Motion`], or when no dual particle
    /// is drawn, it is the update by `reading`'s log-likelihood, bit for bit.
    ///
    /// Randomness: one draw from the filter's generator for the resampling of the motion
    /// particles and one seed for the dual draws (stream `c` of that seed for the dual
    /// particles of chunk `c`), so a run is the same at any thread count. Errors: an invalid
    /// `proposal`; a NaN or `+inf` log-likelihood ([`Error::InvalidLikelihood`]); every weight
    /// zero ([`Error::ZeroEvidence`]), with the filter unchanged.
    pub fn update_with_proposal<P>(&mut self, reading: &P, proposal: Proposal) -> Result<()>
    where
        P: DualProposal<S> + Sync + ?Sized,
    {
        proposal.validate()?;
        let c = reading.contact_probability();
        let c = if c.is_nan() { 0.0 } else { c.clamp(0.0, 1.0) };
        let Proposal::Manifold {
            bandwidth, min_ess, ..
        } = proposal
        else {
            return self.update_log_likelihood(&|s: &S| reading.log_likelihood(s));
        };
        if proposal.dual_share(c, 0.0) == 0.0 {
            return self.update_log_likelihood(&|s: &S| reading.log_likelihood(s));
        }
        let n = self.particles.len();
        if min_ess == f64::INFINITY {
            // The full share whatever the motion weights.
            let dual = ((proposal.dual_share(c, 0.0) * n as f64).round() as usize).min(n);
            return match dual {
                0 => self.update_log_likelihood(&|s: &S| reading.log_likelihood(s)),
                _ => self.mixture_update(reading, dual, bandwidth, false),
            };
        }
        // The motion update by the reading, weighed but not committed: its effective sample
        // size decides the dual share, and it is committed as it stands if nothing is drawn.
        let mut logs = std::mem::take(&mut self.log_scratch);
        logs.resize(n, 0.0);
        let (ps, chunk) = (&self.particles, self.config.chunk);
        for_chunks(&mut logs, chunk, |c, ls| {
            for (k, l) in ls.iter_mut().enumerate() {
                *l = reading.log_likelihood(&ps[c * chunk + k]);
            }
        });
        let weighed = match self.weigh_logs_into_next(&logs) {
            Ok(w) => Some(w),
            Err(Error::ZeroEvidence { .. }) => None,
            Err(e) => {
                self.log_scratch = logs;
                return Err(e);
            }
        };
        self.log_scratch = logs;
        let ess = weighed.map_or(
            0.0,
            |(sum, sq, _)| if sq > 0.0 { sum * sum / sq } else { 0.0 },
        );
        let dual = ((proposal.dual_share(c, ess) * n as f64).round() as usize).min(n);
        match (dual, weighed) {
            (0, Some((sum, sq, shift))) => {
                self.commit_weights(sum, sq, shift, EvidenceSource::Measurement, true)
            }
            (0, None) => Err(Error::ZeroEvidence {
                during: EvidenceSource::Measurement,
            }),
            // The log-likelihoods stay in the scratch for the motion particles' ancestors.
            _ => self.mixture_update(reading, dual, bandwidth, true),
        }
    }

    /// The box of the positions of the particles of positive weight, `(min, max)` per axis
    /// (`None` if no particle has weight): the window a dual proposal can be restricted to,
    /// such as [`BumperProposal::with_window`](se2::BumperProposal::with_window).
    pub fn position_box(&self) -> Option<(Point<D>, Point<D>)> {
        let mut live = self
            .particles
            .iter()
            .zip(&self.w)
            .filter(|(_, w)| **w > 0.0);
        let first = live.next()?.0.position();
        Some(live.fold((first, first), |(mut lo, mut hi), (p, _)| {
            let p = p.position();
            for k in 0..D {
                (lo[k], hi[k]) = (lo[k].min(p[k]), hi[k].max(p[k]));
            }
            (lo, hi)
        }))
    }

    /// The kernel density of the particles as they are (see the [module docs](self)), and the
    /// state its coordinates are taken about.
    fn predicted_density(&self, bandwidth: Option<f64>) -> (kde::BinnedKde, S) {
        let (mean, sd) = self.moments();
        let ess = self.effective_sample_size().round().max(1.0) as usize;
        let h = bandwidth.unwrap_or_else(|| silverman_bandwidth(ess, S::Tangent::DIM));
        let bw: Vec<f64> = sd.as_slice().iter().map(|s| h * s).collect();
        let mut walls = vec![None; S::Tangent::DIM];
        if let Some((lo, hi)) = self.config.bounds
            && S::Tangent::DIM >= D
        {
            let m = mean.position();
            for k in 0..D {
                walls[k] = Some((lo[k] - m[k], hi[k] - m[k]));
            }
        }
        let (ps, w) = (&self.particles, &self.w);
        let kde = kde::BinnedKde::new(
            ps.len(),
            |i| (w[i] > 0.0).then(|| (mean.tangent_to(&ps[i]), w[i])),
            &bw,
            &walls,
            ps.len().max(4096),
        );
        (kde, mean)
    }

    /// The mixture step with `dual` dual particles (at least one). With `known`, the scratch
    /// holds the reading's log-likelihood of every predicted particle, and the motion
    /// particles take their ancestors' instead of evaluating the reading again.
    fn mixture_update<P>(
        &mut self,
        reading: &P,
        dual: usize,
        bandwidth: Option<f64>,
        known: bool,
    ) -> Result<()>
    where
        P: DualProposal<S> + Sync + ?Sized,
    {
        let n = self.particles.len();
        let motion = n - dual;
        let (kde, mean) = self.predicted_density(bandwidth);
        let chunk = self.config.chunk;
        // The motion particles: ancestors by the weights, into the spare buffer's front (and,
        // with `known`, their log-likelihoods into the spare weights' front).
        if motion > 0 {
            let v = crate::resample::systematic_offset(&mut self.rng);
            let (from, w, total) = (&self.particles, &self.w, self.w_total);
            let out = &mut self.next[..motion];
            crate::resample::systematic_chunked_at(v, w, total, chunk, out, |i| from[i]);
            if known {
                let logs = &self.log_scratch;
                let out = &mut self.next_w[..motion];
                crate::resample::systematic_chunked_at(v, w, total, chunk, out, |i| logs[i]);
            }
        }
        // The dual particles, with their log weights, chunk by chunk from their own streams.
        let seed = self.rng.next_u64();
        let mut drawn: Vec<Option<(S, f64)>> = vec![None; dual];
        let inv_m = 1.0 / dual as f64;
        for_chunks(&mut drawn, chunk, |c, out| {
            let mut r = chunk_stream(seed, c);
            for (k, slot) in out.iter_mut().enumerate() {
                // Draw j's first uniform on [j / M, (j + 1) / M).
                let u = (((c * chunk + k) as f64 + r.random::<f64>()) * inv_m).min(ONE_BELOW);
                *slot = reading.sample(u, &mut r).map(|(x, log_q)| {
                    let p = kde.density(mean.tangent_to(&x).as_slice());
                    (x, reading.log_likelihood(&x) + p.ln() - log_q)
                });
            }
        });
        if drawn.iter().any(Option::is_none) {
            // The reading leaves nothing to draw from: the motion update alone.
            return self.update_log_likelihood(&|s: &S| reading.log_likelihood(s));
        }
        let mut logs = std::mem::take(&mut self.log_scratch);
        logs.resize(n, 0.0);
        {
            let next = &self.next;
            let (head, tail) = logs.split_at_mut(motion);
            if known {
                head.copy_from_slice(&self.next_w[..motion]);
            } else {
                for_chunks(head, chunk, |c, ls| {
                    for (k, l) in ls.iter_mut().enumerate() {
                        *l = reading.log_likelihood(&next[c * chunk + k]);
                    }
                });
            }
            for ((l, slot), d) in tail.iter_mut().zip(&drawn).zip(&mut self.next[motion..]) {
                if let Some((x, lw)) = *slot {
                    (*l, *d) = (lw, x);
                }
            }
        }
        // Which motion particles lie on the manifold the dual particles cover.
        let mut on = vec![false; motion];
        let next = &self.next;
        for_chunks(&mut on, chunk, |c, out| {
            for (k, o) in out.iter_mut().enumerate() {
                *o = reading.log_density(&next[c * chunk + k]) > f64::NEG_INFINITY;
            }
        });
        let r = self.commit_mixture(&logs, &on);
        self.log_scratch = logs;
        r
    }

    /// Makes the states in `next` the particles, with the unnormalised log weights `logs` (the
    /// first `on.len()` of the motion particles, `on` telling which of them lie on the dual
    /// proposal's manifold, the rest of the dual ones), the two subsets mixed on the manifold
    /// by their effective sample sizes there; or leaves the filter as it was.
    fn commit_mixture(&mut self, logs: &[f64], on: &[bool]) -> Result<()> {
        if let Some(index) = logs.iter().position(|l| l.is_nan() || *l == f64::INFINITY) {
            return Err(Error::InvalidLikelihood {
                index,
                value: logs[index],
            });
        }
        let max = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if max == f64::NEG_INFINITY {
            return Err(Error::ZeroEvidence {
                during: EvidenceSource::Measurement,
            });
        }
        let motion = on.len();
        // The groups: 0 the motion particles on the manifold, 1 the dual ones, 2 the motion
        // particles off it.
        let group = |i: usize| match on.get(i) {
            Some(true) => 0,
            None => 1,
            Some(false) => 2,
        };
        // Per group: the sum and the sum of squares of the weights relative to `max`.
        let mut totals = [(0.0, 0.0); 3];
        for (i, (w, &l)) in self.next_w.iter_mut().zip(logs).enumerate() {
            *w = (l - max).exp();
            let t = &mut totals[group(i)];
            (t.0, t.1) = (t.0 + *w, t.1 + *w * *w);
        }
        let ess = [0, 1].map(|k| {
            let (s, q) = totals[k];
            if q > 0.0 { s * s / q } else { 0.0 }
        });
        let counts = [motion, logs.len() - motion].map(|c| c.max(1) as f64);
        let share = if ess[0] + ess[1] > 0.0 {
            [0, 1].map(|k| ess[k] / (ess[0] + ess[1]))
        } else {
            [1.0, 0.0]
        };
        // The evidence on the manifold: the subsets' mean weights there mixed by the same
        // shares; off it, the motion particles' mean weight.
        let z_on: f64 = (0..2).map(|k| share[k] * totals[k].0 / counts[k]).sum();
        let scale = [0, 1, 2].map(|k| match k {
            2 => 1.0 / counts[0],
            _ if totals[k].0 > 0.0 => share[k] * z_on / totals[k].0,
            _ => 0.0,
        });
        let (mut sum, mut sq) = (0.0, 0.0);
        for (i, w) in self.next_w.iter_mut().enumerate() {
            *w *= scale[group(i)];
            sum += *w;
            sq += *w * *w;
        }
        std::mem::swap(&mut self.particles, &mut self.next);
        let r = self.commit_weights(sum, sq, max, EvidenceSource::Measurement, true);
        if r.is_err() {
            std::mem::swap(&mut self.particles, &mut self.next);
        }
        r
    }
}

#[cfg(test)]
mod tests;
