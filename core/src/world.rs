//! The contact world in one to three dimensions: a bounded box-shaped room of grid cells, a contact sensor, and the readings and
//! moves an agent reports.
//!
//! The room's edges are walls: the agent cannot leave the grid, and it can feel each wall from
//! the cells along it. Objects are static cells; the agent is in contact with an object when
//! their Chebyshev distance is at most the sensor radius.

use crate::error::{Error, Result};
use crate::map::{GridMap, MotionModel};

/// Sizes `factors` for `grid` and sets each axis's entries: entry `c` of axis `k` (of extent
/// `n`) to `term(k, c, n)`.
/// Fills each axis's factors with `term(axis, coordinate, extent)`. A wall term depends on a
/// coordinate only through whether it is the axis's first or last, so `term` is evaluated at
/// most three times per axis (the first, an interior and the last coordinate) and the interior
/// value copied: the cost of a reading of the walls does not grow with the grid.
fn fill_axes<const D: usize>(
    grid: Grid<D>,
    factors: &mut WallFactors<D>,
    term: impl Fn(usize, usize, usize) -> f64,
) {
    factors.resize(grid);
    for k in 0..D {
        let n = grid.extent(k);
        let start = factors.offsets[k];
        let values = &mut factors.values[start..start + n];
        if n > 2 {
            values[1..n - 1].fill(term(k, 1, n));
        }
        values[0] = term(k, 0, n);
        if n > 1 {
            values[n - 1] = term(k, n - 1, n);
        }
    }
}

#[cfg(test)]
use crate::grid::Grid2;
use crate::grid::{Cell, Grid, Wall};

fn check_probability(name: &'static str, value: f64) -> Result<f64> {
    if (0.0..=1.0).contains(&value) {
        Ok(value)
    } else {
        Err(Error::InvalidProbability { name, value })
    }
}

/// A binary contact sensor with a square footprint, a detection and a false-alarm probability.
///
/// `P(reading 1 | contact) = p_detect`, `P(reading 1 | no contact) = p_false`. Wall readings use
/// the same two probabilities.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactSensor {
    radius: usize,
    p_detect: f64,
    p_false: f64,
}

impl ContactSensor {
    /// A sensor touching everything within Chebyshev distance `radius`; both probabilities must
    /// lie in `[0, 1]`.
    pub fn new(radius: usize, p_detect: f64, p_false: f64) -> Result<Self> {
        Ok(ContactSensor {
            radius,
            p_detect: check_probability("p_detect", p_detect)?,
            p_false: check_probability("p_false", p_false)?,
        })
    }

    /// A noiseless sensor (`p_detect = 1`, `p_false = 0`): every reading is a hard constraint.
    pub fn perfect(radius: usize) -> Self {
        ContactSensor {
            radius,
            p_detect: 1.0,
            p_false: 0.0,
        }
    }

    /// Footprint radius in cells (0: the agent's own cell only).
    pub fn radius(&self) -> usize {
        self.radius
    }

    /// `P(reading 1 | contact)`.
    pub fn p_detect(&self) -> f64 {
        self.p_detect
    }

    /// `P(reading 1 | no contact)`.
    pub fn p_false(&self) -> f64 {
        self.p_false
    }

    /// `P(reading | contact)`, the sensor model g(y, k).
    #[inline]
    pub fn likelihood(&self, reading: bool, contact: bool) -> f64 {
        match (reading, contact) {
            (true, true) => self.p_detect,
            (false, true) => 1.0 - self.p_detect,
            (true, false) => self.p_false,
            (false, false) => 1.0 - self.p_false,
        }
    }

