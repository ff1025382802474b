//! The state a particle carries: [`ParticleState`], with implementations for points in any
//! dimension ([`Point2`](haptic_core::Point2), [`Point3`](haptic_core::Point3)) and for SE(2)
//! poses ([`Isometry2`]), and the tangent vectors the noise and the jitter live in
//! ([`Tangent`]).

use std::f64::consts::PI;
use std::fmt::Debug;

use haptic_core::{Error, Isometry2, Point, Position, Result, Vector, Vector2};
use rand::Rng;

use crate::ParticleConfig;
use crate::normal::Normals;

/// Coordinates of a tangent vector of a state: `[f64; d]` for a tangent space of dimension `d`
/// (the motion noise and the regularisation jitter are drawn in it, and Silverman's bandwidth
/// depends on `d`).
pub trait Tangent: Copy + Send + Sync + Debug + PartialEq + 'static {
    /// The dimension `d`.
    const DIM: usize;

    /// The zero vector.
    fn zero() -> Self;

    /// The coordinates.
    fn as_slice(&self) -> &[f64];

    /// The coordinates, mutably.
    fn as_mut_slice(&mut self) -> &mut [f64];
}

impl<const K: usize> Tangent for [f64; K] {
    const DIM: usize = K;

    fn zero() -> Self {
        [0.0; K]
    }

    fn as_slice(&self) -> &[f64] {
        self
    }

    fn as_mut_slice(&mut self) -> &mut [f64] {
        self
    }
}

/// `sd[k] * n_k` for standard normals `n_k` drawn two per 64-bit word of `rng`, in axis order
/// (an odd last axis takes the first half of a word and drops the second).
#[inline(always)]
pub(crate) fn scaled_normals<T: Tangent, R: Rng + ?Sized>(
    sd: &T,
    normals: Normals,
    rng: &mut R,
) -> T {
    let mut out = T::zero();
    let (o, s) = (out.as_mut_slice(), sd.as_slice());
    let mut k = 0;
    while k + 1 < T::DIM {
        let (a, b) = normals.pair(rng);
        o[k] = s[k] * a;
        o[k + 1] = s[k + 1] * b;
        k += 2;
    }
    if k < T::DIM {
        o[k] = s[k] * normals.pair(rng).0;
    }
    out
}

