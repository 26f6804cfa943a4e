//! The network's parameters as plain named f32 tensors (the format on the wire and on disk),
//! their seeded initialisation, and the snapshot a weights broadcast carries.

use super::{LOG_STD, ObsNormalizer, PolicySpec, layers};
use crate::tensors::{TensorBag, TensorError};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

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

    /// Reads the parameters from a bag, inferring and checking every shape; a bag with a NaN
    /// or infinity anywhere (weights, Adam moments, statistics) is refused.
    pub fn from_bag(bag: &TensorBag) -> Result<Self, TensorError> {
        bag.check_finite()?;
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

#[cfg(test)]
mod tests {
    use super::*;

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
    fn snapshot_bytes_round_trip() {
        let spec = PolicySpec { obs_dim: 4, act_dim: 1, hidden: 8 };
        let s = PolicySnapshot { params: PolicyParams::init(spec, 0.0, 1), obs_norm: ObsNormalizer::new(4, 10.0) };
        assert_eq!(PolicySnapshot::from_bytes(&s.to_bytes()).unwrap(), s);
    }
}
