//! Every rule of the scenario format (versions 1 to 3) has a test that checks the error, field
//! and message.

use haptic::core::scenario::{AnyScenario, Scenario};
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
    match Scenario::<2>::from_json(text) {
        Err(Error::Scenario { path, message }) => (path, message),
        Err(other) => panic!("wrong error kind: {other}"),
        Ok(_) => panic!("accepted an invalid scenario: {text}"),
    }
}

#[test]
fn the_format_example_parses_with_its_meaning() {
    let s = Scenario::<2>::from_json(GOOD).unwrap();
    assert_eq!((s.grid().width(), s.grid().height()), (6, 4));
    assert_eq!(s.num_objects(), 2);
    assert!((s.agent_prior().at(Cell::new(2, 3)) - 1.0 / 12.0).abs() < 1e-15);
    assert_eq!(s.agent_prior().at(Cell::new(3, 0)), 0.0);
    // Weighted prior: row y = 2 (third row) has zeros at x < 3.
    assert_eq!(s.object_priors()[1].at(Cell::new(0, 2)), 0.0);
    assert!((s.object_priors()[1].at(Cell::new(0, 0)) - 1.0 / 18.0).abs() < 1e-15);
    let st = &s.steps()[1];
    assert_eq!((st.motion.dx(), st.motion.dy()), (0, 1));
    assert_eq!(st.reading.contacts, vec![Some(false), Some(true)]);
    assert_eq!(
        st.reading.walls,
        WallReadings::new([Some(false), Some(false), Some(false), Some(true)])
    );
    assert_eq!(s.steps()[2].reading.contacts, vec![Some(false), None]);
    assert_eq!(s.steps()[2].motion.noise.unwrap().rows()[1][1], 0.8);
    assert!(!s.is_deterministic());
}

