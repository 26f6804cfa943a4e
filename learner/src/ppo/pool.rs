//! The threads an update's minibatches run on: the calling thread and `threads − 1` workers,
//! fed jobs through polling mailboxes ([`Pool`]; two threads pipeline theirs, `pair.rs`), plus
//! the test hook that breaks one of them ([`ShardFault`]).

use super::adam::{Adam, Moments, StepCoefs, step_var};
use super::pair::Pair;
use super::shard::{Minibatch, ShardJob, ShardOut, Summary, UpdateData, run_shard};
use candle_core::{Result, Var};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

/// A test hook: make shard `k` fail (an error) or panic, or worker `k`'s Adam step fail, to
/// prove a broken worker fails the update instead of leaving a partial gradient or a partial
/// step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ShardFault {
    Error(usize),
    Panic(usize),
    Step(usize),
}

/// A first-in first-out mailbox between two threads that spins before it sleeps. A
/// minibatch's jobs last a few hundred microseconds and the gaps between them tens; a thread
/// parked on a futex on this VM takes longer than that to wake (measured: two threads over
/// channels trained slower than one), so the waiting side polls for up to [`SPIN`] first.
pub(super) struct Mailbox<T> {
    full: AtomicBool,
    value: Mutex<VecDeque<T>>,
    wake: Condvar,
}

/// How long a waiting thread polls before it sleeps: longer than the gaps inside an update,
/// short enough that an idle worker does not hold a core.
const SPIN: Duration = Duration::from_millis(2);

impl<T> Mailbox<T> {
    pub(super) fn new() -> Self {
        Mailbox { full: AtomicBool::new(false), value: Mutex::new(VecDeque::new()), wake: Condvar::new() }
    }

    pub(super) fn put(&self, v: T) {
        let mut queue = self.value.lock().unwrap_or_else(|p| p.into_inner());
        queue.push_back(v);
        self.full.store(true, Ordering::Release);
        drop(queue);
        self.wake.notify_one();
    }

    pub(super) fn take(&self) -> T {
        let start = Instant::now();
        while !self.full.load(Ordering::Acquire) && start.elapsed() < SPIN {
            std::hint::spin_loop();
        }
        let mut queue = self.value.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            if let Some(v) = queue.pop_front() {
                self.full.store(!queue.is_empty(), Ordering::Release);
                return v;
            }
            queue = self.wake.wait(queue).unwrap_or_else(|p| p.into_inner());
        }
    }
}

/// Work for a worker thread.
enum Job {
    Shard(ShardJob),
    /// One Adam step of the variables at these indices, with their moments.
    Step {
        grads: Vec<(usize, Vec<f32>)>,
        moments: Vec<Moments>,
        k: StepCoefs,
    },
}

/// A worker's answer: a shard's result, or the moments of the variables it stepped.
enum Done {
    Shard(ShardOut),
    Step(Vec<Moments>),
}

/// A worker's two mailboxes: jobs in (`None`: stop), results out.
pub(super) struct Worker<J, D> {
    pub(super) jobs: Mailbox<Option<J>>,
    pub(super) outs: Mailbox<Result<D>>,
}

impl<J, D> Worker<J, D> {
    pub(super) fn new() -> Self {
        Worker { jobs: Mailbox::new(), outs: Mailbox::new() }
    }
}

/// Tells every worker to stop (jobs not yet taken are dropped).
pub(super) struct StopOnDrop<'a, J, D>(pub(super) &'a [Worker<J, D>]);

impl<J, D> Drop for StopOnDrop<'_, J, D> {
    fn drop(&mut self) {
        for w in self.0 {
            w.jobs.put(None);
        }
    }
}

/// What an update runs its minibatches on: the calling thread and `threads − 1` workers.
pub trait Pool {
    /// Computes a minibatch's jobs (the calling thread job 0, worker k job k), keeps their
    /// gradients for [`Pool::step`] and returns their diagnostics and global norm summed in
    /// job order, or the first failure.
    fn gradients(&mut self, jobs: Vec<ShardJob>) -> Result<Summary>;

    /// Takes Adam step `k` on every variable the last minibatch has a gradient for: a
    /// variable whose whole gradient job j ≥ 1 produced is stepped on worker j (its head's
    /// thread, where it is still in cache), the others on the calling thread. A variable's
    /// step reads only its own weights, gradient and moments, so where it runs does not change
    /// a bit. A worker may still be stepping when this returns; [`Pool::finish`] waits.
    fn step(&mut self, adam: &mut Adam, k: StepCoefs) -> Result<()>;