    /// A reading drawn from the sensor model: `true` (reading 1) with probability
    /// [`p_detect`](Self::p_detect) in contact and [`p_false`](Self::p_false) out of it, the
    /// same model [`likelihood`](Self::likelihood) scores.
    ///
    /// Draws one `f64` `u`, uniform on `[0, 1)` (53 random bits), and reads 1 when `u < p`:
    /// a probability of 1 always reads 1 and one of 0 never does. One draw per call, whatever
    /// the probabilities, so simulations stay aligned on a seeded stream.
    ///
    /// ```
    /// use haptic_core::ContactSensor;
    /// use rand::SeedableRng;
    ///
    /// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    /// let sensor = ContactSensor::new(0, 0.9, 0.05)?;
    /// let hits = (0..1000).filter(|_| sensor.sample(true, &mut rng)).count();
    /// assert!((850..950).contains(&hits));
    /// // A perfect sensor reads the truth.
    /// let perfect = ContactSensor::perfect(0);
    /// assert!(perfect.sample(true, &mut rng) && !perfect.sample(false, &mut rng));
    /// # Ok::<(), haptic_core::Error>(())
    /// ```
    pub fn sample<R: rand::Rng + ?Sized>(&self, contact: bool, rng: &mut R) -> bool {
        use rand::RngExt;
        let p = if contact { self.p_detect } else { self.p_false };
        rng.random::<f64>() < p
    }

    /// Whether an agent at `agent` touches an object at `object`: their Chebyshev distance is
    /// at most the radius.
    #[inline]
    pub fn in_contact<const D: usize>(&self, agent: Cell<D>, object: Cell<D>) -> bool {
        agent.chebyshev(object) <= self.radius
    }

    /// The likelihood of one wall's reading for a coordinate along the wall's axis (`extent`
    /// cells along it): 1 with no reading.
    #[inline]
    fn wall_term(&self, reading: [Option<bool>; 2], coord: usize, extent: usize) -> f64 {
        let g = |reading: Option<bool>, touching: bool| match reading {
            Some(r) => self.likelihood(r, touching),
            None => 1.0,
        };
        g(reading[0], coord == 0) * g(reading[1], coord + 1 == extent)
    }

    /// Fills the separable wall likelihood of a reading: the likelihood of `walls` at a cell is
    /// the product over axes `k` of `factors.axis(k)[cell[k]]`.
    ///
    /// Returns whether every factor is exact: `false` if some factor that is positive in exact
    /// arithmetic fell below the normal range of `f64` (tiny sensor probabilities, say
    /// `1e-200` per wall), where [`ContactSensor::wall_log_factors`] keeps the precision.
    pub fn wall_factors<const D: usize>(
        &self,
        grid: Grid<D>,
        walls: &WallReadings<D>,
        factors: &mut WallFactors<D>,
    ) -> bool {
        fill_axes(grid, factors, |k, c, n| self.wall_term(walls.0[k], c, n));
        // Each factor is a product of two terms: it is exactly zero only if a term is.
        let term_zero = |k: usize, c: usize, n: usize| {
            let g = |reading: Option<bool>, touching: bool| {
                reading.is_some_and(|r| self.likelihood(r, touching) == 0.0)
            };
            g(walls.0[k][0], c == 0) || g(walls.0[k][1], c + 1 == n)
        };
        (0..D).all(|k| {
            let n = grid.extent(k);
            factors
                .axis(k)
                .iter()
                .enumerate()
                .all(|(c, &f)| f >= f64::MIN_POSITIVE || term_zero(k, c, n))
        })
    }

    /// The natural log of [`ContactSensor::wall_factors`], formed as a sum of the logs of each
    /// wall's term, so that tiny probabilities (`1e-310` per wall, say) do not underflow: the
    /// log likelihood of `walls` at a cell is the sum over axes `k` of
    /// `factors.axis(k)[cell[k]]`. `-inf` marks an impossible coordinate.
    pub fn wall_log_factors<const D: usize>(
        &self,
        grid: Grid<D>,
        walls: &WallReadings<D>,
        factors: &mut WallFactors<D>,
    ) {
        let g = |reading: Option<bool>, touching: bool| match reading {
            Some(r) => self.likelihood(r, touching).ln(),
            None => 0.0,
        };
        fill_axes(grid, factors, |k, c, n| {
            let [lo, hi] = walls.0[k];
            g(lo, c == 0) + g(hi, c + 1 == n)
        });
    }

