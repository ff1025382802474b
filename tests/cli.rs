//! The `haptic` tool, driven in-process.

use haptic::core::scenario::{ReplayOutput, Scenario};

use crate::common::{data, flatten, joint_for, max_diff};

fn run(args: &[&str]) -> Result<String, haptic_cli::Failure> {
    run_stdin(args, "")
}

fn run_stdin(args: &[&str], stdin: &str) -> Result<String, haptic_cli::Failure> {
    let mut argv = vec!["haptic"];
    argv.extend_from_slice(args);
    let mut out = Vec::new();
    haptic_cli::run(argv, &mut stdin.as_bytes(), &mut out)?;
    Ok(String::from_utf8(out).unwrap())
}

fn golden(name: &str) -> String {
    data(&format!("golden/{name}.json"))
        .to_str()
        .unwrap()
        .to_owned()
}

#[test]
fn replay_joint_prints_the_format_output() {
    let out = run(&["replay", "--backend", "joint", &golden("g04")]).unwrap();
    assert!(out.ends_with('\n') && out.trim_end().lines().count() == 1);
    let got: ReplayOutput = serde_json::from_str(&out).unwrap();
    let exp: ReplayOutput =
        serde_json::from_str(&std::fs::read_to_string(data("golden/g04.expected.json")).unwrap())
            .unwrap();
    assert!(max_diff(&flatten(&got.last.agent), &flatten(&exp.last.agent)) < 1e-9);
    assert_eq!(got.last.objects.len(), 2);
    assert!((got.last.log_evidence - exp.last.log_evidence).abs() < 1e-9);
    assert!(got.steps.is_none());
    // The keys come in the format's order.
    let at = |k: &str| out.find(&format!("\"{k}\":")).unwrap();
    assert!(at("agent") < at("objects") && at("objects") < at("log_evidence"));
}

#[test]
fn every_step_adds_one_snapshot_per_step() {
    let path = golden("g02");
    let out: ReplayOutput =
        serde_json::from_str(&run(&["replay", "--every-step", &path]).unwrap()).unwrap();
    let s = Scenario::from_json(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let steps = out.steps.unwrap();
    assert_eq!(steps.len(), s.steps().len());
    assert_eq!(steps.last().unwrap(), &out.last);
    // The first snapshot is the joint after one step.
    let mut j = joint_for(&s);
    use haptic::prelude::*;
    j.predict(&s.steps()[0].motion).unwrap();
    j.update(&s.steps()[0].reading).unwrap();
    assert!(max_diff(&flatten(&steps[0].agent), j.agent_marginal().mass()) < 1e-15);
    assert!(
        steps
            .windows(2)
            .all(|w| w[1].log_evidence <= w[0].log_evidence + 1e-12)
    );
}

#[test]
fn histogram_backend_agrees_with_joint_and_refuses_objects() {
    let text = r#"{"grid": {"width": 5, "height": 3}, "agent_prior": "uniform", "objects": [],
        "sensor": {"radius": 0, "p_detect": 0.9, "p_false": 0.1},
        "steps": [{"move": [1, 0], "walls": [0, 1, null, null]},
                  {"move": [0, 1], "walls": [0, 0, 0, 1], "noise": [[0, 0.1, 0], [0.1, 0.6, 0.1], [0, 0.1, 0]]}]}"#;
    let h = run_stdin(&["replay", "--backend", "histogram", "-"], text).unwrap();
    let j = run_stdin(&["replay", "--backend", "joint", "-"], text).unwrap();
    let (h, j): (ReplayOutput, ReplayOutput) = (
        serde_json::from_str(&h).unwrap(),
        serde_json::from_str(&j).unwrap(),
    );
    assert!(max_diff(&flatten(&h.last.agent), &flatten(&j.last.agent)) < 1e-15);
    assert!((h.last.log_evidence - j.last.log_evidence).abs() < 1e-14);
    let f = run(&["replay", "--backend", "histogram", &golden("g01")]).unwrap_err();
    assert_eq!(f.status, 1);
    assert!(
        f.message.contains("tracks the agent alone") && f.message.contains("1 objects"),
        "{}",
        f.message
    );
}

#[test]
fn contradictions_name_the_step() {
    let f = run(&["replay", &golden("g09-contradiction")]).unwrap_err();
    assert_eq!(f.status, 1);
    assert!(!f.message.contains('\n'));
    assert!(
        f.message
            .starts_with("steps[0]: the evidence leaves no possible hypothesis"),
        "{}",
        f.message
    );
    let text = r#"{"grid": {"width": 3, "height": 1}, "agent_prior": "uniform", "objects": ["uniform"],
        "sensor": {"radius": 0, "p_detect": 1, "p_false": 0},
        "steps": [{"move": [0, 0], "contacts": [1]}, {"move": [0, 0], "contacts": [0]}]}"#;
    let f = run_stdin(&["replay", "-"], text).unwrap_err();
    assert!(f.message.starts_with("steps[1]:"), "{}", f.message);
    assert!(f.message.contains("the measurement"), "{}", f.message);
}

