//! The `haptic` command-line tool, as a library so that it can be driven and tested in-process.
//!
//! ```text
//! haptic replay [--backend joint|mlmf|histogram|pmf|particle] [--every-step] [--cell-budget N]
//!               [--particles N] [--seed S] [--proposal motion|manifold] [--max-branches N]
//!               [--threads N] [--save-state STATE] [--resume STATE] FILE
//! ```
//!
//! `replay` prints the scenario format's JSON output (agent and object marginals, log
//! evidence) on stdout: marginals as rows `[y][x]` for a 2D file (format version 1), as
//! `[z][y][x]` for a 3D one (a grid with a `depth`, format version 2). Every backend runs in
//! both dimensions. On any error the tool prints one line on stderr and exits with status 1;
//! on a usage error, clap's message and status 2.
//!
//! `--threads N` sets the worker threads of the particle backend's parallel passes (default 0:
//! one per core); the output is the same bit for bit at any count.
//!
//! `--proposal manifold` makes the particle backend draw part of its particles from the wall
//! readings under a reported contact that starves the motion proposal (the manifold particle
//! filter of `haptic_particle::dual`, with its defaults: `Proposal::manifold()`);
//! `--proposal motion`, the default, proposes from the motion alone.
//!
//! `--save-state STATE` writes the run after the file's last step to `STATE` (a temporary file
//! in the same directory, then a rename, so that `STATE` is never half-written): the backend,
//! its options, the grid, sensor and number of objects, the number of steps so far, the
//! snapshot after each of them, and the filter's own state (see `haptic_core::checkpoint`).
//! `--resume STATE` continues a saved run with `FILE`'s steps: `FILE` must repeat the saved
//! grid, sensor and number of objects (its priors are not used), and the backend and its options
//! (`--particles`, `--seed` and `--proposal` for `particle`, `--max-branches` for `mlmf`) must be the saved
//! run's; the joint table must fit `--cell-budget`. The output, with `--every-step` or without,
//! and the step numbers of errors (`steps[i]`, counted over the whole run) are exactly those of
//! one replay of the saved steps followed by `FILE`'s. Both flags may be combined. A corrupt,
//! truncated or mismatched state file is an error (status 1, one line), and a run that fails
//! saves nothing.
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
use haptic_core::checkpoint;
use haptic_core::replay::ScenarioStep;
use haptic_core::scenario::{AnyScenario, Dim, FormatDim, ReplayOutput, Scenario, Snapshot};
use haptic_core::{ContactSensor, Error, Grid, GridFrame, SlamBelief};
use haptic_histogram::{HistogramFilter, JointHistogram};
use haptic_mlmf::{MeasurementMemoryFilter, MlmfConfig};
use haptic_particle::{ParticleConfig, ParticleFilter, Proposal};
use haptic_pmf::{PmfConfig, PointMassFilter};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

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
    /// How the particle backend proposes particles under a wall contact.
    #[arg(long, value_enum, default_value_t = ProposalArg::Motion)]
    proposal: ProposalArg,
    /// Noise paths the MLMF keeps under motion noise.
    #[arg(long, default_value_t = MlmfConfig::default().max_branches)]
    max_branches: usize,
    /// Worker threads for the particle backend's parallel passes (0: one per core). The output
    /// is the same bit for bit at any count.
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Save the run after the file's last step to STATE (written atomically), to be continued
    /// with `--resume`.
    #[arg(long, value_name = "STATE")]
    save_state: Option<String>,
    /// Continue the run saved in STATE with this file's steps. The file must repeat the saved
    /// run's grid, sensor and number of objects (its priors are not used), and the backend and
    /// its options must be the saved run's.
    #[arg(long, value_name = "STATE")]
    resume: Option<String>,
    /// The scenario file (`-` reads standard input).
    file: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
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

/// The particle backend's proposal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
enum ProposalArg {
    /// From the motion alone.
    Motion,
    /// The manifold mixture: part of the particles drawn from a reported wall contact.
    Manifold,
}

