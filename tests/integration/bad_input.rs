//! Malformed input over the wire: each gets a precise status while the learner keeps training
//! and the batch is never used. Also health and reflection for generic gRPC clients.

use crate::common::{fake_actor, rt, spec_msg, status, wait_until};
use pushback_common::config::Config;
use pushback_common::ids::{ActorId, PolicyVersion};
use pushback_common::proto::{self, trainer_client::TrainerClient};
use pushback_common::trajectory::{Batch, BatchShape};
use pushback_tests::*;
use std::time::Duration;
use tonic::Code;

/// A well-formed one-env batch of the default cart-pole run for `actor` at `version`.
fn batch_at(actor: u64, version: u64, spec: &proto::EnvSpec) -> proto::TrajectoryBatch {
    let shape = BatchShape {
        n_steps: Config::default().ppo.n_steps as usize,
        num_envs: 1,
        obs_dim: spec.obs_dim as usize,
        act_dim: spec.act_dim as usize,
    };
    Batch::synthetic(ActorId(actor), PolicyVersion(version), spec.spec_hash, shape).into()
}

async fn upload(
    client: &mut TrainerClient<tonic::transport::Channel>,
    b: proto::TrajectoryBatch,
) -> Result<proto::UploadSummary, tonic::Status> {
    client.upload_trajectories(tokio_stream::iter(vec![b])).await.map(|r| r.into_inner())
}

