//! The search policies of the policy crate: the speed law (eq. 3.14), Greedy, the GMM policy
//! (section 3.5.3, eq. 3.10-3.14) and the hybrid (section 3.6), each with
//! `velocity(map, entropy, direction, seed)` as `Policy::velocity` and `reset()`.
//!
//! The positions and directions are of 1 to 3 dimensions (the speed law's goal gives the
//! position's; a GMM policy's direction has the mixture's dimension minus the position's minus
//! one). Every policy holds a generator of its own (seeded at construction), read when a call
//! passes no `seed`.

use haptic_core::{Point, Vector};
use haptic_policy::control::{ControlConfig, GmmPolicy};
use haptic_policy::gmm::EmConfig;
use haptic_policy::{BeliefFeatures, Greedy, Hybrid, Policy, SpeedLaw};
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::by_dim;
use crate::common::{ByDim, bad, point, policy_err};
use crate::gmm::{PyGmm, bic_report, em_config, maybe_rng, samples_of, vector_of, weights_of};

/// The arguments of `SpeedLaw(goal, gain, min, max)`.
type LawArgs = (Vec<f64>, f64, f64, f64);

/// The directions, their dimension, the maps and the entropies of a fit.
type FitData = (Vec<f64>, usize, Vec<f64>, Vec<f64>);

/// A speed law of any of the three dimensions.
type AnyLaw = ByDim<SpeedLaw<1>, SpeedLaw<2>, SpeedLaw<3>>;

/// The velocity of a call: the generator of `seed` (an integer or a `Generator`), or `own`.
fn with_rng<T>(
    seed: Option<&Bound<'_, PyAny>>,
    own: &mut ChaCha8Rng,
    f: impl FnOnce(&mut dyn Rng) -> PyResult<T>,
) -> PyResult<T> {
    match seed.filter(|o| !o.is_none()) {
        None => f(own),
        Some(o) => match maybe_rng(o)? {
            Some(mut r) => f(r.get()),
            None => Err(bad(format!(
                "seed: expected a non-negative integer or a haptic.Generator, got {}",
                o.repr()?
            ))),
        },
    }
}

/// The belief features `(map, entropy)` and the current direction (zero when `None`) of a
/// call, in `P` and `D` dimensions; `check` also rejects non-finite values (for the policies
/// whose Rust code does not).
fn inputs<const D: usize, const P: usize>(
    map: &[f64],
    entropy: f64,
    direction: Option<&[f64]>,
    check: bool,
) -> PyResult<(BeliefFeatures<P>, Vector<D>)> {
    let fix = |v: &[f64], n: usize, what: &str| -> PyResult<()> {
        if v.len() != n {
            return Err(bad(format!(
                "{what}: expected {n} coordinates, got {}",
                v.len()
            )));
        }
        if check {
            crate::common::ensure_finite(v, what)?;
        }
        Ok(())
    };
    fix(map, P, "map")?;
    if check && !entropy.is_finite() {
        return Err(bad(format!("entropy: must be finite, got {entropy}")));
    }
    let direction = match direction {
        None => Vector::<D>::zeros(),
        Some(d) => {
            fix(d, D, "direction")?;
            Vector::<D>::from_column_slice(d)
        }
    };
    Ok((
        BeliefFeatures {
            map: Point::<P>::from_slice(map),
            entropy,
        },
        direction,
    ))
}

/// A policy of the Python classes that is a `Policy<D>`: what `Hybrid` is built of.
#[derive(Clone, Debug)]
pub enum Dyn<const D: usize> {
    /// `Greedy`.
    Greedy(Greedy<D>),
    /// `GmmPolicy` with a direction and a position of `D` dimensions.
    Gmm(Box<GmmPolicy<D>>),
    /// `Hybrid`.
    Hybrid(Box<Hybrid<Dyn<D>, Dyn<D>>>),
}

impl<const D: usize> Policy<D> for Dyn<D> {
    fn velocity(
        &mut self,
        belief: &BeliefFeatures<D>,
        direction: &Vector<D>,
        rng: &mut dyn Rng,
    ) -> haptic_policy::Result<Vector<D>> {
        match self {
            Dyn::Greedy(p) => p.velocity(belief, direction, rng),
            Dyn::Gmm(p) => p.velocity(belief, direction, rng),
            Dyn::Hybrid(p) => p.velocity(belief, direction, rng),
        }
    }

