//! Grid filter benchmarks: the agent-only histogram filter's motion and wall updates over the
//! grid size (2D and 3D), and one joint-histogram step (move, reading, marginals) over grid size and
//! number of objects.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use haptic::prelude::*;
use std::hint::black_box;

fn sensor() -> ContactSensor {
    ContactSensor::new(1, 0.9, 0.05).expect("valid sensor")
}

fn histogram(c: &mut Criterion) {
    let mut g = c.benchmark_group("histogram");
    for side in [64usize, 256, 1024] {
        let grid = Grid2::new(side, side).expect("grid");
        g.throughput(Throughput::Elements(grid.len() as u64));
        let mut f = HistogramFilter::new(GridMarginal::uniform(grid), sensor()).expect("filter");
        let walls = Reading::walls([Some(false), Some(false), None, Some(false)]);
        g.bench_with_input(
            BenchmarkId::new("wall_update", grid.len()),
            &walls,
            |b, r| b.iter(|| f.update(black_box(r)).expect("update")),
        );
        let kernel = NoiseKernel::new([[0.0, 0.05, 0.0], [0.05, 0.8, 0.05], [0.0, 0.05, 0.0]])
            .expect("kernel");
        let mut f = HistogramFilter::new(GridMarginal::uniform(grid), sensor()).expect("filter");
        let mut sign = 1;
        g.bench_function(BenchmarkId::new("noisy_move", grid.len()), |b| {
            b.iter(|| {
                sign = -sign;
                f.predict(&GridMove::shift(sign, 0).with_noise(kernel))
                    .expect("move")
            })
        });
    }
    g.finish();
}

fn histogram_3d(c: &mut Criterion) {
    let mut g = c.benchmark_group("histogram_3d");
    for side in [50usize, 100] {
        let grid = Grid3::new(side, side, side).expect("grid");
        g.throughput(Throughput::Elements(grid.len() as u64));
        let mut f = HistogramFilter::new(GridMarginal::uniform(grid), sensor()).expect("filter");
        let mut walls = WallReadings::<3>::NONE;
        walls.set(Wall::X_MIN, Some(false));
        walls.set(Wall::Z_MIN, Some(false));
        let walls = Reading::of_walls(walls);
        g.bench_with_input(
            BenchmarkId::new("wall_update", grid.len()),
            &walls,
            |b, r| b.iter(|| f.update(black_box(r)).expect("update")),
        );
        let mut k = [[[0.0; 3]; 3]; 3];
        k[1][1][1] = 0.7;
        for (l, j, i) in [
            (0, 1, 1),
            (2, 1, 1),
            (1, 0, 1),
            (1, 2, 1),
            (1, 1, 0),
            (1, 1, 2),
        ] {
            k[l][j][i] = 0.05;
        }
        let kernel = NoiseKernel::new_3d(k).expect("kernel");
        let mut f = HistogramFilter::new(GridMarginal::uniform(grid), sensor()).expect("filter");
        let mut sign = 1;
        g.bench_function(BenchmarkId::new("noisy_move", grid.len()), |b| {
            b.iter(|| {
                sign = -sign;
                f.predict(&GridMove::by([sign, 0, 0]).with_noise(kernel))
                    .expect("move")
            })
        });
    }
    g.finish();
}

fn joint(c: &mut Criterion) {
    let mut g = c.benchmark_group("joint_step");
    g.sample_size(10);
    for (side, m) in [(5usize, 1usize), (10, 1), (5, 2), (10, 2), (20, 1), (5, 3)] {
        let grid = Grid2::new(side, side).expect("grid");
        let u = GridMarginal::uniform(grid);
        let mut f = JointHistogram::new(u.clone(), vec![u; m], sensor()).expect("joint");
        g.throughput(Throughput::Elements(f.table().len() as u64));
        let reading = Reading::contacts(vec![Some(false); m]);
        let mut sign = 1;
        g.bench_function(
            BenchmarkId::new(format!("N{}_M{m}", grid.len()), f.table().len()),
            |b| {
                b.iter(|| {
                    sign = -sign;
                    f.predict(&GridMove::shift(sign, 0)).expect("move");
                    f.update(&reading).expect("update");
                    black_box(f.marginals())
                })
            },
        );
    }
    g.finish();
}

criterion_group!(benches, histogram, histogram_3d, joint);
criterion_main!(benches);
