//! The trainer thread: drives [`LearnerCore`] from the handlers' messages and does the I/O the
//! core does not: weight broadcast, metrics, CSV logs, checkpoints.

use crate::checkpoint::{self, Manifest};
use crate::core::{Ingest, LearnerCore, RefusedUpdate, UpdateOutcome, UpdateReport};
use crate::metrics::{DropReason, UpdateRecord};
use crate::runlog::{self, CsvLog};
use crate::shared::{Shared, TrainerMsg, Weights};
use anyhow::Context;
use pushback_common::config::Mode;
use pushback_common::trajectory::Batch;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use tokio::runtime::Handle;
use tokio::sync::mpsc;

/// How often the thread wakes without messages to check the sync timeout.
const POLL: Duration = Duration::from_millis(100);

pub struct Trainer {
    pub core: LearnerCore,
    pub shared: Arc<Shared>,
    pub rx: mpsc::Receiver<TrainerMsg>,
    pub handle: Handle,
    pub checkpoint_dir: PathBuf,
    pub progress: CsvLog,
    pub episodes: CsvLog,
    /// TensorBoard's copy of progress.csv (`tb/`).
    pub tb: crate::tensorboard::EventLog,
    /// Async rollout grants' rotation (`async_grant_wait_ms`).
    pub grants: crate::grant::Grants,
    /// Async: publication and delivery times, for the update's size (`async_update_growth`).
    pub pace: crate::async_size::Pace,
}

/// Marks the trainer thread ended (Prometheus `trainer_alive`) and, unless it ended cleanly
/// (done or stopped), the learner sick: also when it panics, since this runs while unwinding.
struct EndGuard {
    shared: Arc<Shared>,
    /// `None`: ended cleanly; else why it ended.
    failure: Option<String>,
}

impl Drop for EndGuard {
    fn drop(&mut self) {
        self.shared.prom.trainer_alive.set(0);
        if let Some(why) = self.failure.take() {
            let why = format!("the trainer thread stopped before training was done: {why}");
            tracing::error!("health is NOT_SERVING: {why}");
            self.shared.sick.send_modify(|s| s.trainer_stopped = Some(why));
        }
    }
}

impl Trainer {
    pub fn run(self) -> anyhow::Result<()> {
        self.shared.prom.trainer_alive.set(1);
        let mut guard = EndGuard { shared: self.shared.clone(), failure: Some("it panicked".into()) };
        let r = self.run_loop();
        guard.failure = r.as_ref().err().map(|e| format!("{e:#}"));
        r
    }

