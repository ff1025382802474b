//! Sensing models of a known world made of axis-aligned boxes, usable by every backend through
//! [`LogLikelihood`] on world points (grid backends evaluate them at cell centres).
//!
//! - [`FeatureSensor`]: the thesis's feature sensing (section 3.4, eq. 3.3). Each feature type
//!   (corner, edge, surface) is sensed with probability `p_f = exp(-(beta * dist)^2)`, `dist`
//!   the distance from the agent to the nearest feature of that type; air (no contact) is
//!   `p_a = 1 - max(p_c, p_e, p_s)`. The likelihood of a measured vector `y` at a point is
//!   `1 - JSD(y || y_hat)`, `y_hat` the vector expected there, with both vectors normalised to
//!   distributions and the Jensen-Shannon divergence in bits, so the likelihood lies in [0, 1].
//! - [`ContactDirectionSensor`]: the chapter-4 feature vector (section 4.4.1): whether a contact
//!   is present, and on which of the four cardinal sides (left, right, down, up), each entry read
//!   with an error probability `epsilon`.
//! - Binary contact with detection and false-alarm probabilities is
//!   [`crate::ContactSensor`].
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

use crate::error::{Error, Result};
use crate::geometry::Point2;
use crate::traits::LogLikelihood;

/// An axis-aligned box `[min.x, max.x] x [min.y, max.y]` (a table, a wall, a socket plate).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisBox {
    min: Point2,
    max: Point2,
}

impl AxisBox {
    /// A box with finite corners, `min <= max` on both axes.
    pub fn new(min: Point2, max: Point2) -> Result<Self> {
        let finite = [min.x, min.y, max.x, max.y].iter().all(|v| v.is_finite());
        if !finite || min.x > max.x || min.y > max.y {
            return Err(Error::InvalidParameter {
                name: "box",
                reason: format!("corners {min:?}, {max:?} are not an ordered finite box"),
            });
        }
        Ok(AxisBox { min, max })
    }

    /// Lower-left corner.
    pub fn min(&self) -> Point2 {
        self.min
    }

    /// Upper-right corner.
    pub fn max(&self) -> Point2 {
        self.max
    }

    /// The four corners.
    pub fn corners(&self) -> [Point2; 4] {
        [
            self.min,
            Point2::new(self.max.x, self.min.y),
            self.max,
            Point2::new(self.min.x, self.max.y),
        ]
    }

    /// Whether a point lies in the closed box.
    pub fn contains(&self, p: Point2) -> bool {
        (self.min.x..=self.max.x).contains(&p.x) && (self.min.y..=self.max.y).contains(&p.y)
    }

    /// Distance from a point to the box (0 inside): the "surface" distance.
    pub fn distance(&self, p: Point2) -> f64 {
        let dx = (self.min.x - p.x).max(0.0).max(p.x - self.max.x);
        let dy = (self.min.y - p.y).max(0.0).max(p.y - self.max.y);
        dx.hypot(dy)
    }

    /// Distance from a point to the box's boundary: the "edge" distance.
    pub fn boundary_distance(&self, p: Point2) -> f64 {
        if self.contains(p) {
            (p.x - self.min.x)
                .min(self.max.x - p.x)
                .min(p.y - self.min.y)
                .min(self.max.y - p.y)
        } else {
            self.distance(p)
        }
    }

    /// Distance from a point to the nearest corner.
    pub fn corner_distance(&self, p: Point2) -> f64 {
        self.corners()
            .iter()
            .map(|c| c.distance(p))
            .fold(f64::INFINITY, f64::min)
    }
}

/// A known world: a set of axis-aligned boxes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BoxWorld {
    boxes: Vec<AxisBox>,
}

impl BoxWorld {
    /// A world of boxes.
    pub fn new(boxes: Vec<AxisBox>) -> Self {
        BoxWorld { boxes }
    }

    /// The boxes.
    pub fn boxes(&self) -> &[AxisBox] {
        &self.boxes
    }

    fn nearest(&self, f: impl Fn(&AxisBox) -> f64) -> f64 {
        self.boxes.iter().map(f).fold(f64::INFINITY, f64::min)
    }
}

/// Eq. 3.3: `exp(-(beta * dist)^2)`.
pub fn feature_probability(beta: f64, dist: f64) -> f64 {
    (-(beta * dist).powi(2)).exp()
}

