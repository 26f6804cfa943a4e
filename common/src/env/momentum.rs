//! A fidelity check of the physics itself: the robot floating (gravity off, ground disabled)
//! while its motors swing every joint back and forth. Only internal forces act, so its total
//! linear momentum must stay zero and its centre of mass must stay put; whatever they gain is
//! the solver's error (too few iterations, too long a step).

use super::nao::Nao;
use crate::config::NaoConfig;
use crate::robot::{JointVec, standing_pose};
use rapier3d::prelude::InteractionGroups;

/// What the floating robot gained.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MomentumLeak {
    /// Largest total linear momentum seen, kg·m/s (the robot's 4.6 kg at 1 cm/s is 0.046),
    /// from the bodies' velocities.
    pub max_momentum: f32,
    /// Centre-of-mass displacement between the same joint configuration at the start and at the
    /// end (the ends of the first and the last "+" half period), m. rapier integrates the free
    /// root's position so that the CoM measured from body poses wobbles by up to a few cm with
    /// the torso's orientation; comparing equal configurations leaves the net drift.
    pub com_drift: f32,
}

/// Swings every simulated joint to ±`amplitude` rad about the standing pose, flipping every
/// half second, for `half_periods` half seconds (odd, so it starts and ends on "+"), with
/// `cfg`'s physics step, iterations and motors.
pub fn momentum_leak(cfg: &NaoConfig, amplitude: f32, half_periods: usize) -> MomentumLeak {
    let stance = standing_pose();
    let mut nao = Nao::new(cfg, &stance);
    nao.world.gravity = rapier3d::prelude::Vector::ZERO;
    let ground = nao.ground;
    nao.world.colliders[ground].set_collision_groups(InteractionGroups::none());
    let per_half = (0.5 / cfg.physics_dt).round().max(1.0) as usize;
    let mut max_momentum = 0.0f32;
    let mut plus_ends = Vec::new();
    for half in 0..half_periods {
        let sign = if half % 2 == 0 { 1.0 } else { -1.0 };
        let goal: JointVec = std::array::from_fn(|k| stance[k] + sign * amplitude);
        for _ in 0..per_half {
            nao.command(&goal, cfg.physics_dt);
            nao.world.step();
            max_momentum = max_momentum.max(nao.momentum_and_com().0.length());
        }
        if half % 2 == 0 {
            plus_ends.push(nao.momentum_and_com().1);
        }
    }
    let com_drift = match (plus_ends.first(), plus_ends.last()) {
        (Some(a), Some(b)) => (*b - *a).length(),
        _ => 0.0,
    };
    MomentumLeak { max_momentum, com_drift }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The probe can tell: a fine step with many iterations barely leaks.
    #[test]
    fn a_fine_step_conserves_momentum() {
        let fine = NaoConfig { physics_dt: 0.002, solver_iterations: 10, ..NaoConfig::dynamics_v1() };
        let leak = momentum_leak(&fine, 0.6, 9);
        assert!(leak.max_momentum < 0.03 && leak.com_drift < 0.02, "{leak:?}");
    }

    /// The default model leaks no more than the model it replaced (DYNAMICS_VERSION 1), at both
    /// swing amplitudes.
    #[test]
    fn the_default_model_leaks_no_more_than_v1() {
        for amplitude in [0.6, 0.2] {
            let now = momentum_leak(&NaoConfig::default(), amplitude, 9);
            let v1 = momentum_leak(&NaoConfig::dynamics_v1(), amplitude, 9);
            assert!(
                now.max_momentum <= v1.max_momentum && now.com_drift <= v1.com_drift,
                "±{amplitude} rad: now {now:?}, v1 {v1:?}"
            );
        }
    }
}
