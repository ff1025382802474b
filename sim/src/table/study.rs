//! The table-search study (thesis, chapter 3): search policies learned from demonstrations,
//! compared with greedy and coastal navigation on the blindfolded search for the block.
//!
//! Synthetic teachers search from the four starting areas of section 3.3; a Gaussian mixture
//! policy is fitted to their searches by EM, its size chosen by BIC (eq. 3.7); the GMM, a
//! hybrid of it with Greedy, Greedy and coastal navigation (eq. 3.8-3.9) then search from a
//! uniform start and the four set initialisations of figure 3.13. The report holds tables
//! 3.1-3.4 of the thesis and the teachers' own record, as text ([`TableReport`]'s `Display`)
//! and as JSON ([`TableReport::to_json`]).
//!
//! The study runs in phases, and each phase's searches are addressed by index, so that it can
//! be split over threads, processes or machines and put back together with the same result:
//!
//! | phase | what it does | addressed by |
//! |---|---|---|
//! | [`TableStudy::demonstrate`] | the teachers' searches | `0..demonstration_count()` |
//! | [`TableStudy::learn`] | the GMM fit and the hybrid's switch, from all demonstrations | - |
//! | [`TableStudy::search`] | the policies' searches | `0..search_count()` |
//! | [`TableStudy::report`] | the tables, from everything | - |
//!
//! Every search draws from its own seeded stream ([`seed_of`]), so any split of a range gives
//! the searches of the whole, and [`TableStudy::run`] (all phases in one process) equals any
//! sharded run byte for byte. With the `serde` feature, the demonstrations, what was learned
//! and the searches can be serialised between phases.
//!
//! ```
//! use haptic_sim::table::study::{TableStudy, TableStudyConfig};
//!
//! // A tiny study: two demonstrations per teacher, two runs per experiment, short searches.
//! let config = TableStudyConfig {
//!     uniform_runs: 2, runs: 2, demos: 2, particles: 100, max_steps: 10,
//!     ..TableStudyConfig::default()
//! };
//! let study = TableStudy::new(config)?;
//! assert_eq!(study.demonstration_count(), 15 * 2);
//! // The demonstrations in two pieces are the demonstrations of the whole.
//! let mut pieces = study.demonstrate(0..12, &|| ())?;
//! pieces.extend(study.demonstrate(12..30, &|| ())?);
//! assert_eq!(pieces, study.demonstrate(0..30, &|| ())?);
//! # Ok::<(), haptic_sim::Error>(())
//! ```

use std::fmt;
use std::ops::Range;
use std::sync::OnceLock;

use haptic_core::sensing::AxisBox;
use haptic_core::{Point3, Vector3};
use haptic_policy::coastal::{Coastal, InformationGainMap};
use haptic_policy::compress::{Compress, CompressConfig, Compressor};
use haptic_policy::control::{ControlConfig, GmmPolicy};
use haptic_policy::gmm::{BicReport, CandidateEdge, EmConfig, Gmm, free_parameters};
use haptic_policy::{BeliefFeatures, Greedy, Hybrid, Policy, SpeedLaw};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::{Episode, EpisodeConfig, Start, TableFilter, TableTask, run_episode};
use crate::Result;
use crate::study::{
    self, Anova, Summary, check_range, invalid, mean_path_gain, risk_factors, seed_of,
};
use crate::teacher::{Demonstration, Teacher};

/// The policies compared, in the order of the tables.
pub const POLICIES: [&str; 4] = ["greedy", "gmm", "hybrid", "coastal"];
/// The experiments: the uniform start and the four set initialisations of figure 3.13.
pub const EXPERIMENTS: [&str; 5] = ["uniform", "1", "2", "3", "4"];
/// The policies of the analyses of variance (the thesis's three methods: greedy, GMM and
/// coastal navigation), as indices into [`POLICIES`].
pub const ANOVA_POLICIES: [usize; 3] = [0, 1, 3];

/// Largest control step (metres): the teachers move 1.2 to 1.8 cm per step.
pub const MAX_STEP: f64 = 0.015;
/// Smallest control step (metres).
const MIN_STEP: f64 = 0.005;
/// Proportional gain of the speed law (eq. 3.14), per step.
const GAIN: f64 = 0.1;
/// Coastal navigation's weights of path length and information (eq. 3.8).
const LAMBDA: (f64, f64) = (1.0, 4.0);
/// How many demonstration tuples the GMM is fitted on, at most (section 3.5.1).
const TUPLES: usize = 20_000;
/// The seedings of each mixture size BIC compares (the fit of the best likelihood is kept).
const BIC_RESTARTS: usize = 3;
/// Mixture sizes BIC starts from (widened until its choice is interior).
const CANDIDATE_K: [usize; 5] = [16, 32, 48, 64, 80];
/// The entropy quantile of the demonstrations below which the hybrid hands over to Greedy.
const HYBRID_QUANTILE: f64 = 0.25;

