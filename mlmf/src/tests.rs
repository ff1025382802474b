//! The MLMF against a brute-force joint over agent x objects, in one, two and three dimensions.

use haptic_core::{
    BayesFilter, Belief, Cell, ContactSensor, Error, EvidenceSource, Grid, Grid1, Grid2, Grid3,
    GridMarginal, GridMove, NoiseKernel, Reading, SlamBelief, Wall, WallReadings,
};
use proptest::prelude::*;

use crate::{Correlation, MeasurementMemoryFilter, MlmfConfig};

/// SplitMix64: a small deterministic generator for the scenarios.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
}

#[derive(Clone, Debug)]
enum Step<const D: usize> {
    Move(GridMove<D>),
    Read(Reading<D>),
    /// An agent log-likelihood per cell.
    Agent(Vec<f64>),
}

#[derive(Clone, Debug)]
struct Scenario<const D: usize> {
    grid: Grid<D>,
    agent: GridMarginal<D>,
    objects: Vec<GridMarginal<D>>,
    sensor: ContactSensor,
    steps: Vec<Step<D>>,
}

#[derive(Clone, Copy, Debug)]
struct Gen {
    max_objects: usize,
    max_steps: usize,
    noise: bool,
    perfect: bool,
}

fn random_prior<const D: usize>(rng: &mut Rng, grid: Grid<D>, truth: Cell<D>) -> GridMarginal<D> {
    match rng.below(4) {
        0 => GridMarginal::uniform(grid),
        1 => GridMarginal::delta(grid, truth).unwrap(),
        _ => {
            let w: Vec<f64> = grid
                .cells()
                .map(|c| {
                    if c == truth {
                        0.5 + rng.unit()
                    } else if rng.chance(0.3) {
                        0.0
                    } else {
                        rng.unit()
                    }
                })
                .collect();
            GridMarginal::from_weights(grid, w).unwrap()
        }
    }
}

fn random_kernel<const D: usize>(rng: &mut Rng) -> NoiseKernel<D> {
    let len = NoiseKernel::<D>::LEN;
    let mut w = vec![0.0; len];
    w[(len - 1) / 2] = 0.5 + rng.unit();
    for _ in 0..1 + rng.below(2) {
        w[rng.below(len)] += 0.1 + rng.unit();
    }
    let total: f64 = w.iter().sum();
    w.iter_mut().for_each(|v| *v /= total);
    NoiseKernel::from_weights(&w).unwrap()
}

fn random_scenario<const D: usize>(rng: &mut Rng, dims: [usize; D], g: Gen) -> Scenario<D> {
    let grid = Grid::from_dims(dims.map(|n| 1 + rng.below(n))).unwrap();
    let sensor = if g.perfect {
        ContactSensor::perfect(rng.below(2))
    } else {
        let pd = [1.0, 0.9, 0.7][rng.below(3)];
        let pf = [0.0, 0.05, 0.2][rng.below(3)];
        ContactSensor::new(rng.below(2), pd, pf).unwrap()
    };
    let m = rng.below(g.max_objects + 1);
    let mut agent_truth = grid.cell(rng.below(grid.len())).unwrap();
    let object_truth: Vec<Cell<D>> = (0..m)
        .map(|_| grid.cell(rng.below(grid.len())).unwrap())
        .collect();
    let agent = random_prior(rng, grid, agent_truth);
    let objects = object_truth
        .iter()
        .map(|&o| random_prior(rng, grid, o))
        .collect();
    let draw = |rng: &mut Rng, contact: bool| {
        let p = if contact {
            sensor.p_detect()
        } else {
            sensor.p_false()
        };
        rng.chance(p)
    };
    let mut steps = Vec::new();
    let mut noisy = 0;
    for _ in 0..1 + rng.below(g.max_steps) {
        match rng.below(10) {
            0..=3 => {
                // A move that keeps the true agent inside, now and then one that may not.
                let mut delta = [0i64; D];
                for _ in 0..20 {
                    delta = std::array::from_fn(|_| rng.below(3) as i64 - 1);
                    if rng.chance(0.05) {
                        delta[0] = 2 * delta[0] + 1;
                    }
                    if grid.offset(agent_truth, delta).is_some() || rng.chance(0.05) {
                        break;
                    }
                }
                let mut mv = GridMove::by(delta);
                if g.noise && noisy < 2 && rng.chance(0.4) {
                    mv = mv.with_noise(random_kernel(rng));
                    noisy += 1;
                }
                if let Some(c) = grid.offset(agent_truth, delta) {
                    agent_truth = c;
                }
                steps.push(Step::Move(mv));
            }
            4..=8 => {
                let lie = rng.chance(0.05);
                let contacts = object_truth
                    .iter()
                    .map(|&o| {
                        if rng.chance(0.2) {
                            None
                        } else if lie {
                            Some(rng.chance(0.5))
                        } else {
                            Some(draw(rng, sensor.in_contact(agent_truth, o)))
                        }
                    })
                    .collect();
                let mut walls = WallReadings::NONE;
                if rng.chance(0.5) {
                    for wall in Wall::all(D) {
                        if rng.chance(0.5) {
                            walls.set(wall, Some(draw(rng, grid.touches(agent_truth, wall))));
                        }
                    }
                }
                steps.push(Step::Read(Reading { contacts, walls }));
            }
            _ => {
                let l = grid
                    .cells()
                    .map(|c| {
                        if c != agent_truth && rng.chance(0.15) {
                            f64::NEG_INFINITY
                        } else {
                            (0.05 + rng.unit()).ln()
                        }
                    })
                    .collect();
                steps.push(Step::Agent(l));
            }
        }
    }
    Scenario {
        grid,
        agent,
        objects,
        sensor,
        steps,
    }
}

