//! Faults at the process level (no Docker): a learner killed with SIGKILL while it writes
//! checkpoints always restarts from a complete one; a learner slower than its actors keeps its
//! memory bounded and counts what it drops. Both are heavy, so `scripts/test.sh` runs them
//! one at a time after the main suite (`--ignored --test-threads=1`).

use crate::common::{rt, spec_msg, status};
use pushback_common::config::Config;
use pushback_common::env::spec_for;
use pushback_common::ids::{ActorId, PolicyVersion};
use pushback_common::proto::{self, trainer_client::TrainerClient};
use pushback_common::spec::Fnv1a;
use pushback_common::tensors::TensorBag;
use pushback_common::trajectory::{Batch, BatchShape};
use pushback_tests::*;
use rand::{Rng, SeedableRng};
use std::path::Path;
use std::time::{Duration, Instant};

/// The newest checkpoint in `dir` that is complete by the test's own reading of the format:
/// manifest parses, tensors file has the recorded length and FNV-1a hash and parses.
fn newest_complete(dir: &Path) -> Option<(u64, u64)> {
    let mut manifests: Vec<_> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("ckpt-") && n.ends_with(".json"))
        })
        .collect();
    manifests.sort();
    manifests.iter().rev().find_map(|p| {
        let m: serde_json::Value = serde_json::from_slice(&std::fs::read(p).ok()?).ok()?;
        let bytes = std::fs::read(dir.join(m["tensors_file"].as_str()?)).ok()?;
        let mut h = Fnv1a::default();
        h.write(&bytes);
        let ok = bytes.len() as u64 == m["tensors_bytes"].as_u64()? && h.0 == m["tensors_fnv1a"].as_u64()?;
        if !(ok && TensorBag::from_bytes(&bytes).is_ok()) {
            return None;
        }
        Some((m["policy_version"].as_u64()?, m["timesteps"].as_u64()?))
    })
}

/// Files an interrupted write leaves: temp files, or tensors whose manifest is missing.
fn leftovers(dir: &Path) -> usize {
    let names: Vec<String> = std::fs::read_dir(dir)
        .map(|rd| rd.filter_map(|e| e.ok()?.file_name().into_string().ok()).collect())
        .unwrap_or_default();
    let tmp = names.iter().filter(|n| n.ends_with(".tmp")).count();
    let orphans = names
        .iter()
        .filter(|n| n.ends_with(".safetensors") && !names.contains(&n.replace(".safetensors", ".json")))
        .count();
    tmp + orphans
}

fn has_temp_file(dir: &Path) -> bool {
    std::fs::read_dir(dir)
        .map(|rd| rd.filter_map(Result::ok).any(|e| e.file_name().to_string_lossy().ends_with(".tmp")))
        .unwrap_or(false)
}

fn resumed_from(log: &str) -> Option<(u64, u64)> {
    let line = log.lines().find(|l| l.contains("resuming from checkpoint"))?;
    let field = |k: &str| line.split(&format!("{k}=")).nth(1)?.split_whitespace().next()?.parse().ok();
    Some((field("version")?, field("timesteps")?))
}

