//! Extreme evidence: probabilities and likelihoods drawn down to the smallest subnormal, checked
//! against an independent reference that keeps every mass as a logarithm.
//!
//! A belief stored as `f64` probabilities holds masses below the normal range
//! (`f64::MIN_POSITIVE`, about `2.2e-308`) with fewer digits, or not at all: the grid backends
//! and the particle filter flush such normalised masses to zero. The claims checked here:
//!
//! - the grid backends agree with a log-space reference that flushes the same way after every
//!   normalisation (in marginals and log evidence, or in the step that leaves no hypothesis),
//!   so they are exact whenever that limit does not matter (where the flushing reference
//!   agrees with the exact one);
//! - the MLMF agrees with the exact reference on runs whose posterior never holds a positive
//!   mass below the normal range.
//!
//! Runs that put a mass within rounding of `f64::MIN_POSITIVE` (where flushing or not is a
//! matter of the last bit) are skipped.

use haptic::core::logspace::{log_add_exp, log_sum_exp};
use haptic::core::replay::ScenarioStep;
use haptic::core::scenario::{Scenario, Step};
use haptic::prelude::*;
use haptic_particle::{ParticleConfig, ParticleFilter};
use haptic_pmf::{PmfConfig, PointMassFilter};
use proptest::prelude::*;
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{Gen, Reference, random_scenario, rng};

/// The smallest positive `f64` (a subnormal).
const TINY: f64 = 5e-324;

/// `ln` of the smallest normal `f64`.
fn ln_min_normal() -> f64 {
    f64::MIN_POSITIVE.ln()
}

/// A probability drawn across the whole range of `f64`: exactly 0 or 1, the smallest
/// subnormal, the smallest normal, one minus a tiny amount, or `e^-u` for `u` up to the
/// logarithm of the smallest subnormal.
fn extreme_probability(r: &mut impl Rng) -> f64 {
    match r.random_range(0..10) {
        0 => 0.0,
        1 => 1.0,
        2 => TINY,
        3 => f64::MIN_POSITIVE,
        4 => 1.0 - f64::EPSILON,
        5 => f64::from_bits(r.random_range(1..1u64 << 52)), // any subnormal
        _ => (-r.random_range(0.0..=-TINY.ln())).exp(),
    }
}

/// The reference: masses over full states as logarithms, moved and weighed through the
/// brute-force reference's enumeration of transitions and sensor factors (the scenario format's
/// semantics written out by hand).
struct LogReference<const D: usize> {
    states: Reference<D>,
    /// `ln` of the normalised masses.
    lp: Vec<f64>,
    log_evidence: f64,
    /// Flush masses below the normal range after every normalisation.
    flush: bool,
    /// Whether some normalised mass was positive but below the normal range.
    below_normal: bool,
    /// Whether some normalised mass lay within rounding of `f64::MIN_POSITIVE`.
    borderline: bool,
}

impl<const D: usize> LogReference<D> {
    fn new(s: &Scenario<D>, flush: bool) -> Self {
        let states = Reference::new(s);
        let lp = (0..states.states())
            .map(|idx| {
                let st = states.components(idx);
                let mut l = s.agent_prior().mass()[st[0]].ln();
                for (k, &o) in st[1..].iter().enumerate() {
                    l += s.object_priors()[k].mass()[o].ln();
                }
                l
            })
            .collect();
        LogReference {
            states,
            lp,
            log_evidence: 0.0,
            flush,
            below_normal: false,
            borderline: false,
        }
    }

    fn normalise(&mut self, q: Vec<f64>) -> Result<(), ()> {
        let z = log_sum_exp(&q);
        if z == f64::NEG_INFINITY {
            return Err(());
        }
        let (lp, below, border) = flush_logs(&q, z, self.flush);
        self.lp = lp;
        self.below_normal |= below;
        self.borderline |= border;
        self.log_evidence += z;
        Ok(())
    }

