//! The bench report's scaling sweep (`--scaling DIR`): what a step costs against the number of
//! grid cells and against the number of objects, with the fitted slope of each line on log-log
//! axes, printed (or, with `--json`, one object per line) and drawn as PNG plots in `DIR`.
//!
//! - **Grid updates**: the histogram filter's measurement update (the `t1_hist_update` workload
//!   in 2D; in 3D the prior of `t5_pmf_motion_3d` and the same kind of likelihood, a box's edge)
//!   and the point-mass motion (`t2_pmf_motion`, `t5_pmf_motion_3d`), on 64^2, 128^2, 192^2,
//!   216^2, 256^2, 512^2, 1024^2 and 32^3, 48^3, 64^3, 100^3 cells.
//! - **MLMF**: the same grids with 1, 4, 16 and 64 objects and two live regions: the agent's
//!   start known to a centred box of 16^2 or 40^2 cells (8^3 or 20^3 in 3D), on a seeded
//!   random walk that stays within 8 cells (4 in 3D) of its start, with readings drawn from
//!   the sensor model (radius 1, `p_detect` 0.9, `p_false` 0.02) and the walls read exactly.
//!   No start cell's trajectory comes near a wall, so the live region stays the box on every
//!   grid. After 100 warm-up steps, a
//!   *step* is one move and one reading of every object and the walls; the *object marginals*
//!   are every object's. Each step's count of visited cells
//!   (`MeasurementMemoryFilter::cells_visited`) is reported beside its time. Cases whose
//!   filter exceeds the default memory budget (8 GiB) are reported and skipped.
//! - **MLMF against the joint histogram** on an 8 x 8 room, 1 to 8 objects: a step and every
//!   marginal.

use std::path::Path;

use haptic::core::{Error as CoreError, Point};
use haptic::mlmf::MeasurementMemoryFilter;
use haptic::prelude::*;
use haptic::sim::grid_world::{RandomWalk, back_and_forth};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::support::figure::{Figure, Mark, Panel};
use super::{Args, Res, hist_update, human, measure, t1_hist_update, t2_pmf_motion, t5_prior};

/// The 2D grid sides of the sweep.
const SIDES_2D: [usize; 7] = [64, 128, 192, 216, 256, 512, 1024];
/// The 3D grid sides of the sweep.
const SIDES_3D: [usize; 4] = [32, 48, 64, 100];
/// The numbers of objects of the MLMF sweep.
const OBJECTS: [usize; 4] = [1, 4, 16, 64];
/// The sides of the small and large live regions in 2D, and how far the walk strays from its
/// start there.
const LIVE_2D: [usize; 2] = [16, 40];
const REACH_2D: usize = 8;
/// The same in 3D.
const LIVE_3D: [usize; 2] = [8, 20];
const REACH_3D: usize = 4;
/// Warm-up steps of the MLMF walk before it is timed.
const WARM_UP: usize = 100;
/// Steps over which the visited cells per step are counted.
const COUNTED: usize = 20;

/// One MLMF case of the sweep.
#[derive(Clone, Debug)]
struct MlmfRow {
    dims: usize,
    side: usize,
    objects: usize,
    live: usize,
    /// Median and minimum seconds per step, and cells visited per step; `None` over budget.
    step: Option<(f64, f64, f64)>,
    /// Median and minimum seconds for every object marginal.
    marginals: Option<(f64, f64)>,
}

impl MlmfRow {
    fn cells(&self) -> f64 {
        (self.side as f64).powi(self.dims as i32)
    }
}

/// One grid-update case: the filter, its dimension, the side and the median and minimum time.
struct GridRow {
    what: &'static str,
    dims: usize,
    side: usize,
    median_s: f64,
    min_s: f64,
}

/// Runs the sweep and draws its plots into `dir`.
pub fn run(dir: &Path, a: &Args) -> Res {
    std::fs::create_dir_all(dir)?;
    let mlmf_count = (SIDES_2D.len() + SIDES_3D.len()) * OBJECTS.len() * 2;
    let grid_cases = 2 * (SIDES_2D.len() + SIDES_3D.len());
    let bar = ProgressBar::new((mlmf_count + grid_cases + 8) as u64).with_style(
        ProgressStyle::with_template("scaling {bar:30} {pos}/{len} {msg} ({elapsed})")?,
    );
    let grids = grid_updates(a, &bar)?;
    let mut rows = Vec::new();
    mlmf_cases::<2>(&SIDES_2D, &LIVE_2D, a, &bar, &mut rows)?;
    mlmf_cases::<3>(&SIDES_3D, &LIVE_3D, a, &bar, &mut rows)?;
    bar.set_message("MLMF against the joint histogram");
    let (mlmf_cost, joint_cost) = against_joint(a, &bar)?;
    bar.finish_and_clear();

    report(a, &grids, &rows, &mlmf_cost, &joint_cost);
    draw(dir, &grids, &rows, &mlmf_cost, &joint_cost)
}