    fn run_loop(mut self) -> anyhow::Result<()> {
        let _span = tracing::info_span!("trainer", task = %self.core.cfg.task).entered();
        crate::ppo::subnormal::flush_subnormals_on_this_thread();
        if self.core.cfg.mode == Mode::Async {
            self.shared.prom.async_update_steps.set(self.core.async_update_steps as i64);
        }
        self.publish_weights()?;
        let started = Instant::now();
        let mut last_update = Instant::now();
        let mut first_pending: Option<Instant> = None;
        let mut updates = 0u64;
        let timeout = Duration::from_secs_f64(self.core.cfg.learner.sync_timeout_s);
        // A message the async drain took off the queue that is not a batch: handled next.
        let mut deferred: Option<TrainerMsg> = None;
        loop {
            if self.core.done() {
                self.finish()?;
                return Ok(());
            }
            let msg = match deferred.take() {
                Some(m) => Ok(Some(m)),
                None => self.handle.block_on(async { tokio::time::timeout(POLL, self.rx.recv()).await }),
            };
            match msg {
                Ok(Some(TrainerMsg::Batch(b, at))) => self.take_batch(*b, at, &mut first_pending)?,
                Ok(Some(TrainerMsg::ActorLeft(_))) | Err(_) => {}
                Ok(Some(TrainerMsg::Stop(reply))) => {
                    let r = self.checkpoint().map(|_| ());
                    let ok = r.is_ok();
                    let _ = reply.send(r);
                    return if ok { Ok(()) } else { Err(anyhow::anyhow!("final checkpoint failed")) };
                }
                Ok(None) => return Ok(()),
            }
            let timed_out = first_pending.is_some_and(|t| t.elapsed() >= timeout);
            let live = self.shared.live_actors();
            // `min_actors` gates only the first update, so start-up waits for the fleet but a
            // lost actor later does not stall training until the timeout.
            let min_actors = if updates == 0 { self.shared.min_actors } else { 1 };
            if let Some(partial) = self.core.ready(&live, min_actors, timed_out) {
                if self.core.cfg.mode == Mode::Async {
                    deferred = self.drain_batches(&mut first_pending)?;
                }
                updates += 1;
                if partial {
                    tracing::warn!(
                        live = live.len(),
                        batches = self.core.pending_batches(),
                        "partial update: not every live actor reported (sync timeout, quorum or async timeout)"
                    );
                }
                let t0 = Instant::now();
                self.shared.pending.store(0, Ordering::Relaxed); // the update takes them all
                let outcome = {
                    let _s = tracing::info_span!("ppo_update", iteration = self.core.iteration + 1).entered();
                    self.core.update(partial).context("PPO update")?
                };
                let update_seconds = t0.elapsed().as_secs_f64();
                first_pending = (self.core.pending_batches() > 0).then(Instant::now);
                let report = match outcome {
                    UpdateOutcome::Applied(report) => report,
                    UpdateOutcome::Refused(refused) => {
                        self.shared.pending.store(self.core.pending_batches(), Ordering::Relaxed);
                        self.refused(&refused);
                        // Same weights, a new version: sync actors roll out again.
                        self.core.plan_rollout(&self.shared.live_actors());
                        self.publish_weights()?;
                        continue;
                    }
                };
                if report.quarantined_batches > 0 {
                    self.shared.count_drops(DropReason::NonFiniteUpdate, report.quarantined_batches);
                    tracing::warn!(
                        actors = ?report.quarantined.iter().map(|a| a.0).collect::<Vec<_>>(),
                        batches = report.quarantined_batches,
                        "quarantined batches that made the update non-finite or runaway; trained on the rest"
                    );
                }
                *self.shared.last_update_at.lock().expect("update clock lock") = Instant::now();
                self.shared.pending.store(self.core.pending_batches(), Ordering::Relaxed);
                self.shared.sick.send_if_modified(|s| {
                    let was = s.refusing.take().is_some();
                    if was {
                        tracing::info!("an update applied again: no longer refusing");
                    }
                    was
                });
                let dt = last_update.elapsed().as_secs_f64().max(1e-9);
                last_update = Instant::now();
                let sps = report.steps as f64 / dt;
                self.core.plan_rollout(&self.shared.live_actors());
                self.size_async_update(report.steps, update_seconds);
                let pushed_at = self.core.push_speed();
                if let Some(c) = self.core.curriculum.as_mut()
                    && let Some(v) = c.after_update(report.steps_per_fall())
                {
                    tracing::info!(
                        speed = v,
                        steps_per_fall = report.steps_per_fall(),
                        "push curriculum: ball speed raised"
                    );
                }
                let times = (sps, started.elapsed().as_secs_f64(), update_seconds);
                // Status first: whoever sees the new weights sees their update in the status.
                let record = self.publish_metrics(&report, times, live.len(), pushed_at);
                self.publish_weights()?;
                self.write_record(&record)?;
                let every = self.core.cfg.learner.checkpoint_every.max(1);
                if report.iteration % every == 0 && !self.core.done() {
                    self.checkpoint()?;
                }
            }
        }
    }

