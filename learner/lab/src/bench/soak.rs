//! `pushback bench soak`: a learner process (async mode, a checkpoint after every update) fed by
//! N synthetic actors for a while, its resident memory, open file descriptors and threads
//! sampled at a fixed interval from /proc. A leak shows as growth between the first sample
//! after warm-up and the last; the bench fails with a sentence when anything grew.

use super::cluster::SyntheticActor;
use anyhow::{Context, bail};
use pushback_common::config::{Config, Mode};
use pushback_common::proto::{self, monitor_client::MonitorClient};
use pushback_common::task::Task;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// One reading of the learner process.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    pub seconds: f64,
    pub rss_mib: f64,
    pub fds: usize,
    pub threads: u64,
    pub timesteps: u64,
    pub policy_version: u64,
}

fn read_proc(pid: u32) -> anyhow::Result<(f64, usize, u64)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).context("the learner process is gone")?;
    let field = |name: &str| -> u64 {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).map(|d| d.count()).unwrap_or(0);
    Ok((field("VmRSS:") as f64 / 1024.0, fds, field("Threads:")))
}

/// What may change between the first sample after warm-up and the last without calling it a
/// leak: a connection or file being reopened, a worker thread. The RSS slack is the caller's
/// (`--rss-slack-mib`, default 8).
const FD_SLACK: usize = 4;
const THREAD_SLACK: u64 = 2;

pub async fn bench_soak(
    seconds: f64,
    actors: usize,
    sample_every: f64,
    env_rate: f64,
    rss_slack_mib: f64,
) -> anyhow::Result<Vec<Sample>> {
    let dir = std::env::temp_dir().join(format!("pushback-soak-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let mut cfg = Config::preset(Task::Ras);
    cfg.mode = Mode::Async;
    cfg.learner.checkpoint_every = 1;
    cfg.total_timesteps = 1 << 40;
    let config = dir.join("soak.toml");
    std::fs::write(&config, cfg.to_toml())?;
    let mut learner = Command::new(std::env::current_exe()?);
    learner
        .args(["learner", "--listen", "127.0.0.1:0", "--min-actors", "1", "--run"])
        .arg(dir.join("run"))
        .arg("--config")
        .arg(&config)
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
    stop_with_parent(&mut learner);
    let mut child = learner.spawn().context("starting the learner process")?;
    let pid = child.id();
    let mut line = String::new();
    let mut out = BufReader::new(child.stdout.take().expect("piped"));
    out.read_line(&mut line)?;
    // Keep reading, so the learner never writes into a closed pipe.
    std::thread::spawn(move || out.lines().map_while(Result::ok).for_each(drop));
    let Some(url) = line.trim().strip_prefix("pushback learner listening on ").map(str::to_string) else {
        let _ = child.kill();
        bail!("the learner did not say where it listens (printed {line:?})");
    };
    println!(
        "bench soak: learner pid {pid} at {url}, RAS shape, async, a checkpoint after every update; {actors} synthetic actors at {env_rate:.0} env steps/s each; {:.0} s, a sample every {sample_every:.0} s",
        seconds
    );
    let result = soak(&url, pid, &cfg, actors, seconds, sample_every, env_rate).await;
    let _ = Command::new("kill").args(["-TERM", &pid.to_string()]).status();
    let deadline = Instant::now() + Duration::from_secs(20);
    while child.try_wait()?.is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    let _ = child.kill();
    let _ = child.wait();
    let _ = std::fs::remove_dir_all(&dir);
    let samples = result?;
    verdict(&samples, rss_slack_mib)?;
    Ok(samples)
}

/// A bench killed from outside (Ctrl-C, `kill`) must not leave its learner training forever:
/// on Linux the child gets SIGTERM, which it handles by stopping cleanly, when the bench dies.
pub(super) fn stop_with_parent(cmd: &mut Command) {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::process::CommandExt;
        let parent = std::process::id() as libc::pid_t;
        // SAFETY: prctl, getppid and kill are async-signal-safe, as pre_exec requires.
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // The parent may have died before prctl took effect.
                if libc::getppid() != parent {
                    libc::kill(libc::getpid(), libc::SIGTERM);
                }
                Ok(())
            });
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = cmd;
}

