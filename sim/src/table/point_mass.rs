//! The table search on a point-mass belief over a cubic volume of 1 cm cells
//! ([`PointMassTableSearch`]).

use super::slide_among;
use super::world::ON_FACE;
use crate::{Error, Result};
use haptic_core::sensing::{AxisBox, BoxWorld, FeatureField, FeatureSensor, FeatureVector};
use haptic_core::{BayesFilter, Cell, Grid3, GridFrame, GridMarginal, Point3, Vector3};
use haptic_pmf::{PmfConfig, PointMassFilter};
use haptic_policy::compress::{Compress, CompressConfig, Compressor};
use haptic_policy::control::{ControlConfig, GmmPolicy};
use haptic_policy::gmm::Gmm;
use haptic_policy::random::gaussian3;
use haptic_policy::{BeliefFeatures, Policy, SpeedLaw};
use nalgebra::{DMatrix, DVector};
use rand::Rng;

const CELL: f64 = PointMassTableSearch::CELL;
const NOISE: f64 = PointMassTableSearch::NOISE;

/// The closed loop of the table search on a point-mass belief (thesis, sections 3.4 and
/// 3.5.3), in a cubic volume of `side`³ cells of 1 cm: a hand that feels the table's
/// features, a [`PointMassFilter`] over its position updated through a [`FeatureField`], the
/// belief compressed to `(x_map, U)`, and a [`GmmPolicy`] that turns it into the next
/// displacement.
///
/// ## The scene
/// The scene of `examples/table_localisation_3d.rs`: a table about `0.74 side` by `0.5 side`
/// cells whose top is at `0.4 side` cells, its top, edges and corners on cell centres (it
/// reaches below the volume, so its lower edges are never felt); the hand starts over the
/// table, `0.24 side` cells above its top; the prior is uniform over every cell at or above
/// the top's height. The hand moves through the table's physics (it slides along every face
/// it meets, as in [`TableTask::slide`](super::TableTask::slide) with the table as the only
/// solid) and stays among the cell centres of the volume; a hand that touches the top keeps
/// to it (it is not carried past the top's edges), standing in for the compliant low-level
/// control of section 3.5.3.
///
/// ## One step ([`PointMassTableSearch::step`])
/// 1. The hand moves by the last command (zero at the start) and the filter predicts with
///    the measured displacement: the true one plus Gaussian noise of
///    [`PointMassTableSearch::NOISE`] per axis (the filter's `sigma0` is the same).
/// 2. The hand senses the feature vector where it is (eq. 3.3, noise-free, range
///    [`PointMassTableSearch::BETA`]), and the filter multiplies by its likelihood `1 - JSD`
///    at every cell, from the field ([`FeatureField::likelihoods_into`],
///    [`PointMassFilter::update_likelihoods`]): the posterior of the reading evaluated cell by
///    cell, to rounding.
/// 3. The belief is compressed to its MAP cell and differential entropy
///    ([`Compress::compress_with`]).
/// 4. The GMM policy gives the next displacement from the compressed belief and the
///    direction of the hand's last actual displacement ([`Policy::velocity`]).
///
/// The step's one allocation is the field's table of a likelihood per distinct expected
/// vector (a few thousand). The belief drops, after each update, the cells below `1e-200` of
/// its largest ([`PmfConfig::prune_below`]), which moves at most `1e-200` of the peak per
/// cell: that keeps the tails of a belief that has been sharp for hundreds of steps far above
/// the masses (below about `2e-292`) whose products with a likelihood can leave the normal
/// range of `f64`, where Bayes' rule goes to log space, one logarithm and two exponentials a
/// cell (measured at 50³: 0.8 ms a step with the pruning, 2.3 ms without it once the hand
/// rests at the corner).
///
/// The policy is a fixed three-component mixture over `[direction, x_map, U]` that does what
/// the example's scripted hand does: lower the hand while the belief is as spread as the
/// prior, slide along `+y` once it is on the top, follow the back edge along `+x` once it is
/// on the edge. Its speed law (eq. 3.14, gain 0.5 per step, at most 1 cm a step) heads for
/// the back right corner of the top and stops there, so that a run reaches a steady state
/// and can be stepped for as long as a benchmark needs.
///
/// ```
/// use haptic_sim::table::PointMassTableSearch;
/// use rand::SeedableRng;
///
/// let mut search = PointMassTableSearch::new(16)?;
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
/// let first = search.step(&mut rng)?;
/// for _ in 0..60 {
///     search.step(&mut rng)?;
/// }
/// let last = search.step(&mut rng)?;
/// // The belief has shrunk from the volume above the table to a few cells at the corner.
/// assert!(last.belief.entropy < first.belief.entropy - 4.0);
/// assert!((last.hand - search.goal()).norm() < 0.015);
/// # Ok::<(), haptic_sim::Error>(())
/// ```
#[derive(Clone, Debug)]
pub struct PointMassTableSearch {
    table: AxisBox<3>,
    /// The box of cell centres: the hand stays in it.
    room: AxisBox<3>,
    start: Point3,
    goal: Point3,
    prior: GridMarginal<3>,
    config: PmfConfig,
    field: FeatureField<3>,
    filter: PointMassFilter<3>,
    compressor: Compressor<3>,
    policy: GmmPolicy<3>,
    /// The likelihood of the last reading at every cell.
    likelihood: Vec<f64>,
    hand: Point3,
    command: Vector3,
    direction: Vector3,
    steps: usize,
}

