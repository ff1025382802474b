//! Saving and restoring a [`MeasurementMemoryFilter`]: its grid, sensor, configuration, the
//! pruned mass, and per branch its log prior and exact filter (the agent's prior, cumulative
//! displacement, feasibility `v`, live start cells, weights `w` with their scales and total,
//! and per object its prior, memory entries, hard displacements, touched offsets with their
//! accumulated log-ratios and hard counts, constant, scale, `Z_m` and its error bound), the
//! known map (its occupied runs and boxes; absent for the bare room, so that older checkpoints
//! load as the bare room) and, when some noise path holds several trajectories, each branch's
//! noise path.
//!
//! Rebuilt on load: each memory entry's log-ratio and hard flag (a function of its counts and
//! the sensor, computed exactly as an update computes it), the dense per-offset arrays (from
//! the sparse entries and touched offsets saved), the touched flags, the offset grid, the
//! sensor footprint, the undo records and every scratch buffer, and the FFT plans.

use std::borrow::Cow;

use haptic_core::checkpoint::{
    self, check_finite, check_header, check_len, check_non_negative, check_positive, float, floats,
    invalid,
};
use haptic_core::{Cell, ContactSensor, Grid, GridMap, GridMarginal, Result};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::{Counts, EntryLikelihood, Exact, Object};
use crate::onmap::MapIndex;
use crate::{Branch, Correlation, MeasurementMemoryFilter, MlmfConfig};

const KIND: &str = "mlmf";

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct State<'a, const D: usize> {
    kind: Cow<'a, str>,
    version: u32,
    grid: Grid<D>,
    sensor: ContactSensor,
    objects: usize,
    config: ConfigState,
    branches: Vec<BranchState<'a>>,
    #[serde(with = "float")]
    pruned: f64,
    /// The known map's occupied cells (absent: the bare room, as in older checkpoints).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    map: Option<MapState>,
    /// The noise path of each branch (absent: each branch is a path of its own, as in older
    /// checkpoints).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    paths: Option<Vec<u64>>,
}

/// A known map: its occupied cells as runs of indices `[start, end)` along x, and the boxes it
/// was built from (each `[lo, hi]`, inclusive, as coordinates).
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MapState {
    occupied: Vec<[usize; 2]>,
    #[serde(default)]
    boxes: Vec<[Vec<usize>; 2]>,
}

impl MapState {
    fn of<const D: usize>(map: &GridMap<D>) -> Option<Self> {
        (!map.is_empty()).then(|| MapState {
            occupied: map
                .occupied_runs()
                .iter()
                .map(|r| [r.start, r.end])
                .collect(),
            boxes: map
                .boxes()
                .iter()
                .map(|(lo, hi)| [lo.0.to_vec(), hi.0.to_vec()])
                .collect(),
        })
    }

    fn restore<const D: usize>(self, grid: Grid<D>) -> Result<GridMap<D>> {
        let n = grid.len();
        let mut occupied = vec![false; n];
        for [a, b] in self.occupied {
            if a >= b || b > n {
                return Err(invalid(
                    "map",
                    format!("the run {a}..{b} of occupied cells is not on the grid"),
                ));
            }
            occupied[a..b].fill(true);
        }
        let mut map = GridMap::from_occupancy(grid, &occupied)?;
        for [lo, hi] in self.boxes {
            let cell = |c: Vec<usize>| -> Result<Cell<D>> {
                let c: [usize; D] = c
                    .try_into()
                    .map_err(|_| invalid("map", format!("a box corner without {D} coordinates")))?;
                Ok(Cell::at(c))
            };
            let (lo, hi) = (cell(lo)?, cell(hi)?);
            map = map.with_box(lo, hi)?;
        }
        if map.occupied_count() != occupied.iter().filter(|&&o| o).count() {
            return Err(invalid("map", "its boxes cover cells not marked occupied"));
        }
        Ok(map)
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigState {
    correlation: CorrelationState,
    max_branches: usize,
    memory_budget: u64,
}

#[derive(Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum CorrelationState {
    Auto,
    Direct,
    Sparse,
    Fft,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct BranchState<'a> {
    #[serde(with = "float")]
    log_prior: f64,
    #[serde(with = "floats")]
    agent_prior: Cow<'a, [f64]>,
    displacement: Vec<i64>,
    #[serde(with = "floats")]
    v: Cow<'a, [f64]>,
    #[serde(with = "float")]
    v_scale: f64,
    #[serde(with = "floats")]
    live: Cow<'a, [f64]>,
    #[serde(with = "floats")]
    w: Cow<'a, [f64]>,
    #[serde(with = "float")]
    w_scale: f64,
    #[serde(with = "float")]
    w_total: f64,
    /// Whether the branch works in log space (`v` and each object's `z` then hold logs).
    log_mode: bool,
    objects: Vec<ObjectState<'a>>,
}

/// One memory entry: `(offset index, readings 1, readings 0)`.
type EntryState = (u32, u64, u64);
/// One touched offset: `(offset index, accumulated soft log-ratio, hard displacements)`.
type TouchedState = (u32, checkpoint::Float, u32);

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ObjectState<'a> {
    #[serde(with = "floats")]
    prior: Cow<'a, [f64]>,
    /// In the order first seen.
    entries: Vec<EntryState>,
    hard: Vec<u32>,
    /// In the order first touched.
    touched: Vec<TouchedState>,
    #[serde(with = "float")]
    log_const: f64,
    #[serde(with = "float")]
    scale: f64,
    #[serde(with = "floats")]
    z: Cow<'a, [f64]>,
    #[serde(with = "floats")]
    z_err: Cow<'a, [f64]>,
    /// The bound on what underflow may have dropped from `z`.
    #[serde(with = "float")]
    slack: f64,
}

