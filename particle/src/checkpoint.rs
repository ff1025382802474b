//! Saving and restoring a [`ParticleFilter`]: its frame, configuration, particles, weights
//! (with their total and sum of squares), random number generator, log evidence and count of
//! resamplings. The spare particle and weight buffers and the per-chunk sums are rebuilt on
//! load.

use std::borrow::Cow;

use haptic_core::checkpoint::{
    self, Float, check_finite, check_header, check_non_negative, check_positive, float, floats,
    invalid,
};
use haptic_core::map::GridMap;
use haptic_core::{GridFrame, Point, Result, Vector};
use rand::Rng;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::{ParticleConfig, ParticleFilter, ParticleState, Proposal, Scheme};

const KIND: &str = "particle";

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct State<'a, S: Clone, G, const D: usize> {
    kind: Cow<'a, str>,
    version: u32,
    frame: GridFrame<D>,
    config: ConfigState,
    particles: Cow<'a, [S]>,
    #[serde(with = "floats")]
    weights: Cow<'a, [f64]>,
    #[serde(with = "float")]
    weight_total: f64,
    #[serde(with = "float")]
    weight_squares: f64,
    rng: G,
    #[serde(with = "float")]
    log_evidence: f64,
    resamplings: usize,
    #[serde(default = "none", skip_serializing_if = "Option::is_none")]
    map: Option<GridMap<D>>,
}

fn none<T>() -> Option<T> {
    None
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigState {
    particles: usize,
    #[serde(with = "float")]
    motion_sigma: f64,
    #[serde(with = "float")]
    heading_sigma: f64,
    #[serde(with = "float")]
    ess_fraction: f64,
    scheme: SchemeState,
    regularise: bool,
    bandwidth: Option<Float>,
    bounds: Option<(Vec<Float>, Vec<Float>)>,
    chunk: usize,
    /// Absent for the motion proposal (the states written before there was a choice).
    #[serde(default, skip_serializing_if = "ProposalState::is_motion")]
    proposal: ProposalState,
}

#[derive(Serialize, Deserialize, Default, PartialEq)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
enum ProposalState {
    #[default]
    Motion,
    Manifold {
        #[serde(with = "float")]
        dual_fraction: f64,
        bandwidth: Option<Float>,
        /// Absent in files written before the starvation threshold: the full share at every
        /// contact, as those runs drew.
        #[serde(with = "float", default = "always_dual")]
        min_ess: f64,
    },
}

/// The starvation threshold of a saved manifold proposal that has none.
fn always_dual() -> f64 {
    f64::INFINITY
}

impl ProposalState {
    fn is_motion(&self) -> bool {
        *self == ProposalState::Motion
    }
}

#[derive(Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum SchemeState {
    Multinomial,
    Stratified,
    Systematic,
    Residual,
}

fn point_state<const D: usize>(p: &Point<D>) -> Vec<Float> {
    p.coords.iter().map(|&v| Float(v)).collect()
}

fn point_from<const D: usize>(what: &str, v: &[Float]) -> Result<Point<D>> {
    if v.len() != D {
        return Err(invalid(
            what,
            format!("{} coordinates where {D} are needed", v.len()),
        ));
    }
    Ok(Point::<D>::from(Vector::<D>::from_fn(|k, _| v[k].0)))
}

impl<const D: usize> From<&ParticleConfig<D>> for ConfigState {
    fn from(c: &ParticleConfig<D>) -> Self {
        ConfigState {
            particles: c.particles,
            motion_sigma: c.motion_sigma,
            heading_sigma: c.heading_sigma,
            ess_fraction: c.ess_fraction,
            scheme: match c.scheme {
                Scheme::Multinomial => SchemeState::Multinomial,
                Scheme::Stratified => SchemeState::Stratified,
                Scheme::Systematic => SchemeState::Systematic,
                Scheme::Residual => SchemeState::Residual,
            },
            regularise: c.regularise,
            bandwidth: c.bandwidth.map(Float),
            bounds: c
                .bounds
                .map(|(lo, hi)| (point_state(&lo), point_state(&hi))),
            chunk: c.chunk,
            proposal: match c.proposal {
                Proposal::Motion => ProposalState::Motion,
                Proposal::Manifold {
                    dual_fraction,
                    bandwidth,
                    min_ess,
                } => ProposalState::Manifold {
                    dual_fraction,
                    bandwidth: bandwidth.map(Float),
                    min_ess,
                },
            },
        }
    }
}

