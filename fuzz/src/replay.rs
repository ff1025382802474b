//! The `replay` target: arbitrary bytes as a scenario file, replayed on every backend.

use haptic_core::Result;
use haptic_core::scenario::{AnyScenario, Dim, FormatDim, ReplayOutput, Scenario, ScenarioFile};
use haptic_core::{Error, GridFrame};
use haptic_histogram::{HistogramFilter, JointHistogram};
use haptic_mlmf::{MeasurementMemoryFilter, MlmfConfig};
use haptic_particle::{ParticleConfig, ParticleFilter};
use haptic_pmf::{PmfConfig, PointMassFilter};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use serde_json::Value;

use super::{check_mass, prior_cells};

/// Largest grid [`replay`] runs (cells).
const REPLAY_CELL_LIMIT: usize = 4096;

/// Most steps [`replay`] runs.
const REPLAY_STEP_LIMIT: usize = 50;

/// Most objects [`replay`] runs.
const REPLAY_OBJECT_LIMIT: usize = 4;

/// Largest joint table [`replay`] allocates (cells).
const JOINT_CELL_BUDGET: u64 = 100_000;

/// Noise paths the MLMF keeps.
const MLMF_BRANCHES: usize = 16;

/// The MLMF's memory budget: commanded moves that press on walls split its trajectories, each
/// an exact memory of its own; past this the replay is refused with an error.
const MLMF_MEMORY: u64 = 256 << 20;

/// Particles of the particle filter, and the seed of its generator.
const PARTICLES: usize = 200;
const PARTICLE_SEED: u64 = 7;

/// The backends of `haptic replay`, in the order [`replay`] runs them.
const BACKENDS: [&str; 5] = ["joint", "mlmf", "histogram", "pmf", "particle"];

/// Replays `data`, read as a scenario file, on every backend as `haptic replay --every-step`
/// builds it, with small limits (a joint table of at most 100,000 cells, 200 particles of seed
/// 7, 16 MLMF noise paths): [`Scenario::replay`], one
/// [`apply_step`](haptic_core::replay::ScenarioStep::apply_step) per step.
/// Documents of more than 4096 grid cells, 50 steps or 4 objects are skipped: they are valid but
/// only slow; bytes that are not UTF-8 are skipped too (the tool refuses them unread).
///
/// Checks: a document that does not parse, or a replay that fails, is an error with a message;
/// the agent-only backends (histogram, point-mass, particle) refuse the first step of a
/// scenario with objects; a success gives marginals (final and per step) that are finite,
/// non-negative and sum to 1 within 1e-9, with a finite log evidence of at most 0 (to
/// rounding), one snapshot per step and the final one equal to the last step's; the histogram,
/// point-mass and (without objects) joint backends, all exact, agree to 1e-6.
pub fn replay(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let file = match ScenarioFile::from_json(text) {
        Ok(file) => file,
        Err(e) => return check_error("parse", &e),
    };
    let cells = prior_cells(&file) / (file.objects.len() + 1);
    if cells > REPLAY_CELL_LIMIT
        || file.steps.len() > REPLAY_STEP_LIMIT
        || file.objects.len() > REPLAY_OBJECT_LIMIT
    {
        return;
    }
    match AnyScenario::from_file(&file) {
        Ok(AnyScenario::Two(s)) => replay_everywhere(&s),
        Ok(AnyScenario::Three(s)) => replay_everywhere(&s),
        Err(e) => check_error("validate", &e),
    }
}

/// Replays `s` on every backend, checks each outcome, and compares the exact ones.
fn replay_everywhere<const D: usize>(s: &Scenario<D>)
where
    Dim<D>: FormatDim<D>,
{
    let mut results: Vec<(&str, Value)> = Vec::new();
    for backend in BACKENDS {
        match replay_on(s, backend) {
            Ok(out) => {
                assert!(
                    s.num_objects() == 0 || !agent_only(backend) || s.steps().is_empty(),
                    "{backend} replayed a scenario with objects"
                );
                results.push((backend, check_output(backend, &out, s.steps().len())));
            }
            Err(e) => {
                check_error(backend, &e);
                if s.num_objects() > 0 && agent_only(backend) {
                    assert!(
                        matches!(e, Error::AtStep { step: 0, .. }),
                        "{backend} refused a scenario with objects late: {e}"
                    );
                }
            }
        }
    }
    compare_exact(&results);
}

/// Whether `backend` tracks the agent alone.
fn agent_only(backend: &str) -> bool {
    matches!(backend, "histogram" | "pmf" | "particle")
}

