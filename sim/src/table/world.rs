//! The table world: its solids, sensor and contact physics ([`TableTask`], [`slide_among`]),
//! and points drawn on its features.

use crate::{Error, Result};
use haptic_core::sensing::{AxisBox, BoxWorld, Feature, FeatureSensor, FeatureVector};
use haptic_core::{Grid3, GridFrame, Point3, Vector3};
use rand::{Rng, RngExt};

/// How far down (metres) the hand presses in a step while it rests on a top and is not lifted
/// (see the module docs).
pub const PRESS: f64 = 0.005;

/// Points closer than this (metres) to a face count as on it.
pub(super) const ON_FACE: f64 = 1e-9;

/// The table-search task: room, table, goal block, sensor, start region and goal radius,
/// validated at construction.
#[derive(Clone, Debug, PartialEq)]
pub struct TableTask {
    pub(super) room: AxisBox<3>,
    pub(super) table: AxisBox<3>,
    pub(super) block: AxisBox<3>,
    pub(super) start: AxisBox<3>,
    pub(super) sensor: FeatureSensor<3>,
    goal_radius: f64,
    /// The solids as the physics sees them: the block reaches [`BLOCK_FOOT`] into the table,
    /// so that a hand sliding on the top (exactly at the block's bottom plane) meets its sides.
    collide: [AxisBox<3>; 2],
}

/// How far the block's collision box reaches below the table top (metres).
const BLOCK_FOOT: f64 = 1e-3;

pub(super) fn invalid(name: &'static str, reason: String) -> Error {
    Error::InvalidParameter { name, reason }
}

impl TableTask {
    /// A task from its parts: the `room` the hand stays in; the `table`, a solid box inside
    /// the room; the goal `block`, a box standing on the table top (its bottom at the top's
    /// height, its footprint inside the top); the `start` region, a box of positive volume in
    /// the room that does not overlap the table (it may hold the block: its points inside the
    /// block are not starts, [`TableTask::is_start`]); the sensor range `beta` (eq. 3.3, per metre) and
    /// the `goal_radius` (metres, positive): the goal is reached when the hand is that close to
    /// the block.
    pub fn new(
        room: AxisBox<3>,
        table: AxisBox<3>,
        block: AxisBox<3>,
        start: AxisBox<3>,
        beta: f64,
        goal_radius: f64,
    ) -> Result<Self> {
        if !room.contains_box(&table) {
            return Err(invalid("table", "must lie inside the room".into()));
        }
        let (t, b) = (table, block);
        let on_top = b.min().z == t.max().z
            && b.max().z > b.min().z
            && (0..2).all(|k| t.min()[k] <= b.min()[k] && b.max()[k] <= t.max()[k])
            && room.contains_box(&b);
        if !on_top {
            return Err(invalid(
                "block",
                "must stand on the table top (bottom at the top's height, footprint inside it)"
                    .into(),
            ));
        }
        let volume: f64 = (0..3).map(|k| start.max()[k] - start.min()[k]).product();
        if volume.is_nan() || volume <= 0.0 || !room.contains_box(&start) {
            return Err(invalid(
                "start",
                "the start region must be a box of positive volume inside the room".into(),
            ));
        }
        if start.interiors_overlap(&table) || block.contains_box(&start) {
            return Err(invalid(
                "start",
                "the start region must not overlap the table nor lie inside the block".into(),
            ));
        }
        if !(goal_radius.is_finite() && goal_radius > 0.0) {
            return Err(invalid(
                "goal_radius",
                format!("must be positive and finite, got {goal_radius}"),
            ));
        }
        let sensor = FeatureSensor::new(BoxWorld::new(vec![table, block]), beta)?;
        let mut foot = block.min();
        foot.z -= BLOCK_FOOT;
        let collide = [table, AxisBox::new(foot, block.max())?];
        Ok(TableTask {
            collide,
            room,
            table,
            block,
            start,
            sensor,
            goal_radius,
        })
    }

    /// The standard task (see the module docs): room 2.6 m x 1.8 m x 1.6 m; table
    /// `[0.55, 2.05] x [0.6, 1.5] x [0, 0.75]`; block `[1.6, 1.65] x [1.2, 1.25] x [0.75, 0.8]`;
    /// start region `[0.55, 2.05] x [0.45, 1.5] x [0.75, 0.95]`; `beta = 250` per metre; goal
    /// radius 1.5 cm.
    pub fn standard() -> Self {
        let b = |a: [f64; 3], c: [f64; 3]| {
            AxisBox::new(Point3::from(a), Point3::from(c)).expect("an ordered box")
        };
        TableTask::new(
            b([0.0, 0.0, 0.0], [2.6, 1.8, 1.6]),
            b([0.55, 0.6, 0.0], [2.05, 1.5, 0.75]),
            b([1.6, 1.2, 0.75], [1.65, 1.25, 0.8]),
            b([0.55, 0.45, 0.75], [2.05, 1.5, 0.95]),
            250.0,
            0.015,
        )
        .expect("the standard task is valid")
    }

