//! The dual proposal of a disc robot's bumper in a [`WorldMap`]: SE(2) poses drawn on the
//! contact manifold, the poses at which a side that reads a touch truly touches a wall or a
//! box face.
//!
//! ## The contact band of a face
//! Take a face (a room wall, or a side of a box) with its line at `n = a` on its normal axis,
//! the free side towards `+n` (the other cases are mirror images), and a bumper side of a
//! robot of radius `r` whose probe reaches `R = r + reach` from the centre. In the face's
//! coordinates a pose is `(t, s, phi)`: `t` the centre's coordinate along the face, `s` its
//! distance from the face's line, `phi` the angle between the side's direction and the
//! inward normal. The side's probe reaches the line when `s <= R cos phi`, and meets it at
//! `h = t + s tan phi` along the face. The component of the proposal for (face, side) is the
//! uniform distribution on the set
//!
//! `S = { r <= s <= R cos phi,  t in T,  h in [t0, t1] }`,
//!
//! where `[t0, t1]` is the face's extent (unbounded for a room wall: a probe whose end
//! leaves the room touches, wherever it crosses the wall's line) and `T` the positions along
//! the face at which the disc fits: the room's wall shrunk by `r`, minus the span of every
//! other box grown by `r` on each side that overlaps the band (a conservative cut: a few free
//! poses beside another box's rounded corner are left out). Every pose of `S` is free and has
//! the side touching the face, so every draw is possible under the bumper model.
//!
//! The map `(t, s, phi) -> (x, y, heading)` is a reflection of the axes and a shift of the
//! angle, of Jacobian 1, so `S`'s density on `(x, y, heading)` (Lebesgue, heading in
//! radians) is `1 / |S|` on `S`. Its measure is a closed form: with `u = s tan phi` (for a
//! fixed `s`, `dphi = s / (s^2 + u^2) du`, `u^2 + s^2 <= R^2`) and the order of integration
//! swapped,
//!
//! `|S| = integral over |u| <= w of g(u) K(u) du`,  `K(u) = ln(R / sqrt(r^2 + u^2))`,
//!
//! with `w = sqrt(R^2 - r^2)` and `g(u) = |T ∩ [t0 - u, t1 - u]|` piecewise linear in `u`; on
//! each linear piece `K` and `u K` have elementary antiderivatives (logarithms and an arc
//! tangent). For a room wall, `|S| = 2 |T| (w - r acos(r / R))`.
//!
//! ## The mixture
//! The proposal mixes the components of every face and every side that reads a touch, each
//! with weight `|S_k| / sum_j |S_j|`: the draws are uniform by measure on the union, and the
//! density at a pose is `n(pose) / sum_j |S_j|`, `n` the number of components whose set
//! holds it. A draw picks a component by measure, then `(s, phi)` uniformly in the region
//! `r <= s <= R cos phi` (by rejection from its bounding rectangle), `t` uniformly on `T`,
//! and keeps the draw if `h` lies on the face (by rejection: the accepted draws are uniform on
//! `S`).
//!
//! The manifold of a whole room is mostly far from where the robot can be; a window of
//! positions ([`BumperProposal::with_window`], the box of the predicted particles, say) keeps
//! the faces whose band meets it and cuts each `T` to it, and the density stays uniform on
//! what is left.

use haptic_core::world_map::{Bumper, Side, WorldMap};
use haptic_core::{Error, Isometry2, Point2, Result, Vector2, wrap_angle};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI};

use super::DualProposal;

/// Rejection tries per draw before giving up: `(s, phi)` falls in its region with
/// probability between `2 / pi` and `2 / 3`, and the probe meets the face for most of `T` on a
/// face longer than the band is wide, so giving up is vanishingly rare there.
const TRIES: usize = 1024;

/// A face an obstacle presents to the robot, in its own coordinates.
#[derive(Clone, Debug, PartialEq)]
struct Face {
    /// The axis of the face's normal (0: the face is the line `x = at`).
    axis: usize,
    /// The coordinate of the face's line on that axis.
    at: f64,
    /// `+1` when the free side lies towards `+axis`, `-1` otherwise.
    sign: f64,
    /// The face's extent along the other axis: where a probe must meet the line.
    extent: (f64, f64),
    /// Where the disc's centre may be along the face: sorted, disjoint closed intervals.
    free: Vec<(f64, f64)>,
}

