//! The run directory's layout, in one place: every name a run or an experiment holds, the
//! resume decision and loading the saved config. Anything that reads or writes a run goes
//! through [`RunDir`] (one run) or [`ExperimentDir`] (`session-<k>` runs side by side).
//!
//! ```text
//! run/                      experiment/
//!   config.toml               session-0/   (a run)
//!   checkpoints/              session-1/
//!   progress.csv  episodes.csv
//!   tb/  eval.json  DONE  learner.addr  actor-<i>.log
//! ```

use anyhow::Context;
use pushback_common::config::Config;
use pushback_common::task::Task;
use std::path::{Path, PathBuf};

/// What to do with checkpoints already in the run directory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResumePolicy {
    /// Resume if there is one (a restarted cluster learner).
    Auto,
    /// There must be one (`--resume`).
    Require,
    /// There must be none (a new `pushback local` run must not silently continue an old one).
    Refuse,
    /// Start over: what a previous run left is moved aside first (`--fresh`, [`RunDir::set_aside`]).
    Fresh,
}

/// One run's directory.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    pub fn new(root: impl Into<PathBuf>) -> RunDir {
        RunDir { root: root.into() }
    }

    /// `runs/<prefix>-<UTC date>-<time>` (e.g. `runs/ras-20261215-174912`), stamped now.
    pub fn timestamped(prefix: &str) -> RunDir {
        let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
        RunDir::new(format!("runs/{prefix}-{}", crate::runlog::utc_stamp(secs)))
    }

    pub fn path(&self) -> &Path {
        &self.root
    }

    /// The resolved config the run was started with.
    pub fn config_file(&self) -> PathBuf {
        self.root.join("config.toml")
    }

    pub fn checkpoints(&self) -> PathBuf {
        self.root.join("checkpoints")
    }

    pub fn progress(&self) -> PathBuf {
        self.root.join("progress.csv")
    }

    pub fn episodes(&self) -> PathBuf {
        self.root.join("episodes.csv")
    }

    /// TensorBoard's event files.
    pub fn tensorboard(&self) -> PathBuf {
        self.root.join("tb")
    }

    /// What `pushback eval --out` writes for this run (and `report` reads).
    pub fn eval_json(&self) -> PathBuf {
        self.root.join("eval.json")
    }

    /// The learner's URL, for scripts (`pushback learner`).
    pub fn learner_addr(&self) -> PathBuf {
        self.root.join("learner.addr")
    }

    /// Local actor `i`'s stderr (`pushback local`).
    pub fn actor_log(&self, i: u32) -> PathBuf {
        self.root.join(format!("actor-{i}.log"))
    }

    /// The marker an experiment writes when this session reached its budget.
    pub fn done_marker(&self) -> PathBuf {
        self.root.join("DONE")
    }

    /// What a run leaves in its directory; [`RunDir::set_aside`] moves these.
    fn run_files(&self) -> [PathBuf; 8] {
        [
            self.config_file(),
            self.checkpoints(),
            self.progress(),
            self.episodes(),
            self.tensorboard(),
            self.eval_json(),
            self.done_marker(),
            self.learner_addr(),
        ]
    }

    /// Moves a previous run's files (config, checkpoints, logs, events) into
    /// `aside-<UTC stamp>/` inside the directory, so a fresh start loses nothing; returns where
    /// they went, or `None` when there was nothing to move. Call with the run's lock held.
    pub fn set_aside(&self) -> anyhow::Result<Option<PathBuf>> {
        let present: Vec<PathBuf> = self.run_files().into_iter().filter(|p| p.exists()).collect();
        if present.is_empty() {
            return Ok(None);
        }
        let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
        let stamp = crate::runlog::utc_stamp(secs);
        let aside = (0..)
            .map(|k| self.root.join(if k == 0 { format!("aside-{stamp}") } else { format!("aside-{stamp}-{k}") }))
            .find(|p| !p.exists())
            .expect("some suffix is free");
        std::fs::create_dir(&aside).with_context(|| format!("creating {}", aside.display()))?;
        for p in present {
            let to = aside.join(p.file_name().expect("run files have names"));
            std::fs::rename(&p, &to).with_context(|| format!("moving {} to {}", p.display(), to.display()))?;
        }
        std::fs::File::open(&self.root).and_then(|d| d.sync_all()).ok();
        Ok(Some(aside))
    }

    /// True once a learner has started here (it writes `config.toml` first).
    pub fn started(&self) -> bool {
        self.config_file().exists()
    }

    /// A run that has started is continued, a new one must not find checkpoints.
    pub fn resume_policy(&self) -> ResumePolicy {
        if self.started() { ResumePolicy::Require } else { ResumePolicy::Refuse }
    }

    /// True if an experiment marked this session finished.
    pub fn finished(&self) -> bool {
        self.done_marker().exists()
    }

    pub fn mark_finished(&self, timesteps: u64) -> anyhow::Result<()> {
        let p = self.done_marker();
        std::fs::write(&p, format!("{timesteps}\n")).with_context(|| format!("writing {}", p.display()))
    }

    /// The resolved config the run saved; `default_task` fills a file that names none.
    pub fn load_config(&self, default_task: Task) -> anyhow::Result<Config> {
        load_layered(Config::preset(default_task), &self.config_file())
    }

    /// The saved config, if the run has one.
    pub fn saved_config(&self) -> anyhow::Result<Option<Config>> {
        if !self.started() {
            return Ok(None);
        }
        self.load_config(Task::Cartpole).map(Some)
    }
}

