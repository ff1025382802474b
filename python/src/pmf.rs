//! The point-mass filter: a grid belief on a frame in world units, moved by continuous
//! displacements.

use haptic_core::replay::{ScenarioStep, Step};
use haptic_core::{BayesFilter, Belief, Vector};
use haptic_pmf::{Boundary, PmfConfig, PointMassFilter};
use numpy::PyArrayDyn;
use pyo3::prelude::*;

use crate::common::{self, ByDim, bad, to_py};
use crate::{PySensor, by_dim, for_grid};

/// The point-mass filter: a belief over the cells of a grid laid on the world (cells of side
/// ``cell_size`` from ``origin``), moved by measured continuous displacements (an interpolated
/// sub-cell shift, blurred by a Gaussian whose variance is ``sigma0**2 + k * |v|``) and weighed
/// by likelihoods at the cell centres. Exact for its discretised model; with no blur (the
/// default) and whole-cell moves it equals the histogram filter.
///
/// ``PointMassFilter(grid, prior=None, cell_size=1.0, origin=None, sigma0=0.0, k=0.0,
/// truncate=4.0, boundary="drop", prune_below=None, boxes=None)``: ``grid`` the sizes
/// ``(width[, height[, depth]])``; ``prior`` ``None`` / ``"uniform"`` or weights of the grid's
/// numpy shape ``(depth, height, width)``; ``origin`` the world point of the grid's lower
/// corner (default 0); ``boundary`` ``"drop"`` (mass carried off the grid is lost, as evidence)
/// or ``"clamp"`` (kept at the edge); ``prune_below`` zeroes cells below that fraction of the
/// largest after each step; ``boxes`` a known map as for ``HistogramFilter``.
#[pyclass(module = "haptic", name = "PointMassFilter")]
pub struct PyPmf(pub ByDim<PointMassFilter<1>, PointMassFilter<2>, PointMassFilter<3>>);

/// A point as a list of coordinates.
fn coords<const D: usize>(p: &haptic_core::Point<D>) -> Vec<f64> {
    p.coords.iter().copied().collect()
}

