#![doc = include_str!("../README.md")]

pub use haptic_core as core;
pub use haptic_histogram as histogram;
pub use haptic_mlmf as mlmf;
pub use haptic_particle as particle;
pub use haptic_pmf as pmf;
#[cfg(feature = "policy")]
pub use haptic_policy as policy;

/// The traits and types most programs need.
pub mod prelude {
    pub use haptic_core::{
        BayesFilter, Belief, Cell, ContactSensor, Error, EvidenceSource, Grid, Grid1, Grid2, Grid3,
        GridFrame, GridMarginal, GridMove, Isometry2, LogLikelihood, NoiseKernel, Point, Point2,
        Point3, Position, Reading, SlamBelief, Vector, Vector2, Vector3, Wall, WallReadings,
    };
    pub use haptic_histogram::{HistogramFilter, JointHistogram};
}
