//! Every rule of the scenario format has a test that checks the error, field and message.

use haptic::core::scenario::Scenario;
use haptic::prelude::*;

const GOOD: &str = r#"{
  "grid": {"width": 6, "height": 4},
  "agent_prior": {"box": [0, 0, 2, 3]},
  "objects": ["uniform", [[1, 1, 1, 1, 1, 1], [1, 1, 1, 1, 1, 1], [0, 0, 0, 1, 1, 1], [0, 0, 0, 1, 1, 1]]],
  "sensor": {"radius": 0, "p_detect": 0.95, "p_false": 0.01},
  "steps": [
    {"move": [1, 0], "contacts": [0, 0]},
    {"move": [0, 1], "contacts": [0, 1], "walls": [false, false, false, true]},
    {"move": [1, 0], "contacts": [0, null], "noise": [[0, 0.05, 0], [0.05, 0.8, 0.05], [0, 0.05, 0]]}
  ]
}"#;

fn value() -> serde_json::Value {
    serde_json::from_str(GOOD).unwrap()
}

/// Parses a modified document; returns the error's path and message.
fn reject(edit: impl FnOnce(&mut serde_json::Value)) -> (String, String) {
    let mut v = value();
    edit(&mut v);
    reject_text(&v.to_string())
}

fn reject_text(text: &str) -> (String, String) {
    match Scenario::from_json(text) {
        Err(Error::Scenario { path, message }) => (path, message),
        Err(other) => panic!("wrong error kind: {other}"),
        Ok(_) => panic!("accepted an invalid scenario: {text}"),
    }
}

#[test]
fn the_format_example_parses_with_its_meaning() {
    let s = Scenario::from_json(GOOD).unwrap();
    assert_eq!((s.grid().width(), s.grid().height()), (6, 4));
    assert_eq!(s.num_objects(), 2);
    assert!((s.agent_prior().at(Cell::new(2, 3)) - 1.0 / 12.0).abs() < 1e-15);
    assert_eq!(s.agent_prior().at(Cell::new(3, 0)), 0.0);
    // Weighted prior: row y = 2 (third row) has zeros at x < 3.
    assert_eq!(s.object_priors()[1].at(Cell::new(0, 2)), 0.0);
    assert!((s.object_priors()[1].at(Cell::new(0, 0)) - 1.0 / 18.0).abs() < 1e-15);
    let st = &s.steps()[1];
    assert_eq!((st.motion.dx, st.motion.dy), (0, 1));
    assert_eq!(st.reading.contacts, vec![Some(false), Some(true)]);
    assert_eq!(
        st.reading.walls,
        WallReadings([Some(false), Some(false), Some(false), Some(true)])
    );
    assert_eq!(s.steps()[2].reading.contacts, vec![Some(false), None]);
    assert_eq!(s.steps()[2].motion.noise.unwrap().weights()[1][1], 0.8);
    assert!(!s.is_deterministic());
}

#[test]
fn readings_may_be_written_as_numbers_or_booleans() {
    let mut v = value();
    v["steps"][0]["contacts"] = serde_json::json!([true, false]);
    v["steps"][0]["walls"] = serde_json::json!([1, 0, null, 1]);
    let s = Scenario::from_json(&v.to_string()).unwrap();
    assert_eq!(s.steps()[0].reading.contacts, vec![Some(true), Some(false)]);
    assert_eq!(
        s.steps()[0].reading.walls,
        WallReadings([Some(true), Some(false), None, Some(true)])
    );
}

#[test]
fn malformed_json() {
    let (path, msg) = reject_text("{\"grid\": ");
    assert_eq!(path, "grid");
    assert!(msg.contains("EOF"), "{msg}");
    let (path, _) = reject_text("[1, 2]");
    assert_eq!(path, "(root)");
    let (path, msg) = reject_text(&format!("{GOOD} {{}}"));
    assert_eq!(path, "(root)");
    assert!(msg.contains("trailing"), "{msg}");
}

