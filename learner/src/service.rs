//! The gRPC edge: `Trainer` (actors) and `Monitor` (people, scripts). Proto types stop here:
//! batches become domain [`Batch`]es through `TryFrom`, and every refusal is one precise
//! `Status`.

use crate::admission::{Admission, admit};
use crate::grant::{self, Announce, Told};
use crate::metrics::DropReason;
use crate::shared::{Shared, TrainerMsg};
use pushback_common::ids::ActorId;
use pushback_common::proto::{self, monitor_server::Monitor, trainer_server::Trainer};
use pushback_common::trajectory::Batch;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Instant;
use tokio::sync::mpsc;
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

type Boxed<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send>>;

#[derive(Clone)]
pub struct TrainerSvc(pub Arc<Shared>);

#[derive(Clone)]
pub struct MonitorSvc(pub Arc<Shared>);

impl TrainerSvc {
    /// Checks what needs the learner's state ([`admit`]); a refusal is counted and becomes
    /// one precise `Status`.
    fn check(&self, batch: &Batch) -> Result<(), Status> {
        let s = &self.0;
        let registered_envs = {
            let reg = s.registry.lock().expect("registry lock");
            reg.actors.get(&batch.actor_id).map(|a| a.num_envs as usize)
        };
        // The newest version and its rollout length from one snapshot (the trainer publishes
        // both together).
        let (current_version, current_rollout) = {
            let w = s.weights.borrow();
            let n = if w.n_steps == 0 { s.cfg.ppo.n_steps as usize } else { w.n_steps };
            (w.version.0.max(s.current_version()), n)
        };
        // A batch of the current version has its length; an older one had its own version's
        // (sync drops it as stale, async trains on it within the lag bound at whatever length
        // its weights asked for, which the wire checked the arrays against).
        let rollout_steps = (batch.policy_version.0 == current_version).then_some(current_rollout);
        let rules =
            Admission { spec: &s.spec, spec_hash: s.spec_hash, rollout_steps, current_version, registered_envs };
        admit(batch, &rules).map_err(|r| {
            s.count_drop(r.reason());
            if r.is_precondition() {
                Status::failed_precondition(r.to_string())
            } else {
                Status::invalid_argument(r.to_string())
            }
        })
    }
}

#[tonic::async_trait]
impl Trainer for TrainerSvc {
    async fn get_run_config(
        &self,
        _: Request<proto::GetRunConfigRequest>,
    ) -> Result<Response<proto::RunConfig>, Status> {
        Ok(Response::new(crate::wire::run_config(&self.0.cfg)))
    }

    async fn register(
        &self,
        req: Request<proto::RegisterRequest>,
    ) -> Result<Response<proto::RegisterResponse>, Status> {
        let s = &self.0;
        let req = req.into_inner();
        let spec = req.spec.ok_or_else(|| Status::invalid_argument("register request has no env spec"))?;
        if spec.task != s.spec.task
            || spec.obs_dim as usize != s.spec.obs_dim()
            || spec.act_dim as usize != s.spec.act_dim()
            || spec.spec_hash != s.spec_hash
        {
            return Err(Status::failed_precondition(format!(
                "env spec mismatch: actor runs task {} (obs {}, act {}, hash {:#018x}, build {}), \
                 learner runs task {} (obs {}, act {}, hash {:#018x}, build {})",
                spec.task,
                spec.obs_dim,
                spec.act_dim,
                spec.spec_hash,
                req.build_version,
                s.spec.task,
                s.spec.obs_dim(),
                s.spec.act_dim(),
                s.spec_hash,
                pushback_common::BUILD_VERSION
            )));
        }
        if req.num_envs == 0 {
            return Err(Status::invalid_argument("num_envs must be at least 1"));
        }
        if req.num_envs > s.cfg.learner.max_envs_per_actor {
            return Err(Status::resource_exhausted(format!(
                "{} envs requested, at most {} per actor (learner.max_envs_per_actor)",
                req.num_envs, s.cfg.learner.max_envs_per_actor
            )));
        }
        let id = {
            let mut reg = s.registry.lock().expect("registry lock");
            reg.prune_unsubscribed();
            if reg.actors.len() >= s.cfg.learner.max_actors as usize {
                return Err(Status::resource_exhausted(format!(
                    "{} actors registered, the limit (learner.max_actors); retry when one leaves",
                    reg.actors.len()
                )));
            }
            reg.add(req.num_envs)
        };
        tracing::info!(actor_id = id.0, num_envs = req.num_envs, build = %req.build_version, "actor registered");
        Ok(Response::new(proto::RegisterResponse {
            actor_id: id.0,
            config: Some(crate::wire::run_config(&s.cfg)),
            policy_version: s.current_version(),
        }))
    }

