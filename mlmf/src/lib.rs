//! # haptic-mlmf
//!
//! The Measurement Likelihood Memory Filter (MLMF): SLAM over an agent and `M` static objects
//! under contact and no-contact readings, with the exact marginals of the joint histogram but
//! without its `N^(M+1)` table (de Chambrier and Billard, "Non-Parametric Bayesian State Space
//! Estimator for Negative Information", Frontiers in Robotics and AI 4, 2017,
//! doi:10.3389/frobt.2017.00040). [`MeasurementMemoryFilter<D>`] works on grids of `D` = 1, 2
//! (the default) or 3 dimensions.
//!
//! ```
//! use haptic_core::{BayesFilter, Belief, ContactSensor, Grid2, GridMarginal, GridMove, Reading, SlamBelief};
//! use haptic_mlmf::MeasurementMemoryFilter;
//!
//! // A 20x20 room with three objects: 400^4 cells as a joint table (205 GB), kilobytes here.
//! let grid = Grid2::new(20, 20)?;
//! let u = GridMarginal::uniform(grid);
//! let sensor = ContactSensor::new(1, 0.9, 0.02)?;
//! let mut f = MeasurementMemoryFilter::new(u.clone(), vec![u; 3], sensor)?;
//! f.predict(&GridMove::shift(-1, 0))?;
//! f.update(&Reading::contacts(vec![Some(false), Some(false), Some(true)]))?;
//! let o = f.object_marginal(2)?;
//! assert!((o.mass().iter().sum::<f64>() - 1.0).abs() < 1e-12);
//! assert!(f.memory_bytes() < 2_000_000);
//! # Ok::<(), haptic_core::Error>(())
//! ```
//!
//! In 3D the agent moves by `[dx, dy, dz]`, feels six walls, and touches an object within a
//! Chebyshev distance (a cube) of its cell:
//!
//! ```
//! use haptic_core::{BayesFilter, Belief, Cell, ContactSensor, Grid3, GridMarginal, GridMove, Reading, SlamBelief, Wall, WallReadings};
//! use haptic_mlmf::MeasurementMemoryFilter;
//!
//! // An 8x8x4 box; the agent starts somewhere on the floor, one object anywhere.
//! let grid = Grid3::new(8, 8, 4)?;
//! let floor = GridMarginal::uniform_box(grid, Cell::at([0, 0, 0]), Cell::at([7, 7, 0]))?;
//! let sensor = ContactSensor::new(1, 0.95, 0.01)?;
//! let mut f = MeasurementMemoryFilter::new(floor, vec![GridMarginal::uniform(grid)], sensor)?;
//!
//! // Three cells up: it touches the ceiling, and the object.
//! f.predict(&GridMove::by([0, 0, 3]))?;
//! let mut walls = WallReadings::NONE;
//! walls.set(Wall::Z_MAX, Some(true));
//! f.update(&Reading { contacts: vec![Some(true)], walls })?;
//! assert_eq!(f.displacement(), [0, 0, 3]);
//! assert!((f.marginal().axis_marginal(2)[3] - 1.0).abs() < 1e-12);
//! // The object is most likely within one cell of the ceiling layer: z = 2 or 3.
//! let oz = f.object_marginal(0)?.axis_marginal(2);
//! assert!(oz[2] + oz[3] > 0.9);
//!
//! // A known map's feature (say, a warm spot at x < 4) comes in as an agent log-likelihood.
//! f.update_log_likelihood(&|c: &Cell<3>| if c.x() < 4 { 0.0 } else { -2.0 })?;
//! assert!(f.marginal().axis_marginal(0)[..4].iter().sum::<f64>() > 0.8);
//! # Ok::<(), haptic_core::Error>(())
//! ```
//!
//! ## Known maps and commanded moves
//! [`MeasurementMemoryFilter::with_map`] puts the filter on a known [`GridMap`]: occupied
//! cells hold neither the agent nor an object (the priors lose their mass there, which is not
//! evidence), a measured move rules out the start cells it would take onto an occupied cell (as
//! those it takes off the grid: that mass is evidence against them), and a wall reading is
//! felt at the obstacles' faces as at the room's edges ([`GridMap::touches`]). Wall readings
//! keep the separable form away from the obstacles and take the per-cell rule on the map's
//! border cells only; without a map (or with an empty one) the filter is the bare room's, bit
//! for bit.
//!
//! A commanded move ([`MotionModel::Commanded`], on a map or in the bare room) is tried in unit
//! steps, x first, and stops where it is blocked ([`GridMap::commanded_destination`]). The
//! agent's cell is then still a function of its start cell, but no longer `A_0 + d_t` for one
//! `d_t`: each trajectory splits into one per displacement the move realises, each keeping
//! the start cells that realise it (ruled out in the others, which is no evidence). The
//! mixture of the trajectories is the joint posterior, exactly; a move that realises the same
//! displacement from every live start cell (every move that meets no wall) splits nothing,
//! and is then the measured move bit for bit. Under noise each tap is applied as a commanded
//! unit move from the post-shift cell, and every offset the taps realise is a noise path of
//! its own, weighed per start cell by the taps that realise it there; only the noise paths
//! count against [`MlmfConfig::max_branches`], never the trajectories a deterministic move
//! splits a path into.
//!
//! The cost of a split: a move that presses the live start cells against a wall makes up to
//! `(|dx| + 1) (|dy| + 1) (|dz| + 1)` trajectories of each one, and every trajectory is an exact
//! memory of its own (`O(M N)` bytes, see Costs); trajectories are never merged (two with the
//! same future would need the same displacement history). The number of trajectories is at
//! most the number of live start cells, and each one's per-cell work stays in its own live
//! region, so the work of a step grows far less than the memory.
//! [`MlmfConfig::memory_budget`] bounds each noise path's trajectories before a split is made
//! ([`Error::MemoryBudget`], the filter unchanged). Finding each live start cell's realised
//! displacement costs `O(|L| |delta|_1)` on a map with obstacles, `O(|L|)` in the bare room.
//!
//! ```
//! use haptic_core::{BayesFilter, Belief, Cell, ContactSensor, Grid2, GridMap, GridMarginal, GridMove, Reading, Wall, WallReadings};
//! use haptic_mlmf::MeasurementMemoryFilter;
//!
//! // A 6 x 4 room with a 2 x 2 box; the agent anywhere on row y = 1, left of the box.
//! let grid = Grid2::new(6, 4)?;
//! let map = GridMap::from_boxes(grid, &[(Cell::new(2, 1), Cell::new(3, 2))])?;
//! let row = GridMarginal::uniform_box(grid, Cell::new(0, 1), Cell::new(1, 1))?;
//! let sensor = ContactSensor::new(0, 0.9, 0.05)?;
//! let mut f = MeasurementMemoryFilter::new(row, vec![], sensor)?.with_map(map)?;
//! // Commanded three cells right: wherever it started, it stops against the box.
//! f.predict(&GridMove::commanded_by([3, 0]))?;
//! assert_eq!(f.num_branches(), 2); // one trajectory per realised displacement
//! assert!((f.marginal().at(Cell::new(1, 1)) - 1.0).abs() < 1e-12);
//! // It feels the box on its right.
//! let mut walls = WallReadings::NONE;
//! walls.set(Wall::RIGHT, Some(true));
//! f.update(&Reading::of_walls(walls))?;
//! assert!((f.log_evidence() - 0.9f64.ln()).abs() < 1e-12);
//! # Ok::<(), haptic_core::Error>(())
//! ```
//!
//! ## How it works
//! Given the start cell `A_0`, every past agent cell is `A_0 + d_t` (the measured
//! displacements, `d_t` in `Z^D`), so the objects are independent given `A_0`, and each
//! object's readings act only through the offset `delta = O_m - A_0`:
//!
//! ```text
//! P(A_0, O | data) ∝ v(A_0) pi_a(A_0) prod_m pi_m(O_m) rho_m(O_m - A_0)
//! ```
//!
//! `v` collects the agent-only factors (trajectories leaving the grid, wall readings, known-map
//! features given to [`BayesFilter::update_log_likelihood`]); `rho_m` is the memory of object
//! m's likelihood functions, kept as counts of readings per displacement, so readings at the
//! same displacement merge and the memory grows with the number K of distinct displacements,
//! not with time. The footprint `B` is the sensor's Chebyshev box `[-r, r]^D`. A perfect
//! contact (reading 1 with `p_false = 0`) is a hard constraint: `rho_m` vanishes outside its
//! footprint. `Z_m(a) = sum_o pi_m(o) rho_m(o - a)` is updated incrementally: a reading changes
//! `rho_m` only on its footprint `d + B`, so `Z_m` changes in `O(N |B|)`. Each incremental
//! value carries a rounding-error bound and is recomputed from scratch when the bound reaches
//! `1e-11` of its value, so cancellation never turns an exact zero into a small positive
//! number. The recomputation sums its terms in nested runs (lines, planes, the whole), so its
//! own bound is `(n_0 + n_1 + n_2 + 2) f64::EPSILON` of the value, not `N f64::EPSILON`: it
//! stays far below the threshold on any grid, and a refreshed value is not refreshed again at
//! the next step. The agent marginal is `w(a) = v pi_a prod_m Z_m` shifted by `d_t`, in `O(M N)`;
//! object marginals `pi_m(o) sum_a W_m(a) rho_m(o - a)` use prefix / suffix products for `W_m`
//! and the cheapest of three correlations ([`Correlation`]): over the weighted start cells,
//! over the memory's support (the offsets some visited displacement's footprint covers), or by
//! a zero-padded FFT over all `D` axes. All three are exact. All scales live in log space;
//! 10^5 readings neither underflow nor overflow.
//!
//! ## Numerical range
//! The filter is exact for any finite positive evidence, with sensor probabilities and
//! likelihoods down to the smallest subnormal (`5e-324`), whenever the posterior fits in
//! `f64`. That means every start cell whose posterior mass is at least `f64::MIN_POSITIVE`
//! keeps full relative precision, and the log evidence is exact. Only a true contradiction
//! (every hypothesis exactly 0) is [`Error::ZeroEvidence`], and a failed step leaves the
//! filter as it was.
//!
//! - **Linear mode** (the common path, as fast as without these checks): `v`, each `Z_m` and
//!   `w` are linear, with one log scale each. Each step cheaply checks whether they still hold
//!   every start cell that matters. A start cell is *suspect* when its `v` is below `1e-270`
//!   (the step then keeps its exact logarithm) or when a `Z_m(a)` is below `2^60` times a
//!   bound on what underflow can have dropped from it. That bound is a per-object slack. It
//!   stays 0 until some possible `rho_rel` falls low enough for its products to underflow, then
//!   grows by `(N + |B| + 1) f64::MIN_POSITIVE` per reading. A downward rescale recomputes
//!   the live `Z_m` from the memory rather than growing it. Suspects whose posterior
//!   is provably below `f64::MIN_POSITIVE` are ruled out, as any `f64` filter flushes such
//!   masses. Any other suspect sends the filter to log mode, for good.
//! - **Log mode**: `ln v` and `ln Z_m` per start cell. At each reading of an object, its `Z_m`
//!   is recomputed from the memory by log-sum-exp: `O(N^2)` per reading (`O(N |B|)` once a
//!   hard constraint holds), and object marginals cost `O(N^2)`. Ordinary sensors (`p_detect`
//!   0.6-0.99, `p_false` 0-0.3) stay in linear mode, except in the rare case where one factor
//!   outweighs the others by more than about `e^620`.
//! - **Limits**: as in every backend that stores `f64` masses, a hypothesis whose posterior
//!   drops below `f64::MIN_POSITIVE` is lost, even if later evidence would have made it
//!   dominant. The log evidence and the agent marginal are exact to rounding (relative `1e-9`
//!   in the test suite, below `1e-12` in practice). Object marginals carry an absolute error
//!   below `1e-15` per cell, from the skipped start cells (below) and from the rounding of the
//!   sparse and FFT correlations. When the rounding bound of either exceeds `1e-13` of its
//!   result (cancellation, say, in a memory whose ratios span many orders of magnitude), the
//!   direct sum of positive terms replaces it.
//!
//! ## Exactness
//! - **Deterministic motion** (measured or commanded moves without noise, on a map or not):
//!   exact. The marginals and the log evidence equal the joint histogram's up to rounding; the
//!   test suite checks every cell to 1e-9 on random scenarios in 1D, 2D and 3D against
//!   brute-force joints, and on random 2D and 3D maps under both motion models.
//! - **Motion noise** (a 3^D kernel): not exact in the memory form, since the trajectory is no
//!   longer a function of `A_0`. The filter then keeps a mixture of exact memories, one per
//!   noise path (a Rao-Blackwellised beam): each noisy move branches every path into one child
//!   per non-zero kernel weight, weighted by it, and only the [`MlmfConfig::max_branches`]
//!   paths of highest posterior weight are kept. Kept paths are exact (with no pruning the
//!   mixture *is* the joint: the test suite checks this to 1e-9 in 1D, 2D and 3D); the error is
//!   the posterior mass of the dropped paths, summed over the prunings by
//!   [`MeasurementMemoryFilter::pruned_mass`]. Measured against the 2D joint histogram with the
//!   default 256 branches: over 48 random noisy scenarios (grids up to 5x5, up to 2 objects, up
//!   to 16 steps, a kernel on about a third of the steps) the worst total variation of any
//!   marginal is 0.019 and the mean 0.0006; on the golden scenario `g07-noise` (3 objects, 5
//!   noisy steps) it is 0.0016 (0.011 with 64 branches, 0.025 with 16). A 3D kernel has up to
//!   27 taps instead of 9, so the beam fills, and prunes, sooner. Cost grows with the branches
//!   kept: use deterministic moves where the robot's odometry allows it.
//!
//! ## Costs
//! Memory `O(M (N + K + |B|))`: per object, dense caches on the offset grid of
//! `prod_k (2 n_k - 1)` displacements (`(2W - 1) x (2H - 1)` in 2D, about `8 N` in 3D), `Z_m`
//! and an undo record of the footprint `B` (built only when there are objects); [`MeasurementMemoryFilter::memory_bytes`] reports it, and
//! [`MlmfConfig::memory_budget`] bounds it before anything is allocated. Only the start cells
//! still possible carry weight, and `Z_m` is kept at zero elsewhere, so the per-cell work stays
//! in `L`, the smallest box holding them (at most `N` cells; a start known to a small box, or
//! moves that rule starts out, keep it small): a step costs `O(M |L| |B|)` (`|B| = (2r + 1)^D`),
//! whatever the grid's size. In linear mode `v` too is kept only on `L`, so no pass of a step
//! visits the whole grid; a move that rules start cells out also clears them, once each.
//! [`MeasurementMemoryFilter::cells_visited`] counts the cells a filter's passes visit, a
//! measure of this cost that does not depend on the machine. Log mode (above) works on the
//! whole grid. The agent marginal costs `O(M |L| + N)`; object marginals
//! `O(N |supp W|)` directly, `O(|S| |L|)` over the memory's support `S` (each touched offset
//! shifts `W`, which lives in `L`), or `O(P log P)` by FFT (`P ~ 2^D N`), plus `O(N)` each to
//! normalise. Start cells whose posterior weight is below `1e-16 / N` are skipped by the
//! object correlations (a total-variation change below 1e-16).
//!
//! Measured on one core of the 2-core reference machine (96x96 grid, 8 objects, radius-1
//! sensor with `p_detect = 0.9`, `p_false = 0.02`, after a 100-step seeded random walk; the
//! workspace's `bench_report` example): a step (move, readings, agent marginal) takes about
//! 0.025 ms and all eight object marginals about 0.23 ms, where the live start cells are 460
//! of the 9216. With the same live region a step costs the same on grids of 64^2 to 1024^2
//! cells and 32^3 to 100^3 (within 1.65x), and grows at most linearly with the objects. The
//! workspace's `docs/benchmarks.md` has the numbers of one run, the sweep over grid sizes and
//! objects, and the cost beside the joint histogram, and `benches/mlmf.rs` and
//! `benches/complexity.rs` time the filter over grid sizes, objects and history lengths. Per
//! object the state is about 1.7 MB on a 96x96 grid (dense caches on the offset grid). The hot
//! loops run on the widest vectors the CPU has (runtime dispatch, the same bits everywhere).
//!
//! With the `serde` feature, [`MeasurementMemoryFilter`] serialises its state (every branch's
//! memories, scales and weights, the pruned mass) and restores it bit for bit through
//! `haptic_core::checkpoint`; the caches that are functions of the memory, the undo records,
//! the scratch and the regions that bound the per-cell work are rebuilt on load.
mod correlate;
mod exact;
mod kernels;
mod memory;
mod onmap;

