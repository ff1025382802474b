//! The dual proposal of wall readings on a grid frame: states drawn from the readings'
//! likelihood, piecewise constant per cell.

use haptic_core::map::GridMap;
use haptic_core::replay::{wall_log_likelihood, wall_log_likelihood_on};
use haptic_core::{
    Cell, ContactSensor, Grid, GridFrame, Point, Result, Wall, WallFactors, WallReadings,
};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use std::sync::OnceLock;

use super::DualProposal;

/// The wall readings of one step by a [`ContactSensor`] on a [`GridFrame`] in 1 to 3
/// dimensions, as a [`DualProposal`] over points: `q(x | z)` is proportional to `p(z | x)` on
/// the contact manifold, the cells that touch a wall (or, on a map, an obstacle) in a
/// direction that reads a contact, and zero elsewhere. The likelihood is constant on each
/// cell: a cell is drawn by its likelihood, then a point uniformly inside it. Off the manifold
/// a reading of contact can only be a false alarm, and the filter weighs the states there by
/// its motion particles alone.
///
/// In the bare room ([`WallContact::new`]) the likelihood is a product of one factor per axis
/// ([`ContactSensor::wall_log_factors`]). With a sensor that never raises a false alarm every
/// possible cell is on the manifold and `q` is that product: one coordinate is drawn per axis,
/// from a table of that axis's factors (building it costs the sum of the extents). Otherwise
/// `q` is a table over the cells of the walls read (building it costs their number). On a
/// known map ([`WallContact::on_map`]) the obstacles are walls too and `q` is a table over the
/// cells (building it costs one likelihood per cell). A table is built at the first draw or
/// density, so a step that draws no dual particle pays for the likelihood alone. The
/// log-likelihood is [`wall_log_likelihood`] or [`wall_log_likelihood_on`], value for value.
///
/// The reading reports a contact when some wall reads `true`; its
/// [contact probability](DualProposal::contact_probability) is then the probability that a
/// reading 1 comes from a contact rather than a false alarm, `p_detect / (p_detect + p_false)`
/// (1 for a perfect sensor), and 0 otherwise.
///
/// ```
/// use haptic_core::{ContactSensor, Grid2, GridFrame, Point2, WallReadings};
/// use haptic_particle::{DualProposal, WallContact};
/// use rand::{RngExt, SeedableRng};
///
/// let frame = GridFrame::unit(Grid2::new(5, 4)?);
/// // The left wall felt by a perfect sensor: every draw is in the first column.
/// let walls = WallReadings::new([Some(true), None, None, None]);
/// let q = WallContact::new(ContactSensor::perfect(0), frame, &walls);
/// assert_eq!(q.contact_probability(), 1.0);
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
/// let (p, log_q) = q.sample(rng.random(), &mut rng).unwrap();
/// assert!(p.x < 1.0 && q.log_likelihood(&p) == 0.0);
/// assert!((log_q - (0.25f64).ln()).abs() < 1e-12); // uniform on a 1 x 4 strip
/// assert_eq!(q.log_likelihood(&Point2::new(2.5, 1.5)), f64::NEG_INFINITY);
/// // A sensor with false alarms: a state off the left wall is possible, but not drawn.
/// let noisy = WallContact::new(ContactSensor::new(0, 0.9, 0.05)?, frame, &walls);
/// assert!(noisy.log_likelihood(&Point2::new(2.5, 1.5)) > f64::NEG_INFINITY);
/// assert_eq!(noisy.log_density(&Point2::new(2.5, 1.5)), f64::NEG_INFINITY);
/// assert!((noisy.log_density(&Point2::new(0.5, 1.5)) - (0.25f64).ln()).abs() < 1e-12);
/// # Ok::<(), haptic_core::Error>(())
/// ```
pub struct WallContact<'a, const D: usize> {
    log_l: Box<dyn Fn(&Point<D>) -> f64 + Send + Sync>,
    frame: GridFrame<D>,
    sensor: ContactSensor,
    walls: WallReadings<D>,
    /// The known map, `None` in the bare room.
    map: Option<&'a GridMap<D>>,
    /// The table `q` draws from, built at the first draw or density: a step that draws no
    /// dual particle never builds it.
    table: OnceLock<Table<D>>,
    contact: f64,
}

impl<const D: usize> std::fmt::Debug for WallContact<'_, D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WallContact")
            .field("frame", &self.frame)
            .field("contact", &self.contact)
            .finish_non_exhaustive()
    }
}

/// A categorical distribution: cumulative probabilities and log-probabilities, with a guide
/// table (Chen and Asau's): `guide[k]` is the first index whose cumulative probability passes
/// `k / K`, so an inversion starts next to its answer and walks a step or two.
#[derive(Clone, Debug)]
struct Categorical {
    cum: Vec<f64>,
    log_p: Vec<f64>,
    guide: Vec<usize>,
    last: usize,
}

