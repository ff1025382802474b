//! The exact MLMF for deterministic motion: one trajectory of displacements `d_t`.

use haptic_core::{
    Cell, ContactSensor, Error, EvidenceSource, Grid, GridMarginal, LogLikelihood, Reading, Result,
    WallFactors, WallReadings, try_filled, try_zeroed,
};

use crate::correlate::Correlator;
use crate::memory::{
    Counts, EntryLikelihood, Offsets, footprint, footprint_len, index_shift, shifted_box,
};

/// Relative error bound past which an incrementally updated `Z_m(a)` is recomputed exactly.
const REFRESH_RELATIVE_ERROR: f64 = 1e-11;
/// Start cells with posterior weight below this fraction of `1 / N` are skipped by the object
/// marginals' correlation.
const SUPPORT_CUTOFF: f64 = 1e-16;
/// Magnitudes outside `[1 / RESCALE, RESCALE]` trigger a rescale of `Z_m` (and its scale).
const RESCALE: f64 = 1e150;

/// How an object marginal's correlation `C(o) = sum_a W(a) rho(o - a)` is computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Correlation {
    /// Pick the cheapest of the three by their operation counts; the FFT only when the
    /// memory's likelihood ratios span at most [`FFT_MAX_RANGE`], where it is exact to rounding.
    #[default]
    Auto,
    /// Over the start cells with weight: `O(|supp W| N)`, all terms positive.
    Direct,
    /// Over the memory's support (offsets some reading touched): `O(|S| N)`.
    Sparse,
    /// Zero-padded FFT convolution over every axis: `O(P log P)` for `P ~ 2^D N`. Its error is
    /// absolute, about `1e-16 max(rho) sum(W)` per cell: cells whose correlation is far below
    /// the largest term (memories of many confident readings) lose their relative precision.
    Fft,
}

/// The largest ratio `max(rho) / min(rho > 0)` of a memory for which [`Correlation::Auto`] may
/// choose the FFT: its absolute error then stays below about `1e-12` of every cell's value.
pub const FFT_MAX_RANGE: f64 = 1e4;

/// Undo record of one staged object reading.
#[derive(Clone, Debug, Default)]
struct Undo {
    active: bool,
    displacement: usize,
    counts: Counts,
    ratio: f64,
    hard_here: bool,
    hard: u32,
    log_const: f64,
    visited: usize,
    touched: usize,
    hard_list: usize,
    scale: f64,
    /// `(offset, acc, hits)` of the footprint before the change.
    footprint: Vec<(usize, f64, u32)>,
    z_swapped: bool,
}

/// One object's memory, its dense caches and its `Z_m`.
#[derive(Clone, Debug)]
struct Object {
    prior: Vec<f64>,
    /// Reading counts per displacement (offset grid).
    counts: Vec<Counts>,
    /// Cached per displacement: soft log-ratio, and whether it is a hard constraint.
    ratio: Vec<f64>,
    is_hard: Vec<bool>,
    /// Displacements with readings, in the order first seen (the K entries of the memory).
    visited: Vec<u32>,
    /// Per offset: sum of soft log-ratios over the displacements whose footprint covers it, and
    /// the number of hard displacements covering it.
    acc: Vec<f64>,
    hits: Vec<u32>,
    hard: u32,
    hard_list: Vec<u32>,
    /// Offsets some reading's footprint covers (the support of `rho - base`), with a flag.
    touched: Vec<u32>,
    touched_flag: Vec<bool>,
    /// `sum_soft ln g(y, 0) + sum_hard ln g(y, 1)`: the part of `ln rho` common to all offsets.
    log_const: f64,
    /// `rho_rel = rho / exp(log_const + scale)`; `z` holds `Z_m / exp(log_const + scale)`.
    scale: f64,
    z: Vec<f64>,
    z_err: Vec<f64>,
    z_next: Vec<f64>,
    err_next: Vec<f64>,
    undo: Undo,
}

/// Bytes per offset-grid entry of one object: counts, ratio, hard flag, acc, hits, touched flag.
const PER_OFFSET: usize = std::mem::size_of::<Counts>() + 8 + 1 + 8 + 4 + 1;
/// Bytes per footprint entry of an object's undo record.
const UNDO_ENTRY: usize = std::mem::size_of::<(usize, f64, u32)>();

impl Object {
    fn new(prior: Vec<f64>, offsets: usize, footprint: usize) -> Result<Self> {
        let n = prior.len();
        let total: f64 = prior.iter().sum();
        let k = offsets;
        let what = "an object's memory";
        let mut undo_footprint = Vec::new();
        undo_footprint
            .try_reserve_exact(footprint)
            .map_err(|_| Error::OutOfMemory {
                what,
                bytes: footprint as u128 * UNDO_ENTRY as u128,
            })?;
        Ok(Object {
            prior,
            counts: try_filled(k, Counts::default(), what)?,
            ratio: try_zeroed(k, what)?,
            is_hard: try_filled(k, false, what)?,
            visited: Vec::new(),
            acc: try_zeroed(k, what)?,
            hits: try_filled(k, 0u32, what)?,
            hard: 0,
            hard_list: Vec::new(),
            touched: Vec::new(),
            touched_flag: try_filled(k, false, what)?,
            log_const: 0.0,
            scale: 0.0,
            z: try_filled(n, total, what)?,
            z_err: try_filled(n, n as f64 * f64::EPSILON * total, what)?,
            z_next: try_zeroed(n, what)?,
            err_next: try_zeroed(n, what)?,
            undo: Undo {
                footprint: undo_footprint,
                ..Undo::default()
            },
        })
    }

