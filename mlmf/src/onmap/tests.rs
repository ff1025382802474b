//! The MLMF on known maps, under both motion models, against an independent brute-force joint
//! table (agent x objects) written here from the semantics: occupied cells hold neither the
//! agent nor an object; a measured move drops the hypotheses it takes outside or onto an
//! occupied cell; a commanded move stops each one where the map blocks it; walls are felt at
//! the obstacles.

use crate::{MeasurementMemoryFilter, MlmfConfig};
use haptic_core::{
    BayesFilter, Belief, Cell, ContactSensor, Error, Grid, GridMap, GridMarginal, GridMove,
    MotionModel, NoiseKernel, Reading, SlamBelief, Wall, WallReadings,
};

/// A small deterministic generator (SplitMix64).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The joint table over the agent's cell and each object's cell (agent fastest).
struct Joint<const D: usize> {
    map: GridMap<D>,
    sensor: ContactSensor,
    objects: usize,
    p: Vec<f64>,
    log_evidence: f64,
}

impl<const D: usize> Joint<D> {
    fn new(map: &GridMap<D>, agent: &[f64], objects: &[Vec<f64>], sensor: ContactSensor) -> Self {
        let n = map.grid().len();
        let free = |m: &[f64]| -> Vec<f64> {
            let mut m = m.to_vec();
            for (i, v) in m.iter_mut().enumerate() {
                if map.is_occupied(map.grid().cell_inside(i)) {
                    *v = 0.0;
                }
            }
            let s: f64 = m.iter().sum();
            m.iter().map(|v| v / s).collect()
        };
        let mut p = free(agent);
        for o in objects {
            let o = free(o);
            let mut q = vec![0.0; p.len() * n];
            for (j, &po) in o.iter().enumerate() {
                for (i, &pa) in p.iter().enumerate() {
                    q[i + p.len() * j] = pa * po;
                }
            }
            p = q;
        }
        Joint {
            map: map.clone(),
            sensor,
            objects: objects.len(),
            p,
            log_evidence: 0.0,
        }
    }

    fn n(&self) -> usize {
        self.map.grid().len()
    }

    fn normalise(&mut self) -> f64 {
        let z: f64 = self.p.iter().sum();
        self.p.iter_mut().for_each(|v| *v /= z);
        self.log_evidence += z.ln();
        z
    }

    /// Moves every entry's agent cell by `to` (`None`: dropped), weighted.
    fn push(&self, p: &[f64], to: impl Fn(Cell<D>) -> Option<Cell<D>>, w: f64, out: &mut [f64]) {
        let (g, n) = (self.map.grid(), self.n());
        for (i, &v) in p.iter().enumerate() {
            if v == 0.0 {
                continue;
            }
            let (a, rest) = (i % n, i / n);
            if let Some(t) = to(g.cell_inside(a)) {
                out[g.index_inside(t) + n * rest] += w * v;
            }
        }
    }

    fn predict(&mut self, mv: &GridMove<D>) {
        let map = self.map.clone();
        let step = |c: Cell<D>, d: [i64; D]| match mv.model {
            MotionModel::Measured => map.measured_destination(c, d),
            MotionModel::Commanded => Some(map.commanded_destination(c, d)),
        };
        let mut shifted = vec![0.0; self.p.len()];
        self.push(&self.p, |c| step(c, mv.delta), 1.0, &mut shifted);
        if let Some(k) = mv.noise {
            let mut out = vec![0.0; self.p.len()];
            for (o, w) in k.taps() {
                self.push(&shifted, |c| step(c, o), w, &mut out);
            }
            shifted = out;
        }
        self.p = shifted;
        assert!(self.normalise() > 0.0);
    }

    fn update(&mut self, r: &Reading<D>) {
        let (g, n) = (self.map.grid(), self.n());
        for (i, v) in self.p.iter_mut().enumerate() {
            let a = g.cell_inside(i % n);
            let mut l = self.sensor.wall_likelihood_on(&self.map, &r.walls, a);
            let mut rest = i / n;
            for y in &r.contacts {
                let o = g.cell_inside(rest % n);
                rest /= n;
                if let Some(y) = *y {
                    l *= self.sensor.likelihood(y, self.sensor.in_contact(a, o));
                }
            }
            *v *= l;
        }
        assert!(self.normalise() > 0.0);
    }

