//! Evaluation the way the paper measures it, over local cores: a controller (the walking
//! engine alone, or a run's newest checkpoint acting with its mean action) on each evaluation
//! task for a fixed step budget; mean timesteps per episode with a 95% bootstrap CI. The
//! report is what `pushback eval --out` writes and `pushback report` reads.

pub mod stats;
pub mod stream;
pub mod verdict;

use anyhow::bail;
use indicatif::{ProgressBar, ProgressStyle};
use pushback_common::config::Config;
use pushback_common::env::make_env;
use pushback_common::ids::Seed;
use pushback_common::policy::InferencePolicy;
use pushback_common::task::{EvalTask, Task};
use pushback_learner::run_dir::RunDir;
use pushback_learner::run_policy::RunPolicy;
use serde::{Deserialize, Serialize};
use stats::{MeanCi, StepsPerFall, bootstrap_mean_ci, steps_per_fall};
use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use stream::{Episodes, run_stream};

/// What acts.
#[derive(Clone, Debug)]
pub enum PolicyChoice {
    /// The walking engine alone (zero residuals), on this config's `walk` task.
    Baseline(Box<Config>),
    /// A walking task's run directory: its config.toml sets the robot, the action space and the
    /// push strength.
    Run(PathBuf),
}

impl PolicyChoice {
    /// "baseline" or the run directory, as reports name it.
    pub fn name(&self) -> String {
        match self {
            PolicyChoice::Baseline(_) => "baseline".into(),
            PolicyChoice::Run(d) => d.display().to_string(),
        }
    }
}

/// An evaluation to run.
#[derive(Clone, Debug)]
pub struct EvalOptions {
    pub policy: PolicyChoice,
    pub tasks: Vec<EvalTask>,
    /// Control steps per task.
    pub steps: u64,
    /// Seed of the episodes and of the bootstrap.
    pub seed: u64,
    /// Worker threads (`None`: one per core). Results do not depend on it.
    pub workers: Option<usize>,
    /// Independent env streams each task's budget is split into.
    pub streams: usize,
    /// Bootstrap resamples.
    pub resamples: usize,
    /// Show a progress bar on stderr.
    pub progress: bool,
    /// Replaces the push speed of the policy's (or the baseline's) config, m/s.
    pub push_speed: Option<f32>,
}

/// One task's result.
#[derive(Debug, Serialize, Deserialize)]
pub struct TaskResult {
    pub task: EvalTask,
    pub label: String,
    /// Mean timesteps per finished episode with its 95% CI (`None`: no episode ended). Biased
    /// low by the budget (long episodes are cut off); `steps_per_fall` is the estimator to use.
    pub mean_timesteps: Option<MeanCi>,
    /// All steps ÷ falls with a 95% bootstrap interval over the streams, or a lower bound.
    pub steps_per_fall: StepsPerFall,
    pub episodes: usize,
    /// Mean impulse a push delivered, N·s (0 without pushes).
    pub impulse_per_hit: f64,
    /// Forward distance walked ÷ time, m/s, and the commanded speed: a policy that survives by
    /// no longer walking shows here.
    pub walking_speed: f64,
    pub commanded_speed: f64,
    /// Every ended episode's length, the terminations by kind, the unfinished episodes (cut off
    /// by the budget, not counted as falls), steps and hits.
    #[serde(flatten)]
    pub detail: Episodes,
}

/// What `--out` holds (and `pushback report --baseline` reads).
#[derive(Debug, Serialize, Deserialize)]
pub struct EvalReport {
    pub policy: String,
    /// Ball speed of every push, m/s.
    pub push_speed: f64,
    pub seed: u64,
    pub steps_per_task: u64,
    pub streams: usize,
    pub results: Vec<TaskResult>,
}

/// `eval --push-speeds`: one report per ball speed.
#[derive(Debug, Serialize, Deserialize)]
pub struct Robustness {
    pub policy: String,
    pub reports: Vec<EvalReport>,
}

