//! Motion primitives on row-major grids: the whole-cell shift and the 3x3 noise kernel of
//! [`GridMove`], dropping mass that leaves the grid.
//!
//! They are the building blocks of every grid backend's motion update and of the per-agent
//! blocks of the joint table. Each reads `src` and overwrites `dst` completely; none allocates.

use crate::grid::Grid2;
use crate::world::{GridMove, NoiseKernel};

/// `dst(x, y) = src(x - dx, y - dy)`, zero where the source lies off the grid.
///
/// # Panics
/// If `src` or `dst` is not one grid long (a programming error, never user input).
pub fn shift_into(grid: Grid2, src: &[f64], dst: &mut [f64], dx: i64, dy: i64) {
    let (w, h) = (grid.width(), grid.height());
    assert!(src.len() == w * h && dst.len() == w * h, "buffer length");
    dst.fill(0.0);
    if dx.unsigned_abs() >= w as u64 || dy.unsigned_abs() >= h as u64 {
        return;
    }
    let (dx, dy) = (dx as isize, dy as isize);
    let xs = (dx.max(0) as usize)..(w as isize + dx.min(0)) as usize;
    let len = xs.len();
    for y in 0..h {
        let sy = y as isize - dy;
        if sy < 0 || sy >= h as isize {
            continue;
        }
        let drow = y * w;
        let srow = sy as usize * w;
        let sx = (xs.start as isize - dx) as usize;
        dst[drow + xs.start..drow + xs.start + len]
            .copy_from_slice(&src[srow + sx..srow + sx + len]);
    }
}

/// `dst(x, y) = sum_{i,j} k[j][i] src(x - (i - 1), y - (j - 1))`: mass at each cell spreads by
/// `(i - 1, j - 1)` with weight `k[j][i]`; what would leave the grid is dropped.
///
/// # Panics
/// If `src` or `dst` is not one grid long.
pub fn noise_into(grid: Grid2, kernel: &NoiseKernel, src: &[f64], dst: &mut [f64]) {
    let (w, h) = (grid.width(), grid.height());
    assert!(src.len() == w * h && dst.len() == w * h, "buffer length");
    dst.fill(0.0);
    let k = kernel.weights();
    for (j, row) in k.iter().enumerate() {
        let oy = j as isize - 1;
        for (i, &wk) in row.iter().enumerate() {
            if wk == 0.0 {
                continue;
            }
            let ox = i as isize - 1;
            // Destination columns x with source x - ox inside [0, w).
            let x0 = ox.max(0) as usize;
            let x1 = (w as isize + ox.min(0)).max(0) as usize;
            if x0 >= x1 {
                continue;
            }
            for y in 0..h {
                let sy = y as isize - oy;
                if sy < 0 || sy >= h as isize {
                    continue;
                }
                let d = &mut dst[y * w + x0..y * w + x1];
                let sx0 = (x0 as isize - ox) as usize;
                let s = &src[sy as usize * w + sx0..sy as usize * w + sx0 + (x1 - x0)];
                for (d, s) in d.iter_mut().zip(s) {
                    *d += wk * s;
                }
            }
        }
    }
}

/// Applies a whole [`GridMove`]: `dst = noise(shift(src))`, using `tmp` as scratch when there
/// is noise. All three buffers are one grid long.
pub fn apply_move(grid: Grid2, mv: &GridMove, src: &[f64], dst: &mut [f64], tmp: &mut [f64]) {
    match &mv.noise {
        Some(k) if !k.is_identity() => {
            shift_into(grid, src, tmp, mv.dx, mv.dy);
            noise_into(grid, k, tmp, dst);
        }
        _ => shift_into(grid, src, dst, mv.dx, mv.dy),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute_shift(grid: Grid2, src: &[f64], dx: i64, dy: i64) -> Vec<f64> {
        let mut out = vec![0.0; grid.len()];
        for c in grid.cells() {
            if let Some(t) = grid.offset(c, dx, dy) {
                out[grid.index(t)] += src[grid.index(c)];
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
                shift_into(g, &src, &mut dst, dx, dy);
                assert_eq!(dst, brute_shift(g, &src, dx, dy), "({dx}, {dy})");
            }
        }
        shift_into(g, &src, &mut dst, i64::MIN, 0);
        assert!(dst.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn noise_scatters_and_drops() {
        let g = Grid2::new(3, 3).unwrap();
        let k = NoiseKernel::new([[0.0, 0.1, 0.0], [0.2, 0.4, 0.1], [0.0, 0.2, 0.0]]).unwrap();
        let mut src = vec![0.0; 9];
        src[0] = 1.0; // corner (0, 0)
        let mut dst = vec![0.0; 9];
        noise_into(g, &k, &src, &mut dst);
        // Stays: 0.4; moves +x (i = 2, j = 1): 0.1 to (1, 0); moves +y (j = 2): 0.2 to (0, 1).
        // Moves -x (0.2) and -y (0.1) leave the grid.
        let expect = [0.4, 0.1, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0];
        for (a, b) in dst.iter().zip(expect) {
            assert!((a - b).abs() < 1e-15);
        }
    }
}