    fn agent(&self) -> Vec<f64> {
        let n = self.n();
        let mut m = vec![0.0; n];
        for (i, v) in self.p.iter().enumerate() {
            m[i % n] += v;
        }
        m
    }

    fn object(&self, k: usize) -> Vec<f64> {
        let n = self.n();
        let mut m = vec![0.0; n];
        for (i, v) in self.p.iter().enumerate() {
            m[(i / n / n.pow(k as u32)) % n] += v;
        }
        m
    }
}

fn random_cell<const D: usize>(g: Grid<D>, rng: &mut Rng) -> Cell<D> {
    Cell::at(std::array::from_fn(|k| rng.below(g.extent(k))))
}

/// A random map of 1 to 3 boxes that leaves some cell free.
fn random_map<const D: usize>(g: Grid<D>, rng: &mut Rng) -> GridMap<D> {
    loop {
        let boxes: Vec<(Cell<D>, Cell<D>)> = (0..1 + rng.below(3))
            .map(|_| {
                let lo = random_cell(g, rng);
                let hi = Cell::at(std::array::from_fn(|k| {
                    (lo.0[k] + rng.below(2)).min(g.extent(k) - 1)
                }));
                (lo, hi)
            })
            .collect();
        let map = GridMap::from_boxes(g, &boxes).unwrap();
        if map.occupied_count() + 4 <= g.len() {
            return map;
        }
    }
}

fn random_free<const D: usize>(map: &GridMap<D>, rng: &mut Rng) -> Cell<D> {
    loop {
        let c = random_cell(map.grid(), rng);
        if map.is_free(c) {
            return c;
        }
    }
}

fn assert_close(what: &str, a: &[f64], b: &[f64]) {
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!((x - y).abs() < 1e-9, "{what}: cell {i}: {x} vs {y}");
    }
}

fn check<const D: usize>(f: &MeasurementMemoryFilter<D>, j: &Joint<D>, what: &str) {
    assert_close(&format!("{what}: agent"), f.marginal().mass(), &j.agent());
    for k in 0..j.objects {
        let o = f.object_marginal(k).unwrap();
        assert_close(&format!("{what}: object {k}"), o.mass(), &j.object(k));
    }
    let (le, lj) = (f.log_evidence(), j.log_evidence);
    assert!((le - lj).abs() < 1e-9, "{what}: log evidence {le} vs {lj}");
}

/// One random scenario: a map, a true agent and objects on free cells, `steps` moves of
/// either model (each possible for the truth) with readings simulated from the truth, every
/// wall read; the filter is checked against the joint after every step.
fn scenario<const D: usize>(
    g: Grid<D>,
    seed: u64,
    steps: usize,
    noise: Option<NoiseKernel<D>>,
) -> MeasurementMemoryFilter<D> {
    let mut rng = Rng(seed);
    let map = random_map(g, &mut rng);
    let m = rng.below(3);
    let sensor = ContactSensor::new(rng.below(2), 0.85, 0.05).unwrap();
    let weights = |rng: &mut Rng| -> Vec<f64> { (0..g.len()).map(|_| 0.2 + rng.unit()).collect() };
    let agent = weights(&mut rng);
    let objects: Vec<Vec<f64>> = (0..m).map(|_| weights(&mut rng)).collect();
    let marginal = |w: &[f64]| GridMarginal::from_weights(g, w.to_vec()).unwrap();
    let config = MlmfConfig {
        max_branches: 1 << 20,
        ..MlmfConfig::default()
    };
    let mut f = MeasurementMemoryFilter::with_config(
        marginal(&agent),
        objects.iter().map(|o| marginal(o)).collect(),
        sensor,
        config,
    )
    .unwrap()
    .with_map(map.clone())
    .unwrap();
    let mut joint = Joint::new(&map, &agent, &objects, sensor);
    check(&f, &joint, "prior");
    let mut truth = random_free(&map, &mut rng);
    let true_objects: Vec<Cell<D>> = (0..m).map(|_| random_free(&map, &mut rng)).collect();
    for t in 0..steps {
        let delta: [i64; D] = std::array::from_fn(|_| rng.below(5) as i64 - 2);
        let commanded = rng.below(2) == 0;
        let mv = match (commanded, map.measured_destination(truth, delta)) {
            (false, Some(c)) => {
                truth = c;
                GridMove::by(delta)
            }
            _ => {
                truth = map.commanded_destination(truth, delta);
                GridMove::commanded_by(delta)
            }
        };
        let mv = match noise {
            // The truth takes the central tap.
            Some(k) if t % 3 == 1 => mv.with_noise(k),
            _ => mv,
        };
        f.predict(&mv).unwrap();
        joint.predict(&mv);
        check(&f, &joint, &format!("seed {seed}, step {t}, move {mv:?}"));
        let mut walls = WallReadings::NONE;
        for w in Wall::all(D) {
            let touching = map.touches(truth, w);
            let p = if touching { 0.85 } else { 0.05 };
            walls.set(w, Some(rng.unit() < p));
        }
        let contacts = true_objects
            .iter()
            .map(|&o| {
                Some(
                    rng.unit()
                        < if sensor.in_contact(truth, o) {
                            0.85
                        } else {
                            0.05
                        },
                )
            })
            .collect();
        let reading = Reading { contacts, walls };
        f.update(&reading).unwrap();
        joint.update(&reading);
        check(&f, &joint, &format!("seed {seed}, step {t}, reading"));
    }
    f
}

