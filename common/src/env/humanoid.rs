//! The humanoid tasks: the NAO driven by a nominal pattern — a fixed stance (`stand`, `jpl`,
//! `wsc`) or the walking engine (`walk`, `ranp`, `ras`, `rau`) — with the policy's action mapped
//! onto the ankle (4) or hip (10) strategy's joints by the paper's eq. 1 (absolute) or eq. 3
//! (residual: θ = θ_nominal + mapped ŷ). The reward is eq. 2 (survival) or the physics reward
//! (`reward`); the episode terminates at a fall and truncates at the task's time limit.

use super::actions::ActionSpace;
use super::nao::{self, Nao};
use super::pusher::{Hit, Pusher};
use super::sensors::{self, FootAccum, SensorInput};
use super::{Env, EpisodeEnd, StepOutcome, reward};
use crate::config::{EnvConfig, HumanoidConfig, InitialPose, NaoConfig, WalkCommand};
use crate::ids::Seed;
use crate::robot::{self, JointVec};
use crate::spec::EnvSpec;
use crate::task::Task;
use crate::walk::{Imu, WalkEngine};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rapier3d::prelude::*;

/// Bumped when a change alters the trajectories of a task for the same seed and config.
const DYNAMICS_VERSION: u32 = 1;

/// Where the nominal joint targets come from.
pub enum Pattern {
    /// A fixed pose (`Humanoid::pose`).
    Stance,
    /// The walking engine, walking `command`.
    Walk { engine: Box<WalkEngine>, command: WalkCommand },
}

pub struct Humanoid {
    cfg: NaoConfig,
    task: HumanoidConfig,
    spec: EnvSpec,
    pub robot: Nao,
    /// The stance's nominal pose (unused while walking).
    pub pose: JointVec,
    pub pattern: Pattern,
    actions: ActionSpace,
    rng: ChaCha8Rng,
    feet: [FootAccum; 2],
    prev_vel: Vector,
    obs: Vec<f32>,
    steps: u32,
    pub pusher: Option<Pusher>,
    /// Pushes of the current episode, as measured.
    pub hits: Vec<Hit>,
    /// The joint goal of the last step: nominal + residual, before clamping and rate limits.
    goal: JointVec,
}

impl Humanoid {
    /// The `stand` task.
    pub fn stand(env: &EnvConfig) -> Self {
        Self::new(Task::Stand, env)
    }

    /// The `walk` task: the walking engine from the walk-ready pose.
    pub fn walk(env: &EnvConfig) -> Self {
        Self::new(Task::Walk, env)
    }

    /// A humanoid `task` from its table in `env` (panics for the cart-pole).
    pub fn new(task: Task, env: &EnvConfig) -> Self {
        let t = env.humanoid(task).expect("a humanoid task").clone();
        let actions = ActionSpace::new(&t.action);
        let spec = EnvSpec {
            task: task.name().into(),
            obs_names: sensors::obs_names(),
            action_names: actions.names.clone(),
            env_config_toml: env.canonical_toml(),
            dynamics_version: DYNAMICS_VERSION,
        };
        let pattern = if t.walk {
            let engine = Box::new(WalkEngine::new(&t.engine, env.nao.control_dt, env.nao.leg_stiffness));
            Pattern::Walk { engine, command: t.command }
        } else {
            Pattern::Stance
        };
        let pose = stance(t.pose);
        let mut s = Humanoid {
            robot: Nao::new(&env.nao, &pose),
            cfg: env.nao.clone(),
            task: t,
            spec,
            pose,
            pattern,
            actions,
            rng: ChaCha8Rng::seed_from_u64(0),
            feet: [FootAccum::default(); 2],
            prev_vel: Vector::ZERO,
            obs: vec![0.0; sensors::OBS_DIM],
            steps: 0,
            pusher: None,
            hits: Vec::new(),
            goal: pose,
        };
        s.reset(Seed(0));
        s
    }

    fn refresh_obs(&mut self) {
        let noise_on = self.cfg.sensor_noise > 0.0;
        let scale = self.cfg.sensor_noise;
        let rng = &mut self.rng;
        let mut draw = |_k: usize| -> f32 {
            let z: f32 = StandardNormal.sample(rng);
            z * scale
        };
        let input = SensorInput {
            feet: self.feet,
            prev_torso_vel: self.prev_vel,
            control_dt: self.cfg.control_dt,
            noise: if noise_on { Some(&mut draw) } else { None },
        };
        sensors::observe(&self.robot, input, &mut self.obs);
    }

