//! Localising a hand by touch on a table, in 3D: the thesis's table task (chapter 3). A point-mass
//! belief over a 50 x 50 x 50 cm volume of 1 cm cells (125,000 states, as in section 3.5.2) tracks
//! a blindfolded hand that lowers itself onto the table top, slides along the top to the back
//! edge and follows that edge to a corner. Every step the filter predicts with the measured
//! displacement (the true one plus a little Gaussian noise) and updates with the thesis's feature
//! sensing: the corner / edge / surface / air vector of eq. 3.3 and the likelihood
//! `1 - JSD(y || y_hat)` (section 3.4).
//!
//! The likelihood over the 125,000 cells comes from a [`FeatureField`]: the feature vectors
//! expected at the cell centres, computed once for the table and the grid, of which only a few
//! thousand are distinct; a reading then costs one divergence per distinct vector and one
//! look-up per cell, and gives the same values, bit for bit, as evaluating the reading at
//! every cell centre (so the same beliefs as `pmf.update_log_likelihood(&sensor.reading(y))`).
//!
//! ```text
//! cargo run --release --example table_localisation_3d              # built-in defaults
//! cargo run --release --example table_localisation_3d -- --help    # options
//! ```
//!
//! The run prints one line per step (the felt feature and the entropy of the belief) and writes
//! PNG slices of the belief through the true hand to `--out` (default
//! `out/table_localisation_3d/`): one at the start and one each time a new feature is first felt
//! (surface, edge, corner), and the final belief. The belief starts uniform over the volume
//! above the table's height ("on top of the table", figure 3.3).

use std::error::Error as StdError;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use clap::Parser;
use haptic::core::argmax;
use haptic::core::sensing::{BoxWorld, Feature, FeatureField, FeatureSensor, FeatureVector};
use haptic::pmf::{PmfConfig, PointMassFilter};
use haptic::prelude::*;
use haptic::sim::table::{PointMassTableSearch, TableScene};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use plotters::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

mod support;
use support::figure::{Figure, Mark};
use support::{colour, text, text_width};

/// Localise a hand by touch on a table with a 3D point-mass filter.
#[derive(Parser, Debug)]
#[command(name = "table_localisation_3d")]
struct Args {
    /// Seed of the motion noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Cells (1 cm) along each side of the cubic belief volume; the table scales with it.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u16).range(12..=128))]
    size: u16,
    /// Largest number of steps (the scripted search takes about `1.1 * size`).
    #[arg(long, default_value_t = 80)]
    steps: usize,
    /// Output folder for the pictures.
    #[arg(long, default_value = "out/table_localisation_3d")]
    out: PathBuf,
    /// Standard deviation of the displacement measurement noise per axis and step, in cm.
    #[arg(long, default_value_t = 0.1)]
    noise_cm: f64,
    /// Sensing range beta of eq. 3.3, per cm (3: a feature 1 cm away is felt with p = 1.2e-4).
    #[arg(long, default_value_t = 3.0)]
    beta_per_cm: f64,
}

/// Side of a cell in metres.
const CELL: f64 = PointMassTableSearch::CELL;
/// Steps the hand rests on the corner at the end.
const HOLD: usize = 5;

/// What the scripted hand is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    /// Lowering itself until it touches the table.
    Descend,
    /// Sliding along the top (+y) until it feels the back edge.
    Slide,
    /// Following the edge (+x) until it feels the corner.
    Follow,
    /// Resting on the corner.
    Hold,
}

impl Phase {
    /// The commanded displacement of one step.
    fn command(self) -> Vector3 {
        match self {
            Phase::Descend => Vector3::new(0.0, 0.0, -CELL),
            Phase::Slide => Vector3::new(0.0, CELL, 0.0),
            Phase::Follow => Vector3::new(CELL, 0.0, 0.0),
            Phase::Hold => Vector3::zeros(),
        }
    }

    /// The next phase once `felt` is sensed.
    fn next(self, felt: Feature) -> Phase {
        match (self, felt) {
            (Phase::Descend, Feature::Surface | Feature::Edge | Feature::Corner) => Phase::Slide,
            (Phase::Slide, Feature::Edge | Feature::Corner) => Phase::Follow,
            (Phase::Follow, Feature::Corner) => Phase::Hold,
            (p, _) => p,
        }
    }
}

/// One standard normal draw: the first of a Box-Muller pair (the library's draw order).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    haptic::policy::random::normal_pair(rng).0
}

