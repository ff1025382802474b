//! The per-object memory of likelihood functions and its dense caches.
//!
//! Displacements and offsets live on the same "offset grid" of `(2 n_0 - 1) x ... x (2 n_{D-1} -
//! 1)` values `d`, `|d_k| < n_k`: every displacement at which a surviving hypothesis can take a
//! reading, and every offset `delta = O - A_0` between an object and a start cell. Like the grid,
//! the offset grid stores x fastest.

// Per-axis loops index several `[_; D]` arrays at once.
#![allow(clippy::needless_range_loop)]

use haptic_core::{Error, Grid, Result};

/// Geometry of the offset grid of a grid with extents `n`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Offsets<const D: usize> {
    /// The grid's extents.
    pub n: [i64; D],
    /// The offset grid's extents, `2 n_k - 1`.
    pub dims: [usize; D],
    /// The offset grid's strides.
    pub strides: [usize; D],
}

impl<const D: usize> Offsets<D> {
    pub fn new(grid: Grid<D>) -> Self {
        let n = grid.dims().map(|e| e as i64);
        let dims = n.map(|e| (2 * e - 1) as usize);
        Offsets {
            n,
            dims,
            strides: strides_of(dims),
        }
    }

    /// The number of offsets.
    pub fn len(&self) -> usize {
        self.dims.iter().product()
    }

    /// The number of offsets, computed without overflow, for a budget check.
    pub fn len_u128(grid: Grid<D>) -> u128 {
        grid.dims().iter().map(|&e| 2 * e as u128 - 1).product()
    }

    /// Index of the offset `d`, if it lies on the offset grid.
    #[inline]
    pub fn index(&self, d: [i64; D]) -> Option<usize> {
        let mut i = 0;
        for k in 0..D {
            // `|d_k| < n_k`, compared before adding so that no `d` overflows.
            if d[k] <= -self.n[k] || d[k] >= self.n[k] {
                return None;
            }
            let c = d[k] + self.n[k] - 1;
            i += c as usize * self.strides[k];
        }
        Some(i)
    }

    /// The offset at an index.
    #[inline]
    pub fn offset(&self, mut i: usize) -> [i64; D] {
        let mut d = [0; D];
        for k in 0..D {
            d[k] = (i % self.dims[k]) as i64 - (self.n[k] - 1);
            i /= self.dims[k];
        }
        d
    }
}

/// The strides of extents `dims` stored x fastest. The offset grid and the FFT's padded boxes
/// may hold more than [`haptic_core::grid::MAX_GRID_CELLS`] values, so they are no `Grid`: this
/// and [`for_each_line_of`] are their only line-walk helpers (real grids use `Grid`'s).
pub(crate) fn strides_of<const D: usize>(dims: [usize; D]) -> [usize; D] {
    let mut s = [1; D];
    for k in 1..D {
        s[k] = s[k - 1] * dims[k - 1];
    }
    s
}

/// Calls `f(start, outer)` for every line along x of extents `dims` stored x fastest (see
/// [`strides_of`]): the line holds `start .. start + dims[0]`, `outer` its coordinates along the
/// other axes (`outer[0]` is 0).
pub(crate) fn for_each_line_of<const D: usize>(
    dims: [usize; D],
    mut f: impl FnMut(usize, [usize; D]),
) {
    let w = dims[0];
    let lines: usize = dims[1..].iter().product();
    let mut outer = [0; D];
    for l in 0..lines {
        f(l * w, outer);
        for k in 1..D {
            outer[k] += 1;
            if outer[k] < dims[k] {
                break;
            }
            outer[k] = 0;
        }
    }
}

/// The number of displacements of the box footprint `[-r_k, r_k]` (without overflow, for a
/// budget check).
pub(crate) fn footprint_len<const D: usize>(r: [i64; D]) -> u128 {
    r.iter().map(|&r| 2 * r as u128 + 1).product()
}

/// Every displacement of the box footprint `[-r_0, r_0] x ... x [-r_{D-1}, r_{D-1}]`, x fastest,
/// allocated fallibly ([`Error::OutOfMemory`]).
pub(crate) fn footprint<const D: usize>(r: [i64; D]) -> Result<Vec<[i64; D]>> {
    let side = r.map(|r| (2 * r + 1) as usize);
    let count: usize = side.iter().product();
    let mut out = Vec::new();
    out.try_reserve_exact(count)
        .map_err(|_| Error::OutOfMemory {
            what: "the sensor footprint",
            bytes: footprint_len(r) * std::mem::size_of::<[i64; D]>() as u128,
        })?;
    out.extend((0..count).map(|mut t| {
        let mut e = [0; D];
        for k in 0..D {
            e[k] = (t % side[k]) as i64 - r[k];
            t /= side[k];
        }
        e
    }));
    Ok(out)
}

