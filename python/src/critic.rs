//! The critic and the actor update of the policy crate (`haptic_policy::critic`, thesis
//! section 4.5): locally weighted regression (eq. 4.3-4.4), fitted policy evaluation
//! (algorithm 4.1) on a batch of transitions, temporal-difference errors (eq. 4.8), their
//! rescaling, the Q-EM update (eq. 4.19-4.22) and the offline actor-critic iteration.
//!
//! Evaluations, fits and batch predictions run with the GIL released.

use haptic_policy::critic::{
    ActorCritic, FittedPolicyEvaluation, Lwr, Transitions, ValueFit, q_em, rescale_unit, td_errors,
};
use haptic_policy::gmm::Samples;
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::common::{bad, policy_err, real_array, show_shape};
use crate::gmm::{PyGmm, em_config, fit_report, samples_of, vector_of};

/// Locally weighted regression (thesis eq. 4.3-4.4, ``haptic_policy::critic::Lwr``): a
/// memory-based estimate of a scalar function from samples ``(x_i, y_i)``. A query at ``x``
/// takes the ``neighbours`` nearest samples (kd-tree, in the metric of the bandwidths), weighs
/// them by ``exp(-1/2 sum_j ((x_j - x_ij) / h_j)^2)`` and returns the intercept of the
/// weighted least-squares local linear model: a function linear in ``x`` is reproduced exactly
/// (given at least ``d + 1`` neighbours in general position).
///
/// ``Lwr(inputs, targets, bandwidths, neighbours, weights=None)``: ``inputs`` an ``(n, d)``
/// array, ``targets`` ``n`` values, ``bandwidths`` ``d`` positive values (input units),
/// ``neighbours >= 1``; ``weights`` (``n`` non-negative values) multiply every sample's kernel
/// weight. ``predict(x)`` for one point (shape ``(d,)``) or many (``(m, d)``).
#[pyclass(module = "haptic", name = "Lwr")]
#[derive(Clone)]
pub struct PyLwr(pub Lwr);

#[pymethods]
impl PyLwr {
    #[new]
    #[pyo3(signature = (inputs, targets, bandwidths, neighbours, weights=None))]
    fn new(
        py: Python<'_>,
        inputs: &Bound<'_, PyAny>,
        targets: &Bound<'_, PyAny>,
        bandwidths: Vec<f64>,
        neighbours: usize,
        weights: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let (x, d) = samples_of(inputs, None, "inputs")?;
        let y = vector_of(targets, "targets")?;
        let w = crate::gmm::weights_of(weights, "weights")?;
        py.detach(|| match &w {
            None => Lwr::new(&x, d, &y, &bandwidths, neighbours),
            Some(w) => Lwr::with_weights(&x, d, &y, &bandwidths, neighbours, w),
        })
        .map(Self)
        .map_err(policy_err)
    }

    /// The estimate at ``x`` (eq. 4.4): a float for a point of shape ``(d,)``, an ndarray of
    /// ``m`` estimates for an ``(m, d)`` array of points.
    fn predict<'py>(&self, py: Python<'py>, x: &Bound<'py, PyAny>) -> PyResult<Py<PyAny>> {
        let (v, shape) = real_array(x, "x")?;
        let d = self.0.dim();
        match shape.as_slice() {
            [_] => Ok(self
                .0
                .predict(&v)
                .map_err(policy_err)?
                .into_pyobject(py)?
                .into_any()
                .unbind()),
            [_, n] if *n == d => {
                let l = &self.0;
                let out = py
                    .detach(|| {
                        v.chunks_exact(d)
                            .map(|p| l.predict(p))
                            .collect::<Result<Vec<f64>, _>>()
                    })
                    .map_err(policy_err)?;
                Ok(PyArray1::from_vec(py, out).into_any().unbind())
            }
            _ => Err(bad(format!(
                "x: expected shape ({d},) or (m, {d}), got shape {}",
                show_shape(&shape)
            ))),
        }
    }

    /// Replaces the targets (``n`` finite values), keeping the inputs and the neighbour
    /// structure.
    fn set_targets(&mut self, targets: &Bound<'_, PyAny>) -> PyResult<()> {
        let y = vector_of(targets, "targets")?;
        self.0.set_targets(&y).map_err(policy_err)
    }

    /// The targets ``y_i``, in the order of the inputs.
    #[getter]
    fn targets<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.0.targets())
    }

    /// The sample weights (``None`` when unweighted).
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.0.weights().map(|w| PyArray1::from_slice(py, w))
    }

    /// The input dimension ``d``.
    #[getter]
    fn dim(&self) -> usize {
        self.0.dim()
    }

    fn __len__(&self) -> usize {
        self.0.len()
    }

    fn __repr__(&self) -> String {
        format!("Lwr(samples={}, dim={})", self.0.len(), self.0.dim())
    }
}

