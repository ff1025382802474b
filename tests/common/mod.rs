//! Shared test helpers: an independent brute-force joint filter written straight from the
//! scenario format's text, a random scenario generator that simulates a true run, and
//! comparison helpers.

use haptic::core::scenario::{Scenario, Step};
use haptic::prelude::*;
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A seeded RNG for tests.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// The brute-force reference: a map from full states to mass, updated by enumerating every
/// state and every transition, exactly as the scenario format (`docs/scenario-format.md`) words
/// it, in any dimension.
/// State layout: the agent is the slowest digit (unlike `JointHistogram`, which keeps it
/// fastest); cells are decoded by hand (x fastest), not through `Grid`.
///
/// Version 3 (known maps, commanded motion) is written from the format's text as well: the
/// occupied cells come from the map's boxes (filled in here, cell by cell), and the motion and
/// wall rules below are this file's own, not the library's per-cell rules.
pub struct Reference<const D: usize> {
    dims: [usize; D],
    sensor: ContactSensor,
    m: usize,
    /// One flag per cell (x fastest); all false without a map.
    occupied: Vec<bool>,
    p: Vec<f64>,
    pub log_evidence: f64,
}

impl<const D: usize> Reference<D> {
    pub fn new(s: &Scenario<D>) -> Self {
        let boxes = box_corners(s.map().boxes());
        Self::from_parts(
            s.grid().dims(),
            s.agent_prior().mass(),
            &s.object_priors()
                .iter()
                .map(|p| p.mass().to_vec())
                .collect::<Vec<_>>(),
            s.sensor(),
            &boxes,
        )
        .expect("the scenario's priors have mass on free cells")
    }

    /// The reference from raw parts: per-cell prior weights (not necessarily normalised, nor
    /// restricted to the free cells), the sensor, and the map's inclusive boxes `(lo, hi)`.
    /// The priors lose their mass on occupied cells and the joint is renormalised, which is
    /// not evidence; `None` when no joint state is left.
    pub fn from_parts(
        dims: [usize; D],
        agent: &[f64],
        objects: &[Vec<f64>],
        sensor: ContactSensor,
        boxes: &[([i64; D], [i64; D])],
    ) -> Option<Self> {
        let n: usize = dims.iter().product();
        let m = objects.len();
        let mut occupied = vec![false; n];
        let mut r = Reference {
            dims,
            sensor,
            m,
            occupied: Vec::new(),
            p: Vec::new(),
            log_evidence: 0.0,
        };
        for (lo, hi) in boxes {
            for (i, o) in occupied.iter_mut().enumerate() {
                let c = r.coords(i);
                if (0..D).all(|k| lo[k] <= c[k] && c[k] <= hi[k]) {
                    *o = true;
                }
            }
        }
        let total = n.pow(m as u32 + 1);
        let mut p = vec![0.0; total];
        for (idx, v) in p.iter_mut().enumerate() {
            let st = Self::decode(n, m, idx);
            if st.iter().any(|&c| occupied[c]) {
                continue;
            }
            let mut w = agent[st[0]];
            for k in 0..m {
                w *= objects[k][st[k + 1]];
            }
            *v = w;
        }
        if occupied.iter().any(|&o| o) {
            // The map is prior knowledge: renormalise without evidence.
            let z: f64 = p.iter().sum();
            if z <= 0.0 {
                return None;
            }
            p.iter_mut().for_each(|v| *v /= z);
        } else if !p.iter().any(|&v| v > 0.0) {
            return None;
        }
        r.occupied = occupied;
        r.p = p;
        Some(r)
    }

    /// Whether coordinates are on the grid and free.
    pub fn is_free(&self, c: [i64; D]) -> bool {
        self.index(c).is_some_and(|i| !self.occupied[i])
    }

    /// Whether the agent at `c` touches the direction `max` along `axis`: the neighbour that
    /// way is outside the grid or occupied.
    pub fn touches(&self, c: [i64; D], axis: usize, max: bool) -> bool {
        let mut n = c;
        n[axis] += if max { 1 } else { -1 };
        !self.is_free(n)
    }

