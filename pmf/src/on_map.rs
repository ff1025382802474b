//! The point-mass filter on a known map: occupied cells never hold mass, measured motion drops
//! what lands on them, and commanded motion keeps it where it was blocked.

use haptic_core::map::{GridMap, MotionModel};
use haptic_core::{EvidenceSource, Grid, GridMarginal, GridMove, Result, Vector, motion};

use crate::{Boundary, Kernel1d, PointMassFilter};

impl<const D: usize> PointMassFilter<D> {
    /// This filter on a known map of occupied cells (a builder, called after construction).
    ///
    /// The belief loses its mass on occupied cells and is renormalised
    /// ([`GridMap::restrict`]); that is a statement about the prior, not evidence, so the log
    /// evidence is unchanged. From then on:
    ///
    /// - [`BayesFilter::predict`](haptic_core::BayesFilter::predict) (measured motion) drops the mass that lands on an occupied
    ///   cell, as it drops what leaves the grid under [`Boundary::Drop`], and the lost mass is
    ///   evidence;
    /// - [`PointMassFilter::predict_commanded`] keeps it, stopped at the last free cell before
    ///   the obstacle;
    /// - the scenario steps ([`ScenarioStep`](haptic_core::replay::ScenarioStep)) follow the
    ///   map under the step's [`MotionModel`], and read the walls against the obstacles too.
    ///
    /// A map on another grid than the frame's is [`Error::GridMismatch`](haptic_core::Error::GridMismatch); one that leaves the
    /// belief no mass on a free cell is [`Error::InvalidParameter`](haptic_core::Error::InvalidParameter). With an empty map the
    /// filter is the same as without one, bit for bit.
    ///
    /// ```
    /// use haptic_core::map::GridMap;
    /// use haptic_core::{BayesFilter, Cell, Grid2, GridFrame, GridMarginal, Vector2};
    /// use haptic_pmf::{PmfConfig, PointMassFilter};
    ///
    /// // A 6 x 1 corridor of 1 m cells, a pillar at x = 4.
    /// let frame = GridFrame::unit(Grid2::new(6, 1)?);
    /// let map = GridMap::from_boxes(frame.grid(), &[(Cell::new(4, 0), Cell::new(4, 0))])?;
    /// let prior = GridMarginal::delta(frame.grid(), Cell::new(1, 0))?;
    /// let mut pmf = PointMassFilter::new(frame, prior, PmfConfig::default())?.with_map(map)?;
    /// // Commanded 3 m right: the agent stops against the pillar, at x = 3.
    /// pmf.predict_commanded(&Vector2::new(3.0, 0.0))?;
    /// assert_eq!(pmf.mass()[3], 1.0);
    /// // Measured 1 m right would put it in the pillar: impossible.
    /// assert!(pmf.predict(&Vector2::new(1.0, 0.0)).is_err());
    /// # Ok::<(), haptic_core::Error>(())
    /// ```
    pub fn with_map(mut self, map: GridMap<D>) -> Result<Self> {
        self.frame.grid().ensure_same(&map.grid())?;
        if !map.is_empty() {
            let prior = GridMarginal::from_weights(map.grid(), self.mass.to_vec())?;
            let restricted = map.restrict(&prior)?;
            self.mass.copy_from_slice(restricted.mass());
        }
        self.map = map;
        Ok(self)
    }

    /// The known map (empty unless set by [`PointMassFilter::with_map`]).
    pub fn map(&self) -> &GridMap<D> {
        &self.map
    }

