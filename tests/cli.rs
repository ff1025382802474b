//! The `haptic` tool, run as a process: what it prints, its exit statuses and messages, and
//! saved runs.
//!
//! Cargo builds a binary for the tests of its own package only, so this file is compiled by the
//! CLI package's test `cli/tests/cli.rs` (with the helpers of `tests/common`), not by the
//! integration suite of `tests/main.rs`.

use std::io::Write;
use std::process::{Command, Stdio};

use haptic::core::scenario::{ReplayOutput, Scenario};

use crate::common::{data, flat, flatten, joint_for, max_diff};

/// A run of the tool that did not succeed: its exit status, and what it printed on standard
/// error (without the `haptic: error: ` of input errors, and without the final newline).
#[derive(Clone, Debug, PartialEq, Eq)]
struct Failure {
    status: i32,
    message: String,
}

fn run(args: &[&str]) -> Result<String, Failure> {
    run_with(args, None)
}

fn run_stdin(args: &[&str], stdin: &str) -> Result<String, Failure> {
    run_with(args, Some(stdin))
}

/// Runs `haptic args...` with `stdin` on its standard input (none: an empty one). Returns its
/// standard output on success; checks that a failure prints nothing on standard output, and
/// that an input error (status 1) is one line on standard error.
fn run_with(args: &[&str], stdin: Option<&str>) -> Result<String, Failure> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_haptic"))
        .args(args)
        .stdin(if stdin.is_some() {
            Stdio::piped()
        } else {
            Stdio::null()
        })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the haptic binary runs");
    if let (Some(text), Some(mut pipe)) = (stdin, child.stdin.take()) {
        // The tool may exit before reading its input (a usage error, say): a closed pipe is
        // not a failure of the test.
        pipe.write_all(text.as_bytes()).ok();
    }
    let out = child.wait_with_output().expect("the haptic binary exits");
    let stdout = String::from_utf8(out.stdout).expect("the output is UTF-8");
    let stderr = String::from_utf8(out.stderr).expect("the messages are UTF-8");
    let status = out.status.code().expect("the tool exits with a status");
    if status == 0 {
        assert!(stderr.is_empty(), "a successful run printed {stderr:?}");
        return Ok(stdout);
    }
    assert!(stdout.is_empty(), "a failed run printed {stdout:?}");
    let message = if status == 1 {
        let line = stderr
            .strip_prefix("haptic: error: ")
            .and_then(|m| m.strip_suffix('\n'))
            .unwrap_or_else(|| panic!("not one error line: {stderr:?}"));
        assert!(!line.contains('\n'), "several lines: {stderr:?}");
        line.to_owned()
    } else {
        stderr.trim_end().to_owned()
    };
    Err(Failure { status, message })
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
    let s = Scenario::<2>::from_json(&std::fs::read_to_string(&path).unwrap()).unwrap();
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
    assert!(f.message.contains("quantum"), "{}", f.message);
    // Help is printed on standard output, with status 0.
    assert!(run(&["--help"]).unwrap().contains("replay"));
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

// Version 2: 3D scenarios.

fn golden_3d(name: &str) -> String {
    data(&format!("golden-3d/{name}.json"))
        .to_str()
        .unwrap()
        .to_owned()
}

