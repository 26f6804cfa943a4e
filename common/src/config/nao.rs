//! The simulated robot: physics step, motors, sensors, falls.

use serde::{Deserialize, Serialize};

/// How the arm and head joints are simulated (the legs are always multibody DOFs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointKind {
    /// Reduced coordinates in the one multibody (28 DOFs in all).
    Multibody,
    /// Impulse joints hanging off the torso (the multibody keeps 18 DOFs): 2.4× faster, but with
    /// 4 solver iterations the arm chains converge poorly (an elbow commanded to −1.54 rad stops
    /// at −0.78; 16 iterations reach −1.24), so it is not the default.
    Impulse,
}

/// The NAO-sized biped: physics, motors, sensors, falls (see `env::nao`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NaoConfig {
    /// Physics step, s. 10 ms (2 per control step); see `pushback bench env --task stand` and
    /// docs/humanoid.md for stability and speed at 2, 5, 10 and 20 ms.
    pub physics_dt: f32,
    /// Control step, s: the RoboCup 3D simulator's 20 ms cycle; one env step.
    pub control_dt: f32,
    /// rapier solver iterations per physics step. They are substeps (each recomputes the
    /// multibody mass matrix), so cost is proportional to them: 3 at 10 ms (3.3 ms substeps) holds
    /// the standing robot within 0.7° at 1230 control steps/s; 4 holds 0.4° at 950.
    pub solver_iterations: usize,
    /// Arm and head joints: multibody DOFs or impulse joints (see docs/humanoid.md for the cost
    /// of each).
    pub arm_joints: JointKind,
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
            physics_dt: 0.01,
            control_dt: 0.02,
            solver_iterations: 3,
            arm_joints: JointKind::Multibody,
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
