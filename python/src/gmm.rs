//! Gaussian mixture models of the policy crate (`haptic_policy::gmm`): weighted EM, BIC
//! selection, densities, sampling, conditioning (eq. 3.10), regression (eq. 3.11) and the
//! JSON format; and the seeded generator every random draw of the policy bindings reads.
//!
//! Data sets are `(n, d)` float64 arrays (one sample per row), the layout of
//! `haptic_policy::gmm::Samples`; fits run with the GIL released.

use std::path::PathBuf;

use haptic_policy::gmm::{
    BicReport, BicSelection, CandidateEdge, Conditioner, EmConfig, FitReport, Gmm, Samples,
    free_parameters, select_by_bic, select_by_bic_bracketed,
};
use nalgebra::{DMatrix, DVector};
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{array_nd, bad, policy_err, real_array};

/// A seeded random generator (ChaCha8, ``seed_from_u64(seed)``, as the Rust studies and
/// ``haptic replay --seed`` use): pass it as ``seed=`` to a fit, a selection, ``Gmm.sample``
/// or a policy's ``velocity`` and its stream continues from call to call, so that a sequence of
/// calls is reproducible from one seed.
///
/// ``Generator(seed=0)``. ``random()`` draws one uniform float in ``[0, 1)`` from the stream;
/// ``to_json()`` / ``from_json(s)`` save and restore the stream's position (and pickling goes
/// through them).
#[pyclass(module = "haptic", name = "Generator")]
#[derive(Clone)]
pub struct PyGenerator(pub ChaCha8Rng);

#[pymethods]
impl PyGenerator {
    #[new]
    #[pyo3(signature = (seed=0))]
    fn new(seed: u64) -> Self {
        Self(ChaCha8Rng::seed_from_u64(seed))
    }

    /// One uniform float in ``[0, 1)`` from the stream (``rng.random::<f64>()``).
    fn random(&mut self) -> f64 {
        self.0.random::<f64>()
    }

    /// The generator's state (seed, stream and position) as JSON.
    fn to_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.0).map_err(|e| bad(format!("generator: {e}")))
    }

    /// A generator restored from ``to_json``'s output, at the same position of its stream.
    #[staticmethod]
    fn from_json(json: &str) -> PyResult<Self> {
        serde_json::from_str(json)
            .map(Self)
            .map_err(|e| bad(format!("invalid saved generator: {e}")))
    }

    /// Pickling goes through ``from_json(to_json())``.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        let json = slf.borrow().to_json()?;
        Ok((slf.get_type().getattr("from_json")?, (json,)))
    }

    fn __repr__(&self) -> String {
        format!(
            "<haptic.Generator ChaCha8 at word {}>",
            self.0.get_word_pos()
        )
    }
}

/// The generator of a `seed` argument: a fresh one from an integer, the stream of a
/// [`PyGenerator`] (borrowed, so that it advances), or one seeded with `default` for `None`.
pub enum RngArg<'py> {
    /// A generator of this call only.
    Own(Box<ChaCha8Rng>),
    /// A Python `Generator`, whose stream continues.
    Shared(PyRefMut<'py, PyGenerator>),
}

impl RngArg<'_> {
    /// The generator.
    pub fn get(&mut self) -> &mut ChaCha8Rng {
        match self {
            RngArg::Own(r) => r,
            RngArg::Shared(g) => &mut g.0,
        }
    }
}

/// Reads a `seed` argument: `None` (a generator seeded with `default`), a non-negative integer
/// or a `haptic.Generator`.
pub fn rng_arg<'py>(obj: Option<&Bound<'py, PyAny>>, default: u64) -> PyResult<RngArg<'py>> {
    match obj.filter(|o| !o.is_none()) {
        None => Ok(RngArg::Own(Box::new(ChaCha8Rng::seed_from_u64(default)))),
        Some(o) => maybe_rng(o)?.ok_or_else(|| {
            bad(format!(
                "seed: expected a non-negative integer or a haptic.Generator, got {}",
                o.repr().map_or_else(|_| "?".into(), |r| r.to_string())
            ))
        }),
    }
}

