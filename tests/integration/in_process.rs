//! The gRPC service in this test process: a learner on port 0 and clients built on the real
//! actor code, over real loopback gRPC but without spawning processes, so the service logic is
//! reachable from a debugger and fails fast.

use crate::common::{rt, spec_msg};
use pushback_actor::client::{Actor, ActorOptions, Exit};
use pushback_common::config::{Config, Mode};
use pushback_common::ids::{ActorId, PolicyVersion};
use pushback_common::proto::{self, monitor_client::MonitorClient, trainer_client::TrainerClient};
use pushback_common::trajectory::{Batch, BatchShape};
use pushback_learner::server::{Learner, LearnerOptions, ResumePolicy};
use pushback_learner::{metrics, tensorboard};
use pushback_tests::{read_csv, temp_dir};
use std::time::Duration;
use tokio::sync::watch;

fn cartpole(steps: u64) -> Config {
    Config { total_timesteps: steps, envs_per_actor: 2, ..Config::default() }
}

async fn start(cfg: Config, name: &str) -> (Learner, std::path::PathBuf) {
    start_for(cfg, name, 1).await
}

/// A learner whose first update waits for `min_actors`.
async fn start_for(cfg: Config, name: &str, min_actors: usize) -> (Learner, std::path::PathBuf) {
    let run = temp_dir(name);
    let learner = Learner::start(LearnerOptions {
        cfg,
        run_dir: pushback_learner::run_dir::RunDir::new(&run),
        listen: "127.0.0.1:0".parse().expect("a literal address"),
        min_actors,
        local_actors: 0,
        resume: ResumePolicy::Refuse,
        security: Default::default(),
        init_from: None,
        // Every in-process learner serves Prometheus on a free port; the scrape test reads it.
        metrics_listen: Some("127.0.0.1:0".parse().expect("a literal address")),
    })
    .await
    .expect("the learner starts on port 0");
    (learner, run)
}

/// `n` real actor clients, each on its own thread and runtime as in its own process: a rollout
/// future holds the envs and is not `Send`, and it steps them in `block_in_place`.
fn spawn_actors(
    n: usize,
    url: &str,
    stop: &watch::Receiver<bool>,
) -> Vec<std::thread::JoinHandle<anyhow::Result<Exit>>> {
    (0..n)
        .map(|_| {
            let (url, stop) = (url.to_string(), stop.clone());
            std::thread::spawn(move || {
                let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
                rt.block_on(Actor::new(ActorOptions::new(url)).run(stop))
            })
        })
        .collect()
}

/// Waits for the learner to finish and every actor to end with `TrainingDone`.
async fn train_to_the_end(learner: &Learner, actors: Vec<std::thread::JoinHandle<anyhow::Result<Exit>>>) {
    tokio::time::timeout(Duration::from_secs(120), learner.wait_done()).await.expect("training finishes");
    for a in actors {
        let exit = tokio::task::spawn_blocking(move || a.join().expect("the actor thread does not panic"));
        let exit = tokio::time::timeout(Duration::from_secs(20), exit).await.expect("the actor ends").unwrap();
        assert_eq!(exit.expect("no fatal error"), Exit::TrainingDone);
    }
}

/// Two in-process actors train the cart-pole to its budget: each ends with `TrainingDone`, the
/// policy version advanced once per update, and progress.csv has one row per update in the
/// metrics schema's columns.
#[test]
fn in_process_actors_train_to_the_budget() {
    rt().block_on(async {
        let cfg = cartpole(6 * 2 * 2 * 256);
        let (learner, run) = start(cfg, "inproc-train").await;
        let url = learner.url();
        let (_stop_tx, stop) = watch::channel(false);
        let actors = spawn_actors(2, &url, &stop);
        train_to_the_end(&learner, actors).await;
        let status = learner.shared.status.lock().unwrap().clone();
        assert!(status.timesteps >= 6 * 2 * 2 * 256, "{status:?}");
        learner.stop().await.expect("a clean stop");
        let (header, rows) = read_csv(&run.join("progress.csv"));
        assert_eq!(header, metrics::csv_header());
        assert_eq!(rows.len() as u64, status.policy_version, "one row per update");
        let grad = &rows[0][header.iter().position(|h| h == "losses/grad_norm").unwrap()];
        assert!(grad.parse::<f64>().unwrap() > 0.0, "grad_norm is emitted: {grad}");
        // TensorBoard's copy: every CRC checks, one event per row, the step is the row's
        // timesteps and every other column is a scalar of the same value.
        let file = tensorboard::event_file(&run.join("tb")).unwrap().expect("an event file in tb/");
        let events = tensorboard::read_events(&file).expect("every record's CRCs check");
        assert_eq!(events[0].what, Some(tensorboard::EventKind::FileVersion(tensorboard::FILE_VERSION.into())));
        assert_eq!(events.len(), rows.len() + 1, "one event per progress row");
        let ts = header.iter().position(|h| h == "timesteps").unwrap();
        for (e, row) in events[1..].iter().zip(&rows) {
            assert_eq!(e.step.to_string(), row[ts]);
            let scalars = tensorboard::scalars(e);
            assert_eq!(scalars.len(), header.len() - 1, "every column but the step");
            for (tag, v) in scalars {
                let cell: f64 = row[header.iter().position(|h| h == tag).expect("a csv column")].parse().unwrap();
                assert!((f64::from(v) - cell).abs() <= 1e-6 * cell.abs().max(1.0), "{tag}: {v} vs {cell}");
            }
        }
    });
}