    /// Torso tilt from vertical, radians.
    pub fn tilt(&self) -> f32 {
        let up = self.robot.world.bodies[self.robot.bodies[robot::TORSO]].rotation() * Vector::Z;
        up.z.clamp(-1.0, 1.0).acos()
    }

    /// The torso's horizontal forward direction (the walking direction).
    pub fn heading(&self) -> Vector {
        let f = self.robot.world.bodies[self.robot.bodies[robot::TORSO]].rotation() * Vector::X;
        Vector::new(f.x, f.y, 0.0).normalize_or(Vector::X)
    }

    /// The torso's attitude relative to its heading and its angular velocity in its own frame.
    pub fn imu(&self) -> Imu {
        let rb = &self.robot.world.bodies[self.robot.bodies[robot::TORSO]];
        let up = rb.rotation() * Vector::Z;
        let h = self.heading();
        let left = Vector::Z.cross(h);
        let w = rb.rotation().inverse() * rb.angvel();
        Imu {
            yaw: h.y.atan2(h.x),
            roll: (-up.dot(left)).atan2(up.z),
            pitch: up.dot(h).atan2(up.z),
            gyro: [w.x, w.y, w.z],
        }
    }

    /// The joint goal of the last step (nominal + residual), before clamping and rate limits.
    pub fn last_goal(&self) -> JointVec {
        self.goal
    }

    /// The walking engine, when this task walks.
    pub fn engine(&self) -> Option<&WalkEngine> {
        match &self.pattern {
            Pattern::Walk { engine, .. } => Some(engine),
            Pattern::Stance => None,
        }
    }

    /// Changes the walking command (no effect on the stance).
    pub fn set_command(&mut self, cmd: WalkCommand) {
        if let Pattern::Walk { engine, command } = &mut self.pattern {
            *command = cmd;
            engine.set_command(cmd);
        }
    }

    /// The task's config.
    pub fn task(&self) -> &HumanoidConfig {
        &self.task
    }

    fn fallen(&self) -> bool {
        let z = self.robot.world.bodies[self.robot.bodies[robot::TORSO]].translation().z;
        z < self.cfg.fall_height || self.tilt() > self.cfg.fall_tilt_deg.to_radians()
    }
}

