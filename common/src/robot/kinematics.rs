//! Forward kinematics and the whole-body centre of mass from the model tables alone.

use super::{BODIES, JOINTS, JointVec, N_BODIES};
use rapier3d::prelude::{Pose, Rotation, Vector};

/// The unit vector of axis `a` (0 = x, 1 = y, 2 = z).
pub fn axis_vec(a: usize) -> Vector {
    [Vector::X, Vector::Y, Vector::Z][a]
}

/// A table triple as a vector.
pub const fn v3(a: [f32; 3]) -> Vector {
    Vector::new(a[0], a[1], a[2])
}

/// Every body's pose from the model tables alone (no physics): forward kinematics from the
/// torso's pose and the joint angles ([`JOINTS`] order).
pub fn body_poses(torso: &Pose, angles: &JointVec) -> [Pose; N_BODIES] {
    let mut pose = [*torso; N_BODIES];
    for (k, j) in JOINTS.iter().enumerate() {
        let parent = pose[j.parent];
        let rot = parent.rotation * Rotation::from_axis_angle(axis_vec(j.axis), angles[k]);
        pose[j.child] = Pose::from_parts(parent * v3(j.anchor), rot);
    }
    pose
}

/// A joint's rotation axis in world coordinates, given the parent body's pose.
pub fn joint_axis(k: usize, parent: &Pose) -> Vector {
    parent.rotation * axis_vec(JOINTS[k].axis)
}

/// A body's centre of mass in world coordinates, given its pose.
pub fn body_com(b: usize, pose: &Pose) -> Vector {
    *pose * v3(BODIES[b].com)
}

/// The whole robot's centre of mass from the model tables alone: [`body_poses`] weighted by
/// the bodies' masses.
pub fn kinematic_com(torso: &Pose, angles: &JointVec) -> Vector {
    let pose = body_poses(torso, angles);
    let mut acc = Vector::ZERO;
    for (b, p) in pose.iter().enumerate() {
        acc += body_com(b, p) * BODIES[b].mass;
    }
    acc / BODIES.iter().map(|b| b.mass).sum::<f32>()
}
