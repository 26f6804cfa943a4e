//! One config type for every humanoid task (`stand`, `walk` and the paper's `jpl`, `wsc`,
//! `ranp`, `ras`, `rau`); each task has its own table (`[env.ras]`, …) filled from its preset.

use super::ConfigError;
use super::checks::*;
use super::{PushConfig, PushDirection, WalkCommand, WalkConfig};
use crate::task::Task;
use serde::{Deserialize, Serialize};

/// The pose an episode starts in, and the stance's nominal targets when the robot does not walk.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialPose {
    /// Legs almost straight (`crate::robot::standing_pose`).
    Standing,
    /// The walking engine's standing posture, knees bent (`crate::robot::walk_ready_pose`).
    WalkReady,
}

/// A named set of leg joints the policy moves (both legs; per leg in this order).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointSet {
    /// Ankle strategy, 4: left ankle pitch, roll, right ankle pitch, roll.
    Ankle,
    /// Hip strategy, 10: per leg (left, then right) hip yaw, hip roll, hip pitch, ankle pitch,
    /// ankle roll.
    Hip,
    /// The hips alone, 6: per leg hip yaw, roll, pitch (the action-space study).
    Hips,
    /// Every leg joint, 12: per leg hip yaw, roll, pitch, knee pitch, ankle pitch, roll.
    Legs,
}

/// One leg joint; an action moves the left and the right leg's copy separately.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LegJoint {
    HipYaw,
    HipRoll,
    HipPitch,
    KneePitch,
    AnklePitch,
    AnkleRoll,
}

impl LegJoint {
    /// The joint's name without its side (`crate::robot::JOINTS` prefixes `l_`/`r_`).
    pub fn name(self) -> &'static str {
        match self {
            LegJoint::HipYaw => "hip_yaw",
            LegJoint::HipRoll => "hip_roll",
            LegJoint::HipPitch => "hip_pitch",
            LegJoint::KneePitch => "knee_pitch",
            LegJoint::AnklePitch => "ankle_pitch",
            LegJoint::AnkleRoll => "ankle_roll",
        }
    }

    /// Rolls and yaws of the right leg mirror the left's range.
    pub fn mirrored(self) -> bool {
        matches!(self, LegJoint::HipYaw | LegJoint::HipRoll | LegJoint::AnkleRoll)
    }
}

/// Which joints the policy moves: a named set (`joints = "hip"`) or a list of leg joints
/// (`joints = ["hip_roll", "ankle_roll"]`), each actuated on both legs, left leg first.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ActionJoints {
    Set(JointSet),
    List(Vec<LegJoint>),
}

impl ActionJoints {
    pub const ANKLE: ActionJoints = ActionJoints::Set(JointSet::Ankle);
    pub const HIP: ActionJoints = ActionJoints::Set(JointSet::Hip);

    /// The joints of one leg, in action order.
    pub fn per_leg(&self) -> Vec<LegJoint> {
        use LegJoint::*;
        match self {
            ActionJoints::Set(JointSet::Ankle) => vec![AnklePitch, AnkleRoll],
            ActionJoints::Set(JointSet::Hip) => vec![HipYaw, HipRoll, HipPitch, AnklePitch, AnkleRoll],
            ActionJoints::Set(JointSet::Hips) => vec![HipYaw, HipRoll, HipPitch],
            ActionJoints::Set(JointSet::Legs) => vec![HipYaw, HipRoll, HipPitch, KneePitch, AnklePitch, AnkleRoll],
            ActionJoints::List(list) => list.clone(),
        }
    }
}

/// How an action ŷ ∈ [−1, 1] becomes a joint target (paper eq. 1 and eq. 3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActionMapping {
    /// Eq. 1: θ = θmin + (ŷ + 1)(θmax − θmin)/2, the range an absolute joint range.
    Absolute,
    /// Eq. 3: θ = θnominal + θmin + (ŷ + 1)(θmax − θmin)/2, the range a residual's range around
    /// the walking engine's (or the stance's) target.
    Residual,
}

/// [θmin, θmax] per actuated joint, rad, for the left leg; the right leg mirrors the roll and
/// yaw ranges ([a, b] → [−b, −a]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JointRanges {
    pub hip_yaw: [f32; 2],
    pub hip_roll: [f32; 2],
    pub hip_pitch: [f32; 2],
    pub ankle_pitch: [f32; 2],
    pub ankle_roll: [f32; 2],
    /// Used only by joint sets with the knee; left out of the TOML at its default, so configs
    /// (and spec hashes) from before it are unchanged.
    #[serde(skip_serializing_if = "is_default_knee")]
    pub knee_pitch: [f32; 2],
}

const KNEE_RESIDUAL: [f32; 2] = [-0.25, 0.25];

