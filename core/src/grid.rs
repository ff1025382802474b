//! Grid geometry in one, two or three dimensions: [`Grid`] (with the names [`Grid1`], [`Grid2`],
//! [`Grid3`]), [`Cell`], [`Wall`], and [`GridMarginal`], a normalised mass over a grid.
//!
//! Storage puts x fastest: the cell `(x, y, z)` has index `x + width * (y + height * z)`, and
//! `y = 0` is the bottom row (the "down" wall, `y_min`). Written out as nested rows (`rows()[y][x]`
//! in 2D, `nested()[z][y][x]` in 3D), this is the layout of the scenario format.
//!
//! Indexing is checked: [`Grid::index`] of a cell outside the grid is an error, never the index
//! of another cell.

use crate::error::{Error, Result};
use crate::logspace;

/// The largest number of cells a [`Grid`] may have: 2^26 (8192 x 8192, or 406^3), a 512 MiB
/// marginal.
pub const MAX_GRID_CELLS: usize = 1 << 26;

/// The largest grid dimension supported.
pub const MAX_DIM: usize = 3;

const AXIS_NAMES: [&str; 3] = ["x", "y", "z"];

/// The name of an axis (`"x"`, `"y"`, `"z"`, or `"axis N"` past the third).
pub fn axis_name(axis: usize) -> &'static str {
    AXIS_NAMES.get(axis).copied().unwrap_or("axis")
}

/// A cell of a `D`-dimensional grid: its coordinates `[x, y, ...]`, `0 <= x < width` and so on.
///
/// `Cell` alone is the 2D cell. [`Cell::new`] builds a 2D cell from `(x, y)`, [`Cell::at`] a cell
/// of any dimension from its coordinates.
///
/// ```
/// use haptic_core::Cell;
/// let c = Cell::new(2, 1);
/// assert_eq!((c.x(), c.y()), (2, 1));
/// let d = Cell::at([2, 1, 4]);
/// assert_eq!(d.z(), 4);
/// assert_eq!(d.chebyshev(Cell::at([0, 1, 5])), 2);
/// assert_eq!(d.to_string(), "(2, 1, 4)");
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(transparent))]
pub struct Cell<const D: usize = 2>(
    /// The coordinates, x first.
    #[cfg_attr(feature = "serde", serde(with = "serde_array"))]
    pub [usize; D],
);

impl<const D: usize> Default for Cell<D> {
    fn default() -> Self {
        Cell([0; D])
    }
}

/// A 2D cell.
pub type Cell2 = Cell<2>;
/// A 3D cell.
pub type Cell3 = Cell<3>;

impl<const D: usize> Cell<D> {
    /// The cell with these coordinates (x first).
    pub const fn at(coords: [usize; D]) -> Self {
        Cell(coords)
    }

    /// Chebyshev (king-move) distance `max_k |a_k - b_k|`.
    pub fn chebyshev(self, other: Cell<D>) -> usize {
        self.0
            .iter()
            .zip(&other.0)
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap_or(0)
    }
}

impl Cell<1> {
    /// Position along the line.
    pub const fn x(&self) -> usize {
        self.0[0]
    }
}

impl Cell<2> {
    /// The 2D cell `(x, y)`.
    pub const fn new(x: usize, y: usize) -> Self {
        Cell([x, y])
    }

    /// Column, from the left wall.
    pub const fn x(&self) -> usize {
        self.0[0]
    }

    /// Row, from the bottom (down) wall.
    pub const fn y(&self) -> usize {
        self.0[1]
    }
}

impl Cell<3> {
    /// Position along x, from the `x_min` wall.
    pub const fn x(&self) -> usize {
        self.0[0]
    }

    /// Position along y, from the `y_min` wall.
    pub const fn y(&self) -> usize {
        self.0[1]
    }

    /// Position along z (height), from the `z_min` wall.
    pub const fn z(&self) -> usize {
        self.0[2]
    }
}

impl<const D: usize> From<[usize; D]> for Cell<D> {
    fn from(coords: [usize; D]) -> Self {
        Cell(coords)
    }
}

impl<const D: usize> std::ops::Index<usize> for Cell<D> {
    type Output = usize;
    fn index(&self, axis: usize) -> &usize {
        &self.0[axis]
    }
}

impl<const D: usize> std::fmt::Display for Cell<D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("(")?;
        for (k, c) in self.0.iter().enumerate() {
            if k > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{c}")?;
        }
        f.write_str(")")
    }
}

#[cfg(feature = "serde")]
mod serde_array {
    //! Serde for `[usize; D]` of any `D` (serde's own array impls stop at fixed sizes).
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer, const D: usize>(
        v: &[usize; D],
        s: S,
    ) -> Result<S::Ok, S::Error> {
        v.as_slice().serialize(s)
    }

