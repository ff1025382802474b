//! The particle filter over points in R^2 and R^3 and over SE(2) poses, one class with a
//! `state` argument.
//!
//! Likelihoods come from Python as one vectorised call per step: the callable receives the
//! `(n, d)` array of every particle's state and returns `n` values, which weigh the particles
//! in the order of the array ([`ParticleFilter::update_likelihoods`]).

use std::f64::consts::PI;

use haptic_core::replay::{ScenarioStep, Step};
use haptic_core::{
    BayesFilter, Belief, Grid, Isometry2, Point, Point2, Point3, Reading, Vector, Vector2,
    checkpoint, heading,
};
use haptic_particle::{ParticleConfig, ParticleFilter, ParticleState, Proposal, Scheme};
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods};
use pyo3::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::PySensor;
use crate::common::{self, bad, to_py};

/// The filter of each state.
pub enum Inner {
    /// Points in the plane, on a 2D grid.
    R2(ParticleFilter<Point2, ChaCha8Rng, 2>),
    /// Points in space, on a 3D grid.
    R3(ParticleFilter<Point3, ChaCha8Rng, 3>),
    /// SE(2) poses `(x, y, theta)`, binned by position on a 2D grid.
    Se2(ParticleFilter<Isometry2, ChaCha8Rng, 2>),
}

/// Runs `$body` with `$f` bound to the filter inside an [`Inner`], whatever its state.
macro_rules! by_state {
    ($e:expr, $f:ident => $body:expr) => {
        match $e {
            Inner::R2($f) => $body,
            Inner::R3($f) => $body,
            Inner::Se2($f) => $body,
        }
    };
}

/// A particle state as Python sees it: a row of `DIM` floats, and its motion from a list.
pub trait PyState<const D: usize>: ParticleState<D> + serde::Serialize {
    /// The floats of one state (`d` of them).
    const DIM: usize;
    /// Appends the state's floats to `out`.
    fn write(&self, out: &mut Vec<f64>);
    /// The motion given as a list of floats.
    fn motion(v: &[f64]) -> PyResult<Self::Motion>;
}

impl<const D: usize> PyState<D> for Point<D> {
    const DIM: usize = D;
    fn write(&self, out: &mut Vec<f64>) {
        out.extend(self.coords.iter());
    }
    fn motion(v: &[f64]) -> PyResult<Vector<D>> {
        Ok(common::point::<D>(v, "displacement")?.coords)
    }
}

impl PyState<2> for Isometry2 {
    const DIM: usize = 3;
    fn write(&self, out: &mut Vec<f64>) {
        let t = self.translation.vector;
        out.extend([t.x, t.y, heading(self)]);
    }
    fn motion(v: &[f64]) -> PyResult<Isometry2> {
        match v {
            [dx, dy, dtheta] if v.iter().all(|x| x.is_finite()) => {
                Ok(Isometry2::new(Vector2::new(*dx, *dy), *dtheta))
            }
            _ => Err(bad(format!(
                "motion: an SE(2) motion is three finite floats (dx, dy, dtheta) in the body frame, got {v:?}"
            ))),
        }
    }
}

/// The motion of `f`'s state given as a list of floats.
fn motion_of<const D: usize, S: PyState<D>>(
    _f: &ParticleFilter<S, ChaCha8Rng, D>,
    v: &[f64],
) -> PyResult<S::Motion> {
    S::motion(v)
}

/// Every particle's state as an `(n, d)` array.
fn states<'py, const D: usize, S: PyState<D>>(
    py: Python<'py>,
    f: &ParticleFilter<S, ChaCha8Rng, D>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let ps = f.particles();
    let mut flat = Vec::with_capacity(ps.len() * S::DIM);
    for p in ps {
        p.write(&mut flat);
    }
    PyArray1::from_vec(py, flat).reshape(vec![ps.len(), S::DIM])
}

/// Calls the vectorised likelihood once on every particle's state and returns its `n` values.
fn evaluate<const D: usize, S: PyState<D>>(
    f: &ParticleFilter<S, ChaCha8Rng, D>,
    func: &Bound<'_, PyAny>,
    what: &str,
) -> PyResult<Vec<f64>> {
    if !func.is_callable() {
        return Err(bad(format!(
            "{what}: expected a callable taking an (n, d) array of states and returning n values"
        )));
    }
    let arr = states(func.py(), f)?;
    let out = func.call1((arr,))?;
    let n = f.particles().len();
    let values = common::float_array(&out, &[n], &format!("{what} (the callable's result)"))?;
    common::ensure_no_nan(&values, what)?;
    Ok(values)
}

