//! The cart-pole smoke-test env.

use super::ConfigError;
use super::checks::*;
use serde::{Deserialize, Serialize};

/// Cart-pole parameters (units in names or docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CartPoleConfig {
    /// Physics step, s.
    pub physics_dt: f32,
    /// Control step, s (one env step).
    pub control_dt: f32,
    /// kg
    pub cart_mass: f32,
    /// kg
    pub pole_mass: f32,
    /// m (the pole is twice this long)
    pub pole_half_length: f32,
    /// Motor target velocity at action 1, m/s.
    pub max_speed: f32,
    /// Velocity-motor gain, N·s/m.
    pub motor_damping: f32,
    /// Motor force limit, N.
    pub max_force: f32,
    /// Termination when |pole angle| exceeds this, degrees.
    pub angle_limit_deg: f32,
    /// Termination when |cart x| exceeds this, m.
    pub x_limit: f32,
    /// Truncation after this many control steps.
    pub time_limit_steps: u32,
    /// Initial state drawn uniformly from ±this for each of the 4 state variables.
    pub init_range: f32,
}

impl Default for CartPoleConfig {
    fn default() -> Self {
        // Masses, lengths and limits of Gymnasium's CartPole-v1; the motor replaces its bang-bang
        // 10 N force with a velocity servo limited to the same 10 N.
        CartPoleConfig {
            physics_dt: 0.01,
            control_dt: 0.02,
            cart_mass: 1.0,
            pole_mass: 0.1,
            pole_half_length: 0.5,
            max_speed: 2.0,
            motor_damping: 20.0,
            max_force: 10.0,
            angle_limit_deg: 12.0,
            x_limit: 2.4,
            time_limit_steps: 500,
            init_range: 0.05,
        }
    }
}

impl CartPoleConfig {
    pub fn validate(&self, at: &str) -> Result<(), ConfigError> {
        steps_divide(at, self.physics_dt, self.control_dt)?;
        for (key, x) in [
            ("cart_mass", self.cart_mass),
            ("pole_mass", self.pole_mass),
            ("pole_half_length", self.pole_half_length),
            ("max_speed", self.max_speed),
            ("max_force", self.max_force),
            ("angle_limit_deg", self.angle_limit_deg),
            ("x_limit", self.x_limit),
        ] {
            positive(at, key, x.into())?;
        }
        non_negative(at, "motor_damping", self.motor_damping.into())?;
        non_negative(at, "init_range", self.init_range.into())?;
        at_least_one(at, "time_limit_steps", self.time_limit_steps.into())
    }
}
