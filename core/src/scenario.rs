//! The JSON scenario format, version 1: a grid, priors, a sensor and the steps an agent took.
//!
//! [`Scenario::from_json`] parses and validates a document once; every rule of the format is
//! checked at load and reported as [`Error::Scenario`] naming the offending field
//! (`steps[3].contacts[1]: ...`). A validated [`Scenario`] can be replayed through any filter
//! and written back with [`Scenario::to_json`].
//!
//! ```
//! use haptic_core::scenario::Scenario;
//!
//! let s = Scenario::from_json(r#"{
//!     "grid": {"width": 3, "height": 1},
//!     "agent_prior": "uniform",
//!     "objects": ["uniform"],
//!     "sensor": {"radius": 0, "p_detect": 1.0, "p_false": 0.0},
//!     "steps": [{"move": [0, 0], "contacts": [1]}, {"move": [1, 0], "contacts": [null]}]
//! }"#)?;
//! assert_eq!(s.grid().len(), 3);
//! assert_eq!(s.steps().len(), 2);
//!
//! let err = Scenario::from_json(r#"{"grid": {"width": 3, "height": 1}, "agent_prior": "uniform",
//!     "sensor": {"radius": 0, "p_detect": 1.5, "p_false": 0.0}, "steps": []}"#).unwrap_err();
//! assert!(err.to_string().starts_with("sensor.p_detect"));
//! # Ok::<(), haptic_core::Error>(())
//! ```

use serde::de::{self, Deserializer};
use serde::ser::Serializer;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::grid::{Grid2, GridMarginal};
use crate::traits::{BayesFilter, SlamBelief};
use crate::world::{ContactSensor, GridMove, NoiseKernel, Reading, WallReadings};

/// The format version this module reads and writes.
pub const FORMAT_VERSION: u32 = 1;

fn scenario_error(path: impl Into<String>, message: impl Into<String>) -> Error {
    Error::Scenario {
        path: path.into(),
        message: message.into(),
    }
}

/// The raw document, as serde reads and writes it. Use [`Scenario`] for the validated form.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Optional format version; must be 1 when present.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub version: Option<u32>,
    /// Grid size.
    pub grid: GridSpec,
    /// The agent's prior.
    pub agent_prior: PriorSpec,
    /// One prior per object (may be empty).
    #[serde(default)]
    pub objects: Vec<PriorSpec>,
    /// The contact sensor.
    pub sensor: SensorSpec,
    /// The steps, each a move then a measurement.
    pub steps: Vec<StepSpec>,
}

/// `{"width": W, "height": H}`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridSpec {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

/// `{"radius": r, "p_detect": p, "p_false": q}`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// Footprint radius in cells.
    pub radius: usize,
    /// `P(reading 1 | contact)`.
    pub p_detect: f64,
    /// `P(reading 1 | no contact)`.
    pub p_false: f64,
}

/// A prior as written in a file: `"uniform"`, `{"box": [x0, y0, x1, y1]}`, or rows of weights.
#[derive(Clone, Debug, PartialEq)]
pub enum PriorSpec {
    /// Uniform over the grid.
    Uniform,
    /// Uniform over the inclusive box `[x0, y0, x1, y1]`.
    Box([i64; 4]),
    /// Non-negative weights, `rows[y][x]`, normalised on load.
    Weights(Vec<Vec<f64>>),
}

