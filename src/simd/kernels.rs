//! Fixed-size dense kernels on column-major arrays (`[[f64; R]; C]`, the storage of nalgebra's
//! `SMatrix<f64, R, C>`: `m[j][i]` is row `i` of column `j`): the Riccati sweep's products, and
//! through [`mat_mul`] and its kin those of the models' derivatives (the closed form's small
//! blocks and the generic RK4's tangent and adjoint sweeps).
//!
//! Every product sums in nalgebra's order (column `j` of `A B` is `A[:,0] B[0,j] + A[:,1]
//! B[1,j] + …`, the first term a plain product, then one addition per term in ascending `k`),
//! so the sweep gives the bits that nalgebra's `*` gave. What changes is the code: the loops
//! are fully unrolled over the fixed sizes, result columns are computed in blocks that share
//! each load of a column of `A` (four for columns of at most four rows, else two: blocks of
//! three or four 10-row columns spilled and were slower), transposes are formed once per
//! interval instead of once per product, and nothing is returned through memory. With the AVX2
//! build of the sweep ([`crate::simd`]) the interval's factorisation went from 1.21 to 0.85 µs
//! (`highmpc bench`'s kernel, three runs each, same host), and with the column blocks in one
//! accumulator array another 3–6 % (a micro-benchmark of the sweep, same data, alternated); the
//! same AVX2 build of nalgebra's generic products was slower than SSE2. Fusing the sweep's
//! products column by column (`PA`'s column, then `Aᵀ` and `Bᵀ` times it) was 30 % slower.

use nalgebra::{ArrayStorage, SMatrix};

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
    // Columns in blocks that share each load of a column of `a`: four at a time for short
    // columns (one AVX register each), two for longer ones (more spill; measured slower).
    if R <= 4 {
        while j + 4 <= C {
            mul_columns::<R, K, C, 4>(a, b, &mut c, j);
            j += 4;
        }
    }
    while j + 2 <= C {
        mul_columns::<R, K, C, 2>(a, b, &mut c, j);
        j += 2;
    }
    if j < C {
        mul_columns::<R, K, C, 1>(a, b, &mut c, j);
    }
    c
}

/// Columns `j..j + W` of `A B` into `c`, each in nalgebra's order: the first term a plain
/// product, then one addition per term in ascending `k`.
#[inline(always)]
fn mul_columns<const R: usize, const K: usize, const C: usize, const W: usize>(
    a: &Mat<R, K>,
    b: &Mat<K, C>,
    c: &mut Mat<R, C>,
    j: usize,
) {
    let mut acc = [[0.0; R]; W];
    for (w, col) in acc.iter_mut().enumerate() {
        let bw = b[j + w][0];
        for i in 0..R {
            col[i] = a[0][i] * bw;
        }
    }
    for k in 1..K {
        let ak = &a[k];
        for (w, col) in acc.iter_mut().enumerate() {
            let bw = b[j + w][k];
            for i in 0..R {
                col[i] += ak[i] * bw;
            }
        }
    }
    c[j..j + W].copy_from_slice(&acc);
}

/// `a * b` on nalgebra's matrices by [`mul`] (the same bits): for code written with nalgebra,
/// whose generic product of fixed-size matrices is a call per product, not inlined.
#[inline(always)]
pub(crate) fn mat_mul<const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<f64, R, K>,
    b: &SMatrix<f64, K, C>,
) -> SMatrix<f64, R, C> {
    SMatrix::from_data(ArrayStorage(mul(&a.data.0, &b.data.0)))
}

/// `a.tr_mul(b)` on nalgebra's matrices by [`tr_mul`] (the same bits).
#[inline(always)]
pub(crate) fn mat_tr_mul<const R: usize, const C1: usize, const C2: usize>(
    a: &SMatrix<f64, R, C1>,
    b: &SMatrix<f64, R, C2>,
) -> SMatrix<f64, C1, C2> {
    SMatrix::from_data(ArrayStorage(tr_mul(&a.data.0, &b.data.0)))
}

