//! Agent-only likelihoods (wall readings and known-map features): `v` is weighed at the agent's
//! cell `a + d_t` of every start cell `a`, in linear space while it holds the factors and as
//! logarithms below [`V_FLOOR`].

use haptic_core::{Cell, Error, EvidenceSource, LogLikelihood, Result, WallFactors, WallReadings};

use super::{Exact, RESCALE, V_FLOOR, cells_of};
use crate::memory::{
    Region, for_each_line_in, full_region, index_shift, intersect, max_in, shifted_box,
};
use crate::onmap::MapIndex;

/// Per-axis wall factors below this (relative to the axis's largest) are multiplied in log
/// space: a product of two of them could otherwise underflow.
const WALL_FLOOR: f64 = 1e-100;

impl<const D: usize> Exact<D> {
    /// The region of the per-cell passes on `v` and `v_next`: the live region in linear mode
    /// (they are zero outside it), the whole grid in log mode.
    fn v_region(&self) -> Region<D> {
        if self.log_mode {
            full_region(self.grid)
        } else {
            self.live_box.clone()
        }
    }

    /// Fills `v_next` with `v(a) * walls(a + d)` for the separable wall factors in `self.walls`.
    pub(super) fn stage_walls(&mut self, walls: &WallReadings<D>) {
        let g = self.grid;
        // The factors' logarithms first: whether some are too small to multiply linearly.
        self.sensor.wall_log_factors(g, walls, &mut self.walls);
        let tiny = WALL_FLOOR.ln();
        let spread = (0..D).any(|k| {
            let axis = self.walls.axis(k);
            let m = axis.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            axis.iter().any(|&l| l > f64::NEG_INFINITY && l - m < tiny)
        });
        if self.log_mode || spread {
            return self.stage_walls_logs();
        }
        // Scaled per axis, in log space: tiny wall probabilities must not underflow.
        let log_scale = self.sensor.scaled_wall_factors(g, walls, &mut self.walls);
        let d = self.d;
        let inside = shifted_box(g, d);
        // Linear mode: `v` and `v_next` live in the live region (which the shifted box holds).
        let region = self.live_box.clone();
        self.work += cells_of(&region);
        let rx = region[0].clone();
        let x = intersect(&inside, &region)[0].clone();
        let (v, vn, f, live) = (&self.v, &mut self.v_next, &self.walls, &self.live);
        let fx = f.axis(0);
        for_each_line_in(g, &region, |s, outer| {
            let line = &mut vn[s..s + rx.end];
            if x.is_empty() || !(1..D).all(|k| inside[k].contains(&outer[k])) {
                line[rx.clone()].fill(0.0);
                return;
            }
            let mut outer_factor = 1.0;
            for k in 1..D {
                outer_factor *= f.axis(k)[(outer[k] as i64 + d[k]) as usize];
            }
            line[rx.start..x.start].fill(0.0);
            line[x.end..].fill(0.0);
            let tx = (x.start as i64 + d[0]) as usize;
            for (j, ((o, &vv), &fv)) in line[x.clone()]
                .iter_mut()
                .zip(&v[s + x.start..s + x.end])
                .zip(&fx[tx..tx + x.len()])
                .enumerate()
            {
                let p = vv * outer_factor * fv;
                *o = p;
                if p < V_FLOOR && vv > 0.0 && outer_factor > 0.0 && fv > 0.0 {
                    // Each factor is normal: their product's logarithm is exact.
                    *o = if live[s + x.start + j] == 0.0 {
                        0.0
                    } else {
                        vv.ln() + outer_factor.ln() + fv.ln()
                    };
                }
            }
        });
        self.v_next_scale = self.v_scale + log_scale;
        self.rescale_v_next();
    }

