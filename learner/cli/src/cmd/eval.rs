//! `pushback eval --policy baseline|RUN_DIR --task sagittal,right,left,uniform --steps N`:
//! steps per fall and mean timesteps per episode with 95% bootstrap CIs, walking speed and
//! push impulse, in parallel over local cores; `--push-speeds` repeats it per ball speed.

use super::PresetArgs;
use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use pushback_common::task::{EvalTask, Task};
use pushback_lab::eval::{EvalOptions, EvalReport, PolicyChoice, Robustness, evaluate};
use std::path::PathBuf;

#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct EvalArgs {
    #[command(subcommand)]
    pub command: Option<EvalCommand>,
    /// `baseline` (the walking engine alone: the `walk` task with zero residuals) or a run
    /// directory of a walking task (its newest checkpoint acts with its mean action; its
    /// config.toml sets the robot, the action space and the push strength).
    #[arg(long, required = true)]
    pub policy: Option<String>,
    /// Comma-separated evaluation tasks: sagittal, right, left, uniform (or T_S, T_R, T_L, T_U).
    #[arg(long, value_delimiter = ',', default_value = "sagittal,right,left,uniform")]
    pub task: Vec<EvalTask>,
    /// Control steps per task (the paper: 5,000,000).
    #[arg(long, required_unless_present = "until_falls", conflicts_with = "until_falls")]
    pub steps: Option<u64>,
    /// Run each task until this many falls (the flag alone: 20) or --max-steps, whichever
    /// comes first; deterministic for a seed. A task without a fall ran --max-steps.
    #[arg(long, num_args = 0..=1, default_missing_value = "20")]
    pub until_falls: Option<u64>,
    /// With --until-falls: the most steps a task runs.
    #[arg(long, default_value_t = 1_000_000, requires = "until_falls")]
    pub max_steps: u64,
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
    #[arg(long, value_delimiter = ',', conflicts_with = "push_speed")]
    pub push_speeds: Vec<f32>,
    /// One ball speed (m/s) for every push instead of the policy's (or the baseline's); `--out`
    /// holds one report, as without it.
    #[arg(long)]
    pub push_speed: Option<f32>,
    /// TOML layered over the walk preset (for `baseline`) to change the robot, engine or pushes.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
pub enum EvalCommand {
    /// The push-recovery capability map: single-push trials from every direction over a grid
    /// of ball speeds; the impulse each policy recovers from half the time, as a table and a
    /// polar figure.
    Capability(super::capability::CapabilityArgs),
}

/// `baseline` (with `config` layered over the walk preset) or a run directory.
pub(super) fn choose_policy(policy: &str, config: Option<&std::path::Path>) -> anyhow::Result<PolicyChoice> {
    if policy == "baseline" {
        let preset = PresetArgs { task: Some(Task::Walk), config: config.map(PathBuf::from) };
        return Ok(PolicyChoice::Baseline(Box::new(preset.resolve(None)?)));
    }
    if config.is_some() {
        bail!("--config applies to the baseline; a run directory brings its own config.toml");
    }
    let dir = std::path::Path::new(policy);
    if !dir.join("config.toml").is_file() {
        bail!("--policy {policy}: neither `baseline` nor a run directory (one holds config.toml and checkpoints/)");
    }
    Ok(PolicyChoice::Run(PathBuf::from(policy)))
}

pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    if let Some(EvalCommand::Capability(c)) = a.command {
        return super::capability::run(c);
    }
    let policy = a.policy.clone().ok_or_else(|| anyhow::anyhow!("--policy is required"))?;
    let steps = match (a.steps, a.until_falls) {
        (Some(n), _) => n,
        (None, _) => a.max_steps,
    };
    if steps == 0 {
        bail!("--steps and --max-steps must be at least 1");
    }
    let policy = choose_policy(&policy, a.config.as_deref())?;
    if let Some(v) = a.push_speeds.iter().chain(&a.push_speed).find(|v| !(v.is_finite() && **v > 0.0)) {
        bail!("--push-speeds/--push-speed: {v} is not a positive speed");
    }
    let mut opts = EvalOptions {
        policy,
        tasks: a.task.clone(),
        steps,
        until_falls: a.until_falls,
        seed: a.seed,
        workers: a.workers,
        streams: a.streams,
        resamples: a.resamples,
        progress: true,
        push_speed: a.push_speed,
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
        "{:<5} {:>58} {:>6} {:>26} {:>9} {:>22} {:>8}",
        "task",
        "steps per fall [95% CI]",
        "falls",
        "mean ended ep. [95% CI]",
        "episodes",
        "m/s up (of cmd) / all",
        "N·s/hit"
    );
    for r in &report.results {
        let mean = match r.mean_timesteps {
            Some(m) => format!("{:.1} [{:.1}, {:.1}]", m.mean, m.low, m.high),
            None => "no episode ended".into(),
        };
        // While up and past the start ramp (what the 80 % rule judges), then over all the time.
        let speed = format!(
            "{:.3} ({:.0}%) / {:.3}",
            r.speed_for_rule(),
            100.0 * r.speed_for_rule() / r.commanded_speed.max(1e-9),
            r.walking_speed
        );
        println!(
            "{:<5} {:>58} {:>6} {:>26} {:>9} {:>22} {:>8.2}",
            r.label,
            r.figure(2000).cell(),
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