/// Builds `backend` from `s` as `haptic replay` does and replays `s` through it, with a snapshot
/// per step.
fn replay_on<const D: usize>(s: &Scenario<D>, backend: &str) -> Result<ReplayOutput<D>>
where
    Dim<D>: FormatDim<D>,
{
    let (prior, objects, sensor) = (
        s.agent_prior().clone(),
        s.object_priors().to_vec(),
        s.sensor(),
    );
    let frame = GridFrame::unit(s.grid());
    let map = s.map().clone();
    match backend {
        "joint" => {
            let mut f =
                JointHistogram::with_cell_budget(prior, objects, sensor, JOINT_CELL_BUDGET)?
                    .with_map(map)?;
            s.replay(&mut f, true)
        }
        "mlmf" => {
            let config = MlmfConfig {
                max_branches: MLMF_BRANCHES,
                memory_budget: MLMF_MEMORY,
                ..MlmfConfig::default()
            };
            let mut f = MeasurementMemoryFilter::with_config(prior, objects, sensor, config)?
                .with_map(map)?;
            s.replay(&mut f, true)
        }
        "histogram" => s.replay(
            &mut HistogramFilter::new(prior, sensor)?.with_map(map)?,
            true,
        ),
        "pmf" => s.replay(
            &mut PointMassFilter::new(frame, prior, PmfConfig::default())?.with_map(map)?,
            true,
        ),
        "particle" => {
            let config = ParticleConfig {
                particles: PARTICLES,
                ..ParticleConfig::default()
            }
            .bounded_by(frame);
            let rng = ChaCha8Rng::seed_from_u64(PARTICLE_SEED);
            s.replay(
                &mut ParticleFilter::from_prior_on_map(frame, prior, map, config, rng)?,
                true,
            )
        }
        other => unreachable!("{other} is not one of BACKENDS"),
    }
}

/// Checks that an error renders as a message.
fn check_error(what: &str, e: &Error) {
    assert!(!e.to_string().is_empty(), "{what}: an empty message");
}

/// Checks the output of one successful replay; returns it as the tool's JSON.
fn check_output<const D: usize>(backend: &str, out: &ReplayOutput<D>, steps: usize) -> Value
where
    Dim<D>: FormatDim<D>,
{
    let v = serde_json::to_value(out).expect("a replay's output is JSON");
    let what = format!("{backend}, final");
    check_snapshot(&v, &what);
    let per_step = v["steps"].as_array().expect("every step is kept");
    assert_eq!(per_step.len(), steps, "{backend}: one snapshot per step");
    for (k, s) in per_step.iter().enumerate() {
        check_snapshot(s, &format!("{backend}, step {k}"));
    }
    if let Some(last) = per_step.last() {
        for key in ["agent", "objects", "log_evidence"] {
            assert_eq!(
                last[key], v[key],
                "{backend}: the final {key} is not the last step's"
            );
        }
    }
    v
}

/// Checks one snapshot: marginals of probabilities summing to 1, a finite log evidence.
fn check_snapshot(v: &Value, what: &str) {
    let mut agent = Vec::new();
    flatten(&v["agent"], &mut agent, what);
    check_mass(&agent, &format!("{what}: agent"));
    let objects = v["objects"].as_array().expect("objects is an array");
    for (i, o) in objects.iter().enumerate() {
        let mut m = Vec::new();
        flatten(o, &mut m, what);
        assert_eq!(m.len(), agent.len(), "{what}: object {i} on another grid");
        check_mass(&m, &format!("{what}: object {i}"));
    }
    let ev = v["log_evidence"]
        .as_f64()
        .unwrap_or_else(|| panic!("{what}: log evidence {} is not a number", v["log_evidence"]));
    assert!(ev.is_finite(), "{what}: log evidence {ev}");
    assert!(ev <= 1e-6, "{what}: log evidence {ev} > 0");
}

/// Appends the numbers of nested arrays to `out`.
fn flatten(v: &Value, out: &mut Vec<f64>, what: &str) {
    match v {
        Value::Array(items) => items.iter().for_each(|i| flatten(i, out, what)),
        Value::Number(n) => out.push(n.as_f64().expect("a number")),
        other => panic!("{what}: {other} in a marginal"),
    }
}

/// The exact agent-only backends (and the joint table when there are no objects) agree.
fn compare_exact(results: &[(&str, Value)]) {
    let exact: Vec<&(&str, Value)> = results
        .iter()
        .filter(|(b, v)| {
            matches!(*b, "histogram" | "pmf")
                || (*b == "joint" && v["objects"].as_array().is_some_and(Vec::is_empty))
        })
        .collect();
    for pair in exact.windows(2) {
        let ((a, va), (b, vb)) = (pair[0], pair[1]);
        let (mut ma, mut mb) = (Vec::new(), Vec::new());
        flatten(&va["agent"], &mut ma, a);
        flatten(&vb["agent"], &mut mb, b);
        assert_eq!(ma.len(), mb.len());
        for (x, y) in ma.iter().zip(&mb) {
            assert!((x - y).abs() <= 1e-6, "{a} and {b} disagree: {x} vs {y}");
        }
        let (ea, eb) = (
            va["log_evidence"].as_f64().unwrap(),
            vb["log_evidence"].as_f64().unwrap(),
        );
        assert!(
            (ea - eb).abs() <= 1e-6 * ea.abs().max(1.0),
            "{a} and {b} disagree on the log evidence: {ea} vs {eb}"
        );
    }
}
