//! The NAO-sized biped as data and geometry, with no physics world: the body and joint tables,
//! named poses, forward kinematics and the whole-body CoM, and the analytic leg IK. The walking
//! engine (`walk`) plans with it and the rapier world (`env::nao`) is built from it, so both
//! move the same robot.
//!
//! 23 bodies (torso, neck, head, 2 × 4 arm links, 2 × 6 leg links) and 22 revolute joints.
//! Frames: world z up, x forward, y left. Every body frame is parallel to the world in the zero
//! pose (legs straight, arms pointing forward) and sits at the body's proximal joint. Joint signs
//! follow the real NAO (rotation about +x, +y, +z by the right-hand rule): hip/knee/ankle pitch
//! about +y (knee > 0 flexes, hip pitch < 0 swings the thigh forward, ankle pitch > 0 lowers the
//! toes), rolls about +x (> 0 moves the left leg outward), shoulder pitch about +y (+90° points
//! the arm down), shoulder roll and elbow roll about +z, elbow yaw about +x, head yaw about +z.
//! Ranges are the real NAO's leg and arm ranges in that convention, right side mirrored for
//! rolls (docs/humanoid.md lists the numbers and their sources).
//!
//! The hip yaw-pitch is modelled as a plain hip yaw per leg (axis +z, ±45°): NAO's single
//! 45°-tilted, left-right-coupled joint would couple the legs' IK for no benefit to push
//! recovery, and the paper's actions treat "hip yaw-pitch" per leg anyway.
//!
//! Masses are the RoboCup 3D simulator's (docs/humanoid.md), or the real NAO V5's under the
//! `nao-v5` profile, which also tilts and couples the hip yaw (`profile`); inertias are those of boxes of the
//! link's rough size. Collisions: every body against the ground and the ball; the two legs
//! against each other; nothing else (adjacent links never touch).

mod kinematics;
pub mod leg_ik;
mod poses;
mod profile;
mod tables;

pub use kinematics::*;
pub use poses::*;
pub use profile::*;
pub use tables::*;
