//! One conformance suite, written once and run over every backend: histogram, point-mass,
//! particle, and the MLMF with no objects. It first checks it has enough cases.

use haptic::core::{GridFrame, Point2};
use haptic::mlmf::MeasurementMemoryFilter;
use haptic::particle::{ParticleConfig, ParticleFilter};
use haptic::pmf::{PmfConfig, PointMassFilter};
use haptic::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What the suite needs of a backend, over world points of a unit [`GridFrame`] (cell `(x, y)`
/// is `[x, x + 1) x [y, y + 1)`).
trait Case {
    fn name(&self) -> String;
    fn marginal(&self) -> GridMarginal;
    fn log_evidence(&self) -> f64;
    /// A measurement update with a log-likelihood over world points.
    fn update(&mut self, f: &(dyn Fn(&Point2) -> f64 + Sync)) -> Result<(), Error>;
    /// The move that changes nothing.
    fn identity_move(&mut self) -> Result<(), Error>;
}

struct Hist(HistogramFilter);
struct Pmf(PointMassFilter);
struct Particles(ParticleFilter<ChaCha8Rng>);
struct Mlmf(MeasurementMemoryFilter);

fn centre(c: &Cell) -> Point2 {
    Point2::new(c.x as f64 + 0.5, c.y as f64 + 0.5)
}

impl Case for Hist {
    fn name(&self) -> String {
        format!("histogram {}", self.0.grid())
    }
    fn marginal(&self) -> GridMarginal {
        self.0.marginal()
    }
    fn log_evidence(&self) -> f64 {
        self.0.log_evidence()
    }
    fn update(&mut self, f: &(dyn Fn(&Point2) -> f64 + Sync)) -> Result<(), Error> {
        self.0.update_log_likelihood(&|c: &Cell| f(&centre(c)))
    }
    fn identity_move(&mut self) -> Result<(), Error> {
        self.0.predict(&GridMove::shift(0, 0))
    }
}

impl Case for Pmf {
    fn name(&self) -> String {
        format!("pmf {}", self.0.frame().grid())
    }
    fn marginal(&self) -> GridMarginal {
        self.0.marginal()
    }
    fn log_evidence(&self) -> f64 {
        self.0.log_evidence()
    }
    fn update(&mut self, f: &(dyn Fn(&Point2) -> f64 + Sync)) -> Result<(), Error> {
        self.0.update_log_likelihood(&|p: &Point2| f(p))
    }
    fn identity_move(&mut self) -> Result<(), Error> {
        self.0.predict(&Point2::new(0.0, 0.0))
    }
}

impl Case for Particles {
    fn name(&self) -> String {
        format!(
            "particle {} x{}",
            self.0.frame().grid(),
            self.0.particles().len()
        )
    }
    fn marginal(&self) -> GridMarginal {
        self.0.marginal()
    }
    fn log_evidence(&self) -> f64 {
        self.0.log_evidence()
    }
    fn update(&mut self, f: &(dyn Fn(&Point2) -> f64 + Sync)) -> Result<(), Error> {
        self.0.update_log_likelihood(&|p: &Point2| f(p))
    }
    fn identity_move(&mut self) -> Result<(), Error> {
        self.0.predict(&Point2::new(0.0, 0.0))
    }
}

impl Case for Mlmf {
    fn name(&self) -> String {
        format!("mlmf {} (no objects)", self.0.grid())
    }
    fn marginal(&self) -> GridMarginal {
        self.0.marginal()
    }
    fn log_evidence(&self) -> f64 {
        self.0.log_evidence()
    }
    fn update(&mut self, f: &(dyn Fn(&Point2) -> f64 + Sync)) -> Result<(), Error> {
        self.0
            .update_agent_log_likelihood(&|c: &Cell| f(&centre(c)))
    }
    fn identity_move(&mut self) -> Result<(), Error> {
        self.0.predict(&GridMove::shift(0, 0))
    }
}

fn priors() -> Vec<GridMarginal> {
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

fn cases() -> Vec<Box<dyn Case>> {
    let mut out: Vec<Box<dyn Case>> = Vec::new();
    for (k, prior) in priors().into_iter().enumerate() {
        let frame = GridFrame::unit(prior.grid());
        let sensor = ContactSensor::new(0, 0.9, 0.1).unwrap();
        out.push(Box::new(Hist(
            HistogramFilter::new(prior.clone(), sensor).unwrap(),
        )));
        let config = PmfConfig {
            sigma0: 0.0,
            k: 0.3,
            ..PmfConfig::default()
        };
        out.push(Box::new(Pmf(PointMassFilter::new(
            frame,
            prior.clone(),
            config,
        )
        .unwrap())));
        let config = ParticleConfig {
            particles: 4000,
            ..ParticleConfig::default()
        };
        let rng = ChaCha8Rng::seed_from_u64(k as u64);
        out.push(Box::new(Particles(
            ParticleFilter::from_prior(frame, &prior, config, rng).unwrap(),
        )));
        out.push(Box::new(Mlmf(
            MeasurementMemoryFilter::new(prior, vec![], sensor).unwrap(),
        )));
    }
    out
}

fn assert_normalised(c: &dyn Case) {
    let m = c.marginal();
    let total: f64 = m.mass().iter().sum();
    assert!(
        (total - 1.0).abs() < 1e-12,
        "{}: mass sums to {total}",
        c.name()
    );
    assert!(
        m.mass().iter().all(|&p| (0.0..=1.0 + 1e-12).contains(&p)),
        "{}",
        c.name()
    );
}

/// An informative reading: "near the left wall", 80% reliable.
fn left_ish(p: &Point2) -> f64 {
    if p.x < 3.0 { 0.8f64.ln() } else { 0.2f64.ln() }
}

#[test]
fn the_suite_has_enough_cases_of_every_backend() {
    let cs = cases();
    assert!(cs.len() >= 3, "only {} cases", cs.len());
    for kind in ["histogram", "pmf", "particle", "mlmf"] {
        assert!(
            cs.iter().filter(|c| c.name().starts_with(kind)).count() >= 3,
            "{kind}"
        );
    }
}

#[test]
fn mass_sums_to_one() {
    for mut c in cases() {
        assert_normalised(c.as_ref());
        c.update(&left_ish).unwrap();
        assert_normalised(c.as_ref());
    }
}

#[test]
fn uniform_likelihood_changes_nothing() {
    for mut c in cases() {
        c.update(&left_ish).unwrap();
        let (before, ev) = (c.marginal(), c.log_evidence());
        c.update(&|_: &Point2| -1.7).unwrap();
        let d = c.marginal().max_abs_diff(&before).unwrap();
        assert!(
            d < 1e-12,
            "{}: uniform likelihood moved the belief by {d}",
            c.name()
        );
        let dev = c.log_evidence() - (ev - 1.7);
        assert!(dev.abs() < 1e-9, "{}: evidence off by {dev}", c.name());
    }
}

#[test]
fn identity_move_changes_nothing() {
    for mut c in cases() {
        c.update(&left_ish).unwrap();
        let (before, ev) = (c.marginal(), c.log_evidence());
        c.identity_move().unwrap();
        assert_eq!(c.marginal(), before, "{}", c.name());
        assert_eq!(c.log_evidence(), ev, "{}", c.name());
    }
}

#[test]
fn contradictory_evidence_errors_and_leaves_the_belief_unchanged() {
    for mut c in cases() {
        c.update(&left_ish).unwrap();
        let (before, ev) = (c.marginal(), c.log_evidence());
        let impossible = c.update(&|_: &Point2| f64::NEG_INFINITY);
        assert!(
            matches!(impossible, Err(Error::ZeroEvidence { .. })),
            "{}: {impossible:?}",
            c.name()
        );
        let nan = c.update(&|p: &Point2| if p.x > 2.0 { f64::NAN } else { 0.0 });
        assert!(
            matches!(nan, Err(Error::InvalidLikelihood { .. })),
            "{}: {nan:?}",
            c.name()
        );
        assert_eq!(c.marginal(), before, "{}", c.name());
        assert_eq!(c.log_evidence(), ev, "{}", c.name());
        // Still usable afterwards.
        c.update(&left_ish).unwrap();
        assert_normalised(c.as_ref());
    }
}
