//! The error type shared by the trait family.

/// What produced a normaliser of zero.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum EvidenceSource {
    /// A motion update: every hypothesis would have left the grid.
    Motion,
    /// A measurement update: the readings are impossible under every hypothesis.
    Measurement,
}

impl std::fmt::Display for EvidenceSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EvidenceSource::Motion => f.write_str("the move"),
            EvidenceSource::Measurement => f.write_str("the measurement"),
        }
    }
}

/// Errors of `haptic-core` and of every filter built on it.
///
/// Every variant carries what a user needs to act on it. A filter that returns an error from
/// `predict` or `update` has left its belief exactly as it was before the call.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The evidence leaves no possible hypothesis: the total probability after an update is zero.
    #[error(
        "the evidence leaves no possible hypothesis ({during} has zero probability under every state)"
    )]
    ZeroEvidence {
        /// Which kind of update it was.
        during: EvidenceSource,
    },
    /// A likelihood was NaN, infinite where that is not allowed, or negative.
    #[error(
        "invalid likelihood {value} at index {index}: likelihoods must be finite and non-negative"
    )]
    InvalidLikelihood {
        /// Index of the offending state (cell index for grids).
        index: usize,
        /// The value given.
        value: f64,
    },
    /// Two sizes that must agree do not.
    #[error("shape mismatch in {what}: expected {expected}, found {found}")]
    ShapeMismatch {
        /// What was being compared.
        what: &'static str,
        /// The size required.
        expected: usize,
        /// The size given.
        found: usize,
    },
    /// Two grids that must agree do not.
    #[error("grid mismatch: expected {expected}, found {found}")]
    GridMismatch {
        /// The grid required.
        expected: String,
        /// The grid given.
        found: String,
    },
    /// A cell (or index) lies outside its grid.
    #[error("{cell} lies outside the {grid}")]
    OutOfGrid {
        /// The cell or index, as written.
        cell: String,
        /// The grid.
        grid: String,
    },
    /// Two dimensions that must agree do not (a 3D move on a 2D grid, say).
    #[error("dimension mismatch in {what}: expected {expected}, found {found}")]
    DimensionMismatch {
        /// What was being compared.
        what: &'static str,
        /// The dimension required.
        expected: usize,
        /// The dimension given.
        found: usize,
    },
    /// A prior or weight vector has no mass (all zero).
    #[error("{what} has no mass: its weights sum to zero")]
    EmptyPrior {
        /// Which prior.
        what: String,
    },
    /// A probability outside `[0, 1]` (or NaN).
    #[error("{name} must be a probability in [0, 1], got {value}")]
    InvalidProbability {
        /// The parameter.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// A parameter failed validation.
    #[error("invalid {name}: {reason}")]
    InvalidParameter {
        /// The parameter.
        name: &'static str,
        /// Why it was rejected.
        reason: String,
    },
    /// A state table would exceed the configured cell budget (checked before allocating).
    #[error(
        "the state table would have {cells} cells, more than the budget of {budget} cells ({bytes} bytes needed)"
    )]
    TooLarge {
        /// Cells required (saturating at `u128::MAX`).
        cells: u128,
        /// The budget in cells.
        budget: u64,
        /// Bytes the table would need (saturating).
        bytes: u128,
    },
    /// A filter's buffers would exceed its memory budget (checked before allocating).
    #[error("{what} would need {bytes} bytes, more than the budget of {budget} bytes")]
    MemoryBudget {
        /// What would be allocated.
        what: &'static str,
        /// Bytes needed.
        bytes: u128,
        /// The budget in bytes.
        budget: u64,
    },
    /// The allocator could not provide a buffer.
    #[error("could not allocate {bytes} bytes for {what}")]
    OutOfMemory {
        /// What was being allocated.
        what: &'static str,
        /// How many bytes.
        bytes: u128,
    },
    /// An object index past the number of objects.
    #[error("object index {index} out of range: there are {count} objects")]
    NoSuchObject {
        /// The index asked for.
        index: usize,
        /// How many objects there are.
        count: usize,
    },
    /// An error while replaying step `step` (0-based, as in `steps[k]`) of a scenario.
    #[error("steps[{step}]: {error}")]
    AtStep {
        /// The step.
        step: usize,
        /// What went wrong there.
        error: Box<Error>,
    },
    /// A saved filter state (a checkpoint) is malformed, of another filter or version, or
    /// inconsistent (lengths that do not match its grid, values out of range); nothing was
    /// restored.
    #[error("invalid saved state: {what}: {reason}")]
    InvalidState {
        /// The part of the state at fault.
        what: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A scenario file is malformed or violates a rule of the format.
    #[error("{path}: {message}")]
    Scenario {
        /// Where in the document (`steps[3].contacts[1]`, or `(root)`).
        path: String,
        /// What is wrong there.
        message: String,
    },
    /// An error of a crate built on this one that has no variant here (a policy's data that
    /// cannot be fitted, a model file that cannot be read), with its crate and message, so
    /// that `?` carries it into this type (`haptic_policy::Error` converts into it).
    #[error("{source_crate}: {message}")]
    Other {
        /// The crate the error came from (`haptic-policy`, say).
        source_crate: &'static str,
        /// Its message.
        message: String,
    },
}

/// Result alias with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Allocates a zeroed `f64` buffer of `len` values, reporting failure instead of aborting.
pub fn try_zeroed(len: usize, what: &'static str) -> Result<Vec<f64>> {
    try_filled(len, 0.0, what)
}

/// Allocates `len` copies of `value`, reporting failure instead of aborting.
pub fn try_filled<T: Clone>(len: usize, value: T, what: &'static str) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(len).map_err(|_| Error::OutOfMemory {
        what,
        bytes: len as u128 * std::mem::size_of::<T>() as u128,
    })?;
    v.resize(len, value);
    Ok(v)
}
