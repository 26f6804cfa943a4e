//! The `pushback` subcommands.

pub mod bench;
pub mod eval;
pub mod experiment;
pub mod health;
pub mod learner;
pub mod local;
pub mod monitor;
pub mod render;
pub mod report;

use anyhow::Context;
use clap::Args;
use pushback_common::config::{Config, Mode};
use pushback_common::task::Task;
use std::path::{Path, PathBuf};

/// Config flags shared by `local` and `learner`: preset, then file, then these.
#[derive(Args, Debug, Clone, Default)]
pub struct ConfigArgs {
    /// Task preset (cartpole).
    #[arg(long, env = "PUSHBACK_TASK")]
    pub task: Option<Task>,
    /// TOML file layered over the task preset.
    #[arg(long, env = "PUSHBACK_CONFIG")]
    pub config: Option<PathBuf>,
    /// Total env steps to train for.
    #[arg(long, env = "PUSHBACK_STEPS")]
    pub steps: Option<u64>,
    /// Base seed of the run.
    #[arg(long, env = "PUSHBACK_SEED")]
    pub seed: Option<u64>,
    /// sync (exact PPO) or async (actors never wait).
    #[arg(long, env = "PUSHBACK_MODE")]
    pub mode: Option<Mode>,
}

impl ConfigArgs {
    /// Resolves the config; `base` is a resumed run's saved `config.toml`.
    pub fn resolve(&self, base: Option<&Path>) -> anyhow::Result<Config> {
        let mut cfg = match base {
            Some(p) => {
                let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
                Config::from_toml_layered(&text, Task::Cartpole).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
            }
            None => Config::preset(self.task.unwrap_or(Task::Cartpole)),
        };
        if let Some(p) = &self.config {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading config file {}", p.display()))?;
            let base_toml = cfg.to_toml();
            let mut merged: toml::Table = toml::from_str(&base_toml).expect("our own TOML parses");
            let over: toml::Table = toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
            if let (Some(t), None) = (over.get("task"), self.task) {
                // A file naming another task starts from that task's preset.
                let task: Task = t
                    .as_str()
                    .unwrap_or_default()
                    .parse()
                    .map_err(|e: String| anyhow::anyhow!("{}: {e}", p.display()))?;
                if task != cfg.task {
                    merged = toml::from_str(&Config::preset(task).to_toml()).expect("our own TOML parses");
                }
            }
            for (k, v) in over {
                merge_into(&mut merged, k, v);
            }
            cfg = Config::from_toml_layered(&toml::to_string(&merged)?, cfg.task)
                .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
        }
        if let Some(t) = self.task
            && t != cfg.task
        {
            anyhow::bail!("--task {t} differs from the config's task {}", cfg.task);
        }
        if let Some(s) = self.steps {
            cfg.total_timesteps = s;
        }
        if let Some(s) = self.seed {
            cfg.seed = s;
        }
        if let Some(m) = self.mode {
            cfg.mode = m;
        }
        Ok(cfg)
    }
}

fn merge_into(t: &mut toml::Table, k: String, v: toml::Value) {
    match (t.get_mut(&k), v) {
        (Some(toml::Value::Table(base)), toml::Value::Table(over)) => {
            for (k2, v2) in over {
                merge_into(base, k2, v2);
            }
        }
        (_, v) => {
            t.insert(k, v);
        }
    }
}