/// The table scene of [`PointMassTableSearch`] (and of `examples/table_localisation_3d.rs`) in
/// a cube of `side`³ cells of [`PointMassTableSearch::CELL`]: a table about `0.74 side` by
/// `0.5 side` cells whose top is at `0.4 side` cells, its top, edges and corners on cell
/// centres (it reaches below the volume, so its lower edges are never felt), and a start
/// `0.24 side` cells above the top.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TableScene {
    /// The side of the cube, in cells.
    pub side: usize,
    /// The grid of the cube and its cells in the world, the origin at a corner.
    pub frame: GridFrame<3>,
    /// The table, in metres.
    pub table: AxisBox<3>,
    /// The cell layer of the table's top.
    pub top_layer: usize,
    /// Where the hand starts, in metres.
    pub start: Point3,
}

impl TableScene {
    /// The scene in a cube of `side`³ cells (at least 2; see the type docs).
    pub fn new(side: usize) -> Result<Self> {
        if side < 2 {
            return Err(Error::InvalidParameter {
                name: "side",
                reason: format!("a table scene needs at least 2 cells per side, got {side}"),
            });
        }
        let n = side as f64;
        let frame = GridFrame::new(Grid3::new(side, side, side)?, CELL, Point3::origin())?;
        let centre = |cells: f64| (cells.floor() + 0.5) * CELL;
        let (x0, y0, top) = (centre(0.13 * n), centre(0.25 * n), centre(0.4 * n));
        let extent = n * CELL;
        let table = AxisBox::new(
            Point3::new(x0, y0, -extent),
            Point3::new(extent - x0, extent - y0, top),
        )?;
        let start = Point3::new(
            centre(0.4 * n),
            centre(0.45 * n),
            top + (0.24 * n).floor() * CELL,
        );
        Ok(TableScene {
            side,
            frame,
            table,
            top_layer: (0.4 * n).floor() as usize,
            start,
        })
    }
}

/// What one [`PointMassTableSearch::step`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TableSearchStep {
    /// The true hand after the move, in metres.
    pub hand: Point3,
    /// The feature vector sensed there.
    pub sensed: FeatureVector,
    /// The belief after the update, compressed: `x_map` and `U` (nats).
    pub belief: BeliefFeatures<3>,
    /// The displacement the filter predicted with: the hand's true displacement plus the
    /// measurement noise, in metres.
    pub measured: Vector3,
    /// The displacement the policy commands for the next step, in metres.
    pub command: Vector3,
}

impl PointMassTableSearch {
    /// The side of a cell, in metres.
    pub const CELL: f64 = 0.01;
    /// The sensing range `beta` (eq. 3.3), per metre: a feature 1 cm away is felt with
    /// probability `exp(-9)`, about `1.2e-4`.
    pub const BETA: f64 = 300.0;
    /// The standard deviation of the displacement measurement per axis and step, in metres
    /// (1 mm); also the motion noise `sigma0` of the belief.
    pub const NOISE: f64 = 0.001;
    /// How close above the table top the hand touches it, in metres (1 mm: it feels the top
    /// with probability 0.91 there); a hand that touches the top keeps to it.
    pub const TOUCH: f64 = 0.001;
    /// The smallest side, in cells: below it the table's rounding to cell centres degenerates.
    pub const MIN_SIDE: usize = 12;
    /// The largest side, in cells (16.8 million cells, about 0.8 GB of buffers).
    pub const MAX_SIDE: usize = 256;

