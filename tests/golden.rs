//! The golden scenarios: exact answers computed by an independent implementation
//! (`tests/data/golden`). Agreement to 1e-9 per cell and in log evidence.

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
            assert_eq!(budget, JointHistogram::<2>::DEFAULT_CELL_BUDGET);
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

// Version 2: golden 3D scenarios (`tests/data/golden-3d`), answered by the independent
// brute-force enumerator `brute_force.py` next to them. Every exact backend must agree to 1e-9:
// the joint histogram always, the MLMF on deterministic motion, the histogram filter and the
// point-mass filter on scenarios without objects.

mod three_d {
    use haptic::core::scenario::{ReplayOutput, Scenario};
    use haptic::mlmf::MeasurementMemoryFilter;
    use haptic::pmf::{PmfConfig, PointMassFilter};
    use haptic::prelude::*;

    use crate::common::{data, flat, joint_for, max_diff};

    fn text(name: &str) -> String {
        std::fs::read_to_string(data(&format!("golden-3d/{name}"))).unwrap()
    }

    fn load(name: &str) -> Scenario<3> {
        Scenario::<3>::from_json(&text(&format!("{name}.json"))).unwrap()
    }

    fn expected(name: &str) -> ReplayOutput<3> {
        serde_json::from_str(&text(&format!("{name}.expected.json"))).unwrap()
    }

    /// Asserts agreement with the expected answer to 1e-9 in every cell and in log evidence.
    fn agree(name: &str, backend: &str, out: &ReplayOutput<3>) {
        let exp = expected(name);
        let s = load(name);
        let [w, h, d] = s.grid().dims();
        // The output is nested [z][y][x].
        assert_eq!(out.last.agent.len(), d, "{name} {backend}");
        assert!(
            out.last
                .agent
                .iter()
                .all(|l| l.len() == h && l.iter().all(|r| r.len() == w))
        );
        let diff = max_diff(&flat(&out.last.agent), &flat(&exp.last.agent));
        assert!(diff < 1e-9, "{name} {backend}: agent differs by {diff}");
        assert_eq!(
            out.last.objects.len(),
            exp.last.objects.len(),
            "{name} {backend}"
        );
        for (i, (a, b)) in out.last.objects.iter().zip(&exp.last.objects).enumerate() {
            let diff = max_diff(&flat(a), &flat(b));
            assert!(
                diff < 1e-9,
                "{name} {backend}: object {i} differs by {diff}"
            );
        }
        let diff = (out.last.log_evidence - exp.last.log_evidence).abs();
        assert!(
            diff < 1e-9,
            "{name} {backend}: log evidence differs by {diff}"
        );
    }

    fn pmf_for(s: &Scenario<3>) -> PointMassFilter<3> {
        PointMassFilter::new(
            GridFrame::unit(s.grid()),
            s.agent_prior().clone(),
            PmfConfig::default(),
        )
        .unwrap()
    }

    /// Replays a golden file through every exact backend that applies to it; returns how many.
    fn check(name: &str) -> usize {
        let s = load(name);
        agree(name, "joint", &s.replay(&mut joint_for(&s), false).unwrap());
        let mut backends = 1;
        if s.is_deterministic() {
            let mut f = MeasurementMemoryFilter::new(
                s.agent_prior().clone(),
                s.object_priors().to_vec(),
                s.sensor(),
            )
            .unwrap();
            agree(name, "mlmf", &s.replay(&mut f, false).unwrap());
            backends += 1;
        }
        if s.num_objects() == 0 {
            let mut f = HistogramFilter::new(s.agent_prior().clone(), s.sensor()).unwrap();
            agree(name, "histogram", &s.replay(&mut f, false).unwrap());
            let mut f = pmf_for(&s);
            agree(name, "pmf", &s.replay(&mut f, false).unwrap());
            backends += 2;
        }
        backends
    }

    #[test]
    fn h01_weighted_object_prior() {
        assert_eq!(check("h01"), 2);
    }

    #[test]
    fn h02_two_objects_radius_1() {
        assert_eq!(check("h02"), 2);
    }

    #[test]
    fn h03_noise_with_an_object() {
        assert_eq!(check("h03-noise"), 1);
    }

    #[test]
    fn h04_agent_alone_under_noise() {
        assert_eq!(check("h04-agent-noise"), 3);
    }

    #[test]
    fn h05_agent_alone() {
        assert_eq!(check("h05-agent"), 4);
    }

    #[test]
    fn h06_weighted_object_radius_1() {
        assert_eq!(check("h06"), 2);
    }

