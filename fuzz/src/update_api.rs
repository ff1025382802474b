//! The `update_api` target: bytes decoded by hand into filters and calls of their public update
//! API.

use haptic_core::{
    BayesFilter, Belief, Cell, ContactSensor, Grid, GridFrame, GridMap, GridMarginal, GridMove,
    NoiseKernel, Point, Reading, Result, SlamBelief, Vector, WallReadings,
};
use haptic_histogram::{HistogramFilter, JointHistogram};
use haptic_mlmf::{Correlation, MeasurementMemoryFilter, MlmfConfig};
use haptic_particle::{ParticleConfig, ParticleFilter, Scheme};
use haptic_pmf::{Boundary, PmfConfig, PointMassFilter};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;

use super::check_mass;

/// Values [`Bytes::number`] picks from: the edges of `f64`.
const SPECIAL: [f64; 22] = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    2.0,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::MIN_POSITIVE,
    5e-324,
    -5e-324,
    f64::MAX,
    f64::MIN,
    1e-300,
    1e-310,
    1e300,
    f64::EPSILON,
    1.0 - f64::EPSILON / 2.0,
    1.0 + f64::EPSILON,
    4_503_599_627_370_496.0,
    1e20,
];

/// A reader of fuzz bytes; past the end it reads zeros.
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    fn byte(&mut self) -> u8 {
        match self.0.split_first() {
            Some((&b, rest)) => {
                self.0 = rest;
                b
            }
            None => 0,
        }
    }

    fn u64(&mut self) -> u64 {
        let mut b = [0u8; 8];
        for v in &mut b {
            *v = self.byte();
        }
        u64::from_le_bytes(b)
    }

    fn flag(&mut self) -> bool {
        self.byte() & 1 == 1
    }

    /// Any `f64`: raw bits, an edge value, or a small multiple of 1/16 of either sign.
    fn number(&mut self) -> f64 {
        match self.byte() % 4 {
            0 => f64::from_bits(self.u64()),
            1 => SPECIAL[self.byte() as usize % SPECIAL.len()],
            2 => f64::from(self.byte()) / 16.0,
            _ => f64::from(self.byte() as i8) / 16.0,
        }
    }

    /// Mostly a probability (k/255), sometimes any number.
    fn probability(&mut self) -> f64 {
        match self.byte() % 4 {
            0 => self.number(),
            _ => f64::from(self.byte()) / 255.0,
        }
    }

    /// Mostly a small displacement, sometimes any `i64`.
    fn int(&mut self) -> i64 {
        match self.byte() % 4 {
            0 => self.u64() as i64,
            1 => [i64::MIN, i64::MAX, i64::MIN + 1, i64::MAX - 1][self.byte() as usize % 4],
            _ => i64::from(self.byte() as i8 % 8),
        }
    }

    fn reading_value(&mut self) -> Option<bool> {
        match self.byte() % 3 {
            0 => None,
            1 => Some(false),
            _ => Some(true),
        }
    }
}

/// Decodes `data` into a grid of one to three dimensions (at most 5 cells a side), priors, a
/// sensor and configurations of every filter from arbitrary numbers, then a sequence of calls
/// of the public update API on the histogram, point-mass, particle, MLMF and joint filters:
/// moves, wall and contact readings, likelihood and log-likelihood vectors of arbitrary
/// `f64`, point-mass kernels and particle resampling.
///
/// Checks: nothing panics; every constructor refusal is an error; after a failed call the
/// belief (masses, weights, particles, log evidence) is bit for bit as before; after a
/// successful one every marginal is finite, non-negative and sums to 1 within 1e-9 and the log
/// evidence is not NaN. Marginal weights are refused exactly when some weight is negative or
/// not finite, or all are zero.
pub fn update_api(data: &[u8]) {
    let mut b = Bytes(data);
    match b.byte() % 3 {
        0 => api::<1>(&mut b),
        1 => api::<2>(&mut b),
        _ => api::<3>(&mut b),
    }
}

/// What a belief is, bit for bit, and its checks.
trait Probe {
    /// The state as bits: every mass, weight, coordinate and the log evidence.
    fn state(&self) -> Vec<u64>;
    /// The invariants after a successful call.
    fn check(&self, what: &str);
}

