//! Continuous geometry on nalgebra: points in the world frame, the metric frame of a grid (and
//! the world-unit mean and covariance of a belief on it), [`Position`], the world position of a
//! state, and SE(2) poses as `(x, y, heading)` ([`Pose2`], [`heading`], [`wrap_angle`]).

use std::f64::consts::{PI, TAU};

use crate::error::{Error, Result};
use crate::grid::{Cell, Grid, GridMarginal};

/// A point in `D` dimensions (nalgebra, `f64`).
pub type Point<const D: usize> = nalgebra::Point<f64, D>;
/// A vector (displacement) in `D` dimensions (nalgebra, `f64`).
pub type Vector<const D: usize> = nalgebra::SVector<f64, D>;
/// A 2D point (nalgebra, `f64`).
pub type Point2 = nalgebra::Point2<f64>;
/// A 3D point (nalgebra, `f64`).
pub type Point3 = nalgebra::Point3<f64>;
/// A 2D vector (nalgebra, `f64`).
pub type Vector2 = nalgebra::Vector2<f64>;
/// A 3D vector (nalgebra, `f64`).
pub type Vector3 = nalgebra::Vector3<f64>;
/// An SE(2) pose or rigid motion: rotation then translation (nalgebra, `f64`).
pub type Isometry2 = nalgebra::Isometry2<f64>;

/// The angle `a` (radians) wrapped to `(-pi, pi]`; NaN stays NaN.
///
/// ```
/// use haptic_core::geometry::wrap_angle;
/// use std::f64::consts::PI;
/// assert_eq!(wrap_angle(-PI), PI);
/// assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
/// assert!(wrap_angle(f64::NAN).is_nan());
/// ```
pub fn wrap_angle(a: f64) -> f64 {
    if a > -PI && a <= PI {
        return a;
    }
    // `rem_euclid` lands in [0, 2 pi); the subtraction is exact there (Sterbenz).
    let r = a.rem_euclid(TAU);
    if r > PI { r - TAU } else { r }
}

/// The heading of an SE(2) pose (the angle of its rotation, radians) in `(-pi, pi]`.
///
/// ```
/// use haptic_core::geometry::heading;
/// use haptic_core::{Isometry2, Vector2};
/// use std::f64::consts::PI;
/// assert_eq!(heading(&Isometry2::new(Vector2::zeros(), -PI)), PI);
/// assert!((heading(&Isometry2::new(Vector2::zeros(), 7.0)) - (7.0 - 2.0 * PI)).abs() < 1e-12);
/// ```
pub fn heading(pose: &Isometry2) -> f64 {
    wrap_angle(pose.rotation.angle())
}

/// An SE(2) pose written out as `(x, y, heading)`: the position in metres and the heading in
/// radians, counter-clockwise from the x axis.
///
/// A readable view of an [`Isometry2`], whose `Debug` prints its rotation as a unit complex
/// number. [`Pose2::new`] and the conversion from an [`Isometry2`] wrap the heading to
/// `(-pi, pi]` ([`wrap_angle`]); the fields are public, so a pose written by hand may hold any
/// heading, and [`Pose2::to_isometry`] wraps it again. `Display` prints `(x, y, heading)` and
/// passes a precision on to each number.
///
/// ```
/// use haptic_core::geometry::Pose2;
/// use haptic_core::{Isometry2, Vector2};
/// use std::f64::consts::PI;
///
/// let iso = Isometry2::new(Vector2::new(1.0, 2.0), PI / 2.0);
/// let pose = Pose2::from(iso);
/// assert_eq!((pose.x, pose.y), (1.0, 2.0));
/// assert!((pose.heading - PI / 2.0).abs() < 1e-15);
/// assert_eq!(format!("{pose:.3}"), "(1.000, 2.000, 1.571)");
///
/// // Back to nalgebra: a quarter turn maps +x to +y.
/// let back: Isometry2 = Pose2::new(1.0, 2.0, 5.0 * PI / 2.0).into();
/// assert!((back.transform_vector(&Vector2::x()) - Vector2::y()).norm() < 1e-12);
/// assert_eq!(Pose2::new(0.0, 0.0, -PI).heading, PI);
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Pose2 {
    /// Position along x, in metres.
    pub x: f64,
    /// Position along y, in metres.
    pub y: f64,
    /// Heading in radians, counter-clockwise from the x axis; in `(-pi, pi]` when built by
    /// [`Pose2::new`] or from an [`Isometry2`].
    pub heading: f64,
}

