use haptic_core::{Cell, Grid3, Reading, WallReadings};

use super::object::z_exact;
use super::*;
use crate::correlate::Correlator;

#[test]
fn the_footprint_is_budgeted_and_only_built_for_objects() {
    let g = Grid3::new(6, 5, 4).unwrap();
    let foot = |r| footprint_len(footprint_radii(g, r));
    assert_eq!(foot(1), 27);
    // Clipped per axis to what the grid holds: 11 x 9 x 7.
    assert_eq!(foot(100), 693);
    let (small, big) = (Exact::bytes_needed(g, 2, 1), Exact::bytes_needed(g, 2, 100));
    let per_entry = (8 * 3 + 8 + std::mem::size_of::<Term<3>>() + 2 * UNDO_ENTRY) as u128;
    assert_eq!(big - small, (693 - 27) * per_entry);
    assert_eq!(Exact::bytes_needed(g, 0, 1), Exact::bytes_needed(g, 0, 100));
    let u = GridMarginal::uniform(g);
    let sensor = ContactSensor::perfect(100);
    let none = Exact::new(&u, &[], sensor).unwrap();
    assert!(none.foot.is_empty() && none.deltas.capacity() == 0);
    let two = Exact::new(&u, &[u.clone(), u.clone()], sensor).unwrap();
    assert_eq!(two.foot.len(), 693);
    assert!(two.memory_bytes() as u128 <= big + 4096);
    assert!(two.memory_bytes() as u128 >= big - 4096);
}

/// Per-cell work stays in regions: every live start cell lies in the live region, the
/// buffers hold zeros (and impossible start cells) outside theirs, and the incremental `Z`
/// agree with a recomputation from the memory at every live start cell, while moves and
/// wall readings shrink the live set.
#[test]
fn regions_hold_every_live_start_cell_and_zeros_outside() {
    let g = haptic_core::Grid2::new(9, 7).unwrap();
    let agent = GridMarginal::uniform_box(g, Cell::at([0, 0]), Cell::at([7, 5])).unwrap();
    let u = GridMarginal::uniform(g);
    let sensor = ContactSensor::new(1, 0.9, 0.05).unwrap();
    let mut f = Exact::new(&agent, &[u.clone(), u], sensor).unwrap();
    let within = |r: &Region<2>, a: usize| {
        let c = g.cell_inside(a);
        (0..2).all(|k| r[k].contains(&c[k]))
    };
    // Each cycle of moves returns to the start; the walk reaches x + 3 and y + 2.
    let moves = [
        [1, 0],
        [1, 1],
        [0, 1],
        [-1, 0],
        [2, 0],
        [0, -1],
        [-3, 0],
        [0, -1],
    ];
    for (t, mv) in moves.iter().cycle().take(40).enumerate() {
        f.predict(*mv).unwrap();
        let mut walls = WallReadings::NONE;
        if t % 4 == 1 {
            walls.set(haptic_core::Wall::X_MAX, Some(false));
        }
        f.update(&Reading {
            contacts: vec![Some(t % 3 == 0), Some(t % 5 == 1)],
            walls,
        })
        .unwrap();
        assert!(!f.log_mode);
        for a in 0..g.len() {
            if f.live[a] != 0.0 {
                assert!(within(&f.live_box, a), "step {t}: live {a} outside");
            }
            if !within(&f.feasible, a) {
                assert_eq!((f.v[a], f.w[a], f.live[a]), (0.0, 0.0, 0.0), "step {t}");
            }
            if f.w[a] != 0.0 || f.w_next[a] != 0.0 {
                let b = if f.w[a] != 0.0 { 0 } else { 1 };
                assert!(within(&f.w_boxes[b], a), "step {t}: w at {a}");
            }
            for (o, boxes) in f.objects.iter().zip(&f.z_boxes) {
                if o.z[a] != 0.0 || o.z_err[a] != 0.0 {
                    assert!(within(&boxes[0], a), "step {t}: z at {a}");
                }
                if o.z_next[a] != 0.0 || o.err_next[a] != 0.0 {
                    assert!(within(&boxes[1], a), "step {t}: z_next at {a}");
                }
                if f.live[a] != 0.0 {
                    let (z, _) = z_exact(o, g, f.off, &f.foot, a);
                    assert!(close(o.z[a], z, 1e-9), "step {t} at {a}: {} vs {z}", o.z[a]);
                }
            }
        }
    }
    // The moves kept only starts with x <= 5 and y <= 4 of the prior's 8 x 6.
    assert_eq!(f.live_box, [0..6, 0..5]);
    let total: f64 = f.agent_mass().iter().sum();
    assert!((total - 1.0).abs() < 1e-12);
}

