//! `pushback bench cluster`: one real learner (gRPC server, validation, the trainer thread
//! running PPO on the RAS preset's shape) fed by N synthetic actors, by default in a child
//! process at nice 19 (`fleet.rs`; `--fleet inline` keeps them in this process). Each actor
//! registers, subscribes to weights and uploads valid RAS-shaped batches, paced as its envs
//! stepping at R steps/s would produce them (±20 % per batch, seeded, so sync mode meets
//! stragglers), tagged with the newest version it holds; in sync mode it waits for the next
//! version after each batch, in async mode after `async_rollouts_per_version` batches under
//! one version, as real actors do. The figures say where one learner saturates.

use anyhow::{Context, bail};
use pushback_common::config::{Config, MAX_MESSAGE_BYTES, Mode};
use pushback_common::env::spec_for;
use pushback_common::ids::{ActorId, PolicyVersion};
use pushback_common::proto::{self, trainer_client::TrainerClient};
use pushback_common::task::Task;
use pushback_common::trajectory::{Batch, BatchShape};
use pushback_learner::metrics::UpdateRecord;
use pushback_learner::server::{Learner, LearnerOptions, ResumePolicy};
use rand::{Rng, SeedableRng};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime};
use tokio::sync::watch;

/// One configuration's figures over the measured updates.
pub struct ClusterRow {
    pub mode: Mode,
    pub actors: usize,
    /// Trained env steps/s, and what the actors' envs would produce if they never waited.
    pub achieved: f64,
    pub ideal: f64,
    pub update_seconds: f64,
    /// Trained steps ÷ the updates' own wall time: the cap C as this run's updates met it (the
    /// VM's speed drifts between a stand-alone measurement and the run).
    pub cap_in_run: f64,
    /// Weight broadcast: from the trainer publishing a version to an actor it grants holding
    /// it, ms (an ungranted actor hears of versions at most every half grant wait, on purpose).
    /// Read on the wall clock of both processes; a fleet at nice 19 adds its wait for a core.
    pub broadcast_p50_ms: f64,
    pub broadcast_max_ms: f64,
    /// CPU of the trainer thread and of the whole process, in cores.
    pub trainer_cpu: f64,
    pub process_cpu: f64,
    /// CPU of the synthetic fleet's process, in cores (None: the fleet ran in this process).
    pub fleet_cpu: Option<f64>,
    /// Batches the learner dropped (async: older than `max_policy_lag`).
    pub dropped: u64,
}

/// User plus system clock ticks in a `/proc/…/stat` line: the 12th and 13th fields after the
/// parenthesised name.
pub(super) fn stat_ticks(stat: &str) -> u64 {
    let rest = stat.rsplit_once(')').map_or("", |r| r.1);
    let f: Vec<&str> = rest.split_whitespace().collect();
    f.get(11).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0)
        + f.get(12).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0)
}

/// Clock ticks of the process and of the thread named `trainer` (Linux /proc, 100 Hz). A PPO
/// worker the trainer is starting carries the trainer's name until it names itself, with no
/// ticks yet: the trainer is the busiest thread of that name (reading whichever came last gave
/// 0 ticks in a short window, hence a wrapped or a 3.8-core figure).
fn cpu_ticks() -> (u64, u64) {
    let process = std::fs::read_to_string("/proc/self/stat").map(|s| stat_ticks(&s)).unwrap_or(0);
    let mut trainer = 0;
    if let Ok(tasks) = std::fs::read_dir("/proc/self/task") {
        for t in tasks.flatten() {
            if std::fs::read_to_string(t.path().join("comm")).is_ok_and(|c| c.trim() == "trainer") {
                trainer =
                    trainer.max(std::fs::read_to_string(t.path().join("stat")).map(|s| stat_ticks(&s)).unwrap_or(0));
            }
        }
    }
    (process, trainer)
}

/// The shortest window a row is measured over: async updates at 128-256 actors take ~0.1 s,
/// so 3 of them were a 0.2-0.4 s window, a few scheduler ticks.
const MIN_WINDOW: Duration = Duration::from_secs(3);

/// The most updates a row's warm-up waits for its updates to settle to the fleet's size.
const WARM_UP_UPDATES: usize = 20;