    /// Hands one batch to the core: its episodes go to episodes.csv, a stale one is counted.
    fn take_batch(&mut self, b: Batch, arrived: Instant, first_pending: &mut Option<Instant>) -> anyhow::Result<()> {
        let (actor, version) = (b.actor_id.0, b.policy_version.0);
        let (outcome, eps) = self.core.ingest(b);
        if self.async_grows() {
            self.pace.arrived(version, arrived, matches!(outcome, Ingest::Stale { .. }));
        }
        for e in &eps {
            let row = runlog::episode_row(self.core.timesteps, actor, e, self.core.cfg.task.name());
            self.episodes.row(&row).context("writing episodes.csv")?;
        }
        self.shared.pending.store(self.core.pending_batches(), Ordering::Relaxed);
        match outcome {
            Ingest::Queued => {
                first_pending.get_or_insert_with(Instant::now);
            }
            Ingest::Stale { lag } => {
                tracing::debug!(actor_id = actor, lag, "dropped stale batch");
                self.shared.count_drop(DropReason::Stale);
            }
        }
        Ok(())
    }

    /// Async mode, before an update: takes the batches already queued (at most the queue's
    /// capacity, so a busy fleet cannot postpone the update), so they train now rather than
    /// wait behind later updates. A FIFO of `queue_batches` holds several updates' worth of
    /// small batches at a large fleet, and its tail went stale before it was reached. Returns
    /// the first message that is not a batch, for the loop to handle next.
    fn drain_batches(&mut self, first_pending: &mut Option<Instant>) -> anyhow::Result<Option<TrainerMsg>> {
        let (batches, other) = queued_batches(&mut self.rx, self.core.cfg.learner.queue_batches);
        for (b, at) in batches {
            self.take_batch(b, at, first_pending)?;
        }
        Ok(other)
    }

    /// Counts, logs and, after `learner.max_refused_updates` in a row, reports a refused update.
    fn refused(&mut self, r: &RefusedUpdate) {
        self.shared.count_drops(DropReason::NonFiniteUpdate, r.batches);
        let actors: Vec<u64> = r.actors.iter().map(|a| a.0).collect();
        tracing::warn!(
            ?actors,
            batches = r.batches,
            in_a_row = r.in_a_row,
            "PPO update refused and rolled back ({}); its batches are dropped",
            r.refusal
        );
        self.shared.status.lock().expect("status lock").policy_version = r.version.0;
        let limit = self.core.cfg.learner.max_refused_updates;
        if r.in_a_row >= limit {
            let why = format!(
                "{} PPO updates in a row were refused (the last: {}; batches from actors {actors:?})",
                r.in_a_row, r.refusal
            );
            if r.in_a_row == limit {
                tracing::error!("health is NOT_SERVING: {why}");
            }
            self.shared.sick.send_modify(|s| s.refusing = Some(why));
        }
    }

    /// Async mode: the next update's size from the steps the update trains per second of its
    /// own time (`steps` in `seconds`) and the batches' delivery times ([`crate::async_size`]).
    fn size_async_update(&mut self, steps: usize, seconds: f64) {
        if !self.async_grows() {
            return;
        }
        let cfg = &self.core.cfg;
        self.pace.updated(steps, seconds);
        let live = self.shared.live_actors();
        let shares = live.iter().map(|a| a.num_envs * self.core.rollout_steps());
        let (offered, largest) = (shares.clone().sum::<usize>(), shares.max().unwrap_or(0));
        let grants = cfg.async_grant_wait_ms > 0 && offered > cfg.batch_steps();
        // Never so large that every actor is granted: one left out rolls out after the wait
        // limit when a grantee is dead or slow, which is what keeps a stalled grant from
        // stalling the run.
        let offered = offered.saturating_sub(largest);
        let size = self.pace.next_size(
            self.core.async_update_steps,
            cfg.batch_steps(),
            cfg.async_update_growth,
            cfg.max_policy_lag,
            grants.then_some(offered),
        );
        if size != self.core.async_update_steps {
            tracing::debug!(size, rate = self.pace.rate, delivery = self.pace.delivery, "async update size");
        }
        self.core.async_update_steps = size;
        self.shared.prom.async_update_steps.set(size as i64);
    }