#[test]
fn malformed_rpcs_get_precise_statuses_and_training_goes_on() {
    let dir = temp_dir("bad");
    let (_learner, url) = start_learner(&dir, &["--steps", "100000000"]);
    let _actor = start_actor(&url, 4);
    let rt = rt();
    rt.block_on(async {
        wait_until(&url, Duration::from_secs(120), |m| m.policy_version >= 1).await;
        let mut client = TrainerClient::connect(url.clone())
            .await
            .expect("connects")
            .max_encoding_message_size(256 * 1024 * 1024)
            .max_decoding_message_size(256 * 1024 * 1024);
        let spec = spec_msg();

        // Registration with a spec from another build.
        let mut wrong = spec.clone();
        wrong.spec_hash ^= 1;
        let err = client
            .register(proto::RegisterRequest { spec: Some(wrong), build_version: "0.0.0".into(), num_envs: 1 })
            .await
            .unwrap_err();
        assert_eq!(err.code(), Code::FailedPrecondition, "{err:?}");
        assert!(err.message().contains("spec mismatch"), "{}", err.message());

        // A registered fake actor (never subscribed, so sync updates do not wait for it).
        let reg = client
            .register(proto::RegisterRequest { spec: Some(spec.clone()), build_version: "test".into(), num_envs: 1 })
            .await
            .expect("register")
            .into_inner();
        let id = reg.actor_id;
        let before = status(&url).await;
        // Bad batches claim the current version: accepted by mistake, they would be trained on
        // (not dropped as stale), and the step count below would show it.
        let good_batch = |actor: u64, spec: &proto::EnvSpec| batch_at(actor, before.policy_version, spec);

        let mut b = good_batch(id, &spec);
        b.obs_dim = 5;
        b.observations = vec![0.0; b.n_steps as usize * 5];
        b.final_observations = vec![0.0; 5];
        let e = upload(&mut client, b).await.unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "wrong dims: {e:?}");

        let mut b = good_batch(id, &spec);
        b.observations.pop();
        let e = upload(&mut client, b).await.unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "short array: {e:?}");
        assert!(e.message().contains("observations"), "{}", e.message());

        let mut b = good_batch(id, &spec);
        b.rewards[7] = f32::NAN;
        let e = upload(&mut client, b).await.unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "NaN: {e:?}");
        assert!(e.message().contains("rewards"), "{}", e.message());

        let mut b = good_batch(id, &spec);
        b.observations[0] = f32::INFINITY;
        let e = upload(&mut client, b).await.unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "inf: {e:?}");

        let mut b = good_batch(id, &spec);
        b.rewards[3] = 1e30;
        let e = upload(&mut client, b).await.unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "1e30 reward: {e:?}");
        assert!(e.message().contains("beyond the bound"), "{}", e.message());

        let mut b = good_batch(id, &spec);
        let one = b.episodes.first().copied().unwrap_or_default();
        b.episodes = vec![one; b.rewards.len() + 1];
        let e = upload(&mut client, b).await.unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "too many episode summaries: {e:?}");
        // Five million: each would have been a flushed episodes.csv row on the trainer thread.
        let mut b = good_batch(id, &spec);
        b.episodes = vec![proto::EpisodeSummary { length: 3, episode_return: 1.0, ending: 1 }; 5_000_000];
        let e = upload(&mut client, b).await.unwrap_err();
        assert!(matches!(e.code(), Code::InvalidArgument | Code::ResourceExhausted), "5M episode summaries: {e:?}");
        assert!(e.message().contains("episode") || e.message().contains("message"), "{}", e.message());

        let mut b = good_batch(id, &spec);
        b.policy_version = 1_000_000;
        let e = upload(&mut client, b).await.unwrap_err();
        assert_eq!(e.code(), Code::FailedPrecondition, "future version: {e:?}");

        let b = good_batch(987_654_321, &spec);
        let e = upload(&mut client, b).await.unwrap_err();
        assert_eq!(e.code(), Code::FailedPrecondition, "unknown actor: {e:?}");

        let mut b = good_batch(id, &spec);
        b.spec_hash ^= 0xff;
        let e = upload(&mut client, b).await.unwrap_err();
        assert_eq!(e.code(), Code::FailedPrecondition, "spec hash: {e:?}");

        // Over the 64 MiB bound.
        let mut b = good_batch(id, &spec);
        b.observations = vec![0.0; 17 * 1024 * 1024];
        let e = upload(&mut client, b).await.unwrap_err();
        assert_eq!(e.code(), Code::ResourceExhausted, "oversize: {e:?}");
        assert!(e.message().contains("message limit"), "{}", e.message());

        // Training went on, and none of the bad batches was trained on: the step counter moved
        // only in whole updates of the real actor (n_steps × 4 envs).
        // The oversize refusal is counted where the transport gives up on the stream, which can
        // land after the next update's metrics; wait for it too rather than race it.
        let after = wait_until(&url, Duration::from_secs(120), |m| {
            m.policy_version >= before.policy_version + 2
                && m.dropped_batches.iter().any(|d| d.reason == "too_large" && d.count >= 1)
        })
        .await;
        let per_update = u64::from(Config::default().ppo.n_steps) * 4;
        assert_eq!(after.timesteps % per_update, 0, "timesteps {} include foreign steps", after.timesteps);
        let drops: std::collections::HashMap<_, _> =
            after.dropped_batches.iter().map(|d| (d.reason.as_str(), d.count)).collect();
        assert!(drops.get("invalid").copied().unwrap_or(0) >= 6, "{drops:?}");
        assert!(drops.get("future_version").copied().unwrap_or(0) >= 1, "{drops:?}");
        assert!(drops.get("too_large").copied().unwrap_or(0) >= 1, "{drops:?}");

        // Standard health and reflection answer generic clients.
        let channel = tonic::transport::Channel::from_shared(url.clone())
            .expect("a URL")
            .connect()
            .await
            .expect("health connects");
        let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
        let h = health
            .check(tonic_health::pb::HealthCheckRequest { service: "pushback.v1.Trainer".into() })
            .await
            .expect("health check")
            .into_inner();
        assert_eq!(h.status, tonic_health::pb::health_check_response::ServingStatus::Serving as i32);
    });
}