    /// The motion update by a commanded displacement `v` in metres: the robot tried to move by
    /// `v` and was stopped by what it met, so no mass is dropped (not at the grid's edges, not
    /// at the map's obstacles) and the move is no evidence.
    ///
    /// The kernels are [`PointMassFilter::kernels`]'s (the shift by `v`, the interpolation of
    /// its fractional part and the Gaussian blur), applied along x, then y, then z, as a
    /// commanded grid move is: along each axis, every tap's mass travels from its cell towards
    /// its offset and stops at the last free cell before the first occupied or outside one
    /// (the free run of the line that holds the cell). This is an approximation of a
    /// continuous blocked motion in two ways: the displacement and its noise are taken axis by
    /// axis rather than along the straight line (a diagonal move into a box's corner slides
    /// along x first), and the stop is resolved to whole cells (the blocked mass is kept at the
    /// centre of the last free cell, not against the obstacle's face). With an empty map this
    /// is [`BayesFilter::predict`](haptic_core::BayesFilter::predict) under [`Boundary::Clamp`], whatever the configured
    /// [`Boundary`], up to rounding.
    ///
    /// Errors as [`BayesFilter::predict`](haptic_core::BayesFilter::predict) (a displacement that is not finite, noise too wide);
    /// the belief is then unchanged. It costs `O(N * taps)` per axis, without the vectorised
    /// and FFT passes of the measured update.
    pub fn predict_commanded(&mut self, v: &Vector<D>) -> Result<()> {
        let mut ks = std::array::from_fn(|_| Kernel1d::empty());
        let h = self.frame.cell_size();
        self.kernels_in_cells_with(v, |a| v[a] / h, Boundary::Clamp, &mut ks)?;
        self.commanded_by(&ks)
    }

    /// [`PointMassFilter::predict_commanded`] by a whole-cell displacement of `delta` cells.
    pub(crate) fn predict_cells_commanded(&mut self, delta: [i64; D]) -> Result<()> {
        let h = self.frame.cell_size();
        let v = Vector::<D>::from_fn(|a, _| delta[a] as f64 * h);
        let mut ks = std::array::from_fn(|_| Kernel1d::empty());
        self.kernels_in_cells_with(&v, |a| delta[a] as f64, Boundary::Clamp, &mut ks)?;
        self.commanded_by(&ks)
    }

    /// The commanded motion update by the kernels `ks`, axis by axis.
    fn commanded_by(&mut self, ks: &[Kernel1d; D]) -> Result<()> {
        if ks.iter().all(|k| k.is_whole_shift() && k.start == 0) {
            return Ok(());
        }
        let grid = self.frame.grid();
        self.scratch.copy_from_slice(&self.mass);
        let (mut inp, mut out) = (
            std::mem::take(&mut self.lines.inp),
            std::mem::take(&mut self.lines.out),
        );
        for (axis, k) in ks.iter().enumerate() {
            if k.is_whole_shift() && k.start == 0 {
                continue;
            }
            let lines = LineBuffers {
                inp: &mut inp,
                out: &mut out,
            };
            commanded_axis(
                grid,
                &self.map,
                axis,
                k,
                &self.scratch,
                &mut self.scratch2,
                lines,
            );
            std::mem::swap(&mut self.scratch, &mut self.scratch2);
        }
        (self.lines.inp, self.lines.out) = (inp, out);
        let z = self.scratch.iter().sum();
        self.commit(z, 0.0, EvidenceSource::Motion)
    }

    /// A scenario's grid move on the map, exactly as the grid backends take it
    /// ([`motion::apply_move_on`]): the shift and the noise kernel under the move's model.
    pub(crate) fn apply_grid_move(&mut self, mv: &GridMove<D>) -> Result<()> {
        let (mass, dst, tmp) = (&self.mass, &mut self.scratch, &mut self.scratch2);
        motion::apply_move_on(&self.map, mv, mass, dst, tmp)?;
        let z = self.scratch.iter().sum();
        self.commit(z, 0.0, EvidenceSource::Motion)
    }

    /// A scenario step's move when the configuration blurs: the whole-cell shift blurred as
    /// [`BayesFilter::predict`](haptic_core::BayesFilter::predict) (or [`PointMassFilter::predict_commanded`]) blurs, then the
    /// move's noise kernel under its model.
    pub(crate) fn apply_blurred_grid_move(&mut self, mv: &GridMove<D>) -> Result<()> {
        match mv.model {
            MotionModel::Measured => self.predict_cells(mv.delta)?,
            MotionModel::Commanded => self.predict_cells_commanded(mv.delta)?,
        }
        match mv.noise.filter(|k| !k.is_identity()) {
            Some(k) => self.apply_grid_move(&GridMove::stay().with_noise(k).with_model(mv.model)),
            None => Ok(()),
        }
    }

