//! Belief compression (thesis, section 3.4): a belief reduced to its most likely position
//! `x_map` and its uncertainty `U`, the [`BeliefFeatures`] a policy acts on.
//!
//! ## Particle beliefs
//! The weighted particles are summarised by a Gaussian mixture (eq. 3.4) whose components
//! start at the modes of the particle density; then `U` is the upper bound of the mixture's
//! differential entropy (eq. 3.5),
//! `H = sum_k pi_k (-ln pi_k + 0.5 ln((2 pi e)^D |Sigma_k|))`, and `x_map` the mean of the
//! heaviest component (eq. 3.6). [`Compressor::particles`] does it in four passes, none of
//! which allocates once the compressor is warm:
//!
//! 1. **Binning.** A grid of nodes of spacing `s = voxel_fraction * h` (`h` the bandwidth)
//!    covers the particles' bounding box (if that would take more than `max_voxels` nodes,
//!    `s` grows until it fits). Each particle's weight is spread linearly over the `2^D`
//!    nodes around it (for the density), and added to its voxel (for the mixture fit; a
//!    voxel is a block of whole nodes, about `h` a side, larger if there would be more than
//!    `max_fit_voxels`) together with its weighted offset and second moment.
//! 2. **Modes.** The binned weights are blurred by a separable Gaussian of standard deviation
//!    `h`, truncated at `3 h`: the Gaussian kernel density estimate on the nodes. Its local
//!    maxima (above `mode_threshold` times the largest value) are refined per axis by a
//!    parabola through the logarithm of the density (exact for a Gaussian peak). These are the
//!    points weighted mean-shift with a Gaussian kernel of bandwidth `h` converges to (the
//!    modes of that density estimate), found by a grid ascent instead of one hill climb per
//!    particle. Modes closer than `h / 2` to a denser one are merged into it, and the
//!    `max_modes` densest kept.
//! 3. **Mixture.** EM ([`em_iterations`](CompressConfig::em_iterations) steps, covariance
//!    floor added) on the occupied voxels as weighted points, initialised at the modes (every
//!    voxel assigned to its nearest mode, one M step, then EM). The one approximation: the
//!    responsibilities are those of each voxel's centroid, shared by all its particles;
//!    the M step is otherwise exact, as the within-voxel scatter of the particles is added to
//!    the covariances, so the fitted covariances do not shrink below the spread of the
//!    particles whatever the voxel size.
//! 4. **Features.** eq. 3.5 and eq. 3.6 on the mixture.
//!
//! ## Speed
//! Release build, one core of a shared two-core machine under a load of 3 to 4 (so these are
//! upper bounds), 2,000 weighted particles in 3D, `h = 5 cm`, default configuration, per call:
//! concentrated beliefs (one blob of 5 mm, an edge of 1 m, four corners of 1 cm) 0.10 to
//! 0.29 ms, spread over a 1 m x 0.8 m table surface 0.34 to 0.42 ms, spread through a
//! 1 m x 0.8 m x 0.3 m box 1.0 to 1.4 ms (eight broad components fitted on 512 voxels). The
//! binning pass costs about 50 ns a particle; the rest grows with the occupied volume.
//!
//! ## Grid beliefs
//! For a mass over the cells of a grid placed in the world by a [`GridFrame`] (side `c`),
//! `x_map` is the centre of the most probable cell (the lowest index among ties) and `U` is
//! the Shannon entropy of the masses plus `D ln c`: the differential entropy of the
//! piecewise-constant density, so that a grid belief and a particle belief of the same spread
//! give comparable `U`.
//!
//! ## Every backend
//! [`Compress`] is implemented by the particle filter (its particles' positions and weights),
//! the point-mass filter (on its frame, in metres), and the histogram filter, the joint
//! histogram and the MLMF (their agent marginals, in cell units: world = cell coordinates,
//! cell `c` covering `[c, c + 1)`, cell volume 1).

use crate::BeliefFeatures;
use crate::error::{Error, Result};
use crate::gmm::{Em, Gmm};
use haptic_core::{GridFrame, GridMarginal, Point, Vector};
use haptic_histogram::{HistogramFilter, JointHistogram};
use haptic_mlmf::MeasurementMemoryFilter;
#[cfg(feature = "particle")]
use haptic_particle::{ParticleFilter, ParticleState};
use haptic_pmf::PointMassFilter;
#[cfg(feature = "particle")]
use rand::Rng;
use std::f64::consts::{E, PI};

/// EM on the voxels stops early when the log-likelihood per unit weight gains less than this.
const EM_TOLERANCE: f64 = 1e-5;

/// The smallest [`CompressConfig::voxel_fraction`]: finer grids buy no accuracy and their
/// kernels grow as `1 / voxel_fraction` per axis.
pub const MIN_VOXEL_FRACTION: f64 = 0.05;