    /// Whether `p` is a possible start: in the start region and not inside the block.
    pub fn is_start(&self, p: Point3) -> bool {
        let b = self.block;
        self.start.contains(p) && !(0..3).all(|k| b.min()[k] < p[k] && p[k] < b.max()[k])
    }

    /// A point drawn uniformly from the possible starts (the start region less the block's
    /// inside, by rejection).
    pub fn uniform_start(&self, rng: &mut dyn Rng) -> Point3 {
        loop {
            let p = crate::table::uniform_in(&self.start, rng);
            if self.is_start(p) {
                return p;
            }
        }
    }

    /// The room: the hand never leaves it.
    pub fn room(&self) -> AxisBox<3> {
        self.room
    }

    /// The table (a solid box).
    pub fn table(&self) -> AxisBox<3> {
        self.table
    }

    /// The goal block (a solid box on the table top).
    pub fn block(&self) -> AxisBox<3> {
        self.block
    }

    /// The start region: the true start and the uniform prior are drawn from it.
    pub fn start_region(&self) -> AxisBox<3> {
        self.start
    }

    /// The height of the table top.
    pub fn top(&self) -> f64 {
        self.table.max().z
    }

    /// The point searches head for: the middle of the block's foot, on the table top (a hand
    /// sliding on the top towards it touches the block's side).
    pub fn goal(&self) -> Point3 {
        let c = (self.block.min().coords + self.block.max().coords) * 0.5;
        Point3::new(c.x, c.y, self.table.max().z)
    }

    /// The distance from the hand to the block within which the goal counts as reached.
    pub fn goal_radius(&self) -> f64 {
        self.goal_radius
    }

    /// The feature sensor over the table and the block (eq. 3.3).
    pub fn sensor(&self) -> &FeatureSensor<3> {
        &self.sensor
    }

    /// The solids the hand cannot enter: the table and the block.
    pub fn solids(&self) -> [AxisBox<3>; 2] {
        [self.table, self.block]
    }

    /// Whether a hand at `p` touches the block (within the goal radius of it).
    pub fn reached(&self, p: Point3) -> bool {
        self.block.distance(p) <= self.goal_radius
    }

    /// What a hand at `p` senses: the expected feature vector there (noise-free sensing, as
    /// the thesis assumes).
    pub fn sense(&self, p: Point3) -> FeatureVector {
        self.sensor.expected(p)
    }

    /// Whether `p` rests on a horizontal top (of the table or the block): on its plane, inside
    /// its closed footprint.
    pub fn on_top(&self, p: Point3) -> bool {
        self.near_top(p, ON_FACE)
    }

    /// Whether `p` is over a top (of the table or the block) and at most `gap` metres above it.
    pub fn near_top(&self, p: Point3, gap: f64) -> bool {
        self.solids().iter().any(|b| {
            (-ON_FACE..=gap).contains(&(p.z - b.max().z))
                && (0..2).all(|k| b.min()[k] <= p[k] && p[k] <= b.max()[k])
        })
    }

    /// A 3D frame over the room with cells of `cell` metres (for the filter's grid queries).
    pub fn frame(&self, cell: f64) -> Result<GridFrame<3>> {
        if !(cell.is_finite() && cell > 0.0) {
            return Err(invalid("cell", format!("must be positive, got {cell}")));
        }
        let n = |k: usize| ((self.room.max()[k] - self.room.min()[k]) / cell).ceil() as usize;
        let grid = Grid3::new(n(0).max(1), n(1).max(1), n(2).max(1))?;
        Ok(GridFrame::new(grid, cell, self.room.min())?)
    }

    /// `p` moved out of any solid it is inside (to the nearest face other than the bottom,
    /// which rests on the floor or the table) and into the room.
    pub(super) fn settle(&self, mut p: Point3) -> Point3 {
        for b in self.collide {
            if b.interior_contains(p) {
                let mut best = (f64::INFINITY, 0, 0.0);
                for k in 0..3 {
                    let faces = if k == 2 {
                        [b.max()[k], b.max()[k]]
                    } else {
                        [b.min()[k], b.max()[k]]
                    };
                    for face in faces {
                        let d = (p[k] - face).abs();
                        if d < best.0 {
                            best = (d, k, face);
                        }
                    }
                }
                p[best.1] = best.2;
            }
        }
        for k in 0..3 {
            p[k] = p[k].clamp(self.room.min()[k], self.room.max()[k]);
        }
        p
    }