/// A component of the mixture: a face and a side that reads a touch, and `|S|`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Component {
    face: usize,
    side: Side,
    measure: f64,
}

/// A bumper reading of a disc robot in a known room, as a measurement model that also draws
/// the poses consistent with it (see the module docs for the density).
#[derive(Clone, Debug)]
pub struct BumperProposal<'a> {
    world: &'a WorldMap<2>,
    radius: f64,
    bumper: Bumper,
    sides: [Option<bool>; 4],
    touch_prior: f64,
    faces: Vec<Face>,
    components: Vec<Component>,
    total: f64,
}

/// The unit direction of a side in the robot's frame (exact for the four sides).
fn side_direction(side: Side) -> Vector2 {
    match side {
        Side::Front => Vector2::new(1.0, 0.0),
        Side::Left => Vector2::new(0.0, 1.0),
        Side::Back => Vector2::new(-1.0, 0.0),
        Side::Right => Vector2::new(0.0, -1.0),
    }
}

/// `a ln b`, `0` where `a` is `0` (the limit of the antiderivatives at `r = u = 0`).
fn xln(a: f64, b: f64) -> f64 {
    if a == 0.0 { 0.0 } else { a * b.ln() }
}

/// Antiderivatives of `K(u) = ln R - ln(r^2 + u^2) / 2` and of `u K(u)`.
fn antiderivatives(u: f64, r: f64, big_r: f64) -> (f64, f64) {
    let v = r * r + u * u;
    let arc = if r == 0.0 { 0.0 } else { r * (u / r).atan() };
    let p0 = u * big_r.ln() - 0.5 * (xln(u, v) - 2.0 * u + 2.0 * arc);
    let p1 = 0.5 * u * u * big_r.ln() - 0.5 * (0.5 * xln(v, v) - 0.5 * u * u);
    (p0, p1)
}

/// `g(u) = |T ∩ [t0 - u, t1 - u]|`.
fn overlap(free: &[(f64, f64)], (t0, t1): (f64, f64), u: f64) -> f64 {
    free.iter()
        .map(|&(a, b)| (b.min(t1 - u) - a.max(t0 - u)).max(0.0))
        .sum()
}

/// `|S|` for a face's free intervals and extent (module docs): the integral of the
/// piecewise-linear `g` against `K`, exact on each piece.
fn band_measure(free: &[(f64, f64)], extent: (f64, f64), r: f64, big_r: f64) -> f64 {
    let w = ((big_r - r) * (big_r + r)).max(0.0).sqrt();
    if w <= 0.0 || free.is_empty() {
        return 0.0;
    }
    let mut knots = vec![-w, w];
    for &(a, b) in free {
        for k in [extent.1 - b, extent.0 - a, extent.1 - a, extent.0 - b] {
            if k.is_finite() && -w < k && k < w {
                knots.push(k);
            }
        }
    }
    knots.sort_by(f64::total_cmp);
    knots.dedup();
    let mut total = 0.0;
    for pair in knots.windows(2) {
        let (ua, ub) = (pair[0], pair[1]);
        let (ga, gb) = (overlap(free, extent, ua), overlap(free, extent, ub));
        let slope = (gb - ga) / (ub - ua);
        let (a0, a1) = antiderivatives(ua, r, big_r);
        let (b0, b1) = antiderivatives(ub, r, big_r);
        total += (ga - slope * ua) * (b0 - a0) + slope * (b1 - a1);
    }
    total.max(0.0)
}

/// `intervals` minus the open interval `(lo, hi)`.
fn cut(intervals: Vec<(f64, f64)>, lo: f64, hi: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(intervals.len() + 1);
    for (a, b) in intervals {
        if hi <= a || b <= lo {
            out.push((a, b));
            continue;
        }
        if a <= lo {
            out.push((a, lo));
        }
        if hi <= b {
            out.push((hi, b));
        }
    }
    out.retain(|(a, b)| a < b);
    out
}