/// Parameters of the belief compression.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CompressConfig {
    /// The bandwidth `h` of the Gaussian kernel of the mode search, in metres (positive).
    pub bandwidth: f64,
    /// The most mixture components (at least 1).
    pub max_modes: usize,
    /// EM steps after the initialisation at the modes (at least 1).
    pub em_iterations: usize,
    /// Added to the diagonal of every covariance (square metres, positive).
    pub covariance_floor: f64,
    /// The node spacing of the binning grid as a fraction of the bandwidth (in
    /// `[MIN_VOXEL_FRACTION, 1]`).
    pub voxel_fraction: f64,
    /// The most nodes of the binning grid (at least `2^D`); a wider particle cloud gets a
    /// coarser grid.
    pub max_voxels: usize,
    /// The most voxels of the mixture fit (at least 1): a wide particle cloud is fitted on
    /// coarser voxels (their within-voxel scatter still enters the covariances).
    pub max_fit_voxels: usize,
    /// Local maxima of the density below this fraction of its largest value are not modes
    /// (in `[0, 1)`).
    pub mode_threshold: f64,
}

impl Default for CompressConfig {
    /// `h = 5 cm`, 8 modes, 3 EM steps, floor `1e-6 m^2` (1 mm standard deviation), nodes
    /// every `h`, at most 8192 nodes and 512 voxels, modes above 1/1000 of the peak.
    fn default() -> Self {
        CompressConfig {
            bandwidth: 0.05,
            max_modes: 8,
            em_iterations: 3,
            covariance_floor: 1e-6,
            voxel_fraction: 1.0,
            max_voxels: 8192,
            max_fit_voxels: 512,
            mode_threshold: 1e-3,
        }
    }
}

fn param(name: &'static str, reason: String) -> Error {
    Error::InvalidParameter { name, reason }
}

impl CompressConfig {
    /// Checks the ranges documented on the fields (for `D` dimensions).
    pub fn validate<const D: usize>(&self) -> Result<()> {
        if !(self.bandwidth.is_finite() && self.bandwidth > 0.0) {
            return Err(param(
                "bandwidth",
                format!("must be positive and finite, got {}", self.bandwidth),
            ));
        }
        if self.max_modes == 0 {
            return Err(param("max_modes", "must be at least 1".into()));
        }
        if self.em_iterations == 0 {
            return Err(param("em_iterations", "must be at least 1".into()));
        }
        if !(self.covariance_floor.is_finite() && self.covariance_floor > 0.0) {
            return Err(param(
                "covariance_floor",
                format!("must be positive and finite, got {}", self.covariance_floor),
            ));
        }
        if !(self.voxel_fraction >= MIN_VOXEL_FRACTION && self.voxel_fraction <= 1.0) {
            return Err(param(
                "voxel_fraction",
                format!(
                    "must be in [{MIN_VOXEL_FRACTION}, 1] (the kernel spans 3 / voxel_fraction \
                     nodes), got {}",
                    self.voxel_fraction
                ),
            ));
        }
        if D == 0 || self.max_voxels < (1usize << D.min(60)) {
            return Err(param(
                "max_voxels",
                format!("must be at least 2^{D}, got {}", self.max_voxels),
            ));
        }
        if self.max_fit_voxels == 0 {
            return Err(param("max_fit_voxels", "must be at least 1".into()));
        }
        if !(0.0..1.0).contains(&self.mode_threshold) {
            return Err(param(
                "mode_threshold",
                format!("must be in [0, 1), got {}", self.mode_threshold),
            ));
        }
        Ok(())
    }
}

/// The belief compression of section 3.4 (module docs), with its scratch buffers: once warm,
/// a call allocates nothing.
#[derive(Clone, Debug)]
pub struct Compressor<const D: usize> {
    config: CompressConfig,
    /// Neighbour offsets of the `3^D - 1` adjacent nodes.
    offsets: Vec<[isize; D]>,
    // The node grid of the last call.
    lo: [f64; D],
    spacing: f64,
    extent: [usize; D],
    stride: [usize; D],
    /// Nodes per side of a voxel of the mixture fit, and the voxel strides.
    coarse: usize,
    coarse_stride: [usize; D],
    density: Vec<f64>,
    blurred: Vec<f64>,
    kernel: Vec<f64>,
    slot: Vec<u32>,
    // Occupied voxels: node, mass, centroid, scatter.
    nodes: Vec<usize>,
    mass: Vec<f64>,
    points: Vec<f64>,
    scatter: Vec<f64>,
    candidates: Vec<(f64, [f64; D])>,
    modes: Vec<f64>,
    em: Em,
    fitted: bool,
}

impl<const D: usize> Compressor<D> {
    /// A compressor with a validated configuration.
    pub fn new(config: CompressConfig) -> Result<Self> {
        config.validate::<D>()?;
        let mut offsets = Vec::new();
        let total = 3usize.pow(D as u32);
        for code in 0..total {
            let mut o = [0isize; D];
            let mut c = code;
            for ok in o.iter_mut() {
                *ok = (c % 3) as isize - 1;
                c /= 3;
            }
            if o.iter().any(|&v| v != 0) {
                offsets.push(o);
            }
        }
        // Axis neighbours first: most nodes fail the local-maximum test on them.
        offsets.sort_by_key(|o| o.iter().filter(|&&v| v != 0).count());
        Ok(Compressor {
            config,
            offsets,
            lo: [0.0; D],
            spacing: 1.0,
            extent: [0; D],
            stride: [0; D],
            coarse: 1,
            coarse_stride: [0; D],
            density: Vec::new(),
            blurred: Vec::new(),
            kernel: Vec::new(),
            slot: Vec::new(),
            nodes: Vec::new(),
            mass: Vec::new(),
            points: Vec::new(),
            scatter: Vec::new(),
            candidates: Vec::new(),
            modes: Vec::new(),
            em: Em::default(),
            fitted: false,
        })
    }

