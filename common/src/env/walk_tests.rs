//! Acceptance tests of the walking engine on the simulated robot (`walk` task, no residuals).

use super::humanoid::Humanoid;
use super::{Env, EpisodeEnd};
use crate::config::{EnvConfig, WalkCommand};
use crate::ids::Seed;
use crate::robot::{self, TORSO};

/// What a walk did: steps survived, displacement along and across the initial heading (m), the
/// final heading change (rad), max tilt (deg).
#[derive(Debug)]
struct Walked {
    steps: usize,
    fell: bool,
    forward: f32,
    lateral: f32,
    turned: f32,
    max_tilt: f32,
}

fn walk(cfg: &EnvConfig, cmd: WalkCommand, steps: usize, seed: u64) -> (Humanoid, Walked) {
    let mut e = Humanoid::walk(cfg);
    e.reset(Seed(seed));
    e.set_command(cmd);
    let start = e.robot.world.bodies[e.robot.bodies[TORSO]].translation();
    let h0 = e.heading();
    let mut max_tilt = 0.0f32;
    let mut done = steps;
    let mut fell = false;
    let mut turned = 0.0f32;
    let mut h_prev = h0;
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
    let end = e.robot.world.bodies[e.robot.bodies[TORSO]].translation();
    let d = end - start;
    let left = rapier3d::prelude::Vector::Z.cross(h0);
    (e, Walked { steps: done, fell, forward: d.dot(h0), lateral: d.dot(left), turned, max_tilt })
}

fn long_walks() -> EnvConfig {
    let mut cfg: EnvConfig = std::env::var("WALK_TOML").map(|t| toml::from_str(&t).unwrap()).unwrap_or_default();
    cfg.walk.time_limit_steps = 1_000_000;
    cfg
}

/// The default command (0.25 m/s straight ahead) for 15,000 steps (5 minutes).
#[test]
fn walks_straight_for_five_minutes() {
    let cfg = EnvConfig::default();
    let cmd = cfg.walk.command;
    assert!(cmd.vx >= 0.25 && cmd.vy == 0.0 && cmd.omega == 0.0, "default command {cmd:?}");
    let (_, w) = walk(&cfg, cmd, 15_000, 1);
    assert!(!w.fell, "fell after {} steps: {w:?}", w.steps);
    let commanded = cmd.vx * 15_000.0 * 0.02;
    assert!(w.forward >= 0.8 * commanded, "walked {} m of {commanded} m", w.forward);
    assert!(w.lateral.abs() <= 0.1 * w.forward, "drifted {} m sideways over {} m", w.lateral, w.forward);
}

#[test]
fn walks_backward_sideways_and_turns_in_place() {
    let cfg = EnvConfig::default();
    let moves = [
        (WalkCommand { vx: -0.15, vy: 0.0, omega: 0.0 }, "backward"),
        (WalkCommand { vx: 0.0, vy: 0.08, omega: 0.0 }, "left"),
        (WalkCommand { vx: 0.0, vy: -0.08, omega: 0.0 }, "right"),
        (WalkCommand { vx: 0.0, vy: 0.0, omega: 0.5 }, "turning left"),
        (WalkCommand { vx: 0.0, vy: 0.0, omega: -0.5 }, "turning right"),
    ];
    for (cmd, name) in moves {
        let (_, w) = walk(&cfg, cmd, 3000, 2);
        assert!(!w.fell, "{name}: fell after {} steps: {w:?}", w.steps);
        // It goes the commanded way (the distances are far below command: see docs/walking.md).
        match name {
            "backward" => assert!(w.forward < -1.0, "{name}: {w:?}"),
            "left" => assert!(w.lateral > 2.0, "{name}: {w:?}"),
            "right" => assert!(w.lateral < -2.0, "{name}: {w:?}"),
            _ => {
                let want = cmd.omega * 60.0;
                assert!((w.turned - want).abs() < 0.1 * want.abs(), "{name}: turned {} rad of {want}", w.turned);
                assert!(w.forward.hypot(w.lateral) < 1.0, "{name}: travelled {w:?}");
            }
        }
    }
}