    /// The search in a volume of `side`³ cells of 1 cm (see the type docs), at the start of a
    /// run. `side` must lie in [`Self::MIN_SIDE`]`..=`[`Self::MAX_SIDE`]. The feature field is
    /// computed here, once (about 17 ms at 50³ on one core).
    pub fn new(side: usize) -> Result<Self> {
        if !(Self::MIN_SIDE..=Self::MAX_SIDE).contains(&side) {
            return Err(Error::InvalidParameter {
                name: "side",
                reason: format!(
                    "must be {} to {} cells, got {side}",
                    Self::MIN_SIDE,
                    Self::MAX_SIDE
                ),
            });
        }
        let TableScene {
            frame,
            table,
            top_layer,
            start,
            ..
        } = TableScene::new(side)?;
        let room = AxisBox::new(
            Point3::new(0.5 * CELL, 0.5 * CELL, 0.5 * CELL),
            frame.world_from_cell(Cell::at([side - 1; 3])),
        )?;
        let prior = GridMarginal::uniform_box(
            frame.grid(),
            Cell::at([0, 0, top_layer]),
            Cell::at([side - 1; 3]),
        )?;
        let config = PmfConfig {
            sigma0: NOISE,
            prune_below: Some(1e-200),
            ..PmfConfig::default()
        };
        let sensor = FeatureSensor::new(BoxWorld::new(vec![table]), Self::BETA)?;
        let field = FeatureField::new(&sensor, frame)?;
        let filter = PointMassFilter::new(frame, prior.clone(), config)?;
        let goal = table.max();
        let u_prior = haptic_core::logspace::entropy(prior.mass()) + 3.0 * CELL.ln();
        let speed = SpeedLaw::new(goal, 0.5, 0.0, CELL)?;
        let policy = GmmPolicy::new(
            mixture(&table, side as f64 * CELL, u_prior)?,
            speed,
            ControlConfig::default(),
        )?;
        let likelihood = haptic_core::try_zeroed(frame.grid().len(), "feature likelihoods")?;
        Ok(PointMassTableSearch {
            table,
            room,
            start,
            goal,
            prior,
            config,
            field,
            filter,
            compressor: Compressor::new(CompressConfig::default())?,
            policy,
            likelihood,
            hand: start,
            command: Vector3::zeros(),
            direction: Vector3::zeros(),
            steps: 0,
        })
    }

    /// One step of the loop (see the type docs): move and predict, sense and update through
    /// the feature field, compress, and the policy's next command. Errors: a belief that loses
    /// every hypothesis ([`haptic_core::Error::ZeroEvidence`]; not seen in this scene at any
    /// size or seed tried); the step is then left unfinished, and
    /// [`PointMassTableSearch::restart`] starts over.
    pub fn step<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Result<TableSearchStep> {
        let next = self.slide(self.hand, self.command);
        let moved = next - self.hand;
        let measured = moved + gaussian3(rng, Vector3::repeat(NOISE));
        self.filter.predict(&measured)?;
        self.hand = next;
        let sensed = self.field.sensor().expected(next);
        self.field.likelihoods_into(&sensed, &mut self.likelihood)?;
        self.filter.update_likelihoods(&self.likelihood)?;
        let belief = self.filter.compress_with(&mut self.compressor)?;
        let norm = moved.norm();
        if norm > ON_FACE {
            self.direction = moved / norm;
        }
        let mut rng = rng;
        self.command = self.policy.velocity(&belief, &self.direction, &mut rng)?;
        self.steps += 1;
        Ok(TableSearchStep {
            hand: next,
            sensed,
            belief,
            measured,
            command: self.command,
        })
    }

    /// The hand's physics: `from` moved by `delta` through [`slide_among`] with the table as
    /// the only solid, among the cell centres of the volume; a hand on the table top (within
    /// [`Self::TOUCH`] above it) keeps to it: its move is clamped to the top's footprint and
    /// never goes below the top.
    fn slide(&self, from: Point3, delta: Vector3) -> Point3 {
        let (lo, hi) = (self.table.min(), self.table.max());
        let on_top = (-ON_FACE..=Self::TOUCH).contains(&(from.z - hi.z))
            && (0..2).all(|k| lo[k] - ON_FACE <= from[k] && from[k] <= hi[k] + ON_FACE);
        let mut p = slide_among(&[self.table], &self.room, from, delta);
        if on_top {
            for k in 0..2 {
                p[k] = p[k].clamp(lo[k], hi[k]);
            }
            p.z = p.z.max(hi.z);
        }
        p
    }

