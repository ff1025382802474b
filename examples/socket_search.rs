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
//! The study itself is `haptic::sim::socket::study` ([`SocketStudy`], callable in phases that
//! can be sharded over processes); this example runs its phases with a progress bar, prints
//! its report, saves the mixtures and draws the pictures.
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
use haptic::policy::critic::Lwr;
use haptic::sim::socket::study::{
    POLICY_NAMES, SocketGroup, SocketRun, SocketStudy, SocketStudyConfig,
};
use haptic::sim::socket::{Experience, SocketStart, SocketTask};
use plotters::prelude::*;

mod support;
use support::figure::{Figure, Mark, Panel, PanelGrid};
use support::study::progress;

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

/// The policies of the tables and the pictures: Greedy, the GMM and Q-EM policies learned
/// from all demonstrations.
const POLICIES: [&str; 3] = [POLICY_NAMES[0], POLICY_NAMES[1], POLICY_NAMES[2]];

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
    let args = Args::parse();
    let mut config = SocketStudyConfig {
        seed: args.seed,
        runs: args.runs,
        demos: args.demos,
        explore: args.explore,
        rounds: args.rounds,
        max_steps: args.max_steps,
        ..SocketStudyConfig::default()
    };
    if args.quick {
        config = config.quick();
    }
    let study = SocketStudy::new(config)?;
    std::fs::create_dir_all(&args.out)?;
    let (n_demos, n_runs) = (study.demonstration_count(), study.search_count());
    let bar = progress((n_demos + n_runs) as u64)?;
    let tick = || bar.inc(1);

    // Demonstrations: the teachers' searches from the start grid, and the noisy greedy
    // explorer's from uniform starts.
    bar.set_message("demonstrations");
    let t = Instant::now();
    let demonstrations = study.demonstrate(0..n_demos, &tick)?;
    let demo_time = t.elapsed();

    // Learning: the GMM and Q-EM policies from all demonstrations, from each of the two
    // worst teachers alone, and from the explorer's searches (Q-Greedy).
    bar.set_message("learning");
    let t = Instant::now();
    let learned = study.learn(&demonstrations)?;
    let learn_time = t.elapsed();
    learned.all.gmm.save(args.out.join("gmm_policy.json"))?;
    learned.all.qem.save(args.out.join("qem_policy.json"))?;

    // The comparison.
    bar.set_message("policy searches");
    let t = Instant::now();
    let runs = study.search(&learned, 0..n_runs, &tick)?;
    let run_time = t.elapsed();
    bar.finish_and_clear();

    let report = study.report(&demonstrations, &learned, &runs)?;
    print!("{report}");
    let taught = demonstrations.iter().filter(|d| d.teacher.is_some());
    let mut all = Experience::new();
    taught.clone().for_each(|d| all.add(&d.episode));
    let value = learned
        .all
        .value
        .as_ref()
        .ok_or("the critic's value function is missing")?;
    let pictures = [
        draw_value(&args.out, &all, value)?,
        draw_trajectories(&args.out, study.task(), &runs)?,
        draw_first_contact(&args.out, study.task(), &runs)?,
    ];
    let n_taught = taught.count();
    let counts = [n_taught, n_demos - n_taught, runs.len()];
    print_times(counts, [demo_time, learn_time, run_time], started);
    for p in &pictures {
        println!("wrote {}", p.display());
    }
    if args.json {
        println!("{}", report.to_json());
    }
    Ok(())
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
    value: &Lwr,
) -> Result<PathBuf, Box<dyn StdError>> {
    let path = out.join("value_function.png");
    let data = experience.transitions()?;
    let beliefs = data.beliefs();
    let values: Vec<f64> = beliefs
        .chunks_exact(4)
        .map(|b| value.predict(b))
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
    runs: &[SocketRun],
) -> Result<PathBuf, Box<dyn StdError>> {
    let path = out.join("trajectories.png");
    let groups = [
        SocketGroup::Center,
        SocketGroup::Left,
        SocketGroup::Right,
        SocketGroup::Case1,
        SocketGroup::Case2,
    ];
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
    runs: &[SocketRun],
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
    for (panel, g) in panels.iter().zip([SocketGroup::Center, SocketGroup::Right]) {
        draw_wall(&f, panel, task)?;
        let start = if g == SocketGroup::Center {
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
