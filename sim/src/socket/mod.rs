//! The power-socket search in 3D (thesis, chapter 4, sections 4.3-4.4 and figure 4.1).
//!
//! A plug held at a known orientation searches a wall for a power socket. It feels only binary
//! contact features (section 4.4.1): whether it touches something, and in which of the four
//! cardinal directions of the wall's plane an edge, a side or the socket's ring is felt. It
//! knows how far it has moved. Its belief over its own position is the thesis's point-mass
//! filter ([`PointMassFilter`]): a 3D grid over the workspace whose motion update shifts the
//! belief by the measured displacement and blurs it with a kernel whose covariance grows with
//! the displacement, and whose measurement update multiplies the likelihood of the felt
//! feature, precomputed per cell. The belief is compressed to `[x_map, U]` (section 4.4.2),
//! with `x_map` given in the socket's frame.
//!
//! ```
//! use haptic_core::{Point3, Vector3};
//! use haptic_policy::{Greedy, SpeedLaw};
//! use haptic_sim::socket::{SocketConfig, SocketStart, SocketTask, run_socket_episode};
//! use rand::SeedableRng;
//!
//! let task = SocketTask::standard()?;
//! // Pushed 10 cm into the wall from 5 cm in front of it, the plug stops on its face and
//! // feels the contact.
//! let p = task.slide(Point3::new(-0.05, 0.3, 0.1), Vector3::new(0.1, 0.0, 0.0));
//! assert_eq!(p, Point3::new(0.0, 0.3, 0.1));
//! assert!(task.feel(p).contact);
//!
//! // A greedy search from in front of the socket, with the belief uniform over the start
//! // region: the goal is the socket's face, the origin of the socket's frame.
//! let mut greedy = Greedy::new(SpeedLaw::new(Point3::origin(), 0.1, 0.005, 0.02)?);
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
//! let config = SocketConfig { max_steps: 80, ..SocketConfig::default() };
//! let episode = run_socket_episode(&task, &SocketStart::center(&task), &mut greedy, &config, &mut rng)?;
//! assert_eq!(episode.path.len(), episode.steps + 1);
//! assert_eq!(episode.features.len(), episode.steps + 1);
//! assert!(episode.distance > 0.3); // it has at least reached the wall
//! # Ok::<(), haptic_sim::Error>(())
//! ```
//!
//! ## Geometry
//! World coordinates in metres: `x` points from the searcher into the wall, `y` runs along the
//! wall from left to right, `z` up. [`SocketTask::standard`] is a 1 m x 0.5 m wall whose face is
//! the plane `x = 0`, an 8 cm square socket plate standing 2.5 cm out of its centre with a ring
//! of radius 2 cm on its face, and a start region of 10 cm x 50 cm x 20 cm in the air 40 to
//! 50 cm in front of the wall, at and above the socket's height (figure 4.1). The workspace
//! (the filter's grid, 2 cm cells) reaches 10 cm past the wall's sides and 11 cm past its top
//! and bottom, and 4 cm behind the wall's face; its limits stop the plug. Its sides, top and
//! bottom are felt like walls (a frame around the set-up), so that a plug that has passed the
//! wall's edge is not stopped there without a sensation; its front and back are not felt (a
//! plug past the wall's edge feels no wall behind it).
//!
//! ## Features
//! [`Touch`] holds the five binary features of the thesis: `contact`, and `left`, `right`,
//! `down`, `up` (the directions `-y`, `+y`, `-z`, `+z` in the wall's plane). On the wall's
//! face within [`SocketTask::edge_band`] of one of its edges, the direction of that edge is set
//! (two near a corner); on the socket's face, the direction of the socket's nearby border, and
//! of the ring where the plug rests on it (the direction from the socket's centre); against a
//! side of the socket, the direction of the socket; against a side, the top or the bottom of the
//! workspace, contact and that limit's direction. The plug feels a face
//! it touches (within 1 mm). The search ends when the plug touches the socket (its sides or its face: the
//! socket's edge is found), the thesis's first condition, evaluated in simulation there too.
//!
//! ## Measurement model
//! Each of the five features is read wrongly with probability [`SocketConfig`]'s `epsilon`,
//! independently. The belief resolves the plug to a cell, so the likelihood of a reading in a
//! cell is its average over 27 points spread evenly through the cell (3 per axis) of the
//! per-feature model, with the features of each point computed as if faces within one cell
//! were touched; points inside the wall or the socket contribute zero (the plug cannot be
//! there). The likelihoods of all 32 readings are tabulated once per task.
//!
//! ## Physics and control
//! The plug moves through [`SocketTask::slide`]: where its path meets a face, the part of the
//! rest of the move normal to it is dropped and it slides along it. While the plug touches a
//! face facing it (the wall or the socket's face), a command that does not pull back at least
//! [`SocketConfig::hold_slope`] times as fast as it moves sideways presses on by
//! [`SocketConfig::press`] instead of its `x` part, standing in for the thesis's hybrid
//! force controller, which keeps a constant contact force along `x` (section 4.6). The filter
//! is moved by the plug's measured displacement (the thesis's measured velocity): the true
//! displacement plus Gaussian noise of the covariance the filter's motion model assumes,
//! `sigma0^2 + k |v|` per axis ([`SocketConfig`]), so that the model is right about its
//! sensor and a belief can still drift from the truth, as a blindfolded searcher's does. A
//! hypothesis that the move would carry into a solid, or off the workspace, is ruled out.

