//! Version 3: known maps and commanded motion. Every backend that takes a map is checked
//! against the brute force of `tests/common` (written from the format's text, with its own
//! per-cell motion and wall rules) on random scenarios in 2D and 3D, under both motion models,
//! with and without noise; then the properties the format implies (an empty map changes
//! nothing, commanded motion keeps all the mass), contradictions, and checkpoints.

use haptic::core::motion::apply_move_on;
use haptic::core::scenario::{Dim, FormatDim, Scenario};
use haptic::prelude::*;

use crate::common::{
    Case3, Gen, Gen3, Reference, max_diff, random_scenario, random_scenario_v3, rng,
};

/// The worst differences seen over a batch of cases.
#[derive(Default, Debug)]
struct Worst {
    cases: usize,
    rejected: usize,
    cell: f64,
    evidence: f64,
}

/// The largest cell difference (every marginal) and the log-evidence difference of a belief
/// from the brute force.
fn diff_to<const D: usize, F: SlamBelief<D>>(f: &F, r: &Reference<D>) -> (f64, f64) {
    let mut cell = max_diff(f.agent_marginal().mass(), &r.marginal(0));
    let objects = f.object_marginals().unwrap();
    assert_eq!(objects.len() + 1, r.components(0).len());
    for (i, o) in objects.iter().enumerate() {
        cell = cell.max(max_diff(o.mass(), &r.marginal(i + 1)));
    }
    (cell, (f.log_evidence() - r.log_evidence).abs())
}

/// Replays `s` through `f` and checks it against the brute force's run `expected` (`Err(k)`:
/// step `k` leaves no hypothesis) to `tol` in every cell and in log evidence.
fn check_exact<const D: usize, F: ScenarioStep<D> + SlamBelief<D>>(
    what: &str,
    s: &Scenario<D>,
    expected: &Result<Reference<D>, usize>,
    f: &mut F,
    tol: f64,
    worst: &mut Worst,
) where
    Dim<D>: FormatDim<D>,
{
    let got = s.run(f, |_, _| Ok(()));
    worst.cases += 1;
    match (expected, got) {
        (Ok(r), Ok(())) => {
            let (cell, ev) = diff_to(f, r);
            assert!(
                cell < tol,
                "{what}: a cell differs by {cell}\n{}",
                s.to_json()
            );
            assert!(
                ev < tol,
                "{what}: the log evidence differs by {ev}\n{}",
                s.to_json()
            );
            worst.cell = worst.cell.max(cell);
            worst.evidence = worst.evidence.max(ev);
        }
        (Err(k), Err(Error::AtStep { step, error })) => {
            assert_eq!(step, *k, "{what}: {error}\n{}", s.to_json());
            assert!(
                matches!(*error, Error::ZeroEvidence { .. }),
                "{what}: {error}"
            );
            worst.rejected += 1;
        }
        (Ok(_), Err(e)) => panic!(
            "{what}: the brute force runs, the backend fails: {e}\n{}",
            s.to_json()
        ),
        (Err(k), Err(e)) => panic!("{what}: the brute force fails at step {k}, the backend: {e}"),
        (Err(k), Ok(())) => panic!(
            "{what}: the brute force leaves no hypothesis at step {k}, the backend runs\n{}",
            s.to_json()
        ),
    }
}

fn joint_on<const D: usize>(s: &Scenario<D>) -> JointHistogram<D> {
    JointHistogram::new(
        s.agent_prior().clone(),
        s.object_priors().to_vec(),
        s.sensor(),
    )
    .unwrap()
    .with_map(s.map().clone())
    .unwrap()
}

fn histogram_on<const D: usize>(s: &Scenario<D>) -> HistogramFilter<D> {
    HistogramFilter::new(s.agent_prior().clone(), s.sensor())
        .unwrap()
        .with_map(s.map().clone())
        .unwrap()
}

fn pmf_on<const D: usize>(s: &Scenario<D>) -> PointMassFilter<D> {
    PointMassFilter::new(
        GridFrame::unit(s.grid()),
        s.agent_prior().clone(),
        PmfConfig::default(),
    )
    .unwrap()
    .with_map(s.map().clone())
    .unwrap()
}

fn mlmf_on<const D: usize>(s: &Scenario<D>) -> MeasurementMemoryFilter<D> {
    MeasurementMemoryFilter::new(
        s.agent_prior().clone(),
        s.object_priors().to_vec(),
        s.sensor(),
    )
    .unwrap()
    .with_map(s.map().clone())
    .unwrap()
}

