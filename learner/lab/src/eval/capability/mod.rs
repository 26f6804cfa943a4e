//! The push-recovery capability map (beyond the paper): single-push trials. The robot walks for
//! `settle_s` after a reset, then (after a seeded 0..=one gait cycle, so the push meets the
//! walk at a random phase) one ball arrives from direction α at a given speed; the trial is a
//! recovery if the robot is still up `hold_s` after the hit. Per direction, the speeds of an
//! ascending grid run in order, `trials` trials each, until two speeds in a row recover
//! nothing (higher ones are left unrun: the rate falls with the push); `half` turns the counts
//! into the speed and the impulse at which the policy recovers half the time.
//!
//! Trial `t` of direction `d` has the same seed at every speed and for every policy (common
//! random numbers: the same reset noise and gait phase), so the cells of a map and the maps of
//! two policies differ by the push and the policy, not by luck. Directions are independent jobs
//! on the worker threads; the result does not depend on the worker count.

pub mod half;

use super::PolicyChoice;
use anyhow::bail;
use half::Half;
use indicatif::ProgressBar;
use pushback_common::config::{EnvConfig, PushDirection};
use pushback_common::env::{Env, make_env};
use pushback_common::ids::Seed;
use pushback_common::robot::Profile;
use pushback_common::task::Task;
use serde::{Deserialize, Serialize};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Most directions a map may ask for (one per degree would already be 360 jobs).
pub const MAX_DIRECTIONS: usize = 360;
/// A direction stops after this many speeds in a row without a recovery.
const STOP_AFTER_ZERO: usize = 2;

#[derive(Clone, Debug)]
pub struct CapabilityOptions {
    pub policy: PolicyChoice,
    /// Evenly spaced over the circle, the first from behind (α = 0).
    pub directions: usize,
    /// Ball speeds, m/s, ascending.
    pub speeds: Vec<f32>,
    pub trials: u32,
    pub seed: u64,
    pub settle_s: f32,
    pub hold_s: f32,
    /// Worker threads (`None`: one per core). Results do not depend on it.
    pub workers: Option<usize>,
    pub progress: bool,
}

impl CapabilityOptions {
    pub fn check(&self) -> anyhow::Result<()> {
        if self.directions == 0 || self.directions > MAX_DIRECTIONS {
            bail!("--directions is {}, it must be 1 to {MAX_DIRECTIONS}", self.directions);
        }
        if self.trials == 0 {
            bail!("--trials must be at least 1");
        }
        if self.speeds.is_empty() {
            bail!("--speeds is empty: give at least one ball speed");
        }
        if let Some(v) = self.speeds.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
            bail!("--speeds: {v} is not a positive speed");
        }
        if self.speeds.windows(2).any(|w| w[0] >= w[1]) {
            bail!("--speeds must be strictly ascending: {:?}", self.speeds);
        }
        for (name, s) in [("--settle", self.settle_s), ("--hold", self.hold_s)] {
            if !(s.is_finite() && (0.0..=60.0).contains(&s)) {
                bail!("{name} is {s} s, it must be 0 to 60 s");
            }
        }
        Ok(())
    }

    /// α of direction `d`, degrees in (−180, 180].
    pub fn alpha_deg(&self, d: usize) -> f64 {
        let a = 360.0 * d as f64 / self.directions as f64;
        if a > 180.0 { a - 360.0 } else { a }
    }
}

/// One (direction, speed) cell: every trial counted.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    pub speed: f64,
    /// Trials whose push landed (the denominator).
    pub trials: u32,
    pub recovered: u32,
    /// Fell before the push came (left out of the denominator).
    pub fell_before: u32,
    /// The ball missed (left out too).
    pub missed: u32,
    /// Mean impulse the landed pushes delivered, N·s.
    pub impulse: f64,
}

