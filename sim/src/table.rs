//! The blindfolded table search in 3D (thesis, sections 3.3-3.4, figures 3.2, 3.3 and 3.13).
//!
//! A hand searches a room for a small block standing at a fixed spot on a table. It feels only
//! the features of the world (eq. 3.3: corners, edges, surfaces, air, within about a
//! centimetre), and it knows how far it has moved. Its belief over its own position is a
//! regularised SIR particle filter (section 3.4): every step the particles move by the hand's
//! measured displacement through the same physics as the hand, and are weighted by the
//! `1 - JSD` likelihood of the sensed feature vector.
//!
//! ```
//! use haptic_core::{Point3, Vector3};
//! use haptic_policy::compress::{Compress, CompressConfig, Compressor};
//! use haptic_policy::{Greedy, SpeedLaw};
//! use haptic_sim::table::{EpisodeConfig, Start, TableTask, run_episode};
//! use rand::SeedableRng;
//!
//! let task = TableTask::standard();
//! // The hand cannot pass through the table: lowered onto it, it stops on the top.
//! let above = Point3::new(1.0, 1.0, 0.9);
//! assert_eq!(task.slide(above, Vector3::new(0.0, 0.0, -0.5)), Point3::new(1.0, 1.0, 0.75));
//!
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
//! let start = Start::experiment(&task, 4)?;
//! let mut greedy = Greedy::new(SpeedLaw::new(task.goal(), 0.5, 0.005, 0.015)?);
//! let mut compressor = Compressor::new(CompressConfig::default())?;
//! let config = EpisodeConfig { particles: 300, max_steps: 40, ..EpisodeConfig::default() };
//! let episode = run_episode(&task, &start, &mut greedy, &mut |pf| pf.compress_with(&mut compressor), &config, &mut rng)?;
//! assert_eq!(episode.path.len(), episode.steps + 1);
//! assert!(episode.distance > 0.0);
//! # Ok::<(), haptic_sim::Error>(())
//! ```
//!
//! ## Geometry
//! World coordinates in metres: `x` runs along the table from the searcher's left to right,
//! `y` away from the searcher (depth), `z` up. The searcher stands in front of the table
//! (small `y`), facing `+y`. [`TableTask::standard`] is a 2.6 m x 1.8 m x 1.6 m room, a
//! 1.5 m x 0.9 m table whose top is 0.75 m high (a solid box down to the floor), a 5 cm block
//! on its top towards the back right, and a start region "on top of the table" (section 3.3,
//! figure 3.3, top right): the 20 cm of air over the whole top, from the top itself, and a
//! 15 cm strip of it before the front edge, where the searcher stands. The sensor's `beta` is 250 per
//! metre: a feature 4 mm away is felt with probability `1/e`, 1 cm away with `exp(-6.25)`,
//! about 0.002 (eq. 3.3).
//!
//! ## Physics
//! [`TableTask::slide`] moves a point by a commanded displacement, but never into the table or
//! the block: where the path meets a face, the component of the rest of the move normal to that
//! face is dropped and the point slides along it (several faces in one step, edges and corners
//! included: every face met at the same point blocks its axis). The room's walls stop it the
//! same way. The true hand and every particle move through it.
//!
//! While the true hand rests on a horizontal top (or is within [`PRESS`] above it, where it
//! feels it), a command rising more gently than
//! [`EpisodeConfig::hold_slope`] has its vertical part replaced by a press of [`PRESS`]
//! downwards: the hand stays on the table unless it is lifted on purpose, and slides off an
//! edge it passes. This stands in for the compliant low-level control of section 3.5.3, which
//! the thesis keeps apart from the search strategy.
//!
//! ## Motion model
//! Every particle moves by the command the hand was given (after that contact rule), plus
//! Gaussian noise of [`EpisodeConfig::motion_sigma`] per axis, through the same physics from
//! its own position: a hypothesis on the table top slides along it, one in the air moves
//! freely. The thesis applies the measured velocity to every particle; in this simulation the
//! two differ only where the hand met a face, and there the command through each particle's
//! own contacts is the exact motion model (a particle that is on the top stays on it while the
//! hand presses, instead of drifting off it by the noise).
//!
//! ## On a point-mass belief
//! [`PointMassTableSearch`] is the same search in a small cube of 1 cm cells (`side`³, 125,000
//! cells at 50, the scene of `examples/table_localisation_3d.rs`) with a point-mass belief
//! updated through a precomputed [`FeatureField`](haptic_core::sensing::FeatureField) and a
//! fixed GMM policy: one [`PointMassTableSearch::step`] is a predict with the measured
//! displacement, the feature update, the compression and the policy's velocity (0.8 ms at
//! 50³, measured on one core).

mod episode;
mod point_mass;
pub mod study;
#[cfg(test)]
mod tests;
mod world;

pub use episode::{
    CALIBRATION_LEVEL, Episode, EpisodeConfig, FeaturesFn, Prior, Start, TableFilter,
    in_highest_region, run_episode,
};
pub(crate) use episode::{check_command, run_with, uniform_in};
pub use point_mass::{PointMassTableSearch, TableScene, TableSearchStep};
pub(crate) use world::slide_among;
pub use world::{PRESS, TableTask};
