//! Known maps in world units: a room and obstacle boxes in metres, for points in the plane or
//! in space and for SE(2) robots with a disc footprint, with motion stopped by what it meets
//! and bumper likelihoods in log space, ready for the particle filter's
//! `update_log_likelihood` and `predict_with`.
//!
//! A [`WorldMap`] is a room ([`AxisBox`]) and boxes inside it. It gives the grid map of a
//! frame ([`WorldMap::to_grid_map`]), free-point queries, the straight move stopped at the
//! first box or wall ([`WorldMap::move_until_blocked`], and for a disc
//! [`WorldMap::move_disc_until_blocked`] and [`WorldMap::move_pose_until_blocked`]), and
//! bumper readings: per direction for points ([`WorldMap::bumper_log_likelihood`], a
//! [`Bumper`] read against [`WallReadings`]), per side of the robot for SE(2) poses
//! ([`WorldMap::pose_bumper_log_likelihood`], [`Side`]).
//!
//! An SE(2) robot with a bumper in a known room, localised by a small weighted particle set
//! (with `haptic_particle::ParticleFilter` the loop body is `predict_with` and
//! `update_log_likelihood`):
//!
//! ```
//! use haptic_core::sensing::AxisBox;
//! use haptic_core::world_map::{Bumper, Side, WorldMap};
//! use haptic_core::{Isometry2, Point2, Vector2};
//!
//! // A 4 m x 3 m room with a 1 m box in the middle; a robot of radius 0.2 m.
//! let room = AxisBox::new(Point2::new(0.0, 0.0), Point2::new(4.0, 3.0))?;
//! let boxes = vec![AxisBox::new(Point2::new(1.5, 1.0), Point2::new(2.5, 2.0))?];
//! let world = WorldMap::new(room, boxes)?;
//! let (radius, bumper) = (0.2, Bumper::new(0.05, 0.95, 0.05)?);
//!
//! // The truth, and hypotheses: any free pose on a coarse lattice, any of 4 headings.
//! let mut truth = Isometry2::new(Vector2::new(0.5, 1.5), 0.0);
//! let mut poses = Vec::new();
//! for i in 0..16 {
//!     for j in 0..12 {
//!         for h in 0..4 {
//!             let p = Point2::new(0.125 + 0.25 * i as f64, 0.125 + 0.25 * j as f64);
//!             if world.is_free_disc(p, radius) {
//!                 poses.push(Isometry2::new(p.coords, h as f64 * std::f64::consts::FRAC_PI_2));
//!             }
//!         }
//!     }
//! }
//! let mut log_w = vec![0.0; poses.len()];
//! // Commanded: 3 m forward three times (stopped by the box or a wall), turning left in between.
//! let turn = Isometry2::new(Vector2::new(0.0, 0.0), std::f64::consts::FRAC_PI_2);
//! let ahead = Isometry2::new(Vector2::new(3.0, 0.0), 0.0);
//! for step in [ahead, turn, ahead, turn, ahead] {
//!     truth = world.move_pose_until_blocked(&truth, &step, radius)?;
//!     for p in poses.iter_mut() {
//!         *p = world.move_pose_until_blocked(p, &step, radius)?;
//!     }
//!     let reading = world.pose_bumper_expected(&truth, radius, bumper.reach());
//!     let log_l = world.pose_bumper_log_likelihood(radius, bumper, reading.map(Some));
//!     for (w, p) in log_w.iter_mut().zip(&poses) {
//!         *w += log_l(p);
//!     }
//! }
//! // The truth was stopped by the box's left face, then by the top wall, then by the left one:
//! // it ends in the top left corner, facing -x.
//! let at = truth.translation.vector;
//! assert!((at.x - 0.2).abs() < 1e-9 && (at.y - 2.8).abs() < 1e-9, "{at:?}");
//! let best = (0..poses.len()).max_by(|&a, &b| log_w[a].total_cmp(&log_w[b])).unwrap();
//! let max = log_w[best];
//! let z: f64 = log_w.iter().map(|w| (w - max).exp()).sum();
//! let near: f64 = (0..poses.len())
//!     .filter(|&i| (poses[i].translation.vector - truth.translation.vector).norm() < 0.3)
//!     .map(|i| (log_w[i] - max).exp() / z)
//!     .sum();
//! let share = (0..poses.len())
//!     .filter(|&i| (poses[i].translation.vector - truth.translation.vector).norm() < 0.3)
//!     .count() as f64 / poses.len() as f64;
//! // A third of the belief on the truth's corner, over five times its share of the moved
//! // poses (the bottom right corner, facing +x, reads much the same).
//! assert!(near > 0.3 && near > 5.0 * share, "{near} {share}");
//! # Ok::<(), haptic_core::Error>(())
//! ```

