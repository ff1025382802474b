//! Small dense kernels on row-major flat matrices: Cholesky factors, their inverses and
//! Mahalanobis distances (shared with the critic), and log-sum-exp.

use crate::error::{Error, Result};
/// The library's one log-sum-exp, for the mixture's densities.
pub(super) use haptic_core::logspace::log_sum_exp;

/// The inverse Cholesky factor of component `c`'s covariance (row-major `d x d`) into `linv`,
/// and its log-determinant; a covariance that is not positive definite is
/// [`Error::Singular`].
pub(super) fn factor(cov: &[f64], d: usize, linv: &mut [f64], c: usize) -> Result<f64> {
    let logdet = cholesky(cov, d, linv).ok_or(Error::Singular { component: c })?;
    invert_lower_in_place(linv, d);
    Ok(logdet)
}

/// Cholesky factor `L` (lower, row-major, zeros above) of the symmetric `d x d` matrix `a`;
/// returns `ln |a|`, or `None` if `a` is not (numerically) positive definite.
pub(crate) fn cholesky(a: &[f64], d: usize, l: &mut [f64]) -> Option<f64> {
    let mut logdet = 0.0;
    for i in 0..d {
        for j in 0..=i {
            let mut s = a[i * d + j];
            for p in 0..j {
                s -= l[i * d + p] * l[j * d + p];
            }
            if i == j {
                if !(s > 0.0 && s.is_finite()) {
                    return None;
                }
                let r = s.sqrt();
                l[i * d + i] = r;
                logdet += 2.0 * r.ln();
            } else {
                l[i * d + j] = s / l[j * d + j];
            }
        }
        for j in i + 1..d {
            l[i * d + j] = 0.0;
        }
    }
    Some(logdet)
}

/// Inverts a lower-triangular factor in place (row by row; each entry is overwritten only
/// once it is no longer needed).
pub(crate) fn invert_lower_in_place(l: &mut [f64], d: usize) {
    for i in 0..d {
        let lii = l[i * d + i];
        for j in 0..i {
            let mut s = 0.0;
            for p in j..i {
                s += l[i * d + p] * l[p * d + j];
            }
            l[i * d + j] = -s / lii;
        }
        l[i * d + i] = 1.0 / lii;
    }
}

/// `|L^-1 v|^2`, the squared Mahalanobis length of `v`, from the inverse factor `L^-1`
/// (lower triangular, row-major): a triangular matrix-vector product, without the chain of
/// dependent divisions of a forward substitution.
#[inline]
pub(crate) fn mahalanobis(linv: &[f64], d: usize, v: &[f64]) -> f64 {
    let mut s = 0.0;
    for i in 0..d {
        let row = &linv[i * d..i * d + i + 1];
        let y: f64 = row.iter().zip(&v[..=i]).map(|(a, b)| a * b).sum();
        s += y * y;
    }
    s
}