    fn reset(&mut self) {
        match self {
            Dyn::Greedy(p) => p.reset(),
            Dyn::Gmm(p) => p.reset(),
            Dyn::Hybrid(p) => p.reset(),
        }
    }
}

/// A policy of any of the three dimensions.
type AnyDyn = ByDim<Dyn<1>, Dyn<2>, Dyn<3>>;

/// `velocity` of a `Policy<D>`: the displacement as an ndarray.
fn velocity_of<'py, const D: usize>(
    py: Python<'py>,
    p: &mut impl Policy<D>,
    map: &[f64],
    entropy: f64,
    direction: Option<&[f64]>,
    check: bool,
    rng: &mut dyn Rng,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (belief, dir) = inputs::<D, D>(map, entropy, direction, check)?;
    let v = p.velocity(&belief, &dir, rng).map_err(policy_err)?;
    Ok(PyArray1::from_slice(py, v.as_slice()))
}

/// A copy of a Python policy (`Greedy`, `GmmPolicy` of equal dimensions or `Hybrid`) as a
/// `Policy`.
fn dyn_of(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<AnyDyn> {
    if let Ok(g) = obj.cast::<PyGreedy>() {
        return Ok(match &g.borrow().inner {
            ByDim::D1(p) => ByDim::D1(Dyn::Greedy(*p)),
            ByDim::D2(p) => ByDim::D2(Dyn::Greedy(*p)),
            ByDim::D3(p) => ByDim::D3(Dyn::Greedy(*p)),
        });
    }
    if let Ok(g) = obj.cast::<PyGmmPolicy>() {
        let g = g.borrow();
        return match &g.inner {
            GmmInner::D1P1(p) => Ok(ByDim::D1(Dyn::Gmm(Box::new(p.clone())))),
            GmmInner::D2P2(p) => Ok(ByDim::D2(Dyn::Gmm(Box::new(p.clone())))),
            GmmInner::D3P3(p) => Ok(ByDim::D3(Dyn::Gmm(Box::new(p.clone())))),
            _ => Err(bad(format!(
                "{what}: a GmmPolicy with a direction in {} dimensions and a position in {} \
                 is not a policy of one dimension",
                g.direction_dim(),
                g.position_dim()
            ))),
        };
    }
    if let Ok(h) = obj.cast::<PyHybrid>() {
        return Ok(match &h.borrow().inner {
            ByDim::D1(p) => ByDim::D1(Dyn::Hybrid(Box::new(p.clone()))),
            ByDim::D2(p) => ByDim::D2(Dyn::Hybrid(Box::new(p.clone()))),
            ByDim::D3(p) => ByDim::D3(Dyn::Hybrid(Box::new(p.clone()))),
        });
    }
    Err(bad(format!(
        "{what}: expected a Greedy, GmmPolicy or Hybrid, got {}",
        obj.get_type().name()?
    )))
}

/// The speed law (eq. 3.14): the amplitude of the velocity from a proportional controller on
/// the believed distance to the goal, ``nu = clamp(gain * |goal - map|, min, max)``
/// (``haptic_policy::SpeedLaw``).
///
/// ``SpeedLaw(goal, gain, min, max)``: ``goal`` of 1 to 3 finite coordinates (the dimension of
/// the positions), ``gain`` positive (per step), ``0 <= min <= max``, ``max > 0`` (metres per
/// step); ``ValueError`` otherwise. ``speed(map)`` is the speed at a believed position,
/// ``velocity(direction, map)`` the direction scaled to it.
#[pyclass(module = "haptic", name = "SpeedLaw", frozen)]
#[derive(Clone)]
pub struct PySpeedLaw {
    law: AnyLaw,
    gain: f64,
    min: f64,
}

fn law<const D: usize>(goal: &[f64], gain: f64, min: f64, max: f64) -> PyResult<SpeedLaw<D>> {
    SpeedLaw::new(point::<D>(goal, "goal")?, gain, min, max).map_err(policy_err)
}

#[pymethods]
impl PySpeedLaw {
    #[new]
    fn new(goal: Vec<f64>, gain: f64, min: f64, max: f64) -> PyResult<Self> {
        let law = match goal.len() {
            1 => ByDim::D1(law::<1>(&goal, gain, min, max)?),
            2 => ByDim::D2(law::<2>(&goal, gain, min, max)?),
            3 => ByDim::D3(law::<3>(&goal, gain, min, max)?),
            n => {
                return Err(bad(format!("goal: expected 1 to 3 coordinates, got {n}")));
            }
        };
        Ok(Self { law, gain, min })
    }

    /// The goal, a list of ``dim`` coordinates.
    #[getter]
    fn goal(&self) -> Vec<f64> {
        by_dim!(&self.law, l => l.goal().coords.as_slice().to_vec())
    }

    /// The proportional gain (per step).
    #[getter]
    fn gain(&self) -> f64 {
        self.gain
    }

    /// The least speed (metres per step).
    #[getter]
    fn min(&self) -> f64 {
        self.min
    }

    /// The largest speed (metres per step).
    #[getter]
    fn max_speed(&self) -> f64 {
        by_dim!(&self.law, l => l.max_speed())
    }

    /// The dimension of the positions (that of the goal).
    #[getter]
    fn dim(&self) -> usize {
        by_dim!(&self.law, l => l.goal().len())
    }

    /// The speed for a believed position ``map``: ``clamp(gain * |goal - map|, min, max)``.
    fn speed(&self, map: Vec<f64>) -> PyResult<f64> {
        by_dim!(&self.law, l => Ok(l.speed(&point(&map, "map")?)))
    }

    /// ``direction`` (normalised; zero stays zero) scaled to the speed at ``map``, an ndarray.
    fn velocity<'py>(
        &self,
        py: Python<'py>,
        direction: Vec<f64>,
        map: Vec<f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        by_dim!(&self.law, l => {
            let d = point(&direction, "direction")?.coords;
            let v = l.velocity(&d, &point(&map, "map")?);
            Ok(PyArray1::from_slice(py, v.as_slice()))
        })
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, LawArgs)> {
        let s = slf.get();
        Ok((
            slf.get_type().into_any(),
            (s.goal(), s.gain, s.min, s.max_speed()),
        ))
    }

    fn __repr__(&self) -> String {
        format!(
            "SpeedLaw(goal={:?}, gain={}, min={}, max={})",
            self.goal(),
            self.gain,
            self.min,
            self.max_speed()
        )
    }
}

