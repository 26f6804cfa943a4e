//! Which NAO the tables describe (`[env.nao] profile`). Both profiles share the geometry, the
//! collision shapes and the joint ranges; they differ in masses and motors:
//!
//! - `simspark`: the RoboCup 3D simulator's NAO, as the paper's robot — its masses
//!   ([`BODIES`]), one torque limit for the legs and one for the arms and head, one speed limit
//!   for all joints (`NaoConfig`), and an independent vertical hip yaw per leg.
//! - `nao-v5`: the real robot as Aldebaran's NAO V5 model gives it (the URDF of ROS's
//!   `nao_description`, `urdf/naoV50_generated_urdf/nao.urdf`): its link masses (5.305 kg in all),
//!   each joint's effort and speed limit, and the HipYawPitch: one motor for both legs, turning
//!   each hip about an axis tilted 45° between y and z (left (0, 1, −1)/√2, right (0, 1, 1)/√2),
//!   −65.62..42.44°. The right leg's joint follows the left's target (`Model::coupled_hip`).
//!
//! Under `nao-v5` the `*_hip_yaw` joints (names, observations and actions keep that name) are
//! the HipYawPitch; at 0 both profiles' legs are the same chain.

use super::{BODIES, BodyDef, JOINTS, JointDef, L_HIP_YAW, N_BODIES, N_JOINTS, R_HIP_YAW};
use serde::{Deserialize, Serialize};

/// The robot's profile, by name.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Profile {
    #[default]
    Simspark,
    NaoV5,
}

impl Profile {
    pub fn model(self) -> &'static Model {
        match self {
            Profile::Simspark => &SIMSPARK,
            Profile::NaoV5 => &NAO_V5,
        }
    }

    pub fn is_simspark(&self) -> bool {
        *self == Profile::Simspark
    }
}

/// One joint's motor limits from the robot's data sheet.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorLimits {
    /// Torque limit, N·m.
    pub effort: f32,
    /// Speed limit, rad/s.
    pub speed: f32,
}

/// The robot of one profile: its body and joint tables and its motors.
#[derive(Clone, Debug)]
pub struct Model {
    pub bodies: [BodyDef; N_BODIES],
    pub joints: [JointDef; N_JOINTS],
    /// Per joint, the limits that replace the config's `*_torque_limit` and
    /// `max_joint_speed_deg`; `None`: the config's apply.
    pub motors: Option<[MotorLimits; N_JOINTS]>,
    /// One motor drives both `*_hip_yaw` joints: the right follows the left's target.
    pub coupled_hip: bool,
}

impl Model {
    /// Total mass, kg.
    pub fn mass(&self) -> f32 {
        self.bodies.iter().map(|b| b.mass).sum()
    }

    /// Joint `k`'s range, rad.
    pub fn range(&self, k: usize) -> [f32; 2] {
        [self.joints[k].min_deg.to_radians(), self.joints[k].max_deg.to_radians()]
    }
}

pub const SIMSPARK: Model = Model { bodies: BODIES, joints: JOINTS, motors: None, coupled_hip: false };

pub const NAO_V5: Model = nao_v5();

/// The HipYawPitch's axis component (1/√2).
const TILT: f32 = std::f32::consts::FRAC_1_SQRT_2;

