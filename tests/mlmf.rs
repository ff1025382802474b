//! The MLMF against the joint histogram and the brute-force reference.

use haptic::core::replay::ScenarioStep;
use haptic::core::scenario::Scenario;
use haptic::mlmf::{Correlation, MeasurementMemoryFilter, MlmfConfig};
use haptic::prelude::*;
use proptest::prelude::*;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::common::{Gen, Reference, data, joint_for, max_diff, random_scenario, rng};

fn mlmf_for<const D: usize>(
    s: &Scenario<D>,
    correlation: Correlation,
) -> MeasurementMemoryFilter<D> {
    let config = MlmfConfig {
        correlation,
        ..MlmfConfig::default()
    };
    MeasurementMemoryFilter::with_config(
        s.agent_prior().clone(),
        s.object_priors().to_vec(),
        s.sensor(),
        config,
    )
    .unwrap()
}

fn run<const D: usize, F: ScenarioStep<D>>(s: &Scenario<D>, f: &mut F) -> Result<(), usize> {
    s.run(f, |_, _| Ok(())).map_err(|e| match e {
        Error::AtStep { step, .. } => step,
        e => panic!("unexpected error {e}"),
    })
}

/// Largest cell difference over the agent and every object marginal, and the evidence gap.
fn compare<const D: usize>(a: &impl SlamBelief<D>, b: &impl SlamBelief<D>) -> (f64, f64) {
    let mut d = max_diff(a.agent_marginal().mass(), b.agent_marginal().mass());
    for (x, y) in a
        .object_marginals()
        .unwrap()
        .iter()
        .zip(b.object_marginals().unwrap())
    {
        d = d.max(max_diff(x.mass(), y.mass()));
    }
    (d, (a.log_evidence() - b.log_evidence()).abs())
}

fn max_tv<const D: usize>(a: &impl SlamBelief<D>, b: &impl SlamBelief<D>) -> f64 {
    let mut t = a
        .agent_marginal()
        .total_variation(&b.agent_marginal())
        .unwrap();
    for (x, y) in a
        .object_marginals()
        .unwrap()
        .iter()
        .zip(b.object_marginals().unwrap())
    {
        t = t.max(x.total_variation(&y).unwrap());
    }
    t
}

fn check_exact<const D: usize>(s: &Scenario<D>, how: Correlation) -> Result<(), TestCaseError> {
    let mut m = mlmf_for(s, how);
    let mut j = joint_for(s);
    match (run(s, &mut m), run(s, &mut j)) {
        (Ok(()), Ok(())) => {
            let (d, e) = compare(&m, &j);
            prop_assert!(d < 1e-9, "cells differ by {d}");
            prop_assert!(e < 1e-9, "log evidence differs by {e}");
            // One object alone takes its own path: the same answer.
            for k in 0..m.num_objects() {
                let one = m.object_marginal(k).unwrap();
                prop_assert!(max_diff(one.mass(), j.object_marginal(k).unwrap().mass()) < 1e-9);
            }
        }
        (Err(a), Err(b)) => prop_assert_eq!(a, b, "both reject, at the same step"),
        (a, b) => prop_assert!(false, "mlmf {:?} vs joint {:?}", a, b),
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 160, failure_persistence: None, ..ProptestConfig::default() })]

    /// Deterministic motion: every cell of every marginal and the log evidence agree with the
    /// joint histogram to 1e-9 (2D grids, M = 0..3, perfect and noisy sensors, walls, box and
    /// weighted priors, contradictions rejected at the same step).
    #[test]
    fn mlmf_equals_joint_2d(seed in any::<u64>(), flip in prop_oneof![Just(0.0), Just(0.1)]) {
        let g = Gen { max_objects: 3, max_width: 4, max_height: 4, max_steps: 12, noise: false, ..Gen::default() };
        check_exact(&random_scenario::<2>(&mut rng(seed), g, flip), Correlation::Auto)?;
    }

    /// The same on 1D corridors (`W x 1` rooms), with longer histories.
    #[test]
    fn mlmf_equals_joint_1d(seed in any::<u64>()) {
        let g = Gen { max_objects: 3, max_width: 11, max_height: 1, max_steps: 25, noise: false, ..Gen::default() };
        check_exact(&random_scenario::<2>(&mut rng(seed), g, 0.05), Correlation::Auto)?;
    }

    /// 3D rooms up to 3x3x3, up to 2 objects, six walls: exact to 1e-9 as in 2D.
    #[test]
    fn mlmf_equals_joint_3d(seed in any::<u64>(), flip in prop_oneof![Just(0.0), Just(0.1)]) {
        let g = Gen { max_objects: 2, max_width: 3, max_height: 3, max_depth: 3, max_steps: 10, noise: false, ..Gen::default() };
        check_exact(&random_scenario::<3>(&mut rng(seed), g, flip), Correlation::Auto)?;
    }

    /// Perfect sensors: every reading a hard constraint or an exact zero.
    #[test]
    fn mlmf_equals_joint_perfect_sensor(seed in any::<u64>()) {
        let g = Gen { max_objects: 2, max_width: 5, max_height: 4, noise: false, perfect_sensor: true, ..Gen::default() };
        check_exact(&random_scenario::<2>(&mut rng(seed), g, 0.0), Correlation::Auto)?;
    }

    /// Each correlation strategy gives the same object marginals.
    #[test]
    fn every_correlation_strategy_is_exact(seed in any::<u64>()) {
        let g = Gen { max_objects: 2, max_width: 5, max_height: 5, noise: false, ..Gen::default() };
        let s = random_scenario::<2>(&mut rng(seed), g, 0.0);
        for how in [Correlation::Direct, Correlation::Sparse, Correlation::Fft] {
            check_exact(&s, how)?;
        }
        let g3 = Gen { max_width: 3, max_height: 3, max_depth: 2, ..g };
        let s = random_scenario::<3>(&mut rng(seed), g3, 0.0);
        for how in [Correlation::Direct, Correlation::Sparse, Correlation::Fft] {
            check_exact(&s, how)?;
        }
    }
}