impl Serialize for PriorSpec {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        match self {
            PriorSpec::Uniform => s.serialize_str("uniform"),
            PriorSpec::Box(b) => {
                let mut m = s.serialize_map(Some(1))?;
                m.serialize_entry("box", b)?;
                m.end()
            }
            PriorSpec::Weights(rows) => rows.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for PriorSpec {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> de::Visitor<'de> for V {
            type Value = PriorSpec;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(
                    r#""uniform", {"box": [x0, y0, x1, y1]} or an array of rows of weights"#,
                )
            }
            fn visit_str<E: de::Error>(self, v: &str) -> std::result::Result<PriorSpec, E> {
                if v == "uniform" {
                    Ok(PriorSpec::Uniform)
                } else {
                    Err(E::invalid_value(de::Unexpected::Str(v), &self))
                }
            }
            fn visit_map<A: de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> std::result::Result<PriorSpec, A::Error> {
                let mut corners: Option<[i64; 4]> = None;
                while let Some(key) = map.next_key::<String>()? {
                    if key != "box" {
                        return Err(de::Error::unknown_field(&key, &["box"]));
                    }
                    if corners.is_some() {
                        return Err(de::Error::duplicate_field("box"));
                    }
                    corners = Some(map.next_value()?);
                }
                corners
                    .map(PriorSpec::Box)
                    .ok_or_else(|| de::Error::missing_field("box"))
            }
            fn visit_seq<A: de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> std::result::Result<PriorSpec, A::Error> {
                let mut rows = Vec::new();
                while let Some(row) = seq.next_element::<Vec<f64>>()? {
                    rows.push(row);
                }
                Ok(PriorSpec::Weights(rows))
            }
        }
        d.deserialize_any(V)
    }
}

/// One reading: `1` / `true` (touched), `0` / `false` (not touched), or `null` (no reading).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct ReadingValue(pub Option<bool>);

impl Serialize for ReadingValue {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        match self.0 {
            Some(b) => s.serialize_u8(u8::from(b)),
            None => s.serialize_none(),
        }
    }
}

impl<'de> Deserialize<'de> for ReadingValue {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> de::Visitor<'de> for V {
            type Value = ReadingValue;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a reading: 0, 1, false, true or null")
            }
            fn visit_bool<E: de::Error>(self, v: bool) -> std::result::Result<ReadingValue, E> {
                Ok(ReadingValue(Some(v)))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> std::result::Result<ReadingValue, E> {
                match v {
                    0 => Ok(ReadingValue(Some(false))),
                    1 => Ok(ReadingValue(Some(true))),
                    _ => Err(E::invalid_value(de::Unexpected::Unsigned(v), &self)),
                }
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> std::result::Result<ReadingValue, E> {
                match u64::try_from(v) {
                    Ok(u) => self.visit_u64(u),
                    Err(_) => Err(E::invalid_value(de::Unexpected::Signed(v), &self)),
                }
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> std::result::Result<ReadingValue, E> {
                Err(E::invalid_value(de::Unexpected::Float(v), &self))
            }
            fn visit_unit<E: de::Error>(self) -> std::result::Result<ReadingValue, E> {
                Ok(ReadingValue(None))
            }
            fn visit_none<E: de::Error>(self) -> std::result::Result<ReadingValue, E> {
                Ok(ReadingValue(None))
            }
        }
        d.deserialize_any(V)
    }
}

/// One step as written in a file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepSpec {
    /// Measured displacement `[dx, dy]` in cells.
    #[serde(rename = "move")]
    pub displacement: [i64; 2],
    /// One reading per object; absent means no reading of any object.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contacts: Option<Vec<ReadingValue>>,
    /// Wall readings `[left, right, down, up]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub walls: Option<[ReadingValue; 4]>,
    /// Optional 3x3 noise kernel `k[j][i]`, applied after the shift.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<[[f64; 3]; 3]>,
}

/// One validated step: a move, then a reading.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The measured move.
    pub motion: GridMove,
    /// The measurement taken after it.
    pub reading: Reading,
}

/// A validated scenario: every rule of the format holds.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    grid: Grid2,
    agent_prior: GridMarginal,
    object_priors: Vec<GridMarginal>,
    sensor: ContactSensor,
    steps: Vec<Step>,
}