    pub fn deserialize<'de, De: Deserializer<'de>, const D: usize>(
        d: De,
    ) -> Result<[usize; D], De::Error> {
        let v = Vec::<usize>::deserialize(d)?;
        let n = v.len();
        v.try_into()
            .map_err(|_| serde::de::Error::invalid_length(n, &format!("{D} coordinates").as_str()))
    }
}

/// One wall of a bounded box-shaped room: the low (`max == false`) or high end of an axis.
///
/// In 2D the walls `[left, right, down, up]` are `[x_min, x_max, y_min, y_max]`; 3D adds
/// `z_min` (floor) and `z_max` (ceiling).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Wall {
    /// The axis the wall is normal to (0 = x, 1 = y, 2 = z).
    pub axis: usize,
    /// `false`: the wall at coordinate 0; `true`: the wall at the last coordinate.
    pub max: bool,
}

impl Wall {
    /// `x == 0`.
    pub const X_MIN: Wall = Wall {
        axis: 0,
        max: false,
    };
    /// `x == width - 1`.
    pub const X_MAX: Wall = Wall { axis: 0, max: true };
    /// `y == 0`.
    pub const Y_MIN: Wall = Wall {
        axis: 1,
        max: false,
    };
    /// `y == height - 1`.
    pub const Y_MAX: Wall = Wall { axis: 1, max: true };
    /// `z == 0`.
    pub const Z_MIN: Wall = Wall {
        axis: 2,
        max: false,
    };
    /// `z == depth - 1`.
    pub const Z_MAX: Wall = Wall { axis: 2, max: true };
    /// The 2D left wall, `x_min`.
    pub const LEFT: Wall = Wall::X_MIN;
    /// The 2D right wall, `x_max`.
    pub const RIGHT: Wall = Wall::X_MAX;
    /// The 2D down wall, `y_min`.
    pub const DOWN: Wall = Wall::Y_MIN;
    /// The 2D up wall, `y_max`.
    pub const UP: Wall = Wall::Y_MAX;

    /// The `2 D` walls in the scenario format's order `[x_min, x_max, y_min, y_max, ...]`.
    pub fn all(dim: usize) -> impl Iterator<Item = Wall> {
        (0..2 * dim).map(|i| Wall {
            axis: i / 2,
            max: i % 2 == 1,
        })
    }
}

/// The geometry of a `D`-dimensional grid: `dims()[k]` cells along axis `k`, x fastest in
/// memory. `D` is 1, 2 or 3.
///
/// ```
/// use haptic_core::{Cell, Grid3};
/// let g = Grid3::new(4, 3, 2)?;
/// assert_eq!(g.len(), 24);
/// assert_eq!(g.index(Cell::at([1, 2, 1]))?, 1 + 4 * (2 + 3 * 1));
/// assert!(g.index(Cell::at([4, 0, 0])).is_err()); // x = 4 is off a 4-wide grid
/// assert_eq!(g.cell(21)?, Cell::at([1, 2, 1]));
/// # Ok::<(), haptic_core::Error>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Grid<const D: usize> {
    dims: [usize; D],
}

/// A 1D grid (a corridor).
pub type Grid1 = Grid<1>;
/// A 2D grid of `width x height` cells.
pub type Grid2 = Grid<2>;
/// A 3D grid of `width x height x depth` cells.
pub type Grid3 = Grid<3>;

#[cfg(feature = "serde")]
impl<const D: usize> serde::Serialize for Grid<D> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        const NAMES: [&str; 3] = ["width", "height", "depth"];
        let mut m = s.serialize_map(Some(D))?;
        for (k, n) in self.dims.iter().enumerate() {
            m.serialize_entry(NAMES[k], n)?;
        }
        m.end()
    }
}

impl<const D: usize> std::fmt::Display for Grid<D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (k, n) in self.dims.iter().enumerate() {
            if k > 0 {
                f.write_str("x")?;
            }
            write!(f, "{n}")?;
        }
        f.write_str(" grid")
    }
}

impl Grid<1> {
    /// A corridor of `width` cells.
    pub fn new(width: usize) -> Result<Self> {
        Self::from_dims([width])
    }
}

impl Grid<2> {
    /// A grid of `width x height` cells; both must be at least 1 and the product at most
    /// [`MAX_GRID_CELLS`].
    pub fn new(width: usize, height: usize) -> Result<Self> {
        Self::from_dims([width, height])
    }
}

