//! The agent-only grid histogram filter.

use haptic_core::{
    BayesFilter, Belief, Cell, ContactSensor, Error, EvidenceSource, Grid2, GridMarginal, GridMove,
    LogLikelihood, Reading, Result, SlamBelief, motion, try_zeroed,
};

use crate::check_normaliser;

/// Histogram filter for the agent alone on a 2D grid (pure localisation).
///
/// The belief is a normalised mass per cell. `predict` applies a measured [`GridMove`]
/// (whole-cell shift, then the optional 3x3 noise kernel; mass leaving the grid is dropped and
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
#[derive(Clone, Debug)]
pub struct HistogramFilter {
    grid: Grid2,
    sensor: ContactSensor,
    mass: Vec<f64>,
    scratch: Vec<f64>,
    scratch2: Vec<f64>,
    along_x: Vec<f64>,
    along_y: Vec<f64>,
    log_evidence: f64,
}

impl HistogramFilter {
    /// A filter starting from `prior`, reading walls with `sensor`.
    pub fn new(prior: GridMarginal, sensor: ContactSensor) -> Result<Self> {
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
            along_x: vec![1.0; grid.width()],
            along_y: vec![1.0; grid.height()],
            log_evidence: 0.0,
        })
    }

    /// The grid.
    pub fn grid(&self) -> Grid2 {
        self.grid
    }

    /// The sensor used for wall readings.
    pub fn sensor(&self) -> ContactSensor {
        self.sensor
    }

    /// The normalised row-major masses, without copying.
    pub fn mass(&self) -> &[f64] {
        &self.mass
    }

    /// Normalises the candidate in `scratch` and swaps it in, or leaves the belief untouched.
    fn commit(&mut self, z: f64, log_scale: f64, during: EvidenceSource) -> Result<()> {
        let z = check_normaliser(z, during)?;
        let inv = 1.0 / z;
        self.scratch.iter_mut().for_each(|p| *p *= inv);
        std::mem::swap(&mut self.mass, &mut self.scratch);
        self.log_evidence += z.ln() + log_scale;
        Ok(())
    }

    /// Multiplies the belief by a per-cell likelihood (row-major, one non-negative finite value
    /// per cell) and renormalises.
    pub fn update_likelihood(&mut self, likelihood: &[f64]) -> Result<()> {
        let z =
            haptic_core::logspace::weigh_by_likelihood(&self.mass, &mut self.scratch, likelihood)?;
        self.commit(z, 0.0, EvidenceSource::Measurement)
    }

    /// Multiplies the belief by `exp(model.log_likelihood(cell))` and renormalises.
    ///
    /// `-inf` marks an impossible cell; NaN or `+inf` is rejected. Log-likelihoods are shifted
    /// by their maximum over the belief's support before exponentiating, so large magnitudes
    /// neither overflow nor underflow.
    pub fn update_log_likelihood(&mut self, model: &impl LogLikelihood<Cell>) -> Result<()> {
        let grid = self.grid;
        let (z, max) =
            haptic_core::logspace::weigh_by_log_likelihood(&self.mass, &mut self.scratch, |i| {
                model.log_likelihood(&grid.cell(i))
            })?;
        self.commit(z, max, EvidenceSource::Measurement)
    }
}

impl Belief for HistogramFilter {
    type State = Cell;

    fn map_estimate(&self) -> Cell {
        self.grid.cell(haptic_core::argmax(&self.mass))
    }

    fn entropy(&self) -> f64 {
        haptic_core::logspace::entropy(&self.mass)
    }

    fn log_evidence(&self) -> f64 {
        self.log_evidence
    }

    fn marginal(&self) -> GridMarginal {
        GridMarginal::from_weights(self.grid, self.mass.clone())
            .expect("the filter's mass is always normalised and non-empty")
    }
}

/// A localisation filter is a SLAM belief with no objects, so generic SLAM code can drive it.
impl SlamBelief for HistogramFilter {
    fn num_objects(&self) -> usize {
        0
    }

    fn object_marginal(&self, index: usize) -> Result<GridMarginal> {
        Err(Error::NoSuchObject { index, count: 0 })
    }
}

impl BayesFilter for HistogramFilter {
    type Control = GridMove;
    type Measurement = Reading;
    type Error = Error;

    fn predict(&mut self, mv: &GridMove) -> Result<()> {
        if mv.is_identity() {
            return Ok(());
        }
        motion::apply_move(
            self.grid,
            mv,
            &self.mass,
            &mut self.scratch,
            &mut self.scratch2,
        );
        let z = self.scratch.iter().sum();
        self.commit(z, 0.0, EvidenceSource::Motion)
    }

    fn update(&mut self, reading: &Reading) -> Result<()> {
        reading.ensure_objects(0)?;
        if reading.walls.is_empty() {
            return Ok(());
        }
        self.sensor.wall_factors(
            self.grid,
            &reading.walls,
            &mut self.along_x,
            &mut self.along_y,
        );
        let w = self.grid.width();
        let mut z = 0.0;
        for (y, (srow, prow)) in self
            .scratch
            .chunks_exact_mut(w)
            .zip(self.mass.chunks_exact(w))
            .enumerate()
        {
            let fy = self.along_y[y];
            for ((s, &p), &fx) in srow.iter_mut().zip(prow).zip(&self.along_x) {
                *s = p * fx * fy;
                z += *s;
            }
        }
        self.commit(z, 0.0, EvidenceSource::Measurement)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn corridor(n: usize) -> HistogramFilter {
        let g = Grid2::new(n, 1).unwrap();
        HistogramFilter::new(
            GridMarginal::uniform(g),
            ContactSensor::new(0, 0.9, 0.1).unwrap(),
        )
        .unwrap()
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
        assert!(f.update_likelihood(&[0.0, 0.0, 0.0, 0.0]).is_err());
        assert!(matches!(
            f.update_likelihood(&[1.0, f64::NAN, 1.0, 1.0]),
            Err(Error::InvalidLikelihood { index: 1, .. })
        ));
        assert!(f.update_likelihood(&[1.0, -1.0, 1.0, 1.0]).is_err());
        assert!(f.update_likelihood(&[1.0; 3]).is_err());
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
        a.update_log_likelihood(&|c: &Cell| c.x as f64).unwrap();
        b.update_log_likelihood(&|c: &Cell| c.x as f64 - 1000.0)
            .unwrap();
        for (p, q) in a.mass().iter().zip(b.mass()) {
            assert!((p - q).abs() < 1e-15);
        }
        // Evidence: ln((e^0 + e^1 + e^2) / 3).
        let expected = ((1.0 + 1f64.exp() + 2f64.exp()) / 3.0).ln();
        assert!((a.log_evidence() - expected).abs() < 1e-12);
        assert!((b.log_evidence() - (expected - 1000.0)).abs() < 1e-9);
    }
}