impl From<MlmfConfig> for ConfigState {
    fn from(c: MlmfConfig) -> Self {
        ConfigState {
            correlation: match c.correlation {
                Correlation::Auto => CorrelationState::Auto,
                Correlation::Direct => CorrelationState::Direct,
                Correlation::Sparse => CorrelationState::Sparse,
                Correlation::Fft => CorrelationState::Fft,
            },
            max_branches: c.max_branches,
            memory_budget: c.memory_budget,
        }
    }
}

impl From<ConfigState> for MlmfConfig {
    fn from(c: ConfigState) -> Self {
        MlmfConfig {
            correlation: match c.correlation {
                CorrelationState::Auto => Correlation::Auto,
                CorrelationState::Direct => Correlation::Direct,
                CorrelationState::Sparse => Correlation::Sparse,
                CorrelationState::Fft => Correlation::Fft,
            },
            max_branches: c.max_branches,
            memory_budget: c.memory_budget,
        }
    }
}

/// A value that may be `-inf` but neither NaN nor `+inf`.
fn check_below_inf(what: &str, v: f64) -> Result<()> {
    if v.is_nan() || v == f64::INFINITY {
        Err(invalid(what, format!("must be finite or -inf, got {v}")))
    } else {
        Ok(())
    }
}

/// `n` values: non-negative and finite, or in log mode logarithms (below `+inf`, `-inf` for
/// zero).
fn check_values(what: &str, values: &[f64], n: usize, log_mode: bool) -> Result<()> {
    if !log_mode {
        return check_non_negative(what, values, n);
    }
    check_len(what, n, values.len())?;
    values.iter().try_for_each(|&v| check_below_inf(what, v))
}

/// An offset index on the offset grid of `k` entries, seen at most once.
fn check_offset(what: &str, i: u32, k: usize, seen: &mut [bool]) -> Result<usize> {
    let i = i as usize;
    if i >= k {
        return Err(invalid(
            what,
            format!("offset {i} lies outside the offset grid of {k} entries"),
        ));
    }
    if std::mem::replace(&mut seen[i], true) {
        return Err(invalid(what, format!("offset {i} appears twice")));
    }
    Ok(i)
}

