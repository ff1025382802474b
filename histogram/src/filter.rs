//! The agent-only grid histogram filter.

use haptic_core::replay::{ScenarioStep, Step};
use haptic_core::{
    BayesFilter, Belief, Cell, ContactSensor, Error, EvidenceSource, Grid, GridMap, GridMarginal,
    GridMove, LogLikelihood, Reading, Result, SlamBelief, WallFactors, WallReadings, motion,
    try_zeroed,
};

use crate::check_normaliser;

#[cfg(feature = "serde")]
mod checkpoint;

/// Histogram filter for the agent alone on a grid of dimension `D` (pure localisation).
/// `HistogramFilter` alone is the 2D filter.
///
/// The belief is a normalised mass per cell. `predict` applies a measured [`GridMove`]
/// (whole-cell shift, then the optional 3^D noise kernel; mass leaving the grid is dropped and
/// counted as evidence), `update` a wall [`Reading`] (it tracks no objects, so the reading must
/// have no contact entries), and [`HistogramFilter::update_log_likelihood`] any per-cell
/// measurement model. Every step is exact; none allocates.
///
/// ```
/// use haptic_core::{BayesFilter, Belief, Cell, ContactSensor, Grid2, GridMarginal, GridMove, Reading};
/// use haptic_histogram::HistogramFilter;
///
/// let grid = Grid2::new(5, 1)?;
/// let mut f = HistogramFilter::new(GridMarginal::uniform(grid), ContactSensor::perfect(0))?;
/// f.predict(&GridMove::shift(-2, 0))?;                    // two cells left: 3 of 5 cells remain
/// f.update(&Reading::walls([Some(false), None, None, None]))?; // not at the left wall
/// assert_eq!(f.map_estimate(), Cell::new(1, 0));
/// assert!((f.log_evidence() - (3.0f64 / 5.0 * 2.0 / 3.0).ln()).abs() < 1e-12);
/// # Ok::<(), haptic_core::Error>(())
/// ```
///
/// In 3D, a hand in a 4 x 4 x 3 box that feels the floor:
///
/// ```
/// use haptic_core::{BayesFilter, Belief, Cell, ContactSensor, Grid3, GridMarginal, GridMove, Reading, WallReadings};
/// use haptic_histogram::HistogramFilter;
///
/// let grid = Grid3::new(4, 4, 3)?;
/// let mut f = HistogramFilter::new(GridMarginal::uniform(grid), ContactSensor::perfect(0))?;
/// f.predict(&GridMove::by([0, 0, -2]))?; // two cells down: only z = 0 remains possible
/// let floor = WallReadings([[None; 2], [None; 2], [Some(true), None]]);
/// f.update(&Reading::of_walls(floor))?;  // consistent: nothing changes
/// assert_eq!(f.marginal().axis_marginal(2), vec![1.0, 0.0, 0.0]);
/// assert!((f.log_evidence() - (1.0f64 / 3.0).ln()).abs() < 1e-12);
/// # Ok::<(), haptic_core::Error>(())
/// ```
#[derive(Clone, Debug)]
pub struct HistogramFilter<const D: usize = 2> {
    grid: Grid<D>,
    sensor: ContactSensor,
    mass: Vec<f64>,
    scratch: Vec<f64>,
    scratch2: Vec<f64>,
    walls: WallFactors<D>,
    map: GridMap<D>,
    log_evidence: f64,
}

impl<const D: usize> HistogramFilter<D> {
    /// A filter starting from `prior`, reading walls with `sensor`.
    pub fn new(prior: GridMarginal<D>, sensor: ContactSensor) -> Result<Self> {
        let grid = prior.grid();
        let n = grid.len();
        let scratch = try_zeroed(n, "histogram scratch")?;
        let scratch2 = try_zeroed(n, "histogram scratch")?;
        Ok(HistogramFilter {
            grid,
            sensor,
            mass: prior.into_mass(),
            scratch,
            scratch2,
            walls: WallFactors::new(grid),
            map: GridMap::empty(grid),
            log_evidence: 0.0,
        })
    }