impl ProposalArg {
    fn proposal(self) -> Proposal {
        match self {
            ProposalArg::Motion => Proposal::Motion,
            ProposalArg::Manifold => Proposal::manifold(),
        }
    }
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
    let scenario = AnyScenario::from_json(&text)?;
    let saved = match &args.resume {
        Some(path) => Some(SavedRun::read(path, stdin)?),
        None => None,
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build()
        .map_err(|e| Failure::line(format!("--threads {}: {e}", args.threads)))?;
    let json = pool.install(|| match scenario {
        AnyScenario::Two(s) => replay_in(&s, args, saved).map(|o| serde_json::to_string(&o)),
        AnyScenario::Three(s) => replay_in(&s, args, saved).map(|o| serde_json::to_string(&o)),
    })?;
    json.map_err(|e| Failure::line(e.to_string()))
}

/// Replays a `D`-dimensional scenario through the chosen backend, from the scenario's priors or
/// from a saved run.
fn replay_in<const D: usize>(
    scenario: &Scenario<D>,
    args: &ReplayArgs,
    saved: Option<SavedRun>,
) -> Result<ReplayOutput<D>, Failure>
where
    Dim<D>: FormatDim<D>,
{
    let prior = scenario.agent_prior().clone();
    let grid = scenario.grid();
    let sensor = scenario.sensor();
    if matches!(
        args.backend,
        Backend::Histogram | Backend::Pmf | Backend::Particle
    ) {
        agent_only(scenario, args.backend.name())?;
    }
    let resumed = match saved {
        Some(saved) => Some(saved.check(scenario, args)?),
        None => None,
    };
    let out = match args.backend {
        Backend::Joint => {
            let make = || {
                JointHistogram::with_cell_budget(
                    prior,
                    scenario.object_priors().to_vec(),
                    sensor,
                    args.cell_budget,
                )?
                .with_map(scenario.map().clone())
            };
            drive(scenario, args, resumed, make)?
        }
        Backend::Mlmf => {
            let config = MlmfConfig {
                max_branches: args.max_branches,
                ..MlmfConfig::default()
            };
            let make = || {
                MeasurementMemoryFilter::with_config(
                    prior,
                    scenario.object_priors().to_vec(),
                    sensor,
                    config,
                )?
                .with_map(scenario.map().clone())
            };
            drive(scenario, args, resumed, make)?
        }
        Backend::Histogram => {
            let make = || HistogramFilter::new(prior, sensor)?.with_map(scenario.map().clone());
            drive(scenario, args, resumed, make)?
        }
        Backend::Pmf => {
            let frame = GridFrame::unit(grid);
            let make = || {
                PointMassFilter::new(frame, prior, PmfConfig::default())?
                    .with_map(scenario.map().clone())
            };
            drive(scenario, args, resumed, make)?
        }
        Backend::Particle => {
            // The grid's unit cells are the room: particles outside them are impossible.
            let frame = GridFrame::unit(grid);
            let config = ParticleConfig {
                particles: args.particles,
                proposal: args.proposal.proposal(),
                ..ParticleConfig::default()
            }
            .bounded_by(frame);
            let make = || {
                let rng = ChaCha8Rng::seed_from_u64(args.seed);
                if scenario.map().is_empty() {
                    ParticleFilter::from_prior(frame, prior, config, rng)
                } else {
                    let map = scenario.map().clone();
                    ParticleFilter::from_prior_on_map(frame, prior, map, config, rng)
                }
            };
            drive(scenario, args, resumed, make)?
        }
    };
    Ok(out)
}

/// Runs the scenario's steps through a new filter (`make`) or the saved one, then saves the run
/// when asked. Step indices in errors and the per-step snapshots count the saved steps too.
fn drive<const D: usize, F>(
    scenario: &Scenario<D>,
    args: &ReplayArgs,
    resumed: Option<Resumed<D>>,
    make: impl FnOnce() -> Result<F, Error>,
) -> Result<ReplayOutput<D>, Failure>
where
    Dim<D>: FormatDim<D>,
    F: ScenarioStep<D> + SlamBelief<D> + Serialize + DeserializeOwned,
{
    let (mut filter, done, mut snapshots) = match resumed {
        Some(r) => {
            let Resumed {
                path,
                steps,
                snapshots,
                filter,
            } = r;
            let filter = serde_json::from_value::<F>(filter).map_err(|e| {
                let message = e.to_string();
                let reason = message
                    .strip_prefix("invalid saved state: ")
                    .unwrap_or(&message);
                Failure::line(format!("{path}: invalid saved state: {reason}"))
            })?;
            (filter, steps, snapshots)
        }
        None => (make()?, 0, Vec::new()),
    };
    let collect = args.every_step || args.save_state.is_some();
    let out = scenario.replay(&mut filter, collect).map_err(|e| match e {
        Error::AtStep { step, error } => Error::AtStep {
            step: step + done,
            error,
        },
        e => e,
    })?;
    snapshots.extend(out.steps.into_iter().flatten());
    if let Some(path) = &args.save_state {
        let run = SavedRunRef {
            kind: RUN_KIND,
            version: checkpoint::FORMAT_VERSION,
            backend: args.backend,
            dim: D,
            grid: scenario.grid(),
            sensor: scenario.sensor(),
            objects: scenario.num_objects(),
            options: Options::of(args),
            steps: done + scenario.steps().len(),
            snapshots: &snapshots,
            filter: &filter,
        };
        let json = serde_json::to_string(&run)
            .map_err(|e| Failure::line(format!("cannot save the state: {e}")))?;
        write_atomically(path, &json)?;
    }
    Ok(ReplayOutput {
        last: out.last,
        steps: args.every_step.then_some(snapshots),
    })
}

/// What `kind` a saved run has.
const RUN_KIND: &str = "haptic-replay";

/// The backend options a saved run depends on (the others are `null`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Options {
    particles: Option<usize>,
    seed: Option<u64>,
    max_branches: Option<usize>,
    /// The particle backend's proposal, absent for the motion proposal (as in the runs saved
    /// before there was a choice).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    proposal: Option<ProposalArg>,
}

