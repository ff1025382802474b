//! The 2D contact world: a bounded room of grid cells, a contact sensor, and the readings and
//! moves an agent reports.
//!
//! The room's edges are walls: the agent cannot leave the grid, and it can feel each wall from
//! the cells along it. Objects are static cells; the agent is in contact with an object when
//! their Chebyshev distance is at most the sensor radius.

use crate::error::{Error, Result};
use crate::grid::{Cell, Grid2, Wall};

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

    /// Whether an agent at `agent` touches an object at `object`.
    #[inline]
    pub fn in_contact(&self, agent: Cell, object: Cell) -> bool {
        agent.chebyshev(object) <= self.radius
    }

    /// Fills the separable wall likelihood of a reading: the likelihood of `walls` at cell
    /// `(x, y)` is `along_x[x] * along_y[y]`. The slices must have the grid's width and height.
    pub fn wall_factors(
        &self,
        grid: Grid2,
        walls: &WallReadings,
        along_x: &mut [f64],
        along_y: &mut [f64],
    ) {
        let w = grid.width();
        let h = grid.height();
        along_x.fill(1.0);
        along_y.fill(1.0);
        let g = |reading: Option<bool>, touching: bool| match reading {
            Some(r) => self.likelihood(r, touching),
            None => 1.0,
        };
        for (x, f) in along_x.iter_mut().enumerate() {
            *f = g(walls.get(Wall::Left), x == 0) * g(walls.get(Wall::Right), x + 1 == w);
        }
        for (y, f) in along_y.iter_mut().enumerate() {
            *f = g(walls.get(Wall::Down), y == 0) * g(walls.get(Wall::Up), y + 1 == h);
        }
    }
}

/// The four wall readings `[left, right, down, up]` of one step, each present or absent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WallReadings(pub [Option<bool>; 4]);

impl WallReadings {
    /// No wall reading.
    pub const NONE: WallReadings = WallReadings([None; 4]);

    /// The reading of one wall.
    pub fn get(&self, wall: Wall) -> Option<bool> {
        self.0[wall as usize]
    }

    /// Whether no wall was read.
    pub fn is_empty(&self) -> bool {
        self.0.iter().all(Option::is_none)
    }
}

/// One measurement: a contact reading per object, and the wall readings.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Reading {
    /// `contacts[i]`: `Some(true)` object i touched, `Some(false)` not touched, `None` no reading.
    pub contacts: Vec<Option<bool>>,
    /// The wall readings.
    pub walls: WallReadings,
}

impl Reading {
    /// A reading of the walls alone (no objects).
    pub fn walls(walls: [Option<bool>; 4]) -> Self {
        Reading {
            contacts: Vec::new(),
            walls: WallReadings(walls),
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

/// A 3x3 motion-noise kernel: after the shift, mass moves by `(i - 1, j - 1)` with weight
/// `k[j][i]`. The weights are probabilities summing to 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseKernel {
    k: [[f64; 3]; 3],
}

impl NoiseKernel {
    /// Tolerance on the sum of the weights.
    pub const SUM_TOLERANCE: f64 = 1e-6;

    /// Validates a kernel: every weight in `[0, 1]` and their sum within
    /// [`Self::SUM_TOLERANCE`] of 1.
    pub fn new(k: [[f64; 3]; 3]) -> Result<Self> {
        for row in &k {
            for &v in row {
                check_probability("noise kernel weight", v)?;
            }
        }
        let sum: f64 = k.iter().flatten().sum();
        if (sum - 1.0).abs() > Self::SUM_TOLERANCE {
            return Err(Error::InvalidParameter {
                name: "noise kernel",
                reason: format!("weights must sum to 1, they sum to {sum}"),
            });
        }
        Ok(NoiseKernel { k })
    }

    /// The weights, `k[j][i]` for the displacement `(i - 1, j - 1)`.
    pub fn weights(&self) -> &[[f64; 3]; 3] {
        &self.k
    }

    /// Whether all weight sits on the centre (no noise).
    pub fn is_identity(&self) -> bool {
        self.k[1][1] == 1.0
    }
}

/// A measured move on a grid: a whole-cell displacement, optionally followed by noise.
///
/// Hypotheses that the displacement (or the noise) would carry off the grid are impossible and
/// dropped: the mass they held is lost, which is evidence about where the agent was.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridMove {
    /// Displacement along x in cells.
    pub dx: i64,
    /// Displacement along y in cells.
    pub dy: i64,
    /// Optional noise applied after the shift.
    pub noise: Option<NoiseKernel>,
}

impl GridMove {
    /// A deterministic move by `(dx, dy)`.
    pub const fn shift(dx: i64, dy: i64) -> Self {
        GridMove {
            dx,
            dy,
            noise: None,
        }
    }

    /// The same move with noise after the shift.
    pub const fn with_noise(self, noise: NoiseKernel) -> Self {
        GridMove {
            noise: Some(noise),
            ..self
        }
    }

    /// Whether the move changes nothing (zero displacement, no noise).
    pub fn is_identity(&self) -> bool {
        self.dx == 0 && self.dy == 0 && self.noise.is_none_or(|k| k.is_identity())
    }

    /// Whether the motion is deterministic (no noise, or a kernel with all weight at the centre).
    pub fn is_deterministic(&self) -> bool {
        self.noise.is_none_or(|k| k.is_identity())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let (mut fx, mut fy) = ([0.0; 3], [0.0; 2]);
        s.wall_factors(
            g,
            &WallReadings([Some(true), Some(false), None, Some(true)]),
            &mut fx,
            &mut fy,
        );
        // x = 0: touches left (0.8), not right (0.9); x = 1: 0.1 * 0.9; x = 2: 0.1 * 0.2.
        assert!((fx[0] - 0.72).abs() < 1e-15);
        assert!((fx[1] - 0.09).abs() < 1e-15);
        assert!((fx[2] - 0.02).abs() < 1e-15);
        assert!((fy[0] - 0.1).abs() < 1e-15 && (fy[1] - 0.8).abs() < 1e-15);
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
