//! The bench report: the library's hot paths timed on the workloads of the published
//! comparison with Python peers ([`docs/benchmarks.md`](../docs/benchmarks.md)), one line per
//! task, size and thread count.
//!
//! ```text
//! cargo run --release --example bench_report              # a readable table
//! cargo run --release --example bench_report -- --json    # one JSON object per line
//! cargo run --release --example bench_report -- --tasks t1_hist_update,mlmf_step --threads 1
//! cargo run --release --example bench_report -- --scaling out/bench   # the scaling plots
//! cargo run --release --example bench_report -- --manifold-sweep out/bench  # particle TV vs exact
//! ```
//!
//! Every time is the median (and minimum) over `--samples` samples of the time per call; a
//! sample times back-to-back calls for at least `--min-sample-ms` after two warm-up calls. The
//! JSON lines are `{"task", "size", "threads", "median_s", "min_s"}`; `size` is the grid side
//! (grid tasks) or the number of particles (`t3_particle_step`). Tasks with a parallel path
//! (the particle step) run once per thread count of `--threads`; the others on one thread.
//!
//! The workloads:
//! - `t1_hist_update`: [`HistogramFilter::update_likelihoods`] on an n x n grid (256, 512, 1024):
//!   multiply by a per-cell likelihood and renormalise. The prior is a Gaussian blob plus a floor
//!   of 1e-3; the likelihood is `exp(-(20 d)^2) + 1e-3`, `d` the distance of the cell centre to
//!   the edge of a rectangle, times a seeded 10% perturbation (coordinates in the unit square).
//!   Calls alternate the likelihood and its inverse, so the belief stays the same size.
//! - `t2_pmf_motion`: one [`PointMassFilter`] predict on n x n (256, 512, 1024) from the same
//!   prior: a sub-cell shift by (-0.6, 1.35) cells along (x, y) and a Gaussian blur of 1.5 cells
//!   truncated at 4 sigma, zero boundary, renormalisation included; calls alternate the shift and
//!   its opposite.
//! - `t3_particle_step`: one SIR step with M particles (10^4, 10^5, 10^6) starting uniform on
//!   [-1, 5] x [-1, 4]: move by (0.01, 0.005) plus N(0, 0.02^2 I) noise, weigh by
//!   `exp(-(5 d)^2) + 1e-3` with `d` the distance to the boundary of [0, 4] x [0, 3], normalise,
//!   effective sample size, systematic resampling every step.
//! - `t5_pmf_motion_3d`: the 3D predict on n^3 (50, 100): shift (0.4, -0.7, 1.2) cells along
//!   (x, y, z) and the same blur, from the prior `1e-3 + exp(-20 |p - (0.5, 0.4, 0.6)|^2)`.
//! - `mlmf_step`, `mlmf_object_marginals`: the MLMF on a 96 x 96 grid with 8 objects after a
//!   100-step random walk with readings drawn from the sensor model (p_detect 0.9,
//!   p_false 0.02) and the walls read exactly; a step is one move, one reading of every object
//!   and the agent marginal.
//! - `control_loop`: one step of the 3D search loop on a 50^3 point-mass belief (1 cm cells):
//!   predict with a 1 cm displacement, update with a no-contact likelihood, compress the belief to
//!   (MAP, entropy) and condition a 10-component Gaussian mixture policy on it for the velocity.
//! - `table_step_3d`: one step of the 3D table search (`PointMassTableSearch`) on a 50^3
//!   point-mass belief: predict with the measured displacement, update with the corner / edge /
//!   surface / air feature sensing and its `1 - JSD` likelihood (from the map's precomputed
//!   `FeatureField`), compress, and condition the Gaussian mixture policy for the velocity.
//! - `map_walls_*`, `map_measured_*`, `map_commanded_*`: the histogram filter's wall update,
//!   measured move and commanded move (with noise) on n x n (256, 1024), without a map
//!   (`_nomap`) and in a room with three boxes (`_map`); see `maps.rs`.

