//! The GMM policy (thesis, section 3.5.3): a mixture over `(direction, believed position,
//! uncertainty)` conditioned on the belief (eq. 3.10) and read out by a direction-weighted
//! expectation (eq. 3.12-3.13) that keeps to the current mode.
//!
//! ## One control step
//! 1. Condition the mixture on `(x_map, U)`: conditional weights `pi_k` (in log space, so a
//!    belief far from every component still has a winner: the nearest one) and conditional
//!    means `mu_k` of the direction.
//! 2. Choose the reference direction `r`:
//!    - at the start of a run (a zero current direction), a mode `m` is drawn from the
//!      conditional weights (fig. 3.7: "initially through sampling the conditional") and
//!      `r = mu_m / |mu_m|`;
//!    - when the tracked mode vanishes (its conditional weight is below
//!      [`ControlConfig::vanish_threshold`], because the position or the uncertainty changed),
//!      a new mode is drawn the same way and `r` is its direction;
//!    - otherwise `r` is the current direction of motion.
//! 3. Weigh every component by its agreement with `r`,
//!    `alpha_k = pi_k exp(-acos(<r, mu_k / |mu_k|>))` (eq. 3.12; a zero mean counts as
//!    orthogonal), normalise (log space), and take `sum_k alpha_k mu_k` (eq. 3.13),
//!    re-normalised to a unit direction (if it is zero: the direction of the dominant
//!    component).
//! 4. The tracked mode becomes the component of largest `alpha`.
//! 5. The velocity is the [`SpeedLaw`] (eq. 3.14) applied to that direction.
//!
//! Randomness comes only from the generator passed to [`Policy::velocity`];
//! [`Policy::reset`] forgets the tracked mode.
//!
//! ## Dimensions
//! The direction and the believed position need not have the same dimension: a
//! [`GmmPolicy<D, P>`] holds a mixture over `[direction (D), position (P), U (1)]` and
//! conditions on the last `P + 1` dimensions; the steps above never mix the two (the
//! alignment of eq. 3.12 and the expectation of eq. 3.13 are in the `D` dimensions of the
//! direction, the speed law in the `P` of the position). `P` defaults to `D`, and only then is
//! the policy a [`Policy<D>`] (whose belief and velocity share one dimension) built by
//! [`GmmPolicy::new`]; with `P != D`, build it by [`GmmPolicy::with_dimensions`] (or
//! [`GmmPolicy::fit`]) and call [`GmmPolicy::next_velocity`] (a velocity in `D` dimensions) or
//! [`GmmPolicy::direction`]: a planar direction, say, steered by a 3D position.
//!
//! ```
//! use haptic_core::{Point3, Vector2};
//! use haptic_policy::control::{ControlConfig, GmmPolicy};
//! use haptic_policy::gmm::Gmm;
//! use haptic_policy::{BeliefFeatures, SpeedLaw};
//! use nalgebra::{DMatrix, DVector};
//! use rand::SeedableRng;
//!
//! // Go +x in the plane, wherever the hand is in 3D: `[dx, dy, x, y, z, U]`.
//! let mean = DVector::from_vec(vec![1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
//! let gmm = Gmm::new(vec![1.0], vec![mean], vec![DMatrix::identity(6, 6) * 0.01])?;
//! let speed = SpeedLaw::new(Point3::new(1.0, 0.0, 0.0), 1.0, 0.01, 0.01)?;
//! let mut policy = GmmPolicy::<2, 3>::with_dimensions(gmm, speed, ControlConfig::default())?;
//! let belief = BeliefFeatures { map: Point3::new(0.0, 0.0, 0.5), entropy: 0.0 };
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
//! let v = policy.next_velocity(&belief, &Vector2::zeros(), &mut rng)?;
//! assert!((v - Vector2::new(0.01, 0.0)).norm() < 1e-12);
//! # Ok::<(), haptic_policy::Error>(())
//! ```