/// The greedy policy (section 3.6): straight from the believed position to the goal at the
/// speed law's speed, ignoring the uncertainty (``haptic_policy::Greedy``). Where the believed
/// position is the goal it keeps the current direction.
///
/// ``Greedy(speed, seed=0)`` with ``speed`` a ``SpeedLaw`` (which holds the goal); ``seed``
/// seeds the policy's own generator (Greedy draws nothing; it is there for the common
/// ``velocity`` signature). ``velocity(map, entropy, direction=None, seed=None)`` returns the
/// displacement ``(goal - map) / |goal - map| * speed(map)`` as an ndarray.
#[pyclass(module = "haptic", name = "Greedy")]
pub struct PyGreedy {
    inner: ByDim<Greedy<1>, Greedy<2>, Greedy<3>>,
    speed: PySpeedLaw,
    rng: ChaCha8Rng,
}

#[pymethods]
impl PyGreedy {
    #[new]
    #[pyo3(signature = (speed, seed=0))]
    fn new(speed: &PySpeedLaw, seed: u64) -> Self {
        let speed = speed.clone();
        let inner = match speed.law {
            ByDim::D1(l) => ByDim::D1(Greedy::new(l)),
            ByDim::D2(l) => ByDim::D2(Greedy::new(l)),
            ByDim::D3(l) => ByDim::D3(Greedy::new(l)),
        };
        Self {
            inner,
            speed,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// The displacement to command for the next step (``Policy::velocity``), an ndarray:
    /// ``map`` the believed position ``x_map``, ``entropy`` the uncertainty ``U`` (nats),
    /// ``direction`` the current direction of motion (zero when ``None``: before the first
    /// move), ``seed`` an integer or a ``Generator`` (the policy's own generator when
    /// ``None``).
    #[pyo3(signature = (map, entropy, direction=None, seed=None))]
    fn velocity<'py>(
        &mut self,
        py: Python<'py>,
        map: Vec<f64>,
        entropy: f64,
        direction: Option<Vec<f64>>,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let Self { inner, rng, .. } = self;
        with_rng(
            seed,
            rng,
            |r| by_dim!(inner, p => velocity_of(py, p, &map, entropy, direction.as_deref(), true, r)),
        )
    }

    /// The unit direction from a believed position to the goal (zero at the goal).
    fn direction<'py>(
        &self,
        py: Python<'py>,
        map: Vec<f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        by_dim!(&self.inner, p => {
            let d = p.direction(&point(&map, "map")?);
            Ok(PyArray1::from_slice(py, d.as_slice()))
        })
    }

