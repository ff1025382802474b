//! Motion primitives on grids of any dimension (x fastest in memory): the whole-cell shift and
//! the 3^D noise kernel of [`GridMove`], under either [`MotionModel`], on a bare room or a
//! known [`GridMap`].
//!
//! They are the building blocks of every grid backend's motion update and of the per-agent
//! blocks of the joint table. Each reads `src` and overwrites `dst` completely; none allocates.
//! Buffers that are not one grid long are [`Error::ShapeMismatch`](crate::Error::ShapeMismatch),
//! with `dst` untouched.
//!
//! A measured move drops the mass that leaves the grid or lands on an occupied cell; a
//! commanded move keeps it, stopped where it was blocked ([`GridMap::commanded_destination`]
//! is the per-cell rule). The passes copy runs of cells away from obstacles and apply the
//! per-cell rule only on the lines that cross an obstacle, at the cells that pile up against
//! one, and (for noise) on the cells next to one.
//!
//! ```
//! use haptic_core::map::GridMap;
//! use haptic_core::motion::apply_move_on;
//! use haptic_core::{Cell, Grid2, GridMove};
//!
//! // A 5 x 1 corridor with an obstacle at x = 3; all the mass at x = 0.
//! let map = GridMap::from_boxes(Grid2::new(5, 1)?, &[(Cell::new(3, 0), Cell::new(3, 0))])?;
//! let src = [1.0, 0.0, 0.0, 0.0, 0.0];
//! let (mut dst, mut tmp) = ([0.0; 5], [0.0; 5]);
//! // Commanded four cells right: the agent stops against the obstacle.
//! apply_move_on(&map, &GridMove::by([4, 0]).commanded(), &src, &mut dst, &mut tmp)?;
//! assert_eq!(dst, [0.0, 0.0, 1.0, 0.0, 0.0]);
//! // Measured four cells right: it would have passed the obstacle, to x = 4.
//! apply_move_on(&map, &GridMove::by([4, 0]), &src, &mut dst, &mut tmp)?;
//! assert_eq!(dst, [0.0, 0.0, 0.0, 0.0, 1.0]);
//! # Ok::<(), haptic_core::Error>(())
//! ```

use crate::Result;
use crate::grid::Grid;
use crate::logspace::check_len;
use crate::map::{GridMap, MotionModel};
use crate::world::{GridMove, NoiseKernel};

/// Calls `f(dst_start, src_start, len)` for every run of cells along x that the displacement
/// `delta` maps inside the grid: `dst[dst_start + i]` receives `src[src_start + i]`.
fn for_each_run<const D: usize>(
    grid: Grid<D>,
    delta: [i64; D],
    mut f: impl FnMut(usize, usize, usize),
) {
    let dims = grid.dims();
    if (0..D).any(|k| delta[k].unsigned_abs() >= dims[k] as u64) {
        return;
    }
    // The destination box whose sources lie on the grid, and the index shift to the source.
    let lo = delta.map(|d| d.max(0));
    let hi: [i64; D] = std::array::from_fn(|k| dims[k] as i64 - 1 + delta[k].min(0));
    let strides = grid.strides();
    let shift: i64 = (0..D).map(|k| delta[k] * strides[k] as i64).sum();
    grid.for_each_run_in(&grid.clip(lo, hi), |run| {
        f(run.start, (run.start as i64 - shift) as usize, run.len());
    });
}

/// `ShapeMismatch` unless `src` and `dst` are one grid long.
fn check_buffers<const D: usize>(grid: Grid<D>, src: &[f64], dst: &[f64]) -> Result<()> {
    check_len("motion source", grid.len(), src.len())?;
    check_len("motion destination", grid.len(), dst.len())
}

/// `dst(c) = src(c - delta)`, zero where the source lies off the grid.
pub fn shift_into<const D: usize>(
    grid: Grid<D>,
    src: &[f64],
    dst: &mut [f64],
    delta: [i64; D],
) -> Result<()> {
    check_buffers(grid, src, dst)?;
    dst.fill(0.0);
    for_each_run(grid, delta, |d, s, len| {
        dst[d..d + len].copy_from_slice(&src[s..s + len]);
    });
    Ok(())
}

/// `dst(c) += weight * src(c - delta)` where the source lies on the grid.
pub fn shift_add_into<const D: usize>(
    grid: Grid<D>,
    src: &[f64],
    dst: &mut [f64],
    delta: [i64; D],
    weight: f64,
) -> Result<()> {
    check_buffers(grid, src, dst)?;
    shift_add(grid, src, dst, delta, weight);
    Ok(())
}