fn expected_3d(name: &str) -> ReplayOutput<3> {
    let path = data(&format!("golden-3d/{name}.expected.json"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn parse3(out: &str) -> ReplayOutput<3> {
    serde_json::from_str(out).unwrap()
}

/// An object-free 3D room with walls in every axis and a 3x3x3 noise kernel.
const ROOM_3D: &str = r#"{"grid": {"width": 4, "height": 3, "depth": 3},
    "agent_prior": {"box": [0, 0, 0, 3, 2, 1]},
    "sensor": {"radius": 0, "p_detect": 0.9, "p_false": 0.1},
    "steps": [{"move": [1, 0, 0], "walls": [0, null, 1, null, null, 0]},
              {"move": [0, 1, 1], "walls": [null, 0, 0, null, 0, null],
               "noise": [[[0, 0, 0], [0, 0.05, 0], [0, 0, 0]],
                         [[0, 0.05, 0], [0.05, 0.7, 0.05], [0, 0.05, 0]],
                         [[0, 0, 0], [0, 0.05, 0], [0, 0, 0]]]},
              {"move": [0, 0, 1], "walls": [0, 0, null, 0, null, 1]}]}"#;

#[test]
fn replay_3d_prints_z_y_x_marginals_on_every_exact_backend() {
    let path = golden_3d("h05-agent");
    let exp = expected_3d("h05-agent");
    for backend in ["joint", "mlmf", "histogram", "pmf"] {
        let out = run(&["replay", "--backend", backend, &path]).unwrap();
        assert!(out.ends_with('\n') && out.trim_end().lines().count() == 1);
        let json: serde_json::Value = serde_json::from_str(&out).unwrap();
        // 4 layers of 4 rows of 4 values.
        let agent = json["agent"].as_array().unwrap();
        assert_eq!(agent.len(), 4, "{backend}");
        assert!(agent.iter().all(|l| {
            l.as_array().unwrap().len() == 4
                && l.as_array()
                    .unwrap()
                    .iter()
                    .all(|r| r.as_array().unwrap().len() == 4)
        }));
        let got = parse3(&out);
        let d = max_diff(&flat(&got.last.agent), &flat(&exp.last.agent));
        assert!(d < 1e-9, "{backend}: agent differs by {d}");
        assert!(
            (got.last.log_evidence - exp.last.log_evidence).abs() < 1e-9,
            "{backend}"
        );
        assert!(got.steps.is_none());
        let at = |k: &str| out.find(&format!("\"{k}\":")).unwrap();
        assert!(at("agent") < at("objects") && at("objects") < at("log_evidence"));
    }
}

#[test]
fn replay_3d_with_objects_on_joint_and_mlmf() {
    for name in ["h01", "h02", "h06"] {
        let exp = expected_3d(name);
        for backend in ["joint", "mlmf"] {
            let got = parse3(&run(&["replay", "--backend", backend, &golden_3d(name)]).unwrap());
            assert!(max_diff(&flat(&got.last.agent), &flat(&exp.last.agent)) < 1e-9);
            assert_eq!(got.last.objects.len(), exp.last.objects.len());
            for (a, b) in got.last.objects.iter().zip(&exp.last.objects) {
                assert!(max_diff(&flat(a), &flat(b)) < 1e-9, "{name} {backend}");
            }
            assert!((got.last.log_evidence - exp.last.log_evidence).abs() < 1e-9);
        }
    }
    // Noise with an object: the joint is exact.
    let exp = expected_3d("h03-noise");
    let got = parse3(&run(&["replay", &golden_3d("h03-noise")]).unwrap());
    assert!(max_diff(&flat(&got.last.objects[0]), &flat(&exp.last.objects[0])) < 1e-9);
    assert!((got.last.log_evidence - exp.last.log_evidence).abs() < 1e-9);
}

#[test]
fn every_step_in_3d() {
    let out = parse3(&run_stdin(&["replay", "--every-step", "-"], ROOM_3D).unwrap());
    let steps = out.steps.as_ref().unwrap();
    assert_eq!(steps.len(), 3);
    assert_eq!(steps.last(), Some(&out.last));
    assert!(
        steps
            .windows(2)
            .all(|w| w[1].log_evidence <= w[0].log_evidence + 1e-12)
    );
    // The first snapshot is the joint after one step.
    let s = Scenario::<3>::from_json(ROOM_3D).unwrap();
    let mut j = joint_for(&s);
    use haptic::prelude::*;
    j.predict(&s.steps()[0].motion).unwrap();
    j.update(&s.steps()[0].reading).unwrap();
    assert!(max_diff(&flat(&steps[0].agent), j.agent_marginal().mass()) < 1e-15);
    assert_eq!(steps[0].agent, j.agent_marginal().layers());
}

#[test]
fn pmf_and_particle_backends_replay_3d_rooms() {
    let hist = parse3(&run_stdin(&["replay", "--backend", "histogram", "-"], ROOM_3D).unwrap());
    let joint = parse3(&run_stdin(&["replay", "--backend", "joint", "-"], ROOM_3D).unwrap());
    assert!(max_diff(&flat(&hist.last.agent), &flat(&joint.last.agent)) < 1e-15);
    assert!((hist.last.log_evidence - joint.last.log_evidence).abs() < 1e-12);
    let pmf = parse3(&run_stdin(&["replay", "--backend", "pmf", "-"], ROOM_3D).unwrap());
    assert!(max_diff(&flat(&pmf.last.agent), &flat(&hist.last.agent)) < 1e-14);
    assert!((pmf.last.log_evidence - hist.last.log_evidence).abs() < 1e-12);
    let args = [
        "replay",
        "--backend",
        "particle",
        "--particles",
        "200000",
        "--seed",
        "5",
        "-",
    ];
    let pf = parse3(&run_stdin(&args, ROOM_3D).unwrap());
    let tv = 0.5
        * flat(&pf.last.agent)
            .iter()
            .zip(flat(&hist.last.agent))
            .map(|(a, b)| (a - b).abs())
            .sum::<f64>();
    assert!(tv < 0.02, "particle total variation {tv}");
    assert!((pf.last.log_evidence - hist.last.log_evidence).abs() < 0.02);
    assert_eq!(
        run_stdin(&args, ROOM_3D).unwrap(),
        run_stdin(&args, ROOM_3D).unwrap()
    );
    // The particle and point-mass backends agree with the golden answer under 3D noise too.
    let exp = expected_3d("h04-agent-noise");
    let pmf = parse3(&run(&["replay", "--backend", "pmf", &golden_3d("h04-agent-noise")]).unwrap());
    assert!(max_diff(&flat(&pmf.last.agent), &flat(&exp.last.agent)) < 1e-9);
    assert!((pmf.last.log_evidence - exp.last.log_evidence).abs() < 1e-9);
}

#[test]
fn agent_only_backends_refuse_3d_objects() {
    for backend in ["histogram", "pmf", "particle"] {
        let f = run(&["replay", "--backend", backend, &golden_3d("h02")]).unwrap_err();
        assert_eq!(f.status, 1);
        assert!(
            f.message.contains("tracks the agent alone") && f.message.contains("2 objects"),
            "{}",
            f.message
        );
    }
}

#[test]
fn errors_in_3d_files_are_one_line_naming_the_field_or_step() {
    for backend in ["joint", "mlmf", "histogram", "pmf", "particle"] {
        let f = run(&[
            "replay",
            "--backend",
            backend,
            &golden_3d("h07-contradiction"),
        ])
        .unwrap_err();
        assert_eq!(f.status, 1);
        assert!(
            f.message
                .starts_with("steps[2]: the evidence leaves no possible hypothesis")
                || backend == "particle" && f.message.starts_with("steps[2]:"),
            "{backend}: {}",
            f.message
        );
    }
    let mut v: serde_json::Value = serde_json::from_str(ROOM_3D).unwrap();
    v["steps"][1]["move"] = serde_json::json!([0, 1]);
    let f = run_stdin(&["replay", "-"], &v.to_string()).unwrap_err();
    assert!(f.message.starts_with("steps[1].move: "), "{}", f.message);
    assert!(!f.message.contains('\n'));
    let mut v: serde_json::Value = serde_json::from_str(ROOM_3D).unwrap();
    v["version"] = serde_json::json!(1);
    let f = run_stdin(&["replay", "-"], &v.to_string()).unwrap_err();
    assert!(f.message.starts_with("version: "), "{}", f.message);
    let mut v: serde_json::Value = serde_json::from_str(ROOM_3D).unwrap();
    v["steps"][0]["walls"] = serde_json::json!([0, null, 1, null]);
    let f = run_stdin(&["replay", "-"], &v.to_string()).unwrap_err();
    assert!(f.message.starts_with("steps[0].walls: "), "{}", f.message);
    // A 3D joint table past the budget is refused before allocating.
    let f = run(&["replay", "--cell-budget", "1000", &golden_3d("h02")]).unwrap_err();
    assert!(f.message.contains("19683 cells"), "{}", f.message);
}

// Saved runs: `--save-state` and `--resume`.

/// A fresh directory for one test's files.
fn scratch_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("haptic-cli-{}-{name}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The scenario document with only `steps[range]`; `other_prior` replaces the agent prior (a
/// resumed run must not use it).
fn part(doc: &serde_json::Value, range: std::ops::Range<usize>, other_prior: bool) -> String {
    let mut d = doc.clone();
    let steps = d["steps"].as_array().unwrap()[range].to_vec();
    d["steps"] = serde_json::Value::Array(steps);
    if other_prior {
        d["agent_prior"] = serde_json::json!("uniform");
    }
    d.to_string()
}

/// Replays `doc` in one go and split after step `k` (saved, then resumed, and for three parts
/// resumed and saved again), with and without `--every-step`: the outputs agree byte for byte,
/// and the first part's output is what the first part alone prints.
fn check_split_run(
    doc: &serde_json::Value,
    backend_args: &[&str],
    k: usize,
    dir: &std::path::Path,
) {
    let n = doc["steps"].as_array().unwrap().len();
    let k = k.min(n);
    let write = |name: &str, text: String| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_owned()
    };
    let whole = write("whole.json", doc.to_string());
    let a = write("a.json", part(doc, 0..k, false));
    let b = write("b.json", part(doc, k..n, true));
    let mid = (k + n) / 2;
    let b1 = write("b1.json", part(doc, k..mid, true));
    let b2 = write("b2.json", part(doc, mid..n, true));
    let state = dir.join("run.state").to_str().unwrap().to_owned();
    let state2 = dir.join("run2.state").to_str().unwrap().to_owned();
    for every in [false, true] {
        let with = |extra: &[&str], file: &str| {
            let mut args = vec!["replay"];
            args.extend_from_slice(backend_args);
            if every {
                args.push("--every-step");
            }
            args.extend_from_slice(extra);
            args.push(file);
            run(&args)
        };
        let single = with(&[], &whole);
        let first = with(&["--save-state", &state], &a);
        match &single {
            Err(f) => {
                // The error comes from A or from B, with the step counted over the whole run.
                let resumed = first.and_then(|_| with(&["--resume", &state], &b));
                assert_eq!(resumed.unwrap_err(), *f, "{backend_args:?} k = {k}");
            }
            Ok(single) => {
                assert_eq!(
                    first.unwrap(),
                    with(&[], &a).unwrap(),
                    "saving changes nothing"
                );
                let resumed = with(&["--resume", &state], &b).unwrap();
                assert_eq!(
                    &resumed, single,
                    "{backend_args:?} k = {k}, every = {every}"
                );
                // Three parts: resume and save in one run.
                with(&["--resume", &state, "--save-state", &state2], &b1).unwrap();
                let third = with(&["--resume", &state2], &b2).unwrap();
                assert_eq!(&third, single, "{backend_args:?} k = {k}, mid = {mid}");
            }
        }
    }
    // No temporary files are left behind.
    let names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.starts_with('.')), "{names:?}");
}

