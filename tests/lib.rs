//! Shared helpers for the integration tests: locate the built binaries, start learner and actor
//! processes (port 0, address read from the learner's stdout), and end every process a test
//! starts, also when the test fails.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStderr, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Where `cargo build --release --workspace --bins` put the binaries: `PUSHBACK_BIN_DIR`, else
/// the directory above this test executable's `deps/`.
pub fn bin(name: &str) -> PathBuf {
    let dir = std::env::var_os("PUSHBACK_BIN_DIR").map(PathBuf::from).unwrap_or_else(|| {
        let exe = std::env::current_exe().expect("test executable path");
        exe.parent().and_then(Path::parent).expect("target/<profile>/deps/<test>").to_path_buf()
    });
    let p = dir.join(name);
    assert!(
        p.exists(),
        "{} not found: build the workspace binaries first (cargo build --release --workspace)",
        p.display()
    );
    p
}

/// A child process that is killed (SIGKILL) and reaped when dropped.
pub struct Proc {
    pub child: Child,
    pub name: String,
}

impl Proc {
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends a signal by name (e.g. "INT", "TERM", "KILL").
    pub fn signal(&self, sig: &str) {
        let ok = Command::new("kill").arg(format!("-{sig}")).arg(self.pid().to_string()).status().map(|s| s.success());
        assert!(matches!(ok, Ok(true)), "kill -{sig} {} failed", self.pid());
    }

