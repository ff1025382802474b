//! The agent-only histogram filter.

use haptic::prelude::*;

#[test]
fn walls_localise_in_a_corridor() {
    // 5x1, uniform; reading "left wall" with a perfect sensor pins the agent at x = 0.
    let g = Grid2::new(5, 1).unwrap();
    let mut f = HistogramFilter::new(GridMarginal::uniform(g), ContactSensor::perfect(0)).unwrap();
    f.update(&Reading::walls([Some(true), None, None, None]))
        .unwrap();
    assert_eq!(f.map_estimate(), Cell::new(0, 0));
    assert_eq!(f.entropy(), 0.0);
    assert!((f.log_evidence() - (0.2f64).ln()).abs() < 1e-15);
    f.predict(&GridMove::shift(3, 0)).unwrap();
    assert_eq!(f.map_estimate(), Cell::new(3, 0));
    assert!((f.log_evidence() - (0.2f64).ln()).abs() < 1e-15);
}

#[test]
fn noisy_move_spreads_mass_by_the_kernel() {
    let g = Grid2::new(5, 5).unwrap();
    let mut f = HistogramFilter::new(
        GridMarginal::delta(g, Cell::new(2, 2)).unwrap(),
        ContactSensor::perfect(0),
    )
    .unwrap();
    let k = NoiseKernel::new([[0.0, 0.1, 0.0], [0.05, 0.7, 0.05], [0.0, 0.1, 0.0]]).unwrap();
    f.predict(&GridMove::shift(1, 0).with_noise(k)).unwrap();
    let m = f.marginal();
    assert!((m.at(Cell::new(3, 2)) - 0.7).abs() < 1e-15);
    assert!((m.at(Cell::new(4, 2)) - 0.05).abs() < 1e-15); // +x
    assert!((m.at(Cell::new(2, 2)) - 0.05).abs() < 1e-15); // -x
    assert!((m.at(Cell::new(3, 3)) - 0.1).abs() < 1e-15); // +y (row j = 2)
    assert!((m.at(Cell::new(3, 1)) - 0.1).abs() < 1e-15); // -y (row j = 0)
    assert_eq!(f.log_evidence(), 0.0);
    // At the edge the kernel loses mass: that loss is evidence.
    let mut e = HistogramFilter::new(
        GridMarginal::delta(g, Cell::new(4, 0)).unwrap(),
        ContactSensor::perfect(0),
    )
    .unwrap();
    e.predict(&GridMove::shift(0, 0).with_noise(k)).unwrap();
    assert!((e.log_evidence() - (0.85f64).ln()).abs() < 1e-15);
}

#[test]
fn uniform_likelihood_changes_nothing() {
    let g = Grid2::new(4, 3).unwrap();
    let w: Vec<f64> = (0..12).map(|i| (i * i % 7) as f64 + 0.5).collect();
    let mut f = HistogramFilter::new(
        GridMarginal::from_weights(g, w).unwrap(),
        ContactSensor::perfect(0),
    )
    .unwrap();
    let before = f.mass().to_vec();
    f.update_likelihoods(&[0.37; 12]).unwrap();
    for (a, b) in f.mass().iter().zip(&before) {
        assert!((a - b).abs() < 1e-15);
    }
    assert!((f.log_evidence() - 0.37f64.ln()).abs() < 1e-15);
    f.update_log_likelihood(&|_: &Cell| -2.0).unwrap();
    for (a, b) in f.mass().iter().zip(&before) {
        assert!((a - b).abs() < 1e-15);
    }
    assert!((f.log_evidence() - (0.37f64.ln() - 2.0)).abs() < 1e-14);
}

#[test]
fn histogram_is_a_slam_belief_with_no_objects() {
    let g = Grid2::new(2, 2).unwrap();
    let f = HistogramFilter::new(GridMarginal::uniform(g), ContactSensor::perfect(0)).unwrap();
    assert_eq!(f.num_objects(), 0);
    assert!(f.object_marginals().unwrap().is_empty());
    assert!(matches!(
        f.object_marginal(0),
        Err(Error::NoSuchObject { index: 0, count: 0 })
    ));
    assert_eq!(f.agent_marginal(), f.marginal());
}

#[test]
fn three_dimensional_walls_and_noise() {
    // 3x3x3 room, a hand at the centre; a noisy move up by one cell spreads mass along z only,
    // and the ceiling is touched by what reached the top layer.
    let g = Grid3::new(3, 3, 3).unwrap();
    let mut f = HistogramFilter::new(
        GridMarginal::delta(g, Cell::at([1, 1, 0])).unwrap(),
        ContactSensor::new(0, 0.9, 0.1).unwrap(),
    )
    .unwrap();
    let mut k = [[[0.0; 3]; 3]; 3];
    k[1][1][1] = 0.8;
    k[0][1][1] = 0.1; // -z
    k[2][1][1] = 0.1; // +z
    let k = NoiseKernel::new_3d(k).unwrap();
    f.predict(&GridMove::by([0, 0, 1]).with_noise(k)).unwrap();
    let m = f.marginal();
    assert!((m.at(Cell::at([1, 1, 1])) - 0.8).abs() < 1e-15);
    assert!((m.at(Cell::at([1, 1, 0])) - 0.1).abs() < 1e-15);
    assert!((m.at(Cell::at([1, 1, 2])) - 0.1).abs() < 1e-15);
    assert_eq!(f.log_evidence(), 0.0);
    let mut walls = WallReadings::<3>::NONE;
    walls.set(Wall::Z_MAX, Some(true));
    f.update(&Reading::of_walls(walls)).unwrap();
    // P(reading) = 0.1 * 0.9 + 0.9 * 0.1 = 0.18; the top layer now holds 0.09 / 0.18.
    assert!((f.log_evidence() - 0.18f64.ln()).abs() < 1e-15);
    assert!((f.marginal().at(Cell::at([1, 1, 2])) - 0.5).abs() < 1e-15);
    // A 3D cell outside the grid is an error, not another cell.
    assert!(g.index(Cell::at([3, 0, 0])).is_err());
}
