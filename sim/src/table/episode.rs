//! The episode loop of the table search: priors, starts, the configuration, the belief (a
//! regularised particle filter with the manifold proposal) and its optional recovery.

use super::world::{ON_FACE, PRESS, TableTask, invalid};
use crate::{Error, Result};
use haptic_core::sensing::{AxisBox, Feature, FeatureVector};
use haptic_core::{Belief, Point3, Vector3};
use haptic_particle::dual::features::FeatureProposal;
use haptic_particle::{
    ParticleConfig, ParticleFilter, PointFilter, Proposal, Resampler, Scheme, Systematic,
};
use haptic_policy::random::gaussian3;
use haptic_policy::{BeliefFeatures, Policy};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The belief of a table search: a particle filter over hand positions.
pub type TableFilter = PointFilter<ChaCha8Rng, 3>;

/// What the particles are drawn from at the start of an episode.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Prior {
    /// Uniform over the task's possible starts (figure 3.3, top right): the start region less
    /// the inside of the block ([`TableTask::is_start`]).
    Uniform,
    /// A mixture: with probability `weight` a Gaussian blob of standard deviation `sigma`
    /// (metres, per axis) at `centre`, restricted to the start region; otherwise uniform over
    /// the start region. The blob makes `centre` the believed start (the belief's most likely
    /// position); the uniform part keeps every start in the region possible, so that a true
    /// start away from `centre` is inside the belief's support.
    Mixture {
        /// The believed start.
        centre: Point3,
        /// The blob's standard deviation per axis (metres).
        sigma: f64,
        /// The blob's share of the particles, in `(0, 1)`.
        weight: f64,
    },
}

impl Prior {
    /// Checks the prior against a task (the blob inside the start region, `sigma > 0`,
    /// `0 < weight < 1`).
    pub fn validate(&self, task: &TableTask) -> Result<()> {
        if let Prior::Mixture {
            centre,
            sigma,
            weight,
        } = *self
        {
            if !task.is_start(centre) {
                return Err(invalid(
                    "prior",
                    format!("the believed start {centre:?} is outside the start region"),
                ));
            }
            if !(sigma.is_finite() && sigma > 0.0) {
                return Err(invalid(
                    "prior",
                    format!("sigma must be positive, got {sigma}"),
                ));
            }
            if !(weight > 0.0 && weight < 1.0) {
                return Err(invalid(
                    "prior",
                    format!("weight must be in (0, 1), got {weight}"),
                ));
            }
        }
        Ok(())
    }

    /// `n` particles drawn from the prior.
    pub fn sample(&self, task: &TableTask, n: usize, rng: &mut dyn Rng) -> Result<Vec<Point3>> {
        self.validate(task)?;
        if n == 0 {
            return Err(invalid(
                "particles",
                "at least one particle is needed".into(),
            ));
        }
        let uniform = |rng: &mut dyn Rng| task.uniform_start(rng);
        Ok((0..n)
            .map(|_| match *self {
                Prior::Mixture {
                    centre,
                    sigma,
                    weight,
                } if rng.random::<f64>() < weight => {
                    // The blob, redrawn until inside the start region (the centre is inside,
                    // so this ends quickly; the centre itself after 64 misses).
                    (0..64)
                        .map(|_| centre + gaussian3(rng, Vector3::repeat(sigma)))
                        .find(|p| task.is_start(*p))
                        .unwrap_or(centre)
                }
                _ => uniform(rng),
            })
            .collect())
    }
}

/// A point drawn uniformly in a box.
pub(crate) fn uniform_in(b: &AxisBox<3>, rng: &mut dyn Rng) -> Point3 {
    Point3::from(Vector3::from_fn(|k, _| {
        b.min()[k] + (b.max()[k] - b.min()[k]) * rng.random::<f64>()
    }))
}

/// A searcher's command, checked: a non-finite displacement is an error.
pub(crate) fn check_command(v: &Vector3) -> Result<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Error::InvalidData {
            what: "commanded displacement",
            reason: format!("must be finite, got {v:?}"),
        })
    }
}

/// The spread of a demonstration's true start about its area's centre, per axis (metres).
const DEMO_SIGMA: f64 = 0.03;

