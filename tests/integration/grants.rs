//! Async rollout grants (`async_grant_wait_ms`) over real loopback gRPC, in this process: the
//! learner names just enough actors per version for one update, in rotation, and an actor it
//! did not name rolls out anyway once the wait limit passes, so a dead grantee cannot stall.

use crate::common::{rt, spec_msg};
use pushback_actor::client::{Actor, ActorOptions, Exit};
use pushback_common::config::{Config, Mode};
use pushback_common::ids::{ActorId, PolicyVersion};
use pushback_common::proto::{self, trainer_client::TrainerClient};
use pushback_common::trajectory::{Batch, BatchShape};
use pushback_learner::server::{Learner, LearnerOptions, ResumePolicy};
use pushback_tests::temp_dir;
use std::time::Duration;
use tokio::sync::watch;

/// Async cart-pole where one actor's batch (2 envs × 64 steps) is a whole update.
fn one_batch_updates(wait_ms: u32) -> Config {
    let mut cfg = Config { total_timesteps: 1_000_000, envs_per_actor: 2, mode: Mode::Async, ..Config::default() };
    cfg.ppo.n_steps = 64;
    cfg.ppo.min_rollout_steps = 64;
    cfg.ppo.batch_steps = Some(128);
    cfg.async_grant_wait_ms = wait_ms;
    // The tests pace the uploads, not rollouts: each update stays one batch (the default).
    cfg.async_update_growth = 1;
    cfg.validate().expect("a valid config");
    cfg
}

async fn start(cfg: Config, name: &str) -> Learner {
    Learner::start(LearnerOptions {
        cfg,
        run_dir: pushback_learner::run_dir::RunDir::new(temp_dir(name)),
        listen: "127.0.0.1:0".parse().expect("a literal address"),
        min_actors: 1,
        local_actors: 0,
        resume: ResumePolicy::Refuse,
        security: Default::default(),
        init_from: None,
        metrics_listen: None,
    })
    .await
    .expect("the learner starts on port 0")
}

/// A registered, subscribed client that uploads only when told.
struct RawActor {
    id: u64,
    client: TrainerClient<tonic::transport::Channel>,
    weights: tonic::Streaming<proto::WeightsUpdate>,
}

impl RawActor {
    async fn join(url: &str) -> RawActor {
        let mut client = TrainerClient::connect(url.to_string()).await.expect("connects");
        let spec = spec_msg();
        let reg = client
            .register(proto::RegisterRequest { spec: Some(spec), build_version: "test".into(), num_envs: 2 })
            .await
            .expect("registers")
            .into_inner();
        let weights = client
            .subscribe_weights(proto::SubscribeWeightsRequest { actor_id: reg.actor_id })
            .await
            .unwrap()
            .into_inner();
        RawActor { id: reg.actor_id, client, weights }
    }

    /// `n` actors, joined one after another (so in id order).
    async fn fleet(url: &str, n: usize) -> Vec<RawActor> {
        let mut fleet = Vec::new();
        for _ in 0..n {
            fleet.push(RawActor::join(url).await);
        }
        fleet
    }

    /// The next weights on this actor's stream.
    async fn next(&mut self) -> proto::WeightsUpdate {
        tokio::time::timeout(Duration::from_secs(30), self.weights.message())
            .await
            .expect("weights within 30 s")
            .expect("a healthy stream")
            .expect("the stream stays open")
    }

    /// One valid batch under `version`, actions at the fresh policy's mean with its density
    /// there (so the update guard takes it).
    async fn upload(&mut self, version: u64, n_steps: u32) {
        let cfg = Config::default();
        let spec = spec_msg();
        let shape = BatchShape {
            n_steps: n_steps as usize,
            num_envs: 2,
            obs_dim: spec.obs_dim as usize,
            act_dim: spec.act_dim as usize,
        };
        let b = Batch::synthetic(ActorId(self.id), PolicyVersion(version), spec.spec_hash, shape)
            .at_fresh_policy_mean(cfg.ppo.log_std_init);
        let batch: proto::TrajectoryBatch = b.into();
        self.client.upload_trajectories(tokio_stream::iter(vec![batch])).await.expect("the batch is accepted");
    }
}