/// The settings of a table-search study.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TableStudyConfig {
    /// Seed of everything: teachers, starts, filters, policies.
    pub seed: u64,
    /// Runs per policy from the uniform start (at least 2).
    pub uniform_runs: usize,
    /// Runs per policy from each of the four set initialisations (at least 2).
    pub runs: usize,
    /// Demonstrations per teacher (the panel has 15 teachers; at least 1).
    pub demos: usize,
    /// Particles of the belief.
    pub particles: usize,
    /// Largest number of control steps of a search: one that has not touched the block by
    /// then counts with the distance the budget allows at full speed.
    pub max_steps: usize,
    /// The sensor's range `beta` of eq. 3.3, per metre: a feature at distance `d` is felt
    /// with probability `exp(-(beta d)^2)` (250: 0.002 at 1 cm).
    pub beta: f64,
}

impl Default for TableStudyConfig {
    /// The study of `docs/policies.md`: seed 3, 100 uniform runs and 40 per initialisation,
    /// 10 demonstrations per teacher, 2,000 particles, 600 steps, `beta` 250.
    fn default() -> Self {
        TableStudyConfig {
            seed: 3,
            uniform_runs: 100,
            runs: 40,
            demos: 10,
            particles: 2000,
            max_steps: 600,
            beta: 250.0,
        }
    }
}

impl TableStudyConfig {
    /// A small version of these settings, for a quick look: at most 6 uniform runs, 3 per
    /// initialisation, 2 demonstrations per teacher, 500 particles and 200 steps.
    pub fn quick(self) -> Self {
        TableStudyConfig {
            uniform_runs: self.uniform_runs.min(6),
            runs: self.runs.min(3),
            demos: self.demos.min(2),
            particles: self.particles.min(500),
            max_steps: self.max_steps.min(200),
            ..self
        }
    }
}

/// The table-search study, set up: the task, the teachers, the coastal planner's
/// information-gain map (built when first needed), and every search addressed by index
/// (module docs).
#[derive(Debug)]
pub struct TableStudy {
    config: TableStudyConfig,
    task: TableTask,
    episode: EpisodeConfig,
    compress: CompressConfig,
    speed: SpeedLaw<3>,
    /// Built on first use (a few seconds): only the searches and the report need it.
    map: OnceLock<InformationGainMap<3>>,
    /// Coastal navigation on the map (its cost-to-go over the room), built on first use.
    coastal: OnceLock<Coastal<3>>,
    teachers: Vec<Teacher>,
    /// The policies' searches in order: `(experiment, run, policy)`.
    searches: Vec<(usize, usize, usize)>,
}

/// What a study learns from the demonstrations: the GMM policy (as its mixture) and the
/// hybrid's switch.
#[derive(Clone, Debug)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TableLearned {
    /// The mixture of the GMM policy (eq. 3.7), over `[direction, believed position,
    /// entropy]`.
    pub gmm: Gmm,
    /// What BIC compared and chose.
    pub bic: BicReport,
    /// The entropy (nats) below which the hybrid hands over to Greedy: the lower quartile of
    /// the entropies learned from.
    pub threshold: f64,
    /// The tuples recorded in the demonstrations that found the block.
    pub recorded: usize,
    /// Every `stride`-th of them was kept.
    pub stride: usize,
    /// The entropy of every tuple learned from, in order.
    pub entropies: Vec<f64>,
}

/// One search of a policy in the comparison.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TableRun {
    /// Its index among the study's searches.
    pub index: usize,
    /// The experiment, an index into [`EXPERIMENTS`].
    pub experiment: usize,
    /// The policy, an index into [`POLICIES`].
    pub policy: usize,
    /// The run of this policy in this experiment.
    pub run: usize,
    /// How it started.
    pub start: Start,
    /// The search.
    pub episode: Episode,
}

/// Everything a whole study made.
#[derive(Clone, Debug)]
pub struct TableOutcome {
    /// The teachers' searches.
    pub demonstrations: Vec<Demonstration>,
    /// What was learned from them.
    pub learned: TableLearned,
    /// The policies' searches.
    pub runs: Vec<TableRun>,
    /// The tables.
    pub report: TableReport,
}

/// The belief compression of section 3.4 (eq. 3.5-3.6), as the episode loop takes it.
fn features(
    c: &mut Compressor<3>,
) -> impl FnMut(&TableFilter) -> haptic_policy::Result<BeliefFeatures<3>> + '_ {
    move |f| f.compress_with(c)
}

impl TableStudy {
    /// The study of `config`, checked: at least 2 runs per experiment (for the variances),
    /// at least one demonstration per teacher, and a valid task and episode configuration
    /// (`particles`, `max_steps`, `beta`). Errors: `InvalidParameter`.
    pub fn new(config: TableStudyConfig) -> Result<Self> {
        if config.uniform_runs < 2 || config.runs < 2 {
            return Err(invalid(
                "runs",
                "a study needs at least 2 runs per experiment (for the variances)",
            ));
        }
        if config.demos == 0 {
            return Err(invalid(
                "demos",
                "every teacher must give at least one demonstration",
            ));
        }
        let standard = TableTask::standard();
        let task = TableTask::new(
            standard.room(),
            standard.table(),
            standard.block(),
            standard.start_region(),
            config.beta,
            standard.goal_radius(),
        )?;
        let episode = EpisodeConfig {
            particles: config.particles,
            max_steps: config.max_steps,
            ..EpisodeConfig::default()
        };
        episode.validate()?;
        let speed = SpeedLaw::new(task.goal(), GAIN, MIN_STEP, MAX_STEP)?;
        let teachers = Teacher::panel(
            &task,
            &mut ChaCha8Rng::seed_from_u64(seed_of(config.seed, &[1])),
        );
        let mut searches = Vec::new();
        for e in 0..EXPERIMENTS.len() {
            let n = if e == 0 {
                config.uniform_runs
            } else {
                config.runs
            };
            for r in 0..n {
                for p in 0..POLICIES.len() {
                    searches.push((e, r, p));
                }
            }
        }
        Ok(TableStudy {
            config,
            task,
            episode,
            compress: CompressConfig::default(),
            speed,
            map: OnceLock::new(),
            coastal: OnceLock::new(),
            teachers,
            searches,
        })
    }