impl Pose2 {
    /// The pose at `(x, y)` with `heading` wrapped to `(-pi, pi]`.
    pub fn new(x: f64, y: f64, heading: f64) -> Self {
        Pose2 {
            x,
            y,
            heading: wrap_angle(heading),
        }
    }

    /// The `(x, y, heading)` of an SE(2) pose, the heading in `(-pi, pi]` ([`heading`]).
    pub fn from_isometry(pose: &Isometry2) -> Self {
        Pose2 {
            x: pose.translation.x,
            y: pose.translation.y,
            heading: heading(pose),
        }
    }

    /// The SE(2) pose: translation `(x, y)`, rotation by the heading (wrapped to `(-pi, pi]`
    /// first).
    pub fn to_isometry(&self) -> Isometry2 {
        Isometry2::new(Vector2::new(self.x, self.y), wrap_angle(self.heading))
    }

    /// The position `(x, y)`.
    pub fn position(&self) -> Point2 {
        Point2::new(self.x, self.y)
    }

    /// Whether `x`, `y` and the heading are all finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.heading.is_finite()
    }
}

impl From<Isometry2> for Pose2 {
    fn from(pose: Isometry2) -> Self {
        Pose2::from_isometry(&pose)
    }
}

impl From<&Isometry2> for Pose2 {
    fn from(pose: &Isometry2) -> Self {
        Pose2::from_isometry(pose)
    }
}

impl From<Pose2> for Isometry2 {
    fn from(pose: Pose2) -> Self {
        pose.to_isometry()
    }
}

impl std::fmt::Display for Pose2 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match f.precision() {
            Some(p) => write!(f, "({:.p$}, {:.p$}, {:.p$})", self.x, self.y, self.heading),
            None => write!(f, "({}, {}, {})", self.x, self.y, self.heading),
        }
    }
}

/// Checks that every coordinate of a point or vector is finite (`name` says what it is, in the
/// error).
pub fn ensure_finite<const D: usize>(v: &Vector<D>, name: &'static str) -> Result<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name,
            reason: format!("must be finite, got {:?}", v.as_slice()),
        })
    }
}

/// The position in the world of a state: what lets one likelihood over world points drive any
/// backend (`|s: &F::State| f(&s.position())`).
///
/// A grid [`Cell`] is placed on unit cells, at its centre `(x + 0.5, y + 0.5, ...)`; a point is
/// itself; an SE(2) pose is its translation.
///
/// ```
/// use haptic_core::{Cell, Isometry2, Point2, Position};
/// assert_eq!(Cell::new(2, 0).position(), Point2::new(2.5, 0.5));
/// assert_eq!(Isometry2::new(haptic_core::Vector2::new(1.0, 2.0), 0.3).position(), Point2::new(1.0, 2.0));
/// ```
pub trait Position<const D: usize> {
    /// The world position.
    fn position(&self) -> Point<D>;
}

impl<const D: usize> Position<D> for Point<D> {
    fn position(&self) -> Point<D> {
        *self
    }
}

impl<const D: usize> Position<D> for Cell<D> {
    fn position(&self) -> Point<D> {
        Point::<D>::from(Vector::<D>::from_fn(|k, _| self.0[k] as f64 + 0.5))
    }
}

impl Position<2> for Isometry2 {
    fn position(&self) -> Point2 {
        Point2::from(self.translation.vector)
    }
}

/// A grid placed in the world: the cell `c` covers `origin[k] + [c[k], c[k] + 1) * cell_size`
/// along each axis `k`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridFrame<const D: usize = 2> {
    grid: Grid<D>,
    cell_size: f64,
    origin: Point<D>,
}