    /// `rho_rel` at an offset index.
    #[inline]
    fn rho(&self, i: usize) -> f64 {
        if self.hits[i] == self.hard {
            (self.acc[i] - self.scale).exp()
        } else {
            0.0
        }
    }

    /// `rho_rel` at offsets no reading touched.
    fn base(&self) -> f64 {
        if self.hard == 0 {
            (-self.scale).exp()
        } else {
            0.0
        }
    }

    fn bytes(&self) -> usize {
        self.prior.len() * 8 * 5
            + self.counts.len() * PER_OFFSET
            + (self.visited.capacity() + self.hard_list.capacity() + self.touched.capacity()) * 4
            + self.undo.footprint.capacity() * UNDO_ENTRY
    }
}

/// The exact filter over one trajectory.
#[derive(Clone, Debug)]
pub(crate) struct Exact<const D: usize> {
    grid: Grid<D>,
    off: Offsets<D>,
    sensor: ContactSensor,
    /// The footprint `B` (the sensor's Chebyshev box, clipped per axis to what a grid can hold).
    foot: Vec<[i64; D]>,
    agent_prior: Vec<f64>,
    /// Cumulative displacement `d_t`.
    d: [i64; D],
    /// `v_rel(a)`: feasibility and agent-only likelihoods, scaled by `exp(v_scale)`.
    v: Vec<f64>,
    v_next: Vec<f64>,
    v_scale: f64,
    v_next_scale: f64,
    /// `v(a) * pi_a(a)`: nonzero exactly for the start cells still possible.
    live: Vec<f64>,
    objects: Vec<Object>,
    /// `w_rel(a) = v pi_a prod Z`, scaled by `exp(w_scale)`, and its sum.
    w: Vec<f64>,
    w_next: Vec<f64>,
    w_scale: f64,
    w_next_scale: f64,
    w_total: f64,
    walls: WallFactors<D>,
    /// Scratch: the offsets of one reading's footprint.
    deltas: Vec<usize>,
}

/// The sensor's footprint radii on a grid: `r_k = min(r, n_k - 1)` per axis (an object and the
/// agent are never further apart on a grid).
fn footprint_radii<const D: usize>(grid: Grid<D>, radius: usize) -> [i64; D] {
    grid.dims().map(|n| radius.min(n - 1) as i64)
}

impl<const D: usize> Exact<D> {
    pub fn new(
        agent_prior: &GridMarginal<D>,
        object_priors: &[GridMarginal<D>],
        sensor: ContactSensor,
    ) -> Result<Self> {
        let grid = agent_prior.grid();
        for p in object_priors {
            grid.ensure_same(&p.grid())?;
        }
        let off = Offsets::new(grid);
        // Without objects no reading touches a memory: no footprint.
        let foot = if object_priors.is_empty() {
            Vec::new()
        } else {
            footprint(footprint_radii(grid, sensor.radius()))?
        };
        let mut deltas = Vec::new();
        deltas
            .try_reserve_exact(foot.len())
            .map_err(|_| Error::OutOfMemory {
                what: "the sensor footprint",
                bytes: foot.len() as u128 * 8,
            })?;
        let n = grid.len();
        let mut f = Exact {
            grid,
            off,
            sensor,
            agent_prior: agent_prior.mass().to_vec(),
            d: [0; D],
            v: vec![1.0; n],
            v_next: vec![0.0; n],
            v_scale: 0.0,
            v_next_scale: 0.0,
            live: agent_prior.mass().to_vec(),
            objects: object_priors
                .iter()
                .map(|p| Object::new(p.mass().to_vec(), off.len(), foot.len()))
                .collect::<Result<_>>()?,
            w: vec![0.0; n],
            w_next: vec![0.0; n],
            w_scale: 0.0,
            w_next_scale: 0.0,
            w_total: 0.0,
            walls: WallFactors::new(grid),
            deltas,
            foot,
        };
        let total = f.combine(false);
        if total.is_nan() || total <= 0.0 {
            return Err(Error::EmptyPrior {
                what: "the joint prior".into(),
            });
        }
        f.commit_w(total);
        Ok(f)
    }

    pub fn num_objects(&self) -> usize {
        self.objects.len()
    }

    pub fn displacement(&self) -> [i64; D] {
        self.d
    }

    /// Number of distinct displacements in each object's memory.
    pub fn memory_entries(&self) -> Vec<usize> {
        self.objects.iter().map(|o| o.visited.len()).collect()
    }