use std::error::Error as StdError;
use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use haptic::core::nalgebra::{DMatrix, DVector};
use haptic::core::{GridFrame, GridMarginal, Point, Point2, Vector, Vector2, Vector3};
use haptic::mlmf::MeasurementMemoryFilter;
use haptic::particle::{ParticleConfig, ParticleFilter, Proposal, Scheme};
use haptic::pmf::{PmfConfig, PointMassFilter};
use haptic::policy::compress::{Compress, Compressor};
use haptic::policy::control::{ControlConfig, GmmPolicy};
use haptic::policy::gmm::Gmm;
use haptic::policy::{Policy, SpeedLaw};
use haptic::prelude::*;
use haptic::sim::grid_world::{RandomWalk, back_and_forth};
use haptic::sim::table::PointMassTableSearch;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod manifold;
mod manifold_sweep;
mod maps;
mod scaling;
#[path = "../support/mod.rs"]
mod support;

type Res<T = ()> = Result<T, Box<dyn StdError>>;

/// Time the library's hot paths on the peers' workloads.
#[derive(Parser, Debug)]
struct Args {
    /// One JSON object per line instead of the table.
    #[arg(long)]
    json: bool,
    /// Comma-separated tasks to run (default: all).
    #[arg(long, value_delimiter = ',')]
    tasks: Vec<String>,
    /// Thread counts for the tasks with a parallel path.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    threads: Vec<usize>,
    /// Samples per measurement.
    #[arg(long, default_value_t = 7)]
    samples: usize,
    /// Shortest sample, in milliseconds.
    #[arg(long, default_value_t = 50.0)]
    min_sample_ms: f64,
    /// Only the smallest size of each task (a quick check that everything runs).
    #[arg(long)]
    quick: bool,
    /// Also measure cost against grid size and against the number of objects, and draw the
    /// plots into this folder.
    #[arg(long)]
    scaling: Option<PathBuf>,
    /// Also measure the particle filter's error against the exact histogram by number of
    /// particles, motion against manifold proposal (and the SE(2) bumper case), and write the
    /// table and the plots into this folder.
    #[arg(long)]
    manifold_sweep: Option<PathBuf>,
}

/// One measurement.
struct Row {
    task: &'static str,
    size: usize,
    threads: usize,
    median_s: f64,
    min_s: f64,
    /// Items per call (cells or particles), for the throughput column.
    items: f64,
}

/// Median and minimum time per call of `f`, as the peers time it: two warm-up calls, then
/// `samples` samples of back-to-back calls lasting at least `min_sample_s` each.
fn measure(mut f: impl FnMut() -> Res, samples: usize, min_sample_s: f64) -> Res<(f64, f64)> {
    f()?;
    let t = Instant::now();
    f()?;
    let one = t.elapsed().as_secs_f64().max(1e-9);
    let inner = ((min_sample_s / one).ceil() as usize).max(1);
    let mut per_call = Vec::with_capacity(samples);
    for _ in 0..samples.max(1) {
        let t = Instant::now();
        for _ in 0..inner {
            f()?;
        }
        per_call.push(t.elapsed().as_secs_f64() / inner as f64);
    }
    per_call.sort_by(f64::total_cmp);
    Ok((per_call[per_call.len() / 2], per_call[0]))
}

/// The peers' 2D prior and likelihood on an n x n grid (x fastest).
fn t1_grids(n: usize, rng: &mut ChaCha8Rng) -> (Vec<f64>, Vec<f64>) {
    let mut prior = Vec::with_capacity(n * n);
    let mut lik = Vec::with_capacity(n * n);
    for i in 0..n {
        for j in 0..n {
            let (y, x) = (i as f64 / n as f64, j as f64 / n as f64);
            prior.push(
                (-0.5 * (((x - 0.45) / 0.15).powi(2) + ((y - 0.55) / 0.2).powi(2))).exp() + 1e-3,
            );
            let (qx, qy) = ((x - 0.5).abs() - 0.3, (y - 0.5).abs() - 0.2);
            let sdf = qx.max(0.0).hypot(qy.max(0.0)) + qx.max(qy).min(0.0);
            let l = (-(20.0 * sdf.abs()).powi(2)).exp() + 1e-3;
            lik.push(l * (1.0 + 0.1 * rng.random::<f64>()));
        }
    }
    (prior, lik)
}

