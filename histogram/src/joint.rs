//! The exact joint histogram over the agent and `M` objects.

use haptic_core::logspace::flush_subnormal;
use haptic_core::replay::{ScenarioStep, Step};
use haptic_core::{
    BayesFilter, Belief, Cell, ContactSensor, Error, EvidenceSource, Grid, GridMap, GridMarginal,
    GridMove, LogLikelihood, Reading, Result, SlamBelief, WallFactors, motion, try_zeroed,
};

use crate::check_normaliser;

#[cfg(feature = "serde")]
mod checkpoint;

/// The exact Bayes filter over the agent and `M` static objects on a grid of `N` cells, in
/// any dimension `D` (`JointHistogram` alone is the 2D filter).
///
/// The state is the tuple `(A, O_1, ..., O_M)` and the belief a table of `N^(M+1)` masses:
/// the literal implementation of the scenario format, and the ground truth for the other
/// backends. The table is stored as `N^M` contiguous agent blocks, one per object
/// configuration (object 1 varying fastest), so a move is a shift of every block and a reading
/// multiplies each block by a product of per-object factors built incrementally.
///
/// Cost per step: `O(N^(M+1))` time, and the table's memory. The constructor refuses, before
/// allocating, any table over the cell budget ([`Self::DEFAULT_CELL_BUDGET`] = 2^27 cells,
/// 1 GiB, unless set with [`Self::with_cell_budget`]).
///
/// ```
/// use haptic_core::{ContactSensor, Error, Grid2, GridMarginal};
/// use haptic_histogram::JointHistogram;
///
/// // 20x20 cells and 3 objects: 400^4 = 2.56e10 cells, refused without allocating.
/// let u = GridMarginal::uniform(Grid2::new(20, 20)?);
/// let err = JointHistogram::new(u.clone(), vec![u.clone(), u.clone(), u], ContactSensor::perfect(1));
/// assert!(matches!(err, Err(Error::TooLarge { .. })));
/// # Ok::<(), haptic_core::Error>(())
/// ```
#[derive(Clone, Debug)]
pub struct JointHistogram<const D: usize = 2> {
    grid: Grid<D>,
    sensor: ContactSensor,
    num_objects: usize,
    table: Vec<f64>,
    /// `(M + 1) * N` values: the per-level factor products of a measurement.
    levels: Vec<f64>,
    block_a: Vec<f64>,
    block_b: Vec<f64>,
    /// Scratch for the agent marginal in `predict`.
    agent_buf: Vec<f64>,
    walls: WallFactors<D>,
    /// The contact footprint of every object cell as runs of agent indices along x:
    /// `footprint_runs[footprint_at[o]..footprint_at[o + 1]]` for cell `o` (empty without
    /// objects).
    footprint_runs: Vec<std::ops::Range<usize>>,
    footprint_at: Vec<usize>,
    map: GridMap<D>,
    log_evidence: f64,
}

impl<const D: usize> JointHistogram<D> {
    /// The default cell budget: 2^27 cells (1 GiB of `f64`).
    pub const DEFAULT_CELL_BUDGET: u64 = 1 << 27;

    /// Number of cells of the joint table for `n` grid cells and `m` objects (saturating).
    pub fn required_cells(n: usize, m: usize) -> u128 {
        if n <= 1 {
            return n as u128; // 0 or 1 for any number of objects
        }
        // n >= 2 saturates within 128 factors: more objects change nothing.
        let mut cells: u128 = 1;
        for _ in 0..=m.min(128) {
            cells = cells.saturating_mul(n as u128);
        }
        cells
    }

    /// The joint of independent priors, with the default cell budget.
    pub fn new(
        agent_prior: GridMarginal<D>,
        object_priors: Vec<GridMarginal<D>>,
        sensor: ContactSensor,
    ) -> Result<Self> {
        Self::with_cell_budget(
            agent_prior,
            object_priors,
            sensor,
            Self::DEFAULT_CELL_BUDGET,
        )
    }

