//! The one typed run config, layered: the task's preset, then a TOML file, then CLI flags.
//! The resolved config is logged at start and saved as `config.toml` in the run directory.
//!
//! PPO defaults follow OpenAI Baselines' PPO2 MuJoCo settings (`baselines/ppo2/defaults.py`,
//! `mujoco()`), which the paper used, unless a field says otherwise.

mod cartpole;
mod env;
mod eval_task;
mod humanoid;
mod learner;
mod nao;
mod ppo;
mod push;
mod walk;

pub use cartpole::*;
pub use env::*;
pub use humanoid::*;
pub use learner::*;
pub use nao::*;
pub use ppo::*;
pub use push::*;
pub use walk::*;

use crate::task::Task;
use serde::{Deserialize, Serialize};

/// How actors and learner take turns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Exact PPO: every batch of an update comes from the current policy version; actors wait for
    /// the next version after each batch (DD-PPO / Baselines semantics).
    Sync,
    /// Throughput: actors never wait; batches older than `max_policy_lag` versions are dropped.
    Async,
}

impl std::str::FromStr for Mode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "sync" => Ok(Mode::Sync),
            "async" => Ok(Mode::Async),
            _ => Err(format!("unknown mode `{s}`; use sync or async")),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub task: Task,
    /// Base seed of the run; every other seed is derived from it.
    pub seed: u64,
    /// Training stops once this many env steps have been used in updates.
    pub total_timesteps: u64,
    /// Actor processes that `pushback local` starts.
    pub actors: u32,
    /// Environments per actor process.
    pub envs_per_actor: u32,
    pub mode: Mode,
    /// Async mode: batches whose policy version lags the learner's by more than this are dropped.
    pub max_policy_lag: u64,
    pub ppo: PpoConfig,
    pub learner: LearnerConfig,
    pub env: EnvConfig,
    /// `pushback distill`'s behavioural cloning.
    pub distill: DistillConfig,
    /// Where this run's policy started (`--init-from`): written by the learner when it warm
    /// starts, for the record; a resumed run continues its own checkpoints.
    pub init_from: Option<InitFrom>,
}

/// The cloning loss of `pushback distill`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DistillLoss {
    /// ‖μ − a⁺‖² + weight · max(0, ‖μ − a⁺‖² − ‖μ − a⁻‖² + margin): toward the strong expert's
    /// action, and at least `margin` farther from the weak expert's (the paper's triplet-style
    /// imitation).
    Triplet,
    /// ‖μ − a⁺‖²: plain behavioural cloning, the comparison.
    Mse,
}

impl std::str::FromStr for DistillLoss {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "triplet" => Ok(DistillLoss::Triplet),
            "mse" => Ok(DistillLoss::Mse),
            _ => Err(format!("unknown loss `{s}`; use triplet or mse")),
        }
    }
}

/// Distillation of experts into one student (`pushback distill`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DistillConfig {
    pub loss: DistillLoss,
    /// Triplet margin, in squared action units (the action vector is in [−1, 1]^act_dim).
    pub margin: f64,
    /// Weight of the triplet (push-away) term.
    pub weight: f64,
    /// Adam step size.
    pub learning_rate: f64,
    /// States per minibatch.
    pub minibatch: usize,
}

impl Default for DistillConfig {
    fn default() -> Self {
        DistillConfig { loss: DistillLoss::Triplet, margin: 0.1, weight: 1.0, learning_rate: 1e-3, minibatch: 256 }
    }
}

/// The checkpoint a warm-started run took its weights and observation statistics from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitFrom {
    /// The source run directory, as given.
    pub run: String,
    pub task: Task,
    pub policy_version: u64,
    pub timesteps: u64,
}

impl Default for Config {
    fn default() -> Self {
        Config::preset(Task::Cartpole)
    }
}

/// A config that fails [`Config::validate`], with the field and the reason.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("config field `{field}`: {reason}")]
pub struct ConfigError {
    pub field: &'static str,
    pub reason: String,
}

