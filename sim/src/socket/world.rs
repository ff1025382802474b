//! The socket world: the wall and the socket, their contact physics, the binary contact
//! features and their likelihoods, and the compression of the point-mass belief.

use super::episode::SocketStart;
use crate::{Error, Result};
use haptic_core::sensing::AxisBox;
use haptic_core::{Cell, Grid3, GridFrame, GridMarginal, Point3, Vector3};
use haptic_pmf::PointMassFilter;
use haptic_policy::BeliefFeatures;
use rand::{Rng, RngExt};

/// The number of distinct readings: five binary features.
pub const READINGS: usize = 32;

/// Points closer than this (metres) to a face count as touching it.
const TOUCH: f64 = 1e-3;

/// How far the socket's collision box reaches into the wall (metres).
const SOCKET_FOOT: f64 = 1e-3;

/// Cells within this relative margin of the largest mass are tied for the most likely one,
/// and the tie is broken at random.
const TIE: f64 = 1e-9;

/// The five binary contact features of the socket task (section 4.4.1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Touch {
    /// The plug touches the wall or the socket.
    pub contact: bool,
    /// A feature on the left (`-y`).
    pub left: bool,
    /// A feature on the right (`+y`).
    pub right: bool,
    /// A feature below (`-z`).
    pub down: bool,
    /// A feature above (`+z`).
    pub up: bool,
}

impl Touch {
    /// The reading as a number in `0..32`: bit 0 contact, then left, right, down, up.
    pub fn code(self) -> usize {
        usize::from(self.contact)
            | usize::from(self.left) << 1
            | usize::from(self.right) << 2
            | usize::from(self.down) << 3
            | usize::from(self.up) << 4
    }

    /// The reading of a code (bits above the fifth are ignored).
    pub fn from_code(code: usize) -> Touch {
        Touch {
            contact: code & 1 != 0,
            left: code & 2 != 0,
            right: code & 4 != 0,
            down: code & 8 != 0,
            up: code & 16 != 0,
        }
    }

    /// Whether an edge, a side or the ring is felt in some direction.
    pub fn any_direction(self) -> bool {
        self.left || self.right || self.down || self.up
    }
}

pub(super) fn param(name: &'static str, reason: String) -> Error {
    Error::InvalidParameter { name, reason }
}

/// The shape of a socket task; [`SocketTask::new`] validates it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SocketGeometry {
    /// The workspace: the filter's grid covers it, and the plug never leaves it.
    pub room: AxisBox<3>,
    /// The wall, a solid box whose face `x = wall.min().x` faces the searcher.
    pub wall: AxisBox<3>,
    /// The socket plate, a solid box standing out of the wall's face (its back on the face).
    pub socket: AxisBox<3>,
    /// The radius of the ring on the socket's face (metres, around the face's centre).
    pub ring_radius: f64,
    /// The start region, a box in the air in front of the wall.
    pub start: AxisBox<3>,
    /// On the wall's face, edges within this distance are felt (metres).
    pub edge_band: f64,
    /// On the socket's face, its borders and the ring within this distance are felt.
    pub socket_band: f64,
    /// The side of the filter's cubic cells (metres); the room's sides must be whole multiples.
    pub cell: f64,
}

/// The socket-search task: geometry, the filter's grid and the tabulated likelihoods of every
/// reading, validated and built once.
#[derive(Clone, Debug)]
pub struct SocketTask {
    pub(super) geometry: SocketGeometry,
    pub(super) frame: GridFrame<3>,
    epsilon: f64,
    /// `likelihoods[code][cell]`: the likelihood of each reading in each cell.
    pub(super) likelihoods: Vec<Vec<f64>>,
    /// Whether each cell has a point outside the solids.
    pub(super) free: Vec<bool>,
}

fn boxed(a: [f64; 3], b: [f64; 3]) -> AxisBox<3> {
    AxisBox::new(Point3::from(a), Point3::from(b)).expect("an ordered box")
}

