//! The table-search study: search policies learned from demonstrations, compared with greedy
//! and coastal navigation on a blindfolded search for a block on a table, in 3D.
//!
//! A hand starts over or in front of a table, uncertain of where it is, and must find a block
//! at a fixed spot on the table top by touch (corner, edge, surface and air sensing, eq. 3.3,
//! with a `1 - JSD` likelihood). A regularised SIR particle filter tracks its belief, compressed
//! to the most likely position and the entropy (eq. 3.5-3.6). Synthetic teachers (scripted
//! searchers, not people) give the demonstrations a Gaussian mixture policy is learned from by
//! EM with BIC; it is run against Greedy, Hybrid and Coastal navigation from a uniform start and
//! four set initialisations, and the run prints the mean and variance of the distance to the
//! goal, one-way ANOVA, and the fraction of risk-prone trajectories.
//!
//! ```text
//! cargo run --release --example table_search              # the full study (a few minutes)
//! cargo run --release --example table_search -- --quick   # a small version
//! cargo run --release --example table_search -- --json    # last stdout line: the results as JSON
//! ```
//!
//! Outputs (in `--out`, default `out/table_search`): `trajectories.png` (each policy's paths
//! from above, from the uniform start and each set initialisation), `gmm_field.png` (the
//! learned policy's directions on the table top at two entropy levels),
//! `information_gain.png` (the information-gain map of the coastal planner) and
//! `gmm_policy.json` (the fitted mixture, for `haptic_policy::gmm::Gmm::load`). The results
//! of the default run, and what they show, are in `docs/policies.md`.

use std::error::Error as StdError;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Parser;
use haptic::policy::coastal::{Coastal, InformationGainMap};
use haptic::policy::compress::{Compress, CompressConfig, Compressor};
use haptic::policy::control::GmmPolicy;
use haptic::policy::gmm::{BicReport, CandidateEdge, EmConfig, free_parameters};
use haptic::policy::{BeliefFeatures, Greedy, Hybrid, Policy, SpeedLaw};
use haptic::prelude::*;
use haptic::sim::study::{self, Anova, Summary, mean_path_gain, risk_factors};
use haptic::sim::table::{Episode, EpisodeConfig, Start, TableFilter, TableTask, run_episode};
use haptic::sim::teacher::{Demonstration, Teacher};
use indicatif::ProgressBar;
use plotters::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

mod support;
use support::figure::{Figure, Mark, Panel, PanelGrid};
use support::study::{progress, seed_of};

/// Compare search policies learned from demonstrations with greedy and coastal navigation.
#[derive(Parser, Debug)]
#[command(name = "table_search")]
struct Args {
    /// Seed of everything: teachers, starts, filters, policies.
    #[arg(long, default_value_t = 3)]
    seed: u64,
    /// Runs per policy from the uniform start.
    #[arg(long, default_value_t = 100)]
    uniform_runs: usize,
    /// Runs per policy from each of the four set initialisations.
    #[arg(long, default_value_t = 40)]
    runs: usize,
    /// Demonstrations per teacher (the panel has 15 teachers).
    #[arg(long, default_value_t = 10)]
    demos: usize,
    /// Particles of the belief.
    #[arg(long, default_value_t = 2000)]
    particles: usize,
    /// Largest number of control steps of a search (a search that has not touched the block
    /// by then counts with the distance it travelled).
    #[arg(long, default_value_t = 600)]
    max_steps: usize,
    /// The sensor's range `beta` of eq. 3.3, per metre: a feature at distance `d` is felt
    /// with probability `exp(-(beta d)^2)` (250: 0.002 at 1 cm).
    #[arg(long, default_value_t = 250.0)]
    beta: f64,
    /// A small study (few runs and demonstrations), for a quick look.
    #[arg(long)]
    quick: bool,
    /// Print the results as one JSON object on the last line of stdout.
    #[arg(long)]
    json: bool,
    /// Output folder for the pictures and the fitted GMM policy (`gmm_policy.json`).
    #[arg(long, default_value = "out/table_search")]
    out: PathBuf,
}