/// A `seed` argument that is given (an integer or a `Generator`), `None` if it is neither.
pub fn maybe_rng<'py>(o: &Bound<'py, PyAny>) -> PyResult<Option<RngArg<'py>>> {
    if let Ok(g) = o.cast::<PyGenerator>() {
        let g = g
            .try_borrow_mut()
            .map_err(|_| bad("seed: the Generator is in use by another call"))?;
        return Ok(Some(RngArg::Shared(g)));
    }
    Ok(o.extract::<u64>()
        .ok()
        .map(|s| RngArg::Own(Box::new(ChaCha8Rng::seed_from_u64(s)))))
}

/// An `(n, d)` data set (any `n`, `d` from the array unless `dim` is given) and its dimension.
pub fn samples_of(
    obj: &Bound<'_, PyAny>,
    dim: Option<usize>,
    what: &str,
) -> PyResult<(Vec<f64>, usize)> {
    let (values, shape) = array_nd(obj, 2, dim, what)?;
    Ok((values, shape[1]))
}

/// An optional 1-D array of per-sample weights.
pub fn weights_of(obj: Option<&Bound<'_, PyAny>>, what: &str) -> PyResult<Option<Vec<f64>>> {
    match obj.filter(|o| !o.is_none()) {
        None => Ok(None),
        Some(o) => Ok(Some(array_nd(o, 1, None, what)?.0)),
    }
}

/// A 1-D array of values (any length).
pub fn vector_of(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<f64>> {
    Ok(array_nd(obj, 1, None, what)?.0)
}

/// The EM configuration from the keyword arguments (validated by the fits).
pub fn em_config(
    components: usize,
    max_iterations: usize,
    tolerance: f64,
    covariance_floor: f64,
) -> EmConfig {
    EmConfig {
        components,
        max_iterations,
        tolerance,
        covariance_floor,
    }
}

/// A fit's report as a dict: ``iterations``, ``log_likelihood`` (ndarray), ``converged``,
/// ``components``.
pub fn fit_report<'py>(py: Python<'py>, r: FitReport) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("iterations", r.iterations)?;
    d.set_item("log_likelihood", PyArray1::from_vec(py, r.log_likelihood))?;
    d.set_item("converged", r.converged)?;
    d.set_item("components", r.components)?;
    Ok(d)
}

/// A BIC report as a dict: ``chosen``, ``scores`` (``[(K, BIC), ...]``), ``skipped``
/// (``[(K, reason), ...]``), ``at_edge`` (``None``, ``"largest"``, ``"smallest"`` or
/// ``"only"``).
pub fn bic_report<'py>(py: Python<'py>, r: BicReport) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("chosen", r.chosen)?;
    d.set_item("scores", r.scores)?;
    let skipped: Vec<(usize, String)> = r
        .skipped
        .iter()
        .map(|s| (s.components, s.reason.to_string()))
        .collect();
    d.set_item("skipped", skipped)?;
    let edge = r.at_edge.map(|e| match e {
        CandidateEdge::Largest => "largest",
        CandidateEdge::Smallest => "smallest",
        CandidateEdge::Only => "only",
    });
    d.set_item("at_edge", edge)?;
    Ok(d)
}

