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

use crate::tensors::{TensorBag, TensorError};
use candle_core::{Module, Result as CandleResult, Tensor};
use candle_nn::{Linear, VarBuilder};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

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

/// Running mean and variance of raw observations (parallel-update formula, as Baselines'
/// `RunningMeanStd`), and the clipped normalisation both sides apply.
#[derive(Clone, Debug, PartialEq)]
pub struct ObsNormalizer {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    pub count: f64,
    pub clip: f64,
}

impl ObsNormalizer {
    /// Baselines starts with count = 1e-4 so the first update dominates the prior.
    pub fn new(obs_dim: usize, clip: f64) -> Self {
        ObsNormalizer { mean: vec![0.0; obs_dim], var: vec![1.0; obs_dim], count: 1e-4, clip }
    }

    /// Folds a batch of raw observations (rows of `obs_dim`) into the statistics.
    pub fn update(&mut self, rows: &[f32]) {
        let d = self.mean.len();
        let n = (rows.len() / d) as f64;
        if n == 0.0 {
            return;
        }
        for k in 0..d {
            let col = rows.iter().skip(k).step_by(d).map(|&v| f64::from(v));
            let batch_mean = col.clone().sum::<f64>() / n;
            let batch_var = col.map(|v| (v - batch_mean).powi(2)).sum::<f64>() / n;
            let delta = batch_mean - self.mean[k];
            let total = self.count + n;
            let m2 = self.var[k] * self.count + batch_var * n + delta * delta * self.count * n / total;
            self.mean[k] += delta * n / total;
            self.var[k] = m2 / total;
        }
        self.count += n;
    }

    /// Writes `clip((raw − mean) / sqrt(var + 1e-8), ±clip)` into `out`.
    pub fn normalize(&self, raw: &[f32], out: &mut [f32]) {
        let d = self.mean.len();
        for (i, (r, o)) in raw.iter().zip(out.iter_mut()).enumerate() {
            let k = i % d;
            let z = (f64::from(*r) - self.mean[k]) / (self.var[k] + 1e-8).sqrt();
            *o = z.clamp(-self.clip, self.clip) as f32;
        }
    }

    pub fn write_to(&self, bag: &mut TensorBag) {
        let d = self.mean.len();
        bag.insert_f64("obs_rms.mean", vec![d], self.mean.clone());
        bag.insert_f64("obs_rms.var", vec![d], self.var.clone());
        bag.insert_f64("obs_rms.count", vec![1], vec![self.count]);
        bag.insert_f64("obs_rms.clip", vec![1], vec![self.clip]);
    }

    pub fn read_from(bag: &TensorBag, obs_dim: usize) -> Result<Self, TensorError> {
        Ok(ObsNormalizer {
            mean: bag.f64("obs_rms.mean", &[obs_dim])?.to_vec(),
            var: bag.f64("obs_rms.var", &[obs_dim])?.to_vec(),
            count: bag.f64("obs_rms.count", &[1])?[0],
            clip: bag.f64("obs_rms.clip", &[1])?[0],
        })
    }
}

/// Plain f32 parameters of the network, by stable name. The format on the wire and on disk.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyParams {
    pub spec: PolicySpec,
    pub tensors: TensorBag,
}

impl PolicyParams {
    /// Orthogonal weights with Baselines' gains, zero biases, constant log-std; seeded.
    pub fn init(spec: PolicySpec, log_std_init: f32, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut tensors = TensorBag::default();
        for (name, fan_in, fan_out, gain) in layers(spec) {
            let w = orthogonal(fan_out, fan_in, gain, &mut rng);
            tensors.insert_f32(format!("{name}.weight"), vec![fan_out, fan_in], w);
            tensors.insert_f32(format!("{name}.bias"), vec![fan_out], vec![0.0; fan_out]);
        }
        tensors.insert_f32(LOG_STD, vec![spec.act_dim], vec![log_std_init; spec.act_dim]);
        PolicyParams { spec, tensors }
    }

