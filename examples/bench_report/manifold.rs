//! The manifold-proposal row of the bench report.
//!
//! - `t3_particle_step_manifold`: the workload of `t3_particle_step` (M particles uniform on a
//!   6 m x 5 m frame of 0.1 m cells, a move of (0.01, 0.005) m with 0.02 m of noise, resampling
//!   after every update), weighed instead by a reading of the x walls (the left one felt, the
//!   right one not; p_detect 0.9, p_false 0.05) under the manifold proposal with its defaults:
//!   a quarter of the particles drawn on the felt wall's column and weighed by the binned kernel
//!   density of the moved particles. The reading is built in every call.

use haptic::core::{ContactSensor, Vector2, WallReadings};
use haptic::particle::{Proposal, WallContact};
use haptic::prelude::*;

use super::{Args, Res, measure, t3_filter};

pub(crate) fn t3_particle_step_manifold(m: usize, a: &Args) -> Res<(f64, f64)> {
    let mut f = t3_filter(m, Proposal::manifold())?;
    let frame = f.frame();
    let v = Vector2::new(0.01, 0.005);
    let sensor = ContactSensor::new(0, 0.9, 0.05)?;
    let walls = WallReadings::new([Some(true), Some(false), None, None]);
    measure(
        || {
            f.predict(&v)?;
            let felt = WallContact::new(sensor, frame, &walls);
            f.update_with_proposal(&felt, Proposal::manifold())?;
            std::hint::black_box(f.effective_sample_size());
            Ok(())
        },
        a.samples,
        a.min_sample_ms * 1e-3,
    )
}