impl Options {
    fn of(args: &ReplayArgs) -> Self {
        let particle = args.backend == Backend::Particle;
        Options {
            particles: particle.then_some(args.particles),
            seed: particle.then_some(args.seed),
            max_branches: (args.backend == Backend::Mlmf).then_some(args.max_branches),
            proposal: (particle && args.proposal != ProposalArg::Motion).then_some(args.proposal),
        }
    }

    fn describe(&self) -> String {
        let mut parts = Vec::new();
        if let Some(n) = self.particles {
            parts.push(format!("--particles {n}"));
        }
        if let Some(s) = self.seed {
            parts.push(format!("--seed {s}"));
        }
        if let Some(b) = self.max_branches {
            parts.push(format!("--max-branches {b}"));
        }
        if let Some(ProposalArg::Manifold) = self.proposal {
            parts.push("--proposal manifold".into());
        }
        parts.join(" ")
    }
}

/// A saved run as written.
#[derive(Serialize)]
struct SavedRunRef<'a, const D: usize, F>
where
    Dim<D>: FormatDim<D>,
{
    kind: &'static str,
    version: u32,
    backend: Backend,
    dim: usize,
    grid: Grid<D>,
    sensor: ContactSensor,
    objects: usize,
    options: Options,
    steps: usize,
    snapshots: &'a [Snapshot<D>],
    filter: &'a F,
}

/// A saved run as read, before its dimension and backend are known.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SavedRun {
    #[serde(skip)]
    path: String,
    kind: String,
    version: u32,
    backend: Backend,
    dim: usize,
    grid: serde_json::Value,
    sensor: ContactSensor,
    objects: usize,
    options: Options,
    steps: usize,
    snapshots: serde_json::Value,
    filter: serde_json::Value,
}

/// A saved run checked against the scenario that continues it.
struct Resumed<const D: usize>
where
    Dim<D>: FormatDim<D>,
{
    path: String,
    steps: usize,
    snapshots: Vec<Snapshot<D>>,
    filter: serde_json::Value,
}

impl SavedRun {
    fn read(path: &str, stdin: &mut dyn Read) -> Result<Self, Failure> {
        let text = read_input(path, stdin)?;
        let mut run: SavedRun = serde_json::from_str(&text)
            .map_err(|e| Failure::line(format!("{path}: invalid saved state: {e}")))?;
        run.path = path.to_string();
        Ok(run)
    }

    fn invalid(&self, e: impl std::fmt::Display) -> Failure {
        Failure::line(format!("{}: invalid saved state: {e}", self.path))
    }

