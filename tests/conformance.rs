//! One conformance suite, written once as generic functions over the core traits and run over
//! every backend in 2D and 3D: histogram, joint histogram, point-mass, particle (points and
//! SE(2) poses) and the MLMF. No backend needs an adapter: each property is a function of
//! `F: BayesFilter<D>` whose state has a world [`Position`]; each case is a filter and the
//! control that leaves it where it is. The suite first checks it has enough cases.

use haptic::core::{GridFrame, Point, Position, Vector};
use haptic::mlmf::MeasurementMemoryFilter;
use haptic::particle::{ParticleConfig, ParticleFilter, ParticleState};
use haptic::pmf::{PmfConfig, PointMassFilter};
use haptic::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A property checked on one filter. `stay` is the control that moves nothing.
trait Property {
    fn check<const D: usize, F>(&mut self, name: &str, filter: F, stay: &F::Control)
    where
        F: BayesFilter<D> + Clone,
        F::State: Position<D>;
}

fn priors_2d() -> Vec<GridMarginal<2>> {
    let g1 = Grid2::new(7, 5).unwrap();
    let g2 = Grid2::new(12, 1).unwrap();
    let g3 = Grid2::new(6, 6).unwrap();
    let w: Vec<f64> = (0..36).map(|i| ((i * 7) % 5) as f64 + 0.5).collect();
    vec![
        GridMarginal::uniform(g1),
        GridMarginal::uniform_box(g2, Cell::new(2, 0), Cell::new(9, 0)).unwrap(),
        GridMarginal::from_weights(g3, w).unwrap(),
    ]
}

fn priors_3d() -> Vec<GridMarginal<3>> {
    let g1 = Grid3::new(5, 4, 3).unwrap();
    let g2 = Grid3::new(6, 1, 2).unwrap();
    let g3 = Grid3::new(4, 4, 4).unwrap();
    let w: Vec<f64> = (0..64).map(|i| ((i * 7) % 5) as f64 + 0.5).collect();
    vec![
        GridMarginal::uniform(g1),
        GridMarginal::uniform_box(g2, Cell::at([1, 0, 0]), Cell::at([4, 0, 1])).unwrap(),
        GridMarginal::from_weights(g3, w).unwrap(),
    ]
}

fn sensor() -> ContactSensor {
    ContactSensor::new(0, 0.9, 0.1).unwrap()
}

fn pmf_config() -> PmfConfig {
    PmfConfig {
        sigma0: 0.0,
        k: 0.3,
        ..PmfConfig::default()
    }
}

fn particle_config<const D: usize>() -> ParticleConfig<D> {
    ParticleConfig {
        particles: 4000,
        ..ParticleConfig::default()
    }
}

/// Runs `p` over every grid backend and the point particle filter on one prior.
fn grid_and_point_backends<const D: usize>(p: &mut impl Property, prior: GridMarginal<D>, seed: u64)
where
    Point<D>: ParticleState<D, Motion = Vector<D>>,
{
    let grid = prior.grid();
    let frame = GridFrame::unit(grid);
    let stay = GridMove::stay();
    p.check(
        &format!("histogram {grid}"),
        HistogramFilter::new(prior.clone(), sensor()).unwrap(),
        &stay,
    );
    let objects = vec![GridMarginal::uniform(grid)];
    p.check(
        &format!("joint {grid} (one object)"),
        JointHistogram::new(prior.clone(), objects.clone(), sensor()).unwrap(),
        &stay,
    );
    p.check(
        &format!("mlmf {grid} (one object)"),
        MeasurementMemoryFilter::new(prior.clone(), objects, sensor()).unwrap(),
        &stay,
    );
    p.check(
        &format!("pmf {grid}"),
        PointMassFilter::new(frame, prior.clone(), pmf_config()).unwrap(),
        &Vector::<D>::zeros(),
    );
    let rng = ChaCha8Rng::seed_from_u64(seed);
    p.check(
        &format!("particle {grid} (points)"),
        ParticleFilter::<Point<D>, _, D>::from_prior(frame, prior.clone(), particle_config(), rng)
            .unwrap(),
        &Vector::<D>::zeros(),
    );
}