#[cfg(doc)]
use haptic_core::GridMap;
use haptic_core::{
    BayesFilter, Belief, Cell, ContactSensor, Error, EvidenceSource, Grid, GridMarginal, GridMove,
    LogLikelihood, MotionModel, Reading, Result, SlamBelief,
};

pub use exact::{Correlation, FFT_MAX_RANGE};

use correlate::Correlator;
use exact::Exact;
use onmap::MapIndex;

/// The most taps of a noise kernel, `3^D` for the largest `D`.
const MAX_TAPS: usize = 3usize.pow(haptic_core::grid::MAX_DIM as u32);

/// Options of a [`MeasurementMemoryFilter`], validated at construction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MlmfConfig {
    /// How object marginals correlate (default: chosen by cost).
    pub correlation: Correlation,
    /// Most noise paths kept under motion noise (at least 1; default 256).
    pub max_branches: usize,
    /// Largest memory one noise path may use, in bytes (default 8 GiB), checked before
    /// allocating: at construction, and before a commanded move splits a path into more
    /// trajectories (each an exact memory of its own).
    pub memory_budget: u64,
}

impl Default for MlmfConfig {
    fn default() -> Self {
        MlmfConfig {
            correlation: Correlation::Auto,
            max_branches: 256,
            memory_budget: 8 << 30,
        }
    }
}