fn prior_from_spec(grid: Grid2, spec: &PriorSpec, path: &str) -> Result<GridMarginal> {
    match spec {
        PriorSpec::Uniform => Ok(GridMarginal::uniform(grid)),
        PriorSpec::Box([x0, y0, x1, y1]) => {
            let inside = |x: i64, y: i64| grid.checked_cell(x, y);
            match (inside(*x0, *y0), inside(*x1, *y1)) {
                (Some(lo), Some(hi)) if lo.x <= hi.x && lo.y <= hi.y => {
                    GridMarginal::uniform_box(grid, lo, hi)
                }
                (Some(_), Some(_)) => Err(scenario_error(
                    format!("{path}.box"),
                    format!(
                        "corners must be ordered (x0 <= x1, y0 <= y1), got [{x0}, {y0}, {x1}, {y1}]"
                    ),
                )),
                _ => Err(scenario_error(
                    format!("{path}.box"),
                    format!(
                        "corners [{x0}, {y0}, {x1}, {y1}] must lie inside the {}x{} grid",
                        grid.width(),
                        grid.height()
                    ),
                )),
            }
        }
        PriorSpec::Weights(rows) => {
            if rows.len() != grid.height() {
                return Err(scenario_error(
                    path,
                    format!(
                        "expected {} rows (the grid's height), found {}",
                        grid.height(),
                        rows.len()
                    ),
                ));
            }
            let mut w = Vec::with_capacity(grid.len());
            for (y, row) in rows.iter().enumerate() {
                if row.len() != grid.width() {
                    return Err(scenario_error(
                        format!("{path}[{y}]"),
                        format!(
                            "expected {} weights (the grid's width), found {}",
                            grid.width(),
                            row.len()
                        ),
                    ));
                }
                for (x, &v) in row.iter().enumerate() {
                    if !(v.is_finite() && v >= 0.0) {
                        return Err(scenario_error(
                            format!("{path}[{y}][{x}]"),
                            format!("weights must be non-negative, got {v}"),
                        ));
                    }
                }
                w.extend_from_slice(row);
            }
            let total: f64 = w.iter().sum();
            if total <= 0.0 {
                return Err(scenario_error(
                    path,
                    "the prior has no mass: its weights sum to zero",
                ));
            }
            if !total.is_finite() {
                return Err(scenario_error(
                    path,
                    "the prior's weights overflow when summed",
                ));
            }
            GridMarginal::from_weights(grid, w)
        }
    }
}

fn readings(values: &[ReadingValue]) -> Vec<Option<bool>> {
    values.iter().map(|v| v.0).collect()
}

impl Scenario {
    /// Parses and validates a JSON document.
    pub fn from_json(text: &str) -> Result<Self> {
        match text.trim_start().chars().next() {
            Some('{') => {}
            Some(_) => return Err(scenario_error("(root)", "a scenario must be a JSON object")),
            None => return Err(scenario_error("(root)", "the document is empty")),
        }
        let mut de = serde_json::Deserializer::from_str(text);
        let file: ScenarioFile = serde_path_to_error::deserialize(&mut de).map_err(|e| {
            let path = e.path().to_string();
            let path = if path == "." {
                "(root)".to_owned()
            } else {
                path
            };
            scenario_error(path, e.into_inner().to_string())
        })?;
        de.end().map_err(|e| {
            scenario_error(
                "(root)",
                format!("trailing content after the scenario object ({e})"),
            )
        })?;
        Self::from_file(&file)
    }

