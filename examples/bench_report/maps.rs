//! The known-map rows of the bench report: the histogram filter's wall update and its measured
//! and commanded moves on an n x n room, each with and without a map of three boxes (about 3 %
//! of the cells), so that the cost of the map is the ratio of each pair of rows.
//!
//! - `map_walls`: an update by a reading of the four walls (left and down felt, right and up
//!   not) with a sensor of p_detect 0.9, p_false 0.05; calls alternate it with the opposite
//!   reading, so the belief stays spread.
//! - `map_measured`: a measured move by (2, 1) cells, then by (-2, -1).
//! - `map_commanded`: a commanded move by (5, 3) cells, then by (-5, -3), with a 3 x 3 noise
//!   kernel (0.8 at the centre, 0.05 on each side).
//!
//! Each runs on one thread from a uniform belief over the free cells.

use haptic::prelude::*;

use super::{Args, Res, measure};

/// Three boxes in an n x n room: 3 % of its cells, away from the walls and from each other.
fn three_boxes(n: usize) -> Res<GridMap> {
    let grid = Grid2::new(n, n)?;
    let at = |f: f64| ((f * n as f64) as usize).min(n - 1);
    let boxes = [
        (Cell::new(at(0.2), at(0.2)), Cell::new(at(0.3), at(0.3))),
        (Cell::new(at(0.6), at(0.5)), Cell::new(at(0.7), at(0.55))),
        (Cell::new(at(0.4), at(0.75)), Cell::new(at(0.45), at(0.85))),
    ];
    Ok(GridMap::from_boxes(grid, &boxes)?)
}

/// A filter over an n x n room, with the three boxes or without a map.
fn filter(n: usize, with_map: bool) -> Res<HistogramFilter> {
    let grid = Grid2::new(n, n)?;
    let sensor = ContactSensor::new(0, 0.9, 0.05)?;
    let f = HistogramFilter::new(GridMarginal::uniform(grid), sensor)?;
    Ok(if with_map {
        f.with_map(three_boxes(n)?)?
    } else {
        f
    })
}

/// Times `step(filter, flip)` on alternating calls.
fn alternate(
    n: usize,
    with_map: bool,
    a: &Args,
    mut step: impl FnMut(&mut HistogramFilter, bool) -> Result<(), Error>,
) -> Res<(f64, f64)> {
    let mut f = filter(n, with_map)?;
    let mut flip = false;
    measure(
        || {
            flip = !flip;
            step(&mut f, flip)?;
            Ok(())
        },
        a.samples,
        a.min_sample_ms * 1e-3,
    )
}

fn walls(n: usize, with_map: bool, a: &Args) -> Res<(f64, f64)> {
    let felt = Reading::walls([Some(true), Some(false), Some(true), Some(false)]);
    let opposite = Reading::walls([Some(false), Some(true), Some(false), Some(true)]);
    alternate(n, with_map, a, |f, flip| {
        f.update(if flip { &felt } else { &opposite })
    })
}

fn measured(n: usize, with_map: bool, a: &Args) -> Res<(f64, f64)> {
    alternate(n, with_map, a, |f, flip| {
        let s = if flip { 1 } else { -1 };
        f.predict(&GridMove::by([2 * s, s]))
    })
}

fn commanded(n: usize, with_map: bool, a: &Args) -> Res<(f64, f64)> {
    let k = NoiseKernel::new([[0.0, 0.05, 0.0], [0.05, 0.8, 0.05], [0.0, 0.05, 0.0]])?;
    alternate(n, with_map, a, |f, flip| {
        let s = if flip { 1 } else { -1 };
        f.predict(&GridMove::commanded_by([5 * s, 3 * s]).with_noise(k))
    })
}

pub fn walls_nomap(n: usize, a: &Args) -> Res<(f64, f64)> {
    walls(n, false, a)
}
pub fn walls_map(n: usize, a: &Args) -> Res<(f64, f64)> {
    walls(n, true, a)
}
pub fn measured_nomap(n: usize, a: &Args) -> Res<(f64, f64)> {
    measured(n, false, a)
}
pub fn measured_map(n: usize, a: &Args) -> Res<(f64, f64)> {
    measured(n, true, a)
}
pub fn commanded_nomap(n: usize, a: &Args) -> Res<(f64, f64)> {
    commanded(n, false, a)
}
pub fn commanded_map(n: usize, a: &Args) -> Res<(f64, f64)> {
    commanded(n, true, a)
}