fn main() -> Result<(), Box<dyn StdError>> {
    let args = Args::parse();
    if !(args.noise_cm.is_finite() && args.noise_cm >= 0.0) {
        return Err("--noise-cm must be finite and non-negative".into());
    }
    let scene = TableScene::new(args.size as usize)?;
    let sensor = FeatureSensor::new(BoxWorld::new(vec![scene.table]), args.beta_per_cm / CELL)?;
    std::fs::create_dir_all(&args.out)?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);

    let sigma = args.noise_cm * CELL;
    let mut pmf = prior_filter(&scene, sigma)?;
    // The expected feature vectors of every cell centre, once (the log-likelihoods of a
    // reading are then the values the reading has at the cell centres, so the posterior is
    // the same, bit for bit, as `update_log_likelihood(&sensor.reading(y))`).
    let built = Instant::now();
    let field = FeatureField::new(&sensor, scene.frame)?;
    let field_time = built.elapsed();

    print_header(&args, &scene);
    let run = search(&args, &scene, &sensor, &field, &mut pmf, &mut rng, sigma)?;

    let steps = run.steps;
    let err = (pmf.map_estimate() - run.hand).norm() / CELL;
    println!(
        "done: {steps} steps in {:.2} s ({:.1} ms per predict + update), final entropy {:.3} nats, \
         MAP {:.1} cm from the true hand",
        run.total.as_secs_f64(),
        1e3 * run.filter_time.as_secs_f64() / steps.max(1) as f64,
        pmf.entropy(),
        err
    );
    println!(
        "feature field: {} distinct expected vectors over {} cells, built once in {:.1} ms",
        field.distinct(),
        field.len(),
        1e3 * field_time.as_secs_f64()
    );
    for p in &run.pictures {
        println!("wrote {}", p.display());
    }
    Ok(())
}

/// The filter at the start: uniform over every cell at or above the table top's height, with
/// motion noise `sigma` (metres).
fn prior_filter(scene: &TableScene, sigma: f64) -> Result<PointMassFilter<3>, Box<dyn StdError>> {
    let grid = scene.frame.grid();
    let n = scene.side;
    let prior = GridMarginal::uniform_box(
        grid,
        Cell::at([0, 0, scene.top_layer]),
        Cell::at([n - 1; 3]),
    )?;
    let config = PmfConfig {
        sigma0: sigma,
        ..PmfConfig::default()
    };
    Ok(PointMassFilter::new(scene.frame, prior, config)?)
}

/// Prints the run's settings and the header of the step lines.
fn print_header(args: &Args, scene: &TableScene) {
    let n = scene.side;
    let (lo, hi) = (scene.table.min(), scene.table.max());
    println!(
        "table_localisation_3d: {n}^3 cells of 1 cm ({} states), table top {:.0} x {:.0} cm at \
         height {:.1} cm, beta = {} / cm, motion noise {} cm, seed {}",
        scene.frame.grid().len(),
        (hi.x - lo.x) / CELL,
        (hi.y - lo.y) / CELL,
        hi.z / CELL,
        args.beta_per_cm,
        args.noise_cm,
        args.seed
    );
    println!(
        "step  phase    felt     [corner   edge    surface  air   ]  entropy (nats)  MAP error (cm)"
    );
}

/// What a scripted search leaves: the true hand at the end, the steps taken, the pictures
/// written, and the time spent in the filter and in all.
struct Run {
    hand: Point3,
    steps: usize,
    pictures: Vec<PathBuf>,
    filter_time: Duration,
    total: Duration,
}

