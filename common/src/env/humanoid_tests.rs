//! Acceptance tests of the humanoid model and tasks: standing, sensors, pushes, determinism.

use super::*;
use crate::robot::{BODIES, JOINTS, L_FOOT, R_FOOT, SOLE_CENTRE_X, SOLE_HALF, TORSO, joint_index};

fn env() -> Humanoid {
    Humanoid::stand(&EnvConfig::default())
}

fn foot_xy(e: &Humanoid, foot: usize) -> (f32, f32) {
    let t = e.robot.world.bodies[e.robot.bodies[foot]].translation();
    (t.x, t.y)
}

#[test]
fn stands_for_a_minute_without_falling_tilting_or_sliding() {
    let mut e = env();
    e.reset(Seed(1));
    let feet0 = [foot_xy(&e, L_FOOT), foot_xy(&e, R_FOOT)];
    let mut max_tilt = 0.0f32;
    for t in 0..3000 {
        let out = e.step(&[0.0; 4]);
        max_tilt = max_tilt.max(e.tilt());
        if t < 2999 {
            assert_eq!(out.end, None, "ended at step {t}");
        } else {
            assert_eq!(out.end, Some(EpisodeEnd::Truncated), "the time limit truncates at 3000");
        }
    }
    assert!(max_tilt.to_degrees() < 5.0, "max tilt {}°", max_tilt.to_degrees());
    for (f, (x0, y0)) in [L_FOOT, R_FOOT].into_iter().zip(feet0) {
        let (x, y) = foot_xy(&e, f);
        let slide = ((x - x0).powi(2) + (y - y0).powi(2)).sqrt();
        assert!(slide < 0.01, "foot {} slid {slide} m", BODIES[f].name);
    }
}

/// Forward kinematics of the model tables alone (no rapier), from the torso's actual pose
/// and the joint angles: the oracle for the CoM height.
fn kinematic_com(model: &robot::Model, torso: &Pose, angles: &JointVec) -> Vector {
    let mut pose = [*torso; robot::N_BODIES];
    for (k, j) in model.joints.iter().enumerate() {
        let axis = Vector::new(j.axis[0], j.axis[1], j.axis[2]);
        let parent = pose[j.parent];
        let anchor = Vector::new(j.anchor[0], j.anchor[1], j.anchor[2]);
        let rot = parent.rotation * Rotation::from_axis_angle(axis, angles[k]);
        pose[j.child] = Pose::from_parts(parent * anchor, rot);
    }
    let mut acc = Vector::ZERO;
    let mut m = 0.0;
    for (b, p) in model.bodies.iter().zip(&pose) {
        acc += (*p * Vector::new(b.com[0], b.com[1], b.com[2])) * b.mass;
        m += b.mass;
    }
    acc / m
}

#[test]
fn sensors_read_true_values_while_standing_still() {
    let mut e = env();
    e.reset(Seed(2));
    for _ in 0..200 {
        e.step(&[0.0; 4]);
    }
    let mut o = vec![0.0; 39];
    e.observe(&mut o);
    let gyro = Vector::new(o[0], o[1], o[2]);
    assert!(gyro.length() < 0.02, "gyro {gyro:?}");
    let acc = Vector::new(o[3], o[4], o[5]);
    assert!((acc - Vector::new(0.0, 0.0, 9.81)).length() < 0.3, "accelerometer {acc:?}");
    let mg = e.robot.mass * 9.81;
    // Foot frames are level when standing, so the vertical force is the z component.
    let fz = o[11] + o[17];
    assert!((fz - mg).abs() < 0.05 * mg, "feet carry {fz} N of {mg} N");
    for base in [6, 12] {
        let (x, y) = (o[base], o[base + 1]);
        assert!(
            (x - SOLE_CENTRE_X).abs() <= SOLE_HALF[0] && y.abs() <= SOLE_HALF[1],
            "CoP ({x}, {y}) outside the sole"
        );
        assert!((o[base + 2] + robot::FOOT_HEIGHT).abs() < 0.005, "CoP z {} is not on the sole", o[base + 2]);
    }
    let torso = *e.robot.world.bodies[e.robot.bodies[TORSO]].position();
    let want = kinematic_com(e.robot.model, &torso, &e.robot.joint_angles());
    assert!((o[38] - want.z).abs() < 0.01, "CoM height {} vs kinematics {}", o[38], want.z);
}