impl<'a> BumperProposal<'a> {
    /// The reading `sides` (in [`Side::ALL`] order, `None` for a side not read) of `bumper`
    /// on a disc robot of `radius` in `world`. The touch prior of each side is one half
    /// ([`BumperProposal::with_touch_prior`]). Errors: a radius that is negative or not
    /// finite.
    pub fn new(
        world: &'a WorldMap<2>,
        radius: f64,
        bumper: Bumper,
        sides: [Option<bool>; 4],
    ) -> Result<Self> {
        if !(radius.is_finite() && radius >= 0.0) {
            return Err(Error::InvalidParameter {
                name: "radius",
                reason: format!("must be finite and non-negative, got {radius}"),
            });
        }
        let mut q = BumperProposal {
            world,
            radius,
            bumper,
            sides,
            touch_prior: 0.5,
            faces: Vec::new(),
            components: Vec::new(),
            total: 0.0,
        };
        q.build(None);
        Ok(q)
    }

    /// The faces and the components, the centres kept in `window` if given.
    fn build(&mut self, window: Option<(Point2, Point2)>) {
        let (radius, big_r) = (self.radius, self.radius + self.bumper.reach());
        self.faces = faces(self.world, radius, big_r, window);
        self.components.clear();
        for (i, f) in self.faces.iter().enumerate() {
            let measure = band_measure(&f.free, f.extent, radius, big_r);
            if measure > 0.0 && measure.is_finite() {
                for (k, side) in Side::ALL.into_iter().enumerate() {
                    if self.sides[k] == Some(true) {
                        self.components.push(Component {
                            face: i,
                            side,
                            measure,
                        });
                    }
                }
            }
        }
        self.total = self.components.iter().map(|c| c.measure).sum();
    }

    /// The same reading drawing only near a window of positions `[lo, hi]` (where the
    /// predicted particles are, say): the bands of the faces whose band meets the window
    /// across, with the centres along each face kept inside the window (the centres of the
    /// draws may lie up to `reach` outside it across a face). The density stays exact: uniform
    /// on the smaller manifold. Errors: a window that is not an ordered finite box.
    pub fn with_window(mut self, lo: Point2, hi: Point2) -> Result<Self> {
        let ordered = (0..2).all(|k| lo[k].is_finite() && hi[k].is_finite() && lo[k] <= hi[k]);
        if !ordered {
            return Err(Error::InvalidParameter {
                name: "window",
                reason: format!("{lo:?} .. {hi:?} is not an ordered finite box"),
            });
        }
        self.build(Some((lo, hi)));
        Ok(self)
    }

    /// The same reading with the prior probability `p` (in `[0, 1]`) that a side touches
    /// before it is read, used by [`DualProposal::contact_probability`].
    pub fn with_touch_prior(self, p: f64) -> Result<Self> {
        if !(0.0..=1.0).contains(&p) {
            return Err(Error::InvalidProbability {
                name: "touch_prior",
                value: p,
            });
        }
        Ok(BumperProposal {
            touch_prior: p,
            ..self
        })
    }

    /// The measure of the contact manifold drawn from, `sum_k |S_k|` over the components (in
    /// square metres times radians; a set held by two components counts twice).
    pub fn contact_measure(&self) -> f64 {
        self.total
    }

    /// `ln(n / sum_k |S_k|)`.
    fn log_density_of(&self, n: usize) -> f64 {
        if n == 0 || self.total <= 0.0 {
            f64::NEG_INFINITY
        } else {
            (n as f64).ln() - self.total.ln()
        }
    }

    /// A pose in the face's coordinates for `side`: `(s, cos phi, t, h)`.
    fn local(&self, face: &Face, side: Side, pose: &Isometry2) -> (f64, f64, f64, f64) {
        let (k, c) = (face.axis, pose.translation.vector);
        let u = pose.rotation * side_direction(side);
        let s = face.sign * (c[k] - face.at);
        let cos = -face.sign * u[k];
        let t = c[1 - k];
        (s, cos, t, t + s / cos * u[1 - k])
    }

    /// Whether component `k`'s set holds `pose`.
    fn holds(&self, k: usize, pose: &Isometry2) -> bool {
        let c = self.components[k];
        let face = &self.faces[c.face];
        let (s, cos, t, h) = self.local(face, c.side, pose);
        let big_r = self.radius + self.bumper.reach();
        cos > 0.0
            && self.radius <= s
            && s <= big_r * cos
            && face.free.iter().any(|&(a, b)| a <= t && t <= b)
            && face.extent.0 <= h
            && h <= face.extent.1
    }

