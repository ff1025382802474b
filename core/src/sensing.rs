//! Sensing models of a known world made of axis-aligned boxes, in any dimension `D` (2 and 3
//! in the thesis), usable by every backend through [`LogLikelihood`] on world points (grid
//! backends evaluate them at cell centres).
//!
//! - [`FeatureSensor`]: the thesis's feature sensing (section 3.4, eq. 3.3). Each feature type
//!   (corner, edge, surface) is sensed with probability `p_f = exp(-(beta * dist)^2)`, `dist`
//!   the distance from the agent to the nearest feature of that type; air (no contact) is
//!   `p_a = 1 - max(p_c, p_e, p_s)`. The likelihood of a measured vector `y` at a point is
//!   `1 - JSD(y || y_hat)`, `y_hat` the vector expected there, with both vectors normalised to
//!   distributions and the Jensen-Shannon divergence in bits, so the likelihood lies in [0, 1].
//! - [`FeatureField`]: the vectors a [`FeatureSensor`] expects at every cell centre of a grid,
//!   computed once, so that a reading's likelihood over the grid costs one divergence per
//!   distinct expected vector and one look-up per cell (the same values, bit for bit, as
//!   [`FeatureReading`] at each cell centre; at 50³ cells of 1 cm around a table, 0.15 ms
//!   instead of 16-21 ms).
//! - Binary contact with detection and false-alarm probabilities is
//!   [`crate::ContactSensor`] on grids, and a bumper that feels which sides touch the room or a
//!   box is [`crate::world_map::Bumper`] on continuous states.
//! - [`RangeLikelihood`] (module [`range`]): the beam model of a range sensor (a Gaussian around
//!   the expected range, a uniform outlier floor, a censored Gaussian for max-range readings),
//!   with [`ln_normal_cdf`], the log of the normal CDF accurate far in the tails.
//!
//! ## Features of a box
//! A box's features are the sets of its points where at least `k` coordinates sit on the box's
//! boundary (its `k`-skeleton, [`AxisBox::skeleton_distance`]): the corners are `k = D`, the
//! edges `k = D - 1` and the surface `k = D - 2`. In 3D a table is a solid: its surface is its
//! six faces (`k = 1`), its edges the twelve edges (`k = 2`) and its corners the eight corners.
//! In 2D a table is seen from above: its surface is the table top itself (`k = 0`, the whole
//! closed box), its edges the boundary and its corners the four corners.
//!
//! ```
//! use haptic_core::sensing::{AxisBox, BoxWorld, FeatureSensor};
//! use haptic_core::{LogLikelihood, Point2};
//!
//! // A 1 m x 0.5 m table; the agent feels a corner.
//! let world = BoxWorld::new(vec![AxisBox::new(Point2::new(0.0, 0.0), Point2::new(1.0, 0.5))?]);
//! let sensor = FeatureSensor::new(world, 100.0)?;
//! let at_corner = sensor.expected(Point2::new(1.0, 0.5));
//! let reading = sensor.reading(at_corner);
//! assert_eq!(reading.likelihood(Point2::new(1.0, 0.5)), 1.0); // JSD of a vector with itself is 0
//! assert!(reading.log_likelihood(&Point2::new(0.5, 2.0)) < reading.log_likelihood(&Point2::new(1.0, 0.5)));
//! # Ok::<(), haptic_core::Error>(())
//! ```
//!
//! The same in 3D: a table top 1 m x 0.5 m at height 0.7 m, felt at its corner, its edge, its
//! top surface and in the air.
//!
//! ```
//! use haptic_core::sensing::{AxisBox, BoxWorld, FeatureSensor};
//! use haptic_core::Point3;
//!
//! let table = AxisBox::new(Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.5, 0.7))?;
//! let sensor = FeatureSensor::new(BoxWorld::new(vec![table]), 300.0)?;
//! assert_eq!(sensor.expected(Point3::new(1.0, 0.5, 0.7)), [1.0, 1.0, 1.0, 0.0]); // corner
//! assert_eq!(sensor.expected(Point3::new(0.5, 0.5, 0.7)), [0.0, 1.0, 1.0, 0.0]); // edge
//! assert_eq!(sensor.expected(Point3::new(0.5, 0.25, 0.7)), [0.0, 0.0, 1.0, 0.0]); // surface
//! assert_eq!(sensor.expected(Point3::new(0.5, 0.25, 1.0)), [0.0, 0.0, 0.0, 1.0]); // air
//! # Ok::<(), haptic_core::Error>(())
//! ```

pub mod range;

pub use crate::field::FeatureField;
pub use range::{RangeLikelihood, ln_normal_cdf};

use crate::error::{Error, Result};
use crate::geometry::{Point, Vector};
use crate::traits::LogLikelihood;

/// An axis-aligned box `[min[0], max[0]] x ... x [min[D-1], max[D-1]]` (a table, a wall, a
/// socket plate).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisBox<const D: usize = 2> {
    min: Point<D>,
    max: Point<D>,
}

