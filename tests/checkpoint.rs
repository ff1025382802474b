//! Checkpoints: every backend's state survives a JSON round trip bit for bit. A run saved after
//! step `k`, restored and continued gives exactly the marginals and evidence of the run that
//! was never interrupted; corrupt, truncated and mismatched states are errors, not panics.

use haptic::core::checkpoint::{from_json, to_json};
use haptic::core::replay::{ScenarioStep, wall_log_likelihood};
use haptic::core::scenario::{Scenario, Step};
use haptic::mlmf::{Correlation, MeasurementMemoryFilter, MlmfConfig};
use haptic::particle::{ParticleConfig, ParticleFilter, PoseFilter, Scheme};
use haptic::pmf::{Boundary, PmfConfig, PointMassFilter};
use haptic::prelude::*;
use proptest::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::common::{Gen, random_scenario, rng};

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// What a run shows after a step, as bits: the agent marginal, every object marginal, the log
/// evidence, and whether the step succeeded.
type Trace = Vec<(bool, Vec<u64>, Vec<Vec<u64>>, u64)>;

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn observe<const D: usize, F: SlamBelief<D>>(f: &F, ok: bool, trace: &mut Trace) {
    let objects = f.object_marginals().unwrap();
    trace.push((
        ok,
        bits(f.agent_marginal().mass()),
        objects.iter().map(|m| bits(m.mass())).collect(),
        f.log_evidence().to_bits(),
    ));
}

/// Runs `steps` through `f`, recording each step (a failed step leaves the filter as it was,
/// and the run goes on, so that the failure paths are compared too).
fn drive<const D: usize, F: SlamBelief<D>, T>(
    f: &mut F,
    steps: &[T],
    apply: &mut impl FnMut(&mut F, &T) -> Result<(), Error>,
    trace: &mut Trace,
) {
    for st in steps {
        let ok = apply(f, st).is_ok();
        observe(f, ok, trace);
    }
}

/// Runs `steps` once straight through and once saved to a JSON string after step `k`,
/// restored and continued; asserts that both runs show the same bits after every step, that
/// the restored filter serialises to the very state it was restored from, and that both end in
/// the same state.
fn check_split<const D: usize, F, T>(
    make: impl Fn() -> F,
    steps: &[T],
    k: usize,
    mut apply: impl FnMut(&mut F, &T) -> Result<(), Error>,
) -> Result<(), TestCaseError>
where
    F: SlamBelief<D> + Serialize + DeserializeOwned,
{
    let k = k.min(steps.len());
    let mut whole = make();
    let mut straight = Trace::new();
    drive(&mut whole, steps, &mut apply, &mut straight);

    let mut first = make();
    let mut split = Trace::new();
    drive(&mut first, &steps[..k], &mut apply, &mut split);
    let saved = to_json(&first).unwrap();
    drop(first);
    let mut second: F = from_json(&saved).unwrap();
    prop_assert_eq!(
        to_json(&second).unwrap(),
        saved.as_str(),
        "re-saved state differs"
    );
    drive(&mut second, &steps[k..], &mut apply, &mut split);

    prop_assert_eq!(split.len(), straight.len());
    for (i, (a, b)) in split.iter().zip(&straight).enumerate() {
        prop_assert!(
            a == b,
            "step {i} of {} (saved after {k}) differs",
            steps.len()
        );
    }
    prop_assert_eq!(to_json(&second).unwrap(), to_json(&whole).unwrap());
    Ok(())
}

/// One step of a scenario as every backend takes it, by the scenario's sensor.
fn scenario_step<const D: usize, F: ScenarioStep<D>>(
    s: &Scenario<D>,
) -> impl FnMut(&mut F, &Step<D>) -> Result<(), Error> {
    let sensor = s.sensor();
    move |f, st| f.apply_step(st, sensor)
}

fn joint<const D: usize>(s: &Scenario<D>, k: usize) -> Result<(), TestCaseError> {
    let make = || {
        JointHistogram::new(
            s.agent_prior().clone(),
            s.object_priors().to_vec(),
            s.sensor(),
        )
        .unwrap()
    };
    check_split(make, s.steps(), k, scenario_step(s))
}

fn histogram<const D: usize>(s: &Scenario<D>, k: usize) -> Result<(), TestCaseError> {
    let make = || HistogramFilter::new(s.agent_prior().clone(), s.sensor()).unwrap();
    check_split(make, s.steps(), k, scenario_step(s))
}

