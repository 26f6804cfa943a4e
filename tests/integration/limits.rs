//! Bounded resources: what idle or hostile clients can hold of a learner that trains on.

use crate::common::{rt, status};
use pushback_tests::*;
use std::time::{Duration, Instant};

/// Raises this process's soft limit on open files to at least `n` (the hard limit allowing):
/// the test holds thousands of sockets.
fn allow_open_files(n: u64) {
    // SAFETY: getrlimit/setrlimit only read and write the struct passed in.
    unsafe {
        let mut lim = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
        assert_eq!(libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim), 0);
        if lim.rlim_cur < n {
            assert!(lim.rlim_max >= n, "this machine allows only {} open files per process", lim.rlim_max);
            lim.rlim_cur = n;
            assert_eq!(libc::setrlimit(libc::RLIMIT_NOFILE, &lim), 0);
        }
    }
}

fn newest_checkpoint_version(run: &std::path::Path) -> u64 {
    std::fs::read_dir(run.join("checkpoints"))
        .map(|d| {
            d.filter_map(Result::ok)
                .filter_map(|e| {
                    let name = e.file_name().to_string_lossy().into_owned();
                    name.strip_prefix("ckpt-")?.strip_suffix(".json")?.parse::<u64>().ok()
                })
                .max()
                .unwrap_or(0)
        })
        .unwrap_or(0)
}

/// 2,000 idle connections to the metrics port of a learner limited to 1,024 open files: before
/// the cap they took every descriptor, and the next checkpoint's `File::create` failed. Now
/// the learner holds at most 64 (each for the header timeout), checkpoints go on and a scrape
/// is answered once the idle ones time out.
#[test]
fn two_thousand_idle_metrics_connections_leave_checkpoints_and_scrapes_working() {
    allow_open_files(4096);
    let dir = temp_dir("idle-metrics");
    let run = dir.join("run");
    let cfg = write_config(&dir, "[learner]\ncheckpoint_every = 1\n");
    let metrics = format!("127.0.0.1:{}", free_port());
    let args = ["--steps", "100000000", "--config", cfg.to_str().expect("utf-8"), "--metrics-listen", metrics.as_str()];
    let (mut learner, url) =
        start_learner_with(&run, &Launch { args: &args, fd_limit: Some(1024), ..Launch::default() });
    let _actor = start_actor(&url, 2);
    let rt = rt();
    rt.block_on(crate::common::wait_until(&url, Duration::from_secs(120), |m| m.policy_version >= 2));
    let idle: Vec<std::net::TcpStream> = (0..2000)
        .map(|i| {
            std::net::TcpStream::connect(&metrics)
                .unwrap_or_else(|e| panic!("idle connection {i}: {e} (the learner stopped accepting)"))
        })
        .collect();
    let before = newest_checkpoint_version(&run);
    let t0 = Instant::now();
    while newest_checkpoint_version(&run) < before + 3 {
        assert!(learner.wait_exit(Duration::ZERO).is_none(), "the learner died with the idle connections open");
        assert!(t0.elapsed() < Duration::from_secs(90), "no new checkpoint with 2,000 idle connections open");
        std::thread::sleep(Duration::from_millis(100));
    }
    let scraped = loop {
        use std::io::{Read, Write};
        let attempt = std::net::TcpStream::connect(&metrics).and_then(|mut s| {
            s.set_read_timeout(Some(Duration::from_secs(5)))?;
            write!(s, "GET /metrics HTTP/1.1\r\nHost: test\r\nConnection: close\r\n\r\n")?;
            let mut text = String::new();
            s.read_to_string(&mut text)?;
            Ok(text)
        });
        match attempt {
            Ok(text) if text.starts_with("HTTP/1.1 200") => break text,
            _ => {
                assert!(t0.elapsed() < Duration::from_secs(90), "no scrape answered after the idle ones timed out");
                std::thread::sleep(Duration::from_millis(200));
            }
        }
    };
    assert!(scraped.contains("pushback_policy_version"), "{scraped}");
    let s = rt.block_on(status(&url));
    assert!(s.policy_version > before, "training went on: {s:?}");
    drop(idle);
}
