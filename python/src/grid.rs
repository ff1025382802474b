//! The grid backends whose state is a cell and whose measurement is a contact [`Reading`]:
//! `HistogramFilter`, `JointHistogram` and `MeasurementMemoryFilter`.
//!
//! Their shared methods are written once, generic over the filter and its dimension
//! ([`GridFilter`]), and given to each class by the [`grid_class`] macro, with its docstrings.

use haptic_core::{BayesFilter, Belief, Cell, GridMove, Reading, SlamBelief, checkpoint};
use haptic_histogram::{HistogramFilter, JointHistogram};
use haptic_mlmf::{MeasurementMemoryFilter, MlmfConfig};
use numpy::PyArrayDyn;
use pyo3::prelude::*;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::common::{self, ByDim, bad, to_py};
use crate::{PySensor, by_dim, for_grid};

/// A grid backend: cells as states, [`GridMove`]s as controls, [`Reading`]s as measurements,
/// agent and object marginals, checkpoints.
pub trait GridFilter<const D: usize>:
    BayesFilter<D, State = Cell<D>, Control = GridMove<D>, Measurement = Reading<D>>
    + SlamBelief<D>
    + Serialize
    + DeserializeOwned
    + Clone
    + Send
    + Sync
{
}

impl<const D: usize, F> GridFilter<D> for F where
    F: BayesFilter<D, State = Cell<D>, Control = GridMove<D>, Measurement = Reading<D>>
        + SlamBelief<D>
        + Serialize
        + DeserializeOwned
        + Clone
        + Send
        + Sync
{
}

/// `predict` with the GIL released.
pub fn predict<const D: usize, F: GridFilter<D>>(
    py: Python<'_>,
    f: &mut F,
    delta: Vec<i64>,
    noise: Option<&Bound<'_, PyAny>>,
    commanded: bool,
) -> PyResult<()> {
    let mv = common::grid_move::<D>(delta, noise, commanded)?;
    py.detach(|| f.predict(&mv)).map_err(to_py)
}

/// The reading of `contacts` and `walls` for `f`: no contacts given (`None`) means no contact
/// reading of any object.
fn reading_for<const D: usize, F: GridFilter<D>>(
    f: &F,
    contacts: Option<&Bound<'_, PyAny>>,
    walls: Option<&Bound<'_, PyAny>>,
) -> PyResult<Reading<D>> {
    let mut reading = common::contact_reading::<D>(contacts, walls)?;
    if contacts.is_none_or(|c| c.is_none()) {
        reading.contacts = vec![None; f.num_objects()];
    }
    Ok(reading)
}

/// `update` with the GIL released.
pub fn update<const D: usize, F: GridFilter<D>>(
    py: Python<'_>,
    f: &mut F,
    contacts: Option<&Bound<'_, PyAny>>,
    walls: Option<&Bound<'_, PyAny>>,
) -> PyResult<()> {
    let reading = reading_for(f, contacts, walls)?;
    py.detach(|| f.update(&reading)).map_err(to_py)
}

/// A step, atomically: the move, then the reading; on error the filter is as it was.
#[allow(clippy::too_many_arguments)]
pub fn apply_step<const D: usize, F: GridFilter<D>>(
    py: Python<'_>,
    f: &mut F,
    delta: Vec<i64>,
    contacts: Option<&Bound<'_, PyAny>>,
    walls: Option<&Bound<'_, PyAny>>,
    noise: Option<&Bound<'_, PyAny>>,
    commanded: bool,
) -> PyResult<()> {
    let mv = common::grid_move::<D>(delta, noise, commanded)?;
    let reading = reading_for(f, contacts, walls)?;
    py.detach(|| {
        let mut next = f.clone();
        next.predict(&mv)?;
        next.update(&reading)?;
        *f = next;
        Ok(())
    })
    .map_err(to_py)
}

/// The per-cell log-likelihoods of an array shaped like the grid.
pub fn log_likelihoods<const D: usize, F: GridFilter<D>>(
    f: &F,
    array: &Bound<'_, PyAny>,
    linear: bool,
) -> PyResult<Vec<f64>> {
    let what = if linear {
        "likelihood"
    } else {
        "log-likelihood"
    };
    let values = common::float_array(array, &common::shape(f.grid()), what)?;
    common::ensure_no_nan(&values, what)?;
    if !linear {
        return Ok(values);
    }
    if let Some(i) = values.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
        return Err(bad(format!(
            "invalid likelihood {} at index {i}: likelihoods must be finite and non-negative",
            values[i]
        )));
    }
    Ok(values.iter().map(|v| v.ln()).collect())
}

