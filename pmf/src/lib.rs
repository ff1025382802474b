//! # haptic-pmf
//!
//! The point-mass filter (PMF) of the thesis's chapter 4 (section 4.4.1; Bergman, 1999): a grid
//! of cells holding probabilities, whose motion update moves the belief by a measured continuous
//! displacement `v` and blurs it with a Gaussian kernel of covariance
//! `Sigma = sigma0^2 I + k |v| I`, and whose measurement update multiplies a likelihood
//! evaluated at the cell centres.
//!
//! [`PointMassFilter<D>`] works on a line, a plane or a volume (`D` = 1, 2 or 3; `D` defaults to
//! 2): its state is a world point [`Point<D>`](haptic_core::Point) (the centre of a cell), its
//! control a displacement [`Vector<D>`](haptic_core::Vector) in metres, and it takes any
//! [`LogLikelihood`] over world points.
//!
//! ```
//! use haptic_core::{BayesFilter, Belief, Cell, Grid2, GridFrame, GridMarginal, Point2, Vector2};
//! use haptic_pmf::{PmfConfig, PointMassFilter};
//!
//! // 1 cm cells on a 40 x 30 cm plate; the plug starts somewhere in the left half.
//! let frame = GridFrame::new(Grid2::new(40, 30)?, 0.01, Point2::origin())?;
//! let prior = GridMarginal::uniform_box(frame.grid(), Cell::new(0, 0), Cell::new(19, 29))?;
//! let config = PmfConfig { sigma0: 0.002, k: 0.001, ..PmfConfig::default() };
//! let mut pmf = PointMassFilter::new(frame, prior, config)?;
//!
//! pmf.predict(&Vector2::new(0.105, 0.0))?; // moved 10.5 cm right: a sub-cell shift and a blur
//! // "I touch the right edge" (x >= 0.3 m), believed with 90% reliability:
//! let right_edge = |p: &Point2| if p.x >= 0.3 { 0.9f64.ln() } else { 0.1f64.ln() };
//! pmf.update_log_likelihood(&right_edge)?;
//! assert!(pmf.map_estimate().x >= 0.3);
//! assert!((pmf.marginal().mass().iter().sum::<f64>() - 1.0).abs() < 1e-12);
//! # Ok::<(), haptic_core::Error>(())
//! ```
//!
//! In 3D, the same filter on a 50 x 50 x 50 grid of 1 cm cells (125,000 cells), a peg above a
//! table:
//!
//! ```
//! use haptic_core::{BayesFilter, Belief, Grid3, GridFrame, GridMarginal, Point3, Vector3};
//! use haptic_pmf::{PmfConfig, PointMassFilter};
//!
//! let frame = GridFrame::new(Grid3::new(50, 50, 50)?, 0.01, Point3::origin())?;
//! let mut pmf = PointMassFilter::new(frame, GridMarginal::uniform(frame.grid()), PmfConfig {
//!     sigma0: 0.015, // 1.5 cells of noise per move
//!     ..PmfConfig::default()
//! })?;
//! // Moved 4 mm in x, -7 mm in y and 12 mm down:
//! pmf.predict(&Vector3::new(0.004, -0.007, -0.012))?;
//! // Contact with the table top: the peg is in the lowest 2 cm, with 95% reliability.
//! pmf.update_log_likelihood(&|p: &Point3| if p.z < 0.02 { 0.95f64.ln() } else { 0.05f64.ln() })?;
//! assert!(pmf.map_estimate().z < 0.02);
//! let slice = pmf.marginal().project_z(); // the 2D marginal over (x, y)
//! assert!((slice.mass().iter().sum::<f64>() - 1.0).abs() < 1e-12);
//! # Ok::<(), haptic_core::Error>(())
//! ```
//!
//! ## Motion update
//! Per axis, the displacement in cells `u = v / cell_size` is split into whole and fractional
//! parts; the fractional part is a linear interpolation between the two nearest whole shifts
//! (exact for whole-cell displacements). It is convolved with the sampled Gaussian (standard
//! deviation `sqrt(Sigma) / cell_size` cells, truncated at `floor(truncate * sigma + 0.5)` cells
//! like `scipy.ndimage.gaussian_filter`, normalised) into one 1D kernel per axis
//! ([`PointMassFilter::kernels`]), applied separably along x, y and z. Kernels longer than
//! [`PmfConfig::fft_taps`] are applied by FFT line convolution (`realfft`), chosen automatically
//! per axis. Mass carried past the edge is dropped (the edges are walls; the lost mass is
//! evidence) or kept at the edge cell ([`Boundary`]).
//!
//! ## Exactness
//! The filter is the exact Bayes filter of its own model: the discretised motion kernel above
//! and likelihoods evaluated at cell centres. With a whole-cell displacement and no blur it
//! equals `haptic_histogram::HistogramFilter` cell for cell; with a kernel it equals the direct
//! D-dimensional convolution with the product kernel to 1e-12 (both checked by the test suite,
//! in 1D, 2D and 3D). As a model of a continuous state it approximates: the state is resolved to
//! one cell, and a sub-cell shift by interpolation adds a little spread (variance `f (1 - f)`
//! cells² for a fractional part `f`). The optional truncation ([`PmfConfig::prune_below`], off
//! by default) zeroes cells below a fraction of the largest one after each step, which makes
//! the filter approximate.
//!
//! The entropy is Shannon's over cells (nats), as for every grid backend.
//!
//! ## Speed
//! A motion update whose kernels have at most [`PmfConfig::fft_taps`] taps is one pass over
//! the grid, and once the filter has run one it allocates nothing: the pass's scratch and the
//! kernels' tap buffers are kept in the filter. Longer kernels take one FFT pass per axis,
//! planned once per line length; each such axis computes its kernel's spectrum afresh (one
//! small allocation per axis and update). In 2D, per output row,
//! the column taps are gathered into a zero-padded row that stays in L1, and the row taps are
//! gathered from it into the output, up to 16 taps per pass over a row. In 3D, per output
//! plane, the z taps are gathered as whole contiguous planes (vectorised sums over contiguous
//! memory) into one plane, which the 2D pass then blurs along y and x.
//!
//! The passes (and the renormalisation after them) are compiled for AVX-512, for AVX2 with FMA
//! and for the baseline, and the widest the CPU has is chosen at run time, once per motion
//! update (the `multiversion` crate; no `target-cpu` flag is needed). On CPUs with FMA each
//! tap is one fused multiply-add, so the results are the same bit for bit on every CPU with
//! AVX2 and FMA or AVX-512, and may differ in the last bits from those of a CPU without FMA.
//! The grids sit on 64-byte boundaries, so that the vector loads and stores are whole cache
//! lines.
//!
//! Measured on one core of the 2-core reference machine (Xeon with AVX-512), per `predict`,
//! shift (-0.6, 1.35) cells and sigma 1.5 cells (14 taps per axis), zero boundary, evidence
//! and renormalisation included: 0.13 / 0.56 / 2.53 ms on 256² / 512² / 1024² grids, 20x
//! faster than `scipy.ndimage.shift` + `gaussian_filter`, and 1.07-1.33x the time of a plain
//! C loop built with `-march=native`, in the same run; in 3D (shift (0.4, -0.7, 1.2) cells,
//! same blur) 0.57 / 3.7 ms on 50³ / 100³, 13-18x faster than scipy. The workspace's
//! `docs/benchmarks.md` has the whole run.
//!
//! With the `serde` feature, [`PointMassFilter`] serialises its state (frame, configuration,
//! mass, log evidence, map) and restores it bit for bit through `haptic_core::checkpoint`; the
//! scratch buffers and FFT plans are rebuilt on load.