#[test]
#[ignore = "heavy: scripts/test.sh runs it serially"]
fn sigkill_while_checkpointing_always_restarts_from_a_complete_checkpoint() {
    const TRIALS: usize = 20;
    let dir = temp_dir("kill9");
    let run = dir.join("run");
    let ckpts = run.join("checkpoints");
    // A wide net makes each checkpoint ~20 MB, so writes take long enough for kills to land in
    // them; one checkpoint per update.
    let cfg = write_config(
        &dir,
        "[ppo]\nn_steps = 64\nhidden = 1024\nnum_minibatches = 4\nupdate_epochs = 2\n\
         [learner]\ncheckpoint_every = 1\nkeep_checkpoints = 2\n",
    );
    let listen = format!("127.0.0.1:{}", free_port());
    let url = format!("http://{listen}");
    let cfg_s = cfg.to_str().unwrap();
    let args = ["--steps", "1000000000", "--config", cfg_s];
    let mut actor: Option<Proc> = None;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(20);
    let (mut interrupted, mut last) = (0, None::<(u64, u64)>);
    for trial in 0..TRIALS {
        let log = dir.join(format!("learner-{trial}.stderr"));
        let (mut learner, _) = start_learner_with(
            &run,
            &Launch { listen: Some(&listen), args: &args, stderr: Some(&log), log: Some("info"), ..Launch::default() },
        );
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        match (trial, resumed_from(&text)) {
            (0, r) => assert_eq!(r, None, "a fresh run directory"),
            (_, Some(r)) => {
                assert_eq!(Some(r), last, "trial {trial}: resumed from the newest complete checkpoint");
            }
            (_, None) => panic!("trial {trial}: the learner did not resume:\n{text}"),
        }
        if actor.is_none() {
            actor = Some(start_actor_with(&url, 2, &Launch { log: Some("warn"), ..Launch::default() }));
        }
        // Let it write a few checkpoints, then kill it at a random moment.
        let start_version = last.map_or(0, |l| l.0);
        let deadline = Instant::now() + Duration::from_secs(60);
        while newest_complete(&ckpts).is_none_or(|(v, _)| v < start_version + 2) {
            assert!(Instant::now() < deadline, "trial {trial}: no new checkpoints");
            std::thread::sleep(Duration::from_millis(10));
        }
        if trial % 2 == 0 {
            // Half the kills land inside a write: as soon as a temp file shows up.
            let deadline = Instant::now() + Duration::from_secs(30);
            while !has_temp_file(&ckpts) {
                assert!(Instant::now() < deadline, "trial {trial}: no checkpoint write seen");
                std::thread::sleep(Duration::from_micros(500));
            }
        } else {
            // The others anywhere in the update/checkpoint cycle (~0.5 s here).
            std::thread::sleep(Duration::from_millis(rng.random_range(0..1000)));
        }
        // SIGKILL straight from this process: no fork of /bin/kill between seeing the write
        // and ending it.
        let _ = learner.child.kill();
        assert!(learner.wait_gone(Duration::from_secs(10)), "SIGKILL ends the learner");
        if leftovers(&ckpts) > 0 {
            interrupted += 1;
        }
        last = newest_complete(&ckpts);
        assert!(last.is_some(), "trial {trial}: no complete checkpoint left");
    }
    eprintln!("{interrupted} of {TRIALS} kills left a partly written checkpoint behind; every restart resumed");
    // Aimed kills can miss a write that finishes within the kill's latency (a fast disk);
    // some must land, or this test would not test what it says.
    assert!(interrupted >= 2, "only {interrupted} kills landed inside a checkpoint write");
    // The last kill's state loads too.
    let log = dir.join("learner-final.stderr");
    let (_learner, _) = start_learner_with(
        &run,
        &Launch { listen: Some(&listen), args: &args, stderr: Some(&log), log: Some("info"), ..Launch::default() },
    );
    assert_eq!(resumed_from(&std::fs::read_to_string(&log).unwrap()), last);
    // Twenty kills, many between an update's log row and its checkpoint: the logs still tell one
    // history, iterations and timesteps strictly increasing, episodes never back in time.
    let (header, rows) = read_csv(&run.join("progress.csv"));
    let full: Vec<&Vec<String>> = rows.iter().filter(|r| r.len() == header.len()).collect();
    for name in ["iteration", "timesteps"] {
        let k = header.iter().position(|h| h == name).expect("a progress column");
        let v: Vec<u64> = full.iter().map(|r| r[k].parse().expect("an integer")).collect();
        assert!(v.windows(2).all(|w| w[0] < w[1]), "progress.csv {name} not strictly increasing: {v:?}");
    }
    let (header, rows) = read_csv(&run.join("episodes.csv"));
    let k = header.iter().position(|h| h == "timesteps").expect("a timesteps column");
    let v: Vec<u64> = rows.iter().filter(|r| r.len() == header.len()).filter_map(|r| r[k].parse().ok()).collect();
    assert!(v.windows(2).all(|w| w[0] <= w[1]), "episodes.csv went back in time");
    // TensorBoard's file too: every CRC checks and its steps never go back.
    let tb = pushback_learner::tensorboard::event_file(&run.join("tb")).unwrap().expect("an event file");
    let events = pushback_learner::tensorboard::read_events(&tb).expect("every record's CRCs check after 20 kills");
    let steps: Vec<i64> = events[1..].iter().map(|e| e.step).collect();
    assert!(steps.windows(2).all(|w| w[0] < w[1]), "TensorBoard steps not strictly increasing: {steps:?}");
}

/// A valid cart-pole batch for `actor` with `envs` envs of `n_steps` steps.
fn synthetic_batch(actor: u64, envs: usize, n_steps: usize) -> proto::TrajectoryBatch {
    let cfg = Config::default();
    let spec = spec_for(cfg.task, &cfg.env);
    let shape = BatchShape { n_steps, num_envs: envs, obs_dim: spec.obs_dim(), act_dim: spec.act_dim() };
    // Actions at the fresh policy's mean with its density there, so the update guard takes
    // the batches (with fixed synthetic log-probs a fast learner drifted past its KL bound and
    // refused most updates from then on).
    let mut b = Batch::synthetic(ActorId(actor), PolicyVersion(0), spec.hash(), shape)
        .at_fresh_policy_mean(cfg.ppo.log_std_init);
    b.terminated = (0..n_steps * envs).map(|i| i % 50 == 49).collect();
    b.into()
}

