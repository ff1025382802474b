//! # haptic-particle
//!
//! Sequential importance resampling (SIR) and regularised particle filters over any state:
//! points in the plane or in space, SE(2) poses, or a type of your own (thesis, section 3.4:
//! the regularised SIS filter of Arulampalam et al., "A tutorial on particle filters for online
//! nonlinear/non-Gaussian Bayesian tracking", IEEE TSP 50(2), 2002, doi:10.1109/78.978374).
//!
//! ```
//! use haptic_core::{BayesFilter, Belief, Grid2, GridFrame, GridMarginal, Point2, Vector2};
//! use haptic_particle::{ParticleConfig, ParticleFilter};
//! use rand::SeedableRng;
//!
//! let frame = GridFrame::new(Grid2::new(20, 10)?, 0.1, Point2::new(0.0, 0.0))?; // 2 m x 1 m
//! let prior = GridMarginal::uniform(frame.grid());
//! let config = ParticleConfig { particles: 5000, motion_sigma: 0.01, ..ParticleConfig::default() };
//! let rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
//! let mut pf = ParticleFilter::from_prior(frame, prior, config, rng)?;
//!
//! pf.predict(&Vector2::new(0.3, 0.0))?;
//! // "Nothing on my left for 1 m": the left half is unlikely.
//! pf.update_log_likelihood(&|p: &Point2| if p.x < 1.0 { 0.05f64.ln() } else { 0.0 })?;
//! assert!(pf.map_estimate().x > 1.0);
//! assert!(pf.effective_sample_size() > 0.0);
//! # Ok::<(), haptic_core::Error>(())
//! ```
//!
//! ## States
//! A filter is a [`ParticleFilter<S, R, D>`](ParticleFilter): particles of state `S`
//! ([`ParticleState<D>`]), a random number generator `R`, and a `D`-dimensional
//! [`GridFrame`] its marginals are reported on (`D = 2` unless said). The state says how it
//! moves ([`BayesFilter::Control`] is its [`ParticleState::Motion`]), how noise and jitter are
//! applied on its tangent space of dimension `d`, and where it lies on the frame
//! ([`Position`](haptic_core::Position)). Built in:
//!
//! | state | motion | tangent `d` | binned by |
//! |---|---|---|---|
//! | `Point<D>` ([`Point2`](haptic_core::Point2), [`Point3`](haptic_core::Point3)); alias [`PointFilter`] | a displacement [`Vector<D>`](haptic_core::Vector) | `D` | itself |
//! | [`Isometry2`] (SE(2)); alias [`PoseFilter`] | a body-frame rigid motion, `pose * delta` | 3: `(x, y, theta)` | its translation |
//!
//! Point filters start from a grid prior ([`ParticleFilter::from_prior`]: a cell by its mass,
//! then uniform inside it); pose filters from a grid prior and a heading range
//! ([`ParticleFilter::from_prior_with_headings`]); any filter from a set of particles
//! ([`ParticleFilter::from_particles`]). The constructors infer the state and the dimension
//! from their arguments.
//!
//! ## SE(2)
//! A pose moves by `pose * delta`: `delta.translation` along the current heading, then a turn
//! by `delta`'s angle. The motion noise is on the tangent `(x, y, theta)` of that body-frame
//! motion, with [`ParticleConfig::motion_sigma`] on `x` and `y` and
//! [`ParticleConfig::heading_sigma`] on `theta`; the regularisation jitter translates in the
//! world frame and turns. Headings are kept in `(-pi, pi]` ([`heading`], [`wrap_angle`]),
//! averaged by their circular mean (the MAP estimate is the mean position of the particles in
//! the most probable cell and their circular-mean heading) and spread by the circular standard
//! deviation. The marginal is over positions: the heading is integrated out.
//!
//! ```
//! use haptic_core::{BayesFilter, Belief, Cell, Grid2, GridFrame, GridMarginal, Isometry2, Point2, Vector2};
//! use haptic_particle::{ParticleConfig, ParticleFilter, heading};
//! use rand::SeedableRng;
//! use std::f64::consts::PI;
//!
//! let frame = GridFrame::new(Grid2::new(40, 30)?, 0.1, Point2::origin())?; // a 4 m x 3 m room
//! let prior = GridMarginal::uniform_box(frame.grid(), Cell::new(0, 0), Cell::new(9, 29))?;
//! let config = ParticleConfig {
//!     particles: 4000,
//!     motion_sigma: 0.01,
//!     heading_sigma: 0.02,
//!     bounds: Some((Point2::origin(), Point2::new(4.0, 3.0))),
//!     ..ParticleConfig::default()
//! };
//! let rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
//! let mut pf = ParticleFilter::from_prior_with_headings(frame, prior, -PI..PI, config, rng)?;
//! // A compass says "facing about +y"; then half a metre forward in the body frame.
//! pf.update_log_likelihood(&|p: &Isometry2| -(heading(p) - PI / 2.0).powi(2) / 0.02)?;
//! pf.predict(&Isometry2::new(Vector2::new(0.5, 0.0), 0.0))?;
//! let map = pf.map_estimate();
//! assert!((heading(&map) - PI / 2.0).abs() < 0.2);
//! assert!(map.translation.x < 1.2);
//! # Ok::<(), haptic_core::Error>(())
//! ```
//!
//! ### A robot with a bumper in a known room
//! With [`haptic_core::world_map`], the room and its boxes in metres stop every particle's
//! commanded move where its footprint meets them, and the bumper's readings weigh the poses.
//! A disc robot of radius 0.2 m in a 4 m x 3 m room with a box, not knowing where it starts:
//!
//! ```
//! use haptic_core::sensing::AxisBox;
//! use haptic_core::world_map::{Bumper, WorldMap};
//! use haptic_core::{BayesFilter, Belief, Grid2, GridFrame, GridMarginal, Isometry2, Point2, Vector2};
//! use haptic_particle::{ParticleConfig, ParticleFilter};
//! use rand::SeedableRng;
//! use std::f64::consts::{FRAC_PI_2, PI};
//!
//! let room = AxisBox::new(Point2::new(0.0, 0.0), Point2::new(4.0, 3.0))?;
//! let world = WorldMap::new(room, vec![AxisBox::new(Point2::new(1.5, 1.0), Point2::new(2.5, 2.0))?])?;
//! let (radius, bumper) = (0.2, Bumper::new(0.05, 0.95, 0.05)?);
//! let frame = GridFrame::new(Grid2::new(40, 30)?, 0.1, Point2::origin())?;
//! let config = ParticleConfig { particles: 2000, ..ParticleConfig::default() };
//! let (prior, rng) = (GridMarginal::uniform(frame.grid()), rand_chacha::ChaCha8Rng::seed_from_u64(3));
//! let mut pf = ParticleFilter::from_prior_with_headings(frame, prior, -PI..PI, config, rng)?;
//! let fits = |p: &Isometry2| world.is_free_disc(Point2::from(p.translation.vector), radius);
//! pf.update_log_likelihood(&|p: &Isometry2| if fits(p) { 0.0 } else { f64::NEG_INFINITY })?;
//!
//! let mut truth = Isometry2::new(Vector2::new(0.5, 1.5), 0.0);
//! let (ahead, turn) = (Isometry2::new(Vector2::new(3.0, 0.0), 0.0), Isometry2::new(Vector2::zeros(), FRAC_PI_2));
//! for step in [ahead, turn, ahead, turn, ahead, turn, ahead, turn, ahead] {
//!     truth = world.move_pose_until_blocked(&truth, &step, radius)?; // it stops at what it meets
//!     pf.predict_with(|_, p| world.move_pose_until_blocked(&p, &step, radius).unwrap_or(p))?;
//!     let felt = world.pose_bumper_expected(&truth, radius, bumper.reach()).map(Some);
//!     pf.update_log_likelihood(&world.pose_bumper_log_likelihood(radius, bumper, felt))?;
//! }
//! let found = pf.map_estimate().translation.vector - truth.translation.vector;
//! assert!(found.norm() < 0.3, "{found:?}");
//! # Ok::<(), haptic_core::Error>(())
//! ```
//!
//! ## The filter
//! Particles carry normalised weights. `predict` moves every particle by the state's motion
//! plus Gaussian noise on its tangent space ([`ParticleState::noise_sd`]); particles whose
//! position leaves the optional bounds get weight zero (the bounds are walls). Measurements
//! come in as log-likelihoods over the state ([`BayesFilter::update_log_likelihood`], the one
//! way in; [`BayesFilter::update`] takes the same as a trait object): they are shifted by their
//! maximum and the weights multiplied by the exponentials (log-sum-exp normalisation: no
//! magnitude of likelihood underflows the weights, and the log evidence is accumulated in log
//! space); [`ParticleFilter::update_likelihood`] is the fast path for linear likelihoods,
//! without the per-particle logarithm. When the effective sample size `1 / sum w^2` falls
//! below `ess_fraction * N`, the particles are resampled with the configured [`Scheme`] and,
//! if `regularise` is set, jittered on the tangent space by a Gaussian kernel of bandwidth
//! `h * sd` per tangent axis, with `h` by Silverman's rule for `d` dimensions,
//! `h = N^(-1/(d+4))` ([`silverman_bandwidth`]; `N^(-1/6)` for points in the plane), unless
//! given (regularised resampling against sample depletion).
//!
//! Between steps the weights are kept normalised and linear: every update computes in log
//! space (log-likelihoods shifted by their maximum over the live particles, the log evidence
//! accumulated as a log), so the only weights that can round to zero are those below 1e-308 of
//! the largest, which no resampling scheme would select. [`ParticleFilter::log_weights`] gives
//! them as logarithms.
//!
//! ## Speed
//! One particle step (2D points: motion with noise, a box-edge likelihood,
//! normalisation, ESS, systematic resampling) takes 0.16 / 1.6 / 20 ms for 10^4 / 10^5 / 10^6
//! particles on one core of the reference machine, 5.6x / 6.7x / 6.8x faster than the
//! vectorised numpy step measured in the same run (`benches/particle.rs`,
//! `benches/REPORT.md`); the generic filter is as fast as the 2D-only one it replaced
//! (0.20 / 2.3 / 20 ms against 0.22 / 2.0 / 22 ms, measured back to back on a slower day).
//! Motion noise comes from a 32-bit, 256-layer Marsaglia-Tsang ziggurat,
//! two normals per 64-bit word of the ChaCha8 stream (a tangent of odd dimension leaves the
//! second half of its last word unused); the likelihood is evaluated in a loop of its own per
//! chunk, so that nothing but the loop is live across a call to `exp`; systematic resampling
//! has no search and almost no branch ([`Systematic`]). For 2D points the motion pass
//! does the arithmetic of a filter written for 2D points alone: the same draws, and the
//! finiteness check as a running sum of `x - x` compared once per chunk
//! ([`ParticleState::finite_probe`]).
//!
//! ## Randomness and parallelism
//! The RNG is passed in and owned by the filter; nothing else draws random numbers. Each motion
//! step draws one seed from it, and chunk `c` of [`ParticleConfig::chunk`] particles uses the
//! `rand_chacha` stream `c` of that seed, so a run is bit-identical whatever the number of
//! threads; with the `rayon` feature the motion and weighting passes run in parallel over
//! those chunks (serially when there is one chunk or one thread, where the hand-over to the
//! pool would only cost time). Every state draws its noise in tangent-axis order from the same
//! streams; 2D points consume them exactly as the 2D-only filter did, so their runs are
//! unchanged.
//!
//! ## Exact or approximate
//! Everything here is a Monte Carlo approximation: marginals, evidence and entropy converge as
//! the number of particles grows (the test suite checks that, binned on a grid, 2 * 10^5
//! particles come within a stated total variation of the exact histogram filter, and that 3D
//! points reproduce a Gaussian posterior). The [`Belief`] queries bin the weighted particles
//! by position on the filter's [`GridFrame`]: [`Belief::marginal`] is that histogram,
//! [`Belief::entropy`] its Shannon entropy over cells (nats; the estimate documented by the
//! thesis, eq. 3.5, needs a fitted mixture, which the policy layer provides), and
//! [`Belief::map_estimate`] the weighted mean ([`ParticleState::moments`]) of the particles in
//! the most probable cell.
//!
//! With the `serde` feature, [`ParticleFilter`] serialises its state (frame, configuration,
//! particles, weights, the generator's state, log evidence, resamplings, map) when its state type and
//! generator do (`Point2`, `Point3`, `Isometry2`, and `ChaCha8Rng`, whose `serde` feature this
//! feature enables), and restores it bit for bit through `haptic_core::checkpoint`: a restored
//! filter draws the same random numbers the original would have. The spare buffers are rebuilt
//! on load.