impl<const D: usize> GridFrame<D> {
    /// A frame; `cell_size` must be positive and finite, `origin` finite.
    pub fn new(grid: Grid<D>, cell_size: f64, origin: Point<D>) -> Result<Self> {
        if !(cell_size.is_finite() && cell_size > 0.0) {
            return Err(Error::InvalidParameter {
                name: "cell_size",
                reason: format!("must be positive and finite, got {cell_size}"),
            });
        }
        ensure_finite(&origin.coords, "origin")?;
        Ok(GridFrame {
            grid,
            cell_size,
            origin,
        })
    }

    /// Unit cells with the origin at the corner of cell `0`: cell `c` is `[c, c + 1)` along
    /// each axis.
    pub fn unit(grid: Grid<D>) -> Self {
        GridFrame {
            grid,
            cell_size: 1.0,
            origin: Point::<D>::origin(),
        }
    }

    /// The grid.
    pub fn grid(&self) -> Grid<D> {
        self.grid
    }

    /// Side of a cell in metres.
    pub fn cell_size(&self) -> f64 {
        self.cell_size
    }

    /// World position of the corner of cell `0`.
    pub fn origin(&self) -> Point<D> {
        self.origin
    }

    /// The world position of a cell's centre.
    pub fn world_from_cell(&self, c: Cell<D>) -> Point<D> {
        Point::<D>::from(Vector::<D>::from_fn(|k, _| {
            self.origin[k] + (c.0[k] as f64 + 0.5) * self.cell_size
        }))
    }

    /// The cell containing a world point, if it lies on the grid.
    pub fn cell_from_world(&self, p: &Point<D>) -> Option<Cell<D>> {
        let mut c = [0usize; D];
        for (k, ck) in c.iter_mut().enumerate() {
            let f = ((p[k] - self.origin[k]) / self.cell_size).floor();
            if !(f.is_finite() && f >= 0.0 && f < self.grid.extent(k) as f64) {
                return None;
            }
            *ck = f as usize;
        }
        Some(Cell(c))
    }

    /// The world box the grid covers, `(min, max)`.
    pub fn bounds(&self) -> (Point<D>, Point<D>) {
        let max = Point::<D>::from(Vector::<D>::from_fn(|k, _| {
            self.origin[k] + self.grid.extent(k) as f64 * self.cell_size
        }));
        (self.origin, max)
    }

    /// The mean of a belief on this frame's grid, in world units: the mass-weighted mean of
    /// the cell centres ([`GridFrame::world_from_cell`]), that is
    /// `origin + (marginal.mean() + 0.5) * cell_size` per axis
    /// ([`GridMarginal::mean`] is in cell units).
    ///
    /// The mean of the cell centres is also the mean of the belief spread uniformly over each
    /// cell. [`Error::GridMismatch`] if the marginal is on another grid.
    ///
    /// ```
    /// use haptic_core::{Cell, Grid2, GridFrame, GridMarginal, Point2};
    ///
    /// // 10 cm cells, the grid's corner at (1, 2) m; the belief: uniform on a 3 x 2 block.
    /// let frame = GridFrame::new(Grid2::new(10, 10)?, 0.1, Point2::new(1.0, 2.0))?;
    /// let belief = GridMarginal::uniform_box(frame.grid(), Cell::new(2, 4), Cell::new(4, 5))?;
    /// let mean = frame.mean_of(&belief)?;
    /// assert!((mean - Point2::new(1.35, 2.5)).norm() < 1e-12);
    ///
    /// // Along x the cell centres 1.25, 1.35, 1.45 m: variance (3^2 - 1) / 12 * 0.1^2.
    /// let cov = frame.covariance_of(&belief)?;
    /// assert!((cov[(0, 0)] - 8.0 / 12.0 * 0.01).abs() < 1e-15);
    /// assert!((cov[(1, 1)] - 0.25 * 0.01).abs() < 1e-15);
    /// assert!(cov[(0, 1)].abs() < 1e-15 && cov[(0, 1)] == cov[(1, 0)]);
    /// // The belief spread uniformly inside each cell adds h^2 / 12 per axis.
    /// let h = frame.cell_size();
    /// let continuous = cov + haptic_core::nalgebra::Matrix2::identity() * (h * h / 12.0);
    /// assert!((continuous[(0, 0)] - 0.09 / 12.0).abs() < 1e-15);
    ///
    /// // A belief on another grid is refused.
    /// assert!(frame.mean_of(&GridMarginal::uniform(Grid2::new(5, 5)?)).is_err());
    /// # Ok::<(), haptic_core::Error>(())
    /// ```
    pub fn mean_of(&self, marginal: &GridMarginal<D>) -> Result<Point<D>> {
        self.grid.ensure_same(&marginal.grid())?;
        let m = marginal.mean();
        Ok(Point::<D>::from(Vector::<D>::from_fn(|k, _| {
            self.origin[k] + (m[k] + 0.5) * self.cell_size
        })))
    }

