//! The one typed run config, layered: the task's preset, then a TOML file, then CLI flags.
//! The resolved config is logged at start and saved as `config.toml` in the run directory.
//!
//! PPO defaults follow OpenAI Baselines' PPO2 MuJoCo settings (`baselines/ppo2/defaults.py`,
//! `mujoco()`), which the paper used, unless a field says otherwise.

use crate::env::Task;

mod humanoid;
pub use humanoid::*;
use serde::{Deserialize, Serialize};

/// How actors and learner take turns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Exact PPO: every batch of an update comes from the current policy version; actors wait for
    /// the next version after each batch (DD-PPO / Baselines semantics).
    Sync,
    /// Throughput: actors never wait; batches older than `max_policy_lag` versions are dropped.
    Async,
}

impl std::str::FromStr for Mode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "sync" => Ok(Mode::Sync),
            "async" => Ok(Mode::Async),
            _ => Err(format!("unknown mode `{s}`; use sync or async")),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub task: Task,
    /// Base seed of the run; every other seed is derived from it.
    pub seed: u64,
    /// Training stops once this many env steps have been used in updates.
    pub total_timesteps: u64,
    /// Actor processes that `pushback local` starts.
    pub actors: u32,
    /// Environments per actor process.
    pub envs_per_actor: u32,
    pub mode: Mode,
    /// Async mode: batches whose policy version lags the learner's by more than this are dropped.
    pub max_policy_lag: u64,
    pub ppo: PpoConfig,
    pub learner: LearnerConfig,
    pub env: EnvConfig,
}

/// PPO hyperparameters, named as in CleanRL / Baselines.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Steps per env per batch (Baselines `nsteps` = 2048).
    pub n_steps: u32,
    /// Minibatches per epoch (Baselines `nminibatches` = 32).
    pub num_minibatches: u32,
    /// Passes over each batch (Baselines `noptepochs` = 10).
    pub update_epochs: u32,
    /// Discount (Baselines `gamma` = 0.99).
    pub gamma: f64,
    /// GAE λ (Baselines `lam` = 0.95).
    pub gae_lambda: f64,
    /// Surrogate clip range ε (Baselines `cliprange` = 0.2).
    pub clip_coef: f64,
    /// Clip the value loss around the behaviour values with `clip_coef` (Baselines: yes).
    pub clip_vloss: bool,
    /// Value-loss weight (Baselines `vf_coef` = 0.5).
    pub vf_coef: f64,
    /// Entropy bonus weight (Baselines MuJoCo `ent_coef` = 0.0).
    pub ent_coef: f64,
    /// Adam step size at the start (Baselines MuJoCo `lr` = 3e-4, annealed linearly to 0).
    pub learning_rate: f64,
    /// Anneal the learning rate linearly to 0 over `total_timesteps` (Baselines MuJoCo: yes).
    pub anneal_lr: bool,
    /// Adam ε (Baselines uses 1e-5, not PyTorch's 1e-8).
    pub adam_eps: f64,
    /// Global gradient-norm clip (Baselines `max_grad_norm` = 0.5).
    pub max_grad_norm: f64,
    /// Normalise advantages per minibatch (Baselines: yes).
    pub norm_adv: bool,
    /// Stop an update's epochs early once approx KL exceeds this (Baselines: off).
    pub target_kl: Option<f64>,
    /// Width of both hidden tanh layers (Baselines `num_hidden` = 64; the paper uses 8 for JPL
    /// and WSC).
    pub hidden: u32,
    /// Initial log standard deviation of the Gaussian policy (Baselines: 0).
    pub log_std_init: f64,
    /// Normalised observations are clipped to ±this (Baselines `VecNormalize` `clipob` = 10).
    pub obs_clip: f64,
}