#[test]
fn random_2d_maps_match_the_joint_under_both_models() {
    let g = Grid::<2>::new(5, 4).unwrap();
    let mut most = 0;
    for seed in 0..40 {
        let f = scenario(g, seed, 8, None);
        most = most.max(f.num_branches());
        assert_eq!(f.num_paths(), 1);
    }
    // Commanded moves against the walls split the trajectories.
    assert!(most > 1);
}

#[test]
fn random_3d_maps_match_the_joint_under_both_models() {
    let g = Grid::<3>::new(3, 3, 3).unwrap();
    for seed in 100..120 {
        scenario(g, seed, 6, None);
    }
}

#[test]
fn noisy_moves_on_maps_match_the_joint_without_pruning() {
    let g = Grid::<2>::new(4, 4).unwrap();
    let k = NoiseKernel::new([[0.0, 0.1, 0.0], [0.1, 0.6, 0.1], [0.0, 0.1, 0.0]]).unwrap();
    for seed in 200..215 {
        scenario(g, seed, 5, Some(k));
    }
}

/// With an empty map, and moves that never meet a wall, a commanded move is a measured one:
/// the same bits as the filter without a map.
#[test]
fn an_empty_map_and_interior_moves_change_no_bit() {
    let g = Grid::<2>::new(12, 10).unwrap();
    let centre = GridMarginal::uniform_box(g, Cell::new(4, 4), Cell::new(7, 6)).unwrap();
    let u = GridMarginal::uniform(g);
    let sensor = ContactSensor::new(1, 0.9, 0.05).unwrap();
    let k = NoiseKernel::new([[0.05, 0.1, 0.0], [0.1, 0.6, 0.1], [0.0, 0.05, 0.0]]).unwrap();
    let make = || MeasurementMemoryFilter::new(centre.clone(), vec![u.clone(), u.clone()], sensor);
    let mut plain = make().unwrap();
    let mut measured = make().unwrap().with_map(GridMap::empty(g)).unwrap();
    let mut commanded = make().unwrap().with_map(GridMap::empty(g)).unwrap();
    let moves = [[1, 0], [-2, 1], [0, -1], [1, 1], [0, 0], [-1, -1]];
    for (t, d) in moves.iter().enumerate() {
        let mut mv = GridMove::by(*d);
        if t % 2 == 1 {
            mv = mv.with_noise(k);
        }
        plain.predict(&mv).unwrap();
        measured.predict(&mv).unwrap();
        commanded.predict(&mv.commanded()).unwrap();
        let mut walls = WallReadings::NONE;
        walls.set(Wall::X_MIN, Some(false));
        let r = Reading {
            contacts: vec![Some(t % 2 == 0), Some(false)],
            walls,
        };
        for f in [&mut plain, &mut measured, &mut commanded] {
            f.update(&r).unwrap();
        }
        for f in [&measured, &commanded] {
            assert_eq!(f.marginal().mass(), plain.marginal().mass(), "step {t}");
            assert_eq!(f.log_evidence().to_bits(), plain.log_evidence().to_bits());
            assert_eq!(
                f.object_marginals().unwrap(),
                plain.object_marginals().unwrap()
            );
            assert_eq!(f.num_branches(), plain.num_branches());
        }
    }
    assert!(plain.num_branches() > 1);
}

