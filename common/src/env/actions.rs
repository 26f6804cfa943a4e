//! Actions → joint targets: the paper's eq. 1 (absolute) and eq. 3 (residual) over the ankle
//! (4) or hip (10) strategy's joints, or any set of leg joints (`ActionJoints`).

use crate::config::{ActionConfig, ActionMapping, LegJoint};
use crate::robot::{JointVec, joint_index};

/// ŷ ∈ [−1, 1] (clamped; non-finite → 0) onto [lo, hi]: θmin + (ŷ + 1)(θmax − θmin)/2, computed as
/// a lerp so that −1, 0 and 1 give lo, (lo + hi)/2 and hi exactly (the textbook form rounds twice
/// and misses hi by an ulp).
pub fn map_unit(y: f32, [lo, hi]: [f32; 2]) -> f32 {
    let y = if y.is_finite() { y.clamp(-1.0, 1.0) } else { 0.0 };
    if lo == -hi {
        return hi * y;
    }
    let t = (y + 1.0) * 0.5;
    lo * (1.0 - t) + hi * t
}

/// The actuated joints, their ranges and the mapping.
#[derive(Clone, Debug)]
pub struct ActionSpace {
    /// Joint indices (`crate::robot::JOINTS`), in action order.
    pub joints: Vec<usize>,
    pub names: Vec<String>,
    /// [θmin, θmax] per action, rad.
    pub ranges: Vec<[f32; 2]>,
    pub mapping: ActionMapping,
}

impl ActionSpace {
    /// With `coupled_hip` (`nao-v5`: one HipYawPitch motor) a set with the hip yaw gets one
    /// action for it, the left's, which the robot applies to both legs.
    pub fn new(cfg: &ActionConfig, coupled_hip: bool) -> ActionSpace {
        let r = &cfg.ranges;
        let range = |j: LegJoint| match j {
            LegJoint::HipYaw => r.hip_yaw,
            LegJoint::HipRoll => r.hip_roll,
            LegJoint::HipPitch => r.hip_pitch,
            LegJoint::KneePitch => r.knee_pitch,
            LegJoint::AnklePitch => r.ankle_pitch,
            LegJoint::AnkleRoll => r.ankle_roll,
        };
        let per_leg: Vec<(&str, [f32; 2], bool)> =
            cfg.joints.per_leg().into_iter().map(|j| (j.name(), range(j), j.mirrored())).collect();
        let mut s = ActionSpace { joints: Vec::new(), names: Vec::new(), ranges: Vec::new(), mapping: cfg.mapping };
        for side in ["l", "r"] {
            for &(joint, [lo, hi], mirrored) in &per_leg {
                if coupled_hip && side == "r" && joint == LegJoint::HipYaw.name() {
                    continue;
                }
                let name = format!("{side}_{joint}");
                s.joints.push(joint_index(&name));
                s.names.push(name);
                // Rolls and yaws of the right leg mirror the left's.
                s.ranges.push(if side == "r" && mirrored { [-hi, -lo] } else { [lo, hi] });
            }
        }
        s
    }

    pub fn dim(&self) -> usize {
        self.joints.len()
    }

