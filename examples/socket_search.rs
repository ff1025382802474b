//! The socket-search study: reinforcement learning in belief space. A critic learned from the
//! demonstrations alone re-weights the Gaussian mixture policy's EM (Q-EM), and the result is
//! compared with the plain GMM policy and Greedy on a blindfolded search for a power socket, in
//! 3D.
//!
//! A plug starts in the air in front of a wall, uncertain of where it is, and must find a socket
//! on the wall by touch (binary contact features: contact, and edges, sides or the socket's
//! ring in the four directions of the wall's plane). A point-mass filter tracks its belief,
//! compressed to the most likely position (in the socket's frame) and the entropy. Ten
//! synthetic teachers (scripted searchers, not people) give 15 searches each; a GMM policy is
//! fitted to them by EM with BIC, a value function of the compressed belief is learned from
//! them by fitted policy evaluation with locally weighted regression, and the GMM's EM is
//! re-weighted by the critic's temporal-difference errors (Q-EM). The run prints the
//! experiments of the comparison: three starts, two starts whose believed and true positions
//! are far apart, a grid of 150 starts (with the teachers' own searches), policies learned
//! from the two worst teachers alone, Q-Greedy (Q-EM on the searches of a noisy greedy
//! explorer), and a socket moved to a new place on the wall; with Welch's t-tests and ANOVA.
//!
//! ```text
//! cargo run --release --example socket_search              # the full study (a few minutes)
//! cargo run --release --example socket_search -- --quick   # a small version
//! cargo run --release --example socket_search -- --json    # last stdout line: the results as JSON
//! ```
//!
//! Outputs (in `--out`, default `out/socket_search`): `value_function.png` (the critic over
//! belief space), `trajectories.png` (each policy's paths seen from the front, per start),
//! `first_contact.png` (where each policy first touches the wall), and `gmm_policy.json` and
//! `qem_policy.json` (the GMM and Q-EM mixtures learned from all demonstrations, for
//! `haptic_policy::gmm::Gmm::load`). The results of the default run, and
//! what they show, are in `docs/policies.md`.

use std::error::Error as StdError;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use clap::Parser;
use haptic::policy::control::GmmPolicy;
use haptic::policy::critic::{ActorCritic, ActorCriticFit, FittedPolicyEvaluation};
use haptic::policy::gmm::{BicReport, CandidateEdge, EmConfig, free_parameters};
use haptic::policy::{Greedy, Noisy, Policy, SpeedLaw};
use haptic::prelude::*;
use haptic::sim::socket::teacher::SocketTeacher;
use haptic::sim::socket::{
    Experience, SocketConfig, SocketEpisode, SocketStart, SocketTask, run_socket_episode,
};
use haptic::sim::study::{Summary, one_way_anova, welch_t_test};
use indicatif::ProgressBar;
use plotters::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

mod support;
use support::figure::{Figure, Mark, Panel, PanelGrid};
use support::study::{progress, seed_of};

/// Compare Q-EM with the GMM policy and Greedy on the socket search.
#[derive(Parser, Debug)]
#[command(name = "socket_search")]
struct Args {
    /// Seed of everything: teachers, starts, filters, policies.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Runs per policy and start in experiments 1 and 2, the worst-teacher comparison and the
    /// generalisation test.
    #[arg(long, default_value_t = 25)]
    runs: usize,
    /// Demonstrations per teacher (the panel has 10 teachers; the thesis's 15 each).
    #[arg(long, default_value_t = 15)]
    demos: usize,
    /// Searches of the noisy greedy explorer that Q-Greedy learns from.
    #[arg(long, default_value_t = 150)]
    explore: usize,
    /// Evaluation-improvement rounds of the actor-critic (1: the thesis's single update).
    #[arg(long, default_value_t = 1)]
    rounds: usize,
    /// Largest number of control steps of a search (one that has not found the socket by then
    /// counts at the longest path it could have taken).
    #[arg(long, default_value_t = 300)]
    max_steps: usize,
    /// A small study (few runs, a coarse start grid, few demonstrations), for a quick look.
    #[arg(long)]
    quick: bool,
    /// Print the results as one JSON object on the last line of stdout.
    #[arg(long)]
    json: bool,
    /// Output folder for the pictures and the Q-EM mixture.
    #[arg(long, default_value = "out/socket_search")]
    out: PathBuf,
}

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
/// Where the generalisation test moves the socket: its centre's `(y, z)` on the wall, the
/// upper right.
const MOVED_SOCKET: (f64, f64) = (0.35, 0.15);
/// The start grid of experiment 3 (x, y, z): the thesis's 150 starts.
const GRID: (usize, usize, usize) = (3, 10, 5);

/// The learned policies, in the order of the tables.
const POLICIES: [&str; 3] = ["greedy", "gmm", "qem"];

/// One search of the comparison.
struct Run {
    /// The experiment's start name (`center`, ..., `grid`, or a generalisation start).
    group: &'static str,
    /// Whether it ran on the moved socket.
    moved: bool,
    /// Index into the policies of the study (see `Policies`).
    policy: usize,
    start: SocketStart,
    episode: SocketEpisode,
}

/// The policies a search can run: Greedy (0), then the mixtures (1, 2, ...).
struct Policies {
    speed: SpeedLaw<3>,
    mixtures: Vec<GmmPolicy<3>>,
}

impl Policies {
    fn make(&self, p: usize) -> Box<dyn Policy<3>> {
        if p == 0 {
            Box::new(Greedy::new(self.speed))
        } else {
            Box::new(self.mixtures[p - 1].clone())
        }
    }