pub mod teacher;

use crate::{Error, Result};
use haptic_core::sensing::AxisBox;
use haptic_core::{BayesFilter, Cell, Grid3, GridFrame, GridMarginal, Point3, Vector3};
use haptic_pmf::{PmfConfig, PointMassFilter};
use haptic_policy::critic::Transitions;
use haptic_policy::gmm::Samples;
use haptic_policy::random::gaussian3;
use haptic_policy::{BeliefFeatures, Policy};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The number of distinct readings: five binary features.
pub const READINGS: usize = 32;

/// Points closer than this (metres) to a face count as touching it.
const TOUCH: f64 = 1e-3;

/// How far the socket's collision box reaches into the wall (metres).
const SOCKET_FOOT: f64 = 1e-3;

/// Ties of the most likely cell within this relative margin of the largest mass are broken
/// toward the centre of the tied cells.
const TIE: f64 = 1e-9;

/// The five binary contact features of the socket task (section 4.4.1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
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

fn param(name: &'static str, reason: String) -> Error {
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
    geometry: SocketGeometry,
    frame: GridFrame<3>,
    epsilon: f64,
    /// `likelihoods[code][cell]`: the likelihood of each reading in each cell.
    likelihoods: Vec<Vec<f64>>,
    /// Whether each cell has a point outside the solids.
    free: Vec<bool>,
}

fn boxed(a: [f64; 3], b: [f64; 3]) -> AxisBox<3> {
    AxisBox::new(Point3::from(a), Point3::from(b)).expect("an ordered box")
}

fn within(inner: &AxisBox<3>, outer: &AxisBox<3>) -> bool {
    outer.contains(inner.min()) && outer.contains(inner.max())
}