#[derive(Clone, Debug)]
struct Branch<const D: usize> {
    exact: Exact<D>,
    /// `ln P(noise path)`.
    log_prior: f64,
    /// The noise path the branch belongs to: the branches a deterministic commanded move
    /// splits one into share it, and pruning keeps or drops them together.
    path: u64,
}

impl<const D: usize> Branch<D> {
    fn log_posterior(&self) -> f64 {
        self.log_prior + self.exact.log_evidence()
    }
}

/// The Measurement Likelihood Memory Filter: exact agent and object marginals for SLAM under
/// negative information, in space linear in the number of objects (see the crate docs), on a
/// grid of `D` = 1, 2 or 3 dimensions (2 by default).
///
/// Numerical range (see the crate docs' section): exact for any finite positive evidence,
/// sensor probabilities and likelihoods down to `5e-324`, whenever the posterior fits in
/// `f64` (masses at least `f64::MIN_POSITIVE`). Ordinary sensors stay on the linear fast path;
/// when that path cannot hold a start cell whose posterior is representable, the filter
/// switches for good to a log-space mode that is exact and costs `O(N^2)` per object reading.
/// Object marginals carry an absolute error below `1e-15` per cell. Only a true contradiction
/// is [`Error::ZeroEvidence`], and a failed step changes nothing.
#[derive(Clone, Debug)]
pub struct MeasurementMemoryFilter<const D: usize = 2> {
    grid: Grid<D>,
    config: MlmfConfig,
    correlator: Correlator<D>,
    branches: Vec<Branch<D>>,
    pruned: f64,
    /// Cells visited by the branches' per-cell passes (see [`Self::cells_visited`]).
    work: u64,
    /// The known map (empty: the bare room).
    map: std::sync::Arc<MapIndex<D>>,
    /// Whether no step has been taken yet (a map may still be given).
    fresh: bool,
    /// The next unused noise path number.
    next_path: u64,
}

