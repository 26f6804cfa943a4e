//! `pushback bench …`: benchmarks that print figures (the work is in `pushback_lab::bench`).

use clap::{Args, ValueEnum};
use pushback_common::task::Task;
use pushback_lab::bench;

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
    /// A real learner fed by N paced synthetic actors in this process, sync and async:
    /// achieved vs ideal steps/s, update and weight-broadcast time, learner CPU.
    Cluster,
    /// A learner process (async, a checkpoint every update) fed by synthetic actors; RSS,
    /// open files and threads sampled over time, all must stay flat (default 30 minutes).
    Soak,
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
    /// Seconds for `ingest` (default 10) and `soak` (default 1800).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// `soak`: seconds between samples.
    #[arg(long, default_value_t = 60.0)]
    pub sample_seconds: f64,
    /// `soak`: RSS growth after warm-up, MiB, still called flat.
    #[arg(long, default_value_t = 8.0)]
    pub rss_slack_mib: f64,
    /// Synthetic actors: one count for `ingest` (default 4) and `soak` (default 16), a
    /// comma-separated list for `cluster` (default 8,32,128).
    #[arg(long, value_delimiter = ',')]
    pub actors: Vec<usize>,
    /// `cluster`: env steps/s each synthetic actor's envs produce (one core of the walking
    /// robot: about 3,400 for 4 envs).
    #[arg(long, default_value_t = 3000.0)]
    pub env_rate: f64,
    /// `cluster`: PPO updates measured per configuration (after one warm-up update).
    #[arg(long, default_value_t = 3)]
    pub updates: u64,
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
        Bench::Ingest => bench::bench_ingest(a.seconds.unwrap_or(10.0), a.actors.first().copied().unwrap_or(4)).await,
        Bench::Soak => {
            let (secs, n) = (a.seconds.unwrap_or(1800.0), a.actors.first().copied().unwrap_or(16));
            if !(secs > 0.0 && a.sample_seconds > 0.0) || n == 0 {
                anyhow::bail!("bench soak needs positive --seconds and --sample-seconds and at least one actor");
            }
            bench::soak::bench_soak(secs, n, a.sample_seconds, a.env_rate, a.rss_slack_mib).await.map(|_| ())
        }
        Bench::Cluster => {
            let counts = if a.actors.is_empty() { vec![8, 32, 128] } else { a.actors.clone() };
            if counts.contains(&0) || !(a.env_rate.is_finite() && a.env_rate > 0.0) || a.updates == 0 {
                anyhow::bail!("bench cluster needs actor counts ≥ 1, a positive --env-rate and --updates ≥ 1");
            }
            bench::cluster::bench_cluster(&counts, a.env_rate, a.updates).await
        }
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
