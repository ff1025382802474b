//! The `scenario_parse` target: arbitrary bytes as a scenario document.

use haptic_core::scenario::{AnyScenario, Dim, FormatDim, Scenario, ScenarioFile};
use haptic_core::{GridMarginal, NoiseKernel};

use super::{check_mass, prior_cells};

/// Scenario documents describing more cells than this (grid cells times one plus the number of
/// objects) are skipped by [`scenario_parse`]: the priors they describe are allocated in full,
/// as the format intends, and would only measure the allocator.
const PARSE_CELL_LIMIT: usize = 1 << 22;

/// Parses `data` (lossily decoded as UTF-8) as a scenario of either dimension and checks what
/// comes out: the dimension-specific readers agree with [`AnyScenario::from_json`], errors
/// render, and a parsed scenario has normalised priors, one contact entry per object per
/// step, valid noise kernels, and reads back from its own JSON unchanged (priors to 1e-12).
pub fn scenario_parse(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    if let Ok(file) = ScenarioFile::from_json(&text)
        && prior_cells(&file) > PARSE_CELL_LIMIT
    {
        return;
    }
    let any = AnyScenario::from_json(&text);
    let two = Scenario::<2>::from_json(&text);
    let three = Scenario::<3>::from_json(&text);
    match &any {
        Ok(AnyScenario::Two(s)) => {
            assert_eq!(two.as_ref().ok(), Some(s), "Scenario<2> disagrees");
            assert!(three.is_err(), "a 2D scenario read as 3D");
            check_scenario(s);
        }
        Ok(AnyScenario::Three(s)) => {
            assert_eq!(three.as_ref().ok(), Some(s), "Scenario<3> disagrees");
            assert!(two.is_err(), "a 3D scenario read as 2D");
            check_scenario(s);
        }
        Err(e) => {
            assert!(!e.to_string().is_empty(), "an empty error message");
            assert!(
                two.is_err() && three.is_err(),
                "only AnyScenario refused it"
            );
        }
    }
    if let Ok(any) = any {
        let back = AnyScenario::from_json(&any.to_json()).expect("a scenario's own JSON reads");
        assert_eq!(back.dimension(), any.dimension());
        assert_eq!(back.num_objects(), any.num_objects());
    }
}

/// The invariants of a validated scenario, and its round trip.
fn check_scenario<const D: usize>(s: &Scenario<D>)
where
    Dim<D>: FormatDim<D>,
{
    let grid = s.grid();
    assert_eq!(s.agent_prior().grid(), grid);
    assert_eq!(s.agent_prior().mass().len(), grid.len());
    check_mass(s.agent_prior().mass(), "agent prior");
    assert_eq!(s.object_priors().len(), s.num_objects());
    for p in s.object_priors() {
        assert_eq!(p.grid(), grid);
        check_mass(p.mass(), "object prior");
        assert!(p.entropy().is_finite());
        assert!(grid.contains(p.map_cell()));
    }
    let sensor = s.sensor();
    assert!((0.0..=1.0).contains(&sensor.p_detect()));
    assert!((0.0..=1.0).contains(&sensor.p_false()));
    for st in s.steps() {
        assert_eq!(st.reading.contacts.len(), s.num_objects());
        if let Some(k) = &st.motion.noise {
            let w = k.weights();
            assert!(w.iter().all(|v| (0.0..=1.0).contains(v)));
            let sum: f64 = w.iter().sum();
            assert!((sum - 1.0).abs() <= NoiseKernel::<D>::SUM_TOLERANCE);
        }
    }
    let _ = s.is_deterministic();
    let json = s.to_json();
    let back = Scenario::<D>::from_json(&json)
        .unwrap_or_else(|e| panic!("the scenario's own JSON does not read: {e}\n{json}"));
    assert_eq!(back.grid(), grid);
    assert_eq!(back.sensor(), sensor);
    assert_eq!(back.steps(), s.steps());
    assert_eq!(back.num_objects(), s.num_objects());
    let close = |a: &GridMarginal<D>, b: &GridMarginal<D>| {
        let d = a.max_abs_diff(b).expect("same grid");
        assert!(d <= 1e-12, "a prior changed by {d} in the round trip");
    };
    close(back.agent_prior(), s.agent_prior());
    for (a, b) in back.object_priors().iter().zip(s.object_priors()) {
        close(a, b);
    }
}
