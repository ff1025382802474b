//! The `haptic` command-line tool, as a library so that it can be driven and tested in-process.
//!
//! ```text
//! haptic replay [--backend joint|mlmf|histogram|pmf|particle] [--every-step] [--cell-budget N] FILE
//! ```
//!
//! `replay` prints the scenario format's JSON output (agent and object marginals, log
//! evidence) on stdout. On any error the tool prints one line on stderr and exits with
//! status 1; on a usage error, clap's message and status 2.
//!
//! ```
//! let file = std::env::temp_dir().join("haptic-cli-doc.json");
//! std::fs::write(&file, r#"{"grid": {"width": 3, "height": 1}, "agent_prior": "uniform",
//!   "objects": [], "sensor": {"radius": 0, "p_detect": 1.0, "p_false": 0.0},
//!   "steps": [{"move": [1, 0], "walls": [null, true, null, null]}]}"#)?;
//! let args = ["haptic", "replay", "--backend", "histogram", file.to_str().unwrap()];
//! let mut out = Vec::new();
//! haptic_cli::run(args, &mut std::io::empty(), &mut out).unwrap();
//! let json: serde_json::Value = serde_json::from_slice(&out)?;
//! assert_eq!(json["agent"][0][2], 1.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::io::{Read, Write};

use clap::{Parser, Subcommand, ValueEnum};
use haptic_core::scenario::{ReplayOutput, Scenario};
use haptic_core::{
    BayesFilter, Cell, ContactSensor, Error, Grid2, GridFrame, Point2, Wall, WallReadings,
};
use haptic_histogram::{HistogramFilter, JointHistogram};
use haptic_mlmf::{MeasurementMemoryFilter, MlmfConfig};
use haptic_particle::{ParticleConfig, ParticleFilter};
use haptic_pmf::{PmfConfig, PointMassFilter};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Bayes filters for localisation and mapping by touch.
#[derive(Parser, Debug)]
#[command(name = "haptic", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Replay a scenario file (format v1) and print the filtered marginals as JSON.
    Replay(ReplayArgs),
}

#[derive(Parser, Debug)]
struct ReplayArgs {
    /// The filter to run.
    #[arg(long, value_enum, default_value_t = Backend::Joint)]
    backend: Backend,
    /// Also print the marginals after every step.
    #[arg(long)]
    every_step: bool,
    /// Largest joint table the joint backend may allocate, in cells.
    #[arg(long, default_value_t = JointHistogram::DEFAULT_CELL_BUDGET)]
    cell_budget: u64,
    /// Particles of the particle backend.
    #[arg(long, default_value_t = 100_000)]
    particles: usize,
    /// Seed of the particle backend's random numbers.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Noise paths the MLMF keeps under motion noise.
    #[arg(long, default_value_t = MlmfConfig::default().max_branches)]
    max_branches: usize,
    /// The scenario file (`-` reads standard input).
    file: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Backend {
    /// The exact joint histogram over agent and objects (ground truth, small grids).
    Joint,
    /// The agent-only histogram filter (scenarios without objects).
    Histogram,
    /// The point-mass filter on unit cells, no blur (exact; scenarios without objects).
    Pmf,
    /// A particle filter on unit cells (approximate; scenarios without objects).
    Particle,
    /// The Measurement Likelihood Memory Filter: exact SLAM marginals in linear space (an
    /// approximation, with a reported error, under motion noise).
    Mlmf,
}

/// A failure of the tool: what to print on stderr, and the exit status.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Failure {
    /// The message: one line for errors of the input, clap's text for usage errors.
    pub message: String,
    /// The process exit status to use (1 for input errors, 2 for usage errors, 0 for
    /// `--help` and `--version`, whose text is then the message).
    pub status: u8,
}

impl Failure {
    fn line(message: impl Into<String>) -> Self {
        Failure {
            message: message.into().replace('\n', " "),
            status: 1,
        }
    }
}

impl From<Error> for Failure {
    fn from(e: Error) -> Self {
        Failure::line(e.to_string())
    }
}

fn read_input(file: &str, stdin: &mut dyn Read) -> Result<String, Failure> {
    let mut text = String::new();
    let res = if file == "-" {
        stdin.read_to_string(&mut text).map(|_| ())
    } else {
        std::fs::File::open(file).and_then(|mut f| f.read_to_string(&mut text).map(|_| ()))
    };
    res.map_err(|e| Failure::line(format!("cannot read {file}: {e}")))?;
    Ok(text)
}