/// Sync mode splits `ppo.batch_steps` among the live actors: after the first update (the
/// run's `n_steps`), three actors of two envs each get 768 / 6 = 128 steps per env with the
/// weights, so every later round is exactly 768 steps, one batch from each actor, none dropped.
#[test]
fn sync_rounds_split_the_update_size_among_the_live_actors() {
    rt().block_on(async {
        let mut cfg = cartpole(6 * 256 + 4 * 768);
        cfg.ppo.batch_steps = Some(768);
        cfg.ppo.min_rollout_steps = 32;
        cfg.validate().expect("a valid config");
        let (learner, run) = start_for(cfg, "inproc-split", 3).await;
        let url = learner.url();
        let (_stop_tx, stop) = watch::channel(false);
        let actors = spawn_actors(3, &url, &stop);
        train_to_the_end(&learner, actors).await;
        // Batches refused or dropped for their content or age (an upload stream cut as the
        // actors exit at the end is not a batch thrown away).
        let drops = learner.shared.drops();
        let dropped: u64 = [metrics::DropReason::Stale, metrics::DropReason::Invalid, metrics::DropReason::QueueFull]
            .iter()
            .filter_map(|r| drops.get(r))
            .sum();
        learner.stop().await.expect("a clean stop");
        let (header, rows) = read_csv(&run.join("progress.csv"));
        let ts = header.iter().position(|h| h == "timesteps").unwrap();
        let mut at = 0u64;
        let steps: Vec<u64> = rows
            .iter()
            .map(|r| {
                let now: u64 = r[ts].parse().unwrap();
                let d = now - at;
                at = now;
                d
            })
            .collect();
        assert_eq!(steps, vec![6 * 256, 768, 768, 768, 768], "steps per update");
        assert_eq!(dropped, 0, "no batch was thrown away: {drops:?}");
    });
}