fn overlap(a: &AxisBox<3>, b: &AxisBox<3>) -> bool {
    (0..3).all(|k| a.min()[k] < b.max()[k] && b.min()[k] < a.max()[k])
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
        if !within(wall, room) {
            return Err(param("wall", "must lie inside the room".into()));
        }
        let socket_ok = socket.max().x == wall.min().x
            && socket.min().x < socket.max().x
            && (1..3).all(|k| wall.min()[k] < socket.min()[k] && socket.max()[k] < wall.max()[k])
            && within(socket, room);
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
            || !within(start, room)
            || start.max().x > socket.min().x
        {
            return Err(param(
                "start",
                "must be a box of positive volume in the room, in front of the socket".into(),
            ));
        }
        if overlap(start, wall) || overlap(start, socket) {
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
    fn lost(&self) -> Result<GridMarginal<3>> {
        let w = self.free.iter().map(|&f| f64::from(u8::from(f))).collect();
        Ok(GridMarginal::from_weights(self.frame.grid(), w)?)
    }

    /// The belief compressed to `[x_map, U]` (section 4.4.2): the most likely cell's centre in
    /// the socket's frame (relative to [`SocketTask::goal`]; ties within a relative `1e-9` of
    /// the largest mass go to the tied cell nearest the tied cells' mean, so that a uniform
    /// belief's most likely position is its centre) and the differential entropy in nats.
    pub fn compress(&self, pmf: &PointMassFilter<3>) -> BeliefFeatures<3> {
        let mass = pmf.mass();
        let grid = self.frame.grid();
        let top = mass.iter().copied().fold(0.0, f64::max);
        let cut = top * (1.0 - TIE);
        let (mut sum, mut count) = (Vector3::zeros(), 0usize);
        for (i, &m) in mass.iter().enumerate() {
            if m >= cut {
                sum += self.frame.world_from_cell(grid.cell_inside(i)).coords;
                count += 1;
            }
        }
        let mean = Point3::from(sum / count.max(1) as f64);
        let mut best = (f64::INFINITY, Point3::origin());
        for (i, &m) in mass.iter().enumerate() {
            if m >= cut {
                let c = self.frame.world_from_cell(grid.cell_inside(i));
                let d = (c - mean).norm_squared();
                if d < best.0 {
                    best = (d, c);
                }
            }
        }
        BeliefFeatures {
            map: Point3::from(best.1 - self.goal()),
            entropy: haptic_policy::compress::grid_entropy(mass, &self.frame),
        }
    }
}

/// The weight of the bump at a start's believed position over the uniform prior (1 + this at
/// its centre).
const BUMP: f64 = 2.0;

/// The standard deviation (metres) of that bump.
const BUMP_SD: f64 = 0.03;

/// Where a search starts: the plug's true position and, optionally, a believed position.
///
/// The prior is uniform over the start region (the teachers were told they start in it); with
/// a believed position it is raised around it by a Gaussian bump (3 cm standard deviation,
/// three times the uniform level at its centre), which makes that point the most likely
/// position while the belief still covers the region: the set initial beliefs of experiments
/// 2 and of the generalisation test (figures 4.7 and 4.14).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SocketStart {
    /// The plug's true position.
    pub truth: Point3,
    /// The believed position (`None`: the uniform prior's centre).
    pub believed: Option<Point3>,
}

impl SocketStart {
    fn at(task: &SocketTask, y: f64, z: f64) -> Point3 {
        let s = task.geometry.start;
        Point3::new(0.5 * (s.min().x + s.max().x), y, z)
    }

    fn mid_z(task: &SocketTask) -> f64 {
        let s = task.geometry.start;
        0.5 * (s.min().z + s.max().z)
    }

    fn side(task: &SocketTask) -> f64 {
        let s = task.geometry.start;
        0.4 * (s.max().y - s.min().y)
    }

    /// Experiment 1, *Center*: in the middle of the start region, facing the middle of the
    /// wall; uniform prior.
    pub fn center(task: &SocketTask) -> Self {
        let s = task.geometry.start;
        SocketStart {
            truth: Self::at(task, 0.5 * (s.min().y + s.max().y), Self::mid_z(task)),
            believed: None,
        }
    }

    /// Experiment 1, *Left*: 40% of the start region's width left of its middle.
    pub fn left(task: &SocketTask) -> Self {
        let c = Self::center(task).truth;
        SocketStart {
            truth: Point3::new(c.x, c.y - Self::side(task), c.z),
            believed: None,
        }
    }

    /// Experiment 1, *Right*: 40% of the start region's width right of its middle.
    pub fn right(task: &SocketTask) -> Self {
        let c = Self::center(task).truth;
        SocketStart {
            truth: Point3::new(c.x, c.y + Self::side(task), c.z),
            believed: None,
        }
    }

    /// Experiment 2, *Case 1*: the belief set at the start region's left end, the plug in its
    /// middle.
    pub fn case1(task: &SocketTask) -> Self {
        let s = task.geometry.start;
        let c = Self::center(task).truth;
        SocketStart {
            truth: c,
            believed: Some(Point3::new(c.x, s.min().y + 0.01, c.z)),
        }
    }

    /// Experiment 2, *Case 2*: the belief set at the start region's right end, the plug at its
    /// left end.
    pub fn case2(task: &SocketTask) -> Self {
        let s = task.geometry.start;
        let c = Self::center(task).truth;
        SocketStart {
            truth: Point3::new(c.x, s.min().y + 0.01, c.z),
            believed: Some(Point3::new(c.x, s.max().y - 0.01, c.z)),
        }
    }

    /// The generalisation test's *Fixed* start (figure 4.14): the belief set in the middle of
    /// the start region, the plug 40% of the region's width to the right of it.
    pub fn fixed(task: &SocketTask) -> Self {
        let c = Self::center(task).truth;
        SocketStart {
            truth: Point3::new(c.x, c.y + Self::side(task), c.z),
            believed: Some(c),
        }
    }