fn corridor(n: usize) -> Grid<2> {
    haptic_core::Grid2::new(n, 1).unwrap()
}

fn mass(g: Grid<2>, w: Vec<f64>) -> GridMarginal<2> {
    GridMarginal::from_weights(g, w).unwrap()
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs().max(f64::MIN_POSITIVE)
}

/// Two objects whose evidence about the start cell cancels: object 0's `Z` spans `e^758`
/// over the start cells and object 1's `e^-379`, so no single scale per object holds them,
/// yet the posterior is `[pf / pd, 1]` (normalised), about `[2.3e-165, 1]`.
#[test]
fn opposing_objects_beyond_one_scale_are_exact_in_log_mode() {
    let g = corridor(2);
    let (pd, pf) = (1.6840942122573299e-12, 3.9475811236998625e-177);
    let sensor = ContactSensor::new(0, pd, pf).unwrap();
    let objects = [mass(g, vec![0.0, 1.0]), mass(g, vec![1.0, 0.0])];
    let mut f = Exact::new(&GridMarginal::uniform(g), &objects, sensor).unwrap();
    f.update(&Reading::contacts(vec![Some(true), None]))
        .unwrap();
    assert!(!f.log_mode, "one reading fits the linear form");
    f.update(&Reading::contacts(vec![Some(true), Some(true)]))
        .unwrap();
    assert!(f.log_mode);
    // Start 0: pf (step 0) * pf pd (step 1); start 1: pd * pd pf.
    let ratio = pf / pd;
    let m = f.agent_mass();
    assert!(close(m[0], ratio / (1.0 + ratio), 1e-12), "{m:?}");
    assert!(close(m[1], 1.0 / (1.0 + ratio), 1e-12), "{m:?}");
    let evidence = 0.5f64.ln() + pd.ln() + pf.ln() + (pd + pf).ln();
    assert!(
        close(f.log_evidence(), evidence, 1e-13),
        "{}",
        f.log_evidence()
    );
    // The object marginals keep their one-cell priors, by every correlation.
    let corr = Correlator::new(g);
    for how in [Correlation::Auto, Correlation::Direct, Correlation::Sparse] {
        let o = f.object_masses(how, &corr, None);
        assert_eq!(o, vec![vec![0.0, 1.0], vec![1.0, 0.0]], "{how:?}");
    }
}

/// A wall reading of probability `p` at the left end of a 3-cell corridor, then a move of 2
/// that only the leftmost start survives: `P(data) = p / 2 / 3`, the agent surely at the
/// right end. With `p = 1e-200` the linear form holds it (and the move's rescale of `v`
/// keeps the evidence); with `p = 1e-300` the start cell's `v` falls below the linear floor
/// while its posterior (`~7e-301`) is representable: log mode.
#[test]
fn a_tiny_wall_likelihood_survives_a_move_that_keeps_only_it() {
    let g = corridor(3);
    for (p, log_mode) in [(1e-200, false), (1e-300, true)] {
        let sensor = ContactSensor::new(0, p, 0.5).unwrap();
        let mut f = Exact::new(&GridMarginal::uniform(g), &[], sensor).unwrap();
        let mut walls = WallReadings::NONE;
        walls.set(haptic_core::Wall::X_MIN, Some(true)); // touching at x = 0: p, else 0.5
        walls.set(haptic_core::Wall::X_MAX, Some(false)); // 1 - p at x = 2, else 0.5
        f.update(&Reading::of_walls(walls)).unwrap();
        assert_eq!(f.log_mode, log_mode, "p = {p:e}");
        f.predict([2, 0]).unwrap();
        assert_eq!(f.agent_mass(), vec![0.0, 0.0, 1.0], "p = {p:e}");
        let evidence = p.ln() + 0.5f64.ln() - 3f64.ln();
        assert!(
            close(f.log_evidence(), evidence, 1e-13),
            "p = {p:e}: {} vs {evidence}",
            f.log_evidence()
        );
    }
}

