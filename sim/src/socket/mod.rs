//! The power-socket search in 3D (thesis, chapter 4, sections 4.3-4.4 and figure 4.1).
//!
//! A plug held at a known orientation searches a wall for a power socket. It feels only binary
//! contact features (section 4.4.1): whether it touches something, and in which of the four
//! cardinal directions of the wall's plane an edge, a side or the socket's ring is felt. It
//! knows how far it has moved. Its belief over its own position is the thesis's point-mass
//! filter ([`PointMassFilter`](haptic_pmf::PointMassFilter)): a 3D grid over the workspace whose motion update shifts the
//! belief by the measured displacement and blurs it with a kernel whose covariance grows with
//! the displacement, and whose measurement update multiplies the likelihood of the felt
//! feature, precomputed per cell. The belief is compressed to `[x_map, U]` (section 4.4.2),
//! with `x_map` given in the socket's frame.
//!
//! ```
//! use haptic_core::{Point3, Vector3};
//! use haptic_policy::{Greedy, SpeedLaw};
//! use haptic_sim::socket::{SocketConfig, SocketStart, SocketTask, run_socket_episode};
//! use rand::SeedableRng;
//!
//! let task = SocketTask::standard()?;
//! // Pushed 10 cm into the wall from 5 cm in front of it, the plug stops on its face and
//! // feels the contact.
//! let p = task.slide(Point3::new(-0.05, 0.3, 0.1), Vector3::new(0.1, 0.0, 0.0));
//! assert_eq!(p, Point3::new(0.0, 0.3, 0.1));
//! assert!(task.feel(p).contact);
//!
//! // A greedy search from in front of the socket, with the belief uniform over the start
//! // region: the goal is the socket's face, the origin of the socket's frame.
//! let mut greedy = Greedy::new(SpeedLaw::new(Point3::origin(), 0.1, 0.005, 0.02)?);
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
//! let config = SocketConfig { max_steps: 80, ..SocketConfig::default() };
//! let episode = run_socket_episode(&task, &SocketStart::center(&task), &mut greedy, &config, &mut rng)?;
//! assert_eq!(episode.path.len(), episode.steps + 1);
//! assert_eq!(episode.features.len(), episode.steps + 1);
//! assert!(episode.distance > 0.3); // it has at least reached the wall
//! # Ok::<(), haptic_sim::Error>(())
//! ```
//!
//! ## Geometry
//! World coordinates in metres: `x` points from the searcher into the wall, `y` runs along the
//! wall from left to right, `z` up. [`SocketTask::standard`] is a 1 m x 0.5 m wall whose face is
//! the plane `x = 0`, an 8 cm square socket plate standing 2.5 cm out of its centre with a ring
//! of radius 2 cm on its face, and a start region of 10 cm x 50 cm x 20 cm in the air 40 to
//! 50 cm in front of the wall, at and above the socket's height (figure 4.1). The workspace
//! (the filter's grid, 2 cm cells) reaches 10 cm past the wall's sides and 11 cm past its top
//! and bottom, and 4 cm behind the wall's face; its limits stop the plug. Its sides, top and
//! bottom are felt like walls (a frame around the set-up), so that a plug that has passed the
//! wall's edge is not stopped there without a sensation; its front and back are not felt (a
//! plug past the wall's edge feels no wall behind it).
//!
//! ## Features
//! [`Touch`] holds the five binary features of the thesis: `contact`, and `left`, `right`,
//! `down`, `up` (the directions `-y`, `+y`, `-z`, `+z` in the wall's plane). On the wall's
//! face within [`SocketTask::edge_band`] of one of its edges, the direction of that edge is set
//! (two near a corner); on the socket's face, the direction of the socket's nearby border, and
//! of the ring where the plug rests on it (the direction from the socket's centre); against a
//! side of the socket, the direction of the socket; against a side, the top or the bottom of the
//! workspace, contact and that limit's direction. The plug feels a face
//! it touches (within 1 mm). The search ends when the plug touches the socket (its sides or its face: the
//! socket's edge is found), the thesis's first condition, evaluated in simulation there too.
//!
//! ## Measurement model
//! Each of the five features is read wrongly with probability [`SocketConfig`]'s `epsilon`,
//! independently. The belief resolves the plug to a cell, so the likelihood of a reading in a
//! cell is its average over 27 points spread evenly through the cell (3 per axis) of the
//! per-feature model, with the features of each point computed as if faces within one cell
//! were touched; points inside the wall or the socket contribute zero (the plug cannot be
//! there). The likelihoods of all 32 readings are tabulated once per task.
//!
//! ## Physics and control
//! The plug moves through [`SocketTask::slide`]: where its path meets a face, the part of the
//! rest of the move normal to it is dropped and it slides along it. While the plug touches a
//! face facing it (the wall or the socket's face), a command that does not pull back at least
//! [`SocketConfig::hold_slope`] times as fast as it moves sideways presses on by
//! [`SocketConfig::press`] instead of its `x` part, standing in for the thesis's hybrid
//! force controller, which keeps a constant contact force along `x` (section 4.6). The filter
//! is moved by the plug's measured displacement (the thesis's measured velocity): the true
//! displacement plus Gaussian noise of the covariance the filter's motion model assumes,
//! `sigma0^2 + k |v|` per axis ([`SocketConfig`]), so that the model is right about its
//! sensor and a belief can still drift from the truth, as a blindfolded searcher's does. A
//! hypothesis that the move would carry into a solid, or off the workspace, is ruled out.
//!
//! ## The study
//! [`study`] holds the socket-search study of section 4.7 (the synthetic teachers'
//! demonstrations, the GMM and Q-EM policies learned from them, and their comparison with
//! Greedy), callable in phases whose work is addressed by index range, so that a study can be
//! sharded over processes: [`study::SocketStudy`]. `examples/socket_search.rs` runs it.

pub mod study;
pub mod teacher;

mod episode;
#[cfg(test)]
mod tests;
mod world;

pub use episode::{
    Experience, SearchFn, SocketConfig, SocketEpisode, SocketStart, run_search, run_socket_episode,
};
pub use world::{READINGS, SocketGeometry, SocketTask, Touch};
