//! Replays the fuzz corpus (`fuzz/corpus/<target>/`, the seeds, the minimised corpus of the
//! fuzzing runs and every input that once crashed) through the fuzz targets' bodies, which are
//! shared with the libFuzzer binaries: a target panics exactly when an input breaks one of its
//! checks. No fuzzing happens here; see `fuzz/README.md`.

#[path = "../fuzz/src/lib.rs"]
mod targets;

use std::path::{Path, PathBuf};

use haptic::mlmf::{Correlation, MeasurementMemoryFilter, MlmfConfig};
use haptic::pmf::{Boundary, PmfConfig, PointMassFilter};
use haptic::prelude::*;

/// The files of one target's corpus, sorted by name.
fn corpus(target: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/corpus")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("a directory entry").path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files
}

/// Runs `body` on every file of the corpus of `target`, naming the file that fails; returns
/// how many files there were.
fn replay(target: &str, body: fn(&[u8])) -> usize {
    let files = corpus(target);
    let mut failed = Vec::new();
    for f in &files {
        let data = std::fs::read(f).expect("a corpus file");
        if std::panic::catch_unwind(|| body(&data)).is_err() {
            failed.push(f.display().to_string());
        }
    }
    assert!(failed.is_empty(), "{target}: failing inputs {failed:#?}");
    files.len()
}

/// Every way the MLMF can correlate an object marginal.
const CORRELATIONS: [Correlation; 4] = [
    Correlation::Auto,
    Correlation::Direct,
    Correlation::Sparse,
    Correlation::Fft,
];
#[test]
fn scenario_parse_corpus_passes() {
    assert!(replay("scenario_parse", targets::scenario_parse) >= 50);
}

#[test]
fn replay_corpus_passes() {
    assert!(replay("replay", targets::replay) >= 50);
}

#[test]
fn update_api_corpus_passes() {
    assert!(replay("update_api", targets::update_api) >= 5);
}

// Regressions: inputs the fuzzers found, each reproduced through the public API. Their bytes
// are in the corpus too (`regression-*`).

/// `update_api`, `regression-mlmf-huge-move`: a move of `i64::MIN` cells, or one whose total
/// displacement nears `i64::MAX`, overflowed the MLMF's offset arithmetic (a panic in debug
/// builds, a wrapped index in release ones). It leaves the grid: zero evidence, the filter
/// unchanged, and it still tracks.
#[test]
fn mlmf_move_past_the_integer_range_is_zero_evidence() {
    let grid = Grid2::new(4, 4).unwrap();
    let uniform = GridMarginal::uniform(grid);
    let mut f =
        MeasurementMemoryFilter::new(uniform.clone(), vec![uniform], ContactSensor::perfect(1))
            .unwrap();
    for delta in [
        [-2, i64::MIN],
        [i64::MIN, 0],
        [i64::MAX, 0],
        [0, i64::MAX - 1],
        [i64::MIN + 1, i64::MIN + 1],
    ] {
        let err = f.predict(&GridMove::by(delta)).unwrap_err();
        assert!(
            matches!(err, Error::ZeroEvidence { .. }),
            "{delta:?}: {err}"
        );
        assert_eq!(f.displacement(), [0, 0]);
        assert_eq!(f.log_evidence(), 0.0);
    }
    f.predict(&GridMove::by([1, 0])).unwrap();
    assert_eq!(f.displacement(), [1, 0]);
}

/// `update_api`, `regression-mlmf-log-scale-overflow`: two agent log-likelihoods of about
/// `f64::MAX` pushed the MLMF's log scale to `+inf`; the marginals then came out NaN and
/// `object_marginals` panicked. An update whose evidence overflows `f64` in log space is
/// refused, the filter unchanged.
#[test]
fn mlmf_log_likelihood_overflowing_the_evidence_is_refused() {
    let grid = Grid2::new(4, 4).unwrap();
    let uniform = GridMarginal::uniform(grid);
    let sensor = ContactSensor::new(1, 0.9, 0.05).unwrap();
    let config = MlmfConfig {
        correlation: Correlation::Sparse,
        ..MlmfConfig::default()
    };
    let mut f =
        MeasurementMemoryFilter::with_config(uniform.clone(), vec![uniform], sensor, config)
            .unwrap();
    let huge = |c: &Cell| if c.x() == 0 { f64::MAX } else { 0.0 };
    f.update_log_likelihood(&huge).unwrap();
    let ev = f.log_evidence();
    assert!(ev.is_finite(), "{ev}");
    let (agent, objects) = (f.agent_marginal(), f.object_marginals().unwrap());
    let err = f.update_log_likelihood(&huge).unwrap_err();
    assert!(
        matches!(
            err,
            Error::InvalidParameter {
                name: "log-likelihood",
                ..
            }
        ),
        "{err}"
    );
    assert_eq!(f.log_evidence().to_bits(), ev.to_bits());
    assert_eq!(f.agent_marginal(), agent);
    assert_eq!(f.object_marginals().unwrap(), objects);
    for o in &objects {
        assert!(o.mass().iter().all(|m| m.is_finite() && *m >= 0.0));
    }
}

