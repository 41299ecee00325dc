//! Riccati recursion for the equality-constrained stage-structured QP
//!
//! ```text
//! minimise   Σ_k ½ dx_kᵀ Q_k dx_k + du_kᵀ S_k dx_k + ½ du_kᵀ R_k du_k + q_kᵀ dx_k + r_kᵀ du_k + ½ dx_Hᵀ Q_H dx_H + q_Hᵀ dx_H
//! subject to dx_{k+1} = A_k dx_k + B_k du_k + d_k,   dx_0 given
//! ```
//!
//! O(H) work. The recursion succeeds (every `R̄_k = R_k + B_kᵀ P_{k+1} B_k` is positive
//! definite) exactly when the QP's reduced Hessian is positive definite, i.e. when the KKT matrix
//! has the inertia of a minimum: the inertia test of the interior-point method. A uniform
//! regularisation `δ` is added to every `Q_k` (k ≥ 1) and `R_k` without touching the stored data.

use crate::simd::kernels;
use nalgebra::{ArrayStorage, SMatrix, SVector};

/// One interval's QP data and its factorisation.
#[derive(Clone, Debug)]
pub struct QpInterval<const NX: usize, const NU: usize> {
    /// Dynamics Jacobian `A_k`.
    pub a: SMatrix<f64, NX, NX>,
    /// Input Jacobian `B_k`.
    pub b: SMatrix<f64, NX, NU>,
    /// Defect `d_k`.
    pub d: SVector<f64, NX>,
    /// Input Hessian `R_k`.
    pub r_mat: SMatrix<f64, NU, NU>,
    /// Cross Hessian `S_k` (∂²/∂u∂x).
    pub s_mat: SMatrix<f64, NU, NX>,
    /// Input gradient `r_k`.
    pub r_vec: SVector<f64, NU>,
    /// Feedback gain `K_k` (output).
    pub gain: SMatrix<f64, NU, NX>,
    /// Feed-forward `k_k` (output).
    pub feedforward: SVector<f64, NU>,
    /// Lower Cholesky factor of `R̄_k` (output).
    pub chol: SMatrix<f64, NU, NU>,
}

impl<const NX: usize, const NU: usize> Default for QpInterval<NX, NU> {
    fn default() -> Self {
        Self {
            a: SMatrix::zeros(),
            b: SMatrix::zeros(),
            d: SVector::zeros(),
            r_mat: SMatrix::zeros(),
            s_mat: SMatrix::zeros(),
            r_vec: SVector::zeros(),
            gain: SMatrix::zeros(),
            feedforward: SVector::zeros(),
            chol: SMatrix::zeros(),
        }
    }
}

/// One node's QP data and its cost-to-go.
#[derive(Clone, Debug)]
pub struct QpNode<const NX: usize> {
    /// State Hessian `Q_k`.
    pub q_mat: SMatrix<f64, NX, NX>,
    /// State gradient `q_k`.
    pub q_vec: SVector<f64, NX>,
    /// Cost-to-go Hessian `P_k` (output).
    pub p_mat: SMatrix<f64, NX, NX>,
    /// Cost-to-go gradient `p_k` (output).
    pub p_vec: SVector<f64, NX>,
}

impl<const NX: usize> Default for QpNode<NX> {
    fn default() -> Self {
        Self {
            q_mat: SMatrix::zeros(),
            q_vec: SVector::zeros(),
            p_mat: SMatrix::zeros(),
            p_vec: SVector::zeros(),
        }
    }
}

/// One interval's data as the sweeps read it, and the room for its factorisation: the public
/// [`QpInterval`] (whose node Hessians are in the [`QpNode`]s), and the solver's own stage, which
/// keeps the model's derivative blocks where the model wrote them (no copy into the QP).
pub(crate) trait Stage<const NX: usize, const NU: usize> {
    /// `A_k`.
    fn a(&self) -> &SMatrix<f64, NX, NX>;
    /// `B_k`.
    fn b(&self) -> &SMatrix<f64, NX, NU>;
    /// `d_k`.
    fn d(&self) -> &SVector<f64, NX>;
    /// `R_k`.
    fn r_mat(&self) -> &SMatrix<f64, NU, NU>;
    /// `S_k`.
    fn s_mat(&self) -> &SMatrix<f64, NU, NX>;
    /// `r_k`.
    fn r_vec(&self) -> &SVector<f64, NU>;
    /// `Q_k` of node `k` (the node of this interval's start, `0 < k < H`).
    fn q_mat<'a>(&'a self, node: &'a QpNode<NX>) -> &'a SMatrix<f64, NX, NX>;
    /// The factorisation: `(K_k, k_k, L_k)`.
    fn factor(
        &self,
    ) -> (
        &SMatrix<f64, NU, NX>,
        &SVector<f64, NU>,
        &SMatrix<f64, NU, NU>,
    );
    /// The factorisation, to write.
    fn factor_mut(
        &mut self,
    ) -> (
        &mut SMatrix<f64, NU, NX>,
        &mut SVector<f64, NU>,
        &mut SMatrix<f64, NU, NU>,
    );
}