    fn add(&mut self, policy: GmmPolicy<3>) -> usize {
        self.mixtures.push(policy);
        self.mixtures.len()
    }
}

/// A GMM policy and its Q-EM improvement learned from one body of experience.
struct Learned {
    gmm: GmmPolicy<3>,
    /// BIC's report: the candidates fitted and the size chosen.
    bic: BicReport,
    qem: GmmPolicy<3>,
    fit: ActorCriticFit,
    steps: usize,
}

/// Fits the GMM policy by EM with BIC (section 4.5.1) and improves it by the actor-critic
/// (sections 4.5.2-4.5.3), on the same experience.
fn learn(
    experience: &Experience,
    speed: SpeedLaw<3>,
    rounds: usize,
    seed: u64,
) -> Result<Learned, Box<dyn StdError>> {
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
            .ok_or("too few demonstration steps to fit a mixture")?;
        candidates = vec![most.div_ceil(2), most];
        candidates.dedup();
    }
    let (gmm, bic) = GmmPolicy::fit_bracketed(
        &experience.tuples(),
        None,
        &candidates,
        &em,
        BIC_RESTARTS,
        speed,
        &mut ChaCha8Rng::seed_from_u64(seed),
    )?;
    let evaluation = FittedPolicyEvaluation::new(GAMMA, 1e-3, 5000, &BANDWIDTHS, NEIGHBOURS)?;
    let critic = ActorCritic::new(evaluation, em, rounds, &[0, 1, 2], &[3, 4, 5, 6], MAX_RATIO)?;
    let fit = critic.improve(&experience.transitions()?, experience.samples()?, gmm.gmm())?;
    let qem = GmmPolicy::new(fit.policy.clone(), speed, gmm.config())?;
    Ok(Learned {
        gmm,
        bic,
        qem,
        fit,
        steps: n,
    })
}

/// The distance a search is scored by: its path to the socket, or the longest path the step
/// budget allows if it did not find it (censored).
fn score(e: &SocketEpisode, budget: f64) -> f64 {
    if e.reached { e.distance } else { budget }
}

/// What every phase of the study uses: the arguments, the tasks and the episode settings.
struct Setup {
    args: Args,
    task: SocketTask,
    /// The task with the socket moved (the generalisation test).
    moved: SocketTask,
    config: SocketConfig,
    /// The censored distance of a search that did not find the socket.
    budget: f64,
    speed: SpeedLaw<3>,
    /// The start grid of experiment 3.
    grid_starts: Vec<SocketStart>,
}

/// The arguments (shrunk by `--quick`), the output folder, the tasks and the settings.
fn setup() -> Result<Setup, Box<dyn StdError>> {
    let mut args = Args::parse();
    let mut grid = GRID;
    if args.quick {
        args.runs = args.runs.min(3);
        args.demos = args.demos.min(3);
        args.explore = args.explore.min(12);
        args.max_steps = args.max_steps.min(200);
        grid = (1, 3, 2);
    }
    if args.runs < 2 || args.demos < 2 || args.explore < 2 {
        return Err("--runs, --demos and --explore must be at least 2".into());
    }
    std::fs::create_dir_all(&args.out)?;
    let task = SocketTask::standard()?;
    let moved = task.with_socket_at(MOVED_SOCKET.0, MOVED_SOCKET.1)?;
    let config = SocketConfig {
        max_steps: args.max_steps,
        ..SocketConfig::default()
    };
    config.validate()?;
    let budget = args.max_steps as f64 * MAX_STEP;
    // The goal is the origin of the socket's frame, in which the belief features are given.
    let speed = SpeedLaw::new(Point3::origin(), GAIN, MIN_STEP, MAX_STEP)?;
    let grid_starts = SocketStart::grid(&task, grid.0, grid.1, grid.2);
    Ok(Setup {
        args,
        task,
        moved,
        config,
        budget,
        speed,
        grid_starts,
    })
}

/// A demonstration: the teacher's index, the start and the search.
type Demo = (usize, SocketStart, SocketEpisode);

/// The teachers' searches from the start grid (teacher i takes starts i, i + 10, ...).
fn demonstrate(
    s: &Setup,
    teachers: &[SocketTeacher],
    bar: &ProgressBar,
) -> Result<Vec<Demo>, Box<dyn StdError>> {
    let nt = teachers.len();
    let demo_jobs: Vec<(usize, usize)> = (0..nt)
        .flat_map(|i| (0..s.args.demos).map(move |j| (i, j)))
        .collect();
    let demos = demo_jobs
        .par_iter()
        .map(|&(i, j)| -> Result<Demo, haptic::policy::Error> {
            let start = s.grid_starts[(i + nt * j) % s.grid_starts.len()];
            let mut rng = ChaCha8Rng::seed_from_u64(seed_of(s.args.seed, &[2, i as u64, j as u64]));
            let episode = teachers[i]
                .clone()
                .demonstrate(&s.task, &start, &s.config, &mut rng)?;
            bar.inc(1);
            Ok((i, start, episode))
        })
        .collect::<Result<_, _>>()?;
    Ok(demos)
}