/// `base` with the TOML file at `path` layered over it; errors name the file.
pub fn load_layered(base: Config, path: &Path) -> anyhow::Result<Config> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    base.layered(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// An experiment's directory: one run per session, `session-<k>`.
#[derive(Clone, Debug)]
pub struct ExperimentDir {
    root: PathBuf,
}

impl ExperimentDir {
    pub fn new(root: impl Into<PathBuf>) -> ExperimentDir {
        ExperimentDir { root: root.into() }
    }

    pub fn path(&self) -> &Path {
        &self.root
    }

    pub fn session(&self, k: u32) -> RunDir {
        RunDir::new(self.root.join(format!("session-{k}")))
    }

    /// Session `k` of this experiment if it has one, else the directory itself as one run (a
    /// transfer experiment's source may be a single run).
    pub fn session_or_self(&self, k: u32) -> RunDir {
        let s = self.session(k);
        if s.path().is_dir() { s } else { RunDir::new(&self.root) }
    }

    /// The runs under `root` that hold `file` (e.g. `progress.csv`), sorted by name; the
    /// directory itself when none does and it holds the file.
    pub fn runs_with(root: &Path, file: impl Fn(&RunDir) -> PathBuf) -> anyhow::Result<Vec<RunDir>> {
        let mut v: Vec<RunDir> = std::fs::read_dir(root)
            .with_context(|| format!("reading {}", root.display()))?
            .filter_map(|e| e.ok().map(|e| RunDir::new(e.path())))
            .filter(|r| file(r).is_file())
            .collect();
        v.sort_by(|a, b| a.path().cmp(b.path()));
        let this = RunDir::new(root);
        if v.is_empty() && file(&this).is_file() {
            v.push(this);
        }
        Ok(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_resumes_once_it_has_a_config_and_sessions_are_found_in_order() {
        let root = std::env::temp_dir().join(format!("pushback-rundir-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let exp = ExperimentDir::new(&root);
        for k in [1, 0, 10] {
            let s = exp.session(k);
            std::fs::create_dir_all(s.path()).unwrap();
            assert_eq!(s.resume_policy(), ResumePolicy::Refuse);
            std::fs::write(s.config_file(), "task = \"ras\"\n").unwrap();
            std::fs::write(s.progress(), "iteration\n").unwrap();
            assert_eq!(s.resume_policy(), ResumePolicy::Require);
        }
        assert_eq!(exp.session(0).load_config(Task::Cartpole).unwrap().task, Task::Ras);
        let names: Vec<_> = ExperimentDir::runs_with(&root, RunDir::progress)
            .unwrap()
            .iter()
            .map(|r| r.path().file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["session-0", "session-1", "session-10"]);
        assert_eq!(exp.session_or_self(7).path(), root.as_path());
        assert!(!exp.session(0).finished());
        exp.session(0).mark_finished(5).unwrap();
        assert!(exp.session(0).finished());
        let s0 = exp.session(0);
        let aside = s0.set_aside().unwrap().expect("session 0 had a run");
        assert!(!s0.started() && !s0.progress().exists() && !s0.finished());
        assert_eq!(std::fs::read_to_string(aside.join("config.toml")).unwrap(), "task = \"ras\"\n");
        assert!(aside.join("DONE").exists());
        assert_eq!(s0.set_aside().unwrap(), None, "nothing left to move");
        let _ = std::fs::remove_dir_all(&root);
    }
}