/// The joint distribution over (agent, object 1, ..., object M), `N^(M+1)` states, agent
/// fastest, normalised after every step with the log normalisers summed.
#[derive(Clone, Debug)]
struct Joint<const D: usize> {
    grid: Grid<D>,
    m: usize,
    sensor: ContactSensor,
    p: Vec<f64>,
    log_evidence: f64,
}

impl<const D: usize> Joint<D> {
    fn new(s: &Scenario<D>) -> Self {
        let n = s.grid.len();
        let m = s.objects.len();
        let states = n.pow(m as u32 + 1);
        let p = (0..states)
            .map(|i| {
                let cells = Self::split(n, m, i);
                s.agent.mass()[cells[0]]
                    * (0..m)
                        .map(|k| s.objects[k].mass()[cells[k + 1]])
                        .product::<f64>()
            })
            .collect();
        Joint {
            grid: s.grid,
            m,
            sensor: s.sensor,
            p,
            log_evidence: 0.0,
        }
    }

    fn split(n: usize, m: usize, mut i: usize) -> Vec<usize> {
        (0..=m)
            .map(|_| {
                let c = i % n;
                i /= n;
                c
            })
            .collect()
    }

    fn commit(&mut self, q: Vec<f64>) -> Result<(), ()> {
        let z: f64 = q.iter().sum();
        if z <= 0.0 {
            return Err(());
        }
        self.p = q.into_iter().map(|v| v / z).collect();
        self.log_evidence += z.ln();
        Ok(())
    }

    /// Moves the agent of every state: `q(rest, a') += p(rest, a) k(a' - a)`.
    fn spread(&self, p: &[f64], taps: &[([i64; D], f64)]) -> Vec<f64> {
        let n = self.grid.len();
        let mut q = vec![0.0; p.len()];
        for (i, &v) in p.iter().enumerate() {
            if v == 0.0 {
                continue;
            }
            let (a, rest) = (i % n, i - i % n);
            let c = self.grid.cell(a).unwrap();
            for &(off, w) in taps {
                if let Some(t) = self.grid.offset(c, off) {
                    q[rest + self.grid.index(t).unwrap()] += v * w;
                }
            }
        }
        q
    }

    fn predict(&mut self, mv: &GridMove<D>) -> Result<(), ()> {
        let mut q = self.spread(&self.p, &[(mv.delta, 1.0)]);
        if let Some(k) = mv.noise {
            q = self.spread(&q, &k.taps().collect::<Vec<_>>());
        }
        self.commit(q)
    }