impl Categorical {
    /// From log-weights; `None` if none is positive and finite.
    fn from_logs(logs: &[f64]) -> Option<Self> {
        let max = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !max.is_finite() {
            return None;
        }
        let mut acc = 0.0;
        let mut cum: Vec<f64> = logs
            .iter()
            .map(|&l| {
                acc += (l - max).exp();
                acc
            })
            .collect();
        let ln_total = acc.ln();
        cum.iter_mut().for_each(|c| *c /= acc);
        let last = logs.iter().rposition(|&l| l > f64::NEG_INFINITY)?;
        let log_p = logs.iter().map(|&l| l - max - ln_total).collect();
        let k = cum.len();
        let mut guide = Vec::with_capacity(k);
        let mut i = 0;
        for j in 0..k {
            let at = j as f64 / k as f64;
            while i < last && cum[i] <= at {
                i += 1;
            }
            guide.push(i);
        }
        Some(Categorical {
            cum,
            log_p,
            guide,
            last,
        })
    }

    /// The index that the uniform `u` in `[0, 1)` falls on (the inverse of the cumulative
    /// distribution), its log-probability, and where `u` fell inside its interval (a uniform
    /// in `[0, 1)` again, for the next axis of a product).
    fn draw(&self, u: f64) -> (usize, f64, f64) {
        let k = ((u * self.guide.len() as f64) as usize).min(self.guide.len() - 1);
        let mut i = self.guide[k];
        while i < self.last && self.cum[i] <= u {
            i += 1;
        }
        let below = if i == 0 { 0.0 } else { self.cum[i - 1] };
        let width = self.cum[i] - below;
        let rest = if width > 0.0 {
            ((u - below) / width).clamp(0.0, 1.0f64.next_down())
        } else {
            0.0
        };
        (i, self.log_p[i], rest)
    }
}

#[derive(Clone, Debug)]
enum Table<const D: usize> {
    /// One table per axis (the bare room, no false alarms).
    Axes(Vec<Categorical>),
    /// One table over every cell of the grid, in index order (a known map).
    Cells(Categorical),
    /// One table over the listed cells (by index, increasing): the bare room's walls read.
    Listed(Vec<usize>, Categorical),
    /// Nothing to draw from: the reading is impossible on the manifold.
    Empty,
}

/// Whether an agent at `cell` touches, on `map`, a wall whose reading is a contact.
fn on_manifold<const D: usize>(map: &GridMap<D>, walls: &WallReadings<D>, cell: Cell<D>) -> bool {
    Wall::all(D).any(|w| walls.get(w) == Some(true) && map.touches(cell, w))
}

/// The bare room's cells on the walls that `walls` reads as a contact, by index (increasing),
/// and the table of their log-likelihoods (the sums of the axis factors).
fn wall_cells<const D: usize>(
    grid: Grid<D>,
    walls: &WallReadings<D>,
    factors: &WallFactors<D>,
) -> Option<(Vec<usize>, Categorical)> {
    let mut cells = Vec::new();
    for w in Wall::all(D).filter(|&w| walls.get(w) == Some(true)) {
        // The face's cells: the wall's axis pinned, the others free.
        let mut dims = grid.dims();
        dims[w.axis] = 1;
        let face = Grid::from_dims(dims).ok()?;
        for i in 0..face.len() {
            let mut c = face.cell_inside(i);
            c.0[w.axis] = if w.max { grid.extent(w.axis) - 1 } else { 0 };
            cells.push(grid.index_inside(c));
        }
    }
    cells.sort_unstable();
    cells.dedup();
    let logs: Vec<f64> = cells
        .iter()
        .map(|&i| {
            let c = grid.cell_inside(i);
            (0..D).map(|k| factors.axis(k)[c.0[k]]).sum()
        })
        .collect();
    Some((cells, Categorical::from_logs(&logs)?))
}

/// The contact probability of `walls` read by `sensor` (see [`WallContact`]).
fn contact_of<const D: usize>(sensor: ContactSensor, walls: &WallReadings<D>) -> f64 {
    let touched = walls.0.iter().flatten().any(|r| *r == Some(true));
    let (d, f) = (sensor.p_detect(), sensor.p_false());
    if touched && d + f > 0.0 {
        d / (d + f)
    } else {
        0.0
    }
}

impl<'a, const D: usize> WallContact<'a, D> {
    /// The readings `walls` of `sensor` in the bare room of `frame`'s grid.
    pub fn new(sensor: ContactSensor, frame: GridFrame<D>, walls: &WallReadings<D>) -> Self {
        WallContact {
            log_l: Box::new(wall_log_likelihood(sensor, frame, walls)),
            frame,
            sensor,
            walls: *walls,
            map: None,
            table: OnceLock::new(),
            contact: contact_of(sensor, walls),
        }
    }