    /// Where a displacement takes an agent at `c` under `model`: measured, `c + delta` if that
    /// is free (else `None`); commanded, unit steps along x, then y, then z, a blocked unit
    /// step not taken and ending that axis's steps.
    pub fn destination(
        &self,
        c: [i64; D],
        delta: [i64; D],
        model: MotionModel,
    ) -> Option<[i64; D]> {
        match model {
            MotionModel::Measured => {
                let t: [i64; D] = std::array::from_fn(|k| c[k] + delta[k]);
                self.is_free(t).then_some(t)
            }
            MotionModel::Commanded => {
                let mut at = c;
                for k in 0..D {
                    for _ in 0..delta[k].unsigned_abs() {
                        let mut next = at;
                        next[k] += delta[k].signum();
                        if !self.is_free(next) {
                            break;
                        }
                        at = next;
                    }
                }
                Some(at)
            }
        }
    }

    fn decode(n: usize, m: usize, mut idx: usize) -> Vec<usize> {
        let mut st = vec![0; m + 1];
        for k in (0..=m).rev() {
            st[k] = idx % n;
            idx /= n;
        }
        st
    }

    fn encode(n: usize, st: &[usize]) -> usize {
        st.iter().fold(0, |acc, &d| acc * n + d)
    }

    /// Coordinates of a cell index, x fastest.
    fn coords(&self, mut i: usize) -> [i64; D] {
        let mut c = [0i64; D];
        for (ck, &n) in c.iter_mut().zip(&self.dims) {
            *ck = (i % n) as i64;
            i /= n;
        }
        c
    }

    /// The index of coordinates, or `None` off the grid.
    fn index(&self, c: [i64; D]) -> Option<usize> {
        let mut i = 0usize;
        for k in (0..D).rev() {
            if c[k] < 0 || c[k] >= self.dims[k] as i64 {
                return None;
            }
            i = i * self.dims[k] + c[k] as usize;
        }
        Some(i)
    }

    fn normalise(&mut self, q: Vec<f64>) -> Result<(), ()> {
        let z: f64 = q.iter().sum();
        if z <= 0.0 {
            return Err(());
        }
        self.p = q.into_iter().map(|v| v / z).collect();
        self.log_evidence += z.ln();
        Ok(())
    }

    /// The noise kernel as (offset, weight) pairs, enumerated from the flat weights.
    fn kernel(mv: &GridMove<D>) -> Vec<([i64; D], f64)> {
        match &mv.noise {
            None => vec![([0; D], 1.0)],
            Some(k) => k.taps().collect(),
        }
    }

    /// Every transition of state `idx` under the move `mv`: `f(target, weight)`, with the
    /// weight of each noise tap whose destination is possible (none if the whole-cell move is
    /// not); each tap's offset follows the move's model from the shifted cell.
    pub fn for_each_transition(&self, idx: usize, mv: &GridMove<D>, mut f: impl FnMut(usize, f64)) {
        let n: usize = self.dims.iter().product();
        let mut st = Self::decode(n, self.m, idx);
        let a = self.coords(st[0]);
        let Some(shifted) = self.destination(a, mv.delta, mv.model) else {
            return;
        };
        for (off, k) in Self::kernel(mv) {
            match self.destination(shifted, off, mv.model) {
                Some(t) if k != 0.0 => {
                    st[0] = self.index(t).expect("a destination on the grid");
                    f(Self::encode(n, &st), k);
                }
                _ => {}
            }
        }
    }