impl Config {
    /// The defaults for `task`: Baselines PPO2 MuJoCo, adjusted where the task needs it.
    pub fn preset(task: Task) -> Config {
        let mut c = Config {
            task,
            seed: 1,
            total_timesteps: 1_000_000,
            actors: 2,
            envs_per_actor: 4,
            mode: Mode::Sync,
            max_policy_lag: 2,
            ppo: PpoConfig::default(),
            learner: LearnerConfig::default(),
            env: EnvConfig::default(),
            distill: DistillConfig::default(),
            init_from: None,
        };
        match task {
            Task::Cartpole => {
                // Cart-pole episodes are short: smaller batches give more updates per minute.
                c.total_timesteps = 200_000;
                c.ppo.n_steps = 256;
                c.ppo.num_minibatches = 8;
            }
            Task::Stand | Task::Walk | Task::Jpl | Task::Wsc | Task::Ranp | Task::Ras | Task::Rau => {
                c.ppo.n_steps = 512;
                c.ppo.num_minibatches = 16;
                // The paper's network widths: 8 units for JPL and WSC, 64 for the walking tasks.
                if matches!(task, Task::Jpl | Task::Wsc) {
                    c.ppo.hidden = 8;
                }
                // The paper's walking tasks move ten hip residuals: at std 1 (log std 0) the
                // exploration alone topples the robot in ~80 steps; std 0.37 learned RAS to
                // 2,500-step episodes in 1.5M steps (docs/results.md).
                if matches!(task, Task::Ranp | Task::Ras | Task::Rau) {
                    c.ppo.log_std_init = -1.0;
                }
            }
        }
        c
    }

    /// Layers a TOML document over the preset of the task it names (or `default_task`).
    pub fn from_toml_layered(text: &str, default_task: Task) -> Result<Config, String> {
        Config::preset(default_task).layered(text)
    }

    /// This config with a TOML document layered over it: the document's keys replace this
    /// config's, tables merge key by key. A document naming another task starts from that
    /// task's preset instead of this config.
    pub fn layered(self, text: &str) -> Result<Config, String> {
        let over: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
        let base = match over.get("task") {
            Some(t) => {
                let task = t.as_str().ok_or("`task` must be a string")?.parse::<Task>()?;
                if task == self.task { self } else { Config::preset(task) }
            }
            None => self,
        };
        let base = toml::Table::try_from(base).map_err(|e| e.to_string())?;
        merge(base, over).try_into().map_err(|e: toml::de::Error| e.to_string())
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("config is plain data and always serialises")
    }

    /// Env steps per update: `ppo.batch_steps`, or one batch from each configured actor.
    pub fn batch_steps(&self) -> usize {
        match self.ppo.batch_steps {
            Some(b) => b as usize,
            None => self.ppo.n_steps as usize * self.actors as usize * self.envs_per_actor as usize,
        }
    }

    /// Rows per minibatch, the same in every update (at least 1).
    pub fn minibatch_rows(&self) -> usize {
        (self.batch_steps() / self.ppo.num_minibatches.max(1) as usize).max(1)
    }

