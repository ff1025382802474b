//! Cost against problem size, for choosing a backend and a resolution:
//!
//! - `grid_update`: the histogram's measurement update (`update_likelihoods`: multiply by a
//!   per-cell likelihood, renormalise) over square grids from 64^2 to 2048^2 cells, where the
//!   belief leaves the caches; throughput is in cells per second.
//! - `pmf_direct_vs_fft`: one point-mass predict on a 256^2 grid with Gaussian kernels of growing
//!   width, applied directly (separable passes) and by FFT, to show where the FFT pays; the
//!   filter's default switches at `PmfConfig::fft_taps` taps.
//! - `objects`: one step (move, reading) and every marginal of the MLMF and of the joint
//!   histogram on an 8 x 8 room as the number of objects grows; the joint's table has
//!   `64^(M + 1)` cells and stops fitting in memory at M = 4 (8.6 GB), the MLMF's memory grows
//!   linearly.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use haptic::mlmf::MeasurementMemoryFilter;
use haptic::pmf::{PmfConfig, PointMassFilter};
use haptic::prelude::*;
use std::hint::black_box;

/// A smooth positive field on an n x n grid, `lo` plus a bump, so every cell has mass.
fn field(n: usize, lo: f64, centre: (f64, f64)) -> Vec<f64> {
    (0..n * n)
        .map(|i| {
            let (x, y) = ((i % n) as f64 / n as f64, (i / n) as f64 / n as f64);
            lo + (-20.0 * ((x - centre.0).powi(2) + (y - centre.1).powi(2))).exp()
        })
        .collect()
}

fn grid_update(c: &mut Criterion) {
    let mut g = c.benchmark_group("grid_update");
    g.sample_size(20);
    for side in [64usize, 128, 256, 512, 1024, 2048] {
        let grid = Grid2::new(side, side).expect("grid");
        let prior =
            GridMarginal::from_weights(grid, field(side, 1e-3, (0.45, 0.55))).expect("prior");
        let lik = field(side, 1e-3, (0.5, 0.5));
        let inverse: Vec<f64> = lik.iter().map(|l| 1.0 / l).collect();
        let mut f = HistogramFilter::new(prior, ContactSensor::perfect(0)).expect("filter");
        let mut flip = false;
        g.throughput(Throughput::Elements(grid.len() as u64));
        g.bench_function(BenchmarkId::new("histogram", grid.len()), |b| {
            b.iter(|| {
                flip = !flip;
                f.update_likelihoods(black_box(if flip { &lik } else { &inverse }))
                    .expect("update")
            })
        });
    }
    g.finish();
}

fn pmf_direct_vs_fft(c: &mut Criterion) {
    let mut g = c.benchmark_group("pmf_direct_vs_fft");
    g.sample_size(20);
    let side = 256;
    let grid = Grid2::new(side, side).expect("grid");
    let prior = GridMarginal::from_weights(grid, field(side, 1e-3, (0.5, 0.5))).expect("prior");
    for sigma in [1.0f64, 2.0, 4.0, 8.0, 16.0, 24.0, 32.0] {
        // Taps per axis: the Gaussian's 4-sigma support plus the interpolation's one.
        let taps = 2 * (4.0 * sigma).ceil() as usize + 2;
        for (name, fft_taps) in [("direct", usize::MAX), ("fft", 0)] {
            let config = PmfConfig {
                sigma0: sigma,
                fft_taps,
                ..PmfConfig::default()
            };
            let mut f =
                PointMassFilter::new(GridFrame::unit(grid), prior.clone(), config).expect("filter");
            let mut sign = 1.0;
            g.bench_function(BenchmarkId::new(name, taps), |b| {
                b.iter(|| {
                    sign = -sign;
                    f.predict(black_box(&Vector2::new(0.4 * sign, -0.7 * sign)))
                        .expect("move")
                })
            });
        }
    }
    g.finish();
}

/// One step there or back again, with a reading of every object.
fn step<F>(f: &mut F, sign: &mut i64, m: usize)
where
    F: BayesFilter<2, Control = GridMove<2>, Measurement = Reading<2>>,
{
    *sign = -*sign;
    f.predict(&GridMove::by([*sign, 0])).expect("move");
    let mut contacts = vec![Some(false); m];
    contacts[0] = Some(*sign > 0);
    f.update(&Reading::contacts(contacts)).expect("reading");
}

fn objects(c: &mut Criterion) {
    let mut g = c.benchmark_group("objects");
    g.sample_size(10);
    let grid = Grid2::new(8, 8).expect("grid");
    let sensor = ContactSensor::new(1, 0.9, 0.05).expect("sensor");
    let agent = GridMarginal::uniform_box(grid, Cell([0, 0]), Cell([3, 3])).expect("box");
    for m in [1usize, 2, 3, 4, 8, 16] {
        let priors = vec![GridMarginal::uniform(grid); m];
        let mut f =
            MeasurementMemoryFilter::new(agent.clone(), priors.clone(), sensor).expect("mlmf");
        let mut sign = 1;
        g.bench_function(BenchmarkId::new("mlmf", m), |b| {
            b.iter(|| {
                step(&mut f, &mut sign, m);
                black_box((f.agent_marginal(), f.object_marginals().expect("marginals")))
            })
        });
        if JointHistogram::<2>::required_cells(grid.len(), m) <= 20_000_000 {
            let mut j = JointHistogram::new(agent.clone(), priors, sensor).expect("joint");
            g.bench_function(BenchmarkId::new("joint", m), |b| {
                b.iter(|| {
                    step(&mut j, &mut sign, m);
                    black_box(j.marginals())
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, grid_update, pmf_direct_vs_fft, objects);
criterion_main!(benches);