/// The noisy greedy explorer's searches from uniform starts.
fn explore(s: &Setup, bar: &ProgressBar) -> Result<Vec<SocketEpisode>, Box<dyn StdError>> {
    let explored = (0..s.args.explore)
        .into_par_iter()
        .map(|j| -> Result<SocketEpisode, haptic::policy::Error> {
            let mut rng = ChaCha8Rng::seed_from_u64(seed_of(s.args.seed, &[3, j as u64]));
            let start = SocketStart::uniform(&s.task, &mut rng);
            let mut explorer = Noisy::new(Greedy::new(s.speed), EXPLORE_SD)?;
            let e = run_socket_episode(&s.task, &start, &mut explorer, &s.config, &mut rng)?;
            bar.inc(1);
            Ok(e)
        })
        .collect::<Result<_, _>>()?;
    Ok(explored)
}

/// Each teacher's (censored) distances, and the two worst teachers by their mean.
fn rank_teachers(demos: &[Demo], nt: usize, budget: f64) -> (Vec<Vec<f64>>, [usize; 2]) {
    let teacher_scores: Vec<Vec<f64>> = (0..nt)
        .map(|i| {
            demos
                .iter()
                .filter(|d| d.0 == i)
                .map(|d| score(&d.2, budget))
                .collect()
        })
        .collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let mut ranked: Vec<usize> = (0..nt).collect();
    ranked.sort_by(|&a, &b| mean(&teacher_scores[b]).total_cmp(&mean(&teacher_scores[a])));
    let worst = [ranked[0], ranked[1]];
    (teacher_scores, worst)
}

/// The experience of some searches.
fn experience_of(episodes: &mut dyn Iterator<Item = &SocketEpisode>) -> Experience {
    let mut x = Experience::new();
    episodes.for_each(|e| x.add(e));
    x
}

/// The policies learned from each of the two worst teachers alone.
fn learn_worst(
    s: &Setup,
    demos: &[Demo],
    worst: [usize; 2],
) -> Result<Vec<Learned>, Box<dyn StdError>> {
    let mut learned_worst = Vec::new();
    for (k, &w) in worst.iter().enumerate() {
        let x = experience_of(&mut demos.iter().filter(|d| d.0 == w).map(|d| &d.2));
        learned_worst.push(learn(
            &x,
            s.speed,
            s.args.rounds,
            seed_of(s.args.seed, &[5, k as u64]),
        )?);
    }
    Ok(learned_worst)
}

/// The policies of the comparison, and their indices.
struct Compared {
    policies: Policies,
    /// Greedy, the GMM and Q-EM policies learned from all demonstrations.
    ids: [usize; 3],
    /// The GMM and Q-EM policies of each worst teacher.
    worst_ids: Vec<(usize, usize)>,
    q_greedy_id: usize,
}

impl Compared {
    fn new(speed: SpeedLaw<3>, main: &Learned, worst: &[Learned], q_greedy: &Learned) -> Self {
        let mut policies = Policies {
            speed,
            mixtures: Vec::new(),
        };
        let gmm_id = policies.add(main.gmm.clone());
        let qem_id = policies.add(main.qem.clone());
        let worst_ids: Vec<(usize, usize)> = worst
            .iter()
            .map(|l| (policies.add(l.gmm.clone()), policies.add(l.qem.clone())))
            .collect();
        let q_greedy_id = policies.add(q_greedy.qem.clone());
        Compared {
            policies,
            ids: [0, gmm_id, qem_id],
            worst_ids,
            q_greedy_id,
        }
    }
}

