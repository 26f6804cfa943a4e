//! The one typed run config, layered: the task's preset, then a TOML file, then CLI flags.
//! The resolved config is logged at start and saved as `config.toml` in the run directory.
//!
//! PPO defaults follow OpenAI Baselines' PPO2 MuJoCo settings (`baselines/ppo2/defaults.py`,
//! `mujoco()`), which the paper used, unless a field says otherwise.

mod cartpole;
mod checks;
mod diff;
mod env;
mod eval_task;
mod humanoid;
mod learner;
mod nao;
mod ppo;
mod push;
mod walk;

pub use cartpole::*;
pub use checks::{MAX_ACT_DIM, MAX_OBS_DIM};
pub use diff::diff;
pub use env::*;
pub use humanoid::*;
pub use learner::*;
pub use nao::*;
pub use ppo::*;
pub use push::*;
pub use walk::*;

use crate::task::Task;
use checks::*;
use serde::{Deserialize, Serialize};

/// How actors and learner take turns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Exact PPO: every batch of an update comes from the current policy version; actors wait for
    /// the next version after each batch (DD-PPO / Baselines semantics).
    Sync,
    /// Throughput: actors do not wait for each update; batches older than `max_policy_lag`
    /// versions are dropped, and an actor waits only once it has rolled out
    /// `async_rollouts_per_version` batches under one version.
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
    /// Async mode: batches whose policy version lags the learner's by more than this are dropped
    /// (3: a wave of grants must train within this many updates of its version, and 2 left no
    /// margin at a two-thread learner; older batches train decoupled, `ppo.stale_weight_cap`).
    pub max_policy_lag: u64,
    /// Async mode: the most batches an actor rolls out under one policy version before it waits
    /// for a newer one. An actor this far ahead of the learner would only queue data that goes
    /// stale on the way; waiting before the rollout (not blocked after it, on a full queue)
    /// means the batch it then rolls out uses the newest weights.
    pub async_rollouts_per_version: u32,
    /// Async mode, rollout grants (0: off, every actor rolls out under every version). When a
    /// version's split rollouts from the whole fleet would be more than one update (past
    /// `ppo.min_rollout_steps`), the learner grants only enough actors, in rotation, for one
    /// update; the others wait for the next version, but never longer than this many
    /// milliseconds after the last version they heard of, so grantees that died cost a wait,
    /// not the run. Decoding the surplus only to drop it as stale took the learner's second
    /// core at 128-256 actors (docs/scaling.md). An actor that stays ungranted hears of newer
    /// versions at most every half of this, so a stall costs it up to 1.5 times the wait.
    pub async_grant_wait_ms: u32,
    /// Async mode with grants in use: the most times `batch_steps` an update may grow to on a
    /// learner faster than its rollouts arrive (1, the default: every update is `batch_steps`).
    /// Opt-in because its effect on learning is mixed: on RAS with grants in use, updates grown
    /// to 1.75x fell less often per env step than plain ones (seven seeds), 2x ones 1.2x as
    /// often (seven seeds, six of them worse) and 3.7x ones 2.3x as often (docs/scaling.md,
    /// item 5). A batch granted under version v arrives a rollout later and must train within
    /// `max_policy_lag` updates of v; a 26-ms update let four versions pass in one 85-ms
    /// rollout, so the learner idled at half its cap; with rollouts of ~340 ms (a real actor's
    /// 16 envs) async trained 0.43-0.75x what sync did at 128-256 actors (docs/scaling.md,
    /// "Async mode's lag bound"). Each update then waits for the steps an update trains per
    /// second × the median delivery time ÷ (`max_policy_lag` − 1, at least 1), both smoothed,
    /// within `batch_steps` and this many times it (at most 64), and grants cover that. A
    /// fleet that makes one update or less per version is not granted and keeps
    /// `batch_steps`; stale batches lower the size again (`learner::async_size`).
    pub async_update_growth: u32,
    pub ppo: PpoConfig,
    pub learner: LearnerConfig,
    pub env: EnvConfig,
    /// `pushback distill`'s behavioural cloning.
    pub distill: DistillConfig,
    /// Where this run's policy started (`--init-from`): written by the learner when it warm
    /// starts, for the record; a resumed run continues its own checkpoints.
    pub init_from: Option<InitFrom>,
}

