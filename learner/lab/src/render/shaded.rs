//! The shaded 3D view: the robot's collision shapes lit by one sun with a ground shadow, a
//! checkered floor (0.1 m tiles, so walking shows as the floor sliding by), the ball, an arrow
//! for each push, and a caption. A small software rasteriser into a fixed 256-colour palette,
//! so frames are deterministic and GIF-ready without quantisation.

use super::mesh::{self, Tri};
use super::{Canvas, FrameInfo, caption};
use pushback_common::env::Scene;
use pushback_common::robot;
use rapier3d::prelude::Vector;

pub const W: usize = 640;
pub const H: usize = 360;
const CAPTION_H: usize = 28;

/// Colour ramps (dark to lit) and fixed colours; see `palette()`.
const RAMP: usize = 40;
const SHELL: u8 = 0;
const LIMB: u8 = RAMP as u8;
const FOOT: u8 = 2 * RAMP as u8;
const BALL: u8 = 3 * RAMP as u8;
const GROUND: u8 = 160; // 4 variants × FOG levels
const FOG: usize = 16;
const SKY: u8 = 224; // 16 levels
const BLACK: u8 = 240;
const WHITE: u8 = 241;
const RED: u8 = 242;
const BAR: u8 = 243;
const ARROW: u8 = 244;

const RAMP_BASE: [[f32; 3]; 4] =
    [[236.0, 236.0, 240.0], [150.0, 160.0, 178.0], [70.0, 74.0, 84.0], [235.0, 110.0, 20.0]];
const TILES: [[f32; 3]; 2] = [[214.0, 209.0, 196.0], [178.0, 172.0, 158.0]];
const SKY_TOP: [f32; 3] = [150.0, 185.0, 225.0];
const SKY_LOW: [f32; 3] = [225.0, 232.0, 240.0];

fn shaded_palette() -> &'static [u8] {
    static P: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    P.get_or_init(palette)
}

/// The palette: 4 lit ramps, the floor's 2 tiles lit and in shadow with distance fog, the sky
/// gradient, then ink colours.
fn palette() -> Vec<u8> {
    let mut p = vec![0u8; 768];
    let mut set = |i: usize, c: [f32; 3]| {
        for k in 0..3 {
            p[i * 3 + k] = c[k].round().clamp(0.0, 255.0) as u8;
        }
    };
    for (r, base) in RAMP_BASE.iter().enumerate() {
        for i in 0..RAMP {
            let light = 0.3 + 0.8 * i as f32 / (RAMP - 1) as f32;
            set(r * RAMP + i, base.map(|c| c * light));
        }
    }
    for (v, (tile, shade)) in [(0, 1.0), (1, 1.0), (0, 0.62), (1, 0.62)].into_iter().enumerate() {
        for f in 0..FOG {
            let t = f as f32 / (FOG - 1) as f32;
            let c: [f32; 3] = std::array::from_fn(|k| TILES[tile][k] * shade * (1.0 - t) + SKY_LOW[k] * t);
            set(GROUND as usize + v * FOG + f, c);
        }
    }
    for i in 0..16 {
        let t = i as f32 / 15.0;
        set(SKY as usize + i, std::array::from_fn(|k| SKY_TOP[k] * (1.0 - t) + SKY_LOW[k] * t));
    }
    set(BLACK as usize, [20.0, 20.0, 24.0]);
    set(WHITE as usize, [255.0, 255.0, 255.0]);
    set(RED as usize, [230.0, 40.0, 40.0]);
    set(BAR as usize, [38.0, 44.0, 58.0]);
    set(ARROW as usize, [210.0, 30.0, 60.0]);
    p
}

/// A pinhole camera following the torso from the robot's front right.
struct Camera {
    pos: Vector,
    fwd: Vector,
    right: Vector,
    up: Vector,
    focal: f32,
}

impl Camera {
    fn following(focus: Vector) -> Camera {
        let target = Vector::new(focus.x, focus.y, 0.27);
        let pos = target + Vector::new(0.8, -1.0, 0.16);
        let fwd = (target - pos).normalize();
        let right = fwd.cross(Vector::Z).normalize();
        let up = right.cross(fwd);
        // 36° vertical field of view.
        let focal = (H as f32 / 2.0) / (18f32.to_radians()).tan();
        Camera { pos, fwd, right, up, focal }
    }

    /// Screen x, y and view depth, or `None` behind the camera.
    fn project(&self, p: Vector) -> Option<[f32; 3]> {
        let d = p - self.pos;
        let z = d.dot(self.fwd);
        (z > 0.05).then(|| {
            [W as f32 / 2.0 + self.focal * d.dot(self.right) / z, H as f32 / 2.0 - self.focal * d.dot(self.up) / z, z]
        })
    }

    fn ray(&self, x: f32, y: f32) -> Vector {
        self.fwd + self.right * ((x - W as f32 / 2.0) / self.focal) - self.up * ((y - H as f32 / 2.0) / self.focal)
    }
}