#[test]
#[ignore = "heavy: scripts/test.sh runs it serially"]
fn actors_outpacing_a_slow_learner_meet_bounded_memory_and_counted_drops() {
    const ACTORS: u64 = 16;
    const ENVS: usize = 16;
    const N_STEPS: usize = 512;
    const SECONDS: u64 = 60;
    /// The stated bound: the learner's own footprint (~40 MiB) plus the queue (8 batches), one
    /// batch per open upload (16) and the pending update (16 batches, and the queue's 8 that
    /// async mode takes into it) at ~0.4 MiB each, with
    /// generous room for allocator slack and HTTP/2 buffers.
    const BOUND_MIB: u64 = 256;
    let dir = temp_dir("backpressure");
    // Async, so every batch is wanted; a 10-epoch update over 16 batches (131k steps) takes
    // seconds while the actors send far more: the learner is the bottleneck (at a tiny step
    // size, which an update's cost does not depend on, see `synthetic_batch`).
    let cfg = write_config(
        &dir,
        &format!(
            "mode = \"async\"\nmax_policy_lag = 1000000\nenvs_per_actor = {ENVS}\n\
             [ppo]\nn_steps = {N_STEPS}\nnum_minibatches = 8\nupdate_epochs = 10\nlearning_rate = 1e-9\n\
             [learner]\nqueue_batches = 8\nqueue_wait_s = 0.2\n"
        ),
    );
    let (learner, url) =
        start_learner(&dir.join("run"), &["--steps", "100000000000", "--config", cfg.to_str().unwrap()]);
    let pid = learner.pid();
    let rt = rt();
    let (samples, snap) = rt.block_on(async {
        let mut tasks = Vec::new();
        for _ in 0..ACTORS {
            let url = url.clone();
            let spec = spec_msg();
            tasks.push(tokio::spawn(async move {
                let mut c = TrainerClient::connect(url).await.expect("connects");
                let reg = proto::RegisterRequest {
                    spec: Some(spec),
                    build_version: "synthetic".into(),
                    num_envs: ENVS as u32,
                };
                let id = c.register(reg).await.expect("register").into_inner().actor_id;
                // Subscribed, so the learner counts it live and sizes its async batch for it.
                let mut w =
                    c.subscribe_weights(proto::SubscribeWeightsRequest { actor_id: id }).await.unwrap().into_inner();
                tokio::spawn(async move { while let Ok(Some(_)) = w.message().await {} });
                let batch = synthetic_batch(id, ENVS, N_STEPS);
                // As fast as HTTP/2 flow control lets the stream go.
                let _ = c.upload_trajectories(tokio_stream::iter(std::iter::repeat(batch))).await;
            }));
        }
        let mut samples = Vec::new();
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(SECONDS) {
            samples.push((t0.elapsed().as_secs_f64(), rss_kib(pid).expect("the learner is alive")));
            tokio::time::sleep(Duration::from_millis(250)).await;
        }
        let snap = status(&url).await;
        for t in tasks {
            t.abort();
        }
        (samples, snap)
    });
    let max = samples.iter().map(|s| s.1).max().unwrap();
    let early = samples.iter().filter(|s| s.0 < 20.0).map(|s| s.1).max().unwrap();
    let late = samples.iter().filter(|s| s.0 >= 40.0).map(|s| s.1).max().unwrap();
    let drops: std::collections::HashMap<_, _> =
        snap.dropped_batches.iter().map(|d| (d.reason.clone(), d.count)).collect();
    let accepted = snap.timesteps / (N_STEPS * ENVS) as u64;
    eprintln!(
        "backpressure: {ACTORS} synthetic actors for {SECONDS} s: learner RSS max {:.1} MiB (first 20 s {:.1}, last 20 s {:.1}), \
         bound {BOUND_MIB} MiB; {} updates, {accepted} batches trained on, drops {drops:?}",
        max as f64 / 1024.0,
        early as f64 / 1024.0,
        late as f64 / 1024.0,
        snap.policy_version
    );
    assert!(max < BOUND_MIB * 1024, "RSS {max} KiB exceeds the bound");
    assert!(late <= early + early / 4 + 16 * 1024, "RSS kept growing: {early} KiB early, {late} KiB late");
    assert!(drops.get("queue_full").copied().unwrap_or(0) > 0, "drops are counted: {drops:?}");
    assert!(snap.policy_version >= 2, "the learner kept updating: {snap:?}");
    // Its tiny steps keep the policy the fresh one the batches assume: every update applies.
    assert_eq!(drops.get("non_finite_update").copied().unwrap_or(0), 0, "no update refused: {drops:?}");
    drop(learner);
}

