//! The two policy studies, whole or in phases: `TableStudy` (chapter 3's table search) and
//! `SocketStudy` (chapter 4's socket search), and the `StudyPart` a phase hands to the next.
//!
//! A phase's work is addressed by index range, every search draws from its own seeded
//! stream, and a part pickles through its JSON: a driver can run the phases in other
//! processes (Ray workers, a process pool) and put the parts back together, with a report
//! equal byte for byte to the whole study's in one process.

use haptic_sim::socket::study::{
    SocketDemonstration, SocketLearned, SocketRun, SocketStudy, SocketStudyConfig,
};
use haptic_sim::table::study::{TableLearned, TableRun, TableStudy, TableStudyConfig};
use haptic_sim::teacher::Demonstration;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyList};
use serde::{Deserialize, Serialize};

use crate::common::{bad, policy_err};

/// What a phase made, of one study or the other.
#[derive(Clone, Serialize, Deserialize)]
enum Part {
    TableDemonstrations(Vec<Demonstration>),
    TableLearned(Box<TableLearned>),
    TableRuns(Vec<TableRun>),
    SocketDemonstrations(Vec<SocketDemonstration>),
    SocketLearned(Box<SocketLearned>),
    SocketRuns(Vec<SocketRun>),
}

impl Part {
    fn kind(&self) -> &'static str {
        match self {
            Part::TableDemonstrations(_) => "table demonstrations",
            Part::TableLearned(_) => "table learned",
            Part::TableRuns(_) => "table searches",
            Part::SocketDemonstrations(_) => "socket demonstrations",
            Part::SocketLearned(_) => "socket learned",
            Part::SocketRuns(_) => "socket searches",
        }
    }

    fn len(&self) -> usize {
        match self {
            Part::TableDemonstrations(v) => v.len(),
            Part::TableRuns(v) => v.len(),
            Part::SocketDemonstrations(v) => v.len(),
            Part::SocketRuns(v) => v.len(),
            Part::TableLearned(_) | Part::SocketLearned(_) => 1,
        }
    }
}

/// What one phase of a study made: demonstrations or searches of an index range, or what
/// was learned. Opaque; made by ``TableStudy`` / ``SocketStudy`` and given back to them.
/// ``len(part)`` is how many items it holds (1 for what was learned); ``part.kind`` says what
/// it is, ``part.study`` the settings of the study it belongs to (JSON). Pickles (through
/// ``to_bytes`` / ``from_bytes``), so a part can travel between processes.
#[pyclass(module = "haptic", name = "StudyPart", frozen)]
pub struct PyStudyPart {
    /// The settings of the study, as JSON: a part is only accepted by a study of the same.
    study: String,
    part: Part,
}

#[derive(Serialize, Deserialize)]
struct Shipped {
    study: String,
    part: Part,
}

#[pymethods]
impl PyStudyPart {
    /// What the part holds: ``"table demonstrations"``, ``"table learned"``,
    /// ``"table searches"``, or the same of ``"socket"``.
    #[getter]
    fn kind(&self) -> &'static str {
        self.part.kind()
    }

    /// The settings of the study the part belongs to, as JSON.
    #[getter]
    fn study(&self) -> &str {
        &self.study
    }

    fn __len__(&self) -> usize {
        self.part.len()
    }

    /// The part as bytes (its JSON, UTF-8), for ``from_bytes``.
    fn to_bytes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let shipped = ShippedRef {
            study: &self.study,
            part: &self.part,
        };
        let bytes = py
            .detach(|| serde_json::to_vec(&shipped))
            .map_err(|e| bad(e.to_string()))?;
        Ok(PyBytes::new(py, &bytes))
    }

    /// A part from ``to_bytes``. ``ValueError`` for anything else.
    #[staticmethod]
    fn from_bytes(py: Python<'_>, data: &[u8]) -> PyResult<Self> {
        let s: Shipped = py
            .detach(|| serde_json::from_slice(data))
            .map_err(|e| bad(format!("not a study part: {e}")))?;
        Ok(PyStudyPart {
            study: s.study,
            part: s.part,
        })
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
        let bytes = slf.get().to_bytes(slf.py())?;
        Ok((slf.get_type().getattr("from_bytes")?, (bytes,)))
    }

    fn __repr__(&self) -> String {
        format!(
            "<haptic.StudyPart: {}, {} items>",
            self.kind(),
            self.__len__()
        )
    }
}

