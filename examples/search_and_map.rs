//! The search-and-map main job: an agent whose start is known only to a region (the lower-left
//! quarter) searches a 64x48 room by touch for four objects with uniform priors. The
//! Measurement Likelihood Memory Filter tracks the agent and every object from contact and
//! no-contact readings (exactly: the same marginals as the joint histogram, whose table would
//! have 3072^5 cells), the information-seeking planner of `haptic::policy`
//! ([`InformationSeeking`]) picks the moves, and the run prints its progress, a summary
//! (objects found, steps, entropies, time per filter step), and PNG pictures of the beliefs.
//! The example only wires the parts together: the simulated world (`haptic::sim`'s
//! [`GridWorld`]), the filter, the planner and the pictures.
//!
//! ```text
//! cargo run --release --example search_and_map              # built-in defaults
//! cargo run --release --example search_and_map -- --help    # options
//! ```
//!
//! Outputs (in `--out`, default `out/search_and_map`): `frame_NNNN.png` every `--frame-every`
//! steps and `final.png` (the agent's marginal, then one panel per object, on one logarithmic
//! colour scale; the true agent is a white square, true objects are cyan rings, each panel's
//! most likely cell is a red cross, and the grey line is the agent's true path), and
//! `scenario.json`, the run recorded in the scenario format, which `haptic replay` turns back
//! into the same final marginals.

use std::error::Error as StdError;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use clap::{Parser, ValueEnum};
use haptic::core::scenario::{Scenario, Step};
use haptic::mlmf::MeasurementMemoryFilter;
use haptic::policy::InformationSeeking;
use haptic::prelude::*;
use haptic::sim::grid_world::GridWorld;
use indicatif::{ProgressBar, ProgressStyle};
use plotters::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod support;
use support::figure::{Figure, Mark, Panel};
use support::text;

/// Search a room by touch for objects, tracking agent and objects with a Bayes filter.
#[derive(Parser, Debug)]
#[command(name = "search_and_map")]
struct Args {
    /// Seed of the world and the sensor noise.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Room width in cells.
    #[arg(long, default_value_t = 64)]
    width: usize,
    /// Room height in cells.
    #[arg(long, default_value_t = 48)]
    height: usize,
    /// Number of objects hidden in the room.
    #[arg(long, default_value_t = 4)]
    objects: usize,
    /// Largest number of steps.
    #[arg(long, default_value_t = 3000)]
    steps: usize,
    /// The filter: the MLMF, or the exact joint histogram (small rooms only).
    #[arg(long, value_enum, default_value_t = Backend::Mlmf)]
    backend: Backend,
    /// Output folder for pictures and the recorded scenario.
    #[arg(long, default_value = "out/search_and_map")]
    out: PathBuf,
    /// Write a frame every this many steps (0: only the final picture).
    #[arg(long, default_value_t = 100)]
    frame_every: usize,
    /// Contact sensor radius in cells.
    #[arg(long, default_value_t = 1)]
    radius: usize,
    /// Probability of a contact reading when touching.
    #[arg(long, default_value_t = 0.9)]
    p_detect: f64,
    /// Probability of a contact reading when not touching.
    #[arg(long, default_value_t = 0.02)]
    p_false: f64,
    /// How far ahead (in cells) the planner looks for informative places to touch.
    #[arg(long, default_value_t = 8)]
    reach: i64,
    /// An object counts as found when its marginal, and the agent's, put this much mass within
    /// one cell of their most likely cells.
    #[arg(long, default_value_t = 0.9)]
    found_mass: f64,
}

/// The filter backends the job can run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Backend {
    /// The Measurement Likelihood Memory Filter (exact, linear in the number of objects).
    Mlmf,
    /// The joint histogram (exact, a table of N^(M+1) cells).
    Joint,
}

/// Decades of probability the shared colour scale spans: `p <= 10^-DECADES` is darkest.
const DECADES: f64 = 4.0;
/// Markers, each with one meaning in every panel: the true agent, its path, true objects,
/// the most likely cell of the panel's marginal.
const AGENT: Mark = Mark::Frame(RGBColor(255, 255, 255));
const PATH_INK: RGBColor = RGBColor(140, 140, 140);
const OBJECT_INK: RGBColor = RGBColor(0, 230, 230);
const OBJECT: Mark = Mark::Circle(OBJECT_INK);
const MAP: Mark = Mark::Cross(RGBColor(255, 60, 60));

