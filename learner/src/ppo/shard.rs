//! The data-parallel part of a PPO update: a minibatch is cut into fixed shards, each shard's
//! loss and gradients are computed by its own thread with its own candle graph against the same
//! weights, and the results are summed in shard order, so an update is deterministic for a given
//! thread count. Coarse on purpose: candle's own per-op parallelism is slower at these sizes
//! (docs/scaling.md).
//!
//! A shard's loss is its share of the minibatch's: every mean over the minibatch becomes the
//! shard's mean times `rows_in_shard / rows_in_minibatch`, so the shards' gradients sum to the
//! minibatch's. Advantages are normalised with the whole minibatch's mean and deviation.

use super::loss::{LossCoefs, Targets, ppo_loss};
use candle_core::{Device, Result, Tensor, Var};
use pushback_common::policy::ActorCritic;
use std::sync::{Arc, mpsc};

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
}

/// A shard's gradients (one host vector per variable, empty where it has none) and its share
/// of the minibatch's diagnostics.
#[derive(Clone, Debug, Default)]
pub struct ShardOut {
    pub grads: Vec<Vec<f32>>,
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clip_fraction: f64,
}

impl ShardOut {
    /// Adds `o` into `self` (gradients element by element; the caller keeps the shard order).
    pub fn accumulate(&mut self, o: ShardOut) {
        if self.grads.is_empty() {
            self.grads = o.grads;
        } else {
            for (a, b) in self.grads.iter_mut().zip(&o.grads) {
                for (x, y) in a.iter_mut().zip(b) {
                    *x += y;
                }
            }
        }
        self.policy_loss += o.policy_loss;
        self.value_loss += o.value_loss;
        self.entropy += o.entropy;
        self.approx_kl += o.approx_kl;
        self.clip_fraction += o.clip_fraction;
    }
}

/// `width` values per row of `src`, for each of `rows`.
fn gather(src: &[f32], width: usize, rows: &[u32]) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows.len() * width);
    for &r in rows {
        out.extend(src[r as usize * width..][..width].iter().copied());
    }
    out
}

/// Loss and gradients of one shard.
pub fn run_shard(d: &UpdateData, job: &ShardJob) -> Result<ShardOut> {
    let n = job.rows.len();
    let obs = Tensor::from_vec(gather(d.obs, d.obs_dim, &job.rows), (n, d.obs_dim), d.dev)?;
    let act = Tensor::from_vec(gather(d.act, d.act_dim, &job.rows), (n, d.act_dim), d.dev)?;
    let mut advantages = gather(d.adv, 1, &job.rows);
    if let Some((mean, std)) = job.adv_norm {
        let (mul, add) = ((1.0 / f64::from(std + 1e-8)) as f32, (-f64::from(mean) / f64::from(std + 1e-8)) as f32);
        advantages.iter_mut().for_each(|a| *a = *a * mul + add);
    }
    let targets = Arc::new(Targets {
        old_log_prob: gather(d.old_lp, 1, &job.rows),
        advantages,
        old_value: gather(d.old_v, 1, &job.rows),
        returns: gather(d.ret, 1, &job.rows),
    });
    let mean = d.net.mean(&obs)?;
    let new_lp = d.net.log_prob(&mean, &act)?;
    let new_v = d.net.value(&obs)?;
    let parts = ppo_loss(&new_lp, &new_v, &d.net.entropy()?, targets, d.coefs, job.share)?;
    Ok(ShardOut {
        grads: host_grads(&parts.total, d.vars)?,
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

/// Cuts a minibatch's rows into at most `threads` contiguous shards of at least
/// [`MIN_SHARD_ROWS`] rows (one shard for a smaller minibatch) and of nearly equal size (the
/// first ones one row longer): the same cut for the same sizes.
pub fn cut(rows: &[u32], threads: usize) -> Vec<&[u32]> {
    let shards = threads.min(rows.len() / MIN_SHARD_ROWS).max(1);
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

/// A test hook: make shard `k` fail (an error) or panic, to prove a broken worker fails the
/// update instead of leaving a partial gradient.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ShardFault {
    Error(usize),
    Panic(usize),
}

/// Runs `body` with `threads − 1` worker threads beside the calling one. `body` gets a
/// function that computes a minibatch's shards (the caller's thread takes shard 0, worker k
/// shard k) and returns their results in shard order, or the first failure.
pub fn with_workers<R>(
    d: &UpdateData,
    threads: usize,
    fault: Option<ShardFault>,
    body: impl FnOnce(&mut dyn FnMut(Vec<ShardJob>) -> Result<Vec<ShardOut>>) -> Result<R>,
) -> Result<R> {
    let compute = |k: usize, job: &ShardJob| -> Result<ShardOut> {
        match fault {
            Some(ShardFault::Error(f)) if f == k => candle_core::bail!("shard {k}: injected failure"),
            Some(ShardFault::Panic(f)) if f == k => panic!("shard {k}: injected panic"),
            _ => run_shard(d, job),
        }
    };
    if threads <= 1 {
        let mut run = |jobs: Vec<ShardJob>| jobs.iter().enumerate().map(|(k, j)| compute(k, j)).collect();
        return body(&mut run);
    }
    std::thread::scope(|scope| {
        let mut senders = Vec::new();
        let mut receivers = Vec::new();
        for k in 1..threads {
            let (job_tx, job_rx) = mpsc::channel::<ShardJob>();
            let (out_tx, out_rx) = mpsc::channel::<Result<ShardOut>>();
            let compute = &compute;
            std::thread::Builder::new()
                .name(format!("ppo-shard-{k}"))
                .spawn_scoped(scope, move || {
                    super::subnormal::flush_subnormals_on_this_thread();
                    for job in job_rx {
                        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| compute(k, &job)))
                            .unwrap_or_else(|p| {
                                let why = p
                                    .downcast_ref::<&str>()
                                    .map(|s| s.to_string())
                                    .or_else(|| p.downcast_ref::<String>().cloned())
                                    .unwrap_or_else(|| "a panic".into());
                                Err(candle_core::Error::Msg(format!("PPO shard thread {k} panicked: {why}")))
                            });
                        if out_tx.send(r).is_err() {
                            break;
                        }
                    }
                })
                .map_err(|e| candle_core::Error::Msg(format!("starting PPO shard thread {k}: {e}")))?;
            senders.push(job_tx);
            receivers.push(out_rx);
        }
        let mut run = |mut jobs: Vec<ShardJob>| -> Result<Vec<ShardOut>> {
            if jobs.is_empty() || jobs.len() > threads {
                candle_core::bail!("{} shards for {threads} PPO threads", jobs.len());
            }
            let first = jobs.remove(0);
            let sent = jobs.len();
            for (tx, job) in senders.iter().zip(jobs) {
                tx.send(job).map_err(|_| candle_core::Error::Msg("a PPO shard thread has stopped".into()))?;
            }
            let mut outs = vec![compute(0, &first)];
            for (k, rx) in receivers.iter().take(sent).enumerate() {
                outs.push(rx.recv().unwrap_or_else(|_| {
                    Err(candle_core::Error::Msg(format!("PPO shard thread {} stopped without a result", k + 1)))
                }));
            }
            outs.into_iter().collect()
        };
        let r = body(&mut run);
        drop(senders);
        r
    })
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
}