/// The histogram update and the point-mass motion over the sweep's grids.
fn grid_updates(a: &Args, bar: &ProgressBar) -> Res<Vec<GridRow>> {
    let mut out = Vec::new();
    let mut push = |what, dims, side, (median_s, min_s): (f64, f64)| {
        out.push(GridRow {
            what,
            dims,
            side,
            median_s,
            min_s,
        });
        bar.inc(1);
    };
    for &n in &SIDES_2D {
        bar.set_message(format!("grid updates {n}^2"));
        push("histogram update", 2, n, t1_hist_update(n, a)?);
        push("point-mass motion", 2, n, t2_pmf_motion(n, a)?);
    }
    for &n in &SIDES_3D {
        bar.set_message(format!("grid updates {n}^3"));
        push("histogram update", 3, n, hist_update_3d(n, a)?);
        push("point-mass motion", 3, n, super::t5_pmf_motion_3d(n, a)?);
    }
    Ok(out)
}

/// The 3D measurement update: the prior of `t5_pmf_motion_3d`, the likelihood
/// `exp(-(20 d)^2) + 1e-3` with `d` the distance to the boundary of the box
/// `[0.2, 0.8] x [0.3, 0.7] x [0.25, 0.75]` (coordinates in the unit cube), times a seeded 10%
/// perturbation.
fn hist_update_3d(n: usize, a: &Args) -> Res<(f64, f64)> {
    let prior = t5_prior(n)?;
    let grid = prior.grid();
    let mut rng = ChaCha8Rng::seed_from_u64(20240601);
    let (lo, hi) = (
        Point::<3>::new(0.2, 0.3, 0.25),
        Point::<3>::new(0.8, 0.7, 0.75),
    );
    let lik = (0..grid.len())
        .map(|i| {
            let c = grid.cell_inside(i);
            let q: [f64; 3] = std::array::from_fn(|k| {
                let x = c[k] as f64 / n as f64;
                (x - 0.5 * (lo[k] + hi[k])).abs() - 0.5 * (hi[k] - lo[k])
            });
            let outside = q.iter().map(|v| v.max(0.0).powi(2)).sum::<f64>().sqrt();
            let sdf = outside + q[0].max(q[1]).max(q[2]).min(0.0);
            ((-(20.0 * sdf.abs()).powi(2)).exp() + 1e-3) * (1.0 + 0.1 * rng.random::<f64>())
        })
        .collect();
    hist_update(prior, lik, a)
}

/// Every MLMF case of one dimension: each grid side, live region and number of objects.
fn mlmf_cases<const D: usize>(
    sides: &[usize],
    lives: &[usize],
    a: &Args,
    bar: &ProgressBar,
    rows: &mut Vec<MlmfRow>,
) -> Res {
    for &side in sides {
        for &live in lives {
            for &m in &OBJECTS {
                bar.set_message(format!("MLMF {side}^{D}, {m} objects, live {live}^{D}"));
                rows.push(mlmf_case::<D>(side, m, live, a)?);
                bar.inc(1);
            }
        }
    }
    Ok(())
}

/// One MLMF case: `objects` objects on the grid of side `side`, the start known to the centred
/// box of side `live`.
fn mlmf_case<const D: usize>(side: usize, objects: usize, live: usize, a: &Args) -> Res<MlmfRow> {
    let mut row = MlmfRow {
        dims: D,
        side,
        objects,
        live,
        step: None,
        marginals: None,
    };
    let grid = Grid::<D>::from_dims([side; D])?;
    let reach = if D == 2 { REACH_2D } else { REACH_3D };
    let mut walk = RandomWalk::centred(grid, objects, live, reach, 5)?;
    let (agent, priors) = walk.priors()?;
    let mut f = match MeasurementMemoryFilter::new(agent, priors, walk.sensor()) {
        Ok(f) => f,
        Err(CoreError::MemoryBudget { .. }) => return Ok(row),
        Err(e) => return Err(e.into()),
    };
    walk.drive(&mut f, WARM_UP)?;
    let (median, min) = measure(
        || {
            let (mv, reading) = walk.step();
            f.predict(&mv)?;
            f.update(&reading)?;
            Ok(())
        },
        a.samples,
        a.min_sample_ms * 1e-3,
    )?;
    let before = f.cells_visited();
    walk.drive(&mut f, COUNTED)?;
    let visits = (f.cells_visited() - before) as f64 / COUNTED as f64;
    row.step = Some((median, min, visits));
    row.marginals = Some(measure(
        || {
            std::hint::black_box(f.object_marginals()?);
            Ok(())
        },
        a.samples,
        a.min_sample_ms * 1e-3,
    )?);
    Ok(row)
}