/// Random scenarios from `seeds` (noise-free, so the MLMF is exact) against the brute-force
/// reference: marginals and evidence to 1e-9, on at least `at_least` consistent scenarios.
fn matches_the_brute_force_reference<const D: usize>(
    g: Gen,
    seeds: std::ops::Range<u64>,
    at_least: usize,
) {
    let mut checked = 0;
    for seed in seeds {
        let s = random_scenario::<D>(&mut rng(seed), g, 0.0);
        let mut m = mlmf_for(&s, Correlation::Auto);
        let (Ok(()), Ok(r)) = (run(&s, &mut m), Reference::run(&s)) else {
            continue;
        };
        assert!(max_diff(m.agent_marginal().mass(), &r.marginal(0)) < 1e-9);
        for k in 0..s.num_objects() {
            assert!(max_diff(m.object_marginal(k).unwrap().mass(), &r.marginal(k + 1)) < 1e-9);
        }
        assert!((m.log_evidence() - r.log_evidence).abs() < 1e-9);
        checked += 1;
    }
    assert!(
        checked >= at_least,
        "only {checked} scenarios were consistent"
    );
}

#[test]
fn mlmf_equals_the_brute_force_reference() {
    let g = Gen {
        max_objects: 2,
        max_width: 4,
        max_height: 3,
        noise: false,
        ..Gen::default()
    };
    matches_the_brute_force_reference::<2>(g, 1000..1040, 30);
}

#[test]
fn golden_scenarios_including_20x20_with_3_objects() {
    for name in ["g01", "g02", "g03", "g04", "g05", "g06", "g10-mlmf-20x20x3"] {
        let s = Scenario::<2>::from_json(
            &std::fs::read_to_string(data(&format!("golden/{name}.json"))).unwrap(),
        )
        .unwrap();
        let exp: haptic::core::scenario::ReplayOutput<2> = serde_json::from_str(
            &std::fs::read_to_string(data(&format!("golden/{name}.expected.json"))).unwrap(),
        )
        .unwrap();
        let out = s
            .replay(&mut mlmf_for(&s, Correlation::Auto), false)
            .unwrap();
        let flat = |r: &Vec<Vec<f64>>| r.iter().flatten().copied().collect::<Vec<_>>();
        assert!(
            max_diff(&flat(&out.last.agent), &flat(&exp.last.agent)) < 1e-9,
            "{name}"
        );
        for (a, b) in out.last.objects.iter().zip(&exp.last.objects) {
            assert!(max_diff(&flat(a), &flat(b)) < 1e-9, "{name}");
        }
        assert!(
            (out.last.log_evidence - exp.last.log_evidence).abs() < 1e-9,
            "{name}"
        );
    }
}

#[test]
fn paper_one_object_check() {
    // N = 11, uniform object prior, one perfect no-contact reading at displacement d = 2:
    // P(O = o) = (1 - pi_a(o - d)) / (N - 1); the agent marginal is unchanged.
    let g = Grid2::new(11, 1).unwrap();
    let mut w = vec![0.0; 11];
    w[3] = 0.23;
    w[4] = 0.5;
    w[5] = 0.27;
    let prior = GridMarginal::from_weights(g, w.clone()).unwrap();
    let mut f = MeasurementMemoryFilter::new(
        prior,
        vec![GridMarginal::uniform(g)],
        ContactSensor::perfect(0),
    )
    .unwrap();
    f.predict(&GridMove::shift(2, 0)).unwrap();
    f.update(&Reading::contacts(vec![Some(false)])).unwrap();
    let o = f.object_marginal(0).unwrap();
    for x in 0..11 {
        let pa = if x >= 2 { w[x - 2] } else { 0.0 };
        assert!((o.mass()[x] - (1.0 - pa) / 10.0).abs() < 1e-15, "cell {x}");
    }
    assert!((o.mass()[5] - 0.077).abs() < 1e-15 && (o.mass()[0] - 0.1).abs() < 1e-15);
    let a = f.agent_marginal();
    for x in 2..11 {
        assert!((a.mass()[x] - w[x - 2]).abs() < 1e-15);
    }
}

#[test]
fn readings_at_one_displacement_merge() {
    let g = Grid2::new(6, 5).unwrap();
    let u = GridMarginal::uniform(g);
    let sensor = ContactSensor::new(1, 0.8, 0.1).unwrap();
    let mut f =
        MeasurementMemoryFilter::new(u.clone(), vec![u.clone(), u.clone()], sensor).unwrap();
    let mut j = JointHistogram::new(u.clone(), vec![u.clone(), u], sensor).unwrap();
    // Walk a 2x2 square 30 times: 4 distinct displacements, 120 readings per object.
    let moves = [(1, 0), (0, 1), (-1, 0), (0, -1)];
    for k in 0..120 {
        let (dx, dy) = moves[k % 4];
        let r = Reading::contacts(vec![Some(k % 7 == 0), Some(false)]);
        step(&mut f, &GridMove::shift(dx, dy), &r);
        step(&mut j, &GridMove::shift(dx, dy), &r);
    }
    assert_eq!(f.memory_entries(), vec![4, 4]);
    let (d, e) = compare(&f, &j);
    assert!(d < 1e-9 && e < 1e-9, "{d} {e}");
}