    /// Waits for the process to exit, at most `limit`; returns its exit code.
    pub fn wait_exit(&mut self, limit: Duration) -> Option<i32> {
        let deadline = Instant::now() + limit;
        loop {
            if let Ok(Some(status)) = self.child.try_wait() {
                return status.code();
            }
            if Instant::now() > deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits for the process to end in any way (also by a signal), at most `limit`.
    pub fn wait_gone(&mut self, limit: Duration) -> bool {
        let deadline = Instant::now() + limit;
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        false
    }

    /// Takes stderr and collects it on a thread; lines arrive on the returned channel.
    pub fn stderr_lines(&mut self) -> mpsc::Receiver<String> {
        let err: ChildStderr = self.child.stderr.take().expect("stderr was piped");
        lines(err)
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn lines(r: impl Read + Send + 'static) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(r).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// A fresh, empty directory under the system temp dir.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pushback-it-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("creating a temp dir");
    d
}

/// Starts `pushback learner --listen 127.0.0.1:0 --run DIR ARGS…` and returns it with its URL.
pub fn start_learner(run: &Path, args: &[&str]) -> (Proc, String) {
    start_learner_with(run, &Launch { args, ..Launch::default() })
}

/// How to start a learner or an actor beyond the defaults.
#[derive(Default)]
pub struct Launch<'a> {
    /// Learner: the `--listen` address (default 127.0.0.1:0).
    pub listen: Option<&'a str>,
    pub args: &'a [&'a str],
    pub env: &'a [(&'a str, &'a str)],
    /// Append stderr to this file instead of inheriting it (learner) or piping it (actor).
    pub stderr: Option<&'a Path>,
    /// RUST_LOG for the process (default warn for a learner, info for an actor).
    pub log: Option<&'a str>,
    /// Learner: run it with this soft limit on open files (`ulimit -n` in a bash wrapper).
    pub fd_limit: Option<u32>,
}

/// Clears every `PUSHBACK_*` variable but those that locate binaries, so a developer's exported
/// cluster settings (task, token, TLS, …) cannot change what a test starts.
fn scrubbed(mut cmd: Command) -> Command {
    for (k, _) in std::env::vars_os() {
        let k = k.to_string_lossy().into_owned();
        if k.starts_with("PUSHBACK_") && k != "PUSHBACK_BIN_DIR" && k != "PUSHBACK_ACTOR_BIN" {
            cmd.env_remove(k);
        }
    }
    cmd
}

fn stderr_to(path: &Path) -> Stdio {
    let f = std::fs::OpenOptions::new().create(true).append(true).open(path).expect("opening a stderr log");
    Stdio::from(f)
}

/// Starts `pushback learner` as `launch` says and returns it with the URL it printed.
pub fn start_learner_with(run: &Path, launch: &Launch) -> (Proc, String) {
    let mut cmd = match launch.fd_limit {
        Some(n) => {
            let mut c = scrubbed(Command::new("bash"));
            c.args(["-c", &format!("ulimit -Sn {n} && exec \"$0\" \"$@\"")]).arg(bin("pushback"));
            c
        }
        None => scrubbed(Command::new(bin("pushback"))),
    };
    cmd.args(["learner", "--listen", launch.listen.unwrap_or("127.0.0.1:0"), "--run"])
        .arg(run)
        .args(launch.args)
        .env("RUST_LOG", launch.log.unwrap_or("warn"))
        .env("NO_COLOR", "1")
        .envs(launch.env.iter().copied())
        .stdout(Stdio::piped())
        .stderr(launch.stderr.map_or_else(Stdio::inherit, stderr_to));
    let mut child = cmd.spawn().expect("starting pushback learner");
    let out = lines(child.stdout.take().expect("stdout was piped"));
    let mut proc = Proc { child, name: "learner".into() };
    let line = out.recv_timeout(Duration::from_secs(60)).unwrap_or_else(|_| {
        let code = proc.wait_exit(Duration::from_millis(10));
        panic!("the learner printed no address (exit code {code:?})")
    });
    let url = line.rsplit(' ').next().expect("an address at the end of the line").to_string();
    assert!(
        url.starts_with("http://127.0.0.1:") || url.starts_with("https://127.0.0.1:"),
        "unexpected learner line: {line}"
    );
    (proc, url)
}

/// Starts `pushback-actor --learner URL --envs K` with stderr piped (read it with
/// [`Proc::stderr_lines`]).
pub fn start_actor(url: &str, envs: u32) -> Proc {
    start_actor_with(url, envs, &Launch::default())
}

/// Starts `pushback-actor --learner URL --envs K ARGS…` as `launch` says.
pub fn start_actor_with(url: &str, envs: u32, launch: &Launch) -> Proc {
    let child = scrubbed(Command::new(bin("pushback-actor")))
        .args(["--learner", url, "--envs", &envs.to_string()])
        .args(launch.args)
        .env("RUST_LOG", launch.log.unwrap_or("info"))
        .env("NO_COLOR", "1")
        .envs(launch.env.iter().copied())
        .stdout(Stdio::null())
        .stderr(launch.stderr.map_or_else(Stdio::piped, stderr_to))
        .spawn()
        .expect("starting pushback-actor");
    Proc { child, name: "actor".into() }
}

/// A TCP port on 127.0.0.1 that was free a moment ago (for a learner that must keep its
/// address across restarts).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").expect("binding port 0").local_addr().expect("an address").port()
}

/// Resident set size of a process in KiB (VmRSS), if it is alive.
pub fn rss_kib(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines().find(|l| l.starts_with("VmRSS:"))?.split_whitespace().nth(1)?.parse().ok()
}

/// The highest `version=N` an actor logged as "weights swapped", reading what has arrived.
pub fn max_swapped_version(lines: &mpsc::Receiver<String>, seen: &mut Vec<String>) -> u64 {
    seen.extend(lines.try_iter());
    seen.iter()
        .filter(|l| l.contains("weights swapped"))
        .filter_map(|l| l.split("version=").nth(1)?.split_whitespace().next()?.parse().ok())
        .max()
        .unwrap_or(0)
}

/// Parses a CSV written by the learner into a header and rows of strings.
pub fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    let mut it = text.lines();
    let header = it.next().unwrap_or_default().split(',').map(String::from).collect();
    let rows = it.map(|l| l.split(',').map(String::from).collect()).collect();
    (header, rows)
}

/// The column `name` of a CSV as strings.
pub fn column(header: &[String], rows: &[Vec<String>], name: &str) -> Vec<String> {
    let i = header.iter().position(|h| h == name).unwrap_or_else(|| panic!("no column {name}"));
    rows.iter().map(|r| r[i].clone()).collect()
}

/// Writes a config file into `dir` and returns its path.
pub fn write_config(dir: &Path, toml: &str) -> PathBuf {
    let p = dir.join("test-config.toml");
    std::fs::write(&p, toml).expect("writing config");
    p
}
