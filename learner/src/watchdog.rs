//! The stall watchdog (issue #23): health turns NOT_SERVING when batches wait and no update
//! applies for `learner.stall_timeout_s`.

use crate::shared::Shared;
use std::sync::Weak;
use std::time::Duration;

/// How often the stall watchdog looks.
const WATCH_EVERY: Duration = Duration::from_secs(1);

/// Marks the learner stalled while batches wait (in the trainer's queue or pending in the
/// core) and no update has applied for `learner.stall_timeout_s`, counted from the later of the
/// last update and the moment batches began to wait (an idle learner is not stalled by the
/// first batch that arrives); clears it when that ends. Holds the learner weakly and ends with
/// it (an experiment runs several learners in one process).
pub async fn watch_for_stalls(learner: Weak<Shared>) {
    let mut waiting_since: Option<std::time::Instant> = None;
    loop {
        tokio::time::sleep(WATCH_EVERY).await;
        let Some(shared) = learner.upgrade() else { return };
        let limit = Duration::from_secs_f64(shared.cfg.learner.stall_timeout_s);
        let waiting = shared.queue_depth() + shared.pending_batches();
        let since = *waiting_since.get_or_insert_with(std::time::Instant::now);
        if waiting == 0 {
            waiting_since = None;
        }
        let quiet = shared.since_last_update().min(since.elapsed());
        let stalled = (waiting > 0 && quiet >= limit).then(|| {
            format!(
                "no PPO update for {:.0} s while {waiting} batches wait (learner.stall_timeout_s = {})",
                quiet.as_secs_f64(),
                limit.as_secs_f64()
            )
        });
        shared.sick.send_if_modified(|s| {
            if s.stalled.is_some() == stalled.is_some() {
                return false;
            }
            match &stalled {
                Some(why) => tracing::error!("health is NOT_SERVING: {why}"),
                None => tracing::info!("no longer stalled"),
            }
            s.stalled = stalled;
            true
        });
    }
}
