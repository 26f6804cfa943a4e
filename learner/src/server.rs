//! Starting and stopping a learner: run directory, resume, gRPC server (Trainer, Monitor,
//! health, reflection) and the trainer thread.

use crate::auth::{RequireToken, Security};
use crate::checkpoint;
use crate::core::LearnerCore;
use crate::ppo::Ppo;
pub use crate::run_dir::ResumePolicy;
use crate::run_dir::RunDir;
use crate::run_policy::RunPolicy;
use crate::runlog::{self, CsvLog};
use crate::service::{MonitorSvc, TrainerSvc};
use crate::shared::{Shared, SharedInit, TrainerMsg};
use crate::trainer::Trainer;
use anyhow::{Context, bail};
use pushback_common::config::{Config, InitFrom};
use pushback_common::env::spec_for;
use pushback_common::ids::PolicyVersion;
use pushback_common::policy::PolicySpec;
use pushback_common::proto::{self, monitor_server::MonitorServer, trainer_server::TrainerServer};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::oneshot;

pub struct LearnerOptions {
    pub cfg: Config,
    pub run_dir: RunDir,
    pub listen: SocketAddr,
    /// Sync mode does not update before this many actors are live (unless the timeout fires).
    pub min_actors: usize,
    /// Actor processes on this machine (a local session's); an unset `learner.threads` leaves
    /// them a core each.
    pub local_actors: u32,
    pub resume: ResumePolicy,
    /// Token and TLS of the listener (none: open, plain; fine on loopback).
    pub security: Security,
    /// A fresh run starts from this run's newest policy (weights and observation statistics;
    /// see [`warm_start`]). Ignored when the run resumes its own checkpoint.
    pub init_from: Option<PathBuf>,
    /// Serve Prometheus `/metrics` here (HTTP/1.1, its own port); `None`: off.
    pub metrics_listen: Option<SocketAddr>,
}

/// A fresh trainer for `cfg` whose policy weights and observation statistics come from the
/// newest checkpoint of the run in `src`. Timesteps, policy version, learning-rate schedule,
/// Adam's moments and the reward statistics start afresh: the moments and step count belong to
/// the old task's gradients and its annealed schedule, so carrying them over would scale the
/// first fine-tuning steps by another task's statistics. Observation, action and hidden sizes
/// must match; anything else is refused with a sentence.
pub fn warm_start(src: &Path, pspec: PolicySpec, cfg: &Config) -> anyhow::Result<(Ppo, InitFrom)> {
    let src_cfg = RunDir::new(src).load_config(cfg.task).with_context(|| format!("--init-from {}", src.display()))?;
    let policy = RunPolicy::load(src).with_context(|| format!("--init-from {}", src.display()))?;
    let have = policy.snapshot.params.spec;
    if have != pspec {
        bail!(
            "--init-from {}: its policy has obs {} / act {} / hidden {}, this run needs obs {} / act {} / hidden {}; \
             warm starts need the same sizes",
            src.display(),
            have.obs_dim,
            have.act_dim,
            have.hidden,
            pspec.obs_dim,
            pspec.act_dim,
            pspec.hidden
        );
    }
    let ppo = Ppo::warm_start(&policy.snapshot.params, policy.snapshot.obs_norm.clone(), cfg.ppo.clone())
        .context("building the warm-started policy")?;
    let from = InitFrom {
        run: src.display().to_string(),
        task: src_cfg.task,
        policy_version: policy.manifest.policy_version,
        timesteps: policy.manifest.timesteps,
    };
    Ok((ppo, from))
}

/// How [`Learner::run_until_done`] ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ended {
    /// The step budget was reached and the final checkpoint written.
    Done,
    /// Ctrl-C or SIGTERM: [`Learner::stop`] writes a checkpoint.
    Interrupted,
    /// The trainer thread ended before the budget (its error comes from [`Learner::stop`]).
    TrainerFailed,
}

