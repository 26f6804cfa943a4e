//! Analytic inverse kinematics of one NAO leg and the matching forward kinematics, in f64.
//!
//! The chain ([`super::JOINTS`]): hip yaw (z) → hip roll (x) → hip pitch (y), all at the hip
//! joint centre; the knee (y) `THIGH` below; the ankle pitch (y) `TIBIA` below that; the ankle
//! roll (x) at the same point. A foot pose here is the ankle frame (origin at the ankle roll
//! axis, axes of the foot body) relative to the hip joint centre, in torso axes. Both legs share
//! the math; only their joint ranges differ (the caller clamps to them).
//!
//! IK: the hip seen from the ankle in foot axes depends only on the knee and the two ankle
//! joints, so the knee follows from the hip–ankle distance (law of cosines, knee ≥ 0), the
//! ankle roll and pitch from that vector's direction, and the three hip angles from the
//! remaining rotation (a z-x-y Euler decomposition). Targets out of reach are pulled onto the
//! workspace boundary along the hip–ankle line (fully stretched or fully folded), so the
//! result is always finite.
//!
//! The `nao-v5` profile's hip turns about a tilted axis first: [`tilted_hip`] converts.

// The lengths are the joint table's anchors written as f64 literals (an f32 anchor widened to
// f64 is not the decimal value); `lengths_agree_with_the_joint_table` ties them together.

/// Hip joint centre to knee, m (the knee's anchor in the thigh).
pub const THIGH: f64 = 0.1;
/// Knee to ankle, m (the ankle pitch's anchor in the shank).
pub const TIBIA: f64 = 0.1029;
/// The knee's flexion range (rad) used by the IK: just inside the table's 121° (2.1118 rad).
pub const KNEE_MAX: f64 = 2.11;
/// The left hip joint centre in the torso frame, m (the hip yaw's anchor); the right mirrors y.
pub const HIP: Vec3 = [0.0, 0.05, -0.085];

pub type Vec3 = [f64; 3];
/// Row-major rotation matrix.
pub type Mat3 = [[f64; 3]; 3];

pub fn rot_x(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}

pub fn rot_y(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}

pub fn rot_z(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

pub fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

pub fn transpose(a: &Mat3) -> Mat3 {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a[j][i];
        }
    }
    m
}

pub fn apply(a: &Mat3, v: &Vec3) -> Vec3 {
    [0, 1, 2].map(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
}

fn norm(v: &Vec3) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// An ankle frame relative to the hip joint centre, torso axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FootPose {
    /// Ankle position, m.
    pub pos: Vec3,
    /// Foot orientation.
    pub rot: Mat3,
}

impl FootPose {
    /// A foot at `pos` turned by `yaw` about z, then `pitch` about y and `roll` about x.
    pub fn from_ypr(pos: Vec3, yaw: f64, pitch: f64, roll: f64) -> FootPose {
        FootPose { pos, rot: mul(&mul(&rot_z(yaw), &rot_y(pitch)), &rot_x(roll)) }
    }
}

/// Leg joint angles in chain order: hip yaw, hip roll, hip pitch, knee, ankle pitch, ankle roll
/// (rad, the [`super`] sign convention).
pub type LegAngles = [f64; 6];

/// The ankle frame for `q`.
pub fn leg_fk(q: &LegAngles) -> FootPose {
    let hip = mul(&mul(&rot_z(q[0]), &rot_x(q[1])), &rot_y(q[2]));
    let knee = mul(&hip, &rot_y(q[3]));
    let shank = apply(&knee, &[0.0, 0.0, -TIBIA]);
    let thigh = apply(&hip, &[0.0, 0.0, -THIGH]);
    let pos = [thigh[0] + shank[0], thigh[1] + shank[1], thigh[2] + shank[2]];
    let rot = mul(&mul(&knee, &rot_y(q[4])), &rot_x(q[5]));
    FootPose { pos, rot }
}

