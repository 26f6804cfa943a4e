//! The whole-body posture of a cycle: the legs' IK placing the whole robot's CoM on the
//! pendulum's, the arms' swing, the motors' compliance feed-forward and the stabiliser.

use super::{Imu, Pose2, Side, WalkEngine};
use crate::robot::leg_ik::{FootPose, HIP, apply, leg_ik, mul, rot_x, rot_y, rot_z, tilted_hip, transpose};
use crate::robot::{self, JointVec, joint_index};
use rapier3d::prelude::{Pose, Rotation, Vector};

impl WalkEngine {
    /// Feed-forward for the motors' compliance: each leg joint's static gravity torque (the
    /// whole robot above it for a supporting leg, the links below it for a hanging one, blended
    /// by the load share) divided by the motor stiffness is added to its target, so the PD motors
    /// hold the IK's angles under load instead of sagging by torque/stiffness.
    fn compensate_compliance(&self, q: &mut JointVec) {
        let model = self.model;
        let poses = robot::body_poses(model, &self.torso, q);
        let total_m = model.mass();
        let total_mc = poses
            .iter()
            .enumerate()
            .fold(Vector::ZERO, |a, (b, p)| a + robot::body_com(model, b, p) * model.bodies[b].mass);
        let g = Vector::new(0.0, 0.0, -9.81);
        for side in [Side::Left, Side::Right] {
            let leg = &self.legs[side.idx()];
            let w = if side == Side::Left { self.load_left } else { 1.0 - self.load_left };
            let (mut m_d, mut mc_d) = (0.0f32, Vector::ZERO);
            let mut tau = [0.0f32; 6];
            for k in (0..6).rev() {
                let j = leg[k];
                let child = model.joints[j].child;
                m_d += model.bodies[child].mass;
                mc_d += robot::body_com(model, child, &poses[child]) * model.bodies[child].mass;
                let pj = poses[child].translation;
                let axis = robot::joint_axis(model, j, &poses[model.joints[j].parent]);
                let m_p = total_m - m_d;
                let c_p = (total_mc - mc_d) / m_p;
                let c_d = mc_d / m_d;
                let support = axis.dot((c_p - pj).cross(g * m_p));
                let hang = -axis.dot((c_d - pj).cross(g * m_d));
                tau[k] = w * support + (1.0 - w) * hang;
            }
            for k in 0..6 {
                q[leg[k]] += (tau[k] / self.leg_stiffness).clamp(-0.2, 0.2);
            }
        }
    }

    /// Joint targets placing the whole-body CoM on the pendulum with the feet at `feet`.
    pub(super) fn posture(&mut self, feet: &[Pose2; 2], lift: [f64; 2], imu: &Imu) {
        let cfg = &self.cfg;
        let yaw = (feet[0].yaw + feet[1].yaw) / 2.0;
        let rot = mul(&rot_z(yaw), &rot_y(cfg.torso_pitch as f64));
        // Each leg is solved in a torso frame: the planned one for a loaded leg; for a swinging
        // one (with `tilt_compensation`) the measured attitude, so a tilted torso still puts
        // the foot flat where it was planned.
        let leg_frame = |w: f32| {
            if !cfg.tilt_compensation {
                return transpose(&rot);
            }
            let a = (1.0 - w) as f64;
            let pitch = cfg.torso_pitch as f64 + a * (imu.pitch - cfg.torso_pitch) as f64;
            let roll = a * imu.roll as f64;
            transpose(&mul(&mul(&rot_z(yaw), &rot_y(pitch)), &rot_x(roll)))
        };
        let frames = [leg_frame(self.load_left), leg_frame(1.0 - self.load_left)];
        let want = [self.com[0][0], self.com[1][0], cfg.com_height as f64];
        // Initial guess: the torso origin sits ~5 cm above the CoM.
        let mut torso = [want[0], want[1], want[2] + 0.05];
        let mut q = self.rest;
        for _ in 0..3 {
            for side in [Side::Left, Side::Right] {
                let f = &feet[side.idx()];
                let rt = &frames[side.idx()];
                let hip = [HIP[0], side.sign() * HIP[1], HIP[2]];
                let ankle_world =
                    [f.x - torso[0], f.y - torso[1], robot::FOOT_HEIGHT as f64 + lift[side.idx()] - torso[2]];
                let a = apply(rt, &ankle_world);
                let pos = [a[0] - hip[0], a[1] - hip[1], a[2] - hip[2]];
                let foot_rot = mul(rt, &rot_z(f.yaw));
                let (mut angles, _) = leg_ik(&FootPose { pos, rot: foot_rot });
                if self.model.coupled_hip {
                    angles = tilted_hip(&angles, side.sign());
                }
                for (k, &j) in self.legs[side.idx()].iter().enumerate() {
                    let [lo, hi] = self.model.range(j);
                    q[j] = (angles[k] as f32).clamp(lo, hi);
                }
            }
            self.couple_hip(&mut q);
            self.arms(&mut q, feet, yaw);
            let pose = Pose::from_parts(
                Vector::new(torso[0] as f32, torso[1] as f32, torso[2] as f32),
                Rotation::from_rotation_z(yaw as f32) * Rotation::from_rotation_y(cfg.torso_pitch),
            );
            let com = robot::kinematic_com(self.model, &pose, &q);
            for i in 0..3 {
                torso[i] += want[i] - com[i] as f64;
            }
            self.torso = pose;
        }
        if cfg.compliance_compensation && self.leg_stiffness > 0.0 {
            self.compensate_compliance(&mut q);
        }
        let cfg = &self.cfg;
        if cfg.stabilizer {
            let pitch_err = imu.pitch - cfg.torso_pitch;
            let dp = cfg.stab_pitch_gain * pitch_err + cfg.stab_pitch_rate_gain * imu.gyro[1];
            let dr = cfg.stab_roll_gain * imu.roll + cfg.stab_roll_rate_gain * imu.gyro[0];
            // Only a loaded foot can push the body; a swinging one would just land tilted.
            for (i, leg) in self.legs.iter().enumerate() {
                let w = if i == 0 { self.load_left } else { 1.0 - self.load_left };
                q[leg[4]] += dp * w;
                q[leg[5]] += dr * w;
            }
        }
        self.couple_hip(&mut q);
        self.targets = q;
    }

    /// One HipYawPitch motor for both legs (`nao-v5`): both take the mean of what the legs ask.
    /// The legs' own angles agree when the feet's yaws mirror each other about the torso, which
    /// the posture's torso yaw (the feet's mean) makes so apart from the legs' roll and pitch.
    fn couple_hip(&self, q: &mut JointVec) {
        if self.model.coupled_hip {
            let (l, r) = (self.legs[0][0], self.legs[1][0]);
            let mean = 0.5 * (q[l] + q[r]);
            (q[l], q[r]) = (mean, mean);
        }
    }

    /// Shoulder pitch swings against the same side's foot.
    fn arms(&self, q: &mut JointVec, feet: &[Pose2; 2], yaw: f64) {
        let (s, c) = yaw.sin_cos();
        let fwd = |f: &Pose2| c * f.x + s * f.y;
        let spread = (fwd(&feet[0]) - fwd(&feet[1])) as f32;
        let swing = self.cfg.arm_swing * spread;
        let (l, r) = (joint_index("l_shoulder_pitch"), joint_index("r_shoulder_pitch"));
        q[l] = self.rest[l] + swing;
        q[r] = self.rest[r] - swing;
    }
}
