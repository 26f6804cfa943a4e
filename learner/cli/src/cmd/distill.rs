//! `pushback distill --expert RUN=TASK --expert RUN=TASK --out DIR`: imitation learning of the
//! experts into one policy (the work is in `pushback_lab::distill`).

use clap::Args;
use pushback_common::config::{Config, DistillLoss};
use pushback_common::task::EvalTask;
use pushback_lab::distill::{DistillOptions, ExpertSpec, distill};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct DistillArgs {
    /// An expert and the evaluation task it is strong on, RUN_DIR=TASK (e.g.
    /// exp/ras/session-0=sagittal, exp/rau/session-0=left). At least two.
    #[arg(long = "expert", value_parser = expert, required = true)]
    pub experts: Vec<ExpertSpec>,
    /// Output run directory (must not hold a policy yet).
    #[arg(long)]
    pub out: PathBuf,
    /// States collected per expert (and per expert task in each DAgger round).
    #[arg(long, default_value_t = 50_000)]
    pub states: usize,
    /// Passes over the dataset (after the collection and after each DAgger round).
    #[arg(long, default_value_t = 10)]
    pub epochs: usize,
    /// DAgger rounds: the student visits the tasks itself and the experts label its states.
    #[arg(long, default_value_t = 0)]
    pub dagger: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// triplet (the paper's) or mse (plain cloning); default: the config's (triplet).
    #[arg(long)]
    pub loss: Option<DistillLoss>,
    /// TOML with a [distill] table (margin, weight, learning_rate, minibatch, loss).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub no_progress: bool,
}

fn expert(s: &str) -> Result<ExpertSpec, String> {
    let (dir, task) = s.rsplit_once('=').ok_or_else(|| format!("`{s}`: expected RUN_DIR=TASK"))?;
    Ok(ExpertSpec { dir: PathBuf::from(dir), task: task.parse::<EvalTask>()? })
}

pub fn run(a: DistillArgs) -> anyhow::Result<()> {
    let mut cfg = Config::default();
    if let Some(p) = &a.config {
        cfg = pushback_learner::run_dir::load_layered(cfg, p)?;
    }
    if let Some(l) = a.loss {
        cfg.distill.loss = l;
    }
    let opts = DistillOptions {
        experts: a.experts,
        out: a.out,
        states: a.states,
        epochs: a.epochs,
        dagger_rounds: a.dagger,
        seed: a.seed,
        cfg: cfg.distill,
        progress: !a.no_progress,
    };
    let out = distill(&opts)?;
    println!(
        "wrote {} ({:?} loss; evaluate it with pushback eval --policy {})",
        out.display(),
        opts.cfg.loss,
        out.display()
    );
    Ok(())
}