fn mlmf<const D: usize>(s: &Scenario<D>, k: usize, choice: u64) -> Result<(), TestCaseError> {
    let config = MlmfConfig {
        correlation: [
            Correlation::Auto,
            Correlation::Direct,
            Correlation::Sparse,
            Correlation::Fft,
        ][(choice % 4) as usize],
        max_branches: [1, 3, 256][(choice / 4 % 3) as usize],
        ..MlmfConfig::default()
    };
    let make = || {
        let (a, o) = (s.agent_prior().clone(), s.object_priors().to_vec());
        MeasurementMemoryFilter::with_config(a, o, s.sensor(), config).unwrap()
    };
    check_split(make, s.steps(), k, scenario_step(s))
}

fn pmf<const D: usize>(s: &Scenario<D>, k: usize, choice: u64) -> Result<(), TestCaseError> {
    let config = PmfConfig {
        sigma0: [0.0, 0.4][(choice % 2) as usize],
        boundary: [Boundary::Drop, Boundary::Clamp][(choice / 2 % 2) as usize],
        prune_below: [None, Some(1e-3)][(choice / 4 % 2) as usize],
        ..PmfConfig::default()
    };
    let frame = GridFrame::unit(s.grid());
    let make = || PointMassFilter::new(frame, s.agent_prior().clone(), config).unwrap();
    check_split(make, s.steps(), k, scenario_step(s))
}

fn particle<const D: usize>(s: &Scenario<D>, k: usize, seed: u64) -> Result<(), TestCaseError> {
    let frame = GridFrame::unit(s.grid());
    let config = ParticleConfig {
        particles: 200,
        motion_sigma: 0.3,
        scheme: [
            Scheme::Systematic,
            Scheme::Multinomial,
            Scheme::Stratified,
            Scheme::Residual,
        ][(seed % 4) as usize],
        regularise: seed % 8 >= 4,
        ess_fraction: 0.7,
        chunk: 64,
        ..ParticleConfig::default()
    }
    .bounded_by(frame);
    let make = || {
        let rng = ChaCha8Rng::seed_from_u64(seed);
        ParticleFilter::from_prior(frame, s.agent_prior().clone(), config, rng).unwrap()
    };
    let sensor = s.sensor();
    check_split(make, s.steps(), k, |f, st: &Step<D>| {
        f.predict(&Vector::<D>::from_fn(|a, _| st.motion.delta[a] as f64))?;
        f.update_log_likelihood(&wall_log_likelihood(sensor, frame, &st.reading.walls))
    })
}

/// SE(2) poses: a regularised pose filter with heading noise, moved in its body frame.
fn poses(s: &Scenario<2>, k: usize, seed: u64) -> Result<(), TestCaseError> {
    let frame = GridFrame::unit(s.grid());
    let config = ParticleConfig {
        particles: 150,
        motion_sigma: 0.2,
        heading_sigma: 0.1,
        regularise: true,
        ess_fraction: 0.9,
        ..ParticleConfig::default()
    };
    let make = || {
        let rng = ChaCha8Rng::seed_from_u64(seed);
        PoseFilter::from_prior_with_headings(frame, s.agent_prior().clone(), -0.5..0.5, config, rng)
            .unwrap()
    };
    let sensor = s.sensor();
    check_split(
        make,
        s.steps(),
        k,
        |f: &mut PoseFilter<ChaCha8Rng>, st: &Step<2>| {
            let d = st.motion.delta;
            f.predict(&Isometry2::new(Vector2::new(d[0] as f64, d[1] as f64), 0.1))?;
            let walls = wall_log_likelihood(sensor, frame, &st.reading.walls);
            f.update_log_likelihood(&|p: &Isometry2| walls(&Point2::from(p.translation.vector)))
        },
    )
}

/// `s` with a sensor whose false contacts have a tiny probability (`1e-320`).
fn faint<const D: usize>(s: Scenario<D>) -> Scenario<D> {
    let sensor = ContactSensor::new(s.sensor().radius(), 0.5, 1e-320).unwrap();
    let steps = s.steps().to_vec();
    Scenario::new(
        s.grid(),
        s.agent_prior().clone(),
        s.object_priors().to_vec(),
        sensor,
        steps,
    )
    .unwrap()
}