/// A batch of transitions ``(b_t, r_{t+1}, b_{t+1}, terminal)`` (``haptic_policy::critic::
/// Transitions``): the compressed belief features before and after each step, the reward
/// received and whether the step ended its episode (the value after it is then 0).
///
/// ``Transitions(beliefs, rewards, next_beliefs, terminal=None)``: ``beliefs`` and
/// ``next_beliefs`` ``(m, d)`` arrays, ``rewards`` ``m`` finite values, ``terminal`` ``m``
/// booleans (all ``False`` when ``None``); ``ValueError`` on mismatched lengths or non-finite
/// values.
#[pyclass(module = "haptic", name = "Transitions", frozen)]
pub struct PyTransitions {
    dim: usize,
    beliefs: Vec<f64>,
    rewards: Vec<f64>,
    next: Vec<f64>,
    terminal: Vec<bool>,
}

impl PyTransitions {
    /// The Rust view (validated at construction).
    fn view(&self) -> PyResult<Transitions<'_>> {
        Transitions::new(
            self.dim,
            &self.beliefs,
            &self.rewards,
            &self.next,
            &self.terminal,
        )
        .map_err(policy_err)
    }
}

#[pymethods]
impl PyTransitions {
    #[new]
    #[pyo3(signature = (beliefs, rewards, next_beliefs, terminal=None))]
    fn new(
        beliefs: &Bound<'_, PyAny>,
        rewards: &Bound<'_, PyAny>,
        next_beliefs: &Bound<'_, PyAny>,
        terminal: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let (b, d) = samples_of(beliefs, None, "beliefs")?;
        let (next, _) = samples_of(next_beliefs, Some(d), "next_beliefs")?;
        let rewards = vector_of(rewards, "rewards")?;
        let terminal = match terminal.filter(|t| !t.is_none()) {
            None => vec![false; rewards.len()],
            Some(t) => vector_of(t, "terminal")?
                .iter()
                .enumerate()
                .map(|(i, &v)| match v {
                    0.0 => Ok(false),
                    1.0 => Ok(true),
                    _ => Err(bad(format!(
                        "terminal: flag {i} is {v}; expected True, False, 1 or 0"
                    ))),
                })
                .collect::<PyResult<Vec<bool>>>()?,
        };
        let t = Self {
            dim: d,
            beliefs: b,
            rewards,
            next,
            terminal,
        };
        t.view()?;
        Ok(t)
    }

    /// The dimension of the belief features.
    #[getter]
    fn dim(&self) -> usize {
        self.dim
    }

    fn __len__(&self) -> usize {
        self.rewards.len()
    }

    /// The belief features before each transition, ``(m, d)``.
    #[getter]
    fn beliefs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArrayDyn<f64>>> {
        use numpy::PyArrayMethods;
        PyArray1::from_slice(py, &self.beliefs).reshape(vec![self.rewards.len(), self.dim])
    }

    /// The belief features after each transition, ``(m, d)``.
    #[getter]
    fn next_beliefs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArrayDyn<f64>>> {
        use numpy::PyArrayMethods;
        PyArray1::from_slice(py, &self.next).reshape(vec![self.rewards.len(), self.dim])
    }