    /// Experiment 3: `nx * ny * nz` true starts at the centres of a regular grid of blocks over
    /// the start region (x fastest), uniform prior; `3 x 10 x 5` gives the thesis's 150.
    pub fn grid(task: &SocketTask, nx: usize, ny: usize, nz: usize) -> Vec<Self> {
        let s = task.geometry.start;
        let at = |k: usize, i: usize, n: usize| {
            s.min()[k] + (i as f64 + 0.5) / n as f64 * (s.max()[k] - s.min()[k])
        };
        let mut out = Vec::with_capacity(nx * ny * nz);
        for iz in 0..nz {
            for iy in 0..ny {
                for ix in 0..nx {
                    out.push(SocketStart {
                        truth: Point3::new(at(0, ix, nx), at(1, iy, ny), at(2, iz, nz)),
                        believed: None,
                    });
                }
            }
        }
        out
    }

    /// A true start drawn uniformly in the start region, uniform prior.
    pub fn uniform(task: &SocketTask, rng: &mut dyn Rng) -> Self {
        let s = task.geometry.start;
        SocketStart {
            truth: crate::table::uniform_in(&s, rng),
            believed: None,
        }
    }

    fn validate(&self, task: &SocketTask) -> Result<()> {
        let s = task.geometry.start;
        if !s.contains(self.truth) {
            return Err(param(
                "start",
                format!(
                    "the true start {:?} is outside the start region",
                    self.truth
                ),
            ));
        }
        if let Some(b) = self.believed
            && !s.contains(b)
        {
            return Err(param(
                "start",
                format!("the believed start {b:?} is outside the start region"),
            ));
        }
        Ok(())
    }
}

/// Parameters of a socket episode, validated by [`SocketConfig::validate`] (every episode runs
/// it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SocketConfig {
    /// The episode ends after this many control steps if the socket is not found.
    pub max_steps: usize,
    /// The noise of the measured displacement, which the filter's motion model assumes:
    /// standard deviation at rest (metres) and growth of the variance with the displacement
    /// (m²/m), `Sigma = sigma0^2 + k |v|` per axis (section 4.4.1).
    pub sigma0: f64,
    /// See `sigma0`.
    pub k: f64,
    /// How far (metres) the plug presses on a face it touches in a step (module docs).
    pub press: f64,
    /// A command pulls away from a touched face only if its `-x` part exceeds this many times
    /// its sideways part (module docs; 0 never holds the plug on a face).
    pub hold_slope: f64,
}

impl Default for SocketConfig {
    /// 300 steps, no noise at rest, `k = 0.002` m²/m (a 4.5 cm standard deviation after a
    /// metre), a 5 mm press, hold slope 0.5.
    fn default() -> Self {
        SocketConfig {
            max_steps: 300,
            sigma0: 0.0,
            k: 0.002,
            press: 0.005,
            hold_slope: 0.5,
        }
    }
}

impl SocketConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if self.max_steps == 0 {
            return Err(param("max_steps", "at least one step is needed".into()));
        }
        for (name, v) in [
            ("sigma0", self.sigma0),
            ("k", self.k),
            ("press", self.press),
            ("hold_slope", self.hold_slope),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(param(
                    name,
                    format!("must be finite and non-negative, got {v}"),
                ));
            }
        }
        Ok(())
    }

    fn pmf(&self) -> PmfConfig {
        PmfConfig {
            sigma0: self.sigma0,
            k: self.k,
            ..PmfConfig::default()
        }
    }
}

/// The record of one socket episode.
#[derive(Clone, Debug, PartialEq)]
pub struct SocketEpisode {
    /// The true plug positions: the start, then one per step (`steps + 1` points).
    pub path: Vec<Point3>,
    /// The belief features (socket frame) before each step and after the last (`steps + 1`).
    pub features: Vec<BeliefFeatures<3>>,
    /// The commanded displacements after the contact rule (metres), one per step.
    pub commands: Vec<Vector3>,
    /// What the plug felt: at the start, then after each step (`steps + 1`).
    pub touches: Vec<Touch>,
    /// The distance travelled along the true path (metres).
    pub distance: f64,
    /// Whether the plug found the socket.
    pub reached: bool,
    /// The number of control steps taken.
    pub steps: usize,
    /// How often the belief was restarted because a reading contradicted it entirely.
    pub restarts: usize,
    /// The first point at which the plug touched the wall or the socket, if any.
    pub first_contact: Option<Point3>,
}

