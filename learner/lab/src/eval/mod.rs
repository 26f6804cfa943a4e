//! Evaluation the way the paper measures it, over local cores: a controller (the walking
//! engine alone, or a run's newest checkpoint acting with its mean action) on each evaluation
//! task for a fixed step budget; mean timesteps per episode with a 95% bootstrap CI. The
//! report is what `pushback eval --out` writes and `pushback report` reads.

pub mod capability;
pub mod paired;
pub mod rate;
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
use stream::{Episodes, Stream};

/// A stream and the env it runs in, kept across `until_falls` rounds.
type StreamSlot = (Box<dyn pushback_common::env::Env>, Stream);

/// `until_falls`: a stream's share is run in about this many rounds (between which the falls
/// are counted), …
const UNTIL_FALLS_ROUNDS: u64 = 50;
/// … of at least this many steps per stream.
const MIN_ROUND_STEPS: u64 = 500;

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
    /// Control steps per task: the budget, or with `until_falls` the most a task may run.
    pub steps: u64,
    /// Stop a task once this many falls are seen (checked between rounds of every stream,
    /// so the result does not depend on the workers), or at `steps`.
    pub until_falls: Option<u64>,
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
    /// Forward distance ÷ time over the time the robot was up and past each episode's start
    /// ramp, m/s: the speed a fall's restart does not dilute. The 80 % rule uses it (0 in
    /// reports written before it was measured; `walking_speed_for_rule` falls back).
    #[serde(default)]
    pub speed_while_walking: f64,
    /// Every ended episode's length, the terminations by kind, the unfinished episodes (cut off
    /// by the budget, not counted as falls), steps and hits.
    #[serde(flatten)]
    pub detail: Episodes,
}

impl TaskResult {
    /// The speed the 80 % rule judges: while walking (`speed_while_walking`), or the overall
    /// one for reports that predate it.
    pub fn speed_for_rule(&self) -> f64 {
        if self.detail.walking_steps > 0 { self.speed_while_walking } else { self.walking_speed }
    }

    /// Walks at least 80 % of the commanded speed while up.
    pub fn walks(&self) -> bool {
        self.speed_for_rule() >= 0.8 * self.commanded_speed
    }

    /// Steps per fall as reports give it (`rate::Figure`): Garwood below 20 falls, a bootstrap
    /// over the streams above (seeded by the task), a one-sided bound without a fall. Reports
    /// written before the streams were recorded fall back to the totals.
    pub fn figure(&self, resamples: usize) -> rate::Figure {
        if self.detail.streams.is_empty() {
            return rate::Figure::from_counts(self.detail.steps, u64::from(self.detail.terminated));
        }
        rate::Figure::from_streams(&self.detail.streams, resamples, self.task as u64 + 1)
    }
}

/// What `--out` holds (and `pushback report --baseline` reads).
#[derive(Debug, Serialize, Deserialize)]
pub struct EvalReport {
    pub policy: String,
    /// Ball speed of every push, m/s.
    pub push_speed: f64,
    pub seed: u64,
    pub steps_per_task: u64,
    /// `--until-falls`: tasks stopped at this many falls, `steps_per_task` being the most
    /// they could run (`None`: every task ran `steps_per_task`).
    #[serde(default)]
    pub until_falls: Option<u64>,
    pub streams: usize,
    pub results: Vec<TaskResult>,
}

/// `eval --push-speeds`: one report per ball speed.
#[derive(Debug, Serialize, Deserialize)]
pub struct Robustness {
    pub policy: String,
    pub reports: Vec<EvalReport>,
}

/// The config that sets the robot and the pushes, and the checkpoint that acts (none for the
/// baseline).
pub(crate) fn load_policy(p: &PolicyChoice) -> anyhow::Result<(Config, Option<RunPolicy>)> {
    Ok(match p {
        PolicyChoice::Baseline(cfg) => ((**cfg).clone(), None),
        PolicyChoice::Run(dir) => (RunDir::new(dir).load_config(Task::Walk)?, Some(RunPolicy::load(dir)?)),
    })
}

