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

mod posture;
pub mod preview;

use crate::config::{WalkCommand, WalkConfig};
use crate::robot::{self, JointVec, N_JOINTS, joint_index};
use preview::Preview;
use rapier3d::prelude::Pose;
use std::collections::VecDeque;

/// A pose on the ground plane: position (m) and yaw (rad).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl Pose2 {
    pub fn new(x: f64, y: f64, yaw: f64) -> Pose2 {
        Pose2 { x, y, yaw }
    }

    /// `self ⊕ d`: `d` expressed in this pose's frame.
    pub fn then(&self, d: Pose2) -> Pose2 {
        let (s, c) = self.yaw.sin_cos();
        Pose2 { x: self.x + c * d.x - s * d.y, y: self.y + s * d.x + c * d.y, yaw: self.yaw + d.yaw }
    }

    fn lerp(&self, o: &Pose2, t: f64) -> Pose2 {
        Pose2 { x: self.x + (o.x - self.x) * t, y: self.y + (o.y - self.y) * t, yaw: self.yaw + (o.yaw - self.yaw) * t }
    }
}

/// Left (+1, index 0) or right (−1, index 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

impl Side {
    fn sign(self) -> f64 {
        match self {
            Side::Left => 1.0,
            Side::Right => -1.0,
        }
    }

    fn idx(self) -> usize {
        match self {
            Side::Left => 0,
            Side::Right => 1,
        }
    }