/// Points of a plot.
type Points = Vec<(f64, f64)>;

/// The MLMF's and the joint histogram's step plus every marginal on an 8 x 8 room, against the
/// number of objects (`log10` seconds); the joint only while its table has at most 2 x 10^7
/// cells.
fn against_joint(a: &Args, bar: &ProgressBar) -> Res<(Points, Points)> {
    let (mut mlmf_cost, mut joint_cost) = (Vec::new(), Vec::new());
    for m in 1..=8usize {
        let mut walk = RandomWalk::new(Grid2::new(8, 8)?, m, 11)?;
        let (agent, priors) = walk.priors()?;
        let mut f = MeasurementMemoryFilter::new(agent.clone(), priors.clone(), walk.sensor())?;
        walk.drive(&mut f, 20)?;
        let mut sign = 1;
        let (t, _) = measure(
            || {
                back_and_forth(&mut f, &mut sign, m)?;
                std::hint::black_box((f.agent_marginal(), f.object_marginals()?));
                Ok(())
            },
            a.samples,
            a.min_sample_ms * 1e-3,
        )?;
        mlmf_cost.push((m as f64, t.log10()));
        if JointHistogram::<2>::required_cells(64, m) <= 20_000_000 {
            let mut walk = RandomWalk::new(Grid2::new(8, 8)?, m, 11)?;
            let mut j = JointHistogram::new(agent, priors, walk.sensor())?;
            walk.drive(&mut j, 20)?;
            let (t, _) = measure(
                || {
                    back_and_forth(&mut j, &mut sign, m)?;
                    std::hint::black_box(j.marginals());
                    Ok(())
                },
                a.samples.min(3),
                a.min_sample_ms * 1e-3,
            )?;
            joint_cost.push((m as f64, t.log10()));
        }
        bar.inc(1);
    }
    Ok((mlmf_cost, joint_cost))
}

/// The least-squares slope of `y` against `x` (`NaN` for fewer than two points).
fn slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    if points.len() < 2 {
        return f64::NAN;
    }
    let (mx, my) = (
        points.iter().map(|p| p.0).sum::<f64>() / n,
        points.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    sxy / sxx
}

/// `(log10 cells, log10 seconds)` of a grid filter's rows of one dimension.
fn grid_series(rows: &[GridRow], what: &str, dims: usize) -> Points {
    rows.iter()
        .filter(|r| r.what == what && r.dims == dims)
        .map(|r| {
            let cells = (r.side as f64).powi(dims as i32);
            (cells.log10(), r.median_s.log10())
        })
        .collect()
}

/// `(log10 cells, log10 seconds)` of the MLMF rows of one dimension, object count and live
/// region, from `value` (a step's time or the marginals').
fn mlmf_series(
    rows: &[MlmfRow],
    dims: usize,
    objects: usize,
    live: usize,
    value: impl Fn(&MlmfRow) -> Option<f64>,
) -> Points {
    rows.iter()
        .filter(|r| r.dims == dims && r.objects == objects && r.live == live)
        .filter_map(|r| value(r).map(|v| (r.cells().log10(), v.log10())))
        .collect()
}

/// `(log10 objects, log10 seconds per step)` of one grid and live region.
fn objects_series(rows: &[MlmfRow], dims: usize, side: usize, live: usize) -> Points {
    rows.iter()
        .filter(|r| r.dims == dims && r.side == side && r.live == live)
        .filter_map(|r| r.step.map(|s| ((r.objects as f64).log10(), s.0.log10())))
        .collect()
}

fn step_time(r: &MlmfRow) -> Option<f64> {
    r.step.map(|s| s.0)
}

fn marginals_time(r: &MlmfRow) -> Option<f64> {
    r.marginals.map(|m| m.0)
}

