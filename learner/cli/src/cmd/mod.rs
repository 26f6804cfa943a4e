//! The `pushback` subcommands.

#[cfg(feature = "lab")]
pub mod bench;
#[cfg(feature = "lab")]
pub mod capability;
#[cfg(feature = "lab")]
pub mod demo;
#[cfg(feature = "lab")]
pub mod diagnose;
#[cfg(feature = "lab")]
pub mod distill;
#[cfg(feature = "lab")]
pub mod eval;
#[cfg(feature = "lab")]
pub mod experiment;
pub mod health;
pub mod learner;
pub mod local;
pub mod monitor;
#[cfg(feature = "lab")]
pub mod render;
#[cfg(feature = "lab")]
pub mod report;

use clap::Args;
use pushback_common::config::{Config, Mode};
use pushback_common::task::Task;
use pushback_learner::run_dir::load_layered;
use std::path::{Path, PathBuf};

/// Where `--metrics-listen` given without an address binds: loopback, the port OpenTelemetry's
/// Prometheus exporter uses.
pub const METRICS_DEFAULT: &str = "127.0.0.1:9464";

/// The preset and the file layered over it: what every command that builds an env takes.
#[derive(Args, Debug, Clone, Default)]
pub struct PresetArgs {
    /// Task preset (cartpole, stand, walk, jpl, wsc, ranp, ras, rau).
    #[arg(long, env = "PUSHBACK_TASK")]
    pub task: Option<Task>,
    /// TOML file layered over the task preset.
    #[arg(long, env = "PUSHBACK_CONFIG")]
    pub config: Option<PathBuf>,
}

impl PresetArgs {
    /// The config, validated: `base` (a resumed run's saved `config.toml`) or the task's preset
    /// (cart-pole by default), then the `--config` file; `--task` must agree with the result.
    pub fn resolve(&self, base: Option<&Path>) -> anyhow::Result<Config> {
        let mut cfg = match base {
            Some(p) => load_layered(Config::preset(Task::Cartpole), p)?,
            None => Config::preset(self.task.unwrap_or(Task::Cartpole)),
        };
        if let Some(p) = &self.config {
            cfg = load_layered(cfg, p)?;
        }
        if let Some(t) = self.task
            && t != cfg.task
        {
            anyhow::bail!("--task {t} differs from the config's task {}", cfg.task);
        }
        cfg.validate()?;
        Ok(cfg)
    }
}

/// Training flags shared by `local`, `learner` and `experiment`: preset, then file, then these.
#[derive(Args, Debug, Clone, Default)]
pub struct ConfigArgs {
    #[command(flatten)]
    pub preset: PresetArgs,
    /// Total env steps to train for.
    #[arg(long, env = "PUSHBACK_STEPS")]
    pub steps: Option<u64>,
    /// Base seed of the run.
    #[arg(long, env = "PUSHBACK_SEED")]
    pub seed: Option<u64>,
    /// sync (exact PPO) or async (actors do not wait for each update).
    #[arg(long, env = "PUSHBACK_MODE")]
    pub mode: Option<Mode>,
    /// Warm start: a fresh run takes the policy weights and observation statistics of this run
    /// directory's newest checkpoint (same observation, action and hidden sizes); timesteps,
    /// schedule and optimiser start afresh. `experiment` looks for DIR/session-<k> per session.
    #[arg(long, env = "PUSHBACK_INIT_FROM")]
    pub init_from: Option<PathBuf>,
}

impl ConfigArgs {
    /// Resolves the config; `base` is a resumed run's saved `config.toml`.
    pub fn resolve(&self, base: Option<&Path>) -> anyhow::Result<Config> {
        let mut cfg = self.preset.resolve(base)?;
        if let Some(s) = self.steps {
            cfg.total_timesteps = s;
        }
        if let Some(s) = self.seed {
            cfg.seed = s;
        }
        if let Some(m) = self.mode {
            cfg.mode = m;
        }
        cfg.validate()?;
        Ok(cfg)
    }
}
