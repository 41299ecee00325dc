//! Box-bound multipliers of one vector variable and the interior-point operations on them.
//!
//! A variable's multipliers are the pair `[z_l, z_u]` ([`Bounds`]), the layout of
//! [`Iterate`](super::Iterate)'s `z_input` and `z_state`, so the solver's iterate is the
//! snapshot type itself. An infinite bound carries a zero multiplier and is skipped everywhere.

use nalgebra::SVector;

/// Safeguard of the bound multipliers: `z ∈ \[μ/(κ s), κ μ/s\]` (IPOPT's `κ_Σ`).
const KAPPA_SIGMA: f64 = 1e10;

/// Lower and upper multipliers `[z_l, z_u]` of one vector variable's box bounds (also used for
/// their steps and for the corrector's per-bound terms, which have the same shape).
pub(super) type Bounds<const N: usize> = [SVector<f64, N>; 2];

/// Index of the lower-bound multipliers in a [`Bounds`] pair.
const LO: usize = 0;
/// Index of the upper-bound multipliers in a [`Bounds`] pair.
const HI: usize = 1;

/// Both multipliers zero (an unconstrained variable, or a cleared step).
#[inline]
pub(super) fn zero<const N: usize>() -> Bounds<N> {
    [SVector::zeros(), SVector::zeros()]
}

/// Pushes `w` strictly inside `\[lo, hi\]` (IPOPT's `bound_push`/`bound_frac` = 1e-2).
pub(super) fn push_inside<const N: usize>(
    w: &mut SVector<f64, N>,
    lo: &SVector<f64, N>,
    hi: &SVector<f64, N>,
) {
    for i in 0..N {
        let width = hi[i] - lo[i];
        if lo[i].is_finite() {
            let p = (1e-2 * lo[i].abs().max(1.0)).min(1e-2 * width);
            w[i] = w[i].max(lo[i] + p);
        }
        if hi[i].is_finite() {
            let p = (1e-2 * hi[i].abs().max(1.0)).min(1e-2 * width);
            w[i] = w[i].min(hi[i] - p);
        }
    }
}

/// The interior-point operations on a variable's bound multipliers `self = [z_l, z_u]`.
pub(super) trait BoundMultipliers<const N: usize> {
    /// Centred multipliers `z = μ/s` for finite bounds, zero otherwise.
    fn centre(&mut self, w: &SVector<f64, N>, lo: &SVector<f64, N>, hi: &SVector<f64, N>, mu: f64);

    /// Ensures finite bounds carry a positive multiplier (after a warm-start shift).
    fn floor(&mut self, w: &SVector<f64, N>, lo: &SVector<f64, N>, hi: &SVector<f64, N>, mu: f64);

    /// Primal-dual barrier Hessian diagonal `Σ` and barrier gradient.
    fn barrier(
        &self,
        w: &SVector<f64, N>,
        lo: &SVector<f64, N>,
        hi: &SVector<f64, N>,
        mu: f64,
    ) -> (SVector<f64, N>, SVector<f64, N>);

    /// Multiplier steps for a primal step `dw`.
    /// `corr` holds Mehrotra's second-order terms `Δz_aff Δs_aff` (zero for a plain step).
    fn step(
        &self,
        w: &SVector<f64, N>,
        dw: &SVector<f64, N>,
        lo: &SVector<f64, N>,
        hi: &SVector<f64, N>,
        mu: f64,
        corr: &Bounds<N>,
    ) -> Bounds<N>;

    /// Largest dual step keeping multipliers above `(1 − τ)` of their value.
    fn max_dual_step(&self, dz: &Bounds<N>, tau: f64, alpha: f64) -> f64;

    /// `z += α dz`, then the `κ_Σ` safeguard.
    fn update(
        &mut self,
        dz: &Bounds<N>,
        alpha: f64,
        w: &SVector<f64, N>,
        lo: &SVector<f64, N>,
        hi: &SVector<f64, N>,
        mu: f64,
    );

    /// `max |z s − μ|`, and `Σ z`.
    fn complementarity(
        &self,
        w: &SVector<f64, N>,
        lo: &SVector<f64, N>,
        hi: &SVector<f64, N>,
        mu: f64,
    ) -> (f64, f64);
}

