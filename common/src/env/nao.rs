//! A NAO-sized biped in rapier3d: 23 bodies (torso, neck, head, 2 × 4 arm links, 2 × 6 leg
//! links) and 22 revolute joints, reduced-coordinate multibody joints rooted at a free torso.
//!
//! Frames: world z up, x forward, y left. Every body frame is parallel to the world in the zero
//! pose (legs straight, arms pointing forward) and sits at the body's proximal joint. Joint signs
//! follow the real NAO (rotation about +x, +y, +z by the right-hand rule): hip/knee/ankle pitch
//! about +y (knee > 0 flexes, hip pitch < 0 swings the thigh forward, ankle pitch > 0 lowers the
//! toes), rolls about +x (> 0 moves the left leg outward), shoulder pitch about +y (+90° points
//! the arm down), shoulder roll and elbow roll about +z, elbow yaw about +x, head yaw about +z.
//! Ranges are the real NAO's leg and arm ranges in that convention (DESIGN.md §4 allows either
//! set), right side mirrored for rolls.
//!
//! The hip yaw-pitch is modelled as a plain hip yaw per leg (axis +z, ±45°): NAO's single
//! 45°-tilted, left-right-coupled joint would couple the legs' IK for no benefit to push
//! recovery, and the paper's actions treat "hip yaw-pitch" per leg anyway.
//!
//! Masses are the RoboCup 3D simulator's (DESIGN.md §4); inertias are those of boxes of the
//! link's rough size. Collisions: every body against the ground and the ball; the two legs
//! against each other; nothing else (adjacent links never touch).

use crate::config::{JointKind, NaoConfig};
use rapier3d::prelude::*;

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
    /// Rotation axis (0 = x, 1 = y, 2 = z).
    pub axis: usize,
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

/// Sole: 160 × 80 mm, 45.19 mm below the ankle roll axis, centred 20 mm ahead of it.
pub const FOOT_HEIGHT: f32 = 0.045_19;
pub const SOLE_HALF: [f32; 2] = [0.08, 0.04];
pub const SOLE_CENTRE_X: f32 = 0.02;
const SOLE_THICK: f32 = 0.0075;

pub const BODIES: [BodyDef; 23] = {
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
    JointDef { name, parent, child, anchor, axis, min_deg, max_deg, leg }
}

