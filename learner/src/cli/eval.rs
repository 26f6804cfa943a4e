//! `pushback eval --policy baseline|RUN_DIR --task sagittal,right,left,uniform --steps N`:
//! mean timesteps per episode with 95% bootstrap CIs, in parallel over local cores.

use super::PresetArgs;
use crate::evaluation::{EvalOptions, PolicyChoice, evaluate};
use anyhow::{Context, bail};
use clap::Args;
use pushback_common::task::{EvalTask, Task};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// `baseline` (the walking engine alone: the `walk` task with zero residuals) or a run
    /// directory of a walking task (its newest checkpoint acts with its mean action; its
    /// config.toml sets the robot, the action space and the push strength).
    #[arg(long)]
    pub policy: String,
    /// Comma-separated evaluation tasks: sagittal, right, left, uniform (or T_S, T_R, T_L, T_U).
    #[arg(long, value_delimiter = ',', default_value = "sagittal,right,left,uniform")]
    pub task: Vec<EvalTask>,
    /// Control steps per task (the paper: 5,000,000).
    #[arg(long)]
    pub steps: u64,
    /// Seed of the episodes and of the bootstrap.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// JSON results file.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker threads (default: one per core). Results do not depend on it.
    #[arg(long)]
    pub workers: Option<usize>,
    /// Independent env streams each task's budget is split into (fixed, so results do not
    /// depend on the worker count).
    #[arg(long, default_value_t = 16)]
    pub streams: usize,
    /// Bootstrap resamples.
    #[arg(long, default_value_t = 2000)]
    pub resamples: usize,
    /// TOML layered over the walk preset (for `baseline`) to change the robot, engine or pushes.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    if a.steps == 0 {
        bail!("--steps must be at least 1");
    }
    let policy = if a.policy == "baseline" {
        let preset = PresetArgs { task: Some(Task::Walk), config: a.config.clone() };
        PolicyChoice::Baseline(Box::new(preset.resolve(None)?))
    } else {
        if a.config.is_some() {
            bail!("--config applies to the baseline; a run directory brings its own config.toml");
        }
        PolicyChoice::Run(PathBuf::from(&a.policy))
    };
    let opts = EvalOptions {
        policy,
        tasks: a.task.clone(),
        steps: a.steps,
        seed: a.seed,
        workers: a.workers,
        streams: a.streams,
        resamples: a.resamples,
        progress: true,
    };
    let report = evaluate(&opts)?;
    println!("{:<10} {:>28} {:>9} {:>11} {:>8}", "task", "mean timesteps [95% CI]", "episodes", "unfinished", "hits");
    for r in &report.results {
        let cell = match r.mean_timesteps {
            Some(m) => format!("{:.1} [{:.1}, {:.1}]", m.mean, m.low, m.high),
            None => "no episode ended".into(),
        };
        let d = &r.detail;
        println!("{:<10} {:>28} {:>9} {:>11} {:>8}", r.label, cell, r.episodes, d.unfinished.len(), d.hits);
    }
    if let Some(out) = &a.out {
        let json = serde_json::to_string_pretty(&report)?;
        std::fs::write(out, json + "\n").with_context(|| format!("writing {}", out.display()))?;
        println!("wrote {}", out.display());
    }
    Ok(())
}
