//! The actor's side of the wire: run config, registration, weight subscription, batch upload,
//! and reconnection with exponential backoff and jitter.

use anyhow::Context;
use pushback_common::config::EnvConfig;
use pushback_common::config::MAX_MESSAGE_BYTES;
use pushback_common::env::make_env;
use pushback_common::ids::{ActorId, PolicyVersion, Seed};
use pushback_common::net::Connect;
use pushback_common::policy::{InferencePolicy, PolicySnapshot};
use pushback_common::proto::{self, trainer_client::TrainerClient};
use pushback_common::rollout::Rollouts;
use pushback_common::task::Task;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Duration;
use tokio::sync::{mpsc, watch};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Code, Status};

#[derive(Clone, Debug)]
pub struct ActorOptions {
    /// The learner: URL (e.g. `http://127.0.0.1:50051`), token, TLS.
    pub connect: Connect,
    /// Envs to run; `None` takes the learner's `envs_per_actor`.
    pub envs: Option<u32>,
    /// Exit when this process is gone (set by `pushback local`, so no actor outlives it).
    pub parent_pid: Option<u32>,
    /// Backoff bounds.
    pub backoff_initial: Duration,
    pub backoff_max: Duration,
}

impl ActorOptions {
    /// Plain connection to `learner`, no token.
    pub fn new(learner: impl Into<String>) -> Self {
        Self::with_connect(Connect::plain(learner))
    }

    pub fn with_connect(connect: Connect) -> Self {
        ActorOptions {
            connect,
            envs: None,
            parent_pid: None,
            backoff_initial: Duration::from_millis(100),
            backoff_max: Duration::from_secs(5),
        }
    }
}

/// Why the actor stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exit {
    /// The learner reached its step budget.
    TrainingDone,
    /// A stop signal, or the parent process is gone.
    Stopped,
}

/// A session failure: `Retry` reconnects after a backoff, `Fatal` ends the actor.
#[derive(Debug)]
enum Failure {
    Retry(anyhow::Error),
    Fatal(anyhow::Error),
}

impl From<Status> for Failure {
    fn from(s: Status) -> Self {
        Failure::Retry(anyhow::anyhow!("{}: {}", code_name(s.code()), s.message()))
    }
}

/// A refused token cannot start working by itself: the actor ends with a sentence (exit 2)
/// rather than knocking forever; whether to try again is its supervisor's call. Every other
/// refusal is retried.
fn refusal(s: Status) -> Failure {
    if s.code() == Code::Unauthenticated {
        Failure::Fatal(anyhow::anyhow!("the learner refused this actor's credentials: {}", s.message()))
    } else {
        Failure::from(s)
    }
}

fn code_name(c: Code) -> String {
    format!("{c:?}")
}

/// Exponential backoff with full jitter in [½, 1] of the current delay.
struct Backoff {
    next: Duration,
    initial: Duration,
    max: Duration,
    rng: ChaCha8Rng,
}

impl Backoff {
    fn delay(&mut self) -> Duration {
        let d = self.next.mul_f64(self.rng.random_range(0.5..=1.0));
        self.next = (self.next * 2).min(self.max);
        d
    }

    fn reset(&mut self) {
        self.next = self.initial;
    }
}

/// Envs and their episodes survive reconnects as long as the run config does not change.
struct Kept {
    key: (String, String),
    rollouts: Rollouts,
}

pub struct Actor {
    opts: ActorOptions,
    kept: Option<Kept>,
    registered: bool,
}

impl Actor {
    pub fn new(opts: ActorOptions) -> Self {
        Actor { opts, kept: None, registered: false }
    }