/// The joint histogram on `count` random cases, and the histogram filter and the point-mass
/// filter on those without objects; the brute force runs from the unrestricted priors.
fn exact_backends<const D: usize>(seed: u64, count: usize, g: Gen3) -> [Worst; 3]
where
    Dim<D>: FormatDim<D>,
{
    let mut r = rng(seed);
    let mut worst: [Worst; 3] = Default::default();
    for i in 0..count {
        let case: Case3<D> = random_scenario_v3(&mut r, g);
        let s = &case.scenario;
        let expected = case.run_reference();
        let what = |b: &str| format!("{b}, {D}D {:?} case {i} (seed {seed})", g.model);
        check_exact(
            &what("joint"),
            s,
            &expected,
            &mut joint_on(s),
            1e-9,
            &mut worst[0],
        );
        if s.num_objects() == 0 {
            check_exact(
                &what("histogram"),
                s,
                &expected,
                &mut histogram_on(s),
                1e-9,
                &mut worst[1],
            );
            check_exact(
                &what("pmf"),
                s,
                &expected,
                &mut pmf_on(s),
                1e-9,
                &mut worst[2],
            );
        }
        // The file says the same: the map and the model survive the writer and the reader.
        let again = Scenario::<D>::from_json(&s.to_json()).unwrap();
        assert_eq!(again.map(), s.map(), "{}", what("writer"));
        assert_eq!(again.steps(), s.steps(), "{}", what("writer"));
    }
    eprintln!(
        "{D}D {:?} seed {seed}: joint {:?}, histogram {:?}, pmf {:?}",
        g.model, worst[0], worst[1], worst[2]
    );
    assert!(worst[0].cases == count);
    worst
}

fn agent_only(model: MotionModel) -> Gen3 {
    Gen3 {
        max_objects: 0,
        ..Gen3::new(model)
    }
}

fn small_3d(model: MotionModel) -> Gen3 {
    Gen3 {
        max_dims: [4, 3, 3],
        max_states: 20_000,
        max_steps: 6,
        ..Gen3::new(model)
    }
}

#[test]
fn exact_backends_equal_the_brute_force_2d_measured() {
    let [j, h, p] = exact_backends::<2>(301, 120, Gen3::new(MotionModel::Measured));
    let [_, h2, p2] = exact_backends::<2>(302, 40, agent_only(MotionModel::Measured));
    assert!(h.cases + h2.cases >= 50 && p.cases + p2.cases >= 50);
    // Some cases are contradictions found by measured moves into obstacles or past the edge.
    assert!(j.cases > j.rejected);
}

#[test]
fn exact_backends_equal_the_brute_force_2d_commanded() {
    let [j, h, _] = exact_backends::<2>(311, 120, Gen3::new(MotionModel::Commanded));
    let [_, h2, _] = exact_backends::<2>(312, 40, agent_only(MotionModel::Commanded));
    assert!(h.cases + h2.cases >= 50);
    // Simulated from a true run, a commanded scenario is never a contradiction.
    assert_eq!(j.rejected + h.rejected + h2.rejected, 0);
}

#[test]
fn exact_backends_equal_the_brute_force_3d_measured() {
    exact_backends::<3>(321, 60, small_3d(MotionModel::Measured));
    exact_backends::<3>(322, 30, agent_only(MotionModel::Measured));
}

#[test]
fn exact_backends_equal_the_brute_force_3d_commanded() {
    let [j, ..] = exact_backends::<3>(331, 60, small_3d(MotionModel::Commanded));
    assert_eq!(j.rejected, 0);
    exact_backends::<3>(332, 30, agent_only(MotionModel::Commanded));
}

/// The MLMF is exact for deterministic motion: random noise-free cases with objects.
fn mlmf_cases<const D: usize>(seed: u64, count: usize, g: Gen3) -> Worst
where
    Dim<D>: FormatDim<D>,
{
    let mut r = rng(seed);
    let mut worst = Worst::default();
    let g = Gen3 { noise: false, ..g };
    for i in 0..count {
        let case: Case3<D> = random_scenario_v3(&mut r, g);
        let s = &case.scenario;
        let what = format!("mlmf, {D}D {:?} case {i} (seed {seed})", g.model);
        check_exact(
            &what,
            s,
            &case.run_reference(),
            &mut mlmf_on(s),
            1e-9,
            &mut worst,
        );
    }
    eprintln!("mlmf {D}D {:?} seed {seed}: {worst:?}", g.model);
    worst
}

