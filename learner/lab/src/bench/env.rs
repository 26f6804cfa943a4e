//! `pushback bench env`: control steps/s of one env on one thread. The headline comes first
//! (the task's default model, random actions, resets included, against the model before the
//! simulator-speed work in the same run); `--sweep` then measures every physics lever for speed
//! and fidelity (standing tilt, walking, pushed walking, momentum of the floating robot).

use crate::walk_probe::walk;
use pushback_common::config::{ArmModel, Config, EnvConfig, HeadModel, MotorKind, NaoConfig, PushDirection};
use pushback_common::env::momentum::momentum_leak;
use pushback_common::env::{Env, EpisodeEnd, make_env};
use pushback_common::ids::Seed;
use pushback_common::task::Task;
use rand::{Rng, SeedableRng};
use std::time::Instant;

/// The robot model of `DYNAMICS_VERSION` 1.
pub fn model_v1() -> NaoConfig {
    NaoConfig::dynamics_v1()
}

/// Random actions in [−1, 1] for `steps` control steps, resetting after every episode end:
/// (control steps/s, resets).
fn random_action_rate(task: Task, env_cfg: &EnvConfig, steps: u64) -> (f64, u64) {
    let mut env = make_env(task, env_cfg);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let mut action = vec![0.0f32; env.spec().act_dim()];
    let mut obs = vec![0.0f32; env.spec().obs_dim()];
    let mut episodes = 0u64;
    env.reset(Seed(0));
    let t = Instant::now();
    for _ in 0..steps {
        for x in &mut action {
            *x = rng.random_range(-1.0..=1.0);
        }
        let out = env.step(&action);
        env.observe(&mut obs);
        if out.end.is_some() {
            episodes += 1;
            env.reset(Seed(episodes));
        }
    }
    (steps as f64 / t.elapsed().as_secs_f64(), episodes)
}

/// Zero actions for `steps` control steps (reset after each end): (control steps/s, falls).
fn zero_action_rate(task: Task, env_cfg: &EnvConfig, steps: u64) -> (f64, u64) {
    let mut env = make_env(task, env_cfg);
    let act = vec![0.0f32; env.spec().act_dim()];
    let mut obs = vec![0.0f32; env.spec().obs_dim()];
    env.reset(Seed(1));
    let mut falls = 0;
    let t = Instant::now();
    for _ in 0..steps {
        let out = env.step(&act);
        env.observe(&mut obs);
        if let Some(end) = out.end {
            falls += u64::from(end != EpisodeEnd::Truncated);
            env.reset(Seed(falls + 2));
        }
    }
    (steps as f64 / t.elapsed().as_secs_f64(), falls)
}

/// Standing still with zero actions: (control steps/s, max torso tilt in degrees, fell).
fn stand_probe(nao: &NaoConfig, steps: usize) -> (f64, f64, bool) {
    let mut cfg = Config::preset(Task::Stand);
    cfg.env.nao = nao.clone();
    let mut env = pushback_common::env::humanoid::Humanoid::stand(&cfg.env);
    env.reset(Seed(1));
    let mut max_tilt = 0.0f64;
    let t = Instant::now();
    let mut fell = false;
    for _ in 0..steps {
        let out = env.step(&[0.0; 4]);
        max_tilt = max_tilt.max(f64::from(env.tilt().to_degrees()));
        if out.end.is_some() {
            fell = out.end != Some(EpisodeEnd::Truncated);
            break;
        }
    }
    (steps as f64 / t.elapsed().as_secs_f64(), max_tilt, fell)
}

/// The walk preset with `nao`, pushes on (uniform α, default strength) or off.
fn walk_env(nao: &NaoConfig, pushed: bool) -> EnvConfig {
    let mut cfg = Config::preset(Task::Walk).env;
    cfg.nao = nao.clone();
    cfg.walk.push.enabled = pushed;
    cfg.walk.push.direction = PushDirection::Uniform;
    cfg
}

