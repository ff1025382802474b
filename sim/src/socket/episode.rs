//! The episode loop of the socket search: starts, the configuration, episodes and the
//! experience the critic and the actor learn from.

use super::world::{SocketTask, Touch, param};
use crate::{Error, Result};
use haptic_core::{BayesFilter, Point3, Vector3};
use haptic_pmf::{PmfConfig, PointMassFilter};
use haptic_policy::critic::Transitions;
use haptic_policy::gmm::Samples;
use haptic_policy::random::gaussian3;
use haptic_policy::{BeliefFeatures, Policy};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Where a search starts: the plug's true position and, optionally, a believed position.
///
/// The prior is uniform over the start region (the teachers were told they start in it); with
/// a believed position it is raised around it by a Gaussian bump (3 cm standard deviation,
/// three times the uniform level at its centre), which makes that point the most likely
/// position while the belief still covers the region: the set initial beliefs of experiments
/// 2 and of the generalisation test (figures 4.7 and 4.14).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SocketStart {
    /// The plug's true position.
    pub truth: Point3,
    /// The believed position (`None`: the uniform prior's centre).
    pub believed: Option<Point3>,
}

impl SocketStart {
    fn at(task: &SocketTask, y: f64, z: f64) -> Point3 {
        let s = task.geometry.start;
        Point3::new(0.5 * (s.min().x + s.max().x), y, z)
    }

    fn mid_z(task: &SocketTask) -> f64 {
        let s = task.geometry.start;
        0.5 * (s.min().z + s.max().z)
    }

    fn side(task: &SocketTask) -> f64 {
        let s = task.geometry.start;
        0.4 * (s.max().y - s.min().y)
    }

    /// Experiment 1, *Center*: in the middle of the start region, facing the middle of the
    /// wall; uniform prior.
    pub fn center(task: &SocketTask) -> Self {
        let s = task.geometry.start;
        SocketStart {
            truth: Self::at(task, 0.5 * (s.min().y + s.max().y), Self::mid_z(task)),
            believed: None,
        }
    }

    /// Experiment 1, *Left*: 40% of the start region's width left of its middle.
    pub fn left(task: &SocketTask) -> Self {
        let c = Self::center(task).truth;
        SocketStart {
            truth: Point3::new(c.x, c.y - Self::side(task), c.z),
            believed: None,
        }
    }

    /// Experiment 1, *Right*: 40% of the start region's width right of its middle.
    pub fn right(task: &SocketTask) -> Self {
        let c = Self::center(task).truth;
        SocketStart {
            truth: Point3::new(c.x, c.y + Self::side(task), c.z),
            believed: None,
        }
    }

    /// Experiment 2, *Case 1*: the belief set at the start region's left end, the plug in its
    /// middle.
    pub fn case1(task: &SocketTask) -> Self {
        let s = task.geometry.start;
        let c = Self::center(task).truth;
        SocketStart {
            truth: c,
            believed: Some(Point3::new(c.x, s.min().y + 0.01, c.z)),
        }
    }

    /// Experiment 2, *Case 2*: the belief set at the start region's right end, the plug at its
    /// left end.
    pub fn case2(task: &SocketTask) -> Self {
        let s = task.geometry.start;
        let c = Self::center(task).truth;
        SocketStart {
            truth: Point3::new(c.x, s.min().y + 0.01, c.z),
            believed: Some(Point3::new(c.x, s.max().y - 0.01, c.z)),
        }
    }

    /// The generalisation test's *Fixed* start (figure 4.14): the belief set in the middle of
    /// the start region, the plug 40% of the region's width to the right of it.
    pub fn fixed(task: &SocketTask) -> Self {
        let c = Self::center(task).truth;
        SocketStart {
            truth: Point3::new(c.x, c.y + Self::side(task), c.z),
            believed: Some(c),
        }
    }

