//! One-dimensional motion kernels and their application along the axes of a grid.

use std::sync::Arc;

use haptic_core::{Error, Result};
use multiversion::multiversion;
use multiversion::target::target_cfg_f;

use realfft::num_complex::Complex;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};

/// A 1D kernel: weight `taps[i]` moves mass by `start + i` cells.
#[derive(Clone, Debug, PartialEq)]
pub struct Kernel1d {
    /// Displacement of the first tap.
    pub start: i64,
    /// The weights (summing to 1).
    pub taps: Vec<f64>,
}

impl Kernel1d {
    /// The largest kernel radius, in cells: `2^20`.
    pub const MAX_RADIUS: i64 = 1 << 20;

    /// The largest shift, in cells: `2^52` (a PMF clamps its shifts to its grid first).
    pub const MAX_SHIFT: f64 = 4_503_599_627_370_496.0;

    /// The kernel of a shift by `u` cells (linear interpolation between the two nearest whole
    /// shifts) followed by a sampled Gaussian of standard deviation `sigma` cells, truncated at
    /// `floor(truncate * sigma + 0.5)` cells and normalised. `sigma = 0` is no blur.
    ///
    /// Errors ([`Error::InvalidParameter`]): `u` not finite or beyond [`Self::MAX_SHIFT`],
    /// `sigma` negative or not finite, `truncate` not positive and finite, or a radius beyond
    /// [`Self::MAX_RADIUS`].
    pub fn shift_and_blur(u: f64, sigma: f64, truncate: f64) -> Result<Self> {
        Self::shift_and_blur_check(u, sigma, truncate)?;
        let mut k = Kernel1d::empty();
        k.fill_shift_and_blur(u, sigma, truncate);
        Ok(k)
    }

    /// The parameter checks of [`Self::shift_and_blur`].
    fn shift_and_blur_check(u: f64, sigma: f64, truncate: f64) -> Result<()> {
        let bad =
            |name: &'static str, reason: String| Err(Error::InvalidParameter { name, reason });
        if !(u.is_finite() && u.abs() <= Self::MAX_SHIFT) {
            return bad(
                "shift",
                format!("must be finite and at most 2^52 cells, got {u}"),
            );
        }
        if !(sigma.is_finite() && sigma >= 0.0) {
            return bad(
                "motion noise",
                format!(
                    "the standard deviation must be finite and non-negative, got {sigma} cells"
                ),
            );
        }
        if !(truncate.is_finite() && truncate > 0.0) {
            return bad(
                "truncate",
                format!("must be positive and finite, got {truncate}"),
            );
        }
        let radius = (truncate * sigma + 0.5).floor();
        if radius > Self::MAX_RADIUS as f64 {
            return bad(
                "motion noise",
                format!(
                    "the kernel radius {radius} cells (sigma {sigma} cells) exceeds {} cells",
                    Self::MAX_RADIUS
                ),
            );
        }
        Ok(())
    }

    /// The taps of a checked [`Self::shift_and_blur`]: the normalised Gaussian, then the
    /// interpolating shift applied in place (`taps[i] = (1 - f) g[i] + f g[i - 1]`).
    fn fill_shift_and_blur(&mut self, u: f64, sigma: f64, truncate: f64) {
        let n = u.floor();
        let f = u - n;
        let r = Self::radius(sigma, truncate);
        let taps = &mut self.taps;
        taps.clear();
        taps.extend((-r..=r).map(|j| {
            if sigma > 0.0 {
                (-0.5 * (j as f64 / sigma).powi(2)).exp()
            } else {
                1.0
            }
        }));
        let gs: f64 = taps.iter().sum();
        taps.iter_mut().for_each(|g| *g /= gs);
        if f != 0.0 {
            let last = taps.len();
            taps.push(f * taps[last - 1]);
            for i in (1..last).rev() {
                taps[i] = (1.0 - f) * taps[i] + f * taps[i - 1];
            }
            taps[0] *= 1.0 - f;
        }
        self.start = n as i64 - r;
    }

