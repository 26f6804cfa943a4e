//! `bench cluster` feeds its learner from a synthetic fleet in a child process, as a cluster's
//! actors run elsewhere: its rows report that process's CPU, and the fleet ends with the bench.

use pushback_tests::bin;

#[test]
fn bench_cluster_runs_its_fleet_in_a_child_process_and_ends_it() {
    let bench = std::process::Command::new(bin("pushback"))
        .args(["bench", "cluster", "--actors", "4", "--threads", "1", "--modes", "sync,async", "--updates", "1"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("starting pushback bench cluster");
    let pid = bench.id();
    let out = bench.wait_with_output().expect("running pushback bench cluster");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "bench cluster failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("synthetic actors in a child process at nice 19"), "{stdout}");
    let rows: Vec<Vec<&str>> = stdout
        .lines()
        .map(|l| l.split_whitespace().collect::<Vec<_>>())
        .filter(|f| matches!(f.first(), Some(&"sync" | &"async")))
        .collect();
    assert_eq!(rows.len(), 2, "one row per mode:\n{stdout}");
    for f in &rows {
        let (fleet, dropped) = (f[f.len() - 2], f[f.len() - 1]);
        // Inline, the fleet's column is "-": its CPU is the bench process's own.
        assert!(
            fleet.strip_suffix('c').is_some_and(|c| c.parse::<f64>().is_ok()),
            "the fleet process's CPU in cores, not {fleet:?}:\n{stdout}"
        );
        if f[0] == "sync" {
            assert_eq!(dropped, "0", "sync drops nothing:\n{stdout}");
        }
        let achieved: f64 = f[3].parse().expect("achieved steps/s");
        assert!(achieved > 0.0, "the learner trained on the fleet's batches:\n{stdout}");
    }
    // The bench returns only after its fleet exited; none of its fleets (their config lives
    // in the bench's own temp dirs, named by its pid) may be left behind.
    let own = format!("pushback-bench-cluster-{pid}-");
    let left: Vec<String> = std::fs::read_dir("/proc")
        .expect("/proc")
        .flatten()
        .filter_map(|p| std::fs::read(p.path().join("cmdline")).ok())
        .map(|c| String::from_utf8_lossy(&c).replace('\0', " "))
        .filter(|c| c.contains("bench fleet --learner") && c.contains(&own))
        .collect();
    assert!(left.is_empty(), "fleet processes outlived the bench: {left:?}");
}