impl SocketGeometry {
    /// The geometry of [`SocketTask::standard`], with the socket's centre at `(y, z)` on the
    /// wall's face.
    pub fn standard_with_socket_at(y: f64, z: f64) -> SocketGeometry {
        SocketGeometry {
            room: boxed([-0.6, -0.6, -0.36], [0.04, 0.6, 0.36]),
            wall: boxed([0.0, -0.5, -0.25], [0.04, 0.5, 0.25]),
            socket: boxed([-0.025, y - 0.04, z - 0.04], [0.0, y + 0.04, z + 0.04]),
            ring_radius: 0.02,
            start: boxed([-0.5, -0.25, 0.0], [-0.4, 0.25, 0.2]),
            edge_band: 0.025,
            socket_band: 0.006,
            cell: 0.02,
        }
    }

    fn validate(&self) -> Result<()> {
        let (room, wall, socket, start) = (&self.room, &self.wall, &self.socket, &self.start);
        if !room.contains_box(wall) {
            return Err(param("wall", "must lie inside the room".into()));
        }
        let socket_ok = socket.max().x == wall.min().x
            && socket.min().x < socket.max().x
            && (1..3).all(|k| wall.min()[k] < socket.min()[k] && socket.max()[k] < wall.max()[k])
            && room.contains_box(socket);
        if !socket_ok {
            return Err(param(
                "socket",
                "must stand out of the wall's face (its back on the face, its footprint inside it)"
                    .into(),
            ));
        }
        let half = 0.5 * (socket.max().y - socket.min().y).min(socket.max().z - socket.min().z);
        if !(self.ring_radius.is_finite() && self.ring_radius > 0.0 && self.ring_radius < half) {
            return Err(param(
                "ring_radius",
                format!(
                    "must be positive and inside the socket's face, got {}",
                    self.ring_radius
                ),
            ));
        }
        let volume: f64 = (0..3).map(|k| start.max()[k] - start.min()[k]).product();
        if volume.is_nan()
            || volume <= 0.0
            || !room.contains_box(start)
            || start.max().x > socket.min().x
        {
            return Err(param(
                "start",
                "must be a box of positive volume in the room, in front of the socket".into(),
            ));
        }
        if start.interiors_overlap(wall) || start.interiors_overlap(socket) {
            return Err(param(
                "start",
                "must not overlap the wall or the socket".into(),
            ));
        }
        for (name, v) in [
            ("edge_band", self.edge_band),
            ("socket_band", self.socket_band),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(param(name, format!("must be positive and finite, got {v}")));
            }
        }
        if !(self.cell.is_finite() && self.cell > 0.0) {
            return Err(param(
                "cell",
                format!("must be positive and finite, got {}", self.cell),
            ));
        }
        for k in 0..3 {
            let n = (room.max()[k] - room.min()[k]) / self.cell;
            if (n - n.round()).abs() > 1e-6 || n.round() < 1.0 || n > 4096.0 {
                return Err(param(
                    "cell",
                    format!(
                        "the room's side {k} must be a whole number (1 to 4096) of cells, got {n}"
                    ),
                ));
            }
        }
        Ok(())
    }
}

impl SocketTask {
    /// The task of `geometry`, with each feature read wrongly with probability `epsilon` in
    /// `(0, 0.5)` (module docs). Errors: `InvalidParameter` on a geometry that is not a wall
    /// with a socket and a start region in front of it, or a room that is not whole cells.
    pub fn new(geometry: SocketGeometry, epsilon: f64) -> Result<Self> {
        geometry.validate()?;
        if !(epsilon > 0.0 && epsilon < 0.5) {
            return Err(param(
                "epsilon",
                format!("must be in (0, 0.5), got {epsilon}"),
            ));
        }
        let g = &geometry;
        let n = |k: usize| ((g.room.max()[k] - g.room.min()[k]) / g.cell).round() as usize;
        let frame = GridFrame::new(Grid3::new(n(0), n(1), n(2))?, g.cell, g.room.min())?;
        let mut task = SocketTask {
            geometry,
            frame,
            epsilon,
            likelihoods: Vec::new(),
            free: Vec::new(),
        };
        task.tabulate();
        Ok(task)
    }