fn bits(values: &[f64]) -> impl Iterator<Item = u64> + '_ {
    values.iter().map(|v| v.to_bits())
}

fn check_belief<const D: usize, B: SlamBelief<D> + ?Sized>(f: &B, what: &str) {
    let m = f.agent_marginal();
    check_mass(m.mass(), what);
    for o in f.object_marginals().expect("object marginals") {
        check_mass(o.mass(), &format!("{what}: object"));
    }
    assert!(!f.log_evidence().is_nan(), "{what}: NaN log evidence");
    assert!(!f.entropy().is_nan(), "{what}: NaN entropy");
    let _ = f.map_estimate();
}

impl<const D: usize> Probe for HistogramFilter<D> {
    fn state(&self) -> Vec<u64> {
        let mut s: Vec<u64> = bits(self.mass()).collect();
        s.push(self.log_evidence().to_bits());
        s
    }
    fn check(&self, what: &str) {
        check_mass(self.mass(), what);
        check_belief(self, what);
        off_obstacles(self, self.map(), what);
    }
}

impl<const D: usize> Probe for PointMassFilter<D> {
    fn state(&self) -> Vec<u64> {
        let mut s: Vec<u64> = bits(self.mass()).collect();
        s.push(self.log_evidence().to_bits());
        s
    }
    fn check(&self, what: &str) {
        check_mass(self.mass(), what);
        check_belief(self, what);
    }
}

type Particles<const D: usize> = ParticleFilter<Point<D>, ChaCha8Rng, D>;

impl<const D: usize> Probe for Particles<D> {
    fn state(&self) -> Vec<u64> {
        let mut s: Vec<u64> = bits(self.weights()).collect();
        for p in self.particles() {
            s.extend(p.coords.iter().map(|c| c.to_bits()));
        }
        s.push(self.log_evidence().to_bits());
        s
    }
    fn check(&self, what: &str) {
        check_mass(self.weights(), &format!("{what}: weights"));
        assert!(
            self.particles()
                .iter()
                .all(|p| p.coords.iter().all(|c| c.is_finite()))
        );
        assert!(!self.effective_sample_size().is_nan());
        check_belief(self, what);
    }
}

impl<const D: usize> Probe for MeasurementMemoryFilter<D> {
    fn state(&self) -> Vec<u64> {
        let mut s: Vec<u64> = bits(self.agent_marginal().mass()).collect();
        for o in self.object_marginals().expect("object marginals") {
            s.extend(bits(o.mass()));
        }
        s.extend([
            self.log_evidence().to_bits(),
            self.pruned_mass().to_bits(),
            self.num_branches() as u64,
        ]);
        s
    }
    fn check(&self, what: &str) {
        assert!(self.num_branches() >= 1);
        assert!(!self.pruned_mass().is_nan());
        check_belief(self, what);
    }
}

impl<const D: usize> Probe for JointHistogram<D> {
    fn state(&self) -> Vec<u64> {
        let mut s: Vec<u64> = bits(self.table()).collect();
        s.push(self.log_evidence().to_bits());
        s
    }
    fn check(&self, what: &str) {
        check_mass(self.table(), &format!("{what}: table"));
        check_belief(self, what);
        off_obstacles(self, self.map(), what);
    }
}

/// Whether to print every call of [`update_api`] on standard error (environment variable
/// `HAPTIC_FUZZ_TRACE` set), to see what a crashing input does.
fn tracing() -> bool {
    static TRACE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *TRACE.get_or_init(|| std::env::var_os("HAPTIC_FUZZ_TRACE").is_some())
}

/// Runs `call` on `f`: on error the belief must be unchanged, on success valid.
fn step<F: Probe>(
    f: &mut F,
    what: &str,
    arg: &dyn std::fmt::Debug,
    call: impl FnOnce(&mut F) -> Result<()>,
) {
    let before = f.state();
    let result = call(f);
    if tracing() {
        eprintln!("{what}({arg:?}) -> {result:?}");
    }
    match result {
        Ok(()) => f.check(what),
        Err(e) => {
            assert!(!e.to_string().is_empty());
            assert!(
                f.state() == before,
                "{what} failed ({e}) but changed the belief"
            );
        }
    }
}

