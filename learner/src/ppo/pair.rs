//! Two threads split by head, pipelined: the calling thread computes and steps the actor, a
//! worker the critic, and the worker keeps the critic's gradients and Adam moments for the
//! whole update. A minibatch then costs one round trip (its value job out, that job's squared
//! norms and diagnostics back) plus one message without answer (the step's coefficients),
//! where a round trip per job and per step cost two, with the calling thread waiting for the
//! worker's step (docs/experiments/scaling/journal.md, "One hand-off a minibatch"). The arithmetic is that of
//! [`super::pool`]'s head split, so two threads still repeat one bit for bit.
//!
//! Why it is safe for the two steps to overlap the next jobs: the policy half reads only the
//! actor's variables and the value half only the critic's, and each thread steps only its
//! own head's; the worker handles its mailbox in order (step, then the next job).

use super::adam::{Adam, Moments, StepCoefs};
use super::pool::{Crew, Pool, StopOnDrop, Worker, caught, injected_step_failure, step_here, step_moments};
use super::shard::{ShardJob, ShardOut, Summary, global_norm};
use candle_core::{Error, Result, Var};

/// Work for the worker.
pub(super) enum Job {
    /// Compute this job and answer with its diagnostics; keep its gradients.
    Shard(ShardJob),
    /// Step the kept gradients (no answer); the moments come with the first step.
    Step { k: StepCoefs, moments: Vec<Moments> },
    /// Answer with every moment held (or the error of a step since).
    Finish,
}

/// The worker's answers.
pub(super) enum Done {
    /// A shard's output without its gradients, and the variables it has gradients for.
    Shard(ShardOut, Vec<usize>),
    Finish(Vec<Moments>),
}

/// The calling thread's side.
pub(super) struct Pair<'a, F> {
    compute: &'a F,
    vars: &'a [(String, Var)],
    worker: &'a Worker<Job, Done>,
    /// The calling thread's gradients of the last minibatch, by variable.
    mine: Option<Vec<(usize, Vec<f32>)>>,
    /// The variables the worker has gradients for.
    theirs: Vec<usize>,
    /// Whether the worker holds the moments of `theirs`.
    lent: bool,
}

impl<'a, F: Fn(usize, &ShardJob) -> Result<ShardOut> + Sync> Pair<'a, F> {
    /// Runs `body` on a pair: the calling thread and one worker of `crew`. `fail_step`: the
    /// worker's steps fail (the test hook).
    pub(super) fn run<R>(
        crew: &Crew,
        compute: &'a F,
        vars: &'a [(String, Var)],
        fail_step: bool,
        body: impl FnOnce(&mut dyn Pool) -> Result<R>,
    ) -> Result<R> {
        let worker = Worker::new();
        let w = &worker;
        crew.scope(vec![Box::new(move || work(w, compute, vars, fail_step))], || {
            let _stop = StopOnDrop(std::slice::from_ref(w));
            body(&mut Pair { compute, vars, worker: w, mine: None, theirs: Vec::new(), lent: false })
        })?
    }
}

/// The worker's loop. A step has no answer, so a failed one is kept and answered in place of
/// the next job or the finish.
fn work<F: Fn(usize, &ShardJob) -> Result<ShardOut>>(
    w: &Worker<Job, Done>,
    compute: &F,
    vars: &[(String, Var)],
    fail_step: bool,
) {
    let (mut grads, mut moments): (Vec<(usize, Vec<f32>)>, Vec<Moments>) = (Vec::new(), Vec::new());
    let mut failed: Option<Error> = None;
    while let Some(job) = w.jobs.take() {
        match job {
            Job::Shard(j) => {
                let r = match failed.take() {
                    Some(e) => Err(e),
                    None => caught(1, || compute(1, &j)),
                };
                w.outs.put(r.map(|mut out| {
                    grads =
                        std::mem::take(&mut out.grads).into_iter().enumerate().filter(|(_, g)| !g.is_empty()).collect();
                    Done::Shard(out, grads.iter().map(|(i, _)| *i).collect())
                }));
            }
            Job::Step { k, moments: lent } => {
                moments.extend(lent);
                let r = caught(1, || {
                    if fail_step {
                        return Err(injected_step_failure(1));
                    }
                    if moments.iter().map(|m| m.index).ne(grads.iter().map(|(i, _)| *i)) {
                        candle_core::bail!("PPO worker 1 holds moments for other variables than its gradients");
                    }
                    step_moments(vars, &grads, &mut moments, &k)
                });
                if let Err(e) = r {
                    failed.get_or_insert(e);
                }
            }
            Job::Finish => {
                w.outs.put(match failed.take() {
                    Some(e) => Err(e),
                    None => Ok(Done::Finish(std::mem::take(&mut moments))),
                });
            }
        }
    }
}