    /// The rewards, ``(m,)``.
    #[getter]
    fn rewards<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.rewards)
    }

    /// Whether each transition ended its episode, ``(m,)`` booleans.
    #[getter]
    fn terminal<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_slice(py, &self.terminal)
    }

    fn __repr__(&self) -> String {
        format!("Transitions(len={}, dim={})", self.rewards.len(), self.dim)
    }
}

/// A value fit as a dict: ``value`` (an ``Lwr``), ``sweeps``, ``residual``, ``converged``.
fn value_fit(py: Python<'_>, f: ValueFit) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("value", PyLwr(f.value))?;
    d.set_item("sweeps", f.sweeps)?;
    d.set_item("residual", f.residual)?;
    d.set_item("converged", f.converged)?;
    Ok(d)
}

/// Fitted policy evaluation (thesis algorithm 4.1,
/// ``haptic_policy::critic::FittedPolicyEvaluation``): sweeps of the Bellman backup
/// ``V(b_t) <- r_{t+1} + gamma V(b_{t+1})`` over a fixed batch of transitions with an ``Lwr``
/// over the beliefs as the regressor, from ``V_0 = 0`` until the Bellman residual is below
/// ``epsilon`` or after ``max_sweeps``.
///
/// ``FittedPolicyEvaluation(gamma, epsilon, max_sweeps, bandwidths, neighbours)``: ``gamma``
/// in ``(0, 1]``, ``epsilon`` positive, ``max_sweeps >= 1``, the regression's bandwidths (one
/// per belief dimension) and neighbours. ``evaluate(transitions)`` returns a dict: ``value``
/// (the value function, an ``Lwr``), ``sweeps``, ``residual``, ``converged``.
#[pyclass(module = "haptic", name = "FittedPolicyEvaluation", frozen)]
#[derive(Clone)]
pub struct PyFpe(pub FittedPolicyEvaluation);

#[pymethods]
impl PyFpe {
    #[new]
    fn new(
        gamma: f64,
        epsilon: f64,
        max_sweeps: usize,
        bandwidths: Vec<f64>,
        neighbours: usize,
    ) -> PyResult<Self> {
        FittedPolicyEvaluation::new(gamma, epsilon, max_sweeps, &bandwidths, neighbours)
            .map(Self)
            .map_err(policy_err)
    }

    /// Runs algorithm 4.1 on a ``Transitions`` batch (GIL released). Returns a dict:
    /// ``value`` (an ``Lwr`` over the beliefs with the last targets), ``sweeps``, ``residual``
    /// (``max_i |V_{k+1}(b_i) - V_k(b_i)|`` of the last sweep), ``converged``.
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        transitions: &PyTransitions,
    ) -> PyResult<Bound<'py, PyDict>> {
        let t = transitions.view()?;
        let e = &self.0;
        let f = py.detach(|| e.evaluate(&t)).map_err(policy_err)?;
        value_fit(py, f)
    }

    /// Algorithm 4.1 with one weight per transition multiplying its kernel weight in every
    /// local regression (``evaluate_weighted``; the value predicts with the same weights).
    /// All weights one give ``evaluate``.
    fn evaluate_weighted<'py>(
        &self,
        py: Python<'py>,
        transitions: &PyTransitions,
        weights: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let t = transitions.view()?;
        let w = vector_of(weights, "weights")?;
        let e = &self.0;
        let f = py
            .detach(|| e.evaluate_weighted(&t, &w))
            .map_err(policy_err)?;
        value_fit(py, f)
    }

    /// The discount ``gamma``.
    #[getter]
    fn gamma(&self) -> f64 {
        self.0.gamma()
    }

    /// The regression's bandwidths, one per belief dimension.
    #[getter]
    fn bandwidths(&self) -> Vec<f64> {
        self.0.bandwidths().to_vec()
    }

    /// The number of neighbours of every local regression.
    #[getter]
    fn neighbours(&self) -> usize {
        self.0.neighbours()
    }

    fn __repr__(&self) -> String {
        format!(
            "FittedPolicyEvaluation(gamma={}, bandwidths={:?}, neighbours={})",
            self.0.gamma(),
            self.0.bandwidths(),
            self.0.neighbours()
        )
    }
}