impl Grid<3> {
    /// A grid of `width x height x depth` cells; each must be at least 1 and the product at
    /// most [`MAX_GRID_CELLS`].
    pub fn new(width: usize, height: usize, depth: usize) -> Result<Self> {
        Self::from_dims([width, height, depth])
    }
}

impl<const D: usize> Grid<D> {
    /// A grid with `dims[k]` cells along axis `k`: `D` must be 1, 2 or 3, every extent at least
    /// 1 and their product at most [`MAX_GRID_CELLS`].
    pub fn from_dims(dims: [usize; D]) -> Result<Self> {
        if D == 0 || D > MAX_DIM {
            return Err(Error::InvalidParameter {
                name: "grid",
                reason: format!("grids have 1 to {MAX_DIM} dimensions, not {D}"),
            });
        }
        let shape = dims.map(|d| d.to_string()).join("x");
        if dims.contains(&0) {
            return Err(Error::InvalidParameter {
                name: "grid",
                reason: format!("every extent must be at least 1, got {shape}"),
            });
        }
        match dims.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d)) {
            Some(n) if n <= MAX_GRID_CELLS => Ok(Grid { dims }),
            _ => Err(Error::InvalidParameter {
                name: "grid",
                reason: format!("{shape} has more than {MAX_GRID_CELLS} cells"),
            }),
        }
    }

    /// The extents, x first.
    pub const fn dims(&self) -> [usize; D] {
        self.dims
    }

    /// The extent along `axis` (1 past the grid's dimension, so a 2D grid has depth 1).
    pub fn extent(&self, axis: usize) -> usize {
        self.dims.get(axis).copied().unwrap_or(1)
    }

    /// Number of cells along x.
    pub fn width(&self) -> usize {
        self.extent(0)
    }

    /// Number of cells along y (1 for a 1D grid).
    pub fn height(&self) -> usize {
        self.extent(1)
    }

    /// Number of cells along z (1 for a 1D or 2D grid).
    pub fn depth(&self) -> usize {
        self.extent(2)
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.dims.iter().product()
    }

    /// Always false: a grid has at least one cell.
    pub const fn is_empty(&self) -> bool {
        false
    }

    /// The memory strides: moving one cell along axis `k` moves `strides()[k]` in the index.
    pub fn strides(&self) -> [usize; D] {
        let mut s = [1; D];
        for k in 1..D {
            s[k] = s[k - 1] * self.dims[k - 1];
        }
        s
    }

    /// The index of a cell (x fastest); [`Error::OutOfGrid`] if it lies outside.
    #[inline]
    pub fn index(&self, cell: Cell<D>) -> Result<usize> {
        if self.contains(cell) {
            Ok(self.index_unchecked(cell))
        } else {
            Err(Error::OutOfGrid {
                cell: cell.to_string(),
                grid: self.to_string(),
            })
        }
    }

    /// The index of a cell known to be inside. Use it on cells that come from the grid itself
    /// ([`Grid::cells`], [`Grid::offset`], [`Grid::cell`]); [`Grid::index`] is the fallible
    /// form.
    ///
    /// # Panics
    ///
    /// If `cell` lies outside the grid, in every build: a cell past an extent would otherwise
    /// alias another cell (`(5, 0)` on a 3 x 2 grid is not the cell `(2, 1)`).
    #[inline]
    pub fn index_inside(&self, cell: Cell<D>) -> usize {
        assert!(self.contains(cell), "{cell} is outside the {self}");
        self.index_unchecked(cell)
    }

    /// The index of a cell the caller has checked to be inside.
    #[inline]
    fn index_unchecked(&self, cell: Cell<D>) -> usize {
        let mut i = 0;
        for k in (0..D).rev() {
            i = i * self.dims[k] + cell.0[k];
        }
        i
    }

    /// The cell at an index; [`Error::OutOfGrid`] past the last cell.
    #[inline]
    pub fn cell(&self, index: usize) -> Result<Cell<D>> {
        if index < self.len() {
            Ok(self.cell_unchecked(index))
        } else {
            Err(Error::OutOfGrid {
                cell: format!("index {index}"),
                grid: self.to_string(),
            })
        }
    }

    /// The cell at an index known to be below [`Grid::len`]; [`Grid::cell`] is the fallible
    /// form.
    ///
    /// # Panics
    ///
    /// If `index` is not below [`Grid::len`], in every build.
    #[inline]
    pub fn cell_inside(&self, index: usize) -> Cell<D> {
        assert!(index < self.len(), "index {index} is outside the {self}");
        self.cell_unchecked(index)
    }

    /// The cell at an index the caller has checked to be below [`Grid::len`].
    #[inline]
    fn cell_unchecked(&self, mut index: usize) -> Cell<D> {
        let mut c = [0; D];
        for (ck, &n) in c.iter_mut().zip(&self.dims) {
            *ck = index % n;
            index /= n;
        }
        Cell(c)
    }

    /// Whether a cell lies inside the grid.
    pub fn contains(&self, cell: Cell<D>) -> bool {
        cell.0.iter().zip(&self.dims).all(|(c, n)| c < n)
    }

    /// The cell with signed coordinates `coords`, if it lies inside the grid.
    pub fn checked_cell(&self, coords: [i64; D]) -> Option<Cell<D>> {
        let mut c = [0; D];
        for k in 0..D {
            c[k] = usize::try_from(coords[k]).ok()?;
        }
        let c = Cell(c);
        self.contains(c).then_some(c)
    }

    /// The cell reached from `cell` by the displacement `delta`, if it stays inside.
    pub fn offset(&self, cell: Cell<D>, delta: [i64; D]) -> Option<Cell<D>> {
        let mut c = [0i64; D];
        for k in 0..D {
            c[k] = i64::try_from(cell.0[k]).ok()?.checked_add(delta[k])?;
        }
        self.checked_cell(c)
    }

    /// Whether an agent at `cell` touches `wall` (never, for a wall past the grid's dimension).
    pub fn touches(&self, cell: Cell<D>, wall: Wall) -> bool {
        if wall.axis >= D {
            return false;
        }
        if wall.max {
            cell.0[wall.axis] + 1 == self.dims[wall.axis]
        } else {
            cell.0[wall.axis] == 0
        }
    }

    /// Every cell, in index order (x fastest).
    pub fn cells(&self) -> impl Iterator<Item = Cell<D>> + '_ {
        (0..self.len()).map(|i| self.cell_unchecked(i))
    }

    /// Checks that `other` is this grid.
    pub fn ensure_same(&self, other: &Grid<D>) -> Result<()> {
        if self == other {
            Ok(())
        } else {
            Err(Error::GridMismatch {
                expected: self.to_string(),
                found: other.to_string(),
            })
        }
    }

    /// The cells of the inclusive box `[lo, hi]` clipped to the grid, one index range per axis;
    /// some range is empty when the box misses the grid.
    pub fn clip(&self, lo: [i64; D], hi: [i64; D]) -> [std::ops::Range<usize>; D] {
        std::array::from_fn(|k| {
            let l = lo[k].max(0);
            let h = hi[k].min(self.dims[k] as i64 - 1);
            if l > h {
                0..0
            } else {
                l as usize..h as usize + 1
            }
        })
    }

    /// Calls `f(index, cell)` for every cell in index order, walking lines along x (no division
    /// per cell).
    pub fn for_each_cell(&self, mut f: impl FnMut(usize, Cell<D>)) {
        self.for_each_line(|start, outer| {
            let mut c = Cell(outer);
            for x in 0..self.dims[0] {
                c.0[0] = x;
                f(start + x, c);
            }
        });
    }

    /// Calls `f(index_range)` for every run of cells along x of the box `ranges` (one index
    /// range per axis, as [`Grid::clip`] gives them), in index order; nothing for an empty box
    /// or one reaching past the grid.
    pub fn for_each_run_in(
        &self,
        ranges: &[std::ops::Range<usize>; D],
        mut f: impl FnMut(std::ops::Range<usize>),
    ) {
        if (0..D).any(|k| ranges[k].is_empty() || ranges[k].end > self.dims[k]) {
            return;
        }
        let strides = self.strides();
        let mut outer: [usize; D] = std::array::from_fn(|k| ranges[k].start);
        loop {
            let base: usize = (1..D).map(|k| outer[k] * strides[k]).sum();
            f(base + ranges[0].start..base + ranges[0].end);
            let mut k = 1;
            loop {
                if k >= D {
                    return;
                }
                outer[k] += 1;
                if outer[k] < ranges[k].end {
                    break;
                }
                outer[k] = ranges[k].start;
                k += 1;
            }
        }
    }

    /// Calls `f(start_index, outer)` for every line of cells along x, in index order: the line
    /// holds the cells `start_index .. start_index + width`, and `outer` are its coordinates
    /// along the other axes (`outer[0]` is unused and 0).
    pub fn for_each_line(&self, mut f: impl FnMut(usize, [usize; D])) {
        let w = self.dims[0];
        let lines = self.len() / w;
        let mut outer = [0; D];
        for l in 0..lines {
            f(l * w, outer);
            for (o, &n) in outer.iter_mut().zip(&self.dims).skip(1) {
                *o += 1;
                if *o < n {
                    break;
                }
                *o = 0;
            }
        }
    }
}