    fn step(&mut self, step: &Step<D>) -> Result<(), ()> {
        let mut q = vec![f64::NEG_INFINITY; self.lp.len()];
        for (idx, &l) in self.lp.iter().enumerate() {
            if l > f64::NEG_INFINITY {
                self.states.for_each_transition(idx, &step.motion, |t, w| {
                    q[t] = log_add_exp(q[t], l + w.ln())
                });
            }
        }
        self.normalise(q)?;
        let mut q = self.lp.clone();
        for (idx, v) in q.iter_mut().enumerate() {
            self.states
                .for_each_factor(idx, &step.reading, |p| *v += p.ln());
        }
        self.normalise(q)
    }

    /// The marginal of component `k` (0: the agent, `k >= 1`: object `k - 1`).
    fn marginal(&self, k: usize) -> Vec<f64> {
        let n = self.states.marginal(0).len();
        let mut out = vec![f64::NEG_INFINITY; n];
        for (idx, &l) in self.lp.iter().enumerate() {
            let c = self.states.components(idx)[k];
            out[c] = log_add_exp(out[c], l);
        }
        out.into_iter().map(f64::exp).collect()
    }
}

/// The normalised logs `q - z`, flushed below the normal range if `flush`; and whether some
/// positive mass was below the normal range, or within rounding of its edge.
fn flush_logs(q: &[f64], z: f64, flush: bool) -> (Vec<f64>, bool, bool) {
    let edge = ln_min_normal();
    let (mut below, mut border) = (false, false);
    let lp = q
        .iter()
        .map(|&l| {
            let v = l - z;
            below |= v > f64::NEG_INFINITY && v < edge;
            border |= (v - edge).abs() < 1e-9;
            if flush && v < edge {
                f64::NEG_INFINITY
            } else {
                v
            }
        })
        .collect();
    (lp, below, border)
}

/// What a run ended with: the marginals (agent first) and the log evidence, or the step that
/// left no hypothesis.
#[derive(Debug)]
enum Outcome {
    Done(Vec<Vec<f64>>, f64),
    Contradiction(usize),
}

/// Marginals as close as `f64` allows: relative `1e-9` for masses in the normal range well
/// above the flush level, absolute `1e-290` below it.
fn close_marginal(a: &[f64], e: &[f64]) -> bool {
    a.len() == e.len()
        && a.iter()
            .zip(e)
            .all(|(&a, &e)| (a - e).abs() <= (1e-9 * e).max(1e-290))
}

fn close_evidence(a: f64, e: f64) -> bool {
    (a - e).abs() <= 1e-11 * e.abs().max(1.0)
}

fn agree(a: &Outcome, b: &Outcome) -> bool {
    agree_within(a, b, 0.0)
}

/// [`agree`], with an absolute tolerance `objects_abs` per cell of the object marginals, on top
/// of the relative one (the MLMF skips start cells of posterior weight below `1e-16 / N` when it
/// correlates them, an absolute error below `1e-16` in all, and its sparse and FFT correlations
/// have absolute rounding errors; the reference's own, relative, is about `|ln E|` ulps).
fn agree_within(a: &Outcome, b: &Outcome, objects_abs: f64) -> bool {
    match (a, b) {
        (Outcome::Done(ma, ea), Outcome::Done(mb, eb)) => {
            close_evidence(*ea, *eb)
                && ma.len() == mb.len()
                && ma.iter().zip(mb).enumerate().all(|(k, (x, y))| {
                    close_marginal(x, y)
                        || (k > 0
                            && x.len() == y.len()
                            && x.iter()
                                .zip(y)
                                .all(|(&a, &e)| (a - e).abs() <= (1e-9 * e).max(objects_abs)))
                })
        }
        (Outcome::Contradiction(x), Outcome::Contradiction(y)) => x == y,
        _ => false,
    }
}

/// A reference run: its outcome, whether some mass fell below the normal range, and whether
/// some mass lay within rounding of its edge.
struct RefRun {
    outcome: Outcome,
    below_normal: bool,
    borderline: bool,
}