pub struct Learner {
    pub addr: SocketAddr,
    /// Threads each PPO update runs on.
    threads: usize,
    tls: bool,
    pub shared: Arc<Shared>,
    /// Where `/metrics` is served, if it is.
    pub metrics_addr: Option<SocketAddr>,
    metrics: Option<tokio::task::JoinHandle<()>>,
    server: Option<tokio::task::JoinHandle<Result<(), tonic::transport::Error>>>,
    trainer: Option<std::thread::JoinHandle<anyhow::Result<()>>>,
    shutdown: Option<oneshot::Sender<()>>,
    /// Held for the learner's life: one learner per run directory.
    _lock: crate::run_lock::RunLock,
}

impl Learner {
    pub async fn start(opts: LearnerOptions) -> anyhow::Result<Learner> {
        let LearnerOptions {
            mut cfg,
            run_dir,
            listen,
            min_actors,
            local_actors,
            resume,
            security,
            init_from,
            metrics_listen,
        } = opts;
        cfg.validate().context("invalid config")?;
        let ckpt_dir = run_dir.checkpoints();
        std::fs::create_dir_all(&ckpt_dir)
            .with_context(|| format!("creating run directory {}", run_dir.path().display()))?;
        let lock = crate::run_lock::RunLock::acquire(run_dir.path())?;
        if resume == ResumePolicy::Fresh
            && let Some(aside) = run_dir.set_aside()?
        {
            tracing::warn!(to = %aside.display(), "--fresh: moved the previous run aside");
        }
        std::fs::create_dir_all(&ckpt_dir).with_context(|| format!("creating {}", ckpt_dir.display()))?;
        let stale = checkpoint::remove_stale_temps(&ckpt_dir)
            + checkpoint::remove_stale_temps(run_dir.path())
            + checkpoint::remove_stale_temps(&run_dir.tensorboard());
        if stale > 0 {
            tracing::info!(files = stale, "removed temp files of interrupted writes");
        }
        let spec = spec_for(cfg.task, &cfg.env);
        let spec_hash = spec.hash();
        let pspec = PolicySpec { obs_dim: spec.obs_dim(), act_dim: spec.act_dim(), hidden: cfg.ppo.hidden as usize };

        let mut restored_curriculum = None;
        let core = match (checkpoint::load_latest(&ckpt_dir), resume) {
            (Ok((m, bag)), ResumePolicy::Auto | ResumePolicy::Require) => {
                restored_curriculum = m.curriculum;
                if m.spec_hash != spec_hash || m.task != cfg.task {
                    bail!(
                        "checkpoint {} is for task {} (spec hash {:#x}), this run is task {} (spec hash {spec_hash:#x})",
                        m.policy_version,
                        m.task,
                        m.spec_hash,
                        cfg.task
                    );
                }
                let ppo = Ppo::from_state(&bag, cfg.ppo.clone()).context("loading checkpoint tensors")?;
                tracing::info!(version = m.policy_version, timesteps = m.timesteps, "resuming from checkpoint");
                LearnerCore::resumed(cfg.clone(), ppo, PolicyVersion(m.policy_version), m.timesteps, m.iteration)
            }
            (Ok((m, _)), ResumePolicy::Refuse | ResumePolicy::Fresh) => bail!(
                "{} already holds a checkpoint (policy version {}); pass --resume {} to continue it, --fresh to start over (the old run is moved aside) or choose another --run",
                run_dir.path().display(),
                m.policy_version,
                run_dir.path().display()
            ),
            // Checkpoints that exist but do not load are never silently replaced by a fresh run.
            (Err(e @ (checkpoint::CheckpointError::NoneLoads { .. } | checkpoint::CheckpointError::Io { .. })), _) => {
                return Err(e.into());
            }
            (Err(_), ResumePolicy::Require) => {
                bail!("--resume {}: no complete checkpoint in {}", run_dir.path().display(), ckpt_dir.display())
            }
            (Err(_), _) => match &init_from {
                Some(src) => {
                    let (ppo, from) = warm_start(src, pspec, &cfg)?;
                    tracing::info!(from = %src.display(), version = from.policy_version, "warm start");
                    cfg.init_from = Some(from);
                    LearnerCore::resumed(cfg.clone(), ppo, PolicyVersion(0), 0, 0)
                }
                None => LearnerCore::new(cfg.clone(), pspec).context("initialising the policy")?,
            },
        };
        let mut core = core;
        core.curriculum = crate::curriculum::Curriculum::for_run(&cfg, restored_curriculum);
        if let Some(c) = &core.curriculum {
            tracing::info!(speed = c.speed(), "push curriculum on");
        }
        // Rows logged after the checkpoint (all of them when none was written yet, e.g. a kill
        // before the first) describe updates and episodes this model never had: drop them so
        // the logs stay strictly increasing.
        let iteration = core.iteration as f64;
        let progress = runlog::truncate_log(&run_dir.progress(), "iteration", |i| i <= iteration)
            .context("truncating progress.csv to the checkpoint")?;
        let ts = core.timesteps as f64;
        let episodes = runlog::truncate_log(&run_dir.episodes(), "timesteps", |t| t < ts)
            .context("truncating episodes.csv to the checkpoint")?;
        if progress + episodes > 0 {
            tracing::info!(progress, episodes, "dropped log rows written after the checkpoint");
        }
        let threads = cfg.learner.resolved_threads(local_actors);
        core.ppo.set_threads(threads);
        tracing::info!(threads, explicit = cfg.learner.threads.is_some(), "PPO update threads");
        // Events past the checkpoint (all of them on a fresh start) go, as the CSV rows did.
        let (tb, tb_dropped) = crate::tensorboard::EventLog::open(&run_dir.tensorboard(), core.timesteps)
            .context("opening the TensorBoard event file")?;
        if tb_dropped > 0 {
            tracing::info!(events = tb_dropped, "dropped TensorBoard events written after the checkpoint");
        }
        record_config(&run_dir, &cfg)?;
        tracing::info!(config = %cfg.to_toml(), "resolved config");

        let listener = tokio::net::TcpListener::bind(listen).await.with_context(|| format!("binding {listen}"))?;
        let addr = listener.local_addr()?;
        let (shared, rx) = Shared::new(SharedInit {
            cfg,
            spec,
            min_actors,
            version: core.version.0,
            timesteps: core.timesteps,
            first_actor_id: core.iteration * 1_000_000,
        });
        let trainer = Trainer {
            core,
            shared: shared.clone(),
            rx,
            handle: tokio::runtime::Handle::current(),
            checkpoint_dir: ckpt_dir,
            progress: CsvLog::open(&run_dir.progress(), &crate::metrics::csv_header())?,
            episodes: CsvLog::open(&run_dir.episodes(), runlog::EPISODE_COLUMNS)?,
            tb,
            grants: Default::default(),
            pace: Default::default(),
        };
        let trainer = std::thread::Builder::new().name("trainer".into()).spawn(move || trainer.run())?;

        let tls = security.tls.is_some();
        let (server, shutdown_tx) = spawn_grpc(shared.clone(), listener, &security).await?;
        tracing::info!(%addr, tls, token = security.token.is_some(), "learner listening");
        let (metrics_addr, metrics) = match metrics_listen {
            Some(at) => {
                let l = tokio::net::TcpListener::bind(at)
                    .await
                    .with_context(|| format!("binding --metrics-listen {at}"))?;
                let at = l.local_addr()?;
                tracing::info!(addr = %at, "Prometheus metrics at http://{at}/metrics");
                let source = shared.clone();
                let exposition: crate::prometheus::Exposition = Arc::new(move || source.prometheus_text());
                (Some(at), Some(tokio::spawn(crate::prometheus::serve(l, exposition))))
            }
            None => (None, None),
        };
        shared.prom.learner_threads.set(threads as i64);
        Ok(Learner {
            addr,
            threads,
            tls,
            shared,
            metrics_addr,
            metrics,
            server: Some(server),
            trainer: Some(trainer),
            shutdown: Some(shutdown_tx),
            _lock: lock,
        })
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    pub fn url(&self) -> String {
        format!("{}://{}", if self.tls { "https" } else { "http" }, self.addr)
    }

    /// Serves until the step budget is reached (then waits, bounded, for the actors to see
    /// it), Ctrl-C or SIGTERM arrives, or the trainer thread ends without finishing (a failed
    /// update or checkpoint). Does not stop the learner: [`Learner::stop`] does.
    pub async fn run_until_done(&self) -> anyhow::Result<Ended> {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
        let trainer_ended = async {
            while !self.trainer_finished() {
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        };
        Ok(tokio::select! {
            // Done first: a trainer that finished also ends its thread, and that is no failure.
            biased;
            _ = self.wait_done() => {
                self.wait_actors_gone(Duration::from_secs(10)).await;
                Ended::Done
            }
            _ = trainer_ended => if *self.shared.done.borrow() { Ended::Done } else { Ended::TrainerFailed },
            _ = tokio::signal::ctrl_c() => Ended::Interrupted,
            _ = term.recv() => Ended::Interrupted,
        })
    }

    /// Resolves once the step budget is reached and the final checkpoint is written.
    pub async fn wait_done(&self) {
        let mut rx = self.shared.done.subscribe();
        let _ = rx.wait_for(|d| *d).await;
    }

    /// Waits (bounded) until no actor is subscribed, so actors see `training_done` before the
    /// server goes away.
    pub async fn wait_actors_gone(&self, limit: Duration) {
        let deadline = Instant::now() + limit;
        while !self.shared.live_actors().is_empty() && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// Stops training (writing a checkpoint unless training already finished) and the server.
    pub async fn stop(mut self) -> anyhow::Result<()> {
        if let Some(trainer) = self.trainer.take() {
            if !trainer.is_finished() {
                let (tx, rx) = oneshot::channel();
                if self.shared.to_trainer.send(TrainerMsg::Stop(tx)).await.is_ok() {
                    let _ = rx.await;
                }
            }
            let r = tokio::task::spawn_blocking(move || trainer.join()).await?;
            match r {
                Ok(res) => res?,
                Err(_) => bail!("the trainer thread panicked"),
            }
        }
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        if let Some(m) = self.metrics.take() {
            m.abort();
        }
        if let Some(mut server) = self.server.take() {
            // Open streams (weights, monitor) would hold a graceful shutdown forever.
            match tokio::time::timeout(Duration::from_secs(2), &mut server).await {
                Ok(r) => r?.context("gRPC server")?,
                Err(_) => {
                    tracing::debug!("server shutdown timed out; dropping open streams");
                    server.abort();
                }
            }
        }
        Ok(())
    }

    /// True if the trainer thread ended (done, stopped, or failed).
    pub fn trainer_finished(&self) -> bool {
        self.trainer.as_ref().is_none_or(|t| t.is_finished())
    }
}

/// `config.toml` is the config the run started with, written once (durably); a resume whose
/// resolved config differs logs each changed key instead of rewriting it.
fn record_config(run_dir: &RunDir, cfg: &Config) -> anyhow::Result<()> {
    let path = run_dir.config_file();
    if !run_dir.started() {
        return crate::durable::write_atomic(&path, cfg.to_toml().as_bytes())
            .with_context(|| format!("writing {}", path.display()));
    }
    let saved = run_dir.load_config(cfg.task)?;
    let changes = pushback_common::config::diff(&saved, cfg);
    if !changes.is_empty() {
        tracing::warn!(
            file = %path.display(),
            changes = %changes.join("; "),
            "this start's config differs from the one the run started with (which stays as it was)"
        );
    }
    Ok(())
}

/// SERVING or NOT_SERVING for the server ("") and both services.
async fn set_health(reporter: &tonic_health::server::HealthReporter, serving: bool) {
    use tonic_health::ServingStatus;
    let status = if serving { ServingStatus::Serving } else { ServingStatus::NotServing };
    reporter.set_service_status("", status).await;
    if serving {
        reporter.set_serving::<TrainerServer<TrainerSvc>>().await;
        reporter.set_serving::<MonitorServer<MonitorSvc>>().await;
    } else {
        reporter.set_not_serving::<TrainerServer<TrainerSvc>>().await;
        reporter.set_not_serving::<MonitorServer<MonitorSvc>>().await;
    }
}

/// Concurrent HTTP/2 streams (RPCs) one gRPC connection may hold open.
pub const MAX_STREAMS_PER_CONNECTION: u32 = 64;
/// A TLS client that has not finished its handshake by then is disconnected.
pub const TLS_HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);

/// Serves Trainer, Monitor, health and reflection on `listener` until the returned sender fires.
pub async fn spawn_grpc(
    shared: Arc<Shared>,
    listener: tokio::net::TcpListener,
    security: &Security,
) -> anyhow::Result<(tokio::task::JoinHandle<Result<(), tonic::transport::Error>>, oneshot::Sender<()>)> {
    let (health_reporter, health) = tonic_health::server::health_reporter();
    // Health follows the trainer's verdict (`Shared::sick`) for the server as a whole and both
    // services; the watching task ends with the learner (the sender lives in `Shared`).
    let mut sick = shared.sick.subscribe();
    set_health(&health_reporter, sick.borrow_and_update().verdict().is_none()).await;
    let reporter = health_reporter.clone();
    tokio::spawn(async move {
        while sick.changed().await.is_ok() {
            let serving = sick.borrow_and_update().verdict().is_none();
            set_health(&reporter, serving).await;
        }
    });
    tokio::spawn(crate::watchdog::watch_for_stalls(Arc::downgrade(&shared)));
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()
        .context("building the reflection service")?;
    let (shutdown_tx, shutdown_rx) = oneshot::channel::<()>();
    let limit = shared.cfg.learner.max_message_bytes;
    let guard = |service, token: &Option<_>| RequireToken {
        token: token.clone(),
        service,
        refused: shared.unauthenticated.clone(),
    };
    let trainer_guard = guard("pushback.v1.Trainer", &security.token);
    let monitor_guard = guard("pushback.v1.Monitor", if security.open_monitor { &None } else { &security.token });
    let mut builder = tonic::transport::Server::builder()
        // Dead peers (a killed container leaves no FIN) are noticed and their streams closed.
        .http2_keepalive_interval(Some(Duration::from_secs(10)))
        .http2_keepalive_timeout(Some(Duration::from_secs(20)))
        // An actor uses two streams, a monitor one per watch: 64 leaves room and bounds what
        // one connection can open (tonic passes no limit to hyper unless told).
        .max_concurrent_streams(Some(MAX_STREAMS_PER_CONNECTION))
        .concurrency_limit_per_connection(MAX_STREAMS_PER_CONNECTION as usize);
    if let Some(id) = &security.tls {
        let identity = tonic::transport::Identity::from_pem(&id.cert_pem, &id.key_pem);
        builder = builder
            .tls_config(tonic::transport::ServerTlsConfig::new().identity(identity).timeout(TLS_HANDSHAKE_TIMEOUT))
            .context("TLS certificate or key")?;
    }
    let router = builder
        .add_service(tonic::service::interceptor::InterceptedService::new(
            TrainerServer::new(TrainerSvc(shared.clone()))
                .max_decoding_message_size(limit)
                .max_encoding_message_size(pushback_common::config::MAX_MESSAGE_BYTES),
            trainer_guard,
        ))
        .add_service(tonic::service::interceptor::InterceptedService::new(
            MonitorServer::new(MonitorSvc(shared.clone())),
            monitor_guard,
        ))
        .add_service(health)
        .add_service(reflection);
    let server = tokio::spawn(router.serve_with_incoming_shutdown(incoming(listener), async {
        let _ = shutdown_rx.await;
    }));
    Ok((server, shutdown_tx))
}

/// The listener's connections with Nagle off: `serve_with_incoming` leaves the builder's
/// TCP_NODELAY unapplied, and a small frame behind an unacknowledged one waited for the
/// peer's delayed ACK, about 40 ms (every row of `bench cluster` had a 45-58 ms weight
/// broadcast tail, and a sync round waits for its last actor).
fn incoming(listener: tokio::net::TcpListener) -> tonic::transport::server::TcpIncoming {
    tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true))
}

#[cfg(test)]
mod tests {
    use tokio_stream::StreamExt;

    #[tokio::test]
    async fn accepted_connections_have_nagle_off() {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let mut incoming = super::incoming(listener);
        let client = tokio::net::TcpStream::connect(addr).await.unwrap();
        let accepted = incoming.next().await.expect("a connection").unwrap();
        assert!(accepted.nodelay().unwrap(), "the learner's side of a connection delays small frames");
        drop(client);
    }
}