    /// Every snapshot of `--every-step` is the joint after that many steps.
    #[test]
    fn every_step_snapshots_are_prefix_replays() {
        let s = load("h02");
        let out = s.replay(&mut joint_for(&s), true).unwrap();
        let steps = out.steps.as_ref().unwrap();
        assert_eq!(steps.len(), s.steps().len());
        for (k, snap) in steps.iter().enumerate() {
            let prefix = Scenario::new(
                s.grid(),
                s.agent_prior().clone(),
                s.object_priors().to_vec(),
                s.sensor(),
                s.steps()[..=k].to_vec(),
            )
            .unwrap();
            let last = prefix.replay(&mut joint_for(&prefix), false).unwrap().last;
            assert_eq!(&last, snap, "step {k}");
        }
        assert_eq!(steps.last(), Some(&out.last));
    }

    #[test]
    fn h07_contradiction_is_rejected_by_every_exact_backend() {
        let s = load("h07-contradiction");
        // The fixture is the independent implementation's message, which ours extends.
        let fixture = text("h07-contradiction.expected.txt");
        let want = fixture.trim_end();
        assert!(!want.is_empty());
        let ok = Scenario::new(
            s.grid(),
            s.agent_prior().clone(),
            vec![],
            s.sensor(),
            s.steps()[..2].to_vec(),
        )
        .unwrap();
        let at_step_2 = |e: Error| {
            assert!(
                e.to_string().starts_with(want),
                "{e} does not read {want:?}"
            );
            match e {
                Error::AtStep { step: 2, error } => {
                    assert!(matches!(*error, Error::ZeroEvidence { .. }), "{error}");
                }
                other => panic!("unexpected error {other}"),
            }
        };
        // Each backend fails at step 2 and is left as it was after step 1.
        let mut j = joint_for(&s);
        at_step_2(s.replay(&mut j, false).unwrap_err());
        let mut j2 = joint_for(&ok);
        ok.replay(&mut j2, false).unwrap();
        assert_eq!(j.table(), j2.table());
        assert_eq!(j.log_evidence(), j2.log_evidence());
        let hist = || HistogramFilter::new(s.agent_prior().clone(), s.sensor()).unwrap();
        let (mut h, mut h2) = (hist(), hist());
        at_step_2(s.replay(&mut h, false).unwrap_err());
        ok.replay(&mut h2, false).unwrap();
        assert_eq!(h.mass(), h2.mass());
        assert_eq!(h.log_evidence(), h2.log_evidence());
        let mlmf =
            || MeasurementMemoryFilter::new(s.agent_prior().clone(), vec![], s.sensor()).unwrap();
        let (mut m, mut m2) = (mlmf(), mlmf());
        at_step_2(s.replay(&mut m, false).unwrap_err());
        ok.replay(&mut m2, false).unwrap();
        assert_eq!(m.agent_marginal(), m2.agent_marginal());
        assert_eq!(m.log_evidence(), m2.log_evidence());
        let (mut p, mut p2) = (pmf_for(&s), pmf_for(&s));
        at_step_2(s.replay(&mut p, false).unwrap_err());
        ok.replay(&mut p2, false).unwrap();
        assert_eq!(p.mass(), p2.mass());
        assert_eq!(p.log_evidence(), p2.log_evidence());
        // The exact backends agree on the state they were left in.
        assert!(max_diff(p.mass(), h.mass()) < 1e-15);
        assert!(max_diff(m.agent_marginal().mass(), h.mass()) < 1e-15);
    }

    #[test]
    fn golden_3d_files_roundtrip_through_the_writer() {
        for name in ["h01", "h02", "h03-noise", "h04-agent-noise", "h06"] {
            let s = load(name);
            let text = s.to_json();
            assert!(text.starts_with(r#"{"version":2,"#), "{name}");
            let again = Scenario::<3>::from_json(&text).unwrap();
            assert_eq!(again.steps(), s.steps(), "{name}");
            assert_eq!(again.grid(), s.grid());
            assert_eq!(again.sensor(), s.sensor());
            let d = max_diff(again.agent_prior().mass(), s.agent_prior().mass());
            assert!(d < 1e-15, "{name}");
            assert_eq!(again.num_objects(), s.num_objects(), "{name}");
            for (a, b) in again.object_priors().iter().zip(s.object_priors()) {
                assert!(max_diff(a.mass(), b.mass()) < 1e-15, "{name}");
            }
        }
    }
}