#[derive(Serialize)]
struct ShippedRef<'a> {
    study: &'a str,
    part: &'a Part,
}

/// One part or a sequence of them, as a list of parts.
fn parts<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Vec<Bound<'py, PyStudyPart>>> {
    if let Ok(p) = obj.cast::<PyStudyPart>() {
        return Ok(vec![p.clone()]);
    }
    let list = PyList::new(obj.py(), obj.try_iter()?.collect::<PyResult<Vec<_>>>()?)?;
    list.iter()
        .map(|item| {
            item.cast_into::<PyStudyPart>().map_err(|_| {
                bad("expected a StudyPart or a sequence of them (from this study's phases)")
            })
        })
        .collect()
}

/// A `dict` from JSON text.
fn loads<'py>(py: Python<'py>, json: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (json,))
}

/// A report in the asked format.
fn formatted<'py>(
    py: Python<'py>,
    json: String,
    text: String,
    format: &str,
) -> PyResult<Bound<'py, PyAny>> {
    match format {
        "dict" => loads(py, &json),
        "json" => Ok(json.into_pyobject(py)?.into_any()),
        "text" => Ok(text.into_pyobject(py)?.into_any()),
        other => Err(bad(format!(
            "format must be \"dict\", \"json\" or \"text\", got {other:?}"
        ))),
    }
}

/// `start..stop` of `0..count` (`stop` defaults to `count`).
fn span(start: usize, stop: Option<usize>, count: usize) -> std::ops::Range<usize> {
    start..stop.unwrap_or(count)
}