/// The policies compared, in the order of the tables.
const POLICIES: [&str; 4] = ["greedy", "gmm", "hybrid", "coastal"];
/// The policies of the analyses of variance (the thesis's three methods).
const ANOVA_POLICIES: [usize; 3] = [0, 1, 3];
/// The experiments: the uniform start and the four set initialisations.
const EXPERIMENTS: [&str; 5] = ["uniform", "1", "2", "3", "4"];

/// Largest control step (metres): the teachers move 1.2 to 1.8 cm per step.
const MAX_STEP: f64 = 0.015;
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

/// One run of a policy.
struct Run {
    experiment: usize,
    policy: usize,
    index: usize,
    start: Start,
    episode: Episode,
}

/// The belief compression of sections 3.4 (eq. 3.5-3.6), as the episode loop takes it.
fn features(
    c: &mut Compressor<3>,
) -> impl FnMut(&TableFilter) -> haptic::policy::Result<BeliefFeatures<3>> + '_ {
    move |f| f.compress_with(c)
}

/// What every phase of the study uses: the arguments, the task, and the episode settings.
struct Setup {
    args: Args,
    task: TableTask,
    config: EpisodeConfig,
    compress: CompressConfig,
    speed: SpeedLaw<3>,
}

/// The arguments, shrunk by `--quick`, and checked.
fn parse_args() -> Result<Args, Box<dyn StdError>> {
    let mut args = Args::parse();
    if args.quick {
        args.uniform_runs = args.uniform_runs.min(6);
        args.runs = args.runs.min(3);
        args.demos = args.demos.min(2);
        args.particles = args.particles.min(500);
        args.max_steps = args.max_steps.min(200);
    }
    if args.uniform_runs < 2 || args.runs < 2 {
        return Err("--uniform-runs and --runs must be at least 2 (for the variances)".into());
    }
    Ok(args)
}

/// The arguments, the output folder, the task and the episode settings.
fn setup() -> Result<Setup, Box<dyn StdError>> {
    let args = parse_args()?;
    std::fs::create_dir_all(&args.out)?;
    let standard = TableTask::standard();
    let task = TableTask::new(
        standard.room(),
        standard.table(),
        standard.block(),
        standard.start_region(),
        args.beta,
        standard.goal_radius(),
    )?;
    let config = EpisodeConfig {
        particles: args.particles,
        max_steps: args.max_steps,
        ..EpisodeConfig::default()
    };
    config.validate()?;
    let compress = CompressConfig::default();
    let speed = SpeedLaw::new(task.goal(), GAIN, MIN_STEP, MAX_STEP)?;
    Ok(Setup {
        args,
        task,
        config,
        compress,
        speed,
    })
}

/// The information-gain map (eq. 3.9) over the room at 1 cm: the coastal planner's cost
/// and the risk factor's measure.
fn gain_map(task: &TableTask) -> Result<InformationGainMap<3>, Box<dyn StdError>> {
    // Cells are centred on whole centimetres, so that the table's and the block's faces, edges
    // and corners run through cell centres, where a touch senses them fully.
    let half = Vector3::repeat(0.005);
    let room = task.room();
    let cells = haptic::core::sensing::AxisBox::new(room.min() - half, room.max() + half)?;
    Ok(InformationGainMap::new(task.sensor(), cells, 0.01)?)
}

/// Demonstrations: every teacher searches `demos` times, search `j` from the starting area
/// `j mod 4` of section 3.3 (in front of the table, over its left end, over its right end, on
/// its top).
fn demonstrate(
    s: &Setup,
    teachers: &[Teacher],
    bar: &ProgressBar,
) -> Result<Vec<Demonstration>, Box<dyn StdError>> {
    let jobs: Vec<(usize, usize)> = (0..teachers.len())
        .flat_map(|i| (0..s.args.demos).map(move |j| (i, j)))
        .collect();
    let demos = jobs
        .par_iter()
        .map(|&(i, j)| -> Result<Demonstration, haptic::policy::Error> {
            let mut rng = ChaCha8Rng::seed_from_u64(seed_of(s.args.seed, &[2, i as u64, j as u64]));
            // Search j from the starting area j mod 4 of section 3.3.
            let start = Start::demonstration(&s.task, j % 4, &mut rng)?;
            let mut compressor = Compressor::new(s.compress)?;
            let mut teacher = teachers[i].clone();
            let episode = teacher.demonstrate(
                &s.task,
                &start,
                &mut features(&mut compressor),
                &s.config,
                &mut rng,
            )?;
            bar.inc(1);
            Ok(Demonstration {
                teacher: i,
                style: teacher.style(),
                start,
                episode,
            })
        })
        .collect::<Result<_, _>>()?;
    Ok(demos)
}