/// How an episode starts: the true hand position and the prior of the belief.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Start {
    /// The true start of the hand.
    pub truth: Point3,
    /// What the particles are drawn from.
    pub prior: Prior,
}

impl Start {
    /// A start, checked against the task: the truth a possible start (so inside the
    /// prior's support) and a valid prior.
    pub fn new(task: &TableTask, truth: Point3, prior: Prior) -> Result<Self> {
        if !task.is_start(truth) {
            return Err(invalid(
                "start",
                format!(
                    "the true start {truth:?} is outside the start region, where the prior is zero"
                ),
            ));
        }
        prior.validate(task)?;
        Ok(Start { truth, prior })
    }

    /// The uniform experiment (section 3.6.3, "Uniform"): the true start drawn uniformly from
    /// the possible starts and the belief uniform over them.
    pub fn uniform(task: &TableTask, rng: &mut dyn Rng) -> Self {
        Start {
            truth: task.uniform_start(rng),
            prior: Prior::Uniform,
        }
    }

    /// The `k`-th of the four starting areas of the demonstrations (section 3.3, `k` in
    /// `0..4`): the hand in front of the table (in the start region's air before the table's
    /// front edge), to the left or to the right (over the table's left or right end, a tenth
    /// of its length in), all three at the middle height of the region and the last two
    /// halfway across the part of the region over the table; or on its top (at the middle of
    /// that part); the true start
    /// is drawn about the area's centre with a standard deviation of 3 cm per axis (on the
    /// top, in the plane of the top), redrawn until it is a possible start. The belief is
    /// uniform over the start region whatever the area (section 3.3). An error for `k` of 4 or
    /// more, or when an area's centre is not a possible start.
    pub fn demonstration(task: &TableTask, k: usize, rng: &mut dyn Rng) -> Result<Self> {
        let (s, t) = (task.start, task.table);
        let mid = |a: f64, b: f64| 0.5 * (a + b);
        // The depth of the start region over the table, and the middle height of the region.
        let (over_y, cz) = (
            mid(s.min().y.max(t.min().y), s.max().y.min(t.max().y)),
            mid(s.min().z, s.max().z),
        );
        let cx = mid(t.min().x, t.max().x);
        let end = 0.1 * (t.max().x - t.min().x);
        let (centre, spread) = match k {
            0 => (
                Point3::new(cx, mid(s.min().y, t.min().y), cz),
                Vector3::repeat(DEMO_SIGMA),
            ),
            1 => (
                Point3::new(t.min().x + end, over_y, cz),
                Vector3::repeat(DEMO_SIGMA),
            ),
            2 => (
                Point3::new(t.max().x - end, over_y, cz),
                Vector3::repeat(DEMO_SIGMA),
            ),
            3 => (
                Point3::new(cx, over_y, t.max().z),
                Vector3::new(DEMO_SIGMA, DEMO_SIGMA, 0.0),
            ),
            _ => {
                return Err(invalid(
                    "demonstration start",
                    format!("the starting areas of section 3.3 are 0 to 3, got {k}"),
                ));
            }
        };
        if !task.is_start(centre) {
            return Err(invalid(
                "demonstration start",
                format!("the centre {centre:?} of starting area {k} is not a possible start"),
            ));
        }
        let truth = (0..64)
            .map(|_| centre + gaussian3(rng, spread))
            .find(|p| task.is_start(*p))
            .unwrap_or(centre);
        Start::new(task, truth, Prior::Uniform)
    }