impl<const N: usize> BoundMultipliers<N> for Bounds<N> {
    fn centre(&mut self, w: &SVector<f64, N>, lo: &SVector<f64, N>, hi: &SVector<f64, N>, mu: f64) {
        for i in 0..N {
            self[LO][i] = if lo[i].is_finite() {
                mu / (w[i] - lo[i])
            } else {
                0.0
            };
            self[HI][i] = if hi[i].is_finite() {
                mu / (hi[i] - w[i])
            } else {
                0.0
            };
        }
    }

    fn floor(&mut self, w: &SVector<f64, N>, lo: &SVector<f64, N>, hi: &SVector<f64, N>, mu: f64) {
        for i in 0..N {
            if lo[i].is_finite() {
                self[LO][i] = self[LO][i].max(1e-2 * mu / (w[i] - lo[i]));
            } else {
                self[LO][i] = 0.0;
            }
            if hi[i].is_finite() {
                self[HI][i] = self[HI][i].max(1e-2 * mu / (hi[i] - w[i]));
            } else {
                self[HI][i] = 0.0;
            }
        }
    }

    #[inline(always)]
    fn barrier(
        &self,
        w: &SVector<f64, N>,
        lo: &SVector<f64, N>,
        hi: &SVector<f64, N>,
        mu: f64,
    ) -> (SVector<f64, N>, SVector<f64, N>) {
        let mut sigma = SVector::<f64, N>::zeros();
        let mut grad = SVector::<f64, N>::zeros();
        for i in 0..N {
            if lo[i].is_finite() {
                let s = w[i] - lo[i];
                sigma[i] += self[LO][i] / s;
                grad[i] -= mu / s;
            }
            if hi[i].is_finite() {
                let s = hi[i] - w[i];
                sigma[i] += self[HI][i] / s;
                grad[i] += mu / s;
            }
        }
        (sigma, grad)
    }

    #[inline(always)]
    fn step(
        &self,
        w: &SVector<f64, N>,
        dw: &SVector<f64, N>,
        lo: &SVector<f64, N>,
        hi: &SVector<f64, N>,
        mu: f64,
        corr: &Bounds<N>,
    ) -> Bounds<N> {
        let mut d = zero();
        for i in 0..N {
            if lo[i].is_finite() {
                let s = w[i] - lo[i];
                d[LO][i] = (mu - corr[LO][i]) / s - self[LO][i] - self[LO][i] / s * dw[i];
            }
            if hi[i].is_finite() {
                let s = hi[i] - w[i];
                d[HI][i] = (mu - corr[HI][i]) / s - self[HI][i] + self[HI][i] / s * dw[i];
            }
        }
        d
    }

    #[inline(always)]
    fn max_dual_step(&self, dz: &Bounds<N>, tau: f64, mut alpha: f64) -> f64 {
        for i in 0..N {
            if dz[LO][i] < 0.0 {
                alpha = alpha.min(-tau * self[LO][i] / dz[LO][i]);
            }
            if dz[HI][i] < 0.0 {
                alpha = alpha.min(-tau * self[HI][i] / dz[HI][i]);
            }
        }
        alpha
    }

    #[inline(always)]
    fn update(
        &mut self,
        dz: &Bounds<N>,
        alpha: f64,
        w: &SVector<f64, N>,
        lo: &SVector<f64, N>,
        hi: &SVector<f64, N>,
        mu: f64,
    ) {
        for i in 0..N {
            if lo[i].is_finite() {
                let s = w[i] - lo[i];
                let z = self[LO][i] + alpha * dz[LO][i];
                self[LO][i] = z.clamp(mu / (KAPPA_SIGMA * s), KAPPA_SIGMA * mu / s);
            }
            if hi[i].is_finite() {
                let s = hi[i] - w[i];
                let z = self[HI][i] + alpha * dz[HI][i];
                self[HI][i] = z.clamp(mu / (KAPPA_SIGMA * s), KAPPA_SIGMA * mu / s);
            }
        }
    }

    #[inline(always)]
    fn complementarity(
        &self,
        w: &SVector<f64, N>,
        lo: &SVector<f64, N>,
        hi: &SVector<f64, N>,
        mu: f64,
    ) -> (f64, f64) {
        let mut err: f64 = 0.0;
        let mut sum = 0.0;
        for i in 0..N {
            if lo[i].is_finite() {
                err = err.max((self[LO][i] * (w[i] - lo[i]) - mu).abs());
                sum += self[LO][i];
            }
            if hi[i].is_finite() {
                err = err.max((self[HI][i] * (hi[i] - w[i]) - mu).abs());
                sum += self[HI][i];
            }
        }
        (err, sum)
    }
}