    /// Runs until training is done or `stop` turns true. Errors are fatal ones only (e.g. the
    /// learner runs a different env spec); an unreachable learner is retried forever.
    pub async fn run(mut self, mut stop: watch::Receiver<bool>) -> anyhow::Result<Exit> {
        let mut backoff = Backoff {
            next: self.opts.backoff_initial,
            initial: self.opts.backoff_initial,
            max: self.opts.backoff_max,
            rng: ChaCha8Rng::seed_from_u64(u64::from(std::process::id())),
        };
        loop {
            self.registered = false;
            let result = tokio::select! {
                r = self.session() => r,
                _ = stop.wait_for(|s| *s) => return Ok(Exit::Stopped),
            };
            match result {
                Ok(exit) => return Ok(exit),
                Err(Failure::Fatal(e)) => return Err(e),
                Err(Failure::Retry(e)) => {
                    if self.registered {
                        backoff.reset();
                    }
                    if self.parent_gone() {
                        return Ok(Exit::Stopped);
                    }
                    let d = backoff.delay();
                    tracing::warn!(error = %e, retry_in_ms = d.as_millis() as u64, "learner unreachable or refused; retrying");
                    tokio::select! {
                        _ = tokio::time::sleep(d) => {}
                        _ = stop.wait_for(|s| *s) => return Ok(Exit::Stopped),
                    }
                }
            }
        }
    }

    fn parent_gone(&self) -> bool {
        self.opts.parent_pid.is_some_and(|pid| !std::path::Path::new(&format!("/proc/{pid}")).exists())
    }

