//! `pushback render`: an episode as an animated GIF plus a PNG filmstrip. The default style is
//! a shaded 3D view of the robot's collision shapes (`shaded`); `lines` is the stick figure.
//! Deterministic for a seed.

mod caption;
mod lines;
mod mesh;
mod shaded;

use anyhow::{Context, bail};
use pushback_common::config::Config;
use pushback_common::env::{Scene, make_env};
use pushback_common::ids::Seed;
use pushback_common::policy::InferencePolicy;
use pushback_common::task::Task;
use pushback_common::trajectory::EpisodeEnd;
use pushback_learner::run_policy::RunPolicy;
use std::path::Path;

/// How frames are drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Style {
    /// Shaded 3D: collision shapes, sun and shadow, floor tiles, ball, push arrows, caption; 640 × 360.
    #[default]
    Shaded,
    /// Stick figure, side and front views; 400 × 200.
    Lines,
}

/// One frame, palette-indexed, row-major.
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<u8>,
    /// RGB triples the pixels index.
    pub palette: &'static [u8],
}

impl Canvas {
    fn rgb(&self, x: usize, y: usize) -> [u8; 3] {
        let c = self.pixels[y * self.width + x] as usize * 3;
        [self.palette[c], self.palette[c + 1], self.palette[c + 2]]
    }
}

/// What a frame's caption says beside the scene.
pub struct FrameInfo {
    /// Task and policy, e.g. "ras · policy runs/x".
    pub title: String,
    pub hits: usize,
    /// Control steps since the newest hit (`None` before the first).
    pub since_hit: Option<u32>,
    /// The episode ended with a fall on this frame.
    pub fell: bool,
    /// Forward distance walked so far, m.
    pub travelled: f32,
    /// Seconds per control step.
    pub dt: f32,
}

impl FrameInfo {
    fn caption(&self, scene: &Scene) -> String {
        let t = scene.step as f32 * self.dt;
        let mut s = format!(
            "{} · step {} ({t:.1} s) · {} hit{}",
            self.title,
            scene.step,
            self.hits,
            if self.hits == 1 { "" } else { "s" }
        );
        if self.travelled.abs() > 1e-3 {
            s += &format!(" · walked {:.2} m ({:.2} m/s)", self.travelled, self.travelled / t.max(1e-3));
        }
        s
    }
}

fn draw(style: Style, scene: &Scene, info: &FrameInfo) -> Canvas {
    match style {
        Style::Shaded => shaded::draw(scene, info),
        Style::Lines => lines::draw(scene, info),
    }
}

/// Writes frames as an animated GIF (frames 20 ms of simulated time apart, shown in real time;
/// the shaded style keeps every other frame to halve the file).
pub fn write_gif(path: &Path, frames: &[Canvas]) -> anyhow::Result<()> {
    let Some(first) = frames.first() else { bail!("no frames to write to {}", path.display()) };
    let (w, h) = (first.width as u16, first.height as u16);
    let every = if first.width > 400 { 2 } else { 1 };
    let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = gif::Encoder::new(std::io::BufWriter::new(file), w, h, first.palette)?;
    enc.set_repeat(gif::Repeat::Infinite)?;
    for f in frames.iter().step_by(every) {
        let mut frame = gif::Frame::from_indexed_pixels(w, h, f.pixels.clone(), None);
        frame.delay = 2 * every as u16;
        enc.write_frame(&frame)?;
    }
    Ok(())
}

/// The frames a filmstrip shows: 8 steps across the moments that matter. With a hit, from
/// just before the newest hit that preceded the end (the push and the response), else evenly
/// over the episode.
pub fn filmstrip_picks(frames: usize, hit_steps: &[usize]) -> Vec<usize> {
    let k = frames.clamp(1, 8);
    let last = frames.saturating_sub(1);
    let Some(&hit) = hit_steps.iter().rev().find(|&&s| s + 8 < last).or(hit_steps.last()) else {
        return (0..k).map(|i| i * frames / k).collect();
    };
    let start = hit.saturating_sub(6);
    let end = (start + 105).min(last).max(start);
    (0..k).map(|i| start + i * (end - start) / (k - 1).max(1)).collect()
}