#[test]
fn missing_and_unknown_fields() {
    let (path, msg) = reject(|v| {
        v.as_object_mut().unwrap().remove("sensor");
    });
    assert_eq!(path, "(root)");
    assert!(msg.contains("missing field `sensor`"), "{msg}");
    let (path, msg) = reject(|v| v["stepz"] = serde_json::json!([]));
    assert_eq!(path, "stepz");
    assert!(msg.contains("unknown field"), "{msg}");
    let (path, msg) = reject(|v| v["steps"][1]["wall"] = serde_json::json!([0, 0, 0, 0]));
    assert_eq!(path, "steps[1].wall");
    assert!(msg.contains("unknown field"), "{msg}");
}

#[test]
fn version_must_be_one() {
    let mut v = value();
    v["version"] = serde_json::json!(1);
    assert!(Scenario::from_json(&v.to_string()).is_ok());
    let (path, msg) = reject(|v| v["version"] = serde_json::json!(2));
    assert_eq!(path, "version");
    assert!(msg.contains("unsupported format version 2"));
}

#[test]
fn grid_sizes() {
    let (path, msg) = reject(|v| v["grid"]["width"] = serde_json::json!(0));
    assert_eq!(path, "grid");
    assert!(msg.contains("at least 1"), "{msg}");
    let (path, _) = reject(|v| v["grid"]["height"] = serde_json::json!(-2));
    assert_eq!(path, "grid.height");
    let (path, _) = reject(|v| v["grid"]["height"] = serde_json::json!(2.5));
    assert_eq!(path, "grid.height");
    let (path, msg) =
        reject(|v| v["grid"] = serde_json::json!({"width": 100000, "height": 100000}));
    assert_eq!(path, "grid");
    assert!(msg.contains("more than"), "{msg}");
}

#[test]
fn prior_kinds() {
    let (path, msg) = reject(|v| v["agent_prior"] = serde_json::json!("gaussian"));
    assert_eq!(path, "agent_prior");
    assert!(msg.contains("uniform"), "{msg}");
    let (path, _) = reject(|v| v["agent_prior"] = serde_json::json!(3));
    assert_eq!(path, "agent_prior");
    let (path, msg) = reject(|v| v["agent_prior"] = serde_json::json!({"circle": [1, 1, 1]}));
    assert_eq!(path, "agent_prior");
    assert!(msg.contains("unknown field `circle`"), "{msg}");
}

#[test]
fn box_priors() {
    let (path, msg) = reject(|v| v["agent_prior"]["box"] = serde_json::json!([0, 0, 6, 3]));
    assert_eq!(path, "agent_prior.box");
    assert!(msg.contains("inside the 6x4 grid"), "{msg}");
    let (path, msg) = reject(|v| v["agent_prior"]["box"] = serde_json::json!([3, 0, 2, 3]));
    assert_eq!(path, "agent_prior.box");
    assert!(msg.contains("ordered"), "{msg}");
    let (path, _) = reject(|v| v["agent_prior"]["box"] = serde_json::json!([-1, 0, 2, 3]));
    assert_eq!(path, "agent_prior.box");
    let (path, msg) = reject(|v| v["agent_prior"]["box"] = serde_json::json!([0, 0, 2]));
    assert_eq!(path, "agent_prior.box");
    assert!(msg.contains("length"), "{msg}");
}

#[test]
fn weight_priors() {
    let (path, msg) = reject(|v| v["objects"][1] = serde_json::json!([[1, 1, 1, 1, 1, 1]]));
    assert_eq!(path, "objects[1]");
    assert!(msg.contains("expected 4 rows"), "{msg}");
    let (path, msg) = reject(|v| v["objects"][1][2] = serde_json::json!([1, 1, 1]));
    assert_eq!(path, "objects[1][2]");
    assert!(msg.contains("expected 6 weights"), "{msg}");
    let (path, msg) = reject(|v| v["objects"][1][3][4] = serde_json::json!(-0.5));
    assert_eq!(path, "objects[1][3][4]");
    assert!(msg.contains("non-negative"), "{msg}");
    let (path, msg) = reject(|v| v["objects"][1] = serde_json::json!(vec![vec![0; 6]; 4]));
    assert_eq!(path, "objects[1]");
    assert!(msg.contains("no mass"), "{msg}");
    let (path, _) = reject(|v| v["objects"][1][0][0] = serde_json::json!("x"));
    assert_eq!(path, "objects[1][0][0]");
}

