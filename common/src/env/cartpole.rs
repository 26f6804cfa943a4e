//! A cart-pole in rapier3d: a cart on a rail (prismatic joint along x, driven by a velocity motor
//! with a force limit) carrying a pole on a revolute joint about y. Reduced-coordinate multibody
//! joints keep the rail and hinge exact. No colliders: nothing here touches anything, so the
//! broad phase has nothing to do and the step costs only the two-DOF multibody solve.
//!
//! World frame: z up, gravity −9.81 m/s² along z.
//!
//! Observation: cart position (m), cart velocity (m/s), pole angle from upright (rad, positive
//! tilts toward +x), pole angular velocity (rad/s). Action: one value in [−1, 1], the motor's
//! target velocity as a fraction of `max_speed`. Reward: 1 per step while the pole is up.
//! Terminates when the pole passes `angle_limit_deg` or the cart leaves ±`x_limit`; truncates
//! after `time_limit_steps`.

use super::{Env, EpisodeEnd, StepOutcome};
use crate::config::{CartPoleConfig, EnvConfig};
use crate::ids::Seed;
use crate::spec::EnvSpec;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

/// Bumped when the dynamics, observation or reward change meaning.
const DYNAMICS_VERSION: u32 = 1;

pub struct CartPole {
    cfg: CartPoleConfig,
    spec: EnvSpec,
    world: PhysicsWorld,
    cart: RigidBodyHandle,
    pole: RigidBodyHandle,
    rail: MultibodyJointHandle,
    steps: u32,
}

impl CartPole {
    pub fn new(cfg: CartPoleConfig, env_config: &EnvConfig) -> Self {
        let spec = EnvSpec {
            task: "cartpole".into(),
            obs_names: ["cart_x", "cart_vx", "pole_angle", "pole_angvel"].map(String::from).to_vec(),
            action_names: vec!["cart_target_velocity".into()],
            env_config_toml: env_config.canonical_toml(),
            dynamics_version: DYNAMICS_VERSION,
        };
        let (world, cart, pole, rail) = build_world(&cfg);
        let mut env = CartPole { cfg, spec, world, cart, pole, rail, steps: 0 };
        env.reset(Seed(0));
        env
    }

    fn pole_angle(&self) -> f32 {
        // The pole's long axis is its local z; its tilt toward +x is the angle about y.
        let up = self.world.bodies[self.pole].rotation() * Vector::Z;
        up.x.atan2(up.z)
    }
}

/// Mass properties of a solid box of `mass` kg and half extents `h` m, centred on the body.
/// (`MassProperties::from_cuboid` takes a density, not a mass.)
fn box_mass(mass: f32, h: Vector) -> MassProperties {
    let i = |a: f32, b: f32| mass * (4.0 * a * a + 4.0 * b * b) / 12.0;
    MassProperties::new(Vector::ZERO, mass, Vector::new(i(h.y, h.z), i(h.x, h.z), i(h.x, h.y)))
}

fn build_world(cfg: &CartPoleConfig) -> (PhysicsWorld, RigidBodyHandle, RigidBodyHandle, MultibodyJointHandle) {
    let mut world = PhysicsWorld::new();
    world.integration_parameters.dt = cfg.physics_dt;
    world.gravity = Vector::new(0.0, 0.0, -9.81);
    let ground = world.insert_body(RigidBodyBuilder::fixed());
    let cart = world.insert_body(
        RigidBodyBuilder::dynamic()
            .additional_mass_properties(box_mass(cfg.cart_mass, Vector::new(0.25, 0.15, 0.1)))
            .linear_damping(0.0)
            .angular_damping(0.0)
            .can_sleep(false),
    );
    let l = cfg.pole_half_length;
    let pole = world.insert_body(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(0.0, 0.0, l))
            .additional_mass_properties(box_mass(cfg.pole_mass, Vector::new(0.02, 0.02, l)))
            .linear_damping(0.0)
            .angular_damping(0.0)
            .can_sleep(false),
    );
    let rail_joint = PrismaticJointBuilder::new(Vector::X)
        .motor_model(MotorModel::ForceBased)
        .motor_velocity(0.0, cfg.motor_damping)
        .motor_max_force(cfg.max_force);
    let rail = world
        .insert_multibody_joint(ground, cart, rail_joint)
        .expect("a fixed ground and a free cart always form a valid multibody");
    let hinge =
        RevoluteJointBuilder::new(Vector::Y).local_anchor1(Vector::ZERO).local_anchor2(Vector::new(0.0, 0.0, -l));
    world.insert_multibody_joint(cart, pole, hinge).expect("the pole hangs off the cart, a tree");
    (world, cart, pole, rail)
}

