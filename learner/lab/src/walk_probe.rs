//! Measurements of the walking engine on the simulated robot (`walk` task, zero residuals): how
//! far and how straight a command walks, a per-step trace, and how the feet slip. The walking
//! acceptance tests assert on them; `pushback diagnose walk` prints them.

use pushback_common::config::{EnvConfig, WalkCommand};
use pushback_common::env::humanoid::Humanoid;
use pushback_common::env::{Env, EpisodeEnd};
use pushback_common::ids::Seed;
use pushback_common::robot::{L_FOOT, R_FOOT, TORSO};
use pushback_common::walk::{PerFoot, Side};
use rapier3d::prelude::Vector;

/// What a walk did: steps survived, displacement along and across the initial heading (m), the
/// accumulated heading change (rad), max tilt (deg).
#[derive(Clone, Copy, Debug)]
pub struct Walked {
    pub steps: usize,
    pub fell: bool,
    pub forward: f32,
    pub lateral: f32,
    pub turned: f32,
    pub max_tilt: f32,
}

/// Walks `cmd` for at most `steps` control steps from episode `seed`.
pub fn walk(cfg: &EnvConfig, cmd: WalkCommand, steps: usize, seed: u64) -> (Humanoid, Walked) {
    let mut e = Humanoid::walk(cfg);
    e.reset(Seed(seed));
    e.set_command(cmd);
    let start = torso(&e);
    let h0 = e.heading();
    let (mut max_tilt, mut turned, mut h_prev) = (0.0f32, 0.0f32, h0);
    let (mut done, mut fell) = (steps, false);
    for t in 0..steps {
        let out = e.step(&[0.0; 4]);
        let h = e.heading();
        turned += (h_prev.x * h.y - h_prev.y * h.x).atan2(h_prev.dot(h));
        h_prev = h;
        max_tilt = max_tilt.max(e.tilt().to_degrees());
        if matches!(out.end, Some(EpisodeEnd::Terminated | EpisodeEnd::NonFinite)) {
            done = t + 1;
            fell = true;
            break;
        }
    }
    let d = torso(&e) - start;
    let left = Vector::Z.cross(h0);
    (e, Walked { steps: done, fell, forward: d.dot(h0), lateral: d.dot(left), turned, max_tilt })
}

fn torso(e: &Humanoid) -> Vector {
    e.robot.world.bodies[e.robot.bodies[TORSO]].translation()
}

/// One control step of a walk, as the robot and the engine saw it.
#[derive(Clone, Copy, Debug)]
pub struct TraceRow {
    pub step: usize,
    /// Torso origin, m.
    pub torso: [f32; 3],
    /// Heading change since the start, rad.
    pub yaw: f32,
    /// IMU attitude, rad.
    pub roll: f32,
    pub pitch: f32,
    /// The engine's planned CoM (odometry frame), m.
    pub engine_com: [f64; 2],
    /// Vertical foot forces (left, right), N.
    pub force_z: PerFoot<f32>,
    pub ended: bool,
}

/// Every step of walking `cmd` for at most `steps` steps (until a fall).
pub fn trace(cfg: &EnvConfig, cmd: WalkCommand, steps: usize, seed: u64) -> Vec<TraceRow> {
    let mut e = Humanoid::walk(cfg);
    e.reset(Seed(seed));
    e.set_command(cmd);
    let h0 = e.heading();
    let mut o = vec![0.0; e.spec().obs_dim()];
    let mut rows = Vec::with_capacity(steps);
    for step in 0..steps {
        let out = e.step(&[0.0; 4]);
        e.observe(&mut o);
        let h = e.heading();
        let p = torso(&e);
        let imu = e.imu();
        let engine_com = e.engine().expect("the walk task walks").com();
        let ended = out.end.is_some();
        rows.push(TraceRow {
            step,
            torso: [p.x, p.y, p.z],
            yaw: (h0.x * h.y - h0.y * h.x).atan2(h0.dot(h)),
            roll: imu.roll,
            pitch: imu.pitch,
            engine_com,
            force_z: PerFoot::new(o[11], o[17]),
            ended,
        });
        if ended {
            break;
        }
    }
    rows
}

/// How the feet moved over a walk (left, right).
#[derive(Clone, Copy, Debug, Default)]
pub struct Slip {
    /// Horizontal distance a foot travelled while loaded (> 30 N), m: slipping.
    pub loaded_travel: PerFoot<f32>,
    /// Forward travel while touching (> 5 N) and while in the air, m.
    pub touching_x: PerFoot<f32>,
    pub airborne_x: PerFoot<f32>,
    /// Mean distance between where a foot landed and where the engine planned it, m.
    pub landing_error: f32,
    pub landings: usize,
}

/// Foot slip and landing accuracy over at most `steps` steps of walking `cmd`.
pub fn slip(cfg: &EnvConfig, cmd: WalkCommand, steps: usize, seed: u64) -> Slip {
    let mut e = Humanoid::walk(cfg);
    e.reset(Seed(seed));
    e.set_command(cmd);
    let mut o = vec![0.0; e.spec().obs_dim()];
    let mut s = Slip::default();
    let (mut last, mut prev) = ([None::<Vector>; 2], [None::<Vector>; 2]);
    let mut land_err = 0.0f32;
    let mut was_loaded = [true, true];
    for _ in 0..steps {
        let out = e.step(&[0.0; 4]);
        e.observe(&mut o);
        for (i, (side, f, fz)) in [(Side::Left, L_FOOT, o[11]), (Side::Right, R_FOOT, o[17])].into_iter().enumerate() {
            let c = e.robot.sole_points(f);
            let p = (c[0] + c[1] + c[2] + c[3]) * 0.25;
            let loaded = fz > 30.0;
            if let Some(q) = last[i] {
                let dx = p.x - q.x;
                if fz > 5.0 { s.touching_x[side] += dx } else { s.airborne_x[side] += dx }
            }
            last[i] = Some(p);
            if loaded {
                if let Some(q) = prev[i] {
                    let d: Vector = p - q;
                    s.loaded_travel[side] += (d.x * d.x + d.y * d.y).sqrt();
                }
                prev[i] = Some(p);
                if !was_loaded[i] {
                    let planned = e.engine().expect("the walk task walks").feet()[side];
                    land_err += ((p.x - planned.x as f32).powi(2) + (p.y - planned.y as f32).powi(2)).sqrt();
                    s.landings += 1;
                }
            } else {
                prev[i] = None;
            }
            was_loaded[i] = loaded;
        }
        if out.end.is_some() {
            break;
        }
    }
    s.landing_error = land_err / s.landings.max(1) as f32;
    s
}