    /// Waits for every step in flight and gives every moment back to `adam`; an update that
    /// keeps its steps calls it last (one that fails restores its weights and moments anyway).
    fn finish(&mut self, _adam: &mut Adam) -> Result<()> {
        Ok(())
    }
}

/// Steps `vars[i]` for each `(i, gradient)` of `grads`, with the matching `moments`.
pub(super) fn step_moments(
    vars: &[(String, Var)],
    grads: &[(usize, Vec<f32>)],
    moments: &mut [Moments],
    k: &StepCoefs,
) -> Result<()> {
    for ((i, g), mo) in grads.iter().zip(moments) {
        step_var(&vars[*i].1, g, &mut mo.m, &mut mo.v, k)?;
    }
    Ok(())
}

/// Steps `grads`' variables on this thread (their moments moved out and back).
pub(super) fn step_here(
    vars: &[(String, Var)],
    adam: &mut Adam,
    grads: &[(usize, Vec<f32>)],
    k: &StepCoefs,
) -> Result<()> {
    let indices: Vec<usize> = grads.iter().map(|(i, _)| *i).collect();
    let mut moments = adam.take(&indices);
    let stepped = step_moments(vars, grads, &mut moments, k);
    adam.put(moments);
    stepped
}

/// The non-empty gradients of `mb`, as (variable index, gradient, owning job).
fn owned_grads(mb: Minibatch) -> impl Iterator<Item = (usize, Vec<f32>, Option<usize>)> {
    mb.out.grads.into_iter().zip(mb.owner).enumerate().filter(|(_, (g, _))| !g.is_empty()).map(|(i, (g, o))| (i, g, o))
}

/// The last minibatch's gradients, or an error if there is none to step.
fn pending(mb: &mut Option<Minibatch>) -> Result<Minibatch> {
    mb.take().ok_or_else(|| candle_core::Error::Msg("a PPO step without gradients".into()))
}

/// One thread: every job and every step on the caller's.
struct Inline<'a, F> {
    compute: &'a F,
    vars: &'a [(String, Var)],
    last: Option<Minibatch>,
}

impl<F: Fn(usize, &ShardJob) -> Result<ShardOut>> Pool for Inline<'_, F> {
    fn gradients(&mut self, jobs: Vec<ShardJob>) -> Result<Summary> {
        let outs = jobs.iter().enumerate().map(|(k, j)| (self.compute)(k, j)).collect::<Result<Vec<_>>>()?;
        let mb = Minibatch::combine(outs);
        let summary = mb.summary();
        self.last = Some(mb);
        Ok(summary)
    }

    fn step(&mut self, adam: &mut Adam, k: StepCoefs) -> Result<()> {
        let grads: Vec<(usize, Vec<f32>)> = owned_grads(pending(&mut self.last)?).map(|(i, g, _)| (i, g)).collect();
        step_here(self.vars, adam, &grads, &k)
    }
}

/// The caller's thread and its workers, one round trip per job (row shards: four threads and
/// more).
struct Threads<'a, F> {
    compute: &'a F,
    vars: &'a [(String, Var)],
    workers: &'a [Worker<Job, Done>],
    threads: usize,
    last: Option<Minibatch>,
}

impl<F: Fn(usize, &ShardJob) -> Result<ShardOut>> Pool for Threads<'_, F> {
    fn gradients(&mut self, jobs: Vec<ShardJob>) -> Result<Summary> {
        let mb = Minibatch::combine(self.shards(jobs)?);
        let summary = mb.summary();
        self.last = Some(mb);
        Ok(summary)
    }

    fn step(&mut self, adam: &mut Adam, k: StepCoefs) -> Result<()> {
        let mb = pending(&mut self.last)?;
        self.step_minibatch(adam, mb, k)
    }
}

