//! `/metrics` for Prometheus (`--metrics-listen`): the learner's training and service figures
//! in the OpenMetrics text format, encoded by the `prometheus-client` crate and served over
//! HTTP/1.1 on a port of its own (never the gRPC port, which speaks HTTP/2 only).
//!
//! Names and labels are listed in docs/observability.md; the values come from the same places
//! as the monitor's (`UpdateRecord`, the drop counters, the token guard), so the two views agree.

use crate::metrics::{DropReason, UpdateRecord};
use http_body_util::Full;
use hyper::body::Bytes;
use hyper::{Method, Request, Response, StatusCode};
use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;
use std::sync::atomic::AtomicU64;
use std::sync::{Arc, Mutex};

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ReasonLabel {
    pub reason: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ActorLabel {
    pub actor_id: String,
}

type FloatGauge = Gauge<f64, AtomicU64>;

/// Every exported metric. Clones share the values (the crate's metrics are handles).
pub struct PromMetrics {
    registry: Registry,
    pub timesteps: Counter,
    pub updates: Counter,
    pub policy_version: Gauge,
    pub steps_per_second: FloatGauge,
    pub episode_length_mean: FloatGauge,
    pub steps_per_fall: FloatGauge,
    /// The ball's speed in training (the push curriculum's), m/s.
    pub push_speed: FloatGauge,
    pub connected_actors: Gauge,
    /// Threads each PPO update runs on (`learner.threads`).
    pub learner_threads: Gauge,
    /// The last update's samples·epoch per second of update time.
    pub update_samples_per_second: FloatGauge,
    /// Actors that may start a rollout under the newest version (async grants; every live
    /// actor otherwise), as counted when it was published.
    pub granted_actors: Gauge,
    /// Async: the pending steps the next update waits for (`batch_steps`, or more on a learner
    /// faster than its rollouts arrive).
    pub async_update_steps: Gauge,
    pub queue_depth: Gauge,
    /// 1 while the trainer thread runs.
    pub trainer_alive: Gauge,
    /// Seconds since the last applied update (sampled at each scrape).
    pub seconds_since_update: FloatGauge,
    pub dropped: Family<ReasonLabel, Counter>,
    pub update_seconds: Histogram,
    pub checkpoint_seconds: Histogram,
    pub unauthenticated: Counter,
    pub actor_steps_per_second: Family<ActorLabel, FloatGauge>,
    /// Timesteps already counted (the counter only rises; an update reports the total).
    counted: Mutex<u64>,
}

impl PromMetrics {
    /// The metrics of a learner that starts at `timesteps` (non-zero after a resume).
    pub fn new(timesteps: u64) -> PromMetrics {
        let mut registry = Registry::with_prefix("pushback");
        let m = PromMetrics {
            timesteps: Counter::default(),
            updates: Counter::default(),
            policy_version: Gauge::default(),
            steps_per_second: FloatGauge::default(),
            episode_length_mean: FloatGauge::default(),
            steps_per_fall: FloatGauge::default(),
            push_speed: FloatGauge::default(),
            connected_actors: Gauge::default(),
            learner_threads: Gauge::default(),
            update_samples_per_second: FloatGauge::default(),
            granted_actors: Gauge::default(),
            async_update_steps: Gauge::default(),
            queue_depth: Gauge::default(),
            trainer_alive: Gauge::default(),
            seconds_since_update: FloatGauge::default(),
            dropped: Family::default(),
            // 10 ms .. 41 s: a cart-pole update to a large humanoid batch.
            update_seconds: Histogram::new(exponential_buckets(0.01, 2.0, 13)),
            // 1 ms .. 16 s: a small checkpoint to a 25 MB one on a slow disk.
            checkpoint_seconds: Histogram::new(exponential_buckets(0.001, 2.0, 15)),
            unauthenticated: Counter::default(),
            actor_steps_per_second: Family::default(),
            counted: Mutex::new(timesteps),
            registry: Registry::default(),
        };
        m.timesteps.inc_by(timesteps);
        for r in DropReason::ALL {
            // Every reason shows from the start, at zero, so rate() has a series to work on.
            let _ = m.dropped.get_or_create(&ReasonLabel { reason: r.as_str() });
        }
        registry.register("timesteps", "Env steps trained on", m.timesteps.clone());
        registry.register("updates", "PPO updates since this learner started", m.updates.clone());
        registry.register("policy_version", "Version of the newest published weights", m.policy_version.clone());
        registry.register(
            "steps_per_second",
            "Env steps of the last update / wall time since the previous one",
            m.steps_per_second.clone(),
        );
        registry.register(
            "episode_length_mean",
            "Mean length of the episodes that ended in the last update's batches",
            m.episode_length_mean.clone(),
        );
        registry.register(
            "steps_per_fall",
            "Trained steps / falls over the last 10 updates (a lower bound when none fell)",
            m.steps_per_fall.clone(),
        );
        registry.register(
            "push_speed_meters_per_second",
            "The ball's speed in the last update's batches (the push curriculum's, or the config's)",
            m.push_speed.clone(),
        );
        registry.register("connected_actors", "Actors with an open weight subscription", m.connected_actors.clone());
        registry.register("learner_threads", "Threads each PPO update runs on", m.learner_threads.clone());
        registry.register(
            "update_samples_per_second",
            "The last PPO update's samples x epochs per second of update time",
            m.update_samples_per_second.clone(),
        );
        registry.register(
            "granted_actors",
            "Actors that may roll out under the newest version (async grants; else every live one)",
            m.granted_actors.clone(),
        );
        registry.register(
            "async_update_steps",
            "Async mode: env steps the next update waits for (batch_steps, or more when rollouts arrive slower than updates)",
            m.async_update_steps.clone(),
        );
        registry.register("queue_depth", "Batches waiting in the trainer queue", m.queue_depth.clone());
        registry.register(
            "trainer_alive",
            "1 while the trainer thread runs, 0 after it ended",
            m.trainer_alive.clone(),
        );
        registry.register(
            "seconds_since_update",
            "Seconds since the last PPO update applied (since the start before the first)",
            m.seconds_since_update.clone(),
        );
        registry.register("batches_dropped", "Batches dropped instead of trained on, by reason", m.dropped.clone());
        registry.register("update_duration_seconds", "Wall time of one PPO update", m.update_seconds.clone());
        registry.register(
            "checkpoint_duration_seconds",
            "Wall time of writing one checkpoint",
            m.checkpoint_seconds.clone(),
        );
        registry.register("unauthenticated_requests", "Requests refused by the token check", m.unauthenticated.clone());
        registry.register(
            "actor_env_steps_per_second",
            "Env steps per second of an actor's last rollout, as the actor measured it",
            m.actor_steps_per_second.clone(),
        );
        PromMetrics { registry, ..m }
    }

    /// Takes in one update's record.
    pub fn update(&self, r: &UpdateRecord) {
        let mut counted = self.counted.lock().expect("timesteps lock");
        self.timesteps.inc_by(r.timesteps.saturating_sub(*counted));
        *counted = (*counted).max(r.timesteps);
        self.updates.inc();
        self.policy_version.set(r.policy_version as i64);
        self.steps_per_second.set(r.steps_per_second);
        self.episode_length_mean.set(r.episode_length_mean);
        self.steps_per_fall.set(r.steps_per_fall);
        self.push_speed.set(r.push_speed);
        self.update_seconds.observe(r.update_seconds);
    }

    pub fn actor_rate(&self, actor_id: u64, steps_per_second: f64) {
        self.actor_steps_per_second.get_or_create(&ActorLabel { actor_id: actor_id.to_string() }).set(steps_per_second);
    }

    pub fn actor_left(&self, actor_id: u64) {
        self.actor_steps_per_second.remove(&ActorLabel { actor_id: actor_id.to_string() });
    }

    /// The exposition, with the sampled gauges (live actors, queue depth, time since the last
    /// update) as given.
    pub fn encode(&self, live_actors: usize, queue_depth: usize, seconds_since_update: f64) -> String {
        self.connected_actors.set(live_actors as i64);
        self.queue_depth.set(queue_depth as i64);
        self.seconds_since_update.set(seconds_since_update);
        let mut out = String::new();
        prometheus_client::encoding::text::encode(&mut out, &self.registry).expect("writing to a String cannot fail");
        out
    }
}

const CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

/// What `/metrics` answers: the exposition, read at each scrape.
pub type Exposition = Arc<dyn Fn() -> String + Send + Sync>;

async fn handle(
    req: Request<hyper::body::Incoming>,
    exposition: Exposition,
) -> Result<Response<Full<Bytes>>, hyper::http::Error> {
    match (req.method(), req.uri().path()) {
        (&Method::GET, "/metrics") => Response::builder()
            .header(hyper::header::CONTENT_TYPE, CONTENT_TYPE)
            .body(Full::new(Bytes::from(exposition()))),
        (_, "/metrics") => Response::builder()
            .status(StatusCode::METHOD_NOT_ALLOWED)
            .body(Full::new(Bytes::from_static(b"only GET /metrics\n"))),
        _ => Response::builder()
            .status(StatusCode::NOT_FOUND)
            .body(Full::new(Bytes::from_static(b"pushback learner: the metrics are at /metrics\n"))),
    }
}

/// Open connections to `/metrics` at most; beyond, a new one is closed at once. A scraper needs
/// one: the cap keeps idle or hostile sockets from taking the descriptors checkpoints need.
pub const MAX_CONNECTIONS: usize = 64;
/// A connection that sends no complete request header for this long (a new or an idle
/// keep-alive one) is closed.
pub const HEADER_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// Serves `/metrics` on `listener` until the task is aborted. One task per connection, so a
/// slow scraper delays nobody; at most [`MAX_CONNECTIONS`], each closed after
/// [`HEADER_TIMEOUT`] without a request.
pub async fn serve(listener: tokio::net::TcpListener, exposition: Exposition) {
    let slots = Arc::new(tokio::sync::Semaphore::new(MAX_CONNECTIONS));
    loop {
        let (stream, peer) = match listener.accept().await {
            Ok(c) => c,
            Err(e) => {
                // Out of descriptors, most likely: wait for some to close instead of spinning.
                tracing::warn!("metrics listener: {e}");
                tokio::time::sleep(std::time::Duration::from_millis(100)).await;
                continue;
            }
        };
        let Ok(slot) = slots.clone().try_acquire_owned() else {
            tracing::debug!(%peer, "metrics connection refused: {MAX_CONNECTIONS} already open");
            drop(stream);
            continue;
        };
        let exposition = exposition.clone();
        tokio::spawn(async move {
            let svc = hyper::service::service_fn(move |req| handle(req, exposition.clone()));
            let io = hyper_util::rt::TokioIo::new(stream);
            let served = hyper::server::conn::http1::Builder::new()
                .timer(hyper_util::rt::TokioTimer::new())
                .header_read_timeout(HEADER_TIMEOUT)
                .serve_connection(io, svc)
                .await;
            if let Err(e) = served {
                tracing::debug!(%peer, "metrics connection: {e}");
            }
            drop(slot);
        });
    }
}