    /// The covariance of a belief on this frame's grid, in world units (square metres): the
    /// mass-weighted covariance of the cell centres about [`GridFrame::mean_of`],
    /// `sum_c p(c) (x_c - mean) (x_c - mean)^T` over the cells' centres `x_c`.
    ///
    /// This is the covariance of the discrete belief that puts each cell's mass at its centre:
    /// a delta on one cell has covariance zero. The belief spread uniformly over each cell has
    /// `cell_size^2 / 12` more variance on every axis (and the same off-diagonal terms); add
    /// `cell_size().powi(2) / 12.0` times the identity for that. The sum is centred (two
    /// passes), so it keeps its precision on grids far from the origin.
    /// [`Error::GridMismatch`] if the marginal is on another grid. See
    /// [`GridFrame::mean_of`] for an example.
    pub fn covariance_of(
        &self,
        marginal: &GridMarginal<D>,
    ) -> Result<nalgebra::SMatrix<f64, D, D>> {
        self.grid.ensure_same(&marginal.grid())?;
        let mean = marginal.mean();
        let mass = marginal.mass();
        let mut cov = nalgebra::SMatrix::<f64, D, D>::zeros();
        self.grid.for_each_cell(|i, c| {
            let p = mass[i];
            if p == 0.0 {
                return;
            }
            let d: [f64; D] = std::array::from_fn(|k| c.0[k] as f64 - mean[k]);
            for a in 0..D {
                for b in a..D {
                    cov[(a, b)] += p * d[a] * d[b];
                }
            }
        });
        let h2 = self.cell_size * self.cell_size;
        for a in 0..D {
            for b in a..D {
                cov[(a, b)] *= h2;
                cov[(b, a)] = cov[(a, b)];
            }
        }
        Ok(cov)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{Grid2, Grid3};

    #[test]
    fn frame_maps_cells_and_points() {
        let f = GridFrame::new(Grid2::new(4, 3).unwrap(), 0.5, Point2::new(-1.0, 2.0)).unwrap();
        assert_eq!(f.world_from_cell(Cell::new(0, 0)), Point2::new(-0.75, 2.25));
        assert_eq!(
            f.cell_from_world(&Point2::new(-0.75, 2.25)),
            Some(Cell::new(0, 0))
        );
        assert_eq!(
            f.cell_from_world(&Point2::new(0.99, 3.49)),
            Some(Cell::new(3, 2))
        );
        assert_eq!(f.cell_from_world(&Point2::new(1.0, 2.0)), None);
        assert_eq!(f.cell_from_world(&Point2::new(-1.01, 2.0)), None);
        assert_eq!(f.cell_from_world(&Point2::new(f64::NAN, 2.0)), None);
        assert!(GridFrame::new(Grid2::new(1, 1).unwrap(), 0.0, Point2::origin()).is_err());
        assert!(
            GridFrame::new(Grid2::new(1, 1).unwrap(), 1.0, Point2::new(f64::NAN, 0.0)).is_err()
        );
        assert_eq!(f.bounds().1, Point2::new(1.0, 3.5));
    }

    /// Two cells with masses `p` and `1 - p`: the mean is `p a + (1 - p) b` and the covariance
    /// `p (1 - p) (a - b) (a - b)^T` (a Bernoulli variable scaled by the step between them).
    #[test]
    fn world_moments_of_two_cells() {
        let f = GridFrame::new(Grid2::new(6, 5).unwrap(), 0.25, Point2::new(-3.0, 10.0)).unwrap();
        let (a, b) = (Cell::new(1, 4), Cell::new(4, 2));
        let p = 0.3;
        let mut w = vec![0.0; f.grid().len()];
        w[f.grid().index(a).unwrap()] = p;
        w[f.grid().index(b).unwrap()] = 1.0 - p;
        let m = GridMarginal::from_weights(f.grid(), w).unwrap();
        let (xa, xb) = (f.world_from_cell(a), f.world_from_cell(b));
        let want_mean = Point2::from(xa.coords * p + xb.coords * (1.0 - p));
        assert!((f.mean_of(&m).unwrap() - want_mean).norm() < 1e-12);
        let d = xa - xb; // (-0.75, 0.5) m
        let want_cov = d * d.transpose() * (p * (1.0 - p));
        let cov = f.covariance_of(&m).unwrap();
        assert!((cov - want_cov).abs().max() < 1e-14, "{cov} vs {want_cov}");
        assert!(cov[(0, 1)] < 0.0 && cov[(0, 1)] == cov[(1, 0)]);
        // A delta: the cell's centre, no spread.
        let delta = GridMarginal::delta(f.grid(), a).unwrap();
        assert_eq!(f.mean_of(&delta).unwrap(), xa);
        assert_eq!(f.covariance_of(&delta).unwrap(), nalgebra::Matrix2::zeros());
    }

    /// A uniform box of `n` cells of side `h` along an axis: the mean is the box's centre and
    /// the variance that of the discrete uniform law on `n` points, `(n^2 - 1) / 12 h^2`.
    #[test]
    fn world_moments_of_uniform_boxes() {
        let f = GridFrame::new(
            Grid3::new(7, 6, 5).unwrap(),
            0.02,
            Point3::new(100.0, -50.0, 0.3),
        )
        .unwrap();
        let (lo, hi) = (Cell::at([1, 0, 2]), Cell::at([5, 5, 2]));
        let m = GridMarginal::uniform_box(f.grid(), lo, hi).unwrap();
        let centre =
            Point3::from((f.world_from_cell(lo).coords + f.world_from_cell(hi).coords) / 2.0);
        assert!((f.mean_of(&m).unwrap() - centre).norm() < 1e-12);
        let h2 = 0.02f64.powi(2);
        let var = |n: f64| (n * n - 1.0) / 12.0 * h2;
        let want = nalgebra::Matrix3::from_diagonal(&Vector3::new(var(5.0), var(6.0), 0.0));
        let cov = f.covariance_of(&m).unwrap();
        assert!((cov - want).abs().max() < 1e-15, "{cov}");
        // The whole grid, in 1D: 40 unit cells, variance (40^2 - 1) / 12.
        let line = GridFrame::unit(Grid::<1>::new(40).unwrap());
        let u = GridMarginal::uniform(line.grid());
        assert!((line.mean_of(&u).unwrap()[0] - 20.0).abs() < 1e-12);
        let v = line.covariance_of(&u).unwrap()[(0, 0)];
        assert!((v - 1599.0 / 12.0).abs() < 1e-10, "{v}");
    }

    #[test]
    fn world_moments_refuse_another_grid() {
        let f = GridFrame::unit(Grid2::new(4, 3).unwrap());
        let m = GridMarginal::uniform(Grid2::new(3, 4).unwrap());
        for err in [
            f.mean_of(&m).map(|_| ()).unwrap_err(),
            f.covariance_of(&m).map(|_| ()).unwrap_err(),
        ] {
            assert_eq!(
                err,
                Error::GridMismatch {
                    expected: "4x3 grid".into(),
                    found: "3x4 grid".into(),
                }
            );
        }
    }

    #[test]
    fn wrap_angle_lands_in_the_half_open_range() {
        for a in [
            -10.0,
            -PI,
            -PI + 1e-15,
            -1.0,
            0.0,
            1.0,
            PI,
            PI + 1e-15,
            10.0,
            1e6,
        ] {
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI, "{a} -> {w}");
            // Same direction.
            assert!((w.sin() - a.sin()).abs() < 1e-9 && (w.cos() - a.cos()).abs() < 1e-9);
        }
        assert_eq!(wrap_angle(-PI), PI);
        assert_eq!(wrap_angle(0.5), 0.5);
        assert!(wrap_angle(f64::INFINITY).is_nan());
    }