fn is_default_knee(r: &[f32; 2]) -> bool {
    *r == KNEE_RESIDUAL
}

impl JointRanges {
    /// Residual ranges: ±0.1 hip yaw, ±0.15 hip roll, ±0.25 hip pitch, ±0.25 ankle pitch, ±0.25
    /// ankle roll, ±0.25 knee pitch (rad). ŷ = 0 leaves the nominal target unchanged.
    pub fn residual() -> JointRanges {
        JointRanges {
            hip_yaw: [-0.1, 0.1],
            hip_roll: [-0.15, 0.15],
            hip_pitch: [-0.25, 0.25],
            ankle_pitch: [-0.25, 0.25],
            ankle_roll: [-0.25, 0.25],
            knee_pitch: KNEE_RESIDUAL,
        }
    }

    /// JPL's absolute ankle ranges: pitch [−0.35, 0.25], roll [−0.25, 0.25] rad, centred on the
    /// standing pose's ankles (−0.05, 0), so ŷ = 0 stands; the joints' full ranges would start
    /// every episode 7° off balance.
    pub fn absolute_ankles() -> JointRanges {
        JointRanges { ankle_pitch: [-0.35, 0.25], ankle_roll: [-0.25, 0.25], ..JointRanges::residual() }
    }
}

impl Default for JointRanges {
    fn default() -> Self {
        JointRanges::residual()
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActionConfig {
    pub joints: ActionJoints,
    pub mapping: ActionMapping,
    pub ranges: JointRanges,
}

impl Default for ActionConfig {
    fn default() -> Self {
        ActionConfig { joints: ActionJoints::ANKLE, mapping: ActionMapping::Residual, ranges: JointRanges::residual() }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RewardKind {
    /// Eq. 2: `factor` each step alive, 0 at the fall.
    Survival,
    /// RAS/RAU: `factor` · Σᵢ exp(−cᵢ (xᵢ − x₀ᵢ)²) over CoM height, torso angular velocity (3)
    /// and torso acceleration (3); 0 at the fall.
    Physics,
}

/// One term exp(−c (x − x₀)²) of the physics reward.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardTerm {
    /// x₀, in the quantity's unit.
    pub target: f32,
    /// c, in 1/unit²: the term is e⁻¹ at |x − x₀| = 1/√c.
    pub c: f32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    pub kind: RewardKind,
    /// R_factor.
    pub factor: f32,
    /// CoM height, m: x₀ 0.26 (the walking posture), c 2500 (e⁻¹ at 2 cm).
    pub com_height: RewardTerm,
    /// Torso angular velocity x, y, z, rad/s: x₀ 0, c 1 (e⁻¹ at 1 rad/s).
    pub gyro: [RewardTerm; 3],
    /// Torso proper acceleration x, y, z, m/s²: x₀ (0, 0, 9.81), c 0.1 (e⁻¹ at 3.2 m/s²).
    pub acc: [RewardTerm; 3],
    /// Walking tasks: the whole reward is paid in proportion to walking at the commanded speed.
    pub speed_gate: SpeedGate,
}

/// The reward's factor exp(−c (v̄ − v_cmd)²), v̄ the torso's forward speed averaged over a gait
/// cycle: a policy that stops walking (or dodges the push by stepping back) earns less than one
/// that walks at the commanded speed, however stable standing is.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedGate {
    /// c, in (s/m)²: 0 turns the gate off; 100 pays e⁻¹ at 0.1 m/s off the command and
    /// e⁻⁶·²⁵ ≈ 0.002 standing still at 0.25 m/s.
    pub c: f32,
    /// Time constant of the speed's moving average, s (0.4: one gait cycle of two steps).
    pub window_s: f32,
}

impl SpeedGate {
    pub const OFF: SpeedGate = SpeedGate { c: 0.0, window_s: 0.4 };
    /// The walking tasks' gate.
    pub const WALK: SpeedGate = SpeedGate { c: 100.0, window_s: 0.4 };
}

impl Default for RewardConfig {
    fn default() -> Self {
        let t = |target, c| RewardTerm { target, c };
        RewardConfig {
            kind: RewardKind::Survival,
            factor: 1.0,
            com_height: t(0.26, 2500.0),
            gyro: [t(0.0, 1.0), t(0.0, 1.0), t(0.0, 1.0)],
            acc: [t(0.0, 0.1), t(0.0, 0.1), t(9.81, 0.1)],
            speed_gate: SpeedGate::OFF,
        }
    }
}

/// A humanoid task: what drives the nominal targets, what the policy moves and how, what it is
/// paid, the pushes and the time limit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HumanoidConfig {
    /// The walking engine drives the nominal targets (else the stance `pose`).
    pub walk: bool,
    pub pose: InitialPose,
    /// The command walked from the start (walking tasks).
    pub command: WalkCommand,
    pub engine: WalkConfig,
    pub action: ActionConfig,
    pub reward: RewardConfig,
    pub push: PushConfig,
    /// Truncation after this many control steps (returns bootstrap from the last state).
    pub time_limit_steps: u32,
}

impl Default for HumanoidConfig {
    fn default() -> Self {
        HumanoidConfig::preset(Task::Stand)
    }
}

impl HumanoidConfig {
    /// The preset of a humanoid `task` (cart-pole gets the stand preset; it never reads it).
    pub fn preset(task: Task) -> HumanoidConfig {
        let pushed = |direction| PushConfig { enabled: true, direction, ..PushConfig::default() };
        let base = HumanoidConfig {
            walk: false,
            pose: InitialPose::Standing,
            command: WalkCommand { vx: 0.25, vy: 0.0, omega: 0.0 },
            engine: WalkConfig::default(),
            action: ActionConfig::default(),
            reward: RewardConfig::default(),
            push: PushConfig::default(),
            time_limit_steps: 3000,
        };
        let hip = ActionConfig { joints: ActionJoints::HIP, ..ActionConfig::default() };
        let physics = RewardConfig { kind: RewardKind::Physics, ..RewardConfig::default() };
        match task {
            Task::Cartpole | Task::Stand => base,
            Task::Walk => HumanoidConfig { walk: true, pose: InitialPose::WalkReady, time_limit_steps: 15_000, ..base },
            Task::Jpl => HumanoidConfig {
                action: ActionConfig {
                    joints: ActionJoints::ANKLE,
                    mapping: ActionMapping::Absolute,
                    ranges: JointRanges::absolute_ankles(),
                },
                push: pushed(PushDirection::Back),
                ..base
            },
            Task::Wsc => HumanoidConfig { pose: InitialPose::WalkReady, push: pushed(PushDirection::Back), ..base },
            Task::Ranp | Task::Ras | Task::Rau => HumanoidConfig {
                walk: true,
                pose: InitialPose::WalkReady,
                action: hip,
                reward: RewardConfig {
                    speed_gate: SpeedGate::WALK,
                    ..if task == Task::Ranp { RewardConfig::default() } else { physics }
                },
                push: pushed(if task == Task::Rau { PushDirection::Uniform } else { PushDirection::Back }),
                ..base
            },
        }
    }
}

impl HumanoidConfig {
    /// `at` is the task's table, e.g. `env.ras`.
    pub fn validate(&self, at: &str) -> Result<(), ConfigError> {
        self.command.validate(&field(at, "command"))?;
        self.engine.validate(&field(at, "engine"))?;
        let ranges = field(at, "action.ranges");
        let r = &self.action.ranges;
        for (key, x) in [
            ("hip_yaw", r.hip_yaw),
            ("hip_roll", r.hip_roll),
            ("hip_pitch", r.hip_pitch),
            ("ankle_pitch", r.ankle_pitch),
            ("ankle_roll", r.ankle_roll),
            ("knee_pitch", r.knee_pitch),
        ] {
            range(&ranges, key, x)?;
        }
        let joints = self.action.joints.per_leg();
        if joints.is_empty() {
            return Err(ConfigError {
                field: field(at, "action.joints"),
                reason: "is empty: the policy must move at least one leg joint".into(),
            });
        }
        if let Some(j) = joints.iter().enumerate().find_map(|(i, j)| joints[..i].contains(j).then_some(j)) {
            return Err(ConfigError { field: field(at, "action.joints"), reason: format!("lists {} twice", j.name()) });
        }
        self.reward.validate(&field(at, "reward"))?;
        self.push.validate(&field(at, "push"))?;
        at_least_one(at, "time_limit_steps", self.time_limit_steps.into())
    }
}

impl RewardConfig {
    fn validate(&self, at: &str) -> Result<(), ConfigError> {
        // Bounded per-step rewards: the wire's |reward| bound must never refuse a valid env.
        within(at, "factor", self.factor.into(), 0.0, 1e4)?;
        let term = |key: &str, t: RewardTerm| {
            finite(at, &format!("{key}.target"), t.target.into())?;
            non_negative(at, &format!("{key}.c"), t.c.into())
        };
        term("com_height", self.com_height)?;
        for (i, t) in self.gyro.iter().enumerate() {
            term(&format!("gyro[{i}]"), *t)?;
        }
        for (i, t) in self.acc.iter().enumerate() {
            term(&format!("acc[{i}]"), *t)?;
        }
        non_negative(at, "speed_gate.c", self.speed_gate.c.into())?;
        positive(at, "speed_gate.window_s", self.speed_gate.window_s.into())
    }
}
