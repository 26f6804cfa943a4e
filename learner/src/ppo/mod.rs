//! PPO (clipped surrogate, GAE, clipped value loss, Adam, global grad-norm clipping, minibatch
//! epochs, advantage normalisation, running observation normalisation) in candle.
//! No transport types here: it consumes validated [`Batch`]es and produces stats.

pub mod adam;
pub mod gae;
pub mod guard;
pub mod loss;
mod pair;
pub mod pool;
pub mod profile;
pub mod reward_norm;
pub mod shard;
pub mod subnormal;

use adam::Adam;
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::VarBuilder;
use gae::{GaeInput, gae, next_values};
pub use guard::{Refusal, UpdateError};
use loss::LossCoefs;
use pool::{Crew, ShardFault, with_workers};
use pushback_common::config::PpoConfig;
use pushback_common::policy::{ActorCritic, ObsNormalizer, PolicyParams, PolicySnapshot, PolicySpec};
use pushback_common::tensors::{TensorBag, TensorError};
use pushback_common::trajectory::Batch;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use reward_norm::RewardNormalizer;
use shard::{UpdateData, host_grads, plan, useful_threads};
use std::borrow::Cow;

pub type CandleResult<T> = candle_core::Result<T>;

/// A batch ready for optimisation: flat `[N, …]` arrays, rows in (batch, t, env) order.
#[derive(Clone)]
pub struct TrainingSet {
    /// Raw observations [N, obs_dim].
    pub observations: Vec<f32>,
    pub actions: Vec<f32>,
    /// The proximal policy's log-probs and values (see [`Ppo::prepare_lagged`]).
    pub old_log_probs: Vec<f32>,
    pub old_values: Vec<f32>,
    pub advantages: Vec<f32>,
    pub returns: Vec<f32>,
    /// Each row's surrogate weight (empty when no batch is lagged: all 1).
    pub weights: Vec<f32>,
    /// Of the rows of lagged batches, the share whose weight reached the cap (0: none lagged).
    pub stale_capped: f64,
}

impl TrainingSet {
    pub fn len(&self) -> usize {
        self.old_values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.old_values.is_empty()
    }
}

/// Diagnostics of one update, averaged over the minibatches it ran (CleanRL's names).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clip_fraction: f64,
    pub explained_variance: f64,
    /// Global gradient norm before clipping, mean over the update's minibatches.
    pub grad_norm: f64,
    /// [`TrainingSet::stale_capped`] of the update's rows.
    pub stale_capped: f64,
    /// Epochs actually run (fewer than configured when `target_kl` stopped early).
    pub epochs: u32,
    pub minibatches: u32,
}

pub struct Ppo {
    pub cfg: PpoConfig,
    pub spec: PolicySpec,
    vars: Vec<(String, Var)>,
    net: ActorCritic,
    adam: Adam,
    pub obs_norm: ObsNormalizer,
    /// `norm_reward`: the running return statistics rewards are scaled by.
    pub reward_norm: Option<RewardNormalizer>,
    dev: Device,
    /// Threads an update's minibatches are sharded over (`learner.threads`).
    threads: usize,
    /// The worker threads beside the calling one, started by the first update that needs them.
    crew: Option<Crew>,
    /// Test hook: a shard that fails.
    fault: Option<ShardFault>,
    /// Rows per minibatch (`None`: the update's rows ÷ `num_minibatches`).
    minibatch_rows: Option<usize>,
}

impl Ppo {
    /// A fresh policy with seeded orthogonal initialisation.
    pub fn new(spec: PolicySpec, cfg: PpoConfig, seed: u64) -> CandleResult<Self> {
        let params = PolicyParams::init(spec, cfg.log_std_init as f32, seed);
        let obs_norm = ObsNormalizer::new(spec.obs_dim, cfg.obs_clip);
        Self::from_params(&params, obs_norm, cfg)
    }

