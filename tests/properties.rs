//! Property tests on random small scenarios, simulated from a true run.

use haptic::core::scenario::Scenario;
use haptic::prelude::*;
use proptest::prelude::*;

use crate::common::{Gen, Reference, joint_for, max_diff, random_scenario, rng};

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// Replays through the joint; `Err(step)` when a step leaves no hypothesis.
fn run_joint<const D: usize>(s: &Scenario<D>) -> Result<JointHistogram<D>, usize> {
    let mut j = joint_for(s);
    match s.run(&mut j, |_, _| Ok(())) {
        Ok(()) => Ok(j),
        Err(Error::AtStep { step, .. }) => Err(step),
        Err(e) => panic!("unexpected error {e}"),
    }
}

proptest! {
    #![proptest_config(config(96))]

    /// The joint histogram equals the independent brute-force reference in every cell of every
    /// marginal and in log evidence (noise, walls, radius, weighted priors, M = 0..2), and both
    /// reject the same contradictory scenarios at the same step.
    #[test]
    fn joint_matches_brute_force(seed in any::<u64>(), flip in prop_oneof![Just(0.0), Just(0.15)]) {
        let s = random_scenario::<2>(&mut rng(seed), Gen::default(), flip);
        match (run_joint(&s), Reference::run(&s)) {
            (Ok(j), Ok(r)) => {
                let (a, objs) = j.marginals();
                prop_assert!(max_diff(a.mass(), &r.marginal(0)) < 1e-12);
                for (k, o) in objs.iter().enumerate() {
                    prop_assert!(max_diff(o.mass(), &r.marginal(k + 1)) < 1e-12);
                }
                prop_assert!((j.log_evidence() - r.log_evidence).abs() < 1e-9);
            }
            (Err(a), Err(b)) => prop_assert_eq!(a, b),
            (a, b) => prop_assert!(false, "joint {:?} vs reference {:?}", a.map(|_| ()), b.map(|_| ())),
        }
    }

    /// With no objects, the agent-only histogram filter is the joint histogram.
    #[test]
    fn histogram_equals_joint_without_objects(seed in any::<u64>()) {
        let g = Gen { max_objects: 0, max_width: 7, max_height: 6, max_steps: 15, ..Gen::default() };
        let s = random_scenario::<2>(&mut rng(seed), g, 0.1);
        let mut h = HistogramFilter::new(s.agent_prior().clone(), s.sensor()).unwrap();
        let rh = s.run(&mut h, |_, _| Ok(()));
        let rj = run_joint(&s);
        match (rh, rj) {
            (Ok(()), Ok(j)) => {
                prop_assert!(max_diff(h.mass(), j.table()) < 1e-14);
                prop_assert!((h.log_evidence() - j.log_evidence()).abs() < 1e-12);
            }
            (Err(Error::AtStep { step, .. }), Err(k)) => prop_assert_eq!(step, k),
            (a, b) => prop_assert!(false, "histogram {:?} vs joint {:?}", a, b.map(|_| ())),
        }
    }

    /// Measurement updates at the same position commute: the order of two readings taken
    /// without moving changes neither the joint nor the evidence.
    #[test]
    fn measurements_at_one_position_commute(seed in any::<u64>()) {
        let g = Gen { noise: false, ..Gen::default() };
        let s = random_scenario::<2>(&mut rng(seed), g, 0.0);
        let mut j = joint_for(&s);
        // Replay all but the last step, then apply the last step's reading and an extra one.
        let (last, head) = s.steps().split_last().unwrap();
        let mut ok = true;
        for st in head {
            ok &= j.predict(&st.motion).is_ok() && j.update(&st.reading).is_ok();
        }
        prop_assume!(ok);
        prop_assume!(j.predict(&last.motion).is_ok());
        let other = Reading {
            contacts: last.reading.contacts.iter().map(|c| c.map(|b| !b)).collect(),
            walls: WallReadings(last.reading.walls.0.map(|w| w.map(|r| r.map(|b| !b)))),
        };
        let mut ab = j.clone();
        let mut ba = j.clone();
        let r1 = ab.update(&last.reading).and_then(|_| ab.update(&other));
        let r2 = ba.update(&other).and_then(|_| ba.update(&last.reading));
        prop_assert_eq!(r1.is_ok(), r2.is_ok());
        if r1.is_ok() {
            prop_assert!(max_diff(ab.table(), ba.table()) < 1e-13);
            prop_assert!((ab.log_evidence() - ba.log_evidence()).abs() < 1e-11);
        }
    }

    /// Every step keeps the joint normalised and non-negative, and never increases the evidence.
    #[test]
    fn steps_keep_mass_normalised_and_evidence_monotone(seed in any::<u64>()) {
        let s = random_scenario::<2>(&mut rng(seed), Gen::default(), 0.0);
        let mut j = joint_for(&s);
        let mut last = 0.0;
        for st in s.steps() {
            if j.predict(&st.motion).is_err() || j.update(&st.reading).is_err() {
                break;
            }
            let total: f64 = j.table().iter().sum();
            prop_assert!((total - 1.0).abs() < 1e-12);
            prop_assert!(j.table().iter().all(|&p| p >= 0.0));
            prop_assert!(j.log_evidence() <= last + 1e-12);
            last = j.log_evidence();
        }
    }

    /// The writer and the reader agree: a scenario survives a JSON round trip unchanged.
    #[test]
    fn scenarios_roundtrip_through_json(seed in any::<u64>()) {
        let s = random_scenario::<2>(&mut rng(seed), Gen::default(), 0.1);
        let again = Scenario::from_json(&s.to_json()).unwrap();
        prop_assert_eq!(again.steps(), s.steps());
        prop_assert!(max_diff(again.agent_prior().mass(), s.agent_prior().mass()) < 1e-15);
    }
}

