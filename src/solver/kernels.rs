//! Fixed-size dense kernels of the Riccati sweep on column-major arrays (`[[f64; R]; C]`, the
//! storage of nalgebra's `SMatrix<f64, R, C>`: `m[j][i]` is row `i` of column `j`).
//!
//! Every product sums in nalgebra's order (column `j` of `A B` is `A[:,0] B[0,j] + A[:,1]
//! B[1,j] + …`, the first term a plain product, then one addition per term in ascending `k`),
//! so the sweep gives the bits that nalgebra's `*` gave. What changes is the code: the loops
//! are fully unrolled over the fixed sizes, two result columns share each load of a column of
//! `A`, transposes are formed once per interval instead of once per product, and nothing is
//! returned through memory. With the AVX2 build of the sweep ([`super::simd`]) the interval's
//! factorisation went from 1.21 to 0.85 µs (`highmpc bench`'s kernel, three runs each, same
//! host); the same AVX2 build of nalgebra's generic products was slower than SSE2.

/// A column-major `R × C` matrix.
pub(crate) type Mat<const R: usize, const C: usize> = [[f64; R]; C];

/// `A B` in nalgebra's summation order.
#[inline(always)]
pub(crate) fn mul<const R: usize, const K: usize, const C: usize>(
    a: &Mat<R, K>,
    b: &Mat<K, C>,
) -> Mat<R, C> {
    let mut c = [[0.0; R]; C];
    let mut j = 0;
    // Two columns at a time: each column of `a` is loaded once for both.
    while j + 1 < C {
        let (b0, b1) = (&b[j], &b[j + 1]);
        let mut c0 = [0.0; R];
        let mut c1 = [0.0; R];
        for i in 0..R {
            c0[i] = a[0][i] * b0[0];
            c1[i] = a[0][i] * b1[0];
        }
        for k in 1..K {
            let ak = &a[k];
            for i in 0..R {
                c0[i] += ak[i] * b0[k];
                c1[i] += ak[i] * b1[k];
            }
        }
        c[j] = c0;
        c[j + 1] = c1;
        j += 2;
    }
    if j < C {
        let b0 = &b[j];
        let mut c0 = [0.0; R];
        for i in 0..R {
            c0[i] = a[0][i] * b0[0];
        }
        for k in 1..K {
            let ak = &a[k];
            for i in 0..R {
                c0[i] += ak[i] * b0[k];
            }
        }
        c[j] = c0;
    }
    c
}

/// `A v` in nalgebra's summation order.
#[inline(always)]
pub(crate) fn mul_vec<const R: usize, const K: usize>(a: &Mat<R, K>, v: &[f64; K]) -> [f64; R] {
    let mut c = [0.0; R];
    for i in 0..R {
        c[i] = a[0][i] * v[0];
    }
    for k in 1..K {
        for i in 0..R {
            c[i] += a[k][i] * v[k];
        }
    }
    c
}

/// `Aᵀ`.
#[inline(always)]
pub(crate) fn transpose<const R: usize, const C: usize>(a: &Mat<R, C>) -> Mat<C, R> {
    let mut t = [[0.0; C]; R];
    for j in 0..C {
        for i in 0..R {
            t[i][j] = a[j][i];
        }
    }
    t
}

/// `A + B`.
#[inline(always)]
pub(crate) fn add<const R: usize, const C: usize>(a: &Mat<R, C>, b: &Mat<R, C>) -> Mat<R, C> {
    let mut c = *a;
    for j in 0..C {
        for i in 0..R {
            c[j][i] += b[j][i];
        }
    }
    c
}

/// `A + δ I` as nalgebra's `a + I * δ` (zeros added off the diagonal too: `−0 + 0 = +0`).
#[inline(always)]
pub(crate) fn add_diag<const N: usize>(a: &Mat<N, N>, delta: f64) -> Mat<N, N> {
    let mut c = *a;
    for j in 0..N {
        for i in 0..N {
            c[j][i] += if i == j { delta } else { 0.0 };
        }
    }
    c
}

/// `a + b` for vectors.
#[inline(always)]
pub(crate) fn add_vec<const N: usize>(a: &[f64; N], b: &[f64; N]) -> [f64; N] {
    let mut c = *a;
    for i in 0..N {
        c[i] += b[i];
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::SMatrix;

    use crate::model::tests::test_values as lcg;

    /// Bit for bit the products nalgebra computes (the sweep's iterates depend on it).
    #[test]
    fn products_equal_nalgebra_bit_for_bit() {
        let mut next = lcg(7);
        for _ in 0..50 {
            let a = SMatrix::<f64, 10, 10>::from_fn(|_, _| next() * 1e3);
            let b = SMatrix::<f64, 10, 4>::from_fn(|_, _| next());
            let v = SMatrix::<f64, 10, 1>::from_fn(|_, _| next());
            let s = SMatrix::<f64, 4, 10>::from_fn(|_, _| next());
            assert_eq!(mul(&a.data.0, &a.data.0), (a * a).data.0);
            assert_eq!(mul(&a.data.0, &b.data.0), (a * b).data.0);
            assert_eq!(mul(&s.data.0, &a.data.0), (s * a).data.0);
            assert_eq!(mul(&b.data.0, &s.data.0), (b * s).data.0);
            assert_eq!(mul_vec(&a.data.0, &v.data.0[0]), (a * v).data.0[0]);
            let r = SMatrix::<f64, 4, 4>::from_fn(|_, _| next());
            let w = SMatrix::<f64, 4, 1>::from_fn(|_, _| next());
            assert_eq!(mul_vec(&r.data.0, &w.data.0[0]), (r * w).data.0[0]);
            assert_eq!(mul_vec(&s.data.0, &v.data.0[0]), (s * v).data.0[0]);
            let bt = transpose(&b.data.0);
            assert_eq!(bt, b.transpose().data.0);
            assert_eq!(mul(&bt, &b.data.0), (b.transpose() * b).data.0);
            let d = SMatrix::<f64, 10, 10>::identity() * 0.37;
            assert_eq!(add_diag(&a.data.0, 0.37), (a + d).data.0);
            assert_eq!(add(&a.data.0, &d.data.0), (a + d).data.0);
        }
    }
}
