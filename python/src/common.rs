//! What every class shares: the errors, the conversions of Python arguments into the Rust
//! types (grids, priors, moves, readings, sensors, maps) and of results back into numpy arrays,
//! and the dimension dispatch.
//!
//! Conventions (the scenario format's): cells, moves and grid sizes are given x first
//! (`(width, height, depth)`, `(x, y, z)`); an array of values over a grid has the numpy shape
//! `(depth, height, width)` in C order (x fastest), that is nested `[z][y][x]` as the scenario
//! files and `haptic replay` write them, which is also the order of the Rust mass vectors.

use haptic_core::map::GridMap;
use haptic_core::{
    Cell, ContactSensor, Error, Grid, GridFrame, GridMarginal, GridMove, NoiseKernel, Point,
    Reading, WallReadings,
};
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyMemoryError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyString};

pyo3::create_exception!(
    haptic,
    ZeroEvidence,
    PyValueError,
    "The evidence leaves no possible hypothesis: every state has probability zero after the \
     step. The belief is unchanged. A subclass of ValueError."
);

/// Turns a Rust error into the Python exception: [`ZeroEvidence`] for contradictory evidence
/// (also when it happened at a step of a scenario), `MemoryError` when an allocation failed,
/// `ValueError` with the Rust message otherwise.
pub fn to_py(e: Error) -> PyErr {
    let message = e.to_string();
    if is_zero_evidence(&e) {
        ZeroEvidence::new_err(message)
    } else if matches!(e, Error::OutOfMemory { .. }) {
        PyMemoryError::new_err(message)
    } else {
        PyValueError::new_err(message)
    }
}

/// Whether `e` is (or wraps, at a scenario step) [`Error::ZeroEvidence`].
fn is_zero_evidence(e: &Error) -> bool {
    match e {
        Error::ZeroEvidence { .. } => true,
        Error::AtStep { error, .. } => is_zero_evidence(error),
        _ => false,
    }
}