    /// The readings `walls` of `sensor` on a known map of `frame`'s grid (its obstacles are
    /// walls; occupied cells are impossible). Errors: a map on another grid
    /// ([`haptic_core::Error::GridMismatch`]).
    pub fn on_map(
        sensor: ContactSensor,
        frame: GridFrame<D>,
        map: &'a GridMap<D>,
        walls: &WallReadings<D>,
    ) -> Result<Self> {
        frame.grid().ensure_same(&map.grid())?;
        Ok(WallContact {
            log_l: Box::new(wall_log_likelihood_on(sensor, frame, map, walls)),
            frame,
            sensor,
            walls: *walls,
            map: Some(map),
            table: OnceLock::new(),
            contact: contact_of(sensor, walls),
        })
    }

    /// The table `q` draws from (built at the first call).
    fn table(&self) -> &Table<D> {
        self.table.get_or_init(|| {
            let (grid, walls) = (self.frame.grid(), &self.walls);
            if let Some(map) = self.map {
                // One likelihood per cell of the manifold.
                let logs: Vec<f64> = (0..grid.len())
                    .map(|i| {
                        let c = grid.cell_inside(i);
                        if on_manifold(map, walls, c) {
                            (self.log_l)(&self.frame.world_from_cell(c))
                        } else {
                            f64::NEG_INFINITY
                        }
                    })
                    .collect();
                return Categorical::from_logs(&logs).map_or(Table::Empty, Table::Cells);
            }
            let mut factors = WallFactors::new(grid);
            self.sensor.wall_log_factors(grid, walls, &mut factors);
            if self.sensor.p_false() == 0.0 {
                let axes: Option<Vec<Categorical>> = (0..D)
                    .map(|k| Categorical::from_logs(factors.axis(k)))
                    .collect();
                axes.map_or(Table::Empty, Table::Axes)
            } else {
                wall_cells(grid, walls, &factors).map_or(Table::Empty, |(c, t)| Table::Listed(c, t))
            }
        })
    }
}

impl<const D: usize> DualProposal<Point<D>> for WallContact<'_, D> {
    fn log_likelihood(&self, state: &Point<D>) -> f64 {
        (self.log_l)(state)
    }

    /// The log-probability of the state's cell in the table, less the log of a cell's
    /// volume; `-inf` outside the grid or off the manifold.
    fn log_density(&self, state: &Point<D>) -> f64 {
        let Some(c) = self.frame.cell_from_world(state) else {
            return f64::NEG_INFINITY;
        };
        let grid = self.frame.grid();
        let log_p = match self.table() {
            Table::Empty => return f64::NEG_INFINITY,
            Table::Axes(axes) => axes.iter().zip(c.0).map(|(a, i)| a.log_p[i]).sum(),
            Table::Cells(t) => t.log_p[grid.index_inside(c)],
            Table::Listed(cells, t) => match cells.binary_search(&grid.index_inside(c)) {
                Ok(k) => t.log_p[k],
                Err(_) => return f64::NEG_INFINITY,
            },
        };
        log_p - D as f64 * self.frame.cell_size().ln()
    }

    fn contact_probability(&self) -> f64 {
        self.contact
    }

    /// A cell by its likelihood, by inverting the cumulative distribution over the cells at
    /// `u` (in the bare room the cells are ordered with the first axis slowest, and `u` is
    /// inverted axis by axis: where it fell inside the first axis's interval picks the second
    /// axis's index, and so on), then a point uniformly inside it (one uniform from `rng` per
    /// axis, in axis order).
    fn sample(&self, u: f64, rng: &mut ChaCha8Rng) -> Option<(Point<D>, f64)> {
        let h = self.frame.cell_size();
        let grid = self.frame.grid();
        let (cell, log_p) = match self.table() {
            Table::Empty => return None,
            Table::Axes(axes) => {
                let mut c = [0; D];
                let (mut log_p, mut u) = (0.0, u);
                for (k, a) in axes.iter().enumerate() {
                    let (i, l, rest) = a.draw(u);
                    (c[k], u) = (i, rest);
                    log_p += l;
                }
                (Cell(c), log_p)
            }
            Table::Cells(t) => {
                let (i, l, _) = t.draw(u);
                (grid.cell_inside(i), l)
            }
            Table::Listed(cells, t) => {
                let (i, l, _) = t.draw(u);
                (grid.cell_inside(cells[i]), l)
            }
        };
        let mut p = self.frame.world_from_cell(cell);
        for k in 0..D {
            p[k] += h * (rng.random::<f64>() - 0.5);
        }
        Some((p, log_p - D as f64 * h.ln()))
    }
}
