//! PPO's clipped surrogate, value loss and diagnostics (Schulman et al. 2017; CleanRL's names).
//! The surrogate and value loss of a minibatch are one fused candle op over the new
//! log-probabilities and values: written as tensor expressions they were about 25 ops forward
//! and more backward, each a fresh buffer, for a few hundred rows (docs/scaling.md).

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor, bail};
use pushback_common::policy::f32_rows;
use std::sync::Arc;

/// What a minibatch's loss compares against, one entry per row; advantages already normalised.
/// A half's job may leave the other half's fields empty (`len` counts the policy's rows).
/// `old_log_prob` and `old_value` are the proximal policy's: the behaviour policy's for a
/// batch of the current version, the current network's for an older one.
#[derive(Clone, Debug, Default)]
pub struct Targets {
    pub old_log_prob: Vec<f32>,
    pub advantages: Vec<f32>,
    pub old_value: Vec<f32>,
    pub returns: Vec<f32>,
    /// Each row's surrogate weight, truncated π_proximal / π_behaviour (empty: all 1).
    pub weights: Vec<f32>,
}

/// Coefficients of the loss.
#[derive(Clone, Copy, Debug)]
pub struct LossCoefs {
    pub clip_coef: f64,
    pub clip_vloss: bool,
    pub vf_coef: f64,
    pub ent_coef: f64,
}

/// Means over a minibatch's rows.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Terms {
    /// w · max(−A·r, −A·clip(r, 1±ε)), r = exp(logπ − logπ_old), w the row's weight.
    pub policy_loss: f64,
    /// ½ max((v−R)², (v_clip−R)²) (without `clip_vloss`: ½ (v−R)²).
    pub value_loss: f64,
    /// k3 estimator (Schulman's "approximating KL"): (r − 1) − log r.
    pub approx_kl: f64,
    /// Share of rows with |r − 1| > ε.
    pub clip_fraction: f64,
}

impl Targets {
    pub fn len(&self) -> usize {
        self.old_log_prob.len()
    }

    pub fn is_empty(&self) -> bool {
        self.old_log_prob.is_empty()
    }

    /// The loss terms at new log-probabilities `lp` and values `v`.
    pub fn evaluate(&self, c: LossCoefs, lp: &[f32], v: &[f32]) -> Terms {
        let (policy_loss, approx_kl, clip_fraction) = self.policy_terms(c, lp, None);
        Terms { policy_loss, value_loss: self.value_term(c, v, None), approx_kl, clip_fraction }
    }

    /// Policy loss, approximate KL and clip fraction at `lp`; with `grad`, also writes
    /// ∂policy_loss/∂lp times its scale.
    fn policy_terms(&self, c: LossCoefs, lp: &[f32], grad: Option<(&mut [f32], f32)>) -> (f64, f64, f64) {
        let n = self.len();
        let (lo, hi) = ((1.0 - c.clip_coef) as f32, (1.0 + c.clip_coef) as f32);
        let eps = c.clip_coef as f32;
        let (mut pg, mut kl, mut clipped) = (0.0f64, 0.0f64, 0usize);
        let mut grad = grad;
        let per_row = 1.0 / n as f32;
        for i in 0..n {
            let a = self.advantages[i];
            let log_ratio = lp[i] - self.old_log_prob[i];
            let r = log_ratio.exp();
            let w = self.weights.get(i).copied().unwrap_or(1.0);
            let (unclipped, clip) = (-a * r, -a * r.clamp(lo, hi));
            pg += f64::from(w * unclipped.max(clip));
            kl += f64::from((r - 1.0) - log_ratio);
            clipped += usize::from((r - 1.0).abs() > eps);
            if let Some((g, scale)) = grad.as_mut() {
                // The surrogate's gradient flows through the unclipped branch when it is the
                // larger (inside the clip range both branches are equal and it is that one).
                g[i] = if unclipped >= clip { w * unclipped * per_row * *scale } else { 0.0 };
            }
        }
        let n = n as f64;
        (pg / n, kl / n, clipped as f64 / n)
    }