pub mod dual;
mod normal;
mod on_map;
mod resample;
mod scenario;
mod state;

#[cfg(feature = "serde")]
mod checkpoint;

use haptic_core::{
    BayesFilter, Belief, Error, EvidenceSource, GridFrame, GridMarginal, Isometry2, LogLikelihood,
    Point, Result, SlamBelief, argmax, map::GridMap,
};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub use dual::{DualProposal, Proposal, WallContact};
pub use resample::{Multinomial, Resampler, Residual, Scheme, Stratified, Systematic};
pub use state::{ParticleState, Tangent, heading, wrap_angle};

/// A particle filter over points in `D` dimensions.
pub type PointFilter<R, const D: usize = 2> = ParticleFilter<Point<D>, R, D>;

/// A particle filter over SE(2) poses, binned on a 2D frame by their translation.
pub type PoseFilter<R> = ParticleFilter<Isometry2, R, 2>;

/// Silverman's rule of thumb for the kernel bandwidth of `n` particles in a tangent space of
/// dimension `dim`, as a multiple of the standard deviation per axis: `n^(-1/(dim + 4))`
/// (`n^(-1/6)` for points in the plane).
///
/// ```
/// assert_eq!(haptic_particle::silverman_bandwidth(64, 2), 0.5);
/// assert_eq!(haptic_particle::silverman_bandwidth(128, 3), 0.5);
/// ```
pub fn silverman_bandwidth(n: usize, dim: usize) -> f64 {
    (n as f64).powf(-1.0 / (dim + 4) as f64)
}