use crate::error::{Error, Result};
use crate::geometry::{GridFrame, Isometry2, Point, Point2, Vector, Vector2, heading, wrap_angle};
use crate::grid::Wall;
use crate::map::GridMap;
use crate::sensing::AxisBox;
use crate::world::WallReadings;

/// A room and obstacle boxes in world units (metres), in `D` dimensions.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldMap<const D: usize = 2> {
    room: AxisBox<D>,
    boxes: Vec<AxisBox<D>>,
}

/// A bumper: contact within `reach` of a side, read with detection and false-alarm
/// probabilities, as [`ContactSensor`](crate::ContactSensor) reads walls.
///
/// Detection and false-alarm probabilities rather than one symmetric error: a mechanical
/// bumper misses a grazing contact far more often than it fires in free space, and the grid
/// backends' wall readings use the same two numbers, so one calibration serves both.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bumper {
    reach: f64,
    p_detect: f64,
    p_false: f64,
}

impl Bumper {
    /// A bumper sensing obstacles within `reach` metres (finite, non-negative), firing with
    /// probability `p_detect` on contact and `p_false` without (both in `[0, 1]`).
    pub fn new(reach: f64, p_detect: f64, p_false: f64) -> Result<Self> {
        if !(reach.is_finite() && reach >= 0.0) {
            return Err(Error::InvalidParameter {
                name: "reach",
                reason: format!("must be finite and non-negative, got {reach}"),
            });
        }
        for (name, value) in [("p_detect", p_detect), ("p_false", p_false)] {
            if !(0.0..=1.0).contains(&value) {
                return Err(Error::InvalidProbability { name, value });
            }
        }
        Ok(Bumper {
            reach,
            p_detect,
            p_false,
        })
    }

    /// The reach, in metres.
    pub fn reach(&self) -> f64 {
        self.reach
    }

    /// `ln p(reading | touching)`.
    pub fn log_likelihood(&self, reading: bool, touching: bool) -> f64 {
        let p = match (reading, touching) {
            (true, true) => self.p_detect,
            (false, true) => 1.0 - self.p_detect,
            (true, false) => self.p_false,
            (false, false) => 1.0 - self.p_false,
        };
        p.ln()
    }
}

/// A bumper side of an SE(2) robot, in its own frame (front along its heading).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Side {
    /// Along the heading.
    Front,
    /// A quarter turn anticlockwise from the heading.
    Left,
    /// Against the heading.
    Back,
    /// A quarter turn clockwise from the heading.
    Right,
}

impl Side {
    /// The four sides, in the order of the reading arrays: front, left, back, right.
    pub const ALL: [Side; 4] = [Side::Front, Side::Left, Side::Back, Side::Right];

    /// The side's direction relative to the heading, in radians.
    pub fn angle(self) -> f64 {
        use std::f64::consts::{FRAC_PI_2, PI};
        match self {
            Side::Front => 0.0,
            Side::Left => FRAC_PI_2,
            Side::Back => PI,
            Side::Right => -FRAC_PI_2,
        }
    }
}

/// Checks a footprint radius: finite and non-negative.
fn check_radius(radius: f64) -> Result<()> {
    if radius.is_finite() && radius >= 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name: "radius",
            reason: format!("must be finite and non-negative, got {radius}"),
        })
    }
}

/// `d` with the components below `1e-12 |d|` set to zero: the rounding of a heading's sine
/// or cosine, which would otherwise stop a move along a wall or a face that the robot
/// touches.
fn without_rounding_dust<const D: usize>(d: Vector<D>) -> Vector<D> {
    let tiny = 1e-12 * d.norm();
    d.map(|v| if v.abs() <= tiny { 0.0 } else { v })
}

