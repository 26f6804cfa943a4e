//! `pushback bench …`: benchmarks that print figures (the work is in `pushback_lab::bench`).

use clap::{Args, Subcommand};
use pushback_common::config::Mode;
use pushback_common::task::Task;
use pushback_lab::bench;

#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub what: Bench,
}

#[derive(Subcommand, Debug)]
pub enum Bench {
    /// PPO update throughput (samples·epoch/s) with 1 and 2 learner threads, then with candle's
    /// own per-op threads (RAYON_NUM_THREADS=2) for comparison.
    Ppo {
        /// Learner thread counts to measure, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
        /// Rows per minibatch (default: the RAS preset's 4096 / 16 = 256).
        #[arg(long)]
        minibatch: Option<usize>,
        /// Rounds; each times one update per thread count.
        #[arg(long, default_value_t = 9)]
        rounds: usize,
        /// Orders to measure, comma-separated: interleaved (timed updates of each count back
        /// to back), steady (each timed update after an untimed one at the same count).
        #[arg(long, value_delimiter = ',', default_value = "interleaved,steady")]
        order: Vec<bench::Order>,
        /// Only measure in this process, with its RAYON_NUM_THREADS (candle fixes its per-op
        /// thread count at start, so the comparison runs in a child process).
        #[arg(long, hide = true)]
        this_process: bool,
        /// Instead, time each job of one minibatch alone on this thread (the whole loss, its
        /// two halves, each head's Adam step), 100 repetitions per round.
        #[arg(long)]
        jobs: bool,
    },
    /// Policy inference latency (batch 1 and batch K).
    Inference {
        /// Time this run directory's newest policy instead of random nets.
        #[arg(long)]
        policy: Option<std::path::PathBuf>,
    },
    /// Steps/s the learner's gRPC ingest path accepts from synthetic actors over loopback.
    Ingest {
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Synthetic actors.
        #[arg(long, default_value_t = 4)]
        actors: usize,
    },
    /// End-to-end single-box steps/s with 1 and 2 actors, and where time goes.
    E2e {
        #[arg(long, default_value = "cartpole")]
        task: Task,
        /// Env steps per run.
        #[arg(long, default_value_t = 100_000)]
        steps: u64,
    },
    /// Control steps/s of one env on one thread.
    Env {
        #[arg(long, default_value = "cartpole")]
        task: Task,
        /// After the headline, measure every physics lever for speed and fidelity.
        #[arg(long)]
        sweep: bool,
    },
    /// Evaluation steps/s on one thread: the walking baseline and a 64-unit policy on `ras`.
    Eval,
    /// A real learner fed by N paced synthetic actors (in a child process), sync and async:
    /// achieved vs ideal steps/s, update and weight-broadcast time, learner CPU.
    Cluster {
        /// Actor counts, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "8,32,128,256")]
        actors: Vec<usize>,
        /// Learner thread counts (`learner.threads`), comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
        /// Env steps/s each synthetic actor's envs produce (one core of the walking robot:
        /// about 3,400 for 4 envs).
        #[arg(long, default_value_t = 3000.0)]
        env_rate: f64,
        /// PPO updates measured per configuration (after one warm-up update).
        #[arg(long, default_value_t = 3)]
        updates: u64,
        /// Modes, comma-separated: sync, async.
        #[arg(long, value_delimiter = ',', default_value = "sync,async")]
        modes: Vec<String>,
        /// `async_rollouts_per_version` of the async rows (default: the config's).
        #[arg(long)]
        rollouts_per_version: Option<u32>,
        /// `async_grant_wait_ms` of the async rows (default: the config's; 0: grants off).
        #[arg(long)]
        grant_wait_ms: Option<u32>,
        /// Print every measured update: when it ended, its steps and time, its batches' lags.
        #[arg(long)]
        trace: bool,
        /// `max_policy_lag` of the async rows (default: the config's).
        #[arg(long)]
        max_policy_lag: Option<u64>,
        /// Where the synthetic actors run: `process` (a child process, as a cluster's actors
        /// are elsewhere) or `inline` (in this process, beside the learner).
        #[arg(long, default_value = "process")]
        fleet: String,
        /// Niceness of the fleet's process (19: the learner keeps its cores; 0: equal share).
        #[arg(long, default_value_t = 19, allow_negative_numbers = true)]
        fleet_nice: i32,
        /// `ppo.batch_steps`, a multiple of the preset's 256-row minibatch (default: the
        /// preset's 4096): a larger update per version, at the same cost per sample.
        #[arg(long)]
        batch_steps: Option<u32>,
        /// `async_update_growth` of the async rows (default: the config's; 1: every update
        /// `batch_steps`).
        #[arg(long)]
        update_growth: Option<u32>,
    },
    /// `bench cluster`'s synthetic actors, run as its child process: registers them, prints
    /// `ready`, uploads until stdin closes, then prints the weight receipts they saw.
    #[command(hide = true)]
    Fleet {
        #[arg(long)]
        learner: String,
        /// The config (TOML) of the learner the actors feed.
        #[arg(long)]
        config: std::path::PathBuf,
        #[arg(long)]
        actors: usize,
        #[arg(long, default_value_t = 0)]
        first_seed: u64,
        #[arg(long)]
        env_rate: f64,
    },
    /// A learner process (async, a checkpoint every update) fed by synthetic actors; RSS,
    /// open files and threads sampled over time, all must stay flat (default 30 minutes).
    Soak {
        #[arg(long, default_value_t = 1800.0)]
        seconds: f64,
        /// Seconds between samples.
        #[arg(long, default_value_t = 60.0)]
        sample_seconds: f64,
        /// RSS growth after warm-up, MiB, still called flat.
        #[arg(long, default_value_t = 8.0)]
        rss_slack_mib: f64,
        /// Synthetic actors.
        #[arg(long, default_value_t = 16)]
        actors: usize,
        /// Env steps/s each synthetic actor produces.
        #[arg(long, default_value_t = 3000.0)]
        env_rate: f64,
    },
}

