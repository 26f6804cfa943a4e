//! Environments. Each is pure and deterministic given its seed: no clocks, no globals, no
//! thread-local randomness, a fixed physics step and a fixed body order.
//!
//! The actor owns the reset policy: when [`Env::step`] reports an end, the actor records the
//! final observation (for truncation bootstrapping) and calls [`Env::reset`] with the next
//! episode's seed.

pub mod actions;
pub mod cartpole;
pub mod humanoid;
pub mod nao;
pub mod pusher;
pub mod reward;
pub mod sensors;
#[cfg(test)]
mod walk_tests;

use crate::config::EnvConfig;
use crate::ids::Seed;
use crate::spec::EnvSpec;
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
    /// The name used on the wire and in `episodes.csv`.
    pub fn as_str(self) -> &'static str {
        match self {
            EpisodeEnd::Terminated => "terminated",
            EpisodeEnd::Truncated => "truncated",
            EpisodeEnd::NonFinite => "non_finite",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "terminated" => Some(EpisodeEnd::Terminated),
            "truncated" => Some(EpisodeEnd::Truncated),
            "non_finite" => Some(EpisodeEnd::NonFinite),
            _ => None,
        }
    }
}

/// The result of one control step. The new observation is read with [`Env::observe`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutcome {
    pub reward: f32,
    /// `Some` when this step ended the episode.
    pub end: Option<EpisodeEnd>,
}

/// A control-level environment: one `step` is one control cycle (physics may substep).
pub trait Env: Send {
    /// Static description: names of every observation and action dimension, config hash.
    fn spec(&self) -> &EnvSpec;
    /// Starts a new episode from a seeded random initial state.
    fn reset(&mut self, seed: Seed);
    /// Applies `action` (one value per action dimension, nominally in [−1, 1]; values outside are
    /// clamped, never an error) for one control cycle.
    fn step(&mut self, action: &[f32]) -> StepOutcome;
    /// Writes the current observation into `out` (length `spec().obs_dim()`).
    fn observe(&self, out: &mut [f32]);
    /// What a renderer draws; `None` for envs without a picture.
    fn scene(&self) -> Option<Scene> {
        None
    }
    /// Pushes delivered so far this episode (0 for envs without a pusher).
    fn hits(&self) -> usize {
        0
    }
    /// Sum of the impulse magnitudes those pushes delivered, N·s (measured from contacts).
    fn push_impulse_total(&self) -> f32 {
        0.0
    }
}

/// A drawable snapshot: line segments and a ball in world coordinates (m).
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    pub segments: Vec<[rapier3d::prelude::Vector; 2]>,
    /// Centre and radius.
    pub ball: Option<(rapier3d::prelude::Vector, f32)>,
    /// The point views follow (the torso).
    pub focus: rapier3d::prelude::Vector,
    pub step: u32,
}

/// The environment presets a run can name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Task {
    /// A rapier3d cart-pole: the PPO sanity task and fast smoke test.
    Cartpole,
    /// The NAO-sized biped in its standing pose; ankle-strategy residual actions.
    Stand,
    /// The biped walking with the model-based engine; ankle residuals on its targets.
    Walk,
    /// Paper: Joint Position Learning — standing, pushed, absolute ankle actions (eq. 1).
    Jpl,
    /// Paper: Walking Stabilisation Controller — standing in the walk-ready pose, pushed, ankle
    /// residuals (eq. 3).
    Wsc,
    /// Paper: Running Agent, No Priors — walking, sagittal pushes, hip residuals, survival reward.
    Ranp,
    /// Paper: Running Agent, Sagittal — walking, sagittal pushes, hip residuals, physics reward.
    Ras,
    /// Paper: Running Agent, Uniform — walking, pushes from α ∈ [−90°, 90°], physics reward.
    Rau,
}

impl Task {
    pub const ALL: [Task; 8] =
        [Task::Cartpole, Task::Stand, Task::Walk, Task::Jpl, Task::Wsc, Task::Ranp, Task::Ras, Task::Rau];

    pub fn name(self) -> &'static str {
        match self {
            Task::Cartpole => "cartpole",
            Task::Stand => "stand",
            Task::Walk => "walk",
            Task::Jpl => "jpl",
            Task::Wsc => "wsc",
            Task::Ranp => "ranp",
            Task::Ras => "ras",
            Task::Rau => "rau",
        }
    }
}

impl std::str::FromStr for Task {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Task::ALL.into_iter().find(|t| t.name().eq_ignore_ascii_case(s)).ok_or_else(|| {
            let known: Vec<_> = Task::ALL.iter().map(|t| t.name()).collect();
            format!("unknown task `{s}`; known tasks: {}", known.join(", "))
        })
    }
}

impl std::fmt::Display for Task {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Builds the environment for `task` from the env section of the config.
pub fn make_env(task: Task, config: &EnvConfig) -> Box<dyn Env> {
    match task {
        Task::Cartpole => Box::new(cartpole::CartPole::new(config.cartpole.clone(), config)),
        humanoid => Box::new(humanoid::Humanoid::new(humanoid, config)),
    }
}

/// The spec of `task` without building its physics (cheap; used by the learner).
pub fn spec_for(task: Task, config: &EnvConfig) -> EnvSpec {
    make_env(task, config).spec().clone()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    /// Every preset's spec hash, pinned: a change here makes existing checkpoints refuse to
    /// resume and actors of other builds refuse to connect, so it must be deliberate (bump
    /// `DYNAMICS_VERSION` or change the config on purpose, then update these values).
    #[test]
    fn preset_spec_hashes_are_pinned() {
        let want: [(Task, u64); 8] = [
            (Task::Cartpole, 0x22b0e25c75b99b86),
            (Task::Stand, 0x54b4006ac3e07851),
            (Task::Walk, 0xb662c0893ca2a3fa),
            (Task::Jpl, 0xf01c9fc4e28eda93),
            (Task::Wsc, 0x8b1758dc1a2248ae),
            (Task::Ranp, 0x4df86a7dea3664cc),
            (Task::Ras, 0x84d977825305abef),
            (Task::Rau, 0x594e1b3c08f5ee1d),
        ];
        let got: Vec<(Task, u64)> =
            want.iter().map(|&(t, _)| (t, spec_for(t, &Config::preset(t).env).hash())).collect();
        assert_eq!(got, want.to_vec(), "{got:#x?}");
    }
}