/// A probability mass over the cells of a `D`-dimensional grid: non-negative, summing to 1.
///
/// This is the common currency of every backend: each belief reports its marginals as
/// `GridMarginal`s so they can be compared cell by cell. `GridMarginal` alone is the 2D one.
#[derive(Clone, Debug, PartialEq)]
pub struct GridMarginal<const D: usize = 2> {
    grid: Grid<D>,
    mass: Vec<f64>,
}

impl<const D: usize> GridMarginal<D> {
    /// Normalises non-negative `weights` (one per cell, x fastest) into a marginal.
    ///
    /// Errors on a length that is not the grid's, a negative, NaN or infinite weight, or
    /// weights that sum to zero.
    pub fn from_weights(grid: Grid<D>, mut weights: Vec<f64>) -> Result<Self> {
        if weights.len() != grid.len() {
            return Err(Error::ShapeMismatch {
                what: "marginal weights",
                expected: grid.len(),
                found: weights.len(),
            });
        }
        // The common case in three vectorised passes: the weights' smallest, largest and sum
        // (which is NaN or infinite if a weight is), their sum over the largest, the scaling.
        let (smallest, max, sum) = lane_stats(&weights);
        if smallest >= 0.0 && sum.is_finite() && max >= f64::MIN_POSITIVE {
            let inv = 1.0 / max;
            let total = lane_sum_scaled(&weights, inv);
            let scale = inv / total;
            weights.iter_mut().for_each(|w| *w *= scale);
            return Ok(GridMarginal {
                grid,
                mass: weights,
            });
        }
        if let Some((index, &value)) = weights
            .iter()
            .enumerate()
            .find(|(_, w)| !(w.is_finite() && **w >= 0.0))
        {
            return Err(Error::InvalidLikelihood { index, value });
        }
        let max = weights.iter().copied().fold(0.0, f64::max);
        if max <= 0.0 {
            return Err(Error::EmptyPrior {
                what: "marginal".into(),
            });
        }
        // Scale by the maximum first, so tiny (subnormal) and huge weights normalise exactly.
        let total: f64 = weights.iter().map(|w| w / max).sum();
        weights.iter_mut().for_each(|w| *w = (*w / max) / total);
        Ok(GridMarginal {
            grid,
            mass: weights,
        })
    }