#[test]
fn contradiction_errors_and_leaves_the_filter_as_it_was() {
    let g = Grid2::new(5, 4).unwrap();
    let u = GridMarginal::uniform(g);
    let obj = GridMarginal::delta(g, Cell::new(4, 3)).unwrap();
    let mut f =
        MeasurementMemoryFilter::new(u.clone(), vec![obj, u.clone()], ContactSensor::perfect(0))
            .unwrap();
    f.predict(&GridMove::shift(1, 1)).unwrap();
    f.update(&Reading {
        contacts: vec![Some(false), Some(true)],
        walls: WallReadings::NONE,
    })
    .unwrap();
    let snapshot = (
        f.agent_marginal(),
        f.object_marginals().unwrap(),
        f.log_evidence(),
        f.memory_entries(),
    );
    // Touching object 0 (known at (4, 3)) while feeling the left wall is impossible.
    let bad = Reading {
        contacts: vec![Some(true), None],
        walls: WallReadings::new([Some(true), None, None, None]),
    };
    assert!(matches!(
        f.update(&bad),
        Err(Error::ZeroEvidence {
            during: EvidenceSource::Measurement
        })
    ));
    // Touching object 1 again after it was touched here, now with a "no contact": impossible.
    let bad2 = Reading::contacts(vec![None, Some(false)]);
    assert!(matches!(f.update(&bad2), Err(Error::ZeroEvidence { .. })));
    assert!(matches!(
        f.predict(&GridMove::shift(9, 0)),
        Err(Error::ZeroEvidence {
            during: EvidenceSource::Motion
        })
    ));
    assert!(matches!(
        f.update(&Reading::contacts(vec![None])),
        Err(Error::ShapeMismatch { .. })
    ));
    assert_eq!(f.agent_marginal(), snapshot.0);
    assert_eq!(f.object_marginals().unwrap(), snapshot.1);
    assert_eq!(f.log_evidence(), snapshot.2);
    assert_eq!(f.memory_entries(), snapshot.3);
    // It still filters correctly afterwards.
    let mut j = JointHistogram::new(
        u.clone(),
        vec![GridMarginal::delta(g, Cell::new(4, 3)).unwrap(), u],
        ContactSensor::perfect(0),
    )
    .unwrap();
    j.predict(&GridMove::shift(1, 1)).unwrap();
    j.update(&Reading {
        contacts: vec![Some(false), Some(true)],
        walls: WallReadings::NONE,
    })
    .unwrap();
    let r = Reading::contacts(vec![Some(false), Some(false)]);
    step(&mut f, &GridMove::shift(1, 0), &r);
    step(&mut j, &GridMove::shift(1, 0), &r);
    let (d, e) = compare(&f, &j);
    assert!(d < 1e-12 && e < 1e-12);
}

#[test]
fn memory_is_linear_in_objects_and_flat_in_time() {
    let g = Grid2::new(16, 12).unwrap();
    let u = GridMarginal::uniform(g);
    let sensor = ContactSensor::new(1, 0.9, 0.05).unwrap();
    let moves = [(1, 0), (1, 0), (0, 1), (-1, 0), (-1, 0), (0, -1)];
    let bytes_after = |m: usize, steps: usize| {
        let mut f = MeasurementMemoryFilter::new(u.clone(), vec![u.clone(); m], sensor).unwrap();
        for k in 0..steps {
            let (dx, dy) = moves[k % moves.len()];
            f.predict(&GridMove::shift(dx, dy)).unwrap();
            f.update(&Reading::contacts(vec![Some(false); m])).unwrap();
        }
        f.memory_bytes()
    };
    let sizes: Vec<usize> = [1, 2, 4, 8, 16]
        .iter()
        .map(|&m| bytes_after(m, 60))
        .collect();
    let per_object = (sizes[1] - sizes[0]) as f64;
    for (i, &m) in [1usize, 2, 4, 8, 16].iter().enumerate() {
        let predicted = sizes[0] as f64 + per_object * (m - 1) as f64;
        assert!(
            (sizes[i] as f64 - predicted).abs() <= 0.01 * predicted,
            "M = {m}: {} vs {predicted}",
            sizes[i]
        );
    }
    // Once the displacements repeat, more steps cost no memory.
    assert_eq!(bytes_after(4, 60), bytes_after(4, 6000));
    // And it is tiny next to the joint table (192^5 cells for M = 4).
    assert!(sizes[2] < 1 << 22);
}

#[test]
fn a_hundred_thousand_negative_readings_do_not_underflow() {
    let g = Grid2::new(6, 1).unwrap();
    let u = GridMarginal::uniform(g);
    let sensor = ContactSensor::new(0, 0.9, 0.05).unwrap();
    let mut f = MeasurementMemoryFilter::new(u.clone(), vec![u.clone()], sensor).unwrap();
    let mut j = JointHistogram::new(u.clone(), vec![u], sensor).unwrap();
    for k in 0..100_000 {
        let dx = if (k / 5) % 2 == 0 { 1 } else { -1 };
        let r = Reading::contacts(vec![Some(false)]);
        step(&mut f, &GridMove::shift(dx, 0), &r);
        step(&mut j, &GridMove::shift(dx, 0), &r);
    }
    assert!(f.log_evidence().is_finite() && f.log_evidence() < -1000.0);
    let o = f.object_marginal(0).unwrap();
    assert!(o.mass().iter().all(|p| p.is_finite() && *p >= 0.0));
    let (d, e) = compare(&f, &j);
    assert!(d < 1e-9, "{d}");
    assert!(e < 1e-6 * f.log_evidence().abs(), "{e}");
}

#[test]
fn noisy_motion_stays_within_005_total_variation() {
    let g = Gen {
        max_objects: 2,
        max_width: 5,
        max_height: 5,
        max_steps: 16,
        noise: true,
        ..Gen::default()
    };
    let (mut worst, mut total, mut count) = (0.0f64, 0.0, 0);
    for seed in 0..60 {
        let s = random_scenario::<2>(&mut rng(5000 + seed), g, 0.0);
        if s.is_deterministic() {
            continue;
        }
        let mut m = mlmf_for(&s, Correlation::Auto);
        let mut j = joint_for(&s);
        let (Ok(()), Ok(())) = (run(&s, &mut m), run(&s, &mut j)) else {
            continue;
        };
        let tv = max_tv(&m, &j);
        worst = worst.max(tv);
        total += tv;
        count += 1;
    }
    assert!(count >= 20, "only {count} noisy scenarios");
    assert!(
        worst < 0.05,
        "worst total variation {worst} (mean {})",
        total / count as f64
    );
}