    /// [`Self::shift_and_blur`] in place (reusing the tap buffer) for a kernel applied along an axis of `extent` cells with
    /// `boundary`: a kernel whose taps reach past `extent - 1` cells either way is clipped to
    /// that window, with the same effect on the grid. Past the window every tap carries all
    /// its mass off the grid ([`Boundary::Drop`]: those taps are left out) or onto the edge
    /// cell ([`Boundary::Clamp`]: they are merged into the edge tap). Kernels inside the window
    /// are [`Self::shift_and_blur`]'s, bit for bit; a clipped one has at most
    /// `2 extent - 1` taps, and nothing is allocated for the taps it leaves out.
    pub(crate) fn set_shift_and_blur_within(
        &mut self,
        u: f64,
        sigma: f64,
        truncate: f64,
        extent: usize,
        boundary: Boundary,
    ) -> Result<()> {
        Self::shift_and_blur_check(u, sigma, truncate)?;
        let n0 = u.floor();
        let f = u - n0;
        let (n0, r) = (n0 as i64, Self::radius(sigma, truncate));
        let (omin, omax) = (n0 - r, n0 + r + i64::from(f != 0.0));
        // Extents are at most `isize::MAX`.
        let hi = extent as i64 - 1;
        let lo = -hi;
        if omin >= lo && omax <= hi {
            self.fill_shift_and_blur(u, sigma, truncate);
            return Ok(());
        }
        let gauss = |j: i64| {
            if sigma > 0.0 {
                (-0.5 * (j as f64 / sigma).powi(2)).exp()
            } else {
                1.0
            }
        };
        let gs: f64 = (-r..=r).map(gauss).sum();
        let g = |j: i64| if j.abs() > r { 0.0 } else { gauss(j) / gs };
        // The weight of offset `o`, as `fill_shift_and_blur` computes it.
        let w = |o: i64| {
            let j = o - n0;
            if f != 0.0 {
                (1.0 - f) * g(j) + f * g(j - 1)
            } else {
                g(j)
            }
        };
        let (a, b) = (omin.max(lo), omax.min(hi));
        let taps = &mut self.taps;
        taps.clear();
        if a > b {
            // Every tap lies past one edge: all the mass leaves, or lands on that edge.
            let total: f64 = (omin..=omax).map(w).sum();
            self.start = match boundary {
                Boundary::Drop => hi + 1,
                Boundary::Clamp if omin > hi => hi,
                Boundary::Clamp => lo,
            };
            taps.push(total);
            return Ok(());
        }
        taps.extend((a..=b).map(w));
        if boundary == Boundary::Clamp {
            let below: f64 = (omin..a).map(w).sum();
            let above: f64 = (b + 1..=omax).map(w).sum();
            taps[0] += below;
            let last = taps.len() - 1;
            taps[last] += above;
        }
        self.start = a;
        Ok(())
    }

    /// The Gaussian's radius in cells, of checked parameters.
    fn radius(sigma: f64, truncate: f64) -> i64 {
        if sigma > 0.0 {
            (truncate * sigma + 0.5).floor() as i64
        } else {
            0
        }
    }

    /// A kernel with no taps (allocates nothing): a placeholder for a buffer to fill.
    pub(crate) fn empty() -> Self {
        Kernel1d {
            start: 0,
            taps: Vec::new(),
        }
    }

    /// The kernel that moves nothing.
    pub fn identity() -> Self {
        Kernel1d {
            start: 0,
            taps: vec![1.0],
        }
    }

    /// Whether the kernel moves all mass by one whole number of cells: one tap, of weight 1
    /// (a kernel clipped to a grid may keep one tap of less).
    pub fn is_whole_shift(&self) -> bool {
        self.taps.len() == 1 && self.taps[0] == 1.0
    }
}

/// A grid's cells at a chosen offset from a 4 KiB boundary (an over-allocated buffer and an
/// offset into it), dereferencing to the cells. On a 64-byte boundary, the vector passes read
/// and write whole cache lines, where a `Vec`'s 16-byte alignment would split every 64-byte
/// access across two. The input and output grids of a pass are also placed 1 KiB apart modulo
/// 4 KiB, so their addresses never agree in the low 12 bits, the bits by which a CPU guesses
/// whether a load depends on an earlier store ("4K aliasing"); no gain from this placement was
/// measured on the reference machine, and it costs nothing.
#[derive(Debug, Default)]
pub struct Cells {
    buf: Vec<f64>,
    start: usize,
    len: usize,
    phase: usize,
}

impl Cells {
    /// Cells per 4 KiB page.
    const PAGE: usize = 512;

    /// `len` zeros starting `phase` cells (a multiple of 8, below 512) past a 4 KiB
    /// boundary. Errors as [`haptic_core::try_zeroed`].
    pub fn zeroed(len: usize, phase: usize, what: &'static str) -> Result<Self> {
        let buf = haptic_core::try_zeroed(len + Self::PAGE - 1, what)?;
        let start = Self::start(&buf, phase);
        Ok(Cells {
            buf,
            start,
            len,
            phase,
        })
    }

    /// The first cell of `buf` at `phase` cells past a 4 KiB boundary.
    fn start(buf: &[f64], phase: usize) -> usize {
        // An address, not a dereference: cells are 8-byte aligned.
        let at = buf.as_ptr() as usize / 8 % Self::PAGE;
        (phase + Self::PAGE - at) % Self::PAGE
    }

    /// A copy of `values`, placed as [`Self::zeroed`].
    pub fn from_slice(values: &[f64], phase: usize, what: &'static str) -> Result<Self> {
        let mut c = Self::zeroed(values.len(), phase, what)?;
        c.copy_from_slice(values);
        Ok(c)
    }
}

impl Clone for Cells {
    // A copy placed afresh (a cloned `Vec` has an address of its own).
    fn clone(&self) -> Self {
        let buf = vec![0.0; self.buf.len()];
        let start = Self::start(&buf, self.phase);
        let mut c = Cells {
            buf,
            start,
            len: self.len,
            phase: self.phase,
        };
        c.copy_from_slice(self);
        c
    }
}

impl std::ops::Deref for Cells {
    type Target = [f64];
    fn deref(&self) -> &[f64] {
        &self.buf[self.start..self.start + self.len]
    }
}

impl std::ops::DerefMut for Cells {
    fn deref_mut(&mut self) -> &mut [f64] {
        &mut self.buf[self.start..self.start + self.len]
    }
}

/// What happens to mass a kernel carries past the edge.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Boundary {
    /// It is dropped: the edges are walls, and the lost mass is evidence (the default).
    #[default]
    Drop,
    /// It is kept at the edge cell it would have crossed.
    Clamp,
}

