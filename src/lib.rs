#![doc = include_str!("../README.md")]

pub use haptic_core as core;
pub use haptic_histogram as histogram;
pub use haptic_mlmf as mlmf;
pub use haptic_particle as particle;
pub use haptic_pmf as pmf;
pub use haptic_policy as policy;

/// The traits and types most programs need.
pub mod prelude {
    pub use haptic_core::{
        BayesFilter, Belief, Cell, ContactSensor, Error, EvidenceSource, Grid2, GridMarginal,
        GridMove, LogLikelihood, NoiseKernel, Reading, SlamBelief, Wall, WallReadings,
    };
    pub use haptic_histogram::{HistogramFilter, JointHistogram};
}