    /// Whether async updates may grow past `batch_steps` (`async_update_growth` > 1); only
    /// then does the trainer keep the timings for it.
    fn async_grows(&self) -> bool {
        self.core.cfg.mode == Mode::Async && self.core.cfg.async_update_growth > 1
    }

    fn publish_weights(&mut self) -> anyhow::Result<()> {
        let snap = self.core.ppo.snapshot().context("reading weights")?;
        let cfg = &self.core.cfg;
        let live = self.shared.live_actors();
        let granted = if cfg.mode == Mode::Async && cfg.async_grant_wait_ms > 0 {
            self.grants.next(&live, self.core.rollout_steps(), self.core.async_update_steps)
        } else {
            None
        };
        self.shared.prom.granted_actors.set(granted.as_ref().map_or(live.len(), |g| g.len()) as i64);
        let update = Weights {
            version: self.core.version,
            spec_hash: self.shared.spec_hash,
            safetensors: snap.to_bytes().into(),
            training_done: self.core.done(),
            n_steps: self.core.rollout_steps(),
            push_speed: self.core.curriculum.as_ref().map(|c| c.speed()),
            granted,
        };
        self.shared.version.store(self.core.version.0, Ordering::Release);
        if self.async_grows() {
            self.pace.published(self.core.version.0, Instant::now());
        }
        self.shared.weights.send_replace(Arc::new(update));
        Ok(())
    }

    /// The update's record in memory (log line, Prometheus, status, Monitor stream); the files
    /// are [`Trainer::write_record`]'s. `times`: env steps/s, seconds since start, seconds of
    /// the update; `pushed_at`: the ball speed the update's batches had.
    fn publish_metrics(
        &mut self,
        r: &UpdateReport,
        (sps, elapsed, update_seconds): (f64, f64, f64),
        live: usize,
        pushed_at: f64,
    ) -> Arc<UpdateRecord> {
        let ep = self.core.episode_stats();
        let record = UpdateRecord {
            iteration: r.iteration,
            timesteps: r.timesteps,
            policy_version: r.version.0,
            episode_length_mean: ep.length_mean,
            episode_length_p50: ep.length_p50,
            episode_length_p95: ep.length_p95,
            reward_mean: ep.reward_mean,
            stats: r.stats,
            learning_rate: r.learning_rate,
            steps_per_second: sps,
            time_elapsed: elapsed,
            update_seconds,
            connected_actors: live as u32,
            episodes: ep.total,
            policy_lag_min: r.lag_min,
            policy_lag_mean: r.lag_mean,
            policy_lag_max: r.lag_max,
            partial: r.partial,
            steps_per_fall: r.steps_per_fall(),
            falls_window: r.falls_window,
            push_speed: pushed_at,
            dropped_batches: self.shared.drops(),
        };
        record.log();
        self.shared.prom.update(&record);
        let sampled = r.steps as f64 * f64::from(r.stats.epochs);
        self.shared.prom.update_samples_per_second.set(sampled / update_seconds.max(1e-9));
        let record = Arc::new(record);
        {
            let mut st = self.shared.status.lock().expect("status lock");
            st.timesteps = r.timesteps;
            st.policy_version = r.version.0;
            st.last_update = Some((*record).clone());
        }
        let _ = self.shared.metrics.send(record.clone());
        record
    }

    /// The update's row of progress.csv and its TensorBoard scalars.
    fn write_record(&mut self, record: &UpdateRecord) -> anyhow::Result<()> {
        self.progress.row(&record.csv_row()).context("writing progress.csv")?;
        let scalars = crate::metrics::COLUMNS.iter().filter(|c| c.key != "timesteps").map(|c| (c.csv, (c.get)(record)));
        self.tb.scalars(record.timesteps, scalars).context("writing the TensorBoard event file")
    }

