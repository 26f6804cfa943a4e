//! `pushback distill`: imitation learning of two (or more) experts into one fresh network, as
//! the paper's π_IL. Each expert runs on the evaluation task it is strong on (its mean action,
//! its own observation statistics) and every state it visits is labelled with its action
//! (positive) and with the other experts' actions (negative, their mean when there are several).
//! The student's action means are fitted with the triplet-style loss or plain MSE
//! (`DistillConfig`), optionally followed by DAgger rounds: the student runs the tasks itself
//! and the experts label the states it visits. The result is a run directory (`config.toml`,
//! `checkpoints/`, `distill.json`) that `eval` and `render` load like a trained one.
//! Deterministic for a seed.

use anyhow::{Context, bail};
use candle_core::Tensor;
use indicatif::{ProgressBar, ProgressStyle};
use pushback_common::config::{Config, DistillConfig, DistillLoss};
use pushback_common::env::{make_env, spec_for};
use pushback_common::ids::Seed;
use pushback_common::policy::{InferencePolicy, PolicySpec};
use pushback_common::task::{EvalTask, Task};
use pushback_learner::checkpoint::{self, Manifest};
use pushback_learner::ppo::Ppo;
use pushback_learner::run_dir::RunDir;
use pushback_learner::run_policy::RunPolicy;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// One expert and the task it is strong on.
#[derive(Clone, Debug)]
pub struct ExpertSpec {
    pub dir: PathBuf,
    pub task: EvalTask,
}

#[derive(Clone, Debug)]
pub struct DistillOptions {
    pub experts: Vec<ExpertSpec>,
    pub out: PathBuf,
    /// States collected per expert (and per expert task in each DAgger round).
    pub states: usize,
    pub epochs: usize,
    pub dagger_rounds: usize,
    pub seed: u64,
    /// Loss, margin, weight, step size, minibatch.
    pub cfg: DistillConfig,
    pub progress: bool,
}

struct Expert {
    spec: ExpertSpec,
    cfg: Config,
    policy: InferencePolicy,
}

/// What `distill.json` records.
#[derive(Debug, Serialize)]
struct Record {
    experts: Vec<(String, EvalTask)>,
    loss: DistillLoss,
    margin: f64,
    weight: f64,
    states: usize,
    epochs: usize,
    dagger_rounds: usize,
    seed: u64,
    /// Mean loss of each epoch, in order (DAgger rounds append theirs).
    epoch_losses: Vec<f64>,
}

/// States (raw observations) and the positive and negative action labels of each.
#[derive(Default)]
struct Dataset {
    obs: Vec<f32>,
    pos: Vec<f32>,
    neg: Vec<f32>,
}

impl Dataset {
    fn len(&self, obs_dim: usize) -> usize {
        self.obs.len() / obs_dim
    }
}

/// Labels `obs` (raw rows) from expert `strong`: its action positive, the others' mean negative.
fn label(experts: &mut [Expert], strong: usize, obs: &[f32], data: &mut Dataset) {
    let act_dim = experts[strong].policy.spec().act_dim;
    let rows = obs.len() / experts[strong].policy.spec().obs_dim;
    let (mut a, mut v) = (vec![0.0f32; rows * act_dim], vec![0.0f32; rows]);
    experts[strong].policy.forward(obs, &mut a, &mut v);
    let mut neg = vec![0.0f32; rows * act_dim];
    let others = experts.len() - 1;
    for (k, e) in experts.iter_mut().enumerate().filter(|(k, _)| *k != strong) {
        let _ = k;
        let mut b = vec![0.0f32; rows * act_dim];
        e.policy.forward(obs, &mut b, &mut v);
        for (n, x) in neg.iter_mut().zip(&b) {
            *n += x / others as f32;
        }
    }
    data.obs.extend_from_slice(obs);
    data.pos.extend(a);
    data.neg.extend(neg);
}

