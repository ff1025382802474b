//! The point-mass filter against the histogram filter and brute-force convolutions, in 1D, 2D
//! and 3D.

use haptic::core::scenario::Scenario;
use haptic::core::{
    BayesFilter, Belief, Cell, ContactSensor, Error, Grid, Grid1, Grid2, Grid3, GridFrame,
    GridMarginal, Point, Point2, Vector, Vector2, Vector3, WallReadings,
};
use haptic::histogram::HistogramFilter;
use haptic::pmf::{Boundary, Kernel1d, PmfConfig, PointMassFilter};
use proptest::prelude::*;
use rand::RngExt;

use crate::common::{Gen, max_diff, random_scenario, rng};

/// The wall likelihood of a reading at a world point of a unit frame, in log space.
fn wall_log_likelihood<const D: usize>(
    grid: Grid<D>,
    sensor: ContactSensor,
    walls: WallReadings<D>,
) -> impl Fn(&Point<D>) -> f64 + Sync {
    move |p: &Point<D>| {
        let c = Cell::at(std::array::from_fn(|k| p[k].floor() as usize));
        sensor.wall_likelihood(grid, &walls, c).ln()
    }
}

/// Replays a scenario (no objects) through the histogram filter and the PMF with whole-cell
/// displacements and no blur, checking after every step that they agree.
fn whole_cell_replay<const D: usize>(s: &Scenario<D>) -> Result<(), TestCaseError> {
    let frame = GridFrame::unit(s.grid());
    let prior = s.agent_prior().clone();
    let mut pmf = PointMassFilter::new(frame, prior.clone(), PmfConfig::default()).unwrap();
    let mut hist = HistogramFilter::new(prior, s.sensor()).unwrap();
    for st in s.steps() {
        let h = hist
            .predict(&st.motion)
            .and_then(|_| hist.update(&st.reading));
        let v = Vector::<D>::from_fn(|k, _| st.motion.delta[k] as f64);
        let before = pmf.mass().to_vec();
        let moved = pmf.predict(&v);
        // A failed move leaves the belief as it was; no move leaves it untouched (not even
        // renormalised).
        if moved.is_err() || v == Vector::<D>::zeros() {
            prop_assert_eq!(pmf.mass(), &before[..]);
        }
        let p = moved
            .and_then(|_| {
                st.motion
                    .noise
                    .map_or(Ok(()), |k| pmf.apply_noise_kernel(&k))
            })
            .and_then(|_| {
                if st.reading.walls.is_empty() {
                    Ok(())
                } else {
                    let like = wall_log_likelihood(s.grid(), s.sensor(), st.reading.walls);
                    pmf.update_log_likelihood(&like)
                }
            });
        prop_assert_eq!(h.is_ok(), p.is_ok());
        if h.is_err() {
            break;
        }
        // The point-mass filter weighs walls through log-likelihoods (one `exp` per cell), the
        // histogram in linear space: a few ulps apart, masses being at most 1.
        prop_assert!(max_diff(pmf.mass(), hist.mass()) < 1e-14);
        prop_assert!((pmf.log_evidence() - hist.log_evidence()).abs() < 1e-12);
    }
    Ok(())
}

/// `out(c + o) += p(c) prod_a k_a(o_a)` over every source cell and tap combination, each
/// coordinate dropped or clamped at the edge. Returns the result and its mass.
fn brute_force<const D: usize>(
    grid: Grid<D>,
    p: &[f64],
    ks: &[Kernel1d; D],
    boundary: Boundary,
) -> (Vec<f64>, f64) {
    let dims = grid.dims();
    let mut out = vec![0.0; grid.len()];
    let combos: usize = ks.iter().map(|k| k.taps.len()).product();
    for c in grid.cells() {
        let m = p[grid.index(c).unwrap()];
        'combo: for mut t in 0..combos {
            let (mut w, mut target) = (m, [0usize; D]);
            for a in 0..D {
                let i = t % ks[a].taps.len();
                t /= ks[a].taps.len();
                w *= ks[a].taps[i];
                let x = c[a] as i64 + ks[a].start + i as i64;
                let n = dims[a] as i64;
                target[a] = match boundary {
                    Boundary::Drop if !(0..n).contains(&x) => continue 'combo,
                    _ => x.clamp(0, n - 1) as usize,
                };
            }
            out[grid.index(Cell::at(target)).unwrap()] += w;
        }
    }
    let kept = out.iter().sum();
    (out, kept)
}

