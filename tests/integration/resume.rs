//! Ctrl-C, resume, and determinism of `pushback local`.

use pushback_common::tensors::TensorBag;
use pushback_tests::*;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn local(args: &[&str]) -> Proc {
    let child = Command::new(bin("pushback"))
        .arg("local")
        .args(args)
        .arg("--no-progress")
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("starting pushback local");
    Proc { child, name: "local".into() }
}

fn newest_manifest(run: &std::path::Path) -> serde_json::Value {
    let mut names: Vec<_> = std::fs::read_dir(run.join("checkpoints"))
        .expect("checkpoints dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    names.sort();
    let p = names.last().expect("a manifest");
    serde_json::from_slice(&std::fs::read(p).expect("read manifest")).expect("manifest JSON")
}

fn adam_steps(run: &std::path::Path, manifest: &serde_json::Value) -> f64 {
    let f = run.join("checkpoints").join(manifest["tensors_file"].as_str().expect("file name"));
    let bag = TensorBag::from_bytes(&std::fs::read(f).expect("read tensors")).expect("safetensors");
    bag.f64("adam.t", &[1]).expect("adam.t")[0]
}

#[test]
fn ctrl_c_checkpoints_and_resume_continues_counters() {
    let dir = temp_dir("resume");
    let run = dir.join("run");
    let run_s = run.to_str().expect("utf-8 path");
    let mut p = local(&["--actors", "1", "--envs-per-actor", "2", "--steps", "100000000", "--run", run_s]);
    // Wait (bounded) for a few updates in progress.csv, then interrupt.
    let deadline = Instant::now() + Duration::from_secs(120);
    while std::fs::read_to_string(run.join("progress.csv")).map(|t| t.lines().count()).unwrap_or(0) < 4 {
        assert!(Instant::now() < deadline, "no progress rows");
        std::thread::sleep(Duration::from_millis(50));
    }
    p.signal("INT");
    assert_eq!(p.wait_exit(Duration::from_secs(60)), Some(0), "Ctrl-C exits 0");
    let m1 = newest_manifest(&run);
    let (h, rows) = read_csv(&run.join("progress.csv"));
    let last_version: u64 = column(&h, &rows, "policy_version").last().unwrap().parse().unwrap();
    let last_steps: u64 = column(&h, &rows, "timesteps").last().unwrap().parse().unwrap();
    assert_eq!(m1["policy_version"].as_u64(), Some(last_version), "the interrupt checkpoint is the newest update");
    assert_eq!(m1["timesteps"].as_u64(), Some(last_steps));
    let t1 = adam_steps(&run, &m1);
    assert!(t1 > 0.0);
    let n1 = rows.len();

    // A fresh run refuses to reuse the directory.
    let mut again = local(&["--actors", "1", "--run", run_s, "--steps", "1000"]);
    assert_eq!(
        again.wait_exit(Duration::from_secs(60)),
        Some(2),
        "reusing a run directory without --resume is refused"
    );

    let target = last_steps + 3 * 512;
    let mut r = local(&["--resume", run_s, "--steps", &target.to_string()]);
    assert_eq!(r.wait_exit(Duration::from_secs(120)), Some(0));
    let (h, rows) = read_csv(&run.join("progress.csv"));
    let versions: Vec<u64> = column(&h, &rows, "policy_version").iter().map(|v| v.parse().unwrap()).collect();
    let steps: Vec<u64> = column(&h, &rows, "timesteps").iter().map(|v| v.parse().unwrap()).collect();
    assert_eq!(versions[n1], last_version + 1, "the policy version continues");
    assert_eq!(steps[n1], last_steps + 512, "the timestep counter continues (1 actor × 2 envs × 256 steps per update)");
    let m2 = newest_manifest(&run);
    assert_eq!(m2["policy_version"].as_u64(), Some(*versions.last().unwrap()));
    let updates = (versions.len() - n1) as f64;
    let mb = 8.0 * 10.0; // cart-pole preset: 8 minibatches × 10 epochs per update
    assert_eq!(adam_steps(&run, &m2), t1 + updates * mb, "Adam's step count continues");
}

/// Two actor processes, sync mode: the same seed repeats losses and episode statistics
/// whichever actor's batch reaches the learner first.
#[test]
fn sync_runs_repeat_their_losses_and_episode_statistics() {
    let dir = temp_dir("determinism");
    let mut logs = Vec::new();
    for k in 0..2 {
        let run = dir.join(format!("run{k}"));
        let mut p = local(&[
            "--actors",
            "2",
            "--envs-per-actor",
            "2",
            "--steps",
            "8192",
            "--seed",
            "11",
            "--run",
            run.to_str().unwrap(),
        ]);
        assert_eq!(p.wait_exit(Duration::from_secs(120)), Some(0));
        let (h, rows) = read_csv(&run.join("progress.csv"));
        let cols: Vec<Vec<String>> =
            ["losses/policy_loss", "losses/value_loss", "losses/approx_kl", "eplenmean", "eprewmean"]
                .iter()
                .map(|c| column(&h, &rows, c))
                .collect();
        logs.push(cols);
    }
    assert_eq!(logs[0][0].len(), 8);
    assert_eq!(logs[0], logs[1], "same seed, sync, two actors: identical losses and episode statistics");
}

fn tensors(run: &std::path::Path, manifest: &serde_json::Value) -> TensorBag {
    let f = run.join("checkpoints").join(manifest["tensors_file"].as_str().expect("file name"));
    TensorBag::from_bytes(&std::fs::read(f).expect("read tensors")).expect("safetensors")
}

/// `--init-from`: a fresh run starts from another run's weights and observation statistics
/// with its own counters and a fresh optimiser, and records where it started; a run whose
/// network has other sizes is refused with a sentence and exit code 2.
#[test]
fn init_from_warm_starts_and_refuses_other_shapes() {
    let dir = temp_dir("warm");
    let (src, dst) = (dir.join("src"), dir.join("dst"));
    let (src_s, dst_s) = (src.to_str().expect("utf-8"), dst.to_str().expect("utf-8"));
    let common = ["--actors", "1", "--envs-per-actor", "2", "--steps", "2048"];
    let mut p = local(&[&common[..], &["--run", src_s]].concat());
    assert_eq!(p.wait_exit(Duration::from_secs(120)), Some(0), "the source run finishes");
    let src_m = newest_manifest(&src);
    let src_bag = tensors(&src, &src_m);

    // The warm-started run's first checkpoint after one update differs from the source only by
    // that update; before any update its broadcast weights are the source's. Check through the
    // manifest counters and the recorded origin, and that the observation statistics carried over.
    let mut p = local(&[&common[..], &["--run", dst_s, "--init-from", src_s]].concat());
    assert_eq!(p.wait_exit(Duration::from_secs(120)), Some(0), "the warm-started run finishes");
    let dst_m = newest_manifest(&dst);
    assert_eq!(dst_m["timesteps"], src_m["timesteps"], "same budget, counters from zero");
    assert_eq!(dst_m["policy_version"], src_m["policy_version"]);
    let cfg = std::fs::read_to_string(dst.join("config.toml")).expect("config.toml");
    assert!(cfg.contains("[init_from]") && cfg.contains(src_s), "{cfg}");
    assert!(cfg.contains(&format!("policy_version = {}", src_m["policy_version"])), "{cfg}");
    let dst_bag = tensors(&dst, &dst_m);
    let count = |b: &TensorBag| b.f64("obs_rms.count", &[1]).expect("obs_rms.count")[0];
    assert!(count(&dst_bag) > count(&src_bag), "the statistics continue from the source's");
    assert_eq!(adam_steps(&dst, &dst_m), adam_steps(&src, &src_m), "a fresh Adam took as many steps");

    // Before any update, a warm-started learner broadcasts exactly the source's tensors: every
    // weight and every normalisation statistic, bit for bit.
    let (_learner, url) = start_learner(&dir.join("dst2"), &["--steps", "100000000", "--init-from", src_s]);
    let sent = crate::common::rt().block_on(async {
        let (mut client, _, id) = crate::common::fake_actor(&url).await;
        let mut w = client
            .subscribe_weights(pushback_common::proto::SubscribeWeightsRequest { actor_id: id })
            .await
            .expect("subscribe")
            .into_inner();
        let first = w.message().await.expect("the weights stream").expect("the current weights");
        assert_eq!(first.policy_version, 0);
        TensorBag::from_bytes(&first.safetensors).expect("safetensors")
    });
    let names: Vec<&String> = sent.0.keys().collect();
    assert!(names.iter().any(|n| n.starts_with("pi.")) && names.iter().any(|n| n.starts_with("vf.")), "{names:?}");
    assert!(names.iter().any(|n| n.starts_with("obs_rms.")), "{names:?}");
    for (name, t) in &sent.0 {
        assert_eq!(Some(t), src_bag.0.get(name), "{name} differs from the source checkpoint's");
    }

    let cfg32 = write_config(&dir, "[ppo]\nhidden = 32\n");
    let out = Command::new(bin("pushback"))
        .args(["local", "--no-progress", "--run"])
        .arg(dir.join("bad"))
        .args(["--init-from", src_s, "--config"])
        .arg(&cfg32)
        .args(common)
        .output()
        .expect("running pushback local");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("hidden 64") && err.contains("hidden 32") && err.contains("same sizes"), "{err}");
    assert!(!dir.join("bad").join("checkpoints").read_dir().is_ok_and(|mut d| d.next().is_some()));
}