    /// The hand's physics: `from` moved by the commanded displacement `delta`, sliding along
    /// every face of the table or the block it meets and stopped by the room's walls (see the
    /// module docs). A point inside a solid is first put on the solid's nearest face, and
    /// one outside the room on its wall; a non-finite `delta` leaves the point there.
    ///
    /// ```
    /// use haptic_core::{Point3, Vector3};
    /// use haptic_sim::table::TableTask;
    ///
    /// let task = TableTask::standard();
    /// // Down and forwards into the front of the table, below its top: it slides down the front
    /// // face (y = 0.6) and ends on it, 10 cm lower.
    /// let p = task.slide(Point3::new(1.0, 0.55, 0.7), Vector3::new(0.0, 0.1, -0.1));
    /// assert!((p - Point3::new(1.0, 0.6, 0.6)).norm() < 1e-12);
    /// ```
    pub fn slide(&self, from: Point3, delta: Vector3) -> Point3 {
        slide_among(&self.collide, &self.room, self.settle(from), delta)
    }
}

/// `p` (outside every solid, in the room) moved by `delta` through the boxes `collide`,
/// sliding along every face it meets and stopped by the walls of `room` (the physics of the
/// table and socket tasks); a non-finite `delta` leaves it there.
pub(crate) fn slide_among(
    collide: &[AxisBox<3>],
    room: &AxisBox<3>,
    mut p: Point3,
    delta: Vector3,
) -> Point3 {
    if !delta.iter().all(|v| v.is_finite()) {
        return p;
    }
    let mut rest = delta;
    // Every event blocks at least one axis for the rest of the step: at most three.
    for _ in 0..4 {
        if rest == Vector3::zeros() {
            break;
        }
        // The earliest event: entering a solid, or reaching a wall.
        let mut first: Option<(f64, [bool; 3], Vector3)> = None;
        for b in collide {
            if let Some((t, blocked, faces)) = entry(b, &p, &rest)
                && first.is_none_or(|f| t < f.0)
            {
                first = Some((t, blocked, faces));
            }
        }
        for k in 0..3 {
            let d = rest[k];
            if d == 0.0 {
                continue;
            }
            let wall = if d > 0.0 {
                room.max()[k]
            } else {
                room.min()[k]
            };
            let t = ((wall - p[k]) / d).max(0.0);
            if t < 1.0 && first.is_none_or(|f| t < f.0) {
                let mut blocked = [false; 3];
                blocked[k] = true;
                let mut faces = Vector3::zeros();
                faces[k] = wall;
                first = Some((t, blocked, faces));
            }
        }
        match first {
            None => {
                p += rest;
                break;
            }
            Some((t, blocked, faces)) => {
                p += rest * t;
                rest *= 1.0 - t;
                for k in 0..3 {
                    if blocked[k] {
                        p[k] = faces[k];
                        rest[k] = 0.0;
                    }
                }
            }
        }
    }
    for k in 0..3 {
        p[k] = p[k].clamp(room.min()[k], room.max()[k]);
    }
    p
}

/// Where the segment `p + s * rest`, `s` in `[0, 1)`, first enters the open box: the segment
/// parameter, the axes whose faces it meets there (within [`ON_FACE`]) and those faces'
/// coordinates; `None` if it never does.
fn entry(b: &AxisBox<3>, p: &Point3, rest: &Vector3) -> Option<(f64, [bool; 3], Vector3)> {
    let (mut enter, mut exit) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut starts = [f64::NEG_INFINITY; 3];
    let mut faces = Vector3::zeros();
    for k in 0..3 {
        let (lo, hi, x, d) = (b.min()[k], b.max()[k], p[k], rest[k]);
        if d == 0.0 {
            if !(lo < x && x < hi) {
                return None;
            }
            continue;
        }
        let (t1, t2) = ((lo - x) / d, (hi - x) / d);
        let (a, c) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
        starts[k] = a;
        faces[k] = if d > 0.0 { lo } else { hi };
        enter = enter.max(a);
        exit = exit.min(c);
    }
    if !(enter < exit && enter < 1.0 && exit > 0.0) {
        return None;
    }
    let t = enter.max(0.0);
    let mut blocked = [false; 3];
    for k in 0..3 {
        blocked[k] = rest[k] != 0.0 && (t - starts[k]) * rest[k].abs() <= ON_FACE;
    }
    Some((t, blocked, faces))
}