/// A marginal: uniform, a delta, or arbitrary weights (uniform when they are refused).
fn marginal<const D: usize>(b: &mut Bytes<'_>, grid: Grid<D>) -> GridMarginal<D> {
    let n = grid.len();
    match b.byte() % 4 {
        0 => GridMarginal::uniform(grid),
        1 => {
            let cell = grid.cell_inside(b.byte() as usize % n);
            GridMarginal::delta(grid, cell).expect("a cell of the grid")
        }
        _ => {
            let w: Vec<f64> = (0..n).map(|_| b.number()).collect();
            let valid = w.iter().all(|v| v.is_finite() && *v >= 0.0) && w.iter().any(|v| *v > 0.0);
            match GridMarginal::from_weights(grid, w) {
                Ok(m) => {
                    assert!(valid, "invalid weights accepted");
                    check_mass(m.mass(), "GridMarginal::from_weights");
                    m
                }
                Err(e) => {
                    assert!(!valid, "valid weights refused: {e}");
                    GridMarginal::uniform(grid)
                }
            }
        }
    }
}

fn kernel<const D: usize>(b: &mut Bytes<'_>) -> Option<NoiseKernel<D>> {
    let len = NoiseKernel::<D>::LEN;
    match b.byte() % 3 {
        0 => None,
        1 => {
            // Valid: bytes normalised to sum to 1.
            let raw: Vec<f64> = (0..len).map(|_| f64::from(b.byte())).collect();
            let sum: f64 = raw.iter().sum();
            if sum == 0.0 {
                return None;
            }
            let w: Vec<f64> = raw.iter().map(|v| v / sum).collect();
            Some(NoiseKernel::from_weights(&w).expect("normalised weights are a kernel"))
        }
        _ => {
            let w: Vec<f64> = (0..len).map(|_| b.probability()).collect();
            NoiseKernel::from_weights(&w).ok()
        }
    }
}

fn grid_move<const D: usize>(b: &mut Bytes<'_>) -> GridMove<D> {
    let delta = std::array::from_fn(|_| b.int());
    GridMove {
        delta,
        noise: kernel(b),
        model: haptic_core::MotionModel::Measured,
    }
}

/// Up to three boxes of occupied cells, corners from arbitrary bytes (some outside the grid or
/// unordered: the map is then refused).
fn map<const D: usize>(b: &mut Bytes<'_>, grid: Grid<D>) -> Result<GridMap<D>> {
    let dims = grid.dims();
    let boxes: Vec<(Cell<D>, Cell<D>)> = (0..b.byte() % 4)
        .map(|_| {
            let mut corner =
                || Cell::at(std::array::from_fn(|k| b.byte() as usize % (dims[k] + 1)));
            (corner(), corner())
        })
        .collect();
    GridMap::from_boxes(grid, &boxes)
}

/// Whether a belief's marginals hold nothing on the map's occupied cells.
fn off_obstacles<const D: usize, B: SlamBelief<D> + ?Sized>(f: &B, map: &GridMap<D>, what: &str) {
    let grid = map.grid();
    let mut marginals = vec![f.agent_marginal()];
    marginals.extend(f.object_marginals().expect("object marginals"));
    for m in &marginals {
        for (i, &p) in m.mass().iter().enumerate() {
            let c = grid.cell(i).expect("a cell");
            assert!(
                p == 0.0 || !map.is_occupied(c),
                "{what}: mass {p} on the occupied {c}"
            );
        }
    }
}

/// A commanded move through `step`: on success nothing was dropped (the log evidence moved by
/// rounding only) and nothing landed on an obstacle.
fn commanded<const D: usize, F: Probe + BayesFilter<D, Control = GridMove<D>> + SlamBelief<D>>(
    f: &mut F,
    map: &GridMap<D>,
    what: &str,
    mv: &GridMove<D>,
) {
    let before = f.log_evidence();
    let mut ok = false;
    step(f, what, mv, |f| {
        let r = f.predict(mv);
        ok = r.is_ok();
        r
    });
    if ok {
        let moved = f.log_evidence() - before;
        assert!(
            moved.is_nan() || moved.abs() < 1e-9 || !before.is_finite(),
            "{what}: a commanded move changed the log evidence by {moved}"
        );
        off_obstacles(f, map, what);
    }
}