/// The same with the tiny factor from an agent-only log-likelihood: `-700` at the left
/// end, below the linear floor, the start cell's posterior `e^-700 / 2` representable.
#[test]
fn a_tiny_agent_likelihood_survives_a_move_that_keeps_only_it() {
    let g = corridor(3);
    let mut f = Exact::new(&GridMarginal::uniform(g), &[], ContactSensor::perfect(0)).unwrap();
    f.update_agent(&|c: &Cell<2>| if c.x() == 0 { -700.0 } else { 0.0 })
        .unwrap();
    assert!(f.log_mode);
    assert!(close(f.agent_mass()[0], (-700f64).exp() / 2.0, 1e-12));
    f.predict([2, 0]).unwrap();
    assert_eq!(f.agent_mass(), vec![0.0, 0.0, 1.0]);
    assert!(close(f.log_evidence(), -700.0 - 3f64.ln(), 1e-13));
}

/// The smallest subnormal as `p_detect`, exact on the linear path: one object surely at
/// the left end of a 3-cell corridor, a contact reading (`5e-324` there, `1e-300`
/// elsewhere), then a move of 2 that only the left start survives: `P(data) = 5e-324 / 3`.
#[test]
fn the_smallest_subnormal_p_detect_is_exact() {
    let g = corridor(3);
    let sensor = ContactSensor::new(0, 5e-324, 1e-300).unwrap();
    let object = mass(g, vec![1.0, 0.0, 0.0]);
    let mut f = Exact::new(&GridMarginal::uniform(g), &[object], sensor).unwrap();
    f.update(&Reading::contacts(vec![Some(true)])).unwrap();
    assert!(!f.log_mode);
    // Start 0 weighs 5e-324 against 1e-300 for each of the others.
    let ratio = 5e-324f64.ln() - 1e-300f64.ln();
    assert!(
        close(f.agent_mass()[0], ratio.exp() / 2.0, 1e-12),
        "{:?}",
        f.agent_mass()
    );
    f.predict([2, 0]).unwrap();
    assert_eq!(f.agent_mass(), vec![0.0, 0.0, 1.0]);
    let evidence = 5e-324f64.ln() - 3f64.ln();
    assert!(
        close(f.log_evidence(), evidence, 1e-13),
        "{}",
        f.log_evidence()
    );
}

/// A start cell whose posterior is below the normal range is ruled out (as a flush of
/// unrepresentable masses does), without leaving linear mode: `e^-800` against 1.
#[test]
fn an_unrepresentable_start_cell_is_ruled_out_in_linear_mode() {
    let g = corridor(3);
    let mut f = Exact::new(&GridMarginal::uniform(g), &[], ContactSensor::perfect(0)).unwrap();
    f.update_agent(&|c: &Cell<2>| match c.x() {
        0 => -800.0,
        1 => -720.0,
        _ => 0.0,
    })
    .unwrap();
    assert!(!f.log_mode);
    assert_eq!(f.live[0], 0.0);
    assert_eq!(f.live[1], 0.0);
    assert!(close(f.log_evidence(), -(3f64.ln()), 1e-15));
    // Which the move then shows: nothing is left where only those starts could go.
    let err = f.predict([2, 0]).unwrap_err();
    assert!(matches!(err, Error::ZeroEvidence { .. }), "{err:?}");
}

/// A hard contradiction that linear mode cannot tell from underflow (every `Z` is 0): the
/// log-space retry finds it true, reports it, and leaves the filter as it was (linear).
#[test]
fn a_true_contradiction_after_the_log_retry_leaves_the_filter_unchanged() {
    let g = corridor(3);
    let agent = mass(g, vec![0.0, 0.5, 0.5]);
    let object = mass(g, vec![1.0, 0.0, 0.0]);
    let mut f = Exact::new(&agent, &[object], ContactSensor::perfect(0)).unwrap();
    let (before, ev) = (f.agent_mass(), f.log_evidence());
    let err = f.update(&Reading::contacts(vec![Some(true)])).unwrap_err();
    assert!(matches!(err, Error::ZeroEvidence { .. }), "{err:?}");
    assert!(!f.log_mode);
    assert_eq!(f.agent_mass(), before);
    assert_eq!(f.log_evidence(), ev);
    assert_eq!(f.objects[0].visited.len(), 0);
    assert_eq!(f.objects[0].z, vec![1.0; 3]);
}

