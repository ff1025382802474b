//! The golden scenarios: exact answers computed by an independent implementation
//! (`tests/data/golden`, copied from the design folder). Agreement to 1e-9 per cell and in log
//! evidence.

use haptic::core::scenario::{ReplayOutput, Scenario};
use haptic::prelude::*;

use crate::common::{data, flatten, joint_for, max_diff};

fn load(name: &str) -> Scenario {
    let text = std::fs::read_to_string(data(&format!("golden/{name}.json"))).unwrap();
    Scenario::from_json(&text).unwrap()
}

fn expected(name: &str) -> ReplayOutput {
    let text = std::fs::read_to_string(data(&format!("golden/{name}.expected.json"))).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn check_joint(name: &str) {
    let s = load(name);
    let exp = expected(name);
    let out = s.replay(&mut joint_for(&s), false).unwrap();
    let d = max_diff(&flatten(&out.last.agent), &flatten(&exp.last.agent));
    assert!(d < 1e-9, "{name}: agent differs by {d}");
    assert_eq!(out.last.objects.len(), exp.last.objects.len());
    for (i, (a, b)) in out.last.objects.iter().zip(&exp.last.objects).enumerate() {
        let d = max_diff(&flatten(a), &flatten(b));
        assert!(d < 1e-9, "{name}: object {i} differs by {d}");
    }
    let d = (out.last.log_evidence - exp.last.log_evidence).abs();
    assert!(d < 1e-9, "{name}: log evidence differs by {d}");
}

macro_rules! golden {
    ($($test:ident => $name:literal),* $(,)?) => {
        $(#[test] fn $test() { check_joint($name); })*
    };
}

golden! {
    g01_joint => "g01",
    g02_joint => "g02",
    g03_joint => "g03",
    g04_joint => "g04",
    g05_joint => "g05",
    g06_joint => "g06",
    g07_noise_joint => "g07-noise",
    g08_noise_joint => "g08-noise",
}

#[test]
fn g09_contradiction_is_rejected_and_leaves_the_filter_as_it_was() {
    let s = load("g09-contradiction");
    let mut f = joint_for(&s);
    let before = f.table().to_vec();
    let err = s.replay(&mut f, false).unwrap_err();
    match &err {
        Error::AtStep { step, error } => {
            assert_eq!(*step, 0);
            assert!(matches!(**error, Error::ZeroEvidence { .. }), "{error}");
        }
        other => panic!("unexpected error {other}"),
    }
    assert!(err.to_string().contains("no possible hypothesis"));
    assert_eq!(f.table(), &before[..]);
    assert_eq!(f.log_evidence(), 0.0);
}

#[test]
fn g10_is_beyond_any_joint_table() {
    let s = load("g10-mlmf-20x20x3");
    let err = JointHistogram::new(
        s.agent_prior().clone(),
        s.object_priors().to_vec(),
        s.sensor(),
    )
    .unwrap_err();
    match err {
        Error::TooLarge {
            cells,
            budget,
            bytes,
        } => {
            assert_eq!(cells, 400u128.pow(4));
            assert_eq!(budget, JointHistogram::DEFAULT_CELL_BUDGET);
            assert_eq!(bytes, 8 * 400u128.pow(4));
        }
        other => panic!("unexpected error {other}"),
    }
}

#[test]
fn golden_files_roundtrip_through_the_writer() {
    for name in ["g01", "g02", "g03", "g07-noise"] {
        let s = load(name);
        let again = Scenario::from_json(&s.to_json()).unwrap();
        assert_eq!(again.steps(), s.steps(), "{name}");
        assert_eq!(again.grid(), s.grid());
        assert_eq!(again.sensor(), s.sensor());
        let d = max_diff(again.agent_prior().mass(), s.agent_prior().mass());
        assert!(d < 1e-15, "{name}");
    }
}
