//! # haptic-policy
//!
//! Search policies driven by beliefs (thesis, chapter 3): belief compression to the most likely
//! position and the entropy, Gaussian mixture models fitted by weighted EM and selected by BIC,
//! Gaussian mixture regression, policies learned from demonstrations, greedy, hybrid and
//! coastal-navigation planners, and the information-seeking planner of the search-and-map job;
//! and reinforcement learning in belief space (chapter 4): a critic learned from
//! demonstrations and the Q-EM actor update. The simulated searches these policies are tried in
//! (the 3D table and power-socket searches, their synthetic teachers, the study statistics) are
//! in the `haptic-sim` crate.
//!
//! ```
//! use haptic_core::{Point3, Vector3};
//! use haptic_policy::{BeliefFeatures, Greedy, Policy, SpeedLaw};
//! use rand::SeedableRng;
//!
//! // Go to a block at (1, 0.5, 0.75): at most 2 cm per step, slowing down within 10 cm of it.
//! let speed = SpeedLaw::new(Point3::new(1.0, 0.5, 0.75), 0.2, 0.005, 0.02)?;
//! let mut greedy = Greedy::new(speed);
//! let belief = BeliefFeatures { map: Point3::new(0.0, 0.5, 0.75), entropy: -3.0 };
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
//! let v = greedy.velocity(&belief, &Vector3::zeros(), &mut rng)?;
//! assert!((v - Vector3::new(0.02, 0.0, 0.0)).norm() < 1e-12);
//! # Ok::<(), haptic_policy::Error>(())
//! ```
//!
//! ## What is here
//! | module | what it holds |
//! |---|---|
//! | [`compress`] | belief compression (section 3.4): modes by mean-shift, a mixture fitted by EM at them, the entropy bound eq. 3.5 and the MAP eq. 3.6 for particle sets; the MAP cell and the entropy for grid beliefs; [`compress::Compress`] for every backend |
//! | [`gmm`] | Gaussian mixture models on nalgebra: weighted EM with k-means++ seeding, BIC selection that reports skipped candidates and a choice at the edge, sampling, conditioning (eq. 3.10), regression (eq. 3.11) with its conditional covariance, validated JSON files |
//! | [`control`] | the GMM policy (section 3.5.3): the direction-weighted expectation (eq. 3.12-3.13) that keeps the current mode, the speed law (eq. 3.14); a direction and a position of their own dimensions |
//! | [`critic`] | the critic and the actor update (section 4.5): a kd-tree, locally weighted regression (eq. 4.3-4.4), fitted policy evaluation (algorithm 4.1), temporal-difference errors (eq. 4.8), Q-EM (eq. 4.19-4.22), the offline actor-critic iteration |
//! | [`coastal`], [`dijkstra`] | the information-gain map (eq. 3.9), coastal navigation (eq. 3.8) by Dijkstra on the grid |
//! | crate root | [`Policy`], [`Greedy`], [`Hybrid`], [`SpeedLaw`], [`Noisy`] (exploration noise) |
//! | [`planner`] | the information-seeking planner of the 2D search-and-map job, for any SLAM belief |
//! | [`lookahead`] | one-step expected-entropy (information-gain) action selection over a weighted, discrete hypothesis set, the environment a [`lookahead::Simulator`] |
//! | [`random`] | standard normals by Box-Muller in a fixed draw order ([`random::normal_pair`], [`random::gaussian3`]): the noise of [`Noisy`] and the draws of [`gmm::Gmm::sample`] |
//!
//! The studies that put them together are in `haptic-sim` (the table search and the socket
//! search, with their teachers and statistics) and run as `examples/table_search.rs`
//! (chapter 3) and `examples/socket_search.rs` (chapter 4), `cargo run --release --example
//! table_search` and `--example socket_search`; their results are in `docs/policies.md`.
//!
//! ## The policy contract
//! A [`Policy`] sees the belief only through its compression, [`BeliefFeatures`] (the most
//! likely position `x_map` and the uncertainty `U`, the entropy in nats; section 3.4), and the
//! current direction of motion, and returns a velocity: the displacement to command for the
//! next control step, in metres. Randomness (a mode drawn when the current one vanishes) comes
//! from the generator passed in. [`Policy::reset`] forgets what a policy keeps between steps of
//! one run (the current mode, the hybrid's switch).