/// The 22 joints, in observation order: head (2), left arm (4), right arm (4), left leg (6),
/// right leg (6). Ranges in degrees (real NAO, our sign convention).
pub const JOINTS: [JointDef; 22] = [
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

pub const N_JOINTS: usize = 22;

/// Index in [`JOINTS`] by name (panics on a typo: names are compile-time constants).
pub fn joint_index(name: &str) -> usize {
    JOINTS.iter().position(|j| j.name == name).unwrap_or_else(|| panic!("no joint named {name}"))
}

fn axis_vec(a: usize) -> Vector {
    [Vector::X, Vector::Y, Vector::Z][a]
}

fn v3(a: [f32; 3]) -> Vector {
    Vector::new(a[0], a[1], a[2])
}

/// Half extent of the ground box, m.
const GROUND_HALF: f32 = 50.0;

/// Collision classes as interaction groups.
const G_GROUND: Group = Group::GROUP_1;
pub const G_BODY: Group = Group::GROUP_2;
pub const G_LLEG: Group = Group::GROUP_3;
pub const G_RLEG: Group = Group::GROUP_4;
pub const G_BALL: Group = Group::GROUP_5;
pub const G_ARM: Group = Group::GROUP_6;
/// Every robot collision class (what the ball may hit).
pub const G_ROBOT: Group = G_BODY.union(G_LLEG).union(G_RLEG);

fn groups(c: Class) -> InteractionGroups {
    let (member, filter) = match c {
        Class::Body => (G_BODY, G_GROUND | G_BALL),
        Class::Arm => (G_ARM, G_GROUND),
        Class::LeftLeg => (G_LLEG, G_GROUND | G_BALL | G_RLEG),
        Class::RightLeg => (G_RLEG, G_GROUND | G_BALL | G_LLEG),
    };
    InteractionGroups::new(member, filter, InteractionTestMode::And)
}

pub fn ground_groups() -> InteractionGroups {
    InteractionGroups::new(G_GROUND, G_BODY | G_ARM | G_LLEG | G_RLEG, InteractionTestMode::And)
}

pub fn ball_groups() -> InteractionGroups {
    InteractionGroups::new(G_BALL, G_BODY | G_LLEG | G_RLEG, InteractionTestMode::And)
}

fn box_inertia(mass: f32, h: [f32; 3]) -> Vector {
    let i = |a: f32, b: f32| mass * (4.0 * a * a + 4.0 * b * b) / 12.0;
    Vector::new(i(h[1], h[2]), i(h[0], h[2]), i(h[0], h[1]))
}

/// A joint is either a DOF of the legs' multibody or an impulse joint (arms and head, when
/// `NaoConfig::arm_joints` says so).
#[derive(Clone, Copy, Debug)]
pub enum JointRef {
    /// The handle and the joint's DOF index in the multibody's generalised coordinates.
    Multibody(MultibodyJointHandle, usize),
    Impulse(ImpulseJointHandle),
}

/// The robot in a physics world.
pub struct Nao {
    pub world: PhysicsWorld,
    pub bodies: [RigidBodyHandle; 23],
    pub colliders: Vec<(usize, ColliderHandle)>,
    pub joints: [JointRef; 22],
    /// Any multibody joint of the robot (they all belong to one multibody rooted at the torso).
    multibody: MultibodyJointHandle,
    pub ground: ColliderHandle,
    /// Total mass, kg.
    pub mass: f32,
    /// Current motor targets (rad), rate-limited toward the commanded ones.
    targets: [f32; 22],
    /// (stiffness N·m/rad, damping N·m·s/rad) per joint.
    gains: [(f32, f32); 22],
}

impl Nao {
    /// Builds the robot standing on flat ground in `pose` (joint angles, rad, clamped to range),
    /// with its lowest sole just touching the ground.
    pub fn new(cfg: &NaoConfig, pose: &[f32; 22]) -> Nao {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = cfg.physics_dt;
        world.integration_parameters.num_solver_iterations = cfg.solver_iterations;
        // rapier solves friction only in the unbiased pass by default; with a multibody standing
        // on two soles that lets the feet creep (the robot turned 0.12 rad/s and slid 24 cm per
        // 20 s at rest). Solving friction in the bias pass too holds them (2.5 mm per 20 s).
        world.integration_parameters.friction_in_bias_pass = true;
        // Warm-start impulse joints (the arms and head, when they are impulse joints): they
        // converge within the solver's few iterations instead of sagging past their limits.
        world.integration_parameters.warmstart_joints = true;
        let ground_body = world.insert_body(RigidBodyBuilder::fixed());
        let ground = world.insert_collider(
            // A 100 m box (not a half-space: parry's half-space contacts let a standing foot creep
            // 1.5 cm a minute; not a larger box: a 400 m one let a leaning robot slide).
            // `follow_ground` re-centres it under a robot that walks far.
            ColliderBuilder::cuboid(GROUND_HALF, GROUND_HALF, 0.5)
                .translation(Vector::new(0.0, 0.0, -0.5))
                .friction(cfg.friction)
                .collision_groups(ground_groups()),
            Some(ground_body),
        );
        // Body origins in the zero pose: accumulate joint anchors down the tree.
        let mut origin = [Vector::ZERO; 23];
        origin[TORSO] = Vector::new(0.0, 0.0, 0.5);
        for j in &JOINTS {
            origin[j.child] = origin[j.parent] + v3(j.anchor);
        }
        let mut bodies = [RigidBodyHandle::invalid(); 23];
        let mut colliders = Vec::new();
        for (i, b) in BODIES.iter().enumerate() {
            let mp = MassProperties::new(v3(b.com), b.mass, box_inertia(b.mass, b.half));
            let h = world.insert_body(
                RigidBodyBuilder::dynamic().translation(origin[i]).additional_mass_properties(mp).can_sleep(false),
            );
            bodies[i] = h;
            if let Some((c, half)) = b.collider {
                // The torso is a vertical capsule reaching down to the CoM's height, so a ball
                // aimed at the CoM meets a surface whose normal lies along its flight and the push
                // goes where it was aimed; a box face would redirect oblique pushes along its normal.
                let shape = if i == TORSO {
                    ColliderBuilder::capsule_z(half[2], half[0])
                } else {
                    ColliderBuilder::cuboid(half[0], half[1], half[2])
                };
                let ch = world.insert_collider(
                    shape.translation(v3(c)).density(0.0).friction(cfg.friction).collision_groups(groups(b.class)),
                    Some(h),
                );
                colliders.push((i, ch));
            }
        }
        let mut joints = [JointRef::Impulse(ImpulseJointHandle::invalid()); 22];
        let mut multibody = MultibodyJointHandle::invalid();
        let mut next_dof = 6; // after the free root's 6 DOFs
        let mut gains = [(0.0, 0.0); 22];
        for (k, j) in JOINTS.iter().enumerate() {
            let (stiff, damp, torque) = if j.leg {
                (cfg.leg_stiffness, cfg.leg_damping, cfg.leg_torque_limit)
            } else {
                (cfg.arm_stiffness, cfg.arm_damping, cfg.arm_torque_limit)
            };
            gains[k] = (stiff, damp);
            let target = pose[k].clamp(j.min_deg.to_radians(), j.max_deg.to_radians());
            let jb = RevoluteJointBuilder::new(axis_vec(j.axis))
                .local_anchor1(v3(j.anchor))
                .local_anchor2(Vector::ZERO)
                .limits([j.min_deg.to_radians(), j.max_deg.to_radians()])
                .motor_model(MotorModel::ForceBased)
                .motor_position(target, stiff, damp)
                .motor_max_force(torque);
            joints[k] = if j.leg || cfg.arm_joints == JointKind::Multibody {
                multibody = world
                    .insert_multibody_joint(bodies[j.parent], bodies[j.child], jb)
                    .expect("the robot's joints form a tree");
                next_dof += 1;
                JointRef::Multibody(multibody, next_dof - 1)
            } else {
                JointRef::Impulse(world.insert_impulse_joint(bodies[j.parent], bodies[j.child], jb))
            };
        }
        let mass = BODIES.iter().map(|b| b.mass).sum();
        let mut nao = Nao { world, bodies, colliders, joints, multibody, ground, mass, targets: [0.0; 22], gains };
        nao.set_pose(pose);
        nao
    }

    /// Puts every joint at `pose` (clamped), at rest, with the lowest sole 1 mm above ground.
    fn set_pose(&mut self, pose: &[f32; 22]) {
        let mut clamped = [0.0f32; 22];
        for (k, j) in JOINTS.iter().enumerate() {
            clamped[k] = pose[k].clamp(j.min_deg.to_radians(), j.max_deg.to_radians());
        }
        self.targets = clamped;
        {
            let PhysicsWorld { multibody_joints, bodies, .. } = &mut self.world;
            let mb = multibody_joints.get_mut(self.multibody).expect("the robot's multibody exists").0;
            mb.forward_kinematics(bodies, true);
            // rapier's default 0.1 N·m·s/rad per angular DOF is replaced by the motors' damping.
            mb.damping_mut().fill(0.0);
            let mut disp = vec![0.0f32; mb.ndofs()];
            for (k, j) in self.joints.iter().enumerate() {
                if let JointRef::Multibody(_, dof) = j {
                    disp[*dof] = clamped[k];
                }
            }
            mb.apply_displacements(&disp);
            mb.forward_kinematics(bodies, false);
        }
        self.sync_bodies();
        let lowest = [L_FOOT, R_FOOT]
            .iter()
            .map(|&f| self.sole_points(f).iter().map(|p| p.z).fold(f32::INFINITY, f32::min))
            .fold(f32::INFINITY, f32::min);
        {
            let PhysicsWorld { multibody_joints, bodies, .. } = &mut self.world;
            let mb = multibody_joints.get_mut(self.multibody).expect("the robot's multibody exists").0;
            let mut lift = vec![0.0f32; mb.ndofs()];
            lift[2] = 0.001 - lowest;
            mb.apply_displacements(&lift);
            mb.forward_kinematics(bodies, false);
        }
        self.sync_bodies();
    }

    fn sync_bodies(&mut self) {
        let (mb, _) = self.world.multibody_joints.get(self.multibody).expect("multibody");
        mb.update_rigid_bodies(&mut self.world.bodies, false);
        // Impulse-jointed bodies are placed by forward kinematics from their parents (parents
        // come first in `JOINTS`), at rest.
        for (k, j) in JOINTS.iter().enumerate() {
            if matches!(self.joints[k], JointRef::Impulse(_)) {
                let parent = *self.world.bodies[self.bodies[j.parent]].position();
                let local =
                    Pose::from_parts(v3(j.anchor), Rotation::from_axis_angle(axis_vec(j.axis), self.targets[k]));
                let rb = &mut self.world.bodies[self.bodies[j.child]];
                rb.set_position(parent * local, true);
                rb.set_linvel(Vector::ZERO, true);
                rb.set_angvel(Vector::ZERO, true);
            }
        }
        // Colliders follow their bodies at the next step; queries before it need them placed.
        for (_, ch) in &self.colliders {
            let parent = self.world.colliders[*ch].parent().expect("robot colliders have bodies");
            let pose = *self.world.bodies[parent].position();
            let c = &mut self.world.colliders[*ch];
            if let Some(rel) = c.position_wrt_parent().copied() {
                c.set_position(pose * rel);
            }
        }
    }

    /// World positions of the four corners of a foot's sole.
    pub fn sole_points(&self, foot: usize) -> [Vector; 4] {
        let pose = self.world.bodies[self.bodies[foot]].position();
        let (hx, hy) = (SOLE_HALF[0], SOLE_HALF[1]);
        [(-hx, -hy), (-hx, hy), (hx, -hy), (hx, hy)]
            .map(|(x, y)| pose * Vector::new(SOLE_CENTRE_X + x, y, -FOOT_HEIGHT))
    }

    /// Joint angles (rad) in [`JOINTS`] order.
    pub fn joint_angles(&self) -> [f32; 22] {
        let mut out = [0.0; 22];
        for (k, j) in self.joints.iter().enumerate() {
            out[k] = match j {
                JointRef::Multibody(h, _) => {
                    let (mb, link) = self.world.multibody_joints.get(*h).expect("joint exists");
                    // A revolute joint's free axis is its local x: coordinate 3 (after the linear ones).
                    mb.link(link).expect("link exists").joint().coords()[3]
                }
                JointRef::Impulse(_) => {
                    let def = &JOINTS[k];
                    let q1 = self.world.bodies[self.bodies[def.parent]].rotation();
                    let q2 = self.world.bodies[self.bodies[def.child]].rotation();
                    let rel = q1.inverse() * *q2;
                    let a = axis_vec(def.axis);
                    let s = rel.x * a.x + rel.y * a.y + rel.z * a.z;
                    let angle = 2.0 * s.atan2(rel.w);
                    (angle + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU) - std::f32::consts::PI
                }
            };
        }
        out
    }

    /// Commands joint targets (rad): clamped to range and rate-limited to `max_speed` (rad/s)
    /// over `dt` seconds, then handed to the motors.
    pub fn command(&mut self, goal: &[f32; 22], max_speed: f32, dt: f32) {
        let step = max_speed * dt;
        for (k, j) in JOINTS.iter().enumerate() {
            let g = if goal[k].is_finite() { goal[k] } else { self.targets[k] };
            let g = g.clamp(j.min_deg.to_radians(), j.max_deg.to_radians());
            self.targets[k] += (g - self.targets[k]).clamp(-step, step);
        }
        let targets = self.targets;
        for (k, j) in self.joints.iter().enumerate() {
            let (stiff, damp) = self.gains[k];
            let data = match j {
                JointRef::Multibody(h, _) => {
                    let (mb, link) = self.world.multibody_joints.get_mut(*h).expect("joint exists");
                    &mut mb.link_mut(link).expect("link exists").joint.data
                }
                JointRef::Impulse(h) => &mut self.world.impulse_joints.get_mut(*h, false).expect("joint exists").data,
            };
            data.set_motor_position(JointAxis::AngX, targets[k], stiff, damp);
        }
    }

    pub fn targets(&self) -> &[f32; 22] {
        &self.targets
    }

    /// Moves the ground box (its top face stays at z = 0) under the torso once the torso is more
    /// than a quarter of the box from its centre, so walking never reaches an edge. Stays put
    /// for a robot that does not travel, so standing dynamics are unaffected.
    pub fn follow_ground(&mut self) {
        let t = self.world.bodies[self.bodies[TORSO]].translation();
        let Some(body) = self.world.colliders[self.ground].parent() else { return };
        let g = self.world.bodies[body].translation();
        if (t.x - g.x).abs() > GROUND_HALF / 2.0 || (t.y - g.y).abs() > GROUND_HALF / 2.0 {
            let centre = Vector::new(t.x.round(), t.y.round(), 0.0);
            self.world.bodies[body].set_translation(centre, true);
        }
    }

    /// Centre of mass of the whole robot, world frame.
    pub fn com(&self) -> Vector {
        let mut acc = Vector::ZERO;
        for h in &self.bodies {
            let rb = &self.world.bodies[*h];
            acc += rb.center_of_mass() * rb.mass();
        }
        acc / self.mass
    }
}

/// The standing pose (rad, [`JOINTS`] order): legs almost straight with a slight knee bend,
/// arms hanging at the sides.
pub fn standing_pose() -> [f32; 22] {
    let mut p = [0.0f32; 22];
    let set = |p: &mut [f32; 22], name: &str, v: f32| p[joint_index(name)] = v;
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
pub fn walk_ready_pose() -> [f32; 22] {
    let mut p = standing_pose();
    for side in ["l", "r"] {
        p[joint_index(&format!("{side}_hip_pitch"))] = -0.28;
        p[joint_index(&format!("{side}_knee_pitch"))] = 0.73;
        p[joint_index(&format!("{side}_ankle_pitch"))] = -0.45;
    }
    p
}

/// Every body's pose from the model tables alone (no physics): forward kinematics from the
/// torso's pose and the joint angles ([`JOINTS`] order).
pub fn body_poses(torso: &Pose, angles: &[f32; 22]) -> [Pose; 23] {
    let mut pose = [*torso; 23];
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
pub fn kinematic_com(torso: &Pose, angles: &[f32; 22]) -> Vector {
    let pose = body_poses(torso, angles);
    let mut acc = Vector::ZERO;
    for (b, p) in pose.iter().enumerate() {
        acc += body_com(b, p) * BODIES[b].mass;
    }
    acc / BODIES.iter().map(|b| b.mass).sum::<f32>()
}
