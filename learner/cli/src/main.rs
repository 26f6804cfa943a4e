//! `pushback`: everything a person types. See `pushback --help`.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod cmd;

#[derive(Parser, Debug)]
#[command(
    name = "pushback",
    version,
    about = "Pushback: distributed PPO that teaches a simulated biped to survive pushes"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Start here: train push recovery on the local cores, compare it with the walking engine
    /// on pushes from behind, render both.
    #[cfg(feature = "lab")]
    Demo(cmd::demo::DemoArgs),
    /// Single box: a learner plus N local `pushback-actor` processes on 127.0.0.1.
    Local(cmd::local::LocalArgs),
    /// The learner alone (cluster mode); actors connect to it.
    Learner(cmd::learner::LearnerArgs),
    /// Live view of a learner over gRPC.
    Monitor(cmd::monitor::MonitorArgs),
    /// gRPC health check of a learner (exit 0 when serving), for container healthchecks.
    Health(cmd::health::HealthArgs),
    /// Benchmarks that print figures.
    #[cfg(feature = "lab")]
    Bench(cmd::bench::BenchArgs),
    /// An episode as an animated GIF and a PNG filmstrip.
    #[cfg(feature = "lab")]
    Render(cmd::render::RenderArgs),
    /// Mean timesteps per episode under pushes, with 95% bootstrap CIs.
    #[cfg(feature = "lab")]
    Eval(cmd::eval::EvalArgs),
    /// Repeated training sessions with different seeds, one after another.
    #[cfg(feature = "lab")]
    Experiment(cmd::experiment::ExperimentArgs),
    /// Table 1 (Markdown, CSV, JSON) and learning curves (SVG, PNG) from experiments.
    #[cfg(feature = "lab")]
    Report(cmd::report::ReportArgs),
    /// Diagnostics of the walking engine on the simulated robot.
    #[cfg(feature = "lab")]
    Diagnose(cmd::diagnose::DiagnoseArgs),
    /// Imitation learning: two or more experts distilled into one policy (the paper's π_IL).
    #[cfg(feature = "lab")]
    Distill(cmd::distill::DistillArgs),
}

/// mimalloc, not glibc's malloc: candle allocates a buffer for every op's result, and glibc
/// serialised the PPO threads on one arena lock. Its arena cap latches when the first thread
/// allocates, so a learner could not raise it to its thread count after the runtime's threads
/// had started: the head-split update on 2 threads ran no faster than on 1
/// (docs/scaling.md). mimalloc keeps a heap per thread and frees across threads without a lock.
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    // candle re-reads CPU information on every matmul unless the rayon pool size is fixed, and
    // on a 2-core box the actors own the other core. SAFETY: no other thread exists yet.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
    let args = Cli::parse();
    // Docker reads a healthcheck's 1 as unhealthy and reserves 2.
    let failure_code = if matches!(args.command, Command::Health(_)) { 1 } else { 2 };
    // Every command but the cluster learner talks to a person: warnings only by default.
    let quiet_default = !matches!(args.command, Command::Learner(_));
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| if quiet_default { "warn".into() } else { "info".into() }),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let rt = match tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("pushback: cannot start the async runtime: {e}");
            return ExitCode::from(1);
        }
    };
    let result = rt.block_on(async move {
        match args.command {
            #[cfg(feature = "lab")]
            Command::Demo(a) => cmd::demo::run(a).await,
            Command::Local(a) => cmd::local::run(a).await,
            Command::Learner(a) => cmd::learner::run(a).await,
            Command::Monitor(a) => cmd::monitor::run(a).await,
            Command::Health(a) => cmd::health::run(a).await,
            #[cfg(feature = "lab")]
            Command::Bench(a) => cmd::bench::run(a).await,
            #[cfg(feature = "lab")]
            Command::Render(a) => cmd::render::run(a),
            #[cfg(feature = "lab")]
            Command::Eval(a) => cmd::eval::run(a),
            #[cfg(feature = "lab")]
            Command::Experiment(a) => cmd::experiment::run(a).await,
            #[cfg(feature = "lab")]
            Command::Report(a) => cmd::report::run(a),
            #[cfg(feature = "lab")]
            Command::Diagnose(a) => cmd::diagnose::run(a),
            #[cfg(feature = "lab")]
            Command::Distill(a) => cmd::distill::run(a),
        }
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pushback: {e:#}");
            ExitCode::from(failure_code)
        }
    }
}