/// The tuples learned from, with how many were recorded and the stride that kept them.
fn learning_tuples(demos: &[Demonstration]) -> (usize, usize, Vec<(Vector3, BeliefFeatures<3>)>) {
    // A demonstration is a search that found the block (as every one of the thesis's 150
    // human searches did); the teachers' searches that ran out of time are not learned from.
    let recorded: Vec<(Vector3, BeliefFeatures<3>)> = demos
        .iter()
        .filter(|d| d.episode.reached)
        .flat_map(Demonstration::tuples)
        .collect();
    // Every k-th tuple, for about as many as the thesis's 20,000 (section 3.5.1).
    let stride = recorded.len().div_ceil(TUPLES).max(1);
    let tuples = recorded.iter().step_by(stride).copied().collect();
    (recorded.len(), stride, tuples)
}

/// The GMM policy (eq. 3.7), its size chosen by BIC.
fn fit_gmm(
    s: &Setup,
    tuples: &[(Vector3, BeliefFeatures<3>)],
) -> Result<(GmmPolicy<3>, BicReport), Box<dyn StdError>> {
    let em = EmConfig {
        max_iterations: 200,
        tolerance: 1e-5,
        ..EmConfig::default()
    };
    // The sizes that the data can support: fewer free parameters than tuples (a small
    // study, `--quick`, has few).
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
            .ok_or("too few demonstration tuples to fit a mixture")?;
        candidates = vec![most.div_ceil(2), most];
        candidates.dedup();
    }
    Ok(GmmPolicy::fit_bracketed(
        tuples,
        None,
        &candidates,
        &em,
        BIC_RESTARTS,
        s.speed,
        &mut ChaCha8Rng::seed_from_u64(seed_of(s.args.seed, &[3])),
    )?)
}

/// The comparison: every policy from the same starts (uniform, then #1-#4), each built fresh
/// for its run by `make`.
fn compare<F>(
    s: &Setup,
    n_runs: usize,
    make: &F,
    bar: &ProgressBar,
) -> Result<Vec<Run>, Box<dyn StdError>>
where
    F: Fn(usize) -> Result<Box<dyn Policy<3>>, haptic::policy::Error> + Sync,
{
    let mut jobs = Vec::with_capacity(n_runs);
    for (e, _) in EXPERIMENTS.iter().enumerate() {
        let n = if e == 0 {
            s.args.uniform_runs
        } else {
            s.args.runs
        };
        for r in 0..n {
            for p in 0..POLICIES.len() {
                jobs.push((e, r, p));
            }
        }
    }
    let runs = jobs
        .par_iter()
        .map(|&(e, r, p)| -> Result<Run, haptic::policy::Error> {
            let start = if e == 0 {
                Start::uniform(
                    &s.task,
                    &mut ChaCha8Rng::seed_from_u64(seed_of(s.args.seed, &[4, r as u64])),
                )
            } else {
                Start::experiment(&s.task, e)?
            };
            let mut rng =
                ChaCha8Rng::seed_from_u64(seed_of(s.args.seed, &[5, e as u64, r as u64, p as u64]));
            let mut policy = make(p)?;
            let mut compressor = Compressor::new(s.compress)?;
            let episode = run_episode(
                &s.task,
                &start,
                &mut policy,
                &mut features(&mut compressor),
                &s.config,
                &mut rng,
            )?;
            bar.inc(1);
            Ok(Run {
                experiment: e,
                policy: p,
                index: r,
                start,
                episode,
            })
        })
        .collect::<Result<_, _>>()?;
    Ok(runs)
}

