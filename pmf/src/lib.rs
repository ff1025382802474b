//! # haptic-pmf
//!
//! The point-mass filter (PMF) of the thesis's chapter 4 (section 4.4.1; Bergman, 1999): a grid
//! of cells holding probabilities, whose motion update moves the belief by a measured continuous
//! displacement `v` and blurs it with a Gaussian kernel of covariance
//! `Sigma = sigma0^2 I + k |v| I`, and whose measurement update multiplies a likelihood
//! evaluated at the cell centres.
//!
//! ```
//! use haptic_core::{BayesFilter, Belief, Cell, Grid2, GridFrame, GridMarginal, Point2};
//! use haptic_pmf::{PmfConfig, PointMassFilter};
//!
//! // 1 cm cells on a 40 x 30 cm plate; the plug starts somewhere in the left half.
//! let frame = GridFrame::new(Grid2::new(40, 30)?, 0.01, Point2::new(0.0, 0.0))?;
//! let prior = GridMarginal::uniform_box(frame.grid(), Cell::new(0, 0), Cell::new(19, 29))?;
//! let config = PmfConfig { sigma0: 0.002, k: 0.001, ..PmfConfig::default() };
//! let mut pmf = PointMassFilter::new(frame, prior, config)?;
//!
//! pmf.predict(&Point2::new(0.105, 0.0))?; // moved 10.5 cm right: a sub-cell shift and a blur
//! // "I touch the right edge" (x >= 0.3 m), believed with 90% reliability:
//! let right_edge = |p: &Point2| if p.x >= 0.3 { 0.9f64.ln() } else { 0.1f64.ln() };
//! pmf.update(&right_edge)?;
//! assert!(pmf.map_estimate().x >= 0.3);
//! assert!((pmf.marginal().mass().iter().sum::<f64>() - 1.0).abs() < 1e-12);
//! # Ok::<(), haptic_core::Error>(())
//! ```
//!
//! ## Motion update
//! Per axis, the displacement in cells `u = v / cell_size` is split into whole and fractional
//! parts; the fractional part is a linear interpolation between the two nearest whole shifts
//! (exact for whole-cell displacements). It is convolved with the sampled Gaussian (standard
//! deviation `sqrt(Sigma) / cell_size` cells, truncated at `floor(truncate * sigma + 0.5)` cells
//! like `scipy.ndimage.gaussian_filter`, normalised) into one 1D kernel, applied separably along
//! rows and then columns. Kernels longer than [`PmfConfig::fft_taps`] are applied by FFT line
//! convolution (`realfft`), chosen automatically. Mass carried past the edge is dropped (the
//! edges are walls; the lost mass is evidence) or kept at the edge cell ([`Boundary`]).
//!
//! ## Exactness
//! The filter is the exact Bayes filter of its own model: the discretised motion kernel above
//! and likelihoods evaluated at cell centres. With a whole-cell displacement and no blur it
//! equals `haptic_histogram::HistogramFilter` cell for cell; with a kernel it equals the direct
//! 2D convolution with the product kernel to 1e-12 (both checked by the test suite). As a model
//! of a continuous state it approximates: the state is resolved to one cell, and a sub-cell shift
//! by interpolation adds a little spread (variance `f (1 - f)` cells² for a fractional part `f`).
//! The optional truncation ([`PmfConfig::prune_below`], off by default) zeroes cells below a
//! fraction of the largest one after each step, which makes the filter approximate.
//!
//! The entropy is Shannon's over cells (nats), as for every grid backend.
//!
//! ## Speed
//! One motion update is a single fused pass: per output row, the column taps are gathered into
//! a zero-padded row that stays in L1, and the row taps are gathered from it into the output,
//! up to eight taps per pass over a row. Measured on one core of
//! the reference machine (`benches/pmf.rs`, `benches/REPORT.md`), shift (-0.6, 1.35) cells and
//! sigma 1.5 cells: 0.24 / 1.0 / 4.5 ms on 256² / 512² / 1024² grids, 8.8-10.5x faster than
//! `scipy.ndimage.shift` + `gaussian_filter` measured in the same session.

mod kernel;

use haptic_core::{
    BayesFilter, Belief, Error, EvidenceSource, GridFrame, GridMarginal, LogLikelihood,
    NoiseKernel, Point2, Result, SlamBelief, motion, try_zeroed,
};

pub use kernel::{Boundary, Kernel1d};

use kernel::{FftLine, FftPlans, LineScratch, SeparableScratch, apply_separable};

