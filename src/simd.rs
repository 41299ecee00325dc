//! Runtime choice of the instruction set for the hot kernels (the model's derivatives and the
//! solver's Riccati sweep, both beneath this module's users).
//!
//! The portable build targets x86-64's baseline (SSE2: two `f64` lanes). The Riccati sweep, the
//! solver's stage loops (`wide`), the quadrotor's closed form
//! (`QuadrotorRk4::linearize_second_order`, and `step_x4`, four steps in the lanes of `F64x4`)
//! and the generic RK4's derivative sweeps are compiled a second time with AVX2 and FMA enabled
//! (four lanes) and chosen at run time when the processor has them. The arithmetic is the same
//! operation for operation: the compiler
//! neither reassociates floating-point sums nor contracts a product and a sum into a fused
//! multiply-add on its own, so both versions give the same bits.

pub(crate) mod kernels;

/// Whether the AVX2 + FMA versions of the kernels can run on this processor (detected once;
/// afterwards one relaxed load).
#[inline]
pub(crate) fn avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Runs `f` compiled for AVX2 and FMA when the processor has them (the same bits as the baseline
/// build): the solver's stage loops and the models' derivatives get four lanes as the kernels
/// do. What `f` calls must be `#[inline(always)]` to be compiled into it, and so must the
/// closure itself (`wide(#[inline(always)] || …)`): left to the inliner, the closures were
/// compiled on their own, for the baseline, and `run` only called them.
#[inline(always)]
pub(crate) fn wide<T>(f: impl FnOnce() -> T) -> T {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2,fma")]
        fn run<T>(f: impl FnOnce() -> T) -> T {
            f()
        }
        if crate::simd::avx2_fma() {
            // SAFETY: the processor has AVX2 and FMA (checked just above).
            return unsafe { run(f) };
        }
    }
    f()
}

/// The instruction set the hot kernels run with on this processor: `"avx2+fma"` or
/// `"baseline"` (x86-64's SSE2, or another architecture's default).
pub fn kernel_instruction_set() -> &'static str {
    if avx2_fma() {
        "avx2+fma"
    } else {
        "baseline"
    }
}

/// A number type a kernel can be written over: `f64` (one interval) or [`F64x4`] (four
/// intervals, one per lane; the quadrotor's closed-form step in the line search). Every operation is lane by lane and the IEEE one
/// of `f64` (no fused multiply-add, no reassociation), so lane `l` of a result has the bits the
/// `f64` code gives for interval `l`.
pub(crate) trait Lane:
    nalgebra::Scalar
    + Copy
    + num_traits::Zero
    + num_traits::One
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Neg<Output = Self>
    + std::ops::AddAssign
    + std::ops::SubAssign
    + std::ops::MulAssign
{
    /// `v` in every lane.
    fn splat(v: f64) -> Self;
}

impl Lane for f64 {
    #[inline(always)]
    fn splat(v: f64) -> Self {
        v
    }
}

/// Four `f64` lanes (32-byte aligned: one AVX register).
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub(crate) struct F64x4(pub [f64; 4]);

macro_rules! lanewise {
    ($tr:ident, $f:ident, $op:tt, $tra:ident, $fa:ident) => {
        impl std::ops::$tr for F64x4 {
            type Output = F64x4;
            #[inline(always)]
            fn $f(self, o: F64x4) -> F64x4 {
                let (a, b) = (self.0, o.0);
                F64x4([a[0] $op b[0], a[1] $op b[1], a[2] $op b[2], a[3] $op b[3]])
            }
        }
        impl std::ops::$tra for F64x4 {
            #[inline(always)]
            fn $fa(&mut self, o: F64x4) {
                *self = std::ops::$tr::$f(*self, o);
            }
        }
    };
}
lanewise!(Add, add, +, AddAssign, add_assign);
lanewise!(Sub, sub, -, SubAssign, sub_assign);
lanewise!(Mul, mul, *, MulAssign, mul_assign);

impl std::ops::Neg for F64x4 {
    type Output = F64x4;
    #[inline(always)]
    fn neg(self) -> F64x4 {
        let a = self.0;
        F64x4([-a[0], -a[1], -a[2], -a[3]])
    }
}

impl num_traits::Zero for F64x4 {
    #[inline(always)]
    fn zero() -> Self {
        F64x4([0.0; 4])
    }
    #[inline(always)]
    fn is_zero(&self) -> bool {
        self.0.iter().all(|v| *v == 0.0)
    }
}

impl num_traits::One for F64x4 {
    #[inline(always)]
    fn one() -> Self {
        F64x4([1.0; 4])
    }
}

impl Lane for F64x4 {
    #[inline(always)]
    fn splat(v: f64) -> Self {
        F64x4([v; 4])
    }
}

#[cfg(test)]
/// Deterministic test values in [−1, 1) from `seed` (a linear congruential generator: the
/// kernels' tests need many numbers, not good randomness).
pub(crate) fn test_values(mut seed: u64) -> impl FnMut() -> f64 {
    move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
    }
}