fn run_reference<const D: usize>(s: &Scenario<D>, flush: bool) -> RefRun {
    let mut r = LogReference::new(s, flush);
    let mut outcome = None;
    for (k, st) in s.steps().iter().enumerate() {
        if r.step(st).is_err() {
            outcome = Some(Outcome::Contradiction(k));
            break;
        }
    }
    let outcome = outcome.unwrap_or_else(|| {
        let marginals = (0..=s.num_objects()).map(|k| r.marginal(k)).collect();
        Outcome::Done(marginals, r.log_evidence)
    });
    RefRun {
        outcome,
        below_normal: r.below_normal,
        borderline: r.borderline,
    }
}

/// Replays `s` through `backend` built as `haptic replay --backend backend` builds it.
fn replay_backend<const D: usize>(s: &Scenario<D>, backend: &str) -> Outcome {
    let (agent, objects, sensor) = (
        s.agent_prior().clone(),
        s.object_priors().to_vec(),
        s.sensor(),
    );
    match backend {
        "joint" => outcome(s, JointHistogram::new(agent, objects, sensor).unwrap()),
        "mlmf" => outcome(
            s,
            MeasurementMemoryFilter::new(agent, objects, sensor).unwrap(),
        ),
        "histogram" => outcome(s, HistogramFilter::new(agent, sensor).unwrap()),
        "pmf" => {
            let frame = GridFrame::unit(s.grid());
            outcome(
                s,
                PointMassFilter::new(frame, agent, PmfConfig::default()).unwrap(),
            )
        }
        other => panic!("no backend {other}"),
    }
}

/// Replays `s` through `f`: the marginals and evidence at the end, or the step that leaves no
/// hypothesis.
fn outcome<const D: usize, F: ScenarioStep<D> + SlamBelief<D>>(
    s: &Scenario<D>,
    mut f: F,
) -> Outcome {
    match s.run(&mut f, |_, _| Ok(())) {
        Ok(()) => {
            let mut marginals = vec![f.agent_marginal().mass().to_vec()];
            let objects = f.object_marginals().unwrap();
            marginals.extend(objects.iter().map(|o| o.mass().to_vec()));
            Outcome::Done(marginals, f.log_evidence())
        }
        Err(Error::AtStep { step, .. }) => Outcome::Contradiction(step),
        Err(e) => panic!("{e}"),
    }
}

/// A random scenario whose sensor probabilities are extreme (the readings were simulated with
/// an ordinary sensor, so some may now be very unlikely or impossible).
fn extreme_scenario<const D: usize>(seed: u64, g: Gen) -> Scenario<D> {
    let mut r = rng(seed);
    let s = random_scenario::<D>(&mut r, g, 0.0);
    let sensor = ContactSensor::new(
        s.sensor().radius(),
        extreme_probability(&mut r),
        extreme_probability(&mut r),
    )
    .unwrap();
    Scenario::new(
        s.grid(),
        s.agent_prior().clone(),
        s.object_priors().to_vec(),
        sensor,
        s.steps().to_vec(),
    )
    .unwrap()
}

/// `cases` per property, or `PROPTEST_CASES` when set (for a wider search by hand).
fn config(cases: u32) -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|c| c.parse().ok())
        .unwrap_or(cases);
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// Checks the grid backends against the flushing reference, and the MLMF against the exact
/// one on runs that never leave the normal range.
fn check_backends<const D: usize>(s: &Scenario<D>, backends: &[&str]) {
    let exact = run_reference(s, false);
    let flushed = run_reference(s, true);
    if exact.borderline || flushed.borderline {
        return; // flushing or not is a matter of the last bit
    }
    let noisy = s.steps().iter().any(|st| st.motion.noise.is_some());
    for backend in backends {
        let expected = if *backend == "mlmf" {
            if noisy || exact.below_normal {
                // Approximate under motion noise (a bounded set of noise paths); linear
                // memories below the normal range.
                continue;
            }
            &exact.outcome
        } else {
            &flushed.outcome
        };
        let got = replay_backend(s, backend);
        let objects_abs = if *backend == "mlmf" { 1e-15 } else { 0.0 };
        assert!(
            agree_within(&got, expected, objects_abs),
            "{backend}, sensor {:?}: got {got:?}, expected {expected:?}",
            s.sensor()
        );
    }
}