/// Runs the scripted search: each step the true hand moves, the filter predicts with the
/// measured displacement (noise `sigma`) and updates with the feature felt; a picture at the
/// start, whenever a feature is first felt, and at the end.
fn search(
    args: &Args,
    scene: &TableScene,
    sensor: &FeatureSensor<3>,
    field: &FeatureField<3>,
    pmf: &mut PointMassFilter<3>,
    rng: &mut ChaCha8Rng,
    sigma: f64,
) -> Result<Run, Box<dyn StdError>> {
    let mut log_likelihood = vec![0.0; field.len()];
    let mut hand = scene.start;
    let mut phase = Phase::Descend;
    let mut felt = Feature::strongest(&sensor.expected(hand));
    let mut pictures = vec![render_step(&args.out, scene, pmf, hand, 0, felt, "prior")?];
    let mut first_felt = vec![felt];
    report(0, phase, felt, &sensor.expected(hand), pmf, hand);

    let bar = ProgressBar::with_draw_target(Some(args.steps as u64), ProgressDrawTarget::hidden());
    bar.set_style(ProgressStyle::with_template(
        "{bar:40} {pos}/{len} steps {elapsed}",
    )?);
    let started = Instant::now();
    let mut filter_time = Duration::ZERO;
    let mut held = 0;
    let mut steps = 0;
    for step in 1..=args.steps {
        if phase == Phase::Hold {
            if held == HOLD {
                break;
            }
            held += 1;
        }
        // The true hand moves (stopped by the table); the filter gets the measured displacement.
        let next = sensor.world().guarded_move(hand, phase.command())?;
        let measured = (next - hand) + Vector3::from_fn(|_, _| sigma * normal(rng));
        hand = next;
        let y = sensor.expected(hand);
        felt = Feature::strongest(&y);

        let t = Instant::now();
        pmf.predict(&measured)?;
        field.log_likelihoods_into(&y, &mut log_likelihood)?;
        pmf.update_log_likelihoods(&log_likelihood)?;
        filter_time += t.elapsed();
        steps = step;

        bar.suspend(|| report(step, phase, felt, &y, pmf, hand));
        if !first_felt.contains(&felt) {
            first_felt.push(felt);
            let name = felt.name();
            pictures.push(render_step(&args.out, scene, pmf, hand, step, felt, name)?);
        }
        phase = phase.next(felt);
        bar.inc(1);
        if bar.is_hidden() && started.elapsed() > Duration::from_secs(2) {
            bar.set_draw_target(ProgressDrawTarget::stderr());
        }
    }
    bar.finish_and_clear();
    pictures.push(render_step(
        &args.out, scene, pmf, hand, steps, felt, "final",
    )?);
    Ok(Run {
        hand,
        steps,
        pictures,
        filter_time,
        total: started.elapsed(),
    })
}

/// Prints one step's line.
fn report(
    step: usize,
    phase: Phase,
    felt: Feature,
    y: &FeatureVector,
    pmf: &PointMassFilter<3>,
    hand: Point3,
) {
    let phase = format!("{phase:?}").to_lowercase();
    println!(
        "{step:>4}  {phase:<7}  {:<7}  [{:.3}  {:.3}  {:.3}  {:.3}]  {:>14.3}  {:>14.1}",
        felt.name(),
        y[0],
        y[1],
        y[2],
        y[3],
        pmf.entropy(),
        (pmf.map_estimate() - hand).norm() / CELL
    );
}

/// Decades below the belief's peak shown by the colour scale.
const DECADES: f64 = 6.0;
const INK: RGBColor = RGBColor(230, 230, 230);
const PAPER: RGBColor = RGBColor(24, 24, 28);
const TABLE_INK: RGBColor = RGBColor(120, 220, 255);
const MAP_INK: RGBColor = RGBColor(80, 255, 120);

/// One slice panel: `value(i, j)` is the probability at horizontal index `i`, vertical index
/// `j` (0 at the bottom).
struct Panel<'a> {
    title: String,
    x_label: &'static str,
    y_label: &'static str,
    value: &'a dyn Fn(usize, usize) -> f64,
    /// The table's outline in the panel, in cm: (left, bottom, right, top).
    table: Option<(f64, f64, f64, f64)>,
    hand: (f64, f64),
    map: Option<(f64, f64)>,
}