    /// The same filter in a known map: the belief restricted to the map's free cells and
    /// renormalised (the map is prior knowledge, not evidence), moves that stop at or are ruled
    /// out by its obstacles ([`GridMove::model`]), and walls felt at them. Meant right after
    /// [`HistogramFilter::new`]. A map of another grid is [`Error::GridMismatch`]; a belief
    /// with no mass on a free cell is [`Error::InvalidParameter`]. With an empty map the filter
    /// is unchanged.
    ///
    /// ```
    /// use haptic_core::{BayesFilter, Belief, Cell, ContactSensor, Grid2, GridMap, GridMarginal, GridMove, Reading};
    /// use haptic_histogram::HistogramFilter;
    ///
    /// // A 6 x 1 corridor with an obstacle at x = 4.
    /// let grid = Grid2::new(6, 1)?;
    /// let map = GridMap::from_boxes(grid, &[(Cell::new(4, 0), Cell::new(4, 0))])?;
    /// let mut f = HistogramFilter::new(GridMarginal::uniform(grid), ContactSensor::perfect(0))?
    ///     .with_map(map)?;
    /// // Pushed ten cells left, the agent is at the left wall whatever its start...
    /// f.predict(&GridMove::commanded_by([-10, 0]))?;
    /// // ...unless it started right of the obstacle, where it is stopped at x = 5.
    /// f.update(&Reading::walls([Some(true), None, None, None]))?; // it feels the left: x = 0 or 5
    /// assert!((f.marginal().at(Cell::new(0, 0)) - 0.8).abs() < 1e-12);
    /// assert!((f.marginal().at(Cell::new(5, 0)) - 0.2).abs() < 1e-12);
    /// // Nothing was dropped: the move kept all the mass, the reading was certain.
    /// assert!(f.log_evidence().abs() < 1e-12);
    /// # Ok::<(), haptic_core::Error>(())
    /// ```
    pub fn with_map(mut self, map: GridMap<D>) -> Result<Self> {
        self.grid.ensure_same(&map.grid())?;
        if !map.is_empty() {
            let restricted = map.restrict(&self.marginal())?;
            self.mass = restricted.into_mass();
        }
        self.map = map;
        Ok(self)
    }

    /// The known map (empty unless set by [`HistogramFilter::with_map`]).
    pub fn map(&self) -> &GridMap<D> {
        &self.map
    }

    /// The grid.
    pub fn grid(&self) -> Grid<D> {
        self.grid
    }

    /// The sensor used for wall readings.
    pub fn sensor(&self) -> ContactSensor {
        self.sensor
    }

    /// The normalised masses (x fastest), without copying.
    pub fn mass(&self) -> &[f64] {
        &self.mass
    }

    /// Normalises the candidate in `scratch` and swaps it in, or leaves the belief untouched.
    fn commit(&mut self, z: f64, log_scale: f64, during: EvidenceSource) -> Result<()> {
        let z = check_normaliser(z, during)?;
        haptic_core::logspace::divide_by_normaliser(&mut self.scratch, z);
        std::mem::swap(&mut self.mass, &mut self.scratch);
        self.log_evidence += z.ln() + log_scale;
        Ok(())
    }

    /// Multiplies the belief by a per-cell likelihood (x fastest, one non-negative finite value
    /// per cell) and renormalises. Any likelihood that is positive somewhere in the belief's
    /// support, however small, gives the exact posterior and log evidence.
    pub fn update_likelihoods(&mut self, likelihood: &[f64]) -> Result<()> {
        let ln_z = haptic_core::logspace::bayes_rule(&self.mass, &mut self.scratch, likelihood)?;
        std::mem::swap(&mut self.mass, &mut self.scratch);
        self.log_evidence += ln_z;
        Ok(())
    }

    /// Multiplies the belief by `exp(logs[i])` per cell (x fastest) and renormalises: the slice
    /// form of [`BayesFilter::update_log_likelihood`], for log-likelihoods computed ahead.
    /// NaN or `+inf` is [`haptic_core::Error::InvalidLikelihood`], `-inf` everywhere in the
    /// belief's support [`haptic_core::Error::ZeroEvidence`], a slice of the wrong length
    /// [`haptic_core::Error::ShapeMismatch`]; the belief is then unchanged.
    pub fn update_log_likelihoods(&mut self, logs: &[f64]) -> Result<()> {
        let (z, max) = haptic_core::logspace::weigh_log_slice(&self.mass, logs, &mut self.scratch)?;
        self.commit(z, max, EvidenceSource::Measurement)
    }