impl<const D: usize> AxisBox<D> {
    /// A box with finite corners, `min <= max` on every axis.
    pub fn new(min: Point<D>, max: Point<D>) -> Result<Self> {
        let finite = min.iter().chain(max.iter()).all(|v| v.is_finite());
        if !finite || (0..D).any(|k| min[k] > max[k]) {
            return Err(Error::InvalidParameter {
                name: "box",
                reason: format!(
                    "corners {:?}, {:?} are not an ordered finite box",
                    min.coords.as_slice(),
                    max.coords.as_slice()
                ),
            });
        }
        Ok(AxisBox { min, max })
    }

    /// The corner with the smallest coordinates.
    pub fn min(&self) -> Point<D> {
        self.min
    }

    /// The corner with the largest coordinates.
    pub fn max(&self) -> Point<D> {
        self.max
    }

    /// The `2^D` corners; bit `k` of a corner's index says it takes `max[k]` (else `min[k]`) on
    /// axis `k`, so index 0 is [`AxisBox::min`] and the last one is [`AxisBox::max`].
    pub fn corners(&self) -> Vec<Point<D>> {
        (0..1usize << D)
            .map(|bits| {
                Point::<D>::from(Vector::<D>::from_fn(|k, _| {
                    if bits >> k & 1 == 1 {
                        self.max[k]
                    } else {
                        self.min[k]
                    }
                }))
            })
            .collect()
    }

    /// Whether a point lies in the closed box.
    pub fn contains(&self, p: Point<D>) -> bool {
        (0..D).all(|k| (self.min[k]..=self.max[k]).contains(&p[k]))
    }

    /// Whether `inner` lies inside this closed box (its faces may touch this box's).
    pub fn contains_box(&self, inner: &AxisBox<D>) -> bool {
        self.contains(inner.min) && self.contains(inner.max)
    }

    /// Whether the two boxes share interior points (boxes that only touch do not).
    pub fn interiors_overlap(&self, other: &AxisBox<D>) -> bool {
        (0..D).all(|k| self.min[k] < other.max[k] && other.min[k] < self.max[k])
    }

    /// Whether a point lies in the open box (inside the solid, not on its boundary).
    pub fn interior_contains(&self, p: Point<D>) -> bool {
        (0..D).all(|k| self.min[k] < p[k] && p[k] < self.max[k])
    }

    /// Distance from a point to the set of the box's points where at least `k` coordinates sit
    /// on the boundary (`min[i]` or `max[i]`): `k = 0` is the closed box, `k = 1` its boundary,
    /// `k = D` its corners; `k > D` is the empty set (infinitely far).
    ///
    /// Exact and closed-form: per axis, a free coordinate costs its distance to the interval
    /// `[min, max]`, a coordinate pinned to the boundary its distance to the nearer end; the
    /// nearest point pins the `k` axes where pinning costs least.
    pub fn skeleton_distance(&self, p: Point<D>, k: usize) -> f64 {
        self.skeleton_distances(p, [k])[0]
    }

    /// [`AxisBox::skeleton_distance`] for each `k` of `ks` (any of `0..=D`, or beyond), with
    /// the per-axis costs computed and sorted once.
    pub fn skeleton_distances<const N: usize>(&self, p: Point<D>, ks: [usize; N]) -> [f64; N] {
        // (free, pinned) distances per axis; pinned >= free.
        let mut free = [0.0; D];
        let mut extra = [(0.0, 0.0, 0usize); D];
        for i in 0..D {
            let (lo, hi, x) = (self.min[i], self.max[i], p[i]);
            free[i] = (lo - x).max(0.0).max(x - hi);
            let pinned = (x - lo).abs().min((hi - x).abs());
            extra[i] = (pinned * pinned - free[i] * free[i], pinned, i);
        }
        if ks.iter().any(|&k| k > 0) {
            extra.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        }
        ks.map(|k| {
            if k > D {
                return f64::INFINITY;
            }
            let mut d = free;
            for &(_, pinned, i) in &extra[..k] {
                d[i] = pinned;
            }
            d.iter().fold(0.0, |acc: f64, d| acc.hypot(*d))
        })
    }

    /// Distance from a point to the box (0 inside).
    pub fn distance(&self, p: Point<D>) -> f64 {
        self.skeleton_distance(p, 0)
    }

    /// Distance from a point to the box's boundary (the nearest side inside, the box outside).
    pub fn boundary_distance(&self, p: Point<D>) -> f64 {
        self.skeleton_distance(p, 1)
    }

    /// Distance from a point to the nearest corner.
    pub fn corner_distance(&self, p: Point<D>) -> f64 {
        self.skeleton_distance(p, D)
    }

    /// Distance to the nearest edge (the `D - 1`-skeleton: in 3D the twelve edges, in 2D the
    /// boundary, [`AxisBox::boundary_distance`]).
    pub fn edge_distance(&self, p: Point<D>) -> f64 {
        self.skeleton_distance(p, D.saturating_sub(1))
    }

