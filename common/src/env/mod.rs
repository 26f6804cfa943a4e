//! Environments. Each is pure and deterministic given its seed: no clocks, no globals, no
//! thread-local randomness, a fixed physics step and a fixed body order.
//!
//! The actor owns the reset policy: when [`Env::step`] reports an end, the actor records the
//! final observation (for truncation bootstrapping) and calls [`Env::reset`] with the next
//! episode's seed.

pub mod actions;
pub mod cartpole;
pub mod humanoid;
pub mod momentum;
pub mod nao;
pub mod pusher;
pub mod reward;
pub mod sensors;

use crate::config::EnvConfig;
use crate::ids::Seed;
use crate::spec::EnvSpec;
use crate::task::Task;
pub use crate::trajectory::EpisodeEnd;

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
    /// Forward distance walked this episode, m (0 for envs that do not walk).
    fn travelled(&self) -> f32 {
        0.0
    }
    /// The part of this episode spent walking: (forward distance, control steps) after the
    /// start ramp (pose blend, first weight shift, acceleration to the command) and, in an
    /// episode that ended in a fall, before its last second (the push throwing the robot and
    /// the fall). Neither a fall's restart ramp nor the fall itself counts as walking.
    fn walking(&self) -> (f32, u32) {
        (0.0, 0)
    }
    /// Sets the ball's speed from the next launch on (the learner's push curriculum); envs
    /// without a pusher ignore it.
    fn set_push_speed(&mut self, _speed: f32) {}
}

/// A drawable snapshot in world coordinates (m, z up): the robot as line segments (joint to
/// joint) and as the solids the physics collides, the ball, and the newest push.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    pub segments: Vec<[rapier3d::prelude::Vector; 2]>,
    pub solids: Vec<SceneSolid>,
    /// Centre and radius.
    pub ball: Option<(rapier3d::prelude::Vector, f32)>,
    /// The point views follow (the torso).
    pub focus: rapier3d::prelude::Vector,
    pub step: u32,
    /// Impulse of the newest hit so far this episode, N·s (world frame).
    pub last_push: Option<rapier3d::prelude::Vector>,
}

/// One collision shape of the robot and where it is.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneSolid {
    pub shape: SolidShape,
    /// Shape frame → world.
    pub pose: rapier3d::prelude::Pose,
    /// Which robot body (`robot::BODIES` index) it belongs to.
    pub body: usize,
}

/// The collider shapes the robot is built from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SolidShape {
    Cuboid {
        half: rapier3d::prelude::Vector,
    },
    /// The segment a–b swept by a sphere of `radius`.
    Capsule {
        a: rapier3d::prelude::Vector,
        b: rapier3d::prelude::Vector,
        radius: f32,
    },
    Ball {
        radius: f32,
    },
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

    /// Config validation sizes the weights for these bounds (`ppo.hidden`'s limit).
    #[test]
    fn every_task_fits_the_observation_and_action_bounds_validation_assumes() {
        let env = EnvConfig::default();
        for task in Task::ALL {
            let spec = spec_for(task, &env);
            assert!(spec.obs_dim() <= crate::config::MAX_OBS_DIM, "{task}: obs {}", spec.obs_dim());
            assert!(spec.act_dim() <= crate::config::MAX_ACT_DIM, "{task}: act {}", spec.act_dim());
        }
    }

    /// Every preset's spec hash, pinned: a change here makes existing checkpoints refuse to
    /// resume and actors of other builds refuse to connect, so it must be deliberate (bump
    /// `DYNAMICS_VERSION` or change the config on purpose, then update these values).
    #[test]
    fn preset_spec_hashes_are_pinned() {
        let want: [(Task, u64); 8] = [
            (Task::Cartpole, 0x7507ac21f83e4f5d),
            (Task::Stand, 0x44c67d4244ef8d76),
            (Task::Walk, 0x41e5daa2baaa3053),
            (Task::Jpl, 0x409fb57f7d9b2898),
            (Task::Wsc, 0xd205cdc2534974ff),
            (Task::Ranp, 0x8bd2c15f00a11759),
            (Task::Ras, 0x78c32a2e592608e0),
            (Task::Rau, 0xdb520beff96d5d66),
        ];
        let got: Vec<(Task, u64)> =
            want.iter().map(|&(t, _)| (t, spec_for(t, &Config::preset(t).env).hash())).collect();
        assert_eq!(got, want.to_vec(), "{got:#x?}");
    }
}