    fn other(self) -> Side {
        match self {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// Both feet down; the ZMP moves linearly `from` → `to`.
    Shift { from: [f64; 2], to: [f64; 2], ticks: usize, before_swing: bool },
    /// `support` carries the robot; the other foot travels `from` → `to`.
    Swing { support: Side, from: Pose2, to: Pose2, zmp: [f64; 2], speed: WalkCommand, ticks: usize },
    /// Standing with the ZMP at `at` until the command changes.
    Stand { at: [f64; 2] },
}

impl Phase {
    fn ticks(&self) -> usize {
        match self {
            Phase::Shift { ticks, .. } | Phase::Swing { ticks, .. } => *ticks,
            Phase::Stand { .. } => usize::MAX,
        }
    }

    /// The reference ZMP at local tick `i` (1..=ticks).
    fn zmp_at(&self, i: usize) -> [f64; 2] {
        match *self {
            Phase::Shift { from, to, ticks, .. } => {
                let a = (i as f64 / ticks as f64).min(1.0);
                [from[0] + (to[0] - from[0]) * a, from[1] + (to[1] - from[1]) * a]
            }
            Phase::Swing { zmp, .. } => zmp,
            Phase::Stand { at } => at,
        }
    }
}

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
    plan: VecDeque<Phase>,
    /// Ticks spent in the plan's front phase.
    elapsed: usize,
    /// Landed foot poses (odometry frame), left and right.
    feet: [Pose2; 2],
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
    /// compensation.
    pub fn new(cfg: &WalkConfig, control_dt: f32, leg_stiffness: f32) -> WalkEngine {
        let dt = control_dt as f64;
        let horizon = ((cfg.preview_horizon as f64 / dt).round() as usize).max(1);
        let mut e = WalkEngine {
            cfg: cfg.clone(),
            dt,
            preview: Preview::new(dt, cfg.com_height as f64, horizon, cfg.preview_jerk_weight as f64),
            command: WalkCommand::default(),
            plan: VecDeque::new(),
            elapsed: 0,
            feet: [Pose2::default(); 2],
            com: [[0.0; 3]; 2],
            start_pose: robot::walk_ready_pose(),
            ticks: 0,
            rest: robot::walk_ready_pose(),
            legs: [leg_joints(Side::Left), leg_joints(Side::Right)],
            refs: [Vec::with_capacity(horizon), Vec::with_capacity(horizon)],
            targets: [0.0; N_JOINTS],
            heading_correction: 0.0,
            leg_stiffness,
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
        let w = self.cfg.foot_separation as f64 / 2.0;
        self.feet = [Pose2::new(0.0, w, 0.0), Pose2::new(0.0, -w, 0.0)];
        let mid = self.mid_zmp(&self.feet);
        self.com = [[mid[0], 0.0, 0.0], [mid[1], 0.0, 0.0]];
        self.plan.clear();
        self.plan.push_back(Phase::Stand { at: mid });
        self.elapsed = 0;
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
        matches!(self.plan.front(), Some(Phase::Stand { .. })) && self.plan.len() == 1
    }

    /// Landed foot poses in the odometry frame (left, right).
    pub fn feet(&self) -> [Pose2; 2] {
        self.feet
    }

    /// The pendulum CoM (x, y) in the odometry frame.
    pub fn com(&self) -> [f64; 2] {
        [self.com[0][0], self.com[1][0]]
    }

    /// The last nominal targets.
    pub fn targets(&self) -> &JointVec {
        &self.targets
    }

    fn ticks_of(&self, seconds: f64) -> usize {
        ((seconds / self.dt).round() as usize).max(1)
    }

    fn walking_requested(&self) -> bool {
        !is_zero(&self.command)
    }

    fn zmp_of(&self, side: Side, foot: &Pose2) -> [f64; 2] {
        let p = foot.then(Pose2::new(self.cfg.zmp_offset_x as f64, -side.sign() * self.cfg.zmp_inset_y as f64, 0.0));
        [p.x, p.y]
    }

    fn mid_zmp(&self, feet: &[Pose2; 2]) -> [f64; 2] {
        let a = feet[0].then(Pose2::new(self.cfg.zmp_offset_x as f64, 0.0, 0.0));
        let b = feet[1].then(Pose2::new(self.cfg.zmp_offset_x as f64, 0.0, 0.0));
        [(a.x + b.x) / 2.0, (a.y + b.y) / 2.0]
    }

    /// Where the `swing` foot lands when the support foot stands at `s`, walking `c` for one
    /// step (`None`: side by side, the stop step).
    fn landing(&self, swing: Side, s: &Pose2, c: Option<WalkCommand>) -> Pose2 {
        let w = self.cfg.foot_separation as f64 / 2.0;
        let sign = swing.sign();
        let centre = s.then(Pose2::new(0.0, sign * w, 0.0));
        let Some(c) = c else {
            return centre.then(Pose2::new(0.0, sign * w, 0.0));
        };
        let t = self.cfg.step_period as f64;
        let dy = if c.vy as f64 * sign > 0.0 { 2.0 * c.vy as f64 * t } else { 0.0 };
        let dyaw = if c.omega as f64 * sign > 0.0 { 2.0 * c.omega as f64 * t } else { 0.0 };
        centre.then(Pose2::new(c.vx as f64 * t, dy, dyaw)).then(Pose2::new(0.0, sign * w, 0.0))
    }

    /// Rebuilds every phase not yet started (a started swing keeps its landing; a started shift
    /// keeps the swing it leads into).
    fn replan(&mut self) {
        let keep = match (self.plan.front(), self.plan.get(1)) {
            (Some(Phase::Shift { before_swing: true, .. }), Some(Phase::Swing { .. })) => 2,
            (Some(Phase::Stand { .. }), _) | (None, _) => 0,
            _ => 1,
        };
        if keep == 0 {
            self.elapsed = 0;
        }
        self.plan.truncate(keep);
        self.extend();
    }

    /// The state once the whole plan has run: feet, ZMP, the next support foot (`None` when
    /// standing) and the speed of the last planned step.
    fn end_state(&self) -> ([Pose2; 2], [f64; 2], Option<Side>, WalkCommand) {
        let mut feet = self.feet;
        let mut zmp = self.mid_zmp(&feet);
        let mut support = None;
        let mut speed = WalkCommand::default();
        for p in &self.plan {
            match *p {
                Phase::Shift { to, before_swing, .. } => {
                    zmp = to;
                    if !before_swing {
                        support = None;
                        speed = WalkCommand::default();
                    }
                }
                Phase::Swing { support: s, to, speed: v, .. } => {
                    feet[s.other().idx()] = to;
                    support = Some(s.other());
                    speed = v;
                }
                Phase::Stand { at } => zmp = at,
            }
        }
        (feet, zmp, support, speed)
    }

    /// Appends phases until the plan covers the preview horizon or ends standing. Each step's
    /// speed moves toward the command within the acceleration limits; a zero command decelerates,
    /// closes the feet and shifts the weight back to the middle.
    fn extend(&mut self) {
        if matches!(self.plan.back(), Some(Phase::Stand { .. })) {
            return;
        }
        let (mut feet, mut zmp, mut support, mut speed) = self.end_state();
        let t = self.cfg.step_period as f64;
        let ds = self.ticks_of(t * self.cfg.double_support_ratio as f64);
        let ss = self.ticks_of(t * (1.0 - self.cfg.double_support_ratio as f64));
        let start_stop = self.ticks_of(self.cfg.start_stop_duration as f64);
        let mut covered: usize =
            self.plan.iter().map(|p| p.ticks()).fold(0usize, |a, b| a.saturating_add(b)).saturating_sub(self.elapsed);
        let horizon = self.preview.horizon() + 1;
        let ramping = self.ticks < self.ticks_of(self.cfg.pose_ramp as f64);
        let target = if ramping && support.is_none() { WalkCommand::default() } else { self.command };
        let dv = self.cfg.max_acceleration * t as f32;
        let dw = self.cfg.max_angular_acceleration * t as f32;
        let toward = |from: f32, to: f32, d: f32| from + (to - from).clamp(-d, d);
        while covered < horizon {
            let next = WalkCommand {
                vx: toward(speed.vx, target.vx, dv),
                vy: toward(speed.vy, target.vy, dv),
                omega: toward(speed.omega, target.omega, dw),
            };
            let moving = next.vx.abs() > 1e-4 || next.vy.abs() > 1e-4 || next.omega.abs() > 1e-4;
            let Some(s) = support.filter(|_| moving || !is_zero(&target)).or_else(|| {
                // Starting: the first swing goes toward the sideways or turning motion.
                moving.then_some(if next.vy < 0.0 || (next.vy == 0.0 && next.omega < 0.0) {
                    Side::Left
                } else {
                    Side::Right
                })
            }) else {
                // Stopped: close the feet if a step left them apart, then back to the middle.
                if let Some(s) = support {
                    let swing = s.other();
                    let to = self.landing(swing, &feet[s.idx()], None);
                    let from = feet[swing.idx()];
                    if (to.x - from.x).hypot(to.y - from.y) + (to.yaw - from.yaw).abs() > 1e-3 {
                        let z = self.zmp_of(s, &feet[s.idx()]);
                        self.plan.push_back(Phase::Shift { from: zmp, to: z, ticks: ds, before_swing: true });
                        self.plan.push_back(Phase::Swing { support: s, from, to, zmp: z, speed: next, ticks: ss });
                        feet[swing.idx()] = to;
                        zmp = z;
                    }
                    let mid = self.mid_zmp(&feet);
                    self.plan.push_back(Phase::Shift { from: zmp, to: mid, ticks: start_stop, before_swing: false });
                    zmp = mid;
                }
                self.plan.push_back(Phase::Stand { at: zmp });
                return;
            };
            let shift = if support.is_none() { start_stop } else { ds };
            let z = self.zmp_of(s, &feet[s.idx()]);
            self.plan.push_back(Phase::Shift { from: zmp, to: z, ticks: shift, before_swing: true });
            let swing = s.other();
            let mut step = next;
            step.omega += self.heading_correction;
            let to = self.landing(swing, &feet[s.idx()], Some(step));
            self.plan.push_back(Phase::Swing {
                support: s,
                from: feet[swing.idx()],
                to,
                zmp: z,
                speed: next,
                ticks: ss,
            });
            covered += shift + ss;
            feet[swing.idx()] = to;
            zmp = z;
            support = Some(swing);
            speed = next;
        }
    }

    /// The reference ZMP for the next `horizon` ticks. A phase occupies local ticks 1..=ticks;
    /// `elapsed` of the front phase are done.
    fn fill_refs(&mut self) {
        let n = self.preview.horizon();
        let [rx, ry] = &mut self.refs;
        rx.clear();
        ry.clear();
        let mut local = self.elapsed + 1;
        let mut phases = self.plan.iter();
        let mut cur = phases.next();
        while rx.len() < n {
            let Some(p) = cur else { break };
            if local > p.ticks() {
                local -= p.ticks();
                cur = phases.next();
                continue;
            }
            let z = p.zmp_at(local);
            rx.push(z[0]);
            ry.push(z[1]);
            local += 1;
        }
        // A plan ends standing or covers the horizon; pad defensively with the last value.
        while rx.len() < n {
            let (x, y) = (*rx.last().unwrap_or(&self.com[0][0]), *ry.last().unwrap_or(&self.com[1][0]));
            rx.push(x);
            ry.push(y);
        }
    }

    /// Foot poses now (the swing foot in flight) and each foot's lift above the ground.
    fn current_feet(&self) -> ([Pose2; 2], [f64; 2]) {
        let mut feet = self.feet;
        let mut lift = [0.0; 2];
        if let Some(Phase::Swing { support, from, to, ticks, .. }) = self.plan.front() {
            let s = (self.elapsed as f64 / *ticks as f64).clamp(0.0, 1.0);
            let h = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
            let i = support.other().idx();
            feet[i] = from.lerp(to, h);
            lift[i] = self.cfg.step_height as f64 * (1.0 - (std::f64::consts::TAU * s).cos()) / 2.0;
        }
        (feet, lift)
    }

    /// One control cycle: advances the plan and the pendulum and returns the nominal targets.
    pub fn step(&mut self, imu: &Imu) -> &JointVec {
        if self.yaw0.is_none() {
            self.yaw0 = Some(imu.yaw);
        }
        let ramp = self.ticks_of(self.cfg.pose_ramp as f64);
        // Walking starts once the blend into the posture is done.
        let ramping = self.ticks < ramp;
        if !ramping && self.standing() && self.walking_requested() {
            self.replan();
        }
        self.fill_refs();
        for axis in 0..2 {
            self.preview.step(&mut self.com[axis], self.refs[axis].iter().copied());
        }
        // Advance the plan by one tick; the posture is the one at the end of it.
        self.elapsed += 1;
        let turning = match (self.plan.front(), self.plan.get(1)) {
            (Some(Phase::Swing { speed, .. }), _) | (Some(Phase::Shift { .. }), Some(Phase::Swing { speed, .. })) => {
                speed.omega
            }
            _ => 0.0,
        };
        self.desired_yaw += turning as f64 * self.dt;
        let (feet, lift) = self.current_feet();
        self.load_left = self.load_share();
        self.posture(&feet, lift, imu);
        if let Some(front) = self.plan.front().copied()
            && self.elapsed >= front.ticks()
        {
            if let Phase::Swing { support, to, .. } = front {
                self.feet[support.other().idx()] = to;
            }
            self.plan.pop_front();
            self.elapsed = 0;
            if self.plan.is_empty() {
                let mid = self.mid_zmp(&self.feet);
                self.plan.push_back(Phase::Stand { at: mid });
            }
            if matches!(self.plan.front(), Some(Phase::Shift { before_swing: true, .. })) {
                // A new step begins: steer the steps after it toward the odometry heading.
                self.update_heading_correction(imu);
                self.replan();
            } else {
                self.extend();
            }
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
        match self.plan.front() {
            Some(Phase::Swing { support, .. }) => {
                if *support == Side::Left {
                    1.0
                } else {
                    0.0
                }
            }
            _ => {
                let (l, r) = (self.zmp_of(Side::Left, &self.feet[0]), self.zmp_of(Side::Right, &self.feet[1]));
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

fn is_zero(c: &WalkCommand) -> bool {
    c.vx.abs() <= 1e-4 && c.vy.abs() <= 1e-4 && c.omega.abs() <= 1e-4
}