/// `update_api`, `regression-pmf-fft-negative-mass`: the point-mass filter's FFT path left
/// cells at about `-7e-17` (rounding of the transforms), a negative mass that `marginal()`
/// refused with a panic. Every mass after an FFT blur is non-negative.
#[test]
fn pmf_fft_blur_leaves_no_negative_mass() {
    let grid = Grid1::new(5).unwrap();
    for boundary in [Boundary::Clamp, Boundary::Drop] {
        let config = PmfConfig {
            sigma0: 1.0000000000000002,
            k: 1.0000000000000002,
            truncate: 1.0000000000000002,
            boundary,
            fft_taps: 0,
            prune_below: None,
        };
        let prior = GridMarginal::delta(grid, Cell::at([1])).unwrap();
        let mut f = PointMassFilter::new(GridFrame::unit(grid), prior, config).unwrap();
        for v in [0.0, 0.0, 0.3, -1.7] {
            f.predict(&Vector::<1>::new(v)).unwrap();
            assert!(f.mass().iter().all(|m| *m >= 0.0), "{:?}", f.mass());
            let total: f64 = f.mass().iter().sum();
            assert!((total - 1.0).abs() < 1e-12, "{total}");
            let marginal = f.marginal();
            for (a, b) in marginal.mass().iter().zip(f.mass()) {
                assert!((a - b).abs() <= 1e-15, "{a} vs {b}");
            }
        }
    }
}

/// `update_api`, `regression-joint-log-likelihood-nan`: an agent cell without mass whose
/// log-likelihood exceeds the largest over the cells with mass got the factor `exp(+large)` =
/// `inf`, and `0 * inf` put NaN in the joint table.
#[test]
fn joint_log_likelihood_ignores_cells_without_mass() {
    let grid = Grid1::new(3).unwrap();
    let prior = GridMarginal::delta(grid, Cell::at([0])).unwrap();
    let objects = vec![GridMarginal::uniform(grid)];
    let mut f = JointHistogram::new(prior.clone(), objects, ContactSensor::perfect(0)).unwrap();
    f.update_log_likelihood(&|c: &Cell<1>| if c.0[0] == 1 { 1000.0 } else { 0.0 })
        .unwrap();
    assert!(f.table().iter().all(|t| t.is_finite() && *t >= 0.0));
    assert_eq!(f.agent_marginal(), prior);
    assert_eq!(f.log_evidence(), 0.0);
}

/// `update_api`, `regression-joint-subnormal-normaliser`: when the only possible agent cell
/// had a subnormal mass, the normaliser `z` was subnormal and the folded factors `f / z`
/// overflowed to `inf`, which the joint table kept. The table is now weighed first and then
/// divided entry by entry.
#[test]
fn joint_log_likelihood_with_a_subnormal_normaliser() {
    let grid = Grid1::new(5).unwrap();
    let prior = GridMarginal::from_weights(grid, vec![1.0, 0.0, 0.0, 0.0, 1e-320]).unwrap();
    let objects = vec![GridMarginal::uniform(grid)];
    let mut f = JointHistogram::new(prior.clone(), objects, ContactSensor::perfect(0)).unwrap();
    f.update_log_likelihood(&|c: &Cell<1>| if c.0[0] == 4 { 800.0 } else { 0.0 })
        .unwrap();
    assert!(f.table().iter().all(|t| t.is_finite() && *t >= 0.0));
    let total: f64 = f.table().iter().sum();
    assert!((total - 1.0).abs() < 1e-12, "{total}");
    let agent = f.agent_marginal();
    assert!((agent.mass()[4] - 1.0).abs() < 1e-12, "{:?}", agent.mass());
    // The agent's mass of 1e-320 is spread over the table's subnormal entries, which carry a
    // few significant bits only: the evidence is right to their precision.
    let ev = prior.mass()[4].ln() + 800.0;
    assert!(
        (f.log_evidence() - ev).abs() < 1e-2,
        "{} vs {ev}",
        f.log_evidence()
    );
}