pub mod coastal;
pub mod compress;
pub mod control;
pub mod critic;
pub mod dijkstra;
mod error;
pub mod gmm;
pub mod lookahead;
pub mod planner;
pub mod random;

pub use coastal::{Coastal, InformationGainMap};
pub use error::{Error, Result};
pub use planner::InformationSeeking;

use haptic_core::{Point, Vector};
use rand::Rng;

/// A belief compressed to the features a search policy acts on (thesis, section 3.4): the most
/// likely position and the uncertainty.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct BeliefFeatures<const D: usize> {
    /// The most likely position, `x_map` (eq. 3.6), in world coordinates (metres).
    pub map: Point<D>,
    /// The uncertainty `U`: the entropy of the belief in nats (the upper bound eq. 3.5 for a
    /// particle set, the differential entropy of the histogram for a grid belief).
    pub entropy: f64,
}

/// A search policy: belief features and the current direction in, a velocity out.
pub trait Policy<const D: usize> {
    /// The displacement to command for the next control step (metres), given the compressed
    /// belief and the current direction of motion (a unit vector, or zero before the first
    /// move).
    fn velocity(
        &mut self,
        belief: &BeliefFeatures<D>,
        direction: &Vector<D>,
        rng: &mut dyn Rng,
    ) -> Result<Vector<D>>;

    /// Forgets what the policy keeps between the steps of one run. Call it before a new run.
    fn reset(&mut self) {}
}

impl<const D: usize, P: Policy<D> + ?Sized> Policy<D> for Box<P> {
    fn velocity(
        &mut self,
        belief: &BeliefFeatures<D>,
        direction: &Vector<D>,
        rng: &mut dyn Rng,
    ) -> Result<Vector<D>> {
        (**self).velocity(belief, direction, rng)
    }

    fn reset(&mut self) {
        (**self).reset()
    }
}

/// The speed law, eq. 3.14: the amplitude of the velocity from a proportional controller on
/// the believed distance to the goal, `nu = clamp(K_p * |x_g - x_map|, beta_min, beta_max)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpeedLaw<const D: usize> {
    goal: Point<D>,
    gain: f64,
    min: f64,
    max: f64,
}

impl<const D: usize> SpeedLaw<D> {
    /// A speed law towards `goal` with proportional gain `gain` (positive, per step) and limits
    /// `0 <= min <= max`, `max > 0` (metres per step), all finite.
    pub fn new(goal: Point<D>, gain: f64, min: f64, max: f64) -> Result<Self> {
        if !goal.iter().all(|v| v.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "goal",
                reason: format!("must be finite, got {goal:?}"),
            });
        }
        if !(gain.is_finite() && gain > 0.0) {
            return Err(Error::InvalidParameter {
                name: "gain",
                reason: format!("must be positive and finite, got {gain}"),
            });
        }
        if !(min.is_finite() && max.is_finite() && 0.0 <= min && min <= max && max > 0.0) {
            return Err(Error::InvalidParameter {
                name: "speed limits",
                reason: format!("need 0 <= min <= max, max > 0, finite; got {min} and {max}"),
            });
        }
        Ok(SpeedLaw {
            goal,
            gain,
            min,
            max,
        })
    }

    /// The goal.
    pub fn goal(&self) -> Point<D> {
        self.goal
    }

    /// The largest speed (metres per step).
    pub fn max_speed(&self) -> f64 {
        self.max
    }

    /// The speed for a believed position.
    pub fn speed(&self, map: &Point<D>) -> f64 {
        (self.gain * (self.goal - map).norm()).clamp(self.min, self.max)
    }

    /// `direction` (normalised here; zero stays zero) scaled to the speed at `map`.
    pub fn velocity(&self, direction: &Vector<D>, map: &Point<D>) -> Vector<D> {
        let n = direction.norm();
        if n > 0.0 && n.is_finite() {
            direction * (self.speed(map) / n)
        } else {
            Vector::<D>::zeros()
        }
    }
}

