//! The scenario steps of the point particle filter: whole-cell moves, the scenario's noise
//! kernel and wall readings, in the bare room or on a known map.

use haptic_core::map::{GridMap, MotionModel};
use haptic_core::replay::{ScenarioStep, Step, wall_log_likelihood, wall_log_likelihood_on};
use haptic_core::{BayesFilter, ContactSensor, Point, Result, Vector};
use rand::{Rng, RngExt};

#[cfg(doc)]
use crate::ParticleConfig;
use crate::{ParticleFilter, Proposal, WallContact};
#[cfg(doc)]
use haptic_core::Error;

/// A scenario's step on the filter's frame: every particle moves by the whole-cell
/// displacement (`delta * cell_size` metres) and, under the move's noise kernel, by one of the
/// kernel's offsets drawn by its weight from the filter's streams ([`ParticleFilter::predict_with`];
/// [`ParticleConfig::motion_sigma`] is not applied: the kernel is the scenario's motion noise).
/// The wall readings are then weighed in log space by `sensor` ([`wall_log_likelihood`]), so
/// that products of tiny probabilities do not underflow. The filter tracks no objects: a
/// reading with contact entries is [`Error::ShapeMismatch`].
///
/// On a map ([`ParticleFilter::with_map`]), or for a commanded move, every particle moves by
/// the rule of the cell it is in, under the move's [`MotionModel`] (its position inside the
/// cell is kept): measured, a particle whose cell after the shift, or after its drawn noise
/// offset, is outside the grid or occupied gets weight zero (the lost weight is evidence);
/// commanded, it takes unit steps along x, then y, then z, a step into an outside or occupied
/// cell not taken ([`GridMap::commanded_destination`](haptic_core::map::GridMap::commanded_destination)),
/// for the shift and then for its noise offset. The walls are read against the obstacles too
/// ([`wall_log_likelihood_on`]: `-inf` off the grid and on occupied cells). A measured step
/// on an empty map is the step above, bit for bit.
///
/// With [`ParticleConfig::proposal`] the manifold mixture ([`Proposal::Manifold`]), the wall
/// readings are weighed by [`ParticleFilter::update_with_proposal`] with a [`WallContact`]
/// (on the map, if any): under a reported contact part of the particles are drawn on the
/// cells the reading allows (see [`crate::dual`]).
///
/// On the unit frame of a scenario's grid, bounded by it ([`ParticleConfig::bounded_by`]), this
/// is `haptic replay --backend particle`:
///
/// ```
/// # #[cfg(feature = "serde")] {
/// use haptic_core::GridFrame;
/// use haptic_core::scenario::Scenario;
/// use haptic_particle::{ParticleConfig, ParticleFilter};
/// use rand::SeedableRng;
///
/// let s = Scenario::<2>::from_json(r#"{"grid": {"width": 3, "height": 1}, "agent_prior": "uniform",
///   "sensor": {"radius": 0, "p_detect": 1.0, "p_false": 0.0},
///   "steps": [{"move": [1, 0], "walls": [null, true, null, null]}]}"#)?;
/// let frame = GridFrame::unit(s.grid());
/// let config = ParticleConfig { particles: 300, ..ParticleConfig::default() }.bounded_by(frame);
/// let rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
/// let mut f = ParticleFilter::from_prior(frame, s.agent_prior().clone(), config, rng)?;
/// let out = s.replay(&mut f, false)?;
/// assert_eq!(out.last.agent, vec![vec![0.0, 0.0, 1.0]]);
/// # }
/// # Ok::<(), haptic_core::Error>(())
/// ```
impl<R: Rng, const D: usize> ScenarioStep<D> for ParticleFilter<Point<D>, R, D> {
    fn apply_step(&mut self, step: &Step<D>, sensor: ContactSensor) -> Result<()> {
        step.reading.ensure_objects(0)?;
        if !self.map.is_empty() || step.motion.model == MotionModel::Commanded {
            return self.apply_step_on_map(step, sensor);
        }
        let h = self.frame.cell_size();
        let d = step.motion.delta.map(|c| c as f64 * h);
        match &step.motion.noise {
            None => self.predict_with(|_, p: Point<D>| {
                Point::<D>::from(Vector::<D>::from_fn(|k, _| p[k] + d[k]))
            })?,
            Some(kernel) => {
                // The kernel's displacements with non-zero weight, in its order (x fastest),
                // decoded once per step.
                let taps: Vec<([f64; D], f64)> = kernel
                    .taps()
                    .map(|(off, w)| (off.map(|o| o as f64 * h), w))
                    .collect();
                self.predict_with(|r, p: Point<D>| {
                    // The shift, then one kernel offset drawn by its weight: one uniform draw
                    // per particle from the filter's stream, compared with the running sum of
                    // the weights in the kernel's order (zero weights, which `taps` leaves out,
                    // never win a draw).
                    let (u, mut acc) = (r.random::<f64>(), 0.0);
                    for (off, w) in &taps {
                        acc += w;
                        if u < acc {
                            return Point::<D>::from(Vector::<D>::from_fn(|k, _| {
                                p[k] + d[k] + off[k]
                            }));
                        }
                    }
                    // Rounding left u past the last weight: the kernel's centre.
                    Point::<D>::from(Vector::<D>::from_fn(|k, _| p[k] + d[k]))
                })?
            }
        }
        if !step.reading.walls.is_empty() {
            if let proposal @ Proposal::Manifold { .. } = self.config.proposal {
                let felt = WallContact::new(sensor, self.frame, &step.reading.walls);
                return self.update_with_proposal(&felt, proposal);
            }
            let walls = wall_log_likelihood(sensor, self.frame, &step.reading.walls);
            self.update_log_likelihood(&walls)?;
        }
        Ok(())
    }
}