#[test]
fn readings_may_be_written_as_numbers_or_booleans() {
    let mut v = value();
    v["steps"][0]["contacts"] = serde_json::json!([true, false]);
    v["steps"][0]["walls"] = serde_json::json!([1, 0, null, 1]);
    let s = Scenario::<2>::from_json(&v.to_string()).unwrap();
    assert_eq!(s.steps()[0].reading.contacts, vec![Some(true), Some(false)]);
    assert_eq!(
        s.steps()[0].reading.walls,
        WallReadings::new([Some(true), Some(false), None, Some(true)])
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
fn version_is_one_two_or_three() {
    for version in [1, 2, 3] {
        let mut v = value();
        v["version"] = serde_json::json!(version);
        let s = Scenario::<2>::from_json(&v.to_string()).unwrap();
        // A 2D scenario means the same under any version and is written as version 1 (it has
        // no map and measured moves).
        assert_eq!(s, Scenario::<2>::from_json(GOOD).unwrap());
        assert!(s.to_json().starts_with(r#"{"version":1,"#));
    }
    for version in [0, 4] {
        let (path, msg) = reject(|v| v["version"] = serde_json::json!(version));
        assert_eq!(path, "version");
        assert!(
            msg.contains(&format!("unsupported format version {version}")),
            "{msg}"
        );
    }
    let (path, _) = reject(|v| v["version"] = serde_json::json!("2"));
    assert_eq!(path, "version");
}

#[test]
fn a_2d_file_is_written_as_version_1_exactly() {
    let s = Scenario::<2>::from_json(
        r#"{"version": 2, "grid": {"width": 2, "height": 1}, "agent_prior": "uniform",
            "sensor": {"radius": 0, "p_detect": 1, "p_false": 0},
            "steps": [{"move": [1, 0], "walls": [null, true, null, null]},
                      {"move": [0, 0], "noise": [[0, 0, 0], [0.25, 0.75, 0], [0, 0, 0]]}]}"#,
    )
    .unwrap();
    assert_eq!(
        s.to_json(),
        concat!(
            r#"{"version":1,"grid":{"width":2,"height":1},"agent_prior":[[0.5,0.5]],"#,
            r#""objects":[],"sensor":{"radius":0,"p_detect":1.0,"p_false":0.0},"#,
            r#""steps":[{"move":[1,0],"contacts":[],"walls":[null,1,null,null]},"#,
            r#"{"move":[0,0],"contacts":[],"noise":[[0.0,0.0,0.0],[0.25,0.75,0.0],[0.0,0.0,0.0]]}]}"#
        )
    );
    let full = Scenario::<2>::from_json(GOOD).unwrap();
    assert_eq!(Scenario::<2>::from_json(&full.to_json()).unwrap(), full);
    assert_eq!(AnyScenario::from(full.clone()).to_json(), full.to_json());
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
    let s = Scenario::<2>::from_json(&v.to_string()).unwrap();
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
    let (path, msg) = reject(|v| v["steps"][0]["move"] = serde_json::json!([1, 0, 0]));
    assert_eq!(path, "steps[0].move");
    assert!(msg.contains("2 displacements [dx, dy]"), "{msg}");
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
    let s = Scenario::<2>::from_json(
        r#"{"grid": {"width": 2, "height": 2}, "agent_prior": "uniform", "objects": [],
            "sensor": {"radius": 0, "p_detect": 1, "p_false": 0}, "steps": []}"#,
    )
    .unwrap();
    assert_eq!(s.num_objects(), 0);
    assert!(s.steps().is_empty());
}

// Version 2: three dimensions.

/// The format's version-2 example.
const GOOD_3D: &str = r#"{
  "version": 2,
  "grid": {"width": 5, "height": 4, "depth": 3},
  "agent_prior": {"box": [0, 0, 0, 2, 3, 0]},
  "objects": ["uniform"],
  "sensor": {"radius": 0, "p_detect": 0.95, "p_false": 0.01},
  "steps": [
    {"move": [1, 0, 0], "contacts": [0]},
    {"move": [0, 0, 1], "contacts": [1], "walls": [null, null, false, null, false, true]}
  ]
}"#;

fn value_3d() -> serde_json::Value {
    serde_json::from_str(GOOD_3D).unwrap()
}

/// Parses a modified 3D document; returns the error's path and message.
fn reject_3d(edit: impl FnOnce(&mut serde_json::Value)) -> (String, String) {
    let mut v = value_3d();
    edit(&mut v);
    match Scenario::<3>::from_json(&v.to_string()) {
        Err(Error::Scenario { path, message }) => (path, message),
        Err(other) => panic!("wrong error kind: {other}"),
        Ok(_) => panic!("accepted an invalid scenario: {v}"),
    }
}

/// A 3x3x3 kernel `k[l][j][i]` with weight on the centre and on dz = +1.
fn kernel_3d(up: f64) -> serde_json::Value {
    let mut k = vec![vec![vec![0.0; 3]; 3]; 3];
    k[1][1][1] = 1.0 - up;
    k[2][1][1] = up;
    serde_json::json!(k)
}

#[test]
fn the_version_2_example_parses_with_its_meaning() {
    let s = Scenario::<3>::from_json(GOOD_3D).unwrap();
    assert_eq!(s.grid(), Grid3::new(5, 4, 3).unwrap());
    assert_eq!(s.num_objects(), 1);
    // The box covers x <= 2, every y, z = 0: 12 cells.
    for c in s.grid().cells() {
        let inside = c.x() <= 2 && c.z() == 0;
        let want = if inside { 1.0 / 12.0 } else { 0.0 };
        assert!((s.agent_prior().at(c) - want).abs() < 1e-15, "{c}");
    }
    assert!((s.object_priors()[0].at(Cell::at([4, 3, 2])) - 1.0 / 60.0).abs() < 1e-15);
    assert_eq!(s.steps()[0].motion, GridMove::by([1, 0, 0]));
    assert_eq!(s.steps()[0].reading.contacts, vec![Some(false)]);
    assert_eq!(s.steps()[1].motion.delta, [0, 0, 1]);
    assert_eq!(s.steps()[1].reading.contacts, vec![Some(true)]);
    let walls = s.steps()[1].reading.walls;
    assert_eq!(walls.get(Wall::X_MIN), None);
    assert_eq!(walls.get(Wall::Y_MIN), Some(false));
    assert_eq!(walls.get(Wall::Z_MIN), Some(false));
    assert_eq!(walls.get(Wall::Z_MAX), Some(true));
    assert_eq!(
        walls.to_flat(),
        vec![None, None, Some(false), None, Some(false), Some(true)]
    );
    assert!(s.is_deterministic());
}

#[test]
fn any_scenario_chooses_by_the_depth() {
    assert_eq!(AnyScenario::from_json(GOOD).unwrap().dimension(), 2);
    assert_eq!(AnyScenario::from_json(GOOD_3D).unwrap().dimension(), 3);
    match AnyScenario::from_json(GOOD).unwrap() {
        AnyScenario::Two(s) => assert_eq!(s, Scenario::<2>::from_json(GOOD).unwrap()),
        other => panic!("a 2D file read as {}D", other.dimension()),
    }
    let mut v = value_3d();
    v.as_object_mut().unwrap().remove("version");
    match AnyScenario::from_json(&v.to_string()).unwrap() {
        AnyScenario::Three(s) => assert_eq!(s, Scenario::<3>::from_json(GOOD_3D).unwrap()),
        other => panic!("a 3D file read as {}D", other.dimension()),
    }
    // Each reader refuses the other dimension, naming the grid.
    let err = Scenario::<2>::from_json(GOOD_3D).unwrap_err().to_string();
    assert!(
        err.starts_with("grid.depth: ") && err.contains("3D"),
        "{err}"
    );
    let err = Scenario::<3>::from_json(GOOD).unwrap_err().to_string();
    assert!(
        err.starts_with("grid: ") && err.contains("depth") && err.contains("2D"),
        "{err}"
    );
    // Errors come through AnyScenario unchanged.
    let err = AnyScenario::from_json("[]").unwrap_err();
    assert!(err.to_string().starts_with("(root)"), "{err}");
}

#[test]
fn version_1_is_2d_only() {
    let (path, msg) = reject_3d(|v| v["version"] = serde_json::json!(1));
    assert_eq!(path, "version");
    assert!(msg.contains("2D only") && msg.contains("depth"), "{msg}");
    for bad in [0, 4, 7] {
        let (path, msg) = reject_3d(|v| v["version"] = serde_json::json!(bad));
        assert_eq!(path, "version");
        assert!(
            msg.contains(&format!("unsupported format version {bad}")),
            "{msg}"
        );
    }
    let err = AnyScenario::from_json(&{
        let mut v = value_3d();
        v["version"] = serde_json::json!(1);
        v.to_string()
    })
    .unwrap_err();
    assert!(err.to_string().starts_with("version: "), "{err}");
}

#[test]
fn a_3d_file_roundtrips_and_is_written_as_version_2() {
    let mut v = value_3d();
    v["objects"][0] = serde_json::json!([
        [
            [1, 0, 0, 0, 0],
            [0, 0, 0, 0, 0],
            [0, 0, 0, 0, 0],
            [0, 0, 0, 0, 0]
        ],
        [
            [0, 0, 0, 0, 0],
            [0, 0, 0, 0, 0],
            [0, 0, 0, 0, 0],
            [0, 0, 0, 0, 0]
        ],
        [
            [0, 0, 0, 0, 0],
            [0, 0, 0, 0, 0],
            [0, 0, 0, 0, 0],
            [0, 0, 0, 0, 3]
        ]
    ]);
    let objects = v["objects"].as_array_mut().unwrap();
    objects.push(serde_json::json!({"box": [1, 1, 1, 3, 2, 2]}));
    objects.push(serde_json::json!("uniform"));
    v["steps"][0]["contacts"] = serde_json::json!([0, null, 1]);
    v["steps"][1]["contacts"] = serde_json::json!([null, 1, 0]);
    v["steps"][0]["noise"] = kernel_3d(0.25);
    let s = Scenario::<3>::from_json(&v.to_string()).unwrap();
    assert_eq!(s.num_objects(), 3);
    assert_eq!(s.object_priors()[0].at(Cell::at([0, 0, 0])), 0.25);
    assert_eq!(s.object_priors()[0].at(Cell::at([4, 3, 2])), 0.75);
    let text = s.to_json();
    let written: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(written["version"], 2);
    assert_eq!(
        written["grid"],
        serde_json::json!({"width": 5, "height": 4, "depth": 3})
    );
    assert_eq!(written["objects"][0][2][3][4], 0.75);
    assert_eq!(written["steps"][0]["noise"][2][1][1], 0.25);
    assert_eq!(
        written["steps"][1]["walls"],
        serde_json::json!([null, null, 0, null, 0, 1])
    );
    assert_eq!(
        written["steps"][0]["contacts"],
        serde_json::json!([0, null, 1])
    );
    let again = Scenario::<3>::from_json(&text).unwrap();
    assert_eq!(again, s);
    assert_eq!(again.to_json(), text);
    match AnyScenario::from_json(&text).unwrap() {
        AnyScenario::Three(t) => assert_eq!(t, s),
        AnyScenario::Two(_) => panic!("a 3D file read as 2D"),
    }
    assert_eq!(AnyScenario::from(s.clone()).to_json(), text);
    assert!(!s.is_deterministic());
}

#[test]
fn fields_of_the_wrong_dimension_name_the_field() {
    let (path, msg) = reject_3d(|v| v["steps"][1]["move"] = serde_json::json!([0, 1]));
    assert_eq!(path, "steps[1].move");
    assert!(msg.contains("3 displacements [dx, dy, dz]"), "{msg}");
    let (path, msg) = reject_3d(|v| v["steps"][1]["walls"] = serde_json::json!([0, 0, 0, 1]));
    assert_eq!(path, "steps[1].walls");
    assert!(
        msg.contains("invalid length 4")
            && msg.contains("[x_min, x_max, y_min, y_max, z_min, z_max]"),
        "{msg}"
    );
    let (path, msg) = reject_3d(|v| {
        v["steps"][0]["noise"] = serde_json::json!([[0, 0, 0], [0, 1, 0], [0, 0, 0]])
    });
    assert_eq!(path, "steps[0].noise");
    assert!(
        msg.contains("3x3x3 kernel k[l][j][i]") && msg.contains("nested 2 deep"),
        "{msg}"
    );
    let (path, msg) = reject_3d(|v| v["agent_prior"]["box"] = serde_json::json!([0, 0, 2, 3]));
    assert_eq!(path, "agent_prior.box");
    assert!(
        msg.contains("length 4") && msg.contains("[x0, y0, z0, x1, y1, z1]"),
        "{msg}"
    );
    let (path, msg) = reject_3d(|v| v["objects"][0] = serde_json::json!(vec![vec![1.0; 5]; 4]));
    assert_eq!(path, "objects[0]");
    assert!(msg.contains("nested 3 deep ([z][y][x])"), "{msg}");
    // And the other way round: 3D fields in a 2D file.
    let (path, msg) = reject(|v| v["steps"][1]["walls"] = serde_json::json!([0, 0, 0, 1, 0, 0]));
    assert_eq!(path, "steps[1].walls");
    assert!(
        msg.contains("length 6") && msg.contains("[left, right, down, up]"),
        "{msg}"
    );
    let (path, msg) = reject(|v| v["steps"][2]["noise"] = kernel_3d(0.1));
    assert_eq!(path, "steps[2].noise");
    assert!(msg.contains("3x3 kernel k[j][i]"), "{msg}");
    let (path, msg) = reject(|v| v["agent_prior"]["box"] = serde_json::json!([0, 0, 0, 2, 3, 0]));
    assert_eq!(path, "agent_prior.box");
    assert!(
        msg.contains("4 corner coordinates [x0, y0, x1, y1]"),
        "{msg}"
    );
    let (path, msg) =
        reject(|v| v["objects"][0] = serde_json::json!(vec![vec![vec![1.0; 6]; 4]; 2]));
    assert_eq!(path, "objects[0]");
    assert!(msg.contains("nested 2 deep ([y][x])"), "{msg}");
}

#[test]
fn nested_priors_in_3d() {
    // Weight 3 at (x, y, z) = (4, 2, 1), weight 1 at (0, 3, 2).
    let mut w = vec![vec![vec![0.0; 5]; 4]; 3];
    w[1][2][4] = 3.0;
    w[2][3][0] = 1.0;
    let mut v = value_3d();
    v["agent_prior"] = serde_json::json!(w);
    let s = Scenario::<3>::from_json(&v.to_string()).unwrap();
    let p = s.agent_prior();
    assert_eq!(p.at(Cell::at([4, 2, 1])), 0.75);
    assert_eq!(p.at(Cell::at([0, 3, 2])), 0.25);
    assert_eq!(p.mass().iter().filter(|&&m| m > 0.0).count(), 2);
    w[1][2][4] = 0.75;
    w[2][3][0] = 0.25;
    assert_eq!(p.to_json(), serde_json::json!(w));
}

#[test]
fn nested_prior_shapes_in_3d() {
    let prior = || serde_json::json!(vec![vec![vec![1.0; 5]; 4]; 3]);
    let (path, msg) = reject_3d(|v| {
        let mut p = prior();
        p.as_array_mut()
            .unwrap()
            .push(serde_json::json!(vec![vec![1.0; 5]; 4]));
        v["objects"][0] = p;
    });
    assert_eq!(path, "objects[0]");
    assert!(
        msg.contains("expected 3 layers (the grid's depth), found 4"),
        "{msg}"
    );
    let (path, msg) = reject_3d(|v| v["objects"][0] = serde_json::json!([]));
    assert_eq!(path, "objects[0]");
    assert!(msg.contains("expected 3 layers"), "{msg}");
    let (path, msg) = reject_3d(|v| {
        let mut p = prior();
        p[2] = serde_json::json!(vec![vec![1.0; 5]; 2]);
        v["objects"][0] = p;
    });
    assert_eq!(path, "objects[0][2]");
    assert!(
        msg.contains("expected 4 rows (the grid's height), found 2"),
        "{msg}"
    );
    let (path, msg) = reject_3d(|v| {
        let mut p = prior();
        p[1][3] = serde_json::json!([1, 1]);
        v["objects"][0] = p;
    });
    assert_eq!(path, "objects[0][1][3]");
    assert!(
        msg.contains("expected 5 weights (the grid's width), found 2"),
        "{msg}"
    );
    let (path, msg) = reject_3d(|v| {
        let mut p = prior();
        p[0][0][1] = serde_json::json!("x");
        v["objects"][0] = p;
    });
    assert_eq!(path, "objects[0][0][0][1]");
    assert!(msg.contains("expected a weight"), "{msg}");
    let (path, msg) = reject_3d(|v| {
        let mut p = prior();
        p[0][1] = serde_json::json!(1);
        v["objects"][0] = p;
    });
    assert_eq!(path, "objects[0][0][1]");
    assert!(msg.contains("expected an array of 5 weights"), "{msg}");
    let (path, msg) = reject_3d(|v| {
        let mut p = prior();
        p[2][0][0] = serde_json::json!([1]);
        v["objects"][0] = p;
    });
    assert_eq!(path, "objects[0][2][0][0]");
    assert!(msg.contains("found an array"), "{msg}");
    let (path, msg) = reject_3d(|v| {
        let mut p = prior();
        p[0][0][0] = serde_json::json!(-1);
        v["objects"][0] = p;
    });
    assert_eq!(path, "objects[0][0][0][0]");
    assert!(msg.contains("non-negative"), "{msg}");
    let (path, msg) =
        reject_3d(|v| v["objects"][0] = serde_json::json!(vec![vec![vec![0; 5]; 4]; 3]));
    assert_eq!(path, "objects[0]");
    assert!(msg.contains("no mass"), "{msg}");
}

#[test]
fn boxes_in_3d() {
    let (path, msg) =
        reject_3d(|v| v["agent_prior"]["box"] = serde_json::json!([0, 0, 0, 2, 3, 3]));
    assert_eq!(path, "agent_prior.box");
    assert!(msg.contains("inside the 5x4x3 grid"), "{msg}");
    let (path, msg) =
        reject_3d(|v| v["agent_prior"]["box"] = serde_json::json!([0, 0, 2, 2, 3, 1]));
    assert_eq!(path, "agent_prior.box");
    assert!(
        msg.contains("ordered") && msg.contains("z0 <= z1") && msg.contains("[0, 0, 2, 2, 3, 1]"),
        "{msg}"
    );
    let (path, _) = reject_3d(|v| v["agent_prior"]["box"] = serde_json::json!([0, 0, -1, 1, 1, 1]));
    assert_eq!(path, "agent_prior.box");
    let (path, _) =
        reject_3d(|v| v["agent_prior"]["box"] = serde_json::json!([0, 0, 0.5, 1, 1, 1]));
    assert_eq!(path, "agent_prior.box[2]");
    let mut v = value_3d();
    v["agent_prior"] = serde_json::json!({"box": [1, 0, 2, 3, 1, 2]});
    let s = Scenario::<3>::from_json(&v.to_string()).unwrap();
    let inside = |c: Cell<3>| (1..=3).contains(&c.x()) && c.y() <= 1 && c.z() == 2;
    for c in s.grid().cells() {
        let want = if inside(c) { 1.0 / 6.0 } else { 0.0 };
        assert!((s.agent_prior().at(c) - want).abs() < 1e-15, "{c}");
    }
    let mut v = value_3d();
    v["agent_prior"] = serde_json::json!({"box": [4, 3, 2, 4, 3, 2]});
    let s = Scenario::<3>::from_json(&v.to_string()).unwrap();
    assert_eq!(s.agent_prior().map_cell(), Cell::at([4, 3, 2]));
    assert_eq!(s.agent_prior().at(Cell::at([4, 3, 2])), 1.0);
}

#[test]
fn kernels_and_readings_in_3d() {
    let (path, msg) = reject_3d(|v| v["steps"][0]["noise"] = kernel_3d(1.5));
    assert_eq!(path, "steps[0].noise");
    assert!(msg.contains("[0, 1]"), "{msg}");
    let (path, msg) = reject_3d(|v| {
        let mut k = kernel_3d(0.1);
        k[0][0][0] = serde_json::json!(0.3);
        v["steps"][0]["noise"] = k;
    });
    assert_eq!(path, "steps[0].noise");
    assert!(msg.contains("sum to 1"), "{msg}");
    let (path, _) = reject_3d(|v| {
        let mut k = kernel_3d(0.1);
        k[1][2] = serde_json::json!([0, 0]);
        v["steps"][0]["noise"] = k;
    });
    assert_eq!(path, "steps[0].noise[1][2]");
    let (path, msg) = reject_3d(|v| {
        let mut k = kernel_3d(0.1);
        k[2] = serde_json::json!([[0, 0, 0], [0, 0, 0]]);
        v["steps"][0]["noise"] = k;
    });
    assert_eq!(path, "steps[0].noise[2]");
    assert!(msg.contains("expected 3 kernel rows, found 2"), "{msg}");
    let (path, msg) = reject_3d(|v| {
        let mut k = kernel_3d(0.1);
        k[0][0][2] = serde_json::json!("a");
        v["steps"][0]["noise"] = k;
    });
    assert_eq!(path, "steps[0].noise[0][0][2]");
    assert!(msg.contains("a kernel weight"), "{msg}");
    let (path, msg) = reject_3d(|v| v["steps"][0]["contacts"] = serde_json::json!([]));
    assert_eq!(path, "steps[0].contacts");
    assert!(msg.contains("one reading per object (1), found 0"), "{msg}");
    let (path, _) = reject_3d(|v| v["steps"][1]["walls"][4] = serde_json::json!("no"));
    assert_eq!(path, "steps[1].walls[4]");
    let (path, _) = reject_3d(|v| v["steps"][1]["walls"][5] = serde_json::json!(2));
    assert_eq!(path, "steps[1].walls[5]");
    let (path, _) = reject_3d(|v| v["steps"][0]["move"][2] = serde_json::json!(0.5));
    assert_eq!(path, "steps[0].move[2]");
    let (path, msg) = reject_3d(|v| v["steps"][0]["moves"] = serde_json::json!([0, 0, 0]));
    assert_eq!(path, "steps[0].moves");
    assert!(msg.contains("unknown field"), "{msg}");
}

#[test]
fn kernel_weights_are_k_l_j_i() {
    // Displacement (i - 1, j - 1, l - 1) has weight k[l][j][i].
    let mut k = kernel_3d(0.05);
    k[1][1][1] = serde_json::json!(0.7);
    k[0][1][1] = serde_json::json!(0.1); // dz = -1
    k[1][1][2] = serde_json::json!(0.15); // dx = +1
    let mut v = value_3d();
    v["steps"][1]["noise"] = k;
    let s = Scenario::<3>::from_json(&v.to_string()).unwrap();
    let taps: Vec<_> = s.steps()[1].motion.noise.unwrap().taps().collect();
    assert_eq!(
        taps,
        vec![
            ([0, 0, -1], 0.1),
            ([0, 0, 0], 0.7),
            ([1, 0, 0], 0.15),
            ([0, 0, 1], 0.05)
        ]
    );
    let written: serde_json::Value = serde_json::from_str(&s.to_json()).unwrap();
    assert_eq!(written["steps"][1]["noise"][0][1][1], 0.1);
    assert_eq!(written["steps"][1]["noise"][1][1][2], 0.15);
}

#[test]
fn grid_extents_in_3d() {
    let (path, msg) = reject_3d(|v| v["grid"]["depth"] = serde_json::json!(0));
    assert_eq!(path, "grid");
    assert!(msg.contains("at least 1"), "{msg}");
    let (path, _) = reject_3d(|v| v["grid"]["depth"] = serde_json::json!(-1));
    assert_eq!(path, "grid.depth");
    let (path, msg) = reject_3d(|v| {
        v["grid"] = serde_json::json!({"width": 1000, "height": 1000, "depth": 1000})
    });
    assert_eq!(path, "grid");
    assert!(msg.contains("more than"), "{msg}");
}

// Version 3: known maps and commanded motion.

const MAP_2D: &str = r#"{
  "version": 3,
  "grid": {"width": 6, "height": 4},
  "map": {"boxes": [[2, 1, 3, 2]]},
  "motion": "commanded",
  "agent_prior": "uniform",
  "objects": [],
  "sensor": {"radius": 0, "p_detect": 0.95, "p_false": 0.02},
  "steps": [
    {"move": [2, 0], "walls": [false, true, null, null]},
    {"move": [0, -3], "walls": [null, null, true, false]}
  ]
}"#;