    /// The joint of independent priors, refusing a table of more than `cell_budget` cells.
    pub fn with_cell_budget(
        agent_prior: GridMarginal<D>,
        object_priors: Vec<GridMarginal<D>>,
        sensor: ContactSensor,
        cell_budget: u64,
    ) -> Result<Self> {
        let grid = agent_prior.grid();
        for p in &object_priors {
            grid.ensure_same(&p.grid())?;
        }
        let n = grid.len();
        let m = object_priors.len();
        let cells = Self::required_cells(n, m);
        if cells > u128::from(cell_budget) || cells > usize::MAX as u128 / 8 {
            return Err(Error::TooLarge {
                cells,
                budget: cell_budget,
                bytes: cells.saturating_mul(8),
            });
        }
        let mut table = try_zeroed(cells as usize, "the joint table")?;
        let blocks = cells as usize / n;
        // Prior: pi_a(a) * prod_m pi_m(o_m), block by block.
        for (b, block) in table.chunks_exact_mut(n).enumerate() {
            let mut w = 1.0;
            let mut rest = b;
            for prior in &object_priors {
                w *= prior.mass()[rest % n];
                rest /= n;
            }
            if w != 0.0 {
                for (t, &pa) in block.iter_mut().zip(agent_prior.mass()) {
                    *t = w * pa;
                }
            }
        }
        debug_assert_eq!(table.len(), blocks * n);
        // Footprints of the object cells, for the measurement update.
        let (mut footprint_runs, mut footprint_at) = (Vec::new(), vec![0]);
        if m > 0 {
            let r = sensor
                .radius()
                .min(grid.dims().into_iter().max().unwrap_or(1)) as i64;
            for o in grid.cells() {
                let ranges = grid.clip(o.0.map(|v| v as i64 - r), o.0.map(|v| v as i64 + r));
                grid.for_each_run_in(&ranges, |run| footprint_runs.push(run));
                footprint_at.push(footprint_runs.len());
            }
        }
        Ok(JointHistogram {
            grid,
            sensor,
            num_objects: m,
            table,
            levels: try_zeroed((m + 1) * n, "measurement factors")?,
            block_a: vec![0.0; n],
            block_b: vec![0.0; n],
            agent_buf: vec![0.0; n],
            walls: WallFactors::new(grid),
            footprint_runs,
            footprint_at,
            map: GridMap::empty(grid),
            log_evidence: 0.0,
        })
    }

    /// The same filter in a known map: every state with the agent or an object on an
    /// occupied cell removed and the table renormalised (the map is prior knowledge, not
    /// evidence); moves stop at or are ruled out by its obstacles ([`GridMove::model`]) and
    /// walls are felt at them. Objects do not block the agent. Meant right after construction.
    /// A map of another grid is [`Error::GridMismatch`]; a table with no mass left is
    /// [`Error::InvalidParameter`]. With an empty map the filter is unchanged.
    pub fn with_map(mut self, map: GridMap<D>) -> Result<Self> {
        self.grid.ensure_same(&map.grid())?;
        if !map.is_empty() {
            let n = self.grid.len();
            let mut table = self.table.clone();
            for (b, block) in table.chunks_exact_mut(n).enumerate() {
                let mut rest = b;
                let blocked = (0..self.num_objects).any(|_| {
                    let o = rest % n;
                    rest /= n;
                    map.is_occupied_index(o)
                });
                if blocked {
                    block.fill(0.0);
                } else {
                    map.clear_occupied(block);
                }
            }
            let z: f64 = table.iter().sum();
            if z.is_nan() || z <= 0.0 {
                return Err(Error::InvalidParameter {
                    name: "prior",
                    reason: "it has no mass with the agent and every object on free cells".into(),
                });
            }
            table.iter_mut().for_each(|t| *t /= z);
            self.table = table;
        }
        self.map = map;
        Ok(self)
    }

    /// The known map (empty unless set by [`JointHistogram::with_map`]).
    pub fn map(&self) -> &GridMap<D> {
        &self.map
    }

    /// The grid.
    pub fn grid(&self) -> Grid<D> {
        self.grid
    }

    /// The sensor.
    pub fn sensor(&self) -> ContactSensor {
        self.sensor
    }

    /// The normalised joint table: index `a + N * (o_1 + N * (o_2 + ...))`.
    pub fn table(&self) -> &[f64] {
        &self.table
    }