/// What a mode can reach at env rate `ideal` (N·R) with a learner that trains `cap` fresh steps/s:
/// async, whose actors do not wait through updates, min(N·R, C); sync, whose actors do,
/// 1 / (1/(N·R) + 1/C).
pub fn bound(mode: Mode, ideal: f64, cap: f64) -> f64 {
    match mode {
        Mode::Async => ideal.min(cap),
        Mode::Sync => 1.0 / (1.0 / ideal + 1.0 / cap),
    }
}

/// What one `bench cluster` run measures.
pub struct ClusterPlan {
    pub counts: Vec<usize>,
    pub threads: Vec<usize>,
    pub modes: Vec<Mode>,
    pub env_rate: f64,
    pub updates: u64,
    /// `async_rollouts_per_version` for the async rows (None: the config's default), so the
    /// bound on an actor's run-ahead can be compared in one build.
    pub rollouts_per_version: Option<u32>,
    /// `async_grant_wait_ms` for the async rows (None: the config's).
    pub grant_wait_ms: Option<u32>,
    /// Print each measured update (when it ended, its steps, time, lags, drops so far).
    pub trace: bool,
    /// `max_policy_lag` of the async rows (None: the config's).
    pub max_policy_lag: Option<u64>,
    pub fleet: FleetPlace,
    /// `ppo.batch_steps` (None: the preset's 4096), in the preset's 256-row minibatches, so
    /// the cost per sample and the cap C stay the preset's.
    pub batch_steps: Option<u32>,
    /// `async_update_growth` of the async rows (None: the config's; 1: every update
    /// `batch_steps`, as before the growth existed).
    pub update_growth: Option<u32>,
}

/// Where the synthetic actors run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FleetPlace {
    /// In the bench's own process, beside the learner: they share its tokio runtime and
    /// compete with the trainer's threads at the same priority.
    Inline,
    /// In a child process at this niceness (19: the learner has the cores whenever it wants
    /// them, as on a learner machine whose actors run elsewhere).
    Process { nice: i32 },
}

pub async fn bench_cluster(plan: &ClusterPlan) -> anyhow::Result<()> {
    let ClusterPlan { counts, threads, env_rate, updates, .. } = plan;
    let (env_rate, updates) = (*env_rate, *updates);
    let preset = Config::preset(Task::Ras);
    let per_version = plan.rollouts_per_version.unwrap_or(preset.async_rollouts_per_version);
    let grant_wait_ms = plan.grant_wait_ms.unwrap_or(preset.async_grant_wait_ms);
    println!(
        "bench cluster: RAS shape (obs 39, act 10, 64 units, {} steps per update, {}-row minibatches, {} epochs, 4 envs per actor), synthetic actors at {env_rate:.0} env steps/s each (±20 %), at least {updates} updates and {MIN_WINDOW:?} measured once updates settle; async actors wait after {per_version} batches under one version, max policy lag {}, grants {}, async updates up to {}× batch_steps",
        plan.batch_steps.map_or(preset.batch_steps(), |b| b as usize),
        preset.minibatch_rows(),
        preset.ppo.update_epochs,
        plan.max_policy_lag.unwrap_or(preset.max_policy_lag),
        if grant_wait_ms == 0 { "off".to_string() } else { format!("on (wait ≤ {grant_wait_ms} ms)") },
        plan.update_growth.unwrap_or(preset.async_update_growth)
    );
    match plan.fleet {
        FleetPlace::Inline => println!("  synthetic actors in the learner's process"),
        FleetPlace::Process { nice } => println!("  synthetic actors in a child process at nice {nice}"),
    }
    // The learner's cap C at each thread count: the PPO update alone, no actors running.
    let mut caps = Vec::new();
    for (&t, cap) in
        threads.iter().zip(super::bench_ppo(threads, Some(preset.minibatch_rows()), 9, super::Order::Steady)?)
    {
        println!("  cap C with {t} learner thread(s): {cap:.0} fresh env steps/s");
        caps.push((t, cap));
    }
    println!(
        "  {:<5} {:>7} {:>6} {:>11} {:>11} {:>10} {:>7} {:>10} {:>10} {:>7} {:>8} {:>16} {:>8} {:>8} {:>8} {:>7}",
        "mode",
        "threads",
        "actors",
        "achieved/s",
        "ideal/s",
        "bound/s",
        "share",
        "C in run",
        "bound(run)",
        "share",
        "update s",
        "broadcast ms",
        "trainer",
        "process",
        "fleet",
        "dropped"
    );
    for &mode in &plan.modes {
        for &(t, cap) in &caps {
            for &n in counts {
                let r = run_one(plan, mode, n, t).await?;
                let b = bound(mode, r.ideal, cap);
                let b_run = bound(mode, r.ideal, r.cap_in_run);
                println!(
                    "  {:<5} {:>7} {:>6} {:>11.0} {:>11.0} {:>10.0} {:>6.1}% {:>10.0} {:>10.0} {:>6.1}% {:>8.2} {:>6.1} (max {:>5.0}) {:>7.2}c {:>7.2}c {:>8} {:>7}",
                    format!("{:?}", r.mode).to_lowercase(),
                    t,
                    r.actors,
                    r.achieved,
                    r.ideal,
                    b,
                    100.0 * r.achieved / b,
                    r.cap_in_run,
                    b_run,
                    100.0 * r.achieved / b_run,
                    r.update_seconds,
                    r.broadcast_p50_ms,
                    r.broadcast_max_ms,
                    r.trainer_cpu,
                    r.process_cpu,
                    r.fleet_cpu.map_or("-".to_string(), |c| format!("{c:.2}c")),
                    r.dropped
                );
            }
        }
    }
    Ok(())
}

