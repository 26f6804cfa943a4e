//! The model-based walking engine: the robot the pushes are aimed at and the baseline a policy
//! must beat. Each 20 ms cycle it turns a command (vx, vy, ω) into 22 nominal joint targets.
//!
//! Pipeline per cycle:
//! 1. **Footsteps.** A plan of phases — double support (the ZMP slides from one foot to the
//!    next), single support (one foot swings to its planned landing pose), standing — is kept
//!    1.6 s ahead. Each landing pose follows from the support foot and the command: the body
//!    advances vx·T per step; sideways and turning steps open with the foot on the side of the
//!    motion and close with the other, so the feet never cross. A zero command ends with a step
//!    that brings the feet side by side and a weight shift back to the middle. Only phases not yet
//!    started are replanned when the command changes.
//! 2. **CoM.** ZMP preview control of the cart-table model (`preview`), per horizontal axis,
//!    in the engine's odometry frame. Preview control rather than analytic per-step LIPM
//!    solutions because one mechanism then handles double support, starting, stopping and
//!    command changes: it only needs the future reference ZMP, which the plan provides, and costs
//!    ~160 multiply-adds a cycle.
//! 3. **Swing foot.** Minimum-jerk horizontal interpolation and yaw, a (1 − cos) lift profile of
//!    `step_height`.
//! 4. **Whole-body posture.** The torso is placed so that the *whole robot's* CoM — legs and
//!    arms included, from the model's mass table — sits on the pendulum's CoM at `com_height`:
//!    three fixed-point corrections of the torso position, each an IK of both legs
//!    (`robot::leg_ik`) and a forward-kinematics CoM (`posture`). Torso yaw is the feet's mean yaw.
//! 5. **Arms** swing opposite to the legs (`arm_swing` rad per metre of fore-aft foot spread).
//! 6. **Stabiliser** (`stabilizer`, on by default): the torso's measured pitch and roll rates
//!    (an IMU's gyro; attitude gains exist and default to 0) are fed back to the loaded ankles'
//!    pitch and roll. docs/walking.md has the baseline with and without it.
//!
//! The engine is open loop apart from the stabiliser: it walks its own odometry and never
//! reads where the robot really is, like the paper's baseline engine. The env applies
//! `nominal + residual`: [`WalkEngine::step`] returns the nominal targets; a policy's residual is
//! added by the task layer (`env::humanoid`).

mod geometry;
mod plan;
mod posture;
pub mod preview;

use crate::config::{WalkCommand, WalkConfig};
use crate::robot::{self, JointVec, Model, N_JOINTS, joint_index};
pub use geometry::{PerFoot, Pose2, Side};
use plan::{FootstepPlan, Phase, Request, is_zero};
use preview::Preview;
use rapier3d::prelude::Pose;

/// What the stabiliser reads: the torso's attitude (rad) and angular velocity (rad/s, torso
/// frame), as an IMU with an attitude filter reports them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Imu {
    /// Heading about the vertical, rad (any fixed zero; the engine uses only its changes).
    pub yaw: f32,
    pub roll: f32,
    pub pitch: f32,
    pub gyro: [f32; 3],
}

/// Joint indices of one leg in chain order.
fn leg_joints(side: Side) -> [usize; 6] {
    let p = if side == Side::Left { "l" } else { "r" };
    ["hip_yaw", "hip_roll", "hip_pitch", "knee_pitch", "ankle_pitch", "ankle_roll"]
        .map(|n| joint_index(&format!("{p}_{n}")))
}