/// The state of a particle filter whose marginals live on a `D`-dimensional grid: what a
/// particle is, how it moves, how it is jittered and where it lies on the grid.
///
/// A state has a tangent space of dimension `d` ([`Tangent::DIM`], which need not be `D`): the
/// motion noise and the regularisation jitter are vectors of it, and Silverman's bandwidth is
/// `N^(-1/(d+4))`. The filter draws the noise itself (standard normals from its per-chunk
/// streams, scaled per axis by [`noise_sd`](Self::noise_sd)), so a state only says how to apply
/// it. Implemented for points of any dimension (`Point<D>`: the motion is a displacement
/// [`Vector<D>`], the tangent `[f64; D]`) and for SE(2) poses ([`Isometry2`]: see
/// [`heading`]).
///
/// A state of your own, say a point moving at a constant velocity (tangent `(x, y, vx, vy)`,
/// the motion a time step, binned by its position):
///
/// ```
/// use haptic_core::{BayesFilter, Belief, Grid2, GridFrame, Point2, Position, Result, Vector2};
/// use haptic_particle::{ParticleConfig, ParticleFilter, ParticleState};
/// use rand::SeedableRng;
///
/// #[derive(Clone, Copy, Debug, PartialEq)]
/// struct Moving { p: Point2, v: Vector2 }
///
/// impl Position<2> for Moving {
///     fn position(&self) -> Point2 { self.p }
/// }
///
/// impl ParticleState<2> for Moving {
///     type Tangent = [f64; 4];
///     /// A time step in seconds.
///     type Motion = f64;
///
///     fn check_motion(dt: &f64) -> Result<()> {
///         if dt.is_finite() && *dt >= 0.0 { Ok(()) } else {
///             Err(haptic_core::Error::InvalidParameter { name: "dt", reason: format!("{dt}") })
///         }
///     }
///     fn is_still(dt: &f64) -> bool { *dt == 0.0 }
///     fn moved_with_noise(&self, dt: &f64, n: &[f64; 4]) -> Self {
///         let v = self.v + Vector2::new(n[2], n[3]);
///         Moving { p: self.p + v * *dt + Vector2::new(n[0], n[1]), v }
///     }
///     fn jittered(&self, d: &[f64; 4]) -> Self {
///         Moving { p: self.p + Vector2::new(d[0], d[1]), v: self.v + Vector2::new(d[2], d[3]) }
///     }
///     fn is_finite(&self) -> bool {
///         self.p.coords.iter().chain(self.v.iter()).all(|x| x.is_finite())
///     }
///     fn moments<'a>(
///         states: impl Iterator<Item = (&'a Self, f64)> + Clone,
///         total: f64,
///     ) -> (Self, [f64; 4]) {
///         let coords = |s: &Moving| [s.p.x, s.p.y, s.v.x, s.v.y];
///         let (mut m, mut var) = ([0.0; 4], [0.0; 4]);
///         for (s, w) in states.clone() {
///             coords(s).iter().zip(&mut m).for_each(|(c, m)| *m += w / total * c);
///         }
///         for (s, w) in states {
///             let c = coords(s);
///             (0..4).for_each(|k| var[k] += w / total * (c[k] - m[k]).powi(2));
///         }
///         let mean = Moving { p: Point2::new(m[0], m[1]), v: Vector2::new(m[2], m[3]) };
///         (mean, var.map(f64::sqrt))
///     }
/// }
///
/// let frame = GridFrame::new(Grid2::new(10, 10)?, 1.0, Point2::origin())?;
/// let states: Vec<Moving> = (0..1000)
///     .map(|i| Moving { p: Point2::new(1.0, 5.0), v: Vector2::new(1.0 + (i % 3) as f64, 0.0) })
///     .collect();
/// let config = ParticleConfig { motion_sigma: 0.05, ..ParticleConfig::default() };
/// let rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
/// let mut pf = ParticleFilter::from_particles(frame, states, config, rng)?;
/// pf.predict(&2.0)?;
/// // "I am near x = 5": only the particles at speed 2 are.
/// pf.update_log_likelihood(&|s: &Moving| -(s.p.x - 5.0).powi(2) / 0.1)?;
/// assert!((pf.moments().0.v.x - 2.0).abs() < 0.1);
/// assert!((pf.map_estimate().p.x - 5.0).abs() < 0.5);
/// # Ok::<(), haptic_core::Error>(())
/// ```
pub trait ParticleState<const D: usize>: Position<D> + Copy + Send + Sync + Debug {
    /// A tangent vector: `[f64; d]`.
    type Tangent: Tangent;
    /// The control of [`BayesFilter::predict`](haptic_core::BayesFilter::predict).
    type Motion: Copy + Send + Sync + Debug;

    /// Checks a motion before it is applied (finite, say); the error is `predict`'s.
    fn check_motion(motion: &Self::Motion) -> Result<()>;

    /// Whether `motion` moves nothing (a prediction by it with no noise is then skipped and
    /// draws no random numbers). By default no motion is known to be still.
    fn is_still(motion: &Self::Motion) -> bool {
        let _ = motion;
        false
    }

    /// Standard deviation of the motion noise per tangent axis. By default
    /// [`ParticleConfig::motion_sigma`] on every axis.
    fn noise_sd(config: &ParticleConfig<D>) -> Self::Tangent {
        let mut sd = Self::Tangent::zero();
        sd.as_mut_slice().fill(config.motion_sigma);
        sd
    }

    /// The state moved by `motion` with no noise. By default
    /// [`moved_with_noise`](Self::moved_with_noise) with zero noise.
    fn moved(&self, motion: &Self::Motion) -> Self {
        self.moved_with_noise(motion, &Self::Tangent::zero())
    }

    /// The state moved by `motion` perturbed by `noise`, a tangent vector already scaled by
    /// [`noise_sd`](Self::noise_sd).
    fn moved_with_noise(&self, motion: &Self::Motion, noise: &Self::Tangent) -> Self;

    /// The state displaced by a tangent vector (the regularisation jitter).
    fn jittered(&self, delta: &Self::Tangent) -> Self;

    /// Whether every coordinate is finite.
    fn is_finite(&self) -> bool;

