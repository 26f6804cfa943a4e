//! What gRPC health says (issue #23): NOT_SERVING while any cause below holds, with the reason
//! logged when it starts (`crate::watchdog` watches for stalls). Health used to be set SERVING
//! once at start, whether the trainer had died, stalled or was refusing every update.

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