fn corridor() -> (GridMap<2>, MeasurementMemoryFilter<2>) {
    // A 6 x 3 room with a pillar at (3, 1); the agent at (2, 1), just left of it.
    let g = Grid::<2>::new(6, 3).unwrap();
    let map = GridMap::from_boxes(g, &[(Cell::new(3, 1), Cell::new(3, 1))]).unwrap();
    let agent = GridMarginal::uniform_box(g, Cell::new(2, 1), Cell::new(2, 1)).unwrap();
    let u = GridMarginal::uniform(g);
    let f = MeasurementMemoryFilter::new(agent, vec![u], ContactSensor::perfect(0))
        .unwrap()
        .with_map(map.clone())
        .unwrap();
    (map, f)
}

fn same(a: &MeasurementMemoryFilter<2>, b: &MeasurementMemoryFilter<2>) {
    assert_eq!(a.marginal(), b.marginal());
    assert_eq!(a.object_marginals().unwrap(), b.object_marginals().unwrap());
    assert_eq!(a.log_evidence().to_bits(), b.log_evidence().to_bits());
    assert_eq!(a.displacement(), b.displacement());
    assert_eq!(a.num_branches(), b.num_branches());
}

#[test]
fn contradictions_are_zero_evidence_and_change_nothing() {
    let (_, mut f) = corridor();
    // The object prior lost its mass on the pillar.
    assert_eq!(f.object_marginal(0).unwrap().at(Cell::new(3, 1)), 0.0);
    let before = f.clone();
    // Measured one cell right: onto the pillar.
    let e = f.predict(&GridMove::shift(1, 0)).unwrap_err();
    assert!(matches!(e, Error::ZeroEvidence { .. }), "{e}");
    same(&f, &before);
    // A perfect sensor says no wall on the right: the pillar is there.
    let mut walls = WallReadings::NONE;
    walls.set(Wall::X_MAX, Some(false));
    let e = f
        .update(&Reading {
            contacts: vec![None],
            walls,
        })
        .unwrap_err();
    assert!(matches!(e, Error::ZeroEvidence { .. }), "{e}");
    same(&f, &before);
    // Commanded right, the agent stays put against the pillar; it feels it.
    f.predict(&GridMove::commanded_by([2, 0])).unwrap();
    assert_eq!(f.marginal().at(Cell::new(2, 1)), 1.0);
    walls.set(Wall::X_MAX, Some(true));
    f.update(&Reading {
        contacts: vec![None],
        walls,
    })
    .unwrap();
    assert_eq!(f.log_evidence(), 0.0);
    // A map comes right after construction only, on the filter's grid.
    let (map, _) = corridor();
    assert!(matches!(
        f.clone().with_map(map),
        Err(Error::InvalidParameter { .. })
    ));
    let other = GridMap::empty(Grid::<2>::new(5, 3).unwrap());
    let (_, fresh) = corridor();
    assert!(matches!(
        fresh.with_map(other),
        Err(Error::GridMismatch { .. })
    ));
    // A prior with no free mass.
    let g = Grid::<2>::new(6, 3).unwrap();
    let on_pillar = GridMarginal::uniform_box(g, Cell::new(3, 1), Cell::new(3, 1)).unwrap();
    let f = MeasurementMemoryFilter::new(on_pillar, vec![], ContactSensor::perfect(0)).unwrap();
    assert!(f.with_map(corridor().0).is_err());
}

/// A commanded press against a wall collapses the agent's position onto it: one trajectory per
/// realised displacement, the evidence unchanged.
#[test]
fn a_press_against_a_wall_splits_by_the_realised_displacement() {
    let g = Grid::<2>::new(7, 5).unwrap();
    let u = GridMarginal::uniform(g);
    let mut f =
        MeasurementMemoryFilter::new(u.clone(), vec![u], ContactSensor::new(1, 0.9, 0.1).unwrap())
            .unwrap();
    f.predict(&GridMove::commanded_by([-9, 0])).unwrap();
    assert_eq!(f.num_branches(), 7);
    assert_eq!(f.num_paths(), 1);
    assert!(f.log_evidence().abs() < 1e-15);
    let x = f.marginal().axis_marginal(0);
    assert!((x[0] - 1.0).abs() < 1e-12);
    // A second press the same way realises nothing more: no further split.
    f.predict(&GridMove::commanded_by([-3, 0])).unwrap();
    assert_eq!(f.num_branches(), 7);
}

