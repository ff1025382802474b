//! The JSON scenario format, versions 1 (2D), 2 (3D) and 3 (known maps and commanded motion): a
//! grid, priors, a sensor and the steps an agent took.
//!
//! [`Scenario::from_json`] parses and validates a document once; every rule of the format is
//! checked at load and reported as [`Error::Scenario`] naming the offending field
//! (`steps[3].contacts[1]: ...`). A validated [`Scenario`] can be replayed through any backend
//! ([`Scenario::replay`]: each [`Step`] by [`ScenarioStep::apply_step`]) and written back with
//! [`Scenario::to_json`].
//!
//! A grid with a `depth` is 3D: `Scenario::<3>` reads it, `Scenario` (that is `Scenario<2>`)
//! reads the files without one, and [`AnyScenario::from_json`] reads either, choosing by the
//! presence of `grid.depth`.
//!
//! ## Versions
//! - No `"version"`: the grid decides (a `depth` makes the file 3D).
//! - `"version": 1`: the version-1 format, 2D only; a `depth` is an error naming `version`.
//! - `"version": 2`: 2D or 3D (version 2 is version 1 plus the third axis; a 2D file means
//!   the same under either number).
//! - `"version": 3`: version 2 plus a known map (`"map": {"boxes": [...]}`, occupied cells) and
//!   a motion model (`"motion": "measured" | "commanded"`). A file with either key needs no
//!   `version` (it is version 3); one that says version 1 or 2 and has either key is an error.
//! - Any other number is an error naming `version`.
//!
//! [`Scenario::to_json`] writes 2D scenarios as version 1 (exactly as a version-1 writer does)
//! and 3D scenarios as version 2, unless they have a map with obstacles or commanded moves:
//! those are version 3.
//!
//! ```
//! use haptic_core::scenario::{AnyScenario, Scenario};
//!
//! let s = Scenario::<2>::from_json(r#"{
//!     "grid": {"width": 3, "height": 1},
//!     "agent_prior": "uniform",
//!     "objects": ["uniform"],
//!     "sensor": {"radius": 0, "p_detect": 1.0, "p_false": 0.0},
//!     "steps": [{"move": [0, 0], "contacts": [1]}, {"move": [1, 0], "contacts": [null]}]
//! }"#)?;
//! assert_eq!(s.grid().len(), 3);
//! assert_eq!(s.steps().len(), 2);
//!
//! let err = Scenario::<2>::from_json(r#"{"grid": {"width": 3, "height": 1}, "agent_prior": "uniform",
//!     "sensor": {"radius": 0, "p_detect": 1.5, "p_false": 0.0}, "steps": []}"#).unwrap_err();
//! assert!(err.to_string().starts_with("sensor.p_detect"));
//!
//! // A 3D file: cells (x, y, z), moves [dx, dy, dz], six wall readings.
//! let text = r#"{
//!     "version": 2,
//!     "grid": {"width": 5, "height": 4, "depth": 3},
//!     "agent_prior": {"box": [0, 0, 0, 2, 3, 0]},
//!     "objects": ["uniform"],
//!     "sensor": {"radius": 0, "p_detect": 0.95, "p_false": 0.01},
//!     "steps": [
//!         {"move": [1, 0, 0], "contacts": [0]},
//!         {"move": [0, 0, 1], "contacts": [1], "walls": [null, null, false, null, false, true]}
//!     ]
//! }"#;
//! let s3 = Scenario::<3>::from_json(text)?;
//! assert_eq!(s3.grid().dims(), [5, 4, 3]);
//! assert_eq!(s3.steps()[1].motion.delta, [0, 0, 1]);
//! match AnyScenario::from_json(text)? {
//!     AnyScenario::Three(s) => assert_eq!(s, s3),
//!     AnyScenario::Two(_) => unreachable!(),
//! }
//! // The 3D file is not a 2D scenario, and the error says why.
//! let err = Scenario::<2>::from_json(text).unwrap_err();
//! assert!(err.to_string().starts_with("grid.depth"));
//! # Ok::<(), haptic_core::Error>(())
//! ```

use serde::de::{self, DeserializeOwned, Deserializer};
use serde::ser::Serializer;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{Error, Result};
use crate::grid::{Grid, GridMarginal, axis_name, nested_json};
use crate::map::{GridMap, MotionModel};
use crate::replay::ScenarioStep;
use crate::traits::SlamBelief;
use crate::world::{ContactSensor, GridMove, NoiseKernel, Reading, WallReadings};