    /// The tangent vector from this state to `other`, in the coordinates of
    /// [`jittered`](Self::jittered) (so that `self.jittered(&self.tangent_to(other))` is
    /// `other`, up to rounding): the distance the kernel density of the manifold proposal
    /// measures ([`crate::dual`]). By default the difference of the positions on the first
    /// `min(D, d)` tangent axes and zero on the others: override it for a state with more than
    /// a position. Points give `other - self`, SE(2) poses the world-frame translation and the
    /// heading difference wrapped to `(-pi, pi]`.
    ///
    /// ```
    /// use haptic_core::{Isometry2, Point2, Vector2};
    /// use haptic_particle::ParticleState;
    /// use std::f64::consts::PI;
    ///
    /// assert_eq!(Point2::new(1.0, 2.0).tangent_to(&Point2::new(0.5, 3.0)), [-0.5, 1.0]);
    /// let a = Isometry2::new(Vector2::new(0.0, 0.0), PI - 0.1);
    /// let b = Isometry2::new(Vector2::new(1.0, 0.0), -PI + 0.1);
    /// let t = a.tangent_to(&b);
    /// assert!((t[0] - 1.0).abs() < 1e-12 && (t[2] - 0.2).abs() < 1e-12); // across the wrap
    /// ```
    fn tangent_to(&self, other: &Self) -> Self::Tangent {
        let (a, b) = (self.position(), other.position());
        let mut t = Self::Tangent::zero();
        for (k, v) in t.as_mut_slice().iter_mut().enumerate().take(D) {
            *v = b[k] - a[k];
        }
        t
    }

    /// A finiteness probe that sums cheaply over many states: `0.0` for a finite state and NaN
    /// otherwise (a sum of probes is `0.0` exactly when every state is finite). The motion
    /// passes add one per particle and compare once per chunk. By default from
    /// [`is_finite`](Self::is_finite); points sum `x - x` over their coordinates.
    #[inline(always)]
    fn finite_probe(&self) -> f64 {
        if self.is_finite() { 0.0 } else { f64::NAN }
    }

    /// The weighted mean of the `(state, weight)` pairs of `states` and the weighted standard
    /// deviation about it per tangent axis; the weights are non-negative and sum to `total`
    /// (positive). The iterator is cloned for each pass over the states. The standard
    /// deviations scale the regularisation jitter; the mean is
    /// [`ParticleFilter::moments`](crate::ParticleFilter::moments)' and, over the particles
    /// of the most probable cell, the MAP estimate.
    fn moments<'a>(
        states: impl Iterator<Item = (&'a Self, f64)> + Clone,
        total: f64,
    ) -> (Self, Self::Tangent)
    where
        Self: 'a;
}

/// Points in `D` dimensions: the motion is a displacement, the noise and the jitter are added
/// per axis.
impl<const D: usize> ParticleState<D> for Point<D> {
    type Tangent = [f64; D];
    type Motion = Vector<D>;

    fn check_motion(v: &Vector<D>) -> Result<()> {
        haptic_core::ensure_finite(v, "displacement")
    }

    fn is_still(v: &Vector<D>) -> bool {
        *v == Vector::<D>::zeros()
    }

    #[inline(always)]
    fn moved(&self, v: &Vector<D>) -> Self {
        self + v
    }

    #[inline(always)]
    fn moved_with_noise(&self, v: &Vector<D>, noise: &[f64; D]) -> Self {
        let mut p = self + v;
        for (c, n) in p.coords.iter_mut().zip(noise) {
            *c += n;
        }
        p
    }

    #[inline(always)]
    fn jittered(&self, delta: &[f64; D]) -> Self {
        let mut p = *self;
        for (c, d) in p.coords.iter_mut().zip(delta) {
            *c += d;
        }
        p
    }

    /// Two floating-point operations per axis: `x - x` is zero for every finite `x` and NaN
    /// for infinities and NaN, and NaN stays in a sum.
    #[inline(always)]
    #[expect(
        clippy::eq_op,
        reason = "x - x is the test: 0 when finite, NaN otherwise"
    )]
    fn finite_probe(&self) -> f64 {
        self.coords.iter().fold(0.0, |a, &x| a + (x - x))
    }

    #[inline(always)]
    fn is_finite(&self) -> bool {
        self.finite_probe() == 0.0
    }

    fn moments<'a>(
        states: impl Iterator<Item = (&'a Self, f64)> + Clone,
        total: f64,
    ) -> (Self, [f64; D]) {
        let inv = 1.0 / total;
        let (mut m, mut s) = ([0.0; D], [0.0; D]);
        for (p, w) in states.clone() {
            for k in 0..D {
                m[k] += inv * w * p[k];
            }
        }
        for (p, w) in states {
            for k in 0..D {
                s[k] += inv * w * (p[k] - m[k]).powi(2);
            }
        }
        (Point::from(m), s.map(f64::sqrt))
    }
}

// The angle wrapped to `(-pi, pi]` and the heading of an SE(2) pose in that range live in
// `haptic_core::geometry`, beside `Pose2`, the `(x, y, heading)` view of a pose; the crate
// re-exports them unchanged.
pub use haptic_core::geometry::{heading, wrap_angle};