/// [`shift_add_into`] on checked buffers.
fn shift_add<const D: usize>(
    grid: Grid<D>,
    src: &[f64],
    dst: &mut [f64],
    delta: [i64; D],
    weight: f64,
) {
    for_each_run(grid, delta, |d, s, len| {
        for (d, s) in dst[d..d + len].iter_mut().zip(&src[s..s + len]) {
            *d += weight * s;
        }
    });
}

/// `dst(c) = sum_o k(o) src(c - o)` over the kernel's offsets `o` in `{-1, 0, 1}^D`: mass at each
/// cell spreads by `o` with weight `k(o)`; what would leave the grid is dropped.
pub fn noise_into<const D: usize>(
    grid: Grid<D>,
    kernel: &NoiseKernel<D>,
    src: &[f64],
    dst: &mut [f64],
) -> Result<()> {
    check_buffers(grid, src, dst)?;
    dst.fill(0.0);
    for (off, w) in kernel.taps() {
        shift_add(grid, src, dst, off, w);
    }
    Ok(())
}

/// Applies a whole [`GridMove`] in the bare room of `grid`: `dst = noise(shift(src))`, using
/// `tmp` as scratch. All three buffers must be one grid long. A commanded move builds the
/// room's [`GridMap`] on each call: a filter that moves often holds one and calls
/// [`apply_move_on`].
pub fn apply_move<const D: usize>(
    grid: Grid<D>,
    mv: &GridMove<D>,
    src: &[f64],
    dst: &mut [f64],
    tmp: &mut [f64],
) -> Result<()> {
    match mv.model {
        MotionModel::Measured => measured_move(grid, mv, src, dst, tmp),
        MotionModel::Commanded => apply_move_on(&GridMap::empty(grid), mv, src, dst, tmp),
    }
}

/// [`apply_move`] under the measured model.
fn measured_move<const D: usize>(
    grid: Grid<D>,
    mv: &GridMove<D>,
    src: &[f64],
    dst: &mut [f64],
    tmp: &mut [f64],
) -> Result<()> {
    check_len("motion scratch", grid.len(), tmp.len())?;
    match &mv.noise {
        Some(k) if !k.is_identity() => {
            shift_into(grid, src, tmp, mv.delta)?;
            noise_into(grid, k, tmp, dst)
        }
        _ => shift_into(grid, src, dst, mv.delta),
    }
}

/// Applies a whole [`GridMove`] on a known map, under the move's [`MotionModel`]: the shift,
/// then the noise kernel, each offset under the same rule (measured: mass whose destination is
/// outside or occupied is dropped, after the shift and after the noise; commanded: each unit
/// step that is blocked is not taken). `tmp` is scratch; all three buffers must be one grid
/// long. With an empty map a measured move is [`apply_move`]'s, bit for bit, and so is a
/// commanded one whose mass never meets a wall.
pub fn apply_move_on<const D: usize>(
    map: &GridMap<D>,
    mv: &GridMove<D>,
    src: &[f64],
    dst: &mut [f64],
    tmp: &mut [f64],
) -> Result<()> {
    let grid = map.grid();
    check_buffers(grid, src, dst)?;
    check_len("motion scratch", grid.len(), tmp.len())?;
    let noise = mv.noise.filter(|k| !k.is_identity());
    match mv.model {
        MotionModel::Measured => {
            match &noise {
                Some(k) => {
                    shift_into(grid, src, tmp, mv.delta)?;
                    map.clear_occupied(tmp);
                    noise_into(grid, k, tmp, dst)?;
                }
                None => shift_into(grid, src, dst, mv.delta)?,
            }
            map.clear_occupied(dst);
        }
        MotionModel::Commanded => match &noise {
            Some(k) => {
                commanded_shift(map, mv.delta, src, tmp, dst);
                commanded_noise(map, k, tmp, dst);
            }
            None => commanded_shift(map, mv.delta, src, dst, tmp),
        },
    }
    Ok(())
}