pub use crate::replay::Step;

/// The newest format version this module reads: version 1 is 2D, version 2 adds 3D, version 3
/// known maps and commanded motion.
pub const FORMAT_VERSION: u32 = 3;

fn scenario_error(path: impl Into<String>, message: impl Into<String>) -> Error {
    Error::Scenario {
        path: path.into(),
        message: message.into(),
    }
}

/// The dimension `D` as a type, so that [`FormatDim`] can say what the format does in it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Dim<const D: usize>;

mod sealed {
    pub trait Sealed {}
    impl Sealed for super::Dim<2> {}
    impl Sealed for super::Dim<3> {}
}

/// The dimensions the scenario format has (2 and 3), with what differs between them.
///
/// Generic code over scenarios carries the bound `Dim<D>: FormatDim<D>`.
pub trait FormatDim<const D: usize>: sealed::Sealed {
    /// A marginal as the format prints it: `Vec<Vec<f64>>` (`[y][x]`) in 2D,
    /// `Vec<Vec<Vec<f64>>>` (`[z][y][x]`) in 3D.
    type Array: Clone + std::fmt::Debug + PartialEq + Serialize + DeserializeOwned;

    /// The version [`Scenario::to_json`] writes: 1 in 2D, 2 in 3D.
    const VERSION: u32;

    /// The marginal as nested arrays, outermost axis first.
    fn array(marginal: &GridMarginal<D>) -> Self::Array;
}

impl FormatDim<2> for Dim<2> {
    type Array = Vec<Vec<f64>>;
    const VERSION: u32 = 1;

    fn array(marginal: &GridMarginal<2>) -> Self::Array {
        marginal.rows()
    }
}

impl FormatDim<3> for Dim<3> {
    type Array = Vec<Vec<Vec<f64>>>;
    const VERSION: u32 = 2;

    fn array(marginal: &GridMarginal<3>) -> Self::Array {
        marginal.layers()
    }
}

/// The raw document, as serde reads and writes it, in either dimension. Use [`Scenario`] for
/// the validated form: the shapes of moves, walls, kernels and priors are checked there, against
/// the grid's dimension.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Optional format version: 1 (2D only) or 2 (2D or 3D) when present.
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
    /// The known map (version 3): boxes of occupied cells.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub map: Option<MapSpec>,
    /// How every step's `move` is read (version 3): measured (the default) or commanded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<MotionModel>,
    /// The steps, each a move then a measurement.
    pub steps: Vec<StepSpec>,
}

/// `{"boxes": [[x0, y0, x1, y1], ...]}` (2D) or `[[x0, y0, z0, x1, y1, z1], ...]` (3D):
/// inclusive boxes of occupied cells.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapSpec {
    /// The boxes, each its low corner's coordinates then its high corner's.
    #[serde(default)]
    pub boxes: Vec<Vec<i64>>,
}

impl ScenarioFile {
    /// Parses a JSON document into the raw form, with the format's field-path errors. Nothing
    /// beyond the JSON types is checked yet: see [`Scenario::from_file`].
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
        Ok(file)
    }

    /// The dimension of the document: 3 when the grid has a `depth`, else 2.
    pub fn dimension(&self) -> usize {
        if self.grid.depth.is_some() { 3 } else { 2 }
    }

    /// Checks the `version` field against the grid and the version-3 keys: 1 (2D only), 2, 3,
    /// or absent.
    fn check_version(&self) -> Result<()> {
        let v3 = if self.map.is_some() {
            Some("map")
        } else if self.motion.is_some() {
            Some("motion")
        } else {
            None
        };
        match (self.version, v3) {
            (Some(v @ (1 | 2)), Some(key)) => {
                return Err(scenario_error(
                    key,
                    format!("`{key}` is a version 3 field, but the file says version {v}"),
                ));
            }
            (Some(3), _) => return Ok(()),
            _ => {}
        }
        match self.version {
            None | Some(2) => Ok(()),
            Some(1) if self.grid.depth.is_some() => Err(scenario_error(
                "version",
                "version 1 is 2D only, but the grid has a depth (3D files are version 2, or carry no version)",
            )),
            Some(1) => Ok(()),
            Some(v) => Err(scenario_error(
                "version",
                format!("unsupported format version {v}, this reader supports 1, 2 and 3"),
            )),
        }
    }
}