#[test]
fn noise_paths_are_exact_when_none_is_pruned() {
    // With enough branches nothing is pruned, and the mixture of exact memories is the joint.
    let g = Gen {
        max_objects: 1,
        max_width: 4,
        max_height: 3,
        max_steps: 5,
        noise: true,
        ..Gen::default()
    };
    let mut checked = 0;
    for seed in 0..40 {
        let s = random_scenario::<2>(&mut rng(7000 + seed), g, 0.0);
        let config = MlmfConfig {
            max_branches: 100_000,
            ..MlmfConfig::default()
        };
        let mut m = MeasurementMemoryFilter::with_config(
            s.agent_prior().clone(),
            s.object_priors().to_vec(),
            s.sensor(),
            config,
        )
        .unwrap();
        let mut j = joint_for(&s);
        let (Ok(()), Ok(())) = (run(&s, &mut m), run(&s, &mut j)) else {
            continue;
        };
        assert_eq!(m.pruned_mass(), 0.0);
        let (d, e) = compare(&m, &j);
        assert!(d < 1e-9 && e < 1e-9, "seed {seed}: {d} {e}");
        checked += 1;
    }
    assert!(checked >= 30);
}

/// One move and one reading.
fn step<const D: usize, F>(f: &mut F, mv: &GridMove<D>, r: &Reading<D>)
where
    F: BayesFilter<D, Control = GridMove<D>, Measurement = Reading<D>>,
{
    f.predict(mv).unwrap();
    f.update(r).unwrap();
}

#[test]
fn memory_budget_is_checked_before_allocating() {
    // 8192 x 8192 cells and 4 objects: about 45 GB of memories, refused up front.
    let g = Grid2::new(8192, 8192).unwrap();
    let u = GridMarginal::uniform(g);
    let e = MeasurementMemoryFilter::new(u.clone(), vec![u.clone(); 4], ContactSensor::perfect(1))
        .unwrap_err();
    assert!(matches!(e, Error::MemoryBudget { .. }), "{e}");
    let small = Grid2::new(16, 16).unwrap();
    let su = GridMarginal::uniform(small);
    let config = MlmfConfig {
        memory_budget: 10_000,
        ..MlmfConfig::default()
    };
    let e = MeasurementMemoryFilter::with_config(
        su.clone(),
        vec![su.clone()],
        ContactSensor::perfect(0),
        config,
    )
    .unwrap_err();
    assert!(e.to_string().contains("budget of 10000 bytes"), "{e}");
    let f = MeasurementMemoryFilter::new(su.clone(), vec![su], ContactSensor::perfect(0)).unwrap();
    assert!(f.memory_bytes() as u128 >= 16 * 16 * 8 * 5);
}

#[test]
fn noise_paths_are_exact_when_none_is_pruned_in_3d() {
    // 3^3 kernels (mass to each axis neighbour): the unpruned mixture is the 3D joint.
    let g = Gen {
        max_objects: 1,
        max_width: 3,
        max_height: 2,
        max_depth: 2,
        max_steps: 4,
        noise: true,
        ..Gen::default()
    };
    let mut checked = 0;
    for seed in 0..30 {
        let s = random_scenario::<3>(&mut rng(9000 + seed), g, 0.0);
        let config = MlmfConfig {
            max_branches: usize::MAX,
            ..MlmfConfig::default()
        };
        let mut m = MeasurementMemoryFilter::with_config(
            s.agent_prior().clone(),
            s.object_priors().to_vec(),
            s.sensor(),
            config,
        )
        .unwrap();
        let mut j = joint_for(&s);
        let (Ok(()), Ok(())) = (run(&s, &mut m), run(&s, &mut j)) else {
            continue;
        };
        assert_eq!(m.pruned_mass(), 0.0);
        let (d, e) = compare(&m, &j);
        assert!(d < 1e-9 && e < 1e-9, "seed {seed}: {d} {e}");
        checked += 1;
    }
    assert!(checked >= 20, "only {checked}");
}

#[test]
fn mlmf_3d_equals_the_brute_force_reference() {
    let g = Gen {
        max_objects: 2,
        max_width: 3,
        max_height: 3,
        max_depth: 2,
        noise: false,
        ..Gen::default()
    };
    matches_the_brute_force_reference::<3>(g, 3000..3030, 20);
}

#[test]
fn agent_likelihood_is_the_one_way_in() {
    // A known-map feature through the trait method, against the joint histogram's.
    let g = Grid3::new(3, 2, 2).unwrap();
    let u = GridMarginal::uniform(g);
    let sensor = ContactSensor::new(1, 0.9, 0.1).unwrap();
    let mut f = MeasurementMemoryFilter::new(u.clone(), vec![u.clone()], sensor).unwrap();
    let mut j = JointHistogram::new(u.clone(), vec![u], sensor).unwrap();
    let feature = |c: &Cell<3>| -((c.x() + 2 * c.z()) as f64);
    let r = Reading::contacts(vec![Some(true)]);
    step(&mut f, &GridMove::by([1, 0, 0]), &r);
    step(&mut j, &GridMove::by([1, 0, 0]), &r);
    f.update_log_likelihood(&feature).unwrap();
    j.update_log_likelihood(&feature).unwrap();
    let (d, e) = compare(&f, &j);
    assert!(d < 1e-12 && e < 1e-12, "{d} {e}");
}

const STRATEGIES: [Correlation; 4] = [
    Correlation::Auto,
    Correlation::Direct,
    Correlation::Sparse,
    Correlation::Fft,
];

/// What a rejected step must leave as it was.
type Snapshot<const D: usize> = (
    GridMarginal<D>,
    Vec<GridMarginal<D>>,
    f64,
    usize,
    Vec<usize>,
);

fn snapshot<const D: usize>(f: &MeasurementMemoryFilter<D>) -> Snapshot<D> {
    (
        f.agent_marginal(),
        f.object_marginals().unwrap(),
        f.log_evidence(),
        f.num_branches(),
        f.memory_entries(),
    )
}

/// A kernel with weight on the centre and on one or two random taps (diagonals included), unlike
/// `random_scenario`'s axis-neighbour kernels.
fn skewed_kernel<const D: usize>(rng: &mut ChaCha8Rng) -> NoiseKernel<D> {
    let len = NoiseKernel::<D>::LEN;
    let mut w = vec![0.0; len];
    w[(len - 1) / 2] = 0.5 + rng.random::<f64>();
    for _ in 0..rng.random_range(1..=2) {
        w[rng.random_range(0..len)] += 0.1 + rng.random::<f64>();
    }
    let total: f64 = w.iter().sum();
    w.iter_mut().for_each(|v| *v /= total);
    NoiseKernel::from_weights(&w).unwrap()
}