    /// The bytes a filter on `grid` with `m` objects and a sensor of `radius` allocates up front
    /// (its memory then grows only by the lists of visited displacements, at most the offset
    /// grid): the per-cell buffers, each object's offset-grid caches, and, with objects, the
    /// footprint, its scratch offsets and each object's undo record of it.
    pub fn bytes_needed(grid: Grid<D>, m: usize, radius: usize) -> u128 {
        let n = grid.len() as u128;
        let k = Offsets::len_u128(grid);
        let foot = if m == 0 {
            0
        } else {
            footprint_len(footprint_radii(grid, radius))
        };
        let per_object = n * 8 * 5 + k * PER_OFFSET as u128 + foot * UNDO_ENTRY as u128;
        n * 8 * 6 + foot * (8 * D as u128 + 8) + m as u128 * per_object
    }

    pub fn memory_bytes(&self) -> usize {
        let n = self.grid.len();
        let extents: usize = self.grid.dims().iter().sum();
        8 * (n * 5 + extents)
            + self.foot.capacity() * 8 * D
            + self.deltas.capacity() * 8
            + self.objects.iter().map(Object::bytes).sum::<usize>()
    }

    /// `ln P(data)`.
    pub fn log_evidence(&self) -> f64 {
        self.v_scale
            + self
                .objects
                .iter()
                .map(|o| o.log_const + o.scale)
                .sum::<f64>()
            + self.w_scale
            + self.w_total.ln()
    }

    /// Computes `w_next = v' pi_a prod Z'` (with `v'` = `v_next` when `walls`, and `z_next` for
    /// each object with a staged reading) and returns its sum; redoes the product in log space
    /// when it underflows, so that only a true zero reports zero evidence.
    fn combine(&mut self, walls: bool) -> f64 {
        self.w_next_scale = 0.0;
        if self
            .objects
            .iter()
            .any(|o| o.log_const == f64::NEG_INFINITY)
        {
            return 0.0;
        }
        let v = if walls { &self.v_next } else { &self.v };
        let z_of = |o: &Object, a: usize| {
            if o.undo.z_swapped {
                o.z_next[a]
            } else {
                o.z[a]
            }
        };
        let mut total = 0.0;
        for (a, w) in self.w_next.iter_mut().enumerate() {
            let mut p = v[a] * self.agent_prior[a];
            if p != 0.0 {
                for o in &self.objects {
                    p *= z_of(o, a);
                }
            }
            *w = p;
            total += p;
        }
        if total > 1e-280 || total.is_nan() {
            return total;
        }
        let mut max = f64::NEG_INFINITY;
        for (a, w) in self.w_next.iter_mut().enumerate() {
            let mut lp = v[a].ln() + self.agent_prior[a].ln();
            if lp != f64::NEG_INFINITY {
                for o in &self.objects {
                    lp += z_of(o, a).ln();
                }
            }
            *w = lp;
            max = max.max(lp);
        }
        if max == f64::NEG_INFINITY || max.is_nan() {
            return 0.0;
        }
        let mut total = 0.0;
        for w in self.w_next.iter_mut() {
            *w = (*w - max).exp();
            total += *w;
        }
        self.w_next_scale = max;
        total
    }

    fn commit_w(&mut self, total: f64) {
        std::mem::swap(&mut self.w, &mut self.w_next);
        self.w_scale = self.w_next_scale;
        self.w_total = total;
    }

    /// The measured move: `d <- d + delta`; start cells whose trajectory leaves the grid drop.
    pub fn predict(&mut self, delta: [i64; D]) -> Result<()> {
        let zero = Error::ZeroEvidence {
            during: EvidenceSource::Motion,
        };
        let mut nd = [0i64; D];
        for k in 0..D {
            match self.d[k].checked_add(delta[k]) {
                Some(v) => nd[k] = v,
                None => return Err(zero),
            }
        }
        if self.off.index(nd).is_none() {
            return Err(zero);
        }
        let g = self.grid;
        let inside = shifted_box(g, nd);
        let mut kept = 0.0;
        g.for_each_run_in(&inside, |r| {
            kept += self.w[r].iter().sum::<f64>();
        });
        if kept.is_nan() || kept <= 0.0 {
            return Err(zero);
        }
        // Zero every start cell outside the box, line by line.
        let x = inside[0].clone();
        let w = g.width();
        let (v, wt, live) = (&mut self.v, &mut self.w, &mut self.live);
        g.for_each_line(|s, outer| {
            let line_inside = (1..D).all(|k| inside[k].contains(&outer[k]));
            let mut clear = |r: std::ops::Range<usize>| {
                v[r.clone()].fill(0.0);
                wt[r.clone()].fill(0.0);
                live[r].fill(0.0);
            };
            if line_inside && !x.is_empty() {
                clear(s..s + x.start);
                clear(s + x.end..s + w);
            } else {
                clear(s..s + w);
            }
        });
        self.w_total = kept;
        self.d = nd;
        self.rescale_v();
        Ok(())
    }

