//! Synthetic teachers for the power-socket search (thesis, section 4.3).
//!
//! In the thesis, ten blindfolded people each searched the wall fifteen times for the socket,
//! starting somewhere in the start region, facing the wall and disoriented, and their searches
//! were recorded as demonstrations. The teachers here are **synthetic**: scripted searchers
//! written to behave the way the thesis describes its humans, not recordings of people. Their
//! habits (speeds, heading noise, certainty thresholds, routes, detours) are drawn from ranges
//! chosen to describe plausible human habits; they were not tuned to give any ranking of the
//! policies learned from them.
//!
//! Like a blindfolded human, a teacher acts only on what a human has: the belief features (the
//! most likely position in the socket's frame and the entropy), what the plug feels now
//! ([`Touch`]), its memory of the current search (its phase, which edges and corners it has
//! felt, how far it has moved along the wall) and the layout it was told about (the wall's
//! extent and the socket's place on it, from [`SocketTask::geometry`] and
//! [`SocketTask::goal`]). It never sees the true position: [`SocketTeacher::act`] has no
//! argument that holds it.
//!
//! ```
//! use haptic_sim::socket::teacher::{SocketStyle, SocketTeacher};
//! use haptic_sim::socket::{SocketConfig, SocketStart, SocketTask};
//! use rand::SeedableRng;
//!
//! let task = SocketTask::standard()?;
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
//! let panel = SocketTeacher::panel(&mut rng);
//! assert_eq!(panel.len(), 10);
//! // One search by a direct teacher, from in front of the socket's column.
//! let mut teacher = SocketTeacher::new(SocketStyle::Direct, &mut rng);
//! let config = SocketConfig { max_steps: 60, ..SocketConfig::default() };
//! let episode = teacher.demonstrate(&task, &SocketStart::center(&task), &config, &mut rng)?;
//! assert!(episode.first_contact.is_some()); // it went forward to the wall
//! assert_eq!(episode.tuples().count(), episode.steps); // it never stands still
//! # Ok::<(), haptic_sim::Error>(())
//! ```
//!
//! ## How they search
//! Every teacher first goes forward through the air until it touches the wall; then, by style
//! ([`SocketStyle`]):
//! - [`SocketStyle::TopEdge`]: straight up to the top edge, then, by a habit drawn per
//!   demonstration (30 to 70% of the time, per teacher), along the edge to a top corner and
//!   from there straight to the socket; otherwise along the edge to the believed socket's
//!   column and down to the socket's height, which the top edge told it (not trusting the
//!   belief's side, which it has not localised).
//! - [`SocketStyle::Corner`]: diagonally up towards the top corner nearer by the belief (the
//!   preferred one when the belief does not tell, as it does not after a uniform start), along
//!   whichever edge it meets first to the corner, and straight to the socket once certain.
//! - [`SocketStyle::Direct`]: straight at the believed socket, following the belief's most
//!   likely position as it moves.
//! - [`SocketStyle::Poor`]: any of these routes, searched poorly: noisy headings; fast, sloppy
//!   moves that slip off the wall's edges; detours off the wall (a chance of 0.6 to 1.2% per
//!   step on it: out for 3 to 8 steps in a random direction and about as far back) and random
//!   wandering on it (1 to 2%, for 3 to 10 steps or until it feels an edge ahead); slow to
//!   trust the belief (a certainty it seldom reaches, so that it feels a corner for 12 to 20
//!   steps; 60 to 90% of the time the other top corner too; and after slipping off the wall,
//!   30 to 60% of the time, once a search, a top corner again).
//!
//! On the way to the socket a teacher follows the belief's most likely position as it moves,
//! but, unless the belief is certain, not a jump of it by more than 6 cm from where its own
//! moves have taken it (an uncertain belief's most likely cell flits between places) until
//! the jump has held for four steps. It takes the socket as missed when the belief has the
//! plug within 2.5 cm of the socket's centre and it touches nothing, when the belief's most
//! likely position jumps away while the teacher takes itself to be within 7 cm of the socket,
//! or when it has moved 1.3 times the distance to the socket it believed when it set off
//! (plus 2.5 cm). It then searches around where it is: along the believed height, 25 to 35 cm
//! one way and twice that back, when it knows its height but not its side; otherwise a growing
//! square spiral (rings 5 to 7 cm apart, out to 9 to 12 cm for a direct teacher, 8 to 11 cm
//! for the others) that turns early at an edge it feels ahead (the socket is not past it).
//! When that fails too it localises at a top corner (the other one if it has felt one) and
//! heads for the socket again.
//!
//! A teacher that loses the wall (over an edge, or pulling back by mistake) backs off it and
//! approaches it again, coming back onto the wall away from the edges it felt last (or back
//! the way it came), and moves carefully (60% of its speed) for a while. One that pushes
//! forward 5 cm further than its belief moves forward without feeling anything (past an edge,
//! against the frame behind the wall; 15 cm before it has touched the wall, whose distance the
//! belief knows only to the start region's depth) backs off and comes again towards the
//! middle of the wall as the belief has it. A phase that is interrupted (by losing the wall, a
//! detour or wandering) is taken up where it was left.
//!
//! The teachers move 1.5 to 2 cm per step in the air and 1.2 to 1.8 cm on the wall, pressing
//! on it. A careful (not poor) teacher never moves more than 95% of the edge band along `y` or
//! `z` in a step on the wall, so it cannot step over an edge without feeling it; a poor
//! teacher moves 1.3 to 2 cm without that care (on the standard wall, whose edges are felt
//! within 2.5 cm, no step is long enough to cross that band unfelt). Heading noise is a
//! Gaussian of 0.05 to 0.15 (direct teachers 0.08 to 0.2, poor ones 0.25 to 0.4) added to the
//! unit heading. Speeds and noise vary by up to 10% and 20% between demonstrations, within 1 to
//! 2 cm per step; the side and the route are drawn per demonstration.
//!
//! ## Certainty
//! "Certain" is a drop of the entropy below its value at the start by a per-teacher amount:
//! 4.5 to 5.5 nats (6 to 6.6 for poor teachers), varied by up to 0.2 nats per demonstration.
//! Measured on the standard task from a uniform start (about -4.6 nats): touching the wall
//! lowers the entropy by about 1 nat, feeling the top edge by 2.5 to 4, reaching a top corner
//! by 4 to 6, and a few small moves feeling the corner by up to 6.3 (the motion noise raises
//! it again as the plug moves on). The teachers ask at a corner: a careful one is usually
//! certain at once or after a few small moves; one that stays uncertain trusts its belief
//! anyway after feeling the corner for a while (8 to 20 steps; poor teachers, whose threshold
//! is seldom reached, 12 to 20).
//!
//! ## Measured
//! The panel of [`SocketTeacher::panel`] (seed 1 of `ChaCha8Rng`), teacher `i` searching from
//! starts `i, i + 10, ..., i + 140` of [`SocketStart::grid`]`(task, 3, 10, 5)` (the thesis's
//! 150) on the standard task with [`SocketConfig::default`] (at most 300 steps):
//!
//! | teacher | style | found | mean path (m, all 15) | mean steps |
//! |---|---|---|---|---|
//! | 0 | TopEdge | 15/15 | 1.62 | 121 |
//! | 1 | TopEdge | 15/15 | 1.56 | 104 |
//! | 2 | TopEdge | 15/15 | 1.36 | 91 |
//! | 3 | Corner | 15/15 | 1.53 | 92 |
//! | 4 | Corner | 15/15 | 1.49 | 87 |
//! | 5 | Corner | 15/15 | 1.46 | 100 |
//! | 6 | Direct | 15/15 | 1.54 | 96 |
//! | 7 | Direct | 15/15 | 1.88 | 145 |
//! | 8 | Poor | 14/15 | 2.16 | 148 |
//! | 9 | Poor | 12/15 | 2.57 | 166 |
//!
//! The panel finds the socket in 146 of the 150 searches (97%): the eight careful teachers in
//! all of theirs with mean paths of 1.4 to 1.9 m, the poor ones in 14 and 12 of 15 with the
//! two longest paths, 2.2 and 2.6 m, and the most steps. The panels of seeds 2 to 20 find it
//! in 143 to 149 of 150, their poor teachers in 11 to 15 of 15, always with the two longest
//! mean paths. The 150 searches take 17,243 control steps, 4 s in a release build on one core;
//! the belief's update (about a quarter of a millisecond a step) is nearly all of it. The
//! ignored test `socket_teacher_panel_numbers` prints these numbers (`SEEDS=1,2,3` for
//! several panels).