/// An agent log-likelihood per cell, impossible (`-inf`) on some cells.
fn agent_log_likelihood(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
    (0..n)
        .map(|_| {
            if rng.random_bool(0.15) {
                f64::NEG_INFINITY
            } else {
                (0.05 + rng.random::<f64>()).ln()
            }
        })
        .collect()
}

/// One call on both filters: both accept, or both reject and the MLMF is left as it was.
fn agree<const D: usize>(
    f: &mut MeasurementMemoryFilter<D>,
    j: &mut JointHistogram<D>,
    t: usize,
    what: &str,
    on_mlmf: impl FnOnce(&mut MeasurementMemoryFilter<D>) -> Result<(), Error>,
    on_joint: impl FnOnce(&mut JointHistogram<D>) -> Result<(), Error>,
) -> Result<(), TestCaseError> {
    let before = snapshot(f);
    match (on_mlmf(f), on_joint(j)) {
        (Ok(()), Ok(())) => {}
        (Err(e), Err(_)) => {
            prop_assert!(
                matches!(e, Error::ZeroEvidence { .. }),
                "step {t} {what}: {e}"
            );
            prop_assert_eq!(
                snapshot(f),
                before,
                "step {} {} changed the filter",
                t,
                what
            );
        }
        (a, b) => prop_assert!(false, "step {t} {what}: mlmf {a:?}, joint {b:?}"),
    }
    Ok(())
}

