//! The error type of the policy crate.

/// Errors of `haptic-policy`.
///
/// Parameters are validated once, at construction; data that cannot be fitted (too few
/// samples, non-finite values, zero total weight) is reported, never silently accepted.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An error of the filters or the world model underneath.
    #[error(transparent)]
    Core(#[from] haptic_core::Error),
    /// A parameter is out of its range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// The parameter.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// Data that a fit or a query needs is missing or unusable (no samples, zero total weight,
    /// non-finite entries, wrong dimension).
    #[error("invalid data for {what}: {reason}")]
    InvalidData {
        /// What was being computed.
        what: &'static str,
        /// What is wrong with the data.
        reason: String,
    },
    /// A covariance matrix is not positive definite even after regularisation.
    #[error("covariance of component {component} is not positive definite")]
    Singular {
        /// The mixture component.
        component: usize,
    },
    /// A saved model could not be read or written.
    #[error("model file: {0}")]
    Io(#[from] std::io::Error),
    /// A saved model is not valid JSON of the expected shape.
    #[error("model format: {0}")]
    Format(#[from] serde_json::Error),
}

/// `Result` with the policy crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
