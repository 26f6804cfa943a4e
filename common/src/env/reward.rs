//! Rewards: the paper's eq. 2 (survival) and the RAS/RAU physics reward.

use super::sensors;
use crate::config::{RewardConfig, RewardKind, RewardTerm, SpeedGate};

/// exp(−c (x − x₀)²): 1 at the target, strictly decreasing in |x − x₀| for c > 0.
pub fn term(x: f32, t: &RewardTerm) -> f32 {
    let d = x - t.target;
    (-t.c * d * d).exp()
}

/// The speed gate's factor for an averaged forward speed `v` (m/s) against the command.
pub fn speed_factor(gate: &SpeedGate, v: f32, commanded: f32) -> f32 {
    term(v, &RewardTerm { target: commanded, c: gate.c })
}

/// The reward of a step that left the robot standing, from its observation, times the speed
/// gate's `speed_factor` (1 where the task has no gate).
pub fn alive(cfg: &RewardConfig, obs: &[f32], speed_factor: f32) -> f32 {
    speed_factor * alive_ungated(cfg, obs)
}

fn alive_ungated(cfg: &RewardConfig, obs: &[f32]) -> f32 {
    match cfg.kind {
        RewardKind::Survival => cfg.factor,
        RewardKind::Physics => {
            let mut r = term(obs[sensors::COM_HEIGHT], &cfg.com_height);
            for i in 0..3 {
                r += term(obs[sensors::GYRO + i], &cfg.gyro[i]) + term(obs[sensors::ACC + i], &cfg.acc[i]);
            }
            cfg.factor * r
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn each_term_is_one_at_its_target_and_strictly_decreasing_away(target in -10.0f32..10.0, c in 0.01f32..100.0, d1 in 0.0f32..1.0, extra in 0.001f32..1.0) {
            let t = RewardTerm { target, c };
            prop_assert_eq!(term(target, &t), 1.0);
            let d2 = d1 + extra;
            // Both sides, and strictly smaller further out (while it has not underflowed to 0).
            for s in [-1.0f32, 1.0] {
                let (near, far) = (term(target + s * d1, &t), term(target + s * d2, &t));
                prop_assert!(far <= near);
                if near > 1e-30 && (c * (d2 * d2 - d1 * d1)) > 1e-4 { prop_assert!(far < near); }
            }
        }
    }

    #[test]
    fn physics_reward_is_seven_at_the_targets_and_survival_is_the_factor() {
        let mut cfg = RewardConfig { kind: RewardKind::Physics, ..RewardConfig::default() };
        let mut obs = vec![0.0f32; sensors::OBS_DIM];
        obs[sensors::COM_HEIGHT] = cfg.com_height.target;
        obs[sensors::ACC + 2] = cfg.acc[2].target;
        assert!((alive(&cfg, &obs, 1.0) - 7.0).abs() < 1e-6);
        obs[sensors::GYRO] = 1.0;
        assert!(alive(&cfg, &obs, 1.0) < 7.0);
        cfg.kind = RewardKind::Survival;
        cfg.factor = 2.5;
        assert_eq!(alive(&cfg, &obs, 1.0), 2.5);
    }

    /// Standing still does not pay on a walking task: at 0.25 m/s commanded, walking at the
    /// command keeps the whole reward, 80 % of it keeps most, standing still almost none.
    #[test]
    fn the_speed_gate_pays_walking_not_standing() {
        let g = SpeedGate::WALK;
        assert_eq!(speed_factor(&g, 0.25, 0.25), 1.0);
        assert!(speed_factor(&g, 0.2, 0.25) > 0.75);
        assert!(speed_factor(&g, 0.0, 0.25) < 0.01);
        assert!(speed_factor(&g, -0.1, 0.25) < speed_factor(&g, 0.0, 0.25));
        assert_eq!(speed_factor(&SpeedGate::OFF, 0.0, 0.25), 1.0);
    }
}
