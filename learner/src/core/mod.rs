//! The learner core: batching, staleness, update triggers, versioning, episode statistics.
//! It does no I/O and reads no clock (callers pass `timed_out`), so it is tested without a
//! network; the trainer thread drives it.

use crate::curriculum::Curriculum;
use crate::ppo::{CandleResult, Ppo, Refusal, TrainingSet, UpdateError, UpdateStats};
use pushback_common::config::{Config, Mode};
use pushback_common::ids::{ActorId, PolicyVersion, Seed};
use pushback_common::policy::PolicySpec;
use pushback_common::trajectory::{Batch, EpisodeRecord};
use std::collections::VecDeque;

/// Episodes kept for the moving statistics (Baselines' `epinfobuf` holds 100).
pub const EPISODE_WINDOW: usize = 100;

/// Updates whose trained steps and falls make the steps-per-fall figure: long enough to see
/// falls of a policy that rarely falls, short enough to follow learning.
pub const FALL_WINDOW_UPDATES: usize = 10;

/// What became of an ingested batch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ingest {
    Queued,
    /// Too old for the mode's lag bound; dropped and counted by the caller.
    Stale {
        lag: u64,
    },
}

/// An actor the trainer may wait for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LiveActor {
    pub id: ActorId,
    pub num_envs: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct UpdateReport {
    pub stats: UpdateStats,
    pub iteration: u64,
    pub version: PolicyVersion,
    pub timesteps: u64,
    pub steps: usize,
    pub batches: usize,
    pub learning_rate: f64,
    pub lag_min: f64,
    pub lag_mean: f64,
    pub lag_max: f64,
    pub partial: bool,
    /// Steps trained on and falls (terminated steps) among them over the last
    /// [`FALL_WINDOW_UPDATES`] updates: steps ÷ falls, not capped by the training time limit.
    pub steps_window: u64,
    pub falls_window: u64,
    /// Batches left out because the update with them was refused and each, screened alone,
    /// was refused too (issue #23): their actors, ascending, and how many batches.
    pub quarantined: Vec<ActorId>,
    pub quarantined_batches: usize,
}

/// An update that did not apply ([`crate::ppo::guard`]): its batches are dropped, the weights
/// stay, and the version still advances so that sync actors roll out again.
#[derive(Clone, Debug, PartialEq)]
pub struct RefusedUpdate {
    pub refusal: Refusal,
    /// The actors whose batches it held, ascending.
    pub actors: Vec<ActorId>,
    pub batches: usize,
    /// Refused updates in a row, this one included.
    pub in_a_row: u32,
    pub version: PolicyVersion,
}

/// What [`LearnerCore::update`] did.
#[derive(Clone, Debug, PartialEq)]
pub enum UpdateOutcome {
    Applied(Box<UpdateReport>),
    Refused(RefusedUpdate),
}

impl UpdateReport {
    /// Steps per fall over the window; with no fall, the window's steps (a lower bound).
    pub fn steps_per_fall(&self) -> f64 {
        self.steps_window as f64 / self.falls_window.max(1) as f64
    }
}

/// Moving episode statistics over the last [`EPISODE_WINDOW`] episodes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EpisodeStats {
    pub length_mean: f64,
    pub length_p50: f64,
    pub length_p95: f64,
    pub reward_mean: f64,
    pub total: u64,
}

pub struct LearnerCore {
    pub cfg: Config,
    pub ppo: Ppo,
    pub version: PolicyVersion,
    pub timesteps: u64,
    pub iteration: u64,
    pending: Vec<Batch>,
    window: VecDeque<EpisodeRecord>,
    total_episodes: u64,
    /// (steps, falls) of the last [`FALL_WINDOW_UPDATES`] updates.
    falls: VecDeque<(u64, u64)>,
    /// Steps per env of batches of the current version (published with the weights).
    rollout_steps: usize,
    /// Async: the pending steps that make an update (`batch_steps`, or more on a learner
    /// faster than its rollouts arrive: [`crate::async_size`]; the trainer sets it).
    pub async_update_steps: usize,
    /// Updates refused in a row.
    refused_in_a_row: u32,
    /// The push curriculum, when the run's task has one on (the server restores its state).
    pub curriculum: Option<Curriculum>,
}

