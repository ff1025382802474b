//! # haptic-particle
//!
//! Sequential importance resampling (SIR) and regularised particle filters over continuous 2D
//! positions (thesis, section 3.4: the regularised SIS filter of Arulampalam et al., "A tutorial
//! on particle filters for online nonlinear/non-Gaussian Bayesian tracking", IEEE TSP 50(2),
//! 2002, doi:10.1109/78.978374).
//!
//! ```
//! use haptic_core::{BayesFilter, Belief, Grid2, GridFrame, GridMarginal, Point2};
//! use haptic_particle::{ParticleConfig, ParticleFilter};
//! use rand::SeedableRng;
//!
//! let frame = GridFrame::new(Grid2::new(20, 10)?, 0.1, Point2::new(0.0, 0.0))?; // 2 m x 1 m
//! let prior = GridMarginal::uniform(frame.grid());
//! let config = ParticleConfig { particles: 5000, motion_sigma: 0.01, ..ParticleConfig::default() };
//! let rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
//! let mut pf = ParticleFilter::from_prior(frame, &prior, config, rng)?;
//!
//! pf.predict(&Point2::new(0.3, 0.0))?;
//! // "Nothing on my left for 1 m": the left half is unlikely.
//! pf.update(&|p: &Point2| if p.x < 1.0 { 0.05f64.ln() } else { 0.0 })?;
//! assert!(pf.map_estimate().x > 1.0);
//! assert!(pf.effective_sample_size() > 0.0);
//! # Ok::<(), haptic_core::Error>(())
//! ```
//!
//! ## The filter
//! Particles carry normalised weights. `predict` moves every particle by the measured displacement
//! plus Gaussian noise (`motion_sigma` per axis); particles that leave the optional bounds get
//! weight zero (the bounds are walls). `update` takes log-likelihoods, shifts them by their
//! maximum and multiplies the weights by the exponentials (log-sum-exp normalisation: no
//! magnitude of likelihood underflows the weights, and the log evidence is accumulated in log
//! space); [`ParticleFilter::update_likelihood`] is the same for linear likelihoods without the
//! per-particle logarithm. When the
//! effective sample size `1 / sum w^2` falls below `ess_fraction * N`, the particles are
//! resampled with the configured [`Scheme`] and, if `regularise` is set, jittered by a Gaussian
//! kernel of bandwidth `h * sd` per axis, with `h` by Silverman's rule for two dimensions,
//! `h = N^(-1/6)`, unless given (regularised resampling against sample depletion).
//!
//! Between steps the weights are kept normalised and linear: every update computes in log
//! space (log-likelihoods shifted by their maximum over the live particles, the log evidence
//! accumulated as a log), so the only weights that can round to zero are those below 1e-308 of
//! the largest, which no resampling scheme would select. [`ParticleFilter::log_weights`] gives
//! them as logarithms.
//!
//! ## Speed
//! One step of the peer task T3 (motion with noise, a box-edge likelihood, normalisation, ESS,
//! systematic resampling) takes 0.16 / 1.6 / 20 ms for 10^4 / 10^5 / 10^6 particles on one core
//! of the reference machine, 5.6x / 6.7x / 6.8x faster than the vectorised numpy step measured
//! in the same session (`benches/particle.rs`, `benches/REPORT.md`). Motion noise comes from a
//! 32-bit, 256-layer Marsaglia-Tsang ziggurat, two normals per 64-bit word of the ChaCha8
//! stream; the likelihood is evaluated in a loop of its own per chunk, so that nothing but the
//! loop is live across a call to `exp`; systematic resampling has no search and almost no
//! branch ([`Systematic`]).
//!
//! ## Randomness and parallelism
//! The RNG is passed in and owned by the filter; nothing else draws random numbers. Each motion
//! step draws one seed from it, and chunk `c` of [`ParticleConfig::chunk`] particles uses the
//! `rand_chacha` stream `c` of that seed, so a run is bit-identical whatever the number of
//! threads; with the `rayon` feature the motion and weighting passes run in parallel over
//! those chunks (serially when there is one chunk or one thread, where the hand-over to the
//! pool would only cost time).
//!
//! ## Exact or approximate
//! Everything here is a Monte Carlo approximation: marginals, evidence and entropy converge as
//! the number of particles grows (the test suite checks that, binned on a grid, 2 * 10^5
//! particles come within a stated total variation of the exact histogram filter). The
//! [`Belief`] queries bin the weighted particles on the filter's [`GridFrame`]:
//! [`Belief::marginal`] is that histogram, [`Belief::entropy`] its Shannon entropy over cells
//! (nats; the estimate documented by the thesis, eq. 3.5, needs a fitted mixture, which the
//! policy layer provides), and [`Belief::map_estimate`] the weighted mean of the particles in
//! the most probable cell.

