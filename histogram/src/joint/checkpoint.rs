//! Saving and restoring a [`JointHistogram`]: its grid, sensor, number of objects, joint table
//! and log evidence. The footprints, factor buffers and scratch are rebuilt on load.

use std::borrow::Cow;

use haptic_core::checkpoint::{
    self, check_finite, check_header, check_mass, float, floats, invalid,
};
use haptic_core::{ContactSensor, Grid, GridMarginal, Result};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::JointHistogram;

const KIND: &str = "joint_histogram";

/// The most objects a saved joint on a one-cell grid may have.
const MAX_OBJECTS_ON_ONE_CELL: usize = 1 << 12;

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct State<'a, const D: usize> {
    kind: Cow<'a, str>,
    version: u32,
    grid: Grid<D>,
    sensor: ContactSensor,
    objects: usize,
    #[serde(with = "floats")]
    table: Cow<'a, [f64]>,
    #[serde(with = "float")]
    log_evidence: f64,
    /// The known map, when it has obstacles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    map: Option<haptic_core::GridMap<D>>,
}

impl<const D: usize> JointHistogram<D> {
    fn from_state(s: State<'_, D>) -> Result<Self> {
        check_header(KIND, &s.kind, s.version)?;
        let n = s.grid.len();
        // The table size, counted only as far as the table saved (a corrupt object count could
        // otherwise be any number); a one-cell grid has a one-entry table for any count, so
        // the count itself is bounded there.
        if n == 1 && s.objects > MAX_OBJECTS_ON_ONE_CELL {
            return Err(invalid(
                "objects",
                format!("{} objects on a one-cell grid", s.objects),
            ));
        }
        let mut cells: u128 = 1;
        for _ in 0..=s.objects {
            cells = cells.saturating_mul(n as u128);
            if cells > s.table.len() as u128 {
                break;
            }
        }
        if cells != s.table.len() as u128 {
            // Checked before the (possibly huge) expected size is used as a length.
            return Err(invalid(
                "table",
                format!(
                    "{} objects on a {} need {} entries, found {}",
                    s.objects,
                    s.grid,
                    Self::required_cells(n, s.objects.min(64)),
                    s.table.len()
                ),
            ));
        }
        check_mass("table", &s.table, s.table.len())?;
        check_finite("log_evidence", s.log_evidence)?;
        let u = GridMarginal::uniform(s.grid);
        let objects = haptic_core::try_filled(s.objects, u.clone(), "the object priors")?;
        let mut f = Self::with_cell_budget(u, objects, s.sensor, cells as u64)?;
        if let Some(map) = s.map {
            s.grid.ensure_same(&map.grid())?;
            f.map = map;
        }
        f.table = s.table.into_owned();
        f.log_evidence = s.log_evidence;
        Ok(f)
    }
}

/// The filter's state: `kind` (`"joint_histogram"`), `version`, `grid`, `sensor`, `objects`
/// (how many), `table` (the joint, as [`JointHistogram::table`]) and `log_evidence`.
impl<const D: usize> Serialize for JointHistogram<D> {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        State {
            kind: Cow::Borrowed(KIND),
            version: checkpoint::FORMAT_VERSION,
            grid: self.grid,
            sensor: self.sensor,
            objects: self.num_objects,
            table: Cow::Borrowed(&self.table),
            log_evidence: self.log_evidence,
            map: (!self.map.is_empty()).then(|| self.map.clone()),
        }
        .serialize(s)
    }
}

/// Restores a state written by `Serialize`, validating it (a normalised table of `N^(M + 1)`
/// entries, a finite log evidence, a valid grid and sensor).
impl<'de, const D: usize> Deserialize<'de> for JointHistogram<D> {
    fn deserialize<De: Deserializer<'de>>(d: De) -> std::result::Result<Self, De::Error> {
        let s = State::<D>::deserialize(d)?;
        Self::from_state(s).map_err(serde::de::Error::custom)
    }
}
