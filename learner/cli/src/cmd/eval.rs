//! `pushback eval --policy baseline|RUN_DIR --task sagittal,right,left,uniform --steps N`:
//! steps per fall and mean timesteps per episode with 95% bootstrap CIs, walking speed and
//! push impulse, in parallel over local cores; `--push-speeds` repeats it per ball speed.

use super::PresetArgs;
use anyhow::{Context, bail};
use clap::Args;
use pushback_common::task::{EvalTask, Task};
use pushback_lab::eval::{EvalOptions, EvalReport, PolicyChoice, Robustness, evaluate, steps_per_fall_cell};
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
    /// Comma-separated ball speeds (m/s): evaluate at each (a robustness curve); `--out` then
    /// holds every speed's report.
    #[arg(long, value_delimiter = ',')]
    pub push_speeds: Vec<f32>,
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
    if let Some(v) = a.push_speeds.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
        bail!("--push-speeds: {v} is not a positive speed");
    }
    let mut opts = EvalOptions {
        policy,
        tasks: a.task.clone(),
        steps: a.steps,
        seed: a.seed,
        workers: a.workers,
        streams: a.streams,
        resamples: a.resamples,
        progress: true,
        push_speed: None,
    };
    if a.push_speeds.is_empty() {
        let report = evaluate(&opts)?;
        print_report(&report);
        return write_json(a.out.as_deref(), &report);
    }
    let mut reports = Vec::new();
    for &v in &a.push_speeds {
        opts.push_speed = Some(v);
        let report = evaluate(&opts)?;
        println!("ball at {v} m/s:");
        print_report(&report);
        reports.push(report);
    }
    write_json(a.out.as_deref(), &Robustness { policy: opts.policy.name(), reports })
}

fn print_report(report: &EvalReport) {
    println!(
        "{:<5} {:>34} {:>6} {:>26} {:>9} {:>17} {:>8}",
        "task", "steps per fall [95% CI]", "falls", "mean ended ep. [95% CI]", "episodes", "speed (of cmd)", "N·s/hit"
    );
    for r in &report.results {
        let mean = match r.mean_timesteps {
            Some(m) => format!("{:.1} [{:.1}, {:.1}]", m.mean, m.low, m.high),
            None => "no episode ended".into(),
        };
        let speed =
            format!("{:.3} m/s ({:.0}%)", r.walking_speed, 100.0 * r.walking_speed / r.commanded_speed.max(1e-9));
        println!(
            "{:<5} {:>34} {:>6} {:>26} {:>9} {:>17} {:>8.2}",
            r.label,
            steps_per_fall_cell(&r.steps_per_fall),
            r.steps_per_fall.falls,
            mean,
            r.episodes,
            speed,
            r.impulse_per_hit
        );
    }
}

fn write_json<T: serde::Serialize>(out: Option<&std::path::Path>, value: &T) -> anyhow::Result<()> {
    if let Some(out) = out {
        let json = serde_json::to_string_pretty(value)?;
        std::fs::write(out, json + "\n").with_context(|| format!("writing {}", out.display()))?;
        println!("wrote {}", out.display());
    }
    Ok(())
}