async fn soak(
    url: &str,
    pid: u32,
    cfg: &Config,
    actors: usize,
    seconds: f64,
    sample_every: f64,
    env_rate: f64,
) -> anyhow::Result<Vec<Sample>> {
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut tasks = Vec::new();
    for k in 0..actors {
        let a = SyntheticActor { url: url.to_string(), mode: Mode::Async, env_rate, seed: k as u64 };
        tasks.push(a.spawn(cfg, None, stop_rx.clone()).await?);
    }
    let mut monitor = MonitorClient::connect(url.to_string()).await?;
    println!("  {:>7} {:>9} {:>5} {:>8} {:>12} {:>8}", "time s", "RSS MiB", "fds", "threads", "timesteps", "version");
    let start = Instant::now();
    let mut samples = Vec::new();
    loop {
        let (rss_mib, fds, threads) = read_proc(pid)?;
        let st = monitor.status(proto::StatusRequest {}).await?.into_inner();
        let s = Sample {
            seconds: start.elapsed().as_secs_f64(),
            rss_mib,
            fds,
            threads,
            timesteps: st.timesteps,
            policy_version: st.policy_version,
        };
        println!(
            "  {:>7.0} {:>9.1} {:>5} {:>8} {:>12} {:>8}",
            s.seconds, s.rss_mib, s.fds, s.threads, s.timesteps, s.policy_version
        );
        samples.push(s);
        if s.seconds >= seconds {
            break;
        }
        tokio::time::sleep(Duration::from_secs_f64(sample_every.min(seconds - s.seconds).max(0.1))).await;
    }
    let _ = stop_tx.send(true);
    for t in tasks {
        let _ = tokio::time::timeout(Duration::from_secs(5), t).await;
    }
    Ok(samples)
}

/// Flat: from the first sample after warm-up (a fifth of the run, at least the second sample)
/// to the last, RSS, descriptors and threads grew by no more than the slack, and training moved.
fn verdict(samples: &[Sample], rss_slack_mib: f64) -> anyhow::Result<()> {
    let warm =
        samples.iter().position(|s| s.seconds >= samples.last().map_or(0.0, |l| l.seconds) / 5.0).unwrap_or(0).max(1);
    let (Some(a), Some(b)) = (samples.get(warm), samples.last()) else {
        bail!("bench soak needs at least 3 samples; give it more time or a shorter --sample-seconds");
    };
    let max_rss = samples[warm..].iter().map(|s| s.rss_mib).fold(0.0, f64::max);
    println!(
        "  after warm-up ({:.0} s → {:.0} s): RSS {:.1} → {:.1} MiB (peak {:.1}), fds {} → {}, threads {} → {}, {} updates",
        a.seconds,
        b.seconds,
        a.rss_mib,
        b.rss_mib,
        max_rss,
        a.fds,
        b.fds,
        a.threads,
        b.threads,
        b.policy_version - a.policy_version
    );
    let mut grew = Vec::new();
    if b.rss_mib > a.rss_mib + rss_slack_mib {
        grew.push(format!("RSS grew {:.1} MiB", b.rss_mib - a.rss_mib));
    }
    if b.fds > a.fds + FD_SLACK {
        grew.push(format!("{} more open file descriptors", b.fds - a.fds));
    }
    if b.threads > a.threads + THREAD_SLACK {
        grew.push(format!("{} more threads", b.threads - a.threads));
    }
    if b.policy_version <= a.policy_version {
        grew.push("no update ran after warm-up".to_string());
    }
    if !grew.is_empty() {
        bail!("bench soak: not flat: {}", grew.join(", "));
    }
    println!("  flat: within {rss_slack_mib} MiB, {FD_SLACK} descriptors and {THREAD_SLACK} threads");
    Ok(())
}