    /// The uniform marginal.
    pub fn uniform(grid: Grid<D>) -> Self {
        let p = 1.0 / grid.len() as f64;
        GridMarginal {
            grid,
            mass: vec![p; grid.len()],
        }
    }

    /// Uniform over the inclusive box with corners `lo` and `hi`.
    pub fn uniform_box(grid: Grid<D>, lo: Cell<D>, hi: Cell<D>) -> Result<Self> {
        if !(grid.contains(lo) && grid.contains(hi) && (0..D).all(|k| lo.0[k] <= hi.0[k])) {
            return Err(Error::InvalidParameter {
                name: "box",
                reason: format!("corners {lo} and {hi} are not an ordered box inside the {grid}"),
            });
        }
        let mut w = vec![0.0; grid.len()];
        let (x0, x1) = (lo.0[0], hi.0[0]);
        grid.for_each_line(|start, outer| {
            if (1..D).all(|k| (lo.0[k]..=hi.0[k]).contains(&outer[k])) {
                w[start + x0..=start + x1].fill(1.0);
            }
        });
        Self::from_weights(grid, w)
    }

    /// All mass on one cell.
    pub fn delta(grid: Grid<D>, cell: Cell<D>) -> Result<Self> {
        Self::uniform_box(grid, cell, cell)
    }

    /// The grid.
    pub fn grid(&self) -> Grid<D> {
        self.grid
    }

    /// The masses, x fastest.
    pub fn mass(&self) -> &[f64] {
        &self.mass
    }

    /// Consumes the marginal, returning its masses.
    pub fn into_mass(self) -> Vec<f64> {
        self.mass
    }

    /// The mass of one cell (zero outside the grid).
    pub fn at(&self, cell: Cell<D>) -> f64 {
        self.grid.index(cell).map_or(0.0, |i| self.mass[i])
    }

    /// The most probable cell (the lowest index among ties).
    pub fn map_cell(&self) -> Cell<D> {
        self.grid.cell_inside(argmax(&self.mass))
    }

    /// Shannon entropy in nats.
    pub fn entropy(&self) -> f64 {
        logspace::entropy(&self.mass)
    }

    /// Mean position in cell units, x first.
    pub fn mean(&self) -> [f64; D] {
        let mut m = [0.0; D];
        self.grid.for_each_cell(|i, c| {
            let p = self.mass[i];
            for (mk, &ck) in m.iter_mut().zip(&c.0) {
                *mk += p * ck as f64;
            }
        });
        m
    }