#[test]
fn accelerometer_turns_with_the_torso() {
    let mut e = env();
    e.reset(Seed(3));
    // Lean the torso forward by flexing both hips; let it settle.
    let mut goal = robot::standing_pose();
    for name in ["l_hip_pitch", "r_hip_pitch"] {
        goal[joint_index(name)] = -0.35;
    }
    e.pose = goal;
    for _ in 0..150 {
        assert_eq!(e.step(&[0.0; 4]).end, None);
    }
    let mut o = vec![0.0; 39];
    e.observe(&mut o);
    let acc = Vector::new(o[3], o[4], o[5]).normalize();
    let reading = acc.z.clamp(-1.0, 1.0).acos().to_degrees();
    let actual = e.tilt().to_degrees();
    assert!(actual > 10.0, "the torso should lean (tilt {actual}°)");
    assert!((reading - actual).abs() < 2.0, "accelerometer says {reading}°, torso is at {actual}°");
}

#[test]
fn joint_limits_hold_and_steps_do_not_overshoot() {
    let mut e = env();
    e.reset(Seed(4));
    // Arms and head commanded far outside their ranges.
    let mut goal = robot::standing_pose();
    for (k, j) in JOINTS.iter().enumerate() {
        if !j.leg {
            goal[k] = if k % 2 == 0 { 10.0 } else { -10.0 };
        }
    }
    e.pose = goal;
    let tol = 2f32.to_radians();
    for _ in 0..200 {
        e.step(&[0.0; 4]);
        for (k, a) in e.robot.joint_angles().iter().enumerate() {
            let j = &JOINTS[k];
            assert!(*a >= j.min_deg.to_radians() - tol && *a <= j.max_deg.to_radians() + tol, "{} at {a} rad", j.name);
        }
    }
    // A +0.5 rad step on the left shoulder pitch (1.5 → 2.0 rad, range max 2.086 rad), the arm
    // joint every arm model simulates.
    e.reset(Seed(4));
    let k = joint_index("l_shoulder_pitch");
    let mut goal = robot::standing_pose();
    goal[k] += 0.5;
    e.pose = goal;
    let mut peak = f32::MIN;
    for _ in 0..100 {
        e.step(&[0.0; 4]);
        peak = peak.max(e.robot.joint_angles()[k]);
    }
    let settled = e.robot.joint_angles()[k];
    assert!(peak <= JOINTS[k].max_deg.to_radians() + tol, "overshot the limit: {peak}");
    assert!((settled - goal[k]).abs() < 0.05, "settled at {settled}, target {}", goal[k]);
}

#[test]
fn a_hard_shove_is_a_fall_detected_soon_after_the_torso_lands() {
    let mut e = env();
    e.reset(Seed(5));
    let torso = e.robot.bodies[TORSO];
    // 40 N on the torso for 0.1 s: 4 N·s, far more than the ankles can resist.
    e.robot.world.bodies[torso].add_force(Vector::new(40.0, 0.0, 0.0), true);
    let mut touched = None;
    for t in 0..300 {
        if t == 5 {
            e.robot.world.bodies[torso].reset_forces(true);
        }
        let out = e.step(&[0.0; 4]);
        let low = e.robot.world.bodies[torso].translation().z < 0.12;
        if low && touched.is_none() {
            touched = Some(t);
        }
        if out.end == Some(EpisodeEnd::Terminated) {
            let t0 = touched.unwrap_or(t);
            assert!(t <= t0 + 10, "fall flagged at {t}, torso down at {t0}");
            return;
        }
    }
    panic!("a 4 N·s shove did not topple the robot");
}

#[test]
fn random_targets_never_emit_non_finite_observations() {
    let mut e = env();
    e.reset(Seed(6));
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut o = vec![0.0; 39];
    let steps: usize =
        std::env::var("PUSHBACK_RANDOM_TARGET_STEPS").ok().and_then(|v| v.parse().ok()).unwrap_or(200_000);
    let mut episodes = 0;
    for t in 0..steps {
        if t % 25 == 0 {
            for (k, j) in JOINTS.iter().enumerate() {
                e.pose[k] = rng.random_range(j.min_deg.to_radians()..=j.max_deg.to_radians());
            }
        }
        let out = e.step(&[rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0), 0.0, 0.0]);
        e.observe(&mut o);
        assert!(out.end == Some(EpisodeEnd::NonFinite) || o.iter().all(|v| v.is_finite()), "step {t}: {o:?}");
        assert_ne!(out.end, Some(EpisodeEnd::NonFinite), "physics went non-finite at step {t}");
        if out.end.is_some() {
            episodes += 1;
            e.reset(Seed(100 + t as u64));
        }
    }
    assert!(episodes > 0, "random targets should topple the robot now and then");
}

