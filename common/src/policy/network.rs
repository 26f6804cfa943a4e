//! The network in candle, for training (cargo feature `train`, which the learner enables and
//! the actor does not). A test proves it agrees with the actor's forward pass.

use super::{PolicySpec, fast_tanh, layers};
use candle_core::{Result as CandleResult, Tensor};
use candle_nn::{Linear, VarBuilder};

/// [`fast_tanh`] as a candle op with its gradient (1 − tanh²).
struct FastTanh;

impl candle_core::CustomOp1 for FastTanh {
    fn name(&self) -> &'static str {
        "fast-tanh"
    }

    fn cpu_fwd(
        &self,
        storage: &candle_core::CpuStorage,
        layout: &candle_core::Layout,
    ) -> CandleResult<(candle_core::CpuStorage, candle_core::Shape)> {
        let out: Vec<f32> = f32_rows(storage, layout, "fast-tanh")?.iter().map(|&x| fast_tanh(x)).collect();
        Ok((candle_core::CpuStorage::F32(out), layout.shape().clone()))
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> CandleResult<Option<Tensor>> {
        let d = res.sqr()?.affine(-1.0, 1.0)?;
        Ok(Some(grad_res.mul(&d)?))
    }
}

/// `x + b` for `x` [B, n] and `b` [n], row by row. candle's `broadcast_add` is the same sum,
/// but its gradient for `b` is a `sum_keepdim` over the batch, whose CPU kernel walks a strided
/// index per element: a quarter of a PPO update's time at the RAS shape (docs/scaling.md).
/// This op's gradient for `b` is [`ColumnSums`], one contiguous pass.
struct BiasAdd;

fn f32_rows<'a>(
    storage: &'a candle_core::CpuStorage,
    layout: &candle_core::Layout,
    what: &str,
) -> CandleResult<&'a [f32]> {
    let candle_core::CpuStorage::F32(data) = storage else {
        candle_core::bail!("{what} supports f32 only");
    };
    let Some((start, end)) = layout.contiguous_offsets() else {
        candle_core::bail!("{what} needs a contiguous input");
    };
    Ok(&data[start..end])
}

