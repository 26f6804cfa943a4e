//! The network in candle, for training (cargo feature `train`, which the learner enables and
//! the actor does not). A test proves it agrees with the actor's forward pass.

use super::fused::{Dense, GaussianLogProb};
use super::{PolicySpec, layers};
use candle_core::{Result as CandleResult, Tensor};
use candle_nn::{Linear, VarBuilder};

/// One layer: `x Wᵀ + b`, through tanh for hidden layers, as one fused op. `input_grad` is false
/// for the first layer, whose input (observations) is data.
fn layer(l: &Linear, x: &Tensor, tanh: bool, input_grad: bool) -> CandleResult<Tensor> {
    let Some(b) = l.bias() else { candle_core::bail!("every layer has a bias") };
    x.apply_op3(l.weight(), b, Dense { tanh, input_grad })
}

/// Actor or critic: two tanh layers and a linear head.
fn mlp(l: &[Linear; 3], obs: &Tensor) -> CandleResult<Tensor> {
    let h = layer(&l[0], obs, true, false)?;
    let h = layer(&l[1], &h, true, true)?;
    layer(&l[2], &h, false, true)
}

/// The network in candle, for training. Built from a `VarBuilder` whose variables carry the
/// stable names above.
pub struct ActorCritic {
    pi: [Linear; 3],
    vf: [Linear; 3],
    pub log_std: Tensor,
}

impl ActorCritic {
    pub fn new(spec: PolicySpec, vb: VarBuilder) -> CandleResult<Self> {
        let l = layers(spec);
        let lin = |i: usize| -> CandleResult<Linear> {
            let (name, fan_in, fan_out, _) = l[i];
            let (head, tail) = name.split_once('.').expect("layer names are head.tail");
            let vb = vb.pp(head).pp(tail);
            Ok(Linear::new(vb.get((fan_out, fan_in), "weight")?, Some(vb.get(fan_out, "bias")?)))
        };
        Ok(ActorCritic {
            pi: [lin(0)?, lin(1)?, lin(2)?],
            vf: [lin(3)?, lin(4)?, lin(5)?],
            log_std: vb.pp("pi").get(spec.act_dim, "log_std")?,
        })
    }

    /// Action means [B, act_dim] of normalised observations [B, obs_dim].
    pub fn mean(&self, obs: &Tensor) -> CandleResult<Tensor> {
        mlp(&self.pi, obs)
    }

    /// Values [B] of normalised observations [B, obs_dim].
    pub fn value(&self, obs: &Tensor) -> CandleResult<Tensor> {
        mlp(&self.vf, obs)?.squeeze(1)
    }