fn pushed(speed: f32, direction: crate::config::PushDirection, mass: f32) -> Humanoid {
    let mut cfg = EnvConfig::default();
    cfg.stand.push.enabled = true;
    cfg.stand.push.speed = speed;
    cfg.stand.push.direction = direction;
    cfg.stand.push.ball_mass = mass;
    cfg.stand.push.wait_steps = 40;
    Humanoid::stand(&cfg)
}

/// Steps until 20 hits or a fall: (hits, fell).
fn run_pushes(e: &mut Humanoid, max_steps: usize) -> (usize, bool) {
    for _ in 0..max_steps {
        let out = e.step(&[0.0; 4]);
        if out.end == Some(EpisodeEnd::Terminated) {
            return (e.hits.len(), true);
        }
        if e.hits.len() >= 20 {
            break;
        }
    }
    (e.hits.len(), false)
}

#[test]
fn weak_pushes_are_survived_and_strong_ones_topple() {
    use crate::config::PushDirection::*;
    let mut weak = pushed(3.0, Back, 0.026);
    weak.reset(Seed(11));
    let (hits, fell) = run_pushes(&mut weak, 3000);
    assert!(!fell && hits >= 20, "a 3 m/s soccer ball: {hits} hits, fell {fell}");
    let mut strong = pushed(40.0, Back, 0.2);
    strong.reset(Seed(11));
    let (hits, fell) = run_pushes(&mut strong, 3000);
    assert!(fell, "a 0.2 kg ball at 40 m/s should topple the robot ({hits} hits)");
}

#[test]
fn measured_push_direction_matches_alpha() {
    use crate::config::PushDirection::*;
    for dir in [Back, Front, Right, Left, Uniform, Angle(135.0), Angle(-22.5)] {
        let mut e = pushed(5.0, dir, 0.026);
        e.reset(Seed(12));
        let (hits, _) = run_pushes(&mut e, 1500);
        assert!(hits >= 3, "{dir:?}: only {hits} hits");
        for h in &e.hits {
            let err = (h.measured_alpha() - h.alpha + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU)
                - std::f32::consts::PI;
            assert!(
                err.abs() < 5f32.to_radians(),
                "{dir:?}: α {:.1}°, measured {:.1}°",
                h.alpha.to_degrees(),
                h.measured_alpha().to_degrees()
            );
            assert!(h.impulse.length() > 0.0);
        }
        if dir == Uniform {
            assert!(e.hits.windows(2).any(|w| w[0].alpha != w[1].alpha), "uniform α is redrawn after each hit");
        }
    }
}

/// The push curriculum's speed reaches the next launch, also when it is set while the ball
/// is still flying back, and a reset keeps it: the impulse grows with it.
#[test]
fn a_new_push_speed_takes_effect_from_the_next_launch() {
    let mut e = pushed(5.0, crate::config::PushDirection::Back, 0.026);
    e.reset(Seed(15));
    assert_eq!(run_pushes_until(&mut e, 1), 1);
    let weak = e.hits[0].impulse.length();
    // The ball is on its way back now.
    e.set_push_speed(15.0);
    assert_eq!(run_pushes_until(&mut e, 2), 2);
    let strong = e.hits[1].impulse.length();
    assert!((strong / weak - 3.0).abs() < 0.3, "{weak} N·s at 5 m/s, {strong} N·s at 15 m/s");
    e.reset(Seed(15));
    assert_eq!(run_pushes_until(&mut e, 1), 1);
    assert!((e.hits[0].impulse.length() / strong - 1.0).abs() < 0.1);
}

/// Steps (at most 1,000) until `n` hits this episode; the hits.
fn run_pushes_until(e: &mut Humanoid, n: usize) -> usize {
    for _ in 0..1000 {
        if e.hits.len() >= n {
            break;
        }
        e.step(&[0.0; 4]);
    }
    e.hits.len()
}