const fn nao_v5() -> Model {
    let mut bodies = BODIES;
    // Torso, neck, head; per arm shoulder, upper arm (bicep), elbow, lower arm (forearm 0.07761
    // and hand 0.18533, one body here); per leg pelvis, hip, thigh, tibia, ankle, foot.
    let masses: [f32; N_BODIES] = [
        1.04956, 0.07842, 0.60533, 0.09304, 0.15777, 0.06483, 0.26294, 0.09304, 0.15777, 0.06483, 0.26294, 0.06981,
        0.14053, 0.38968, 0.30142, 0.13416, 0.17184, 0.06981, 0.14053, 0.38968, 0.30142, 0.13416, 0.17184,
    ];
    let mut b = 0;
    while b < N_BODIES {
        bodies[b].mass = masses[b];
        b += 1;
    }
    let mut joints = JOINTS;
    // The hip yaws become the HipYawPitch.
    joints[L_HIP_YAW].axis = [0.0, TILT, -TILT];
    joints[R_HIP_YAW].axis = [0.0, TILT, TILT];
    joints[L_HIP_YAW].min_deg = -65.62;
    joints[L_HIP_YAW].max_deg = 42.44;
    joints[R_HIP_YAW].min_deg = -65.62;
    joints[R_HIP_YAW].max_deg = 42.44;
    // (effort N·m, speed rad/s): yaw and roll joints 3.348 at 4.16174, pitch joints 3.023 at
    // 6.40239 (the right leg's 3.0226 rounded to the left's).
    let roll = MotorLimits { effort: 3.348, speed: 4.16174 };
    let pitch = MotorLimits { effort: 3.023, speed: 6.40239 };
    let leg = [roll, roll, pitch, pitch, pitch, roll];
    let arm = [
        MotorLimits { effort: 1.329, speed: 8.26797 },  // shoulder pitch
        MotorLimits { effort: 1.7835, speed: 7.19407 }, // shoulder roll
        MotorLimits { effort: 1.547, speed: 8.26797 },  // elbow yaw
        MotorLimits { effort: 1.532, speed: 7.19407 },  // elbow roll
    ];
    // Head yaw and pitch, then per arm and per leg in table order.
    let mut motors = [leg[0]; N_JOINTS];
    motors[0] = MotorLimits { effort: 1.547, speed: 8.26797 };
    motors[1] = MotorLimits { effort: 1.532, speed: 7.19407 };
    let mut i = 0;
    while i < 6 {
        if i < 4 {
            motors[2 + i] = arm[i];
            motors[6 + i] = arm[i];
        }
        motors[L_HIP_YAW + i] = leg[i];
        motors[R_HIP_YAW + i] = leg[i];
        i += 1;
    }
    Model { bodies, joints, motors: Some(motors), coupled_hip: true }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::joint_index;

    #[test]
    fn the_nao_v5_profile_carries_the_data_sheet() {
        let m = Profile::NaoV5.model();
        assert!((m.mass() - 5.305).abs() < 0.001, "{}", m.mass());
        assert!((Profile::Simspark.model().mass() - 4.607).abs() < 0.001);
        let motors = m.motors.expect("nao-v5 has per-joint motors");
        for side in ["l", "r"] {
            let k = |n: &str| joint_index(&format!("{side}_{n}"));
            assert_eq!(motors[k("hip_yaw")].effort, 3.348);
            assert_eq!(motors[k("knee_pitch")].effort, 3.023);
            assert!((motors[k("ankle_roll")].speed.to_degrees() - 238.5).abs() < 0.1);
            assert!((motors[k("hip_pitch")].speed.to_degrees() - 366.8).abs() < 0.1);
            assert_eq!(motors[k("shoulder_pitch")].effort, 1.329);
            let axis = m.joints[k("hip_yaw")].axis;
            assert!(((axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]) - 1.0).abs() < 1e-6);
            assert_eq!(m.joints[k("hip_yaw")].min_deg, -65.62);
        }
        // The two HipYawPitch axes are mirror images (an axial vector mirrored in y = 0 flips x and z).
        let (l, r) = (m.joints[joint_index("l_hip_yaw")].axis, m.joints[joint_index("r_hip_yaw")].axis);
        assert_eq!([-l[0], l[1], -l[2]], r);
        assert!(m.coupled_hip && !Profile::Simspark.model().coupled_hip);
        assert_eq!((joint_index("l_hip_yaw"), joint_index("r_hip_yaw")), (L_HIP_YAW, R_HIP_YAW));
        // Geometry is shared.
        for (a, b) in m.joints.iter().zip(&JOINTS) {
            assert_eq!((a.name, a.anchor, a.parent, a.child), (b.name, b.anchor, b.parent, b.child));
        }
    }
}
