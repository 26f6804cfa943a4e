//! gRPC helpers for the tests (the process helpers live in the `pushback-tests` library).

use pushback_common::config::Config;
use pushback_common::env::spec_for;
use pushback_common::proto::{self, monitor_client::MonitorClient, trainer_client::TrainerClient};
use std::time::Duration;

/// The env spec of the default (cart-pole) run, as registration sends it.
pub fn spec_msg() -> proto::EnvSpec {
    let cfg = Config::default();
    proto::EnvSpec::from(&spec_for(cfg.task, &cfg.env))
}

pub fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().expect("a tokio runtime")
}

pub async fn status(url: &str) -> proto::StatusSnapshot {
    let mut c = MonitorClient::connect(url.to_string()).await.expect("monitor connects");
    c.status(proto::StatusRequest {}).await.expect("status").into_inner()
}

/// Waits on the monitor's update stream until `pred` holds (checking the snapshot first), at
/// most `limit`. Returns the update (or a snapshot-built one) that satisfied it.
pub async fn wait_until(
    url: &str,
    limit: Duration,
    pred: impl Fn(&proto::UpdateMetrics) -> bool,
) -> proto::UpdateMetrics {
    let fut = async {
        let mut c = MonitorClient::connect(url.to_string()).await.expect("monitor connects");
        let mut stream = c.watch(proto::WatchRequest {}).await.expect("watch").into_inner();
        let snap = c.status(proto::StatusRequest {}).await.expect("status").into_inner();
        if let Some(m) = snap.last_update
            && pred(&m)
        {
            return m;
        }
        while let Some(m) = stream.message().await.expect("update stream") {
            if pred(&m) {
                return m;
            }
        }
        panic!("the update stream ended before the condition held");
    };
    tokio::time::timeout(limit, fut).await.expect("condition not reached in time")
}

/// A registered one-env actor that never subscribes (so it is never live): its client, the
/// run's spec and its id.
pub async fn fake_actor(url: &str) -> (TrainerClient<tonic::transport::Channel>, proto::EnvSpec, u64) {
    let mut client = TrainerClient::connect(url.to_string()).await.expect("connects");
    let spec = spec_msg();
    let reg = client
        .register(proto::RegisterRequest { spec: Some(spec.clone()), build_version: "test".into(), num_envs: 1 })
        .await
        .expect("register")
        .into_inner();
    (client, spec, reg.actor_id)
}