    /// Distance to the surface (the `D - 2`-skeleton: in 3D the six faces,
    /// [`AxisBox::boundary_distance`]; in 2D the table top itself, [`AxisBox::distance`]).
    pub fn surface_distance(&self, p: Point<D>) -> f64 {
        self.skeleton_distance(p, D.saturating_sub(2))
    }

    /// The segment parameter `t` in `[0, 1]` at which `from + t * delta` first enters the open
    /// box, and the axis of the face it enters through; `None` if it never does or if `from` is
    /// already inside.
    pub(crate) fn entry(&self, from: Point<D>, delta: Vector<D>) -> Option<(f64, usize)> {
        let (mut enter, mut exit, mut axis) = (f64::NEG_INFINITY, f64::INFINITY, 0);
        for k in 0..D {
            let (lo, hi, x, d) = (self.min[k], self.max[k], from[k], delta[k]);
            if d == 0.0 {
                if !(lo < x && x < hi) {
                    return None;
                }
                continue;
            }
            let (t1, t2) = ((lo - x) / d, (hi - x) / d);
            let (a, b) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
            if a > enter {
                (enter, axis) = (a, k);
            }
            exit = exit.min(b);
        }
        ((0.0..1.0).contains(&enter) && enter < exit).then_some((enter, axis))
    }
}

/// A known world: a set of axis-aligned boxes.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxWorld<const D: usize = 2> {
    boxes: Vec<AxisBox<D>>,
}

impl<const D: usize> Default for BoxWorld<D> {
    fn default() -> Self {
        BoxWorld { boxes: Vec::new() }
    }
}

impl<const D: usize> BoxWorld<D> {
    /// A world of boxes.
    pub fn new(boxes: Vec<AxisBox<D>>) -> Self {
        BoxWorld { boxes }
    }

    /// The boxes.
    pub fn boxes(&self) -> &[AxisBox<D>] {
        &self.boxes
    }

    /// The smallest of `f` over the boxes (infinite for an empty world).
    pub fn nearest(&self, f: impl Fn(&AxisBox<D>) -> f64) -> f64 {
        self.boxes.iter().map(f).fold(f64::INFINITY, f64::min)
    }

    /// Whether a point lies inside a box's solid (not on its boundary): a place a hand cannot
    /// be.
    pub fn in_solid(&self, p: Point<D>) -> bool {
        self.boxes.iter().any(|b| b.interior_contains(p))
    }

    /// A guarded move: the point reached moving in a straight line from `from` by `delta`,
    /// stopping where the path would first enter a box's solid (the coordinate normal to the
    /// face it meets is set to that face exactly). Sliding along a face, or leaving a box one
    /// starts inside, is not blocked. A non-finite `delta` is an error.
    ///
    /// ```
    /// use haptic_core::sensing::{AxisBox, BoxWorld};
    /// use haptic_core::{Point3, Vector3};
    ///
    /// let table = AxisBox::new(Point3::new(0.0, 0.0, 0.0), Point3::new(2.0, 1.0, 0.75))?;
    /// let world = BoxWorld::new(vec![table]);
    /// // Lowering the hand 1 m from 20 cm above the top: it stops on the top.
    /// let p = world.guarded_move(Point3::new(1.0, 0.5, 0.95), Vector3::new(0.0, 0.0, -1.0))?;
    /// assert_eq!(p, Point3::new(1.0, 0.5, 0.75));
    /// // Sliding along the top is free.
    /// let q = world.guarded_move(p, Vector3::new(0.5, 0.0, 0.0))?;
    /// assert_eq!(q, Point3::new(1.5, 0.5, 0.75));
    /// # Ok::<(), haptic_core::Error>(())
    /// ```
    pub fn guarded_move(&self, from: Point<D>, delta: Vector<D>) -> Result<Point<D>> {
        crate::geometry::ensure_finite(&from.coords, "start")?;
        crate::geometry::ensure_finite(&delta, "displacement")?;
        let mut stop: Option<(f64, usize, f64)> = None;
        for b in &self.boxes {
            if let Some((t, axis)) = b.entry(from, delta)
                && stop.is_none_or(|s| t < s.0)
            {
                let face = if delta[axis] > 0.0 {
                    b.min[axis]
                } else {
                    b.max[axis]
                };
                stop = Some((t, axis, face));
            }
        }
        Ok(match stop {
            None => from + delta,
            Some((t, axis, face)) => {
                let mut p = from + delta * t;
                p[axis] = face;
                p
            }
        })
    }
}

/// Eq. 3.3: `exp(-(beta * dist)^2)`.
pub fn feature_probability(beta: f64, dist: f64) -> f64 {
    (-(beta * dist).powi(2)).exp()
}

