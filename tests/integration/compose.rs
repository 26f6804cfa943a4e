//! The cluster under Docker Compose: build the image from nothing, bring up a learner and two
//! actors, kill an actor's process and then the learner's, and watch training go on and the
//! learner resume; stop the learner (SIGTERM) and start it, and see it resume from the
//! checkpoint the stop wrote. Torn down afterwards, also on failure. Without a reachable Docker engine the
//! test is skipped with the reason, unless PUSHBACK_REQUIRE_DOCKER=1 (CI), where that fails.

use pushback_tests::temp_dir;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

const TOKEN: &str = "compose-test-token-0123456789abcdef";
/// Its own tag, so the test does not replace a developer's `pushback:local`.
const IMAGE: &str = "pushback:compose-test";
/// Project names start with this; a run killed before its teardown is cleaned up by the next.
const PREFIX: &str = "pushbackci";
/// Cart-pole: 2 actors × 4 envs × 256 steps per sync update.
const PER_UPDATE: u64 = 2 * 4 * 256;

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ sits in the repository").to_path_buf()
}

fn output(cmd: &mut Command) -> Result<Output, String> {
    let out = cmd.output().map_err(|e| format!("{cmd:?} cannot start: {e}"))?;
    if out.status.success() {
        Ok(out)
    } else {
        Err(format!("{cmd:?} failed ({}): {}", out.status, String::from_utf8_lossy(&out.stderr).trim()))
    }
}

/// Why Docker cannot be used here, if it cannot.
fn docker_unavailable() -> Option<String> {
    if let Err(e) = output(Command::new("docker").args(["info", "--format", "{{.ServerVersion}}"])) {
        return Some(format!("no Docker engine is reachable: {e}"));
    }
    if let Err(e) = output(Command::new("docker-compose").arg("version")) {
        return Some(format!("docker-compose is missing: {e}"));
    }
    None
}

/// One compose project; dropping it takes everything down (containers, network, volume).
struct Project {
    name: String,
    file: PathBuf,
    env: Vec<(String, String)>,
}

impl Project {
    fn compose(&self) -> Command {
        let mut c = Command::new("docker-compose");
        c.args(["--ansi", "never", "-p", &self.name, "-f"]).arg(&self.file).envs(self.env.iter().cloned());
        c
    }

    fn run(&self, args: &[&str]) -> Result<String, String> {
        output(self.compose().args(args)).map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
    }

    /// The learner's status, through the monitor inside its container.
    fn status(&self) -> Result<Value, String> {
        let out = self.run(&[
            "exec",
            "-T",
            "learner",
            "/pushback",
            "monitor",
            "--learner=http://127.0.0.1:50051",
            "--token-file=/run/secrets/pushback_token",
            "--json",
            "--once",
        ])?;
        let v: Value = serde_json::from_str(out.trim()).map_err(|e| format!("monitor JSON: {e}: {out}"))?;
        Ok(v["status"].clone())
    }

    /// Polls the status until `pred` holds, at most `limit`.
    fn wait(&self, what: &str, limit: Duration, pred: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + limit;
        loop {
            let last = match self.status() {
                Ok(s) if pred(&s) => return s,
                Ok(s) => s.to_string(),
                Err(e) => e,
            };
            assert!(Instant::now() < deadline, "{what}: not within {limit:?}; last: {last}");
            std::thread::sleep(Duration::from_millis(1000));
        }
    }

    fn containers(&self, service: &str) -> Vec<String> {
        self.run(&["ps", "-q", service]).unwrap_or_default().split_whitespace().map(String::from).collect()
    }

    fn inspect(id: &str, format: &str) -> String {
        output(Command::new("docker").args(["inspect", "--format", format, id]))
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_default()
    }

    /// SIGKILL to the container's main process, from the host: a crash, not `docker kill`
    /// (which Docker counts as a deliberate stop and does not restart). Needs the right to
    /// signal the container's processes: root with a rootful engine, as on CI.
    fn crash(id: &str) {
        let pid = Self::inspect(id, "{{.State.Pid}}");
        assert!(pid.parse::<u32>().is_ok_and(|p| p > 0), "container {id} has no process ({pid})");
        output(Command::new("kill").args(["-KILL", &pid])).expect("kill the container's process");
    }

    /// Crashes container `id` and waits (bounded) until Docker has restarted it.
    fn crash_and_await_restart(id: &str, what: &str) {
        Self::crash(id);
        let deadline = Instant::now() + Duration::from_secs(60);
        while Self::inspect(id, "{{.RestartCount}}").parse::<u64>().unwrap_or(0) == 0 {
            assert!(Instant::now() < deadline, "the crashed {what} was not restarted");
            std::thread::sleep(Duration::from_millis(500));
        }
    }
}

