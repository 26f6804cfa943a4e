//! The robot of [`crate::robot`] in a rapier3d world: one dynamic body per table body,
//! reduced-coordinate multibody joints rooted at a free torso (arms and head optionally impulse
//! joints), PD motors, collision groups, and the ground.

use crate::config::{JointKind, NaoConfig};
use crate::robot::{
    BODIES, Class, FOOT_HEIGHT, JOINTS, JointVec, L_FOOT, N_BODIES, N_JOINTS, R_FOOT, SOLE_CENTRE_X, SOLE_HALF, TORSO,
    axis_vec, v3,
};
use rapier3d::prelude::*;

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
    pub bodies: [RigidBodyHandle; N_BODIES],
    pub colliders: Vec<(usize, ColliderHandle)>,
    pub joints: [JointRef; N_JOINTS],
    /// Any multibody joint of the robot (they all belong to one multibody rooted at the torso).
    multibody: MultibodyJointHandle,
    pub ground: ColliderHandle,
    /// Total mass, kg.
    pub mass: f32,
    /// Current motor targets (rad), rate-limited toward the commanded ones.
    targets: JointVec,
    /// (stiffness N·m/rad, damping N·m·s/rad) per joint.
    gains: [(f32, f32); N_JOINTS],
}

impl Nao {
    /// Builds the robot standing on flat ground in `pose` (joint angles, rad, clamped to range),
    /// with its lowest sole just touching the ground.
    pub fn new(cfg: &NaoConfig, pose: &JointVec) -> Nao {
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
        let mut origin = [Vector::ZERO; N_BODIES];
        origin[TORSO] = Vector::new(0.0, 0.0, 0.5);
        for j in &JOINTS {
            origin[j.child] = origin[j.parent] + v3(j.anchor);
        }
        let mut bodies = [RigidBodyHandle::invalid(); N_BODIES];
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
        let mut joints = [JointRef::Impulse(ImpulseJointHandle::invalid()); N_JOINTS];
        let mut multibody = MultibodyJointHandle::invalid();
        let mut next_dof = 6; // after the free root's 6 DOFs
        let mut gains = [(0.0, 0.0); N_JOINTS];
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
        let mut nao =
            Nao { world, bodies, colliders, joints, multibody, ground, mass, targets: [0.0; N_JOINTS], gains };
        nao.set_pose(pose);
        nao
    }

    /// Puts every joint at `pose` (clamped), at rest, with the lowest sole 1 mm above ground.
    fn set_pose(&mut self, pose: &JointVec) {
        let mut clamped = [0.0f32; N_JOINTS];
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
    pub fn joint_angles(&self) -> JointVec {
        let mut out = [0.0; N_JOINTS];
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
    pub fn command(&mut self, goal: &JointVec, max_speed: f32, dt: f32) {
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

    pub fn targets(&self) -> &JointVec {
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