    /// The value loss at `v`; with `grad`, also writes ∂(vf_coef · value_loss)/∂v times its
    /// scale.
    fn value_term(&self, c: LossCoefs, v: &[f32], grad: Option<(&mut [f32], f32)>) -> f64 {
        let n = self.returns.len();
        let eps = c.clip_coef as f32;
        let mut vl = 0.0f64;
        let mut grad = grad;
        let per_row = 1.0 / n as f32;
        for i in 0..n {
            let (old_v, ret) = (self.old_value[i], self.returns[i]);
            let err = v[i] - ret;
            let (v_term, d_v) = if c.clip_vloss {
                let delta = v[i] - old_v;
                let clip_err = old_v + delta.clamp(-eps, eps) - ret;
                if err * err >= clip_err * clip_err {
                    (err * err, err)
                } else {
                    (clip_err * clip_err, if delta.abs() < eps { clip_err } else { 0.0 })
                }
            } else {
                (err * err, err)
            };
            vl += f64::from(v_term);
            if let Some((g, scale)) = grad.as_mut() {
                g[i] = c.vf_coef as f32 * d_v * per_row * *scale;
            }
        }
        0.5 * vl / n as f64
    }
}

/// Which half of the loss a fused op computes: the policy's surrogate reads only the actor's
/// log-probabilities and the value loss only the critic's values, so the two heads' gradients
/// can be computed apart (by two threads, `shard.rs`) and still sum to the whole loss's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Half {
    Policy,
    Value,
}

/// The diagonal Gaussian's entropy from its log standard deviations: Σ log σ + ½ k (1 + ln 2π).
pub fn gaussian_entropy(log_std: &[f32]) -> f64 {
    let k = log_std.len() as f64;
    log_std.iter().map(|&s| f64::from(s)).sum::<f64>() + 0.5 * k * (1.0 + (2.0 * std::f64::consts::PI).ln())
}

/// `scale · (policy_loss − ent_coef · H)` of new log-probabilities [B] and the actor's log
/// standard deviations [k], as one op: the entropy as tensor expressions was four more nodes
/// forward and backward on the policy half, which bounds what two threads give.
struct PolicyLoss {
    targets: Arc<Targets>,
    coefs: LossCoefs,
    scale: f64,
}

/// `scale · vf_coef · value_loss` of new values [B], as a scalar with its gradient.
struct ValueLoss {
    targets: Arc<Targets>,
    coefs: LossCoefs,
    scale: f64,
}

/// A `[n]` input's values.
fn values<'a>(s: &'a CpuStorage, l: &Layout, n: usize) -> Result<&'a [f32]> {
    if l.dims() != [n] {
        bail!("ppo-loss needs [{n}] inputs, got {:?}", l.shape());
    }
    f32_rows(s, l, "ppo-loss")
}

/// A log-std input's values (any length: one per action dimension).
fn log_stds<'a>(s: &'a CpuStorage, l: &Layout) -> Result<&'a [f32]> {
    if l.dims().len() != 1 {
        bail!("ppo-policy-loss needs a [k] log-std, got {:?}", l.shape());
    }
    f32_rows(s, l, "ppo-policy-loss")
}

impl CustomOp2 for PolicyLoss {
    fn name(&self) -> &'static str {
        "ppo-policy-loss"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let (lp, log_std) = (values(s1, l1, self.targets.len())?, log_stds(s2, l2)?);
        let surrogate = self.targets.policy_terms(self.coefs, lp, None).0;
        let total = self.scale * (surrogate - self.coefs.ent_coef * gaussian_entropy(log_std));
        Ok((CpuStorage::F32(vec![total as f32]), Shape::from(())))
    }

    fn bwd(
        &self,
        lp: &Tensor,
        log_std: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let n = self.targets.len();
        let scale = (self.scale * f64::from(grad.to_scalar::<f32>()?)) as f32;
        let mut g = vec![0.0f32; n];
        self.targets.policy_terms(self.coefs, &lp.to_vec1::<f32>()?, Some((&mut g, scale)));
        // ∂H/∂log σ_j = 1 for every j.
        let g_log_std = (-self.coefs.ent_coef * f64::from(scale)) as f32;
        let dev = lp.device();
        Ok((Some(Tensor::from_vec(g, n, dev)?), Some(Tensor::full(g_log_std, log_std.shape(), dev)?)))
    }
}