/// `a.transpose() * b` on nalgebra's matrices (the transpose formed, then [`mul`]: nalgebra's
/// bits).
#[inline(always)]
pub(crate) fn mat_transpose_mul<const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<f64, K, R>,
    b: &SMatrix<f64, K, C>,
) -> SMatrix<f64, R, C> {
    SMatrix::from_data(ArrayStorage(mul(&transpose(&a.data.0), &b.data.0)))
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

/// nalgebra's `a.dot(b)` in its order: the sizes 2, 3 and 4 in closed form, else eight partial
/// sums over the blocks of eight entries, paired, then the rest one by one.
#[inline(always)]
pub(crate) fn dot<const N: usize>(a: &[f64; N], b: &[f64; N]) -> f64 {
    let (a, b) = (&a[..], &b[..]);
    match N {
        2 => return a[0] * b[0] + a[1] * b[1],
        3 => return a[0] * b[0] + a[1] * b[1] + a[2] * b[2],
        4 => {
            let (mut x, mut y) = (a[0] * b[0], a[1] * b[1]);
            x += a[2] * b[2];
            y += a[3] * b[3];
            return x + y;
        }
        _ => {}
    }
    let mut acc = [0.0; 8];
    let mut i = 0;
    while N - i >= 8 {
        for l in 0..8 {
            acc[l] += a[i + l] * b[i + l];
        }
        i += 8;
    }
    let mut res = 0.0;
    res += acc[0] + acc[4];
    res += acc[1] + acc[5];
    res += acc[2] + acc[6];
    res += acc[3] + acc[7];
    while i < N {
        res += a[i] * b[i];
        i += 1;
    }
    res
}

/// `Aᵀ v` as nalgebra's `a.tr_mul(v)`: each entry the [`dot`] of a column with `v`.
#[inline(always)]
pub(crate) fn tr_mul_vec<const R: usize, const C: usize>(a: &Mat<R, C>, v: &[f64; R]) -> [f64; C] {
    let mut c = [0.0; C];
    for j in 0..C {
        c[j] = dot(&a[j], v);
    }
    c
}

/// `Aᵀ B` as nalgebra's `a.tr_mul(b)`: entry `(i, j)` the [`dot`] of column `i` of `A` with
/// column `j` of `B`.
#[inline(always)]
pub(crate) fn tr_mul<const R: usize, const C1: usize, const C2: usize>(
    a: &Mat<R, C1>,
    b: &Mat<R, C2>,
) -> Mat<C1, C2> {
    let mut c = [[0.0; C1]; C2];
    for j in 0..C2 {
        for i in 0..C1 {
            c[j][i] = dot(&a[i], &b[j]);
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

    use crate::simd::test_values as lcg;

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
            // Short columns in blocks of four, with a remainder of two and of one.
            let r = SMatrix::<f64, 4, 4>::from_fn(|_, _| next() - 0.5);
            let s7 = SMatrix::<f64, 4, 7>::from_fn(|_, _| next() - 0.5);
            let s9 = SMatrix::<f64, 4, 9>::from_fn(|_, _| next() - 0.5);
            assert_eq!(mul(&r.data.0, &s.data.0), (r * s).data.0);
            assert_eq!(mul(&r.data.0, &s7.data.0), (r * s7).data.0);
            assert_eq!(mul(&r.data.0, &s9.data.0), (r * s9).data.0);
            let a3 = SMatrix::<f64, 3, 10>::from_fn(|_, _| next() - 0.5);
            assert_eq!(mul(&a3.data.0, &b.data.0), (a3 * b).data.0);
            assert_eq!(mul_vec(&a.data.0, &v.data.0[0]), (a * v).data.0[0]);
            let r = SMatrix::<f64, 4, 4>::from_fn(|_, _| next());
            let w = SMatrix::<f64, 4, 1>::from_fn(|_, _| next());
            assert_eq!(mul_vec(&r.data.0, &w.data.0[0]), (r * w).data.0[0]);
            assert_eq!(mul_vec(&s.data.0, &v.data.0[0]), (s * v).data.0[0]);
            assert_eq!(tr_mul_vec(&a.data.0, &v.data.0[0]), a.tr_mul(&v).data.0[0]);
            assert_eq!(tr_mul_vec(&b.data.0, &v.data.0[0]), b.tr_mul(&v).data.0[0]);
            assert_eq!(tr_mul_vec(&s.data.0, &w.data.0[0]), s.tr_mul(&w).data.0[0]);
            // The closed form's shapes: 4×4ᵀ 4×4, 4×4ᵀ 4×3, 4×3ᵀ 4×3.
            let m4 = SMatrix::<f64, 4, 4>::from_fn(|_, _| next() - 0.5);
            let n4 = SMatrix::<f64, 4, 3>::from_fn(|_, _| next() - 0.5);
            assert_eq!(tr_mul(&m4.data.0, &r.data.0), m4.tr_mul(&r).data.0);
            assert_eq!(tr_mul(&m4.data.0, &n4.data.0), m4.tr_mul(&n4).data.0);
            assert_eq!(tr_mul(&n4.data.0, &n4.data.0), n4.tr_mul(&n4).data.0);
            assert_eq!(tr_mul(&b.data.0, &a.data.0), b.tr_mul(&a).data.0);
            assert_eq!(mul(&m4.data.0, &n4.data.0), (m4 * n4).data.0);
            assert_eq!(mul(&m4.data.0, &m4.data.0), (m4 * m4).data.0);
            assert_eq!(mat_transpose_mul(&a, &b), a.transpose() * b);
            assert_eq!(mat_transpose_mul(&b, &a), b.transpose() * a);
            assert_eq!(mat_tr_mul(&m4, &n4), m4.tr_mul(&n4));
            assert_eq!(mat_mul(&a, &v), a * v);
            let col = SMatrix::<f64, 3, 1>::from_fn(|_, _| next() - 0.5);
            let w4 = SMatrix::<f64, 4, 1>::from_fn(|_, _| next() - 0.5);
            assert_eq!(
                mul(&w4.data.0, &col.transpose().data.0),
                (w4 * col.transpose()).data.0
            );
            fn same<const N: usize>(next: &mut impl FnMut() -> f64) {
                let x = SMatrix::<f64, N, 1>::from_fn(|_, _| next() - 0.5);
                let y = SMatrix::<f64, N, 1>::from_fn(|_, _| next() - 0.5);
                assert_eq!(
                    dot(&x.data.0[0], &y.data.0[0]).to_bits(),
                    x.dot(&y).to_bits()
                );
            }
            same::<1>(&mut next);
            same::<2>(&mut next);
            same::<3>(&mut next);
            same::<4>(&mut next);
            same::<5>(&mut next);
            same::<8>(&mut next);
            same::<10>(&mut next);
            same::<17>(&mut next);
            let bt = transpose(&b.data.0);
            assert_eq!(bt, b.transpose().data.0);
            assert_eq!(mul(&bt, &b.data.0), (b.transpose() * b).data.0);
            let d = SMatrix::<f64, 10, 10>::identity() * 0.37;
            assert_eq!(add_diag(&a.data.0, 0.37), (a + d).data.0);
            assert_eq!(add(&a.data.0, &d.data.0), (a + d).data.0);
        }
    }
}
