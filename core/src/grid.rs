//! Grid geometry: [`Grid2`], [`Cell`], and [`GridMarginal`], a normalised mass over a grid.
//!
//! Storage is row-major: the cell `(x, y)` has index `y * width + x`, and `y = 0` is the bottom
//! row (the "down" wall). Written out as rows (`rows()[y][x]`), this is the layout of the
//! scenario format.

use crate::error::{Error, Result};
use crate::logspace;

/// The largest number of cells a [`Grid2`] may have: 2^26 (8192 x 8192), a 512 MiB marginal.
pub const MAX_GRID_CELLS: usize = 1 << 26;

/// A cell of a grid, `0 <= x < width`, `0 <= y < height`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Cell {
    /// Column, from the left wall.
    pub x: usize,
    /// Row, from the bottom (down) wall.
    pub y: usize,
}

impl Cell {
    /// The cell `(x, y)`.
    pub const fn new(x: usize, y: usize) -> Self {
        Cell { x, y }
    }

    /// Chebyshev (king-move) distance `max(|dx|, |dy|)`.
    pub fn chebyshev(self, other: Cell) -> usize {
        self.x.abs_diff(other.x).max(self.y.abs_diff(other.y))
    }
}

impl std::fmt::Display for Cell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({}, {})", self.x, self.y)
    }
}

/// One of the four walls of a bounded rectangular room.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Wall {
    /// `x == 0`.
    Left,
    /// `x == width - 1`.
    Right,
    /// `y == 0`.
    Down,
    /// `y == height - 1`.
    Up,
}

impl Wall {
    /// The walls in the scenario format's order `[left, right, down, up]`.
    pub const ALL: [Wall; 4] = [Wall::Left, Wall::Right, Wall::Down, Wall::Up];
}

/// The geometry of a 2D grid of `width x height` cells.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Grid2 {
    width: usize,
    height: usize,
}

impl std::fmt::Display for Grid2 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{} grid", self.width, self.height)
    }
}

impl Grid2 {
    /// A grid of `width x height` cells; both must be at least 1 and the product at most
    /// [`MAX_GRID_CELLS`].
    pub fn new(width: usize, height: usize) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(Error::InvalidParameter {
                name: "grid",
                reason: format!("width and height must be at least 1, got {width}x{height}"),
            });
        }
        match width.checked_mul(height) {
            Some(n) if n <= MAX_GRID_CELLS => Ok(Grid2 { width, height }),
            _ => Err(Error::InvalidParameter {
                name: "grid",
                reason: format!("{width}x{height} has more than {MAX_GRID_CELLS} cells"),
            }),
        }
    }

    /// Number of columns.
    pub const fn width(&self) -> usize {
        self.width
    }

    /// Number of rows.
    pub const fn height(&self) -> usize {
        self.height
    }

    /// Number of cells, `width * height`.
    pub const fn len(&self) -> usize {
        self.width * self.height
    }

    /// Always false: a grid has at least one cell.
    pub const fn is_empty(&self) -> bool {
        false
    }

    /// Row-major index of a cell (the caller guarantees the cell is inside).
    #[inline]
    pub const fn index(&self, cell: Cell) -> usize {
        cell.y * self.width + cell.x
    }

    /// The cell at a row-major index.
    #[inline]
    pub const fn cell(&self, index: usize) -> Cell {
        Cell {
            x: index % self.width,
            y: index / self.width,
        }
    }

    /// Whether a cell lies inside the grid.
    pub const fn contains(&self, cell: Cell) -> bool {
        cell.x < self.width && cell.y < self.height
    }

    /// The cell `(x, y)` if it lies inside the grid, for signed coordinates.
    pub fn checked_cell(&self, x: i64, y: i64) -> Option<Cell> {
        let x = usize::try_from(x).ok()?;
        let y = usize::try_from(y).ok()?;
        let c = Cell { x, y };
        self.contains(c).then_some(c)
    }

    /// The cell reached from `cell` by the displacement `(dx, dy)`, if it stays inside.
    pub fn offset(&self, cell: Cell, dx: i64, dy: i64) -> Option<Cell> {
        let x = (cell.x as i64).checked_add(dx)?;
        let y = (cell.y as i64).checked_add(dy)?;
        self.checked_cell(x, y)
    }

    /// Whether an agent at `cell` touches `wall`.
    pub const fn touches(&self, cell: Cell, wall: Wall) -> bool {
        match wall {
            Wall::Left => cell.x == 0,
            Wall::Right => cell.x + 1 == self.width,
            Wall::Down => cell.y == 0,
            Wall::Up => cell.y + 1 == self.height,
        }
    }

    /// Every cell, in row-major order.
    pub fn cells(&self) -> impl Iterator<Item = Cell> + '_ {
        (0..self.len()).map(|i| self.cell(i))
    }

    /// Checks that `other` is this grid.
    pub fn ensure_same(&self, other: &Grid2) -> Result<()> {
        if self == other {
            Ok(())
        } else {
            Err(Error::GridMismatch {
                expected: *self,
                found: *other,
            })
        }
    }

    /// The cells of the inclusive rectangle `[x0, x1] x [y0, y1]` clipped to the grid, as
    /// `(x range, y range)`; empty ranges when it misses the grid.
    pub fn clip(
        &self,
        x0: i64,
        y0: i64,
        x1: i64,
        y1: i64,
    ) -> (std::ops::Range<usize>, std::ops::Range<usize>) {
        let clamp = |lo: i64, hi: i64, n: usize| -> std::ops::Range<usize> {
            let lo = lo.max(0);
            let hi = hi.min(n as i64 - 1);
            if lo > hi {
                0..0
            } else {
                lo as usize..hi as usize + 1
            }
        };
        (clamp(x0, x1, self.width), clamp(y0, y1, self.height))
    }
}