/// The named starts of a task.
fn named_starts(t: &SocketTask) -> [(&'static str, SocketStart); 6] {
    [
        ("center", SocketStart::center(t)),
        ("left", SocketStart::left(t)),
        ("right", SocketStart::right(t)),
        ("case1", SocketStart::case1(t)),
        ("case2", SocketStart::case2(t)),
        ("fixed", SocketStart::fixed(t)),
    ]
}

/// A search of the comparison: group, on the moved socket, start, policy, run index.
type Job = (&'static str, bool, SocketStart, usize, usize);

/// The searches of the comparison, in order.
fn comparison_jobs(s: &Setup, c: &Compared) -> Vec<Job> {
    let (ids, worst_ids, q_greedy_id) = (&c.ids, &c.worst_ids, c.q_greedy_id);
    let mut jobs: Vec<Job> = Vec::new();
    for (name, start) in named_starts(&s.task).into_iter().take(5) {
        for r in 0..s.args.runs {
            for &p in ids {
                jobs.push((name, false, start, p, r));
            }
            if name != "case1" && name != "case2" {
                for &(g, q) in worst_ids {
                    jobs.push((name, false, start, g, r));
                    jobs.push((name, false, start, q, r));
                }
                jobs.push((name, false, start, q_greedy_id, r));
            }
        }
    }
    for (r, start) in s.grid_starts.iter().enumerate() {
        for &p in ids.iter().chain([&q_greedy_id]) {
            jobs.push(("grid", false, *start, p, r));
        }
    }
    for (name, start) in named_starts(&s.moved) {
        if matches!(name, "case1" | "case2") {
            continue;
        }
        for r in 0..s.args.runs {
            for &p in ids {
                jobs.push((name, true, start, p, r));
            }
        }
    }
    jobs
}

/// The comparison's searches.
fn compare(
    s: &Setup,
    jobs: &[Job],
    policies: &Policies,
    bar: &ProgressBar,
) -> Result<Vec<Run>, Box<dyn StdError>> {
    let runs = jobs
        .par_iter()
        .map(
            |&(group, on_moved, start, p, r)| -> Result<Run, haptic::policy::Error> {
                let mut rng = ChaCha8Rng::seed_from_u64(seed_of(
                    s.args.seed,
                    &[7, u64::from(on_moved), group_id(group), p as u64, r as u64],
                ));
                let mut policy = policies.make(p);
                let t = if on_moved { &s.moved } else { &s.task };
                let episode = run_socket_episode(t, &start, &mut policy, &s.config, &mut rng)?;
                bar.inc(1);
                Ok(Run {
                    group,
                    moved: on_moved,
                    policy: p,
                    start,
                    episode,
                })
            },
        )
        .collect::<Result<_, _>>()?;
    Ok(runs)
}

/// The line of the times: of the demonstrations and explorer searches, the learning and the
/// comparison (`counts`: demonstrations, explorer searches, policy searches), and in all.
fn print_times(counts: [usize; 3], times: [Duration; 3], started: Instant) {
    println!(
        "\ntimes: {} demonstrations and {} explorer searches {:.1} s, learning (4 GMM fits and \
         actor-critics) {:.1} s, {} policy searches {:.1} s, total {:.1} s",
        counts[0],
        counts[1],
        times[0].as_secs_f64(),
        times[1].as_secs_f64(),
        counts[2],
        times[2].as_secs_f64(),
        started.elapsed().as_secs_f64()
    );
}

fn main() -> Result<(), Box<dyn StdError>> {
    let started = Instant::now();
    let s = setup()?;
    let (args, speed) = (&s.args, s.speed);

    // Demonstrations: the teachers' searches from the start grid, and the noisy greedy
    // explorer's from uniform starts.
    let teachers = SocketTeacher::panel(&mut ChaCha8Rng::seed_from_u64(seed_of(args.seed, &[1])));
    let n_eval = eval_count(args, s.grid_starts.len());
    let bar = progress((teachers.len() * args.demos + args.explore + n_eval) as u64)?;
    bar.set_message("demonstrations");
    let t = Instant::now();
    let demos = demonstrate(&s, &teachers, &bar)?;
    let explored = explore(&s, &bar)?;
    let demo_time = t.elapsed();
    // The teachers ranked by their mean (censored) distance: the two worst learn alone.
    let (teacher_scores, worst) = rank_teachers(&demos, teachers.len(), s.budget);

    // Learning: the GMM and Q-EM policies from all demonstrations, from each of the two
    // worst teachers alone, and from the explorer's searches (Q-Greedy).
    bar.set_message("learning");
    let t = Instant::now();
    let all = experience_of(&mut demos.iter().map(|d| &d.2));
    let main = learn(&all, speed, args.rounds, seed_of(args.seed, &[4]))?;
    let learned_worst = learn_worst(&s, &demos, worst)?;
    let greedy_experience = experience_of(&mut explored.iter());
    let q_greedy = learn(
        &greedy_experience,
        speed,
        args.rounds,
        seed_of(args.seed, &[6]),
    )?;
    let learn_time = t.elapsed();
    main.gmm.gmm().save(args.out.join("gmm_policy.json"))?;
    main.qem.gmm().save(args.out.join("qem_policy.json"))?;
    let compared = Compared::new(speed, &main, &learned_worst, &q_greedy);

    // The comparison.
    bar.set_message("policy searches");
    let t = Instant::now();
    let jobs = comparison_jobs(&s, &compared);
    debug_assert_eq!(jobs.len(), n_eval);
    let runs = compare(&s, &jobs, &compared.policies, &bar)?;
    let run_time = t.elapsed();
    bar.finish_and_clear();

    let teachers_grid: Vec<f64> = demos.iter().map(|d| score(&d.2, s.budget)).collect();
    let study = Study {
        runs: &runs,
        budget: s.budget,
    };
    let results = study.print(&Context {
        teachers: &teachers,
        demos: &demos,
        teacher_scores: &teacher_scores,
        teachers_grid: &teachers_grid,
        worst,
        worst_ids: &compared.worst_ids,
        q_greedy_id: compared.q_greedy_id,
        explored: &explored,
        main: &main,
        learned_worst: &learned_worst,
        q_greedy: &q_greedy,
    })?;
    let pictures = [
        draw_value(&args.out, &all, &main.fit)?,
        draw_trajectories(&args.out, &s.task, &runs)?,
        draw_first_contact(&args.out, &s.task, &runs)?,
    ];
    let counts = [demos.len(), explored.len(), runs.len()];
    print_times(counts, [demo_time, learn_time, run_time], started);
    for p in &pictures {
        println!("wrote {}", p.display());
    }
    if args.json {
        println!("{results}");
    }
    Ok(())
}

/// The start groups of the comparison, for the runs' seeds.
const GROUPS: [&str; 7] = ["center", "left", "right", "case1", "case2", "fixed", "grid"];

fn group_id(g: &str) -> u64 {
    GROUPS.iter().position(|x| *x == g).unwrap_or(GROUPS.len()) as u64
}

/// The number of policy searches of the comparison.
fn eval_count(args: &Args, grid: usize) -> usize {
    // Experiment 1: 3 starts x (3 policies + 4 worst-teacher policies + Q-Greedy);
    // experiment 2: 2 starts x 3 policies; the grid: 4 policies; generalisation: 4 starts x 3.
    args.runs * (3 * 8 + 2 * 3 + 4 * 3) + grid * 4
}

/// What the tables are printed from, besides the runs.
struct Context<'a> {
    teachers: &'a [SocketTeacher],
    demos: &'a [(usize, SocketStart, SocketEpisode)],
    teacher_scores: &'a [Vec<f64>],
    teachers_grid: &'a [f64],
    worst: [usize; 2],
    worst_ids: &'a [(usize, usize)],
    q_greedy_id: usize,
    explored: &'a [SocketEpisode],
    main: &'a Learned,
    learned_worst: &'a [Learned],
    q_greedy: &'a Learned,
}

/// The line on the demonstrations and each teacher's mean distance.
fn print_teachers(c: &Context<'_>) {
    let found = c.demos.iter().filter(|d| d.2.reached).count();
    let steps: usize = c.demos.iter().map(|d| d.2.steps).sum();
    println!(
        "demonstrations: {} searches by {} synthetic teachers from the start grid, {} found \
             the socket; {} steps learned from (all searches); teacher styles: {}",
        c.demos.len(),
        c.teachers.len(),
        found,
        steps,
        c.teachers
            .iter()
            .map(|t| format!("{:?}", t.style()))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!("\nteachers (mean censored distance over their searches, found):");
    for (i, s) in c.teacher_scores.iter().enumerate() {
        let reached = c.demos.iter().filter(|d| d.0 == i && d.2.reached).count();
        println!(
            "  #{:<2} {:<10} {:>6.2} m  {}/{}{}",
            i + 1,
            format!("{:?}", c.teachers[i].style()),
            s.iter().sum::<f64>() / s.len().max(1) as f64,
            reached,
            s.len(),
            if c.worst.contains(&i) {
                "  (a worst teacher)"
            } else {
                ""
            }
        );
    }
}

/// A line per learned policy pair: its experience, its size and its critic's rounds.
fn print_learned(c: &Context<'_>) {
    for (name, l) in [("all demonstrations", c.main)]
        .into_iter()
        .chain(
            c.learned_worst
                .iter()
                .enumerate()
                .map(|(k, l)| (["worst teacher 1", "worst teacher 2"][k], l)),
        )
        .chain([("greedy explorer", c.q_greedy)])
    {
        let rounds: Vec<String> = l
            .fit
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
        println!(
            "learned from {name}: {} steps, BIC over K = {tried:?} chose {}{} ({} components \
             left); critic rounds: {}",
            l.steps,
            l.bic.chosen,
            edge(l.bic.at_edge),
            l.gmm.gmm().len(),
            rounds.join("; ")
        );
    }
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

/// The starts of experiment 1.
const EXPERIMENT_1: [&str; 3] = ["center", "left", "right"];

/// The study's numbers.
struct Study<'a> {
    runs: &'a [Run],
    budget: f64,
}

fn summary_json(s: &Summary, reached: usize) -> serde_json::Value {
    serde_json::json!({"mean_m": s.mean, "var": s.var, "runs": s.runs, "reached": reached})
}

impl Study<'_> {
    /// The scores of a policy's runs in a group (on the standard or the moved socket).
    fn scores(&self, group: &str, moved: bool, policy: usize) -> (Vec<f64>, usize) {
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
    fn pooled(&self, groups: &[&str], moved: bool, policy: usize) -> (Vec<f64>, usize) {
        let mut all = (Vec::new(), 0);
        for g in groups {
            let (v, k) = self.scores(g, moved, policy);
            all.0.extend(v);
            all.1 += k;
        }
        all
    }

    /// Prints one experiment's table (policies as rows) and its tests; returns the JSON
    /// summaries.
    fn table(
        &self,
        title: &str,
        rows: &[(String, Vec<f64>, usize)],
    ) -> Result<serde_json::Map<String, serde_json::Value>, Box<dyn StdError>> {
        println!("\n{title}");
        println!(
            "  {:<12} {:>9} {:>9} {:>9} {:>10}",
            "policy", "mean (m)", "sd (m)", "var", "found"
        );
        let mut json = serde_json::Map::new();
        for (name, v, reached) in rows {
            let s = Summary::of(v)?;
            println!(
                "  {:<12} {:>9.2} {:>9.2} {:>9.3} {:>5}/{:<4}",
                name,
                s.mean,
                s.var.sqrt(),
                s.var,
                reached,
                s.runs
            );
            json.insert(name.clone(), summary_json(&s, *reached));
        }
        Ok(json)
    }

    /// Welch's t-test of two score sets as `p (t)`, or `n/a` where it is undefined.
    fn welch(a: &[f64], b: &[f64]) -> String {
        match welch_t_test(a, b) {
            Ok(w) => format!("p = {:.2e} (t = {:.2})", w.p, w.t),
            Err(_) => "n/a".into(),
        }
    }

    fn print(&self, c: &Context<'_>) -> Result<serde_json::Value, Box<dyn StdError>> {
        print_teachers(c);
        print_learned(c);
        let experiments = self.experiments(c)?;
        let worst_json = self.worst_teachers(c)?;
        let qg_json = self.q_greedy(c)?;
        let gen_json = self.generalisation()?;
        let found = c.demos.iter().filter(|d| d.2.reached).count();
        let runs = c.teachers_grid.len();
        let mean = c.teachers_grid.iter().sum::<f64>() / runs.max(1) as f64;
        Ok(serde_json::json!({
            "experiments": experiments,
            "worst_teachers": worst_json,
            "q_greedy": qg_json,
            "generalisation": gen_json,
            "teachers": {"found": found, "runs": runs, "mean_m": mean},
        }))
    }

    /// Experiments 1 to 3: a table and the tests per start group; returns their JSON.
    fn experiments(
        &self,
        c: &Context<'_>,
    ) -> Result<serde_json::Map<String, serde_json::Value>, Box<dyn StdError>> {
        let mut experiments = serde_json::Map::new();
        let exp = |g: &str, title: &str, with_teachers: bool| -> Result<_, Box<dyn StdError>> {
            let mut rows: Vec<(String, Vec<f64>, usize)> = [0, 1, 2]
                .iter()
                .map(|&p| {
                    let (v, k) = self.scores(g, false, p);
                    (POLICIES[p].to_string(), v, k)
                })
                .collect();
            if with_teachers {
                let k = c.demos.iter().filter(|d| d.2.reached).count();
                rows.push(("teachers".into(), c.teachers_grid.to_vec(), k));
            }
            let json = self.table(title, &rows)?;
            self.tests(&rows);
            Ok(json)
        };
        for (g, title) in [
            (
                "center",
                "experiment 1, center start: distance to the socket's edge",
            ),
            ("left", "experiment 1, left start"),
            ("right", "experiment 1, right start"),
            (
                "case1",
                "experiment 2, case 1 (believed left, truly in front of the socket)",
            ),
            ("case2", "experiment 2, case 2 (believed right, truly left)"),
        ] {
            experiments.insert(g.into(), exp(g, title, false)?.into());
        }
        experiments.insert(
            "grid".into(),
            exp(
                "grid",
                "experiment 3, the start grid (the teachers' searches from the same grid)",
                true,
            )?
            .into(),
        );
        Ok(experiments)
    }

    /// The two worst teachers, pooled over both and the three starts of experiment 1; returns
    /// the table's JSON.
    fn worst_teachers(
        &self,
        c: &Context<'_>,
    ) -> Result<serde_json::Map<String, serde_json::Value>, Box<dyn StdError>> {
        let (mut gw, mut qw) = ((Vec::new(), 0), (Vec::new(), 0));
        for &(g, q) in c.worst_ids {
            let a = self.pooled(&EXPERIMENT_1, false, g);
            gw.0.extend(a.0);
            gw.1 += a.1;
            let b = self.pooled(&EXPERIMENT_1, false, q);
            qw.0.extend(b.0);
            qw.1 += b.1;
        }
        let worst_rows = vec![
            ("gmm_worst".to_string(), gw.0, gw.1),
            ("qem_worst".to_string(), qw.0, qw.1),
        ];
        let worst_json = self.table(
            &format!(
                "the two worst teachers (#{} and #{}), a policy from each alone, experiment 1's starts \
                 pooled",
                c.worst[0] + 1,
                c.worst[1] + 1
            ),
            &worst_rows,
        )?;
        println!(
            "  Welch, qem_worst vs gmm_worst: {}",
            Self::welch(&worst_rows[1].1, &worst_rows[0].1)
        );
        for (k, &(g, q)) in c.worst_ids.iter().enumerate() {
            let (a, ka) = self.pooled(&EXPERIMENT_1, false, g);
            let (b, kb) = self.pooled(&EXPERIMENT_1, false, q);
            println!(
                "  teacher #{}: gmm {:.2} m ({ka} found), qem {:.2} m ({kb} found), Welch {}",
                c.worst[k] + 1,
                a.iter().sum::<f64>() / a.len() as f64,
                b.iter().sum::<f64>() / b.len() as f64,
                Self::welch(&b, &a)
            );
        }
        Ok(worst_json)
    }

    /// Q-Greedy against Greedy, on the grid (and experiment 1); returns the table's JSON.
    fn q_greedy(
        &self,
        c: &Context<'_>,
    ) -> Result<serde_json::Map<String, serde_json::Value>, Box<dyn StdError>> {
        let qg_rows = vec![
            {
                let (v, k) = self.scores("grid", false, 0);
                ("greedy".to_string(), v, k)
            },
            {
                let (v, k) = self.scores("grid", false, c.q_greedy_id);
                ("q_greedy".to_string(), v, k)
            },
        ];
        let explorer_found = c.explored.iter().filter(|e| e.reached).count();
        let qg_json = self.table(
            &format!(
                "Q-Greedy (learned from {} noisy greedy searches, {} found the socket) against \
                 Greedy, the start grid",
                c.explored.len(),
                explorer_found
            ),
            &qg_rows,
        )?;
        println!(
            "  Welch, q_greedy vs greedy: {}",
            Self::welch(&qg_rows[1].1, &qg_rows[0].1)
        );
        let (a, _) = self.pooled(&EXPERIMENT_1, false, 0);
        let (b, _) = self.pooled(&EXPERIMENT_1, false, c.q_greedy_id);
        println!(
            "  experiment 1's starts pooled: greedy {:.2} m, q_greedy {:.2} m, Welch {}",
            a.iter().sum::<f64>() / a.len() as f64,
            b.iter().sum::<f64>() / b.len() as f64,
            Self::welch(&b, &a)
        );
        Ok(qg_json)
    }

    /// Generalisation: a table per start on the moved socket, then pooled; returns the pooled
    /// table's JSON.
    fn generalisation(
        &self,
    ) -> Result<serde_json::Map<String, serde_json::Value>, Box<dyn StdError>> {
        // The socket moved to the upper right.
        let gen_groups = ["fixed", "center", "left", "right"];
        for g in gen_groups {
            let rows: Vec<(String, Vec<f64>, usize)> = [0, 1, 2]
                .iter()
                .map(|&p| {
                    let (v, k) = self.scores(g, true, p);
                    (POLICIES[p].to_string(), v, k)
                })
                .collect();
            self.table(
                &format!(
                    "generalisation, socket moved to ({:.2}, {:.2}) m on the wall, {g} start",
                    MOVED_SOCKET.0, MOVED_SOCKET.1
                ),
                &rows,
            )?;
            self.tests(&rows);
        }
        let gen_rows: Vec<(String, Vec<f64>, usize)> = [0, 1, 2]
            .iter()
            .map(|&p| {
                let (v, k) = self.pooled(&gen_groups, true, p);
                (POLICIES[p].to_string(), v, k)
            })
            .collect();
        let gen_json = self.table("generalisation, the four starts pooled", &gen_rows)?;
        self.tests(&gen_rows);
        Ok(gen_json)
    }

    /// Prints Welch's t-tests of Q-EM against the others and the ANOVA over the three
    /// policies (the first three rows).
    fn tests(&self, rows: &[(String, Vec<f64>, usize)]) {
        let (greedy, gmm, qem) = (&rows[0].1, &rows[1].1, &rows[2].1);
        let anova = match one_way_anova(&[greedy, gmm, qem]) {
            Ok(a) => format!("p = {:.2e} (F = {:.1})", a.p, a.f),
            Err(_) => "n/a".into(),
        };
        println!(
            "  Welch, qem vs gmm: {}; qem vs greedy: {}; gmm vs greedy: {}; ANOVA: {anova}",
            Self::welch(qem, gmm),
            Self::welch(qem, greedy),
            Self::welch(gmm, greedy)
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Pictures

const COLOURS: [RGBColor; 3] = [
    RGBColor(90, 200, 255),
    RGBColor(255, 150, 40),
    RGBColor(255, 230, 60),
];
const TRUTH: Mark = Mark::Circle(WHITE);
const BELIEVED: Mark = Mark::Triangle(RGBColor(255, 90, 200));
const SOCKET: Mark = Mark::Outline(RGBColor(255, 80, 80));
const WALL: Mark = Mark::Outline(RGBColor(160, 160, 170));

/// The wall and the socket seen from the front (y right, z up).
fn draw_wall(f: &Figure<'_>, panel: &Panel, task: &SocketTask) -> Result<(), Box<dyn StdError>> {
    let g = task.geometry();
    let (w, s) = (g.wall, g.socket);
    panel.outline(
        f,
        (w.min().y, w.min().z),
        (w.max().y, w.max().z),
        RGBColor(160, 160, 170),
    )?;
    panel.outline(
        f,
        (s.min().y, s.min().z),
        (s.max().y, s.max().z),
        RGBColor(255, 80, 80),
    )?;
    Ok(())
}

/// `value_function.png`: the critic learned from all demonstrations (figure 4.4), at every
/// demonstrated belief: seen from the front (believed y, z) and from above (believed y, x),
/// coloured by the value.
fn draw_value(
    out: &Path,
    experience: &Experience,
    fit: &ActorCriticFit,
) -> Result<PathBuf, Box<dyn StdError>> {
    let path = out.join("value_function.png");
    let data = experience.transitions()?;
    let beliefs = data.beliefs();
    let values: Vec<f64> = beliefs
        .chunks_exact(4)
        .map(|b| fit.value.predict(b))
        .collect::<Result<_, _>>()?;
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let span = (hi - lo).max(1e-9);
    let w = 560;
    let front = Panel::new((110, 110), w, (-0.6, 0.6), (-0.36, 0.36));
    let above = Panel::new((110 + w + 130, 110), w, (-0.6, 0.6), (-0.6, 0.04));
    let size = (
        (110 + 2 * w + 130 + 180) as u32,
        (110 + above.size.1 + 150) as u32,
    );
    let f = Figure::new(
        &path,
        size,
        "Socket search: the critic's value over belief space (learned from the demonstrations)",
        "each demonstrated belief at its most likely position (socket frame), coloured by V(b); \
         reward -1 per step",
    )?;
    // Low values first, so that the high ones near the socket stay visible.
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    for &i in &order {
        let b = &beliefs[4 * i..4 * i + 4];
        let c = support::colour((values[i] - lo) / span);
        for (panel, at) in [(&front, (b[1], b[2])), (&above, (b[1], b[0]))] {
            if panel.contains(at.0, at.1) {
                let (x, y) = panel.px(at.0, at.1);
                f.area.draw(&Rectangle::new(
                    [(x - 2, y - 2), (x + 2, y + 2)],
                    c.filled(),
                ))?;
            }
        }
    }
    front.mark(&f, (0.0, 0.0), Mark::Frame(RGBColor(255, 80, 80)), 7)?;
    above.mark(&f, (0.0, 0.0), Mark::Frame(RGBColor(255, 80, 80)), 7)?;
    front.frame(
        &f,
        "seen from the front",
        "believed y (cm)",
        "believed z (cm)",
        0.2,
    )?;
    above.frame(
        &f,
        "seen from above",
        "believed y (cm)",
        "believed x (cm)",
        0.2,
    )?;
    f.colour_bar(
        (110 + 2 * w + 130 + 30, 110),
        above.size.1.max(front.size.1),
        (lo, hi),
        5,
        "V(b) (steps)",
    )?;
    f.legend(
        (110, size.1 as i32 - 40),
        &[(Mark::Frame(RGBColor(255, 80, 80)), "socket (goal)")],
    )?;
    f.finish()?;
    Ok(path)
}

/// `trajectories.png`: each policy's true paths seen from the front, for the starts of
/// experiments 1 and 2 (the first eight runs each).
fn draw_trajectories(
    out: &Path,
    task: &SocketTask,
    runs: &[Run],
) -> Result<PathBuf, Box<dyn StdError>> {
    let path = out.join("trajectories.png");
    let groups = ["center", "left", "right", "case1", "case2"];
    let grid = PanelGrid::new(
        (POLICIES.len(), groups.len()),
        300,
        ((-0.6, 0.6), (-0.36, 0.36)),
        (90, 100),
    );
    let size = grid.size();
    let f = Figure::new(
        &path,
        size,
        "Socket search: the plug's true paths, seen from the front",
        "rows: policies; columns: the starts of experiments 1 and 2 (8 runs each)",
    )?;
    for (p, policy) in POLICIES.iter().enumerate() {
        for (e, g) in groups.iter().enumerate() {
            let panel = grid.panel(p, e);
            draw_wall(&f, &panel, task)?;
            for (k, r) in runs
                .iter()
                .filter(|r| !r.moved && r.policy == p && r.group == *g)
                .take(8)
                .enumerate()
            {
                let pts: Vec<(f64, f64)> = r.episode.path.iter().map(|q| (q.y, q.z)).collect();
                panel.line(&f, &pts, COLOURS[p], 1)?;
                if k == 0 {
                    if let Some(b) = r.start.believed {
                        panel.mark(&f, (b.y, b.z), BELIEVED, 6)?;
                    }
                    panel.mark(&f, (r.start.truth.y, r.start.truth.z), TRUTH, 5)?;
                }
            }
            panel.frame(&f, &format!("{policy}, {g}"), "y (cm)", "z (cm)", 0.2)?;
        }
    }
    f.legend(
        grid.legend_at(),
        &[
            (Mark::Line(COLOURS[0]), "greedy"),
            (Mark::Line(COLOURS[1]), "GMM"),
            (Mark::Line(COLOURS[2]), "Q-EM"),
            (TRUTH, "true start"),
            (BELIEVED, "believed start"),
            (SOCKET, "socket"),
            (WALL, "wall"),
        ],
    )?;
    f.finish()?;
    Ok(path)
}

/// `first_contact.png`: where each policy first touches the wall or the socket (figure 4.8),
/// for the center and right starts, with each policy's two-standard-deviation ellipse.
fn draw_first_contact(
    out: &Path,
    task: &SocketTask,
    runs: &[Run],
) -> Result<PathBuf, Box<dyn StdError>> {
    let path = out.join("first_contact.png");
    let w = 560;
    let panels: Vec<Panel> = (0..2)
        .map(|k| Panel::new((110 + k * (w + 120), 110), w, (-0.55, 0.55), (-0.3, 0.3)))
        .collect();
    let size = (
        (110 + 2 * (w + 120)) as u32,
        (110 + panels[0].size.1 + 150) as u32,
    );
    let f = Figure::new(
        &path,
        size,
        "Socket search: the first contact with the wall, seen from the front",
        "each run's first touch; crosses grow from greedy to GMM to Q-EM; ellipses: 2 sd",
    )?;
    for (panel, g) in panels.iter().zip(["center", "right"]) {
        draw_wall(&f, panel, task)?;
        let start = if g == "center" {
            SocketStart::center(task)
        } else {
            SocketStart::right(task)
        };
        // Larger crosses first, so that coincident contacts of several policies all show.
        for (p, &colour) in COLOURS.iter().enumerate().rev() {
            let pts: Vec<(f64, f64)> = runs
                .iter()
                .filter(|r| !r.moved && r.policy == p && r.group == g)
                .filter_map(|r| r.episode.first_contact.map(|c| (c.y, c.z)))
                .collect();
            for &q in &pts {
                panel.mark(&f, q, Mark::Cross(colour), 4 + 3 * p as i32)?;
            }
            if let Some(e) = ellipse(&pts) {
                panel.line(&f, &e, colour, 2)?;
            }
        }
        panel.mark(&f, (start.truth.y, start.truth.z), TRUTH, 6)?;
        panel.frame(&f, &format!("{g} start"), "y (cm)", "z (cm)", 0.1)?;
    }
    f.legend(
        (110, size.1 as i32 - 40),
        &[
            (Mark::Cross(COLOURS[0]), "greedy"),
            (Mark::Cross(COLOURS[1]), "GMM"),
            (Mark::Cross(COLOURS[2]), "Q-EM"),
            (TRUTH, "true start (projected)"),
            (SOCKET, "socket"),
            (WALL, "wall"),
        ],
    )?;
    f.finish()?;
    Ok(path)
}

/// The two-standard-deviation ellipse of points (at least three), as a closed polyline.
fn ellipse(pts: &[(f64, f64)]) -> Option<Vec<(f64, f64)>> {
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
    for p in pts {
        let (dx, dy) = (p.0 - mx, p.1 - my);
        a += dx * dx;
        b += dx * dy;
        c += dy * dy;
    }
    let (a, b, c) = (a / (n - 1.0), b / (n - 1.0), c / (n - 1.0));
    // Eigen-decomposition of [[a, b], [b, c]].
    let mid = 0.5 * (a + c);
    let r = (0.25 * (a - c) * (a - c) + b * b).sqrt();
    let (l1, l2) = ((mid + r).max(0.0), (mid - r).max(0.0));
    let theta = 0.5 * (2.0 * b).atan2(a - c);
    let (ct, st) = (theta.cos(), theta.sin());
    Some(
        (0..=64)
            .map(|k| {
                let t = k as f64 / 64.0 * std::f64::consts::TAU;
                let (u, v) = (2.0 * l1.sqrt() * t.cos(), 2.0 * l2.sqrt() * t.sin());
                (mx + u * ct - v * st, my + u * st + v * ct)
            })
            .collect(),
    )
}