/// Whether the versions of the passes for CPUs with FMA (AVX2 with FMA, AVX-512) fuse each
/// product into its sum, rounding once: fewer instructions, and results that are the same bit
/// for bit on every such CPU but may differ in the last bits from a CPU without FMA, whose
/// version rounds products and sums separately (a software fused multiply-add is far slower).
const FUSE: bool = true;

/// The most terms [`weighted_sum`] adds in one pass over `dst`.
const GROUP: usize = 16;

/// `dst = sum_k w_k src[s_k..s_k + n]` for the terms `(w_k, s_k)`, `n = dst.len()`: up to
/// [`GROUP`] terms per pass (a Gaussian of sigma 1.5 cells composed with a sub-cell shift has
/// 14), so that each pass reads and writes `dst` once for all of them.
// Inlined so that it is compiled for the vector width of the dispatched pass that calls it.
#[inline(always)]
fn weighted_sum(dst: &mut [f64], src: &[f64], terms: &[(f64, usize)], fused: bool) {
    if terms.is_empty() {
        dst.fill(0.0);
    }
    for (g, group) in terms.chunks(GROUP).enumerate() {
        macro_rules! by_count {
            ($($n:literal)*) => {
                $(if let Ok(t) = <[(f64, usize); $n]>::try_from(group) {
                    sum_pass(t, dst, src, g == 0, fused);
                })*
            };
        }
        by_count!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16);
    }
}

/// One pass of [`weighted_sum`] over `N` terms, writing (`first`) or adding to `dst`; each
/// product is added with one rounding (`fused`, a fused multiply-add) or two.
#[inline(always)]
fn sum_pass<const N: usize>(
    terms: [(f64, usize); N],
    dst: &mut [f64],
    src: &[f64],
    first: bool,
    fused: bool,
) {
    let n = dst.len();
    let mut w = [0.0; N];
    let mut x: [&[f64]; N] = [&[]; N];
    for k in 0..N {
        w[k] = terms[k].0;
        x[k] = &src[terms[k].1..terms[k].1 + n];
    }
    // A function, not a closure: a closure would be compiled once for the baseline, and could
    // be called per cell from the wider versions.
    #[inline(always)]
    fn term(w: f64, x: f64, s: f64, fused: bool) -> f64 {
        if fused { w.mul_add(x, s) } else { s + w * x }
    }
    // Two chains of dependent multiply-adds (even and odd terms), half as long as one.
    for (i, d) in dst.iter_mut().enumerate() {
        let mut even = w[0] * x[0][i];
        let s = if N > 1 {
            let mut odd = w[1] * x[1][i];
            let mut k = 2;
            while k + 1 < N {
                even = term(w[k], x[k][i], even, fused);
                odd = term(w[k + 1], x[k + 1][i], odd, fused);
                k += 2;
            }
            if k < N {
                even = term(w[k], x[k][i], even, fused);
            }
            even + odd
        } else {
            even
        };
        *d = if first { s } else { *d + s };
    }
}

/// The sum of a slice in [`LANES`](haptic_core::logspace::LANES) running sums, combined in a
/// fixed order (the same bits at any vector width).
#[inline(always)]
fn sum_lanes(xs: &[f64]) -> f64 {
    let mut s = [0.0; haptic_core::logspace::LANES];
    haptic_core::logspace::add_to_lanes(&mut s, xs);
    haptic_core::logspace::sum_of_lanes(s)
}

/// Reusable buffers of [`apply_separable`], so that the pass allocates nothing once the filter
/// has run one.
#[derive(Clone, Debug, Default)]
pub struct SeparableScratch {
    /// The zero-padded intermediate row.
    row: Vec<f64>,
    /// Non-zero taps `(weight, offset)` per axis.
    tx: Vec<(f64, i64)>,
    ty: Vec<(f64, i64)>,
    /// Terms `(weight, start)` of the row and column passes.
    row_terms: Vec<(f64, usize)>,
    col_terms: Vec<(f64, usize)>,
}

/// The non-zero taps of `k` as `(weight, offset)` into `out`.
fn nonzero_taps(k: &Kernel1d, out: &mut Vec<(f64, i64)>) {
    out.clear();
    out.extend(
        k.taps
            .iter()
            .enumerate()
            .filter(|t| *t.1 != 0.0)
            .map(|(i, &w)| (w, k.start + i as i64)),
    );
}

/// The terms `(weight, start)` of the slabs that land on slab `t` of `n` along an axis, a slab
/// being `inner` contiguous cells (a row for the y axis, a plane for z): the slab `t - o` for each
/// tap `(weight, o)`, and with a clamped boundary also every slab carried past the edge `t`
/// sits on.
fn slab_terms(
    taps: &[(f64, i64)],
    t: i64,
    n: i64,
    inner: usize,
    boundary: Boundary,
    out: &mut Vec<(f64, usize)>,
) {
    out.clear();
    if boundary == Boundary::Drop || (0 < t && t < n - 1) {
        for &(w, o) in taps {
            let y = t - o;
            if (0..n).contains(&y) {
                out.push((w, y as usize * inner));
            }
        }
        return;
    }
    for &(w, o) in taps {
        let (lo, hi) = if t == 0 && t == n - 1 {
            (0, n - 1)
        } else if t == 0 {
            (0, (-o).min(n - 1))
        } else {
            ((n - 1 - o).max(0), n - 1)
        };
        for y in lo.max(0)..=hi.min(n - 1) {
            out.push((w, y as usize * inner));
        }
    }
}