#[pymethods]
impl PyPmf {
    #[new]
    #[pyo3(signature = (grid, prior=None, cell_size=1.0, origin=None, sigma0=0.0, k=0.0,
        truncate=4.0, boundary="drop", prune_below=None, boxes=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        grid: Vec<usize>,
        prior: Option<&Bound<'_, PyAny>>,
        cell_size: f64,
        origin: Option<Vec<f64>>,
        sigma0: f64,
        k: f64,
        truncate: f64,
        boundary: &str,
        prune_below: Option<f64>,
        boxes: Option<Vec<Vec<usize>>>,
    ) -> PyResult<Self> {
        let boundary = match boundary {
            "drop" => Boundary::Drop,
            "clamp" => Boundary::Clamp,
            other => {
                return Err(bad(format!(
                    "boundary: expected \"drop\" or \"clamp\", got {other:?}"
                )));
            }
        };
        let config = PmfConfig {
            sigma0,
            k,
            truncate,
            boundary,
            prune_below,
            ..PmfConfig::default()
        };
        for_grid!(&grid[..], g => {
            let frame = common::frame(g, cell_size, origin)?;
            let prior = common::prior(g, prior, "prior")?;
            let map = common::map(g, boxes)?;
            PointMassFilter::new(frame, prior, config)
                .and_then(|f| f.with_map(map))
                .map_err(to_py)
        })
        .map(Self)
    }

    /// Moves the belief by the measured displacement ``displacement`` (world units, one float
    /// per axis, x first) and blurs it. A move that carries every hypothesis off the grid (or
    /// into the map's boxes) raises ``ZeroEvidence``; a displacement that is not finite
    /// ``ValueError``; the belief is then unchanged.
    fn predict(&mut self, py: Python<'_>, displacement: Vec<f64>) -> PyResult<()> {
        by_dim!(&mut self.0, f => {
            let p = common::point(&displacement, "displacement")?;
            let v: Vector<_> = p.coords;
            py.detach(|| f.predict(&v)).map_err(to_py)
        })
    }

    /// One step of a scenario, as ``haptic replay --backend pmf`` takes it: the whole-cell move
    /// ``delta`` (``delta * cell_size`` world units), its optional noise kernel (shape
    /// ``(3,) * D``), measured or commanded, then the wall readings ``walls`` (``2 D`` entries)
    /// weighed by ``sensor`` (default: perfect, radius 0). Atomic: on any error the belief is as
    /// it was.
    #[pyo3(signature = (delta, walls=None, noise=None, commanded=false, sensor=None))]
    fn apply_step(
        &mut self,
        py: Python<'_>,
        delta: Vec<i64>,
        walls: Option<&Bound<'_, PyAny>>,
        noise: Option<&Bound<'_, PyAny>>,
        commanded: bool,
        sensor: Option<PyRef<'_, PySensor>>,
    ) -> PyResult<()> {
        let sensor = common::sensor(sensor.as_deref());
        by_dim!(&mut self.0, f => {
            let step = Step {
                motion: common::grid_move(delta, noise, commanded)?,
                reading: haptic_core::Reading::of_walls(common::walls(walls)?),
            };
            py.detach(|| {
                let mut next = f.clone();
                next.apply_step(&step, sensor)?;
                *f = next;
                Ok(())
            })
            .map_err(to_py)
        })
    }

    /// Multiplies the belief by a per-cell likelihood (an array of the grid's shape, finite and
    /// non-negative) and renormalises; NaN, infinite or negative values are ``ValueError``, a
    /// likelihood zero wherever the belief has mass ``ZeroEvidence``; the belief is then
    /// unchanged.
    fn update_likelihood(&mut self, py: Python<'_>, likelihood: &Bound<'_, PyAny>) -> PyResult<()> {
        by_dim!(&mut self.0, f => {
            let shape = common::shape(f.frame().grid());
            common::with_float_array(likelihood, &shape, "likelihood", |values| {
                py.detach(|| f.update_likelihoods(values)).map_err(to_py)
            })
        })
    }

    /// Multiplies the belief by ``exp(log_likelihood)`` per cell (an array of the grid's shape;
    /// ``-inf`` impossible; NaN and ``+inf`` are ``ValueError``) and renormalises.
    fn update_log_likelihood(
        &mut self,
        py: Python<'_>,
        log_likelihood: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        by_dim!(&mut self.0, f => {
            let shape = common::shape(f.frame().grid());
            common::with_float_array(log_likelihood, &shape, "log-likelihood", |values| {
                common::ensure_no_nan(values, "log-likelihood")?;
                py.detach(|| f.update_log_likelihoods(values)).map_err(to_py)
            })
        })
    }

    /// The belief: an ndarray of the grid's shape ``(depth, height, width)``, summing to 1.
    fn marginal<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        by_dim!(&self.0, f => {
            let m = py.detach(|| f.marginal());
            common::grid_array(py, m.grid(), m.into_mass())
        })
    }

    /// The centre of the most probable cell, in world units, x first.
    fn map_estimate(&self) -> Vec<f64> {
        by_dim!(&self.0, f => coords(&f.map_estimate()))
    }

    /// The mean position in world units (the mean of the cell centres), x first.
    fn mean_position(&self) -> PyResult<Vec<f64>> {
        by_dim!(&self.0, f => f.mean_position().map(|p| coords(&p)).map_err(to_py))
    }

    /// The entropy of the belief over cells, in nats.
    fn entropy(&self) -> f64 {
        by_dim!(&self.0, f => f.entropy())
    }

    /// The natural log of the evidence of every move and likelihood so far.
    fn log_evidence(&self) -> f64 {
        by_dim!(&self.0, f => f.log_evidence())
    }

    /// The grid's sizes, x first: ``(width, height[, depth])``.
    #[getter]
    fn grid(&self) -> Vec<usize> {
        by_dim!(&self.0, f => f.frame().grid().dims().to_vec())
    }

    /// The side of a cell, in world units.
    #[getter]
    fn cell_size(&self) -> f64 {
        by_dim!(&self.0, f => f.frame().cell_size())
    }

    /// The world point of the grid's lower corner, x first.
    #[getter]
    fn origin(&self) -> Vec<f64> {
        by_dim!(&self.0, f => coords(&f.frame().origin()))
    }

    /// The filter's state as the Rust checkpoint JSON (restored bit for bit by
    /// ``from_json``).
    fn to_json(&self, py: Python<'_>) -> PyResult<String> {
        by_dim!(&self.0, f => crate::grid::to_json(py, f))
    }

    /// Restores a filter from ``to_json``'s output; ``ValueError`` for a malformed, truncated
    /// or mismatched state.
    #[staticmethod]
    fn from_json(py: Python<'_>, json: &str) -> PyResult<Self> {
        crate::grid::from_json(py, json).map(Self)
    }

    /// Pickling goes through the checkpoint: ``from_json(to_json())``.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        let json = slf.borrow().to_json(slf.py())?;
        Ok((slf.get_type().getattr("from_json")?, (json,)))
    }

    fn __repr__(&self) -> String {
        format!(
            "PointMassFilter(grid={:?}, cell_size={}, log_evidence={})",
            self.grid(),
            self.cell_size(),
            self.log_evidence()
        )
    }
}