impl<F: Fn(usize, &ShardJob) -> Result<ShardOut>> Threads<'_, F> {
    fn shards(&mut self, mut jobs: Vec<ShardJob>) -> Result<Vec<ShardOut>> {
        if jobs.is_empty() || jobs.len() > self.threads {
            candle_core::bail!("{} shards for {} PPO threads", jobs.len(), self.threads);
        }
        let first = jobs.remove(0);
        let sent = jobs.len();
        for (w, job) in self.workers.iter().zip(jobs) {
            w.jobs.put(Some(Job::Shard(job)));
        }
        let mut outs = vec![(self.compute)(0, &first)];
        // Every sent job's answer is taken, failed or not, so no stale one is left behind.
        outs.extend(self.workers.iter().take(sent).map(|w| match w.outs.take()? {
            Done::Shard(o) => Ok(o),
            Done::Step(_) => candle_core::bail!("a PPO worker answered a shard with a step"),
        }));
        outs.into_iter().collect()
    }

    fn step_minibatch(&mut self, adam: &mut Adam, mb: Minibatch, k: StepCoefs) -> Result<()> {
        let mut away: Vec<Vec<(usize, Vec<f32>)>> = self.workers.iter().map(|_| Vec::new()).collect();
        let mut here = Vec::new();
        for (i, g, owner) in owned_grads(mb) {
            match owner {
                Some(j) if (1..=away.len()).contains(&j) => away[j - 1].push((i, g)),
                _ => here.push((i, g)),
            }
        }
        let mut sent = Vec::new();
        for (w, grads) in self.workers.iter().zip(away) {
            if !grads.is_empty() {
                let moments = adam.take(&grads.iter().map(|(i, _)| *i).collect::<Vec<_>>());
                w.jobs.put(Some(Job::Step { grads, moments, k }));
                sent.push(w);
            }
        }
        let mut stepped = step_here(self.vars, adam, &here, &k);
        for w in sent {
            let back = match w.outs.take() {
                Ok(Done::Step(moments)) => {
                    adam.put(moments);
                    Ok(())
                }
                Ok(Done::Shard(_)) => Err(candle_core::Error::Msg("a PPO worker answered a step with a shard".into())),
                Err(e) => Err(e),
            };
            stepped = stepped.and(back);
        }
        stepped
    }
}

/// `f`'s result, or a panic inside it as an error naming thread `k`.
pub(super) fn caught<T>(k: usize, f: impl FnOnce() -> Result<T>) -> Result<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|p| {
        let why = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a panic".into());
        Err(candle_core::Error::Msg(format!("PPO shard thread {k} panicked: {why}")))
    })
}

/// The error a worker returns for an injected step failure.
pub(super) fn injected_step_failure(k: usize) -> candle_core::Error {
    candle_core::Error::Msg(format!("worker {k}: injected step failure"))
}

/// The worker threads of a learner's updates, kept from one update to the next: a thread
/// started per update spent its first ~10 minibatches warming up (about 1 ms of a 75 ms
/// update, docs/scaling.md). Idle between updates, they sleep.
///
/// Each worker is a rayon pool of one thread, so a loop can never be run by another loop's
/// thread: a thread of a shared pool that waits inside rayon (a candle op running with
/// `RAYON_NUM_THREADS` > 1) may pick up a queued job, and a second worker loop taken that way
/// would wait for jobs forever on a thread whose own job it blocks.
pub struct Crew(Vec<rayon::ThreadPool>);

impl Crew {
    /// `workers` threads named `ppo-shard-1`.., each flushing subnormals (as the caller does).
    pub fn new(workers: usize) -> Result<Crew> {
        (1..=workers.max(1))
            .map(|k| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(1)
                    .thread_name(move |_| format!("ppo-shard-{k}"))
                    .start_handler(|_| super::subnormal::flush_subnormals_on_this_thread())
                    .build()
                    .map_err(|e| candle_core::Error::Msg(format!("starting PPO worker thread {k}: {e}")))
            })
            .collect::<Result<Vec<_>>>()
            .map(Crew)
    }

    /// Worker threads held.
    pub fn workers(&self) -> usize {
        self.0.len()
    }

    /// Runs `body` on the calling thread while loop k runs on worker k, and returns once all
    /// have ended.
    pub(super) fn scope<'s, R>(
        &self,
        loops: Vec<Box<dyn FnOnce() + Send + 's>>,
        body: impl FnOnce() -> R,
    ) -> Result<R> {
        if loops.len() > self.workers() {
            candle_core::bail!("{} PPO worker loops for {} threads", loops.len(), self.workers());
        }
        Ok(nest(&self.0, loops, body))
    }
}

