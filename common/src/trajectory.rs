//! What actors send and the learner consumes, as domain types: a batch of steps and the
//! episodes that ended in it. The sans-IO learner core and PPO use these; `wire` converts them
//! from and to the generated proto messages.

use crate::ids::{ActorId, PolicyVersion};
use serde::{Deserialize, Serialize};

/// The largest magnitude a batch's numbers may have (issue #23). The humanoid's observations are
/// angles, positions and velocities of order 1–100, rewards of order 1, log-probabilities of a
/// few dozen nats at most; 10⁶ leaves four orders of margin and refuses values that could only
/// come from a bug or an attack.
pub const MAX_MAGNITUDE: f32 = 1e6;

/// Why an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum EpisodeEnd {
    /// A terminal state (pole down, robot fallen): no value beyond it.
    Terminated,
    /// The time limit: the state had a future, so returns bootstrap from its value.
    Truncated,
    /// The physics produced a non-finite state. The step that produced it is never sent as an
    /// ordinary step; it is counted on its own.
    NonFinite,
}

impl EpisodeEnd {
    /// The name used in `episodes.csv`.
    pub fn as_str(self) -> &'static str {
        match self {
            EpisodeEnd::Terminated => "terminated",
            EpisodeEnd::Truncated => "truncated",
            EpisodeEnd::NonFinite => "non_finite",
        }
    }
}

/// One finished episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeRecord {
    pub length: u32,
    pub episode_return: f32,
    pub end: EpisodeEnd,
}

/// A validated batch of `n_steps × num_envs` steps from one actor, time-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    pub actor_id: ActorId,
    pub policy_version: PolicyVersion,
    pub spec_hash: u64,
    pub num_envs: usize,
    pub n_steps: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub observations: Vec<f32>,
    pub actions: Vec<f32>,
    pub log_probs: Vec<f32>,
    pub values: Vec<f32>,
    pub rewards: Vec<f32>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    pub final_observations: Vec<f32>,
    pub truncated_observations: Vec<f32>,
    pub episodes: Vec<EpisodeRecord>,
    pub non_finite_steps: u32,
}

impl Batch {
    pub fn steps(&self) -> usize {
        self.n_steps * self.num_envs
    }
}

/// The dimensions of a batch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BatchShape {
    pub n_steps: usize,
    pub num_envs: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
}

impl Batch {
    /// A valid batch of `shape` with deterministic filler: observations and actions a smooth
    /// pattern in [−1, 1], log-probabilities −0.9, values 0, rewards 1, no episode end. Tests and
    /// benchmarks start from it and set the fields they care about.
    pub fn synthetic(actor_id: ActorId, policy_version: PolicyVersion, spec_hash: u64, shape: BatchShape) -> Batch {
        let BatchShape { n_steps, num_envs, obs_dim, act_dim } = shape;
        let n = n_steps * num_envs;
        let wave = |len: usize, k: f32| (0..len).map(|i| (i as f32 * k).sin()).collect::<Vec<f32>>();
        Batch {
            actor_id,
            policy_version,
            spec_hash,
            num_envs,
            n_steps,
            obs_dim,
            act_dim,
            observations: wave(n * obs_dim, 0.37),
            actions: wave(n * act_dim, 0.11),
            log_probs: vec![-0.9; n],
            values: vec![0.0; n],
            rewards: vec![1.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            final_observations: wave(num_envs * obs_dim, 0.23),
            truncated_observations: vec![],
            episodes: vec![],
            non_finite_steps: 0,
        }
    }

    /// Actions at a fresh policy's mean (0: its output layer starts near zero) with that
    /// Gaussian's log-density there (`log_std_init` per dimension), so the first update on
    /// synthetic data starts near ratio 1 and the update guard (approximate KL) takes it.
    pub fn at_fresh_policy_mean(mut self, log_std_init: f64) -> Batch {
        let density = -(0.5 * (2.0 * std::f64::consts::PI).ln() + log_std_init) * self.act_dim as f64;
        self.actions.fill(0.0);
        self.log_probs.fill(density as f32);
        self
    }
}