/// Weighs `f` by per-particle values (linear likelihoods or log-likelihoods), GIL released.
fn weigh<const D: usize, S: PyState<D>>(
    py: Python<'_>,
    f: &mut ParticleFilter<S, ChaCha8Rng, D>,
    values: Vec<f64>,
    linear: bool,
) -> PyResult<()> {
    py.detach(|| {
        if linear {
            f.update_likelihoods(&values)
        } else {
            f.update_log_likelihoods(&values)
        }
    })
    .map_err(to_py)
}

/// A list of coordinates of a state.
fn row<const D: usize, S: PyState<D>>(s: &S) -> Vec<f64> {
    let mut out = Vec::with_capacity(S::DIM);
    s.write(&mut out);
    out
}

/// A scenario step on a point filter, atomically.
fn step<const D: usize>(
    py: Python<'_>,
    f: &mut ParticleFilter<Point<D>, ChaCha8Rng, D>,
    step: Step<D>,
    sensor: haptic_core::ContactSensor,
) -> PyResult<()> {
    py.detach(|| {
        let mut next = f.clone();
        next.apply_step(&step, sensor)?;
        *f = next;
        Ok(())
    })
    .map_err(to_py)
}

/// The particle filter (sequential importance resampling, optionally regularised) over points
/// in R^2 (``state="r2"``, on a 2D grid), points in R^3 (``"r3"``, 3D grid) or SE(2) poses
/// ``(x, y, theta)`` (``"se2"``, 2D grid; the marginal is over positions). The state defaults
/// to the grid's dimension's points.
///
/// ``ParticleFilter(grid, prior=None, state=None, particles=10000, seed=0, cell_size=1.0,
/// origin=None, motion_sigma=0.0, heading_sigma=0.0, ess_fraction=0.5, scheme="systematic",
/// regularise=False, bandwidth=None, bounded=True, proposal="motion", headings=None,
/// boxes=None)``: particles are drawn from the grid prior (``None`` / ``"uniform"`` or weights
/// of the grid's numpy shape) by a ChaCha8 generator seeded with ``seed`` (``seed_from_u64``, as
/// ``haptic replay --seed``), so a run is reproducible; ``motion_sigma`` / ``heading_sigma`` the
/// motion noise per axis (world units / radians); resampling when the effective sample size
/// falls below ``ess_fraction * particles`` by ``scheme`` (``"multinomial"``, ``"stratified"``,
/// ``"systematic"``, ``"residual"``); ``bounded`` makes the grid's box a wall (particles leaving
/// it get weight zero); ``proposal="manifold"`` draws part of the particles from reported wall
/// contacts in ``apply_step``; ``headings`` the ``(lo, hi)`` range of the initial SE(2) headings
/// (default ``(-pi, pi)``); ``boxes`` a known map as for ``HistogramFilter``.
#[pyclass(module = "haptic", name = "ParticleFilter")]
pub struct PyParticle(pub Inner);