mod normal;
mod resample;

use haptic_core::{
    BayesFilter, Belief, Error, EvidenceSource, GridFrame, GridMarginal, LogLikelihood, Point2,
    Result, SlamBelief, argmax,
};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub use resample::{Multinomial, Resampler, Residual, Scheme, Stratified, Systematic};

/// Parameters of a [`ParticleFilter`], validated at construction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParticleConfig {
    /// Number of particles.
    pub particles: usize,
    /// Standard deviation of the motion noise per axis, in metres.
    pub motion_sigma: f64,
    /// Resample when the effective sample size falls below this fraction of the particles
    /// (0: never; 1: after every update that makes the weights unequal).
    pub ess_fraction: f64,
    /// The resampling scheme.
    pub scheme: Scheme,
    /// Jitter the particles after resampling (regularised particle filter).
    pub regularise: bool,
    /// Kernel bandwidth, as a multiple of the weighted standard deviation per axis
    /// (`None`: Silverman's rule, `N^(-1/6)` in two dimensions).
    pub bandwidth: Option<f64>,
    /// Optional walls: particles outside `[min, max]` are impossible.
    pub bounds: Option<(Point2, Point2)>,
    /// Particles per random stream (fixed, so results do not depend on the thread count).
    pub chunk: usize,
}

impl Default for ParticleConfig {
    fn default() -> Self {
        ParticleConfig {
            particles: 10_000,
            motion_sigma: 0.0,
            ess_fraction: 0.5,
            scheme: Scheme::Systematic,
            regularise: false,
            bandwidth: None,
            bounds: None,
            chunk: 4096,
        }
    }
}

impl ParticleConfig {
    /// Whether `p` is inside the walls (everywhere, without them).
    fn inside(&self, p: &Point2) -> bool {
        self.bounds
            .is_none_or(|(lo, hi)| (lo.x..=hi.x).contains(&p.x) && (lo.y..=hi.y).contains(&p.y))
    }

    /// Whether an effective sample size calls for resampling (below `ess_fraction` of the
    /// particles, with a relative margin of 1e-9 so that equal weights never do).
    fn should_resample(&self, ess: f64) -> bool {
        let n = self.particles as f64;
        ess < self.ess_fraction * n - 1e-9 * n
    }

    fn validate(&self) -> Result<()> {
        let bad =
            |name: &'static str, reason: String| Err(Error::InvalidParameter { name, reason });
        if self.particles == 0 {
            return bad("particles", "at least one particle is needed".into());
        }
        if !(self.motion_sigma.is_finite() && self.motion_sigma >= 0.0) {
            return bad(
                "motion_sigma",
                format!("must be finite and non-negative, got {}", self.motion_sigma),
            );
        }
        if !(0.0..=1.0).contains(&self.ess_fraction) {
            return Err(Error::InvalidProbability {
                name: "ess_fraction",
                value: self.ess_fraction,
            });
        }
        if let Some(h) = self.bandwidth
            && !(h.is_finite() && h >= 0.0)
        {
            return bad(
                "bandwidth",
                format!("must be finite and non-negative, got {h}"),
            );
        }
        if let Some((lo, hi)) = self.bounds
            && !(lo.x <= hi.x
                && lo.y <= hi.y
                && [lo.x, lo.y, hi.x, hi.y].iter().all(|v| v.is_finite()))
        {
            return bad(
                "bounds",
                format!("{lo:?} .. {hi:?} is not an ordered finite box"),
            );
        }
        if self.chunk == 0 {
            return bad("chunk", "must be at least 1".into());
        }
        Ok(())
    }
}

/// A particle filter over 2D positions (see the crate docs). `R` is the random number generator
/// it was given.
#[derive(Clone, Debug)]
pub struct ParticleFilter<R> {
    frame: GridFrame,
    config: ParticleConfig,
    particles: Vec<Point2>,
    /// The weights (normalised between steps: `w_total` is 1 except inside an update that
    /// resamples), and the sum of squares of the normalised weights.
    w: Vec<f64>,
    w_total: f64,
    w_sq: f64,
    /// Scratch: the moved or resampled particles, and the next weights.
    next: Vec<Point2>,
    next_w: Vec<f64>,
    /// Scratch for log-likelihoods.
    log_scratch: Vec<f64>,
    /// Per-chunk results of the last weighting pass.
    sums: Vec<ChunkSums>,
    rng: R,
    log_evidence: f64,
    resamplings: usize,
}

