//! The socket-search study (thesis, sections 4.5-4.7), callable in phases: reinforcement
//! learning in belief space compared with the plain GMM policy and Greedy.
//!
//! ```
//! use haptic_sim::socket::study::{SocketStudy, SocketStudyConfig};
//!
//! let config = SocketStudyConfig {
//!     runs: 2,
//!     demos: 2,
//!     explore: 2,
//!     max_steps: 20,
//!     grid: [1, 2, 1],
//!     ..Default::default()
//! };
//! let study = SocketStudy::new(config)?;
//! // 10 teachers x 2 demonstrations, then 2 searches of the noisy greedy explorer.
//! assert_eq!(study.demonstration_count(), 22);
//! let demonstrations = study.demonstrate(0..2, &|| {})?;
//! assert_eq!((demonstrations[1].index, demonstrations[1].teacher), (1, Some(0)));
//! assert_eq!(demonstrations[1].episode.path.len(), demonstrations[1].episode.steps + 1);
//! // Ranges outside the study are errors, never panics.
//! assert!(study.demonstrate(21..23, &|| {}).is_err());
//! # Ok::<(), haptic_sim::Error>(())
//! ```
//!
//! ## The study
//! Ten synthetic teachers ([`SocketTeacher::panel`]) give [`SocketStudyConfig::demos`]
//! searches each from a grid of starts, and a noisy greedy explorer
//! ([`Noisy`] around [`Greedy`]) [`SocketStudyConfig::explore`] searches from uniform starts.
//! A GMM policy is fitted to the teachers' searches by EM with BIC, a value function of the
//! compressed belief is learned from them by fitted policy evaluation with locally weighted
//! regression, and the GMM's EM is re-weighted by the critic's temporal-difference errors
//! (Q-EM); the same is done for each of the two worst teachers alone, and for the explorer's
//! searches (Q-Greedy). The comparison runs the policies from the starts of experiments 1 and
//! 2, the start grid of experiment 3, and on a socket moved to the upper right of the wall
//! (the generalisation test); the [`SocketReport`] holds its tables, Welch's t-tests and
//! ANOVA.
//!
//! ## Phases
//! A study is run in four phases, each a pure function of the study and of what the earlier
//! phases gave, so that the phases can run in different processes (the records carry serde
//! derives under the `serde` feature):
//!
//! 1. [`SocketStudy::demonstrate`]: any range of the [`SocketStudy::demonstration_count`]
//!    searches learned from, in parallel;
//! 2. [`SocketStudy::learn`]: from all demonstrations, the mixtures ([`SocketLearned`]);
//! 3. [`SocketStudy::search`]: any range of the [`SocketStudy::search_count`] searches of the
//!    comparison, in parallel;
//! 4. [`SocketStudy::report`]: the tables from all demonstrations and searches.
//!
//! [`SocketStudy::run`] runs them all in turn. Every search has its own seed, drawn from the
//! study's seed and its place in the study ([`seed_of`]), so that the results do not depend
//! on how the work is split or on the order in which it runs.

use std::fmt;
use std::ops::Range;

use haptic_core::Point3;
use haptic_policy::control::{ControlConfig, GmmPolicy};
use haptic_policy::critic::{ActorCritic, FittedPolicyEvaluation, Lwr, Round};
use haptic_policy::gmm::{BicReport, CandidateEdge, EmConfig, Gmm, free_parameters};
use haptic_policy::{Greedy, Noisy, Policy, SpeedLaw};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::teacher::SocketTeacher;
use super::{Experience, SocketConfig, SocketEpisode, SocketStart, SocketTask, run_socket_episode};
use crate::Result;
use crate::study::{Summary, check_range, invalid, one_way_anova, seed_of, welch_t_test};

/// Largest control step (metres).
const MAX_STEP: f64 = 0.02;
/// Smallest control step (metres).
const MIN_STEP: f64 = 0.005;
/// Proportional gain of the speed law (eq. 4.13), per step.
const GAIN: f64 = 0.1;
/// The seedings of each mixture size BIC compares (the fit of the best likelihood is kept).
const BIC_RESTARTS: usize = 3;
/// Mixture sizes BIC starts from (widened until its choice is interior).
const CANDIDATE_K: [usize; 5] = [8, 16, 24, 32, 48];
/// The critic's discount.
const GAMMA: f64 = 0.99;
/// The critic's bandwidths: 3 cm on the believed position, 0.3 nats on the entropy.
const BANDWIDTHS: [f64; 4] = [0.03, 0.03, 0.03, 0.3];
/// The critic's neighbours (p of eq. 4.4).
const NEIGHBOURS: usize = 16;
/// The clip of the actor-critic's importance ratios.
const MAX_RATIO: f64 = 5.0;
/// The explorer's noise: the greedy direction turned by about this many radians.
const EXPLORE_SD: f64 = 0.6;

/// Where the generalisation test moves the socket: its centre's `(y, z)` on the wall (metres),
/// the upper right.
pub const MOVED_SOCKET: (f64, f64) = (0.35, 0.15);

/// The names of the policies a [`SocketRun`] can run, by [`SocketRun::policy`]: Greedy, the
/// GMM and Q-EM policies learned from all demonstrations, those learned from each of the two
/// worst teachers alone ([`SocketLearned::worst`]), and Q-Greedy (Q-EM on the explorer's
/// searches).
pub const POLICY_NAMES: [&str; 8] = [
    "greedy",
    "gmm",
    "qem",
    "gmm_worst_1",
    "qem_worst_1",
    "gmm_worst_2",
    "qem_worst_2",
    "q_greedy",
];

/// The index of Q-Greedy in [`POLICY_NAMES`].
const Q_GREEDY: usize = 7;
/// The GMM and Q-EM policies of each worst teacher, in [`POLICY_NAMES`].
const WORST_IDS: [(usize, usize); 2] = [(3, 4), (5, 6)];
/// The starts of experiment 1.
const EXPERIMENT_1: [SocketGroup; 3] = [SocketGroup::Center, SocketGroup::Left, SocketGroup::Right];
/// The starts of the generalisation test, in the order of the tables.
const GENERALISATION: [SocketGroup; 4] = [
    SocketGroup::Fixed,
    SocketGroup::Center,
    SocketGroup::Left,
    SocketGroup::Right,
];

/// The settings of a socket study. [`SocketStudy::new`] validates them.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SocketStudyConfig {
    /// Seed of everything: teachers, starts, filters, policies.
    pub seed: u64,
    /// Runs per policy and start in experiments 1 and 2, the worst-teacher comparison and the
    /// generalisation test (at least 2).
    pub runs: usize,
    /// Demonstrations per teacher (the panel has 10 teachers; the thesis's 15 each; at least
    /// 2).
    pub demos: usize,
    /// Searches of the noisy greedy explorer that Q-Greedy learns from (at least 2).
    pub explore: usize,
    /// Evaluation-improvement rounds of the actor-critic (1: the thesis's single update; at
    /// least 1).
    pub rounds: usize,
    /// Largest number of control steps of a search (one that has not found the socket by then
    /// counts at the longest path it could have taken; at least 1).
    pub max_steps: usize,
    /// The start grid of experiment 3 and of the demonstrations, `[x, y, z]` (each at least 1;
    /// [`SocketStart::grid`]).
    pub grid: [usize; 3],
}

impl Default for SocketStudyConfig {
    /// The thesis's study: seed 7, 25 runs, 15 demonstrations per teacher, 150 explorer
    /// searches, one actor-critic round, 300 steps, the grid of 150 starts `[3, 10, 5]`.
    fn default() -> Self {
        SocketStudyConfig {
            seed: 7,
            runs: 25,
            demos: 15,
            explore: 150,
            rounds: 1,
            max_steps: 300,
            grid: [3, 10, 5],
        }
    }
}