/// `count = 1`: one push after the wait, then the ball stays parked for the episode; the next
/// episode pushes once again.
#[test]
fn a_push_count_of_one_pushes_once_per_episode() {
    let mut e = pushed(5.0, crate::config::PushDirection::Angle(60.0), 0.026);
    e.task.push.count = 1;
    for seed in [13, 14] {
        e.reset(Seed(seed));
        let (hits, fell) = run_pushes(&mut e, 1000);
        assert_eq!((hits, fell), (1, false), "seed {seed}");
        assert!((e.hits[0].alpha.to_degrees() - 60.0).abs() < 1e-4);
    }
}

/// Hash of the observation bits every 10 steps over 300 steps of a fixed action pattern.
fn checkpoints(seed: u64) -> Vec<u64> {
    let mut e = env();
    e.reset(Seed(seed));
    let mut o = vec![0.0; 39];
    let mut h = crate::spec::Fnv1a::default();
    let mut marks = Vec::new();
    for t in 0..300 {
        let a = [(t as f32 * 0.05).sin(), 0.3, -0.2, (t as f32 * 0.03).cos()];
        e.step(&a);
        e.observe(&mut o);
        for v in &o {
            h.write(&v.to_bits().to_le_bytes());
        }
        if t % 10 == 9 {
            marks.push(h.0);
        }
    }
    marks
}

/// The committed trace. Re-bless deliberately with `PUSHBACK_BLESS=1` after a change that
/// is meant to alter the dynamics (and bump `DYNAMICS_VERSION`).
#[test]
fn observation_trace_matches_the_golden_file() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("golden/stand_seed9.txt");
    let got = checkpoints(9);
    let text: String = got.iter().enumerate().map(|(i, h)| format!("{} {h:016x}\n", (i + 1) * 10)).collect();
    if std::env::var_os("PUSHBACK_BLESS").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, text).unwrap();
        return;
    }
    let want = std::fs::read_to_string(&path).expect("golden/stand_seed9.txt (bless with PUSHBACK_BLESS=1)");
    for (g, w) in text.lines().zip(want.lines()) {
        assert_eq!(g, w, "the stand trace diverges from the golden file first at the step named on the left");
    }
    assert_eq!(text.lines().count(), want.lines().count());
}

#[test]
fn sensor_noise_is_seeded_and_off_by_default() {
    let run = |noise: f32, seed: u64| {
        let mut cfg = EnvConfig::default();
        cfg.nao.sensor_noise = noise;
        let mut e = Humanoid::stand(&cfg);
        e.reset(Seed(seed));
        e.step(&[0.0; 4]);
        let mut o = vec![0.0; 39];
        e.observe(&mut o);
        o
    };
    assert_eq!(run(1.0, 3), run(1.0, 3), "same seed, same noise");
    assert_ne!(run(1.0, 3), run(0.0, 3), "noise changes the readings");
    assert_ne!(run(1.0, 3), run(1.0, 4));
}

#[test]
fn walk_ready_pose_holds_and_standing_up_from_it_works() {
    let mut e = env();
    e.robot = Nao::new(&e.cfg, &robot::walk_ready_pose());
    e.pose = robot::walk_ready_pose();
    for t in 0..500 {
        assert_eq!(e.step(&[0.0; 4]).end, None, "fell in the walk-ready pose at step {t}");
    }
    assert!(e.tilt().to_degrees() < 5.0);
    let crouched = e.robot.com().z;
    // Rise to the standing pose over 1 s (at full joint speed the rise throws the robot
    // backward: a walking engine must ramp it) and hold it.
    let (from, to) = (robot::walk_ready_pose(), robot::standing_pose());
    for t in 0..300 {
        let f = (t as f32 / 50.0).min(1.0);
        for k in 0..22 {
            e.pose[k] = from[k] + (to[k] - from[k]) * f;
        }
        assert_eq!(e.step(&[0.0; 4]).end, None, "fell while rising at step {t}");
    }
    assert!(e.robot.com().z > crouched + 0.01, "the CoM rises when the knees straighten");
}

#[test]
fn same_seed_gives_bit_identical_observations() {
    let (a, b) = (checkpoints(9), checkpoints(9));
    if let Some(k) = a.iter().zip(&b).position(|(x, y)| x != y) {
        panic!("runs with one seed diverge first by step {}", (k + 1) * 10);
    }
    assert_ne!(a, checkpoints(10), "another seed gives another trace");
}

