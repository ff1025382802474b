//! Point-mass filter motion update on 256x256, 512x512 and 1024x1024 grids: the peer workload
//! T2 (`../shared/peers/t2_motion.py`): a sub-cell shift by `(vx, vy) = (-0.6, 1.35)` cells and
//! an isotropic Gaussian blur of 1.5 cells (truncated at 4 sigma), zero boundary, from a fixed
//! prior. The timed call is one `predict`, renormalisation included.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use haptic::core::{Grid2, GridFrame, GridMarginal, Point2};
use haptic::pmf::{PmfConfig, PointMassFilter};
use haptic::prelude::BayesFilter;
use std::hint::black_box;

fn pmf_motion(c: &mut Criterion) {
    let mut g = c.benchmark_group("pmf_motion");
    for side in [256usize, 512, 1024] {
        let grid = Grid2::new(side, side).expect("grid");
        let frame = GridFrame::unit(grid);
        // A smooth prior: a product of two bumps (the peers use a fixed random-ish field).
        let w: Vec<f64> = (0..grid.len())
            .map(|i| {
                let (x, y) = (
                    (i % side) as f64 / side as f64,
                    (i / side) as f64 / side as f64,
                );
                1e-3 + (-20.0 * ((x - 0.5).powi(2) + (y - 0.4).powi(2))).exp()
            })
            .collect();
        let prior = GridMarginal::from_weights(grid, w).expect("prior");
        // sigma^2 = sigma0^2 with k = 0: 1.5 cells.
        let config = PmfConfig {
            sigma0: 1.5,
            ..PmfConfig::default()
        };
        let mut f = PointMassFilter::new(frame, prior.clone(), config).expect("pmf");
        g.throughput(Throughput::Elements(grid.len() as u64));
        let mut n = 0;
        g.bench_function(
            BenchmarkId::new("shift_blur", format!("{side}x{side}")),
            |b| {
                b.iter(|| {
                    n += 1;
                    if n % 64 == 0 {
                        f = PointMassFilter::new(frame, prior.clone(), config).expect("pmf");
                    }
                    f.predict(black_box(&Point2::new(-0.6, 1.35)))
                        .expect("move")
                })
            },
        );
    }
    g.finish();
}

criterion_group!(benches, pmf_motion);
criterion_main!(benches);