#[pymethods]
impl PyParticle {
    #[new]
    #[pyo3(signature = (grid, prior=None, state=None, particles=10000, seed=0, cell_size=1.0,
        origin=None, motion_sigma=0.0, heading_sigma=0.0, ess_fraction=0.5, scheme="systematic",
        regularise=false, bandwidth=None, bounded=true, proposal="motion", headings=None,
        boxes=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        grid: Vec<usize>,
        prior: Option<&Bound<'_, PyAny>>,
        state: Option<&str>,
        particles: usize,
        seed: u64,
        cell_size: f64,
        origin: Option<Vec<f64>>,
        motion_sigma: f64,
        heading_sigma: f64,
        ess_fraction: f64,
        scheme: &str,
        regularise: bool,
        bandwidth: Option<f64>,
        bounded: bool,
        proposal: &str,
        headings: Option<(f64, f64)>,
        boxes: Option<Vec<Vec<usize>>>,
    ) -> PyResult<Self> {
        let scheme = match scheme {
            "multinomial" => Scheme::Multinomial,
            "stratified" => Scheme::Stratified,
            "systematic" => Scheme::Systematic,
            "residual" => Scheme::Residual,
            other => {
                return Err(bad(format!(
                    "scheme: expected \"multinomial\", \"stratified\", \"systematic\" or \"residual\", got {other:?}"
                )));
            }
        };
        let proposal = match proposal {
            "motion" => Proposal::Motion,
            "manifold" => Proposal::manifold(),
            other => {
                return Err(bad(format!(
                    "proposal: expected \"motion\" or \"manifold\", got {other:?}"
                )));
            }
        };
        let state = match state {
            Some(s) => s,
            None if grid.len() == 3 => "r3",
            None => "r2",
        };
        let wanted = if state == "r3" { 3 } else { 2 };
        if !matches!(state, "r2" | "r3" | "se2") {
            return Err(bad(format!(
                "state: expected \"r2\", \"r3\" or \"se2\", got {state:?}"
            )));
        }
        if grid.len() != wanted {
            return Err(bad(format!(
                "state {state:?} needs a {wanted}D grid, got {} sizes",
                grid.len()
            )));
        }
        let rng = ChaCha8Rng::seed_from_u64(seed);
        macro_rules! setup {
            ($d:literal) => {{
                let g: Grid<$d> = common::grid(&grid)?;
                let frame = common::frame(g, cell_size, origin)?;
                let prior = common::prior(g, prior, "prior")?;
                let map = common::map(g, boxes)?;
                let mut config = ParticleConfig::<$d> {
                    particles,
                    motion_sigma,
                    heading_sigma,
                    ess_fraction,
                    scheme,
                    regularise,
                    bandwidth,
                    proposal,
                    ..ParticleConfig::default()
                };
                if bounded {
                    config = config.bounded_by(frame);
                }
                (frame, prior, map, config)
            }};
        }
        let inner = match state {
            "r2" => {
                let (frame, prior, map, config) = setup!(2);
                let f = if map.is_empty() {
                    ParticleFilter::from_prior(frame, prior, config, rng)
                } else {
                    ParticleFilter::from_prior_on_map(frame, prior, map, config, rng)
                };
                Inner::R2(f.map_err(to_py)?)
            }
            "r3" => {
                let (frame, prior, map, config) = setup!(3);
                let f = if map.is_empty() {
                    ParticleFilter::from_prior(frame, prior, config, rng)
                } else {
                    ParticleFilter::from_prior_on_map(frame, prior, map, config, rng)
                };
                Inner::R3(f.map_err(to_py)?)
            }
            _ => {
                let (frame, prior, map, config) = setup!(2);
                let (lo, hi) = headings.unwrap_or((-PI, PI));
                let f = ParticleFilter::from_prior_with_headings(frame, prior, lo..hi, config, rng)
                    .and_then(|f| f.with_map(map));
                Inner::Se2(f.map_err(to_py)?)
            }
        };
        Ok(Self(inner))
    }

    /// Moves every particle by ``motion`` plus the motion noise: a displacement in world units
    /// (``d`` floats) for points, a body-frame rigid motion ``(dx, dy, dtheta)`` for SE(2) poses.
    /// Raises ``ZeroEvidence`` when every particle leaves the bounds; the filter is then
    /// unchanged.
    fn predict(&mut self, py: Python<'_>, motion: Vec<f64>) -> PyResult<()> {
        by_state!(&mut self.0, f => {
            let m = motion_of(f, &motion)?;
            py.detach(|| f.predict(&m)).map_err(to_py)
        })
    }

    /// Weighs the particles by a linear likelihood: ``likelihood`` is called ONCE with the
    /// ``(n, d)`` float64 array of every particle's state (``(x, y)``, ``(x, y, z)`` or
    /// ``(x, y, theta)``) and returns ``n`` finite non-negative values. Invalid values are
    /// ``ValueError``, values zero at every weighted particle ``ZeroEvidence``; an exception
    /// raised by the callable propagates. In every case the filter is unchanged.
    fn update_likelihood(&mut self, py: Python<'_>, likelihood: &Bound<'_, PyAny>) -> PyResult<()> {
        by_state!(&mut self.0, f => {
            let values = evaluate(f, likelihood, "likelihood")?;
            weigh(py, f, values, true)
        })
    }

    /// Weighs the particles by ``exp(log_likelihood(states))``: one call with the ``(n, d)``
    /// array of states, returning ``n`` log-likelihoods (``-inf`` impossible; NaN and ``+inf``
    /// are ``ValueError``). Errors as ``update_likelihood``.
    fn update_log_likelihood(
        &mut self,
        py: Python<'_>,
        log_likelihood: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        by_state!(&mut self.0, f => {
            let values = evaluate(f, log_likelihood, "log-likelihood")?;
            weigh(py, f, values, false)
        })
    }

    /// One step of a scenario, as ``haptic replay --backend particle`` takes it (point states
    /// only): the whole-cell move ``delta`` (``delta * cell_size``, the noise kernel ``noise``
    /// sampled per particle; ``motion_sigma`` is not applied), measured or commanded, then the
    /// wall readings ``walls`` weighed by ``sensor`` (default: perfect, radius 0). Atomic: on
    /// any error the filter (and its generator) is as it was.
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
        match &mut self.0 {
            Inner::R2(f) => {
                let s = Step {
                    motion: common::grid_move(delta, noise, commanded)?,
                    reading: Reading::of_walls(common::walls(walls)?),
                };
                step(py, f, s, sensor)
            }
            Inner::R3(f) => {
                let s = Step {
                    motion: common::grid_move(delta, noise, commanded)?,
                    reading: Reading::of_walls(common::walls(walls)?),
                };
                step(py, f, s, sensor)
            }
            Inner::Se2(_) => Err(bad(
                "apply_step takes scenario steps on point states (\"r2\", \"r3\"), not SE(2) poses",
            )),
        }
    }

    /// Resamples now with the configured scheme (and jitter, if regularised).
    fn resample(&mut self, py: Python<'_>) {
        by_state!(&mut self.0, f => py.detach(|| f.resample()))
    }

    /// The particles' weights binned on the grid: an ndarray of the grid's shape
    /// ``(depth, height, width)``, summing to 1 (for SE(2), the heading integrated out).
    fn marginal<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        by_state!(&self.0, f => {
            let m = py.detach(|| f.marginal());
            common::grid_array(py, m.grid(), m.into_mass())
        })
    }

    /// The MAP estimate: the mean state of the particles in the most probable cell (circular
    /// mean heading for SE(2)), as ``(x, y)``, ``(x, y, z)`` or ``(x, y, theta)``.
    fn map_estimate(&self) -> Vec<f64> {
        by_state!(&self.0, f => row(&f.map_estimate()))
    }

    /// The weighted mean position of the particles, in world units, x first.
    fn mean_position(&self) -> PyResult<Vec<f64>> {
        by_state!(&self.0, f => f
            .mean_position()
            .map(|p| p.coords.iter().copied().collect())
            .map_err(to_py))
    }

    /// The entropy of the binned marginal, in nats.
    fn entropy(&self) -> f64 {
        by_state!(&self.0, f => f.entropy())
    }

    /// The natural log of the evidence (a Monte Carlo estimate).
    fn log_evidence(&self) -> f64 {
        by_state!(&self.0, f => f.log_evidence())
    }

    /// The particles' states as an ``(n, d)`` float64 array (a copy).
    #[getter]
    fn particles<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        by_state!(&self.0, f => states(py, f))
    }

    /// The particles' normalised weights, an ``(n,)`` array (a copy).
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        by_state!(&self.0, f => PyArray1::from_slice(py, f.weights()))
    }

    /// The effective sample size ``1 / sum(w ** 2)``.
    fn effective_sample_size(&self) -> f64 {
        by_state!(&self.0, f => f.effective_sample_size())
    }

    /// How many times the particles were resampled.
    #[getter]
    fn resamplings(&self) -> usize {
        by_state!(&self.0, f => f.resamplings())
    }

    /// The state space: ``"r2"``, ``"r3"`` or ``"se2"``.
    #[getter]
    fn state(&self) -> &'static str {
        match self.0 {
            Inner::R2(_) => "r2",
            Inner::R3(_) => "r3",
            Inner::Se2(_) => "se2",
        }
    }

    /// The grid's sizes, x first: ``(width, height[, depth])``.
    #[getter]
    fn grid(&self) -> Vec<usize> {
        by_state!(&self.0, f => f.frame().grid().dims().to_vec())
    }

    /// The filter's state (particles, weights, configuration and the generator's position) as
    /// the Rust checkpoint JSON: a restored filter continues bit for bit as the original.
    fn to_json(&self, py: Python<'_>) -> PyResult<String> {
        by_state!(&self.0, f => crate::grid::to_json(py, f))
    }

    /// Restores a filter from ``to_json``'s output; ``ValueError`` for a malformed, truncated
    /// or mismatched state.
    #[staticmethod]
    fn from_json(py: Python<'_>, json: &str) -> PyResult<Self> {
        let dim = common::saved_dim(json)?;
        let v: serde_json::Value =
            serde_json::from_str(json).map_err(|e| bad(format!("invalid saved state: {e}")))?;
        let pose = v["particles"][0].is_object();
        py.detach(|| match (dim, pose) {
            (3, _) => checkpoint::from_json(json).map(Inner::R3),
            (_, true) => checkpoint::from_json(json).map(Inner::Se2),
            _ => checkpoint::from_json(json).map(Inner::R2),
        })
        .map(Self)
        .map_err(to_py)
    }

    /// Pickling goes through the checkpoint: ``from_json(to_json())``.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        let json = slf.borrow().to_json(slf.py())?;
        Ok((slf.get_type().getattr("from_json")?, (json,)))
    }

    fn __repr__(&self) -> String {
        let n = by_state!(&self.0, f => f.particles().len());
        format!(
            "ParticleFilter(grid={:?}, state={:?}, particles={n}, log_evidence={})",
            self.grid(),
            self.state(),
            self.log_evidence()
        )
    }
}
