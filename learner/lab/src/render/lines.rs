//! `--style lines`: the robot as a stick figure from the side (x–z) and from the front (y–z),
//! the ball, a red marker on frames with a hit, and the step counter; 400 × 200.

use super::{Canvas, FrameInfo};
use pushback_common::env::Scene;
use rapier3d::prelude::Vector;

const VIEW: usize = 200;
const W: usize = 2 * VIEW;
const H: usize = VIEW;
/// Pixels per metre.
const SCALE: f32 = 300.0;

/// Palette indices.
const BG: u8 = 0;
const INK: u8 = 1;
const BALL: u8 = 2;
const GROUND: u8 = 3;
const HIT: u8 = 4;
const GRID: u8 = 5;
const PALETTE: [u8; 18] = [255, 255, 255, 20, 20, 20, 220, 120, 0, 60, 110, 200, 220, 30, 30, 200, 200, 200];

/// Digits 0–9 in a 3×5 bitmap font, row-major from the top-left bit (bit 14).
const FONT: [u16; 10] = [
    0b111_101_101_101_111,
    0b010_110_010_010_111,
    0b111_001_111_100_111,
    0b111_001_111_001_111,
    0b101_101_111_001_001,
    0b111_100_111_001_111,
    0b111_100_111_101_111,
    0b111_001_010_010_010,
    0b111_101_111_101_111,
    0b111_101_111_001_111,
];

/// The stick-figure frame being drawn.
struct Lines(Vec<u8>);

impl Lines {
    fn new() -> Self {
        Lines(vec![BG; W * H])
    }

    fn put(&mut self, x: i32, y: i32, c: u8) {
        if (0..W as i32).contains(&x) && (0..H as i32).contains(&y) {
            self.0[y as usize * W + x as usize] = c;
        }
    }

    fn line(&mut self, a: (f32, f32), b: (f32, f32), c: u8) {
        let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as i32).max(1);
        for i in 0..=n {
            let t = i as f32 / n as f32;
            let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
            self.put(x.round() as i32, y.round() as i32, c);
            self.put(x.round() as i32 + 1, y.round() as i32, c);
        }
    }

    fn disc(&mut self, c0: (f32, f32), r: f32, c: u8) {
        let r = r.max(1.5);
        for dy in -(r as i32)..=(r as i32) {
            for dx in -(r as i32)..=(r as i32) {
                if (dx * dx + dy * dy) as f32 <= r * r {
                    self.put(c0.0.round() as i32 + dx, c0.1.round() as i32 + dy, c);
                }
            }
        }
    }

    /// Digits in a 3×5 bitmap font, scaled ×2.
    fn number(&mut self, mut x: i32, y: i32, n: u32, c: u8) {
        for ch in n.to_string().bytes() {
            let g = FONT[(ch - b'0') as usize];
            for row in 0..5 {
                for col in 0..3 {
                    if g >> (14 - (row * 3 + col)) & 1 == 1 {
                        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                            self.put(x + col * 2 + dx, y + row * 2 + dy, c);
                        }
                    }
                }
            }
            x += 8;
        }
    }
}

/// Maps a world point to a view's horizontal coordinate (m).
type Projection = fn(Vector) -> f32;

/// Draws one scene. The side view follows the torso along x, the front view along y.
pub fn draw(scene: &Scene, info: &FrameInfo) -> Canvas {
    let mut c = Lines::new();
    let ground_y = H as f32 - 20.0;
    // Side view: x to the right. Front view, as seen facing the robot: its left (+y) on the right.
    let views: [(usize, Projection); 2] = [(0, |v| v.x), (VIEW, |v| v.y)];
    for (x0, horiz) in views {
        let centre = horiz(scene.focus);
        let to_px = |p: Vector| (x0 as f32 + VIEW as f32 / 2.0 + (horiz(p) - centre) * SCALE, ground_y - p.z * SCALE);
        for gx in (0..VIEW).step_by(30) {
            let offset = ((centre * SCALE) as i32).rem_euclid(30) as usize;
            let x = x0 + (gx + 30 - offset) % VIEW;
            c.line((x as f32, ground_y + 2.0), (x as f32, ground_y + 8.0), GRID);
        }
        c.line((x0 as f32, ground_y), ((x0 + VIEW - 1) as f32, ground_y), GROUND);
        for [a, b] in &scene.segments {
            c.line(to_px(*a), to_px(*b), INK);
        }
        if let Some((p, r)) = scene.ball {
            c.disc(to_px(p), r * SCALE, BALL);
        }
    }
    c.line((VIEW as f32, 0.0), (VIEW as f32, H as f32), GRID);
    if info.since_hit == Some(0) {
        c.disc((W as f32 - 14.0, 14.0), 7.0, HIT);
    }
    c.number(6, 6, scene.step, INK);
    Canvas { width: W, height: H, pixels: c.0, palette: &PALETTE }
}