impl<const D: usize> MeasurementMemoryFilter<D> {
    /// A filter with independent priors over the agent's start and each object, all on one grid
    /// ([`Error::GridMismatch`] otherwise).
    pub fn new(
        agent_prior: GridMarginal<D>,
        object_priors: Vec<GridMarginal<D>>,
        sensor: ContactSensor,
    ) -> Result<Self> {
        Self::with_config(agent_prior, object_priors, sensor, MlmfConfig::default())
    }

    /// A filter with options. The memory budget is checked before anything is allocated
    /// ([`Error::MemoryBudget`]).
    pub fn with_config(
        agent_prior: GridMarginal<D>,
        object_priors: Vec<GridMarginal<D>>,
        sensor: ContactSensor,
        config: MlmfConfig,
    ) -> Result<Self> {
        if config.max_branches == 0 {
            return Err(Error::InvalidParameter {
                name: "max_branches",
                reason: "at least one branch must be kept".into(),
            });
        }
        let bytes = Exact::bytes_needed(agent_prior.grid(), object_priors.len(), sensor.radius());
        if bytes > u128::from(config.memory_budget) {
            return Err(Error::MemoryBudget {
                what: "the MLMF",
                bytes,
                budget: config.memory_budget,
            });
        }
        let mut exact = Exact::new(&agent_prior, &object_priors, sensor)?;
        let work = exact.take_work();
        let grid = agent_prior.grid();
        Ok(MeasurementMemoryFilter {
            grid,
            config,
            correlator: Correlator::new(grid),
            branches: vec![Branch {
                exact,
                log_prior: 0.0,
                path: 0,
            }],
            pruned: 0.0,
            work,
            map: std::sync::Arc::new(MapIndex::new(haptic_core::GridMap::empty(grid))),
            fresh: true,
            next_path: 1,
        })
    }