/// Prints the sweep: tables and slopes, or JSON lines with `--json`.
fn report(
    a: &Args,
    grids: &[GridRow],
    rows: &[MlmfRow],
    mlmf: &[(f64, f64)],
    joint: &[(f64, f64)],
) {
    if a.json {
        report_json(grids, rows, mlmf, joint);
    } else {
        grid_table(grids);
        mlmf_table(rows);
        joint_table(mlmf, joint);
        println!("\nslopes (log10 seconds against log10 cells or objects)");
    }
    report_slopes(a.json, grids, rows);
}

/// The sweep's measurements as JSON lines: the grid updates, the MLMF cases and the MLMF
/// against the joint histogram.
fn report_json(grids: &[GridRow], rows: &[MlmfRow], mlmf: &[(f64, f64)], joint: &[(f64, f64)]) {
    for r in grids {
        println!(
            "{}",
            serde_json::json!({
                "task": "scaling_grid", "what": r.what, "dims": r.dims, "side": r.side,
                "median_s": r.median_s, "min_s": r.min_s,
            })
        );
    }
    for r in rows {
        println!(
            "{}",
            serde_json::json!({
                "task": "scaling_mlmf", "dims": r.dims, "side": r.side,
                "objects": r.objects, "live_side": r.live,
                "step_median_s": r.step.map(|s| s.0), "step_min_s": r.step.map(|s| s.1),
                "cells_visited_per_step": r.step.map(|s| s.2),
                "marginals_median_s": r.marginals.map(|m| m.0),
                "marginals_min_s": r.marginals.map(|m| m.1),
            })
        );
    }
    for (i, &(m, t)) in mlmf.iter().enumerate() {
        println!(
            "{}",
            serde_json::json!({
                "task": "scaling_joint", "objects": m, "mlmf_median_s": 10f64.powf(t),
                "joint_median_s": joint.get(i).map(|j| 10f64.powf(j.1)),
            })
        );
    }
}

/// The table of the grid updates.
fn grid_table(grids: &[GridRow]) {
    println!("\ngrid updates: seconds per call");
    println!(
        "{:<20} {:>4} {:>6} {:>12} {:>12}",
        "filter", "dims", "side", "median", "min"
    );
    for r in grids {
        println!(
            "{:<20} {:>4} {:>6} {:>12} {:>12}",
            r.what,
            r.dims,
            r.side,
            human(r.median_s),
            human(r.min_s)
        );
    }
}

/// The table of the MLMF cases: a step, its visited cells and every object marginal.
fn mlmf_table(rows: &[MlmfRow]) {
    println!(
        "\nMLMF: a step (move + readings) and every object marginal, start known to a centred box"
    );
    println!(
        "{:>4} {:>6} {:>8} {:>5} {:>12} {:>14} {:>12}",
        "dims", "side", "objects", "live", "step", "cells/step", "marginals"
    );
    for r in rows {
        let (step, visits) = r.step.map_or(("over budget".into(), "-".into()), |s| {
            (human(s.0), format!("{:.0}", s.2))
        });
        let marg = r.marginals.map_or("-".into(), |m| human(m.0));
        println!(
            "{:>4} {:>6} {:>8} {:>5} {:>12} {:>14} {:>12}",
            r.dims, r.side, r.objects, r.live, step, visits, marg
        );
    }
}

/// The table of the MLMF against the joint histogram, with the size of the tables not run.
fn joint_table(mlmf: &[(f64, f64)], joint: &[(f64, f64)]) {
    println!("\nobjects   MLMF step + marginals   joint step + marginals (8 x 8 room)");
    for (i, (m, t)) in mlmf.iter().enumerate() {
        let j = joint.get(i).map_or_else(
            || {
                let bytes = JointHistogram::<2>::required_cells(64, i + 1) as f64 * 8.0;
                format!("not run ({:.1} GB table)", bytes / 1e9)
            },
            |(_, t)| human(10f64.powf(*t)),
        );
        println!("{m:>7.0} {:>14} {:>14}", human(10f64.powf(*t)), j);
    }
}

/// The live region sides of a dimension.
fn lives(dims: usize) -> [usize; 2] {
    if dims == 2 { LIVE_2D } else { LIVE_3D }
}

/// One fitted slope: a table line, or a JSON line with `json`.
fn slope_line(json: bool, what: &str, series: String, s: f64) {
    if json {
        println!(
            "{}",
            serde_json::json!({"task": "scaling_slope", "what": what, "series": series, "slope": s})
        );
    } else {
        println!("{what:<28} {series:<32} {s:>6.2}");
    }
}

