//! Async rollout grants: which live actors may start a rollout under the next version.
//!
//! Past `ppo.min_rollout_steps` the split rollout no longer shrinks with the fleet, so every
//! version N live actors offer N batches (up to `async_rollouts_per_version` each) while an
//! update takes `batch_steps`: at 256 actors of 4 envs sixteen times too many, and decoding the
//! surplus only to drop it as stale took the learner's second core (docs/scaling.md). With
//! grants on (`async_grant_wait_ms` > 0) each version names just enough actors, in rotation
//! by id, for one update; the others wait for the next version. An actor never waits longer
//! than the wait limit, so granted actors that died cannot stall the run.

use crate::core::LiveActor;
use pushback_common::ids::{ActorId, PolicyVersion};
use std::collections::BTreeSet;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The granted set of the current version, and where the rotation goes on.
#[derive(Debug, Default)]
pub struct Grants {
    /// The last actor granted; the next version starts past it.
    cursor: Option<ActorId>,
}

impl Grants {
    /// The actors granted under the next version (`None`: all of them). `live` is in id order
    /// (the registry's). Taken from just past the cursor, wrapping, until their batches of
    /// `rollout_steps` per env make `batch_steps`.
    pub fn next(
        &mut self,
        live: &[LiveActor],
        rollout_steps: usize,
        batch_steps: usize,
    ) -> Option<Arc<BTreeSet<ActorId>>> {
        let all: usize = live.iter().map(|a| a.num_envs * rollout_steps).sum();
        if all <= batch_steps || live.is_empty() {
            self.cursor = None;
            return None;
        }
        let start = self.cursor.map_or(0, |c| live.iter().position(|a| a.id > c).unwrap_or(0));
        let mut granted = BTreeSet::new();
        let mut steps = 0;
        for a in live.iter().cycle().skip(start).take(live.len()) {
            granted.insert(a.id);
            self.cursor = Some(a.id);
            steps += a.num_envs * rollout_steps;
            if steps >= batch_steps {
                break;
            }
        }
        Some(Arc::new(granted))
    }
}

/// What one actor's weight stream last sent it.
#[derive(Clone, Copy, Debug)]
pub struct Told {
    pub version: PolicyVersion,
    pub at: Instant,
    pub granted: bool,
}

/// Whether a weight stream sends a version now or holds it back.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Announce {
    Now,
    /// Hold it; send the newest version then (`None`: at the next change).
    Hold(Option<Instant>),
}

/// How often an actor that stays ungranted is told of newer versions: half its grant wait, so
/// a live learner restarts the wait before it runs out. At 256 actors telling each one of
/// every version was 256 announcements an update, ~16 of them grants (docs/scaling.md).
pub fn quiet_interval(grant_wait_ms: u32) -> Duration {
    Duration::from_millis(u64::from(grant_wait_ms) / 2)
}

/// When an actor hears of `version` (`granted`: it may roll out under it; training's end
/// counts as granted): grants, the first announcement and the one after a grant go now; an
/// actor already told it is not granted hears of newer versions at most every `quiet`.
pub fn announce(told: Option<Told>, version: PolicyVersion, granted: bool, quiet: Duration, now: Instant) -> Announce {
    match told {
        _ if granted => Announce::Now,
        None => Announce::Now,
        Some(t) if t.granted => Announce::Now,
        Some(t) if t.version >= version => Announce::Hold(None),
        Some(t) if now >= t.at + quiet => Announce::Now,
        Some(t) => Announce::Hold(Some(t.at + quiet)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_ungranted_actor_hears_of_new_versions_at_most_every_quiet_interval() {
        let (t0, quiet) = (Instant::now(), quiet_interval(1000));
        assert_eq!(quiet, Duration::from_millis(500));
        let v = PolicyVersion;
        let told =
            |version, ms, granted| Some(Told { version: v(version), at: t0 + Duration::from_millis(ms), granted });
        let at = |ms| t0 + Duration::from_millis(ms);
        assert_eq!(announce(None, v(3), false, quiet, t0), Announce::Now, "the first announcement");
        assert_eq!(announce(told(3, 0, false), v(4), true, quiet, at(1)), Announce::Now, "a grant");
        assert_eq!(announce(told(3, 0, true), v(4), false, quiet, at(1)), Announce::Now, "the one after a grant");
        assert_eq!(announce(told(3, 0, false), v(4), false, quiet, at(100)), Announce::Hold(Some(at(500))));
        assert_eq!(announce(told(3, 0, false), v(9), false, quiet, at(500)), Announce::Now, "quiet is over");
        assert_eq!(announce(told(4, 0, false), v(4), false, quiet, at(900)), Announce::Hold(None), "told already");
    }

    fn fleet(ids: &[u64], envs: usize) -> Vec<LiveActor> {
        ids.iter().map(|&i| LiveActor { id: ActorId(i), num_envs: envs }).collect()
    }

    fn ids(g: &Option<Arc<BTreeSet<ActorId>>>) -> Vec<u64> {
        g.as_ref().expect("a granted set").iter().map(|a| a.0).collect()
    }

    #[test]
    fn a_fleet_that_makes_one_update_is_granted_whole() {
        let mut g = Grants::default();
        // 4 actors × 4 envs × 64 steps = 1,024 steps, the update's size: everyone.
        assert_eq!(g.next(&fleet(&[1, 2, 3, 4], 4), 64, 1024), None);
        assert_eq!(g.next(&[], 64, 1024), None);
    }

    #[test]
    fn grants_rotate_over_the_fleet_and_cover_one_update() {
        let mut g = Grants::default();
        let live = fleet(&[3, 5, 8, 9, 12], 4);
        // 256 steps an actor, 512 an update: two actors a version, in id order, wrapping.
        let seen: Vec<Vec<u64>> = (0..4).map(|_| ids(&g.next(&live, 64, 512))).collect();
        assert_eq!(seen, vec![vec![3, 5], vec![8, 9], vec![3, 12], vec![5, 8]]);
        // The cursor's actor left: the rotation goes on past its id.
        let fewer = fleet(&[3, 5, 9, 12], 4);
        assert_eq!(ids(&g.next(&fewer, 64, 512)), vec![9, 12]);
        // Actors of different sizes: granted until their steps reach the update.
        let mut g = Grants::default();
        let mixed = vec![
            LiveActor { id: ActorId(1), num_envs: 1 },
            LiveActor { id: ActorId(2), num_envs: 1 },
            LiveActor { id: ActorId(3), num_envs: 8 },
        ];
        assert_eq!(ids(&g.next(&mixed, 64, 512)), vec![1, 2, 3]);
        assert_eq!(g.next(&mixed, 64, 1000), None, "the whole fleet is 640 steps");
    }
}
