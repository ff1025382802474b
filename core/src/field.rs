//! The feature sensing of a [`FeatureSensor`] precomputed on the cell centres of a
//! [`GridFrame`] ([`FeatureField`]).

use std::collections::HashMap;

use crate::error::{Error, Result, try_filled};
use crate::geometry::GridFrame;
use crate::grid::Cell;
use crate::logspace::check_len;
use crate::sensing::{FeatureSensor, FeatureVector};

/// The feature vectors a [`FeatureSensor`] expects at every cell centre of a [`GridFrame`],
/// computed once, so that the likelihood of a measured vector over the whole grid is one
/// divergence per *distinct* expected vector and one table look-up per cell.
///
/// The expected vector of a cell (eq. 3.3 for the nearest corner, edge and surface, and air)
/// depends only on the world, `beta` and the cell's centre, not on the reading. Many cells
/// share it bit for bit: every cell further than about `27 / beta` from every feature expects
/// pure air `[0, 0, 0, 1]`, and where the boxes' faces lie on cell centres or cell
/// boundaries (as in the table scenes), the cells at the same offsets from a face, an edge or a
/// corner expect the same vector. The field stores the distinct vectors once and, per cell,
/// the index of its vector (four bytes a cell). A reading then costs one `1 - JSD` per
/// distinct vector ([`FeatureField::distinct`]; a few thousand for a 50³ table scene of 1 cm
/// cells, against 125,000 cells) and one gather over the cells, a loop dispatched to the
/// widest vectors of the CPU.
///
/// ## Exactness
/// Each value is computed by the same code as [`FeatureReading::likelihood`], at the same
/// cell centre as the grid filters use (`origin + (c + 1/2) * cell_size` per axis, the x
/// coordinate advanced along each line as `haptic_pmf` does): [`FeatureField::likelihoods_into`]
/// gives, bit for bit, the values `FeatureReading::likelihood` gives at every cell centre, and
/// [`FeatureField::log_likelihoods_into`] those of [`LogLikelihood::log_likelihood`].
///
/// [`FeatureReading::likelihood`]: crate::sensing::FeatureReading::likelihood
/// [`LogLikelihood::log_likelihood`]: crate::LogLikelihood::log_likelihood
///
/// ```
/// use haptic_core::sensing::{AxisBox, BoxWorld, FeatureField, FeatureSensor};
/// use haptic_core::{Grid3, GridFrame, LogLikelihood, Point3};
///
/// // A 20 x 20 x 20 volume of 1 cm cells, and a table whose top, edges and corners lie on
/// // cell centres: its top is the centre plane of the cells z = 8.
/// let frame = GridFrame::new(Grid3::new(20, 20, 20)?, 0.01, Point3::origin())?;
/// let centre = |cell: f64| (cell + 0.5) * 0.01;
/// let table = AxisBox::new(
///     Point3::new(centre(3.0), centre(5.0), -0.2),
///     Point3::new(centre(16.0), centre(14.0), centre(8.0)),
/// )?;
/// let sensor = FeatureSensor::new(BoxWorld::new(vec![table]), 300.0)?;
/// let field = FeatureField::new(&sensor, frame)?;
/// assert!(field.distinct() < field.len() / 2); // 2,721 of 8,000
///
/// // The hand feels the top: the likelihood at every cell centre, in the grid's index order.
/// let y = [0.0, 0.0, 1.0, 0.0];
/// let mut likelihood = vec![0.0; field.len()];
/// field.likelihoods_into(&y, &mut likelihood)?;
/// // The same values as the reading evaluated cell by cell.
/// let reading = sensor.reading(y);
/// for (i, l) in likelihood.iter().enumerate() {
///     let p = frame.world_from_cell(frame.grid().cell(i)?);
///     assert_eq!(*l, reading.likelihood(p));
/// }
/// // On the top it is 1; high in the air, 0.
/// let on_top = frame.grid().index(haptic_core::Cell::at([10, 10, 8]))?;
/// let in_air = frame.grid().index(haptic_core::Cell::at([10, 10, 19]))?;
/// assert_eq!((likelihood[on_top], likelihood[in_air]), (1.0, 0.0));
/// # Ok::<(), haptic_core::Error>(())
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureField<const D: usize = 2> {
    sensor: FeatureSensor<D>,
    frame: GridFrame<D>,
    /// The distinct expected vectors, in the order their first cells appear in.
    expected: Vec<FeatureVector>,
    /// Per cell (the grid's index order), the index of its vector in `expected`.
    class: Vec<u32>,
}