/// Runs `p` over every backend, in 2D and 3D, and over SE(2) poses.
fn for_every_backend(p: &mut impl Property) {
    for (k, prior) in priors_2d().into_iter().enumerate() {
        grid_and_point_backends(p, prior.clone(), k as u64);
        // SE(2) poses: positions drawn from the prior, headings spread over the circle.
        let frame = GridFrame::unit(prior.grid());
        let mut rng = ChaCha8Rng::seed_from_u64(100 + k as u64);
        let points = ParticleFilter::from_prior(frame, prior.clone(), particle_config(), &mut rng)
            .unwrap()
            .particles()
            .to_vec();
        let poses: Vec<Isometry2> = points
            .iter()
            .enumerate()
            .map(|(i, q)| Isometry2::new(q.coords, (i as f64 * 2.399).sin() * 3.1))
            .collect();
        p.check(
            &format!("particle {} (SE(2) poses)", prior.grid()),
            ParticleFilter::from_particles(frame, poses, particle_config(), rng).unwrap(),
            &Isometry2::identity(),
        );
    }
    for (k, prior) in priors_3d().into_iter().enumerate() {
        grid_and_point_backends(p, prior, 10 + k as u64);
    }
}

/// The likelihood of a world point as a likelihood over any backend's state.
fn at<const D: usize, S: Position<D>>(
    f: impl Fn(&Point<D>) -> f64 + Sync,
) -> impl Fn(&S) -> f64 + Sync {
    move |s: &S| f(&s.position())
}

/// An informative reading: "near the x_min wall", 80% reliable.
fn left_ish<const D: usize>(p: &Point<D>) -> f64 {
    if p[0] < 3.0 { 0.8f64.ln() } else { 0.2f64.ln() }
}

/// Applies the informative reading and returns the belief's marginal and evidence after it.
fn inform<const D: usize, F>(f: &mut F) -> (GridMarginal<D>, f64)
where
    F: BayesFilter<D>,
    F::State: Position<D>,
{
    f.update_log_likelihood(&at::<D, F::State>(left_ish))
        .unwrap();
    (f.marginal(), f.log_evidence())
}

fn assert_normalised<const D: usize>(name: &str, m: &GridMarginal<D>) {
    let total: f64 = m.mass().iter().sum();
    assert!((total - 1.0).abs() < 1e-12, "{name}: mass sums to {total}");
    assert!(
        m.mass().iter().all(|&p| (0.0..=1.0 + 1e-12).contains(&p)),
        "{name}"
    );
}

/// Counts the cases by kind and dimension.
#[derive(Default)]
struct Census(Vec<(String, usize)>);

impl Property for Census {
    fn check<const D: usize, F>(&mut self, name: &str, _: F, _: &F::Control)
    where
        F: BayesFilter<D> + Clone,
        F::State: Position<D>,
    {
        self.0.push((name.to_string(), D));
    }
}

#[test]
fn the_suite_has_enough_cases_of_every_backend_in_both_dimensions() {
    let mut census = Census::default();
    for_every_backend(&mut census);
    assert!(census.0.len() >= 30, "only {} cases", census.0.len());
    for kind in ["histogram", "joint", "mlmf", "pmf", "particle"] {
        for d in [2, 3] {
            let n = census
                .0
                .iter()
                .filter(|(name, dim)| name.starts_with(kind) && *dim == d)
                .count();
            assert!(n >= 3, "{kind} in {d}D: {n} cases");
        }
    }
    assert!(census.0.iter().filter(|(n, _)| n.contains("SE(2)")).count() >= 3);
}

struct MassSumsToOne(usize);