fn t1_hist_update(n: usize, a: &Args) -> Res<(f64, f64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(20240601);
    let (prior, lik) = t1_grids(n, &mut rng);
    hist_update(
        GridMarginal::from_weights(Grid2::new(n, n)?, prior)?,
        lik,
        a,
    )
}

/// `update_likelihoods` alternating `lik` and its inverse, so the belief stays the same size.
fn hist_update<const D: usize>(prior: GridMarginal<D>, lik: Vec<f64>, a: &Args) -> Res<(f64, f64)> {
    let inverse: Vec<f64> = lik.iter().map(|l| 1.0 / l).collect();
    let mut f = HistogramFilter::new(prior, ContactSensor::perfect(0))?;
    let mut flip = false;
    measure(
        || {
            flip = !flip;
            f.update_likelihoods(if flip { &lik } else { &inverse })?;
            Ok(())
        },
        a.samples,
        a.min_sample_ms * 1e-3,
    )
}

/// `predict` alternating `v` and `-v`, so the mass stays on the grid.
fn pmf_motion<const D: usize>(prior: GridMarginal<D>, v: Vector<D>, a: &Args) -> Res<(f64, f64)> {
    let config = PmfConfig {
        sigma0: 1.5,
        ..PmfConfig::default()
    };
    let mut f = PointMassFilter::new(GridFrame::unit(prior.grid()), prior, config)?;
    let mut flip = false;
    measure(
        || {
            flip = !flip;
            f.predict(&if flip { v } else { -v })?;
            Ok(())
        },
        a.samples,
        a.min_sample_ms * 1e-3,
    )
}

fn t2_pmf_motion(n: usize, a: &Args) -> Res<(f64, f64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(20240601);
    let (prior, _) = t1_grids(n, &mut rng);
    let prior = GridMarginal::from_weights(Grid2::new(n, n)?, prior)?;
    pmf_motion(prior, Vector2::new(-0.6, 1.35), a)
}

fn t5_pmf_motion_3d(n: usize, a: &Args) -> Res<(f64, f64)> {
    pmf_motion(t5_prior(n)?, Vector3::new(0.4, -0.7, 1.2), a)
}

/// The 3D prior `1e-3 + exp(-20 |p - (0.5, 0.4, 0.6)|^2)` on n^3 (coordinates in the unit cube).
fn t5_prior(n: usize) -> Res<GridMarginal<3>> {
    let grid = Grid3::new(n, n, n)?;
    let centre = [0.5, 0.4, 0.6];
    let w = (0..grid.len())
        .map(|i| {
            let c = grid.cell_inside(i);
            let r2: f64 = (0..3)
                .map(|k| (c[k] as f64 / n as f64 - centre[k]).powi(2))
                .sum();
            1e-3 + (-20.0 * r2).exp()
        })
        .collect();
    Ok(GridMarginal::from_weights(grid, w)?)
}

/// `exp(-(beta d)^2) + floor`, `d` the distance to the boundary of [0, 4] x [0, 3].
fn box_edge(p: &Point2) -> f64 {
    let (qx, qy) = ((p.x - 2.0).abs() - 2.0, (p.y - 1.5).abs() - 1.5);
    let (ox, oy) = (qx.max(0.0), qy.max(0.0));
    let sdf = (ox * ox + oy * oy).sqrt() + qx.max(qy).min(0.0);
    (-(5.0 * sdf).powi(2)).exp() + 1e-3
}