impl<const D: usize> FeatureField<D> {
    /// The field of `sensor` on the cell centres of `frame`: one evaluation of
    /// [`FeatureSensor::expected`] per cell. Errors: a grid of more than `2^32` cells
    /// ([`Error::TooLarge`]), or one whose table cannot be allocated ([`Error::OutOfMemory`]).
    pub fn new(sensor: &FeatureSensor<D>, frame: GridFrame<D>) -> Result<Self> {
        let g = frame.grid();
        let n = g.len();
        let budget = u64::from(u32::MAX) + 1;
        if n as u64 > budget {
            return Err(Error::TooLarge {
                cells: n as u128,
                budget,
                bytes: n as u128 * 4,
            });
        }
        let mut class = try_filled(n, 0u32, "feature field")?;
        let mut expected: Vec<FeatureVector> = Vec::new();
        let mut seen: HashMap<[u64; 4], u32> = HashMap::new();
        let (h, origin, w) = (frame.cell_size(), frame.origin(), g.width());
        // The cell centres exactly as the grid filters compute them: one point per line along
        // x, its x coordinate set cell by cell.
        g.for_each_line(|start, outer| {
            let mut p = frame.world_from_cell(Cell(outer));
            for (x, c) in class[start..start + w].iter_mut().enumerate() {
                p[0] = origin[0] + (x as f64 + 0.5) * h;
                let e = sensor.expected(p);
                // At most `n <= 2^32` classes, so every index fits in a `u32`.
                *c = *seen.entry(e.map(f64::to_bits)).or_insert_with(|| {
                    expected.push(e);
                    (expected.len() - 1) as u32
                });
            }
        });
        Ok(FeatureField {
            sensor: sensor.clone(),
            frame,
            expected,
            class,
        })
    }

    /// The sensor the field was computed for.
    pub fn sensor(&self) -> &FeatureSensor<D> {
        &self.sensor
    }

    /// The frame whose cell centres the field covers.
    pub fn frame(&self) -> GridFrame<D> {
        self.frame
    }

    /// The number of cells (the grid's).
    pub fn len(&self) -> usize {
        self.class.len()
    }

    /// Whether the grid has no cells (never: grids have at least one).
    pub fn is_empty(&self) -> bool {
        self.class.is_empty()
    }

    /// The number of distinct expected vectors: the divergences a reading costs.
    pub fn distinct(&self) -> usize {
        self.expected.len()
    }

    /// The distinct expected vectors, in the order their first cells appear in the grid.
    pub fn expected_vectors(&self) -> &[FeatureVector] {
        &self.expected
    }

    /// Per cell (the grid's index order), the index of its expected vector in
    /// [`FeatureField::expected_vectors`].
    pub fn classes(&self) -> &[u32] {
        &self.class
    }

    /// The expected vector at the centre of the cell of index `index`, or `None` past the grid.
    pub fn expected_at(&self, index: usize) -> Option<FeatureVector> {
        self.class.get(index).map(|&c| self.expected[c as usize])
    }

    /// The likelihood `1 - JSD(y || y_hat)` of the measured vector `y` at every cell centre,
    /// into `out` (one value per cell, the grid's index order; in [0, 1]): the values of
    /// [`FeatureReading::likelihood`](crate::sensing::FeatureReading::likelihood), bit for bit.
    /// This is the per-cell likelihood a grid filter multiplies by (`update_likelihoods`).
    ///
    /// Errors: `y` with a negative or non-finite entry, or with no mass
    /// ([`FeatureSensor::check`]), or `out` not one value per cell ([`Error::ShapeMismatch`]);
    /// `out` is then untouched.
    pub fn likelihoods_into(&self, y: &FeatureVector, out: &mut [f64]) -> Result<()> {
        self.values_into(y, out, |l| l)
    }