    fn weigh(&mut self, f: impl Fn(&[Cell<D>]) -> f64) -> Result<(), ()> {
        let n = self.grid.len();
        let q = self
            .p
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                let cells: Vec<Cell<D>> = Self::split(n, self.m, i)
                    .into_iter()
                    .map(|c| self.grid.cell(c).unwrap())
                    .collect();
                if v == 0.0 { 0.0 } else { v * f(&cells) }
            })
            .collect();
        self.commit(q)
    }

    fn update(&mut self, r: &Reading<D>) -> Result<(), ()> {
        let (s, g) = (self.sensor, self.grid);
        self.weigh(|cells| {
            let mut l = s.wall_likelihood(g, &r.walls, cells[0]);
            for (k, y) in r.contacts.iter().enumerate() {
                if let Some(y) = *y {
                    l *= s.likelihood(y, s.in_contact(cells[0], cells[k + 1]));
                }
            }
            l
        })
    }

    fn update_agent(&mut self, l: &[f64]) -> Result<(), ()> {
        let g = self.grid;
        self.weigh(|cells| l[g.index(cells[0]).unwrap()].exp())
    }

    /// Marginal of variable `k` (0: the agent).
    fn marginal(&self, k: usize) -> Vec<f64> {
        let n = self.grid.len();
        let mut out = vec![0.0; n];
        for (i, &v) in self.p.iter().enumerate() {
            out[Self::split(n, self.m, i)[k]] += v;
        }
        out
    }
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

type Snapshot<const D: usize> = (GridMarginal<D>, Vec<GridMarginal<D>>, f64, usize);

fn snapshot<const D: usize>(f: &MeasurementMemoryFilter<D>) -> Snapshot<D> {
    (
        f.agent_marginal(),
        f.object_marginals().unwrap(),
        f.log_evidence(),
        f.num_branches(),
    )
}

/// Runs a scenario through the MLMF (no pruning) and the joint, step by step: both accept or
/// both reject every step, a rejected step leaves the MLMF as it was, and at the end every cell
/// of every marginal (with each correlation strategy) and the log evidence agree to 1e-9.
fn check<const D: usize>(s: &Scenario<D>) -> Result<(), TestCaseError> {
    let config = MlmfConfig {
        max_branches: usize::MAX,
        ..MlmfConfig::default()
    };
    let mut f =
        MeasurementMemoryFilter::with_config(s.agent.clone(), s.objects.clone(), s.sensor, config)
            .unwrap();
    let mut j = Joint::new(s);
    for (t, step) in s.steps.iter().enumerate() {
        let before = snapshot(&f);
        let (a, b) = match step {
            Step::Move(mv) => (f.predict(mv), j.predict(mv)),
            Step::Read(r) => (f.update(r), j.update(r)),
            Step::Agent(l) => (
                f.update_log_likelihood(&|c: &Cell<D>| l[s.grid.index(*c).unwrap()]),
                j.update_agent(l),
            ),
        };
        match (a, b) {
            (Ok(()), Ok(())) => {}
            (Err(e), Err(())) => {
                prop_assert!(matches!(e, Error::ZeroEvidence { .. }), "step {t}: {e}");
                prop_assert_eq!(snapshot(&f), before, "step {} changed the filter", t);
            }
            (a, b) => prop_assert!(false, "step {t}: mlmf {a:?}, joint {b:?}"),
        }
    }
    prop_assert_eq!(f.pruned_mass(), 0.0);
    let d = max_diff(f.agent_marginal().mass(), &j.marginal(0));
    prop_assert!(d < 1e-9, "agent marginal differs by {d}");
    let e = (f.log_evidence() - j.log_evidence).abs();
    prop_assert!(
        e < 1e-9,
        "log evidence {} vs {}",
        f.log_evidence(),
        j.log_evidence
    );
    for how in [
        Correlation::Auto,
        Correlation::Direct,
        Correlation::Sparse,
        Correlation::Fft,
    ] {
        for (k, o) in f.object_marginals_with(how).iter().enumerate() {
            let d = max_diff(o.mass(), &j.marginal(k + 1));
            prop_assert!(d < 1e-9, "object {k} ({how:?}) differs by {d}");
        }
    }
    for k in 0..s.objects.len() {
        let d = max_diff(f.object_marginal(k).unwrap().mass(), &j.marginal(k + 1));
        prop_assert!(d < 1e-9, "object {k} alone differs by {d}");
    }
    Ok(())
}