/// `states` raw observations of `task` (its pushes, on `cfg`'s robot) visited by `act`.
fn visit(
    cfg: &Config,
    task: EvalTask,
    states: usize,
    seed: Seed,
    act: &mut dyn FnMut(&[f32], &mut [f32]),
) -> anyhow::Result<Vec<f32>> {
    let env_cfg = task.apply(cfg.task, &cfg.env).map_err(anyhow::Error::msg)?;
    let mut env = make_env(cfg.task, &env_cfg);
    let (od, ad) = (env.spec().obs_dim(), env.spec().act_dim());
    let (mut obs, mut action) = (vec![0.0f32; od], vec![0.0f32; ad]);
    let mut out = Vec::with_capacity(states * od);
    let mut episode = 0;
    env.reset(seed.derive(episode));
    for _ in 0..states {
        env.observe(&mut obs);
        out.extend_from_slice(&obs);
        act(&obs, &mut action);
        if env.step(&action).end.is_some() {
            episode += 1;
            env.reset(seed.derive(episode));
        }
    }
    Ok(out)
}

fn loss_fn(cfg: &DistillConfig, pos: Tensor, neg: Tensor) -> impl Fn(&Tensor) -> candle_core::Result<Tensor> {
    let (kind, margin, weight) = (cfg.loss, cfg.margin, cfg.weight);
    move |mean: &Tensor| {
        let d_pos = mean.sub(&pos)?.sqr()?.sum(1)?;
        match kind {
            DistillLoss::Mse => d_pos.mean_all(),
            DistillLoss::Triplet => {
                let d_neg = mean.sub(&neg)?.sqr()?.sum(1)?;
                let hinge = d_pos.sub(&d_neg)?.affine(1.0, margin)?.relu()?;
                d_pos.add(&hinge.affine(weight, 0.0)?)?.mean_all()
            }
        }
    }
}

/// `epochs` passes of shuffled minibatches over `data`; the mean loss of each epoch.
fn fit(
    student: &mut Ppo,
    data: &Dataset,
    a: &DistillOptions,
    rng: &mut ChaCha8Rng,
    bar: &ProgressBar,
) -> anyhow::Result<Vec<f64>> {
    let PolicySpec { obs_dim: od, act_dim: ad, .. } = student.spec;
    let n = data.len(od);
    let mut order: Vec<usize> = (0..n).collect();
    let mb = a.cfg.minibatch.max(1);
    let mut losses = Vec::new();
    for _ in 0..a.epochs {
        order.shuffle(rng);
        let (mut sum, mut count) = (0.0, 0);
        for chunk in order.chunks(mb) {
            let rows = |src: &[f32], d: usize| {
                chunk.iter().flat_map(|&i| src[i * d..(i + 1) * d].iter().copied()).collect::<Vec<f32>>()
            };
            let pos = Tensor::from_vec(rows(&data.pos, ad), (chunk.len(), ad), &candle_core::Device::Cpu)?;
            let neg = Tensor::from_vec(rows(&data.neg, ad), (chunk.len(), ad), &candle_core::Device::Cpu)?;
            sum += fit_means(student, &rows(&data.obs, od), loss_fn(&a.cfg, pos, neg), a.cfg.learning_rate)?;
            count += 1;
            bar.inc(chunk.len() as u64);
        }
        losses.push(sum / f64::from(count.max(1)));
    }
    Ok(losses)
}

/// One supervised step on `loss(the student's action means of the raw observations)`,
/// normalised with the student's statistics; returns the loss before the step.
fn fit_means(
    student: &mut Ppo,
    raw_obs: &[f32],
    loss: impl Fn(&Tensor) -> candle_core::Result<Tensor>,
    lr: f64,
) -> candle_core::Result<f64> {
    let l = loss(&student.means(raw_obs)?)?;
    let value = f64::from(l.to_scalar::<f32>()?);
    student.descend(&l, lr)?;
    Ok(value)
}