    /// Every tensor name with its shape, in a fixed order.
    pub fn shapes(spec: PolicySpec) -> Vec<(String, Vec<usize>)> {
        let mut v = Vec::new();
        for (name, fan_in, fan_out, _) in layers(spec) {
            v.push((format!("{name}.weight"), vec![fan_out, fan_in]));
            v.push((format!("{name}.bias"), vec![fan_out]));
        }
        v.push((LOG_STD.to_string(), vec![spec.act_dim]));
        v
    }

    /// Reads the parameters from a bag, inferring and checking every shape.
    pub fn from_bag(bag: &TensorBag) -> Result<Self, TensorError> {
        let w0 = bag.shape("pi.fc0.weight")?;
        let (hidden, obs_dim) = (w0[0], *w0.get(1).ok_or_else(|| TensorError::Missing("pi.fc0.weight dim 1".into()))?);
        let act_dim = bag.shape(LOG_STD)?[0];
        let spec = PolicySpec { obs_dim, act_dim, hidden };
        let mut tensors = TensorBag::default();
        for (name, shape) in Self::shapes(spec) {
            let data = bag.f32(&name, &shape)?.to_vec();
            tensors.insert_f32(name, shape, data);
        }
        Ok(PolicyParams { spec, tensors })
    }

    pub fn get(&self, name: &str) -> &[f32] {
        match &self.tensors.0[name].data {
            crate::tensors::Data::F32(v) => v,
            crate::tensors::Data::F64(_) => unreachable!("policy params are built f32-only"),
        }
    }
}

/// Weights plus normalisation: what a `WeightsUpdate` carries.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicySnapshot {
    pub params: PolicyParams,
    pub obs_norm: ObsNormalizer,
}

impl PolicySnapshot {
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut bag = self.params.tensors.clone();
        self.obs_norm.write_to(&mut bag);
        bag.to_bytes()
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Self, TensorError> {
        let bag = TensorBag::from_bytes(bytes)?;
        let params = PolicyParams::from_bag(&bag)?;
        let obs_norm = ObsNormalizer::read_from(&bag, params.spec.obs_dim)?;
        Ok(PolicySnapshot { params, obs_norm })
    }
}

/// A `rows × cols` matrix (row-major) with orthonormal rows or columns, times `gain`, as
/// PyTorch's `orthogonal_` / Baselines' `ortho_init`: QR of a Gaussian matrix, sign-corrected.
fn orthogonal(rows: usize, cols: usize, gain: f64, rng: &mut ChaCha8Rng) -> Vec<f32> {
    // Work on the tall orientation (n ≥ m), orthonormalise its m columns by Gram–Schmidt.
    let (n, m, transpose) = if rows >= cols { (rows, cols, false) } else { (cols, rows, true) };
    let mut a: Vec<Vec<f64>> = (0..m).map(|_| (0..n).map(|_| StandardNormal.sample(rng)).collect()).collect();
    for j in 0..m {
        let (done, rest) = a.split_at_mut(j);
        let aj = &mut rest[0];
        for ak in done.iter() {
            let dot: f64 = aj.iter().zip(ak).map(|(x, y)| x * y).sum();
            for (x, y) in aj.iter_mut().zip(ak) {
                *x -= dot * y;
            }
        }
        let norm = aj.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12);
        for v in aj.iter_mut() {
            *v /= norm;
        }
    }
    let mut out = vec![0.0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            let v = if transpose { a[r][c] } else { a[c][r] };
            out[r * cols + c] = (gain * v) as f32;
        }
    }
    out
}