impl<const NX: usize, const NU: usize> Stage<NX, NU> for QpInterval<NX, NU> {
    #[inline(always)]
    fn a(&self) -> &SMatrix<f64, NX, NX> {
        &self.a
    }
    #[inline(always)]
    fn b(&self) -> &SMatrix<f64, NX, NU> {
        &self.b
    }
    #[inline(always)]
    fn d(&self) -> &SVector<f64, NX> {
        &self.d
    }
    #[inline(always)]
    fn r_mat(&self) -> &SMatrix<f64, NU, NU> {
        &self.r_mat
    }
    #[inline(always)]
    fn s_mat(&self) -> &SMatrix<f64, NU, NX> {
        &self.s_mat
    }
    #[inline(always)]
    fn r_vec(&self) -> &SVector<f64, NU> {
        &self.r_vec
    }
    #[inline(always)]
    fn q_mat<'a>(&'a self, node: &'a QpNode<NX>) -> &'a SMatrix<f64, NX, NX> {
        &node.q_mat
    }
    #[inline(always)]
    fn factor(
        &self,
    ) -> (
        &SMatrix<f64, NU, NX>,
        &SVector<f64, NU>,
        &SMatrix<f64, NU, NU>,
    ) {
        (&self.gain, &self.feedforward, &self.chol)
    }
    #[inline(always)]
    fn factor_mut(
        &mut self,
    ) -> (
        &mut SMatrix<f64, NU, NX>,
        &mut SVector<f64, NU>,
        &mut SMatrix<f64, NU, NU>,
    ) {
        (&mut self.gain, &mut self.feedforward, &mut self.chol)
    }
}

/// The recursion met an `R̄_k` that is not positive definite: the reduced Hessian is not.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NotPositiveDefinite {
    /// Interval at which the factorisation failed.
    pub interval: usize,
}