pub struct WalkEngine {
    cfg: WalkConfig,
    dt: f64,
    preview: Preview,
    command: WalkCommand,
    plan: FootstepPlan,
    /// Pendulum state per axis: position, velocity, acceleration.
    com: [[f64; 3]; 2],
    /// Joint angles at reset and the ticks since, for the initial blend.
    start_pose: JointVec,
    ticks: usize,
    /// The posture's arm and head angles (the standing pose's).
    rest: JointVec,
    legs: [[usize; 6]; 2],
    /// Reusable reference-ZMP buffers.
    refs: [Vec<f64>; 2],
    targets: JointVec,
    /// Turn rate added to planned steps to hold the odometry heading, rad/s.
    heading_correction: f32,
    leg_stiffness: f32,
    model: &'static Model,
    /// Share of the weight on the left foot this cycle (0–1).
    load_left: f32,
    /// The IMU yaw at reset (the odometry's zero).
    yaw0: Option<f32>,
    /// The heading the command asks for: the integral of the steps' turn rates before
    /// correction, rad.
    desired_yaw: f64,
    /// The commanded torso pose of the last cycle (odometry frame), for diagnostics.
    pub torso: Pose,
}

impl WalkEngine {
    /// `leg_stiffness` (N·m/rad) is the robot's leg motor stiffness, for the compliance
    /// compensation; `model` the robot it plans for (masses, the hip's axis).
    pub fn new(cfg: &WalkConfig, control_dt: f32, leg_stiffness: f32, model: &'static Model) -> WalkEngine {
        let dt = control_dt as f64;
        let horizon = ((cfg.preview_horizon as f64 / dt).round() as usize).max(1);
        let mut e = WalkEngine {
            cfg: cfg.clone(),
            dt,
            preview: Preview::new(dt, cfg.com_height as f64, horizon, cfg.preview_jerk_weight as f64),
            command: WalkCommand::default(),
            plan: FootstepPlan::new(cfg, dt),
            com: [[0.0; 3]; 2],
            start_pose: robot::walk_ready_pose(),
            ticks: 0,
            rest: robot::walk_ready_pose(),
            legs: [leg_joints(Side::Left), leg_joints(Side::Right)],
            refs: [Vec::with_capacity(horizon), Vec::with_capacity(horizon)],
            targets: [0.0; N_JOINTS],
            heading_correction: 0.0,
            leg_stiffness,
            model,
            load_left: 0.5,
            yaw0: None,
            desired_yaw: 0.0,
            torso: Pose::IDENTITY,
        };
        e.reset(&robot::walk_ready_pose());
        e
    }

    /// Starts standing with the feet side by side at the odometry origin, blending from the
    /// robot's `current` joint angles into the engine's posture.
    pub fn reset(&mut self, current: &JointVec) {
        self.plan.reset();
        let mid = self.plan.mid_zmp(&self.plan.feet);
        self.com = [[mid[0], 0.0, 0.0], [mid[1], 0.0, 0.0]];
        self.start_pose = *current;
        self.ticks = 0;
        self.command = WalkCommand::default();
        self.targets = *current;
        self.heading_correction = 0.0;
        self.yaw0 = None;
        self.desired_yaw = 0.0;
    }

    /// Heading hold: the difference between the IMU's heading change and the odometry's becomes
    /// a turn-rate correction of the steps planned next.
    fn update_heading_correction(&mut self, imu: &Imu) {
        let Some(yaw0) = self.yaw0 else { return };
        if !self.cfg.heading_hold {
            self.heading_correction = 0.0;
            return;
        }
        let pi = std::f64::consts::PI;
        let err = ((imu.yaw - yaw0) as f64 - self.desired_yaw + pi).rem_euclid(2.0 * pi) - pi;
        let max = self.cfg.max_omega;
        self.heading_correction = (-self.cfg.heading_gain * err as f32).clamp(-max, max);
    }

    /// The command, clamped to the configured limits.
    pub fn set_command(&mut self, cmd: WalkCommand) {
        let c = &self.cfg;
        let clean = |v: f32| if v.is_finite() { v } else { 0.0 };
        let cmd = WalkCommand {
            vx: clean(cmd.vx).clamp(c.min_vx, c.max_vx),
            vy: clean(cmd.vy).clamp(-c.max_vy, c.max_vy),
            omega: clean(cmd.omega).clamp(-c.max_omega, c.max_omega),
        };
        if cmd != self.command {
            self.command = cmd;
            self.replan();
        }
    }

    pub fn command(&self) -> WalkCommand {
        self.command
    }