/// A reading with `m` contact entries, or (sometimes) a wrong number of them.
fn reading<const D: usize>(b: &mut Bytes<'_>, m: usize) -> Reading<D> {
    let count = if b.byte().is_multiple_of(8) { m + 1 } else { m };
    let contacts = (0..count).map(|_| b.reading_value()).collect();
    let walls = WallReadings(std::array::from_fn(|_| {
        [b.reading_value(), b.reading_value()]
    }));
    Reading { contacts, walls }
}

/// Per-cell values of arbitrary numbers; sometimes one too few or too many.
fn values(b: &mut Bytes<'_>, n: usize) -> Vec<f64> {
    let len = match b.byte() % 16 {
        0 => n - 1,
        1 => n + 1,
        _ => n,
    };
    (0..len).map(|_| b.number()).collect()
}

fn vector<const D: usize>(b: &mut Bytes<'_>) -> Vector<D> {
    Vector::<D>::from_fn(|_, _| b.number())
}

fn point<const D: usize>(b: &mut Bytes<'_>) -> Point<D> {
    Point::from(vector::<D>(b))
}

fn frame<const D: usize>(b: &mut Bytes<'_>, grid: Grid<D>) -> GridFrame<D> {
    if b.flag() {
        return GridFrame::unit(grid);
    }
    let (h, origin) = (b.number(), point(b));
    match GridFrame::new(grid, h, origin) {
        Ok(f) => {
            assert!(h.is_finite() && h > 0.0);
            f
        }
        Err(_) => GridFrame::unit(grid),
    }
}

fn pmf_config(b: &mut Bytes<'_>) -> PmfConfig {
    PmfConfig {
        sigma0: b.number(),
        k: b.number(),
        truncate: b.number(),
        boundary: if b.flag() {
            Boundary::Clamp
        } else {
            Boundary::Drop
        },
        fft_taps: b.byte() as usize,
        prune_below: b.flag().then(|| b.probability()),
    }
}

fn particle_config<const D: usize>(b: &mut Bytes<'_>) -> ParticleConfig<D> {
    ParticleConfig {
        particles: b.byte() as usize % 64,
        motion_sigma: b.number(),
        heading_sigma: b.number(),
        ess_fraction: b.probability(),
        scheme: [
            Scheme::Multinomial,
            Scheme::Stratified,
            Scheme::Systematic,
            Scheme::Residual,
        ][b.byte() as usize % 4],
        regularise: b.flag(),
        bandwidth: b.flag().then(|| b.number()),
        bounds: b.flag().then(|| (point(b), point(b))),
        chunk: b.byte() as usize % 8,
        // The proposal stays the motion model's: the byte stream is the same as before.
        ..ParticleConfig::default()
    }
}

fn mlmf_config(b: &mut Bytes<'_>) -> MlmfConfig {
    MlmfConfig {
        correlation: [
            Correlation::Auto,
            Correlation::Direct,
            Correlation::Sparse,
            Correlation::Fft,
        ][b.byte() as usize % 4],
        max_branches: b.byte() as usize % 8,
        memory_budget: match b.byte() % 4 {
            0 => b.u64(),
            _ => 1 << 24,
        },
    }
}

/// A per-cell table as a log-likelihood over world points of `frame` (`-inf` off the grid).
fn on_frame<'a, const D: usize>(
    frame: GridFrame<D>,
    table: &'a [f64],
    outside: f64,
) -> impl Fn(&Point<D>) -> f64 + Sync + 'a {
    move |p: &Point<D>| {
        frame
            .cell_from_world(p)
            .and_then(|c| table.get(frame.grid().index_inside(c)).copied())
            .unwrap_or(outside)
    }
}

/// A per-cell table as a log-likelihood over cells of `grid` (`outside` past the table's end).
fn on_cells<'a, const D: usize>(
    grid: Grid<D>,
    table: &'a [f64],
    outside: f64,
) -> impl Fn(&Cell<D>) -> f64 + Sync + 'a {
    move |c: &Cell<D>| table.get(grid.index_inside(*c)).copied().unwrap_or(outside)
}