impl LearnerCore {
    pub fn new(cfg: Config, spec: PolicySpec) -> CandleResult<Self> {
        let ppo = Ppo::new(spec, cfg.ppo.clone(), Seed(cfg.seed).derive(0x9011C7).0)?;
        Ok(Self::resumed(cfg, ppo, PolicyVersion(0), 0, 0))
    }

    pub fn resumed(cfg: Config, mut ppo: Ppo, version: PolicyVersion, timesteps: u64, iteration: u64) -> Self {
        ppo.set_minibatch_rows(Some(cfg.minibatch_rows()));
        LearnerCore {
            rollout_steps: cfg.ppo.n_steps as usize,
            async_update_steps: cfg.batch_steps(),
            ppo,
            version,
            timesteps,
            iteration,
            pending: Vec::new(),
            window: VecDeque::new(),
            total_episodes: 0,
            falls: VecDeque::new(),
            refused_in_a_row: 0,
            curriculum: Curriculum::for_run(&cfg, None),
            cfg,
        }
    }

    /// This version's ball speed, m/s: the curriculum's, else the config's (0 without pushes).
    pub fn push_speed(&self) -> f64 {
        match (&self.curriculum, self.cfg.env.humanoid(self.cfg.task)) {
            (Some(c), _) => f64::from(c.speed()),
            (None, Some(h)) if h.push.enabled => f64::from(h.push.speed),
            _ => 0.0,
        }
    }

    pub fn done(&self) -> bool {
        self.timesteps >= self.cfg.total_timesteps
    }

    /// Steps per env that batches of the current version must have.
    pub fn rollout_steps(&self) -> usize {
        self.rollout_steps
    }

    /// Splits `batch_steps` among the live actors' envs for the next version's batches (down to
    /// `ppo.min_rollout_steps`). Sync: one batch from each live actor makes an update and no
    /// actor's steps are thrown away. Async: a rollout lasts about as long as an update, so a
    /// saturated learner's batches stay within `max_policy_lag` (with `n_steps`-long rollouts
    /// at 32 actors every update was shorter than one rollout and most batches went stale).
    /// With no live actor the length stays.
    pub fn plan_rollout(&mut self, live: &[LiveActor]) {
        let envs: usize = live.iter().map(|a| a.num_envs).sum();
        if envs > 0 {
            self.rollout_steps = self.cfg.rollout_steps_for(envs);
        }
    }

    pub fn pending_batches(&self) -> usize {
        self.pending.len()
    }

    fn lag(&self, b: &Batch) -> u64 {
        self.version.0.saturating_sub(b.policy_version.0)
    }

    /// Takes a validated batch (its version is not from the future: the service checked).
    /// Its episodes count toward the statistics even when the steps are too stale to train on.
    /// A queued batch's episodes join the moving window at the update, in the update's
    /// (actor, version) order: joined on arrival, which of two actors' episodes the window
    /// evicts, and so `eplenmean`/`eprewmean`, would depend on which batch came first.
    pub fn ingest(&mut self, batch: Batch) -> (Ingest, Vec<EpisodeRecord>) {
        let episodes = batch.episodes.clone();
        self.total_episodes += episodes.len() as u64;
        let lag = self.lag(&batch);
        let bound = match self.cfg.mode {
            Mode::Sync => 0,
            Mode::Async => self.cfg.max_policy_lag,
        };
        if lag > bound {
            self.remember(&episodes);
            return (Ingest::Stale { lag }, episodes);
        }
        self.pending.push(batch);
        (Ingest::Queued, episodes)
    }

    /// Remembers the episodes of `ledger` (in its order) but those of the `k`-th fresh batch
    /// where `rejected(k)`.
    fn remember_unless(&mut self, ledger: &[(bool, Vec<EpisodeRecord>)], rejected: impl Fn(usize) -> bool) {
        let mut k = 0;
        for (fresh, episodes) in ledger {
            if *fresh {
                k += 1;
                if rejected(k - 1) {
                    continue;
                }
            }
            self.remember(episodes);
        }
    }

