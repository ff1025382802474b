//! The dual proposal of the feature sensing of [`haptic_core::sensing`]: points drawn near the
//! corners, edges or surfaces of a [`BoxWorld`](haptic_core::sensing::BoxWorld) that a
//! reading feels.
//!
//! ## The pieces of a feature
//! The felt feature is the strongest contact entry of the reading (corner, edge or surface,
//! ties to the more specific, as [`Feature::strongest`] without air); its set is the
//! `k`-skeleton of every box ([`AxisBox::skeleton_distance`]: `k = D` corners, `k = D - 1`
//! edges, `k = D - 2` surface). The skeleton is a union of pieces of dimension `m = D - k`,
//! each an axis-aligned box: `k` axes pinned to a bound of the box, the others free over the
//! box's interval. A draw picks a piece by its measure `mu` (a count for corners, a length
//! for edges, an area for faces; pieces of measure zero are left out), a point `x` uniformly
//! on it, and offsets each pinned coordinate by a normal of standard deviation
//! `sigma = 1 / (beta sqrt 2)`: the offset's density in the piece's normal space is
//! proportional to `exp(-(beta d)^2)`, eq. 3.3's falloff at the distance `d` to the piece.
//!
//! ## The density
//! On Lebesgue measure in `D` dimensions, a piece's density at `p` is
//! `1 / mu * prod over pinned i of N(p_i - v_i; sigma^2)` where every free coordinate of `p`
//! lies in the piece's interval (`0` elsewhere). In 3D the boxes are solids: the draws whose
//! pinned offsets all point into the box (the one orthant of the normal space inside the
//! solid) are rejected, so the piece's density is multiplied by `1 / (1 - 2^-k)` outside that
//! orthant and is `0` inside it ([`FeatureProposal::with_solids`]; in 2D the box is a table
//! top seen from above and is not avoided). The mixture's density is the sum of the pieces'
//! weighted by `mu / sum mu`: `q(p) = 1 / sum mu * sum over pieces of (the piece's density
//! times mu)`, in log space by log-sum-exp. In 2D the surface is the box itself (`k = 0`):
//! the draws are uniform on the boxes, the density `n(p) / sum of the areas`.

#[cfg(doc)]
use haptic_core::sensing::AxisBox;
use haptic_core::sensing::{Feature, FeatureSensor, FeatureVector};
use haptic_core::{LogLikelihood, Point, Result};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

use super::DualProposal;

/// Rejection tries per draw before giving up (a try is rejected with probability at most a
/// half).
const TRIES: usize = 1024;

/// A piece of a box's skeleton: an axis-aligned box with `pinned` axes (bit `i`) fixed at
/// `lo[i] = hi[i]`, `inward[i]` the direction into the box on a pinned axis.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Piece<const D: usize> {
    lo: [f64; D],
    hi: [f64; D],
    pinned: usize,
    inward: [f64; D],
    measure: f64,
}

/// A feature reading of a [`FeatureSensor`], as a measurement model that also draws points
/// near the felt feature (see the module docs for the density).
#[derive(Clone, Debug)]
pub struct FeatureProposal<'a, const D: usize = 2> {
    sensor: &'a FeatureSensor<D>,
    y: FeatureVector,
    feature: Option<Feature>,
    sigma: f64,
    solids: bool,
    pieces: Vec<Piece<D>>,
    total: f64,
}

/// The felt contact feature: the largest of the corner, edge and surface entries (ties to the
/// first), `None` when they are all zero.
fn felt(y: &FeatureVector) -> Option<Feature> {
    let mut best = 0;
    for i in 1..3 {
        if y[i] > y[best] {
            best = i;
        }
    }
    (y[best] > 0.0).then_some(Feature::ALL[best])
}

