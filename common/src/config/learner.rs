//! Learner-side settings.

use super::ConfigError;
use super::checks::*;
use serde::{Deserialize, Serialize};

/// Largest gRPC message either side encodes or decodes, in bytes.
///
/// Raised deliberately from tonic's 4 MiB default: a batch of 2048 steps × 16 envs × 39 floats of
/// observations plus the other columns is about 6 MiB, and weights of a 256-unit net are well
/// under 1 MiB. 64 MiB bounds what one malformed or hostile message can make the learner allocate.
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;

/// Learner-side settings: checkpoints, limits, sync timeout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearnerConfig {
    /// Write a checkpoint every this many updates (and always at the end).
    pub checkpoint_every: u64,
    /// Checkpoints kept on disk; older ones are deleted after a newer one is complete.
    pub keep_checkpoints: usize,
    /// Sync mode: seconds to wait for every connected actor's batch before updating with the
    /// batches at hand (the update is then marked partial in metrics).
    pub sync_timeout_s: f64,
    /// Registered actors at most; more get RESOURCE_EXHAUSTED.
    pub max_actors: u32,
    /// Envs per actor at most; more get RESOURCE_EXHAUSTED.
    pub max_envs_per_actor: u32,
    /// Validated batches waiting for the trainer at most; beyond, uploads wait (backpressure).
    pub queue_batches: usize,
    /// Seconds an upload waits for room in the full queue before its batch is dropped (counted
    /// as `queue_full`); the upload stream stays open, so a fast actor loses only that batch.
    pub queue_wait_s: f64,
    /// Sync mode: update once this fraction of the live actors has delivered the current
    /// version's batch (DD-PPO preempts stragglers at 0.6); 1.0 waits for all. An update without
    /// every live actor is marked partial in metrics; a straggler's late batch is dropped as stale.
    pub sync_quorum: f64,
    /// Largest gRPC message the learner decodes, in bytes (at most the build's 64 MiB cap); a
    /// larger batch gets RESOURCE_EXHAUSTED.
    pub max_message_bytes: usize,
    /// Threads a PPO update shards each minibatch over (data-parallel, gradients summed in a
    /// fixed order, so a run is deterministic for a given count). Unset: the cores the learner
    /// may use (`pushback local` leaves one per local actor). At most the machine's cores.
    pub threads: Option<u32>,
    /// Refused PPO updates in a row (non-finite or runaway, issue #23) after which health
    /// reports NOT_SERVING; the learner keeps serving and a good update makes it SERVING again.
    pub max_refused_updates: u32,
    /// Seconds batches may wait without an update applying before health reports NOT_SERVING
    /// (a stuck or hopelessly slow trainer); longer than the sync timeout and any update.
    pub stall_timeout_s: f64,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        LearnerConfig {
            checkpoint_every: 10,
            keep_checkpoints: 3,
            sync_timeout_s: 30.0,
            max_actors: 256,
            max_envs_per_actor: 256,
            queue_batches: 64,
            queue_wait_s: 5.0,
            sync_quorum: 1.0,
            max_message_bytes: MAX_MESSAGE_BYTES,
            threads: None,
            max_refused_updates: 3,
            stall_timeout_s: 600.0,
        }
    }
}

/// The cores this machine offers this process (1 when unknown).
pub fn machine_cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

impl LearnerConfig {
    /// The update's thread count: `threads` when set, else the machine's cores less one per
    /// actor process running on this machine (at least 1).
    pub fn resolved_threads(&self, local_actors: u32) -> usize {
        match self.threads {
            Some(t) => t as usize,
            None => machine_cores().saturating_sub(local_actors as usize).max(1),
        }
    }
}

impl LearnerConfig {
    /// The section's rules (`sync_timeout_s` < `stall_timeout_s`: a sync round that waits its
    /// full timeout must not look stalled).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let at = "learner";
        at_least_one(at, "checkpoint_every", self.checkpoint_every)?;
        at_least_one(at, "keep_checkpoints", self.keep_checkpoints as u64)?;
        at_least_one(at, "queue_batches", self.queue_batches as u64)?;
        at_least_one(at, "max_actors", self.max_actors.into())?;
        at_least_one(at, "max_envs_per_actor", self.max_envs_per_actor.into())?;
        at_least_one(at, "max_refused_updates", self.max_refused_updates.into())?;
        positive(at, "sync_timeout_s", self.sync_timeout_s)?;
        within(at, "sync_timeout_s", self.sync_timeout_s, 0.0, 86_400.0)?;
        within(at, "queue_wait_s", self.queue_wait_s, 0.0, 3_600.0)?;
        positive(at, "sync_quorum", self.sync_quorum)?;
        within(at, "sync_quorum", self.sync_quorum, 0.0, 1.0)?;
        if !(1024..=MAX_MESSAGE_BYTES).contains(&self.max_message_bytes) {
            return Err(ConfigError {
                field: field(at, "max_message_bytes"),
                reason: format!(
                    "is {}, it must be in 1024..={MAX_MESSAGE_BYTES} (the build's cap)",
                    self.max_message_bytes
                ),
            });
        }
        if !(self.stall_timeout_s > self.sync_timeout_s && self.stall_timeout_s <= 604_800.0) {
            return Err(ConfigError {
                field: field(at, "stall_timeout_s"),
                reason: format!(
                    "is {}, it must be longer than learner.sync_timeout_s ({}) and at most 604800 seconds (a week)",
                    self.stall_timeout_s, self.sync_timeout_s
                ),
            });
        }
        if let Some(t) = self.threads {
            if t == 0 {
                return Err(ConfigError {
                    field: field(at, "threads"),
                    reason: "must be at least 1 (leave it unset to use the machine's cores)".into(),
                });
            }
            if t as usize > machine_cores() {
                return Err(ConfigError {
                    field: field(at, "threads"),
                    reason: format!("is {t}, more than the {} cores this machine has", machine_cores()),
                });
            }
        }
        Ok(())
    }
}