    fn rescale_v(&mut self) {
        let max = self.v.iter().copied().fold(0.0, f64::max);
        if max > 0.0 && !(1.0 / RESCALE..=RESCALE).contains(&max) {
            self.v.iter_mut().for_each(|v| *v /= max);
            self.v_scale += max.ln();
        }
    }

    /// Fills `v_next` with `v(a) * walls(a + d)` for the separable wall factors in `self.walls`.
    fn stage_walls(&mut self, walls: &WallReadings<D>) {
        let g = self.grid;
        // Scaled per axis, in log space: tiny wall probabilities must not underflow.
        let log_scale = self.sensor.scaled_wall_factors(g, walls, &mut self.walls);
        let d = self.d;
        let inside = shifted_box(g, d);
        let x = inside[0].clone();
        let w = g.width();
        let (v, vn, f) = (&self.v, &mut self.v_next, &self.walls);
        let fx = f.axis(0);
        g.for_each_line(|s, outer| {
            let line = &mut vn[s..s + w];
            if x.is_empty() || !(1..D).all(|k| inside[k].contains(&outer[k])) {
                line.fill(0.0);
                return;
            }
            let mut outer_factor = 1.0;
            for k in 1..D {
                outer_factor *= f.axis(k)[(outer[k] as i64 + d[k]) as usize];
            }
            line[..x.start].fill(0.0);
            line[x.end..].fill(0.0);
            let tx = (x.start as i64 + d[0]) as usize;
            for ((o, &vv), &fv) in line[x.clone()]
                .iter_mut()
                .zip(&v[s + x.start..s + x.end])
                .zip(&fx[tx..tx + x.len()])
            {
                *o = vv * outer_factor * fv;
            }
        });
        self.v_next_scale = self.v_scale + log_scale;
        self.rescale_v_next();
    }

    /// Keeps `v_next` in range by moving a factor into its scale.
    fn rescale_v_next(&mut self) {
        let max = self.v_next.iter().copied().fold(0.0, f64::max);
        if max > 0.0 && !(1.0 / RESCALE..=RESCALE).contains(&max) {
            self.v_next.iter_mut().for_each(|v| *v /= max);
            self.v_next_scale += max.ln();
        }
    }

    /// An agent-only log-likelihood (a known-map feature, say), evaluated at the agent's cell.
    pub fn update_agent<L>(&mut self, model: &L) -> Result<()>
    where
        L: LogLikelihood<Cell<D>> + ?Sized,
    {
        let g = self.grid;
        let d = self.d;
        // v' (a) = v(a) * exp(l(a + d) - max), over the start cells still possible: the
        // log-likelihoods first, line by line over the start cells whose agent cell `a + d` is
        // on the grid (`-inf` elsewhere), then weighed in place.
        let inside = shifted_box(g, d);
        let x = inside[0].clone();
        let w = g.width();
        let (v, vn) = (&self.v, &mut self.v_next);
        g.for_each_line(|s, outer| {
            let line = &mut vn[s..s + w];
            if x.is_empty() || !(1..D).all(|k| inside[k].contains(&outer[k])) {
                line.fill(f64::NEG_INFINITY);
                return;
            }
            line[..x.start].fill(f64::NEG_INFINITY);
            line[x.end..].fill(f64::NEG_INFINITY);
            let mut agent = Cell::at(std::array::from_fn(|k| (outer[k] as i64 + d[k]) as usize));
            for (ax, (l, &va)) in x
                .clone()
                .zip(line[x.clone()].iter_mut().zip(&v[s + x.start..]))
            {
                *l = if va == 0.0 {
                    f64::NEG_INFINITY
                } else {
                    agent.0[0] = (ax as i64 + d[0]) as usize;
                    model.log_likelihood(&agent)
                };
            }
        });
        let (_, max) = haptic_core::logspace::weigh_logs_in_place(&self.v, &mut self.v_next)
            .map_err(|e| match e {
                // Name the agent's cell, not the start cell: only start cells inside the
                // shifted box were asked, so `a + d` is on the grid.
                Error::InvalidLikelihood { index, value } => Error::InvalidLikelihood {
                    index: (index as isize + index_shift(g.strides(), d)) as usize,
                    value,
                },
                e => e,
            })?;
        // Log-likelihoods near `f64::MAX` can push the log scale past it: the evidence is then
        // no number, and the marginals would be NaN.
        if !(self.v_scale + max).is_finite() {
            return Err(Error::InvalidParameter {
                name: "log-likelihood",
                reason: format!(
                    "a largest value of {max} on top of the evidence so far ({}) overflows",
                    self.v_scale
                ),
            });
        }
        self.v_next_scale = self.v_scale + max;
        self.rescale_v_next();
        let total = self.combine(true);
        if !(total > 0.0 && total.is_finite()) {
            return Err(Error::ZeroEvidence {
                during: EvidenceSource::Measurement,
            });
        }
        self.commit_v();
        self.commit_w(total);
        Ok(())
    }