#[cfg(feature = "serde")]
#[test]
fn checkpoints_keep_the_map_and_the_trajectories() {
    let g = Grid::<2>::new(5, 4).unwrap();
    let f = scenario(g, 7, 6, None);
    let json = haptic_core::checkpoint::to_json(&f).unwrap();
    let back: MeasurementMemoryFilter<2> = haptic_core::checkpoint::from_json(&json).unwrap();
    assert_eq!(back.map().occupied_runs(), f.map().occupied_runs());
    assert_eq!(back.map().boxes(), f.map().boxes());
    assert_eq!(back.marginal(), f.marginal());
    assert_eq!(back.num_branches(), f.num_branches());
    assert_eq!(back.num_paths(), f.num_paths());
    // Trajectories of one path, then several paths: the paths come back, and so do the steps.
    let u = GridMarginal::uniform(g);
    let sensor = ContactSensor::new(1, 0.9, 0.1).unwrap();
    let mut f = MeasurementMemoryFilter::new(u.clone(), vec![u.clone()], sensor).unwrap();
    f.predict(&GridMove::commanded_by([-7, 0])).unwrap();
    let json = haptic_core::checkpoint::to_json(&f).unwrap();
    assert!(json.contains("\"paths\""));
    let k = NoiseKernel::new([[0.0, 0.1, 0.0], [0.1, 0.6, 0.1], [0.0, 0.1, 0.0]]).unwrap();
    f.predict(&GridMove::by([1, 0]).with_noise(k)).unwrap();
    let json = haptic_core::checkpoint::to_json(&f).unwrap();
    let mut back: MeasurementMemoryFilter<2> = haptic_core::checkpoint::from_json(&json).unwrap();
    assert_eq!(
        (back.num_branches(), back.num_paths()),
        (f.num_branches(), f.num_paths())
    );
    assert!(f.num_paths() > 1 && f.num_branches() > f.num_paths());
    for x in [&mut f, &mut back] {
        x.update(&Reading::contacts(vec![Some(true)])).unwrap();
    }
    assert_eq!(back.marginal(), f.marginal());
    assert_eq!(back.log_evidence().to_bits(), f.log_evidence().to_bits());
    // Without a map there is no map field: older checkpoints load as the bare room.
    let u = GridMarginal::uniform(g);
    let plain =
        MeasurementMemoryFilter::new(u.clone(), vec![u], ContactSensor::perfect(0)).unwrap();
    let json = haptic_core::checkpoint::to_json(&plain).unwrap();
    assert!(!json.contains("\"map\"") && !json.contains("\"paths\""));
    let back: MeasurementMemoryFilter<2> = haptic_core::checkpoint::from_json(&json).unwrap();
    assert!(back.map().is_empty());
}

