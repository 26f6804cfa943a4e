//! End-to-end training over real gRPC, the monitor stream, and losing an actor to kill -9.

use crate::common::{rt, status, wait_until};
use pushback_common::config::EnvConfig;
use pushback_common::env::make_env;
use pushback_common::ids::Seed;
use pushback_common::task::Task;
use pushback_tests::*;
use rand::{Rng, SeedableRng};
use std::time::Duration;

/// Mean episode length of uniformly random actions on cart-pole (seeded), the bar to beat.
fn random_policy_mean_length() -> f64 {
    let cfg = EnvConfig::default();
    let mut env = make_env(Task::Cartpole, &cfg);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut total = 0u64;
    let episodes = 200;
    for ep in 0..episodes {
        env.reset(Seed(99).derive(ep));
        loop {
            total += 1;
            if env.step(&[rng.random_range(-1.0..=1.0)]).end.is_some() {
                break;
            }
        }
    }
    total as f64 / episodes as f64
}

#[test]
fn two_actors_train_cartpole_and_the_monitor_streams() {
    let dir = temp_dir("train");
    let (mut learner, url) = start_learner(&dir, &["--steps", "81920", "--min-actors", "2"]);
    let mut a1 = start_actor(&url, 4);
    let mut a2 = start_actor(&url, 4);
    let (l1, l2) = (a1.stderr_lines(), a2.stderr_lines());
    let rt = rt();
    // The monitor stream delivers per-update metrics while training runs.
    let first = rt.block_on(wait_until(&url, Duration::from_secs(120), |m| m.policy_version >= 2));
    assert_eq!(first.connected_actors, 2);
    assert!(first.steps_per_second > 0.0);
    // The CLI monitor prints parseable JSON.
    let out = std::process::Command::new(bin("pushback"))
        .args(["monitor", "--learner", &url, "--json", "--once"])
        .output()
        .expect("running pushback monitor");
    assert!(out.status.success(), "monitor failed: {}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("monitor --json prints JSON");
    assert_eq!(v["status"]["task"], "cartpole");

    let last = rt.block_on(wait_until(&url, Duration::from_secs(300), |m| m.timesteps >= 81920));
    let random = random_policy_mean_length();
    // Random actions keep the pole up for about 20 steps; a trained policy for hundreds.
    assert!(
        last.episode_length_mean >= 8.0 * random && last.episode_length_mean >= 150.0,
        "trained mean episode length {:.1} vs random {random:.1}",
        last.episode_length_mean
    );
    assert_eq!(learner.wait_exit(Duration::from_secs(60)), Some(0), "the learner exits 0 when done");
    assert_eq!(a1.wait_exit(Duration::from_secs(30)), Some(0), "actors exit 0 on training_done");
    assert_eq!(a2.wait_exit(Duration::from_secs(30)), Some(0));
    let (mut s1, mut s2) = (Vec::new(), Vec::new());
    let (v1, v2) = (max_swapped_version(&l1, &mut s1), max_swapped_version(&l2, &mut s2));
    assert!(v1 >= 5 && v2 >= 5, "every actor reaches policy version 5 (got {v1}, {v2})");
    let (h, rows) = read_csv(&dir.join("progress.csv"));
    assert!(rows.len() >= 5 && h.contains(&"losses/approx_kl".to_string()));
    let (_, eps) = read_csv(&dir.join("episodes.csv"));
    assert!(eps.len() > 100, "episodes.csv has one row per finished episode");
}

#[test]
fn a_killed_actor_leaves_training_running_and_a_restart_rejoins() {
    let dir = temp_dir("kill");
    let (_learner, url) = start_learner(&dir, &["--steps", "100000000", "--min-actors", "2"]);
    let mut a1 = start_actor(&url, 2);
    let _a2 = start_actor(&url, 2);
    let rt = rt();
    rt.block_on(wait_until(&url, Duration::from_secs(120), |m| m.policy_version >= 3 && m.connected_actors == 2));
    a1.signal("KILL");
    a1.wait_exit(Duration::from_secs(10));
    let before = rt.block_on(status(&url)).policy_version;
    // Training goes on with the survivor alone.
    let m = rt.block_on(wait_until(&url, Duration::from_secs(120), |m| m.policy_version >= before + 3));
    assert_eq!(m.connected_actors, 1);
    // A restarted actor registers anew and gets the current weights.
    let current = rt.block_on(status(&url)).policy_version;
    let mut a3 = start_actor(&url, 2);
    let l3 = a3.stderr_lines();
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    let mut seen = Vec::new();
    while max_swapped_version(&l3, &mut seen) < current {
        assert!(std::time::Instant::now() < deadline, "the restarted actor never received version {current}: {seen:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(seen.iter().any(|l| l.contains("registered")));
    let m = rt.block_on(wait_until(&url, Duration::from_secs(120), |m| m.connected_actors == 2));
    assert!(m.policy_version > current);
}

/// The README's first command, on a tiny budget: it trains, evaluates both sides on T_S, prints
/// them side by side and renders both episodes; rerun on the same directory it resumes.
#[test]
fn the_demo_trains_compares_with_the_engine_and_renders() {
    let dir = temp_dir("demo");
    let args = |extra: &[&str]| {
        let mut v: Vec<String> =
            ["demo", "--steps", "16384", "--eval-steps", "1600", "--render-steps", "40", "--no-progress", "--out"]
                .iter()
                .map(|s| s.to_string())
                .collect();
        v.push(dir.display().to_string());
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let out = std::process::Command::new(bin("pushback")).args(args(&[])).output().expect("running pushback demo");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "demo failed: {stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    for want in ["walking engine alone", "walking engine + policy", "steps per fall", "episode-policy.gif"] {
        assert!(stdout.contains(want), "demo output lacks {want:?}:\n{stdout}");
    }
    for f in [
        "baseline.json",
        "eval.json",
        "episode-policy.gif",
        "episode-policy.png",
        "episode-baseline.gif",
        "ras/progress.csv",
    ] {
        assert!(dir.join(f).is_file(), "demo did not write {f}");
    }
    let eval: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("eval.json")).unwrap()).unwrap();
    assert_eq!(eval["results"][0]["task"], "sagittal");
    assert_eq!(eval["steps_per_task"], 1600);
    // Again on the same directory: the finished run is resumed, not retrained from scratch.
    let again = std::process::Command::new(bin("pushback")).args(args(&[])).output().expect("rerunning the demo");
    assert!(again.status.success(), "rerun failed: {}", String::from_utf8_lossy(&again.stderr));
    let (_, rows) = read_csv(&dir.join("ras/progress.csv"));
    let steps: Vec<u64> = rows.iter().map(|r| r[1].parse().unwrap()).collect();
    assert!(steps.windows(2).all(|w| w[0] < w[1]), "timesteps rise across the rerun: {steps:?}");
    assert!(*steps.last().unwrap() < 2 * 16384, "the rerun did not train a second budget: {steps:?}");
}