    fn commit_v(&mut self) {
        std::mem::swap(&mut self.v, &mut self.v_next);
        self.v_scale = self.v_next_scale;
        for ((l, &v), &p) in self.live.iter_mut().zip(&self.v).zip(&self.agent_prior) {
            *l = v * p;
        }
    }

    /// A reading: walls (agent-only) and one contact entry per object.
    pub fn update(&mut self, reading: &Reading<D>) -> Result<()> {
        reading.ensure_objects(self.objects.len())?;
        if reading.is_empty() {
            return Ok(());
        }
        let walls = !reading.walls.is_empty();
        if walls {
            self.stage_walls(&reading.walls);
        }
        let di = self
            .off
            .index(self.d)
            .expect("the displacement of a live filter lies on the offset grid");
        for (m, y) in reading.contacts.iter().enumerate() {
            if let Some(y) = *y {
                self.stage_object(m, y, di);
            }
        }
        let total = self.combine(walls);
        if !(total > 0.0 && total.is_finite()) {
            for o in &mut self.objects {
                undo(o);
            }
            return Err(Error::ZeroEvidence {
                during: EvidenceSource::Measurement,
            });
        }
        for o in &mut self.objects {
            if o.undo.z_swapped {
                std::mem::swap(&mut o.z, &mut o.z_next);
                std::mem::swap(&mut o.z_err, &mut o.err_next);
            }
            o.undo.active = false;
            o.undo.z_swapped = false;
        }
        if walls {
            self.commit_v();
        }
        self.commit_w(total);
        Ok(())
    }

    #[allow(clippy::needless_range_loop)] // indexes several per-cell arrays at once
    /// Adds reading `y` of object `m` at displacement index `di` to its memory (with an undo
    /// record) and computes the tentative `Z_m` into `z_next`.
    fn stage_object(&mut self, m: usize, y: bool, di: usize) {
        let (pd, pf) = (self.sensor.p_detect(), self.sensor.p_false());
        let off = self.off;
        let grid = self.grid;
        let foot = &self.foot;
        let live = &self.live;
        let deltas = &mut self.deltas;
        let o = &mut self.objects[m];
        let c0 = o.counts[di];
        let old = EntryLikelihood::of(c0, pd, pf);
        o.undo = Undo {
            active: true,
            displacement: di,
            counts: c0,
            ratio: o.ratio[di],
            hard_here: o.is_hard[di],
            hard: o.hard,
            log_const: o.log_const,
            visited: o.visited.len(),
            touched: o.touched.len(),
            hard_list: o.hard_list.len(),
            scale: o.scale,
            footprint: std::mem::take(&mut o.undo.footprint),
            z_swapped: true,
        };
        o.undo.footprint.clear();
        let mut c1 = c0;
        if y {
            c1.ones += 1;
        } else {
            c1.zeros += 1;
        }
        if c0 == Counts::default() {
            o.visited.push(di as u32);
        }
        o.counts[di] = c1;
        let new = EntryLikelihood::of(c1, pd, pf);
        o.log_const = o.log_const - old.constant() + new.constant();
        if new.constant() == f64::NEG_INFINITY {
            o.log_const = f64::NEG_INFINITY;
        }
        let became_hard = !old.is_hard() && new.is_hard();
        o.ratio[di] = new.log_ratio();
        o.is_hard[di] = new.is_hard();
        if became_hard {
            o.hard += 1;
            o.hard_list.push(di as u32);
        }
        // The footprint d + B on the offset grid: recompute its caches from the memory.
        let dd = off.offset(di);
        deltas.clear();
        for e in foot {
            if let Some(i) = off.index(std::array::from_fn(|k| dd[k] + e[k])) {
                deltas.push(i);
            }
        }
        let old_hard = o.undo.hard;
        for &i in deltas.iter() {
            o.undo.footprint.push((i, o.acc[i], o.hits[i]));
            let s = off.offset(i);
            let (mut acc, mut hits) = (0.0, 0u32);
            for e in foot {
                if let Some(j) = off.index(std::array::from_fn(|k| s[k] - e[k])) {
                    if o.is_hard[j] {
                        hits += 1;
                    } else {
                        acc += o.ratio[j];
                    }
                }
            }
            o.acc[i] = acc;
            o.hits[i] = hits;
            if !o.touched_flag[i] {
                o.touched_flag[i] = true;
                o.touched.push(i as u32);
            }
        }
        // Tentative Z.
        let n = grid.len();
        if became_hard {
            // Only offsets inside this footprint can survive: recompute exactly.
            o.z_next.fill(0.0);
            for &i in deltas.iter() {
                let rho = o.rho(i);
                if rho != 0.0 {
                    axpy_shifted(grid, off.offset(i), rho, &o.prior, &mut o.z_next);
                }
            }
            o.err_next
                .iter_mut()
                .zip(&o.z_next)
                .for_each(|(e, z)| *e = 4.0 * deltas.len() as f64 * f64::EPSILON * z);
        } else {
            o.z_next.copy_from_slice(&o.z);
            o.err_next.copy_from_slice(&o.z_err);
            for (k, &i) in deltas.iter().enumerate() {
                let (_, acc_old, hits_old) = o.undo.footprint[k];
                let rho_old = if hits_old == old_hard {
                    (acc_old - o.scale).exp()
                } else {
                    0.0
                };
                let delta = o.rho(i) - rho_old;
                if delta != 0.0 {
                    let off_i = off.offset(i);
                    axpy_shifted(grid, off_i, delta, &o.prior, &mut o.z_next);
                    axpy_shifted(
                        grid,
                        off_i,
                        2.0 * f64::EPSILON * delta.abs(),
                        &o.prior,
                        &mut o.err_next,
                    );
                }
            }
            for a in 0..n {
                if live[a] == 0.0 {
                    continue;
                }
                o.err_next[a] += 2.0 * f64::EPSILON * o.z_next[a].abs();
                if o.z_next[a] < 0.0 || o.err_next[a] > REFRESH_RELATIVE_ERROR * o.z_next[a] {
                    let z = z_exact(o, grid, off, foot, a);
                    o.z_next[a] = z;
                    o.err_next[a] = grid.len() as f64 * f64::EPSILON * z;
                }
            }
        }
        // Start cells already ruled out never come back: keep their Z at zero, so that only
        // live cells steer the rescaling below.
        for (a, (z, e)) in o.z_next.iter_mut().zip(o.err_next.iter_mut()).enumerate() {
            if live[a] == 0.0 {
                *z = 0.0;
                *e = 0.0;
            }
        }
        // Keep the magnitudes of Z in range by moving a factor into the object's scale.
        let max = o.z_next.iter().copied().fold(0.0, f64::max);
        if max > 0.0 && !(1.0 / RESCALE..=RESCALE).contains(&max) {
            o.z_next.iter_mut().for_each(|z| *z /= max);
            o.err_next.iter_mut().for_each(|e| *e /= max);
            o.scale += max.ln();
        }
    }
}