/// The sparse correlation's cancellation: `W` sits where `rho` is `e^-122` of the memory's
/// base, so `base sum W - (nearly all of it)` is rounding noise; the direct sum replaces it.
/// The object's prior holds one cell: its marginal is that cell.
#[test]
fn sparse_cancellation_falls_back_to_the_direct_sum() {
    let g = corridor(2);
    let sensor = ContactSensor::new(0, 8.57687971518653e-309, 1.8122554614247458e-255).unwrap();
    let agent = mass(g, vec![0.9040378319139066, 0.09596216808609347]);
    let mut f = Exact::new(&agent, &[mass(g, vec![0.0, 1.0])], sensor).unwrap();
    let walls = |w: [bool; 4]| WallReadings::from_flat(&w.map(Some)).unwrap();
    let steps = [
        (Some(false), walls([true, false, true, true])),
        (Some(false), WallReadings::NONE),
        (Some(true), walls([true; 4])),
        (Some(false), WallReadings::NONE),
    ];
    for (c, w) in steps {
        f.update(&Reading {
            contacts: vec![c],
            walls: w,
        })
        .unwrap();
    }
    let corr = Correlator::new(g);
    for how in [Correlation::Sparse, Correlation::Fft, Correlation::Auto] {
        assert_eq!(
            f.object_masses(how, &corr, None),
            vec![vec![0.0, 1.0]],
            "{how:?}"
        );
    }
}

/// A sensor whose footprint covers the whole grid says nothing about where the object is:
/// its marginal stays its prior, even when the start cell's weight (`~1e-214`) times the
/// memory's ratios (`~1e-107`) would underflow unless the weights are scaled first.
#[test]
fn object_marginals_scale_their_weights_before_correlating() {
    let g = haptic_core::Grid3::new(1, 2, 2).unwrap();
    let agent = GridMarginal::from_weights(g, vec![0.0, 0.27, 0.52, 0.21]).unwrap();
    let prior = vec![0.0, 0.33, 0.26, 0.41];
    let object = GridMarginal::from_weights(g, prior.clone()).unwrap();
    let sensor = ContactSensor::new(1, 2.2250738585072014e-308, 4.974642524998127e-255).unwrap();
    let mut f = Exact::new(&agent, &[object], sensor).unwrap();
    let b = |v: i8| match v {
        0 => Some(false),
        1 => Some(true),
        _ => None,
    };
    let steps: [([i64; 3], i8, [i8; 6]); 5] = [
        ([0, 0, 0], 1, [1, 1, 2, 2, 0, 1]),
        ([0, 1, 0], 0, [1, 1, 2, 0, 0, 1]),
        ([0, 0, 0], 2, [2; 6]),
        ([0, 0, 0], 1, [1, 1, 0, 1, 2, 2]),
        ([0, 0, 0], 2, [1, 2, 0, 2, 0, 1]),
    ];
    let corr = Correlator::new(g);
    for (mv, c, w) in steps {
        f.predict(mv).unwrap();
        let walls = WallReadings::from_flat(&w.map(b)).unwrap();
        f.update(&Reading {
            contacts: vec![b(c)],
            walls,
        })
        .unwrap();
        for how in [Correlation::Direct, Correlation::Sparse, Correlation::Fft] {
            let o = &f.object_masses(how, &corr, None)[0];
            for (x, p) in o.iter().zip(&prior) {
                assert!((x - p).abs() < 1e-13, "{how:?}: {o:?}");
            }
        }
    }
}

/// A long history of negative readings (the agent sweeping a 6-cell corridor) drives some
/// `rho_rel` below the floor and rescales `Z` down many times: the live `Z` are then
/// recomputed instead of the underflow slack growing with each rescale, so the filter stays
/// in linear mode. `P(data) = (1/6) (1/6) sum_o 0.1^n_o 0.95^(T - n_o)`, `n_o` the visits
/// of cell `o` (only the start at the left end survives the sweeps).
#[test]
fn a_long_negative_history_stays_linear_and_exact() {
    let g = corridor(6);
    let sensor = ContactSensor::new(0, 0.9, 0.05).unwrap();
    let u = GridMarginal::uniform(g);
    let mut f = Exact::new(&u, std::slice::from_ref(&u), sensor).unwrap();
    let (mut x, mut visits, steps) = (0i64, [0u64; 6], 20_000);
    for k in 0..steps {
        let dx = if (k / 5) % 2 == 0 { 1 } else { -1 };
        f.predict([dx, 0]).unwrap();
        f.update(&Reading::contacts(vec![Some(false)])).unwrap();
        x += dx;
        visits[x as usize] += 1;
    }
    assert!(!f.log_mode);
    let terms: Vec<f64> = visits
        .iter()
        .map(|&n| n as f64 * 0.1f64.ln() + (steps - n) as f64 * 0.95f64.ln())
        .collect();
    let evidence = haptic_core::logspace::log_sum_exp(&terms) - 2.0 * 6f64.ln();
    assert!(
        close(f.log_evidence(), evidence, 1e-10),
        "{} vs {evidence}",
        f.log_evidence()
    );
}