proptest! {
    #![proptest_config(config(160))]

    /// Agent-only scenarios (motion noise, walls) through the four deterministic backends.
    #[test]
    fn extreme_sensors_agent_only(seed in any::<u64>()) {
        let g = Gen { max_objects: 0, max_width: 6, max_height: 3, max_steps: 8, ..Gen::default() };
        let s = extreme_scenario::<2>(seed, g);
        check_backends(&s, &["joint", "histogram", "pmf", "mlmf"]);
    }

    /// Scenarios with objects (no motion noise: the MLMF is exact without it).
    #[test]
    fn extreme_sensors_with_objects(seed in any::<u64>()) {
        let g = Gen { max_objects: 2, max_width: 4, max_height: 3, max_steps: 6, noise: false, ..Gen::default() };
        let s = extreme_scenario::<2>(seed, g);
        check_backends(&s, &["joint", "mlmf"]);
    }

    /// 3D agent-only scenarios.
    #[test]
    fn extreme_sensors_in_3d(seed in any::<u64>()) {
        let g = Gen { max_objects: 1, max_width: 3, max_height: 3, max_depth: 2, max_steps: 5, noise: false, ..Gen::default() };
        let s = extreme_scenario::<3>(seed, g);
        if s.num_objects() == 0 {
            check_backends(&s, &["joint", "histogram", "pmf", "mlmf"]);
        } else {
            check_backends(&s, &["joint", "mlmf"]);
        }
    }

    /// Arbitrary per-cell likelihood vectors through the direct update APIs of the histogram,
    /// point-mass and particle filters (one unresampled particle per cell).
    #[test]
    fn extreme_likelihood_vectors(seed in any::<u64>()) {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        let n = r.random_range(1..=6usize);
        let grid = Grid2::new(n, 1).unwrap();
        let prior: Vec<f64> = (0..n).map(|_| r.random_range(0.0..1.0f64).max(1e-3)).collect();
        let prior = GridMarginal::from_weights(grid, prior).unwrap();
        let updates: Vec<Vec<f64>> = (0..r.random_range(1..=4))
            .map(|_| (0..n).map(|_| extreme_probability(&mut r)).collect())
            .collect();
        check_likelihood_vectors(&prior, &updates);
    }
}