    /// Starts a new run: the hand back at the start, the belief at the prior, the policy and
    /// the command reset.
    pub fn restart(&mut self) -> Result<()> {
        self.filter = PointMassFilter::new(self.field.frame(), self.prior.clone(), self.config)?;
        self.policy.reset();
        self.hand = self.start;
        self.command = Vector3::zeros();
        self.direction = Vector3::zeros();
        self.steps = 0;
        Ok(())
    }

    /// The belief.
    pub fn filter(&self) -> &PointMassFilter<3> {
        &self.filter
    }

    /// The feature field of the table on the belief's grid (and its sensor).
    pub fn field(&self) -> &FeatureField<3> {
        &self.field
    }

    /// The frame of the belief's grid.
    pub fn frame(&self) -> GridFrame<3> {
        self.field.frame()
    }

    /// The table.
    pub fn table(&self) -> AxisBox<3> {
        self.table
    }

    /// Where the policy heads for: the back right corner of the table top.
    pub fn goal(&self) -> Point3 {
        self.goal
    }

    /// The true hand.
    pub fn hand(&self) -> Point3 {
        self.hand
    }

    /// The displacement commanded for the next step.
    pub fn command(&self) -> Vector3 {
        self.command
    }

    /// The steps taken since the start of the run.
    pub fn steps(&self) -> usize {
        self.steps
    }
}