    /// The standard task with the socket at the wall's centre (module docs), `epsilon = 0.02`.
    pub fn standard() -> Result<Self> {
        Self::new(SocketGeometry::standard_with_socket_at(0.0, 0.0), 0.02)
    }

    /// The same task with the socket moved so that its centre is at `(y, z)` on the wall's
    /// face (the generalisation test of section 4.7.4).
    pub fn with_socket_at(&self, y: f64, z: f64) -> Result<Self> {
        let s = self.geometry.socket;
        let (hy, hz) = (0.5 * (s.max().y - s.min().y), 0.5 * (s.max().z - s.min().z));
        let socket = AxisBox::new(
            Point3::new(s.min().x, y - hy, z - hz),
            Point3::new(s.max().x, y + hy, z + hz),
        )?;
        Self::new(
            SocketGeometry {
                socket,
                ..self.geometry
            },
            self.epsilon,
        )
    }

    /// The geometry.
    pub fn geometry(&self) -> &SocketGeometry {
        &self.geometry
    }

    /// The filter's grid over the room.
    pub fn frame(&self) -> GridFrame<3> {
        self.frame
    }

    /// The probability that a feature is read wrongly.
    pub fn epsilon(&self) -> f64 {
        self.epsilon
    }

    /// On the wall's face, edges within this distance (metres) are felt.
    pub fn edge_band(&self) -> f64 {
        self.geometry.edge_band
    }

    /// The centre of the socket's face: the goal, and the origin of the socket's frame in which
    /// the belief features are given.
    pub fn goal(&self) -> Point3 {
        let s = &self.geometry.socket;
        Point3::new(
            s.min().x,
            0.5 * (s.min().y + s.max().y),
            0.5 * (s.min().z + s.max().z),
        )
    }

    fn solids(&self) -> [AxisBox<3>; 2] {
        [self.geometry.wall, self.geometry.socket]
    }

    /// The solids as the physics sees them: the socket reaches [`SOCKET_FOOT`] into the wall,
    /// so that a plug sliding on the wall's face (exactly at the socket's back plane) meets its
    /// sides.
    fn collide(&self) -> [AxisBox<3>; 2] {
        let s = self.geometry.socket;
        let mut back = s.max();
        back.x += SOCKET_FOOT;
        [
            self.geometry.wall,
            AxisBox::new(s.min(), back).expect("the socket box, deepened"),
        ]
    }

    /// Whether `p` is strictly inside the wall or the socket.
    pub fn in_solid(&self, p: Point3) -> bool {
        self.solids().iter().any(|b| b.interior_contains(p))
    }

    /// The plug's physics: `from` moved by the commanded displacement `delta`, sliding along
    /// every face of the wall or the socket it meets and stopped by the room's limits. A point
    /// inside a solid is first put on its front face, one outside the room on its limit; a
    /// non-finite `delta` leaves the point there.
    pub fn slide(&self, from: Point3, delta: Vector3) -> Point3 {
        let room = &self.geometry.room;
        let mut p = from;
        for k in 0..3 {
            p[k] = p[k].clamp(room.min()[k], room.max()[k]);
        }
        for b in self.solids() {
            if b.interior_contains(p) {
                p.x = b.min().x;
            }
        }
        crate::table::slide_among(&self.collide(), room, p, delta)
    }

    /// What the plug feels at `p` (module docs).
    pub fn feel(&self, p: Point3) -> Touch {
        self.feel_within(p, TOUCH)
    }

    /// Whether the plug at `p` touches the socket: the search's goal.
    pub fn reached(&self, p: Point3) -> bool {
        let s = &self.geometry.socket;
        s.distance(p) <= TOUCH && !s.interior_contains(p)
    }

