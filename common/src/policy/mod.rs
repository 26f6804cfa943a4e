//! The one policy network: a diagonal-Gaussian actor and a separate value network (Baselines'
//! `value_network='copy'`), each an MLP with two tanh hidden layers, plus a learned
//! state-independent log standard deviation. The learner trains it with candle
//! ([`ActorCritic`]); the actor runs the same weights through a hand-written f32 forward pass
//! ([`InferencePolicy`]) because candle's per-op overhead dominates at batch 1. A test proves the
//! two agree.
//!
//! Weight names (stable): `pi.fc0`, `pi.fc1`, `pi.out`, `vf.fc0`, `vf.fc1`, `vf.out` (each with
//! `.weight` of shape [out, in] and `.bias` [out]), `pi.log_std` [act_dim]; observation
//! normalisation travels beside them as `obs_rms.mean`, `obs_rms.var` [obs_dim] and
//! `obs_rms.count` [1] (f64).

#[cfg(feature = "train")]
mod fused;
mod inference;
#[cfg(feature = "train")]
mod network;
mod normalizer;
mod params;

#[cfg(feature = "train")]
pub use fused::f32_rows;
pub use inference::{InferencePolicy, gaussian_log_prob};
#[cfg(feature = "train")]
pub use network::ActorCritic;
pub use normalizer::ObsNormalizer;
pub use params::{PolicyParams, PolicySnapshot};

/// Shapes of the network.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PolicySpec {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub hidden: usize,
}

/// The layers, in order, as (name, input width, output width, orthogonal-init gain).
/// Gains follow Baselines: √2 for hidden layers, 0.01 for the policy head, 1 for the value head.
fn layers(s: PolicySpec) -> [(&'static str, usize, usize, f64); 6] {
    let h = s.hidden;
    let sqrt2 = std::f64::consts::SQRT_2;
    [
        ("pi.fc0", s.obs_dim, h, sqrt2),
        ("pi.fc1", h, h, sqrt2),
        ("pi.out", h, s.act_dim, 0.01),
        ("vf.fc0", s.obs_dim, h, sqrt2),
        ("vf.fc1", h, h, sqrt2),
        ("vf.out", h, 1, 1.0),
    ]
}

pub const LOG_STD: &str = "pi.log_std";

/// tanh as a rational function, x·P(x²)/Q(x²) with x clamped to ±7.905, whose coefficients are
/// the minimax fit Eigen uses for float tanh (max error a few ulp). libm's `tanhf` was half of a
/// PPO update's time and most of an actor's inference; this vectorises and is 5–10× faster.
/// Both the candle network and the hand-written forward pass use it, so they stay identical.
#[inline]
pub fn fast_tanh(x: f32) -> f32 {
    const CLAMP: f32 = 7.905_311;
    let x = x.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let mut p = -2.760_768_5e-16f32;
    p = p * x2 + 2.000_188e-13;
    p = p * x2 + -8.604_672e-11;
    p = p * x2 + 5.122_297e-8;
    p = p * x2 + 1.485_722_4e-5;
    p = p * x2 + 6.372_619_4e-4;
    p = p * x2 + 4.893_524_6e-3;
    let mut q = 1.198_258_4e-6f32;
    q = q * x2 + 1.185_347_1e-4;
    q = q * x2 + 2.268_434_6e-3;
    q = q * x2 + 4.893_525e-3;
    // Near 0 tanh x = x to f32 precision. A select, not an early return, so a loop over a
    // slice vectorises (same values either way).
    if x.abs() < 0.0004 { x } else { x * p / q }
}

/// [`fast_tanh`] of every value in place, eight lanes at a time where the CPU has AVX2. The
/// build targets baseline x86-64 (four SSE lanes) and this loop was about a seventh of a PPO
/// update's time (docs/scaling.md); the wide loop runs the same IEEE operations in the same
/// order (no FMA is enabled, so nothing is fused), so both give the same bits.
pub fn tanh_in_place(v: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        return unsafe { tanh_in_place_avx2(v) };
    }
    tanh_in_place_portable(v)
}

#[inline(always)]
fn tanh_in_place_portable(v: &mut [f32]) {
    v.iter_mut().for_each(|x| *x = fast_tanh(*x));
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn tanh_in_place_avx2(v: &mut [f32]) {
    tanh_in_place_portable(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wide_tanh_loop_gives_the_portable_loops_bits() {
        // Every clamp branch, the near-zero select, subnormals, signed zeros, infinities and NaN.
        let mut v: Vec<f32> = (-4000..4000).map(|i| i as f32 * 0.0025).collect();
        v.extend([0.0, -0.0, 1e-39, -3e-4, 4e-4, 7.9, -7.95, 50.0, f32::INFINITY, f32::NEG_INFINITY, f32::NAN]);
        let (mut wide, mut narrow) = (v.clone(), v);
        tanh_in_place(&mut wide);
        tanh_in_place_portable(&mut narrow);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&wide), bits(&narrow));
    }

    #[test]
    fn fast_tanh_matches_libm() {
        // Reference: libm's tanhf over a dense grid including the clamp region.
        let mut worst = 0.0f32;
        for i in -20_000..=20_000 {
            let x = i as f32 * 0.0005;
            worst = worst.max((fast_tanh(x) - x.tanh()).abs());
        }
        assert!(worst < 5e-7, "max |fast_tanh − tanh| = {worst}");
        assert_eq!(fast_tanh(50.0), fast_tanh(8.0));
        assert!((fast_tanh(50.0) - 1.0).abs() < 1e-6);
    }
}