/// The faint sensors do put the MLMF in log space, and it resumes from there bit for bit.
#[test]
fn the_mlmf_saves_and_resumes_in_log_space() {
    let mut resumed = 0;
    for seed in 0..60 {
        let g = Gen {
            noise: false,
            ..gen_2d()
        };
        let s = faint(random_scenario::<2>(&mut rng(seed), g, 0.0));
        let (a, o) = (s.agent_prior().clone(), s.object_priors().to_vec());
        let mut f = MeasurementMemoryFilter::new(a, o, s.sensor()).unwrap();
        // The first step after which the saved state is in log space.
        let at = s.steps().iter().position(|st| {
            f.apply_step(st, s.sensor()).is_err()
                || to_json(&f).unwrap().contains("\"log_mode\":true")
        });
        if let Some(k) = at
            && to_json(&f).unwrap().contains("\"log_mode\":true")
        {
            mlmf(&s, k + 1, 0).unwrap();
            resumed += 1;
        }
    }
    assert!(resumed >= 5, "only {resumed} runs reached log space");
}

fn gen_2d() -> Gen {
    Gen {
        max_steps: 12,
        ..Gen::default()
    }
}

fn gen_3d() -> Gen {
    Gen {
        max_width: 3,
        max_height: 3,
        max_depth: 3,
        max_steps: 8,
        ..Gen::default()
    }
}

fn agent_only(g: Gen) -> Gen {
    Gen {
        max_objects: 0,
        max_width: 6,
        max_height: 5,
        ..g
    }
}

proptest! {
    #![proptest_config(config(48))]

    /// Joint histogram, 2D and 3D: saved after step k and continued, the same bits as one run.
    #[test]
    fn joint_resumes_bit_for_bit(seed in any::<u64>(), k in 0usize..14, flip in prop_oneof![Just(0.0), Just(0.15)]) {
        joint(&random_scenario::<2>(&mut rng(seed), gen_2d(), flip), k)?;
        joint(&random_scenario::<3>(&mut rng(seed), gen_3d(), flip), k)?;
    }

    /// Histogram filter, 2D and 3D.
    #[test]
    fn histogram_resumes_bit_for_bit(seed in any::<u64>(), k in 0usize..14, flip in prop_oneof![Just(0.0), Just(0.15)]) {
        histogram(&random_scenario::<2>(&mut rng(seed), agent_only(gen_2d()), flip), k)?;
        histogram(&random_scenario::<3>(&mut rng(seed), agent_only(gen_3d()), flip), k)?;
    }

    /// MLMF under motion noise (several branches, pruning) with every correlation, 2D and 3D.
    #[test]
    fn mlmf_resumes_bit_for_bit(seed in any::<u64>(), k in 0usize..14, choice in 0u64..12, flip in prop_oneof![Just(0.0), Just(0.15)]) {
        mlmf(&random_scenario::<2>(&mut rng(seed), gen_2d(), flip), k, choice)?;
        mlmf(&random_scenario::<3>(&mut rng(seed), gen_3d(), flip), k, choice)?;
    }

    /// MLMF with sensors so faint that its memories leave the normal range of `f64` (it then
    /// works in log space), noiseless moves, 2D.
    #[test]
    fn mlmf_resumes_bit_for_bit_under_faint_sensors(seed in any::<u64>(), k in 0usize..14, choice in 0u64..12) {
        let g = Gen { noise: false, ..gen_2d() };
        mlmf(&faint(random_scenario::<2>(&mut rng(seed), g, 0.0)), k, choice)?;
    }

    /// Point-mass filter with blur, clamping and pruning, 2D and 3D.
    #[test]
    fn pmf_resumes_bit_for_bit(seed in any::<u64>(), k in 0usize..14, choice in 0u64..8) {
        pmf(&random_scenario::<2>(&mut rng(seed), agent_only(gen_2d()), 0.1), k, choice)?;
        pmf(&random_scenario::<3>(&mut rng(seed), agent_only(gen_3d()), 0.1), k, choice)?;
    }

    /// Particle filters (points in 2D and 3D with every scheme, regularised or not; SE(2)
    /// poses): the generator's state is saved too, so the continued run draws the same numbers.
    #[test]
    fn particle_resumes_bit_for_bit(seed in any::<u64>(), k in 0usize..14) {
        let s2 = random_scenario::<2>(&mut rng(seed), agent_only(gen_2d()), 0.0);
        particle(&s2, k, seed)?;
        poses(&s2, k, seed)?;
        particle(&random_scenario::<3>(&mut rng(seed), agent_only(gen_3d()), 0.0), k, seed)?;
    }

    /// A 1D point-mass filter under random moves and likelihoods.
    #[test]
    fn pmf_1d_resumes_bit_for_bit(seed in any::<u64>(), k in 0usize..10, choice in 0u64..8) {
        let mut r = rng(seed);
        let grid = Grid1::new(r.random_range(1..40)).unwrap();
        let frame = GridFrame::new(grid, 0.25, Point::<1>::new(-1.0)).unwrap();
        let config = PmfConfig {
            sigma0: [0.0, 0.3][(choice % 2) as usize],
            k: [0.0, 0.05][(choice / 2 % 2) as usize],
            prune_below: [None, Some(1e-4)][(choice / 4 % 2) as usize],
            ..PmfConfig::default()
        };
        let steps: Vec<(f64, f64)> = (0..10)
            .map(|_| (r.random_range(-1.0..1.0), r.random_range(-2.0..2.0)))
            .collect();
        let make = || PointMassFilter::new(frame, GridMarginal::uniform(grid), config).unwrap();
        check_split(make, &steps, k, |f, &(v, c)| {
            f.predict(&Vector::<1>::new(v))?;
            f.update_log_likelihood(&|p: &Point<1>| -(p.x - c) * (p.x - c))
        })?;
    }
}