#[test]
fn malformed_files_and_oversized_tables_fail_cleanly() {
    let f = run_stdin(&["replay", "-"], "{\"grid\": {\"width\": 2}").unwrap_err();
    assert_eq!(f.status, 1);
    assert!(f.message.starts_with("grid"), "{}", f.message);
    assert!(!f.message.contains('\n'));
    let f = run(&["replay", "/nonexistent/scenario.json"]).unwrap_err();
    assert!(
        f.message
            .starts_with("cannot read /nonexistent/scenario.json"),
        "{}",
        f.message
    );
    let f = run(&["replay", &golden("g10-mlmf-20x20x3")]).unwrap_err();
    assert!(
        f.message.contains("25600000000 cells") && f.message.contains("budget"),
        "{}",
        f.message
    );
    let f = run(&["replay", "--cell-budget", "100", &golden("g01")]).unwrap_err();
    assert!(f.message.contains("1296 cells"), "{}", f.message);
}

#[test]
fn usage_errors_use_status_two() {
    let f = run(&["replay", "--backend", "quantum", "x.json"]).unwrap_err();
    assert_eq!(f.status, 2);
    let f = run(&["--help"]).unwrap_err();
    assert_eq!(f.status, 0);
    assert!(f.message.contains("replay"));
}

#[test]
fn mlmf_backend_matches_joint_and_runs_beyond_any_joint_table() {
    for name in ["g02", "g06"] {
        let j: ReplayOutput =
            serde_json::from_str(&run(&["replay", "--backend", "joint", &golden(name)]).unwrap())
                .unwrap();
        let m: ReplayOutput =
            serde_json::from_str(&run(&["replay", "--backend", "mlmf", &golden(name)]).unwrap())
                .unwrap();
        assert!(
            max_diff(&flatten(&m.last.agent), &flatten(&j.last.agent)) < 1e-9,
            "{name}"
        );
        for (a, b) in m.last.objects.iter().zip(&j.last.objects) {
            assert!(max_diff(&flatten(a), &flatten(b)) < 1e-9, "{name}");
        }
        assert!((m.last.log_evidence - j.last.log_evidence).abs() < 1e-9);
    }
    let out: ReplayOutput = serde_json::from_str(
        &run(&["replay", "--backend", "mlmf", &golden("g10-mlmf-20x20x3")]).unwrap(),
    )
    .unwrap();
    let exp: ReplayOutput = serde_json::from_str(
        &std::fs::read_to_string(data("golden/g10-mlmf-20x20x3.expected.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(out.last.objects.len(), 3);
    assert!(
        max_diff(
            &flatten(&out.last.objects[2]),
            &flatten(&exp.last.objects[2])
        ) < 1e-9
    );
    let f = run(&["replay", "--backend", "mlmf", &golden("g09-contradiction")]).unwrap_err();
    assert!(
        f.message
            .starts_with("steps[0]: the evidence leaves no possible hypothesis"),
        "{}",
        f.message
    );
    let f = run(&[
        "replay",
        "--backend",
        "mlmf",
        "--max-branches",
        "0",
        &golden("g07-noise"),
    ])
    .unwrap_err();
    assert!(f.message.contains("max_branches"), "{}", f.message);
}

#[test]
fn pmf_and_particle_backends_replay_object_free_scenarios() {
    let text = r#"{"grid": {"width": 6, "height": 4}, "agent_prior": {"box": [0, 0, 3, 3]}, "objects": [],
        "sensor": {"radius": 0, "p_detect": 0.9, "p_false": 0.1},
        "steps": [{"move": [1, 0], "walls": [0, 0, 1, null]},
                  {"move": [0, 1], "walls": [null, 0, 0, 0], "noise": [[0, 0.1, 0], [0.1, 0.6, 0.1], [0, 0.1, 0]]},
                  {"move": [2, 0], "walls": [0, null, null, 1]}]}"#;
    let parse = |s: String| serde_json::from_str::<ReplayOutput>(&s).unwrap();
    let hist = parse(run_stdin(&["replay", "--backend", "histogram", "-"], text).unwrap());
    let pmf = parse(run_stdin(&["replay", "--backend", "pmf", "--every-step", "-"], text).unwrap());
    assert!(max_diff(&flatten(&pmf.last.agent), &flatten(&hist.last.agent)) < 1e-15);
    assert!((pmf.last.log_evidence - hist.last.log_evidence).abs() < 1e-12);
    assert_eq!(pmf.steps.unwrap().len(), 3);
    let args = [
        "replay",
        "--backend",
        "particle",
        "--particles",
        "200000",
        "--seed",
        "3",
        "-",
    ];
    let pf = parse(run_stdin(&args, text).unwrap());
    let tv = 0.5
        * flatten(&pf.last.agent)
            .iter()
            .zip(flatten(&hist.last.agent))
            .map(|(a, b)| (a - b).abs())
            .sum::<f64>();
    assert!(tv < 0.02, "particle total variation {tv}");
    assert!((pf.last.log_evidence - hist.last.log_evidence).abs() < 0.02);
    // Same seed, same answer; objects are refused.
    assert_eq!(
        run_stdin(&args, text).unwrap(),
        run_stdin(&args, text).unwrap()
    );
    let f = run(&["replay", "--backend", "particle", &golden("g01")]).unwrap_err();
    assert!(
        f.message.contains("tracks the agent alone"),
        "{}",
        f.message
    );
    let f = run_stdin(
        &["replay", "--backend", "particle", "--particles", "0", "-"],
        text,
    )
    .unwrap_err();
    assert!(f.message.contains("particles"), "{}", f.message);
}