use crate::error::{Error, Result};
use crate::gmm::{
    BicReport, BicSelection, Conditioner, EmConfig, Gmm, Samples, select_by_bic,
    select_by_bic_bracketed,
};
use crate::{BeliefFeatures, Policy, SpeedLaw};
use haptic_core::Vector;
use rand::{Rng, RngExt};

/// Parameters of the mode tracking of a [`GmmPolicy`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlConfig {
    /// A tracked mode whose conditional weight falls below this has vanished, and a new one is
    /// drawn (in `[0, 1)`; zero never redraws).
    pub vanish_threshold: f64,
}

impl Default for ControlConfig {
    /// A mode vanishes below a conditional weight of `0.01`.
    fn default() -> Self {
        ControlConfig {
            vanish_threshold: 0.01,
        }
    }
}

impl ControlConfig {
    /// Checks the range of the threshold.
    pub fn validate(&self) -> Result<()> {
        if !(self.vanish_threshold.is_finite() && (0.0..1.0).contains(&self.vanish_threshold)) {
            return Err(Error::InvalidParameter {
                name: "vanish_threshold",
                reason: format!("must be in [0, 1), got {}", self.vanish_threshold),
            });
        }
        Ok(())
    }
}

/// The GMM policy of section 3.5.3 with a direction in `D` dimensions and a believed position
/// in `P` (by default `D`): a [`Gmm`] over
/// `[direction (D), believed position (P), uncertainty U (1)]`, conditioned on the last
/// `P + 1` dimensions at every step (module docs), and a speed law on the position.
#[derive(Clone, Debug)]
pub struct GmmPolicy<const D: usize, const P: usize = D> {
    gmm: Gmm,
    conditioner: Conditioner,
    speed: SpeedLaw<P>,
    config: ControlConfig,
    mode: Option<usize>,
    given: Vec<f64>,
    alpha: Vec<f64>,
    units: Vec<Vector<D>>,
}

fn check_belief<const P: usize>(belief: &BeliefFeatures<P>) -> Result<()> {
    if !(belief.map.iter().all(|v| v.is_finite()) && belief.entropy.is_finite()) {
        return Err(Error::InvalidData {
            what: "GMM policy",
            reason: format!("non-finite belief {belief:?}"),
        });
    }
    Ok(())
}

fn unit<const D: usize>(v: &Vector<D>) -> Vector<D> {
    let n = v.norm();
    if n > 0.0 && n.is_finite() {
        v / n
    } else {
        Vector::<D>::zeros()
    }
}

/// Index drawn with probability proportional to `weights` (non-negative, positive sum).
fn draw(weights: &[f64], rng: &mut dyn Rng) -> usize {
    let total: f64 = weights.iter().sum();
    let u = rng.random::<f64>() * total;
    let mut acc = 0.0;
    let mut last = 0;
    for (i, &w) in weights.iter().enumerate() {
        if w > 0.0 {
            last = i;
            acc += w;
            if acc > u {
                return i;
            }
        }
    }
    last
}

impl<const D: usize> GmmPolicy<D, D> {
    /// A policy from a mixture of dimension `2 D + 1` (`[direction, position, U]`), a speed
    /// law and the mode-tracking configuration: the direction and the position of the same
    /// dimension `D`. [`GmmPolicy::with_dimensions`] for the general case, whose errors it
    /// has.
    pub fn new(gmm: Gmm, speed: SpeedLaw<D>, config: ControlConfig) -> Result<Self> {
        Self::with_dimensions(gmm, speed, config)
    }
}