const MAP_3D: &str = r#"{
  "grid": {"width": 4, "height": 3, "depth": 2},
  "map": {"boxes": [[1, 1, 0, 2, 1, 1]]},
  "agent_prior": "uniform",
  "objects": ["uniform"],
  "sensor": {"radius": 0, "p_detect": 0.9, "p_false": 0.1},
  "steps": [{"move": [1, 0, 0], "contacts": [0]}]
}"#;

/// Parses an edited version-3 document (2D or 3D); returns the error's path and message.
fn reject_v3(base: &str, edit: impl FnOnce(&mut serde_json::Value)) -> (String, String) {
    let mut v: serde_json::Value = serde_json::from_str(base).unwrap();
    edit(&mut v);
    match AnyScenario::from_json(&v.to_string()) {
        Err(Error::Scenario { path, message }) => (path, message),
        Err(other) => panic!("wrong error kind: {other}"),
        Ok(_) => panic!("accepted an invalid scenario: {v}"),
    }
}

#[test]
fn the_version_3_example_parses_with_its_meaning() {
    let s = Scenario::<2>::from_json(MAP_2D).unwrap();
    assert_eq!(s.motion_model(), MotionModel::Commanded);
    assert_eq!(s.map().occupied_count(), 4);
    assert!(s.map().is_occupied(Cell::new(3, 2)) && !s.map().is_occupied(Cell::new(4, 2)));
    // The uniform prior lives on the 20 free cells.
    assert!((s.agent_prior().at(Cell::new(0, 0)) - 0.05).abs() < 1e-15);
    assert_eq!(s.agent_prior().at(Cell::new(2, 1)), 0.0);
    let s = Scenario::<3>::from_json(MAP_3D).unwrap();
    assert_eq!(s.motion_model(), MotionModel::Measured);
    assert_eq!(s.map().occupied_count(), 4);
    assert!((s.object_priors()[0].at(Cell::at([0, 0, 0])) - 1.0 / 20.0).abs() < 1e-15);
    // A file without a map or a motion means what it meant: an empty map, measured moves.
    let s = Scenario::<2>::from_json(GOOD).unwrap();
    assert!(s.map().is_empty());
    assert_eq!(s.motion_model(), MotionModel::Measured);
}