    fn from_params(params: &PolicyParams, obs_norm: ObsNormalizer, cfg: PpoConfig) -> CandleResult<Self> {
        let dev = Device::Cpu;
        let mut vars = Vec::new();
        let mut map = std::collections::HashMap::new();
        for (name, shape) in PolicyParams::shapes(params.spec) {
            let var = Var::from_tensor(&Tensor::from_slice(params.get(&name), shape.as_slice(), &dev)?)?;
            map.insert(name.clone(), var.as_tensor().clone());
            vars.push((name, var));
        }
        let net = ActorCritic::new(params.spec, VarBuilder::from_tensors(map, DType::F32, &dev))?;
        let adam = Adam::new(&vars, cfg.adam_eps)?;
        let reward_norm = cfg.norm_reward.then(|| RewardNormalizer::new(cfg.gamma, cfg.reward_clip));
        Ok(Ppo {
            cfg,
            spec: params.spec,
            vars,
            net,
            adam,
            obs_norm,
            reward_norm,
            dev,
            threads: 1,
            crew: None,
            fault: None,
            minibatch_rows: None,
        })
    }

    /// Current weights and normalisation, as broadcast to actors.
    pub fn snapshot(&self) -> CandleResult<PolicySnapshot> {
        let mut tensors = TensorBag::default();
        for (name, var) in &self.vars {
            tensors.insert_f32(
                name.clone(),
                var.as_tensor().dims().to_vec(),
                var.as_tensor().flatten_all()?.to_vec1()?,
            );
        }
        Ok(PolicySnapshot { params: PolicyParams { spec: self.spec, tensors }, obs_norm: self.obs_norm.clone() })
    }

    /// Everything a resume needs: weights, Adam moments and step, normalisation statistics.
    pub fn state(&self) -> CandleResult<TensorBag> {
        let snap = self.snapshot()?;
        let mut bag = snap.params.tensors;
        snap.obs_norm.write_to(&mut bag);
        self.adam.write_to(&self.vars, &mut bag)?;
        if let Some(n) = &self.reward_norm {
            n.write_to(&mut bag);
        }
        Ok(bag)
    }

    /// Rebuilds from [`Ppo::state`]; the config comes from the run.
    pub fn from_state(bag: &TensorBag, cfg: PpoConfig) -> Result<Self, TensorError> {
        let params = PolicyParams::from_bag(bag)?; // refuses a non-finite value anywhere in `bag`
        let obs_norm = ObsNormalizer::read_from(bag, params.spec.obs_dim)?;
        let mut ppo = Self::from_params(&params, obs_norm, cfg).map_err(|e| TensorError::Format(e.to_string()))?;
        ppo.adam.read_from(&ppo.vars, bag)?;
        if let Some(n) = ppo.reward_norm.as_mut() {
            n.read_from(bag)?;
        }
        Ok(ppo)
    }

    /// A fresh trainer (new Adam, fresh reward statistics) starting from another run's policy
    /// weights and observation statistics: the warm start of transfer learning.
    pub fn warm_start(params: &PolicyParams, obs_norm: ObsNormalizer, cfg: PpoConfig) -> CandleResult<Self> {
        Self::from_params(params, obs_norm, cfg)
    }