/// `out[a] += alpha * src[a + delta]` for every cell `a` with `a + delta` on the grid.
fn axpy_shifted<const D: usize>(
    grid: Grid<D>,
    delta: [i64; D],
    alpha: f64,
    src: &[f64],
    out: &mut [f64],
) {
    let shift = index_shift(grid.strides(), delta);
    grid.for_each_run_in(&shifted_box(grid, delta), |a| {
        let s = (a.start as isize + shift) as usize;
        for (d, v) in out[a.clone()].iter_mut().zip(&src[s..s + a.len()]) {
            *d += alpha * v;
        }
    });
}

/// `Z_m(a) = sum_o pi_m(o) rho_rel(o - a)`, summed from scratch (all terms non-negative).
fn z_exact<const D: usize>(
    o: &Object,
    grid: Grid<D>,
    off: Offsets<D>,
    foot: &[[i64; D]],
    a: usize,
) -> f64 {
    let c = grid.cell_inside(a);
    if let Some(&first) = o.hard_list.first() {
        // Every surviving offset lies in the footprint of each hard displacement.
        let h = off.offset(first as usize);
        let mut z = 0.0;
        for e in foot {
            let d: [i64; D] = std::array::from_fn(|k| h[k] + e[k]);
            if let (Some(i), Some(t)) = (off.index(d), grid.offset(c, d)) {
                z += o.prior[grid.index_inside(t)] * o.rho(i);
            }
        }
        z
    } else {
        // Offsets `o - a` of the cells of one x-line are consecutive on the offset grid.
        let mut z = 0.0;
        let w = grid.width();
        grid.for_each_line(|s, outer| {
            let mut first = [0i64; D];
            for k in 1..D {
                first[k] = outer[k] as i64 - c[k] as i64;
            }
            first[0] = -(c[0] as i64);
            let i0 = off
                .index(first)
                .expect("offsets between cells lie on the offset grid");
            // A local sum per line keeps the total out of memory inside the closure.
            let mut line = 0.0;
            for (x, &p) in o.prior[s..s + w].iter().enumerate() {
                if p != 0.0 {
                    line += p * o.rho(i0 + x);
                }
            }
            z += line;
        });
        z
    }
}

/// Reverts a staged reading (no-op when none is staged).
fn undo(o: &mut Object) {
    if !o.undo.active {
        return;
    }
    let u = &mut o.undo;
    let di = u.displacement;
    o.counts[di] = u.counts;
    o.ratio[di] = u.ratio;
    o.is_hard[di] = u.hard_here;
    o.hard = u.hard;
    o.log_const = u.log_const;
    o.scale = u.scale;
    o.visited.truncate(u.visited);
    o.hard_list.truncate(u.hard_list);
    for &i in &o.touched[u.touched..] {
        o.touched_flag[i as usize] = false;
    }
    o.touched.truncate(u.touched);
    for &(i, acc, hits) in &u.footprint {
        o.acc[i] = acc;
        o.hits[i] = hits;
    }
    u.active = false;
    u.z_swapped = false;
}