    /// `goal` = `nominal` with the actuated joints set by eq. 1 or moved by eq. 3. Missing action
    /// values count as 0.
    pub fn apply(&self, action: &[f32], nominal: &JointVec, goal: &mut JointVec) {
        *goal = *nominal;
        for (i, (&j, &range)) in self.joints.iter().zip(&self.ranges).enumerate() {
            let v = map_unit(action.get(i).copied().unwrap_or(0.0), range);
            goal[j] = match self.mapping {
                ActionMapping::Absolute => v,
                ActionMapping::Residual => nominal[j] + v,
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::JointRanges;
    use crate::robot::{JOINTS, N_JOINTS};
    use proptest::prelude::*;

    #[test]
    fn eq1_maps_minus_one_zero_one_to_min_midpoint_max_exactly() {
        for range in [[-0.35f32, 0.25], [-0.25, 0.25], [-1.19, 0.93], [0.1, 0.7]] {
            assert_eq!(map_unit(-1.0, range), range[0]);
            assert_eq!(map_unit(1.0, range), range[1]);
            assert_eq!(map_unit(0.0, range), (range[0] + range[1]) / 2.0, "the midpoint, rounded once");
            assert_eq!(map_unit(f32::NAN, range), map_unit(0.0, range));
            assert_eq!(map_unit(7.0, range), range[1]);
        }
    }

    #[test]
    fn eq3_adds_the_mapped_value_to_the_nominal_target() {
        let space = ActionSpace::new(
            &ActionConfig {
                joints: crate::config::ActionJoints::HIP,
                mapping: ActionMapping::Residual,
                ranges: JointRanges::residual(),
            },
            false,
        );
        assert_eq!(space.dim(), 10);
        let nominal: JointVec = std::array::from_fn(|k| 0.01 * k as f32);
        let action = [-1.0, 0.0, 1.0, 0.5, -0.5, -1.0, 0.0, 1.0, 0.5, -0.5];
        let mut goal = [0.0; N_JOINTS];
        space.apply(&action, &nominal, &mut goal);
        for k in 0..22 {
            match space.joints.iter().position(|&j| j == k) {
                Some(i) => assert_eq!(goal[k], nominal[k] + map_unit(action[i], space.ranges[i])),
                None => assert_eq!(goal[k], nominal[k], "{} is not actuated", JOINTS[k].name),
            }
        }
        // The right hip roll mirrors the left's range.
        let (l, r) = (
            space.names.iter().position(|n| n == "l_hip_roll").unwrap(),
            space.names.iter().position(|n| n == "r_hip_roll").unwrap(),
        );
        assert_eq!(space.ranges[r], [-space.ranges[l][1], -space.ranges[l][0]]);
    }

    #[test]
    fn eq1_sets_joints_absolutely() {
        let space = ActionSpace::new(
            &ActionConfig {
                joints: crate::config::ActionJoints::ANKLE,
                mapping: ActionMapping::Absolute,
                ranges: JointRanges::absolute_ankles(),
            },
            false,
        );
        let mut goal = [0.0; N_JOINTS];
        space.apply(&[-1.0, 1.0, 0.0, 0.0], &[0.5; N_JOINTS], &mut goal);
        assert_eq!(goal[space.joints[0]], -0.35);
        assert_eq!(goal[space.joints[1]], 0.25);
        assert_eq!(goal[space.joints[2]], (-0.35f32 + 0.25) / 2.0);
    }

    /// The action-space study's sets (issue #25): named sets and lists give their joints on
    /// both legs, left first; the knee is moved only by sets that list it.
    #[test]
    fn joint_sets_and_lists_actuate_their_joints_on_both_legs() {
        use crate::config::{ActionJoints, JointSet, LegJoint};
        let names = |joints: ActionJoints| {
            ActionSpace::new(
                &ActionConfig { joints, mapping: ActionMapping::Residual, ranges: JointRanges::residual() },
                false,
            )
            .names
        };
        assert_eq!(names(ActionJoints::ANKLE), ["l_ankle_pitch", "l_ankle_roll", "r_ankle_pitch", "r_ankle_roll"]);
        assert_eq!(names(ActionJoints::HIP).len(), 10);
        assert_eq!(
            names(ActionJoints::Set(JointSet::Hips)),
            ["l_hip_yaw", "l_hip_roll", "l_hip_pitch", "r_hip_yaw", "r_hip_roll", "r_hip_pitch"]
        );
        let legs = names(ActionJoints::Set(JointSet::Legs));
        assert_eq!(legs.len(), 12);
        assert!(legs.contains(&"l_knee_pitch".to_string()) && legs.contains(&"r_knee_pitch".to_string()));
        let list = ActionJoints::List(vec![LegJoint::KneePitch, LegJoint::HipRoll]);
        assert_eq!(names(list.clone()), ["l_knee_pitch", "l_hip_roll", "r_knee_pitch", "r_hip_roll"]);
        let space = ActionSpace::new(
            &ActionConfig { joints: list, mapping: ActionMapping::Residual, ranges: JointRanges::residual() },
            false,
        );
        let mut goal = [0.0; N_JOINTS];
        space.apply(&[1.0, 0.0, -1.0, 0.0], &[0.5; N_JOINTS], &mut goal);
        assert_eq!(goal[joint_index("l_knee_pitch")], 0.75);
        assert_eq!(goal[joint_index("r_knee_pitch")], 0.25);
        // The right hip roll mirrors the left's range; the knee pitch does not.
        assert_eq!(space.ranges[3], [-0.15, 0.15]);
        assert_eq!(space.ranges[2], [-0.25, 0.25]);
    }

    /// One HipYawPitch motor (`nao-v5`): a set with the hip yaw gets one action for it.
    #[test]
    fn a_coupled_hip_has_one_action() {
        let space = |joints, coupled| {
            ActionSpace::new(
                &ActionConfig { joints, mapping: ActionMapping::Residual, ranges: JointRanges::residual() },
                coupled,
            )
        };
        let hip = space(crate::config::ActionJoints::HIP, true);
        assert_eq!(hip.dim(), 9);
        assert!(hip.names.contains(&"l_hip_yaw".to_string()) && !hip.names.contains(&"r_hip_yaw".to_string()));
        assert_eq!(space(crate::config::ActionJoints::ANKLE, true).dim(), 4, "no hip yaw, nothing to couple");
    }

    proptest! {
        #[test]
        fn mapping_is_monotone_and_inside_the_range(a in -1.0f32..=1.0, b in -1.0f32..=1.0, lo in -1.0f32..0.0, w in 0.01f32..1.0) {
            let range = [lo, lo + w];
            let (ma, mb) = (map_unit(a, range), map_unit(b, range));
            prop_assert!(ma >= range[0] && ma <= range[1]);
            if a < b { prop_assert!(ma <= mb); }
        }
    }
}