pub fn distill(a: &DistillOptions) -> anyhow::Result<PathBuf> {
    if a.experts.len() < 2 {
        bail!("distill needs at least two experts (--expert RUN_DIR=TASK, one per strong task)");
    }
    if a.states == 0 || a.epochs == 0 {
        bail!("--states and --epochs must be at least 1");
    }
    if RunDir::new(&a.out).checkpoints().is_dir() {
        bail!("{} already holds a policy; choose another --out", a.out.display());
    }
    let mut experts = Vec::new();
    for e in &a.experts {
        let cfg = RunDir::new(&e.dir).load_config(Task::Walk)?;
        let policy = RunPolicy::load(&e.dir)?;
        experts.push(Expert { spec: e.clone(), cfg, policy: InferencePolicy::new(policy.snapshot) });
    }
    let first = experts[0].policy.spec();
    for e in &experts[1..] {
        if e.policy.spec().obs_dim != first.obs_dim || e.policy.spec().act_dim != first.act_dim {
            bail!(
                "{} acts on obs {} / act {}, {} on obs {} / act {}: experts must share the spaces",
                experts[0].spec.dir.display(),
                first.obs_dim,
                first.act_dim,
                e.spec.dir.display(),
                e.policy.spec().obs_dim,
                e.policy.spec().act_dim
            );
        }
    }
    let student_cfg = experts[0].cfg.clone();
    let spec = PolicySpec { obs_dim: first.obs_dim, act_dim: first.act_dim, hidden: student_cfg.ppo.hidden as usize };
    let total = (a.states * experts.len()) as u64 * (1 + a.dagger_rounds as u64) * (a.epochs as u64 + 1);
    let bar = if a.progress { ProgressBar::new(total) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} states·passes {per_sec} eta {eta} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let seed = Seed(a.seed);
    let mut data = Dataset::default();
    bar.set_message("collecting expert states");
    for i in 0..experts.len() {
        let (cfg, task) = (experts[i].cfg.clone(), experts[i].spec.task);
        let mut v = [0.0f32];
        let mut act = |o: &[f32], out: &mut [f32]| experts[i].policy.forward(o, out, &mut v);
        let obs = visit(&cfg, task, a.states, seed.derive(i as u64), &mut act)?;
        bar.inc(a.states as u64);
        label(&mut experts, i, &obs, &mut data);
    }
    let mut student = Ppo::new(spec, student_cfg.ppo.clone(), seed.derive(1000).0).context("building the student")?;
    student.obs_norm.update(&data.obs);
    let mut rng = ChaCha8Rng::seed_from_u64(seed.derive(2000).0);
    bar.set_message(format!("fitting {:?}", a.cfg.loss));
    let mut epoch_losses = fit(&mut student, &data, a, &mut rng, &bar)?;
    for round in 0..a.dagger_rounds {
        bar.set_message(format!("DAgger round {}", round + 1));
        let mut policy = InferencePolicy::new(student.snapshot()?);
        for i in 0..experts.len() {
            let (cfg, task) = (experts[i].cfg.clone(), experts[i].spec.task);
            let mut v = [0.0f32];
            let mut act = |o: &[f32], out: &mut [f32]| policy.forward(o, out, &mut v);
            let obs = visit(&cfg, task, a.states, seed.derive(3000 + (round * experts.len() + i) as u64), &mut act)?;
            bar.inc(a.states as u64);
            label(&mut experts, i, &obs, &mut data);
        }
        epoch_losses.extend(fit(&mut student, &data, a, &mut rng, &bar)?);
    }
    bar.finish_and_clear();
    write_run(
        a,
        &student_cfg,
        &student,
        Record {
            experts: a.experts.iter().map(|e| (e.dir.display().to_string(), e.task)).collect(),
            loss: a.cfg.loss,
            margin: a.cfg.margin,
            weight: a.cfg.weight,
            states: a.states,
            epochs: a.epochs,
            dagger_rounds: a.dagger_rounds,
            seed: a.seed,
            epoch_losses,
        },
    )?;
    Ok(a.out.clone())
}