#[test]
fn mlmf_equals_the_brute_force_on_deterministic_moves() {
    for model in [MotionModel::Measured, MotionModel::Commanded] {
        mlmf_cases::<2>(341, 80, Gen3::new(model));
        mlmf_cases::<3>(342, 40, small_3d(model));
    }
}

/// The particle filter: the mean total variation from the brute force's agent marginal, over
/// random agent-only cases, within three times its Monte Carlo rate
/// (`E|p̂ - p| <= sqrt(p / N)` per cell for `N` independent draws).
#[test]
fn particle_filter_is_within_the_monte_carlo_rate() {
    const N: usize = 4000;
    let mut r = rng(351);
    let (mut tv, mut bound, mut runs, mut failed) = (0.0, 0.0, 0usize, 0usize);
    for i in 0..60 {
        let model = [MotionModel::Measured, MotionModel::Commanded][i % 2];
        let g = Gen3 {
            max_steps: 5,
            ..agent_only(model)
        };
        let case: Case3<2> = random_scenario_v3(&mut r, g);
        let s = &case.scenario;
        let Ok(reference) = case.run_reference() else {
            continue;
        };
        let frame = GridFrame::unit(s.grid());
        let config = ParticleConfig {
            particles: N,
            ..ParticleConfig::default()
        }
        .bounded_by(frame);
        let mut f = ParticleFilter::from_prior_on_map(
            frame,
            s.agent_prior().clone(),
            s.map().clone(),
            config,
            ChaCha8Rng::seed_from_u64(i as u64),
        )
        .unwrap();
        if s.run(&mut f, |_, _| Ok(())).is_err() {
            failed += 1;
            continue;
        }
        let p = reference.marginal(0);
        let q = f.agent_marginal();
        // Nothing on an occupied cell.
        for c in s.grid().cells() {
            if s.map().is_occupied(c) {
                assert_eq!(q.at(c), 0.0, "case {i}: mass on the occupied cell {c}");
            }
        }
        tv += 0.5 * max_l1(q.mass(), &p);
        bound += 0.5 * p.iter().map(|v| (v / N as f64).sqrt()).sum::<f64>();
        runs += 1;
    }
    eprintln!(
        "particle: {runs} runs, {failed} failed, mean TV {}, mean bound {}",
        tv / runs as f64,
        bound / runs as f64
    );
    assert!(runs >= 40 && failed <= 3, "{runs} runs, {failed} failed");
    assert!(
        tv <= 3.0 * bound,
        "mean TV {} above 3 x {}",
        tv / runs as f64,
        bound / runs as f64
    );
}

fn max_l1(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum()
}

/// With an empty map, a filter given the map is today's filter bit for bit under measured
/// moves, on the random scenarios of versions 1 and 2.
#[test]
fn an_empty_map_changes_nothing_under_measured_moves() {
    fn check<const D: usize>(seed: u64, count: usize) {
        let mut r = rng(seed);
        for i in 0..count {
            let s: Scenario<D> = random_scenario(&mut r, Gen::default(), 0.0);
            let empty = GridMap::empty(s.grid());
            let mut a = crate::common::joint_for(&s);
            let mut b = crate::common::joint_for(&s)
                .with_map(empty.clone())
                .unwrap();
            let ra = s.run(&mut a, |_, _| Ok(())).is_ok();
            assert_eq!(ra, s.run(&mut b, |_, _| Ok(())).is_ok(), "case {i}");
            assert_eq!(a.table(), b.table(), "{D}D case {i}");
            assert_eq!(a.log_evidence().to_bits(), b.log_evidence().to_bits());
            if s.num_objects() == 0 {
                let mut a = HistogramFilter::new(s.agent_prior().clone(), s.sensor()).unwrap();
                let mut b = histogram_on(&s);
                assert_eq!(
                    s.run(&mut a, |_, _| Ok(())).is_ok(),
                    s.run(&mut b, |_, _| Ok(())).is_ok()
                );
                assert_eq!(a.marginal(), b.marginal(), "{D}D case {i}");
                assert_eq!(a.log_evidence().to_bits(), b.log_evidence().to_bits());
            }
        }
    }
    check::<2>(361, 60);
    check::<3>(362, 30);
}