    /// Forgets what the policy keeps between steps (nothing, for Greedy).
    fn reset(&mut self) {
        by_dim!(&mut self.inner, p => p.reset())
    }

    /// The speed law.
    #[getter]
    fn speed(&self) -> PySpeedLaw {
        self.speed.clone()
    }

    fn __repr__(&self) -> String {
        format!("Greedy({})", self.speed.__repr__())
    }
}

/// The GMM policies of every pair of dimensions (direction `D`, position `P`).
#[derive(Clone)]
pub enum GmmInner {
    /// `D = 1, P = 1`.
    D1P1(GmmPolicy<1, 1>),
    /// `D = 1, P = 2`.
    D1P2(GmmPolicy<1, 2>),
    /// `D = 1, P = 3`.
    D1P3(GmmPolicy<1, 3>),
    /// `D = 2, P = 1`.
    D2P1(GmmPolicy<2, 1>),
    /// `D = 2, P = 2`.
    D2P2(GmmPolicy<2, 2>),
    /// `D = 2, P = 3`.
    D2P3(GmmPolicy<2, 3>),
    /// `D = 3, P = 1`.
    D3P1(GmmPolicy<3, 1>),
    /// `D = 3, P = 2`.
    D3P2(GmmPolicy<3, 2>),
    /// `D = 3, P = 3`.
    D3P3(GmmPolicy<3, 3>),
}

/// Runs `$body` with `$p` bound to the policy inside a [`GmmInner`].
macro_rules! by_dp {
    ($e:expr, $p:ident => $body:expr) => {
        match $e {
            GmmInner::D1P1($p) => $body,
            GmmInner::D1P2($p) => $body,
            GmmInner::D1P3($p) => $body,
            GmmInner::D2P1($p) => $body,
            GmmInner::D2P2($p) => $body,
            GmmInner::D2P3($p) => $body,
            GmmInner::D3P1($p) => $body,
            GmmInner::D3P2($p) => $body,
            GmmInner::D3P3($p) => $body,
        }
    };
}

/// Builds the [`GmmInner`] of direction dimension `$d` (1 to 3) with `$law` a `SpeedLaw<P>`
/// of the variant's position dimension, by `$make(law)`, a `Result<GmmPolicy<D, P>>`.
macro_rules! gmm_inner {
    ($d:expr, $law:expr, $l:ident => $make:expr) => {
        match ($d, $law) {
            (1, ByDim::D1($l)) => $make.map(GmmInner::D1P1),
            (1, ByDim::D2($l)) => $make.map(GmmInner::D1P2),
            (1, ByDim::D3($l)) => $make.map(GmmInner::D1P3),
            (2, ByDim::D1($l)) => $make.map(GmmInner::D2P1),
            (2, ByDim::D2($l)) => $make.map(GmmInner::D2P2),
            (2, ByDim::D3($l)) => $make.map(GmmInner::D2P3),
            (3, ByDim::D1($l)) => $make.map(GmmInner::D3P1),
            (3, ByDim::D2($l)) => $make.map(GmmInner::D3P2),
            (3, ByDim::D3($l)) => $make.map(GmmInner::D3P3),
            (d, _) => Err(bad(format!(
                "direction_dim: a direction of 1 to 3 dimensions, got {d}"
            ))),
        }
    };
}

/// The GMM policy of section 3.5.3 (``haptic_policy::control::GmmPolicy``): a ``Gmm`` over
/// ``[direction (D), believed position (P), uncertainty U (1)]`` conditioned on
/// ``(x_map, U)`` at every step (eq. 3.10), read out by the direction-weighted expectation
/// (eq. 3.12-3.13) that keeps the current mode, at the speed law's speed (eq. 3.14). At the
/// start of a run (no current direction) and when the tracked mode's conditional weight falls
/// below ``vanish_threshold``, a mode is drawn from the conditional weights.
///
/// ``GmmPolicy(gmm, speed, vanish_threshold=0.01, seed=0)``: ``P`` is the speed law's
/// dimension, ``D = gmm.dim - P - 1`` (1 to 3); ``seed`` seeds the policy's own generator,
/// which ``velocity`` reads when given no ``seed``. ``GmmPolicy.fit`` learns one from
/// demonstrations (BIC over candidate sizes). ``reset()`` forgets the tracked mode (call it
/// before a new run). Only with ``D = P`` can it be part of a ``Hybrid``.
#[pyclass(module = "haptic", name = "GmmPolicy")]
pub struct PyGmmPolicy {
    inner: GmmInner,
    speed: PySpeedLaw,
    rng: ChaCha8Rng,
}

