use super::*;
use crate::grid::Cell;
use crate::traits::{BayesFilter, Belief};
use crate::{EvidenceSource, LogLikelihood, motion};

/// An agent-only histogram filter written for these tests, in any dimension.
struct Hist<const D: usize> {
    grid: Grid<D>,
    mass: Vec<f64>,
    sensor: ContactSensor,
    log_evidence: f64,
}

impl<const D: usize> Hist<D> {
    fn new(prior: &GridMarginal<D>, sensor: ContactSensor) -> Self {
        Hist {
            grid: prior.grid(),
            mass: prior.mass().to_vec(),
            sensor,
            log_evidence: 0.0,
        }
    }

    fn renormalise(&mut self, q: Vec<f64>, during: EvidenceSource) -> Result<()> {
        let z: f64 = q.iter().sum();
        if z <= 0.0 {
            return Err(Error::ZeroEvidence { during });
        }
        self.mass = q.into_iter().map(|m| m / z).collect();
        self.log_evidence += z.ln();
        Ok(())
    }
}

impl<const D: usize> Belief<D> for Hist<D> {
    type State = Cell<D>;
    fn map_estimate(&self) -> Cell<D> {
        self.marginal().map_cell()
    }
    fn entropy(&self) -> f64 {
        self.marginal().entropy()
    }
    fn log_evidence(&self) -> f64 {
        self.log_evidence
    }
    fn marginal(&self) -> GridMarginal<D> {
        GridMarginal::from_weights(self.grid, self.mass.clone()).unwrap()
    }
}

impl<const D: usize> BayesFilter<D> for Hist<D> {
    type Control = GridMove<D>;
    type Measurement = Reading<D>;
    fn predict(&mut self, mv: &GridMove<D>) -> Result<()> {
        let mut dst = vec![0.0; self.grid.len()];
        let mut tmp = vec![0.0; self.grid.len()];
        motion::apply_move(self.grid, mv, &self.mass, &mut dst, &mut tmp)?;
        self.renormalise(dst, EvidenceSource::Motion)
    }
    fn update(&mut self, r: &Reading<D>) -> Result<()> {
        r.ensure_objects(0)?;
        let (grid, sensor) = (self.grid, self.sensor);
        self.update_log_likelihood(&|c: &Cell<D>| sensor.wall_likelihood(grid, &r.walls, *c).ln())
    }
    fn update_log_likelihood<L>(&mut self, likelihood: &L) -> Result<()>
    where
        L: LogLikelihood<Cell<D>> + Sync + ?Sized,
    {
        let q = self
            .grid
            .cells()
            .zip(&self.mass)
            .map(|(c, m)| m * likelihood.log_likelihood(&c).exp())
            .collect();
        self.renormalise(q, EvidenceSource::Measurement)
    }
}

impl<const D: usize> ScenarioStep<D> for Hist<D> {
    fn apply_step(&mut self, step: &Step<D>, _sensor: ContactSensor) -> Result<()> {
        self.predict(&step.motion)?;
        self.update(&step.reading)
    }
}

impl<const D: usize> SlamBelief<D> for Hist<D> {
    fn num_objects(&self) -> usize {
        0
    }
    fn object_marginal(&self, index: usize) -> Result<GridMarginal<D>> {
        Err(Error::NoSuchObject { index, count: 0 })
    }
}

const CORRIDOR_3D: &str = r#"{
  "grid": {"width": 3, "height": 2, "depth": 2},
  "agent_prior": "uniform",
  "sensor": {"radius": 0, "p_detect": 1, "p_false": 0},
  "steps": [
    {"move": [1, 0, 0]},
    {"move": [0, 0, 1], "walls": [null, null, true, null, null, null]},
    {"move": [0, 0, 0], "walls": [null, true, null, null, null, null]}
  ]
}"#;

