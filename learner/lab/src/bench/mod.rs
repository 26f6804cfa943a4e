//! The benchmarks of `pushback bench …`: each prints its figures (single thread unless
//! stated; release builds).

pub mod cluster;
pub mod env;
pub mod fleet;
pub mod soak;

use anyhow::{Context, bail};
use prost::Message;
use pushback_common::config::MAX_MESSAGE_BYTES;
use pushback_common::config::{Config, Mode, PpoConfig};
use pushback_common::env::{make_env, spec_for};
use pushback_common::ids::{ActorId, PolicyVersion, Seed};
use pushback_common::policy::{
    InferencePolicy, LOG_STD, ObsNormalizer, PolicyParams, PolicySnapshot, PolicySpec, gaussian_log_prob,
};
use pushback_common::proto::{self, trainer_client::TrainerClient};
use pushback_common::task::Task;
use pushback_common::trajectory::{Batch, BatchShape};
use pushback_learner::ppo::{Ppo, TrainingSet};
use pushback_learner::server::{ResumePolicy, spawn_grpc};
use pushback_learner::session::{self, SessionOptions, train};
use pushback_learner::shared::{Shared, SharedInit, TrainerMsg};
use rand::{Rng, SeedableRng};
use std::time::{Duration, Instant};

/// How `bench ppo` orders its updates within a round.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Order {
    /// One timed update per thread count, back to back: a many-thread update follows a
    /// one-thread one, whose ~50-80 ms left the other cores idle.
    Interleaved,
    /// Each timed update right after an untimed one at the same thread count: a learner
    /// training update after update (its sustained rate, the cap C).
    Steady,
}