    /// The features at `p`, counting faces within `reach` as touched.
    fn feel_within(&self, p: Point3, reach: f64) -> Touch {
        let g = &self.geometry;
        let (w, s) = (&g.wall, &g.socket);
        let mut t = Touch::default();
        let near = |gap: f64| (-TOUCH..=reach).contains(&gap);
        let inside = |b: &AxisBox<3>, k: usize| (b.min()[k]..=b.max()[k]).contains(&p[k]);
        let on_socket_face = inside(s, 1) && inside(s, 2) && near(s.min().x - p.x);
        let on_wall = inside(w, 1) && inside(w, 2) && near(w.min().x - p.x) && !on_socket_face;
        // On a face, its borders within `band` are felt in their directions.
        let borders = |t: &mut Touch, b: &AxisBox<3>, band: f64| {
            t.contact = true;
            t.left |= p.y - b.min().y <= band;
            t.right |= b.max().y - p.y <= band;
            t.down |= p.z - b.min().z <= band;
            t.up |= b.max().z - p.z <= band;
        };
        if on_wall {
            borders(&mut t, w, g.edge_band);
        }
        if on_socket_face {
            borders(&mut t, s, g.socket_band);
            let band = g.socket_band;
            let c = self.goal();
            let (dy, dz) = (p.y - c.y, p.z - c.z);
            if ((dy * dy + dz * dz).sqrt() - g.ring_radius).abs() <= band {
                if dy.abs() >= dz.abs() {
                    t.left |= dy < 0.0;
                    t.right |= dy > 0.0;
                } else {
                    t.down |= dz < 0.0;
                    t.up |= dz > 0.0;
                }
            }
        }
        // The workspace's sides, top and bottom are felt like walls, on their side.
        let room = &g.room;
        for k in 1..3 {
            let (lo, hi) = (p[k] - room.min()[k] <= reach, room.max()[k] - p[k] <= reach);
            t.contact |= lo || hi;
            if k == 1 {
                t.left |= lo;
                t.right |= hi;
            } else {
                t.down |= lo;
                t.up |= hi;
            }
        }
        // Against the socket's sides: the socket is felt in its direction.
        if inside(s, 0) {
            let (iy, iz) = (inside(s, 1), inside(s, 2));
            if iz && near(s.min().y - p.y) {
                t.contact = true;
                t.right = true;
            }
            if iz && near(p.y - s.max().y) {
                t.contact = true;
                t.left = true;
            }
            if iy && near(s.min().z - p.z) {
                t.contact = true;
                t.up = true;
            }
            if iy && near(p.z - s.max().z) {
                t.contact = true;
                t.down = true;
            }
        }
        t
    }

    /// Fills the likelihood tables (module docs).
    fn tabulate(&mut self) {
        let (frame, h, e) = (self.frame, self.geometry.cell, self.epsilon);
        let grid = frame.grid();
        let n = grid.len();
        // The per-point model by the number of mismatched features.
        let by_mismatch: [f64; 6] =
            std::array::from_fn(|m| (1.0 - e).powi(5 - m as i32) * e.powi(m as i32));
        let mut counts = vec![[0u8; READINGS]; 0];
        counts.reserve(n);
        let mut free = vec![false; n];
        grid.for_each_cell(|i, c| {
            let centre = frame.world_from_cell(c);
            let mut hist = [0u8; READINGS];
            for a in 0..27 {
                let off = Vector3::new(
                    (a % 3) as f64 - 1.0,
                    ((a / 3) % 3) as f64 - 1.0,
                    (a / 9) as f64 - 1.0,
                ) * (h / 3.0);
                let q = centre + off;
                if self.in_solid(q) {
                    continue;
                }
                hist[self.feel_within(q, h).code()] += 1;
            }
            free[i] = hist.iter().any(|&k| k > 0);
            counts.push(hist);
        });
        self.likelihoods = (0..READINGS)
            .map(|o| {
                counts
                    .iter()
                    .map(|hist| {
                        let mut l = 0.0;
                        for (f, &k) in hist.iter().enumerate() {
                            if k > 0 {
                                let m = (o ^ f).count_ones() as usize;
                                l += f64::from(k) * by_mismatch[m];
                            }
                        }
                        l / 27.0
                    })
                    .collect()
            })
            .collect();
        self.free = free;
    }