impl<R: Rng, const D: usize> ParticleFilter<Point<D>, R, D> {
    /// [`ScenarioStep::apply_step`] on the map (or for a commanded move).
    fn apply_step_on_map(&mut self, step: &Step<D>, sensor: ContactSensor) -> Result<()> {
        // The map is taken out for the step (the passes borrow the filter mutably), and put
        // back whatever the outcome.
        let map = std::mem::replace(&mut self.map, GridMap::empty(self.frame.grid()));
        let r = self.step_on(&map, step, sensor);
        self.map = map;
        r
    }

    /// [`Self::apply_step_on_map`] on `map`.
    fn step_on(&mut self, map: &GridMap<D>, step: &Step<D>, sensor: ContactSensor) -> Result<()> {
        let mv = step.motion;
        let taps: Vec<([i64; D], f64)> = match &mv.noise {
            Some(k) if !k.is_identity() => k.taps().collect(),
            _ => Vec::new(),
        };
        let frame = self.frame;
        let saved = Saved::of(self, mv.model == MotionModel::Measured);
        let h = frame.cell_size();
        if mv.model == MotionModel::Measured && !taps.is_empty() {
            // The shift's destination must be free before the noise offset is drawn.
            self.drop_particles(|p| {
                frame
                    .cell_from_world(p)
                    .and_then(|c| map.measured_destination(c, mv.delta))
                    .is_none()
            })?;
        }
        self.predict_with(|r, p: Point<D>| {
            let off = draw_offset(&taps, r);
            let straight: [i64; D] = std::array::from_fn(|k| mv.delta[k] + off[k]);
            // Measured moves, and particles off the grid (in an unbounded filter), move
            // straight; the passes around this one weigh the measured destinations.
            let cell = frame.cell_from_world(&p);
            let Some(c) = cell.filter(|_| mv.model == MotionModel::Commanded) else {
                return shifted(p, straight, h);
            };
            let end = map.commanded_destination(map.commanded_destination(c, mv.delta), off);
            shifted(
                p,
                std::array::from_fn(|k| end.0[k] as i64 - c.0[k] as i64),
                h,
            )
        })?;
        if mv.model == MotionModel::Measured {
            let r = self
                .drop_particles(|p| frame.cell_from_world(p).is_none_or(|c| map.is_occupied(c)));
            if r.is_err() {
                // No particle reached a free cell: the filter as it was before the step.
                saved.restore(self);
                return r;
            }
        }
        if !step.reading.walls.is_empty() {
            if let proposal @ Proposal::Manifold { .. } = self.config.proposal {
                let felt = WallContact::on_map(sensor, frame, map, &step.reading.walls)?;
                return self.update_with_proposal(&felt, proposal);
            }
            let walls = wall_log_likelihood_on(sensor, frame, map, &step.reading.walls);
            self.update_log_likelihood(&walls)?;
        }
        Ok(())
    }
}

/// One offset of the kernel's `taps` drawn by its weight with one uniform draw from `r` (the
/// running sum of the weights in the kernel's order; no draw and no offset for an empty
/// kernel).
fn draw_offset<const D: usize>(taps: &[([i64; D], f64)], r: &mut impl Rng) -> [i64; D] {
    if taps.is_empty() {
        return [0; D];
    }
    let (u, mut acc) = (r.random::<f64>(), 0.0);
    for (off, w) in taps {
        acc += w;
        if u < acc {
            return *off;
        }
    }
    // Rounding left u past the last weight: the kernel's centre.
    [0; D]
}

/// `p` moved by `cells` whole cells of size `h`.
fn shifted<const D: usize>(p: Point<D>, cells: [i64; D], h: f64) -> Point<D> {
    Point::<D>::from(Vector::<D>::from_fn(|k, _| p[k] + cells[k] as f64 * h))
}

/// The particles and weights before a measured step, to restore when it rules out every
/// particle after they have moved (empty for a commanded step, which rules out none).
struct Saved<const D: usize> {
    particles: Vec<Point<D>>,
    w: Vec<f64>,
    w_total: f64,
    w_sq: f64,
    log_evidence: f64,
    resamplings: usize,
}

impl<const D: usize> Saved<D> {
    fn of<R>(f: &ParticleFilter<Point<D>, R, D>, keep: bool) -> Self {
        Saved {
            particles: if keep {
                f.particles.clone()
            } else {
                Vec::new()
            },
            w: if keep { f.w.clone() } else { Vec::new() },
            w_total: f.w_total,
            w_sq: f.w_sq,
            log_evidence: f.log_evidence,
            resamplings: f.resamplings,
        }
    }

    fn restore<R>(self, f: &mut ParticleFilter<Point<D>, R, D>) {
        if self.particles.is_empty() {
            return;
        }
        f.particles = self.particles;
        f.w = self.w;
        f.w_total = self.w_total;
        f.w_sq = self.w_sq;
        f.log_evidence = self.log_evidence;
        f.resamplings = self.resamplings;
    }
}
