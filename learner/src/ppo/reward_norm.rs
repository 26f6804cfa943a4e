//! Reward normalisation as Baselines/SB3 `VecNormalize(norm_reward=True)` does it: each env
//! stream keeps its discounted return `G ← γ G + r` (reset at episode ends); the running variance
//! of those returns scales every reward, `r / √(var + ε)`, clipped to ±clip. It runs on the
//! learner, over each batch in time order, so actors send raw rewards and episode statistics
//! stay raw.

use pushback_common::ids::ActorId;
use pushback_common::tensors::{TensorBag, TensorError};
use pushback_common::trajectory::Batch;
use std::collections::HashMap;

/// Running mean and variance of a scalar (Chan et al.'s parallel update, as in Baselines'
/// `RunningMeanStd`, which starts from count ε, mean 0, variance 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunningMeanStd {
    pub count: f64,
    pub mean: f64,
    pub var: f64,
}

impl Default for RunningMeanStd {
    fn default() -> Self {
        RunningMeanStd { count: 1e-4, mean: 0.0, var: 1.0 }
    }
}

impl RunningMeanStd {
    pub fn update(&mut self, xs: &[f64]) {
        if xs.is_empty() {
            return;
        }
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        let delta = mean - self.mean;
        let total = self.count + n;
        self.mean += delta * n / total;
        let m2 = self.var * self.count + var * n + delta * delta * self.count * n / total;
        self.var = m2 / total;
        self.count = total;
    }
}

/// What `VecNormalize` keeps for rewards.
#[derive(Clone, Debug)]
pub struct RewardNormalizer {
    gamma: f64,
    clip: f64,
    pub rms: RunningMeanStd,
    /// Discounted return so far of each (actor, env) stream.
    returns: HashMap<(ActorId, usize), f64>,
}

const EPS: f64 = 1e-8;

impl RewardNormalizer {
    pub fn new(gamma: f64, clip: f64) -> Self {
        RewardNormalizer { gamma, clip, rms: RunningMeanStd::default(), returns: HashMap::new() }
    }

    /// The batch's rewards scaled, in its time-major order; updates the statistics with every
    /// step's returns before scaling that step (as `VecNormalize.step_wait` does).
    pub fn scale(&mut self, b: &Batch) -> Vec<f32> {
        let e = b.num_envs;
        let mut out = vec![0.0f32; b.rewards.len()];
        let mut rets = vec![0.0f64; e];
        for t in 0..b.n_steps {
            for (env, ret) in rets.iter_mut().enumerate() {
                let g = self.returns.entry((b.actor_id, env)).or_insert(0.0);
                *g = *g * self.gamma + f64::from(b.rewards[t * e + env]);
                *ret = *g;
            }
            self.rms.update(&rets);
            let scale = (self.rms.var + EPS).sqrt();
            for env in 0..e {
                let i = t * e + env;
                out[i] = (f64::from(b.rewards[i]) / scale).clamp(-self.clip, self.clip) as f32;
                if b.terminated[i] || b.truncated[i] {
                    self.returns.insert((b.actor_id, env), 0.0);
                }
            }
        }
        out
    }

    /// The statistics into a checkpoint (the per-stream returns restart at 0 on resume).
    pub fn write_to(&self, bag: &mut TensorBag) {
        bag.insert_f64("ret_rms.stats", vec![3], vec![self.rms.count, self.rms.mean, self.rms.var]);
    }

    /// The statistics from a checkpoint, if it has them.
    pub fn read_from(&mut self, bag: &TensorBag) -> Result<(), TensorError> {
        if bag.shape("ret_rms.stats").is_err() {
            return Ok(());
        }
        let s = bag.f64("ret_rms.stats", &[3])?;
        self.rms = RunningMeanStd { count: s[0], mean: s[1], var: s[2] };
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pushback_common::ids::PolicyVersion;
    use pushback_common::trajectory::BatchShape;

    #[test]
    fn running_statistics_match_the_batch_formula() {
        let xs: Vec<f64> = (0..1000).map(|i| ((i as f64) * 0.37).sin() * 3.0 + 1.0).collect();
        let mut rms = RunningMeanStd { count: 0.0, mean: 0.0, var: 0.0 };
        for chunk in xs.chunks(7) {
            rms.update(chunk);
        }
        let mean = xs.iter().sum::<f64>() / 1000.0;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 1000.0;
        assert!((rms.mean - mean).abs() < 1e-9 && (rms.var - var).abs() < 1e-9, "{rms:?} vs {mean} {var}");
    }

    /// Constant rewards of 1 with γ = 0.99: the returns grow toward 100 and the scaled rewards
    /// fall well below 1; an episode end restarts that stream's return; every value is clipped.
    #[test]
    fn scales_by_the_return_spread_and_resets_at_episode_ends() {
        let shape = BatchShape { n_steps: 400, num_envs: 2, obs_dim: 1, act_dim: 1 };
        let mut b = Batch::synthetic(ActorId(1), PolicyVersion(0), 0, shape);
        b.terminated[2 * 200] = true; // env 0 ends its episode at t = 200
        let mut n = RewardNormalizer::new(0.99, 10.0);
        let out = n.scale(&b);
        assert!(out.iter().all(|r| r.is_finite() && r.abs() <= 10.0));
        assert!(out[2 * 399] < 0.2, "late scaled reward {}", out[2 * 399]);
        assert_eq!(n.returns[&(ActorId(1), 0)], (0..199).fold(0.0, |g, _| g * 0.99 + 1.0));
        let mut bag = TensorBag::default();
        n.write_to(&mut bag);
        let mut back = RewardNormalizer::new(0.99, 10.0);
        back.read_from(&bag).unwrap();
        assert_eq!(back.rms, n.rms);
    }
}