/// `update_log_likelihood` by per-cell values, with the GIL released.
pub fn update_logs<const D: usize, F: GridFilter<D>>(
    py: Python<'_>,
    f: &mut F,
    logs: Vec<f64>,
) -> PyResult<()> {
    let grid = f.grid();
    py.detach(|| f.update_log_likelihood(&|c: &Cell<D>| logs[grid.index_inside(*c)]))
        .map_err(to_py)
}

/// The agent marginal as an ndarray.
pub fn marginal<'py, const D: usize, F: GridFilter<D>>(
    py: Python<'py>,
    f: &F,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let m = py.detach(|| f.marginal());
    common::grid_array(py, m.grid(), m.into_mass())
}

/// The marginal of object `index` as an ndarray.
pub fn object_marginal<'py, const D: usize, F: GridFilter<D>>(
    py: Python<'py>,
    f: &F,
    index: usize,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let m = py.detach(|| f.object_marginal(index)).map_err(to_py)?;
    common::grid_array(py, m.grid(), m.into_mass())
}

/// Every object marginal, in order.
pub fn object_marginals<'py, const D: usize, F: GridFilter<D>>(
    py: Python<'py>,
    f: &F,
) -> PyResult<Vec<Bound<'py, PyArrayDyn<f64>>>> {
    let ms = py.detach(|| f.object_marginals()).map_err(to_py)?;
    ms.into_iter()
        .map(|m| common::grid_array(py, m.grid(), m.into_mass()))
        .collect()
}

/// The checkpoint JSON.
pub fn to_json<T: Serialize + Sync>(py: Python<'_>, f: &T) -> PyResult<String> {
    py.detach(|| checkpoint::to_json(f)).map_err(to_py)
}