    /// The joint probability of one full state.
    pub fn probability(&self, agent: Cell<D>, objects: &[Cell<D>]) -> Result<f64> {
        if objects.len() != self.num_objects {
            return Err(Error::ShapeMismatch {
                what: "object cells",
                expected: self.num_objects,
                found: objects.len(),
            });
        }
        let n = self.grid.len();
        let mut index = 0usize;
        for o in objects.iter().rev().chain(std::iter::once(&agent)) {
            if !self.grid.contains(*o) {
                return Ok(0.0);
            }
            index = index * n + self.grid.index_inside(*o);
        }
        Ok(self.table[index])
    }

    /// Entropy of the full joint in nats.
    pub fn joint_entropy(&self) -> f64 {
        haptic_core::logspace::entropy(&self.table)
    }

    /// Bytes held by the filter's buffers.
    pub fn memory_bytes(&self) -> usize {
        8 * (self.table.len()
            + self.levels.len()
            + self.block_a.len()
            + self.block_b.len()
            + self.agent_buf.len()
            + self.grid.dims().iter().sum::<usize>()
            + 2 * self.footprint_runs.len()
            + self.footprint_at.len())
    }

    /// The agent marginal and every object marginal, in one pass over the table.
    pub fn marginals(&self) -> (GridMarginal<D>, Vec<GridMarginal<D>>) {
        let n = self.grid.len();
        let mut agent = vec![0.0; n];
        let mut objects = vec![vec![0.0; n]; self.num_objects];
        for (b, block) in self.table.chunks_exact(n).enumerate() {
            let mut s = 0.0;
            for (acc, &p) in agent.iter_mut().zip(block) {
                *acc += p;
                s += p;
            }
            let mut rest = b;
            for obj in objects.iter_mut() {
                obj[rest % n] += s;
                rest /= n;
            }
        }
        // Cannot fail: sums of a table that is always normalised (every update divides
        // non-negative finite values by their positive finite sum) are finite, non-negative
        // and have a positive entry.
        let wrap = |w: Vec<f64>| {
            GridMarginal::from_weights(self.grid, w)
                .expect("the joint table is always normalised and non-empty")
        };
        (wrap(agent), objects.into_iter().map(wrap).collect())
    }

    fn agent_mass(&self) -> Vec<f64> {
        let mut agent = vec![0.0; self.grid.len()];
        sum_blocks(&self.table, &mut agent);
        agent
    }