    /// Checks that `scenario` and `args` continue this run.
    fn check<const D: usize>(
        self,
        scenario: &Scenario<D>,
        args: &ReplayArgs,
    ) -> Result<Resumed<D>, Failure>
    where
        Dim<D>: FormatDim<D>,
    {
        let path = &self.path;
        let mismatch = |what: String| Failure::line(format!("{path}: {what}"));
        checkpoint::check_header(RUN_KIND, &self.kind, self.version)
            .map_err(|e| self.invalid(e))?;
        if self.backend != args.backend {
            return Err(mismatch(format!(
                "the saved run used --backend {}, not {}",
                self.backend.name(),
                args.backend.name()
            )));
        }
        if self.dim != D {
            return Err(mismatch(format!(
                "the saved run is {}D, the scenario {D}D",
                self.dim
            )));
        }
        let grid: Grid<D> =
            serde_json::from_value(self.grid.clone()).map_err(|e| self.invalid(e))?;
        if grid != scenario.grid() {
            return Err(mismatch(format!(
                "the saved run is on a {grid}, the scenario on a {}",
                scenario.grid()
            )));
        }
        if self.sensor != scenario.sensor() {
            return Err(mismatch(
                "the saved run's sensor differs from the scenario's".into(),
            ));
        }
        if self.objects != scenario.num_objects() {
            return Err(mismatch(format!(
                "the saved run tracks {} objects, the scenario has {}",
                self.objects,
                scenario.num_objects()
            )));
        }
        let options = Options::of(args);
        if self.options != options {
            return Err(mismatch(format!(
                "the saved run used {}, not {}",
                self.options.describe(),
                options.describe()
            )));
        }
        if args.backend == Backend::Joint {
            let cells = JointHistogram::<D>::required_cells(grid.len(), self.objects);
            if cells > u128::from(args.cell_budget) {
                return Err(Failure::from(Error::TooLarge {
                    cells,
                    budget: args.cell_budget,
                    bytes: cells.saturating_mul(8),
                }));
            }
        }
        let snapshots: Vec<Snapshot<D>> = serde_json::from_value(self.snapshots)
            .map_err(|e| Failure::line(format!("{path}: invalid saved state: snapshots: {e}")))?;
        if snapshots.len() != self.steps {
            return Err(mismatch(format!(
                "invalid saved state: {} snapshots for {} steps",
                snapshots.len(),
                self.steps
            )));
        }
        for (k, s) in snapshots.iter().enumerate() {
            if !snapshot_fits(s, grid, self.objects) {
                return Err(mismatch(format!(
                    "invalid saved state: snapshot {k} does not fit the {grid} with {} objects",
                    self.objects
                )));
            }
        }
        Ok(Resumed {
            path: self.path,
            steps: self.steps,
            snapshots,
            filter: self.filter,
        })
    }
}

/// Whether a snapshot has the grid's shape (outermost axis first) and one marginal per object,
/// every value finite.
fn snapshot_fits<const D: usize>(s: &Snapshot<D>, grid: Grid<D>, objects: usize) -> bool
where
    Dim<D>: FormatDim<D>,
{
    fn fits(v: &serde_json::Value, dims: &[usize]) -> bool {
        match (v, dims.split_last()) {
            (serde_json::Value::Number(n), None) => n.as_f64().is_some_and(f64::is_finite),
            (serde_json::Value::Array(items), Some((&outer, rest))) => {
                items.len() == outer && items.iter().all(|i| fits(i, rest))
            }
            _ => false,
        }
    }
    let dims = grid.dims();
    let shaped = |a: &<Dim<D> as FormatDim<D>>::Array| {
        serde_json::to_value(a).is_ok_and(|v| fits(&v, &dims))
    };
    s.log_evidence.is_finite()
        && shaped(&s.agent)
        && s.objects.len() == objects
        && s.objects.iter().all(shaped)
}

/// Writes `text` to `path` through a temporary file in the same directory and a rename, so that
/// `path` holds either its old content or all of the new one.
fn write_atomically(path: &str, text: &str) -> Result<(), Failure> {
    let target = std::path::Path::new(path);
    let name = target.file_name().ok_or_else(|| {
        Failure::line(format!("cannot save the state to {path}: not a file name"))
    })?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(".tmp{}", std::process::id()));
    let tmp = target.with_file_name(tmp_name);
    let fail = |e: std::io::Error| Failure::line(format!("cannot save the state to {path}: {e}"));
    let written = std::fs::File::create(&tmp).and_then(|mut f| {
        f.write_all(text.as_bytes())?;
        f.write_all(b"\n")?;
        f.sync_all()
    });
    if let Err(e) = written.and_then(|()| std::fs::rename(&tmp, target)) {
        std::fs::remove_file(&tmp).ok();
        return Err(fail(e));
    }
    Ok(())
}

