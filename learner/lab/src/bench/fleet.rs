//! `bench cluster`'s synthetic actors in their own OS process, as a cluster's actors are: the
//! learner's process then holds only what a learner machine runs (gRPC ingest, validation,
//! the trainer and its workers), and at a low priority (nice 19 by default) the fleet takes
//! the cores only when the learner leaves them idle, as actors on other machines would.
//! The parent starts `pushback bench fleet` (hidden), which registers its actors, prints
//! `ready`, uploads until its stdin closes, then prints the weight receipts it saw.

use super::cluster::{Receipts, SyntheticActor};
use anyhow::{Context, bail};
use pushback_common::config::Config;
use pushback_common::task::Task;
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, SystemTime, UNIX_EPOCH};
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::sync::{oneshot, watch};

/// How long the fleet may take to register all its actors (256 took well under a second).
const READY_TIMEOUT: Duration = Duration::from_secs(60);

/// The child's side: `actors` synthetic actors with seeds from `first_seed`, of the config in
/// `config`, feeding the learner at `learner` until stdin closes.
pub async fn run_fleet(
    learner: &str,
    config: &Path,
    actors: usize,
    first_seed: u64,
    env_rate: f64,
) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(config).with_context(|| format!("reading {}", config.display()))?;
    let cfg = Config::from_toml_layered(&text, Task::Ras).with_context(|| format!("parsing {}", config.display()))?;
    let receipts: Receipts = Default::default();
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut tasks = tokio::task::JoinSet::new();
    for k in 0..actors {
        let a = SyntheticActor { url: learner.to_string(), mode: cfg.mode, env_rate, seed: first_seed + k as u64 };
        let t = a.spawn(&cfg, Some(receipts.clone()), stop_rx.clone()).await?;
        tasks.spawn(async move {
            let _ = t.await;
        });
    }
    println!("ready {actors}");
    // Until the parent closes our stdin (or dies: the pipe closes then too). Should every actor
    // stop first (refused uploads, a closed stream), the learner would wait for batches that
    // never come: the fleet exits with an error instead, which stops the bench.
    let stdin_closed = tokio::task::spawn_blocking(|| std::io::copy(&mut std::io::stdin(), &mut std::io::sink()));
    tokio::select! {
        _ = stdin_closed => {}
        _ = async { while tasks.join_next().await.is_some() {} } => {
            anyhow::bail!("every synthetic actor stopped (their messages are above)");
        }
    }
    let _ = stop_tx.send(true);
    let joined = tokio::time::timeout(STOP_TIMEOUT, async { while tasks.join_next().await.is_some() {} }).await;
    if joined.is_err() {
        tasks.abort_all();
    }
    for (v, t) in receipts.lock().expect("receipts lock").iter() {
        println!("receipt {v} {}", t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos()));
    }
    Ok(())
}

/// How long the fleet's actors get to finish once told to stop, and the parent to read the
/// fleet's receipts and see it exit.
const STOP_TIMEOUT: Duration = Duration::from_secs(10);

/// The parent's handle on a running fleet process.
pub struct FleetProcess {
    pid: u32,
    stop: oneshot::Sender<()>,
    done: tokio::task::JoinHandle<anyhow::Result<Vec<(u64, SystemTime)>>>,
    /// Turns `Some(why)` if the fleet exits before it is told to stop.
    pub exited: watch::Receiver<Option<String>>,
}

