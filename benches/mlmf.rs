//! MLMF benchmarks.
//!
//! - `mlmf_vs_joint`: one step (move, reading) plus every marginal, for the joint histogram and
//!   the MLMF, over grid cells N in {25, 100, 400} and objects M in {1, 2, 3}; the joint only
//!   where its table is small enough to run (at most 2 * 10^7 cells).
//! - `mlmf_scaling`: a 96x96 grid, M in {1, 2, 4, 8, 16, 32}, after a history of
//!   {10, 100, 1000} steps: `step` is one move and reading plus the agent marginal, `objects`
//!   all object marginals.
//! - `mlmf_3d`: the same on a 24x24x24 room, M in {1, 4, 8}.
//! - `mlmf_grid_size`: one move and reading with 4 objects and the start known to a centred
//!   16x16 box on grids of 64^2 to 1024^2 cells (a walk that stays within 8 cells of its
//!   start, after 100 steps): the step's cost follows the live region, not the grid.
//!
//! Histories are seeded random walks of a simulated agent (`haptic::sim::grid_world`'s
//! `RandomWalk`) with readings drawn from the sensor model; the agent's start is known to a
//! 24x24 region (the whole room on smaller grids).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use haptic::mlmf::MeasurementMemoryFilter;
use haptic::prelude::*;
use std::hint::black_box;

use haptic::sim::grid_world::{self, RandomWalk};

/// [`grid_world::back_and_forth`], which the benches expect to succeed.
fn back_and_forth<const D: usize, F>(f: &mut F, sign: &mut i64, m: usize)
where
    F: BayesFilter<D, Control = GridMove<D>, Measurement = Reading<D>>,
{
    grid_world::back_and_forth(f, sign, m).expect("step");
}

fn mlmf_vs_joint(c: &mut Criterion) {
    let mut g = c.benchmark_group("mlmf_vs_joint");
    g.sample_size(10);
    for side in [5usize, 10, 20] {
        let grid = Grid2::new(side, side).expect("grid");
        for m in 1..=3 {
            let id = format!("N{}_M{m}", grid.len());
            let mut sim = RandomWalk::new(grid, m, 11).expect("walk");
            let (agent, objects) = sim.priors().expect("priors");
            let mut mlmf =
                MeasurementMemoryFilter::new(agent.clone(), objects.clone(), sim.sensor())
                    .expect("mlmf");
            sim.drive(&mut mlmf, 20).expect("history");
            let mut sign = 1;
            g.bench_function(BenchmarkId::new("mlmf", &id), |b| {
                b.iter(|| {
                    back_and_forth(&mut mlmf, &mut sign, m);
                    black_box((
                        mlmf.agent_marginal(),
                        mlmf.object_marginals().expect("marginals"),
                    ))
                })
            });
            if JointHistogram::<2>::required_cells(grid.len(), m) <= 20_000_000 {
                let mut sim = RandomWalk::new(grid, m, 11).expect("walk");
                let mut joint = JointHistogram::new(agent, objects, sim.sensor()).expect("joint");
                sim.drive(&mut joint, 20).expect("history");
                g.bench_function(BenchmarkId::new("joint", &id), |b| {
                    b.iter(|| {
                        back_and_forth(&mut joint, &mut sign, m);
                        black_box(joint.marginals())
                    })
                });
            }
        }
    }
    g.finish();
}

fn scaling<const D: usize>(c: &mut Criterion, name: &str, grid: Grid<D>, ms: &[usize]) {
    let mut g = c.benchmark_group(name);
    g.sample_size(20);
    for &m in ms {
        for history in [10usize, 100, 1000] {
            let mut sim = RandomWalk::new(grid, m, 5).expect("walk");
            let (agent, objects) = sim.priors().expect("priors");
            let mut f = MeasurementMemoryFilter::new(agent, objects, sim.sensor()).expect("mlmf");
            sim.drive(&mut f, history).expect("history");
            let id = format!("M{m}_K{history}");
            let mut sign = 1;
            g.bench_function(BenchmarkId::new("step", &id), |b| {
                b.iter(|| {
                    back_and_forth(&mut f, &mut sign, m);
                    black_box(f.agent_marginal())
                })
            });
            g.bench_function(BenchmarkId::new("objects", &id), |b| {
                b.iter(|| black_box(f.object_marginals().expect("marginals")))
            });
        }
    }
    g.finish();
}

fn mlmf_scaling(c: &mut Criterion) {
    let grid = Grid2::new(96, 96).expect("grid");
    scaling(c, "mlmf_scaling", grid, &[1, 2, 4, 8, 16, 32]);
}

fn mlmf_3d(c: &mut Criterion) {
    let grid = Grid3::new(24, 24, 24).expect("grid");
    scaling(c, "mlmf_3d", grid, &[1, 4, 8]);
}

fn mlmf_grid_size(c: &mut Criterion) {
    let mut g = c.benchmark_group("mlmf_grid_size");
    g.sample_size(20);
    let m = 4;
    for side in [64usize, 256, 1024] {
        let grid = Grid2::new(side, side).expect("grid");
        let mut sim = RandomWalk::centred(grid, m, 16, 8, 5).expect("walk");
        let (agent, objects) = sim.priors().expect("priors");
        let mut f = MeasurementMemoryFilter::new(agent, objects, sim.sensor()).expect("mlmf");
        sim.drive(&mut f, 100).expect("history");
        g.bench_function(BenchmarkId::new("step", format!("{side}x{side}")), |b| {
            b.iter(|| sim.drive(&mut f, 1).expect("step"))
        });
    }
    g.finish();
}

criterion_group!(
    benches,
    mlmf_vs_joint,
    mlmf_scaling,
    mlmf_3d,
    mlmf_grid_size
);
criterion_main!(benches);
