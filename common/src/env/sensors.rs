//! The paper's 39-dim state for the NAO, with units and frames:
//!
//! | dims | name | unit, frame |
//! | --- | --- | --- |
//! | 0–2 | `gyro_{x,y,z}` | rad/s, torso frame |
//! | 3–5 | `acc_{x,y,z}` | m/s², torso frame; proper acceleration, reads +9.81 on z standing still |
//! | 6–8 | `l_cop_{x,y,z}` | m, left foot frame (origin at the ankle roll axis) |
//! | 9–11 | `l_force_{x,y,z}` | N, left foot frame; force the ground exerts on the sole |
//! | 12–14, 15–17 | `r_cop_*`, `r_force_*` | the same for the right foot |
//! | 18–37 | joint names | rad, the 20 non-head joints in `crate::robot::JOINTS` order |
//! | 38 | `com_height` | m above the ground |
//!
//! Foot forces are the contact impulses between sole and ground summed over a control cycle's
//! physics steps, divided by the cycle length (the average force). The centre of pressure is the
//! impulse-weighted mean contact point; with no contact both are zero.

use super::nao::Nao;
use crate::robot::{self, JOINTS};
use rapier3d::prelude::*;

pub const OBS_DIM: usize = 39;
/// Offsets of the torso gyro (3), accelerometer (3) and the CoM height in the observation.
pub const GYRO: usize = 0;
pub const ACC: usize = 3;
pub const COM_HEIGHT: usize = 38;

/// Observation names in order.
pub fn obs_names() -> Vec<String> {
    let mut v: Vec<String> = ["gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z"].map(String::from).to_vec();
    for foot in ["l", "r"] {
        for q in ["cop", "force"] {
            for a in ["x", "y", "z"] {
                v.push(format!("{foot}_{q}_{a}"));
            }
        }
    }
    v.extend(JOINTS[2..].iter().map(|j| j.name.to_string()));
    v.push("com_height".into());
    v
}

/// Contact impulses on one foot accumulated over a control cycle.
#[derive(Clone, Copy, Debug, Default)]
pub struct FootAccum {
    /// Σ impulse vectors on the foot, world frame, N·s.
    pub impulse: Vector,
    /// Σ (normal impulse × world contact point), for the centre of pressure.
    pub weighted_point: Vector,
    /// Σ normal impulse, N·s.
    pub normal: f32,
}

/// Adds the ground contacts of `foot`'s collider after one physics step.
pub fn accumulate_foot(n: &Nao, foot_body: usize, acc: &mut FootAccum) {
    let Some(&(_, col)) = n.colliders.iter().find(|(b, _)| *b == foot_body) else {
        return;
    };
    for pair in n.world.narrow_phase.contact_pairs_with(col) {
        let other = if pair.collider1 == col { pair.collider2 } else { pair.collider1 };
        if other != n.ground {
            continue;
        }
        // `total_impulse` points along the normal from collider1 to collider2, i.e. it is what
        // collider2 received; the foot's share has the opposite sign when it is collider1.
        let sign = if pair.collider1 == col { -1.0 } else { 1.0 };
        acc.impulse += pair.total_impulse() * sign;
        let c1 = &n.world.colliders[pair.collider1];
        for m in pair.solver_manifolds() {
            for p in &m.points {
                let w = p.data.impulse;
                if w > 0.0 {
                    acc.weighted_point += (c1.position() * p.local_p1) * w;
                    acc.normal += w;
                }
            }
        }
    }
}

/// What the observation needs besides the robot's current state.
pub struct SensorInput<'a> {
    pub feet: [FootAccum; 2],
    /// Torso linear velocity at the previous control step (world, m/s).
    pub prev_torso_vel: Vector,
    pub control_dt: f32,
    pub noise: Option<&'a mut dyn FnMut(usize) -> f32>,
}

/// Writes the 39-dim observation into `out`.
pub fn observe(n: &Nao, input: SensorInput<'_>, out: &mut [f32]) {
    let torso = &n.world.bodies[n.bodies[robot::TORSO]];
    let inv = torso.rotation().inverse();
    let gyro = inv * torso.angvel();
    let accel = (torso.linvel() - input.prev_torso_vel) / input.control_dt + Vector::new(0.0, 0.0, 9.81);
    let acc = inv * accel;
    out[0..3].copy_from_slice(&[gyro.x, gyro.y, gyro.z]);
    out[3..6].copy_from_slice(&[acc.x, acc.y, acc.z]);
    for (i, (foot, accum)) in [robot::L_FOOT, robot::R_FOOT].iter().zip(&input.feet).enumerate() {
        let pose = n.world.bodies[n.bodies[*foot]].position();
        let (cop, force) = if accum.normal > 0.0 {
            let cop_world = accum.weighted_point / accum.normal;
            (pose.inverse() * cop_world, pose.rotation.inverse() * (accum.impulse / input.control_dt))
        } else {
            (Vector::ZERO, Vector::ZERO)
        };
        let base = 6 + 6 * i;
        out[base..base + 3].copy_from_slice(&[cop.x, cop.y, cop.z]);
        out[base + 3..base + 6].copy_from_slice(&[force.x, force.y, force.z]);
    }
    let angles = n.joint_angles();
    out[18..38].copy_from_slice(&angles[2..]);
    out[38] = n.com().z;
    if let Some(noise) = input.noise {
        for (k, v) in out.iter_mut().enumerate() {
            let s = match k {
                0..=2 => 0.01,                      // gyro, rad/s
                3..=5 => 0.05,                      // accelerometer, m/s²
                6..=17 if (k - 6) % 6 < 3 => 0.001, // centre of pressure, m
                6..=17 => 0.1,                      // foot force, N
                _ => 0.001,                         // joints (rad), CoM height (m)
            };
            *v += s * noise(k);
        }
    }
}