/// The first `t` in `[0, 1]` at which a ball of `radius` centred on `from + t * d` touches
/// the box moving closer to it, `None` if it never does. The distance from a moving point to
/// a convex box is convex in `t`: a golden-section search finds its minimum, and a bisection
/// the first time it reaches `radius` (the last `t` found before contact, so that the ball
/// stops just clear of the box). A ball already touching or overlapping is stopped at once if
/// the move brings its centre closer, and free to move away or along.
fn ball_contact<const D: usize>(
    b: &AxisBox<D>,
    from: Point<D>,
    d: Vector<D>,
    radius: f64,
) -> Option<f64> {
    let gap = |t: f64| b.distance(from + d * t) - radius;
    let (lo, hi) = (b.min(), b.max());
    // The segment's bounding box, widened by the radius, misses the box: no contact.
    if (0..D).any(|k| {
        let (a, c) = (from[k].min(from[k] + d[k]), from[k].max(from[k] + d[k]));
        c + radius < lo[k] || a - radius > hi[k]
    }) {
        return None;
    }
    if gap(0.0) <= 0.0 {
        let q = Point::<D>::from(Vector::<D>::from_fn(|k, _| from[k].clamp(lo[k], hi[k])));
        let away = from - q;
        return (away.norm() > 0.0 && away.dot(&d) < 0.0).then_some(0.0);
    }
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    let (mut a, mut c) = (0.0, 1.0);
    for _ in 0..90 {
        let (x1, x2) = (c - phi * (c - a), a + phi * (c - a));
        if gap(x1) <= gap(x2) {
            c = x2;
        } else {
            a = x1;
        }
    }
    let t_min = if gap(1.0) <= gap(a) { 1.0 } else { a };
    if gap(t_min) > 0.0 {
        return None;
    }
    let (mut clear, mut hit) = (0.0, t_min);
    for _ in 0..64 {
        let m = 0.5 * (clear + hit);
        if gap(m) > 0.0 {
            clear = m;
        } else {
            hit = m;
        }
    }
    Some(clear)
}

impl<const D: usize> WorldMap<D> {
    /// A room and the boxes in it (boxes may touch the room's walls or reach past them).
    /// `D` must be 1 to 3.
    pub fn new(room: AxisBox<D>, boxes: Vec<AxisBox<D>>) -> Result<Self> {
        if !(1..=3).contains(&D) {
            return Err(Error::InvalidParameter {
                name: "dimension",
                reason: format!("world maps are defined in 1 to 3 dimensions, not {D}"),
            });
        }
        Ok(WorldMap { room, boxes })
    }

    /// The room.
    pub fn room(&self) -> AxisBox<D> {
        self.room
    }

    /// The obstacle boxes.
    pub fn boxes(&self) -> &[AxisBox<D>] {
        &self.boxes
    }

    /// The grid map of `frame`: a cell is occupied when its centre lies in a box (the closed
    /// box, so a centre on a face counts) or outside the room (the closed room). A cell half
    /// covered by a box is occupied or free as its centre is: boxes should be aligned to the
    /// cells, or a few cells will be read as free that are partly solid. A frame of another
    /// dimension than the map's cannot be built (`D` is shared); a map that occupies every
    /// cell is returned as it is (the filters then refuse it).
    pub fn to_grid_map(&self, frame: GridFrame<D>) -> Result<GridMap<D>> {
        let g = frame.grid();
        let occupied: Vec<bool> = g
            .cells()
            .map(|c| {
                let p = frame.world_from_cell(c);
                !self.room.contains(p) || self.boxes.iter().any(|b| b.contains(p))
            })
            .collect();
        GridMap::from_occupancy(g, &occupied)
    }

    /// Whether a point is free: in the closed room and in no box's open interior (a point on
    /// a box's face is free: it touches the box).
    pub fn is_free(&self, p: Point<D>) -> bool {
        self.room.contains(p) && !self.boxes.iter().any(|b| b.interior_contains(p))
    }