/// A probability mass over the cells of a grid: non-negative, summing to 1.
///
/// This is the common currency of every backend: each belief reports its marginals as
/// `GridMarginal`s so they can be compared cell by cell.
#[derive(Clone, Debug, PartialEq)]
pub struct GridMarginal {
    grid: Grid2,
    mass: Vec<f64>,
}

impl GridMarginal {
    /// Normalises non-negative `weights` (row-major, one per cell) into a marginal.
    ///
    /// Errors on a length that is not the grid's, a negative, NaN or infinite weight, or
    /// weights that sum to zero.
    pub fn from_weights(grid: Grid2, mut weights: Vec<f64>) -> Result<Self> {
        if weights.len() != grid.len() {
            return Err(Error::ShapeMismatch {
                what: "marginal weights",
                expected: grid.len(),
                found: weights.len(),
            });
        }
        if let Some((index, &value)) = weights
            .iter()
            .enumerate()
            .find(|(_, w)| !(w.is_finite() && **w >= 0.0))
        {
            return Err(Error::InvalidLikelihood { index, value });
        }
        let total: f64 = weights.iter().sum();
        if total <= 0.0 || !total.is_finite() {
            return Err(Error::EmptyPrior {
                what: "marginal".into(),
            });
        }
        weights.iter_mut().for_each(|w| *w /= total);
        Ok(GridMarginal {
            grid,
            mass: weights,
        })
    }

    /// The uniform marginal.
    pub fn uniform(grid: Grid2) -> Self {
        let p = 1.0 / grid.len() as f64;
        GridMarginal {
            grid,
            mass: vec![p; grid.len()],
        }
    }

    /// Uniform over the inclusive rectangle with corners `lo` and `hi`.
    pub fn uniform_box(grid: Grid2, lo: Cell, hi: Cell) -> Result<Self> {
        if !(grid.contains(lo) && grid.contains(hi) && lo.x <= hi.x && lo.y <= hi.y) {
            return Err(Error::InvalidParameter {
                name: "box",
                reason: format!("corners {lo} and {hi} are not an ordered box inside the {grid}"),
            });
        }
        let mut w = vec![0.0; grid.len()];
        for y in lo.y..=hi.y {
            w[y * grid.width() + lo.x..=y * grid.width() + hi.x].fill(1.0);
        }
        Self::from_weights(grid, w)
    }

    /// All mass on one cell.
    pub fn delta(grid: Grid2, cell: Cell) -> Result<Self> {
        Self::uniform_box(grid, cell, cell)
    }

    /// The grid.
    pub fn grid(&self) -> Grid2 {
        self.grid
    }

    /// Row-major masses.
    pub fn mass(&self) -> &[f64] {
        &self.mass
    }

    /// Consumes the marginal, returning its row-major masses.
    pub fn into_mass(self) -> Vec<f64> {
        self.mass
    }

    /// The mass of one cell (zero outside the grid).
    pub fn at(&self, cell: Cell) -> f64 {
        if self.grid.contains(cell) {
            self.mass[self.grid.index(cell)]
        } else {
            0.0
        }
    }

    /// The masses as `height` rows of `width` values (`rows[y][x]`), as in the scenario format.
    pub fn rows(&self) -> Vec<Vec<f64>> {
        self.mass
            .chunks(self.grid.width())
            .map(<[f64]>::to_vec)
            .collect()
    }

    /// The most probable cell (the lowest index among ties).
    pub fn map_cell(&self) -> Cell {
        self.grid.cell(argmax(&self.mass))
    }

    /// Shannon entropy in nats.
    pub fn entropy(&self) -> f64 {
        logspace::entropy(&self.mass)
    }