/// Jensen-Shannon divergence in bits of two distributions (normalised here; zero entries
/// contribute nothing). It lies in [0, 1] and is 0 exactly when the distributions agree.
pub fn jensen_shannon(p: &[f64], q: &[f64]) -> f64 {
    let (sp, sq): (f64, f64) = (p.iter().sum(), q.iter().sum());
    let kl = |a: &[f64], sa: f64, m: &[f64]| -> f64 {
        a.iter()
            .zip(m)
            .filter(|(x, _)| **x > 0.0)
            .map(|(x, mm)| (x / sa) * ((x / sa) / mm).log2())
            .sum()
    };
    let m: Vec<f64> = p
        .iter()
        .zip(q)
        .map(|(a, b)| 0.5 * (a / sp + b / sq))
        .collect();
    (0.5 * kl(p, sp, &m) + 0.5 * kl(q, sq, &m)).clamp(0.0, 1.0)
}

/// A feature vector `[p_corner, p_edge, p_surface, p_air]`.
pub type FeatureVector = [f64; 4];

/// The thesis's feature sensor (eq. 3.3) over a [`BoxWorld`].
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureSensor {
    world: BoxWorld,
    beta: f64,
}

impl FeatureSensor {
    /// `beta > 0` sets the range: a feature `1 / beta` away is sensed with probability `1/e`.
    pub fn new(world: BoxWorld, beta: f64) -> Result<Self> {
        if !(beta.is_finite() && beta > 0.0) {
            return Err(Error::InvalidParameter {
                name: "beta",
                reason: format!("must be positive and finite, got {beta}"),
            });
        }
        Ok(FeatureSensor { world, beta })
    }

    /// The feature vector expected at a point.
    pub fn expected(&self, p: Point2) -> FeatureVector {
        let w = &self.world;
        let pc = feature_probability(self.beta, w.nearest(|b| b.corner_distance(p)));
        let pe = feature_probability(self.beta, w.nearest(|b| b.boundary_distance(p)));
        let ps = feature_probability(self.beta, w.nearest(|b| b.distance(p)));
        [pc, pe, ps, 1.0 - pc.max(pe).max(ps)]
    }

    /// A measured vector, as a measurement model. Entries must be finite, non-negative and not
    /// all zero.
    pub fn reading(&self, y: FeatureVector) -> FeatureReading<'_> {
        FeatureReading { sensor: self, y }
    }

    /// Checks a measured vector.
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
pub struct FeatureReading<'a> {
    sensor: &'a FeatureSensor,
    y: FeatureVector,
}

impl FeatureReading<'_> {
    /// The likelihood, in [0, 1].
    pub fn likelihood(&self, p: Point2) -> f64 {
        1.0 - jensen_shannon(&self.y, &self.sensor.expected(p))
    }
}

impl LogLikelihood<Point2> for FeatureReading<'_> {
    fn log_likelihood(&self, p: &Point2) -> f64 {
        self.likelihood(*p).ln()
    }
}

/// The chapter-4 contact feature: a contact is present, and on which sides.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct ContactDirections {
    /// Any contact.
    pub contact: bool,
    /// An obstacle touches on the left (-x).
    pub left: bool,
    /// On the right (+x).
    pub right: bool,
    /// Below (-y).
    pub down: bool,
    /// Above (+y).
    pub up: bool,
}

impl ContactDirections {
    fn entries(&self) -> [bool; 5] {
        [self.contact, self.left, self.right, self.down, self.up]
    }
}

/// Senses which sides of the agent touch a box or the room's walls (within `reach`), each of
/// the five entries read wrongly with probability `epsilon`.
#[derive(Clone, Debug, PartialEq)]
pub struct ContactDirectionSensor {
    world: BoxWorld,
    room: AxisBox,
    reach: f64,
    epsilon: f64,
}

impl ContactDirectionSensor {
    /// A sensor in a room (its walls are obstacles too); `reach >= 0`, `epsilon` in `(0, 0.5)`.
    pub fn new(world: BoxWorld, room: AxisBox, reach: f64, epsilon: f64) -> Result<Self> {
        if !(reach.is_finite() && reach >= 0.0) {
            return Err(Error::InvalidParameter {
                name: "reach",
                reason: format!("must be finite and non-negative, got {reach}"),
            });
        }
        if !(epsilon > 0.0 && epsilon < 0.5) {
            return Err(Error::InvalidProbability {
                name: "epsilon",
                value: epsilon,
            });
        }
        Ok(ContactDirectionSensor {
            world,
            room,
            reach,
            epsilon,
        })
    }