/// A filter of either dimension restored from its checkpoint.
pub fn from_json<A, B, C>(py: Python<'_>, json: &str) -> PyResult<ByDim<A, B, C>>
where
    A: DeserializeOwned + Send,
    B: DeserializeOwned + Send,
    C: DeserializeOwned + Send,
{
    let dim = common::saved_dim(json)?;
    py.detach(|| match dim {
        1 => checkpoint::from_json(json).map(ByDim::D1),
        2 => checkpoint::from_json(json).map(ByDim::D2),
        _ => checkpoint::from_json(json).map(ByDim::D3),
    })
    .map_err(to_py)
}

/// The common methods of a grid class (a tuple struct around a [`ByDim`] of its filter), with
/// the class's own methods (`$extra`) in the same `#[pymethods]` block.
macro_rules! grid_class {
    // The SLAM backends: the agent's likelihoods through the log path of `update_logs`.
    ($class:ident, $name:literal, slam, { $($extra:tt)* }) => {
        grid_class!($class, $name, {
            $($extra)*

            /// Multiplies the belief by a likelihood of the agent's cell (an array of the
            /// grid's shape, finite and non-negative) and renormalises; errors as
            /// ``HistogramFilter``'s.
            fn update_likelihood(
                &mut self,
                py: Python<'_>,
                likelihood: &Bound<'_, PyAny>,
            ) -> PyResult<()> {
                by_dim!(&mut self.0, f => {
                    let logs = crate::grid::log_likelihoods(f, likelihood, true)?;
                    crate::grid::update_logs(py, f, logs)
                })
            }

            /// Multiplies the belief by ``exp(log_likelihood)`` of the agent's cell (an array
            /// of the grid's shape; ``-inf`` impossible) and renormalises.
            fn update_log_likelihood(
                &mut self,
                py: Python<'_>,
                log_likelihood: &Bound<'_, PyAny>,
            ) -> PyResult<()> {
                by_dim!(&mut self.0, f => {
                    let logs = crate::grid::log_likelihoods(f, log_likelihood, false)?;
                    crate::grid::update_logs(py, f, logs)
                })
            }
        });
    };
    ($class:ident, $name:literal, { $($extra:tt)* }) => {
        #[pymethods]
        impl $class {
            $($extra)*

            /// Moves the belief by a whole-cell displacement ``delta`` (x first, one integer
            /// per grid axis), optionally followed by the 3^D motion-noise kernel ``noise``
            /// (an array of shape ``(3,) * D``, ``noise[l][j][i]`` the probability of an extra
            /// offset ``(i - 1, j - 1, l - 1)``, summing to 1). A measured move (the default)
            /// drops the hypotheses it would carry off the grid or into a box of the map;
            /// ``commanded=True`` stops them where they are blocked. Raises ``ZeroEvidence``
            /// when no hypothesis survives; the belief is then unchanged.
            #[pyo3(signature = (delta, noise=None, commanded=false))]
            fn predict(
                &mut self,
                py: Python<'_>,
                delta: Vec<i64>,
                noise: Option<&Bound<'_, PyAny>>,
                commanded: bool,
            ) -> PyResult<()> {
                by_dim!(&mut self.0, f => crate::grid::predict(py, f, delta, noise, commanded))
            }

            /// Weighs the belief by a reading: ``contacts``, one entry per object (True:
            /// touched, False: not touched, None: no reading; 1 and 0 also work; omitted: no
            /// contact reading at all), and
            /// ``walls``, ``2 D`` entries ``[x_min, x_max, y_min, y_max, z_min, z_max]``.
            /// Raises ``ZeroEvidence`` for a reading impossible under every hypothesis and
            /// ``ValueError`` for a malformed one; the belief is then unchanged.
            #[pyo3(signature = (contacts=None, walls=None))]
            fn update(
                &mut self,
                py: Python<'_>,
                contacts: Option<&Bound<'_, PyAny>>,
                walls: Option<&Bound<'_, PyAny>>,
            ) -> PyResult<()> {
                by_dim!(&mut self.0, f => crate::grid::update(py, f, contacts, walls))
            }

            /// One step of a scenario: ``predict(delta, noise, commanded)``, then
            /// ``update(contacts, walls)``, atomically (on any error the belief is as it was
            /// before the step).
            #[pyo3(signature = (delta, contacts=None, walls=None, noise=None, commanded=false))]
            fn apply_step(
                &mut self,
                py: Python<'_>,
                delta: Vec<i64>,
                contacts: Option<&Bound<'_, PyAny>>,
                walls: Option<&Bound<'_, PyAny>>,
                noise: Option<&Bound<'_, PyAny>>,
                commanded: bool,
            ) -> PyResult<()> {
                by_dim!(&mut self.0, f => crate::grid::apply_step(py, f, delta, contacts, walls, noise, commanded))
            }

            /// The agent's marginal: an ndarray of the grid's shape ``(depth, height, width)``
            /// (C order, ``m[z, y, x]``), summing to 1.
            fn marginal<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
                by_dim!(&self.0, f => crate::grid::marginal(py, f))
            }

            /// The marginal of object ``index`` (0-based), shaped as ``marginal()``;
            /// ``ValueError`` past the last object.
            fn object_marginal<'py>(
                &self,
                py: Python<'py>,
                index: usize,
            ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
                by_dim!(&self.0, f => crate::grid::object_marginal(py, f, index))
            }

            /// Every object's marginal, in order (a list of ndarrays).
            fn object_marginals<'py>(
                &self,
                py: Python<'py>,
            ) -> PyResult<Vec<Bound<'py, PyArrayDyn<f64>>>> {
                by_dim!(&self.0, f => crate::grid::object_marginals(py, f))
            }

            /// The agent's most probable cell, x first: ``(x,)``, ``(x, y)`` or ``(x, y, z)``
            /// (index the marginal with ``m[cell[::-1]]``).
            fn map_estimate(&self) -> Vec<usize> {
                by_dim!(&self.0, f => common::cell_tuple(f.map_estimate()))
            }

            /// The entropy of the agent's marginal, in nats.
            fn entropy(&self) -> f64 {
                by_dim!(&self.0, f => f.entropy())
            }

            /// The natural log of the evidence: the probability of every move and reading so
            /// far.
            fn log_evidence(&self) -> f64 {
                by_dim!(&self.0, f => f.log_evidence())
            }

            /// How many objects the belief tracks.
            #[getter]
            fn num_objects(&self) -> usize {
                by_dim!(&self.0, f => f.num_objects())
            }

            /// The grid's sizes, x first: ``(width, height[, depth])``.
            #[getter]
            fn grid(&self) -> Vec<usize> {
                by_dim!(&self.0, f => f.grid().dims().to_vec())
            }

            /// The filter's state as the Rust checkpoint JSON (restored bit for bit by
            /// ``from_json``).
            fn to_json(&self, py: Python<'_>) -> PyResult<String> {
                by_dim!(&self.0, f => crate::grid::to_json(py, f))
            }

            /// Restores a filter from ``to_json``'s output; ``ValueError`` for a malformed,
            /// truncated or mismatched state (nothing is restored).
            #[staticmethod]
            fn from_json(py: Python<'_>, json: &str) -> PyResult<Self> {
                crate::grid::from_json(py, json).map(Self)
            }

            /// Pickling goes through the checkpoint: ``from_json(to_json())``.
            fn __reduce__<'py>(
                slf: &Bound<'py, Self>,
            ) -> PyResult<(Bound<'py, PyAny>, (String,))> {
                let json = slf.borrow().to_json(slf.py())?;
                Ok((slf.get_type().getattr("from_json")?, (json,)))
            }

            fn __repr__(&self) -> String {
                let dims = self.grid();
                format!(
                    "{}(grid={:?}, objects={}, log_evidence={})",
                    $name,
                    dims,
                    self.num_objects(),
                    self.log_evidence()
                )
            }
        }
    };
}