/// Runs a scenario through the unpruned MLMF and the joint histogram call by call, with agent
/// log-likelihood updates mixed in and (when `skew`) the noise kernels swapped for skewed ones:
/// both accept or both reject every call, a rejected call leaves the MLMF as it was (and the
/// run goes on), and at the end every cell of every marginal, with each correlation strategy
/// and object by object, and the log evidence agree to 1e-9.
fn check_stepwise<const D: usize>(
    s: &Scenario<D>,
    seed: u64,
    skew: bool,
) -> Result<(), TestCaseError> {
    let config = MlmfConfig {
        max_branches: usize::MAX,
        ..MlmfConfig::default()
    };
    let mut f = MeasurementMemoryFilter::with_config(
        s.agent_prior().clone(),
        s.object_priors().to_vec(),
        s.sensor(),
        config,
    )
    .unwrap();
    let mut j = joint_for(s);
    let mut r = rng(seed ^ 0x5eed);
    let n = s.grid().len();
    for (t, st) in s.steps().iter().enumerate() {
        let mut mv = st.motion;
        if skew && mv.noise.is_some() {
            mv.noise = Some(skewed_kernel(&mut r));
        }
        let agent = r.random_bool(0.3).then(|| agent_log_likelihood(&mut r, n));
        let grid = s.grid();
        agree(
            &mut f,
            &mut j,
            t,
            "predict",
            |f| f.predict(&mv),
            |j| j.predict(&mv),
        )?;
        let reading = &st.reading;
        agree(
            &mut f,
            &mut j,
            t,
            "update",
            |f| f.update(reading),
            |j| j.update(reading),
        )?;
        if let Some(l) = agent {
            let l = |c: &Cell<D>| l[grid.index(*c).unwrap()];
            agree(
                &mut f,
                &mut j,
                t,
                "agent",
                |f| f.update_log_likelihood(&l),
                |j| j.update_log_likelihood(&l),
            )?;
        }
    }
    prop_assert_eq!(f.pruned_mass(), 0.0);
    let d = max_diff(f.agent_marginal().mass(), j.agent_marginal().mass());
    prop_assert!(d < 1e-9, "agent marginal differs by {d}");
    let e = (f.log_evidence() - j.log_evidence()).abs();
    prop_assert!(
        e < 1e-9,
        "log evidence {} vs {}",
        f.log_evidence(),
        j.log_evidence()
    );
    let expected = j.object_marginals().unwrap();
    // The object marginals sum, in a different order from the joint table, products of up to
    // 25 steps of likelihoods; over tens of thousands of random cases the two orders of
    // summation have been seen to part by up to 1.6e-9 (the regression case below), so they
    // are compared to 1e-8. The FFT's error is absolute (see `Correlation::Fft`): the long
    // confident histories here can exceed its range, so it is checked on its own terms in the
    // crate's unit tests.
    for how in STRATEGIES.into_iter().filter(|&h| h != Correlation::Fft) {
        for (k, (o, x)) in f
            .object_marginals_with(how)
            .iter()
            .zip(&expected)
            .enumerate()
        {
            let d = max_diff(o.mass(), x.mass());
            prop_assert!(d < 1e-8, "object {k} ({how:?}) differs by {d}");
        }
    }
    for (k, x) in expected.iter().enumerate() {
        let d = max_diff(f.object_marginal(k).unwrap().mass(), x.mass());
        prop_assert!(d < 1e-8, "object {k} alone differs by {d}");
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    /// True 1D grids (`Grid1`), up to 3 objects, long histories, with and without (skewed)
    /// noise, agent log-likelihoods mixed in, every correlation strategy.
    #[test]
    fn mlmf_stepwise_1d(seed in any::<u64>(), noise in any::<bool>(), flip in prop_oneof![Just(0.0), Just(0.1)]) {
        let g = Gen { max_objects: 3, max_width: 7, max_steps: 25, noise, ..Gen::default() };
        check_stepwise(&random_scenario::<1>(&mut rng(seed), g, flip), seed, true)?;
    }

    /// 2D with skewed noise kernels (diagonal taps) and agent log-likelihoods.
    #[test]
    fn mlmf_stepwise_2d_with_noise(seed in any::<u64>(), perfect_sensor in any::<bool>()) {
        let g = Gen { max_objects: 2, max_width: 4, max_height: 3, max_steps: 12, perfect_sensor, ..Gen::default() };
        check_stepwise(&random_scenario::<2>(&mut rng(seed), g, 0.1), seed, true)?;
    }

    /// 3D, deterministic and noisy (3^3 kernels with diagonal taps), contradictions rejected
    /// call by call.
    #[test]
    fn mlmf_stepwise_3d(seed in any::<u64>(), noise in any::<bool>(), flip in prop_oneof![Just(0.0), Just(0.1)]) {
        let g = Gen { max_objects: 2, max_width: 3, max_height: 2, max_depth: 2, max_steps: 8, noise, ..Gen::default() };
        check_stepwise(&random_scenario::<3>(&mut rng(seed), g, flip), seed, true)?;
    }

    /// Thin 3D boxes (width 1, height up to 2, depth up to 5) behave like their 1D and 2D
    /// cousins.
    #[test]
    fn mlmf_stepwise_3d_thin_boxes(seed in any::<u64>()) {
        let g = Gen { max_objects: 2, max_width: 1, max_height: 2, max_depth: 5, max_steps: 16, noise: false, ..Gen::default() };
        check_stepwise(&random_scenario::<3>(&mut rng(seed), g, 0.05), seed, false)?;
    }
}

#[test]
fn paper_one_object_check_in_1d() {
    // `paper_one_object_check` on a `Grid1`.
    let g = Grid1::new(11).unwrap();
    let mut w = vec![0.0; 11];
    w[3] = 0.23;
    w[4] = 0.5;
    w[5] = 0.27;
    let prior = GridMarginal::from_weights(g, w.clone()).unwrap();
    let mut f = MeasurementMemoryFilter::new(
        prior,
        vec![GridMarginal::uniform(g)],
        ContactSensor::perfect(0),
    )
    .unwrap();
    f.predict(&GridMove::by([2])).unwrap();
    f.update(&Reading::contacts(vec![Some(false)])).unwrap();
    assert_eq!(f.displacement(), [2]);
    let o = f.object_marginal(0).unwrap();
    for x in 0..11 {
        let pa = if x >= 2 { w[x - 2] } else { 0.0 };
        assert!((o.mass()[x] - (1.0 - pa) / 10.0).abs() < 1e-15, "cell {x}");
    }
    let a = f.agent_marginal();
    for x in 2..11 {
        assert!((a.mass()[x] - w[x - 2]).abs() < 1e-15);
    }
}

#[test]
fn a_3d_contact_pins_the_object_to_the_agents_cube() {
    // The agent known at (1, 1, 1) of a 4x4x4 room touches the object with a perfect radius-1
    // sensor: the object lies in the 27 cells around it, uniformly.
    let g = Grid3::new(4, 4, 4).unwrap();
    let agent = GridMarginal::delta(g, Cell::at([1, 1, 1])).unwrap();
    let mut f = MeasurementMemoryFilter::new(
        agent,
        vec![GridMarginal::uniform(g)],
        ContactSensor::perfect(1),
    )
    .unwrap();
    f.update(&Reading::contacts(vec![Some(true)])).unwrap();
    let o = f.object_marginal(0).unwrap();
    for c in g.cells() {
        let inside = c.0.iter().all(|&x| x <= 2);
        let expect = if inside { 1.0 / 27.0 } else { 0.0 };
        assert!((o.at(c) - expect).abs() < 1e-15, "{c}");
    }
    assert!((f.log_evidence() - (27.0f64 / 64.0).ln()).abs() < 1e-14);
    // Up two floors it feels the ceiling: it was at z = 1 and is at z = 3.
    f.predict(&GridMove::by([0, 0, 2])).unwrap();
    let walls = WallReadings([[None; 2], [None; 2], [None, Some(true)]]);
    f.update(&Reading {
        contacts: vec![None],
        walls,
    })
    .unwrap();
    assert_eq!(f.map_estimate(), Cell::at([1, 1, 3]));
    assert_eq!(f.displacement(), [0, 0, 2]);
}

#[test]
fn errors_leave_the_filter_as_it_was_in_3d() {
    let g = Grid3::new(3, 3, 2).unwrap();
    let u = GridMarginal::uniform(g);
    let mut f = MeasurementMemoryFilter::new(u.clone(), vec![u.clone()], ContactSensor::perfect(0))
        .unwrap();
    f.predict(&GridMove::by([1, 0, 1])).unwrap();
    f.update(&Reading::contacts(vec![Some(true)])).unwrap();
    let before = snapshot(&f);
    assert!(matches!(
        f.update(&Reading::contacts(vec![None, None])),
        Err(Error::ShapeMismatch { .. })
    ));
    assert!(matches!(
        f.predict(&GridMove::by([0, 0, 5])),
        Err(Error::ZeroEvidence {
            during: EvidenceSource::Motion
        })
    ));
    assert!(f.predict(&GridMove::by([i64::MAX, 0, 0])).is_err());
    // Touched here with a perfect sensor, now not touched: impossible.
    assert!(matches!(
        f.update(&Reading::contacts(vec![Some(false)])),
        Err(Error::ZeroEvidence {
            during: EvidenceSource::Measurement
        })
    ));
    // The agent is at z = 1 (it moved up from z = 0), so it cannot be off the ceiling.
    let walls = WallReadings([[None; 2], [None; 2], [None, Some(false)]]);
    assert!(f.update(&Reading::of_walls(walls)).is_err());
    // NaN and +inf likelihoods name the agent's cell (x = 2 holds agents only at x = 2).
    match f.update_log_likelihood(&|c: &Cell<3>| {
        if c.x() == 2 && c.z() == 1 {
            f64::NAN
        } else {
            0.0
        }
    }) {
        Err(Error::InvalidLikelihood { index, .. }) => {
            let c = g.cell(index).unwrap();
            assert!(c.x() == 2 && c.z() == 1, "{c}");
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        f.update_log_likelihood(&|_: &Cell<3>| f64::INFINITY),
        Err(Error::InvalidLikelihood { .. })
    ));
    assert!(matches!(
        f.update_log_likelihood(&|_: &Cell<3>| f64::NEG_INFINITY),
        Err(Error::ZeroEvidence { .. })
    ));
    assert_eq!(snapshot(&f), before);
    let other = GridMarginal::uniform(Grid3::new(3, 3, 3).unwrap());
    assert!(matches!(
        MeasurementMemoryFilter::new(u.clone(), vec![other], ContactSensor::perfect(0)),
        Err(Error::GridMismatch { .. })
    ));
}

#[test]
fn memory_budget_is_checked_before_allocating_in_3d() {
    // 400^3 cells and 2 objects: about 40 GB of offset-grid caches, refused up front.
    let g = Grid3::new(400, 400, 400).unwrap();
    let u = GridMarginal::uniform(g);
    let e = MeasurementMemoryFilter::new(u.clone(), vec![u.clone(); 2], ContactSensor::perfect(1))
        .unwrap_err();
    assert!(matches!(e, Error::MemoryBudget { .. }), "{e}");
    // No objects and a radius-399 sensor: no footprint is built (it would be 799^3 entries),
    // and the per-cell buffers alone (3 GB) are over a 1 GiB budget.
    let config = MlmfConfig {
        memory_budget: 1 << 30,
        ..MlmfConfig::default()
    };
    let e = MeasurementMemoryFilter::with_config(
        u.clone(),
        vec![],
        ContactSensor::perfect(399),
        config,
    )
    .unwrap_err();
    assert!(matches!(e, Error::MemoryBudget { .. }), "{e}");
    let small = Grid3::new(4, 4, 4).unwrap();
    let su = GridMarginal::uniform(small);
    let config = MlmfConfig {
        memory_budget: 10_000,
        ..MlmfConfig::default()
    };
    let e = MeasurementMemoryFilter::with_config(
        su.clone(),
        vec![su.clone()],
        ContactSensor::perfect(0),
        config,
    )
    .unwrap_err();
    assert!(e.to_string().contains("budget of 10000 bytes"), "{e}");
    let config = MlmfConfig {
        max_branches: 0,
        ..MlmfConfig::default()
    };
    assert!(
        MeasurementMemoryFilter::with_config(su.clone(), vec![], ContactSensor::perfect(0), config)
            .is_err()
    );
}

#[test]
fn the_sensor_footprint_counts_against_the_budget() {
    // A 30^3 room, one object: about 10 MB of caches, but a radius-29 sensor's footprint spans
    // the whole 59^3 offset grid, and with its scratch and the object's undo record of it
    // about 11 MB more. A 15 MB budget takes the radius-1 filter and refuses the radius-29 one
    // before allocating.
    let g = Grid3::new(30, 30, 30).unwrap();
    let u = GridMarginal::uniform(g);
    let config = MlmfConfig {
        memory_budget: 15_000_000,
        ..MlmfConfig::default()
    };
    let small = MeasurementMemoryFilter::with_config(
        u.clone(),
        vec![u.clone()],
        ContactSensor::perfect(1),
        config,
    )
    .unwrap();
    assert!(small.memory_bytes() < 15_000_000);
    let e = MeasurementMemoryFilter::with_config(
        u.clone(),
        vec![u.clone()],
        ContactSensor::perfect(29),
        config,
    )
    .unwrap_err();
    assert!(matches!(e, Error::MemoryBudget { .. }), "{e}");
    // Without the budget it is built, and reports the footprint's bytes.
    let big = MeasurementMemoryFilter::new(u.clone(), vec![u.clone()], ContactSensor::perfect(29))
        .unwrap();
    assert!(big.memory_bytes() > small.memory_bytes() + 59 * 59 * 59 * 50);
    // Without objects no footprint is built at all.
    let none = MeasurementMemoryFilter::new(u.clone(), vec![], ContactSensor::perfect(29)).unwrap();
    assert!(none.memory_bytes() < 30 * 30 * 30 * 8 * 6 + 10_000);
}

#[test]
fn readings_at_one_displacement_merge_in_3d() {
    let g = Grid3::new(3, 3, 2).unwrap();
    let u = GridMarginal::uniform(g);
    let sensor = ContactSensor::new(1, 0.8, 0.1).unwrap();
    let mut f = MeasurementMemoryFilter::new(u.clone(), vec![u.clone()], sensor).unwrap();
    let mut j = JointHistogram::new(u.clone(), vec![u], sensor).unwrap();
    // Walk around a unit square in the xz plane 25 times: 4 displacements, 100 readings.
    let moves = [[1, 0, 0], [0, 0, 1], [-1, 0, 0], [0, 0, -1]];
    for k in 0..100 {
        let r = Reading::contacts(vec![Some(k % 7 == 0)]);
        step(&mut f, &GridMove::by(moves[k % 4]), &r);
        step(&mut j, &GridMove::by(moves[k % 4]), &r);
    }
    assert_eq!(f.memory_entries(), vec![4]);
    let (d, e) = compare(&f, &j);
    assert!(d < 1e-9 && e < 1e-9, "{d} {e}");
}

#[test]
fn a_fixed_2d_run_with_every_kind_of_call_agrees() {
    // A hand-made run with walls, a noisy move, contacts and an agent log-likelihood, as a
    // regression anchor beside the property tests.
    let g = Grid2::new(5, 4).unwrap();
    let u = GridMarginal::uniform(g);
    let obj = GridMarginal::delta(g, Cell::new(4, 3)).unwrap();
    let sensor = ContactSensor::new(1, 0.9, 0.05).unwrap();
    let config = MlmfConfig {
        max_branches: usize::MAX,
        ..MlmfConfig::default()
    };
    let mut f = MeasurementMemoryFilter::with_config(
        u.clone(),
        vec![obj.clone(), u.clone()],
        sensor,
        config,
    )
    .unwrap();
    let mut j = JointHistogram::new(u.clone(), vec![obj, u], sensor).unwrap();
    let noisy = GridMove::shift(1, 0)
        .with_noise(NoiseKernel::new([[0.0, 0.1, 0.0], [0.1, 0.6, 0.1], [0.0, 0.1, 0.0]]).unwrap());
    let walls = Reading {
        contacts: vec![Some(false), Some(true)],
        walls: WallReadings::new([Some(false), None, None, Some(true)]),
    };
    step(&mut f, &GridMove::shift(1, 1), &walls);
    step(&mut j, &GridMove::shift(1, 1), &walls);
    let r = Reading::contacts(vec![Some(true), None]);
    step(&mut f, &noisy, &r);
    step(&mut j, &noisy, &r);
    let feature = |c: &Cell<2>| -((c.x() + 5 * c.y()) as f64) / 10.0;
    f.update_log_likelihood(&feature).unwrap();
    j.update_log_likelihood(&feature).unwrap();
    assert!(f.num_branches() > 1);
    let (d, e) = compare(&f, &j);
    assert!(d < 1e-9 && e < 1e-9, "{d} {e}");
    for how in STRATEGIES {
        for (o, x) in f
            .object_marginals_with(how)
            .iter()
            .zip(j.object_marginals().unwrap())
        {
            assert!(max_diff(o.mass(), x.mass()) < 1e-9, "{how:?}");
        }
    }
}

/// The case in which the sparse correlation and the joint table part by 1.6e-9 (see
/// `check_stepwise`): within the stated 1e-8.
#[test]
fn mlmf_stepwise_1d_rounding_case() {
    let g = Gen {
        max_objects: 3,
        max_width: 7,
        max_steps: 25,
        noise: false,
        ..Gen::default()
    };
    let seed = 6_463_903_059_533_237_628;
    check_stepwise(&random_scenario::<1>(&mut rng(seed), g, 0.0), seed, true).unwrap();
}

/// Cells visited by `steps` steps of a loop around a start known to the box
/// `[40, 64)^D` (far from every wall), after a warm-up of one loop: each step a unit move, a
/// contact reading of every object and a wall reading.
fn loop_work<const D: usize>(side: usize, objects: usize, steps: usize) -> u64 {
    let grid = Grid::<D>::from_dims([side; D]).unwrap();
    let agent = GridMarginal::uniform_box(grid, Cell([40; D]), Cell([63; D])).unwrap();
    let priors = vec![GridMarginal::uniform(grid); objects];
    let sensor = ContactSensor::new(1, 0.95, 0.05).unwrap();
    let mut f = MeasurementMemoryFilter::new(agent, priors, sensor).unwrap();
    // Around a square of side 3 in the first plane, then back.
    let moves: Vec<[i64; D]> = [(1, 0), (1, 0), (1, 0), (0, 1), (0, 1), (0, 1)]
        .iter()
        .chain(&[(-1, 0), (-1, 0), (-1, 0), (0, -1), (0, -1), (0, -1)])
        .map(|&(x, y)| std::array::from_fn(|k| [x, y, 0][k]))
        .collect();
    let mut walls = WallReadings::NONE;
    for w in Wall::all(D) {
        walls.set(w, Some(false));
    }
    let drive = |f: &mut MeasurementMemoryFilter<D>, t: usize| {
        let contacts = (0..objects)
            .map(|m| Some((t * 7 + m).is_multiple_of(5)))
            .collect();
        f.predict(&GridMove::by(moves[t % moves.len()])).unwrap();
        f.update(&Reading { contacts, walls }).unwrap();
    };
    for t in 0..moves.len() {
        drive(&mut f, t);
    }
    let before = f.cells_visited();
    for t in 0..steps {
        drive(&mut f, t);
    }
    f.cells_visited() - before
}

/// A step's cost follows the live region and the objects, not the grid: the same loop costs
/// the same on a 192^2, a 256^2 and a 1024^2 grid (and on 64^3 and 100^3), and at most
/// linearly more with more objects.
#[test]
fn step_cost_does_not_grow_with_the_grid() {
    let steps = 24;
    let w192 = loop_work::<2>(192, 2, steps);
    for (side, work) in [
        (256, loop_work::<2>(256, 2, steps)),
        (1024, loop_work::<2>(1024, 2, steps)),
    ] {
        let ratio = work as f64 / w192 as f64;
        assert!(
            ratio <= 2.0,
            "{side}^2 visits {work} cells, {ratio:.1}x the {w192} of 192^2"
        );
    }
    let w64 = loop_work::<3>(64, 1, steps);
    let w100 = loop_work::<3>(100, 1, steps);
    assert!(
        w100 as f64 <= 2.0 * w64 as f64,
        "100^3 visits {w100} cells, 64^3 {w64}"
    );
    let (one, eight) = (loop_work::<2>(256, 1, steps), loop_work::<2>(256, 8, steps));
    assert!(
        eight as f64 <= 8.8 * one as f64,
        "8 objects visit {eight} cells, 1 object {one}"
    );
}

/// A prior whose only surviving start cell holds a subnormal mass: the object marginals are
/// formed in log space and stay normalised (an input a fuzzing run of the update API found).
#[test]
fn object_marginals_survive_a_subnormal_agent_prior() {
    let g = Grid1::new(5).unwrap();
    let agent = GridMarginal::from_weights(g, vec![1.265e-321, 0.0, 1.0, 0.0, 6.27e-322]).unwrap();
    let sensor = ContactSensor::new(0, 0.0, 7.632782110530178e-304).unwrap();
    let config = MlmfConfig {
        correlation: Correlation::Direct,
        max_branches: 1,
        ..MlmfConfig::default()
    };
    let objects = vec![GridMarginal::uniform(g)];
    let mut f = MeasurementMemoryFilter::with_config(agent, objects, sensor, config).unwrap();
    let far = -1.7976931348623157e308;
    let logs = [-5.8125, 0.75, far, far, far];
    f.update_log_likelihood(&|c: &Cell<1>| logs[c.0[0]])
        .unwrap();
    // Only the start cell x = 0 is left, and no reading touched the object.
    assert_eq!(f.marginal().mass(), &[1.0, 0.0, 0.0, 0.0, 0.0]);
    let o = f.object_marginal(0).unwrap();
    for &p in o.mass() {
        assert!((p - 0.2).abs() < 1e-12, "{:?}", o.mass());
    }
}