    /// Mean position `(x, y)` in cell units.
    pub fn mean(&self) -> (f64, f64) {
        let w = self.grid.width();
        self.mass
            .iter()
            .enumerate()
            .fold((0.0, 0.0), |(mx, my), (i, &p)| {
                (mx + p * (i % w) as f64, my + p * (i / w) as f64)
            })
    }

    /// Total variation distance `0.5 * sum |p - q|` to another marginal on the same grid.
    pub fn total_variation(&self, other: &GridMarginal) -> Result<f64> {
        self.grid.ensure_same(&other.grid)?;
        Ok(0.5
            * self
                .mass
                .iter()
                .zip(&other.mass)
                .map(|(a, b)| (a - b).abs())
                .sum::<f64>())
    }

    /// Largest absolute difference of any cell from another marginal on the same grid.
    pub fn max_abs_diff(&self, other: &GridMarginal) -> Result<f64> {
        self.grid.ensure_same(&other.grid)?;
        Ok(self
            .mass
            .iter()
            .zip(&other.mass)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max))
    }
}

/// Index of the largest value (the first among ties; 0 for an empty slice).
pub fn argmax(values: &[f64]) -> usize {
    let mut best = 0;
    for (i, &v) in values.iter().enumerate() {
        if v > values[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_roundtrip_and_walls() {
        let g = Grid2::new(3, 2).unwrap();
        for i in 0..g.len() {
            assert_eq!(g.index(g.cell(i)), i);
        }
        assert_eq!(g.cell(4), Cell::new(1, 1));
        assert!(g.touches(Cell::new(2, 1), Wall::Right));
        assert!(g.touches(Cell::new(2, 1), Wall::Up));
        assert!(!g.touches(Cell::new(1, 0), Wall::Left));
        assert!(g.touches(Cell::new(1, 0), Wall::Down));
        assert_eq!(g.offset(Cell::new(0, 0), -1, 0), None);
        assert_eq!(g.offset(Cell::new(0, 0), 2, 1), Some(Cell::new(2, 1)));
        assert_eq!(g.offset(Cell::new(0, 0), i64::MAX, 0), None);
    }

    #[test]
    fn grid_rejects_empty_and_huge() {
        assert!(Grid2::new(0, 3).is_err());
        assert!(Grid2::new(usize::MAX, 2).is_err());
        assert!(Grid2::new(1 << 20, 1 << 13).is_err());
        assert!(Grid2::new(8192, 8192).is_ok() && Grid2::new(8192, 8193).is_err());
    }

    #[test]
    fn marginal_normalises_and_rejects_bad_weights() {
        let g = Grid2::new(2, 2).unwrap();
        let m = GridMarginal::from_weights(g, vec![1.0, 1.0, 2.0, 0.0]).unwrap();
        assert_eq!(m.mass(), &[0.25, 0.25, 0.5, 0.0]);
        assert_eq!(m.map_cell(), Cell::new(0, 1));
        assert_eq!(m.rows(), vec![vec![0.25, 0.25], vec![0.5, 0.0]]);
        assert!(matches!(
            GridMarginal::from_weights(g, vec![0.0; 4]),
            Err(Error::EmptyPrior { .. })
        ));
        assert!(matches!(
            GridMarginal::from_weights(g, vec![1.0, -1.0, 0.0, 0.0]),
            Err(Error::InvalidLikelihood { index: 1, .. })
        ));
        assert!(matches!(
            GridMarginal::from_weights(g, vec![1.0, f64::NAN, 0.0, 0.0]),
            Err(Error::InvalidLikelihood { index: 1, .. })
        ));
        assert!(matches!(
            GridMarginal::from_weights(g, vec![1.0; 3]),
            Err(Error::ShapeMismatch {
                expected: 4,
                found: 3,
                ..
            })
        ));
    }

    #[test]
    fn box_prior_and_distances() {
        let g = Grid2::new(4, 3).unwrap();
        let m = GridMarginal::uniform_box(g, Cell::new(1, 1), Cell::new(2, 2)).unwrap();
        assert_eq!(m.at(Cell::new(1, 1)), 0.25);
        assert_eq!(m.at(Cell::new(0, 0)), 0.0);
        assert!((m.entropy() - 4f64.ln()).abs() < 1e-15);
        let u = GridMarginal::uniform(g);
        // TV between uniform on 12 and uniform on 4 of them: 4 * (1/4 - 1/12) = 2/3.
        assert!((m.total_variation(&u).unwrap() - 2.0 / 3.0).abs() < 1e-15);
        assert!(GridMarginal::uniform_box(g, Cell::new(2, 0), Cell::new(1, 0)).is_err());
        let other = GridMarginal::uniform(Grid2::new(3, 4).unwrap());
        assert!(matches!(
            m.total_variation(&other),
            Err(Error::GridMismatch { .. })
        ));
    }
}