/// In-place lower Cholesky factor of a small SPD matrix; `None` if a pivot is not positive.
#[inline(always)]
fn cholesky<const N: usize>(m: &SMatrix<f64, N, N>) -> Option<SMatrix<f64, N, N>> {
    let mut l = SMatrix::<f64, N, N>::zeros();
    for j in 0..N {
        let mut diag = m[(j, j)];
        for k in 0..j {
            diag -= l[(j, k)] * l[(j, k)];
        }
        // Reject tiny pivots relative to the diagonal: they signal (near) singularity.
        // (NaN fails the comparison and is rejected too.)
        let pivot_ok = diag > 1e-14 * m[(j, j)].abs().max(1e-300);
        if !pivot_ok || !diag.is_finite() {
            return None;
        }
        let ljj = diag.sqrt();
        l[(j, j)] = ljj;
        for i in (j + 1)..N {
            let mut s = m[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = s / ljj;
        }
    }
    Some(l)
}

/// Solves `L Lᵀ X = B` for the columns of `B`.
#[inline(always)]
fn chol_solve<const N: usize, const C: usize>(
    l: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, C>,
) -> SMatrix<f64, N, C> {
    let mut x = *b;
    for c in 0..C {
        for i in 0..N {
            let mut s = x[(i, c)];
            for k in 0..i {
                s -= l[(i, k)] * x[(k, c)];
            }
            x[(i, c)] = s / l[(i, i)];
        }
        for i in (0..N).rev() {
            let mut s = x[(i, c)];
            for k in (i + 1)..N {
                s -= l[(k, i)] * x[(k, c)];
            }
            x[(i, c)] = s / l[(i, i)];
        }
    }
    x
}

/// [`chol_solve`] for `N` right-hand sides given as the rows of `B` (`bt = Bᵀ`, column-major),
/// returning `Xᵀ`: the same operations on each column of `B`, done for all of them at once.
#[inline(always)]
fn chol_solve_rows<const N: usize, const C: usize>(
    l: &kernels::Mat<N, N>,
    bt: &kernels::Mat<C, N>,
) -> kernels::Mat<C, N> {
    let mut x = *bt;
    for i in 0..N {
        let mut s = x[i];
        for k in 0..i {
            let lik = l[k][i];
            for c in 0..C {
                s[c] -= lik * x[k][c];
            }
        }
        let d = l[i][i];
        for c in 0..C {
            x[i][c] = s[c] / d;
        }
    }
    for i in (0..N).rev() {
        let mut s = x[i];
        for k in (i + 1)..N {
            let lki = l[i][k];
            for c in 0..C {
                s[c] -= lki * x[k][c];
            }
        }
        let d = l[i][i];
        for c in 0..C {
            x[i][c] = s[c] / d;
        }
    }
    x
}

/// Backward sweep: factorises and computes gains, feed-forwards and the cost-to-go for nodes
/// `1..=H` (node 0's cost-to-go is not needed: `dx_0` is given).
///
/// Per interval, with `P = P_{k+1}`, `p = p_{k+1}`: `R̄ = R + δI + BᵀPB`, `S̄ = S + BᵀPA`,
/// `K = −R̄⁻¹S̄`, `k = −R̄⁻¹(r + Bᵀ(p + Pd))`, `P_k = Q + δI + AᵀPA + S̄ᵀK` (symmetrised) and
/// `p_k = q + Aᵀ(p + Pd) + S̄ᵀk`; the products are the kernels' (nalgebra's order), compiled
/// for AVX2 when the processor has it (the same bits either way).
pub fn factorize<const NX: usize, const NU: usize>(
    intervals: &mut [QpInterval<NX, NU>],
    nodes: &mut [QpNode<NX>],
    delta: f64,
) -> Result<(), NotPositiveDefinite> {
    factorize_stages(intervals, nodes, delta)
}

/// [`factorize`] on any [`Stage`] (the solver's own stages).
pub(crate) fn factorize_stages<I: Stage<NX, NU>, const NX: usize, const NU: usize>(
    intervals: &mut [I],
    nodes: &mut [QpNode<NX>],
    delta: f64,
) -> Result<(), NotPositiveDefinite> {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2,fma")]
        fn wide<I: Stage<NX, NU>, const NX: usize, const NU: usize>(
            intervals: &mut [I],
            nodes: &mut [QpNode<NX>],
            delta: f64,
        ) -> Result<(), NotPositiveDefinite> {
            factorize_impl(intervals, nodes, delta)
        }
        if crate::simd::avx2_fma() {
            // SAFETY: the processor has AVX2 and FMA (checked just above).
            return unsafe { wide(intervals, nodes, delta) };
        }
    }
    factorize_impl(intervals, nodes, delta)
}