    /// Experiment 3: `nx * ny * nz` true starts at the centres of a regular grid of blocks over
    /// the start region (x fastest), uniform prior; `3 x 10 x 5` gives the thesis's 150.
    pub fn grid(task: &SocketTask, nx: usize, ny: usize, nz: usize) -> Vec<Self> {
        let s = task.geometry.start;
        let at = |k: usize, i: usize, n: usize| {
            s.min()[k] + (i as f64 + 0.5) / n as f64 * (s.max()[k] - s.min()[k])
        };
        let mut out = Vec::with_capacity(nx * ny * nz);
        for iz in 0..nz {
            for iy in 0..ny {
                for ix in 0..nx {
                    out.push(SocketStart {
                        truth: Point3::new(at(0, ix, nx), at(1, iy, ny), at(2, iz, nz)),
                        believed: None,
                    });
                }
            }
        }
        out
    }

    /// A true start drawn uniformly in the start region, uniform prior.
    pub fn uniform(task: &SocketTask, rng: &mut dyn Rng) -> Self {
        let s = task.geometry.start;
        SocketStart {
            truth: crate::table::uniform_in(&s, rng),
            believed: None,
        }
    }

    fn validate(&self, task: &SocketTask) -> Result<()> {
        let s = task.geometry.start;
        if !s.contains(self.truth) {
            return Err(param(
                "start",
                format!(
                    "the true start {:?} is outside the start region",
                    self.truth
                ),
            ));
        }
        if let Some(b) = self.believed
            && !s.contains(b)
        {
            return Err(param(
                "start",
                format!("the believed start {b:?} is outside the start region"),
            ));
        }
        Ok(())
    }
}

/// Parameters of a socket episode, validated by [`SocketConfig::validate`] (every episode runs
/// it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SocketConfig {
    /// The episode ends after this many control steps if the socket is not found.
    pub max_steps: usize,
    /// The noise of the measured displacement, which the filter's motion model assumes:
    /// standard deviation at rest (metres) and growth of the variance with the displacement
    /// (m²/m), `Sigma = sigma0^2 + k |v|` per axis (section 4.4.1).
    pub sigma0: f64,
    /// See `sigma0`.
    pub k: f64,
    /// How far (metres) the plug presses on a face it touches in a step (module docs).
    pub press: f64,
    /// A command pulls away from a touched face only if its `-x` part exceeds this many times
    /// its sideways part (module docs; 0 never holds the plug on a face).
    pub hold_slope: f64,
}

impl Default for SocketConfig {
    /// 300 steps, no noise at rest, `k = 0.002` m²/m (a 4.5 cm standard deviation after a
    /// metre), a 5 mm press, hold slope 0.5.
    fn default() -> Self {
        SocketConfig {
            max_steps: 300,
            sigma0: 0.0,
            k: 0.002,
            press: 0.005,
            hold_slope: 0.5,
        }
    }
}

impl SocketConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if self.max_steps == 0 {
            return Err(param("max_steps", "at least one step is needed".into()));
        }
        for (name, v) in [
            ("sigma0", self.sigma0),
            ("k", self.k),
            ("press", self.press),
            ("hold_slope", self.hold_slope),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(param(
                    name,
                    format!("must be finite and non-negative, got {v}"),
                ));
            }
        }
        Ok(())
    }

    fn pmf(&self) -> PmfConfig {
        PmfConfig {
            sigma0: self.sigma0,
            k: self.k,
            ..PmfConfig::default()
        }
    }
}

/// The record of one socket episode.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SocketEpisode {
    /// The true plug positions: the start, then one per step (`steps + 1` points).
    pub path: Vec<Point3>,
    /// The belief features (socket frame) before each step and after the last (`steps + 1`).
    pub features: Vec<BeliefFeatures<3>>,
    /// The commanded displacements after the contact rule (metres), one per step.
    pub commands: Vec<Vector3>,
    /// What the plug felt: at the start, then after each step (`steps + 1`).
    pub touches: Vec<Touch>,
    /// The distance travelled along the true path (metres).
    pub distance: f64,
    /// Whether the plug found the socket.
    pub reached: bool,
    /// The number of control steps taken.
    pub steps: usize,
    /// How often the belief was restarted because a reading contradicted it entirely.
    pub restarts: usize,
    /// The first point at which the plug touched the wall or the socket, if any.
    pub first_contact: Option<Point3>,
}