impl<const D: usize, const P: usize> GmmPolicy<D, P> {
    /// A policy with a direction in `D` dimensions and a believed position in `P` (the type's
    /// parameters, which may differ: `GmmPolicy::<2, 3>::with_dimensions(..)`), from a
    /// mixture of dimension `D + P + 1` (`[direction, position, U]`), a speed law on the
    /// position and the mode-tracking configuration. Errors (`InvalidParameter`) on `D = 0`, a
    /// mixture of another dimension or a bad configuration; `Singular` if a component's
    /// `[position, U]` block is not positive definite.
    pub fn with_dimensions(gmm: Gmm, speed: SpeedLaw<P>, config: ControlConfig) -> Result<Self> {
        config.validate()?;
        if D == 0 {
            return Err(Error::InvalidParameter {
                name: "D",
                reason: "the direction needs at least one dimension".into(),
            });
        }
        if gmm.dim() != D + P + 1 {
            return Err(Error::InvalidParameter {
                name: "gmm",
                reason: format!(
                    "a policy with a direction in {D} dimensions and a position in {P} needs a \
                     mixture of dimension {D} + {P} + 1 = {}, got {}",
                    D + P + 1,
                    gmm.dim()
                ),
            });
        }
        let given: Vec<usize> = (D..D + P + 1).collect();
        let output: Vec<usize> = (0..D).collect();
        let conditioner = Conditioner::with_output(&gmm, &given, &output)?;
        let k = gmm.len();
        Ok(GmmPolicy {
            gmm,
            conditioner,
            speed,
            config,
            mode: None,
            given: vec![0.0; P + 1],
            alpha: vec![0.0; k],
            units: vec![Vector::<D>::zeros(); k],
        })
    }

    /// Fits the policy to demonstrations `(direction, belief features)`: the directions are
    /// normalised (a zero or non-finite one is an error), the mixture over
    /// `[direction, x_map, U]` is selected by BIC among `candidates` ([`select_by_bic`], with
    /// the per-sample `weights`; candidates the data cannot support are skipped), and the
    /// policy built with the default [`ControlConfig`]. Returns the policy and the report of
    /// the selection: every `(K, BIC)` in [`BicReport::scores`], the candidates skipped, and
    /// whether the choice is at the edge of the candidates ([`BicReport::at_edge`]).
    pub fn fit(
        samples: &[(Vector<D>, BeliefFeatures<P>)],
        weights: Option<&[f64]>,
        candidates: &[usize],
        config: &EmConfig,
        speed: SpeedLaw<P>,
        rng: &mut dyn Rng,
    ) -> Result<(Self, BicReport)> {
        Self::fit_by(samples, speed, |s| {
            select_by_bic(s, weights, candidates, config, rng)
        })
    }

    /// [`GmmPolicy::fit`] with [`select_by_bic_bracketed`]: the candidates widened until BIC's
    /// choice is interior, each fitted from its own stream and the best of `restarts`
    /// seedings.
    pub fn fit_bracketed(
        samples: &[(Vector<D>, BeliefFeatures<P>)],
        weights: Option<&[f64]>,
        candidates: &[usize],
        config: &EmConfig,
        restarts: usize,
        speed: SpeedLaw<P>,
        rng: &mut dyn Rng,
    ) -> Result<(Self, BicReport)> {
        Self::fit_by(samples, speed, |s| {
            select_by_bic_bracketed(s, weights, candidates, config, restarts, rng)
        })
    }