    /// Whether `self.map` holds obstacles; a check used where an empty map keeps the
    /// original passes.
    pub(crate) fn has_obstacles(&self) -> bool {
        !self.map.is_empty()
    }
}

/// The two line buffers of a commanded pass.
struct LineBuffers<'a> {
    inp: &'a mut Vec<f64>,
    out: &'a mut Vec<f64>,
}

/// `dst` = `src` moved along `axis` by the kernel `k` under the commanded rule: on each line,
/// the mass of a free cell `i` sent to offset `o` lands on `i + o` clamped to the free run of
/// cells that holds `i` (the cells between the nearest occupied or outside cells either way).
fn commanded_axis<const D: usize>(
    grid: Grid<D>,
    map: &GridMap<D>,
    axis: usize,
    k: &Kernel1d,
    src: &[f64],
    dst: &mut [f64],
    lines: LineBuffers<'_>,
) {
    let len = grid.extent(axis);
    let stride = grid.strides()[axis];
    let outer = grid.len() / (len * stride);
    let LineBuffers { inp, out } = lines;
    inp.resize(len, 0.0);
    out.resize(len, 0.0);
    let mut free = vec![false; len];
    for b in 0..outer {
        for i in 0..stride {
            let base = b * len * stride + i;
            for j in 0..len {
                inp[j] = src[base + j * stride];
                free[j] = !map.is_occupied_index(base + j * stride);
            }
            out.fill(0.0);
            clamp_within_runs(k, inp, &free, out);
            for (j, v) in out.iter().enumerate() {
                dst[base + j * stride] = *v;
            }
        }
    }
}

