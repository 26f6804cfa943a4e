//! `pushback bench …`: benchmarks that print figures (the work is in `crate::bench`).

use crate::bench;
use clap::{Args, ValueEnum};
use pushback_common::task::Task;

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Bench {
    /// PPO update throughput (samples·epoch/s).
    Ppo,
    /// Policy inference latency (batch 1 and batch K).
    Inference,
    /// Steps/s the learner's gRPC ingest path accepts from synthetic actors over loopback.
    Ingest,
    /// End-to-end single-box steps/s on cart-pole with 1 and 2 actors, and where time goes.
    E2e,
    /// Control steps/s of one env on one thread.
    Env,
    /// Evaluation steps/s on one thread: the walking baseline and a 64-unit policy on `ras`.
    Eval,
}

#[derive(Args, Debug)]
pub struct BenchArgs {
    pub what: Bench,
    /// Env for `env` (and the task for `e2e`).
    #[arg(long, default_value = "cartpole")]
    pub task: Task,
    /// Seconds for `ingest`.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Synthetic actors for `ingest`.
    #[arg(long, default_value_t = 4)]
    pub actors: usize,
    /// Env steps for `e2e` runs.
    #[arg(long, default_value_t = 100_000)]
    pub steps: u64,
}

pub async fn run(a: BenchArgs) -> anyhow::Result<()> {
    match a.what {
        Bench::Ppo => bench::bench_ppo(),
        Bench::Inference => bench::bench_inference(),
        Bench::Ingest => bench::bench_ingest(a.seconds, a.actors).await,
        Bench::E2e => bench::bench_e2e(a.task, a.steps).await,
        Bench::Env => bench::bench_env(a.task),
        Bench::Eval => {
            bench::bench_eval();
            Ok(())
        }
    }
}