/// `ValueError(message)`.
pub fn bad(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

/// A value of one of the three dimensions: the classes hold their filter in one of these.
#[derive(Clone)]
pub enum ByDim<A, B, C> {
    /// On a 1D grid.
    D1(A),
    /// On a 2D grid.
    D2(B),
    /// On a 3D grid.
    D3(C),
}

/// Runs `$body` with `$f` bound to the value inside a [`ByDim`], whatever its dimension (the
/// body is compiled once per dimension).
#[macro_export]
macro_rules! by_dim {
    ($e:expr, $f:ident => $body:expr) => {
        match $e {
            $crate::common::ByDim::D1($f) => $body,
            $crate::common::ByDim::D2($f) => $body,
            $crate::common::ByDim::D3($f) => $body,
        }
    };
}

/// Builds the [`ByDim`] of the dimension of `$dims` (a `&[usize]` of 1 to 3 sizes, x first),
/// running `$body` with `$grid` bound to the `Grid<D>` of that dimension; the body returns a
/// `PyResult` of the value.
#[macro_export]
macro_rules! for_grid {
    ($dims:expr, $grid:ident => $body:expr) => {
        match $dims.len() {
            1 => {
                let $grid = $crate::common::grid::<1>($dims)?;
                $body.map($crate::common::ByDim::D1)
            }
            2 => {
                let $grid = $crate::common::grid::<2>($dims)?;
                $body.map($crate::common::ByDim::D2)
            }
            3 => {
                let $grid = $crate::common::grid::<3>($dims)?;
                $body.map($crate::common::ByDim::D3)
            }
            n => Err($crate::common::bad(format!(
                "grid must have 1 to 3 sizes (width[, height[, depth]]), got {n}"
            ))),
        }
    };
}

/// The grid of the sizes `dims`, x first (exactly `D` of them).
pub fn grid<const D: usize>(dims: &[usize]) -> PyResult<Grid<D>> {
    let dims: [usize; D] = dims
        .try_into()
        .map_err(|_| bad(format!("grid must have {D} sizes, got {}", dims.len())))?;
    Grid::from_dims(dims).map_err(to_py)
}

/// The numpy shape of an array over `grid`: its sizes outermost first, `(depth, height, width)`.
pub fn shape<const D: usize>(grid: Grid<D>) -> Vec<usize> {
    grid.dims().iter().rev().copied().collect()
}

/// Converts `obj` (an ndarray or anything numpy takes) to a C-contiguous float64 array and
/// copies its values out (so that the GIL can be released while Rust reads them). Booleans and
/// integers are converted; other dtypes (complex, strings, objects) are rejected, as is any
/// shape but `expected`. `what` names the argument in errors.
pub fn float_array(obj: &Bound<'_, PyAny>, expected: &[usize], what: &str) -> PyResult<Vec<f64>> {
    let (values, shape) = real_array(obj, what)?;
    if shape != expected {
        return Err(bad(format!(
            "{what}: expected an array of shape {}, got shape {}",
            show_shape(expected),
            show_shape(&shape)
        )));
    }
    Ok(values)
}

/// Calls `f` with the values of `obj`, checked as [`float_array`] checks them: borrowed from
/// the array itself, with no copy and no call into numpy, when `obj` is already a C-contiguous
/// float64 ndarray of the `expected` shape (the common case of a per-step likelihood); from a
/// converted copy otherwise.
pub fn with_float_array<T>(
    obj: &Bound<'_, PyAny>,
    expected: &[usize],
    what: &str,
    f: impl FnOnce(&[f64]) -> PyResult<T>,
) -> PyResult<T> {
    if let Ok(arr) = obj.cast::<PyArrayDyn<f64>>()
        && arr.shape() == expected
        && arr.is_c_contiguous()
        && let Ok(view) = arr.try_readonly()
        && let Ok(values) = view.as_slice()
    {
        return f(values);
    }
    let values = float_array(obj, expected, what)?;
    f(&values)
}

/// Converts `obj` (an ndarray or anything numpy takes) to float64 as [`float_array`] does, of
/// any shape: its values in C order and its shape.
pub fn real_array(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let arr = np
        .call_method1("asarray", (obj,))
        .map_err(|e| bad(format!("{what}: not convertible to an array: {e}")))?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    if !matches!(kind.as_str(), "b" | "i" | "u" | "f") {
        let dtype = arr.getattr("dtype")?.str()?.to_string();
        return Err(bad(format!(
            "{what}: expected real numbers (a float, integer or bool array), got dtype {dtype}"
        )));
    }
    let shape: Vec<usize> = arr.getattr("shape")?.extract()?;
    let arr = np.call_method1("ascontiguousarray", (arr, "float64"))?;
    let arr: PyReadonlyArrayDyn<'_, f64> = arr.extract()?;
    let values = arr
        .as_slice()
        .map_err(|e| bad(format!("{what}: {e}")))?
        .to_vec();
    Ok((values, shape))
}

/// A float64 array of `ndim` dimensions (see [`real_array`]) whose last dimension, if given,
/// is `last`: its values in C order and its shape. `what` names the argument in errors.
pub fn array_nd(
    obj: &Bound<'_, PyAny>,
    ndim: usize,
    last: Option<usize>,
    what: &str,
) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let (values, shape) = real_array(obj, what)?;
    let rows = match ndim {
        1 => "a 1-D array".to_string(),
        2 => format!(
            "an (n, {}) array",
            last.map_or("d".into(), |d| d.to_string())
        ),
        n => format!("a {n}-D array"),
    };
    if shape.len() != ndim {
        return Err(bad(format!(
            "{what}: expected {rows}, got shape {}",
            show_shape(&shape)
        )));
    }
    if let Some(d) = last
        && shape[ndim - 1] != d
    {
        return Err(bad(format!(
            "{what}: expected {rows}, got shape {}",
            show_shape(&shape)
        )));
    }
    Ok((values, shape))
}

/// A policy-crate error as the Python exception: the filters' own errors as [`to_py`] maps
/// them, everything else `ValueError` with the Rust message.
pub fn policy_err(e: haptic_policy::Error) -> PyErr {
    match e {
        haptic_policy::Error::Core(e) => to_py(e),
        other => bad(other.to_string()),
    }
}

/// A shape as Python writes it: `(3, 4)`, `(5,)`.
pub fn show_shape(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// Checks that every value is finite (priors and weights: NaN and infinities are rejected with
/// the flat index and the value).
pub fn ensure_finite(values: &[f64], what: &str) -> PyResult<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(bad(format!(
            "{what}: value {} at flat index {i} is not finite",
            values[i]
        ))),
        None => Ok(()),
    }
}