/// PPO updates of the `ras` preset's shape (64 units, obs 39, act 10, a 4096-step batch of
/// 2 actors × 4 envs × 512 steps, minibatch 256, 10 epochs) with each of `threads` learner
/// threads (and this process's candle per-op threads, `RAYON_NUM_THREADS`), interleaved
/// round by round: this VM's speed drifts by a third within a minute, so separate series of
/// one thread count each compared different machines. Prints each count's median
/// samples·epoch/s and its median ratio to the first count over the rounds (each round times
/// every count once, in `order`); returns each count's median fresh env steps/s (÷ epochs).
/// `minibatch`: rows per minibatch (`None`: the preset's 4096 / 16 = 256).
pub fn bench_ppo(threads: &[usize], minibatch: Option<usize>, rounds: usize, order: Order) -> anyhow::Result<Vec<f64>> {
    pushback_learner::ppo::subnormal::flush_subnormals_on_this_thread(); // as the trainer thread runs
    let (spec, cfg, rollout) = ras_shape(minibatch);
    let (n, epochs, num_minibatches) = (rollout.len(), cfg.update_epochs, cfg.num_minibatches);
    let mut learners = Vec::new();
    for &t in threads {
        let mut ppo = Ppo::new(spec, cfg.clone(), 1)?;
        ppo.set_threads(t);
        let mut own = rollout.clone();
        own.old_log_probs = own_log_probs(&ppo, &own, spec.act_dim)?;
        ppo.update(&own, 3e-4, 0)?; // warm-up
        learners.push((ppo, own));
    }
    let rounds = rounds.max(1);
    let mut rates = vec![Vec::with_capacity(rounds); threads.len()];
    for round in 0..rounds {
        for ((ppo, own), r) in learners.iter_mut().zip(&mut rates) {
            if order == Order::Steady {
                own.old_log_probs = own_log_probs(ppo, own, spec.act_dim)?;
                ppo.update(own, 3e-4, 1000 + round as u64)?;
            }
            own.old_log_probs = own_log_probs(ppo, own, spec.act_dim)?;
            let t = Instant::now();
            let stats = ppo.update(own, 3e-4, round as u64 + 1)?;
            r.push((n * stats.epochs as usize) as f64 / t.elapsed().as_secs_f64());
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let mut out = Vec::new();
    for (&t, r) in threads.iter().zip(&rates) {
        let ratio = median(r.iter().zip(&rates[0]).map(|(a, b)| a / b).collect());
        let (lo, hi) = r.iter().fold((f64::MAX, 0.0f64), |(lo, hi), &x| (lo.min(x), hi.max(x)));
        let m = median(r.clone());
        println!(
            "bench ppo: ras preset shape (64 units, batch {n}, minibatch {}, {epochs} epochs), {order:?}, learner threads {t}, RAYON_NUM_THREADS={}: samples·epoch/s median {m:.0} (min {lo:.0}, max {hi:.0}, {rounds} updates) = {:.0} fresh env steps/s; {ratio:.2}× {} thread(s), median of paired rounds",
            n / num_minibatches as usize,
            std::env::var("RAYON_NUM_THREADS").unwrap_or_default(),
            m / f64::from(epochs),
            threads[0],
        );
        out.push(m / f64::from(epochs));
    }
    Ok(out)
}

/// The `ras` preset's network, PPO settings and a seeded 4096-row synthetic batch (log-probs
/// still to be set to the policy's own); `minibatch` rows per minibatch (`None`: 256).
fn ras_shape(minibatch: Option<usize>) -> (PolicySpec, PpoConfig, TrainingSet) {
    let preset = Config::preset(Task::Ras);
    let spec = PolicySpec { obs_dim: 39, act_dim: 10, hidden: preset.ppo.hidden as usize };
    let n = (preset.ppo.n_steps * preset.actors * preset.envs_per_actor) as usize;
    let num_minibatches = minibatch.map_or(preset.ppo.num_minibatches, |m| (n / m.clamp(1, n)) as u32);
    let cfg = PpoConfig { num_minibatches, ..preset.ppo.clone() };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut draw = |k: usize| -> Vec<f32> { (0..k).map(|_| rng.random_range(-1.0..1.0)).collect() };
    let rollout = TrainingSet {
        observations: draw(n * 39),
        actions: draw(n * 10),
        old_log_probs: vec![-9.2; n],
        old_values: draw(n),
        advantages: draw(n),
        returns: draw(n),
        weights: Vec::new(),
        stale_capped: 0.0,
    };
    (spec, cfg, rollout)
}

/// Each job of a minibatch at the `ras` shape timed alone on this thread (`bench ppo --jobs`):
/// the whole loss (one thread), its policy and value halves (two threads run one each, so a
/// minibatch lasts at least the longer), and each head's Adam step. Prints medians over
/// `reps` interleaved repetitions and the two-thread ratio the halves allow.
pub fn bench_ppo_jobs(minibatch: Option<usize>, reps: usize) -> anyhow::Result<()> {
    let (spec, cfg, rollout) = ras_shape(minibatch);
    let rows = rollout.len() / cfg.num_minibatches as usize;
    let learner = || -> anyhow::Result<(Ppo, TrainingSet)> {
        pushback_learner::ppo::subnormal::flush_subnormals_on_this_thread();
        let ppo = Ppo::new(spec, cfg.clone(), 1)?;
        let mut own = rollout.clone();
        own.old_log_probs = own_log_probs(&ppo, &own, spec.act_dim)?;
        Ok((ppo, own))
    };
    let (mut ppo, own) = learner()?;
    ppo.job_times(&own, rows, 20)?; // warm-up
    let t = ppo.job_times(&own, rows, reps.max(1))?;
    let (one, two) = (t.whole + t.step_policy + t.step_value, t.policy.max(t.value) + t.step_policy.max(t.step_value));
    println!(
        "bench ppo --jobs: ras preset shape, minibatch {rows}, median µs of {reps} repetitions on one thread: whole loss {:.1}, policy half {:.1}, value half {:.1}, Adam step actor {:.1} / critic {:.1}; a two-thread minibatch lasts at least {two:.1} µs against {one:.1}: at most {:.2}× one thread (before hand-offs)",
        t.whole,
        t.policy,
        t.value,
        t.step_policy,
        t.step_value,
        one / two,
    );
    // The machine's own ceiling: two learners that share nothing, one per thread, against
    // one alone, in short alternated blocks (this VM's speed drifts within a second).
    let blocks = 40;
    let per_block = (reps / blocks).max(5);
    let barrier = std::sync::Barrier::new(2);
    let run = |me: usize| -> anyhow::Result<Vec<(f64, f64)>> {
        let (mut p, o) = learner()?;
        p.job_times(&o, rows, 20)?;
        let mut out = Vec::new();
        for _ in 0..blocks {
            // Alone: thread 0 works, thread 1 waits; then both at once.
            barrier.wait();
            let alone = if me == 0 { p.job_times(&o, rows, per_block)?.whole } else { 0.0 };
            barrier.wait();
            let both = p.job_times(&o, rows, per_block)?.whole;
            out.push((alone, both));
        }
        Ok(out)
    };
    let times: Vec<Vec<(f64, f64)>> = std::thread::scope(|s| {
        let run = &run;
        let (a, b) = (s.spawn(move || run(0)), s.spawn(move || run(1)));
        [a, b].into_iter().map(|h| h.join().expect("a bench thread panicked")).collect::<anyhow::Result<_>>()
    })?;
    let mut ratios: Vec<f64> =
        times[0].iter().zip(&times[1]).map(|(&(alone, b0), &(_, b1))| alone / b0 + alone / b1).collect();
    ratios.sort_by(f64::total_cmp);
    println!(
        "bench ppo --jobs: two independent learners, one per thread, train {:.2}× one alone (median of {blocks} alternated blocks of {per_block} minibatches; quartiles {:.2}–{:.2}): the machine's ceiling for any two-thread split",
        ratios[blocks / 2],
        ratios[blocks / 4],
        ratios[3 * blocks / 4]
    );
    Ok(())
}

/// The log-probs `ppo`'s current policy gives `r`'s actions, as an actor would have recorded
/// them, so each timed update starts at ratio 1 like a real one. Fixed log-probs drift away
/// from the policy the bench keeps updating, and the update guard (approximate KL above 10
/// nats) refused the first update and stopped the bench.
fn own_log_probs(ppo: &Ppo, r: &TrainingSet, act_dim: usize) -> anyhow::Result<Vec<f32>> {
    let means: Vec<f32> = ppo.means(&r.observations)?.flatten_all()?.to_vec1()?;
    let snapshot = ppo.snapshot()?;
    let log_std = snapshot.params.get(LOG_STD);
    Ok(r.actions.chunks(act_dim).zip(means.chunks(act_dim)).map(|(a, m)| gaussian_log_prob(a, m, log_std)).collect())
}

/// 10,000 timed single calls (after 1,000 warm-up calls) of `p` on `obs`: (p50, p99, p99.9,
/// max) in µs.
fn time_calls(p: &mut InferencePolicy, obs: &[f32]) -> [f64; 4] {
    let s = p.spec();
    let rows = obs.len() / s.obs_dim;
    let (mut m, mut v) = (vec![0.0; rows * s.act_dim], vec![0.0; rows]);
    for _ in 0..1000 {
        p.forward(obs, &mut m, &mut v);
    }
    let mut ns: Vec<u64> = (0..10_000)
        .map(|_| {
            let t = Instant::now();
            p.forward(std::hint::black_box(obs), &mut m, &mut v);
            t.elapsed().as_nanos() as u64
        })
        .collect();
    ns.sort_unstable();
    let q = |f: f64| ns[((ns.len() - 1) as f64 * f) as usize] as f64 / 1000.0;
    [q(0.5), q(0.99), q(0.999), *ns.last().expect("10,000 samples") as f64 / 1000.0]
}

/// Inference latency of the actors' f32 forward pass: random 8- and 64-unit nets at batch 1
/// and 8, or (`policy`) a trained run's newest checkpoint on states it meets, one at a time
/// (the paper's measurement: 10,000 single-state inferences, all under 0.45 ms).
pub fn bench_inference(policy: Option<&std::path::Path>) -> anyhow::Result<()> {
    if let Some(dir) = policy {
        let run = pushback_learner::run_policy::RunPolicy::load(dir)?;
        let cfg = pushback_learner::run_dir::RunDir::new(dir).load_config(Task::Walk)?;
        let mut env = make_env(cfg.task, &cfg.env);
        env.reset(Seed(1));
        let mut obs = vec![0.0f32; env.spec().obs_dim()];
        env.observe(&mut obs);
        let mut p = InferencePolicy::new(run.snapshot);
        let [p50, p99, p999, max] = time_calls(&mut p, &obs);
        let s = p.spec();
        println!(
            "bench inference: {} (v{}, hidden {}, obs {}, act {}), 10,000 single-state calls: p50 {p50:.2} µs, p99 {p99:.2} µs, p99.9 {p999:.2} µs, max {max:.2} µs (the paper: all under 450 µs)",
            dir.display(),
            run.manifest.policy_version,
            s.hidden,
            s.obs_dim,
            s.act_dim
        );
        return Ok(());
    }
    println!("bench inference: hand-written f32 forward (what actors run), 10,000 timed calls each, obs 39, act 10");
    for hidden in [8usize, 64] {
        for batch in [1usize, 8] {
            let spec = PolicySpec { obs_dim: 39, act_dim: 10, hidden };
            let snap =
                PolicySnapshot { params: PolicyParams::init(spec, 0.0, 1), obs_norm: ObsNormalizer::new(39, 10.0) };
            let mut p = InferencePolicy::new(snap);
            let obs: Vec<f32> = (0..batch * 39).map(|i| (i as f32 * 0.1).sin()).collect();
            let [p50, p99, _, max] = time_calls(&mut p, &obs);
            println!("  hidden {hidden:>2}, batch {batch}: p50 {p50:.2} µs, p99 {p99:.2} µs, max {max:.2} µs");
        }
    }
    Ok(())
}

/// `seconds` of uploads from `actors` synthetic actors.
pub async fn bench_ingest(seconds: f64, actors: usize) -> anyhow::Result<()> {
    // The real gRPC server and validation path; the trainer is replaced by a drain that counts,
    // so the figure is what ingest can accept, not what PPO can consume.
    let cfg = Config::preset(Task::Cartpole);
    let spec = spec_for(cfg.task, &cfg.env);
    let (shared, mut rx) = Shared::new(SharedInit {
        cfg: cfg.clone(),
        spec: spec.clone(),
        min_actors: 1,
        version: 0,
        timesteps: 0,
        first_actor_id: 0,
    });
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let url = format!("http://{}", listener.local_addr()?);
    let (server, stop) = spawn_grpc(shared.clone(), listener, &Default::default()).await?;
    let drain = tokio::spawn(async move {
        let mut steps = 0u64;
        while let Some(m) = rx.recv().await {
            if let TrainerMsg::Batch(b, _) = m {
                steps += b.steps() as u64;
            }
        }
        steps
    });
    let envs = 16u32;
    let t_steps = cfg.ppo.n_steps;
    let deadline = Instant::now() + Duration::from_secs_f64(seconds);
    let mut tasks = Vec::new();
    let mut bytes_per_step = 0.0;
    for _ in 0..actors {
        let mut client = TrainerClient::connect(url.clone()).await?.max_encoding_message_size(MAX_MESSAGE_BYTES);
        let reg = register_bench_actor(&mut client, &spec, envs).await?;
        let batch =
            synthetic_batch(reg.actor_id, spec.hash(), envs as usize, t_steps as usize, spec.obs_dim(), spec.act_dim());
        bytes_per_step = batch.encoded_len() as f64 / f64::from(envs * t_steps);
        tasks.push(tokio::spawn(async move {
            let (tx, rx) = tokio::sync::mpsc::channel(4);
            let up = tokio::spawn(async move {
                client.upload_trajectories(tokio_stream::wrappers::ReceiverStream::new(rx)).await
            });
            while Instant::now() < deadline {
                if tx.send(batch.clone()).await.is_err() {
                    break;
                }
            }
            drop(tx);
            up.await.ok().and_then(|r| r.ok()).map(|r| r.into_inner().steps_accepted).unwrap_or(0)
        }));
    }
    let t0 = Instant::now();
    let mut accepted = 0;
    for t in tasks {
        accepted += t.await?;
    }
    let secs = t0.elapsed().as_secs_f64();
    let _ = stop.send(());
    let _ = tokio::time::timeout(Duration::from_secs(2), server).await;
    drop(shared);
    let drained =
        tokio::time::timeout(Duration::from_secs(2), drain).await.ok().and_then(|r| r.ok()).unwrap_or(accepted);
    println!(
        "bench ingest: {} synthetic actors × {envs} envs × {t_steps} steps per batch, cart-pole dims (obs {}, act {}), loopback, validation on, {:.1} s",
        actors,
        spec.obs_dim(),
        spec.act_dim(),
        secs
    );
    println!(
        "  accepted {:.0} steps/s ({} steps, {} reached the trainer queue), {:.1} bytes/step on the wire",
        accepted as f64 / secs,
        accepted,
        drained,
        bytes_per_step
    );
    Ok(())
}

/// Registers a synthetic actor of `spec` with `envs` envs.
pub(crate) async fn register_bench_actor(
    client: &mut TrainerClient<tonic::transport::Channel>,
    spec: &pushback_common::spec::EnvSpec,
    envs: u32,
) -> anyhow::Result<proto::RegisterResponse> {
    let req = proto::RegisterRequest { spec: Some(spec.into()), build_version: "bench".into(), num_envs: envs };
    Ok(client.register(req).await?.into_inner())
}

fn synthetic_batch(actor: u64, hash: u64, e: usize, t: usize, o: usize, a: usize) -> proto::TrajectoryBatch {
    let shape = BatchShape { n_steps: t, num_envs: e, obs_dim: o, act_dim: a };
    Batch::synthetic(ActorId(actor), PolicyVersion(0), hash, shape).into()
}

/// Control steps/s of `k` envs stepped with the policy's action sampling but no network (the
/// ceiling of what one actor core can produce), and the share of it spent in inference.
fn envs_alone(task: Task, k: usize, steps: usize) -> (f64, f64) {
    let cfg = Config::preset(task);
    let envs = (0..k).map(|_| make_env(task, &cfg.env)).collect();
    let mut r = pushback_common::rollout::Rollouts::new(envs, Seed(1));
    r.timing = true;
    let spec = PolicySpec { obs_dim: r.spec().obs_dim(), act_dim: r.spec().act_dim(), hidden: cfg.ppo.hidden as usize };
    let mut p = InferencePolicy::new(PolicySnapshot {
        params: PolicyParams::init(spec, 0.0, 1),
        obs_norm: ObsNormalizer::new(spec.obs_dim, 10.0),
    });
    let t = Instant::now();
    let n_steps = steps / k;
    let _ = r.collect(&mut p, n_steps, pushback_common::ids::ActorId(1), pushback_common::ids::PolicyVersion(0));
    let secs = t.elapsed().as_secs_f64();
    ((n_steps * k) as f64 / secs, r.times.inference / secs)
}

/// `steps` env steps per run on `task`, sync and async, 1 and 2 actors.
pub async fn bench_e2e(task: Task, steps: u64) -> anyhow::Result<()> {
    let base = std::env::temp_dir().join(format!("pushback-bench-e2e-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    session::actor_binary().context("the e2e bench starts real actor processes")?;
    let k = 8usize;
    let alone_steps = if task == Task::Cartpole { 200_000 } else { 8_000 };
    let (alone, inference_share) = tokio::task::spawn_blocking(move || envs_alone(task, k, alone_steps)).await?;
    println!("bench e2e: task {}, {k} envs per actor, {} steps per run, RAYON_NUM_THREADS=1", task, steps);
    println!(
        "  envs alone (rollout loop with inference, no network), one core: {alone:.0} steps/s, {:.1}% of it in policy inference",
        100.0 * inference_share
    );
    for mode in [Mode::Sync, Mode::Async] {
        for actors in [1u32, 2] {
            let mut cfg = Config::preset(task);
            cfg.actors = actors;
            cfg.envs_per_actor = k as u32;
            cfg.total_timesteps = steps;
            cfg.mode = mode;
            cfg.learner.checkpoint_every = 1_000_000;
            let dir = base.join(format!("{mode:?}-{actors}"));
            let opts = SessionOptions {
                run_dir: pushback_learner::run_dir::RunDir::new(dir),
                resume: ResumePolicy::Refuse,
                show_progress: false,
                init_from: None,
                metrics_listen: None,
            };
            let out = train(cfg, opts).await?;
            if out.interrupted {
                bail!("interrupted");
            }
            let sps = out.status.timesteps as f64 / out.wall_seconds;
            let learn = out.update_seconds / out.wall_seconds;
            println!(
                "  {mode:?}, {actors} actor(s): {sps:.0} steps/s end to end = {:.0}% of {actors} × envs alone; the trainer spent {:.0}% of the wall time in PPO updates",
                100.0 * sps / (alone * f64::from(actors)),
                100.0 * learn
            );
        }
    }
    let _ = std::fs::remove_dir_all(&base);
    Ok(())
}

/// `pushback eval`'s inner loop on one thread (multiply by the workers for a box's rate).
pub fn bench_eval() {
    use crate::eval::stream::run_stream;
    use pushback_common::task::EvalTask;
    let steps = 10_000;
    println!("bench eval: one evaluation stream, one thread, {steps} control steps, sagittal pushes");
    let cfg = Config::preset(Task::Walk);
    let env_cfg = EvalTask::Sagittal.apply(Task::Walk, &cfg.env).expect("walk walks");
    let mut env = make_env(Task::Walk, &env_cfg);
    let t = Instant::now();
    let eps = run_stream(env.as_mut(), Seed(1), steps, &mut |_, a| a.fill(0.0));
    let sps = steps as f64 / t.elapsed().as_secs_f64();
    println!("  baseline (walk, zero residual): {sps:.0} steps/s ({} falls)", eps.terminated);
    let ras = Config::preset(Task::Ras);
    let env_cfg = EvalTask::Sagittal.apply(Task::Ras, &ras.env).expect("ras walks");
    let mut env = make_env(Task::Ras, &env_cfg);
    let spec = PolicySpec { obs_dim: env.spec().obs_dim(), act_dim: env.spec().act_dim(), hidden: 64 };
    let snap =
        PolicySnapshot { params: PolicyParams::init(spec, 0.0, 1), obs_norm: ObsNormalizer::new(spec.obs_dim, 10.0) };
    let mut policy = InferencePolicy::new(snap);
    let mut value = [0.0f32];
    let t = Instant::now();
    let eps = run_stream(env.as_mut(), Seed(1), steps, &mut |o, a| policy.forward(o, a, &mut value));
    let sps = steps as f64 / t.elapsed().as_secs_f64();
    println!("  64-unit policy (ras, untrained weights, mean action): {sps:.0} steps/s ({} falls)", eps.terminated);
}
