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
