//! Saving and restoring a [`HistogramFilter`]: its grid, sensor, mass, log evidence and map. The
//! scratch buffers and wall factors are rebuilt on load.

use std::borrow::Cow;

use haptic_core::checkpoint::{self, check_finite, check_header, check_mass, float, floats};
use haptic_core::{ContactSensor, Grid, GridMap, GridMarginal, Result};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::HistogramFilter;

const KIND: &str = "histogram";

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct State<'a, const D: usize> {
    kind: Cow<'a, str>,
    version: u32,
    grid: Grid<D>,
    sensor: ContactSensor,
    #[serde(with = "floats")]
    mass: Cow<'a, [f64]>,
    #[serde(with = "float")]
    log_evidence: f64,
    /// The known map, when it has obstacles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    map: Option<GridMap<D>>,
}

impl<const D: usize> HistogramFilter<D> {
    fn from_state(s: State<'_, D>) -> Result<Self> {
        check_header(KIND, &s.kind, s.version)?;
        check_mass("mass", &s.mass, s.grid.len())?;
        check_finite("log_evidence", s.log_evidence)?;
        let mut f = HistogramFilter::new(GridMarginal::uniform(s.grid), s.sensor)?;
        if let Some(map) = s.map {
            s.grid.ensure_same(&map.grid())?;
            f.map = map;
        }
        f.mass = s.mass.into_owned();
        f.log_evidence = s.log_evidence;
        Ok(f)
    }
}

/// The filter's state: `kind` (`"histogram"`), `version`, `grid`, `sensor`, `mass` (one value
/// per cell, x fastest) and `log_evidence`.
impl<const D: usize> Serialize for HistogramFilter<D> {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        State {
            kind: Cow::Borrowed(KIND),
            version: checkpoint::FORMAT_VERSION,
            grid: self.grid,
            sensor: self.sensor,
            mass: Cow::Borrowed(&self.mass),
            log_evidence: self.log_evidence,
            map: (!self.map.is_empty()).then(|| self.map.clone()),
        }
        .serialize(s)
    }
}

/// Restores a state written by `Serialize`, validating it (a normalised mass of one value per
/// cell, a finite log evidence, a valid grid and sensor).
impl<'de, const D: usize> Deserialize<'de> for HistogramFilter<D> {
    fn deserialize<De: Deserializer<'de>>(d: De) -> std::result::Result<Self, De::Error> {
        let s = State::<D>::deserialize(d)?;
        Self::from_state(s).map_err(serde::de::Error::custom)
    }
}