/// A commanded press in log mode: the two start cells of a corridor realise different
/// displacements, and each class keeps exactly its share of the evidence.
#[test]
fn a_commanded_split_in_log_mode_keeps_each_share() {
    let g = corridor(2);
    let (pd, pf) = (1.6840942122573299e-12, 3.9475811236998625e-177);
    let sensor = ContactSensor::new(0, pd, pf).unwrap();
    let objects = [mass(g, vec![0.0, 1.0]), mass(g, vec![1.0, 0.0])];
    let mut f = Exact::new(&GridMarginal::uniform(g), &objects, sensor).unwrap();
    f.update(&Reading::contacts(vec![Some(true), None]))
        .unwrap();
    f.update(&Reading::contacts(vec![Some(true), Some(true)]))
        .unwrap();
    assert!(f.log_mode);
    let ratio = pf / pd;
    let parent = f.log_evidence();
    // Pressed left: start 0 (at cell 0) stays, start 1 moves one cell.
    let Split::Many { moves, class } = f.split_by(|c| [-(c.0[0] as i64), 0]) else {
        panic!("a split");
    };
    assert_eq!(moves, vec![[0, 0], [-1, 0]]);
    let shares = [ratio / (1.0 + ratio), 1.0 / (1.0 + ratio)];
    for (k, &e) in moves.iter().enumerate() {
        let mut child = f.clone();
        child
            .predict_where(e, Some(|a: usize| class[a] == k as u32))
            .unwrap();
        assert!(child.log_mode);
        let expected = parent + shares[k].ln();
        assert!(close(child.log_evidence(), expected, 1e-12), "class {k}");
        assert_eq!(child.agent_mass(), vec![1.0, 0.0], "class {k}");
    }
    // A class with no mass is refused, the filter unchanged.
    let before = f.log_evidence();
    assert!(f.predict_where([0, 0], Some(|_: usize| false)).is_err());
    assert_eq!(f.log_evidence(), before);
}

/// A start cell whose `v pi_a` underflows (a prior mass of `1e-300` weighed by `e^-100`) while
/// its posterior is the whole mass: it stays live, and the readings and the move after it
/// form its weight in log space instead of losing it (a contact reading would otherwise see
/// zero evidence).
#[test]
fn a_start_cell_whose_v_pi_underflows_stays_live_through_readings_and_moves() {
    let g = corridor(3);
    let agent = mass(g, vec![1e-300, 0.0, 1.0]);
    let sensor = ContactSensor::new(0, 0.9, 0.1).unwrap();
    let mut f = Exact::new(&agent, &[GridMarginal::uniform(g)], sensor).unwrap();
    f.update_agent(&|c: &Cell<2>| match c.x() {
        0 => -100.0,
        1 => 0.0,
        _ => -f64::MAX,
    })
    .unwrap();
    assert!(f.v[0] > 0.0 && f.live[0] > 0.0 && f.v[0] * f.agent_prior[0] == 0.0);
    assert_eq!(f.agent_mass(), vec![1.0, 0.0, 0.0]);
    f.update(&Reading::contacts(vec![Some(false)])).unwrap();
    assert_eq!(f.agent_mass(), vec![1.0, 0.0, 0.0]);
    // No contact at cell 0: `(1 - 0.9) / 3` there, `(1 - 0.1) / 3` at each other cell.
    let p_none: f64 = (0.1 + 2.0 * 0.9) / 3.0;
    let evidence = (1e-300f64 / (1.0 + 1e-300)).ln() - 100.0 + p_none.ln();
    assert!(
        close(f.log_evidence(), evidence, 1e-13),
        "{} vs {evidence}",
        f.log_evidence()
    );
    let corr = Correlator::new(g);
    let o = f
        .object_masses(Correlation::Direct, &corr, None)
        .swap_remove(0);
    let expected = [0.1 / 3.0 / p_none, 0.9 / 3.0 / p_none, 0.9 / 3.0 / p_none];
    for (p, e) in o.iter().zip(expected) {
        assert!(close(*p, e, 1e-12), "{o:?}");
    }
    f.predict([1, 0]).unwrap();
    assert_eq!(f.agent_mass(), vec![0.0, 1.0, 0.0]);
    let mut walls = WallReadings::NONE;
    walls.set(haptic_core::Wall::X_MAX, Some(false));
    f.update(&Reading {
        contacts: vec![None],
        walls,
    })
    .unwrap();
    assert_eq!(f.agent_mass(), vec![0.0, 1.0, 0.0]);
    assert!(f.log_evidence().is_finite());
}