    /// The marginal of one axis: the mass summed over every other axis (`len = extent(axis)`).
    pub fn axis_marginal(&self, axis: usize) -> Vec<f64> {
        let n = self.grid.extent(axis);
        let mut out = vec![0.0; n];
        if axis >= D {
            out[0] = 1.0;
            return out;
        }
        self.grid
            .for_each_cell(|i, c| out[c.0[axis]] += self.mass[i]);
        out
    }

    /// Total variation distance `0.5 * sum |p - q|` to another marginal on the same grid.
    pub fn total_variation(&self, other: &GridMarginal<D>) -> Result<f64> {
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
    pub fn max_abs_diff(&self, other: &GridMarginal<D>) -> Result<f64> {
        self.grid.ensure_same(&other.grid)?;
        Ok(self
            .mass
            .iter()
            .zip(&other.mass)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max))
    }

    /// The masses as nested arrays, outermost axis first: `[x]` in 1D, `[y][x]` in 2D,
    /// `[z][y][x]` in 3D, as in the scenario format.
    #[cfg(feature = "serde")]
    pub fn to_json(&self) -> serde_json::Value {
        nested_json(&self.mass, &self.grid.dims)
    }
}

/// Nested arrays of `values` with extents `dims` (x first), outermost axis first; shared with
/// the scenario format's writer.
#[cfg(feature = "serde")]
pub(crate) fn nested_json(values: &[f64], dims: &[usize]) -> serde_json::Value {
    match dims.split_last() {
        None | Some((_, [])) => serde_json::Value::from(values.to_vec()),
        Some((&outer, inner)) => {
            let chunk = values.len() / outer;
            serde_json::Value::Array(
                values
                    .chunks(chunk.max(1))
                    .map(|c| nested_json(c, inner))
                    .collect(),
            )
        }
    }
}

impl GridMarginal<2> {
    /// The masses as `height` rows of `width` values (`rows[y][x]`), as in the scenario format.
    pub fn rows(&self) -> Vec<Vec<f64>> {
        self.mass
            .chunks(self.grid.width())
            .map(<[f64]>::to_vec)
            .collect()
    }
}

impl GridMarginal<3> {
    /// The masses as `depth` layers of `height` rows of `width` values (`[z][y][x]`), as in the
    /// scenario format.
    pub fn layers(&self) -> Vec<Vec<Vec<f64>>> {
        let (w, h) = (self.grid.width(), self.grid.height());
        self.mass
            .chunks(w * h)
            .map(|layer| layer.chunks(w).map(<[f64]>::to_vec).collect())
            .collect()
    }

    /// The 2D marginal of the `z` slice `z` (renormalised); an error if the slice has no mass or
    /// lies outside.
    pub fn slice_z(&self, z: usize) -> Result<GridMarginal<2>> {
        let (w, h, d) = (self.grid.width(), self.grid.height(), self.grid.depth());
        if z >= d {
            return Err(Error::OutOfGrid {
                cell: format!("z = {z}"),
                grid: self.grid.to_string(),
            });
        }
        let grid = Grid2::new(w, h)?;
        GridMarginal::from_weights(grid, self.mass[z * w * h..(z + 1) * w * h].to_vec())
    }

    /// The 2D marginal over `(x, y)`, summed over z.
    pub fn project_z(&self) -> GridMarginal<2> {
        let (w, h) = (self.grid.width(), self.grid.height());
        let mut m = vec![0.0; w * h];
        for layer in self.mass.chunks(w * h) {
            m.iter_mut().zip(layer).for_each(|(a, b)| *a += b);
        }
        GridMarginal {
            grid: Grid { dims: [w, h] },
            mass: m,
        }
    }
}

/// The smallest, the largest (NaN passed over) and the sum of `values`, four lanes at a time.
fn lane_stats(values: &[f64]) -> (f64, f64, f64) {
    use wide::f64x4;
    let (chunks, tail) = values.as_chunks::<4>();
    let inf = f64::INFINITY;
    let (mut lo, mut hi, mut sum) = (f64x4::splat(inf), f64x4::splat(-inf), f64x4::ZERO);
    for c in chunks {
        let v = f64x4::from(*c);
        lo = v.fast_min(lo);
        hi = v.fast_max(hi);
        sum += v;
    }
    let (lo, hi, sum) = (lo.to_array(), hi.to_array(), sum.to_array());
    let mut out = (
        lo.into_iter().fold(inf, f64::min),
        hi.into_iter().fold(-inf, f64::max),
        (sum[0] + sum[1]) + (sum[2] + sum[3]),
    );
    for &v in tail {
        out = (out.0.min(v), out.1.max(v), out.2 + v);
    }
    out
}

