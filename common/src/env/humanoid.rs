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
///
/// 2: the simulator-speed model (docs/humanoid.md): arms reduced to the shoulder pitch, head
/// welded, one 20 ms physics step of 5 substeps per control cycle, 0.01 kg·m² armature, and the
/// ball's restitution combined by `Max` (0.8 acts, not 0.4).
/// 3: the walking engine's preview controller holds the reference past its horizon, so the CoM
/// no longer lags its ZMP by 1.5e-4 of the distance from the odometry's origin (which threw the
/// robot after ~200 m; docs/experiments/long-walk).
const DYNAMICS_VERSION: u32 = 3;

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
    /// Forward distance walked this episode (torso displacement along the heading, step by
    /// step), m.
    travelled: f32,
    /// `travelled` and the control steps after the start ramp (`Env::walking`), and the last
    /// [`FALL_STEPS`] steps' forward distances, taken back out when the episode ends in a fall.
    walked: (f32, u32),
    recent: std::collections::VecDeque<f32>,
    /// The torso's forward speed, averaged over the speed gate's window, m/s.
    speed_avg: f32,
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
        let actions = ActionSpace::new(&t.action, env.nao.profile.model().coupled_hip);
        let spec = EnvSpec {
            task: task.name().into(),
            obs_names: sensors::obs_names(),
            action_names: actions.names.clone(),
            env_config_toml: env.canonical_toml(),
            dynamics_version: DYNAMICS_VERSION,
        };
        let pattern = if t.walk {
            let engine = Box::new(WalkEngine::new(
                &t.engine,
                env.nao.control_dt,
                env.nao.leg_stiffness,
                env.nao.profile.model(),
            ));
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
            travelled: 0.0,
            walked: (0.0, 0),
            recent: std::collections::VecDeque::with_capacity(FALL_STEPS),
            speed_avg: 0.0,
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

    /// The forward speed the task commands (0 for a stance), whatever `set_command` did since:
    /// the speed gate pays for walking the task's walk.
    fn commanded_speed(&self) -> f32 {
        match &self.pattern {
            Pattern::Walk { .. } => self.task.command.vx,
            Pattern::Stance => 0.0,
        }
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
        self.travelled = 0.0;
        self.walked = (0.0, 0);
        self.recent.clear();
        // A fresh episode starts at the commanded speed: the gate judges what the robot does.
        self.speed_avg = self.commanded_speed();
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
        self.feet = [FootAccum::default(); 2];
        let heading = self.heading();
        let torso_before = self.robot.world.bodies[self.robot.bodies[robot::TORSO]].translation();
        let com = self.robot.com();
        if let Some(p) = self.pusher.as_mut() {
            p.before_control_step(&mut self.robot.world, com, heading);
        }
        self.robot.follow_ground();
        for _ in 0..substeps {
            self.robot.command(&goal, self.cfg.physics_dt);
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
        let torso_after = self.robot.world.bodies[self.robot.bodies[robot::TORSO]].translation();
        let forward = (torso_after - torso_before).dot(heading);
        if forward.is_finite() {
            self.travelled += forward;
            // The gate judges the walk once the engine has ramped into its posture, taken its
            // first weight shift and accelerated to the command; until then the average stays
            // at the command.
            let engine = &self.task.engine;
            let ramp = self.commanded_speed().abs() / engine.max_acceleration.max(1e-3);
            let started =
                self.steps as f32 * self.cfg.control_dt > engine.pose_ramp + engine.start_stop_duration + ramp;
            if started {
                self.walked.0 += forward;
                self.walked.1 += 1;
                if self.recent.len() == FALL_STEPS {
                    self.recent.pop_front();
                }
                self.recent.push_back(forward);
                let window = self.task.reward.speed_gate.window_s.max(self.cfg.control_dt);
                self.speed_avg += (forward / self.cfg.control_dt - self.speed_avg) * (self.cfg.control_dt / window);
            }
        }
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
        if end == Some(EpisodeEnd::Terminated) {
            // The second before a fall is the push throwing the robot and the fall itself, not
            // walking: a hard push from behind would otherwise count as fast walking.
            self.walked.0 -= self.recent.iter().sum::<f32>();
            self.walked.1 -= self.recent.len() as u32;
            self.recent.clear();
        }
        let reward = match end {
            Some(EpisodeEnd::Terminated) => 0.0,
            _ => {
                let gate = &self.task.reward.speed_gate;
                let factor =
                    if gate.c > 0.0 { reward::speed_factor(gate, self.speed_avg, self.commanded_speed()) } else { 1.0 };
                reward::alive(&self.task.reward, &self.obs, factor)
            }
        };
        StepOutcome { reward, end }
    }

    fn observe(&self, out: &mut [f32]) {
        out.copy_from_slice(&self.obs);
    }

    fn scene(&self) -> Option<super::Scene> {
        let r = &self.robot;
        let at = |b: usize| r.body_pose(b).translation;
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
            segments.push([at(arm), r.body_pose(arm) * Vector::new(0.11, 0.0, 0.0)]);
        }
        segments.push([at(robot::HEAD), r.body_pose(robot::HEAD) * Vector::new(0.0, 0.0, 0.12)]);
        let ball = self
            .pusher
            .as_ref()
            .filter(|p| p.active())
            .map(|p| (r.world.bodies[p.ball].translation(), self.task.push.ball_radius));
        let solids = r
            .colliders
            .iter()
            .filter_map(|&(body, ch)| {
                let c = &r.world.colliders[ch];
                let sh = c.shape();
                let shape = if let Some(b) = sh.as_cuboid() {
                    super::SolidShape::Cuboid { half: b.half_extents }
                } else if let Some(k) = sh.as_capsule() {
                    super::SolidShape::Capsule { a: k.segment.a, b: k.segment.b, radius: k.radius }
                } else {
                    super::SolidShape::Ball { radius: sh.as_ball()?.radius }
                };
                Some(super::SceneSolid { shape, pose: *c.position(), body })
            })
            .collect();
        let last_push = self.hits.last().map(|h| h.impulse);
        Some(super::Scene { segments, solids, ball, focus: at(robot::TORSO), step: self.steps, last_push })
    }

    fn hits(&self) -> usize {
        self.hits.len()
    }

    fn travelled(&self) -> f32 {
        self.travelled
    }

    fn walking(&self) -> (f32, u32) {
        self.walked
    }

    fn push_impulse_total(&self) -> f32 {
        self.hits.iter().map(|h| h.impulse.length()).sum()
    }

    fn set_push_speed(&mut self, speed: f32) {
        self.task.push.speed = speed;
        if let Some(p) = self.pusher.as_mut() {
            p.set_speed(speed);
        }
    }
}

/// Control steps (1 s) before a fall that `Env::walking` does not count as walking.
const FALL_STEPS: usize = 50;

/// The stance pose of a task.
fn stance(p: InitialPose) -> JointVec {
    match p {
        InitialPose::Standing => robot::standing_pose(),
        InitialPose::WalkReady => robot::walk_ready_pose(),
    }
}

#[cfg(test)]
#[path = "humanoid_tests.rs"]
mod tests;