#[test]
fn a_saved_and_resumed_run_prints_what_one_run_prints() {
    use crate::common::{Gen, random_scenario, rng};
    let dir = scratch_dir("split");
    let particle = ["--backend", "particle", "--particles", "300", "--seed", "5"];
    let mlmf = ["--backend", "mlmf", "--max-branches", "4"];
    for seed in 0..12u64 {
        let k = seed as usize % 5;
        let slam = Gen {
            max_steps: 8,
            ..Gen::default()
        };
        let alone = Gen {
            max_objects: 0,
            max_steps: 8,
            ..Gen::default()
        };
        let flip = if seed % 3 == 0 { 0.2 } else { 0.0 };
        let docs = [
            (
                random_scenario::<2>(&mut rng(seed), slam, flip).to_json(),
                true,
            ),
            (
                random_scenario::<3>(
                    &mut rng(seed),
                    Gen {
                        max_width: 3,
                        max_height: 3,
                        ..slam
                    },
                    flip,
                )
                .to_json(),
                true,
            ),
            (
                random_scenario::<2>(&mut rng(seed), alone, flip).to_json(),
                false,
            ),
            (
                random_scenario::<3>(
                    &mut rng(seed),
                    Gen {
                        max_width: 3,
                        max_height: 3,
                        ..alone
                    },
                    flip,
                )
                .to_json(),
                false,
            ),
        ];
        for (text, objects) in docs {
            let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
            check_split_run(&doc, &["--backend", "joint"], k, &dir);
            check_split_run(&doc, &mlmf, k, &dir);
            if !objects {
                check_split_run(&doc, &["--backend", "histogram"], k, &dir);
                check_split_run(&doc, &["--backend", "pmf"], k, &dir);
                check_split_run(&doc, &particle, k, &dir);
            }
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn resuming_a_mismatched_or_corrupt_state_fails_cleanly() {
    let dir = scratch_dir("mismatch");
    let path = |name: &str| dir.join(name).to_str().unwrap().to_owned();
    let room = |width: u32, p_detect: f64, objects: &str, dims: &str| {
        format!(
            r#"{{"grid": {{"width": {width}, "height": 3{dims}}}, "agent_prior": "uniform", "objects": {objects},
              "sensor": {{"radius": 0, "p_detect": {p_detect}, "p_false": 0.1}},
              "steps": [{{"move": [1, 0{z}], "walls": [false, null, null, null{w}]}}]}}"#,
            z = if dims.is_empty() { "" } else { ", 0" },
            w = if dims.is_empty() { "" } else { ", null, null" },
        )
    };
    let write = |name: &str, text: &str| {
        std::fs::write(path(name), text).unwrap();
        path(name)
    };
    let base = write("base.json", &room(4, 0.9, "[]", ""));
    let state = path("s.state");
    for backend in ["joint", "histogram", "pmf", "particle", "mlmf"] {
        let args = [
            "replay",
            "--backend",
            backend,
            "--save-state",
            &state,
            &base,
        ];
        run(&args).unwrap();
        let saved = std::fs::read_to_string(&state).unwrap();
        let resume = |extra: &[&str], file: &str| {
            let mut a = vec!["replay", "--backend", backend, "--resume", &state];
            a.extend_from_slice(extra);
            a.push(file);
            run(&a)
        };
        assert!(resume(&[], &base).is_ok());
        let mut cases = vec![
            (write("wide.json", &room(5, 0.9, "[]", "")), "grid"),
            (write("sensor.json", &room(4, 0.8, "[]", "")), "sensor"),
            (
                write("3d.json", &room(4, 0.9, "[]", r#", "depth": 2"#)),
                "3D",
            ),
        ];
        if matches!(backend, "joint" | "mlmf") {
            cases.push((
                write("objects.json", &room(4, 0.9, r#"["uniform"]"#, "")),
                "objects",
            ));
        }
        for (file, what) in &cases {
            let f = resume(&[], file).unwrap_err();
            assert_eq!(f.status, 1, "{backend} {what}: {}", f.message);
            assert!(
                f.message.contains(what) && !f.message.contains('\n'),
                "{backend}: {}",
                f.message
            );
        }
        let other = if backend == "joint" { "mlmf" } else { "joint" };
        let f = run(&["replay", "--backend", other, "--resume", &state, &base]).unwrap_err();
        assert!(
            f.message.contains(&format!("--backend {backend}")),
            "{}",
            f.message
        );
        if backend == "particle" {
            let f = resume(&["--seed", "1"], &base).unwrap_err();
            assert!(f.message.contains("--seed 0"), "{}", f.message);
            let f = resume(&["--particles", "10"], &base).unwrap_err();
            assert!(f.message.contains("--particles 100000"), "{}", f.message);
        }
        if backend == "joint" {
            let f = resume(&["--cell-budget", "4"], &base).unwrap_err();
            assert!(f.message.contains("budget"), "{}", f.message);
        }
        // Corrupt, truncated, edited: errors of one line, and a failed run keeps the state.
        let mut v: serde_json::Value = serde_json::from_str(&saved).unwrap();
        v["filter"]["version"] = serde_json::json!(7);
        let edited = v.to_string();
        let mut v: serde_json::Value = serde_json::from_str(&saved).unwrap();
        v["snapshots"] = serde_json::json!([]);
        v["steps"] = serde_json::json!(3);
        let short = v.to_string();
        for bad in [
            "not json".to_owned(),
            saved[..saved.len() / 2].to_owned(),
            saved[..saved.len() - 3].to_owned(),
            edited,
            short,
            String::new(),
        ] {
            std::fs::write(&state, &bad).unwrap();
            let f = resume(&["--save-state", &state], &base).unwrap_err();
            assert_eq!(f.status, 1);
            assert!(
                f.message.starts_with(&state) && !f.message.contains('\n'),
                "{}",
                f.message
            );
            let prefixes = f.message.matches("invalid saved state").count();
            assert!(prefixes <= 1, "{}", f.message);
            assert_eq!(std::fs::read_to_string(&state).unwrap(), bad);
        }
        std::fs::remove_file(&state).ok();
        let f = resume(&[], &base).unwrap_err();
        assert!(f.message.starts_with("cannot read"), "{}", f.message);
    }
    // A state that cannot be written is an error too, and leaves nothing behind.
    let nowhere = path("no/such/dir/s.state");
    let f = run(&[
        "replay",
        "--backend",
        "histogram",
        "--save-state",
        &nowhere,
        &base,
    ])
    .unwrap_err();
    assert_eq!(f.status, 1);
    assert!(f.message.contains("cannot save"), "{}", f.message);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_failed_resumed_run_names_the_step_of_the_whole_run() {
    let dir = scratch_dir("steps");
    let a = dir.join("a.json");
    let b = dir.join("b.json");
    let head = r#"{"grid": {"width": 3, "height": 1}, "agent_prior": "uniform",
        "sensor": {"radius": 0, "p_detect": 1.0, "p_false": 0.0}, "steps": "#;
    std::fs::write(
        &a,
        format!(r#"{head}[{{"move": [1, 0]}}, {{"move": [0, 0]}}]}}"#),
    )
    .unwrap();
    // Step 1 of B (step 3 of the run) is a contradiction: the agent is at x >= 1.
    std::fs::write(
        &b,
        format!(
            r#"{head}[{{"move": [0, 0]}}, {{"move": [0, 0], "walls": [true, null, null, null]}}]}}"#
        ),
    )
    .unwrap();
    let state = dir.join("s.state");
    let (a, b, state) = (
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        state.to_str().unwrap(),
    );
    for backend in ["joint", "histogram", "pmf", "mlmf"] {
        run(&["replay", "--backend", backend, "--save-state", state, a]).unwrap();
        let f = run(&["replay", "--backend", backend, "--resume", state, b]).unwrap_err();
        assert!(
            f.message.starts_with("steps[3]: "),
            "{backend}: {}",
            f.message
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

// Version 3: known maps and commanded motion.

fn golden_v3(name: &str) -> String {
    data(&format!("golden-v3/{name}.json"))
        .to_str()
        .unwrap()
        .to_owned()
}

/// The golden version-3 files through the binary, on the backends that take the file's map:
/// the brute force's answers to 1e-9.
#[test]
fn replay_golden_v3_files() {
    for (name, backends) in [
        ("m01-spec", &["joint", "histogram", "mlmf", "pmf"][..]),
        ("m02-corridor", &["joint", "histogram", "mlmf", "pmf"][..]),
        ("m03-measured-object", &["joint"][..]),
        ("m04-3d-commanded", &["joint"][..]),
    ] {
        let want: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(data(&format!("golden-v3/{name}.expected.json"))).unwrap(),
        )
        .unwrap();
        for backend in backends {
            let out = run(&["replay", "--backend", backend, &golden_v3(name)]).unwrap();
            let got: serde_json::Value = serde_json::from_str(&out).unwrap();
            for key in ["agent", "objects"] {
                let d = max_diff(&flat(&[got[key].clone()]), &flat(&[want[key].clone()]));
                assert!(d < 1e-9, "{name} {backend} {key}: {d}");
            }
            let e = got["log_evidence"].as_f64().unwrap() - want["log_evidence"].as_f64().unwrap();
            assert!(e.abs() < 1e-9, "{name} {backend}: {e}");
        }
    }
    for backend in ["joint", "histogram", "mlmf", "pmf"] {
        let f = run(&[
            "replay",
            "--backend",
            backend,
            &golden_v3("m05-contradiction"),
        ])
        .unwrap_err();
        assert_eq!(f.status, 1);
        assert!(
            f.message
                .starts_with("steps[2]: the evidence leaves no possible hypothesis"),
            "{backend}: {}",
            f.message
        );
    }
}

/// Hostile version-3 files: one line on standard error naming the field, status 1, nothing on
/// standard output (checked by `run_with`).
#[test]
fn hostile_v3_files_fail_with_one_line_naming_the_field() {
    use serde_json::json;
    let base: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(golden_v3("m01-spec")).unwrap()).unwrap();
    let base_3d: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(golden_v3("m04-3d-commanded")).unwrap())
            .unwrap();
    type Edit = fn(&mut serde_json::Value);
    let cases: [(&serde_json::Value, Edit, &str); 9] = [
        (
            &base,
            |v| v["map"]["boxes"][0] = json!([4, 1, 6, 2]),
            "map.boxes[0]: ",
        ),
        (
            &base_3d,
            |v| v["map"]["boxes"][1] = json!([2, 0, 2, 0]),
            "map.boxes[1]: ",
        ),
        (
            &base,
            |v| v["map"]["boxes"][0] = json!([2, 1, 0, 3, 2, 0]),
            "map.boxes[0]: ",
        ),
        (
            &base,
            |v| v["map"]["boxes"][0] = json!([3, 1, 2, 2]),
            "map.boxes[0]: ",
        ),
        (
            &base,
            |v| v["agent_prior"] = json!({"box": [2, 1, 3, 2]}),
            "agent_prior: ",
        ),
        (&base, |v| v["motion"] = json!("teleport"), "motion"),
        (&base, |v| v["version"] = json!(2), "map: "),
        (&base, |v| v["map"] = json!({"boxs": [[2, 1, 3, 2]]}), "map"),
        (
            &base_3d,
            |v| v["objects"][0] = json!({"box": [1, 1, 0, 1, 1, 1]}),
            "objects[0]: ",
        ),
    ];
    for (i, (doc, edit, prefix)) in cases.into_iter().enumerate() {
        let mut v = doc.clone();
        edit(&mut v);
        for backend in ["joint", "histogram", "mlmf"] {
            let f = run_stdin(&["replay", "--backend", backend, "-"], &v.to_string()).unwrap_err();
            assert_eq!(f.status, 1, "case {i} {backend}");
            assert!(
                f.message.starts_with(prefix),
                "case {i} {backend}: {}",
                f.message
            );
        }
    }
}