/// The sum of `values[i] * scale`, four lanes at a time.
fn lane_sum_scaled(values: &[f64], scale: f64) -> f64 {
    use wide::f64x4;
    let (chunks, tail) = values.as_chunks::<4>();
    let (k, mut sum) = (f64x4::splat(scale), f64x4::ZERO);
    for c in chunks {
        sum += f64x4::from(*c) * k;
    }
    let s = sum.to_array();
    tail.iter()
        .fold((s[0] + s[1]) + (s[2] + s[3]), |acc, &v| acc + v * scale)
}

/// Index of the largest value (the first among ties; 0 for an empty slice). NaN values are
/// passed over, unless the first value is NaN: then the answer is 0.
pub fn argmax(values: &[f64]) -> usize {
    use wide::f64x4;
    let Some(&first) = values.first() else {
        return 0;
    };
    if first.is_nan() {
        return 0;
    }
    // The maximum four lanes at a time (`maxpd(v, m)` keeps `m` when `v` is NaN), then the
    // first index holding it.
    let (chunks, tail) = values.as_chunks::<4>();
    let mut m = f64x4::splat(first);
    for c in chunks {
        m = f64x4::from(*c).fast_max(m);
    }
    let max = tail
        .iter()
        .chain(&m.to_array())
        .fold(first, |m, &v| if v > m { v } else { m });
    values.iter().position(|&v| v == max).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn argmax_is_the_first_largest() {
        /// The plain definition: the first index strictly above everything before it.
        fn reference(v: &[f64]) -> usize {
            let mut best = 0;
            for (i, &x) in v.iter().enumerate() {
                if x > v[best] {
                    best = i;
                }
            }
            best
        }
        let cases: Vec<Vec<f64>> = vec![
            vec![],
            vec![3.0],
            vec![f64::NAN, 5.0, 1.0],
            vec![1.0, f64::NAN, 7.0, 7.0, f64::NAN, 2.0],
            vec![-3.0, -1.0, -2.0, -1.0, -5.0, -1.0, -0.5, -9.0, -0.5],
            vec![0.0, -0.0, 0.0, 0.0, -0.0],
            (0..37).map(|i| ((i * 7919) % 31) as f64).collect(),
            (0..64).map(|i| if i == 63 { 2.0 } else { 1.0 }).collect(),
            (0..9)
                .map(|i| if i % 2 == 0 { f64::NAN } else { -(i as f64) })
                .collect(),
        ];
        for v in &cases {
            assert_eq!(argmax(v), reference(v), "{v:?}");
        }
    }

    #[test]
    fn index_roundtrip_and_walls() {
        let g = Grid2::new(3, 2).unwrap();
        for i in 0..g.len() {
            assert_eq!(g.index(g.cell(i).unwrap()).unwrap(), i);
        }
        assert_eq!(g.cell(4).unwrap(), Cell::new(1, 1));
        assert!(g.cell(6).is_err());
        assert!(g.touches(Cell::new(2, 1), Wall::RIGHT));
        assert!(g.touches(Cell::new(2, 1), Wall::UP));
        assert!(!g.touches(Cell::new(1, 0), Wall::LEFT));
        assert!(g.touches(Cell::new(1, 0), Wall::DOWN));
        assert!(!g.touches(Cell::new(1, 0), Wall::Z_MIN));
        assert_eq!(g.offset(Cell::new(0, 0), [-1, 0]), None);
        assert_eq!(g.offset(Cell::new(0, 0), [2, 1]), Some(Cell::new(2, 1)));
        assert_eq!(g.offset(Cell::new(0, 0), [i64::MAX, 0]), None);
    }

    #[test]
    fn indexing_is_checked() {
        // (5, 0) on a 3-wide grid is not the cell (2, 1).
        let g = Grid2::new(3, 2).unwrap();
        assert!(matches!(
            g.index(Cell::new(5, 0)),
            Err(Error::OutOfGrid { .. })
        ));
        assert!(g.index(Cell::new(0, 2)).is_err());
        let g3 = Grid3::new(3, 2, 4).unwrap();
        assert!(g3.index(Cell::at([0, 0, 4])).is_err());
        assert_eq!(g3.index(Cell::at([2, 1, 3])).unwrap(), 23);
        assert_eq!(g3.strides(), [1, 3, 6]);
        for i in 0..g3.len() {
            assert_eq!(g3.index(g3.cell(i).unwrap()).unwrap(), i);
        }
        // The infallible forms refuse, in release builds too, rather than alias a cell.
        let aliased = std::panic::catch_unwind(|| g.index_inside(Cell::new(5, 0)));
        assert!(aliased.is_err());
        assert!(std::panic::catch_unwind(|| g.cell_inside(6)).is_err());
        assert_eq!(g.index_inside(Cell::new(2, 1)), 5);
        let g1 = Grid1::new(5).unwrap();
        assert_eq!(g1.index(Cell::at([4])).unwrap(), 4);
        assert_eq!((g1.height(), g1.depth()), (1, 1));
    }

    #[test]
    fn lines_visit_every_row_in_order() {
        let g = Grid3::new(2, 3, 2).unwrap();
        let mut seen = Vec::new();
        g.for_each_line(|start, outer| seen.push((start, outer[1], outer[2])));
        assert_eq!(
            seen,
            vec![
                (0, 0, 0),
                (2, 1, 0),
                (4, 2, 0),
                (6, 0, 1),
                (8, 1, 1),
                (10, 2, 1)
            ]
        );
    }

    #[test]
    fn cells_and_box_runs_walk_in_index_order() {
        let g = Grid3::new(4, 3, 2).unwrap();
        let mut seen = Vec::new();
        g.for_each_cell(|i, c| seen.push((i, c)));
        let expect: Vec<_> = (0..g.len()).map(|i| (i, g.cell(i).unwrap())).collect();
        assert_eq!(seen, expect);
        let ranges = g.clip([1, -1, 1], [2, 1, 5]);
        let mut runs = Vec::new();
        g.for_each_run_in(&ranges, |r| runs.push(r));
        // x in 1..3, y in 0..2, z = 1: two rows of the upper layer.
        assert_eq!(runs, vec![13..15, 17..19]);
        let mut none = 0;
        g.for_each_run_in(&g.clip([5, 0, 0], [6, 0, 0]), |_| none += 1);
        g.for_each_run_in(&[0..5, 0..1, 0..1], |_| none += 1);
        assert_eq!(none, 0);
    }

    #[test]
    fn grid_rejects_empty_and_huge() {
        assert!(Grid2::new(0, 3).is_err());
        assert!(Grid2::new(usize::MAX, 2).is_err());
        assert!(Grid2::new(1 << 20, 1 << 13).is_err());
        assert!(Grid2::new(8192, 8192).is_ok() && Grid2::new(8192, 8193).is_err());
        assert!(Grid3::new(400, 400, 0).is_err());
        assert!(Grid3::new(406, 406, 406).is_ok() && Grid3::new(407, 407, 407).is_err());
        assert!(Grid::<4>::from_dims([1, 1, 1, 1]).is_err());
    }

    #[test]
    fn marginal_normalises_and_rejects_bad_weights() {
        let g = Grid2::new(2, 2).unwrap();
        let m = GridMarginal::from_weights(g, vec![1.0, 1.0, 2.0, 0.0]).unwrap();
        assert_eq!(m.mass(), &[0.25, 0.25, 0.5, 0.0]);
        assert_eq!(m.map_cell(), Cell::new(0, 1));
        assert_eq!(m.rows(), vec![vec![0.25, 0.25], vec![0.5, 0.0]]);
        let tiny = GridMarginal::from_weights(g, vec![5e-324, 5e-324, 0.0, 0.0]).unwrap();
        assert_eq!(tiny.mass(), &[0.5, 0.5, 0.0, 0.0]);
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
        assert_eq!(m.at(Cell::new(7, 0)), 0.0);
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

    #[test]
    fn box_prior_in_3d_and_projections() {
        let g = Grid3::new(3, 2, 4).unwrap();
        let m = GridMarginal::uniform_box(g, Cell::at([1, 0, 2]), Cell::at([2, 1, 3])).unwrap();
        for c in g.cells() {
            let inside = (1..=2).contains(&c.x()) && (2..=3).contains(&c.z());
            assert_eq!(m.at(c), if inside { 0.125 } else { 0.0 }, "{c}");
        }
        assert_eq!(m.mean(), [1.5, 0.5, 2.5]);
        assert_eq!(m.axis_marginal(2), vec![0.0, 0.0, 0.5, 0.5]);
        let p = m.project_z();
        assert_eq!(p.mass(), &[0.0, 0.25, 0.25, 0.0, 0.25, 0.25]);
        assert_eq!(m.slice_z(3).unwrap().mass(), p.mass());
        assert!(m.slice_z(0).is_err() && m.slice_z(4).is_err());
        assert_eq!(m.layers()[2][1], vec![0.0, 0.125, 0.125]);
    }
}