/// The policy mixture over `[direction (3), x_map (3), U]`: lower the hand while the belief is
/// as spread as the prior (`u_prior`), slide along `+y` once it is on the top (the entropy of
/// the top's cells), follow the back edge along `+x` once it is on it (the entropy of the
/// edge's cells).
fn mixture(table: &AxisBox<3>, extent: f64, u_prior: f64) -> Result<Gmm> {
    let (lo, hi) = (table.min(), table.max());
    let (cx, cy, top) = (0.5 * (lo.x + hi.x), 0.5 * (lo.y + hi.y), hi.z);
    let cell_entropy = 3.0 * CELL.ln();
    let (width, depth) = ((hi.x - lo.x) / CELL, (hi.y - lo.y) / CELL);
    let u_top = (width * depth).ln() + cell_entropy;
    let u_edge = width.ln() + cell_entropy;
    let component = |dir: [f64; 3], pos: [f64; 3], u: f64| {
        DVector::from_vec(vec![dir[0], dir[1], dir[2], pos[0], pos[1], pos[2], u])
    };
    let cov = |pos: [f64; 3]| {
        DMatrix::from_diagonal(&DVector::from_vec(vec![
            0.01,
            0.01,
            0.01,
            pos[0] * pos[0],
            pos[1] * pos[1],
            pos[2] * pos[2],
            1.0,
        ]))
    };
    let s = extent;
    Gmm::new(
        vec![1.0 / 3.0; 3],
        vec![
            component([0.0, 0.0, -1.0], [cx, cy, top + 0.25 * s], u_prior),
            component([0.0, 1.0, 0.0], [cx, cy, top], u_top),
            component([1.0, 0.0, 0.0], [cx, hi.y, top], u_edge),
        ],
        vec![
            cov([0.3 * s, 0.3 * s, 0.1 * s]),
            cov([0.25 * s, 0.25 * s, 0.5 * CELL]),
            cov([0.25 * s, CELL, 0.5 * CELL]),
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::{Belief, LogLikelihood};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The largest difference between two beliefs, relative to the larger mass of each cell,
    /// over the cells above `floor` times the peak; and the largest absolute difference below.
    fn differences(fast: &[f64], slow: &[f64], floor: f64) -> (f64, f64) {
        let peak = slow.iter().copied().fold(0.0, f64::max);
        let (mut relative, mut absolute) = (0.0f64, 0.0f64);
        for (a, b) in fast.iter().zip(slow) {
            let big = a.max(*b);
            if big > floor * peak {
                relative = relative.max((a - b).abs() / big);
            } else {
                absolute = absolute.max((a - b).abs());
            }
        }
        (relative, absolute)
    }

    #[test]
    fn the_step_is_the_update_cell_by_cell() {
        // The search's belief against the same filter driven with the same measured
        // displacements and the reading evaluated at every cell centre (`FeatureReading`
        // through `update_log_likelihood`, as the example did before the field), and against
        // the field's log-likelihoods through `update_log_likelihoods`, which is that
        // evaluation bit for bit.
        for side in [12, 16] {
            let mut search = PointMassTableSearch::new(side).unwrap();
            let mut slow = search.filter().clone();
            let mut exact = search.filter().clone();
            let sensor = search.field().sensor().clone();
            let mut logs = vec![0.0; search.field().len()];
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            let mut worst = 0.0f64;
            let mut felt = std::collections::HashSet::new();
            for step in 0..40 {
                let s = search.step(&mut rng).unwrap();
                slow.predict(&s.measured).unwrap();
                slow.update_log_likelihood(&sensor.reading(s.sensed))
                    .unwrap();
                exact.predict(&s.measured).unwrap();
                search
                    .field()
                    .log_likelihoods_into(&s.sensed, &mut logs)
                    .unwrap();
                exact.update_log_likelihoods(&logs).unwrap();
                assert_eq!(exact.mass(), slow.mass(), "side {side}, step {step}");
                assert_eq!(exact.log_evidence(), slow.log_evidence());
                // The pruning at 1e-200 of the peak may cut a cell in one and not the other.
                let (relative, absolute) = differences(search.filter().mass(), slow.mass(), 1e-190);
                assert!(relative <= 1e-12, "side {side}, step {step}: {relative:e}");
                assert!(absolute <= 1e-190, "side {side}, step {step}: {absolute:e}");
                let ev = (search.filter().log_evidence() - slow.log_evidence()).abs();
                assert!(ev <= 1e-12 * slow.log_evidence().abs().max(1.0), "{ev:e}");
                assert_eq!(s.belief.map, slow.map_estimate());
                worst = worst.max(relative);
                felt.insert(haptic_core::sensing::Feature::strongest(&s.sensed));
            }
            // The run went through air, the top, the edge and the corner's neighbourhood.
            assert!(felt.len() >= 3, "{felt:?}");
            assert!(search.filter().entropy() < 4.0);
            println!("side {side}: the largest relative difference is {worst:e}");
            // The reading at a cell centre, as `FeatureReading` gives it.
            let frame = search.frame();
            let c = frame.grid().cell_inside(7);
            let y = [0.0, 1.0, 1.0, 0.0];
            search.field().log_likelihoods_into(&y, &mut logs).unwrap();
            assert_eq!(
                logs[7],
                sensor.reading(y).log_likelihood(&frame.world_from_cell(c))
            );
        }
    }

    #[test]
    fn a_long_run_reaches_the_corner_and_stays() {
        for (side, seed) in [(12, 1), (16, 2), (21, 3)] {
            let mut search = PointMassTableSearch::new(side).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let first = search.step(&mut rng).unwrap();
            assert!(first.measured.norm() < 0.01);
            for _ in 0..300 {
                let s = search.step(&mut rng).unwrap();
                assert!(search.room.contains(s.hand) && !search.table.interior_contains(s.hand));
            }
            let last = search.step(&mut rng).unwrap();
            assert!(
                (last.hand - search.goal()).norm() < 0.015,
                "{:?}",
                last.hand
            );
            assert!((last.belief.map - search.goal()).norm() < 0.015);
            assert!(last.belief.entropy < first.belief.entropy - 4.0);
            assert_eq!(search.steps(), 302);
            // A new run starts from the prior, at the start.
            search.restart().unwrap();
            assert_eq!(search.steps(), 0);
            assert_eq!(search.command(), Vector3::zeros());
            assert_eq!(search.hand(), search.start);
            assert_eq!(search.filter().mass(), search.prior.mass());
        }
    }

    #[test]
    fn sides_are_checked() {
        for side in [0, 11, 257] {
            assert!(matches!(
                PointMassTableSearch::new(side),
                Err(Error::InvalidParameter { name: "side", .. })
            ));
        }
        let search = PointMassTableSearch::new(12).unwrap();
        assert_eq!(search.frame().grid().len(), 12 * 12 * 12);
        assert_eq!(search.goal(), search.table().max());
        assert_eq!(search.field().len(), 12 * 12 * 12);
    }
}