impl SocketEpisode {
    /// The demonstration tuples `(direction, belief features)`: the unit commanded direction
    /// of each step with the features it was chosen on (steps with a zero command are left
    /// out).
    pub fn tuples(&self) -> impl Iterator<Item = (Vector3, BeliefFeatures<3>)> + '_ {
        self.commands
            .iter()
            .zip(&self.features)
            .filter_map(|(c, f)| {
                let n = c.norm();
                (n > 0.0).then(|| (c / n, *f))
            })
    }
}

/// What the actor and the critic learn from (sections 4.5.1-4.5.3), gathered from episodes:
/// for every step with a non-zero command, the sample `x = [direction (3), x_map (3), U]` of
/// the mixture policy and the transition `(b_t, r_{t+1}, b_{t+1}, terminal)` of the critic,
/// row for row. The reward is -1 per step and 0 for the step that finds the socket, which is
/// terminal (a search that ran out of steps ends on a non-terminal transition).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Experience {
    samples: Vec<f64>,
    beliefs: Vec<f64>,
    rewards: Vec<f64>,
    successors: Vec<f64>,
    terminals: Vec<bool>,
}

impl Experience {
    /// No experience yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds an episode's steps.
    pub fn add(&mut self, episode: &SocketEpisode) {
        let row = |f: &BeliefFeatures<3>| [f.map.x, f.map.y, f.map.z, f.entropy];
        for t in 0..episode.steps.min(episode.commands.len()) {
            let c = episode.commands[t];
            let n = c.norm();
            if n.is_nan() || n <= 0.0 || t + 1 >= episode.features.len() {
                continue;
            }
            let goal = t + 1 == episode.steps && episode.reached;
            let b = row(&episode.features[t]);
            self.samples.extend((c / n).iter());
            self.samples.extend(b);
            self.beliefs.extend(b);
            self.successors.extend(row(&episode.features[t + 1]));
            self.rewards.push(if goal { 0.0 } else { -1.0 });
            self.terminals.push(goal);
        }
    }

    /// The number of steps held.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether no step is held.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// The mixture policy's samples, `[direction, x_map, U]` per row (dimension 7).
    pub fn samples(&self) -> Result<Samples<'_>> {
        Samples::new(&self.samples, 7)
    }

    /// The critic's transitions over the belief features `[x_map, U]` (dimension 4).
    pub fn transitions(&self) -> Result<Transitions<'_>> {
        Transitions::new(
            4,
            &self.beliefs,
            &self.rewards,
            &self.successors,
            &self.terminals,
        )
    }

    /// The samples as `(direction, belief features)` pairs, for [`GmmPolicy::fit`](haptic_policy::control::GmmPolicy::fit).
    pub fn tuples(&self) -> Vec<(Vector3, BeliefFeatures<3>)> {
        self.samples
            .chunks_exact(7)
            .map(|r| {
                (
                    Vector3::new(r[0], r[1], r[2]),
                    BeliefFeatures {
                        map: Point3::new(r[3], r[4], r[5]),
                        entropy: r[6],
                    },
                )
            })
            .collect()
    }
}

/// The searcher of an episode: belief features, the felt reading and the current direction in,
/// a displacement out.
pub type SearchFn<'a> =
    dyn FnMut(&BeliefFeatures<3>, &Touch, &Vector3, &mut dyn Rng) -> Result<Vector3> + 'a;

/// Runs one episode of a policy (section 4.6, figure 4.5): the belief is first updated with
/// the reading at the start; each step it is compressed ([`SocketTask::compress`]), the
/// policy gives a displacement for the current direction (the unit vector of the last actual
/// displacement; zero at the start), the contact rule is applied, the plug moves through
/// [`SocketTask::slide`], and the filter is moved by the measured displacement and updated
/// with the reading. The episode stops when the plug finds the socket or after
/// [`SocketConfig::max_steps`] steps. The policy is reset first.
pub fn run_socket_episode<P: Policy<3> + ?Sized>(
    task: &SocketTask,
    start: &SocketStart,
    policy: &mut P,
    config: &SocketConfig,
    rng: &mut dyn Rng,
) -> Result<SocketEpisode> {
    policy.reset();
    run_search(
        task,
        start,
        &mut |b, _, d, r| policy.velocity(b, d, r),
        config,
        rng,
    )
}