/// `{"width": W, "height": H}`, with `"depth": D` for a 3D grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridSpec {
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// Cells along z; present exactly in 3D files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<usize>,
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

/// A prior as written in a file: `"uniform"`, `{"box": [x0, y0, x1, y1]}` (2D) or
/// `{"box": [x0, y0, z0, x1, y1, z1]}` (3D), or nested arrays of weights (`[y][x]` in 2D,
/// `[z][y][x]` in 3D).
#[derive(Clone, Debug, PartialEq)]
pub enum PriorSpec {
    /// Uniform over the grid.
    Uniform,
    /// Uniform over the inclusive box: the low corner's coordinates, then the high corner's.
    Box(Vec<i64>),
    /// Non-negative weights as nested arrays, outermost axis first, normalised on load (the
    /// shape is checked against the grid by [`Scenario::from_file`]).
    Weights(Value),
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
            PriorSpec::Weights(w) => w.serialize(s),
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
                    r#""uniform", {"box": [x0, y0, x1, y1]} (or [x0, y0, z0, x1, y1, z1] in 3D) or nested arrays of weights"#,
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
                let mut corners: Option<Vec<i64>> = None;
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
                let mut items = Vec::new();
                while let Some(item) = seq.next_element::<Value>()? {
                    items.push(item);
                }
                Ok(PriorSpec::Weights(Value::Array(items)))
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

/// One step as written in a file (its shapes are checked by [`Scenario::from_file`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepSpec {
    /// Measured displacement in cells: `[dx, dy]` in 2D, `[dx, dy, dz]` in 3D.
    #[serde(rename = "move")]
    pub displacement: Vec<i64>,
    /// One reading per object; absent means no reading of any object.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contacts: Option<Vec<ReadingValue>>,
    /// Wall readings `[x_min, x_max, y_min, y_max]` (2D: left, right, down, up), then
    /// `z_min, z_max` in 3D.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub walls: Option<Vec<ReadingValue>>,
    /// Optional noise kernel applied after the shift: 3x3 `k[j][i]` in 2D, 3x3x3 `k[l][j][i]`
    /// in 3D.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<Value>,
}

/// A validated scenario on a `D`-dimensional grid: every rule of the format holds.
///
/// `Scenario` alone is the 2D scenario (format version 1); `Scenario<3>` the 3D one (version 2).
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario<const D: usize = 2> {
    grid: Grid<D>,
    agent_prior: GridMarginal<D>,
    object_priors: Vec<GridMarginal<D>>,
    sensor: ContactSensor,
    map: GridMap<D>,
    steps: Vec<Step<D>>,
}

/// `"[a, b, c]"`.
fn bracketed(items: impl IntoIterator<Item = String>) -> String {
    format!("[{}]", items.into_iter().collect::<Vec<_>>().join(", "))
}

/// The corner names of a box, `[x0, y0, x1, y1]` in 2D.
fn box_names(d: usize) -> String {
    bracketed((0..2 * d).map(|i| format!("{}{}", axis_name(i % d), i / d)))
}

/// The names of the wall readings, `[left, right, down, up]` in 2D.
fn wall_names(d: usize) -> String {
    if d == 2 {
        return "[left, right, down, up]".to_owned();
    }
    bracketed((0..2 * d).map(|i| {
        format!(
            "{}_{}",
            axis_name(i / 2),
            if i % 2 == 0 { "min" } else { "max" }
        )
    }))
}

/// The index order of nested arrays, outermost first: `[y][x]` in 2D, `[z][y][x]` in 3D.
fn layout(names: &[&str]) -> String {
    names.iter().rev().map(|n| format!("[{n}]")).collect()
}

/// A short description of a JSON value for error messages.
fn describe(v: &Value) -> String {
    match v {
        Value::Null => "null".to_owned(),
        Value::Bool(b) => b.to_string(),
        Value::Number(n) => n.to_string(),
        Value::String(s) => format!("the string {s:?}"),
        Value::Array(_) => "an array".to_owned(),
        Value::Object(_) => "an object".to_owned(),
    }
}

