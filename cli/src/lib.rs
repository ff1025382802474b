//! The `haptic` command-line tool, as a library so that it can be driven and tested in-process.
//!
//! ```text
//! haptic replay [--backend joint|mlmf|histogram|pmf|particle] [--every-step] [--cell-budget N] FILE
//! ```
//!
//! `replay` prints the scenario format's JSON output (agent and object marginals, log
//! evidence) on stdout: marginals as rows `[y][x]` for a 2D file (format version 1), as
//! `[z][y][x]` for a 3D one (a grid with a `depth`, format version 2). Every backend runs in
//! both dimensions. On any error the tool prints one line on stderr and exits with status 1;
//! on a usage error, clap's message and status 2.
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
//!
//! // A 3D file: the agent feels the top (z_max) wall of a 1x1x2 column.
//! std::fs::write(&file, r#"{"grid": {"width": 1, "height": 1, "depth": 2}, "agent_prior": "uniform",
//!   "sensor": {"radius": 0, "p_detect": 1.0, "p_false": 0.0},
//!   "steps": [{"move": [0, 0, 0], "walls": [null, null, null, null, null, true]}]}"#)?;
//! let args = ["haptic", "replay", "--backend", "pmf", file.to_str().unwrap()];
//! let mut out = Vec::new();
//! haptic_cli::run(args, &mut std::io::empty(), &mut out).unwrap();
//! let json: serde_json::Value = serde_json::from_slice(&out)?;
//! assert_eq!(json["agent"], serde_json::json!([[[0.0]], [[1.0]]]));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::io::{Read, Write};

use clap::{Parser, Subcommand, ValueEnum};
use haptic_core::scenario::{AnyScenario, Dim, FormatDim, ReplayOutput, Scenario, Step};
use haptic_core::{BayesFilter, ContactSensor, Error, Grid, GridFrame, Point, Vector, WallFactors};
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
    /// Replay a scenario file (format v1 in 2D, v2 in 3D) and print the filtered marginals as
    /// JSON.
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
    #[arg(long, default_value_t = JointHistogram::<2>::DEFAULT_CELL_BUDGET)]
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

/// Replays a scenario of either dimension and returns the output as one line of JSON.
fn replay(args: &ReplayArgs, stdin: &mut dyn Read) -> Result<String, Failure> {
    let text = read_input(&args.file, stdin)?;
    let json = match AnyScenario::from_json(&text)? {
        AnyScenario::Two(s) => serde_json::to_string(&replay_in(&s, args)?),
        AnyScenario::Three(s) => serde_json::to_string(&replay_in(&s, args)?),
    };
    json.map_err(|e| Failure::line(e.to_string()))
}

