//! Python bindings of haptic (the extension module `haptic._haptic`, re-exported by the Python
//! package `haptic`): the histogram filter, the joint histogram, the point-mass filter, the
//! particle filter (R^2, R^3, SE(2)) and the Measurement Likelihood Memory Filter on grids of 1
//! to 3 dimensions, and `haptic replay` in-process; and the search policies of the policy
//! crate: Gaussian mixtures (weighted EM, BIC, conditioning, regression), the speed law, the
//! greedy, GMM and hybrid policies, locally weighted regression, fitted policy evaluation,
//! Q-EM and the offline actor-critic iteration; and the two policy studies, whole or in
//! phases that can run in other processes.
//!
//! Every filter step runs with the GIL released; every error is a Python exception with the
//! Rust message (`ValueError`, or its subclass `ZeroEvidence` for contradictory evidence), and
//! a failed step leaves the belief as it was. No `unsafe` code.

#![forbid(unsafe_code)]

pub mod common;
pub mod critic;
pub mod gmm;
pub mod grid;
pub mod lookahead;
pub mod particle;
pub mod pmf;
pub mod policy;
pub mod replay;
pub mod study;

use haptic_core::ContactSensor;
use pyo3::prelude::*;

use crate::common::to_py;

/// The contact sensor of the grid world: a reading is 1 with probability ``p_detect`` in
/// contact and ``p_false`` out of it. Contact with an object means a Chebyshev distance of at
/// most ``radius`` cells between agent and object; walls are felt from the cells along them.
///
/// ``ContactSensor(radius=0, p_detect=1.0, p_false=0.0)``; probabilities in ``[0, 1]``
/// (``ValueError`` otherwise).
#[pyclass(module = "haptic", name = "ContactSensor", frozen, eq)]
#[derive(Clone, Copy, PartialEq)]
pub struct PySensor(pub ContactSensor);

#[pymethods]
impl PySensor {
    #[new]
    #[pyo3(signature = (radius=0, p_detect=1.0, p_false=0.0))]
    fn new(radius: usize, p_detect: f64, p_false: f64) -> PyResult<Self> {
        ContactSensor::new(radius, p_detect, p_false)
            .map(Self)
            .map_err(to_py)
    }

    /// The contact footprint's radius, in cells.
    #[getter]
    fn radius(&self) -> usize {
        self.0.radius()
    }

    /// ``P(reading 1 | contact)``.
    #[getter]
    fn p_detect(&self) -> f64 {
        self.0.p_detect()
    }

    /// ``P(reading 1 | no contact)``.
    #[getter]
    fn p_false(&self) -> f64 {
        self.0.p_false()
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (usize, f64, f64))> {
        let s = slf.get().0;
        Ok((
            slf.get_type().into_any(),
            (s.radius(), s.p_detect(), s.p_false()),
        ))
    }

    fn __repr__(&self) -> String {
        format!(
            "ContactSensor(radius={}, p_detect={}, p_false={})",
            self.0.radius(),
            self.0.p_detect(),
            self.0.p_false()
        )
    }
}

/// The extension module.
#[pymodule]
fn _haptic(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("ZeroEvidence", m.py().get_type::<common::ZeroEvidence>())?;
    m.add_class::<PySensor>()?;
    m.add_class::<grid::PyHistogram>()?;
    m.add_class::<grid::PyJoint>()?;
    m.add_class::<grid::PyMlmf>()?;
    m.add_class::<pmf::PyPmf>()?;
    m.add_class::<particle::PyParticle>()?;
    m.add_function(wrap_pyfunction!(replay::replay_json, m)?)?;
    m.add_class::<gmm::PyGenerator>()?;
    m.add_class::<gmm::PyGmm>()?;
    m.add_class::<policy::PySpeedLaw>()?;
    m.add_class::<policy::PyGreedy>()?;
    m.add_class::<policy::PyGmmPolicy>()?;
    m.add_class::<policy::PyHybrid>()?;
    m.add_class::<critic::PyLwr>()?;
    m.add_class::<critic::PyTransitions>()?;
    m.add_class::<critic::PyFpe>()?;
    m.add_class::<critic::PyActorCritic>()?;
    m.add_function(wrap_pyfunction!(critic::py_td_errors, m)?)?;
    m.add_function(wrap_pyfunction!(critic::py_rescale_unit, m)?)?;
    m.add_function(wrap_pyfunction!(critic::py_q_em, m)?)?;
    m.add_class::<lookahead::PyRangeLikelihood>()?;
    m.add_class::<lookahead::PyLookahead>()?;
    m.add_class::<lookahead::PyPlan>()?;
    m.add_function(wrap_pyfunction!(lookahead::py_expected_entropies, m)?)?;
    m.add_function(wrap_pyfunction!(lookahead::py_ln_normal_cdf, m)?)?;
    m.add_class::<study::PyStudyPart>()?;
    m.add_class::<study::PyTableStudy>()?;
    m.add_class::<study::PySocketStudy>()?;
    Ok(())
}