/// How deep arrays nest along their first elements (`None` when an empty array ends the walk).
fn nesting(v: &Value) -> Option<usize> {
    match v {
        Value::Array(items) => Some(1 + nesting(items.first()?)?),
        _ => Some(0),
    }
}

/// `path[i][j]...` for the indices walked so far.
fn indexed(path: &str, at: &[usize]) -> String {
    let mut p = path.to_owned();
    for i in at {
        p.push_str(&format!("[{i}]"));
    }
    p
}

/// What nested arrays must look like: one `(length, noun)` per level, outermost first, and the
/// check of each number (an error message, or `None` when it is fine).
struct Shape<'a> {
    levels: &'a [(usize, &'a str)],
    leaf: &'a str,
    check: &'a dyn Fn(f64) -> Option<String>,
}

/// Reads nested arrays of `shape` into `out` (innermost fastest), naming the exact element of
/// the first error.
fn read_nested(
    v: &Value,
    shape: &Shape<'_>,
    path: &str,
    at: &mut Vec<usize>,
    out: &mut Vec<f64>,
) -> Result<()> {
    match shape.levels.get(at.len()) {
        None => match v {
            Value::Number(n) => {
                // Every JSON number is representable as an f64 (possibly rounded).
                let x = n.as_f64().unwrap_or(f64::NAN);
                match (shape.check)(x) {
                    None => {
                        out.push(x);
                        Ok(())
                    }
                    Some(msg) => Err(scenario_error(indexed(path, at), msg)),
                }
            }
            other => Err(scenario_error(
                indexed(path, at),
                format!(
                    "expected {} (a number), found {}",
                    shape.leaf,
                    describe(other)
                ),
            )),
        },
        Some(&(n, what)) => {
            let Value::Array(items) = v else {
                return Err(scenario_error(
                    indexed(path, at),
                    format!("expected an array of {n} {what}, found {}", describe(v)),
                ));
            };
            if items.len() != n {
                return Err(scenario_error(
                    indexed(path, at),
                    format!("expected {n} {what}, found {}", items.len()),
                ));
            }
            for (i, item) in items.iter().enumerate() {
                at.push(i);
                read_nested(item, shape, path, at, out)?;
                at.pop();
            }
            Ok(())
        }
    }
}

/// Nested values of `shape`, after checking that they nest as deep as the shape (`what`
/// describes the expected form in the dimension error).
fn nested_values(v: &Value, shape: &Shape<'_>, path: &str, what: &str) -> Result<Vec<f64>> {
    let depth = shape.levels.len();
    match nesting(v) {
        Some(n) if n != depth => {
            let found = if n == 0 {
                describe(v)
            } else {
                format!("arrays nested {n} deep")
            };
            return Err(scenario_error(
                path,
                format!("expected {what} for a {depth}D grid, found {found}"),
            ));
        }
        _ => {}
    }
    let mut out = Vec::new();
    read_nested(v, shape, path, &mut Vec::with_capacity(depth), &mut out)?;
    Ok(out)
}

const PRIOR_LEVELS: [&str; 3] = [
    "weights (the grid's width)",
    "rows (the grid's height)",
    "layers (the grid's depth)",
];

const KERNEL_LEVELS: [&str; 3] = ["weights per kernel row", "kernel rows", "kernel layers"];

const KERNEL_INDICES: [&str; 3] = ["i", "j", "l"];

/// The inclusive box of cells written as `corners` (the low corner's coordinates, then the
/// high corner's): `2 D` of them, ordered, inside the grid; errors name `path`.
fn box_cells<const D: usize>(
    grid: Grid<D>,
    corners: &[i64],
    path: &str,
) -> Result<(crate::Cell<D>, crate::Cell<D>)> {
    if corners.len() != 2 * D {
        return Err(scenario_error(
            path,
            format!(
                "invalid length {}, expected {} corner coordinates {} for a {D}D grid",
                corners.len(),
                2 * D,
                box_names(D)
            ),
        ));
    }
    let written = bracketed(corners.iter().map(i64::to_string));
    let lo: [i64; D] = std::array::from_fn(|k| corners[k]);
    let hi: [i64; D] = std::array::from_fn(|k| corners[D + k]);
    match (grid.checked_cell(lo), grid.checked_cell(hi)) {
        (Some(l), Some(h)) if (0..D).all(|k| l[k] <= h[k]) => Ok((l, h)),
        (Some(_), Some(_)) => {
            let order = (0..D)
                .map(|k| format!("{0}0 <= {0}1", axis_name(k)))
                .collect::<Vec<_>>()
                .join(", ");
            Err(scenario_error(
                path,
                format!("corners must be ordered ({order}), got {written}"),
            ))
        }
        _ => Err(scenario_error(
            path,
            format!("corners {written} must lie inside the {grid}"),
        )),
    }
}

