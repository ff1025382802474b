//! A static kd-tree for exact nearest-neighbour queries.

use super::{check_points, invalid};
use crate::error::Result;

/// Leaves of the [`KdTree`] hold at most this many points (scanned linearly).
const LEAF: usize = 8;

/// A static kd-tree over `n` points of dimension `d` for exact `p`-nearest-neighbour queries
/// in the Euclidean distance.
///
/// The tree is implicit: the points are permuted so that every node is a contiguous range
/// whose middle element is the splitting point (a median along the axis of widest spread of
/// the range); ranges of at most 8 points are leaves.
#[derive(Clone, Debug)]
pub struct KdTree {
    dim: usize,
    /// The points in tree order, row-major.
    pub(super) points: Vec<f64>,
    /// The original index of every point in tree order.
    index: Vec<usize>,
    /// The tree position of every original index.
    pub(super) position: Vec<usize>,
    /// The splitting axis of the node whose middle element is at this position.
    axis: Vec<usize>,
}

impl KdTree {
    /// Builds the tree over row-major `points` of dimension `dim`. Errors (`InvalidData`) on
    /// no point, ragged rows, a zero dimension or a non-finite value.
    pub fn new(points: &[f64], dim: usize) -> Result<KdTree> {
        let n = check_points(points, dim, "kd-tree")?;
        let mut order: Vec<usize> = (0..n).collect();
        let mut axis = vec![0; n];
        build(points, dim, &mut order, 0, &mut axis);
        let mut sorted = Vec::with_capacity(n * dim);
        let mut position = vec![0; n];
        for (t, &i) in order.iter().enumerate() {
            sorted.extend_from_slice(&points[i * dim..(i + 1) * dim]);
            position[i] = t;
        }
        Ok(KdTree {
            dim,
            points: sorted,
            index: order,
            position,
            axis,
        })
    }

    /// The dimension of the points.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The number of points.
    pub fn len(&self) -> usize {
        self.index.len()
    }

    /// Whether the tree holds no point (never, since construction needs one).
    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// The `p` points nearest to `query` (all of them if there are fewer), written to `out`
    /// as `(index, squared distance)` in increasing distance; `out` is cleared first. Exact.
    /// Errors (`InvalidData`) on a query of the wrong dimension or with a non-finite value.
    pub fn nearest(&self, query: &[f64], p: usize, out: &mut Vec<(usize, f64)>) -> Result<()> {
        if query.len() != self.dim {
            return Err(invalid(
                "nearest neighbours",
                format!(
                    "a query of dimension {} for points of {}",
                    query.len(),
                    self.dim
                ),
            ));
        }
        if !query.iter().all(|v| v.is_finite()) {
            return Err(invalid("nearest neighbours", "non-finite query".into()));
        }
        out.clear();
        if p == 0 {
            return Ok(());
        }
        self.search(query, p, 0, self.len(), out);
        for e in out.iter_mut() {
            e.0 = self.index[e.0];
        }
        Ok(())
    }

    /// Squared distance from `q` to the point at tree position `i`.
    fn dist2(&self, q: &[f64], i: usize) -> f64 {
        self.points[i * self.dim..(i + 1) * self.dim]
            .iter()
            .zip(q)
            .map(|(a, b)| (a - b) * (a - b))
            .sum()
    }

    /// Offers the point at tree position `i` to the sorted candidate list of at most `p`.
    fn offer(&self, q: &[f64], i: usize, p: usize, out: &mut Vec<(usize, f64)>) {
        let s = self.dist2(q, i);
        if out.len() == p {
            if s >= out[p - 1].1 {
                return;
            }
            out.pop();
        }
        let at = out.partition_point(|e| e.1 <= s);
        out.insert(at, (i, s));
    }

    /// Searches the node over tree positions `lo..hi`.
    fn search(&self, q: &[f64], p: usize, lo: usize, hi: usize, out: &mut Vec<(usize, f64)>) {
        if hi - lo <= LEAF {
            for i in lo..hi {
                self.offer(q, i, p, out);
            }
            return;
        }
        let m = lo + (hi - lo) / 2;
        let a = self.axis[m];
        let diff = q[a] - self.points[m * self.dim + a];
        let (first, second) = if diff < 0.0 {
            ((lo, m), (m + 1, hi))
        } else {
            ((m + 1, hi), (lo, m))
        };
        self.search(q, p, first.0, first.1, out);
        self.offer(q, m, p, out);
        if out.len() < p || diff * diff < out[p - 1].1 {
            self.search(q, p, second.0, second.1, out);
        }
    }
}

/// Orders `order` (original indices, the node starting at tree position `start`) into an
/// implicit kd-tree, recording the splitting axes.
fn build(points: &[f64], d: usize, order: &mut [usize], start: usize, axis: &mut [usize]) {
    let n = order.len();
    if n <= LEAF {
        return;
    }
    // The axis of widest spread.
    let mut best = (f64::NEG_INFINITY, 0);
    for a in 0..d {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for &i in order.iter() {
            let v = points[i * d + a];
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if hi - lo > best.0 {
            best = (hi - lo, a);
        }
    }
    let a = best.1;
    let m = n / 2;
    order.select_nth_unstable_by(m, |&i, &j| points[i * d + a].total_cmp(&points[j * d + a]));
    axis[start + m] = a;
    let (left, rest) = order.split_at_mut(m);
    build(points, d, left, start, axis);
    build(points, d, &mut rest[1..], start + m + 1, axis);
}
