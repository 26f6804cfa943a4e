//! The rollout loop over K envs: no network, and deterministic given its seeds. It reads the
//! clock only when `timing` is set (the e2e benchmark), which never changes what it computes.

use crate::env::Env;
use crate::ids::{ActorId, PolicyVersion, Seed};
use crate::policy::{InferencePolicy, gaussian_log_prob};
use crate::trajectory::EpisodeEnd;
use crate::trajectory::{Batch, EpisodeRecord};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

struct EnvSlot {
    env: Box<dyn Env>,
    seed: Seed,
    episode: u64,
    obs: Vec<f32>,
    length: u32,
    ret: f32,
}

impl EnvSlot {
    fn reset(&mut self) {
        self.env.reset(self.seed.derive(self.episode));
        self.episode += 1;
        self.env.observe(&mut self.obs);
        self.length = 0;
        self.ret = 0.0;
    }
}

/// Where the time goes in [`Rollouts::collect`], in seconds (for the e2e benchmark).
#[derive(Clone, Copy, Debug, Default)]
pub struct RolloutTimes {
    pub env: f64,
    pub inference: f64,
}

/// K envs stepped in lockstep with one batched policy call per step.
pub struct Rollouts {
    slots: Vec<EnvSlot>,
    rng: ChaCha8Rng,
    obs_dim: usize,
    act_dim: usize,
    // Scratch, reused across steps so the loop does not allocate.
    obs_buf: Vec<f32>,
    mean_buf: Vec<f32>,
    value_buf: Vec<f32>,
    act_buf: Vec<f32>,
    pub times: RolloutTimes,
    pub timing: bool,
}

impl Rollouts {
    /// `envs` are built from the same spec; `seed` (with the actor id mixed in by the caller)
    /// fixes every episode's start and every sampled action.
    pub fn new(envs: Vec<Box<dyn Env>>, seed: Seed) -> Self {
        assert!(!envs.is_empty(), "an actor runs at least one env");
        let obs_dim = envs[0].spec().obs_dim();
        let act_dim = envs[0].spec().act_dim();
        let slots = envs
            .into_iter()
            .enumerate()
            .map(|(i, env)| {
                let mut s = EnvSlot {
                    env,
                    seed: seed.derive(i as u64),
                    episode: 0,
                    obs: vec![0.0; obs_dim],
                    length: 0,
                    ret: 0.0,
                };
                s.reset();
                s
            })
            .collect::<Vec<_>>();
        let k = slots.len();
        Rollouts {
            slots,
            rng: ChaCha8Rng::seed_from_u64(seed.derive(u64::MAX).0),
            obs_dim,
            act_dim,
            obs_buf: vec![0.0; k * obs_dim],
            mean_buf: vec![0.0; k * act_dim],
            value_buf: vec![0.0; k],
            act_buf: vec![0.0; act_dim],
            times: RolloutTimes::default(),
            timing: false,
        }
    }

    pub fn num_envs(&self) -> usize {
        self.slots.len()
    }

    /// Every env's ball speed from its next launch on (`Env::set_push_speed`).
    pub fn set_push_speed(&mut self, speed: f32) {
        for s in &mut self.slots {
            s.env.set_push_speed(speed);
        }
    }

    pub fn spec(&self) -> &crate::spec::EnvSpec {
        self.slots[0].env.spec()
    }

    pub fn spec_hash(&self) -> u64 {
        self.spec().hash()
    }