/// A 4 x 3 room, one object for the SLAM backends, a noisy move (two MLMF branches).
const ROOM: &str = r#"{"grid": {"width": 4, "height": 3}, "agent_prior": "uniform",
  "sensor": {"radius": 1, "p_detect": 0.9, "p_false": 0.1},
  "steps": [{"move": [1, 0], "walls": [false, null, true, null]},
            {"move": [0, 1], "noise": [[0, 0, 0], [0, 0.8, 0.2], [0, 0, 0]]},
            {"move": [1, 0], "walls": [null, true, null, null]}]}"#;

/// One small filter of each backend after a few steps, saved.
fn saved_states() -> Vec<(&'static str, String)> {
    let s = Scenario::<2>::from_json(ROOM).unwrap();
    let mut h = HistogramFilter::new(s.agent_prior().clone(), s.sensor()).unwrap();
    let u = s.agent_prior().clone();
    let mut j = JointHistogram::new(u.clone(), vec![u.clone()], s.sensor()).unwrap();
    let mut m = MeasurementMemoryFilter::new(u.clone(), vec![u], s.sensor()).unwrap();
    let frame = GridFrame::unit(s.grid());
    let mut p = PointMassFilter::new(frame, s.agent_prior().clone(), PmfConfig::default()).unwrap();
    let config = ParticleConfig {
        particles: 20,
        motion_sigma: 0.1,
        ..ParticleConfig::default()
    };
    let mut q = ParticleFilter::from_prior(
        frame,
        s.agent_prior().clone(),
        config,
        ChaCha8Rng::seed_from_u64(1),
    )
    .unwrap();
    for (i, st) in s.steps().iter().enumerate() {
        let contact = Reading {
            contacts: vec![Some(i == 1)],
            walls: st.reading.walls,
        };
        h.apply_step(st, s.sensor()).unwrap();
        j.predict(&st.motion)
            .and_then(|_| j.update(&contact))
            .unwrap();
        m.predict(&st.motion)
            .and_then(|_| m.update(&contact))
            .unwrap();
        p.apply_step(st, s.sensor()).unwrap();
        q.predict(&Vector2::new(
            st.motion.delta[0] as f64,
            st.motion.delta[1] as f64,
        ))
        .unwrap();
    }
    assert_eq!(m.num_branches(), 2);
    vec![
        ("histogram", to_json(&h).unwrap()),
        ("joint", to_json(&j).unwrap()),
        ("mlmf", to_json(&m).unwrap()),
        ("pmf", to_json(&p).unwrap()),
        ("particle", to_json(&q).unwrap()),
    ]
}