/// Direction sunlight travels (down, from the camera's left and behind it).
fn sun() -> Vector {
    Vector::new(0.35, 0.45, -1.0).normalize()
}

/// Fills a screen triangle, calling `put(pixel, barycentrics)` for covered pixel centres.
fn raster(v: [[f32; 3]; 3], mut put: impl FnMut(usize, [f32; 3])) {
    let area = (v[1][0] - v[0][0]) * (v[2][1] - v[0][1]) - (v[2][0] - v[0][0]) * (v[1][1] - v[0][1]);
    if area.abs() < 1e-6 {
        return;
    }
    let xmin = v.iter().map(|p| p[0]).fold(f32::INFINITY, f32::min).floor().max(0.0) as usize;
    let xmax = v.iter().map(|p| p[0]).fold(f32::NEG_INFINITY, f32::max).ceil().min(W as f32 - 1.0);
    let ymin = v.iter().map(|p| p[1]).fold(f32::INFINITY, f32::min).floor().max(CAPTION_H as f32) as usize;
    let ymax = v.iter().map(|p| p[1]).fold(f32::NEG_INFINITY, f32::max).ceil().min(H as f32 - 1.0);
    if xmax < 0.0 || ymax < 0.0 {
        return;
    }
    let edge = |a: [f32; 3], b: [f32; 3], x: f32, y: f32| (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]);
    for y in ymin..=ymax as usize {
        for x in xmin..=xmax as usize {
            let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
            let w0 = edge(v[1], v[2], px, py) / area;
            let w1 = edge(v[2], v[0], px, py) / area;
            let w2 = 1.0 - w0 - w1;
            if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                put(y * W + x, [w0, w1, w2]);
            }
        }
    }
}

/// The ramp a robot body is painted with.
fn ramp_of(body: usize) -> u8 {
    match body {
        robot::TORSO | robot::HEAD => SHELL,
        robot::L_FOOT | robot::R_FOOT => FOOT,
        _ => LIMB,
    }
}

pub fn draw(scene: &Scene, info: &FrameInfo) -> Canvas {
    let cam = Camera::following(scene.focus);
    let light = sun();
    let mut tris: Vec<(Tri, u8)> = Vec::new();
    let mut buf = Vec::new();
    for s in &scene.solids {
        buf.clear();
        mesh::solid(s, &mut buf);
        tris.extend(buf.iter().map(|t| (*t, ramp_of(s.body))));
    }
    if let Some((c, r)) = scene.ball {
        buf.clear();
        mesh::sphere(c, r, &mut buf);
        tris.extend(buf.iter().map(|t| (*t, BALL)));
    }

    // Shadows: every triangle flattened onto the floor along the sunlight.
    let mut shadow = vec![false; W * H];
    for (t, _) in &tris {
        let flat = t.map(|(p, _)| p - light * (p.z / light.z));
        if let [Some(a), Some(b), Some(c)] = flat.map(|p| cam.project(p)) {
            raster([a, b, c], |i, _| shadow[i] = true);
        }
    }

    // Sky and floor, ray by ray.
    let mut px = vec![0u8; W * H];
    for y in 0..H {
        for x in 0..W {
            let d = cam.ray(x as f32 + 0.5, y as f32 + 0.5);
            let i = y * W + x;
            let t = if d.z < 0.0 { -cam.pos.z / d.z } else { f32::INFINITY };
            let dist = t * d.length();
            px[i] = if dist < 9.0 {
                let g = cam.pos + d * t;
                let tile = ((g.x / 0.1).floor() as i64 + (g.y / 0.1).floor() as i64).rem_euclid(2) as usize;
                let fog = (((dist - 1.0) / 7.0).clamp(0.0, 1.0) * (FOG - 1) as f32).round() as usize;
                GROUND + ((tile + 2 * usize::from(shadow[i])) * FOG + fog) as u8
            } else {
                SKY + ((y as f32 / (H as f32 * 0.55)).clamp(0.0, 1.0) * 15.0).round() as u8
            };
        }
    }

    // The robot and the ball, Gouraud-lit, nearest surface wins.
    let mut depth = vec![f32::INFINITY; W * H];
    for (t, ramp) in &tris {
        let [Some(a), Some(b), Some(c)] = t.map(|(p, _)| cam.project(p)) else { continue };
        let lit = t.map(|(_, n)| 0.15 + 0.85 * n.normalize().dot(-light).max(0.0));
        let inv = [1.0 / a[2], 1.0 / b[2], 1.0 / c[2]];
        raster([a, b, c], |i, w| {
            let z = 1.0 / (w[0] * inv[0] + w[1] * inv[1] + w[2] * inv[2]);
            if z < depth[i] {
                depth[i] = z;
                let l = (w[0] * lit[0] + w[1] * lit[1] + w[2] * lit[2]).clamp(0.0, 1.0);
                px[i] = ramp + (l * (RAMP - 1) as f32).round() as u8;
            }
        });
    }

    // The newest push, for a third of a second after it lands: an arrow into the torso along
    // the impulse, longer for a harder push.
    if let (Some(imp), Some(since)) = (scene.last_push, info.since_hit)
        && since < 16
        && imp.length() > 1e-6
    {
        let d = Vector::new(imp.x, imp.y, 0.0).normalize_or_zero();
        let len = 0.12 + 0.06 * imp.length();
        let head = scene.focus - d * 0.07;
        let tail = head - d * len;
        if let (Some(h), Some(t)) = (cam.project(head), cam.project(tail)) {
            arrow(&mut px, (t[0], t[1]), (h[0], h[1]));
        }
    }

    for p in &mut px[..CAPTION_H * W] {
        *p = BAR;
    }
    caption::draw(&mut px, W, 8.0, 19.0, 14.0, &info.caption(scene), WHITE);
    if info.fell {
        let text = "FELL";
        caption::draw(&mut px, W, W as f32 - 12.0 - caption::width(text, 22.0), 60.0, 22.0, text, RED);
    }
    Canvas { width: W, height: H, pixels: px, palette: shaded_palette() }
}

