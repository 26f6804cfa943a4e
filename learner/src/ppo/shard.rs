//! The parallel part of a PPO update. A minibatch's work is cut into fixed jobs, each computed
//! by its own thread with its own candle graph against the same weights, and the results are
//! summed in job order, so an update is deterministic for a given thread count. Coarse on
//! purpose: candle's own per-op parallelism is slower at these sizes (docs/scaling.md).
//!
//! Two cuts, both exact:
//! - by head: the actor's half of the loss (surrogate, entropy) and the critic's (value loss)
//!   share no parameter, so two threads compute them apart over the whole minibatch, with
//!   full-size matrix products. This is what makes a second thread pay at the presets'
//!   256-row minibatches, which are too small to split by rows.
//! - by rows: a shard's loss is its share of the minibatch's (every mean becomes the shard's
//!   mean times `rows_in_shard / rows_in_minibatch`), so the shards' gradients sum to the
//!   minibatch's. Advantages are normalised with the whole minibatch's mean and deviation.

use super::loss::{Half, LossCoefs, Targets, policy_loss, ppo_loss, value_loss};
use candle_core::{Device, Result, Tensor, Var};
use pushback_common::policy::ActorCritic;
use std::sync::Arc;

/// What every shard of an update reads: the network, its variables and the update's rows as
/// host arrays in the training set's order (observations already normalised); shards gather
/// theirs.
pub struct UpdateData<'a> {
    pub net: &'a ActorCritic,
    pub vars: &'a [(String, Var)],
    pub obs: &'a [f32],
    pub obs_dim: usize,
    pub act: &'a [f32],
    pub act_dim: usize,
    pub old_lp: &'a [f32],
    pub old_v: &'a [f32],
    /// Surrogate weights per row (empty: all 1).
    pub weights: &'a [f32],
    pub adv: &'a [f32],
    pub ret: &'a [f32],
    pub coefs: LossCoefs,
    pub dev: &'a Device,
}

/// One shard of one minibatch.
#[derive(Clone, Debug)]
pub struct ShardJob {
    /// Rows of the training set.
    pub rows: Vec<u32>,
    /// This shard's rows ÷ the minibatch's.
    pub share: f64,
    /// The minibatch's advantage mean and deviation (`None`: no normalisation).
    pub adv_norm: Option<(f32, f32)>,
    /// One half of the loss (`None`: all of it).
    pub half: Option<Half>,
}

/// A shard's gradients (one host vector per variable, empty where it has none), their squared
/// norms per variable (computed on the shard's thread) and its share of the minibatch's
/// diagnostics.
#[derive(Clone, Debug, Default)]
pub struct ShardOut {
    pub grads: Vec<Vec<f32>>,
    pub sq: Vec<f64>,
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clip_fraction: f64,
}

/// A minibatch's gradients and diagnostics: its shards' summed in job order.
#[derive(Debug, Default)]
pub struct Minibatch {
    pub out: ShardOut,
    /// For each variable, the one job that produced its whole gradient (`None`: several
    /// summed, or none): the thread that may step it.
    pub owner: Vec<Option<usize>>,
}

impl Minibatch {
    /// Sums `outs` (in job order). A variable only one job has a gradient for (its head's)
    /// takes that job's gradient and squared norm as they are; one several jobs share (row
    /// shards) gets the sum, and its squared norm is computed again from it.
    pub fn combine(outs: Vec<ShardOut>) -> Minibatch {
        let mut mb = Minibatch::default();
        for (k, o) in outs.into_iter().enumerate() {
            let acc = &mut mb.out;
            if acc.grads.is_empty() {
                mb.owner = o.grads.iter().map(|g| (!g.is_empty()).then_some(k)).collect();
                acc.grads = o.grads;
                acc.sq = o.sq;
            } else {
                for (i, (g, sq)) in o.grads.into_iter().zip(o.sq).enumerate() {
                    if g.is_empty() {
                        continue;
                    }
                    if acc.grads[i].is_empty() {
                        (acc.grads[i], acc.sq[i], mb.owner[i]) = (g, sq, Some(k));
                    } else {
                        acc.grads[i].iter_mut().zip(&g).for_each(|(x, y)| *x += y);
                        mb.owner[i] = None;
                    }
                }
            }
            acc.policy_loss += o.policy_loss;
            acc.value_loss += o.value_loss;
            acc.entropy += o.entropy;
            acc.approx_kl += o.approx_kl;
            acc.clip_fraction += o.clip_fraction;
        }
        for ((g, sq), owner) in mb.out.grads.iter().zip(&mut mb.out.sq).zip(&mb.owner) {
            if owner.is_none() {
                *sq = sum_sq(g);
            }
        }
        mb
    }