    /// The initialisations #1-#4 of figure 3.13 (`k` in `1..=4`), placed relative to the
    /// task's start region and table; the belief is [`Prior::Mixture`] with a 3 cm blob
    /// holding half the particles at the believed start.
    ///
    /// - #1: true and believed starts at opposite sides of the table (the true one in front
    ///   at the left end of the start region, the believed one at the right end), both away
    ///   from the table's features.
    /// - #2: far apart (70% of the table's length) but both above the table, near its front.
    /// - #3: the true start of #1 with the believed start of #2 (above the table).
    /// - #4: both close together (7 cm) in front of the middle of the table.
    ///
    /// An error for any other `k`, or when the task's start region does not reach over the
    /// table (where #2 and #3 need it).
    pub fn experiment(task: &TableTask, k: usize) -> Result<Self> {
        let (s, t) = (task.start, task.table);
        let lerp = |a: f64, b: f64, f: f64| a + (b - a) * f;
        let sx = |f| lerp(s.min().x, s.max().x, f);
        let z_high = lerp(s.min().z, s.max().z, 0.75);
        let z_low = lerp(s.min().z, s.max().z, 0.25);
        // In front of the table (or at the front of the region if it starts over the table).
        let y_front = lerp(s.min().y, s.max().y.min(t.min().y).max(s.min().y), 0.3);
        let over = (s.max().y.min(t.max().y) - s.min().y.max(t.min().y)).max(0.0);
        let y_over = s.min().y.max(t.min().y) + 0.6 * over;
        let tx = |f| lerp(t.min().x.max(s.min().x), t.max().x.min(s.max().x), f);
        let above = |x: f64| Point3::new(x, y_over, z_low);
        let (truth, believed) = match k {
            1 => (
                Point3::new(sx(0.05), y_front, z_high),
                Point3::new(sx(0.95), y_front, z_high),
            ),
            2 | 3 if over <= 0.0 => {
                return Err(invalid(
                    "experiment",
                    "initialisations #2 and #3 need a start region reaching over the table".into(),
                ));
            }
            2 => (above(tx(0.15)), above(tx(0.85))),
            3 => (Point3::new(sx(0.05), y_front, z_high), above(tx(0.85))),
            4 => (
                Point3::new(sx(0.5) - 0.03, y_front, z_high),
                Point3::new(sx(0.5) + 0.03, y_front + 0.03, z_high),
            ),
            _ => {
                return Err(invalid(
                    "experiment",
                    format!("the initialisations of figure 3.13 are 1 to 4, got {k}"),
                ));
            }
        };
        let prior = Prior::Mixture {
            centre: believed,
            sigma: 0.03,
            weight: 0.5,
        };
        Start::new(task, truth, prior)
    }

    /// The believed start: the blob's centre, or the centre of the start region for the
    /// uniform prior.
    pub fn believed(&self, task: &TableTask) -> Point3 {
        match self.prior {
            Prior::Mixture { centre, .. } => centre,
            Prior::Uniform => {
                Point3::from((task.start.min().coords + task.start.max().coords) * 0.5)
            }
        }
    }
}

/// Parameters of an episode, validated by [`EpisodeConfig::validate`] (every episode runs it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeConfig {
    /// Number of particles of the belief.
    pub particles: usize,
    /// The episode ends after this many control steps if the goal is not reached.
    pub max_steps: usize,
    /// Standard deviation (metres, per axis) of the Gaussian noise added to each particle's
    /// measured displacement before it slides. The thesis finds motion noise negligible next
    /// to the resampling; the default, 3 mm per step, is small next to the hand's motion but
    /// keeps a cloud that has been narrowed to a few survivors on an edge (the sensor's range
    /// is a few millimetres) spreading along it, so that a particle is still near the truth
    /// when a corner is felt. Zero is allowed.
    pub motion_sigma: f64,
    /// The smallest likelihood a particle is given, in `[0, 1)` (default 0: none): the weight
    /// factor is `floor + (1 - floor) * (1 - JSD)`. Not the thesis's likelihood, and only with
    /// [`Proposal::Motion`] (the manifold proposal draws near the felt feature, which a floor
    /// would make possible everywhere). A reading that contradicts every particle leaves the
    /// belief as it was whatever the floor ([`Episode::contradicted`] counts them).
    pub likelihood_floor: f64,
    /// Resample when the effective sample size falls below this fraction of the particles.
    pub ess_fraction: f64,
    /// The regularisation kernel's bandwidth, as a multiple of the particles' standard
    /// deviation per axis (`None`: Silverman's rule, `N^(-1/7)`). The default, 0.16, is half
    /// Silverman's rule for 2000 particles (0.34): a belief spread along an edge or split over
    /// distant corners has a standard deviation of tens of centimetres, and a kernel that wide
    /// throws the particles off the corner they have just been localised on; a kernel much
    /// narrower leaves the particles where the resampling put them, a few centimetres apart
    /// over the top, and the truth between them is lost (the particles nearest it die out
    /// by chance). Measured over the 150 teachers' searches of the table study (seed 3, 2000
    /// particles): the truth inside the belief's 95 % region ([`Episode::calibrated`]) after
    /// 61 % of the readings at 0.01 (the teachers finding the block 125 times), 90 % at 0.1
    /// (147), 95 % at 0.16 (143), 88 % at 0.2 (140), 95 % with Silverman's rule (134). The
    /// wider kernel has a cost: a hand resting on a corner keeps a belief split between the
    /// corner and the edge it came along.
    pub bandwidth: Option<f64>,
    /// While the true hand rests on a horizontal top, a command whose upward part is less
    /// than `hold_slope` times its horizontal part presses down by [`PRESS`] instead (0:
    /// never).
    pub hold_slope: f64,
    /// Sensor resetting, in `[0, 1)` (default 0: never): when a reading's evidence under the
    /// belief (the mean likelihood over the weighted particles) falls below this, the belief
    /// has all but lost the truth: the belief as it was before the reading is resampled and a
    /// quarter of its particles redrawn around the others (the belief's spread per axis, at
    /// least 5 cm; on the felt feature after a contact), then the reading is applied to that,
    /// once. Not part of the thesis's filter.
    pub reset_below: f64,
    /// How the belief proposes its particles at a reading (default
    /// [`Proposal::manifold`]: near the felt feature when a contact starves the motion
    /// proposal, so that a narrow belief does not lose the truth along an edge).
    pub proposal: Proposal,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        EpisodeConfig {
            particles: 2000,
            max_steps: 600,
            motion_sigma: 0.003,
            likelihood_floor: 0.0,
            ess_fraction: 0.5,
            bandwidth: Some(0.16),
            hold_slope: 0.5,
            reset_below: 0.0,
            proposal: Proposal::manifold(),
        }
    }
}

