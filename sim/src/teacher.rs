//! Synthetic teachers for the table search (thesis, sections 3.3, 3.5.1 and 3.6.1).
//!
//! The thesis learns its policy from 150 searches by 15 blindfolded human volunteers. The
//! teachers here are **synthetic**: scripted searchers written to behave the way the thesis
//! describes its humans, not recordings of people. Like a blindfolded human they act only on
//! what a human has: the belief (its most likely position and its uncertainty), what the hand
//! feels now (the sensed feature vector), their memory of the search so far, and the layout of
//! the room (the table and the block are where they always are). They never see the true
//! position.
//!
//! - [`Style::RiskAverse`] (most of the panel): find the table (down onto it, or towards it and
//!   up over its edge when the hand meets a side), go to an edge, follow it to a corner to
//!   localise, then go to the goal, straight once certain or along the edges until level with
//!   the block. Which edge first, clockwise or not, and the route are drawn per teacher and
//!   per demonstration.
//! - [`Style::RiskProne`]: head for the believed goal from the start and leave the edges while
//!   still uncertain; they fall back on an edge only when the block is not where they thought.
//! - [`Style::Poor`]: as risk-averse, but with noisy headings, random wandering detours and
//!   more corners before they trust their belief. The thesis's teachers all accomplish the
//!   task, so [`Teacher::panel`] has none; the style remains for studies of poor teachers.
//!
//! "Certain" is a drop of the entropy below its value at the start by a per-teacher amount (5.5
//! to 7 nats for risk-averse teachers: a factor of 250 to 1100 in the volume of the belief),
//! so the teachers work with any belief compression whose entropy is in nats; a teacher that
//! has felt one corner more than it needs trusts its belief anyway. A corner counts whenever it
//! is felt, in any phase. A teacher that is certain heads for the goal from wherever it is on
//! the top, and one whose hand slides off an edge it was following (or seeking) comes back
//! onto the top and takes up that edge again (the next edge, when it slipped off near the
//! end of the one it followed: it has gone round a corner, which counts). On the top a teacher
//! keeps its heading to the goal for a few steps rather than re-aiming at every change of its
//! belief, so that a belief split between two places either side of the goal does not have
//! the hand go back and forth between them. At the believed goal with the block not felt, it
//! feels around: a square spiral of lines 5 cm apart out to 20 cm, which meets the block if
//! the belief was a few centimetres off (and heads for the goal again if the belief moves
//! away on the way). When the block is still not found, the teacher localises again on the
//! edges and trusts its belief only once certain again and after a corner (two corners after
//! a second miss).
//!
//! ```
//! use haptic_policy::compress::{Compress, CompressConfig, Compressor};
//! use haptic_sim::table::{EpisodeConfig, Start, TableTask};
//! use haptic_sim::teacher::{Style, Teacher};
//! use rand::SeedableRng;
//!
//! let task = TableTask::standard();
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
//! let mut teacher = Teacher::new(&task, Style::RiskAverse, &mut rng);
//! let mut compressor = Compressor::new(CompressConfig::default())?;
//! let config = EpisodeConfig { particles: 300, max_steps: 30, ..EpisodeConfig::default() };
//! let start = Start::uniform(&task, &mut rng);
//! let episode = teacher.demonstrate(&task, &start, &mut |pf| pf.compress_with(&mut compressor), &config, &mut rng)?;
//! assert!(episode.steps > 0);
//! # Ok::<(), haptic_sim::Error>(())
//! ```

use crate::table::{Episode, EpisodeConfig, FeaturesFn, Start, TableTask, run_with};
use crate::{Error, Result};
use haptic_core::sensing::{AxisBox, FeatureVector};
use haptic_core::{Point3, Vector3};
use haptic_policy::BeliefFeatures;
use haptic_policy::random::gaussian3;
use rand::{Rng, RngExt};

/// How a teacher searches (section 3.6.1: humans are mostly risk-averse).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Style {
    /// Localises on the table's edges and corners before heading for the goal.
    RiskAverse,
    /// Heads for the believed goal early, leaving the edges while still uncertain.
    RiskProne,
    /// Wanders, with noisy headings and long detours.
    Poor,
}

/// The phase of a teacher's search.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
enum Phase {
    /// Finding the table.
    #[default]
    Approach,
    /// On the table, moving out to an edge.
    SeekEdge,
    /// Following an edge (towards a corner).
    FollowEdge,
    /// Heading for the goal.
    ToGoal,
    /// Feeling around the believed goal when the block was not there: a square spiral.
    Sweep,
    /// A detour in a random direction.
    Wander,
}