/// The most `async_update_growth` allows: an update of 64 × `batch_steps` is already a
/// DD-PPO-sized one.
pub const MAX_ASYNC_UPDATE_GROWTH: u32 = 64;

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

/// A config that fails [`Config::validate`], with the field (its dotted path) and the reason.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("config field `{field}`: {reason}")]
pub struct ConfigError {
    pub field: String,
    pub reason: String,
}

/// Why a TOML document did not give a config: it does not parse into one, or the config it
/// gives breaks a rule.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LayerError {
    #[error("{0}")]
    Toml(String),
    #[error(transparent)]
    Invalid(#[from] ConfigError),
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
            max_policy_lag: 3,
            async_rollouts_per_version: 2,
            async_grant_wait_ms: 1000,
            async_update_growth: 1,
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
    pub fn from_toml_layered(text: &str, default_task: Task) -> Result<Config, LayerError> {
        Config::preset(default_task).layered(text)
    }

    /// This config with a TOML document layered over it, validated: the document's keys replace
    /// this config's, tables merge key by key. A document naming another task starts from that
    /// task's preset instead of this config.
    pub fn layered(self, text: &str) -> Result<Config, LayerError> {
        let config = self.layered_unchecked(text).map_err(LayerError::Toml)?;
        config.validate()?;
        Ok(config)
    }

    /// [`Config::layered`] without the rules, for tests that build a bad config on purpose.
    pub fn layered_unchecked(self, text: &str) -> Result<Config, String> {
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

    /// Every section's rules (finite numbers, positive where they must be, physics steps that
    /// divide the control step, weights that fit a message), then those across sections.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.ppo.validate()?;
        self.learner.validate()?;
        self.env.validate()?;
        self.distill.validate()?;
        let p = &self.ppo;
        at_least_one("", "envs_per_actor", self.envs_per_actor.into())?;
        at_least_one("", "actors", self.actors.into())?;
        at_least_one("", "total_timesteps", self.total_timesteps)?;
        at_least_one("", "async_rollouts_per_version", self.async_rollouts_per_version.into())?;
        at_least_one("", "async_update_growth", self.async_update_growth.into())?;
        if self.async_update_growth > MAX_ASYNC_UPDATE_GROWTH {
            return Err(ConfigError {
                field: "async_update_growth".into(),
                reason: format!(
                    "is {}, more than {MAX_ASYNC_UPDATE_GROWTH} times batch_steps per update",
                    self.async_update_growth
                ),
            });
        }
        if self.envs_per_actor > self.learner.max_envs_per_actor {
            return Err(ConfigError {
                field: "envs_per_actor".into(),
                reason: format!(
                    "is {}, more than learner.max_envs_per_actor ({})",
                    self.envs_per_actor, self.learner.max_envs_per_actor
                ),
            });
        }
        let actor_batch = u64::from(p.n_steps) * u64::from(self.envs_per_actor);
        if let Some(b) = p.batch_steps
            && u64::from(b) < actor_batch
        {
            return Err(ConfigError {
                field: "ppo.batch_steps".into(),
                reason: format!(
                    "is {b}, smaller than one actor's batch (ppo.n_steps {} × envs_per_actor {} = {actor_batch})",
                    p.n_steps, self.envs_per_actor
                ),
            });
        }
        if u64::from(p.num_minibatches) > self.batch_steps() as u64 {
            return Err(ConfigError {
                field: "ppo.num_minibatches".into(),
                reason: format!("is {}, more than the {} steps of an update", p.num_minibatches, self.batch_steps()),
            });
        }
        Ok(())
    }
}

