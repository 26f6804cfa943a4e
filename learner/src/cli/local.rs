//! `pushback local`: the learner in this process and N `pushback-actor` child processes on
//! loopback, with a progress bar. Ctrl-C writes a checkpoint, ends the children and exits 0.

use super::ConfigArgs;
use crate::server::{Learner, LearnerOptions, ResumePolicy};
use anyhow::{Context, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use pushback_common::config::Config;
use std::path::PathBuf;
use std::process::Stdio;
use std::time::Duration;
use tokio::process::{Child, Command};

#[derive(Args, Debug)]
pub struct LocalArgs {
    /// Actor processes to start (default: the config's `actors`, 2).
    #[arg(long)]
    pub actors: Option<u32>,
    /// Envs per actor process (default: the config's `envs_per_actor`).
    #[arg(long)]
    pub envs_per_actor: Option<u32>,
    /// Run directory (default: runs/<task>-<unix time>).
    #[arg(long, conflicts_with = "resume")]
    pub run: Option<PathBuf>,
    /// Continue the run in this directory: same timestep counter, policy version, optimiser
    /// state and normalisation statistics.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// No progress bar (a line per update on stderr instead is available via RUST_LOG=info).
    #[arg(long)]
    pub no_progress: bool,
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// The `pushback-actor` binary: `PUSHBACK_ACTOR_BIN`, else beside this executable, else PATH.
pub fn actor_binary() -> anyhow::Result<PathBuf> {
    if let Some(p) = std::env::var_os("PUSHBACK_ACTOR_BIN") {
        return Ok(p.into());
    }
    let exe = std::env::current_exe().context("locating the pushback executable")?;
    let sibling = exe.with_file_name("pushback-actor");
    if sibling.exists() {
        return Ok(sibling);
    }
    for dir in std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default()) {
        let p = dir.join("pushback-actor");
        if p.exists() {
            return Ok(p);
        }
    }
    bail!("cannot find the pushback-actor binary (looked beside {} and on PATH; set PUSHBACK_ACTOR_BIN)", exe.display())
}

pub async fn run(a: LocalArgs) -> anyhow::Result<()> {
    let (run_dir, resume) = match (&a.resume, &a.run) {
        (Some(dir), _) => (dir.clone(), ResumePolicy::Require),
        (None, Some(dir)) => (dir.clone(), ResumePolicy::Refuse),
        (None, None) => {
            let task = a.config.task.map(|t| t.name()).unwrap_or("cartpole");
            let secs =
                std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
            (PathBuf::from(format!("runs/{task}-{secs}")), ResumePolicy::Refuse)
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
    let out = train(cfg, run_dir.clone(), resume, !a.no_progress).await?;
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

/// How a local run ended.
pub struct LocalOutcome {
    pub interrupted: bool,
    pub status: pushback_common::proto::StatusSnapshot,
    pub wall_seconds: f64,
    /// Seconds the trainer spent in PPO updates.
    pub update_seconds: f64,
}

/// Runs the learner here and `cfg.actors` actor processes until the step budget is reached or
/// Ctrl-C / SIGTERM arrives.
pub async fn train(
    cfg: Config,
    run_dir: PathBuf,
    resume: ResumePolicy,
    show_progress: bool,
) -> anyhow::Result<LocalOutcome> {
    let actor_bin = actor_binary()?;
    let started = std::time::Instant::now();
    let learner = Learner::start(LearnerOptions {
        cfg: cfg.clone(),
        run_dir: run_dir.clone(),
        listen: "127.0.0.1:0".parse().expect("a literal address"),
        min_actors: cfg.actors as usize,
        resume,
        // Loopback only, children of this process: no token, no TLS.
        security: Default::default(),
    })
    .await?;
    let url = learner.url();
    if show_progress {
        eprintln!(
            "pushback local: task {} · {} actors × {} envs · {} steps · run {} · learner {url}",
            cfg.task,
            cfg.actors,
            cfg.envs_per_actor,
            cfg.total_timesteps,
            run_dir.display()
        );
    }
    let mut children = Vec::new();
    for i in 0..cfg.actors {
        let log = std::fs::File::create(run_dir.join(format!("actor-{i}.log"))).context("creating actor log")?;
        let child = Command::new(&actor_bin)
            .args([
                "--learner",
                &url,
                "--envs",
                &cfg.envs_per_actor.to_string(),
                "--parent-pid",
                &std::process::id().to_string(),
            ])
            .env("RAYON_NUM_THREADS", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .kill_on_drop(true)
            .spawn()
            .with_context(|| format!("starting {}", actor_bin.display()))?;
        children.push(child);
    }

    let bar = if show_progress { ProgressBar::new(cfg.total_timesteps) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps · {per_sec} · ETA {eta} · {msg}")
            .expect("a valid template"),
    );
    let start_steps = learner.shared.status.lock().expect("status lock").timesteps;
    bar.set_position(start_steps);
    bar.reset_eta();
    let mut metrics = learner.shared.metrics.subscribe();
    let bar2 = bar.clone();
    let update_total = std::sync::Arc::new(std::sync::Mutex::new(0.0f64));
    let total2 = update_total.clone();
    let progress = tokio::spawn(async move {
        while let Ok(m) = metrics.recv().await {
            *total2.lock().expect("update time lock") += m.update_seconds;
            bar2.set_position(m.timesteps);
            bar2.set_message(format!(
                "v{} · ep len {:.1} · {:.0} steps/s",
                m.policy_version, m.episode_length_mean, m.steps_per_second
            ));
        }
    });
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    let interrupted = tokio::select! {
        _ = learner.wait_done() => {
            learner.wait_actors_gone(Duration::from_secs(10)).await;
            false
        }
        _ = tokio::signal::ctrl_c() => true,
        _ = term.recv() => true,
    };
    let wall_seconds = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let status = learner.shared.status.lock().expect("status lock").clone();
    progress.abort();
    learner.stop().await?;
    let update_seconds = *update_total.lock().expect("update time lock");
    end_children(&mut children).await;
    Ok(LocalOutcome { interrupted, status, wall_seconds, update_seconds })
}

/// Gives children a moment to exit on their own (they stop on `training_done`), then kills.
async fn end_children(children: &mut [Child]) {
    for c in children.iter_mut() {
        if tokio::time::timeout(Duration::from_secs(3), c.wait()).await.is_err() {
            let _ = c.kill().await;
        }
    }
}
