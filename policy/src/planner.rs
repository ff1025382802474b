//! An information-seeking planner for search and mapping by touch on a 2D grid: an agent that
//! is unsure of its own position looks for objects with a binary contact sensor, tracked by
//! any [`SlamBelief`] (the MLMF, the joint histogram).
//!
//! Each step the planner values places to touch by the expected information of the readings
//! there (the mutual information of a binary reading with the contact, section 3.5.2's
//! information gain for the contact sensor of chapter 4) per step of travel, and takes one
//! step towards the best place.
//!
//! ```
//! use haptic_core::{Cell, ContactSensor, Grid2, GridMarginal};
//! use haptic_policy::InformationSeeking;
//! use rand::SeedableRng;
//!
//! let grid = Grid2::new(24, 16)?;
//! let sensor = ContactSensor::new(1, 0.9, 0.02)?;
//! let mut planner = InformationSeeking::new(grid, sensor, 1, 8)?;
//! // The agent knows where it is; the object is somewhere on the right.
//! let agent = GridMarginal::delta(grid, Cell::new(4, 8))?;
//! let object = GridMarginal::uniform_box(grid, Cell::new(18, 6), Cell::new(21, 10))?;
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
//! let mv = planner.choose_from_marginals(&agent, &[object], &[false], &mut rng)?;
//! assert_eq!(mv.dx(), 1); // towards the object
//! # Ok::<(), haptic_policy::Error>(())
//! ```

use haptic_core::{Cell, ContactSensor, Grid2, GridMarginal, GridMove, SlamBelief, Wall};
use rand::{Rng, RngExt};

use crate::error::{Error, Result};

/// Binary entropy in nats.
fn h2(p: f64) -> f64 {
    haptic_core::logspace::entropy(&[p, 1.0 - p])
}

/// The expected information (nats) of one binary contact reading about whether the contact is
/// there, when it is there with probability `p`: the mutual information
/// `H(p_d p + p_f (1 - p)) - p H(p_d) - (1 - p) H(p_f)`, `H` the binary entropy, `p_d` and
/// `p_f` the sensor's detection and false-alarm probabilities. It is 0 at `p = 0` and
/// `p = 1`, and largest near `p = 1/2`.
pub fn reading_information(sensor: &ContactSensor, p: f64) -> f64 {
    let (pd, pf) = (sensor.p_detect(), sensor.p_false());
    (h2(pd * p + pf * (1.0 - p)) - (p * h2(pd) + (1.0 - p) * h2(pf))).max(0.0)
}

/// The information-seeking planner of the search-and-map job.
///
/// It looks at every displacement `d` within `reach` cells (Chebyshev) of the agent, and at the
/// single best place anywhere to touch an unfound object (the most footprint mass of unfound
/// objects per step of travel). For each `d`, from the agent's most likely hypotheses (at most
/// [`InformationSeeking::HYPOTHESES`] cells) and each unfound object's marginal, it predicts
/// the probability of touching that object and each of the four walls after moving by `d`,
/// and values `d` by the summed [`reading_information`] of those readings, times the
/// fraction of the hypotheses' mass that stays on the grid, per step of travel
/// (`max(|dx|, |dy|)`). The agent takes one step (a king move) towards the best `d`.
///
/// Touches where an unfound object is likely are worth most (seeking the object); wall readings
/// are worth most where the agent is unsure of its own position (localising itself). A step
/// that undoes the last one is worth 10% less, and ties are broken at random (a `1e-9` jitter
/// from the generator), so a seeded generator gives a reproducible run.
#[derive(Clone, Debug, PartialEq)]
pub struct InformationSeeking {
    grid: Grid2,
    sensor: ContactSensor,
    reach: i64,
    /// Per object, per cell: the probability that the object lies within the footprint.
    near: Vec<Vec<f64>>,
    /// A summed-area table of one marginal, `(width + 1) x (height + 1)`.
    prefix: Vec<f64>,
    last: (i64, i64),
}

impl InformationSeeking {
    /// How many agent hypotheses the planner looks at.
    pub const HYPOTHESES: usize = 64;

    /// A planner on `grid` for `objects` objects sensed by `sensor`, looking `reach >= 1`
    /// cells ahead (a reach past the grid's largest extent looks at no more places than that
    /// extent).
    pub fn new(grid: Grid2, sensor: ContactSensor, objects: usize, reach: i64) -> Result<Self> {
        if reach < 1 {
            return Err(Error::InvalidParameter {
                name: "reach",
                reason: format!("must be at least 1 cell, got {reach}"),
            });
        }
        // No hypothesis stays on the grid past its largest extent: clamping changes nothing.
        let reach = reach.min(grid.width().max(grid.height()) as i64);
        Ok(InformationSeeking {
            grid,
            sensor,
            reach,
            near: vec![vec![0.0; grid.len()]; objects],
            prefix: vec![0.0; (grid.width() + 1) * (grid.height() + 1)],
            last: (0, 0),
        })
    }