    /// Shards every minibatch over `threads` threads (at least 1); results depend on the
    /// count only through the order gradients are summed in.
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads.max(1);
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Fixes the minibatch size (the learner's `batch_steps / num_minibatches`), so an update
    /// with more rows runs more minibatches of the same size; `None`: the update's rows are
    /// cut into `num_minibatches`.
    pub fn set_minibatch_rows(&mut self, rows: Option<usize>) {
        self.minibatch_rows = rows.map(|r| r.max(1));
    }

    /// Makes one shard of every minibatch fail (tests of the failure path).
    #[doc(hidden)]
    pub fn inject_shard_fault(&mut self, fault: Option<ShardFault>) {
        self.fault = fault;
    }

    pub fn adam_steps(&self) -> u64 {
        self.adam.t
    }

    /// Raw observations [B × obs_dim] normalised with this policy's statistics, as a tensor.
    fn normalized(&self, raw: &[f32]) -> CandleResult<Tensor> {
        let mut out = vec![0.0f32; raw.len()];
        self.obs_norm.normalize(raw, &mut out);
        Tensor::from_vec(out, (raw.len() / self.spec.obs_dim, self.spec.obs_dim), &self.dev)
    }

    /// Action means [B, act_dim] of raw observations under the current network and
    /// normalisation (what distillation fits).
    pub fn means(&self, raw: &[f32]) -> CandleResult<Tensor> {
        self.net.mean(&self.normalized(raw)?)
    }

    /// Values of raw observations under the current network and normalisation.
    pub fn values(&self, raw: &[f32]) -> CandleResult<Vec<f32>> {
        if raw.is_empty() {
            return Ok(Vec::new());
        }
        self.net.value(&self.normalized(raw)?)?.to_vec1()
    }

    /// GAE over each batch (on normalised rewards with `norm_reward`), bootstrapping from the
    /// final and truncated observations with the current value network; then one flat rollout.
    /// Every batch is taken as one of the current version (see [`Ppo::prepare_lagged`]).
    pub fn prepare(&mut self, batches: &[Batch]) -> CandleResult<TrainingSet> {
        self.prepare_lagged(batches, &[])
    }

    /// [`Ppo::prepare`] where `lagged[k]` says batch k comes from an older policy version. With
    /// `stale_weight_cap` > 0 such a batch is decoupled (Hilton et al. 2021): its proximal
    /// log-probs and values are the current network's (GAE and the value clip use these
    /// values), and its rows are weighted by π_current / π_behaviour up to the cap. Rows of a
    /// current batch keep the behaviour figures and weight 1, so sync mode is PPO as it was.
    pub fn prepare_lagged(&mut self, batches: &[Batch], lagged: &[bool]) -> CandleResult<TrainingSet> {
        let mut r = TrainingSet {
            observations: Vec::new(),
            actions: Vec::new(),
            old_log_probs: Vec::new(),
            old_values: Vec::new(),
            advantages: Vec::new(),
            returns: Vec::new(),
            weights: Vec::new(),
            stale_capped: 0.0,
        };
        let cap = self.cfg.stale_weight_cap as f32;
        let (mut stale_rows, mut capped) = (0usize, 0usize);
        let decoupled = |k: usize| cap > 0.0 && lagged.get(k).copied().unwrap_or(false);
        let any = (0..batches.len()).any(decoupled);
        for (k, b) in batches.iter().enumerate() {
            let e = b.num_envs;
            let (log_probs, values): (Cow<[f32]>, Cow<[f32]>) = if decoupled(k) {
                let (lp, v) = self.proximal(b)?;
                let start = r.weights.len();
                r.weights.extend(lp.iter().zip(&b.log_probs).map(|(p, q)| (p - q).exp().min(cap)));
                stale_rows += lp.len();
                capped += r.weights[start..].iter().filter(|&&w| w >= cap).count();
                (lp.into(), v.into())
            } else {
                if any {
                    r.weights.extend(std::iter::repeat_n(1.0, b.log_probs.len()));
                }
                (Cow::Borrowed(&b.log_probs), Cow::Borrowed(&b.values))
            };
            let final_v = self.values(&b.final_observations)?;
            let trunc_v = self.values(&b.truncated_observations)?;
            let next = next_values(&values, &b.truncated, e, &final_v, &trunc_v);
            let scaled = self.reward_norm.as_mut().map(|n| n.scale(b));
            let adv = gae(
                &GaeInput {
                    rewards: scaled.as_deref().unwrap_or(&b.rewards),
                    values: &values,
                    next_values: &next,
                    terminated: &b.terminated,
                    truncated: &b.truncated,
                    num_envs: e,
                },
                self.cfg.gamma,
                self.cfg.gae_lambda,
            );
            r.returns.extend(adv.iter().zip(values.iter()).map(|(a, v)| a + v));
            r.advantages.extend(adv);
            r.observations.extend_from_slice(&b.observations);
            r.actions.extend_from_slice(&b.actions);
            r.old_log_probs.extend_from_slice(&log_probs);
            r.old_values.extend_from_slice(&values);
        }
        r.stale_capped = if stale_rows == 0 { 0.0 } else { capped as f64 / stale_rows as f64 };
        Ok(r)
    }

    /// The current network's log-probs of `b`'s actions and values of its observations (under
    /// the current normalisation): the proximal policy of a lagged batch.
    fn proximal(&self, b: &Batch) -> CandleResult<(Vec<f32>, Vec<f32>)> {
        if b.log_probs.is_empty() {
            return Ok((Vec::new(), Vec::new()));
        }
        let obs = self.normalized(&b.observations)?;
        let act = Tensor::from_slice(&b.actions, (b.log_probs.len(), self.spec.act_dim), &self.dev)?;
        let lp = self.net.log_prob(&self.net.mean(&obs)?, &act)?.to_vec1()?;
        Ok((lp, self.net.value(&obs)?.to_vec1()?))
    }

    fn coefs(&self) -> LossCoefs {
        LossCoefs {
            clip_coef: self.cfg.clip_coef,
            clip_vloss: self.cfg.clip_vloss,
            vf_coef: self.cfg.vf_coef,
            ent_coef: self.cfg.ent_coef,
        }
    }

    /// Folds the raw observations of a rollout into the normalisation statistics. Called after
    /// the update, so the update itself sees exactly the statistics the actors used.
    pub fn update_obs_norm(&mut self, raw: &[f32]) {
        self.obs_norm.update(raw);
    }

    /// `update_epochs` passes of shuffled minibatches over the rollout at step size `lr`.
    /// `seed` fixes the shuffles. All or nothing: a refused update ([`guard`]) or a failed one
    /// leaves the weights and Adam's state as they were.
    pub fn update(&mut self, r: &TrainingSet, lr: f64, seed: u64) -> Result<UpdateStats, UpdateError> {
        let (weights, adam) = (self.host_weights()?, self.adam.clone());
        let outcome = self.update_unguarded(r, lr, seed).and_then(|stats| match self.unusable_state()? {
            Some(refusal) => Err(UpdateError::Refused(refusal)),
            None => Ok(stats),
        });
        if outcome.is_err() {
            self.adam = adam;
            for ((_, var), w) in self.vars.iter().zip(weights) {
                var.set(&Tensor::from_vec(w, var.as_tensor().shape(), &self.dev)?)?;
            }
        }
        outcome
    }

    fn update_unguarded(&mut self, r: &TrainingSet, lr: f64, seed: u64) -> Result<UpdateStats, UpdateError> {
        let n = r.len();
        let mut stats = UpdateStats {
            explained_variance: explained_variance(&r.old_values, &r.returns),
            stale_capped: r.stale_capped,
            ..Default::default()
        };
        if n == 0 {
            return Ok(stats);
        }
        let mut obs = vec![0.0f32; r.observations.len()];
        self.obs_norm.normalize(&r.observations, &mut obs);
        let data = update_data(&self.net, &self.vars, &self.dev, self.spec, self.coefs(), &obs, r);
        let mb_size = self.minibatch_rows.unwrap_or(n / self.cfg.num_minibatches as usize).max(1);
        // No more threads than a minibatch's plan uses (a worker that never gets a job would
        // only hold a thread); the crew grows when a later update can use more.
        let (cfg, threads) = (&self.cfg, useful_threads(mb_size, self.threads));
        if threads >= 2 && self.crew.as_ref().is_none_or(|c| c.workers() < threads - 1) {
            self.crew = Some(Crew::new(threads - 1)?);
        }
        let adam = &mut self.adam;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut sums = UpdateStats::default();
        let refused = with_workers(&data, threads, self.crew.as_ref(), self.fault, |pool| {
            'epochs: for _ in 0..cfg.update_epochs {
                order.shuffle(&mut rng);
                stats.epochs += 1;
                let mut epoch_kl = 0.0;
                let mut epoch_mbs = 0u32;
                for chunk in order.chunks(mb_size) {
                    if chunk.len() < mb_size && epoch_mbs > 0 {
                        break; // drop a ragged tail, as Baselines does with exact divisions
                    }
                    let adv_norm = (cfg.norm_adv && chunk.len() > 1).then(|| mean_std(&r.advantages, chunk));
                    let d = pool.gradients(plan(chunk, threads, adv_norm))?;
                    if let Some(refusal) = guard::check_terms(d.policy_loss, d.value_loss, d.approx_kl) {
                        return Ok(Some(refusal));
                    }
                    // Global-norm clipping (candle has none). A non-finite norm takes no step
                    // (`NaN.min(1.0)` is 1.0: clipping alone would apply a NaN gradient unscaled).
                    let norm = d.norm;
                    if !norm.is_finite() {
                        return Ok(Some(Refusal::NonFinite("gradient norm")));
                    }
                    sums.policy_loss += d.policy_loss;
                    sums.value_loss += d.value_loss;
                    sums.entropy += d.entropy;
                    sums.approx_kl += d.approx_kl;
                    sums.clip_fraction += d.clip_fraction;
                    sums.grad_norm += norm;
                    epoch_kl += d.approx_kl;
                    let k = adam.begin_step(lr, (cfg.max_grad_norm / (norm + 1e-6)).min(1.0) as f32);
                    pool.step(adam, k)?;
                    stats.minibatches += 1;
                    epoch_mbs += 1;
                }
                if let Some(target) = cfg.target_kl
                    && epoch_kl / f64::from(epoch_mbs.max(1)) > target
                {
                    break 'epochs;
                }
            }
            pool.finish(adam)?;
            Ok(None)
        })?;
        if let Some(refusal) = refused {
            return Err(UpdateError::Refused(refusal));
        }
        let k = f64::from(stats.minibatches.max(1));
        stats.policy_loss = sums.policy_loss / k;
        stats.value_loss = sums.value_loss / k;
        stats.entropy = sums.entropy / k;
        stats.approx_kl = sums.approx_kl / k;
        stats.clip_fraction = sums.clip_fraction / k;
        stats.grad_norm = sums.grad_norm / k;
        Ok(stats)
    }
}