/// Joint angles placing the ankle frame at `target`, and whether the target had to be pulled
/// into reach. Never NaN for finite input.
pub fn leg_ik(target: &FootPose) -> (LegAngles, bool) {
    let rt = transpose(&target.rot);
    // The hip seen from the ankle, foot axes.
    let p = apply(&rt, &target.pos);
    let mut d = [-p[0], -p[1], -p[2]];
    let len = norm(&d);
    let reach_max = THIGH + TIBIA;
    let reach_min = (THIGH * THIGH + TIBIA * TIBIA + 2.0 * THIGH * TIBIA * KNEE_MAX.cos()).sqrt();
    let clamped_len = len.clamp(reach_min, reach_max);
    let clamped = (clamped_len - len).abs() > 1e-12;
    if clamped {
        // Degenerate (hip on the ankle): stretch straight down the foot's z.
        let dir = if len > 1e-9 { [d[0] / len, d[1] / len, d[2] / len] } else { [0.0, 0.0, 1.0] };
        d = dir.map(|c| c * clamped_len);
    }
    let cos_knee =
        ((clamped_len * clamped_len - THIGH * THIGH - TIBIA * TIBIA) / (2.0 * THIGH * TIBIA)).clamp(-1.0, 1.0);
    let knee = cos_knee.acos();
    // d = Rx(−roll) Ry(−pitch) u, u = (−THIGH sin knee, 0, THIGH cos knee + TIBIA).
    // (d.y, d.z) = c (sin roll, cos roll); c's sign is chosen to keep |roll| ≤ 90° (c < 0 when
    // the hip sits below the ankle in foot axes: a deep crouch with the foot pitched).
    let c = (d[1] * d[1] + d[2] * d[2]).sqrt().copysign(d[2]);
    let ankle_roll = if c == 0.0 { 0.0 } else { (d[1] / c).atan2(d[2] / c) };
    let (ux, uz) = (-THIGH * knee.sin(), THIGH * knee.cos() + TIBIA);
    let ankle_pitch = ux.atan2(uz) - d[0].atan2(c);
    // Rz(yaw) Rx(roll) Ry(pitch) = R Rx(−ankle_roll) Ry(−ankle_pitch − knee).
    let m = mul(&mul(&target.rot, &rot_x(-ankle_roll)), &rot_y(-ankle_pitch - knee));
    let [hip_yaw, hip_roll, hip_pitch] = zxy(&m);
    ([hip_yaw, hip_roll, hip_pitch, knee, ankle_pitch, ankle_roll], clamped)
}

/// (z, x, y) with m = Rz(z) Rx(x) Ry(y), |x| < 90°.
fn zxy(m: &Mat3) -> [f64; 3] {
    [(-m[0][1]).atan2(m[1][1]), m[2][1].clamp(-1.0, 1.0).asin(), (-m[2][0]).atan2(m[2][2])]
}

/// The `nao-v5` hip (`super::profile`): the first joint turns about a = (0, 1, −s)/√2 (s = 1 for
/// the left leg, −1 for the right) instead of z. Rotation θ about a is Rx(sφ) Rz(−sθ) Rx(−sφ) with
/// φ = 45°, so Q(θ) Rx(roll) Ry(pitch) = Rx(sφ) · Rz(−sθ) Rx(roll − sφ) Ry(pitch): the tilted
/// chain's angles are the vertical chain's decomposition of Rx(−sφ) M. Knee and ankles are the same.
pub fn tilted_hip(q: &LegAngles, s: f64) -> LegAngles {
    let phi = s * std::f64::consts::FRAC_PI_4;
    let m = mul(&mul(&rot_z(q[0]), &rot_x(q[1])), &rot_y(q[2]));
    let [z, x, y] = zxy(&mul(&rot_x(-phi), &m));
    [-s * z, x + phi, y, q[3], q[4], q[5]]
}

