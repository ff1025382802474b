//! Checkpoints: a filter's state saved as JSON and restored bit for bit.
//!
//! Every backend's filter implements `serde::Serialize` and `serde::Deserialize` (behind the
//! backend crate's `serde` feature): the saved state holds what the filter needs to continue
//! exactly as it would have (beliefs, weights, memories, scales, evidence, random state), and
//! no scratch buffers, which are rebuilt on load. [`to_json`] and [`from_json`] save and load
//! any of them with this crate's [`Error`]:
//!
//! ```
//! use haptic_core::{Grid2, checkpoint};
//!
//! let grid = Grid2::new(4, 3)?;
//! let json = checkpoint::to_json(&grid)?;
//! assert_eq!(json, r#"{"width":4,"height":3}"#);
//! assert_eq!(checkpoint::from_json::<Grid2>(&json)?, grid);
//! // Malformed or invalid states are errors, never panics.
//! assert!(checkpoint::from_json::<Grid2>(r#"{"width":0,"height":3}"#).is_err());
//! # Ok::<(), haptic_core::Error>(())
//! ```
//!
//! A saved state is an object whose first fields are `kind` (which filter, e.g.
//! `"histogram"`) and `version` ([`FORMAT_VERSION`]); unknown fields are rejected. Loading
//! validates every field (lengths against the grid, finite and non-negative values where the
//! filter requires them, configurations through the constructors' own checks) and either
//! returns a complete filter or an error.
//!
//! JSON has no NaN or infinity: floating-point values that may legitimately be infinite
//! (log weights of impossible hypotheses) are written through [`float`] and [`floats`], as
//! numbers when finite and as the strings `"inf"`, `"-inf"` or `"NaN"` otherwise. Finite
//! values are written with enough digits to be read back bit for bit.

use serde::de::{DeserializeOwned, Deserializer, Error as _, Visitor};
use serde::ser::Serializer;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::geometry::{GridFrame, Point, Vector};
use crate::grid::Grid;
use crate::world::ContactSensor;

/// The version of the checkpoint format written by this release; loading refuses any other.
pub const FORMAT_VERSION: u32 = 1;

/// Serialises a filter's state (or any serialisable value) as one line of JSON.
pub fn to_json<T: Serialize + ?Sized>(value: &T) -> Result<String> {
    serde_json::to_string(value).map_err(|e| invalid("checkpoint", e.to_string()))
}

/// Restores a filter's state from JSON written by [`to_json`]; a malformed, truncated or
/// invalid state is [`Error::InvalidState`], and nothing is restored.
pub fn from_json<T: DeserializeOwned>(json: &str) -> Result<T> {
    serde_json::from_str(json).map_err(|e| {
        // A validation error arrives as serde's message: keep its text, not its prefix twice.
        let message = e.to_string();
        let reason = message.strip_prefix(STATE_PREFIX).unwrap_or(&message);
        invalid("checkpoint", reason)
    })
}

/// How [`Error::InvalidState`] messages begin.
const STATE_PREFIX: &str = "invalid saved state: ";

/// The error [`Error::InvalidState`] for `what`.
pub fn invalid(what: impl Into<String>, reason: impl Into<String>) -> Error {
    Error::InvalidState {
        what: what.into(),
        reason: reason.into(),
    }
}

/// Checks the `kind` and `version` fields of a saved state.
pub fn check_header(expected: &str, kind: &str, version: u32) -> Result<()> {
    if kind != expected {
        return Err(invalid(
            "kind",
            format!("the state is of a {kind:?} filter, not {expected:?}"),
        ));
    }
    if version != FORMAT_VERSION {
        return Err(invalid(
            "version",
            format!(
                "format version {version} is not supported (this release reads {FORMAT_VERSION})"
            ),
        ));
    }
    Ok(())
}

/// Checks that `what` has `expected` entries.
pub fn check_len(what: &str, found: usize, expected: usize) -> Result<()> {
    if found == expected {
        Ok(())
    } else {
        Err(invalid(
            what,
            format!("expected {expected} entries, found {found}"),
        ))
    }
}

/// Checks that a value is finite.
pub fn check_finite(what: &str, value: f64) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(invalid(what, format!("must be finite, got {value}")))
    }
}

/// Checks that a value is finite and positive.
pub fn check_positive(what: &str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(invalid(
            what,
            format!("must be finite and positive, got {value}"),
        ))
    }
}

/// Checks that every value is finite and non-negative, and that there are `expected` of them.
pub fn check_non_negative(what: &str, values: &[f64], expected: usize) -> Result<()> {
    check_len(what, values.len(), expected)?;
    match values.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
        None => Ok(()),
        Some(i) => Err(invalid(
            what,
            format!(
                "entry {i} is {}: values must be finite and non-negative",
                values[i]
            ),
        )),
    }
}

