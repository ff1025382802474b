//! The manifold particle filter: a proposal that can sample the measurement.
//!
//! Under hard contact the likelihood of a touch is non-zero only on a thin set of states (the
//! contact manifold), where a filter that proposes from the motion model alone puts almost no
//! particles. While in contact, the manifold particle filter (Koval, Pollard and Srinivasa,
//! "Pose estimation for planar contact manipulation with manifold particle filters", IJRR
//! 2015; the same idea as Thrun, Fox and Burgard's Mixture Monte Carlo, "Robust Monte Carlo
//! localization for mobile robots", AIJ 2001) draws a part of the particles from the measurement itself, restricted to the
//! manifold (the *dual* proposal, [`DualProposal`]), and the rest from the motion.
//!
//! # The step
//! [`ParticleFilter::update_with_proposal`] takes the filter after its motion step: its
//! particles `x_i` with weights `w_i` (normalised) are the previous particles pushed through the
//! motion, a weighted sample of the predicted density `p(x)`. With `phi = dual_fraction *
//! contact_probability` ([`Proposal::Manifold`], [`DualProposal::contact_probability`]: 0 when
//! the reading reports no contact) it draws `M = round(phi N)` dual particles and keeps
//! `N - M` motion particles:
//!
//! - motion particles: `N - M` ancestors resampled (systematically) from the `w_i`, already
//!   moved, each with the unnormalised weight `u = p(z | x)`;
//! - dual particles: `x ~ q(x | z)`, with `u = p(z | x) p̂(x) / q(x | z)`, where `p̂` is a
//!   kernel density estimate of the predicted density over the moved particles.
//!
//! Both subsets estimate the same thing: for motion particles `E[u] = ∫ p(z|x) p(x) dx = p(z)`,
//! and for dual particles `E[u] = ∫ p(z|x) p̂(x) dx`, which is `p(z)` up to the kernel's
//! smoothing. So the `N` weights normalised as one set are a self-normalised importance sampler
//! of the posterior `p(x | z) ∝ p(z | x) p(x)` (a mixture of two consistent estimators, with
//! the mixing set by their own evidence), and the mean of the unnormalised weights over the set
//! is an honest estimate of the evidence, added to [`Belief::log_evidence`](haptic_core::Belief::log_evidence).
//! With `M = 0` (no contact reported, or a dual fraction of 0) the step is
//! [`BayesFilter::update_log_likelihood`]
//! by the reading's likelihood, bit for bit. The usual resampling threshold then applies.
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
//! use haptic_core::{BayesFilter, Belief, ContactSensor, Grid2, GridFrame, GridMarginal, Vector2, WallReadings};
//! use haptic_particle::{ParticleConfig, ParticleFilter, Proposal, WallContact};
//! use rand::SeedableRng;
//!
//! let frame = GridFrame::unit(Grid2::new(30, 20)?);
//! let config = ParticleConfig { particles: 300, ..ParticleConfig::default() }.bounded_by(frame);
//! let rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
//! let mut pf = ParticleFilter::from_prior(frame, GridMarginal::uniform(frame.grid()), config, rng)?;
//! pf.predict(&Vector2::new(-1.0, 0.0))?;
//! // The left wall is felt: a quarter of the particles are drawn on the first column.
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

use haptic_core::{BayesFilter, Error, EvidenceSource, Result};
use rand::Rng;

#[cfg(doc)]
use crate::ParticleConfig;
use crate::{
    ParticleFilter, ParticleState, Tangent, chunk_stream, for_chunks, silverman_bandwidth,
};

pub use walls::WallContact;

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
    fn sample(&self, rng: &mut rand_chacha::ChaCha8Rng) -> Option<(S, f64)>;
}

/// How a filter proposes its particles at a measurement (see the [module docs](self)).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Proposal {
    /// From the motion alone: the particles are moved, then weighed (the default).
    #[default]
    Motion,
    /// The manifold mixture: under a reported contact, a fraction `dual_fraction *
    /// contact_probability` of the particles drawn from the reading, weighed by a kernel
    /// density of the predicted particles of bandwidth `bandwidth` (a multiple of the weighted
    /// standard deviation per tangent axis; `None`: Silverman's rule).
    Manifold {
        /// The fraction of dual particles under a certain contact, in `[0, 1]`.
        dual_fraction: f64,
        /// The kernel bandwidth (finite, positive), or `None`.
        bandwidth: Option<f64>,
    },
}