/// The greedy policy: straight from the believed position to the goal, ignoring the
/// uncertainty (section 3.6). Where the believed position is the goal it keeps the current
/// direction, so that it does not stall at a goal it has not reached (with no current
/// direction it stays: the belief says it has arrived).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Greedy<const D: usize> {
    speed: SpeedLaw<D>,
}

impl<const D: usize> Greedy<D> {
    /// A greedy policy with its speed law (which holds the goal).
    pub fn new(speed: SpeedLaw<D>) -> Self {
        Greedy { speed }
    }

    /// The direction from a believed position to the goal (zero at the goal).
    pub fn direction(&self, map: &Point<D>) -> Vector<D> {
        let d = self.speed.goal - map;
        let n = d.norm();
        if n > 1e-12 {
            d / n
        } else {
            Vector::<D>::zeros()
        }
    }
}

impl<const D: usize> Policy<D> for Greedy<D> {
    fn velocity(
        &mut self,
        belief: &BeliefFeatures<D>,
        direction: &Vector<D>,
        _rng: &mut dyn Rng,
    ) -> Result<Vector<D>> {
        let mut d = self.direction(&belief.map);
        if d == Vector::<D>::zeros() {
            d = *direction;
        }
        Ok(self.speed.velocity(&d, &belief.map))
    }
}

/// The hybrid policy (section 3.6): `first` (the GMM policy in the thesis) until the
/// uncertainty falls below a threshold, then `then` (Greedy) for the rest of the run.
#[derive(Clone, Debug, PartialEq)]
pub struct Hybrid<P, Q> {
    first: P,
    then: Q,
    threshold: f64,
    switched: bool,
}

impl<P, Q> Hybrid<P, Q> {
    /// A hybrid that switches from `first` to `then` once the entropy is below `threshold`
    /// (nats, finite).
    pub fn new(first: P, then: Q, threshold: f64) -> Result<Self> {
        if !threshold.is_finite() {
            return Err(Error::InvalidParameter {
                name: "threshold",
                reason: format!("must be finite, got {threshold}"),
            });
        }
        Ok(Hybrid {
            first,
            then,
            threshold,
            switched: false,
        })
    }

    /// Whether the hybrid has switched to its second policy in this run.
    pub fn switched(&self) -> bool {
        self.switched
    }
}

impl<const D: usize, P: Policy<D>, Q: Policy<D>> Policy<D> for Hybrid<P, Q> {
    fn velocity(
        &mut self,
        belief: &BeliefFeatures<D>,
        direction: &Vector<D>,
        rng: &mut dyn Rng,
    ) -> Result<Vector<D>> {
        if !self.switched && belief.entropy < self.threshold {
            self.switched = true;
        }
        if self.switched {
            self.then.velocity(belief, direction, rng)
        } else {
            self.first.velocity(belief, direction, rng)
        }
    }

