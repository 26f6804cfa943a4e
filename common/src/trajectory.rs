//! What actors send and the learner consumes, as domain types: a batch of steps and the
//! episodes that ended in it. The sans-IO learner core and PPO use these; `wire` converts them
//! from and to the generated proto messages.

use crate::ids::{ActorId, PolicyVersion};
use serde::{Deserialize, Serialize};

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
