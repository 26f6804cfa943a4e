//! Acceptance tests of the walking engine on the simulated robot (`walk` task, no residuals).

use crate::walk_probe::walk;
use pushback_common::config::{EnvConfig, WalkCommand};
use pushback_common::env::Env;
use pushback_common::env::humanoid::Humanoid;
use pushback_common::ids::Seed;
use pushback_common::robot::Profile;
use pushback_common::robot::{self, TORSO};
use pushback_common::walk::PerFoot;

/// Both robot profiles: the paper's (`simspark`) and the real NAO's (`nao-v5`, issue #25).
fn profiles() -> [(EnvConfig, Profile); 2] {
    [Profile::Simspark, Profile::NaoV5].map(|p| {
        let mut cfg = EnvConfig::default();
        cfg.nao.profile = p;
        (cfg, p)
    })
}

/// The default command (0.25 m/s straight ahead) for 15,000 steps (5 minutes). The real NAO's
/// weaker motors walk slower: 80 % of the command at seed 1 (`simspark` 96 %), so its bar is 75 %.
#[test]
fn walks_straight_for_five_minutes() {
    for (cfg, profile) in profiles() {
        let cmd = cfg.walk.command;
        assert!(cmd.vx >= 0.25 && cmd.vy == 0.0 && cmd.omega == 0.0, "default command {cmd:?}");
        let (_, w) = walk(&cfg, cmd, 15_000, 1);
        assert!(!w.fell, "{profile:?}: fell after {} steps: {w:?}", w.steps);
        let commanded = cmd.vx * 15_000.0 * 0.02;
        let bar = if profile == Profile::Simspark { 0.8 } else { 0.75 };
        assert!(w.forward >= bar * commanded, "{profile:?}: walked {} m of {commanded} m", w.forward);
        assert!(
            w.lateral.abs() <= 0.1 * w.forward,
            "{profile:?}: drifted {} m sideways over {} m",
            w.lateral,
            w.forward
        );
    }
}

/// Past where the walking engine used to fall with no push at all (DYNAMICS_VERSION 2:
/// `simspark` after 45,000-48,000 steps and ~205 m, `nao-v5` after ~15,600 steps and 62 m), when
/// its preview controller's CoM lagged the ZMP by 1.5e-4 of its distance from the odometry's
/// origin (docs/experiments/long-walk).
#[test]
fn walks_straight_past_where_the_preview_lag_threw_it() {
    for ((cfg, profile), steps) in profiles().into_iter().zip([50_000, 32_000]) {
        let (_, w) = walk(&cfg, cfg.walk.command, steps, 1);
        assert!(!w.fell, "{profile:?}: fell after {} steps, {} m: {w:?}", w.steps, w.forward);
    }
}

#[test]
fn walks_backward_sideways_and_turns_in_place() {
    for (cfg, profile) in profiles() {
        walks_every_way(&cfg, profile);
    }
}

fn walks_every_way(cfg: &EnvConfig, profile: Profile) {
    let moves = [
        (WalkCommand { vx: -0.15, vy: 0.0, omega: 0.0 }, "backward"),
        (WalkCommand { vx: 0.0, vy: 0.08, omega: 0.0 }, "left"),
        (WalkCommand { vx: 0.0, vy: -0.08, omega: 0.0 }, "right"),
        (WalkCommand { vx: 0.0, vy: 0.0, omega: 0.5 }, "turning left"),
        (WalkCommand { vx: 0.0, vy: 0.0, omega: -0.5 }, "turning right"),
    ];
    for (cmd, what) in moves {
        let (_, w) = walk(cfg, cmd, 3000, 2);
        let name = format!("{profile:?} {what}");
        assert!(!w.fell, "{name}: fell after {} steps: {w:?}", w.steps);
        // It goes the commanded way (the distances are far below command: see docs/walking.md).
        match what {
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
    for (cfg, profile) in profiles() {
        starts_and_stops(&cfg, profile);
    }
}

fn starts_and_stops(cfg: &EnvConfig, profile: Profile) {
    let (mut e, w) = walk(cfg, cfg.walk.command, 500, 3);
    assert!(!w.fell && w.forward > 1.0, "{profile:?}: {w:?}");
    e.set_command(WalkCommand::default());
    let torso = |e: &Humanoid| e.robot.world.bodies[e.robot.bodies[TORSO]].translation();
    let mut settled = torso(&e);
    for t in 0..400 {
        assert_eq!(e.step(&[0.0; 4]).end, None, "{profile:?}: fell {t} steps after the stop command");
        if t == 299 {
            settled = torso(&e);
        }
    }
    let eng = e.engine().unwrap();
    assert!(eng.standing(), "{profile:?}: the engine should have stopped stepping");
    let PerFoot { left: l, right: r } = eng.feet();
    let apart = ((l.x - r.x).powi(2) + (l.y - r.y).powi(2)).sqrt();
    assert!((apart - cfg.walk.engine.foot_separation as f64).abs() < 1e-6, "planned feet {l:?} {r:?}");
    let moved = (torso(&e) - settled).length();
    assert!(moved < 0.01, "{profile:?}: the torso still moved {moved} m in the last 2 s");
    assert!(e.tilt().to_degrees() < 5.0, "{profile:?}: tilt {}°", e.tilt().to_degrees());
    let ready = robot::walk_ready_pose();
    let angles = e.robot.joint_angles();
    // The motors hold the engine's standing posture; on `simspark` that is the walk-ready pose.
    // `nao-v5` puts its heavier head and legs' CoM at the same height with the knees at 0.90
    // rad (the walk-ready pose's 0.73 is `simspark`'s).
    let posture = *e.robot.targets();
    for name in ["hip_pitch", "knee_pitch", "ankle_pitch", "hip_roll", "ankle_roll"] {
        for side in ["l", "r"] {
            let k = robot::joint_index(&format!("{side}_{name}"));
            assert!(
                (angles[k] - posture[k]).abs() < 0.05,
                "{profile:?}: {side}_{name} at {} rad, target {}",
                angles[k],
                posture[k]
            );
            if profile != Profile::Simspark {
                continue;
            }
            assert!(
                (angles[k] - ready[k]).abs() < 0.15,
                "{profile:?}: {side}_{name} at {} rad, walk-ready {}",
                angles[k],
                ready[k]
            );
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
                nominal[k]
                    + pushback_common::env::actions::map_unit(
                        a[i],
                        if i % 2 == 0 { r.ankle_pitch } else { r.ankle_roll },
                    )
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
        let mut h = pushback_common::spec::Fnv1a::default();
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