    /// A draw from component `k` (uniform on its set), `None` after [`TRIES`] rejections.
    fn draw(&self, k: usize, rng: &mut ChaCha8Rng) -> Option<Isometry2> {
        let c = self.components[k];
        let face = &self.faces[c.face];
        let (r, big_r) = (self.radius, self.radius + self.bumper.reach());
        let phi0 = (r / big_r).acos();
        let length: f64 = face.free.iter().map(|(a, b)| b - a).sum();
        for _ in 0..TRIES {
            let s = r + (big_r - r) * rng.random::<f64>();
            let phi = phi0 * (2.0 * rng.random::<f64>() - 1.0);
            if s > big_r * phi.cos() {
                continue;
            }
            let mut along = length * rng.random::<f64>();
            let mut t = face.free[face.free.len() - 1].1;
            for &(a, b) in &face.free {
                if along <= b - a {
                    t = (a + along).min(b);
                    break;
                }
                along -= b - a;
            }
            let pose = pose_on(face, c.side, s, phi, t);
            let (_, _, _, h) = self.local(face, c.side, &pose);
            if face.extent.0 <= h && h <= face.extent.1 {
                return Some(pose);
            }
        }
        None
    }
}

/// The pose at `(t, s, phi)` in a face's coordinates for `side`.
fn pose_on(face: &Face, side: Side, s: f64, phi: f64, t: f64) -> Isometry2 {
    // The inward normal's angle.
    let inward = match (face.axis, face.sign > 0.0) {
        (0, true) => PI,
        (0, false) => 0.0,
        (_, true) => -FRAC_PI_2,
        (_, false) => FRAC_PI_2,
    };
    let mut at = Vector2::zeros();
    at[face.axis] = face.at + face.sign * s;
    at[1 - face.axis] = t;
    Isometry2::new(at, wrap_angle(inward + phi - side.angle()))
}

/// A face before its band is cut: axis, line, free side, extent, and its own box.
type Candidate = (usize, f64, f64, (f64, f64), Option<usize>);

/// The faces of the room's walls and of the boxes, with where the disc's centre may be along
/// each (module docs).
fn faces(world: &WorldMap<2>, r: f64, big_r: f64, window: Option<(Point2, Point2)>) -> Vec<Face> {
    let w = ((big_r - r) * (big_r + r)).max(0.0).sqrt();
    let (lo, hi) = (world.room().min(), world.room().max());
    let mut out = Vec::new();
    let mut candidates: Vec<Candidate> = Vec::new();
    for k in 0..2 {
        let all = (f64::NEG_INFINITY, f64::INFINITY);
        candidates.push((k, lo[k], 1.0, all, None));
        candidates.push((k, hi[k], -1.0, all, None));
    }
    for (j, b) in world.boxes().iter().enumerate() {
        for k in 0..2 {
            let extent = (b.min()[1 - k], b.max()[1 - k]);
            candidates.push((k, b.min()[k], -1.0, extent, Some(j)));
            candidates.push((k, b.max()[k], 1.0, extent, Some(j)));
        }
    }
    for (k, at, sign, extent, own) in candidates {
        let t = 1 - k;
        let (n0, n1) = {
            let (a, b) = (at + sign * r, at + sign * big_r);
            (a.min(b), a.max(b))
        };
        // The whole band must lie in the room shrunk by the radius.
        if !(lo[k] + r <= n0 && n1 <= hi[k] - r) {
            continue;
        }
        let (mut a, mut b) = (lo[t] + r, hi[t] - r);
        if let Some((wl, wh)) = window {
            if n1 < wl[k] || wh[k] < n0 {
                continue;
            }
            (a, b) = (a.max(wl[t]), b.min(wh[t]));
        }
        if own.is_some() {
            (a, b) = (a.max(extent.0 - w), b.min(extent.1 + w));
        }
        let mut free = if a <= b { vec![(a, b)] } else { Vec::new() };
        for (j, other) in world.boxes().iter().enumerate() {
            let (e0, e1) = (
                other.min() - Vector2::repeat(r),
                other.max() + Vector2::repeat(r),
            );
            if Some(j) != own && e0[k] < n1 && n0 < e1[k] {
                free = cut(free, e0[t], e1[t]);
            }
        }
        if !free.is_empty() {
            out.push(Face {
                axis: k,
                at,
                sign,
                extent,
                free,
            });
        }
    }
    out
}