#[test]
fn replays_print_marginals_as_z_y_x() {
    let s = Scenario::<3>::from_json(CORRIDOR_3D).unwrap();
    let mut f = Hist::new(s.agent_prior(), s.sensor());
    let out = s.replay(&mut f, true).unwrap();
    // Moving +x keeps x >= 1 (2/3 of the mass), +z keeps z = 0 (1/2), y_min keeps y = 0
    // (1/2), x_max keeps x = 2 (1/2): the agent ends at (2, 0, 1).
    let mut want = vec![vec![vec![0.0; 3]; 2]; 2];
    want[1][0][2] = 1.0;
    assert_eq!(out.last.agent, want);
    assert!(out.last.objects.is_empty());
    let ln = (2.0f64 / 3.0 * 0.5 * 0.5 * 0.5).ln();
    assert!((out.last.log_evidence - ln).abs() < 1e-15);
    let steps = out.steps.as_ref().unwrap();
    assert_eq!(steps.len(), 3);
    assert_eq!(steps.last(), Some(&out.last));
    // After the first step: x in {1, 2}, uniform over y and z.
    let row = vec![0.0, 0.125, 0.125];
    assert_eq!(steps[0].agent, vec![vec![row.clone(); 2]; 2]);
    let json: Value = serde_json::to_value(&out).unwrap();
    assert_eq!(json["agent"][1][0][2], 1.0);
    assert_eq!(json["steps"].as_array().unwrap().len(), 3);
    let back: ReplayOutput<3> = serde_json::from_value(json).unwrap();
    assert_eq!(back, out);
    assert_eq!(Snapshot::of(&f).unwrap(), out.last);
}

#[test]
fn replay_errors_name_the_step_and_keep_the_filter() {
    let mut v: Value = serde_json::from_str(CORRIDOR_3D).unwrap();
    v["steps"][2]["walls"] = serde_json::json!([true, null, null, null, null, null]);
    let s = Scenario::<3>::from_json(&v.to_string()).unwrap();
    let mut f = Hist::new(s.agent_prior(), s.sensor());
    let mut seen = Vec::new();
    let err = s
        .run(&mut f, |k, f| {
            seen.push((k, f.log_evidence()));
            Ok(())
        })
        .unwrap_err();
    assert!(
        matches!(&err, Error::AtStep { step: 2, error } if matches!(**error, Error::ZeroEvidence { .. })),
        "{err}"
    );
    assert!(err.to_string().starts_with("steps[2]: "), "{err}");
    assert_eq!(seen.len(), 2);
    assert_eq!(f.log_evidence(), seen[1].1);
    assert_eq!(f.mass.iter().filter(|&&m| m > 0.0).count(), 2);
    // The same errors from replay, and from a step function of replay_with.
    let mut g = Hist::new(s.agent_prior(), s.sensor());
    assert_eq!(s.replay(&mut g, false).unwrap_err(), err);
    let mut g = Hist::new(s.agent_prior(), s.sensor());
    let err = s
        .replay_with(&mut g, true, |_, st| {
            if st.motion.delta == [0, 0, 1] {
                Err(Error::InvalidParameter {
                    name: "move",
                    reason: "refused".into(),
                })
            } else {
                Ok(())
            }
        })
        .unwrap_err();
    assert!(matches!(err, Error::AtStep { step: 1, .. }), "{err}");
}

#[test]
fn replay_in_2d_prints_rows() {
    let s = Scenario::<2>::from_json(
        r#"{"grid": {"width": 3, "height": 2}, "agent_prior": {"box": [0, 0, 2, 0]},
            "sensor": {"radius": 0, "p_detect": 0.9, "p_false": 0.1},
            "steps": [{"move": [2, 0], "walls": [null, 1, null, null]}]}"#,
    )
    .unwrap();
    let out = s
        .replay(&mut Hist::new(s.agent_prior(), s.sensor()), false)
        .unwrap();
    assert_eq!(out.last.agent, vec![vec![0.0, 0.0, 1.0], vec![0.0; 3]]);
    assert!(out.steps.is_none());
    assert!((out.last.log_evidence - (0.9f64 / 3.0).ln()).abs() < 1e-15);
    assert_eq!(
        serde_json::to_string(&out).unwrap(),
        format!(
            r#"{{"agent":[[0.0,0.0,1.0],[0.0,0.0,0.0]],"objects":[],"log_evidence":{}}}"#,
            out.last.log_evidence
        )
    );
}