impl Cell {
    pub fn rate(&self) -> f64 {
        if self.trials == 0 { f64::NAN } else { f64::from(self.recovered) / f64::from(self.trials) }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Direction {
    /// α, degrees: 0 from behind (pushing forward), +90 from the right (pushing left).
    pub alpha_deg: f64,
    /// Every speed run, ascending.
    pub cells: Vec<Cell>,
    /// The first grid speed left unrun (two in a row recovered nothing), if any.
    pub stopped_at: Option<f64>,
    /// 50 %-recovery ball speed, m/s.
    pub half_speed: Half,
    /// 50 %-recovery impulse, N·s (the speed figure through the cells' measured impulses).
    pub half_impulse: Half,
}

/// What `pushback eval capability` writes per policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CapabilityMap {
    pub policy: String,
    /// The robot the trials ran on; left out for `simspark`, the only one before profiles.
    #[serde(default, skip_serializing_if = "Profile::is_simspark")]
    pub profile: Profile,
    pub seed: u64,
    pub trials: u32,
    pub settle_s: f64,
    pub hold_s: f64,
    pub speeds: Vec<f64>,
    pub directions: Vec<Direction>,
}

impl CapabilityMap {
    /// Mean 50 %-recovery impulse over the directions, N·s, and whether any term is a bound
    /// (then the mean is one too, in that direction).
    pub fn mean_half_impulse(&self) -> Option<(f64, bool)> {
        let (mut sum, mut bound) = (0.0, false);
        for d in &self.directions {
            sum += d.half_impulse.point()?;
            bound |= d.half_impulse.value.is_none();
        }
        (!self.directions.is_empty()).then(|| (sum / self.directions.len() as f64, bound))
    }
}

/// How one trial ended.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Trial {
    Recovered(f32),
    Fell(f32),
    FellBefore,
    Missed,
}

/// Runs one trial on `env` (configured for one push) from `seed`.
fn trial(env: &mut dyn Env, seed: Seed, before: u32, hold: u32, act: &mut dyn FnMut(&[f32], &mut [f32])) -> Trial {
    let (mut obs, mut action) = (vec![0.0f32; env.spec().obs_dim()], vec![0.0f32; env.spec().act_dim()]);
    env.reset(seed);
    let mut step = |env: &mut dyn Env| {
        env.observe(&mut obs);
        act(&obs, &mut action);
        env.step(&action).end.is_some()
    };
    let mut waited = 0;
    while env.hits() == 0 {
        if step(env) {
            return if env.hits() == 0 { Trial::FellBefore } else { Trial::Fell(env.push_impulse_total()) };
        }
        waited += 1;
        if waited > before {
            return Trial::Missed;
        }
    }
    let impulse = env.push_impulse_total();
    for _ in 0..hold {
        if step(env) {
            return Trial::Fell(impulse);
        }
    }
    Trial::Recovered(impulse)
}

/// The env of one cell: the policy's walking task, one push from `alpha_deg` at `speed`.
fn cell_env(task: Task, base: &EnvConfig, alpha_deg: f64, speed: f32, settle_steps: u32) -> anyhow::Result<EnvConfig> {
    let mut env = base.clone();
    let h = env
        .humanoid_mut(task)
        .filter(|h| h.walk)
        .ok_or_else(|| anyhow::anyhow!("the capability map pushes a walking robot; task {task} does not walk"))?;
    h.push.enabled = true;
    h.push.direction = PushDirection::Angle(alpha_deg as f32);
    h.push.speed = speed;
    h.push.count = 1;
    h.push.wait_steps = settle_steps;
    h.time_limit_steps = u32::MAX;
    Ok(env)
}

/// The capability map of one policy; deterministic for a seed whatever the worker count.
pub fn capability(o: &CapabilityOptions) -> anyhow::Result<CapabilityMap> {
    o.check()?;
    let (cfg, snapshot) = super::load_policy(&o.policy)?;
    let task = cfg.task;
    let dt = cfg.env.nao.control_dt;
    let settle = (o.settle_s / dt).round() as u32;
    let hold = (o.hold_s / dt).round() as u32;
    let h = cfg.env.humanoid(task).filter(|h| h.walk).ok_or_else(|| anyhow::anyhow!("task {task} does not walk"))?;
    // The ball is launched after settle + jitter steps and must land within its approach
    // limit; beyond that the trial is a miss.
    let slowest = o.speeds[0];
    let before = settle + h.push.wait_jitter_steps + (3.0 * h.push.distance / (slowest * dt)).ceil() as u32 + 20;
    if let Some(p) = &snapshot {
        let probe = make_env(task, &cell_env(task, &cfg.env, 0.0, slowest, settle)?);
        p.check_dims(probe.spec().obs_dim(), probe.spec().act_dim(), task)?;
    }
    let workers = super::worker_count(o.workers);
    let total = o.directions as u64 * o.speeds.len() as u64 * u64::from(o.trials);
    let bar = super::progress_bar(o.progress, total, "trials (at most)");
    let plan = Plan { o, task, env: &cfg.env, settle, before, hold };
    let results: Vec<Mutex<Option<anyhow::Result<Direction>>>> = (0..o.directions).map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    std::thread::scope(|scope| {
        for _ in 0..workers.min(o.directions) {
            scope.spawn(|| {
                let mut act = super::actor(snapshot.as_ref());
                loop {
                    let d = next.fetch_add(1, Ordering::Relaxed);
                    if d >= o.directions {
                        break;
                    }
                    let result = plan.direction(d, &mut act, &bar);
                    *results[d].lock().expect("no worker panics holding a slot") = Some(result);
                }
            });
        }
    });
    bar.finish_and_clear();
    let directions = results
        .into_iter()
        .map(|r| r.into_inner().expect("workers are done").expect("every direction ran"))
        .collect::<anyhow::Result<Vec<_>>>()?;
    Ok(CapabilityMap {
        policy: o.policy.name(),
        profile: cfg.env.nao.profile,
        seed: o.seed,
        trials: o.trials,
        settle_s: f64::from(o.settle_s),
        hold_s: f64::from(o.hold_s),
        speeds: o.speeds.iter().map(|&v| f64::from(v)).collect(),
        directions,
    })
}