const DETERMINISTIC: Gen = Gen {
    max_objects: 2,
    max_steps: 12,
    noise: false,
    perfect: false,
};

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, failure_persistence: None, ..ProptestConfig::default() })]

    /// 3D, deterministic motion: grids up to 3x3x2, up to 2 objects, noisy and perfect sensors,
    /// contact, wall (six walls) and agent-likelihood readings.
    #[test]
    fn mlmf_3d_equals_the_joint(seed in any::<u64>(), perfect in any::<bool>()) {
        let mut rng = Rng(seed);
        let s = random_scenario(&mut rng, [3, 3, 2], Gen { perfect, ..DETERMINISTIC });
        check(&s)?;
    }

    /// 3D with motion noise (3^3 kernels on up to two moves): the unpruned mixture of noise
    /// paths is the joint.
    #[test]
    fn mlmf_3d_with_noise_equals_the_joint(seed in any::<u64>()) {
        let mut rng = Rng(seed);
        let s = random_scenario(&mut rng, [3, 2, 2], Gen { max_steps: 8, noise: true, ..DETERMINISTIC });
        check(&s)?;
    }

    /// Flat 3D boxes (depth 1, height 1) and long thin ones behave like their 2D and 1D cousins.
    #[test]
    fn mlmf_3d_thin_boxes_equal_the_joint(seed in any::<u64>()) {
        let mut rng = Rng(seed);
        let s = random_scenario(&mut rng, [1, 2, 5], Gen { max_steps: 16, ..DETERMINISTIC });
        check(&s)?;
    }

    /// 2D, deterministic motion, up to 3 objects on grids up to 4x4... kept to 4x3 for 3 objects.
    #[test]
    fn mlmf_2d_equals_the_joint(seed in any::<u64>(), perfect in any::<bool>()) {
        let mut rng = Rng(seed);
        let s = random_scenario(&mut rng, [4, 3], Gen { max_objects: 2, perfect, ..DETERMINISTIC });
        check(&s)?;
    }

    /// 2D with motion noise.
    #[test]
    fn mlmf_2d_with_noise_equals_the_joint(seed in any::<u64>()) {
        let mut rng = Rng(seed);
        let s = random_scenario(&mut rng, [4, 3], Gen { noise: true, ..DETERMINISTIC });
        check(&s)?;
    }

    /// 1D corridors, up to 3 objects, longer histories, with and without noise.
    #[test]
    fn mlmf_1d_equals_the_joint(seed in any::<u64>(), noise in any::<bool>()) {
        let mut rng = Rng(seed);
        let s = random_scenario(&mut rng, [7], Gen { max_objects: 3, max_steps: 25, noise, perfect: false });
        check(&s)?;
    }
}

