//! The point-mass filter against the histogram filter and a brute-force 2D convolution.

use haptic::core::{GridFrame, Point2};
use haptic::pmf::{Boundary, Kernel1d, PmfConfig, PointMassFilter};
use haptic::prelude::*;
use proptest::prelude::*;
use rand::RngExt;

use crate::common::{Gen, max_diff, random_scenario, rng};

/// The wall likelihood of a reading at a world point of a unit frame.
fn wall_log_likelihood(
    grid: Grid2,
    sensor: ContactSensor,
    walls: WallReadings,
) -> impl Fn(&Point2) -> f64 {
    move |p: &Point2| {
        let c = Cell::new(p.x.floor() as usize, p.y.floor() as usize);
        let mut l = 1.0;
        for (r, wall) in walls.0.iter().zip(Wall::ALL) {
            if let Some(y) = r {
                l *= sensor.likelihood(*y, grid.touches(c, wall));
            }
        }
        l.ln()
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    /// Whole-cell displacements with a delta kernel: the PMF is the histogram filter.
    #[test]
    fn whole_cell_moves_equal_the_histogram_filter(seed in any::<u64>()) {
        let g = Gen { max_objects: 0, max_width: 8, max_height: 6, max_steps: 15, noise: true, ..Gen::default() };
        let s = random_scenario(&mut rng(seed), g, 0.1);
        let frame = GridFrame::unit(s.grid());
        let mut pmf = PointMassFilter::new(frame, s.agent_prior().clone(), PmfConfig::default()).unwrap();
        let mut hist = HistogramFilter::new(s.agent_prior().clone(), s.sensor()).unwrap();
        for st in s.steps() {
            let h = hist.predict(&st.motion).and_then(|_| hist.update(&st.reading));
            let p = pmf
                .predict(&Point2::new(st.motion.dx as f64, st.motion.dy as f64))
                .and_then(|_| st.motion.noise.map_or(Ok(()), |k| pmf.apply_noise_kernel(&k)))
                .and_then(|_| {
                    if st.reading.walls.is_empty() {
                        Ok(())
                    } else {
                        pmf.update_log_likelihood(&wall_log_likelihood(s.grid(), s.sensor(), st.reading.walls))
                    }
                });
            prop_assert_eq!(h.is_ok(), p.is_ok());
            if h.is_err() {
                break;
            }
            prop_assert!(max_diff(pmf.mass(), hist.mass()) < 1e-15);
            prop_assert!((pmf.log_evidence() - hist.log_evidence()).abs() < 1e-12);
        }
    }

    /// With a kernel, one motion update equals the direct 2D convolution with the product
    /// kernel, for both boundaries and both the direct and the FFT paths.
    #[test]
    fn kernels_equal_brute_force_convolution(seed in any::<u64>()) {
        let mut r = rng(seed);
        let (w, h) = (r.random_range(1..12usize), r.random_range(1..10usize));
        let grid = Grid2::new(w, h).unwrap();
        let weights: Vec<f64> = (0..grid.len()).map(|_| r.random::<f64>() + 0.01).collect();
        let prior = GridMarginal::from_weights(grid, weights).unwrap();
        // Whole-cell y displacements give the y kernel one tap fewer than the x kernel, so the
        // middle FFT threshold below sends one axis to the FFT and the other to the direct path.
        let vy = if r.random_bool(0.5) { r.random_range(-3i64..=3) as f64 } else { r.random_range(-3.0..3.0) };
        let v = Point2::new(r.random_range(-3.0..3.0), vy);
        let sigma0 = [0.0, 0.4, 1.3, 1.5, 3.0][r.random_range(0..5usize)];
        let boundary = if r.random_bool(0.5) { Boundary::Drop } else { Boundary::Clamp };
        for fft_taps in [usize::MAX, 0, 11, 13] {
            let config = PmfConfig { sigma0, k: 0.2, boundary, fft_taps, ..PmfConfig::default() };
            let mut f = PointMassFilter::new(GridFrame::unit(grid), prior.clone(), config).unwrap();
            let (kx, ky) = f.kernels(v);
            let (expected, kept) = brute_force(grid, prior.mass(), &kx, &ky, boundary);
            if kept <= 0.0 {
                prop_assert!(f.predict(&v).is_err());
                continue;
            }
            f.predict(&v).unwrap();
            let expected: Vec<f64> = expected.iter().map(|e| e / kept).collect();
            prop_assert!(max_diff(f.mass(), &expected) < 1e-12, "fft_taps {}", fft_taps);
            prop_assert!((f.log_evidence() - kept.ln()).abs() < 1e-12);
        }
    }
}

/// `out(x + i, y + j) += kx[i] ky[j] p(x, y)` over every source cell and tap pair.
fn brute_force(
    grid: Grid2,
    p: &[f64],
    kx: &Kernel1d,
    ky: &Kernel1d,
    boundary: Boundary,
) -> (Vec<f64>, f64) {
    let (w, h) = (grid.width() as i64, grid.height() as i64);
    let mut out = vec![0.0; grid.len()];
    for y in 0..h {
        for x in 0..w {
            let m = p[(y * w + x) as usize];
            for (j, wy) in ky.taps.iter().enumerate() {
                for (i, wx) in kx.taps.iter().enumerate() {
                    let (mut tx, mut ty) = (x + kx.start + i as i64, y + ky.start + j as i64);
                    match boundary {
                        Boundary::Drop if tx < 0 || tx >= w || ty < 0 || ty >= h => continue,
                        _ => {
                            tx = tx.clamp(0, w - 1);
                            ty = ty.clamp(0, h - 1);
                        }
                    }
                    out[(ty * w + tx) as usize] += m * wx * wy;
                }
            }
        }
    }
    let kept = out.iter().sum();
    (out, kept)
}

#[test]
fn kernel_covariance_grows_with_the_displacement() {
    let grid = Grid2::new(64, 64).unwrap();
    let frame = GridFrame::new(grid, 0.01, Point2::new(0.0, 0.0)).unwrap();
    let prior = GridMarginal::delta(grid, Cell::new(20, 32)).unwrap();
    let config = PmfConfig {
        sigma0: 0.01,
        k: 0.002,
        ..PmfConfig::default()
    };
    let mut f = PointMassFilter::new(frame, prior, config).unwrap();
    // 10 cm right: Sigma = 1e-4 + 0.002 * 0.1 = 3e-4 m^2, sigma = 1.732 cells.
    f.predict(&Point2::new(0.1, 0.0)).unwrap();
    let m = f.marginal();
    let (mx, my) = m.mean();
    assert!(
        (mx - 30.0).abs() < 1e-9 && (my - 32.0).abs() < 1e-9,
        "({mx}, {my})"
    );
    let var_x: f64 = grid
        .cells()
        .map(|c| m.at(c) * (c.x as f64 - mx).powi(2))
        .sum();
    // A sampled, truncated Gaussian of variance 3: the discrete variance is within 1%.
    assert!((var_x - 3.0).abs() < 0.03, "{var_x}");
    assert!(f.compress().entropy > 0.0);
    assert_eq!(f.compress().map, Point2::new(0.305, 0.325));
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
    assert!(f.predict(&Point2::new(f64::INFINITY, 0.0)).is_err());
    assert!(matches!(
        f.predict(&Point2::new(9.0, 0.0)),
        Err(Error::ZeroEvidence { .. })
    ));
    assert!(f.update_likelihood(&[1.0; 15]).is_err());
    assert!(f.update_likelihood(&[-1.0; 16]).is_err());
    assert_eq!(f.marginal(), GridMarginal::uniform(grid));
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
    exact.predict(&Point2::new(0.0, 0.0)).unwrap();
    pruned.predict(&Point2::new(0.0, 0.0)).unwrap();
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