    /// True while standing still with no step planned.
    pub fn standing(&self) -> bool {
        self.plan.standing()
    }

    /// Landed foot poses in the odometry frame (left, right).
    pub fn feet(&self) -> PerFoot<Pose2> {
        let [left, right] = self.plan.feet;
        PerFoot::new(left, right)
    }

    /// The pendulum CoM (x, y) in the odometry frame.
    pub fn com(&self) -> [f64; 2] {
        [self.com[0][0], self.com[1][0]]
    }

    /// The last nominal targets.
    pub fn targets(&self) -> &JointVec {
        &self.targets
    }

    /// What the plan is asked for now.
    fn request(&self) -> Request {
        Request {
            command: self.command,
            horizon: self.preview.horizon() + 1,
            ramping: self.ticks < self.plan.ticks_of(self.cfg.pose_ramp as f64),
            heading_correction: self.heading_correction,
        }
    }

    fn replan(&mut self) {
        let req = self.request();
        self.plan.replan(&req);
    }

    /// One control cycle: advances the plan and the pendulum and returns the nominal targets.
    pub fn step(&mut self, imu: &Imu) -> &JointVec {
        if self.yaw0.is_none() {
            self.yaw0 = Some(imu.yaw);
        }
        let ramp = self.plan.ticks_of(self.cfg.pose_ramp as f64);
        // Walking starts once the blend into the posture is done.
        let ramping = self.ticks < ramp;
        if !ramping && self.standing() && !is_zero(&self.command) {
            self.replan();
        }
        let fallback = [self.com[0][0], self.com[1][0]];
        self.plan.fill_refs(&mut self.refs, self.preview.horizon(), fallback);
        for axis in 0..2 {
            self.preview.step(&mut self.com[axis], self.refs[axis].iter().copied());
        }
        // Advance the plan by one tick; the posture is the one at the end of it.
        self.plan.tick();
        let turning = match (self.plan.phases.front(), self.plan.phases.get(1)) {
            (Some(Phase::Swing { speed, .. }), _) | (Some(Phase::Shift { .. }), Some(Phase::Swing { speed, .. })) => {
                speed.omega
            }
            _ => 0.0,
        };
        self.desired_yaw += turning as f64 * self.dt;
        let (feet, lift) = self.plan.current_feet();
        self.load_left = self.load_share();
        self.posture(&feet, lift, imu);
        match self.plan.finish_phase() {
            Some(true) => {
                // A new step begins: steer the steps after it toward the odometry heading.
                self.update_heading_correction(imu);
                self.replan();
            }
            Some(false) => {
                let req = self.request();
                self.plan.extend(&req);
            }
            None => {}
        }
        self.ticks += 1;
        if self.ticks <= ramp {
            let a = self.ticks as f32 / ramp as f32;
            let a = a * a * (3.0 - 2.0 * a);
            for k in 0..N_JOINTS {
                self.targets[k] = self.start_pose[k] + (self.targets[k] - self.start_pose[k]) * a;
            }
        }
        &self.targets
    }

    /// The left foot's share of the weight: all or nothing in single support, else from where
    /// the reference ZMP lies between the feet.
    fn load_share(&self) -> f32 {
        match self.plan.phases.front() {
            Some(Phase::Swing { support, .. }) => {
                if *support == Side::Left {
                    1.0
                } else {
                    0.0
                }
            }
            _ => {
                let feet = &self.plan.feet;
                let (l, r) = (self.plan.zmp_of(Side::Left, &feet[0]), self.plan.zmp_of(Side::Right, &feet[1]));
                let p = [self.refs[0].first().copied().unwrap_or(0.0), self.refs[1].first().copied().unwrap_or(0.0)];
                let d = [l[0] - r[0], l[1] - r[1]];
                let len2 = d[0] * d[0] + d[1] * d[1];
                if len2 < 1e-9 {
                    return 0.5;
                }
                (((p[0] - r[0]) * d[0] + (p[1] - r[1]) * d[1]) / len2).clamp(0.0, 1.0) as f32
            }
        }
    }
}