/// The particle step's filter: `m` particles uniform on [-1, 5] x [-1, 4] on a frame of 0.1 m
/// cells, 0.02 m of motion noise, resampling after every update, under `proposal`.
fn t3_filter(m: usize, proposal: Proposal) -> Res<ParticleFilter<Point2, ChaCha8Rng, 2>> {
    let frame = GridFrame::new(Grid2::new(60, 50)?, 0.1, Point2::new(-1.0, -1.0))?;
    let mut rng = ChaCha8Rng::seed_from_u64(20240601);
    let particles: Vec<Point2> = (0..m)
        .map(|_| Point2::new(rng.random_range(-1.0..5.0), rng.random_range(-1.0..4.0)))
        .collect();
    let config = ParticleConfig {
        motion_sigma: 0.02,
        ess_fraction: 1.0,
        scheme: Scheme::Systematic,
        proposal,
        ..ParticleConfig::default()
    };
    Ok(ParticleFilter::from_particles(
        frame, particles, config, rng,
    )?)
}

fn t3_particle_step(m: usize, a: &Args) -> Res<(f64, f64)> {
    let mut f = t3_filter(m, Proposal::Motion)?;
    let v = Vector2::new(0.01, 0.005);
    measure(
        || {
            f.predict(&v)?;
            f.update_likelihood(box_edge)?;
            std::hint::black_box(f.effective_sample_size());
            Ok(())
        },
        a.samples,
        a.min_sample_ms * 1e-3,
    )
}

fn mlmf(side: usize, objects: usize, steps: usize) -> Res<MeasurementMemoryFilter<2>> {
    let mut walk = RandomWalk::new(Grid2::new(side, side)?, objects, 5)?;
    let (agent, priors) = walk.priors()?;
    let mut f = MeasurementMemoryFilter::new(agent, priors, walk.sensor())?;
    walk.drive(&mut f, steps)?;
    Ok(f)
}

fn mlmf_step(side: usize, a: &Args) -> Res<(f64, f64)> {
    let mut f = mlmf(side, 8, 100)?;
    let mut sign = 1;
    measure(
        || {
            back_and_forth(&mut f, &mut sign, 8)?;
            std::hint::black_box(f.agent_marginal());
            Ok(())
        },
        a.samples,
        a.min_sample_ms * 1e-3,
    )
}

fn mlmf_object_marginals(side: usize, a: &Args) -> Res<(f64, f64)> {
    let f = mlmf(side, 8, 100)?;
    measure(
        || {
            std::hint::black_box(f.object_marginals()?);
            Ok(())
        },
        a.samples,
        a.min_sample_ms * 1e-3,
    )
}

/// A 10-component policy mixture over `[direction, position, entropy]` in 3D, spread over the
/// 50 cm cube, with well-conditioned covariances.
fn policy_mixture(rng: &mut ChaCha8Rng) -> Res<Gmm> {
    let k = 10;
    let means = (0..k)
        .map(|_| {
            let mut m = DVector::<f64>::zeros(7);
            for i in 0..3 {
                m[i] = rng.random_range(-1.0..1.0);
                m[3 + i] = rng.random_range(0.0..0.5);
            }
            m[6] = rng.random_range(-12.0..-4.0);
            m
        })
        .collect();
    let cov = DMatrix::<f64>::from_diagonal(&DVector::from_vec(vec![
        0.3, 0.3, 0.3, 0.01, 0.01, 0.01, 4.0,
    ]));
    Ok(Gmm::new(vec![1.0 / k as f64; k], means, vec![cov; k])?)
}