impl SocketEpisode {
    /// The demonstration tuples `(direction, belief features)`: the unit commanded direction
    /// of each step with the features it was chosen on (steps with a zero command are left
    /// out).
    pub fn tuples(&self) -> impl Iterator<Item = (Vector3, BeliefFeatures<3>)> + '_ {
        self.commands
            .iter()
            .zip(&self.features)
            .filter_map(|(c, f)| {
                let n = c.norm();
                (n > 0.0).then(|| (c / n, *f))
            })
    }
}

/// What the actor and the critic learn from (sections 4.5.1-4.5.3), gathered from episodes:
/// for every step with a non-zero command, the sample `x = [direction (3), x_map (3), U]` of
/// the mixture policy and the transition `(b_t, r_{t+1}, b_{t+1}, terminal)` of the critic,
/// row for row. The reward is -1 per step and 0 for the step that finds the socket, which is
/// terminal (a search that ran out of steps ends on a non-terminal transition).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Experience {
    samples: Vec<f64>,
    beliefs: Vec<f64>,
    rewards: Vec<f64>,
    successors: Vec<f64>,
    terminals: Vec<bool>,
}

impl Experience {
    /// No experience yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds an episode's steps.
    pub fn add(&mut self, episode: &SocketEpisode) {
        let row = |f: &BeliefFeatures<3>| [f.map.x, f.map.y, f.map.z, f.entropy];
        for t in 0..episode.steps.min(episode.commands.len()) {
            let c = episode.commands[t];
            let n = c.norm();
            if n.is_nan() || n <= 0.0 || t + 1 >= episode.features.len() {
                continue;
            }
            let goal = t + 1 == episode.steps && episode.reached;
            let b = row(&episode.features[t]);
            self.samples.extend((c / n).iter());
            self.samples.extend(b);
            self.beliefs.extend(b);
            self.successors.extend(row(&episode.features[t + 1]));
            self.rewards.push(if goal { 0.0 } else { -1.0 });
            self.terminals.push(goal);
        }
    }

    /// The number of steps held.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether no step is held.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// The mixture policy's samples, `[direction, x_map, U]` per row (dimension 7).
    pub fn samples(&self) -> Result<Samples<'_>> {
        Samples::new(&self.samples, 7)
    }

    /// The critic's transitions over the belief features `[x_map, U]` (dimension 4).
    pub fn transitions(&self) -> Result<Transitions<'_>> {
        Transitions::new(
            4,
            &self.beliefs,
            &self.rewards,
            &self.successors,
            &self.terminals,
        )
    }

    /// The samples as `(direction, belief features)` pairs, for [`GmmPolicy::fit`](haptic_policy::control::GmmPolicy::fit).
    pub fn tuples(&self) -> Vec<(Vector3, BeliefFeatures<3>)> {
        self.samples
            .chunks_exact(7)
            .map(|r| {
                (
                    Vector3::new(r[0], r[1], r[2]),
                    BeliefFeatures {
                        map: Point3::new(r[3], r[4], r[5]),
                        entropy: r[6],
                    },
                )
            })
            .collect()
    }
}

/// The searcher of an episode: belief features, the felt reading and the current direction in,
/// a displacement out.
pub type SearchFn<'a> =
    dyn FnMut(&BeliefFeatures<3>, &Touch, &Vector3, &mut dyn Rng) -> Result<Vector3> + 'a;

/// Runs one episode of a policy (section 4.6, figure 4.5): the belief is first updated with
/// the reading at the start; each step it is compressed ([`SocketTask::compress`]), the
/// policy gives a displacement for the current direction (the unit vector of the last actual
/// displacement; zero at the start), the contact rule is applied, the plug moves through
/// [`SocketTask::slide`], and the filter is moved by the measured displacement and updated
/// with the reading. The episode stops when the plug finds the socket or after
/// [`SocketConfig::max_steps`] steps. The policy is reset first.
pub fn run_socket_episode<P: Policy<3> + ?Sized>(
    task: &SocketTask,
    start: &SocketStart,
    policy: &mut P,
    config: &SocketConfig,
    rng: &mut dyn Rng,
) -> Result<SocketEpisode> {
    policy.reset();
    run_search(
        task,
        start,
        &mut |b, _, d, r| policy.velocity(b, d, r),
        config,
        rng,
    )
}