impl SocketStudyConfig {
    /// A small version, for a quick look: at most 3 runs, 3 demonstrations per teacher, 12
    /// explorer searches and 200 steps, and the start grid `[1, 3, 2]`.
    pub fn quick(self) -> Self {
        SocketStudyConfig {
            runs: self.runs.min(3),
            demos: self.demos.min(3),
            explore: self.explore.min(12),
            max_steps: self.max_steps.min(200),
            grid: [1, 3, 2],
            ..self
        }
    }
}

/// The start groups of the comparison (the starts of section 4.7).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "lowercase")
)]
pub enum SocketGroup {
    /// Experiment 1: [`SocketStart::center`].
    Center,
    /// Experiment 1: [`SocketStart::left`].
    Left,
    /// Experiment 1: [`SocketStart::right`].
    Right,
    /// Experiment 2: [`SocketStart::case1`].
    Case1,
    /// Experiment 2: [`SocketStart::case2`].
    Case2,
    /// The generalisation test's [`SocketStart::fixed`].
    Fixed,
    /// Experiment 3: the start grid.
    Grid,
}

impl SocketGroup {
    /// Every group, in the order of their seeds.
    pub const ALL: [SocketGroup; 7] = [
        SocketGroup::Center,
        SocketGroup::Left,
        SocketGroup::Right,
        SocketGroup::Case1,
        SocketGroup::Case2,
        SocketGroup::Fixed,
        SocketGroup::Grid,
    ];

    /// The group's name in the tables and the JSON: `center`, `left`, `right`, `case1`,
    /// `case2`, `fixed` or `grid`.
    pub fn name(self) -> &'static str {
        match self {
            SocketGroup::Center => "center",
            SocketGroup::Left => "left",
            SocketGroup::Right => "right",
            SocketGroup::Case1 => "case1",
            SocketGroup::Case2 => "case2",
            SocketGroup::Fixed => "fixed",
            SocketGroup::Grid => "grid",
        }
    }

    /// The group's part of a run's seed: its place in [`SocketGroup::ALL`].
    fn id(self) -> u64 {
        self as u64
    }
}

impl fmt::Display for SocketGroup {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// One search learned from: a teacher's demonstration or a search of the noisy greedy
/// explorer.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SocketDemonstration {
    /// Its index among the study's demonstrations ([`SocketStudy::demonstration_count`]).
    pub index: usize,
    /// The teacher's index in [`SocketStudy::teachers`]; `None` for the explorer.
    pub teacher: Option<usize>,
    /// Where it started.
    pub start: SocketStart,
    /// The search.
    pub episode: SocketEpisode,
}

/// One search of the comparison.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SocketRun {
    /// Its index among the comparison's searches ([`SocketStudy::search_count`]).
    pub index: usize,
    /// The experiment's start group.
    pub group: SocketGroup,
    /// Whether it ran on the moved socket (the generalisation test).
    pub moved: bool,
    /// The policy, an index into [`POLICY_NAMES`].
    pub policy: usize,
    /// Where it started.
    pub start: SocketStart,
    /// The search.
    pub episode: SocketEpisode,
}

/// A GMM policy and its Q-EM improvement learned from one body of experience.
#[derive(Clone, Debug)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SocketFit {
    /// The GMM policy's mixture, fitted by EM with BIC (section 4.5.1).
    pub gmm: Gmm,
    /// BIC's report: the candidates fitted and the size chosen.
    pub bic: BicReport,
    /// The Q-EM policy's mixture: the GMM re-weighted by the actor-critic (sections
    /// 4.5.2-4.5.3).
    pub qem: Gmm,
    /// What every round of the actor-critic did.
    pub rounds: Vec<Round>,
    /// The steps learned from.
    pub steps: usize,
    /// The critic's value function (the last round's). It is not serialised: `Some` after
    /// [`SocketStudy::learn`], `None` after deserialisation. The searches do not use it.
    #[cfg_attr(feature = "serde", serde(skip))]
    pub value: Option<Lwr>,
}

/// What [`SocketStudy::learn`] learns: the mixtures every search of the comparison uses.
#[derive(Clone, Debug)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SocketLearned {
    /// The two worst teachers (by their mean censored distance, the worst first), indices
    /// into [`SocketStudy::teachers`].
    pub worst: [usize; 2],
    /// Learned from all the teachers' demonstrations.
    pub all: SocketFit,
    /// Learned from each of the two worst teachers' demonstrations alone, in the order of
    /// `worst`.
    pub worst_teachers: [SocketFit; 2],
    /// Learned from the noisy greedy explorer's searches (its Q-EM policy is Q-Greedy).
    pub q_greedy: SocketFit,
}

/// One row of a [`SocketTable`]: a policy's (or the teachers') searches.
#[derive(Clone, Debug, PartialEq)]
pub struct SocketRow {
    /// The row's name.
    pub name: String,
    /// The (censored) distances of the searches (metres).
    pub scores: Vec<f64>,
    /// Their mean and variance.
    pub summary: Summary,
    /// How many found the socket.
    pub reached: usize,
}

/// One table of a [`SocketReport`]: its title, a row per policy and the lines of its tests.
#[derive(Clone, Debug, PartialEq)]
pub struct SocketTable {
    /// The title.
    pub title: String,
    /// The rows.
    pub rows: Vec<SocketRow>,
    /// The lines under the table: the tests.
    pub notes: Vec<String>,
}

impl SocketTable {
    fn new(title: String, rows: Vec<(String, Vec<f64>, usize)>) -> Result<Self> {
        let rows = rows
            .into_iter()
            .map(|(name, scores, reached)| {
                Ok(SocketRow {
                    summary: Summary::of(&scores)?,
                    name,
                    scores,
                    reached,
                })
            })
            .collect::<Result<_>>()?;
        Ok(SocketTable {
            title,
            rows,
            notes: Vec::new(),
        })
    }

    /// Welch's t-tests of Q-EM against the others and the ANOVA over the three policies (the
    /// first three rows).
    fn with_tests(mut self) -> Self {
        let (greedy, gmm, qem) = (
            &self.rows[0].scores,
            &self.rows[1].scores,
            &self.rows[2].scores,
        );
        let anova = match one_way_anova(&[greedy, gmm, qem]) {
            Ok(a) => format!("p = {:.2e} (F = {:.1})", a.p, a.f),
            Err(_) => "n/a".into(),
        };
        let line = format!(
            "Welch, qem vs gmm: {}; qem vs greedy: {}; gmm vs greedy: {}; ANOVA: {anova}",
            welch(qem, gmm),
            welch(qem, greedy),
            welch(gmm, greedy)
        );
        self.notes.push(line);
        self
    }

    /// The rows' summaries as JSON: `{name: {mean_m, var, runs, reached}}`.
    fn to_json(&self) -> serde_json::Value {
        let mut json = serde_json::Map::new();
        for r in &self.rows {
            let s = &r.summary;
            json.insert(
                r.name.clone(),
                serde_json::json!({"mean_m": s.mean, "var": s.var, "runs": s.runs, "reached": r.reached}),
            );
        }
        json.into()
    }
}

impl fmt::Display for SocketTable {
    /// The title after a blank line, the header, the rows and the notes.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "\n{}", self.title)?;
        writeln!(
            f,
            "  {:<12} {:>9} {:>9} {:>9} {:>10}",
            "policy", "mean (m)", "sd (m)", "var", "found"
        )?;
        for r in &self.rows {
            let s = &r.summary;
            writeln!(
                f,
                "  {:<12} {:>9.2} {:>9.2} {:>9.3} {:>5}/{:<4}",
                r.name,
                s.mean,
                s.var.sqrt(),
                s.var,
                r.reached,
                s.runs
            )?;
        }
        for n in &self.notes {
            writeln!(f, "  {n}")?;
        }
        Ok(())
    }
}

/// Welch's t-test of two score sets as `p (t)`, or `n/a` where it is undefined.
fn welch(a: &[f64], b: &[f64]) -> String {
    match welch_t_test(a, b) {
        Ok(w) => format!("p = {:.2e} (t = {:.2})", w.p, w.t),
        Err(_) => "n/a".into(),
    }
}

