//! Forward kinematics and the whole-body centre of mass from a profile's tables alone.

use super::{JointVec, Model, N_BODIES};
use rapier3d::prelude::{Pose, Rotation, Vector};

/// A table triple as a vector.
pub const fn v3(a: [f32; 3]) -> Vector {
    Vector::new(a[0], a[1], a[2])
}

/// Every body's pose from the model's tables alone (no physics): forward kinematics from the
/// torso's pose and the joint angles ([`super::JOINTS`] order).
pub fn body_poses(model: &Model, torso: &Pose, angles: &JointVec) -> [Pose; N_BODIES] {
    let mut pose = [*torso; N_BODIES];
    for (k, j) in model.joints.iter().enumerate() {
        let parent = pose[j.parent];
        let rot = parent.rotation * Rotation::from_axis_angle(v3(j.axis), angles[k]);
        pose[j.child] = Pose::from_parts(parent * v3(j.anchor), rot);
    }
    pose
}

/// A joint's rotation axis in world coordinates, given the parent body's pose.
pub fn joint_axis(model: &Model, k: usize, parent: &Pose) -> Vector {
    parent.rotation * v3(model.joints[k].axis)
}

/// A body's centre of mass in world coordinates, given its pose.
pub fn body_com(model: &Model, b: usize, pose: &Pose) -> Vector {
    *pose * v3(model.bodies[b].com)
}

/// The whole robot's centre of mass from the tables alone: [`body_poses`] weighted by the
/// bodies' masses.
pub fn kinematic_com(model: &Model, torso: &Pose, angles: &JointVec) -> Vector {
    let pose = body_poses(model, torso, angles);
    let mut acc = Vector::ZERO;
    for (b, p) in pose.iter().enumerate() {
        acc += body_com(model, b, p) * model.bodies[b].mass;
    }
    acc / model.mass()
}