    /// The feature expected at a point.
    pub fn expected(&self, p: Point2) -> ContactDirections {
        let r = self.reach;
        let (lo, hi) = (self.room.min(), self.room.max());
        let mut d = ContactDirections {
            left: p.x - lo.x <= r,
            right: hi.x - p.x <= r,
            down: p.y - lo.y <= r,
            up: hi.y - p.y <= r,
            ..Default::default()
        };
        for b in self.world.boxes() {
            let (bl, bh) = (b.min(), b.max());
            let in_y = (bl.y..=bh.y).contains(&p.y);
            let in_x = (bl.x..=bh.x).contains(&p.x);
            d.left |= in_y && p.x >= bh.x && p.x - bh.x <= r;
            d.right |= in_y && p.x <= bl.x && bl.x - p.x <= r;
            d.down |= in_x && p.y >= bh.y && p.y - bh.y <= r;
            d.up |= in_x && p.y <= bl.y && bl.y - p.y <= r;
        }
        d.contact = d.left || d.right || d.down || d.up;
        d
    }

    /// A measured feature, as a measurement model.
    pub fn reading(&self, y: ContactDirections) -> ContactDirectionReading<'_> {
        ContactDirectionReading { sensor: self, y }
    }
}

/// A measured contact feature bound to its sensor: `prod_i (y_i == f_i(x) ? 1 - eps : eps)`.
#[derive(Clone, Copy, Debug)]
pub struct ContactDirectionReading<'a> {
    sensor: &'a ContactDirectionSensor,
    y: ContactDirections,
}

impl ContactDirectionReading<'_> {
    /// The likelihood.
    pub fn likelihood(&self, p: Point2) -> f64 {
        let e = self.sensor.epsilon;
        let f = self.sensor.expected(p).entries();
        self.y
            .entries()
            .iter()
            .zip(f)
            .map(|(a, b)| if *a == b { 1.0 - e } else { e })
            .product()
    }
}

impl LogLikelihood<Point2> for ContactDirectionReading<'_> {
    fn log_likelihood(&self, p: &Point2) -> f64 {
        self.likelihood(*p).ln()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn jensen_shannon_by_hand() {
        assert_eq!(jensen_shannon(&[0.2, 0.3, 0.5], &[0.2, 0.3, 0.5]), 0.0);
        // Disjoint supports: 1 bit.
        assert!((jensen_shannon(&[1.0, 0.0], &[0.0, 1.0]) - 1.0).abs() < 1e-15);
        // p = (1, 0), q = (1/2, 1/2): m = (3/4, 1/4);
        // JSD = 1/2 log2(4/3) + 1/2 (1/2 log2(2/3) + 1/2 log2 2) = 0.31127812445913283.
        let j = jensen_shannon(&[1.0, 0.0], &[0.5, 0.5]);
        assert!((j - 0.311_278_124_459_132_83).abs() < 1e-15, "{j}");
        // Unnormalised inputs are normalised first.
        assert!((jensen_shannon(&[2.0, 0.0], &[3.0, 3.0]) - j).abs() < 1e-15);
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
        assert!(FeatureSensor::new(BoxWorld::default(), -1.0).is_err());
    }

    #[test]
    fn contact_directions() {
        let room = AxisBox::new(Point2::new(0.0, 0.0), Point2::new(10.0, 5.0)).unwrap();
        let socket = AxisBox::new(Point2::new(4.0, 2.0), Point2::new(6.0, 3.0)).unwrap();
        let s = ContactDirectionSensor::new(BoxWorld::new(vec![socket]), room, 0.1, 0.01).unwrap();
        let free = s.expected(Point2::new(2.0, 2.5));
        assert!(!free.contact);
        let left_of_socket = s.expected(Point2::new(3.95, 2.5));
        assert!(left_of_socket.contact && left_of_socket.right && !left_of_socket.left);
        let corner = s.expected(Point2::new(0.05, 4.95));
        assert!(corner.left && corner.up && !corner.right && !corner.down);
        let r = s.reading(left_of_socket);
        assert!((r.likelihood(Point2::new(3.95, 2.5)) - 0.99f64.powi(5)).abs() < 1e-15);
        // Free space reads "contact, right" wrong on two entries.
        assert!(
            (r.likelihood(Point2::new(2.0, 2.5)) - 0.99f64.powi(3) * 0.01f64.powi(2)).abs() < 1e-15
        );
        assert!(ContactDirectionSensor::new(BoxWorld::default(), room, 0.1, 0.7).is_err());
    }
}