/// The interior slabs `t0..=t1` of an axis of `n` slabs (none if `t0 > t1`): those every tap
/// `(weight, o)` reaches inside (`t - o` in `[0, n)`) and that no clamped edge collects into,
/// whose terms are the taps in order ([`slab_terms`]).
fn interior(taps: &[(f64, i64)], n: i64, boundary: Boundary) -> (i64, i64) {
    let (omin, omax) = taps
        .iter()
        .fold((0, 0), |(lo, hi), t| (t.1.min(lo), t.1.max(hi)));
    let clamp = i64::from(boundary == Boundary::Clamp);
    (omax.max(clamp), (n - 1 + omin).min(n - 1 - clamp))
}

/// `dst = k (*) src` along an axis of `n` slabs of `inner` contiguous cells (`src` and `dst`
/// are `n * inner` long): the slabs every tap reaches inside, and that no clamped edge
/// collects into, in one weighted sum over all of them; the others one by one.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn slab_pass(
    taps: &[(f64, i64)],
    n: usize,
    inner: usize,
    boundary: Boundary,
    src: &[f64],
    dst: &mut [f64],
    terms: &mut Vec<(f64, usize)>,
    fused: bool,
) {
    let n = n as i64;
    let (t0, t1) = interior(taps, n, boundary);
    // The edge slabs one by one (a loop, not a closure, so that the sums are compiled for the
    // caller's vector width).
    let (below, above) = if t0 > t1 { (n, n) } else { (t0, t1 + 1) };
    for t in (0..below).chain(above..n) {
        slab_terms(taps, t, n, inner, boundary, terms);
        let t = t as usize;
        weighted_sum(&mut dst[t * inner..(t + 1) * inner], src, terms, fused);
    }
    if t0 > t1 {
        return;
    }
    terms.clear();
    terms.extend(taps.iter().map(|&(w, o)| (w, (t0 - o) as usize * inner)));
    let (a, b) = (t0 as usize * inner, (t1 as usize + 1) * inner);
    weighted_sum(&mut dst[a..b], src, terms, fused);
}

/// Applies `ky` along columns and then `kx` along rows in one pass over the grid: for each
/// output row, the column taps are gathered into the middle of a zero-padded row (which stays
/// in L1), and the row taps are gathered from it into the output row, up to [`GROUP`] taps per
/// pass in both directions. Returns the total mass written.
///
/// The pass is compiled for AVX-512, for AVX2 with FMA and for the baseline, and the widest
/// the CPU has is chosen at run time. Every version does the same IEEE operations in the same
/// order at any vector width, so the results are the same bit for bit on every CPU with FMA,
/// and on every CPU without it; the two may differ in the last bits ([`FUSE`]).
#[allow(clippy::too_many_arguments)]
pub fn apply_separable(
    kx: &Kernel1d,
    ky: &Kernel1d,
    width: usize,
    height: usize,
    boundary: Boundary,
    inp: &[f64],
    out: &mut [f64],
    scratch: &mut SeparableScratch,
) -> f64 {
    separable_dispatched(kx, ky, [width, height], boundary, inp, out, scratch)
}

/// [`separable`] compiled for the widest vectors the CPU has.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx512bw", "x86_64+avx2+fma"))]
fn separable_dispatched(
    kx: &Kernel1d,
    ky: &Kernel1d,
    dims: [usize; 2],
    boundary: Boundary,
    inp: &[f64],
    out: &mut [f64],
    scratch: &mut SeparableScratch,
) -> f64 {
    separable(
        FUSE && target_cfg_f!(target_feature = "fma"),
        kx,
        ky,
        dims,
        boundary,
        inp,
        out,
        scratch,
    )
}

/// The body of [`apply_separable`], inlined into each compiled version.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn separable(
    fused: bool,
    kx: &Kernel1d,
    ky: &Kernel1d,
    [width, height]: [usize; 2],
    boundary: Boundary,
    inp: &[f64],
    out: &mut [f64],
    scratch: &mut SeparableScratch,
) -> f64 {
    let (h, n) = (height as i64, width as i64);
    let SeparableScratch {
        row,
        tx,
        ty,
        row_terms,
        col_terms,
    } = scratch;
    nonzero_taps(ky, ty);
    let pad = row_setup(kx, width, row, tx, row_terms);
    let (t0, t1) = interior(ty, h, boundary);
    let mut total = 0.0;
    for t in 0..h {
        if (t0 + 1..=t1).contains(&t) {
            // The terms of the row above, one row further down.
            col_terms.iter_mut().for_each(|c| c.1 += width);
        } else {
            slab_terms(ty, t, h, width, boundary, col_terms);
        }
        weighted_sum(&mut row[pad..pad + width], inp, col_terms, fused);
        let dst = &mut out[t as usize * width..(t as usize + 1) * width];
        weighted_sum(dst, row, row_terms, fused);
        if boundary == Boundary::Clamp {
            clamp_spill(tx, &row[pad..pad + width], dst, n);
        }
        total += sum_lanes(dst);
    }
    total
}

