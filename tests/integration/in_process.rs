//! The gRPC service in this test process: a learner on port 0 and clients built on the real
//! actor code, over real loopback gRPC but without spawning processes, so the service logic is
//! reachable from a debugger and fails fast.

use crate::common::{rt, spec_msg};
use pushback_actor::client::{Actor, ActorOptions, Exit};
use pushback_common::config::Config;
use pushback_common::ids::{ActorId, PolicyVersion};
use pushback_common::proto::{self, monitor_client::MonitorClient, trainer_client::TrainerClient};
use pushback_common::trajectory::{Batch, BatchShape};
use pushback_learner::metrics;
use pushback_learner::server::{Learner, LearnerOptions, ResumePolicy};
use pushback_tests::{read_csv, temp_dir};
use std::time::Duration;
use tokio::sync::watch;

fn cartpole(steps: u64) -> Config {
    Config { total_timesteps: steps, envs_per_actor: 2, ..Config::default() }
}

async fn start(cfg: Config, name: &str) -> (Learner, std::path::PathBuf) {
    let run = temp_dir(name);
    let learner = Learner::start(LearnerOptions {
        cfg,
        run_dir: run.clone(),
        listen: "127.0.0.1:0".parse().expect("a literal address"),
        min_actors: 1,
        resume: ResumePolicy::Refuse,
        security: Default::default(),
        init_from: None,
    })
    .await
    .expect("the learner starts on port 0");
    (learner, run)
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
        // Each actor on its own thread and runtime, as in its own process: its rollout future
        // holds the envs and is not `Send`, and it steps them in `block_in_place`.
        let actors: Vec<_> = (0..2)
            .map(|_| {
                let (url, stop) = (url.clone(), stop.clone());
                std::thread::spawn(move || {
                    let rt =
                        tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
                    rt.block_on(Actor::new(ActorOptions::new(url)).run(stop))
                })
            })
            .collect();
        tokio::time::timeout(Duration::from_secs(120), learner.wait_done()).await.expect("training finishes");
        for a in actors {
            let exit = tokio::task::spawn_blocking(move || a.join().expect("the actor thread does not panic"));
            let exit = tokio::time::timeout(Duration::from_secs(20), exit).await.expect("the actor ends").unwrap();
            assert_eq!(exit.expect("no fatal error"), Exit::TrainingDone);
        }
        let status = learner.shared.status.lock().unwrap().clone();
        assert!(status.timesteps >= 6 * 2 * 2 * 256, "{status:?}");
        learner.stop().await.expect("a clean stop");
        let (header, rows) = read_csv(&run.join("progress.csv"));
        assert_eq!(header, metrics::csv_header());
        assert_eq!(rows.len() as u64, status.policy_version, "one row per update");
        let grad = &rows[0][header.iter().position(|h| h == "losses/grad_norm").unwrap()];
        assert!(grad.parse::<f64>().unwrap() > 0.0, "grad_norm is emitted: {grad}");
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