    /// [`Exact::stage_walls`] on a known map: `v_next = v(a) * walls(a + d)`, where the
    /// likelihood of the agent's cell is the separable one away from the map's obstacles and
    /// the per-cell rule ([`ContactSensor::wall_log_likelihood_on`]) on its border cells.
    /// Staged as an agent-only log-likelihood; errors when no live start cell can give the
    /// reading (nothing changed but the scratch `v_next`).
    ///
    /// [`ContactSensor::wall_log_likelihood_on`]: haptic_core::ContactSensor::wall_log_likelihood_on
    pub(super) fn stage_walls_on(
        &mut self,
        walls: &WallReadings<D>,
        map: &MapIndex<D>,
    ) -> Result<()> {
        let g = self.grid;
        let mut factors = WallFactors::new(g);
        self.sensor.wall_log_factors(g, walls, &mut factors);
        let border = map.border_log_likelihoods(self.sensor, walls);
        let model = |c: &Cell<D>| match map.border_slot(g.index_inside(*c)) {
            Some(s) => border[s],
            None => (0..D).map(|k| factors.axis(k)[c.0[k]]).sum(),
        };
        let region = self.v_region();
        self.work += 3 * cells_of(&region) + border.len() as u64;
        self.fill_log_likelihoods(&model, &region);
        let max = self.max_log_likelihood(&region)?;
        self.weigh_v_next(max, &region);
        self.rescale_v_next();
        Ok(())
    }

    /// [`Exact::stage_walls`] from the log factors in `self.walls`: in log mode `v_next` is
    /// `v + ln walls`; in linear mode each product is formed in log space (shifted by the
    /// axes' largest factors) and kept linear unless it falls below [`V_FLOOR`].
    fn stage_walls_logs(&mut self) {
        let g = self.grid;
        let d = self.d;
        let inside = shifted_box(g, d);
        let log_mode = self.log_mode;
        let mut shift = [0.0; D];
        if !log_mode {
            for (k, m) in shift.iter_mut().enumerate() {
                let top = self
                    .walls
                    .axis(k)
                    .iter()
                    .copied()
                    .fold(f64::NEG_INFINITY, f64::max);
                *m = if top.is_finite() { top } else { 0.0 };
            }
        }
        let zero = if log_mode { f64::NEG_INFINITY } else { 0.0 };
        let region = self.v_region();
        self.work += cells_of(&region);
        let rx = region[0].clone();
        let x = intersect(&inside, &region)[0].clone();
        let (v, vn, f, live) = (&self.v, &mut self.v_next, &self.walls, &self.live);
        let fx = f.axis(0);
        for_each_line_in(g, &region, |s, outer| {
            let line = &mut vn[s..s + rx.end];
            if x.is_empty() || !(1..D).all(|k| inside[k].contains(&outer[k])) {
                line[rx.clone()].fill(zero);
                return;
            }
            let mut outer_log = 0.0;
            for k in 1..D {
                outer_log += f.axis(k)[(outer[k] as i64 + d[k]) as usize] - shift[k];
            }
            line[rx.start..x.start].fill(zero);
            line[x.end..].fill(zero);
            let tx = (x.start as i64 + d[0]) as usize;
            for (j, ((o, &vv), &fv)) in line[x.clone()]
                .iter_mut()
                .zip(&v[s + x.start..s + x.end])
                .zip(&fx[tx..tx + x.len()])
                .enumerate()
            {
                let l = outer_log + fv - shift[0];
                *o = if log_mode {
                    vv + l
                } else if vv == 0.0 || l == f64::NEG_INFINITY || live[s + x.start + j] == 0.0 {
                    0.0
                } else {
                    let lp = vv.ln() + l;
                    if lp < V_FLOOR.ln() { lp } else { lp.exp() }
                };
            }
        });
        self.v_next_scale = self.v_scale + shift.iter().sum::<f64>();
        self.rescale_v_next();
    }