impl Env for Humanoid {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Seed) {
        self.rng = ChaCha8Rng::seed_from_u64(seed.0);
        let r = self.cfg.reset_noise_deg.to_radians();
        let mut pose = stance(self.task.pose);
        if r > 0.0 {
            for p in pose.iter_mut() {
                *p += self.rng.random_range(-r..=r);
            }
        }
        self.pose = stance(self.task.pose);
        self.robot = Nao::new(&self.cfg, &pose);
        if let Pattern::Walk { engine, command } = &mut self.pattern {
            engine.reset(&self.robot.joint_angles());
            engine.set_command(*command);
        }
        self.pusher = self
            .task
            .push
            .enabled
            .then(|| Pusher::new(&self.task.push, &mut self.robot.world, &mut self.rng, nao::G_ROBOT));
        self.hits.clear();
        self.feet = [FootAccum::default(); 2];
        self.prev_vel = Vector::ZERO;
        self.steps = 0;
        self.refresh_obs();
    }

    fn step(&mut self, action: &[f32]) -> StepOutcome {
        let imu = self.imu();
        let nominal = match &mut self.pattern {
            Pattern::Stance => self.pose,
            Pattern::Walk { engine, .. } => *engine.step(&imu),
        };
        let mut goal = nominal;
        self.actions.apply(action, &nominal, &mut goal);
        self.goal = goal;
        self.prev_vel = self.robot.world.bodies[self.robot.bodies[robot::TORSO]].linvel();
        let substeps = (self.cfg.control_dt / self.cfg.physics_dt).round().max(1.0) as usize;
        let max_speed = self.cfg.max_joint_speed_deg.to_radians();
        self.feet = [FootAccum::default(); 2];
        let heading = self.heading();
        let com = self.robot.com();
        if let Some(p) = self.pusher.as_mut() {
            p.before_control_step(&mut self.robot.world, com, heading);
        }
        self.robot.follow_ground();
        for _ in 0..substeps {
            self.robot.command(&goal, max_speed, self.cfg.physics_dt);
            self.robot.world.step();
            sensors::accumulate_foot(&self.robot, robot::L_FOOT, &mut self.feet[0]);
            sensors::accumulate_foot(&self.robot, robot::R_FOOT, &mut self.feet[1]);
            if let Some(p) = self.pusher.as_mut() {
                p.after_physics_step(&self.robot.world);
            }
        }
        if let Some(p) = self.pusher.as_mut()
            && let Some(hit) = p.after_control_step(&mut self.robot.world, heading, self.cfg.control_dt, &mut self.rng)
        {
            self.hits.push(hit);
        }
        self.steps += 1;
        self.refresh_obs();
        let end = if self.obs.iter().any(|v| !v.is_finite()) {
            Some(EpisodeEnd::NonFinite)
        } else if self.fallen() {
            Some(EpisodeEnd::Terminated)
        } else if self.steps >= self.task.time_limit_steps {
            Some(EpisodeEnd::Truncated)
        } else {
            None
        };
        let reward = match end {
            Some(EpisodeEnd::Terminated) => 0.0,
            _ => reward::alive(&self.task.reward, &self.obs),
        };
        StepOutcome { reward, end }
    }

    fn observe(&self, out: &mut [f32]) {
        out.copy_from_slice(&self.obs);
    }

    fn scene(&self) -> Option<super::Scene> {
        let r = &self.robot;
        let at = |b: usize| r.world.bodies[r.bodies[b]].translation();
        let mut segments: Vec<[Vector; 2]> = robot::JOINTS
            .iter()
            .map(|j| [at(j.parent), at(j.child)])
            .filter(|[a, b]| (*a - *b).length() > 1e-4)
            .collect();
        for foot in [robot::L_FOOT, robot::R_FOOT] {
            let c = r.sole_points(foot);
            for (a, b) in [(0, 1), (1, 3), (3, 2), (2, 0)] {
                segments.push([c[a], c[b]]);
            }
            segments.push([at(foot), (c[0] + c[1]) * 0.5]);
        }
        for arm in [6, 10] {
            let pose = r.world.bodies[r.bodies[arm]].position();
            segments.push([at(arm), pose * Vector::new(0.11, 0.0, 0.0)]);
        }
        let head = r.world.bodies[r.bodies[robot::HEAD]].position();
        segments.push([at(robot::HEAD), head * Vector::new(0.0, 0.0, 0.12)]);
        let ball = self
            .pusher
            .as_ref()
            .filter(|p| p.active())
            .map(|p| (r.world.bodies[p.ball].translation(), self.task.push.ball_radius));
        Some(super::Scene { segments, ball, focus: at(robot::TORSO), step: self.steps })
    }

    fn hits(&self) -> usize {
        self.hits.len()
    }

    fn push_impulse_total(&self) -> f32 {
        self.hits.iter().map(|h| h.impulse.length()).sum()
    }
}

/// The stance pose of a task.
fn stance(p: InitialPose) -> JointVec {
    match p {
        InitialPose::Standing => robot::standing_pose(),
        InitialPose::WalkReady => robot::walk_ready_pose(),
    }
}

#[cfg(test)]
mod tests {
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
    fn kinematic_com(torso: &Pose, angles: &JointVec) -> Vector {
        let mut pose = [*torso; robot::N_BODIES];
        for (k, j) in JOINTS.iter().enumerate() {
            let axis = [Vector::X, Vector::Y, Vector::Z][j.axis];
            let parent = pose[j.parent];
            let anchor = Vector::new(j.anchor[0], j.anchor[1], j.anchor[2]);
            let rot = parent.rotation * Rotation::from_axis_angle(axis, angles[k]);
            pose[j.child] = Pose::from_parts(parent * anchor, rot);
        }
        let mut acc = Vector::ZERO;
        let mut m = 0.0;
        for (b, p) in BODIES.iter().zip(&pose) {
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
        let want = kinematic_com(&torso, &e.robot.joint_angles());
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
                assert!(
                    *a >= j.min_deg.to_radians() - tol && *a <= j.max_deg.to_radians() + tol,
                    "{} at {a} rad",
                    j.name
                );
            }
        }
        // A +1 rad step on the left shoulder roll (0.15 → 1.15 rad, range max 1.326 rad).
        e.reset(Seed(4));
        let k = joint_index("l_shoulder_roll");
        let mut goal = robot::standing_pose();
        goal[k] += 1.0;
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
        for dir in [Back, Front, Right, Left, Uniform] {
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
            match reward {
                RewardKind::Survival => assert_eq!(per_step, 1.0),
                // Seven terms in (0, 1]: a walking robot earns most but not all of them.
                RewardKind::Physics => assert!(per_step > 4.0 && per_step < 7.0, "{task}: {per_step} per step"),
            }
        }
    }
}