/// Replays a `D`-dimensional scenario through the chosen backend.
fn replay_in<const D: usize>(
    scenario: &Scenario<D>,
    args: &ReplayArgs,
) -> Result<ReplayOutput<D>, Failure>
where
    Dim<D>: FormatDim<D>,
{
    let prior = scenario.agent_prior().clone();
    let grid = scenario.grid();
    let sensor = scenario.sensor();
    let out = match args.backend {
        Backend::Joint => {
            let mut f = JointHistogram::with_cell_budget(
                prior,
                scenario.object_priors().to_vec(),
                sensor,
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
                sensor,
                config,
            )?;
            scenario.replay(&mut f, args.every_step)?
        }
        Backend::Histogram => {
            agent_only(scenario, "histogram")?;
            let mut f = HistogramFilter::new(prior, sensor)?;
            scenario.replay(&mut f, args.every_step)?
        }
        Backend::Pmf => {
            agent_only(scenario, "pmf")?;
            let frame = GridFrame::unit(grid);
            let mut f = PointMassFilter::new(frame, prior, PmfConfig::default())?;
            let mut step = PmfStep::new(grid, sensor);
            scenario.replay_with(&mut f, args.every_step, |f, st| step.apply(f, st))?
        }
        Backend::Particle => {
            agent_only(scenario, "particle")?;
            let frame = GridFrame::unit(grid);
            // The grid's unit cells are the room, `[0, extent)` along each axis: particles
            // outside are impossible (the bounds are closed, so the top is the last float
            // below the extent).
            let (lo, hi) = frame.bounds();
            let config = ParticleConfig {
                particles: args.particles,
                bounds: Some((lo, hi.map(f64::next_down))),
                ..ParticleConfig::default()
            };
            let rng = ChaCha8Rng::seed_from_u64(args.seed);
            let mut f = ParticleFilter::from_prior(frame, &prior, config, rng)?;
            let mut factors = WallFactors::new(grid);
            scenario.replay_with(&mut f, args.every_step, |f, st| {
                let d = st.motion.delta.map(|c| c as f64);
                match &st.motion.noise {
                    None => f.predict_with(|_, p: Point<D>| {
                        Point::<D>::from(Vector::<D>::from_fn(|k, _| p[k] + d[k]))
                    })?,
                    Some(kernel) => {
                        // The kernel's displacements with non-zero weight, in its order (x
                        // fastest), decoded once per step.
                        let taps: Vec<([f64; D], f64)> = kernel
                            .taps()
                            .map(|(off, w)| (off.map(|o| o as f64), w))
                            .collect();
                        f.predict_with(|r, p: Point<D>| {
                            // The shift, then one kernel offset drawn by its weight: one
                            // uniform draw per particle from the filter's stream, compared
                            // with the running sum of the weights in the kernel's order
                            // (zero weights, which `taps` leaves out, never win a draw).
                            let (u, mut acc) = (r.random::<f64>(), 0.0);
                            for (off, w) in &taps {
                                acc += w;
                                if u < acc {
                                    return Point::<D>::from(Vector::<D>::from_fn(|k, _| {
                                        p[k] + d[k] + off[k]
                                    }));
                                }
                            }
                            // Rounding left u past the last weight: the kernel's centre.
                            Point::<D>::from(Vector::<D>::from_fn(|k, _| p[k] + d[k]))
                        })?
                    }
                }
                if !st.reading.walls.is_empty() {
                    // In log space: a product of tiny wall probabilities must not underflow.
                    sensor.wall_log_factors(grid, &st.reading.walls, &mut factors);
                    let factors = &factors;
                    f.update_log_likelihood(&|p: &Point<D>| {
                        frame
                            .cell_from_world(p)
                            .map_or(f64::NEG_INFINITY, |c| log_wall(factors, c))
                    })?;
                }
                Ok(())
            })?
        }
    };
    Ok(out)
}

/// The log wall likelihood at `cell` from factors filled by
/// [`ContactSensor::wall_log_factors`].
fn log_wall<const D: usize>(factors: &WallFactors<D>, cell: haptic_core::Cell<D>) -> f64 {
    (0..D).map(|k| factors.axis(k)[cell.0[k]]).sum()
}

/// Refuses scenarios with objects for an agent-only backend.
fn agent_only<const D: usize>(scenario: &Scenario<D>, backend: &str) -> Result<(), Failure> {
    if scenario.num_objects() > 0 {
        return Err(Failure::line(format!(
            "the {backend} backend tracks the agent alone, but the scenario has {} objects (use --backend joint or mlmf)",
            scenario.num_objects()
        )));
    }
    Ok(())
}

/// One step of the `pmf` backend, with its scratch: the point-mass filter on unit cells
/// ([`GridFrame::unit`]) moves by the step's whole-cell displacement (in metres, one per cell),
/// applies the step's noise kernel, then weighs every cell by the likelihood of the step's wall
/// readings (in log space, from [`ContactSensor::wall_log_factors`], so that products of tiny
/// probabilities do not underflow).
///
/// This is what `haptic replay --backend pmf` runs for each step; tests drive a
/// [`PointMassFilter`] through [`Scenario::replay_with`] with it to get the tool's answer
/// without the JSON.
///
/// ```
/// use haptic_cli::PmfStep;
/// use haptic_core::scenario::Scenario;
/// use haptic_core::GridFrame;
/// use haptic_pmf::{PmfConfig, PointMassFilter};
///
/// let s = Scenario::<2>::from_json(r#"{"grid": {"width": 3, "height": 1}, "agent_prior": "uniform",
///   "sensor": {"radius": 0, "p_detect": 1.0, "p_false": 0.0},
///   "steps": [{"move": [1, 0], "walls": [null, true, null, null]}]}"#)?;
/// let frame = GridFrame::unit(s.grid());
/// let mut f = PointMassFilter::new(frame, s.agent_prior().clone(), PmfConfig::default())?;
/// let mut step = PmfStep::new(s.grid(), s.sensor());
/// let out = s.replay_with(&mut f, false, |f, st| step.apply(f, st))?;
/// assert_eq!(out.last.agent, vec![vec![0.0, 0.0, 1.0]]);
/// # Ok::<(), haptic_core::Error>(())
/// ```
#[derive(Clone, Debug)]
pub struct PmfStep<const D: usize> {
    sensor: ContactSensor,
    factors: WallFactors<D>,
}