    /// Every sensor probability of the reading `r` at state `idx`: `f(P(reading | state))`
    /// for each wall and object read.
    pub fn for_each_factor(&self, idx: usize, r: &Reading<D>, mut f: impl FnMut(f64)) {
        let n: usize = self.dims.iter().product();
        let st = Self::decode(n, self.m, idx);
        let a = self.coords(st[0]);
        for (axis, walls) in r.walls.0.iter().enumerate().take(D) {
            let touching = [self.touches(a, axis, false), self.touches(a, axis, true)];
            for (reading, t) in walls.iter().zip(touching) {
                if let Some(y) = reading {
                    f(self.sensor.likelihood(*y, t));
                }
            }
        }
        for (k, reading) in r.contacts.iter().enumerate() {
            if let Some(y) = reading {
                let o = self.coords(st[k + 1]);
                let dist = (0..D).map(|d| a[d].abs_diff(o[d])).max().unwrap_or(0);
                let contact = dist <= self.sensor.radius() as u64;
                f(self.sensor.likelihood(*y, contact));
            }
        }
    }

    /// The number of full states (agent and objects).
    pub fn states(&self) -> usize {
        self.p.len()
    }

    /// The state index of each component's cell: agent first, then the objects.
    pub fn components(&self, idx: usize) -> Vec<usize> {
        let n: usize = self.dims.iter().product();
        Self::decode(n, self.m, idx)
    }

    /// One step; `Err(())` when the evidence leaves no hypothesis.
    pub fn step(&mut self, step: &Step<D>) -> Result<(), ()> {
        let mut q = vec![0.0; self.p.len()];
        for (idx, &mass) in self.p.iter().enumerate() {
            if mass != 0.0 {
                self.for_each_transition(idx, &step.motion, |t, k| q[t] += mass * k);
            }
        }
        self.normalise(q)?;
        let mut q = self.p.clone();
        for (idx, v) in q.iter_mut().enumerate() {
            self.for_each_factor(idx, &step.reading, |l| *v *= l);
        }
        self.normalise(q)
    }

    /// Marginal of component `k` (0: agent, k >= 1: object k - 1).
    pub fn marginal(&self, k: usize) -> Vec<f64> {
        let n: usize = self.dims.iter().product();
        let mut out = vec![0.0; n];
        for (idx, &v) in self.p.iter().enumerate() {
            out[Self::decode(n, self.m, idx)[k]] += v;
        }
        out
    }

    /// Runs a whole scenario; `Err(k)` if step `k` leaves no hypothesis.
    pub fn run(s: &Scenario<D>) -> Result<Self, usize> {
        let mut r = Reference::new(s);
        for (k, st) in s.steps().iter().enumerate() {
            r.step(st).map_err(|_| k)?;
        }
        Ok(r)
    }
}

/// Options for [`random_scenario`].
#[derive(Clone, Copy, Debug)]
pub struct Gen {
    pub max_width: usize,
    pub max_height: usize,
    /// The largest depth of a 3D grid (unused in 2D).
    pub max_depth: usize,
    pub max_objects: usize,
    pub max_steps: usize,
    pub noise: bool,
    pub perfect_sensor: bool,
}

impl Default for Gen {
    fn default() -> Self {
        Gen {
            max_width: 5,
            max_height: 4,
            max_depth: 3,
            max_objects: 2,
            max_steps: 10,
            noise: true,
            perfect_sensor: false,
        }
    }
}

fn random_prior<const D: usize>(rng: &mut impl Rng, grid: Grid<D>) -> GridMarginal<D> {
    match rng.random_range(0..3) {
        0 => GridMarginal::uniform(grid),
        1 => {
            let dims = grid.dims();
            let lo: [usize; D] = std::array::from_fn(|k| rng.random_range(0..dims[k]));
            let hi: [usize; D] = std::array::from_fn(|k| rng.random_range(lo[k]..dims[k]));
            GridMarginal::uniform_box(grid, Cell::at(lo), Cell::at(hi)).unwrap()
        }
        _ => {
            let mut w: Vec<f64> = (0..grid.len())
                .map(|_| {
                    if rng.random_bool(0.2) {
                        0.0
                    } else {
                        rng.random::<f64>()
                    }
                })
                .collect();
            if w.iter().all(|&v| v == 0.0) {
                w[0] = 1.0;
            }
            GridMarginal::from_weights(grid, w).unwrap()
        }
    }
}

