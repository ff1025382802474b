//! The joint histogram on hand-computed cases and its invariants.

use haptic::prelude::*;

fn corridor(n: usize) -> Grid2 {
    Grid2::new(n, 1).unwrap()
}

#[test]
fn three_cell_contact_then_move() {
    // 3x1, one object, perfect radius-0 sensor. Contact: agent == object, P = 1/3.
    // Move +1: the hypothesis at x = 2 leaves the grid, P(kept) = 2/3.
    let g = corridor(3);
    let u = GridMarginal::uniform(g);
    let mut j = JointHistogram::new(u.clone(), vec![u], ContactSensor::perfect(0)).unwrap();
    j.update(&Reading::contacts(vec![Some(true)])).unwrap();
    j.predict(&GridMove::shift(1, 0)).unwrap();
    let a = j.agent_marginal();
    let o = j.object_marginal(0).unwrap();
    for (x, (pa, po)) in [(0.0, 0.5), (0.5, 0.5), (0.5, 0.0)].iter().enumerate() {
        assert!((a.mass()[x] - pa).abs() < 1e-15);
        assert!((o.mass()[x] - po).abs() < 1e-15);
    }
    let expected = (1.0f64 / 3.0).ln() + (2.0f64 / 3.0).ln();
    assert!((j.log_evidence() - expected).abs() < 1e-14);
    // The joint itself: agent one cell right of the object.
    assert!((j.probability(Cell::new(1, 0), &[Cell::new(0, 0)]).unwrap() - 0.5).abs() < 1e-15);
    assert_eq!(
        j.probability(Cell::new(1, 0), &[Cell::new(1, 0)]).unwrap(),
        0.0
    );
}

#[test]
fn paper_one_object_negative_reading() {
    // MLMF paper, figure 7: N = 11, uniform object prior, one perfect no-contact reading:
    // P(O = o) = (1 - pi_a(o - d)) / (N - 1), the agent marginal unchanged.
    let g = corridor(11);
    let mut w = vec![0.0; 11];
    w[3] = 0.23;
    w[4] = 0.5;
    w[5] = 0.27;
    let agent = GridMarginal::from_weights(g, w.clone()).unwrap();
    let mut j = JointHistogram::new(
        agent.clone(),
        vec![GridMarginal::uniform(g)],
        ContactSensor::perfect(0),
    )
    .unwrap();
    j.predict(&GridMove::shift(2, 0)).unwrap(); // d = 2: no hypothesis leaves the grid
    j.update(&Reading::contacts(vec![Some(false)])).unwrap();
    let o = j.object_marginal(0).unwrap();
    for x in 0..11 {
        let pa = if x >= 2 { w[x - 2] } else { 0.0 };
        let expect = (1.0 - pa) / 10.0;
        assert!((o.mass()[x] - expect).abs() < 1e-15, "cell {x}");
    }
    assert!((o.mass()[5] - 0.077).abs() < 1e-15);
    assert!((o.mass()[0] - 0.1).abs() < 1e-15);
    let a = j.agent_marginal();
    for x in 2..11 {
        assert!((a.mass()[x] - w[x - 2]).abs() < 1e-15);
    }
    // Evidence: P(no contact) = 1 - 1/11 whatever the agent.
    assert!((j.log_evidence() - (10.0f64 / 11.0).ln()).abs() < 1e-15);
}

fn filter_2d() -> JointHistogram {
    let g = Grid2::new(4, 3).unwrap();
    let w: Vec<f64> = (0..12).map(|i| 1.0 + (i % 5) as f64).collect();
    let agent = GridMarginal::from_weights(g, w).unwrap();
    let o1 = GridMarginal::uniform(g);
    let o2 = GridMarginal::uniform_box(g, Cell::new(1, 1), Cell::new(3, 2)).unwrap();
    JointHistogram::new(
        agent,
        vec![o1, o2],
        ContactSensor::new(1, 0.9, 0.1).unwrap(),
    )
    .unwrap()
}