    /// The policy of the mixture that `select` chooses over the demonstrations' rows
    /// `[direction, x_map, U]` (the directions normalised).
    fn fit_by(
        samples: &[(Vector<D>, BeliefFeatures<P>)],
        speed: SpeedLaw<P>,
        select: impl FnOnce(Samples<'_>) -> Result<BicSelection>,
    ) -> Result<(Self, BicReport)> {
        let data = Self::fit_data(samples)?;
        Self::selected(select(Samples::new(&data, D + P + 1)?)?, speed)
    }

    /// The policy of a selected mixture, with the default [`ControlConfig`], and the report.
    fn selected(selection: BicSelection, speed: SpeedLaw<P>) -> Result<(Self, BicReport)> {
        let BicSelection { gmm, report } = selection;
        Ok((
            Self::with_dimensions(gmm, speed, ControlConfig::default())?,
            report,
        ))
    }

    /// The rows `[direction / |direction|, x_map, U]` of the fits; a zero or non-finite
    /// direction, or a bad belief, is an error.
    fn fit_data(samples: &[(Vector<D>, BeliefFeatures<P>)]) -> Result<Vec<f64>> {
        let mut data = Vec::with_capacity(samples.len().saturating_mul(D + P + 1));
        for (i, (dir, belief)) in samples.iter().enumerate() {
            let n = dir.norm();
            if !(n > 0.0 && n.is_finite()) {
                return Err(Error::InvalidData {
                    what: "GMM policy fit",
                    reason: format!("direction {i} is {:?}", dir.as_slice()),
                });
            }
            check_belief(belief)?;
            data.extend((dir / n).iter());
            data.extend(belief.map.iter());
            data.push(belief.entropy);
        }
        Ok(data)
    }

    /// The same policy with another mode-tracking configuration.
    pub fn with_config(mut self, config: ControlConfig) -> Result<Self> {
        config.validate()?;
        self.config = config;
        Ok(self)
    }

    /// The mixture.
    pub fn gmm(&self) -> &Gmm {
        &self.gmm
    }

    /// The speed law.
    pub fn speed(&self) -> SpeedLaw<P> {
        self.speed
    }

    /// The mode-tracking configuration.
    pub fn config(&self) -> ControlConfig {
        self.config
    }

    /// The tracked mode (a component of the mixture), if any.
    pub fn mode(&self) -> Option<usize> {
        self.mode
    }

    /// Forgets the tracked mode: call it before a new run. With `P = D` this is
    /// [`Policy::reset`].
    pub fn forget_mode(&mut self) {
        self.mode = None;
    }

    fn fill_given(&mut self, belief: &BeliefFeatures<P>) -> Result<()> {
        check_belief(belief)?;
        self.given[..P].copy_from_slice(belief.map.coords.as_slice());
        self.given[P] = belief.entropy;
        Ok(())
    }

    /// The modes of the conditional at a belief (for vector fields, fig. 3.12): the unit
    /// directions of the conditional means with their conditional weights (eq. 3.10, not
    /// re-weighted by eq. 3.12), the `count` most likely first.
    pub fn modes(
        &mut self,
        belief: &BeliefFeatures<P>,
        count: usize,
    ) -> Result<Vec<(Vector<D>, f64)>> {
        self.fill_given(belief)?;
        let c = self.conditioner.condition(&self.given)?;
        let mut out: Vec<(Vector<D>, f64)> = (0..c.len())
            .map(|k| {
                (
                    unit(&Vector::<D>::from_column_slice(c.mean(k))),
                    c.weights()[k],
                )
            })
            .collect();
        out.sort_by(|a, b| b.1.total_cmp(&a.1));
        out.truncate(count);
        Ok(out)
    }

    /// The unit direction of the next step (module docs, steps 1-4), updating the tracked
    /// mode.
    pub fn direction(
        &mut self,
        belief: &BeliefFeatures<P>,
        current: &Vector<D>,
        rng: &mut dyn Rng,
    ) -> Result<Vector<D>> {
        if !current.iter().all(|v| v.is_finite()) {
            return Err(Error::InvalidData {
                what: "GMM policy",
                reason: format!("non-finite direction {:?}", current.as_slice()),
            });
        }
        self.fill_given(belief)?;
        let c = self.conditioner.condition(&self.given)?;
        for (k, u) in self.units.iter_mut().enumerate() {
            *u = unit(&Vector::<D>::from_column_slice(c.mean(k)));
        }
        let weights = c.weights();
        let current = unit(current);
        let vanished = self
            .mode
            .is_some_and(|m| weights[m] < self.config.vanish_threshold);
        let mut reference = current;
        if current == Vector::<D>::zeros() || vanished {
            let m = draw(weights, rng);
            self.mode = Some(m);
            if self.units[m] != Vector::<D>::zeros() {
                reference = self.units[m];
            }
        }
        // eq. 3.12 in log space.
        let mut best = f64::NEG_INFINITY;
        for (k, a) in self.alpha.iter_mut().enumerate() {
            let cos = reference.dot(&self.units[k]).clamp(-1.0, 1.0);
            *a = c.log_weights()[k] - cos.acos();
            best = best.max(*a);
        }
        let mut total = 0.0;
        let mut top = (f64::NEG_INFINITY, 0);
        for (k, a) in self.alpha.iter_mut().enumerate() {
            if *a > top.0 {
                top = (*a, k);
            }
            *a = (*a - best).exp();
            total += *a;
        }
        // eq. 3.13.
        let mut out = Vector::<D>::zeros();
        for (k, a) in self.alpha.iter().enumerate() {
            out += Vector::<D>::from_column_slice(c.mean(k)) * (a / total);
        }
        self.mode = Some(top.1);
        let n = out.norm();
        Ok(if n > 1e-12 * (1.0 + out.amax()) && n.is_finite() {
            out / n
        } else {
            self.units[top.1]
        })
    }

    /// The velocity of the next step: the unit [`direction`](Self::direction) (in `D`
    /// dimensions) scaled to the speed of the speed law at the believed position (in `P`),
    /// as [`SpeedLaw::velocity`] does. With `P = D` this is [`Policy::velocity`].
    pub fn next_velocity(
        &mut self,
        belief: &BeliefFeatures<P>,
        current: &Vector<D>,
        rng: &mut dyn Rng,
    ) -> Result<Vector<D>> {
        let d = self.direction(belief, current, rng)?;
        // `SpeedLaw::velocity`, with the direction and the position of their own dimensions.
        let n = d.norm();
        Ok(if n > 0.0 && n.is_finite() {
            d * (self.speed.speed(&belief.map) / n)
        } else {
            Vector::<D>::zeros()
        })
    }
}

impl<const D: usize> Policy<D> for GmmPolicy<D, D> {
    fn velocity(
        &mut self,
        belief: &BeliefFeatures<D>,
        direction: &Vector<D>,
        rng: &mut dyn Rng,
    ) -> Result<Vector<D>> {
        self.next_velocity(belief, direction, rng)
    }