/// The robot profile a policy runs on (its config's, or the baseline's).
pub fn policy_profile(p: &PolicyChoice) -> anyhow::Result<pushback_common::robot::Profile> {
    Ok(match p {
        PolicyChoice::Baseline(cfg) => cfg.env.nao.profile,
        PolicyChoice::Run(dir) => RunDir::new(dir).load_config(Task::Walk)?.env.nao.profile,
    })
}

/// One worker's acting function: the checkpoint's mean action, or the baseline's zero residuals.
pub(crate) fn actor(snapshot: Option<&RunPolicy>) -> impl FnMut(&[f32], &mut [f32]) + use<> {
    let mut policy = snapshot.map(|p| InferencePolicy::new(p.snapshot.clone()));
    let mut value = [0.0f32];
    move |obs, action| match policy.as_mut() {
        Some(p) => p.forward(obs, action, &mut value),
        None => action.fill(0.0),
    }
}

/// The worker threads to use: `workers`, or one per core.
pub(crate) fn worker_count(workers: Option<usize>) -> usize {
    workers.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)).max(1)
}

/// A progress bar over `total` `unit`s on stderr, or a hidden one.
pub(crate) fn progress_bar(show: bool, total: u64, unit: &str) -> ProgressBar {
    let bar = if show { ProgressBar::new(total) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template(&format!("{{bar:40}} {{pos}}/{{len}} {unit} {{per_sec}} eta {{eta}}"))
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

/// Runs every requested task; deterministic for a seed whatever the worker count.
pub fn evaluate(a: &EvalOptions) -> anyhow::Result<EvalReport> {
    if a.steps == 0 {
        bail!("--steps must be at least 1");
    }
    if a.streams == 0 {
        bail!("--streams must be at least 1");
    }
    if a.until_falls == Some(0) {
        bail!("--until-falls must be at least 1");
    }
    let (mut cfg, snapshot) = load_policy(&a.policy)?;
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
    let workers = worker_count(a.workers);
    let bar = progress_bar(a.progress, a.steps * a.tasks.len() as u64, "steps");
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
        // Every stream keeps its env and episode across rounds. A round advances each
        // unfinished stream by `chunk` steps; the fall count is looked at only between rounds.
        let chunk = match a.until_falls {
            Some(_) => (share(0) / UNTIL_FALLS_ROUNDS).max(MIN_ROUND_STEPS),
            None => u64::MAX,
        };
        let slots: Vec<Mutex<Option<StreamSlot>>> = (0..a.streams).map(|_| Mutex::new(None)).collect();
        loop {
            let next = AtomicUsize::new(0);
            std::thread::scope(|scope| {
                for _ in 0..workers.min(a.streams) {
                    scope.spawn(|| {
                        let mut acts = actor(snapshot.as_ref());
                        loop {
                            let k = next.fetch_add(1, Ordering::Relaxed);
                            if k >= a.streams {
                                break;
                            }
                            let mut slot = slots[k].lock().expect("no worker panics while holding a stream");
                            let (env, stream) = slot.get_or_insert_with(|| {
                                (make_env(task_kind, &env_cfg), Stream::new(task_seed.derive(k as u64)))
                            });
                            let budget = chunk.min(share(k) - stream.steps());
                            let mut ticks = 0u64;
                            let mut act = |obs: &[f32], action: &mut [f32]| {
                                acts(obs, action);
                                ticks += 1;
                                if ticks.is_multiple_of(1000) {
                                    bar.inc(1000);
                                }
                            };
                            stream.advance(env.as_mut(), budget, &mut act);
                            bar.inc(ticks % 1000);
                        }
                    });
                }
            });
            let (mut falls, mut left) = (0u64, false);
            for (k, slot) in slots.iter().enumerate() {
                let slot = slot.lock().expect("workers are done");
                let (_, stream) = slot.as_ref().expect("every stream ran");
                falls += u64::from(stream.falls());
                left |= stream.steps() < share(k);
            }
            if !left || a.until_falls.is_some_and(|k| falls >= k) {
                break;
            }
        }
        let mut all = Episodes::default();
        for slot in slots {
            let (env, stream) = slot.into_inner().expect("workers are done").expect("every stream ran");
            all.merge(&stream.finish(env.as_ref()));
        }
        let xs: Vec<f64> = all.lengths.iter().map(|&l| f64::from(l)).collect();
        let seconds = all.steps as f64 * f64::from(cfg.env.nao.control_dt);
        let walking_seconds = all.walking_steps as f64 * f64::from(cfg.env.nao.control_dt);
        results.push(TaskResult {
            task,
            label: task.label().into(),
            mean_timesteps: bootstrap_mean_ci(&xs, a.resamples, task_seed.derive(u64::MAX).0),
            steps_per_fall: steps_per_fall(&all.streams, a.resamples, task_seed.derive(u64::MAX - 1).0),
            episodes: all.lengths.len(),
            impulse_per_hit: if all.hits > 0 { all.impulse / all.hits as f64 } else { 0.0 },
            walking_speed: if seconds > 0.0 { all.travelled / seconds } else { 0.0 },
            commanded_speed: f64::from(humanoid.command.vx),
            speed_while_walking: if walking_seconds > 0.0 { all.walked / walking_seconds } else { 0.0 },
            detail: all,
        });
    }
    bar.finish_and_clear();
    Ok(EvalReport {
        policy: a.policy.name(),
        push_speed: f64::from(humanoid.push.speed),
        seed: a.seed,
        steps_per_task: a.steps,
        until_falls: a.until_falls,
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
            until_falls: None,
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

    /// `--until-falls`: the same result with one and two workers, stopped at a round
    /// boundary once the falls are in, with every stream run equally far; and a stream run in
    /// slices is the stream run through.
    #[test]
    fn until_falls_stops_deterministically_and_slices_change_nothing() {
        let mut a = args(1);
        a.tasks = vec![EvalTask::Sagittal];
        a.steps = 400_000;
        a.until_falls = Some(5);
        let one = evaluate(&a).unwrap();
        a.workers = Some(2);
        let two = evaluate(&a).unwrap();
        let key = |r: &EvalReport| serde_json::to_string(&r.results).unwrap();
        assert_eq!(key(&one), key(&two));
        let d = &one.results[0].detail;
        assert!(d.terminated >= 5, "stopped before 5 falls: {}", d.terminated);
        assert!(d.steps < 400_000, "ran the whole budget: {} steps", d.steps);
        assert!(d.streams.iter().all(|s| s.0 == d.streams[0].0), "streams ran unequally: {:?}", d.streams);
        assert_eq!(one.until_falls, Some(5));

        let cfg = Config::preset(Task::Walk);
        let env_cfg = EvalTask::Sagittal.apply(Task::Walk, &cfg.env).unwrap();
        let mut zero = |_: &[f32], out: &mut [f32]| out.fill(0.0);
        let mut env = make_env(Task::Walk, &env_cfg);
        let through = stream::run_stream(env.as_mut(), Seed(9), 1500, &mut zero);
        let mut env = make_env(Task::Walk, &env_cfg);
        let mut sliced = Stream::new(Seed(9));
        for n in [1, 499, 700, 300] {
            sliced.advance(env.as_mut(), n, &mut zero);
        }
        assert_eq!(sliced.finish(env.as_ref()), through);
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
            // Each fall's restart ramp slows the overall speed, not the speed while walking.
            assert!(r.detail.walking_steps < r.detail.steps, "{}: the ramps count as walking", r.label);
            assert!(
                r.speed_while_walking > r.walking_speed,
                "{}: {} against {}",
                r.label,
                r.speed_while_walking,
                r.walking_speed
            );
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