/// Prepares the row pass of `kx` on rows of `width` cells: the non-zero taps, the zero-padded
/// row (`width + 2 pad` cells), and the terms `(weight, start)` into it, so that output cell `x`
/// reads padded cell `pad + x - o`; taps reaching past the row only spill (with a clamped
/// boundary). Returns `pad`.
fn row_setup(
    kx: &Kernel1d,
    width: usize,
    row: &mut Vec<f64>,
    tx: &mut Vec<(f64, i64)>,
    row_terms: &mut Vec<(f64, usize)>,
) -> usize {
    nonzero_taps(kx, tx);
    let n = width as i64;
    let pad = tx
        .iter()
        .map(|t| t.1.unsigned_abs())
        .max()
        .unwrap_or(0)
        .min(width as u64) as usize;
    row_terms.clear();
    row_terms.extend(
        tx.iter()
            .filter(|t| t.1.abs() < n)
            .map(|&(w, o)| (w, (pad as i64 - o) as usize)),
    );
    row.clear();
    row.resize(width + 2 * pad, 0.0);
    pad
}

/// With a clamped boundary, adds to the edge cells of `dst` the mass the taps `tx` carry past
/// the ends of the row `mid` (`n` cells).
#[inline(always)]
fn clamp_spill(tx: &[(f64, i64)], mid: &[f64], dst: &mut [f64], n: i64) {
    let last = dst.len() - 1;
    for &(w, o) in tx {
        if o < 0 {
            dst[0] += w * mid[..(-o).min(n) as usize].iter().sum::<f64>();
        } else if o > 0 {
            dst[last] += w * mid[(n - o).max(0) as usize..].iter().sum::<f64>();
        }
    }
}

/// Reusable buffers of [`apply_separable_3d`] and [`apply_slabs`].
#[derive(Clone, Debug, Default)]
pub struct VolumeScratch {
    /// The buffers of the fused 2D pass.
    pub planar: SeparableScratch,
    /// Non-zero taps `(weight, offset)` of the slab axes (y and z).
    ty: Vec<(f64, i64)>,
    tz: Vec<(f64, i64)>,
    /// Terms `(weight, start)` of a slab pass.
    terms: Vec<(f64, usize)>,
}

/// Applies `kz` along z, `ky` along y and `kx` along x over a `dims[0] x dims[1] x dims[2]`
/// volume in one pass over it: for each output plane, the z taps are gathered as whole
/// contiguous input planes into `planes[..w h]`, and the pass of [`apply_separable`] applies
/// `ky` and `kx` to that plane. `planes` is at least one plane long. Returns the total mass
/// written. Dispatched as [`apply_separable`], with the same results.
#[allow(clippy::too_many_arguments)]
pub fn apply_separable_3d(
    ks: [&Kernel1d; 3],
    dims: [usize; 3],
    boundary: Boundary,
    inp: &[f64],
    out: &mut [f64],
    planes: &mut [f64],
    scratch: &mut VolumeScratch,
) -> f64 {
    separable_3d_dispatched(ks, dims, boundary, inp, out, planes, scratch)
}

/// [`separable_3d`] compiled for the widest vectors the CPU has.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx512bw", "x86_64+avx2+fma"))]
fn separable_3d_dispatched(
    ks: [&Kernel1d; 3],
    dims: [usize; 3],
    boundary: Boundary,
    inp: &[f64],
    out: &mut [f64],
    planes: &mut [f64],
    scratch: &mut VolumeScratch,
) -> f64 {
    separable_3d(
        FUSE && target_cfg_f!(target_feature = "fma"),
        ks,
        dims,
        boundary,
        inp,
        out,
        planes,
        scratch,
    )
}

/// The body of [`apply_separable_3d`], inlined into each compiled version.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn separable_3d(
    fused: bool,
    [kx, ky, kz]: [&Kernel1d; 3],
    dims: [usize; 3],
    boundary: Boundary,
    inp: &[f64],
    out: &mut [f64],
    planes: &mut [f64],
    scratch: &mut VolumeScratch,
) -> f64 {
    let [w, h, d] = dims;
    let wh = w * h;
    let pz = &mut planes[..wh];
    let VolumeScratch {
        planar, tz, terms, ..
    } = scratch;
    nonzero_taps(kz, tz);
    let mut total = 0.0;
    for (t, plane) in out.chunks_exact_mut(wh).take(d).enumerate() {
        slab_terms(tz, t as i64, d as i64, wh, boundary, terms);
        weighted_sum(pz, inp, terms, fused);
        total += separable(fused, kx, ky, [w, h], boundary, pz, plane, planar);
    }
    total
}

/// Applies `k` along one axis of a grid stored as `outer` blocks of `n` slabs of `inner`
/// contiguous cells each (the axis has `n` cells and stride `inner`): each output slab is a
/// weighted sum of whole input slabs. For the axes other than x (`inner > 1`). Dispatched as
/// [`apply_separable`], with the same results.
#[allow(clippy::too_many_arguments)]
pub fn apply_slabs(
    k: &Kernel1d,
    outer: usize,
    n: usize,
    inner: usize,
    boundary: Boundary,
    inp: &[f64],
    out: &mut [f64],
    scratch: &mut VolumeScratch,
) {
    slabs_dispatched(k, [outer, n, inner], boundary, inp, out, scratch);
}