    /// [`ContactSensor::wall_factors`] with each axis's factors divided by the largest of
    /// them, formed in log space ([`ContactSensor::wall_log_factors`]) so that tiny
    /// probabilities do not underflow. Returns the log of the product of the divisors: the
    /// likelihood of `walls` at a cell is `exp(returned) * factors.at(cell)`. An axis whose
    /// factors are all zero is left so (divisor 1).
    pub fn scaled_wall_factors<const D: usize>(
        &self,
        grid: Grid<D>,
        walls: &WallReadings<D>,
        factors: &mut WallFactors<D>,
    ) -> f64 {
        self.wall_log_factors(grid, walls, factors);
        let mut log_scale = 0.0;
        for k in 0..D {
            let n = grid.extent(k);
            let start = factors.offsets[k];
            let values = &mut factors.values[start..start + n];
            // At most three distinct values (see `fill_axes`): the first, an interior and the
            // last coordinate's.
            let m = values[0].max(values[n / 2]).max(values[n - 1]);
            let m = if m.is_finite() { m } else { 0.0 };
            let (first, last) = ((values[0] - m).exp(), (values[n - 1] - m).exp());
            if n > 2 {
                let inner = (values[1] - m).exp();
                values[1..n - 1].fill(inner);
            }
            values[0] = first;
            values[n - 1] = last;
            log_scale += m;
        }
        log_scale
    }

    /// The likelihood of each read wall of `walls` for an agent at `cell` of a known map.
    fn wall_terms_on<'a, const D: usize>(
        &'a self,
        map: &'a GridMap<D>,
        walls: &'a WallReadings<D>,
        cell: Cell<D>,
    ) -> impl Iterator<Item = f64> + 'a {
        Wall::all(D).filter_map(move |w| {
            walls
                .get(w)
                .map(|r| self.likelihood(r, map.touches(cell, w)))
        })
    }

    /// The likelihood of `walls` for an agent at `cell` of a known map: each direction is
    /// touched when the neighbour that way is outside the grid or occupied
    /// ([`GridMap::touches`]); with an empty map this is [`ContactSensor::wall_likelihood`].
    pub fn wall_likelihood_on<const D: usize>(
        &self,
        map: &GridMap<D>,
        walls: &WallReadings<D>,
        cell: Cell<D>,
    ) -> f64 {
        self.wall_terms_on(map, walls, cell).product()
    }

    /// The natural log of [`ContactSensor::wall_likelihood_on`], as a sum of logs (no
    /// underflow for tiny probabilities; `-inf` for an impossible reading).
    pub fn wall_log_likelihood_on<const D: usize>(
        &self,
        map: &GridMap<D>,
        walls: &WallReadings<D>,
        cell: Cell<D>,
    ) -> f64 {
        self.wall_terms_on(map, walls, cell).map(f64::ln).sum()
    }

    /// The likelihood of `walls` for an agent at `cell`.
    pub fn wall_likelihood<const D: usize>(
        &self,
        grid: Grid<D>,
        walls: &WallReadings<D>,
        cell: Cell<D>,
    ) -> f64 {
        (0..D)
            .map(|k| self.wall_term(walls.0[k], cell.0[k], grid.extent(k)))
            .product()
    }
}

/// The separable wall likelihood of one reading on a grid: one factor per coordinate of each
/// axis (see [`ContactSensor::wall_factors`]). Reuse one across steps: refilling it does not
/// allocate once it has the grid's size.
#[derive(Clone, Debug, PartialEq)]
pub struct WallFactors<const D: usize> {
    values: Vec<f64>,
    offsets: [usize; D],
}

impl<const D: usize> WallFactors<D> {
    /// Factors for `grid`, all 1.
    pub fn new(grid: Grid<D>) -> Self {
        let mut f = WallFactors {
            values: Vec::new(),
            offsets: [0; D],
        };
        f.resize(grid);
        f
    }

    fn resize(&mut self, grid: Grid<D>) {
        let mut at = 0;
        for k in 0..D {
            self.offsets[k] = at;
            at += grid.extent(k);
        }
        if self.values.len() != at {
            self.values.clear();
            self.values.resize(at, 1.0);
        }
    }

    /// The factors along `axis`, one per coordinate (none past the grid's dimension).
    pub fn axis(&self, axis: usize) -> &[f64] {
        let Some(&start) = self.offsets.get(axis) else {
            return &[];
        };
        let end = self
            .offsets
            .get(axis + 1)
            .copied()
            .unwrap_or(self.values.len());
        &self.values[start..end]
    }