/// A checkpoint that cannot be written (here its directory is replaced by a file mid-run; tests
/// run as root, so permissions would not stop the write) ends the trainer, and `pushback local`
/// exits non-zero within 30 s saying why, instead of training on without a checkpoint or
/// hanging.
#[test]
fn a_checkpoint_that_cannot_be_written_ends_a_local_session_non_zero_within_30_s() {
    let dir = temp_dir("ckpt-fail");
    let run = dir.join("run");
    let cfg = write_config(&dir, "[learner]\ncheckpoint_every = 1\n");
    let child = Command::new(bin("pushback"))
        .args(["local", "--steps", "100000000", "--no-progress", "--config"])
        .arg(&cfg)
        .arg("--run")
        .arg(&run)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting pushback local");
    let mut p = Proc { child, name: "local".into() };
    let t0 = Instant::now();
    let ckpts = run.join("checkpoints");
    while !std::fs::read_dir(&ckpts)
        .is_ok_and(|d| d.filter_map(Result::ok).any(|e| e.path().extension().is_some_and(|x| x == "json")))
    {
        assert!(t0.elapsed() < Duration::from_secs(120), "no checkpoint written");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::fs::remove_dir_all(&ckpts).expect("removing the checkpoint directory");
    std::fs::write(&ckpts, b"not a directory").expect("a file in its place");
    let broke = Instant::now();
    let (code, err) = exit_and_stderr(&mut p, Duration::from_secs(30));
    let code = code.expect("the session still runs 30 s after its checkpoints broke");
    assert_ne!(code, 0, "exit code 0 after a failed checkpoint");
    assert!(err.contains("checkpoint"), "the error does not say what failed: {err}");
    eprintln!("exited {code} {:.1} s after the checkpoints broke", broke.elapsed().as_secs_f64());
}

/// Runs `pushback learner` on `run` with `args` to its exit (it must exit by itself within
/// 60 s): its exit code and stderr.
fn learner_exit(run: &std::path::Path, args: &[&str]) -> (Option<i32>, String) {
    let child = Command::new(bin("pushback"))
        .args(["learner", "--listen", "127.0.0.1:0", "--run"])
        .arg(run)
        .args(args)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting pushback learner");
    exit_and_stderr(&mut Proc { child, name: "learner".into() }, Duration::from_secs(60))
}

/// `p`'s exit code (`None`: still running after `limit`) and its piped stderr so far.
fn exit_and_stderr(p: &mut Proc, limit: Duration) -> (Option<i32>, String) {
    use std::io::Read;
    let code = p.wait_exit(limit);
    let mut err = String::new();
    if code.is_some() {
        p.child.stderr.take().expect("stderr is piped").read_to_string(&mut err).expect("reading stderr");
    }
    (code, err)
}

/// Two learners on one run directory clobbered each other's checkpoints and logs: the second
/// now exits 2 naming the first one's pid, and the first trains on.
#[test]
fn a_second_learner_on_one_run_directory_exits_2_naming_the_first() {
    let dir = temp_dir("two-learners");
    let run = dir.join("run");
    let (first, _url) = start_learner(&run, &["--steps", "100000000"]);
    let (code, err) = learner_exit(&run, &["--steps", "100000000"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("in use by another learner") && err.contains(&format!("pid {}", first.pid())), "{err}");
}

/// Checkpoints that exist but do not load (here a manifest of another format) used to be
/// skipped: the learner started from version 0 and pruning then deleted each new checkpoint
/// as soon as it was written. Now the learner refuses to start, exit 2, and leaves them.
#[test]
fn checkpoints_that_do_not_load_are_refused_not_silently_replaced() {
    let dir = temp_dir("unloadable");
    let run = dir.join("run");
    let ckpts = run.join("checkpoints");
    std::fs::create_dir_all(&ckpts).expect("creating the run");
    let manifest = ckpts.join("ckpt-0000000050.json");
    std::fs::write(&manifest, br#"{"format": 999, "policy_version": 50}"#).expect("a foreign manifest");
    std::fs::write(ckpts.join("ckpt-0000000051.safetensors.tmp"), b"torn").expect("a stale temp file");
    let (code, err) = learner_exit(&run, &["--steps", "100000000"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("none loads") && err.contains("ckpt-0000000050.json"), "{err}");
    assert!(manifest.exists(), "the unloadable checkpoint was removed");
    assert!(!ckpts.join("ckpt-0000000051.safetensors.tmp").exists(), "the stale temp file is still there");
}

/// Iterations of progress.csv, in file order.
fn iterations(run: &std::path::Path) -> Vec<u64> {
    let (h, rows) = read_csv(&run.join("progress.csv"));
    column(&h, &rows, "iteration").iter().map(|i| i.parse().expect("an iteration number")).collect()
}

/// A learner killed before its first checkpoint starts over at version 0; the rows it logged
/// used to stay, so progress.csv counted iterations 1, 2, 3, 1, 2. Its logs now go back to the
/// checkpoint on every start, none included.
#[test]
fn a_kill_before_the_first_checkpoint_leaves_no_duplicate_progress_rows() {
    let dir = temp_dir("kill-early");
    let run = dir.join("run");
    let cfg = write_config(&dir, "[learner]\ncheckpoint_every = 100000\n");
    let args = ["--steps", "100000000", "--config", cfg.to_str().expect("utf-8")];
    for rows in [3, 2] {
        let (mut learner, url) = start_learner(&run, &args);
        let actor = start_actor(&url, 2);
        let t0 = Instant::now();
        while std::fs::read_to_string(run.join("progress.csv")).map(|t| t.lines().count()).unwrap_or(0) <= rows {
            assert!(t0.elapsed() < Duration::from_secs(120), "no progress rows");
            std::thread::sleep(Duration::from_millis(50));
        }
        learner.signal("KILL");
        assert!(learner.wait_gone(Duration::from_secs(10)));
        actor.signal("KILL");
        assert!(!run.join("checkpoints").read_dir().is_ok_and(|mut d| d.next().is_some()), "a checkpoint was written");
    }
    let it = iterations(&run);
    assert!(it.len() >= 2 && it[0] == 1, "{it:?}");
    assert!(it.windows(2).all(|w| w[1] == w[0] + 1), "iterations repeat or skip: {it:?}");
    let (h, rows) = read_csv(&run.join("episodes.csv"));
    let ts: Vec<u64> = column(&h, &rows, "timesteps").iter().map(|t| t.parse().unwrap()).collect();
    assert!(ts.windows(2).all(|w| w[0] <= w[1]), "episodes.csv went back in time");
}

/// `--fresh` over a finished run moves it into `aside-*/` and trains anew; resuming with other
/// settings says which keys changed and leaves `config.toml` as the run started.
#[test]
fn fresh_sets_the_old_run_aside_and_a_resume_reports_its_config_changes() {
    let dir = temp_dir("fresh");
    let run = dir.join("run");
    let run_s = run.to_str().expect("utf-8");
    let common = ["--actors", "1", "--envs-per-actor", "2"];
    let run_local = |args: &[&str]| {
        let out = Command::new(bin("pushback"))
            .args(["local", "--no-progress"])
            .args(common)
            .args(args)
            .env("RUST_LOG", "warn")
            .env("NO_COLOR", "1")
            .output()
            .expect("running pushback local");
        (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    let (code, err) = run_local(&["--steps", "2048", "--run", run_s]);
    assert_eq!(code, Some(0), "{err}");
    let first = newest_manifest(&run);
    let (code, err) = run_local(&["--steps", "2048", "--run", run_s]);
    assert_eq!(code, Some(2), "a second run over a finished one is refused: {err}");
    assert!(err.contains("--fresh"), "{err}");

    let (code, err) = run_local(&["--steps", "2048", "--run", run_s, "--fresh"]);
    assert_eq!(code, Some(0), "{err}");
    let aside: Vec<_> = std::fs::read_dir(&run)
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with("aside-"))
        .map(|e| e.path())
        .collect();
    assert_eq!(aside.len(), 1, "{aside:?}");
    assert_eq!(newest_manifest(&aside[0]), first, "the old checkpoints are kept aside, untouched");
    assert!(aside[0].join("progress.csv").exists() && aside[0].join("config.toml").exists());
    assert_eq!(iterations(&run)[0], 1, "the fresh run logs from iteration 1");

    let saved = std::fs::read_to_string(run.join("config.toml")).unwrap();
    let (code, err) = run_local(&["--steps", "4096", "--resume", run_s]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("differs") && err.contains("total_timesteps: 2048 -> 4096"), "{err}");
    assert_eq!(std::fs::read_to_string(run.join("config.toml")).unwrap(), saved, "config.toml was rewritten");
    assert_eq!(newest_manifest(&run)["timesteps"].as_u64(), Some(4096));
}

/// The push curriculum over gRPC: the learner raises the ball's speed as the policy survives
/// (logged per update in progress.csv), sends it with the weights, keeps it in the checkpoint,
/// and a resumed run goes on from it.
#[test]
fn the_push_curriculum_rises_is_checkpointed_and_resumes() {
    let dir = temp_dir("curriculum");
    let cfg = write_config(
        &dir,
        "[env.rau.push.curriculum]\nenabled = true\nstart = 30.0\nceiling = 50.0\nstep = 5.0\n\
         promote_steps_per_fall = 10.0\nmin_updates = 2\n",
    );
    let run = dir.join("run");
    let (run_s, cfg_s) = (run.to_str().expect("utf-8"), cfg.to_str().expect("utf-8"));
    // RAU's preset: 2 actors × 4 envs × 512 steps = 4,096 steps per update.
    let mut p = local(&["--task", "rau", "--config", cfg_s, "--steps", "24576", "--run", run_s]);
    assert_eq!(p.wait_exit(Duration::from_secs(180)), Some(0));
    let speeds = |run: &std::path::Path| -> Vec<f64> {
        let (h, rows) = read_csv(&run.join("progress.csv"));
        column(&h, &rows, "curriculum/push_speed").iter().map(|v| v.parse().unwrap()).collect()
    };
    // Two updates at each speed (the window refills), then a step of 5 m/s.
    assert_eq!(speeds(&run), [30.0, 30.0, 35.0, 35.0, 40.0, 40.0]);
    let m = newest_manifest(&run);
    assert_eq!(m["curriculum"]["speed"].as_f64(), Some(45.0), "{m}");
    assert_eq!(m["curriculum"]["since"].as_u64(), Some(0), "{m}");
    let mut r = local(&["--resume", run_s, "--steps", "32768"]);
    assert_eq!(r.wait_exit(Duration::from_secs(180)), Some(0));
    assert_eq!(speeds(&run), [30.0, 30.0, 35.0, 35.0, 40.0, 40.0, 45.0, 45.0]);
    assert_eq!(newest_manifest(&run)["curriculum"]["speed"].as_f64(), Some(50.0));
}