/// The paper's five tasks: action sizes, mappings, rewards, pushes, widths, and a zero action
/// keeps each robot up until the pushes start.
#[test]
fn paper_task_presets() {
    use crate::config::{ActionMapping, Config, PushDirection, RewardKind};
    let cases = [
        (Task::Jpl, 4, ActionMapping::Absolute, RewardKind::Survival, false, PushDirection::Back, 8),
        (Task::Wsc, 4, ActionMapping::Residual, RewardKind::Survival, false, PushDirection::Back, 8),
        (Task::Ranp, 10, ActionMapping::Residual, RewardKind::Survival, true, PushDirection::Back, 64),
        (Task::Ras, 10, ActionMapping::Residual, RewardKind::Physics, true, PushDirection::Back, 64),
        (Task::Rau, 10, ActionMapping::Residual, RewardKind::Physics, true, PushDirection::Uniform, 64),
    ];
    for (task, dim, mapping, reward, walks, dir, hidden) in cases {
        let cfg = Config::preset(task);
        assert_eq!(cfg.ppo.hidden, hidden, "{task}");
        let mut e = Humanoid::new(task, &cfg.env);
        let t = e.task().clone();
        assert_eq!(
            (e.spec().act_dim(), t.action.mapping, t.reward.kind, t.walk),
            (dim, mapping, reward, walks),
            "{task}"
        );
        assert!(t.push.enabled && t.push.direction == dir, "{task}");
        assert_eq!(e.spec().task, task.name());
        e.reset(Seed(1));
        let zero = vec![0.0; dim];
        let mut total = 0.0;
        for k in 0..90 {
            let out = e.step(&zero);
            assert_eq!(out.end, None, "{task}: fell at {k} before any push");
            total += out.reward;
        }
        let per_step = total / 90.0;
        // The walking tasks' speed gate pays in proportion to walking at the command, and the
        // first second is the start from the walk-ready pose.
        let gate = if walks { 0.5..=1.0 } else { 1.0..=1.0 };
        match reward {
            RewardKind::Survival => assert!(gate.contains(&per_step), "{task}: {per_step} per step"),
            // Seven terms in (0, 1]: a walking robot earns most but not all of them.
            RewardKind::Physics => {
                assert!(per_step > 4.0 * gate.start() && per_step < 7.0, "{task}: {per_step} per step")
            }
        }
    }
}

/// Every arm and head model keeps the robot's whole mass, stands, and reads its frozen joints
/// at their reset angles; the reduced models have fewer multibody DOFs.
#[test]
fn reduced_models_keep_the_mass_and_freeze_what_they_weld() {
    use crate::config::{ArmModel, HeadModel};
    let total: f32 = BODIES.iter().map(|b| b.mass).sum();
    for (arms, head, frozen) in [
        (ArmModel::Full, HeadModel::Jointed, 0),
        (ArmModel::Swing, HeadModel::Rigid, 8),
        (ArmModel::Rigid, HeadModel::Rigid, 10),
    ] {
        let mut cfg = EnvConfig::default();
        cfg.nao.arms = arms;
        cfg.nao.head = head;
        let mut e = Humanoid::stand(&cfg);
        e.reset(Seed(2));
        let before = e.robot.joint_angles();
        for _ in 0..100 {
            assert_eq!(e.step(&[0.0; 4]).end, None, "{arms:?}/{head:?} fell");
        }
        let after = e.robot.joint_angles();
        let welded: Vec<usize> =
            (0..JOINTS.len()).filter(|&k| matches!(e.robot.joints[k], super::nao::JointRef::Frozen(_))).collect();
        assert_eq!(welded.len(), frozen, "{arms:?}/{head:?}");
        for k in welded {
            assert_eq!(before[k], after[k], "{} moved while frozen", JOINTS[k].name);
        }
        let mut handles = e.robot.bodies.to_vec();
        handles.dedup();
        let sim_mass: f32 = handles.iter().map(|h| e.robot.world.bodies[*h].mass()).sum();
        assert!((sim_mass - total).abs() < 1e-4, "{arms:?}/{head:?}: {sim_mass} kg of {total}");
    }
}