use super::{SocketConfig, SocketEpisode, SocketStart, SocketTask, Touch, run_search};
use crate::{Error, Result};
use haptic_core::{Vector2, Vector3};
use haptic_policy::BeliefFeatures;
use haptic_policy::random::{gaussian3, normal_pair};
use rand::{Rng, RngExt};

/// How a teacher searches (section 4.3: the humans localise on the wall's top edge and its
/// corners, or head for the socket straight away; a few search poorly).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum SocketStyle {
    /// Forward to the wall and up to its top edge; then, by a habit drawn per demonstration,
    /// along the edge to a top corner and from there straight to the socket, or down to the
    /// believed socket height and along it.
    TopEdge,
    /// Forward to the wall, diagonally up to the nearer top corner by the belief (the
    /// preferred one when the belief does not tell), and straight to the socket once certain.
    Corner,
    /// Forward to the wall and straight at the believed socket; when it is not there, a growing
    /// square spiral around the believed socket, then a top corner to localise.
    Direct,
    /// Any of the routes above, searched poorly: noisy headings and fast, sloppy moves that
    /// slip off the wall's edges, detours that leave the wall and come back, random wandering
    /// on it, and slow to trust the belief (a stricter certainty, and mostly the other top
    /// corner too).
    Poor,
}

/// The route a teacher takes in one demonstration.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
enum Plan {
    /// Up to the top edge, along it to a top corner, then to the socket.
    #[default]
    TopCorner,
    /// Up to the top edge, down to the believed socket height, then along it.
    TopColumn,
    /// Diagonally up to a top corner, then to the socket.
    Corner,
    /// Straight at the believed socket, then a spiral.
    Direct,
}

/// The phase of a teacher's search.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
enum Phase {
    /// Forward, through the air, to the wall.
    #[default]
    Approach,
    /// Up the wall to its top edge.
    Climb,
    /// Along the top edge to the believed socket's column.
    Column,
    /// To a top corner: diagonally up until an edge is felt, then along it.
    ToCorner,
    /// At a corner: feeling it with small moves until certain (or out of patience).
    FeelCorner,
    /// On the wall, straight at the believed socket.
    ToSocket,
    /// Along the believed socket height, one way and then the other.
    Sweep,
    /// A growing square spiral around the point where the socket was believed to be.
    Spiral,
    /// Contact lost unexpectedly: back off the wall, then approach it again.
    Recover,
    /// A detour off the wall in a random direction.
    Detour,
    /// Wandering on the wall in a random direction.
    Wander,
}

