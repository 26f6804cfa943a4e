//! `pushback-actor`: one actor process. It asks the learner what to run, steps K envs with the
//! current policy, streams batches, and hot-swaps weights between batches.

use clap::Parser;
use pushback_actor::client::{ActorOptions, Exit, run_until_signal};
use pushback_common::connect_args::ConnectArgs;
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(name = "pushback-actor", version, about = "Pushback actor: steps envs and streams trajectories to a learner")]
struct Args {
    /// Learner URL, e.g. http://127.0.0.1:50051 (https:// with --tls-ca for TLS).
    #[arg(long, env = "PUSHBACK_LEARNER")]
    learner: String,
    #[command(flatten)]
    connect: ConnectArgs,
    /// Envs in this process (default: the learner's envs_per_actor).
    #[arg(long, env = "PUSHBACK_ENVS")]
    envs: Option<u32>,
    /// Exit when this process id is gone (set by `pushback local`).
    #[arg(long, hide = true)]
    parent_pid: Option<u32>,
}

fn main() -> ExitCode {
    // candle and rayon read this once; an actor's inference is single-threaded by design.
    // SAFETY: no other thread exists yet.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let args = Args::parse();
    let rt = match tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("pushback-actor: cannot start the async runtime: {e}");
            return ExitCode::from(1);
        }
    };
    let connect = match args.connect.connect(&args.learner) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("pushback-actor: {e:#}");
            return ExitCode::from(2);
        }
    };
    let mut opts = ActorOptions::with_connect(connect);
    opts.envs = args.envs;
    opts.parent_pid = args.parent_pid;
    match rt.block_on(run_until_signal(opts)) {
        Ok(Exit::TrainingDone | Exit::Stopped) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pushback-actor: {e:#}");
            ExitCode::from(2)
        }
    }
}