    /// The grid.
    pub fn grid(&self) -> Grid<D> {
        self.grid
    }

    /// The options.
    pub fn config(&self) -> MlmfConfig {
        self.config
    }

    /// Bytes held by the filter's buffers (all branches).
    pub fn memory_bytes(&self) -> usize {
        self.branches
            .iter()
            .map(|b| b.exact.memory_bytes())
            .sum::<usize>()
            + self.map.bytes()
            + std::mem::size_of::<Self>()
    }

    /// Distinct displacements in each object's memory (of the most probable branch).
    pub fn memory_entries(&self) -> Vec<usize> {
        self.best().exact.memory_entries()
    }

    /// Exact trajectories currently kept, each an exact memory of its own: 1 under
    /// deterministic measured motion; a commanded move splits a trajectory into one per
    /// displacement it realises (see [`MeasurementMemoryFilter::num_paths`]).
    pub fn num_branches(&self) -> usize {
        self.branches.len()
    }

    /// Noise paths currently kept (1 under deterministic motion, at most
    /// [`MlmfConfig::max_branches`]): the trajectories a deterministic commanded move splits
    /// a path into stay in that path.
    pub fn num_paths(&self) -> usize {
        let mut paths: Vec<u64> = self.branches.iter().map(|b| b.path).collect();
        paths.sort_unstable();
        paths.dedup();
        paths.len()
    }