    async fn upload_trajectories(
        &self,
        req: Request<Streaming<proto::TrajectoryBatch>>,
    ) -> Result<Response<proto::UploadSummary>, Status> {
        let mut stream = req.into_inner();
        let mut summary = proto::UploadSummary::default();
        loop {
            let msg = match stream.message().await {
                Ok(Some(m)) => m,
                Ok(None) => break,
                // tonic reports a message over the decoding limit as OUT_OF_RANGE; to the
                // sender it is a limit it ran into, which gRPC spells RESOURCE_EXHAUSTED.
                Err(status) if status.code() == tonic::Code::OutOfRange => {
                    self.0.count_drop(DropReason::TooLarge);
                    return Err(Status::resource_exhausted(format!(
                        "batch exceeds the learner's message limit of {} bytes ({})",
                        self.0.cfg.learner.max_message_bytes,
                        status.message()
                    )));
                }
                Err(status) => {
                    self.0.count_drop(DropReason::Transport);
                    return Err(status);
                }
            };
            let (actor_id, rate) = (msg.actor_id, msg.env_steps_per_second);
            let batch = Batch::try_from(msg).map_err(|e| {
                self.0.count_drop(DropReason::Invalid);
                Status::invalid_argument(format!("invalid batch: {e}"))
            })?;
            self.check(&batch)?;
            if rate.is_finite() && rate > 0.0 {
                self.0.prom.actor_rate(actor_id, rate);
            }
            let steps = batch.steps() as u64;
            // Backpressure: the stream stalls while the queue is full; past `queue_wait_s` the
            // batch is dropped (counted) and the stream goes on, so memory stays bounded by the
            // queue plus one batch per open upload.
            match self
                .0
                .to_trainer
                .send_timeout(TrainerMsg::Batch(Box::new(batch), Instant::now()), self.0.queue_wait)
                .await
            {
                Ok(()) => {
                    summary.batches_accepted += 1;
                    summary.steps_accepted += steps;
                }
                Err(mpsc::error::SendTimeoutError::Timeout(_)) => {
                    self.0.count_drop(DropReason::QueueFull);
                    tracing::debug!("trainer queue full; dropped a batch");
                }
                Err(mpsc::error::SendTimeoutError::Closed(_)) => {
                    return Err(Status::unavailable("the learner is shutting down"));
                }
            }
        }
        Ok(Response::new(summary))
    }

    async fn get_weights(
        &self,
        req: Request<proto::GetWeightsRequest>,
    ) -> Result<Response<proto::WeightsUpdate>, Status> {
        let id = ActorId(req.into_inner().actor_id);
        if !self.0.registry.lock().expect("registry lock").actors.contains_key(&id) {
            return Err(Status::failed_precondition(format!("{id} is not registered; register first")));
        }
        let w = self.0.weights.borrow().clone();
        if !w.published() {
            return Err(Status::unavailable("the learner has not published its first weights yet; retry"));
        }
        Ok(Response::new(proto::WeightsUpdate::from(&*w)))
    }

    type SubscribeWeightsStream = ReceiverStream<Result<proto::WeightsUpdate, Status>>;