/// tanh as a rational function, x·P(x²)/Q(x²) with x clamped to ±7.905, whose coefficients are
/// the minimax fit Eigen uses for float tanh (max error a few ulp). libm's `tanhf` was half of a
/// PPO update's time and most of an actor's inference; this vectorises and is 5–10× faster.
/// Both the candle network and the hand-written forward pass use it, so they stay identical.
#[inline]
pub fn fast_tanh(x: f32) -> f32 {
    const CLAMP: f32 = 7.905_311;
    let x = x.clamp(-CLAMP, CLAMP);
    if x.abs() < 0.0004 {
        return x;
    }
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
    x * p / q
}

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
        let candle_core::CpuStorage::F32(data) = storage else {
            candle_core::bail!("fast-tanh supports f32 only");
        };
        let Some((start, end)) = layout.contiguous_offsets() else {
            candle_core::bail!("fast-tanh needs a contiguous input");
        };
        let out: Vec<f32> = data[start..end].iter().map(|&x| fast_tanh(x)).collect();
        Ok((candle_core::CpuStorage::F32(out), layout.shape().clone()))
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> CandleResult<Option<Tensor>> {
        let d = res.sqr()?.affine(-1.0, 1.0)?;
        Ok(Some(grad_res.mul(&d)?))
    }
}

