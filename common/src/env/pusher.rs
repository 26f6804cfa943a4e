//! The ball pusher (paper Fig. 1 and Fig. 4). A dynamic ball waits parked, is placed at distance
//! `distance` (R_collision) from the robot's CoM on the side the push comes from, flies at
//! `speed` toward where the CoM is *now* (its velocity is set every control cycle during the
//! approach, as the RoboCup trainer does), hits the robot through contact, and after the control
//! cycle of contact flies back to its start without colliding, parks, and repeats after
//! `wait_steps` plus a seeded uniform 0..=`wait_jitter_steps` (so pushes do not lock onto one
//! phase of the gait, whose period divides round waits). The ball never touches the ground (its collision groups exclude it) and feels no
//! gravity, so nothing but the robot changes its aim.
//!
//! α is the angle of the ball's velocity relative to the robot's walking direction (its heading),
//! counter-clockwise positive: α = 0° comes from behind and pushes forward; +90° comes from the
//! robot's right and pushes it to the left. The impulse the robot received is measured from the
//! contact impulses (N·s) and reported per hit.

use crate::config::{PushConfig, PushDirection};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

/// One push, as measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Commanded direction, radians.
    pub alpha: f32,
    /// Impulse the robot received from the ball, world frame, N·s.
    pub impulse: Vector,
    /// The robot's heading (unit, horizontal) at the hit.
    pub heading: Vector,
}

impl Hit {
    /// Direction of the measured horizontal impulse relative to the heading, radians.
    pub fn measured_alpha(&self) -> f32 {
        let h = self.heading;
        let i = self.impulse;
        (h.x * i.y - h.y * i.x).atan2(h.x * i.x + h.y * i.y)
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    Parked {
        steps_left: u32,
    },
    Approach {
        steps: u32,
    },
    Return,
    /// `count` launches are spent: parked for the rest of the episode.
    Done,
}

/// Where a parked ball waits (below the ground, colliding with nothing).
const PARK: Vector = Vector::new(0.0, 0.0, -5.0);

pub struct Pusher {
    cfg: PushConfig,
    pub ball: RigidBodyHandle,
    collider: ColliderHandle,
    phase: Phase,
    alpha: f32,
    start: Vector,
    contact: Vector,
    touched: bool,
    pub hits: u32,
    launches: u32,
    /// A speed set while the ball was in flight, taken when it parks.
    next_speed: Option<f32>,
}

impl Pusher {
    /// Adds the ball to `world`, parked; the first push comes after `wait_steps`.
    pub fn new(cfg: &PushConfig, world: &mut PhysicsWorld, rng: &mut ChaCha8Rng, robot_groups: Group) -> Self {
        let ball = world.insert_body(
            RigidBodyBuilder::dynamic().translation(PARK).gravity_scale(0.0).ccd_enabled(true).can_sleep(false),
        );
        let collider = world.insert_collider(
            ColliderBuilder::ball(cfg.ball_radius)
                .density(0.0)
                .mass(cfg.ball_mass)
                .restitution(cfg.restitution)
                // The documented restitution is the one that acts: rapier's default rule would
                // average it with the robot's 0.
                .restitution_combine_rule(CoefficientCombineRule::Max)
                .friction(0.0)
                .collision_groups(InteractionGroups::new(super::nao::G_BALL, robot_groups, InteractionTestMode::And))
                .enabled(false),
            Some(ball),
        );
        let mut p = Pusher {
            cfg: cfg.clone(),
            ball,
            collider,
            phase: Phase::Parked { steps_left: cfg.wait_steps + rng.random_range(0..=cfg.wait_jitter_steps) },
            alpha: 0.0,
            start: PARK,
            contact: Vector::ZERO,
            touched: false,
            hits: 0,
            launches: 0,
            next_speed: None,
        };
        p.alpha = p.draw_alpha(rng);
        p
    }

    fn draw_alpha(&self, rng: &mut ChaCha8Rng) -> f32 {
        match self.cfg.direction {
            PushDirection::Back => 0.0,
            PushDirection::Front => std::f32::consts::PI,
            PushDirection::Right => std::f32::consts::FRAC_PI_2,
            PushDirection::Left => -std::f32::consts::FRAC_PI_2,
            PushDirection::Uniform => rng.random_range(-90.0f32..=90.0).to_radians(),
            PushDirection::Angle(deg) => deg.to_radians(),
        }
    }