/// One motion update against the brute force, for the direct, the FFT and mixed paths.
fn check_kernels<const D: usize>(
    r: &mut impl rand::Rng,
    dims: [usize; D],
    max_shift: f64,
) -> Result<(), TestCaseError> {
    let grid = Grid::<D>::from_dims(dims).unwrap();
    let weights: Vec<f64> = (0..grid.len()).map(|_| r.random::<f64>() + 0.01).collect();
    let prior = GridMarginal::from_weights(grid, weights).unwrap();
    // Whole-cell displacements give a kernel one tap fewer than the others, so the middle FFT
    // thresholds below send some axes to the FFT and the others to the direct path.
    let v = Vector::<D>::from_fn(|_, _| {
        if r.random_bool(0.3) {
            r.random_range(-3i64..=3) as f64
        } else {
            r.random_range(-max_shift..max_shift)
        }
    });
    let sigma0 = [0.0, 0.4, 1.3, 1.5][r.random_range(0..4usize)];
    let boundary = if r.random_bool(0.5) {
        Boundary::Drop
    } else {
        Boundary::Clamp
    };
    let config = |fft_taps| PmfConfig {
        sigma0,
        k: 0.2,
        boundary,
        fft_taps,
        ..PmfConfig::default()
    };
    let frame = GridFrame::unit(grid);
    let ks = PointMassFilter::new(frame, prior.clone(), config(0))
        .unwrap()
        .kernels(&v)
        .unwrap();
    let (expected, kept) = brute_force(grid, prior.mass(), &ks, boundary);
    let expected: Vec<f64> = expected.iter().map(|e| e / kept).collect();
    for fft_taps in [usize::MAX, 0, 11, 13] {
        let mut f = PointMassFilter::new(frame, prior.clone(), config(fft_taps)).unwrap();
        if kept <= 0.0 {
            let zero = matches!(f.predict(&v), Err(Error::ZeroEvidence { .. }));
            prop_assert!(zero, "fft_taps {}", fft_taps);
            prop_assert_eq!(f.mass(), prior.mass());
            continue;
        }
        f.predict(&v).unwrap();
        prop_assert!(
            max_diff(f.mass(), &expected) < 1e-12,
            "fft_taps {}",
            fft_taps
        );
        prop_assert!((f.log_evidence() - kept.ln()).abs() < 1e-12);
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    /// Whole-cell displacements with a delta kernel: the PMF is the histogram filter (2D).
    #[test]
    fn whole_cell_moves_equal_the_histogram_filter(seed in any::<u64>()) {
        let g = Gen { max_objects: 0, max_width: 8, max_height: 6, max_steps: 15, noise: true, ..Gen::default() };
        whole_cell_replay(&random_scenario::<2>(&mut rng(seed), g, 0.1))?;
    }

    /// The same in 3D.
    #[test]
    fn whole_cell_moves_equal_the_histogram_filter_in_3d(seed in any::<u64>()) {
        let g = Gen { max_objects: 0, max_width: 5, max_height: 4, max_depth: 4, max_steps: 10, noise: true, ..Gen::default() };
        whole_cell_replay(&random_scenario::<3>(&mut rng(seed), g, 0.1))?;
    }

    /// With a kernel, one motion update equals the direct convolution with the product
    /// kernel, for both boundaries and both the direct and the FFT paths: 1D and 2D.
    #[test]
    fn kernels_equal_brute_force_convolution(seed in any::<u64>()) {
        let mut r = rng(seed);
        let len = r.random_range(1..40usize);
        check_kernels(&mut r, [len], 4.0)?;
        let dims = [r.random_range(1..12usize), r.random_range(1..10usize)];
        check_kernels(&mut r, dims, 3.0)?;
    }

    /// The same in 3D, on small grids.
    #[test]
    fn kernels_equal_brute_force_convolution_in_3d(seed in any::<u64>()) {
        let mut r = rng(seed);
        let dims = [r.random_range(1..8usize), r.random_range(1..6usize), r.random_range(1..7usize)];
        check_kernels(&mut r, dims, 2.5)?;
    }
}

#[test]
fn kernel_covariance_grows_with_the_displacement() {
    let grid = Grid2::new(64, 64).unwrap();
    let frame = GridFrame::new(grid, 0.01, Point2::origin()).unwrap();
    let prior = GridMarginal::delta(grid, Cell::new(20, 32)).unwrap();
    let config = PmfConfig {
        sigma0: 0.01,
        k: 0.002,
        ..PmfConfig::default()
    };
    let mut f = PointMassFilter::new(frame, prior, config).unwrap();
    // 10 cm right: Sigma = 1e-4 + 0.002 * 0.1 = 3e-4 m^2, sigma = 1.732 cells.
    f.predict(&Vector2::new(0.1, 0.0)).unwrap();
    let m = f.marginal();
    let [mx, my] = m.mean();
    assert!(
        (mx - 30.0).abs() < 1e-9 && (my - 32.0).abs() < 1e-9,
        "({mx}, {my})"
    );
    let var_x: f64 = grid
        .cells()
        .map(|c| m.at(c) * (c.x() as f64 - mx).powi(2))
        .sum();
    // A sampled, truncated Gaussian of variance 3: the discrete variance is within 1%.
    assert!((var_x - 3.0).abs() < 0.03, "{var_x}");
    assert!(f.compress().entropy > 0.0);
    assert_eq!(f.compress().map, Point2::new(0.305, 0.325));
}

#[test]
fn kernel_covariance_in_3d_is_isotropic() {
    let grid = Grid3::new(30, 30, 30).unwrap();
    let frame = GridFrame::new(grid, 0.01, Point::<3>::origin()).unwrap();
    let prior = GridMarginal::delta(grid, Cell::at([10, 15, 20])).unwrap();
    let config = PmfConfig {
        sigma0: 0.01,
        k: 0.002,
        ..PmfConfig::default()
    };
    let mut f = PointMassFilter::new(frame, prior, config).unwrap();
    // |v| = 0.05 m: Sigma = 1e-4 + 1e-4 = 2e-4 m^2, sigma = 1.414 cells on every axis.
    f.predict(&Vector3::new(0.03, 0.0, -0.04)).unwrap();
    let m = f.marginal();
    let mean = m.mean();
    for (a, target) in [13.0, 15.0, 16.0].into_iter().enumerate() {
        assert!((mean[a] - target).abs() < 1e-9, "{mean:?}");
        let var: f64 = m
            .axis_marginal(a)
            .iter()
            .enumerate()
            .map(|(i, p)| p * (i as f64 - mean[a]).powi(2))
            .sum();
        assert!((var - 2.0).abs() < 0.02, "axis {a}: {var}");
    }
}

#[test]
fn invalid_parameters_and_inputs_are_rejected() {
    let grid = Grid2::new(4, 4).unwrap();
    let frame = GridFrame::unit(grid);
    let u = GridMarginal::uniform(grid);
    for bad in [
        PmfConfig {
            sigma0: -1.0,
            ..PmfConfig::default()
        },
        PmfConfig {
            k: f64::NAN,
            ..PmfConfig::default()
        },
        PmfConfig {
            truncate: 0.0,
            ..PmfConfig::default()
        },
        PmfConfig {
            prune_below: Some(1.5),
            ..PmfConfig::default()
        },
    ] {
        assert!(matches!(
            PointMassFilter::new(frame, u.clone(), bad),
            Err(Error::InvalidParameter { .. })
        ));
    }
    let other = GridMarginal::uniform(Grid2::new(3, 4).unwrap());
    assert!(matches!(
        PointMassFilter::new(frame, other, PmfConfig::default()),
        Err(Error::GridMismatch { .. })
    ));
    let mut f = PointMassFilter::new(frame, u, PmfConfig::default()).unwrap();
    assert!(f.predict(&Vector2::new(f64::INFINITY, 0.0)).is_err());
    assert!(matches!(
        f.predict(&Vector2::new(9.0, 0.0)),
        Err(Error::ZeroEvidence { .. })
    ));
    assert!(f.update_likelihoods(&[1.0; 15]).is_err());
    assert!(f.update_likelihoods(&[-1.0; 16]).is_err());
    assert!(f.update_log_likelihood(&|_: &Point2| f64::NAN).is_err());
    assert_eq!(f.marginal(), GridMarginal::uniform(grid));
}

#[test]
fn clamped_motion_conserves_mass_in_every_dimension() {
    let config = PmfConfig {
        sigma0: 0.9,
        k: 0.2,
        boundary: Boundary::Clamp,
        ..PmfConfig::default()
    };
    let g1 = Grid1::new(9).unwrap();
    let mut f1 =
        PointMassFilter::new(GridFrame::unit(g1), GridMarginal::uniform(g1), config).unwrap();
    let g3 = Grid3::new(6, 5, 4).unwrap();
    for step in 0..10 {
        let s = if step % 3 == 0 { -1.0 } else { 1.0 };
        f1.predict(&Vector::<1>::new(2.6 * s)).unwrap();
        assert!(f1.log_evidence().abs() < 1e-12);
    }
    // In 3D by the direct pass and by FFT, from a corner.
    let corner = GridMarginal::delta(g3, Cell::at([1, 4, 3])).unwrap();
    for fft_taps in [usize::MAX, 0] {
        let config = PmfConfig { fft_taps, ..config };
        let mut f3 = PointMassFilter::new(GridFrame::unit(g3), corner.clone(), config).unwrap();
        for step in 0..10 {
            let s = if step % 3 == 0 { -1.0 } else { 1.0 };
            f3.predict(&Vector3::new(1.3 * s, -2.2, 0.7 * s)).unwrap();
            assert!(f3.log_evidence().abs() < 1e-12, "{}", f3.log_evidence());
        }
        // Far off the grid (with noise that does not grow): all mass piles up on the clamped
        // edge, none is lost.
        let config = PmfConfig { k: 0.0, ..config };
        let mut f3 = PointMassFilter::new(GridFrame::unit(g3), f3.marginal(), config).unwrap();
        f3.predict(&Vector3::new(1e300, -1e300, 0.0)).unwrap();
        assert!(f3.log_evidence().abs() < 1e-12);
        for c in g3.cells() {
            if f3.marginal().at(c) > 0.0 {
                assert!(c.x() == 5 && c.y() == 0, "{c}");
            }
        }
    }
}

#[test]
fn pruning_is_optional_and_keeps_the_mass_normalised() {
    let grid = Grid2::new(40, 1).unwrap();
    let prior = GridMarginal::delta(grid, Cell::new(20, 0)).unwrap();
    let exact_cfg = PmfConfig {
        sigma0: 2.0,
        ..PmfConfig::default()
    };
    let pruned_cfg = PmfConfig {
        prune_below: Some(1e-3),
        ..exact_cfg
    };
    let mut exact = PointMassFilter::new(GridFrame::unit(grid), prior.clone(), exact_cfg).unwrap();
    let mut pruned = PointMassFilter::new(GridFrame::unit(grid), prior, pruned_cfg).unwrap();
    exact.predict(&Vector2::zeros()).unwrap();
    pruned.predict(&Vector2::zeros()).unwrap();
    assert!(
        exact.mass().iter().filter(|&&p| p > 0.0).count()
            > pruned.mass().iter().filter(|&&p| p > 0.0).count()
    );
    assert!((pruned.mass().iter().sum::<f64>() - 1.0).abs() < 1e-12);
    assert!(
        exact
            .marginal()
            .total_variation(&pruned.marginal())
            .unwrap()
            < 1e-2
    );
}

/// A grid belief's world-unit mean and covariance come through its frame: a uniform box of
/// cells has its centre as mean and `(n^2 - 1) h^2 / 12` as variance per axis.
#[test]
fn mean_and_covariance_in_world_units() {
    let grid = Grid2::new(8, 6).unwrap();
    let frame = GridFrame::new(grid, 0.25, Point2::new(1.0, -1.0)).unwrap();
    let prior = GridMarginal::uniform_box(grid, Cell::new(2, 1), Cell::new(5, 3)).unwrap();
    let f = PointMassFilter::new(frame, prior.clone(), PmfConfig::default()).unwrap();
    let m = f.mean_position().unwrap();
    // Cells 2..=5 along x (centres 2.5 .. 5.5 cells), 1..=3 along y.
    assert!((m.x - (1.0 + 4.0 * 0.25)).abs() < 1e-12);
    assert!((m.y - (-1.0 + 2.5 * 0.25)).abs() < 1e-12);
    let c = f.position_covariance().unwrap();
    assert!((c[(0, 0)] - 15.0 / 12.0 * 0.0625).abs() < 1e-12);
    assert!((c[(1, 1)] - 8.0 / 12.0 * 0.0625).abs() < 1e-12);
    assert!(c[(0, 1)].abs() < 1e-12);
    // A grid backend's cells are its unit frame's.
    let h = HistogramFilter::new(prior, ContactSensor::perfect(0)).unwrap();
    assert_eq!(h.frame(), GridFrame::unit(grid));
    let mh = h.mean_position().unwrap();
    assert!((mh.x - 4.0).abs() < 1e-12 && (mh.y - 2.5).abs() < 1e-12);
}
