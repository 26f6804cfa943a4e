//! `pushback learner`: the learner alone, for a cluster. It resumes from the newest complete
//! checkpoint in its run directory automatically, so a restarted container continues.

use super::ConfigArgs;
use crate::server::{Learner, LearnerOptions, ResumePolicy};
use anyhow::Context;
use clap::Args;
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Args, Debug)]
pub struct LearnerArgs {
    /// Address to bind. Loopback unless told otherwise; port 0 picks a free port.
    #[arg(long, default_value = "127.0.0.1:50051")]
    pub listen: SocketAddr,
    /// Run directory (config, logs, checkpoints).
    #[arg(long)]
    pub run: PathBuf,
    /// Sync mode: no update before this many actors are live.
    #[arg(long, default_value_t = 1)]
    pub min_actors: usize,
    #[command(flatten)]
    pub config: ConfigArgs,
}

pub async fn run(a: LearnerArgs) -> anyhow::Result<()> {
    let saved = a.run.join("config.toml");
    let base = (saved.exists() && a.config.config.is_none()).then_some(saved.as_path());
    let cfg = a.config.resolve(base)?;
    let learner = Learner::start(LearnerOptions {
        cfg,
        run_dir: a.run.clone(),
        listen: a.listen,
        min_actors: a.min_actors,
        resume: ResumePolicy::Auto,
    })
    .await?;
    // One line on stdout that scripts (and the integration tests) read for the address.
    println!("pushback learner listening on {}", learner.url());
    std::io::stdout().flush().ok();
    std::fs::write(a.run.join("learner.addr"), learner.url()).context("writing learner.addr")?;
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    tokio::select! {
        _ = learner.wait_done() => {
            learner.wait_actors_gone(Duration::from_secs(10)).await;
            tracing::info!("training done; shutting down");
        }
        _ = tokio::signal::ctrl_c() => tracing::info!("interrupted; writing a checkpoint"),
        _ = term.recv() => tracing::info!("terminated; writing a checkpoint"),
    }
    learner.stop().await
}
