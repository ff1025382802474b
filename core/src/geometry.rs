//! Continuous geometry on nalgebra: points in the world frame, the metric frame of a grid, and
//! [`Position`], the world position of a state.

use crate::error::{Error, Result};
use crate::grid::{Cell, Grid};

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