impl FleetProcess {
    /// Starts `actors` synthetic actors of `cfg` at niceness `nice` against `url`; returns once
    /// all are registered. `dir` holds the config handed to the child.
    pub async fn start(
        url: &str,
        cfg: &Config,
        actors: usize,
        env_rate: f64,
        nice: i32,
        dir: &Path,
    ) -> anyhow::Result<Self> {
        let config = dir.join("fleet.toml");
        std::fs::write(&config, cfg.to_toml()).with_context(|| format!("writing {}", config.display()))?;
        let mut cmd = std::process::Command::new(std::env::current_exe()?);
        cmd.arg("bench")
            .arg("fleet")
            .args(["--learner", url, "--actors", &actors.to_string(), "--env-rate", &env_rate.to_string()])
            .arg("--config")
            .arg(&config)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        super::soak::stop_with_parent(&mut cmd);
        at_niceness(&mut cmd, nice);
        let mut child = tokio::process::Command::from(cmd).kill_on_drop(true).spawn().with_context(|| {
            format!("starting the synthetic fleet process at nice {nice} (a niceness below this process's own needs privileges)")
        })?;
        let pid = child.id().context("the synthetic fleet process has no pid")?;
        let stdin = child.stdin.take().context("the fleet's stdin")?;
        let mut lines = BufReader::new(child.stdout.take().context("the fleet's stdout")?).lines();
        match tokio::time::timeout(READY_TIMEOUT, lines.next_line()).await {
            Ok(Ok(Some(l))) if l.starts_with("ready") => {}
            other => {
                let _ = child.kill().await;
                bail!("the synthetic fleet of {actors} actors did not start (first line of its output: {other:?})");
            }
        }
        let (stop, stop_rx) = oneshot::channel::<()>();
        let (exit_tx, exited) = watch::channel(None);
        let done = tokio::spawn(async move {
            let early = tokio::select! {
                _ = stop_rx => None,
                status = child.wait() => Some(status),
            };
            if let Some(status) = early {
                let how = status.map_or_else(|e| e.to_string(), |s| s.to_string());
                let why = format!("the synthetic fleet exited ({how})");
                let _ = exit_tx.send(Some(why.clone()));
                bail!(why);
            }
            drop(stdin);
            let read = async {
                let mut receipts = Vec::new();
                while let Some(l) = lines.next_line().await? {
                    let f: Vec<&str> = l.split_whitespace().collect();
                    if let ["receipt", v, ns] = f[..] {
                        let (v, ns) = (v.parse::<u64>()?, ns.parse::<u64>()?);
                        receipts.push((v, UNIX_EPOCH + Duration::from_nanos(ns)));
                    }
                }
                anyhow::Ok((receipts, child.wait().await?))
            };
            // The fleet gives its actors STOP_TIMEOUT; this allows for that and the reading.
            let Ok(done) = tokio::time::timeout(2 * STOP_TIMEOUT, read).await else {
                let _ = child.kill().await;
                bail!("the synthetic fleet did not exit within {:?} of its stdin closing", 2 * STOP_TIMEOUT);
            };
            let (receipts, status) = done?;
            if !status.success() {
                bail!("the synthetic fleet failed ({status})");
            }
            Ok(receipts)
        });
        Ok(FleetProcess { pid, stop, done, exited })
    }

    /// User and system clock ticks the fleet process has used (100 Hz).
    pub fn cpu_ticks(&self) -> u64 {
        std::fs::read_to_string(format!("/proc/{}/stat", self.pid)).map_or(0, |s| super::cluster::stat_ticks(&s))
    }

    /// Stops the fleet; returns the weight receipts its actors saw.
    pub async fn stop(self) -> anyhow::Result<Vec<(u64, SystemTime)>> {
        let _ = self.stop.send(());
        self.done.await.context("the fleet watcher panicked")?
    }
}

/// The child starts at niceness `nice` (0 leaves it at the parent's).
fn at_niceness(cmd: &mut std::process::Command, nice: i32) {
    #[cfg(target_os = "linux")]
    if nice != 0 {
        use std::os::unix::process::CommandExt;
        // SAFETY: setpriority is a plain system call, async-signal-safe as pre_exec requires;
        // the forked child has one thread, so it sets the whole process's niceness.
        unsafe {
            cmd.pre_exec(move || {
                if libc::setpriority(libc::PRIO_PROCESS, 0, nice) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (cmd, nice);
}