/// Three actors, each batch one update: every version after the first grants exactly one of
/// them, in id order, wrapping, and only that one is sent the weights; the others fetch them
/// with GetWeights if their wait runs out. An actor already told it is not granted is not
/// told again within the quiet interval (30 s here): each version reaches its grantee and the
/// grantee before it.
#[test]
fn each_version_grants_one_update_of_actors_in_rotation() {
    rt().block_on(async {
        let learner = start(one_batch_updates(60_000), "grants-rotation").await;
        let url = learner.url();
        let mut fleet = RawActor::fleet(&url, 3).await;
        // Version 0 was published before anyone was live: it grants everyone.
        let mut granted_at = Vec::new();
        let mut current = Vec::new();
        for a in &mut fleet {
            let w = a.next().await;
            assert!(!w.not_granted, "version 0 grants every actor");
            current.push(w);
        }
        for v in 0..6u64 {
            let up = if v == 0 {
                0
            } else {
                (0..3).find(|&k| current[k].policy_version == v && !current[k].not_granted).unwrap()
            };
            if v > 0 {
                let who = (0..3).filter(|&k| current[k].policy_version == v && !current[k].not_granted).count();
                assert_eq!(who, 1, "version {v}: one actor's batch makes the update");
                granted_at.push(fleet[up].id);
            }
            fleet[up].upload(v, current[up].n_steps).await;
            // Version v + 1 grants fleet[v % 3] (the rotation, checked below).
            let next = (v % 3) as usize;
            for (k, a) in fleet.iter_mut().enumerate() {
                if k != next && current[k].not_granted {
                    let held = tokio::time::timeout(Duration::from_millis(200), a.weights.message()).await;
                    assert!(held.is_err(), "version {}: actor {k}, told it is not granted, heard again", v + 1);
                    continue;
                }
                current[k] = a.next().await;
                let w = &current[k];
                assert_eq!(w.policy_version, v + 1, "the grantee and the one before hear of the next version");
                assert_eq!(w.not_granted, k != next, "version {}: actor {k}", v + 1);
                assert_eq!(w.weights_omitted, w.not_granted, "weights go to the grantees only");
                assert_eq!(w.safetensors.is_empty(), w.not_granted, "omitted means no bytes");
            }
        }
        let ids: Vec<u64> = fleet.iter().map(|a| a.id).collect();
        assert_eq!(granted_at, vec![ids[0], ids[1], ids[2], ids[0], ids[1]], "rotation in id order");
        // An actor whose wait ran out fetches the current weights whole; strangers may not.
        let newest = current.iter().map(|w| w.policy_version).max().unwrap();
        let waiting = current.iter().position(|w| w.not_granted).unwrap();
        let actor_id = fleet[waiting].id;
        let got = fleet[waiting].client.get_weights(proto::GetWeightsRequest { actor_id }).await;
        let got = got.expect("a registered actor gets the weights").into_inner();
        assert_eq!((got.policy_version, got.not_granted, got.weights_omitted), (newest, false, false));
        pushback_common::policy::PolicySnapshot::from_bytes(&got.safetensors).expect("whole weights");
        let e = fleet[0].client.get_weights(proto::GetWeightsRequest { actor_id: 999 }).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::FailedPrecondition, "{e:?}");
        assert!(e.message().contains("not registered"), "{e:?}");
        let text = learner.shared.prometheus_text();
        assert!(text.contains("\npushback_granted_actors 1\n"), "the gauge counts one grantee:\n{text}");
        learner.stop().await.expect("a clean stop");
    });
}

/// An actor that stays ungranted still hears of the newest version once the quiet interval
/// (half the grant wait) has passed since it was last told, so its wait restarts while the
/// learner is live.
#[test]
fn an_ungranted_actor_hears_of_newer_versions_after_the_quiet_interval() {
    rt().block_on(async {
        let learner = start(one_batch_updates(2_000), "grants-quiet").await;
        let url = learner.url();
        let mut fleet = RawActor::fleet(&url, 3).await;
        for a in &mut fleet {
            assert_eq!(a.next().await.policy_version, 0);
        }
        fleet[0].upload(0, 64).await;
        // Version 1 grants one actor and the others hear of it and wait. Which one depends on
        // whether version 0 was published before or after all three subscribed (its grant
        // moves the rotation), so it is read, not assumed.
        let mut v1_grantee = None;
        for (k, a) in fleet.iter_mut().enumerate() {
            let w = a.next().await;
            assert_eq!(w.policy_version, 1);
            if !w.not_granted {
                assert!(v1_grantee.replace(k).is_none(), "one grantee per version at one batch an update");
            }
        }
        let g1 = v1_grantee.expect("version 1 grants an actor");
        // Version 2 grants the next in id order; it and version 1's grantee hear of it at once,
        // the third actor (last told, not granted, no later than now) after the quiet 1 s.
        let (g2, quiet) = ((g1 + 1) % 3, (g1 + 2) % 3);
        let told_at = std::time::Instant::now();
        fleet[0].upload(1, 64).await;
        for k in [g1, g2] {
            assert_eq!(fleet[k].next().await.policy_version, 2, "actor {k}");
        }
        let w = fleet[quiet].next().await;
        assert_eq!((w.policy_version, w.not_granted, w.weights_omitted), (2, true, true));
        let held = told_at.elapsed();
        assert!(held >= Duration::from_millis(500), "told again after {held:?}, inside the quiet interval");
        learner.stop().await.expect("a clean stop");
    });
}