pub fn bench_env(task: Task, sweep: bool) -> anyhow::Result<()> {
    let steps = if task == Task::Cartpole { 200_000 } else { 10_000 };
    let mut cfg = Config::preset(task);
    // The walking engine is measured the way it is used: pushed (uniform α, default strength).
    if task == Task::Walk {
        cfg.env = walk_env(&cfg.env.nao, true);
    }
    let (sps, resets) = random_action_rate(task, &cfg.env, steps);
    println!(
        "bench env: task {task}{}, one env, one thread, random actions, {steps} control steps with resets: {sps:.0} control steps/s ({:.1} µs/step, {resets} resets)",
        if task == Task::Walk { " with the pusher" } else { "" },
        1e6 / sps
    );
    if task != Task::Cartpole {
        let mut old = cfg.env.clone();
        old.nao = model_v1();
        let (old_sps, _) = random_action_rate(task, &old, steps);
        println!(
            "  the same with the model before the speed work (all joints, 10 ms × 3 iterations): {old_sps:.0} control steps/s → {:.2}× now",
            sps / old_sps
        );
    }
    let n = 32;
    let before = resident_bytes();
    let envs: Vec<Box<dyn Env>> = (0..n).map(|_| make_env(task, &cfg.env)).collect();
    match (before, resident_bytes()) {
        (Some(b), Some(a)) => {
            println!(
                "  memory: {:.1} KiB resident per env ({n} envs built)",
                a.saturating_sub(b) as f64 / 1024.0 / n as f64
            )
        }
        _ => println!("  memory: /proc/self/statm unavailable"),
    }
    drop(envs);
    if sweep && task != Task::Cartpole {
        sweep_levers();
    }
    Ok(())
}

/// One physics setting of the sweep.
struct Lever {
    name: String,
    nao: NaoConfig,
}

fn levers() -> Vec<Lever> {
    let base = model_v1();
    let reduced = |arms, head| NaoConfig { arms, head, ..base.clone() };
    let mut out = vec![
        Lever { name: "v1: all joints, 10 ms × 3".into(), nao: base.clone() },
        Lever { name: "head rigid".into(), nao: reduced(ArmModel::Full, HeadModel::Rigid) },
        Lever { name: "head rigid, arms swing".into(), nao: reduced(ArmModel::Swing, HeadModel::Rigid) },
        Lever { name: "head rigid, arms rigid".into(), nao: reduced(ArmModel::Rigid, HeadModel::Rigid) },
    ];
    let swing = reduced(ArmModel::Swing, HeadModel::Rigid);
    for (dt, iters) in [(0.01f32, 2usize), (0.02, 3), (0.02, 4), (0.02, 6)] {
        out.push(Lever {
            name: format!("swing, {:.0} ms × {iters}", dt * 1000.0),
            nao: NaoConfig { physics_dt: dt, solver_iterations: iters, ..swing.clone() },
        });
    }
    for armature in [0.003f32, 0.01] {
        for (dt, iters) in [(0.01f32, 3usize), (0.01, 2), (0.02, 4), (0.02, 3)] {
            out.push(Lever {
                name: format!("swing, {:.0} ms × {iters}, armature {armature}", dt * 1000.0),
                nao: NaoConfig { physics_dt: dt, solver_iterations: iters, armature, ..swing.clone() },
            });
        }
    }
    for (dt, iters) in [(0.01f32, 3usize), (0.02, 3)] {
        out.push(Lever {
            name: format!("swing, {:.0} ms × {iters}, implicit motors", dt * 1000.0),
            nao: NaoConfig { physics_dt: dt, solver_iterations: iters, motor: MotorKind::Implicit, ..swing.clone() },
        });
    }
    out.push(Lever { name: "swing, 10 ms × 3, 2 PGS sweeps".into(), nao: NaoConfig { pgs_iterations: 2, ..swing } });
    let default = NaoConfig::default();
    if !out.iter().any(|l| l.nao == default) {
        out.push(Lever { name: "the default".into(), nao: default });
    }
    out
}

/// Speed and fidelity of every lever, as a Markdown table.
fn sweep_levers() {
    println!();
    println!(
        "| setting | stand steps/s | stand max tilt | walk + pushes steps/s (falls in 4000) | walk 3000 steps: forward, lateral (m) | momentum ±0.6 / ±0.2 rad, 4 s (kg·m/s) | CoM drift ±0.6 (cm) |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for l in levers() {
        let (stand_sps, tilt, stand_fell) = stand_probe(&l.nao, 1000);
        let (walk_sps, falls) = zero_action_rate(Task::Walk, &walk_env(&l.nao, true), 4000);
        let walk_cfg = walk_env(&l.nao, false);
        let (_, w) = walk(&walk_cfg, walk_cfg.walk.command, 3000, 1);
        let big = momentum_leak(&l.nao, 0.6, 9);
        let small = momentum_leak(&l.nao, 0.2, 9);
        println!(
            "| {} | {stand_sps:.0} | {tilt:.2}°{} | {walk_sps:.0} ({falls}) | {}{:.2}, {:.2} | {:.3} / {:.3} | {:.1} |",
            l.name,
            if stand_fell { " (fell)" } else { "" },
            if w.fell { format!("fell at {}: ", w.steps) } else { String::new() },
            w.forward,
            w.lateral,
            big.max_momentum,
            small.max_momentum,
            100.0 * big.com_drift
        );
    }
}

/// Resident set size of this process, bytes (Linux).
pub fn resident_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}
