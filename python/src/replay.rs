//! `haptic replay` in-process: the command-line tool's own code path (`haptic_cli::run`).

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::common::ZeroEvidence;

/// The text of [`haptic_core::Error::ZeroEvidence`] messages, by which a failed replay is told
/// apart (the tool reports errors as one line of text).
const ZERO_EVIDENCE: &str = "the evidence leaves no possible hypothesis";

/// Runs `haptic replay` on a scenario, given as a file path or (`is_path` false) as its JSON
/// text, and returns what the tool prints (one line of JSON). Errors are the tool's messages:
/// `ZeroEvidence` for contradictory evidence, `ValueError` otherwise.
#[pyfunction]
#[pyo3(signature = (source, is_path, backend="joint", every_step=false, particles=None,
    seed=0, proposal="motion", max_branches=None, cell_budget=None, threads=1))]
#[allow(clippy::too_many_arguments)]
pub fn replay_json(
    py: Python<'_>,
    source: String,
    is_path: bool,
    backend: &str,
    every_step: bool,
    particles: Option<usize>,
    seed: u64,
    proposal: &str,
    max_branches: Option<usize>,
    cell_budget: Option<u64>,
    threads: usize,
) -> PyResult<String> {
    let mut args: Vec<String> = ["haptic", "replay", "--backend", backend]
        .iter()
        .map(|s| s.to_string())
        .collect();
    if every_step {
        args.push("--every-step".into());
    }
    let mut opt = |name: &str, value: Option<String>| {
        if let Some(v) = value {
            args.push(name.into());
            args.push(v);
        }
    };
    opt("--particles", particles.map(|n| n.to_string()));
    opt("--seed", Some(seed.to_string()));
    opt("--proposal", Some(proposal.to_string()));
    opt("--max-branches", max_branches.map(|n| n.to_string()));
    opt("--cell-budget", cell_budget.map(|n| n.to_string()));
    opt("--threads", Some(threads.to_string()));
    // `--` so that a file name starting with `-` is not read as an option.
    args.push("--".into());
    let (file, stdin) = if is_path {
        (source, String::new())
    } else {
        ("-".to_string(), source)
    };
    args.push(file);
    let out = py.detach(|| {
        let mut out = Vec::new();
        haptic_cli::run(args, &mut stdin.as_bytes(), &mut out).map(|()| out)
    });
    match out {
        Ok(bytes) => String::from_utf8(bytes)
            .map_err(|e| PyValueError::new_err(format!("the output is not UTF-8: {e}"))),
        Err(f) if f.message.contains(ZERO_EVIDENCE) => Err(ZeroEvidence::new_err(f.message)),
        Err(f) => Err(PyValueError::new_err(f.message.trim_end().to_string())),
    }
}