    /// The speed of the next launch on (a ball in flight keeps its own).
    pub fn set_speed(&mut self, speed: f32) {
        if matches!(self.phase, Phase::Parked { .. } | Phase::Done) {
            self.cfg.speed = speed;
        } else {
            self.next_speed = Some(speed);
        }
    }

    /// The ball is flying toward the robot (for renderers).
    pub fn active(&self) -> bool {
        !matches!(self.phase, Phase::Parked { .. } | Phase::Done)
    }

    fn set_ball(&self, world: &mut PhysicsWorld, pos: Option<Vector>, vel: Vector, collide: bool) {
        let rb = &mut world.bodies[self.ball];
        if let Some(p) = pos {
            rb.set_translation(p, true);
        }
        rb.set_linvel(vel, true);
        rb.set_angvel(Vector::ZERO, true);
        world.colliders[self.collider].set_enabled(collide);
    }

    /// Launches or steers the ball; call once per control cycle before the physics steps.
    pub fn before_control_step(&mut self, world: &mut PhysicsWorld, com: Vector, heading: Vector) {
        self.touched = false;
        self.contact = Vector::ZERO;
        match self.phase {
            Phase::Parked { steps_left: 0 } => {
                let d = Rotation::from_rotation_z(self.alpha) * heading;
                self.start = com - d * self.cfg.distance;
                self.set_ball(world, Some(self.start), d * self.cfg.speed, true);
                self.phase = Phase::Approach { steps: 0 };
                self.launches += 1;
            }
            Phase::Parked { .. } | Phase::Done => {}
            Phase::Approach { .. } => {
                let pos = world.bodies[self.ball].translation();
                let aim = (com - pos).normalize_or_zero();
                self.set_ball(world, None, aim * self.cfg.speed, true);
            }
            Phase::Return => {
                let pos = world.bodies[self.ball].translation();
                let to_start = self.start - pos;
                self.set_ball(world, None, to_start.normalize_or_zero() * self.cfg.speed, false);
            }
        }
    }

    /// Adds this physics step's ball–robot contact impulses; call after every `world.step()`.
    pub fn after_physics_step(&mut self, world: &PhysicsWorld) {
        if !matches!(self.phase, Phase::Approach { .. }) {
            return;
        }
        for pair in world.narrow_phase.contact_pairs_with(self.collider) {
            // `total_impulse` is what collider2 received; the robot is the other collider.
            let on_ball = if pair.collider2 == self.collider { pair.total_impulse() } else { -pair.total_impulse() };
            if on_ball.length_squared() > 0.0 {
                self.contact -= on_ball;
                self.touched = true;
            }
        }
    }

    /// Advances the cycle after a control step; returns the hit if the ball struck in it.
    pub fn after_control_step(
        &mut self,
        world: &mut PhysicsWorld,
        heading: Vector,
        control_dt: f32,
        rng: &mut ChaCha8Rng,
    ) -> Option<Hit> {
        match self.phase {
            Phase::Parked { steps_left } => {
                self.phase = Phase::Parked { steps_left: steps_left.saturating_sub(1) };
                None
            }
            Phase::Approach { steps } => {
                let limit = (3.0 * self.cfg.distance / (self.cfg.speed * control_dt)).ceil() as u32 + 10;
                if self.touched {
                    self.hits += 1;
                    let hit = Hit { alpha: self.alpha, impulse: self.contact, heading };
                    self.phase = Phase::Return;
                    world.colliders[self.collider].set_enabled(false);
                    Some(hit)
                } else {
                    self.phase = if steps + 1 >= limit { Phase::Return } else { Phase::Approach { steps: steps + 1 } };
                    None
                }
            }
            Phase::Return => {
                let pos = world.bodies[self.ball].translation();
                if (self.start - pos).length() <= self.cfg.speed * control_dt {
                    self.set_ball(world, Some(PARK), Vector::ZERO, false);
                    if let Some(v) = self.next_speed.take() {
                        self.cfg.speed = v;
                    }
                    if self.cfg.count > 0 && self.launches >= self.cfg.count {
                        self.phase = Phase::Done;
                        return None;
                    }
                    self.alpha = self.draw_alpha(rng);
                    let wait = self.cfg.wait_steps + rng.random_range(0..=self.cfg.wait_jitter_steps);
                    self.phase = Phase::Parked { steps_left: wait };
                }
                None
            }
            Phase::Done => None,
        }
    }
}