impl PyGmmPolicy {
    fn build(
        gmm: haptic_policy::gmm::Gmm,
        speed: PySpeedLaw,
        config: ControlConfig,
        seed: u64,
    ) -> PyResult<Self> {
        let p = speed.dim();
        let d = gmm
            .dim()
            .checked_sub(p + 1)
            .filter(|d| (1..=3).contains(d))
            .ok_or_else(|| {
                bad(format!(
                    "gmm: a policy with a position in {p} dimensions needs a mixture of dimension \
                 D + {p} + 1 with a direction of D = 1 to 3 dimensions, got dimension {}",
                    gmm.dim()
                ))
            })?;
        let inner = gmm_inner!(d, speed.law.clone(), l => {
            GmmPolicy::with_dimensions(gmm, l, config).map_err(policy_err)
        })?;
        Ok(Self {
            inner,
            speed,
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    fn direction_dim(&self) -> usize {
        by_dp!(&self.inner, p => p.gmm().dim() - p.speed().goal().len() - 1)
    }

    fn position_dim(&self) -> usize {
        self.speed.dim()
    }
}

/// `next_velocity` or `direction` of a GMM policy of any dimensions.
#[allow(clippy::too_many_arguments)]
fn gmm_step<'py, const D: usize, const P: usize>(
    py: Python<'py>,
    p: &mut GmmPolicy<D, P>,
    map: &[f64],
    entropy: f64,
    direction: Option<&[f64]>,
    unit: bool,
    rng: &mut dyn Rng,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (belief, dir) = inputs::<D, P>(map, entropy, direction, false)?;
    let v = if unit {
        p.direction(&belief, &dir, rng)
    } else {
        p.next_velocity(&belief, &dir, rng)
    }
    .map_err(policy_err)?;
    Ok(PyArray1::from_slice(py, v.as_slice()))
}

/// The demonstration samples `(direction, belief)` of a GMM policy fit.
fn demonstrations<const D: usize, const P: usize>(
    directions: &[f64],
    maps: &[f64],
    entropies: &[f64],
) -> Vec<(Vector<D>, BeliefFeatures<P>)> {
    directions
        .chunks_exact(D)
        .zip(maps.chunks_exact(P))
        .zip(entropies)
        .map(|((d, m), &u)| {
            (
                Vector::<D>::from_column_slice(d),
                BeliefFeatures {
                    map: Point::<P>::from_slice(m),
                    entropy: u,
                },
            )
        })
        .collect()
}

/// The arrays of a GMM policy fit, checked for their shapes: directions `(n, D)`, maps
/// `(n, P)`, entropies `(n,)`.
fn fit_arrays(
    directions: &Bound<'_, PyAny>,
    maps: &Bound<'_, PyAny>,
    entropies: &Bound<'_, PyAny>,
    p: usize,
) -> PyResult<FitData> {
    let (dirs, d) = samples_of(directions, None, "directions")?;
    let (m, _) = samples_of(maps, Some(p), "maps")?;
    let u = vector_of(entropies, "entropies")?;
    let n = dirs.len() / d.max(1);
    if m.len() / p != n || u.len() != n {
        return Err(bad(format!(
            "{n} directions, {} maps and {} entropies",
            m.len() / p,
            u.len()
        )));
    }
    Ok((dirs, d, m, u))
}

/// What a bracketed or plain fit of a GMM policy needs.
struct FitArgs<'a> {
    dirs: &'a [f64],
    maps: &'a [f64],
    entropies: &'a [f64],
    weights: Option<&'a [f64]>,
    candidates: &'a [usize],
    config: EmConfig,
    restarts: Option<usize>,
}

/// `GmmPolicy::fit` (or `fit_bracketed` with `restarts`), GIL released by the caller.
fn fit_policy<const D: usize, const P: usize>(
    a: &FitArgs<'_>,
    law: SpeedLaw<P>,
    rng: &mut dyn Rng,
) -> haptic_policy::Result<(GmmPolicy<D, P>, haptic_policy::gmm::BicReport)> {
    let samples = demonstrations::<D, P>(a.dirs, a.maps, a.entropies);
    match a.restarts {
        None => GmmPolicy::fit(&samples, a.weights, a.candidates, &a.config, law, rng),
        Some(r) => {
            GmmPolicy::fit_bracketed(&samples, a.weights, a.candidates, &a.config, r, law, rng)
        }
    }
}

/// Both fits of [`PyGmmPolicy`].
#[allow(clippy::too_many_arguments)]
fn fit_gmm_policy<'py>(
    py: Python<'py>,
    directions: &Bound<'py, PyAny>,
    maps: &Bound<'py, PyAny>,
    entropies: &Bound<'py, PyAny>,
    candidates: Vec<usize>,
    speed: PySpeedLaw,
    weights: Option<&Bound<'py, PyAny>>,
    restarts: Option<usize>,
    seed: Option<&Bound<'py, PyAny>>,
    config: EmConfig,
) -> PyResult<(PyGmmPolicy, Bound<'py, PyDict>)> {
    let p = speed.dim();
    let (dirs, d, m, u) = fit_arrays(directions, maps, entropies, p)?;
    let w = weights_of(weights, "weights")?;
    let mut rng = crate::gmm::rng_arg(seed, 0)?;
    let r = rng.get();
    let args = FitArgs {
        dirs: &dirs,
        maps: &m,
        entropies: &u,
        weights: w.as_deref(),
        candidates: &candidates,
        config,
        restarts,
    };
    let mut report = None;
    let inner = py.detach(|| {
        gmm_inner!(d, speed.law.clone(), l => {
            fit_policy(&args, l, r).map_err(policy_err).map(|(pol, rep)| {
                report = Some(rep);
                pol
            })
        })
    })?;
    let report = report.ok_or_else(|| bad("the fit returned no report"))?;
    Ok((
        PyGmmPolicy {
            inner,
            speed,
            rng: ChaCha8Rng::seed_from_u64(0),
        },
        bic_report(py, report)?,
    ))
}