impl<const D: usize> Exact<D> {
    /// The agent's marginal at time t: `P(A_t = a + d) = w(a) / E`.
    pub fn agent_mass(&self) -> Vec<f64> {
        let g = self.grid;
        let mut out = vec![0.0; g.len()];
        let shift = index_shift(g.strides(), self.d);
        g.for_each_run_in(&shifted_box(g, self.d), |a| {
            let t = (a.start as isize + shift) as usize;
            out[t..t + a.len()].copy_from_slice(&self.w[a]);
        });
        // A subnormal total (a move that kept only subnormal masses) has no finite inverse.
        haptic_core::logspace::divide_by_normaliser(&mut out, self.w_total);
        out
    }

    #[allow(clippy::needless_range_loop)] // indexes several per-cell arrays at once
    /// `W_m(a) = v pi_a prod_{k != m} Z_k(a)` for every m at once (prefix and suffix products,
    /// never `w / Z_m`), each scaled to a maximum of 1. Falls back to log space per cell when
    /// the plain product underflows. `only`: just that object's (the others come back empty).
    fn weights_excluding(&self, only: Option<usize>) -> Vec<Vec<f64>> {
        let m = self.objects.len();
        let n = self.grid.len();
        let wanted = |k: usize| only.is_none_or(|j| j == k);
        let mut out: Vec<Vec<f64>> = (0..m)
            .map(|k| if wanted(k) { vec![0.0; n] } else { Vec::new() })
            .collect();
        let mut prefix = vec![0.0; m + 1];
        let mut log_mode = false;
        for a in 0..n {
            let base = self.v[a] * self.agent_prior[a];
            if base == 0.0 {
                continue;
            }
            prefix[0] = base;
            for k in 0..m {
                prefix[k + 1] = prefix[k] * self.objects[k].z[a];
            }
            let mut suffix = 1.0;
            for k in (0..m).rev() {
                if let Some(w) = out[k].get_mut(a) {
                    *w = prefix[k] * suffix;
                }
                suffix *= self.objects[k].z[a];
            }
        }
        for (k, wk) in out.iter_mut().enumerate().filter(|(k, _)| wanted(*k)) {
            let max = wk.iter().copied().fold(0.0, f64::max);
            if max > 0.0 && max < 1e-250 {
                log_mode = true;
            }
            if max == 0.0 && self.objects[k].z.iter().any(|&z| z > 0.0) {
                log_mode = true;
            }
        }
        if log_mode {
            for (k, wk) in out.iter_mut().enumerate().filter(|(k, _)| wanted(*k)) {
                let mut max = f64::NEG_INFINITY;
                for (a, w) in wk.iter_mut().enumerate() {
                    let mut lp = (self.v[a] * self.agent_prior[a]).ln();
                    for (j, o) in self.objects.iter().enumerate() {
                        if j != k {
                            lp += o.z[a].ln();
                        }
                    }
                    *w = lp;
                    max = max.max(lp);
                }
                for w in wk.iter_mut() {
                    *w = if max == f64::NEG_INFINITY {
                        0.0
                    } else {
                        (*w - max).exp()
                    };
                }
            }
        }
        out
    }

    /// The marginal of object `m` (row-major masses), with the chosen correlation.
    ///
    /// Start cells whose posterior weight `w(a) / E` is below `1e-16 / N` are left out of the
    /// correlation: object m's marginal is `sum_a (w(a) / E) P(O_m | A_0 = a)`, so together they
    /// move it by less than 1e-16 in total variation.
    ///
    /// `only`: compute just that object's marginal (the others come back empty).
    pub fn object_masses(
        &self,
        how: Correlation,
        corr: &Correlator<D>,
        only: Option<usize>,
    ) -> Vec<Vec<f64>> {
        let mut weights = self.weights_excluding(only);
        let n = self.grid.len();
        let threshold = SUPPORT_CUTOFF * self.w_total / n as f64;
        let live: Vec<bool> = self.w.iter().map(|&w| w > threshold).collect();
        let support: Vec<usize> = (0..n).filter(|&a| live[a]).collect();
        self.objects
            .iter()
            .zip(weights.iter_mut())
            .enumerate()
            .map(|(m, (o, wm))| {
                if only.is_some_and(|k| k != m) {
                    return Vec::new();
                }
                wm.iter_mut()
                    .zip(&live)
                    .filter(|(_, l)| !**l)
                    .for_each(|(w, _)| *w = 0.0);
                self.object_mass(o, wm, &support, how, corr)
            })
            .collect()
    }