    /// Steps every env `n_steps` times under `policy` and returns the batch.
    pub fn collect(
        &mut self,
        policy: &mut InferencePolicy,
        n_steps: usize,
        actor: ActorId,
        version: PolicyVersion,
    ) -> Batch {
        let (e, o, a) = (self.slots.len(), self.obs_dim, self.act_dim);
        let n = n_steps * e;
        let mut b = Batch {
            actor_id: actor,
            policy_version: version,
            spec_hash: self.spec_hash(),
            num_envs: e,
            n_steps,
            obs_dim: o,
            act_dim: a,
            observations: Vec::with_capacity(n * o),
            actions: Vec::with_capacity(n * a),
            log_probs: Vec::with_capacity(n),
            values: Vec::with_capacity(n),
            rewards: Vec::with_capacity(n),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            final_observations: Vec::with_capacity(e * o),
            truncated_observations: Vec::new(),
            episodes: Vec::new(),
            non_finite_steps: 0,
        };
        let log_std: Vec<f32> = policy.log_std().to_vec();
        let std: Vec<f32> = log_std.iter().map(|s| s.exp()).collect();
        for _ in 0..n_steps {
            for (i, s) in self.slots.iter().enumerate() {
                self.obs_buf[i * o..(i + 1) * o].copy_from_slice(&s.obs);
            }
            let t0 = self.timing.then(std::time::Instant::now);
            policy.forward(&self.obs_buf, &mut self.mean_buf, &mut self.value_buf);
            let t1 = self.timing.then(std::time::Instant::now);
            b.observations.extend_from_slice(&self.obs_buf);
            b.values.extend_from_slice(&self.value_buf);
            for (i, s) in self.slots.iter_mut().enumerate() {
                let mean = &self.mean_buf[i * a..(i + 1) * a];
                for k in 0..a {
                    let z: f32 = StandardNormal.sample(&mut self.rng);
                    self.act_buf[k] = mean[k] + std[k] * z;
                }
                b.log_probs.push(gaussian_log_prob(&self.act_buf, mean, &log_std));
                b.actions.extend_from_slice(&self.act_buf);
                let out = s.env.step(&self.act_buf);
                let mut end = out.end;
                let mut reward = out.reward;
                // Beyond the wire's bound counts as non-finite: a blowing-up simulation, whose
                // batch the learner would otherwise refuse.
                let sane = |v: f32| v.abs() <= crate::trajectory::MAX_MAGNITUDE; // false for NaN
                if !sane(reward) {
                    end = Some(EpisodeEnd::NonFinite);
                }
                if end != Some(EpisodeEnd::NonFinite) {
                    s.env.observe(&mut s.obs);
                    if !s.obs.iter().all(|&v| sane(v)) {
                        end = Some(EpisodeEnd::NonFinite);
                    }
                }
                if end == Some(EpisodeEnd::NonFinite) {
                    // The outcome is garbage: no reward, and the step ends the episode as a
                    // terminal transition whose next state is never sent.
                    reward = 0.0;
                    b.non_finite_steps += 1;
                }
                s.length += 1;
                s.ret += reward;
                b.rewards.push(reward);
                b.terminated.push(matches!(end, Some(EpisodeEnd::Terminated | EpisodeEnd::NonFinite)));
                b.truncated.push(end == Some(EpisodeEnd::Truncated));
                if let Some(end) = end {
                    if end == EpisodeEnd::Truncated {
                        b.truncated_observations.extend_from_slice(&s.obs);
                    }
                    b.episodes.push(EpisodeRecord { length: s.length, episode_return: s.ret, end });
                    s.reset();
                }
            }
            if let (Some(t0), Some(t1)) = (t0, t1) {
                self.times.inference += (t1 - t0).as_secs_f64();
                self.times.env += t1.elapsed().as_secs_f64();
            }
        }
        for s in &self.slots {
            b.final_observations.extend_from_slice(&s.obs);
        }
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::EnvConfig;
    use crate::env::make_env;
    use crate::policy::{ObsNormalizer, PolicyParams, PolicySnapshot, PolicySpec};
    use crate::task::Task;

    fn setup(seed: u64) -> (Rollouts, InferencePolicy) {
        let cfg = EnvConfig::default();
        let envs = (0..3).map(|_| make_env(Task::Cartpole, &cfg)).collect();
        let spec = PolicySpec { obs_dim: 4, act_dim: 1, hidden: 8 };
        let snap = PolicySnapshot { params: PolicyParams::init(spec, 0.0, 1), obs_norm: ObsNormalizer::new(4, 10.0) };
        (Rollouts::new(envs, Seed(seed)), InferencePolicy::new(snap))
    }

    #[test]
    fn batch_is_valid_and_deterministic() {
        let (mut r, mut p) = setup(5);
        let b = r.collect(&mut p, 200, ActorId(1), PolicyVersion(0));
        let proto_b: crate::proto::TrajectoryBatch = b.clone().into();
        let back = Batch::try_from(proto_b).expect("a rollout batch passes validation");
        assert_eq!(back, b);
        assert!(b.episodes.len() >= 3, "random cart-pole episodes are short");
        assert_eq!(
            b.episodes.iter().filter(|e| e.end == EpisodeEnd::Terminated).count(),
            b.terminated.iter().filter(|&&t| t).count()
        );
        let (mut r2, mut p2) = setup(5);
        assert_eq!(r2.collect(&mut p2, 200, ActorId(1), PolicyVersion(0)), b);
        let (mut r3, mut p3) = setup(6);
        assert_ne!(r3.collect(&mut p3, 200, ActorId(1), PolicyVersion(0)).observations, b.observations);
    }
}