/// Checks a normalised mass: `expected` finite non-negative values summing to one (to
/// within `1e-6`).
pub fn check_mass(what: &str, values: &[f64], expected: usize) -> Result<()> {
    check_non_negative(what, values, expected)?;
    let total: f64 = values.iter().sum();
    if (total - 1.0).abs() <= 1e-6 {
        Ok(())
    } else {
        Err(invalid(what, format!("sums to {total}, not 1")))
    }
}

/// Serde for one `f64` that may be infinite or NaN: a number when finite, else the string
/// `"inf"`, `"-inf"` or `"NaN"`. Use with `#[serde(with = "haptic_core::checkpoint::float")]`.
pub mod float {
    use super::*;

    /// Writes `value`.
    pub fn serialize<S: Serializer>(value: &f64, s: S) -> std::result::Result<S::Ok, S::Error> {
        if value.is_finite() {
            s.serialize_f64(*value)
        } else if value.is_nan() {
            s.serialize_str("NaN")
        } else if *value > 0.0 {
            s.serialize_str("inf")
        } else {
            s.serialize_str("-inf")
        }
    }

    /// Reads a value written by [`serialize`].
    pub fn deserialize<'de, De: Deserializer<'de>>(d: De) -> std::result::Result<f64, De::Error> {
        d.deserialize_any(FloatVisitor)
    }
}

/// Serde for a `Vec<f64>` whose values may be infinite or NaN, each written as by [`float`].
/// Use with `#[serde(with = "haptic_core::checkpoint::floats")]`.
pub mod floats {
    use super::*;

    /// Writes `values` (a `Vec<f64>`, a slice, a `Cow<[f64]>`).
    pub fn serialize<S: Serializer, V: AsRef<[f64]> + ?Sized>(
        values: &V,
        s: S,
    ) -> std::result::Result<S::Ok, S::Error> {
        s.collect_seq(values.as_ref().iter().map(|&v| Float(v)))
    }

    /// Reads values written by [`serialize`] (into a `Vec<f64>` or a `Cow<[f64]>`).
    pub fn deserialize<'de, De: Deserializer<'de>, V: From<Vec<f64>>>(
        d: De,
    ) -> std::result::Result<V, De::Error> {
        let v = Vec::<Float>::deserialize(d)?;
        Ok(V::from(v.into_iter().map(|f| f.0).collect::<Vec<f64>>()))
    }
}

/// One `f64` written as by [`float`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Float(pub f64);

impl Serialize for Float {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        float::serialize(&self.0, s)
    }
}

impl<'de> Deserialize<'de> for Float {
    fn deserialize<De: Deserializer<'de>>(d: De) -> std::result::Result<Self, De::Error> {
        float::deserialize(d).map(Float)
    }
}

struct FloatVisitor;

impl Visitor<'_> for FloatVisitor {
    type Value = f64;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a number, \"inf\", \"-inf\" or \"NaN\"")
    }

    fn visit_f64<E: serde::de::Error>(self, v: f64) -> std::result::Result<f64, E> {
        Ok(v)
    }

    fn visit_u64<E: serde::de::Error>(self, v: u64) -> std::result::Result<f64, E> {
        let f = v as f64;
        if f as u64 == v {
            Ok(f)
        } else {
            Err(E::custom(format!("{v} is not exactly a float")))
        }
    }

    fn visit_i64<E: serde::de::Error>(self, v: i64) -> std::result::Result<f64, E> {
        let f = v as f64;
        if f as i64 == v {
            Ok(f)
        } else {
            Err(E::custom(format!("{v} is not exactly a float")))
        }
    }

    fn visit_str<E: serde::de::Error>(self, v: &str) -> std::result::Result<f64, E> {
        match v {
            "inf" => Ok(f64::INFINITY),
            "-inf" => Ok(f64::NEG_INFINITY),
            "NaN" => Ok(f64::NAN),
            _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
        }
    }
}

/// A grid reads back from its serialised form `{"width": .., "height": .., "depth": ..}` (as
/// many extents as it has dimensions), validated by [`Grid::from_dims`].
impl<'de, const D: usize> Deserialize<'de> for Grid<D> {
    fn deserialize<De: Deserializer<'de>>(d: De) -> std::result::Result<Self, De::Error> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Dims {
            width: usize,
            height: Option<usize>,
            depth: Option<usize>,
        }
        let dims = Dims::deserialize(d)?;
        let all: Vec<usize> = match (dims.height, dims.depth) {
            (None, None) => vec![dims.width],
            (Some(h), None) => vec![dims.width, h],
            (Some(h), Some(z)) => vec![dims.width, h, z],
            (None, Some(_)) => return Err(De::Error::custom("a grid with a depth needs a height")),
        };
        let found = all.len();
        let dims: [usize; D] = all.try_into().map_err(|_| {
            De::Error::custom(format!(
                "a {found}-dimensional grid where {D} dimensions are needed"
            ))
        })?;
        Grid::from_dims(dims).map_err(De::Error::custom)
    }
}