/// With an empty map, commanded moves whose mass stays away from the walls are measured moves,
/// bit for bit: random walks of a belief that keeps a margin of two cells from every edge.
#[test]
fn an_empty_map_makes_interior_commanded_moves_measured_ones() {
    fn check<const D: usize>(seed: u64, count: usize) {
        let mut r = rng(seed);
        let dims: [usize; D] = std::array::from_fn(|_| 8);
        let grid = Grid::from_dims(dims).unwrap();
        for i in 0..count {
            let lo = Cell::at([3; D]);
            let hi = Cell::at([4; D]);
            let mut w: Vec<f64> = vec![0.0; grid.len()];
            for c in grid.cells() {
                if (0..D).all(|k| (3..=4).contains(&c.0[k])) {
                    w[grid.index(c).unwrap()] = r.random_range(0.1..1.0);
                }
            }
            let prior = GridMarginal::from_weights(grid, w).unwrap();
            let _ = (lo, hi);
            let objects = vec![GridMarginal::uniform(grid)];
            let sensor = ContactSensor::new(1, 0.9, 0.1).unwrap();
            let mut hm = HistogramFilter::new(prior.clone(), sensor).unwrap();
            let mut hc = HistogramFilter::new(prior.clone(), sensor)
                .unwrap()
                .with_map(GridMap::empty(grid))
                .unwrap();
            let mut jm = JointHistogram::new(prior.clone(), objects.clone(), sensor).unwrap();
            let mut jc = JointHistogram::new(prior.clone(), objects, sensor)
                .unwrap()
                .with_map(GridMap::empty(grid))
                .unwrap();
            // The support's box, kept within [2, 5] on every axis (a margin of 2 cells, so
            // that neither the shift nor a noise tap reaches an edge cell's wall).
            let (mut slo, mut shi) = ([3i64; D], [4i64; D]);
            for _ in 0..8 {
                let delta: [i64; D] = std::array::from_fn(|k| {
                    let d = r.random_range(-1i64..=1);
                    if slo[k] + d < 2 || shi[k] + d > 5 {
                        0
                    } else {
                        d
                    }
                });
                let noisy = (0..D).all(|k| slo[k] + delta[k] >= 3 && shi[k] + delta[k] <= 4)
                    && r.random_bool(0.5);
                let mut mv = GridMove::by(delta);
                for k in 0..D {
                    slo[k] += delta[k];
                    shi[k] += delta[k];
                }
                if noisy {
                    let e = 0.05;
                    let len = 3usize.pow(D as u32);
                    let mut kw = vec![e / (len - 1) as f64; len];
                    kw[(len - 1) / 2] = 1.0 - e;
                    mv = mv.with_noise(NoiseKernel::from_weights(&kw).unwrap());
                    for k in 0..D {
                        slo[k] -= 1;
                        shi[k] += 1;
                    }
                }
                hm.predict(&mv).unwrap();
                hc.predict(&mv.commanded()).unwrap();
                jm.predict(&mv).unwrap();
                jc.predict(&mv.commanded()).unwrap();
                let mut walls = WallReadings::<D>::NONE;
                walls.set(Wall::all(D).next().unwrap(), Some(false));
                let reading = Reading {
                    contacts: vec![Some(r.random_bool(0.5))],
                    walls,
                };
                hm.update(&Reading {
                    contacts: vec![],
                    walls,
                })
                .unwrap();
                hc.update(&Reading {
                    contacts: vec![],
                    walls,
                })
                .unwrap();
                jm.update(&reading).unwrap();
                jc.update(&reading).unwrap();
            }
            // The walk really stayed inside, and the beliefs are bit for bit the same.
            assert!((0..D).all(|k| slo[k] >= 1 && shi[k] <= 6));
            assert_eq!(hm.marginal(), hc.marginal(), "{D}D walk {i}");
            assert_eq!(hm.log_evidence().to_bits(), hc.log_evidence().to_bits());
            assert_eq!(jm.table(), jc.table(), "{D}D walk {i}");
            assert_eq!(jm.log_evidence().to_bits(), jc.log_evidence().to_bits());
        }
    }
    check::<2>(371, 20);
    check::<3>(372, 5);
}