#[pymethods]
impl PyGmmPolicy {
    #[new]
    #[pyo3(signature = (gmm, speed, vanish_threshold=0.01, seed=0))]
    fn new(gmm: &PyGmm, speed: &PySpeedLaw, vanish_threshold: f64, seed: u64) -> PyResult<Self> {
        let speed = speed.clone();
        Self::build(
            gmm.0.clone(),
            speed,
            ControlConfig { vanish_threshold },
            seed,
        )
    }

    /// Fits the policy to demonstrations (``GmmPolicy::fit``): ``directions`` an ``(n, D)``
    /// array (normalised here; a zero or non-finite one is a ``ValueError``), ``maps`` the
    /// ``(n, P)`` believed positions, ``entropies`` the ``n`` uncertainties; the mixture over
    /// ``[direction, x_map, U]`` is selected by BIC among ``candidates`` (``Gmm.select_by_bic``,
    /// from ``seed``, an integer or a ``Generator``; EM options as ``Gmm.fit``) and the policy
    /// built with the default ``vanish_threshold`` (and its own generator seeded with 0).
    /// Returns ``(policy, report)``, the report that of ``Gmm.select_by_bic``. The GIL is
    /// released during the fit.
    #[staticmethod]
    #[pyo3(signature = (directions, maps, entropies, candidates, speed, weights=None, *,
        seed=None, max_iterations=200, tolerance=1e-6, covariance_floor=1e-6))]
    #[allow(clippy::too_many_arguments)]
    fn fit<'py>(
        py: Python<'py>,
        directions: &Bound<'py, PyAny>,
        maps: &Bound<'py, PyAny>,
        entropies: &Bound<'py, PyAny>,
        candidates: Vec<usize>,
        speed: &PySpeedLaw,
        weights: Option<&Bound<'py, PyAny>>,
        seed: Option<&Bound<'py, PyAny>>,
        max_iterations: usize,
        tolerance: f64,
        covariance_floor: f64,
    ) -> PyResult<(Self, Bound<'py, PyDict>)> {
        let config = em_config(1, max_iterations, tolerance, covariance_floor);
        fit_gmm_policy(
            py,
            directions,
            maps,
            entropies,
            candidates,
            speed.clone(),
            weights,
            None,
            seed,
            config,
        )
    }

    /// ``GmmPolicy.fit`` with ``Gmm.select_by_bic_bracketed``: the candidates widened until
    /// BIC's choice is interior, each fitted from its own stream and the best of ``restarts``
    /// seedings kept (``GmmPolicy::fit_bracketed``, as the table and socket studies fit).
    #[staticmethod]
    #[pyo3(signature = (directions, maps, entropies, candidates, speed, weights=None, *,
        restarts=1, seed=None, max_iterations=200, tolerance=1e-6, covariance_floor=1e-6))]
    #[allow(clippy::too_many_arguments)]
    fn fit_bracketed<'py>(
        py: Python<'py>,
        directions: &Bound<'py, PyAny>,
        maps: &Bound<'py, PyAny>,
        entropies: &Bound<'py, PyAny>,
        candidates: Vec<usize>,
        speed: &PySpeedLaw,
        weights: Option<&Bound<'py, PyAny>>,
        restarts: usize,
        seed: Option<&Bound<'py, PyAny>>,
        max_iterations: usize,
        tolerance: f64,
        covariance_floor: f64,
    ) -> PyResult<(Self, Bound<'py, PyDict>)> {
        let config = em_config(1, max_iterations, tolerance, covariance_floor);
        fit_gmm_policy(
            py,
            directions,
            maps,
            entropies,
            candidates,
            speed.clone(),
            weights,
            Some(restarts),
            seed,
            config,
        )
    }

    /// The displacement to command for the next step (``Policy::velocity``, or
    /// ``next_velocity`` when ``D != P``), an ndarray of ``D`` values: ``map`` the believed
    /// position (``P`` values), ``entropy`` the uncertainty ``U``, ``direction`` the current
    /// direction of motion (zero when ``None``: a mode is then drawn), ``seed`` an integer or
    /// a ``Generator`` (the policy's own generator when ``None``). Updates the tracked mode.
    #[pyo3(signature = (map, entropy, direction=None, seed=None))]
    fn velocity<'py>(
        &mut self,
        py: Python<'py>,
        map: Vec<f64>,
        entropy: f64,
        direction: Option<Vec<f64>>,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let Self { inner, rng, .. } = self;
        with_rng(
            seed,
            rng,
            |r| by_dp!(inner, p => gmm_step(py, p, &map, entropy, direction.as_deref(), false, r)),
        )
    }

    /// The unit direction of the next step (the velocity before the speed law), updating the
    /// tracked mode as ``velocity`` does.
    #[pyo3(signature = (map, entropy, direction=None, seed=None))]
    fn direction<'py>(
        &mut self,
        py: Python<'py>,
        map: Vec<f64>,
        entropy: f64,
        direction: Option<Vec<f64>>,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let Self { inner, rng, .. } = self;
        with_rng(
            seed,
            rng,
            |r| by_dp!(inner, p => gmm_step(py, p, &map, entropy, direction.as_deref(), true, r)),
        )
    }

    /// The modes of the conditional at a belief: ``[(unit direction, conditional weight),
    /// ...]``, the ``count`` most likely first (eq. 3.10, not re-weighted by eq. 3.12).
    #[pyo3(signature = (map, entropy, count=3))]
    fn modes<'py>(
        &mut self,
        py: Python<'py>,
        map: Vec<f64>,
        entropy: f64,
        count: usize,
    ) -> PyResult<Vec<(Bound<'py, PyArray1<f64>>, f64)>> {
        by_dp!(&mut self.inner, p => {
            let (belief, _) = inputs_p(p, &map, entropy)?;
            Ok(p.modes(&belief, count)
                .map_err(policy_err)?
                .into_iter()
                .map(|(d, w)| (PyArray1::from_slice(py, d.as_slice()), w))
                .collect())
        })
    }

    /// Forgets the tracked mode (``Policy::reset``): call it before a new run.
    fn reset(&mut self) {
        by_dp!(&mut self.inner, p => p.forget_mode())
    }

    /// The tracked mode (a component of the mixture), or ``None``.
    #[getter]
    fn mode(&self) -> Option<usize> {
        by_dp!(&self.inner, p => p.mode())
    }

    /// The mixture over ``[direction, position, U]``.
    #[getter]
    fn gmm(&self) -> PyGmm {
        by_dp!(&self.inner, p => PyGmm(p.gmm().clone()))
    }

    /// The speed law.
    #[getter]
    fn speed(&self) -> PySpeedLaw {
        self.speed.clone()
    }

    /// The conditional weight below which the tracked mode has vanished.
    #[getter]
    fn vanish_threshold(&self) -> f64 {
        by_dp!(&self.inner, p => p.config().vanish_threshold)
    }

    /// The dimensions ``(D, P)`` of the direction and of the position.
    #[getter]
    fn dims(&self) -> (usize, usize) {
        (self.direction_dim(), self.position_dim())
    }

    fn __repr__(&self) -> String {
        let (d, p) = self.dims();
        format!(
            "GmmPolicy(components={}, direction_dim={d}, position_dim={p})",
            by_dp!(&self.inner, q => q.gmm().len())
        )
    }
}