/// A Gaussian mixture ``sum_k pi_k N(x; mu_k, Sigma_k)`` (thesis eq. 3.4, 3.7) of ``K``
/// full-covariance components of dimension ``d`` (``haptic_policy::gmm::Gmm``). Immutable.
///
/// ``Gmm(weights, means, covariances)``: ``K`` weights (finite, non-negative, summing to 1
/// within 1e-6; renormalised), means of shape ``(K, d)`` and covariances ``(K, d, d)`` (finite,
/// symmetric within 1e-9 relative, positive definite). ``Gmm.fit`` fits one by weighted EM,
/// ``Gmm.select_by_bic`` chooses its size. Points and data sets are ``(n, d)`` arrays.
/// ``len(g)`` is ``K``; ``g.condition(given, values)`` is the conditional mixture (eq. 3.10),
/// ``g.regress(given, values)`` its mean (eq. 3.11). ``to_json`` / ``from_json`` / ``save`` /
/// ``load`` use the Rust JSON format (weights, means, covariances; validated on loading), and
/// pickling goes through it. Errors are ``ValueError`` with the Rust message.
#[pyclass(module = "haptic", name = "Gmm", frozen)]
#[derive(Clone)]
pub struct PyGmm(pub Gmm);

impl PyGmm {
    /// An `(n, d)` array of points of this mixture's dimension.
    fn points(&self, obj: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
        Ok(samples_of(obj, Some(self.0.dim()), "points")?.0)
    }
}

#[pymethods]
impl PyGmm {
    #[new]
    fn new(
        weights: &Bound<'_, PyAny>,
        means: &Bound<'_, PyAny>,
        covariances: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let w = vector_of(weights, "weights")?;
        let k = w.len();
        let (m, mshape) = array_nd(means, 2, None, "means")?;
        let d = mshape[1];
        let (c, cshape) = real_array(covariances, "covariances")?;
        if mshape[0] != k {
            return Err(bad(format!("means: {} means for {k} weights", mshape[0])));
        }
        if cshape != [k, d, d] {
            return Err(bad(format!(
                "covariances: expected an array of shape ({k}, {d}, {d}), got shape {}",
                crate::common::show_shape(&cshape)
            )));
        }
        let means = m
            .chunks_exact(d.max(1))
            .take(k)
            .map(DVector::from_row_slice);
        let covs = c
            .chunks_exact((d * d).max(1))
            .take(k)
            .map(|s| DMatrix::from_row_slice(d, d, s));
        let means: Vec<DVector<f64>> = if d == 0 {
            vec![DVector::zeros(0); k]
        } else {
            means.collect()
        };
        let covs: Vec<DMatrix<f64>> = if d == 0 {
            vec![DMatrix::zeros(0, 0); k]
        } else {
            covs.collect()
        };
        Gmm::new(w, means, covs).map(Self).map_err(policy_err)
    }

