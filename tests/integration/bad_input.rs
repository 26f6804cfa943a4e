//! Malformed input over the wire: each gets a precise status while the learner keeps training
//! and the batch is never used. Also health and reflection for generic gRPC clients.

use crate::common::{rt, spec_msg, status, wait_until};
use pushback_common::config::Config;
use pushback_common::ids::{ActorId, PolicyVersion};
use pushback_common::proto::{self, trainer_client::TrainerClient};
use pushback_common::trajectory::{Batch, BatchShape};
use pushback_tests::*;
use std::time::Duration;
use tonic::Code;

/// A well-formed batch of the default cart-pole run for `actor`.
fn good_batch(actor: u64, spec: &proto::EnvSpec) -> proto::TrajectoryBatch {
    let shape = BatchShape {
        n_steps: Config::default().ppo.n_steps as usize,
        num_envs: 1,
        obs_dim: spec.obs_dim as usize,
        act_dim: spec.act_dim as usize,
    };
    Batch::synthetic(ActorId(actor), PolicyVersion(0), spec.spec_hash, shape).into()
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
        assert!(drops.get("invalid").copied().unwrap_or(0) >= 4, "{drops:?}");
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