pub async fn run(a: BenchArgs) -> anyhow::Result<()> {
    match a.what {
        Bench::Ppo { threads, minibatch, rounds, order, this_process, jobs } => {
            if jobs {
                return bench::bench_ppo_jobs(minibatch, 100 * rounds.max(1));
            }
            if threads.is_empty() || threads.contains(&0) || rounds == 0 || order.is_empty() {
                anyhow::bail!("bench ppo needs thread counts ≥ 1, --rounds ≥ 1 and at least one --order");
            }
            for o in order {
                bench::bench_ppo(&threads, minibatch, rounds, o)?;
            }
            if this_process { Ok(()) } else { ppo_with_rayon_threads() }
        }
        Bench::Inference { policy } => bench::bench_inference(policy.as_deref()),
        Bench::Ingest { seconds, actors } => bench::bench_ingest(seconds, actors).await,
        Bench::Soak { seconds, sample_seconds, rss_slack_mib, actors, env_rate } => {
            if !(seconds > 0.0 && sample_seconds > 0.0) || actors == 0 {
                anyhow::bail!("bench soak needs positive --seconds and --sample-seconds and at least one actor");
            }
            bench::soak::bench_soak(seconds, actors, sample_seconds, env_rate, rss_slack_mib).await.map(|_| ())
        }
        Bench::Cluster {
            actors,
            threads,
            env_rate,
            updates,
            modes,
            rollouts_per_version,
            grant_wait_ms,
            trace,
            max_policy_lag,
            fleet,
            fleet_nice,
            batch_steps,
            update_growth,
        } => {
            let cores = pushback_common::config::machine_cores();
            if actors.is_empty()
                || actors.contains(&0)
                || threads.is_empty()
                || threads.iter().any(|&t| t == 0 || t > cores)
                || !(env_rate.is_finite() && env_rate > 0.0)
                || updates == 0
            {
                anyhow::bail!(
                    "bench cluster needs actor counts ≥ 1, thread counts in 1..={cores}, a positive --env-rate and --updates ≥ 1"
                );
            }
            let modes = modes
                .iter()
                .map(|m| match m.as_str() {
                    "sync" => Ok(Mode::Sync),
                    "async" => Ok(Mode::Async),
                    other => Err(anyhow::anyhow!("bench cluster --modes takes sync and async, not {other:?}")),
                })
                .collect::<anyhow::Result<Vec<_>>>()?;
            if modes.is_empty() || rollouts_per_version == Some(0) || update_growth == Some(0) {
                anyhow::bail!(
                    "bench cluster needs at least one mode, --rollouts-per-version ≥ 1 and --update-growth ≥ 1"
                );
            }
            let rows = pushback_common::config::Config::preset(Task::Ras).minibatch_rows() as u32;
            if batch_steps.is_some_and(|b| b == 0 || b % rows != 0) {
                anyhow::bail!("bench cluster --batch-steps must be a positive multiple of {rows} (one minibatch)");
            }
            let fleet = match fleet.as_str() {
                "process" if (0..=19).contains(&fleet_nice) => bench::cluster::FleetPlace::Process { nice: fleet_nice },
                "process" => anyhow::bail!("bench cluster --fleet-nice takes 0 to 19, not {fleet_nice}"),
                "inline" => bench::cluster::FleetPlace::Inline,
                other => anyhow::bail!("bench cluster --fleet takes process or inline, not {other:?}"),
            };
            let plan = bench::cluster::ClusterPlan {
                counts: actors,
                threads,
                modes,
                env_rate,
                updates,
                rollouts_per_version,
                grant_wait_ms,
                trace,
                max_policy_lag,
                fleet,
                batch_steps,
                update_growth,
            };
            bench::cluster::bench_cluster(&plan).await
        }
        Bench::Fleet { learner, config, actors, first_seed, env_rate } => {
            bench::fleet::run_fleet(&learner, &config, actors, first_seed, env_rate).await
        }
        Bench::E2e { task, steps } => bench::bench_e2e(task, steps).await,
        Bench::Env { task, sweep } => bench::env::bench_env(task, sweep),
        Bench::Eval => {
            bench::bench_eval();
            Ok(())
        }
    }
}

/// `bench ppo` with one learner thread and candle's per-op parallelism on 2 threads, in a child
/// process of this binary (candle reads RAYON_NUM_THREADS once).
fn ppo_with_rayon_threads() -> anyhow::Result<()> {
    let exe = std::env::current_exe()?;
    let out = std::process::Command::new(&exe)
        .args(["bench", "ppo", "--this-process", "--threads", "1", "--order", "steady"])
        .env("RAYON_NUM_THREADS", "2")
        .output()?;
    if !out.status.success() {
        anyhow::bail!("bench ppo with RAYON_NUM_THREADS=2 failed: {}", String::from_utf8_lossy(&out.stderr).trim());
    }
    print!("{}", String::from_utf8_lossy(&out.stdout));
    Ok(())
}