/// `{"radius": .., "p_detect": .., "p_false": ..}`, as in the scenario format.
impl Serialize for ContactSensor {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        SensorState {
            radius: self.radius(),
            p_detect: self.p_detect(),
            p_false: self.p_false(),
        }
        .serialize(s)
    }
}

/// Validated by [`ContactSensor::new`].
impl<'de> Deserialize<'de> for ContactSensor {
    fn deserialize<De: Deserializer<'de>>(d: De) -> std::result::Result<Self, De::Error> {
        let s = SensorState::deserialize(d)?;
        ContactSensor::new(s.radius, s.p_detect, s.p_false).map_err(De::Error::custom)
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SensorState {
    radius: usize,
    #[serde(with = "float")]
    p_detect: f64,
    #[serde(with = "float")]
    p_false: f64,
}

/// `{"grid": .., "cell_size": .., "origin": [..]}`.
impl<const D: usize> Serialize for GridFrame<D> {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        FrameState {
            grid: self.grid(),
            cell_size: self.cell_size(),
            origin: self.origin().coords.iter().copied().collect(),
        }
        .serialize(s)
    }
}

/// Validated by [`GridFrame::new`].
impl<'de, const D: usize> Deserialize<'de> for GridFrame<D> {
    fn deserialize<De: Deserializer<'de>>(d: De) -> std::result::Result<Self, De::Error> {
        let s = FrameState::<D>::deserialize(d)?;
        if s.origin.len() != D {
            return Err(De::Error::custom(format!(
                "the origin has {} coordinates, not {D}",
                s.origin.len()
            )));
        }
        let origin = Point::<D>::from(Vector::<D>::from_fn(|k, _| s.origin[k]));
        GridFrame::new(s.grid, s.cell_size, origin).map_err(De::Error::custom)
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FrameState<const D: usize> {
    grid: Grid<D>,
    #[serde(with = "float")]
    cell_size: f64,
    #[serde(with = "floats")]
    origin: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Grid2, Grid3};

    #[test]
    fn floats_round_trip_bit_for_bit() {
        let values = vec![
            0.1,
            -0.0,
            0.0,
            f64::MIN_POSITIVE,
            5e-324,
            f64::MAX,
            -1e300,
            1.0 / 3.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        #[derive(Serialize, Deserialize)]
        struct V(#[serde(with = "floats")] Vec<f64>);
        let json = to_json(&V(values.clone())).unwrap();
        let back: V = from_json(&json).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back.0), bits(&values));
        let nan: V = from_json(r#"["NaN", 1, -2]"#).unwrap();
        assert!(nan.0[0].is_nan() && nan.0[1] == 1.0 && nan.0[2] == -2.0);
        assert!(from_json::<V>(r#"["infinity"]"#).is_err());
        assert!(from_json::<V>(r#"[null]"#).is_err());
    }

    #[test]
    fn grids_sensors_and_frames_round_trip_and_validate() {
        let g = Grid3::new(2, 3, 4).unwrap();
        assert_eq!(from_json::<Grid3>(&to_json(&g).unwrap()).unwrap(), g);
        assert!(from_json::<Grid2>(&to_json(&g).unwrap()).is_err());
        assert!(from_json::<Grid2>(r#"{"width": 2, "height": 2, "colour": 1}"#).is_err());
        let s = ContactSensor::new(2, 0.9, 1.0 / 3.0).unwrap();
        assert_eq!(
            from_json::<ContactSensor>(&to_json(&s).unwrap()).unwrap(),
            s
        );
        let bad = r#"{"radius": 0, "p_detect": 1.5, "p_false": 0}"#;
        assert!(matches!(
            from_json::<ContactSensor>(bad),
            Err(Error::InvalidState { .. })
        ));
        let f = GridFrame::new(
            Grid2::new(3, 2).unwrap(),
            0.1,
            crate::Point2::new(-0.3, 0.7),
        )
        .unwrap();
        assert_eq!(from_json::<GridFrame>(&to_json(&f).unwrap()).unwrap(), f);
        assert!(
            from_json::<GridFrame>(
                r#"{"grid": {"width": 1, "height": 1}, "cell_size": "inf", "origin": [0, 0]}"#
            )
            .is_err()
        );
        assert!(
            from_json::<GridFrame>(
                r#"{"grid": {"width": 1, "height": 1}, "cell_size": 1, "origin": [0]}"#
            )
            .is_err()
        );
    }
}