    async fn session(&mut self) -> Result<Exit, Failure> {
        let endpoint = self.opts.connect.endpoint().map_err(|e| Failure::Fatal(anyhow::anyhow!(e)))?;
        let url = &self.opts.connect.url;
        let channel =
            endpoint.connect().await.map_err(|e| Failure::Retry(anyhow::anyhow!("connecting to {url}: {e}")))?;
        let mut client = TrainerClient::with_interceptor(channel, self.opts.connect.interceptor())
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
            .max_encoding_message_size(MAX_MESSAGE_BYTES);
        let rc = client.get_run_config(proto::GetRunConfigRequest {}).await.map_err(refusal)?.into_inner();
        let task: Task =
            rc.task.parse().map_err(|e: String| Failure::Fatal(anyhow::anyhow!("the learner runs {e}")))?;
        let env_cfg: EnvConfig = toml::from_str(&rc.env_config_toml).map_err(|e| {
            Failure::Fatal(anyhow::anyhow!("the learner's env config does not parse in this build: {e}"))
        })?;
        env_cfg
            .validate()
            .map_err(|e| Failure::Fatal(anyhow::anyhow!("the learner's env config breaks this build's rules: {e}")))?;
        let k = self.opts.envs.unwrap_or(rc.envs_per_actor).max(1);
        let key = (rc.task.clone(), rc.env_config_toml.clone());
        let fresh_envs = match &self.kept {
            Some(kept) if kept.key == key && kept.rollouts.num_envs() == k as usize => None,
            _ => Some((0..k).map(|_| make_env(task, &env_cfg)).collect::<Vec<_>>()),
        };
        let spec = match (&fresh_envs, &self.kept) {
            (Some(envs), _) => envs[0].spec().clone(),
            (None, Some(kept)) => kept.rollouts.spec().clone(),
            (None, None) => unreachable!("fresh envs are built whenever none are kept"),
        };
        let reg = client
            .register(proto::RegisterRequest {
                spec: Some((&spec).into()),
                build_version: pushback_common::BUILD_VERSION.into(),
                num_envs: k,
            })
            .await
            .map_err(|s| match s.code() {
                Code::FailedPrecondition | Code::InvalidArgument => {
                    Failure::Fatal(anyhow::anyhow!("the learner refused registration: {}", s.message()))
                }
                _ => refusal(s),
            })?
            .into_inner();
        let actor = ActorId(reg.actor_id);
        self.registered = true;
        if let Some(envs) = fresh_envs {
            let rollouts = Rollouts::new(envs, Seed(rc.seed).derive(actor.0));
            self.kept = Some(Kept { key, rollouts });
        }
        let _span = tracing::info_span!("rollout", actor_id = actor.0).entered();
        tracing::info!(task = %rc.task, envs = k, sync = rc.sync, "registered");

        let mut weights =
            client.subscribe_weights(proto::SubscribeWeightsRequest { actor_id: actor.0 }).await?.into_inner();
        let (wtx, mut wrx) = mpsc::channel::<Result<Announced, Failure>>(4);
        let forwarder = tokio::spawn(async move {
            loop {
                let item = match weights.message().await {
                    Ok(Some(w)) => decode(w),
                    Ok(None) => Err(Failure::Retry(anyhow::anyhow!("the learner closed the weight stream"))),
                    Err(s) => Err(Failure::from(s)),
                };
                let end = item.is_err();
                if wtx.send(item).await.is_err() || end {
                    break;
                }
            }
        });
        let _guard = AbortOnDrop(forwarder);

        let (btx, brx) = mpsc::channel::<proto::TrajectoryBatch>(1);
        let mut up_client = client.clone();
        let mut upload = tokio::spawn(async move { up_client.upload_trajectories(ReceiverStream::new(brx)).await });
        let _upload_guard = AbortOnDropRef(upload.abort_handle());

        // The newest weights and the rollout length published with them.
        let mut policy: Option<(PolicyVersion, InferencePolicy, usize)> = None;
        let mut last_sent: Option<PolicyVersion> = None;
        // Batches sent under `last_sent`'s version.
        let mut sent_under_last = 0u32;
        // The newest version announced; with async grants its weights are left out when it
        // did not grant this actor a rollout (`withheld`), so it can be newer than `policy`.
        let mut newest: Option<PolicyVersion> = None;
        // Since when this actor has waited for a version that grants it a rollout (at most
        // `async_grant_wait_ms`; each new version starts the wait again).
        let grant_wait = Duration::from_millis(rc.async_grant_wait_ms.into());
        let (mut withheld, mut waiting_since) = (false, None::<tokio::time::Instant>);
        loop {
            // Hot-swap to the newest weights; in sync mode wait for a version newer than the
            // last batch's, in async mode only once `rollouts_per_version` batches went out
            // under it or while not granted, and before the first batch for any version at all.
            loop {
                let must_wait = match (newest, last_sent) {
                    (None, _) => true,
                    (Some(v), Some(sent)) if rc.sync => v <= sent,
                    (Some(v), Some(sent)) => {
                        v <= sent && rc.rollouts_per_version > 0 && sent_under_last >= rc.rollouts_per_version
                    }
                    _ => false,
                };
                let ungranted = !rc.sync && withheld && !grant_wait.is_zero() && newest.is_some();
                let deadline = *waiting_since.get_or_insert_with(tokio::time::Instant::now) + grant_wait;
                if !ungranted {
                    waiting_since = None;
                }
                // Set when the grant wait ran out and the newest weights were fetched whole.
                let mut fetched = false;
                let item = if must_wait || ungranted {
                    tokio::select! {
                        item = wrx.recv() => item,
                        res = &mut upload => return Err(upload_failure(res)),
                        // Granted actors that died must not stall this one for long.
                        _ = tokio::time::sleep_until(deadline), if ungranted && !must_wait => {
                            (withheld, waiting_since) = (false, None);
                            if policy.as_ref().map(|p| p.0) == newest {
                                break;
                            }
                            fetched = true;
                            let w = client.get_weights(proto::GetWeightsRequest { actor_id: actor.0 }).await?;
                            Some(decode(w.into_inner()))
                        }
                    }
                } else {
                    match wrx.try_recv() {
                        Ok(item) => Some(item),
                        Err(mpsc::error::TryRecvError::Empty) => break,
                        Err(mpsc::error::TryRecvError::Disconnected) => None,
                    }
                };
                let Some(item) = item else {
                    return Err(Failure::Retry(anyhow::anyhow!("weight stream ended")));
                };
                let (w, snap) = item?;
                if w.training_done {
                    tracing::info!(version = w.policy_version, "training done");
                    return Ok(Exit::TrainingDone);
                }
                let v = PolicyVersion(w.policy_version);
                if newest.is_none_or(|n| v > n) {
                    newest = Some(v);
                    (withheld, waiting_since) = (w.not_granted && !fetched, None);
                }
                let Some(snap) = snap else {
                    if fetched || grant_wait.is_zero() {
                        return Err(Failure::Retry(anyhow::anyhow!(
                            "weights v{} were left out where this actor needs them",
                            w.policy_version
                        )));
                    }
                    continue;
                };
                if snap.params.spec.obs_dim != spec.obs_dim() || snap.params.spec.act_dim != spec.act_dim() {
                    return Err(Failure::Fatal(anyhow::anyhow!(
                        "weights v{} have shapes that do not fit this env",
                        w.policy_version
                    )));
                }
                if policy.as_ref().is_none_or(|(cur, _, _)| v > *cur) {
                    let n_steps = if w.n_steps == 0 { rc.n_steps } else { w.n_steps } as usize;
                    tracing::info!(version = v.0, n_steps, "weights swapped");
                    policy = Some((v, InferencePolicy::new(snap), n_steps));
                    // The push curriculum's ball speed (0: the env config's), from the next
                    // launch of every env's ball.
                    if w.push_speed != 0.0 {
                        if !(w.push_speed.is_finite() && w.push_speed > 0.0) {
                            return Err(Failure::Fatal(anyhow::anyhow!(
                                "weights v{} carry the push speed {}, not a positive speed",
                                w.policy_version,
                                w.push_speed
                            )));
                        }
                        let kept = self.kept.as_mut().expect("rollouts exist after registration");
                        kept.rollouts.set_push_speed(w.push_speed);
                    }
                }
                if fetched {
                    break;
                }
            }
            let (version, net, n_steps) = policy.as_mut().expect("the wait above ends only with weights");
            let (version, n_steps) = (*version, *n_steps);
            let kept = self.kept.as_mut().expect("rollouts exist after registration");
            let t0 = std::time::Instant::now();
            let batch = tokio::task::block_in_place(|| kept.rollouts.collect(net, n_steps, actor, version));
            let mut msg = proto::TrajectoryBatch::from(batch);
            msg.env_steps_per_second = msg.rewards.len() as f64 / t0.elapsed().as_secs_f64().max(1e-9);
            tokio::select! {
                sent = btx.send(msg) => {
                    if sent.is_err() {
                        return Err(upload_failure((&mut upload).await));
                    }
                }
                res = &mut upload => return Err(upload_failure(res)),
            }
            sent_under_last = if last_sent == Some(version) { sent_under_last + 1 } else { 1 };
            last_sent = Some(version);
        }
    }
}