    #[test]
    fn pose2_round_trips_and_wraps() {
        // The rotation's angle is atan2(sin, cos): -pi comes back as -pi or pi, reported as pi.
        for (x, y, h) in [
            (1.0, -2.0, 0.0),
            (0.5, 0.25, PI / 2.0),
            (-3.0, 4.0, -PI / 2.0),
            (0.0, 0.0, PI),
            (0.0, 0.0, -PI),
            (7.0, 8.0, 3.0 * PI),
            (7.0, 8.0, -2.5),
            (1e3, -1e3, 100.0),
        ] {
            let p = Pose2::new(x, y, h);
            assert!(p.heading > -PI && p.heading <= PI, "{p}");
            assert_eq!(p.heading, wrap_angle(h));
            let iso = p.to_isometry();
            assert_eq!(iso.translation.vector, Vector2::new(x, y));
            assert_eq!(iso.position(), p.position());
            let q = Pose2::from(iso);
            assert_eq!((q.x, q.y), (x, y));
            assert!(q.heading > -PI && q.heading <= PI, "{q}");
            assert!(
                wrap_angle(q.heading - p.heading).abs() < 1e-12,
                "{p} vs {q}"
            );
            assert_eq!(q, Pose2::from(&iso));
            assert_eq!(q.heading, heading(&iso));
            // The rotation is the heading's: +x maps to (cos h, sin h).
            let ex = iso.transform_vector(&Vector2::x());
            assert!((ex - Vector2::new(h.cos(), h.sin())).norm() < 1e-12);
        }
        // A hand-written heading off the range is wrapped on the way to nalgebra.
        let raw = Pose2 {
            x: 0.0,
            y: 0.0,
            heading: 2.0 * TAU + 0.5,
        };
        assert!((heading(&Isometry2::from(raw)) - 0.5).abs() < 1e-12);
        assert!(!Pose2::new(f64::NAN, 0.0, 0.0).is_finite());
        assert!(Pose2::default().is_finite());
    }