/// `out = C(src)` for the commanded displacement `delta`, one axis after another (x first),
/// `scratch` holding the intermediate results.
fn commanded_shift<const D: usize>(
    map: &GridMap<D>,
    delta: [i64; D],
    src: &[f64],
    out: &mut [f64],
    scratch: &mut [f64],
) {
    let axes: Vec<usize> = (0..D).filter(|&k| delta[k] != 0).collect();
    if axes.is_empty() {
        out.copy_from_slice(src);
        return;
    }
    // The last axis writes `out`: alternate backwards from it.
    let mut into_out = axes.len() % 2 == 1;
    for (i, &k) in axes.iter().enumerate() {
        match (i, into_out) {
            (0, true) => commanded_axis(map, k, delta[k], src, out),
            (0, false) => commanded_axis(map, k, delta[k], src, scratch),
            (_, true) => commanded_axis(map, k, delta[k], scratch, out),
            (_, false) => commanded_axis(map, k, delta[k], out, scratch),
        }
        into_out = !into_out;
    }
}

/// `dst = C_{k,d}(src)`: every cell's mass moves up to `|d|` cells along axis `k`, stopping
/// before the first outside or occupied cell.
fn commanded_axis<const D: usize>(
    map: &GridMap<D>,
    k: usize,
    d: i64,
    src: &[f64],
    dst: &mut [f64],
) {
    let grid = map.grid();
    let n = grid.extent(k);
    let stride = grid.strides()[k];
    let occupied = |i: usize| map.is_occupied_index(i);
    if k == 0 {
        let blocked = &map.lines(0).blocked;
        let mut next = blocked.iter().peekable();
        grid.for_each_line(|start, _| {
            if next.next_if_eq(&&start).is_some() {
                line_commanded(src, dst, (start, 1, n), d, occupied, true);
            } else {
                segment_commanded(src, dst, (start, 1), (0, n - 1), d, true);
            }
        });
        return;
    }
    // Every line as if it were clear, whole rows at a time; then the lines that cross an
    // obstacle are mended where the obstacle changes them.
    let mut ranges: [std::ops::Range<usize>; D] = std::array::from_fn(|a| 0..grid.extent(a));
    ranges[k] = 0..1;
    grid.for_each_run_in(&ranges, |run| {
        rows_commanded(src, dst, run.start, run.len(), stride, n, d);
    });
    for &base in &map.lines(k).blocked {
        line_commanded(src, dst, (base, stride, n), d, occupied, false);
    }
}

/// The commanded move by `d` along one line (`n` cells from `base`, `stride` apart): each free
/// segment separately, occupied cells zero. Without `copy_interior` the line is mended after
/// [`rows_commanded`] moved it as if it were clear: only the cells that the obstacles change
/// are written (see [`segment_commanded`]).
fn line_commanded(
    src: &[f64],
    dst: &mut [f64],
    (base, stride, n): (usize, usize, usize),
    d: i64,
    occupied: impl Fn(usize) -> bool,
    copy_interior: bool,
) {
    let mut j = 0;
    while j < n {
        if occupied(base + j * stride) {
            dst[base + j * stride] = 0.0;
            j += 1;
            continue;
        }
        let a = j;
        while j < n && !occupied(base + j * stride) {
            j += 1;
        }
        segment_commanded(src, dst, (base, stride), (a, j - 1), d, copy_interior);
    }
}

/// The commanded move by `d` within the free segment `[a, b]` of a line: the cells that would
/// pass its end pile up there. Without `copy_interior` only the cells within `|d|` of the
/// segment's start (for `d > 0`; of its end for `d < 0`), whose sources lie past it, and the
/// cell its mass piles on are written: the others are a plain shift.
fn segment_commanded(
    src: &[f64],
    dst: &mut [f64],
    (base, stride): (usize, usize),
    (a, b): (usize, usize),
    d: i64,
    copy_interior: bool,
) {
    let at = |j: usize| base + j * stride;
    // The largest shift that means anything inside the segment.
    let e = (d.unsigned_abs() as usize).min(b - a);
    if d > 0 {
        let end = if copy_interior { b } else { (a + e).min(b) };
        for j in a..end {
            dst[at(j)] = if j >= a + e { src[at(j - e)] } else { 0.0 };
        }
        dst[at(b)] = (b - e..=b).map(|j| src[at(j)]).sum::<f64>();
    } else {
        let start = if copy_interior {
            a + 1
        } else {
            (b - e).max(a) + 1
        };
        for j in start..=b {
            dst[at(j)] = if j + e <= b { src[at(j + e)] } else { 0.0 };
        }
        dst[at(a)] = (a..=a + e).map(|j| src[at(j)]).sum::<f64>();
    }
}