/// Learner settings that cannot work are refused before anything starts: a sentence naming the
/// setting, exit code 2, no run directory contents.
#[test]
fn impossible_learner_settings_exit_2_naming_the_setting() {
    let dir = temp_dir("bad-settings");
    for (toml, field) in [
        ("[learner]\nthreads = 0\n", "learner.threads"),
        ("[learner]\nthreads = 100000\n", "learner.threads"),
        ("[ppo]\nbatch_steps = 1000\n", "ppo.batch_steps"),
        ("[ppo]\nmin_rollout_steps = 0\n", "ppo.min_rollout_steps"),
        ("[learner]\nmax_refused_updates = 0\n", "learner.max_refused_updates"),
        // The action-space study's settings (issue #25): an empty joint set.
        ("[env.ras.action]\njoints = []\n", "env.ras.action.joints"),
        ("[env.ras.push]\ndirection = { angle = -181.0 }\n", "env.ras.push.direction.angle"),
        // A push curriculum that starts above its ceiling.
        ("[env.ras.push.curriculum]\nstart = 80.0\nceiling = 70.0\n", "env.ras.push.curriculum.start"),
    ] {
        let cfg = write_config(&dir, toml);
        let run = dir.join(field);
        let out = std::process::Command::new(bin("pushback"))
            .args(["local", "--task", "ras", "--steps", "10000", "--no-progress", "--run"])
            .arg(&run)
            .arg("--config")
            .arg(&cfg)
            .output()
            .expect("running pushback local");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{toml}: {err}");
        assert!(err.contains(field), "{toml}: {err}");
        assert!(!run.join("checkpoints").exists(), "{toml}: a run was started");
    }
}