    /// The settings.
    pub fn config(&self) -> &TableStudyConfig {
        &self.config
    }

    /// The task searched.
    pub fn task(&self) -> &TableTask {
        &self.task
    }

    /// The information-gain map (eq. 3.9) over the room at 1 cm: the coastal planner's cost
    /// and the risk factor's measure. Built on the first call (a few seconds), kept after.
    pub fn gain_map(&self) -> Result<&InformationGainMap<3>> {
        if let Some(map) = self.map.get() {
            return Ok(map);
        }
        let map = gain_map(&self.task)?;
        Ok(self.map.get_or_init(|| map))
    }

    /// Coastal navigation to the block on the information-gain map (eq. 3.8, path length and
    /// information weighted 1 and 4). Built on the first call, kept after.
    pub fn coastal(&self) -> Result<&Coastal<3>> {
        if let Some(c) = self.coastal.get() {
            return Ok(c);
        }
        let c = Coastal::new(self.gain_map()?, self.speed, LAMBDA.0, LAMBDA.1)?;
        Ok(self.coastal.get_or_init(|| c))
    }

    /// The panel of synthetic teachers.
    pub fn teachers(&self) -> &[Teacher] {
        &self.teachers
    }

    /// The speed law of every policy (eq. 3.14).
    pub fn speed(&self) -> SpeedLaw<3> {
        self.speed
    }

    /// The censored distance of a search that did not find the block: the distance the step
    /// budget allows at full speed (metres).
    pub fn budget(&self) -> f64 {
        self.config.max_steps as f64 * MAX_STEP
    }

    /// How many demonstrations the study has: `demos` per teacher; demonstration
    /// `i * demos + j` is teacher `i`'s `j`-th.
    pub fn demonstration_count(&self) -> usize {
        self.teachers.len() * self.config.demos
    }

    /// The demonstrations of `range` (of `0..demonstration_count()`), in order, run in
    /// parallel: teacher `i`'s `j`-th search starts in the starting area `j mod 4` of section
    /// 3.3 (in front of the table, over its left end, over its right end, on its top).
    /// `progress` is called as each search ends. Errors: `InvalidParameter` for a range
    /// outside the demonstrations; whatever a search fails with.
    pub fn demonstrate(
        &self,
        range: Range<usize>,
        progress: &(dyn Fn() + Sync),
    ) -> Result<Vec<Demonstration>> {
        check_range(&range, self.demonstration_count(), "demonstrations")?;
        let demos = self.config.demos;
        range
            .into_par_iter()
            .map(|k| -> Result<Demonstration> {
                let (i, j) = (k / demos, k % demos);
                let mut rng =
                    ChaCha8Rng::seed_from_u64(seed_of(self.config.seed, &[2, i as u64, j as u64]));
                let start = Start::demonstration(&self.task, j % 4, &mut rng)?;
                let mut compressor = Compressor::new(self.compress)?;
                let mut teacher = self.teachers[i].clone();
                let episode = teacher.demonstrate(
                    &self.task,
                    &start,
                    &mut features(&mut compressor),
                    &self.episode,
                    &mut rng,
                )?;
                progress();
                Ok(Demonstration {
                    teacher: i,
                    style: teacher.style(),
                    start,
                    episode,
                })
            })
            .collect()
    }

    /// Checks that `demonstrations` are all of the study's, in order.
    fn check_demonstrations(&self, demonstrations: &[Demonstration]) -> Result<()> {
        let n = self.demonstration_count();
        if demonstrations.len() != n {
            return Err(invalid(
                "demonstrations",
                format!(
                    "the study has {n} demonstrations, {} were given",
                    demonstrations.len()
                ),
            ));
        }
        let demos = self.config.demos;
        if let Some(k) = demonstrations
            .iter()
            .enumerate()
            .position(|(k, d)| d.teacher != k / demos)
        {
            return Err(invalid(
                "demonstrations",
                format!(
                    "demonstration {k} is teacher {}'s, not teacher {}'s: the demonstrations \
                     must be given in order",
                    demonstrations[k].teacher,
                    k / demos
                ),
            ));
        }
        Ok(())
    }

