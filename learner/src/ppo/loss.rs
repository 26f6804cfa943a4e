//! PPO's clipped surrogate, value loss and diagnostics (Schulman et al. 2017; CleanRL's names).

use candle_core::{Result, Tensor};

/// One minibatch's losses as tensors (`total` carries the graph) and diagnostics as scalars.
pub struct LossParts {
    pub total: Tensor,
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clip_fraction: f64,
}

/// What the loss needs from a minibatch, each `[B]` (`entropy` is a scalar tensor).
pub struct LossInput<'a> {
    pub new_log_prob: &'a Tensor,
    pub old_log_prob: &'a Tensor,
    pub advantages: &'a Tensor,
    pub new_value: &'a Tensor,
    pub old_value: &'a Tensor,
    pub returns: &'a Tensor,
    pub entropy: &'a Tensor,
}

/// Coefficients of the loss.
#[derive(Clone, Copy, Debug)]
pub struct LossCoefs {
    pub clip_coef: f64,
    pub clip_vloss: bool,
    pub vf_coef: f64,
    pub ent_coef: f64,
}

/// total = max(−A·r, −A·clip(r, 1±ε)).mean() + vf_coef · ½ max((v−R)², (v_clip−R)²).mean()
///         − ent_coef · H,  with r = exp(logπ − logπ_old).
pub fn ppo_loss(x: &LossInput<'_>, c: LossCoefs) -> Result<LossParts> {
    let log_ratio = x.new_log_prob.sub(x.old_log_prob)?;
    let ratio = log_ratio.exp()?;
    let unclipped = x.advantages.neg()?.mul(&ratio)?;
    let clipped = x.advantages.neg()?.mul(&ratio.clamp(1.0 - c.clip_coef, 1.0 + c.clip_coef)?)?;
    let pg = unclipped.maximum(&clipped)?.mean_all()?;

    let v_err = x.new_value.sub(x.returns)?.sqr()?;
    let v_loss = if c.clip_vloss {
        let delta = x.new_value.sub(x.old_value)?.clamp(-c.clip_coef, c.clip_coef)?;
        let v_clipped = x.old_value.add(&delta)?;
        v_err.maximum(&v_clipped.sub(x.returns)?.sqr()?)?.mean_all()?.affine(0.5, 0.0)?
    } else {
        v_err.mean_all()?.affine(0.5, 0.0)?
    };
    let total = pg.add(&v_loss.affine(c.vf_coef, 0.0)?)?.sub(&x.entropy.affine(c.ent_coef, 0.0)?)?;

    // Diagnostics without gradients: k3 KL estimator (Schulman's "approximating KL"), clip share.
    let lr = log_ratio.detach();
    let r = ratio.detach();
    let approx_kl = r.affine(1.0, -1.0)?.sub(&lr)?.mean_all()?.to_scalar::<f32>()?;
    let clip_fraction = r
        .affine(1.0, -1.0)?
        .abs()?
        .gt(c.clip_coef)?
        .to_dtype(candle_core::DType::F32)?
        .mean_all()?
        .to_scalar::<f32>()?;
    Ok(LossParts {
        policy_loss: f64::from(pg.to_scalar::<f32>()?),
        value_loss: f64::from(v_loss.to_scalar::<f32>()?),
        entropy: f64::from(x.entropy.to_scalar::<f32>()?),
        approx_kl: f64::from(approx_kl),
        clip_fraction: f64::from(clip_fraction),
        total,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use proptest::prelude::*;

    fn t(v: &[f32]) -> Tensor {
        Tensor::from_slice(v, v.len(), &Device::Cpu).unwrap()
    }

    fn coefs(clip: f64) -> LossCoefs {
        LossCoefs { clip_coef: clip, clip_vloss: true, vf_coef: 0.5, ent_coef: 0.0 }
    }

    proptest! {
        #[test]
        fn ratio_one_clipped_equals_unclipped(adv in prop::collection::vec(-5.0f32..5.0, 1..64), clip in 0.05f64..0.5) {
            let n = adv.len();
            let lp: Vec<f32> = (0..n).map(|i| -(i as f32) * 0.1).collect();
            let zeros = vec![0.0f32; n];
            let (lp, a, z) = (t(&lp), t(&adv), t(&zeros));
            let ent = Tensor::new(0.0f32, &Device::Cpu).unwrap();
            let parts = ppo_loss(&LossInput { new_log_prob: &lp, old_log_prob: &lp, advantages: &a, new_value: &z, old_value: &z, returns: &z, entropy: &ent }, coefs(clip)).unwrap();
            let unclipped = -adv.iter().map(|&x| f64::from(x)).sum::<f64>() / n as f64;
            prop_assert!((parts.policy_loss - unclipped).abs() < 1e-5);
            prop_assert_eq!(parts.clip_fraction, 0.0);
            prop_assert!(parts.approx_kl.abs() < 1e-7);
        }

        #[test]
        fn clip_fraction_in_unit_interval(d in prop::collection::vec(-2.0f32..2.0, 1..64), clip in 0.05f64..0.5) {
            let n = d.len();
            let old = vec![0.0f32; n];
            let ones = vec![1.0f32; n];
            let ent = Tensor::new(0.0f32, &Device::Cpu).unwrap();
            let (nl, ol, a) = (t(&d), t(&old), t(&ones));
            let parts = ppo_loss(&LossInput { new_log_prob: &nl, old_log_prob: &ol, advantages: &a, new_value: &ol, old_value: &ol, returns: &ol, entropy: &ent }, coefs(clip)).unwrap();
            prop_assert!((0.0..=1.0).contains(&parts.clip_fraction));
            let want = d.iter().filter(|&&x| (f64::from(x).exp() - 1.0).abs() > clip).count() as f64 / n as f64;
            prop_assert!((parts.clip_fraction - want).abs() < 1e-6);
            prop_assert!(parts.approx_kl >= -1e-6, "k3 estimator is non-negative");
        }
    }

    #[test]
    fn clipping_caps_the_gain_of_a_large_ratio() {
        // Positive advantage, ratio e^1 ≈ 2.72 > 1.2: the surrogate stops at 1.2·A.
        let ent = Tensor::new(0.0f32, &Device::Cpu).unwrap();
        let (nl, ol, a, z) = (t(&[1.0]), t(&[0.0]), t(&[2.0]), t(&[0.0]));
        let p = ppo_loss(
            &LossInput {
                new_log_prob: &nl,
                old_log_prob: &ol,
                advantages: &a,
                new_value: &z,
                old_value: &z,
                returns: &z,
                entropy: &ent,
            },
            coefs(0.2),
        )
        .unwrap();
        assert!((p.policy_loss + 2.4).abs() < 1e-5, "{}", p.policy_loss);
        assert_eq!(p.clip_fraction, 1.0);
        // Value clipping: new value far from old, the clipped error is the larger one here.
        let (nv, ov, ret) = (t(&[3.0]), t(&[0.0]), t(&[3.0]));
        let p = ppo_loss(
            &LossInput {
                new_log_prob: &ol,
                old_log_prob: &ol,
                advantages: &a,
                new_value: &nv,
                old_value: &ov,
                returns: &ret,
                entropy: &ent,
            },
            coefs(0.2),
        )
        .unwrap();
        assert!((p.value_loss - 0.5 * 2.8f64.powi(2)).abs() < 1e-4, "{}", p.value_loss);
    }
}