/// Per-chunk results of a weighting pass.
#[derive(Clone, Copy, Debug)]
struct ChunkSums {
    sum: f64,
    squares: f64,
    /// First invalid index, or `usize::MAX`.
    bad: usize,
}

impl Default for ChunkSums {
    fn default() -> Self {
        ChunkSums {
            sum: 0.0,
            squares: 0.0,
            bad: usize::MAX,
        }
    }
}

/// Whether `jobs` chunks are worth handing to the thread pool: more than one chunk and more
/// than one thread (a pool of one only adds the hand-over; the results are the same either way,
/// as every chunk has its own stream).
#[cfg(feature = "rayon")]
fn in_parallel(jobs: usize) -> bool {
    jobs > 1 && rayon::current_num_threads() > 1
}

/// Runs `f(chunk_index, items)` over fixed-size chunks, in parallel with the `rayon` feature.
fn for_chunks<T: Send, F>(items: &mut [T], chunk: usize, f: F)
where
    F: Fn(usize, &mut [T]) + Sync + Send,
{
    #[cfg(feature = "rayon")]
    if in_parallel(items.len().div_ceil(chunk)) {
        use rayon::prelude::*;
        items
            .par_chunks_mut(chunk)
            .enumerate()
            .for_each(|(c, s)| f(c, s));
        return;
    }
    items
        .chunks_mut(chunk)
        .enumerate()
        .for_each(|(c, s)| f(c, s));
}

/// Runs `f(c, chunk_c, sums_c)` over chunk `c` of the scratch weights and entry `c` of the
/// per-chunk sums, in parallel with the `rayon` feature.
fn for_weight_chunks<F>(next_w: &mut [f64], sums: &mut [ChunkSums], chunk: usize, f: F)
where
    F: Fn(usize, &mut [f64], &mut ChunkSums) + Sync + Send,
{
    #[cfg(feature = "rayon")]
    if in_parallel(sums.len()) {
        use rayon::prelude::*;
        next_w
            .par_chunks_mut(chunk)
            .zip(sums.par_iter_mut())
            .enumerate()
            .for_each(|(c, (w, s))| f(c, w, s));
        return;
    }
    next_w
        .chunks_mut(chunk)
        .zip(sums.iter_mut())
        .enumerate()
        .for_each(|(c, (w, s))| f(c, w, s));
}

/// Stream `c` of the step's seed: the random numbers of chunk `c`.
fn chunk_stream(seed: u64, c: usize) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(c as u64);
    r
}

/// `ws[k] = w[k] * f(base + k, ps[k])` for one chunk, with the sum and the sum of squares (or
/// the first invalid index: negative, NaN or infinite) in `out`.
fn weigh_chunk<F: Fn(usize, &Point2) -> f64>(
    f: &F,
    base: usize,
    w: &[f64],
    ps: &[Point2],
    ws: &mut [f64],
    out: &mut ChunkSums,
) {
    // The new weights first, with nothing but the loop live across the calls of `f` (an
    // opaque `exp` in it would make running sums spill every time), then their sums in a
    // separate, vectorisable pass over the cached chunk.
    let mut ok = true;
    for (k, ((nw, p), &wi)) in ws.iter_mut().zip(ps).zip(w).enumerate() {
        let l = f(base + k, p);
        ok &= (l >= 0.0) & l.is_finite();
        *nw = wi * l;
    }
    let (mut s, mut q) = ([0.0; 4], [0.0; 4]);
    let mut quads = ws.chunks_exact(4);
    for nw in quads.by_ref() {
        for j in 0..4 {
            s[j] += nw[j];
            q[j] += nw[j] * nw[j];
        }
    }
    for nw in quads.remainder() {
        s[0] += nw;
        q[0] += nw * nw;
    }
    out.sum = (s[0] + s[1]) + (s[2] + s[3]);
    out.squares = (q[0] + q[1]) + (q[2] + q[3]);
    out.bad = if ok {
        usize::MAX
    } else {
        // Rare: evaluate again to name the first bad particle (the products can hide it, as
        // a negative likelihood times a zero weight is a zero).
        base + (0..ws.len())
            .position(|k| {
                let l = f(base + k, &ps[k]);
                !((l >= 0.0) & l.is_finite())
            })
            .unwrap_or(0)
    };
}