    /// Keeps `v_next` in range by moving a factor into its scale (linear mode; logarithms of
    /// tiny values, negative, are shifted, and values falling below [`V_FLOOR`] become them).
    fn rescale_v_next(&mut self) {
        if self.log_mode {
            return;
        }
        // `v_next` lives in the live region.
        let (g, region) = (self.grid, self.live_box.clone());
        self.work += cells_of(&region);
        let max = max_in(g, &region, &self.v_next);
        if max > 0.0 && !(1.0 / RESCALE..=RESCALE).contains(&max) {
            let ln_max = max.ln();
            let floor = V_FLOOR.ln();
            let vn = &mut self.v_next;
            g.for_each_run_in(&region, |r| {
                vn[r].iter_mut().for_each(|v| {
                    if *v > 0.0 {
                        let scaled = *v / max;
                        *v = if scaled < V_FLOOR {
                            v.ln() - ln_max
                        } else {
                            scaled
                        };
                    } else if *v < 0.0 {
                        let l = *v - ln_max;
                        *v = if l < floor { l } else { l.exp() };
                    }
                })
            });
            self.v_next_scale += ln_max;
        }
    }

    /// An agent-only log-likelihood (a known-map feature, say), evaluated at the agent's cell.
    pub fn update_agent<L>(&mut self, model: &L) -> Result<()>
    where
        L: LogLikelihood<Cell<D>> + ?Sized,
    {
        if self.try_update_agent(model)? {
            return Ok(());
        }
        self.retry_in_log_mode(|f| f.try_update_agent(model).map(|_| ()))
    }

    /// [`Exact::update_agent`] in the current mode: `Ok(false)` (nothing changed) when linear
    /// mode cannot hold the result.
    fn try_update_agent<L>(&mut self, model: &L) -> Result<bool>
    where
        L: LogLikelihood<Cell<D>> + ?Sized,
    {
        // v' (a) = v(a) * exp(l(a + d) - max), over the start cells still possible: the
        // log-likelihoods first, line by line over the start cells whose agent cell `a + d` is
        // on the grid (`-inf` elsewhere), then weighed in place. Only the region of `v` is
        // visited (in linear mode `v` and `v_next` are zero outside it).
        let region = self.v_region();
        self.work += 3 * cells_of(&region);
        self.fill_log_likelihoods(model, &region);
        let max = self.max_log_likelihood(&region)?;
        self.weigh_v_next(max, &region);
        self.rescale_v_next();
        let Some(total) = self.combine(true) else {
            return Ok(false);
        };
        if !(total > 0.0 && total.is_finite()) {
            return Err(Error::ZeroEvidence {
                during: EvidenceSource::Measurement,
            });
        }
        self.commit_v();
        self.commit_w(total);
        Ok(true)
    }

    /// Fills `v_next` on `region` with the log-likelihood of the agent's cell `a + d` of each
    /// start cell `a` still possible, `-inf` for the others and where `a + d` is off the grid.
    fn fill_log_likelihoods<L>(&mut self, model: &L, region: &Region<D>)
    where
        L: LogLikelihood<Cell<D>> + ?Sized,
    {
        let g = self.grid;
        let d = self.d;
        let dead = if self.log_mode {
            f64::NEG_INFINITY
        } else {
            0.0
        };
        let inside = shifted_box(g, d);
        let rx = region[0].clone();
        let x = intersect(&inside, region)[0].clone();
        let (v, vn) = (&self.v, &mut self.v_next);
        for_each_line_in(g, region, |s, outer| {
            let line = &mut vn[s..s + rx.end];
            if x.is_empty() || !(1..D).all(|k| inside[k].contains(&outer[k])) {
                line[rx.clone()].fill(f64::NEG_INFINITY);
                return;
            }
            line[rx.start..x.start].fill(f64::NEG_INFINITY);
            line[x.end..].fill(f64::NEG_INFINITY);
            let mut agent = Cell::at(std::array::from_fn(|k| (outer[k] as i64 + d[k]) as usize));
            for (ax, (l, &va)) in x
                .clone()
                .zip(line[x.clone()].iter_mut().zip(&v[s + x.start..]))
            {
                *l = if va == dead {
                    f64::NEG_INFINITY
                } else {
                    agent.0[0] = (ax as i64 + d[0]) as usize;
                    model.log_likelihood(&agent)
                };
            }
        });
    }

