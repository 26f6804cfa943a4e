//! `pushback demo`: the README's first command. Trains the push-recovery task (RAS) on the
//! local cores, evaluates the trained policy and the walking engine alone on T_S (pushes from
//! behind), prints the two side by side and renders an episode of each.

use anyhow::{Context, bail};
use clap::Args;
use pushback_common::config::Config;
use pushback_common::ids::Seed;
use pushback_common::task::{EvalTask, Task};
use pushback_lab::eval::verdict::verdict;
use pushback_lab::eval::{EvalOptions, EvalReport, PolicyChoice, evaluate};
use pushback_lab::render::{Style, filmstrip_picks, render_episode, write_filmstrip, write_gif};
use pushback_learner::run_dir::{ResumePolicy, RunDir};
use pushback_learner::run_policy::RunPolicy;
use pushback_learner::session::{SessionOptions, train};
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Training steps. Every RAS session of the campaign (EXPERIMENTS.md) already fell an order
    /// of magnitude less often than the walking engine by 500k; 800k leaves a margin.
    #[arg(long, default_value_t = 800_000)]
    pub steps: u64,
    /// Evaluation steps on T_S for the policy and for the walking engine alone.
    #[arg(long, default_value_t = 20_000)]
    pub eval_steps: u64,
    /// Control steps of each rendered episode (20 ms each).
    #[arg(long, default_value_t = 750)]
    pub render_steps: u32,
    /// Output directory (default: runs/demo-<UTC date>-<time>). Rerunning with the same one
    /// resumes the training and redoes the rest.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of the training run and of the evaluation.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// No progress bars.
    #[arg(long)]
    pub no_progress: bool,
}

pub async fn run(a: DemoArgs) -> anyhow::Result<()> {
    if a.steps == 0 || a.eval_steps == 0 {
        bail!("--steps and --eval-steps must be at least 1");
    }
    let out = a.out.clone().unwrap_or_else(|| RunDir::timestamped("demo").path().to_path_buf());
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let run_dir = RunDir::new(out.join("ras"));
    let resume = run_dir.resume_policy();
    let mut cfg =
        if resume == ResumePolicy::Require { run_dir.load_config(Task::Ras)? } else { Config::preset(Task::Ras) };
    cfg.total_timesteps = a.steps;
    if resume == ResumePolicy::Refuse {
        cfg.seed = a.seed;
    }
    let started = std::time::Instant::now();
    println!(
        "pushback demo, 1/3: training RAS (pushes from behind, the paper's π_S) for {} steps on {} local actor processes; \
         about 4 minutes on 2 idle cores. Ctrl-C stops it; the same command with --out {} continues.",
        a.steps,
        cfg.actors,
        out.display()
    );
    let trained = train(
        cfg,
        SessionOptions {
            run_dir: run_dir.clone(),
            resume,
            show_progress: !a.no_progress,
            init_from: None,
            metrics_listen: None,
        },
    )
    .await?;
    if trained.interrupted {
        println!(
            "interrupted at {} steps; checkpoint written in {}",
            trained.status.timesteps,
            run_dir.path().display()
        );
        return Ok(());
    }
    println!("trained {} steps in {:.0} s", trained.status.timesteps, trained.wall_seconds);

    println!("pushback demo, 2/3: {} steps on T_S for the walking engine alone, then for the policy", a.eval_steps);
    let eval = |policy: PolicyChoice| {
        evaluate(&EvalOptions {
            policy,
            tasks: vec![EvalTask::Sagittal],
            steps: a.eval_steps,
            seed: a.seed,
            workers: None,
            streams: 16,
            resamples: 2000,
            progress: !a.no_progress,
            push_speed: None,
            until_falls: None,
        })
    };
    let baseline = eval(PolicyChoice::Baseline(Box::new(Config::preset(Task::Walk))))?;
    let policy = eval(PolicyChoice::Run(run_dir.path().to_path_buf()))?;
    write_json(&out.join("baseline.json"), &baseline)?;
    write_json(&out.join("eval.json"), &policy)?;
    let (b, p) = (&baseline.results[0], &policy.results[0]);
    println!("\nT_S, a ball from behind every few seconds, {} control steps of 20 ms each:", a.eval_steps);
    println!("  {:<24} {:<58} walking speed while up", "", "steps per fall [95% interval]");
    for (name, r) in [("walking engine alone", b), ("walking engine + policy", p)] {
        println!(
            "  {name:<24} {:<58} {:.3} m/s ({:.0} % of the command)",
            r.figure(2000).cell(),
            r.speed_for_rule(),
            100.0 * r.speed_for_rule() / r.commanded_speed
        );
    }
    println!("  {}", verdict(b, p));

    println!("\npushback demo, 3/3: rendering {} steps of each", a.render_steps);
    let policy_run = RunPolicy::load(run_dir.path())?;
    let seed = Seed(a.seed).derive(7);
    // Zero residuals on the same task are the walking engine alone, under the same pushes.
    let pushed = run_dir.load_config(Task::Ras)?;
    let episodes = [
        ("episode-policy.gif", Some(&policy_run), "ras · walking engine + trained policy"),
        ("episode-baseline.gif", None, "ras · walking engine alone"),
    ];
    for (file, policy, title) in episodes {
        render(&out.join(file), &pushed, policy, seed, a.render_steps, title)?;
    }
    println!("done in {:.0} s; everything is in {}", started.elapsed().as_secs_f64(), out.display());
    Ok(())
}

fn render(
    path: &Path,
    cfg: &Config,
    policy: Option<&RunPolicy>,
    seed: Seed,
    steps: u32,
    title: &str,
) -> anyhow::Result<()> {
    let ep = render_episode(cfg, policy, seed, steps, Style::Shaded, title)?;
    write_gif(path, &ep.frames)?;
    write_filmstrip(&path.with_extension("png"), &ep.frames, &filmstrip_picks(ep.frames.len(), &ep.hit_steps))?;
    let fell = ep.fell;
    println!(
        "  {} ({} frames, {} hits{}) and its filmstrip",
        path.display(),
        ep.frames.len(),
        ep.hits,
        if fell { ", fell" } else { "" }
    );
    Ok(())
}

fn write_json(path: &Path, r: &EvalReport) -> anyhow::Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(r)? + "\n").with_context(|| format!("writing {}", path.display()))
}