#[inline(always)]
fn factorize_impl<I: Stage<NX, NU>, const NX: usize, const NU: usize>(
    intervals: &mut [I],
    nodes: &mut [QpNode<NX>],
    delta: f64,
) -> Result<(), NotPositiveDefinite> {
    let h = intervals.len();
    debug_assert_eq!(nodes.len(), h + 1);
    {
        let last = &mut nodes[h];
        last.p_mat.data.0 = kernels::add_diag(&last.q_mat.data.0, delta);
        last.p_vec = last.q_vec;
    }
    for k in (0..h).rev() {
        let (head, tail) = nodes.split_at_mut(k + 1);
        let next = &tail[0];
        let st = &mut intervals[k];
        let p = &next.p_mat.data.0;
        let (a, b) = (&st.a().data.0, &st.b().data.0);
        let pd = kernels::add_vec(
            &next.p_vec.data.0[0],
            &kernels::mul_vec(p, &st.d().data.0[0]),
        );
        let pa = kernels::mul(p, a);
        let pb = kernels::mul(p, b);
        let bt = kernels::transpose(b);
        let rbar = kernels::add(
            &kernels::add_diag(&st.r_mat().data.0, delta),
            &kernels::mul(&bt, &pb),
        );
        let sbar = kernels::add(&st.s_mat().data.0, &kernels::mul(&bt, &pa));
        let rhs = kernels::add_vec(&st.r_vec().data.0[0], &kernels::mul_vec(&bt, &pd));
        let l = cholesky(&SMatrix::from_data(ArrayStorage(rbar)))
            .ok_or(NotPositiveDefinite { interval: k })?;
        // K = −R̄⁻¹S̄, solved on the rows of S̄ (all NX columns at once, lane by lane).
        let sbar_t = kernels::transpose(&sbar);
        let mut k_t = chol_solve_rows(&l.data.0, &sbar_t);
        for row in k_t.iter_mut() {
            for v in row.iter_mut() {
                *v = -*v;
            }
        }
        let gain = kernels::transpose(&k_t);
        let ff = -chol_solve(&l, &SMatrix::<f64, NU, 1>::from_data(ArrayStorage([rhs])));
        if k > 0 {
            let node = &mut head[k];
            let at = kernels::transpose(a);
            let pk = kernels::add(
                &kernels::add(
                    &kernels::add_diag(&st.q_mat(node).data.0, delta),
                    &kernels::mul(&at, &pa),
                ),
                &kernels::mul(&sbar_t, &gain),
            );
            // Symmetrise: round-off would otherwise accumulate over the horizon.
            let pm = &mut node.p_mat.data.0;
            for j in 0..NX {
                for i in 0..NX {
                    pm[j][i] = (pk[j][i] + pk[i][j]) * 0.5;
                }
            }
            node.p_vec.data.0[0] = kernels::add_vec(
                &kernels::add_vec(&node.q_vec.data.0[0], &kernels::mul_vec(&at, &pd)),
                &kernels::mul_vec(&sbar_t, &ff.data.0[0]),
            );
        }
        let (g, f, c) = st.factor_mut();
        *c = l;
        g.data.0 = gain;
        *f = ff;
    }
    Ok(())
}

/// Runs `$imp(args)` compiled for AVX2 + FMA when the processor has them ([`super::simd`]),
/// else the baseline build of the same (`#[inline(always)]`) body.
macro_rules! wide_or_baseline {
    ($imp:ident::<$($c:ident),*>($($arg:ident : $ty:ty),*) -> $ret:ty) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2,fma")]
            fn wide<I: Stage<NX, NU>, const NX: usize, const NU: usize>($($arg: $ty),*) -> $ret {
                $imp::<$($c),*>($($arg),*)
            }
            if crate::simd::avx2_fma() {
                // SAFETY: the processor has AVX2 and FMA (checked just above).
                return unsafe { wide::<$($c),*>($($arg),*) };
            }
        }
        $imp::<$($c),*>($($arg),*)
    }};
}

/// Re-runs only the vector part of the backward sweep (new `q`, `r` or `d`, same matrices): used
/// by second-order corrections. Requires a successful [`factorize`] with the same matrices.
pub fn refactor_vectors<const NX: usize, const NU: usize>(
    intervals: &mut [QpInterval<NX, NU>],
    nodes: &mut [QpNode<NX>],
) {
    refactor_vectors_stages(intervals, nodes)
}

/// [`refactor_vectors`] on any [`Stage`].
pub(crate) fn refactor_vectors_stages<I: Stage<NX, NU>, const NX: usize, const NU: usize>(
    intervals: &mut [I],
    nodes: &mut [QpNode<NX>],
) {
    wide_or_baseline!(refactor_vectors_impl::<I, NX, NU>(
        intervals: &mut [I],
        nodes: &mut [QpNode<NX>]
    ) -> ())
}

#[inline(always)]
fn refactor_vectors_impl<I: Stage<NX, NU>, const NX: usize, const NU: usize>(
    intervals: &mut [I],
    nodes: &mut [QpNode<NX>],
) {
    let h = intervals.len();
    nodes[h].p_vec = nodes[h].q_vec;
    for k in (0..h).rev() {
        let (head, tail) = nodes.split_at_mut(k + 1);
        let next = &tail[0];
        let st = &mut intervals[k];
        let pd = kernels::add_vec(
            &next.p_vec.data.0[0],
            &kernels::mul_vec(&next.p_mat.data.0, &st.d().data.0[0]),
        );
        let bt = kernels::transpose(&st.b().data.0);
        let rhs = kernels::add_vec(&st.r_vec().data.0[0], &kernels::mul_vec(&bt, &pd));
        let ff = {
            let (_, _, chol) = st.factor();
            -chol_solve(chol, &SMatrix::<f64, NU, 1>::from_data(ArrayStorage([rhs])))
        };
        *st.factor_mut().1 = ff;
        if k > 0 {
            // S̄ = −R̄ K, so S̄ᵀ k = −Kᵀ R̄ k.
            let (gain, _, chol) = st.factor();
            let l = &chol.data.0;
            let lt_k = kernels::mul_vec(&kernels::transpose(l), &ff.data.0[0]);
            let rbar_k = kernels::mul_vec(l, &lt_k);
            let node = &mut head[k];
            let at = kernels::transpose(&st.a().data.0);
            let kt = kernels::transpose(&gain.data.0);
            let q_at_pd = kernels::add_vec(&node.q_vec.data.0[0], &kernels::mul_vec(&at, &pd));
            let kt_r = kernels::mul_vec(&kt, &rbar_k);
            let pv = &mut node.p_vec.data.0[0];
            for i in 0..NX {
                pv[i] = q_at_pd[i] - kt_r[i];
            }
        }
    }
}