/// The pose at `(x, y)` with heading `theta` wrapped to `(-pi, pi]` (so that [`heading`] of
/// it is in that range and no rotation drifts off the unit circle: the rotation is recomputed
/// from the angle).
fn pose(x: f64, y: f64, theta: f64) -> Isometry2 {
    Isometry2::new(Vector2::new(x, y), wrap_angle(theta))
}

/// SE(2) poses. The motion is a rigid motion in the body frame, composed on the right:
/// `pose * delta` (move `delta.translation` along the current heading, then turn by
/// `delta`'s angle). The noise is on the tangent `(x, y, theta)` of the body-frame motion:
/// the motion applied is `delta` with its translation plus `(n_x, n_y)` and its angle plus
/// `n_theta`, with standard deviations [`ParticleConfig::motion_sigma`] (metres) on `x` and
/// `y` and [`ParticleConfig::heading_sigma`] (radians) on `theta`. The jitter translates in the
/// world frame by `(d_x, d_y)` and turns by `d_theta`. Headings are wrapped to `(-pi, pi]`
/// after every motion and jitter ([`heading`]). The mean heading is the circular mean, its
/// spread the circular standard deviation `sqrt(-2 ln R)` (at most `pi`), `R` the mean
/// resultant length.
impl ParticleState<2> for Isometry2 {
    type Tangent = [f64; 3];
    type Motion = Isometry2;

    fn check_motion(delta: &Isometry2) -> Result<()> {
        if finite_pose(delta) {
            Ok(())
        } else {
            Err(Error::InvalidParameter {
                name: "motion",
                reason: format!("must be finite, got {delta:?}"),
            })
        }
    }

    fn is_still(delta: &Isometry2) -> bool {
        delta.translation.vector == Vector2::zeros()
            && delta.rotation.re == 1.0
            && delta.rotation.im == 0.0
    }

    fn noise_sd(config: &ParticleConfig<2>) -> [f64; 3] {
        [
            config.motion_sigma,
            config.motion_sigma,
            config.heading_sigma,
        ]
    }

    fn moved(&self, delta: &Isometry2) -> Self {
        let t = self.transform_vector(&delta.translation.vector);
        pose(
            self.translation.x + t.x,
            self.translation.y + t.y,
            self.rotation.angle() + delta.rotation.angle(),
        )
    }

    fn moved_with_noise(&self, delta: &Isometry2, n: &[f64; 3]) -> Self {
        let local = delta.translation.vector + Vector2::new(n[0], n[1]);
        let t = self.transform_vector(&local);
        pose(
            self.translation.x + t.x,
            self.translation.y + t.y,
            self.rotation.angle() + delta.rotation.angle() + n[2],
        )
    }

    fn jittered(&self, d: &[f64; 3]) -> Self {
        pose(
            self.translation.x + d[0],
            self.translation.y + d[1],
            self.rotation.angle() + d[2],
        )
    }

    fn is_finite(&self) -> bool {
        finite_pose(self)
    }

    fn tangent_to(&self, other: &Self) -> [f64; 3] {
        [
            other.translation.x - self.translation.x,
            other.translation.y - self.translation.y,
            wrap_angle(other.rotation.angle() - self.rotation.angle()),
        ]
    }

    fn moments<'a>(
        states: impl Iterator<Item = (&'a Self, f64)> + Clone,
        total: f64,
    ) -> (Self, [f64; 3]) {
        let inv = 1.0 / total;
        let (mut mx, mut my, mut c, mut s) = (0.0, 0.0, 0.0, 0.0);
        for (p, w) in states.clone() {
            let w = inv * w;
            mx += w * p.translation.x;
            my += w * p.translation.y;
            c += w * p.rotation.re;
            s += w * p.rotation.im;
        }
        let (mut vx, mut vy) = (0.0, 0.0);
        for (p, w) in states {
            vx += inv * w * (p.translation.x - mx).powi(2);
            vy += inv * w * (p.translation.y - my).powi(2);
        }
        let r = c.hypot(s).min(1.0);
        let sd_theta = if r > 0.0 {
            (-2.0 * r.ln()).sqrt().min(PI)
        } else {
            PI
        };
        let theta = if r > 0.0 { s.atan2(c) } else { 0.0 };
        (pose(mx, my, theta), [vx.sqrt(), vy.sqrt(), sd_theta])
    }
}