/// A study's Python class: the helpers, the constructor `$new` and the phase methods, the
/// same for both studies.
macro_rules! study_class {
    ($py_ty:ident, $class:literal, $program:literal, $name:literal, $count_doc:literal,
     $demo:ident, $learned:ident, $runs:ident, { $($new:tt)* }) => {
        impl $py_ty {
            /// The items of the parts, all of this study and of the kind `pick` takes, in
            /// order.
            fn collect<T: Clone>(
                &self,
                obj: &Bound<'_, PyAny>,
                what: &str,
                pick: impl Fn(&Part) -> Option<&Vec<T>>,
            ) -> PyResult<Vec<T>> {
                let mut all = Vec::new();
                for p in parts(obj)? {
                    let p = p.get();
                    self.check(p)?;
                    let items = pick(&p.part).ok_or_else(|| {
                        bad(format!(
                            "expected {} {what}, got a part of {}",
                            $name,
                            p.part.kind()
                        ))
                    })?;
                    all.extend_from_slice(items);
                }
                Ok(all)
            }

            fn check(&self, p: &PyStudyPart) -> PyResult<()> {
                if p.study != self.settings {
                    return Err(bad(format!(
                        "the part is of another study (settings {}), not of this one ({})",
                        p.study, self.settings
                    )));
                }
                Ok(())
            }

            fn learned_of(&self, obj: &Bound<'_, PyAny>) -> PyResult<$learned> {
                let p = obj
                    .cast::<PyStudyPart>()
                    .map_err(|_| bad("expected the StudyPart that learn() returned"))?;
                let p = p.get();
                self.check(p)?;
                match &p.part {
                    Part::$learned(l) => Ok((**l).clone()),
                    other => Err(bad(format!(
                        "expected what {} learned, got a part of {}",
                        $name,
                        other.kind()
                    ))),
                }
            }

            fn part(&self, part: Part) -> PyStudyPart {
                PyStudyPart {
                    study: self.settings.clone(),
                    part,
                }
            }
        }

        #[pymethods]
        impl $py_ty {
            $($new)*

            /// The settings, as a dict (after ``quick``).
            #[getter]
            fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
                loads(py, &self.settings)
            }

            #[doc = $count_doc]
            #[getter]
            fn demonstration_count(&self) -> usize {
                self.study.demonstration_count()
            }

            /// How many policy searches the study has.
            #[getter]
            fn search_count(&self) -> usize {
                self.study.search_count()
            }

            /// The demonstrations ``start..stop`` (``stop`` defaults to all), as a
            /// ``StudyPart``.
            #[pyo3(signature = (start=0, stop=None))]
            fn demonstrate(
                &self,
                py: Python<'_>,
                start: usize,
                stop: Option<usize>,
            ) -> PyResult<PyStudyPart> {
                let range = span(start, stop, self.study.demonstration_count());
                let demos = py
                    .detach(|| self.study.demonstrate(range, &|| ()))
                    .map_err(policy_err)?;
                Ok(self.part(Part::$demo(demos)))
            }

            /// What the policies learn from all the demonstrations: a part, or a sequence of
            /// parts that together hold them all, in order.
            fn learn(
                &self,
                py: Python<'_>,
                demonstrations: &Bound<'_, PyAny>,
            ) -> PyResult<PyStudyPart> {
                let demos = self.collect(demonstrations, "demonstrations", |p| match p {
                    Part::$demo(v) => Some(v),
                    _ => None,
                })?;
                let learned = py.detach(|| self.study.learn(&demos)).map_err(policy_err)?;
                Ok(self.part(Part::$learned(Box::new(learned))))
            }

            /// The policy searches ``start..stop`` (``stop`` defaults to all) with what
            /// ``learn`` returned, as a ``StudyPart``.
            #[pyo3(signature = (learned, start=0, stop=None))]
            fn search(
                &self,
                py: Python<'_>,
                learned: &Bound<'_, PyAny>,
                start: usize,
                stop: Option<usize>,
            ) -> PyResult<PyStudyPart> {
                let learned = self.learned_of(learned)?;
                let range = span(start, stop, self.study.search_count());
                let runs = py
                    .detach(|| self.study.search(&learned, range, &|| ()))
                    .map_err(policy_err)?;
                Ok(self.part(Part::$runs(runs)))
            }

            /// The study's report from all its demonstrations, what was learned and all its
            /// searches (parts or sequences of parts, in order): a dict (``format="dict"``),
            /// the
            #[doc = concat!(" JSON line ``", $program, " --json`` prints (``\"json\"``) or its")]
            /// tables (``"text"``).
            #[pyo3(signature = (demonstrations, learned, runs, format="dict"))]
            fn report<'py>(
                &self,
                py: Python<'py>,
                demonstrations: &Bound<'py, PyAny>,
                learned: &Bound<'py, PyAny>,
                runs: &Bound<'py, PyAny>,
                format: &str,
            ) -> PyResult<Bound<'py, PyAny>> {
                let demos = self.collect(demonstrations, "demonstrations", |p| match p {
                    Part::$demo(v) => Some(v),
                    _ => None,
                })?;
                let learned = self.learned_of(learned)?;
                let runs = self.collect(runs, "searches", |p| match p {
                    Part::$runs(v) => Some(v),
                    _ => None,
                })?;
                let report = py
                    .detach(|| self.study.report(&demos, &learned, &runs))
                    .map_err(policy_err)?;
                formatted(py, report.to_json().to_string(), report.to_string(), format)
            }

            /// The whole study in this process (the GIL released): its report as ``report``
            /// gives it.
            #[pyo3(signature = (format="dict"))]
            fn run<'py>(&self, py: Python<'py>, format: &str) -> PyResult<Bound<'py, PyAny>> {
                let outcome = py.detach(|| self.study.run(&|| ())).map_err(policy_err)?;
                formatted(
                    py,
                    outcome.report.to_json().to_string(),
                    outcome.report.to_string(),
                    format,
                )
            }

            fn __repr__(&self) -> String {
                format!(concat!("haptic.", $class, "({})"), self.settings)
            }
        }
    };
}

/// The table-search study of chapter 3 (docs/policies.md): synthetic teachers' searches for a
/// block on a table, a GMM policy learned from them, and the GMM, a hybrid, Greedy and
/// coastal navigation compared from five starts.
///
/// ``TableStudy(seed=3, quick=False, uniform_runs=100, runs=40, demos=10, particles=2000,
/// max_steps=600, beta=250.0)``: ``quick`` shrinks the settings as
/// ``table_search --quick`` does. ``run()`` is the whole study in this process (what
/// ``table_search --json`` prints, as a dict); ``demonstrate``, ``learn``, ``search`` and
/// ``report`` are its phases, for running it in pieces.
#[pyclass(module = "haptic", name = "TableStudy", frozen)]
pub struct PyTableStudy {
    study: TableStudy,
    settings: String,
}