/// The histogram filter of the agent alone on a grid of 1 to 3 dimensions (pure localisation):
/// exact Bayes filtering of whole-cell moves (with optional motion noise), wall readings and
/// arbitrary per-cell likelihoods.
///
/// ``HistogramFilter(grid, prior=None, sensor=None, boxes=None)``: ``grid`` the sizes
/// ``(width[, height[, depth]])``; ``prior`` ``None`` / ``"uniform"`` or non-negative weights
/// of the grid's numpy shape ``(depth, height, width)``; ``sensor`` a ``ContactSensor`` (default:
/// perfect, radius 0) by which walls are felt; ``boxes`` a known map, a list of boxes of
/// occupied cells ``[x0, y0, x1, y1]`` (``[x0, y0, z0, x1, y1, z1]`` in 3D), corners inclusive.
#[pyclass(module = "haptic", name = "HistogramFilter")]
pub struct PyHistogram(ByDim<HistogramFilter<1>, HistogramFilter<2>, HistogramFilter<3>>);

grid_class!(PyHistogram, "HistogramFilter", {
    #[new]
    #[pyo3(signature = (grid, prior=None, sensor=None, boxes=None))]
    fn new(
        grid: Vec<usize>,
        prior: Option<&Bound<'_, PyAny>>,
        sensor: Option<PyRef<'_, PySensor>>,
        boxes: Option<Vec<Vec<usize>>>,
    ) -> PyResult<Self> {
        let sensor = common::sensor(sensor.as_deref());
        for_grid!(&grid[..], g => {
            let prior = common::prior(g, prior, "prior")?;
            let map = common::map(g, boxes)?;
            HistogramFilter::new(prior, sensor)
                .and_then(|f| f.with_map(map))
                .map_err(to_py)
        })
        .map(Self)
    }

    /// Multiplies the belief by a per-cell likelihood (an array of the grid's shape, finite and
    /// non-negative) and renormalises. NaN, infinite or negative values are ``ValueError``, a
    /// likelihood zero wherever the belief has mass ``ZeroEvidence``; the belief is then
    /// unchanged.
    fn update_likelihood(&mut self, py: Python<'_>, likelihood: &Bound<'_, PyAny>) -> PyResult<()> {
        by_dim!(&mut self.0, f => {
            let shape = common::shape(f.grid());
            common::with_float_array(likelihood, &shape, "likelihood", |values| {
                py.detach(|| f.update_likelihoods(values)).map_err(to_py)
            })
        })
    }

    /// Multiplies the belief by ``exp(log_likelihood)`` per cell (an array of the grid's shape;
    /// ``-inf`` marks an impossible cell; NaN and ``+inf`` are ``ValueError``) and renormalises.
    fn update_log_likelihood(
        &mut self,
        py: Python<'_>,
        log_likelihood: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        by_dim!(&mut self.0, f => {
            let shape = common::shape(f.grid());
            common::with_float_array(log_likelihood, &shape, "log-likelihood", |values| {
                common::ensure_no_nan(values, "log-likelihood")?;
                py.detach(|| f.update_log_likelihoods(values)).map_err(to_py)
            })
        })
    }
});