/// The temporal-difference errors of the critic (eq. 4.8, ``td_errors``):
/// ``delta_i = r_i + gamma V(b'_i) - V(b_i)`` (``V(b'_i) = 0`` after a terminal transition)
/// for every transition of ``transitions``, with ``value`` an ``Lwr`` (the ``value`` of an
/// evaluation). An ndarray of ``m`` values.
#[pyfunction(name = "td_errors")]
pub fn py_td_errors<'py>(
    py: Python<'py>,
    value: &PyLwr,
    transitions: &PyTransitions,
    gamma: f64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let t = transitions.view()?;
    let v = &value.0;
    let out = py.detach(|| td_errors(v, &t, gamma)).map_err(policy_err)?;
    Ok(PyArray1::from_vec(py, out))
}

/// Rescales ``values`` (temporal-difference errors) linearly to ``[0, 1]``, the least to 0 and
/// the greatest to 1 (all to 1 when they are equal): the weights of the Q-EM update
/// (``rescale_unit``). An ndarray.
#[pyfunction(name = "rescale_unit")]
pub fn py_rescale_unit<'py>(
    py: Python<'py>,
    values: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let v = vector_of(values, "values")?;
    let out = rescale_unit(&v).map_err(policy_err)?;
    Ok(PyArray1::from_vec(py, out))
}

/// Q-EM (section 4.5.3, eq. 4.19-4.22; ``q_em``): EM on the ``(n, d)`` samples
/// ``x = (x_dot, b)`` of a mixture policy with every sample weighted by ``td_weights`` (its
/// rescaled temporal-difference error, ``rescale_unit``) in place of ``Q^pi``, started from
/// ``initial`` (a ``Gmm``, the policy being improved; its number of components is kept).
/// Returns ``(gmm, report)`` as ``Gmm.fit`` does. The GIL is released during the fit.
#[pyfunction(name = "q_em")]
#[pyo3(signature = (samples, td_weights, initial, *, max_iterations=200, tolerance=1e-6,
    covariance_floor=1e-6))]
pub fn py_q_em<'py>(
    py: Python<'py>,
    samples: &Bound<'py, PyAny>,
    td_weights: &Bound<'py, PyAny>,
    initial: &PyGmm,
    max_iterations: usize,
    tolerance: f64,
    covariance_floor: f64,
) -> PyResult<(PyGmm, Bound<'py, PyDict>)> {
    let (x, d) = samples_of(samples, None, "samples")?;
    let w = vector_of(td_weights, "td_weights")?;
    let config = em_config(1, max_iterations, tolerance, covariance_floor);
    let g0 = &initial.0;
    let (g, report) = py
        .detach(|| q_em(Samples::new(&x, d)?, &w, g0, &config))
        .map_err(policy_err)?;
    Ok((PyGmm(g), fit_report(py, report)?))
}

/// The offline actor-critic iteration (section 4.5, ``haptic_policy::critic::ActorCritic``):
/// every round evaluates the current policy (``FittedPolicyEvaluation``, weighted by the
/// clipped importance ratios after the first round), takes the temporal-difference errors,
/// rescales them and runs Q-EM from the current mixture to the next. A single round is
/// exactly ``evaluate``, ``td_errors``, ``rescale_unit`` and ``q_em`` from the initial mixture.
///
/// ``ActorCritic(evaluation, rounds, action, belief, max_ratio, *, max_iterations=200,
/// tolerance=1e-6, covariance_floor=1e-6)``: ``action`` and ``belief`` the dimensions of a
/// sample row (distinct, together ``0..d``; as many belief dimensions as the evaluation has
/// bandwidths), ``max_ratio > 1`` the clip bound of the importance ratios, the EM options those
/// of the Q-EM updates. ``improve(transitions, samples, initial)`` returns a dict: ``policy``
/// (a ``Gmm``), ``value`` (an ``Lwr``), ``rounds`` (a dict per round: ``sweeps``,
/// ``residual``, ``converged``, ``td_min``, ``td_max``, ``log_likelihood``,
/// ``em_iterations``, ``effective_sample_size``).
#[pyclass(module = "haptic", name = "ActorCritic", frozen)]
pub struct PyActorCritic(pub ActorCritic);