/// The start cells `a` of `grid` for which `a + d` lies on the grid, one range per axis (as
/// [`Grid::clip`] gives them).
#[inline]
pub(crate) fn shifted_box<const D: usize>(
    grid: Grid<D>,
    d: [i64; D],
) -> [std::ops::Range<usize>; D] {
    let dims = grid.dims();
    grid.clip(
        std::array::from_fn(|k| -d[k]),
        std::array::from_fn(|k| dims[k] as i64 - 1 - d[k]),
    )
}

/// A box of grid cells, one index range per axis (as [`Grid::clip`] gives them); empty when
/// some range is.
pub(crate) type Region<const D: usize> = [std::ops::Range<usize>; D];

/// The whole grid as a [`Region`].
pub(crate) fn full_region<const D: usize>(grid: Grid<D>) -> Region<D> {
    grid.dims().map(|n| 0..n)
}

/// The cells two regions share.
pub(crate) fn intersect<const D: usize>(a: &Region<D>, b: &Region<D>) -> Region<D> {
    std::array::from_fn(|k| {
        let (lo, hi) = (a[k].start.max(b[k].start), a[k].end.min(b[k].end));
        if lo < hi { lo..hi } else { 0..0 }
    })
}

/// The region `r + d`, clipped to the grid.
pub(crate) fn translate<const D: usize>(grid: Grid<D>, r: &Region<D>, d: [i64; D]) -> Region<D> {
    if r.iter().any(|x| x.is_empty()) {
        return std::array::from_fn(|_| 0..0);
    }
    grid.clip(
        std::array::from_fn(|k| r[k].start as i64 + d[k]),
        std::array::from_fn(|k| r[k].end as i64 - 1 + d[k]),
    )
}

/// The smallest region holding every nonzero value of a per-cell buffer.
pub(crate) fn support_region<const D: usize>(grid: Grid<D>, values: &[f64]) -> Region<D> {
    support_region_in(grid, values, &full_region(grid))
}

/// The smallest region holding every nonzero value of a per-cell buffer inside `within` (the
/// values outside it are not read).
pub(crate) fn support_region_in<const D: usize>(
    grid: Grid<D>,
    values: &[f64],
    within: &Region<D>,
) -> Region<D> {
    let mut lo = [usize::MAX; D];
    let mut hi = [0usize; D];
    let xs = within[0].clone();
    for_each_line_in(grid, within, |s, outer| {
        let line = &values[s + xs.start..s + xs.end];
        if let Some(first) = line.iter().position(|&v| v != 0.0) {
            let last = line.iter().rposition(|&v| v != 0.0).unwrap_or(first);
            lo[0] = lo[0].min(xs.start + first);
            hi[0] = hi[0].max(xs.start + last + 1);
            for k in 1..D {
                lo[k] = lo[k].min(outer[k]);
                hi[k] = hi[k].max(outer[k] + 1);
            }
        }
    });
    if lo[0] == usize::MAX {
        return std::array::from_fn(|_| 0..0);
    }
    std::array::from_fn(|k| lo[k]..hi[k])
}

/// Calls `f(line, outer)` for every line along x that `region` crosses, in index order: `line`
/// is the index of the line's first cell (x = 0), `outer` its coordinates along the other axes
/// (`outer[0]` is 0); nothing for an empty region.
pub(crate) fn for_each_line_in<const D: usize>(
    grid: Grid<D>,
    region: &Region<D>,
    mut f: impl FnMut(usize, [usize; D]),
) {
    if region.iter().any(|r| r.is_empty()) {
        return;
    }
    let strides = grid.strides();
    let mut outer: [usize; D] = std::array::from_fn(|k| if k == 0 { 0 } else { region[k].start });
    loop {
        f((1..D).map(|k| outer[k] * strides[k]).sum(), outer);
        let mut k = 1;
        loop {
            if k >= D {
                return;
            }
            outer[k] += 1;
            if outer[k] < region[k].end {
                break;
            }
            outer[k] = region[k].start;
            k += 1;
        }
    }
}

/// The largest value of a per-cell buffer inside `region` (0 if none is positive).
pub(crate) fn max_in<const D: usize>(grid: Grid<D>, region: &Region<D>, values: &[f64]) -> f64 {
    let mut max = 0.0f64;
    grid.for_each_run_in(region, |r| {
        max = values[r].iter().copied().fold(max, f64::max);
    });
    max
}

