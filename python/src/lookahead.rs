//! The one-step look-ahead of the policy crate (`haptic_policy::lookahead`: the expected
//! posterior entropy of each action for a weighted, discrete hypothesis set) and the range
//! sensor's likelihood of the core crate (`haptic_core::sensing::RangeLikelihood`, with
//! `ln_normal_cdf`), on numpy arrays.
//!
//! The look-ahead calls back into Python once per action (with the batch of all the truths), so
//! it holds the GIL; the entropies between the calls are microseconds. The range likelihood
//! and `ln_normal_cdf` of whole arrays run with the GIL released.

use haptic_core::sensing::{RangeLikelihood, ln_normal_cdf};
use haptic_policy::lookahead::{self, Batch, Hypotheses, Lookahead, Plan, Simulator};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::common::{
    bad, ensure_no_nan, policy_err, real_array, show_shape, to_py, with_float_array,
};
use crate::gmm::{rng_arg, vector_of};

/// A value or an array of values: a float for a 0-d shape, an ndarray otherwise.
fn scalar_or_array(py: Python<'_>, values: Vec<f64>, shape: &[usize]) -> PyResult<Py<PyAny>> {
    if shape.is_empty() {
        return Ok(values[0].into_pyobject(py)?.into_any().unbind());
    }
    Ok(PyArray1::from_vec(py, values)
        .reshape(shape.to_vec())?
        .into_any()
        .unbind())
}

/// ``ln Phi(x)``, the natural log of the standard normal CDF, accurate far into both tails
/// (``haptic_core::sensing::ln_normal_cdf``; equal to SciPy's ``log_ndtr`` to a few ulps): a
/// float for a number, an ndarray of the same shape for an array.
#[pyfunction]
#[pyo3(name = "ln_normal_cdf")]
pub fn py_ln_normal_cdf(py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
    let (v, shape) = real_array(x, "x")?;
    let out = py.detach(|| v.iter().map(|&x| ln_normal_cdf(x)).collect::<Vec<_>>());
    scalar_or_array(py, out, &shape)
}

/// The beam model of a range sensor (``haptic_core::sensing::RangeLikelihood``): a Gaussian
/// of ``sigma`` around the expected range, mixed with a uniform floor of weight ``outlier``
/// over ``[0, max_range]``; a maximum-range reading has the probability that the Gaussian
/// reaches past ``max_range`` (a censored Gaussian). An expected range of ``inf`` means nothing
/// within range.
///
/// ``RangeLikelihood(sigma, outlier, max_range)``: ``sigma > 0``, ``0 <= outlier <= 1``,
/// ``max_range > 0``, finite (``ValueError`` otherwise).
#[pyclass(module = "haptic", name = "RangeLikelihood", frozen, eq)]
#[derive(Clone, Copy, PartialEq)]
pub struct PyRangeLikelihood(pub RangeLikelihood);

#[pymethods]
impl PyRangeLikelihood {
    #[new]
    fn new(sigma: f64, outlier: f64, max_range: f64) -> PyResult<Self> {
        RangeLikelihood::new(sigma, outlier, max_range)
            .map(Self)
            .map_err(to_py)
    }

    /// The noise's standard deviation.
    #[getter]
    fn sigma(&self) -> f64 {
        self.0.sigma()
    }

    /// The weight of the uniform floor.
    #[getter]
    fn outlier(&self) -> f64 {
        self.0.outlier()
    }

    /// The maximum range.
    #[getter]
    fn max_range(&self) -> f64 {
        self.0.max_range()
    }

    /// ``log p(readings | expected ranges)``, summed over the last (beam) axis.
    ///
    /// ``z``: the readings; ``at_max``: whether each reading is the maximum-range reading
    /// (bools; its ``z`` is then not read); ``expected``: the expected ranges (``inf``: no
    /// hit). The three broadcast together (numpy rules), e.g. ``z`` and ``at_max`` of shape
    /// ``(B,)`` against ``expected`` of shape ``(H, W, B)`` give an ``(H, W)`` array; a float
    /// when the broadcast shape has one dimension or none (one beam: its log-likelihood).
    /// NaN is a ``ValueError``.
    fn log_likelihood(
        &self,
        py: Python<'_>,
        z: &Bound<'_, PyAny>,
        at_max: &Bound<'_, PyAny>,
        expected: &Bound<'_, PyAny>,
    ) -> PyResult<Py<PyAny>> {
        let np = py.import("numpy")?;
        let arrays = np
            .call_method1("broadcast_arrays", (z, at_max, expected))
            .map_err(|e| bad(format!("z, at_max and expected do not broadcast: {e}")))?;
        let (z, shape) = real_array(&arrays.get_item(0)?, "z")?;
        let (at, _) = real_array(&arrays.get_item(1)?, "at_max")?;
        let (e, _) = real_array(&arrays.get_item(2)?, "expected")?;
        ensure_no_nan(&z, "z")?;
        ensure_no_nan(&at, "at_max")?;
        ensure_no_nan(&e, "expected")?;
        let beams = shape.last().copied().unwrap_or(1);
        let out_shape = &shape[..shape.len().saturating_sub(1)];
        let m = self.0;
        let out = py.detach(|| {
            if beams == 0 {
                return vec![0.0; out_shape.iter().product()];
            }
            z.chunks_exact(beams)
                .zip(at.chunks_exact(beams))
                .zip(e.chunks_exact(beams))
                .map(|((z, at), e)| {
                    z.iter()
                        .zip(at)
                        .zip(e)
                        .map(|((&z, &at), &e)| m.log_likelihood(z, at != 0.0, e))
                        .sum()
                })
                .collect::<Vec<f64>>()
        });
        scalar_or_array(py, out, out_shape)
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (f64, f64, f64))> {
        let m = slf.get().0;
        Ok((
            slf.get_type().into_any(),
            (m.sigma(), m.outlier(), m.max_range()),
        ))
    }

