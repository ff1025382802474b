//! # haptic-core
//!
//! The shared vocabulary of haptic, Bayes filters for localisation and mapping under sparse
//! contact sensing: the trait family ([`Belief`], [`BayesFilter`], [`SlamBelief`],
//! [`LogLikelihood`]), grid geometry ([`Grid2`], [`Cell`], [`GridMarginal`]), the 2D contact
//! world ([`ContactSensor`], [`WallReadings`], [`Reading`], [`GridMove`]), the grid motion
//! primitives ([`motion`]), continuous geometry ([`Point2`], [`GridFrame`]), the thesis's
//! sensing models ([`sensing`]), log-space helpers ([`logspace`]), the JSON scenario format
//! ([`scenario`], behind the default `serde` feature) and the one error type [`Error`].
//!
//! ```
//! use haptic_core::{Cell, ContactSensor, Grid2, GridMarginal, GridMove, WallReadings, motion};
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
//! let (mut fx, mut fy) = (vec![0.0; 4], vec![0.0; 3]);
//! let walls = WallReadings([None, Some(true), None, None]);
//! sensor.wall_factors(grid, &walls, &mut fx, &mut fy);
//! let post: Vec<f64> = grid.cells().map(|c| moved[grid.index(c)] * fx[c.x] * fy[c.y]).collect();
//! let post = GridMarginal::from_weights(grid, post)?;
//! assert_eq!(post.map_cell(), Cell::new(3, 0));
//! # Ok::<(), haptic_core::Error>(())
//! ```

pub mod error;
pub mod geometry;
pub mod grid;
pub mod logspace;
pub mod motion;
#[cfg(feature = "serde")]
pub mod scenario;
pub mod sensing;
pub mod traits;
pub mod world;

pub use error::{Error, EvidenceSource, Result, try_filled, try_zeroed};
pub use geometry::{GridFrame, Point2};
pub use grid::{Cell, Grid2, GridMarginal, Wall, argmax};
pub use traits::{BayesFilter, Belief, Compressed, LogLikelihood, SlamBelief};
pub use world::{ContactSensor, GridMove, NoiseKernel, Reading, WallReadings};