    /// Validates a parsed document.
    pub fn from_file(file: &ScenarioFile) -> Result<Self> {
        if let Some(v) = file.version
            && v != FORMAT_VERSION
        {
            return Err(scenario_error(
                "version",
                format!("unsupported format version {v}, this reader supports {FORMAT_VERSION}"),
            ));
        }
        let grid = Grid2::new(file.grid.width, file.grid.height).map_err(|e| match e {
            Error::InvalidParameter { reason, .. } => scenario_error("grid", reason),
            other => other,
        })?;
        let agent_prior = prior_from_spec(grid, &file.agent_prior, "agent_prior")?;
        let object_priors = file
            .objects
            .iter()
            .enumerate()
            .map(|(i, p)| prior_from_spec(grid, p, &format!("objects[{i}]")))
            .collect::<Result<Vec<_>>>()?;
        let s = &file.sensor;
        let sensor = ContactSensor::new(s.radius, s.p_detect, s.p_false).map_err(|e| match e {
            Error::InvalidProbability { name, value } => scenario_error(
                format!("sensor.{name}"),
                format!("must be a probability in [0, 1], got {value}"),
            ),
            other => other,
        })?;
        let m = object_priors.len();
        let mut steps = Vec::with_capacity(file.steps.len());
        for (k, st) in file.steps.iter().enumerate() {
            let contacts = match &st.contacts {
                Some(c) if c.len() != m => {
                    return Err(scenario_error(
                        format!("steps[{k}].contacts"),
                        format!("expected one reading per object ({m}), found {}", c.len()),
                    ));
                }
                Some(c) => readings(c),
                None => vec![None; m],
            };
            let walls = WallReadings(st.walls.map_or([None; 4], |w| w.map(|v| v.0)));
            let noise = st
                .noise
                .map(|k3| {
                    NoiseKernel::new(k3).map_err(|e| {
                        let msg = match e {
                            Error::InvalidProbability { value, .. } => {
                                format!("kernel weights must lie in [0, 1], got {value}")
                            }
                            Error::InvalidParameter { reason, .. } => format!("kernel {reason}"),
                            other => other.to_string(),
                        };
                        scenario_error(format!("steps[{k}].noise"), msg)
                    })
                })
                .transpose()?;
            let [dx, dy] = st.displacement;
            steps.push(Step {
                motion: GridMove { dx, dy, noise },
                reading: Reading { contacts, walls },
            });
        }
        Ok(Scenario {
            grid,
            agent_prior,
            object_priors,
            sensor,
            steps,
        })
    }

    /// Builds a scenario from parts, checking that the priors lie on `grid` and that every
    /// step has one contact entry per object.
    pub fn new(
        grid: Grid2,
        agent_prior: GridMarginal,
        object_priors: Vec<GridMarginal>,
        sensor: ContactSensor,
        steps: Vec<Step>,
    ) -> Result<Self> {
        grid.ensure_same(&agent_prior.grid())?;
        for p in &object_priors {
            grid.ensure_same(&p.grid())?;
        }
        for s in &steps {
            s.reading.ensure_objects(object_priors.len())?;
        }
        Ok(Scenario {
            grid,
            agent_prior,
            object_priors,
            sensor,
            steps,
        })
    }

    /// The grid.
    pub fn grid(&self) -> Grid2 {
        self.grid
    }

    /// The agent's prior.
    pub fn agent_prior(&self) -> &GridMarginal {
        &self.agent_prior
    }

    /// One prior per object.
    pub fn object_priors(&self) -> &[GridMarginal] {
        &self.object_priors
    }

    /// Number of objects.
    pub fn num_objects(&self) -> usize {
        self.object_priors.len()
    }

    /// The sensor.
    pub fn sensor(&self) -> ContactSensor {
        self.sensor
    }

    /// The steps.
    pub fn steps(&self) -> &[Step] {
        &self.steps
    }

    /// Whether every move is deterministic (no noise kernel off the centre).
    pub fn is_deterministic(&self) -> bool {
        self.steps.iter().all(|s| s.motion.is_deterministic())
    }

    /// The raw document for this scenario (priors written as weight rows).
    pub fn to_file(&self) -> ScenarioFile {
        let weights = |m: &GridMarginal| PriorSpec::Weights(m.rows());
        let rv = |v: &Option<bool>| ReadingValue(*v);
        ScenarioFile {
            version: Some(FORMAT_VERSION),
            grid: GridSpec {
                width: self.grid.width(),
                height: self.grid.height(),
            },
            agent_prior: weights(&self.agent_prior),
            objects: self.object_priors.iter().map(weights).collect(),
            sensor: SensorSpec {
                radius: self.sensor.radius(),
                p_detect: self.sensor.p_detect(),
                p_false: self.sensor.p_false(),
            },
            steps: self
                .steps
                .iter()
                .map(|s| StepSpec {
                    displacement: [s.motion.dx, s.motion.dy],
                    contacts: Some(s.reading.contacts.iter().map(rv).collect()),
                    walls: (!s.reading.walls.is_empty())
                        .then(|| s.reading.walls.0.map(ReadingValue)),
                    noise: s.motion.noise.map(|k| *k.weights()),
                })
                .collect(),
        }
    }

