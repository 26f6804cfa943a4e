//! The model tables: bodies (mass, CoM, size, collider, collision class) and joints (parent,
//! child, anchor, axis, range), in the order observations and actions use.

/// One joint's static description.
#[derive(Clone, Copy, Debug)]
pub struct JointDef {
    pub name: &'static str,
    /// Parent body index in [`BODIES`].
    pub parent: usize,
    /// Child body index in [`BODIES`].
    pub child: usize,
    /// Joint position in the parent body's frame (m).
    pub anchor: [f32; 3],
    /// Rotation axis, a unit vector in the parent body's frame.
    pub axis: [f32; 3],
    /// Range, degrees.
    pub min_deg: f32,
    pub max_deg: f32,
    /// Leg joints get the leg gains; others the arm/head gains.
    pub leg: bool,
}

/// One body: name, mass (kg), centre of mass and box half extents in the body frame (m),
/// collider (None: the body is too small to matter; it still has mass), and collision class.
#[derive(Clone, Copy, Debug)]
pub struct BodyDef {
    pub name: &'static str,
    pub mass: f32,
    pub com: [f32; 3],
    pub half: [f32; 3],
    pub collider: Option<([f32; 3], [f32; 3])>,
    pub class: Class,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Class {
    Body,
    /// Arms: ground only. The ball aims at the CoM, which at its height sits between the hanging
    /// arms; letting the ball glance off an arm would turn a push of direction α into one along
    /// the arm's face normal. The pushes reach the trunk, as the paper's trainer intends.
    Arm,
    LeftLeg,
    RightLeg,
}

const fn body(
    name: &'static str,
    mass: f32,
    com: [f32; 3],
    half: [f32; 3],
    collider: Option<([f32; 3], [f32; 3])>,
    class: Class,
) -> BodyDef {
    BodyDef { name, mass, com, half, collider, class }
}

/// Body indices.
pub const TORSO: usize = 0;
pub const HEAD: usize = 2;
pub const L_FOOT: usize = 16;
pub const R_FOOT: usize = 22;

/// Joint indices of the hip yaws (the HipYawPitch under `nao-v5`).
pub const L_HIP_YAW: usize = 10;
pub const R_HIP_YAW: usize = 16;

/// Sole: 160 × 80 mm, 45.19 mm below the ankle roll axis, centred 20 mm ahead of it.
pub const FOOT_HEIGHT: f32 = 0.045_19;
pub const SOLE_HALF: [f32; 2] = [0.08, 0.04];
pub const SOLE_CENTRE_X: f32 = 0.02;
const SOLE_THICK: f32 = 0.0075;

/// Bodies in the model.
pub const N_BODIES: usize = 23;

pub const BODIES: [BodyDef; N_BODIES] = {
    use Class::*;
    let foot_col = Some(([SOLE_CENTRE_X, 0.0, -FOOT_HEIGHT + SOLE_THICK], [SOLE_HALF[0], SOLE_HALF[1], SOLE_THICK]));
    let thigh_col = Some(([0.0, 0.0, -0.05], [0.03, 0.03, 0.04]));
    let shank_col = Some(([0.0, 0.0, -0.05], [0.03, 0.03, 0.04]));
    [
        body(
            "torso",
            1.2171,
            [-0.004, 0.0, 0.043],
            [0.05, 0.07, 0.09],
            // A vertical capsule (radius 0.055, half-height 0.115) down to the CoM's height: see `Nao::new`.
            Some(([-0.004, 0.0, 0.035], [0.055, 0.055, 0.115])),
            Body,
        ),
        body("neck", 0.05, [0.0, 0.0, 0.02], [0.01, 0.01, 0.02], None, Body),
        body("head", 0.35, [0.0, 0.0, 0.055], [0.06, 0.06, 0.06], Some(([0.0, 0.0, 0.055], [0.06, 0.06, 0.06])), Body),
        body("l_shoulder", 0.07, [0.0, 0.0, 0.0], [0.02, 0.02, 0.02], None, Body),
        body(
            "l_upper_arm",
            0.15,
            [0.05, 0.0, 0.0],
            [0.05, 0.02, 0.02],
            Some(([0.055, 0.0, 0.0], [0.04, 0.02, 0.02])),
            Arm,
        ),
        body("l_elbow", 0.035, [0.0, 0.0, 0.0], [0.01, 0.01, 0.01], None, Body),
        body(
            "l_lower_arm",
            0.2,
            [0.05, 0.0, 0.0],
            [0.055, 0.02, 0.02],
            Some(([0.06, 0.0, 0.0], [0.05, 0.02, 0.02])),
            Arm,
        ),
        body("r_shoulder", 0.07, [0.0, 0.0, 0.0], [0.02, 0.02, 0.02], None, Body),
        body(
            "r_upper_arm",
            0.15,
            [0.05, 0.0, 0.0],
            [0.05, 0.02, 0.02],
            Some(([0.055, 0.0, 0.0], [0.04, 0.02, 0.02])),
            Arm,
        ),
        body("r_elbow", 0.035, [0.0, 0.0, 0.0], [0.01, 0.01, 0.01], None, Body),
        body(
            "r_lower_arm",
            0.2,
            [0.05, 0.0, 0.0],
            [0.055, 0.02, 0.02],
            Some(([0.06, 0.0, 0.0], [0.05, 0.02, 0.02])),
            Arm,
        ),
        body("l_hip1", 0.09, [0.0, 0.0, 0.0], [0.02, 0.02, 0.02], None, LeftLeg),
        body("l_hip2", 0.125, [0.0, 0.0, 0.0], [0.02, 0.02, 0.02], None, LeftLeg),
        body("l_thigh", 0.275, [0.0, 0.0, -0.05], [0.03, 0.03, 0.05], thigh_col, LeftLeg),
        body("l_shank", 0.225, [0.0, 0.0, -0.05], [0.03, 0.03, 0.05], shank_col, LeftLeg),
        body("l_ankle", 0.125, [0.0, 0.0, 0.0], [0.02, 0.02, 0.02], None, LeftLeg),
        body("l_foot", 0.2, [0.02, 0.0, -0.035], [0.08, 0.04, 0.01], foot_col, LeftLeg),
        body("r_hip1", 0.09, [0.0, 0.0, 0.0], [0.02, 0.02, 0.02], None, RightLeg),
        body("r_hip2", 0.125, [0.0, 0.0, 0.0], [0.02, 0.02, 0.02], None, RightLeg),
        body("r_thigh", 0.275, [0.0, 0.0, -0.05], [0.03, 0.03, 0.05], thigh_col, RightLeg),
        body("r_shank", 0.225, [0.0, 0.0, -0.05], [0.03, 0.03, 0.05], shank_col, RightLeg),
        body("r_ankle", 0.125, [0.0, 0.0, 0.0], [0.02, 0.02, 0.02], None, RightLeg),
        body("r_foot", 0.2, [0.02, 0.0, -0.035], [0.08, 0.04, 0.01], foot_col, RightLeg),
    ]
};

const fn joint(
    name: &'static str,
    parent: usize,
    child: usize,
    anchor: [f32; 3],
    axis: usize,
    (min_deg, max_deg): (f32, f32),
    leg: bool,
) -> JointDef {
    let mut unit = [0.0; 3];
    unit[axis] = 1.0;
    JointDef { name, parent, child, anchor, axis: unit, min_deg, max_deg, leg }
}

/// The 22 joints (axis 0 = x, 1 = y, 2 = z), in observation order: head (2), left arm (4), right arm (4), left leg (6),
/// right leg (6). Ranges in degrees (real NAO, our sign convention).
pub const JOINTS: [JointDef; N_JOINTS] = [
    joint("head_yaw", 0, 1, [0.0, 0.0, 0.1265], 2, (-119.5, 119.5), false),
    joint("head_pitch", 1, 2, [0.0, 0.0, 0.0], 1, (-38.5, 29.5), false),
    joint("l_shoulder_pitch", 0, 3, [0.0, 0.098, 0.1], 1, (-119.5, 119.5), false),
    joint("l_shoulder_roll", 3, 4, [0.0, 0.0, 0.0], 2, (-18.0, 76.0), false),
    joint("l_elbow_yaw", 4, 5, [0.105, 0.0, 0.0], 0, (-119.5, 119.5), false),
    joint("l_elbow_roll", 5, 6, [0.0, 0.0, 0.0], 2, (-88.5, -2.0), false),
    joint("r_shoulder_pitch", 0, 7, [0.0, -0.098, 0.1], 1, (-119.5, 119.5), false),
    joint("r_shoulder_roll", 7, 8, [0.0, 0.0, 0.0], 2, (-76.0, 18.0), false),
    joint("r_elbow_yaw", 8, 9, [0.105, 0.0, 0.0], 0, (-119.5, 119.5), false),
    joint("r_elbow_roll", 9, 10, [0.0, 0.0, 0.0], 2, (2.0, 88.5), false),
    joint("l_hip_yaw", 0, 11, [0.0, 0.05, -0.085], 2, (-45.0, 45.0), true),
    joint("l_hip_roll", 11, 12, [0.0, 0.0, 0.0], 0, (-21.7, 45.3), true),
    joint("l_hip_pitch", 12, 13, [0.0, 0.0, 0.0], 1, (-88.0, 27.7), true),
    joint("l_knee_pitch", 13, 14, [0.0, 0.0, -0.1], 1, (-5.3, 121.0), true),
    joint("l_ankle_pitch", 14, 15, [0.0, 0.0, -0.1029], 1, (-68.2, 53.4), true),
    joint("l_ankle_roll", 15, 16, [0.0, 0.0, 0.0], 0, (-22.8, 44.1), true),
    joint("r_hip_yaw", 0, 17, [0.0, -0.05, -0.085], 2, (-45.0, 45.0), true),
    joint("r_hip_roll", 17, 18, [0.0, 0.0, 0.0], 0, (-45.3, 21.7), true),
    joint("r_hip_pitch", 18, 19, [0.0, 0.0, 0.0], 1, (-88.0, 27.7), true),
    joint("r_knee_pitch", 19, 20, [0.0, 0.0, -0.1], 1, (-5.3, 121.0), true),
    joint("r_ankle_pitch", 20, 21, [0.0, 0.0, -0.1029], 1, (-68.2, 53.4), true),
    joint("r_ankle_roll", 21, 22, [0.0, 0.0, 0.0], 0, (-44.1, 22.8), true),
];

/// Joints in the model: the length of every joint vector.
pub const N_JOINTS: usize = 22;

/// Index in [`JOINTS`] by name (panics on a typo: names are compile-time constants).
pub fn joint_index(name: &str) -> usize {
    JOINTS.iter().position(|j| j.name == name).unwrap_or_else(|| panic!("no joint named {name}"))
}

/// One value per joint, in [`JOINTS`] order (angles in rad unless a name says otherwise).
pub type JointVec = [f32; N_JOINTS];
