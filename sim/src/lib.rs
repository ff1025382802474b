//! # haptic-sim
//!
//! The simulated studies of the thesis: the blindfolded table search in 3D with its synthetic
//! teachers (chapter 3), the power-socket search in 3D with its own (chapter 4), and the
//! statistics that compare the policies run on them. The policies, the belief compression and
//! the learning (GMM policies, the critic, Q-EM) are in `haptic-policy`; this crate holds the
//! worlds they are tried in and the teachers they learn from.
//!
//! ```
//! use haptic_policy::compress::{Compress, CompressConfig, Compressor};
//! use haptic_policy::{Greedy, SpeedLaw};
//! use haptic_sim::study::Summary;
//! use haptic_sim::table::{EpisodeConfig, Start, TableTask, run_episode};
//! use rand::SeedableRng;
//!
//! // Three short greedy searches for the block on the table, from uniform starts.
//! let task = TableTask::standard();
//! let mut greedy = Greedy::new(SpeedLaw::new(task.goal(), 0.5, 0.005, 0.015)?);
//! let mut compressor = Compressor::new(CompressConfig::default())?;
//! let config = EpisodeConfig { particles: 200, max_steps: 20, ..EpisodeConfig::default() };
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
//! let mut distances = Vec::new();
//! for _ in 0..3 {
//!     let start = Start::uniform(&task, &mut rng);
//!     let mut features = |pf: &haptic_sim::table::TableFilter| pf.compress_with(&mut compressor);
//!     let episode = run_episode(&task, &start, &mut greedy, &mut features, &config, &mut rng)?;
//!     assert_eq!(episode.path.len(), episode.steps + 1);
//!     distances.push(episode.distance);
//! }
//! // The study's summary of the runs: the mean and the sample variance of the distance.
//! let summary = Summary::of(&distances)?;
//! assert_eq!(summary.runs, 3);
//! assert!(summary.mean > 0.0 && summary.var >= 0.0);
//! # Ok::<(), haptic_sim::Error>(())
//! ```
//!
//! ## What is here
//! | module | what it holds |
//! |---|---|
//! | [`table`], [`teacher`] | the blindfolded table search in 3D (sections 3.3-3.4): the world, its contact physics, the regularised SIR belief, the episode loop, the starts of figure 3.13, the closed loop on a point-mass belief ([`table::PointMassTableSearch`]); synthetic teachers that give demonstrations |
//! | [`socket`] | the power-socket search in 3D (sections 4.3-4.4): wall, socket and binary contact features, the point-mass belief, the episode loop, the starts of section 4.7, the experience the critic and the actor learn from; synthetic teachers in [`socket::teacher`] |
//! | [`grid_world`] | the contact world on a grid in one to three dimensions: the true agent and objects behind a grid filter's readings ([`grid_world::GridWorld`]), and the seeded random walk through it that the filters are timed on ([`grid_world::RandomWalk`]) |
//! | [`rooms`] | the workloads of the manifold-proposal studies: seeded agent-only rooms with their walls read by contact after every move ([`rooms::HardContactRoom`]), and the SE(2) disc robot with a bumper against a wall ([`rooms::BumperScene`]) |
//! | [`table::study`], [`socket::study`] | the two studies, whole or in phases: demonstrations, learning, the policies' searches and the report (text and JSON) |
//! | [`study`] | the statistics of a comparison: summaries, one-way ANOVA (tables 3.3-3.4), Welch's t-test, the risk factor (table 3.1); the seeds of a study's pieces |
//!
//! The studies that put them together are [`table::study`] (chapter 3) and
//! [`socket::study`] (chapter 4): each runs whole ([`table::study::TableStudy::run`]) or in
//! phases whose searches are addressed by index range, so that a study can be split over
//! processes or machines with the same result byte for byte (with the `serde` feature, the
//! pieces serialise between phases). `cargo run --release --example table_search` and
//! `--example socket_search` run them with a progress bar, print their tables and draw their
//! pictures; their results are in `docs/policies.md`.
//!
//! ## Errors
//! The tasks take and return the types of `haptic-policy` (a [`Policy`](haptic_policy::Policy)
//! drives every episode, [`BeliefFeatures`](haptic_policy::BeliefFeatures) are what it sees),
//! and their fallible functions return its [`Error`], re-exported here.

pub mod grid_world;
pub mod rooms;
pub mod socket;
pub mod study;
pub mod table;
pub mod teacher;

pub use haptic_policy::{Error, Result};