/// The filters under test, decoded from the first bytes, and what their operations read.
struct Filters<const D: usize> {
    /// The grid of every filter.
    grid: Grid<D>,
    /// The number of cells of the grid.
    n: usize,
    /// The number of objects.
    m: usize,
    /// The world frame of the point-mass filter.
    pmf_frame: GridFrame<D>,
    /// The histogram filter, without objects.
    hist: HistogramFilter<D>,
    /// The point-mass filter.
    pmf: PointMassFilter<D>,
    /// The particle filter.
    pf: Particles<D>,
    /// The MLMF, with the decoded objects.
    mlmf: MeasurementMemoryFilter<D>,
    /// The joint histogram, when its table fits the decoded cell budget.
    joint: Option<JointHistogram<D>>,
}

/// A point-mass filter from a decoded frame and configuration (the default configuration when
/// it is refused), with its frame.
fn pmf_filter<const D: usize>(
    b: &mut Bytes<'_>,
    grid: Grid<D>,
    prior: &GridMarginal<D>,
) -> (GridFrame<D>, PointMassFilter<D>) {
    let pmf_frame = frame(b, grid);
    let config = pmf_config(b);
    let pmf = PointMassFilter::new(pmf_frame, prior.clone(), config).unwrap_or_else(|_| {
        PointMassFilter::new(pmf_frame, prior.clone(), PmfConfig::default())
            .expect("the default configuration")
    });
    pmf.check("PointMassFilter::new");
    (pmf_frame, pmf)
}

/// A particle filter from a decoded frame, configuration and seed (32 particles of the default
/// configuration on the unit frame when they are refused).
fn particle_filter<const D: usize>(
    b: &mut Bytes<'_>,
    grid: Grid<D>,
    prior: &GridMarginal<D>,
) -> Particles<D> {
    let pf_frame = frame(b, grid);
    let config = particle_config(b);
    let seed = b.u64();
    let rng = || ChaCha8Rng::seed_from_u64(seed);
    let pf =
        ParticleFilter::from_prior(pf_frame, prior.clone(), config, rng()).unwrap_or_else(|_| {
            let config = ParticleConfig {
                particles: 32,
                ..ParticleConfig::default()
            };
            ParticleFilter::from_prior(GridFrame::unit(grid), prior.clone(), config, rng())
                .expect("the default configuration")
        });
    pf.check("ParticleFilter::from_prior");
    pf
}

impl<const D: usize> Filters<D> {
    /// Decodes the grid, the priors, the sensor and every filter, checking each as built.
    fn decode(b: &mut Bytes<'_>) -> Self {
        let dims: [usize; D] = std::array::from_fn(|_| 1 + b.byte() as usize % 5);
        let grid = Grid::<D>::from_dims(dims).expect("a small grid");
        let prior = marginal(b, grid);
        let sensor = ContactSensor::new(b.byte() as usize % 3, b.probability(), b.probability())
            .unwrap_or(ContactSensor::perfect(0));
        let objects: Vec<GridMarginal<D>> = (0..b.byte() % 3).map(|_| marginal(b, grid)).collect();

        let hist = HistogramFilter::new(prior.clone(), sensor).expect("a histogram filter");
        hist.check("HistogramFilter::new");
        let (pmf_frame, pmf) = pmf_filter(b, grid, &prior);
        let pf = particle_filter(b, grid, &prior);

        let config = mlmf_config(b);
        let mlmf =
            MeasurementMemoryFilter::with_config(prior.clone(), objects.clone(), sensor, config)
                .unwrap_or_else(|_| {
                    MeasurementMemoryFilter::new(prior.clone(), objects.clone(), sensor)
                        .expect("the default configuration")
                });
        mlmf.check("MeasurementMemoryFilter::with_config");

        let budget = if b.flag() {
            u64::from(b.byte()) * 100
        } else {
            20_000
        };
        if tracing() {
            eprintln!(
                "grid {grid}, prior {:?}, objects {objects:?}, {sensor:?}",
                prior.mass()
            );
            eprintln!("PMF {:?} {:?}", pmf_frame, pmf.config());
            eprintln!("particles {:?} {:?}", pf.frame(), pf.config());
            eprintln!("MLMF {:?}, joint budget {budget}", mlmf.config());
        }
        let m = objects.len();
        let joint = JointHistogram::with_cell_budget(prior, objects, sensor, budget).ok();
        if let Some(j) = &joint {
            j.check("JointHistogram::with_cell_budget");
        }
        Filters {
            grid,
            n: grid.len(),
            m,
            pmf_frame,
            hist,
            pmf,
            pf,
            mlmf,
            joint,
        }
    }

