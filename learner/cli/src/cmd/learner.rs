//! `pushback learner`: the learner alone, for a cluster. It resumes from the newest complete
//! checkpoint in its run directory automatically, so a restarted container continues. Every
//! flag has an environment variable, so a compose file can configure it without a shell.

use super::ConfigArgs;
use anyhow::{Context, bail};
use clap::Args;
use pushback_common::net::Token;
use pushback_learner::auth::{Security, TlsIdentity};
use pushback_learner::run_dir::RunDir;
use pushback_learner::server::{Ended, Learner, LearnerOptions, ResumePolicy};
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct LearnerArgs {
    /// Address to bind. Loopback unless told otherwise (0.0.0.0:50051 in a container on its
    /// private network); port 0 picks a free port.
    #[arg(long, env = "PUSHBACK_LISTEN", default_value = "127.0.0.1:50051")]
    pub listen: SocketAddr,
    /// Run directory (config, logs, checkpoints).
    #[arg(long, env = "PUSHBACK_RUN")]
    pub run: PathBuf,
    /// Sync mode: no update before this many actors are live.
    #[arg(long, env = "PUSHBACK_MIN_ACTORS", default_value_t = 1)]
    pub min_actors: usize,
    /// File with the shared token every Trainer RPC must present (else the PUSHBACK_TOKEN
    /// variable; neither: no token is required).
    #[arg(long, env = "PUSHBACK_TOKEN_FILE")]
    pub token_file: Option<PathBuf>,
    /// Let Monitor RPCs (read-only) through without the token.
    #[arg(long, env = "PUSHBACK_OPEN_MONITOR")]
    pub open_monitor: bool,
    /// PEM certificate chain: serve TLS (clients use https:// and --tls-ca).
    #[arg(long, env = "PUSHBACK_TLS_CERT", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// PEM private key of --tls-cert.
    #[arg(long, env = "PUSHBACK_TLS_KEY", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Serve Prometheus metrics at http://ADDR/metrics (off unless given; the flag alone binds
    /// 127.0.0.1:9464).
    #[arg(long, env = "PUSHBACK_METRICS_LISTEN", num_args = 0..=1, default_missing_value = super::METRICS_DEFAULT)]
    pub metrics_listen: Option<SocketAddr>,
    /// Start over even if the run directory holds a run: its config, checkpoints and logs are
    /// moved into `aside-<UTC stamp>/` inside it first (without it the learner resumes, and
    /// refuses checkpoints it cannot load).
    #[arg(long, env = "PUSHBACK_FRESH")]
    pub fresh: bool,
    #[command(flatten)]
    pub config: ConfigArgs,
}

impl LearnerArgs {
    fn security(&self) -> anyhow::Result<Security> {
        let token = Token::resolve(self.token_file.as_deref()).map_err(anyhow::Error::msg)?;
        let tls = match (&self.tls_cert, &self.tls_key) {
            (Some(c), Some(k)) => Some(TlsIdentity {
                cert_pem: std::fs::read(c).with_context(|| format!("reading --tls-cert {}", c.display()))?,
                key_pem: std::fs::read(k).with_context(|| format!("reading --tls-key {}", k.display()))?,
            }),
            _ => None,
        };
        if token.is_none() && !self.listen.ip().is_loopback() {
            tracing::warn!(listen = %self.listen, "listening beyond loopback without a token: anyone who can reach it may train");
        }
        Ok(Security { token, open_monitor: self.open_monitor, tls })
    }
}

pub async fn run(a: LearnerArgs) -> anyhow::Result<()> {
    let security = a.security()?;
    let run = RunDir::new(&a.run);
    let saved = run.config_file();
    let base = (run.started() && !a.fresh && a.config.preset.config.is_none()).then_some(saved.as_path());
    let cfg = a.config.resolve(base)?;
    let learner = Learner::start(LearnerOptions {
        cfg,
        run_dir: run.clone(),
        listen: a.listen,
        min_actors: a.min_actors,
        local_actors: 0,
        resume: if a.fresh { ResumePolicy::Fresh } else { ResumePolicy::Auto },
        security,
        init_from: a.config.init_from.clone(),
        metrics_listen: a.metrics_listen,
    })
    .await?;
    // One line on stdout that scripts (and the integration tests) read for the address.
    println!("pushback learner listening on {}", learner.url());
    std::io::stdout().flush().ok();
    std::fs::write(run.learner_addr(), learner.url()).context("writing learner.addr")?;
    let ended = learner.run_until_done().await?;
    match ended {
        Ended::Done => tracing::info!("training done; shutting down"),
        Ended::Interrupted => tracing::info!("interrupted or terminated; writing a checkpoint"),
        Ended::TrainerFailed => {}
    }
    let stopped = learner.stop().await;
    // The trainer thread ended without finishing (a failed update or checkpoint): exit
    // non-zero so a supervisor restarts the learner from its last checkpoint.
    if ended == Ended::TrainerFailed {
        stopped?;
        bail!("the trainer stopped before training was done");
    }
    stopped
}