/// Jensen-Shannon divergence in bits of two distributions (normalised here; zero entries
/// contribute nothing). It lies in [0, 1], is symmetric, and is 0 exactly when the
/// distributions agree. Entries beyond the shorter slice are ignored. A vector with no mass
/// (all zero) shares nothing with any other: the divergence is then 1.
pub fn jensen_shannon(p: &[f64], q: &[f64]) -> f64 {
    let sp: f64 = p.iter().sum();
    let sq: f64 = q.iter().sum();
    if !(sp > 0.0 && sq > 0.0) {
        return 1.0;
    }
    jensen_shannon_normalised(p.iter().map(|&a| (a, a / sp)), q)
}

/// [`jensen_shannon`] with `p` given as pairs `(p_i, p_i / sum p)` (normalised by the caller,
/// once for many `q`; `p_i` itself says which entries are zero).
fn jensen_shannon_normalised(p: impl Iterator<Item = (f64, f64)>, q: &[f64]) -> f64 {
    let sq: f64 = q.iter().sum();
    let (mut kl_p, mut kl_q) = (0.0, 0.0);
    for ((a, an), b) in p.zip(q) {
        let bn = b / sq;
        // x / m with m = (an + bn) / 2, written so that subnormal entries cannot make it 0 / 0
        // or x / 0; entries whose normalised value rounds to zero contribute nothing. Where
        // the other side is zero, x / m is 2 exactly and its log2 is 1: the term is x, with no
        // logarithm to take (the same bits).
        let sum = an + bn;
        if a > 0.0 && an > 0.0 {
            kl_p += if bn == 0.0 {
                an
            } else {
                an * (2.0 * (an / sum)).log2()
            };
        }
        if bn > 0.0 {
            kl_q += if an == 0.0 {
                bn
            } else {
                bn * (2.0 * (bn / sum)).log2()
            };
        }
    }
    (0.5 * kl_p + 0.5 * kl_q).clamp(0.0, 1.0)
}

/// A feature vector `[p_corner, p_edge, p_surface, p_air]`.
pub type FeatureVector = [f64; 4];

/// The four feature types of the thesis's sensing vector, in its order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Feature {
    /// A corner (`p_c`).
    Corner,
    /// An edge (`p_e`).
    Edge,
    /// A surface (`p_s`).
    Surface,
    /// No contact (`p_a`).
    Air,
}

impl Feature {
    /// The four types in the order of a [`FeatureVector`].
    pub const ALL: [Feature; 4] = [
        Feature::Corner,
        Feature::Edge,
        Feature::Surface,
        Feature::Air,
    ];

    /// The feature a vector senses most strongly; ties go to the more specific feature (a
    /// corner `[1, 1, 1, 0]` is a corner, an edge `[0, 1, 1, 0]` an edge).
    ///
    /// ```
    /// use haptic_core::sensing::Feature;
    /// assert_eq!(Feature::strongest(&[1.0, 1.0, 1.0, 0.0]), Feature::Corner);
    /// assert_eq!(Feature::strongest(&[0.2, 1.0, 1.0, 0.0]), Feature::Edge);
    /// assert_eq!(Feature::strongest(&[0.0, 0.0, 0.1, 0.9]), Feature::Air);
    /// ```
    pub fn strongest(y: &FeatureVector) -> Feature {
        let mut best = 0;
        for (i, v) in y.iter().enumerate() {
            if *v > y[best] {
                best = i;
            }
        }
        Feature::ALL[best]
    }

    /// The lower-case name ("corner", "edge", "surface", "air").
    pub fn name(self) -> &'static str {
        match self {
            Feature::Corner => "corner",
            Feature::Edge => "edge",
            Feature::Surface => "surface",
            Feature::Air => "air",
        }
    }
}

impl std::fmt::Display for Feature {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The thesis's feature sensor (eq. 3.3) over a [`BoxWorld`].
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureSensor<const D: usize = 2> {
    world: BoxWorld<D>,
    beta: f64,
}

impl<const D: usize> FeatureSensor<D> {
    /// `beta > 0` sets the range: a feature `1 / beta` away is sensed with probability `1/e`.
    pub fn new(world: BoxWorld<D>, beta: f64) -> Result<Self> {
        if !(beta.is_finite() && beta > 0.0) {
            return Err(Error::InvalidParameter {
                name: "beta",
                reason: format!("must be positive and finite, got {beta}"),
            });
        }
        Ok(FeatureSensor { world, beta })
    }

    /// The world.
    pub fn world(&self) -> &BoxWorld<D> {
        &self.world
    }