/// What an update's threads read: `r`'s rows with `obs` its normalised observations (a free
/// function, so that the update can hold the optimiser mutably beside it).
fn update_data<'a>(
    net: &'a ActorCritic,
    vars: &'a [(String, Var)],
    dev: &'a Device,
    spec: PolicySpec,
    coefs: LossCoefs,
    obs: &'a [f32],
    r: &'a TrainingSet,
) -> UpdateData<'a> {
    UpdateData {
        net,
        vars,
        obs,
        obs_dim: spec.obs_dim,
        act: &r.actions,
        act_dim: spec.act_dim,
        old_lp: &r.old_log_probs,
        old_v: &r.old_values,
        weights: &r.weights,
        adv: &r.advantages,
        ret: &r.returns,
        coefs,
        dev,
    }
}

/// The mean and (population) deviation of `values` at `rows`, accumulated in f64.
fn mean_std(values: &[f32], rows: &[u32]) -> (f32, f32) {
    let n = rows.len() as f64;
    let mean = rows.iter().map(|&i| f64::from(values[i as usize])).sum::<f64>() / n;
    let var = rows.iter().map(|&i| (f64::from(values[i as usize]) - mean).powi(2)).sum::<f64>() / n;
    (mean as f32, var.sqrt() as f32)
}