    /// The wall update in log space, for when the linear products underflow: fills `scratch`
    /// with the log of each cell's wall likelihood, then weighs the belief by it.
    fn weigh_walls_in_log_space(&mut self, readings: &WallReadings<D>) -> Result<(f64, f64)> {
        self.sensor
            .wall_log_factors(self.grid, readings, &mut self.walls);
        let w = self.grid.width();
        let walls = &self.walls;
        let logs = &mut self.scratch;
        let fx = walls.axis(0);
        self.grid.for_each_line(|start, outer| {
            let l_outer: f64 = (1..D).map(|k| walls.axis(k)[outer[k]]).sum();
            for (l, &fx) in logs[start..start + w].iter_mut().zip(fx) {
                *l = fx + l_outer;
            }
        });
        for b in self.map.border_cells() {
            logs[b.index] = self
                .sensor
                .wall_log_likelihood_on(&self.map, readings, b.cell);
        }
        haptic_core::logspace::weigh_logs_in_place(&self.mass, &mut self.scratch)
    }
}

impl<const D: usize> Belief<D> for HistogramFilter<D> {
    type State = Cell<D>;

    fn frame(&self) -> haptic_core::GridFrame<D> {
        haptic_core::GridFrame::unit(self.grid())
    }

    fn map_estimate(&self) -> Cell<D> {
        self.grid.cell_inside(haptic_core::argmax(&self.mass))
    }

    fn entropy(&self) -> f64 {
        haptic_core::logspace::entropy(&self.mass)
    }

    fn log_evidence(&self) -> f64 {
        self.log_evidence
    }

    // Cannot fail: the mass is the validated prior or non-negative finite values divided by
    // their positive finite sum (`commit`), so it is finite, non-negative, with a positive entry.
    fn marginal(&self) -> GridMarginal<D> {
        GridMarginal::from_weights(self.grid, self.mass.clone())
            .expect("the filter's mass is always normalised and non-empty")
    }
}

/// A localisation filter is a SLAM belief with no objects, so generic SLAM code can drive it.
impl<const D: usize> SlamBelief<D> for HistogramFilter<D> {
    fn num_objects(&self) -> usize {
        0
    }

    fn object_marginal(&self, index: usize) -> Result<GridMarginal<D>> {
        Err(Error::NoSuchObject { index, count: 0 })
    }
}

impl<const D: usize> BayesFilter<D> for HistogramFilter<D> {
    type Control = GridMove<D>;
    type Measurement = Reading<D>;

    fn predict(&mut self, mv: &GridMove<D>) -> Result<()> {
        if mv.is_identity() {
            return Ok(());
        }
        motion::apply_move_on(
            &self.map,
            mv,
            &self.mass,
            &mut self.scratch,
            &mut self.scratch2,
        )?;
        let z = self.scratch.iter().sum();
        self.commit(z, 0.0, EvidenceSource::Motion)
    }

    fn update(&mut self, reading: &Reading<D>) -> Result<()> {
        reading.ensure_objects(0)?;
        if reading.walls.is_empty() {
            return Ok(());
        }
        if !self
            .sensor
            .wall_factors(self.grid, &reading.walls, &mut self.walls)
        {
            // Factors below the normal range: the products in log space.
            let (z, max) = self.weigh_walls_in_log_space(&reading.walls)?;
            return self.commit(z, max, EvidenceSource::Measurement);
        }
        let w = self.grid.width();
        let walls = &self.walls;
        let (mass, scratch) = (&self.mass, &mut self.scratch);
        let fx = walls.axis(0);
        let (mut z, mut lost) = (0.0, false);
        // The cells next to an obstacle, whose reading is not the room's: per line, after its
        // separable products.
        let (map, sensor) = (&self.map, self.sensor);
        let mut border = map.border_cells().iter().peekable();
        self.grid.for_each_line(|start, outer| {
            let f_outer: f64 = (1..D).map(|k| walls.axis(k)[outer[k]]).product();
            // Whether the outer factors are positive (exact, as every factor is: their product
            // may still underflow).
            let outer_positive = (1..D).all(|k| walls.axis(k)[outer[k]] > 0.0);
            let srow = &mut scratch[start..start + w];
            // A local sum and flag per line: running values captured by the closure would live
            // in memory and serialise the loop on store-to-load latency.
            let (mut line, mut line_lost) = (0.0, false);
            for ((s, &p), &fx) in srow.iter_mut().zip(&mass[start..start + w]).zip(fx) {
                *s = p * fx * f_outer;
                line_lost |= (*s < f64::MIN_POSITIVE) & (p > 0.0) & (fx > 0.0) & outer_positive;
                line += *s;
            }
            let mut fixed = false;
            while let Some(b) = border.next_if(|b| b.index < start + w) {
                let l = sensor.wall_likelihood_on(map, &reading.walls, b.cell);
                let p = mass[b.index];
                scratch[b.index] = p * l;
                line_lost |= (scratch[b.index] < f64::MIN_POSITIVE) & (p > 0.0) & (l > 0.0);
                fixed = true;
            }
            if fixed {
                line = scratch[start..start + w].iter().sum();
            }
            z += line;
            lost |= line_lost;
        });
        if !lost && z > 0.0 {
            return self.commit(z, 0.0, EvidenceSource::Measurement);
        }
        // Products below the normal range (or a contradiction): redo them in log space.
        let (z, max) = self.weigh_walls_in_log_space(&reading.walls)?;
        self.commit(z, max, EvidenceSource::Measurement)
    }