/// What every direction's trials share.
struct Plan<'a> {
    o: &'a CapabilityOptions,
    task: Task,
    env: &'a EnvConfig,
    /// Control steps walked before the push (plus the jitter), …
    settle: u32,
    /// … the most before the ball must have landed, and held after it.
    before: u32,
    hold: u32,
}

impl Plan<'_> {
    /// Direction `d`'s speeds in order, until two in a row recover nothing.
    fn direction(
        &self,
        d: usize,
        act: &mut dyn FnMut(&[f32], &mut [f32]),
        bar: &ProgressBar,
    ) -> anyhow::Result<Direction> {
        let o = self.o;
        let alpha = o.alpha_deg(d);
        let mut cells: Vec<Cell> = Vec::new();
        let mut stopped_at = None;
        for (i, &v) in o.speeds.iter().enumerate() {
            let zeros = cells.iter().rev().take_while(|c| c.trials > 0 && c.recovered == 0).count();
            if zeros >= STOP_AFTER_ZERO {
                stopped_at = Some(f64::from(v));
                bar.inc(u64::from(o.trials) * (o.speeds.len() - i) as u64);
                break;
            }
            let mut env = make_env(self.task, &cell_env(self.task, self.env, alpha, v, self.settle)?);
            let mut cell = Cell { speed: f64::from(v), ..Cell::default() };
            let mut impulse = 0.0f64;
            for t in 0..o.trials {
                // The same seed at every speed and for every policy (common random numbers).
                let seed = Seed(o.seed).derive(d as u64 + 1).derive(u64::from(t));
                match trial(env.as_mut(), seed, self.before, self.hold, act) {
                    Trial::Recovered(j) => {
                        cell.trials += 1;
                        cell.recovered += 1;
                        impulse += f64::from(j);
                    }
                    Trial::Fell(j) => {
                        cell.trials += 1;
                        impulse += f64::from(j);
                    }
                    Trial::FellBefore => cell.fell_before += 1,
                    Trial::Missed => cell.missed += 1,
                }
                bar.inc(1);
            }
            cell.impulse = if cell.trials > 0 { impulse / f64::from(cell.trials) } else { 0.0 };
            cells.push(cell);
        }
        Ok(direction(alpha, cells, stopped_at))
    }
}

/// A direction's figures from its cells.
fn direction(alpha_deg: f64, cells: Vec<Cell>, stopped_at: Option<f64>) -> Direction {
    let xs: Vec<f64> = cells.iter().map(|c| c.speed).collect();
    let counts: Vec<(u32, u32)> = cells.iter().map(|c| (c.recovered, c.trials)).collect();
    let half_speed = Half::from_cells(&xs, &counts);
    // Speed to impulse, piecewise linear through the cells that measured one.
    let measured: Vec<(f64, f64)> = cells.iter().filter(|c| c.trials > 0).map(|c| (c.speed, c.impulse)).collect();
    let to_impulse = |v: f64| interpolate(&measured, v);
    let half_impulse = half_speed.map(to_impulse);
    Direction { alpha_deg, cells, stopped_at, half_speed, half_impulse }
}

/// Piecewise-linear interpolation through `pts` (ascending x), held constant past the ends.
fn interpolate(pts: &[(f64, f64)], x: f64) -> f64 {
    match pts.iter().position(|p| p.0 >= x) {
        None => pts.last().map_or(f64::NAN, |p| p.1),
        Some(0) => pts[0].1,
        Some(i) => {
            let ((x0, y0), (x1, y1)) = (pts[i - 1], pts[i]);
            y0 + (y1 - y0) * (x - x0) / (x1 - x0)
        }
    }
}

#[cfg(test)]
mod tests;
