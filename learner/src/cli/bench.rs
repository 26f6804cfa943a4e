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
    /// `env`: after the headline, measure every physics lever for speed and fidelity.
    #[arg(long)]
    pub sweep: bool,
    /// Seconds for `ingest`.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Synthetic actors for `ingest`.
    #[arg(long, default_value_t = 4)]
    pub actors: usize,
    /// `ppo`: measure in this process with its RAYON_NUM_THREADS (else once per thread count,
    /// each in a child process, since candle fixes its thread count at start).
    #[arg(long, hide = true)]
    pub this_process: bool,
    /// `inference`: time this run directory's newest policy instead of random nets.
    #[arg(long)]
    pub policy: Option<std::path::PathBuf>,
    /// Env steps for `e2e` runs.
    #[arg(long, default_value_t = 100_000)]
    pub steps: u64,
}

pub async fn run(a: BenchArgs) -> anyhow::Result<()> {
    match a.what {
        Bench::Ppo if a.this_process => bench::bench_ppo().map(|_| ()),
        Bench::Ppo => ppo_with_threads(),
        Bench::Inference => bench::bench_inference(a.policy.as_deref()),
        Bench::Ingest => bench::bench_ingest(a.seconds, a.actors).await,
        Bench::E2e => bench::bench_e2e(a.task, a.steps).await,
        Bench::Env => bench::env::bench_env(a.task, a.sweep),
        Bench::Eval => {
            bench::bench_eval();
            Ok(())
        }
    }
}

/// `bench ppo` with 1 and 2 rayon threads, each in a child process of this binary.
fn ppo_with_threads() -> anyhow::Result<()> {
    let exe = std::env::current_exe()?;
    for threads in [1, 2] {
        let out = std::process::Command::new(&exe)
            .args(["bench", "ppo", "--this-process"])
            .env("RAYON_NUM_THREADS", threads.to_string())
            .output()?;
        if !out.status.success() {
            anyhow::bail!("bench ppo with {threads} threads failed: {}", String::from_utf8_lossy(&out.stderr).trim());
        }
        print!("{}", String::from_utf8_lossy(&out.stdout));
    }
    Ok(())
}