fn tanh_layer(l: &Linear, x: &Tensor) -> CandleResult<Tensor> {
    l.forward(x)?.contiguous()?.apply_op1(FastTanh)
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
        self.pi[2].forward(&h)
    }

    /// Values [B] of normalised observations [B, obs_dim].
    pub fn value(&self, obs: &Tensor) -> CandleResult<Tensor> {
        let h = tanh_layer(&self.vf[0], obs)?;
        let h = tanh_layer(&self.vf[1], &h)?;
        self.vf[2].forward(&h)?.squeeze(1)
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

/// Log-density of `a` under N(mean, exp(log_std)²), summed over dimensions (f32, actor side).
pub fn gaussian_log_prob(a: &[f32], mean: &[f32], log_std: &[f32]) -> f32 {
    let mut lp = -0.5 * a.len() as f32 * (2.0 * std::f32::consts::PI).ln();
    for ((a, m), s) in a.iter().zip(mean).zip(log_std) {
        let z = (a - m) / s.exp();
        lp -= 0.5 * z * z + s;
    }
    lp
}

/// One dense layer's weights, row-major [fan_out, fan_in].
struct Dense {
    w: Vec<f32>,
    b: Vec<f32>,
    fan_in: usize,
}

impl Dense {
    fn from(params: &PolicyParams, name: &str, fan_in: usize) -> Self {
        Dense {
            w: params.get(&format!("{name}.weight")).to_vec(),
            b: params.get(&format!("{name}.bias")).to_vec(),
            fan_in,
        }
    }

    /// `out[r, j] = act(b[j] + Σ_i w[j, i] x[r, i])` for row-major x [rows, fan_in].
    fn apply(&self, x: &[f32], out: &mut [f32], tanh: bool) {
        let fan_out = self.b.len();
        for (xr, or) in x.chunks_exact(self.fan_in).zip(out.chunks_exact_mut(fan_out)) {
            for ((o, wr), b) in or.iter_mut().zip(self.w.chunks_exact(self.fan_in)).zip(&self.b) {
                let acc = b + dot(xr, wr);
                *o = if tanh { fast_tanh(acc) } else { acc };
            }
        }
    }
}

/// Dot product with 8 independent partial sums, so the compiler can vectorise it.
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// The hand-written f32 forward pass the actor runs; same weights, same maths as
/// [`ActorCritic`]. Weights are unpacked once per version and scratch buffers live in the
/// struct, so inference never allocates after the first call.
pub struct InferencePolicy {
    pub snapshot: PolicySnapshot,
    pi: [Dense; 3],
    vf: [Dense; 3],
    log_std: Vec<f32>,
    scratch_a: Vec<f32>,
    scratch_b: Vec<f32>,
    norm: Vec<f32>,
}

impl InferencePolicy {
    pub fn new(snapshot: PolicySnapshot) -> Self {
        let p = &snapshot.params;
        let s = p.spec;
        let head = |h: &str| {
            [
                Dense::from(p, &format!("{h}.fc0"), s.obs_dim),
                Dense::from(p, &format!("{h}.fc1"), s.hidden),
                Dense::from(p, &format!("{h}.out"), s.hidden),
            ]
        };
        let (pi, vf) = (head("pi"), head("vf"));
        let log_std = p.get(LOG_STD).to_vec();
        InferencePolicy { snapshot, pi, vf, log_std, scratch_a: Vec::new(), scratch_b: Vec::new(), norm: Vec::new() }
    }

    pub fn spec(&self) -> PolicySpec {
        self.snapshot.params.spec
    }

    pub fn log_std(&self) -> &[f32] {
        &self.log_std
    }

    /// For a batch of raw observations (rows of obs_dim), writes action means (rows of act_dim)
    /// and values (one per row).
    pub fn forward(&mut self, raw_obs: &[f32], means: &mut [f32], values: &mut [f32]) {
        let s = self.spec();
        let b = raw_obs.len() / s.obs_dim;
        self.norm.resize(raw_obs.len(), 0.0);
        self.snapshot.obs_norm.normalize(raw_obs, &mut self.norm);
        self.scratch_a.resize(b * s.hidden, 0.0);
        self.scratch_b.resize(b * s.hidden, 0.0);
        for (layers, out, width) in [(&self.pi, &mut *means, s.act_dim), (&self.vf, &mut *values, 1)] {
            layers[0].apply(&self.norm, &mut self.scratch_a, true);
            layers[1].apply(&self.scratch_a, &mut self.scratch_b, true);
            layers[2].apply(&self.scratch_b, &mut out[..b * width], false);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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
    fn orthogonal_init_is_orthonormal_and_seeded() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (rows, cols) = (8, 39);
        let w = orthogonal(rows, cols, 1.0, &mut rng);
        for a in 0..rows {
            for b in 0..rows {
                let dot: f32 = (0..cols).map(|c| w[a * cols + c] * w[b * cols + c]).sum();
                let want = if a == b { 1.0 } else { 0.0 };
                assert!((dot - want).abs() < 1e-5);
            }
        }
        let p = PolicySpec { obs_dim: 4, act_dim: 1, hidden: 8 };
        assert_eq!(PolicyParams::init(p, 0.0, 9), PolicyParams::init(p, 0.0, 9));
        assert_ne!(PolicyParams::init(p, 0.0, 9), PolicyParams::init(p, 0.0, 10));
    }

    #[test]
    fn obs_normalizer_matches_batch_statistics() {
        let mut n = ObsNormalizer::new(2, 10.0);
        let a: Vec<f32> = vec![1.0, 10.0, 3.0, 20.0];
        let b: Vec<f32> = vec![5.0, 30.0];
        n.update(&a);
        n.update(&b);
        // Oracle: plain mean/variance of all three rows (the 1e-4 prior is negligible).
        assert!((n.mean[0] - 3.0).abs() < 1e-3 && (n.mean[1] - 20.0).abs() < 1e-3);
        assert!((n.var[0] - 8.0 / 3.0).abs() < 1e-3 && (n.var[1] - 200.0 / 3.0).abs() < 5e-2);
        let mut out = [0.0; 2];
        n.normalize(&[1e9, 20.0], &mut out);
        assert_eq!(out[0], 10.0);
        assert!(out[1].abs() < 1e-3);
    }

    #[test]
    fn snapshot_bytes_round_trip() {
        let spec = PolicySpec { obs_dim: 4, act_dim: 1, hidden: 8 };
        let s = PolicySnapshot { params: PolicyParams::init(spec, 0.0, 1), obs_norm: ObsNormalizer::new(4, 10.0) };
        assert_eq!(PolicySnapshot::from_bytes(&s.to_bytes()).unwrap(), s);
    }
}