fn prior_from_spec<const D: usize>(
    grid: Grid<D>,
    spec: &PriorSpec,
    path: &str,
) -> Result<GridMarginal<D>> {
    match spec {
        PriorSpec::Uniform => Ok(GridMarginal::uniform(grid)),
        PriorSpec::Box(corners) => {
            let (l, h) = box_cells(grid, corners, &format!("{path}.box"))?;
            GridMarginal::uniform_box(grid, l, h)
        }
        PriorSpec::Weights(v) => {
            let levels: Vec<(usize, &str)> = (0..D)
                .rev()
                .map(|k| (grid.extent(k), PRIOR_LEVELS[k]))
                .collect();
            let check = |x: f64| {
                (!(x.is_finite() && x >= 0.0))
                    .then(|| format!("weights must be non-negative, got {x}"))
            };
            let shape = Shape {
                levels: &levels,
                leaf: "a weight",
                check: &check,
            };
            let axes: Vec<&str> = (0..D).map(axis_name).collect();
            let what = format!("weights nested {D} deep ({})", layout(&axes));
            let w = nested_values(v, &shape, path, &what)?;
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

/// The map of a file: every box of the right length, its corners ordered and inside the grid.
fn map_from_spec<const D: usize>(grid: Grid<D>, spec: &MapSpec) -> Result<GridMap<D>> {
    let boxes = spec
        .boxes
        .iter()
        .enumerate()
        .map(|(i, corners)| box_cells(grid, corners, &format!("map.boxes[{i}]")))
        .collect::<Result<Vec<_>>>()?;
    GridMap::from_boxes(grid, &boxes)
}

/// A map as the format writes it: its boxes, or (when they do not hold every occupied cell, as
/// for a map built from an occupancy array) one box per occupied cell.
fn map_spec<const D: usize>(map: &GridMap<D>) -> MapSpec {
    let corners = |lo: crate::Cell<D>, hi: crate::Cell<D>| {
        lo.0.iter().chain(&hi.0).map(|&c| c as i64).collect()
    };
    let boxes_say_all = GridMap::from_boxes(map.grid(), map.boxes())
        .is_ok_and(|b| b.occupied_runs() == map.occupied_runs());
    let boxes = if !boxes_say_all {
        let grid = map.grid();
        map.occupied_runs()
            .iter()
            .flat_map(|r| r.clone())
            .map(|i| {
                let c = grid.cell_inside(i);
                corners(c, c)
            })
            .collect()
    } else {
        map.boxes()
            .iter()
            .map(|&(lo, hi)| corners(lo, hi))
            .collect()
    };
    MapSpec { boxes }
}

fn kernel_from_spec<const D: usize>(v: &Value, path: &str) -> Result<NoiseKernel<D>> {
    let levels: Vec<(usize, &str)> = (0..D).rev().map(|k| (3, KERNEL_LEVELS[k])).collect();
    let shape = Shape {
        levels: &levels,
        leaf: "a kernel weight",
        check: &|_| None,
    };
    let size = vec!["3"; D].join("x");
    let what = format!("a {size} kernel k{}", layout(&KERNEL_INDICES[..D]));
    let w = nested_values(v, &shape, path, &what)?;
    NoiseKernel::from_weights(&w).map_err(|e| {
        let msg = match e {
            Error::InvalidProbability { value, .. } => {
                format!("kernel weights must lie in [0, 1], got {value}")
            }
            Error::InvalidParameter { reason, .. } => format!("kernel {reason}"),
            other => other.to_string(),
        };
        scenario_error(path, msg)
    })
}

fn readings(values: &[ReadingValue]) -> Vec<Option<bool>> {
    values.iter().map(|v| v.0).collect()
}

impl<const D: usize> Scenario<D>
where
    Dim<D>: FormatDim<D>,
{
    /// Parses and validates a JSON document of dimension `D`: a file whose grid has a `depth`
    /// is 3D, one without is 2D, and the other dimension is an error naming `grid`. Use
    /// [`AnyScenario::from_json`] to accept either.
    pub fn from_json(text: &str) -> Result<Self> {
        Self::from_file(&ScenarioFile::from_json(text)?)
    }

    /// Validates a parsed document of dimension `D`.
    pub fn from_file(file: &ScenarioFile) -> Result<Self> {
        file.check_version()?;
        match (D, file.grid.depth) {
            (2, Some(_)) => {
                return Err(scenario_error(
                    "grid.depth",
                    "the grid has a depth, so the scenario is 3D; it cannot be read as a 2D scenario",
                ));
            }
            (3, None) => {
                return Err(scenario_error(
                    "grid",
                    "missing field `depth`: the scenario is 2D, it cannot be read as a 3D scenario",
                ));
            }
            _ => {}
        }
        let spec = file.grid;
        let all = [spec.width, spec.height, spec.depth.unwrap_or(1)];
        let grid = Grid::<D>::from_dims(std::array::from_fn(|k| all[k])).map_err(|e| match e {
            Error::InvalidParameter { reason, .. } => scenario_error("grid", reason),
            other => other,
        })?;
        let map = match &file.map {
            Some(spec) => map_from_spec(grid, spec)?,
            None => GridMap::empty(grid),
        };
        let model = file.motion.unwrap_or_default();
        let on_map = |p: GridMarginal<D>, path: &str| {
            map.restrict(&p).map_err(|_| {
                scenario_error(path, "the prior has no mass on a free cell of the map")
            })
        };
        let agent_prior = on_map(
            prior_from_spec(grid, &file.agent_prior, "agent_prior")?,
            "agent_prior",
        )?;
        let object_priors = file
            .objects
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let path = format!("objects[{i}]");
                on_map(prior_from_spec(grid, p, &path)?, &path)
            })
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
            let walls = match &st.walls {
                None => WallReadings::NONE,
                Some(w) => WallReadings::from_flat(&readings(w)).map_err(|_| {
                    scenario_error(
                        format!("steps[{k}].walls"),
                        format!(
                            "invalid length {}, expected {} readings {} for a {D}D grid",
                            w.len(),
                            2 * D,
                            wall_names(D)
                        ),
                    )
                })?,
            };
            let noise = st
                .noise
                .as_ref()
                .map(|v| kernel_from_spec::<D>(v, &format!("steps[{k}].noise")))
                .transpose()?;
            let delta: [i64; D] = st.displacement.as_slice().try_into().map_err(|_| {
                let names = bracketed((0..D).map(|a| format!("d{}", axis_name(a))));
                scenario_error(
                    format!("steps[{k}].move"),
                    format!(
                        "invalid length {}, expected {D} displacements {names} for a {D}D grid",
                        st.displacement.len()
                    ),
                )
            })?;
            steps.push(Step {
                motion: GridMove {
                    delta,
                    noise,
                    model,
                },
                reading: Reading { contacts, walls },
            });
        }
        Ok(Scenario {
            grid,
            agent_prior,
            object_priors,
            sensor,
            map,
            steps,
        })
    }

    /// The raw document for this scenario (priors written as nested weights): version 1 in 2D
    /// and 2 in 3D, or 3 with a map that has obstacles or commanded moves (the map written as
    /// its boxes, or one box per occupied cell for a map built from an occupancy array).
    pub fn to_file(&self) -> ScenarioFile {
        let weights = |m: &GridMarginal<D>| PriorSpec::Weights(m.to_json());
        let rv = |v: &Option<bool>| ReadingValue(*v);
        let commanded = self.motion_model() == MotionModel::Commanded;
        let v3 = commanded || !self.map.is_empty();
        ScenarioFile {
            version: Some(if v3 {
                3
            } else {
                <Dim<D> as FormatDim<D>>::VERSION
            }),
            map: (!self.map.is_empty()).then(|| map_spec(&self.map)),
            motion: commanded.then_some(MotionModel::Commanded),
            grid: GridSpec {
                width: self.grid.width(),
                height: self.grid.height(),
                depth: (D == 3).then(|| self.grid.depth()),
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
                    displacement: s.motion.delta.to_vec(),
                    contacts: Some(s.reading.contacts.iter().map(rv).collect()),
                    walls: (!s.reading.walls.is_empty())
                        .then(|| s.reading.walls.to_flat().iter().map(rv).collect()),
                    noise: s.motion.noise.map(|k| nested_json(k.weights(), &[3; D])),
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

impl<const D: usize> Scenario<D> {
    /// The same scenario in a known map (version 3): the priors restricted to the map's free
    /// cells and renormalised. A map of another grid is [`Error::GridMismatch`]; a prior with
    /// no mass on a free cell is [`Error::InvalidParameter`].
    pub fn with_map(mut self, map: GridMap<D>) -> Result<Self> {
        self.grid.ensure_same(&map.grid())?;
        self.agent_prior = map.restrict(&self.agent_prior)?;
        for p in &mut self.object_priors {
            *p = map.restrict(p)?;
        }
        self.map = map;
        Ok(self)
    }

    /// The known map (empty for a version 1 or 2 file).
    pub fn map(&self) -> &GridMap<D> {
        &self.map
    }

    /// The motion model of the steps (measured for a scenario without steps).
    pub fn motion_model(&self) -> MotionModel {
        self.steps
            .first()
            .map_or(MotionModel::Measured, |s| s.motion.model)
    }

    /// Builds a scenario from parts, checking that the priors lie on `grid`, that every
    /// step has one contact entry per object, and that the steps share one motion model (the
    /// format has one per file).
    pub fn new(
        grid: Grid<D>,
        agent_prior: GridMarginal<D>,
        object_priors: Vec<GridMarginal<D>>,
        sensor: ContactSensor,
        steps: Vec<Step<D>>,
    ) -> Result<Self> {
        grid.ensure_same(&agent_prior.grid())?;
        for p in &object_priors {
            grid.ensure_same(&p.grid())?;
        }
        for s in &steps {
            s.reading.ensure_objects(object_priors.len())?;
        }
        if let Some(first) = steps.first()
            && steps.iter().any(|s| s.motion.model != first.motion.model)
        {
            return Err(Error::InvalidParameter {
                name: "steps",
                reason: "the steps of a scenario share one motion model".into(),
            });
        }
        Ok(Scenario {
            grid,
            agent_prior,
            object_priors,
            sensor,
            map: GridMap::empty(grid),
            steps,
        })
    }

    /// The grid.
    pub fn grid(&self) -> Grid<D> {
        self.grid
    }

    /// The agent's prior.
    pub fn agent_prior(&self) -> &GridMarginal<D> {
        &self.agent_prior
    }

    /// One prior per object.
    pub fn object_priors(&self) -> &[GridMarginal<D>] {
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
    pub fn steps(&self) -> &[Step<D>] {
        &self.steps
    }

    /// Whether every move is deterministic (no noise kernel off the centre).
    pub fn is_deterministic(&self) -> bool {
        self.steps.iter().all(|s| s.motion.is_deterministic())
    }
}

/// A validated scenario of either dimension, as [`AnyScenario::from_json`] reads it.
#[derive(Clone, Debug, PartialEq)]
pub enum AnyScenario {
    /// A 2D scenario (no `grid.depth`).
    Two(Scenario<2>),
    /// A 3D scenario (`grid.depth` present).
    Three(Scenario<3>),
}

impl AnyScenario {
    /// Parses and validates a JSON document of either dimension: 3D when the grid has a
    /// `depth`, 2D otherwise.
    pub fn from_json(text: &str) -> Result<Self> {
        Self::from_file(&ScenarioFile::from_json(text)?)
    }

    /// Validates a parsed document of either dimension.
    pub fn from_file(file: &ScenarioFile) -> Result<Self> {
        if file.dimension() == 3 {
            Scenario::<3>::from_file(file).map(AnyScenario::Three)
        } else {
            Scenario::<2>::from_file(file).map(AnyScenario::Two)
        }
    }

    /// The grid's dimension, 2 or 3.
    pub fn dimension(&self) -> usize {
        match self {
            AnyScenario::Two(_) => 2,
            AnyScenario::Three(_) => 3,
        }
    }

    /// Number of objects.
    pub fn num_objects(&self) -> usize {
        match self {
            AnyScenario::Two(s) => s.num_objects(),
            AnyScenario::Three(s) => s.num_objects(),
        }
    }

    /// The scenario as a JSON document of the format (version 1 in 2D, 2 in 3D).
    pub fn to_json(&self) -> String {
        match self {
            AnyScenario::Two(s) => s.to_json(),
            AnyScenario::Three(s) => s.to_json(),
        }
    }
}

impl From<Scenario<2>> for AnyScenario {
    fn from(s: Scenario<2>) -> Self {
        AnyScenario::Two(s)
    }
}

impl From<Scenario<3>> for AnyScenario {
    fn from(s: Scenario<3>) -> Self {
        AnyScenario::Three(s)
    }
}

/// The filtered marginals and log evidence at one point of a replay, as the format prints them:
/// nested arrays `[y][x]` in 2D, `[z][y][x]` in 3D (see [`FormatDim::Array`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Snapshot<const D: usize = 2>
where
    Dim<D>: FormatDim<D>,
{
    /// The agent marginal.
    pub agent: <Dim<D> as FormatDim<D>>::Array,
    /// One marginal per object.
    pub objects: Vec<<Dim<D> as FormatDim<D>>::Array>,
    /// Natural log of the evidence so far.
    pub log_evidence: f64,
}

impl<const D: usize> Snapshot<D>
where
    Dim<D>: FormatDim<D>,
{
    /// Reads the marginals and evidence of a belief.
    pub fn of<B: SlamBelief<D> + ?Sized>(belief: &B) -> Result<Self> {
        Ok(Snapshot {
            agent: <Dim<D>>::array(&belief.agent_marginal()),
            objects: belief
                .object_marginals()?
                .iter()
                .map(<Dim<D>>::array)
                .collect(),
            log_evidence: belief.log_evidence(),
        })
    }
}

/// The output of `haptic replay`: the final snapshot, and with `--every-step` one per step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayOutput<const D: usize = 2>
where
    Dim<D>: FormatDim<D>,
{
    /// The final snapshot.
    #[serde(flatten)]
    pub last: Snapshot<D>,
    /// One snapshot per step, when asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steps: Option<Vec<Snapshot<D>>>,
}

impl<const D: usize> Scenario<D> {
    /// Drives `filter` through every step ([`ScenarioStep::apply_step`] with the scenario's
    /// sensor), calling `on_step(k, filter)` after step `k`. An error is reported as
    /// [`Error::AtStep`] with the filter left as it was after the last good update.
    pub fn run<F>(&self, filter: &mut F, on_step: impl FnMut(usize, &F) -> Result<()>) -> Result<()>
    where
        F: ScenarioStep<D> + ?Sized,
    {
        let sensor = self.sensor;
        self.drive(filter, |f, st| f.apply_step(st, sensor), on_step)
    }

    /// Applies `step` to every step in turn, then `on_step(k, filter)`; errors of `step` are
    /// reported as [`Error::AtStep`].
    fn drive<F: ?Sized>(
        &self,
        filter: &mut F,
        mut step: impl FnMut(&mut F, &Step<D>) -> Result<()>,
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

impl<const D: usize> Scenario<D>
where
    Dim<D>: FormatDim<D>,
{
    /// Replays the scenario through `filter` (any backend: see [`ScenarioStep`]) and collects
    /// the format's output: the final snapshot, and with `every_step` one after each step.
    /// Errors as [`Scenario::run`].
    pub fn replay<F>(&self, filter: &mut F, every_step: bool) -> Result<ReplayOutput<D>>
    where
        F: ScenarioStep<D> + SlamBelief<D> + ?Sized,
    {
        let sensor = self.sensor;
        self.replay_with(filter, every_step, |f, st| f.apply_step(st, sensor))
    }

    /// [`Scenario::replay`] with a step of the caller's own: `step` applies one [`Step`] to
    /// `filter` (a pose filter moving in its body frame, say, which is not a
    /// [`ScenarioStep`]). Errors are reported as [`Error::AtStep`].
    pub fn replay_with<F: SlamBelief<D> + ?Sized>(
        &self,
        filter: &mut F,
        every_step: bool,
        step: impl FnMut(&mut F, &Step<D>) -> Result<()>,
    ) -> Result<ReplayOutput<D>> {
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
}

/// Replay through a filter written for these tests. The rules of the format itself are tested
/// once, in the workspace's `tests/scenario_format.rs`.
#[cfg(test)]
mod tests;
