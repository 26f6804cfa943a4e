//! State shared by the gRPC handlers and the trainer thread: the actor registry, the current
//! weights (a watch channel every subscriber reads), metrics broadcast, drop counters, status.

use crate::core::LiveActor;
use crate::metrics::{DropCounts, DropReason, UpdateRecord};
use crate::prometheus::{PromMetrics, ReasonLabel};
use pushback_common::config::Config;
use pushback_common::ids::{ActorId, PolicyVersion};
use pushback_common::spec::EnvSpec;
use pushback_common::trajectory::Batch;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio::sync::{broadcast, mpsc, oneshot, watch};

/// What the handlers tell the trainer thread.
pub enum TrainerMsg {
    /// A validated batch and when the service took it (async update sizing measures delivery
    /// to here, not to the trainer, which takes batches only between updates).
    Batch(Box<Batch>, Instant),
    /// An actor's weight stream closed; a sync update may no longer need to wait for it.
    ActorLeft(ActorId),
    /// Save a checkpoint and stop; the reply carries the outcome.
    Stop(oneshot::Sender<anyhow::Result<()>>),
}

#[derive(Clone, Copy, Debug)]
pub struct ActorEntry {
    pub num_envs: u32,
    /// Open weight subscriptions; an actor is live while this is positive.
    pub subscriptions: u32,
    pub registered: Instant,
}

/// A registration that never subscribed to weights within this time is forgotten, so actors
/// that died between the two calls do not hold `max_actors` slots forever.
pub const UNSUBSCRIBED_GRACE: std::time::Duration = std::time::Duration::from_secs(60);

#[derive(Default)]
pub struct Registry {
    next_id: u64,
    pub actors: BTreeMap<ActorId, ActorEntry>,
}

impl Registry {
    pub fn starting_after(last: u64) -> Self {
        Registry { next_id: last, actors: BTreeMap::new() }
    }

    pub fn add(&mut self, num_envs: u32) -> ActorId {
        self.next_id += 1;
        let id = ActorId(self.next_id);
        self.actors.insert(id, ActorEntry { num_envs, subscriptions: 0, registered: Instant::now() });
        id
    }

    /// Forgets registrations older than [`UNSUBSCRIBED_GRACE`] that never subscribed.
    pub fn prune_unsubscribed(&mut self) {
        self.actors.retain(|_, a| a.subscriptions > 0 || a.registered.elapsed() < UNSUBSCRIBED_GRACE);
    }

    pub fn live(&self) -> Vec<LiveActor> {
        self.actors
            .iter()
            .filter(|(_, a)| a.subscriptions > 0)
            .map(|(&id, a)| LiveActor { id, num_envs: a.num_envs as usize })
            .collect()
    }
}

/// The newest published weights, as every subscriber reads them.
#[derive(Clone, Debug, Default)]
pub struct Weights {
    pub version: PolicyVersion,
    pub spec_hash: u64,
    /// safetensors bytes: the policy's tensors and the observation statistics. Empty only in
    /// the placeholder the channel holds until the trainer publishes its first weights.
    pub safetensors: bytes::Bytes,
    /// The run reached its step budget; actors should stop.
    pub training_done: bool,
    /// Steps per env of every batch of this version.
    pub n_steps: usize,
    /// The push curriculum's ball speed for this version's batches (`None`: the config's).
    pub push_speed: Option<f32>,
    /// Async grants: the actors that may start a rollout under this version (`None`: all).
    pub granted: Option<Arc<std::collections::BTreeSet<ActorId>>>,
}

impl Weights {
    /// Whether the trainer published these (the server answers before the trainer thread has
    /// loaded or initialised its policy; a subscriber must not get the empty placeholder).
    pub fn published(&self) -> bool {
        !self.safetensors.is_empty()
    }
}

/// Where training stands, as the trainer last left it.
#[derive(Clone, Debug, Default)]
pub struct Status {
    pub timesteps: u64,
    pub policy_version: u64,
    /// Absent before the first update.
    pub last_update: Option<UpdateRecord>,
    pub training_done: bool,
}