impl Drop for Project {
    fn drop(&mut self) {
        if std::thread::panicking()
            && let Ok(logs) = self.run(&["logs", "--tail=40"])
        {
            eprintln!("compose logs (last 40 lines per service):\n{logs}");
        }
        let _ = self.run(&["down", "--volumes", "--remove-orphans", "--timeout", "5"]);
    }
}

/// What a project left behind: containers, networks, volumes carrying its label.
fn leftovers(project: &str) -> Vec<String> {
    let label = format!("label=com.docker.compose.project={project}");
    let mut found = Vec::new();
    for kind in [&["ps", "-aq"][..], &["network", "ls", "-q"], &["volume", "ls", "-q"]] {
        if let Ok(o) = output(Command::new("docker").args(kind).args(["--filter", &label])) {
            found.extend(String::from_utf8_lossy(&o.stdout).split_whitespace().map(|s| format!("{kind:?} {s}")));
        }
    }
    found
}

/// Takes down projects of earlier runs that died before their teardown (a CI timeout, SIGKILL).
fn remove_stale_projects(file: &Path) {
    let mut names = std::collections::BTreeSet::new();
    for kind in [&["ps", "-a"][..], &["network", "ls"], &["volume", "ls"]] {
        let fmt = "{{.Label \"com.docker.compose.project\"}}";
        if let Ok(o) = output(Command::new("docker").args(kind).args(["--format", fmt])) {
            names.extend(
                String::from_utf8_lossy(&o.stdout)
                    .split_whitespace()
                    .filter(|n| n.starts_with(PREFIX))
                    .map(String::from),
            );
        }
    }
    for name in names {
        eprintln!("removing the stale compose project {name}");
        drop(Project { name, file: file.to_path_buf(), env: vec![("PUSHBACK_IMAGE".into(), IMAGE.into())] });
    }
}

/// `key=<number>` of a log line.
fn log_field(line: &str, key: &str) -> Option<u64> {
    let rest = &line[line.find(&format!("{key}="))? + key.len() + 1..];
    rest.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok()
}

fn u(v: &Value, k: &str) -> u64 {
    v[k].as_u64().unwrap_or(0)
}