    /// The log-likelihood `ln(1 - JSD(y || y_hat))` at every cell centre, into `out` (`-inf`
    /// where the supports of `y` and `y_hat` are disjoint): the values of
    /// [`LogLikelihood::log_likelihood`](crate::LogLikelihood::log_likelihood) on the
    /// reading, bit for bit. Errors as [`FeatureField::likelihoods_into`].
    pub fn log_likelihoods_into(&self, y: &FeatureVector, out: &mut [f64]) -> Result<()> {
        self.values_into(y, out, f64::ln)
    }

    /// [`FeatureField::likelihoods_into`] into a new vector.
    pub fn likelihoods(&self, y: &FeatureVector) -> Result<Vec<f64>> {
        let mut out = crate::error::try_zeroed(self.len(), "feature likelihoods")?;
        self.likelihoods_into(y, &mut out)?;
        Ok(out)
    }

    /// `f(likelihood)` per distinct vector, then gathered to the cells.
    fn values_into(&self, y: &FeatureVector, out: &mut [f64], f: fn(f64) -> f64) -> Result<()> {
        FeatureSensor::check(y)?;
        check_len("feature likelihoods", self.class.len(), out.len())?;
        let reading = self.sensor.reading(*y);
        // A power-of-two table, so that a masked index needs no bounds check and the gather
        // vectorises; the padding is never indexed (every class is below `distinct`).
        let size = self.expected.len().next_power_of_two();
        let mut table = try_filled(size, 0.0, "feature likelihoods")?;
        for (t, e) in table.iter_mut().zip(&self.expected) {
            *t = f(reading.likelihood_of(e));
        }
        gather(&table, &self.class, out);
        Ok(())
    }
}

