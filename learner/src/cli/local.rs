//! `pushback local`: the learner in this process and N `pushback-actor` child processes on
//! loopback, with a progress bar. Ctrl-C writes a checkpoint, ends the children and exits 0.

use super::ConfigArgs;
use crate::server::ResumePolicy;
use crate::session::{SessionOptions, train};
use anyhow::bail;
use clap::Args;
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
        (Some(dir), _) => (dir.clone(), ResumePolicy::Require),
        (None, Some(dir)) => (dir.clone(), ResumePolicy::Refuse),
        (None, None) => {
            let task = a.config.preset.task.map(|t| t.name()).unwrap_or("cartpole");
            let secs =
                std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
            (PathBuf::from(format!("runs/{task}-{}", crate::runlog::utc_stamp(secs))), ResumePolicy::Refuse)
        }
    };
    let saved = run_dir.join("config.toml");
    if resume == ResumePolicy::Require && !saved.exists() {
        bail!("--resume {}: no config.toml there; is it a run directory?", run_dir.display());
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
        crate::core::EPISODE_WINDOW.min(m.episodes as usize),
        run_dir.display()
    );
    Ok(())
}
