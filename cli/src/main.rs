//! `haptic`: replay a recorded contact scenario through a filter backend.
//!
//! ```text
//! haptic replay [--backend joint|histogram] [--every-step] [--cell-budget N] FILE
//! ```
//!
//! Prints the scenario format's JSON output (agent and object marginals, log evidence) on
//! stdout. On any error it prints one line on stderr and exits with status 1.

use std::io::{Read, Write};
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};
use haptic_core::scenario::{ReplayOutput, Scenario};
use haptic_core::{Error, SlamBelief};
use haptic_histogram::{HistogramFilter, JointHistogram};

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
    /// The scenario file (`-` reads standard input).
    file: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Backend {
    /// The exact joint histogram over agent and objects (ground truth, small grids).
    Joint,
    /// The agent-only histogram filter (scenarios without objects).
    Histogram,
}

/// A failure of the tool: one line for stderr.
#[derive(Debug)]
struct Failure(String);

impl From<Error> for Failure {
    fn from(e: Error) -> Self {
        Failure(e.to_string())
    }
}

fn read_input(file: &str) -> Result<String, Failure> {
    let mut text = String::new();
    let res = if file == "-" {
        std::io::stdin().read_to_string(&mut text).map(|_| ())
    } else {
        std::fs::File::open(file).and_then(|mut f| f.read_to_string(&mut text).map(|_| ()))
    };
    res.map_err(|e| Failure(format!("cannot read {file}: {e}")))?;
    Ok(text)
}

fn replay(args: &ReplayArgs) -> Result<ReplayOutput, Failure> {
    let text = read_input(&args.file)?;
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
        Backend::Histogram => {
            if scenario.num_objects() > 0 {
                return Err(Failure(format!(
                    "the histogram backend tracks the agent alone, but the scenario has {} objects (use --backend joint)",
                    scenario.num_objects()
                )));
            }
            let mut f = HistogramFilter::new(prior, scenario.sensor())?;
            debug_assert_eq!(f.num_objects(), 0);
            scenario.replay(&mut f, args.every_step)?
        }
    };
    Ok(out)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Replay(args) => replay(args).and_then(|out| {
            let json = serde_json::to_string(&out).map_err(|e| Failure(e.to_string()))?;
            let mut stdout = std::io::stdout().lock();
            writeln!(stdout, "{json}").map_err(|e| Failure(format!("cannot write output: {e}")))
        }),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure(msg)) => {
            eprintln!("haptic: error: {}", msg.replace('\n', " "));
            ExitCode::FAILURE
        }
    }
}