impl CustomOp1 for ValueLoss {
    fn name(&self) -> &'static str {
        "ppo-value-loss"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let v = values(s, l, self.targets.returns.len())?;
        let total = self.scale * self.coefs.vf_coef * self.targets.value_term(self.coefs, v, None);
        Ok((CpuStorage::F32(vec![total as f32]), Shape::from(())))
    }

    fn bwd(&self, x: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let n = self.targets.returns.len();
        let scale = (self.scale * f64::from(grad.to_scalar::<f32>()?)) as f32;
        let mut g = vec![0.0f32; n];
        self.targets.value_term(self.coefs, &x.to_vec1::<f32>()?, Some((&mut g, scale)));
        Ok(Some(Tensor::from_vec(g, n, x.device())?))
    }
}

/// One minibatch's loss as a tensor (`total` carries the graph) and its diagnostics.
pub struct LossParts {
    pub total: Tensor,
    pub terms: Terms,
    pub entropy: f64,
}

/// The policy half: total = scale · (policy_loss − ent_coef · H), where `new_log_prob` is [B]
/// and `log_std` the actor's [k]; `terms` are unscaled means (value_loss 0).
pub fn policy_loss(
    new_log_prob: &Tensor,
    log_std: &Tensor,
    targets: Arc<Targets>,
    c: LossCoefs,
    scale: f64,
) -> Result<LossParts> {
    let lp = new_log_prob.to_vec1::<f32>()?;
    if lp.len() != targets.len() {
        bail!("ppo-loss: {} log-probs for {} rows", lp.len(), targets.len());
    }
    let (policy_loss, approx_kl, clip_fraction) = targets.policy_terms(c, &lp, None);
    let terms = Terms { policy_loss, value_loss: 0.0, approx_kl, clip_fraction };
    let entropy = gaussian_entropy(&log_std.to_vec1::<f32>()?);
    let total = new_log_prob.apply_op2(log_std, PolicyLoss { targets, coefs: c, scale })?;
    Ok(LossParts { total, terms, entropy })
}

/// The value half: total = scale · vf_coef · value_loss of new values [B]; `terms` hold only
/// the unscaled value loss.
pub fn value_loss(new_value: &Tensor, targets: Arc<Targets>, c: LossCoefs, scale: f64) -> Result<LossParts> {
    let v = new_value.to_vec1::<f32>()?;
    if v.len() != targets.returns.len() {
        bail!("ppo-loss: {} values for {} rows", v.len(), targets.returns.len());
    }
    let terms = Terms { value_loss: targets.value_term(c, &v, None), ..Terms::default() };
    let total = new_value.apply_op1(ValueLoss { targets, coefs: c, scale })?;
    Ok(LossParts { total, terms, entropy: 0.0 })
}