fn sample(rng: &mut impl Rng, p: &[f64]) -> usize {
    let u: f64 = rng.random();
    let mut acc = 0.0;
    for (i, &v) in p.iter().enumerate() {
        acc += v;
        if u < acc {
            return i;
        }
    }
    p.iter().rposition(|&v| v > 0.0).unwrap_or(0)
}

/// A random noise kernel: mass `e` to each axis neighbour, the rest stays.
fn random_kernel<const D: usize>(rng: &mut impl Rng) -> NoiseKernel<D> {
    let e = rng.random_range(0.01..0.1);
    let len = 3usize.pow(D as u32);
    let centre = (len - 1) / 2;
    let mut w = vec![0.0; len];
    for k in 0..D {
        let stride = 3usize.pow(k as u32);
        w[centre - stride] = e;
        w[centre + stride] = e;
    }
    w[centre] = 1.0 - 2.0 * D as f64 * e;
    NoiseKernel::from_weights(&w).unwrap()
}

/// A random scenario whose readings are simulated from a true run, so its evidence is
/// positive; with `flip` > 0 some readings are flipped (which may make it contradictory).
pub fn random_scenario<const D: usize>(rng: &mut impl Rng, g: Gen, flip: f64) -> Scenario<D> {
    let maxes = [g.max_width, g.max_height, g.max_depth];
    let dims: [usize; D] = std::array::from_fn(|k| rng.random_range(1..=maxes[k]));
    let grid = Grid::from_dims(dims).unwrap();
    let m = rng.random_range(0..=g.max_objects);
    let sensor = if g.perfect_sensor || rng.random_bool(0.25) {
        ContactSensor::perfect(rng.random_range(0..=1))
    } else {
        let pd = [0.95, 0.9, 0.8, 0.6][rng.random_range(0..4)];
        let pf = [0.0, 0.02, 0.1, 0.3][rng.random_range(0..4)];
        ContactSensor::new(rng.random_range(0..=1), pd, pf).unwrap()
    };
    let agent_prior = random_prior(rng, grid);
    let object_priors: Vec<_> = (0..m).map(|_| random_prior(rng, grid)).collect();
    let mut agent = grid.cell(sample(rng, agent_prior.mass())).unwrap();
    let objects: Vec<Cell<D>> = object_priors
        .iter()
        .map(|p| grid.cell(sample(rng, p.mass())).unwrap())
        .collect();
    let read = |rng: &mut dyn rand::Rng, truth: bool| -> Option<bool> {
        if rng.random_bool(0.25) {
            return None;
        }
        let p1 = if truth {
            sensor.p_detect()
        } else {
            sensor.p_false()
        };
        let y = rng.random_bool(p1);
        Some(if rng.random_bool(flip) { !y } else { y })
    };
    let steps = (0..rng.random_range(1..=g.max_steps))
        .map(|_| {
            let mut delta: [i64; D] = std::array::from_fn(|_| rng.random_range(-1i64..=1));
            if rng.random_bool(0.1) {
                delta.iter_mut().for_each(|d| *d *= 2);
            }
            // The true agent cannot leave the room: the measured move is what happened.
            if grid.offset(agent, delta).is_none() {
                delta = [0; D];
            }
            agent = grid.offset(agent, delta).unwrap();
            let noise = (g.noise && rng.random_bool(0.3)).then(|| random_kernel::<D>(rng));
            if let Some(k) = &noise {
                let offs: Vec<([i64; D], f64)> = k
                    .taps()
                    .filter(|&(o, _)| grid.offset(agent, o).is_some())
                    .collect();
                let t: f64 = offs.iter().map(|o| o.1).sum();
                let ws: Vec<f64> = offs.iter().map(|o| o.1 / t).collect();
                let pick = sample(rng, &ws);
                agent = grid.offset(agent, offs[pick].0).unwrap();
            }
            let contacts = objects
                .iter()
                .map(|&o| read(rng, sensor.in_contact(agent, o)))
                .collect();
            let walls = if rng.random_bool(0.5) {
                let mut w = WallReadings::<D>::NONE;
                for wall in Wall::all(D) {
                    w.set(wall, read(rng, grid.touches(agent, wall)));
                }
                w
            } else {
                WallReadings::NONE
            };
            Step {
                motion: GridMove {
                    delta,
                    noise,
                    model: haptic::core::MotionModel::Measured,
                },
                reading: Reading { contacts, walls },
            }
        })
        .collect();
    Scenario::new(grid, agent_prior, object_priors, sensor, steps).unwrap()
}