/// Learner-side settings: checkpoints, limits, sync timeout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearnerConfig {
    /// Write a checkpoint every this many updates (and always at the end).
    pub checkpoint_every: u64,
    /// Checkpoints kept on disk; older ones are deleted after a newer one is complete.
    pub keep_checkpoints: usize,
    /// Sync mode: seconds to wait for every connected actor's batch before updating with the
    /// batches at hand (the update is then marked partial in metrics).
    pub sync_timeout_s: f64,
    /// Registered actors at most; more get RESOURCE_EXHAUSTED.
    pub max_actors: u32,
    /// Envs per actor at most; more get RESOURCE_EXHAUSTED.
    pub max_envs_per_actor: u32,
    /// Validated batches waiting for the trainer at most; beyond, uploads wait (backpressure).
    pub queue_batches: usize,
    /// Seconds an upload waits for room in the full queue before its batch is dropped (counted
    /// as `queue_full`); the upload stream stays open, so a fast actor loses only that batch.
    pub queue_wait_s: f64,
    /// Sync mode: update once this fraction of the live actors has delivered the current
    /// version's batch (DD-PPO preempts stragglers at 0.6); 1.0 waits for all. An update without
    /// every live actor is marked partial in metrics; a straggler's late batch is dropped as stale.
    pub sync_quorum: f64,
    /// Largest gRPC message the learner decodes, in bytes (at most the build's 64 MiB cap); a
    /// larger batch gets RESOURCE_EXHAUSTED.
    pub max_message_bytes: usize,
}

/// The env section: the cart-pole, the robot, and one table per humanoid task (each defaults to
/// its preset, `HumanoidConfig::preset`). Sent to actors as TOML.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    pub cartpole: CartPoleConfig,
    pub nao: NaoConfig,
    pub stand: HumanoidConfig,
    pub walk: HumanoidConfig,
    pub jpl: HumanoidConfig,
    pub wsc: HumanoidConfig,
    pub ranp: HumanoidConfig,
    pub ras: HumanoidConfig,
    pub rau: HumanoidConfig,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            cartpole: CartPoleConfig::default(),
            nao: NaoConfig::default(),
            stand: HumanoidConfig::preset(Task::Stand),
            walk: HumanoidConfig::preset(Task::Walk),
            jpl: HumanoidConfig::preset(Task::Jpl),
            wsc: HumanoidConfig::preset(Task::Wsc),
            ranp: HumanoidConfig::preset(Task::Ranp),
            ras: HumanoidConfig::preset(Task::Ras),
            rau: HumanoidConfig::preset(Task::Rau),
        }
    }
}

impl EnvConfig {
    /// The table of a humanoid task (`None` for the cart-pole).
    pub fn humanoid(&self, task: Task) -> Option<&HumanoidConfig> {
        Some(match task {
            Task::Cartpole => return None,
            Task::Stand => &self.stand,
            Task::Walk => &self.walk,
            Task::Jpl => &self.jpl,
            Task::Wsc => &self.wsc,
            Task::Ranp => &self.ranp,
            Task::Ras => &self.ras,
            Task::Rau => &self.rau,
        })
    }

    pub fn humanoid_mut(&mut self, task: Task) -> Option<&mut HumanoidConfig> {
        Some(match task {
            Task::Cartpole => return None,
            Task::Stand => &mut self.stand,
            Task::Walk => &mut self.walk,
            Task::Jpl => &mut self.jpl,
            Task::Wsc => &mut self.wsc,
            Task::Ranp => &mut self.ranp,
            Task::Ras => &mut self.ras,
            Task::Rau => &mut self.rau,
        })
    }

    /// Deterministic TOML of this section (field order is declaration order), part of the spec
    /// hash.
    pub fn canonical_toml(&self) -> String {
        toml::to_string(self).expect("env config is plain data and always serialises")
    }
}

/// How the arm and head joints are simulated (the legs are always multibody DOFs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointKind {
    /// Reduced coordinates in the one multibody (28 DOFs in all).
    Multibody,
    /// Impulse joints hanging off the torso (the multibody keeps 18 DOFs): 2.4× faster, but with
    /// 4 solver iterations the arm chains converge poorly (an elbow commanded to −1.54 rad stops
    /// at −0.78; 16 iterations reach −1.24), so it is not the default.
    Impulse,
}