    /// Whether a ball of `radius` centred on `p` fits: inside the room and overlapping no box
    /// (touching is allowed).
    pub fn is_free_disc(&self, p: Point<D>, radius: f64) -> bool {
        let (lo, hi) = (self.room.min(), self.room.max());
        (0..D).all(|k| lo[k] + radius <= p[k] && p[k] <= hi[k] - radius)
            && self.boxes.iter().all(|b| b.distance(p) >= radius)
    }

    /// The straight move of a point from `from` by `displacement`, stopped where it would
    /// first enter a box's open interior (the coordinate normal to the face it meets set to
    /// that face exactly) or leave the room (set to the wall). Sliding along a face is not
    /// blocked, nor is leaving a box one starts inside. Components of the displacement below
    /// `1e-12` of its length are taken as zero (the rounding of a heading's sine or cosine).
    /// Non-finite input is an error.
    pub fn move_until_blocked(&self, from: Point<D>, displacement: Vector<D>) -> Result<Point<D>> {
        crate::geometry::ensure_finite(&from.coords, "start")?;
        crate::geometry::ensure_finite(&displacement, "displacement")?;
        let displacement = without_rounding_dust(displacement);
        let mut stop: Option<(f64, usize, f64)> = None;
        for b in &self.boxes {
            if let Some((t, axis)) = b.entry(from, displacement)
                && stop.is_none_or(|s| t < s.0)
            {
                let face = if displacement[axis] > 0.0 {
                    b.min()[axis]
                } else {
                    b.max()[axis]
                };
                stop = Some((t, axis, face));
            }
        }
        let (lo, hi) = (self.room.min(), self.room.max());
        for k in 0..D {
            let (x, d) = (from[k], displacement[k]);
            let wall = if d > 0.0 { hi[k] } else { lo[k] };
            let inside = lo[k] <= x && x <= hi[k];
            if d != 0.0 && inside {
                let t = (wall - x) / d;
                if t < 1.0 && stop.is_none_or(|s| t < s.0) {
                    stop = Some((t.max(0.0), k, wall));
                }
            }
        }
        Ok(match stop {
            None => from + displacement,
            Some((t, axis, face)) => {
                let mut p = from + displacement * t;
                p[axis] = face;
                p
            }
        })
    }

    /// The straight move of a ball of `radius` centred on `from` by `displacement`, its centre
    /// stopped when the ball first touches a box or a wall of the room (just clear of it, to
    /// about 1e-15 of the move). A ball already touching is stopped only by a move that brings
    /// it closer, so it can slide along a face or move away (components of the displacement
    /// below `1e-12` of its length are taken as zero). Errors: non-finite input, a negative
    /// radius.
    pub fn move_disc_until_blocked(
        &self,
        from: Point<D>,
        displacement: Vector<D>,
        radius: f64,
    ) -> Result<Point<D>> {
        check_radius(radius)?;
        if radius == 0.0 {
            return self.move_until_blocked(from, displacement);
        }
        crate::geometry::ensure_finite(&from.coords, "start")?;
        crate::geometry::ensure_finite(&displacement, "displacement")?;
        let displacement = without_rounding_dust(displacement);
        let mut t: f64 = 1.0;
        for b in &self.boxes {
            if let Some(tb) = ball_contact(b, from, displacement, radius) {
                t = t.min(tb);
            }
        }
        // The room: the centre stays within the room shrunk by the radius.
        let (lo, hi) = (self.room.min(), self.room.max());
        for k in 0..D {
            let (x, d) = (from[k], displacement[k]);
            if d > 0.0 {
                t = t.min(((hi[k] - radius - x) / d).max(0.0));
            } else if d < 0.0 {
                t = t.min(((lo[k] + radius - x) / d).max(0.0));
            }
        }
        Ok(if t >= 1.0 {
            from + displacement
        } else {
            from + displacement * t
        })
    }