impl EpisodeConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if self.particles == 0 {
            return Err(invalid(
                "particles",
                "at least one particle is needed".into(),
            ));
        }
        if self.max_steps == 0 {
            return Err(invalid("max_steps", "at least one step is needed".into()));
        }
        if !(self.motion_sigma.is_finite() && self.motion_sigma >= 0.0) {
            return Err(invalid(
                "motion_sigma",
                format!("must be finite and non-negative, got {}", self.motion_sigma),
            ));
        }
        if !(0.0..1.0).contains(&self.likelihood_floor) {
            return Err(invalid(
                "likelihood_floor",
                format!("must be in [0, 1), got {}", self.likelihood_floor),
            ));
        }
        if self.likelihood_floor > 0.0 && self.proposal != Proposal::Motion {
            return Err(invalid(
                "likelihood_floor",
                "a floor needs the motion proposal (the manifold proposal weighs by the \
                 sensor's own likelihood)"
                    .into(),
            ));
        }
        if !(0.0..=1.0).contains(&self.ess_fraction) {
            return Err(invalid(
                "ess_fraction",
                format!("must be in [0, 1], got {}", self.ess_fraction),
            ));
        }
        if let Some(h) = self.bandwidth
            && !(h.is_finite() && h >= 0.0)
        {
            return Err(invalid(
                "bandwidth",
                format!("must be finite and non-negative, got {h}"),
            ));
        }
        if !(0.0..1.0).contains(&self.reset_below) {
            return Err(invalid(
                "reset_below",
                format!("must be in [0, 1), got {}", self.reset_below),
            ));
        }
        if !(self.hold_slope.is_finite() && self.hold_slope >= 0.0) {
            return Err(invalid(
                "hold_slope",
                format!("must be finite and non-negative, got {}", self.hold_slope),
            ));
        }
        Ok(())
    }
}

/// The record of one episode.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Episode {
    /// The true hand positions: the start, then one per step (`steps + 1` points).
    pub path: Vec<Point3>,
    /// The belief features the searcher acted on, one per step.
    pub features: Vec<BeliefFeatures<3>>,
    /// The commanded displacements (metres), one per step.
    pub commands: Vec<Vector3>,
    /// The unit vectors of the hand's actual displacements, one per step (zero where the hand
    /// did not move).
    pub directions: Vec<Vector3>,
    /// The sensed feature vectors: at the start, then after each step (`steps + 1`).
    pub sensed: Vec<FeatureVector>,
    /// The distance travelled along the true path (metres).
    pub distance: f64,
    /// Whether the hand touched the block.
    pub reached: bool,
    /// The number of control steps taken.
    pub steps: usize,
    /// The readings that no particle of the belief could explain (zero evidence, after the
    /// recovery if it is on): the belief was kept as it was before each.
    pub contradicted: usize,
    /// The readings (of the `steps + 1`) after which the true hand lay inside the belief's
    /// [`CALIBRATION_LEVEL`] highest-probability region: the smallest set of the belief's
    /// frame cells (5 cm) that holds that share of its mass, its most probable cells first
    /// ([`in_highest_region`]).
    pub calibrated: usize,
}