/// The episode loop of [`run_socket_episode`] for any searcher, one that may also act on
/// the felt reading (a teacher). The noise of the measured displacements comes from a
/// generator seeded by one draw from `rng` at the start; every other draw from `rng` is the
/// searcher's. A non-finite displacement is an error.
pub fn run_search(
    task: &SocketTask,
    start: &SocketStart,
    act: &mut SearchFn<'_>,
    config: &SocketConfig,
    rng: &mut dyn Rng,
) -> Result<SocketEpisode> {
    config.validate()?;
    start.validate(task)?;
    let mut pmf = PointMassFilter::new(task.frame, task.prior(start)?, config.pmf())?;
    // The measurement noise has its own stream, so that the searcher's draws from `rng` do
    // not depend on how many steps the world has taken.
    let mut noise = ChaCha8Rng::seed_from_u64(rng.next_u64());
    let mut restarts = 0;
    let mut observe = |pmf: &mut PointMassFilter<3>, touch: Touch, moved: Option<Vector3>| {
        let step = match moved {
            Some(v) => pmf
                .predict(&v)
                .and_then(|_| pmf.update_likelihoods(task.likelihood(touch))),
            None => pmf.update_likelihoods(task.likelihood(touch)),
        };
        match step {
            Ok(()) => Ok(()),
            Err(haptic_core::Error::ZeroEvidence { .. }) => {
                // Contradicted everywhere: start again from every place the plug can be.
                restarts += 1;
                *pmf = PointMassFilter::new(task.frame, task.lost()?, config.pmf())?;
                pmf.update_likelihoods(task.likelihood(touch))?;
                Ok(())
            }
            Err(e) => Err(Error::from(e)),
        }
    };
    let mut plug = start.truth;
    let mut touch = task.feel(plug);
    observe(&mut pmf, touch, None)?;
    let cap = config.max_steps.min(4096);
    let mut ep = SocketEpisode {
        path: Vec::with_capacity(cap + 1),
        features: Vec::with_capacity(cap + 1),
        commands: Vec::with_capacity(cap),
        touches: Vec::with_capacity(cap + 1),
        distance: 0.0,
        reached: task.reached(plug),
        steps: 0,
        restarts: 0,
        first_contact: touch.contact.then_some(plug),
    };
    ep.path.push(plug);
    ep.touches.push(touch);
    ep.features.push(task.compress(&pmf));
    let mut direction = Vector3::zeros();
    while !ep.reached && ep.steps < config.max_steps {
        let f = *ep
            .features
            .last()
            .expect("one entry per step and the start");
        let mut v = act(&f, &touch, &direction, rng)?;
        crate::table::check_command(&v)?;
        let pressing = touch.contact && task.facing_face(plug);
        if pressing && config.hold_slope > 0.0 && -v.x < config.hold_slope * v.yz().norm() {
            v.x = config.press;
        }
        let next = task.slide(plug, v);
        let moved = next - plug;
        // The displacement as measured: the true one plus the noise the filter's motion
        // model assumes, `N(0, sigma0^2 + k |v|)` per axis.
        let sd = (config.sigma0 * config.sigma0 + config.k * moved.norm()).sqrt();
        let measured = moved + gaussian3(&mut noise, Vector3::repeat(sd));
        plug = next;
        touch = task.feel(plug);
        observe(&mut pmf, touch, Some(measured))?;
        if ep.first_contact.is_none() && touch.contact {
            ep.first_contact = Some(plug);
        }
        direction = if moved.norm() > 1e-9 {
            moved / moved.norm()
        } else {
            direction
        };
        ep.commands.push(v);
        ep.path.push(plug);
        ep.touches.push(touch);
        ep.features.push(task.compress(&pmf));
        ep.distance += moved.norm();
        ep.steps += 1;
        ep.reached = task.reached(plug);
    }
    ep.restarts = restarts;
    Ok(ep)
}