    /// Multiplies the belief by `exp(likelihood.log_likelihood(cell))` and renormalises.
    ///
    /// `-inf` marks an impossible cell; NaN or `+inf` is rejected. Log-likelihoods are shifted
    /// by their maximum over the belief's support before exponentiating, so large magnitudes
    /// neither overflow nor underflow.
    fn update_log_likelihood<L>(&mut self, likelihood: &L) -> Result<()>
    where
        L: LogLikelihood<Cell<D>> + Sync + ?Sized,
    {
        let logs = &mut self.scratch;
        self.grid
            .for_each_cell(|i, c| logs[i] = likelihood.log_likelihood(&c));
        let (z, max) = haptic_core::logspace::weigh_logs_in_place(&self.mass, &mut self.scratch)?;
        self.commit(z, max, EvidenceSource::Measurement)
    }
}

/// A scenario's step is the move, then the reading, by the filter's own sensor (`sensor` is not
/// used).
impl<const D: usize> ScenarioStep<D> for HistogramFilter<D> {
    fn apply_step(&mut self, step: &Step<D>, _sensor: ContactSensor) -> Result<()> {
        self.predict(&step.motion)?;
        self.update(&step.reading)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::Grid2;

    fn corridor(n: usize) -> HistogramFilter {
        let g = Grid2::new(n, 1).unwrap();
        HistogramFilter::new(
            GridMarginal::uniform(g),
            ContactSensor::new(0, 0.9, 0.1).unwrap(),
        )
        .unwrap()
    }

    #[test]
    fn log_likelihoods_by_slice_are_the_per_cell_update() {
        let mut by_cell = corridor(5);
        by_cell.predict(&GridMove::shift(1, 0)).unwrap();
        let mut by_slice = by_cell.clone();
        let model = |c: &Cell| {
            if c.x() == 2 {
                f64::NEG_INFINITY
            } else {
                -700.0 - 3.0 * c.x() as f64
            }
        };
        let logs: Vec<f64> = (0..5).map(|x| model(&Cell::new(x, 0))).collect();
        by_cell.update_log_likelihood(&model).unwrap();
        by_slice.update_log_likelihoods(&logs).unwrap();
        assert_eq!(by_cell.mass(), by_slice.mass());
        assert_eq!(by_cell.log_evidence(), by_slice.log_evidence());
        assert_eq!(by_slice.mass()[2], 0.0);
        let (mass, ev) = (by_slice.mass().to_vec(), by_slice.log_evidence());
        assert!(matches!(
            by_slice.update_log_likelihoods(&logs[1..]),
            Err(Error::ShapeMismatch { .. })
        ));
        assert!(matches!(
            by_slice.update_log_likelihoods(&[0.0, f64::NAN, 0.0, 0.0, 0.0]),
            Err(Error::InvalidLikelihood { index: 1, .. })
        ));
        assert!(matches!(
            by_slice.update_log_likelihoods(&[f64::NEG_INFINITY; 5]),
            Err(Error::ZeroEvidence { .. })
        ));
        assert!(by_slice.mass() == &mass[..] && by_slice.log_evidence() == ev);
    }

    #[test]
    fn failed_updates_leave_the_belief_unchanged() {
        let mut f = corridor(4);
        f.predict(&GridMove::shift(1, 0)).unwrap();
        let (before, ev) = (f.mass().to_vec(), f.log_evidence());
        assert!(matches!(
            f.predict(&GridMove::shift(4, 0)),
            Err(Error::ZeroEvidence {
                during: EvidenceSource::Motion
            })
        ));
        assert!(f.update_likelihoods(&[0.0, 0.0, 0.0, 0.0]).is_err());
        assert!(matches!(
            f.update_likelihoods(&[1.0, f64::NAN, 1.0, 1.0]),
            Err(Error::InvalidLikelihood { index: 1, .. })
        ));
        assert!(f.update_likelihoods(&[1.0, -1.0, 1.0, 1.0]).is_err());
        assert!(f.update_likelihoods(&[1.0; 3]).is_err());
        assert!(f.update_log_likelihood(&|_: &Cell| f64::INFINITY).is_err());
        assert!(
            f.update_log_likelihood(&|_: &Cell| f64::NEG_INFINITY)
                .is_err()
        );
        assert!(f.update(&Reading::contacts(vec![Some(true)])).is_err());
        assert_eq!(f.mass(), &before[..]);
        assert_eq!(f.log_evidence(), ev);
    }

    #[test]
    fn log_likelihood_update_is_shift_invariant_and_counts_evidence() {
        let mut a = corridor(3);
        let mut b = corridor(3);
        a.update_log_likelihood(&|c: &Cell| c.x() as f64).unwrap();
        b.update_log_likelihood(&|c: &Cell| c.x() as f64 - 1000.0)
            .unwrap();
        for (p, q) in a.mass().iter().zip(b.mass()) {
            assert!((p - q).abs() < 1e-15);
        }
        // Evidence: ln((e^0 + e^1 + e^2) / 3).
        let expected = ((1.0 + 1f64.exp() + 2f64.exp()) / 3.0).ln();
        assert!((a.log_evidence() - expected).abs() < 1e-12);
        assert!((b.log_evidence() - (expected - 1000.0)).abs() < 1e-9);
    }
    /// A 3-cell corridor whose sensor reads 1 with probability 1e-310 whatever the contact.
    fn faint_corridor(p: f64) -> HistogramFilter {
        let g = Grid2::new(3, 1).unwrap();
        HistogramFilter::new(
            GridMarginal::uniform(g),
            ContactSensor::new(0, p, p).unwrap(),
        )
        .unwrap()
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1e-300)
    }

