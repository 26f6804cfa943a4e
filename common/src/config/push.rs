//! The ball pusher.

use super::ConfigError;
use super::checks::*;
use serde::{Deserialize, Serialize};

/// Where the ball comes from (see `env::pusher`; α is the ball velocity's angle to the walking
/// direction, counter-clockwise).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PushDirection {
    /// α = 0°: from behind, pushing forward.
    Back,
    /// α = 180°: from the front, pushing backward.
    Front,
    /// α = +90°: from the right, pushing left.
    Right,
    /// α = −90°: from the left, pushing right.
    Left,
    /// α drawn uniformly from [−90°, 90°] after each hit (seeded).
    Uniform,
    /// α fixed at this many degrees, −180..=180 (`direction = { angle = 22.5 }`): the
    /// capability map's single-push trials.
    Angle(f32),
}

/// The ball pusher.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PushConfig {
    pub enabled: bool,
    /// kg (the RoboCup soccer ball is 0.026).
    pub ball_mass: f32,
    /// m (the soccer ball is 0.042).
    pub ball_radius: f32,
    /// ‖v_ball‖, m/s. 53 makes the walking baseline of `DYNAMICS_VERSION` 2 (and 3) fall within
    /// 200–10,000 steps on every evaluation task (the sagittal pushes have a cliff: 50 m/s
    /// topples it about once in 20,000 steps, 53 once in 800); 10 is survived (docs/walking.md).
    pub speed: f32,
    /// R_collision: start distance from the CoM, m.
    pub distance: f32,
    /// Control steps the ball waits parked between pushes…
    pub wait_steps: u32,
    /// … plus a seeded uniform draw of 0..=this many (20 = one gait cycle: pushes meet the
    /// walk in every phase instead of always the same one).
    pub wait_jitter_steps: u32,
    pub direction: PushDirection,
    /// Ball restitution (bounciness), 0–1.
    pub restitution: f32,
    /// Launches per episode; 0 = no limit. With 1, the first push comes after `wait_steps` plus
    /// the jitter and the ball then stays parked (the capability map's single-push trials).
    /// Left out of the TOML at 0, so configs (and spec hashes) from before it are unchanged.
    #[serde(skip_serializing_if = "is_zero")]
    pub count: u32,
    /// A push-strength curriculum over training (the paper's future work); off by default and
    /// then left out of the TOML.
    #[serde(skip_serializing_if = "PushCurriculum::is_off")]
    pub curriculum: PushCurriculum,
}

/// The ball's speed during training starts at `start` and rises by `step` (up to `ceiling`)
/// whenever the policy's training steps per fall over the learner's fall window reaches
/// `promote_steps_per_fall`, at most once every `min_updates` updates (so the window has
/// refilled at the new speed before it is judged again). The learner decides, for every actor
/// at once, and sends the speed with the weights; `speed` is then the evaluation's, not the
/// training's. Global and adaptive, like legged_gym's terrain levels but for the whole run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PushCurriculum {
    pub enabled: bool,
    /// m/s.
    pub start: f32,
    /// m/s.
    pub ceiling: f32,
    /// m/s per promotion.
    pub step: f32,
    /// Training steps per fall (`charts/steps_per_fall`) that earn a promotion.
    pub promote_steps_per_fall: f64,
    /// Updates at one speed before the next promotion can come.
    pub min_updates: u32,
}

impl Default for PushCurriculum {
    fn default() -> Self {
        PushCurriculum {
            enabled: false,
            start: 40.0,
            ceiling: 70.0,
            step: 2.0,
            promote_steps_per_fall: 4000.0,
            min_updates: 10,
        }
    }
}

impl PushCurriculum {
    fn is_off(&self) -> bool {
        !self.enabled
    }

    pub fn validate(&self, at: &str) -> Result<(), ConfigError> {
        positive(at, "start", self.start.into())?;
        positive(at, "ceiling", self.ceiling.into())?;
        positive(at, "step", self.step.into())?;
        positive(at, "promote_steps_per_fall", self.promote_steps_per_fall)?;
        at_least_one(at, "min_updates", self.min_updates.into())?;
        if self.start > self.ceiling {
            return Err(ConfigError {
                field: field(at, "start"),
                reason: format!("is {} m/s, above the ceiling of {} m/s", self.start, self.ceiling),
            });
        }
        Ok(())
    }
}

impl Default for PushConfig {
    fn default() -> Self {
        PushConfig {
            enabled: false,
            ball_mass: 0.026,
            ball_radius: 0.042,
            speed: 53.0,
            distance: 1.0,
            wait_steps: 100,
            wait_jitter_steps: 20,
            direction: PushDirection::Back,
            restitution: 0.8,
            count: 0,
            curriculum: PushCurriculum::default(),
        }
    }
}

fn is_zero(n: &u32) -> bool {
    *n == 0
}

impl PushConfig {
    pub fn validate(&self, at: &str) -> Result<(), ConfigError> {
        positive(at, "ball_mass", self.ball_mass.into())?;
        positive(at, "ball_radius", self.ball_radius.into())?;
        // The ball flies `distance` at `speed`; at 0 m/s it would never arrive.
        positive(at, "speed", self.speed.into())?;
        positive(at, "distance", self.distance.into())?;
        if let PushDirection::Angle(a) = self.direction {
            within(at, "direction.angle", a.into(), -180.0, 180.0)?;
        }
        within(at, "restitution", self.restitution.into(), 0.0, 1.0)?;
        self.curriculum.validate(&field(at, "curriculum"))
    }
}
