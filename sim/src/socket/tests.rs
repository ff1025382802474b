//! Tests of the socket search.

use super::episode::*;
use super::world::*;
use haptic_core::{Point3, Vector3};
use haptic_pmf::{PmfConfig, PointMassFilter};
use haptic_policy::{Greedy, SpeedLaw};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn task() -> SocketTask {
    SocketTask::standard().unwrap()
}

#[test]
fn socket_physics_slides_along_the_wall_and_stops_at_the_socket() {
    let t = task();
    // Into the wall at an angle: stops on the face and slides right by the sideways part.
    let p = t.slide(Point3::new(-0.01, 0.2, 0.1), Vector3::new(0.05, 0.03, 0.0));
    assert!((p - Point3::new(0.0, 0.23, 0.1)).norm() < 1e-12, "{p:?}");
    // Along the wall towards the socket: stopped by its left side at y = -0.04.
    let p = t.slide(Point3::new(0.0, -0.1, 0.0), Vector3::new(0.0, 0.1, 0.0));
    assert!((p - Point3::new(0.0, -0.04, 0.0)).norm() < 1e-12, "{p:?}");
    assert!(t.reached(p));
    // Head-on onto the socket's face.
    let p = t.slide(Point3::new(-0.1, 0.01, 0.01), Vector3::new(0.2, 0.0, 0.0));
    assert!((p.x + 0.025).abs() < 1e-12 && t.reached(p));
    // The room's limits stop the plug; a non-finite move leaves it.
    let p = t.slide(Point3::new(-0.5, 0.55, 0.3), Vector3::new(0.0, 0.2, 0.2));
    assert_eq!((p.y, p.z), (0.6, 0.36));
    let q = Point3::new(-0.3, 0.0, 0.0);
    assert_eq!(t.slide(q, Vector3::new(f64::NAN, 0.0, 0.0)), q);
}

#[test]
fn socket_features_by_hand() {
    let t = task();
    let at = |x, y, z| t.feel(Point3::new(x, y, z));
    assert_eq!(at(-0.2, 0.0, 0.0), Touch::default());
    assert_eq!(at(-0.0005, 0.3, 0.1).code(), 1); // the wall's face, no edge
    // Within 2.5 cm of the right edge, and of the top right corner.
    assert_eq!(
        at(0.0, 0.49, 0.0),
        Touch {
            contact: true,
            right: true,
            ..Touch::default()
        }
    );
    assert_eq!(
        at(0.0, 0.49, 0.24),
        Touch {
            contact: true,
            right: true,
            up: true,
            ..Touch::default()
        }
    );
    // Beyond the wall's edge: nothing.
    assert_eq!(at(0.0, 0.52, 0.0), Touch::default());
    // Against the socket's left side: the socket is on the right.
    assert_eq!(
        at(0.0, -0.04, 0.0),
        Touch {
            contact: true,
            right: true,
            ..Touch::default()
        }
    );
    // Below the socket, against its bottom: the socket is above.
    assert_eq!(
        at(-0.01, 0.0, -0.04),
        Touch {
            contact: true,
            up: true,
            ..Touch::default()
        }
    );
    // On the socket's face at its centre: contact only; on the ring, right of the centre.
    assert_eq!(at(-0.025, 0.0, 0.0).code(), 1);
    assert_eq!(
        at(-0.025, 0.02, 0.001),
        Touch {
            contact: true,
            right: true,
            ..Touch::default()
        }
    );
    for code in 0..READINGS {
        assert_eq!(Touch::from_code(code).code(), code);
    }
}

#[test]
fn socket_likelihoods_are_distributions_over_readings() {
    let t = task();
    let n = t.frame().grid().len();
    let (mut full, mut solid) = (0, 0);
    for i in 0..n {
        let sum: f64 = (0..READINGS).map(|o| t.likelihoods[o][i]).sum();
        let centre = t.frame().world_from_cell(t.frame().grid().cell_inside(i));
        // Each point's model is a distribution over the 32 readings: the sum is the share
        // of the cell's points outside the solids.
        assert!(sum <= 1.0 + 1e-12, "cell {i}: {sum}");
        if !t.free[i] {
            assert_eq!(sum, 0.0);
            solid += 1;
        } else if (sum - 1.0).abs() < 1e-12 {
            full += 1;
        }
        if t.in_solid(centre) && t.free[i] {
            assert!(sum < 1.0);
        }
    }
    assert!(
        solid > 0 && full > n / 2,
        "{solid} solid, {full} free of {n}"
    );
    // Far from everything "nothing" is likely, "contact" is not; on the wall's face the
    // converse.
    let air = t.cell_of(Point3::new(-0.3, 0.0, 0.0)).unwrap();
    let face = t.cell_of(Point3::new(-0.005, 0.3, 0.1)).unwrap();
    let (air, face) = (
        t.frame().grid().index_inside(air),
        t.frame().grid().index_inside(face),
    );
    let none = t.likelihood(Touch::default());
    let contact = t.likelihood(Touch::from_code(1));
    let e = t.epsilon();
    assert!((none[air] - (1.0 - e).powi(5)).abs() < 1e-15);
    assert!((contact[air] - e * (1.0 - e).powi(4)).abs() < 1e-15);
    assert!(contact[face] > 0.9 && none[face] < 0.05);
}