/// The results of a study: its tables, printed by `Display`, and as JSON
/// ([`SocketReport::to_json`]).
#[derive(Clone, Debug, PartialEq)]
pub struct SocketReport {
    /// The lines before the tables: the demonstrations, each teacher's mean distance, and
    /// what was learned from each body of experience.
    pub preamble: Vec<String>,
    /// Experiments 1 to 3: a table per start group (`center`, `left`, `right`, `case1`,
    /// `case2`, `grid`; the grid's with the teachers' own searches).
    pub experiments: Vec<(SocketGroup, SocketTable)>,
    /// The policies learned from each of the two worst teachers alone, experiment 1's starts
    /// pooled.
    pub worst_teachers: SocketTable,
    /// Q-Greedy against Greedy on the start grid.
    pub q_greedy: SocketTable,
    /// The generalisation test, a table per start on the moved socket (`fixed`, `center`,
    /// `left`, `right`).
    pub generalisation_starts: Vec<(SocketGroup, SocketTable)>,
    /// The generalisation test, the four starts pooled.
    pub generalisation: SocketTable,
    /// The teachers' demonstrations that found the socket.
    pub teacher_found: usize,
    /// The teachers' demonstrations.
    pub teacher_searches: usize,
    /// The teachers' mean (censored) distance (metres).
    pub teacher_mean: f64,
}

impl SocketReport {
    /// The results as one JSON object: `experiments` (a table per start group of experiments
    /// 1 to 3), `worst_teachers`, `q_greedy`, `generalisation` (pooled) and `teachers`
    /// (`found`, `runs`, `mean_m`); each table maps a row's name to its `mean_m`, `var`,
    /// `runs` and `reached`.
    pub fn to_json(&self) -> serde_json::Value {
        let mut experiments = serde_json::Map::new();
        for (g, t) in &self.experiments {
            experiments.insert(g.name().into(), t.to_json());
        }
        serde_json::json!({
            "experiments": experiments,
            "worst_teachers": self.worst_teachers.to_json(),
            "q_greedy": self.q_greedy.to_json(),
            "generalisation": self.generalisation.to_json(),
            "teachers": {
                "found": self.teacher_found,
                "runs": self.teacher_searches,
                "mean_m": self.teacher_mean,
            },
        })
    }
}

impl fmt::Display for SocketReport {
    /// The preamble, then every table with its tests, each line ended by a newline.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for l in &self.preamble {
            writeln!(f, "{l}")?;
        }
        for (_, t) in &self.experiments {
            write!(f, "{t}")?;
        }
        write!(f, "{}", self.worst_teachers)?;
        write!(f, "{}", self.q_greedy)?;
        for (_, t) in &self.generalisation_starts {
            write!(f, "{t}")?;
        }
        write!(f, "{}", self.generalisation)
    }
}

/// Everything a study gives: the records of every phase and the report.
#[derive(Clone, Debug)]
pub struct SocketOutcome {
    /// The searches learned from, in index order.
    pub demonstrations: Vec<SocketDemonstration>,
    /// What was learned from them.
    pub learned: SocketLearned,
    /// The searches of the comparison, in index order.
    pub runs: Vec<SocketRun>,
    /// The tables.
    pub report: SocketReport,
}

/// One search of the comparison, before it runs.
#[derive(Clone, Copy, Debug)]
struct Job {
    group: SocketGroup,
    moved: bool,
    start: SocketStart,
    policy: usize,
    /// The run's index within its group and policy (the start's index on the grid).
    repeat: usize,
}

/// The socket study: its settings, the tasks, the teachers and the plan of its searches.
/// Build it with [`SocketStudy::new`], then run the phases (module docs).
#[derive(Clone, Debug)]
pub struct SocketStudy {
    config: SocketStudyConfig,
    task: SocketTask,
    /// The task with the socket moved (the generalisation test).
    moved: SocketTask,
    episode: SocketConfig,
    /// The censored distance of a search that did not find the socket.
    budget: f64,
    speed: SpeedLaw<3>,
    /// The start grid of experiment 3 and of the demonstrations.
    grid_starts: Vec<SocketStart>,
    teachers: Vec<SocketTeacher>,
    demonstration_count: usize,
    search_count: usize,
}

/// The distance a search is scored by: its path to the socket, or the longest path the step
/// budget allows if it did not find it (censored).
fn score(e: &SocketEpisode, budget: f64) -> f64 {
    if e.reached { e.distance } else { budget }
}

/// The experience of some searches.
fn experience_of<'a>(episodes: impl Iterator<Item = &'a SocketEpisode>) -> Experience {
    let mut x = Experience::new();
    episodes.for_each(|e| x.add(e));
    x
}

impl SocketStudy {
    /// A study of the settings: the standard task and the one with the socket moved to
    /// [`MOVED_SOCKET`], the start grid and the panel of teachers. Errors
    /// (`InvalidParameter`): fewer than 2 runs, demonstrations per teacher or explorer
    /// searches, no actor-critic round, no step, an empty grid, or a study too large to count.
    pub fn new(config: SocketStudyConfig) -> Result<Self> {
        Self::validate(&config)?;
        Self::with_task(config, SocketTask::standard()?)
    }

    /// Checks the settings (see [`SocketStudy::new`]) before anything is built.
    fn validate(config: &SocketStudyConfig) -> Result<()> {
        for (name, v) in [
            ("runs", config.runs),
            ("demos", config.demos),
            ("explore", config.explore),
        ] {
            if v < 2 {
                return Err(invalid(name, format!("must be at least 2, got {v}")));
            }
        }
        if config.rounds == 0 {
            return Err(invalid("rounds", "must be at least 1, got 0"));
        }
        SocketConfig {
            max_steps: config.max_steps,
            ..SocketConfig::default()
        }
        .validate()?;
        if config.grid.contains(&0) {
            return Err(invalid(
                "grid",
                format!(
                    "needs at least one start along each axis, got {:?}",
                    config.grid
                ),
            ));
        }
        Ok(())
    }

    /// The study of the settings on `task` (the standard one but in the tests) and the task
    /// with its socket moved to [`MOVED_SOCKET`].
    fn with_task(config: SocketStudyConfig, task: SocketTask) -> Result<Self> {
        Self::validate(&config)?;
        let moved = task.with_socket_at(MOVED_SOCKET.0, MOVED_SOCKET.1)?;
        let episode = SocketConfig {
            max_steps: config.max_steps,
            ..SocketConfig::default()
        };
        episode.validate()?;
        let budget = config.max_steps as f64 * MAX_STEP;
        // The goal is the origin of the socket's frame, in which the belief features are given.
        let speed = SpeedLaw::new(Point3::origin(), GAIN, MIN_STEP, MAX_STEP)?;
        let [nx, ny, nz] = config.grid;
        let cells = nx
            .checked_mul(ny)
            .and_then(|n| n.checked_mul(nz))
            .ok_or_else(|| invalid("grid", format!("{:?} has too many starts", config.grid)))?;
        let teachers =
            SocketTeacher::panel(&mut ChaCha8Rng::seed_from_u64(seed_of(config.seed, &[1])));
        let too_many = |name| move || invalid(name, "the study has too many searches to count");
        let demonstration_count = teachers
            .len()
            .checked_mul(config.demos)
            .and_then(|n| n.checked_add(config.explore))
            .ok_or_else(too_many("demos"))?;
        // Experiment 1: 3 starts x (3 policies + 4 worst-teacher policies + Q-Greedy);
        // experiment 2: 2 starts x 3 policies; the grid: 4 policies; generalisation: 4
        // starts x 3.
        let search_count = config
            .runs
            .checked_mul(3 * 8 + 2 * 3 + 4 * 3)
            .and_then(|n| n.checked_add(cells.checked_mul(4)?))
            .ok_or_else(too_many("runs"))?;
        let grid_starts = SocketStart::grid(&task, nx, ny, nz);
        Ok(SocketStudy {
            config,
            task,
            moved,
            episode,
            budget,
            speed,
            grid_starts,
            teachers,
            demonstration_count,
            search_count,
        })
    }