    /// The product of the factors at a cell (1 off the grid's extents).
    pub fn at(&self, cell: Cell<D>) -> f64 {
        (0..D)
            .map(|k| self.axis(k).get(cell.0[k]).copied().unwrap_or(1.0))
            .product()
    }
}

/// The wall readings of one step: `0[k] = [min, max]` for axis `k`, each present or absent.
///
/// The scenario format lists them flat, `[x_min, x_max, y_min, y_max, z_min, z_max]`; in 2D
/// that is `[left, right, down, up]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WallReadings<const D: usize = 2>(pub [[Option<bool>; 2]; D]);

impl<const D: usize> Default for WallReadings<D> {
    fn default() -> Self {
        WallReadings([[None; 2]; D])
    }
}

impl<const D: usize> WallReadings<D> {
    /// No wall reading.
    pub const NONE: WallReadings<D> = WallReadings([[None; 2]; D]);

    /// Readings from the flat list `[x_min, x_max, y_min, y_max, ...]` of `2 D` entries.
    pub fn from_flat(flat: &[Option<bool>]) -> Result<Self> {
        if flat.len() != 2 * D {
            return Err(Error::ShapeMismatch {
                what: "wall readings",
                expected: 2 * D,
                found: flat.len(),
            });
        }
        Ok(WallReadings(std::array::from_fn(|k| {
            [flat[2 * k], flat[2 * k + 1]]
        })))
    }

    /// The flat list `[x_min, x_max, y_min, y_max, ...]`.
    pub fn to_flat(&self) -> Vec<Option<bool>> {
        self.0.iter().flatten().copied().collect()
    }

    /// The reading of one wall (`None` for a wall past the dimension).
    pub fn get(&self, wall: Wall) -> Option<bool> {
        self.0.get(wall.axis).and_then(|r| r[usize::from(wall.max)])
    }

    /// Sets the reading of one wall (ignored past the dimension).
    pub fn set(&mut self, wall: Wall, reading: Option<bool>) {
        if let Some(r) = self.0.get_mut(wall.axis) {
            r[usize::from(wall.max)] = reading;
        }
    }

    /// Whether no wall was read.
    pub fn is_empty(&self) -> bool {
        self.0.iter().flatten().all(Option::is_none)
    }
}

impl WallReadings<2> {
    /// The 2D readings `[left, right, down, up]`.
    pub const fn new(flat: [Option<bool>; 4]) -> Self {
        WallReadings([[flat[0], flat[1]], [flat[2], flat[3]]])
    }
}

/// One measurement: a contact reading per object, and the wall readings.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Reading<const D: usize = 2> {
    /// `contacts[i]`: `Some(true)` object i touched, `Some(false)` not touched, `None` no reading.
    pub contacts: Vec<Option<bool>>,
    /// The wall readings.
    pub walls: WallReadings<D>,
}

impl<const D: usize> Reading<D> {
    /// A reading of the walls alone (no objects).
    pub fn of_walls(walls: WallReadings<D>) -> Self {
        Reading {
            contacts: Vec::new(),
            walls,
        }
    }

    /// A reading of the objects' contacts, without walls.
    pub fn contacts(contacts: Vec<Option<bool>>) -> Self {
        Reading {
            contacts,
            walls: WallReadings::NONE,
        }
    }

    /// Whether the reading carries no information.
    pub fn is_empty(&self) -> bool {
        self.walls.is_empty() && self.contacts.iter().all(Option::is_none)
    }

    /// Checks that there is one contact entry per object.
    pub fn ensure_objects(&self, num_objects: usize) -> Result<()> {
        if self.contacts.len() == num_objects {
            Ok(())
        } else {
            Err(Error::ShapeMismatch {
                what: "contact readings (one per object)",
                expected: num_objects,
                found: self.contacts.len(),
            })
        }
    }
}

impl Reading<2> {
    /// A 2D reading of the walls `[left, right, down, up]` alone (no objects).
    pub fn walls(walls: [Option<bool>; 4]) -> Self {
        Reading::of_walls(WallReadings::new(walls))
    }
}

