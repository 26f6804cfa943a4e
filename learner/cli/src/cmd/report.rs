//! `pushback report DIR… --out OUT [--baseline FILE.json]`: the paper's Table 1 and learning
//! curves from experiment directories.
//!
//! See `pushback_lab::report` for what it reads and writes.

use clap::Args;
use pushback_lab::report::{ReportOptions, write_report};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Experiment directories whose learning curves to draw.
    pub dirs: Vec<PathBuf>,
    /// A Table 1 column: NAME=DIR (an experiment with session-*/eval.json, a directory with
    /// eval.json, or an eval JSON file). Repeat for each column, or with the same NAME to add
    /// sessions to a column (one eval JSON per session); without any, every DIR with eval
    /// results is a column.
    #[arg(long = "policy", value_parser = named_path)]
    pub policies: Vec<(String, PathBuf)>,
    /// NAME=PATH: the same sessions of column NAME evaluated on another seed, used only to
    /// choose its best session (repeat like --policy); the column's figures stay its own.
    #[arg(long, value_parser = named_path)]
    pub select: Vec<(String, PathBuf)>,
    /// A robustness curve: NAME=FILE from `pushback eval --push-speeds … --out FILE`.
    #[arg(long, value_parser = named_path)]
    pub robustness: Vec<(String, PathBuf)>,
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

fn named_path(s: &str) -> Result<(String, PathBuf), String> {
    match s.split_once('=') {
        Some((name, path)) if !name.is_empty() && !path.is_empty() => Ok((name.into(), PathBuf::from(path))),
        _ => Err(format!("`{s}`: expected NAME=PATH")),
    }
}

pub fn run(a: ReportArgs) -> anyhow::Result<()> {
    if a.dirs.is_empty() && a.policies.is_empty() && a.robustness.is_empty() {
        anyhow::bail!("nothing to report: give experiment directories, --policy NAME=DIR or --robustness NAME=FILE");
    }
    write_report(&ReportOptions {
        dirs: a.dirs,
        policies: a.policies,
        select: a.select,
        robustness: a.robustness,
        out: a.out.clone(),
        baseline: a.baseline,
        resamples: a.resamples,
    })?;
    println!("wrote {}", a.out.display());
    Ok(())
}