/// The cost of a step on a 256 x 256 room, without a map and with one (32 boxes), under both
/// motion models: the cells visited per step (machine-independent) are asserted, a map
/// costing at most 1.5x the bare room under measured moves and a commanded move that meets
/// no box no more than a measured one; the time per step and the memory are printed (run
/// with `--ignored --nocapture`, in release: the commanded case holds about 2 GB).
#[test]
#[ignore]
fn cost_on_a_large_map() {
    let g = Grid::<2>::new(256, 256).unwrap();
    let mut rng = Rng(5);
    let boxes: Vec<(Cell<2>, Cell<2>)> = (0..32)
        .map(|_| {
            let lo = Cell::new(8 + rng.below(230), 8 + rng.below(230));
            (
                lo,
                Cell::new(lo.x() + 1 + rng.below(8), lo.y() + 1 + rng.below(8)),
            )
        })
        .collect();
    let map = GridMap::from_boxes(g, &boxes).unwrap();
    let u = GridMarginal::uniform(g);
    let start = GridMarginal::uniform_box(g, Cell::new(108, 108), Cell::new(122, 122)).unwrap();
    // A start along the left wall: commanded moves left press it there.
    let wall = GridMarginal::uniform_box(g, Cell::new(0, 100), Cell::new(3, 130)).unwrap();
    let sensor = ContactSensor::new(1, 0.9, 0.02).unwrap();
    let mut visited = Vec::new();
    for (name, prior, with_map, commanded) in [
        ("no map, measured", &start, false, false),
        ("map, measured", &start, true, false),
        ("map, commanded", &start, true, true),
        ("no map, commanded, start at the wall", &wall, false, true),
    ] {
        // A budget that keeps this test within a shared machine's memory.
        let config = MlmfConfig {
            memory_budget: 2 << 30,
            ..MlmfConfig::default()
        };
        let mut f =
            MeasurementMemoryFilter::with_config(prior.clone(), vec![u.clone(); 2], sensor, config)
                .unwrap();
        if with_map {
            f = f.with_map(map.clone()).unwrap();
        }
        let mut truth = if std::ptr::eq(prior, &wall) {
            Cell::new(2, 115)
        } else {
            Cell::new(115, 115)
        };
        while !map.is_free(truth) {
            truth = Cell::new(truth.x() + 1, truth.y());
        }
        let steps = 40;
        let t0 = std::time::Instant::now();
        let w0 = f.cells_visited();
        for t in 0..steps {
            let d = [[3, 0], [0, 2], [-2, 0], [0, -3]][t % 4];
            let mv = if commanded {
                truth = map.commanded_destination(truth, d);
                GridMove::commanded_by(d)
            } else {
                match map.measured_destination(truth, d) {
                    Some(c) => truth = c,
                    None => continue,
                }
                GridMove::by(d)
            };
            f.predict(&mv)
                .unwrap_or_else(|e| panic!("{name}: step {t}: {e}"));
            let mut walls = WallReadings::NONE;
            for w in Wall::all(2) {
                walls.set(w, Some(map.touches(truth, w)));
            }
            f.update(&Reading {
                contacts: vec![Some(false), Some(t % 7 == 0)],
                walls,
            })
            .unwrap();
            let _ = f.marginal();
        }
        let dt = t0.elapsed().as_secs_f64() * 1e3 / steps as f64;
        let per_step = (f.cells_visited() - w0) / steps as u64;
        println!(
            "{name}: {dt:.3} ms/step, {per_step} cells visited/step, {} branches, {} MB",
            f.num_branches(),
            f.memory_bytes() >> 20
        );
        visited.push(per_step as f64);
    }
    assert!(visited[1] <= 1.5 * visited[0], "{visited:?}");
    assert!(visited[3] <= visited[0], "{visited:?}");
}

/// Pruning counts noise paths, not the trajectories of a path: a path is kept or dropped with
/// all its trajectories.
#[test]
fn pruning_keeps_whole_noise_paths() {
    let g = Grid::<2>::new(6, 5).unwrap();
    let u = GridMarginal::uniform(g);
    let sensor = ContactSensor::new(1, 0.9, 0.1).unwrap();
    let config = MlmfConfig {
        max_branches: 3,
        ..MlmfConfig::default()
    };
    let mut f = MeasurementMemoryFilter::with_config(u.clone(), vec![u], sensor, config).unwrap();
    // Pressed left: 6 trajectories in one path, none pruned.
    f.predict(&GridMove::commanded_by([-7, 0])).unwrap();
    f.update(&Reading::contacts(vec![Some(false)])).unwrap();
    assert_eq!((f.num_branches(), f.num_paths()), (6, 1));
    assert_eq!(f.pruned_mass(), 0.0);
    let k = NoiseKernel::new([[0.0, 0.1, 0.0], [0.1, 0.6, 0.1], [0.0, 0.1, 0.0]]).unwrap();
    for mv in [GridMove::by([1, 0]), GridMove::commanded_by([0, 1])] {
        f.predict(&mv.with_noise(k)).unwrap();
        f.update(&Reading::contacts(vec![Some(true)])).unwrap();
        assert!(f.num_paths() <= 3);
        assert!(f.num_branches() > f.num_paths());
        let total: f64 = f.marginal().mass().iter().sum();
        assert!((total - 1.0).abs() < 1e-12);
    }
    assert!(f.pruned_mass() > 0.0);
}