/// From the walk-ready pose: walk 10 s, stop, and stand with the feet side by side in the
/// engine's posture (the walk-ready pose's knee bend).
#[test]
fn starts_from_and_stops_to_the_walk_ready_pose() {
    let cfg = EnvConfig::default();
    let (mut e, w) = walk(&cfg, cfg.walk.command, 500, 3);
    assert!(!w.fell && w.forward > 1.0, "{w:?}");
    e.set_command(WalkCommand::default());
    let torso = |e: &Humanoid| e.robot.world.bodies[e.robot.bodies[TORSO]].translation();
    let mut settled = torso(&e);
    for t in 0..400 {
        assert_eq!(e.step(&[0.0; 4]).end, None, "fell {t} steps after the stop command");
        if t == 299 {
            settled = torso(&e);
        }
    }
    let eng = e.engine().unwrap();
    assert!(eng.standing(), "the engine should have stopped stepping");
    let [l, r] = eng.feet();
    let apart = ((l.x - r.x).powi(2) + (l.y - r.y).powi(2)).sqrt();
    assert!((apart - cfg.walk.engine.foot_separation as f64).abs() < 1e-6, "planned feet {l:?} {r:?}");
    let moved = (torso(&e) - settled).length();
    assert!(moved < 0.01, "the torso still moved {moved} m in the last 2 s");
    assert!(e.tilt().to_degrees() < 5.0, "tilt {}°", e.tilt().to_degrees());
    let ready = robot::walk_ready_pose();
    let angles = e.robot.joint_angles();
    for name in ["hip_pitch", "knee_pitch", "ankle_pitch", "hip_roll", "ankle_roll"] {
        for side in ["l", "r"] {
            let k = robot::joint_index(&format!("{side}_{name}"));
            assert!((angles[k] - ready[k]).abs() < 0.15, "{side}_{name} at {} rad, walk-ready {}", angles[k], ready[k]);
        }
    }
}

/// The env applies nominal + residual: the motors' goal is the engine's target plus the action
/// mapped by eq. 3 on the four ankle joints, and nothing else.
#[test]
fn residual_actions_add_to_the_engines_targets() {
    let cfg = EnvConfig::default();
    let mut e = Humanoid::walk(&cfg);
    e.reset(Seed(4));
    for _ in 0..60 {
        e.step(&[0.0; 4]);
    }
    let a = [0.4, -0.2, 0.1, 0.3];
    e.step(&a);
    let nominal = *e.engine().unwrap().targets();
    let goal = e.last_goal();
    let ankles = ["l_ankle_pitch", "l_ankle_roll", "r_ankle_pitch", "r_ankle_roll"].map(robot::joint_index);
    for k in 0..22 {
        let want = match ankles.iter().position(|&j| j == k) {
            Some(i) => {
                let r = &cfg.walk.action.ranges;
                nominal[k] + crate::env::actions::map_unit(a[i], if i % 2 == 0 { r.ankle_pitch } else { r.ankle_roll })
            }
            None => nominal[k],
        };
        assert!((goal[k] - want).abs() < 1e-6, "{}: goal {} want {want}", robot::JOINTS[k].name, goal[k]);
    }
}

#[test]
fn walking_is_bit_for_bit_deterministic() {
    let trace = |seed: u64| {
        let mut e = Humanoid::walk(&EnvConfig::default());
        e.reset(Seed(seed));
        let mut o = vec![0.0; 39];
        let mut h = crate::spec::Fnv1a::default();
        for _ in 0..300 {
            e.step(&[0.0; 4]);
            e.observe(&mut o);
            for v in &o {
                h.write(&v.to_bits().to_le_bytes());
            }
        }
        h.0
    };
    assert_eq!(trace(5), trace(5));
    assert_ne!(trace(5), trace(6));
}

/// Commands for the diagnostics: `CMDS="vx,vy,omega;..."` or `default`.
fn cmds_from_env(default: &str) -> Vec<WalkCommand> {
    std::env::var("CMDS")
        .unwrap_or(default.into())
        .split(';')
        .map(|c| {
            let v: Vec<f32> = c.split(',').map(|x| x.trim().parse().expect("CMDS: vx,vy,omega;...")).collect();
            WalkCommand { vx: v[0], vy: v[1], omega: v[2] }
        })
        .collect()
}

