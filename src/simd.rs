//! Runtime choice of the instruction set for the hot kernels (the model's derivatives and the
//! solver's Riccati sweep, both beneath this module's users).
//!
//! The portable build targets x86-64's baseline (SSE2: two `f64` lanes). The Riccati sweep and
//! the quadrotor's closed-form derivatives (`QuadrotorRk4::linearize_second_order`) are
//! compiled a second time with AVX2 and FMA enabled (four lanes) and chosen at run time when
//! the processor has them. The arithmetic is the same operation for operation: the compiler
//! neither reassociates floating-point sums nor contracts a product and a sum into a fused
//! multiply-add on its own, so both versions give the same bits.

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

/// The instruction set the hot kernels run with on this processor: `"avx2+fma"` or
/// `"baseline"` (x86-64's SSE2, or another architecture's default).
pub fn kernel_instruction_set() -> &'static str {
    if avx2_fma() {
        "avx2+fma"
    } else {
        "baseline"
    }
}