/// [`slabs`] compiled for the widest vectors the CPU has.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx512bw", "x86_64+avx2+fma"))]
fn slabs_dispatched(
    k: &Kernel1d,
    shape: [usize; 3],
    boundary: Boundary,
    inp: &[f64],
    out: &mut [f64],
    scratch: &mut VolumeScratch,
) {
    slabs(
        FUSE && target_cfg_f!(target_feature = "fma"),
        k,
        shape,
        boundary,
        inp,
        out,
        scratch,
    );
}

/// The body of [`apply_slabs`], inlined into each compiled version.
#[inline(always)]
fn slabs(
    fused: bool,
    k: &Kernel1d,
    [outer, n, inner]: [usize; 3],
    boundary: Boundary,
    inp: &[f64],
    out: &mut [f64],
    scratch: &mut VolumeScratch,
) {
    let block = n * inner;
    nonzero_taps(k, &mut scratch.ty);
    for (src, dst) in inp
        .chunks_exact(block)
        .zip(out.chunks_exact_mut(block))
        .take(outer)
    {
        slab_pass(
            &scratch.ty,
            n,
            inner,
            boundary,
            src,
            dst,
            &mut scratch.terms,
            fused,
        );
    }
}

/// FFT convolution of lines with a fixed kernel: planned once per (line length, kernel).
#[derive(Clone)]
pub struct FftLine {
    len: usize,
    fft_len: usize,
    r2c: Arc<dyn RealToComplex<f64>>,
    c2r: Arc<dyn ComplexToReal<f64>>,
    kernel_spectrum: Vec<Complex<f64>>,
    start: i64,
    taps: usize,
}

impl std::fmt::Debug for FftLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "FftLine(len {}, fft {})", self.len, self.fft_len)
    }
}

/// Smallest `n' >= n` with prime factors 2, 3 and 5 only.
fn smooth_at_least(n: usize) -> usize {
    (n.max(1)..)
        .find(|&m| {
            let mut k = m;
            for p in [2, 3, 5] {
                while k % p == 0 {
                    k /= p;
                }
            }
            k == 1
        })
        // Cannot fail: the next power of two at or above `n` is 2-3-5-smooth, and `n` (a grid
        // line plus a kernel, both bounded at construction) is far below `usize::MAX`.
        .expect("smooth numbers are unbounded")
}

/// Reusable buffers of the FFT line convolution: one line in and out, and the transform's.
#[derive(Clone, Debug, Default)]
pub struct LineScratch {
    /// The line read from the grid.
    pub inp: Vec<f64>,
    /// Its convolution.
    pub out: Vec<f64>,
    /// The padded real signal.
    pub buf: Vec<f64>,
    /// Its spectrum.
    pub spec: Vec<Complex<f64>>,
}

/// A forward and an inverse real FFT of one length.
type Plan = (Arc<dyn RealToComplex<f64>>, Arc<dyn ComplexToReal<f64>>);

/// Planned real FFTs by length, kept across motion updates (planning is the costly part).
#[derive(Clone, Default)]
pub struct FftPlans {
    plans: Vec<(usize, Plan)>,
}

impl std::fmt::Debug for FftPlans {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let lens: Vec<usize> = self.plans.iter().map(|p| p.0).collect();
        write!(f, "FftPlans({lens:?})")
    }
}

impl FftPlans {
    fn get(&mut self, len: usize) -> Plan {
        if let Some((_, plan)) = self.plans.iter().find(|p| p.0 == len) {
            return plan.clone();
        }
        let mut planner = RealFftPlanner::<f64>::new();
        let plan: Plan = (planner.plan_fft_forward(len), planner.plan_fft_inverse(len));
        self.plans.push((len, plan.clone()));
        plan
    }
}

impl FftLine {
    /// Plans the convolution of lines of `len` cells with `k`.
    pub fn new(k: &Kernel1d, len: usize, plans: &mut FftPlans) -> Self {
        let fft_len = smooth_at_least(len + k.taps.len() - 1);
        let (r2c, c2r) = plans.get(fft_len);
        let mut buf = vec![0.0; fft_len];
        buf[..k.taps.len()].copy_from_slice(&k.taps);
        let mut spec = r2c.make_output_vec();
        // Cannot fail: `buf` and `spec` are made to the plan's sizes just above.
        r2c.process(&mut buf, &mut spec)
            .expect("lengths match the plan");
        FftLine {
            len,
            fft_len,
            r2c,
            c2r,
            kernel_spectrum: spec,
            start: k.start,
            taps: k.taps.len(),
        }
    }