/// The bench learner's Adam step size: small enough that the policy stays the fresh one the
/// synthetic actors' log-densities assume.
const BENCH_LEARNING_RATE: f64 = 1e-9;

/// One row: `plan`'s settings in `mode` with `n` actors and `threads` learner threads.
async fn run_one(plan: &ClusterPlan, mode: Mode, n: usize, threads: usize) -> anyhow::Result<ClusterRow> {
    let (env_rate, updates, trace) = (plan.env_rate, plan.updates, plan.trace);
    let mut cfg = Config::preset(Task::Ras);
    cfg.mode = mode;
    cfg.async_rollouts_per_version = plan.rollouts_per_version.unwrap_or(cfg.async_rollouts_per_version);
    cfg.async_grant_wait_ms = plan.grant_wait_ms.unwrap_or(cfg.async_grant_wait_ms);
    cfg.max_policy_lag = plan.max_policy_lag.unwrap_or(cfg.max_policy_lag);
    cfg.async_update_growth = plan.update_growth.unwrap_or(cfg.async_update_growth);
    cfg.learner.threads = Some(threads as u32);
    cfg.actors = n as u32;
    // The preset's update size (two actors' batches), whatever the fleet: sync splits it.
    let update_steps = plan.batch_steps.unwrap_or_else(preset_batch_steps);
    cfg.ppo.batch_steps = Some(update_steps);
    cfg.ppo.num_minibatches = (update_steps as usize / Config::preset(Task::Ras).minibatch_rows()) as u32;
    let batch_steps = u64::from(cfg.ppo.n_steps * cfg.envs_per_actor);
    // Never finishes inside the bench; the schedule barely moves.
    cfg.total_timesteps = 1000 * batch_steps * n as u64 * (updates + 2);
    cfg.learner.checkpoint_every = 1_000_000;
    // The synthetic batches carry the fresh policy's log-density at its mean, true only while
    // the policy stays fresh: at the preset's step size a fast row drifted it far enough in a
    // few dozen updates that every batch of the current version passed the KL guard and was
    // dropped (docs/experiments/scaling/journal.md, "24 December"). An update's cost does not depend on its step
    // size, so the bench's learner takes tiny steps.
    cfg.ppo.learning_rate = BENCH_LEARNING_RATE;
    let dir = std::env::temp_dir().join(format!("pushback-bench-cluster-{}-{mode:?}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let learner = Learner::start(LearnerOptions {
        cfg: cfg.clone(),
        run_dir: pushback_learner::run_dir::RunDir::new(&dir),
        listen: "127.0.0.1:0".parse().expect("a literal address"),
        min_actors: n,
        local_actors: 0,
        resume: ResumePolicy::Refuse,
        security: Default::default(),
        init_from: None,
        metrics_listen: None,
    })
    .await?;
    let url = learner.url();

    // When each version was published, seen from inside the learner's process.
    let published: Arc<Mutex<HashMap<u64, SystemTime>>> = Default::default();
    let mut wrx = learner.shared.weights.subscribe();
    let pub2 = published.clone();
    let watcher = tokio::spawn(async move {
        while wrx.changed().await.is_ok() {
            let v = wrx.borrow().version.0;
            pub2.lock().expect("publication lock").insert(v, SystemTime::now());
        }
    });
    let mut metrics = learner.shared.metrics.subscribe();
    let receipts: Receipts = Default::default();
    let (stop_tx, stop_rx) = watch::channel(false);
    // Turns Some(why) if a fleet process dies: the bench then stops instead of waiting forever.
    let (_inline_never_exits, mut fleet_exited) = watch::channel(None);
    let fleet = match plan.fleet {
        FleetPlace::Inline => {
            let mut tasks = Vec::new();
            for k in 0..n {
                let a = SyntheticActor { url: url.clone(), mode, env_rate, seed: k as u64 };
                tasks.push(a.spawn(&cfg, Some(receipts.clone()), stop_rx.clone()).await?);
            }
            Fleet::Inline(tasks)
        }
        FleetPlace::Process { nice } => {
            let f = super::fleet::FleetProcess::start(&url, &cfg, n, env_rate, nice, &dir).await?;
            fleet_exited = f.exited.clone();
            Fleet::Process(f)
        }
    };
    let mut next = async |what: &str| -> anyhow::Result<Arc<UpdateRecord>> {
        tokio::select! {
            r = metrics.recv() => r.with_context(|| format!("the learner stopped {what}")),
            why = fleet_exited.wait_for(Option::is_some) => {
                let why = why.map_or_else(|_| "the synthetic fleet's watcher ended".to_string(), |w| w.clone().unwrap_or_default());
                bail!("{why} {what}")
            }
        }
    };

    // Warm-up, then the measured window. The first versions' rollouts were planned for the
    // actors registered by then (512 steps each), so the first updates train several times
    // a settled one (129k steps in one async update at 256 actors): the window starts after
    // the first update of at most twice a sync round or an async `batch_steps` that dropped
    // nothing (their late batches go stale), within WARM_UP_UPDATES.
    let envs = n * cfg.envs_per_actor as usize;
    let settled = 2 * match mode {
        Mode::Sync => (envs * cfg.rollout_steps_for(envs)).max(cfg.batch_steps()),
        // An async update may grow to `async_update_growth` × `batch_steps` once timed.
        Mode::Async => cfg.batch_steps() * cfg.async_update_growth as usize,
    } as u64;
    // On an error the learner stops before the bench returns: left to the runtime's shutdown,
    // its trainer thread panicked on the closing runtime after the bench's sentence.
    macro_rules! or_stop {
        ($e:expr) => {
            match $e {
                Ok(v) => v,
                Err(e) => {
                    let _ = learner.stop().await;
                    return Err(e);
                }
            }
        };
    }
    let mut first = or_stop!(next("before its first update").await);
    let dropped = |r: &UpdateRecord| r.dropped_batches.values().sum::<u64>();
    for _ in 0..WARM_UP_UPDATES {
        let update = or_stop!(next("during the warm-up").await);
        let calm = update.timesteps - first.timesteps <= settled && dropped(&update) == dropped(&first);
        first = update;
        if calm {
            break;
        }
    }
    let (p0, t0) = cpu_ticks();
    let f0 = fleet.cpu_ticks();
    let window_start = SystemTime::now();
    let clock = Instant::now();
    let mut last = first.clone();
    let mut update_seconds = 0.0;
    let mut measured = 0;
    while measured < updates || clock.elapsed() < MIN_WINDOW {
        let prev = last.clone();
        last = or_stop!(next("during the bench").await);
        if trace {
            println!(
                "    trace {mode:?} {threads}t {n}a: at {:>6.0} ms, v{} {} steps in {:.0} ms, lag {}/{:.2}/{}, dropped {:?}, {} actors",
                clock.elapsed().as_secs_f64() * 1e3,
                last.policy_version,
                last.timesteps - prev.timesteps,
                last.update_seconds * 1e3,
                last.policy_lag_min,
                last.policy_lag_mean,
                last.policy_lag_max,
                last.dropped_batches,
                last.connected_actors,
            );
        }
        update_seconds += last.update_seconds;
        measured += 1;
    }
    let secs = clock.elapsed().as_secs_f64();
    let (p1, t1) = cpu_ticks();
    let f1 = fleet.cpu_ticks();
    let window_end = SystemTime::now();
    let _ = stop_tx.send(true);
    let seen = match fleet {
        Fleet::Inline(tasks) => {
            for t in tasks {
                let _ = tokio::time::timeout(Duration::from_secs(5), t).await;
            }
            receipts.lock().expect("receipts lock").clone()
        }
        Fleet::Process(f) => f.stop().await?,
    };
    watcher.abort();
    learner.stop().await?;
    let _ = std::fs::remove_dir_all(&dir);
    let published = published.lock().expect("publication lock");
    let mut lat: Vec<f64> = seen
        .iter()
        .filter(|(_, t)| (window_start..=window_end).contains(t))
        .filter_map(|(v, t)| published.get(v).map(|p| t.duration_since(*p).unwrap_or_default().as_secs_f64() * 1e3))
        .collect();
    lat.sort_by(f64::total_cmp);
    let q = |f: f64| if lat.is_empty() { f64::NAN } else { lat[((lat.len() - 1) as f64 * f) as usize] };
    Ok(ClusterRow {
        mode,
        actors: n,
        achieved: (last.timesteps - first.timesteps) as f64 / secs,
        ideal: n as f64 * env_rate,
        update_seconds: update_seconds / measured as f64,
        cap_in_run: (last.timesteps - first.timesteps) as f64 / update_seconds.max(1e-9),
        broadcast_p50_ms: q(0.5),
        broadcast_max_ms: q(1.0),
        trainer_cpu: t1.saturating_sub(t0) as f64 / 100.0 / secs,
        process_cpu: p1.saturating_sub(p0) as f64 / 100.0 / secs,
        fleet_cpu: f0.zip(f1).map(|(a, b)| b.saturating_sub(a) as f64 / 100.0 / secs),
        dropped: dropped(&last).saturating_sub(dropped(&first)),
    })
}