    /// Fills `levels[M]` with the wall factor of every agent cell (its logarithm if `log`) and
    /// returns the log of the scale taken out of the reading's factors, and whether some
    /// linear wall factor fell below the normal range of `f64` from a finite logarithm.
    ///
    /// Each group of factors (the wall readings along one axis, one object's contact reading)
    /// is divided by its largest value, so that no product of factors underflows merely
    /// because the sensor's probabilities are tiny (`1e-310`, say); the wall factors are formed
    /// in log space for the same reason. The likelihood of a state is the product of the
    /// scaled factors times `exp(log_scale)`.
    fn prepare_reading(&mut self, reading: &Reading<D>, log: bool) -> (f64, bool) {
        let n = self.grid.len();
        let w = self.grid.width();
        self.sensor
            .wall_log_factors(self.grid, &reading.walls, &mut self.walls);
        let walls = &self.walls;
        let max: [f64; D] = std::array::from_fn(|k| {
            let m = walls
                .axis(k)
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max);
            // An axis impossible everywhere leaves every factor zero.
            if m.is_finite() { m } else { 0.0 }
        });
        let mut log_scale: f64 = max.iter().sum();
        let top = &mut self.levels[self.num_objects * n..];
        let mut lost = false;
        self.grid.for_each_line(|start, outer| {
            let l_outer: f64 = (1..D).map(|k| walls.axis(k)[outer[k]] - max[k]).sum();
            for (f, &lx) in top[start..start + w].iter_mut().zip(walls.axis(0)) {
                let l = lx - max[0] + l_outer;
                *f = if log { l } else { l.exp() };
                lost |= !log & (*f < f64::MIN_POSITIVE) & (l > f64::NEG_INFINITY);
            }
        });
        if !self.map.is_empty() && !reading.walls.is_empty() {
            let (l, extra) =
                border_wall_factors(&self.map, self.sensor, reading, log_scale, top, log);
            log_scale += extra;
            lost |= l;
        }
        for &r in reading.contacts.iter().flatten() {
            log_scale += scaled_contact(self.sensor, r).2;
        }
        (log_scale, lost)
    }

    /// Visits every block with the product of its factors (their sum, for log factors from
    /// `prepare_reading(.., true)`): `visit(block_index, factors)`.
    fn for_each_block_factor(
        &mut self,
        reading: &Reading<D>,
        log: bool,
        visit: &mut dyn FnMut(usize, &[f64]),
    ) {
        let n = self.grid.len();
        let m = self.num_objects;
        let grid = self.grid;
        let sensor = self.sensor;
        // Recursive descent over objects M..1 (object 1 varies fastest in the block index).
        fn descend<const D: usize>(
            k: usize,
            base: usize,
            stride: usize,
            levels: &mut [f64],
            ctx: &Ctx<'_, D>,
            visit: &mut dyn FnMut(usize, &[f64]),
        ) {
            let n = ctx.grid.len();
            if k == 0 {
                visit(base, &levels[..n]);
                return;
            }
            let reading = ctx.contacts[k - 1];
            for o in 0..n {
                let (lower, upper) = levels.split_at_mut(k * n);
                let src = &upper[..n];
                let dst = &mut lower[(k - 1) * n..];
                match reading {
                    None => dst.copy_from_slice(src),
                    Some(r) => {
                        let (g_near, g_far, log_scale) = scaled_contact(ctx.sensor, r);
                        if ctx.log {
                            // From the logs of the probabilities, not of the scaled ratios
                            // (which may be subnormal, with fewer digits).
                            let ln = |contact| ctx.sensor.likelihood(r, contact).ln() - log_scale;
                            let (g_near, g_far) = (ln(true), ln(false));
                            for (d, s) in dst.iter_mut().zip(src) {
                                *d = s + g_far;
                            }
                            for run in &ctx.runs[ctx.runs_at[o]..ctx.runs_at[o + 1]] {
                                for i in run.clone() {
                                    dst[i] = src[i] + g_near;
                                }
                            }
                        } else {
                            for (d, &s) in dst.iter_mut().zip(src) {
                                *d = s * g_far;
                            }
                            for run in &ctx.runs[ctx.runs_at[o]..ctx.runs_at[o + 1]] {
                                for i in run.clone() {
                                    dst[i] = src[i] * g_near;
                                }
                            }
                        }
                    }
                }
                let sub = stride / n;
                descend(k - 1, base + o * sub, sub, &mut levels[..k * n], ctx, visit);
            }
        }
        struct Ctx<'a, const D: usize> {
            grid: Grid<D>,
            sensor: ContactSensor,
            runs: &'a [std::ops::Range<usize>],
            runs_at: &'a [usize],
            contacts: &'a [Option<bool>],
            log: bool,
        }
        let ctx = Ctx {
            grid,
            sensor,
            runs: &self.footprint_runs,
            runs_at: &self.footprint_at,
            contacts: &reading.contacts,
            log,
        };
        // The table may be moved out by the caller: take the block count from the shape.
        let blocks = n.pow(m as u32);
        descend(m, 0, blocks, &mut self.levels, &ctx, visit)
    }

    /// The exact update in log space, for readings whose linear products lose precision: each
    /// state's `ln(mass) + ln(likelihood)` is shifted by the largest, so the largest posterior
    /// term is 1. Returns the log of the normaliser (without the reading's scale), or
    /// `ZeroEvidence` with the table untouched.
    fn update_in_log_space(&mut self, reading: &Reading<D>, table: &mut [f64]) -> Result<f64> {
        let n = self.grid.len();
        let mut c = f64::NEG_INFINITY;
        self.for_each_block_factor(reading, true, &mut |b, f| {
            for (&t, &l) in table[b * n..(b + 1) * n].iter().zip(f) {
                if t > 0.0 {
                    c = c.max(t.ln() + l);
                }
            }
        });
        if c == f64::NEG_INFINITY {
            return Err(Error::ZeroEvidence {
                during: EvidenceSource::Measurement,
            });
        }
        let mut z = 0.0;
        self.for_each_block_factor(reading, true, &mut |b, f| {
            for (t, &l) in table[b * n..(b + 1) * n].iter_mut().zip(f) {
                if *t > 0.0 {
                    *t = (t.ln() + l - c).exp();
                    z += *t;
                }
            }
        });
        // z >= 1: the largest term is exactly 1.
        table.iter_mut().for_each(|t| *t = flush_subnormal(*t / z));
        Ok(c + z.ln())
    }
}