    fn remember(&mut self, episodes: &[EpisodeRecord]) {
        for e in episodes {
            if self.window.len() == EPISODE_WINDOW {
                self.window.pop_front();
            }
            self.window.push_back(*e);
        }
    }

    /// Whether to update now, and if so whether the update is partial (sync timeout or quorum).
    /// Sync: every live actor (or `sync_quorum` of them) has delivered a batch of the current
    /// version, and at least `min_actors` are live. Async: the pending steps reach
    /// `async_update_steps` (`batch_steps` unless the trainer grew it).
    pub fn ready(&self, live: &[LiveActor], min_actors: usize, timed_out: bool) -> Option<bool> {
        if self.pending.is_empty() {
            return None;
        }
        match self.cfg.mode {
            Mode::Sync => {
                let reported = live
                    .iter()
                    .filter(|a| self.pending.iter().any(|b| b.actor_id == a.id && b.policy_version == self.version))
                    .count();
                let enough_live = live.len() >= min_actors.max(1);
                if enough_live && reported == live.len() {
                    return Some(false);
                }
                // DD-PPO's preemption: a quorum of the live actors is enough (never fewer than one).
                // The epsilon keeps 0.55 × 100 (= 55.00000000000001) from demanding 56.
                let quorum = ((self.cfg.learner.sync_quorum * live.len() as f64 - 1e-9).ceil() as usize).max(1);
                if enough_live && reported >= quorum {
                    return Some(true);
                }
            }
            Mode::Async => {
                if self.pending.iter().map(Batch::steps).sum::<usize>() >= self.async_update_steps {
                    return Some(false);
                }
            }
        }
        timed_out.then_some(true)
    }

    /// Learning rate for the next update: linear annealing over `total_timesteps`.
    pub fn learning_rate(&self) -> f64 {
        let p = &self.cfg.ppo;
        if !p.anneal_lr {
            return p.learning_rate;
        }
        let frac = 1.0 - self.timesteps as f64 / self.cfg.total_timesteps as f64;
        p.learning_rate * frac.max(0.0)
    }

    /// Runs one PPO update on the pending batches (drops any that went stale meanwhile). An
    /// update the guard refuses is retried once without the batches that are refused on their
    /// own (quarantined); if none is, or the retry is refused too, no batch of it is trained on.
    pub fn update(&mut self, partial: bool) -> CandleResult<UpdateOutcome> {
        let mut batches = std::mem::take(&mut self.pending);
        let bound = match self.cfg.mode {
            Mode::Sync => 0,
            Mode::Async => self.cfg.max_policy_lag,
        };
        // Fixed order (actor, version) keeps updates deterministic whatever the arrival order.
        batches.sort_by_key(|b| (b.actor_id, b.policy_version));
        // Episodes enter the statistics in this order once the outcome is known: those of
        // stale batches and of batches trained on, never those of refused or quarantined ones.
        let ledger: Vec<(bool, Vec<EpisodeRecord>)> =
            batches.iter().map(|b| (self.lag(b) <= bound, b.episodes.clone())).collect();
        batches.retain(|b| self.lag(b) <= bound);
        let lr = self.learning_rate();
        let seed = Seed(self.cfg.seed).derive(self.iteration).0;
        let refusal = match self.try_update(&batches, lr, seed)? {
            Ok((rollout, stats)) => {
                self.remember_unless(&ledger, |_| false);
                return Ok(self.applied(&batches, &rollout, stats, partial, Vec::new(), lr));
            }
            Err(r) => r,
        };
        let mut suspect = Vec::with_capacity(batches.len());
        for b in &batches {
            suspect.push(self.ppo.screen(b)?.is_some());
        }
        let (actors, held) = (actors_of(&batches), batches.len());
        let (mut bad, mut good) = (Vec::new(), Vec::new());
        for (b, s) in batches.into_iter().zip(suspect.iter()) {
            if *s { bad.push(b) } else { good.push(b) }
        }
        if !bad.is_empty()
            && !good.is_empty()
            && let Ok((rollout, stats)) = self.try_update(&good, lr, seed)?
        {
            self.remember_unless(&ledger, |k| suspect[k]);
            return Ok(self.applied(&good, &rollout, stats, partial, bad, lr));
        }
        self.remember_unless(&ledger, |_| true);
        self.refused_in_a_row += 1;
        self.version = self.version.next();
        Ok(UpdateOutcome::Refused(RefusedUpdate {
            refusal,
            actors,
            batches: held,
            in_a_row: self.refused_in_a_row,
            version: self.version,
        }))
    }

