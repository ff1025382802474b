//! The search-and-map main job: an agent whose start is known only to a region (the lower-left
//! quarter) searches a 64x48 room by touch for four objects with uniform priors. The
//! Measurement Likelihood Memory Filter tracks the agent and every object from contact and
//! no-contact readings (exactly: the same marginals as the joint histogram, whose table would
//! have 3072^5 cells), an information-seeking planner picks the moves, and the run prints its
//! progress, a summary (objects found, steps, entropies, time per filter step), and PNG
//! pictures of the beliefs.
//!
//! ```text
//! cargo run --release --example search_and_map              # built-in defaults
//! cargo run --release --example search_and_map -- --help    # options
//! ```
//!
//! Outputs (in `--out`, default `out/search_and_map`): `frame_NNNN.png` every `--frame-every`
//! steps and `final.png` (agent marginal, then one panel per object; the true agent is a white
//! square, true objects are rings), and `scenario.json`, the run recorded in the scenario
//! format, which `haptic replay` turns back into the same final marginals.

use std::error::Error as StdError;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use clap::{Parser, ValueEnum};
use haptic::core::scenario::{Scenario, Step};
use haptic::mlmf::MeasurementMemoryFilter;
use haptic::prelude::*;
use indicatif::{ProgressBar, ProgressStyle};
use plotters::prelude::*;
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod support;
use support::{colour, text, text_width};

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

/// The true world the simulated agent lives in.
struct World {
    grid: Grid2,
    sensor: ContactSensor,
    agent: Cell,
    objects: Vec<Cell>,
}

impl World {
    /// Moves the agent by `(dx, dy)`; at a wall it stays put. Returns the measured move.
    fn step(&mut self, dx: i64, dy: i64) -> GridMove {
        match self.grid.offset(self.agent, [dx, dy]) {
            Some(c) => {
                self.agent = c;
                GridMove::shift(dx, dy)
            }
            None => GridMove::shift(0, 0),
        }
    }

    /// Samples one reading of every object and of the four walls.
    fn sense(&self, rng: &mut impl Rng) -> Reading {
        let mut read = |touching: bool| {
            let p = if touching {
                self.sensor.p_detect()
            } else {
                self.sensor.p_false()
            };
            Some(rng.random_bool(p))
        };
        let contacts = self
            .objects
            .iter()
            .map(|&o| read(self.sensor.in_contact(self.agent, o)))
            .collect();
        let mut walls = WallReadings::NONE;
        for w in Wall::all(2) {
            walls.set(w, read(self.grid.touches(self.agent, w)));
        }
        Reading { contacts, walls }
    }
}

/// Binary entropy in nats.
fn h2(p: f64) -> f64 {
    haptic::core::logspace::entropy(&[p, 1.0 - p])
}

/// Information-seeking planner over the filter's marginals.
///
/// It looks at every displacement `d` within `reach` cells of the agent: from the agent's most
/// likely hypotheses (at most [`Planner::HYPOTHESES`] cells), and each unfound object's
/// marginal, it predicts the probability of touching that object and each wall at `d`, and
/// values `d` by the expected information of those readings (mutual information of a binary
/// reading with the contact) per step of travel. The agent takes one step towards the best
/// `d`. Touches where an unfound object is likely are worth most (seeking the object); wall
/// readings are worth most where the agent is unsure of its own position (exploring where the
/// belief is uncertain).
struct Planner {
    grid: Grid2,
    sensor: ContactSensor,
    reach: i64,
    /// Per-cell probability that object m lies within the footprint.
    near: Vec<Vec<f64>>,
    prefix: Vec<f64>,
    last: (i64, i64),
}

impl Planner {
    /// How many agent hypotheses the planner looks at.
    const HYPOTHESES: usize = 64;

    fn new(grid: Grid2, sensor: ContactSensor, objects: usize, reach: i64) -> Self {
        Planner {
            grid,
            sensor,
            reach,
            near: vec![vec![0.0; grid.len()]; objects],
            prefix: vec![0.0; (grid.width() + 1) * (grid.height() + 1)],
            last: (0, 0),
        }
    }