/// The likelihoods of a contact reading `r` with and without contact, divided by the larger
/// of the two (unless both are zero), and the log of that divisor (0 if both are zero).
fn scaled_contact(sensor: ContactSensor, r: bool) -> (f64, f64, f64) {
    let (near, far) = (sensor.likelihood(r, true), sensor.likelihood(r, false));
    let m = near.max(far);
    if m > 0.0 {
        (near / m, far / m, m.ln())
    } else {
        (near, far, 0.0)
    }
}

/// The smallest positive value (`inf` if none), in four independent lanes of selects (not
/// `f64::min`, whose NaN rule keeps a fold serial), so that the pass vectorises.
fn smallest_positive(values: &[f64]) -> f64 {
    let pick = |acc: f64, v: f64| {
        let v = if v > 0.0 { v } else { f64::INFINITY };
        if v < acc { v } else { acc }
    };
    let mut lanes = [f64::INFINITY; 4];
    let mut quads = values.chunks_exact(4);
    for q in quads.by_ref() {
        for j in 0..4 {
            lanes[j] = pick(lanes[j], q[j]);
        }
    }
    let rest = quads
        .remainder()
        .iter()
        .fold(f64::INFINITY, |acc, &v| pick(acc, v));
    lanes.into_iter().fold(rest, pick)
}

/// `out = sum of the agent blocks of the table` (the agent marginal).
fn sum_blocks(table: &[f64], out: &mut [f64]) {
    out.fill(0.0);
    for block in table.chunks_exact(out.len()) {
        for (acc, &p) in out.iter_mut().zip(block) {
            *acc += p;
        }
    }
}

impl<const D: usize> Belief<D> for JointHistogram<D> {
    type State = Cell<D>;

    fn frame(&self) -> haptic_core::GridFrame<D> {
        haptic_core::GridFrame::unit(self.grid())
    }

    fn map_estimate(&self) -> Cell<D> {
        self.grid
            .cell_inside(haptic_core::argmax(&self.agent_mass()))
    }

    fn entropy(&self) -> f64 {
        haptic_core::logspace::entropy(&self.agent_mass())
    }

    fn log_evidence(&self) -> f64 {
        self.log_evidence
    }

    // Cannot fail, as in `marginals`.
    fn marginal(&self) -> GridMarginal<D> {
        GridMarginal::from_weights(self.grid, self.agent_mass())
            .expect("the joint table is always normalised and non-empty")
    }
}

impl<const D: usize> SlamBelief<D> for JointHistogram<D> {
    fn num_objects(&self) -> usize {
        self.num_objects
    }

    fn object_marginal(&self, index: usize) -> Result<GridMarginal<D>> {
        if index >= self.num_objects {
            return Err(Error::NoSuchObject {
                index,
                count: self.num_objects,
            });
        }
        let n = self.grid.len();
        let stride = n.pow(index as u32);
        let mut w = vec![0.0; n];
        for (b, block) in self.table.chunks_exact(n).enumerate() {
            w[(b / stride) % n] += block.iter().sum::<f64>();
        }
        GridMarginal::from_weights(self.grid, w)
    }

    fn object_marginals(&self) -> Result<Vec<GridMarginal<D>>> {
        Ok(self.marginals().1)
    }
}

