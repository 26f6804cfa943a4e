//! The observation normaliser both sides apply.

use crate::tensors::{TensorBag, TensorError};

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

#[cfg(test)]
mod tests {
    use super::*;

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
}