    /// The share of the posterior each pruning of noise paths dropped, summed over every
    /// pruning so far (0 under deterministic motion): a measure of the approximation, not a
    /// probability (over many prunings it can exceed 1).
    pub fn pruned_mass(&self) -> f64 {
        self.pruned
    }

    /// Cells visited by the per-cell passes of every move and reading since the filter was made
    /// or restored, summed over its noise paths (object marginals are not counted): a count of
    /// the work that does not depend on the machine, for comparing the cost of steps across
    /// grid sizes, live regions and numbers of objects. Under deterministic motion a step
    /// visits `O(M |L| |B|)` cells, `|L|` the live region (see the crate docs on costs).
    pub fn cells_visited(&self) -> u64 {
        self.work
    }

    /// The measured displacement since the start, x first (of the most probable branch).
    pub fn displacement(&self) -> [i64; D] {
        self.best().exact.displacement()
    }

    fn best(&self) -> &Branch<D> {
        self.branches
            .iter()
            .max_by(|a, b| a.log_posterior().total_cmp(&b.log_posterior()))
            .expect("a filter always has a branch")
    }

    /// Mixture weights of the branches, normalised.
    fn weights(&self) -> Vec<f64> {
        let lp: Vec<f64> = self.branches.iter().map(Branch::log_posterior).collect();
        let z = haptic_core::logspace::log_sum_exp(&lp);
        lp.iter().map(|l| (l - z).exp()).collect()
    }

    fn mixture(&self, per_branch: impl Fn(&Exact<D>) -> Vec<f64>) -> Vec<f64> {
        if self.branches.len() == 1 {
            return per_branch(&self.branches[0].exact);
        }
        let mut out = vec![0.0; self.grid.len()];
        for (b, w) in self.branches.iter().zip(self.weights()) {
            for (o, v) in out.iter_mut().zip(per_branch(&b.exact)) {
                *o += w * v;
            }
        }
        out
    }

    fn wrap(&self, mass: Vec<f64>) -> GridMarginal<D> {
        GridMarginal::from_weights(self.grid, mass)
            .expect("the filter's marginals are normalised and non-empty")
    }

    /// Every object marginal, with a chosen correlation strategy.
    pub fn object_marginals_with(&self, how: Correlation) -> Vec<GridMarginal<D>> {
        self.mix_objects(how, None)
            .into_iter()
            .map(|mass| self.wrap(mass))
            .collect()
    }

    /// Mixture over branches of the object masses (`only`: just that object, the rest empty).
    fn mix_objects(&self, how: Correlation, only: Option<usize>) -> Vec<Vec<f64>> {
        if let [b] = self.branches.as_slice() {
            // One branch: its masses, weighed in place (`0 + w v`, as the sum below).
            let w = self.weights()[0];
            let mut out = b.exact.object_masses(how, &self.correlator, only);
            for v in out.iter_mut().flatten() {
                *v = 0.0 + w * *v;
            }
            return out;
        }
        let n = self.grid.len();
        let mut out: Vec<Vec<f64>> = (0..self.num_objects())
            .map(|m| {
                if only.is_none_or(|k| k == m) {
                    vec![0.0; n]
                } else {
                    Vec::new()
                }
            })
            .collect();
        for (b, w) in self.branches.iter().zip(self.weights()) {
            for (acc, mass) in
                out.iter_mut()
                    .zip(b.exact.object_masses(how, &self.correlator, only))
            {
                for (a, v) in acc.iter_mut().zip(mass) {
                    *a += w * v;
                }
            }
        }
        out
    }

    /// Runs a transactional step on every branch; branches it makes impossible are dropped,
    /// and if it makes every branch impossible the filter is left as it was. `zero_only`: the
    /// step fails only with [`Error::ZeroEvidence`] (moves and readings), so that no copy of
    /// the branches is needed to undo it.
    fn apply_to_branches(
        &mut self,
        zero_only: bool,
        mut step: impl FnMut(&mut Exact<D>) -> Result<()>,
    ) -> Result<()> {
        if self.branches.len() == 1 {
            let exact = &mut self.branches[0].exact;
            let r = step(exact);
            self.work += exact.take_work();
            return r;
        }
        if zero_only {
            return self.apply_to_branches_in_place(step);
        }
        let before = self.branches.clone();
        let mut first_err = None;
        let mut work = 0;
        self.branches.retain_mut(|b| {
            let r = step(&mut b.exact);
            work += b.exact.take_work();
            match r {
                Ok(()) => true,
                Err(e) => {
                    first_err.get_or_insert(e);
                    false
                }
            }
        });
        self.work += work;
        if self.branches.is_empty() {
            self.branches = before;
            return Err(first_err.unwrap_or(Error::ZeroEvidence {
                during: EvidenceSource::Measurement,
            }));
        }
        match first_err {
            Some(e) if !matches!(e, Error::ZeroEvidence { .. }) => {
                self.branches = before;
                Err(e)
            }
            _ => Ok(()),
        }
    }