/// The share of the belief's mass in the region [`Episode::calibrated`] checks.
pub const CALIBRATION_LEVEL: f64 = 0.95;

/// Whether `truth` lies in the `level` highest-probability region of the belief, its density
/// estimated from the particles binned on the belief's frame cells (5 cm): every point is
/// scored by the belief's mass in its cell, less its own weight for a particle (leave one
/// out), and the truth is inside when the particles scoring above it hold less than `level`
/// of the mass (cells of equal mass are taken together). The particles are treated as what
/// they are, a sample of the belief: a truth drawn from the belief ranks among them
/// uniformly, so it is inside with probability at least `level` however few particles share
/// a cell (a conformal test; a rule that asked for particles in the truth's own cell would
/// put a diffuse belief's truth outside whenever its cell happened to be empty). A truth off
/// the frame is outside; one far from every particle of a concentrated belief scores zero
/// while most of the mass scores above it. `bins` is scratch.
pub fn in_highest_region(
    pf: &TableFilter,
    truth: Point3,
    level: f64,
    bins: &mut Vec<(usize, f64)>,
) -> bool {
    let frame = pf.frame();
    let grid = frame.grid();
    let Some(at) = frame.cell_from_world(&truth).map(|c| grid.index_inside(c)) else {
        return false;
    };
    bins.clear();
    for (p, &w) in pf.particles().iter().zip(pf.weights()) {
        if let Some(c) = frame.cell_from_world(p)
            && w > 0.0
        {
            bins.push((grid.index_inside(c), w));
        }
    }
    bins.sort_unstable_by_key(|b| b.0);
    let own: f64 = bins.iter().filter(|b| b.0 == at).map(|b| b.1).sum();
    let (mut total, mut above) = (0.0, 0.0);
    for cell in bins.chunk_by(|a, b| a.0 == b.0) {
        let mass: f64 = cell.iter().map(|b| b.1).sum();
        total += mass;
        above += cell
            .iter()
            .filter(|b| mass - b.1 > own)
            .map(|b| b.1)
            .sum::<f64>();
    }
    total > 0.0 && above < level * total
}

impl Episode {
    /// The mean sensed feature vector over the path (figure 3.8's expected sensation).
    pub fn mean_sensed(&self) -> FeatureVector {
        let mut m = [0.0; 4];
        for y in &self.sensed {
            (0..4).for_each(|i| m[i] += y[i]);
        }
        let n = self.sensed.len().max(1) as f64;
        m.map(|v| v / n)
    }
}

/// The features closure of an episode: the belief compression (eq. 3.4-3.6).
pub type FeaturesFn<'a> = dyn FnMut(&TableFilter) -> Result<BeliefFeatures<3>> + 'a;

/// Runs one episode of a policy (section 3.4): each step the belief is compressed by
/// `features`, the policy gives a displacement for the current direction (the unit vector of
/// the last actual displacement; zero at the start), the true hand moves through
/// [`TableTask::slide`], every particle moves by the command (after the contact rule of the
/// module docs, plus [`EpisodeConfig::motion_sigma`] noise) through the same physics, and the
/// belief is updated
/// with the `1 - JSD` likelihood of what the hand senses. The belief is first updated with the
/// reading at the start. The episode stops when the hand touches the block or after
/// [`EpisodeConfig::max_steps`] steps.
///
/// The policy is reset first. A non-finite displacement from the policy, or non-finite
/// features, is an error.
pub fn run_episode<P: Policy<3> + ?Sized>(
    task: &TableTask,
    start: &Start,
    policy: &mut P,
    features: &mut FeaturesFn<'_>,
    config: &EpisodeConfig,
    rng: &mut dyn Rng,
) -> Result<Episode> {
    policy.reset();
    run_with(
        task,
        start,
        &mut |b, _, d, r| policy.velocity(b, d, r),
        features,
        config,
        rng,
    )
}