/// Checks that no value is NaN (log-likelihoods may be `-inf`, and the filters reject `+inf`).
pub fn ensure_no_nan(values: &[f64], what: &str) -> PyResult<()> {
    match values.iter().position(|v| v.is_nan()) {
        Some(i) => Err(bad(format!("{what}: NaN at flat index {i}"))),
        None => Ok(()),
    }
}

/// A prior over `grid`: `None` or `"uniform"` for the uniform prior, otherwise non-negative
/// weights shaped like the grid (normalised by their sum).
pub fn prior<const D: usize>(
    grid: Grid<D>,
    obj: Option<&Bound<'_, PyAny>>,
    what: &str,
) -> PyResult<GridMarginal<D>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(GridMarginal::uniform(grid));
    };
    if obj.is_instance_of::<PyString>() {
        return match obj.extract::<String>()?.as_str() {
            "uniform" => Ok(GridMarginal::uniform(grid)),
            other => Err(bad(format!(
                "{what}: expected \"uniform\" or an array of weights, got {other:?}"
            ))),
        };
    }
    let weights = float_array(obj, &shape(grid), what)?;
    ensure_finite(&weights, what)?;
    GridMarginal::from_weights(grid, weights).map_err(|e| bad(format!("{what}: {e}")))
}

/// The object priors: a sequence of priors (see [`prior`]).
pub fn object_priors<const D: usize>(
    grid: Grid<D>,
    objects: Option<&Bound<'_, PyAny>>,
) -> PyResult<Vec<GridMarginal<D>>> {
    let Some(objects) = objects.filter(|o| !o.is_none()) else {
        return Ok(Vec::new());
    };
    if objects.is_instance_of::<PyString>() {
        return Err(bad(
            "objects: expected a sequence of priors (e.g. [\"uniform\"]), got a string",
        ));
    }
    objects
        .try_iter()
        .map_err(|_| bad("objects: expected a sequence of priors"))?
        .enumerate()
        .map(|(i, o)| prior(grid, Some(&o?), &format!("objects[{i}]")))
        .collect()
}

/// The contact sensor argument: `None` for the perfect sensor of radius 0.
pub fn sensor(s: Option<&crate::PySensor>) -> ContactSensor {
    s.map_or(ContactSensor::perfect(0), |s| s.0)
}

/// The known map of occupied cells from its boxes, each `[x0, y0, x1, y1]` in 2D (`[x0, x1]` in
/// 1D, `[x0, y0, z0, x1, y1, z1]` in 3D), corners inclusive, as in the scenario format.
pub fn map<const D: usize>(grid: Grid<D>, boxes: Option<Vec<Vec<usize>>>) -> PyResult<GridMap<D>> {
    let Some(boxes) = boxes else {
        return Ok(GridMap::empty(grid));
    };
    let corners = boxes
        .iter()
        .enumerate()
        .map(|(i, b)| {
            if b.len() != 2 * D {
                return Err(bad(format!(
                    "boxes[{i}]: expected {} corner coordinates, got {}",
                    2 * D,
                    b.len()
                )));
            }
            let lo = Cell::at(std::array::from_fn(|k| b[k]));
            let hi = Cell::at(std::array::from_fn(|k| b[D + k]));
            Ok((lo, hi))
        })
        .collect::<PyResult<Vec<_>>>()?;
    GridMap::from_boxes(grid, &corners).map_err(to_py)
}

/// A whole-cell move: `delta` (D integers, x first), an optional 3^D noise kernel shaped
/// `(3,) * D` (`k[l][j][i]` for the displacement `(i - 1, j - 1, l - 1)`), measured or
/// commanded.
pub fn grid_move<const D: usize>(
    delta: Vec<i64>,
    noise: Option<&Bound<'_, PyAny>>,
    commanded: bool,
) -> PyResult<GridMove<D>> {
    let delta: [i64; D] = delta.as_slice().try_into().map_err(|_| {
        bad(format!(
            "move: expected {D} integer cell displacements, got {}",
            delta.len()
        ))
    })?;
    let mut mv = GridMove::by(delta);
    if let Some(noise) = noise.filter(|n| !n.is_none()) {
        let weights = float_array(noise, &[3; D], "noise")?;
        let kernel = NoiseKernel::<D>::from_weights(&weights).map_err(to_py)?;
        mv = mv.with_noise(kernel);
    }
    Ok(if commanded { mv.commanded() } else { mv })
}