impl<const D: usize> PmfStep<D> {
    /// The step for filters on `grid` sensing with `sensor`.
    pub fn new(grid: Grid<D>, sensor: ContactSensor) -> Self {
        PmfStep {
            sensor,
            factors: WallFactors::new(grid),
        }
    }

    /// Applies `step` to `filter` (whose frame must be the unit frame of the grid given to
    /// [`PmfStep::new`]). Errors are the filter's: a move or a reading that leaves no
    /// possible cell ([`Error::ZeroEvidence`]), with the filter then unchanged by that update.
    pub fn apply(&mut self, filter: &mut PointMassFilter<D>, step: &Step<D>) -> Result<(), Error> {
        let delta = step.motion.delta;
        filter.predict(&Vector::<D>::from_fn(|k, _| delta[k] as f64))?;
        if let Some(k) = &step.motion.noise {
            filter.apply_noise_kernel(k)?;
        }
        if !step.reading.walls.is_empty() {
            let frame = filter.frame();
            self.sensor
                .wall_log_factors(frame.grid(), &step.reading.walls, &mut self.factors);
            let factors = &self.factors;
            filter.update_log_likelihood(&|p: &Point<D>| {
                frame
                    .cell_from_world(p)
                    .map_or(f64::NEG_INFINITY, |c| log_wall(factors, c))
            })?;
        }
        Ok(())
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
            let json = replay(args, stdin)?;
            writeln!(stdout, "{json}")
                .map_err(|e| Failure::line(format!("cannot write output: {e}")))
        }
    }
}

#[cfg(test)]
mod tests {
    /// A 3-cell corridor whose sensor reads 1 with probability `p` whatever the contact, and
    /// two steps of readings of both x walls.
    fn faint_corridor(p: &str) -> String {
        format!(
            r#"{{"grid": {{"width": 3, "height": 1}}, "agent_prior": "uniform", "objects": [],
              "sensor": {{"radius": 0, "p_detect": {p}, "p_false": {p}}},
              "steps": [{{"move": [1, 0], "walls": [true, true, null, null]}},
                        {{"move": [0, 0], "walls": [true, true, null, null]}}]}}"#
        )
    }

    #[test]
    fn every_backend_survives_tiny_sensor_probabilities() {
        for p in ["1e-300", "1e-310"] {
            let file = std::env::temp_dir().join(format!("haptic-cli-faint-{p}.json"));
            std::fs::write(&file, faint_corridor(p)).unwrap();
            let ln_p = p.parse::<f64>().unwrap().ln();
            let ev = 4.0 * ln_p + (2.0f64 / 3.0).ln();
            for backend in ["joint", "mlmf", "histogram", "pmf", "particle"] {
                let args = [
                    "haptic",
                    "replay",
                    "--backend",
                    backend,
                    file.to_str().unwrap(),
                ];
                let mut out = Vec::new();
                crate::run(args, &mut std::io::empty(), &mut out)
                    .unwrap_or_else(|f| panic!("{backend} at {p}: {}", f.message));
                let json: serde_json::Value = serde_json::from_slice(&out).unwrap();
                let agent: Vec<f64> = (0..3)
                    .map(|x| json["agent"][0][x].as_f64().unwrap())
                    .collect();
                let got = json["log_evidence"].as_f64().unwrap();
                if backend == "particle" {
                    // Sampled: the evidence of the move is a fraction of the particles.
                    assert_eq!(agent[0], 0.0, "{backend}");
                    assert!((agent[1] - 0.5).abs() < 0.02, "{backend}: {agent:?}");
                    assert!((got - ev).abs() < 0.02, "{backend}: {got} vs {ev}");
                } else {
                    for (a, e) in agent.iter().zip([0.0, 0.5, 0.5]) {
                        assert!((a - e).abs() < 1e-12, "{backend}: {agent:?}");
                    }
                    assert!(
                        (got - ev).abs() < 1e-12 * ev.abs(),
                        "{backend}: {got} vs {ev}"
                    );
                }
            }
            std::fs::remove_file(&file).ok();
        }
    }
}