impl candle_core::CustomOp2 for BiasAdd {
    fn name(&self) -> &'static str {
        "bias-add"
    }

    fn cpu_fwd(
        &self,
        s1: &candle_core::CpuStorage,
        l1: &candle_core::Layout,
        s2: &candle_core::CpuStorage,
        l2: &candle_core::Layout,
    ) -> CandleResult<(candle_core::CpuStorage, candle_core::Shape)> {
        let (x, b) = (f32_rows(s1, l1, "bias-add")?, f32_rows(s2, l2, "bias-add")?);
        let n = b.len();
        if l1.shape().dims().last() != Some(&n) {
            candle_core::bail!("bias-add: input {:?} and bias {:?} disagree", l1.shape(), l2.shape());
        }
        let mut out = x.to_vec();
        for row in out.chunks_exact_mut(n) {
            for (o, b) in row.iter_mut().zip(b) {
                *o += b;
            }
        }
        Ok((candle_core::CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        _x: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> CandleResult<(Option<Tensor>, Option<Tensor>)> {
        let g = grad_res.contiguous()?;
        let gb = g.apply_op1_no_bwd(&ColumnSums)?;
        Ok((Some(g), Some(gb)))
    }
}

/// Column sums of a [B, n] matrix, in row order (the bias gradient of [`BiasAdd`]).
struct ColumnSums;

impl candle_core::CustomOp1 for ColumnSums {
    fn name(&self) -> &'static str {
        "column-sums"
    }

    fn cpu_fwd(
        &self,
        storage: &candle_core::CpuStorage,
        layout: &candle_core::Layout,
    ) -> CandleResult<(candle_core::CpuStorage, candle_core::Shape)> {
        let g = f32_rows(storage, layout, "column-sums")?;
        let &[_, n] = layout.shape().dims() else {
            candle_core::bail!("column-sums needs a matrix, got {:?}", layout.shape());
        };
        let mut out = vec![0.0f32; n];
        for row in g.chunks_exact(n) {
            for (o, v) in out.iter_mut().zip(row) {
                *o += v;
            }
        }
        Ok((candle_core::CpuStorage::F32(out), candle_core::Shape::from(n)))
    }
}

/// `x Wᵀ + b`, as candle's `Linear` computes it but with [`BiasAdd`] for the bias.
fn dense(l: &Linear, x: &Tensor) -> CandleResult<Tensor> {
    let y = x.matmul(&l.weight().t()?)?;
    match l.bias() {
        Some(b) => y.apply_op2(b, BiasAdd),
        None => Ok(y),
    }
}

fn tanh_layer(l: &Linear, x: &Tensor) -> CandleResult<Tensor> {
    dense(l, x)?.contiguous()?.apply_op1(FastTanh)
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
        let h = tanh_layer(&self.pi[0], obs)?;
        let h = tanh_layer(&self.pi[1], &h)?;
        dense(&self.pi[2], &h)
    }

    /// Values [B] of normalised observations [B, obs_dim].
    pub fn value(&self, obs: &Tensor) -> CandleResult<Tensor> {
        let h = tanh_layer(&self.vf[0], obs)?;
        let h = tanh_layer(&self.vf[1], &h)?;
        dense(&self.vf[2], &h)?.squeeze(1)
    }

    /// Log-probabilities [B] of `actions` [B, act_dim] under N(mean, exp(log_std)²).
    pub fn log_prob(&self, mean: &Tensor, actions: &Tensor) -> CandleResult<Tensor> {
        let act_dim = actions.dim(1)? as f64;
        let std = self.log_std.exp()?;
        let z = actions.sub(mean)?.broadcast_div(&std)?;
        let quad = z.sqr()?.sum(1)?.affine(-0.5, 0.0)?;
        let norm = self.log_std.sum_all()?.affine(-1.0, -0.5 * act_dim * (2.0 * std::f64::consts::PI).ln())?;
        quad.broadcast_add(&norm)
    }

    /// Entropy of the diagonal Gaussian (a scalar: it does not depend on the state).
    pub fn entropy(&self) -> CandleResult<Tensor> {
        let act_dim = self.log_std.dim(0)? as f64;
        self.log_std.sum_all()?.affine(1.0, 0.5 * act_dim * (1.0 + (2.0 * std::f64::consts::PI).ln()))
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

    #[test]
    fn fast_tanh_gradient_is_one_minus_square() {
        let x = candle_core::Var::new(&[-1.5f32, 0.0, 0.7], &Device::Cpu).unwrap();
        let y = x.as_tensor().apply_op1(FastTanh).unwrap();
        let g = y.sum_all().unwrap().backward().unwrap();
        let gx: Vec<f32> = g.get(x.as_tensor()).unwrap().to_vec1().unwrap();
        for (gx, x) in gx.iter().zip([-1.5f32, 0.0, 0.7]) {
            assert!((gx - (1.0 - x.tanh().powi(2))).abs() < 1e-5);
        }
    }

    #[test]
    fn bias_add_matches_broadcast_add_in_value_and_gradients() {
        let dev = Device::Cpu;
        let x = candle_core::Var::from_tensor(
            &Tensor::from_vec((0..5 * 3).map(|i| (i as f32 * 0.7).sin()).collect(), (5, 3), &dev).unwrap(),
        )
        .unwrap();
        let w = candle_core::Var::from_tensor(
            &Tensor::from_vec((0..4 * 3).map(|i| (i as f32 * 0.3).cos()).collect(), (4, 3), &dev).unwrap(),
        )
        .unwrap();
        let b = candle_core::Var::from_tensor(&Tensor::new(&[0.1f32, -0.2, 0.3, 0.5], &dev).unwrap()).unwrap();
        let lin = Linear::new(w.as_tensor().clone(), Some(b.as_tensor().clone()));
        // Weight the outputs so each gradient entry differs.
        let k = Tensor::from_vec((0..20).map(|i| 1.0 + i as f32 * 0.1).collect(), (5, 4), &dev).unwrap();
        let ours = dense(&lin, x.as_tensor()).unwrap();
        let theirs = x.as_tensor().matmul(&w.as_tensor().t().unwrap()).unwrap().broadcast_add(b.as_tensor()).unwrap();
        let flat = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(flat(&ours), flat(&theirs));
        let g1 = ours.mul(&k).unwrap().sum_all().unwrap().backward().unwrap();
        let g2 = theirs.mul(&k).unwrap().sum_all().unwrap().backward().unwrap();
        for v in [&x, &w, &b] {
            let (a, e) = (flat(g1.get(v.as_tensor()).unwrap()), flat(g2.get(v.as_tensor()).unwrap()));
            for (a, e) in a.iter().zip(&e) {
                assert!((a - e).abs() <= 1e-5 * e.abs().max(1.0), "{a} vs {e}");
            }
        }
    }
}
