//! `pushback render --task T [--policy RUN_DIR] --steps N --out FILE.gif`.

use super::PresetArgs;
use clap::Args;
use pushback_common::ids::Seed;
use pushback_lab::render::{Style, filmstrip_picks, render_episode, write_filmstrip, write_gif};
use pushback_learner::run_policy::RunPolicy;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Control steps to draw (one frame each).
    #[arg(long, default_value_t = 150)]
    pub steps: u32,
    /// Output GIF; a PNG filmstrip is written beside it (same name, .png).
    #[arg(long)]
    pub out: PathBuf,
    /// A run directory (or its checkpoints/ folder): act with the newest checkpoint's mean action.
    /// Without it the env gets zero actions (the stance or the walking engine alone).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Episode seed (mixed with the config's seed).
    #[arg(long, default_value_t = 1)]
    pub episode_seed: u64,
    /// `shaded` (3D, 640 × 360) or `lines` (stick figure, 400 × 200).
    #[arg(long, value_enum, default_value_t = Style::Shaded)]
    pub style: Style,
    /// The env: task preset and config file.
    #[command(flatten)]
    pub config: PresetArgs,
}

pub fn run(a: RenderArgs) -> anyhow::Result<()> {
    let policy = a.policy.as_deref().map(RunPolicy::load).transpose()?;
    // A policy brings its task's config unless --task/--config say otherwise.
    let cfg = match (&a.policy, a.config.task, &a.config.config) {
        (Some(dir), None, None) => {
            pushback_learner::run_dir::RunDir::new(dir).load_config(pushback_common::task::Task::Stand)?
        }
        _ => a.config.resolve(None)?,
    };
    let title = match &a.policy {
        Some(d) => format!("{} · policy {}", cfg.task, short_path(d)),
        None if cfg.task == pushback_common::task::Task::Stand => "stand · no policy".to_string(),
        None => format!("{} · walking engine alone", cfg.task),
    };
    let ep = render_episode(&cfg, policy.as_ref(), Seed(cfg.seed).derive(a.episode_seed), a.steps, a.style, &title)?;
    write_gif(&a.out, &ep.frames)?;
    let strip = a.out.with_extension("png");
    write_filmstrip(&strip, &ep.frames, &filmstrip_picks(ep.frames.len(), &ep.hit_steps))?;
    println!(
        "wrote {} ({} frames, {} hits, mean push {:.3} N·s{}, {:.1} ms to draw a frame) and {}",
        a.out.display(),
        ep.frames.len(),
        ep.hits,
        ep.mean_impulse,
        if ep.fell { ", fell" } else { "" },
        ep.draw_ms,
        strip.display()
    );
    Ok(())
}

/// The last two components of a run directory (`ras/session-0`), for a caption.
fn short_path(d: &std::path::Path) -> String {
    let parts: Vec<String> =
        d.components().rev().take(2).map(|c| c.as_os_str().to_string_lossy().into_owned()).collect();
    parts.into_iter().rev().collect::<Vec<_>>().join("/")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stand_renders_a_valid_gif_whose_frames_differ() {
        let dir = std::env::temp_dir().join(format!("pushback-render-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let toml = "[env.stand.push]\nenabled = true\nwait_steps = 10\nspeed = 10.0\n";
        let cfg = dir.join("push.toml");
        std::fs::write(&cfg, toml).unwrap();
        let out = dir.join("x.gif");
        let config = PresetArgs { task: Some(pushback_common::task::Task::Stand), config: Some(cfg) };
        run(RenderArgs { steps: 150, out: out.clone(), policy: None, episode_seed: 1, style: Style::Lines, config })
            .unwrap();
        let mut opts = gif::DecodeOptions::new();
        opts.set_color_output(gif::ColorOutput::Indexed);
        let mut dec = opts.read_info(std::fs::File::open(&out).unwrap()).unwrap();
        let mut frames = Vec::new();
        while let Some(f) = dec.read_next_frame().unwrap() {
            frames.push(f.buffer.to_vec());
        }
        assert_eq!(frames.len(), 151);
        assert!(
            frames.windows(2).filter(|w| w[0] != w[1]).count() > 100,
            "the step counter and the ball change frames"
        );
        let png = std::fs::read(out.with_extension("png")).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn walk_renders() {
        let dir = std::env::temp_dir().join(format!("pushback-render-walk-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("w.gif");
        let config = PresetArgs { task: Some(pushback_common::task::Task::Walk), config: None };
        run(RenderArgs { steps: 60, out: out.clone(), policy: None, episode_seed: 1, style: Style::Shaded, config })
            .unwrap();
        let gif = std::fs::read(&out).unwrap();
        assert_eq!(&gif[..3], b"GIF");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
