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
//! The study itself is [`haptic::sim::table::study::TableStudy`]; this program runs its
//! phases with a progress bar, prints its report and draws its pictures.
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
use haptic::policy::BeliefFeatures;
use haptic::policy::coastal::InformationGainMap;
use haptic::policy::control::GmmPolicy;
use haptic::prelude::*;
use haptic::sim::table::TableTask;
use haptic::sim::table::study::{
    EXPERIMENTS, POLICIES, TableRun, TableStudy, TableStudyConfig, quantile,
};
use plotters::prelude::*;

mod support;
use support::figure::{Figure, Mark, Panel, PanelGrid};
use support::study::progress;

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

fn main() -> Result<(), Box<dyn StdError>> {
    let started = Instant::now();
    let args = Args::parse();
    let mut config = TableStudyConfig {
        seed: args.seed,
        uniform_runs: args.uniform_runs,
        runs: args.runs,
        demos: args.demos,
        particles: args.particles,
        max_steps: args.max_steps,
        beta: args.beta,
    };
    if args.quick {
        config = config.quick();
    }
    std::fs::create_dir_all(&args.out)?;
    let study = TableStudy::new(config)?;
    let t = Instant::now();
    study.gain_map()?;
    let map_time = t.elapsed();

    let (n_demos, n_runs) = (study.demonstration_count(), study.search_count());
    let bar = progress((n_demos + n_runs) as u64)?;
    let tick = || bar.inc(1);
    bar.set_message("demonstrations");
    let t = Instant::now();
    let demos = study.demonstrate(0..n_demos, &tick)?;
    let demo_time = t.elapsed();
    bar.set_message("fitting the GMM");
    let t = Instant::now();
    let learned = study.learn(&demos)?;
    let fit_time = t.elapsed();
    learned.gmm.save(args.out.join("gmm_policy.json"))?;
    bar.set_message("policy searches");
    let t = Instant::now();
    let runs = study.search(&learned, 0..n_runs, &tick)?;
    let run_time = t.elapsed();
    bar.finish_and_clear();

    let report = study.report(&demos, &learned, &runs)?;
    println!("{report}");
    let task = study.task();
    let pictures = [
        draw_trajectories(&args.out, task, &runs)?,
        draw_field(
            &args.out,
            task,
            &mut study.gmm_policy(&learned)?,
            &learned.entropies,
        )?,
        draw_gain(&args.out, task, study.gain_map()?)?,
    ];
    println!(
        "\ntimes: information-gain map {:.1} s, {} demonstrations {:.1} s, GMM \
         fit {:.1} s, {} policy searches {:.1} s, total {:.1} s",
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
        println!("{}", report.to_json());
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Pictures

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
    runs: &[TableRun],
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
                .filter(|r| r.policy == p && r.experiment == e && r.run < shown)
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