/// Commanded motion drops nothing: on random maps, every commanded move (with noise too)
/// keeps the mass of any belief to 1e-12, relative.
#[test]
fn commanded_motion_conserves_mass_on_random_maps() {
    fn check<const D: usize>(seed: u64, count: usize, g: Gen3) -> f64 {
        let mut r = rng(seed);
        let mut worst = 0.0f64;
        for _ in 0..count {
            let case: Case3<D> = random_scenario_v3(&mut r, g);
            let s = &case.scenario;
            let n = s.grid().len();
            // Any non-negative mass on the free cells, of any scale.
            let scale = 10f64.powi(r.random_range(-30..30));
            let src: Vec<f64> = (0..n)
                .map(|i| {
                    let c = s.grid().cell(i).unwrap();
                    if s.map().is_occupied(c) {
                        0.0
                    } else {
                        scale * r.random::<f64>()
                    }
                })
                .collect();
            let total: f64 = src.iter().sum();
            let (mut dst, mut tmp) = (vec![0.0; n], vec![0.0; n]);
            let mut h = histogram_on(s);
            for st in s.steps() {
                apply_move_on(s.map(), &st.motion, &src, &mut dst, &mut tmp).unwrap();
                let kept: f64 = dst.iter().sum();
                worst = worst.max((kept / total - 1.0).abs());
                // Nothing lands on an occupied cell.
                for (i, &v) in dst.iter().enumerate() {
                    assert!(v == 0.0 || !s.map().is_occupied(s.grid().cell(i).unwrap()));
                }
                let before = h.log_evidence();
                h.predict(&st.motion).unwrap();
                worst = worst.max((h.log_evidence() - before).abs());
            }
        }
        assert!(worst < 1e-12, "{D}D: mass changed by {worst}");
        worst
    }
    let a = check::<2>(381, 150, agent_only(MotionModel::Commanded));
    let b = check::<3>(382, 80, agent_only(MotionModel::Commanded));
    eprintln!("commanded mass: worst relative change {}", a.max(b));
}

/// Contradictions are refused naming the step, and the filter is left as it was after the
/// last good step: random cases with flipped readings under a perfect sensor, and measured
/// moves into an obstacle.
#[test]
fn contradictions_name_the_step() {
    let mut r = rng(391);
    let mut rejected = 0;
    for i in 0..80 {
        let model = [MotionModel::Measured, MotionModel::Commanded][i % 2];
        let g = Gen3 {
            flip: 0.3,
            max_objects: 1,
            ..Gen3::new(model)
        };
        let case: Case3<2> = random_scenario_v3(&mut r, g);
        let s = &case.scenario;
        let expected = case.run_reference();
        let mut w = Worst::default();
        let mut j = joint_on(s);
        check_exact(
            &format!("joint, flipped case {i}"),
            s,
            &expected,
            &mut j,
            1e-9,
            &mut w,
        );
        if let Err(k) = expected {
            rejected += 1;
            // The joint is as it was after the last good update: step k - 1, or the move of
            // step k when its reading is the contradiction.
            let mut again = joint_on(s);
            for st in &s.steps()[..k] {
                again.apply_step(st, s.sensor()).unwrap();
            }
            let _ = again.predict(&s.steps()[k].motion);
            assert_eq!(j.table(), again.table(), "case {i}");
            assert_eq!(j.log_evidence().to_bits(), again.log_evidence().to_bits());
        }
    }
    assert!(rejected >= 10, "only {rejected} contradictions");
    // A measured move into the obstacle, from the only cell the agent can be in.
    let text = r#"{"version": 3, "grid": {"width": 4, "height": 1},
        "map": {"boxes": [[2, 0, 2, 0]]}, "agent_prior": {"box": [1, 0, 1, 0]}, "objects": [],
        "sensor": {"radius": 0, "p_detect": 0.9, "p_false": 0.1},
        "steps": [{"move": [-1, 0]}, {"move": [3, 0]}, {"move": [-1, 0]}]}"#;
    let s = Scenario::<2>::from_json(text).unwrap();
    for err in [
        s.run(&mut joint_on(&s), |_, _| Ok(())).unwrap_err(),
        s.run(&mut histogram_on(&s), |_, _| Ok(())).unwrap_err(),
        s.run(&mut pmf_on(&s), |_, _| Ok(())).unwrap_err(),
        s.run(&mut mlmf_on(&s), |_, _| Ok(())).unwrap_err(),
    ] {
        assert!(matches!(err, Error::AtStep { step: 2, .. }), "{err}");
        assert!(err.to_string().starts_with("steps[2]"), "{err}");
    }
    // Commanded, the same moves are no contradiction: the agent stops at the obstacle.
    let s = Scenario::<2>::from_json(
        &text.replace("\"steps\"", "\"motion\": \"commanded\", \"steps\""),
    )
    .unwrap();
    let mut h = histogram_on(&s);
    s.run(&mut h, |_, _| Ok(())).unwrap();
    assert_eq!(h.marginal().at(Cell::new(0, 0)), 1.0);
    assert!(h.log_evidence().abs() < 1e-15);
}

