//! A single-box training session: the learner in this process and `cfg.actors`
//! `pushback-actor` child processes on loopback, until the step budget is reached or Ctrl-C /
//! SIGTERM arrives. `pushback local`, `experiment` and `bench e2e` run it.

use crate::run_dir::{ResumePolicy, RunDir};
use crate::server::{Ended, Learner, LearnerOptions};
use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use pushback_common::config::Config;
use std::path::PathBuf;
use std::process::Stdio;
use std::time::Duration;
use tokio::process::{Child, Command};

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

/// How a local run ended.
pub struct LocalOutcome {
    pub interrupted: bool,
    pub status: crate::shared::Status,
    pub wall_seconds: f64,
    /// Seconds the trainer spent in PPO updates.
    pub update_seconds: f64,
}

/// Where a session runs and how it starts.
#[derive(Clone, Debug)]
pub struct SessionOptions {
    pub run_dir: RunDir,
    pub resume: ResumePolicy,
    pub show_progress: bool,
    /// Warm start a fresh run from this run's newest policy (`--init-from`).
    pub init_from: Option<PathBuf>,
    /// Serve Prometheus `/metrics` here (`--metrics-listen`).
    pub metrics_listen: Option<std::net::SocketAddr>,
}

/// Runs the learner here and `cfg.actors` actor processes until the step budget is reached or
/// Ctrl-C / SIGTERM arrives.
pub async fn train(cfg: Config, opts: SessionOptions) -> anyhow::Result<LocalOutcome> {
    let SessionOptions { run_dir, resume, show_progress, init_from, metrics_listen } = opts;
    let actor_bin = actor_binary()?;
    let started = std::time::Instant::now();
    let learner = Learner::start(LearnerOptions {
        cfg: cfg.clone(),
        run_dir: run_dir.clone(),
        listen: "127.0.0.1:0".parse().expect("a literal address"),
        min_actors: cfg.actors as usize,
        local_actors: cfg.actors,
        resume,
        // Loopback only, children of this process: no token, no TLS.
        security: Default::default(),
        init_from,
        metrics_listen,
    })
    .await?;
    let url = learner.url();
    if show_progress {
        eprintln!(
            "pushback local: task {} · {} actors × {} envs · {} learner threads · {} steps · run {} · learner {url}",
            cfg.task,
            cfg.actors,
            cfg.envs_per_actor,
            learner.threads(),
            cfg.total_timesteps,
            run_dir.path().display()
        );
    }
    let mut children = Vec::new();
    for i in 0..cfg.actors {
        let log = std::fs::File::create(run_dir.actor_log(i)).context("creating actor log")?;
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
    let ended = learner.run_until_done().await?;
    let interrupted = ended == Ended::Interrupted;
    let wall_seconds = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let status = learner.shared.status.lock().expect("status lock").clone();
    progress.abort();
    let stopped = learner.stop().await;
    if ended == Ended::TrainerFailed {
        end_children(&mut children).await;
        stopped?;
        bail!("the trainer stopped before training was done");
    }
    stopped?;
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
