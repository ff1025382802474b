//! The wall-reading and manifold-proposal rows of the bench report.
//!
//! - `t3_particle_step_walls`: the workload of `t3_particle_step` (M particles uniform on a
//!   6 m x 5 m frame of 0.1 m cells, a move of (0.01, 0.005) m with 0.02 m of noise, resampling
//!   after every update), weighed instead by a reading of the x walls (the left one felt, the
//!   right one not; p_detect 0.9, p_false 0.05) under the motion proposal. The reading is
//!   built in every call. The baseline of the next two rows.
//! - `t3_particle_step_manifold`: the same under the manifold proposal with its defaults. One particle in 60 lies on the felt wall's column, so
//!   the motion proposal's effective sample size on the reading is about a quarter of the
//!   particles: far above the starvation threshold, no dual particle is drawn, and the row is
//!   the motion step plus the pass that finds the effective sample size.
//! - `t3_particle_step_dual`: the same with the full share at every contact (`min_ess`
//!   infinite): 85 % of the particles drawn on the felt wall's column and weighed by the binned
//!   kernel density of the moved particles. The cost of the mixture step itself.

use haptic::core::{ContactSensor, Vector2, WallReadings};
use haptic::particle::{Proposal, WallContact};
use haptic::prelude::*;

use super::{Args, Res, measure, t3_filter};

pub(crate) fn t3_particle_step_walls(m: usize, a: &Args) -> Res<(f64, f64)> {
    wall_step(m, a, Proposal::Motion)
}

pub(crate) fn t3_particle_step_manifold(m: usize, a: &Args) -> Res<(f64, f64)> {
    wall_step(m, a, Proposal::manifold())
}

pub(crate) fn t3_particle_step_dual(m: usize, a: &Args) -> Res<(f64, f64)> {
    let always = Proposal::Manifold {
        dual_fraction: Proposal::DEFAULT_DUAL_FRACTION,
        bandwidth: None,
        min_ess: f64::INFINITY,
    };
    wall_step(m, a, always)
}

/// The step of both rows under `proposal`.
fn wall_step(m: usize, a: &Args, proposal: Proposal) -> Res<(f64, f64)> {
    let mut f = t3_filter(m, proposal)?;
    let frame = f.frame();
    let v = Vector2::new(0.01, 0.005);
    let sensor = ContactSensor::new(0, 0.9, 0.05)?;
    let walls = WallReadings::new([Some(true), Some(false), None, None]);
    measure(
        || {
            f.predict(&v)?;
            let felt = WallContact::new(sensor, frame, &walls);
            f.update_with_proposal(&felt, proposal)?;
            std::hint::black_box(f.effective_sample_size());
            Ok(())
        },
        a.samples,
        a.min_sample_ms * 1e-3,
    )
}