/// Sets the agent's wall factors (`top`, scaled by `exp(-log_scale)`, logs if `log`) at the
/// cells next to an obstacle, where the reading is not the room's. A factor that would exceed 1
/// (a cell that touches two opposite sides) moves the scale: returns whether a factor fell below
/// the normal range, and what was added to the log scale.
fn border_wall_factors<const D: usize>(
    map: &GridMap<D>,
    sensor: ContactSensor,
    reading: &Reading<D>,
    log_scale: f64,
    top: &mut [f64],
    log: bool,
) -> (bool, f64) {
    let border = map.border_cells();
    let high = border
        .iter()
        .map(|b| sensor.wall_log_likelihood_on(map, &reading.walls, b.cell) - log_scale)
        .fold(0.0, f64::max);
    if high > 0.0 {
        // Rescale every factor so that the largest is 1 again.
        for f in top.iter_mut() {
            *f = if log { *f - high } else { *f * (-high).exp() };
        }
    }
    let mut lost = false;
    for b in border {
        let l = sensor.wall_log_likelihood_on(map, &reading.walls, b.cell) - log_scale - high;
        let f = if log { l } else { l.exp() };
        lost |= !log & (f < f64::MIN_POSITIVE) & (l > f64::NEG_INFINITY);
        top[b.index] = f;
    }
    (lost, high)
}

/// Below this fraction of mass kept by a move, the joint table normalises by its own moved sum
/// (see [`JointHistogram::predict`]).
const TINY_KEPT: f64 = 1e-280;

impl<const D: usize> BayesFilter<D> for JointHistogram<D> {
    type Control = GridMove<D>;
    type Measurement = Reading<D>;

    /// Moves the agent in every block. The mass kept is checked on the agent marginal first,
    /// so an impossible move leaves the table untouched.
    fn predict(&mut self, mv: &GridMove<D>) -> Result<()> {
        if mv.is_identity() {
            return Ok(());
        }
        let grid = self.grid;
        sum_blocks(&self.table, &mut self.agent_buf);
        motion::apply_move_on(
            &self.map,
            mv,
            &self.agent_buf,
            &mut self.block_a,
            &mut self.block_b,
        )?;
        let mut kept = check_normaliser(self.block_a.iter().sum(), EvidenceSource::Motion)?;
        let n = grid.len();
        if kept < TINY_KEPT {
            // So little is kept that the moved entries are far below the normal range, where
            // each product rounds by up to half the smallest subnormal: the agent marginal's
            // sum is then not the table's. Normalise by the table's own moved sum, formed in a
            // read-only pass so that a sum rounded to zero leaves the table as it was.
            let mut total = 0.0;
            for block in self.table.chunks_exact(n) {
                if block.iter().any(|&p| p != 0.0) {
                    motion::apply_move_on(
                        &self.map,
                        mv,
                        block,
                        &mut self.block_a,
                        &mut self.block_b,
                    )?;
                    total += self.block_a.iter().sum::<f64>();
                }
            }
            kept = check_normaliser(total, EvidenceSource::Motion)?;
        }
        let inv = 1.0 / kept;
        for block in self.table.chunks_exact_mut(n) {
            if block.iter().all(|&p| p == 0.0) {
                continue;
            }
            // Cannot fail: the buffers are as long as in the call above, which succeeded.
            motion::apply_move_on(&self.map, mv, block, &mut self.block_a, &mut self.block_b)?;
            if inv.is_finite() {
                for (t, &s) in block.iter_mut().zip(&self.block_a) {
                    *t = flush_subnormal(s * inv);
                }
            } else {
                // A subnormal normaliser: its inverse overflows, the quotients do not.
                for (t, &s) in block.iter_mut().zip(&self.block_a) {
                    *t = flush_subnormal(s / kept);
                }
            }
        }
        self.log_evidence += kept.ln();
        Ok(())
    }