/// What a teacher remembers of the current search.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Memory {
    phase: Phase,
    /// The phase to go back to after a detour.
    resume: Phase,
    /// Steps in the current phase.
    steps: usize,
    /// Steps since the last corner was felt.
    since_corner: usize,
    /// The entropy at the start.
    u0: Option<f64>,
    /// The edge followed or sought (0 front, 1 right, 2 back, 3 left).
    edge: usize,
    /// Corners felt.
    corners: usize,
    /// Consecutive steps in the air since contact was lost.
    air: usize,
    /// A committed heading: of a detour, or of the approach to the table.
    wander: Vector3,
    wander_left: usize,
    /// Times the block was not where the belief put it.
    misses: usize,
    /// The leg of the sweep's spiral under way (from 0).
    leg: usize,
    /// The heading to the goal kept for `commit` more steps.
    heading: Vector3,
    commit: usize,
    /// The edge followed when the hand slipped off the top, to take up again.
    slipped: Option<usize>,
    /// The last heading chosen (unit).
    last: Vector3,
}

/// A synthetic teacher (see the module docs): its style, its randomised habits, and its
/// memory of the current search.
#[derive(Clone, Debug, PartialEq)]
pub struct Teacher {
    style: Style,
    table: AxisBox<3>,
    goal: Point3,
    /// Largest step (metres).
    max_speed: f64,
    /// Downward part of a move on the table, relative to its horizontal part.
    press: f64,
    /// Entropy drop (nats) that counts as certain.
    drop: f64,
    /// Heading noise: the standard deviation of a Gaussian added to the unit heading.
    noise: f64,
    /// Corners to feel before trusting the belief.
    corners_needed: usize,
    /// Per-step chance of a detour.
    wander: f64,
    /// Goes to the goal along the edges (until level with the block) rather than straight.
    edge_route: bool,
    /// Follows edges clockwise (seen from above); drawn per demonstration.
    clockwise: bool,
    memory: Memory,
}

/// One recorded demonstration.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Demonstration {
    /// The teacher's index in the panel.
    pub teacher: usize,
    /// The teacher's style.
    pub style: Style,
    /// How the search started.
    pub start: Start,
    /// The search.
    pub episode: Episode,
}

impl Demonstration {
    /// The recorded tuples (section 3.4): for every step in which the hand moved, the unit
    /// vector of its actual displacement and the belief features it was chosen on (`x_map`,
    /// `U`).
    pub fn tuples(&self) -> impl Iterator<Item = (Vector3, BeliefFeatures<3>)> + '_ {
        let e = &self.episode;
        e.directions
            .iter()
            .zip(&e.features)
            .filter(|(d, _)| **d != Vector3::zeros())
            .map(|(d, f)| (*d, *f))
    }
}

