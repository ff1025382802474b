//! The compute-bound inner loops, compiled for the widest vectors the CPU has (runtime
//! dispatch; the default build stays baseline x86-64). Each computes exactly what its plain
//! loop does: the same products and sums per element, with no fused multiply-adds.

use multiversion::multiversion;

/// `z[i] += dz * p[i]` and `e[i] += de * p[i]` (a change to `Z` and to its error bound).
#[multiversion(targets("x86_64+avx512f", "x86_64+avx2"))]
pub(crate) fn add_scaled_pair(z: &mut [f64], e: &mut [f64], p: &[f64], dz: f64, de: f64) {
    for ((z, e), &p) in z.iter_mut().zip(e.iter_mut()).zip(p) {
        *z += dz * p;
        *e += de * p;
    }
}

/// `out[i] += alpha * src[i]`.
#[multiversion(targets("x86_64+avx512f", "x86_64+avx2"))]
pub(crate) fn add_scaled(out: &mut [f64], src: &[f64], alpha: f64) {
    for (d, &v) in out.iter_mut().zip(src) {
        *d += alpha * v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The dispatched loops give the plain loops' bits.
    #[test]
    fn kernels_equal_their_plain_loops() {
        let p: Vec<f64> = (0..37).map(|i| (i as f64 * 0.37).sin() * 1e-3).collect();
        let z0: Vec<f64> = (0..37).map(|i| 1.0 + i as f64 / 7.0).collect();
        let (dz, de) = (-0.123456789, 3.1e-17);
        let (mut z, mut e) = (z0.clone(), vec![1e-15; 37]);
        add_scaled_pair(&mut z, &mut e, &p, dz, de);
        let mut out = z0.clone();
        add_scaled(&mut out, &p, dz);
        for i in 0..37 {
            assert_eq!(z[i].to_bits(), (z0[i] + dz * p[i]).to_bits());
            assert_eq!(e[i].to_bits(), (1e-15 + de * p[i]).to_bits());
            assert_eq!(out[i].to_bits(), (z0[i] + dz * p[i]).to_bits());
        }
    }
}