/// `body` inside one scope per loop, the last loop on the last of `pools` used.
fn nest<'s, R>(
    pools: &[rayon::ThreadPool],
    mut loops: Vec<Box<dyn FnOnce() + Send + 's>>,
    body: impl FnOnce() -> R,
) -> R {
    match loops.pop() {
        None => body(),
        Some(l) => pools[loops.len()].in_place_scope(|scope| {
            scope.spawn(move |_| l());
            nest(pools, loops, body)
        }),
    }
}

/// Runs `body` with `threads − 1` workers of `crew` beside the calling thread, on a [`Pool`]
/// over them. A worker's panic comes back as an error of its job.
pub fn with_workers<R>(
    d: &UpdateData,
    threads: usize,
    crew: Option<&Crew>,
    fault: Option<ShardFault>,
    body: impl FnOnce(&mut dyn Pool) -> Result<R>,
) -> Result<R> {
    let compute = |k: usize, job: &ShardJob| -> Result<ShardOut> {
        match fault {
            Some(ShardFault::Error(f)) if f == k => candle_core::bail!("shard {k}: injected failure"),
            Some(ShardFault::Panic(f)) if f == k => panic!("shard {k}: injected panic"),
            _ => run_shard(d, job),
        }
    };
    if threads <= 1 {
        return body(&mut Inline { compute: &compute, vars: d.vars, last: None });
    }
    let Some(crew) = crew else { candle_core::bail!("{threads} PPO threads without worker threads") };
    if threads == 2 {
        return Pair::run(crew, &compute, d.vars, fault == Some(ShardFault::Step(1)), body);
    }
    let workers: Vec<Worker<Job, Done>> = (1..threads).map(|_| Worker::new()).collect();
    let (compute, vars) = (&compute, d.vars);
    let loops = workers
        .iter()
        .enumerate()
        .map(|(i, w)| -> Box<dyn FnOnce() + Send + '_> {
            let k = i + 1;
            Box::new(move || {
                while let Some(job) = w.jobs.take() {
                    let r = caught(k, || match job {
                        Job::Shard(j) => compute(k, &j).map(Done::Shard),
                        Job::Step { .. } if fault == Some(ShardFault::Step(k)) => Err(injected_step_failure(k)),
                        Job::Step { grads, mut moments, k: c } => {
                            step_moments(vars, &grads, &mut moments, &c).map(|()| Done::Step(moments))
                        }
                    });
                    w.outs.put(r);
                }
            })
        })
        .collect();
    crew.scope(loops, || {
        // Stops the workers however `body` ends (an error, a panic), or the scope would wait
        // for them forever.
        let _stop = StopOnDrop(&workers);
        body(&mut Threads { compute, vars, workers: &workers, threads, last: None })
    })?
}

#[cfg(test)]
mod tests {
    use super::Crew;
    use std::sync::{Arc, Barrier, Mutex};
    use std::time::Duration;

    #[test]
    fn each_loop_runs_on_its_own_worker_even_when_a_loop_waits_inside_rayon() {
        // Every loop first waits inside rayon for a job another thread of its pool could
        // steal (as a candle op with per-op threads does) and
        // then for all the others: a thread that took another loop while waiting would never
        // come back to the barrier. Run under a deadline, so a lost loop fails, not hangs.
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let crew = Crew::new(3).expect("three threads");
            let (barrier, names) = (Arc::new(Barrier::new(3)), Arc::new(Mutex::new(Vec::new())));
            let loops = (1..=3)
                .map(|k| -> Box<dyn FnOnce() + Send> {
                    let (barrier, names) = (barrier.clone(), names.clone());
                    Box::new(move || {
                        rayon::join(|| (), || std::thread::sleep(Duration::from_millis(20)));
                        barrier.wait();
                        let name = std::thread::current().name().map(str::to_string);
                        names.lock().unwrap().push((k, name));
                    })
                })
                .collect();
            crew.scope(loops, || ()).expect("as many loops as workers");
            let mut got = names.lock().unwrap().clone();
            got.sort();
            let _ = tx.send(got);
        });
        let got = rx.recv_timeout(Duration::from_secs(20)).expect("a worker loop was lost");
        let want: Vec<_> = (1..=3).map(|k| (k, Some(format!("ppo-shard-{k}")))).collect();
        assert_eq!(got, want);
        assert!(
            Crew::new(1).unwrap().scope(vec![Box::new(|| ()), Box::new(|| ())], || ()).is_err(),
            "two loops, one worker"
        );
    }
}
