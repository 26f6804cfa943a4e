//! `pushback report DIR… --out OUT [--baseline FILE.json]`: the paper's Table 1 and learning
//! curves from experiment directories.
//!
//! See `crate::report` for what it reads and writes.

use crate::report::{ReportOptions, write_report};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Experiment directories.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// The baseline's `pushback eval --out` JSON.
    #[arg(long)]
    pub baseline: Option<PathBuf>,
    /// Bootstrap resamples for the curves' bands.
    #[arg(long, default_value_t = 2000)]
    pub resamples: usize,
}

pub fn run(a: ReportArgs) -> anyhow::Result<()> {
    write_report(&ReportOptions { dirs: a.dirs, out: a.out.clone(), baseline: a.baseline, resamples: a.resamples })?;
    println!("wrote {}", a.out.display());
    Ok(())
}