    fn object_mass(
        &self,
        o: &Object,
        wm: &[f64],
        support: &[usize],
        how: Correlation,
        corr: &Correlator<D>,
    ) -> Vec<f64> {
        let g = self.grid;
        let off = self.off;
        let n = g.len();
        let how = match how {
            Correlation::Auto => {
                let direct = support.len() as f64 * n as f64;
                let sparse = o.touched.len() as f64 * n as f64;
                let (lo, hi) = (0..off.len())
                    .map(|i| o.rho(i))
                    .filter(|&r| r > 0.0)
                    .fold((f64::INFINITY, 0.0f64), |(lo, hi), r| {
                        (lo.min(r), hi.max(r))
                    });
                let fft = if hi <= FFT_MAX_RANGE * lo {
                    corr.cost()
                } else {
                    f64::INFINITY
                };
                if direct <= sparse && direct <= fft {
                    Correlation::Direct
                } else if sparse <= fft {
                    Correlation::Sparse
                } else {
                    Correlation::Fft
                }
            }
            h => h,
        };
        let mut c = vec![0.0; n];
        match how {
            Correlation::Direct | Correlation::Auto => {
                let rho: Vec<f64> = (0..off.len()).map(|i| o.rho(i)).collect();
                let w = g.width();
                for &a in support {
                    let ac = g.cell_inside(a);
                    let wa = wm[a];
                    // The x-line of objects at `outer` meets the offsets `(0 - a_x .., outer - a)`,
                    // consecutive on the offset grid.
                    g.for_each_line(|s, outer| {
                        let mut r0 = w - 1 - ac[0];
                        for k in 1..D {
                            r0 += (outer[k] + g.extent(k) - 1 - ac[k]) * off.strides[k];
                        }
                        for (cv, &r) in c[s..s + w].iter_mut().zip(&rho[r0..r0 + w]) {
                            *cv += wa * r;
                        }
                    });
                }
            }
            Correlation::Sparse => {
                let base = o.base();
                let total: f64 = wm.iter().sum();
                c.fill(base * total);
                for &i in &o.touched {
                    let i = i as usize;
                    let delta = o.rho(i) - base;
                    if delta != 0.0 {
                        // C(o) += delta * W(o - offset).
                        let d = off.offset(i);
                        axpy_shifted(g, d.map(|v| -v), delta, wm, &mut c);
                    }
                }
                c.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            Correlation::Fft => {
                let rho: Vec<f64> = (0..off.len()).map(|i| o.rho(i)).collect();
                corr.correlate(wm, &rho, &mut c);
                c.iter_mut().for_each(|v| *v = v.max(0.0));
            }
        }
        let mut total = 0.0;
        for (cv, &p) in c.iter_mut().zip(&o.prior) {
            *cv *= p;
            total += *cv;
        }
        if !(total > 0.0 && total.is_finite()) {
            // Likelihood ratios far below 1: the sparse sum's cancellations or the FFT's
            // rounding lost every cell the prior allows, and the direct sum has positive terms
            // only. Ratios spanning more than `f64`'s range (the scale follows the live start
            // cells, so others may sit at `exp(+large)`) need the direct sum in log space.
            return if how == Correlation::Direct {
                self.object_mass_in_log_space(o, wm, support)
            } else {
                self.object_mass(o, wm, support, Correlation::Direct, corr)
            };
        }
        c.iter_mut().for_each(|v| *v /= total);
        c
    }

    /// The direct correlation of [`Self::object_mass`] in log space, term by term: exact
    /// whatever the range of the memory's ratios, and slow (the fallback when the linear sums
    /// underflow or overflow). All zero when no cell is possible.
    fn object_mass_in_log_space(&self, o: &Object, wm: &[f64], support: &[usize]) -> Vec<f64> {
        let g = self.grid;
        let off = self.off;
        let mut c = vec![f64::NEG_INFINITY; g.len()];
        for (t, lc) in c.iter_mut().enumerate() {
            if o.prior[t] <= 0.0 {
                continue;
            }
            let oc = g.cell_inside(t);
            let mut acc = f64::NEG_INFINITY;
            for &a in support {
                let ac = g.cell_inside(a);
                let d = std::array::from_fn(|k| oc[k] as i64 - ac[k] as i64);
                let i = off
                    .index(d)
                    .expect("offsets between cells lie on the offset grid");
                if wm[a] > 0.0 && o.hits[i] == o.hard {
                    let term = wm[a].ln() + o.acc[i] - o.scale;
                    acc = haptic_core::logspace::log_add_exp(acc, term);
                }
            }
            *lc = acc + o.prior[t].ln();
        }
        let max = c.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !max.is_finite() {
            return vec![0.0; g.len()];
        }
        c.iter_mut().for_each(|v| *v = (*v - max).exp());
        let total: f64 = c.iter().sum();
        c.iter_mut().for_each(|v| *v /= total);
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use haptic_core::Grid3;

    #[test]
    fn the_footprint_is_budgeted_and_only_built_for_objects() {
        let g = Grid3::new(6, 5, 4).unwrap();
        let foot = |r| footprint_len(footprint_radii(g, r));
        assert_eq!(foot(1), 27);
        // Clipped per axis to what the grid holds: 11 x 9 x 7.
        assert_eq!(foot(100), 693);
        let (small, big) = (Exact::bytes_needed(g, 2, 1), Exact::bytes_needed(g, 2, 100));
        let per_entry = (8 * 3 + 8 + 2 * UNDO_ENTRY) as u128;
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
}
