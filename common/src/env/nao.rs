//! The robot of [`crate::robot`] in a rapier3d world: reduced-coordinate multibody joints rooted
//! at a free torso, PD motors (constraints or implicit springs), collision groups, the ground.
//!
//! Every table joint is either a multibody DOF or frozen at its reset angle
//! (`NaoConfig::arms`, `NaoConfig::head`): the child body of a frozen joint is welded into its
//! parent's simulated body — its mass properties and collider move there — so the multibody has
//! fewer links and DOFs. Frozen joints' descendants are frozen too.

use crate::config::{ArmModel, HeadModel, MotorKind, NaoConfig};
use crate::robot::{
    Class, FOOT_HEIGHT, JointVec, L_FOOT, L_HIP_YAW, Model, N_BODIES, N_JOINTS, R_FOOT, R_HIP_YAW, SOLE_CENTRE_X,
    SOLE_HALF, TORSO, joint_index, v3,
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

/// How a table joint is simulated.
#[derive(Clone, Copy, Debug)]
pub enum JointRef {
    /// The handle and the joint's DOF index in the multibody's generalised coordinates.
    Multibody(MultibodyJointHandle, usize),
    /// Not simulated: welded at this angle (rad).
    Frozen(f32),
}

/// The joints `cfg` freezes.
fn frozen_joints(cfg: &NaoConfig) -> [bool; N_JOINTS] {
    let mut frozen = [false; N_JOINTS];
    let mut freeze = |name: &str| frozen[joint_index(name)] = true;
    if cfg.head == HeadModel::Rigid {
        freeze("head_yaw");
        freeze("head_pitch");
    }
    for side in ["l", "r"] {
        let joints: &[&str] = match cfg.arms {
            ArmModel::Full => &[],
            ArmModel::Swing => &["shoulder_roll", "elbow_yaw", "elbow_roll"],
            ArmModel::Rigid => &["shoulder_pitch", "shoulder_roll", "elbow_yaw", "elbow_roll"],
        };
        for j in joints {
            freeze(&format!("{side}_{j}"));
        }
    }
    frozen
}

/// The robot in a physics world.
pub struct Nao {
    pub world: PhysicsWorld,
    /// Per table body, the simulated body it belongs to (itself unless welded into an ancestor).
    /// The torso and the leg links are always their own.
    pub bodies: [RigidBodyHandle; N_BODIES],
    /// Per table body, its pose in the frame of the simulated body it belongs to.
    rel: [Pose; N_BODIES],
    /// Every simulated body once.
    sim_bodies: Vec<RigidBodyHandle>,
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
    /// Speed limit per joint, rad/s: how fast a target may move.
    speeds: [f32; N_JOINTS],
    motor: MotorKind,
    /// The profile's tables (`NaoConfig::profile`).
    pub model: &'static Model,
}

impl Nao {
    /// Builds the robot standing on flat ground in `pose` (joint angles, rad, clamped to range),
    /// with its lowest sole just touching the ground.
    pub fn new(cfg: &NaoConfig, pose: &JointVec) -> Nao {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = cfg.physics_dt;
        world.integration_parameters.num_solver_iterations = cfg.solver_iterations;
        world.integration_parameters.num_internal_pgs_iterations = cfg.pgs_iterations.max(1);
        // rapier solves friction only in the unbiased pass by default; with a multibody standing
        // on two soles that lets the feet creep (the robot turned 0.12 rad/s and slid 24 cm per
        // 20 s at rest). Solving friction in the bias pass too holds them (2.5 mm per 20 s).
        world.integration_parameters.friction_in_bias_pass = true;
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
        let model = cfg.profile.model();
        let clamped: JointVec = std::array::from_fn(|k| pose[k].clamp(model.range(k)[0], model.range(k)[1]));
        // Which simulated body each table body belongs to, and where it sits in it.
        let frozen = frozen_joints(cfg);
        let mut sim_of: [usize; N_BODIES] = std::array::from_fn(|b| b);
        let mut rel = [Pose::IDENTITY; N_BODIES];
        for (k, j) in model.joints.iter().enumerate() {
            if frozen[k] {
                sim_of[j.child] = sim_of[j.parent];
                rel[j.child] =
                    rel[j.parent] * Pose::from_parts(v3(j.anchor), Rotation::from_axis_angle(v3(j.axis), clamped[k]));
            } else {
                assert_eq!(sim_of[j.parent], j.parent, "{}: a simulated joint below a frozen one", j.name);
            }
        }
        // Simulated body origins in the zero pose: accumulate joint anchors down the tree.
        let mut origin = [Vector::ZERO; N_BODIES];
        origin[TORSO] = Vector::new(0.0, 0.0, 0.5);
        for j in &model.joints {
            origin[j.child] = origin[j.parent] + v3(j.anchor);
        }
        let mut bodies = [RigidBodyHandle::invalid(); N_BODIES];
        let mut sim_bodies = Vec::new();
        for (i, b) in model.bodies.iter().enumerate() {
            if sim_of[i] != i {
                continue;
            }
            let mut mp = MassProperties::new(v3(b.com), b.mass, box_inertia(b.mass, b.half));
            for (w, wb) in model.bodies.iter().enumerate().filter(|&(w, _)| w != i && sim_of[w] == i) {
                mp += MassProperties::new(v3(wb.com), wb.mass, box_inertia(wb.mass, wb.half)).transform_by(&rel[w]);
            }
            let h = world.insert_body(
                RigidBodyBuilder::dynamic().translation(origin[i]).additional_mass_properties(mp).can_sleep(false),
            );
            bodies[i] = h;
            sim_bodies.push(h);
        }
        let mut colliders = Vec::new();
        for (i, b) in model.bodies.iter().enumerate() {
            bodies[i] = bodies[sim_of[i]];
            if let Some((c, half)) = b.collider {
                // The torso is a vertical capsule reaching down to the CoM's height, so a ball
                // aimed at the CoM meets a surface whose normal lies along its flight and the push
                // goes where it was aimed; a box face would redirect oblique pushes along its normal.
                let shape = if i == TORSO {
                    ColliderBuilder::capsule_z(half[2], half[0])
                } else {
                    ColliderBuilder::cuboid(half[0], half[1], half[2])
                };
                let placed = if sim_of[i] == i {
                    shape.translation(v3(c))
                } else {
                    shape.position(rel[i] * Pose::from_translation(v3(c)))
                };
                let ch = world.insert_collider(
                    placed.density(0.0).friction(cfg.friction).collision_groups(groups(b.class)),
                    Some(bodies[i]),
                );
                colliders.push((i, ch));
            }
        }
        let mut joints = [JointRef::Frozen(0.0); N_JOINTS];
        let mut multibody = MultibodyJointHandle::invalid();
        let mut next_dof = 6; // after the free root's 6 DOFs
        let mut gains = [(0.0, 0.0); N_JOINTS];
        let mut speeds = [cfg.max_joint_speed_deg.to_radians(); N_JOINTS];
        for (k, j) in model.joints.iter().enumerate() {
            let (stiff, damp, mut torque) = if j.leg {
                (cfg.leg_stiffness, cfg.leg_damping, cfg.leg_torque_limit)
            } else {
                (cfg.arm_stiffness, cfg.arm_damping, cfg.arm_torque_limit)
            };
            if let Some(motors) = &model.motors {
                (torque, speeds[k]) = (motors[k].effort, motors[k].speed);
            }
            gains[k] = (stiff, damp);
            if frozen[k] {
                joints[k] = JointRef::Frozen(clamped[k]);
                continue;
            }
            let mut jb = RevoluteJointBuilder::new(v3(j.axis))
                .local_anchor1(v3(j.anchor))
                .local_anchor2(Vector::ZERO)
                .limits([j.min_deg.to_radians(), j.max_deg.to_radians()]);
            if cfg.motor == MotorKind::Constraint {
                jb = jb
                    .motor_model(MotorModel::ForceBased)
                    .motor_position(clamped[k], stiff, damp)
                    .motor_max_force(torque);
            }
            multibody = world
                .insert_multibody_joint(bodies[j.parent], bodies[j.child], jb)
                .expect("the robot's joints form a tree");
            joints[k] = JointRef::Multibody(multibody, next_dof);
            next_dof += 1;
        }
        let mass = model.mass();
        let mut nao = Nao {
            world,
            bodies,
            rel,
            sim_bodies,
            colliders,
            joints,
            multibody,
            ground,
            mass,
            targets: [0.0; N_JOINTS],
            gains,
            speeds,
            motor: cfg.motor,
            model,
        };
        nao.set_pose(&clamped, cfg.armature);
        nao
    }

    /// Puts every joint at `pose` (in range), at rest, with the lowest sole 1 mm above ground;
    /// sets the DOFs' damping and armature.
    fn set_pose(&mut self, pose: &JointVec, armature: f32) {
        self.targets = *pose;
        {
            let PhysicsWorld { multibody_joints, bodies, .. } = &mut self.world;
            let mb = multibody_joints.get_mut(self.multibody).expect("the robot's multibody exists").0;
            mb.forward_kinematics(bodies, true);
            // rapier's default 0.1 N·m·s/rad per angular DOF is replaced by the motors' damping
            // (in the motor constraint, or here as the implicit motor's damping).
            mb.damping_mut().fill(0.0);
            let mut disp = vec![0.0f32; mb.ndofs()];
            for (k, j) in self.joints.iter().enumerate() {
                if let JointRef::Multibody(_, dof) = j {
                    disp[*dof] = pose[k];
                    mb.armature_mut()[*dof] = armature;
                    if self.motor == MotorKind::Implicit {
                        mb.damping_mut()[*dof] = self.gains[k].1;
                    }
                }
            }
            mb.apply_displacements(&disp);
            mb.forward_kinematics(bodies, false);
        }
        if self.motor == MotorKind::Implicit {
            self.apply_targets();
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

    /// A table body's world pose (a welded body's is its simulated body's pose times its place
    /// in it).
    pub fn body_pose(&self, b: usize) -> Pose {
        *self.world.bodies[self.bodies[b]].position() * self.rel[b]
    }

    /// World positions of the four corners of a foot's sole.
    pub fn sole_points(&self, foot: usize) -> [Vector; 4] {
        let pose = self.world.bodies[self.bodies[foot]].position();
        let (hx, hy) = (SOLE_HALF[0], SOLE_HALF[1]);
        [(-hx, -hy), (-hx, hy), (hx, -hy), (hx, hy)]
            .map(|(x, y)| pose * Vector::new(SOLE_CENTRE_X + x, y, -FOOT_HEIGHT))
    }

    /// Joint angles (rad) in [`JOINTS`] order; a frozen joint reads its welded angle.
    pub fn joint_angles(&self) -> JointVec {
        let mut out = [0.0; N_JOINTS];
        for (k, j) in self.joints.iter().enumerate() {
            out[k] = match j {
                JointRef::Multibody(h, _) => {
                    let (mb, link) = self.world.multibody_joints.get(*h).expect("joint exists");
                    // A revolute joint's free axis is its local x: coordinate 3 (after the linear ones).
                    mb.link(link).expect("link exists").joint().coords()[3]
                }
                JointRef::Frozen(angle) => *angle,
            };
        }
        out
    }

    /// Commands joint targets (rad): clamped to range and rate-limited to each joint's speed
    /// limit over `dt` seconds, then handed to the motors (frozen joints ignore them). With a
    /// coupled hip (`nao-v5`) the right HipYawPitch takes the left's target: one motor.
    pub fn command(&mut self, goal: &JointVec, dt: f32) {
        let mut goal = *goal;
        if self.model.coupled_hip {
            goal[R_HIP_YAW] = goal[L_HIP_YAW];
        }
        for (k, &g) in goal.iter().enumerate() {
            let g = if g.is_finite() { g } else { self.targets[k] };
            let [lo, hi] = self.model.range(k);
            let step = self.speeds[k] * dt;
            self.targets[k] += (g.clamp(lo, hi) - self.targets[k]).clamp(-step, step);
        }
        self.apply_targets();
    }

    /// Hands the current targets to the motors: the motor constraint's target, or the implicit
    /// spring's rest angle.
    fn apply_targets(&mut self) {
        for (k, j) in self.joints.iter().enumerate() {
            let JointRef::Multibody(h, _) = j else { continue };
            let (stiff, damp) = self.gains[k];
            let (mb, link) = self.world.multibody_joints.get_mut(*h).expect("joint exists");
            let joint = &mut mb.link_mut(link).expect("link exists").joint;
            match self.motor {
                MotorKind::Constraint => {
                    joint.data.set_motor_position(JointAxis::AngX, self.targets[k], stiff, damp);
                }
                // Spatial axis 3 is the revolute joint's free angular axis (its local x).
                MotorKind::Implicit => joint.set_spring(3, stiff, self.targets[k]),
            }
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
        self.momentum_and_com().1
    }

    /// Total linear momentum (kg·m/s) and centre of mass (world, from the bodies' current poses,
    /// so it is right before the first step too) of the robot.
    pub fn momentum_and_com(&self) -> (Vector, Vector) {
        let (mut p, mut acc) = (Vector::ZERO, Vector::ZERO);
        for h in &self.sim_bodies {
            let rb = &self.world.bodies[*h];
            let mp = &rb.mass_properties().local_mprops;
            acc += (rb.position() * mp.local_com) * mp.mass();
            p += rb.linvel() * mp.mass();
        }
        (p, acc / self.mass)
    }
}