    /// Whether a point touches direction `wall` within `reach`: the room's wall that way is
    /// within `reach`, or a box face that way is, with the point facing it (inside the box's
    /// extent on every other axis).
    pub fn touches(&self, p: Point<D>, wall: Wall, reach: f64) -> bool {
        let k = wall.axis;
        if k >= D {
            return false;
        }
        let (lo, hi) = (self.room.min(), self.room.max());
        let room = if wall.max {
            hi[k] - p[k] <= reach
        } else {
            p[k] - lo[k] <= reach
        };
        room || self.boxes.iter().any(|b| {
            let facing = (0..D).all(|i| i == k || (b.min()[i]..=b.max()[i]).contains(&p[i]));
            facing
                && if wall.max {
                    p[k] <= b.min()[k] && b.min()[k] - p[k] <= reach
                } else {
                    p[k] >= b.max()[k] && p[k] - b.max()[k] <= reach
                }
        })
    }

    /// The log-likelihood of bumper readings per direction (`walls`, `None` for a direction not
    /// read) at a point: the sum over the read directions of the bumper's log-likelihood of
    /// the reading given [`WorldMap::touches`] within its reach; `-inf` at points that are not
    /// free ([`WorldMap::is_free`]). For `ParticleFilter::update_log_likelihood` over points.
    pub fn bumper_log_likelihood(
        &self,
        bumper: Bumper,
        walls: WallReadings<D>,
    ) -> impl Fn(&Point<D>) -> f64 + Clone + Send + Sync + use<'_, D> {
        move |p: &Point<D>| {
            if !self.is_free(*p) {
                return f64::NEG_INFINITY;
            }
            Wall::all(D)
                .filter_map(|w| walls.get(w).map(|r| (w, r)))
                .map(|(w, r)| bumper.log_likelihood(r, self.touches(*p, w, bumper.reach)))
                .sum()
        }
    }
}

impl WorldMap<2> {
    /// A pose moved by a commanded body-frame motion (`pose * motion`, as the particle filter's
    /// SE(2) states move): the disc of `radius` translates by `motion`'s translation turned to
    /// the pose's heading and stops when it first touches a box or a wall
    /// ([`WorldMap::move_disc_until_blocked`]); the heading then changes by `motion`'s
    /// rotation, whether or not the translation was stopped. Errors as that method.
    pub fn move_pose_until_blocked(
        &self,
        pose: &Isometry2,
        motion: &Isometry2,
        radius: f64,
    ) -> Result<Isometry2> {
        let d = pose.rotation * motion.translation.vector;
        let from = Point2::from(pose.translation.vector);
        let to = self.move_disc_until_blocked(from, d, radius)?;
        let theta = wrap_angle(heading(pose) + motion.rotation.angle());
        if !theta.is_finite() {
            return Err(Error::InvalidParameter {
                name: "motion",
                reason: "the heading is not finite".into(),
            });
        }
        Ok(Isometry2::new(to.coords, theta))
    }

    /// Whether the bumper `side` of a disc robot of `radius` at `pose` touches an obstacle
    /// within `reach`: the probe segment along the side's direction, from the disc's edge out
    /// to `reach` beyond it, meets a (closed) box or reaches the room's walls. One probe per
    /// side: an obstacle met only at about 45 degrees between two sides is not felt.
    pub fn side_touched(&self, pose: &Isometry2, radius: f64, reach: f64, side: Side) -> bool {
        let a = heading(pose) + side.angle();
        let u = Vector2::new(a.cos(), a.sin());
        let c = Point2::from(pose.translation.vector);
        let (start, end) = (c + u * radius, c + u * (radius + reach));
        let hits_box = |b: &AxisBox<2>| {
            // The closed segment against the closed box (slabs).
            let (mut t0, mut t1) = (0.0f64, 1.0f64);
            let d = end - start;
            for k in 0..2 {
                let (lo, hi) = (b.min()[k], b.max()[k]);
                if d[k] == 0.0 {
                    if start[k] < lo || start[k] > hi {
                        return false;
                    }
                } else {
                    let (ta, tb) = ((lo - start[k]) / d[k], (hi - start[k]) / d[k]);
                    t0 = t0.max(ta.min(tb));
                    t1 = t1.min(ta.max(tb));
                }
            }
            t0 <= t1
        };
        let (lo, hi) = (self.room.min(), self.room.max());
        let outside = (0..2).any(|k| end[k] >= hi[k] || end[k] <= lo[k]);
        outside || self.boxes.iter().any(hits_box)
    }