study_class!(
    PyTableStudy,
    "TableStudy",
    "table_search",
    "table",
    "How many demonstrations the study has (``demos`` per teacher, 15 teachers).",
    TableDemonstrations,
    TableLearned,
    TableRuns,
    {
        #[new]
        #[pyo3(signature = (seed=3, quick=false, uniform_runs=None, runs=None, demos=None,
            particles=None, max_steps=None, beta=None))]
        #[allow(clippy::too_many_arguments)]
        fn new(
            py: Python<'_>,
            seed: u64,
            quick: bool,
            uniform_runs: Option<usize>,
            runs: Option<usize>,
            demos: Option<usize>,
            particles: Option<usize>,
            max_steps: Option<usize>,
            beta: Option<f64>,
        ) -> PyResult<Self> {
            let d = TableStudyConfig::default();
            let mut config = TableStudyConfig {
                seed,
                uniform_runs: uniform_runs.unwrap_or(d.uniform_runs),
                runs: runs.unwrap_or(d.runs),
                demos: demos.unwrap_or(d.demos),
                particles: particles.unwrap_or(d.particles),
                max_steps: max_steps.unwrap_or(d.max_steps),
                beta: beta.unwrap_or(d.beta),
            };
            if quick {
                config = config.quick();
            }
            let settings = serde_json::to_string(&config).map_err(|e| bad(e.to_string()))?;
            let study = py.detach(|| TableStudy::new(config)).map_err(policy_err)?;
            Ok(PyTableStudy { study, settings })
        }
    }
);

/// The socket-search study of chapter 4 (docs/policies.md): synthetic teachers' searches for
/// a power socket on a wall, a GMM policy and its Q-EM improvement learned from them, and
/// Greedy, the GMM and Q-EM compared (with policies from the two worst teachers alone,
/// Q-Greedy, and a moved socket).
///
/// ``SocketStudy(seed=7, quick=False, runs=25, demos=15, explore=150, rounds=1,
/// max_steps=300, grid=(3, 10, 5))``: ``quick`` shrinks the settings as
/// ``socket_search --quick`` does. The methods are those of ``TableStudy``.
#[pyclass(module = "haptic", name = "SocketStudy", frozen)]
pub struct PySocketStudy {
    study: SocketStudy,
    settings: String,
}

study_class!(
    PySocketStudy,
    "SocketStudy",
    "socket_search",
    "socket",
    "How many searches are learned from: the teachers' demonstrations, then the noisy greedy \
     explorer's.",
    SocketDemonstrations,
    SocketLearned,
    SocketRuns,
    {
        #[new]
        #[pyo3(signature = (seed=7, quick=false, runs=None, demos=None, explore=None, rounds=None,
            max_steps=None, grid=None))]
        #[allow(clippy::too_many_arguments)]
        fn new(
            py: Python<'_>,
            seed: u64,
            quick: bool,
            runs: Option<usize>,
            demos: Option<usize>,
            explore: Option<usize>,
            rounds: Option<usize>,
            max_steps: Option<usize>,
            grid: Option<[usize; 3]>,
        ) -> PyResult<Self> {
            let d = SocketStudyConfig::default();
            let mut config = SocketStudyConfig {
                seed,
                runs: runs.unwrap_or(d.runs),
                demos: demos.unwrap_or(d.demos),
                explore: explore.unwrap_or(d.explore),
                rounds: rounds.unwrap_or(d.rounds),
                max_steps: max_steps.unwrap_or(d.max_steps),
                grid: grid.unwrap_or(d.grid),
            };
            if quick {
                config = config.quick();
            }
            let settings = serde_json::to_string(&config).map_err(|e| bad(e.to_string()))?;
            let study = py.detach(|| SocketStudy::new(config)).map_err(policy_err)?;
            Ok(PySocketStudy { study, settings })
        }
    }
);