/// One line of [`commanded_axis`]: `out[clamp(j + o, run of j)] += inp[j] * w(o)` for every
/// free cell `j` and tap `(o, w)` of `k`.
fn clamp_within_runs(k: &Kernel1d, inp: &[f64], free: &[bool], out: &mut [f64]) {
    let len = inp.len();
    let mut j = 0;
    while j < len {
        if !free[j] {
            j += 1;
            continue;
        }
        let start = j;
        while j < len && free[j] {
            j += 1;
        }
        let (lo, hi) = (start as i64, j as i64 - 1);
        for (c, &m) in inp.iter().enumerate().take(j).skip(start) {
            if m == 0.0 {
                continue;
            }
            for (t, &w) in k.taps.iter().enumerate() {
                let to = (c as i64 + k.start + t as i64).clamp(lo, hi);
                out[to as usize] += m * w;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::replay::{ScenarioStep, Step};
    use haptic_core::{
        BayesFilter, Belief, Cell, ContactSensor, Grid2, Grid3, GridFrame, NoiseKernel, Point2,
        Reading, Vector2, Vector3, WallReadings,
    };

    use crate::PmfConfig;

    use crate::tests::{Rng, random_prior};

    fn random_kernel<const D: usize>(r: &mut Rng) -> NoiseKernel<D> {
        let n = 3usize.pow(D as u32);
        let w: Vec<f64> = (0..n)
            .map(|i| if i == n / 2 { 2.0 } else { r.next() * 0.3 })
            .collect();
        let t: f64 = w.iter().sum();
        NoiseKernel::from_weights(&w.iter().map(|v| v / t).collect::<Vec<_>>()).unwrap()
    }

    fn random_walls<const D: usize>(r: &mut Rng) -> WallReadings<D> {
        WallReadings(std::array::from_fn(|_| {
            std::array::from_fn(|_| match r.below(3) {
                0 => None,
                1 => Some(true),
                _ => Some(false),
            })
        }))
    }

    /// The exact step, cell by cell: the per-cell rule of the map for the shift and for each
    /// kernel offset, then the wall likelihood read on the map; returns the log normalisers.
    fn brute_step<const D: usize>(
        map: &GridMap<D>,
        mv: &GridMove<D>,
        walls: &WallReadings<D>,
        sensor: ContactSensor,
        mass: &mut Vec<f64>,
    ) -> f64 {
        let g = map.grid();
        let dest = |c: Cell<D>, d: [i64; D]| match mv.model {
            MotionModel::Measured => map.measured_destination(c, d),
            MotionModel::Commanded => Some(map.commanded_destination(c, d)),
        };
        let taps: Vec<([i64; D], f64)> = match &mv.noise {
            Some(k) => k.taps().collect(),
            None => vec![([0; D], 1.0)],
        };
        let mut next = vec![0.0; g.len()];
        for (i, &m) in mass.iter().enumerate() {
            let Some(c) = dest(g.cell_inside(i), mv.delta) else {
                continue;
            };
            for &(o, w) in &taps {
                if let Some(e) = dest(c, o) {
                    next[g.index_inside(e)] += m * w;
                }
            }
        }
        let z1: f64 = next.iter().sum();
        for (i, v) in next.iter_mut().enumerate() {
            *v *= sensor.wall_likelihood_on(map, walls, g.cell_inside(i)) / z1;
        }
        let z2: f64 = next.iter().sum();
        next.iter_mut().for_each(|v| *v /= z2);
        *mass = next;
        z1.ln() + z2.ln()
    }

    fn scenario_on_map<const D: usize>(grid: Grid<D>, boxes: &[(Cell<D>, Cell<D>)], seed: u64) {
        let map = GridMap::from_boxes(grid, boxes).unwrap();
        let sensor = ContactSensor::new(0, 0.9, 0.1).unwrap();
        for model in [MotionModel::Measured, MotionModel::Commanded] {
            let mut r = Rng(seed);
            let prior = random_prior(&mut r, grid);
            let frame = GridFrame::unit(grid);
            let f = PointMassFilter::new(frame, prior.clone(), PmfConfig::default()).unwrap();
            let mut f = f.with_map(map.clone()).unwrap();
            assert_eq!(f.log_evidence(), 0.0);
            let mut want = map.restrict(&prior).unwrap().mass().to_vec();
            let mut ev = 0.0;
            for t in 0..8 {
                let delta = std::array::from_fn(|_| r.below(5) as i64 - 2);
                let mut mv = GridMove::by(delta).with_model(model);
                if t % 2 == 1 {
                    mv = mv.with_noise(random_kernel(&mut r));
                }
                let walls = random_walls(&mut r);
                let step = Step {
                    motion: mv,
                    reading: Reading::of_walls(walls),
                };
                let mut trial = want.clone();
                let dev = brute_step(&map, &mv, &walls, sensor, &mut trial);
                match f.apply_step(&step, sensor) {
                    Ok(()) => {
                        (want, ev) = (trial, ev + dev);
                        for (a, b) in f.mass().iter().zip(&want) {
                            assert!((a - b).abs() < 1e-12, "{model:?} step {t}: {a} vs {b}");
                        }
                        assert!((f.log_evidence() - ev).abs() < 1e-10, "{model:?} step {t}");
                    }
                    Err(e) => assert!(!dev.is_finite(), "{model:?} step {t}: {e}"),
                }
            }
        }
    }

    #[test]
    fn scenario_steps_on_a_map_are_the_exact_grid_filter_in_2d() {
        let g = Grid2::new(7, 5).unwrap();
        let boxes = [
            (Cell::new(2, 1), Cell::new(3, 2)),
            (Cell::new(5, 4), Cell::new(6, 4)),
        ];
        for seed in [1, 2, 3] {
            scenario_on_map(g, &boxes, seed);
        }
    }

    #[test]
    fn scenario_steps_on_a_map_are_the_exact_grid_filter_in_3d() {
        let g = Grid3::new(5, 4, 3).unwrap();
        let boxes = [
            (Cell::at([1, 1, 0]), Cell::at([2, 2, 1])),
            (Cell::at([4, 0, 2]), Cell::at([4, 3, 2])),
        ];
        for seed in [4, 5] {
            scenario_on_map(g, &boxes, seed);
        }
    }

    #[test]
    fn with_map_restricts_without_evidence_and_checks_the_grid() {
        let g = Grid2::new(4, 3).unwrap();
        let frame = GridFrame::unit(g);
        let f =
            PointMassFilter::new(frame, GridMarginal::uniform(g), PmfConfig::default()).unwrap();
        let map = GridMap::from_boxes(g, &[(Cell::new(1, 1), Cell::new(2, 1))]).unwrap();
        let f = f.with_map(map.clone()).unwrap();
        assert_eq!(f.log_evidence(), 0.0);
        assert_eq!(f.mass()[5], 0.0);
        assert!((f.mass()[0] - 0.1).abs() < 1e-15);
        assert_eq!(f.map(), &map);
        let other = GridMap::empty(Grid2::new(4, 4).unwrap());
        assert!(f.clone().with_map(other).is_err());
        let one = GridMarginal::delta(g, Cell::new(1, 1)).unwrap();
        let g1 = PointMassFilter::new(frame, one, PmfConfig::default()).unwrap();
        assert!(g1.with_map(map).is_err());
    }

    #[test]
    fn an_empty_map_changes_nothing_bit_for_bit() {
        let g = Grid2::new(9, 6).unwrap();
        let frame = GridFrame::new(g, 0.1, Point2::new(0.3, -0.2)).unwrap();
        let prior = random_prior(&mut Rng(11), g);
        let config = PmfConfig {
            sigma0: 0.05,
            k: 0.01,
            ..PmfConfig::default()
        };
        let mut a = PointMassFilter::new(frame, prior.clone(), config).unwrap();
        let mut b = a.clone().with_map(GridMap::empty(g)).unwrap();
        let step = Step {
            motion: GridMove::by([2, -1]).with_noise(random_kernel(&mut Rng(2))),
            reading: Reading::walls([Some(false), None, Some(true), None]),
        };
        let sensor = ContactSensor::new(0, 0.8, 0.1).unwrap();
        for f in [&mut a, &mut b] {
            f.predict(&Vector2::new(0.13, 0.05)).unwrap();
            f.apply_step(&step, sensor).unwrap();
        }
        assert_eq!(a.mass(), b.mass());
        assert_eq!(a.log_evidence(), b.log_evidence());
    }

    #[test]
    fn measured_motion_drops_the_mass_landing_on_obstacles() {
        let g = Grid2::new(10, 8).unwrap();
        let frame = GridFrame::unit(g);
        let map = GridMap::from_boxes(g, &[(Cell::new(4, 2), Cell::new(6, 5))]).unwrap();
        let prior = map.restrict(&random_prior(&mut Rng(5), g)).unwrap();
        let config = PmfConfig {
            sigma0: 0.7,
            ..PmfConfig::default()
        };
        let v = Vector2::new(1.4, -0.6);
        let mut bare = PointMassFilter::new(frame, prior.clone(), config).unwrap();
        let mut on = bare.clone().with_map(map.clone()).unwrap();
        bare.predict(&v).unwrap();
        on.predict(&v).unwrap();
        let mut kept = bare.mass().to_vec();
        map.clear_occupied(&mut kept);
        let z: f64 = kept.iter().sum();
        for (a, b) in on.mass().iter().zip(&kept) {
            assert!((a - b / z).abs() < 1e-12);
        }
        assert!((on.log_evidence() - (bare.log_evidence() + z.ln())).abs() < 1e-12);
    }

    /// The commanded update against a brute force: every pair of taps, moved by the map's
    /// commanded rule (x first, then y).
    #[test]
    fn commanded_motion_is_the_commanded_rule_tap_by_tap() {
        let g = Grid2::new(9, 7).unwrap();
        let frame = GridFrame::new(g, 0.5, Point2::origin()).unwrap();
        let map = GridMap::from_boxes(
            g,
            &[
                (Cell::new(3, 2), Cell::new(4, 4)),
                (Cell::new(7, 0), Cell::new(7, 2)),
            ],
        )
        .unwrap();
        let prior = map.restrict(&random_prior(&mut Rng(8), g)).unwrap();
        let config = PmfConfig {
            sigma0: 0.4,
            k: 0.05,
            ..PmfConfig::default()
        };
        let mut f = PointMassFilter::new(frame, prior.clone(), config)
            .unwrap()
            .with_map(map.clone())
            .unwrap();
        for v in [
            Vector2::new(1.3, -0.4),
            Vector2::new(-2.2, 1.7),
            Vector2::new(9.0, 0.0),
        ] {
            let before = f.mass().to_vec();
            let mut ks = f.kernels(&v).unwrap();
            // The kernels clipped as the commanded update clips them.
            f.kernels_in_cells_with(&v, |a| v[a] / 0.5, Boundary::Clamp, &mut ks)
                .unwrap();
            f.predict_commanded(&v).unwrap();
            let mut want = vec![0.0; g.len()];
            for (i, &m) in before.iter().enumerate() {
                for (tx, wx) in ks[0].taps.iter().enumerate() {
                    for (ty, wy) in ks[1].taps.iter().enumerate() {
                        let d = [ks[0].start + tx as i64, ks[1].start + ty as i64];
                        let e = map.commanded_destination(g.cell_inside(i), d);
                        want[g.index_inside(e)] += m * wx * wy;
                    }
                }
            }
            let z: f64 = want.iter().sum();
            assert!((z - 1.0).abs() < 1e-12);
            for (a, b) in f.mass().iter().zip(&want) {
                assert!((a - b / z).abs() < 1e-12, "{v:?}");
            }
            assert!(f.log_evidence().abs() < 1e-12);
        }
        // Far right along the bottom row: stopped against the box at x = 7.
        let one = GridMarginal::delta(g, Cell::new(0, 0)).unwrap();
        let mut p = PointMassFilter::new(frame, one, PmfConfig::default())
            .unwrap()
            .with_map(map)
            .unwrap();
        p.predict_commanded(&Vector2::new(100.0, 0.0)).unwrap();
        assert_eq!(p.map_estimate(), Point2::new(3.25, 0.25));
    }

    #[test]
    fn commanded_motion_on_an_empty_map_is_the_clamped_update() {
        let g = Grid3::new(6, 5, 4).unwrap();
        let frame = GridFrame::unit(g);
        let prior = random_prior(&mut Rng(21), g);
        let config = PmfConfig {
            sigma0: 0.6,
            k: 0.1,
            ..PmfConfig::default()
        };
        let clamp = PmfConfig {
            boundary: Boundary::Clamp,
            ..config
        };
        let mut a = PointMassFilter::new(frame, prior.clone(), config).unwrap();
        let mut b = PointMassFilter::new(frame, prior, clamp).unwrap();
        for v in [Vector3::new(0.4, -1.7, 2.2), Vector3::new(-7.0, 0.0, 0.5)] {
            a.predict_commanded(&v).unwrap();
            b.predict(&v).unwrap();
            for (x, y) in a.mass().iter().zip(b.mass()) {
                assert!((x - y).abs() < 1e-12);
            }
        }
        assert!(
            a.predict_commanded(&Vector3::new(f64::NAN, 0.0, 0.0))
                .is_err()
        );
    }

    #[cfg(feature = "serde")]
    #[test]
    fn checkpoints_keep_the_map_and_old_ones_load_without_one() {
        use haptic_core::checkpoint::{from_json, to_json};
        let g = Grid2::new(5, 4).unwrap();
        let frame = GridFrame::unit(g);
        let occupancy: Vec<bool> = (0..g.len()).map(|i| i == 19).collect();
        let map = GridMap::from_occupancy(g, &occupancy)
            .unwrap()
            .with_box(Cell::new(1, 1), Cell::new(2, 2))
            .unwrap();
        let f = PointMassFilter::new(frame, GridMarginal::uniform(g), PmfConfig::default())
            .unwrap()
            .with_map(map.clone())
            .unwrap();
        let json = to_json(&f).unwrap();
        let back: PointMassFilter<2> = from_json(&json).unwrap();
        assert_eq!(back.map(), &map);
        assert_eq!(back.mass(), f.mass());
        let bare =
            PointMassFilter::new(frame, GridMarginal::uniform(g), PmfConfig::default()).unwrap();
        let old = to_json(&bare).unwrap();
        assert!(!old.contains("\"map\""));
        let back: PointMassFilter<2> = from_json(&old).unwrap();
        assert!(back.map().is_empty());
        // Mass on an occupied cell is refused.
        let bad = json.replacen("\"occupied\":[", "\"occupied\":[[0,1],", 1);
        assert!(from_json::<PointMassFilter<2>>(&bad).is_err());
    }
}