/// [`leg_fk`] of the tilted hip of [`tilted_hip`].
pub fn tilted_leg_fk(q: &LegAngles, s: f64) -> FootPose {
    let phi = s * std::f64::consts::FRAC_PI_4;
    let hip = mul(&mul(&mul(&rot_x(phi), &rot_z(-s * q[0])), &rot_x(q[1] - phi)), &rot_y(q[2]));
    // The vertical chain with this hip rotation.
    let [z, x, y] = zxy(&hip);
    leg_fk(&[z, x, y, q[3], q[4], q[5]])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{JOINTS, joint_index};

    #[test]
    fn lengths_agree_with_the_joint_table() {
        let close = |a: f64, b: f32| (a - f64::from(b)).abs() < 1e-7;
        for side in ["l", "r"] {
            let j = |n: &str| &JOINTS[joint_index(&format!("{side}_{n}"))];
            assert!(close(THIGH, -j("knee_pitch").anchor[2]));
            assert!(close(TIBIA, -j("ankle_pitch").anchor[2]));
            let sign = if side == "l" { 1.0 } else { -1.0 };
            let hip = j("hip_yaw").anchor;
            assert!(close(HIP[0], hip[0]) && close(sign * HIP[1], hip[1]) && close(HIP[2], hip[2]), "{hip:?}");
            // The chain the IK assumes: yaw, roll, pitch at the hip; knee; ankle pitch, roll.
            let axes: Vec<[f32; 3]> = ["hip_yaw", "hip_roll", "hip_pitch", "knee_pitch", "ankle_pitch", "ankle_roll"]
                .map(|n| j(n).axis)
                .into();
            let (x, y, z) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
            assert_eq!(axes, [z, x, y, y, y, x]);
            for n in ["hip_roll", "hip_pitch", "ankle_roll"] {
                assert_eq!(j(n).anchor, [0.0; 3], "{n} sits on the previous joint");
            }
            let knee = j("knee_pitch");
            assert!(KNEE_MAX <= f64::from(knee.max_deg).to_radians() && KNEE_MAX > 2.1);
        }
    }

    fn pose_error(a: &FootPose, b: &FootPose) -> (f64, f64) {
        let dp = norm(&[a.pos[0] - b.pos[0], a.pos[1] - b.pos[1], a.pos[2] - b.pos[2]]);
        // Rotation angle of a⁻¹ b from its trace.
        let r = mul(&transpose(&a.rot), &b.rot);
        let tr = r[0][0] + r[1][1] + r[2][2];
        (dp, ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos())
    }

    /// A grid of foot poses a walking leg reaches: ±6 cm forward/back, ±5 cm sideways, 13–17.5 cm
    /// below the hip, yaw ±30°, pitch ±20°, roll ±15°.
    #[test]
    fn ik_then_fk_reproduces_reachable_foot_poses() {
        let mut worst = (0.0f64, 0.0f64);
        let mut n = 0;
        for ix in 0..5 {
            for iy in 0..5 {
                for iz in 0..4 {
                    for iyaw in 0..3 {
                        for ip in 0..3 {
                            for ir in 0..3 {
                                let pos =
                                    [-0.06 + 0.03 * ix as f64, -0.05 + 0.025 * iy as f64, -0.13 - 0.015 * iz as f64];
                                let yaw = (-30.0 + 30.0 * iyaw as f64).to_radians();
                                let pitch = (-20.0 + 20.0 * ip as f64).to_radians();
                                let roll = (-15.0 + 15.0 * ir as f64).to_radians();
                                let target = FootPose::from_ypr(pos, yaw, pitch, roll);
                                let (q, clamped) = leg_ik(&target);
                                assert!(!clamped, "{pos:?} is reachable");
                                let (dp, da) = pose_error(&leg_fk(&q), &target);
                                worst = (worst.0.max(dp), worst.1.max(da));
                                n += 1;
                            }
                        }
                    }
                }
            }
        }
        assert_eq!(n, 2700);
        assert!(worst.0 < 1e-4 && worst.1 < 1e-4, "worst error {} m, {} rad", worst.0, worst.1);
    }

    /// FK then IK gives the joint angles back inside the walking range (knee bent, hips within
    /// ±80°, which keeps the Euler decomposition away from its singularity).
    #[test]
    fn fk_then_ik_recovers_joint_angles() {
        let vals = |lo: f64, hi: f64| (0..4).map(move |i| lo + (hi - lo) * i as f64 / 3.0);
        let mut worst = 0.0f64;
        for yaw in vals(-0.7, 0.7) {
            for roll in vals(-0.35, 0.6) {
                for pitch in vals(-1.4, 0.4) {
                    for knee in vals(0.1, 2.0) {
                        for ap in vals(-1.0, 0.8) {
                            for ar in vals(-0.35, 0.6) {
                                let q = [yaw, roll, pitch, knee, ap, ar];
                                let (back, clamped) = leg_ik(&leg_fk(&q));
                                assert!(!clamped);
                                for (a, b) in q.iter().zip(&back) {
                                    worst = worst.max((a - b).abs());
                                }
                            }
                        }
                    }
                }
            }
        }
        assert!(worst < 1e-4, "worst joint error {worst} rad");
    }

    /// The tilted hip's angles reproduce the vertical chain's foot pose, the tilted FK agrees
    /// with a chain built from the `nao-v5` table's axes, and a leg without yaw keeps 0.
    #[test]
    fn the_tilted_hip_reaches_the_same_foot_poses() {
        use crate::robot::Profile;
        let model = Profile::NaoV5.model();
        let mut worst = 0.0f64;
        for (s, side) in [(1.0, "l"), (-1.0, "r")] {
            let axis = model.joints[joint_index(&format!("{side}_hip_yaw"))].axis.map(f64::from);
            for yaw in [-0.4, 0.0, 0.3] {
                for roll in [-0.3, 0.0, 0.25] {
                    for pitch in [-0.9, -0.3, 0.2] {
                        let q = [yaw, roll, pitch, 0.8, -0.4, 0.1];
                        let t = tilted_hip(&q, s);
                        let (dp, da) = pose_error(&tilted_leg_fk(&t, s), &leg_fk(&q));
                        worst = worst.max(dp).max(da);
                        // Rodrigues about the table's axis, then roll and pitch, as the simulator chains them.
                        let [ax, ay, az] = axis;
                        let (sn, c) = t[0].sin_cos();
                        let k = [[0.0, -az, ay], [az, 0.0, -ax], [-ay, ax, 0.0]];
                        let k2 = mul(&k, &k);
                        let q0: Mat3 = std::array::from_fn(|i| {
                            std::array::from_fn(|j| f64::from(u8::from(i == j)) + sn * k[i][j] + (1.0 - c) * k2[i][j])
                        });
                        let hip = mul(&mul(&q0, &rot_x(t[1])), &rot_y(t[2]));
                        let [z, x, y] = zxy(&hip);
                        let (dp, da) = pose_error(&leg_fk(&[z, x, y, q[3], q[4], q[5]]), &leg_fk(&q));
                        worst = worst.max(dp).max(da);
                        if yaw == 0.0 {
                            assert!(t[0].abs() < 1e-12 && (t[1] - roll).abs() < 1e-12, "{t:?}");
                        }
                    }
                }
            }
        }
        assert!(worst < 1e-6, "worst error {worst} (the table's axis is f32)");
    }

    #[test]
    fn unreachable_targets_land_on_the_workspace_boundary_without_nan() {
        for pos in [[0.0, 0.0, -0.5], [0.3, 0.2, -0.1], [0.0, 0.0, 0.0], [0.0, 0.0, -0.01], [1e6, -1e6, 3.0]] {
            let target = FootPose::from_ypr(pos, 0.2, 0.1, -0.1);
            let (q, clamped) = leg_ik(&target);
            assert!(clamped, "{pos:?} is out of reach");
            assert!(q.iter().all(|v| v.is_finite()), "{pos:?} gave {q:?}");
            let reached = leg_fk(&q);
            let r = norm(&reached.pos);
            let (lo, hi) =
                ((THIGH * THIGH + TIBIA * TIBIA + 2.0 * THIGH * TIBIA * KNEE_MAX.cos()).sqrt(), THIGH + TIBIA);
            assert!(r >= lo - 1e-9 && r <= hi + 1e-9, "{pos:?}: reached distance {r}");
            // The foot keeps the commanded orientation; the ankle lies on the line to the target.
            let (_, da) = pose_error(&reached, &target);
            assert!(da < 1e-6, "{pos:?}: orientation off by {da}");
            let len = norm(&pos);
            if len > 1e-6 {
                let cos = (0..3).map(|i| reached.pos[i] * pos[i]).sum::<f64>() / (r * len);
                assert!(cos > 1.0 - 1e-9, "{pos:?}: reached {:?}", reached.pos);
            }
        }
    }
}