    /// What the policies learn from all the demonstrations (in order): the tuples of the
    /// searches that found the block (as every one of the thesis's 150 human searches did),
    /// every `k`-th for about 20,000 (section 3.5.1); the GMM fitted to them by EM, its size
    /// chosen by BIC over candidates widened until the choice is interior; and the hybrid's
    /// switch at the lower quartile of their entropies. Errors: `InvalidParameter` for
    /// missing or reordered demonstrations, or too few tuples to fit a mixture.
    pub fn learn(&self, demonstrations: &[Demonstration]) -> Result<TableLearned> {
        self.check_demonstrations(demonstrations)?;
        let recorded: Vec<(Vector3, BeliefFeatures<3>)> = demonstrations
            .iter()
            .filter(|d| d.episode.reached)
            .flat_map(Demonstration::tuples)
            .collect();
        let stride = recorded.len().div_ceil(TUPLES).max(1);
        let tuples: Vec<(Vector3, BeliefFeatures<3>)> =
            recorded.iter().step_by(stride).copied().collect();
        let em = EmConfig {
            max_iterations: 200,
            tolerance: 1e-5,
            ..EmConfig::default()
        };
        // The sizes that the data can support: fewer free parameters than tuples (a small
        // study has few).
        let free = |k: usize| free_parameters(k, 7);
        let mut candidates: Vec<usize> = CANDIDATE_K
            .iter()
            .copied()
            .filter(|&k| free(k) < tuples.len())
            .collect();
        if candidates.is_empty() {
            let most = (1..CANDIDATE_K[0])
                .rev()
                .find(|&k| free(k) < tuples.len())
                .ok_or_else(|| {
                    invalid(
                        "demonstrations",
                        format!(
                            "{} demonstration tuples are too few to fit a mixture",
                            tuples.len()
                        ),
                    )
                })?;
            candidates = vec![most.div_ceil(2), most];
            candidates.dedup();
        }
        let (gmm, bic) = GmmPolicy::fit_bracketed(
            &tuples,
            None,
            &candidates,
            &em,
            BIC_RESTARTS,
            self.speed,
            &mut ChaCha8Rng::seed_from_u64(seed_of(self.config.seed, &[3])),
        )?;
        let entropies: Vec<f64> = tuples.iter().map(|t| t.1.entropy).collect();
        Ok(TableLearned {
            gmm: gmm.gmm().clone(),
            bic,
            threshold: quantile(&entropies, HYBRID_QUANTILE),
            recorded: recorded.len(),
            stride,
            entropies,
        })
    }

    /// The GMM policy of what was learned.
    pub fn gmm_policy(&self, learned: &TableLearned) -> Result<GmmPolicy<3>> {
        GmmPolicy::new(learned.gmm.clone(), self.speed, ControlConfig::default())
    }

    /// How many searches the comparison has: every policy, `uniform_runs` times from the
    /// uniform start, then `runs` times from each set initialisation. Search
    /// `((e, r), p)` in that order: experiment, run, policy.
    pub fn search_count(&self) -> usize {
        self.searches.len()
    }

    /// The policies' searches of `range` (of `0..search_count()`), in order, run in parallel,
    /// with the policies of `learned` (every policy built fresh for its search). Errors:
    /// `InvalidParameter` for a range outside the searches; whatever a search fails with.
    pub fn search(
        &self,
        learned: &TableLearned,
        range: Range<usize>,
        progress: &(dyn Fn() + Sync),
    ) -> Result<Vec<TableRun>> {
        check_range(&range, self.search_count(), "searches")?;
        let gmm = self.gmm_policy(learned)?;
        let greedy = Greedy::new(self.speed);
        let hybrid = Hybrid::new(gmm.clone(), greedy, learned.threshold)?;
        let coastal = self.coastal()?;
        let make = |p: usize| -> Box<dyn Policy<3>> {
            match p {
                0 => Box::new(greedy),
                1 => Box::new(gmm.clone()),
                2 => Box::new(hybrid.clone()),
                _ => Box::new(coastal.clone()),
            }
        };
        range
            .into_par_iter()
            .map(|index| -> Result<TableRun> {
                let (e, r, p) = self.searches[index];
                let start = if e == 0 {
                    Start::uniform(
                        &self.task,
                        &mut ChaCha8Rng::seed_from_u64(seed_of(self.config.seed, &[4, r as u64])),
                    )
                } else {
                    Start::experiment(&self.task, e)?
                };
                let mut rng = ChaCha8Rng::seed_from_u64(seed_of(
                    self.config.seed,
                    &[5, e as u64, r as u64, p as u64],
                ));
                let mut policy = make(p);
                let mut compressor = Compressor::new(self.compress)?;
                let episode = run_episode(
                    &self.task,
                    &start,
                    &mut policy,
                    &mut features(&mut compressor),
                    &self.episode,
                    &mut rng,
                )?;
                progress();
                Ok(TableRun {
                    index,
                    experiment: e,
                    policy: p,
                    run: r,
                    start,
                    episode,
                })
            })
            .collect()
    }