    /// Multiplies every state by the likelihood of the reading. The normaliser is computed in a
    /// read-only pass first, so contradictory readings leave the table untouched; products
    /// that would fall below the normal range of `f64` (tiny sensor probabilities or masses)
    /// are formed in log space instead, so any finite positive evidence gives the exact
    /// posterior and log evidence.
    fn update(&mut self, reading: &Reading<D>) -> Result<()> {
        reading.ensure_objects(self.num_objects)?;
        if reading.is_empty() {
            return Ok(());
        }
        let n = self.grid.len();
        let (log_scale, walls_lost) = self.prepare_reading(reading, false);
        let mut table = std::mem::take(&mut self.table);
        // One pass suffices when no product can be zero or leave the normal range: every
        // state's likelihood is at least the product `min_factor` of each group's smallest
        // factor (each group scaled to a largest of 1), and every mass is 0 or at least
        // `min_mass`. The normaliser is then positive, and the table can be weighed in place.
        let m = self.num_objects;
        // The smallest factor, and the smallest positive one, of each group, multiplied up.
        let top = &self.levels[m * n..];
        let smallest = |positive: bool| {
            let min = |acc: f64, f: f64| {
                if positive && f == 0.0 {
                    acc
                } else {
                    acc.min(f)
                }
            };
            let walls = top.iter().copied().fold(1.0, min);
            reading.contacts.iter().flatten().fold(walls, |acc, &r| {
                let (near, far, _) = scaled_contact(self.sensor, r);
                acc * min(min(1.0, near), far)
            })
        };
        let (min_factor, min_positive_factor) = (smallest(false), smallest(true));
        let min_mass = smallest_positive(&table);
        if !walls_lost && min_mass * min_factor >= f64::MIN_POSITIVE {
            let mut z = 0.0;
            self.for_each_block_factor(reading, false, &mut |b, f| {
                for (t, &l) in table[b * n..(b + 1) * n].iter_mut().zip(f) {
                    *t *= l;
                    z += *t;
                }
            });
            haptic_core::logspace::divide_by_normaliser(&mut table, z);
            self.table = table;
            self.log_evidence += z.ln() + log_scale;
            return Ok(());
        }
        // Otherwise a read-only pass first, so that a contradiction or a loss of precision
        // leaves the table as it was.
        let (mut z, mut lost) = (0.0, walls_lost);
        // A product of positive factors can underflow only if the smallest can.
        let factors_lost = min_positive_factor < f64::MIN_POSITIVE;
        self.for_each_block_factor(reading, false, &mut |b, f| {
            for (&t, &l) in table[b * n..(b + 1) * n].iter().zip(f) {
                let v = t * l;
                lost |= haptic_core::logspace::product_lost(v, t, l);
                z += v;
            }
        });
        let log_z = if !lost && !factors_lost && z > 0.0 && z.is_finite() {
            self.for_each_block_factor(reading, false, &mut |b, f| {
                for (t, &l) in table[b * n..(b + 1) * n].iter_mut().zip(f) {
                    *t *= l;
                }
            });
            haptic_core::logspace::divide_by_normaliser(&mut table, z);
            z.ln()
        } else {
            // Tiny products (or a contradiction): the exact pass in log space.
            self.prepare_reading(reading, true);
            match self.update_in_log_space(reading, &mut table) {
                Ok(log_z) => log_z,
                Err(e) => {
                    self.table = table;
                    return Err(e);
                }
            }
        };
        self.table = table;
        self.log_evidence += log_z + log_scale;
        Ok(())
    }

    /// Multiplies every state by `exp(likelihood(agent cell))`: a measurement of the agent
    /// alone. The factors and the normaliser come from the agent marginal first, so a NaN or
    /// `+inf` log-likelihood, or evidence impossible under every state, leaves the table
    /// untouched.
    fn update_log_likelihood<L>(&mut self, likelihood: &L) -> Result<()>
    where
        L: LogLikelihood<Cell<D>> + Sync + ?Sized,
    {
        let grid = self.grid;
        sum_blocks(&self.table, &mut self.agent_buf);
        let logs = &mut self.block_b;
        grid.for_each_cell(|i, c| logs[i] = likelihood.log_likelihood(&c));
        // The agent's posterior, exact whatever the magnitudes (see `weigh_logs_in_place`).
        let (z, shift) =
            haptic_core::logspace::weigh_logs_in_place(&self.agent_buf, &mut self.block_b)?;
        let z = check_normaliser(z, EvidenceSource::Measurement)?;
        haptic_core::logspace::divide_by_normaliser(&mut self.block_b, z);
        // Each state keeps its share of its agent cell: `t' = (t / agent) * agent'`, a
        // conditional in [0, 1] times a posterior, so nothing overflows or underflows that
        // the posterior can hold.
        for block in self.table.chunks_exact_mut(grid.len()) {
            for ((t, &a), &post) in block.iter_mut().zip(&self.agent_buf).zip(&self.block_b) {
                if *t > 0.0 {
                    *t = flush_subnormal((*t / a).min(1.0) * post);
                }
            }
        }
        self.log_evidence += z.ln() + shift;
        Ok(())
    }
}

