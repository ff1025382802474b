//! The bodies of haptic's fuzz targets, one module each, shared by the libFuzzer binaries in
//! `fuzz_targets/` and by the integration suite, which replays every file of
//! `fuzz/corpus/<target>/` through them (`tests/fuzz_corpus.rs`).
//!
//! Each target takes arbitrary bytes and panics exactly when it finds a bug:
//!
//! - [`scenario_parse()`]: the bytes as a scenario document. Parsing returns a value or an
//!   error, never panics; a parsed scenario satisfies the format's invariants and survives a
//!   round trip through its own JSON.
//! - [`replay()`]: the bytes as a scenario file replayed on every backend of `haptic replay`,
//!   as the tool builds it. Every replay gives finite, normalised marginals or an error; the
//!   agent-only backends refuse objects; the exact backends agree.
//! - [`update_api()`]: the bytes decoded by hand into a small grid, priors, configurations,
//!   moves, readings and likelihoods of arbitrary `f64` values (NaN, infinities, negatives,
//!   subnormals included), driving the public update API of every filter. A failed call
//!   leaves the belief bit for bit as it was; a successful one leaves normalised marginals.
//!
//! The crate depends only on the haptic crates, `serde_json` and `rand_chacha`, so that the
//! integration suite can include this file, and its modules, as a module.

mod replay;
mod scenario_parse;
mod update_api;

pub use replay::replay;
pub use scenario_parse::scenario_parse;
pub use update_api::update_api;

use haptic_core::scenario::ScenarioFile;

/// Tolerance on the total mass of a marginal.
const MASS_TOLERANCE: f64 = 1e-9;

/// Checks that `mass` is a distribution: finite, non-negative values summing to 1.
fn check_mass(mass: &[f64], what: &str) {
    assert!(!mass.is_empty(), "{what}: empty marginal");
    for (i, &m) in mass.iter().enumerate() {
        assert!(
            m.is_finite() && m >= 0.0,
            "{what}: mass {m} at cell {i} is not a probability"
        );
    }
    let total: f64 = mass.iter().sum();
    assert!(
        (total - 1.0).abs() <= MASS_TOLERANCE,
        "{what}: the marginal sums to {total}"
    );
}

/// How many cells of priors a scenario document describes: grid cells times one plus the
/// number of objects (saturating).
fn prior_cells(file: &ScenarioFile) -> usize {
    let g = &file.grid;
    g.width
        .saturating_mul(g.height)
        .saturating_mul(g.depth.unwrap_or(1))
        .saturating_mul(file.objects.len().saturating_add(1))
}