#[pymethods]
impl PyActorCritic {
    #[new]
    #[pyo3(signature = (evaluation, rounds, action, belief, max_ratio, *, max_iterations=200,
        tolerance=1e-6, covariance_floor=1e-6))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        evaluation: &PyFpe,
        rounds: usize,
        action: Vec<usize>,
        belief: Vec<usize>,
        max_ratio: f64,
        max_iterations: usize,
        tolerance: f64,
        covariance_floor: f64,
    ) -> PyResult<Self> {
        let em = em_config(1, max_iterations, tolerance, covariance_floor);
        ActorCritic::new(
            evaluation.0.clone(),
            em,
            rounds,
            &action,
            &belief,
            max_ratio,
        )
        .map(Self)
        .map_err(policy_err)
    }

    /// Runs the rounds on ``transitions`` and the ``(m, d)`` samples ``(u_i, b_i)`` of the same
    /// demonstrations (one per transition; the belief part of row ``i`` is transition ``i``'s
    /// belief), from ``initial``, the mixture fitted to the samples by plain EM (the behaviour
    /// policy). GIL released. Returns the dict of the class docs.
    fn improve<'py>(
        &self,
        py: Python<'py>,
        transitions: &PyTransitions,
        samples: &Bound<'py, PyAny>,
        initial: &PyGmm,
    ) -> PyResult<Bound<'py, PyDict>> {
        let t = transitions.view()?;
        let (x, d) = samples_of(samples, None, "samples")?;
        let (ac, g0) = (&self.0, &initial.0);
        let fit = py
            .detach(|| ac.improve(&t, Samples::new(&x, d)?, g0))
            .map_err(policy_err)?;
        let out = PyDict::new(py);
        out.set_item("policy", PyGmm(fit.policy))?;
        out.set_item("value", PyLwr(fit.value))?;
        let rounds = fit
            .rounds
            .iter()
            .map(|r| {
                let d = PyDict::new(py);
                d.set_item("sweeps", r.sweeps)?;
                d.set_item("residual", r.residual)?;
                d.set_item("converged", r.converged)?;
                d.set_item("td_min", r.td_min)?;
                d.set_item("td_max", r.td_max)?;
                d.set_item("log_likelihood", r.log_likelihood)?;
                d.set_item("em_iterations", r.em_iterations)?;
                d.set_item("effective_sample_size", r.effective_sample_size)?;
                Ok(d)
            })
            .collect::<PyResult<Vec<_>>>()?;
        out.set_item("rounds", rounds)?;
        Ok(out)
    }

    /// The number of rounds.
    #[getter]
    fn rounds(&self) -> usize {
        self.0.rounds()
    }

    /// The action dimensions of a sample row.
    #[getter]
    fn action_dims(&self) -> Vec<usize> {
        self.0.action_dims().to_vec()
    }

    /// The belief dimensions of a sample row.
    #[getter]
    fn belief_dims(&self) -> Vec<usize> {
        self.0.belief_dims().to_vec()
    }

    /// The clip bound of the importance ratios.
    #[getter]
    fn max_ratio(&self) -> f64 {
        self.0.max_ratio()
    }

    fn __repr__(&self) -> String {
        format!(
            "ActorCritic(rounds={}, action={:?}, belief={:?}, max_ratio={})",
            self.0.rounds(),
            self.0.action_dims(),
            self.0.belief_dims(),
            self.0.max_ratio()
        )
    }
}