/// Largest absolute difference between two equally long slices.
pub fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Rows `grid[y][x]` flattened row-major.
pub fn flatten(rows: &[Vec<f64>]) -> Vec<f64> {
    rows.iter().flatten().copied().collect()
}

/// Nested arrays of numbers in any dimension (a marginal as the scenario format prints it,
/// `[y][x]` or `[z][y][x]`), flattened depth first through their JSON form: the values in
/// memory order (x fastest). A non-finite value (JSON `null`) comes back as NaN, so that no
/// comparison with it passes.
pub fn flat<T: Clone + Into<serde_json::Value>>(nested: &[T]) -> Vec<f64> {
    fn push(v: &serde_json::Value, out: &mut Vec<f64>) {
        match v {
            serde_json::Value::Array(items) => items.iter().for_each(|i| push(i, out)),
            serde_json::Value::Number(n) => out.push(n.as_f64().unwrap()),
            serde_json::Value::Null => out.push(f64::NAN),
            other => panic!("not a number: {other}"),
        }
    }
    let mut out = Vec::new();
    push(&serde_json::Value::from(nested), &mut out);
    out
}

/// The path of a file in the workspace's `tests/data`, from the tests of the root package or
/// of the CLI package (whose tests include these helpers), one directory down.
pub fn data(name: &str) -> std::path::PathBuf {
    let package = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = package
        .ancestors()
        .find(|dir| dir.join("tests/data").is_dir())
        .expect("the workspace's tests/data");
    root.join("tests/data").join(name)
}

/// Builds a joint histogram for a scenario.
pub fn joint_for<const D: usize>(s: &Scenario<D>) -> JointHistogram<D> {
    JointHistogram::new(
        s.agent_prior().clone(),
        s.object_priors().to_vec(),
        s.sensor(),
    )
    .unwrap()
}

/// The inclusive boxes of a map as coordinate pairs.
pub fn box_corners<const D: usize>(boxes: &[(Cell<D>, Cell<D>)]) -> Vec<([i64; D], [i64; D])> {
    boxes
        .iter()
        .map(|(lo, hi)| (lo.0.map(|c| c as i64), hi.0.map(|c| c as i64)))
        .collect()
}

/// Options for [`random_scenario_v3`].
#[derive(Clone, Copy, Debug)]
pub struct Gen3 {
    /// The largest extent of each axis (the first `D` are used).
    pub max_dims: [usize; 3],
    pub max_objects: usize,
    pub max_steps: usize,
    /// The largest joint table (cells to the power of one plus the objects) to generate.
    pub max_states: usize,
    pub noise: bool,
    pub model: MotionModel,
    /// The chance of flipping each reading after it was simulated (0: always consistent).
    pub flip: f64,
}

impl Gen3 {
    /// Small grids, both readings kinds, noise on a third of the steps.
    pub fn new(model: MotionModel) -> Self {
        Gen3 {
            max_dims: [6, 5, 3],
            max_objects: 2,
            max_steps: 8,
            max_states: 30_000,
            noise: true,
            model,
            flip: 0.0,
        }
    }
}