impl Proposal {
    /// The dual fraction of [`Proposal::manifold`].
    pub const DEFAULT_DUAL_FRACTION: f64 = 0.25;

    /// The manifold mixture with the default dual fraction and Silverman's bandwidth.
    ///
    /// ```
    /// use haptic_particle::Proposal;
    /// assert_eq!(Proposal::manifold(), Proposal::Manifold { dual_fraction: 0.25, bandwidth: None });
    /// ```
    pub fn manifold() -> Self {
        Proposal::Manifold {
            dual_fraction: Self::DEFAULT_DUAL_FRACTION,
            bandwidth: None,
        }
    }

    /// Checks the parameters.
    pub(crate) fn validate(&self) -> Result<()> {
        if let Proposal::Manifold {
            dual_fraction,
            bandwidth,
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
        }
        Ok(())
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
        let n = self.particles.len();
        let dual = match proposal {
            Proposal::Motion => 0,
            Proposal::Manifold { dual_fraction, .. } => {
                let c = reading.contact_probability();
                let c = if c.is_nan() { 0.0 } else { c.clamp(0.0, 1.0) };
                ((dual_fraction * c * n as f64).round() as usize).min(n)
            }
        };
        let bandwidth = match proposal {
            Proposal::Manifold { bandwidth, .. } => bandwidth,
            Proposal::Motion => None,
        };
        if dual == 0 {
            return self.update_log_likelihood(&|s: &S| reading.log_likelihood(s));
        }
        self.mixture_update(reading, dual, bandwidth)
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

    /// The mixture step with `dual` dual particles (at least one).
    fn mixture_update<P>(&mut self, reading: &P, dual: usize, bandwidth: Option<f64>) -> Result<()>
    where
        P: DualProposal<S> + Sync + ?Sized,
    {
        let n = self.particles.len();
        let motion = n - dual;
        let (kde, mean) = self.predicted_density(bandwidth);
        let chunk = self.config.chunk;
        // The motion particles: ancestors by the weights, into the spare buffer's front.
        {
            let from = &self.particles;
            let (w, total, rng) = (&self.w, self.w_total, &mut self.rng);
            let out = &mut self.next[..motion];
            if !out.is_empty() {
                crate::resample::systematic_chunked(w, total, rng, chunk, out, |i| from[i]);
            }
        }
        // The dual particles, with their log weights, chunk by chunk from their own streams.
        let seed = self.rng.next_u64();
        let mut drawn: Vec<Option<(S, f64)>> = vec![None; dual];
        for_chunks(&mut drawn, chunk, |c, out| {
            let mut r = chunk_stream(seed, c);
            for slot in out.iter_mut() {
                *slot = reading.sample(&mut r).map(|(x, log_q)| {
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
            for_chunks(head, chunk, |c, ls| {
                for (k, l) in ls.iter_mut().enumerate() {
                    *l = reading.log_likelihood(&next[c * chunk + k]);
                }
            });
            for ((l, slot), d) in tail.iter_mut().zip(&drawn).zip(&mut self.next[motion..]) {
                if let Some((x, lw)) = *slot {
                    (*l, *d) = (lw, x);
                }
            }
        }
        let r = self.commit_mixture(&logs);
        self.log_scratch = logs;
        r
    }

    /// Makes the states in `next` the particles, with the unnormalised log weights `logs`
    /// (each particle `1 / N` of the set), or leaves the filter as it was.
    fn commit_mixture(&mut self, logs: &[f64]) -> Result<()> {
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
        let inv_n = 1.0 / logs.len() as f64;
        let (mut sum, mut sq) = (0.0, 0.0);
        for (w, &l) in self.next_w.iter_mut().zip(logs) {
            *w = (l - max).exp() * inv_n;
            sum += *w;
            sq += *w * *w;
        }
        std::mem::swap(&mut self.particles, &mut self.next);
        self.commit_weights(sum, sq, max, EvidenceSource::Measurement, true)
    }
}

#[cfg(test)]
mod tests;