fn replay(args: &ReplayArgs, stdin: &mut dyn Read) -> Result<ReplayOutput, Failure> {
    let text = read_input(&args.file, stdin)?;
    let scenario = Scenario::from_json(&text)?;
    let prior = scenario.agent_prior().clone();
    let out = match args.backend {
        Backend::Joint => {
            let mut f = JointHistogram::with_cell_budget(
                prior,
                scenario.object_priors().to_vec(),
                scenario.sensor(),
                args.cell_budget,
            )?;
            scenario.replay(&mut f, args.every_step)?
        }
        Backend::Mlmf => {
            let config = MlmfConfig {
                max_branches: args.max_branches,
                ..MlmfConfig::default()
            };
            let mut f = MeasurementMemoryFilter::with_config(
                prior,
                scenario.object_priors().to_vec(),
                scenario.sensor(),
                config,
            )?;
            scenario.replay(&mut f, args.every_step)?
        }
        Backend::Histogram => {
            agent_only(&scenario, "histogram")?;
            let mut f = HistogramFilter::new(prior, scenario.sensor())?;
            scenario.replay(&mut f, args.every_step)?
        }
        Backend::Pmf => {
            agent_only(&scenario, "pmf")?;
            let frame = GridFrame::unit(scenario.grid());
            let mut f = PointMassFilter::new(frame, prior, PmfConfig::default())?;
            scenario.replay_with(&mut f, args.every_step, |f, st| {
                f.predict(&Point2::new(st.motion.dx as f64, st.motion.dy as f64))?;
                if let Some(k) = &st.motion.noise {
                    f.apply_noise_kernel(k)?;
                }
                if !st.reading.walls.is_empty() {
                    let like =
                        wall_likelihood(scenario.grid(), scenario.sensor(), st.reading.walls);
                    f.update_log_likelihood(&|p: &Point2| like(p).ln())?;
                }
                Ok(())
            })?
        }
        Backend::Particle => {
            agent_only(&scenario, "particle")?;
            let grid = scenario.grid();
            let frame = GridFrame::unit(grid);
            // The grid's unit squares are the room: particles outside are impossible.
            let hi = Point2::new(grid.width() as f64, grid.height() as f64);
            let config = ParticleConfig {
                particles: args.particles,
                bounds: Some((Point2::new(0.0, 0.0), Point2::new(hi.x - 1e-9, hi.y - 1e-9))),
                ..ParticleConfig::default()
            };
            let rng = ChaCha8Rng::seed_from_u64(args.seed);
            let mut f = ParticleFilter::from_prior(frame, &prior, config, rng)?;
            scenario.replay_with(&mut f, args.every_step, |f, st| {
                let (dx, dy) = (st.motion.dx as f64, st.motion.dy as f64);
                match &st.motion.noise {
                    None => f.predict_with(|_, p| Point2::new(p.x + dx, p.y + dy))?,
                    Some(k) => {
                        let w = *k.weights();
                        f.predict_with(move |r, p| {
                            // The shift, then one kernel cell drawn by its weight.
                            let (u, mut acc) = (r.random::<f64>(), 0.0);
                            for (j, row) in w.iter().enumerate() {
                                for (i, &kw) in row.iter().enumerate() {
                                    acc += kw;
                                    if u < acc {
                                        return Point2::new(
                                            p.x + dx + i as f64 - 1.0,
                                            p.y + dy + j as f64 - 1.0,
                                        );
                                    }
                                }
                            }
                            // Rounding left u past the last weight: the kernel's centre.
                            Point2::new(p.x + dx, p.y + dy)
                        })?
                    }
                }
                if !st.reading.walls.is_empty() {
                    f.update_likelihood(wall_likelihood(
                        grid,
                        scenario.sensor(),
                        st.reading.walls,
                    ))?;
                }
                Ok(())
            })?
        }
    };
    Ok(out)
}

/// Refuses scenarios with objects for an agent-only backend.
fn agent_only(scenario: &Scenario, backend: &str) -> Result<(), Failure> {
    if scenario.num_objects() > 0 {
        return Err(Failure::line(format!(
            "the {backend} backend tracks the agent alone, but the scenario has {} objects (use --backend joint or mlmf)",
            scenario.num_objects()
        )));
    }
    Ok(())
}

/// The likelihood of wall readings at a world point of a unit frame (by the cell it lies in).
fn wall_likelihood(
    grid: Grid2,
    sensor: ContactSensor,
    walls: WallReadings,
) -> impl Fn(&Point2) -> f64 + Sync {
    move |p: &Point2| {
        let c = Cell::new(p.x.max(0.0).floor() as usize, p.y.max(0.0).floor() as usize);
        walls
            .0
            .iter()
            .zip(Wall::ALL)
            .filter_map(|(r, wall)| r.map(|y| sensor.likelihood(y, grid.touches(c, wall))))
            .product()
    }
}

/// Runs the tool on `args` (program name first), reading `-` from `stdin` and writing the
/// output to `stdout`.
pub fn run<I, T>(args: I, stdin: &mut dyn Read, stdout: &mut dyn Write) -> Result<(), Failure>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let cli = Cli::try_parse_from(args).map_err(|e| Failure {
        message: e.to_string(),
        status: if e.use_stderr() { 2 } else { 0 },
    })?;
    match &cli.command {
        Command::Replay(args) => {
            let out = replay(args, stdin)?;
            let json = serde_json::to_string(&out).map_err(|e| Failure::line(e.to_string()))?;
            writeln!(stdout, "{json}")
                .map_err(|e| Failure::line(format!("cannot write output: {e}")))
        }
    }
}