/// The totals over the chunks (added in chunk order, so the same for any thread count), or
/// the first invalid index.
fn chunk_totals(sums: &[ChunkSums]) -> std::result::Result<(f64, f64), usize> {
    match sums.iter().map(|s| s.bad).min() {
        Some(bad) if bad != usize::MAX => Err(bad),
        _ => Ok((
            sums.iter().map(|s| s.sum).sum(),
            sums.iter().map(|s| s.squares).sum(),
        )),
    }
}

/// The motion model of [`BayesFilter::predict`]: the displacement plus `N(0, sigma^2)` per
/// axis.
#[derive(Clone, Copy)]
struct GaussianMove {
    v: Point2,
    sigma: f64,
    normals: normal::Normals,
}

impl GaussianMove {
    /// Moves `src` into `dst` with draws from `r`; says whether every new position is finite.
    #[inline(always)]
    fn apply(&self, r: &mut ChaCha8Rng, src: &[Point2], dst: &mut [Point2]) -> bool {
        let (v, sigma) = (self.v, self.sigma);
        let mut probe = FiniteProbe::default();
        if sigma == 0.0 {
            for (p, q) in dst.iter_mut().zip(src) {
                *p = *q + v;
                probe.add(p);
            }
        } else {
            for (p, q) in dst.iter_mut().zip(src) {
                let (a, b) = self.normals.pair(r);
                *p = Point2::new(q.x + v.x + sigma * a, q.y + v.y + sigma * b);
                probe.add(p);
            }
        }
        probe.finite()
    }
}

/// Whether positions are all finite, at two floating-point operations each: `x - x` is zero
/// for every finite `x` and NaN for infinities and NaN, and NaN stays in a sum.
#[derive(Clone, Copy, Default)]
struct FiniteProbe(f64);

impl FiniteProbe {
    #[inline(always)]
    #[expect(
        clippy::eq_op,
        reason = "x - x is the test: 0 when finite, NaN otherwise"
    )]
    fn add(&mut self, p: &Point2) {
        self.0 += (p.x - p.x) + (p.y - p.y);
    }

    fn finite(self) -> bool {
        self.0 == 0.0
    }
}

impl<R: Rng> ParticleFilter<R> {
    /// `config.particles` particles drawn from a grid prior: a cell by its mass, then a point
    /// uniformly inside it.
    pub fn from_prior(
        frame: GridFrame,
        prior: &GridMarginal,
        config: ParticleConfig,
        mut rng: R,
    ) -> Result<Self> {
        config.validate()?;
        frame.grid().ensure_same(&prior.grid())?;
        let mut cells = Vec::new();
        Multinomial.resample(prior.mass(), config.particles, &mut rng, &mut cells);
        let h = frame.cell_size();
        let particles: Vec<Point2> = cells
            .iter()
            .map(|&i| {
                let c = frame.world_from_cell(frame.grid().cell(i));
                Point2::new(
                    c.x + h * (rng.random::<f64>() - 0.5),
                    c.y + h * (rng.random::<f64>() - 0.5),
                )
            })
            .collect();
        Self::from_particles(frame, particles, config, rng)
    }

    /// A filter from equally weighted particles (their number overrides `config.particles`).
    pub fn from_particles(
        frame: GridFrame,
        particles: Vec<Point2>,
        mut config: ParticleConfig,
        rng: R,
    ) -> Result<Self> {
        if particles.is_empty() {
            return Err(Error::EmptyPrior {
                what: "the particle set".into(),
            });
        }
        if let Some(p) = particles
            .iter()
            .find(|p| !(p.x.is_finite() && p.y.is_finite()))
        {
            return Err(Error::InvalidParameter {
                name: "particles",
                reason: format!("positions must be finite, got {p:?}"),
            });
        }
        config.particles = particles.len();
        config.validate()?;
        let n = particles.len();
        Ok(ParticleFilter {
            frame,
            config,
            next: particles.clone(),
            particles,
            w: vec![1.0 / n as f64; n],
            w_total: 1.0,
            w_sq: 1.0 / n as f64,
            next_w: vec![0.0; n],
            log_scratch: Vec::new(),
            sums: vec![ChunkSums::default(); n.div_ceil(config.chunk)],
            rng,
            log_evidence: 0.0,
            resamplings: 0,
        })
    }