mod kernel;
mod on_map;

#[cfg(feature = "serde")]
mod checkpoint;

use haptic_core::map::{GridMap, MotionModel};
use haptic_core::replay::{ScenarioStep, Step, wall_log_likelihood, wall_log_likelihood_on};
use haptic_core::{
    BayesFilter, Belief, Cell, ContactSensor, Error, EvidenceSource, GridFrame, GridMarginal,
    LogLikelihood, NoiseKernel, Point, Result, SlamBelief, Vector, ensure_finite, motion,
};

pub use kernel::{Boundary, Kernel1d};

use kernel::{
    Cells, FftLine, FftPlans, LineScratch, VolumeScratch, apply_separable, apply_separable_3d,
    apply_slabs,
};

/// Parameters of a [`PointMassFilter`], validated at construction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PmfConfig {
    /// Standard deviation of the motion noise at rest, in metres.
    pub sigma0: f64,
    /// Growth of the noise variance with the displacement: `Sigma = sigma0^2 + k |v|` (m²/m).
    pub k: f64,
    /// Kernel radius in standard deviations (4, as scipy's `gaussian_filter`): positive and at
    /// most [`PmfConfig::MAX_TRUNCATE`].
    pub truncate: f64,
    /// Mass carried past the edge: dropped or kept.
    pub boundary: Boundary,
    /// Kernels with more taps than this are applied by FFT.
    pub fft_taps: usize,
    /// Zero cells below this fraction of the largest after each step (`None`: exact).
    pub prune_below: Option<f64>,
}

impl Default for PmfConfig {
    fn default() -> Self {
        PmfConfig {
            sigma0: 0.0,
            k: 0.0,
            truncate: 4.0,
            boundary: Boundary::Drop,
            fft_taps: 96,
            prune_below: None,
        }
    }
}

impl PmfConfig {
    /// The largest [`PmfConfig::truncate`]: 40 standard deviations, past which every Gaussian
    /// tap (`exp(-800)`) is zero in `f64`, so a wider truncation would change nothing.
    pub const MAX_TRUNCATE: f64 = 40.0;

    fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, reason: &str| {
            Err(Error::InvalidParameter {
                name,
                reason: reason.into(),
            })
        };
        if !(self.sigma0.is_finite() && self.sigma0 >= 0.0) {
            return bad("sigma0", "must be finite and non-negative");
        }
        if !(self.k.is_finite() && self.k >= 0.0) {
            return bad("k", "must be finite and non-negative");
        }
        if !(self.truncate > 0.0 && self.truncate <= Self::MAX_TRUNCATE) {
            return bad(
                "truncate",
                "must be positive and at most 40 (PmfConfig::MAX_TRUNCATE)",
            );
        }
        if let Some(p) = self.prune_below
            && !(p.is_finite() && (0.0..1.0).contains(&p))
        {
            return bad("prune_below", "must lie in [0, 1)");
        }
        Ok(())
    }
}

/// The point-mass filter on a `D`-dimensional grid (`D` = 1, 2 or 3; see the crate docs).
#[derive(Clone, Debug)]
pub struct PointMassFilter<const D: usize = 2> {
    frame: GridFrame<D>,
    config: PmfConfig,
    mass: Cells,
    scratch: Cells,
    scratch2: Cells,
    /// One plane for the fused 3D pass (empty in 1D and 2D).
    planes: Cells,
    volume: VolumeScratch,
    plans: FftPlans,
    lines: LineScratch,
    /// The kernels of the last motion update (their tap buffers reused by the next).
    kernels: [Kernel1d; D],
    /// The kernel that moves nothing, for the single-axis passes.
    identity: Kernel1d,
    /// The known map (empty: the bare room).
    map: GridMap<D>,
    log_evidence: f64,
}

