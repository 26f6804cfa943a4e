//! Repeated training sessions (`pushback experiment`): R sessions with seeds S, S+1, … one
//! after another on this box, each a single-box session into `session-<k>/`. A session marked
//! finished is skipped and an interrupted one resumes, so rerunning the same experiment
//! continues it.

use pushback_common::config::Config;
use pushback_learner::run_dir::{ExperimentDir, RunDir};
use pushback_learner::session::{LocalOutcome, SessionOptions, train};
use std::path::PathBuf;

/// What to run.
pub struct ExperimentOptions {
    /// Session k trains `base` with seed `base.seed + k`.
    pub base: Config,
    pub repeats: u32,
    pub out: ExperimentDir,
    pub show_progress: bool,
    /// Session k warm-starts from session k of this experiment (or from this run itself when it
    /// has no sessions).
    pub init_from: Option<PathBuf>,
}

/// What happened to one session.
pub enum SessionEvent<'a> {
    /// Already finished earlier.
    Skipped {
        k: u32,
        dir: &'a RunDir,
    },
    Finished {
        k: u32,
        seed: u64,
        dir: &'a RunDir,
        outcome: &'a LocalOutcome,
    },
    /// Ctrl-C or SIGTERM; the experiment stops here.
    Interrupted {
        k: u32,
        outcome: &'a LocalOutcome,
    },
}

/// Runs the sessions in order, telling `on_event` about each as it ends.
pub async fn run_experiment(o: ExperimentOptions, mut on_event: impl FnMut(SessionEvent)) -> anyhow::Result<()> {
    std::fs::create_dir_all(o.out.path()).map_err(|e| anyhow::anyhow!("creating {}: {e}", o.out.path().display()))?;
    for k in 0..o.repeats {
        let dir = o.out.session(k);
        if dir.finished() {
            on_event(SessionEvent::Skipped { k, dir: &dir });
            continue;
        }
        let mut cfg = o.base.clone();
        cfg.seed = o.base.seed.wrapping_add(u64::from(k));
        let seed = cfg.seed;
        let init_from = o.init_from.as_ref().map(|src| ExperimentDir::new(src).session_or_self(k).path().to_path_buf());
        let opts = SessionOptions {
            run_dir: dir.clone(),
            resume: dir.resume_policy(),
            show_progress: o.show_progress,
            init_from,
            metrics_listen: None,
        };
        let outcome = train(cfg, opts).await?;
        if outcome.interrupted {
            on_event(SessionEvent::Interrupted { k, outcome: &outcome });
            return Ok(());
        }
        dir.mark_finished(outcome.status.timesteps)?;
        on_event(SessionEvent::Finished { k, seed, dir: &dir, outcome: &outcome });
    }
    Ok(())
}
