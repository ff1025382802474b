//! The dual proposals' draws and the proposal's validation; the manifold filter against the
//! exact histogram on hard-contact rooms is in the workspace's integration tests
//! (`tests/manifold_rooms.rs`), on the rooms of `haptic_sim::rooms`.

use haptic_core::{
    Cell, ContactSensor, Grid2, GridFrame, GridMap, GridMarginal, Point2, WallReadings,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::ParticleConfig;

#[test]
fn wall_draws_follow_the_likelihood() {
    let frame = GridFrame::new(Grid2::new(6, 4).unwrap(), 0.5, Point2::new(-1.0, 2.0)).unwrap();
    let sensor = ContactSensor::new(0, 0.9, 0.1).unwrap();
    let walls = WallReadings::new([Some(true), Some(false), None, Some(true)]);
    let map = GridMap::from_boxes(frame.grid(), &[(Cell([2, 1]), Cell([3, 2]))]).unwrap();
    for q in [
        WallContact::new(sensor, frame, &walls),
        WallContact::on_map(sensor, frame, &map, &walls).unwrap(),
    ] {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 200_000;
        let mut counts = [0usize; 24];
        for _ in 0..20 {
            // q is proportional to the likelihood, constant on the cell: its density is the
            // likelihood over its integral (cells of 0.25 m^2).
            let (p, log_q) = q.sample(rng.random(), &mut rng).unwrap();
            let z: f64 = frame
                .grid()
                .cells()
                .map(|c| q.log_likelihood(&frame.world_from_cell(c)).exp() * 0.25)
                .sum();
            assert!((log_q - (q.log_likelihood(&p) - z.ln())).abs() < 1e-9);
        }
        let z: f64 = frame
            .grid()
            .cells()
            .map(|c| q.log_likelihood(&frame.world_from_cell(c)).exp())
            .sum();
        for _ in 0..n {
            let (p, _) = q.sample(rng.random(), &mut rng).unwrap();
            counts[frame
                .grid()
                .index_inside(frame.cell_from_world(&p).unwrap())] += 1;
        }
        for c in frame.grid().cells() {
            let want = q.log_likelihood(&frame.world_from_cell(c)).exp() / z;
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