    /// `near[m](a) = sum of p over the footprint square around a`, by a summed-area table.
    fn box_filter(&mut self, p: &[f64], m: usize) {
        let (w, h) = (self.grid.width(), self.grid.height());
        let r = self.sensor.radius();
        let pw = w + 1;
        for y in 0..h {
            let mut row = 0.0;
            for x in 0..w {
                row += p[y * w + x];
                self.prefix[(y + 1) * pw + x + 1] = self.prefix[y * pw + x + 1] + row;
            }
        }
        for y in 0..h {
            let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
            for x in 0..w {
                let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
                let s = self.prefix[y1 * pw + x1]
                    - self.prefix[y0 * pw + x1]
                    - self.prefix[y1 * pw + x0]
                    + self.prefix[y0 * pw + x0];
                self.near[m][y * w + x] = s.max(0.0);
            }
        }
    }

    fn choose(
        &mut self,
        agent: &GridMarginal,
        objects: &[GridMarginal],
        found: &[bool],
        rng: &mut impl Rng,
    ) -> (i64, i64) {
        let (pd, pf) = (self.sensor.p_detect(), self.sensor.p_false());
        let info =
            |p: f64| (h2(pd * p + pf * (1.0 - p)) - (p * h2(pd) + (1.0 - p) * h2(pf))).max(0.0);
        let unfound: Vec<usize> = (0..objects.len()).filter(|&m| !found[m]).collect();
        for &m in &unfound {
            self.box_filter(objects[m].mass(), m);
        }
        // The agent's most likely cells.
        let mut hyp: Vec<(f64, Cell)> = agent
            .mass()
            .iter()
            .enumerate()
            .filter(|p| *p.1 > 0.0)
            .map(|(i, &p)| (p, self.grid.cell_inside(i)))
            .collect();
        hyp.sort_by(|a, b| b.0.total_cmp(&a.0));
        hyp.truncate(Self::HYPOTHESES);
        // Candidates: every displacement within reach, and the single best place anywhere to
        // touch an unfound object (most footprint mass per step of travel).
        let here = agent.map_cell();
        let mut candidates: Vec<(i64, i64)> =
            Vec::with_capacity((2 * self.reach as usize + 1).pow(2) + 1);
        for dy in -self.reach..=self.reach {
            for dx in -self.reach..=self.reach {
                if (dx, dy) != (0, 0) {
                    candidates.push((dx, dy));
                }
            }
        }
        if !unfound.is_empty() {
            let mut far = (0.0, here);
            for c in self.grid.cells() {
                let i = self.grid.index_inside(c);
                let mass: f64 = unfound.iter().map(|&m| self.near[m][i]).sum();
                let value = mass / (1.0 + here.chebyshev(c) as f64);
                if value > far.0 {
                    far = (value, c);
                }
            }
            let d = (
                far.1.x() as i64 - here.x() as i64,
                far.1.y() as i64 - here.y() as i64,
            );
            if d.0.abs().max(d.1.abs()) > self.reach {
                candidates.push(d);
            }
        }
        let mut best = (f64::NEG_INFINITY, (0, 0));
        let mut touch = vec![0.0; unfound.len()];
        for &(dx, dy) in &candidates {
            let (mut kept, mut total) = (0.0, 0.0);
            touch.iter_mut().for_each(|t| *t = 0.0);
            let mut walls = [0.0; 4];
            for &(p, a) in &hyp {
                total += p;
                let Some(t) = self.grid.offset(a, [dx, dy]) else {
                    continue;
                };
                kept += p;
                let ti = self.grid.index_inside(t);
                for (k, &m) in unfound.iter().enumerate() {
                    touch[k] += p * self.near[m][ti];
                }
                for (w, wall) in Wall::all(2).enumerate() {
                    if self.grid.touches(t, wall) {
                        walls[w] += p;
                    }
                }
            }
            if kept <= 0.0 {
                continue;
            }
            let gain: f64 = touch.iter().map(|t| info(t / kept)).sum::<f64>()
                + walls.iter().map(|w| info(w / kept)).sum::<f64>();
            let steps = dx.abs().max(dy.abs()) as f64;
            let mut value = gain * (kept / total) / steps;
            // Prefer not to undo the last step, and break ties at random.
            if (dx.signum(), dy.signum()) == (-self.last.0, -self.last.1) {
                value *= 0.9;
            }
            value += 1e-9 * rng.random::<f64>();
            if value > best.0 {
                best = (value, (dx.signum(), dy.signum()));
            }
        }
        self.last = best.1;
        best.1
    }
}

