//! # haptic-core
//!
//! The shared vocabulary of haptic, Bayes filters for localisation and mapping under sparse
//! contact sensing: the trait family ([`Belief`], [`BayesFilter`], [`SlamBelief`],
//! [`LogLikelihood`]), grid geometry in one to three dimensions ([`Grid`] with [`Grid2`] and
//! [`Grid3`], [`Cell`], [`GridMarginal`]), the contact world ([`ContactSensor`],
//! [`WallReadings`], [`Reading`], [`GridMove`]), the grid motion primitives ([`motion`]),
//! continuous geometry on nalgebra ([`Point2`], [`Point3`], [`Isometry2`], [`GridFrame`],
//! [`Position`]), the thesis's
//! sensing models ([`sensing`]), log-space helpers ([`logspace`]), the JSON scenario format
//! ([`scenario`], behind the default `serde` feature), checkpoints of filter states
//! ([`checkpoint`], behind the same feature) and the one error type [`Error`].
//!
//! ```
//! use haptic_core::{Cell, ContactSensor, Grid2, GridMarginal, GridMove, WallFactors, WallReadings, motion};
//!
//! // A 4x3 room; the agent is somewhere in the bottom row.
//! let grid = Grid2::new(4, 3)?;
//! let prior = GridMarginal::uniform_box(grid, Cell::new(0, 0), Cell::new(3, 0))?;
//!
//! // It moves one cell right: the hypothesis at the right wall is dropped.
//! let mut moved = vec![0.0; grid.len()];
//! let mut scratch = vec![0.0; grid.len()];
//! motion::apply_move(grid, &GridMove::shift(1, 0), prior.mass(), &mut moved, &mut scratch);
//! let kept: f64 = moved.iter().sum();
//! assert!((kept - 0.75).abs() < 1e-15);
//!
//! // It then feels the right wall with a 90% reliable sensor.
//! let sensor = ContactSensor::new(0, 0.9, 0.05)?;
//! let walls = WallReadings::new([None, Some(true), None, None]);
//! let mut factors = WallFactors::new(grid);
//! sensor.wall_factors(grid, &walls, &mut factors);
//! let post: Vec<f64> = grid.cells().zip(&moved).map(|(c, m)| m * factors.at(c)).collect();
//! let post = GridMarginal::from_weights(grid, post)?;
//! assert_eq!(post.map_cell(), Cell::new(3, 0));
//! # Ok::<(), haptic_core::Error>(())
//! ```

#[cfg(feature = "serde")]
pub mod checkpoint;
pub mod error;
mod field;
pub mod geometry;
pub mod grid;
pub mod logspace;
pub mod map;
pub mod motion;
pub mod random;
pub mod replay;
#[cfg(feature = "serde")]
pub mod scenario;
pub mod sensing;
pub mod traits;
pub mod world;
pub mod world_map;

pub use error::{Error, EvidenceSource, Result, try_filled, try_zeroed};
pub use geometry::{
    GridFrame, Isometry2, Point, Point2, Point3, Pose2, Position, Vector, Vector2, Vector3,
    ensure_finite, heading, wrap_angle,
};
pub use grid::{Cell, Cell2, Cell3, Grid, Grid1, Grid2, Grid3, GridMarginal, Wall, argmax};
pub use map::{GridMap, MotionModel};
pub use nalgebra;
pub use traits::{BayesFilter, Belief, Compressed, LogLikelihood, SlamBelief};
pub use world::{ContactSensor, GridMove, NoiseKernel, Reading, WallFactors, WallReadings};
