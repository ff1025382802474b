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

/// Policy errors carried into the filters' error type, so that `?` works from every crate into
/// `haptic_core::Error`: the filters' own errors unwrap to what they were, invalid parameters
/// keep their variant, and the rest become [`haptic_core::Error::Other`] with their message.
impl From<Error> for haptic_core::Error {
    fn from(e: Error) -> Self {
        match e {
            Error::Core(e) => e,
            Error::InvalidParameter { name, reason } => {
                haptic_core::Error::InvalidParameter { name, reason }
            }
            other => haptic_core::Error::Other {
                source_crate: "haptic-policy",
                message: other.to_string(),
            },
        }
    }
}

/// `Result` with the policy crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;

    /// `?` carries a policy error into the filters' error type, keeping what it says.
    fn through_core(e: Error) -> haptic_core::Result<()> {
        Err(e)?
    }

    #[test]
    fn policy_errors_convert_into_core_errors() {
        let zero = haptic_core::Error::ZeroEvidence {
            during: haptic_core::EvidenceSource::Measurement,
        };
        assert_eq!(through_core(Error::Core(zero.clone())), Err(zero));
        let bad = through_core(Error::InvalidParameter {
            name: "k",
            reason: "must be positive".into(),
        });
        assert!(matches!(
            bad,
            Err(haptic_core::Error::InvalidParameter { name: "k", .. })
        ));
        let data = Error::InvalidData {
            what: "a fit",
            reason: "no samples".into(),
        };
        let message = data.to_string();
        match through_core(data) {
            Err(haptic_core::Error::Other {
                source_crate,
                message: m,
            }) => assert!(source_crate == "haptic-policy" && m == message),
            other => panic!("{other:?}"),
        }
    }
}