/// Draws the agent marginal and every object marginal side by side on one logarithmic colour
/// scale, with the true positions, the most likely cells and the agent's true path so far.
fn render(
    path: &Path,
    world: &GridWorld<2>,
    agent: &GridMarginal,
    objects: &[GridMarginal],
    trail: &[Cell],
    step: usize,
    found: &[bool],
) -> Result<(), Box<dyn StdError>> {
    let grid = world.grid();
    let (w, h) = (grid.width(), grid.height());
    let range = |n: usize| (0.0, n as f64);
    let pw = (12 * w.max(h)).clamp(200, 420) as i32;
    let ph = Panel::new((0, 0), pw, range(w), range(h)).size.1;
    let panels = 1 + objects.len() as i32;
    let cols = panels.min(3);
    let rows = (panels + cols - 1) / cols;
    let (left, top, gap_x, gap_y) = (90, 110, 100, 90);
    let bar_x = left + cols * (pw + gap_x) - gap_x + 30;
    let size = (
        (bar_x + 190) as u32,
        (top + rows * (ph + gap_y) + 30) as u32,
    );
    let n_found = found.iter().filter(|&&f| f).count();
    let f = Figure::new(
        path,
        size,
        &format!(
            "Search and map by touch: step {step}, {n_found} of {} objects found",
            objects.len()
        ),
        "the agent's and every object's marginal, on one log colour scale",
    )?;
    let tick = match w.max(h) {
        32.. => 16.0,
        12.. => 4.0,
        _ => 2.0,
    };
    let cell_px = pw / w.max(1) as i32;
    let trail: Vec<(f64, f64)> = trail.iter().map(|&c| centre(c)).collect();
    let marks = Marks {
        world,
        trail: &trail,
        found,
        r: (cell_px / 2 + 2).clamp(4, 10),
        tick,
    };
    for (k, marginal) in std::iter::once(agent).chain(objects).enumerate() {
        let k = k as i32;
        let panel = Panel::new(
            (
                left + (k % cols) * (pw + gap_x),
                top + (k / cols) * (ph + gap_y),
            ),
            pw,
            range(w),
            range(h),
        );
        draw_marginal(&f, &panel, k, marginal, &marks)?;
    }
    f.colour_bar(
        (bar_x, top),
        ph,
        (-DECADES, 0.0),
        DECADES as usize + 1,
        "log10 probability of a cell",
    )?;
    f.legend(
        (left, size.1 as i32 - 36),
        &[
            (AGENT, "true agent"),
            (OBJECT, "true object (numbered on the agent panel)"),
            (MAP, "most likely cell of the panel"),
            (Mark::Line(PATH_INK), "true path of the agent"),
        ],
    )?;
    f.finish()
}

/// The centre of a cell, in cells.
fn centre(c: Cell) -> (f64, f64) {
    (c.x() as f64 + 0.5, c.y() as f64 + 0.5)
}

/// What every panel of a picture marks: the true world, the agent's true path (cell centres),
/// which objects are found, the marker radius and the tick spacing.
struct Marks<'a> {
    world: &'a GridWorld<2>,
    trail: &'a [(f64, f64)],
    found: &'a [bool],
    r: i32,
    tick: f64,
}

/// Panel `k` (0: the agent, then the objects): the marginal on the shared log colour scale,
/// the true path, the true objects (numbered on the agent panel), the most likely cell, the
/// true agent, and the frame titled with the marginal's entropy.
fn draw_marginal(
    f: &Figure<'_>,
    panel: &Panel,
    k: i32,
    marginal: &GridMarginal,
    marks: &Marks<'_>,
) -> Result<(), Box<dyn StdError>> {
    let (world, r) = (marks.world, marks.r);
    let (w, h) = (world.grid().width(), world.grid().height());
    let shade = |p: f64| {
        if p > 0.0 {
            (p.log10() + DECADES) / DECADES
        } else {
            0.0
        }
    };
    panel.heat(f, (w, h), |x, y| {
        shade(marginal.at(Cell::new(x as usize, y as usize)))
    })?;
    panel.line(f, marks.trail, PATH_INK, 1)?;
    if k == 0 {
        for (m, &o) in world.objects().iter().enumerate() {
            panel.mark(f, centre(o), OBJECT, r)?;
            let (x, y) = panel.px(centre(o).0, centre(o).1);
            text(
                &f.area,
                (x + r + 2, y - r - 12),
                &m.to_string(),
                2,
                OBJECT_INK,
                false,
            )?;
        }
    } else {
        panel.mark(f, centre(world.objects()[k as usize - 1]), OBJECT, r)?;
    }
    panel.mark(f, centre(marginal.map_cell()), MAP, r - 1)?;
    panel.mark(f, centre(world.agent()), AGENT, r)?;
    let name = match k {
        0 => format!("agent, H = {:.2} nats", marginal.entropy()),
        k => format!(
            "object {}{}, H = {:.2} nats",
            k - 1,
            if marks.found[k as usize - 1] {
                " (found)"
            } else {
                ""
            },
            marginal.entropy()
        ),
    };
    panel.frame_scaled(f, &name, ("x (cells)", "y (cells)"), marks.tick, 1.0)
}