    /// The global gradient norm: the per-variable squared norms summed in variable order, so
    /// it is the same number whichever threads computed them.
    pub fn norm(&self) -> f64 {
        global_norm(self.out.sq.iter().copied())
    }

    pub fn summary(&self) -> Summary {
        Summary::of(&self.out, self.norm())
    }
}

/// What the update loop sees of a minibatch before its step: the diagnostics and the global
/// gradient norm (the gradients stay with the threads that step them).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Summary {
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clip_fraction: f64,
    pub norm: f64,
}

impl Summary {
    pub fn of(o: &ShardOut, norm: f64) -> Summary {
        Summary {
            policy_loss: o.policy_loss,
            value_loss: o.value_loss,
            entropy: o.entropy,
            approx_kl: o.approx_kl,
            clip_fraction: o.clip_fraction,
            norm,
        }
    }
}

/// The global norm from per-variable squared norms, added in variable order (the one rule an
/// update and a distillation step share).
pub fn global_norm(sq: impl IntoIterator<Item = f64>) -> f64 {
    sq.into_iter().sum::<f64>().sqrt()
}

/// Σ g² in f64, in eight interleaved partial sums (a fixed order, short dependency chains).
pub fn sum_sq(g: &[f32]) -> f64 {
    let mut acc = [0.0f64; 8];
    let chunks = g.chunks_exact(8);
    let tail = chunks.remainder();
    for c in chunks {
        for (a, &x) in acc.iter_mut().zip(c) {
            *a += f64::from(x) * f64::from(x);
        }
    }
    for (a, &x) in acc.iter_mut().zip(tail) {
        *a += f64::from(x) * f64::from(x);
    }
    acc.iter().sum()
}

/// `width` values per row of `src`, for each of `rows`.
fn gather(src: &[f32], width: usize, rows: &[u32]) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows.len() * width);
    for &r in rows {
        out.extend(src[r as usize * width..][..width].iter().copied());
    }
    out
}