impl<const D: usize> PointMassFilter<D> {
    /// A filter on `frame` starting from `prior` (which must lie on the frame's grid).
    pub fn new(frame: GridFrame<D>, prior: GridMarginal<D>, config: PmfConfig) -> Result<Self> {
        config.validate()?;
        frame.grid().ensure_same(&prior.grid())?;
        let g = frame.grid();
        let n = g.len();
        Ok(PointMassFilter {
            frame,
            config,
            // The input and output grids of a pass 1 KiB apart modulo 4 KiB (see `Cells`).
            mass: Cells::from_slice(prior.mass(), 0, "PMF mass")?,
            scratch: Cells::zeroed(n, 128, "PMF scratch")?,
            scratch2: Cells::zeroed(n, 256, "PMF scratch")?,
            planes: Cells::zeroed(
                if D == 3 { g.width() * g.height() } else { 0 },
                384,
                "PMF scratch",
            )?,
            volume: VolumeScratch::default(),
            plans: FftPlans::default(),
            lines: LineScratch::default(),
            kernels: std::array::from_fn(|_| Kernel1d::empty()),
            identity: Kernel1d::identity(),
            map: GridMap::empty(g),
            log_evidence: 0.0,
        })
    }

    /// The frame.
    pub fn frame(&self) -> GridFrame<D> {
        self.frame
    }

    /// The parameters.
    pub fn config(&self) -> PmfConfig {
        self.config
    }

    /// The normalised masses, x fastest (the grid's index order).
    pub fn mass(&self) -> &[f64] {
        &self.mass
    }

    /// The 1D kernels, x first, of a displacement `v` in metres: along axis `a`, the shift by
    /// `v[a] / cell_size` cells and the Gaussian of standard deviation
    /// `sqrt(sigma0^2 + k |v|) / cell_size` cells.
    ///
    /// A shift that carries every tap past the grid is shortened to one that still does, and a
    /// kernel reaching further than the grid's extent along its axis is clipped to it (taps
    /// past it are dropped, or merged into the edge tap under [`Boundary::Clamp`]): the result
    /// of the motion update is the same, and no kernel has more than `2 extent - 1` taps.
    /// Errors: a displacement that is not finite, or noise wider than
    /// [`Kernel1d::MAX_RADIUS`] cells; the filter is unchanged by a failed `predict`.
    pub fn kernels(&self, v: &Vector<D>) -> Result<[Kernel1d; D]> {
        let mut ks = std::array::from_fn(|_| Kernel1d::empty());
        self.kernels_into(v, &mut ks)?;
        Ok(ks)
    }

    /// [`Self::kernels`] into `ks`, reusing their tap buffers.
    fn kernels_into(&self, v: &Vector<D>, ks: &mut [Kernel1d; D]) -> Result<()> {
        let h = self.frame.cell_size();
        self.kernels_in_cells(v, |a| v[a] / h, ks)
    }

    /// The kernels of the displacement `v` in metres, which is `cells(a)` cells along axis `a`,
    /// into `ks`.
    fn kernels_in_cells(
        &self,
        v: &Vector<D>,
        cells: impl Fn(usize) -> f64,
        ks: &mut [Kernel1d; D],
    ) -> Result<()> {
        self.kernels_in_cells_with(v, cells, self.config.boundary, ks)
    }

    /// [`Self::kernels_in_cells`], clipped to the grid under `boundary`.
    fn kernels_in_cells_with(
        &self,
        v: &Vector<D>,
        cells: impl Fn(usize) -> f64,
        boundary: Boundary,
        ks: &mut [Kernel1d; D],
    ) -> Result<()> {
        ensure_finite(v, "displacement")?;
        let c = self.config;
        let h = self.frame.cell_size();
        let growth = if c.k == 0.0 { 0.0 } else { c.k * v.norm() };
        let sigma = (c.sigma0 * c.sigma0 + growth).sqrt() / h;
        let g = self.frame.grid();
        for (a, k) in ks.iter_mut().enumerate() {
            let reach = g.extent(a) as f64 + c.truncate * sigma + 3.0;
            let u = cells(a).clamp(-reach, reach);
            k.set_shift_and_blur_within(u, sigma, c.truncate, g.extent(a), boundary)?;
        }
        Ok(())
    }

    /// Applies one axis's kernel to `scratch` (through `scratch2`): directly, or by FFT line
    /// convolution for kernels longer than [`PmfConfig::fft_taps`].
    fn apply_axis(&mut self, axis: usize, k: &Kernel1d) {
        let g = self.frame.grid();
        let n = g.len();
        let len = g.extent(axis);
        let stride = g.strides()[axis];
        let outer = n / (len * stride);
        let boundary = self.config.boundary;
        if k.taps.len() <= self.config.fft_taps {
            let (inp, out) = (&self.scratch, &mut self.scratch2);
            if axis == 0 {
                let (id, planar) = (&self.identity, &mut self.volume.planar);
                apply_separable(k, id, len, n / len, boundary, inp, out, planar);
            } else {
                apply_slabs(k, outer, len, stride, boundary, inp, out, &mut self.volume);
            }
        } else {
            let line = FftLine::new(k, len, &mut self.plans);
            let LineScratch {
                inp,
                out,
                buf,
                spec,
            } = &mut self.lines;
            inp.resize(len, 0.0);
            out.resize(len, 0.0);
            for b in 0..outer {
                for i in 0..stride {
                    let base = b * len * stride + i;
                    for (j, v) in inp.iter_mut().enumerate() {
                        *v = self.scratch[base + j * stride];
                    }
                    line.apply(inp, out, boundary, buf, spec);
                    for (j, v) in out.iter().enumerate() {
                        self.scratch2[base + j * stride] = *v;
                    }
                }
            }
        }
        std::mem::swap(&mut self.scratch, &mut self.scratch2);
    }