    /// The scenario as a JSON document of the format.
    pub fn to_json(&self) -> String {
        // Serialising plain numbers, strings and arrays into a String cannot fail.
        serde_json::to_string(&self.to_file()).expect("scenario serialisation is infallible")
    }
}

/// The filtered marginals and log evidence at one point of a replay, as the format prints them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    /// The agent marginal, `rows[y][x]`.
    pub agent: Vec<Vec<f64>>,
    /// One marginal per object, `rows[y][x]`.
    pub objects: Vec<Vec<Vec<f64>>>,
    /// Natural log of the evidence so far.
    pub log_evidence: f64,
}

impl Snapshot {
    /// Reads the marginals and evidence of a belief.
    pub fn of<B: SlamBelief + ?Sized>(belief: &B) -> Result<Self> {
        Ok(Snapshot {
            agent: belief.agent_marginal().rows(),
            objects: belief
                .object_marginals()?
                .iter()
                .map(GridMarginal::rows)
                .collect(),
            log_evidence: belief.log_evidence(),
        })
    }
}

/// The output of `haptic replay`: the final snapshot, and with `--every-step` one per step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayOutput {
    /// The final snapshot.
    #[serde(flatten)]
    pub last: Snapshot,
    /// One snapshot per step, when asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steps: Option<Vec<Snapshot>>,
}

impl Scenario {
    /// Drives `filter` through every step (move, then reading), calling `on_step(k, filter)`
    /// after step `k`. An error is reported as [`Error::AtStep`] with the filter left as it was
    /// after the last good update.
    pub fn run<F>(&self, filter: &mut F, on_step: impl FnMut(usize, &F) -> Result<()>) -> Result<()>
    where
        F: BayesFilter<Control = GridMove, Measurement = Reading> + ?Sized,
        F::Error: Into<Error>,
    {
        self.drive(filter, grid_step, on_step)
    }

    /// Replays the scenario through `filter` and collects the format's output.
    pub fn replay<F>(&self, filter: &mut F, every_step: bool) -> Result<ReplayOutput>
    where
        F: BayesFilter<Control = GridMove, Measurement = Reading> + SlamBelief + ?Sized,
        F::Error: Into<Error>,
    {
        self.replay_with(filter, every_step, grid_step)
    }

    /// [`Scenario::replay`] through a filter of another control or measurement type: `step`
    /// applies one [`Step`] to it (a continuous-state filter moving by the step's
    /// displacement, say). Errors are reported as [`Error::AtStep`].
    pub fn replay_with<F: SlamBelief + ?Sized>(
        &self,
        filter: &mut F,
        every_step: bool,
        step: impl FnMut(&mut F, &Step) -> Result<()>,
    ) -> Result<ReplayOutput> {
        let mut steps = every_step.then(|| Vec::with_capacity(self.steps.len()));
        self.drive(filter, step, |_, f| {
            if let Some(s) = steps.as_mut() {
                s.push(Snapshot::of(f)?);
            }
            Ok(())
        })?;
        Ok(ReplayOutput {
            last: Snapshot::of(filter)?,
            steps,
        })
    }

    /// Applies `step` to every step in turn, then `on_step(k, filter)`; errors of `step` are
    /// reported as [`Error::AtStep`].
    fn drive<F: ?Sized>(
        &self,
        filter: &mut F,
        mut step: impl FnMut(&mut F, &Step) -> Result<()>,
        mut on_step: impl FnMut(usize, &F) -> Result<()>,
    ) -> Result<()> {
        for (k, st) in self.steps.iter().enumerate() {
            step(filter, st).map_err(|e| Error::AtStep {
                step: k,
                error: Box::new(e),
            })?;
            on_step(k, filter)?;
        }
        Ok(())
    }
}

/// One step of a grid filter: the move, then the reading.
fn grid_step<F>(filter: &mut F, step: &Step) -> Result<()>
where
    F: BayesFilter<Control = GridMove, Measurement = Reading> + ?Sized,
    F::Error: Into<Error>,
{
    filter.predict(&step.motion).map_err(Into::into)?;
    filter.update(&step.reading).map_err(Into::into)
}
