//! `pushback experiment --task ras --repeats R --steps N --out DIR`: R training sessions with
//! different seeds, one after another on this box (each with the configured local actors), into
//! DIR/session-<k>/. A directory that already holds a finished session is skipped, so an
//! interrupted experiment is continued by running the same command again.

use super::ConfigArgs;
use anyhow::bail;
use clap::Args;
use pushback_lab::experiment::{ExperimentOptions, SessionEvent, run_experiment};
use pushback_learner::run_dir::ExperimentDir;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ExperimentArgs {
    /// Training sessions.
    #[arg(long)]
    pub repeats: u32,
    /// Output directory (one run directory per session inside).
    #[arg(long)]
    pub out: PathBuf,
    /// No progress bars.
    #[arg(long)]
    pub no_progress: bool,
    /// Task, config file, steps per session and the base seed (session k uses seed + k).
    #[command(flatten)]
    pub config: ConfigArgs,
}

pub async fn run(a: ExperimentArgs) -> anyhow::Result<()> {
    if a.repeats == 0 {
        bail!("--repeats must be at least 1");
    }
    let base = a.config.resolve(None)?;
    let opts = ExperimentOptions {
        base,
        repeats: a.repeats,
        out: ExperimentDir::new(&a.out),
        show_progress: !a.no_progress,
        init_from: a.config.init_from.clone(),
    };
    run_experiment(opts, |e| match e {
        SessionEvent::Skipped { k, dir } => {
            println!("session {k}: already finished in {}, skipped", dir.path().display())
        }
        SessionEvent::Interrupted { k, outcome } => {
            println!("session {k} interrupted at {} steps; run the command again to continue", outcome.status.timesteps)
        }
        SessionEvent::Finished { k, seed, dir, outcome } => {
            let m = outcome.status.last_update.clone().unwrap_or_default();
            println!(
                "session {k} (seed {seed}): {} steps in {:.0} s, mean episode length {:.1}, {}",
                outcome.status.timesteps,
                outcome.wall_seconds,
                m.episode_length_mean,
                dir.path().display()
            );
        }
    })
    .await
}