/// `out[i] = table[class[i]]`, `table.len()` a power of two above every class.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx512dq", "x86_64+avx2+fma",))]
fn gather(table: &[f64], class: &[u32], out: &mut [f64]) {
    let mask = table.len() - 1;
    let table = &table[..mask + 1];
    for (o, &c) in out.iter_mut().zip(class) {
        *o = table[c as usize & mask];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Point, Point2, Point3};
    use crate::grid::{Grid2, Grid3};
    use crate::logspace::{bayes_rule, divide_by_normaliser, weigh_logs_in_place};
    use crate::sensing::{AxisBox, BoxWorld};
    use crate::traits::LogLikelihood;

    /// The table scene of `examples/table_localisation_3d.rs` in an `n`^3 volume of 1 cm cells:
    /// the top, its edges and corners on cell centres, the table reaching below the volume.
    fn table_scene(n: usize) -> (GridFrame<3>, AxisBox<3>) {
        let h = 0.01;
        let frame = GridFrame::new(Grid3::new(n, n, n).unwrap(), h, Point3::origin()).unwrap();
        let centre = |cells: f64| (cells.floor() + 0.5) * h;
        let nf = n as f64;
        let (x0, y0, top) = (centre(0.13 * nf), centre(0.25 * nf), centre(0.4 * nf));
        let side = nf * h;
        let table = AxisBox::new(
            Point3::new(x0, y0, -side),
            Point3::new(side - x0, side - y0, top),
        )
        .unwrap();
        (frame, table)
    }

    /// Readings of every kind: pure features, air, mixtures, unnormalised and subnormal
    /// entries, and a vector expected in the scene (`extra`).
    fn readings(extra: FeatureVector) -> Vec<FeatureVector> {
        let tiny = f64::from_bits(1);
        vec![
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 1.0, 1.0, 0.0],
            [1.0, 1.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.01, 0.3, 1.0, 0.2],
            [3.0, 0.0, 7.0, 0.5],
            [tiny, 1e-300, 0.4, 0.6],
            extra,
        ]
    }

    /// Checks the field against the reading evaluated cell by cell at every cell centre, for
    /// every reading: the likelihoods and the log-likelihoods agree bit for bit. Returns the
    /// number of values compared, and whether some were 0, some 1 and some in between.
    fn check_field<const D: usize>(
        sensor: &FeatureSensor<D>,
        frame: GridFrame<D>,
        ys: &[FeatureVector],
    ) -> (usize, [bool; 3]) {
        let field = FeatureField::new(sensor, frame).unwrap();
        let g = frame.grid();
        assert_eq!(field.len(), g.len());
        assert!(field.distinct() >= 1 && field.distinct() <= g.len());
        let (mut lin, mut log) = (vec![0.0; g.len()], vec![0.0; g.len()]);
        let mut compared = 0;
        let mut kinds = [false; 3];
        for y in ys {
            field.likelihoods_into(y, &mut lin).unwrap();
            field.log_likelihoods_into(y, &mut log).unwrap();
            assert_eq!(field.likelihoods(y).unwrap(), lin);
            let reading = sensor.reading(*y);
            for (i, c) in g.cells().enumerate() {
                let p = frame.world_from_cell(c);
                let (want, want_log) = (reading.likelihood(p), reading.log_likelihood(&p));
                assert_eq!(lin[i].to_bits(), want.to_bits(), "{y:?} at {c:?}");
                assert_eq!(log[i].to_bits(), want_log.to_bits(), "{y:?} at {c:?}");
                // The 1e-12 relative bound that the bit equality implies.
                assert!((lin[i] - want).abs() <= 1e-12 * want.abs());
                assert_eq!(field.expected_at(i), Some(sensor.expected(p)));
                kinds[0] |= want == 0.0;
                kinds[1] |= want == 1.0;
                kinds[2] |= want > 0.0 && want < 1.0;
                compared += 1;
            }
        }
        assert_eq!(field.expected_at(g.len()), None);
        (compared, kinds)
    }

    #[test]
    fn the_field_is_the_reading_at_every_cell_centre() {
        let mut compared = 0;
        let mut kinds = [false; 3];
        let mut add = |(n, k): (usize, [bool; 3])| {
            compared += n;
            (0..3).for_each(|i| kinds[i] |= k[i]);
        };
        // The example's table scene, at three sizes and two ranges.
        for (n, beta) in [(12, 300.0), (16, 300.0), (21, 150.0)] {
            let (frame, table) = table_scene(n);
            let sensor = FeatureSensor::new(BoxWorld::new(vec![table]), beta).unwrap();
            let corner = sensor.expected(table.max());
            let field = FeatureField::new(&sensor, frame).unwrap();
            // Aligned features: far fewer distinct vectors than cells.
            assert!(2 * field.distinct() < field.len(), "{}", field.distinct());
            add(check_field(&sensor, frame, &readings(corner)));
        }
        // A table with a block on it, seen by a frame whose cells are not aligned with
        // either (an odd origin and cell size): most cells expect their own vector.
        let table =
            AxisBox::new(Point3::new(0.05, 0.04, 0.0), Point3::new(0.19, 0.13, 0.07)).unwrap();
        let block =
            AxisBox::new(Point3::new(0.12, 0.1, 0.07), Point3::new(0.14, 0.12, 0.09)).unwrap();
        let sensor = FeatureSensor::new(BoxWorld::new(vec![table, block]), 120.0).unwrap();
        let frame = GridFrame::new(
            Grid3::new(13, 11, 9).unwrap(),
            0.0173,
            Point3::new(0.0031, -0.0047, -0.0013),
        )
        .unwrap();
        let at_block = sensor.expected(Point3::new(0.13, 0.12, 0.09));
        add(check_field(&sensor, frame, &readings(at_block)));
        // In 2D: a table seen from above, and an empty world (air everywhere).
        let top = AxisBox::new(Point2::new(0.3, 0.2), Point2::new(1.1, 0.7)).unwrap();
        let sensor = FeatureSensor::new(BoxWorld::new(vec![top]), 20.0).unwrap();
        let frame = GridFrame::new(Grid2::new(30, 20).unwrap(), 0.05, Point2::origin()).unwrap();
        add(check_field(&sensor, frame, &readings([0.2, 1.0, 1.0, 0.0])));
        let empty = FeatureSensor::new(BoxWorld::<2>::default(), 20.0).unwrap();
        let field = FeatureField::new(&empty, frame).unwrap();
        assert_eq!(field.distinct(), 1);
        assert_eq!(field.expected_vectors(), &[[0.0, 0.0, 0.0, 1.0]]);
        assert!(field.classes().iter().all(|&c| c == 0));
        add(check_field(&empty, frame, &readings([0.0, 0.0, 0.0, 1.0])));
        // The comparison covered many cells, and likelihoods of 0, 1 and in between.
        assert!(compared > 100_000, "{compared}");
        assert_eq!(kinds, [true; 3]);
    }

    #[test]
    fn readings_and_buffers_are_checked() {
        let (frame, table) = table_scene(12);
        let sensor = FeatureSensor::new(BoxWorld::new(vec![table]), 300.0).unwrap();
        let field = FeatureField::new(&sensor, frame).unwrap();
        assert_eq!(field.sensor(), &sensor);
        assert_eq!(field.frame(), frame);
        assert!(!field.is_empty());
        let mut out = vec![7.0; field.len()];
        for y in [
            [0.0; 4],
            [-0.1, 0.0, 1.0, 0.0],
            [f64::NAN, 0.0, 1.0, 0.0],
            [0.0, f64::INFINITY, 1.0, 0.0],
        ] {
            assert!(matches!(
                field.likelihoods_into(&y, &mut out),
                Err(Error::InvalidParameter { .. })
            ));
            assert!(field.log_likelihoods_into(&y, &mut out).is_err());
            assert!(field.likelihoods(&y).is_err());
        }
        let mut short = vec![7.0; field.len() - 1];
        assert!(matches!(
            field.likelihoods_into(&[0.0, 0.0, 1.0, 0.0], &mut short),
            Err(Error::ShapeMismatch { .. })
        ));
        assert!(out.iter().chain(&short).all(|&v| v == 7.0));
    }

    #[test]
    fn bayes_rule_on_the_field_is_the_per_cell_posterior() {
        // Three readings on the 16^3 table scene, from a prior uniform above the top, the way
        // the grid filters weigh them: the log-likelihoods through `weigh_logs_in_place` give
        // the per-cell posterior bit for bit, the linear ones through `bayes_rule` to 1e-12.
        let (frame, table) = table_scene(16);
        let sensor = FeatureSensor::new(BoxWorld::new(vec![table]), 300.0).unwrap();
        let field = FeatureField::new(&sensor, frame).unwrap();
        let g = frame.grid();
        let top = (0.4f64 * 16.0).floor() as usize;
        let prior: Vec<f64> = g
            .cells()
            .map(|c| if c.0[2] >= top { 1.0 } else { 0.0 })
            .collect();
        let total: f64 = prior.iter().sum();
        let (mut slow, mut exact, mut fast) = (prior.clone(), prior.clone(), prior);
        slow.iter_mut().for_each(|p| *p /= total);
        exact.copy_from_slice(&slow);
        fast.copy_from_slice(&slow);
        let on_edge = sensor.expected(Point3::new(0.08, table.max().y, table.max().z));
        let (mut out, mut logs, mut lin) =
            (vec![0.0; g.len()], vec![0.0; g.len()], vec![0.0; g.len()]);
        for y in [[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, 0.0], on_edge] {
            let reading = sensor.reading(y);
            for (o, c) in out.iter_mut().zip(g.cells()) {
                *o = reading.log_likelihood(&frame.world_from_cell(c));
            }
            let (z, _) = weigh_logs_in_place(&slow, &mut out).unwrap();
            divide_by_normaliser(&mut out, z);
            slow.copy_from_slice(&out);

            field.log_likelihoods_into(&y, &mut logs).unwrap();
            let (z, _) = weigh_logs_in_place(&exact, &mut logs).unwrap();
            divide_by_normaliser(&mut logs, z);
            exact.copy_from_slice(&logs);

            field.likelihoods_into(&y, &mut lin).unwrap();
            bayes_rule(&fast, &mut out, &lin).unwrap();
            fast.copy_from_slice(&out);
        }
        assert_eq!(exact, slow);
        let peak = slow.iter().copied().fold(0.0, f64::max);
        let mut alive = 0;
        for (a, b) in fast.iter().zip(&slow) {
            assert!((a - b).abs() <= 1e-12 * b, "{a} vs {b}");
            alive += usize::from(*b > 1e-6 * peak);
        }
        // The belief is on the table's edges, not everywhere and not nowhere.
        assert!(alive > 4 && alive < 200, "{alive}");
        let _ = Point::<3>::origin();
    }
}