    /// The motion update by the kernels `ks` into `scratch` without FFT: the fused pass of each
    /// dimension. Returns the mass written, or `None` past three dimensions.
    fn apply_direct(&mut self, ks: &[Kernel1d; D]) -> Option<f64> {
        let g = self.frame.grid();
        let (w, h, d) = (g.width(), g.height(), g.depth());
        let boundary = self.config.boundary;
        let (inp, out) = (&self.mass, &mut self.scratch);
        match ks.as_slice() {
            [kx] => {
                let (id, planar) = (&self.identity, &mut self.volume.planar);
                Some(apply_separable(kx, id, w, 1, boundary, inp, out, planar))
            }
            [kx, ky] => {
                let planar = &mut self.volume.planar;
                Some(apply_separable(kx, ky, w, h, boundary, inp, out, planar))
            }
            [kx, ky, kz] => Some(apply_separable_3d(
                [kx, ky, kz],
                [w, h, d],
                boundary,
                inp,
                out,
                &mut self.planes,
                &mut self.volume,
            )),
            _ => None,
        }
    }

    /// Renormalises the candidate in `scratch` and swaps it in, or leaves the belief as it was.
    fn commit(&mut self, z: f64, log_scale: f64, during: EvidenceSource) -> Result<()> {
        if !(z > 0.0 && z.is_finite()) {
            return Err(Error::ZeroEvidence { during });
        }
        haptic_core::logspace::divide_by_normaliser(&mut self.scratch, z);
        self.prune_and_swap(z.ln() + log_scale);
        Ok(())
    }

    /// Prunes the normalised candidate in `scratch` ([`PmfConfig::prune_below`]), swaps it in
    /// and counts `ln_z` in the evidence.
    fn prune_and_swap(&mut self, ln_z: f64) {
        if let Some(frac) = self.config.prune_below {
            let cut = frac * self.scratch.iter().copied().fold(0.0, f64::max);
            let mut kept = 0.0;
            for p in self.scratch.iter_mut() {
                if *p < cut {
                    *p = 0.0;
                }
                kept += *p;
            }
            self.scratch.iter_mut().for_each(|p| *p /= kept);
        }
        std::mem::swap(&mut self.mass, &mut self.scratch);
        self.log_evidence += ln_z;
    }

    /// Applies the scenario format's 3^D noise kernel (after a whole-cell move); mass it would
    /// carry off the grid, or onto an occupied cell of the map, is dropped, whatever the
    /// [`Boundary`] (the measured rule; a scenario step's commanded noise is applied by
    /// [`ScenarioStep::apply_step`]).
    pub fn apply_noise_kernel(&mut self, kernel: &NoiseKernel<D>) -> Result<()> {
        if kernel.is_identity() {
            return Ok(());
        }
        motion::noise_into(self.frame.grid(), kernel, &self.mass, &mut self.scratch)?;
        if self.has_obstacles() {
            self.map.clear_occupied(&mut self.scratch);
        }
        let z = self.scratch.iter().sum();
        self.commit(z, 0.0, EvidenceSource::Motion)
    }

    /// [`BayesFilter::predict`] by a whole-cell move of `delta` cells: the displacement
    /// `delta * cell_size` in metres, whose shift is exactly `delta` cells on any frame.
    fn predict_cells(&mut self, delta: [i64; D]) -> Result<()> {
        let h = self.frame.cell_size();
        let v = Vector::<D>::from_fn(|a, _| delta[a] as f64 * h);
        let mut ks = std::mem::replace(
            &mut self.kernels,
            std::array::from_fn(|_| Kernel1d::empty()),
        );
        let r = self
            .kernels_in_cells(&v, |a| delta[a] as f64, &mut ks)
            .and_then(|()| self.move_by(&ks));
        self.kernels = ks;
        r
    }

    /// The motion update by the kernels `ks` (of [`Self::kernels_into`]).
    fn move_by(&mut self, ks: &[Kernel1d; D]) -> Result<()> {
        if ks.iter().all(|k| k.is_whole_shift() && k.start == 0) {
            return Ok(());
        }
        let g = self.frame.grid();
        let direct =
            if ks.iter().all(Kernel1d::is_whole_shift) && self.config.boundary == Boundary::Drop {
                let delta = std::array::from_fn(|a| ks[a].start);
                motion::shift_into(g, &self.mass, &mut self.scratch, delta)?;
                Some(self.scratch.iter().sum())
            } else if ks.iter().all(|k| k.taps.len() <= self.config.fft_taps) {
                self.apply_direct(ks)
            } else {
                None
            };
        let mut z = match direct {
            Some(z) => z,
            None => {
                self.scratch.copy_from_slice(&self.mass);
                for (axis, k) in ks.iter().enumerate() {
                    self.apply_axis(axis, k);
                }
                self.scratch.iter().sum()
            }
        };
        if self.has_obstacles() {
            // Measured motion on a map: mass landing on an obstacle is impossible.
            self.map.clear_occupied(&mut self.scratch);
            z = self.scratch.iter().sum();
        }
        self.commit(z, 0.0, EvidenceSource::Motion)
    }

    /// Multiplies the belief by a per-cell likelihood (x fastest, finite, non-negative): the
    /// linear fast path of [`BayesFilter::update_log_likelihood`].
    pub fn update_likelihoods(&mut self, likelihood: &[f64]) -> Result<()> {
        let ln_z = haptic_core::logspace::bayes_rule(&self.mass, &mut self.scratch, likelihood)?;
        self.prune_and_swap(ln_z);
        Ok(())
    }

    /// Multiplies the belief by `exp(logs[i])` per cell (x fastest) and renormalises: the
    /// slice form of [`BayesFilter::update_log_likelihood`], for log-likelihoods computed
    /// ahead (such as those of a
    /// [`FeatureField`](haptic_core::sensing::FeatureField)). Given the values that
    /// method evaluates at the cell centres it gives the same posterior and evidence, bit for
    /// bit; [`PointMassFilter::update_likelihoods`] is the faster linear form, equal to
    /// rounding.
    ///
    /// Errors as [`BayesFilter::update_log_likelihood`], and `logs` not one value per cell
    /// ([`Error::ShapeMismatch`]); the belief is then unchanged.
    pub fn update_log_likelihoods(&mut self, logs: &[f64]) -> Result<()> {
        let (z, max) = haptic_core::logspace::weigh_log_slice(&self.mass, logs, &mut self.scratch)?;
        self.commit(z, max, EvidenceSource::Measurement)
    }
}