fn uniform(rng: &mut dyn Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// Unit vector (zero stays zero).
fn unit(v: Vector3) -> Vector3 {
    let n = v.norm();
    if n > 1e-12 { v / n } else { Vector3::zeros() }
}

impl Teacher {
    /// A teacher of the given style for a task, its habits drawn at random (speed 1.2 to
    /// 1.8 cm per step, how hard it presses on the table, how certain it must be, how noisy
    /// its headings are, its route).
    pub fn new(task: &TableTask, style: Style, rng: &mut dyn Rng) -> Self {
        let (drop, noise, corners_needed, wander) = match style {
            Style::RiskAverse => (
                uniform(rng, 5.5, 7.0),
                uniform(rng, 0.05, 0.15),
                1 + usize::from(rng.random::<f64>() < 0.3),
                0.0,
            ),
            Style::RiskProne => (uniform(rng, 3.5, 5.0), uniform(rng, 0.1, 0.2), 0, 0.0),
            Style::Poor => (
                uniform(rng, 6.0, 7.5),
                uniform(rng, 0.2, 0.35),
                2 + usize::from(rng.random::<f64>() < 0.5),
                uniform(rng, 0.01, 0.03),
            ),
        };
        Teacher {
            style,
            table: task.table(),
            goal: task.goal(),
            max_speed: uniform(rng, 0.012, 0.018),
            press: uniform(rng, 0.1, 0.3),
            drop,
            noise,
            corners_needed,
            wander,
            edge_route: style == Style::RiskAverse && rng.random::<f64>() < 0.5,
            clockwise: rng.random::<f64>() < 0.5,
            memory: Memory::default(),
        }
    }

    /// A mixed panel of 15 teachers: 12 risk-averse and 3 risk-prone (section 3.6.1: most
    /// human searches are risk-averse), each with its own habits. The thesis's teachers all
    /// accomplish the task (section 3.2), so the panel has no [`Style::Poor`] teacher.
    pub fn panel(task: &TableTask, rng: &mut dyn Rng) -> Vec<Teacher> {
        let styles = [(Style::RiskAverse, 12), (Style::RiskProne, 3)];
        styles
            .iter()
            .flat_map(|&(s, n)| std::iter::repeat_n(s, n))
            .map(|s| Teacher::new(task, s, rng))
            .collect()
    }

    /// The teacher's style.
    pub fn style(&self) -> Style {
        self.style
    }

    /// Forgets the current search and draws the habits chosen per demonstration (clockwise or
    /// not).
    pub fn new_demonstration(&mut self, rng: &mut dyn Rng) {
        self.memory = Memory::default();
        self.clockwise = rng.random::<f64>() < 0.5;
    }

    /// Runs one search with this teacher (through the same episode loop as the policies,
    /// [`crate::table::run_episode`]); it starts a new demonstration first.
    pub fn demonstrate(
        &mut self,
        task: &TableTask,
        start: &Start,
        features: &mut FeaturesFn<'_>,
        config: &EpisodeConfig,
        rng: &mut dyn Rng,
    ) -> Result<Episode> {
        self.new_demonstration(rng);
        run_with(
            task,
            start,
            &mut |b, y, d, r| self.velocity(b, y, d, r),
            features,
            config,
            rng,
        )
    }

    /// The edge's tangent in the direction followed and its outward normal (horizontal).
    fn edge_frame(&self, edge: usize) -> (Vector3, Vector3) {
        let (t, n) = match edge % 4 {
            0 => (Vector3::x(), -Vector3::y()),
            1 => (Vector3::y(), Vector3::x()),
            2 => (-Vector3::x(), Vector3::y()),
            _ => (-Vector3::y(), -Vector3::x()),
        };
        (if self.clockwise { -t } else { t }, n)
    }

    /// The edge after `edge` in the direction followed.
    fn next_edge(&self, edge: usize) -> usize {
        if self.clockwise {
            (edge + 3) % 4
        } else {
            (edge + 1) % 4
        }
    }

    /// The top edge horizontally nearest to a point.
    fn nearest_edge(&self, p: &Point3) -> usize {
        let (lo, hi) = (self.table.min(), self.table.max());
        let d = [
            (p.y - lo.y).abs(),
            (hi.x - p.x).abs(),
            (hi.y - p.y).abs(),
            (p.x - lo.x).abs(),
        ];
        (0..4).min_by(|&a, &b| d[a].total_cmp(&d[b])).unwrap_or(0)
    }

    /// How far past the end of `edge` (in the direction followed) a point is (negative before
    /// the end).
    fn past_end(&self, edge: usize, p: &Point3) -> f64 {
        let (t, _) = self.edge_frame(edge);
        let (lo, hi) = (self.table.min(), self.table.max());
        // The end corner is the extreme of the top along t.
        let end = Vector3::new(
            if t.x > 0.0 { hi.x } else { lo.x },
            if t.y > 0.0 { hi.y } else { lo.y },
            0.0,
        );
        let along = |v: Vector3| v.x * t.x + v.y * t.y;
        along(p.coords) - along(end)
    }

    /// Whether a point is above the table's footprint (shrunk by `margin`).
    fn over_table(&self, p: &Point3, margin: f64) -> bool {
        let (lo, hi) = (self.table.min(), self.table.max());
        (0..2).all(|k| lo[k] + margin <= p[k] && p[k] <= hi[k] - margin)
    }

    /// Whether the belief is certain enough to head for the goal.
    fn done_localising(&self, entropy: f64) -> bool {
        let u0 = self.memory.u0.unwrap_or(entropy);
        let certain = entropy < u0 - self.drop;
        if self.memory.misses > 0 {
            // The block was not where the belief put it: a corner again (two after a second
            // miss) and certainty there, before trying once more.
            return certain && self.memory.corners >= self.memory.misses.min(2);
        }
        match self.style {
            Style::RiskProne => certain || self.memory.corners >= 1,
            _ => {
                (certain && self.memory.corners >= self.corners_needed)
                    || self.memory.corners > self.corners_needed
            }
        }
    }

    fn enter(&mut self, phase: Phase) {
        self.memory.phase = phase;
        self.memory.steps = 0;
        self.memory.air = 0;
        self.memory.commit = 0;
    }

    /// The teacher's next displacement (metres) from its belief features, what it feels now
    /// and the current direction of motion.
    pub fn velocity(
        &mut self,
        belief: &BeliefFeatures<3>,
        sensed: &FeatureVector,
        direction: &Vector3,
        rng: &mut dyn Rng,
    ) -> Result<Vector3> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(finite(belief.map.coords.as_slice())
            && belief.entropy.is_finite()
            && finite(sensed)
            && finite(direction.as_slice()))
        {
            return Err(Error::InvalidData {
                what: "a teacher's inputs",
                reason: format!(
                    "belief, sensed vector and direction must be finite, got {belief:?}, \
                     {sensed:?}, {direction:?}"
                ),
            });
        }
        self.memory.u0.get_or_insert(belief.entropy);
        self.memory.steps += 1;
        self.memory.since_corner += 1;
        let contact = sensed[3] < 0.5;
        if sensed[0] > 0.3 && self.memory.since_corner > 5 {
            // A corner, felt in whatever phase: a landmark.
            self.memory.corners += 1;
            self.memory.since_corner = 0;
        }
        if contact {
            self.memory.air = 0;
        } else {
            self.memory.air += 1;
        }
        let last = self.memory.last;
        if contact
            && last.xy().norm() > 0.7
            && direction.z < -0.7
            && self.memory.phase != Phase::Wander
        {
            // Pushing sideways but sliding down: against a side of the table, whatever the
            // belief says. Up the side, pressing into it, then find the top again.
            self.memory.wander = unit(Vector3::new(last.x, last.y, 0.0)) * 0.5 + Vector3::z();
            self.memory.wander_left = 6;
            self.memory.resume = Phase::Approach;
            self.enter(Phase::Wander);
        }
        if self.wander > 0.0
            && self.memory.phase != Phase::Wander
            && self.memory.phase != Phase::Approach
            && rng.random::<f64>() < self.wander
        {
            let a = uniform(rng, 0.0, std::f64::consts::TAU);
            self.memory.wander = Vector3::new(a.cos(), a.sin(), 0.0);
            self.memory.wander_left = 5 + (rng.random::<f64>() * 20.0) as usize;
            self.memory.resume = self.memory.phase;
            self.enter(Phase::Wander);
        }
        // A phase may hand over to another within the step; a few hand-overs at most.
        let mut heading = None;
        for _ in 0..4 {
            heading = self.heading(belief, sensed, rng);
            if heading.is_some() {
                break;
            }
        }
        let heading = heading.unwrap_or(-Vector3::z());
        let noisy = unit(unit(heading) + gaussian3(rng, Vector3::new(1.0, 1.0, 0.1) * self.noise));
        let careful = match self.memory.phase {
            Phase::FollowEdge => 0.01,
            Phase::SeekEdge => 0.012,
            Phase::Sweep => return Ok(noisy * SWEEP_STEP),
            _ => self.max_speed,
        };
        self.memory.last = noisy;
        let speed =
            (0.6 * (self.goal - belief.map).norm()).clamp(0.006, self.max_speed.min(careful));
        Ok(noisy * speed)
    }

    /// The heading of the current phase, or `None` after a hand-over to another phase.
    fn heading(
        &mut self,
        belief: &BeliefFeatures<3>,
        sensed: &FeatureVector,
        rng: &mut dyn Rng,
    ) -> Option<Vector3> {
        let f = Felt {
            map: belief.map,
            top: self.table.max().z,
            contact: sensed[3] < 0.5,
            edge: sensed[1] > 0.3,
            corner: sensed[0] > 0.3,
            down: Vector3::new(0.0, 0.0, -self.press),
            centre: Point3::from((self.table.min().coords + self.table.max().coords) * 0.5),
            entropy: belief.entropy,
        };
        let (map, top, contact) = (f.map, f.top, f.contact);
        if contact
            && map.z < top - 0.005
            && !self.over_table(&map, 0.0)
            && !matches!(self.memory.phase, Phase::Approach | Phase::Wander)
        {
            // Believed on a side of the table, below its top: find the top again (and the
            // edge it was following, if any).
            if self.memory.phase == Phase::FollowEdge {
                self.memory.slipped = Some(self.memory.edge);
            }
            self.enter(Phase::Approach);
            return None;
        }
        match self.memory.phase {
            Phase::Approach => self.approach(&f, rng),
            Phase::SeekEdge => self.seek_edge(&f),
            Phase::FollowEdge => self.follow_edge(&f),
            Phase::ToGoal => self.head_for_goal(&f),
            Phase::Sweep => self.sweep(&f),
            Phase::Wander => self.wander(&f),
        }
    }

    /// Coming down onto the table, or up a side of it.
    fn approach(&mut self, f: &Felt, rng: &mut dyn Rng) -> Option<Vector3> {
        let Felt {
            map,
            top,
            contact,
            centre,
            ..
        } = *f;
        if contact {
            if map.z < top - 0.005 && !self.over_table(&map, 0.0) {
                // Against a side: up it, pressing towards the table.
                let inward = unit(Vector3::new(centre.x - map.x, centre.y - map.y, 0.0));
                return Some(inward * 0.5 + Vector3::z());
            }
            if self.done_localising(f.entropy) {
                // Back on the top after slipping off it, and sure where: on to the goal.
                self.enter(Phase::ToGoal);
                return None;
            }
            if let Some(edge) = self.memory.slipped.take() {
                // Back on the top after slipping off an edge: along it again.
                self.memory.edge = edge;
                self.enter(Phase::FollowEdge);
                return None;
            }
            // The nearest edge, or now and then its neighbour.
            let nearest = self.nearest_edge(&map);
            self.memory.edge = match rng.random::<f64>() {
                u if u < 0.7 => nearest,
                u if u < 0.85 => (nearest + 1) % 4,
                _ => (nearest + 3) % 4,
            };
            self.enter(match self.style {
                Style::RiskProne => Phase::ToGoal,
                _ => Phase::SeekEdge,
            });
            return None;
        }
        if self.memory.air > 40 && self.style != Style::RiskProne {
            // Lost: long in the air without touching the table. Up, towards where the
            // table should be, then come down again.
            let inward = unit(Vector3::new(centre.x - map.x, centre.y - map.y, 0.0));
            self.memory.wander = inward * 0.3 + Vector3::z();
            self.memory.wander_left = 15;
            self.memory.resume = Phase::Approach;
            self.enter(Phase::Wander);
            return None;
        }
        if self.memory.steps == 1 || self.memory.steps.is_multiple_of(20) {
            // A blind searcher commits to a heading instead of chasing every change of
            // its belief: towards the table top (or the goal), coming down.
            let target = match self.style {
                Style::RiskProne => self.goal,
                _ => {
                    let (lo, hi) = (self.table.min(), self.table.max());
                    let inset = 0.1;
                    Point3::new(
                        map.x.clamp(lo.x + inset, hi.x - inset),
                        map.y.clamp(lo.y + inset, hi.y - inset),
                        top,
                    )
                }
            };
            self.memory.wander = unit(target - map);
        }
        let mut d = self.memory.wander;
        let flat = d.xy().norm();
        if !self.over_table(&map, 0.0) && map.z < top - 0.005 {
            // Below the top's height beside the table: rise while closing in.
            d.z = 0.5 * flat.max(0.1);
        } else {
            // Forwards and down: the table is in front and below.
            d.z = d.z.min(-0.5 * flat).min(-0.2);
        }
        Some(d)
    }

    /// Sliding on the top towards an edge.
    fn seek_edge(&mut self, f: &Felt) -> Option<Vector3> {
        let Felt {
            map,
            contact,
            edge: edge_felt,
            corner: corner_felt,
            down,
            ..
        } = *f;
        if self.memory.air > 0 && self.memory.steps > 1 {
            // The hand slid off the top: over the edge it was seeking. Back onto it, and along.
            self.memory.since_corner = 0;
            self.enter(Phase::FollowEdge);
            return None;
        }
        if self.done_localising(f.entropy) {
            // Sure where it is: no more edges to find.
            self.enter(Phase::ToGoal);
            return None;
        }
        if edge_felt || corner_felt {
            self.memory.edge = self.nearest_edge(&map);
            self.memory.since_corner = 0;
            self.enter(Phase::FollowEdge);
            return None;
        }
        if self.memory.steps > 80 {
            self.memory.edge = (self.memory.edge + 1) % 4;
            self.memory.steps = 0;
        }
        let (_, n) = self.edge_frame(self.memory.edge);
        Some(if contact {
            n + down
        } else {
            -n * 0.7 + Vector3::z() * 0.1
        })
    }

    /// Feeling along an edge, turning at its corners.
    fn follow_edge(&mut self, f: &Felt) -> Option<Vector3> {
        let Felt {
            map,
            top,
            contact,
            edge: edge_felt,
            corner: corner_felt,
            down,
            ..
        } = *f;
        let edge = self.memory.edge;
        if self.memory.air > 6 {
            // Off the top. Near the end of the edge (by the belief) the hand has gone round
            // the corner: a corner reached, and the next edge to take up; elsewhere the same
            // edge again.
            self.memory.slipped = Some(if self.past_end(edge, &map) > -CORNER_NEAR {
                if self.memory.since_corner > 5 {
                    self.memory.corners += 1;
                }
                self.memory.since_corner = 0;
                self.next_edge(edge)
            } else {
                edge
            });
            self.enter(Phase::Approach);
            return None;
        }
        let turn = (corner_felt && self.memory.since_corner == 0)
            || self.past_end(edge, &map) > 0.03
            || self.memory.steps > 250;
        if turn {
            // A corner felt (and counted), or the end of the edge passed (by the belief).
            if !corner_felt && self.past_end(edge, &map) > 0.03 {
                self.memory.corners += 1;
                self.memory.since_corner = 0;
            }
            self.memory.edge = self.next_edge(edge);
            self.memory.steps = 0;
        }
        if self.done_localising(f.entropy) {
            let (t, _) = self.edge_frame(self.memory.edge);
            let to_goal = self.goal - map;
            let ahead = to_goal.x * t.x + to_goal.y * t.y;
            if !self.edge_route || ahead < 0.05 {
                self.enter(Phase::ToGoal);
                return None;
            }
        }
        let (t, n) = self.edge_frame(self.memory.edge);
        // Feel along the edge: drift out over it while it is felt, back onto the top
        // (at the top's height, without pressing) when the hand is just past it.
        // Back towards the top's height when just past the edge.
        let level = if map.z > top + 0.001 { -0.05 } else { 0.1 };
        Some(if !contact {
            t * 0.3 - n * 0.7 + Vector3::z() * level
        } else if edge_felt || corner_felt {
            t + n * 0.15
        } else {
            t * 0.5 + n * 0.5 + down
        })
    }

    /// Heading for the goal once localised.
    fn head_for_goal(&mut self, f: &Felt) -> Option<Vector3> {
        let Felt {
            map,
            top,
            contact,
            down,
            ..
        } = *f;
        let d = self.goal - map;
        let flat = Vector3::new(d.x, d.y, 0.0);
        if flat.norm() < 0.02 && contact {
            // At the believed goal, and the block not felt: feel around for it.
            self.memory.leg = 0;
            self.enter(Phase::Sweep);
            return None;
        }
        if flat.norm() < 0.02 || self.memory.steps > 250 {
            self.missed(&map);
            return None;
        }
        if self.style != Style::RiskProne && self.memory.air > 4 && self.over_table(&map, 0.0) {
            self.enter(Phase::Approach);
            return None;
        }
        if contact || map.z <= top + 0.01 {
            // A heading kept for a few steps, not re-aimed at every change of the belief (a
            // belief split between two places about the goal would have the hand go back and
            // forth between them): up to GOAL_COMMIT steps, and for no more than half the way.
            if self.memory.commit == 0 {
                self.memory.heading = unit(flat);
                let steps = (flat.norm() / (2.0 * self.max_speed)) as usize;
                self.memory.commit = steps.clamp(1, GOAL_COMMIT);
            }
            self.memory.commit -= 1;
            Some(self.memory.heading + down)
        } else {
            // Still in the air: towards the goal, coming down on the way.
            let mut h = d;
            h.z = h.z.min(-0.5 * flat.norm());
            Some(h)
        }
    }

    /// The block is not where the belief puts it: localise again, on a corner.
    fn missed(&mut self, map: &Point3) {
        self.memory.misses += 1;
        self.memory.corners = 0;
        self.memory.edge = self.nearest_edge(map);
        self.enter(Phase::SeekEdge);
    }

    /// A square spiral on the top about the place the block was believed to be, legs of
    /// [`SWEEP_SPACING`], twice [`SWEEP_SPACING`], ... (two of each length, turning the way
    /// the teacher follows edges), [`SWEEP_STEP`] a step, out to [`SWEEP_LEGS`] legs; the
    /// block is met on the way if the belief was a few centimetres off (the episode ends
    /// when it is). Then the teacher has missed it. A belief that moves outside the spiral
    /// on the way sends the teacher to the goal again.
    fn sweep(&mut self, f: &Felt) -> Option<Vector3> {
        let leg = self.memory.leg;
        let length = SWEEP_SPACING * (leg / 2 + 1) as f64;
        let off = self.goal - f.map;
        if off.xy().norm() > length + SWEEP_SPACING {
            // The belief has moved well outside the spiral (a feature felt on the way): the
            // goal is elsewhere than where the sweep started. Head for it again.
            self.enter(Phase::ToGoal);
            return None;
        }
        if self.memory.steps as f64 * SWEEP_STEP > length + 1e-9 {
            self.memory.leg += 1;
            self.memory.steps = 1;
            if self.memory.leg >= SWEEP_LEGS {
                self.missed(&f.map);
                return None;
            }
            return self.sweep(f);
        }
        let turn = if self.clockwise { 3 } else { 1 };
        let (t, _) = self.edge_frame(0);
        let along = match (leg * turn) % 4 {
            0 => t,
            1 => Vector3::new(-t.y, t.x, 0.0),
            2 => -t,
            _ => Vector3::new(t.y, -t.x, 0.0),
        };
        Some(along + f.down)
    }

    /// Wandering off after being lost.
    fn wander(&mut self, f: &Felt) -> Option<Vector3> {
        let Felt { down, .. } = *f;
        if self.memory.wander_left == 0 {
            let resume = self.memory.resume;
            self.enter(resume);
            return None;
        }
        self.memory.wander_left -= 1;
        Some(self.memory.wander + down)
    }
}