pub struct Shared {
    pub cfg: Config,
    pub spec: EnvSpec,
    pub spec_hash: u64,
    /// The first update waits (up to the sync timeout) for this many live actors.
    pub min_actors: usize,
    pub registry: Mutex<Registry>,
    /// The policy version the trainer last published (what new batches may carry at most).
    pub version: AtomicU64,
    pub weights: watch::Sender<Arc<Weights>>,
    /// One record per PPO update, for watchers and local sessions.
    pub metrics: broadcast::Sender<Arc<UpdateRecord>>,
    pub status: Mutex<Status>,
    pub drops: Mutex<DropCounts>,
    pub to_trainer: mpsc::Sender<TrainerMsg>,
    pub done: watch::Sender<bool>,
    pub started: Instant,
    /// Requests refused by the token check (also exported to Prometheus).
    pub unauthenticated: prometheus_client::metrics::counter::Counter,
    /// What `/metrics` exports.
    pub prom: PromMetrics,
    /// How long an upload waits for room in the full trainer queue before dropping its batch.
    pub queue_wait: std::time::Duration,
    /// What gRPC health reports (`crate::health`).
    pub sick: watch::Sender<crate::health::Sickness>,
    /// When the last update applied (the learner's start before the first).
    pub last_update_at: Mutex<Instant>,
    /// Batches the trainer holds for its next update (set by the trainer).
    pub pending: std::sync::atomic::AtomicUsize,
}

/// What [`Shared::new`] needs.
pub struct SharedInit {
    pub cfg: Config,
    pub spec: EnvSpec,
    pub min_actors: usize,
    pub version: u64,
    pub timesteps: u64,
    /// Actor ids start after this (a resumed learner never reuses an earlier incarnation's ids).
    pub first_actor_id: u64,
}

impl Shared {
    /// The shared state and the receiving end of the trainer's queue.
    pub fn new(init: SharedInit) -> (Arc<Shared>, mpsc::Receiver<TrainerMsg>) {
        let SharedInit { cfg, spec, min_actors, version, timesteps, first_actor_id } = init;
        let (to_trainer, rx) = mpsc::channel(cfg.learner.queue_batches);
        let (weights, _) = watch::channel(Arc::new(Weights::default()));
        let (metrics, _) = broadcast::channel(64);
        let (done, _) = watch::channel(false);
        let (sick, _) = watch::channel(crate::health::Sickness::default());
        let prom = PromMetrics::new(timesteps);
        let status = Status { timesteps, policy_version: version, ..Default::default() };
        let shared = Shared {
            spec_hash: spec.hash(),
            spec,
            min_actors,
            registry: Mutex::new(Registry::starting_after(first_actor_id)),
            version: AtomicU64::new(version),
            weights,
            metrics,
            status: Mutex::new(status),
            drops: Mutex::new(Default::default()),
            to_trainer,
            done,
            started: Instant::now(),
            unauthenticated: prom.unauthenticated.clone(),
            prom,
            queue_wait: std::time::Duration::from_secs_f64(cfg.learner.queue_wait_s),
            sick,
            last_update_at: Mutex::new(Instant::now()),
            pending: Default::default(),
            cfg,
        };
        (Arc::new(shared), rx)
    }

    pub fn count_drop(&self, reason: DropReason) {
        self.count_drops(reason, 1);
    }

    pub fn count_drops(&self, reason: DropReason, n: usize) {
        *self.drops.lock().expect("drop counter lock").entry(reason).or_default() += n as u64;
        self.prom.dropped.get_or_create(&ReasonLabel { reason: reason.as_str() }).inc_by(n as u64);
    }

    pub fn drops(&self) -> DropCounts {
        self.drops.lock().expect("drop counter lock").clone()
    }

    pub fn current_version(&self) -> u64 {
        self.version.load(Ordering::Acquire)
    }

    pub fn live_actors(&self) -> Vec<LiveActor> {
        self.registry.lock().expect("registry lock").live()
    }

    /// Batches the trainer holds for its next update.
    pub fn pending_batches(&self) -> usize {
        self.pending.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Time since the last update applied (since the start before the first).
    pub fn since_last_update(&self) -> std::time::Duration {
        self.last_update_at.lock().expect("update clock lock").elapsed()
    }

    /// Batches waiting in the trainer queue.
    pub fn queue_depth(&self) -> usize {
        self.to_trainer.max_capacity() - self.to_trainer.capacity()
    }

    /// The Prometheus exposition, with the sampled gauges read now.
    pub fn prometheus_text(&self) -> String {
        self.prom.encode(self.live_actors().len(), self.queue_depth(), self.since_last_update().as_secs_f64())
    }
}