/// The largest kernel: 3^3 weights.
const MAX_KERNEL: usize = 27;

/// A 3^D motion-noise kernel: after the shift, mass moves by `(i - 1, j - 1, l - 1)` with weight
/// `weights()[i + 3 j + 9 l]` (x fastest). The weights are probabilities summing to 1.
///
/// In 2D [`NoiseKernel::new`] takes the scenario format's `k[j][i]`, in 3D
/// [`NoiseKernel::new_3d`] its `k[l][j][i]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseKernel<const D: usize = 2> {
    k: [f64; MAX_KERNEL],
}

impl<const D: usize> NoiseKernel<D> {
    /// Tolerance on the sum of the weights.
    pub const SUM_TOLERANCE: f64 = 1e-6;

    /// The number of weights, 3^D.
    pub const LEN: usize = 3usize.pow(D as u32);

    /// Validates a kernel from its 3^D weights, x fastest: every weight in `[0, 1]` and their
    /// sum within [`Self::SUM_TOLERANCE`] of 1.
    pub fn from_weights(weights: &[f64]) -> Result<Self> {
        if D == 0 || D > crate::grid::MAX_DIM {
            return Err(Error::InvalidParameter {
                name: "noise kernel",
                reason: format!("kernels have 1 to 3 dimensions, not {D}"),
            });
        }
        if weights.len() != Self::LEN {
            return Err(Error::ShapeMismatch {
                what: "noise kernel weights",
                expected: Self::LEN,
                found: weights.len(),
            });
        }
        for &v in weights {
            check_probability("noise kernel weight", v)?;
        }
        let sum: f64 = weights.iter().sum();
        if (sum - 1.0).abs() > Self::SUM_TOLERANCE {
            return Err(Error::InvalidParameter {
                name: "noise kernel",
                reason: format!("weights must sum to 1, they sum to {sum}"),
            });
        }
        let mut k = [0.0; MAX_KERNEL];
        k[..Self::LEN].copy_from_slice(weights);
        Ok(NoiseKernel { k })
    }

    /// The 3^D weights, x fastest: `weights()[i + 3 j + 9 l]` for the displacement
    /// `(i - 1, j - 1, l - 1)`.
    pub fn weights(&self) -> &[f64] {
        &self.k[..Self::LEN]
    }

    /// The displacements with non-zero weight, with their weights.
    pub fn taps(&self) -> impl Iterator<Item = ([i64; D], f64)> + '_ {
        self.weights()
            .iter()
            .enumerate()
            .filter(|(_, w)| **w != 0.0)
            .map(|(t, &w)| {
                let mut off = [0i64; D];
                let mut r = t;
                for o in off.iter_mut() {
                    *o = (r % 3) as i64 - 1;
                    r /= 3;
                }
                (off, w)
            })
    }

    /// Whether all weight sits on the centre (no noise).
    pub fn is_identity(&self) -> bool {
        self.k[(Self::LEN - 1) / 2] == 1.0
    }
}

impl NoiseKernel<2> {
    /// Validates a 2D kernel `k[j][i]` (displacement `(i - 1, j - 1)`), as in the scenario format.
    pub fn new(k: [[f64; 3]; 3]) -> Result<Self> {
        Self::from_weights(k.as_flattened())
    }

    /// The weights as `k[j][i]`.
    pub fn rows(&self) -> [[f64; 3]; 3] {
        std::array::from_fn(|j| std::array::from_fn(|i| self.k[i + 3 * j]))
    }
}

impl NoiseKernel<3> {
    /// Validates a 3D kernel `k[l][j][i]` (displacement `(i - 1, j - 1, l - 1)`), as in the
    /// scenario format.
    pub fn new_3d(k: [[[f64; 3]; 3]; 3]) -> Result<Self> {
        Self::from_weights(k.as_flattened().as_flattened())
    }
}