/// Every fitted slope: the grid updates and the MLMF against cells, then the MLMF step against
/// objects.
fn report_slopes(json: bool, grids: &[GridRow], rows: &[MlmfRow]) {
    for what in ["histogram update", "point-mass motion"] {
        for dims in [2, 3] {
            let s = slope(&grid_series(grids, what, dims));
            slope_line(json, &format!("{what} vs cells"), format!("{dims}D"), s);
        }
    }
    for dims in [2, 3] {
        for live in lives(dims) {
            for m in OBJECTS {
                let series = format!("{dims}D, {m} objects, live {live}^{dims}");
                let s = slope(&mlmf_series(rows, dims, m, live, step_time));
                slope_line(json, "MLMF step vs cells", series.clone(), s);
                let s = slope(&mlmf_series(rows, dims, m, live, marginals_time));
                slope_line(json, "MLMF marginals vs cells", series, s);
            }
        }
    }
    for dims in [2, 3] {
        let sides: &[usize] = if dims == 2 { &SIDES_2D } else { &SIDES_3D };
        for &side in sides {
            for live in lives(dims) {
                let s = slope(&objects_series(rows, dims, side, live));
                let series = format!("{side}^{dims}, live {live}^{dims}");
                slope_line(json, "MLMF step vs objects", series, s);
            }
        }
    }
}

/// A series of a plot: its marker, its legend label and its points.
pub(crate) struct Series {
    pub(crate) mark: Mark,
    pub(crate) label: String,
    pub(crate) points: Points,
}

impl Series {
    /// A series labelled with its fitted slope.
    fn fitted(mark: Mark, label: &str, points: Points) -> Self {
        let label = format!("{label} slope {:.2}", slope(&points));
        Series {
            mark,
            label,
            points,
        }
    }
}

/// The marker of an object count: one shape per count, in every MLMF plot.
fn object_mark(m: usize, colour: plotters::style::RGBColor) -> Mark {
    match m {
        1 => Mark::Circle(colour),
        4 => Mark::Triangle(colour),
        16 => Mark::Frame(colour),
        _ => Mark::Cross(colour),
    }
}

/// The colour of the small and the large live region, in every MLMF plot.
fn live_colour(large: bool) -> plotters::style::RGBColor {
    super::support::colour(if large { 0.85 } else { 0.45 })
}

/// The colour of a dimension, in the plots against grid size or objects of both dimensions.
fn dims_colour(d: usize) -> plotters::style::RGBColor {
    super::support::colour(if d == 2 { 0.45 } else { 0.85 })
}

/// Draws the sweep's plots.
fn draw(
    dir: &Path,
    grids: &[GridRow],
    rows: &[MlmfRow],
    mlmf: &[(f64, f64)],
    joint: &[(f64, f64)],
) -> Res {
    draw_grid_updates(dir, grids)?;
    for dims in [2usize, 3] {
        draw_mlmf_vs_cells(dir, rows, dims)?;
    }
    draw_vs_objects(dir, rows)?;
    draw_vs_joint(dir, mlmf, joint)
}

/// The grid filters' update against the number of cells, both dimensions.
fn draw_grid_updates(dir: &Path, grids: &[GridRow]) -> Res {
    let mut series = Vec::new();
    for dims in [2, 3] {
        series.push(Series::fitted(
            Mark::Circle(dims_colour(dims)),
            &format!("histogram update, {dims}D:"),
            grid_series(grids, "histogram update", dims),
        ));
        series.push(Series::fitted(
            Mark::Triangle(dims_colour(dims)),
            &format!("point-mass motion, {dims}D:"),
            grid_series(grids, "point-mass motion", dims),
        ));
    }
    plot(
        &dir.join("grid_updates_vs_cells.png"),
        "Grid filters: cost of an update against grid size (one core)",
        ("grid cells (log10)", "seconds per update (log10)"),
        &series,
        2,
    )
}