    /// The tables of the study from all its demonstrations, what was learned from them and
    /// all its searches (each in order). A search that has not found the block counts with
    /// [`TableStudy::budget`] (a censored distance: stopping early against a wall is no
    /// shorter a failure than wandering). Errors: `InvalidParameter` for missing or reordered
    /// demonstrations or searches.
    pub fn report(
        &self,
        demonstrations: &[Demonstration],
        learned: &TableLearned,
        runs: &[TableRun],
    ) -> Result<TableReport> {
        self.check_demonstrations(demonstrations)?;
        if runs.len() != self.search_count() {
            return Err(invalid(
                "runs",
                format!(
                    "the study has {} searches, {} were given",
                    self.search_count(),
                    runs.len()
                ),
            ));
        }
        if let Some(k) = runs
            .iter()
            .enumerate()
            .position(|(k, r)| r.index != k || (r.experiment, r.run, r.policy) != self.searches[k])
        {
            return Err(invalid(
                "runs",
                format!(
                    "search {k} is not the study's search {k}: the searches must be given in \
                     order"
                ),
            ));
        }
        let budget = self.budget();
        let mut distances = vec![vec![Vec::new(); POLICIES.len()]; EXPERIMENTS.len()];
        let mut reached = vec![vec![0; POLICIES.len()]; EXPERIMENTS.len()];
        for r in runs {
            let d = if r.episode.reached {
                r.episode.distance
            } else {
                budget
            };
            distances[r.experiment][r.policy].push(d);
            reached[r.experiment][r.policy] += usize::from(r.episode.reached);
        }
        let mut anova = Vec::new();
        let mut pairs = Vec::new();
        for d in &distances {
            let groups: Vec<&[f64]> = ANOVA_POLICIES.iter().map(|&p| d[p].as_slice()).collect();
            anova.push(study::one_way_anova(&groups).ok());
            let mut row = Vec::new();
            for (i, &a) in ANOVA_POLICIES.iter().enumerate() {
                for &b in &ANOVA_POLICIES[i + 1..] {
                    row.push((a, b, study::one_way_anova(&[&d[a], &d[b]]).ok()));
                }
            }
            pairs.push(row);
        }
        // Risk (table 3.1): the uniform-start searches of every policy and the teachers'
        // searches, on one scale.
        let map = self.gain_map()?;
        let gain = |p: &Point3| map.gain_at(p).unwrap_or(0.0);
        let mut gains = Vec::new();
        let mut owner = Vec::new();
        for r in runs.iter().filter(|r| r.experiment == 0) {
            gains.push(mean_path_gain(&r.episode.path, gain)?);
            owner.push(r.policy);
        }
        for e in demonstrations.iter().map(|d| &d.episode) {
            gains.push(mean_path_gain(&e.path, gain)?);
            owner.push(POLICIES.len());
        }
        let risk = risk_factors(&gains)?;
        let mut prone = vec![(0usize, 0usize); POLICIES.len() + 1];
        for (r, &o) in risk.iter().zip(&owner) {
            prone[o].1 += 1;
            prone[o].0 += usize::from(*r > study::RISK_THRESHOLD);
        }
        let frac = |(k, n): (usize, usize)| k as f64 / n.max(1) as f64;
        let episodes: Vec<&Episode> = demonstrations.iter().map(|d| &d.episode).collect();
        let censored = |e: &Episode| if e.reached { e.distance } else { budget };
        let teachers = TeacherRecord {
            found: episodes.iter().filter(|e| e.reached).count(),
            runs: episodes.len(),
            mean: episodes.iter().map(|e| censored(e)).sum::<f64>() / episodes.len().max(1) as f64,
            found_mean: {
                let found: Vec<&&Episode> = episodes.iter().filter(|e| e.reached).collect();
                found.iter().map(|e| e.distance).sum::<f64>() / found.len().max(1) as f64
            },
        };
        let readings: usize = episodes.iter().map(|e| e.steps + 1).sum();
        let inside: usize = episodes.iter().map(|e| e.calibrated).sum();
        Ok(TableReport {
            config: self.config.clone(),
            teacher_count: self.teachers.len(),
            tuples: learned.entropies.len(),
            recorded: learned.recorded,
            stride: learned.stride,
            bic: learned.bic.clone(),
            components: learned.gmm.len(),
            threshold: learned.threshold,
            distances,
            reached,
            anova,
            pairs,
            risk_prone: prone[..POLICIES.len()].iter().map(|&p| frac(p)).collect(),
            teachers_risk_prone: frac(prone[POLICIES.len()]),
            teachers,
            calibration: frac((inside, readings)),
        })
    }

    /// The whole study in this process: every demonstration, the learning, every search and
    /// the report. `progress` is called as each search (a teacher's or a policy's) ends.
    pub fn run(&self, progress: &(dyn Fn() + Sync)) -> Result<TableOutcome> {
        let demonstrations = self.demonstrate(0..self.demonstration_count(), progress)?;
        let learned = self.learn(&demonstrations)?;
        let runs = self.search(&learned, 0..self.search_count(), progress)?;
        let report = self.report(&demonstrations, &learned, &runs)?;
        Ok(TableOutcome {
            demonstrations,
            learned,
            runs,
            report,
        })
    }
}

/// The information-gain map (eq. 3.9) over the room at 1 cm.
fn gain_map(task: &TableTask) -> Result<InformationGainMap<3>> {
    // Cells are centred on whole centimetres, so that the table's and the block's faces, edges
    // and corners run through cell centres, where a touch senses them fully.
    let half = Vector3::repeat(0.005);
    let room = task.room();
    let cells = AxisBox::new(room.min() - half, room.max() + half)?;
    InformationGainMap::new(task.sensor(), cells, 0.01)
}