impl<const D: usize> Belief<D> for PointMassFilter<D> {
    /// A world point: the centre of a cell.
    type State = Point<D>;

    fn frame(&self) -> GridFrame<D> {
        self.frame
    }

    /// The centre of the most probable cell.
    fn map_estimate(&self) -> Point<D> {
        let g = self.frame.grid();
        self.frame
            .world_from_cell(g.cell_inside(haptic_core::argmax(&self.mass)))
    }

    fn entropy(&self) -> f64 {
        haptic_core::logspace::entropy(&self.mass)
    }

    fn log_evidence(&self) -> f64 {
        self.log_evidence
    }

    // Cannot fail: the mass is the validated prior or non-negative finite values divided by
    // their positive finite sum (`commit`), so it is finite, non-negative, with a positive entry.
    fn marginal(&self) -> GridMarginal<D> {
        GridMarginal::from_weights(self.frame.grid(), self.mass.to_vec())
            .expect("the filter's mass is always normalised and non-empty")
    }
}

/// A localisation filter is a SLAM belief with no objects, so generic SLAM code can drive it.
impl<const D: usize> SlamBelief<D> for PointMassFilter<D> {
    fn num_objects(&self) -> usize {
        0
    }

    fn object_marginal(&self, index: usize) -> Result<GridMarginal<D>> {
        Err(Error::NoSuchObject { index, count: 0 })
    }
}

impl<const D: usize> BayesFilter<D> for PointMassFilter<D> {
    /// A measured displacement in metres, in the world frame.
    type Control = Vector<D>;
    /// Any measurement model over world points, evaluated at the cell centres.
    type Measurement = dyn LogLikelihood<Point<D>> + Sync;

    /// Shifts the belief by `v` and blurs it (see the crate docs). On a map
    /// ([`PointMassFilter::with_map`]) the mass that lands on an occupied cell is dropped, like
    /// the mass carried off the grid (a measured displacement: the robot did move by `v`, so
    /// those hypotheses are impossible; [`PointMassFilter::predict_commanded`] is the commanded
    /// form). Errors: a displacement that is not finite or noise too wide
    /// ([`PointMassFilter::kernels`]), or a move that carries every hypothesis off the grid or
    /// into obstacles ([`Error::ZeroEvidence`]); the belief is then unchanged.
    fn predict(&mut self, v: &Vector<D>) -> Result<()> {
        // The kernels' tap buffers are kept across updates: taken out for this one.
        let mut ks = std::mem::replace(
            &mut self.kernels,
            std::array::from_fn(|_| Kernel1d::empty()),
        );
        let r = self
            .kernels_into(v, &mut ks)
            .and_then(|()| self.move_by(&ks));
        self.kernels = ks;
        r
    }

    fn update(&mut self, model: &Self::Measurement) -> Result<()> {
        self.update_log_likelihood(model)
    }

    /// Multiplies the belief by `exp(likelihood(cell centre))` and renormalises. `-inf` marks an
    /// impossible cell; NaN or `+inf` is rejected; log-likelihoods are shifted by their maximum
    /// over the belief's support before exponentiating.
    fn update_log_likelihood<L>(&mut self, likelihood: &L) -> Result<()>
    where
        L: LogLikelihood<Point<D>> + Sync + ?Sized,
    {
        let frame = self.frame;
        let g = frame.grid();
        let (h, origin) = (frame.cell_size(), frame.origin());
        let logs = &mut self.scratch;
        // Walk the grid line by line: one point per line, its x advanced cell by cell.
        g.for_each_line(|start, outer| {
            let mut p = frame.world_from_cell(Cell(outer));
            for (x, l) in logs[start..start + g.width()].iter_mut().enumerate() {
                p[0] = origin[0] + (x as f64 + 0.5) * h;
                *l = likelihood.log_likelihood(&p);
            }
        });
        let (z, max) = haptic_core::logspace::weigh_logs_in_place(&self.mass, &mut self.scratch)?;
        self.commit(z, max, EvidenceSource::Measurement)
    }
}