impl Phase {
    /// Whether the teacher expects to be on the wall in this phase.
    fn on_wall(self) -> bool {
        !matches!(self, Phase::Approach | Phase::Recover | Phase::Detour)
    }
}

/// A teacher's habits: drawn per teacher, varied a little per demonstration.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Habits {
    /// Step in the air (metres).
    air_speed: f64,
    /// Step on the wall (metres).
    wall_speed: f64,
    /// Heading noise: the standard deviation of a Gaussian added to the unit heading.
    noise: f64,
    /// The push into the wall of a move on it, relative to its sideways part.
    press: f64,
    /// Entropy drop below the start's (nats) that counts as certain.
    drop: f64,
    /// Steps spent feeling a corner before trusting the belief anyway.
    patience: usize,
    /// Preferred side: `1` right (`+y`), `-1` left.
    side: f64,
    /// Chance of taking the preferred side in a demonstration.
    keep_side: f64,
    /// Chance of going on from the top edge to a corner (rather than down to the socket's
    /// height).
    corner_bias: f64,
    /// Sideways part of the diagonal towards a top corner, relative to its upward part.
    lean: f64,
    /// Spacing of the search spiral's rings (metres).
    spiral_step: f64,
    /// Half-width of the spiral before giving up on it (metres).
    spiral_reach: f64,
    /// Half-length of a sweep along the socket's height (metres).
    sweep: f64,
    /// Per-step chance of a detour off the wall.
    detour: f64,
    /// Per-step chance of wandering on the wall.
    wander: f64,
    /// Chance of checking the other top corner before trusting the belief.
    second_corner: f64,
    /// Chance of localising again at a top corner after losing the wall.
    distrust: f64,
}

/// The layout a teacher knows, in the socket's frame (the frame of the belief features).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Layout {
    /// The wall's face, `x`.
    face: f64,
    /// The wall's extent in `y`.
    y: (f64, f64),
    /// The wall's extent in `z`.
    z: (f64, f64),
    /// Edges are felt within this distance (metres).
    band: f64,
}

/// What a teacher remembers of the current search.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Memory {
    plan: Plan,
    phase: Phase,
    /// The phase to go on with after a recovery, a detour or a wander, and how far it got.
    resume: Option<Progress>,
    /// Steps in the current phase.
    steps: usize,
    /// Steps in the search.
    total: usize,
    /// Distance moved along the wall in the current phase or leg (metres, as commanded).
    odo: f64,
    /// The entropy at the start.
    u0: Option<f64>,
    /// The side of this search's corner (`1` right, `-1` left).
    side: f64,
    /// Turn of the spiral (`1` or `-1`).
    hand: f64,
    /// The top edge has been felt.
    top_known: bool,
    /// A side edge has been felt.
    side_known: bool,
    /// Corners felt.
    corners: usize,
    /// The other top corner has been checked (poor teachers).
    checked: bool,
    /// Times the socket was not where it was believed.
    misses: usize,
    /// Legs of the spiral or the sweep done.
    leg: usize,
    /// Current sweep direction (`1` right, `-1` left).
    sweep_dir: f64,
    /// A committed direction (recovery, detour, wander) and its length in steps.
    heading: Vector3,
    length: usize,
    /// Steps of careful (slower) moves left after a slip.
    careful: usize,
    /// The last command (metres).
    last: Vector3,
    /// The last reading on the wall.
    felt: Touch,
    /// The way back onto the wall after leaving it (zero when on it).
    inward: Vector2,
    /// Forward travel through the air in the current approach (metres, as commanded).
    reach: f64,
    /// The belief's most likely `x` when the approach began.
    x0: Option<f64>,
    /// The travel allowed to the believed socket before taking it as missed (metres).
    budget: Option<f64>,
    /// Where the teacher takes itself to be on the way to the socket (the wall's plane).
    track: Option<Vector2>,
    /// Steps in a row the belief has disagreed with `track`.
    doubt: usize,
    /// A top corner was sought again after losing the wall (poor teachers, once a search).
    distrusted: bool,
    /// The wall has been touched in this search.
    touched: bool,
    /// The wall was lost unexpectedly (a slip), not left on purpose (a detour).
    slipped: bool,
}

impl Memory {
    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.steps = 0;
        self.odo = 0.0;
        self.leg = 0;
        self.reach = 0.0;
        self.x0 = None;
        self.budget = None;
        self.track = None;
        self.doubt = 0;
    }

    /// How far the current phase has got.
    fn pause(&self) -> Progress {
        Progress {
            phase: self.phase,
            steps: self.steps,
            odo: self.odo,
            leg: self.leg,
            budget: self.budget,
        }
    }

    /// Takes up a phase where it was left.
    fn take_up(&mut self, p: Progress) {
        self.enter(p.phase);
        self.steps = p.steps;
        self.odo = p.odo;
        self.leg = p.leg;
        self.budget = p.budget;
    }
}

/// How far a phase got before it was interrupted, to take it up again where it was left.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Progress {
    phase: Phase,
    steps: usize,
    odo: f64,
    leg: usize,
    budget: Option<f64>,
}

impl Progress {
    /// A phase from its start.
    fn fresh(phase: Phase) -> Self {
        Progress {
            phase,
            steps: 0,
            odo: 0.0,
            leg: 0,
            budget: None,
        }
    }
}

/// A move chosen by a phase.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Move {
    /// Along the wall's plane (`y`, `z`), pressing on it, at `scale` times the wall speed.
    Wall(Vector2, f64),
    /// Through the air, at the air speed.
    Air(Vector3),
}