    fn __repr__(&self) -> String {
        format!(
            "RangeLikelihood(sigma={}, outlier={}, max_range={})",
            self.0.sigma(),
            self.0.outlier(),
            self.0.max_range()
        )
    }
}

/// The scores of a look-ahead (``haptic_policy::lookahead::Plan``): ``current`` (the entropy of
/// the hypotheses now, nats), ``expected`` (the expected posterior entropy of every action,
/// an ndarray in the order of the actions), ``best`` (the index of the lowest, ties to the
/// lowest index), ``truths`` (the hypothesis indices every action was scored with) and
/// ``gains`` (``current - expected``).
#[pyclass(module = "haptic", name = "Plan", frozen)]
pub struct PyPlan(pub Plan);

#[pymethods]
impl PyPlan {
    /// The entropy of the hypotheses now, in nats.
    #[getter]
    fn current(&self) -> f64 {
        self.0.current
    }

    /// The expected posterior entropy of every action, nats.
    #[getter]
    fn expected<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.0.expected)
    }

    /// The action of the lowest expected entropy (ties to the lowest index).
    #[getter]
    fn best(&self) -> usize {
        self.0.best
    }

    /// The truths (hypothesis indices) that every action was scored with.
    #[getter]
    fn truths<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        PyArray1::from_iter(py, self.0.truths.iter().map(|&t| t as i64))
    }

    /// The expected information gain of every action, ``current - expected``.
    #[getter]
    fn gains<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.0.gains())
    }

    fn __repr__(&self) -> String {
        format!(
            "Plan(current={}, best={}, expected={:?})",
            self.0.current, self.0.best, self.0.expected
        )
    }
}

/// The Python simulator: `simulate(action, truths)` returns the `(K, N)` log-likelihoods, or a
/// pair `(log_likelihoods, update)` with `update` `K` bools (False: no update for that truth).
/// A Python exception is kept aside and raised after the look-ahead stops.
struct PySimulator<'py> {
    simulate: Bound<'py, PyAny>,
    error: Option<PyErr>,
}

impl<'py> PySimulator<'py> {
    fn call(
        &self,
        action: &Bound<'py, PyAny>,
        truths: &[usize],
        batch: &mut Batch<'_>,
    ) -> PyResult<()> {
        let py = self.simulate.py();
        let k = batch.rows();
        let n = batch.hypotheses();
        let idx = PyArray1::from_iter(py, truths.iter().map(|&t| t as i64));
        let out = self.simulate.call1((action, idx))?;
        let (ll, update) = match out.cast::<PyTuple>() {
            Ok(t) if t.len() == 2 => (t.get_item(0)?, Some(t.get_item(1)?)),
            Ok(t) => {
                return Err(bad(format!(
                    "simulate: expected an array or a pair (log_likelihoods, update), got a \
                     tuple of {}",
                    t.len()
                )));
            }
            Err(_) => (out, None),
        };
        with_float_array(&ll, &[k, n], "simulate's log-likelihoods", |v| {
            batch.values_mut().copy_from_slice(v);
            Ok(())
        })?;
        if let Some(u) = update {
            let (u, shape) = real_array(&u, "simulate's update")?;
            if shape != [k] {
                return Err(bad(format!(
                    "simulate's update: expected shape ({k},), got shape {}",
                    show_shape(&shape)
                )));
            }
            for (row, &flag) in u.iter().enumerate() {
                batch.set_informative(row, flag != 0.0);
            }
        }
        Ok(())
    }
}

impl<'py> Simulator for PySimulator<'py> {
    type Action = Bound<'py, PyAny>;

    fn log_likelihoods(
        &mut self,
        action: &Self::Action,
        truths: &[usize],
        batch: &mut Batch<'_>,
    ) -> haptic_policy::Result<()> {
        self.call(action, truths, batch).map_err(|e| {
            self.error = Some(e);
            haptic_policy::Error::InvalidData {
                what: "simulate",
                reason: "the callable raised".into(),
            }
        })
    }
}