impl DualProposal<Isometry2> for BumperProposal<'_> {
    /// [`WorldMap::pose_bumper_log_likelihood`] of the reading.
    fn log_likelihood(&self, state: &Isometry2) -> f64 {
        self.world
            .pose_bumper_log_likelihood(self.radius, self.bumper, self.sides)(state)
    }

    /// `ln q(pose | z)` at any pose: `ln(n(pose) / sum_k |S_k|)`, `-inf` off the manifold or
    /// when the reading leaves nothing to draw from.
    fn log_density(&self, pose: &Isometry2) -> f64 {
        let n = (0..self.components.len())
            .filter(|&k| self.holds(k, pose))
            .count();
        self.log_density_of(n)
    }

    /// The probability that some side reading a touch truly touches, each side independently
    /// touching with the prior `pi` ([`BumperProposal::with_touch_prior`]):
    /// `1 - prod over the sides reading a touch of (1 - rho)`, with
    /// `rho = pi p_detect / (pi p_detect + (1 - pi) p_false)` (`0` when both terms are `0`).
    /// It is `1` when a side reads a touch and `p_false = 0` (and `pi > 0`), and `0` when no
    /// side reads one or the map leaves no contact band to draw from.
    fn contact_probability(&self) -> f64 {
        if self.components.is_empty() {
            return 0.0;
        }
        let (pi, b) = (self.touch_prior, self.bumper);
        let (p_detect, p_false) = (
            b.log_likelihood(true, true).exp(),
            b.log_likelihood(true, false).exp(),
        );
        let mut none = 1.0;
        for r in self.sides {
            if r == Some(true) {
                let (yes, no) = (pi * p_detect, (1.0 - pi) * p_false);
                let rho = if yes + no > 0.0 {
                    yes / (yes + no)
                } else {
                    0.0
                };
                none *= 1.0 - rho;
            }
        }
        (1.0 - none).clamp(0.0, 1.0)
    }

    /// A pose on the contact manifold: a component by measure (by `u`), then uniform on its
    /// set; `ln q` as [`BumperProposal::log_density`]. `None` when no side reads a touch or no
    /// face has a band the disc fits in.
    fn sample(&self, u: f64, rng: &mut ChaCha8Rng) -> Option<(Isometry2, f64)> {
        if self.components.is_empty() || self.total <= 0.0 {
            return None;
        }
        let mut u = self.total * u;
        let mut k = self.components.len() - 1;
        for (i, c) in self.components.iter().enumerate() {
            if u < c.measure {
                k = i;
                break;
            }
            u -= c.measure;
        }
        let pose = self.draw(k, rng)?;
        // The draw's own component holds it; the others are counted by their sets.
        let n = 1
            + (0..self.components.len())
                .filter(|&j| j != k && self.holds(j, &pose))
                .count();
        Some((pose, self.log_density_of(n)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::sensing::AxisBox;
    use rand::SeedableRng;

    /// The centre of a pose.
    fn centre(p: &Isometry2) -> Point2 {
        Point2::from(p.translation.vector)
    }

    fn world() -> WorldMap<2> {
        let room = AxisBox::new(Point2::new(0.0, 0.0), Point2::new(4.0, 3.0)).unwrap();
        let boxes = vec![
            AxisBox::new(Point2::new(1.5, 1.0), Point2::new(2.5, 2.0)).unwrap(),
            AxisBox::new(Point2::new(3.2, 0.0), Point2::new(4.0, 0.6)).unwrap(),
        ];
        WorldMap::new(room, boxes).unwrap()
    }

    #[test]
    fn a_room_wall_band_has_the_closed_form_measure() {
        let room = AxisBox::new(Point2::new(0.0, 0.0), Point2::new(4.0, 3.0)).unwrap();
        let w = WorldMap::new(room, vec![]).unwrap();
        let (r, reach) = (0.2, 0.05);
        let b = Bumper::new(reach, 0.9, 0.1).unwrap();
        let q = BumperProposal::new(&w, r, b, [Some(true), None, None, None]).unwrap();
        let big_r = r + reach;
        let ww = (big_r * big_r - r * r).sqrt();
        let per_length = 2.0 * (ww - r * (r / big_r).acos());
        // Walls of 4 m and 3 m, each shrunk by the radius at both ends.
        let want = per_length * 2.0 * ((4.0 - 2.0 * r) + (3.0 - 2.0 * r));
        assert!(
            (q.contact_measure() - want).abs() < 1e-12 * want,
            "{} {want}",
            q.contact_measure()
        );
    }

    /// The density integrates to one: the mean of `q` at poses uniform on a box of (x, y,
    /// heading) holding the manifold, times the box's volume.
    #[test]
    fn the_density_integrates_to_one_and_draws_are_possible() {
        let w = world();
        let (r, b) = (0.2, Bumper::new(0.05, 0.9, 0.1).unwrap());
        let q = BumperProposal::new(&w, r, b, [Some(true), None, None, Some(true)]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = 2_000_000;
        let mut sum = 0.0;
        for _ in 0..n {
            let p = Isometry2::new(
                Vector2::new(4.0 * rng.random::<f64>(), 3.0 * rng.random::<f64>()),
                PI * (2.0 * rng.random::<f64>() - 1.0),
            );
            sum += q.log_density(&p).exp();
        }
        let integral = sum / n as f64 * 4.0 * 3.0 * 2.0 * PI;
        println!("integral of q: {integral}");
        assert!((integral - 1.0).abs() < 0.03, "{integral}");
        let log_l = w.pose_bumper_log_likelihood(r, b, [Some(true), None, None, Some(true)]);
        let mut own = 0;
        for _ in 0..20_000 {
            let (p, lq) = q.sample(rng.random(), &mut rng).unwrap();
            assert!(log_l(&p) > f64::NEG_INFINITY, "{p:?}");
            assert!(w.is_free_disc(centre(&p), r - 1e-9));
            let felt = w.pose_bumper_expected(&p, r, b.reach());
            assert!(felt[0] || felt[3], "{p:?} {felt:?}");
            assert!(lq.is_finite());
            own += usize::from((lq - q.log_density(&p)).abs() < 1e-12);
        }
        // The recomputed density agrees but for draws on a set's boundary.
        assert!(own > 19_900, "{own}");
    }

    /// `E_q[f / q] = integral of f` over the support: the draws and the density agree (here
    /// `f` is the indicator of the left half of the room, against the uniform estimate).
    #[test]
    fn draws_follow_the_density() {
        let w = world();
        let (r, b) = (0.2, Bumper::new(0.08, 0.9, 0.1).unwrap());
        let q = BumperProposal::new(&w, r, b, [None, Some(true), None, None]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let n = 200_000;
        let left = |p: &Isometry2| p.translation.x < 1.7 && p.translation.y < 1.2;
        let mut by_draws = 0.0;
        for _ in 0..n {
            let (p, lq) = q.sample(rng.random(), &mut rng).unwrap();
            if left(&p) {
                by_draws += (-lq).exp();
            }
        }
        by_draws /= n as f64;
        let m = 2_000_000;
        let mut hits = 0.0;
        for _ in 0..m {
            let p = Isometry2::new(
                Vector2::new(1.7 * rng.random::<f64>(), 1.2 * rng.random::<f64>()),
                PI * (2.0 * rng.random::<f64>() - 1.0),
            );
            if q.log_density(&p) > f64::NEG_INFINITY {
                hits += 1.0;
            }
        }
        let by_volume = hits / m as f64 * 1.7 * 1.2 * 2.0 * PI;
        println!("support measure: {by_draws} by draws, {by_volume} by volume");
        assert!(
            (by_draws / by_volume - 1.0).abs() < 0.03,
            "{by_draws} {by_volume}"
        );
    }

    /// Each component's closed-form measure against the volume of its set, by uniform points
    /// in `(t, s, phi)` around it (the map to `(x, y, heading)` has Jacobian 1).
    #[test]
    fn each_band_measure_is_the_volume_of_its_set() {
        let w = world();
        let (r, b) = (0.2, Bumper::new(0.07, 0.9, 0.1).unwrap());
        let q = BumperProposal::new(&w, r, b, [Some(true), None, None, None]).unwrap();
        assert_eq!(q.components.len(), q.faces.len());
        // The room's 4 walls and the 8 faces of the boxes but box 2's right and bottom ones,
        // outside the room.
        assert_eq!(q.faces.len(), 10);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let big_r = r + b.reach();
        let phi0 = (r / big_r).acos();
        for (k, c) in q.components.iter().enumerate() {
            let face = &q.faces[c.face];
            let (t0, t1) = (face.free[0].0, face.free[face.free.len() - 1].1);
            let n = 400_000;
            let mut hits = 0usize;
            for _ in 0..n {
                let t = t0 + (t1 - t0) * rng.random::<f64>();
                let s = r + (big_r - r) * rng.random::<f64>();
                let phi = phi0 * (2.0 * rng.random::<f64>() - 1.0);
                hits += usize::from(q.holds(k, &pose_on(face, c.side, s, phi, t)));
            }
            let volume = hits as f64 / n as f64 * (t1 - t0) * (big_r - r) * 2.0 * phi0;
            let err = volume / c.measure - 1.0;
            println!(
                "face {:?}: |S| {} closed form, {volume} by volume",
                face.free, c.measure
            );
            assert!(err.abs() < 0.01, "{face:?}: {} vs {volume}", c.measure);
        }
    }

    /// A window keeps the draws near it, and the density still integrates to one.
    #[test]
    fn windows_keep_the_draws_near_them() {
        let w = world();
        let (r, b) = (0.2, Bumper::new(0.05, 0.9, 0.1).unwrap());
        let (lo, hi) = (Point2::new(0.1, 0.1), Point2::new(1.6, 1.2));
        let q = BumperProposal::new(&w, r, b, [Some(true), None, Some(true), None])
            .unwrap()
            .with_window(lo, hi)
            .unwrap();
        let all = BumperProposal::new(&w, r, b, [Some(true), None, Some(true), None]).unwrap();
        assert!(q.contact_measure() < 0.5 * all.contact_measure());
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let reach = b.reach();
        for _ in 0..20_000 {
            let (p, lq) = q.sample(rng.random(), &mut rng).unwrap();
            let c = centre(&p);
            assert!(
                (0..2).all(|k| lo[k] - reach <= c[k] && c[k] <= hi[k] + reach),
                "{c:?}"
            );
            assert!(lq.is_finite() && w.is_free_disc(c, r - 1e-9));
        }
        let n = 1_000_000;
        let (a, z) = (Point2::new(0.0, 0.0), Point2::new(1.7, 1.3));
        let mut sum = 0.0;
        for _ in 0..n {
            let p = Isometry2::new(
                Vector2::new(
                    a.x + (z.x - a.x) * rng.random::<f64>(),
                    a.y + (z.y - a.y) * rng.random::<f64>(),
                ),
                PI * (2.0 * rng.random::<f64>() - 1.0),
            );
            sum += q.log_density(&p).exp();
        }
        let integral = sum / n as f64 * (z.x - a.x) * (z.y - a.y) * 2.0 * PI;
        println!("integral of q in a window: {integral}");
        assert!((integral - 1.0).abs() < 0.03, "{integral}");
        let bad = BumperProposal::new(&w, r, b, [Some(true); 4]).unwrap();
        assert!(bad.with_window(hi, lo).is_err());
    }

    #[test]
    fn contact_probabilities_and_empty_readings() {
        let w = world();
        let exact = Bumper::new(0.05, 0.9, 0.0).unwrap();
        let q = BumperProposal::new(&w, 0.2, exact, [Some(true), Some(false), None, None]).unwrap();
        assert_eq!(q.contact_probability(), 1.0);
        let noisy = Bumper::new(0.05, 0.9, 0.1).unwrap();
        let q = BumperProposal::new(&w, 0.2, noisy, [Some(true), None, Some(true), None]).unwrap();
        // rho = 0.9 / (0.9 + 0.1) per side: 1 - 0.1^2.
        assert!((q.contact_probability() - 0.99).abs() < 1e-12);
        let q = q.with_touch_prior(0.2).unwrap();
        let rho = 0.2 * 0.9 / (0.2 * 0.9 + 0.8 * 0.1);
        assert!((q.contact_probability() - (1.0 - (1.0 - rho) * (1.0 - rho))).abs() < 1e-12);
        let none = BumperProposal::new(&w, 0.2, noisy, [Some(false); 4]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert_eq!(none.contact_probability(), 0.0);
        assert!(none.sample(rng.random(), &mut rng).is_none());
        // No reach: the manifold has no volume to draw from.
        let flat = Bumper::new(0.0, 0.9, 0.1).unwrap();
        let q = BumperProposal::new(&w, 0.2, flat, [Some(true); 4]).unwrap();
        assert!(q.sample(rng.random(), &mut rng).is_none() && q.contact_probability() == 0.0);
        assert!(BumperProposal::new(&w, -1.0, noisy, [None; 4]).is_err());
        assert!(BumperProposal::new(&w, f64::NAN, noisy, [None; 4]).is_err());
        assert!(q.with_touch_prior(1.5).is_err());
    }
}