/// The belief features of a call of a policy with positions of `P` dimensions.
fn inputs_p<const D: usize, const P: usize>(
    _p: &GmmPolicy<D, P>,
    map: &[f64],
    entropy: f64,
) -> PyResult<(BeliefFeatures<P>, Vector<D>)> {
    inputs::<D, P>(map, entropy, None, false)
}

/// The hybrid policy (section 3.6, ``haptic_policy::Hybrid``): ``first`` (the GMM policy in
/// the thesis) until the uncertainty falls below ``threshold``, then ``then`` (Greedy) for
/// the rest of the run.
///
/// ``Hybrid(first, then, threshold, seed=0)``: ``first`` and ``then`` are ``Greedy``,
/// ``GmmPolicy`` (direction and position of one dimension) or ``Hybrid`` policies of the same
/// dimension, copied (the hybrid's parts are its own; later calls on the originals do not
/// affect it); ``threshold`` finite (nats). ``reset()`` re-arms the switch and resets both
/// parts; ``switched`` says whether it has switched in this run.
#[pyclass(module = "haptic", name = "Hybrid")]
pub struct PyHybrid {
    inner: ByDim<Hybrid<Dyn<1>, Dyn<1>>, Hybrid<Dyn<2>, Dyn<2>>, Hybrid<Dyn<3>, Dyn<3>>>,
    threshold: f64,
    rng: ChaCha8Rng,
}