impl SocketTask {
    /// Whether the plug at `p` rests on a face that faces the searcher (the wall's or the
    /// socket's), the faces the contact rule presses on.
    fn facing_face(&self, p: Point3) -> bool {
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

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_policy::{Greedy, SpeedLaw};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn task() -> SocketTask {
        SocketTask::standard().unwrap()
    }

    #[test]
    fn socket_physics_slides_along_the_wall_and_stops_at_the_socket() {
        let t = task();
        // Into the wall at an angle: stops on the face and slides right by the sideways part.
        let p = t.slide(Point3::new(-0.01, 0.2, 0.1), Vector3::new(0.05, 0.03, 0.0));
        assert!((p - Point3::new(0.0, 0.23, 0.1)).norm() < 1e-12, "{p:?}");
        // Along the wall towards the socket: stopped by its left side at y = -0.04.
        let p = t.slide(Point3::new(0.0, -0.1, 0.0), Vector3::new(0.0, 0.1, 0.0));
        assert!((p - Point3::new(0.0, -0.04, 0.0)).norm() < 1e-12, "{p:?}");
        assert!(t.reached(p));
        // Head-on onto the socket's face.
        let p = t.slide(Point3::new(-0.1, 0.01, 0.01), Vector3::new(0.2, 0.0, 0.0));
        assert!((p.x + 0.025).abs() < 1e-12 && t.reached(p));
        // The room's limits stop the plug; a non-finite move leaves it.
        let p = t.slide(Point3::new(-0.5, 0.55, 0.3), Vector3::new(0.0, 0.2, 0.2));
        assert_eq!((p.y, p.z), (0.6, 0.36));
        let q = Point3::new(-0.3, 0.0, 0.0);
        assert_eq!(t.slide(q, Vector3::new(f64::NAN, 0.0, 0.0)), q);
    }

    #[test]
    fn socket_features_by_hand() {
        let t = task();
        let at = |x, y, z| t.feel(Point3::new(x, y, z));
        assert_eq!(at(-0.2, 0.0, 0.0), Touch::default());
        assert_eq!(at(-0.0005, 0.3, 0.1).code(), 1); // the wall's face, no edge
        // Within 2.5 cm of the right edge, and of the top right corner.
        assert_eq!(
            at(0.0, 0.49, 0.0),
            Touch {
                contact: true,
                right: true,
                ..Touch::default()
            }
        );
        assert_eq!(
            at(0.0, 0.49, 0.24),
            Touch {
                contact: true,
                right: true,
                up: true,
                ..Touch::default()
            }
        );
        // Beyond the wall's edge: nothing.
        assert_eq!(at(0.0, 0.52, 0.0), Touch::default());
        // Against the socket's left side: the socket is on the right.
        assert_eq!(
            at(0.0, -0.04, 0.0),
            Touch {
                contact: true,
                right: true,
                ..Touch::default()
            }
        );
        // Below the socket, against its bottom: the socket is above.
        assert_eq!(
            at(-0.01, 0.0, -0.04),
            Touch {
                contact: true,
                up: true,
                ..Touch::default()
            }
        );
        // On the socket's face at its centre: contact only; on the ring, right of the centre.
        assert_eq!(at(-0.025, 0.0, 0.0).code(), 1);
        assert_eq!(
            at(-0.025, 0.02, 0.001),
            Touch {
                contact: true,
                right: true,
                ..Touch::default()
            }
        );
        for code in 0..READINGS {
            assert_eq!(Touch::from_code(code).code(), code);
        }
    }

    #[test]
    fn socket_likelihoods_are_distributions_over_readings() {
        let t = task();
        let n = t.frame().grid().len();
        let (mut full, mut solid) = (0, 0);
        for i in 0..n {
            let sum: f64 = (0..READINGS).map(|o| t.likelihoods[o][i]).sum();
            let centre = t.frame().world_from_cell(t.frame().grid().cell_inside(i));
            // Each point's model is a distribution over the 32 readings: the sum is the share
            // of the cell's points outside the solids.
            assert!(sum <= 1.0 + 1e-12, "cell {i}: {sum}");
            if !t.free[i] {
                assert_eq!(sum, 0.0);
                solid += 1;
            } else if (sum - 1.0).abs() < 1e-12 {
                full += 1;
            }
            if t.in_solid(centre) && t.free[i] {
                assert!(sum < 1.0);
            }
        }
        assert!(
            solid > 0 && full > n / 2,
            "{solid} solid, {full} free of {n}"
        );
        // Far from everything "nothing" is likely, "contact" is not; on the wall's face the
        // converse.
        let air = t.cell_of(Point3::new(-0.3, 0.0, 0.0)).unwrap();
        let face = t.cell_of(Point3::new(-0.005, 0.3, 0.1)).unwrap();
        let (air, face) = (
            t.frame().grid().index_inside(air),
            t.frame().grid().index_inside(face),
        );
        let none = t.likelihood(Touch::default());
        let contact = t.likelihood(Touch::from_code(1));
        let e = t.epsilon();
        assert!((none[air] - (1.0 - e).powi(5)).abs() < 1e-15);
        assert!((contact[air] - e * (1.0 - e).powi(4)).abs() < 1e-15);
        assert!(contact[face] > 0.9 && none[face] < 0.05);
    }

    #[test]
    fn socket_uniform_belief_compresses_to_the_start_region_centre() {
        let t = task();
        let start = SocketStart::center(&t);
        let pmf = PointMassFilter::new(t.frame(), t.prior(&start).unwrap(), PmfConfig::default())
            .unwrap();
        let f = t.compress(&pmf);
        let centre = Point3::new(-0.45, 0.0, 0.1) - t.goal();
        assert!((f.map - Point3::from(centre)).norm() <= 0.5 * 0.02 * 3f64.sqrt() + 1e-12);
        // Uniform over the 5 x 26 x 10 cells whose centres lie in the (closed) start region,
        // of 8e-6 m³ each.
        assert!(
            (f.entropy - (1300.0 * 8e-6f64).ln()).abs() < 1e-9,
            "{}",
            f.entropy
        );
        // A set belief puts the most likely position at the believed start.
        let case = SocketStart::case1(&t);
        let pmf =
            PointMassFilter::new(t.frame(), t.prior(&case).unwrap(), PmfConfig::default()).unwrap();
        let b = case.believed.unwrap() - t.goal();
        assert!((t.compress(&pmf).map - Point3::from(b)).norm() < 0.02);
    }

    #[test]
    fn socket_episodes_are_reproducible_and_learnable() {
        let t = task();
        let config = SocketConfig {
            max_steps: 120,
            ..SocketConfig::default()
        };
        let speed = SpeedLaw::new(Point3::origin(), 0.1, 0.005, 0.02).unwrap();
        let run = |seed| {
            let mut g = Greedy::new(speed);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            run_socket_episode(&t, &SocketStart::center(&t), &mut g, &config, &mut rng).unwrap()
        };
        let (a, b, c) = (run(4), run(4), run(5));
        assert_eq!(a, b);
        assert_ne!(a.path, c.path);
        assert!(
            a.reached,
            "greedy from the centre finds the socket within 120 steps"
        );
        let walked: f64 = a.path.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        assert!((walked - a.distance).abs() < 1e-12);
        let mut x = Experience::new();
        x.add(&a);
        let (s, tr) = (x.samples().unwrap(), x.transitions().unwrap());
        assert_eq!(s.len(), tr.len());
        for i in 0..tr.len() {
            assert_eq!(&s.row(i)[3..], &tr.beliefs()[4 * i..4 * i + 4]);
            let d = &s.row(i)[..3];
            assert!((d.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
        }
        let rewards = tr.rewards();
        assert_eq!(*rewards.last().unwrap(), 0.0);
        assert!(rewards[..rewards.len() - 1].iter().all(|&r| r == -1.0));
        assert_eq!(tr.terminals().iter().filter(|&&t| t).count(), 1);
    }

    #[test]
    fn socket_task_validates() {
        let g = SocketGeometry::standard_with_socket_at(0.0, 0.0);
        assert!(SocketTask::new(g, 0.0).is_err());
        assert!(SocketTask::new(g, 0.5).is_err());
        assert!(SocketTask::new(SocketGeometry { cell: 0.03, ..g }, 0.02).is_err());
        assert!(
            SocketTask::new(
                SocketGeometry {
                    ring_radius: 0.05,
                    ..g
                },
                0.02
            )
            .is_err()
        );
        assert!(task().with_socket_at(0.48, 0.0).is_err()); // off the wall's face
        assert!(task().with_socket_at(0.35, 0.15).is_ok());
        let bad = SocketStart {
            truth: Point3::new(0.0, 0.0, 0.0),
            believed: None,
        };
        let mut g = Greedy::new(SpeedLaw::new(Point3::origin(), 0.1, 0.005, 0.02).unwrap());
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let r = run_socket_episode(&task(), &bad, &mut g, &SocketConfig::default(), &mut rng);
        assert!(r.is_err());
        let zero = SocketConfig {
            max_steps: 0,
            ..SocketConfig::default()
        };
        assert!(zero.validate().is_err());
    }
}