impl Ppo {
    /// One Adam step down `loss`'s gradient, clipped to the global norm `max_grad_norm` (candle
    /// has no clipping). Returns the norm before clipping.
    pub fn descend(&mut self, loss: &Tensor, lr: f64) -> CandleResult<f64> {
        let grads = host_grads(loss, &self.vars)?;
        self.adam
            .clip_and_step(&self.vars, &grads, self.cfg.max_grad_norm, lr)?
            .ok_or_else(|| candle_core::Error::Msg("non-finite gradient norm: no step taken".into()))
    }
}

/// 1 − Var(returns − values) / Var(returns); NaN-free (0 when returns are constant).
pub fn explained_variance(values: &[f32], returns: &[f32]) -> f64 {
    let n = returns.len() as f64;
    if n < 2.0 {
        return 0.0;
    }
    let var = |x: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = x.collect();
        let m = v.iter().sum::<f64>() / n;
        v.iter().map(|a| (a - m).powi(2)).sum::<f64>() / n
    };
    let vr = var(&mut returns.iter().map(|&r| f64::from(r)));
    if vr < 1e-12 {
        return 0.0;
    }
    let vd = var(&mut returns.iter().zip(values).map(|(&r, &v)| f64::from(r - v)));
    1.0 - vd / vr
}

#[cfg(test)]
mod tests;
