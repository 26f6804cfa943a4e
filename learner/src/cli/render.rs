//! `pushback render --task T [--policy RUN_DIR] --steps N --out FILE.gif`.

use super::ConfigArgs;
use crate::checkpoint;
use crate::render::{draw, renderable, write_filmstrip, write_gif};
use anyhow::{Context, bail};
use clap::Args;
use pushback_common::env::make_env;
use pushback_common::ids::Seed;
use pushback_common::policy::{InferencePolicy, ObsNormalizer, PolicyParams, PolicySnapshot};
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
    /// Episode seed.
    #[arg(long, default_value_t = 1)]
    pub episode_seed: u64,
    #[command(flatten)]
    pub config: ConfigArgs,
}

pub fn run(a: RenderArgs) -> anyhow::Result<()> {
    let cfg = a.config.resolve(None)?;
    if !renderable(cfg.task) {
        bail!("task {} has no picture; render stand (or a later humanoid task)", cfg.task);
    }
    let mut env = make_env(cfg.task, &cfg.env);
    let (obs_dim, act_dim) = (env.spec().obs_dim(), env.spec().act_dim());
    let mut policy = match &a.policy {
        Some(p) => {
            let dir = if p.join("checkpoints").is_dir() { p.join("checkpoints") } else { p.clone() };
            let (m, bag) =
                checkpoint::load_latest(&dir).with_context(|| format!("loading a policy from {}", p.display()))?;
            let params = PolicyParams::from_bag(&bag).context("checkpoint tensors")?;
            let obs_norm = ObsNormalizer::read_from(&bag, params.spec.obs_dim).context("checkpoint normalisation")?;
            if params.spec.obs_dim != obs_dim || params.spec.act_dim != act_dim {
                bail!(
                    "checkpoint {} has obs {} / act {}, task {} has {obs_dim} / {act_dim}",
                    m.policy_version,
                    params.spec.obs_dim,
                    params.spec.act_dim,
                    cfg.task
                );
            }
            Some(InferencePolicy::new(PolicySnapshot { params, obs_norm }))
        }
        None => None,
    };
    env.reset(Seed(cfg.seed).derive(a.episode_seed));
    let (mut obs, mut action, mut value) = (vec![0.0f32; obs_dim], vec![0.0f32; act_dim], [0.0f32]);
    let mut frames = Vec::with_capacity(a.steps as usize + 1);
    let scene = env.scene().expect("renderable tasks have scenes");
    frames.push(draw(&scene, false));
    let mut hits = env.hits();
    for _ in 0..a.steps {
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
    write_gif(&a.out, &frames)?;
    let strip = a.out.with_extension("png");
    write_filmstrip(&strip, &frames)?;
    let mean_impulse = if hits > 0 { env.push_impulse_total() / hits as f32 } else { 0.0 };
    println!(
        "wrote {} ({} frames, {hits} hits, mean push {mean_impulse:.3} N·s) and {}",
        a.out.display(),
        frames.len(),
        strip.display()
    );
    Ok(())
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
        let config =
            ConfigArgs { task: Some(pushback_common::task::Task::Stand), config: Some(cfg), ..Default::default() };
        run(RenderArgs { steps: 150, out: out.clone(), policy: None, episode_seed: 1, config }).unwrap();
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
        let config = ConfigArgs { task: Some(pushback_common::task::Task::Walk), ..Default::default() };
        run(RenderArgs { steps: 60, out: out.clone(), policy: None, episode_seed: 1, config }).unwrap();
        let gif = std::fs::read(&out).unwrap();
        assert_eq!(&gif[..3], b"GIF");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