impl Object {
    fn state(&self) -> ObjectState<'_> {
        ObjectState {
            prior: Cow::Borrowed(&self.prior),
            entries: self
                .visited
                .iter()
                .map(|&i| {
                    let c = self.counts[i as usize];
                    (i, c.ones, c.zeros)
                })
                .collect(),
            hard: self.hard_list.clone(),
            touched: self
                .touched
                .iter()
                .map(|&i| {
                    let i_ = i as usize;
                    (i, checkpoint::Float(self.acc[i_]), self.hits[i_])
                })
                .collect(),
            log_const: self.log_const,
            scale: self.scale,
            z: Cow::Borrowed(&self.z),
            z_err: Cow::Borrowed(&self.z_err),
            slack: self.slack,
        }
    }

    /// Fills a freshly built object (all caches at their initial values) from a state.
    /// `log_mode`: whether `z` holds logarithms.
    fn restore(&mut self, s: ObjectState<'_>, sensor: ContactSensor, log_mode: bool) -> Result<()> {
        let n = self.prior.len();
        let k = self.counts.len();
        check_non_negative("object prior", &s.prior, n)?;
        check_values("object z", &s.z, n, log_mode)?;
        if !(s.slack.is_finite() && s.slack >= 0.0) {
            return Err(invalid(
                "object slack",
                format!("must be finite and non-negative, got {}", s.slack),
            ));
        }
        check_non_negative("object z_err", &s.z_err, n)?;
        check_below_inf("object log_const", s.log_const)?;
        check_finite("object scale", s.scale)?;
        let (pd, pf) = (sensor.p_detect(), sensor.p_false());
        let mut seen = vec![false; k];
        for &(i, ones, zeros) in &s.entries {
            let i = check_offset("object entries", i, k, &mut seen)?;
            let c = Counts { ones, zeros };
            if c == Counts::default() {
                return Err(invalid(
                    "object entries",
                    format!("entry {i} has no readings"),
                ));
            }
            let e = EntryLikelihood::of(c, pd, pf);
            self.counts[i] = c;
            self.ratio[i] = e.log_ratio();
            self.is_hard[i] = e.is_hard();
            self.visited.push(i as u32);
        }
        seen.fill(false);
        for &i in &s.hard {
            let i = check_offset("object hard", i, k, &mut seen)?;
            if !self.is_hard[i] {
                return Err(invalid(
                    "object hard",
                    format!("offset {i} is not a hard entry of the memory"),
                ));
            }
            self.hard_list.push(i as u32);
        }
        let hard_entries = self.visited.iter().filter(|&&i| self.is_hard[i as usize]);
        check_len("object hard", self.hard_list.len(), hard_entries.count())?;
        self.hard = u32::try_from(self.hard_list.len())
            .map_err(|_| invalid("object hard", "too many hard entries"))?;
        seen.fill(false);
        for &(i, acc, hits) in &s.touched {
            let i = check_offset("object touched", i, k, &mut seen)?;
            check_below_inf("object touched", acc.0)?;
            if hits > self.hard {
                return Err(invalid(
                    "object touched",
                    format!(
                        "offset {i} is covered by {hits} hard entries of {}",
                        self.hard
                    ),
                ));
            }
            self.acc[i] = acc.0;
            self.hits[i] = hits;
            self.touched_flag[i] = true;
            self.touched.push(i as u32);
        }
        self.rho_floor = super::rho_floor_of(&s.prior);
        if log_mode {
            self.log_prior = s.prior.iter().map(|p| p.ln()).collect();
        }
        self.prior = s.prior.into_owned();
        self.prior_max = self.prior.iter().copied().fold(0.0, f64::max);
        self.log_const = s.log_const;
        self.scale = s.scale;
        self.z = s.z.into_owned();
        self.z_err = s.z_err.into_owned();
        self.slack = s.slack;
        Ok(())
    }
}

impl<const D: usize> Exact<D> {
    fn state(&self, log_prior: f64) -> BranchState<'_> {
        BranchState {
            log_prior,
            agent_prior: Cow::Borrowed(&self.agent_prior),
            displacement: self.d.to_vec(),
            v: Cow::Borrowed(&self.v),
            v_scale: self.v_scale,
            live: Cow::Borrowed(&self.live),
            w: Cow::Borrowed(&self.w),
            w_scale: self.w_scale,
            w_total: self.w_total,
            log_mode: self.log_mode,
            objects: self.objects.iter().map(Object::state).collect(),
        }
    }

    /// Fills a freshly built filter (same grid, sensor and number of objects) from a state.
    fn restore(&mut self, s: BranchState<'_>) -> Result<()> {
        let n = self.grid.len();
        check_non_negative("agent_prior", &s.agent_prior, n)?;
        check_values("v", &s.v, n, s.log_mode)?;
        check_non_negative("live", &s.live, n)?;
        check_non_negative("w", &s.w, n)?;
        check_finite("v_scale", s.v_scale)?;
        check_finite("w_scale", s.w_scale)?;
        check_positive("w_total", s.w_total)?;
        let d: [i64; D] = s.displacement.as_slice().try_into().map_err(|_| {
            invalid(
                "displacement",
                format!("{} coordinates where {D} are needed", s.displacement.len()),
            )
        })?;
        if self.off.index(d).is_none() {
            return Err(invalid(
                "displacement",
                format!("{d:?} is further than the grid allows"),
            ));
        }
        check_len("objects", s.objects.len(), self.objects.len())?;
        for (o, st) in self.objects.iter_mut().zip(s.objects) {
            o.restore(st, self.sensor, s.log_mode)?;
        }
        self.agent_prior = s.agent_prior.into_owned();
        self.d = d;
        self.v = s.v.into_owned();
        self.v_scale = s.v_scale;
        self.live = s.live.into_owned();
        // Regions are caches: the live one from `live`, the `Z` ones the whole grid.
        self.live_box = crate::memory::support_region(self.grid, &self.live);
        if !s.log_mode {
            // Linear mode keeps `v` only on the live region, zero elsewhere.
            let full = crate::memory::full_region(self.grid);
            crate::memory::zero_outside(self.grid, &mut self.v, &full, &self.live_box);
        }
        let full = crate::memory::full_region(self.grid);
        self.z_boxes.fill([full.clone(), full.clone()]);
        self.w_boxes = [full.clone(), full.clone()];
        self.feasible = full;
        self.w = s.w.into_owned();
        self.w_scale = s.w_scale;
        self.w_total = s.w_total;
        self.log_mode = s.log_mode;
        if !self.log_evidence().is_finite() {
            return Err(invalid("branch", "its log evidence is not finite"));
        }
        Ok(())
    }
}