/// A move on a grid: a whole-cell displacement, optionally followed by noise, read under a
/// [`MotionModel`].
///
/// Measured (the default): hypotheses that the displacement (or the noise) would carry off the
/// grid or onto an occupied cell of a map are impossible and dropped, and the mass they held is
/// evidence about where the agent was. Commanded: the agent tried the displacement and was
/// stopped by what it met ([`GridMap::commanded_destination`](crate::map::GridMap::commanded_destination)),
/// so nothing is dropped.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridMove<const D: usize = 2> {
    /// Displacement in cells, x first.
    pub delta: [i64; D],
    /// Optional noise applied after the shift.
    pub noise: Option<NoiseKernel<D>>,
    /// How the displacement is read.
    pub model: MotionModel,
}

impl<const D: usize> GridMove<D> {
    /// A deterministic measured move by `delta` cells.
    pub const fn by(delta: [i64; D]) -> Self {
        GridMove {
            delta,
            noise: None,
            model: MotionModel::Measured,
        }
    }

    /// A deterministic commanded move by `delta` cells.
    pub const fn commanded_by(delta: [i64; D]) -> Self {
        GridMove::by(delta).commanded()
    }

    /// The move that changes nothing.
    pub const fn stay() -> Self {
        GridMove::by([0; D])
    }

    /// The same move, commanded.
    pub const fn commanded(self) -> Self {
        GridMove {
            model: MotionModel::Commanded,
            ..self
        }
    }

    /// The same move under `model`.
    pub const fn with_model(self, model: MotionModel) -> Self {
        GridMove { model, ..self }
    }

    /// The same move with noise after the shift.
    pub const fn with_noise(self, noise: NoiseKernel<D>) -> Self {
        GridMove {
            noise: Some(noise),
            ..self
        }
    }

    /// Whether the move changes nothing (zero displacement, no noise).
    pub fn is_identity(&self) -> bool {
        self.delta.iter().all(|&d| d == 0) && self.is_deterministic()
    }

    /// Whether the motion is deterministic (no noise, or a kernel with all weight at the centre).
    pub fn is_deterministic(&self) -> bool {
        self.noise.is_none_or(|k| k.is_identity())
    }
}

impl GridMove<2> {
    /// A deterministic 2D move by `(dx, dy)`.
    pub const fn shift(dx: i64, dy: i64) -> Self {
        GridMove::by([dx, dy])
    }

    /// Displacement along x in cells.
    pub const fn dx(&self) -> i64 {
        self.delta[0]
    }

    /// Displacement along y in cells.
    pub const fn dy(&self) -> i64 {
        self.delta[1]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The frequency of 1-readings matches the model: within five binomial standard errors
    /// `sqrt(p (1 - p) / n)` of `p_detect` in contact and of `p_false` out of it.
    #[test]
    fn sampled_readings_follow_the_sensor_model() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let s = ContactSensor::new(0, 0.9, 0.05).unwrap();
        let n = 100_000;
        for (contact, p) in [(true, 0.9), (false, 0.05)] {
            let ones = (0..n).filter(|_| s.sample(contact, &mut rng)).count();
            let f = ones as f64 / n as f64;
            let se = (p * (1.0 - p) / n as f64).sqrt();
            assert!(
                (f - p).abs() < 5.0 * se,
                "contact {contact}: {f}, want {p} +- {se}"
            );
        }
        // Certain readings, and one draw per call whatever the probabilities.
        let sure = ContactSensor::new(0, 1.0, 0.0).unwrap();
        let mut other = rng.clone();
        assert!((0..1000).all(|_| sure.sample(true, &mut rng)));
        assert!((0..1000).all(|_| !sure.sample(false, &mut rng)));
        for _ in 0..2000 {
            let _ = s.sample(true, &mut other);
        }
        assert_eq!(s.sample(false, &mut rng), s.sample(false, &mut other));
    }

    #[test]
    fn sensor_model_and_validation() {
        let s = ContactSensor::new(1, 0.9, 0.05).unwrap();
        assert_eq!(s.likelihood(true, true), 0.9);
        assert!((s.likelihood(false, true) - 0.1).abs() < 1e-15);
        assert_eq!(s.likelihood(true, false), 0.05);
        assert_eq!(s.likelihood(false, false), 0.95);
        assert!(s.in_contact(Cell::new(2, 2), Cell::new(3, 1)));
        assert!(!s.in_contact(Cell::new(2, 2), Cell::new(4, 2)));
        assert!(matches!(
            ContactSensor::new(0, 1.5, 0.0),
            Err(Error::InvalidProbability {
                name: "p_detect",
                ..
            })
        ));
        assert!(matches!(
            ContactSensor::new(0, 0.5, f64::NAN),
            Err(Error::InvalidProbability {
                name: "p_false",
                ..
            })
        ));
    }