/// Draws the agent marginal and every object marginal side by side, with the true positions.
fn render(
    path: &Path,
    world: &World,
    agent: &GridMarginal,
    objects: &[GridMarginal],
) -> Result<(), Box<dyn StdError>> {
    let grid = world.grid;
    let cell = (384 / grid.width().max(grid.height())).clamp(4, 32) as i32;
    let (pw, ph) = (grid.width() as i32 * cell, grid.height() as i32 * cell);
    let panels = 1 + objects.len() as i32;
    let cols = panels.min(3);
    let rows = (panels + cols - 1) / cols;
    let gap = 8;
    // A title band on top, a caption above each panel, a legend at the bottom.
    let (title, caption, legend) = (26, 14, 22);
    let size = (
        (cols * (pw + gap) + gap).max(text_width(LEGEND, 1) + 2 * gap) as u32,
        (title + rows * (ph + gap + caption) + gap + legend) as u32,
    );
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&RGBColor(30, 30, 30))?;
    let ink = RGBColor(230, 230, 230);
    text(
        &root,
        (gap, 6),
        "Search and map by touch: marginals",
        2,
        ink,
        false,
    )?;
    let bottom = size.1 as i32 - legend + 6;
    text(&root, (gap, bottom), LEGEND, 1, ink, false)?;
    let centre = |ox: i32, oy: i32, c: Cell| {
        (
            ox + c.x() as i32 * cell + cell / 2,
            oy + (grid.height() - 1 - c.y()) as i32 * cell + cell / 2,
        )
    };
    for (k, marginal) in std::iter::once(agent).chain(objects).enumerate() {
        let (ox, oy) = (
            gap + (k as i32 % cols) * (pw + gap),
            title + caption + (k as i32 / cols) * (ph + gap + caption),
        );
        let name = match k {
            0 => "agent".to_string(),
            k => format!("object {}", k - 1),
        };
        text(&root, (ox, oy - caption + 3), &name, 1, ink, false)?;
        let max = marginal
            .mass()
            .iter()
            .copied()
            .fold(0.0, f64::max)
            .max(1e-300);
        for c in grid.cells() {
            // Square-root scale relative to the panel's peak, so faint mass stays visible.
            let t = (marginal.at(c) / max).sqrt();
            let (x, y) = (
                ox + c.x() as i32 * cell,
                oy + (grid.height() - 1 - c.y()) as i32 * cell,
            );
            root.draw(&Rectangle::new(
                [(x, y), (x + cell, y + cell)],
                colour(t).filled(),
            ))?;
        }
        if k == 0 {
            let (x, y) = centre(ox, oy, world.agent);
            let h = (cell / 2).max(2);
            root.draw(&Rectangle::new(
                [(x - h, y - h), (x + h, y + h)],
                WHITE.stroke_width(2),
            ))?;
            for &o in &world.objects {
                root.draw(&Circle::new(
                    centre(ox, oy, o),
                    (cell / 4).max(2),
                    CYAN.filled(),
                ))?;
            }
        } else {
            let o = world.objects[k - 1];
            root.draw(&Circle::new(
                centre(ox, oy, o),
                (cell / 2).max(3),
                CYAN.stroke_width(2),
            ))?;
            let (x, y) = centre(ox, oy, world.agent);
            let h = (cell / 2).max(2);
            root.draw(&Rectangle::new(
                [(x - h, y - h), (x + h, y + h)],
                WHITE.stroke_width(2),
            ))?;
        }
    }
    root.present()?;
    Ok(())
}