/// Mass of a marginal within Chebyshev distance 1 of `c`.
fn mass_near(m: &GridMarginal, c: Cell) -> f64 {
    let g = m.grid();
    let [xs, ys] = g.clip(c.0.map(|v| v as i64 - 1), c.0.map(|v| v as i64 + 1));
    ys.flat_map(|y| xs.clone().map(move |x| Cell::new(x, y)))
        .map(|c| m.at(c))
        .sum()
}

/// Prints a line above the progress bar, or plainly when the bar is hidden (no terminal).
fn say(bar: &ProgressBar, line: String) {
    if bar.is_hidden() {
        println!("{line}");
    } else {
        bar.println(line);
    }
}

fn main() -> Result<(), Box<dyn StdError>> {
    let args = Args::parse();
    let grid = Grid2::new(args.width, args.height)?;
    let sensor = ContactSensor::new(args.radius, args.p_detect, args.p_false)?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    std::fs::create_dir_all(&args.out)?;

    // The agent starts somewhere in the lower-left quarter of the room; it knows only that.
    let start_hi = Cell::new((args.width / 2).max(1) - 1, (args.height / 2).max(1) - 1);
    let agent_prior = GridMarginal::uniform_box(grid, Cell::new(0, 0), start_hi)?;
    let start = Cell::new(
        rng.random_range(0..=start_hi.x()),
        rng.random_range(0..=start_hi.y()),
    );
    let objects: Vec<Cell> = (0..args.objects)
        .map(|_| {
            Cell::new(
                rng.random_range(0..args.width),
                rng.random_range(0..args.height),
            )
        })
        .collect();
    let object_priors = vec![GridMarginal::uniform(grid); args.objects];
    let world = GridWorld::new(grid, sensor, start, objects)?;

    let job = Job {
        args: &args,
        world,
        agent_prior,
        object_priors,
    };
    match args.backend {
        Backend::Mlmf => {
            let f = MeasurementMemoryFilter::new(
                job.agent_prior.clone(),
                job.object_priors.clone(),
                sensor,
            )?;
            job.run(f, &mut rng, |f| f.memory_bytes())
        }
        Backend::Joint => {
            let f =
                JointHistogram::new(job.agent_prior.clone(), job.object_priors.clone(), sensor)?;
            job.run(f, &mut rng, |f| f.memory_bytes())
        }
    }
}

/// The job's world and priors, run with any SLAM filter over grid moves and readings.
struct Job<'a> {
    args: &'a Args,
    world: GridWorld<2>,
    agent_prior: GridMarginal,
    object_priors: Vec<GridMarginal>,
}

impl Job<'_> {
    /// Runs the search, driving `filter` through the core traits alone; `bytes` reports the
    /// filter's memory.
    fn run<F>(
        self,
        mut filter: F,
        rng: &mut ChaCha8Rng,
        bytes: impl Fn(&F) -> usize,
    ) -> Result<(), Box<dyn StdError>>
    where
        F: BayesFilter<2, State = Cell, Control = GridMove, Measurement = Reading> + SlamBelief<2>,
    {
        let Job {
            args,
            mut world,
            agent_prior,
            object_priors,
        } = self;
        let (grid, sensor) = (world.grid(), world.sensor());
        print_header(args, &world, bytes(&filter));

        let mut planner = InformationSeeking::new(grid, sensor, args.objects, args.reach)?;
        let bar = ProgressBar::new(args.steps as u64);
        bar.set_style(ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}")?);
        let mut progress = search(&mut filter, &mut world, &mut planner, args, &bar, rng)?;
        bar.finish_and_clear();

        let agent = filter.agent_marginal();
        let marginals = filter.object_marginals()?;
        render(
            &args.out.join("final.png"),
            &world,
            &agent,
            &marginals,
            &progress.trail,
            progress.steps_taken,
            &progress.found,
        )?;
        let recorded = std::mem::take(&mut progress.recorded);
        let scenario = Scenario::new(grid, agent_prior, object_priors, sensor, recorded)?;
        std::fs::write(args.out.join("scenario.json"), scenario.to_json())?;

        let end = End {
            agent: &agent,
            marginals: &marginals,
            log_evidence: filter.log_evidence(),
            bytes: bytes(&filter),
        };
        print_summary(args, &world, &progress, &end);
        Ok(())
    }
}

