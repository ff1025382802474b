//! The per-object memory of likelihood functions and its dense caches.
//!
//! Displacements and offsets live on the same "offset grid" of `(2W - 1) x (2H - 1)` values
//! `(dx, dy)`, `|dx| < W`, `|dy| < H`: every displacement at which a surviving hypothesis can
//! take a reading, and every offset `delta = O - A_0` between an object and a start cell.

use haptic_core::Grid2;

/// Geometry of the offset grid of a `W x H` grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Offsets {
    pub w: i64,
    pub h: i64,
    pub ow: usize,
    pub oh: usize,
}

impl Offsets {
    pub fn new(grid: Grid2) -> Self {
        let (w, h) = (grid.width() as i64, grid.height() as i64);
        Offsets {
            w,
            h,
            ow: (2 * w - 1) as usize,
            oh: (2 * h - 1) as usize,
        }
    }

    pub fn len(&self) -> usize {
        self.ow * self.oh
    }

    /// Index of `(dx, dy)`, if it lies on the offset grid.
    #[inline]
    pub fn index(&self, dx: i64, dy: i64) -> Option<usize> {
        let (x, y) = (dx + self.w - 1, dy + self.h - 1);
        (x >= 0 && y >= 0 && (x as usize) < self.ow && (y as usize) < self.oh)
            .then(|| y as usize * self.ow + x as usize)
    }

    /// `(dx, dy)` of an index.
    #[inline]
    pub fn offset(&self, i: usize) -> (i64, i64) {
        (
            (i % self.ow) as i64 - (self.w - 1),
            (i / self.ow) as i64 - (self.h - 1),
        )
    }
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