fn control_loop(side: usize, a: &Args) -> Res<(f64, f64)> {
    let grid = Grid3::new(side, side, side)?;
    let frame = GridFrame::new(grid, 0.01, Point::<3>::origin())?;
    let config = PmfConfig {
        sigma0: 0.005,
        ..PmfConfig::default()
    };
    let mut f = PointMassFilter::new(frame, GridMarginal::uniform(grid), config)?;
    // No contact: cells within 2 cm of the floor would have touched it.
    let no_contact: Vec<f64> = (0..grid.len())
        .map(|i| if grid.cell_inside(i)[2] < 2 { 0.1 } else { 0.9 })
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let speed = SpeedLaw::new(Point::<3>::new(0.25, 0.25, 0.0), 0.5, 0.002, 0.01)?;
    let mut policy = GmmPolicy::new(policy_mixture(&mut rng)?, speed, ControlConfig::default())?;
    let mut compressor = Compressor::new(Default::default())?;
    let mut flip = false;
    let mut direction = Vector3::zeros();
    measure(
        || {
            flip = !flip;
            let v = Vector3::new(if flip { 0.01 } else { -0.01 }, 0.0, 0.0);
            f.predict(&v)?;
            f.update_likelihoods(&no_contact)?;
            let belief = f.compress_with(&mut compressor)?;
            let u = policy.velocity(&belief, &direction, &mut rng)?;
            direction = u.try_normalize(1e-12).unwrap_or_else(Vector3::zeros);
            Ok(())
        },
        a.samples,
        a.min_sample_ms * 1e-3,
    )
}

/// One step of the 3D table search on a 50^3 point-mass belief: predict with the measured
/// displacement, update with the corner / edge / surface / air feature sensing, compress, and
/// condition the policy for the next velocity.
fn table_step_3d(side: usize, a: &Args) -> Res<(f64, f64)> {
    let mut task = PointMassTableSearch::new(side)?;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    measure(
        || {
            std::hint::black_box(task.step(&mut rng)?);
            Ok(())
        },
        a.samples,
        a.min_sample_ms * 1e-3,
    )
}

/// A task of the report.
struct Task {
    name: &'static str,
    sizes: &'static [usize],
    /// Items per call for a size (cells or particles).
    items: fn(usize) -> f64,
    parallel: bool,
    run: fn(usize, &Args) -> Res<(f64, f64)>,
}

const TASKS: &[Task] = &[
    Task {
        name: "t1_hist_update",
        sizes: &[256, 512, 1024],
        items: square,
        parallel: false,
        run: t1_hist_update,
    },
    Task {
        name: "t2_pmf_motion",
        sizes: &[256, 512, 1024],
        items: square,
        parallel: false,
        run: t2_pmf_motion,
    },
    Task {
        name: "t3_particle_step",
        sizes: &[10_000, 100_000, 1_000_000],
        items: itself,
        parallel: true,
        run: t3_particle_step,
    },
    Task {
        name: "t3_particle_step_walls",
        sizes: &[10_000, 100_000, 1_000_000],
        items: itself,
        parallel: true,
        run: manifold::t3_particle_step_walls,
    },
    Task {
        name: "t3_particle_step_manifold",
        sizes: &[10_000, 100_000, 1_000_000],
        items: itself,
        parallel: true,
        run: manifold::t3_particle_step_manifold,
    },
    Task {
        name: "t3_particle_step_dual",
        sizes: &[10_000, 100_000, 1_000_000],
        items: itself,
        parallel: true,
        run: manifold::t3_particle_step_dual,
    },
    Task {
        name: "t5_pmf_motion_3d",
        sizes: &[50, 100],
        items: cube,
        parallel: false,
        run: t5_pmf_motion_3d,
    },
    Task {
        name: "mlmf_step",
        sizes: &[96],
        items: square,
        parallel: false,
        run: mlmf_step,
    },
    Task {
        name: "mlmf_object_marginals",
        sizes: &[96],
        items: square,
        parallel: false,
        run: mlmf_object_marginals,
    },
    Task {
        name: "control_loop",
        sizes: &[50],
        items: cube,
        parallel: false,
        run: control_loop,
    },
    Task {
        name: "table_step_3d",
        sizes: &[50],
        items: cube,
        parallel: false,
        run: table_step_3d,
    },
    Task {
        name: "map_walls_nomap",
        sizes: &[256, 1024],
        items: square,
        parallel: false,
        run: maps::walls_nomap,
    },
    Task {
        name: "map_walls_map",
        sizes: &[256, 1024],
        items: square,
        parallel: false,
        run: maps::walls_map,
    },
    Task {
        name: "map_measured_nomap",
        sizes: &[256, 1024],
        items: square,
        parallel: false,
        run: maps::measured_nomap,
    },
    Task {
        name: "map_measured_map",
        sizes: &[256, 1024],
        items: square,
        parallel: false,
        run: maps::measured_map,
    },
    Task {
        name: "map_commanded_nomap",
        sizes: &[256, 1024],
        items: square,
        parallel: false,
        run: maps::commanded_nomap,
    },
    Task {
        name: "map_commanded_map",
        sizes: &[256, 1024],
        items: square,
        parallel: false,
        run: maps::commanded_map,
    },
];