#[test]
#[ignore = "needs Docker and builds the image: scripts/test.sh runs it serially"]
fn compose_cluster_trains_survives_kills_and_leaves_nothing_behind() {
    if let Some(reason) = docker_unavailable() {
        assert_ne!(
            std::env::var("PUSHBACK_REQUIRE_DOCKER").as_deref(),
            Ok("1"),
            "PUSHBACK_REQUIRE_DOCKER=1 but {reason}"
        );
        eprintln!("skipping the compose test: {reason}");
        return;
    }
    let root = repo_root();
    let file = root.join("deploy/docker-compose.yml");
    remove_stale_projects(&file);
    let t0 = Instant::now();
    let built = output(Command::new("bash").arg(root.join("deploy/build.sh")).env("PUSHBACK_IMAGE", IMAGE))
        .unwrap_or_else(|e| panic!("building the image: {e}"));
    eprintln!("{} (in {:.0} s)", String::from_utf8_lossy(&built.stdout).trim(), t0.elapsed().as_secs_f64());

    let dir = temp_dir("compose");
    let token = dir.join("token");
    std::fs::write(&token, TOKEN).unwrap();
    let config = dir.join("pushback.toml");
    std::fs::write(&config, "envs_per_actor = 4\n[learner]\ncheckpoint_every = 1\nsync_timeout_s = 5.0\n").unwrap();
    // The containers run as an unprivileged user: the mounted files must be world-readable.
    for f in [&token, &config] {
        std::fs::set_permissions(f, std::os::unix::fs::PermissionsExt::from_mode(0o644)).unwrap();
    }
    let env = [
        ("PUSHBACK_IMAGE", IMAGE.to_string()),
        ("PUSHBACK_TASK", "cartpole".into()),
        ("PUSHBACK_STEPS", "1000000000".into()),
        ("PUSHBACK_MIN_ACTORS", "2".into()),
        ("PUSHBACK_RUN_NAME", "ci".into()),
        ("PUSHBACK_TOKEN_FILE", token.to_str().unwrap().into()),
        ("PUSHBACK_CONFIG_FILE", config.to_str().unwrap().into()),
        ("RUST_LOG", "info".into()),
    ];
    let project = Project {
        name: format!("{PREFIX}{}", std::process::id()),
        file: file.clone(),
        env: env.iter().map(|(k, v)| (k.to_string(), v.clone())).collect(),
    };
    project.run(&["up", "-d", "--scale", "actor=2"]).expect("compose up");

    let s = project.wait("policy version past 5", Duration::from_secs(240), |s| u(s, "policy_version") > 5);
    eprintln!("cluster up: version {} at {} steps", u(&s, "policy_version"), u(&s, "timesteps"));
    // Docker's own healthcheck (`pushback health` inside the container) reports healthy.
    let learner_id = project.containers("learner").pop().expect("a learner container");
    let deadline = Instant::now() + Duration::from_secs(60);
    while Project::inspect(&learner_id, "{{.State.Health.Status}}") != "healthy" {
        assert!(Instant::now() < deadline, "the learner's healthcheck never passed");
        std::thread::sleep(Duration::from_millis(500));
    }
    let health = project.run(&["exec", "-T", "learner", "/pushback", "health", "http://127.0.0.1:50051"]);
    assert_eq!(health.as_deref().map(str::trim), Ok("SERVING"));
    // The monitor service answers over the project network.
    let once = project.run(&["run", "--rm", "-T", "monitor", "--json", "--once"]).expect("monitor run");
    assert!(once.contains("\"policy_version\""), "{once}");

    // Crash one actor: training goes on, and the container comes back and rejoins.
    let actors = project.containers("actor");
    assert_eq!(actors.len(), 2, "two actor containers: {actors:?}");
    let before = project.status().unwrap();
    Project::crash_and_await_restart(&actors[0], "actor");
    let v0 = u(&before, "policy_version");
    let s = project.wait("training after the actor crash, with 2 actors", Duration::from_secs(120), |s| {
        u(s, "policy_version") >= v0 + 3 && u(s, "connected_actors") == 2
    });
    eprintln!("actor crashed and rejoined: version {v0} -> {}", u(&s, "policy_version"));

    // Crash the learner: it restarts, resumes its checkpoint, and the actors rejoin.
    let learner = project.containers("learner");
    assert_eq!(learner.len(), 1);
    let before = project.status().unwrap();
    Project::crash_and_await_restart(&learner[0], "learner");
    let first = project.wait("the restarted learner answers", Duration::from_secs(60), |_| true);
    let (t_before, t_after) = (u(&before, "timesteps"), u(&first, "timesteps"));
    assert!(
        t_after > 0 && t_after + 2 * PER_UPDATE >= t_before,
        "the timestep counter continued ({t_before} before the crash, {t_after} after), not reset"
    );
    let logs = project.run(&["logs", "learner"]).unwrap_or_default();
    assert!(logs.contains("resuming from checkpoint"), "the learner resumed:\n{logs}");
    let v1 = u(&first, "policy_version");
    let s = project.wait("training after the learner crash, with 2 actors", Duration::from_secs(120), |s| {
        u(s, "policy_version") >= v1 + 3 && u(s, "connected_actors") == 2
    });
    eprintln!(
        "learner crashed at {t_before} steps, resumed at {t_after}, went on to version {} ({} steps)",
        u(&s, "policy_version"),
        u(&s, "timesteps")
    );

    // Stop the learner (SIGTERM, as `docker-compose stop` and Swarm send): it writes a
    // checkpoint on the way out, exits 0 and stays down; `start` resumes from exactly that one.
    project.run(&["stop", "-t", "30", "learner"]).expect("compose stop learner");
    let learner_id = project.containers("learner").pop().unwrap_or_else(|| learner[0].clone());
    assert_eq!(Project::inspect(&learner_id, "{{.State.ExitCode}}"), "0", "a stopped learner exits 0");
    let logs = project.run(&["logs", "--no-color", "learner"]).unwrap_or_default();
    let at_stop = logs.rfind("interrupted or terminated").expect("the learner logged the SIGTERM");
    let written = logs[at_stop..]
        .lines()
        .find(|l| l.contains("checkpoint written"))
        .and_then(|l| log_field(l, "version"))
        .unwrap_or_else(|| panic!("no checkpoint written after the SIGTERM:\n{}", &logs[at_stop..]));
    project.run(&["start", "learner"]).expect("compose start learner");
    project.wait("the started learner answers", Duration::from_secs(60), |_| true);
    let logs = project.run(&["logs", "--no-color", "learner"]).unwrap_or_default();
    let resumed = logs
        .lines()
        .rfind(|l| l.contains("resuming from checkpoint"))
        .and_then(|l| log_field(l, "version"))
        .expect("the started learner resumed");
    assert_eq!(resumed, written, "resumed from another checkpoint than the one SIGTERM wrote");
    eprintln!("SIGTERM wrote checkpoint {written}; the started learner resumed from it");

    let name = project.name.clone();
    drop(project);
    let left = leftovers(&name);
    assert!(left.is_empty(), "compose down left {left:?}");
}
