//! `pushback local`: the learner in this process and N `pushback-actor` child processes on
//! loopback, with a progress bar. Ctrl-C writes a checkpoint, ends the children and exits 0.

use super::ConfigArgs;
use anyhow::bail;
use clap::Args;
use pushback_learner::run_dir::{ResumePolicy, RunDir};
use pushback_learner::session::{SessionOptions, train};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct LocalArgs {
    /// Actor processes to start (default: the config's `actors`, 2).
    #[arg(long)]
    pub actors: Option<u32>,
    /// Envs per actor process (default: the config's `envs_per_actor`).
    #[arg(long)]
    pub envs_per_actor: Option<u32>,
    /// Run directory (default: runs/<task>-<UTC date>-<time>, e.g. runs/ras-20261215-174912).
    #[arg(long, conflicts_with = "resume")]
    pub run: Option<PathBuf>,
    /// Continue the run in this directory: same timestep counter, policy version, optimiser
    /// state and normalisation statistics.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// With --run: start over in a directory that holds a run, moving its config, checkpoints
    /// and logs into `aside-<UTC stamp>/` inside it first.
    #[arg(long, requires = "run")]
    pub fresh: bool,
    /// No progress bar (a line per update on stderr instead is available via RUST_LOG=info).
    #[arg(long)]
    pub no_progress: bool,
    /// Serve Prometheus metrics at http://ADDR/metrics (the flag alone binds 127.0.0.1:9464).
    #[arg(long, num_args = 0..=1, default_missing_value = super::METRICS_DEFAULT)]
    pub metrics_listen: Option<std::net::SocketAddr>,
    #[command(flatten)]
    pub config: ConfigArgs,
}

pub async fn run(a: LocalArgs) -> anyhow::Result<()> {
    let (run_dir, resume) = match (&a.resume, &a.run) {
        (Some(dir), _) => (RunDir::new(dir), ResumePolicy::Require),
        (None, Some(dir)) => (RunDir::new(dir), if a.fresh { ResumePolicy::Fresh } else { ResumePolicy::Refuse }),
        (None, None) => {
            let task = a.config.preset.task.map(|t| t.name()).unwrap_or("cartpole");
            (RunDir::timestamped(task), ResumePolicy::Refuse)
        }
    };
    let saved = run_dir.config_file();
    if resume == ResumePolicy::Require && !run_dir.started() {
        bail!("--resume {}: no config.toml there; is it a run directory?", run_dir.path().display());
    }
    let mut cfg = a.config.resolve((resume == ResumePolicy::Require).then_some(saved.as_path()))?;
    if let Some(n) = a.actors {
        cfg.actors = n;
    }
    if let Some(k) = a.envs_per_actor {
        cfg.envs_per_actor = k;
    }
    if cfg.actors == 0 {
        bail!("--actors must be at least 1");
    }
    let opts = SessionOptions {
        run_dir: run_dir.clone(),
        resume,
        show_progress: !a.no_progress,
        init_from: a.config.init_from.clone(),
        metrics_listen: a.metrics_listen,
    };
    let out = train(cfg, opts).await?;
    let m = out.status.last_update.clone().unwrap_or_default();
    println!(
        "{} at {} steps, policy version {}, mean episode length {:.1} (last {} episodes), run directory {}",
        if out.interrupted { "interrupted; checkpoint written" } else { "done" },
        out.status.timesteps,
        out.status.policy_version,
        m.episode_length_mean,
        pushback_learner::core::EPISODE_WINDOW.min(m.episodes as usize),
        run_dir.path().display()
    );
    Ok(())
}