    #[test]
    fn tiny_wall_likelihoods_give_the_exact_posterior() {
        for p in [1e-300, 1e-310] {
            let mut f = faint_corridor(p);
            // Two steps, each reading both x walls: every cell has likelihood p^2 per step.
            let both = Reading::walls([Some(true), Some(true), None, None]);
            f.predict(&GridMove::shift(1, 0)).unwrap();
            f.update(&both).unwrap();
            f.update(&both).unwrap();
            let exact = [0.0, 0.5, 0.5];
            for (m, e) in f.mass().iter().zip(exact) {
                assert!(close(*m, e), "{:?}", f.mass());
            }
            let ev = 4.0 * p.ln() + (2.0f64 / 3.0).ln();
            assert!(close(f.log_evidence(), ev), "{} vs {ev}", f.log_evidence());
            assert_eq!(f.marginal().mass(), f.mass());
        }
    }

    #[test]
    fn tiny_likelihood_vector_gives_the_uniform_posterior() {
        let mut f = faint_corridor(0.5);
        f.update_likelihoods(&[1e-310; 3]).unwrap();
        for &m in f.mass() {
            assert!(close(m, 1.0 / 3.0));
        }
        assert!(close(f.log_evidence(), 1e-310f64.ln()));
        assert_eq!(f.marginal().mass(), f.mass());
        f.update_likelihoods(&[1e-310, 2e-310, 0.0]).unwrap();
        assert!(close(f.mass()[0], 1.0 / 3.0) && close(f.mass()[1], 2.0 / 3.0));
        assert_eq!(f.mass()[2], 0.0);
    }

    #[test]
    fn a_true_contradiction_is_still_zero_evidence() {
        let mut f = faint_corridor(0.0);
        f.predict(&GridMove::shift(1, 0)).unwrap();
        let (before, ev) = (f.mass().to_vec(), f.log_evidence());
        let zero = |r: Result<()>| {
            matches!(
                r,
                Err(Error::ZeroEvidence {
                    during: EvidenceSource::Measurement
                })
            )
        };
        assert!(zero(f.update(&Reading::walls([
            Some(true),
            None,
            None,
            None
        ]))));
        assert!(zero(f.update_likelihoods(&[1.0, 0.0, 0.0])));
        assert_eq!(f.mass(), &before[..]);
        assert_eq!(f.log_evidence(), ev);
    }
}