/// The hypotheses, the actions and the simulator of a call.
fn inputs<'py>(
    log_weights: &Bound<'py, PyAny>,
    actions: &Bound<'py, PyAny>,
    simulate: &Bound<'py, PyAny>,
) -> PyResult<(Hypotheses, Vec<Bound<'py, PyAny>>, PySimulator<'py>)> {
    let lw = vector_of(log_weights, "log_weights")?;
    let hyps = Hypotheses::new(&lw).map_err(policy_err)?;
    let actions = actions
        .try_iter()
        .map_err(|_| bad("actions: expected a sequence"))?
        .collect::<PyResult<Vec<_>>>()?;
    if !simulate.is_callable() {
        return Err(bad(
            "simulate: expected a callable simulate(action, truths)",
        ));
    }
    let sim = PySimulator {
        simulate: simulate.clone(),
        error: None,
    };
    Ok((hyps, actions, sim))
}

/// A look-ahead's result, or the Python exception the simulator raised.
fn finish(result: haptic_policy::Result<Plan>, sim: PySimulator<'_>) -> PyResult<PyPlan> {
    match (result, sim.error) {
        (Ok(plan), _) => Ok(PyPlan(plan)),
        (Err(_), Some(e)) => Err(e),
        (Err(e), None) => Err(policy_err(e)),
    }
}

/// The one-step look-ahead (``haptic_policy::lookahead::Lookahead``): draws ``samples``
/// truths from the hypotheses by weight and scores every action with them (see
/// ``expected_entropies``).
///
/// ``Lookahead(samples=24)``, ``samples >= 1``. ``plan(log_weights, actions, simulate,
/// seed=None)``: ``seed`` an integer or a ``Generator`` (``None``: seed 0).
#[pyclass(module = "haptic", name = "Lookahead", frozen, eq)]
#[derive(Clone, Copy, PartialEq)]
pub struct PyLookahead(pub Lookahead);

#[pymethods]
impl PyLookahead {
    #[new]
    #[pyo3(signature = (samples=24))]
    fn new(samples: usize) -> PyResult<Self> {
        Lookahead::new(samples).map(Self).map_err(policy_err)
    }

    /// The number of truths drawn per plan.
    #[getter]
    fn samples(&self) -> usize {
        self.0.samples()
    }

    /// The plan: the truths drawn by weight with ``seed``'s generator, then
    /// ``expected_entropies(log_weights, truths, actions, simulate)``.
    #[pyo3(signature = (log_weights, actions, simulate, seed=None))]
    fn plan(
        &self,
        log_weights: &Bound<'_, PyAny>,
        actions: &Bound<'_, PyAny>,
        simulate: &Bound<'_, PyAny>,
        seed: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyPlan> {
        let (hyps, actions, mut sim) = inputs(log_weights, actions, simulate)?;
        let mut rng = rng_arg(seed, 0)?;
        let result = self.0.plan(&hyps, &actions, &mut sim, rng.get());
        finish(result, sim)
    }

    fn __repr__(&self) -> String {
        format!("Lookahead(samples={})", self.0.samples())
    }
}

/// The expected posterior entropy of every action
/// (``haptic_policy::lookahead::expected_entropies``) for a weighted, discrete hypothesis set.
///
/// ``log_weights``: ``N`` natural-log weights (normalised or not; ``-inf`` is weight zero; NaN,
/// ``+inf`` or all ``-inf`` is a ``ValueError``). ``truths``: ``K`` hypothesis indices that play
/// the truth (drawn by weight by the caller). ``actions``: a sequence (e.g. the rows of an
/// array), passed to ``simulate`` one at a time. ``simulate(action, truths)`` is called once
/// per action with the ``(K,)`` int64 array of truths and returns the ``(K, N)`` array of
/// ``log p(z_k | hypothesis j)`` for the reading ``z_k`` that truth ``k`` would produce after the
/// action, or a pair ``(log_likelihoods, update)`` with ``update`` ``K`` bools: a False row
/// brings no evidence (a blocked move), its posterior is the prior and its row is not read.
/// Returns a ``Plan``: per action the mean over the truths of the entropy of the posterior
/// ``w_j exp(l_kj)`` normalised. A row with NaN or ``+inf``, or that rules out every
/// hypothesis, is a ``ValueError``; an exception of ``simulate`` propagates.
#[pyfunction]
#[pyo3(name = "expected_entropies")]
pub fn py_expected_entropies(
    log_weights: &Bound<'_, PyAny>,
    truths: &Bound<'_, PyAny>,
    actions: &Bound<'_, PyAny>,
    simulate: &Bound<'_, PyAny>,
) -> PyResult<PyPlan> {
    let (hyps, actions, mut sim) = inputs(log_weights, actions, simulate)?;
    let t = vector_of(truths, "truths")?;
    let truths = t
        .iter()
        .map(|&v| {
            if v >= 0.0 && v.fract() == 0.0 && v < hyps.len() as f64 {
                Ok(v as usize)
            } else {
                Err(bad(format!(
                    "truths: {v} is not a hypothesis index (0 to {})",
                    hyps.len() - 1
                )))
            }
        })
        .collect::<PyResult<Vec<_>>>()?;
    let result = lookahead::expected_entropies(&hyps, &truths, &actions, &mut sim);
    finish(result, sim)
}