    #[test]
    fn wall_factors_are_separable() {
        let g = Grid2::new(3, 2).unwrap();
        let s = ContactSensor::new(0, 0.8, 0.1).unwrap();
        let mut f = WallFactors::new(g);
        let walls = WallReadings::new([Some(true), Some(false), None, Some(true)]);
        assert!(s.wall_factors(g, &walls, &mut f));
        let (fx, fy) = (f.axis(0), f.axis(1));
        assert!(f.axis(2).is_empty());
        for c in g.cells() {
            assert_eq!(f.at(c), s.wall_likelihood(g, &walls, c));
        }
        // x = 0: touches left (0.8), not right (0.9); x = 1: 0.1 * 0.9; x = 2: 0.1 * 0.2.
        assert!((fx[0] - 0.72).abs() < 1e-15);
        assert!((fx[1] - 0.09).abs() < 1e-15);
        assert!((fx[2] - 0.02).abs() < 1e-15);
        assert!((fy[0] - 0.1).abs() < 1e-15 && (fy[1] - 0.8).abs() < 1e-15);
    }

    #[test]
    fn wall_log_factors_do_not_underflow() {
        let g = Grid2::new(3, 2).unwrap();
        let s = ContactSensor::new(0, 1e-310, 1e-310).unwrap();
        let walls = WallReadings([[Some(true), Some(true)], [Some(false), None]]);
        let mut f = WallFactors::new(g);
        s.wall_log_factors(g, &walls, &mut f);
        assert!(f.axis(0).iter().all(|&l| l == 2.0 * 1e-310f64.ln()));
        assert_eq!(f.axis(1), &[(1.0 - 1e-310f64).ln(), 0.0]);
        let mut scaled = WallFactors::new(g);
        let scale = s.scaled_wall_factors(g, &walls, &mut scaled);
        assert_eq!(scale, 2.0 * 1e-310f64.ln() + (1.0 - 1e-310f64).ln());
        assert_eq!(scaled.axis(0), &[1.0; 3]);
        assert_eq!(scaled.axis(1), &[1.0, 1.0]);
        let mut lin = WallFactors::new(g);
        // Linear factors of 1e-620 underflow to 0: not exact.
        assert!(!s.wall_factors(g, &walls, &mut lin));
        // A perfect sensor's zeros are exact.
        let perfect = ContactSensor::perfect(0);
        assert!(perfect.wall_factors(g, &walls, &mut lin));
        assert_eq!(lin.axis(0), &[0.0; 3]);
        let s = ContactSensor::new(0, 0.9, 0.2).unwrap();
        assert!(s.wall_factors(g, &walls, &mut lin));
        s.wall_log_factors(g, &walls, &mut f);
        for (l, e) in f.values.iter().zip(&lin.values) {
            assert!((l - e.ln()).abs() < 1e-15);
        }
    }

    #[test]
    fn kernel_validation() {
        let ok = NoiseKernel::new([[0.0, 0.1, 0.0], [0.1, 0.6, 0.1], [0.0, 0.1, 0.0]]);
        assert!(ok.is_ok());
        assert!(NoiseKernel::new([[0.0; 3], [0.0, 0.5, 0.0], [0.0; 3]]).is_err());
        assert!(NoiseKernel::new([[0.0; 3], [-0.5, 1.5, 0.0], [0.0; 3]]).is_err());
        let id = NoiseKernel::new([[0.0; 3], [0.0, 1.0, 0.0], [0.0; 3]]).unwrap();
        assert!(GridMove::shift(0, 0).with_noise(id).is_identity());
        assert!(!GridMove::shift(0, 0).with_noise(ok.unwrap()).is_identity());
    }
}
