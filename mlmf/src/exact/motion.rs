//! The measured move: the cumulative displacement advances, and the start cells whose
//! trajectory leaves the grid are ruled out (and, on a known map, those a caller's predicate
//! rules out: an occupied destination, or another branch's share of a commanded move).

use haptic_core::{Error, EvidenceSource, Result};

use super::{Exact, RESCALE, cells_of};
use crate::memory::{
    Region, fill_outside, intersect, max_in, shifted_box, support_region_in, zero_outside,
};

impl<const D: usize> Exact<D> {
    /// The measured move: `d <- d + delta`; start cells whose trajectory leaves the grid drop.
    pub fn predict(&mut self, delta: [i64; D]) -> Result<()> {
        self.predict_where(delta, None::<fn(usize) -> bool>)
    }

    /// [`Exact::predict`], keeping only the start cells `a` (by index) for which `keep(a)`
    /// holds as well: the others are ruled out like those that leave the grid. Without `keep`
    /// this is [`Exact::predict`] bit for bit. Transactional: on error nothing changes.
    pub fn predict_where(
        &mut self,
        delta: [i64; D],
        keep: Option<impl Fn(usize) -> bool>,
    ) -> Result<()> {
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
        self.work += cells_of(&self.live_box);
        // `w` is zero outside the live region: the same sum over fewer zeros.
        let mut kept = 0.0;
        let kept_region = intersect(&inside, &self.live_box);
        match &keep {
            None => g.for_each_run_in(&kept_region, |r| {
                kept += self.w[r].iter().sum::<f64>();
            }),
            Some(keep) => g.for_each_run_in(&kept_region, |r| {
                for a in r {
                    if keep(a) {
                        kept += self.w[a];
                    }
                }
            }),
        }
        if kept.is_nan() || kept <= 0.0 {
            return Err(zero);
        }
        // Every start cell outside the box becomes impossible; outside the feasible region
        // they already are (in linear mode, outside the live region too: `v`, `w` and `live`
        // are zero there).
        let (impossible, dirty) = if self.log_mode {
            (f64::NEG_INFINITY, self.feasible.clone())
        } else {
            (0.0, self.live_box.clone())
        };
        self.work += 3 * cells_of(&dirty);
        fill_outside(g, &mut self.v, &dirty, &inside, impossible);
        fill_outside(g, &mut self.w, &dirty, &inside, 0.0);
        fill_outside(g, &mut self.live, &dirty, &inside, 0.0);
        if let Some(keep) = &keep {
            // Inside the box only the live region can hold live start cells.
            self.work += cells_of(&kept_region);
            let (v, w, live) = (&mut self.v, &mut self.w, &mut self.live);
            g.for_each_run_in(&kept_region, |r| {
                for a in r {
                    if !keep(a) {
                        (v[a], w[a], live[a]) = (impossible, 0.0, 0.0);
                    }
                }
            });
        }
        self.feasible = intersect(&self.feasible, &inside);
        self.w_total = kept;
        if kept < 1.0 / RESCALE {
            // What is left may be far below the normal range: renormalise (`w` is zero outside
            // its region).
            let w = &mut self.w;
            g.for_each_run_in(&self.w_boxes[0], |r| {
                w[r].iter_mut().for_each(|w| *w /= kept)
            });
            self.w_scale += kept.ln();
            self.w_total = 1.0;
        }
        self.shrink_live_box(intersect(&self.live_box, &inside));
        self.d = nd;
        self.rescale_v();
        Ok(())
    }

    /// Makes the live region the smallest box holding the live start cells inside `within` (a
    /// region holding all of them). In linear mode `v` and `v_next` are cleared on the cells it
    /// loses, which are dead or have no prior mass: outside the live region both stay zero.
    pub(super) fn shrink_live_box(&mut self, within: Region<D>) {
        let g = self.grid;
        self.work += 3 * cells_of(&self.live_box);
        let new = support_region_in(g, &self.live, &within);
        if !self.log_mode {
            zero_outside(g, &mut self.v, &self.live_box, &new);
            zero_outside(g, &mut self.v_next, &self.live_box, &new);
        }
        self.live_box = new;
    }

    /// Keeps `v` in range by moving a factor into its scale (linear mode; `v` lives in the
    /// live region).
    fn rescale_v(&mut self) {
        if self.log_mode {
            return;
        }
        let (g, region) = (self.grid, self.live_box.clone());
        self.work += cells_of(&region);
        let max = max_in(g, &region, &self.v);
        if max > 0.0 && !(1.0 / RESCALE..=RESCALE).contains(&max) {
            let v = &mut self.v;
            g.for_each_run_in(&region, |r| v[r].iter_mut().for_each(|v| *v /= max));
            self.v_scale += max.ln();
            // `w` (still `v pi_a prod Z` in the old units) keeps its value.
            self.w_scale -= max.ln();
        }
    }
}