    fn reset(&mut self) {
        self.forget_mode()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gmm::tests::normal;
    use haptic_core::{Point2, Vector2};
    use nalgebra::{DMatrix, DVector};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn comp(dir: [f64; 2], pos: [f64; 2], u: f64) -> DVector<f64> {
        DVector::from_vec(vec![dir[0], dir[1], pos[0], pos[1], u])
    }

    fn cov() -> DMatrix<f64> {
        DMatrix::from_diagonal(&DVector::from_vec(vec![0.01, 0.01, 1.0, 1.0, 1.0]))
    }

    fn law() -> SpeedLaw<2> {
        SpeedLaw::new(Point2::new(10.0, 10.0), 1.0, 0.01, 0.01).unwrap()
    }

    fn at(x: f64, y: f64) -> BeliefFeatures<2> {
        BeliefFeatures {
            map: Point2::new(x, y),
            entropy: 0.0,
        }
    }

    /// Two opposite modes (+x, -x) of equal weight at the origin; near (8, 0) only +y and -y.
    fn opposite() -> Gmm {
        opposite_weighted([0.25; 4])
    }

    fn opposite_weighted(weights: [f64; 4]) -> Gmm {
        Gmm::new(
            weights.to_vec(),
            vec![
                comp([1.0, 0.0], [0.0, 0.0], 0.0),
                comp([-1.0, 0.0], [0.0, 0.0], 0.0),
                comp([0.0, 1.0], [8.0, 0.0], 0.0),
                comp([0.0, -1.0], [8.0, 0.0], 0.0),
            ],
            vec![cov(); 4],
        )
        .unwrap()
    }

    #[test]
    fn keeps_the_current_mode_between_equal_opposite_modes() {
        let mut p = GmmPolicy::new(opposite(), law(), ControlConfig::default()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for sign in [1.0, -1.0] {
            p.reset();
            let mut dir = Vector2::new(sign, 0.0);
            for _ in 0..20 {
                let v = p.velocity(&at(0.0, 0.0), &dir, &mut rng).unwrap();
                dir = v / v.norm();
                assert!((dir - Vector2::new(sign, 0.0)).norm() < 1e-3, "{dir:?}");
            }
            assert_eq!(p.mode(), Some(if sign > 0.0 { 0 } else { 1 }));
        }
    }

    #[test]
    fn the_start_samples_the_conditional() {
        let mut p = GmmPolicy::new(opposite(), law(), ControlConfig::default()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut plus = 0;
        for _ in 0..400 {
            p.reset();
            let d = p
                .direction(&at(0.0, 0.0), &Vector2::zeros(), &mut rng)
                .unwrap();
            assert!(d.x.abs() > 0.999, "{d:?}");
            plus += usize::from(d.x > 0.0);
        }
        assert!((160..240).contains(&plus), "{plus}");
    }

    #[test]
    fn draws_a_new_mode_when_the_current_one_vanishes() {
        // At (8, 0), +y is likelier than -y (0.3 against 0.2).
        let g = opposite_weighted([0.25, 0.25, 0.3, 0.2]);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut p = GmmPolicy::new(g.clone(), law(), ControlConfig::default()).unwrap();
        let mut seen = [0; 2];
        for _ in 0..100 {
            p.reset();
            let d = p
                .direction(&at(0.0, 0.0), &Vector2::new(1.0, 0.0), &mut rng)
                .unwrap();
            assert!(d.x > 0.999);
            // The belief jumps to (8, 0): +x has vanished; a mode of +-y is drawn.
            let d = p.direction(&at(8.0, 0.0), &d, &mut rng).unwrap();
            assert!(d.y.abs() > 0.999, "{d:?}");
            seen[usize::from(d.y > 0.0)] += 1;
            // It is kept from there on.
            let again = p.direction(&at(8.0, 0.0), &d, &mut rng).unwrap();
            assert!((again - d).norm() < 1e-6);
        }
        assert!(seen[0] > 20 && seen[1] > 20, "{seen:?}");
        // Never redrawing, the expectation weighted by +x always follows the likelier +y.
        let mut never = GmmPolicy::new(g, law(), ControlConfig::default())
            .unwrap()
            .with_config(ControlConfig {
                vanish_threshold: 0.0,
            })
            .unwrap();
        for _ in 0..50 {
            never.reset();
            never
                .direction(&at(0.0, 0.0), &Vector2::new(1.0, 0.0), &mut rng)
                .unwrap();
            let d = never
                .direction(&at(8.0, 0.0), &Vector2::new(1.0, 0.0), &mut rng)
                .unwrap();
            assert!(d.y > 0.999, "{d:?}");
        }
    }

    #[test]
    fn far_beliefs_and_bad_input() {
        let mut p = GmmPolicy::new(opposite(), law(), ControlConfig::default()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // Far beyond (8, 0): the +-y components are the nearest and win.
        let d = p
            .direction(&at(1e3, 0.0), &Vector2::zeros(), &mut rng)
            .unwrap();
        assert!(d.y.abs() > 0.999, "{d:?}");
        assert!(
            p.velocity(&at(f64::NAN, 0.0), &Vector2::zeros(), &mut rng)
                .is_err()
        );
        assert!(
            p.velocity(&at(0.0, 0.0), &Vector2::new(f64::INFINITY, 0.0), &mut rng)
                .is_err()
        );
        let g3 = Gmm::new(
            vec![1.0],
            vec![DVector::zeros(3)],
            vec![DMatrix::identity(3, 3)],
        )
        .unwrap();
        assert!(GmmPolicy::new(g3, law(), ControlConfig::default()).is_err());
        assert!(
            ControlConfig {
                vanish_threshold: 1.0
            }
            .validate()
            .is_err()
        );
        let modes = p.modes(&at(8.0, 0.0), 3).unwrap();
        assert_eq!(modes.len(), 3);
        assert!(modes[0].1 >= modes[1].1 && modes[1].1 >= modes[2].1);
        assert!(modes[0].0.y.abs() > 0.999 && modes[1].0.y.abs() > 0.999);
    }

    #[test]
    fn a_planar_direction_steered_by_a_3d_position() {
        use haptic_core::Point3;
        // `[dx, dy, x, y, z, U]`: +x near the floor (z = 0), +y up at z = 5, wherever (x, y).
        let comp =
            |dir: [f64; 2], z: f64| DVector::from_vec(vec![dir[0], dir[1], 0.0, 0.0, z, 0.0]);
        let cov = DMatrix::from_diagonal(&DVector::from_vec(vec![0.01, 0.01, 1.0, 1.0, 1.0, 1.0]));
        let g = Gmm::new(
            vec![0.5, 0.5],
            vec![comp([1.0, 0.0], 0.0), comp([0.0, 1.0], 5.0)],
            vec![cov; 2],
        )
        .unwrap();
        // The speed law on the 3D position: 0.5 per metre to (0, 0, 0.06), between 0 and 1.
        let speed = SpeedLaw::new(Point3::new(0.0, 0.0, 0.06), 0.5, 0.0, 1.0).unwrap();
        let mut p =
            GmmPolicy::<2, 3>::with_dimensions(g.clone(), speed, ControlConfig::default()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let at3 = |z: f64| BeliefFeatures {
            map: Point3::new(0.0, 0.0, z),
            entropy: 0.0,
        };
        let v = p
            .next_velocity(&at3(0.0), &Vector2::zeros(), &mut rng)
            .unwrap();
        assert!((v - Vector2::new(0.03, 0.0)).norm() < 1e-6, "{v:?}"); // 0.5 * 6 cm, along +x
        p.forget_mode();
        let d = p.direction(&at3(5.0), &Vector2::zeros(), &mut rng).unwrap();
        assert!(d.y > 0.999, "{d:?}");
        let modes = p.modes(&at3(5.0), 2).unwrap();
        assert!(modes[0].1 > 0.99 && modes[0].0.y > 0.999);
        assert_eq!(p.speed(), speed);
        // The mixture must be of dimension 2 + 3 + 1 = 6; a direction needs a dimension.
        let err = GmmPolicy::<2, 2>::with_dimensions(g.clone(), law(), ControlConfig::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("2 + 2 + 1 = 5, got 6"), "{err}");
        assert!(
            GmmPolicy::<1, 3>::with_dimensions(g.clone(), speed, ControlConfig::default()).is_err()
        );
        assert!(GmmPolicy::<3, 2>::with_dimensions(g, law(), ControlConfig::default()).is_ok());
        let g1 = Gmm::new(
            vec![1.0],
            vec![DVector::zeros(4)],
            vec![DMatrix::identity(4, 4)],
        )
        .unwrap();
        assert!(GmmPolicy::<0, 3>::with_dimensions(g1, speed, ControlConfig::default()).is_err());

        // Fitted from planar demonstrations in 3D: +x below z = 0.5, +y above.
        let mut samples = Vec::new();
        for _ in 0..1200 {
            let (x, y, z, u): (f64, f64, f64, f64) =
                (rng.random(), rng.random(), rng.random(), rng.random());
            let base = if z < 0.5 {
                0.0
            } else {
                std::f64::consts::FRAC_PI_2
            };
            let a = base + 0.05 * normal(&mut rng);
            samples.push((
                Vector2::new(a.cos(), a.sin()),
                BeliefFeatures {
                    map: Point3::new(x, y, z),
                    entropy: u,
                },
            ));
        }
        let cfg = EmConfig::new(1, 100, 1e-6, 1e-6).unwrap();
        let (mut fitted, report) =
            GmmPolicy::fit(&samples, None, &[1, 2, 4], &cfg, speed, &mut rng).unwrap();
        assert_eq!(fitted.gmm().dim(), 6);
        assert!(report.chosen >= 2, "{report:?}");
        for (z, want) in [
            (0.15, Vector2::new(1.0, 0.0)),
            (0.85, Vector2::new(0.0, 1.0)),
        ] {
            fitted.forget_mode();
            let b = BeliefFeatures {
                map: Point3::new(0.5, 0.5, z),
                entropy: 0.5,
            };
            let d = fitted.direction(&b, &Vector2::zeros(), &mut rng).unwrap();
            assert!(d.dot(&want) > 0.98, "at z = {z}: {d:?}");
        }
    }

    #[test]
    fn the_same_dimension_policy_is_the_policy_trait() {
        // `GmmPolicy<D>` is `GmmPolicy<D, D>`: the inherent velocity and the trait's agree bit
        // for bit on the same stream.
        let mut a = GmmPolicy::new(opposite(), law(), ControlConfig::default()).unwrap();
        let mut b: GmmPolicy<2> = a.clone();
        let (mut ra, mut rb) = (ChaCha8Rng::seed_from_u64(6), ChaCha8Rng::seed_from_u64(6));
        let (mut da, mut db) = (Vector2::zeros(), Vector2::zeros());
        for step in 0..20 {
            let belief = at(0.4 * step as f64, 0.0);
            let va = a.next_velocity(&belief, &da, &mut ra).unwrap();
            let vb = Policy::velocity(&mut b, &belief, &db, &mut rb).unwrap();
            assert_eq!(va, vb);
            (da, db) = (va / va.norm(), vb / vb.norm());
        }
    }

    #[test]
    fn a_fitted_policy_reproduces_a_known_direction_field() {
        // Left half: go +x; right half: go +y, with 3 degrees of angular noise.
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut samples = Vec::new();
        for _ in 0..1500 {
            let (x, y, u): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
            let base = if x < 0.5 {
                0.0
            } else {
                std::f64::consts::FRAC_PI_2
            };
            let a = base + 0.05 * normal(&mut rng);
            samples.push((
                Vector2::new(a.cos(), a.sin()),
                BeliefFeatures {
                    map: Point2::new(x, y),
                    entropy: u,
                },
            ));
        }
        let cfg = EmConfig::new(1, 100, 1e-6, 1e-6).unwrap();
        let (mut p, report) =
            GmmPolicy::fit(&samples, None, &[1, 2, 4], &cfg, law(), &mut rng).unwrap();
        assert!(p.gmm().len() >= 2, "{report:?}");
        assert_eq!(report.scores.len(), 3);
        for (x, y, want) in [
            (0.15, 0.3, Vector2::new(1.0, 0.0)),
            (0.2, 0.8, Vector2::new(1.0, 0.0)),
            (0.85, 0.3, Vector2::new(0.0, 1.0)),
            (0.8, 0.7, Vector2::new(0.0, 1.0)),
        ] {
            for u in [0.2, 0.8] {
                p.reset();
                let b = BeliefFeatures {
                    map: Point2::new(x, y),
                    entropy: u,
                };
                let v = p.velocity(&b, &Vector2::zeros(), &mut rng).unwrap();
                assert!((v.norm() - 0.01).abs() < 1e-12);
                let angle = (v.dot(&want) / v.norm()).clamp(-1.0, 1.0).acos();
                assert!(angle < 0.2, "at ({x}, {y}, {u}): {v:?}");
            }
        }
        let bad = [(Vector2::zeros(), at(0.0, 0.0))];
        assert!(GmmPolicy::fit(&bad, None, &[1], &cfg, law(), &mut rng).is_err());
    }
}