impl Property for MassSumsToOne {
    fn check<const D: usize, F>(&mut self, name: &str, mut f: F, _: &F::Control)
    where
        F: BayesFilter<D> + Clone,
        F::State: Position<D>,
    {
        assert_normalised(name, &f.marginal());
        f.update_log_likelihood(&at::<D, F::State>(left_ish))
            .unwrap();
        assert_normalised(name, &f.marginal());
        assert!(f.entropy() >= 0.0 && f.entropy().is_finite(), "{name}");
        assert!(f.log_evidence() < 0.0, "{name}");
        self.0 += 1;
    }
}

#[test]
fn mass_sums_to_one() {
    let mut p = MassSumsToOne(0);
    for_every_backend(&mut p);
    assert!(p.0 >= 30);
}

struct UniformLikelihoodChangesNothing(usize);

impl Property for UniformLikelihoodChangesNothing {
    fn check<const D: usize, F>(&mut self, name: &str, mut f: F, _: &F::Control)
    where
        F: BayesFilter<D> + Clone,
        F::State: Position<D>,
    {
        let (before, ev) = inform(&mut f);
        f.update_log_likelihood(&|_: &F::State| -1.7).unwrap();
        let d = f.marginal().max_abs_diff(&before).unwrap();
        assert!(
            d < 1e-12,
            "{name}: uniform likelihood moved the belief by {d}"
        );
        let dev = f.log_evidence() - (ev - 1.7);
        assert!(dev.abs() < 1e-9, "{name}: evidence off by {dev}");
        self.0 += 1;
    }
}

#[test]
fn uniform_likelihood_changes_nothing() {
    let mut p = UniformLikelihoodChangesNothing(0);
    for_every_backend(&mut p);
    assert!(p.0 >= 30);
}

struct IdentityMoveChangesNothing(usize);

impl Property for IdentityMoveChangesNothing {
    fn check<const D: usize, F>(&mut self, name: &str, mut f: F, stay: &F::Control)
    where
        F: BayesFilter<D> + Clone,
        F::State: Position<D>,
    {
        let (before, ev) = inform(&mut f);
        f.predict(stay).unwrap();
        assert_eq!(f.marginal(), before, "{name}");
        assert_eq!(f.log_evidence(), ev, "{name}");
        self.0 += 1;
    }
}

#[test]
fn identity_move_changes_nothing() {
    let mut p = IdentityMoveChangesNothing(0);
    for_every_backend(&mut p);
    assert!(p.0 >= 30);
}

struct ContradictionIsAnErrorAndChangesNothing(usize);

impl Property for ContradictionIsAnErrorAndChangesNothing {
    fn check<const D: usize, F>(&mut self, name: &str, mut f: F, _: &F::Control)
    where
        F: BayesFilter<D> + Clone,
        F::State: Position<D>,
    {
        let (before, ev) = inform(&mut f);
        let impossible = f.update_log_likelihood(&|_: &F::State| f64::NEG_INFINITY);
        assert!(
            matches!(impossible, Err(Error::ZeroEvidence { .. })),
            "{name}: {impossible:?}"
        );
        let nan =
            f.update_log_likelihood(&at::<D, F::State>(
                |p: &Point<D>| {
                    if p[0] > 2.0 { f64::NAN } else { 0.0 }
                },
            ));
        assert!(
            matches!(nan, Err(Error::InvalidLikelihood { .. })),
            "{name}: {nan:?}"
        );
        let inf = f.update_log_likelihood(&|_: &F::State| f64::INFINITY);
        assert!(
            matches!(inf, Err(Error::InvalidLikelihood { .. })),
            "{name}: {inf:?}"
        );
        assert_eq!(f.marginal(), before, "{name}");
        assert_eq!(f.log_evidence(), ev, "{name}");
        // Still usable afterwards.
        f.update_log_likelihood(&at::<D, F::State>(left_ish))
            .unwrap();
        assert_normalised(name, &f.marginal());
        self.0 += 1;
    }
}

#[test]
fn contradictory_evidence_errors_and_leaves_the_belief_unchanged() {
    let mut p = ContradictionIsAnErrorAndChangesNothing(0);
    for_every_backend(&mut p);
    assert!(p.0 >= 30);
}