/// A random version-3 scenario and what it was made from: the priors before the map
/// restricted them, and the map's boxes.
pub struct Case3<const D: usize> {
    pub scenario: Scenario<D>,
    pub agent_weights: Vec<f64>,
    pub object_weights: Vec<Vec<f64>>,
    pub boxes: Vec<([i64; D], [i64; D])>,
}

impl<const D: usize> Case3<D> {
    /// The brute force from the unrestricted priors and the boxes (not the scenario's
    /// restricted priors nor its `GridMap`).
    pub fn reference(&self) -> Reference<D> {
        Reference::from_parts(
            self.scenario.grid().dims(),
            &self.agent_weights,
            &self.object_weights,
            self.scenario.sensor(),
            &self.boxes,
        )
        .expect("a generated case has mass on free cells")
    }

    /// Runs the brute force over every step; `Err(k)` if step `k` leaves no hypothesis.
    pub fn run_reference(&self) -> Result<Reference<D>, usize> {
        let mut r = self.reference();
        for (k, st) in self.scenario.steps().iter().enumerate() {
            r.step(st).map_err(|_| k)?;
        }
        Ok(r)
    }
}

/// A random noise kernel over all `3^D` offsets (diagonals too), some of them zero.
fn random_full_kernel<const D: usize>(rng: &mut impl Rng) -> NoiseKernel<D> {
    let len = 3usize.pow(D as u32);
    let mut w: Vec<f64> = (0..len)
        .map(|_| {
            if rng.random_bool(0.4) {
                0.0
            } else {
                rng.random_range(0.0..0.1)
            }
        })
        .collect();
    w[(len - 1) / 2] = 0.0;
    let rest: f64 = w.iter().sum();
    w.iter_mut().for_each(|v| *v /= (2.0 * rest).max(1.0));
    let rest: f64 = w.iter().sum();
    w[(len - 1) / 2] = 1.0 - rest;
    NoiseKernel::from_weights(&w).unwrap()
}

/// A random version-3 scenario (a map of 1 to 3 boxes, the motion model of `g`) whose
/// readings are simulated from a true run on the map (walls felt at obstacles too), using the
/// brute force's own motion and wall rules. Its own stream: [`random_scenario`] is untouched.
pub fn random_scenario_v3<const D: usize>(rng: &mut impl Rng, g: Gen3) -> Case3<D> {
    loop {
        if let Some(c) = try_scenario_v3(rng, g) {
            return c;
        }
    }
}