/// The searcher of [`run_with`]: belief features, the sensed vector and the current direction
/// in, a displacement out.
pub(crate) type ActFn<'a> =
    dyn FnMut(&BeliefFeatures<3>, &FeatureVector, &Vector3, &mut dyn Rng) -> Result<Vector3> + 'a;

/// The episode loop shared by policies and teachers (see [`run_episode`]).
pub(crate) fn run_with(
    task: &TableTask,
    start: &Start,
    act: &mut ActFn<'_>,
    features: &mut FeaturesFn<'_>,
    config: &EpisodeConfig,
    rng: &mut dyn Rng,
) -> Result<Episode> {
    config.validate()?;
    let start = Start::new(task, start.truth, start.prior)?;
    let particles = start.prior.sample(task, config.particles, rng)?;
    let pconfig = ParticleConfig {
        particles: config.particles,
        motion_sigma: 0.0,
        ess_fraction: config.ess_fraction,
        scheme: Scheme::Systematic,
        regularise: true,
        bandwidth: config.bandwidth,
        bounds: Some((task.room.min(), task.room.max())),
        proposal: config.proposal,
        ..ParticleConfig::default()
    };
    let frame = task.frame(0.05)?;
    let mut pf: TableFilter = ParticleFilter::from_particles(
        frame,
        particles,
        pconfig,
        ChaCha8Rng::seed_from_u64(rng.next_u64()),
    )?;
    let mut hand = start.truth;
    let mut sensed = task.sense(hand);
    let mut contradicted = usize::from(!absorb(task, &mut pf, sensed, config, rng)?);
    let mut bins = Vec::with_capacity(config.particles);
    let mut calibrated = usize::from(in_highest_region(&pf, hand, CALIBRATION_LEVEL, &mut bins));
    let cap = config.max_steps.min(4096);
    let mut ep = Episode {
        path: Vec::with_capacity(cap + 1),
        features: Vec::with_capacity(cap),
        commands: Vec::with_capacity(cap),
        directions: Vec::with_capacity(cap),
        sensed: Vec::with_capacity(cap + 1),
        distance: 0.0,
        reached: task.reached(hand),
        steps: 0,
        contradicted: 0,
        calibrated: 0,
    };
    ep.path.push(hand);
    ep.sensed.push(sensed);
    let mut direction = Vector3::zeros();
    let sigma = config.motion_sigma;
    while !ep.reached && ep.steps < config.max_steps {
        let f = features(&pf)?;
        if !(f.map.iter().all(|v| v.is_finite()) && f.entropy.is_finite()) {
            return Err(Error::InvalidData {
                what: "belief features",
                reason: format!("must be finite, got {f:?}"),
            });
        }
        let mut v = act(&f, &sensed, &direction, rng)?;
        check_command(&v)?;
        if config.hold_slope > 0.0
            && v.z < config.hold_slope * v.xy().norm()
            && task.near_top(hand, PRESS)
        {
            v.z = -PRESS;
        }
        let next = task.slide(hand, v);
        let moved = next - hand;
        if sigma > 0.0 {
            pf.predict_with(|r, p| task.slide(p, v + gaussian3(r, Vector3::repeat(sigma))))?;
        } else {
            pf.predict_with(|_, p| task.slide(p, v))?;
        }
        hand = next;
        sensed = task.sense(hand);
        contradicted += usize::from(!absorb(task, &mut pf, sensed, config, rng)?);
        calibrated += usize::from(in_highest_region(&pf, hand, CALIBRATION_LEVEL, &mut bins));
        let norm = moved.norm();
        let unit = if norm > ON_FACE {
            moved / norm
        } else {
            Vector3::zeros()
        };
        if norm > ON_FACE {
            direction = unit;
        }
        ep.features.push(f);
        ep.commands.push(v);
        ep.directions.push(unit);
        ep.path.push(hand);
        ep.sensed.push(sensed);
        ep.distance += norm;
        ep.steps += 1;
        ep.reached = task.reached(hand);
    }
    (ep.contradicted, ep.calibrated) = (contradicted, calibrated);
    Ok(ep)
}

