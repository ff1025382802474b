//! # haptic-histogram
//!
//! Grid histogram filters over the contact world of `haptic-core`, in one to three dimensions:
//!
//! - [`HistogramFilter`]: the agent alone on a grid (pure localisation). Measured whole-cell
//!   moves with the optional 3^D noise kernel, wall readings, and arbitrary per-cell
//!   likelihoods. Exact.
//! - [`JointHistogram`]: the exact Bayes filter over the agent and `M` static objects, a table
//!   of `N^(M+1)` cells for `N` grid cells. It is the literal implementation of the scenario
//!   format and the ground truth every other backend is tested against. It refuses, before
//!   allocating, a table larger than its cell budget ([`JointHistogram::DEFAULT_CELL_BUDGET`]).
//!
//! ```
//! use haptic_core::{BayesFilter, Belief, ContactSensor, Grid2, GridMarginal, GridMove, Reading, SlamBelief};
//! use haptic_histogram::JointHistogram;
//!
//! // A 3x1 corridor, one object, a perfect sensor of radius 0.
//! let grid = Grid2::new(3, 1)?;
//! let u = GridMarginal::uniform(grid);
//! let mut joint = JointHistogram::new(u.clone(), vec![u], ContactSensor::perfect(0))?;
//!
//! joint.update(&Reading::contacts(vec![Some(true)]))?;   // touching the object: P = 1/3
//! joint.predict(&GridMove::shift(1, 0))?;                // step right: P(stay inside) = 2/3
//!
//! assert_eq!(joint.agent_marginal().mass(), &[0.0, 0.5, 0.5]);
//! assert_eq!(joint.object_marginal(0)?.mass(), &[0.5, 0.5, 0.0]);
//! let expected = (1.0f64 / 3.0).ln() + (2.0f64 / 3.0).ln();
//! assert!((joint.log_evidence() - expected).abs() < 1e-12);
//! # Ok::<(), haptic_core::Error>(())
//! ```
//!
//! With the `serde` feature, both filters serialise their state (a checkpoint) and restore it
//! bit for bit, so that a run saved half-way and continued ends exactly as the uninterrupted
//! run does. Loading validates the state and never yields a half-loaded filter:
//!
//! ```
//! # #[cfg(feature = "serde")] {
//! use haptic_core::{BayesFilter, Belief, ContactSensor, Grid2, GridMarginal, GridMove, checkpoint};
//! use haptic_histogram::HistogramFilter;
//!
//! let grid = Grid2::new(5, 1)?;
//! let mut f = HistogramFilter::new(GridMarginal::uniform(grid), ContactSensor::perfect(0))?;
//! f.predict(&GridMove::shift(-2, 0))?;
//! let saved = checkpoint::to_json(&f)?;
//!
//! let mut g: HistogramFilter = checkpoint::from_json(&saved)?;
//! f.predict(&GridMove::shift(1, 0))?;
//! g.predict(&GridMove::shift(1, 0))?;
//! assert_eq!(g.mass(), f.mass());
//! assert_eq!(g.log_evidence().to_bits(), f.log_evidence().to_bits());
//!
//! // A corrupt state is an error.
//! assert!(checkpoint::from_json::<HistogramFilter>(&saved.replace("mass", "muss")).is_err());
//! # }
//! # Ok::<(), haptic_core::Error>(())
//! ```

mod filter;
mod joint;

pub use filter::HistogramFilter;
pub use joint::JointHistogram;

use haptic_core::{Error, EvidenceSource, Result};

/// Checks a normaliser; a failed check means the update must not be committed.
pub(crate) fn check_normaliser(z: f64, during: EvidenceSource) -> Result<f64> {
    if z > 0.0 && z.is_finite() {
        Ok(z)
    } else {
        Err(Error::ZeroEvidence { during })
    }
}
