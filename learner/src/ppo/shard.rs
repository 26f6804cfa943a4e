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
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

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
    /// One half of the loss (`None`: all of it).
    pub half: Option<Half>,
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
    /// A variable one side has no gradient for (the other head's) takes the other side's.
    pub fn accumulate(&mut self, o: ShardOut) {
        if self.grads.is_empty() {
            self.grads = o.grads;
        } else {
            for (a, b) in self.grads.iter_mut().zip(o.grads) {
                if a.is_empty() {
                    *a = b;
                } else if !b.is_empty() {
                    a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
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
    let new_lp = || d.net.log_prob(&d.net.mean(&obs)?, &act);
    let parts = match job.half {
        None => ppo_loss(&new_lp()?, &d.net.value(&obs)?, &d.net.entropy()?, targets, d.coefs, job.share)?,
        Some(Half::Policy) => policy_loss(&new_lp()?, &d.net.entropy()?, targets, d.coefs, job.share)?,
        Some(Half::Value) => value_loss(&d.net.value(&obs)?, targets, d.coefs, job.share)?,
    };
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

/// A test hook: make shard `k` fail (an error) or panic, to prove a broken worker fails the
/// update instead of leaving a partial gradient.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ShardFault {
    Error(usize),
    Panic(usize),
}

/// A one-value mailbox between two threads that spins before it sleeps. A minibatch's jobs
/// last a few hundred microseconds and the gaps between them tens; a thread parked on a futex
/// on this VM takes longer than that to wake (measured: two threads over channels trained
/// slower than one), so the waiting side polls for up to [`SPIN`] first.
struct Mailbox<T> {
    full: AtomicBool,
    value: Mutex<Option<T>>,
    wake: Condvar,
}

/// How long a waiting thread polls before it sleeps: longer than the gaps inside an update,
/// short enough that an idle worker does not hold a core.
const SPIN: Duration = Duration::from_millis(2);

impl<T> Mailbox<T> {
    fn new() -> Self {
        Mailbox { full: AtomicBool::new(false), value: Mutex::new(None), wake: Condvar::new() }
    }

    fn put(&self, v: T) {
        let mut slot = self.value.lock().unwrap_or_else(|p| p.into_inner());
        *slot = Some(v);
        self.full.store(true, Ordering::Release);
        drop(slot);
        self.wake.notify_one();
    }

    fn take(&self) -> T {
        let start = Instant::now();
        while !self.full.load(Ordering::Acquire) && start.elapsed() < SPIN {
            std::hint::spin_loop();
        }
        let mut slot = self.value.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            if let Some(v) = slot.take() {
                self.full.store(false, Ordering::Release);
                return v;
            }
            slot = self.wake.wait(slot).unwrap_or_else(|p| p.into_inner());
        }
    }
}

/// A worker's two mailboxes: jobs in (`None`: stop), results out.
struct Worker {
    jobs: Mailbox<Option<ShardJob>>,
    outs: Mailbox<Result<ShardOut>>,
}

/// Tells every worker to stop (a job not yet taken is dropped).
struct StopOnDrop<'a>(&'a [Worker]);

impl Drop for StopOnDrop<'_> {
    fn drop(&mut self) {
        for w in self.0 {
            w.jobs.put(None);
        }
    }
}

/// Runs `body` with `threads − 1` worker threads beside the calling one. `body` gets a
/// function that computes a minibatch's jobs (the caller's thread takes job 0, worker k job
/// k) and returns their results in job order, or the first failure.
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
    let workers: Vec<Worker> = (1..threads).map(|_| Worker { jobs: Mailbox::new(), outs: Mailbox::new() }).collect();
    std::thread::scope(|scope| {
        // Stops the workers however this closure ends (a failed spawn, a panic in `body`),
        // or the scope would wait for them forever.
        let _stop = StopOnDrop(&workers);
        for (i, w) in workers.iter().enumerate() {
            let k = i + 1;
            let compute = &compute;
            std::thread::Builder::new()
                .name(format!("ppo-shard-{k}"))
                .spawn_scoped(scope, move || {
                    super::subnormal::flush_subnormals_on_this_thread();
                    while let Some(job) = w.jobs.take() {
                        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| compute(k, &job)))
                            .unwrap_or_else(|p| {
                                let why = p
                                    .downcast_ref::<&str>()
                                    .map(|s| s.to_string())
                                    .or_else(|| p.downcast_ref::<String>().cloned())
                                    .unwrap_or_else(|| "a panic".into());
                                Err(candle_core::Error::Msg(format!("PPO shard thread {k} panicked: {why}")))
                            });
                        w.outs.put(r);
                    }
                })
                .map_err(|e| candle_core::Error::Msg(format!("starting PPO shard thread {k}: {e}")))?;
        }
        let mut run = |mut jobs: Vec<ShardJob>| -> Result<Vec<ShardOut>> {
            if jobs.is_empty() || jobs.len() > threads {
                candle_core::bail!("{} shards for {threads} PPO threads", jobs.len());
            }
            let first = jobs.remove(0);
            let sent = jobs.len();
            for (w, job) in workers.iter().zip(jobs) {
                w.jobs.put(Some(job));
            }
            let mut outs = vec![compute(0, &first)];
            outs.extend(workers.iter().take(sent).map(|w| w.outs.take()));
            outs.into_iter().collect()
        };
        body(&mut run)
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