    /// The settings.
    pub fn config(&self) -> &SocketStudyConfig {
        &self.config
    }

    /// The task: the standard wall and socket ([`SocketTask::standard`]).
    pub fn task(&self) -> &SocketTask {
        &self.task
    }

    /// The task of the generalisation test: the socket moved to [`MOVED_SOCKET`].
    pub fn moved_task(&self) -> &SocketTask {
        &self.moved
    }

    /// The settings of every search (the study's `max_steps`, otherwise the defaults).
    pub fn episode_config(&self) -> &SocketConfig {
        &self.episode
    }

    /// The speed law of every policy: towards the socket's face, the origin of the socket's
    /// frame in which the belief features are given.
    pub fn speed(&self) -> SpeedLaw<3> {
        self.speed
    }

    /// The start grid of experiment 3, from which the teachers demonstrate too.
    pub fn grid_starts(&self) -> &[SocketStart] {
        &self.grid_starts
    }

    /// The panel of teachers ([`SocketTeacher::panel`]).
    pub fn teachers(&self) -> &[SocketTeacher] {
        &self.teachers
    }

    /// The censored distance of a search that did not find the socket: the longest path the
    /// step budget allows (metres).
    pub fn budget(&self) -> f64 {
        self.budget
    }

    /// The number of searches learned from: the teachers' demonstrations (index
    /// `i * demos + j`: teacher `i`'s `j`-th, from the grid's start `(i + 10 j) % starts`),
    /// then the noisy greedy explorer's searches (from uniform starts).
    pub fn demonstration_count(&self) -> usize {
        self.demonstration_count
    }

    /// The number of the teachers' demonstrations (the first of the demonstrations).
    fn teacher_count(&self) -> usize {
        self.teachers.len() * self.config.demos
    }

    /// The teacher of a demonstration (`None`: the explorer).
    fn teacher_of(&self, index: usize) -> Option<usize> {
        (index < self.teacher_count()).then(|| index / self.config.demos)
    }

    /// One demonstration.
    fn demonstration(&self, index: usize) -> Result<SocketDemonstration> {
        let (start, episode) = match self.teacher_of(index) {
            Some(i) => {
                let j = index % self.config.demos;
                let nt = self.teachers.len();
                let start = self.grid_starts[(i + nt * j) % self.grid_starts.len()];
                let mut rng =
                    ChaCha8Rng::seed_from_u64(seed_of(self.config.seed, &[2, i as u64, j as u64]));
                let episode = self.teachers[i].clone().demonstrate(
                    &self.task,
                    &start,
                    &self.episode,
                    &mut rng,
                )?;
                (start, episode)
            }
            None => {
                let j = index - self.teacher_count();
                let mut rng = ChaCha8Rng::seed_from_u64(seed_of(self.config.seed, &[3, j as u64]));
                let start = SocketStart::uniform(&self.task, &mut rng);
                let mut explorer = Noisy::new(Greedy::new(self.speed), EXPLORE_SD)?;
                let episode =
                    run_socket_episode(&self.task, &start, &mut explorer, &self.episode, &mut rng)?;
                (start, episode)
            }
        };
        Ok(SocketDemonstration {
            index,
            teacher: self.teacher_of(index),
            start,
            episode,
        })
    }

    /// The demonstrations of `range` (within `0..demonstration_count()`), in parallel, in
    /// index order; `progress` is called once per finished search (from the worker threads).
    /// Errors: `InvalidParameter` for a range outside the study; the searches' errors.
    pub fn demonstrate(
        &self,
        range: Range<usize>,
        progress: &(dyn Fn() + Sync),
    ) -> Result<Vec<SocketDemonstration>> {
        check_range(&range, self.demonstration_count, "demonstrations")?;
        range
            .into_par_iter()
            .map(|index| {
                let d = self.demonstration(index)?;
                progress();
                Ok(d)
            })
            .collect()
    }