    /// [`Self::apply_to_branches`] for a step that fails only with [`Error::ZeroEvidence`],
    /// leaving the branch unchanged: the branches it fails on are dropped once it is known to
    /// succeed on one.
    fn apply_to_branches_in_place(
        &mut self,
        mut step: impl FnMut(&mut Exact<D>) -> Result<()>,
    ) -> Result<()> {
        let mut ok = Vec::with_capacity(self.branches.len());
        let mut first_err = None;
        for b in &mut self.branches {
            let r = step(&mut b.exact);
            self.work += b.exact.take_work();
            debug_assert!(r.as_ref().is_ok() || matches!(r, Err(Error::ZeroEvidence { .. })));
            ok.push(r.is_ok());
            if let Err(e) = r {
                first_err.get_or_insert(e);
            }
        }
        if !ok.contains(&true) {
            return Err(first_err.unwrap_or(Error::ZeroEvidence {
                during: EvidenceSource::Measurement,
            }));
        }
        let mut kept = ok.into_iter();
        self.branches.retain(|_| kept.next().unwrap_or(false));
        Ok(())
    }

    fn noisy_predict(&mut self, mv: &GridMove<D>) -> Result<()> {
        let kernel = mv.noise.as_ref().expect("called with noise");
        // The taps once, on the stack: at most 3^D of them.
        let mut buf = [([0i64; D], 0.0); MAX_TAPS];
        let mut count = 0;
        for (slot, tap) in buf.iter_mut().zip(kernel.taps()) {
            *slot = tap;
            count += 1;
        }
        let taps = &buf[..count];
        let mut children = Vec::with_capacity(self.branches.len() * taps.len());
        let map = std::sync::Arc::clone(&self.map);
        let obstacles = map.obstacles();
        let mut paths = std::collections::HashMap::new();
        for b in &self.branches {
            // The shift first: paths it carries off the grid are dropped before any noise.
            let mut shifted = b.clone();
            let moved = shifted.exact.predict_on(mv.delta, obstacles);
            self.work += shifted.exact.take_work();
            if moved.is_err() {
                continue;
            }
            for (t, &(offset, k)) in taps.iter().enumerate() {
                let mut child = shifted.clone();
                let moved = child.exact.predict_on(offset, obstacles);
                self.work += child.exact.take_work();
                if moved.is_ok() {
                    child.log_prior += k.ln();
                    child.path = *paths.entry((b.path, t)).or_insert_with(|| {
                        self.next_path += 1;
                        self.next_path - 1
                    });
                    children.push(child);
                }
            }
        }
        self.adopt(children)
    }

    /// Makes the branches of a move the filter's, pruned; none left is [`Error::ZeroEvidence`]
    /// (the filter keeps the branches it had).
    fn adopt(&mut self, children: Vec<Branch<D>>) -> Result<()> {
        if children.is_empty() {
            return Err(Error::ZeroEvidence {
                during: EvidenceSource::Motion,
            });
        }
        self.branches = children;
        self.prune();
        Ok(())
    }

    /// Keeps the `max_branches` noise paths of highest posterior weight (each with all its
    /// trajectories).
    fn prune(&mut self) {
        if self.branches.len() <= self.config.max_branches {
            return;
        }
        let paths = self.num_paths();
        if paths <= self.config.max_branches {
            return;
        }
        if paths < self.branches.len() {
            return self.prune_paths();
        }
        self.branches
            .sort_by(|a, b| b.log_posterior().total_cmp(&a.log_posterior()));
        let w = self.weights();
        self.pruned += w[self.config.max_branches..].iter().sum::<f64>();
        self.branches.truncate(self.config.max_branches);
    }

    /// [`Self::prune`] when some noise path holds several trajectories: the paths are ranked
    /// by their summed posterior weight.
    fn prune_paths(&mut self) {
        let w = self.weights();
        let mut by_path: std::collections::HashMap<u64, f64> = std::collections::HashMap::new();
        for (b, &w) in self.branches.iter().zip(&w) {
            *by_path.entry(b.path).or_insert(0.0) += w;
        }
        let mut ranked: Vec<(u64, f64)> = by_path.into_iter().collect();
        ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        self.pruned += ranked[self.config.max_branches..]
            .iter()
            .map(|p| p.1)
            .sum::<f64>();
        let kept: std::collections::HashSet<u64> = ranked[..self.config.max_branches]
            .iter()
            .map(|p| p.0)
            .collect();
        self.branches.retain(|b| kept.contains(&b.path));
    }
}