    /// The likelihood of a reading in every cell of [`SocketTask::frame`] (x fastest).
    pub fn likelihood(&self, touch: Touch) -> &[f64] {
        &self.likelihoods[touch.code()]
    }

    /// The prior of a start: uniform over the cells whose centres lie in the start region,
    /// with, for a start whose believed position is set, the most likely cell at that
    /// position (module docs of [`SocketStart`]).
    pub fn prior(&self, start: &SocketStart) -> Result<GridMarginal<3>> {
        let s = &self.geometry.start;
        let w: Vec<f64> = (0..self.frame.grid().len())
            .map(|i| {
                let c = self.frame.world_from_cell(self.frame.grid().cell_inside(i));
                if !s.contains(c) || !self.free[i] {
                    return 0.0;
                }
                match start.believed {
                    None => 1.0,
                    Some(b) => {
                        let d2 = (c - b).norm_squared();
                        1.0 + BUMP * (-0.5 * d2 / (BUMP_SD * BUMP_SD)).exp()
                    }
                }
            })
            .collect();
        Ok(GridMarginal::from_weights(self.frame.grid(), w)?)
    }

    /// A uniform belief over every cell the plug can be in: the belief a search restarts from
    /// when its evidence contradicts every hypothesis.
    pub(super) fn lost(&self) -> Result<GridMarginal<3>> {
        let w = self.free.iter().map(|&f| f64::from(u8::from(f))).collect();
        Ok(GridMarginal::from_weights(self.frame.grid(), w)?)
    }

    /// The belief compressed to `[x_map, U]` (section 4.4.2): the most likely cell's centre in
    /// the socket's frame (relative to [`SocketTask::goal`]) and the differential entropy in
    /// nats. Cells within a relative `1e-9` of the largest mass are tied, and `rng` picks one
    /// of them uniformly (one draw), so that a flat belief favours no place: a searcher acting
    /// on `x_map` of a uniform belief heads for a random one of its cells.
    pub fn compress(&self, pmf: &PointMassFilter<3>, rng: &mut dyn Rng) -> BeliefFeatures<3> {
        let mass = pmf.mass();
        let grid = self.frame.grid();
        let top = mass.iter().copied().fold(0.0, f64::max);
        let cut = top * (1.0 - TIE);
        let tied = mass.iter().filter(|&&m| m >= cut).count();
        let pick = if tied > 1 {
            rng.random_range(0..tied)
        } else {
            0
        };
        let at = mass
            .iter()
            .enumerate()
            .filter(|(_, m)| **m >= cut)
            .nth(pick)
            .map_or(0, |(i, _)| i);
        let best = self.frame.world_from_cell(grid.cell_inside(at));
        BeliefFeatures {
            map: Point3::from(best - self.goal()),
            entropy: haptic_policy::compress::grid_entropy(mass, &self.frame),
        }
    }
}

/// The weight of the bump at a start's believed position over the uniform prior (1 + this at
/// its centre).
const BUMP: f64 = 2.0;

/// The standard deviation (metres) of that bump.
const BUMP_SD: f64 = 0.03;

impl SocketTask {
    /// Whether the plug at `p` rests on a face that faces the searcher (the wall's or the
    /// socket's), the faces the contact rule presses on.
    pub(super) fn facing_face(&self, p: Point3) -> bool {
        self.solids().iter().any(|b| {
            (b.min().x - p.x).abs() <= TOUCH
                && (1..3).all(|k| (b.min()[k]..=b.max()[k]).contains(&p[k]))
        })
    }

    /// The cell of the grid holding `p` (`None` outside the room).
    pub fn cell_of(&self, p: Point3) -> Option<Cell<3>> {
        self.frame.cell_from_world(&p)
    }
}