/// Whether a pose's coordinates are finite.
fn finite_pose(p: &Isometry2) -> bool {
    let (t, r) = (&p.translation, &p.rotation);
    [t.x, t.y, r.re, r.im].iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::{Point2, Point3, Vector3};
    use std::f64::consts::TAU;

    #[test]
    fn headings_are_core_s_wrapped_angles() {
        // `wrap_angle` and `heading` are haptic-core's (tested there); the re-export is theirs.
        assert_eq!(wrap_angle(-PI), PI);
        assert_eq!(heading(&Isometry2::new(Vector2::zeros(), -PI)), PI);
        let p = haptic_core::geometry::Pose2::from(Isometry2::new(Vector2::new(1.0, 2.0), 3.5));
        assert_eq!(
            p.heading,
            heading(&Isometry2::new(Vector2::new(1.0, 2.0), 3.5))
        );
        assert!((p.heading - (3.5 - TAU)).abs() < 1e-12);
    }

    #[test]
    fn se2_motion_is_composed_in_the_body_frame() {
        // Facing +y, one metre forward then a quarter turn left: at (1, 3) facing -x.
        let p = Isometry2::new(Vector2::new(1.0, 2.0), PI / 2.0);
        let delta = Isometry2::new(Vector2::new(1.0, 0.0), PI / 2.0);
        let q = p.moved(&delta);
        let want = p * delta;
        assert!((q.translation.vector - want.translation.vector).norm() < 1e-12);
        assert!((heading(&q) - PI).abs() < 1e-12);
        // Noise in the body frame: a sideways error of 0.5 m is along -x when facing +y.
        let q = p.moved_with_noise(&Isometry2::identity(), &[0.0, 0.5, 0.1]);
        assert!((q.translation.vector - Vector2::new(0.5, 2.0)).norm() < 1e-12);
        assert!((heading(&q) - (PI / 2.0 + 0.1)).abs() < 1e-12);
        // Across the wrap.
        let q = Isometry2::new(Vector2::zeros(), 3.0).moved(&Isometry2::new(Vector2::zeros(), 0.5));
        assert!((heading(&q) - (3.5 - TAU)).abs() < 1e-12);
        assert!(Isometry2::is_still(&Isometry2::identity()));
        assert!(!Isometry2::is_still(&delta));
    }

    #[test]
    fn se2_moments_use_the_circular_mean() {
        let ps = [
            Isometry2::new(Vector2::new(0.0, 0.0), PI - 0.1),
            Isometry2::new(Vector2::new(2.0, 0.0), -PI + 0.1),
        ];
        let (m, sd) = Isometry2::moments(ps.iter().zip([1.0, 1.0]), 2.0);
        assert!((heading(&m) - PI).abs() < 1e-12, "{}", heading(&m));
        assert!((m.translation.x - 1.0).abs() < 1e-15 && (sd[0] - 1.0).abs() < 1e-15);
        // R = cos(0.1): sd = sqrt(-2 ln cos 0.1), close to 0.1.
        assert!((sd[2] - (-2.0 * 0.1f64.cos().ln()).sqrt()).abs() < 1e-12);
        // Opposite headings: no direction, the spread capped at pi.
        let ps = [
            Isometry2::new(Vector2::zeros(), 0.0),
            Isometry2::new(Vector2::zeros(), PI),
        ];
        assert_eq!(Isometry2::moments(ps.iter().zip([1.0, 1.0]), 2.0).1[2], PI);
    }

    #[test]
    fn points_move_jitter_and_check_finiteness() {
        let p = Point3::new(1.0, 2.0, 3.0);
        assert_eq!(
            p.moved_with_noise(&Vector3::new(0.5, 0.0, -1.0), &[0.25, 0.0, 0.0]),
            Point3::new(1.75, 2.0, 2.0)
        );
        assert_eq!(p.jittered(&[0.0, 0.0, 1.0]), Point3::new(1.0, 2.0, 4.0));
        assert!(p.is_finite());
        assert!(!Point2::new(f64::INFINITY, 0.0).is_finite());
        assert!(!Point2::new(0.0, f64::NAN).is_finite());
        assert!(Point3::is_still(&Vector3::zeros()));
        let ps = [Point2::new(0.0, 1.0), Point2::new(2.0, 1.0)];
        let (m, sd) = Point2::moments(ps.iter().zip([1.0, 3.0]), 4.0);
        assert_eq!(m, Point2::new(1.5, 1.0));
        assert!((sd[0] - 0.75f64.sqrt()).abs() < 1e-15 && sd[1] == 0.0);
    }

    #[test]
    fn odd_tangents_take_half_a_word_for_the_last_axis() {
        use rand::SeedableRng;
        let mut a = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut b = a.clone();
        let n = Normals::new();
        let three: [f64; 3] = scaled_normals(&[1.0, 2.0, 3.0], n, &mut a);
        let (x, y) = n.pair(&mut b);
        let (z, _) = n.pair(&mut b);
        assert_eq!(three, [x, 2.0 * y, 3.0 * z]);
    }
}