/// A checkpoint of a filter with a map, taken half way, round-trips through JSON (the map
/// included) and continues exactly as the filter it was taken from.
#[test]
fn checkpoints_of_filters_on_maps_round_trip_and_continue() {
    fn resume<const D: usize, F>(what: &str, s: &Scenario<D>, mut f: F)
    where
        F: ScenarioStep<D> + SlamBelief<D> + serde::Serialize + serde::de::DeserializeOwned,
    {
        let half = s.steps().len() / 2;
        for st in &s.steps()[..half] {
            if f.apply_step(st, s.sensor()).is_err() {
                return;
            }
        }
        let json = serde_json::to_string(&f).unwrap();
        let mut g: F = serde_json::from_str(&json).unwrap();
        assert_eq!(serde_json::to_string(&g).unwrap(), json, "{what}");
        for st in &s.steps()[half..] {
            let (a, b) = (f.apply_step(st, s.sensor()), g.apply_step(st, s.sensor()));
            assert_eq!(a.is_ok(), b.is_ok(), "{what}");
            if a.is_err() {
                break;
            }
        }
        assert_eq!(f.agent_marginal(), g.agent_marginal(), "{what}");
        assert_eq!(
            f.object_marginals().unwrap(),
            g.object_marginals().unwrap(),
            "{what}"
        );
        assert_eq!(
            f.log_evidence().to_bits(),
            g.log_evidence().to_bits(),
            "{what}"
        );
    }
    let mut r = rng(401);
    for i in 0..30 {
        let model = [MotionModel::Measured, MotionModel::Commanded][i % 2];
        let case: Case3<2> = random_scenario_v3(&mut r, Gen3::new(model));
        let s = &case.scenario;
        resume(&format!("joint {i}"), s, joint_on(s));
        resume(&format!("histogram {i}"), s, histogram_on(s));
        resume(&format!("pmf {i}"), s, pmf_on(s));
        if s.is_deterministic() {
            resume(&format!("mlmf {i}"), s, mlmf_on(s));
        }
        let case: Case3<3> = random_scenario_v3(&mut r, small_3d(model));
        let s = &case.scenario;
        resume(&format!("3D joint {i}"), s, joint_on(s));
        resume(&format!("3D histogram {i}"), s, histogram_on(s));
    }
    // The map itself is in the checkpoint: a restored filter still stops at the obstacle.
    let grid = Grid2::new(5, 1).unwrap();
    let map = GridMap::from_boxes(grid, &[(Cell::new(3, 0), Cell::new(3, 0))]).unwrap();
    let prior = GridMarginal::delta(grid, Cell::new(0, 0)).unwrap();
    let h = HistogramFilter::new(prior, ContactSensor::perfect(0))
        .unwrap()
        .with_map(map.clone())
        .unwrap();
    let mut g: HistogramFilter = serde_json::from_str(&serde_json::to_string(&h).unwrap()).unwrap();
    assert_eq!(g.map(), &map);
    g.predict(&GridMove::commanded_by([4, 0])).unwrap();
    assert_eq!(g.marginal().at(Cell::new(2, 0)), 1.0);
}