#[test]
fn identity_move_and_null_readings_change_nothing() {
    let mut j = filter_2d();
    j.update(&Reading::contacts(vec![Some(false), Some(true)]))
        .unwrap();
    let (table, ev) = (j.table().to_vec(), j.log_evidence());
    j.predict(&GridMove::shift(0, 0)).unwrap();
    j.update(&Reading::contacts(vec![None, None])).unwrap();
    j.update(&Reading {
        contacts: vec![None, None],
        walls: WallReadings::NONE,
    })
    .unwrap();
    assert_eq!(j.table(), &table[..]);
    assert_eq!(j.log_evidence(), ev);
}

#[test]
fn uninformative_sensor_changes_nothing_but_the_evidence() {
    // p_detect == p_false: every reading has the same likelihood in every state.
    let g = Grid2::new(3, 3).unwrap();
    let w: Vec<f64> = (0..9).map(|i| (i + 1) as f64).collect();
    let prior = GridMarginal::from_weights(g, w).unwrap();
    let mut j = JointHistogram::new(
        prior.clone(),
        vec![prior.clone()],
        ContactSensor::new(1, 0.3, 0.3).unwrap(),
    )
    .unwrap();
    let before = j.table().to_vec();
    j.update(&Reading {
        contacts: vec![Some(true)],
        walls: WallReadings::new([Some(true), None, None, None]),
    })
    .unwrap();
    for (a, b) in j.table().iter().zip(&before) {
        assert!((a - b).abs() < 1e-15);
    }
    assert!((j.log_evidence() - 2.0 * 0.3f64.ln()).abs() < 1e-14);
}