/// Writes the picked frames as an RGB PNG, four to a row.
pub fn write_filmstrip(path: &Path, frames: &[Canvas], picks: &[usize]) -> anyhow::Result<()> {
    let Some(first) = frames.first() else { bail!("no frames to write to {}", path.display()) };
    let (w, h) = (first.width, first.height);
    let cols = picks.len().clamp(1, 4);
    let rows = picks.len().div_ceil(cols).max(1);
    let gap = 4;
    let (sw, sh) = (cols * w + (cols - 1) * gap, rows * h + (rows - 1) * gap);
    let mut rgb = vec![255u8; sw * sh * 3];
    for (i, &f) in picks.iter().enumerate() {
        let (ox, oy) = ((i % cols) * (w + gap), (i / cols) * (h + gap));
        let frame = &frames[f.min(frames.len() - 1)];
        for y in 0..h {
            for x in 0..w {
                let o = ((oy + y) * sw + ox + x) * 3;
                rgb[o..o + 3].copy_from_slice(&frame.rgb(x, y));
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
    /// Frame index of each hit.
    pub hit_steps: Vec<usize>,
    /// Mean impulse per hit, N·s (0 without hits).
    pub mean_impulse: f32,
    /// The episode ended in a fall.
    pub fell: bool,
    /// Mean wall time to draw a frame, ms (physics excluded).
    pub draw_ms: f64,
}

/// Runs `cfg`'s task from `seed` for at most `steps` control steps, with `policy`'s mean action
/// (zero actions without one: the stance or the walking engine alone), drawing every step.
/// `title` heads the shaded style's caption.
pub fn render_episode(
    cfg: &Config,
    policy: Option<&RunPolicy>,
    seed: Seed,
    steps: u32,
    style: Style,
    title: &str,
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
    let dt = cfg.env.nao.control_dt;
    let mut info = FrameInfo { title: title.to_string(), hits: 0, since_hit: None, fell: false, travelled: 0.0, dt };
    let mut frames = Vec::with_capacity(steps as usize + 1);
    let mut hit_steps = Vec::new();
    let mut draw_time = std::time::Duration::ZERO;
    let mut shoot = |scene: &Scene, info: &FrameInfo, frames: &mut Vec<Canvas>| {
        let t = std::time::Instant::now();
        frames.push(draw(style, scene, info));
        draw_time += t.elapsed();
    };
    shoot(&env.scene().expect("renderable tasks have scenes"), &info, &mut frames);
    for _ in 0..steps {
        env.observe(&mut obs);
        if let Some(p) = policy.as_mut() {
            p.forward(&obs, &mut action, &mut value);
        }
        let out = env.step(&action);
        info.since_hit = info.since_hit.map(|s| s + 1);
        if env.hits() > info.hits {
            info.hits = env.hits();
            info.since_hit = Some(0);
            hit_steps.push(frames.len());
        }
        info.fell = out.end == Some(EpisodeEnd::Terminated);
        info.travelled = env.travelled();
        shoot(&env.scene().expect("renderable tasks have scenes"), &info, &mut frames);
        if out.end.is_some() {
            break;
        }
    }
    let hits = info.hits;
    let mean_impulse = if hits > 0 { env.push_impulse_total() / hits as f32 } else { 0.0 };
    let draw_ms = draw_time.as_secs_f64() * 1e3 / frames.len() as f64;
    Ok(RenderedEpisode { frames, hits, hit_steps, mean_impulse, fell: info.fell, draw_ms })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_filmstrip_starts_just_before_the_last_push_before_the_end() {
        assert_eq!(filmstrip_picks(5, &[]), vec![0, 1, 2, 3, 4]);
        assert_eq!(filmstrip_picks(800, &[]), vec![0, 100, 200, 300, 400, 500, 600, 700]);
        // The hit at 395 leaves too little after it; the one at 300 is shown with its aftermath.
        let p = filmstrip_picks(400, &[100, 300, 395]);
        assert_eq!(p.len(), 8);
        assert_eq!(p[0], 294);
        assert_eq!(*p.last().unwrap(), 399);
        assert!(p.windows(2).all(|w| w[0] < w[1]));
    }
}