    /// The range parameter `beta`.
    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// The feature vector expected at a point: eq. 3.3 for the nearest corner, edge and surface
    /// (see the module docs for what they are in `D` dimensions), and air
    /// `1 - max(p_c, p_e, p_s)`. The thesis assumes noise-free sensing, so this is also what a
    /// simulated agent at `p` senses.
    pub fn expected(&self, p: Point<D>) -> FeatureVector {
        // Corner, edge and surface distances ([`AxisBox::corner_distance`] and so on), each
        // box's axes sorted once.
        let ks = [D, D.saturating_sub(1), D.saturating_sub(2)];
        let mut d = [f64::INFINITY; 3];
        for b in &self.world.boxes {
            let e = b.skeleton_distances(p, ks);
            (0..3).for_each(|i| d[i] = d[i].min(e[i]));
        }
        let [pc, pe, ps] = d.map(|d| feature_probability(self.beta, d));
        [pc, pe, ps, 1.0 - pc.max(pe).max(ps)]
    }

    /// A measured vector, as a measurement model. Entries must be finite, non-negative and not
    /// all zero ([`FeatureSensor::check`]).
    pub fn reading(&self, y: FeatureVector) -> FeatureReading<'_, D> {
        let sum: f64 = y.iter().sum();
        let normalised = y.map(|a| a / sum);
        FeatureReading {
            sensor: self,
            y,
            normalised,
        }
    }
}

impl FeatureSensor {
    /// Checks a measured vector (the same in every dimension).
    pub fn check(y: &FeatureVector) -> Result<()> {
        if y.iter().any(|v| !(v.is_finite() && *v >= 0.0)) || y.iter().sum::<f64>() <= 0.0 {
            return Err(Error::InvalidParameter {
                name: "feature vector",
                reason: format!("entries must be finite, non-negative and not all zero: {y:?}"),
            });
        }
        Ok(())
    }
}

/// A measured feature vector bound to its sensor: `p(y | x) = 1 - JSD(y || y_hat(x))`.
#[derive(Clone, Copy, Debug)]
pub struct FeatureReading<'a, const D: usize = 2> {
    sensor: &'a FeatureSensor<D>,
    y: FeatureVector,
    /// `y` divided by its sum, once for every cell's divergence.
    normalised: FeatureVector,
}

impl<const D: usize> FeatureReading<'_, D> {
    /// The measured vector.
    pub fn measured(&self) -> FeatureVector {
        self.y
    }

    /// The likelihood, in [0, 1].
    pub fn likelihood(&self, p: Point<D>) -> f64 {
        self.likelihood_of(&self.sensor.expected(p))
    }

    /// The likelihood where the expected vector is `expected`: `1 - JSD(y || expected)`.
    /// [`FeatureReading::likelihood`] and [`FeatureField`] both evaluate it, so they agree bit
    /// for bit.
    pub(crate) fn likelihood_of(&self, expected: &FeatureVector) -> f64 {
        1.0 - jensen_shannon_normalised(self.y.iter().copied().zip(self.normalised), expected)
    }
}