/// Weighs the belief by the reading `y` (see [`EpisodeConfig`]: the proposal, the floor, the
/// recovery). `false` when no particle can explain the reading: the belief is then as it was.
pub(crate) fn absorb(
    task: &TableTask,
    pf: &mut TableFilter,
    y: FeatureVector,
    config: &EpisodeConfig,
    rng: &mut dyn Rng,
) -> Result<bool> {
    let before = (config.reset_below > 0.0).then(|| pf.clone());
    let (log_before, applied) = (pf.log_evidence(), weigh(task, pf, y, config)?);
    let Some(before) = before else {
        return Ok(applied);
    };
    let floor = config.likelihood_floor;
    let evidence = if applied {
        (pf.log_evidence() - log_before).exp()
    } else {
        0.0
    };
    if evidence >= floor + (1.0 - floor) * config.reset_below {
        return Ok(applied);
    }
    // The belief before the reading, refreshed, then the reading once.
    let mut fresh = recover(task, &before, &y, rng)?;
    if weigh(task, &mut fresh, y, config)? {
        *pf = fresh;
        return Ok(true);
    }
    Ok(applied)
}

/// One update of the belief by the reading `y`; `false`, the belief untouched, when every
/// weight would be zero.
pub(super) fn weigh(
    task: &TableTask,
    pf: &mut TableFilter,
    y: FeatureVector,
    config: &EpisodeConfig,
) -> Result<bool> {
    let r = match config.proposal {
        Proposal::Motion => {
            let (reading, floor) = (task.sensor.reading(y), config.likelihood_floor);
            pf.update_likelihood(|p| floor + (1.0 - floor) * reading.likelihood(*p))
        }
        proposal => {
            let reading = FeatureProposal::new(&task.sensor, y)?;
            pf.update_with_proposal(&reading, proposal)
        }
    };
    match r {
        Ok(()) => Ok(true),
        Err(haptic_core::Error::ZeroEvidence { .. }) => Ok(false),
        Err(e) => Err(e.into()),
    }
}

/// The share of the particles [`recover`] redraws.
const RECOVER_FRACTION: f64 = 0.25;

/// The smallest spread (metres) of the particles [`recover`] redraws.
const RECOVER_SPREAD: f64 = 0.05;

/// A belief that a reading has all but ruled out, refreshed: the particles are resampled by
/// weight and each, with probability [`RECOVER_FRACTION`], displaced by a Gaussian with the
/// belief's standard deviation per axis (at least [`RECOVER_SPREAD`]), then put back out of the
/// solids (sensor resetting: a belief that
/// has lost the truth gets particles where it has not looked; Lenser and Veloso, "Sensor
/// resetting localization for poorly modelled mobile robots", ICRA 2000). After a contact
/// the displaced quarter is drawn instead on the felt feature of the known world (a corner,
/// an edge or a surface), near the belief: the places the reading says the hand can be.
pub(super) fn recover(
    task: &TableTask,
    pf: &TableFilter,
    sensed: &FeatureVector,
    rng: &mut dyn Rng,
) -> Result<TableFilter> {
    let (ps, ws) = (pf.particles(), pf.weights());
    let n = ps.len();
    let (mean, sd) = pf.moments();
    let sd = Vector3::from_fn(|k, _| sd[k].max(RECOVER_SPREAD));
    let felt = Feature::strongest(sensed);
    let mut out = vec![mean; n];
    Systematic.fill(ws, ws.iter().sum(), rng, &mut out, |i| ps[i]);
    for p in &mut out {
        if rng.random::<f64>() < RECOVER_FRACTION {
            *p = if felt == Feature::Air {
                task.settle(*p + gaussian3(rng, sd))
            } else {
                task.feature_point_near(felt, mean, sd.norm().max(CONTACT_SPREAD), rng)
            };
        }
    }
    Ok(ParticleFilter::from_particles(
        pf.frame(),
        out,
        pf.config(),
        ChaCha8Rng::seed_from_u64(rng.next_u64()),
    )?)
}

/// The smallest spread (metres) around the belief within which [`recover`] places particles
/// on a felt feature.
const CONTACT_SPREAD: f64 = 0.2;