fn try_scenario_v3<const D: usize>(rng: &mut impl Rng, g: Gen3) -> Option<Case3<D>> {
    let dims: [usize; D] = std::array::from_fn(|k| rng.random_range(1..=g.max_dims[k]));
    let grid = Grid::from_dims(dims).unwrap();
    let n = grid.len();
    let mut m = rng.random_range(0..=g.max_objects);
    while m > 0 && n.pow(m as u32 + 1) > g.max_states {
        m -= 1;
    }
    let boxes: Vec<([i64; D], [i64; D])> = (0..rng.random_range(1..=3))
        .map(|_| {
            let lo: [i64; D] = std::array::from_fn(|k| rng.random_range(0..dims[k]) as i64);
            let hi: [i64; D] =
                std::array::from_fn(|k| (lo[k] + rng.random_range(0..=2)).min(dims[k] as i64 - 1));
            (lo, hi)
        })
        .collect();
    let sensor = if rng.random_bool(0.25) {
        ContactSensor::perfect(rng.random_range(0..=1))
    } else {
        let pd = [0.95, 0.9, 0.8, 0.6][rng.random_range(0..4)];
        let pf = [0.0, 0.02, 0.1, 0.3][rng.random_range(0..4)];
        ContactSensor::new(rng.random_range(0..=1), pd, pf).unwrap()
    };
    let agent_prior = random_prior(rng, grid);
    let object_priors: Vec<_> = (0..m).map(|_| random_prior(rng, grid)).collect();
    // The rules of the world: the brute force's, on the agent alone.
    let world = Reference::from_parts(dims, &vec![1.0; n], &[], sensor, &boxes)?;
    let restricted = |p: &GridMarginal<D>| -> Option<Vec<f64>> {
        let w: Vec<f64> = (0..n)
            .map(|i| if world.occupied[i] { 0.0 } else { p.mass()[i] })
            .collect();
        let z: f64 = w.iter().sum();
        (z > 0.0).then(|| w.iter().map(|v| v / z).collect())
    };
    let agent_free = restricted(&agent_prior)?;
    let objects_free = object_priors
        .iter()
        .map(restricted)
        .collect::<Option<Vec<_>>>()?;
    let mut agent = world.coords(sample(rng, &agent_free));
    let objects: Vec<[i64; D]> = objects_free
        .iter()
        .map(|p| world.coords(sample(rng, p)))
        .collect();
    let flip = g.flip;
    let read = |rng: &mut dyn rand::Rng, truth: bool| -> Option<bool> {
        if rng.random_bool(0.25) {
            return None;
        }
        let p1 = if truth {
            sensor.p_detect()
        } else {
            sensor.p_false()
        };
        let y = rng.random_bool(p1);
        Some(if rng.random_bool(flip) { !y } else { y })
    };
    let model = g.model;
    let steps = (0..rng.random_range(1..=g.max_steps))
        .map(|_| {
            let mut delta: [i64; D] = match model {
                MotionModel::Measured => std::array::from_fn(|_| rng.random_range(-1i64..=1)),
                MotionModel::Commanded => std::array::from_fn(|_| rng.random_range(-3i64..=3)),
            };
            if rng.random_bool(0.1) {
                delta.iter_mut().for_each(|d| *d *= 2);
            }
            // A measured move is what happened: the true agent ends on a free cell.
            if world.destination(agent, delta, model).is_none() {
                delta = [0; D];
            }
            agent = world.destination(agent, delta, model).unwrap();
            let noise = (g.noise && rng.random_bool(0.3)).then(|| {
                if rng.random_bool(0.5) {
                    random_kernel::<D>(rng)
                } else {
                    random_full_kernel::<D>(rng)
                }
            });
            if let Some(k) = &noise {
                let taps: Vec<([i64; D], f64)> = k
                    .taps()
                    .filter_map(|(o, w)| world.destination(agent, o, model).map(|t| (t, w)))
                    .collect();
                let total: f64 = taps.iter().map(|t| t.1).sum();
                let ws: Vec<f64> = taps.iter().map(|t| t.1 / total).collect();
                agent = taps[sample(rng, &ws)].0;
            }
            let contacts = objects
                .iter()
                .map(|o| {
                    let dist = (0..D).map(|k| agent[k].abs_diff(o[k])).max().unwrap_or(0);
                    read(rng, dist <= sensor.radius() as u64)
                })
                .collect();
            let walls = if rng.random_bool(0.6) {
                let mut w = WallReadings::<D>::NONE;
                for wall in Wall::all(D) {
                    w.set(wall, read(rng, world.touches(agent, wall.axis, wall.max)));
                }
                w
            } else {
                WallReadings::NONE
            };
            Step {
                motion: GridMove {
                    delta,
                    noise,
                    model,
                },
                reading: Reading { contacts, walls },
            }
        })
        .collect();
    let cell = |c: [i64; D]| Cell::at(c.map(|v| v as usize));
    let map = GridMap::from_boxes(
        grid,
        &boxes
            .iter()
            .map(|&(lo, hi)| (cell(lo), cell(hi)))
            .collect::<Vec<_>>(),
    )
    .unwrap();
    let scenario = Scenario::new(
        grid,
        agent_prior.clone(),
        object_priors.clone(),
        sensor,
        steps,
    )
    .unwrap()
    .with_map(map)
    .unwrap();
    Some(Case3 {
        scenario,
        agent_weights: agent_prior.mass().to_vec(),
        object_weights: object_priors.iter().map(|p| p.mass().to_vec()).collect(),
        boxes,
    })
}