#[test]
#[ignore = "diagnostic: WALK_TOML, CMDS, N, SEED"]
fn probe() {
    let cfg = long_walks();
    let n: usize = std::env::var("N").ok().and_then(|v| v.parse().ok()).unwrap_or(1500);
    let cmds = cmds_from_env("0.1,0,0;0.2,0,0;0.25,0,0;0.3,0,0;-0.15,0,0;0,0.08,0;0,0,0.5");
    for cmd in cmds {
        let seed: u64 = std::env::var("SEED").ok().and_then(|v| v.parse().ok()).unwrap_or(1);
        let (_, w) = walk(&cfg, cmd, n, seed);
        println!(
            "vx {:5.2} vy {:5.2} w {:4.1}: steps {:5} fell {:5} fwd {:6.2} lat {:6.2} turn {:6.2} tilt {:4.1}",
            cmd.vx, cmd.vy, cmd.omega, w.steps, w.fell, w.forward, w.lateral, w.turned, w.max_tilt
        );
    }
    let _ = robot::TORSO;
}

#[test]
#[ignore = "diagnostic: VX"]
fn trace() {
    let cfg = long_walks();
    let vx: f32 = std::env::var("VX").ok().and_then(|v| v.parse().ok()).unwrap_or(0.1);
    let mut e = Humanoid::walk(&cfg);
    e.reset(Seed(1));
    e.set_command(WalkCommand { vx, vy: 0.0, omega: 0.0 });
    let h0 = e.heading();
    for t in 0..600 {
        let out = e.step(&[0.0; 4]);
        let mut o = vec![0.0; 39];
        e.observe(&mut o);
        let h = e.heading();
        let yaw = (h0.x * h.y - h0.y * h.x).atan2(h0.dot(h));
        let p = e.robot.world.bodies[e.robot.bodies[TORSO]].translation();
        let eng = e.engine().unwrap();
        let imu = e.imu();
        if t % 2 == 0 || out.end.is_some() {
            println!(
                "{t:4} x {:.3} y {:.3} z {:.3} yaw {:6.3} roll {:6.3} pitch {:6.3} | eng com {:.3} {:.3} | Fz l {:5.1} r {:5.1}",
                p.x,
                p.y,
                p.z,
                yaw,
                imu.roll,
                imu.pitch,
                eng.com()[0],
                eng.com()[1],
                o[11],
                o[17]
            );
        }
        if out.end.is_some() {
            break;
        }
    }
    let _ = robot::TORSO;
}

#[test]
#[ignore = "diagnostic: CMDS"]
fn slip() {
    let cfg = long_walks();
    let cmds = cmds_from_env("0.25,0,0;-0.15,0,0;0,0.08,0");
    for cmd in cmds {
        let mut e = Humanoid::walk(&cfg);
        e.reset(Seed(1));
        e.set_command(cmd);
        let mut o = vec![0.0; 39];
        let mut slip = [0.0f32; 2];
        let mut slide_x = [0.0f32; 2];
        let mut swing_x = [0.0f32; 2];
        let mut last = [None::<rapier3d::prelude::Vector>, None];
        let mut prev = [None, None];
        let mut land_err = 0.0f32;
        let mut landings = 0;
        let mut was_loaded = [true, true];
        for _ in 0..1500 {
            let out = e.step(&[0.0; 4]);
            e.observe(&mut o);
            for (i, (f, fz)) in [(robot::L_FOOT, o[11]), (robot::R_FOOT, o[17])].into_iter().enumerate() {
                let c = e.robot.sole_points(f);
                let p = (c[0] + c[1] + c[2] + c[3]) * 0.25;
                let loaded = fz > 30.0;
                if let Some(q) = last[i] {
                    let dx = p.x - q.x;
                    if fz > 5.0 { slide_x[i] += dx } else { swing_x[i] += dx }
                }
                last[i] = Some(p);
                if loaded {
                    if let Some(q) = prev[i] {
                        let d: rapier3d::prelude::Vector = p - q;
                        slip[i] += (d.x * d.x + d.y * d.y).sqrt();
                    }
                    prev[i] = Some(p);
                    if !was_loaded[i] {
                        let planned = e.engine().unwrap().feet()[i];
                        land_err += ((p.x - planned.x as f32).powi(2) + (p.y - planned.y as f32).powi(2)).sqrt();
                        landings += 1;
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
        println!(
            "{cmd:?}: slip while loaded l {:.3} r {:.3} m; x while touching {:?} in the air {:?}; mean landing error vs plan {:.3} m over {landings}",
            slip[0],
            slip[1],
            slide_x,
            swing_x,
            land_err / landings.max(1) as f32
        );
    }
}