    async fn subscribe_weights(
        &self,
        req: Request<proto::SubscribeWeightsRequest>,
    ) -> Result<Response<Self::SubscribeWeightsStream>, Status> {
        let id = ActorId(req.into_inner().actor_id);
        let shared = self.0.clone();
        {
            let mut reg = shared.registry.lock().expect("registry lock");
            let Some(a) = reg.actors.get_mut(&id) else {
                return Err(Status::failed_precondition(format!("{id} is not registered; register first")));
            };
            a.subscriptions += 1;
        }
        let (tx, rx) = mpsc::channel(2);
        let mut weights = shared.weights.subscribe();
        let quiet = grant::quiet_interval(shared.cfg.async_grant_wait_ms);
        tokio::spawn(async move {
            let mut told = None;
            loop {
                let w = weights.borrow_and_update().clone();
                let done = w.training_done;
                let not_granted = w.granted.as_ref().is_some_and(|g| !g.contains(&id));
                let when = grant::announce(told, w.version, !not_granted || done, quiet, Instant::now());
                if !w.published() || when != Announce::Now {
                    // Before the trainer's first weights, or a version held back: wait for
                    // the next one (or the end of the quiet interval).
                    let quiet_ends = async {
                        match when {
                            Announce::Hold(Some(t)) if w.published() => {
                                tokio::time::sleep_until(tokio::time::Instant::from_std(t)).await
                            }
                            _ => std::future::pending().await,
                        }
                    };
                    tokio::select! {
                        changed = weights.changed() => if changed.is_err() { break },
                        _ = quiet_ends => {}
                        _ = tx.closed() => break,
                    }
                    continue;
                }
                let mut update = proto::WeightsUpdate::from(&*w);
                update.not_granted = not_granted;
                // An actor not granted does not roll out under these weights: at 256 actors
                // sending them anyway was ~16x the bytes that are used (docs/scaling.md).
                if update.not_granted && !done {
                    update.safetensors = Default::default();
                    update.weights_omitted = true;
                }
                if tx.send(Ok(update)).await.is_err() || done {
                    break;
                }
                told = Some(Told { version: w.version, at: Instant::now(), granted: !not_granted });
                tokio::select! {
                    changed = weights.changed() => if changed.is_err() { break },
                    _ = tx.closed() => break,
                }
            }
            let gone = {
                let mut reg = shared.registry.lock().expect("registry lock");
                match reg.actors.get_mut(&id) {
                    Some(a) if a.subscriptions <= 1 => {
                        reg.actors.remove(&id);
                        true
                    }
                    Some(a) => {
                        a.subscriptions -= 1;
                        false
                    }
                    None => false,
                }
            };
            if gone {
                tracing::info!(actor_id = id.0, "actor left");
                shared.prom.actor_left(id.0);
                let _ = shared.to_trainer.send(TrainerMsg::ActorLeft(id)).await;
            }
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}

#[tonic::async_trait]
impl Monitor for MonitorSvc {
    async fn status(&self, _: Request<proto::StatusRequest>) -> Result<Response<proto::StatusSnapshot>, Status> {
        Ok(Response::new(crate::wire::status_snapshot(&self.0)))
    }

    type WatchStream = Boxed<proto::UpdateMetrics>;

    async fn watch(&self, _: Request<proto::WatchRequest>) -> Result<Response<Self::WatchStream>, Status> {
        let mut rx = self.0.metrics.subscribe();
        let mut done = self.0.done.subscribe();
        let (tx, out) = mpsc::channel(16);
        tokio::spawn(async move {
            loop {
                // The stream ends when training is done (after the last update), so watchers
                // exit cleanly instead of waiting on a learner that has nothing more to say.
                let m = tokio::select! {
                    biased;
                    m = rx.recv() => m,
                    _ = done.wait_for(|d| *d) => break,
                };
                let m = match m {
                    Ok(m) => m,
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => continue,
                    Err(tokio::sync::broadcast::error::RecvError::Closed) => break,
                };
                if tx.send(Ok(proto::UpdateMetrics::from(&*m))).await.is_err() {
                    break;
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(out))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shared::{SharedInit, Weights};
    use pushback_common::config::Config;
    use pushback_common::env::spec_for;
    use pushback_common::ids::PolicyVersion;
    use pushback_common::task::Task;
    use std::time::Duration;
    use tokio_stream::StreamExt;

    /// A subscriber that comes before the trainer's first weights (a slow `--init-from`, a
    /// big policy) must get those weights, never the channel's empty placeholder.
    #[tokio::test]
    async fn a_subscriber_before_the_first_weights_waits_for_them() {
        let cfg = Config::preset(Task::Cartpole);
        let spec = spec_for(cfg.task, &cfg.env);
        let init = SharedInit { cfg, spec, min_actors: 1, version: 0, timesteps: 0, first_actor_id: 0 };
        let (shared, _trainer) = Shared::new(init);
        let id = shared.registry.lock().expect("registry lock").add(2);
        let svc = TrainerSvc(shared.clone());
        let get = || svc.get_weights(Request::new(proto::GetWeightsRequest { actor_id: id.0 }));
        let early = get().await.expect_err("weights before the trainer published any");
        assert_eq!(early.code(), tonic::Code::Unavailable, "{early}");
        let req = Request::new(proto::SubscribeWeightsRequest { actor_id: id.0 });
        let mut stream = svc.subscribe_weights(req).await.expect("subscribe").into_inner();
        let waited = tokio::time::timeout(Duration::from_millis(300), stream.next()).await;
        assert!(waited.is_err(), "the stream sent {waited:?} before any weights were published");

        let bytes = bytes::Bytes::from_static(b"first weights");
        let first = Weights { version: PolicyVersion(0), safetensors: bytes.clone(), ..Default::default() };
        shared.weights.send_replace(Arc::new(first));
        let sent = tokio::time::timeout(Duration::from_secs(10), stream.next()).await;
        let sent = sent.expect("no weights 10 s after the first publish").expect("stream open").expect("weights");
        assert_eq!((sent.policy_version, &sent.safetensors), (0, &bytes));
        assert_eq!(get().await.expect("weights after the publish").into_inner().safetensors, bytes);
    }
}
