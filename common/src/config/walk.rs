//! The walking engine and its command.

use super::ConfigError;
use super::checks::*;
use serde::{Deserialize, Serialize};

/// A walking command in the robot's frame (the walking engine clamps it to its limits).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WalkCommand {
    /// Forward speed, m/s.
    pub vx: f32,
    /// Leftward speed, m/s.
    pub vy: f32,
    /// Turn rate, rad/s, counter-clockwise.
    pub omega: f32,
}

/// The model-based walking engine (`walk`): ZMP preview control of a linear inverted pendulum,
/// footsteps from the command, analytic leg IK. Lengths in m, times in s, angles in rad.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WalkConfig {
    /// One step (double support + single support), s.
    pub step_period: f32,
    /// Fraction of a step with both feet on the ground (the ZMP moves between the feet).
    pub double_support_ratio: f32,
    /// Peak swing-foot lift, m.
    pub step_height: f32,
    /// CoM height above the soles for the pendulum model and the posture, m (0.26 bends the
    /// knees like the walk-ready pose).
    pub com_height: f32,
    /// Lateral distance between the ankles when standing, m (the hips are 0.1 apart).
    pub foot_separation: f32,
    /// Reference ZMP under a support foot: forward of the ankle, m (the sole centre is 0.02 ahead).
    pub zmp_offset_x: f32,
    /// Reference ZMP moved from the ankle toward the other foot, m. This sets the lateral sway:
    /// larger insets sway less.
    pub zmp_inset_y: f32,
    /// Forward lean of the torso, rad.
    pub torso_pitch: f32,
    /// Command limits: forward, backward (negative), sideways (±), turn (±, rad/s).
    pub max_vx: f32,
    pub min_vx: f32,
    pub max_vy: f32,
    pub max_omega: f32,
    /// Speed change between consecutive steps is limited to these accelerations: m/s², rad/s².
    pub max_acceleration: f32,
    pub max_angular_acceleration: f32,
    /// Hold the odometry heading: the IMU heading's drift from the planned one is turned back by
    /// `heading_gain` (rad/s per rad) on the next steps.
    pub heading_hold: bool,
    pub heading_gain: f32,
    /// Preview horizon, s.
    pub preview_horizon: f32,
    /// Jerk weight of the preview controller relative to the ZMP error (unit weight).
    pub preview_jerk_weight: f32,
    /// First weight shift when starting to walk, and the last when stopping, s.
    pub start_stop_duration: f32,
    /// Blend from the initial joint angles to the engine's posture at reset, s (a jump to a new
    /// pose at full joint speed throws the robot over).
    pub pose_ramp: f32,
    /// Shoulder pitch swing per metre of fore-aft foot separation, rad/m (arms swing opposite
    /// to the legs; 0 holds them).
    pub arm_swing: f32,
    /// Add each leg joint's static gravity torque / motor stiffness to its target, so the
    /// compliant motors hold the planned posture under load (see `walk` module doc).
    pub compliance_compensation: bool,
    /// Solve a swinging leg's IK in the torso's measured attitude, so the foot lands flat and
    /// where planned even when the torso tilts. Off: it cut the in-place forward creep from
    /// 3 m to 0.8 m per 30 s but the feedback made the walk fall (docs/walking.md).
    pub tilt_compensation: bool,
    /// Feedback of the torso's measured attitude to the ankles (see `walk` module doc).
    pub stabilizer: bool,
    /// Ankle pitch per rad of torso pitch error, and per rad/s of pitch rate.
    pub stab_pitch_gain: f32,
    pub stab_pitch_rate_gain: f32,
    /// Ankle roll per rad of torso roll error, and per rad/s of roll rate.
    pub stab_roll_gain: f32,
    pub stab_roll_rate_gain: f32,
}

impl Default for WalkConfig {
    fn default() -> Self {
        WalkConfig {
            step_period: 0.2,
            double_support_ratio: 0.25,
            step_height: 0.035,
            com_height: 0.26,
            foot_separation: 0.1,
            zmp_offset_x: 0.02,
            zmp_inset_y: 0.01,
            torso_pitch: 0.0,
            max_vx: 0.35,
            min_vx: -0.2,
            max_vy: 0.1,
            max_omega: 0.6,
            max_acceleration: 0.25,
            max_angular_acceleration: 1.0,
            heading_hold: true,
            heading_gain: 1.0,
            preview_horizon: 1.6,
            preview_jerk_weight: 1e-6,
            start_stop_duration: 0.5,
            pose_ramp: 0.5,
            arm_swing: 1.5,
            compliance_compensation: true,
            tilt_compensation: false,
            stabilizer: true,
            stab_pitch_gain: 0.0,
            stab_pitch_rate_gain: 0.05,
            stab_roll_gain: 0.0,
            stab_roll_rate_gain: 0.05,
        }
    }
}

impl WalkCommand {
    pub fn validate(&self, at: &str) -> Result<(), ConfigError> {
        finite(at, "vx", self.vx.into())?;
        finite(at, "vy", self.vy.into())?;
        finite(at, "omega", self.omega.into())
    }
}

impl WalkConfig {
    pub fn validate(&self, at: &str) -> Result<(), ConfigError> {
        positive(at, "step_period", self.step_period.into())?;
        // A step of only double support never lifts a foot.
        within(at, "double_support_ratio", self.double_support_ratio.into(), 0.0, 0.95)?;
        for (key, x) in [
            ("com_height", self.com_height),
            ("foot_separation", self.foot_separation),
            ("max_acceleration", self.max_acceleration),
            ("max_angular_acceleration", self.max_angular_acceleration),
            ("preview_jerk_weight", self.preview_jerk_weight),
        ] {
            positive(at, key, x.into())?;
        }
        for (key, x) in [
            ("step_height", self.step_height),
            ("max_vx", self.max_vx),
            ("max_vy", self.max_vy),
            ("max_omega", self.max_omega),
            ("heading_gain", self.heading_gain),
            ("start_stop_duration", self.start_stop_duration),
            ("pose_ramp", self.pose_ramp),
        ] {
            non_negative(at, key, x.into())?;
        }
        if !(self.min_vx.is_finite() && self.min_vx <= 0.0) {
            return Err(ConfigError {
                field: field(at, "min_vx"),
                reason: format!("is {}, it must be finite and at most 0 (the fastest backward speed)", self.min_vx),
            });
        }
        // The preview gains are solved over the horizon's control steps at every reset.
        positive(at, "preview_horizon", self.preview_horizon.into())?;
        within(at, "preview_horizon", self.preview_horizon.into(), 0.0, 10.0)?;
        for (key, x) in [
            ("zmp_offset_x", self.zmp_offset_x),
            ("zmp_inset_y", self.zmp_inset_y),
            ("torso_pitch", self.torso_pitch),
            ("arm_swing", self.arm_swing),
            ("stab_pitch_gain", self.stab_pitch_gain),
            ("stab_pitch_rate_gain", self.stab_pitch_rate_gain),
            ("stab_roll_gain", self.stab_roll_gain),
            ("stab_roll_rate_gain", self.stab_roll_rate_gain),
        ] {
            finite(at, key, x.into())?;
        }
        Ok(())
    }
}