    #[test]
    fn pose2_displays_as_x_y_heading() {
        assert_eq!(Pose2::new(1.0, -2.5, 0.25).to_string(), "(1, -2.5, 0.25)");
        assert_eq!(
            format!("{:.2}", Pose2::new(1.0, 2.0, -PI)),
            "(1.00, 2.00, 3.14)"
        );
        let iso = Isometry2::new(Vector2::new(0.5, 0.0), -PI / 2.0);
        assert_eq!(
            format!("{:.4}", Pose2::from(iso)),
            "(0.5000, 0.0000, -1.5708)"
        );
    }

    #[test]
    fn frame_in_3d() {
        let f = GridFrame::new(
            Grid3::new(50, 50, 50).unwrap(),
            0.01,
            Point3::new(0.0, 0.0, 0.5),
        )
        .unwrap();
        let c = Cell::at([3, 49, 0]);
        let p = f.world_from_cell(c);
        assert!((p - Point3::new(0.035, 0.495, 0.505)).norm() < 1e-12);
        assert_eq!(f.cell_from_world(&p), Some(c));
        assert_eq!(f.cell_from_world(&Point3::new(0.2, 0.2, 0.49)), None);
        assert_eq!(c.position(), Point3::new(3.5, 49.5, 0.5));
    }
}