/// The exact joint histogram over the agent and ``M`` static objects (a table of ``N^(M+1)``
/// cells for ``N`` grid cells): the ground truth of the scenario format, for small grids.
///
/// ``JointHistogram(grid, prior=None, objects=(), sensor=None, boxes=None, cell_budget=None)``:
/// as ``HistogramFilter``, plus ``objects``, one prior per object (``"uniform"`` or weights),
/// and ``cell_budget``, the largest table allowed (default 2^27 cells); a larger one is
/// refused with ``ValueError`` before anything is allocated.
#[pyclass(module = "haptic", name = "JointHistogram")]
pub struct PyJoint(ByDim<JointHistogram<1>, JointHistogram<2>, JointHistogram<3>>);

grid_class!(PyJoint, "JointHistogram", slam, {
    #[new]
    #[pyo3(signature = (grid, prior=None, objects=None, sensor=None, boxes=None, cell_budget=None))]
    fn new(
        grid: Vec<usize>,
        prior: Option<&Bound<'_, PyAny>>,
        objects: Option<&Bound<'_, PyAny>>,
        sensor: Option<PyRef<'_, PySensor>>,
        boxes: Option<Vec<Vec<usize>>>,
        cell_budget: Option<u64>,
    ) -> PyResult<Self> {
        let sensor = common::sensor(sensor.as_deref());
        let budget = cell_budget.unwrap_or(JointHistogram::<2>::DEFAULT_CELL_BUDGET);
        for_grid!(&grid[..], g => {
            let prior = common::prior(g, prior, "prior")?;
            let objects = common::object_priors(g, objects)?;
            let map = common::map(g, boxes)?;
            JointHistogram::with_cell_budget(prior, objects, sensor, budget)
                .and_then(|f| f.with_map(map))
                .map_err(to_py)
        })
        .map(Self)
    }

    /// The normalised joint table as an ndarray of shape ``(N,) * (M + 1)`` with ``N`` the
    /// number of cells (flat index ``x + width * (y + height * z)``): ``table[o_M, ..., o_1, a]``.
    fn table<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        use numpy::PyArrayMethods;
        by_dim!(&self.0, f => {
            let n = f.grid().len();
            let shape = vec![n; f.num_objects() + 1];
            numpy::PyArray1::from_slice(py, f.table()).reshape(shape)
        })
    }
});

/// The Measurement Likelihood Memory Filter: exact SLAM marginals over the agent and ``M``
/// objects in space linear in ``M`` (under motion noise, a pruned mixture of exact paths, whose
/// dropped mass ``pruned_mass`` reports).
///
/// ``MeasurementMemoryFilter(grid, prior=None, objects=(), sensor=None, boxes=None,
/// max_branches=256)``: as ``JointHistogram``; ``max_branches`` the most noise paths kept.
#[pyclass(module = "haptic", name = "MeasurementMemoryFilter")]
pub struct PyMlmf(
    ByDim<MeasurementMemoryFilter<1>, MeasurementMemoryFilter<2>, MeasurementMemoryFilter<3>>,
);

grid_class!(PyMlmf, "MeasurementMemoryFilter", slam, {
    #[new]
    #[pyo3(signature = (grid, prior=None, objects=None, sensor=None, boxes=None, max_branches=None))]
    fn new(
        grid: Vec<usize>,
        prior: Option<&Bound<'_, PyAny>>,
        objects: Option<&Bound<'_, PyAny>>,
        sensor: Option<PyRef<'_, PySensor>>,
        boxes: Option<Vec<Vec<usize>>>,
        max_branches: Option<usize>,
    ) -> PyResult<Self> {
        let sensor = common::sensor(sensor.as_deref());
        let defaults = MlmfConfig::default();
        let config = MlmfConfig {
            max_branches: max_branches.unwrap_or(defaults.max_branches),
            ..defaults
        };
        for_grid!(&grid[..], g => {
            let prior = common::prior(g, prior, "prior")?;
            let objects = common::object_priors(g, objects)?;
            let map = common::map(g, boxes)?;
            MeasurementMemoryFilter::with_config(prior, objects, sensor, config)
                .and_then(|f| f.with_map(map))
                .map_err(to_py)
        })
        .map(Self)
    }

    /// The probability mass dropped by pruning noise paths so far (0 under deterministic
    /// moves, where the filter is exact).
    #[getter]
    fn pruned_mass(&self) -> f64 {
        by_dim!(&self.0, f => f.pruned_mass())
    }

    /// The noise paths currently kept.
    #[getter]
    fn num_branches(&self) -> usize {
        by_dim!(&self.0, f => f.num_branches())
    }
});