/// Parameters of a [`PointMassFilter`], validated at construction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PmfConfig {
    /// Standard deviation of the motion noise at rest, in metres.
    pub sigma0: f64,
    /// Growth of the noise variance with the displacement: `Sigma = sigma0^2 + k |v|` (m²/m).
    pub k: f64,
    /// Kernel radius in standard deviations (4, as scipy's `gaussian_filter`).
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
        if !(self.truncate.is_finite() && self.truncate > 0.0) {
            return bad("truncate", "must be positive and finite");
        }
        if let Some(p) = self.prune_below
            && !(p.is_finite() && (0.0..1.0).contains(&p))
        {
            return bad("prune_below", "must lie in [0, 1)");
        }
        Ok(())
    }
}

/// The point-mass filter (see the crate docs).
#[derive(Clone, Debug)]
pub struct PointMassFilter {
    frame: GridFrame,
    config: PmfConfig,
    mass: Vec<f64>,
    scratch: Vec<f64>,
    scratch2: Vec<f64>,
    separable: SeparableScratch,
    plans: FftPlans,
    lines: LineScratch,
    log_evidence: f64,
}

impl PointMassFilter {
    /// A filter on `frame` starting from `prior` (which must lie on the frame's grid).
    pub fn new(frame: GridFrame, prior: GridMarginal, config: PmfConfig) -> Result<Self> {
        config.validate()?;
        frame.grid().ensure_same(&prior.grid())?;
        let n = frame.grid().len();
        Ok(PointMassFilter {
            frame,
            config,
            mass: prior.into_mass(),
            scratch: try_zeroed(n, "PMF scratch")?,
            scratch2: try_zeroed(n, "PMF scratch")?,
            separable: SeparableScratch::default(),
            plans: FftPlans::default(),
            lines: LineScratch::default(),
            log_evidence: 0.0,
        })
    }

    /// The frame.
    pub fn frame(&self) -> GridFrame {
        self.frame
    }

    /// The parameters.
    pub fn config(&self) -> PmfConfig {
        self.config
    }

    /// The normalised row-major masses.
    pub fn mass(&self) -> &[f64] {
        &self.mass
    }

    /// The 1D kernels (x, y) of a displacement `v` in metres.
    pub fn kernels(&self, v: Point2) -> (Kernel1d, Kernel1d) {
        let c = self.config;
        let var = c.sigma0 * c.sigma0 + c.k * v.norm();
        let sigma = var.sqrt() / self.frame.cell_size();
        let h = self.frame.cell_size();
        (
            Kernel1d::shift_and_blur(v.x / h, sigma, c.truncate),
            Kernel1d::shift_and_blur(v.y / h, sigma, c.truncate),
        )
    }

    /// Applies one axis's kernel to `scratch` (through `scratch2`): directly by the separable
    /// pass with the identity on the other axis, or by FFT line convolution.
    fn apply_axis(&mut self, k: &Kernel1d, along_rows: bool) {
        let g = self.frame.grid();
        let (w, h) = (g.width(), g.height());
        let boundary = self.config.boundary;
        if k.taps.len() <= self.config.fft_taps {
            let id = Kernel1d::identity();
            let (kx, ky) = if along_rows { (k, &id) } else { (&id, k) };
            let (inp, out) = (&self.scratch, &mut self.scratch2);
            apply_separable(kx, ky, w, h, boundary, inp, out, &mut self.separable);
        } else {
            let len = if along_rows { w } else { h };
            let line = FftLine::new(k, len, &mut self.plans);
            let LineScratch {
                inp,
                out,
                buf,
                spec,
            } = &mut self.lines;
            inp.resize(len, 0.0);
            out.resize(len, 0.0);
            let lines = if along_rows { h } else { w };
            let at = |l: usize, i: usize| if along_rows { l * w + i } else { i * w + l };
            for l in 0..lines {
                for (i, v) in inp.iter_mut().enumerate() {
                    *v = self.scratch[at(l, i)];
                }
                line.apply(inp, out, boundary, buf, spec);
                for (i, v) in out.iter().enumerate() {
                    self.scratch2[at(l, i)] = *v;
                }
            }
        }
        std::mem::swap(&mut self.scratch, &mut self.scratch2);
    }

    /// Renormalises the candidate in `scratch` and swaps it in, or leaves the belief as it was.
    fn commit(&mut self, z: f64, log_scale: f64, during: EvidenceSource) -> Result<()> {
        if !(z > 0.0 && z.is_finite()) {
            return Err(Error::ZeroEvidence { during });
        }
        let inv = 1.0 / z;
        self.scratch.iter_mut().for_each(|p| *p *= inv);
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
        self.log_evidence += z.ln() + log_scale;
        Ok(())
    }