    /// Log-probabilities [B] of `actions` [B, act_dim] under N(mean, exp(log_std)²).
    pub fn log_prob(&self, mean: &Tensor, actions: &Tensor) -> CandleResult<Tensor> {
        mean.apply_op3(actions, &self.log_std, GaussianLogProb)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::{InferencePolicy, ObsNormalizer, PolicyParams, PolicySnapshot, gaussian_log_prob};
    use candle_core::{DType, Device};

    fn candle_net(params: &PolicyParams) -> ActorCritic {
        let mut map = std::collections::HashMap::new();
        for (name, shape) in PolicyParams::shapes(params.spec) {
            let t = Tensor::from_slice(params.get(&name), shape.as_slice(), &Device::Cpu).unwrap();
            map.insert(name, t);
        }
        let vb = VarBuilder::from_tensors(map, DType::F32, &Device::Cpu);
        ActorCritic::new(params.spec, vb).unwrap()
    }

    #[test]
    fn hand_forward_matches_candle() {
        for hidden in [8, 64] {
            let spec = PolicySpec { obs_dim: 39, act_dim: 10, hidden };
            let mut params = PolicyParams::init(spec, -0.5, 3);
            // Make the output heads non-trivial so the comparison is not of near-zeros.
            let out = params.tensors.0.get_mut("pi.out.weight").unwrap();
            if let crate::tensors::Data::F32(v) = &mut out.data {
                v.iter_mut().enumerate().for_each(|(i, x)| *x += (i as f32 * 0.37).sin() * 0.3);
            }
            let mut norm = ObsNormalizer::new(39, 10.0);
            let raw: Vec<f32> = (0..5 * 39).map(|i| ((i * 7919) % 113) as f32 / 17.0 - 3.0).collect();
            norm.update(&raw);
            let mut inf = InferencePolicy::new(PolicySnapshot { params: params.clone(), obs_norm: norm.clone() });
            let (mut m, mut v) = (vec![0.0; 5 * 10], vec![0.0; 5]);
            inf.forward(&raw, &mut m, &mut v);

            let net = candle_net(&params);
            let mut normed = vec![0.0; raw.len()];
            norm.normalize(&raw, &mut normed);
            let x = Tensor::from_slice(&normed, (5, 39), &Device::Cpu).unwrap();
            let cm: Vec<f32> = net.mean(&x).unwrap().flatten_all().unwrap().to_vec1().unwrap();
            let cv: Vec<f32> = net.value(&x).unwrap().to_vec1().unwrap();
            for (a, b) in m.iter().zip(&cm).chain(v.iter().zip(&cv)) {
                assert!((a - b).abs() < 1e-5, "hand {a} vs candle {b} (hidden {hidden})");
            }
            // Log-probs agree too.
            let acts: Vec<f32> = (0..50).map(|i| (i as f32 * 0.11).cos()).collect();
            let ta = Tensor::from_slice(&acts, (5, 10), &Device::Cpu).unwrap();
            let tm = Tensor::from_slice(&cm, (5, 10), &Device::Cpu).unwrap();
            let clp: Vec<f32> = net.log_prob(&tm, &ta).unwrap().to_vec1().unwrap();
            for r in 0..5 {
                let lp = gaussian_log_prob(&acts[r * 10..][..10], &cm[r * 10..][..10], inf.log_std());
                assert!((lp - clp[r]).abs() < 1e-4, "{lp} vs {}", clp[r]);
            }
        }
    }

    fn var(rows: usize, cols: usize, k: f32) -> candle_core::Var {
        let v: Vec<f32> = (0..rows * cols).map(|i| (i as f32 * k).sin()).collect();
        candle_core::Var::from_tensor(&Tensor::from_vec(v, (rows, cols), &Device::Cpu).unwrap()).unwrap()
    }

    fn flat(t: &Tensor) -> Vec<f32> {
        t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
    }

    fn assert_close(what: &str, a: &[f32], e: &[f32]) {
        assert_eq!(a.len(), e.len(), "{what}");
        for (a, e) in a.iter().zip(e) {
            assert!((a - e).abs() <= 2e-5 * e.abs().max(1.0), "{what}: {a} vs {e}");
        }
    }

    /// Output weights that make every gradient entry different.
    fn weighting(rows: usize, cols: usize) -> Tensor {
        Tensor::from_vec((0..rows * cols).map(|i| 1.0 + i as f32 * 0.1).collect(), (rows, cols), &Device::Cpu).unwrap()
    }

    #[test]
    fn fused_dense_matches_candle_ops_in_value_and_gradients() {
        for (tanh, input_grad) in [(true, true), (true, false), (false, true)] {
            let (x, w) = (var(5, 3, 0.7), var(4, 3, 0.3));
            let b =
                candle_core::Var::from_tensor(&Tensor::new(&[0.1f32, -0.2, 0.3, 0.5], &Device::Cpu).unwrap()).unwrap();
            let lin = Linear::new(w.as_tensor().clone(), Some(b.as_tensor().clone()));
            let ours = layer(&lin, x.as_tensor(), tanh, input_grad).unwrap();
            let pre = x.as_tensor().matmul(&w.as_tensor().t().unwrap()).unwrap().broadcast_add(b.as_tensor()).unwrap();
            let theirs = if tanh { pre.tanh().unwrap() } else { pre };
            assert_close("value", &flat(&ours), &flat(&theirs));
            let k = weighting(5, 4);
            let g1 = ours.mul(&k).unwrap().sum_all().unwrap().backward().unwrap();
            let g2 = theirs.mul(&k).unwrap().sum_all().unwrap().backward().unwrap();
            for (name, v) in [("w", &w), ("b", &b)] {
                assert_close(name, &flat(g1.get(v.as_tensor()).unwrap()), &flat(g2.get(v.as_tensor()).unwrap()));
            }
            match g1.get(x.as_tensor()) {
                Some(g) => {
                    assert!(input_grad, "the input got a gradient it should not have");
                    assert_close("x", &flat(g), &flat(g2.get(x.as_tensor()).unwrap()));
                }
                None => assert!(!input_grad, "the input lost its gradient"),
            }
        }
    }

    #[test]
    fn fused_log_prob_matches_candle_ops_in_value_and_gradients() {
        let dev = Device::Cpu;
        let (mean, log_std) = (var(6, 4, 0.37), var(1, 4, 1.3));
        let log_std_1d = log_std.as_tensor().squeeze(0).unwrap();
        let acts = Tensor::from_vec((0..24).map(|i| (i as f32 * 0.11).cos()).collect(), (6, 4), &dev).unwrap();
        let ours = mean.as_tensor().apply_op3(&acts, &log_std_1d, GaussianLogProb).unwrap();
        let std = log_std_1d.exp().unwrap();
        let z = acts.sub(mean.as_tensor()).unwrap().broadcast_div(&std).unwrap();
        let quad = z.sqr().unwrap().sum(1).unwrap().affine(-0.5, 0.0).unwrap();
        let norm = log_std_1d.sum_all().unwrap().affine(-1.0, -2.0 * (2.0 * std::f64::consts::PI).ln()).unwrap();
        let theirs = quad.broadcast_add(&norm).unwrap();
        assert_close("value", &flat(&ours), &flat(&theirs));
        let k = Tensor::from_vec((0..6).map(|i| 1.0 - i as f32 * 0.3).collect(), 6, &dev).unwrap();
        let g1 = ours.mul(&k).unwrap().sum_all().unwrap().backward().unwrap();
        let g2 = theirs.mul(&k).unwrap().sum_all().unwrap().backward().unwrap();
        for (name, v) in [("mean", &mean), ("log_std", &log_std)] {
            assert_close(name, &flat(g1.get(v.as_tensor()).unwrap()), &flat(g2.get(v.as_tensor()).unwrap()));
        }
    }
}