/// An async actor runs ahead of the learner by at most `async_rollouts_per_version` batches
/// under one version: with an update size its batches cannot reach, one actor uploads exactly
/// that many and then waits for weights that do not come (before, it kept rolling out with old
/// weights into a queue whose tail went stale).
#[test]
fn an_async_actor_waits_after_its_rollouts_per_version() {
    rt().block_on(async {
        let mut cfg = cartpole(1_000_000);
        cfg.mode = Mode::Async;
        cfg.async_rollouts_per_version = 3;
        cfg.ppo.batch_steps = Some(10 * cfg.ppo.n_steps * cfg.envs_per_actor);
        cfg.learner.sync_timeout_s = 300.0;
        cfg.validate().expect("a valid config");
        let (learner, _run) = start(cfg, "inproc-async-ahead").await;
        let url = learner.url();
        let (stop_tx, stop) = watch::channel(false);
        let actors = spawn_actors(1, &url, &stop);
        let pending = || learner.shared.pending.load(std::sync::atomic::Ordering::Relaxed);
        let t0 = std::time::Instant::now();
        while pending() < 3 {
            assert!(t0.elapsed() < Duration::from_secs(30), "only {} batches arrived in 30 s", pending());
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        // Cart-pole rollouts take milliseconds: an unbounded actor would have filled the update.
        tokio::time::sleep(Duration::from_millis(1500)).await;
        assert_eq!(pending(), 3, "batches uploaded under version 0");
        assert_eq!(learner.shared.status.lock().unwrap().policy_version, 0, "no update ran");
        stop_tx.send(true).unwrap();
        for a in actors {
            let exit = tokio::task::spawn_blocking(move || a.join().expect("the actor thread does not panic"));
            assert_eq!(exit.await.unwrap().expect("no fatal error"), Exit::Stopped);
        }
        learner.stop().await.expect("a clean stop");
    });
}

/// Bad uploads against the in-process service get precise statuses and are counted by reason;
/// the monitor reports them.
#[test]
fn in_process_service_refuses_bad_batches_with_reasons() {
    rt().block_on(async {
        let (learner, _run) = start(cartpole(1_000_000), "inproc-bad").await;
        let url = learner.url();
        let mut client = TrainerClient::connect(url.clone()).await.unwrap();
        let reg = client
            .register(proto::RegisterRequest { spec: Some(spec_msg()), build_version: "test".into(), num_envs: 1 })
            .await
            .unwrap()
            .into_inner();
        let spec = spec_msg();
        let shape = BatchShape {
            n_steps: Config::default().ppo.n_steps as usize,
            num_envs: 1,
            obs_dim: spec.obs_dim as usize,
            act_dim: spec.act_dim as usize,
        };
        let good = Batch::synthetic(ActorId(reg.actor_id), PolicyVersion(0), spec.spec_hash, shape);
        let upload = |b: proto::TrajectoryBatch| {
            let mut c = client.clone();
            async move { c.upload_trajectories(tokio_stream::iter(vec![b])).await }
        };
        let mut nan: proto::TrajectoryBatch = good.clone().into();
        nan.rewards[3] = f32::NAN;
        let err = upload(nan).await.unwrap_err();
        assert_eq!(err.code(), tonic::Code::InvalidArgument);
        assert!(err.message().contains("rewards") && err.message().contains("not finite"), "{}", err.message());
        let mut unset: proto::TrajectoryBatch = good.clone().into();
        unset.episodes = vec![proto::EpisodeSummary { length: 3, episode_return: 1.0, ending: 0 }];
        let err = upload(unset).await.unwrap_err();
        assert_eq!(err.code(), tonic::Code::InvalidArgument);
        assert!(err.message().contains("ending 0"), "{}", err.message());
        let mut future: proto::TrajectoryBatch = good.clone().into();
        future.policy_version = 99;
        let err = upload(future).await.unwrap_err();
        assert_eq!(err.code(), tonic::Code::FailedPrecondition, "{}", err.message());
        let ok = upload(good.into()).await.expect("a good batch is accepted").into_inner();
        assert_eq!(ok.batches_accepted, 1);
        let snap = MonitorClient::connect(url).await.unwrap().status(proto::StatusRequest {}).await.unwrap();
        let drops: Vec<(String, u64)> =
            snap.into_inner().dropped_batches.into_iter().map(|d| (d.reason, d.count)).collect();
        assert!(drops.contains(&("invalid".into(), 2)), "{drops:?}");
        assert!(drops.contains(&("future_version".into(), 1)), "{drops:?}");
        learner.stop().await.unwrap();
    });
}

/// `GET path` over plain HTTP/1.1; the status code and the body.
fn http_get(addr: std::net::SocketAddr, method: &str, path: &str) -> (u16, String) {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).expect("the metrics port accepts");
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(s, "{method} {path} HTTP/1.1\r\nHost: test\r\nConnection: close\r\n\r\n").unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).expect("a whole response");
    let (head, body) = text.split_once("\r\n\r\n").expect("headers end");
    let code = head.split(' ').nth(1).and_then(|c| c.parse().ok()).expect("a status line");
    (code, body.to_string())
}

/// A scrape parsed by an independent parser (`prometheus-parse`).
fn scrape(addr: std::net::SocketAddr) -> prometheus_parse::Scrape {
    let (code, body) = http_get(addr, "GET", "/metrics");
    assert_eq!(code, 200, "{body}");
    prometheus_parse::Scrape::parse(body.lines().map(|l| Ok(l.to_string()))).expect("the exposition parses")
}

fn value(s: &prometheus_parse::Scrape, name: &str) -> f64 {
    use prometheus_parse::Value::*;
    let sample = s.samples.iter().find(|x| x.metric == name).unwrap_or_else(|| panic!("no sample {name}"));
    match sample.value {
        Counter(v) | Gauge(v) | Untyped(v) => v,
        ref other => panic!("{name}: not a scalar: {other:?}"),
    }
}