/// The line on the demonstrations and the tuples kept of them.
fn print_demonstrations(
    demos: &[Demonstration],
    teachers: usize,
    recorded: usize,
    stride: usize,
    tuples: usize,
) {
    let found: Vec<&Episode> = demos
        .iter()
        .map(|d| &d.episode)
        .filter(|e| e.reached)
        .collect();
    println!(
        "demonstrations: {} searches by {} synthetic teachers, {} reached the block (a mean \
         path of {:.2} m); {} tuples recorded in those, every {stride} kept: {}",
        demos.len(),
        teachers,
        found.len(),
        found.iter().map(|e| e.distance).sum::<f64>() / found.len().max(1) as f64,
        recorded,
        tuples
    );
}

fn main() -> Result<(), Box<dyn StdError>> {
    let started = Instant::now();
    let s = setup()?;
    let t = Instant::now();
    let map = gain_map(&s.task)?;
    let map_time = t.elapsed();
    let speed = s.speed;

    // Demonstrations: 15 synthetic teachers, `demos` searches each, from uniform starts.
    let teachers = Teacher::panel(
        &s.task,
        &mut ChaCha8Rng::seed_from_u64(seed_of(s.args.seed, &[1])),
    );
    let n_runs = POLICIES.len() * (s.args.uniform_runs + 4 * s.args.runs);
    let bar = progress((teachers.len() * s.args.demos + n_runs) as u64)?;
    bar.set_message("demonstrations");
    let t = Instant::now();
    let demos = demonstrate(&s, &teachers, &bar)?;
    let demo_time = t.elapsed();
    let (recorded, stride, tuples) = learning_tuples(&demos);

    bar.set_message("fitting the GMM");
    let t = Instant::now();
    let (gmm, bic) = fit_gmm(&s, &tuples)?;
    let fit_time = t.elapsed();
    gmm.gmm().save(s.args.out.join("gmm_policy.json"))?;
    let entropies: Vec<f64> = tuples.iter().map(|t| t.1.entropy).collect();
    let threshold = quantile(&entropies, 0.25);
    let coastal = Coastal::new(&map, speed, LAMBDA.0, LAMBDA.1)?;
    // A policy of the study, built fresh for every run.
    let make = |p: usize| -> Result<Box<dyn Policy<3>>, haptic::policy::Error> {
        Ok(match p {
            0 => Box::new(Greedy::new(speed)),
            1 => Box::new(gmm.clone()),
            2 => Box::new(Hybrid::new(gmm.clone(), Greedy::new(speed), threshold)?),
            _ => Box::new(coastal.clone()),
        })
    };

    bar.set_message("policy searches");
    let t = Instant::now();
    let runs = compare(&s, n_runs, &make, &bar)?;
    let run_time = t.elapsed();
    bar.finish_and_clear();

    print_demonstrations(&demos, teachers.len(), recorded, stride, tuples.len());
    let (args, task) = (&s.args, &s.task);
    let budget = args.max_steps as f64 * MAX_STEP;
    let results = Results::new(&runs, &demos, &map, budget)?;
    results.print(args, &tuples, &bic, gmm.gmm().len(), threshold);
    let pictures = [
        draw_trajectories(&args.out, task, &runs)?,
        draw_field(&args.out, task, &mut gmm.clone(), &entropies)?,
        draw_gain(&args.out, task, &map)?,
    ];
    println!(
        "\ntimes: information-gain map {:.1} s, {} demonstrations {:.1} s, GMM fit {:.1} s, \
         {} policy searches {:.1} s, total {:.1} s",
        map_time.as_secs_f64(),
        demos.len(),
        demo_time.as_secs_f64(),
        fit_time.as_secs_f64(),
        runs.len(),
        run_time.as_secs_f64(),
        started.elapsed().as_secs_f64()
    );
    for p in &pictures {
        println!("wrote {}", p.display());
    }
    if args.json {
        println!("{}", results.json());
    }
    Ok(())
}

/// The `q` quantile of finite values (nearest rank).
fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// An ANOVA result as `p (F)`, or `n/a` where the test is undefined.
fn cell(a: &Option<Anova>) -> String {
    match a {
        Some(a) => format!("{:.2e} ({:.1})", a.p, a.f),
        None => "n/a".into(),
    }
}

