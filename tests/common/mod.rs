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
/// state and every transition, exactly as `scenario-format.md` words it. State layout: the
/// agent is the slowest digit (unlike `JointHistogram`, which keeps it fastest).
pub struct Reference {
    grid: Grid2,
    sensor: ContactSensor,
    m: usize,
    p: Vec<f64>,
    pub log_evidence: f64,
}

impl Reference {
    pub fn new(s: &Scenario) -> Self {
        let grid = s.grid();
        let n = grid.len();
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
            grid,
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

    fn normalise(&mut self, q: Vec<f64>) -> Result<(), ()> {
        let z: f64 = q.iter().sum();
        if z <= 0.0 {
            return Err(());
        }
        self.p = q.into_iter().map(|v| v / z).collect();
        self.log_evidence += z.ln();
        Ok(())
    }

    /// One step; `Err(())` when the evidence leaves no hypothesis.
    pub fn step(&mut self, step: &Step) -> Result<(), ()> {
        let n = self.grid.len();
        let (w, h) = (self.grid.width() as i64, self.grid.height() as i64);
        let mv = &step.motion;
        let kernel: Vec<(i64, i64, f64)> = match &mv.noise {
            None => vec![(0, 0, 1.0)],
            Some(k) => {
                let mut v = Vec::new();
                for j in 0..3 {
                    for i in 0..3 {
                        v.push((i as i64 - 1, j as i64 - 1, k.weights()[j][i]));
                    }
                }
                v
            }
        };
        let mut q = vec![0.0; self.p.len()];
        for (idx, &mass) in self.p.iter().enumerate() {
            if mass == 0.0 {
                continue;
            }
            let mut st = Self::decode(n, self.m, idx);
            let (ax, ay) = ((st[0] as i64 % w), (st[0] as i64 / w));
            let (sx, sy) = (ax + mv.dx, ay + mv.dy);
            if sx < 0 || sx >= w || sy < 0 || sy >= h {
                continue;
            }
            for &(ox, oy, k) in &kernel {
                let (tx, ty) = (sx + ox, sy + oy);
                if k == 0.0 || tx < 0 || tx >= w || ty < 0 || ty >= h {
                    continue;
                }
                st[0] = (ty * w + tx) as usize;
                q[Self::encode(n, &st)] += mass * k;
            }
        }
        self.normalise(q)?;
        let r = &step.reading;
        let mut q = self.p.clone();
        for (idx, v) in q.iter_mut().enumerate() {
            let st = Self::decode(n, self.m, idx);
            let a = self.grid.cell(st[0]);
            let touching = [
                a.x == 0,
                a.x == self.grid.width() - 1,
                a.y == 0,
                a.y == self.grid.height() - 1,
            ];
            for (reading, t) in r.walls.0.iter().zip(touching) {
                if let Some(y) = reading {
                    *v *= self.sensor.likelihood(*y, t);
                }
            }
            for (k, reading) in r.contacts.iter().enumerate() {
                if let Some(y) = reading {
                    let o = self.grid.cell(st[k + 1]);
                    let contact = a.x.abs_diff(o.x).max(a.y.abs_diff(o.y)) <= self.sensor.radius();
                    *v *= self.sensor.likelihood(*y, contact);
                }
            }
        }
        self.normalise(q)
    }

    /// Marginal of component `k` (0: agent, k >= 1: object k - 1).
    pub fn marginal(&self, k: usize) -> Vec<f64> {
        let n = self.grid.len();
        let mut out = vec![0.0; n];
        for (idx, &v) in self.p.iter().enumerate() {
            out[Self::decode(n, self.m, idx)[k]] += v;
        }
        out
    }

    /// Runs a whole scenario; `Err(k)` if step `k` leaves no hypothesis.
    pub fn run(s: &Scenario) -> Result<Self, usize> {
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
            max_objects: 2,
            max_steps: 10,
            noise: true,
            perfect_sensor: false,
        }
    }
}

fn random_prior(rng: &mut impl Rng, grid: Grid2) -> GridMarginal {
    match rng.random_range(0..3) {
        0 => GridMarginal::uniform(grid),
        1 => {
            let x0 = rng.random_range(0..grid.width());
            let y0 = rng.random_range(0..grid.height());
            let x1 = rng.random_range(x0..grid.width());
            let y1 = rng.random_range(y0..grid.height());
            GridMarginal::uniform_box(grid, Cell::new(x0, y0), Cell::new(x1, y1)).unwrap()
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

/// A random scenario whose readings are simulated from a true run, so its evidence is
/// positive; with `flip` > 0 some readings are flipped (which may make it contradictory).
pub fn random_scenario(rng: &mut impl Rng, g: Gen, flip: f64) -> Scenario {
    let grid = Grid2::new(
        rng.random_range(1..=g.max_width),
        rng.random_range(1..=g.max_height),
    )
    .unwrap();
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
    let mut agent = grid.cell(sample(rng, agent_prior.mass()));
    let objects: Vec<Cell> = object_priors
        .iter()
        .map(|p| grid.cell(sample(rng, p.mass())))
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
            let mut dx = rng.random_range(-1i64..=1);
            let mut dy = rng.random_range(-1i64..=1);
            if rng.random_bool(0.1) {
                dx *= 2;
                dy *= 2;
            }
            // The true agent cannot leave the room: the measured move is what happened.
            let target = grid.offset(agent, dx, dy);
            let (dx, dy) = match target {
                Some(_) => (dx, dy),
                None => (0, 0),
            };
            agent = grid.offset(agent, dx, dy).unwrap();
            let noise = (g.noise && rng.random_bool(0.3)).then(|| {
                let e = rng.random_range(0.01..0.1);
                NoiseKernel::new([[0.0, e, 0.0], [e, 1.0 - 4.0 * e, e], [0.0, e, 0.0]]).unwrap()
            });
            if let Some(k) = &noise {
                let offs: Vec<(i64, i64, f64)> = (0..9)
                    .map(|i| {
                        (
                            (i % 3) as i64 - 1,
                            (i / 3) as i64 - 1,
                            k.weights()[i / 3][i % 3],
                        )
                    })
                    .filter(|&(x, y, w)| w > 0.0 && grid.offset(agent, x, y).is_some())
                    .collect();
                let ws: Vec<f64> = offs.iter().map(|o| o.2).collect();
                let t: f64 = ws.iter().sum();
                let pick = sample(rng, &ws.iter().map(|w| w / t).collect::<Vec<_>>());
                agent = grid.offset(agent, offs[pick].0, offs[pick].1).unwrap();
            }
            let contacts = objects
                .iter()
                .map(|&o| read(rng, sensor.in_contact(agent, o)))
                .collect();
            let walls = if rng.random_bool(0.5) {
                WallReadings(Wall::ALL.map(|wall| read(rng, grid.touches(agent, wall))))
            } else {
                WallReadings::NONE
            };
            Step {
                motion: GridMove { dx, dy, noise },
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

/// The path of a file in `tests/data`.
pub fn data(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// Builds a joint histogram for a scenario.
pub fn joint_for(s: &Scenario) -> JointHistogram {
    JointHistogram::new(
        s.agent_prior().clone(),
        s.object_priors().to_vec(),
        s.sensor(),
    )
    .unwrap()
}