/// The commanded move by `d` along axis `k` for a run of `len` clear lines side by side along x
/// (from `base`, `stride` between cells along `k`, `n` cells long): whole rows at a time.
fn rows_commanded(
    src: &[f64],
    dst: &mut [f64],
    base: usize,
    len: usize,
    stride: usize,
    n: usize,
    d: i64,
) {
    let row = |j: usize| base + j * stride..base + j * stride + len;
    let e = (d.unsigned_abs() as usize).min(n - 1);
    let (edge, first_piled) = if d > 0 { (n - 1, n - 1 - e) } else { (0, 0) };
    for j in 0..n {
        if j == edge {
            continue;
        }
        let from = if d > 0 {
            j.checked_sub(e)
        } else {
            Some(j + e).filter(|&s| s < n)
        };
        match from {
            Some(s) => dst.copy_within_from(src, row(s), row(j).start),
            None => dst[row(j)].fill(0.0),
        }
    }
    // The edge row: every row within `e` of it piles there.
    let (lo, hi) = if d > 0 { (first_piled, n - 1) } else { (0, e) };
    dst.copy_within_from(src, row(lo), row(edge).start);
    for s in lo + 1..=hi {
        let r = row(edge);
        for (o, &v) in dst[r].iter_mut().zip(&src[row(s)]) {
            *o += v;
        }
    }
}

/// Copying a range of another slice into this one.
trait CopyFrom {
    fn copy_within_from(&mut self, src: &[f64], from: std::ops::Range<usize>, to: usize);
}

impl CopyFrom for [f64] {
    fn copy_within_from(&mut self, src: &[f64], from: std::ops::Range<usize>, to: usize) {
        let len = from.len();
        self[to..to + len].copy_from_slice(&src[from]);
    }
}

