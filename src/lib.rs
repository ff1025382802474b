#![doc = include_str!("../README.md")]

pub use haptic_core as core;
/// The linear algebra crate of the library's points, vectors and poses, at the version the
/// library uses (so that a program needs no `nalgebra` dependency of its own).
pub use haptic_core::nalgebra;
pub use haptic_histogram as histogram;
pub use haptic_mlmf as mlmf;
pub use haptic_particle as particle;
pub use haptic_pmf as pmf;
#[cfg(feature = "policy")]
pub use haptic_policy as policy;
#[cfg(feature = "sim")]
pub use haptic_sim as sim;
/// The random number crate whose generators the filters and samplers take (`R: rand::Rng`).
pub use rand;
/// The ChaCha generators, seeded and reproducible on every platform (the library's tests and
/// examples use `ChaCha8Rng`).
pub use rand_chacha;

/// The traits and types most programs need.
pub mod prelude {
    pub use haptic_core::replay::ScenarioStep;
    pub use haptic_core::{
        BayesFilter, Belief, Cell, ContactSensor, Error, EvidenceSource, Grid, Grid1, Grid2, Grid3,
        GridFrame, GridMap, GridMarginal, GridMove, Isometry2, LogLikelihood, MotionModel,
        NoiseKernel, Point, Point2, Point3, Pose2, Position, Reading, SlamBelief, Vector, Vector2,
        Vector3, Wall, WallReadings, heading, wrap_angle,
    };
    pub use haptic_histogram::{HistogramFilter, JointHistogram};
    pub use haptic_mlmf::{Correlation, MeasurementMemoryFilter, MlmfConfig};
    pub use haptic_particle::{ParticleConfig, ParticleFilter, ParticleState, Scheme};
    pub use haptic_pmf::{PmfConfig, PointMassFilter};
    pub use rand::{Rng, RngExt, SeedableRng};
    pub use rand_chacha::ChaCha8Rng;
}

/// The programs of `docs/getting-started.md`, compiled and run as doc tests.
#[cfg(doctest)]
#[doc = include_str!("../docs/getting-started.md")]
pub struct GettingStarted;