impl<'a, const D: usize> FeatureProposal<'a, D> {
    /// The reading `y` (`[corner, edge, surface, air]`, checked by [`FeatureSensor::check`])
    /// of `sensor`. In 3D the draws avoid the boxes' solids, in other dimensions not
    /// ([`FeatureProposal::with_solids`]).
    pub fn new(sensor: &'a FeatureSensor<D>, y: FeatureVector) -> Result<Self> {
        FeatureSensor::check(&y)?;
        let feature = felt(&y);
        let k = match feature {
            Some(Feature::Corner) => D,
            Some(Feature::Edge) => D.saturating_sub(1),
            _ => D.saturating_sub(2),
        };
        let mut pieces = Vec::new();
        if feature.is_some() {
            for b in sensor.world().boxes() {
                let (lo, hi) = (b.min(), b.max());
                for pinned in (0..1usize << D).filter(|m| m.count_ones() as usize == k) {
                    for ends in (0..1usize << D).filter(|e| e & !pinned == 0) {
                        let mut piece = Piece {
                            lo: [0.0; D],
                            hi: [0.0; D],
                            pinned,
                            inward: [0.0; D],
                            measure: 1.0,
                        };
                        for i in 0..D {
                            if pinned >> i & 1 == 0 {
                                (piece.lo[i], piece.hi[i]) = (lo[i], hi[i]);
                                piece.measure *= hi[i] - lo[i];
                            } else if ends >> i & 1 == 1 {
                                (piece.lo[i], piece.hi[i], piece.inward[i]) = (hi[i], hi[i], -1.0);
                            } else {
                                (piece.lo[i], piece.hi[i], piece.inward[i]) = (lo[i], lo[i], 1.0);
                            }
                        }
                        if piece.measure > 0.0 && piece.measure.is_finite() {
                            pieces.push(piece);
                        }
                    }
                }
            }
        }
        let total = pieces.iter().map(|p| p.measure).sum();
        Ok(FeatureProposal {
            sensor,
            y,
            feature,
            sigma: 1.0 / (sensor.beta() * 2f64.sqrt()),
            solids: D == 3,
            pieces,
            total,
        })
    }

    /// The same reading, its draws avoiding the boxes' solids (`true`) or not.
    pub fn with_solids(self, avoid: bool) -> Self {
        FeatureProposal {
            solids: avoid,
            ..self
        }
    }

    /// The felt feature, `None` for a reading of air alone.
    pub fn feature(&self) -> Option<Feature> {
        self.feature
    }

    /// Whether a point, offset from `piece` by `p - lo` on its pinned axes, lies in the
    /// orthant inside the solid (every pinned offset strictly inward), which the draws avoid.
    fn in_solid(&self, piece: &Piece<D>, p: &Point<D>) -> bool {
        self.solids
            && piece.pinned != 0
            && (0..D)
                .filter(|i| piece.pinned >> i & 1 == 1)
                .all(|i| (p[i] - piece.lo[i]) * piece.inward[i] > 0.0)
    }

    /// A draw from `piece`, `None` after [`TRIES`] rejections.
    fn draw(&self, piece: &Piece<D>, rng: &mut ChaCha8Rng) -> Option<Point<D>> {
        for _ in 0..TRIES {
            let mut p = Point::<D>::origin();
            for i in 0..D {
                p[i] = if piece.pinned >> i & 1 == 1 {
                    // Box-Muller: a standard normal from two uniforms.
                    let (u, v) = (rng.random::<f64>(), rng.random::<f64>());
                    let n = (-2.0 * (1.0 - u).ln()).sqrt() * (2.0 * PI * v).cos();
                    piece.lo[i] + self.sigma * n
                } else {
                    (piece.lo[i] + (piece.hi[i] - piece.lo[i]) * rng.random::<f64>())
                        .min(piece.hi[i])
                };
            }
            if !self.in_solid(piece, &p) {
                return Some(p);
            }
        }
        None
    }
}