/// A thick 2D arrow from `a` to `b` with a filled head.
fn arrow(px: &mut [u8], a: (f32, f32), b: (f32, f32)) {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len = (dx * dx + dy * dy).sqrt().max(1e-3);
    let (ux, uy) = (dx / len, dy / len);
    let (nx, ny) = (-uy, ux);
    let head = 14.0f32.min(len * 0.5);
    let base = (b.0 - ux * head, b.1 - uy * head);
    let quad = |w: f32| {
        [
            [a.0 + nx * w, a.1 + ny * w, 0.0],
            [base.0 + nx * w, base.1 + ny * w, 0.0],
            [base.0 - nx * w, base.1 - ny * w, 0.0],
            [a.0 - nx * w, a.1 - ny * w, 0.0],
        ]
    };
    let q = quad(2.5);
    let tip = [
        [b.0, b.1, 0.0],
        [base.0 + nx * head * 0.6, base.1 + ny * head * 0.6, 0.0],
        [base.0 - nx * head * 0.6, base.1 - ny * head * 0.6, 0.0],
    ];
    for t in [[q[0], q[1], q[2]], [q[0], q[2], q[3]], tip] {
        raster(t, |i, _| px[i] = ARROW);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pushback_common::config::Config;
    use pushback_common::env::make_env;
    use pushback_common::ids::Seed;
    use pushback_common::task::Task;

    fn info() -> FrameInfo {
        FrameInfo { title: "walk · test".into(), hits: 0, since_hit: None, fell: false, travelled: 0.0, dt: 0.02 }
    }

    #[test]
    fn the_robot_is_lit_casts_a_shadow_and_frames_repeat_exactly() {
        let cfg = Config::preset(Task::Walk);
        let mut env = make_env(Task::Walk, &cfg.env);
        env.reset(Seed(3));
        let scene = env.scene().unwrap();
        let a = draw(&scene, &info());
        let b = draw(&scene, &info());
        assert_eq!((a.width, a.height), (640, 360));
        assert!(a.pixels == b.pixels, "the same scene draws the same pixels");
        let count = |lo: u8, hi: u8| a.pixels.iter().filter(|&&p| (lo..hi).contains(&p)).count();
        // The robot covers a visible share of the frame, in many shades of its ramps.
        let robot = count(SHELL, BALL);
        assert!(robot > 3_000, "robot pixels: {robot}");
        let shades = (SHELL..BALL).filter(|i| a.pixels.contains(i)).count();
        assert!(shades > 20, "only {shades} shades: no lighting");
        // Its shadow darkens floor tiles; the caption bar spans the top rows.
        let shadow = count(GROUND + 2 * FOG as u8, GROUND + 4 * FOG as u8);
        assert!(shadow > 500, "shadow pixels: {shadow}");
        assert!(a.pixels[..W].iter().all(|&p| p == BAR));
        assert!(a.pixels[8 * W..20 * W].contains(&WHITE), "caption text is drawn");
    }

    #[test]
    fn a_push_draws_an_arrow_and_a_fall_says_so() {
        let cfg = Config::preset(Task::Walk);
        let mut env = make_env(Task::Walk, &cfg.env);
        env.reset(Seed(3));
        let mut scene = env.scene().unwrap();
        scene.last_push = Some(Vector::new(2.4, 0.0, 0.0));
        let mut i = info();
        i.since_hit = Some(2);
        i.fell = true;
        let f = draw(&scene, &i);
        assert!(f.pixels.iter().filter(|&&p| p == ARROW).count() > 100, "an arrow along the push");
        assert!(f.pixels.contains(&RED), "FELL in red");
        i.since_hit = Some(40);
        assert!(!draw(&scene, &i).pixels.contains(&ARROW), "the arrow fades after 0.3 s");
    }
}
