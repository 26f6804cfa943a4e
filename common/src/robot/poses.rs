//! Named poses of the robot (joint angles in [`JOINTS`] order).

use super::{JointVec, N_JOINTS, joint_index};

/// The standing pose (rad, [`JOINTS`] order): legs almost straight with a slight knee bend,
/// arms hanging at the sides.
pub fn standing_pose() -> JointVec {
    let mut p = [0.0f32; N_JOINTS];
    let set = |p: &mut JointVec, name: &str, v: f32| p[joint_index(name)] = v;
    set(&mut p, "l_shoulder_pitch", 1.5);
    set(&mut p, "r_shoulder_pitch", 1.5);
    set(&mut p, "l_shoulder_roll", 0.15);
    set(&mut p, "r_shoulder_roll", -0.15);
    set(&mut p, "l_elbow_roll", -0.05);
    set(&mut p, "r_elbow_roll", 0.05);
    for side in ["l", "r"] {
        set(&mut p, &format!("{side}_hip_pitch"), -0.05);
        set(&mut p, &format!("{side}_knee_pitch"), 0.1);
        set(&mut p, &format!("{side}_ankle_pitch"), -0.05);
    }
    p
}

/// The walk-ready pose: knees bent (hip −0.28, knee 0.73, ankle −0.45 rad keeps the soles
/// level), the walking engine's standing posture at its default CoM height (0.26 m, over the
/// sole centre) and the pose the paper's WSC task starts from.
pub fn walk_ready_pose() -> JointVec {
    let mut p = standing_pose();
    for side in ["l", "r"] {
        p[joint_index(&format!("{side}_hip_pitch"))] = -0.28;
        p[joint_index(&format!("{side}_knee_pitch"))] = 0.73;
        p[joint_index(&format!("{side}_ankle_pitch"))] = -0.45;
    }
    p
}