    /// The grid.
    pub fn grid(&self) -> Grid2 {
        self.grid
    }

    /// The number of objects planned for.
    pub fn num_objects(&self) -> usize {
        self.near.len()
    }

    /// Forgets the last step (call before a new run).
    pub fn reset(&mut self) {
        self.last = (0, 0);
    }

    /// The next move (one king step, or no move when nothing is worth anything) for a SLAM
    /// belief, `found[m]` saying whether object `m` is found already (found objects are not
    /// sought).
    pub fn choose<B, R>(&mut self, belief: &B, found: &[bool], rng: &mut R) -> Result<GridMove>
    where
        B: SlamBelief<2> + ?Sized,
        R: Rng + ?Sized,
    {
        let agent = belief.agent_marginal();
        let objects = belief.object_marginals()?;
        self.choose_from_marginals(&agent, &objects, found, rng)
    }

    /// [`InformationSeeking::choose`] from the marginals themselves (when the caller has
    /// them already): the agent's, and one per object.
    pub fn choose_from_marginals<R: Rng + ?Sized>(
        &mut self,
        agent: &GridMarginal,
        objects: &[GridMarginal],
        found: &[bool],
        rng: &mut R,
    ) -> Result<GridMove> {
        if objects.len() != self.near.len() || found.len() != self.near.len() {
            return Err(Error::InvalidData {
                what: "information-seeking plan",
                reason: format!(
                    "planned for {} objects, got {} marginals and {} found flags",
                    self.near.len(),
                    objects.len(),
                    found.len()
                ),
            });
        }
        self.grid.ensure_same(&agent.grid())?;
        for o in objects {
            self.grid.ensure_same(&o.grid())?;
        }
        let sensor = self.sensor;
        let info = |p: f64| reading_information(&sensor, p);
        let unfound: Vec<usize> = (0..objects.len()).filter(|&m| !found[m]).collect();
        for &m in &unfound {
            self.box_filter(objects[m].mass(), m);
        }
        // The agent's most likely cells.
        let mut hyp: Vec<(f64, Cell)> = agent
            .mass()
            .iter()
            .enumerate()
            .filter(|p| *p.1 > 0.0)
            .map(|(i, &p)| (p, self.grid.cell_inside(i)))
            .collect();
        hyp.sort_by(|a, b| b.0.total_cmp(&a.0));
        hyp.truncate(Self::HYPOTHESES);
        // Candidates: every displacement within reach, and the single best place anywhere to
        // touch an unfound object (most footprint mass per step of travel).
        let here = agent.map_cell();
        let side = 2 * self.reach as usize + 1;
        let mut candidates: Vec<(i64, i64)> = Vec::with_capacity(side * side + 1);
        for dy in -self.reach..=self.reach {
            for dx in -self.reach..=self.reach {
                if (dx, dy) != (0, 0) {
                    candidates.push((dx, dy));
                }
            }
        }
        if !unfound.is_empty() {
            let mut far = (0.0, here);
            for c in self.grid.cells() {
                let i = self.grid.index_inside(c);
                let mass: f64 = unfound.iter().map(|&m| self.near[m][i]).sum();
                let value = mass / (1.0 + here.chebyshev(c) as f64);
                if value > far.0 {
                    far = (value, c);
                }
            }
            let d = (
                far.1.x() as i64 - here.x() as i64,
                far.1.y() as i64 - here.y() as i64,
            );
            if d.0.abs().max(d.1.abs()) > self.reach {
                candidates.push(d);
            }
        }
        let mut best = (f64::NEG_INFINITY, (0, 0));
        let mut touch = vec![0.0; unfound.len()];
        for &(dx, dy) in &candidates {
            let (mut kept, mut total) = (0.0, 0.0);
            touch.iter_mut().for_each(|t| *t = 0.0);
            let mut walls = [0.0; 4];
            for &(p, a) in &hyp {
                total += p;
                let Some(t) = self.grid.offset(a, [dx, dy]) else {
                    continue;
                };
                kept += p;
                let ti = self.grid.index_inside(t);
                for (k, &m) in unfound.iter().enumerate() {
                    touch[k] += p * self.near[m][ti];
                }
                for (w, wall) in Wall::all(2).enumerate() {
                    if self.grid.touches(t, wall) {
                        walls[w] += p;
                    }
                }
            }
            if kept <= 0.0 {
                continue;
            }
            let gain: f64 = touch.iter().map(|t| info(t / kept)).sum::<f64>()
                + walls.iter().map(|w| info(w / kept)).sum::<f64>();
            let steps = dx.abs().max(dy.abs()) as f64;
            let mut value = gain * (kept / total) / steps;
            // Prefer not to undo the last step, and break ties at random.
            if (dx.signum(), dy.signum()) == (-self.last.0, -self.last.1) {
                value *= 0.9;
            }
            value += 1e-9 * rng.random::<f64>();
            if value > best.0 {
                best = (value, (dx.signum(), dy.signum()));
            }
        }
        self.last = best.1;
        Ok(GridMove::shift(best.1.0, best.1.1))
    }