fn write_run(a: &DistillOptions, cfg: &Config, student: &Ppo, record: Record) -> anyhow::Result<()> {
    let out: &Path = &a.out;
    let run = RunDir::new(out);
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut cfg = cfg.clone();
    cfg.distill = a.cfg.clone();
    cfg.init_from = None;
    std::fs::write(run.config_file(), cfg.to_toml()).context("writing config.toml")?;
    std::fs::write(out.join("distill.json"), serde_json::to_string_pretty(&record)? + "\n")?;
    let manifest = Manifest {
        format: checkpoint::FORMAT,
        task: cfg.task,
        spec_hash: spec_for(cfg.task, &cfg.env).hash(),
        policy_version: 0,
        timesteps: 0,
        iteration: 0,
        tensors_file: String::new(),
        tensors_bytes: 0,
        tensors_fnv1a: 0,
        curriculum: None,
    };
    let state = student.state().context("reading the student's weights")?;
    checkpoint::save(&run.checkpoints(), &state, manifest, 1).context("writing the student's checkpoint")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A run directory holding an untrained `ras` policy (seeded), as an expert stand-in.
    fn fake_expert(dir: &Path, seed: u64) -> PathBuf {
        let cfg = Config::preset(Task::Ras);
        let spec = spec_for(cfg.task, &cfg.env);
        let pspec = PolicySpec { obs_dim: spec.obs_dim(), act_dim: spec.act_dim(), hidden: cfg.ppo.hidden as usize };
        let ppo = Ppo::new(pspec, cfg.ppo.clone(), seed).unwrap();
        std::fs::create_dir_all(dir).unwrap();
        std::fs::write(dir.join("config.toml"), cfg.to_toml()).unwrap();
        let manifest = Manifest {
            format: checkpoint::FORMAT,
            task: Task::Ras,
            spec_hash: spec.hash(),
            policy_version: 3,
            timesteps: 0,
            iteration: 0,
            tensors_file: String::new(),
            tensors_bytes: 0,
            tensors_fnv1a: 0,
            curriculum: None,
        };
        checkpoint::save(&dir.join("checkpoints"), &ppo.state().unwrap(), manifest, 1).unwrap();
        dir.to_path_buf()
    }

    #[test]
    fn triplet_loss_pushes_away_from_the_negative_and_mse_ignores_it() {
        let dev = candle_core::Device::Cpu;
        let t = |v: &[f32]| Tensor::from_slice(v, (1, 2), &dev).unwrap();
        let (pos, neg) = (t(&[0.0, 0.0]), t(&[0.1, 0.0]));
        let value = |cfg: &DistillConfig, mean: &[f32]| {
            loss_fn(cfg, pos.clone(), neg.clone())(&t(mean)).unwrap().to_scalar::<f32>().unwrap()
        };
        let triplet = DistillConfig::default();
        let mse = DistillConfig { loss: DistillLoss::Mse, ..DistillConfig::default() };
        // At the positive: MSE 0, the triplet still wants the margin from the nearby negative.
        assert_eq!(value(&mse, &[0.0, 0.0]), 0.0);
        assert!((value(&triplet, &[0.0, 0.0]) - (0.1 - 0.01)).abs() < 1e-6);
        // Moving away from the negative lowers the triplet loss at equal distance to the positive.
        assert!(value(&triplet, &[-0.05, 0.0]) < value(&triplet, &[0.05, 0.0]));
        assert_eq!(value(&mse, &[-0.05, 0.0]), value(&mse, &[0.05, 0.0]));
    }

    /// The same seed gives the same student byte for byte; the losses give different students;
    /// the result loads like any run.
    #[test]
    fn distillation_is_deterministic_and_writes_a_loadable_run() {
        let root = std::env::temp_dir().join(format!("pushback-distill-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let a = fake_expert(&root.join("a"), 1);
        let b = fake_expert(&root.join("b"), 2);
        let opts = |out: &str, loss| DistillOptions {
            experts: vec![
                ExpertSpec { dir: a.clone(), task: EvalTask::Sagittal },
                ExpertSpec { dir: b.clone(), task: EvalTask::Left },
            ],
            out: root.join(out),
            states: 300,
            epochs: 2,
            dagger_rounds: 1,
            seed: 7,
            cfg: DistillConfig { loss, ..DistillConfig::default() },
            progress: false,
        };
        let bytes = |out: &str| {
            let dir = root.join(out).join("checkpoints");
            let f = std::fs::read_dir(&dir)
                .unwrap()
                .filter_map(|e| e.ok().map(|e| e.path()))
                .find(|p| p.extension().is_some_and(|x| x == "safetensors"))
                .unwrap();
            std::fs::read(f).unwrap()
        };
        distill(&opts("s1", DistillLoss::Triplet)).unwrap();
        distill(&opts("s2", DistillLoss::Triplet)).unwrap();
        distill(&opts("s3", DistillLoss::Mse)).unwrap();
        assert_eq!(bytes("s1"), bytes("s2"));
        assert_ne!(bytes("s1"), bytes("s3"));
        let loaded = RunPolicy::load(&root.join("s1")).unwrap();
        loaded.check_dims(39, 10, Task::Ras).unwrap();
        assert!(distill(&opts("s1", DistillLoss::Triplet)).is_err(), "an existing policy is not overwritten");
        let _ = std::fs::remove_dir_all(&root);
    }
}