impl ConfigState {
    fn config<const D: usize>(&self) -> Result<ParticleConfig<D>> {
        let bounds = match &self.bounds {
            None => None,
            Some((lo, hi)) => Some((
                point_from("config.bounds", lo)?,
                point_from("config.bounds", hi)?,
            )),
        };
        Ok(ParticleConfig {
            particles: self.particles,
            motion_sigma: self.motion_sigma,
            heading_sigma: self.heading_sigma,
            ess_fraction: self.ess_fraction,
            scheme: match self.scheme {
                SchemeState::Multinomial => Scheme::Multinomial,
                SchemeState::Stratified => Scheme::Stratified,
                SchemeState::Systematic => Scheme::Systematic,
                SchemeState::Residual => Scheme::Residual,
            },
            regularise: self.regularise,
            bandwidth: self.bandwidth.map(|h| h.0),
            bounds,
            chunk: self.chunk,
            proposal: match &self.proposal {
                ProposalState::Motion => Proposal::Motion,
                ProposalState::Manifold {
                    dual_fraction,
                    bandwidth,
                    min_ess,
                } => Proposal::Manifold {
                    dual_fraction: *dual_fraction,
                    bandwidth: bandwidth.map(|h| h.0),
                    min_ess: *min_ess,
                },
            },
        })
    }
}

impl<S: ParticleState<D>, R: Rng, const D: usize> ParticleFilter<S, R, D> {
    fn from_state(s: State<'_, S, R, D>) -> Result<Self> {
        check_header(KIND, &s.kind, s.version)?;
        let config = s.config.config::<D>()?;
        let n = s.particles.len();
        if config.particles != n {
            return Err(invalid(
                "particles",
                format!(
                    "the configuration has {} particles, the state {n}",
                    config.particles
                ),
            ));
        }
        check_non_negative("weights", &s.weights, n)?;
        let total: f64 = s.weights.iter().sum();
        if !(total > 0.0 && total.is_finite()) {
            return Err(invalid("weights", format!("sum to {total}")));
        }
        check_positive("weight_total", s.weight_total)?;
        check_positive("weight_squares", s.weight_squares)?;
        check_finite("log_evidence", s.log_evidence)?;
        // The constructor validates the configuration and the particles (finite states).
        let mut f = Self::from_particles(s.frame, s.particles.into_owned(), config, s.rng)?;
        f.w = s.weights.into_owned();
        f.w_total = s.weight_total;
        f.w_sq = s.weight_squares;
        f.log_evidence = s.log_evidence;
        f.resamplings = s.resamplings;
        if let Some(map) = s.map {
            s.frame.grid().ensure_same(&map.grid())?;
            f.map = map;
        }
        Ok(f)
    }
}

/// The filter's state: `kind` (`"particle"`), `version`, `frame`, `config` (the
/// [`ParticleConfig`] fields, `scheme` in snake case, `bounds` as two coordinate lists),
/// `particles` (each state as serde writes `S`), `weights` (unnormalised linear weights),
/// `weight_total` and `weight_squares` (their running total and sum of squares), `rng` (as serde
/// writes `R`), `log_evidence`, `resamplings` and, on a map, `map` (as a `GridMap`
/// serialises: its `grid`, `boxes` and `occupied` cell indices; absent for the empty map, and
/// read as the empty map when absent).
impl<S, R, const D: usize> Serialize for ParticleFilter<S, R, D>
where
    S: ParticleState<D> + Serialize,
    R: Rng + Serialize,
{
    fn serialize<Se: Serializer>(&self, s: Se) -> std::result::Result<Se::Ok, Se::Error> {
        State {
            kind: Cow::Borrowed(KIND),
            version: checkpoint::FORMAT_VERSION,
            frame: self.frame,
            config: (&self.config).into(),
            particles: Cow::Borrowed(&self.particles),
            weights: Cow::Borrowed(&self.w),
            weight_total: self.w_total,
            weight_squares: self.w_sq,
            rng: &self.rng,
            log_evidence: self.log_evidence,
            resamplings: self.resamplings,
            map: (!self.map.is_empty()).then(|| self.map.clone()),
        }
        .serialize(s)
    }
}

/// Restores a state written by `Serialize`, validating it (as many finite particles and finite
/// non-negative weights, not all zero, as the configuration says; positive finite weight sums;
/// a finite log evidence; a valid frame and configuration). The generator continues exactly
/// where it was saved, so a restored filter draws the same numbers as the original would have.
impl<'de, S, R, const D: usize> Deserialize<'de> for ParticleFilter<S, R, D>
where
    S: ParticleState<D> + DeserializeOwned,
    R: Rng + DeserializeOwned,
{
    fn deserialize<De: Deserializer<'de>>(d: De) -> std::result::Result<Self, De::Error> {
        let s = State::<S, R, D>::deserialize(d)?;
        Self::from_state(s).map_err(serde::de::Error::custom)
    }
}