/// Parameters of a [`ParticleFilter`] on a `D`-dimensional frame, validated at construction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParticleConfig<const D: usize = 2> {
    /// Number of particles.
    pub particles: usize,
    /// Standard deviation of the motion noise per translation axis, in metres (every tangent
    /// axis of a point state).
    pub motion_sigma: f64,
    /// Standard deviation of the heading noise of SE(2) motions, in radians (unused by point
    /// states; see [`ParticleState::noise_sd`]).
    pub heading_sigma: f64,
    /// Resample when the effective sample size falls below this fraction of the particles
    /// (0: never; 1: after every update that makes the weights unequal).
    pub ess_fraction: f64,
    /// The resampling scheme.
    pub scheme: Scheme,
    /// Jitter the particles after resampling (regularised particle filter).
    pub regularise: bool,
    /// Kernel bandwidth, as a multiple of the weighted standard deviation per tangent axis
    /// (`None`: Silverman's rule, [`silverman_bandwidth`], `N^(-1/(d+4))` for a tangent of
    /// dimension `d`).
    pub bandwidth: Option<f64>,
    /// Optional walls: particles whose position is outside the box `[min, max]` are
    /// impossible.
    pub bounds: Option<(Point<D>, Point<D>)>,
    /// Particles per random stream (fixed, so results do not depend on the thread count).
    pub chunk: usize,
    /// How the scenario steps of point filters propose particles under a wall contact
    /// ([`Proposal::Motion`], the default: from the motion alone; see [`dual`]).
    pub proposal: Proposal,
}

impl<const D: usize> Default for ParticleConfig<D> {
    fn default() -> Self {
        ParticleConfig {
            particles: 10_000,
            motion_sigma: 0.0,
            heading_sigma: 0.0,
            ess_fraction: 0.5,
            scheme: Scheme::Systematic,
            regularise: false,
            bandwidth: None,
            bounds: None,
            chunk: 4096,
            proposal: Proposal::Motion,
        }
    }
}

impl<const D: usize> ParticleConfig<D> {
    /// The configuration with [`ParticleConfig::bounds`] the box of `frame`'s cells,
    /// `[origin, origin + extent)` along each axis (the bounds are closed: the top is the last
    /// float below the far edge), so that a particle outside every cell is impossible, as a
    /// hypothesis off the grid is for the grid backends.
    ///
    /// ```
    /// use haptic_core::{Grid2, GridFrame, Point2};
    /// use haptic_particle::ParticleConfig;
    ///
    /// let frame = GridFrame::unit(Grid2::new(4, 3)?);
    /// let (lo, hi) = ParticleConfig::default().bounded_by(frame).bounds.unwrap();
    /// assert_eq!(lo, Point2::new(0.0, 0.0));
    /// assert_eq!(hi, Point2::new(4.0f64.next_down(), 3.0f64.next_down()));
    /// # Ok::<(), haptic_core::Error>(())
    /// ```
    pub fn bounded_by(self, frame: GridFrame<D>) -> Self {
        let (lo, hi) = frame.bounds();
        ParticleConfig {
            bounds: Some((lo, hi.map(f64::next_down))),
            ..self
        }
    }