impl Backend {
    /// The name on the command line.
    fn name(self) -> &'static str {
        match self {
            Backend::Joint => "joint",
            Backend::Histogram => "histogram",
            Backend::Pmf => "pmf",
            Backend::Particle => "particle",
            Backend::Mlmf => "mlmf",
        }
    }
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
    fn the_output_is_the_same_at_any_thread_count() {
        // 5,000 particles (several chunks of the parallel passes) in a 6x4 room, with noise.
        let file = std::env::temp_dir().join("haptic-cli-threads.json");
        std::fs::write(
            &file,
            r#"{"grid": {"width": 6, "height": 4}, "agent_prior": "uniform", "objects": [],
              "sensor": {"radius": 0, "p_detect": 0.9, "p_false": 0.1},
              "steps": [{"move": [1, 0], "walls": [false, false, true, false]},
                        {"move": [1, 1], "noise": [[0, 0.1, 0], [0.1, 0.6, 0.1], [0, 0.1, 0]],
                         "walls": [false, false, false, false]},
                        {"move": [-1, 0], "walls": [null, true, null, null]}]}"#,
        )
        .unwrap();
        let replay = |backend: &str, threads: &str| {
            let args = [
                "haptic",
                "replay",
                "--backend",
                backend,
                "--every-step",
                "--particles",
                "5000",
                "--threads",
                threads,
                file.to_str().unwrap(),
            ];
            let mut out = Vec::new();
            crate::run(args, &mut std::io::empty(), &mut out).unwrap();
            out
        };
        for backend in ["particle", "pmf", "joint"] {
            let one = replay(backend, "1");
            assert_eq!(replay(backend, "2"), one, "{backend}");
            assert_eq!(replay(backend, "3"), one, "{backend}");
            assert_eq!(replay(backend, "0"), one, "{backend}");
        }
        std::fs::remove_file(&file).ok();
    }

    #[test]
    fn the_manifold_proposal_is_reproducible_and_resumable() {
        let dir = std::env::temp_dir();
        let (whole, head, tail, state) = (
            dir.join("haptic-cli-manifold-whole.json"),
            dir.join("haptic-cli-manifold-head.json"),
            dir.join("haptic-cli-manifold-tail.json"),
            dir.join("haptic-cli-manifold-state.json"),
        );
        let file = |steps: &str| {
            format!(
                r#"{{"grid": {{"width": 8, "height": 5}}, "agent_prior": "uniform", "objects": [],
                  "sensor": {{"radius": 0, "p_detect": 1.0, "p_false": 0.0}}, "steps": [{steps}]}}"#
            )
        };
        let (a, b) = (
            r#"{"move": [-1, 0], "walls": [true, false, false, false]},
               {"move": [0, 1], "walls": [true, false, false, false]}"#,
            r#"{"move": [0, -1], "walls": [true, false, false, false]}"#,
        );
        std::fs::write(&whole, file(&format!("{a}, {b}"))).unwrap();
        std::fs::write(&head, file(a)).unwrap();
        std::fs::write(&tail, file(b)).unwrap();
        let run = |extra: &[&str], path: &std::path::Path| {
            let mut args = vec![
                "haptic",
                "replay",
                "--backend",
                "particle",
                // Few enough that the first touch starves the motion proposal (about 37
                // particles on the left column), so the manifold draws dual particles.
                "--particles",
                "300",
            ];
            args.extend_from_slice(extra);
            args.push(path.to_str().unwrap());
            let mut out = Vec::new();
            crate::run(args, &mut std::io::empty(), &mut out).map(|_| out)
        };
        let m = ["--proposal", "manifold"];
        let one = run(&[&m[..], &["--threads", "1"]].concat(), &whole).unwrap();
        assert_eq!(
            run(&[&m[..], &["--threads", "3"]].concat(), &whole).unwrap(),
            one
        );
        assert_ne!(
            run(&[], &whole).unwrap(),
            one,
            "the proposal changes the run"
        );
        let st = state.to_str().unwrap();
        run(&[&m[..], &["--save-state", st]].concat(), &head).unwrap();
        assert_eq!(
            run(&[&m[..], &["--resume", st]].concat(), &tail).unwrap(),
            one
        );
        // The proposal is one of the saved options.
        assert!(run(&["--resume", st], &tail).is_err());
        for f in [whole, head, tail, state] {
            std::fs::remove_file(f).ok();
        }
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