/// The study's numbers.
struct Results {
    /// `[experiment][policy]`: the distances and how many runs reached the goal.
    distances: Vec<Vec<Vec<f64>>>,
    reached: Vec<Vec<usize>>,
    /// Per experiment: the ANOVA over the three methods, and between each pair.
    /// (`None` where the test is undefined: every distance the same.)
    anova: Vec<Option<Anova>>,
    pairs: Vec<Vec<(usize, usize, Option<Anova>)>>,
    /// Fraction of risk-prone trajectories per policy (uniform starts), then the teachers.
    risk_prone: Vec<f64>,
    teachers_risk_prone: f64,
    /// The teachers' searches: how many found the block, how many there were, their mean
    /// distance (censored at the budget, as the policies'), and the share of their readings
    /// after which the truth lay in the belief's 95 % highest-probability region.
    teachers: (usize, usize, f64),
    calibration: f64,
}

impl Results {
    /// The numbers of the runs. A search that has not found the block within the step budget
    /// counts with `budget`, the distance the budget allows at full speed (a censored
    /// distance: stopping early against a wall is no shorter a failure than wandering).
    fn new(
        runs: &[Run],
        demos: &[Demonstration],
        map: &InformationGainMap<3>,
        budget: f64,
    ) -> Result<Self, Box<dyn StdError>> {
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
        // Risk (table 3.1): the uniform-start searches of every policy and the teachers' searches,
        // on one scale.
        let gain = |p: &Point3| map.gain_at(p).unwrap_or(0.0);
        let mut gains = Vec::new();
        let mut owner = Vec::new();
        for r in runs.iter().filter(|r| r.experiment == 0) {
            gains.push(mean_path_gain(&r.episode.path, gain)?);
            owner.push(r.policy);
        }
        for e in demos.iter().map(|d| &d.episode) {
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
        let episodes: Vec<&Episode> = demos.iter().map(|d| &d.episode).collect();
        let censored = |e: &Episode| if e.reached { e.distance } else { budget };
        let teachers = (
            episodes.iter().filter(|e| e.reached).count(),
            episodes.len(),
            episodes.iter().map(|e| censored(e)).sum::<f64>() / episodes.len().max(1) as f64,
        );
        let readings: usize = episodes.iter().map(|e| e.steps + 1).sum();
        let inside: usize = episodes.iter().map(|e| e.calibrated).sum();
        Ok(Results {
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

    fn summary(&self, e: usize, p: usize) -> Summary {
        Summary::of(&self.distances[e][p]).unwrap_or(Summary {
            mean: f64::NAN,
            var: f64::NAN,
            runs: 0,
        })
    }

    fn print(
        &self,
        args: &Args,
        tuples: &[(Vector3, BeliefFeatures<3>)],
        bic: &BicReport,
        k: usize,
        threshold: f64,
    ) {
        let edge = match bic.at_edge {
            None => "",
            Some(CandidateEdge::Largest) => ", the largest the data supports",
            Some(CandidateEdge::Smallest) => ", the smallest",
            Some(_) => ", the only candidate",
        };
        println!(
            "table_search: seed {}, {} particles, sensing range {}/m, {} demonstration tuples; \
             BIC over K = {:?} chose {}{edge} ({k} components left); hybrid switches below \
             {threshold:.2} nats",
            args.seed,
            args.particles,
            args.beta,
            tuples.len(),
            bic.scores.iter().map(|b| b.0).collect::<Vec<_>>(),
            bic.chosen,
        );
        println!(
            "\nTable 3.2: mean distance to the goal in metres (variance), [runs that reached it]; \
             a run that did not counts as {:.1} m",
            args.max_steps as f64 * MAX_STEP
        );
        print!("{:<10}", "experiment");
        for p in POLICIES {
            print!("{p:>22}");
        }
        println!();
        for (e, name) in EXPERIMENTS.iter().enumerate() {
            let label = if e == 0 {
                name.to_string()
            } else {
                format!("#{name}")
            };
            print!("{label:<10}");
            let best = (0..POLICIES.len())
                .min_by(|&a, &b| self.summary(e, a).mean.total_cmp(&self.summary(e, b).mean))
                .unwrap_or(0);
            for p in 0..POLICIES.len() {
                let s = self.summary(e, p);
                let cell = format!(
                    "{}{:.2} ({:.2}) [{}/{}]",
                    if p == best { "*" } else { "" },
                    s.mean,
                    s.var,
                    self.reached[e][p],
                    s.runs
                );
                print!("{cell:>22}");
            }
            println!();
        }
        println!("(* the shortest mean distance)");
        println!(
            "\nTable 3.3: one-way ANOVA of the distance, greedy vs GMM vs coastal: p-value (F)"
        );
        for (e, name) in EXPERIMENTS.iter().enumerate() {
            println!("{name:<10}{:>18}", cell(&self.anova[e]));
        }
        println!("\nTable 3.4: ANOVA between pairs: p-value (F)");
        print!("{:<10}", "");
        for (a, b, _) in &self.pairs[0] {
            print!("{:>24}", format!("{} vs {}", POLICIES[*a], POLICIES[*b]));
        }
        println!();
        for (e, name) in EXPERIMENTS.iter().enumerate() {
            print!("{name:<10}");
            for (_, _, a) in &self.pairs[e] {
                print!("{:>24}", cell(a));
            }
            println!();
        }
        self.print_risk_and_teachers();
    }

    /// Table 3.1, and the teachers' searches with the belief's calibration over them.
    fn print_risk_and_teachers(&self) {
        println!("\nTable 3.1: risk-prone searches (risk factor above 0.5), uniform starts");
        for (p, name) in POLICIES.iter().enumerate() {
            println!("{name:<10}{:>6.0} %", 100.0 * self.risk_prone[p]);
        }
        println!(
            "{:<10}{:>6.0} %",
            "teachers",
            100.0 * self.teachers_risk_prone
        );
        let (found, runs, mean) = self.teachers;
        println!(
            "\nTeachers: {found} of {runs} searches found the block, {mean:.2} m on average (a \
             failure counts at the budget); the truth was inside the belief's 95 % region after \
             {:.1} % of their readings",
            100.0 * self.calibration
        );
    }

    /// The results as one JSON object.
    fn json(&self) -> serde_json::Value {
        let mut experiments = serde_json::Map::new();
        let mut anova = serde_json::Map::new();
        for (e, name) in EXPERIMENTS.iter().enumerate() {
            let mut row = serde_json::Map::new();
            for (p, policy) in POLICIES.iter().enumerate() {
                let s = self.summary(e, p);
                row.insert(
                    policy.to_string(),
                    serde_json::json!({"mean_m": s.mean, "var": s.var, "runs": s.runs,
                        "reached": self.reached[e][p]}),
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
        let (found, runs, mean) = self.teachers;
        serde_json::json!({"experiments": experiments, "anova": anova, "risk_prone": risk,
            "teachers": {"found": found, "runs": runs, "mean_m": mean},
            "calibration": self.calibration})
    }
}

/// Each policy's colour (the same in every picture).
const COLOURS: [RGBColor; 4] = [
    RGBColor(235, 70, 60),
    RGBColor(80, 150, 255),
    RGBColor(90, 210, 110),
    RGBColor(250, 160, 40),
];
const TRUTH: Mark = Mark::Circle(WHITE);
const BELIEVED: Mark = Mark::Triangle(RGBColor(120, 220, 255));
const GOAL: Mark = Mark::Square(RGBColor(255, 230, 60));
const TABLE: Mark = Mark::Outline(RGBColor(160, 160, 170));

/// The table and the block from above.
fn draw_table(f: &Figure<'_>, panel: &Panel, task: &TableTask) -> Result<(), Box<dyn StdError>> {
    let (t, b) = (task.table(), task.block());
    let Mark::Outline(c) = TABLE else {
        unreachable!()
    };
    panel.outline(f, (t.min().x, t.min().y), (t.max().x, t.max().y), c)?;
    panel.mark(f, (task.goal().x, task.goal().y), GOAL, 5)?;
    let _ = b;
    Ok(())
}

/// `trajectories.png`: every policy's searches from above, for the uniform start (the first
/// eight runs) and each set initialisation (the first three).
fn draw_trajectories(
    out: &Path,
    task: &TableTask,
    runs: &[Run],
) -> Result<PathBuf, Box<dyn StdError>> {
    let path = out.join("trajectories.png");
    let room = task.room();
    let grid = PanelGrid::new(
        (POLICIES.len(), EXPERIMENTS.len()),
        250,
        ((room.min().x, room.max().x), (room.min().y, room.max().y)),
        (90, 96),
    );
    let size = grid.size();
    let f = Figure::new(
        &path,
        size,
        "Table search: the hand's true paths, seen from above",
        "rows: policies; columns: uniform starts (8 runs) and initialisations 1-4 (3 runs each)",
    )?;
    for (p, policy) in POLICIES.iter().enumerate() {
        for (e, name) in EXPERIMENTS.iter().enumerate() {
            let panel = grid.panel(p, e);
            draw_table(&f, &panel, task)?;
            let shown = if e == 0 { 8 } else { 3 };
            for r in runs
                .iter()
                .filter(|r| r.policy == p && r.experiment == e && r.index < shown)
            {
                let pts: Vec<(f64, f64)> = r.episode.path.iter().map(|q| (q.x, q.y)).collect();
                panel.line(&f, &pts, COLOURS[p], 1)?;
                let b = r.start.believed(task);
                if e > 0 {
                    panel.mark(&f, (b.x, b.y), BELIEVED, 6)?;
                }
                panel.mark(&f, (r.start.truth.x, r.start.truth.y), TRUTH, 5)?;
            }
            let title = if e == 0 {
                format!("{policy}, uniform")
            } else {
                format!("{policy}, #{name}")
            };
            panel.frame(&f, &title, "x (cm)", "y (cm)", 0.5)?;
        }
    }
    f.legend(
        grid.legend_at(),
        &[
            (Mark::Line(COLOURS[0]), "greedy"),
            (Mark::Line(COLOURS[1]), "GMM"),
            (Mark::Line(COLOURS[2]), "hybrid"),
            (Mark::Line(COLOURS[3]), "coastal"),
            (TRUTH, "true start"),
            (BELIEVED, "believed start"),
            (GOAL, "goal block"),
            (TABLE, "table top"),
        ],
    )?;
    f.finish()?;
    Ok(path)
}

/// `gmm_field.png`: the learned policy's three most likely directions on the table top
/// (figure 3.12), at a high and a low entropy.
fn draw_field(
    out: &Path,
    task: &TableTask,
    gmm: &mut GmmPolicy<3>,
    entropies: &[f64],
) -> Result<PathBuf, Box<dyn StdError>> {
    let path = out.join("gmm_field.png");
    let t = task.table();
    let margin = 0.15;
    let (xr, yr) = (
        (t.min().x - margin, t.max().x + margin),
        (t.min().y - margin, t.max().y + margin),
    );
    let (w, gap, left, top) = (520, 110, 90, 110);
    let probe = Panel::new((0, 0), w, xr, yr);
    let h = probe.size.1;
    let bar_x = left + 2 * (w + gap) - gap + 40;
    let size = ((bar_x + 150) as u32, (top + h + 120) as u32);
    let levels = [
        ("high", quantile(entropies, 0.9)),
        ("low", quantile(entropies, 0.1)),
    ];
    let f = Figure::new(
        &path,
        size,
        "The learned GMM policy on the table top (believed position at the surface)",
        "arrows: the three most likely directions of the conditional mixture, coloured by weight",
    )?;
    for (k, (name, u)) in levels.iter().enumerate() {
        let panel = Panel::new((left + k as i32 * (w + gap), top), w, xr, yr);
        draw_table(&f, &panel, task)?;
        draw_field_arrows(&f, &panel, task, gmm, *u, (xr, yr))?;
        panel.frame(
            &f,
            &format!("{name} uncertainty: U = {u:.1} nats"),
            "x (cm)",
            "y (cm)",
            0.5,
        )?;
    }
    f.colour_bar((bar_x, top), h, (0.0, 1.0), 5, "mode weight")?;
    f.legend(
        (left, top + h + 70),
        &[
            (
                Mark::Arrow(support::colour(0.8)),
                "direction (length: weight)",
            ),
            (GOAL, "goal block"),
            (TABLE, "table top"),
        ],
    )?;
    f.finish()?;
    Ok(path)
}

/// The arrows of `draw_field` on one panel: the policy's three most likely directions at
/// entropy `u`, every 10 cm over `(xr, yr)`, at the table top where over it.
fn draw_field_arrows(
    f: &Figure<'_>,
    panel: &Panel,
    task: &TableTask,
    gmm: &mut GmmPolicy<3>,
    u: f64,
    (xr, yr): ((f64, f64), (f64, f64)),
) -> Result<(), Box<dyn StdError>> {
    let t = task.table();
    let step = 0.1;
    let nx = ((xr.1 - xr.0) / step) as usize;
    let ny = ((yr.1 - yr.0) / step) as usize;
    for j in 0..=ny {
        for i in 0..=nx {
            let (x, y) = (xr.0 + i as f64 * step, yr.0 + j as f64 * step);
            let on = t.min().x <= x && x <= t.max().x && t.min().y <= y && y <= t.max().y;
            let z = if on {
                t.max().z + 0.005
            } else {
                t.max().z + 0.1
            };
            let belief = BeliefFeatures {
                map: Point3::new(x, y, z),
                entropy: u,
            };
            for (dir, weight) in gmm.modes(&belief, 3)? {
                panel.arrow(
                    f,
                    (x, y),
                    (dir.x, dir.y),
                    8.0 + 24.0 * weight.sqrt() * (dir.x.hypot(dir.y) / dir.norm().max(1e-12)),
                    support::colour(weight),
                )?;
            }
        }
    }
    Ok(())
}

/// `information_gain.png`: the information-gain map of eq. 3.9 (figure 3.6), from above (the
/// largest gain over the height) and from the side (over the depth).
fn draw_gain(
    out: &Path,
    task: &TableTask,
    map: &InformationGainMap<3>,
) -> Result<PathBuf, Box<dyn StdError>> {
    let path = out.join("information_gain.png");
    let frame = map.frame();
    let g = frame.grid();
    let (nx, ny, nz) = (g.width(), g.height(), g.depth());
    let values = map.values();
    let max = map.max_gain().max(1e-12);
    let mut top_view = vec![0.0f64; nx * ny];
    let mut side_view = vec![0.0f64; nx * nz];
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let v = values[x + nx * (y + ny * z)];
                top_view[x + nx * y] = top_view[x + nx * y].max(v);
                side_view[x + nx * z] = side_view[x + nx * z].max(v);
            }
        }
    }
    let room = task.room();
    let t = task.table();
    let (w, gap, left, top) = (560, 110, 90, 110);
    let xr = (room.min().x, room.max().x);
    let above = Panel::new((left, top), w, xr, (room.min().y, room.max().y));
    let side = Panel::new((left + w + gap, top), w, xr, (room.min().z, room.max().z));
    let h = above.size.1.max(side.size.1);
    let bar_x = left + 2 * w + gap + 40;
    let size = ((bar_x + 150) as u32, (top + h + 120) as u32);
    let f = Figure::new(
        &path,
        size,
        "Information gain of a touch (eq. 3.9), uniform prior over the room",
        &format!(
            "1 cm cells, the largest gain along the hidden axis; a table corner {:.3}, an edge \
             {:.3}, the top {:.3}, the air {:.4} nats",
            map.gain_at(&t.max())?,
            map.gain_at(&Point3::new(
                0.5 * (t.min().x + t.max().x),
                t.max().y,
                t.max().z
            ))?,
            map.gain_at(&Point3::new(1.0, 0.9, t.max().z))?,
            map.gain_at(&Point3::new(0.2, 0.2, 1.3))?,
        ),
    )?;
    let o = frame.origin();
    let c = frame.cell_size();
    let cell = |v: f64, lo: f64, n: usize| (((v - lo) / c).floor().max(0.0) as usize).min(n - 1);
    above.heat(&f, (nx, ny), |x, y| {
        top_view[cell(x, o.x, nx) + nx * cell(y, o.y, ny)] / max
    })?;
    side.heat(&f, (nx, nz), |x, z| {
        side_view[cell(x, o.x, nx) + nx * cell(z, o.z, nz)] / max
    })?;
    above.frame(&f, "from above (max over height)", "x (cm)", "y (cm)", 0.5)?;
    side.frame(
        &f,
        "from the side (max over depth)",
        "x (cm)",
        "z (cm)",
        0.5,
    )?;
    f.colour_bar(
        (bar_x, top),
        h,
        (0.0, map.max_gain()),
        5,
        "information gain (nats)",
    )?;
    f.finish()?;
    Ok(path)
}