    /// Checks that `demonstrations` are all of the study's, in index order.
    fn check_demonstrations(&self, demonstrations: &[SocketDemonstration]) -> Result<()> {
        if demonstrations.len() != self.demonstration_count {
            return Err(invalid(
                "demonstrations",
                format!(
                    "the study has {} demonstrations, got {}",
                    self.demonstration_count,
                    demonstrations.len()
                ),
            ));
        }
        for (k, d) in demonstrations.iter().enumerate() {
            if d.index != k || d.teacher != self.teacher_of(k) {
                return Err(invalid(
                    "demonstrations",
                    format!(
                        "demonstration {k} must have index {k} and teacher {:?}, got index {} and \
                         teacher {:?} (all of them are needed, in index order)",
                        self.teacher_of(k),
                        d.index,
                        d.teacher
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Each teacher's (censored) distances, and the two worst teachers by their mean.
    fn rank_teachers(&self, demonstrations: &[SocketDemonstration]) -> (Vec<Vec<f64>>, [usize; 2]) {
        let nt = self.teachers.len();
        let teacher_scores: Vec<Vec<f64>> = (0..nt)
            .map(|i| {
                demonstrations
                    .iter()
                    .filter(|d| d.teacher == Some(i))
                    .map(|d| score(&d.episode, self.budget))
                    .collect()
            })
            .collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let mut ranked: Vec<usize> = (0..nt).collect();
        ranked.sort_by(|&a, &b| mean(&teacher_scores[b]).total_cmp(&mean(&teacher_scores[a])));
        (teacher_scores, [ranked[0], ranked[1]])
    }

    /// Fits the GMM policy by EM with BIC (section 4.5.1) and improves it by the actor-critic
    /// (sections 4.5.2-4.5.3), on the same experience.
    fn fit(&self, experience: &Experience, seed: u64) -> Result<SocketFit> {
        let em = EmConfig {
            max_iterations: 200,
            tolerance: 1e-5,
            ..EmConfig::default()
        };
        let n = experience.len();
        let mut candidates: Vec<usize> = CANDIDATE_K
            .iter()
            .copied()
            .filter(|&k| free_parameters(k, 7) < n)
            .collect();
        if candidates.is_empty() {
            let most = (1..CANDIDATE_K[0])
                .rev()
                .find(|&k| free_parameters(k, 7) < n)
                .ok_or_else(|| {
                    invalid(
                        "demonstrations",
                        format!("too few demonstration steps ({n}) to fit a mixture"),
                    )
                })?;
            candidates = vec![most.div_ceil(2), most];
            candidates.dedup();
        }
        let (gmm, bic) = GmmPolicy::fit_bracketed(
            &experience.tuples(),
            None,
            &candidates,
            &em,
            BIC_RESTARTS,
            self.speed,
            &mut ChaCha8Rng::seed_from_u64(seed),
        )?;
        let evaluation = FittedPolicyEvaluation::new(GAMMA, 1e-3, 5000, &BANDWIDTHS, NEIGHBOURS)?;
        let critic = ActorCritic::new(
            evaluation,
            em,
            self.config.rounds,
            &[0, 1, 2],
            &[3, 4, 5, 6],
            MAX_RATIO,
        )?;
        let fit = critic.improve(&experience.transitions()?, experience.samples()?, gmm.gmm())?;
        // The Q-EM policy must be a policy (as the searches build it).
        GmmPolicy::new(fit.policy.clone(), self.speed, ControlConfig::default())?;
        Ok(SocketFit {
            gmm: gmm.gmm().clone(),
            bic,
            qem: fit.policy,
            rounds: fit.rounds,
            steps: n,
            value: Some(fit.value),
        })
    }

    /// Learns from all the study's demonstrations (in index order, as
    /// [`SocketStudy::demonstrate`] gives them): the GMM and Q-EM policies from all the
    /// teachers' demonstrations, from each of the two worst teachers' alone, and from the
    /// explorer's searches (Q-Greedy). The four fits run in parallel, each from its own seed.
    /// Errors: `InvalidParameter` for an incomplete or reordered set, or too few steps to fit
    /// a mixture; the fits' errors.
    pub fn learn(&self, demonstrations: &[SocketDemonstration]) -> Result<SocketLearned> {
        self.check_demonstrations(demonstrations)?;
        let (_, worst) = self.rank_teachers(demonstrations);
        let seed = self.config.seed;
        let taught = |w: Option<usize>| {
            experience_of(
                demonstrations
                    .iter()
                    .filter(move |d| d.teacher.is_some() && (w.is_none() || d.teacher == w))
                    .map(|d| &d.episode),
            )
        };
        let bodies = [
            (taught(None), seed_of(seed, &[4])),
            (taught(Some(worst[0])), seed_of(seed, &[5, 0])),
            (taught(Some(worst[1])), seed_of(seed, &[5, 1])),
            (
                experience_of(
                    demonstrations
                        .iter()
                        .filter(|d| d.teacher.is_none())
                        .map(|d| &d.episode),
                ),
                seed_of(seed, &[6]),
            ),
        ];
        let fit = |k: usize| self.fit(&bodies[k].0, bodies[k].1);
        let ((all, w1), (w2, q_greedy)) = rayon::join(
            || rayon::join(|| fit(0), || fit(1)),
            || rayon::join(|| fit(2), || fit(3)),
        );
        Ok(SocketLearned {
            worst,
            all: all?,
            worst_teachers: [w1?, w2?],
            q_greedy: q_greedy?,
        })
    }

    /// The number of searches of the comparison: experiment 1 (3 starts x `runs` x the 8
    /// policies of [`POLICY_NAMES`]), experiment 2 (2 starts x `runs` x Greedy, GMM and
    /// Q-EM), the start grid (each start x Greedy, GMM, Q-EM and Q-Greedy) and the
    /// generalisation test (4 starts x `runs` x Greedy, GMM and Q-EM), in that order (the
    /// policy fastest, then the run).
    pub fn search_count(&self) -> usize {
        self.search_count
    }

    /// The search of the comparison at `index` (below `search_count()`).
    fn job(&self, index: usize) -> Job {
        let runs = self.config.runs;
        let named = |group: SocketGroup, moved: bool, k: usize, policies: &[usize]| {
            let repeat = k / policies.len();
            Job {
                group,
                moved,
                start: self.start_of(group, moved, repeat),
                policy: policies[k % policies.len()],
                repeat,
            }
        };
        let all: Vec<usize> = (0..POLICY_NAMES.len()).collect();
        let three = [0, 1, 2];
        let mut k = index;
        // Experiment 1: every policy.
        if k < EXPERIMENT_1.len() * runs * all.len() {
            let per = runs * all.len();
            return named(EXPERIMENT_1[k / per], false, k % per, &all);
        }
        k -= EXPERIMENT_1.len() * runs * all.len();
        // Experiment 2.
        let per = runs * three.len();
        if k < 2 * per {
            let group = [SocketGroup::Case1, SocketGroup::Case2][k / per];
            return named(group, false, k % per, &three);
        }
        k -= 2 * per;
        // The start grid.
        let grid = [0, 1, 2, Q_GREEDY];
        if k < self.grid_starts.len() * grid.len() {
            let repeat = k / grid.len();
            return Job {
                group: SocketGroup::Grid,
                moved: false,
                start: self.start_of(SocketGroup::Grid, false, repeat),
                policy: grid[k % grid.len()],
                repeat,
            };
        }
        k -= self.grid_starts.len() * grid.len();
        // Generalisation, in the order of the named starts.
        let moved = [
            SocketGroup::Center,
            SocketGroup::Left,
            SocketGroup::Right,
            SocketGroup::Fixed,
        ];
        named(moved[k / per], true, k % per, &three)
    }

    /// The start of a search of the comparison: the group's named start on the standard or the
    /// moved task, or the `repeat`-th start of the grid.
    fn start_of(&self, group: SocketGroup, moved: bool, repeat: usize) -> SocketStart {
        let task = if moved { &self.moved } else { &self.task };
        match group {
            SocketGroup::Center => SocketStart::center(task),
            SocketGroup::Left => SocketStart::left(task),
            SocketGroup::Right => SocketStart::right(task),
            SocketGroup::Case1 => SocketStart::case1(task),
            SocketGroup::Case2 => SocketStart::case2(task),
            SocketGroup::Fixed => SocketStart::fixed(task),
            SocketGroup::Grid => self.grid_starts[repeat],
        }
    }

    /// The mixture policies of the comparison, rebuilt from what was learned: the policies
    /// `1..` of [`POLICY_NAMES`].
    fn mixtures(&self, learned: &SocketLearned) -> Result<Vec<GmmPolicy<3>>> {
        let [w1, w2] = &learned.worst_teachers;
        [
            &learned.all.gmm,
            &learned.all.qem,
            &w1.gmm,
            &w1.qem,
            &w2.gmm,
            &w2.qem,
            &learned.q_greedy.qem,
        ]
        .into_iter()
        .map(|g| GmmPolicy::new(g.clone(), self.speed, ControlConfig::default()))
        .collect()
    }

    /// The searches of the comparison in `range` (within `0..search_count()`), in parallel, in
    /// index order, with the policies of `learned` (only what it holds is used: a deserialised
    /// copy gives the same searches); `progress` is called once per finished search (from the
    /// worker threads). Errors: `InvalidParameter` for a range outside the study or mixtures
    /// that are not policies; the searches' errors.
    pub fn search(
        &self,
        learned: &SocketLearned,
        range: Range<usize>,
        progress: &(dyn Fn() + Sync),
    ) -> Result<Vec<SocketRun>> {
        check_range(&range, self.search_count, "searches")?;
        let mixtures = self.mixtures(learned)?;
        range
            .into_par_iter()
            .map(|index| {
                let job = self.job(index);
                let mut rng = ChaCha8Rng::seed_from_u64(seed_of(
                    self.config.seed,
                    &[
                        7,
                        u64::from(job.moved),
                        job.group.id(),
                        job.policy as u64,
                        job.repeat as u64,
                    ],
                ));
                let mut policy: Box<dyn Policy<3>> = if job.policy == 0 {
                    Box::new(Greedy::new(self.speed))
                } else {
                    Box::new(mixtures[job.policy - 1].clone())
                };
                let task = if job.moved { &self.moved } else { &self.task };
                let episode =
                    run_socket_episode(task, &job.start, &mut policy, &self.episode, &mut rng)?;
                progress();
                Ok(SocketRun {
                    index,
                    group: job.group,
                    moved: job.moved,
                    policy: job.policy,
                    start: job.start,
                    episode,
                })
            })
            .collect()
    }

    /// Checks that `runs` are all of the study's searches, in index order.
    fn check_runs(&self, runs: &[SocketRun]) -> Result<()> {
        if runs.len() != self.search_count {
            return Err(invalid(
                "runs",
                format!(
                    "the study has {} searches, got {}",
                    self.search_count,
                    runs.len()
                ),
            ));
        }
        for (k, r) in runs.iter().enumerate() {
            let job = self.job(k);
            if r.index != k
                || r.group != job.group
                || r.moved != job.moved
                || r.policy != job.policy
            {
                return Err(invalid(
                    "runs",
                    format!(
                        "search {k} must have index {k} and be {}{} with {}, got index {}, {}{} \
                         with policy {} (all of them are needed, in index order)",
                        job.group,
                        if job.moved { " (moved)" } else { "" },
                        POLICY_NAMES[job.policy],
                        r.index,
                        r.group,
                        if r.moved { " (moved)" } else { "" },
                        r.policy
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The report of the study from all its demonstrations, what was learned from them and
    /// all the searches of the comparison (each complete, in index order). Errors:
    /// `InvalidParameter` for incomplete or reordered records, or learned policies whose
    /// worst teachers are not those of the demonstrations; `InvalidData` from the statistics.
    pub fn report(
        &self,
        demonstrations: &[SocketDemonstration],
        learned: &SocketLearned,
        runs: &[SocketRun],
    ) -> Result<SocketReport> {
        self.check_demonstrations(demonstrations)?;
        self.check_runs(runs)?;
        let (teacher_scores, worst) = self.rank_teachers(demonstrations);
        if worst != learned.worst {
            return Err(invalid(
                "learned",
                format!(
                    "learned with the worst teachers {:?}, the demonstrations' are {worst:?}",
                    learned.worst
                ),
            ));
        }
        let taught: Vec<&SocketDemonstration> = demonstrations
            .iter()
            .filter(|d| d.teacher.is_some())
            .collect();
        let explored: Vec<&SocketEpisode> = demonstrations
            .iter()
            .filter(|d| d.teacher.is_none())
            .map(|d| &d.episode)
            .collect();
        let teachers_grid: Vec<f64> = taught
            .iter()
            .map(|d| score(&d.episode, self.budget))
            .collect();
        let found = taught.iter().filter(|d| d.episode.reached).count();
        let scores = Scores {
            runs,
            budget: self.budget,
        };

        let mut preamble = self.preamble(&taught, &teacher_scores, worst);
        preamble.extend(learned_lines(learned));

        // Experiments 1 to 3.
        let three = |g: SocketGroup, moved: bool| -> Vec<(String, Vec<f64>, usize)> {
            [0, 1, 2]
                .iter()
                .map(|&p| {
                    let (v, k) = scores.of(g, moved, p);
                    (POLICY_NAMES[p].to_string(), v, k)
                })
                .collect()
        };
        let mut experiments = Vec::new();
        for (g, title) in [
            (
                SocketGroup::Center,
                "experiment 1, center start: distance to the socket's edge",
            ),
            (SocketGroup::Left, "experiment 1, left start"),
            (SocketGroup::Right, "experiment 1, right start"),
            (
                SocketGroup::Case1,
                "experiment 2, case 1 (believed left, truly in front of the socket)",
            ),
            (
                SocketGroup::Case2,
                "experiment 2, case 2 (believed right, truly left)",
            ),
            (
                SocketGroup::Grid,
                "experiment 3, the start grid (the teachers' searches from the same grid)",
            ),
        ] {
            let mut rows = three(g, false);
            if g == SocketGroup::Grid {
                rows.push(("teachers".into(), teachers_grid.clone(), found));
            }
            experiments.push((g, SocketTable::new(title.into(), rows)?.with_tests()));
        }

        // The two worst teachers, pooled over both and the three starts of experiment 1.
        let (mut gw, mut qw) = ((Vec::new(), 0), (Vec::new(), 0));
        for &(g, q) in &WORST_IDS {
            let a = scores.pooled(&EXPERIMENT_1, false, g);
            gw.0.extend(a.0);
            gw.1 += a.1;
            let b = scores.pooled(&EXPERIMENT_1, false, q);
            qw.0.extend(b.0);
            qw.1 += b.1;
        }
        let mut worst_teachers = SocketTable::new(
            format!(
                "the two worst teachers (#{} and #{}), a policy from each alone, experiment 1's \
                 starts pooled",
                worst[0] + 1,
                worst[1] + 1
            ),
            vec![
                ("gmm_worst".to_string(), gw.0, gw.1),
                ("qem_worst".to_string(), qw.0, qw.1),
            ],
        )?;
        let line = format!(
            "Welch, qem_worst vs gmm_worst: {}",
            welch(
                &worst_teachers.rows[1].scores,
                &worst_teachers.rows[0].scores
            )
        );
        worst_teachers.notes.push(line);
        for (k, &(g, q)) in WORST_IDS.iter().enumerate() {
            let (a, ka) = scores.pooled(&EXPERIMENT_1, false, g);
            let (b, kb) = scores.pooled(&EXPERIMENT_1, false, q);
            worst_teachers.notes.push(format!(
                "teacher #{}: gmm {:.2} m ({ka} found), qem {:.2} m ({kb} found), Welch {}",
                worst[k] + 1,
                a.iter().sum::<f64>() / a.len() as f64,
                b.iter().sum::<f64>() / b.len() as f64,
                welch(&b, &a)
            ));
        }

        // Q-Greedy against Greedy, on the grid (and experiment 1).
        let (gv, gk) = scores.of(SocketGroup::Grid, false, 0);
        let (qv, qk) = scores.of(SocketGroup::Grid, false, Q_GREEDY);
        let explorer_found = explored.iter().filter(|e| e.reached).count();
        let mut q_greedy = SocketTable::new(
            format!(
                "Q-Greedy (learned from {} noisy greedy searches, {} found the socket) against \
                 Greedy, the start grid",
                explored.len(),
                explorer_found
            ),
            vec![
                ("greedy".to_string(), gv, gk),
                ("q_greedy".to_string(), qv, qk),
            ],
        )?;
        let line = format!(
            "Welch, q_greedy vs greedy: {}",
            welch(&q_greedy.rows[1].scores, &q_greedy.rows[0].scores)
        );
        q_greedy.notes.push(line);
        let (a, _) = scores.pooled(&EXPERIMENT_1, false, 0);
        let (b, _) = scores.pooled(&EXPERIMENT_1, false, Q_GREEDY);
        q_greedy.notes.push(format!(
            "experiment 1's starts pooled: greedy {:.2} m, q_greedy {:.2} m, Welch {}",
            a.iter().sum::<f64>() / a.len() as f64,
            b.iter().sum::<f64>() / b.len() as f64,
            welch(&b, &a)
        ));

        // Generalisation: a table per start on the moved socket, then pooled.
        let mut generalisation_starts = Vec::new();
        for g in GENERALISATION {
            let title = format!(
                "generalisation, socket moved to ({:.2}, {:.2}) m on the wall, {g} start",
                MOVED_SOCKET.0, MOVED_SOCKET.1
            );
            let table = SocketTable::new(title, three(g, true))?.with_tests();
            generalisation_starts.push((g, table));
        }
        let pooled: Vec<(String, Vec<f64>, usize)> = [0, 1, 2]
            .iter()
            .map(|&p| {
                let (v, k) = scores.pooled(&GENERALISATION, true, p);
                (POLICY_NAMES[p].to_string(), v, k)
            })
            .collect();
        let generalisation =
            SocketTable::new("generalisation, the four starts pooled".into(), pooled)?.with_tests();

        let teacher_searches = teachers_grid.len();
        let teacher_mean = teachers_grid.iter().sum::<f64>() / teacher_searches.max(1) as f64;
        Ok(SocketReport {
            preamble,
            experiments,
            worst_teachers,
            q_greedy,
            generalisation_starts,
            generalisation,
            teacher_found: found,
            teacher_searches,
            teacher_mean,
        })
    }

    /// The lines on the demonstrations and each teacher's mean distance.
    fn preamble(
        &self,
        taught: &[&SocketDemonstration],
        teacher_scores: &[Vec<f64>],
        worst: [usize; 2],
    ) -> Vec<String> {
        let found = taught.iter().filter(|d| d.episode.reached).count();
        let steps: usize = taught.iter().map(|d| d.episode.steps).sum();
        let mut lines = vec![
            format!(
                "demonstrations: {} searches by {} synthetic teachers from the start grid, {} \
                 found the socket; {} steps learned from (all searches); teacher styles: {}",
                taught.len(),
                self.teachers.len(),
                found,
                steps,
                self.teachers
                    .iter()
                    .map(|t| format!("{:?}", t.style()))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            String::new(),
            "teachers (mean censored distance over their searches, found):".into(),
        ];
        for (i, s) in teacher_scores.iter().enumerate() {
            let reached = taught
                .iter()
                .filter(|d| d.teacher == Some(i) && d.episode.reached)
                .count();
            lines.push(format!(
                "  #{:<2} {:<10} {:>6.2} m  {}/{}{}",
                i + 1,
                format!("{:?}", self.teachers[i].style()),
                s.iter().sum::<f64>() / s.len().max(1) as f64,
                reached,
                s.len(),
                if worst.contains(&i) {
                    "  (a worst teacher)"
                } else {
                    ""
                }
            ));
        }
        lines
    }

    /// Runs every phase in turn: all demonstrations, the learning, all searches of the
    /// comparison and the report; `progress` is called once per finished search.
    pub fn run(&self, progress: &(dyn Fn() + Sync)) -> Result<SocketOutcome> {
        let demonstrations = self.demonstrate(0..self.demonstration_count, progress)?;
        let learned = self.learn(&demonstrations)?;
        let runs = self.search(&learned, 0..self.search_count, progress)?;
        let report = self.report(&demonstrations, &learned, &runs)?;
        Ok(SocketOutcome {
            demonstrations,
            learned,
            runs,
            report,
        })
    }
}

/// A line per learned policy pair: its experience, its size and its critic's rounds.
fn learned_lines(learned: &SocketLearned) -> Vec<String> {
    let [w1, w2] = &learned.worst_teachers;
    [
        ("all demonstrations", &learned.all),
        ("worst teacher 1", w1),
        ("worst teacher 2", w2),
        ("greedy explorer", &learned.q_greedy),
    ]
    .into_iter()
    .map(|(name, l)| {
        let rounds: Vec<String> = l
            .rounds
            .iter()
            .map(|r| {
                format!(
                    "{} sweeps{}, TD [{:.2}, {:.2}], ESS {:.0}",
                    r.sweeps,
                    if r.converged { "" } else { " (not converged)" },
                    r.td_min,
                    r.td_max,
                    r.effective_sample_size
                )
            })
            .collect();
        let tried: Vec<usize> = l.bic.scores.iter().map(|s| s.0).collect();
        format!(
            "learned from {name}: {} steps, BIC over K = {tried:?} chose {}{} ({} components \
             left); critic rounds: {}",
            l.steps,
            l.bic.chosen,
            edge(l.bic.at_edge),
            l.gmm.len(),
            rounds.join("; ")
        )
    })
    .collect()
}

/// A note on a BIC choice at the edge of its candidates (empty when it is interior).
fn edge(at: Option<CandidateEdge>) -> &'static str {
    match at {
        None => "",
        Some(CandidateEdge::Largest) => ", the largest the data supports",
        Some(CandidateEdge::Smallest) => ", the smallest",
        Some(_) => ", the only candidate",
    }
}

/// The scores of the comparison's searches.
struct Scores<'a> {
    runs: &'a [SocketRun],
    budget: f64,
}

impl Scores<'_> {
    /// The scores of a policy's runs in a group (on the standard or the moved socket), and how
    /// many found the socket.
    fn of(&self, group: SocketGroup, moved: bool, policy: usize) -> (Vec<f64>, usize) {
        let mut reached = 0;
        let v = self
            .runs
            .iter()
            .filter(|r| r.group == group && r.moved == moved && r.policy == policy)
            .map(|r| {
                reached += usize::from(r.episode.reached);
                score(&r.episode, self.budget)
            })
            .collect();
        (v, reached)
    }

    /// Pools several groups' scores.
    fn pooled(&self, groups: &[SocketGroup], moved: bool, policy: usize) -> (Vec<f64>, usize) {
        let mut all = (Vec::new(), 0);
        for &g in groups {
            let (v, k) = self.of(g, moved, policy);
            all.0.extend(v);
            all.1 += k;
        }
        all
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Error;
    use crate::socket::SocketGeometry;
    use std::sync::OnceLock;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// A study small enough for unoptimised tests.
    fn tiny() -> SocketStudyConfig {
        SocketStudyConfig {
            runs: 2,
            demos: 2,
            explore: 2,
            max_steps: 20,
            grid: [1, 2, 1],
            ..SocketStudyConfig::default()
        }
    }

    /// The tiny study on the standard task with 4 cm cells (an eighth of the cells: the
    /// unoptimised filter is the cost of the searches), and its outcome, computed once.
    fn shared() -> &'static (SocketStudy, SocketOutcome) {
        static SHARED: OnceLock<(SocketStudy, SocketOutcome)> = OnceLock::new();
        SHARED.get_or_init(|| {
            let geometry = SocketGeometry {
                cell: 0.04,
                ..SocketGeometry::standard_with_socket_at(0.0, 0.0)
            };
            let task = SocketTask::new(geometry, 0.02).unwrap();
            let study = SocketStudy::with_task(tiny(), task).unwrap();
            let outcome = study.run(&|| {}).unwrap();
            (study, outcome)
        })
    }

    fn is_invalid<T: fmt::Debug>(r: Result<T>, parameter: &str) -> bool {
        matches!(r, Err(Error::InvalidParameter { name, .. }) if name == parameter)
    }

    fn assert_same_fit(a: &SocketFit, b: &SocketFit) {
        assert_eq!(a.gmm, b.gmm);
        assert_eq!(a.qem, b.qem);
        assert_eq!(a.bic, b.bic);
        assert_eq!(a.rounds, b.rounds);
        assert_eq!(a.steps, b.steps);
    }

    #[test]
    fn socket_study_config_validates_and_shrinks() {
        assert_eq!(
            SocketStudyConfig::default(),
            SocketStudyConfig {
                seed: 7,
                runs: 25,
                demos: 15,
                explore: 150,
                rounds: 1,
                max_steps: 300,
                grid: [3, 10, 5],
            }
        );
        let q = SocketStudyConfig::default().quick();
        assert_eq!(
            (q.runs, q.demos, q.explore, q.max_steps, q.grid, q.seed),
            (3, 3, 12, 200, [1, 3, 2], 7)
        );
        // The settings are checked before any task is built.
        for (config, name) in [
            (SocketStudyConfig { runs: 1, ..tiny() }, "runs"),
            (SocketStudyConfig { demos: 0, ..tiny() }, "demos"),
            (
                SocketStudyConfig {
                    explore: 1,
                    ..tiny()
                },
                "explore",
            ),
            (
                SocketStudyConfig {
                    rounds: 0,
                    ..tiny()
                },
                "rounds",
            ),
            (
                SocketStudyConfig {
                    max_steps: 0,
                    ..tiny()
                },
                "max_steps",
            ),
            (
                SocketStudyConfig {
                    grid: [1, 0, 1],
                    ..tiny()
                },
                "grid",
            ),
        ] {
            assert!(is_invalid(SocketStudy::new(config), name), "{name}");
        }
    }

    /// The searches of the comparison in the order of the study before it was split into
    /// phases (the seeds depend on it only through the group, policy and run, but the records
    /// must keep their indices).
    #[test]
    fn socket_study_searches_keep_the_order_of_the_comparison() {
        let (study, outcome) = shared();
        let runs = study.config.runs;
        let (ids, worst_ids, q_greedy_id) = ([0, 1, 2], [(3, 4), (5, 6)], 7);
        let mut jobs = Vec::new();
        let named = [
            SocketGroup::Center,
            SocketGroup::Left,
            SocketGroup::Right,
            SocketGroup::Case1,
            SocketGroup::Case2,
        ];
        for g in named {
            for r in 0..runs {
                for p in ids {
                    jobs.push((g, false, p, r));
                }
                if !matches!(g, SocketGroup::Case1 | SocketGroup::Case2) {
                    for (a, b) in worst_ids {
                        jobs.push((g, false, a, r));
                        jobs.push((g, false, b, r));
                    }
                    jobs.push((g, false, q_greedy_id, r));
                }
            }
        }
        for r in 0..study.grid_starts.len() {
            for p in [0, 1, 2, q_greedy_id] {
                jobs.push((SocketGroup::Grid, false, p, r));
            }
        }
        for g in [
            SocketGroup::Center,
            SocketGroup::Left,
            SocketGroup::Right,
            SocketGroup::Fixed,
        ] {
            for r in 0..runs {
                for p in ids {
                    jobs.push((g, true, p, r));
                }
            }
        }
        assert_eq!(jobs.len(), study.search_count());
        assert_eq!(outcome.runs.len(), study.search_count());
        for (k, &(group, moved, policy, repeat)) in jobs.iter().enumerate() {
            let job = study.job(k);
            assert_eq!(
                (job.group, job.moved, job.policy, job.repeat),
                (group, moved, policy, repeat),
                "search {k}"
            );
            let task = if moved {
                study.moved_task()
            } else {
                study.task()
            };
            let start = match group {
                SocketGroup::Center => SocketStart::center(task),
                SocketGroup::Left => SocketStart::left(task),
                SocketGroup::Right => SocketStart::right(task),
                SocketGroup::Case1 => SocketStart::case1(task),
                SocketGroup::Case2 => SocketStart::case2(task),
                SocketGroup::Fixed => SocketStart::fixed(task),
                SocketGroup::Grid => study.grid_starts[repeat],
            };
            let run = &outcome.runs[k];
            assert_eq!(
                (run.index, run.group, run.moved, run.policy, run.start),
                (k, group, moved, policy, start)
            );
        }
        // The demonstrations: teacher i's j-th from the grid's start (i + 10 j) % starts, then
        // the explorer's.
        let (nt, demos) = (study.teachers().len(), study.config.demos);
        assert_eq!(
            study.demonstration_count(),
            nt * demos + study.config.explore
        );
        for (k, d) in outcome.demonstrations.iter().enumerate() {
            assert_eq!(d.index, k);
            if k < nt * demos {
                let (i, j) = (k / demos, k % demos);
                assert_eq!(d.teacher, Some(i));
                assert_eq!(
                    d.start,
                    study.grid_starts[(i + nt * j) % study.grid_starts.len()]
                );
            } else {
                assert_eq!(d.teacher, None);
            }
            assert_eq!(d.episode.path.len(), d.episode.steps + 1);
        }
    }

    /// The phases run in shards give what `run` gives: the same demonstrations, mixtures,
    /// searches and report.
    #[test]
    fn socket_study_phases_in_shards_match_the_whole_run() {
        let (study, outcome) = shared();
        let calls = AtomicUsize::new(0);
        let tick = || {
            calls.fetch_add(1, Ordering::Relaxed);
        };
        let n = study.demonstration_count();
        let mut demonstrations = study.demonstrate(0..7, &tick).unwrap();
        demonstrations.extend(study.demonstrate(7..7, &tick).unwrap());
        demonstrations.extend(study.demonstrate(7..n, &tick).unwrap());
        assert_eq!(calls.load(Ordering::Relaxed), n);
        assert_eq!(demonstrations, outcome.demonstrations);

        let learned = study.learn(&demonstrations).unwrap();
        assert_eq!(learned.worst, outcome.learned.worst);
        assert_same_fit(&learned.all, &outcome.learned.all);
        for (a, b) in learned
            .worst_teachers
            .iter()
            .zip(&outcome.learned.worst_teachers)
        {
            assert_same_fit(a, b);
        }
        assert_same_fit(&learned.q_greedy, &outcome.learned.q_greedy);
        assert!(learned.all.value.is_some());

        let m = study.search_count();
        calls.store(0, Ordering::Relaxed);
        let mut runs = study.search(&learned, 0..m / 3, &tick).unwrap();
        runs.extend(study.search(&learned, m / 3..m, &tick).unwrap());
        assert_eq!(calls.load(Ordering::Relaxed), m);
        assert_eq!(runs, outcome.runs);

        let report = study.report(&demonstrations, &learned, &runs).unwrap();
        assert_eq!(report, outcome.report);
        assert_eq!(
            report.to_json().to_string(),
            outcome.report.to_json().to_string()
        );
        assert_eq!(report.to_string(), outcome.report.to_string());
        let json = report.to_json();
        assert_eq!(json["teachers"]["runs"], 20);
        assert_eq!(json["experiments"]["grid"]["teachers"]["runs"], 20);
        assert_eq!(json["generalisation"]["qem"]["runs"], 8);
        assert!(
            report
                .to_string()
                .starts_with("demonstrations: 20 searches by 10")
        );
    }

    #[test]
    fn socket_study_rejects_incomplete_or_reordered_records() {
        let (study, outcome) = shared();
        let (demos, learned, runs) = (&outcome.demonstrations, &outcome.learned, &outcome.runs);
        let (n, m) = (study.demonstration_count(), study.search_count());
        let none = || {};
        // Ranges outside the study.
        assert!(is_invalid(study.demonstrate(n - 1..n + 1, &none), "range"));
        let (a, b) = (3, 1);
        assert!(is_invalid(study.demonstrate(a..b, &none), "range"));
        assert!(is_invalid(study.search(learned, m..m + 1, &none), "range"));
        assert!(study.search(learned, m..m, &none).unwrap().is_empty());
        // Demonstrations missing, reordered or of the wrong searcher.
        assert!(is_invalid(study.learn(&demos[..n - 1]), "demonstrations"));
        let mut swapped = demos.clone();
        swapped.swap(2, 5);
        assert!(is_invalid(study.learn(&swapped), "demonstrations"));
        let mut relabelled = demos.clone();
        relabelled[n - 1].teacher = Some(0);
        assert!(is_invalid(study.learn(&relabelled), "demonstrations"));
        assert!(is_invalid(
            study.report(&demos[1..], learned, runs),
            "demonstrations"
        ));
        // Searches missing or reordered.
        assert!(is_invalid(
            study.report(demos, learned, &runs[..m - 1]),
            "runs"
        ));
        let mut swapped = runs.clone();
        swapped.swap(0, 1);
        assert!(is_invalid(study.report(demos, learned, &swapped), "runs"));
        let mut renumbered = runs.clone();
        renumbered[4].index = 5;
        assert!(is_invalid(
            study.report(demos, learned, &renumbered),
            "runs"
        ));
        // Learned from other demonstrations.
        let mut other = learned.clone();
        other.worst.swap(0, 1);
        assert!(is_invalid(study.report(demos, &other, runs), "learned"));
    }

    /// What the phases ship between processes survives a JSON round trip: the report from the
    /// deserialised records is the same to the byte, and so are the searches of deserialised
    /// mixtures.
    #[cfg(feature = "serde")]
    #[test]
    fn socket_study_records_survive_a_json_round_trip() {
        let (study, outcome) = shared();
        fn round_trip<T: serde::Serialize + serde::de::DeserializeOwned>(x: &T) -> T {
            serde_json::from_str(&serde_json::to_string(x).unwrap()).unwrap()
        }
        let config: SocketStudyConfig = round_trip(study.config());
        assert_eq!(&config, study.config());
        let demonstrations: Vec<SocketDemonstration> = round_trip(&outcome.demonstrations);
        assert_eq!(demonstrations, outcome.demonstrations);
        let learned: SocketLearned = round_trip(&outcome.learned);
        assert!(learned.all.value.is_none());
        assert_same_fit(&learned.all, &outcome.learned.all);
        for (a, b) in learned
            .worst_teachers
            .iter()
            .zip(&outcome.learned.worst_teachers)
        {
            assert_same_fit(a, b);
        }
        assert_same_fit(&learned.q_greedy, &outcome.learned.q_greedy);
        let runs: Vec<SocketRun> = round_trip(&outcome.runs);
        assert_eq!(runs, outcome.runs);
        let report = study.report(&demonstrations, &learned, &runs).unwrap();
        assert_eq!(
            report.to_json().to_string(),
            outcome.report.to_json().to_string()
        );
        assert_eq!(report.to_string(), outcome.report.to_string());
        // Every policy once (experiment 1's first run from the centre), then the last
        // searches (the generalisation test), with the deserialised mixtures.
        let m = study.search_count();
        let none = || {};
        assert_eq!(
            study.search(&learned, 0..8, &none).unwrap(),
            outcome.runs[..8]
        );
        assert_eq!(
            study.search(&learned, m - 3..m, &none).unwrap(),
            outcome.runs[m - 3..]
        );
        let group: SocketGroup = serde_json::from_str("\"case1\"").unwrap();
        assert_eq!(group, SocketGroup::Case1);
    }
}
