//! `pushback experiment --task ras --repeats R --steps N --out DIR`: R training sessions with
//! different seeds, one after another on this box (each with the configured local actors), into
//! DIR/session-<k>/. A directory that already holds a finished session is skipped, so an
//! interrupted experiment is continued by running the same command again.

use super::ConfigArgs;
use crate::server::ResumePolicy;
use crate::session::{SessionOptions, train};
use anyhow::{Context, bail};
use clap::Args;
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
    base.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    for k in 0..a.repeats {
        let dir = a.out.join(format!("session-{k}"));
        let done = dir.join("DONE");
        if done.exists() {
            println!("session {k}: already finished in {}, skipped", dir.display());
            continue;
        }
        let mut cfg = base.clone();
        cfg.seed = base.seed.wrapping_add(u64::from(k));
        // A session interrupted earlier resumes from its newest checkpoint.
        let resume = if dir.join("config.toml").exists() { ResumePolicy::Require } else { ResumePolicy::Refuse };
        // Session k of a transfer experiment warms up from session k of the source experiment
        // (or from the source run itself when it has no sessions).
        let init_from = a.config.init_from.as_ref().map(|src| {
            let session = src.join(format!("session-{k}"));
            if session.is_dir() { session } else { src.clone() }
        });
        let opts = SessionOptions {
            run_dir: dir.clone(),
            resume,
            show_progress: !a.no_progress,
            init_from,
            metrics_listen: None,
        };
        let out = train(cfg, opts).await?;
        if out.interrupted {
            println!("session {k} interrupted at {} steps; run the command again to continue", out.status.timesteps);
            return Ok(());
        }
        std::fs::write(&done, format!("{}\n", out.status.timesteps))
            .with_context(|| format!("writing {}", done.display()))?;
        let m = out.status.last_update.unwrap_or_default();
        println!(
            "session {k} (seed {}): {} steps in {:.0} s, mean episode length {:.1}, {}",
            base.seed.wrapping_add(u64::from(k)),
            out.status.timesteps,
            out.wall_seconds,
            m.episode_length_mean,
            dir.display()
        );
    }
    Ok(())
}