#[test]
fn a_uniform_belief_compresses_to_a_random_cell_of_the_start_region() {
    let t = task();
    let start = SocketStart::center(&t);
    let pmf =
        PointMassFilter::new(t.frame(), t.prior(&start).unwrap(), PmfConfig::default()).unwrap();
    // The start region's centre, and its half extent, in the socket's frame.
    let centre = Point3::new(-0.45, 0.0, 0.1) - t.goal();
    let half = Vector3::new(0.05, 0.25, 0.1);
    let mut g = ChaCha8Rng::seed_from_u64(5);
    let n = 4000;
    let (mut sum, mut seen) = (Vector3::zeros(), std::collections::HashSet::new());
    for _ in 0..n {
        let f = t.compress(&pmf, &mut g);
        let d = f.map.coords - centre;
        // A cell of the region (its centre lies in the closed region), never a favoured one.
        assert!((0..3).all(|k| d[k].abs() <= half[k] + 1e-9), "{d:?}");
        sum += d;
        seen.insert(f.map.coords.map(|v| (v * 1000.0).round() as i64));
        // Uniform over the 5 x 26 x 10 cells whose centres lie in the (closed) start region,
        // of 8e-6 m³ each.
        assert!(
            (f.entropy - (1300.0 * 8e-6f64).ln()).abs() < 1e-9,
            "{}",
            f.entropy
        );
    }
    // Uniform over the 1,300 tied cells: the picks' mean is the centre within four standard
    // errors per axis, and they spread over most of the cells.
    let mean = sum / n as f64;
    for k in 0..3 {
        let se = half[k] / 3f64.sqrt() / (n as f64).sqrt();
        assert!(mean[k].abs() < 4.0 * se + 1e-3, "axis {k}: {}", mean[k]);
    }
    assert!(seen.len() > 1000, "{}", seen.len());
    // A set belief puts the most likely position at the believed start, whatever the draw.
    let case = SocketStart::case1(&t);
    let pmf =
        PointMassFilter::new(t.frame(), t.prior(&case).unwrap(), PmfConfig::default()).unwrap();
    let b = case.believed.unwrap() - t.goal();
    assert!((t.compress(&pmf, &mut g).map - Point3::from(b)).norm() < 0.02);
}

#[test]
fn socket_episodes_are_reproducible_and_learnable() {
    let t = task();
    let config = SocketConfig {
        max_steps: 120,
        ..SocketConfig::default()
    };
    let speed = SpeedLaw::new(Point3::origin(), 0.1, 0.005, 0.02).unwrap();
    let run = |seed| {
        let mut g = Greedy::new(speed);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        run_socket_episode(&t, &SocketStart::center(&t), &mut g, &config, &mut rng).unwrap()
    };
    let (a, b, c) = (run(4), run(4), run(5));
    assert_eq!(a, b);
    assert_ne!(a.path, c.path);
    assert!(
        a.reached,
        "greedy from the centre finds the socket within 120 steps"
    );
    let walked: f64 = a.path.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    assert!((walked - a.distance).abs() < 1e-12);
    let mut x = Experience::new();
    x.add(&a);
    let (s, tr) = (x.samples().unwrap(), x.transitions().unwrap());
    assert_eq!(s.len(), tr.len());
    for i in 0..tr.len() {
        assert_eq!(&s.row(i)[3..], &tr.beliefs()[4 * i..4 * i + 4]);
        let d = &s.row(i)[..3];
        assert!((d.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
    }
    let rewards = tr.rewards();
    assert_eq!(*rewards.last().unwrap(), 0.0);
    assert!(rewards[..rewards.len() - 1].iter().all(|&r| r == -1.0));
    assert_eq!(tr.terminals().iter().filter(|&&t| t).count(), 1);
}

#[test]
fn socket_task_validates() {
    let g = SocketGeometry::standard_with_socket_at(0.0, 0.0);
    assert!(SocketTask::new(g, 0.0).is_err());
    assert!(SocketTask::new(g, 0.5).is_err());
    assert!(SocketTask::new(SocketGeometry { cell: 0.03, ..g }, 0.02).is_err());
    assert!(
        SocketTask::new(
            SocketGeometry {
                ring_radius: 0.05,
                ..g
            },
            0.02
        )
        .is_err()
    );
    assert!(task().with_socket_at(0.48, 0.0).is_err()); // off the wall's face
    assert!(task().with_socket_at(0.35, 0.15).is_ok());
    let bad = SocketStart {
        truth: Point3::new(0.0, 0.0, 0.0),
        believed: None,
    };
    let mut g = Greedy::new(SpeedLaw::new(Point3::origin(), 0.1, 0.005, 0.02).unwrap());
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let r = run_socket_episode(&task(), &bad, &mut g, &SocketConfig::default(), &mut rng);
    assert!(r.is_err());
    let zero = SocketConfig {
        max_steps: 0,
        ..SocketConfig::default()
    };
    assert!(zero.validate().is_err());
}