/// A scenario's step on the filter's frame: the whole-cell move (`delta * cell_size` metres,
/// an exact shift, blurred as [`BayesFilter::predict`] blurs), the move's noise kernel
/// ([`PointMassFilter::apply_noise_kernel`]), then the wall readings by `sensor`, weighed in
/// log space ([`wall_log_likelihood`]) so that products of tiny probabilities do not underflow.
/// The filter tracks no objects: a reading with contact entries is [`Error::ShapeMismatch`].
///
/// On a map ([`PointMassFilter::with_map`]), or for a commanded move, the step follows the
/// map's rules under the move's [`MotionModel`], as the grid backends do
/// ([`motion::apply_move_on`]): measured, a hypothesis whose destination (after the shift,
/// and after each noise offset) is outside the grid or occupied is dropped; commanded, unit
/// steps x first, then y, then z, a blocked step not taken, nothing dropped. The walls are read
/// against the obstacles too ([`wall_log_likelihood_on`]). With the default configuration (no
/// blur) this is the grid backends' step exactly; a configuration that blurs blurs the shift
/// first ([`BayesFilter::predict`] or [`PointMassFilter::predict_commanded`]), then applies
/// the kernel under the move's model. A measured step on an empty map is the step above, bit
/// for bit.
///
/// With the default configuration (no blur) on the unit frame of a scenario's grid, this is
/// the exact filter of the scenario format for the agent alone, `haptic replay --backend pmf`:
///
/// ```
/// # #[cfg(feature = "serde")] {
/// use haptic_core::GridFrame;
/// use haptic_core::scenario::Scenario;
/// use haptic_pmf::{PmfConfig, PointMassFilter};
///
/// let s = Scenario::<2>::from_json(r#"{"grid": {"width": 3, "height": 1}, "agent_prior": "uniform",
///   "sensor": {"radius": 0, "p_detect": 1.0, "p_false": 0.0},
///   "steps": [{"move": [1, 0], "walls": [null, true, null, null]}]}"#)?;
/// let frame = GridFrame::unit(s.grid());
/// let mut f = PointMassFilter::new(frame, s.agent_prior().clone(), PmfConfig::default())?;
/// let out = s.replay(&mut f, false)?;
/// assert_eq!(out.last.agent, vec![vec![0.0, 0.0, 1.0]]);
/// # }
/// # Ok::<(), haptic_core::Error>(())
/// ```
impl<const D: usize> ScenarioStep<D> for PointMassFilter<D> {
    fn apply_step(&mut self, step: &Step<D>, sensor: ContactSensor) -> Result<()> {
        step.reading.ensure_objects(0)?;
        let mv = &step.motion;
        if self.has_obstacles() || mv.model == MotionModel::Commanded {
            let c = self.config;
            if c.sigma0 == 0.0 && c.k == 0.0 {
                self.apply_grid_move(mv)?;
            } else {
                self.apply_blurred_grid_move(mv)?;
            }
            if !step.reading.walls.is_empty() {
                let walls =
                    wall_log_likelihood_on(sensor, self.frame, &self.map, &step.reading.walls);
                self.update_log_likelihood(&walls)?;
            }
            return Ok(());
        }
        self.predict_cells(step.motion.delta)?;
        if let Some(k) = &step.motion.noise {
            self.apply_noise_kernel(k)?;
        }
        if !step.reading.walls.is_empty() {
            let walls = wall_log_likelihood(sensor, self.frame, &step.reading.walls);
            self.update_log_likelihood(&walls)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::{Cell, Grid, Grid1, Grid2, Grid3, Point3, Vector3};

    /// A small deterministic generator (xorshift64*), uniform in `[0, 1)`.
    pub(crate) struct Rng(pub(crate) u64);

    impl Rng {
        pub(crate) fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
        }

        /// Uniform in `0..n`.
        pub(crate) fn below(&mut self, n: usize) -> usize {
            ((self.next() * n as f64) as usize).min(n - 1)
        }
    }

    pub(crate) fn random_prior<const D: usize>(r: &mut Rng, grid: Grid<D>) -> GridMarginal<D> {
        let w = (0..grid.len()).map(|_| r.next() + 0.01).collect();
        GridMarginal::from_weights(grid, w).unwrap()
    }

    #[test]
    fn a_1d_corridor_filters() {
        let grid = Grid1::new(20).unwrap();
        let frame = GridFrame::new(grid, 0.5, Point::<1>::new(-1.0)).unwrap();
        let prior = GridMarginal::uniform_box(grid, Cell::at([0]), Cell::at([9])).unwrap();
        let config = PmfConfig {
            sigma0: 0.25,
            ..PmfConfig::default()
        };
        let mut f = PointMassFilter::new(frame, prior, config).unwrap();
        f.predict(&Vector::<1>::new(2.5)).unwrap(); // five cells right
        let mean = f.marginal().mean()[0];
        assert!((mean - 9.5).abs() < 1e-9, "{mean}");
        // "I am past x = 5 m": cells 12 and up (centres 5.25 m and up).
        f.update_log_likelihood(&|p: &Point<1>| if p.x > 5.0 { 0.0 } else { f64::NEG_INFINITY })
            .unwrap();
        assert!(f.map_estimate().x > 5.0);
        assert!(f.mass()[..12].iter().all(|&p| p == 0.0));
        assert!((f.mass().iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn likelihoods_are_evaluated_at_cell_centres_in_3d() {
        let grid = Grid3::new(4, 3, 5).unwrap();
        let frame = GridFrame::new(grid, 0.01, Point3::new(0.1, -0.2, 0.5)).unwrap();
        let prior = random_prior(&mut Rng(3), grid);
        let mut f = PointMassFilter::new(frame, prior.clone(), PmfConfig::default()).unwrap();
        let model = |p: &Point3| -(p - Point3::new(0.12, -0.19, 0.53)).norm_squared() * 1e4;
        f.update(&model).unwrap();
        let post: Vec<f64> = grid
            .cells()
            .map(|c| prior.at(c) * model(&frame.world_from_cell(c)).exp())
            .collect();
        let post = GridMarginal::from_weights(grid, post).unwrap();
        let d = f.mass().iter().zip(post.mass()).map(|(a, b)| (a - b).abs());
        assert!(d.fold(0.0, f64::max) < 1e-14);
        let z: f64 = grid
            .cells()
            .map(|c| prior.at(c) * model(&frame.world_from_cell(c)).exp())
            .sum();
        assert!((f.log_evidence() - z.ln()).abs() < 1e-12);
        assert_eq!(
            f.map_estimate(),
            frame.world_from_cell(f.marginal().map_cell())
        );
        assert_eq!(f.compress().map, f.map_estimate());
        assert_eq!(f.num_objects(), 0);
        assert!(matches!(
            f.object_marginal(0),
            Err(Error::NoSuchObject { index: 0, count: 0 })
        ));
    }

    #[test]
    fn log_likelihoods_by_slice_are_the_per_cell_update() {
        let grid = Grid3::new(5, 4, 3).unwrap();
        let frame = GridFrame::new(grid, 0.02, Point3::new(-0.03, 0.01, 0.2)).unwrap();
        let prior = random_prior(&mut Rng(11), grid);
        let mut by_point = PointMassFilter::new(frame, prior, PmfConfig::default()).unwrap();
        by_point
            .predict(&Vector3::new(0.013, -0.004, 0.02))
            .unwrap();
        let mut by_slice = by_point.clone();
        // Impossible cells, and log-likelihoods far below zero (the shift by the maximum).
        let model = |p: &Point3| {
            if p.x < 0.0 {
                f64::NEG_INFINITY
            } else {
                -900.0 - (p - Point3::new(0.02, 0.05, 0.23)).norm_squared() * 1e4
            }
        };
        let logs: Vec<f64> = grid
            .cells()
            .map(|c| model(&frame.world_from_cell(c)))
            .collect();
        by_point.update_log_likelihood(&model).unwrap();
        by_slice.update_log_likelihoods(&logs).unwrap();
        assert_eq!(by_point.mass(), by_slice.mass());
        assert_eq!(by_point.log_evidence(), by_slice.log_evidence());
        assert!(by_slice.mass()[0] == 0.0 && by_slice.log_evidence() < -800.0);
        // Failures leave the belief as it was.
        let (mass, ev) = (by_slice.mass().to_vec(), by_slice.log_evidence());
        assert!(matches!(
            by_slice.update_log_likelihoods(&logs[1..]),
            Err(Error::ShapeMismatch { .. })
        ));
        let mut bad = logs.clone();
        bad[7] = f64::NAN;
        assert!(matches!(
            by_slice.update_log_likelihoods(&bad),
            Err(Error::InvalidLikelihood { index: 7, .. })
        ));
        assert!(matches!(
            by_slice.update_log_likelihoods(&vec![f64::NEG_INFINITY; grid.len()]),
            Err(Error::ZeroEvidence { .. })
        ));
        assert!(by_slice.mass() == &mass[..] && by_slice.log_evidence() == ev);
    }

    #[test]
    fn failures_leave_the_belief_as_it_was() {
        let grid = Grid3::new(5, 4, 3).unwrap();
        let prior = random_prior(&mut Rng(9), grid);
        let config = PmfConfig {
            sigma0: 0.5,
            k: 0.1,
            ..PmfConfig::default()
        };
        let mut f = PointMassFilter::new(GridFrame::unit(grid), prior.clone(), config).unwrap();
        f.predict(&Vector3::new(0.3, 0.2, -0.4)).unwrap();
        let (mass, ev) = (f.mass().to_vec(), f.log_evidence());
        let unchanged = |f: &PointMassFilter<3>| f.mass() == &mass[..] && f.log_evidence() == ev;
        assert!(matches!(
            f.predict(&Vector3::new(f64::NAN, 0.0, 0.0)),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(unchanged(&f));
        assert!(matches!(
            f.predict(&Vector3::new(0.0, 0.0, 9.0)),
            Err(Error::ZeroEvidence { .. })
        ));
        assert!(unchanged(&f));
        // A move so long that its noise would span more cells than any kernel may.
        assert!(matches!(
            f.predict(&Vector3::new(1e300, 0.0, 0.0)),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(unchanged(&f));
        assert!(matches!(
            f.update_log_likelihood(&|p: &Point3| if p.x > 2.0 { f64::NAN } else { 0.0 }),
            Err(Error::InvalidLikelihood { .. })
        ));
        assert!(matches!(
            f.update_log_likelihood(&|_: &Point3| f64::INFINITY),
            Err(Error::InvalidLikelihood { .. })
        ));
        assert!(matches!(
            f.update_log_likelihood(&|_: &Point3| f64::NEG_INFINITY),
            Err(Error::ZeroEvidence { .. })
        ));
        assert!(f.update_likelihoods(&vec![1.0; grid.len() - 1]).is_err());
        assert!(f.update_likelihoods(&vec![-1.0; grid.len()]).is_err());
        assert!(f.update_likelihoods(&vec![0.0; grid.len()]).is_err());
        assert!(unchanged(&f));
        let k = NoiseKernel::<3>::from_weights(&[1.0 / 27.0; 27]).unwrap();
        let one = GridMarginal::delta(grid, Cell::at([0, 0, 0])).unwrap();
        let mut g = PointMassFilter::new(GridFrame::unit(grid), one, config).unwrap();
        g.apply_noise_kernel(&k).unwrap();
        // From the corner, 8 of the 27 displacements stay on the grid.
        assert!((g.log_evidence() - (8.0f64 / 27.0).ln()).abs() < 1e-12);
        assert!((g.mass().iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_prior_on_another_grid_is_rejected() {
        // Bad configurations are checked in the integration suite; here the 3D grids.
        let grid = Grid3::new(2, 2, 2).unwrap();
        let other = GridMarginal::uniform(Grid3::new(2, 2, 3).unwrap());
        assert!(matches!(
            PointMassFilter::new(GridFrame::unit(grid), other, PmfConfig::default()),
            Err(Error::GridMismatch { .. })
        ));
    }
    /// The motion update of `prior` by the unclipped kernel, tap by tap.
    fn reference_1d(prior: &[f64], k: &Kernel1d, boundary: Boundary) -> (Vec<f64>, f64) {
        let n = prior.len() as i64;
        let mut out = vec![0.0; prior.len()];
        for (i, &p) in prior.iter().enumerate() {
            for (t, &w) in k.taps.iter().enumerate() {
                let to = i as i64 + k.start + t as i64;
                let to = match boundary {
                    Boundary::Drop if !(0..n).contains(&to) => continue,
                    Boundary::Drop => to,
                    Boundary::Clamp => to.clamp(0, n - 1),
                };
                out[to as usize] += p * w;
            }
        }
        let z: f64 = out.iter().sum();
        out.iter_mut().for_each(|v| *v /= z);
        (out, z.ln())
    }

    #[test]
    fn kernels_wider_than_the_grid_are_clipped_exactly() {
        let cases = [
            (3.0, 0.3),
            (3.0, -7.5),
            (2e4, 1.0),
            (0.5, 40.25),
            (0.0, -9.5),
        ];
        for n in [1, 5] {
            let grid = Grid1::new(n).unwrap();
            let frame = GridFrame::new(grid, 1.0, Point::<1>::new(0.0)).unwrap();
            let prior = random_prior(&mut Rng(7), grid);
            for boundary in [Boundary::Drop, Boundary::Clamp] {
                for (sigma0, v) in cases {
                    let config = PmfConfig {
                        sigma0,
                        boundary,
                        fft_taps: 4,
                        ..PmfConfig::default()
                    };
                    let mut f = PointMassFilter::new(frame, prior.clone(), config).unwrap();
                    let ks = f.kernels(&Vector::<1>::new(v)).unwrap();
                    assert!(ks[0].taps.len() < 2 * n, "{} taps", ks[0].taps.len());
                    let reach = n as f64 + 4.0 * sigma0 + 3.0;
                    let full =
                        Kernel1d::shift_and_blur(v.clamp(-reach, reach), sigma0, 4.0).unwrap();
                    let (exact, ev) = reference_1d(prior.mass(), &full, boundary);
                    let case = format!("n {n} {boundary:?} sigma {sigma0} v {v}");
                    match f.predict(&Vector::<1>::new(v)) {
                        Ok(()) => {
                            for (a, b) in f.mass().iter().zip(&exact) {
                                assert!((a - b).abs() < 1e-12, "{case}");
                            }
                            let d = (f.log_evidence() - ev).abs();
                            assert!(d < 1e-12 * ev.abs().max(1.0), "{case}: {d}");
                        }
                        Err(e) => {
                            assert!(exact.iter().all(|p| p.is_nan()), "{case}: {e}");
                            assert_eq!(f.mass(), prior.mass());
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn fft_motion_never_leaves_negative_mass() {
        // FFT rounding once left masses of about -1e-30 here, and `marginal` panicked on them.
        let grid = Grid2::new(24, 20).unwrap();
        let frame = GridFrame::unit(grid);
        let prior = random_prior(&mut Rng(3), grid);
        for (fft_taps, sigma0) in [(1, 0.3), (2, 0.35), (1, 0.4)] {
            let config = PmfConfig {
                sigma0,
                fft_taps,
                ..PmfConfig::default()
            };
            let mut f = PointMassFilter::new(frame, prior.clone(), config).unwrap();
            for step in 0..20 {
                f.predict(&Vector::<2>::new(0.7, -0.45)).unwrap();
                assert!(f.mass().iter().all(|&p| p >= 0.0), "step {step}");
            }
            let m = f.marginal();
            assert!((m.mass().iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn huge_truncation_or_growth_is_an_error_not_a_panic() {
        let grid = Grid1::new(3).unwrap();
        let frame = GridFrame::unit(grid);
        let prior = GridMarginal::uniform(grid);
        for truncate in [1e300, f64::INFINITY, f64::NAN, 0.0, 40.5] {
            let config = PmfConfig {
                sigma0: 0.5,
                truncate,
                ..PmfConfig::default()
            };
            assert!(PointMassFilter::new(frame, prior.clone(), config).is_err());
        }
        let config = PmfConfig {
            sigma0: 0.5,
            truncate: PmfConfig::MAX_TRUNCATE,
            ..PmfConfig::default()
        };
        let mut f = PointMassFilter::new(frame, prior.clone(), config).unwrap();
        f.predict(&Vector::<1>::new(1.0)).unwrap();
        assert!(f.kernels(&Vector::<1>::new(1.0)).unwrap()[0].taps.len() <= 5);
        for k in [1e300, f64::MAX] {
            let config = PmfConfig {
                k,
                ..PmfConfig::default()
            };
            let mut f = PointMassFilter::new(frame, prior.clone(), config).unwrap();
            assert!(f.kernels(&Vector::<1>::new(1.0)).is_err());
            assert!(matches!(
                f.predict(&Vector::<1>::new(1.0)),
                Err(Error::InvalidParameter { .. })
            ));
            assert_eq!(f.mass(), prior.mass());
            assert_eq!(f.log_evidence(), 0.0);
        }
    }

    /// A scenario's step moves by whole cells exactly on any frame: on cells of 0.1 m (where
    /// `3 * 0.1 / 0.1` is not 3 in `f64`) as on unit cells, bit for bit.
    #[test]
    fn scenario_steps_shift_by_whole_cells_on_any_frame() {
        use haptic_core::{GridMove, Point2, Reading};
        let grid = Grid2::new(8, 2).unwrap();
        let prior = GridMarginal::uniform_box(grid, Cell::new(0, 0), Cell::new(2, 1)).unwrap();
        let sensor = ContactSensor::new(0, 0.9, 0.1).unwrap();
        let step = Step {
            motion: GridMove::shift(3, 0),
            reading: Reading::walls([None, None, Some(true), None]),
        };
        let run = |frame| {
            let mut f = PointMassFilter::new(frame, prior.clone(), PmfConfig::default()).unwrap();
            f.apply_step(&step, sensor).unwrap();
            f
        };
        let unit = run(GridFrame::unit(grid));
        let fine = run(GridFrame::new(grid, 0.1, Point2::new(-1.0, 2.0)).unwrap());
        assert_eq!(fine.mass(), unit.mass());
        assert_eq!(fine.log_evidence(), unit.log_evidence());
        // Cells 3..=5 of the bottom row (the y_min wall felt: 0.9 against 0.1).
        let mut want = [0.0; 16];
        want[3..6].fill(0.3);
        want[11..14].fill(0.1 / 3.0);
        for (m, w) in unit.mass().iter().zip(want) {
            assert!((m - w).abs() < 1e-15, "{:?}", unit.mass());
        }
        // A reading of an object is refused, the filter unchanged.
        let mut f = unit.clone();
        let contact = Step {
            motion: GridMove::shift(0, 0),
            reading: Reading::contacts(vec![Some(true)]),
        };
        let err = f.apply_step(&contact, sensor).unwrap_err();
        assert!(matches!(err, Error::ShapeMismatch { .. }), "{err}");
        assert_eq!(f.mass(), unit.mass());
    }
}