    /// The particles.
    pub fn particles(&self) -> &[Point2] {
        &self.particles
    }

    /// Their normalised weights.
    pub fn weights(&self) -> &[f64] {
        &self.w
    }

    /// Their normalised weights as natural logarithms (`-inf` for weight zero).
    pub fn log_weights(&self) -> Vec<f64> {
        self.w.iter().map(|w| w.ln()).collect()
    }

    /// The parameters.
    pub fn config(&self) -> ParticleConfig {
        self.config
    }

    /// The reporting frame.
    pub fn frame(&self) -> GridFrame {
        self.frame
    }

    /// How many times the filter has resampled.
    pub fn resamplings(&self) -> usize {
        self.resamplings
    }

    /// `1 / sum w^2`.
    pub fn effective_sample_size(&self) -> f64 {
        1.0 / self.w_sq
    }

    /// Weighted mean and standard deviation per axis.
    pub fn moments(&self) -> (Point2, Point2) {
        let (mut m, mut s) = (Point2::default(), Point2::default());
        let inv = 1.0 / self.w_total;
        for (p, &w) in self.particles.iter().zip(&self.w) {
            m.x += inv * w * p.x;
            m.y += inv * w * p.y;
        }
        for (p, &w) in self.particles.iter().zip(&self.w) {
            s.x += inv * w * (p.x - m.x).powi(2);
            s.y += inv * w * (p.y - m.y).powi(2);
        }
        (m, Point2::new(s.x.sqrt(), s.y.sqrt()))
    }

    /// Resamples now with the configured scheme (and jitter, if regularised), whatever the ESS.
    pub fn resample(&mut self) {
        let n = self.config.particles;
        let sd = if self.config.regularise {
            self.moments().1
        } else {
            Point2::default()
        };
        // Straight into the spare buffer, from the weights as they are (no normalisation pass).
        let from = &self.particles;
        let (w, total) = (&self.w, self.w_total);
        (self.config.scheme).fill(w, total, &mut self.rng, &mut self.next, |i| from[i]);
        std::mem::swap(&mut self.particles, &mut self.next);
        if self.config.regularise {
            let h = self
                .config
                .bandwidth
                .unwrap_or_else(|| (n as f64).powf(-1.0 / 6.0));
            let (sx, sy) = (h * sd.x, h * sd.y);
            let seed = self.rng.next_u64();
            let config = self.config;
            let normals = normal::Normals::new();
            for_chunks(&mut self.particles, self.config.chunk, |c, ps| {
                let mut r = chunk_stream(seed, c);
                for p in ps {
                    let mut q = *p;
                    let (a, b) = normals.pair(&mut r);
                    q.x += sx * a;
                    q.y += sy * b;
                    // Jitter never carries a particle through a wall.
                    if config.inside(&q) {
                        *p = q;
                    }
                }
            });
        }
        self.w.fill(1.0 / n as f64);
        self.w_total = 1.0;
        self.w_sq = 1.0 / n as f64;
        self.resamplings += 1;
    }

    /// Makes `next_w` (unnormalised weights with sum `sum` and sum of squares `sq`, scaled by
    /// `exp(log_scale)`) the weights, or leaves the filter as it was when they sum to zero.
    /// Resamples when the effective sample size `sum^2 / sq` falls below the threshold (and
    /// `may_resample`), skipping the normalisation the resampling would undo.
    fn commit_weights(
        &mut self,
        sum: f64,
        sq: f64,
        log_scale: f64,
        during: EvidenceSource,
        may_resample: bool,
    ) -> Result<()> {
        if !(sum > 0.0 && sum.is_finite()) {
            return Err(Error::ZeroEvidence { during });
        }
        self.log_evidence += log_scale + sum.ln();
        std::mem::swap(&mut self.w, &mut self.next_w);
        if may_resample && self.config.should_resample(sum * sum / sq) {
            self.w_total = sum;
            self.resample();
            return Ok(());
        }
        let inv = 1.0 / sum;
        self.w.iter_mut().for_each(|w| *w *= inv);
        self.w_total = 1.0;
        self.w_sq = sq * inv * inv;
        Ok(())
    }