/// The MLMF's step and its object marginals against the number of cells, in one dimension:
/// one series per live region and number of objects.
fn draw_mlmf_vs_cells(dir: &Path, rows: &[MlmfRow], dims: usize) -> Res {
    for (file, title, value, y) in [
        (
            format!("mlmf_step_{dims}d.png"),
            format!("MLMF step (move + readings) against grid size, {dims}D"),
            step_time as fn(&MlmfRow) -> Option<f64>,
            "seconds per step (log10)",
        ),
        (
            format!("mlmf_marginals_{dims}d.png"),
            format!("MLMF: every object marginal against grid size, {dims}D"),
            marginals_time,
            "seconds for all marginals (log10)",
        ),
    ] {
        let mut series = Vec::new();
        for (k, &live) in lives(dims).iter().enumerate() {
            for m in OBJECTS {
                let points = mlmf_series(rows, dims, m, live, value);
                if points.is_empty() {
                    continue;
                }
                series.push(Series::fitted(
                    object_mark(m, live_colour(k == 1)),
                    &format!("{m} obj., start in {live}^{dims}:"),
                    points,
                ));
            }
        }
        plot(
            &dir.join(file),
            &title,
            ("grid cells (log10)", y),
            &series,
            2,
        )?;
    }
    Ok(())
}

/// The MLMF step against the number of objects: the large live region on the smallest, a
/// middle and the largest grid of each dimension.
fn draw_vs_objects(dir: &Path, rows: &[MlmfRow]) -> Res {
    let mut series = Vec::new();
    let shapes = [Mark::Circle, Mark::Triangle, Mark::Frame];
    for (dims, sides, live) in [
        (2usize, [64usize, 256, 1024], LIVE_2D[1]),
        (3, [32, 64, 100], LIVE_3D[1]),
    ] {
        for (shape, side) in shapes.iter().zip(sides) {
            let points = objects_series(rows, dims, side, live);
            series.push(Series::fitted(
                shape(dims_colour(dims)),
                &format!("{side}^{dims}, start in {live}^{dims}:"),
                points,
            ));
        }
    }
    plot(
        &dir.join("mlmf_step_vs_objects.png"),
        "MLMF step (move + readings) against the number of objects",
        ("objects (log10)", "seconds per step (log10)"),
        &series,
        2,
    )
}

/// The MLMF against the joint histogram on the 8 x 8 room: a step and every marginal.
fn draw_vs_joint(dir: &Path, mlmf: &[(f64, f64)], joint: &[(f64, f64)]) -> Res {
    plot(
        &dir.join("mlmf_vs_joint.png"),
        "Cost of a step and all marginals, 8 x 8 room",
        ("objects", "seconds per step (log10)"),
        &[
            Series {
                mark: Mark::Circle(super::support::colour(0.55)),
                label: "MLMF".into(),
                points: mlmf.to_vec(),
            },
            Series {
                mark: Mark::Cross(super::support::colour(0.9)),
                label: "joint histogram".into(),
                points: joint.to_vec(),
            },
        ],
        2,
    )
}

/// A scatter-and-line plot of series of points on log10 axes, with a legend of `columns`
/// entries per row under it.
pub(crate) fn plot(
    path: &Path,
    title: &str,
    labels: (&str, &str),
    series: &[Series],
    columns: usize,
) -> Res {
    let all = series.iter().flat_map(|s| s.points.iter());
    let (mut x, mut y) = (
        (f64::INFINITY, f64::NEG_INFINITY),
        (f64::INFINITY, f64::NEG_INFINITY),
    );
    for &(px, py) in all {
        x = (x.0.min(px), x.1.max(px));
        y = (y.0.min(py), y.1.max(py));
    }
    if !x.0.is_finite() {
        return Ok(());
    }
    let (x, y) = ((x.0.floor(), x.1.ceil()), (y.0.floor(), y.1.ceil()));
    let columns = columns.max(1);
    let rows = series.len().div_ceil(columns);
    let height = 600 + 30 * rows as u32;
    let width = 1040;
    let fig = Figure::new(path, (width, height), title, "")?;
    let panel = Panel {
        origin: (120, 100),
        size: (820, 420),
        x,
        y,
    };
    panel.frame_scaled(&fig, "", labels, 1.0, 1.0)?;
    for s in series {
        let colour = match s.mark {
            Mark::Circle(c) | Mark::Triangle(c) | Mark::Cross(c) | Mark::Frame(c) => c,
            _ => super::support::colour(0.5),
        };
        panel.line(&fig, &s.points, colour, 2)?;
        for &p in &s.points {
            panel.mark(&fig, p, s.mark, 6)?;
        }
    }
    // One entry per slot, in columns of equal width.
    let column = (width as i32 - 80) / columns as i32;
    for (i, s) in series.iter().enumerate() {
        let (row, col) = ((i / columns) as i32, (i % columns) as i32);
        fig.legend(
            (40 + col * column, 580 + 30 * row),
            &[(s.mark, s.label.as_str())],
        )?;
    }
    fig.finish()
}