/// Prints the job's settings and the true world.
fn print_header(args: &Args, world: &GridWorld<2>, bytes: usize) {
    println!(
        "search_and_map: {}x{} room, {} objects, sensor radius {} (p_detect {}, p_false {}), {:?} filter ({:.2} MiB)",
        args.width,
        args.height,
        args.objects,
        args.radius,
        args.p_detect,
        args.p_false,
        args.backend,
        bytes as f64 / (1 << 20) as f64
    );
    println!(
        "true start {}, objects {:?}",
        world.agent(),
        world
            .objects()
            .iter()
            .map(|c| c.to_string())
            .collect::<Vec<_>>()
    );
}

/// What a search gathers: the agent's true path, which objects are found and where, the
/// recorded steps, the time spent in the filter, the marginals and the planner, and the steps
/// taken.
struct Progress {
    trail: Vec<Cell>,
    found: Vec<bool>,
    found_at: Vec<Option<Cell>>,
    recorded: Vec<Step>,
    filter_time: Duration,
    marginal_time: Duration,
    plan_time: Duration,
    steps_taken: usize,
}

impl Progress {
    /// Nothing found yet, the agent at `start`, `objects` objects to find.
    fn new(start: Cell, objects: usize) -> Self {
        Progress {
            trail: vec![start],
            found: vec![false; objects],
            found_at: vec![None; objects],
            recorded: Vec::new(),
            filter_time: Duration::ZERO,
            marginal_time: Duration::ZERO,
            plan_time: Duration::ZERO,
            steps_taken: 0,
        }
    }

    /// Judges afresh which objects are found at `step` (later evidence may overturn an early,
    /// wrong belief), announces the changes, and returns how many are found.
    fn judge(
        &mut self,
        step: usize,
        agent: &GridMarginal,
        marginals: &[GridMarginal],
        world: &GridWorld<2>,
        args: &Args,
        bar: &ProgressBar,
    ) -> usize {
        // An absolute position is only known once the agent knows where it is itself.
        let localised = mass_near(agent, agent.map_cell()) >= args.found_mass;
        for (m, o) in marginals.iter().enumerate() {
            let c = o.map_cell();
            let now = localised && mass_near(o, c) >= args.found_mass;
            if now && self.found_at[m] != Some(c) {
                say(
                    bar,
                    format!(
                        "step {step:4}: object {m} found at {c} (true {}, p = {:.3} within one cell)",
                        world.objects()[m],
                        mass_near(o, c)
                    ),
                );
            } else if !now && self.found[m] {
                say(
                    bar,
                    format!("step {step:4}: object {m} no longer located, searching again"),
                );
            }
            self.found[m] = now;
            self.found_at[m] = now.then_some(c);
        }
        self.found.iter().filter(|&&f| f).count()
    }
}