/// `ln Π s` over the finite bounds of `w`, or NaN when the product leaves the comfortable range
/// of f64 (then [`barrier_from_log`] sums per slack). One logarithm of the product instead of
/// one per slack: the line search evaluates this for every trial point, and keeps it for the
/// accepted one.
#[inline(always)]
pub(super) fn log_slacks<const N: usize>(
    w: &SVector<f64, N>,
    lo: &SVector<f64, N>,
    hi: &SVector<f64, N>,
) -> f64 {
    let mut product = 1.0;
    for i in 0..N {
        if lo[i].is_finite() {
            product *= w[i] - lo[i];
        }
        if hi[i].is_finite() {
            product *= hi[i] - w[i];
        }
    }
    if product > 1e-280 && product < 1e280 {
        product.ln()
    } else {
        f64::NAN
    }
}

/// `−μ Σ ln s` over the finite bounds of `w`, from `log = log_slacks(w, lo, hi)`.
#[inline(always)]
pub(super) fn barrier_from_log<const N: usize>(
    log: f64,
    w: &SVector<f64, N>,
    lo: &SVector<f64, N>,
    hi: &SVector<f64, N>,
    mu: f64,
) -> f64 {
    if !log.is_nan() {
        return -mu * log;
    }
    let mut v = 0.0;
    for i in 0..N {
        if lo[i].is_finite() {
            v -= mu * (w[i] - lo[i]).ln();
        }
        if hi[i].is_finite() {
            v -= mu * (hi[i] - w[i]).ln();
        }
    }
    v
}

/// Corrector terms `Δz Δs` of a predictor step, and the shift they make in the condensed
/// gradient (`+c_l/s_l − c_u/s_u`).
#[inline(always)]
pub(super) fn corrector<const N: usize>(
    w: &SVector<f64, N>,
    dw: &SVector<f64, N>,
    dz: &Bounds<N>,
    lo: &SVector<f64, N>,
    hi: &SVector<f64, N>,
) -> (Bounds<N>, SVector<f64, N>) {
    let mut c = zero();
    let mut g = SVector::<f64, N>::zeros();
    for i in 0..N {
        if lo[i].is_finite() {
            c[LO][i] = dz[LO][i] * dw[i];
            g[i] += c[LO][i] / (w[i] - lo[i]);
        }
        if hi[i].is_finite() {
            c[HI][i] = -dz[HI][i] * dw[i];
            g[i] -= c[HI][i] / (hi[i] - w[i]);
        }
    }
    (c, g)
}

/// Largest primal step in (0, `alpha`] keeping slacks above `(1 − τ)` of their value.
#[inline(always)]
pub(super) fn max_primal_step<const N: usize>(
    w: &SVector<f64, N>,
    dw: &SVector<f64, N>,
    lo: &SVector<f64, N>,
    hi: &SVector<f64, N>,
    tau: f64,
    mut alpha: f64,
) -> f64 {
    for i in 0..N {
        if lo[i].is_finite() && dw[i] < 0.0 {
            alpha = alpha.min(-tau * (w[i] - lo[i]) / dw[i]);
        }
        if hi[i].is_finite() && dw[i] > 0.0 {
            alpha = alpha.min(tau * (hi[i] - w[i]) / dw[i]);
        }
    }
    alpha
}

/// Whether the box `[lo, hi]` has a finite bound. A variable without one carries zero
/// multipliers, zero multiplier steps and no barrier term, so the solver skips every bound
/// operation on it (the gate MPC has no state bounds: half of its per-stage bound work).
pub(super) fn any_finite<const N: usize>(lo: &SVector<f64, N>, hi: &SVector<f64, N>) -> bool {
    lo.iter().chain(hi.iter()).any(|v| v.is_finite())
}

/// Number of finite bounds.
pub(super) fn count<const N: usize>(lo: &SVector<f64, N>, hi: &SVector<f64, N>) -> usize {
    lo.iter().filter(|v| v.is_finite()).count() + hi.iter().filter(|v| v.is_finite()).count()
}