/// Forward sweep from `dx_0`: writes `dx` (H+1), `du` (H) and the QP multipliers
/// `λ_k = P_k dx_k + p_k` for nodes `1..=H` into `lam` (index 0 left untouched).
pub fn solve_forward<const NX: usize, const NU: usize>(
    intervals: &[QpInterval<NX, NU>],
    nodes: &[QpNode<NX>],
    dx0: &SVector<f64, NX>,
    dx: &mut [SVector<f64, NX>],
    du: &mut [SVector<f64, NU>],
    lam: &mut [SVector<f64, NX>],
) {
    solve_forward_stages(intervals, nodes, dx0, dx, du, lam)
}

/// [`solve_forward`] on any [`Stage`].
pub(crate) fn solve_forward_stages<I: Stage<NX, NU>, const NX: usize, const NU: usize>(
    intervals: &[I],
    nodes: &[QpNode<NX>],
    dx0: &SVector<f64, NX>,
    dx: &mut [SVector<f64, NX>],
    du: &mut [SVector<f64, NU>],
    lam: &mut [SVector<f64, NX>],
) {
    wide_or_baseline!(solve_forward_impl::<I, NX, NU>(
        intervals: &[I],
        nodes: &[QpNode<NX>],
        dx0: &SVector<f64, NX>,
        dx: &mut [SVector<f64, NX>],
        du: &mut [SVector<f64, NU>],
        lam: &mut [SVector<f64, NX>]
    ) -> ())
}

#[inline(always)]
fn solve_forward_impl<I: Stage<NX, NU>, const NX: usize, const NU: usize>(
    intervals: &[I],
    nodes: &[QpNode<NX>],
    dx0: &SVector<f64, NX>,
    dx: &mut [SVector<f64, NX>],
    du: &mut [SVector<f64, NU>],
    lam: &mut [SVector<f64, NX>],
) {
    let h = intervals.len();
    let (dx, du, lam) = (&mut dx[..=h], &mut du[..h], &mut lam[..=h]);
    dx[0] = *dx0;
    for (k, st) in intervals.iter().enumerate() {
        let x = dx[k].data.0[0];
        let (gain, ff, _) = st.factor();
        let u = kernels::add_vec(&kernels::mul_vec(&gain.data.0, &x), &ff.data.0[0]);
        du[k].data.0[0] = u;
        let ax_bu = kernels::add_vec(
            &kernels::mul_vec(&st.a().data.0, &x),
            &kernels::mul_vec(&st.b().data.0, &u),
        );
        let xn = kernels::add_vec(&ax_bu, &st.d().data.0[0]);
        dx[k + 1].data.0[0] = xn;
        let node = &nodes[k + 1];
        lam[k + 1].data.0[0] = kernels::add_vec(
            &kernels::mul_vec(&node.p_mat.data.0, &xn),
            &node.p_vec.data.0[0],
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_solves_and_rejects_indefinite() {
        let m = SMatrix::<f64, 3, 3>::new(4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0);
        let l = cholesky(&m).unwrap();
        assert!((l * l.transpose() - m).amax() < 1e-14);
        let b = SMatrix::<f64, 3, 2>::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0);
        let x = chol_solve(&l, &b);
        assert!((m * x - b).amax() < 1e-13);
        let xt = chol_solve_rows(&l.data.0, &b.transpose().data.0);
        assert_eq!(
            xt,
            x.transpose().data.0,
            "bit for bit the column-wise solve"
        );
        let bad = SMatrix::<f64, 2, 2>::new(1.0, 2.0, 2.0, 1.0);
        assert!(cholesky(&bad).is_none());
    }
}