    /// `near[m](a)`: the mass of `p` over the footprint square around `a`, by a summed-area
    /// table.
    fn box_filter(&mut self, p: &[f64], m: usize) {
        let (w, h) = (self.grid.width(), self.grid.height());
        let r = self.sensor.radius();
        let pw = w + 1;
        for y in 0..h {
            let mut row = 0.0;
            for x in 0..w {
                row += p[y * w + x];
                self.prefix[(y + 1) * pw + x + 1] = self.prefix[y * pw + x + 1] + row;
            }
        }
        for y in 0..h {
            let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
            for x in 0..w {
                let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
                let s = self.prefix[y1 * pw + x1]
                    - self.prefix[y0 * pw + x1]
                    - self.prefix[y1 * pw + x0]
                    + self.prefix[y0 * pw + x0];
                self.near[m][y * w + x] = s.max(0.0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::{Belief, Result as CoreResult};
    use rand::SeedableRng;

    /// A SLAM belief that is fixed marginals.
    struct Fixed {
        agent: GridMarginal,
        objects: Vec<GridMarginal>,
    }

    impl Belief<2> for Fixed {
        type State = Cell;
        fn map_estimate(&self) -> Cell {
            self.agent.map_cell()
        }
        fn entropy(&self) -> f64 {
            self.agent.entropy()
        }
        fn log_evidence(&self) -> f64 {
            0.0
        }
        fn marginal(&self) -> GridMarginal {
            self.agent.clone()
        }
    }

    impl SlamBelief<2> for Fixed {
        fn num_objects(&self) -> usize {
            self.objects.len()
        }
        fn object_marginal(&self, index: usize) -> CoreResult<GridMarginal> {
            self.objects
                .get(index)
                .cloned()
                .ok_or(haptic_core::Error::NoSuchObject {
                    index,
                    count: self.objects.len(),
                })
        }
    }

    fn rng(seed: u64) -> rand_chacha::ChaCha8Rng {
        rand_chacha::ChaCha8Rng::seed_from_u64(seed)
    }

    #[test]
    fn reading_information_is_the_binary_mutual_information() {
        let sensor = ContactSensor::new(1, 0.9, 0.02).unwrap();
        for p in [0.0, 0.1, 0.3, 0.5, 0.77, 1.0] {
            // I(C; Y) = sum over contact c and reading y of P(c, y) ln(P(c, y) / (P(c) P(y))).
            let pc = [1.0 - p, p];
            let py1 = 0.9 * p + 0.02 * (1.0 - p);
            let py = [1.0 - py1, py1];
            let mut mi = 0.0;
            for (c, &pcv) in pc.iter().enumerate() {
                for (y, &pyv) in py.iter().enumerate() {
                    let joint = pcv * sensor.likelihood(y == 1, c == 1);
                    if joint > 0.0 {
                        mi += joint * (joint / (pcv * pyv)).ln();
                    }
                }
            }
            assert!(
                (reading_information(&sensor, p) - mi).abs() < 1e-12,
                "p = {p}"
            );
        }
        // A perfect sensor: the reading tells the contact, H(p) nats.
        let perfect = ContactSensor::perfect(1);
        assert!((reading_information(&perfect, 0.5) - std::f64::consts::LN_2).abs() < 1e-12);
    }

    /// Objects on the left and on the right of an agent that knows where it is.
    fn two_sides() -> (InformationSeeking, Fixed) {
        let grid = Grid2::new(30, 16).unwrap();
        let sensor = ContactSensor::new(1, 0.9, 0.02).unwrap();
        let planner = InformationSeeking::new(grid, sensor, 2, 6).unwrap();
        let belief = Fixed {
            agent: GridMarginal::delta(grid, Cell::new(15, 8)).unwrap(),
            objects: vec![
                GridMarginal::uniform_box(grid, Cell::new(25, 6), Cell::new(28, 10)).unwrap(),
                GridMarginal::uniform_box(grid, Cell::new(1, 6), Cell::new(4, 10)).unwrap(),
            ],
        };
        (planner, belief)
    }

    #[test]
    fn it_heads_for_the_mass_of_an_unfound_object() {
        let (mut planner, belief) = two_sides();
        for seed in 0..5 {
            planner.reset();
            let mv = planner
                .choose(&belief, &[false, true], &mut rng(seed))
                .unwrap();
            assert_eq!(mv.dx(), 1, "seed {seed}");
            planner.reset();
            let mv = planner
                .choose(&belief, &[true, false], &mut rng(seed))
                .unwrap();
            assert_eq!(mv.dx(), -1, "seed {seed}");
        }
        // Walking towards the right object, the step count shrinks until it touches its mass.
        let mut at = Cell::new(15, 8);
        planner.reset();
        let mut r = rng(3);
        for _ in 0..8 {
            let b = Fixed {
                agent: GridMarginal::delta(planner.grid(), at).unwrap(),
                objects: belief.objects.clone(),
            };
            let mv = planner.choose(&b, &[false, true], &mut r).unwrap();
            at = planner.grid().offset(at, mv.delta).unwrap();
        }
        assert!(at.x() >= 23, "{at}");
    }

    #[test]
    fn an_agent_unsure_of_its_position_touches_the_wall_it_may_be_at() {
        // The agent is at x = 0 or x = 1 (the left wall or next to it); nothing else to find.
        let grid = Grid2::new(20, 20).unwrap();
        let sensor = ContactSensor::new(0, 0.9, 0.02).unwrap();
        let mut planner = InformationSeeking::new(grid, sensor, 1, 5).unwrap();
        let mut w = vec![0.0; grid.len()];
        w[grid.index_inside(Cell::new(0, 10))] = 1.0;
        w[grid.index_inside(Cell::new(1, 10))] = 1.0;
        let agent = GridMarginal::from_weights(grid, w).unwrap();
        let object = GridMarginal::uniform(grid);
        for seed in 0..5 {
            planner.reset();
            let mv = planner
                .choose_from_marginals(
                    &agent,
                    std::slice::from_ref(&object),
                    &[true],
                    &mut rng(seed),
                )
                .unwrap();
            // Staying in column 0 / 1 keeps the wall reading uncertain: the most informative.
            assert_eq!(mv.dx(), 0, "seed {seed}: {mv:?}");
            assert_eq!(mv.dy().abs(), 1);
        }
    }

    #[test]
    fn it_never_moves_a_known_agent_off_the_grid() {
        let grid = Grid2::new(12, 9).unwrap();
        let sensor = ContactSensor::new(1, 0.9, 0.02).unwrap();
        let mut planner = InformationSeeking::new(grid, sensor, 2, 4).unwrap();
        let objects = vec![
            GridMarginal::uniform(grid),
            GridMarginal::uniform_box(grid, Cell::new(0, 0), Cell::new(2, 8)).unwrap(),
        ];
        let mut r = rng(11);
        let mut at = Cell::new(0, 0);
        let mut visited = std::collections::HashSet::new();
        for step in 0..200 {
            let agent = GridMarginal::delta(grid, at).unwrap();
            let found = [step % 3 == 0, step % 5 == 0];
            let mv = planner
                .choose_from_marginals(&agent, &objects, &found, &mut r)
                .unwrap();
            assert!(mv.dx().abs() <= 1 && mv.dy().abs() <= 1);
            at = grid
                .offset(at, mv.delta)
                .unwrap_or_else(|| panic!("step {step}: {mv:?} from {at} leaves the grid"));
            visited.insert(at);
        }
        assert!(visited.len() > 10, "it hardly moved: {visited:?}");
    }

    #[test]
    fn bad_inputs_are_errors() {
        let grid = Grid2::new(6, 5).unwrap();
        let sensor = ContactSensor::new(1, 0.9, 0.02).unwrap();
        assert!(InformationSeeking::new(grid, sensor, 1, 0).is_err());
        let mut planner = InformationSeeking::new(grid, sensor, 1, 3).unwrap();
        let agent = GridMarginal::uniform(grid);
        let object = GridMarginal::uniform(grid);
        let other = GridMarginal::uniform(Grid2::new(5, 6).unwrap());
        let mut r = rng(0);
        let objects = std::slice::from_ref(&object);
        assert!(
            planner
                .choose_from_marginals(&agent, objects, &[], &mut r)
                .is_err()
        );
        assert!(
            planner
                .choose_from_marginals(&agent, &[], &[false], &mut r)
                .is_err()
        );
        assert!(
            planner
                .choose_from_marginals(&other, objects, &[false], &mut r)
                .is_err()
        );
        assert!(
            planner
                .choose_from_marginals(&agent, std::slice::from_ref(&other), &[false], &mut r)
                .is_err()
        );
        assert!(
            planner
                .choose_from_marginals(&agent, objects, &[false], &mut r)
                .is_ok()
        );
    }
}