/// `dst = sum_o k(o) C_o(src)` over the kernel's unit offsets `o`, each under the commanded
/// rule: a plain shift for the cells whose neighbourhood is free, the per-cell rule for the
/// cells next to an outside or occupied cell.
fn commanded_noise<const D: usize>(
    map: &GridMap<D>,
    kernel: &NoiseKernel<D>,
    src: &[f64],
    dst: &mut [f64],
) {
    let grid = map.grid();
    let strides = grid.strides();
    dst.fill(0.0);
    for (off, w) in kernel.taps() {
        let shift: i64 = (0..D).map(|k| off[k] * strides[k] as i64).sum();
        for r in map.inner_runs() {
            let to = (r.start as i64 + shift) as usize;
            for (d, s) in dst[to..to + r.len()].iter_mut().zip(&src[r.clone()]) {
                *d += w * s;
            }
        }
        for &i in map.near_cells() {
            if src[i] != 0.0 {
                let to = map.commanded_destination(grid.cell_inside(i), off);
                dst[grid.index_inside(to)] += w * src[i];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{Grid2, Grid3};

    fn brute_shift<const D: usize>(grid: Grid<D>, src: &[f64], delta: [i64; D]) -> Vec<f64> {
        let mut out = vec![0.0; grid.len()];
        for c in grid.cells() {
            if let Some(t) = grid.offset(c, delta) {
                out[grid.index(t).unwrap()] += src[grid.index(c).unwrap()];
            }
        }
        out
    }

    #[test]
    fn shift_matches_brute_force() {
        let g = Grid2::new(5, 4).unwrap();
        let src: Vec<f64> = (0..20).map(|i| i as f64 + 1.0).collect();
        let mut dst = vec![0.0; 20];
        for dx in -6..=6 {
            for dy in -5..=5 {
                shift_into(g, &src, &mut dst, [dx, dy]).unwrap();
                assert_eq!(dst, brute_shift(g, &src, [dx, dy]), "({dx}, {dy})");
            }
        }
        shift_into(g, &src, &mut dst, [i64::MIN, 0]).unwrap();
        assert!(dst.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn shift_matches_brute_force_in_3d_and_1d() {
        let g = Grid3::new(4, 3, 3).unwrap();
        let src: Vec<f64> = (0..g.len()).map(|i| i as f64 + 1.0).collect();
        let mut dst = vec![0.0; g.len()];
        for dx in -4..=4 {
            for dy in -3..=3 {
                for dz in -3..=3 {
                    shift_into(g, &src, &mut dst, [dx, dy, dz]).unwrap();
                    assert_eq!(
                        dst,
                        brute_shift(g, &src, [dx, dy, dz]),
                        "({dx}, {dy}, {dz})"
                    );
                }
            }
        }
        let g1 = crate::grid::Grid1::new(5).unwrap();
        let src = [1.0, 2.0, 3.0, 4.0, 5.0];
        let mut dst = [0.0; 5];
        shift_into(g1, &src, &mut dst, [2]).unwrap();
        assert_eq!(dst, [0.0, 0.0, 1.0, 2.0, 3.0]);
    }

    #[test]
    fn noise_scatters_and_drops() {
        let g = Grid2::new(3, 3).unwrap();
        let k = NoiseKernel::new([[0.0, 0.1, 0.0], [0.2, 0.4, 0.1], [0.0, 0.2, 0.0]]).unwrap();
        let mut src = vec![0.0; 9];
        src[0] = 1.0; // corner (0, 0)
        let mut dst = vec![0.0; 9];
        noise_into(g, &k, &src, &mut dst).unwrap();
        // Stays: 0.4; moves +x (i = 2, j = 1): 0.1 to (1, 0); moves +y (j = 2): 0.2 to (0, 1).
        // Moves -x (0.2) and -y (0.1) leave the grid.
        let expect = [0.4, 0.1, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0];
        for (a, b) in dst.iter().zip(expect) {
            assert!((a - b).abs() < 1e-15);
        }
    }

    #[test]
    fn noise_in_3d_moves_mass_by_each_tap() {
        let g = Grid3::new(3, 3, 3).unwrap();
        let mut k = [[[0.0; 3]; 3]; 3];
        k[1][1][1] = 0.5; // stay
        k[2][1][1] = 0.3; // +z
        k[1][0][2] = 0.2; // +x, -y
        let k = NoiseKernel::new_3d(k).unwrap();
        let mut src = vec![0.0; 27];
        let centre = g.index(crate::Cell::at([1, 1, 1])).unwrap();
        src[centre] = 1.0;
        let mut dst = vec![0.0; 27];
        noise_into(g, &k, &src, &mut dst).unwrap();
        assert_eq!(dst[centre], 0.5);
        assert_eq!(dst[g.index(crate::Cell::at([1, 1, 2])).unwrap()], 0.3);
        assert_eq!(dst[g.index(crate::Cell::at([2, 0, 1])).unwrap()], 0.2);
        assert!((dst.iter().sum::<f64>() - 1.0).abs() < 1e-15);
    }

    /// The per-cell rule, cell by cell: the reference the passes are checked against.
    fn brute_move<const D: usize>(map: &GridMap<D>, mv: &GridMove<D>, src: &[f64]) -> Vec<f64> {
        let g = map.grid();
        let step = |src: &[f64], delta: [i64; D], w: f64, out: &mut Vec<f64>| {
            for c in g.cells() {
                let m = src[g.index(c).unwrap()];
                if m == 0.0 || map.is_occupied(c) {
                    continue;
                }
                let to = match mv.model {
                    MotionModel::Measured => map.measured_destination(c, delta),
                    MotionModel::Commanded => Some(map.commanded_destination(c, delta)),
                };
                if let Some(t) = to {
                    out[g.index(t).unwrap()] += w * m;
                }
            }
        };
        let mut shifted = vec![0.0; g.len()];
        step(src, mv.delta, 1.0, &mut shifted);
        match &mv.noise {
            None => shifted,
            Some(k) => {
                let mut out = vec![0.0; g.len()];
                for (off, w) in k.taps() {
                    step(&shifted, off, w, &mut out);
                }
                out
            }
        }
    }

    /// A map of `boxes` random boxes (some of one cell) and a random mass on its free cells.
    fn random_case<const D: usize>(
        grid: Grid<D>,
        boxes: usize,
        rng: &mut impl rand::Rng,
    ) -> (GridMap<D>, Vec<f64>) {
        use rand::RngExt;
        let dims = grid.dims();
        let mut map = GridMap::empty(grid);
        for _ in 0..boxes {
            let lo: [usize; D] = std::array::from_fn(|k| rng.random_range(0..dims[k]));
            let hi: [usize; D] =
                std::array::from_fn(|k| (lo[k] + rng.random_range(0..2)).min(dims[k] - 1));
            map = map.with_box(crate::Cell(lo), crate::Cell(hi)).unwrap();
        }
        let src = (0..grid.len())
            .map(|i| {
                if map.is_occupied_index(i) || rng.random_bool(0.2) {
                    0.0
                } else {
                    rng.random::<f64>()
                }
            })
            .collect();
        (map, src)
    }

    fn check_against_brute<const D: usize>(grid: Grid<D>, seed: u64) {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let taps = 3usize.pow(D as u32);
        for case in 0..60 {
            let (map, src) = random_case(grid, case % 4, &mut rng);
            let delta: [i64; D] = std::array::from_fn(|_| rng.random_range(-6i64..=6));
            let weights: Vec<f64> = (0..taps)
                .map(|_| {
                    if rng.random_bool(0.5) {
                        rng.random::<f64>()
                    } else {
                        0.0
                    }
                })
                .collect();
            let noise = NoiseKernel::from_weights(&weights).ok();
            for model in [MotionModel::Measured, MotionModel::Commanded] {
                let mut mv = GridMove::by(delta).with_model(model);
                mv.noise = if case % 2 == 0 { noise } else { None };
                let (mut dst, mut tmp) = (vec![9.0; grid.len()], vec![9.0; grid.len()]);
                apply_move_on(&map, &mv, &src, &mut dst, &mut tmp).unwrap();
                let want = brute_move(&map, &mv, &src);
                for (i, (a, b)) in dst.iter().zip(&want).enumerate() {
                    assert!(
                        (a - b).abs() < 1e-12,
                        "case {case} {mv:?} cell {i}: {a} vs {b}"
                    );
                }
                if model == MotionModel::Commanded {
                    let kept = mv.noise.map_or(1.0, |k| k.weights().iter().sum::<f64>());
                    let (s, d): (f64, f64) = (src.iter().sum(), dst.iter().sum());
                    assert!((d - kept * s).abs() < 1e-12 * s.max(1.0), "mass {s} -> {d}");
                }
            }
        }
    }

    #[test]
    fn moves_on_maps_match_the_per_cell_rule() {
        check_against_brute(crate::grid::Grid1::new(9).unwrap(), 1);
        check_against_brute(Grid2::new(7, 5).unwrap(), 2);
        check_against_brute(Grid2::new(1, 6).unwrap(), 3);
        check_against_brute(Grid3::new(5, 4, 3).unwrap(), 4);
    }

    /// With an empty map a measured move is `apply_move`'s, and a commanded move whose mass
    /// stays away from the walls too, bit for bit.
    #[test]
    fn empty_maps_change_nothing_in_the_interior() {
        let g = Grid2::new(9, 8).unwrap();
        let map = GridMap::empty(g);
        let mut src = vec![0.0; g.len()];
        for (i, c) in g.cells().enumerate() {
            if (3..=5).contains(&c.x()) && (3..=4).contains(&c.y()) {
                src[i] = 0.1 + i as f64 * 1e-3;
            }
        }
        let k = NoiseKernel::new([[0.05, 0.1, 0.0], [0.2, 0.4, 0.1], [0.0, 0.1, 0.05]]).unwrap();
        for mv in [GridMove::shift(2, -1), GridMove::shift(-1, 2).with_noise(k)] {
            let (mut a, mut b, mut t) = (vec![0.0; 72], vec![0.0; 72], vec![0.0; 72]);
            apply_move(g, &mv, &src, &mut a, &mut t).unwrap();
            apply_move_on(&map, &mv.commanded(), &src, &mut b, &mut t).unwrap();
            assert_eq!(a, b);
            apply_move_on(&map, &mv, &src, &mut b, &mut t).unwrap();
            assert_eq!(a, b);
        }
    }

    #[test]
    fn buffers_of_the_wrong_length_are_errors() {
        let g = Grid2::new(3, 2).unwrap();
        let src = [1.0; 6];
        let mut dst = [7.0; 6];
        let mut short = [7.0; 5];
        let shape = |r: Result<()>| matches!(r, Err(crate::Error::ShapeMismatch { .. }));
        assert!(shape(shift_into(g, &src, &mut short, [1, 0])));
        assert!(shape(shift_into(g, &src[..5], &mut dst, [1, 0])));
        assert!(shape(shift_add_into(g, &src, &mut short, [1, 0], 0.5)));
        let k = NoiseKernel::new([[0.0, 0.1, 0.0], [0.2, 0.4, 0.1], [0.0, 0.2, 0.0]]).unwrap();
        assert!(shape(noise_into(g, &k, &src, &mut short)));
        let mv = GridMove::by([1, 0]);
        assert!(shape(apply_move(g, &mv, &src, &mut dst, &mut short)));
        // Nothing was written.
        assert_eq!(dst, [7.0; 6]);
        assert_eq!(short, [7.0; 5]);
    }
}