/// The synthetic actors of one row.
enum Fleet {
    Inline(Vec<tokio::task::JoinHandle<()>>),
    Process(super::fleet::FleetProcess),
}

impl Fleet {
    /// The fleet process's clock ticks (None when inline: they are the bench process's).
    fn cpu_ticks(&self) -> Option<u64> {
        match self {
            Fleet::Inline(_) => None,
            Fleet::Process(f) => Some(f.cpu_ticks()),
        }
    }
}

/// The RAS preset's update size (its two actors' batches).
pub fn preset_batch_steps() -> u32 {
    Config::preset(Task::Ras).batch_steps() as u32
}

/// Where the broadcast latency is measured: each granted version an actor received and when,
/// on the wall clock (a fleet in another process shares it with the learner's).
pub type Receipts = Arc<Mutex<Vec<(u64, SystemTime)>>>;

/// An in-process actor without envs: it registers with `cfg`'s spec, follows the weights
/// stream and uploads valid batches of the preset's shape, paced like envs at `env_rate`.
pub struct SyntheticActor {
    pub url: String,
    pub mode: Mode,
    /// Env steps/s its envs would produce (each batch's time varies ±20 %).
    pub env_rate: f64,
    pub seed: u64,
}

impl SyntheticActor {
    /// Registers and subscribes now; the returned task uploads until `stop` turns true.
    pub async fn spawn(
        self,
        cfg: &Config,
        receipts: Option<Receipts>,
        mut stop: watch::Receiver<bool>,
    ) -> anyhow::Result<tokio::task::JoinHandle<()>> {
        let spec = spec_for(cfg.task, &cfg.env);
        let envs = cfg.envs_per_actor;
        let (obs_dim, act_dim) = (spec.obs_dim(), spec.act_dim());
        let shape_for = move |n_steps: usize| BatchShape { n_steps, num_envs: envs as usize, obs_dim, act_dim };
        let run_n_steps = cfg.ppo.n_steps as usize;
        let mut client = TrainerClient::connect(self.url.clone())
            .await
            .context("connecting a synthetic actor")?
            .max_encoding_message_size(MAX_MESSAGE_BYTES)
            .max_decoding_message_size(MAX_MESSAGE_BYTES);
        let reg = super::register_bench_actor(&mut client, &spec, envs).await?;
        let id = reg.actor_id;
        let mut weights = client.subscribe_weights(proto::SubscribeWeightsRequest { actor_id: id }).await?.into_inner();
        // (version, rollout steps per env, not granted) of the newest weights.
        let (vtx, mut vrx) = watch::channel((reg.policy_version, run_n_steps, false));
        tokio::spawn(async move {
            while let Ok(Some(w)) = weights.message().await {
                if let Some(receipts) = &receipts
                    && !w.not_granted
                {
                    receipts.lock().expect("receipts lock").push((w.policy_version, SystemTime::now()));
                }
                let n_steps = if w.n_steps == 0 { run_n_steps } else { w.n_steps as usize };
                if vtx.send((w.policy_version, n_steps, w.not_granted)).is_err() || w.training_done {
                    break;
                }
            }
        });
        let hash = spec.hash();
        // With the synthetic batch's waves and -0.9 the update guard refused every update
        // (approximate KL 15-80 nats) and the bench never got its first one.
        let log_std_init = cfg.ppo.log_std_init;
        let make = move |n_steps: usize| -> proto::TrajectoryBatch {
            Batch::synthetic(ActorId(id), PolicyVersion(0), hash, shape_for(n_steps))
                .at_fresh_policy_mean(log_std_init)
                .into()
        };
        let (sync, env_rate, seed) = (self.mode == Mode::Sync, self.env_rate, self.seed);
        // Async: the real actor's bound on batches rolled out under one version.
        let per_version = cfg.async_rollouts_per_version;
        let grant_wait = Duration::from_millis(cfg.async_grant_wait_ms.into());
        let mut fetch = client.clone();
        Ok(tokio::spawn(async move {
            let (tx, rx) = tokio::sync::mpsc::channel(2);
            let up = tokio::spawn(async move {
                client.upload_trajectories(tokio_stream::wrappers::ReceiverStream::new(rx)).await
            });
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            // One template per rollout length (sync mode's length follows the fleet).
            let mut templates: HashMap<usize, proto::TrajectoryBatch> = HashMap::new();
            // As the real actor, the first rollout waits for the stream's first weights: the
            // registration's version with the config's 512 steps raced it, and a batch of the
            // wrong length for the current version is refused and ends the upload stream
            // (10-24 of 128-256 actors quit that way in a run).
            tokio::select! {
                first = vrx.changed() => if first.is_err() { return },
                _ = stop.wait_for(|s| *s) => return,
            }
            // (version, batches sent under it) of the last batch.
            let mut sent: (u64, u32) = (u64::MAX, 0);
            // The version under which this actor waited out `grant_wait` ungranted: one batch.
            let mut overdue: Option<u64> = None;
            loop {
                // The rollout runs under the weights held when it starts.
                let (v, n_steps, withheld) = *vrx.borrow_and_update();
                if !sync && withheld && !grant_wait.is_zero() && overdue != Some(v) {
                    let timed_out = tokio::select! {
                        r = tokio::time::timeout(grant_wait, vrx.wait_for(|now| now.0 > v)) => r.is_err(),
                        _ = stop.wait_for(|s| *s) => break,
                    };
                    if timed_out {
                        overdue = Some(v);
                        // As the real actor: the stream left these weights out.
                        let req = proto::GetWeightsRequest { actor_id: id };
                        if let Err(e) = fetch.get_weights(req).await {
                            eprintln!("synthetic actor {id}: GetWeights failed: {e}");
                            break;
                        }
                    }
                    continue;
                }
                overdue = None;
                let batch_steps = (n_steps * envs as usize) as f64;
                let env_time = batch_steps / env_rate * rng.random_range(0.8..1.2);
                tokio::select! {
                    _ = tokio::time::sleep(Duration::from_secs_f64(env_time)) => {}
                    _ = stop.wait_for(|s| *s) => break,
                }
                let mut b = templates.entry(n_steps).or_insert_with(|| make(n_steps)).clone();
                b.policy_version = v;
                b.env_steps_per_second = env_rate;
                if tx.send(b).await.is_err() {
                    eprintln!("synthetic actor {id}: the upload stream ended");
                    break;
                }
                sent = if sent.0 == v { (v, sent.1 + 1) } else { (v, 1) };
                if sync || sent.1 >= per_version {
                    tokio::select! {
                        _ = vrx.wait_for(|now| now.0 > v) => {}
                        _ = stop.wait_for(|s| *s) => break,
                    }
                }
            }
            drop(tx);
            match up.await {
                Ok(Err(e)) if !*stop.borrow() => eprintln!("synthetic actor {id}: upload refused: {e}"),
                _ => {}
            }
        }))
    }
}
