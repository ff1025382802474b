//! The trait family: beliefs you query, filters you drive, and the small model traits they use.
//!
//! The traits carry the dimension `D` of the grid a belief's marginals live on (2 for a room,
//! 3 for a table or a wall in R^3). Generic code is written once for every backend:
//!
//! ```
//! use haptic_core::{BayesFilter, Belief, LogLikelihood, Position, Point};
//!
//! /// Feeds a run of moves and world-point likelihoods to any filter.
//! fn localise<const D: usize, F>(
//!     filter: &mut F,
//!     steps: &[(F::Control, &(dyn Fn(&Point<D>) -> f64 + Sync))],
//! ) -> haptic_core::Result<f64>
//! where
//!     F: BayesFilter<D>,
//!     F::State: Position<D>,
//!     F::Control: Sized,
//! {
//!     for (control, likelihood) in steps {
//!         filter.predict(control)?;
//!         filter.update_log_likelihood(&|s: &F::State| likelihood(&s.position()))?;
//!     }
//!     Ok(filter.entropy())
//! }
//! ```

use crate::error::Result;
use crate::geometry::{GridFrame, Point};
use crate::grid::{Grid, GridMarginal};
use nalgebra::SMatrix;

/// Read-only queries on a belief whose marginals live on a `D`-dimensional grid.
///
/// Every backend reports its marginal on a grid so that backends can be compared cell by cell.
/// For a SLAM belief the queries concern the agent; object queries are in [`SlamBelief`].
///
/// ```
/// use haptic_core::{Belief, Cell, Grid2, GridMarginal};
///
/// /// A belief that is a fixed marginal, nothing more.
/// struct Fixed(GridMarginal<2>);
///
/// impl Belief<2> for Fixed {
///     type State = Cell<2>;
///     fn map_estimate(&self) -> Cell<2> { self.0.map_cell() }
///     fn entropy(&self) -> f64 { self.0.entropy() }
///     fn log_evidence(&self) -> f64 { 0.0 }
///     fn marginal(&self) -> GridMarginal<2> { self.0.clone() }
/// }
///
/// let grid = Grid2::new(4, 1)?;
/// let b = Fixed(GridMarginal::from_weights(grid, vec![1.0, 3.0, 0.0, 0.0])?);
/// assert_eq!(b.map_estimate(), Cell::new(1, 0));
/// assert!(b.entropy() > 0.0);
/// # Ok::<(), haptic_core::Error>(())
/// ```
pub trait Belief<const D: usize> {
    /// The state a MAP estimate is given in and a likelihood is evaluated on: a
    /// [`Cell`](crate::Cell) for grid beliefs, a world point for the point-mass filter, the
    /// particle state for particle filters.
    type State;

    /// The most probable state of the agent: the mode of its marginal.
    fn map_estimate(&self) -> Self::State;

    /// Entropy of the agent's belief in nats (Shannon over cells for grid backends; each
    /// backend documents how it estimates it otherwise).
    fn entropy(&self) -> f64;

    /// Natural log of the evidence: the probability of every move and reading seen so far.
    fn log_evidence(&self) -> f64;

    /// The agent's marginal on the belief's `D`-dimensional grid (particle filters bin their
    /// particles on their frame).
    fn marginal(&self) -> GridMarginal<D>;

    /// The frame the belief's marginals live on: its grid and where the cells are in the
    /// world. Grid backends, whose states are cells, give the unit frame of their grid (cells of
    /// side 1, cell `(i, j)` centred at `(i + 0.5, j + 0.5)`, as [`Position`](crate::Position)
    /// places a cell); the point-mass and particle filters give their own.
    fn frame(&self) -> GridFrame<D> {
        GridFrame::unit(self.marginal().grid())
    }

    /// The grid of the belief's marginals (that of [`Belief::frame`]).
    fn grid(&self) -> Grid<D> {
        self.frame().grid()
    }

    /// The mean position of the agent in world units: the mean of the cell centres of
    /// [`Belief::marginal`] through [`Belief::frame`] ([`GridFrame::mean_of`]); particle
    /// filters give the weighted mean of their particles' positions.
    /// [`Error::GridMismatch`](crate::Error::GridMismatch) if the marginal is not on the
    /// frame's grid.
    fn mean_position(&self) -> Result<Point<D>> {
        self.frame().mean_of(&self.marginal())
    }

    /// The covariance of the agent's position in world units, that of the cell centres of
    /// [`Belief::marginal`] ([`GridFrame::covariance_of`]: add `cell_size^2 / 12` per axis for
    /// the spread inside each cell); particle filters give their particles' weighted
    /// covariance.
    fn position_covariance(&self) -> Result<SMatrix<f64, D, D>> {
        self.frame().covariance_of(&self.marginal())
    }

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

/// A belief driven by motion (`predict`) and measurements (`update`,
/// `update_log_likelihood`).
///
/// Every method returns `Result` with the one [`Error`](crate::Error) type. On error the belief
/// is exactly as it was before the call: nothing already filtered is lost.
pub trait BayesFilter<const D: usize>: Belief<D> {
    /// What `predict` takes: a control or a measured displacement.
    type Control: ?Sized;
    /// What `update` takes: the backend's native measurement (a [`Reading`](crate::Reading) of
    /// contacts and walls for the grid backends, a likelihood for the others).
    type Measurement: ?Sized;

    /// The motion (time) update.
    fn predict(&mut self, control: &Self::Control) -> Result<()>;

    /// The measurement update with the backend's native measurement.
    fn update(&mut self, measurement: &Self::Measurement) -> Result<()>;

    /// The measurement update with a likelihood over the agent's state, `ln p(z | state)`: the
    /// one way every backend takes a measurement model. A NaN or `+inf` log-likelihood is an
    /// error and leaves the belief as it was; evidence impossible under every state is
    /// [`Error::ZeroEvidence`](crate::Error::ZeroEvidence).
    fn update_log_likelihood<L>(&mut self, likelihood: &L) -> Result<()>
    where
        L: LogLikelihood<Self::State> + Sync + ?Sized;
}

/// A belief over an agent and `num_objects()` static objects.
pub trait SlamBelief<const D: usize>: Belief<D> {
    /// How many objects the belief tracks.
    fn num_objects(&self) -> usize;

    /// The agent's marginal (the same as [`Belief::marginal`]).
    fn agent_marginal(&self) -> GridMarginal<D> {
        self.marginal()
    }

    /// The marginal of object `index`; [`crate::Error::NoSuchObject`] past the last one.
    fn object_marginal(&self, index: usize) -> Result<GridMarginal<D>>;

    /// All object marginals, in order.
    fn object_marginals(&self) -> Result<Vec<GridMarginal<D>>> {
        (0..self.num_objects())
            .map(|i| self.object_marginal(i))
            .collect()
    }
}

/// A measurement model over a state: `ln p(z | state)`.
///
/// Return `-inf` for an impossible state. Implemented for closures `Fn(&S) -> f64`.
///
/// ```
/// use haptic_core::{Cell, LogLikelihood};
/// // "I am in the left half of an 8-wide room", believed with 90% reliability.
/// let left_half = |c: &Cell| if c.x() < 4 { 0.9f64.ln() } else { 0.1f64.ln() };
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