#[test]
fn sensor_parameters() {
    let (path, msg) = reject(|v| v["sensor"]["p_detect"] = serde_json::json!(1.2));
    assert_eq!(path, "sensor.p_detect");
    assert!(msg.contains("[0, 1]") && msg.contains("1.2"), "{msg}");
    let (path, _) = reject(|v| v["sensor"]["p_false"] = serde_json::json!(-0.1));
    assert_eq!(path, "sensor.p_false");
    let (path, _) = reject(|v| v["sensor"]["radius"] = serde_json::json!(-1));
    assert_eq!(path, "sensor.radius");
    let (path, msg) = reject(|v| {
        v["sensor"].as_object_mut().unwrap().remove("p_false");
    });
    assert_eq!(path, "sensor");
    assert!(msg.contains("missing field `p_false`"), "{msg}");
}

#[test]
fn contact_readings() {
    let (path, msg) = reject(|v| v["steps"][1]["contacts"] = serde_json::json!([0]));
    assert_eq!(path, "steps[1].contacts");
    assert!(msg.contains("one reading per object (2), found 1"), "{msg}");
    let (path, msg) = reject(|v| v["steps"][2]["contacts"][0] = serde_json::json!(2));
    assert_eq!(path, "steps[2].contacts[0]");
    assert!(msg.contains("0, 1, false, true or null"), "{msg}");
    let (path, _) = reject(|v| v["steps"][2]["contacts"][1] = serde_json::json!(0.5));
    assert_eq!(path, "steps[2].contacts[1]");
    let (path, _) = reject(|v| v["steps"][0]["contacts"][1] = serde_json::json!("yes"));
    assert_eq!(path, "steps[0].contacts[1]");
    // Absent contacts mean no reading of any object.
    let mut v = value();
    v["steps"][0].as_object_mut().unwrap().remove("contacts");
    let s = Scenario::from_json(&v.to_string()).unwrap();
    assert_eq!(s.steps()[0].reading.contacts, vec![None, None]);
}

#[test]
fn wall_readings() {
    let (path, msg) = reject(|v| v["steps"][1]["walls"] = serde_json::json!([0, 0, 1]));
    assert_eq!(path, "steps[1].walls");
    assert!(msg.contains("length"), "{msg}");
    let (path, _) = reject(|v| v["steps"][1]["walls"][3] = serde_json::json!(-1));
    assert_eq!(path, "steps[1].walls[3]");
}

#[test]
fn moves() {
    let (path, _) = reject(|v| v["steps"][0]["move"] = serde_json::json!([1, 0, 0]));
    assert_eq!(path, "steps[0].move");
    let (path, _) = reject(|v| v["steps"][0]["move"] = serde_json::json!([0.5, 0]));
    assert_eq!(path, "steps[0].move[0]");
    let (path, msg) = reject(|v| {
        v["steps"][0].as_object_mut().unwrap().remove("move");
    });
    assert_eq!(path, "steps[0]");
    assert!(msg.contains("missing field `move`"), "{msg}");
}

#[test]
fn noise_kernels() {
    let (path, msg) = reject(|v| v["steps"][2]["noise"][0][1] = serde_json::json!(-0.05));
    assert_eq!(path, "steps[2].noise");
    assert!(msg.contains("[0, 1]"), "{msg}");
    let (path, msg) = reject(|v| v["steps"][2]["noise"][1][1] = serde_json::json!(0.5));
    assert_eq!(path, "steps[2].noise");
    assert!(msg.contains("sum to 1"), "{msg}");
    let (path, _) = reject(|v| v["steps"][2]["noise"] = serde_json::json!([[0, 1, 0], [0, 0, 0]]));
    assert_eq!(path, "steps[2].noise");
}

#[test]
fn empty_objects_and_steps_are_valid() {
    let s = Scenario::from_json(
        r#"{"grid": {"width": 2, "height": 2}, "agent_prior": "uniform", "objects": [],
            "sensor": {"radius": 0, "p_detect": 1, "p_false": 0}, "steps": []}"#,
    )
    .unwrap();
    assert_eq!(s.num_objects(), 0);
    assert!(s.steps().is_empty());
}