/// `update_api`, `regression-mlmf-subnormal-total`: a move that kept only subnormal masses
/// left a subnormal total, whose inverse is `inf`: the agent marginal came out `0 * inf` = NaN
/// and `agent_marginal` panicked.
#[test]
fn mlmf_agent_marginal_after_keeping_only_subnormal_mass() {
    let grid = Grid1::new(4).unwrap();
    let prior = GridMarginal::from_weights(grid, vec![0.0, 4.9e-312, 8.9e-311, 1.0]).unwrap();
    let mut f = MeasurementMemoryFilter::new(prior, vec![], ContactSensor::perfect(0)).unwrap();
    f.predict(&GridMove::by([1])).unwrap();
    let m = f.agent_marginal();
    assert_eq!(m.mass()[0..2], [0.0, 0.0]);
    let expected = 4.9e-312 / (4.9e-312 + 8.9e-311);
    assert!((m.mass()[2] - expected).abs() < 1e-9, "{:?}", m.mass());
    assert!((m.mass().iter().sum::<f64>() - 1.0).abs() < 1e-12);
}

/// `update_api`, `regression-mlmf-ratio-range`: repeated contacts read with `p_detect` =
/// 1e-141 moved the object's scale so far (`exp(-1290)`, following the live start cells) that
/// the ratios at offsets the live cells never meet overflowed to `inf`: the object marginal
/// came out NaN (direct sum: `0 * inf`) or all zero (FFT), and `object_marginals` panicked.
/// The direct sum is then redone in log space.
#[test]
fn mlmf_object_marginal_when_ratios_span_more_than_f64() {
    let grid = Grid1::new(2).unwrap();
    let prior = GridMarginal::from_weights(grid, vec![7.107162504690612e-15, 1.0]).unwrap();
    let right = GridMarginal::delta(grid, Cell::at([1])).unwrap();
    let sensor = ContactSensor::new(0, 1.1537216557321484e-141, 0.13333333333333333).unwrap();
    let both = Reading {
        contacts: vec![Some(true), Some(true)],
        walls: WallReadings([[Some(true), Some(true)]]),
    };
    for how in CORRELATIONS {
        let config = MlmfConfig {
            correlation: how,
            ..MlmfConfig::default()
        };
        let objects = vec![GridMarginal::uniform(grid), right.clone()];
        let mut f =
            MeasurementMemoryFilter::with_config(prior.clone(), objects, sensor, config).unwrap();
        f.predict(&GridMove::by([-1])).unwrap();
        f.predict(&GridMove::by([1])).unwrap();
        f.update(&both).unwrap();
        f.update(&Reading {
            contacts: vec![Some(true), Some(true)],
            walls: WallReadings([[Some(true), None]]),
        })
        .unwrap();
        f.update(&Reading::contacts(vec![Some(false), None]))
            .unwrap();
        f.update(&both).unwrap();
        f.update(&both).unwrap();
        let objects = f.object_marginals().unwrap();
        // The second object's prior is a delta: its marginal cannot move.
        assert_eq!(objects[1], right, "{how:?}");
        let first = objects[0].mass();
        assert!(
            first.iter().all(|m| m.is_finite() && *m >= 0.0),
            "{how:?}: {first:?}"
        );
        assert!((first.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{how:?}");
        assert!(f.log_evidence().is_finite());
    }
}

/// `update_api`, `regression-mlmf-sparse-cancellation`: with likelihood ratios far below 1 (a
/// contact read with `p_detect` = 3e-289), the sparse correlation's `base * total + delta * W`
/// cancelled to zero at every cell the object's prior allows, and the FFT's rounding did the
/// same: `object_marginals` panicked on an all-zero marginal. `Correlation::Auto` picks the
/// sparse sum here, so `haptic replay --backend mlmf` could hit it. Both now fall back to the
/// direct sum, which has positive terms only, and every strategy gives the exact marginal.
#[test]
fn mlmf_object_marginal_survives_tiny_likelihood_ratios() {
    let grid = Grid2::new(2, 1).unwrap();
    let uniform = GridMarginal::uniform(grid);
    let right = GridMarginal::delta(grid, Cell::new(1, 0)).unwrap();
    let sensor = ContactSensor::new(0, 2.8219043493716016e-289, 0.9137254901960784).unwrap();
    for how in CORRELATIONS {
        let config = MlmfConfig {
            correlation: how,
            ..MlmfConfig::default()
        };
        let objects = vec![right.clone(), right.clone()];
        let mut f =
            MeasurementMemoryFilter::with_config(uniform.clone(), objects, sensor, config).unwrap();
        f.update(&Reading {
            contacts: vec![Some(true), None],
            walls: WallReadings([[Some(true), Some(false)], [None, Some(true)]]),
        })
        .unwrap();
        // The objects' priors are deltas: their marginals cannot move.
        for o in f.object_marginals().unwrap() {
            assert_eq!(o, right, "{how:?}");
        }
        let agent = f.agent_marginal();
        assert!((agent.mass().iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }
}
