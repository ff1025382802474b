//! Particle filter step for 10^4, 10^5 and 10^6 particles, the workload the Python peers time
//! for a particle step. Particles start uniform on [-1, 5] x [-1, 4]; a step
//! moves them by v = (0.01, 0.005) plus N(0, 0.02^2 I) noise, weights them by
//! `exp(-(5 d)^2) + 1e-3` with `d` the distance to the boundary of the rectangle
//! [0, 4] x [0, 3], normalises, computes the ESS and resamples systematically, every step.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use haptic::core::{Grid2, GridFrame, Point2, Vector2};
use haptic::particle::{ParticleConfig, ParticleFilter, Scheme};
use haptic::prelude::BayesFilter;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

/// `exp(-(beta d)^2) + floor`, `d` the distance to the rectangle's boundary (its signed
/// distance function's absolute value).
fn box_edge(p: &Point2) -> f64 {
    let (qx, qy) = ((p.x - 2.0).abs() - 2.0, (p.y - 1.5).abs() - 1.5);
    let (ox, oy) = (qx.max(0.0), qy.max(0.0));
    let sdf = (ox * ox + oy * oy).sqrt() + qx.max(qy).min(0.0);
    (-(5.0 * sdf).powi(2)).exp() + 1e-3
}

fn particle_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("particle_step");
    g.sample_size(20);
    let frame = GridFrame::new(
        Grid2::new(60, 50).expect("grid"),
        0.1,
        Point2::new(-1.0, -1.0),
    )
    .expect("frame");
    for n in [10_000usize, 100_000, 1_000_000] {
        let mut rng = ChaCha8Rng::seed_from_u64(20240601);
        let particles: Vec<Point2> = (0..n)
            .map(|_| Point2::new(rng.random_range(-1.0..5.0), rng.random_range(-1.0..4.0)))
            .collect();
        let config = ParticleConfig {
            motion_sigma: 0.02,
            ess_fraction: 1.0,
            scheme: Scheme::Systematic,
            ..ParticleConfig::default()
        };
        let mut f = ParticleFilter::from_particles(frame, particles, config, rng).expect("filter");
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(BenchmarkId::new("sir_systematic", n), |b| {
            b.iter(|| {
                f.predict(&Vector2::new(0.01, 0.005)).expect("move");
                f.update_likelihood(box_edge).expect("update");
                black_box(f.effective_sample_size())
            })
        });
    }
    g.finish();
}

criterion_group!(benches, particle_step);
criterion_main!(benches);