/// Once seen from the MLMF under commanded motion (a cell off by 0.95 while the joint agreed):
/// two commanded moves against a column of obstacles, walls read at them.
#[test]
fn mlmf_commanded_moves_against_a_column() {
    let text = r#"{"version": 3, "grid": {"width": 4, "height": 2}, "map": {"boxes": [[1, 0, 1, 1]]},
        "motion": "commanded", "agent_prior": "uniform", "objects": [{"box": [0, 1, 0, 1]}],
        "sensor": {"radius": 1, "p_detect": 0.95, "p_false": 0.3},
        "steps": [{"move": [-2, -1], "contacts": [null], "walls": [1, 0, 1, 1]},
                  {"move": [1, -2], "contacts": [null]}]}"#;
    let s = Scenario::<2>::from_json(text).unwrap();
    let expected = Ok(Reference::new(&s));
    let expected = expected.map(|mut r: Reference<2>| {
        s.steps().iter().for_each(|st| r.step(st).unwrap());
        r
    });
    // By hand: the first move takes x = 0 to (0, 0) (prior 2/6) and x = 2, 3 to (2, 0) (4/6);
    // the walls [1, 0, 1, 1] there: (0, 0) touches x_min, x_max (the column) and y_min, not
    // y_max; (2, 0) touches x_min (the column) and y_min. The second move takes (2, 0) to
    // (3, 0) and leaves (0, 0), blocked by the column on x and the edge on y.
    let r = expected.as_ref().unwrap();
    let a = 2.0 / 6.0 * 0.95 * 0.05 * 0.95 * 0.3;
    let b = 4.0 / 6.0 * 0.95 * 0.7 * 0.95 * 0.3;
    assert!(
        (r.marginal(0)[0] - a / (a + b)).abs() < 1e-12,
        "{:?}",
        r.marginal(0)
    );
    assert!((r.marginal(0)[3] - b / (a + b)).abs() < 1e-12);
    let mut w = Worst::default();
    check_exact("mlmf", &s, &expected, &mut mlmf_on(&s), 1e-9, &mut w);
    check_exact("joint", &s, &expected, &mut joint_on(&s), 1e-9, &mut w);
}

// Golden version-3 files (`tests/data/golden-v3`), small enough to check by hand; their
// expected answers are the brute force's (`HAPTIC_BLESS=1` rewrites them from it).

fn golden_v3(name: &str) -> String {
    std::fs::read_to_string(crate::common::data(&format!("golden-v3/{name}.json"))).unwrap()
}

/// The brute force's answer for a golden file, as the format prints it (2D or 3D).
fn brute_force_output(text: &str) -> serde_json::Value {
    fn out<const D: usize>(s: &Scenario<D>) -> serde_json::Value
    where
        Dim<D>: FormatDim<D>,
    {
        let r = Reference::run(s).unwrap();
        let m = |k: usize| GridMarginal::from_weights(s.grid(), r.marginal(k)).unwrap();
        serde_json::json!({
            "agent": <Dim<D>>::array(&m(0)),
            "objects": (1..=s.num_objects()).map(|k| <Dim<D>>::array(&m(k))).collect::<Vec<_>>(),
            "log_evidence": r.log_evidence,
        })
    }
    match haptic::core::scenario::AnyScenario::from_json(text).unwrap() {
        haptic::core::scenario::AnyScenario::Two(s) => out(&s),
        haptic::core::scenario::AnyScenario::Three(s) => out(&s),
    }
}

const GOLDEN_V3: [&str; 4] = [
    "m01-spec",
    "m02-corridor",
    "m03-measured-object",
    "m04-3d-commanded",
];

#[test]
fn golden_v3_answers_are_the_brute_force() {
    for name in GOLDEN_V3 {
        let got = brute_force_output(&golden_v3(name));
        let path = crate::common::data(&format!("golden-v3/{name}.expected.json"));
        if std::env::var_os("HAPTIC_BLESS").is_some() {
            std::fs::write(&path, format!("{got}\n")).unwrap();
        }
        let want: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let d = max_diff(
            &crate::common::flat(&[got["agent"].clone()]),
            &crate::common::flat(&[want["agent"].clone()]),
        );
        assert!(d < 1e-12, "{name}: {d}");
        let e =
            (got["log_evidence"].as_f64().unwrap() - want["log_evidence"].as_f64().unwrap()).abs();
        assert!(e < 1e-12, "{name}: {e}");
    }
}

