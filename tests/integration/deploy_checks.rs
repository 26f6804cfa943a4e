//! deploy/build.sh's checks (deploy/checks.sh) under `set -euo pipefail`, many times over, so a
//! check that depends on a race (a pipeline whose reader exits early and kills its writer with
//! SIGPIPE) fails here every time instead of failing CI one run in five.

use pushback_tests::temp_dir;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const ROUNDS: u32 = 300;

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ sits in the repository").to_path_buf()
}

/// Runs `body` in bash with deploy/checks.sh sourced, under the options build.sh uses.
fn bash(body: &str) -> Output {
    let script = format!("set -Eeuo pipefail\nsource deploy/checks.sh\n{body}\n");
    Command::new("bash").arg("-c").arg(script).current_dir(repo_root()).output().expect("bash starts")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A static ELF with no libc at all, so it needs no static libc archive to link.
fn static_binary(dir: &Path) -> PathBuf {
    let src = dir.join("spin.c");
    std::fs::write(&src, "void _start(void) { for (;;) {} }\n").expect("write the C source");
    let bin = dir.join("spin");
    let out = Command::new("gcc")
        .args(["-static", "-nostdlib", "-o"])
        .arg(&bin)
        .arg(&src)
        .output()
        .expect("gcc starts (the machine's C compiler)");
    assert!(out.status.success(), "gcc -static failed: {}", stderr(&out));
    bin
}

#[test]
fn glibc_check_passes_every_time() {
    let out = bash(&format!("for i in $(seq {ROUNDS}); do require_glibc_234; done; glibc_version"));
    assert!(out.status.success(), "the glibc check failed under pipefail ({}): {}", out.status, stderr(&out));
    let v = String::from_utf8_lossy(&out.stdout);
    assert!(v.trim().split('.').all(|p| p.parse::<u32>().is_ok()), "glibc_version printed {v:?}");
}

#[test]
fn dynamic_binary_is_refused_every_time() {
    // This test binary links libc dynamically.
    let me = std::env::current_exe().expect("the test binary's path");
    let body = format!(
        "n=0; for i in $(seq {ROUNDS}); do if require_static '{}' 2>/dev/null; then n=$((n + 1)); fi; done; echo $n",
        me.display()
    );
    let out = bash(&body);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "0", "a dynamic binary passed as static");
    let once = bash(&format!("require_static '{}'", me.display()));
    assert!(!once.status.success());
    assert!(stderr(&once).contains("needs shared libraries"), "{}", stderr(&once));
}

#[test]
fn static_binary_passes_every_time() {
    let dir = temp_dir("deploy-static");
    let bin = static_binary(&dir);
    let out = bash(&format!("for i in $(seq {ROUNDS}); do require_static '{}'; done", bin.display()));
    assert!(out.status.success(), "a static binary was refused ({}): {}", out.status, stderr(&out));
}

/// A failing step ends build.sh with a sentence naming it: here an old glibc, faked through a
/// `getconf` earlier on PATH, so nothing is built.
#[test]
fn build_script_names_the_failed_step() {
    let dir = temp_dir("deploy-oldglibc");
    let fake = dir.join("getconf");
    std::fs::write(&fake, "#!/bin/sh\necho 'glibc 2.17'\n").expect("write the fake getconf");
    Command::new("chmod").arg("+x").arg(&fake).status().expect("chmod");
    let path = format!("{}:{}", dir.display(), std::env::var("PATH").unwrap_or_default());
    let out =
        Command::new("bash").arg(repo_root().join("deploy/build.sh")).env("PATH", path).output().expect("bash starts");
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(err.contains("glibc 2.17 is older than 2.34"), "{err}");
    assert!(err.contains("the step \"checking that glibc is at least 2.34\" failed"), "{err}");
}

/// The config files the repository ships (the cluster's and the docs') pass every rule over
/// every task's preset they could be layered on.
#[test]
fn shipped_config_files_validate() {
    use pushback_common::config::Config;
    use pushback_common::task::Task;
    for file in [
        "deploy/pushback.toml",
        "docs/model-v1.toml",
        "docs/experiments/action-space/ankle.toml",
        "docs/experiments/action-space/hips.toml",
        "docs/experiments/action-space/hip.toml",
        "docs/experiments/action-space/legs.toml",
        "docs/experiments/curriculum/rau-curriculum.toml",
        "docs/experiments/curriculum/rau-ramp.toml",
        "docs/experiments/nao-v5/nao-v5.toml",
    ] {
        let text = std::fs::read_to_string(repo_root().join(file)).expect("the file is in the repository");
        for task in Task::ALL {
            Config::from_toml_layered(&text, task).unwrap_or_else(|e| panic!("{file} over {task}: {e}"));
        }
    }
    // The study's configs change the action space and nothing else: RAU's observation.
    let rau = Config::preset(Task::Rau);
    let obs = pushback_common::env::spec_for(Task::Rau, &rau.env).obs_dim();
    for (set, actions) in [("ankle", 4), ("hips", 6), ("hip", 10), ("legs", 12)] {
        let file = format!("docs/experiments/action-space/{set}.toml");
        let text = std::fs::read_to_string(repo_root().join(&file)).expect("the file is in the repository");
        let c = Config::from_toml_layered(&text, Task::Rau).unwrap();
        let spec = pushback_common::env::spec_for(Task::Rau, &c.env);
        assert_eq!((spec.obs_dim(), spec.act_dim()), (obs, actions), "{file}");
        let mut same = c.clone();
        same.env.rau.action = rau.env.rau.action.clone();
        assert_eq!(same, rau, "{file} changes more than the action space");
    }
}