#[pymethods]
impl PyHybrid {
    #[new]
    #[pyo3(signature = (first, then, threshold, seed=0))]
    fn new(
        first: &Bound<'_, PyAny>,
        then: &Bound<'_, PyAny>,
        threshold: f64,
        seed: u64,
    ) -> PyResult<Self> {
        let inner = match (dyn_of(first, "first")?, dyn_of(then, "then")?) {
            (ByDim::D1(a), ByDim::D1(b)) => ByDim::D1(Hybrid::new(a, b, threshold)),
            (ByDim::D2(a), ByDim::D2(b)) => ByDim::D2(Hybrid::new(a, b, threshold)),
            (ByDim::D3(a), ByDim::D3(b)) => ByDim::D3(Hybrid::new(a, b, threshold)),
            _ => {
                return Err(bad(
                    "then: the two policies of a Hybrid must be of the same dimension",
                ));
            }
        };
        let inner = match inner {
            ByDim::D1(h) => ByDim::D1(h.map_err(policy_err)?),
            ByDim::D2(h) => ByDim::D2(h.map_err(policy_err)?),
            ByDim::D3(h) => ByDim::D3(h.map_err(policy_err)?),
        };
        Ok(Self {
            inner,
            threshold,
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// The displacement to command for the next step (``Policy::velocity``), an ndarray: that
    /// of ``first`` until ``entropy`` is below the threshold, of ``then`` from there on.
    /// Arguments as ``Greedy.velocity``.
    #[pyo3(signature = (map, entropy, direction=None, seed=None))]
    fn velocity<'py>(
        &mut self,
        py: Python<'py>,
        map: Vec<f64>,
        entropy: f64,
        direction: Option<Vec<f64>>,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let Self { inner, rng, .. } = self;
        with_rng(
            seed,
            rng,
            |r| by_dim!(inner, p => velocity_of(py, p, &map, entropy, direction.as_deref(), true, r)),
        )
    }

    /// Re-arms the switch and resets both parts (``Policy::reset``): call it before a new run.
    fn reset(&mut self) {
        by_dim!(&mut self.inner, p => p.reset())
    }

    /// Whether the hybrid has switched to its second policy in this run.
    #[getter]
    fn switched(&self) -> bool {
        by_dim!(&self.inner, p => p.switched())
    }

    /// The entropy (nats) below which it switches.
    #[getter]
    fn threshold(&self) -> f64 {
        self.threshold
    }

    fn __repr__(&self) -> String {
        format!(
            "Hybrid(threshold={}, switched={})",
            self.threshold,
            self.switched()
        )
    }
}