/// Loss and gradients of one shard. A half gathers only the rows' fields its loss reads.
pub fn run_shard(d: &UpdateData, job: &ShardJob) -> Result<ShardOut> {
    let n = job.rows.len();
    let (policy, value) = (job.half != Some(Half::Value), job.half != Some(Half::Policy));
    let obs = Tensor::from_vec(gather(d.obs, d.obs_dim, &job.rows), (n, d.obs_dim), d.dev)?;
    let mut targets = Targets::default();
    if policy {
        let mut advantages = gather(d.adv, 1, &job.rows);
        if let Some((mean, std)) = job.adv_norm {
            let (mul, add) = ((1.0 / f64::from(std + 1e-8)) as f32, (-f64::from(mean) / f64::from(std + 1e-8)) as f32);
            advantages.iter_mut().for_each(|a| *a = *a * mul + add);
        }
        targets.advantages = advantages;
        targets.old_log_prob = gather(d.old_lp, 1, &job.rows);
        if !d.weights.is_empty() {
            targets.weights = gather(d.weights, 1, &job.rows);
        }
    }
    if value {
        targets.old_value = gather(d.old_v, 1, &job.rows);
        targets.returns = gather(d.ret, 1, &job.rows);
    }
    let targets = Arc::new(targets);
    let new_lp = || {
        let act = Tensor::from_vec(gather(d.act, d.act_dim, &job.rows), (n, d.act_dim), d.dev)?;
        d.net.log_prob(&d.net.mean(&obs)?, &act)
    };
    let log_std = &d.net.log_std;
    let parts = match job.half {
        None => ppo_loss(&new_lp()?, &d.net.value(&obs)?, log_std, targets, d.coefs, job.share)?,
        Some(Half::Policy) => policy_loss(&new_lp()?, log_std, targets, d.coefs, job.share)?,
        Some(Half::Value) => value_loss(&d.net.value(&obs)?, targets, d.coefs, job.share)?,
    };
    let grads = host_grads(&parts.total, d.vars)?;
    Ok(ShardOut {
        sq: grads.iter().map(|g| sum_sq(g)).collect(),
        grads,
        policy_loss: parts.terms.policy_loss * job.share,
        value_loss: parts.terms.value_loss * job.share,
        entropy: parts.entropy * job.share,
        approx_kl: parts.terms.approx_kl * job.share,
        clip_fraction: parts.terms.clip_fraction * job.share,
    })
}

/// Rows a shard needs before splitting pays: below it, candle's fixed cost per op (dispatch,
/// a fresh buffer per result) outweighs what a second thread saves. Measured on 2 cores at the
/// RAS shape: a 256-row minibatch in one shard trains as fast as or faster than in two 128-row
/// shards (docs/scaling.md).
pub const MIN_SHARD_ROWS: usize = 256;

/// The gradients of `loss` for each of `vars`, as host vectors (empty: no gradient).
pub fn host_grads(loss: &Tensor, vars: &[(String, Var)]) -> Result<Vec<Vec<f32>>> {
    let store = loss.backward()?;
    vars.iter()
        .map(|(_, v)| match store.get(v.as_tensor()) {
            Some(g) => g.flatten_all()?.to_vec1::<f32>(),
            None => Ok(Vec::new()),
        })
        .collect()
}

/// Cuts a minibatch's rows into at most `shards` contiguous shards of at least
/// [`MIN_SHARD_ROWS`] rows (one shard for a smaller minibatch) and of nearly equal size (the
/// first ones one row longer): the same cut for the same sizes.
pub fn cut(rows: &[u32], shards: usize) -> Vec<&[u32]> {
    let shards = shards.min(rows.len() / MIN_SHARD_ROWS).max(1);
    let (base, extra) = (rows.len() / shards, rows.len() % shards);
    let mut out = Vec::with_capacity(shards);
    let mut at = 0;
    for k in 0..shards {
        let len = base + usize::from(k < extra);
        out.push(&rows[at..at + len]);
        at += len;
    }
    out
}

/// A minibatch's jobs for `threads` threads: one thread computes the whole loss; two or more
/// split it by head, and the pairs of threads split the rows (at least [`MIN_SHARD_ROWS`] a
/// shard). The same jobs for the same sizes; never more jobs than threads.
pub fn plan(rows: &[u32], threads: usize, adv_norm: Option<(f32, f32)>) -> Vec<ShardJob> {
    let halves: &[Option<Half>] = if threads >= 2 { &[Some(Half::Policy), Some(Half::Value)] } else { &[None] };
    let mut jobs = Vec::new();
    for shard in cut(rows, (threads / halves.len()).max(1)) {
        for &half in halves {
            jobs.push(ShardJob { rows: shard.to_vec(), share: shard.len() as f64 / rows.len() as f64, adv_norm, half });
        }
    }
    jobs
}

