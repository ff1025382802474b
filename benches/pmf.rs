//! Point-mass filter motion updates, renormalisation included (the timed call is one
//! `predict`), from fixed smooth priors:
//!
//! - `pmf_motion`: 256x256, 512x512 and 1024x1024 grids, the workload the Python peers time
//!   for 2D motion: a sub-cell shift by `(vx, vy) = (-0.6, 1.35)` cells and an
//!   isotropic Gaussian blur of 1.5 cells (truncated at 4 sigma), zero boundary.
//! - `pmf_motion_3d`: 50^3 and 100^3 grids, the peers' 3D motion workload: a shift by `(vx, vy, vz) = (0.4, -0.7, 1.2)` cells and
//!   the same blur, zero boundary.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use haptic::core::{Grid, GridFrame, GridMarginal, Vector};
use haptic::pmf::{PmfConfig, PointMassFilter};
use haptic::prelude::BayesFilter;
use std::hint::black_box;

/// The peers' prior on a cube of side `side`: a smooth bump plus a floor,
/// `1e-3 + exp(-20 |p - c|^2)` with `p` in `[0, 1)^D` and `c = (0.5, 0.4, 0.6)`.
fn prior<const D: usize>(side: usize) -> GridMarginal<D> {
    let grid = Grid::<D>::from_dims([side; D]).expect("grid");
    let centre = [0.5, 0.4, 0.6];
    let w: Vec<f64> = (0..grid.len())
        .map(|i| {
            let c = grid.cell_inside(i);
            let r2: f64 = (0..D)
                .map(|k| (c[k] as f64 / side as f64 - centre[k]).powi(2))
                .sum();
            1e-3 + (-20.0 * r2).exp()
        })
        .collect();
    GridMarginal::from_weights(grid, w).expect("prior")
}

/// Benchmarks `predict(v)` on a cube of side `side`, restarting from the prior every 64 calls.
fn bench_motion<const D: usize>(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    side: usize,
    v: Vector<D>,
) {
    let prior = prior::<D>(side);
    let frame = GridFrame::unit(prior.grid());
    // sigma^2 = sigma0^2 with k = 0: 1.5 cells.
    let config = PmfConfig {
        sigma0: 1.5,
        ..PmfConfig::default()
    };
    let mut f = PointMassFilter::new(frame, prior.clone(), config).expect("pmf");
    g.throughput(Throughput::Elements(prior.grid().len() as u64));
    let label = vec![side.to_string(); D].join("x");
    let mut n = 0;
    g.bench_function(BenchmarkId::new("shift_blur", label), |b| {
        b.iter(|| {
            n += 1;
            if n % 64 == 0 {
                f = PointMassFilter::new(frame, prior.clone(), config).expect("pmf");
            }
            f.predict(black_box(&v)).expect("move")
        })
    });
}

fn pmf_motion(c: &mut Criterion) {
    let mut g = c.benchmark_group("pmf_motion");
    for side in [256usize, 512, 1024] {
        bench_motion::<2>(&mut g, side, Vector::<2>::new(-0.6, 1.35));
    }
    g.finish();
}

fn pmf_motion_3d(c: &mut Criterion) {
    let mut g = c.benchmark_group("pmf_motion_3d");
    for side in [50usize, 100] {
        bench_motion::<3>(&mut g, side, Vector::<3>::new(0.4, -0.7, 1.2));
    }
    g.finish();
}

criterion_group!(benches, pmf_motion, pmf_motion_3d);
criterion_main!(benches);