/// The search loop: filter the last move and reading, judge what is found, report, draw a
/// frame now and then, and (until everything is found) plan, move and sense.
fn search<F>(
    filter: &mut F,
    world: &mut GridWorld<2>,
    planner: &mut InformationSeeking,
    args: &Args,
    bar: &ProgressBar,
    rng: &mut ChaCha8Rng,
) -> Result<Progress, Box<dyn StdError>>
where
    F: BayesFilter<2, State = Cell, Control = GridMove, Measurement = Reading> + SlamBelief<2>,
{
    let mut progress = Progress::new(world.agent(), args.objects);
    // The first reading is taken where the agent stands.
    let mut reading = world.sense(rng);
    let mut mv = GridMove::shift(0, 0);
    for step in 0..args.steps {
        let t = Instant::now();
        filter.predict(&mv)?;
        filter.update(&reading)?;
        progress.filter_time += t.elapsed();
        progress.recorded.push(Step {
            motion: mv,
            reading: reading.clone(),
        });
        progress.steps_taken = step + 1;

        let t = Instant::now();
        let agent = filter.agent_marginal();
        let marginals = filter.object_marginals()?;
        progress.marginal_time += t.elapsed();
        let n_found = progress.judge(step, &agent, &marginals, world, args, bar);
        report(bar, step, &agent, &marginals, world, n_found, args);
        if args.frame_every > 0 && step % args.frame_every == 0 {
            render(
                &args.out.join(format!("frame_{step:04}.png")),
                world,
                &agent,
                &marginals,
                &progress.trail,
                step,
                &progress.found,
            )?;
        }
        if n_found == args.objects {
            break;
        }
        let t = Instant::now();
        let planned = planner.choose_from_marginals(&agent, &marginals, &progress.found, rng)?;
        progress.plan_time += t.elapsed();
        mv = world.try_move([planned.dx(), planned.dy()]);
        if progress.trail.last() != Some(&world.agent()) {
            progress.trail.push(world.agent());
        }
        reading = world.sense(rng);
    }
    Ok(progress)
}

/// The progress bar's message, and every 100 steps a progress line.
fn report(
    bar: &ProgressBar,
    step: usize,
    agent: &GridMarginal,
    marginals: &[GridMarginal],
    world: &GridWorld<2>,
    n_found: usize,
    args: &Args,
) {
    bar.set_message(format!(
        "agent MAP {} (true {}) H_agent {:.2} nats, found {n_found}/{}",
        agent.map_cell(),
        world.agent(),
        agent.entropy(),
        args.objects
    ));
    bar.inc(1);
    if step.is_multiple_of(100) {
        say(
            bar,
            format!(
                "step {step:4}: agent MAP {} (true {}), H_agent {:.3}, H_objects [{}], found {n_found}/{}",
                agent.map_cell(),
                world.agent(),
                agent.entropy(),
                marginals
                    .iter()
                    .map(|m| format!("{:.2}", m.entropy()))
                    .collect::<Vec<_>>()
                    .join(", "),
                args.objects
            ),
        );
    }
}

/// The filter's state at the end: the marginals, the log evidence and the memory (bytes).
struct End<'a> {
    agent: &'a GridMarginal,
    marginals: &'a [GridMarginal],
    log_evidence: f64,
    bytes: usize,
}

/// Prints the summary of a finished search.
fn print_summary(args: &Args, world: &GridWorld<2>, progress: &Progress, end: &End<'_>) {
    let (agent, steps_taken) = (end.agent, progress.steps_taken);
    let n_found = progress.found.iter().filter(|&&f| f).count();
    let correct = (0..args.objects)
        .filter(|&m| {
            progress.found_at[m].is_some_and(|c: Cell| c.chebyshev(world.objects()[m]) <= 1)
        })
        .count();
    println!("summary:");
    println!("  steps             {steps_taken}");
    println!(
        "  objects found     {n_found}/{} ({correct} within one cell of the truth)",
        args.objects
    );
    println!(
        "  agent             MAP {} (true {}), entropy {:.3} nats",
        agent.map_cell(),
        world.agent(),
        agent.entropy()
    );
    for (m, o) in end.marginals.iter().enumerate() {
        println!(
            "  {:<18}MAP {} (true {}), p(MAP) {:.3}, entropy {:.3} nats",
            format!("object {m}"),
            o.map_cell(),
            world.objects()[m],
            o.at(o.map_cell()),
            o.entropy()
        );
    }
    println!("  log evidence      {:.3}", end.log_evidence);
    println!(
        "  filter memory     {:.2} MiB",
        end.bytes as f64 / (1 << 20) as f64
    );
    let per = |d: Duration| d.as_secs_f64() * 1e3 / steps_taken.max(1) as f64;
    println!(
        "  time per step     filter {:.3} ms (move + readings), marginals {:.3} ms (agent + objects), planner {:.3} ms",
        per(progress.filter_time),
        per(progress.marginal_time),
        per(progress.plan_time)
    );
    println!(
        "  pictures          {}",
        args.out.join("final.png").display()
    );
    println!(
        "  recorded run      {} (replay with `haptic replay`)",
        args.out.join("scenario.json").display()
    );
}