/// What the markers and colours of [`render`] mean.
const LEGEND: &str = "square: true agent. ring: true object (dots: all objects, agent panel). colour: sqrt(p / p max), blue 0 to yellow 1";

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
    let world = World {
        grid,
        sensor,
        agent: start,
        objects,
    };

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
    world: World,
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
        let (grid, sensor) = (world.grid, world.sensor);
        println!(
            "search_and_map: {}x{} room, {} objects, sensor radius {} (p_detect {}, p_false {}), {:?} filter ({:.2} MiB)",
            args.width,
            args.height,
            args.objects,
            args.radius,
            args.p_detect,
            args.p_false,
            args.backend,
            bytes(&filter) as f64 / (1 << 20) as f64
        );
        println!(
            "true start {}, objects {:?}",
            world.agent,
            world
                .objects
                .iter()
                .map(|c| c.to_string())
                .collect::<Vec<_>>()
        );

        let mut planner = Planner::new(grid, sensor, args.objects, args.reach);
        let mut found = vec![false; args.objects];
        let mut found_at = vec![None; args.objects];
        let mut recorded = Vec::new();
        let mut filter_time = Duration::ZERO;
        let mut marginal_time = Duration::ZERO;
        let mut plan_time = Duration::ZERO;
        let bar = ProgressBar::new(args.steps as u64);
        bar.set_style(ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}")?);

        // The first reading is taken where the agent stands.
        let mut reading = world.sense(rng);
        let mut mv = GridMove::shift(0, 0);
        let mut steps_taken = 0;
        for step in 0..args.steps {
            let t = Instant::now();
            filter.predict(&mv)?;
            filter.update(&reading)?;
            filter_time += t.elapsed();
            recorded.push(Step {
                motion: mv,
                reading: reading.clone(),
            });
            steps_taken = step + 1;

            let t = Instant::now();
            let agent = filter.agent_marginal();
            let marginals = filter.object_marginals()?;
            marginal_time += t.elapsed();
            // An absolute position is only known once the agent knows where it is itself.
            let localised = mass_near(&agent, agent.map_cell()) >= args.found_mass;
            // Found is re-judged every step: later evidence may overturn an early, wrong belief.
            for (m, o) in marginals.iter().enumerate() {
                let c = o.map_cell();
                let now = localised && mass_near(o, c) >= args.found_mass;
                if now && found_at[m] != Some(c) {
                    say(
                        &bar,
                        format!(
                            "step {step:4}: object {m} found at {c} (true {}, p = {:.3} within one cell)",
                            world.objects[m],
                            mass_near(o, c)
                        ),
                    );
                } else if !now && found[m] {
                    say(
                        &bar,
                        format!("step {step:4}: object {m} no longer located, searching again"),
                    );
                }
                found[m] = now;
                found_at[m] = now.then_some(c);
            }
            let n_found = found.iter().filter(|&&f| f).count();
            bar.set_message(format!(
                "agent MAP {} (true {}) H_agent {:.2} nats, found {n_found}/{}",
                agent.map_cell(),
                world.agent,
                agent.entropy(),
                args.objects
            ));
            bar.inc(1);
            if step % 100 == 0 {
                say(
                    &bar,
                    format!(
                        "step {step:4}: agent MAP {} (true {}), H_agent {:.3}, H_objects [{}], found {n_found}/{}",
                        agent.map_cell(),
                        world.agent,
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
            if args.frame_every > 0 && step % args.frame_every == 0 {
                render(
                    &args.out.join(format!("frame_{step:04}.png")),
                    &world,
                    &agent,
                    &marginals,
                )?;
            }
            if n_found == args.objects {
                break;
            }
            let t = Instant::now();
            let (dx, dy) = planner.choose(&agent, &marginals, &found, rng);
            plan_time += t.elapsed();
            mv = world.step(dx, dy);
            reading = world.sense(rng);
        }
        bar.finish_and_clear();

        let agent = filter.agent_marginal();
        let marginals = filter.object_marginals()?;
        render(&args.out.join("final.png"), &world, &agent, &marginals)?;
        let scenario = Scenario::new(grid, agent_prior, object_priors, sensor, recorded)?;
        std::fs::write(args.out.join("scenario.json"), scenario.to_json())?;

        let n_found = found.iter().filter(|&&f| f).count();
        let correct = (0..args.objects)
            .filter(|&m| found_at[m].is_some_and(|c: Cell| c.chebyshev(world.objects[m]) <= 1))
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
            world.agent,
            agent.entropy()
        );
        for (m, o) in marginals.iter().enumerate() {
            println!(
                "  object {m}          MAP {} (true {}), p(MAP) {:.3}, entropy {:.3} nats",
                o.map_cell(),
                world.objects[m],
                o.at(o.map_cell()),
                o.entropy()
            );
        }
        println!("  log evidence      {:.3}", filter.log_evidence());
        println!(
            "  filter memory     {:.2} MiB",
            bytes(&filter) as f64 / (1 << 20) as f64
        );
        let per = |d: Duration| d.as_secs_f64() * 1e3 / steps_taken.max(1) as f64;
        println!(
            "  time per step     filter {:.3} ms (move + readings), marginals {:.3} ms (agent + objects), planner {:.3} ms",
            per(filter_time),
            per(marginal_time),
            per(plan_time)
        );
        println!(
            "  pictures          {}",
            args.out.join("final.png").display()
        );
        println!(
            "  recorded run      {} (replay with `haptic replay`)",
            args.out.join("scenario.json").display()
        );
        Ok(())
    }
}
