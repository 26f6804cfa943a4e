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
        ObsNormalizer {
            mean: vec![0.0; obs_dim],
            var: vec![1.0; obs_dim],
            count: 1e-4,
            clip,
        }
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
            let m2 =
                self.var[k] * self.count + batch_var * n + delta * delta * self.count * n / total;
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
        tensors.insert_f32(
            LOG_STD,
            vec![spec.act_dim],
            vec![log_std_init; spec.act_dim],
        );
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
        let (hidden, obs_dim) = (
            w0[0],
            *w0.get(1)
                .ok_or_else(|| TensorError::Missing("pi.fc0.weight dim 1".into()))?,
        );
        let act_dim = bag.shape(LOG_STD)?[0];
        let spec = PolicySpec {
            obs_dim,
            act_dim,
            hidden,
        };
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
    let (n, m, transpose) = if rows >= cols {
        (rows, cols, false)
    } else {
        (cols, rows, true)
    };
    let mut a: Vec<Vec<f64>> = (0..m)
        .map(|_| (0..n).map(|_| StandardNormal.sample(rng)).collect())
        .collect();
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
            Ok(Linear::new(
                vb.get((fan_out, fan_in), "weight")?,
                Some(vb.get(fan_out, "bias")?),
            ))
        };
        Ok(ActorCritic {
            pi: [lin(0)?, lin(1)?, lin(2)?],
            vf: [lin(3)?, lin(4)?, lin(5)?],
            log_std: vb.pp("pi").get(spec.act_dim, "log_std")?,
        })
    }

    /// Action means [B, act_dim] of normalised observations [B, obs_dim].
    pub fn mean(&self, obs: &Tensor) -> CandleResult<Tensor> {
        let h = self.pi[0].forward(obs)?.tanh()?;
        let h = self.pi[1].forward(&h)?.tanh()?;
        self.pi[2].forward(&h)
    }

    /// Values [B] of normalised observations [B, obs_dim].
    pub fn value(&self, obs: &Tensor) -> CandleResult<Tensor> {
        let h = self.vf[0].forward(obs)?.tanh()?;
        let h = self.vf[1].forward(&h)?.tanh()?;
        self.vf[2].forward(&h)?.squeeze(1)
    }

    /// Log-probabilities [B] of `actions` [B, act_dim] under N(mean, exp(log_std)²).
    pub fn log_prob(&self, mean: &Tensor, actions: &Tensor) -> CandleResult<Tensor> {
        let act_dim = actions.dim(1)? as f64;
        let std = self.log_std.exp()?;
        let z = actions.sub(mean)?.broadcast_div(&std)?;
        let quad = z.sqr()?.sum(1)?.affine(-0.5, 0.0)?;
        let norm = self
            .log_std
            .sum_all()?
            .affine(-1.0, -0.5 * act_dim * (2.0 * std::f64::consts::PI).ln())?;
        quad.broadcast_add(&norm)
    }

    /// Entropy of the diagonal Gaussian (a scalar: it does not depend on the state).
    pub fn entropy(&self) -> CandleResult<Tensor> {
        let act_dim = self.log_std.dim(0)? as f64;
        self.log_std.sum_all()?.affine(
            1.0,
            0.5 * act_dim * (1.0 + (2.0 * std::f64::consts::PI).ln()),
        )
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

/// The hand-written f32 forward pass the actor runs; same weights, same maths as
/// [`ActorCritic`]. Scratch buffers live in the struct so inference never allocates.
pub struct InferencePolicy {
    pub snapshot: PolicySnapshot,
    scratch_a: Vec<f32>,
    scratch_b: Vec<f32>,
    norm: Vec<f32>,
}

impl InferencePolicy {
    pub fn new(snapshot: PolicySnapshot) -> Self {
        InferencePolicy {
            snapshot,
            scratch_a: Vec::new(),
            scratch_b: Vec::new(),
            norm: Vec::new(),
        }
    }

    pub fn spec(&self) -> PolicySpec {
        self.snapshot.params.spec
    }

    pub fn log_std(&self) -> &[f32] {
        self.snapshot.params.get(LOG_STD)
    }

    /// For a batch of raw observations (rows of obs_dim), writes action means (rows of act_dim)
    /// and values (one per row).
    pub fn forward(&mut self, raw_obs: &[f32], means: &mut [f32], values: &mut [f32]) {
        let s = self.spec();
        let b = raw_obs.len() / s.obs_dim;
        self.norm.resize(raw_obs.len(), 0.0);
        self.snapshot.obs_norm.normalize(raw_obs, &mut self.norm);
        let p = &self.snapshot.params;
        for (head, out, width) in [("pi", &mut *means, s.act_dim), ("vf", &mut *values, 1)] {
            self.scratch_a.resize(b * s.hidden, 0.0);
            self.scratch_b.resize(b * s.hidden, 0.0);
            dense(
                &self.norm,
                p.get(&format!("{head}.fc0.weight")),
                p.get(&format!("{head}.fc0.bias")),
                s.obs_dim,
                &mut self.scratch_a,
                true,
            );
            dense(
                &self.scratch_a,
                p.get(&format!("{head}.fc1.weight")),
                p.get(&format!("{head}.fc1.bias")),
                s.hidden,
                &mut self.scratch_b,
                true,
            );
            dense(
                &self.scratch_b,
                p.get(&format!("{head}.out.weight")),
                p.get(&format!("{head}.out.bias")),
                s.hidden,
                &mut out[..b * width],
                false,
            );
        }
    }
}

/// `out[r, j] = act(b[j] + Σ_i w[j, i] x[r, i])` for row-major x [rows, fan_in], w [fan_out, fan_in].
fn dense(x: &[f32], w: &[f32], bias: &[f32], fan_in: usize, out: &mut [f32], tanh: bool) {
    let fan_out = bias.len();
    for (xr, or) in x.chunks_exact(fan_in).zip(out.chunks_exact_mut(fan_out)) {
        for ((o, wr), b) in or.iter_mut().zip(w.chunks_exact(fan_in)).zip(bias) {
            let mut acc = *b;
            for (xi, wi) in xr.iter().zip(wr) {
                acc += xi * wi;
            }
            *o = if tanh { acc.tanh() } else { acc };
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
            let spec = PolicySpec {
                obs_dim: 39,
                act_dim: 10,
                hidden,
            };
            let mut params = PolicyParams::init(spec, -0.5, 3);
            // Make the output heads non-trivial so the comparison is not of near-zeros.
            let out = params.tensors.0.get_mut("pi.out.weight").unwrap();
            if let crate::tensors::Data::F32(v) = &mut out.data {
                v.iter_mut()
                    .enumerate()
                    .for_each(|(i, x)| *x += (i as f32 * 0.37).sin() * 0.3);
            }
            let mut norm = ObsNormalizer::new(39, 10.0);
            let raw: Vec<f32> = (0..5 * 39)
                .map(|i| ((i * 7919) % 113) as f32 / 17.0 - 3.0)
                .collect();
            norm.update(&raw);
            let mut inf = InferencePolicy::new(PolicySnapshot {
                params: params.clone(),
                obs_norm: norm.clone(),
            });
            let (mut m, mut v) = (vec![0.0; 5 * 10], vec![0.0; 5]);
            inf.forward(&raw, &mut m, &mut v);

            let net = candle_net(&params);
            let mut normed = vec![0.0; raw.len()];
            norm.normalize(&raw, &mut normed);
            let x = Tensor::from_slice(&normed, (5, 39), &Device::Cpu).unwrap();
            let cm: Vec<f32> = net
                .mean(&x)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            let cv: Vec<f32> = net.value(&x).unwrap().to_vec1().unwrap();
            for (a, b) in m.iter().zip(&cm).chain(v.iter().zip(&cv)) {
                assert!(
                    (a - b).abs() < 1e-5,
                    "hand {a} vs candle {b} (hidden {hidden})"
                );
            }
            // Log-probs agree too.
            let acts: Vec<f32> = (0..50).map(|i| (i as f32 * 0.11).cos()).collect();
            let ta = Tensor::from_slice(&acts, (5, 10), &Device::Cpu).unwrap();
            let tm = Tensor::from_slice(&cm, (5, 10), &Device::Cpu).unwrap();
            let clp: Vec<f32> = net.log_prob(&tm, &ta).unwrap().to_vec1().unwrap();
            for r in 0..5 {
                let lp =
                    gaussian_log_prob(&acts[r * 10..][..10], &cm[r * 10..][..10], inf.log_std());
                assert!((lp - clp[r]).abs() < 1e-4, "{lp} vs {}", clp[r]);
            }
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
        let p = PolicySpec {
            obs_dim: 4,
            act_dim: 1,
            hidden: 8,
        };
        assert_eq!(PolicyParams::init(p, 0.0, 9), PolicyParams::init(p, 0.0, 9));
        assert_ne!(
            PolicyParams::init(p, 0.0, 9),
            PolicyParams::init(p, 0.0, 10)
        );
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
        let spec = PolicySpec {
            obs_dim: 4,
            act_dim: 1,
            hidden: 8,
        };
        let s = PolicySnapshot {
            params: PolicyParams::init(spec, 0.0, 1),
            obs_norm: ObsNormalizer::new(4, 10.0),
        };
        assert_eq!(PolicySnapshot::from_bytes(&s.to_bytes()).unwrap(), s);
    }
}