    /// The rollout per env that makes `live_envs` envs deliver at least [`Config::batch_steps`]
    /// between them, never below `ppo.min_rollout_steps` (nor below 1).
    pub fn rollout_steps_for(&self, live_envs: usize) -> usize {
        let split = self.batch_steps().div_ceil(live_envs.max(1));
        split.max(self.ppo.min_rollout_steps as usize).max(1)
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        let err = |field, reason: &str| Err(ConfigError { field, reason: reason.into() });
        let p = &self.ppo;
        if p.n_steps == 0 {
            return err("ppo.n_steps", "must be at least 1");
        }
        if p.num_minibatches == 0 {
            return err("ppo.num_minibatches", "must be at least 1");
        }
        if p.min_rollout_steps == 0 || p.min_rollout_steps > p.n_steps {
            return Err(ConfigError {
                field: "ppo.min_rollout_steps",
                reason: format!("is {}, it must be in 1..=ppo.n_steps ({})", p.min_rollout_steps, p.n_steps),
            });
        }
        let actor_batch = u64::from(p.n_steps) * u64::from(self.envs_per_actor);
        if let Some(b) = p.batch_steps
            && u64::from(b) < actor_batch
        {
            return Err(ConfigError {
                field: "ppo.batch_steps",
                reason: format!(
                    "is {b}, smaller than one actor's batch (ppo.n_steps {} × envs_per_actor {} = {actor_batch})",
                    p.n_steps, self.envs_per_actor
                ),
            });
        }
        if u64::from(p.num_minibatches) > self.batch_steps() as u64 {
            return Err(ConfigError {
                field: "ppo.num_minibatches",
                reason: format!("is {}, more than the {} steps of an update", p.num_minibatches, self.batch_steps()),
            });
        }
        if p.update_epochs == 0 {
            return err("ppo.update_epochs", "must be at least 1");
        }
        if !(0.0..=1.0).contains(&p.gamma) {
            return err("ppo.gamma", "must be in [0, 1]");
        }
        if !(0.0..=1.0).contains(&p.gae_lambda) {
            return err("ppo.gae_lambda", "must be in [0, 1]");
        }
        if !positive(p.clip_coef) {
            return err("ppo.clip_coef", "must be positive");
        }
        if !positive(p.learning_rate) {
            return err("ppo.learning_rate", "must be positive");
        }
        if !positive(p.max_grad_norm) {
            return err("ppo.max_grad_norm", "must be positive");
        }
        if p.hidden == 0 || p.hidden > 4096 {
            return err("ppo.hidden", "must be in 1..=4096");
        }
        if !positive(p.obs_clip) {
            return err("ppo.obs_clip", "must be positive");
        }
        if !positive(p.reward_clip) {
            return err("ppo.reward_clip", "must be positive");
        }
        if self.envs_per_actor == 0 {
            return err("envs_per_actor", "must be at least 1");
        }
        if self.envs_per_actor > self.learner.max_envs_per_actor {
            return err("envs_per_actor", "exceeds learner.max_envs_per_actor");
        }
        if self.total_timesteps == 0 {
            return err("total_timesteps", "must be at least 1");
        }
        if self.learner.keep_checkpoints == 0 {
            return err("learner.keep_checkpoints", "must be at least 1");
        }
        if self.learner.queue_batches == 0 {
            return err("learner.queue_batches", "must be at least 1");
        }
        if !(positive(self.learner.sync_timeout_s) && self.learner.sync_timeout_s <= 86_400.0) {
            return err("learner.sync_timeout_s", "must be in (0, 86400] seconds (never wait forever)");
        }
        if !(self.learner.queue_wait_s >= 0.0 && self.learner.queue_wait_s <= 3_600.0) {
            return err("learner.queue_wait_s", "must be in [0, 3600] seconds");
        }
        if !(self.learner.sync_quorum > 0.0 && self.learner.sync_quorum <= 1.0) {
            return err("learner.sync_quorum", "must be in (0, 1]");
        }
        if self.learner.max_message_bytes < 1024 || self.learner.max_message_bytes > MAX_MESSAGE_BYTES {
            return err("learner.max_message_bytes", "must be in 1024..=67108864 (the build's cap)");
        }
        if self.learner.max_refused_updates == 0 {
            return err("learner.max_refused_updates", "must be at least 1");
        }
        if !(self.learner.stall_timeout_s > self.learner.sync_timeout_s && self.learner.stall_timeout_s <= 604_800.0) {
            return err(
                "learner.stall_timeout_s",
                "must be longer than learner.sync_timeout_s and at most 604800 seconds (a week)",
            );
        }
        if let Some(t) = self.learner.threads {
            if t == 0 {
                return err("learner.threads", "must be at least 1 (leave it unset to use the machine's cores)");
            }
            if t as usize > machine_cores() {
                return Err(ConfigError {
                    field: "learner.threads",
                    reason: format!("is {t}, more than the {} cores this machine has", machine_cores()),
                });
            }
        }
        if self.learner.max_actors == 0 {
            return err("learner.max_actors", "must be at least 1");
        }
        let c = &self.env.cartpole;
        if !(c.physics_dt > 0.0 && c.control_dt >= c.physics_dt) {
            return err("env.cartpole.physics_dt", "needs 0 < physics_dt <= control_dt");
        }
        Ok(())
    }
}