/// Small 3D scenarios: at most 3 x 3 x 3 cells and two objects (27^3 states).
fn gen_3d() -> Gen {
    Gen {
        max_width: 3,
        max_height: 3,
        max_depth: 3,
        max_objects: 2,
        max_steps: 8,
        ..Gen::default()
    }
}

proptest! {
    #![proptest_config(config(64))]

    /// In 3D the joint histogram equals the brute-force reference (noisy 3^3 kernels, six
    /// walls, Chebyshev radius in 3D), and both reject the same steps.
    #[test]
    fn joint_matches_brute_force_in_3d(seed in any::<u64>(), flip in prop_oneof![Just(0.0), Just(0.15)]) {
        let s = random_scenario::<3>(&mut rng(seed), gen_3d(), flip);
        match (run_joint(&s), Reference::run(&s)) {
            (Ok(j), Ok(r)) => {
                let (a, objs) = j.marginals();
                prop_assert!(max_diff(a.mass(), &r.marginal(0)) < 1e-9);
                for (k, o) in objs.iter().enumerate() {
                    prop_assert!(max_diff(o.mass(), &r.marginal(k + 1)) < 1e-9);
                }
                prop_assert!((j.log_evidence() - r.log_evidence).abs() < 1e-9);
            }
            (Err(a), Err(b)) => prop_assert_eq!(a, b),
            (a, b) => prop_assert!(false, "joint {:?} vs reference {:?}", a.map(|_| ()), b.map(|_| ())),
        }
    }

    /// In 3D, with no objects, the histogram filter equals the brute-force reference.
    #[test]
    fn histogram_matches_brute_force_in_3d(seed in any::<u64>()) {
        let g = Gen { max_objects: 0, max_width: 5, max_height: 4, max_depth: 4, max_steps: 12, ..Gen::default() };
        let s = random_scenario::<3>(&mut rng(seed), g, 0.1);
        let mut h = HistogramFilter::new(s.agent_prior().clone(), s.sensor()).unwrap();
        match (s.run(&mut h, |_, _| Ok(())), Reference::run(&s)) {
            (Ok(()), Ok(r)) => {
                prop_assert!(max_diff(h.mass(), &r.marginal(0)) < 1e-9);
                prop_assert!((h.log_evidence() - r.log_evidence).abs() < 1e-9);
            }
            (Err(Error::AtStep { step, .. }), Err(k)) => prop_assert_eq!(step, k),
            (a, b) => prop_assert!(false, "histogram {:?} vs reference {:?}", a, b.map(|_| ())),
        }
    }

    /// A 3D scenario survives a JSON round trip unchanged.
    #[test]
    fn scenarios_roundtrip_through_json_in_3d(seed in any::<u64>()) {
        let s = random_scenario::<3>(&mut rng(seed), gen_3d(), 0.1);
        let again = Scenario::<3>::from_json(&s.to_json()).unwrap();
        prop_assert_eq!(again.steps(), s.steps());
        prop_assert!(max_diff(again.agent_prior().mass(), s.agent_prior().mass()) < 1e-15);
    }
}
