//! What gRPC health says (issue #23): NOT_SERVING while any cause below holds, with the reason
//! logged when it starts. A learner that only started once used to stay SERVING whether its
//! trainer had died, stalled or was refusing every update.

use crate::shared::Shared;
use std::sync::Arc;
use std::time::Duration;

/// Why the learner is not well; one slot per cause, so one recovering does not hide another.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Sickness {
    /// The trainer thread ended before training was done (a failed update or checkpoint, a
    /// panic). Never clears: the learner cannot train any more.
    pub trainer_stopped: Option<String>,
    /// `learner.max_refused_updates` updates in a row were refused; clears at the next applied
    /// update.
    pub refusing: Option<String>,
    /// Batches have waited longer than `learner.stall_timeout_s` without an update; clears when
    /// an update applies or nothing waits.
    pub stalled: Option<String>,
}

impl Sickness {
    /// The reason health is NOT_SERVING, if it is.
    pub fn verdict(&self) -> Option<&str> {
        self.trainer_stopped.as_deref().or(self.refusing.as_deref()).or(self.stalled.as_deref())
    }
}

/// How often the stall watchdog looks.
const WATCH_EVERY: Duration = Duration::from_secs(1);

/// Marks the learner stalled while batches wait (in the trainer's queue or pending in the
/// core) and no update has applied for `learner.stall_timeout_s`, counted from the later of the
/// last update and the moment batches began to wait (an idle learner is not stalled by the
/// first batch that arrives); clears it when that ends. Runs until the learner's runtime stops.
pub async fn watch_for_stalls(shared: Arc<Shared>) {
    let limit = Duration::from_secs_f64(shared.cfg.learner.stall_timeout_s);
    let mut waiting_since: Option<std::time::Instant> = None;
    loop {
        tokio::time::sleep(WATCH_EVERY).await;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_verdict_names_the_gravest_cause_and_clears_only_when_all_do() {
        let mut s = Sickness::default();
        assert_eq!(s.verdict(), None);
        s.stalled = Some("stalled".into());
        s.refusing = Some("refusing".into());
        assert_eq!(s.verdict(), Some("refusing"));
        s.refusing = None;
        assert_eq!(s.verdict(), Some("stalled"));
        s.trainer_stopped = Some("stopped".into());
        assert_eq!(s.verdict(), Some("stopped"));
    }
}