impl Env for CartPole {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Seed) {
        let (world, cart, pole, rail) = build_world(&self.cfg);
        self.world = world;
        self.cart = cart;
        self.pole = pole;
        self.rail = rail;
        self.steps = 0;
        let mut rng = ChaCha8Rng::seed_from_u64(seed.0);
        let r = self.cfg.init_range;
        let mut draw = || rng.random_range(-r..=r);
        let (x, theta, vx, omega) = (draw(), draw(), draw(), draw());
        let (mb, _) = self.world.multibody_joints.get_mut(self.rail).expect("the rail joint was just inserted");
        // Settle the root type (the ground is fixed) before touching coordinates; then the
        // generalised coordinates are exactly [rail x, hinge angle about +y].
        mb.forward_kinematics(&self.world.bodies, true);
        debug_assert_eq!(mb.ndofs(), 2);
        // rapier gives angular multibody DOFs a default damping of 0.1 N·m·s/rad for stability;
        // next to a 0.03 kg·m² pole that halves the fall rate. The hinge here is frictionless.
        mb.damping_mut().fill(0.0);
        mb.apply_displacements(&[x, theta]);
        let mut vel = mb.generalized_velocity_mut();
        vel[0] = vx;
        vel[1] = omega;
        mb.forward_kinematics(&self.world.bodies, false);
        mb.update_rigid_bodies(&mut self.world.bodies, false);
    }

    fn step(&mut self, action: &[f32]) -> StepOutcome {
        let a = action.first().copied().unwrap_or(0.0);
        let a = if a.is_finite() { a.clamp(-1.0, 1.0) } else { 0.0 };
        if let Some((mb, link)) = self.world.multibody_joints.get_mut(self.rail)
            && let Some(link) = mb.link_mut(link)
        {
            link.joint.data.set_motor_velocity(JointAxis::LinX, a * self.cfg.max_speed, self.cfg.motor_damping);
        }
        let substeps = (self.cfg.control_dt / self.cfg.physics_dt).round().max(1.0) as usize;
        for _ in 0..substeps {
            self.world.step();
        }
        self.steps += 1;
        let mut obs = [0.0f32; 4];
        self.observe(&mut obs);
        let end = if obs.iter().any(|v| !v.is_finite()) {
            Some(EpisodeEnd::NonFinite)
        } else if obs[2].abs() > self.cfg.angle_limit_deg.to_radians() || obs[0].abs() > self.cfg.x_limit {
            Some(EpisodeEnd::Terminated)
        } else if self.steps >= self.cfg.time_limit_steps {
            Some(EpisodeEnd::Truncated)
        } else {
            None
        };
        StepOutcome { reward: 1.0, end }
    }

    fn observe(&self, out: &mut [f32]) {
        // Read the generalised state directly: exact, and valid right after a reset (before a
        // step has copied velocities into the rigid bodies).
        let (mb, _) = self.world.multibody_joints.get(self.rail).expect("the rail joint exists");
        let v = mb.generalized_velocity();
        out[0] = self.world.bodies[self.cart].translation().x;
        out[1] = v[0];
        out[2] = self.pole_angle();
        out[3] = v[1];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env() -> CartPole {
        let cfg = EnvConfig::default();
        CartPole::new(cfg.cartpole.clone(), &cfg)
    }

    fn rollout(env: &mut CartPole, seed: u64, action: f32) -> (u32, Vec<u32>) {
        env.reset(Seed(seed));
        let mut obs = [0.0; 4];
        let mut bits = Vec::new();
        for n in 1..=1000 {
            let out = env.step(&[action]);
            env.observe(&mut obs);
            bits.extend(obs.iter().map(|v| v.to_bits()));
            if out.end.is_some() {
                return (n, bits);
            }
        }
        (1000, bits)
    }

    #[test]
    fn pole_falls_without_control() {
        let mut e = env();
        let (n, _) = rollout(&mut e, 3, 0.0);
        assert!(n < 200, "an unactuated pole should fall well before the time limit, lasted {n}");
    }

    #[test]
    fn same_seed_same_trace() {
        let mut a = env();
        let mut b = env();
        assert_eq!(rollout(&mut a, 11, 0.3).1, rollout(&mut b, 11, 0.3).1);
        assert_ne!(rollout(&mut a, 11, 0.3).1, rollout(&mut b, 12, 0.3).1);
    }

    #[test]
    fn pushing_the_cart_tilts_the_pole_backwards() {
        let mut e = env();
        e.reset(Seed(5));
        let mut obs = [0.0; 4];
        e.observe(&mut obs);
        let start = obs[2];
        for _ in 0..5 {
            e.step(&[1.0]);
        }
        e.observe(&mut obs);
        assert!(obs[1] > 0.1, "cart should move toward +x, vx = {}", obs[1]);
        assert!(obs[2] < start, "pole should lean back (−angle) when the cart accelerates");
    }

    #[test]
    fn time_limit_truncates() {
        let mut cfg = EnvConfig::default();
        cfg.cartpole.time_limit_steps = 3;
        cfg.cartpole.init_range = 0.0;
        let mut e = CartPole::new(cfg.cartpole.clone(), &cfg);
        e.reset(Seed(1));
        assert_eq!(e.step(&[0.0]).end, None);
        assert_eq!(e.step(&[0.0]).end, None);
        assert_eq!(e.step(&[0.0]).end, Some(EpisodeEnd::Truncated));
    }
}