/// Tries to load `json` as every backend in 2D and 3D; returns which loads succeeded.
fn loads(json: &str) -> Vec<&'static str> {
    let mut ok = Vec::new();
    let mut t = |name, r: bool| {
        if r {
            ok.push(name)
        }
    };
    t("histogram", from_json::<HistogramFilter<2>>(json).is_ok());
    t("histogram3", from_json::<HistogramFilter<3>>(json).is_ok());
    t("joint", from_json::<JointHistogram<2>>(json).is_ok());
    t("joint3", from_json::<JointHistogram<3>>(json).is_ok());
    t(
        "mlmf",
        from_json::<MeasurementMemoryFilter<2>>(json).is_ok(),
    );
    t(
        "mlmf3",
        from_json::<MeasurementMemoryFilter<3>>(json).is_ok(),
    );
    t("pmf", from_json::<PointMassFilter<2>>(json).is_ok());
    t("pmf3", from_json::<PointMassFilter<3>>(json).is_ok());
    t(
        "particle",
        from_json::<ParticleFilter<Point2, ChaCha8Rng>>(json).is_ok(),
    );
    t(
        "particle3",
        from_json::<ParticleFilter<Point3, ChaCha8Rng, 3>>(json).is_ok(),
    );
    t("pose", from_json::<PoseFilter<ChaCha8Rng>>(json).is_ok());
    ok
}

#[test]
fn a_state_loads_only_as_its_own_backend_and_dimension() {
    for (name, json) in saved_states() {
        assert_eq!(loads(&json), vec![name], "{json}");
    }
}

#[test]
fn truncated_states_are_errors_not_panics() {
    for (name, json) in saved_states() {
        // Every prefix (stepping through long states): none loads, none panics.
        let step = (json.len() / 400).max(1);
        for end in (0..json.len()).step_by(step) {
            let cut = &json[..end];
            assert!(
                loads(cut).is_empty(),
                "{name}: prefix of {end} bytes loaded"
            );
            assert!(matches!(
                from_json::<HistogramFilter<2>>(cut),
                Err(Error::InvalidState { .. })
            ));
        }
    }
}

/// Edits one field of a saved state.
fn edit(json: &str, f: impl FnOnce(&mut serde_json::Value)) -> String {
    let mut v: serde_json::Value = serde_json::from_str(json).unwrap();
    f(&mut v);
    v.to_string()
}