    fn checkpoint(&mut self) -> anyhow::Result<PathBuf> {
        let t0 = Instant::now();
        let state = self.core.ppo.state().context("reading trainer state")?;
        let manifest = Manifest {
            format: checkpoint::FORMAT,
            task: self.core.cfg.task,
            spec_hash: self.shared.spec_hash,
            policy_version: self.core.version.0,
            timesteps: self.core.timesteps,
            iteration: self.core.iteration,
            tensors_file: String::new(),
            tensors_bytes: 0,
            tensors_fnv1a: 0,
            curriculum: self.core.curriculum.as_ref().map(|c| c.state()),
        };
        let p = checkpoint::save(&self.checkpoint_dir, &state, manifest, self.core.cfg.learner.keep_checkpoints)
            .context("writing checkpoint")?;
        self.shared.prom.checkpoint_seconds.observe(t0.elapsed().as_secs_f64());
        tracing::info!(path = %p.display(), version = self.core.version.0, "checkpoint written");
        Ok(p)
    }

    fn finish(&mut self) -> anyhow::Result<()> {
        self.checkpoint()?;
        self.shared.status.lock().expect("status lock").training_done = true;
        self.publish_weights()?;
        // `send` drops the value when nobody is subscribed yet (a resumed run that was already
        // finished gets here before `wait_done` subscribes), so store it unconditionally.
        self.shared.done.send_replace(true);
        tracing::info!(timesteps = self.core.timesteps, "training done");
        Ok(())
    }
}

/// The batches at the head of `rx` (at most `limit`, without waiting) and the first message
/// after them that is not a batch.
fn queued_batches(rx: &mut mpsc::Receiver<TrainerMsg>, limit: usize) -> (Vec<(Batch, Instant)>, Option<TrainerMsg>) {
    let mut batches = Vec::new();
    while batches.len() < limit {
        match rx.try_recv() {
            Ok(TrainerMsg::Batch(b, at)) => batches.push((*b, at)),
            Ok(other) => return (batches, Some(other)),
            Err(_) => break,
        }
    }
    (batches, None)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pushback_common::ids::{ActorId, PolicyVersion};
    use pushback_common::trajectory::BatchShape;

    fn batch(actor: u64) -> TrainerMsg {
        let shape = BatchShape { n_steps: 2, num_envs: 1, obs_dim: 3, act_dim: 1 };
        TrainerMsg::Batch(Box::new(Batch::synthetic(ActorId(actor), PolicyVersion(0), 0, shape)), Instant::now())
    }

    fn actor_of(b: &(Batch, Instant)) -> u64 {
        b.0.actor_id.0
    }

    #[test]
    fn the_drain_takes_queued_batches_up_to_the_limit_and_stops_at_another_message() {
        let (tx, mut rx) = mpsc::channel(8);
        for m in [batch(1), batch(2), batch(3), TrainerMsg::ActorLeft(ActorId(9)), batch(4)] {
            tx.try_send(m).expect("room in the queue");
        }
        let (got, other) = queued_batches(&mut rx, 2);
        assert_eq!(got.iter().map(actor_of).collect::<Vec<_>>(), [1, 2]);
        assert!(other.is_none());
        let (got, other) = queued_batches(&mut rx, 8);
        assert_eq!(got.iter().map(actor_of).collect::<Vec<_>>(), [3]);
        assert!(matches!(other, Some(TrainerMsg::ActorLeft(ActorId(9)))));
        let (got, other) = queued_batches(&mut rx, 8);
        assert_eq!(got.iter().map(actor_of).collect::<Vec<_>>(), [4]);
        assert!(other.is_none());
        let (got, other) = queued_batches(&mut rx, 8);
        assert!(got.is_empty() && other.is_none());
    }
}