/// One finite but absurd batch (every log-prob −100) used to turn the policy head NaN in one
/// update, and the NaN weights were broadcast and checkpointed. Now an update holding only such
/// batches is refused and rolled back, its batches are counted as `non_finite_update`, health
/// turns NOT_SERVING after `learner.max_refused_updates` refusals in a row, and the first update
/// that applies again makes it SERVING.
#[test]
fn poisoned_batches_are_refused_and_repeated_refusals_turn_health_not_serving() {
    let dir = temp_dir("poison");
    let n_steps = Config::default().ppo.n_steps;
    let cfg = write_config(
        &dir,
        &format!("envs_per_actor = 1\n[ppo]\nbatch_steps = {n_steps}\n[learner]\nmax_refused_updates = 2\n"),
    );
    let run = dir.join("run");
    let cfg_arg = cfg.to_str().expect("a UTF-8 path");
    let (_learner, url) = start_learner(&run, &["--steps", "100000000", "--mode", "async", "--config", cfg_arg]);
    let rt = rt();
    rt.block_on(async {
        let (mut client, spec, actor) = fake_actor(&url).await;
        let serving = || serving(&url);
        assert!(serving().await, "not SERVING at start");
        // Each poisoned batch alone makes an update (batch_steps = one batch); wait for its
        // refusal (the version moves on, the step counter does not) before the next.
        for k in 1..=2u64 {
            let v = status(&url).await.policy_version;
            let mut b = batch_at(actor, v, &spec);
            b.log_probs.iter_mut().for_each(|x| *x = -100.0);
            upload(&mut client, b).await.expect("a well-formed batch is accepted");
            let t0 = std::time::Instant::now();
            loop {
                let s = status(&url).await;
                if s.policy_version > v {
                    assert_eq!(s.timesteps, 0, "a poisoned batch was trained on");
                    let refused = s.dropped_batches.iter().find(|d| d.reason == "non_finite_update");
                    assert_eq!(refused.map(|d| d.count), Some(k), "{:?}", s.dropped_batches);
                    break;
                }
                assert!(t0.elapsed() < Duration::from_secs(60), "no update after poisoned batch {k}");
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
        let t0 = std::time::Instant::now();
        while serving().await {
            assert!(t0.elapsed() < Duration::from_secs(10), "still SERVING after two refused updates");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let (code, err) = health_command(&url).await;
        assert_eq!(code, Some(1), "{err}");
        assert!(err.contains("NOT_SERVING") && err.contains("updates in a row were refused"), "{err}");
        assert!(status(&url).await.unhealthy.contains("refused"));
        // A sound batch trains, finitely, and health recovers.
        let v = status(&url).await.policy_version;
        upload(&mut client, batch_at(actor, v, &spec)).await.expect("accepted");
        let m = wait_until(&url, Duration::from_secs(60), |m| m.timesteps > 0).await;
        assert_eq!(m.timesteps, u64::from(n_steps), "only the sound batch was trained on");
        for (name, x) in [("policy_loss", m.policy_loss), ("value_loss", m.value_loss), ("grad_norm", m.grad_norm)] {
            assert!(x.is_finite(), "{name} = {x}");
        }
        let t0 = std::time::Instant::now();
        while !serving().await {
            assert!(t0.elapsed() < Duration::from_secs(10), "NOT_SERVING after an update applied");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
}

/// `pushback health URL`: its exit code and stderr.
async fn health_command(url: &str) -> (Option<i32>, String) {
    let out = tokio::process::Command::new(bin("pushback"))
        .args(["health", url])
        .output()
        .await
        .expect("running pushback health");
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// Whether gRPC health says the Trainer service is SERVING.
async fn serving(url: &str) -> bool {
    let channel =
        tonic::transport::Channel::from_shared(url.to_string()).expect("a URL").connect().await.expect("connects");
    let r = tonic_health::pb::health_client::HealthClient::new(channel)
        .check(tonic_health::pb::HealthCheckRequest { service: "pushback.v1.Trainer".into() })
        .await
        .expect("health check")
        .into_inner();
    r.status == tonic_health::pb::health_check_response::ServingStatus::Serving as i32
}

/// A trainer stuck in an update while batches queue turns health NOT_SERVING once
/// `learner.stall_timeout_s` passes. (An update of a million epochs stands in for a hung one; a
/// learner that is merely waiting for batches updates at the sync timeout, which the stall
/// timeout must exceed.)
#[test]
fn a_trainer_stuck_while_batches_wait_turns_health_not_serving() {
    let dir = temp_dir("stall");
    let cfg = write_config(
        &dir,
        "envs_per_actor = 1\n[ppo]\nupdate_epochs = 1000000\n[learner]\nsync_timeout_s = 0.5\nstall_timeout_s = 2.0\n",
    );
    let cfg_arg = cfg.to_str().expect("a UTF-8 path");
    let (_learner, url) =
        start_learner(&dir.join("run"), &["--steps", "100000000", "--mode", "async", "--config", cfg_arg]);
    let rt = rt();
    rt.block_on(async {
        let (mut client, spec, actor) = fake_actor(&url).await;
        assert!(serving(&url).await, "not SERVING at start");
        // The first batch starts the endless update at the timeout; the second waits for it.
        upload(&mut client, batch_at(actor, 0, &spec)).await.expect("accepted");
        tokio::time::sleep(Duration::from_secs(1)).await;
        upload(&mut client, batch_at(actor, 0, &spec)).await.expect("accepted");
        let t0 = std::time::Instant::now();
        while serving(&url).await {
            assert!(t0.elapsed() < Duration::from_secs(20), "still SERVING with a stuck trainer and a batch waiting");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        assert!(t0.elapsed() >= Duration::from_millis(500), "NOT_SERVING before the stall timeout");
        let (code, err) = health_command(&url).await;
        assert_eq!(code, Some(1), "{err}");
        assert!(err.contains("NOT_SERVING") && err.contains("stall_timeout_s"), "{err}");
    });
}

/// A batch whose rewards explode (every one 9·10⁵, inside the wire's bound) with reward
/// normalisation off: the value loss reaches ~10¹⁶, yet the update that takes it is finite or
/// refused, never applied with a NaN; the broadcast weights stay finite and a sound batch
/// trains after it.
#[test]
fn an_exploding_reward_batch_leaves_every_broadcast_weight_finite() {
    let dir = temp_dir("explode");
    let n_steps = Config::default().ppo.n_steps;
    let cfg = write_config(&dir, &format!("envs_per_actor = 1\n[ppo]\nbatch_steps = {n_steps}\nnorm_reward = false\n"));
    let cfg_arg = cfg.to_str().expect("a UTF-8 path");
    let (_learner, url) =
        start_learner(&dir.join("run"), &["--steps", "100000000", "--mode", "async", "--config", cfg_arg]);
    rt().block_on(async {
        let (mut client, spec, actor) = fake_actor(&url).await;
        let mut weights = client
            .subscribe_weights(proto::SubscribeWeightsRequest { actor_id: actor })
            .await
            .expect("subscribe")
            .into_inner();
        let mut b = batch_at(actor, 0, &spec);
        b.rewards.iter_mut().for_each(|r| *r = 9e5);
        upload(&mut client, b).await.expect("a batch inside the bounds is accepted");
        let v1 = loop {
            let w = weights.message().await.expect("the weights stream").expect("weights");
            if w.policy_version >= 1 {
                break w;
            }
        };
        let bag = pushback_common::tensors::TensorBag::from_bytes(&v1.safetensors).expect("safetensors");
        bag.check_finite().expect("every broadcast tensor is finite");
        let s = status(&url).await;
        let refused = s.dropped_batches.iter().find(|d| d.reason == "non_finite_update").map_or(0, |d| d.count);
        match s.last_update {
            Some(m) => {
                for (name, x) in
                    [("policy_loss", m.policy_loss), ("value_loss", m.value_loss), ("grad_norm", m.grad_norm)]
                {
                    assert!(x.is_finite(), "an applied update with {name} = {x}");
                }
            }
            None => assert_eq!(refused, 1, "neither applied nor refused: {s:?}"),
        }
        upload(&mut client, batch_at(actor, v1.policy_version, &spec)).await.expect("accepted");
        let m = wait_until(&url, Duration::from_secs(60), |m| m.policy_version > v1.policy_version && m.timesteps > 0)
            .await;
        assert!(m.value_loss.is_finite() && m.grad_norm.is_finite(), "{m:?}");
    });
}

/// `pushback eval` and `report` on inputs that are not what they need: exit 2 and a sentence.
#[test]
fn eval_and_report_refuse_unknown_policies_and_foreign_files_with_exit_2() {
    let dir = temp_dir("eval-bad");
    let run = |args: &[&str]| {
        let out = std::process::Command::new(bin("pushback")).args(args).output().expect("running pushback");
        (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    let (code, err) = run(&["eval", "--policy", "no-such-policy", "--steps", "100"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("neither `baseline` nor a run directory"), "{err}");
    let (code, err) = run(&["eval", "--policy", "baseline", "--until-falls", "0"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--until-falls must be at least 1"), "{err}");
    let empty = dir.join("empty.json");
    std::fs::write(&empty, "").unwrap();
    let foreign = dir.join("foreign.json");
    std::fs::write(&foreign, r#"{"hello": "world"}"#).unwrap();
    for f in [&empty, &foreign] {
        let out_dir = dir.join("report");
        let (code, err) =
            run(&["report", "--policy", &format!("x={}", f.display()), "--out", out_dir.to_str().expect("utf-8")]);
        assert_eq!(code, Some(2), "{err}");
        assert!(err.contains("is not a pushback eval result"), "{err}");
    }
    let map_dir = dir.join("map");
    let map_out = map_dir.to_str().expect("utf-8");
    let (code, err) = run(&["eval", "capability", "--policy", "baseline", "--directions", "0", "--out", map_out]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--directions is 0, it must be 1 to 360"), "{err}");
    let (code, err) = run(&["eval", "capability", "--policy", "no-such-policy", "--out", map_out]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("neither `baseline` nor a run directory"), "{err}");
    let (code, err) = run(&["eval", "capability", "--policy", "baseline", "--speeds", "50:20:10", "--out", map_out]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("FROM ≤ TO"), "{err}");
    assert!(!map_dir.join("baseline.json").exists(), "a refused map wrote a result");
    // A kept map is reused only on the robot it was made on.
    let small = ["eval", "capability", "--policy", "baseline", "--directions", "1", "--speeds", "10", "--trials", "1"];
    let (code, err) = run(&[&small[..], &["--out", map_out][..]].concat());
    assert_eq!(code, Some(0), "{err}");
    let real = dir.join("real-nao.toml");
    std::fs::write(&real, "[env.nao]\nprofile = \"nao-v5\"\n").unwrap();
    let (code, err) = run(&[&small[..], &["--config", real.to_str().expect("utf-8"), "--out", map_out][..]].concat());
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("holds a map with other settings") && err.contains("robot profile"), "{err}");
}