/// total = scale · (policy_loss + vf_coef · value_loss − ent_coef · H): both halves.
pub fn ppo_loss(
    new_log_prob: &Tensor,
    new_value: &Tensor,
    log_std: &Tensor,
    targets: Arc<Targets>,
    c: LossCoefs,
    scale: f64,
) -> Result<LossParts> {
    let p = policy_loss(new_log_prob, log_std, targets.clone(), c, scale)?;
    let v = value_loss(new_value, targets, c, scale)?;
    Ok(LossParts {
        total: p.total.add(&v.total)?,
        terms: Terms { value_loss: v.terms.value_loss, ..p.terms },
        entropy: p.entropy,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};
    use proptest::prelude::*;

    fn t(v: &[f32]) -> Tensor {
        Tensor::from_slice(v, v.len(), &Device::Cpu).unwrap()
    }

    fn coefs(clip: f64) -> LossCoefs {
        LossCoefs { clip_coef: clip, clip_vloss: true, vf_coef: 0.5, ent_coef: 0.0 }
    }

    fn targets(old_lp: &[f32], adv: &[f32], old_v: &[f32], ret: &[f32]) -> Arc<Targets> {
        Arc::new(Targets {
            old_log_prob: old_lp.to_vec(),
            advantages: adv.to_vec(),
            old_value: old_v.to_vec(),
            returns: ret.to_vec(),
            weights: Vec::new(),
        })
    }

    /// The loss written as candle tensor expressions (what the fused ops replaced).
    fn reference(lp: &Tensor, v: &Tensor, log_std: &Tensor, x: &Targets, c: LossCoefs) -> Tensor {
        let (old_lp, adv, old_v, ret) = (t(&x.old_log_prob), t(&x.advantages), t(&x.old_value), t(&x.returns));
        let ratio = lp.sub(&old_lp).unwrap().exp().unwrap();
        let unclipped = adv.neg().unwrap().mul(&ratio).unwrap();
        let clipped = adv.neg().unwrap().mul(&ratio.clamp(1.0 - c.clip_coef, 1.0 + c.clip_coef).unwrap()).unwrap();
        let pg = unclipped.maximum(&clipped).unwrap().mean_all().unwrap();
        let v_err = v.sub(&ret).unwrap().sqr().unwrap();
        let v_loss = if c.clip_vloss {
            let delta = v.sub(&old_v).unwrap().clamp(-c.clip_coef, c.clip_coef).unwrap();
            let v_clipped_err = old_v.add(&delta).unwrap().sub(&ret).unwrap().sqr().unwrap();
            v_err.maximum(&v_clipped_err).unwrap().mean_all().unwrap().affine(0.5, 0.0).unwrap()
        } else {
            v_err.mean_all().unwrap().affine(0.5, 0.0).unwrap()
        };
        let k = log_std.dim(0).unwrap() as f64;
        let entropy =
            log_std.sum_all().unwrap().affine(1.0, 0.5 * k * (1.0 + (2.0 * std::f64::consts::PI).ln())).unwrap();
        pg.add(&v_loss.affine(c.vf_coef, 0.0).unwrap()).unwrap().sub(&entropy.affine(c.ent_coef, 0.0).unwrap()).unwrap()
    }

    /// A one-dimensional action's log σ of 0 (the tests but one have no entropy bonus).
    fn zero() -> Tensor {
        t(&[0.0])
    }

    fn rows(n: usize) -> impl Strategy<Value = Vec<f32>> {
        prop::collection::vec(-2.0f32..2.0, n)
    }

    proptest! {
        #[test]
        fn ratio_one_clipped_equals_unclipped(adv in prop::collection::vec(-5.0f32..5.0, 1..64), clip in 0.05f64..0.5) {
            let n = adv.len();
            let lp: Vec<f32> = (0..n).map(|i| -(i as f32) * 0.1).collect();
            let zeros = vec![0.0f32; n];
            let p = ppo_loss(&t(&lp), &t(&zeros), &zero(), targets(&lp, &adv, &zeros, &zeros), coefs(clip), 1.0).unwrap();
            let unclipped = -adv.iter().map(|&x| f64::from(x)).sum::<f64>() / n as f64;
            prop_assert!((p.terms.policy_loss - unclipped).abs() < 1e-5);
            prop_assert_eq!(p.terms.clip_fraction, 0.0);
            prop_assert!(p.terms.approx_kl.abs() < 1e-7);
        }

        #[test]
        fn clip_fraction_in_unit_interval(d in prop::collection::vec(-2.0f32..2.0, 1..64), clip in 0.05f64..0.5) {
            let n = d.len();
            let (old, ones) = (vec![0.0f32; n], vec![1.0f32; n]);
            let p = ppo_loss(&t(&d), &t(&old), &zero(), targets(&old, &ones, &old, &old), coefs(clip), 1.0).unwrap();
            prop_assert!((0.0..=1.0).contains(&p.terms.clip_fraction));
            let want = d.iter().filter(|&&x| (f64::from(x).exp() - 1.0).abs() > clip).count() as f64 / n as f64;
            prop_assert!((p.terms.clip_fraction - want).abs() < 1e-6);
            prop_assert!(p.terms.approx_kl >= -1e-6, "k3 estimator is non-negative");
        }

        /// The fused op agrees with the tensor expressions in value and in both gradients.
        #[test]
        fn fused_loss_matches_the_tensor_expressions(
            (lp, old_lp, adv, v, old_v, ret) in (1usize..40).prop_flat_map(|n| (rows(n), rows(n), rows(n), rows(n), rows(n), rows(n))),
            log_std in prop::collection::vec(-2.0f32..1.0, 1..12),
            clip in 0.05f64..0.5,
            clip_vloss: bool,
            scale in 0.1f64..1.0,
            ent_coef in prop::sample::select(vec![0.0f64, 0.01, 0.3]),
        ) {
            let c = LossCoefs { clip_coef: clip, clip_vloss, vf_coef: 0.7, ent_coef };
            let x = targets(&old_lp, &adv, &old_v, &ret);
            let var = |v: &[f32]| Var::new(v, &Device::Cpu).unwrap();
            let (lp_var, v_var, s_var) = (var(&lp), var(&v), var(&log_std));
            let ours = ppo_loss(lp_var.as_tensor(), v_var.as_tensor(), s_var.as_tensor(), x.clone(), c, scale).unwrap();
            prop_assert!((ours.entropy - gaussian_entropy(&log_std)).abs() < 1e-12);
            let ours = ours.total;
            let theirs = reference(lp_var.as_tensor(), v_var.as_tensor(), s_var.as_tensor(), &x, c).affine(scale, 0.0).unwrap();
            let (a, e) = (ours.to_scalar::<f32>().unwrap(), theirs.to_scalar::<f32>().unwrap());
            prop_assert!((a - e).abs() <= 1e-5 * e.abs().max(1.0), "loss {a} vs {e}");
            let (g1, g2) = (ours.backward().unwrap(), theirs.backward().unwrap());
            for var in [&lp_var, &v_var, &s_var] {
                let a: Vec<f32> = g1.get(var.as_tensor()).unwrap().to_vec1().unwrap();
                // candle drops a gradient multiplied by 0 (log σ's without an entropy bonus).
                let e: Vec<f32> = g2.get(var.as_tensor()).map_or(vec![0.0; a.len()], |g| g.to_vec1().unwrap());
                for (a, e) in a.iter().zip(&e) {
                    prop_assert!((a - e).abs() <= 1e-5 * e.abs().max(0.1), "gradient {a} vs {e}");
                }
            }
        }
    }

    #[test]
    fn clipping_caps_the_gain_of_a_large_ratio() {
        // Positive advantage, ratio e^1 ≈ 2.72 > 1.2: the surrogate stops at 1.2·A.
        let p = ppo_loss(&t(&[1.0]), &t(&[0.0]), &zero(), targets(&[0.0], &[2.0], &[0.0], &[0.0]), coefs(0.2), 1.0)
            .unwrap();
        assert!((p.terms.policy_loss + 2.4).abs() < 1e-5, "{}", p.terms.policy_loss);
        assert_eq!(p.terms.clip_fraction, 1.0);
        // Value clipping: new value far from old, the clipped error is the larger one here.
        let p = ppo_loss(&t(&[0.0]), &t(&[3.0]), &zero(), targets(&[0.0], &[2.0], &[0.0], &[3.0]), coefs(0.2), 1.0)
            .unwrap();
        assert!((p.terms.value_loss - 0.5 * 2.8f64.powi(2)).abs() < 1e-4, "{}", p.terms.value_loss);
    }

    #[test]
    fn a_row_weight_scales_its_surrogate_and_gradient_but_not_the_diagnostics() {
        let (lp, adv) = ([0.1f32, -0.05], [1.5f32, -0.5]);
        let zeros = [0.0f32; 2];
        let run = |weights: Vec<f32>| {
            let x = Arc::new(Targets { weights, ..(*targets(&zeros, &adv, &zeros, &zeros)).clone() });
            let var = Var::new(&lp[..], &Device::Cpu).unwrap();
            let p = policy_loss(var.as_tensor(), &zero(), x, coefs(0.2), 1.0).unwrap();
            let g: Vec<f32> = p.total.backward().unwrap().get(var.as_tensor()).unwrap().to_vec1().unwrap();
            (p.terms, g)
        };
        let (plain, g) = run(Vec::new());
        assert_eq!(run(vec![1.0, 1.0]), (plain, g.clone()), "weights of 1 change nothing");
        let (w, gw) = run(vec![2.0, 0.5]);
        assert_eq!(gw, vec![2.0 * g[0], 0.5 * g[1]]);
        assert_eq!((w.approx_kl, w.clip_fraction), (plain.approx_kl, plain.clip_fraction));
        // Both ratios (e^0.1, e^-0.05) are inside the clip range: the surrogate is −A·r a row.
        let row = |i: usize| f64::from(-adv[i] * lp[i].exp());
        assert!((w.policy_loss - (2.0 * row(0) + 0.5 * row(1)) / 2.0).abs() < 1e-6, "{}", w.policy_loss);
    }

    #[test]
    fn mismatched_rows_are_an_error() {
        let e =
            ppo_loss(&t(&[0.0, 1.0]), &t(&[0.0]), &zero(), targets(&[0.0], &[1.0], &[0.0], &[0.0]), coefs(0.2), 1.0);
        assert!(e.is_err());
    }
}
