//! The simulated robot: physics step, motors, sensors, falls.

use super::ConfigError;
use super::checks::*;
pub use crate::robot::Profile;
use serde::{Deserialize, Serialize};

/// How much of each arm is simulated (the legs always have all 12 DOFs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ArmModel {
    /// Four DOFs per arm (shoulder pitch and roll, elbow yaw and roll) in the one multibody.
    Full,
    /// The shoulder pitch only (what the walking engine swings); the upper and lower arm are one
    /// rigid body bent at the reset pose's shoulder roll and elbow angles.
    Swing,
    /// Welded to the torso at the reset pose: no arm DOF.
    Rigid,
}

/// Whether the head's two joints are simulated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HeadModel {
    /// Head yaw and pitch as multibody DOFs.
    Jointed,
    /// Neck and head welded to the torso at the reset pose (no observation reads them).
    Rigid,
}

/// How a joint's PD motor is integrated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MotorKind {
    /// rapier's force-based motor constraint, solved with the contacts, torque-limited.
    Constraint,
    /// An implicit joint spring to the target and implicit joint damping in the multibody's
    /// mass matrix: no constraint to solve, but no torque limit either.
    Implicit,
}

/// The NAO-sized biped: physics, motors, sensors, falls (see `env::nao`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NaoConfig {
    /// Which NAO: `simspark` (the RoboCup simulator's, the paper's robot) or `nao-v5` (the real
    /// robot's masses, per-joint efforts and speed limits, which replace the torque and speed
    /// limits below, and one HipYawPitch for both legs; `robot::profile`, docs/humanoid.md).
    #[serde(skip_serializing_if = "Profile::is_simspark")]
    pub profile: Profile,
    /// Physics step, s. 20 ms: one per control step (`pushback bench env --task stand --sweep`
    /// and docs/humanoid.md compare 10 and 20 ms with their iterations).
    pub physics_dt: f32,
    /// Control step, s: the RoboCup 3D simulator's 20 ms cycle; one env step.
    pub control_dt: f32,
    /// rapier solver iterations per physics step. They are substeps (each recomputes the
    /// multibody mass matrix), so cost is proportional to them: 5 at 20 ms (4 ms substeps) with
    /// the reduced arms, the welded head and 0.01 kg·m² armature holds the standing robot within
    /// 0.2° and leaks less momentum than v1's 10 ms × 3 (docs/humanoid.md).
    pub solver_iterations: usize,
    /// Projected Gauss-Seidel sweeps per substep (rapier's `num_internal_pgs_iterations`):
    /// contact and motor constraints converge further without another mass matrix.
    pub pgs_iterations: usize,
    /// Simulated arm DOFs: 4 per arm, the shoulder pitch only, or none.
    pub arms: ArmModel,
    /// Head joints simulated or welded.
    pub head: HeadModel,
    /// Motor integration (constraint or implicit spring-damper).
    pub motor: MotorKind,
    /// Reflected rotor inertia added to every simulated joint's DOF, kg·m² (MuJoCo's `armature`).
    /// 0.01 is a few times the NAO's estimate (rotor ≈ 8·10⁻⁸ kg·m² × 130–201² gearing ≈
    /// 1.4–3.2·10⁻³); below it the 20 ms step leaks more momentum than v1 (docs/humanoid.md).
    pub armature: f32,
    /// Coulomb friction of the robot and the ground (combined by rapier's average rule).
    pub friction: f32,
    /// Leg motor stiffness, N·m/rad (ForceBased: torque = k (target − θ) − d θ̇).
    pub leg_stiffness: f32,
    /// Leg motor damping, N·m·s/rad.
    pub leg_damping: f32,
    /// Leg motor torque limit, N·m.
    pub leg_torque_limit: f32,
    /// Arm and head motor stiffness, N·m/rad.
    pub arm_stiffness: f32,
    /// Arm and head motor damping, N·m·s/rad.
    pub arm_damping: f32,
    /// Arm and head motor torque limit, N·m.
    pub arm_torque_limit: f32,
    /// Joint speed limit, deg/s (RoboCup 3D: 351.77): targets move toward commands at most this fast.
    pub max_joint_speed_deg: f32,
    /// A fall: the torso origin below this height, m.
    pub fall_height: f32,
    /// A fall: the torso's up axis tilted more than this from vertical, degrees.
    pub fall_tilt_deg: f32,
    /// Uniform noise on the initial joint angles, ± degrees.
    pub reset_noise_deg: f32,
    /// Multiplier of the per-sensor Gaussian noise scales (gyro 0.01 rad/s, accelerometer
    /// 0.05 m/s², foot force 0.1 N, centre of pressure 1 mm, joints 1 mrad, CoM height 1 mm);
    /// 0 turns noise off.
    pub sensor_noise: f32,
}

impl Default for NaoConfig {
    fn default() -> Self {
        NaoConfig {
            profile: Profile::Simspark,
            physics_dt: 0.02,
            control_dt: 0.02,
            solver_iterations: 5,
            pgs_iterations: 1,
            arms: ArmModel::Swing,
            head: HeadModel::Rigid,
            motor: MotorKind::Constraint,
            armature: 0.01,
            friction: 1.0,
            leg_stiffness: 60.0,
            leg_damping: 1.5,
            leg_torque_limit: 10.0,
            arm_stiffness: 20.0,
            arm_damping: 0.5,
            arm_torque_limit: 4.0,
            max_joint_speed_deg: 351.77,
            fall_height: 0.2,
            fall_tilt_deg: 50.0,
            reset_noise_deg: 0.5,
            sensor_noise: 0.0,
        }
    }
}

impl NaoConfig {
    /// The robot model of `DYNAMICS_VERSION` 1, before the simulator-speed work: all 22 joints
    /// simulated, 10 ms physics steps with 3 solver iterations, motor constraints, no armature.
    /// Benchmarks and the momentum test compare against it.
    pub fn dynamics_v1() -> NaoConfig {
        NaoConfig {
            physics_dt: 0.01,
            solver_iterations: 3,
            pgs_iterations: 1,
            arms: ArmModel::Full,
            head: HeadModel::Jointed,
            motor: MotorKind::Constraint,
            armature: 0.0,
            ..NaoConfig::default()
        }
    }
}

impl NaoConfig {
    pub fn validate(&self, at: &str) -> Result<(), ConfigError> {
        steps_divide(at, self.physics_dt, self.control_dt)?;
        at_least_one(at, "solver_iterations", self.solver_iterations as u64)?;
        at_least_one(at, "pgs_iterations", self.pgs_iterations as u64)?;
        for (key, x) in [
            ("armature", self.armature),
            ("friction", self.friction),
            ("leg_stiffness", self.leg_stiffness),
            ("leg_damping", self.leg_damping),
            ("arm_stiffness", self.arm_stiffness),
            ("arm_damping", self.arm_damping),
            ("reset_noise_deg", self.reset_noise_deg),
            ("sensor_noise", self.sensor_noise),
        ] {
            non_negative(at, key, x.into())?;
        }
        for (key, x) in [
            ("leg_torque_limit", self.leg_torque_limit),
            ("arm_torque_limit", self.arm_torque_limit),
            ("max_joint_speed_deg", self.max_joint_speed_deg),
            ("fall_height", self.fall_height),
        ] {
            positive(at, key, x.into())?;
        }
        positive(at, "fall_tilt_deg", self.fall_tilt_deg.into())?;
        within(at, "fall_tilt_deg", self.fall_tilt_deg.into(), 0.0, 180.0)
    }
}