    /// Whether `p` is inside the walls (everywhere, without them).
    #[inline]
    fn inside(&self, p: &Point<D>) -> bool {
        self.bounds
            .is_none_or(|(lo, hi)| (0..D).all(|k| (lo[k]..=hi[k]).contains(&p[k])))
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
        for (name, sigma) in [
            ("motion_sigma", self.motion_sigma),
            ("heading_sigma", self.heading_sigma),
        ] {
            if !(sigma.is_finite() && sigma >= 0.0) {
                return bad(
                    name,
                    format!("must be finite and non-negative, got {sigma}"),
                );
            }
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
            && !(0..D).all(|k| lo[k] <= hi[k] && lo[k].is_finite() && hi[k].is_finite())
        {
            return bad(
                "bounds",
                format!("{lo:?} .. {hi:?} is not an ordered finite box"),
            );
        }
        if self.chunk == 0 {
            return bad("chunk", "must be at least 1".into());
        }
        self.proposal.validate()
    }
}

/// A particle filter over states `S` (see the crate docs), reporting on a `D`-dimensional
/// [`GridFrame`]. `R` is the random number generator it was given.
#[derive(Clone, Debug)]
pub struct ParticleFilter<S, R, const D: usize = 2> {
    frame: GridFrame<D>,
    config: ParticleConfig<D>,
    particles: Vec<S>,
    /// The weights (normalised between steps: `w_total` is 1 except inside an update that
    /// resamples), and the sum of squares of the normalised weights.
    w: Vec<f64>,
    w_total: f64,
    w_sq: f64,
    /// Scratch: the moved or resampled particles, and the next weights.
    next: Vec<S>,
    next_w: Vec<f64>,
    /// Scratch for log-likelihoods.
    log_scratch: Vec<f64>,
    /// Per-chunk results of the last weighting pass.
    sums: Vec<ChunkSums>,
    rng: R,
    log_evidence: f64,
    resamplings: usize,
    /// The known map of the scenario steps (empty: the bare room).
    map: GridMap<D>,
}

/// Per-chunk results of a weighting pass.
#[derive(Clone, Copy, Debug)]
struct ChunkSums {
    sum: f64,
    squares: f64,
    /// First invalid index, or `usize::MAX`.
    bad: usize,
    /// Whether some product of a positive weight and a positive likelihood fell below the
    /// normal range.
    lost: bool,
}

impl Default for ChunkSums {
    fn default() -> Self {
        ChunkSums {
            sum: 0.0,
            squares: 0.0,
            bad: usize::MAX,
            lost: false,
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
fn weigh_chunk<S, F: Fn(usize, &S) -> f64>(
    f: &F,
    base: usize,
    w: &[f64],
    ps: &[S],
    ws: &mut [f64],
    out: &mut ChunkSums,
) {
    // The new weights first, with nothing but the loop live across the calls of `f` (an
    // opaque `exp` in it would make running sums spill every time), then their sums in a
    // separate, vectorisable pass over the cached chunk.
    let (mut ok, mut lost) = (true, false);
    for (k, ((nw, p), &wi)) in ws.iter_mut().zip(ps).zip(w).enumerate() {
        let l = f(base + k, p);
        ok &= (l >= 0.0) & l.is_finite();
        *nw = wi * l;
        lost |= haptic_core::logspace::product_lost(*nw, wi, l);
    }
    out.lost = lost;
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
fn chunk_totals(sums: &[ChunkSums]) -> std::result::Result<Totals, usize> {
    match sums.iter().map(|s| s.bad).min() {
        Some(bad) if bad != usize::MAX => Err(bad),
        _ => Ok(Totals {
            sum: sums.iter().map(|s| s.sum).sum(),
            squares: sums.iter().map(|s| s.squares).sum(),
            lost: sums.iter().any(|s| s.lost),
        }),
    }
}

/// The totals of a weighting pass.
#[derive(Clone, Copy, Debug)]
struct Totals {
    sum: f64,
    squares: f64,
    /// Whether some product fell below the normal range (the pass must be redone in log
    /// space to keep its precision).
    lost: bool,
}

impl Totals {
    /// Whether the pass's weights can be committed as they are: no product lost precision and
    /// the sum is positive and finite (otherwise the log-space path decides).
    fn exact(&self) -> bool {
        !self.lost && self.sum > 0.0 && self.sum.is_finite()
    }
}

/// The motion model of [`BayesFilter::predict`]: the state's motion plus Gaussian noise of
/// standard deviation `sd` per tangent axis.
#[derive(Clone, Copy)]
struct GaussianMove<const D: usize, S: ParticleState<D>> {
    motion: S::Motion,
    sd: S::Tangent,
    noisy: bool,
    normals: normal::Normals,
}

impl<const D: usize, S: ParticleState<D>> GaussianMove<D, S> {
    /// Moves `src` into `dst` with draws from `r`; says whether every new state is finite.
    #[inline(always)]
    fn apply(&self, r: &mut ChaCha8Rng, src: &[S], dst: &mut [S]) -> bool {
        let mut probe = 0.0;
        if self.noisy {
            for (p, q) in dst.iter_mut().zip(src) {
                let n = state::scaled_normals(&self.sd, self.normals, r);
                *p = q.moved_with_noise(&self.motion, &n);
                probe += p.finite_probe();
            }
        } else {
            for (p, q) in dst.iter_mut().zip(src) {
                *p = q.moved(&self.motion);
                probe += p.finite_probe();
            }
        }
        probe == 0.0
    }
}

/// `config.particles` points drawn from a grid prior: the cells by a systematic sample of their
/// masses, then a point uniformly inside each (one uniform per axis, in axis order), each made
/// a state by `make`.
fn sample_prior<S, R: Rng, const D: usize>(
    frame: &GridFrame<D>,
    prior: &GridMarginal<D>,
    config: &ParticleConfig<D>,
    rng: &mut R,
    mut make: impl FnMut(Point<D>, &mut R) -> S,
) -> Result<Vec<S>> {
    config.validate()?;
    frame.grid().ensure_same(&prior.grid())?;
    let mut cells = Vec::new();
    crate::resample::Systematic.resample(prior.mass(), config.particles, rng, &mut cells);
    let h = frame.cell_size();
    Ok(cells
        .iter()
        .map(|&i| {
            let mut p = frame.world_from_cell(frame.grid().cell_inside(i));
            for k in 0..D {
                p[k] += h * (rng.random::<f64>() - 0.5);
            }
            make(p, rng)
        })
        .collect())
}

impl<R: Rng, const D: usize> ParticleFilter<Point<D>, R, D> {
    /// `config.particles` points drawn from a grid prior: the cells by a systematic sample of
    /// their masses (cell `c` gets `N p_c` particles rounded up or down, one uniform for the
    /// whole set), then each point uniformly inside its cell. The cells' counts are as even
    /// as `N` particles allow, where independent draws would scatter them by about
    /// `sqrt(N p_c)`.
    pub fn from_prior(
        frame: GridFrame<D>,
        prior: GridMarginal<D>,
        config: ParticleConfig<D>,
        mut rng: R,
    ) -> Result<Self> {
        let particles = sample_prior(&frame, &prior, &config, &mut rng, |p, _| p)?;
        Self::from_particles(frame, particles, config, rng)
    }
}

impl<R: Rng> ParticleFilter<Isometry2, R, 2> {
    /// `config.particles` poses drawn from a grid prior over positions, as
    /// [`ParticleFilter::from_prior`] draws points, each with a heading uniform on
    /// `headings` (drawn after its position; wrapped to `(-pi, pi]`).
    pub fn from_prior_with_headings(
        frame: GridFrame<2>,
        prior: GridMarginal<2>,
        headings: std::ops::Range<f64>,
        config: ParticleConfig<2>,
        mut rng: R,
    ) -> Result<Self> {
        let (lo, hi) = (headings.start, headings.end);
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(Error::InvalidParameter {
                name: "headings",
                reason: format!("{lo} .. {hi} is not an ordered finite range"),
            });
        }
        let particles = sample_prior(&frame, &prior, &config, &mut rng, |p, r| {
            let theta = lo + (hi - lo) * r.random::<f64>();
            Isometry2::new(p.coords, wrap_angle(theta))
        })?;
        Self::from_particles(frame, particles, config, rng)
    }
}

impl<S: ParticleState<D>, R: Rng, const D: usize> ParticleFilter<S, R, D> {
    /// A filter from equally weighted particles (their number overrides `config.particles`).
    pub fn from_particles(
        frame: GridFrame<D>,
        particles: Vec<S>,
        mut config: ParticleConfig<D>,
        rng: R,
    ) -> Result<Self> {
        if particles.is_empty() {
            return Err(Error::EmptyPrior {
                what: "the particle set".into(),
            });
        }
        if let Some(p) = particles.iter().find(|p| !p.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "particles",
                reason: format!("states must be finite, got {p:?}"),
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
            map: GridMap::empty(frame.grid()),
        })
    }

    /// The particles.
    pub fn particles(&self) -> &[S] {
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
    pub fn config(&self) -> ParticleConfig<D> {
        self.config
    }

    /// The reporting frame.
    pub fn frame(&self) -> GridFrame<D> {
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

    /// The kernel bandwidth of the regularisation, as a multiple of the standard deviation per
    /// tangent axis: [`ParticleConfig::bandwidth`], or Silverman's rule for the state's tangent
    /// dimension, `N^(-1/(d+4))`.
    pub fn bandwidth(&self) -> f64 {
        self.config
            .bandwidth
            .unwrap_or_else(|| silverman_bandwidth(self.config.particles, S::Tangent::DIM))
    }

    /// The weighted mean state and the weighted standard deviation per tangent axis
    /// ([`ParticleState::moments`]).
    pub fn moments(&self) -> (S, S::Tangent) {
        S::moments(
            self.particles.iter().zip(self.w.iter().copied()),
            self.w_total,
        )
    }

    /// Resamples now with the configured scheme (and jitter, if regularised), whatever the ESS.
    pub fn resample(&mut self) {
        let n = self.config.particles;
        let sd = if self.config.regularise {
            self.moments().1
        } else {
            S::Tangent::zero()
        };
        // Straight into the spare buffer, from the weights as they are (no normalisation pass).
        let from = &self.particles;
        let (w, total) = (&self.w, self.w_total);
        let (rng, next, chunk) = (&mut self.rng, &mut self.next, self.config.chunk);
        match self.config.scheme {
            Scheme::Systematic => {
                resample::systematic_chunked(w, total, rng, chunk, next, |i| from[i]);
            }
            scheme => scheme.fill(w, total, rng, next, |i| from[i]),
        }
        std::mem::swap(&mut self.particles, &mut self.next);
        if self.config.regularise {
            let h = self.bandwidth();
            let mut scale = sd;
            scale.as_mut_slice().iter_mut().for_each(|s| *s *= h);
            let seed = self.rng.next_u64();
            let config = self.config;
            let normals = normal::Normals::new();
            for_chunks(&mut self.particles, self.config.chunk, |c, ps| {
                let mut r = chunk_stream(seed, c);
                for p in ps {
                    let delta = state::scaled_normals(&scale, normals, &mut r);
                    let q = p.jittered(&delta);
                    // Jitter never carries a particle through a wall (nor to infinity).
                    if q.is_finite() && config.inside(&q.position()) {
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
        let inv = 1.0 / sum;
        if inv.is_finite() && sq >= f64::MIN_POSITIVE {
            if may_resample && self.config.should_resample(sum * sum / sq) {
                self.w_total = sum;
                self.resample();
                return Ok(());
            }
            self.w
                .iter_mut()
                .for_each(|w| *w = haptic_core::logspace::flush_subnormal(*w * inv));
            self.w_total = 1.0;
            self.w_sq = sq * inv * inv;
            return Ok(());
        }
        // A tiny sum: `1 / sum` overflows or the squares underflow. Divide by the sum instead,
        // then take the effective sample size from the normalised weights.
        haptic_core::logspace::divide_by_normaliser(&mut self.w, sum);
        self.w_total = 1.0;
        self.w_sq = self.w.iter().map(|w| w * w).sum();
        if may_resample && self.config.should_resample(self.effective_sample_size()) {
            self.resample();
        }
        Ok(())
    }

    /// `next_w[i] = w[i] * f(i, particles[i])` over fixed chunks; returns the sum and the sum of
    /// squares (added in chunk order, so the same for any thread count), or the first index
    /// where `f` was invalid (negative, NaN or infinite).
    fn reweigh<F: Fn(usize, &S) -> f64 + Sync>(
        &mut self,
        f: F,
    ) -> std::result::Result<Totals, usize> {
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
    /// the fast path for bounded likelihoods, with no logarithm per particle (the one way in
    /// for log-likelihoods is [`BayesFilter::update_log_likelihood`]).
    ///
    /// Products of weights and likelihoods that fall below the normal range of `f64` (a
    /// likelihood of `1e-310`, say, or a tiny weight) are redone through their logarithms, so
    /// any likelihood positive at some weighted particle gives the exact weights and log
    /// evidence; one that is zero at every weighted particle is [`Error::ZeroEvidence`], with
    /// the filter unchanged.
    pub fn update_likelihood<F: Fn(&S) -> f64 + Sync>(&mut self, likelihood: F) -> Result<()> {
        self.update_linear(|_, p| likelihood(p))
    }

    /// [`Self::update_likelihood`] with the likelihoods computed ahead, in one batch: `values[i]`
    /// is the likelihood of the reading at particle `i` of [`Self::particles`] (finite,
    /// non-negative). For likelihoods a vectorised model gives for all the particles at once
    /// (a GPU, a numpy function). A `values` without one entry per particle is
    /// [`Error::ShapeMismatch`]; on any error the filter is unchanged.
    ///
    /// ```
    /// use haptic_core::{Belief, Grid2, GridFrame, GridMarginal, Point2};
    /// use haptic_particle::{ParticleConfig, ParticleFilter};
    /// use rand::SeedableRng;
    ///
    /// let frame = GridFrame::new(Grid2::new(4, 4)?, 1.0, Point2::new(0.0, 0.0))?;
    /// let config = ParticleConfig { particles: 200, ..ParticleConfig::default() };
    /// let rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    /// let mut pf = ParticleFilter::from_prior(frame, GridMarginal::uniform(frame.grid()), config, rng)?;
    /// // Evidence for the left half, computed for every particle at once.
    /// let values: Vec<f64> = pf.particles().iter().map(|p| if p.x < 2.0 { 1.0 } else { 0.1 }).collect();
    /// pf.update_likelihoods(&values)?;
    /// assert!(pf.map_estimate().x < 2.0);
    /// assert!(pf.update_likelihoods(&values[1..]).is_err());
    /// # Ok::<(), haptic_core::Error>(())
    /// ```
    pub fn update_likelihoods(&mut self, values: &[f64]) -> Result<()> {
        self.check_batch(values)?;
        self.update_linear(|i, _| values[i])
    }

    /// [`BayesFilter::update_log_likelihood`] with the log-likelihoods computed ahead, in one
    /// batch: `values[i]` for particle `i` of [`Self::particles`] (`-inf` rules it out; NaN
    /// and `+inf` are errors). A `values` without one entry per particle is
    /// [`Error::ShapeMismatch`]; on any error the filter is unchanged.
    pub fn update_log_likelihoods(&mut self, values: &[f64]) -> Result<()> {
        self.check_batch(values)?;
        let (sum, squares, shift) = self.weigh_logs_into_next(values)?;
        self.commit_weights(sum, squares, shift, EvidenceSource::Measurement, true)
    }

    /// One value per particle, or the error of [`Self::update_likelihoods`].
    fn check_batch(&self, values: &[f64]) -> Result<()> {
        if values.len() == self.particles.len() {
            Ok(())
        } else {
            Err(Error::ShapeMismatch {
                what: "per-particle likelihoods",
                expected: self.particles.len(),
                found: values.len(),
            })
        }
    }

    /// The weighing of [`Self::update_likelihood`] and [`Self::update_likelihoods`] by
    /// `f(index, particle)`: linear in one pass, through the logarithms when products leave
    /// the normal range.
    fn update_linear<F: Fn(usize, &S) -> f64 + Sync>(&mut self, f: F) -> Result<()> {
        let r = self.reweigh(&f);
        let t = r.map_err(|index| Error::InvalidLikelihood {
            index,
            value: f(index, &self.particles[index]),
        })?;
        if !t.exact() {
            let chunk = self.config.chunk;
            let particles = &self.particles;
            let mut logs = std::mem::take(&mut self.log_scratch);
            logs.resize(particles.len(), 0.0);
            for_chunks(&mut logs, chunk, |c, ls| {
                for (k, l) in ls.iter_mut().enumerate() {
                    let i = c * chunk + k;
                    *l = f(i, &particles[i]).ln();
                }
            });
            return self.weigh_by_logs(logs);
        }
        self.commit_weights(t.sum, t.squares, 0.0, EvidenceSource::Measurement, true)
    }

    /// A sampled motion model: every particle moves to `motion(rng, state)`, drawing from
    /// the per-chunk stream (so runs stay bit-identical for any thread count). Particles that
    /// leave the bounds get weight zero; if none is left the filter is unchanged and the
    /// evidence error is returned.
    pub fn predict_with<F>(&mut self, motion: F) -> Result<()>
    where
        F: Fn(&mut ChaCha8Rng, S) -> S + Sync,
    {
        self.move_particles(|r, src, dst| {
            let mut probe = 0.0;
            for (p, q) in dst.iter_mut().zip(src) {
                *p = motion(r, *q);
                probe += p.finite_probe();
            }
            probe == 0.0
        })
    }

    /// The motion of [`BayesFilter::predict`] by `motion`, or `None` when it changes nothing.
    fn gaussian_move(&self, motion: &S::Motion) -> Result<Option<GaussianMove<D, S>>> {
        S::check_motion(motion)?;
        let sd = S::noise_sd(&self.config);
        let noisy = sd.as_slice().iter().any(|&s| s != 0.0);
        Ok((noisy || !S::is_still(motion)).then(|| GaussianMove {
            motion: *motion,
            sd,
            noisy,
            normals: normal::Normals::new(),
        }))
    }

    /// The error for a motion that left a particle at a non-finite state (in `next`).
    fn non_finite_move(&self) -> Error {
        let bad = self.next.iter().position(|p| !p.is_finite()).unwrap_or(0);
        Error::InvalidParameter {
            name: "motion",
            reason: format!("moved particle {bad} to a non-finite state"),
        }
    }

    /// The motion step: `pass(stream, from, to)` moves one chunk of particles and says whether
    /// every new state is finite; then the walls and the resampling threshold apply.
    fn move_particles<F>(&mut self, pass: F) -> Result<()>
    where
        F: Fn(&mut ChaCha8Rng, &[S], &mut [S]) -> bool + Sync,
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
                *nw = if self.config.inside(&p.position()) {
                    w
                } else {
                    0.0
                };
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

    /// The cell index of each particle on the frame (`None` off it).
    fn cell_index(&self, p: &S) -> Option<usize> {
        let grid = self.frame.grid();
        self.frame
            .cell_from_world(&p.position())
            .map(|c| grid.index_inside(c))
    }

    /// Binned weights on the frame (x fastest), and the total weight inside it.
    fn binned(&self) -> (Vec<f64>, f64) {
        let mut w = vec![0.0; self.frame.grid().len()];
        let mut total = 0.0;
        for (p, &v) in self.particles.iter().zip(&self.w) {
            if let Some(i) = self.cell_index(p) {
                w[i] += v;
                total += v;
            }
        }
        (w, total)
    }
}

impl<S: ParticleState<D>, R: Rng, const D: usize> Belief<D> for ParticleFilter<S, R, D> {
    type State = S;

    fn frame(&self) -> GridFrame<D> {
        self.frame
    }

    /// The weighted mean of the particles' positions (exact: not binned on the frame).
    fn mean_position(&self) -> Result<Point<D>> {
        let mut m = haptic_core::Vector::<D>::zeros();
        for (p, &w) in self.particles.iter().zip(&self.w) {
            m += p.position().coords * w;
        }
        Ok(Point::<D>::from(m / self.w_total))
    }

    /// The weighted covariance of the particles' positions (exact: not binned on the frame).
    fn position_covariance(&self) -> Result<haptic_core::nalgebra::SMatrix<f64, D, D>> {
        let m = self.mean_position()?.coords;
        let mut c = haptic_core::nalgebra::SMatrix::<f64, D, D>::zeros();
        for (p, &w) in self.particles.iter().zip(&self.w) {
            let d = p.position().coords - m;
            c += d * d.transpose() * w;
        }
        Ok(c / self.w_total)
    }

    /// The weighted mean ([`ParticleState::moments`]) of the particles in the most probable
    /// cell of the binned belief: for points their mean position, for SE(2) poses their mean
    /// position and circular-mean heading. With no particle on the frame, the mean of all.
    ///
    /// # The estimate depends on the frame
    ///
    /// Particles have no density of their own to maximise: they are binned by position on
    /// the filter's [`GridFrame`] (as for [`Belief::marginal`]), the cell holding the most
    /// weight wins (the lowest index among ties), and only the particles inside it are
    /// averaged. The same particles on another frame can give another estimate:
    ///
    /// - The cell size is a bandwidth. Small cells hold few particles each, so which one wins
    ///   is decided by sampling noise and the estimate jumps with the seed and the particle
    ///   count; large cells merge nearby modes or a broad peak, and the estimate is the mean
    ///   of the winning cell, not the peak of the density. A point estimate lies inside its
    ///   cell, so it locates the mode no finer than one cell.
    /// - The origin places the cell boundaries: a peak that straddles a boundary is split
    ///   between two cells, and moving the origin by part of a cell can change the answer.
    ///
    /// Choose the cell size so that the most probable cell holds many particles (hundreds) yet
    /// is small against the features of the posterior. For an estimate that does not depend
    /// on the frame use [`ParticleFilter::moments`], the weighted mean of all particles (of a
    /// unimodal posterior).
    ///
    /// ```
    /// use haptic_core::{Belief, Grid2, GridFrame, Point2};
    /// use haptic_particle::{ParticleConfig, ParticleFilter};
    /// use rand::SeedableRng;
    ///
    /// // Five equally weighted particles on a line y = 0.5.
    /// let particles: Vec<Point2> =
    ///     [0.9, 1.1, 2.2, 2.4, 2.6].iter().map(|&x| Point2::new(x, 0.5)).collect();
    /// let on = |frame| {
    ///     let rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    ///     ParticleFilter::from_particles(frame, particles.clone(), ParticleConfig::default(), rng)
    /// };
    /// // 1 m cells: [2, 3) holds three particles, their mean is 2.4.
    /// let coarse = on(GridFrame::new(Grid2::new(4, 1)?, 1.0, Point2::origin())?)?;
    /// assert!((coarse.map_estimate().x - 2.4).abs() < 1e-12);
    /// // 0.5 m cells: [2, 2.5) holds two, their mean is 2.3.
    /// let fine = on(GridFrame::new(Grid2::new(8, 2)?, 0.5, Point2::origin())?)?;
    /// assert!((fine.map_estimate().x - 2.3).abs() < 1e-12);
    /// // The mean of all particles is the same on both frames.
    /// assert_eq!(coarse.moments().0, fine.moments().0);
    /// # Ok::<(), haptic_core::Error>(())
    /// ```
    fn map_estimate(&self) -> S {
        let (w, total) = self.binned();
        if total <= 0.0 {
            return self.moments().0;
        }
        let cell = argmax(&w);
        let in_cell = self
            .particles
            .iter()
            .zip(self.w.iter().copied())
            .filter(|&(p, v)| v > 0.0 && self.cell_index(p) == Some(cell));
        let acc = in_cell.clone().map(|(_, v)| v).sum();
        S::moments(in_cell, acc).0
    }

    /// Shannon entropy (nats) of the particles binned on the frame.
    fn entropy(&self) -> f64 {
        self.marginal().entropy()
    }

    fn log_evidence(&self) -> f64 {
        self.log_evidence
    }

    /// The particles' weights binned on the frame's cells by their position (uniform if none
    /// lies inside it).
    fn marginal(&self) -> GridMarginal<D> {
        let (w, total) = self.binned();
        if total > 0.0 {
            // Cannot fail: sums of the weights (finite and non-negative, as every update
            // checks) with a positive total.
            GridMarginal::from_weights(self.frame.grid(), w).expect("binned weights are valid")
        } else {
            GridMarginal::uniform(self.frame.grid())
        }
    }
}

/// A localisation filter is a SLAM belief with no objects, so generic SLAM code (such as
/// `Scenario::replay` in `haptic_core::scenario`, behind its `serde` feature) can drive it.
impl<S: ParticleState<D>, R: Rng, const D: usize> SlamBelief<D> for ParticleFilter<S, R, D> {
    fn num_objects(&self) -> usize {
        0
    }

    fn object_marginal(&self, index: usize) -> Result<GridMarginal<D>> {
        Err(Error::NoSuchObject { index, count: 0 })
    }
}

impl<S: ParticleState<D>, R: Rng, const D: usize> BayesFilter<D> for ParticleFilter<S, R, D> {
    /// The state's motion: a measured displacement in metres for points, a body-frame rigid
    /// motion for SE(2) poses; the noise is added by [`ParticleConfig::motion_sigma`] (and
    /// [`ParticleConfig::heading_sigma`]).
    type Control = S::Motion;
    /// Any measurement model over the state.
    type Measurement = dyn LogLikelihood<S> + Sync;

    fn predict(&mut self, motion: &S::Motion) -> Result<()> {
        match self.gaussian_move(motion)? {
            Some(m) => self.move_particles(|r, src, dst| m.apply(r, src, dst)),
            None => Ok(()),
        }
    }

    fn update(&mut self, model: &(dyn LogLikelihood<S> + Sync)) -> Result<()> {
        self.update_log_likelihood(model)
    }

    /// Log-likelihoods are shifted by their maximum over the particles with weight before one
    /// exponential each, so neither large nor tiny magnitudes lose the weights.
    fn update_log_likelihood<L>(&mut self, model: &L) -> Result<()>
    where
        L: LogLikelihood<S> + Sync + ?Sized,
    {
        let chunk = self.config.chunk;
        let particles = &self.particles;
        let mut logs = std::mem::take(&mut self.log_scratch);
        logs.resize(particles.len(), 0.0);
        for_chunks(&mut logs, chunk, |c, ls| {
            for (k, l) in ls.iter_mut().enumerate() {
                *l = model.log_likelihood(&particles[c * chunk + k]);
            }
        });
        self.weigh_by_logs(logs)
    }
}

impl<S: ParticleState<D>, R: Rng, const D: usize> ParticleFilter<S, R, D> {
    /// The second half of [`BayesFilter::update_log_likelihood`]: weighs the particles by the
    /// log-likelihoods `logs` (one per particle, computed ahead; the buffer is kept as scratch).
    fn weigh_by_logs(&mut self, logs: Vec<f64>) -> Result<()> {
        let r = self.weigh_logs_into_next(&logs);
        self.log_scratch = logs;
        let (sum, squares, shift) = r?;
        self.commit_weights(sum, squares, shift, EvidenceSource::Measurement, true)
    }

    /// The weighing of [`Self::weigh_by_logs`] without its commit: `next_w` holds the weights
    /// times the likelihoods relative to `exp(shift)`; returns their sum, their sum of squares
    /// and `shift` (the effective sample size of the update is `sum^2 / squares`). Errors: a
    /// NaN or `+inf` log-likelihood, every product zero.
    pub(crate) fn weigh_logs_into_next(&mut self, logs: &[f64]) -> Result<(f64, f64, f64)> {
        let max = haptic_core::logspace::max_log_likelihood(&self.w, logs)?;
        // `min(0)` only matters for particles of weight zero, whose log-likelihood may exceed
        // the shift by any amount: their factor must not overflow into `0 * inf`. A factor
        // that underflows is kept at the smallest subnormal, so that the pass sees its product
        // as lost rather than as a zero likelihood.
        let t = self
            .reweigh(|i, _| {
                let f = (logs[i] - max).min(0.0).exp();
                if logs[i] > f64::NEG_INFINITY {
                    f.max(f64::from_bits(1))
                } else {
                    f
                }
            })
            .map_err(|index| Error::InvalidLikelihood {
                index,
                value: f64::NAN,
            })?;
        if !t.lost {
            return Ok((t.sum, t.squares, max));
        }
        // Rare: tiny products. Redo the pass serially, shifted by the largest product (the
        // same for any thread count).
        self.next_w.copy_from_slice(logs);
        let (sum, shift) = haptic_core::logspace::weigh_logs_in_place(&self.w, &mut self.next_w)?;
        let squares = self.next_w.iter().map(|w| w * w).sum();
        Ok((sum, squares, shift))
    }
}

#[cfg(test)]
mod tests;