    /// `next_w[i] = w[i] * f(i, particles[i])` over fixed chunks; returns the sum and the sum of
    /// squares (added in chunk order, so the same for any thread count), or the first index
    /// where `f` was invalid (negative, NaN or infinite).
    fn reweigh<F: Fn(usize, &Point2) -> f64 + Sync>(
        &mut self,
        f: F,
    ) -> std::result::Result<(f64, f64), usize> {
        let chunk = self.config.chunk;
        let (w, particles) = (&self.w, &self.particles);
        for_weight_chunks(&mut self.next_w, &mut self.sums, chunk, |c, ws, out| {
            let base = c * chunk;
            let end = base + ws.len();
            weigh_chunk(&f, base, &w[base..end], &particles[base..end], ws, out);
        });
        chunk_totals(&self.sums)
    }

    /// Multiplies the weights by a linear likelihood (finite, non-negative) and renormalises:
    /// the fast path for bounded likelihoods, with no logarithm per particle.
    pub fn update_likelihood<F: Fn(&Point2) -> f64 + Sync>(&mut self, likelihood: F) -> Result<()> {
        let r = self.reweigh(|_, p| likelihood(p));
        let (sum, sq) = r.map_err(|index| Error::InvalidLikelihood {
            index,
            value: likelihood(&self.particles[index]),
        })?;
        self.commit_weights(sum, sq, 0.0, EvidenceSource::Measurement, true)
    }

    /// Log-likelihoods are shifted by their maximum over the particles with weight before one
    /// exponential each, so neither large nor tiny magnitudes lose the weights (any model,
    /// borrowed or owned; [`BayesFilter::update`] calls this).
    pub fn update_log_likelihood(
        &mut self,
        model: &(dyn LogLikelihood<Point2> + Sync),
    ) -> Result<()> {
        let chunk = self.config.chunk;
        let particles = &self.particles;
        let mut logs = std::mem::take(&mut self.log_scratch);
        logs.resize(particles.len(), 0.0);
        for_chunks(&mut logs, chunk, |c, ls| {
            for (k, l) in ls.iter_mut().enumerate() {
                *l = model.log_likelihood(&particles[c * chunk + k]);
            }
        });
        let max = match haptic_core::logspace::max_log_likelihood(&self.w, &logs) {
            Ok(max) => max,
            Err(e) => {
                self.log_scratch = logs;
                return Err(e);
            }
        };
        // `min(0)` only matters for particles of weight zero, whose log-likelihood may exceed
        // the shift by any amount: their factor must not overflow into `0 * inf`.
        let r = self.reweigh(|i, _| (logs[i] - max).min(0.0).exp());
        self.log_scratch = logs;
        let (sum, sq) = r.map_err(|index| Error::InvalidLikelihood {
            index,
            value: f64::NAN,
        })?;
        self.commit_weights(sum, sq, max, EvidenceSource::Measurement, true)
    }

    /// A sampled motion model: every particle moves to `motion(rng, position)`, drawing from
    /// the per-chunk stream (so runs stay bit-identical for any thread count). Particles that
    /// leave the bounds get weight zero; if none is left the filter is unchanged and the
    /// evidence error is returned.
    pub fn predict_with<F>(&mut self, motion: F) -> Result<()>
    where
        F: Fn(&mut ChaCha8Rng, Point2) -> Point2 + Sync,
    {
        self.move_particles(|r, src, dst| {
            let mut probe = FiniteProbe::default();
            for (p, q) in dst.iter_mut().zip(src) {
                *p = motion(r, *q);
                probe.add(p);
            }
            probe.finite()
        })
    }

    /// The motion of [`BayesFilter::predict`] by `v`, or `None` when it changes nothing.
    fn gaussian_move(&self, v: &Point2) -> Result<Option<GaussianMove>> {
        v.ensure_finite("displacement")?;
        let sigma = self.config.motion_sigma;
        Ok(
            (*v != Point2::default() || sigma != 0.0).then(|| GaussianMove {
                v: *v,
                sigma,
                normals: normal::Normals::new(),
            }),
        )
    }

    /// The error for a motion that left a particle at a non-finite position (in `next`).
    fn non_finite_move(&self) -> Error {
        let bad = self
            .next
            .iter()
            .position(|p| !(p.x.is_finite() && p.y.is_finite()))
            .unwrap_or(0);
        Error::InvalidParameter {
            name: "motion",
            reason: format!("moved particle {bad} to a non-finite position"),
        }
    }