fn square(n: usize) -> f64 {
    (n * n) as f64
}
fn cube(n: usize) -> f64 {
    (n * n * n) as f64
}
fn itself(n: usize) -> f64 {
    n as f64
}

fn main() -> Res {
    let args = Args::parse();
    if let Some(unknown) = args
        .tasks
        .iter()
        .find(|t| !TASKS.iter().any(|k| k.name == t.as_str()))
    {
        let names: Vec<_> = TASKS.iter().map(|t| t.name).collect();
        return Err(format!(
            "unknown task {unknown:?}; the tasks are {}",
            names.join(", ")
        )
        .into());
    }
    if args.threads.contains(&0) {
        return Err("thread counts must be at least 1".into());
    }
    let mut jobs = Vec::new();
    for task in TASKS
        .iter()
        .filter(|t| args.tasks.is_empty() || args.tasks.iter().any(|n| n == t.name))
    {
        let sizes = if args.quick {
            &task.sizes[..1]
        } else {
            task.sizes
        };
        for &size in sizes {
            let threads: &[usize] = if task.parallel { &args.threads } else { &[1] };
            for &t in threads {
                jobs.push((task, size, t));
            }
        }
    }
    let bar = ProgressBar::new(jobs.len() as u64).with_style(ProgressStyle::with_template(
        "{bar:30} {pos}/{len} {msg} ({elapsed})",
    )?);
    let mut rows = Vec::new();
    for (task, size, threads) in jobs {
        bar.set_message(format!("{} {size} x{threads}", task.name));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()?;
        let (median_s, min_s) =
            pool.install(|| (task.run)(size, &args).map_err(|e| e.to_string()))?;
        let row = Row {
            task: task.name,
            size,
            threads,
            median_s,
            min_s,
            items: (task.items)(size),
        };
        if args.json {
            bar.suspend(|| {
                println!(
                    "{}",
                    serde_json::json!({
                        "task": row.task, "size": row.size, "threads": row.threads,
                        "median_s": row.median_s, "min_s": row.min_s,
                    })
                )
            });
        }
        rows.push(row);
        bar.inc(1);
    }
    bar.finish_and_clear();
    if !args.json {
        println!(
            "{:<24} {:>9} {:>7} {:>12} {:>12} {:>14}",
            "task", "size", "threads", "median", "min", "items/s"
        );
        for r in &rows {
            println!(
                "{:<24} {:>9} {:>7} {:>12} {:>12} {:>14.3e}",
                r.task,
                r.size,
                r.threads,
                human(r.median_s),
                human(r.min_s),
                r.items / r.median_s
            );
        }
    }
    if let Some(dir) = &args.scaling {
        scaling::run(dir, &args)?;
    }
    if let Some(dir) = &args.manifold_sweep {
        manifold_sweep::run(dir)?;
    }
    Ok(())
}

/// A duration with a unit.
fn human(s: f64) -> String {
    if s < 1e-3 {
        format!("{:.1} us", s * 1e6)
    } else if s < 1.0 {
        format!("{:.3} ms", s * 1e3)
    } else {
        format!("{s:.3} s")
    }
}