/// True for finite or infinite positive numbers, false for zero, negatives and NaN.
fn positive(x: f64) -> bool {
    x > 0.0
}

fn merge(mut base: toml::Table, over: toml::Table) -> toml::Table {
    for (k, v) in over {
        match (base.remove(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => {
                base.insert(k, toml::Value::Table(merge(b, o)));
            }
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
    base
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_validates_and_round_trips() {
        let c = Config::default();
        c.validate().unwrap();
        let back = Config::from_toml_layered(&c.to_toml(), Task::Cartpole).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn layering_keeps_preset_fields() {
        let c = Config::from_toml_layered("[ppo]\ngamma = 0.9\n", Task::Cartpole).unwrap();
        assert_eq!(c.ppo.gamma, 0.9);
        assert_eq!(c.ppo.n_steps, Config::preset(Task::Cartpole).ppo.n_steps);
    }

    #[test]
    fn unknown_fields_and_bad_values_are_refused() {
        assert!(Config::from_toml_layered("[ppo]\ngama = 0.9\n", Task::Cartpole).is_err());
        let mut c = Config::default();
        c.ppo.gamma = 1.5;
        assert_eq!(c.validate().unwrap_err().field, "ppo.gamma");
    }

    #[test]
    fn learner_threads_must_be_between_one_and_the_machines_cores() {
        let mut c = Config::from_toml_layered("[learner]\nthreads = 0\n", Task::Ras).unwrap();
        let e = c.validate().unwrap_err();
        assert_eq!(e.field, "learner.threads");
        assert!(e.reason.contains("at least 1"), "{}", e.reason);
        c.learner.threads = Some(machine_cores() as u32 + 1);
        let e = c.validate().unwrap_err();
        assert!(e.reason.contains("more than the"), "{}", e.reason);
        c.learner.threads = Some(1);
        c.validate().unwrap();
        assert_eq!(c.learner.resolved_threads(0), 1);
        c.learner.threads = None;
        assert_eq!(c.learner.resolved_threads(0), machine_cores());
        assert_eq!(c.learner.resolved_threads(u32::MAX), 1, "local actors never leave the learner without a thread");
    }
    #[test]
    fn the_update_size_defaults_to_one_batch_per_configured_actor_and_is_split_in_sync_mode() {
        let c = Config::preset(Task::Ras);
        assert_eq!(c.batch_steps(), 512 * 2 * 4, "the preset's size: 2 actors × 4 envs × 512 steps");
        assert_eq!(c.minibatch_rows(), 256);
        assert_eq!(c.rollout_steps_for(8), 512, "the preset's own fleet keeps n_steps");
        assert_eq!(c.rollout_steps_for(12), 342, "rounded up: the round never falls short");
        assert_eq!(c.rollout_steps_for(32 * 4), 64, "32 actors: 32 steps each would be below the floor");
        assert_eq!(c.rollout_steps_for(0), 4096, "no live envs: one env's share is everything");
        let big = Config::from_toml_layered("[ppo]\nbatch_steps = 65536\nmin_rollout_steps = 16\n", Task::Ras).unwrap();
        big.validate().unwrap();
        assert_eq!((big.minibatch_rows(), big.rollout_steps_for(256 * 4)), (4096, 64));
    }

    #[test]
    fn bad_update_sizes_are_refused_naming_the_setting() {
        let c = Config::from_toml_layered("[ppo]\nbatch_steps = 1000\n", Task::Ras).unwrap();
        let e = c.validate().unwrap_err();
        assert_eq!(e.field, "ppo.batch_steps");
        assert!(e.reason.contains("smaller than one actor's batch") && e.reason.contains("2048"), "{}", e.reason);
        for floor in [0, 513] {
            let c = Config::from_toml_layered(&format!("[ppo]\nmin_rollout_steps = {floor}\n"), Task::Ras).unwrap();
            assert_eq!(c.validate().unwrap_err().field, "ppo.min_rollout_steps", "floor {floor}");
        }
        let c = Config::from_toml_layered("[ppo]\nnum_minibatches = 5000\n", Task::Ras).unwrap();
        assert_eq!(c.validate().unwrap_err().field, "ppo.num_minibatches");
    }
}