/// Hand checks. `m02`: a 5 x 1 corridor with a pillar at x = 3, uniform on the 4 free cells;
/// the measured move +1 rules out x = 2 (into the pillar) and x = 4 (off the grid), kept 1/2;
/// the perfect walls [false, true] then hold only at x = 2 (the pillar on its right), 1/2.
/// `m01` (the format's example): commanded 2 right, every row ends against the right wall or
/// the box; the reading "right touched, left not" and then "down touched, up not" after 3 down.
#[test]
fn golden_v3_by_hand() {
    let s = Scenario::<2>::from_json(&golden_v3("m02-corridor")).unwrap();
    let r = Reference::run(&s).unwrap();
    assert_eq!(r.marginal(0), vec![0.0, 0.0, 1.0, 0.0, 0.0]);
    assert!((r.log_evidence - 0.25f64.ln()).abs() < 1e-15);
    let mut h = histogram_on(&s);
    s.run(&mut h, |_, _| Ok(())).unwrap();
    assert_eq!(h.marginal().mass(), &[0.0, 0.0, 1.0, 0.0, 0.0]);
    assert!((h.log_evidence() - 0.25f64.ln()).abs() < 1e-15);
    // m01 (the format's example), 20 free cells of mass 1/20. Commanded [2, 0]: rows 0 and 3
    // end at x = 2, 3, 4 (one cell each) and 5 (three); rows 1 and 2, cut by the box, at x = 1
    // (two, against it) and x = 5 (two). The walls [false, true, -, -]: x_max is touched at
    // x = 5 and at x = 1 of rows 1, 2 (t = 0.98 * 0.95), not elsewhere (f = 0.98 * 0.02).
    // Commanded [0, -3]: every cell slides to y = 0 except x = 2, 3 of row 3, stopped at once
    // by the box. The walls [-, -, true, false]: y_min touched at y = 0 and under the box, y_max
    // touched at the top row and under the box (x = 2, 3 of row 0).
    let s = Scenario::<2>::from_json(&golden_v3("m01-spec")).unwrap();
    let r = Reference::run(&s).unwrap();
    let p = r.marginal(0);
    let (t, f) = (0.98 * 0.95, 0.98 * 0.02);
    let (free_above, box_above) = (0.95 * 0.98, 0.95 * 0.05);
    let cells = [
        ((1, 0), 4.0 * t * free_above),
        ((2, 0), f * box_above),
        ((3, 0), f * box_above),
        ((4, 0), 2.0 * f * free_above),
        ((5, 0), 10.0 * t * free_above),
        ((2, 3), f * box_above),
        ((3, 3), f * box_above),
    ];
    let z: f64 = cells.iter().map(|c| c.1).sum();
    for ((x, y), w) in cells {
        assert!((p[y * 6 + x] - w / z).abs() < 1e-12, "({x}, {y}): {p:?}");
    }
    assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    assert!((r.log_evidence - (z / 20.0).ln()).abs() < 1e-12);
}

#[test]
fn golden_v3_files_replay_on_every_backend_with_a_map() {
    for name in GOLDEN_V3 {
        let text = golden_v3(name);
        let want = brute_force_output(&text);
        let check = |what: &str, agent: serde_json::Value, ev: f64| {
            let d = max_diff(
                &crate::common::flat(&[agent]),
                &crate::common::flat(&[want["agent"].clone()]),
            );
            assert!(d < 1e-9, "{name} {what}: {d}");
            assert!(
                (ev - want["log_evidence"].as_f64().unwrap()).abs() < 1e-9,
                "{name} {what}"
            );
        };
        match haptic::core::scenario::AnyScenario::from_json(&text).unwrap() {
            haptic::core::scenario::AnyScenario::Two(s) => {
                let o = s.replay(&mut joint_on(&s), false).unwrap();
                check(
                    "joint",
                    serde_json::json!(o.last.agent),
                    o.last.log_evidence,
                );
                if s.is_deterministic() {
                    let o = s.replay(&mut mlmf_on(&s), false).unwrap();
                    check("mlmf", serde_json::json!(o.last.agent), o.last.log_evidence);
                }
                if s.num_objects() == 0 {
                    let o = s.replay(&mut histogram_on(&s), false).unwrap();
                    check(
                        "histogram",
                        serde_json::json!(o.last.agent),
                        o.last.log_evidence,
                    );
                    let o = s.replay(&mut pmf_on(&s), false).unwrap();
                    check("pmf", serde_json::json!(o.last.agent), o.last.log_evidence);
                }
            }
            haptic::core::scenario::AnyScenario::Three(s) => {
                let o = s.replay(&mut joint_on(&s), false).unwrap();
                check(
                    "joint",
                    serde_json::json!(o.last.agent),
                    o.last.log_evidence,
                );
            }
        }
    }
    let s = Scenario::<2>::from_json(&golden_v3("m05-contradiction")).unwrap();
    assert_eq!(Reference::run(&s).err(), Some(2));
}