    /// Decodes and runs the operation `op`: its residue modulo 5 picks the filter (the
    /// histogram, point-mass, particle, MLMF or joint filter, or the known map), the next
    /// digit in base 5 the call.
    fn apply(&mut self, b: &mut Bytes<'_>, op: u8) {
        match (op % 5, op / 5 % 5) {
            (0, k) => self.histogram_op(b, k),
            (1, k) => self.pmf_op(b, k),
            (2, k) => self.particle_op(b, k),
            (3, k) => self.mlmf_op(b, k),
            (4, 3) => self.map_op(b),
            (_, k) => self.joint_op(b, k),
        }
    }

    /// A call of the histogram filter: a move, a reading, likelihoods, a commanded move or a
    /// log-likelihood.
    fn histogram_op(&mut self, b: &mut Bytes<'_>, k: u8) {
        let (grid, n) = (self.grid, self.n);
        let hist = &mut self.hist;
        match k {
            0 => {
                let mv = grid_move(b);
                step(hist, "HistogramFilter::predict", &mv, |f| f.predict(&mv));
            }
            1 => {
                let r = reading(b, 0);
                step(hist, "HistogramFilter::update", &r, |f| f.update(&r));
            }
            2 => {
                let v = values(b, n);
                step(hist, "HistogramFilter::update_likelihoods", &v, |f| {
                    f.update_likelihoods(&v)
                });
            }
            4 => {
                let mv = grid_move(b).commanded();
                let map = hist.map().clone();
                commanded(hist, &map, "HistogramFilter::predict (commanded)", &mv);
            }
            _ => {
                let v = values(b, n);
                let outside = b.number();
                let like = on_cells(grid, &v, outside);
                step(
                    hist,
                    "HistogramFilter::update_log_likelihood",
                    &(&v, outside),
                    |f| f.update_log_likelihood(&like),
                );
            }
        }
    }

    /// A call of the point-mass filter: a move (and its kernels), a noise kernel, likelihoods
    /// or a log-likelihood over its frame.
    fn pmf_op(&mut self, b: &mut Bytes<'_>, k: u8) {
        let n = self.n;
        let pmf = &mut self.pmf;
        match k {
            0 => {
                let v = vector(b);
                if let Ok(ks) = pmf.kernels(&v) {
                    for k in &ks {
                        assert!(k.taps.iter().all(|t| t.is_finite() && *t >= 0.0));
                    }
                }
                step(pmf, "PointMassFilter::predict", &v, |f| f.predict(&v));
            }
            1 => {
                if let Some(k) = kernel(b) {
                    step(pmf, "PointMassFilter::apply_noise_kernel", &k, |f| {
                        f.apply_noise_kernel(&k)
                    });
                }
            }
            2 => {
                let v = values(b, n);
                step(pmf, "PointMassFilter::update_likelihoods", &v, |f| {
                    f.update_likelihoods(&v)
                });
            }
            _ => {
                let v = values(b, n);
                let outside = b.number();
                let like = on_frame(self.pmf_frame, &v, outside);
                step(
                    pmf,
                    "PointMassFilter::update_log_likelihood",
                    &(&v, outside),
                    |f| f.update_log_likelihood(&like),
                );
            }
        }
    }

    /// A call of the particle filter: a move, a move by a function, a likelihood or a
    /// log-likelihood over its frame, or a resampling.
    fn particle_op(&mut self, b: &mut Bytes<'_>, k: u8) {
        let n = self.n;
        let pf = &mut self.pf;
        match k {
            0 => {
                let v = vector(b);
                step(pf, "ParticleFilter::predict", &v, |f| f.predict(&v));
            }
            1 => {
                let v = vector::<D>(b);
                step(pf, "ParticleFilter::predict_with", &v, |f| {
                    f.predict_with(|_, p| p + v)
                });
            }
            2 => {
                let v = values(b, n);
                let outside = b.number();
                let like = on_frame(pf.frame(), &v, outside);
                step(
                    pf,
                    "ParticleFilter::update_likelihood",
                    &(&v, outside),
                    |f| f.update_likelihood(&like),
                );
            }
            3 => {
                let v = values(b, n);
                let outside = b.number();
                let like = on_frame(pf.frame(), &v, outside);
                step(
                    pf,
                    "ParticleFilter::update_log_likelihood",
                    &(&v, outside),
                    |f| f.update_log_likelihood(&like),
                );
            }
            _ => {
                pf.resample();
                if tracing() {
                    eprintln!("ParticleFilter::resample()");
                }
                pf.check("ParticleFilter::resample");
            }
        }
    }