/// The NAO-sized biped: physics, motors, sensors, falls (see `env::nao`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NaoConfig {
    /// Physics step, s. 10 ms (2 per control step); see `pushback bench env --task stand` and
    /// docs/humanoid.md for stability and speed at 2, 5, 10 and 20 ms.
    pub physics_dt: f32,
    /// Control step, s: the RoboCup 3D simulator's 20 ms cycle; one env step.
    pub control_dt: f32,
    /// rapier solver iterations per physics step. They are substeps (each recomputes the
    /// multibody mass matrix), so cost is proportional to them: 3 at 10 ms (3.3 ms substeps) holds
    /// the standing robot within 0.7° at 1230 control steps/s; 4 holds 0.4° at 950.
    pub solver_iterations: usize,
    /// Arm and head joints: multibody DOFs or impulse joints (see docs/humanoid.md for the cost
    /// of each).
    pub arm_joints: JointKind,
    /// Coulomb friction of the robot and the ground (combined by rapier's average rule).
    pub friction: f32,
    /// Leg motor stiffness, N·m/rad (ForceBased: torque = k (target − θ) − d θ̇).
    pub leg_stiffness: f32,
    /// Leg motor damping, N·m·s/rad.
    pub leg_damping: f32,
    /// Leg motor torque limit, N·m.
    pub leg_torque_limit: f32,
    /// Arm and head motor stiffness, N·m/rad.
    pub arm_stiffness: f32,
    /// Arm and head motor damping, N·m·s/rad.
    pub arm_damping: f32,
    /// Arm and head motor torque limit, N·m.
    pub arm_torque_limit: f32,
    /// Joint speed limit, deg/s (RoboCup 3D: 351.77): targets move toward commands at most this fast.
    pub max_joint_speed_deg: f32,
    /// A fall: the torso origin below this height, m.
    pub fall_height: f32,
    /// A fall: the torso's up axis tilted more than this from vertical, degrees.
    pub fall_tilt_deg: f32,
    /// Uniform noise on the initial joint angles, ± degrees.
    pub reset_noise_deg: f32,
    /// Multiplier of the per-sensor Gaussian noise scales (gyro 0.01 rad/s, accelerometer
    /// 0.05 m/s², foot force 0.1 N, centre of pressure 1 mm, joints 1 mrad, CoM height 1 mm);
    /// 0 turns noise off.
    pub sensor_noise: f32,
}

impl Default for NaoConfig {
    fn default() -> Self {
        NaoConfig {
            physics_dt: 0.01,
            control_dt: 0.02,
            solver_iterations: 3,
            arm_joints: JointKind::Multibody,
            friction: 1.0,
            leg_stiffness: 60.0,
            leg_damping: 1.5,
            leg_torque_limit: 10.0,
            arm_stiffness: 20.0,
            arm_damping: 0.5,
            arm_torque_limit: 4.0,
            max_joint_speed_deg: 351.77,
            fall_height: 0.2,
            fall_tilt_deg: 50.0,
            reset_noise_deg: 0.5,
            sensor_noise: 0.0,
        }
    }
}

/// Where the ball comes from (see `env::pusher`; α is the ball velocity's angle to the walking
/// direction, counter-clockwise).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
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
    /// ‖v_ball‖, m/s. 35 (with the 0.026 kg ball, ≈ 1.5 N·s a hit) makes the walking baseline
    /// fall within 200–10,000 steps on every evaluation task; 10 is survived (docs/walking.md).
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
}