    /// The largest log-likelihood in `v_next` on `region` over the start cells with mass:
    /// an error for an invalid value (naming the agent's cell), when no start cell with mass
    /// has a finite one, or when it would push the log scale past the range of `f64`.
    fn max_log_likelihood(&self, region: &Region<D>) -> Result<f64> {
        let g = self.grid;
        let d = self.d;
        let mass = if self.log_mode { &self.live } else { &self.v };
        let (mut max, mut failed) = (f64::NEG_INFINITY, None);
        g.for_each_run_in(region, |r| {
            if failed.is_some() {
                return;
            }
            let start = r.start;
            match haptic_core::logspace::max_log_likelihood(&mass[r.clone()], &self.v_next[r]) {
                Ok(m) => max = max.max(m),
                // No mass on this run.
                Err(Error::ZeroEvidence { .. }) => {}
                // Name the agent's cell, not the start cell: only start cells inside the
                // shifted box were asked, so `a + d` is on the grid.
                Err(Error::InvalidLikelihood { index, value }) => {
                    failed = Some(Error::InvalidLikelihood {
                        index: ((start + index) as isize + index_shift(g.strides(), d)) as usize,
                        value,
                    })
                }
                Err(e) => failed = Some(e),
            }
        });
        if let Some(e) = failed {
            return Err(e);
        }
        if max == f64::NEG_INFINITY {
            return Err(Error::ZeroEvidence {
                during: EvidenceSource::Measurement,
            });
        }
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
        Ok(max)
    }

    /// Turns the log-likelihoods in `v_next` into `v' = v exp(l - max)` on `region` (in log
    /// mode `ln v + l`, the scale unchanged), with its scale.
    fn weigh_v_next(&mut self, max: f64, region: &Region<D>) {
        let (vn, v, live) = (&mut self.v_next, &self.v, &self.live);
        if self.log_mode {
            for (l, &va) in vn.iter_mut().zip(v) {
                *l += va;
            }
            self.v_next_scale = self.v_scale;
        } else {
            self.grid.for_each_run_in(region, |r| {
                let (vn, v, live) = (&mut vn[r.clone()], &v[r.clone()], &live[r]);
                for ((l, &va), &live) in vn.iter_mut().zip(v).zip(live) {
                    *l = if va == 0.0 || *l == f64::NEG_INFINITY {
                        0.0
                    } else {
                        let e = *l - max;
                        let p = va * e.exp();
                        if p >= V_FLOOR {
                            p
                        } else if live == 0.0 {
                            0.0
                        } else {
                            // Kept as the product's logarithm (negative): see `V_FLOOR`.
                            va.ln() + e
                        }
                    };
                }
            });
            self.v_next_scale = self.v_scale + max;
        }
    }

    pub(super) fn commit_v(&mut self) {
        std::mem::swap(&mut self.v, &mut self.v_next);
        self.v_scale = self.v_next_scale;
        let log_mode = self.log_mode;
        // Outside the live region `live` is zero and stays so.
        let region = self.live_box.clone();
        self.work += cells_of(&region);
        let (live, v, prior) = (&mut self.live, &self.v, &self.agent_prior);
        self.grid.for_each_run_in(&region, |r| {
            let (live, v, prior) = (&mut live[r.clone()], &v[r.clone()], &prior[r]);
            for ((l, &v), &p) in live.iter_mut().zip(v).zip(prior) {
                *l = if !log_mode {
                    live_mass(v, p)
                } else if v == f64::NEG_INFINITY {
                    0.0
                } else {
                    p
                };
            }
        });
        self.shrink_live_box(region);
    }
}

/// `live` of a start cell in linear mode: `v pi_a`, or the smallest positive `f64` where that
/// product underflows although both factors are positive (a subnormal prior mass, say): the
/// cell stays possible, and `combine` forms its weight in log space.
#[inline]
pub(super) fn live_mass(v: f64, prior: f64) -> f64 {
    let l = v * prior;
    if l == 0.0 && v > 0.0 && prior > 0.0 {
        f64::from_bits(1)
    } else {
        l
    }
}