/// A synthetic socket-search teacher (see the module docs): its style, its randomised habits
/// and its memory of the current search.
#[derive(Clone, Debug, PartialEq)]
pub struct SocketTeacher {
    style: SocketStyle,
    habits: Habits,
    /// The habits of the current demonstration.
    today: Habits,
    /// The largest step along the wall (metres): below the edge band for careful teachers.
    wall_cap: f64,
    layout: Option<Layout>,
    memory: Memory,
}

fn uniform(rng: &mut dyn Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

fn unit3(v: Vector3) -> Vector3 {
    let n = v.norm();
    if n > 1e-12 { v / n } else { Vector3::zeros() }
}

fn unit2(v: Vector2) -> Vector2 {
    let n = v.norm();
    if n > 1e-12 { v / n } else { Vector2::zeros() }
}

/// The believed socket is taken as missed when the belief puts the plug this close (metres,
/// in the wall's plane) to the socket's centre without touching the socket.
const ARRIVE: f64 = 0.025;

/// On the way to the socket, the belief is not trusted when its most likely position jumps
/// by more than this (metres) from where the teacher's own moves have taken it ...
const JUMP: f64 = 0.06;

/// ... unless it does so this many steps in a row.
const INSIST: usize = 4;

/// A teacher that believes itself this close (metres) to the socket when the belief's most
/// likely position jumps away searches there.
const NEAR: f64 = 0.07;

/// The way to the believed socket is given up (the socket taken as missed) after moving this
/// many times the distance believed at the outset (plus `ARRIVE`).
const OVERSHOOT: f64 = 1.3;

/// An approach is taken as past the wall's edge when the teacher has pushed forward this much
/// (metres) more than the belief has moved forward, without feeling anything.
const STALL: f64 = 0.05;

/// Steps of pulling back off the wall in a recovery.
const BACK_STEPS: usize = 3;

/// Steps of careful moves after a slip off the wall.
const CAREFUL_STEPS: usize = 12;

impl SocketTeacher {
    /// A teacher of the given style, its habits drawn at random (module docs): its speed (1.5
    /// to 2 cm per step in the air, 1.2 to 1.8 cm on the wall, 1.3 to 2 cm for a poor teacher),
    /// heading noise, how certain it must be and how long it feels a corner, its preferred
    /// side, how often it goes from the top edge to a corner, its spiral and sweep, and (poor
    /// teachers) how often it makes detours, wanders, checks the other corner or distrusts its
    /// belief.
    pub fn new(style: SocketStyle, rng: &mut dyn Rng) -> Self {
        let poor = style == SocketStyle::Poor;
        let habits = Habits {
            air_speed: uniform(rng, 0.015, 0.02),
            wall_speed: if poor {
                uniform(rng, 0.013, 0.02)
            } else {
                uniform(rng, 0.012, 0.018)
            },
            noise: match style {
                SocketStyle::Poor => uniform(rng, 0.25, 0.4),
                SocketStyle::Direct => uniform(rng, 0.08, 0.2),
                _ => uniform(rng, 0.05, 0.15),
            },
            press: uniform(rng, 0.2, 0.4),
            drop: if poor {
                uniform(rng, 6.0, 6.6)
            } else {
                uniform(rng, 4.5, 5.5)
            },
            patience: if poor {
                12 + (rng.random::<f64>() * 8.0) as usize
            } else {
                8 + (rng.random::<f64>() * 12.0) as usize
            },
            side: if rng.random::<f64>() < 0.5 { -1.0 } else { 1.0 },
            keep_side: uniform(rng, 0.6, 0.9),
            corner_bias: uniform(rng, 0.3, 0.7),
            lean: uniform(rng, 0.7, 1.5),
            spiral_step: uniform(rng, 0.05, 0.07),
            spiral_reach: if style == SocketStyle::Direct {
                uniform(rng, 0.09, 0.12)
            } else {
                uniform(rng, 0.08, 0.11)
            },
            sweep: uniform(rng, 0.25, 0.35),
            detour: if poor {
                uniform(rng, 0.006, 0.012)
            } else {
                0.0
            },
            wander: if poor { uniform(rng, 0.01, 0.02) } else { 0.0 },
            second_corner: if poor { uniform(rng, 0.6, 0.9) } else { 0.0 },
            distrust: if poor { uniform(rng, 0.3, 0.6) } else { 0.0 },
        };
        SocketTeacher {
            style,
            habits,
            today: habits,
            wall_cap: f64::INFINITY,
            layout: None,
            memory: Memory::default(),
        }
    }

    /// The panel of the thesis's size, 10 teachers, each with its own habits: 3
    /// [`SocketStyle::TopEdge`], 3 [`SocketStyle::Corner`], 2 [`SocketStyle::Direct`] and 2
    /// [`SocketStyle::Poor`], in that order.
    pub fn panel(rng: &mut dyn Rng) -> Vec<SocketTeacher> {
        [
            (SocketStyle::TopEdge, 3),
            (SocketStyle::Corner, 3),
            (SocketStyle::Direct, 2),
            (SocketStyle::Poor, 2),
        ]
        .iter()
        .flat_map(|&(s, n)| std::iter::repeat_n(s, n))
        .map(|s| SocketTeacher::new(s, rng))
        .collect()
    }

    /// The teacher's style.
    pub fn style(&self) -> SocketStyle {
        self.style
    }

    /// Starts a new search on `task`: forgets the last one, takes the task's layout (the
    /// wall, the socket's place on it: what the teacher was told), and draws the habits of this
    /// demonstration (speeds and noise varied by up to 10% and 20%, within 1 to 2 cm per step;
    /// the certainty by up to 0.2 nats; the side and the route).
    pub fn begin(&mut self, task: &SocketTask, rng: &mut dyn Rng) {
        let g = task.geometry();
        let c = task.goal();
        let layout = Layout {
            face: g.wall.min().x - c.x,
            y: (g.wall.min().y - c.y, g.wall.max().y - c.y),
            z: (g.wall.min().z - c.z, g.wall.max().z - c.z),
            band: g.edge_band,
        };
        self.layout = Some(layout);
        self.wall_cap = if self.style == SocketStyle::Poor {
            f64::INFINITY
        } else {
            0.95 * layout.band
        };
        let h = self.habits;
        let mut today = h;
        today.air_speed = (h.air_speed * uniform(rng, 0.9, 1.1)).clamp(0.01, 0.02);
        today.wall_speed = (h.wall_speed * uniform(rng, 0.9, 1.1)).clamp(0.01, 0.02);
        today.noise *= uniform(rng, 0.8, 1.2);
        today.drop += uniform(rng, -0.2, 0.2);
        self.today = today;
        let side = if rng.random::<f64>() < h.keep_side {
            h.side
        } else {
            -h.side
        };
        let corner = rng.random::<f64>() < h.corner_bias;
        let plan = match self.style {
            SocketStyle::TopEdge if corner => Plan::TopCorner,
            SocketStyle::TopEdge => Plan::TopColumn,
            SocketStyle::Corner => Plan::Corner,
            SocketStyle::Direct => Plan::Direct,
            SocketStyle::Poor => match rng.random::<f64>() {
                u if u < 0.35 => Plan::Corner,
                u if u < 0.65 => Plan::TopCorner,
                u if u < 0.85 => Plan::TopColumn,
                _ => Plan::Direct,
            },
        };
        self.memory = Memory {
            plan,
            side,
            sweep_dir: side,
            hand: if rng.random::<f64>() < 0.5 { -1.0 } else { 1.0 },
            ..Memory::default()
        };
    }

    /// Runs one search with this teacher through the episode loop of the policies
    /// ([`run_search`]), starting a new search first ([`SocketTeacher::begin`]).
    pub fn demonstrate(
        &mut self,
        task: &SocketTask,
        start: &SocketStart,
        config: &SocketConfig,
        rng: &mut dyn Rng,
    ) -> Result<SocketEpisode> {
        self.begin(task, rng);
        run_search(
            task,
            start,
            &mut |b, t, d, r| self.act(b, t, d, r),
            config,
            rng,
        )
    }

    /// The teacher's next displacement (metres) from what it has: the belief features (socket
    /// frame), the felt reading, the current direction of motion (checked, not otherwise used)
    /// and its memory of the search. It never sees the true position. Errors: `InvalidData`
    /// on non-finite inputs, or before [`SocketTeacher::begin`].
    pub fn act(
        &mut self,
        belief: &BeliefFeatures<3>,
        touch: &Touch,
        direction: &Vector3,
        rng: &mut dyn Rng,
    ) -> Result<Vector3> {
        let finite = belief.map.iter().all(|v| v.is_finite())
            && belief.entropy.is_finite()
            && direction.iter().all(|v| v.is_finite());
        if !finite {
            return Err(Error::InvalidData {
                what: "a socket teacher's inputs",
                reason: format!(
                    "belief and direction must be finite, got {belief:?} and {direction:?}"
                ),
            });
        }
        let Some(layout) = self.layout else {
            return Err(Error::InvalidData {
                what: "a socket teacher's inputs",
                reason: "no task yet: call begin (or demonstrate) first".into(),
            });
        };
        let m = &mut self.memory;
        m.u0.get_or_insert(belief.entropy);
        m.steps += 1;
        m.total += 1;
        m.careful = m.careful.saturating_sub(1);
        if touch.contact {
            m.touched = true;
            m.top_known |= touch.up;
            m.side_known |= touch.left || touch.right;
        }
        self.notice(&layout, belief, touch, rng);
        // A phase may hand over to another within the step; a few hand-overs at most.
        let mut chosen = None;
        for _ in 0..6 {
            chosen = self.heading(&layout, belief, touch, rng);
            if chosen.is_some() {
                break;
            }
        }
        let chosen = chosen.unwrap_or(Move::Wall(Vector2::new(0.0, 1.0), 1.0));
        let v = self.command(chosen, rng);
        let m = &mut self.memory;
        match chosen {
            Move::Wall(..) => m.odo += v.yz().norm(),
            Move::Air(..) => m.reach += v.x.max(0.0),
        }
        m.last = v;
        Ok(v)
    }

    /// What interrupts the current phase: losing the wall (back off and come again, onto
    /// the wall away from the edges last felt) and, for a poor teacher, a detour off the
    /// wall or wandering on it.
    fn notice(
        &mut self,
        lay: &Layout,
        belief: &BeliefFeatures<3>,
        touch: &Touch,
        rng: &mut dyn Rng,
    ) {
        let h = self.today;
        let m = &mut self.memory;
        if !m.phase.on_wall() {
            return;
        }
        if !touch.contact {
            // Slipped off the wall (over an edge, or pulled back): back off, then come
            // again, away from the edges felt last, or back the way it came.
            let f = m.felt;
            let away = Vector2::new(
                f64::from(u8::from(f.left)) - f64::from(u8::from(f.right)),
                f64::from(u8::from(f.down)) - f64::from(u8::from(f.up)),
            );
            let lateral = unit2(m.last.yz());
            let inward = if away != Vector2::zeros() {
                unit2(away)
            } else if lateral != Vector2::zeros() {
                -lateral
            } else {
                towards_middle(lay, belief)
            };
            m.inward = inward;
            m.slipped = true;
            m.heading = Vector3::new(-1.0, 0.5 * inward.x, 0.5 * inward.y);
            m.resume = Some(match m.phase {
                Phase::Wander => m.resume.unwrap_or(Progress::fresh(Phase::ToSocket)),
                _ => m.pause(),
            });
            m.enter(Phase::Recover);
            return;
        }
        m.felt = *touch;
        if m.phase == Phase::Wander || h.detour + h.wander <= 0.0 {
            return;
        }
        let u = rng.random::<f64>();
        if u < h.detour + h.wander {
            let a = uniform(rng, 0.0, std::f64::consts::TAU);
            m.resume = Some(m.pause());
            m.heading = Vector3::new(0.0, a.cos(), a.sin());
            if u < h.detour {
                // Out and back again: a bounded detour.
                m.length = 3 + (rng.random::<f64>() * 6.0) as usize;
                m.enter(Phase::Detour);
            } else {
                m.length = 3 + (rng.random::<f64>() * 8.0) as usize;
                m.enter(Phase::Wander);
            }
        }
    }

    /// The displacement of a move: noisy heading, the teacher's speed.
    fn command(&self, chosen: Move, rng: &mut dyn Rng) -> Vector3 {
        let h = &self.today;
        let slow = if self.memory.careful > 0 { 0.6 } else { 1.0 };
        match chosen {
            Move::Air(d) => {
                let d = unit3(d);
                let noisy = unit3(d + gaussian3(rng, Vector3::repeat(h.noise)));
                let u = if noisy == Vector3::zeros() { d } else { noisy };
                let u = if u == Vector3::zeros() {
                    Vector3::x()
                } else {
                    u
                };
                u * h.air_speed * slow
            }
            Move::Wall(d, scale) => {
                let d = unit2(d);
                let (a, b) = normal_pair(rng);
                let (c, _) = normal_pair(rng);
                let noisy = unit2(d + Vector2::new(a, b) * h.noise);
                let u = if noisy == Vector2::zeros() { d } else { noisy };
                let u = if u == Vector2::zeros() {
                    Vector2::new(0.0, 1.0)
                } else {
                    u
                };
                // No part along `y` or `z` longer than the cap: a careful teacher cannot step
                // over an edge's band without feeling it.
                let speed = h.wall_speed * scale * slow;
                let speed = speed.min(self.wall_cap / u.x.abs().max(u.y.abs()));
                // Pressing on, less noisy than the sideways heading.
                let x = h.press + 0.6 * h.noise * c;
                Vector3::new(x * speed, u.x * speed, u.y * speed)
            }
        }
    }

    /// Whether the belief is certain enough: its entropy has dropped by the teacher's amount.
    fn certain(&self, entropy: f64) -> bool {
        self.memory.u0.unwrap_or(entropy) - entropy >= self.today.drop
    }

    /// The first phase on the wall of this search's route.
    fn on_contact(&self) -> Phase {
        match self.memory.plan {
            Plan::TopCorner | Plan::TopColumn => Phase::Climb,
            Plan::Corner => Phase::ToCorner,
            Plan::Direct => Phase::ToSocket,
        }
    }

    /// The socket was not found where it was searched for: localise again at a top corner
    /// (the other one if a corner has been felt), or, after several misses, search again.
    fn relocalise(&mut self) {
        let m = &mut self.memory;
        m.misses += 1;
        if m.misses > 3 {
            m.enter(Phase::Spiral);
            return;
        }
        if m.corners > 0 {
            m.side = -m.side;
        }
        m.enter(Phase::ToCorner);
    }

    /// The move of the current phase, or `None` after a hand-over to another phase.
    fn heading(
        &mut self,
        lay: &Layout,
        belief: &BeliefFeatures<3>,
        touch: &Touch,
        rng: &mut dyn Rng,
    ) -> Option<Move> {
        match self.memory.phase {
            Phase::Approach => self.approach(lay, belief, touch, rng),
            Phase::Climb => self.climb(touch),
            Phase::Column => self.column(belief, touch),
            Phase::ToCorner => self.towards_corner(touch),
            Phase::FeelCorner => self.feel_corner(belief, touch, rng),
            Phase::ToSocket => self.towards_socket(belief),
            Phase::Sweep => self.sweep(belief, touch),
            Phase::Spiral => self.spiral(touch),
            Phase::Recover => self.recover(),
            Phase::Detour => self.detour(),
            Phase::Wander => self.wander(touch),
        }
    }

    /// The side edge of this search's corner, and the other one: whether each is felt.
    fn near_far(&self, touch: &Touch) -> (bool, bool) {
        if self.memory.side > 0.0 {
            (touch.right, touch.left)
        } else {
            (touch.left, touch.right)
        }
    }

    /// Approach: through the air to the wall, in front of it; on contact, the route's first
    /// phase on the wall.
    fn approach(
        &mut self,
        lay: &Layout,
        belief: &BeliefFeatures<3>,
        touch: &Touch,
        rng: &mut dyn Rng,
    ) -> Option<Move> {
        let map = belief.map;
        let h = self.today;
        if touch.contact {
            let first = Progress::fresh(self.on_contact());
            let m = &mut self.memory;
            let mut next = m.resume.take().unwrap_or(first);
            m.inward = Vector2::zeros();
            let slipped = std::mem::take(&mut m.slipped);
            if slipped && m.corners > 0 && !m.distrusted && rng.random::<f64>() < h.distrust {
                // Back on the wall after slipping off it: not trusting the belief any more,
                // localise again at a top corner (once a search).
                m.distrusted = true;
                m.corners = 0;
                next = Progress::fresh(Phase::ToCorner);
            }
            if next.phase == Phase::ToCorner && m.corners == 0 && map.y.abs() > 0.05 {
                // The nearer top corner by the belief, when it tells.
                m.side = map.y.signum();
            }
            m.take_up(next);
            return None;
        }
        let mem = &mut self.memory;
        let x0 = *mem.x0.get_or_insert(map.x);
        // Before the wall has been touched the belief's `x` spans the start region's depth.
        let slack = if mem.touched { STALL } else { STALL + 0.1 };
        if mem.reach - (map.x - x0) > slack {
            // Pushing forward without moving and without feeling the wall: past one of its
            // edges, against the frame behind it. Back off and come again, further in.
            let inward = towards_middle(lay, belief);
            mem.inward = inward;
            mem.heading = Vector3::new(-1.0, 0.4 * inward.x, 0.4 * inward.y);
            mem.enter(Phase::Recover);
            return None;
        }
        let drift = 0.4 * mem.inward;
        // Where the belief is beside or above the wall, first get in front of it.
        let m = 0.03;
        let target = Vector2::new(
            map.y.clamp(lay.y.0 + m, lay.y.1 - m),
            map.z.clamp(lay.z.0 + m, lay.z.1 - m),
        );
        let aside = target - map.coords.yz();
        if aside.norm() > 0.005 {
            let back = if map.x > lay.face - 0.012 { -1.0 } else { 0.0 };
            let a = unit2(aside);
            return Some(Move::Air(Vector3::new(back, a.x, a.y)));
        }
        Some(Move::Air(Vector3::new(1.0, drift.x, drift.y)))
    }

    /// Climb: up the wall until the top edge (or a side edge) is felt.
    fn climb(&mut self, touch: &Touch) -> Option<Move> {
        let m = &mut self.memory;
        if touch.up {
            let next = match m.plan {
                Plan::TopColumn => Phase::Column,
                _ => Phase::ToCorner,
            };
            m.enter(next);
            return None;
        }
        if touch.left || touch.right {
            // At a side edge: its top corner is the nearer one.
            m.side = if touch.right { 1.0 } else { -1.0 };
            m.enter(Phase::ToCorner);
            return None;
        }
        if m.steps > 80 {
            m.enter(Phase::ToSocket);
            return None;
        }
        Some(Move::Wall(Vector2::new(0.0, 1.0), 1.0))
    }

    /// Column: along the top edge to the believed socket's column.
    fn column(&mut self, belief: &BeliefFeatures<3>, touch: &Touch) -> Option<Move> {
        let map = belief.map;
        let m = &mut self.memory;
        if map.y.abs() <= 0.03 || m.steps > 40 {
            m.enter(Phase::ToSocket);
            return None;
        }
        Some(along_top(touch, -map.y.signum()))
    }

    /// To corner: to this search's top corner, along the top or the side edge once felt.
    fn towards_corner(&mut self, touch: &Touch) -> Option<Move> {
        let h = self.today;
        let s = self.memory.side;
        let (near, far) = self.near_far(touch);
        let m = &mut self.memory;
        if far && !near {
            // The other side's edge: its corner is nearer.
            m.side = -s;
            return None;
        }
        if touch.up && near {
            m.corners += 1;
            m.enter(Phase::FeelCorner);
            return None;
        }
        if m.steps > 150 {
            // Lost along the edges: turn round.
            m.side = -s;
            m.steps = 0;
        }
        let s = m.side;
        Some(if touch.up {
            along_top(touch, s)
        } else if near {
            Move::Wall(Vector2::new(-0.15 * s, 1.0), 1.0)
        } else {
            Move::Wall(Vector2::new(h.lean * s, 1.0), 1.0)
        })
    }

    /// Feel corner: small moves into the corner until certain (or out of patience); then to
    /// the socket, or (poor teachers, sometimes) to the other top corner first.
    fn feel_corner(
        &mut self,
        belief: &BeliefFeatures<3>,
        touch: &Touch,
        rng: &mut dyn Rng,
    ) -> Option<Move> {
        let h = self.today;
        let s = self.memory.side;
        let (near, _) = self.near_far(touch);
        if self.certain(belief.entropy) || self.memory.steps > h.patience {
            let m = &mut self.memory;
            if m.corners == 1 && !m.checked && rng.random::<f64>() < h.second_corner {
                // Not yet trusting it: the other top corner too.
                m.checked = true;
                m.side = -s;
                m.enter(Phase::ToCorner);
            } else {
                m.enter(Phase::ToSocket);
            }
            return None;
        }
        let dy = if near { -s } else { s };
        let dz = if touch.up { -1.0 } else { 1.0 };
        Some(Move::Wall(Vector2::new(dy, dz), 0.4))
    }

    /// To socket: along the wall to the believed socket, trusting only what has been felt;
    /// on arrival without finding it (or after moving well past it), a sweep or a spiral.
    fn towards_socket(&mut self, belief: &BeliefFeatures<3>) -> Option<Move> {
        let map = belief.map.coords.yz();
        let certain = self.certain(belief.entropy);
        let m = &mut self.memory;
        // Where it takes itself to be: the belief's most likely position, unless that jumps
        // away from where its own moves have taken it (an uncertain belief's most likely
        // cell flits between places); a belief that insists is believed.
        let here = match m.track {
            Some(t) if !certain && m.doubt < INSIST => {
                let moved = t + m.last.yz();
                if (map - moved).norm() > JUMP {
                    m.doubt += 1;
                    moved
                } else {
                    m.doubt = 0;
                    map
                }
            }
            _ => {
                m.doubt = 0;
                map
            }
        };
        m.track = Some(here);
        // Knowing the height from the top edge but not the side, only the height is
        // trusted.
        let known_y = m.side_known || m.corners > 0;
        let known_z = m.top_known || m.corners > 0;
        let dy = if known_y || !known_z { -here.x } else { 0.0 };
        let d = Vector2::new(dy, -here.y);
        let budget = *m.budget.get_or_insert(OVERSHOOT * d.norm() + ARRIVE);
        // Nearly there when the belief loses its place: search here.
        let lost_near = m.doubt == 1 && d.norm() < NEAR;
        if d.norm() < ARRIVE || lost_near || m.odo > budget {
            let next = if m.top_known && !known_y {
                Phase::Sweep
            } else {
                Phase::Spiral
            };
            m.enter(next);
            return None;
        }
        Some(Move::Wall(d, 1.0))
    }

    /// Sweep: to and fro along the socket's height; after two legs, localise again or spiral.
    fn sweep(&mut self, belief: &BeliefFeatures<3>, touch: &Touch) -> Option<Move> {
        let map = belief.map;
        let h = self.today;
        let m = &mut self.memory;
        let len = if m.leg == 0 { h.sweep } else { 2.0 * h.sweep };
        let edge = if m.sweep_dir > 0.0 {
            touch.right
        } else {
            touch.left
        };
        if m.odo >= len || edge {
            m.leg += 1;
            m.odo = 0.0;
            m.sweep_dir = -m.sweep_dir;
            if m.leg >= 2 {
                if m.corners == 0 {
                    self.relocalise();
                } else {
                    m.enter(Phase::Spiral);
                }
                return None;
            }
        }
        let dz = (-map.z / 0.04).clamp(-1.0, 1.0) * 0.5;
        Some(Move::Wall(Vector2::new(m.sweep_dir, dz), 1.0))
    }

    /// Spiral: a square spiral on the wall, turning early at an edge (the socket is not
    /// past it); once wider than its reach, localise again.
    fn spiral(&mut self, touch: &Touch) -> Option<Move> {
        let h = self.today;
        let m = &mut self.memory;
        let reach = h.spiral_reach * (1.0 + m.misses.saturating_sub(3) as f64);
        let dir = |leg: usize| match leg % 4 {
            0 => Vector2::new(1.0, 0.0),
            1 => Vector2::new(0.0, m.hand),
            2 => Vector2::new(-1.0, 0.0),
            _ => Vector2::new(0.0, -m.hand),
        };
        let mut turns = 0;
        while turns < 4
            && (m.odo >= h.spiral_step * (m.leg / 2 + 1) as f64 || edge_ahead(touch, dir(m.leg)))
        {
            m.leg += 1;
            m.odo = 0.0;
            turns += 1;
        }
        if h.spiral_step * (m.leg / 2 + 1) as f64 > 2.0 * reach {
            self.relocalise();
            return None;
        }
        Some(Move::Wall(dir(m.leg), 1.0))
    }

    /// Recover: back off the wall for a few steps, then approach it again, carefully.
    fn recover(&mut self) -> Option<Move> {
        let m = &mut self.memory;
        if m.steps <= BACK_STEPS {
            return Some(Move::Air(m.heading));
        }
        m.careful = CAREFUL_STEPS;
        m.enter(Phase::Approach);
        None
    }

    /// Detour: off the wall, out along the committed heading and back about as far, then
    /// approach again.
    fn detour(&mut self) -> Option<Move> {
        let m = &mut self.memory;
        let out = m.heading.yz();
        if m.steps <= 2 {
            return Some(Move::Air(-Vector3::x()));
        }
        if m.steps <= 2 + m.length {
            return Some(Move::Air(Vector3::new(-0.1, out.x, out.y)));
        }
        if m.steps <= 2 + 2 * m.length {
            return Some(Move::Air(Vector3::new(0.1, -out.x, -out.y)));
        }
        m.inward = -out;
        m.enter(Phase::Approach);
        None
    }

    /// Wander: on the wall along the committed heading, until an edge is felt ahead or for
    /// its length, then back to the phase it left.
    fn wander(&mut self, touch: &Touch) -> Option<Move> {
        let m = &mut self.memory;
        if m.steps > m.length || edge_ahead(touch, m.heading.yz()) {
            let next = m.resume.take().unwrap_or(Progress::fresh(Phase::ToSocket));
            m.take_up(next);
            return None;
        }
        Some(Move::Wall(m.heading.yz(), 1.0))
    }
}

/// The unit direction in the wall's plane from the belief's most likely position towards
/// the middle of the wall (down when the belief is there).
fn towards_middle(lay: &Layout, belief: &BeliefFeatures<3>) -> Vector2 {
    let middle = Vector2::new(0.5 * (lay.y.0 + lay.y.1), 0.5 * (lay.z.0 + lay.z.1));
    let d = unit2(middle - belief.map.coords.yz());
    if d == Vector2::zeros() {
        Vector2::new(0.0, -1.0)
    } else {
        d
    }
}

/// Whether an edge is felt in the main direction of `d` (in the wall's plane).
fn edge_ahead(touch: &Touch, d: Vector2) -> bool {
    if d.x.abs() >= d.y.abs() {
        (d.x > 0.0 && touch.right) || (d.x < 0.0 && touch.left)
    } else {
        (d.y > 0.0 && touch.up) || (d.y < 0.0 && touch.down)
    }
}

/// Along the top edge in `y` direction `t`, keeping the edge felt.
fn along_top(touch: &Touch, t: f64) -> Move {
    let dz = if touch.up { -0.15 } else { 0.6 };
    Move::Wall(Vector2::new(t, dz), 1.0)
}

#[cfg(test)]
mod tests;
