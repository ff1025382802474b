//! The exact joint histogram over the agent and `M` objects.

use haptic_core::{
    BayesFilter, Belief, Cell, ContactSensor, Error, EvidenceSource, Grid, GridMarginal, GridMove,
    LogLikelihood, Reading, Result, SlamBelief, WallFactors, motion, try_zeroed,
};

use crate::check_normaliser;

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
    log_evidence: f64,
}

impl<const D: usize> JointHistogram<D> {
    /// The default cell budget: 2^27 cells (1 GiB of `f64`).
    pub const DEFAULT_CELL_BUDGET: u64 = 1 << 27;

    /// Number of cells of the joint table for `n` grid cells and `m` objects (saturating).
    pub fn required_cells(n: usize, m: usize) -> u128 {
        let mut cells: u128 = 1;
        for _ in 0..=m {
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
            log_evidence: 0.0,
        })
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

    /// Fills `levels[M]` with the wall factor of every agent cell and returns the smallest
    /// factor used anywhere in this reading, and the log of the scale taken out of the factors.
    ///
    /// Each group of factors (the wall readings along one axis, one object's contact reading)
    /// is divided by its largest value, so that no product of factors underflows merely
    /// because the sensor's probabilities are tiny (`1e-310`, say); the wall factors are formed
    /// in log space for the same reason. The likelihood of a state is the product of the
    /// scaled factors times `exp(log_scale)`.
    fn prepare_reading(&mut self, reading: &Reading<D>) -> (f64, f64) {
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
        self.grid.for_each_line(|start, outer| {
            let l_outer: f64 = (1..D).map(|k| walls.axis(k)[outer[k]] - max[k]).sum();
            for (f, &lx) in top[start..start + w].iter_mut().zip(walls.axis(0)) {
                *f = (lx - max[0] + l_outer).exp();
            }
        });
        let mut min = top.iter().copied().fold(1.0, f64::min);
        for &r in reading.contacts.iter().flatten() {
            let (near, far, scale) = scaled_contact(self.sensor, r);
            min = min.min(near).min(far);
            log_scale += scale;
        }
        (min, log_scale)
    }

    /// Visits every block with the product of its factors: `visit(block_index, factors)`.
    fn for_each_block_factor(
        &mut self,
        reading: &Reading<D>,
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
                        let (g_near, g_far, _) = scaled_contact(ctx.sensor, r);
                        for (d, s) in dst.iter_mut().zip(src) {
                            *d = s * g_far;
                        }
                        for run in &ctx.runs[ctx.runs_at[o]..ctx.runs_at[o + 1]] {
                            for i in run.clone() {
                                dst[i] = src[i] * g_near;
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
        }
        let ctx = Ctx {
            grid,
            sensor,
            runs: &self.footprint_runs,
            runs_at: &self.footprint_at,
            contacts: &reading.contacts,
        };
        // The table may be moved out by the caller: take the block count from the shape.
        let blocks = n.pow(m as u32);
        descend(m, 0, blocks, &mut self.levels, &ctx, visit);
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
        motion::apply_move(
            grid,
            mv,
            &self.agent_buf,
            &mut self.block_a,
            &mut self.block_b,
        );
        let kept = check_normaliser(self.block_a.iter().sum(), EvidenceSource::Motion)?;
        let inv = 1.0 / kept;
        let n = grid.len();
        for block in self.table.chunks_exact_mut(n) {
            if block.iter().all(|&p| p == 0.0) {
                continue;
            }
            motion::apply_move(grid, mv, block, &mut self.block_a, &mut self.block_b);
            if inv.is_finite() {
                for (t, &s) in block.iter_mut().zip(&self.block_a) {
                    *t = s * inv;
                }
            } else {
                // A subnormal normaliser: its inverse overflows, the quotients do not.
                for (t, &s) in block.iter_mut().zip(&self.block_a) {
                    *t = s / kept;
                }
            }
        }
        self.log_evidence += kept.ln();
        Ok(())
    }

    /// Multiplies every state by the likelihood of the reading. When some factor of the reading
    /// is zero (a perfect sensor), the normaliser is computed in a read-only pass first, so
    /// contradictory readings leave the table untouched.
    fn update(&mut self, reading: &Reading<D>) -> Result<()> {
        reading.ensure_objects(self.num_objects)?;
        if reading.is_empty() {
            return Ok(());
        }
        let n = self.grid.len();
        let (min_factor, log_scale) = self.prepare_reading(reading);
        // Every factor is >= min_factor and the largest cell >= 1 / len, so the normaliser is
        // at least min_factor^(M+1) / len: when that cannot underflow, one pass is safe.
        let floor = min_factor.powi(self.num_objects as i32 + 1) / self.table.len() as f64;
        let mut table = std::mem::take(&mut self.table);
        let z = if floor > 1e-290 {
            let mut z = 0.0;
            self.for_each_block_factor(reading, &mut |b, f| {
                for (t, &l) in table[b * n..(b + 1) * n].iter_mut().zip(f) {
                    *t *= l;
                    z += *t;
                }
            });
            // Cannot fail: z >= floor > 0 by the bound above.
            debug_assert!(z > 0.0 && z.is_finite());
            z
        } else {
            let mut z = 0.0;
            self.for_each_block_factor(reading, &mut |b, f| {
                for (t, &l) in table[b * n..(b + 1) * n].iter().zip(f) {
                    z += t * l;
                }
            });
            if let Err(e) = check_normaliser(z, EvidenceSource::Measurement) {
                self.table = table;
                return Err(e);
            }
            self.for_each_block_factor(reading, &mut |b, f| {
                for (t, &l) in table[b * n..(b + 1) * n].iter_mut().zip(f) {
                    *t *= l;
                }
            });
            z
        };
        haptic_core::logspace::divide_by_normaliser(&mut table, z);
        self.table = table;
        self.log_evidence += z.ln() + log_scale;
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
        let max = haptic_core::logspace::max_log_likelihood(&self.agent_buf, &self.block_b)?;
        let mut z = 0.0;
        for ((f, &l), &p) in self
            .block_a
            .iter_mut()
            .zip(&self.block_b)
            .zip(&self.agent_buf)
        {
            // An agent cell without mass may have any log-likelihood above `max`: its factor
            // must not overflow into `0 * inf` in the table.
            *f = if p == 0.0 { 0.0 } else { (l - max).exp() };
            z += p * *f;
        }
        let z = check_normaliser(z, EvidenceSource::Measurement)?;
        // The factors are at most 1, so `f / z` is finite when `1 / z` is; for a subnormal `z`
        // the table is weighed first and then divided entry by entry.
        let fold = (1.0 / z).is_finite();
        if fold {
            haptic_core::logspace::divide_by_normaliser(&mut self.block_a, z);
        }
        for block in self.table.chunks_exact_mut(grid.len()) {
            for (t, &f) in block.iter_mut().zip(&self.block_a) {
                *t *= f;
            }
        }
        if !fold {
            haptic_core::logspace::divide_by_normaliser(&mut self.table, z);
        }
        self.log_evidence += z.ln() + max;
        Ok(())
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
