//! Saving and restoring a [`PointMassFilter`]: its frame, configuration, mass, log evidence
//! and map (a checkpoint without a map loads with the empty map). The scratch buffers, FFT plans and kernel buffers are rebuilt on load.

use std::borrow::Cow;

use haptic_core::checkpoint::{self, check_finite, check_header, check_mass, float, floats};
use haptic_core::map::GridMap;
use haptic_core::{GridFrame, GridMarginal, Result};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::{Boundary, PmfConfig, PointMassFilter};

const KIND: &str = "point_mass";

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct State<'a, const D: usize> {
    kind: Cow<'a, str>,
    version: u32,
    frame: GridFrame<D>,
    config: ConfigState,
    #[serde(with = "floats")]
    mass: Cow<'a, [f64]>,
    #[serde(with = "float")]
    log_evidence: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    map: Option<GridMap<D>>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigState {
    #[serde(with = "float")]
    sigma0: f64,
    #[serde(with = "float")]
    k: f64,
    #[serde(with = "float")]
    truncate: f64,
    boundary: BoundaryState,
    fft_taps: usize,
    prune_below: Option<checkpoint::Float>,
}

#[derive(Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum BoundaryState {
    Drop,
    Clamp,
}

impl From<PmfConfig> for ConfigState {
    fn from(c: PmfConfig) -> Self {
        ConfigState {
            sigma0: c.sigma0,
            k: c.k,
            truncate: c.truncate,
            boundary: match c.boundary {
                Boundary::Drop => BoundaryState::Drop,
                Boundary::Clamp => BoundaryState::Clamp,
            },
            fft_taps: c.fft_taps,
            prune_below: c.prune_below.map(checkpoint::Float),
        }
    }
}

impl From<ConfigState> for PmfConfig {
    fn from(c: ConfigState) -> Self {
        PmfConfig {
            sigma0: c.sigma0,
            k: c.k,
            truncate: c.truncate,
            boundary: match c.boundary {
                BoundaryState::Drop => Boundary::Drop,
                BoundaryState::Clamp => Boundary::Clamp,
            },
            fft_taps: c.fft_taps,
            prune_below: c.prune_below.map(|p| p.0),
        }
    }
}

impl<const D: usize> PointMassFilter<D> {
    fn from_state(s: State<'_, D>) -> Result<Self> {
        check_header(KIND, &s.kind, s.version)?;
        let grid = s.frame.grid();
        check_mass("mass", &s.mass, grid.len())?;
        check_finite("log_evidence", s.log_evidence)?;
        // The constructor validates the configuration.
        let mut f = PointMassFilter::new(s.frame, GridMarginal::uniform(grid), s.config.into())?;
        f.mass.copy_from_slice(&s.mass);
        f.log_evidence = s.log_evidence;
        if let Some(map) = s.map {
            grid.ensure_same(&map.grid())?;
            if f.mass
                .iter()
                .zip(0..)
                .any(|(&p, i)| p > 0.0 && map.is_occupied_index(i))
            {
                return Err(checkpoint::invalid(
                    "mass",
                    "the map has mass on an occupied cell",
                ));
            }
            f.map = map;
        }
        Ok(f)
    }
}

/// The filter's state: `kind` (`"point_mass"`), `version`, `frame` (`grid`, `cell_size`,
/// `origin`), `config` (the [`PmfConfig`] fields, `boundary` as `"drop"` or `"clamp"`), `mass`
/// (one value per cell, x fastest), `log_evidence` and, on a map, `map` (as a
/// [`GridMap`] serialises: its `grid`, `boxes` and `occupied` cell indices; absent for the
/// empty map, and read as the empty map when absent).
impl<const D: usize> Serialize for PointMassFilter<D> {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        State {
            kind: Cow::Borrowed(KIND),
            version: checkpoint::FORMAT_VERSION,
            frame: self.frame,
            config: self.config.into(),
            mass: Cow::Borrowed(&self.mass),
            log_evidence: self.log_evidence,
            map: (!self.map.is_empty()).then(|| self.map.clone()),
        }
        .serialize(s)
    }
}

/// Restores a state written by `Serialize`, validating it (a normalised mass of one value per
/// cell, a finite log evidence, a valid frame and configuration).
impl<'de, const D: usize> Deserialize<'de> for PointMassFilter<D> {
    fn deserialize<De: Deserializer<'de>>(d: De) -> std::result::Result<Self, De::Error> {
        let s = State::<D>::deserialize(d)?;
        Self::from_state(s).map_err(serde::de::Error::custom)
    }
}