/// Zeroes the cells of `dirty` outside `keep` in a per-cell buffer.
pub(crate) fn zero_outside<const D: usize>(
    grid: Grid<D>,
    buf: &mut [f64],
    dirty: &Region<D>,
    keep: &Region<D>,
) {
    fill_outside(grid, buf, dirty, keep, 0.0);
}

/// Sets the cells of `dirty` outside `keep` to `value` in a per-cell buffer.
pub(crate) fn fill_outside<const D: usize>(
    grid: Grid<D>,
    buf: &mut [f64],
    dirty: &Region<D>,
    keep: &Region<D>,
    value: f64,
) {
    let (dx, kx) = (dirty[0].clone(), keep[0].clone());
    grid.for_each_run_in(dirty, |r| {
        let c = grid.cell_inside(r.start);
        if kx.is_empty() || !(1..D).all(|k| keep[k].contains(&c[k])) {
            buf[r].fill(value);
            return;
        }
        let line = r.start - dx.start;
        let left = dx.start..dx.end.min(kx.start);
        let right = dx.start.max(kx.end)..dx.end;
        for part in [left, right] {
            if !part.is_empty() {
                buf[line + part.start..line + part.end].fill(value);
            }
        }
    });
}

/// The index shift `sum_k d_k stride_k` of a displacement (meaningful where both ends lie on the
/// grid).
#[inline]
pub(crate) fn index_shift<const D: usize>(strides: [usize; D], d: [i64; D]) -> isize {
    (0..D).map(|k| d[k] as isize * strides[k] as isize).sum()
}

/// What one object's memory holds at one displacement: counts of readings 1 and 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Counts {
    pub ones: u64,
    pub zeros: u64,
}

/// `n * ln(p)` with `0 * ln(0) = 0`.
#[inline]
fn n_ln(n: u64, p: f64) -> f64 {
    if n == 0 { 0.0 } else { n as f64 * p.ln() }
}

/// The log-likelihoods of a displacement's readings, in contact and out of contact.
#[derive(Clone, Copy, Debug)]
pub(crate) struct EntryLikelihood {
    /// `ln prod g(y, 1)`.
    pub inside: f64,
    /// `ln prod g(y, 0)`.
    pub outside: f64,
}

impl EntryLikelihood {
    pub fn of(c: Counts, p_detect: f64, p_false: f64) -> Self {
        EntryLikelihood {
            inside: n_ln(c.ones, p_detect) + n_ln(c.zeros, 1.0 - p_detect),
            outside: n_ln(c.ones, p_false) + n_ln(c.zeros, 1.0 - p_false),
        }
    }

    /// A hard constraint: impossible out of contact, so the object must be in the footprint.
    pub fn is_hard(&self) -> bool {
        self.outside == f64::NEG_INFINITY
    }

    /// Its share of the object's constant: `outside` for soft entries, `inside` for hard ones.
    pub fn constant(&self) -> f64 {
        if self.is_hard() {
            self.inside
        } else {
            self.outside
        }
    }

    /// Its log-ratio on the footprint (soft entries only).
    pub fn log_ratio(&self) -> f64 {
        if self.is_hard() {
            0.0
        } else {
            self.inside - self.outside
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::{Grid2, Grid3};

    #[test]
    fn offset_index_roundtrip() {
        let g = Grid3::new(3, 2, 4).unwrap();
        let off = Offsets::new(g);
        assert_eq!(off.dims, [5, 3, 7]);
        assert_eq!(off.len(), 105);
        assert_eq!(Offsets::len_u128(g), 105);
        for i in 0..off.len() {
            assert_eq!(off.index(off.offset(i)), Some(i));
        }
        assert_eq!(off.index([3, 0, 0]), None);
        assert_eq!(off.index([-2, -1, -3]), Some(0));
    }

    #[test]
    fn runs_cover_the_shifted_box() {
        let g = Grid2::new(4, 3).unwrap();
        for dx in -4..=4 {
            for dy in -3..=3 {
                let mut seen = vec![false; g.len()];
                g.for_each_run_in(&shifted_box(g, [dx, dy]), |r| {
                    seen[r].iter_mut().for_each(|v| *v = true);
                });
                for c in g.cells() {
                    let i = g.index(c).unwrap();
                    assert_eq!(
                        seen[i],
                        g.offset(c, [dx, dy]).is_some(),
                        "{c} by ({dx}, {dy})"
                    );
                }
            }
        }
        assert_eq!(footprint([1, 1, 1]).unwrap().len(), 27);
        assert_eq!(footprint_len([1, 1, 1]), 27);
        assert_eq!(footprint([0, 0]).unwrap(), vec![[0, 0]]);
        assert_eq!(footprint([1, 0]).unwrap(), vec![[-1, 0], [0, 0], [1, 0]]);
    }
}