impl<const D: usize> DualProposal<Point<D>> for FeatureProposal<'_, D> {
    /// The sensor's `ln(1 - JSD(y || y_hat(p)))`.
    fn log_likelihood(&self, state: &Point<D>) -> f64 {
        self.sensor.reading(self.y).log_likelihood(state)
    }

    /// `ln q(p | y)` at any point (module docs); `-inf` where no piece reaches or the reading
    /// leaves nothing to draw from.
    fn log_density(&self, p: &Point<D>) -> f64 {
        if self.total <= 0.0 {
            return f64::NEG_INFINITY;
        }
        let s2 = self.sigma * self.sigma;
        let norm = (self.sigma * (2.0 * PI).sqrt()).ln();
        let terms = || {
            self.pieces
                .iter()
                .filter(|piece| {
                    (0..D).all(|i| {
                        piece.pinned >> i & 1 == 1 || (piece.lo[i]..=piece.hi[i]).contains(&p[i])
                    }) && !self.in_solid(piece, p)
                })
                .map(|piece| {
                    let k = piece.pinned.count_ones() as i32;
                    let mut t = 0.0;
                    for i in (0..D).filter(|i| piece.pinned >> i & 1 == 1) {
                        let d = p[i] - piece.lo[i];
                        t -= d * d / (2.0 * s2) + norm;
                    }
                    if self.solids && k > 0 {
                        t -= (1.0 - 0.5f64.powi(k)).ln();
                    }
                    t
                })
        };
        // The log-sum-exp of the pieces' terms, in two passes (no allocation).
        let max = terms().fold(f64::NEG_INFINITY, f64::max);
        if max == f64::NEG_INFINITY {
            return f64::NEG_INFINITY;
        }
        let sum: f64 = terms().map(|t| (t - max).exp()).sum();
        max + sum.ln() - self.total.ln()
    }

    /// The reading's share of contact: `m / (m + y_air)`, `m` the largest contact entry (for a
    /// noise-free reading, whose entries `m` and `y_air = 1 - m` sum to one, `m` itself); `0`
    /// when the world has no piece of the felt feature.
    fn contact_probability(&self) -> f64 {
        let m = self.y[0].max(self.y[1]).max(self.y[2]);
        if self.pieces.is_empty() || m <= 0.0 {
            return 0.0;
        }
        (m / (m + self.y[3])).clamp(0.0, 1.0)
    }

    /// A point near the felt feature: a piece by measure (by `u`), a point on it, the pinned
    /// coordinates offset by the falloff; `ln q` as [`FeatureProposal::log_density`]. `None`
    /// for a reading of air or a world without the feature.
    fn sample(&self, u: f64, rng: &mut ChaCha8Rng) -> Option<(Point<D>, f64)> {
        if self.pieces.is_empty() || self.total <= 0.0 {
            return None;
        }
        let mut u = self.total * u;
        let mut chosen = &self.pieces[self.pieces.len() - 1];
        for piece in &self.pieces {
            if u < piece.measure {
                chosen = piece;
                break;
            }
            u -= piece.measure;
        }
        let p = self.draw(chosen, rng)?;
        let lq = self.log_density(&p);
        lq.is_finite().then_some((p, lq))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::sensing::{AxisBox, BoxWorld};
    use haptic_core::{Point2, Point3};
    use rand::SeedableRng;

    fn sensor_2d() -> FeatureSensor<2> {
        let boxes = vec![
            AxisBox::new(Point2::new(0.0, 0.0), Point2::new(1.0, 0.5)).unwrap(),
            AxisBox::new(Point2::new(1.5, 1.0), Point2::new(2.0, 2.0)).unwrap(),
        ];
        FeatureSensor::new(BoxWorld::new(boxes), 20.0).unwrap()
    }

    fn sensor_3d() -> FeatureSensor<3> {
        let table = AxisBox::new(Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.5, 0.7)).unwrap();
        FeatureSensor::new(BoxWorld::new(vec![table]), 20.0).unwrap()
    }

    /// The mean of `q` at points uniform on `[lo, hi]`, times its volume.
    fn integral<const D: usize>(
        q: &FeatureProposal<'_, D>,
        lo: [f64; D],
        hi: [f64; D],
        n: usize,
        rng: &mut ChaCha8Rng,
    ) -> f64 {
        let volume: f64 = (0..D).map(|i| hi[i] - lo[i]).product();
        let mut sum = 0.0;
        for _ in 0..n {
            let mut p = Point::<D>::origin();
            for i in 0..D {
                p[i] = lo[i] + (hi[i] - lo[i]) * rng.random::<f64>();
            }
            sum += q.log_density(&p).exp();
        }
        sum / n as f64 * volume
    }

    #[test]
    fn densities_integrate_to_one_in_2d_and_3d() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let s2 = sensor_2d();
        for y in [
            [1.0, 1.0, 1.0, 0.0],
            [0.0, 1.0, 1.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ] {
            let q = FeatureProposal::new(&s2, y).unwrap();
            let i = integral(&q, [-0.5, -0.5], [2.5, 2.5], 1_000_000, &mut rng);
            println!("2D {:?}: integral {i}", q.feature());
            assert!((i - 1.0).abs() < 0.03, "{y:?}: {i}");
        }
        let s3 = sensor_3d();
        for (y, solids) in [
            ([1.0, 1.0, 1.0, 0.0], true),
            ([0.0, 1.0, 1.0, 0.0], true),
            ([0.0, 0.0, 1.0, 0.0], true),
            ([0.0, 1.0, 1.0, 0.0], false),
        ] {
            let q = FeatureProposal::new(&s3, y).unwrap().with_solids(solids);
            let i = integral(&q, [-0.3; 3], [1.3, 0.8, 1.0], 2_000_000, &mut rng);
            println!("3D {:?} solids {solids}: integral {i}", q.feature());
            assert!((i - 1.0).abs() < 0.03, "{y:?}: {i}");
        }
    }

    #[test]
    fn draws_are_possible_and_follow_the_density() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let s3 = sensor_3d();
        let q = FeatureProposal::new(&s3, [0.0, 1.0, 1.0, 0.0]).unwrap();
        assert_eq!(q.feature(), Some(Feature::Edge));
        // E_q[f / q] against the uniform integral of f q... of f = q itself: E_q[1] = 1 and
        // E_q[1{x < 0.5} / q] = the support's volume there, estimated by uniform points.
        let n = 100_000;
        let mut near_edges = 0;
        for _ in 0..n {
            let (p, lq) = q.sample(rng.random(), &mut rng).unwrap();
            assert!(q.log_likelihood(&p) > f64::NEG_INFINITY);
            assert!((lq - q.log_density(&p)).abs() < 1e-9);
            assert!(!s3.world().in_solid(p), "{p:?}");
            let d = s3.world().nearest(|b| b.edge_distance(p));
            near_edges += usize::from(d < 3.0 * q.sigma);
        }
        assert!(near_edges as f64 > 0.95 * n as f64, "{near_edges}");
        // The share of draws with x < 0.2 against the integral of q there.
        let mut below = 0.0;
        for _ in 0..n {
            if q.sample(rng.random(), &mut rng).unwrap().0.x < 0.2 {
                below += 1.0;
            }
        }
        let share = below / n as f64;
        let want = integral(&q, [-0.3; 3], [0.2, 0.8, 1.0], 2_000_000, &mut rng);
        println!("share x < 0.2: {share} drawn, {want} integrated");
        assert!((share - want).abs() < 0.02, "{share} {want}");
        let s2 = sensor_2d();
        let q = FeatureProposal::new(&s2, [1.0, 0.9, 0.9, 0.0]).unwrap();
        for _ in 0..10_000 {
            let (p, _) = q.sample(rng.random(), &mut rng).unwrap();
            assert!(q.log_likelihood(&p) > f64::NEG_INFINITY);
            assert!(s2.world().nearest(|b| b.corner_distance(p)) < 6.0 * q.sigma);
        }
    }

    #[test]
    fn air_and_contact_probabilities() {
        let s2 = sensor_2d();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let air = FeatureProposal::new(&s2, [0.0, 0.0, 0.0, 1.0]).unwrap();
        assert_eq!(air.contact_probability(), 0.0);
        assert!(air.sample(rng.random(), &mut rng).is_none() && air.feature().is_none());
        let q = FeatureProposal::new(&s2, [0.1, 0.3, 0.2, 0.7]).unwrap();
        assert_eq!(q.feature(), Some(Feature::Edge));
        assert!((q.contact_probability() - 0.3).abs() < 1e-12);
        assert_eq!(
            FeatureProposal::new(&s2, [1.0, 1.0, 1.0, 0.0])
                .unwrap()
                .contact_probability(),
            1.0
        );
        assert!(FeatureProposal::new(&s2, [0.0; 4]).is_err());
        assert!(FeatureProposal::new(&s2, [f64::NAN, 0.0, 0.0, 1.0]).is_err());
        let empty = FeatureSensor::new(BoxWorld::<2>::default(), 5.0).unwrap();
        let q = FeatureProposal::new(&empty, [1.0, 0.0, 0.0, 0.0]).unwrap();
        assert!(q.sample(rng.random(), &mut rng).is_none() && q.contact_probability() == 0.0);
    }
}