/// The episode loop of [`run_socket_episode`] for any searcher, one that may also act on
/// the felt reading (a teacher). The noise of the measured displacements comes from a
/// generator seeded by one draw from `rng` at the start; every other draw from `rng` is the
/// searcher's. A non-finite displacement is an error.
pub fn run_search(
    task: &SocketTask,
    start: &SocketStart,
    act: &mut SearchFn<'_>,
    config: &SocketConfig,
    rng: &mut dyn Rng,
) -> Result<SocketEpisode> {
    config.validate()?;
    start.validate(task)?;
    let mut pmf = PointMassFilter::new(task.frame, task.prior(start)?, config.pmf())?;
    // The measurement noise has its own stream, so that the searcher's draws from `rng` do
    // not depend on how many steps the world has taken.
    let mut noise = ChaCha8Rng::seed_from_u64(rng.next_u64());
    // So do the ties of the belief's most likely cell.
    let mut ties = ChaCha8Rng::seed_from_u64(rng.next_u64());
    let mut restarts = 0;
    let mut observe = |pmf: &mut PointMassFilter<3>, touch: Touch, moved: Option<Vector3>| {
        let step = match moved {
            Some(v) => pmf
                .predict(&v)
                .and_then(|_| pmf.update_likelihoods(task.likelihood(touch))),
            None => pmf.update_likelihoods(task.likelihood(touch)),
        };
        match step {
            Ok(()) => Ok(()),
            Err(haptic_core::Error::ZeroEvidence { .. }) => {
                // Contradicted everywhere: start again from every place the plug can be.
                restarts += 1;
                *pmf = PointMassFilter::new(task.frame, task.lost()?, config.pmf())?;
                pmf.update_likelihoods(task.likelihood(touch))?;
                Ok(())
            }
            Err(e) => Err(Error::from(e)),
        }
    };
    let mut plug = start.truth;
    let mut touch = task.feel(plug);
    observe(&mut pmf, touch, None)?;
    let cap = config.max_steps.min(4096);
    let mut ep = SocketEpisode {
        path: Vec::with_capacity(cap + 1),
        features: Vec::with_capacity(cap + 1),
        commands: Vec::with_capacity(cap),
        touches: Vec::with_capacity(cap + 1),
        distance: 0.0,
        reached: task.reached(plug),
        steps: 0,
        restarts: 0,
        first_contact: touch.contact.then_some(plug),
    };
    ep.path.push(plug);
    ep.touches.push(touch);
    ep.features.push(task.compress(&pmf, &mut ties));
    let mut direction = Vector3::zeros();
    while !ep.reached && ep.steps < config.max_steps {
        let f = *ep
            .features
            .last()
            .expect("one entry per step and the start");
        let mut v = act(&f, &touch, &direction, rng)?;
        crate::table::check_command(&v)?;
        let pressing = touch.contact && task.facing_face(plug);
        if pressing && config.hold_slope > 0.0 && -v.x < config.hold_slope * v.yz().norm() {
            v.x = config.press;
        }
        let next = task.slide(plug, v);
        let moved = next - plug;
        // The displacement as measured: the true one plus the noise the filter's motion
        // model assumes, `N(0, sigma0^2 + k |v|)` per axis.
        let sd = (config.sigma0 * config.sigma0 + config.k * moved.norm()).sqrt();
        let measured = moved + gaussian3(&mut noise, Vector3::repeat(sd));
        plug = next;
        touch = task.feel(plug);
        observe(&mut pmf, touch, Some(measured))?;
        if ep.first_contact.is_none() && touch.contact {
            ep.first_contact = Some(plug);
        }
        direction = if moved.norm() > 1e-9 {
            moved / moved.norm()
        } else {
            direction
        };
        ep.commands.push(v);
        ep.path.push(plug);
        ep.touches.push(touch);
        ep.features.push(task.compress(&pmf, &mut ties));
        ep.distance += moved.norm();
        ep.steps += 1;
        ep.reached = task.reached(plug);
    }
    ep.restarts = restarts;
    Ok(ep)
}
