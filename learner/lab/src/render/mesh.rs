//! Triangles of the robot's collision shapes, in world coordinates with per-vertex normals.

use pushback_common::env::{SceneSolid, SolidShape};
use rapier3d::prelude::Vector;
use std::f32::consts::{FRAC_PI_2, TAU};

/// A vertex: position and unit normal.
pub type Vertex = (Vector, Vector);
pub type Tri = [Vertex; 3];

/// Longitudes around a round shape and latitude rings per hemisphere.
const AROUND: usize = 16;
const RINGS: usize = 4;

pub fn solid(s: &SceneSolid, out: &mut Vec<Tri>) {
    let start = out.len();
    match s.shape {
        SolidShape::Cuboid { half } => cuboid(half, out),
        SolidShape::Capsule { a, b, radius } => capsule(a, b, radius, out),
        SolidShape::Ball { radius } => capsule(Vector::ZERO, Vector::ZERO, radius, out),
    }
    for t in &mut out[start..] {
        for v in t.iter_mut() {
            *v = (s.pose.transform_point(v.0), s.pose.transform_vector(v.1));
        }
    }
}

/// A sphere at `centre` (the ball).
pub fn sphere(centre: Vector, radius: f32, out: &mut Vec<Tri>) {
    capsule(centre, centre, radius, out);
}

fn cuboid(h: Vector, out: &mut Vec<Tri>) {
    for axis in 0..3 {
        for sign in [-1.0f32, 1.0] {
            let mut n = Vector::ZERO;
            n[axis] = sign;
            let (mut u, mut v) = (Vector::ZERO, Vector::ZERO);
            u[(axis + 1) % 3] = 1.0;
            v[(axis + 2) % 3] = 1.0;
            let c = n * h[axis];
            let (du, dv) = (u * h[(axis + 1) % 3], v * h[(axis + 2) % 3]);
            let q = [c - du - dv, c + du - dv, c + du + dv, c - du + dv];
            out.push([(q[0], n), (q[1], n), (q[2], n)]);
            out.push([(q[0], n), (q[2], n), (q[3], n)]);
        }
    }
}

/// The segment a–b swept by a sphere: two hemispheres joined by a cylinder (a sphere when
/// a = b).
fn capsule(a: Vector, b: Vector, r: f32, out: &mut Vec<Tri>) {
    let axis = b - a;
    let dir = if axis.length() > 1e-6 { axis.normalize() } else { Vector::Z };
    let e1 = if dir.x.abs() < 0.9 { dir.cross(Vector::X).normalize() } else { dir.cross(Vector::Y).normalize() };
    let e2 = dir.cross(e1);
    // Rings from the pole beyond a to the pole beyond b; the two equators bound the cylinder.
    let mut rings: Vec<(Vector, f32)> = Vec::new();
    for i in 0..=RINGS {
        rings.push((a, -FRAC_PI_2 + FRAC_PI_2 * i as f32 / RINGS as f32));
    }
    for i in 0..=RINGS {
        rings.push((b, FRAC_PI_2 * i as f32 / RINGS as f32));
    }
    let vertex = |(centre, lat): (Vector, f32), j: usize| {
        let lon = TAU * j as f32 / AROUND as f32;
        let n = (e1 * lon.cos() + e2 * lon.sin()) * lat.cos() + dir * lat.sin();
        (centre + n * r, n)
    };
    for w in rings.windows(2) {
        for j in 0..AROUND {
            let (p00, p01) = (vertex(w[0], j), vertex(w[0], j + 1));
            let (p10, p11) = (vertex(w[1], j), vertex(w[1], j + 1));
            out.push([p00, p01, p11]);
            out.push([p00, p11, p10]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_have_unit_normals_on_their_surface() {
        let mut tris = Vec::new();
        cuboid(Vector::new(0.1, 0.2, 0.3), &mut tris);
        assert_eq!(tris.len(), 12);
        for (p, n) in tris.iter().flatten() {
            assert!((n.length() - 1.0).abs() < 1e-6);
            // Every corner of a box lies at ±half on every axis.
            assert!((p.x.abs() - 0.1).abs() < 1e-6 && (p.y.abs() - 0.2).abs() < 1e-6 && (p.z.abs() - 0.3).abs() < 1e-6);
        }
        tris.clear();
        let (a, b) = (Vector::new(0.0, 0.0, -0.05), Vector::new(0.0, 0.0, 0.05));
        capsule(a, b, 0.04, &mut tris);
        for (p, n) in tris.iter().flatten() {
            assert!((n.length() - 1.0).abs() < 1e-5);
            // Distance to the segment equals the radius.
            let z = p.z.clamp(-0.05, 0.05);
            assert!(((*p - Vector::new(0.0, 0.0, z)).length() - 0.04).abs() < 1e-5);
        }
    }
}
