//! What the policy studies' programs share: a progress bar.
#![allow(dead_code)] // Each example uses a part.

use std::error::Error as StdError;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A progress bar on stderr counting searches.
pub fn progress(len: u64) -> Result<ProgressBar, Box<dyn StdError>> {
    let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
    bar.set_style(ProgressStyle::with_template(
        "{msg:>16} {bar:40} {pos}/{len} searches {elapsed} (eta {eta})",
    )?);
    Ok(bar)
}