#[test]
fn corrupt_states_are_errors_not_panics() {
    use serde_json::json;
    let states = saved_states();
    let get = |n: &str| states.iter().find(|s| s.0 == n).unwrap().1.clone();
    let h = get("histogram");
    let mass_len = serde_json::from_str::<serde_json::Value>(&h).unwrap()["mass"]
        .as_array()
        .unwrap()
        .len();
    let bad_histograms = [
        edit(&h, |v| v["version"] = json!(2)),
        edit(&h, |v| v["kind"] = json!("pmf")),
        edit(&h, |v| v["extra"] = json!(1)),
        edit(&h, |v| {
            v["mass"].as_array_mut().unwrap().pop().map(|_| ()).unwrap()
        }),
        edit(&h, |v| v["mass"][0] = json!("NaN")),
        edit(&h, |v| v["mass"][0] = json!(-0.5)),
        edit(&h, |v| v["mass"] = json!(vec![0.0; mass_len])),
        edit(&h, |v| v["log_evidence"] = json!("-inf")),
        edit(&h, |v| v["sensor"]["p_detect"] = json!(2.0)),
        edit(&h, |v| v["grid"]["width"] = json!(0)),
        edit(&h, |v| v["grid"]["depth"] = json!(2)),
    ];
    // The error names the field at fault, once.
    let e = from_json::<HistogramFilter<2>>(&bad_histograms[6])
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("invalid saved state: checkpoint: mass: sums to 0"),
        "{e}"
    );
    for bad in &bad_histograms {
        assert!(
            matches!(
                from_json::<HistogramFilter<2>>(bad),
                Err(Error::InvalidState { .. })
            ),
            "{bad}"
        );
    }
    let j = get("joint");
    for bad in [
        edit(&j, |v| v["objects"] = json!(2)),
        edit(&j, |v| v["objects"] = json!(usize::MAX)),
        edit(&j, |v| v["table"][0] = json!(5.0)),
    ] {
        assert!(from_json::<JointHistogram<2>>(&bad).is_err(), "{bad}");
    }
    let m = get("mlmf");
    for bad in [
        edit(&m, |v| v["branches"] = json!([])),
        edit(&m, |v| v["objects"] = json!(0)),
        edit(&m, |v| v["config"]["max_branches"] = json!(0)),
        edit(&m, |v| v["config"]["memory_budget"] = json!(1)),
        edit(&m, |v| v["branches"][0]["displacement"] = json!([1000, 0])),
        edit(&m, |v| v["branches"][0]["displacement"] = json!([0])),
        edit(&m, |v| v["branches"][0]["w_total"] = json!(0.0)),
        edit(&m, |v| {
            v["branches"][0]["objects"][0]["entries"] = json!([[1_000_000, 1, 0]])
        }),
        edit(&m, |v| {
            v["branches"][0]["objects"][0]["entries"] = json!([[0, 0, 0]])
        }),
        edit(&m, |v| v["branches"][0]["objects"][0]["hard"] = json!([0])),
        edit(&m, |v| {
            v["branches"][0]["objects"][0]["touched"] = json!([[0, 0.0, 0], [0, 0.0, 0]])
        }),
        edit(&m, |v| {
            v["branches"][0]["objects"][0]["z"][0] = json!("inf")
        }),
        edit(&m, |v| v["pruned"] = json!(-1.0)),
    ] {
        assert!(
            from_json::<MeasurementMemoryFilter<2>>(&bad).is_err(),
            "{bad}"
        );
    }
    let p = get("pmf");
    for bad in [
        edit(&p, |v| v["config"]["truncate"] = json!(0.0)),
        edit(&p, |v| v["config"]["boundary"] = json!("wrap")),
        edit(&p, |v| v["frame"]["cell_size"] = json!(-1.0)),
        edit(&p, |v| v["frame"]["origin"] = json!([0.0])),
    ] {
        assert!(from_json::<PointMassFilter<2>>(&bad).is_err(), "{bad}");
    }
    let q = get("particle");
    type Pf = ParticleFilter<Point2, ChaCha8Rng>;
    for bad in [
        edit(&q, |v| v["config"]["particles"] = json!(3)),
        edit(&q, |v| v["config"]["chunk"] = json!(0)),
        edit(&q, |v| v["particles"][0] = json!([0.5])),
        edit(&q, |v| v["particles"][0] = json!(["inf", 0.5])),
        edit(&q, |v| v["weights"][0] = json!(-1.0)),
        edit(&q, |v| v["weight_squares"] = json!(0.0)),
        edit(&q, |v| v["rng"]["seed"] = json!([1, 2])),
        edit(&q, |v| v["rng"] = json!(null)),
    ] {
        assert!(from_json::<Pf>(&bad).is_err(), "{bad}");
    }
    // A valid edit still loads: the tests above fail for the edit, not the harness.
    let ok = edit(&q, |v| v["resamplings"] = json!(41));
    assert_eq!(from_json::<Pf>(&ok).unwrap().resamplings(), 41);
}

#[test]
fn negative_infinite_log_weights_round_trip() {
    // A PMF whose mass is zero in most cells and a particle filter with zero weights: the
    // states hold no NaN, and load back with the same bits.
    let grid = Grid2::new(4, 1).unwrap();
    let frame = GridFrame::unit(grid);
    let mut q = ParticleFilter::from_prior(
        frame,
        GridMarginal::uniform(grid),
        ParticleConfig {
            particles: 8,
            ess_fraction: 0.0,
            ..ParticleConfig::default()
        },
        ChaCha8Rng::seed_from_u64(3),
    )
    .unwrap();
    q.update_log_likelihood(&|p: &Point2| if p.x < 2.0 { f64::NEG_INFINITY } else { 0.0 })
        .unwrap();
    assert!(q.weights().contains(&0.0));
    let back: ParticleFilter<Point2, ChaCha8Rng> = from_json(&to_json(&q).unwrap()).unwrap();
    assert_eq!(bits(back.weights()), bits(q.weights()));
    assert_eq!(
        back.log_weights()
            .iter()
            .filter(|w| **w == f64::NEG_INFINITY)
            .count(),
        q.log_weights()
            .iter()
            .filter(|w| **w == f64::NEG_INFINITY)
            .count()
    );
    assert_eq!(
        back.effective_sample_size().to_bits(),
        q.effective_sample_size().to_bits()
    );
}