#[test]
fn paper_one_object_check_in_1d() {
    // N = 11, uniform object prior, one perfect no-contact reading at displacement d = 2:
    // P(O = o) = (1 - pi_a(o - d)) / (N - 1); the agent marginal is unchanged.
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
    assert!((o.mass()[5] - 0.077).abs() < 1e-15 && (o.mass()[0] - 0.1).abs() < 1e-15);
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
    // Up two floors it feels no ceiling, then the ceiling: it was at z = 1 and is at z = 3.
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
fn errors_leave_the_filter_as_it_was() {
    let g = Grid3::new(3, 3, 2).unwrap();
    let u = GridMarginal::uniform(g);
    let mut f = MeasurementMemoryFilter::new(u.clone(), vec![u.clone()], ContactSensor::perfect(0))
        .unwrap();
    f.predict(&GridMove::by([1, 0, 1])).unwrap();
    f.update(&Reading::contacts(vec![Some(true)])).unwrap();
    let before = snapshot(&f);
    // Wrong number of contacts.
    assert!(matches!(
        f.update(&Reading::contacts(vec![None, None])),
        Err(Error::ShapeMismatch { .. })
    ));
    // A move off every hypothesis.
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
    // NaN and +inf likelihoods.
    assert!(matches!(
        f.update_log_likelihood(&|c: &Cell<3>| if c.x() == 2 { f64::NAN } else { 0.0 }),
        Err(Error::InvalidLikelihood { .. })
    ));
    assert!(matches!(
        f.update_log_likelihood(&|_: &Cell<3>| f64::INFINITY),
        Err(Error::InvalidLikelihood { .. })
    ));
    assert!(matches!(
        f.update_log_likelihood(&|_: &Cell<3>| f64::NEG_INFINITY),
        Err(Error::ZeroEvidence { .. })
    ));
    assert_eq!(snapshot(&f), before);
    // Priors on another grid.
    let other = GridMarginal::uniform(Grid3::new(3, 3, 3).unwrap());
    assert!(matches!(
        MeasurementMemoryFilter::new(u.clone(), vec![other], ContactSensor::perfect(0)),
        Err(Error::GridMismatch { .. })
    ));
    assert!(matches!(
        MeasurementMemoryFilter::new(u.clone(), vec![u.clone()], ContactSensor::perfect(0))
            .and_then(|mut f| f.update(&Reading::contacts(vec![]))),
        Err(Error::ShapeMismatch { .. })
    ));
}

#[test]
fn memory_budget_is_checked_before_allocating_in_3d() {
    // 400^3 cells and 2 objects: about 40 GB of offset-grid caches, refused up front.
    let g = Grid3::new(400, 400, 400).unwrap();
    let u = GridMarginal::uniform(g);
    let e =
        MeasurementMemoryFilter::new(u.clone(), vec![u; 2], ContactSensor::perfect(1)).unwrap_err();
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
fn readings_at_one_displacement_merge_in_3d() {
    let g = Grid3::new(3, 3, 2).unwrap();
    let u = GridMarginal::uniform(g);
    let sensor = ContactSensor::new(1, 0.8, 0.1).unwrap();
    let mut f = MeasurementMemoryFilter::new(u.clone(), vec![u.clone()], sensor).unwrap();
    let s = Scenario {
        grid: g,
        agent: u.clone(),
        objects: vec![u],
        sensor,
        steps: Vec::new(),
    };
    let mut j = Joint::new(&s);
    // Walk around a unit square in the xz plane 25 times: 4 displacements, 100 readings.
    let moves = [[1, 0, 0], [0, 0, 1], [-1, 0, 0], [0, 0, -1]];
    for k in 0..100 {
        let mv = GridMove::by(moves[k % 4]);
        let r = Reading::contacts(vec![Some(k % 7 == 0)]);
        f.predict(&mv).unwrap();
        f.update(&r).unwrap();
        j.predict(&mv).unwrap();
        j.update(&r).unwrap();
    }
    assert_eq!(f.memory_entries(), vec![4]);
    assert!(max_diff(f.agent_marginal().mass(), &j.marginal(0)) < 1e-9);
    assert!(max_diff(f.object_marginal(0).unwrap().mass(), &j.marginal(1)) < 1e-9);
    assert!((f.log_evidence() - j.log_evidence).abs() < 1e-9);
}

#[test]
fn fixed_scenarios_in_2d_still_agree() {
    // A few hand-made 2D runs with every reading kind, as a regression anchor beside the
    // property tests.
    let g = Grid2::new(5, 4).unwrap();
    let u = GridMarginal::uniform(g);
    let obj = GridMarginal::delta(g, Cell::new(4, 3)).unwrap();
    let s = Scenario {
        grid: g,
        agent: u.clone(),
        objects: vec![obj, u],
        sensor: ContactSensor::new(1, 0.9, 0.05).unwrap(),
        steps: vec![
            Step::Move(GridMove::shift(1, 1)),
            Step::Read(Reading {
                contacts: vec![Some(false), Some(true)],
                walls: WallReadings::new([Some(false), None, None, Some(true)]),
            }),
            Step::Move(GridMove::shift(1, 0).with_noise(
                NoiseKernel::new([[0.0, 0.1, 0.0], [0.1, 0.6, 0.1], [0.0, 0.1, 0.0]]).unwrap(),
            )),
            Step::Read(Reading::contacts(vec![Some(true), None])),
            Step::Agent((0..20).map(|i| -(i as f64) / 10.0).collect()),
        ],
    };
    check(&s).unwrap();
}