impl TableTask {
    /// A point drawn on the felt feature (a corner, an edge or a surface of the table or the
    /// block that the hand can reach), near `around`: of [`FEATURE_CANDIDATES`] points drawn
    /// uniformly on the feature (corners alike, edges by length, faces by area), one chosen
    /// with weights `exp(-|c - around|^2 / (2 spread^2))`.
    pub(super) fn feature_point_near(
        &self,
        felt: Feature,
        around: Point3,
        spread: f64,
        rng: &mut dyn Rng,
    ) -> Point3 {
        let mut candidates = [Point3::origin(); FEATURE_CANDIDATES];
        let mut weights = [0.0; FEATURE_CANDIDATES];
        for (c, w) in candidates.iter_mut().zip(&mut weights) {
            *c = self.feature_point(felt, rng);
            *w = (-(*c - around).norm_squared() / (2.0 * spread * spread)).exp();
        }
        let total: f64 = weights.iter().sum();
        if total.is_nan() || total <= 0.0 {
            // Every candidate is far from the belief: any of them.
            return candidates[0];
        }
        let mut u = total * rng.random::<f64>();
        for (c, w) in candidates.iter().zip(weights) {
            u -= w;
            if u <= 0.0 {
                return *c;
            }
        }
        candidates[FEATURE_CANDIDATES - 1]
    }

    /// A point drawn uniformly on a feature of the solids, among the parts the hand can touch
    /// (not on the floor, not inside the other solid); air is a point of the start region.
    pub(super) fn feature_point(&self, felt: Feature, rng: &mut dyn Rng) -> Point3 {
        for _ in 0..64 {
            // The box, by the measure of the feature on it (corners alike; edges by length,
            // faces by area).
            let measure = |b: &AxisBox<3>| {
                let e = b.max() - b.min();
                match felt {
                    Feature::Edge => e.x + e.y + e.z,
                    Feature::Surface => e.x * e.y + e.y * e.z + e.x * e.z,
                    _ => 1.0,
                }
            };
            let (mt, mb) = (measure(&self.table), measure(&self.block));
            let b = if rng.random::<f64>() * (mt + mb) < mt {
                self.table
            } else {
                self.block
            };
            let (lo, hi) = (b.min(), b.max());
            let pick = |k: usize, r: &mut dyn Rng| {
                if r.random::<f64>() < 0.5 {
                    lo[k]
                } else {
                    hi[k]
                }
            };
            let along = |k: usize, r: &mut dyn Rng| lo[k] + (hi[k] - lo[k]) * r.random::<f64>();
            let size = hi - lo;
            let p = match felt {
                Feature::Corner => Point3::from(Vector3::from_fn(|k, _| pick(k, rng))),
                Feature::Edge => {
                    // The free axis, by the total length of the edges along it.
                    let k = choose_axis([size.x, size.y, size.z], rng);
                    Point3::from(Vector3::from_fn(|i, _| {
                        if i == k { along(i, rng) } else { pick(i, rng) }
                    }))
                }
                Feature::Surface => {
                    // The fixed axis, by the area of the faces across it.
                    let k = choose_axis([size.y * size.z, size.x * size.z, size.x * size.y], rng);
                    Point3::from(Vector3::from_fn(|i, _| {
                        if i == k { pick(i, rng) } else { along(i, rng) }
                    }))
                }
                Feature::Air => {
                    let s = self.start;
                    Point3::from(Vector3::from_fn(|k, _| {
                        s.min()[k] + (s.max()[k] - s.min()[k]) * rng.random::<f64>()
                    }))
                }
            };
            // Reachable, and felt as that feature there (not under the block, where the two
            // solids meet).
            let floor = p.z <= self.room.min().z + ON_FACE;
            let inside = self.solids().iter().any(|s| s.interior_contains(p));
            let settled = (self.settle(p) - p).norm() <= ON_FACE;
            let sensed = felt == Feature::Air || Feature::strongest(&self.sense(p)) == felt;
            if !floor && !inside && settled && sensed && self.room.contains(p) {
                return p;
            }
        }
        self.settle(Point3::from(self.block.max().coords))
    }
}

/// How many points on a felt feature [`TableTask::feature_point_near`] chooses among.
const FEATURE_CANDIDATES: usize = 16;

/// An axis drawn with probabilities proportional to `sizes` (all finite, not all zero).
fn choose_axis(sizes: [f64; 3], rng: &mut dyn Rng) -> usize {
    let total: f64 = sizes.iter().sum();
    let mut u = total * rng.random::<f64>();
    for (k, s) in sizes.iter().enumerate() {
        u -= s;
        if u <= 0.0 {
            return k;
        }
    }
    2
}