/// Writes `step_NNN_<name>.png`: the slices of the belief through the true hand, from above
/// (z = the hand's layer) and from the side (y = the hand's row), on a log colour scale.
fn render_step(
    out: &Path,
    scene: &TableScene,
    pmf: &PointMassFilter<3>,
    hand: Point3,
    step: usize,
    felt: Feature,
    name: &str,
) -> Result<PathBuf, Box<dyn StdError>> {
    let path = out.join(format!("step_{step:03}_{name}.png"));
    let n = scene.side;
    let mass = pmf.mass();
    let peak = mass.iter().copied().fold(0.0, f64::max);
    let grid = scene.frame.grid();
    let at = |x: usize, y: usize, z: usize| mass[grid.index_inside(Cell::at([x, y, z]))];
    // The hand stays in the volume (it starts there and only ever slides along the table).
    let hc = scene
        .frame
        .cell_from_world(&hand)
        .ok_or("the hand left the volume")?;
    let mc = grid.cell_inside(argmax(mass));
    let cm = |v: f64| v / CELL;
    let (lo, hi) = (scene.table.min(), scene.table.max());
    let top_view = |i: usize, j: usize| at(i, j, hc.z());
    let side_view = |i: usize, j: usize| at(i, hc.y(), j);
    // The side slice covers y in [hc.y, hc.y + 1) cm: it cuts the table if that meets its depth.
    let cuts = hc.y() as f64 * CELL <= hi.y && (hc.y() + 1) as f64 * CELL >= lo.y;
    let panels = [
        Panel {
            title: format!("from above: slice z = {} cm", hc.z()),
            x_label: "x (cm)",
            y_label: "y (cm)",
            value: &top_view,
            table: Some((cm(lo.x), cm(lo.y), cm(hi.x), cm(hi.y))),
            hand: (cm(hand.x), cm(hand.y)),
            map: (mc.z() == hc.z()).then(|| (mc.x() as f64 + 0.5, mc.y() as f64 + 0.5)),
        },
        Panel {
            title: format!("from the side: slice y = {} cm", hc.y()),
            x_label: "x (cm)",
            y_label: "z (cm)",
            value: &side_view,
            table: cuts.then(|| (cm(lo.x), cm(lo.z).max(0.0), cm(hi.x), cm(hi.z))),
            hand: (cm(hand.x), cm(hand.z)),
            map: (mc.y() == hc.y()).then(|| (mc.x() as f64 + 0.5, mc.z() as f64 + 0.5)),
        },
    ];

    let layout = Layout::new(n);
    let root = BitMapBackend::new(&path, (layout.width, layout.height)).into_drawing_area();
    root.fill(&PAPER)?;
    draw_titles(&root, &layout, pmf, hand, step, felt)?;
    for (k, panel) in panels.iter().enumerate() {
        draw_panel(&root, &layout, k, panel, peak)?;
    }
    draw_key(root, &layout)?;
    Ok(path)
}

/// The drawing area of a picture.
type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

/// Where the parts of a picture go, for a volume of `n` cells a side (pixels).
struct Layout {
    n: usize,
    cell_px: i32,
    marker: i32,
    tick: usize,
    /// Side of a panel.
    side: i32,
    left: i32,
    top: i32,
    gap: i32,
    bar_x: i32,
    width: u32,
    height: u32,
}

impl Layout {
    fn new(n: usize) -> Self {
        let cell_px = (440 / n as i32).max(3);
        let marker = (cell_px * 3 / 2).clamp(6, 14);
        let tick = if n >= 30 { 10 } else { 5 };
        let side = n as i32 * cell_px;
        let (left, top, gap) = (80, 110, 110);
        let bar_x = left + 2 * side + gap + 30;
        let width = (bar_x + 140) as u32;
        let height = (top + side + 130) as u32;
        Layout {
            n,
            cell_px,
            marker,
            tick,
            side,
            left,
            top,
            gap,
            bar_x,
            width,
            height,
        }
    }

    /// The top-left corner of panel `k`.
    fn origin(&self, k: usize) -> (i32, i32) {
        (self.left + k as i32 * (self.side + self.gap), self.top)
    }

    /// (cm, cm) in panel `k` -> pixel.
    fn px(&self, k: usize, x: f64, y: f64) -> (i32, i32) {
        let (ox, oy) = self.origin(k);
        (
            ox + (x * self.cell_px as f64).round() as i32,
            oy + self.side - (y * self.cell_px as f64).round() as i32,
        )
    }
}

/// The picture's title and subtitle.
fn draw_titles(
    root: &Area<'_>,
    layout: &Layout,
    pmf: &PointMassFilter<3>,
    hand: Point3,
    step: usize,
    felt: Feature,
) -> Result<(), Box<dyn StdError>> {
    let n = layout.n;
    let width = layout.width;
    let title = format!("3D table localisation by touch: step {step}, felt {felt}",);
    text(
        root,
        ((width as i32 - text_width(&title, 3)) / 2, 14),
        &title,
        3,
        INK,
        false,
    )?;
    let sub = format!(
        "point-mass belief over {n}^3 cells of 1 cm, entropy {:.2} nats, MAP {:.1} cm from the hand",
        pmf.entropy(),
        (pmf.map_estimate() - hand).norm() / CELL
    );
    text(
        root,
        ((width as i32 - text_width(&sub, 2)) / 2, 48),
        &sub,
        2,
        INK,
        false,
    )
}