    /// Fits ``components`` components to the ``(n, d)`` array ``data`` by weighted EM
    /// (``Gmm::fit``: weighted k-means++ seeding drawn from ``seed``, Lloyd refinement, then EM
    /// until the log-likelihood gains less than ``tolerance`` per unit of sample weight, at most
    /// ``max_iterations`` M steps, ``covariance_floor`` added to every covariance's diagonal).
    /// ``weights``: ``n`` finite non-negative sample weights (ones when ``None``). ``seed``: an
    /// integer or a ``Generator``. Returns ``(gmm, report)`` with the report a dict:
    /// ``iterations``, ``log_likelihood`` (the trace, an ndarray), ``converged``, ``components``
    /// (dead components are removed). The GIL is released during the fit.
    #[staticmethod]
    #[pyo3(signature = (data, weights=None, *, components=1, seed=None, max_iterations=200,
        tolerance=1e-6, covariance_floor=1e-6))]
    #[allow(clippy::too_many_arguments)]
    fn fit<'py>(
        py: Python<'py>,
        data: &Bound<'py, PyAny>,
        weights: Option<&Bound<'py, PyAny>>,
        components: usize,
        seed: Option<&Bound<'py, PyAny>>,
        max_iterations: usize,
        tolerance: f64,
        covariance_floor: f64,
    ) -> PyResult<(Self, Bound<'py, PyDict>)> {
        let (x, d) = samples_of(data, None, "data")?;
        let w = weights_of(weights, "weights")?;
        let mut rng = rng_arg(seed, 0)?;
        let r = rng.get();
        let config = em_config(components, max_iterations, tolerance, covariance_floor);
        let (g, report) = py
            .detach(|| Gmm::fit(Samples::new(&x, d)?, w.as_deref(), &config, r))
            .map_err(policy_err)?;
        Ok((Self(g), fit_report(py, report)?))
    }

    /// Fits by EM from the ``(m, d)`` array of initial means ``initial_means`` (``m``
    /// components; every sample is assigned to its nearest mean, one M step, then EM):
    /// deterministic. The options and the result are those of ``Gmm.fit``.
    #[staticmethod]
    #[pyo3(signature = (data, initial_means, weights=None, *, max_iterations=200,
        tolerance=1e-6, covariance_floor=1e-6))]
    fn fit_from_means<'py>(
        py: Python<'py>,
        data: &Bound<'py, PyAny>,
        initial_means: &Bound<'py, PyAny>,
        weights: Option<&Bound<'py, PyAny>>,
        max_iterations: usize,
        tolerance: f64,
        covariance_floor: f64,
    ) -> PyResult<(Self, Bound<'py, PyDict>)> {
        let (x, d) = samples_of(data, None, "data")?;
        let (init, _) = samples_of(initial_means, Some(d), "initial_means")?;
        let w = weights_of(weights, "weights")?;
        let config = em_config(1, max_iterations, tolerance, covariance_floor);
        let (g, report) = py
            .detach(|| Gmm::fit_from_means(Samples::new(&x, d)?, w.as_deref(), &init, &config))
            .map_err(policy_err)?;
        Ok((Self(g), fit_report(py, report)?))
    }

    /// Fits by EM started from the whole mixture ``initial`` (its responsibilities give the
    /// first E step; as many components as it has): deterministic, and with ``weights`` every
    /// M step is the weighted update (Q-EM is this with the rescaled temporal-difference errors
    /// as weights). The options and the result are those of ``Gmm.fit``.
    #[staticmethod]
    #[pyo3(signature = (data, initial, weights=None, *, max_iterations=200, tolerance=1e-6,
        covariance_floor=1e-6))]
    fn fit_from_mixture<'py>(
        py: Python<'py>,
        data: &Bound<'py, PyAny>,
        initial: &PyGmm,
        weights: Option<&Bound<'py, PyAny>>,
        max_iterations: usize,
        tolerance: f64,
        covariance_floor: f64,
    ) -> PyResult<(Self, Bound<'py, PyDict>)> {
        let (x, d) = samples_of(data, None, "data")?;
        let w = weights_of(weights, "weights")?;
        let config = em_config(1, max_iterations, tolerance, covariance_floor);
        let g0 = &initial.0;
        let (g, report) = py
            .detach(|| Gmm::fit_from_mixture(Samples::new(&x, d)?, w.as_deref(), g0, &config))
            .map_err(policy_err)?;
        Ok((Self(g), fit_report(py, report)?))
    }

    /// Fits one mixture per candidate number of components and keeps the one of least BIC,
    /// ``-2 ln L + p ln n`` (``select_by_bic``): candidates in their order, from one stream
    /// ``seed`` (an integer or a ``Generator``); a candidate with at least as many free
    /// parameters as samples (or total weight) is skipped and reported. Returns
    /// ``(gmm, report)``, the report a dict: ``chosen`` (the candidate chosen), ``scores``
    /// (``[(K, BIC), ...]`` of every candidate fitted), ``skipped`` (``[(K, reason), ...]``),
    /// ``at_edge`` (``None``, or ``"largest"`` / ``"smallest"`` / ``"only"`` when the choice is
    /// at the edge of the candidates fitted). ``ValueError`` when every candidate is skipped.
    #[staticmethod]
    #[pyo3(signature = (data, candidates, weights=None, *, seed=None, max_iterations=200,
        tolerance=1e-6, covariance_floor=1e-6))]
    #[allow(clippy::too_many_arguments)]
    fn select_by_bic<'py>(
        py: Python<'py>,
        data: &Bound<'py, PyAny>,
        candidates: Vec<usize>,
        weights: Option<&Bound<'py, PyAny>>,
        seed: Option<&Bound<'py, PyAny>>,
        max_iterations: usize,
        tolerance: f64,
        covariance_floor: f64,
    ) -> PyResult<(Self, Bound<'py, PyDict>)> {
        let (x, d) = samples_of(data, None, "data")?;
        let w = weights_of(weights, "weights")?;
        let mut rng = rng_arg(seed, 0)?;
        let r = rng.get();
        let config = em_config(1, max_iterations, tolerance, covariance_floor);
        let sel = py
            .detach(|| select_by_bic(Samples::new(&x, d)?, w.as_deref(), &candidates, &config, r))
            .map_err(policy_err)?;
        selection(py, sel)
    }

    /// ``select_by_bic`` with the candidates widened until the choice is interior
    /// (``select_by_bic_bracketed``): each candidate fitted from a stream of its own and the
    /// best of ``restarts`` seedings kept. Options and result as ``Gmm.select_by_bic``
    /// (``scores`` in increasing ``K``).
    #[staticmethod]
    #[pyo3(signature = (data, candidates, weights=None, *, restarts=1, seed=None,
        max_iterations=200, tolerance=1e-6, covariance_floor=1e-6))]
    #[allow(clippy::too_many_arguments)]
    fn select_by_bic_bracketed<'py>(
        py: Python<'py>,
        data: &Bound<'py, PyAny>,
        candidates: Vec<usize>,
        weights: Option<&Bound<'py, PyAny>>,
        restarts: usize,
        seed: Option<&Bound<'py, PyAny>>,
        max_iterations: usize,
        tolerance: f64,
        covariance_floor: f64,
    ) -> PyResult<(Self, Bound<'py, PyDict>)> {
        let (x, d) = samples_of(data, None, "data")?;
        let w = weights_of(weights, "weights")?;
        let mut rng = rng_arg(seed, 0)?;
        let r = rng.get();
        let config = em_config(1, max_iterations, tolerance, covariance_floor);
        let sel = py
            .detach(|| {
                select_by_bic_bracketed(
                    Samples::new(&x, d)?,
                    w.as_deref(),
                    &candidates,
                    &config,
                    restarts,
                    r,
                )
            })
            .map_err(policy_err)?;
        selection(py, sel)
    }

    /// The free parameters of ``k`` full-covariance components in ``d`` dimensions,
    /// ``k - 1 + k d + k d (d + 1) / 2`` (the ``p`` of the BIC).
    #[staticmethod]
    fn free_parameters(k: usize, d: usize) -> usize {
        free_parameters(k, d)
    }

    /// The dimension ``d``.
    #[getter]
    fn dim(&self) -> usize {
        self.0.dim()
    }

    fn __len__(&self) -> usize {
        self.0.len()
    }

    /// The weights ``pi_k``, shape ``(K,)``.
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.0.weights())
    }

    /// The means ``mu_k``, shape ``(K, d)``.
    #[getter]
    fn means<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let flat: Vec<f64> = self
            .0
            .means()
            .iter()
            .flat_map(|m| m.iter().copied())
            .collect();
        PyArray1::from_vec(py, flat).reshape(vec![self.0.len(), self.0.dim()])
    }

    /// The covariances ``Sigma_k``, shape ``(K, d, d)``.
    #[getter]
    fn covariances<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let d = self.0.dim();
        let flat: Vec<f64> = self
            .0
            .covariances()
            .iter()
            .flat_map(|c| (0..d * d).map(move |e| c[(e / d, e % d)]))
            .collect();
        PyArray1::from_vec(py, flat).reshape(vec![self.0.len(), d, d])
    }

    /// ``ln |Sigma_k|`` of every component, shape ``(K,)``.
    #[getter]
    fn log_determinants<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.0.log_determinants())
    }

    /// The number of free parameters, ``K - 1 + K d + K d (d + 1) / 2``.
    fn parameters(&self) -> usize {
        self.0.parameters()
    }

    /// ``ln p(x)`` of every row of the ``(n, d)`` array ``points`` (log-sum-exp over the
    /// components), shape ``(n,)``.
    fn log_pdf<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = self.points(points)?;
        let g = &self.0;
        let out = py
            .detach(|| {
                x.chunks_exact(g.dim())
                    .map(|p| g.log_pdf(p))
                    .collect::<Result<Vec<f64>, _>>()
            })
            .map_err(policy_err)?;
        Ok(PyArray1::from_vec(py, out))
    }

    /// ``ln N(x; mu_k, Sigma_k)`` of component ``k`` at every row of ``points``, shape
    /// ``(n,)``.
    fn component_log_pdf<'py>(
        &self,
        py: Python<'py>,
        k: usize,
        points: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = self.points(points)?;
        let g = &self.0;
        let out = py
            .detach(|| {
                x.chunks_exact(g.dim())
                    .map(|p| g.component_log_pdf(k, p))
                    .collect::<Result<Vec<f64>, _>>()
            })
            .map_err(policy_err)?;
        Ok(PyArray1::from_vec(py, out))
    }

    /// The responsibilities ``p(k | x)`` of every component for every row of ``points``,
    /// shape ``(n, K)``.
    fn responsibilities<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let x = self.points(points)?;
        let (g, k) = (&self.0, self.0.len());
        let n = x.len() / g.dim();
        let out = py
            .detach(|| {
                let mut out = vec![0.0; n * k];
                for (p, o) in x.chunks_exact(g.dim()).zip(out.chunks_exact_mut(k)) {
                    g.responsibilities(p, o)?;
                }
                Ok::<_, haptic_policy::Error>(out)
            })
            .map_err(policy_err)?;
        PyArray1::from_vec(py, out).reshape(vec![n, k])
    }

    /// The weighted log-likelihood ``sum_i w_i ln p(x_i)`` of the ``(n, d)`` array ``data``
    /// (weights one when ``None``).
    #[pyo3(signature = (data, weights=None))]
    fn log_likelihood(
        &self,
        py: Python<'_>,
        data: &Bound<'_, PyAny>,
        weights: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<f64> {
        let (x, d) = samples_of(data, None, "data")?;
        let w = weights_of(weights, "weights")?;
        let g = &self.0;
        py.detach(|| g.log_likelihood(Samples::new(&x, d)?, w.as_deref()))
            .map_err(policy_err)
    }

    /// ``n`` draws from the mixture as an ``(n, d)`` array (``Gmm::sample_n``: a component by
    /// its weight, then ``mu_k + L_k z`` with Box-Muller normals), from ``seed`` (an integer or
    /// a ``Generator``).
    #[pyo3(signature = (n, seed=None))]
    fn sample<'py>(
        &self,
        py: Python<'py>,
        n: usize,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let mut rng = rng_arg(seed, 0)?;
        let r = rng.get();
        let g = &self.0;
        let out = py.detach(|| g.sample_n(n, r)).map_err(policy_err)?;
        PyArray1::from_vec(py, out).reshape(vec![n, g.dim()])
    }

    /// The conditional mixture (eq. 3.10) over the other dimensions (in increasing order)
    /// given the values ``values`` of the dimensions ``given`` (distinct, in range, not all):
    /// weights ``pi_k N(x_g; mu_g, Sigma_gg)`` normalised, means
    /// ``mu_o + Sigma_og Sigma_gg^-1 (x_g - mu_g)``, covariances the Schur complements
    /// ``Sigma_oo - Sigma_og Sigma_gg^-1 Sigma_go``.
    fn condition(&self, given: Vec<usize>, values: &Bound<'_, PyAny>) -> PyResult<Self> {
        let v = vector_of(values, "values")?;
        self.0.condition(&given, &v).map(Self).map_err(policy_err)
    }

    /// Gaussian mixture regression (eq. 3.11): the expectation of the other dimensions given
    /// the values of ``given``. ``values`` of shape ``(len(given),)`` gives shape
    /// ``(d - len(given),)``; an ``(m, len(given))`` array gives one row per row of values,
    /// ``(m, d - len(given))`` (one conditioning precomputed for all).
    fn regress<'py>(
        &self,
        py: Python<'py>,
        given: Vec<usize>,
        values: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (v, shape) = real_array(values, "values")?;
        let mut c = Conditioner::new(&self.0, &given).map_err(policy_err)?;
        let (dg, dout) = (c.given().len(), c.output().len());
        match shape.as_slice() {
            [_] => {
                let e = c.condition(&v).map_err(policy_err)?.expectation();
                Ok(PyArray1::from_slice(py, e.as_slice()).to_dyn().clone())
            }
            [m, n] if *n == dg => {
                let m = *m;
                let out = py
                    .detach(|| {
                        let mut out = vec![0.0; m * dout];
                        for (x, o) in v.chunks_exact(dg).zip(out.chunks_exact_mut(dout)) {
                            c.condition(x)?.expectation_into(o);
                        }
                        Ok::<_, haptic_policy::Error>(out)
                    })
                    .map_err(policy_err)?;
                PyArray1::from_vec(py, out).reshape(vec![m, dout])
            }
            _ => Err(bad(format!(
                "values: expected shape ({dg},) or (m, {dg}), got shape {}",
                crate::common::show_shape(&shape)
            ))),
        }
    }

    /// Gaussian mixture regression with its uncertainty: ``(mean, covariance)`` of the other
    /// dimensions given the values (shape ``(len(given),)``) of ``given``; the covariance is
    /// that of the whole conditional mixture (law of total covariance).
    fn regress_with_covariance<'py>(
        &self,
        py: Python<'py>,
        given: Vec<usize>,
        values: &Bound<'py, PyAny>,
    ) -> PyResult<MeanAndCovariance<'py>> {
        let v = vector_of(values, "values")?;
        let (mean, cov) = self
            .0
            .regress_with_covariance(&given, &v)
            .map_err(policy_err)?;
        let n = mean.len();
        let flat: Vec<f64> = (0..n * n).map(|e| cov[(e / n, e % n)]).collect();
        Ok((
            PyArray1::from_slice(py, mean.as_slice()),
            PyArray1::from_vec(py, flat).reshape(vec![n, n])?,
        ))
    }

    /// The mixture as JSON (the Rust format: ``{"weights", "means", "covariances"}``).
    fn to_json(&self) -> PyResult<String> {
        self.0.to_json().map_err(policy_err)
    }

    /// A mixture from JSON, validated (``ValueError`` for malformed or invalid parameters).
    #[staticmethod]
    fn from_json(json: &str) -> PyResult<Self> {
        Gmm::from_json(json).map(Self).map_err(policy_err)
    }

    /// Writes the mixture as JSON to ``path`` (``Gmm::save``).
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let g = &self.0;
        py.detach(|| g.save(&path)).map_err(policy_err)
    }

    /// Reads a mixture written by ``save`` (or by the Rust ``Gmm::save``), validated.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        py.detach(|| Gmm::load(&path)).map(Self).map_err(policy_err)
    }

    /// Pickling goes through ``from_json(to_json())``.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        let json = slf.get().to_json()?;
        Ok((slf.get_type().getattr("from_json")?, (json,)))
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other.cast::<PyGmm>().is_ok_and(|o| o.get().0 == self.0)
    }

    fn __repr__(&self) -> String {
        format!("Gmm(components={}, dim={})", self.0.len(), self.0.dim())
    }
}

/// A regression's mean and covariance.
type MeanAndCovariance<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArrayDyn<f64>>);

/// A selection's mixture and report.
fn selection(py: Python<'_>, sel: BicSelection) -> PyResult<(PyGmm, Bound<'_, PyDict>)> {
    let BicSelection { gmm, report } = sel;
    Ok((PyGmm(gmm), bic_report(py, report)?))
}