/// Prometheus during a real training run: scraped twice by an independent parser, the counters
/// rose, every drop reason is a label, the actors report their own env steps/s under their
/// registered ids, and the update histogram counted every update. Wrong paths and methods get
/// 404 and 405.
#[test]
fn prometheus_scrapes_during_training_rise_and_carry_the_documented_labels() {
    rt().block_on(async {
        let (learner, _run) = start(cartpole(60 * 2 * 2 * 256), "inproc-prom").await;
        let addr = learner.metrics_addr.expect("metrics are served");
        let url = learner.url();
        let (stop_tx, stop) = watch::channel(false);
        let actors = spawn_actors(2, &url, &stop);
        let version = |l: &Learner| l.shared.status.lock().unwrap().policy_version;
        let wait_for = |v: u64| {
            let l = &learner;
            async move {
                tokio::time::timeout(Duration::from_secs(120), async {
                    while version(l) < v {
                        tokio::time::sleep(Duration::from_millis(20)).await;
                    }
                })
                .await
                .expect("training advances")
            }
        };
        wait_for(3).await;
        let first = tokio::task::spawn_blocking(move || scrape(addr)).await.unwrap();
        wait_for(8).await;
        let second = tokio::task::spawn_blocking(move || scrape(addr)).await.unwrap();
        let live: Vec<String> = learner.shared.live_actors().iter().map(|a| a.id.0.to_string()).collect();
        for name in ["pushback_timesteps_total", "pushback_updates_total", "pushback_policy_version"] {
            assert!(value(&second, name) > value(&first, name), "{name} rose");
        }
        assert!(value(&first, "pushback_updates_total") >= 3.0);
        assert!(value(&second, "pushback_steps_per_second") > 0.0);
        assert_eq!(value(&second, "pushback_connected_actors"), 2.0);
        assert_eq!(value(&second, "pushback_granted_actors"), 2.0, "sync mode: every live actor rolls out");
        assert!(value(&second, "pushback_learner_threads") >= 1.0);
        assert!(second.samples.iter().any(|s| s.metric == "pushback_queue_depth"));
        assert!(second.samples.iter().any(|s| s.metric == "pushback_steps_per_fall"));
        assert!(second.samples.iter().any(|s| s.metric == "pushback_episode_length_mean"));
        assert_eq!(value(&second, "pushback_unauthenticated_requests_total"), 0.0);
        let mut reasons: Vec<String> = second
            .samples
            .iter()
            .filter(|s| s.metric == "pushback_batches_dropped_total")
            .map(|s| s.labels.get("reason").expect("a reason label").to_string())
            .collect();
        reasons.sort();
        let mut want: Vec<String> = metrics::DropReason::ALL.iter().map(|r| r.as_str().to_string()).collect();
        want.sort();
        assert_eq!(reasons, want);
        let mut rated: Vec<(String, f64)> = second
            .samples
            .iter()
            .filter(|s| s.metric == "pushback_actor_env_steps_per_second")
            .map(|s| match s.value {
                prometheus_parse::Value::Gauge(v) | prometheus_parse::Value::Untyped(v) => {
                    (s.labels.get("actor_id").expect("an actor_id label").to_string(), v)
                }
                ref other => panic!("not a gauge: {other:?}"),
            })
            .collect();
        rated.sort_by(|a, b| a.0.cmp(&b.0));
        assert_eq!(rated.iter().map(|r| r.0.clone()).collect::<Vec<_>>(), live, "one series per live actor");
        assert!(rated.iter().all(|r| r.1 > 0.0), "{rated:?}");
        let hist = second
            .samples
            .iter()
            .find(|s| s.metric == "pushback_update_duration_seconds")
            .expect("the update-duration histogram");
        let prometheus_parse::Value::Histogram(buckets) = &hist.value else { panic!("not a histogram: {hist:?}") };
        let total = buckets.iter().map(|b| b.count).fold(0.0, f64::max);
        assert!(total >= value(&first, "pushback_updates_total"), "{buckets:?}");
        let (code, _) = tokio::task::spawn_blocking(move || http_get(addr, "GET", "/nope")).await.unwrap();
        assert_eq!(code, 404);
        let (code, _) = tokio::task::spawn_blocking(move || http_get(addr, "POST", "/metrics")).await.unwrap();
        assert_eq!(code, 405);
        stop_tx.send(true).unwrap();
        for a in actors {
            let _ = tokio::task::spawn_blocking(move || a.join()).await;
        }
        learner.stop().await.expect("a clean stop");
    });
}
