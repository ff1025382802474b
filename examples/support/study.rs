//! What the policy studies share: seeds independent of the order of work, and a progress bar.
#![allow(dead_code)] // Each example uses a part.

use std::error::Error as StdError;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A seed for one piece of the study, independent of the order in which pieces run.
pub fn seed_of(seed: u64, parts: &[u64]) -> u64 {
    // SplitMix64 over the parts.
    let mut h = seed ^ 0x9e37_79b9_7f4a_7c15;
    for &p in parts {
        h = (h ^ p).wrapping_add(0x9e37_79b9_7f4a_7c15);
        h = (h ^ (h >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        h = (h ^ (h >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        h ^= h >> 31;
    }
    h
}

/// A progress bar on stderr counting searches.
pub fn progress(len: u64) -> Result<ProgressBar, Box<dyn StdError>> {
    let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
    bar.set_style(ProgressStyle::with_template(
        "{msg:>16} {bar:40} {pos}/{len} searches {elapsed} (eta {eta})",
    )?);
    Ok(bar)
}