/// Panel `k`: the slice's cells on the log colour scale (relative to `peak`), the table, the
/// MAP estimate, the true hand, the frame and the labels.
fn draw_panel(
    root: &Area<'_>,
    layout: &Layout,
    k: usize,
    panel: &Panel<'_>,
    peak: f64,
) -> Result<(), Box<dyn StdError>> {
    let n = layout.n;
    let px = |x: f64, y: f64| layout.px(k, x, y);
    for j in 0..n {
        for i in 0..n {
            let p = (panel.value)(i, j);
            let t = if p > 0.0 && peak > 0.0 {
                1.0 + (p / peak).log10() / DECADES
            } else {
                0.0
            };
            let (x0, y1) = px(i as f64, j as f64);
            let (x1, y0) = px(i as f64 + 1.0, j as f64 + 1.0);
            root.draw(&Rectangle::new([(x0, y0), (x1, y1)], colour(t).filled()))?;
        }
    }
    if let Some((x0, y0, x1, y1)) = panel.table {
        root.draw(&Rectangle::new(
            [px(x0, y1), px(x1, y0)],
            TABLE_INK.stroke_width(1),
        ))?;
    }
    if let Some((x, y)) = panel.map {
        let (x, y) = px(x, y);
        let r = layout.marker;
        root.draw(&PathElement::new(
            vec![(x - r, y - r), (x + r, y + r)],
            MAP_INK.stroke_width(3),
        ))?;
        root.draw(&PathElement::new(
            vec![(x - r, y + r), (x + r, y - r)],
            MAP_INK.stroke_width(3),
        ))?;
    }
    let (hx, hy) = px(panel.hand.0, panel.hand.1);
    root.draw(&Circle::new((hx, hy), layout.marker, WHITE.stroke_width(3)))?;
    draw_frame(root, layout, k, panel)
}

/// Panel `k`'s frame, ticks every 10 (small volumes: 5) cm, labels and title.
fn draw_frame(
    root: &Area<'_>,
    layout: &Layout,
    k: usize,
    panel: &Panel<'_>,
) -> Result<(), Box<dyn StdError>> {
    let (ox, oy) = layout.origin(k);
    let side = layout.side;
    let px = |x: f64, y: f64| layout.px(k, x, y);
    root.draw(&Rectangle::new(
        [(ox, oy), (ox + side, oy + side)],
        INK.stroke_width(1),
    ))?;
    for v in (0..=layout.n).step_by(layout.tick) {
        let (tx, ty) = px(v as f64, 0.0);
        root.draw(&PathElement::new(vec![(tx, ty), (tx, ty + 6)], INK))?;
        let s = v.to_string();
        text(
            root,
            (tx - text_width(&s, 2) / 2, ty + 10),
            &s,
            2,
            INK,
            false,
        )?;
        let (lx, ly) = px(0.0, v as f64);
        root.draw(&PathElement::new(vec![(lx - 6, ly), (lx, ly)], INK))?;
        text(
            root,
            (lx - 10 - text_width(&s, 2), ly - 7),
            &s,
            2,
            INK,
            false,
        )?;
    }
    text(
        root,
        (
            ox + (side - text_width(panel.x_label, 2)) / 2,
            oy + side + 34,
        ),
        panel.x_label,
        2,
        INK,
        false,
    )?;
    text(
        root,
        (ox - 62, oy + (side + text_width(panel.y_label, 2)) / 2),
        panel.y_label,
        2,
        INK,
        true,
    )?;
    text(
        root,
        (ox + (side - text_width(&panel.title, 2)) / 2, oy - 26),
        &panel.title,
        2,
        INK,
        false,
    )
}

/// The colour bar (log10 of the cell probability relative to the belief's peak) and the
/// legend; finishes the picture.
fn draw_key(root: Area<'_>, layout: &Layout) -> Result<(), Box<dyn StdError>> {
    let (top, side) = (layout.top, layout.side);
    let figure = Figure::on(root, (layout.width as i32, layout.height as i32));
    figure.colour_bar(
        (layout.bar_x, top),
        side,
        (-DECADES, 0.0),
        DECADES as usize + 1,
        "log10 p / p max",
    )?;
    let map_label = "MAP estimate (in this slice)";
    let table_label = "table (top outline, side section)";
    figure.legend(
        (layout.left, top + side + 80),
        &[
            (Mark::Circle(WHITE), "true hand"),
            (Mark::Cross(MAP_INK), map_label),
            (Mark::Outline(TABLE_INK), table_label),
        ],
    )?;
    figure.finish()
}
