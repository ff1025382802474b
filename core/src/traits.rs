//! The trait family: beliefs you query, filters you drive, and the small model traits they use.

use crate::error::Result;
use crate::grid::GridMarginal;

/// Read-only queries on a belief.
///
/// Every backend reports its marginal on a grid so that backends can be compared cell by cell.
/// For a SLAM belief the queries concern the agent; object queries are in [`SlamBelief`].
///
/// ```
/// use haptic_core::{Belief, Cell, Grid2, GridMarginal};
///
/// /// A belief that is a fixed marginal, nothing more.
/// struct Fixed(GridMarginal);
///
/// impl Belief for Fixed {
///     type State = Cell;
///     fn map_estimate(&self) -> Cell { self.0.map_cell() }
///     fn entropy(&self) -> f64 { self.0.entropy() }
///     fn log_evidence(&self) -> f64 { 0.0 }
///     fn marginal(&self) -> GridMarginal { self.0.clone() }
/// }
///
/// let grid = Grid2::new(4, 1)?;
/// let b = Fixed(GridMarginal::from_weights(grid, vec![1.0, 3.0, 0.0, 0.0])?);
/// assert_eq!(b.map_estimate(), Cell::new(1, 0));
/// assert!(b.entropy() > 0.0);
/// # Ok::<(), haptic_core::Error>(())
/// ```
pub trait Belief {
    /// The state space point a MAP estimate is given in (a [`Cell`](crate::Cell) for grid beliefs).
    type State;

    /// The most probable state of the agent: the mode of its marginal.
    fn map_estimate(&self) -> Self::State;

    /// Entropy of the agent's belief in nats (Shannon over cells for grid backends; each
    /// backend documents how it estimates it otherwise).
    fn entropy(&self) -> f64;

    /// Natural log of the evidence: the probability of every move and reading seen so far.
    fn log_evidence(&self) -> f64;

    /// The agent's marginal on the belief's grid.
    fn marginal(&self) -> GridMarginal;

    /// Belief compression (thesis, sections 3.4 and 4.4.2): the most likely state and the
    /// entropy, the features a search policy is learned on.
    fn compress(&self) -> Compressed<Self::State> {
        Compressed {
            map: self.map_estimate(),
            entropy: self.entropy(),
        }
    }
}

/// A belief compressed to its most likely state and its entropy (nats).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Compressed<S> {
    /// The most likely state.
    pub map: S,
    /// The entropy in nats.
    pub entropy: f64,
}

/// A belief driven by motion (`predict`) and measurements (`update`).
///
/// Both return `Result`. On error the belief is exactly as it was before the call: nothing
/// already filtered is lost.
pub trait BayesFilter: Belief {
    /// What `predict` takes: a control or a measured displacement.
    type Control: ?Sized;
    /// What `update` takes.
    type Measurement: ?Sized;
    /// The error of both steps.
    type Error: std::error::Error;

    /// The motion (time) update.
    fn predict(&mut self, control: &Self::Control) -> std::result::Result<(), Self::Error>;

    /// The measurement update.
    fn update(&mut self, measurement: &Self::Measurement) -> std::result::Result<(), Self::Error>;
}

/// A belief over an agent and `num_objects()` static objects.
pub trait SlamBelief: Belief {
    /// How many objects the belief tracks.
    fn num_objects(&self) -> usize;

    /// The agent's marginal (the same as [`Belief::marginal`]).
    fn agent_marginal(&self) -> GridMarginal {
        self.marginal()
    }

    /// The marginal of object `index`; [`crate::Error::NoSuchObject`] past the last one.
    fn object_marginal(&self, index: usize) -> Result<GridMarginal>;

    /// All object marginals, in order.
    fn object_marginals(&self) -> Result<Vec<GridMarginal>> {
        (0..self.num_objects())
            .map(|i| self.object_marginal(i))
            .collect()
    }
}

/// A measurement model over the agent's state: `ln p(z | state)`.
///
/// Return `-inf` for an impossible state. Implemented for closures `Fn(&S) -> f64`.
///
/// ```
/// use haptic_core::{Cell, LogLikelihood};
/// // "I am in the left half of an 8-wide room", believed with 90% reliability.
/// let left_half = |c: &Cell| if c.x < 4 { 0.9f64.ln() } else { 0.1f64.ln() };
/// assert!(left_half.log_likelihood(&Cell::new(1, 0)) > left_half.log_likelihood(&Cell::new(6, 0)));
/// ```
pub trait LogLikelihood<S: ?Sized> {
    /// `ln p(z | state)`.
    fn log_likelihood(&self, state: &S) -> f64;
}

impl<S: ?Sized, F: Fn(&S) -> f64> LogLikelihood<S> for F {
    fn log_likelihood(&self, state: &S) -> f64 {
        self(state)
    }
}