    /// A call of the MLMF: a move, a reading or a log-likelihood.
    fn mlmf_op(&mut self, b: &mut Bytes<'_>, k: u8) {
        let (grid, n, m) = (self.grid, self.n, self.m);
        let mlmf = &mut self.mlmf;
        match k {
            0 | 3 => {
                let mv = grid_move(b);
                step(mlmf, "MeasurementMemoryFilter::predict", &mv, |f| {
                    f.predict(&mv)
                });
            }
            1 | 4 => {
                let r = reading(b, m);
                step(mlmf, "MeasurementMemoryFilter::update", &r, |f| {
                    f.update(&r)
                });
            }
            _ => {
                let v = values(b, n);
                let outside = b.number();
                let like = on_cells(grid, &v, outside);
                step(
                    mlmf,
                    "MeasurementMemoryFilter::update_log_likelihood",
                    &(&v, outside),
                    |f| f.update_log_likelihood(&like),
                );
            }
        }
    }

    /// A known map for the histogram and joint filters: the mass on its obstacles is removed
    /// and renormalised, without evidence; a refused map changes nothing.
    fn map_op(&mut self, b: &mut Bytes<'_>) {
        let Ok(m) = map(b, self.grid) else { return };
        if tracing() {
            eprintln!("with_map({:?})", m.boxes());
        }
        let ev = self.hist.log_evidence();
        if let Ok(h) = self.hist.clone().with_map(m.clone()) {
            self.hist = h;
            self.hist.check("HistogramFilter::with_map");
            off_obstacles(&self.hist, &m, "HistogramFilter::with_map");
            assert_eq!(self.hist.log_evidence().to_bits(), ev.to_bits());
            assert_eq!(self.hist.map(), &m);
        }
        if let Some(j) = self.joint.as_mut() {
            let ev = j.log_evidence();
            if let Ok(k) = j.clone().with_map(m.clone()) {
                *j = k;
                j.check("JointHistogram::with_map");
                off_obstacles(j, &m, "JointHistogram::with_map");
                assert_eq!(j.log_evidence().to_bits(), ev.to_bits());
            }
        }
    }

    /// A call of the joint histogram, when there is one: a commanded move (`k` = 4), else a
    /// move, a reading or a log-likelihood.
    fn joint_op(&mut self, b: &mut Bytes<'_>, k: u8) {
        let (grid, n, m) = (self.grid, self.n, self.m);
        let Some(j) = self.joint.as_mut() else { return };
        if k == 4 {
            let mv = grid_move(b).commanded();
            let map = j.map().clone();
            commanded(j, &map, "JointHistogram::predict (commanded)", &mv);
            return;
        }
        match k % 3 {
            0 => {
                let mv = grid_move(b);
                step(j, "JointHistogram::predict", &mv, |f| f.predict(&mv));
            }
            1 => {
                let r = reading(b, m);
                step(j, "JointHistogram::update", &r, |f| f.update(&r));
            }
            _ => {
                let v = values(b, n);
                let outside = b.number();
                let like = on_cells(grid, &v, outside);
                step(
                    j,
                    "JointHistogram::update_log_likelihood",
                    &(&v, outside),
                    |f| f.update_log_likelihood(&like),
                );
            }
        }
    }
}

/// Decodes the filters, then runs up to 64 operations while bytes remain.
fn api<const D: usize>(b: &mut Bytes<'_>) {
    let mut filters = Filters::<D>::decode(b);
    for _ in 0..64 {
        if b.is_empty() {
            break;
        }
        let op = b.byte();
        filters.apply(b, op);
    }
}
