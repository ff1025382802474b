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
pub struct Reference<const D: usize> {
    dims: [usize; D],
    sensor: ContactSensor,
    m: usize,
    p: Vec<f64>,
    pub log_evidence: f64,
}

impl<const D: usize> Reference<D> {
    pub fn new(s: &Scenario<D>) -> Self {
        let dims = s.grid().dims();
        let n: usize = dims.iter().product();
        let m = s.num_objects();
        let total = n.pow(m as u32 + 1);
        let mut p = vec![0.0; total];
        for (idx, v) in p.iter_mut().enumerate() {
            let st = Self::decode(n, m, idx);
            let mut w = s.agent_prior().mass()[st[0]];
            for k in 0..m {
                w *= s.object_priors()[k].mass()[st[k + 1]];
            }
            *v = w;
        }
        Reference {
            dims,
            sensor: s.sensor(),
            m,
            p,
            log_evidence: 0.0,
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
    /// weight of each noise tap that lands on the grid (none if the whole-cell move leaves it).
    pub fn for_each_transition(&self, idx: usize, mv: &GridMove<D>, mut f: impl FnMut(usize, f64)) {
        let n: usize = self.dims.iter().product();
        let mut st = Self::decode(n, self.m, idx);
        let a = self.coords(st[0]);
        let shifted: [i64; D] = std::array::from_fn(|k| a[k] + mv.delta[k]);
        if self.index(shifted).is_none() {
            return;
        }
        for (off, k) in Self::kernel(mv) {
            let t: [i64; D] = std::array::from_fn(|d| shifted[d] + off[d]);
            match self.index(t) {
                Some(ti) if k != 0.0 => {
                    st[0] = ti;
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
        for ((&ak, &n), walls) in a.iter().zip(&self.dims).zip(&r.walls.0) {
            let touching = [ak == 0, ak == n as i64 - 1];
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
                motion: GridMove { delta, noise },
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