/// Registers and subscribes like an actor, then never uploads: a hung actor, not a dead one.
async fn hung_actor(url: &str) -> tokio::task::JoinHandle<()> {
    let spec = spec_msg();
    let mut c = TrainerClient::connect(url.to_string()).await.expect("connects");
    let reg = proto::RegisterRequest { spec: Some(spec), build_version: "hung".into(), num_envs: 4 };
    let id = c.register(reg).await.expect("register").into_inner().actor_id;
    let mut w = c.subscribe_weights(proto::SubscribeWeightsRequest { actor_id: id }).await.unwrap().into_inner();
    tokio::spawn(async move { while let Ok(Some(_)) = w.message().await {} })
}

#[test]
fn sync_updates_go_on_past_a_hung_actor_by_timeout_or_quorum_and_say_so() {
    for (name, learner_cfg) in [("timeout", "sync_timeout_s = 1.0\n"), ("quorum", "sync_quorum = 0.5\n")] {
        let dir = temp_dir(&format!("hung-{name}"));
        let cfg = write_config(&dir, &format!("[learner]\n{learner_cfg}"));
        let (_learner, url) =
            start_learner(&dir.join("run"), &["--steps", "100000000", "--config", cfg.to_str().unwrap()]);
        let rt = rt();
        rt.block_on(async {
            let hung = hung_actor(&url).await;
            let _real = start_actor(&url, 4);
            let t0 = Instant::now();
            let m = crate::common::wait_until(&url, Duration::from_secs(60), |m| m.policy_version >= 3).await;
            assert!(m.partial, "{name}: updates without the hung actor are marked partial");
            assert_eq!(m.connected_actors, 2, "{name}: the hung actor is still connected");
            // Timeout: about a second per update; quorum: no waiting at all.
            let secs = t0.elapsed().as_secs_f64();
            match name {
                "timeout" => assert!(secs >= 2.0, "three updates cannot beat three 1 s timeouts ({secs:.2} s)"),
                _ => assert!(secs < 20.0, "quorum updates do not wait for timeouts ({secs:.2} s)"),
            }
            hung.abort();
        });
    }
}

/// The 60-second version of the documented soak (docs/soak.md): a learner process in async
/// mode checkpointing after every update, 16 synthetic actors. Descriptors and threads must
/// stay flat and training must move. With one malloc arena RSS grew 0–0.3 MiB from 20 s to
/// 60 s and its largest step in 30 minutes was 8.4 MiB (docs/soak.md); 48 MiB of growth in
/// 40 s (1.2 MiB/s) fails as a leak without calling a loaded CI machine's noise one.
#[test]
#[ignore = "heavy: scripts/test.sh runs it serially"]
fn a_minute_of_soak_leaves_memory_files_and_threads_flat() {
    let out = std::process::Command::new(bin("pushback"))
        .args(["bench", "soak", "--seconds", "60", "--sample-seconds", "10", "--actors", "16", "--rss-slack-mib", "48"])
        .output()
        .expect("running pushback bench soak");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "soak failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("flat: within"), "no verdict:\n{stdout}");
    let rows = stdout.lines().filter(|l| l.trim_start().chars().next().is_some_and(|c| c.is_ascii_digit())).count();
    assert!(rows >= 6, "a sample every 10 s for 60 s:\n{stdout}");
}

/// The soak's learner is a child process: killing the bench with SIGKILL (no cleanup runs)
/// must not leave that learner training on both cores forever.
#[test]
#[ignore = "heavy: scripts/test.sh runs it serially"]
fn a_killed_soak_bench_takes_its_learner_down_with_it() {
    use std::io::BufRead;
    let mut bench = std::process::Command::new(bin("pushback"))
        .args(["bench", "soak", "--seconds", "600", "--sample-seconds", "5"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("starting pushback bench soak");
    let mut first = String::new();
    std::io::BufReader::new(bench.stdout.take().expect("piped")).read_line(&mut first).expect("reading the bench");
    let learner: u32 = first
        .split("learner pid ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no learner pid in {first:?}"));
    // Running, not a zombie: a zombie's /proc status has no VmRSS.
    let running = |pid: u32| rss_kib(pid).is_some();
    assert!(running(learner), "the learner {learner} should run while the bench does");
    std::thread::sleep(Duration::from_secs(2));
    bench.kill().expect("SIGKILL to the bench");
    bench.wait().expect("reaping the bench");
    let deadline = Instant::now() + Duration::from_secs(30);
    while running(learner) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    let _ = std::fs::remove_dir_all(std::env::temp_dir().join(format!("pushback-soak-{}", bench.id())));
    assert!(!running(learner), "learner {learner} still runs 30 s after its bench was killed");
}
