//! Motion primitives on grids of any dimension (x fastest in memory): the whole-cell shift and
//! the 3^D noise kernel of [`GridMove`], dropping mass that leaves the grid.
//!
//! They are the building blocks of every grid backend's motion update and of the per-agent
//! blocks of the joint table. Each reads `src` and overwrites `dst` completely; none allocates.
//! Buffers that are not one grid long are [`Error::ShapeMismatch`](crate::Error::ShapeMismatch),
//! with `dst` untouched.

use crate::Result;
use crate::grid::Grid;
use crate::logspace::check_len;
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

/// Applies a whole [`GridMove`]: `dst = noise(shift(src))`, using `tmp` as scratch when there
/// is noise. All three buffers must be one grid long.
pub fn apply_move<const D: usize>(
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