/// The threads a minibatch of `rows` rows can keep busy out of `threads`.
pub fn useful_threads(rows: usize, threads: usize) -> usize {
    if threads >= 2 { 2 * (threads / 2).min(rows / MIN_SHARD_ROWS).max(1) } else { 1 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cuts_are_contiguous_cover_every_row_and_differ_by_at_most_one() {
        let m = MIN_SHARD_ROWS as u32;
        let rows: Vec<u32> = (0..3 * m + 1).collect();
        let c = cut(&rows, 3);
        let m = m as usize;
        assert_eq!(c, vec![&rows[..m + 1], &rows[m + 1..2 * m + 1], &rows[2 * m + 1..]]);
        assert_eq!(cut(&rows, 1), vec![&rows[..]]);
        assert_eq!(cut(&rows, 8).len(), 3, "no shard below MIN_SHARD_ROWS");
        assert_eq!(cut(&rows[..m - 1], 4), vec![&rows[..m - 1]], "a small minibatch stays whole");
    }

    fn out(grads: Vec<Vec<f32>>) -> ShardOut {
        ShardOut { sq: grads.iter().map(|g| sum_sq(g)).collect(), grads, policy_loss: 1.0, ..Default::default() }
    }

    #[test]
    fn a_head_keeps_its_thread_and_shared_gradients_are_summed() {
        // Head split: each variable's gradient comes from one job, which then owns its step.
        let mb = Minibatch::combine(vec![out(vec![vec![3.0], vec![]]), out(vec![vec![], vec![4.0, 0.0]])]);
        assert_eq!((mb.owner.clone(), mb.out.grads.clone()), (vec![Some(0), Some(1)], vec![vec![3.0], vec![4.0, 0.0]]));
        assert_eq!((mb.norm(), mb.out.policy_loss), (5.0, 2.0));
        // Row shards: a variable both jobs have is summed, stepped by the caller, its norm redone.
        let mb = Minibatch::combine(vec![out(vec![vec![1.0, 2.0], vec![]]), out(vec![vec![2.0, 2.0], vec![]])]);
        assert_eq!((mb.owner.clone(), mb.out.grads[0].clone()), (vec![None, None], vec![3.0, 4.0]));
        assert_eq!(mb.norm(), 5.0);
    }

    #[test]
    fn the_squared_norm_is_the_plain_sum_up_to_rounding() {
        let g: Vec<f32> = (0..1003).map(|i| (i as f32 * 0.37).sin()).collect();
        let plain: f64 = g.iter().map(|&x| f64::from(x) * f64::from(x)).sum();
        assert!((sum_sq(&g) - plain).abs() <= 1e-12 * plain, "{} vs {plain}", sum_sq(&g));
        assert_eq!(sum_sq(&[]), 0.0);
    }

    #[test]
    fn plans_split_by_head_first_then_by_rows() {
        let m = MIN_SHARD_ROWS as u32;
        let rows: Vec<u32> = (0..2 * m).collect();
        let shape = |threads| plan(&rows, threads, None).iter().map(|j| (j.rows.len(), j.half)).collect::<Vec<_>>();
        let (n, half) = (2 * MIN_SHARD_ROWS, MIN_SHARD_ROWS);
        assert_eq!(shape(1), vec![(n, None)]);
        assert_eq!(shape(2), vec![(n, Some(Half::Policy)), (n, Some(Half::Value))]);
        assert_eq!(shape(3), shape(2), "an odd thread stays idle");
        assert_eq!(
            shape(4),
            vec![
                (half, Some(Half::Policy)),
                (half, Some(Half::Value)),
                (half, Some(Half::Policy)),
                (half, Some(Half::Value))
            ]
        );
        assert_eq!(shape(8), shape(4), "no shard below MIN_SHARD_ROWS");
        for threads in 1..9 {
            assert_eq!(plan(&rows, threads, None).len(), useful_threads(rows.len(), threads), "{threads} threads");
            let shares: f64 = plan(&rows, threads, None).iter().map(|j| j.share).sum();
            let halves = if threads >= 2 { 2.0 } else { 1.0 };
            assert!((shares - halves).abs() < 1e-12, "each half's shares sum to 1");
        }
    }
}