impl DistillConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        let at = "distill";
        non_negative(at, "margin", self.margin)?;
        non_negative(at, "weight", self.weight)?;
        positive(at, "learning_rate", self.learning_rate)?;
        at_least_one(at, "minibatch", self.minibatch as u64)
    }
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

    /// The rule a document layered over `task`'s preset breaks.
    fn refused(text: &str, task: Task) -> ConfigError {
        match Config::from_toml_layered(text, task) {
            Err(LayerError::Invalid(e)) => e,
            other => panic!("{text:?} should break a rule, got {other:?}"),
        }
    }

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
        // An unknown joint is not a joint set nor a list of leg joints.
        assert!(Config::from_toml_layered("[env.rau.action]\njoints = [\"elbow_roll\"]\n", Task::Rau).is_err());
        assert!(Config::from_toml_layered("[env.rau.action]\njoints = \"arms\"\n", Task::Rau).is_err());
        // Profiles by name; the default one stays out of the TOML (spec hashes keep).
        let e = Config::from_toml_layered("[env.nao]\nprofile = \"nao-v6\"\n", Task::Rau).unwrap_err().to_string();
        assert!(e.contains("nao-v6") && e.contains("nao-v5") && e.contains("simspark"), "{e}");
        let c = Config::from_toml_layered("[env.nao]\nprofile = \"nao-v5\"\n", Task::Rau).unwrap();
        assert_eq!(c.env.nao.profile, Profile::NaoV5);
        assert!(c.to_toml().contains("profile = \"nao-v5\""));
        assert!(!Config::preset(Task::Rau).to_toml().contains("profile"));
        // Named sets and lists parse, and the presets' tables are unchanged by the knee range.
        let c = Config::from_toml_layered("[env.rau.action]\njoints = \"legs\"\n", Task::Rau).unwrap();
        assert_eq!(c.env.rau.action.joints.per_leg().len(), 6);
        let c = Config::from_toml_layered("[env.rau.action]\njoints = [\"ankle_roll\"]\n", Task::Rau).unwrap();
        assert_eq!(c.env.rau.action.joints.per_leg(), [LegJoint::AnkleRoll]);
        assert!(!Config::preset(Task::Rau).to_toml().contains("knee_pitch"));
        let mut c = Config::default();
        c.ppo.gamma = 1.5;
        assert_eq!(c.validate().unwrap_err().field, "ppo.gamma");
    }

    #[test]
    fn learner_threads_must_be_between_one_and_the_machines_cores() {
        let e = refused("[learner]\nthreads = 0\n", Task::Ras);
        assert_eq!(e.field, "learner.threads");
        let mut c = Config::preset(Task::Ras);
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
        let e = refused("[ppo]\nbatch_steps = 1000\n", Task::Ras);
        assert_eq!(e.field, "ppo.batch_steps");
        assert!(e.reason.contains("smaller than one actor's batch") && e.reason.contains("2048"), "{}", e.reason);
        for floor in [0, 513] {
            let e = refused(&format!("[ppo]\nmin_rollout_steps = {floor}\n"), Task::Ras);
            assert_eq!(e.field, "ppo.min_rollout_steps", "floor {floor}");
        }
        assert_eq!(refused("[ppo]\nnum_minibatches = 5000\n", Task::Ras).field, "ppo.num_minibatches");
    }

    #[test]
    fn every_section_refuses_nan_infinity_and_impossible_values_naming_the_field() {
        let cases = [
            ("[ppo]\nclip_coef = inf\n", "ppo.clip_coef"),
            ("[ppo]\nlearning_rate = nan\n", "ppo.learning_rate"),
            ("[ppo]\nadam_eps = 0.0\n", "ppo.adam_eps"),
            ("[ppo]\nadam_eps = 1.0\n", "ppo.adam_eps"),
            ("[ppo]\nhidden = 4096\n", "ppo.hidden"),
            ("[ppo]\nent_coef = -inf\n", "ppo.ent_coef"),
            ("[ppo]\nstale_weight_cap = -1.0\n", "ppo.stale_weight_cap"),
            ("[ppo]\nstale_weight_cap = nan\n", "ppo.stale_weight_cap"),
            ("[learner]\nsync_timeout_s = inf\n", "learner.sync_timeout_s"),
            ("[learner]\ncheckpoint_every = 0\n", "learner.checkpoint_every"),
            ("[env.nao]\nphysics_dt = 0.015\n", "env.nao.physics_dt"),
            ("[env.nao]\nleg_torque_limit = inf\n", "env.nao.leg_torque_limit"),
            ("[env.nao]\nfriction = -1.0\n", "env.nao.friction"),
            ("[env.cartpole]\ncontrol_dt = 0.0\n", "env.cartpole.control_dt"),
            ("[env.ras.push]\nspeed = nan\n", "env.ras.push.speed"),
            ("[env.rau.push]\nrestitution = 1.5\n", "env.rau.push.restitution"),
            ("[env.walk.push]\ndirection = { angle = 200.0 }\n", "env.walk.push.direction.angle"),
            ("[env.rau.action]\njoints = []\n", "env.rau.action.joints"),
            ("[env.rau.push.curriculum]\nstart = 80.0\nceiling = 70.0\n", "env.rau.push.curriculum.start"),
            ("[env.rau.push.curriculum]\nmin_updates = 0\n", "env.rau.push.curriculum.min_updates"),
            ("[env.rau.action]\njoints = [\"hip_roll\", \"hip_roll\"]\n", "env.rau.action.joints"),
            ("[env.rau.action.ranges]\nknee_pitch = [0.3, -0.3]\n", "env.rau.action.ranges.knee_pitch"),
            ("[env.walk.engine]\nstep_period = 0.0\n", "env.walk.engine.step_period"),
            ("[env.walk.engine]\npreview_horizon = 1e9\n", "env.walk.engine.preview_horizon"),
            ("[env.jpl.action.ranges]\nankle_pitch = [0.3, -0.3]\n", "env.jpl.action.ranges.ankle_pitch"),
            ("[env.ras.reward.speed_gate]\nc = 100.0\nwindow_s = 0.0\n", "env.ras.reward.speed_gate.window_s"),
            ("[env.wsc]\ntime_limit_steps = 0\n", "env.wsc.time_limit_steps"),
            ("[distill]\nlearning_rate = inf\n", "distill.learning_rate"),
            ("actors = 0\n", "actors"),
            ("async_rollouts_per_version = 0\n", "async_rollouts_per_version"),
            ("async_update_growth = 0\n", "async_update_growth"),
            ("async_update_growth = 65\n", "async_update_growth"),
        ];
        for (text, field) in cases {
            let e = refused(text, Task::Ras);
            assert_eq!(e.field, field, "{text:?}: {e}");
            assert!(!e.reason.is_empty());
        }
        // The same rules hold for configs built in code.
        let mut c = Config::preset(Task::Walk);
        c.env.nao.control_dt = f32::INFINITY;
        assert_eq!(c.validate().unwrap_err().field, "env.nao.control_dt");
    }

    #[test]
    fn the_largest_hidden_size_that_passes_fits_one_message() {
        let mut c = Config::preset(Task::Ras);
        c.ppo.hidden = 2048;
        c.validate().unwrap();
        assert!(weights_bytes(2048) < MAX_MESSAGE_BYTES as u64);
        let first_refused = (1..=8192u32).find(|&h| weights_bytes(h.into()) > MAX_MESSAGE_BYTES as u64).unwrap();
        c.ppo.hidden = first_refused;
        assert_eq!(c.validate().unwrap_err().field, "ppo.hidden");
        assert!((2700..2900).contains(&first_refused), "{first_refused}: the message says about 2,800");
    }

    #[test]
    fn every_preset_validates() {
        for task in Task::ALL {
            Config::preset(task).validate().unwrap_or_else(|e| panic!("{task}: {e}"));
        }
    }
}