    /// `out = inp (*) kernel` with the boundary; `buf` and `spec` are scratch of the plan's sizes.
    pub fn apply(
        &self,
        inp: &[f64],
        out: &mut [f64],
        boundary: Boundary,
        buf: &mut Vec<f64>,
        spec: &mut Vec<Complex<f64>>,
    ) {
        buf.resize(self.fft_len, 0.0);
        buf.fill(0.0);
        buf[..self.len].copy_from_slice(inp);
        spec.resize(self.fft_len / 2 + 1, Complex::new(0.0, 0.0));
        // Cannot fail: both were resized to the plan's sizes above.
        self.r2c.process(buf, spec).expect("lengths match the plan");
        for (s, k) in spec.iter_mut().zip(&self.kernel_spectrum) {
            *s *= k;
        }
        spec[0].im = 0.0;
        if self.fft_len.is_multiple_of(2) {
            let last = spec.len() - 1;
            spec[last].im = 0.0;
        }
        self.c2r.process(spec, buf).expect("lengths match the plan");
        let scale = 1.0 / self.fft_len as f64;
        // Linear convolution index j holds the mass moved to cell j + start.
        let n = self.len as i64;
        out.fill(0.0);
        for (j, &b) in buf[..self.len + self.taps - 1].iter().enumerate() {
            let t = j as i64 + self.start;
            // FFT rounding leaves errors of about 1e-16 of the largest mass, of either sign: a
            // mass is never negative.
            let v = (b * scale).max(0.0);
            if (0..n).contains(&t) {
                out[t as usize] += v;
            } else if boundary == Boundary::Clamp {
                out[t.clamp(0, n - 1) as usize] += v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernels() {
        let k = Kernel1d::shift_and_blur(2.0, 0.0, 4.0).unwrap();
        assert_eq!(
            k,
            Kernel1d {
                start: 2,
                taps: vec![1.0]
            }
        );
        let k = Kernel1d::shift_and_blur(-0.25, 0.0, 4.0).unwrap();
        assert_eq!(k.start, -1);
        assert!((k.taps[0] - 0.25).abs() < 1e-15 && (k.taps[1] - 0.75).abs() < 1e-15);
        // scipy's truncation: sigma 1.5, truncate 4 -> radius 6 -> 13 taps (+1 for the shift).
        let k = Kernel1d::shift_and_blur(1.35, 1.5, 4.0).unwrap();
        assert_eq!(k.taps.len(), 14);
        assert_eq!(k.start, 1 - 6);
        assert!((k.taps.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        let mean: f64 = k
            .taps
            .iter()
            .enumerate()
            .map(|(i, w)| w * (k.start + i as i64) as f64)
            .sum();
        assert!((mean - 1.35).abs() < 1e-12, "{mean}");
    }

    /// The passes compiled for AVX2 alone: on a CPU with AVX-512 the dispatched passes run at
    /// another width, and on one without AVX2 both fall back to the baseline.
    #[multiversion(targets("x86_64+avx2+fma"))]
    fn separable_avx2(
        ks: [&Kernel1d; 2],
        dims: [usize; 2],
        boundary: Boundary,
        inp: &[f64],
        out: &mut [f64],
        scratch: &mut SeparableScratch,
    ) -> f64 {
        separable(
            FUSE && target_cfg_f!(target_feature = "fma"),
            ks[0],
            ks[1],
            dims,
            boundary,
            inp,
            out,
            scratch,
        )
    }

    #[multiversion(targets("x86_64+avx2+fma"))]
    fn separable_3d_avx2(
        ks: [&Kernel1d; 3],
        dims: [usize; 3],
        boundary: Boundary,
        inp: &[f64],
        out: &mut [f64],
        planes: &mut [f64],
        scratch: &mut VolumeScratch,
    ) -> f64 {
        separable_3d(
            FUSE && target_cfg_f!(target_feature = "fma"),
            ks,
            dims,
            boundary,
            inp,
            out,
            planes,
            scratch,
        )
    }

    #[multiversion(targets("x86_64+avx2+fma"))]
    fn slabs_avx2(
        k: &Kernel1d,
        shape: [usize; 3],
        boundary: Boundary,
        inp: &[f64],
        out: &mut [f64],
        scratch: &mut VolumeScratch,
    ) {
        slabs(
            FUSE && target_cfg_f!(target_feature = "fma"),
            k,
            shape,
            boundary,
            inp,
            out,
            scratch,
        );
    }

    /// Deterministic masses in `(0, 1]` with a spread of magnitudes (xorshift64*).
    fn masses(n: usize, seed: u64) -> Vec<f64> {
        let mut x = seed | 1;
        (0..n)
            .map(|_| {
                x ^= x >> 12;
                x ^= x << 25;
                x ^= x >> 27;
                let u = (x.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64;
                (u * 30.0 - 25.0).exp2()
            })
            .collect()
    }

    /// Kernels of the shift `u` and blur `sigma`, clipped to `extent` cells.
    fn clipped(u: f64, sigma: f64, extent: usize, boundary: Boundary) -> Kernel1d {
        let mut k = Kernel1d::empty();
        k.set_shift_and_blur_within(u, sigma, 4.0, extent, boundary)
            .unwrap();
        k
    }

    fn same_bits(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    /// Whether the dispatched passes fuse their multiply-adds on this CPU.
    fn dispatched_fuse() -> bool {
        #[cfg(target_arch = "x86_64")]
        let fma = std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma");
        #[cfg(not(target_arch = "x86_64"))]
        let fma = false;
        FUSE && fma
    }

    /// Whether `a` and `b` agree to `1e-13` of their largest entry.
    fn close(a: &[f64], b: &[f64]) -> bool {
        let top = a.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-13 * top)
    }

    /// Runs `pass(version)` for the four versions of a pass (dispatched, AVX2, baseline with the
    /// dispatched pass's fusing, baseline unfused) and checks that the first three agree bit for
    /// bit and the last to rounding; returns whether the pass kept some mass.
    fn versions_agree(case: &str, mut pass: impl FnMut(usize) -> Vec<f64>) -> bool {
        let runs: Vec<Vec<f64>> = (0..4).map(&mut pass).collect();
        assert!(same_bits(&runs[0], &runs[2]), "dispatched: {case}");
        if cfg!(target_arch = "x86_64") && std::is_x86_feature_detected!("avx2") {
            assert!(same_bits(&runs[1], &runs[2]), "AVX2: {case}");
        }
        assert!(close(&runs[0], &runs[3]), "unfused: {case}");
        runs[0].iter().any(|&m| m > 0.0)
    }

    #[test]
    fn every_compiled_pass_gives_the_same_bits() {
        let fuse = dispatched_fuse();
        let moves = [
            (-0.6, 1.35, 1.5),
            (2.25, -3.5, 0.7),
            (0.0, 0.5, 3.0),
            (7.0, -1.0, 0.0),
        ];
        // Cases that keep some mass (a few move it all off the smallest grids).
        let mut kept = 0;
        for (w, h) in [(1, 1), (3, 17), (13, 9), (37, 24), (64, 5), (129, 33)] {
            let inp = masses(w * h, (w * 1000 + h) as u64);
            for boundary in [Boundary::Drop, Boundary::Clamp] {
                for &(ux, uy, sigma) in &moves {
                    let kx = clipped(ux, sigma, w, boundary);
                    let ky = clipped(uy, sigma * 0.8, h, boundary);
                    let case = format!("{w}x{h} {boundary:?} {ux} {uy} {sigma}");
                    kept += usize::from(versions_agree(&case, |version| {
                        let mut out = vec![0.0; w * h];
                        let s = &mut SeparableScratch::default();
                        let (ks, dims, o) = ([&kx, &ky], [w, h], &mut out);
                        let total = match version {
                            0 => apply_separable(&kx, &ky, w, h, boundary, &inp, o, s),
                            1 => separable_avx2(ks, dims, boundary, &inp, o, s),
                            2 => separable(fuse, &kx, &ky, dims, boundary, &inp, o, s),
                            _ => separable(false, &kx, &ky, dims, boundary, &inp, o, s),
                        };
                        out.push(total);
                        out
                    }));
                }
            }
        }
        for dims in [[1, 1, 1], [5, 3, 18], [23, 11, 14], [50, 4, 9]] {
            let [w, h, d] = dims;
            let inp = masses(w * h * d, (w * h + d) as u64);
            for boundary in [Boundary::Drop, Boundary::Clamp] {
                for &(u, v, sigma) in &moves {
                    let kx = clipped(u, sigma, w, boundary);
                    let ky = clipped(v, sigma, h, boundary);
                    let kz = clipped(u - v, sigma * 1.3, d, boundary);
                    let case = format!("{dims:?} {boundary:?} {u} {v} {sigma}");
                    kept += usize::from(versions_agree(&case, |version| {
                        let mut out = vec![0.0; w * h * d];
                        let mut planes = vec![0.0; w * h];
                        let s = &mut VolumeScratch::default();
                        let (ks, o, p) = ([&kx, &ky, &kz], &mut out, &mut planes);
                        let total = match version {
                            0 => apply_separable_3d(ks, dims, boundary, &inp, o, p, s),
                            1 => separable_3d_avx2(ks, dims, boundary, &inp, o, p, s),
                            2 => separable_3d(fuse, ks, dims, boundary, &inp, o, p, s),
                            _ => separable_3d(false, ks, dims, boundary, &inp, o, p, s),
                        };
                        out.push(total);
                        // The y axis alone, as the FFT path's per-axis passes apply it.
                        let mut alone = vec![0.0; w * h * d];
                        let (shape, a) = ([d, h, w], &mut alone);
                        match version {
                            0 => apply_slabs(&ky, d, h, w, boundary, &inp, a, s),
                            1 => slabs_avx2(&ky, shape, boundary, &inp, a, s),
                            2 => slabs(fuse, &ky, shape, boundary, &inp, a, s),
                            _ => slabs(false, &ky, shape, boundary, &inp, a, s),
                        }
                        out.extend(alone);
                        out
                    }));
                }
            }
        }
        assert!(kept >= 70, "{kept} of 96 cases keep mass");
    }

    #[test]
    fn cells_sit_at_their_phase() {
        for (len, phase) in [(1, 0), (3, 128), (1000, 384), (4096, 504)] {
            let values = masses(len, len as u64);
            let c = Cells::from_slice(&values, phase, "test").unwrap();
            for cells in [&c, &c.clone()] {
                assert_eq!(&cells[..], &values[..]);
                assert_eq!(cells.as_ptr() as usize % 4096, phase * 8);
            }
        }
    }

    #[test]
    fn fft_lines_equal_direct() {
        let k = Kernel1d::shift_and_blur(-3.4, 5.0, 4.0).unwrap();
        let inp: Vec<f64> = (0..57).map(|i| ((i * 13) % 7) as f64).collect();
        let line = FftLine::new(&k, inp.len(), &mut FftPlans::default());
        for boundary in [Boundary::Drop, Boundary::Clamp] {
            let mut direct = vec![0.0; inp.len()];
            let id = Kernel1d::identity();
            let (w, mut scratch) = (inp.len(), SeparableScratch::default());
            apply_separable(&k, &id, w, 1, boundary, &inp, &mut direct, &mut scratch);
            let (mut out, mut buf, mut spec) = (vec![0.0; inp.len()], Vec::new(), Vec::new());
            line.apply(&inp, &mut out, boundary, &mut buf, &mut spec);
            for (a, b) in out.iter().zip(&direct) {
                assert!((a - b).abs() < 1e-12);
            }
        }
    }
}