impl<const D: usize> Belief<D> for MeasurementMemoryFilter<D> {
    type State = Cell<D>;

    fn frame(&self) -> haptic_core::GridFrame<D> {
        haptic_core::GridFrame::unit(self.grid)
    }

    fn map_estimate(&self) -> Cell<D> {
        self.marginal().map_cell()
    }

    fn entropy(&self) -> f64 {
        self.marginal().entropy()
    }

    fn log_evidence(&self) -> f64 {
        let lp: Vec<f64> = self.branches.iter().map(Branch::log_posterior).collect();
        haptic_core::logspace::log_sum_exp(&lp)
    }

    fn marginal(&self) -> GridMarginal<D> {
        self.wrap(self.mixture(Exact::agent_mass))
    }
}

impl<const D: usize> SlamBelief<D> for MeasurementMemoryFilter<D> {
    fn num_objects(&self) -> usize {
        self.branches[0].exact.num_objects()
    }

    fn object_marginal(&self, index: usize) -> Result<GridMarginal<D>> {
        if index >= self.num_objects() {
            return Err(Error::NoSuchObject {
                index,
                count: self.num_objects(),
            });
        }
        let mass = self
            .mix_objects(self.config.correlation, Some(index))
            .swap_remove(index);
        Ok(self.wrap(mass))
    }

    fn object_marginals(&self) -> Result<Vec<GridMarginal<D>>> {
        Ok(self.object_marginals_with(self.config.correlation))
    }
}

impl<const D: usize> BayesFilter<D> for MeasurementMemoryFilter<D> {
    type Control = GridMove<D>;
    type Measurement = Reading<D>;

    /// A move under its [`MotionModel`]: the displacement, then the noise kernel if any (see
    /// the crate docs on noise paths, known maps and commanded moves). A measured move errors
    /// with [`Error::ZeroEvidence`] when every hypothesis would leave the grid or land on an
    /// occupied cell, a commanded one with [`Error::MemoryBudget`] when its trajectories would
    /// not fit the budget; in each case the filter is unchanged.
    fn predict(&mut self, mv: &GridMove<D>) -> Result<()> {
        if mv.is_identity() {
            return Ok(());
        }
        self.fresh = false;
        if mv.model == MotionModel::Commanded {
            return self.commanded_predict(mv);
        }
        if mv.is_deterministic() {
            let map = std::sync::Arc::clone(&self.map);
            return self.apply_to_branches(true, |e| e.predict_on(mv.delta, map.obstacles()));
        }
        self.noisy_predict(mv)
    }

    /// A reading of every object's contact and of the walls. Errors with
    /// [`Error::ShapeMismatch`] unless there is one contact entry per object, and with
    /// [`Error::ZeroEvidence`] when the reading is impossible, the filter unchanged.
    fn update(&mut self, reading: &Reading<D>) -> Result<()> {
        reading.ensure_objects(self.num_objects())?;
        self.fresh = false;
        let map = std::sync::Arc::clone(&self.map);
        self.apply_to_branches(true, |e| e.update_on(reading, map.walls()))?;
        self.prune();
        Ok(())
    }

    /// An agent-only measurement model (a known map's features, say), `ln p(z | A_t)` at the
    /// agent's current cell. NaN or `+inf` is [`Error::InvalidLikelihood`] (naming the agent's
    /// cell index), evidence impossible everywhere [`Error::ZeroEvidence`], log-likelihoods so
    /// large (near `f64::MAX`) that the log evidence would overflow [`Error::InvalidParameter`];
    /// in each case the filter is unchanged.
    fn update_log_likelihood<L>(&mut self, likelihood: &L) -> Result<()>
    where
        L: LogLikelihood<Cell<D>> + Sync + ?Sized,
    {
        self.fresh = false;
        self.apply_to_branches(false, |e| e.update_agent(likelihood))
    }
}

/// A scenario's step is the move (under its motion model, on the filter's map), then the
/// reading, by the filter's own sensor (`sensor` is not used).
impl<const D: usize> haptic_core::replay::ScenarioStep<D> for MeasurementMemoryFilter<D> {
    fn apply_step(
        &mut self,
        step: &haptic_core::replay::Step<D>,
        _sensor: ContactSensor,
    ) -> Result<()> {
        self.predict(&step.motion)?;
        self.update(&step.reading)
    }
}