/// The spacing (metres) of the lines of a teacher's sweep about the believed goal: the
/// hand meets the 5 cm block when it passes within the goal radius of it, so lines this far
/// apart cannot pass it by.
const SWEEP_SPACING: f64 = 0.05;

/// How near the end of an edge (metres, by the belief) a hand that slips off the top has
/// reached its corner.
const CORNER_NEAR: f64 = 0.05;

/// The most steps a teacher on the top keeps its heading to the goal.
const GOAL_COMMIT: usize = 8;

/// A sweep's step (metres).
const SWEEP_STEP: f64 = 0.01;

/// The legs of a sweep: out to 20 cm legs, a square of 20 cm about where it started.
const SWEEP_LEGS: usize = 8;

/// What the hand feels and believes at a step, for the phases of `Teacher::heading`.
#[derive(Clone, Copy)]
struct Felt {
    map: Point3,
    top: f64,
    contact: bool,
    edge: bool,
    corner: bool,
    down: Vector3,
    centre: Point3,
    /// The belief's entropy.
    entropy: f64,
}

/// Records `per_teacher` searches by each teacher, search `j` from the starting area `j mod 4`
/// of section 3.3 ([`Start::demonstration`]), through the episode loop with the given belief compression. The
/// thesis has 15 teachers with 10 searches each (150 searches, about 20,000 tuples,
/// [`Demonstration::tuples`]); these teachers move up to 1.2 to 1.8 cm per step (their own
/// largest step; 1 cm along an edge)
/// and take longer searches, so the same panel gives more tuples: cap them with
/// [`EpisodeConfig::max_steps`] or subsample.
pub fn demonstrations(
    task: &TableTask,
    teachers: &[Teacher],
    per_teacher: usize,
    features: &mut FeaturesFn<'_>,
    config: &EpisodeConfig,
    rng: &mut dyn Rng,
) -> Result<Vec<Demonstration>> {
    let mut out = Vec::with_capacity(teachers.len() * per_teacher);
    for (i, teacher) in teachers.iter().enumerate() {
        for j in 0..per_teacher {
            let start = Start::demonstration(task, j % 4, rng)?;
            let mut t = teacher.clone();
            let episode = t.demonstrate(task, &start, features, config, rng)?;
            out.push(Demonstration {
                teacher: i,
                style: t.style,
                start,
                episode,
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_policy::compress::{Compress, CompressConfig, Compressor};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn config() -> EpisodeConfig {
        EpisodeConfig {
            particles: 600,
            max_steps: 500,
            ..EpisodeConfig::default()
        }
    }

    fn run_style(style: Style, runs: usize, seed: u64) -> Vec<Demonstration> {
        let task = TableTask::standard();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let teachers: Vec<_> = (0..runs)
            .map(|_| Teacher::new(&task, style, &mut rng))
            .collect();
        let mut modes = Compressor::new(CompressConfig::default()).unwrap();
        demonstrations(
            &task,
            &teachers,
            1,
            &mut |pf| pf.compress_with(&mut modes),
            &config(),
            &mut rng,
        )
        .unwrap()
    }

    /// Statistical, and slow in a debug build: `cargo test --release`.
    #[test]
    #[cfg_attr(debug_assertions, ignore = "statistical: run with --release")]
    fn teachers_reach_the_goal_in_many_demonstrations() {
        let config = EpisodeConfig {
            particles: 2000,
            max_steps: 1200,
            ..EpisodeConfig::default()
        };
        let task = TableTask::standard();
        let mut rates = Vec::new();
        for (style, seed) in [(Style::RiskProne, 12), (Style::RiskAverse, 11)] {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let teachers: Vec<_> = (0..8)
                .map(|_| Teacher::new(&task, style, &mut rng))
                .collect();
            let mut modes = Compressor::new(CompressConfig::default()).unwrap();
            let demos = demonstrations(
                &task,
                &teachers,
                1,
                &mut |pf| pf.compress_with(&mut modes),
                &config,
                &mut rng,
            )
            .unwrap();
            rates.push(demos.iter().filter(|d| d.episode.reached).count());
        }
        // Measured 8 and 8 of 8 with these seeds, each from the first starting area (in
        // front of the table). A search still fails when the belief loses the truth (the
        // sensor's range is millimetres, and few particles survive a touch), which sends the
        // teacher the wrong way.
        assert!(rates[0] >= 6, "risk-prone: {} of 8", rates[0]);
        assert!(rates[1] >= 7, "risk-averse: {} of 8", rates[1]);
    }

    #[test]
    fn a_teacher_feels_around_the_believed_goal_for_a_block_a_few_centimetres_off() {
        // The belief says the hand is at the goal on the top, and stays so; the block is not
        // felt. The commands, added up from where the hand truly is, pass within the goal
        // radius of the block for a hand up to 8 cm off in any direction, then the teacher
        // counts a miss.
        let task = TableTask::standard();
        let (goal, b) = (task.goal(), task.block());
        let near_block = |p: Vector3| {
            let dx = (b.min().x - p.x).max(p.x - b.max().x).max(0.0);
            let dy = (b.min().y - p.y).max(p.y - b.max().y).max(0.0);
            dx.hypot(dy) < task.goal_radius()
        };
        let belief = BeliefFeatures {
            map: goal,
            entropy: -9.0,
        };
        let on_top = [0.0, 0.0, 1.0, 0.0];
        for (k, seed) in (0..16).zip(20..) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut t = Teacher::new(&task, Style::RiskAverse, &mut rng);
            t.memory.phase = Phase::ToGoal;
            let a = std::f64::consts::TAU * k as f64 / 16.0;
            let r = 0.04 + 0.04 * (k % 2) as f64;
            let mut hand = goal.coords + Vector3::new(a.cos(), a.sin(), 0.0) * r;
            let mut met = false;
            for _ in 0..200 {
                let v = t
                    .velocity(&belief, &on_top, &Vector3::x(), &mut rng)
                    .unwrap();
                hand += Vector3::new(v.x, v.y, 0.0);
                met |= near_block(hand);
                if t.memory.misses > 0 {
                    break;
                }
            }
            assert!(
                met,
                "hand {r} m off at {a} rad: the sweep passed the block by"
            );
            assert_eq!(t.memory.misses, 1, "the sweep ends in a miss");
        }
    }

    #[test]
    fn risk_averse_teachers_feel_more_edges_than_risk_prone_ones() {
        // The mean sensed edge probability along the path (figure 3.8's expected sensation).
        let edge = |demos: &[Demonstration]| {
            let all: Vec<f64> = demos.iter().map(|d| d.episode.mean_sensed()[1]).collect();
            all.iter().sum::<f64>() / all.len() as f64
        };
        let averse = edge(&run_style(Style::RiskAverse, 4, 3));
        let prone = edge(&run_style(Style::RiskProne, 4, 4));
        assert!(
            averse > 1.5 * prone,
            "edge sensation: averse {averse}, prone {prone}"
        );
    }

    #[test]
    fn a_panel_is_mixed_and_demonstrations_record_tuples() {
        let task = TableTask::standard();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let panel = Teacher::panel(&task, &mut rng);
        assert_eq!(panel.len(), 15);
        let count = |s| panel.iter().filter(|t| t.style() == s).count();
        assert_eq!(
            (
                count(Style::RiskAverse),
                count(Style::RiskProne),
                count(Style::Poor)
            ),
            (12, 3, 0)
        );
        // Habits differ between teachers of one style.
        assert_ne!(panel[0], panel[1]);
        let mut modes = Compressor::new(CompressConfig::default()).unwrap();
        let small = EpisodeConfig {
            particles: 200,
            max_steps: 40,
            ..EpisodeConfig::default()
        };
        let two = [panel[0].clone(), panel[14].clone()];
        let mut f = |pf: &crate::table::TableFilter| pf.compress_with(&mut modes);
        let demos = demonstrations(&task, &two, 2, &mut f, &small, &mut rng).unwrap();
        assert_eq!(demos.len(), 4);
        assert_eq!(demos[3].teacher, 1);
        assert_eq!(demos[3].style, Style::RiskProne);
        for d in &demos {
            let tuples: Vec<_> = d.tuples().collect();
            assert!(!tuples.is_empty() && tuples.len() <= d.episode.steps);
            for (dir, _) in &tuples {
                assert!((dir.norm() - 1.0).abs() < 1e-9);
            }
        }
    }
}