impl Default for PushConfig {
    fn default() -> Self {
        PushConfig {
            enabled: false,
            ball_mass: 0.026,
            ball_radius: 0.042,
            speed: 35.0,
            distance: 1.0,
            wait_steps: 100,
            wait_jitter_steps: 20,
            direction: PushDirection::Back,
            restitution: 0.8,
        }
    }
}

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

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            n_steps: 2048,
            num_minibatches: 32,
            update_epochs: 10,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip_coef: 0.2,
            clip_vloss: true,
            vf_coef: 0.5,
            ent_coef: 0.0,
            learning_rate: 3e-4,
            anneal_lr: true,
            adam_eps: 1e-5,
            max_grad_norm: 0.5,
            norm_adv: true,
            target_kl: None,
            hidden: 64,
            log_std_init: 0.0,
            obs_clip: 10.0,
        }
    }
}

impl Default for LearnerConfig {
    fn default() -> Self {
        LearnerConfig {
            checkpoint_every: 10,
            keep_checkpoints: 3,
            sync_timeout_s: 30.0,
            max_actors: 256,
            max_envs_per_actor: 256,
            queue_batches: 64,
            queue_wait_s: 5.0,
            sync_quorum: 1.0,
            max_message_bytes: crate::proto::MAX_MESSAGE_BYTES,
        }
    }
}

impl Default for Config {
    fn default() -> Self {
        Config::preset(Task::Cartpole)
    }
}

/// A config that fails [`Config::validate`], with the field and the reason.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("config field `{field}`: {reason}")]
pub struct ConfigError {
    pub field: &'static str,
    pub reason: String,
}

impl Config {
    /// The defaults for `task`: Baselines PPO2 MuJoCo, adjusted where the task needs it.
    pub fn preset(task: Task) -> Config {
        let mut c = Config {
            task,
            seed: 1,
            total_timesteps: 1_000_000,
            actors: 2,
            envs_per_actor: 4,
            mode: Mode::Sync,
            max_policy_lag: 2,
            ppo: PpoConfig::default(),
            learner: LearnerConfig::default(),
            env: EnvConfig::default(),
        };
        match task {
            Task::Cartpole => {
                // Cart-pole episodes are short: smaller batches give more updates per minute.
                c.total_timesteps = 200_000;
                c.ppo.n_steps = 256;
                c.ppo.num_minibatches = 8;
            }
            Task::Stand | Task::Walk | Task::Jpl | Task::Wsc | Task::Ranp | Task::Ras | Task::Rau => {
                c.ppo.n_steps = 512;
                c.ppo.num_minibatches = 16;
                // The paper's network widths: 8 units for JPL and WSC, 64 for the walking tasks.
                if matches!(task, Task::Jpl | Task::Wsc) {
                    c.ppo.hidden = 8;
                }
                // The paper's walking tasks move ten hip residuals: at std 1 (log std 0) the
                // exploration alone topples the robot in ~80 steps; std 0.37 learned RAS to
                // 2,500-step episodes in 1.5M steps (docs/results.md).
                if matches!(task, Task::Ranp | Task::Ras | Task::Rau) {
                    c.ppo.log_std_init = -1.0;
                }
            }
        }
        c
    }