    /// Applies the scenario format's 3x3 noise kernel (after a whole-cell move).
    pub fn apply_noise_kernel(&mut self, kernel: &NoiseKernel) -> Result<()> {
        if kernel.is_identity() {
            return Ok(());
        }
        motion::noise_into(self.frame.grid(), kernel, &self.mass, &mut self.scratch);
        let z = self.scratch.iter().sum();
        self.commit(z, 0.0, EvidenceSource::Motion)
    }

    /// Multiplies the belief by `exp(model.log_likelihood(cell centre))` and renormalises
    /// (any measurement model, borrowed or owned; [`BayesFilter::update`] calls this).
    /// `-inf` marks an impossible cell; NaN or `+inf` is rejected; log-likelihoods are shifted by
    /// their maximum over the belief's support before exponentiating.
    pub fn update_log_likelihood(&mut self, model: &dyn LogLikelihood<Point2>) -> Result<()> {
        let (frame, g) = (self.frame, self.frame.grid());
        let (z, max) =
            haptic_core::logspace::weigh_by_log_likelihood(&self.mass, &mut self.scratch, |i| {
                model.log_likelihood(&frame.world_from_cell(g.cell(i)))
            })?;
        self.commit(z, max, EvidenceSource::Measurement)
    }

    /// Multiplies the belief by a per-cell likelihood (row-major, finite, non-negative).
    pub fn update_likelihood(&mut self, likelihood: &[f64]) -> Result<()> {
        let z =
            haptic_core::logspace::weigh_by_likelihood(&self.mass, &mut self.scratch, likelihood)?;
        self.commit(z, 0.0, EvidenceSource::Measurement)
    }
}

impl Belief for PointMassFilter {
    type State = Point2;

    /// The centre of the most probable cell.
    fn map_estimate(&self) -> Point2 {
        let g = self.frame.grid();
        self.frame
            .world_from_cell(g.cell(haptic_core::argmax(&self.mass)))
    }

    fn entropy(&self) -> f64 {
        haptic_core::logspace::entropy(&self.mass)
    }

    fn log_evidence(&self) -> f64 {
        self.log_evidence
    }

    fn marginal(&self) -> GridMarginal {
        GridMarginal::from_weights(self.frame.grid(), self.mass.clone())
            .expect("the filter's mass is always normalised and non-empty")
    }
}

/// A localisation filter is a SLAM belief with no objects, so generic SLAM code (such as
/// [`haptic_core::scenario::Scenario::replay_with`]) can drive it.
impl SlamBelief for PointMassFilter {
    fn num_objects(&self) -> usize {
        0
    }

    fn object_marginal(&self, index: usize) -> Result<GridMarginal> {
        Err(Error::NoSuchObject { index, count: 0 })
    }
}

impl BayesFilter for PointMassFilter {
    /// A measured displacement in metres.
    type Control = Point2;
    /// Any measurement model over world points, evaluated at the cell centres.
    type Measurement = dyn LogLikelihood<Point2>;
    type Error = Error;

    fn predict(&mut self, v: &Point2) -> Result<()> {
        let (kx, ky) = self.kernels(v.ensure_finite("displacement")?);
        if kx.is_whole_shift() && ky.is_whole_shift() && kx.start == 0 && ky.start == 0 {
            return Ok(());
        }
        let g = self.frame.grid();
        let (fft_x, fft_y) = (
            kx.taps.len() > self.config.fft_taps,
            ky.taps.len() > self.config.fft_taps,
        );
        let z =
            if kx.is_whole_shift() && ky.is_whole_shift() && self.config.boundary == Boundary::Drop
            {
                motion::shift_into(g, &self.mass, &mut self.scratch, kx.start, ky.start);
                self.scratch.iter().sum()
            } else if !fft_x && !fft_y {
                let boundary = self.config.boundary;
                apply_separable(
                    &kx,
                    &ky,
                    g.width(),
                    g.height(),
                    boundary,
                    &self.mass,
                    &mut self.scratch,
                    &mut self.separable,
                )
            } else {
                self.scratch.copy_from_slice(&self.mass);
                self.apply_axis(&kx, true);
                self.apply_axis(&ky, false);
                self.scratch.iter().sum()
            };
        self.commit(z, 0.0, EvidenceSource::Motion)
    }

    fn update(&mut self, model: &dyn LogLikelihood<Point2>) -> Result<()> {
        self.update_log_likelihood(model)
    }
}