    /// The configuration.
    pub fn config(&self) -> CompressConfig {
        self.config
    }

    /// Compresses weighted particles (positions in metres; weights finite, non-negative, not
    /// all zero, one per position; they need not be normalised).
    pub fn particles(
        &mut self,
        positions: &[Point<D>],
        weights: &[f64],
    ) -> Result<BeliefFeatures<D>> {
        self.particles_by(positions.len(), |i| positions[i], weights)
    }

    /// Compresses `n` weighted particles whose positions are given by `position(i)`.
    pub fn particles_by<F: Fn(usize) -> Point<D>>(
        &mut self,
        n: usize,
        position: F,
        weights: &[f64],
    ) -> Result<BeliefFeatures<D>> {
        self.fitted = false;
        let what = "belief compression";
        if weights.len() != n {
            return Err(Error::InvalidData {
                what,
                reason: format!("{} weights for {n} particles", weights.len()),
            });
        }
        // Bounding box and checks.
        let mut lo = [f64::INFINITY; D];
        let mut hi = [f64::NEG_INFINITY; D];
        let mut total = 0.0;
        for (i, &w) in weights.iter().enumerate() {
            if !(w.is_finite() && w >= 0.0) {
                return Err(Error::InvalidData {
                    what,
                    reason: format!("weight {i} is {w}"),
                });
            }
            if w == 0.0 {
                continue;
            }
            let p = position(i);
            for k in 0..D {
                if !p[k].is_finite() {
                    return Err(Error::InvalidData {
                        what,
                        reason: format!("particle {i} is at {:?}", p.coords.as_slice()),
                    });
                }
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
            total += w;
        }
        if !(total > 0.0 && total.is_finite()) {
            return Err(Error::InvalidData {
                what,
                reason: format!("the total particle weight is {total}"),
            });
        }
        if (0..D).any(|k| !(hi[k] - lo[k]).is_finite()) {
            return Err(Error::InvalidData {
                what,
                reason: format!("the particles span {lo:?} to {hi:?}, too wide to bin"),
            });
        }
        self.layout(lo, hi);
        self.bin(n, &position, weights, total);
        self.find_modes();
        self.fit_mixture()?;
        Ok(self.features())
    }

    /// Chooses the node grid for the box `[lo, hi]`.
    fn layout(&mut self, lo: [f64; D], hi: [f64; D]) {
        let mut s = self.config.voxel_fraction * self.config.bandwidth;
        loop {
            let mut cells = 1usize;
            for k in 0..D {
                let n = (((hi[k] - lo[k]) / s).floor() as usize).saturating_add(2);
                self.extent[k] = n;
                cells = cells.saturating_mul(n);
            }
            if cells <= self.config.max_voxels {
                break;
            }
            s *= (cells as f64 / self.config.max_voxels as f64)
                .powf(1.0 / D as f64)
                .max(1.01);
        }
        self.lo = lo;
        self.spacing = s;
        let mut stride = 1;
        for k in 0..D {
            self.stride[k] = stride;
            stride *= self.extent[k];
        }
        let cells = stride;
        // Voxels of about `h` a side, whole nodes, at most `max_fit_voxels` of them.
        let mut f = ((self.config.bandwidth / s).round() as usize).max(1);
        while (0..D)
            .map(|k| (self.extent[k] - 1) / f + 1)
            .fold(1usize, |a, b| a.saturating_mul(b))
            > self.config.max_fit_voxels
        {
            f += 1;
        }
        self.coarse = f;
        let mut coarse = 1;
        for k in 0..D {
            self.coarse_stride[k] = coarse;
            coarse *= (self.extent[k] - 1) / f + 1;
        }
        self.density.clear();
        self.density.resize(cells, 0.0);
        if self.slot.len() < cells {
            self.slot.resize(cells, u32::MAX);
        }
    }

    /// Linear binning into `density`; voxels of about `h` a side with their moments.
    fn bin<F: Fn(usize) -> Point<D>>(
        &mut self,
        n: usize,
        position: &F,
        weights: &[f64],
        total: f64,
    ) {
        let dd = D * D;
        self.nodes.clear();
        self.mass.clear();
        self.points.clear();
        self.scatter.clear();
        let s = self.spacing;
        let (f, inv_f, inv_s) = (self.coarse, 1.0 / self.coarse as f64, 1.0 / s);
        let half = 0.5 * (f - 1) as f64 * s;
        for (i, &w) in weights.iter().enumerate().take(n) {
            if w == 0.0 {
                continue;
            }
            let w = w / total;
            let p = position(i);
            let mut base = [0usize; D];
            let mut frac = [0.0; D];
            let mut near = 0usize;
            let mut offset = [0.0; D];
            for k in 0..D {
                // `t >= 0` (the box starts at the lowest particle): truncation is the floor,
                // without a call to `floor`.
                let t = ((p[k] - self.lo[k]) * inv_s).max(0.0);
                let i0 = (t as usize).min(self.extent[k] - 2);
                base[k] = i0;
                frac[k] = (t - i0 as f64).clamp(0.0, 1.0);
                let r = ((t * inv_f) as usize).min((self.extent[k] - 1) / f);
                near += r * self.coarse_stride[k];
                offset[k] = p[k] - (self.lo[k] + (f * r) as f64 * s + half);
            }
            for corner in 0..(1usize << D) {
                let mut idx = 0;
                let mut f = w;
                for k in 0..D {
                    if corner >> k & 1 == 1 {
                        idx += (base[k] + 1) * self.stride[k];
                        f *= frac[k];
                    } else {
                        idx += base[k] * self.stride[k];
                        f *= 1.0 - frac[k];
                    }
                }
                self.density[idx] += f;
            }
            let v = match self.slot[near] {
                u32::MAX => {
                    let v = self.nodes.len();
                    self.slot[near] = v as u32;
                    self.nodes.push(near);
                    self.mass.push(0.0);
                    self.points.extend_from_slice(&[0.0; D]);
                    self.scatter.resize(self.scatter.len() + dd, 0.0);
                    v
                }
                v => v as usize,
            };
            self.mass[v] += w;
            for a in 0..D {
                self.points[v * D + a] += w * offset[a];
                for b in 0..D {
                    self.scatter[v * dd + a * D + b] += w * offset[a] * offset[b];
                }
            }
        }
        // Centroids and central scatter; free the slots.
        for (v, &node) in self.nodes.iter().enumerate() {
            self.slot[node] = u32::MAX;
            let m = self.mass[v];
            let mut mean = [0.0; D];
            for (a, ma) in mean.iter_mut().enumerate() {
                *ma = self.points[v * D + a] / m;
            }
            for a in 0..D {
                for b in 0..D {
                    let sc = &mut self.scatter[v * dd + a * D + b];
                    *sc = (*sc - m * mean[a] * mean[b]).max(if a == b { 0.0 } else { f64::MIN });
                }
            }
            let mut rest = node;
            for a in (0..D).rev() {
                let c = rest / self.coarse_stride[a];
                rest %= self.coarse_stride[a];
                self.points[v * D + a] = self.lo[a] + (f * c) as f64 * s + half + mean[a];
            }
        }
    }

    /// The blurred density, its local maxima, refined and merged, into `modes`.
    fn find_modes(&mut self) {
        let h = self.config.bandwidth;
        let sigma = h / self.spacing;
        let radius = (3.0 * sigma).ceil() as usize;
        self.kernel.clear();
        self.kernel
            .extend((0..=radius).map(|j| (-0.5 * (j as f64 / sigma).powi(2)).exp()));
        let cells = self.density.len();
        self.blurred.clear();
        self.blurred.resize(cells, 0.0);
        for axis in 0..D {
            let (st, n) = (self.stride[axis], self.extent[axis]);
            // Line by line along the axis; empty lines stay empty.
            for outer in 0..cells / (n * st) {
                for inner in 0..st {
                    let base = outer * n * st + inner;
                    let line = |j: usize| base + j * st;
                    if (0..n).all(|j| self.density[line(j)] == 0.0) {
                        (0..n).for_each(|j| self.blurred[line(j)] = 0.0);
                        continue;
                    }
                    for c in 0..n {
                        let i = line(c);
                        let mut acc = self.kernel[0] * self.density[i];
                        for j in 1..=radius.min(c) {
                            acc += self.kernel[j] * self.density[i - j * st];
                        }
                        for j in 1..=radius.min(n - 1 - c) {
                            acc += self.kernel[j] * self.density[i + j * st];
                        }
                        self.blurred[i] = acc;
                    }
                }
            }
            std::mem::swap(&mut self.density, &mut self.blurred);
        }
        // `density` now holds the blurred density.
        let dens = &self.density;
        let peak = dens.iter().copied().fold(0.0, f64::max);
        let threshold = self.config.mode_threshold * peak;
        self.candidates.clear();
        let mut coord = [0usize; D];
        for (i, &v) in dens.iter().enumerate() {
            if i > 0 {
                // Advance the coordinates (x fastest).
                for (c, &e) in coord.iter_mut().zip(&self.extent) {
                    *c += 1;
                    if *c < e {
                        break;
                    }
                    *c = 0;
                }
            }
            if v <= threshold || v <= 0.0 {
                continue;
            }
            let is_max = self.offsets.iter().all(|o| {
                let mut j = i as isize;
                for k in 0..D {
                    let c = coord[k] as isize + o[k];
                    if c < 0 || c >= self.extent[k] as isize {
                        return true;
                    }
                    j += o[k] * self.stride[k] as isize;
                }
                let u = dens[j as usize];
                // Ties go to the lowest index.
                if (j as usize) < i { v > u } else { v >= u }
            });
            if !is_max {
                continue;
            }
            let mut pos = [0.0; D];
            for k in 0..D {
                let (c, st) = (coord[k], self.stride[k]);
                let mut delta = 0.0;
                if c > 0 && c + 1 < self.extent[k] {
                    let (a, b) = (dens[i - st], dens[i + st]);
                    if a > 0.0 && b > 0.0 {
                        let (la, l0, lb) = (a.ln(), v.ln(), b.ln());
                        let denom = la - 2.0 * l0 + lb;
                        if denom < 0.0 {
                            delta = (0.5 * (la - lb) / denom).clamp(-0.5, 0.5);
                        }
                    }
                }
                pos[k] = self.lo[k] + (c as f64 + delta) * self.spacing;
            }
            self.candidates.push((v, pos));
        }
        self.candidates.sort_by(|a, b| b.0.total_cmp(&a.0));
        self.modes.clear();
        let merge = (0.5 * h) * (0.5 * h);
        for (_, pos) in &self.candidates {
            if self.modes.len() / D >= self.config.max_modes {
                break;
            }
            let close = self.modes.chunks_exact(D).any(|m| {
                m.iter()
                    .zip(pos)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>()
                    < merge
            });
            if !close {
                self.modes.extend_from_slice(pos);
            }
        }
        if self.modes.is_empty() {
            // Only possible if every node is below the threshold: use the heaviest voxel.
            let v = haptic_core::argmax(&self.mass);
            self.modes
                .extend_from_slice(&self.points[v * D..(v + 1) * D]);
        }
    }

    fn fit_mixture(&mut self) -> Result<()> {
        let k = self.modes.len() / D;
        let n = self.mass.len();
        let floor = self.config.covariance_floor;
        self.em.reset(D, k, n);
        self.em.hard_init(
            &self.points,
            &self.mass,
            &self.modes,
            Some(&self.scatter),
            1.0,
            floor,
        )?;
        self.em.run(
            &self.points,
            &self.mass,
            Some(&self.scatter),
            1.0,
            self.config.em_iterations,
            EM_TOLERANCE,
            floor,
        )?;
        self.fitted = true;
        Ok(())
    }

    /// eq. 3.5 and eq. 3.6 on the fitted mixture.
    fn features(&self) -> BeliefFeatures<D> {
        let em = &self.em;
        let mut best = (f64::NEG_INFINITY, 0);
        let mut h = 0.0;
        let c = D as f64 * (2.0 * PI * E).ln();
        for (k, &p) in em.weights.iter().enumerate() {
            if p <= 0.0 {
                continue;
            }
            if p > best.0 {
                best = (p, k);
            }
            h += p * (-p.ln() + 0.5 * (c + em.log_dets[k]));
        }
        let k = best.1;
        BeliefFeatures {
            map: Point::<D>::from(Vector::<D>::from_column_slice(
                &em.means[k * D..(k + 1) * D],
            )),
            entropy: h,
        }
    }

    /// The mixture fitted by the last successful particle compression (for pictures).
    pub fn last_mixture(&self) -> Option<Gmm> {
        if self.fitted {
            Gmm::from_em(&self.em).ok()
        } else {
            None
        }
    }

    /// The modes found by the last particle compression (the initial means of its mixture).
    pub fn last_modes(&self) -> Vec<Point<D>> {
        self.modes
            .chunks_exact(D)
            .map(|m| Point::<D>::from(Vector::<D>::from_column_slice(m)))
            .collect()
    }

    /// Compresses a grid belief placed in the world by `frame` (module docs): errors if the
    /// marginal's grid is not the frame's.
    pub fn grid(
        &mut self,
        marginal: &GridMarginal<D>,
        frame: &GridFrame<D>,
    ) -> Result<BeliefFeatures<D>> {
        frame.grid().ensure_same(&marginal.grid())?;
        Ok(grid_features(marginal.mass(), frame))
    }
}

/// The upper bound eq. 3.5 of the differential entropy of a mixture (nats),
/// `sum_k pi_k (-ln pi_k + 0.5 ln((2 pi e)^d |Sigma_k|))`, components of zero weight left out.
pub fn entropy_upper_bound(gmm: &Gmm) -> f64 {
    let c = gmm.dim() as f64 * (2.0 * PI * E).ln();
    gmm.weights()
        .iter()
        .zip(gmm.log_determinants())
        .filter(|(p, _)| **p > 0.0)
        .map(|(p, ld)| p * (-p.ln() + 0.5 * (c + ld)))
        .sum()
}

/// `x_map` and `U` of normalised cell masses on `frame` (module docs).
fn grid_features<const D: usize>(mass: &[f64], frame: &GridFrame<D>) -> BeliefFeatures<D> {
    let cell = frame.grid().cell_inside(haptic_core::argmax(mass));
    BeliefFeatures {
        map: frame.world_from_cell(cell),
        entropy: grid_entropy(mass, frame),
    }
}

/// The differential entropy (nats) of a grid belief placed in the world by `frame`: the
/// Shannon entropy over cells plus the log of a cell's volume, `H = -sum_i p_i ln p_i + D ln h`
/// for cells of side `h`. `mass` holds normalised masses, one per cell of `frame`'s grid (the
/// `U` of [`Compressor::grid`], without the check that the grids agree).
///
/// ```
/// use haptic_core::{Grid2, GridFrame, Point2};
/// use haptic_policy::compress::grid_entropy;
///
/// // Uniform over 4 x 4 cells of 0.5 m: the entropy of a uniform density on 2 m x 2 m, ln 4.
/// let frame = GridFrame::new(Grid2::new(4, 4)?, 0.5, Point2::origin())?;
/// let h = grid_entropy(&[1.0 / 16.0; 16], &frame);
/// assert!((h - 4.0_f64.ln()).abs() < 1e-12);
/// # Ok::<(), haptic_core::Error>(())
/// ```
pub fn grid_entropy<const D: usize>(mass: &[f64], frame: &GridFrame<D>) -> f64 {
    haptic_core::logspace::entropy(mass) + D as f64 * frame.cell_size().ln()
}

/// A belief that can be compressed to [`BeliefFeatures`] by a [`Compressor`]: one call for
/// every backend (module docs).
pub trait Compress<const D: usize> {
    /// The most likely position and the uncertainty of the belief.
    fn compress_with(&self, c: &mut Compressor<D>) -> Result<BeliefFeatures<D>>;
}

/// The particles' positions ([`Position`](haptic_core::Position)) and weights, in the world frame
/// (feature `particle`).
#[cfg(feature = "particle")]
impl<S: ParticleState<D>, R: Rng, const D: usize> Compress<D> for ParticleFilter<S, R, D> {
    fn compress_with(&self, c: &mut Compressor<D>) -> Result<BeliefFeatures<D>> {
        let p = self.particles();
        c.particles_by(p.len(), |i| p[i].position(), self.weights())
    }
}

/// The mass on the filter's frame (metres).
impl<const D: usize> Compress<D> for PointMassFilter<D> {
    fn compress_with(&self, _c: &mut Compressor<D>) -> Result<BeliefFeatures<D>> {
        Ok(grid_features(self.mass(), &self.frame()))
    }
}

/// The mass in cell units (unit frame).
impl<const D: usize> Compress<D> for HistogramFilter<D> {
    fn compress_with(&self, _c: &mut Compressor<D>) -> Result<BeliefFeatures<D>> {
        Ok(grid_features(self.mass(), &GridFrame::unit(self.grid())))
    }
}

/// The agent marginal in cell units (unit frame).
impl<const D: usize> Compress<D> for JointHistogram<D> {
    fn compress_with(&self, _c: &mut Compressor<D>) -> Result<BeliefFeatures<D>> {
        use haptic_core::Belief;
        let m = self.marginal();
        Ok(grid_features(m.mass(), &GridFrame::unit(self.grid())))
    }
}

/// The agent marginal in cell units (unit frame).
impl<const D: usize> Compress<D> for MeasurementMemoryFilter<D> {
    fn compress_with(&self, _c: &mut Compressor<D>) -> Result<BeliefFeatures<D>> {
        use haptic_core::Belief;
        let m = self.marginal();
        Ok(grid_features(m.mass(), &GridFrame::unit(self.grid())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gmm::tests::{normal, sample};
    use haptic_core::{Cell, Grid2, Point2, Point3};
    use nalgebra::{DMatrix, DVector};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn cfg(h: f64) -> CompressConfig {
        CompressConfig {
            bandwidth: h,
            ..CompressConfig::default()
        }
    }

    fn blobs(n: usize, sd: f64, centres: &[[f64; 3]], rng: &mut ChaCha8Rng) -> Vec<Point3> {
        (0..n)
            .map(|i| {
                let c = centres[i % centres.len()];
                Point3::new(
                    c[0] + sd * normal(rng),
                    c[1] + sd * normal(rng),
                    c[2] + sd * normal(rng),
                )
            })
            .collect()
    }

    /// Brute-force weighted mean-shift with a Gaussian kernel from `start`.
    fn mean_shift(points: &[Point3], w: &[f64], h: f64, start: Point3) -> Point3 {
        let mut x = start;
        for _ in 0..500 {
            let (mut num, mut den) = (Vector::<3>::zeros(), 0.0);
            for (p, wi) in points.iter().zip(w) {
                let k = wi * (-(p - x).norm_squared() / (2.0 * h * h)).exp();
                num += p.coords * k;
                den += k;
            }
            let next = Point3::from(num / den);
            if (next - x).norm() < 1e-9 {
                break;
            }
            x = next;
        }
        x
    }

    #[test]
    fn mode_search_finds_the_modes_of_a_known_mixture() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let centres = [[0.1, 0.2, 0.0], [0.5, 0.2, 0.05], [0.3, 0.6, 0.1]];
        let pts = blobs(3000, 0.02, &centres, &mut rng);
        // Unequal weights: the third blob heaviest.
        let w: Vec<f64> = (0..3000).map(|i| [1.0, 1.5, 3.0][i % 3]).collect();
        let mut c = Compressor::<3>::new(cfg(0.03)).unwrap();
        let f = c.particles(&pts, &w).unwrap();
        let modes = c.last_modes();
        assert_eq!(modes.len(), 3, "{modes:?}");
        for centre in centres {
            let centre = Point3::from(centre);
            let exact = mean_shift(&pts, &w, 0.03, centre);
            let found = modes
                .iter()
                .map(|m| (m - exact).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(found < 2e-3, "mode near {centre:?}: off by {found}");
        }
        // eq. 3.6: the mean of the heaviest component, the third blob.
        assert!(
            (f.map - Point3::new(0.3, 0.6, 0.1)).norm() < 3e-3,
            "{:?}",
            f.map
        );
        let g = c.last_mixture().unwrap();
        assert_eq!(g.len(), 3);
        assert!((entropy_upper_bound(&g) - f.entropy).abs() < 1e-9);
    }

    #[test]
    fn a_gaussian_cloud_gives_its_entropy_whatever_the_voxel_size() {
        // sd 5 mm, far below the 2.5 cm voxels: the within-voxel scatter keeps the covariance.
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let sd = [0.005, 0.008, 0.003];
        let pts: Vec<Point3> = (0..4000)
            .map(|_| {
                Point3::new(
                    0.4 + sd[0] * normal(&mut rng),
                    0.1 + sd[1] * normal(&mut rng),
                    0.7 + sd[2] * normal(&mut rng),
                )
            })
            .collect();
        let w = vec![1.0; pts.len()];
        let mut c = Compressor::<3>::new(cfg(0.05)).unwrap();
        let f = c.particles(&pts, &w).unwrap();
        // The floor (1e-6 m^2) is part of every covariance.
        let floor = c.config().covariance_floor;
        let exact = 0.5
            * (3.0 * (2.0 * PI * E).ln() + sd.iter().map(|s| (s * s + floor).ln()).sum::<f64>());
        assert!((f.entropy - exact).abs() < 0.02, "{} vs {exact}", f.entropy);
        assert!((f.map - Point3::new(0.4, 0.1, 0.7)).norm() < 1e-3);
        // The same call again gives the same features.
        assert_eq!(c.particles(&pts, &w).unwrap(), f);
    }

    #[test]
    fn the_bound_is_at_least_the_monte_carlo_entropy() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for sep in [0.5, 1.5, 6.0] {
            let g = Gmm::new(
                vec![0.3, 0.7],
                vec![
                    DVector::from_vec(vec![0.0, 0.0]),
                    DVector::from_vec(vec![sep, 0.0]),
                ],
                vec![
                    DMatrix::from_row_slice(2, 2, &[1.0, 0.2, 0.2, 0.5]),
                    DMatrix::from_row_slice(2, 2, &[0.6, 0.0, 0.0, 0.9]),
                ],
            )
            .unwrap();
            let n = 20000;
            let x = sample(&g, n, &mut rng);
            let lp: Vec<f64> = x.chunks_exact(2).map(|p| -g.log_pdf(p).unwrap()).collect();
            let mc = lp.iter().sum::<f64>() / n as f64;
            let var = lp.iter().map(|v| (v - mc).powi(2)).sum::<f64>() / (n - 1) as f64;
            let se = (var / n as f64).sqrt();
            let bound = entropy_upper_bound(&g);
            assert!(bound >= mc - 3.0 * se, "sep {sep}: bound {bound} < {mc}");
            if sep > 5.0 {
                // Well separated: the bound is tight.
                assert!(bound - mc < 0.02 + 3.0 * se, "sep {sep}: {bound} vs {mc}");
            } else {
                assert!(bound - mc > 0.05, "sep {sep}: {bound} vs {mc}");
            }
        }
    }

    #[test]
    fn grid_beliefs_give_the_differential_entropy_of_the_histogram() {
        // Uniform over 1 m x 0.5 m in 10 cm cells: ln(0.5 m^2).
        let frame =
            GridFrame::new(Grid2::new(10, 5).unwrap(), 0.1, Point2::new(-1.0, 2.0)).unwrap();
        let m = GridMarginal::uniform(frame.grid());
        let mut c = Compressor::<2>::new(CompressConfig::default()).unwrap();
        let f = c.grid(&m, &frame).unwrap();
        assert!((f.entropy - 0.5f64.ln()).abs() < 1e-12);
        assert_eq!(f.map, Point2::new(-0.95, 2.05)); // lowest index among ties
        let d = GridMarginal::delta(frame.grid(), Cell::new(3, 4)).unwrap();
        let f = c.grid(&d, &frame).unwrap();
        assert!((f.map - Point2::new(-0.65, 2.45)).norm() < 1e-12);
        assert!((f.entropy - 2.0 * 0.1f64.ln()).abs() < 1e-12);
        let other = GridMarginal::uniform(Grid2::new(5, 5).unwrap());
        assert!(c.grid(&other, &frame).is_err());
    }

    #[test]
    #[cfg(feature = "particle")]
    fn every_backend_compresses() {
        use haptic_core::ContactSensor;
        use haptic_particle::ParticleConfig;
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        // Particles: a Gaussian cloud around (0.3, 0.2, 0.1), sd 1 cm.
        let pts = blobs(2000, 0.01, &[[0.3, 0.2, 0.1]], &mut rng);
        let frame = GridFrame::new(
            haptic_core::Grid3::new(10, 10, 10).unwrap(),
            0.1,
            Point3::origin(),
        )
        .unwrap();
        let config = ParticleConfig {
            particles: pts.len(),
            ..ParticleConfig::default()
        };
        let pf = ParticleFilter::from_particles(
            frame,
            pts.clone(),
            config,
            ChaCha8Rng::seed_from_u64(5),
        )
        .unwrap();
        let mut c = Compressor::<3>::new(cfg(0.03)).unwrap();
        let f = pf.compress_with(&mut c).unwrap();
        let direct = c.particles(&pts, &vec![1.0; pts.len()]).unwrap();
        assert!((f.map - direct.map).norm() < 1e-12 && (f.entropy - direct.entropy).abs() < 1e-9);
        assert!((f.map - Point3::new(0.3, 0.2, 0.1)).norm() < 2e-3);
        let exact = 1.5 * (2.0 * PI * E * 1e-4).ln();
        assert!((f.entropy - exact).abs() < 0.1, "{} vs {exact}", f.entropy);
        // Grid backends.
        let prior = GridMarginal::delta(frame.grid(), Cell::at([2, 3, 4])).unwrap();
        let pmf =
            PointMassFilter::new(frame, prior.clone(), haptic_pmf::PmfConfig::default()).unwrap();
        let f = pmf.compress_with(&mut c).unwrap();
        assert!((f.map - Point3::new(0.25, 0.35, 0.45)).norm() < 1e-12);
        assert!((f.entropy - 3.0 * 0.1f64.ln()).abs() < 1e-12);
        let sensor = ContactSensor::new(0, 0.9, 0.1).unwrap();
        let hist = HistogramFilter::new(prior.clone(), sensor).unwrap();
        let f = hist.compress_with(&mut c).unwrap();
        assert_eq!(f.map, Point3::new(2.5, 3.5, 4.5));
        assert_eq!(f.entropy, 0.0);
        // Joint histogram and MLMF on a small 2D grid with one object: the agent marginal,
        // uniform over a 2 x 4 box of unit cells (entropy ln 8, cell volume 1).
        let grid = Grid2::new(6, 5).unwrap();
        let agent = GridMarginal::uniform_box(grid, Cell::new(1, 1), Cell::new(2, 4)).unwrap();
        let object = GridMarginal::uniform(grid);
        let mut c2 = Compressor::<2>::new(CompressConfig::default()).unwrap();
        let joint = JointHistogram::new(agent.clone(), vec![object.clone()], sensor).unwrap();
        let mlmf = MeasurementMemoryFilter::new(agent, vec![object], sensor).unwrap();
        for f in [
            joint.compress_with(&mut c2).unwrap(),
            mlmf.compress_with(&mut c2).unwrap(),
        ] {
            assert_eq!(f.map, Point2::new(1.5, 1.5));
            assert!((f.entropy - 8f64.ln()).abs() < 1e-12);
        }
    }

    #[test]
    fn bad_particles_and_parameters_are_errors() {
        let mut c = Compressor::<2>::new(CompressConfig::default()).unwrap();
        let p = [Point2::new(0.0, 0.0), Point2::new(0.1, 0.0)];
        assert!(c.particles(&p, &[0.0, 0.0]).is_err());
        assert!(c.particles(&p, &[1.0, f64::NAN]).is_err());
        assert!(c.particles(&p, &[1.0, -1.0]).is_err());
        assert!(c.particles(&p, &[1.0]).is_err());
        assert!(
            c.particles(&[Point2::new(f64::NAN, 0.0), p[1]], &[1.0, 1.0])
                .is_err()
        );
        assert!(c.last_mixture().is_none());
        // A weightless bad particle is ignored; a single particle works.
        let f = c
            .particles(&[Point2::new(f64::NAN, 0.0), p[1]], &[0.0, 1.0])
            .unwrap();
        assert_eq!(f.map, p[1]);
        assert!(c.last_mixture().is_some());
        for bad in [
            CompressConfig {
                bandwidth: 0.0,
                ..CompressConfig::default()
            },
            CompressConfig {
                max_modes: 0,
                ..CompressConfig::default()
            },
            CompressConfig {
                em_iterations: 0,
                ..CompressConfig::default()
            },
            CompressConfig {
                covariance_floor: 0.0,
                ..CompressConfig::default()
            },
            CompressConfig {
                voxel_fraction: 1.5,
                ..CompressConfig::default()
            },
            CompressConfig {
                max_voxels: 3,
                ..CompressConfig::default()
            },
            CompressConfig {
                mode_threshold: 1.0,
                ..CompressConfig::default()
            },
        ] {
            assert!(Compressor::<2>::new(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn a_wide_cloud_gets_a_coarser_grid() {
        // 20 m wide at h = 1 cm would need 4e6 nodes per axis pair; the grid coarsens.
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let pts: Vec<Point2> = (0..1000)
            .map(|_| Point2::new(20.0 * rng.random::<f64>(), 20.0 * rng.random::<f64>()))
            .collect();
        let mut c = Compressor::<2>::new(cfg(0.01)).unwrap();
        let f = c.particles(&pts, &vec![1.0; 1000]).unwrap();
        assert!(f.entropy.is_finite() && c.density.len() <= c.config.max_voxels);
        let fine = c.config.voxel_fraction * c.config.bandwidth;
        assert!(c.spacing > 10.0 * fine, "spacing {} vs {fine}", c.spacing);
        // Still a uniform cloud of 20 m x 20 m: eq. 3.5 bounds its entropy, ln 400, from above,
        // by at most the entropy of the mixture's weights.
        let h = 400f64.ln();
        assert!(
            f.entropy > h - 0.5 && f.entropy < h + 8f64.ln() + 0.5,
            "{}",
            f.entropy
        );
    }
}