/// The `q` quantile of the finite values (nearest rank; 0 if there are none).
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// The teachers' record in a report.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TeacherRecord {
    /// Searches that found the block.
    pub found: usize,
    /// Searches.
    pub runs: usize,
    /// The mean distance, a failure counted at the budget (metres).
    pub mean: f64,
    /// The mean path of the searches that found the block (metres).
    pub found_mean: f64,
}

/// The numbers of a table-search study: tables 3.1-3.4 and the teachers' record. Its
/// `Display` is the tables as text; [`TableReport::to_json`] the numbers as JSON.
#[derive(Clone, Debug)]
pub struct TableReport {
    config: TableStudyConfig,
    teacher_count: usize,
    tuples: usize,
    recorded: usize,
    stride: usize,
    bic: BicReport,
    components: usize,
    threshold: f64,
    /// `[experiment][policy]`: the distances and how many runs reached the goal.
    distances: Vec<Vec<Vec<f64>>>,
    reached: Vec<Vec<usize>>,
    /// Per experiment: the ANOVA over the three methods, and between each pair (`None` where
    /// the test is undefined: every distance the same).
    anova: Vec<Option<Anova>>,
    pairs: Vec<Vec<(usize, usize, Option<Anova>)>>,
    risk_prone: Vec<f64>,
    teachers_risk_prone: f64,
    teachers: TeacherRecord,
    calibration: f64,
}

impl TableReport {
    /// The summary of the (censored) distances of a policy (index into [`POLICIES`]) in an
    /// experiment (into [`EXPERIMENTS`]), and how many of its runs reached the block.
    pub fn summary(&self, experiment: usize, policy: usize) -> (Summary, usize) {
        let s = self
            .distances
            .get(experiment)
            .and_then(|d| d.get(policy))
            .and_then(|d| Summary::of(d).ok())
            .unwrap_or(Summary {
                mean: f64::NAN,
                var: f64::NAN,
                runs: 0,
            });
        let k = self
            .reached
            .get(experiment)
            .and_then(|r| r.get(policy))
            .copied()
            .unwrap_or(0);
        (s, k)
    }

    /// The one-way ANOVA of the distance over greedy, GMM and coastal navigation in an
    /// experiment (table 3.3), `None` where it is undefined.
    pub fn anova(&self, experiment: usize) -> Option<Anova> {
        self.anova.get(experiment).copied().flatten()
    }

    /// The fraction of risk-prone searches from the uniform start of a policy (table 3.1).
    pub fn risk_prone(&self, policy: usize) -> f64 {
        self.risk_prone.get(policy).copied().unwrap_or(f64::NAN)
    }

    /// The teachers' record.
    pub fn teachers(&self) -> TeacherRecord {
        self.teachers
    }

    /// The share of the teachers' readings after which the truth lay in the belief's 95 %
    /// highest-probability region.
    pub fn calibration(&self) -> f64 {
        self.calibration
    }

    /// The results as one JSON object: per experiment and policy the mean distance, its
    /// variance, the runs and how many reached the block; the ANOVAs; the risk-prone
    /// fractions; the teachers' record; the calibration.
    pub fn to_json(&self) -> serde_json::Value {
        let mut experiments = serde_json::Map::new();
        let mut anova = serde_json::Map::new();
        for (e, name) in EXPERIMENTS.iter().enumerate() {
            let mut row = serde_json::Map::new();
            for (p, policy) in POLICIES.iter().enumerate() {
                let (s, k) = self.summary(e, p);
                row.insert(
                    policy.to_string(),
                    serde_json::json!({"mean_m": s.mean, "var": s.var, "runs": s.runs,
                        "reached": k}),
                );
            }
            experiments.insert(name.to_string(), row.into());
            anova.insert(
                name.to_string(),
                match &self.anova[e] {
                    Some(a) => serde_json::json!({"p": a.p, "f": a.f}),
                    None => serde_json::json!({"p": null, "f": null}),
                },
            );
        }
        let mut risk = serde_json::Map::new();
        for (p, policy) in POLICIES.iter().enumerate() {
            risk.insert(policy.to_string(), self.risk_prone[p].into());
        }
        risk.insert("teachers".into(), self.teachers_risk_prone.into());
        let t = self.teachers;
        serde_json::json!({"experiments": experiments, "anova": anova, "risk_prone": risk,
            "teachers": {"found": t.found, "runs": t.runs, "mean_m": t.mean},
            "calibration": self.calibration})
    }
}

/// An ANOVA result as `p (F)`, or `n/a` where the test is undefined.
fn cell(a: &Option<Anova>) -> String {
    match a {
        Some(a) => format!("{:.2e} ({:.1})", a.p, a.f),
        None => "n/a".into(),
    }
}

/// A note on a BIC choice at the edge of its candidates (empty when it is interior).
pub(crate) fn edge_note(at: Option<CandidateEdge>) -> &'static str {
    match at {
        None => "",
        Some(CandidateEdge::Largest) => ", the largest the data supports",
        Some(CandidateEdge::Smallest) => ", the smallest",
        Some(_) => ", the only candidate",
    }
}