/// A scenario's step is the move, then the reading, by the filter's own sensor (`sensor` is not
/// used).
impl<const D: usize> ScenarioStep<D> for JointHistogram<D> {
    fn apply_step(&mut self, step: &Step<D>, _sensor: ContactSensor) -> Result<()> {
        self.predict(&step.motion)?;
        self.update(&step.reading)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::Grid2;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1e-300)
    }

    fn faint(p: f64, objects: usize) -> JointHistogram {
        let u = GridMarginal::uniform(Grid2::new(3, 1).unwrap());
        let sensor = ContactSensor::new(0, p, p).unwrap();
        JointHistogram::new(u.clone(), vec![u; objects], sensor).unwrap()
    }

    #[test]
    fn smallest_positive_skips_zeros() {
        assert_eq!(
            smallest_positive(&[0.0, 3.0, 0.5, 0.0, 2.0, 0.25, 0.0]),
            0.25
        );
        assert_eq!(smallest_positive(&[0.0; 5]), f64::INFINITY);
        assert_eq!(
            smallest_positive(&[f64::MIN_POSITIVE, 1.0]),
            f64::MIN_POSITIVE
        );
    }

    #[test]
    fn required_cells_saturates_at_once() {
        assert_eq!(JointHistogram::<2>::required_cells(3, 2), 27);
        assert_eq!(JointHistogram::<2>::required_cells(0, 5), 0);
        // Would take forever one multiplication at a time past saturation.
        assert_eq!(
            JointHistogram::<2>::required_cells(2, usize::MAX),
            u128::MAX
        );
        assert_eq!(JointHistogram::<2>::required_cells(1, usize::MAX), 1);
        assert_eq!(JointHistogram::<2>::required_cells(2, 126), 1 << 127);
    }

    #[test]
    fn tiny_sensor_probabilities_give_the_exact_posterior() {
        for p in [1e-300, 1e-310] {
            let mut j = faint(p, 0);
            let both = Reading::walls([Some(true), Some(true), None, None]);
            j.predict(&GridMove::shift(1, 0)).unwrap();
            j.update(&both).unwrap();
            j.update(&both).unwrap();
            for (m, e) in j.agent_marginal().mass().iter().zip([0.0, 0.5, 0.5]) {
                assert!(close(*m, e));
            }
            let ev = 4.0 * p.ln() + (2.0f64 / 3.0).ln();
            assert!(close(j.log_evidence(), ev), "{} vs {ev}", j.log_evidence());
            // With an object: a contact reading of likelihood p whatever the state.
            let mut j = faint(p, 1);
            let mut reading = Reading::walls([Some(true), None, None, None]);
            reading.contacts = vec![Some(true)];
            j.update(&reading).unwrap();
            j.update(&reading).unwrap();
            for (m, o) in j
                .agent_marginal()
                .mass()
                .iter()
                .zip(j.object_marginal(0).unwrap().mass())
            {
                assert!(close(*m, 1.0 / 3.0) && close(*o, 1.0 / 3.0));
            }
            assert!(close(j.log_evidence(), 4.0 * p.ln()));
        }
    }

    #[test]
    fn a_true_contradiction_is_still_zero_evidence() {
        let mut j = faint(0.0, 1);
        j.predict(&GridMove::shift(1, 0)).unwrap();
        let (before, ev) = (j.agent_marginal(), j.log_evidence());
        let mut reading = Reading::walls([Some(true), None, None, None]);
        reading.contacts = vec![None];
        assert!(matches!(
            j.update(&reading),
            Err(Error::ZeroEvidence {
                during: EvidenceSource::Measurement
            })
        ));
        reading = Reading::contacts(vec![Some(true)]);
        assert!(j.update(&reading).is_err());
        assert_eq!(j.agent_marginal(), before);
        assert_eq!(j.log_evidence(), ev);
    }
}