#[test]
fn version_3_files_roundtrip_through_the_writer() {
    for text in [MAP_2D, MAP_3D] {
        match AnyScenario::from_json(text).unwrap() {
            AnyScenario::Two(s) => {
                let again = Scenario::<2>::from_json(&s.to_json()).unwrap();
                assert_eq!(again.map(), s.map());
                assert_eq!(again.steps(), s.steps());
                assert!(s.to_json().contains("\"version\":3"));
            }
            AnyScenario::Three(s) => {
                let again = Scenario::<3>::from_json(&s.to_json()).unwrap();
                assert_eq!(again.map(), s.map());
                assert_eq!(again.steps(), s.steps());
            }
        }
    }
}

#[test]
fn hostile_maps_name_the_field() {
    use serde_json::json;
    // A box partly outside the grid.
    let (p, m) = reject_v3(MAP_2D, |v| v["map"]["boxes"][0] = json!([4, 1, 6, 2]));
    assert_eq!(p, "map.boxes[0]", "{m}");
    assert!(m.contains("inside"), "{m}");
    let (p, _) = reject_v3(MAP_2D, |v| {
        v["map"]["boxes"] = json!([[0, 0, 0, 0], [-1, 0, 0, 0]]);
    });
    assert_eq!(p, "map.boxes[1]");
    // Boxes of the wrong dimension: 4 numbers in 3D, 6 in 2D.
    let (p, m) = reject_v3(MAP_3D, |v| v["map"]["boxes"][0] = json!([1, 1, 2, 1]));
    assert_eq!(p, "map.boxes[0]", "{m}");
    assert!(m.contains("invalid length 4"), "{m}");
    let (p, m) = reject_v3(MAP_2D, |v| v["map"]["boxes"][0] = json!([2, 1, 0, 3, 2, 0]));
    assert_eq!(p, "map.boxes[0]", "{m}");
    assert!(m.contains("invalid length 6"), "{m}");
    // An unordered box.
    let (p, m) = reject_v3(MAP_2D, |v| v["map"]["boxes"][0] = json!([3, 1, 2, 2]));
    assert_eq!(p, "map.boxes[0]");
    assert!(m.contains("ordered"), "{m}");
    // A prior only on occupied cells.
    let (p, m) = reject_v3(MAP_2D, |v| v["agent_prior"] = json!({"box": [2, 1, 3, 2]}));
    assert_eq!(p, "agent_prior", "{m}");
    assert!(m.contains("free cell"), "{m}");
    let (p, _) = reject_v3(MAP_3D, |v| {
        v["objects"][0] = json!({"box": [1, 1, 0, 2, 1, 1]})
    });
    assert_eq!(p, "objects[0]");
    // An unknown motion model.
    let (p, m) = reject_v3(MAP_2D, |v| v["motion"] = json!("teleport"));
    assert_eq!(p, "motion", "{m}");
    assert!(m.contains("teleport"), "{m}");
    // A map in a file that says version 2 (or 1), or a motion model.
    let (p, m) = reject_v3(MAP_2D, |v| v["version"] = json!(2));
    assert_eq!(p, "map", "{m}");
    assert!(m.contains("version 3"), "{m}");
    let (p, _) = reject_v3(MAP_2D, |v| {
        v["version"] = json!(1);
        v.as_object_mut().unwrap().remove("map");
    });
    assert_eq!(p, "motion");
    // Misspelt map fields.
    let (p, m) = reject_v3(MAP_2D, |v| v["map"] = json!({"box": [[2, 1, 3, 2]]}));
    assert!(p.starts_with("map"), "{p}: {m}");
    assert!(m.contains("box"), "{m}");
    let (p, m) = reject_v3(MAP_2D, |v| {
        let map = v.as_object_mut().unwrap().remove("map").unwrap();
        v["maps"] = map;
    });
    assert!(m.contains("maps"), "{p}: {m}");
    // Version 4 does not exist.
    let (p, _) = reject_v3(MAP_2D, |v| v["version"] = json!(4));
    assert_eq!(p, "version");
}