impl<const D: usize> LogLikelihood<Point<D>> for FeatureReading<'_, D> {
    fn log_likelihood(&self, p: &Point<D>) -> f64 {
        self.likelihood(*p).ln()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Point2, Point3, Vector3};

    fn table() -> AxisBox {
        AxisBox::new(Point2::new(0.0, 0.0), Point2::new(2.0, 1.0)).unwrap()
    }

    #[test]
    fn eq_3_3_by_hand() {
        // beta = 2, dist = 0.5: exp(-1) = 0.36787944117144233.
        assert!((feature_probability(2.0, 0.5) - 0.367_879_441_171_442_33).abs() < 1e-16);
        assert_eq!(feature_probability(5.0, 0.0), 1.0);
        let s = FeatureSensor::new(BoxWorld::new(vec![table()]), 2.0).unwrap();
        // At (1, 1.5): 0.5 above the top edge; the nearest corner is sqrt(1 + 0.25) away.
        let y = s.expected(Point2::new(1.0, 1.5));
        assert!((y[1] - (-1.0f64).exp()).abs() < 1e-15);
        assert!((y[2] - (-1.0f64).exp()).abs() < 1e-15);
        assert!((y[0] - (-(4.0 * 1.25f64)).exp()).abs() < 1e-15);
        assert!((y[3] - (1.0 - (-1.0f64).exp())).abs() < 1e-15);
        // Inside, 0.25 from the bottom edge: surface 1, edge exp(-0.25).
        let y = s.expected(Point2::new(1.0, 0.25));
        assert_eq!(y[2], 1.0);
        assert!((y[1] - (-0.25f64).exp()).abs() < 1e-15);
        assert_eq!(y[3], 0.0);
    }

    #[test]
    fn terms_against_a_zero_entry_need_no_logarithm() {
        // What the shortcut in `jensen_shannon_normalised` relies on: x / (x + 0) = 1 and
        // log2(2) = 1 exactly, for every positive x.
        assert_eq!(2f64.log2(), 1.0);
        for x in [f64::from_bits(1), 1e-300, 0.3, 1.0 / 3.0, 1.0] {
            assert_eq!(x * (2.0 * (x / (x + 0.0))).log2(), x);
            assert_eq!(x * (2.0 * (x / (0.0 + x))).log2(), x);
        }
        // The divergence with a logarithm for every term, as it was written first: the same
        // bits on vectors with zero, subnormal, tiny and ordinary entries on either side.
        let reference = |p: &[f64; 4], q: &[f64; 4]| {
            let (sp, sq): (f64, f64) = (p.iter().sum(), q.iter().sum());
            let (mut kl_p, mut kl_q) = (0.0, 0.0);
            for (&a, &b) in p.iter().zip(q) {
                let (an, bn) = (a / sp, b / sq);
                let sum = an + bn;
                if a > 0.0 && an > 0.0 {
                    kl_p += an * (2.0 * (an / sum)).log2();
                }
                if bn > 0.0 {
                    kl_q += bn * (2.0 * (bn / sum)).log2();
                }
            }
            (0.5 * kl_p + 0.5 * kl_q).clamp(0.0, 1.0)
        };
        let values = [0.0, f64::from_bits(3), 1e-300, 1e-17, 0.01, 0.3, 1.0, 2.5];
        let mut compared = 0;
        for i in 0..values.len().pow(4) {
            let p = [0, 1, 2, 3].map(|k| values[i / values.len().pow(k) % values.len()]);
            let q = [p[2], p[0], p[3], p[1]];
            for (p, q) in [
                (p, q),
                (q, p),
                (p, [0.0, 0.0, 1.0, 0.0]),
                ([0.0, 1.0, 1.0, 0.0], p),
            ] {
                if p.iter().sum::<f64>() > 0.0 && q.iter().sum::<f64>() > 0.0 {
                    assert_eq!(
                        jensen_shannon(&p, &q).to_bits(),
                        reference(&p, &q).to_bits()
                    );
                    compared += 1;
                }
            }
        }
        assert!(compared > 10_000);
    }

    #[test]
    fn jensen_shannon_by_hand() {
        assert_eq!(jensen_shannon(&[0.2, 0.3, 0.5], &[0.2, 0.3, 0.5]), 0.0);
        // Disjoint supports: 1 bit.
        assert!((jensen_shannon(&[1.0, 0.0], &[0.0, 1.0]) - 1.0).abs() < 1e-15);
        // p = (1, 0), q = (1/2, 1/2): m = (3/4, 1/4);
        // JSD = 1/2 log2(4/3) + 1/2 (1/2 log2(2/3) + 1/2 log2 2) = 0.31127812445913283.
        let j = jensen_shannon(&[1.0, 0.0], &[0.5, 0.5]);
        assert!((j - 0.311_278_124_459_132_83).abs() < 1e-15, "{j}");
        assert_eq!(jensen_shannon(&[0.0, 0.0], &[0.5, 0.5]), 1.0);
        assert_eq!(jensen_shannon(&[0.5, 0.5], &[0.0, 0.0]), 1.0);
        // Unnormalised inputs are normalised first.
        assert!((jensen_shannon(&[2.0, 0.0], &[3.0, 3.0]) - j).abs() < 1e-15);
        // Subnormal entries (a feature sensed with probability 5e-324) are finite and
        // negligible, on either side.
        let tiny = f64::from_bits(1);
        for (p, q) in [
            ([0.0, 0.0, 1.0, 0.0], [tiny, 0.0, 0.3, 1.0]),
            ([tiny, 0.0, 0.3, 1.0], [0.0, 0.0, 1.0, 0.0]),
            ([tiny, tiny, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0]),
        ] {
            let j = jensen_shannon(&p, &q);
            let flushed = jensen_shannon(
                &p.map(|v| if v < 1e-300 { 0.0 } else { v }),
                &q.map(|v| if v < 1e-300 { 0.0 } else { v }),
            );
            assert!(
                j.is_finite() && (j - flushed).abs() < 1e-12,
                "{j} vs {flushed}"
            );
        }
    }

    #[test]
    fn feature_likelihood_is_a_probability() {
        let s = FeatureSensor::new(BoxWorld::new(vec![table()]), 10.0).unwrap();
        let r = s.reading([0.0, 1.0, 1.0, 0.0]);
        for i in 0..50 {
            let p = Point2::new(-1.0 + 0.08 * i as f64, 0.5 + 0.03 * i as f64);
            let l = r.likelihood(p);
            assert!((0.0..=1.0).contains(&l), "{l}");
        }
        // On the table's edge, far from corners, the "edge + surface" reading fits best.
        let on_edge = r.likelihood(Point2::new(1.0, 0.0));
        assert!(on_edge > r.likelihood(Point2::new(1.0, 0.5)));
        assert!(on_edge > r.likelihood(Point2::new(1.0, -1.0)));
        assert!(FeatureSensor::check(&[0.0; 4]).is_err());
        assert!(FeatureSensor::new(BoxWorld::<2>::default(), -1.0).is_err());
    }

    /// A 2 m x 1 m table whose top is 0.75 m high.
    fn table_3d() -> AxisBox<3> {
        AxisBox::new(Point3::new(0.0, 0.0, 0.0), Point3::new(2.0, 1.0, 0.75)).unwrap()
    }

    /// Distance from `p` to the nearest point of the box pinning exactly the axes in `pinned`
    /// (bit i) to the bounds chosen by `ends` (bit i: max), the other axes clamped: the faces,
    /// edges and corners one by one.
    fn brute_force(b: &AxisBox<3>, p: Point3, k: usize) -> f64 {
        let mut best = f64::INFINITY;
        for pinned in 0..8usize {
            if (pinned.count_ones() as usize) < k {
                continue;
            }
            for ends in 0..8usize {
                let q = Point3::from(Vector3::from_fn(|i, _| {
                    if pinned >> i & 1 == 1 {
                        if ends >> i & 1 == 1 {
                            b.max()[i]
                        } else {
                            b.min()[i]
                        }
                    } else {
                        p[i].clamp(b.min()[i], b.max()[i])
                    }
                }));
                best = best.min((q - p).norm());
            }
        }
        best
    }

    #[test]
    fn skeleton_distances_agree_with_the_faces_edges_and_corners_one_by_one() {
        let b = table_3d();
        assert_eq!(b.corners().len(), 8);
        assert_eq!(b.corners()[0], b.min());
        assert_eq!(b.corners()[7], b.max());
        assert_eq!(b.corners()[1], Point3::new(2.0, 0.0, 0.0));
        let steps = [-0.6, 0.0, 0.3, 0.75, 1.0, 1.7, 2.0, 2.4];
        for &x in &steps {
            for &y in &steps {
                for &z in &steps {
                    let p = Point3::new(x, y, z);
                    for k in 0..=3 {
                        let (d, e) = (b.skeleton_distance(p, k), brute_force(&b, p, k));
                        assert!((d - e).abs() < 1e-12, "{p:?} k={k}: {d} vs {e}");
                    }
                    assert_eq!(b.skeleton_distance(p, 4), f64::INFINITY);
                }
            }
        }
        // Closed forms: above the middle of the top, the surface is 0.25 away, the nearest
        // edge (y = 1, z = 0.75) sqrt(0.5^2 + 0.25^2), the nearest corner sqrt(1 + 0.25 + 1/16).
        let p = Point3::new(1.0, 0.5, 1.0);
        assert_eq!(b.surface_distance(p), 0.25);
        assert!((b.edge_distance(p) - 0.3125f64.sqrt()).abs() < 1e-15);
        assert!((b.corner_distance(p) - 1.3125f64.sqrt()).abs() < 1e-15);
        assert_eq!(b.distance(p), 0.25);
        // Inside the solid: the surface is the nearest face (the top, 0.05 away).
        let inside = Point3::new(1.0, 0.5, 0.7);
        assert!((b.surface_distance(inside) - 0.05).abs() < 1e-15);
        assert_eq!(b.distance(inside), 0.0);
        assert!(b.interior_contains(inside) && !b.interior_contains(p));
        assert!(!b.interior_contains(Point3::new(1.0, 0.5, 0.75)));
        // In 2D the edge is the boundary and the surface the box itself.
        let t = table();
        let q = Point2::new(0.5, 0.2);
        assert_eq!(t.edge_distance(q), t.boundary_distance(q));
        assert_eq!(t.surface_distance(q), 0.0);
        assert!(AxisBox::new(Point3::new(0.0, 1.0, 0.0), Point3::new(1.0, 0.0, 1.0)).is_err());
        assert!(AxisBox::new(Point3::new(0.0, 0.0, f64::NAN), Point3::new(1.0, 1.0, 1.0)).is_err());
    }

    #[test]
    fn table_features_in_3d() {
        let s = FeatureSensor::new(BoxWorld::new(vec![table_3d()]), 100.0).unwrap();
        // Features 1 m apart or more are not sensed at all at beta = 100 (exp(-10^4) = 0).
        let corner = s.expected(Point3::new(2.0, 1.0, 0.75));
        assert_eq!(corner, [1.0, 1.0, 1.0, 0.0]);
        let edge = s.expected(Point3::new(1.0, 1.0, 0.75));
        assert_eq!(edge, [0.0, 1.0, 1.0, 0.0]);
        let vertical_edge = s.expected(Point3::new(2.0, 1.0, 0.3));
        assert_eq!(vertical_edge, [0.0, 1.0, 1.0, 0.0]);
        let top = s.expected(Point3::new(1.0, 0.5, 0.75));
        assert_eq!(top, [0.0, 0.0, 1.0, 0.0]);
        let side = s.expected(Point3::new(1.0, 0.0, 0.3));
        assert_eq!(side, [0.0, 0.0, 1.0, 0.0]);
        let air = s.expected(Point3::new(1.0, 0.5, 1.5));
        assert_eq!(air, [0.0, 0.0, 0.0, 1.0]);
        // Eq. 3.3 by hand, beta = 2, half a metre above the middle of the long back edge:
        // edge and surface exp(-1), corner exp(-4 * 1.25), air 1 - exp(-1) (as in 2D).
        let s2 = FeatureSensor::new(BoxWorld::new(vec![table_3d()]), 2.0).unwrap();
        let y = s2.expected(Point3::new(1.0, 1.0, 1.25));
        assert!((y[1] - (-1.0f64).exp()).abs() < 1e-15);
        assert!((y[2] - (-1.0f64).exp()).abs() < 1e-15);
        assert!((y[0] - (-(4.0 * 1.25f64)).exp()).abs() < 1e-15);
        assert!((y[3] - (1.0 - (-1.0f64).exp())).abs() < 1e-15);
        // The likelihood: 1 where the reading is expected, symmetric JSD, and in [0, 1].
        for y in [corner, edge, top, air] {
            let r = s.reading(y);
            assert_eq!(jensen_shannon(&y, &y), 0.0);
            for q in [corner, edge, top, air] {
                assert_eq!(jensen_shannon(&y, &q), jensen_shannon(&q, &y));
            }
            let at = [
                Point3::new(2.0, 1.0, 0.75),
                Point3::new(1.0, 1.0, 0.75),
                Point3::new(1.0, 0.5, 0.75),
                Point3::new(1.0, 0.5, 1.5),
            ];
            for p in at {
                let l = r.likelihood(p);
                assert!((0.0..=1.0).contains(&l));
                assert_eq!(l == 1.0, s.expected(p) == y);
                assert_eq!(r.log_likelihood(&p), l.ln());
            }
        }
        // Closed forms: JSD([1,1,1,0] || [0,1,1,0]) = JSD((1/3, 1/3, 1/3, 0) || (0, 1/2, 1/2, 0)):
        // m = (1/6, 5/12, 5/12); 1/2 [log2 2 + 2/3 log2 (4/5)] + 1/2 [log2 (6/5)]
        let j = jensen_shannon(&corner, &edge);
        let want =
            0.5 * (1.0 / 3.0 * 2f64.log2() + 2.0 / 3.0 * 0.8f64.log2()) + 0.5 * 1.2f64.log2();
        assert!((j - want).abs() < 1e-15, "{j} vs {want}");
        assert!(
            (s.reading(corner).likelihood(Point3::new(1.0, 1.0, 0.75)) - (1.0 - want)).abs()
                < 1e-15
        );
        // Surface and air have disjoint supports: the air reading rules the top out.
        assert_eq!(s.reading(air).likelihood(Point3::new(1.0, 0.5, 0.75)), 0.0);
        assert_eq!(
            s.reading(air).log_likelihood(&Point3::new(1.0, 0.5, 0.75)),
            f64::NEG_INFINITY
        );
    }

    #[test]
    fn guarded_moves() {
        let world = BoxWorld::new(vec![table_3d()]);
        // Down onto the top; then along the top (not blocked); then off the edge into the air.
        let p = world
            .guarded_move(Point3::new(1.0, 0.5, 2.0), Vector3::new(0.0, 0.0, -3.0))
            .unwrap();
        assert_eq!(p, Point3::new(1.0, 0.5, 0.75));
        let q = world.guarded_move(p, Vector3::new(0.0, 0.5, 0.0)).unwrap();
        assert_eq!(q, Point3::new(1.0, 1.0, 0.75));
        let r = world.guarded_move(q, Vector3::new(0.0, 0.5, 0.0)).unwrap();
        assert_eq!(r, Point3::new(1.0, 1.5, 0.75));
        // Diagonally into the side x = 2 at half the way: stopped on the face.
        let s = world
            .guarded_move(Point3::new(3.0, 0.5, 0.5), Vector3::new(-2.0, 0.0, 0.2))
            .unwrap();
        assert_eq!(s, Point3::new(2.0, 0.5, 0.6));
        // Missing the table, or stopping short of it.
        let far = Point3::new(3.0, 3.0, 0.5);
        assert_eq!(
            world
                .guarded_move(far, Vector3::new(-0.5, 0.0, 0.0))
                .unwrap(),
            Point3::new(2.5, 3.0, 0.5)
        );
        assert_eq!(
            world
                .guarded_move(Point3::new(3.0, 0.5, 0.5), Vector3::new(-0.5, 0.0, 0.0))
                .unwrap(),
            Point3::new(2.5, 0.5, 0.5)
        );
        // Leaving the solid one starts inside is not blocked.
        let inside = Point3::new(1.0, 0.5, 0.5);
        assert_eq!(
            world
                .guarded_move(inside, Vector3::new(0.0, 0.0, 1.0))
                .unwrap(),
            Point3::new(1.0, 0.5, 1.5)
        );
        assert!(world.in_solid(inside) && !world.in_solid(p));
        assert!(
            world
                .guarded_move(p, Vector3::new(f64::NAN, 0.0, 0.0))
                .is_err()
        );
    }
}