impl<F: Fn(usize, &ShardJob) -> Result<ShardOut> + Sync> Pool for Pair<'_, F> {
    fn gradients(&mut self, mut jobs: Vec<ShardJob>) -> Result<Summary> {
        if jobs.len() != 2 {
            candle_core::bail!("{} shards for 2 PPO threads", jobs.len());
        }
        let theirs_job = jobs.pop().expect("two jobs");
        self.worker.jobs.put(Some(Job::Shard(theirs_job)));
        let own = (self.compute)(0, &jobs[0]);
        // The worker's answer is taken whether or not this thread's job failed, so no stale
        // one is left behind.
        let (theirs, owned) = match self.worker.outs.take()? {
            Done::Shard(out, owned) => (out, owned),
            Done::Finish(_) => candle_core::bail!("the PPO worker answered a shard with its moments"),
        };
        let mut own = own?;
        if !self.theirs.is_empty() && self.theirs != owned {
            candle_core::bail!("the PPO worker's variables changed within an update");
        }
        // Each variable's squared norm from the one thread that has its gradient, added in
        // variable order as a one-thread update adds them; diagnostics in job order.
        let mut sq = std::mem::take(&mut own.sq);
        for &i in &owned {
            if !own.grads[i].is_empty() {
                candle_core::bail!("both PPO threads have a gradient for variable {i}");
            }
            sq[i] = theirs.sq[i];
        }
        let add = |f: fn(&ShardOut) -> f64| f(&own) + f(&theirs);
        let summary = Summary {
            policy_loss: add(|o| o.policy_loss),
            value_loss: add(|o| o.value_loss),
            entropy: add(|o| o.entropy),
            approx_kl: add(|o| o.approx_kl),
            clip_fraction: add(|o| o.clip_fraction),
            norm: global_norm(sq),
        };
        self.mine = Some(own.grads.into_iter().enumerate().filter(|(_, g)| !g.is_empty()).collect());
        self.theirs = owned;
        Ok(summary)
    }

    fn step(&mut self, adam: &mut Adam, k: StepCoefs) -> Result<()> {
        let mine = self.mine.take().ok_or_else(|| Error::Msg("a PPO step without gradients".into()))?;
        let moments = if self.lent { Vec::new() } else { adam.take(&self.theirs) };
        self.lent = true;
        self.worker.jobs.put(Some(Job::Step { k, moments }));
        step_here(self.vars, adam, &mine, &k)
    }

    fn finish(&mut self, adam: &mut Adam) -> Result<()> {
        if !std::mem::take(&mut self.lent) {
            return Ok(());
        }
        self.worker.jobs.put(Some(Job::Finish));
        match self.worker.outs.take()? {
            Done::Finish(moments) => {
                adam.put(moments);
                Ok(())
            }
            Done::Shard(..) => candle_core::bail!("the PPO worker answered the finish with a shard"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::pool::Mailbox;

    #[test]
    fn a_mailbox_hands_over_in_order_what_was_put_before_it_was_taken() {
        // The pipeline puts a step and then the next job without waiting in between: the
        // worker must see both, in that order. A one-value slot would lose the first and then
        // wait forever, so the takes run on their own thread under a deadline.
        let m = std::sync::Arc::new(Mailbox::new());
        m.put(1);
        m.put(2);
        let (tx, rx) = std::sync::mpsc::channel();
        let taker = m.clone();
        std::thread::spawn(move || {
            let _ = tx.send((taker.take(), taker.take(), taker.take()));
        });
        std::thread::sleep(std::time::Duration::from_millis(5)); // past the spin: asleep
        m.put(3);
        let got = rx.recv_timeout(std::time::Duration::from_secs(10)).expect("the mailbox lost a value");
        assert_eq!(got, (1, 2, 3));
    }
}