    /// The motion step: `pass(stream, from, to)` moves one chunk of particles and says whether
    /// every new position is finite; then the walls and the resampling threshold apply.
    fn move_particles<F>(&mut self, pass: F) -> Result<()>
    where
        F: Fn(&mut ChaCha8Rng, &[Point2], &mut [Point2]) -> bool + Sync,
    {
        let seed = self.rng.next_u64();
        let chunk = self.config.chunk;
        let from = &self.particles;
        let finite = std::sync::atomic::AtomicBool::new(true);
        for_chunks(&mut self.next, chunk, |c, ps| {
            if !pass(
                &mut chunk_stream(seed, c),
                &from[c * chunk..c * chunk + ps.len()],
                ps,
            ) {
                finite.store(false, std::sync::atomic::Ordering::Relaxed);
            }
        });
        if !finite.into_inner() {
            return Err(self.non_finite_move());
        }
        if self.config.bounds.is_some() {
            let (mut sum, mut sq) = (0.0, 0.0);
            for ((nw, &w), p) in self.next_w.iter_mut().zip(&self.w).zip(&self.next) {
                *nw = if self.config.inside(p) { w } else { 0.0 };
                sum += *nw;
                sq += *nw * *nw;
            }
            // Resample after the particles move in, not before.
            self.commit_weights(sum, sq, 0.0, EvidenceSource::Motion, false)?;
        }
        std::mem::swap(&mut self.particles, &mut self.next);
        if self.config.bounds.is_some() && self.config.should_resample(self.effective_sample_size())
        {
            self.resample();
        }
        Ok(())
    }

    /// Binned weights on the frame (row-major), and the total weight inside it.
    fn binned(&self) -> (Vec<f64>, f64) {
        let mut w = vec![0.0; self.frame.grid().len()];
        let mut total = 0.0;
        for (p, &v) in self.particles.iter().zip(&self.w) {
            if let Some(c) = self.frame.cell_from_world(*p) {
                w[self.frame.grid().index(c)] += v;
                total += v;
            }
        }
        (w, total)
    }
}

impl<R: Rng> Belief for ParticleFilter<R> {
    type State = Point2;

    /// The weighted mean of the particles in the most probable cell of the binned belief.
    fn map_estimate(&self) -> Point2 {
        let (w, total) = self.binned();
        if total <= 0.0 {
            return self.moments().0;
        }
        let cell = self.frame.grid().cell(argmax(&w));
        let (mut s, mut acc) = (Point2::default(), 0.0);
        for (p, &v) in self.particles.iter().zip(&self.w) {
            if self.frame.cell_from_world(*p) == Some(cell) {
                s = s + *p * v;
                acc += v;
            }
        }
        s * (1.0 / acc)
    }

    /// Shannon entropy (nats) of the particles binned on the frame.
    fn entropy(&self) -> f64 {
        self.marginal().entropy()
    }

    fn log_evidence(&self) -> f64 {
        self.log_evidence
    }

    /// The particles' weights binned on the frame's cells (uniform if none lies inside it).
    fn marginal(&self) -> GridMarginal {
        let (w, total) = self.binned();
        if total > 0.0 {
            GridMarginal::from_weights(self.frame.grid(), w).expect("binned weights are valid")
        } else {
            GridMarginal::uniform(self.frame.grid())
        }
    }
}

/// A localisation filter is a SLAM belief with no objects, so generic SLAM code (such as
/// [`haptic_core::scenario::Scenario::replay_with`]) can drive it.
impl<R: Rng> SlamBelief for ParticleFilter<R> {
    fn num_objects(&self) -> usize {
        0
    }

    fn object_marginal(&self, index: usize) -> Result<GridMarginal> {
        Err(Error::NoSuchObject { index, count: 0 })
    }
}

impl<R: Rng> BayesFilter for ParticleFilter<R> {
    /// A measured displacement in metres.
    type Control = Point2;
    /// Any measurement model over world points.
    type Measurement = dyn LogLikelihood<Point2> + Sync;
    type Error = Error;

    fn predict(&mut self, v: &Point2) -> Result<()> {
        match self.gaussian_move(v)? {
            Some(m) => self.move_particles(|r, src, dst| m.apply(r, src, dst)),
            None => Ok(()),
        }
    }

    fn update(&mut self, model: &(dyn LogLikelihood<Point2> + Sync)) -> Result<()> {
        self.update_log_likelihood(model)
    }
}