/// The exact grid backends agree with each other cell for cell: the same world-point
/// likelihoods, fed through the one trait method, give the same marginal and evidence on every
/// grid (the point-mass filter on unit cells evaluates them at the cell centres, as the grid
/// backends' cell positions do).
#[derive(Default)]
struct ExactBackendsAgree {
    /// The first exact case of each grid: its name, dimensions, masses and evidence.
    reference: Vec<(String, Vec<usize>, Vec<f64>, f64)>,
    compared: usize,
}

impl Property for ExactBackendsAgree {
    fn check<const D: usize, F>(&mut self, name: &str, mut f: F, _: &F::Control)
    where
        F: BayesFilter<D> + Clone,
        F::State: Position<D>,
    {
        if name.starts_with("particle") {
            return;
        }
        let far = |p: &Point<D>| -0.3 * p.coords.norm();
        f.update_log_likelihood(&at::<D, F::State>(left_ish))
            .unwrap();
        f.update_log_likelihood(&at::<D, F::State>(far)).unwrap();
        let m = f.marginal();
        let dims = m.grid().dims().to_vec();
        match self.reference.iter().find(|r| r.1 == dims) {
            Some((first, _, mass, ev)) => {
                let d = mass
                    .iter()
                    .zip(m.mass())
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(d < 1e-12, "{name} differs from {first} by {d}");
                assert!((ev - f.log_evidence()).abs() < 1e-9, "{name} vs {first}");
                self.compared += 1;
            }
            None => {
                self.reference
                    .push((name.to_string(), dims, m.mass().to_vec(), f.log_evidence()))
            }
        }
    }
}

#[test]
fn exact_backends_agree_through_the_traits() {
    let mut p = ExactBackendsAgree::default();
    for_every_backend(&mut p);
    // Six grids, each with histogram, joint, MLMF and point-mass cases: 3 comparisons each.
    assert_eq!(p.reference.len(), 6);
    assert_eq!(p.compared, 18);
}

/// A likelihood over world points.
type WorldLikelihood<'a, const D: usize> = &'a (dyn Fn(&Point<D>) -> f64 + Sync);

/// Localises with any filter: a run of controls, each followed by a likelihood over world
/// points. Written once against the traits; every backend runs it unchanged.
fn localise<const D: usize, F>(
    filter: &mut F,
    steps: &[(&F::Control, WorldLikelihood<'_, D>)],
) -> haptic::core::Result<Point<D>>
where
    F: BayesFilter<D>,
    F::State: Position<D>,
{
    for (control, likelihood) in steps {
        filter.predict(control)?;
        filter.update_log_likelihood(&|s: &F::State| likelihood(&s.position()))?;
    }
    Ok(filter.map_estimate().position())
}

/// A noisy range-like reading around a true point: Gaussian in the distance, sigma 0.8.
struct Localises(usize);

impl Property for Localises {
    fn check<const D: usize, F>(&mut self, name: &str, mut f: F, stay: &F::Control)
    where
        F: BayesFilter<D> + Clone,
        F::State: Position<D>,
    {
        let (lo, hi) = GridFrame::unit(f.marginal().grid()).bounds();
        // The truth: a cell centre two thirds of the way across the room.
        let truth =
            Point::<D>::from((lo.coords * 1.0 + hi.coords * 2.0) / 3.0).map(|v| v.floor() + 0.5);
        let near = move |p: &Point<D>| -0.5 * ((p - truth).norm() / 0.8).powi(2);
        let steps = [(stay, &near as WorldLikelihood<'_, D>)];
        let map = localise(&mut f, &steps).unwrap();
        let err = (map - truth).norm();
        // Grid backends land on the cell itself, particles within a cell of it.
        assert!(
            err <= 1.0,
            "{name}: MAP {map} is {err} from the truth {truth}"
        );
        self.0 += 1;
    }
}

#[test]
fn a_generic_localisation_runs_unchanged_over_every_backend() {
    let mut p = Localises(0);
    for_every_backend(&mut p);
    assert!(p.0 >= 30);
}
