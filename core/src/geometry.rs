//! Continuous geometry: points in the world frame, and the metric frame of a grid.

use crate::error::{Error, Result};
use crate::grid::{Cell, Grid2};

/// A point (or displacement) in the world frame, in metres.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Point2 {
    /// x coordinate.
    pub x: f64,
    /// y coordinate.
    pub y: f64,
}

impl Point2 {
    /// The point `(x, y)`.
    pub const fn new(x: f64, y: f64) -> Self {
        Point2 { x, y }
    }

    /// Checks that both coordinates are finite (`name` says what the point is, in the error).
    pub fn ensure_finite(self, name: &'static str) -> Result<Self> {
        if self.x.is_finite() && self.y.is_finite() {
            Ok(self)
        } else {
            Err(Error::InvalidParameter {
                name,
                reason: format!("must be finite, got {self:?}"),
            })
        }
    }

    /// Euclidean norm.
    pub fn norm(self) -> f64 {
        self.x.hypot(self.y)
    }

    /// Euclidean distance to another point.
    pub fn distance(self, other: Point2) -> f64 {
        (self - other).norm()
    }
}

impl std::ops::Add for Point2 {
    type Output = Point2;
    fn add(self, o: Point2) -> Point2 {
        Point2::new(self.x + o.x, self.y + o.y)
    }
}

impl std::ops::Sub for Point2 {
    type Output = Point2;
    fn sub(self, o: Point2) -> Point2 {
        Point2::new(self.x - o.x, self.y - o.y)
    }
}

impl std::ops::Mul<f64> for Point2 {
    type Output = Point2;
    fn mul(self, s: f64) -> Point2 {
        Point2::new(self.x * s, self.y * s)
    }
}

/// A grid placed in the world: cell `(x, y)` covers
/// `[origin.x + x * cell_size, origin.x + (x + 1) * cell_size)` and likewise in y.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridFrame {
    grid: Grid2,
    cell_size: f64,
    origin: Point2,
}

impl GridFrame {
    /// A frame; `cell_size` must be positive and finite, `origin` finite.
    pub fn new(grid: Grid2, cell_size: f64, origin: Point2) -> Result<Self> {
        if !(cell_size.is_finite() && cell_size > 0.0) {
            return Err(Error::InvalidParameter {
                name: "cell_size",
                reason: format!("must be positive and finite, got {cell_size}"),
            });
        }
        if !(origin.x.is_finite() && origin.y.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "origin",
                reason: "must be finite".into(),
            });
        }
        Ok(GridFrame {
            grid,
            cell_size,
            origin,
        })
    }

    /// Unit cells with the origin at the corner of cell `(0, 0)`: cell `(x, y)` is
    /// `[x, x + 1) x [y, y + 1)`.
    pub fn unit(grid: Grid2) -> Self {
        GridFrame {
            grid,
            cell_size: 1.0,
            origin: Point2::default(),
        }
    }

    /// The grid.
    pub fn grid(&self) -> Grid2 {
        self.grid
    }

    /// Side of a cell in metres.
    pub fn cell_size(&self) -> f64 {
        self.cell_size
    }

    /// World position of the corner of cell `(0, 0)`.
    pub fn origin(&self) -> Point2 {
        self.origin
    }

    /// The world position of a cell's centre.
    pub fn world_from_cell(&self, c: Cell) -> Point2 {
        Point2::new(
            self.origin.x + (c.x as f64 + 0.5) * self.cell_size,
            self.origin.y + (c.y as f64 + 0.5) * self.cell_size,
        )
    }

    /// The cell containing a world point, if it lies on the grid.
    pub fn cell_from_world(&self, p: Point2) -> Option<Cell> {
        let fx = ((p.x - self.origin.x) / self.cell_size).floor();
        let fy = ((p.y - self.origin.y) / self.cell_size).floor();
        if !(fx.is_finite() && fy.is_finite()) || fx < 0.0 || fy < 0.0 {
            return None;
        }
        let c = Cell::new(fx as usize, fy as usize);
        self.grid.contains(c).then_some(c)
    }

    /// The world rectangle the grid covers, `(min, max)`.
    pub fn bounds(&self) -> (Point2, Point2) {
        let max = Point2::new(
            self.origin.x + self.grid.width() as f64 * self.cell_size,
            self.origin.y + self.grid.height() as f64 * self.cell_size,
        );
        (self.origin, max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_maps_cells_and_points() {
        let f = GridFrame::new(Grid2::new(4, 3).unwrap(), 0.5, Point2::new(-1.0, 2.0)).unwrap();
        assert_eq!(f.world_from_cell(Cell::new(0, 0)), Point2::new(-0.75, 2.25));
        assert_eq!(
            f.cell_from_world(Point2::new(-0.75, 2.25)),
            Some(Cell::new(0, 0))
        );
        assert_eq!(
            f.cell_from_world(Point2::new(0.99, 3.49)),
            Some(Cell::new(3, 2))
        );
        assert_eq!(f.cell_from_world(Point2::new(1.0, 2.0)), None);
        assert_eq!(f.cell_from_world(Point2::new(-1.01, 2.0)), None);
        assert_eq!(f.cell_from_world(Point2::new(f64::NAN, 2.0)), None);
        assert!(GridFrame::new(Grid2::new(1, 1).unwrap(), 0.0, Point2::default()).is_err());
        assert_eq!(f.bounds().1, Point2::new(1.0, 3.5));
    }
}