/// A version as the weight stream announced it: its weights, unless they were left out because
/// it did not grant this actor a rollout.
type Announced = (proto::WeightsUpdate, Option<PolicySnapshot>);

fn decode(w: proto::WeightsUpdate) -> Result<Announced, Failure> {
    let v = w.policy_version;
    if w.weights_omitted {
        if !w.not_granted {
            return Err(Failure::Retry(anyhow::anyhow!(
                "weights v{v} were left out of a version that grants a rollout"
            )));
        }
        return Ok((w, None));
    }
    match PolicySnapshot::from_bytes(&w.safetensors) {
        Ok(snap) => Ok((w, Some(snap))),
        Err(e) => Err(Failure::Retry(anyhow::anyhow!("weights v{v} do not decode: {e}"))),
    }
}

fn upload_failure(
    res: Result<Result<tonic::Response<proto::UploadSummary>, Status>, tokio::task::JoinError>,
) -> Failure {
    match res {
        Ok(Ok(_)) => Failure::Retry(anyhow::anyhow!("the learner ended the upload stream")),
        // Too large for the learner's limit: the next batch has the same size, so stop.
        Ok(Err(s)) if s.code() == Code::ResourceExhausted => {
            Failure::Fatal(anyhow::anyhow!("upload refused: {}", s.message()))
        }
        Ok(Err(s)) => Failure::Retry(anyhow::anyhow!("upload refused: {}: {}", code_name(s.code()), s.message())),
        Err(e) => Failure::Retry(anyhow::Error::new(e).context("upload task")),
    }
}

struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

struct AbortOnDropRef(tokio::task::AbortHandle);

impl Drop for AbortOnDropRef {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// Runs an actor in this process until done; used by the `pushback-actor` binary.
pub async fn run_until_signal(opts: ActorOptions) -> anyhow::Result<Exit> {
    let (stop_tx, stop_rx) = watch::channel(false);
    tokio::spawn(async move {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = async { match term.as_mut() { Some(t) => { t.recv().await; } None => std::future::pending().await } } => {}
        }
        let _ = stop_tx.send(true);
    });
    Actor::new(opts).run(stop_rx).await.context("actor")
}
