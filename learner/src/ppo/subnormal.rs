//! Flush subnormal floats to zero on the calling thread.
//!
//! When a gradient is exactly zero for many steps (a value head on the clipped branch of the
//! value loss), Adam's first moment decays geometrically into the subnormal range and stays
//! there: every later arithmetic on it takes a microcode assist of ~100 cycles. In the soak
//! (docs/soak.md) all 6,785 value-head moments were subnormal and a PPO update took 3.0 s
//! instead of 1.4 s. The trainer thread therefore runs with FTZ/DAZ (x86-64) or FZ (aarch64):
//! results below 2⁻¹²⁶ become 0. Only the trainer does; evaluation and the actors' physics keep
//! IEEE semantics, so their figures are unchanged.

/// Sets flush-to-zero for this thread only; threads it spawns afterwards inherit it.
pub fn flush_subnormals_on_this_thread() {
    #[cfg(target_arch = "x86_64")]
    {
        const FTZ: u32 = 1 << 15; // results: subnormal -> 0
        const DAZ: u32 = 1 << 6; // inputs: subnormal read as 0
        let mut csr: u32 = 0;
        // SAFETY: stmxcsr/ldmxcsr only read and write this thread's SSE control register; the
        // bits set change how subnormals round, nothing about memory or control flow.
        unsafe {
            std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack, preserves_flags));
            csr |= FTZ | DAZ;
            std::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack, readonly, preserves_flags));
        }
    }
    #[cfg(target_arch = "aarch64")]
    {
        const FZ: u64 = 1 << 24;
        // SAFETY: FPCR is this thread's floating-point control register; FZ only changes how
        // subnormals round.
        unsafe {
            let mut fpcr: u64;
            std::arch::asm!("mrs {}, fpcr", out(reg) fpcr, options(nomem, nostack, preserves_flags));
            fpcr |= FZ;
            std::arch::asm!("msr fpcr, {}", in(reg) fpcr, options(nomem, nostack, preserves_flags));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::hint::black_box;

    #[test]
    #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
    fn subnormal_results_become_zero_on_the_flushed_thread_only() {
        let tiny = || black_box(f32::MIN_POSITIVE) * black_box(0.25f32);
        let (before, after) = std::thread::spawn(move || {
            let before = tiny();
            flush_subnormals_on_this_thread();
            (before, tiny())
        })
        .join()
        .unwrap();
        assert!(before > 0.0 && before.is_subnormal(), "IEEE by default: {before:e}");
        assert_eq!(after, 0.0, "flushed");
        // Adam's case: a moment decaying by β1 = 0.9 under zero gradients, 800 steps from 1e-3.
        let decay = || {
            let mut m = black_box(1e-3f32);
            for _ in 0..800 {
                m *= black_box(0.9f32);
            }
            m
        };
        let ieee = decay();
        assert!(ieee.is_subnormal(), "{ieee:e}");
        let flushed = std::thread::spawn(move || {
            flush_subnormals_on_this_thread();
            decay()
        })
        .join()
        .unwrap();
        assert_eq!(flushed, 0.0);
        assert!(tiny() > 0.0, "the test thread itself is untouched");
    }
}