    /// The sides a disc robot of `radius` at `pose` touches within `reach`, in [`Side::ALL`]
    /// order ([`WorldMap::side_touched`]): the noiseless bumper reading.
    pub fn pose_bumper_expected(&self, pose: &Isometry2, radius: f64, reach: f64) -> [bool; 4] {
        Side::ALL.map(|s| self.side_touched(pose, radius, reach, s))
    }

    /// The log-likelihood of bumper readings per side (in [`Side::ALL`] order, `None` for a
    /// side not read) of a disc robot of `radius`, as a function of its pose: the sum over the
    /// read sides of the bumper's log-likelihood given [`WorldMap::side_touched`] within its
    /// reach; `-inf` for a pose whose disc does not fit ([`WorldMap::is_free_disc`], with a
    /// tolerance of 1e-9 m for discs stopped just clear of an obstacle). For
    /// `ParticleFilter::update_log_likelihood` over SE(2) poses.
    pub fn pose_bumper_log_likelihood(
        &self,
        radius: f64,
        bumper: Bumper,
        sides: [Option<bool>; 4],
    ) -> impl Fn(&Isometry2) -> f64 + Clone + Send + Sync + use<'_> {
        move |pose: &Isometry2| {
            let c = Point2::from(pose.translation.vector);
            if !self.is_free_disc(c, (radius - 1e-9).max(0.0)) {
                return f64::NEG_INFINITY;
            }
            Side::ALL
                .iter()
                .zip(sides)
                .filter_map(|(&s, r)| r.map(|r| (s, r)))
                .map(|(s, r)| {
                    bumper.log_likelihood(r, self.side_touched(pose, radius, bumper.reach, s))
                })
                .sum()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{GridFrame, Point2, Vector2};
    use crate::grid::{Cell, Grid2};

    fn world() -> WorldMap<2> {
        let room = AxisBox::new(Point2::new(0.0, 0.0), Point2::new(4.0, 3.0)).unwrap();
        let boxes = vec![
            AxisBox::new(Point2::new(1.5, 1.0), Point2::new(2.5, 2.0)).unwrap(),
            AxisBox::new(Point2::new(3.2, 0.0), Point2::new(4.0, 0.6)).unwrap(),
        ];
        WorldMap::new(room, boxes).unwrap()
    }

    /// The brute force: small steps along the segment until the next one is not free.
    fn march(w: &WorldMap<2>, from: Point2, d: Vector2, r: f64) -> Point2 {
        let n = 200_000;
        let mut p = from;
        for i in 1..=n {
            let q = from + d * (i as f64 / n as f64);
            let ok = if r == 0.0 {
                w.is_free(q)
            } else {
                w.is_free_disc(q, r)
            };
            if !ok {
                return p;
            }
            p = q;
        }
        p
    }

    #[test]
    fn moves_stop_where_a_small_step_march_stops() {
        let w = world();
        let cases = [
            (Point2::new(0.5, 1.5), Vector2::new(3.0, 0.2)),
            (Point2::new(0.5, 0.3), Vector2::new(3.3, 0.1)),
            (Point2::new(2.0, 2.7), Vector2::new(0.4, -2.5)),
            (Point2::new(3.0, 2.5), Vector2::new(-2.9, -2.2)),
            (Point2::new(0.7, 0.7), Vector2::new(0.5, 0.5)),
            (Point2::new(1.0, 2.4), Vector2::new(0.9, -0.3)),
        ];
        for r in [0.0, 0.2] {
            for (from, d) in cases {
                let got = w.move_disc_until_blocked(from, d, r).unwrap();
                let want = march(&w, from, d, r);
                assert!(
                    (got - want).norm() < 1e-4 * d.norm(),
                    "r {r} {from:?} {d:?}: {got:?} vs {want:?}"
                );
            }
        }
        // Sliding along a face is free; pushing into it is not.
        let on = Point2::new(1.5, 1.2);
        assert_eq!(
            w.move_until_blocked(on, Vector2::new(0.0, 0.5)).unwrap(),
            Point2::new(1.5, 1.7)
        );
        assert_eq!(
            w.move_until_blocked(on, Vector2::new(0.5, 0.0)).unwrap(),
            on
        );
        assert!(
            w.move_until_blocked(on, Vector2::new(f64::NAN, 0.0))
                .is_err()
        );
        assert!(
            w.move_disc_until_blocked(on, Vector2::new(1.0, 0.0), -1.0)
                .is_err()
        );
    }

    #[test]
    fn poses_move_in_their_frame_and_turn_after_the_stop() {
        let w = world();
        let pose = Isometry2::new(Vector2::new(0.5, 1.5), std::f64::consts::FRAC_PI_2);
        let step = Isometry2::new(Vector2::new(0.0, -3.0), 0.5); // 3 m to its right: +x
        let p = w.move_pose_until_blocked(&pose, &step, 0.2).unwrap();
        assert!((p.translation.x - 1.3).abs() < 1e-9 && (p.translation.y - 1.5).abs() < 1e-9);
        assert!((heading(&p) - (std::f64::consts::FRAC_PI_2 + 0.5)).abs() < 1e-12);
    }

    #[test]
    fn bumper_likelihoods_by_hand() {
        let w = world();
        let b = Bumper::new(0.05, 0.9, 0.2).unwrap();
        // Against the box's left face, facing it; radius 0.2 and the centre 0.22 from the face.
        let pose = Isometry2::new(Vector2::new(1.28, 1.5), 0.0);
        assert_eq!(
            w.pose_bumper_expected(&pose, 0.2, 0.05),
            [true, false, false, false]
        );
        let log_l =
            w.pose_bumper_log_likelihood(0.2, b, [Some(true), Some(false), None, Some(true)]);
        let want = 0.9f64.ln() + 0.8f64.ln() + 0.2f64.ln();
        assert!((log_l(&pose) - want).abs() < 1e-12);
        // Facing up in the bottom left corner: back (down) and left (-x) touch the walls.
        let corner = Isometry2::new(Vector2::new(0.22, 0.23), std::f64::consts::FRAC_PI_2);
        assert_eq!(
            w.pose_bumper_expected(&corner, 0.2, 0.05),
            [false, true, true, false]
        );
        let all = w.pose_bumper_log_likelihood(0.2, b, [Some(false); 4]);
        let want = 0.8f64.ln() * 2.0 + 0.1f64.ln() * 2.0;
        assert!((all(&corner) - want).abs() < 1e-12);
        // Overlapping the box: impossible.
        assert_eq!(
            all(&Isometry2::new(Vector2::new(1.4, 1.5), 0.0)),
            f64::NEG_INFINITY
        );
        // Points: at (1.47, 1.5) the box's left face is 0.03 away, the room's walls far.
        let pl = w.bumper_log_likelihood(
            b,
            WallReadings([[Some(false), Some(true)], [Some(false), None]]),
        );
        let want = 0.8f64.ln() + 0.9f64.ln() + 0.8f64.ln();
        assert!((pl(&Point2::new(1.47, 1.5)) - want).abs() < 1e-12);
        assert_eq!(pl(&Point2::new(2.0, 1.5)), f64::NEG_INFINITY);
        assert!(Bumper::new(-1.0, 0.9, 0.1).is_err() && Bumper::new(0.1, 1.5, 0.1).is_err());
    }

    #[test]
    fn grid_maps_occupy_the_cells_whose_centres_lie_in_a_box() {
        let w = world();
        let frame =
            GridFrame::new(Grid2::new(9, 7).unwrap(), 0.5, Point2::new(-0.25, -0.25)).unwrap();
        let map = w.to_grid_map(frame).unwrap();
        for c in frame.grid().cells() {
            let p = frame.world_from_cell(c);
            let solid = !w.room().contains(p) || w.boxes().iter().any(|b| b.contains(p));
            assert_eq!(map.is_occupied(c), solid, "{c}");
        }
        // The cell centred on (1.75, 1.25) is in the first box; (0.25, 0.25) is free.
        assert!(map.is_occupied(Cell::new(4, 3)) && map.is_free(Cell::new(1, 1)));
    }
}