/// One reading: `None` (no reading), `True` / `False`, or the integers 1 / 0.
fn reading(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Option<bool>> {
    if obj.is_none() {
        return Ok(None);
    }
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(Some(b.is_true()));
    }
    match obj.extract::<i64>() {
        Ok(0) => Ok(Some(false)),
        Ok(1) => Ok(Some(true)),
        _ => match obj.extract::<bool>() {
            Ok(b) => Ok(Some(b)),
            Err(_) => Err(bad(format!(
                "{what}: a reading is True, False, 1, 0 or None, got {}",
                obj.repr()?
            ))),
        },
    }
}

/// A list of readings (see [`reading`]).
fn readings(obj: Option<&Bound<'_, PyAny>>, what: &str) -> PyResult<Vec<Option<bool>>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(Vec::new());
    };
    obj.try_iter()
        .map_err(|_| bad(format!("{what}: expected a sequence of readings")))?
        .enumerate()
        .map(|(i, r)| reading(&r?, &format!("{what}[{i}]")))
        .collect()
}

/// The wall readings `[x_min, x_max, y_min, y_max, z_min, z_max]` (the first `2 D`), or none.
pub fn walls<const D: usize>(obj: Option<&Bound<'_, PyAny>>) -> PyResult<WallReadings<D>> {
    if obj.is_none_or(|o| o.is_none()) {
        return Ok(WallReadings::NONE);
    }
    let flat = readings(obj, "walls")?;
    WallReadings::from_flat(&flat).map_err(to_py)
}

/// A reading of the objects' contacts (one entry per object) and the walls.
pub fn contact_reading<const D: usize>(
    contacts: Option<&Bound<'_, PyAny>>,
    walls_: Option<&Bound<'_, PyAny>>,
) -> PyResult<Reading<D>> {
    Ok(Reading {
        contacts: readings(contacts, "contacts")?,
        walls: walls(walls_)?,
    })
}

/// A frame: the grid's cells of side `cell_size` from `origin` (the world point of the grid's
/// lower corner; zero when `None`).
pub fn frame<const D: usize>(
    grid: Grid<D>,
    cell_size: f64,
    origin: Option<Vec<f64>>,
) -> PyResult<GridFrame<D>> {
    let origin = match origin {
        None => Point::<D>::origin(),
        Some(o) => point::<D>(&o, "origin")?,
    };
    GridFrame::new(grid, cell_size, origin).map_err(to_py)
}

/// A world point of `D` finite coordinates.
pub fn point<const D: usize>(v: &[f64], what: &str) -> PyResult<Point<D>> {
    if v.len() != D {
        return Err(bad(format!(
            "{what}: expected {D} coordinates, got {}",
            v.len()
        )));
    }
    ensure_finite(v, what)?;
    Ok(Point::<D>::from_slice(v))
}

/// A cell as the tuple `(x, y, z)` (x first).
pub fn cell_tuple<const D: usize>(c: Cell<D>) -> Vec<usize> {
    c.0.to_vec()
}

/// Values over `grid` (x fastest) as an ndarray of the grid's numpy shape.
pub fn grid_array<'py, const D: usize>(
    py: Python<'py>,
    grid: Grid<D>,
    values: Vec<f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    PyArray1::from_vec(py, values).reshape(shape(grid))
}

/// The dimension of a saved state: that of the first grid in it (an object with a `width`).
pub fn saved_dim(json: &str) -> PyResult<usize> {
    fn find(v: &serde_json::Value) -> Option<usize> {
        match v {
            serde_json::Value::Object(o) if o.contains_key("width") => Some(
                1 + usize::from(o.contains_key("height")) + usize::from(o.contains_key("depth")),
            ),
            serde_json::Value::Object(o) => o.values().find_map(find),
            _ => None,
        }
    }
    let v: serde_json::Value = serde_json::from_str(json)
        .map_err(|e| bad(format!("invalid saved state: checkpoint: {e}")))?;
    find(&v).ok_or_else(|| bad("invalid saved state: checkpoint: no grid found"))
}
