//! `pushback bench …`: figures, printed.

use clap::Args;

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// What to measure: ppo, inference, ingest, e2e, env.
    pub what: String,
}

pub async fn run(a: BenchArgs) -> anyhow::Result<()> {
    anyhow::bail!("unknown benchmark `{}`", a.what)
}