/// On a walking task, a robot that stops walking earns almost nothing however stable it is:
/// the speed gate (RAS, unpushed, the engine told to stop after 3 s).
#[test]
fn standing_still_does_not_pay_on_a_walking_task() {
    let mut cfg = EnvConfig::default();
    cfg.ras.push.enabled = false;
    let run = |stop: bool| {
        let mut e = Humanoid::new(Task::Ras, &cfg);
        e.reset(Seed(3));
        let mut late = 0.0;
        for t in 0..400 {
            if stop && t == 150 {
                e.set_command(crate::config::WalkCommand::default());
            }
            let out = e.step(&[0.0; 10]);
            assert_eq!(out.end, None);
            if t >= 300 {
                late += out.reward;
            }
        }
        late / 100.0
    };
    let (walking, standing) = (run(false), run(true));
    assert!(walking > 5.0, "walking earns {walking} per step");
    assert!(standing < 0.1 * walking, "standing still earns {standing} per step against {walking}");
}

/// `Env::walking` counts the steps after the start ramp and, in an episode ended by a fall,
/// drops its last second: a hard push from behind throws the robot forward before it falls,
/// which is not walking.
#[test]
fn walking_excludes_the_start_ramp_and_the_second_before_a_fall() {
    let mut cfg = EnvConfig::default();
    cfg.walk.push.enabled = true;
    cfg.walk.push.speed = 80.0;
    cfg.walk.push.wait_steps = 250;
    let mut e = Humanoid::new(Task::Walk, &cfg);
    e.reset(Seed(5));
    let act = vec![0.0; e.spec().act_dim()];
    let mut n = 0u32;
    let walked_before_fall = loop {
        n += 1;
        let before = e.walking();
        let out = e.step(&act);
        if out.end == Some(EpisodeEnd::Terminated) {
            break before;
        }
        assert!(n < 3000, "an 80 m/s ball from behind should topple the walking engine");
    };
    let (distance, steps) = e.walking();
    assert!(n > 200, "fell after {n} steps, before the ramp and a second of walking");
    // The ramp ends after 2 s (100 steps): pose blend 0.5, weight shift 0.5, 1 s to 0.25 m/s.
    let counted_until_fall = walked_before_fall.1 + 1;
    assert!((n - 101..=n - 99).contains(&counted_until_fall), "{counted_until_fall} of {n}");
    assert_eq!(steps, counted_until_fall - 50, "the last 50 steps are taken back");
    assert!(distance < walked_before_fall.0, "the fall's forward throw is taken back");
}

/// The `nao-v5` profile (issue #25): the real robot's 5.305 kg stands, its CoM sensor agrees
/// with the profile's tables (tilted hip axes included), and one HipYawPitch target moves both
/// legs' joints together.
#[test]
fn the_nao_v5_profile_stands_and_moves_both_hips_as_one() {
    let mut cfg = EnvConfig::default();
    cfg.nao.profile = robot::Profile::NaoV5;
    let mut e = Humanoid::stand(&cfg);
    e.reset(Seed(2));
    assert!((e.robot.mass - 5.305).abs() < 0.001, "{} kg", e.robot.mass);
    let (l, r) = (joint_index("l_hip_yaw"), joint_index("r_hip_yaw"));
    let mut goal = robot::standing_pose();
    goal[l] = -0.2;
    goal[r] = 0.3; // ignored: the right joint follows the left's motor
    e.pose = goal;
    let mut o = vec![0.0; 39];
    for _ in 0..200 {
        assert_eq!(e.step(&[0.0; 4]).end, None);
    }
    e.observe(&mut o);
    let q = e.robot.joint_angles();
    assert!((q[l] + 0.2).abs() < 0.03 && (q[r] - q[l]).abs() < 0.02, "hips {} and {}", q[l], q[r]);
    let torso = *e.robot.world.bodies[e.robot.bodies[TORSO]].position();
    let want = kinematic_com(e.robot.model, &torso, &q);
    assert!((o[38] - want.z).abs() < 0.01, "CoM height {} vs kinematics {}", o[38], want.z);
    // The tilted axis pitches the legs too: at −0.2 rad the feet are no longer where a
    // vertical yaw would put them (both profiles agree at 0).
    let vertical = kinematic_com(robot::Profile::Simspark.model(), &torso, &q);
    assert!((vertical - want).length() > 1e-3, "{vertical:?} vs {want:?}");
}