    /// Layers a TOML document over the preset of the task it names (or `default_task`).
    pub fn from_toml_layered(text: &str, default_task: Task) -> Result<Config, String> {
        let file: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
        let task = match file.get("task") {
            Some(t) => t.as_str().ok_or("`task` must be a string")?.parse::<Task>()?,
            None => default_task,
        };
        let base = toml::Table::try_from(Config::preset(task)).map_err(|e| e.to_string())?;
        let merged = merge(base, file);
        merged.try_into().map_err(|e: toml::de::Error| e.to_string())
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("config is plain data and always serialises")
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        let err = |field, reason: &str| Err(ConfigError { field, reason: reason.into() });
        let p = &self.ppo;
        if p.n_steps == 0 {
            return err("ppo.n_steps", "must be at least 1");
        }
        if p.num_minibatches == 0 {
            return err("ppo.num_minibatches", "must be at least 1");
        }
        if p.update_epochs == 0 {
            return err("ppo.update_epochs", "must be at least 1");
        }
        if !(0.0..=1.0).contains(&p.gamma) {
            return err("ppo.gamma", "must be in [0, 1]");
        }
        if !(0.0..=1.0).contains(&p.gae_lambda) {
            return err("ppo.gae_lambda", "must be in [0, 1]");
        }
        if !positive(p.clip_coef) {
            return err("ppo.clip_coef", "must be positive");
        }
        if !positive(p.learning_rate) {
            return err("ppo.learning_rate", "must be positive");
        }
        if !positive(p.max_grad_norm) {
            return err("ppo.max_grad_norm", "must be positive");
        }
        if p.hidden == 0 || p.hidden > 4096 {
            return err("ppo.hidden", "must be in 1..=4096");
        }
        if !positive(p.obs_clip) {
            return err("ppo.obs_clip", "must be positive");
        }
        if self.envs_per_actor == 0 {
            return err("envs_per_actor", "must be at least 1");
        }
        if self.envs_per_actor > self.learner.max_envs_per_actor {
            return err("envs_per_actor", "exceeds learner.max_envs_per_actor");
        }
        if self.total_timesteps == 0 {
            return err("total_timesteps", "must be at least 1");
        }
        if self.learner.keep_checkpoints == 0 {
            return err("learner.keep_checkpoints", "must be at least 1");
        }
        if self.learner.queue_batches == 0 {
            return err("learner.queue_batches", "must be at least 1");
        }
        if !(positive(self.learner.sync_timeout_s) && self.learner.sync_timeout_s <= 86_400.0) {
            return err("learner.sync_timeout_s", "must be in (0, 86400] seconds (never wait forever)");
        }
        if !(self.learner.queue_wait_s >= 0.0 && self.learner.queue_wait_s <= 3_600.0) {
            return err("learner.queue_wait_s", "must be in [0, 3600] seconds");
        }
        if !(self.learner.sync_quorum > 0.0 && self.learner.sync_quorum <= 1.0) {
            return err("learner.sync_quorum", "must be in (0, 1]");
        }
        if self.learner.max_message_bytes < 1024 || self.learner.max_message_bytes > crate::proto::MAX_MESSAGE_BYTES {
            return err("learner.max_message_bytes", "must be in 1024..=67108864 (the build's cap)");
        }
        if self.learner.max_actors == 0 {
            return err("learner.max_actors", "must be at least 1");
        }
        let c = &self.env.cartpole;
        if !(c.physics_dt > 0.0 && c.control_dt >= c.physics_dt) {
            return err("env.cartpole.physics_dt", "needs 0 < physics_dt <= control_dt");
        }
        Ok(())
    }
}

/// True for finite or infinite positive numbers, false for zero, negatives and NaN.
fn positive(x: f64) -> bool {
    x > 0.0
}

fn merge(mut base: toml::Table, over: toml::Table) -> toml::Table {
    for (k, v) in over {
        match (base.remove(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => {
                base.insert(k, toml::Value::Table(merge(b, o)));
            }
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
    base
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_validates_and_round_trips() {
        let c = Config::default();
        c.validate().unwrap();
        let back = Config::from_toml_layered(&c.to_toml(), Task::Cartpole).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn layering_keeps_preset_fields() {
        let c = Config::from_toml_layered("[ppo]\ngamma = 0.9\n", Task::Cartpole).unwrap();
        assert_eq!(c.ppo.gamma, 0.9);
        assert_eq!(c.ppo.n_steps, Config::preset(Task::Cartpole).ppo.n_steps);
    }

    #[test]
    fn unknown_fields_and_bad_values_are_refused() {
        assert!(Config::from_toml_layered("[ppo]\ngama = 0.9\n", Task::Cartpole).is_err());
        let mut c = Config::default();
        c.ppo.gamma = 1.5;
        assert_eq!(c.validate().unwrap_err().field, "ppo.gamma");
    }
}