impl<const D: usize> MeasurementMemoryFilter<D> {
    fn from_state(s: State<'_, D>) -> Result<Self> {
        check_header(KIND, &s.kind, s.version)?;
        let config: MlmfConfig = s.config.into();
        let paths: Vec<u64> = match s.paths {
            Some(p) => {
                check_len("paths", s.branches.len(), p.len())?;
                p
            }
            None => (0..s.branches.len() as u64).collect(),
        };
        let mut distinct = paths.clone();
        distinct.sort_unstable();
        distinct.dedup();
        if s.branches.is_empty() || distinct.len() > config.max_branches {
            return Err(invalid(
                "branches",
                format!(
                    "{} branches in {} noise paths, where 1 to max_branches = {} paths are allowed",
                    s.branches.len(),
                    distinct.len(),
                    config.max_branches
                ),
            ));
        }
        // A sum of pruned fractions, one per pruning: it may exceed 1.
        if !(s.pruned.is_finite() && s.pruned >= 0.0) {
            return Err(invalid(
                "pruned",
                format!("must be finite and non-negative, got {}", s.pruned),
            ));
        }
        // The memory budget first, before the (corrupt?) number of objects sizes anything;
        // the constructor checks the configuration and the budget again.
        let bytes = Exact::bytes_needed(s.grid, s.objects, s.sensor.radius());
        if bytes > u128::from(config.memory_budget) {
            return Err(haptic_core::Error::MemoryBudget {
                what: "the MLMF",
                bytes,
                budget: config.memory_budget,
            });
        }
        let u = GridMarginal::uniform(s.grid);
        let objects = haptic_core::try_filled(s.objects, u.clone(), "the object priors")?;
        let mut f = Self::with_config(u, objects, s.sensor, config)?;
        let template = f.branches[0].exact.clone();
        let mut branches = Vec::with_capacity(s.branches.len());
        for (b, path) in s.branches.into_iter().zip(paths) {
            check_finite("log_prior", b.log_prior)?;
            let log_prior = b.log_prior;
            let mut exact = template.clone();
            exact.restore(b)?;
            branches.push(Branch {
                exact,
                log_prior,
                path,
            });
        }
        if let Some(m) = s.map {
            f.map = std::sync::Arc::new(MapIndex::new(m.restore(s.grid)?));
        }
        f.next_path = distinct.last().map_or(0, |p| p.saturating_add(1));
        f.fresh = false;
        f.branches = branches;
        f.pruned = s.pruned;
        Ok(f)
    }
}

/// The filter's state: `kind` (`"mlmf"`), `version`, `grid`, `sensor`, `objects` (how many),
/// `config` (the [`MlmfConfig`] fields, `correlation` in snake case), `branches` (one per
/// trajectory kept, each with its `log_prior` and its exact filter's state), `pruned`, and
/// when needed `map` (the known map's occupied runs `[start, end)` and boxes) and `paths` (the
/// noise path of each branch).
impl<const D: usize> Serialize for MeasurementMemoryFilter<D> {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        let first = &self.branches[0].exact;
        State {
            kind: Cow::Borrowed(KIND),
            version: checkpoint::FORMAT_VERSION,
            grid: self.grid,
            sensor: first.sensor,
            objects: first.objects.len(),
            config: self.config.into(),
            branches: self
                .branches
                .iter()
                .map(|b| b.exact.state(b.log_prior))
                .collect(),
            pruned: self.pruned,
            map: MapState::of(self.map()),
            // Only when some path holds several branches (older readers then refuse it).
            paths: (self.num_paths() < self.branches.len())
                .then(|| self.branches.iter().map(|b| b.path).collect()),
        }
        .serialize(s)
    }
}

/// Restores a state written by `Serialize`, validating it (lengths against the grid and the
/// offset grid, finite and non-negative values where the filter needs them, memory entries
/// and offsets on the offset grid and consistent with each other, a displacement the grid
/// allows, a valid grid, sensor and configuration within its memory budget).
impl<'de, const D: usize> Deserialize<'de> for MeasurementMemoryFilter<D> {
    fn deserialize<De: Deserializer<'de>>(d: De) -> std::result::Result<Self, De::Error> {
        let s = State::<D>::deserialize(d)?;
        Self::from_state(s).map_err(serde::de::Error::custom)
    }
}