    fn reset(&mut self) {
        self.switched = false;
        self.first.reset();
        self.then.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::{Point2, Vector2};
    use rand::SeedableRng;

    fn law() -> SpeedLaw<2> {
        SpeedLaw::new(Point2::new(1.0, 0.0), 0.5, 0.01, 0.05).unwrap()
    }

    #[test]
    fn noisy_turns_the_direction_and_keeps_the_speed() {
        use haptic_core::{Point3, Vector3};
        let law = SpeedLaw::new(Point3::new(1.0, 0.0, 0.0), 0.5, 0.01, 0.02).unwrap();
        let belief = BeliefFeatures {
            map: Point3::origin(),
            entropy: 0.0,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let plain = Greedy::new(law)
            .velocity(&belief, &Vector3::zeros(), &mut rng)
            .unwrap();
        let mut still = Noisy::new(Greedy::new(law), 0.0).unwrap();
        assert_eq!(
            still
                .velocity(&belief, &Vector3::zeros(), &mut rng)
                .unwrap(),
            plain
        );
        let mut noisy = Noisy::new(Greedy::new(law), 0.3).unwrap();
        let mut mean_cos = 0.0;
        for _ in 0..2000 {
            let v = noisy
                .velocity(&belief, &Vector3::zeros(), &mut rng)
                .unwrap();
            assert!((v.norm() - plain.norm()).abs() < 1e-12);
            mean_cos += v.dot(&plain) / (plain.norm_squared() * 2000.0);
        }
        // Turned, on average by a clear but moderate angle (about 0.3 rad per axis).
        assert!((0.8..0.98).contains(&mean_cos), "{mean_cos}");
        assert!(Noisy::new(Greedy::new(law), -1.0).is_err());
        assert!(Noisy::new(Greedy::new(law), f64::NAN).is_err());
    }

    #[test]
    fn speed_law_clamps_the_proportional_speed() {
        let s = law();
        assert_eq!(s.speed(&Point2::new(-9.0, 0.0)), 0.05); // 5 m away: capped
        assert!((s.speed(&Point2::new(0.94, 0.0)) - 0.03).abs() < 1e-12); // 6 cm: 0.5 * 0.06
        assert_eq!(s.speed(&Point2::new(1.0, 0.0)), 0.01); // at the goal: the floor
        assert!(SpeedLaw::new(Point2::origin(), 1.0, 0.2, 0.1).is_err());
        assert!(SpeedLaw::new(Point2::origin(), f64::NAN, 0.0, 0.1).is_err());
    }

    #[test]
    fn hybrid_switches_once_and_reset_rearms_it() {
        let away = Greedy::new(SpeedLaw::new(Point2::new(-1.0, 0.0), 1.0, 0.0, 1.0).unwrap());
        let mut h = Hybrid::new(away, Greedy::new(law()), 0.0).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let at = |entropy| BeliefFeatures {
            map: Point2::origin(),
            entropy,
        };
        let v = h.velocity(&at(1.0), &Vector2::zeros(), &mut rng).unwrap();
        assert!(v.x < 0.0 && !h.switched());
        let v = h.velocity(&at(-1.0), &Vector2::zeros(), &mut rng).unwrap();
        assert!(v.x > 0.0 && h.switched());
        // Uncertain again: the switch holds for the rest of the run.
        assert!(h.velocity(&at(5.0), &Vector2::zeros(), &mut rng).unwrap().x > 0.0);
        h.reset();
        assert!(h.velocity(&at(5.0), &Vector2::zeros(), &mut rng).unwrap().x < 0.0);
    }

    #[test]
    fn greedy_keeps_its_direction_at_the_believed_goal() {
        let mut g = Greedy::new(law());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let at_goal = BeliefFeatures {
            map: Point2::new(1.0, 0.0),
            entropy: 0.0,
        };
        let v = g
            .velocity(&at_goal, &Vector2::new(0.0, 1.0), &mut rng)
            .unwrap();
        assert_eq!(v, Vector2::new(0.0, 0.01));
    }
}

/// A policy with exploration noise: the inner policy's velocity plus an isotropic Gaussian
/// of `sd` times its length, scaled back to the inner velocity's length (a random turn of
/// the direction, about `sd` radians for small `sd`, at the same speed). The thesis gathers
/// the Q-Greedy demonstrations with such random perturbations of the greedy velocity
/// (section 4.7.3).
#[derive(Clone, Debug, PartialEq)]
pub struct Noisy<P> {
    inner: P,
    sd: f64,
}

impl<P> Noisy<P> {
    /// The policy `inner` with exploration noise `sd >= 0` (finite). Errors:
    /// `InvalidParameter`.
    pub fn new(inner: P, sd: f64) -> Result<Self> {
        if !(sd.is_finite() && sd >= 0.0) {
            return Err(Error::InvalidParameter {
                name: "sd",
                reason: format!("must be finite and non-negative, got {sd}"),
            });
        }
        Ok(Noisy { inner, sd })
    }
}

impl<P: Policy<3>> Policy<3> for Noisy<P> {
    fn velocity(
        &mut self,
        belief: &BeliefFeatures<3>,
        direction: &Vector<3>,
        rng: &mut dyn Rng,
    ) -> Result<Vector<3>> {
        let v = self.inner.velocity(belief, direction, rng)?;
        let n = v.norm();
        if n.is_nan() || n <= 0.0 || self.sd == 0.0 {
            return Ok(v);
        }
        let turned = v + random::gaussian3(rng, Vector::<3>::repeat(self.sd * n));
        let m = turned.norm();
        Ok(if m > 0.0 { turned * (n / m) } else { v })
    }

    fn reset(&mut self) {
        self.inner.reset()
    }
}