    /// One attempt: GAE and the guarded update; a refusal also restores the reward statistics
    /// that GAE advanced.
    fn try_update(
        &mut self,
        batches: &[Batch],
        lr: f64,
        seed: u64,
    ) -> CandleResult<Result<(TrainingSet, UpdateStats), Refusal>> {
        let reward_norm = self.ppo.reward_norm.clone();
        let lagged: Vec<bool> = batches.iter().map(|b| self.lag(b) > 0).collect();
        let rollout = self.ppo.prepare_lagged(batches, &lagged)?;
        match self.ppo.update(&rollout, lr, seed) {
            Ok(stats) => Ok(Ok((rollout, stats))),
            Err(e) => {
                self.ppo.reward_norm = reward_norm;
                match e {
                    UpdateError::Refused(r) => Ok(Err(r)),
                    UpdateError::Failed(e) => Err(e),
                }
            }
        }
    }

    /// The bookkeeping of an applied update.
    fn applied(
        &mut self,
        batches: &[Batch],
        rollout: &TrainingSet,
        stats: UpdateStats,
        partial: bool,
        quarantined: Vec<Batch>,
        lr: f64,
    ) -> UpdateOutcome {
        self.refused_in_a_row = 0;
        let lags: Vec<f64> = batches.iter().map(|b| self.lag(b) as f64).collect();
        self.ppo.update_obs_norm(&rollout.observations);
        let steps = rollout.len();
        let falls = batches.iter().map(|b| b.terminated.iter().filter(|&&t| t).count() as u64).sum();
        if self.falls.len() == FALL_WINDOW_UPDATES {
            self.falls.pop_front();
        }
        self.falls.push_back((steps as u64, falls));
        self.timesteps += steps as u64;
        self.iteration += 1;
        self.version = self.version.next();
        let n = lags.len().max(1) as f64;
        UpdateOutcome::Applied(Box::new(UpdateReport {
            stats,
            iteration: self.iteration,
            version: self.version,
            timesteps: self.timesteps,
            steps,
            batches: batches.len(),
            learning_rate: lr,
            lag_min: if lags.is_empty() { 0.0 } else { lags.iter().copied().fold(f64::INFINITY, f64::min) },
            lag_mean: lags.iter().sum::<f64>() / n,
            lag_max: lags.iter().copied().fold(0.0, f64::max),
            partial,
            steps_window: self.falls.iter().map(|w| w.0).sum(),
            falls_window: self.falls.iter().map(|w| w.1).sum(),
            quarantined: actors_of(&quarantined),
            quarantined_batches: quarantined.len(),
        }))
    }

    pub fn episode_stats(&self) -> EpisodeStats {
        if self.window.is_empty() {
            return EpisodeStats { total: self.total_episodes, ..Default::default() };
        }
        let mut lens: Vec<f64> = self.window.iter().map(|e| f64::from(e.length)).collect();
        lens.sort_by(f64::total_cmp);
        let q = |p: f64| lens[((lens.len() - 1) as f64 * p).round() as usize];
        let n = lens.len() as f64;
        EpisodeStats {
            length_mean: lens.iter().sum::<f64>() / n,
            length_p50: q(0.5),
            length_p95: q(0.95),
            reward_mean: self.window.iter().map(|e| f64::from(e.episode_return)).sum::<f64>() / n,
            total: self.total_episodes,
        }
    }
}

/// The distinct actors of `batches`, ascending.
fn actors_of(batches: &[Batch]) -> Vec<ActorId> {
    let mut ids: Vec<ActorId> = batches.iter().map(|b| b.actor_id).collect();
    ids.sort();
    ids.dedup();
    ids
}

#[cfg(test)]
mod tests;
