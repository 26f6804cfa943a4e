//! `pushback render`: an episode as an animated GIF plus a PNG filmstrip. Each frame shows the
//! robot as a stick figure from the side (x–z) and from the front (y–z), the ball, a red marker
//! on frames with a hit, and the step counter. Deterministic for a seed.

use crate::run_policy::RunPolicy;
use anyhow::{Context, bail};
use pushback_common::config::Config;
use pushback_common::env::{Scene, make_env};
use pushback_common::ids::Seed;
use pushback_common::policy::InferencePolicy;
use pushback_common::task::Task;
use rapier3d::prelude::Vector;
use std::path::Path;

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
pub const FONT: [u16; 10] = [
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

/// One frame, palette-indexed, row-major.
pub struct Canvas(pub Vec<u8>);

impl Canvas {
    fn new() -> Self {
        Canvas(vec![BG; W * H])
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
pub fn draw(scene: &Scene, hit: bool) -> Canvas {
    let mut c = Canvas::new();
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
    if hit {
        c.disc((W as f32 - 14.0, 14.0), 7.0, HIT);
    }
    c.number(6, 6, scene.step, INK);
    c
}

/// Writes frames as an animated GIF (20 ms control steps shown at 2 cs per frame).
pub fn write_gif(path: &Path, frames: &[Canvas]) -> anyhow::Result<()> {
    let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = gif::Encoder::new(std::io::BufWriter::new(file), W as u16, H as u16, &PALETTE)?;
    enc.set_repeat(gif::Repeat::Infinite)?;
    for f in frames {
        let mut frame = gif::Frame::from_indexed_pixels(W as u16, H as u16, f.0.clone(), None);
        frame.delay = 2;
        enc.write_frame(&frame)?;
    }
    Ok(())
}

/// Writes up to 8 evenly spaced frames side by side as an RGB PNG.
pub fn write_filmstrip(path: &Path, frames: &[Canvas]) -> anyhow::Result<()> {
    let k = frames.len().clamp(1, 8);
    let picks: Vec<&Canvas> = (0..k).map(|i| &frames[i * frames.len() / k]).collect();
    let (sw, sh) = (W * k, H);
    let mut rgb = vec![0u8; sw * sh * 3];
    for (i, f) in picks.iter().enumerate() {
        for y in 0..H {
            for x in 0..W {
                let c = f.0[y * W + x] as usize;
                let o = (y * sw + i * W + x) * 3;
                rgb[o..o + 3].copy_from_slice(&PALETTE[c * 3..c * 3 + 3]);
            }
        }
    }
    write_rgb_png(path, sw, sh, &rgb)
}

/// An 8-bit RGB image, row-major, as a PNG file.
pub fn write_rgb_png(path: &Path, width: usize, height: usize, rgb: &[u8]) -> anyhow::Result<()> {
    let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width as u32, height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()?.write_image_data(rgb)?;
    Ok(())
}

/// Does `task` have a picture? (Cart-pole has none yet.)
pub fn renderable(task: Task) -> bool {
    task != Task::Cartpole
}

/// A drawn episode.
pub struct RenderedEpisode {
    /// The reset state, then one frame per control step until the budget or the episode ends.
    pub frames: Vec<Canvas>,
    pub hits: usize,
    /// Mean impulse per hit, N·s (0 without hits).
    pub mean_impulse: f32,
}

/// Runs `cfg`'s task from `seed` for at most `steps` control steps, with `policy`'s mean action
/// (zero actions without one: the stance or the walking engine alone), drawing every step.
pub fn render_episode(
    cfg: &Config,
    policy: Option<&RunPolicy>,
    seed: Seed,
    steps: u32,
) -> anyhow::Result<RenderedEpisode> {
    if !renderable(cfg.task) {
        bail!("task {} has no picture; render stand (or a later humanoid task)", cfg.task);
    }
    let mut env = make_env(cfg.task, &cfg.env);
    let (obs_dim, act_dim) = (env.spec().obs_dim(), env.spec().act_dim());
    if let Some(p) = policy {
        p.check_dims(obs_dim, act_dim, cfg.task)?;
    }
    let mut policy = policy.map(|p| InferencePolicy::new(p.snapshot.clone()));
    env.reset(seed);
    let (mut obs, mut action, mut value) = (vec![0.0f32; obs_dim], vec![0.0f32; act_dim], [0.0f32]);
    let mut frames = Vec::with_capacity(steps as usize + 1);
    let scene = env.scene().expect("renderable tasks have scenes");
    frames.push(draw(&scene, false));
    let mut hits = env.hits();
    for _ in 0..steps {
        env.observe(&mut obs);
        if let Some(p) = policy.as_mut() {
            p.forward(&obs, &mut action, &mut value);
        }
        let out = env.step(&action);
        let hit = env.hits() > hits;
        hits = env.hits();
        frames.push(draw(&env.scene().expect("renderable tasks have scenes"), hit));
        if out.end.is_some() {
            break;
        }
    }
    let mean_impulse = if hits > 0 { env.push_impulse_total() / hits as f32 } else { 0.0 };
    Ok(RenderedEpisode { frames, hits, mean_impulse })
}
