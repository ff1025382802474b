//! The dual proposals' draws and the proposal's validation; the manifold filter against the
//! exact histogram on hard-contact rooms is in the workspace's integration tests
//! (`tests/manifold_rooms.rs`), on the rooms of `haptic_sim::rooms`.

use haptic_core::{
    Cell, ContactSensor, Grid2, GridFrame, GridMap, GridMarginal, Point2, Vector2, WallReadings,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::ParticleConfig;

#[test]
fn wall_draws_follow_the_likelihood_on_the_manifold() {
    let frame = GridFrame::new(Grid2::new(6, 4).unwrap(), 0.5, Point2::new(-1.0, 2.0)).unwrap();
    let sensor = ContactSensor::new(0, 0.9, 0.1).unwrap();
    // The left and top walls read a contact, the right one none.
    let walls = WallReadings::new([Some(true), Some(false), None, Some(true)]);
    let boxes = [(Cell([2, 1]), Cell([3, 2]))];
    let map = GridMap::from_boxes(frame.grid(), &boxes).unwrap();
    let occupied = |x: i64, y: i64| (2..=3).contains(&x) && (1..=2).contains(&y);
    for (q, obstacles) in [
        (WallContact::new(sensor, frame, &walls), false),
        (
            WallContact::on_map(sensor, frame, &map, &walls).unwrap(),
            true,
        ),
    ] {
        // The manifold: a free cell whose neighbour to the left or above is a wall (outside
        // the grid) or, on the map, occupied.
        let on = |c: Cell<2>| {
            let (x, y) = (c.0[0] as i64, c.0[1] as i64);
            let blocked = |x: i64, y: i64| x < 0 || y > 3 || (obstacles && occupied(x, y));
            !(obstacles && occupied(x, y)) && (blocked(x - 1, y) || blocked(x, y + 1))
        };
        let l = |c: Cell<2>| q.log_likelihood(&frame.world_from_cell(c)).exp();
        // q is proportional to the likelihood on the manifold, constant on the cell: its
        // density is the likelihood over its integral there (cells of 0.25 m^2).
        let z: f64 = frame.grid().cells().filter(|&c| on(c)).map(l).sum();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for c in frame.grid().cells() {
            let p = frame.world_from_cell(c) + Vector2::new(0.1, -0.2);
            let want = if on(c) {
                (l(c) / (0.25 * z)).ln()
            } else {
                f64::NEG_INFINITY
            };
            let got = q.log_density(&p);
            assert!(
                got == want || (got - want).abs() < 1e-9,
                "{c:?}: {got} {want}"
            );
            // Off the manifold a false alarm is still possible.
            assert!(
                q.log_likelihood(&p) > f64::NEG_INFINITY
                    || (obstacles && occupied(c.0[0] as i64, c.0[1] as i64))
            );
        }
        for _ in 0..20 {
            let (p, log_q) = q.sample(rng.random(), &mut rng).unwrap();
            assert!((log_q - q.log_density(&p)).abs() < 1e-12);
        }
        let n = 200_000;
        let mut counts = [0usize; 24];
        for _ in 0..n {
            let (p, _) = q.sample(rng.random(), &mut rng).unwrap();
            counts[frame
                .grid()
                .index_inside(frame.cell_from_world(&p).unwrap())] += 1;
        }
        for c in frame.grid().cells() {
            let want = if on(c) { l(c) / z } else { 0.0 };
            let got = counts[frame.grid().index_inside(c)] as f64 / n as f64;
            assert!(
                (got - want).abs() < 4.0 * (want / n as f64).sqrt() + 1e-4,
                "{c:?}: {got} {want}"
            );
        }
        assert!((q.contact_probability() - 0.9).abs() < 1e-12);
    }
    // Nothing felt: no contact. An impossible reading: nothing to draw.
    let none = WallContact::new(sensor, frame, &WallReadings::new([Some(false); 4]));
    assert_eq!(none.contact_probability(), 0.0);
    let both = WallReadings::new([Some(true), Some(true), None, None]);
    let q = WallContact::new(ContactSensor::perfect(0), frame, &both);
    assert!(q.sample(0.5, &mut ChaCha8Rng::seed_from_u64(1)).is_none());
    assert_eq!(q.log_density(&Point2::new(-0.75, 2.25)), f64::NEG_INFINITY);
}

#[test]
fn the_proposal_is_validated() {
    let grid = Grid2::new(30, 20).unwrap();
    let frame = GridFrame::unit(grid);
    for bad in [
        Proposal::Manifold {
            dual_fraction: 1.5,
            bandwidth: None,
            min_ess: 1.0,
        },
        Proposal::Manifold {
            dual_fraction: 0.5,
            bandwidth: Some(0.0),
            min_ess: 1.0,
        },
        Proposal::Manifold {
            dual_fraction: f64::NAN,
            bandwidth: None,
            min_ess: 1.0,
        },
        Proposal::Manifold {
            dual_fraction: 0.5,
            bandwidth: None,
            min_ess: f64::NAN,
        },
        Proposal::Manifold {
            dual_fraction: 0.5,
            bandwidth: None,
            min_ess: -1.0,
        },
    ] {
        let config = ParticleConfig {
            particles: 10,
            proposal: bad,
            ..ParticleConfig::default()
        };
        let rng = ChaCha8Rng::seed_from_u64(0);
        assert!(
            ParticleFilter::from_prior(frame, GridMarginal::uniform(grid), config, rng).is_err()
        );
    }
}