/// A real actor beside a registered one that never uploads: when the silent one holds the
/// grant, the real actor waits out the limit, fetches the weights the stream left out, and
/// rolls out anyway, so training goes on.
#[test]
fn a_silent_grantee_costs_the_others_only_the_wait_limit() {
    rt().block_on(async {
        // One rollout a version, so every update needs a new one (with two, the second batch
        // under a granted version makes the next update without a wait).
        let mut cfg = one_batch_updates(300);
        cfg.async_rollouts_per_version = 1;
        // Only batches of the newest version train: one rolled out with the weights the actor
        // held (the stream left the newest out) would be dropped, and the run would stall.
        cfg.max_policy_lag = 0;
        let learner = start(cfg, "grants-silent").await;
        let url = learner.url();
        let silent = RawActor::join(&url).await;
        let (stop_tx, stop) = watch::channel(false);
        let (url2, stop2) = (url.clone(), stop.clone());
        let actor = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
            rt.block_on(Actor::new(ActorOptions::new(url2)).run(stop2))
        });
        let version = || learner.shared.status.lock().unwrap().policy_version;
        let t0 = std::time::Instant::now();
        while version() < 8 {
            assert!(t0.elapsed() < Duration::from_secs(60), "stalled at version {}", version());
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        // Every other version goes to the silent actor (versions 1, 3, 5, 7); each costs the
        // real one its 0.3 s wait.
        assert!(t0.elapsed() >= Duration::from_millis(900), "the wait limit was not kept: {:?}", t0.elapsed());
        stop_tx.send(true).unwrap();
        let exit = tokio::task::spawn_blocking(move || actor.join().expect("the actor thread does not panic"));
        assert_eq!(exit.await.unwrap().expect("no fatal error"), Exit::Stopped);
        drop(silent);
        learner.stop().await.expect("a clean stop");
    });
}

/// Grantees whose rollouts take 800 ms against updates of a few milliseconds: the learner
/// grows the update to `async_update_growth` × `batch_steps` (4 × 128, under the 6 × 128 the
/// fleet offers a version less one actor's), grants enough actors for it, and trains more than
/// one batch per update. (At 800 ms the update needs only ~1.3k steps/s to want 512.)
#[test]
fn a_learner_faster_than_its_rollouts_grows_the_update_and_grants_it() {
    rt().block_on(async {
        let mut cfg = one_batch_updates(4_000);
        cfg.async_update_growth = 4;
        cfg.async_rollouts_per_version = 1;
        let learner = start(cfg, "grants-growth").await;
        let url = learner.url();
        let (stop_tx, stop) = watch::channel(false);
        let mut tasks = Vec::new();
        for mut a in RawActor::fleet(&url, 6).await {
            let mut stop = stop.clone();
            tasks.push(tokio::spawn(async move {
                loop {
                    let w = tokio::select! {
                        w = a.weights.message() => match w { Ok(Some(w)) => w, _ => return },
                        _ = stop.wait_for(|s| *s) => return,
                    };
                    if w.not_granted {
                        continue;
                    }
                    tokio::select! {
                        _ = tokio::time::sleep(Duration::from_millis(800)) => {}
                        _ = stop.wait_for(|s| *s) => return,
                    }
                    a.upload(w.policy_version, w.n_steps).await;
                }
            }));
        }
        let mut metrics = learner.shared.metrics.subscribe();
        let gauge = |n: usize| format!("\npushback_async_update_steps {n}\n");
        let t0 = std::time::Instant::now();
        loop {
            assert!(t0.elapsed() < Duration::from_secs(60), "never grew:\n{}", learner.shared.prometheus_text());
            let _ = tokio::time::timeout(Duration::from_secs(30), metrics.recv()).await.expect("an update").unwrap();
            if learner.shared.prometheus_text().contains(&gauge(512)) {
                break;
            }
        }
        // The version published with the grown size (just after the update's record) grants
        // four actors; every update that starts after it waits for more than one batch (stale
        // batches may lower the size by a fifth at a time, never to one batch within two).
        let t1 = std::time::Instant::now();
        while !learner.shared.prometheus_text().contains("\npushback_granted_actors 4\n") {
            assert!(
                t1.elapsed() < Duration::from_secs(5),
                "four grantees of 128 steps:\n{}",
                learner.shared.prometheus_text()
            );
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        let mut metrics = metrics.resubscribe();
        let mut at =
            tokio::time::timeout(Duration::from_secs(30), metrics.recv()).await.expect("an update").unwrap().timesteps;
        for _ in 0..2 {
            let r = tokio::time::timeout(Duration::from_secs(30), metrics.recv()).await.expect("an update").unwrap();
            assert!(r.timesteps - at >= 256, "an update of {} steps after the size grew to 512", r.timesteps - at);
            at = r.timesteps;
        }
        stop_tx.send(true).unwrap();
        for t in tasks {
            t.await.expect("an actor task does not panic");
        }
        learner.stop().await.expect("a clean stop");
    });
}