/// Runs the likelihood updates `updates` from `prior` through every filter with a direct
/// update API, against the flushing log-space reference.
fn check_likelihood_vectors(prior: &GridMarginal<2>, updates: &[Vec<f64>]) {
    let mut lp: Vec<f64> = prior.mass().iter().map(|p| p.ln()).collect();
    let mut ev = 0.0;
    let mut expected = None;
    for (k, l) in updates.iter().enumerate() {
        let q: Vec<f64> = lp.iter().zip(l).map(|(a, b)| a + b.ln()).collect();
        let z = log_sum_exp(&q);
        if z == f64::NEG_INFINITY {
            expected = Some(Outcome::Contradiction(k));
            break;
        }
        ev += z;
        let (next, _, borderline) = flush_logs(&q, z, true);
        if borderline {
            return; // flushing or not is a matter of the last bit
        }
        lp = next;
    }
    let reference =
        expected.unwrap_or_else(|| Outcome::Done(vec![lp.iter().map(|v| v.exp()).collect()], ev));
    let grid = prior.grid();
    let n = grid.len();
    let outcome = |r: Vec<Result<(), Error>>, mass: Vec<f64>, ev: f64| match r
        .iter()
        .position(Result::is_err)
    {
        Some(k) => {
            assert!(
                matches!(r[k], Err(Error::ZeroEvidence { .. })),
                "{:?}",
                r[k]
            );
            Outcome::Contradiction(k)
        }
        None => Outcome::Done(vec![mass], ev),
    };
    // The histogram filter, linear and log-space entry points.
    for log in [false, true] {
        let mut h = HistogramFilter::new(prior.clone(), ContactSensor::perfect(0)).unwrap();
        let mut results = Vec::new();
        for l in updates {
            let r = if log {
                let logs: Vec<f64> = l.iter().map(|v| v.ln()).collect();
                h.update_log_likelihood(&|c: &Cell| logs[c.0[0]])
            } else {
                h.update_likelihoods(l)
            };
            let failed = r.is_err();
            results.push(r);
            if failed {
                break;
            }
        }
        let got = outcome(results, h.mass().to_vec(), h.log_evidence());
        assert!(
            agree(&got, &reference),
            "histogram (log {log}): {got:?} vs {reference:?}"
        );
    }
    // The point-mass filter.
    let frame = GridFrame::unit(grid);
    let mut p = PointMassFilter::new(frame, prior.clone(), PmfConfig::default()).unwrap();
    let mut results = Vec::new();
    for l in updates {
        let r = p.update_likelihoods(l);
        let failed = r.is_err();
        results.push(r);
        if failed {
            break;
        }
    }
    let got = outcome(results, p.marginal().mass().to_vec(), p.log_evidence());
    assert!(agree(&got, &reference), "pmf: {got:?} vs {reference:?}");
    // The particle filter: one particle per cell at its centre, weighted by the prior, never
    // resampled, so its weights are the posterior.
    for log in [false, true] {
        let particles: Vec<Point2> = (0..n).map(|i| Point2::new(i as f64 + 0.5, 0.5)).collect();
        let config = ParticleConfig {
            particles: n,
            motion_sigma: 0.0,
            ess_fraction: 0.0,
            chunk: 2,
            ..ParticleConfig::default()
        };
        let mut f =
            ParticleFilter::from_particles(frame, particles, config, ChaCha8Rng::seed_from_u64(0))
                .unwrap();
        let cell = |p: &Point2| p.x as usize;
        // Weighted by the prior: its evidence is exactly the mean prior mass, 1 / n.
        f.update_likelihood(|p: &Point2| prior.mass()[cell(p)])
            .unwrap();
        let offset = f.log_evidence();
        let mut results = Vec::new();
        for l in updates {
            let r = if log {
                f.update_log_likelihood(&|p: &Point2| l[cell(p)].ln())
            } else {
                f.update_likelihood(|p: &Point2| l[cell(p)])
            };
            let failed = r.is_err();
            results.push(r);
            if failed {
                break;
            }
        }
        let got = outcome(
            results,
            f.marginal().mass().to_vec(),
            f.log_evidence() - offset,
        );
        assert!(
            agree(&got, &reference),
            "particle (log {log}): {got:?} vs {reference:?}"
        );
    }
}

/// The case that once lost the evidence: a tiny mass times a tiny likelihood underflowed before
/// normalising, although its posterior was representable.
#[test]
fn a_tiny_mass_times_a_tiny_likelihood_keeps_its_posterior() {
    let prior = GridMarginal::uniform(Grid2::new(5, 1).unwrap());
    let e = |u: f64| (-u).exp();
    let updates = [
        vec![0.0, 0.0, 0.0, e(185.3), 1.0],
        vec![0.0, 0.0, 0.0, e(639.9), e(282.7)],
        vec![0.0, 0.0, 0.0, 1.0, 0.0],
    ];
    check_likelihood_vectors(&prior, &updates);
    // And the reference really does cover it (the flushed run agrees).
    let mut h = HistogramFilter::new(prior, ContactSensor::perfect(0)).unwrap();
    for l in &updates {
        h.update_likelihoods(l).unwrap();
    }
    let expected = (0.2f64).ln() - 185.3 - 639.9;
    assert!((h.log_evidence() - expected).abs() < 1e-9 * expected.abs());
}