#[test]
fn mass_stays_normalised_non_negative_and_evidence_never_grows() {
    let mut j = filter_2d();
    let steps = [
        (
            GridMove::shift(1, 0),
            Reading::contacts(vec![Some(false), None]),
        ),
        (
            GridMove::shift(0, 1),
            Reading {
                contacts: vec![Some(true), Some(false)],
                walls: WallReadings::new([None, Some(false), None, None]),
            },
        ),
        (
            GridMove::shift(-1, -1),
            Reading::contacts(vec![None, Some(true)]),
        ),
        (
            GridMove::shift(1, 1),
            Reading::contacts(vec![Some(false), Some(false)]),
        ),
    ];
    let mut last = j.log_evidence();
    for (mv, r) in &steps {
        j.predict(mv).unwrap();
        assert!(
            j.log_evidence() <= last + 1e-12,
            "{} > {}",
            j.log_evidence(),
            last
        );
        last = j.log_evidence();
        j.update(r).unwrap();
        assert!(j.log_evidence() <= last + 1e-12);
        last = j.log_evidence();
        let total: f64 = j.table().iter().sum();
        assert!((total - 1.0).abs() < 1e-12);
        assert!(j.table().iter().all(|&p| p >= 0.0 && p.is_finite()));
        let (a, objs) = j.marginals();
        assert!((a.mass().iter().sum::<f64>() - 1.0).abs() < 1e-12);
        for o in objs {
            assert!((o.mass().iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }
}

#[test]
fn failed_updates_leave_the_joint_unchanged() {
    let g = Grid2::new(3, 2).unwrap();
    let u = GridMarginal::uniform(g);
    let delta = GridMarginal::delta(g, Cell::new(2, 1)).unwrap();
    let mut j = JointHistogram::new(u.clone(), vec![delta], ContactSensor::perfect(0)).unwrap();
    j.predict(&GridMove::shift(1, 0)).unwrap();
    let (table, ev) = (j.table().to_vec(), j.log_evidence());
    // Every agent hypothesis leaves the grid.
    let e = j.predict(&GridMove::shift(-3, 0)).unwrap_err();
    assert!(matches!(
        e,
        Error::ZeroEvidence {
            during: EvidenceSource::Motion
        }
    ));
    // Touching an object known to be at (2, 1) while reporting the down wall: impossible.
    let e = j
        .update(&Reading {
            contacts: vec![Some(true)],
            walls: WallReadings::new([None, None, Some(true), None]),
        })
        .unwrap_err();
    assert!(matches!(
        e,
        Error::ZeroEvidence {
            during: EvidenceSource::Measurement
        }
    ));
    // Wrong number of contact entries.
    assert!(matches!(
        j.update(&Reading::contacts(vec![None, None])),
        Err(Error::ShapeMismatch {
            expected: 1,
            found: 2,
            ..
        })
    ));
    assert_eq!(j.table(), &table[..]);
    assert_eq!(j.log_evidence(), ev);
    // And it still works afterwards.
    j.update(&Reading::contacts(vec![Some(true)])).unwrap();
    assert_eq!(j.map_estimate(), Cell::new(2, 1));
}

#[test]
fn table_budget_is_checked_before_allocating() {
    let g = Grid2::new(10, 10).unwrap();
    let u = GridMarginal::uniform(g);
    // 100^3 = 1e6 cells: fine under the default budget, refused under a budget of 1e5.
    assert!(
        JointHistogram::new(
            u.clone(),
            vec![u.clone(), u.clone()],
            ContactSensor::perfect(0)
        )
        .is_ok()
    );
    let e = JointHistogram::with_cell_budget(
        u.clone(),
        vec![u.clone(), u.clone()],
        ContactSensor::perfect(0),
        100_000,
    )
    .unwrap_err();
    assert!(matches!(
        e,
        Error::TooLarge {
            cells: 1_000_000,
            budget: 100_000,
            ..
        }
    ));
    // Far beyond memory: 100^10 cells, refused without trying.
    let e = JointHistogram::with_cell_budget(
        u.clone(),
        vec![u.clone(); 9],
        ContactSensor::perfect(0),
        u64::MAX,
    )
    .unwrap_err();
    assert!(matches!(e, Error::TooLarge { .. }));
    assert_eq!(JointHistogram::<2>::required_cells(400, 3), 400u128.pow(4));
    assert_eq!(
        JointHistogram::<2>::required_cells(usize::MAX, 40),
        u128::MAX
    );
}

#[test]
fn object_queries_are_checked() {
    let j = filter_2d();
    assert_eq!(j.num_objects(), 2);
    assert!(matches!(
        j.object_marginal(2),
        Err(Error::NoSuchObject { index: 2, count: 2 })
    ));
    let g = Grid2::new(2, 2).unwrap();
    let mismatch = JointHistogram::new(
        GridMarginal::uniform(g),
        vec![GridMarginal::uniform(Grid2::new(4, 1).unwrap())],
        ContactSensor::perfect(0),
    );
    assert!(matches!(mismatch, Err(Error::GridMismatch { .. })));
    let h = j.joint_entropy();
    assert!(h > 0.0 && h <= (12f64.powi(3)).ln() + 1e-12);
}

#[test]
fn long_negative_histories_do_not_underflow() {
    // 10^4 noisy "nothing here" readings: the evidence is tiny but its log stays finite.
    let g = Grid2::new(6, 1).unwrap();
    let u = GridMarginal::uniform(g);
    let mut j = JointHistogram::new(
        u.clone(),
        vec![u],
        ContactSensor::new(0, 0.9, 0.05).unwrap(),
    )
    .unwrap();
    for k in 0..10_000 {
        let dx = if (k / 5) % 2 == 0 { 1 } else { -1 };
        j.predict(&GridMove::shift(dx, 0)).unwrap();
        j.update(&Reading::contacts(vec![Some(false)])).unwrap();
    }
    assert!(j.log_evidence().is_finite() && j.log_evidence() < -100.0);
    let o = j.object_marginal(0).unwrap();
    assert!((o.mass().iter().sum::<f64>() - 1.0).abs() < 1e-12);
    assert!(o.mass().iter().all(|p| p.is_finite()));
}

#[test]
fn three_dimensional_contact_then_move() {
    // 2x2x2, one object, perfect radius-0 sensor. Contact: agent == object, P = 1/8.
    // Move +z: the four hypotheses on the top layer leave the grid, P(kept) = 1/2.
    let g = Grid3::new(2, 2, 2).unwrap();
    let u = GridMarginal::uniform(g);
    let mut j = JointHistogram::new(u.clone(), vec![u], ContactSensor::perfect(0)).unwrap();
    j.update(&Reading::contacts(vec![Some(true)])).unwrap();
    j.predict(&GridMove::by([0, 0, 1])).unwrap();
    let a = j.agent_marginal();
    let o = j.object_marginal(0).unwrap();
    for c in g.cells() {
        let (pa, po) = if c.z() == 1 { (0.25, 0.0) } else { (0.0, 0.25) };
        assert_eq!(a.at(c), pa, "agent {c}");
        assert_eq!(o.at(c), po, "object {c}");
    }
    let expected = (1.0f64 / 8.0).ln() + 0.5f64.ln();
    assert!((j.log_evidence() - expected).abs() < 1e-14);
    // The agent sits right above the object.
    let (agent, object) = (Cell::at([1, 0, 1]), Cell::at([1, 0, 0]));
    assert_eq!(j.probability(agent, &[object]).unwrap(), 0.25);
    assert_eq!(j.probability(agent, &[agent]).unwrap(), 0.0);
    // The ceiling is felt everywhere now; the floor nowhere.
    let mut walls = WallReadings::<3>::NONE;
    walls.set(Wall::Z_MAX, Some(true));
    walls.set(Wall::Z_MIN, Some(false));
    let before = j.log_evidence();
    j.update(&Reading {
        contacts: vec![None],
        walls,
    })
    .unwrap();
    assert_eq!(j.log_evidence(), before);
    walls.set(Wall::Z_MIN, Some(true));
    assert!(matches!(
        j.update(&Reading {
            contacts: vec![None],
            walls
        }),
        Err(Error::ZeroEvidence { .. })
    ));
}

#[test]
fn agent_likelihood_reweighs_every_object_configuration() {
    // 3x1, one object, contact (agent == object); then ln l(a) = a: both marginals become
    // proportional to e^a, and the evidence gains the mean of e^a under the agent marginal.
    let g = corridor(3);
    let u = GridMarginal::uniform(g);
    let mut j = JointHistogram::new(u.clone(), vec![u], ContactSensor::perfect(0)).unwrap();
    j.update(&Reading::contacts(vec![Some(true)])).unwrap();
    j.update_log_likelihood(&|c: &Cell| c.x() as f64 - 500.0)
        .unwrap();
    let e: Vec<f64> = (0..3).map(|x| (x as f64).exp()).collect();
    let total: f64 = e.iter().sum();
    for (x, ex) in e.iter().enumerate() {
        assert!((j.agent_marginal().mass()[x] - ex / total).abs() < 1e-15);
        assert!((j.object_marginal(0).unwrap().mass()[x] - ex / total).abs() < 1e-15);
    }
    let expected = (1.0f64 / 3.0).ln() + (total / 3.0).ln() - 500.0;
    assert!((j.log_evidence() - expected).abs() < 1e-12);
    // NaN, +inf and an impossible likelihood are errors that leave the table as it was.
    let table = j.table().to_vec();
    assert!(j.update_log_likelihood(&|_: &Cell| f64::NAN).is_err());
    assert!(j.update_log_likelihood(&|_: &Cell| f64::INFINITY).is_err());
    assert!(
        j.update_log_likelihood(&|_: &Cell| f64::NEG_INFINITY)
            .is_err()
    );
    assert_eq!(j.table(), &table[..]);
}

/// A move that keeps only subnormal mass: each moved entry of the table rounds by up to half
/// the smallest subnormal, so the table is normalised by its own moved sum, not the agent
/// marginal's (the input a fuzzing run of the update API found).
#[test]
fn a_move_that_keeps_only_subnormal_mass_stays_normalised() {
    let g = Grid1::new(5).unwrap();
    let agent = GridMarginal::from_weights(g, vec![3.1e-322, 0.0, 5.06e-321, 5e-324, 1.0]).unwrap();
    let one = GridMarginal::delta(g, Cell::at([3])).unwrap();
    let sensor = ContactSensor::perfect(0);
    let mut j = JointHistogram::new(agent, vec![one, GridMarginal::uniform(g)], sensor).unwrap();
    let mut k = [[[0.0; 3]; 3]; 3];
    k[0][0] = [1.0 / 3.0; 3];
    let noise = NoiseKernel::<1>::from_weights(&k.as_flattened().as_flattened()[..3]).unwrap();
    j.predict(&GridMove::by([2]).with_noise(noise)).unwrap();
    let total: f64 = j.table().iter().sum();
    assert!((total - 1.0).abs() < 1e-12, "the table sums to {total}");
    // Only the subnormal starts at x = 0 and x = 2 stay on the grid, with 5e-321 of the mass:
    // the log evidence is that of the kept mass.
    assert!(j.log_evidence() < -730.0 && j.log_evidence().is_finite());
    let m = j.agent_marginal();
    assert!((m.mass().iter().sum::<f64>() - 1.0).abs() < 1e-12);
}