impl fmt::Display for TableReport {
    /// The demonstrations, the learned policy, tables 3.2, 3.3, 3.4 and 3.1, and the teachers'
    /// record, as text.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let c = &self.config;
        let t = self.teachers;
        writeln!(
            f,
            "demonstrations: {} searches by {} synthetic teachers, {} reached the block (a mean \
             path of {:.2} m); {} tuples recorded in those, every {} kept: {}",
            t.runs,
            self.teacher_count,
            t.found,
            t.found_mean,
            self.recorded,
            self.stride,
            self.tuples
        )?;
        writeln!(
            f,
            "table_search: seed {}, {} particles, sensing range {}/m, {} demonstration tuples; \
             BIC over K = {:?} chose {}{} ({} components left); hybrid switches below \
             {:.2} nats",
            c.seed,
            c.particles,
            c.beta,
            self.tuples,
            self.bic.scores.iter().map(|b| b.0).collect::<Vec<_>>(),
            self.bic.chosen,
            edge_note(self.bic.at_edge),
            self.components,
            self.threshold,
        )?;
        writeln!(
            f,
            "\nTable 3.2: mean distance to the goal in metres (variance), [runs that reached it]; \
             a run that did not counts as {:.1} m",
            c.max_steps as f64 * MAX_STEP
        )?;
        write!(f, "{:<10}", "experiment")?;
        for p in POLICIES {
            write!(f, "{p:>22}")?;
        }
        writeln!(f)?;
        for (e, name) in EXPERIMENTS.iter().enumerate() {
            let label = if e == 0 {
                name.to_string()
            } else {
                format!("#{name}")
            };
            write!(f, "{label:<10}")?;
            let best = (0..POLICIES.len())
                .min_by(|&a, &b| {
                    self.summary(e, a)
                        .0
                        .mean
                        .total_cmp(&self.summary(e, b).0.mean)
                })
                .unwrap_or(0);
            for p in 0..POLICIES.len() {
                let (s, k) = self.summary(e, p);
                let cell = format!(
                    "{}{:.2} ({:.2}) [{}/{}]",
                    if p == best { "*" } else { "" },
                    s.mean,
                    s.var,
                    k,
                    s.runs
                );
                write!(f, "{cell:>22}")?;
            }
            writeln!(f)?;
        }
        writeln!(f, "(* the shortest mean distance)")?;
        writeln!(
            f,
            "\nTable 3.3: one-way ANOVA of the distance, greedy vs GMM vs coastal: p-value (F)"
        )?;
        for (e, name) in EXPERIMENTS.iter().enumerate() {
            writeln!(f, "{name:<10}{:>18}", cell(&self.anova[e]))?;
        }
        writeln!(f, "\nTable 3.4: ANOVA between pairs: p-value (F)")?;
        write!(f, "{:<10}", "")?;
        for (a, b, _) in &self.pairs[0] {
            write!(f, "{:>24}", format!("{} vs {}", POLICIES[*a], POLICIES[*b]))?;
        }
        writeln!(f)?;
        for (e, name) in EXPERIMENTS.iter().enumerate() {
            write!(f, "{name:<10}")?;
            for (_, _, a) in &self.pairs[e] {
                write!(f, "{:>24}", cell(a))?;
            }
            writeln!(f)?;
        }
        writeln!(
            f,
            "\nTable 3.1: risk-prone searches (risk factor above 0.5), uniform starts"
        )?;
        for (p, name) in POLICIES.iter().enumerate() {
            writeln!(f, "{name:<10}{:>6.0} %", 100.0 * self.risk_prone[p])?;
        }
        writeln!(
            f,
            "{:<10}{:>6.0} %",
            "teachers",
            100.0 * self.teachers_risk_prone
        )?;
        write!(
            f,
            "\nTeachers: {} of {} searches found the block, {:.2} m on average (a failure \
             counts at the budget); the truth was inside the belief's 95 % region after {:.1} % \
             of their readings",
            t.found,
            t.runs,
            t.mean,
            100.0 * self.calibration
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use std::sync::LazyLock;

    /// A small study with short searches, run whole once for every test: its demonstrations,
    /// what it could have learned, and its searches.
    struct Whole {
        study: TableStudy,
        demos: Vec<Demonstration>,
        learned: TableLearned,
        runs: Vec<TableRun>,
    }

    static WHOLE: LazyLock<Whole> = LazyLock::new(|| {
        let study = TableStudy::new(TableStudyConfig {
            uniform_runs: 2,
            runs: 2,
            demos: 2,
            particles: 60,
            max_steps: 12,
            ..TableStudyConfig::default()
        })
        .unwrap();
        let demos = study
            .demonstrate(0..study.demonstration_count(), &|| ())
            .unwrap();
        let learned = learned(&study);
        let runs = study
            .search(&learned, 0..study.search_count(), &|| ())
            .unwrap();
        Whole {
            study,
            demos,
            learned,
            runs,
        }
    });

    /// What a study could have learned: one component heading along `+x` wherever the
    /// belief is (short searches rarely find the block, so there is nothing to fit).
    fn learned(study: &TableStudy) -> TableLearned {
        let g = study.task().goal();
        let mean = DVector::from_vec(vec![1.0, 0.0, 0.0, g.x, g.y, g.z, 1.0]);
        let gmm = Gmm::new(vec![1.0], vec![mean], vec![DMatrix::identity(7, 7) * 0.1]).unwrap();
        TableLearned {
            gmm,
            bic: BicReport {
                chosen: 1,
                scores: vec![(1, 0.0)],
                skipped: Vec::new(),
                at_edge: Some(CandidateEdge::Only),
            },
            threshold: 0.5,
            recorded: 0,
            stride: 1,
            entropies: Vec::new(),
        }
    }

    #[test]
    fn a_study_split_into_ranges_gives_the_work_of_the_whole() {
        let w = &*WHOLE;
        let (study, n, m) = (&w.study, w.demos.len(), w.runs.len());
        assert_eq!((n, study.demonstration_count()), (30, 30));
        // Teacher i's j-th demonstration is number i * demos + j.
        assert!(w.demos.iter().enumerate().all(|(k, d)| d.teacher == k / 2));
        let mut pieces = study.demonstrate(0..7, &|| ()).unwrap();
        pieces.extend(study.demonstrate(7..7, &|| ()).unwrap());
        pieces.extend(study.demonstrate(7..n, &|| ()).unwrap());
        assert_eq!(pieces, w.demos);
        // Searches in the order of the tables: experiment, run, policy.
        assert_eq!(m, 4 * (2 + 4 * 2));
        let order: Vec<(usize, usize, usize)> = w
            .runs
            .iter()
            .map(|r| (r.experiment, r.run, r.policy))
            .collect();
        assert_eq!(
            order[..6],
            [
                (0, 0, 0),
                (0, 0, 1),
                (0, 0, 2),
                (0, 0, 3),
                (0, 1, 0),
                (0, 1, 1)
            ]
        );
        assert_eq!(order[8], (1, 0, 0));
        assert_eq!(order[m - 1], (4, 1, 3));
        // Any piece is the same searches as in the whole, alone or beside others.
        let ticks = std::sync::atomic::AtomicUsize::new(0);
        let tick = || {
            ticks.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        };
        for range in [0..3, 3..9, 21..22, 30..m] {
            let piece = study.search(&w.learned, range.clone(), &tick).unwrap();
            assert_eq!(piece, w.runs[range]);
        }
        assert_eq!(ticks.into_inner(), 3 + 6 + 1 + (m - 30));
        let json = study
            .report(&w.demos, &w.learned, &w.runs)
            .unwrap()
            .to_json();
        assert_eq!(json["teachers"]["runs"], 30);
        assert_eq!(json["experiments"]["uniform"]["gmm"]["runs"], 2);
        assert_eq!(json["experiments"]["4"]["coastal"]["runs"], 2);
    }

    #[test]
    fn the_phases_reject_work_out_of_range_missing_or_reordered() {
        let w = &*WHOLE;
        let (study, n, m) = (&w.study, w.demos.len(), w.runs.len());
        assert!(study.demonstrate(0..n + 1, &|| ()).is_err());
        assert!(study.search(&w.learned, m..m + 1, &|| ()).is_err());
        #[allow(clippy::reversed_empty_ranges)]
        let backwards = 3..2;
        assert!(study.search(&w.learned, backwards, &|| ()).is_err());
        assert!(study.learn(&w.demos[1..]).is_err());
        let mut swapped = w.demos.clone();
        swapped.swap(0, 29);
        assert!(study.learn(&swapped).is_err());
        assert!(
            study
                .report(&w.demos, &w.learned, &w.runs[..m - 1])
                .is_err()
        );
        let mut reordered = w.runs.clone();
        reordered.swap(2, 3);
        assert!(study.report(&w.demos, &w.learned, &reordered).is_err());
        assert!(study.report(&swapped, &w.learned, &w.runs).is_err());
        // Bad settings are refused at construction.
        for bad in [
            TableStudyConfig {
                runs: 1,
                ..TableStudyConfig::default()
            },
            TableStudyConfig {
                demos: 0,
                ..TableStudyConfig::default()
            },
            TableStudyConfig {
                particles: 0,
                ..TableStudyConfig::default()
            },
            TableStudyConfig {
                beta: f64::NAN,
                ..TableStudyConfig::default()
            },
        ] {
            assert!(TableStudy::new(bad).is_err());
        }
    }

    #[cfg(feature = "serde")]
    #[test]
    fn a_study_shipped_between_processes_reports_the_same() {
        let w = &*WHOLE;
        let study = &w.study;
        let direct = study.report(&w.demos, &w.learned, &w.runs).unwrap();
        let demos: Vec<Demonstration> =
            serde_json::from_str(&serde_json::to_string(&w.demos).unwrap()).unwrap();
        let learned: TableLearned =
            serde_json::from_str(&serde_json::to_string(&w.learned).unwrap()).unwrap();
        let runs: Vec<TableRun> =
            serde_json::from_str(&serde_json::to_string(&w.runs).unwrap()).unwrap();
        assert_eq!((&demos, &runs), (&w.demos, &w.runs));
        // Searches with what was learned, shipped, are the same searches.
        assert_eq!(study.search(&learned, 0..5, &|| ()).unwrap(), w.runs[..5]);
        let shipped = study.report(&demos, &learned, &runs).unwrap();
        assert_eq!(shipped.to_json().to_string(), direct.to_json().to_string());
        assert_eq!(shipped.to_string(), direct.to_string());
    }
}