/// "812.3 [640.2, 1033.0]", "812.3 [640.2, ∞)" or "≥ 33333 (no fall in 100000 steps)".
pub fn steps_per_fall_cell(s: &StepsPerFall) -> String {
    match (s.value, s.lower_bound) {
        (Some(v), _) => match s.high {
            Some(h) => format!("{v:.1} [{:.1}, {h:.1}]", s.low),
            None => format!("{v:.1} [{:.1}, ∞)", s.low),
        },
        (None, Some(b)) => format!("≥ {b:.0} (no fall in {} steps)", s.steps),
        (None, None) => "—".into(),
    }
}

/// Runs every requested task; deterministic for a seed whatever the worker count.
pub fn evaluate(a: &EvalOptions) -> anyhow::Result<EvalReport> {
    if a.steps == 0 {
        bail!("--steps must be at least 1");
    }
    if a.streams == 0 {
        bail!("--streams must be at least 1");
    }
    let (cfg, snapshot) = match &a.policy {
        PolicyChoice::Baseline(cfg) => ((**cfg).clone(), None),
        PolicyChoice::Run(dir) => {
            let cfg = RunDir::new(dir).load_config(Task::Walk)?;
            (cfg, Some(RunPolicy::load(dir)?))
        }
    };
    let mut cfg = cfg;
    let task_kind = cfg.task;
    let humanoid = cfg
        .env
        .humanoid_mut(task_kind)
        .filter(|h| h.walk)
        .ok_or_else(|| anyhow::anyhow!("evaluation pushes a walking robot; task {task_kind} does not walk"))?;
    if let Some(v) = a.push_speed {
        humanoid.push.speed = v;
    }
    let humanoid = humanoid.clone();
    let workers =
        a.workers.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)).max(1);
    let total = a.steps * a.tasks.len() as u64;
    let bar = if a.progress { ProgressBar::new(total) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} steps {per_sec} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut results = Vec::new();
    for &task in &a.tasks {
        let env_cfg = task.apply(task_kind, &cfg.env).map_err(anyhow::Error::msg)?;
        let probe = make_env(task_kind, &env_cfg);
        if let Some(p) = &snapshot {
            p.check_dims(probe.spec().obs_dim(), probe.spec().act_dim(), task_kind)?;
        }
        drop(probe);
        // Stream k gets an equal share; the first (steps mod streams) get one more.
        let share = |k: usize| a.steps / a.streams as u64 + u64::from((k as u64) < a.steps % a.streams as u64);
        let task_seed = Seed(a.seed).derive(task as u64 + 1);
        let next = AtomicUsize::new(0);
        let slots: Mutex<Vec<Option<Episodes>>> = Mutex::new(vec![None; a.streams]);
        std::thread::scope(|scope| {
            for _ in 0..workers.min(a.streams) {
                scope.spawn(|| {
                    let mut env = make_env(task_kind, &env_cfg);
                    let mut policy = snapshot.as_ref().map(|p| InferencePolicy::new(p.snapshot.clone()));
                    let mut value = [0.0f32];
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        if k >= a.streams {
                            break;
                        }
                        let mut ticks = 0u64;
                        let mut act = |obs: &[f32], action: &mut [f32]| {
                            match policy.as_mut() {
                                Some(p) => p.forward(obs, action, &mut value),
                                None => action.fill(0.0),
                            }
                            ticks += 1;
                            if ticks.is_multiple_of(1000) {
                                bar.inc(1000);
                            }
                        };
                        let eps = run_stream(env.as_mut(), task_seed.derive(k as u64), share(k), &mut act);
                        bar.inc(ticks % 1000);
                        slots.lock().expect("no worker panics while holding the lock")[k] = Some(eps);
                    }
                });
            }
        });
        let mut all = Episodes::default();
        for e in slots.into_inner().expect("workers are done").into_iter().flatten() {
            all.merge(&e);
        }
        let xs: Vec<f64> = all.lengths.iter().map(|&l| f64::from(l)).collect();
        let seconds = all.steps as f64 * f64::from(cfg.env.nao.control_dt);
        results.push(TaskResult {
            task,
            label: task.label().into(),
            mean_timesteps: bootstrap_mean_ci(&xs, a.resamples, task_seed.derive(u64::MAX).0),
            steps_per_fall: steps_per_fall(&all.streams, a.resamples, task_seed.derive(u64::MAX - 1).0),
            episodes: all.lengths.len(),
            impulse_per_hit: if all.hits > 0 { all.impulse / all.hits as f64 } else { 0.0 },
            walking_speed: if seconds > 0.0 { all.travelled / seconds } else { 0.0 },
            commanded_speed: f64::from(humanoid.command.vx),
            detail: all,
        });
    }
    bar.finish_and_clear();
    Ok(EvalReport {
        policy: a.policy.name(),
        push_speed: f64::from(humanoid.push.speed),
        seed: a.seed,
        steps_per_task: a.steps,
        streams: a.streams,
        results,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(workers: usize) -> EvalOptions {
        EvalOptions {
            policy: PolicyChoice::Baseline(Box::new(Config::preset(Task::Walk))),
            tasks: vec![EvalTask::Sagittal, EvalTask::Uniform],
            steps: 1200,
            seed: 3,
            workers: Some(workers),
            streams: 4,
            resamples: 200,
            progress: false,
            push_speed: None,
        }
    }

    #[test]
    fn baseline_eval_is_identical_with_one_and_two_workers() {
        let (one, two) = (evaluate(&args(1)).unwrap(), evaluate(&args(2)).unwrap());
        let key = |r: &EvalReport| serde_json::to_string(&r.results).unwrap();
        assert_eq!(key(&one), key(&two));
        for r in &one.results {
            let d = &r.detail;
            assert_eq!(d.steps, 1200);
            let cut: u64 = d.unfinished.iter().map(|&u| u64::from(u)).sum();
            let ended: u64 = d.lengths.iter().map(|&l| u64::from(l)).sum();
            assert_eq!(r.episodes as u32, d.terminated + d.truncated + d.non_finite);
            assert_eq!(cut + ended, 1200, "every step belongs to an ended or a cut-off episode");
            assert!(d.unfinished.len() <= 4);
        }
    }

    /// The default push strength makes the walking engine fall in finite time on every task
    /// (mean 200–10,000 steps); a 10 m/s ball is survived at least 5× longer.
    #[test]
    fn default_pushes_topple_the_baseline_and_weak_ones_are_survived() {
        let mut a = args(2);
        a.tasks = EvalTask::ALL.to_vec();
        a.steps = 16_000;
        a.streams = 4;
        a.resamples = 500;
        let strong = evaluate(&a).unwrap();
        let mut means = std::collections::HashMap::new();
        for r in &strong.results {
            let m = r.mean_timesteps.unwrap_or_else(|| panic!("{}: no fall in {} steps", r.label, r.detail.steps));
            assert!(r.detail.terminated >= 3, "{}: only {} falls", r.label, r.detail.terminated);
            assert!((200.0..=10_000.0).contains(&m.mean), "{}: mean {m:?}", r.label);
            means.insert(r.task, m.mean);
        }
        let mut weak = Config::preset(Task::Walk);
        weak.env.walk.push.speed = 10.0;
        a.policy = PolicyChoice::Baseline(Box::new(weak));
        a.tasks = vec![EvalTask::Sagittal, EvalTask::Uniform];
        a.steps = 8000;
        let weak = evaluate(&a).unwrap();
        for r in &weak.results {
            let d = &r.detail;
            let per_fall = d.steps as f64 / f64::from(d.terminated.max(1));
            assert!(per_fall >= 5.0 * means[&r.task], "{}: a fall per {per_fall} steps under weak pushes", r.label);
            assert!(d.hits > 40, "{}: {} hits", r.label, d.hits);
        }
    }
}
