//! Async mode's update size on a learner faster than its rollouts arrive.
//!
//! A batch granted under version v reaches the learner a rollout later and must train within
//! `max_policy_lag` updates of v. When updates are much shorter than that delivery time, the
//! lag bound, not the learner, caps throughput at about L · `batch_steps` ÷ delivery: on a
//! 2-core machine whose 4,096-step update took 26 ms against 85-ms rollouts, two threads
//! trained half their cap (docs/experiments/scaling/journal.md, "24 December, morning"). A learner that trains
//! r steps per second of update time and is kept busy publishes r ÷ U versions a second at
//! updates of U steps, so r × delivery ÷ U pass during one delivery; an update that waits for
//! `r × delivery ÷ (L − 1)` steps keeps that to L − 1. (The rate reached over wall time
//! would not do: a learner held back by the lag reaches only what the waves deliver, and the
//! rule would never grow.) Stale batches lower the size again ([`Pace`]).

use std::collections::VecDeque;
use std::time::Instant;

/// Steps an async update waits for. `offered`: the steps one version's rollouts from the whole
/// live fleet would make when the learner grants (None: it does not, the fleet makes one update
/// or less, or grants are off), so a small fleet keeps `batch_steps` and its learning as
/// configured. `rate`: env steps an update trains per second of its own time; `delivery`:
/// seconds from a version's publication to its batches' arrival. Never below `batch_steps`,
/// never above `growth` × it nor `offered` (the trainer passes the fleet's offer less its
/// largest actor's, so one actor always stays ungranted).
pub fn update_steps(
    batch_steps: usize,
    growth: u32,
    max_policy_lag: u64,
    offered: Option<usize>,
    rate: f64,
    delivery: f64,
) -> usize {
    let Some(offered) = offered else { return batch_steps };
    let measured = rate.is_finite() && rate > 0.0 && delivery.is_finite() && delivery > 0.0;
    if growth <= 1 || !measured {
        return batch_steps;
    }
    let passes = max_policy_lag.saturating_sub(1).max(1) as f64;
    let wanted = (rate * delivery / passes).ceil().min(usize::MAX as f64) as usize;
    let cap = batch_steps.saturating_mul(growth as usize).min(offered).max(batch_steps);
    wanted.clamp(batch_steps, cap)
}

/// The trainer's measurements for [`update_steps`]: when each recent version was published,
/// the delivery times of the batches taken since the last update, and smoothed figures; and
/// a ceiling that stale batches lower. Granting a grown update keeps more actors rolling out,
/// and a grantee still busy with an earlier rollout delivers late: when that made batches
/// stale, one learner thread grew to 4× and dropped nearly half of what arrived
/// (docs/scaling.md). The ceiling falls by a fifth after an update whose batches were stale
/// (more than [`STALE_BRAKE`] of those taken) and rises by a tenth after one without.
#[derive(Debug, Default)]
pub struct Pace {
    published: VecDeque<(u64, Instant)>,
    deliveries: Vec<f64>,
    /// Batches taken since the last update, and how many of them were stale.
    taken: usize,
    stale: usize,
    /// Smoothed steps trained per second of update time, and seconds of delivery.
    pub rate: Option<f64>,
    pub delivery: Option<f64>,
    /// The most steps the next update may wait for (None: not lowered yet).
    ceiling: Option<usize>,
    /// The last update's batches were stale past [`STALE_BRAKE`].
    braked: bool,
}

/// The share of stale batches among those taken between two updates that lowers the ceiling.
pub const STALE_BRAKE: f64 = 0.02;

/// Versions remembered: well past any lag a batch may be trained at.
const REMEMBERED: usize = 64;
/// Weight of the newest update in the smoothed figures.
const SMOOTHING: f64 = 0.3;

fn smooth(old: Option<f64>, new: f64) -> Option<f64> {
    if !new.is_finite() {
        return old;
    }
    Some(old.map_or(new, |o| o + SMOOTHING * (new - o)))
}

impl Pace {
    pub fn published(&mut self, version: u64, at: Instant) {
        if self.published.len() == REMEMBERED {
            self.published.pop_front();
        }
        self.published.push_back((version, at));
    }

    /// A batch of `version` arrived at `at`; `stale`: too old to train.
    pub fn arrived(&mut self, version: u64, at: Instant, stale: bool) {
        self.taken += 1;
        self.stale += usize::from(stale);
        if let Some((_, t)) = self.published.iter().rev().find(|(v, _)| *v == version) {
            self.deliveries.push(at.saturating_duration_since(*t).as_secs_f64());
        }
    }

    /// After an update of `steps` that took `seconds`: folds its rate and the median delivery
    /// of the batches since the last update into the smoothed figures.
    pub fn updated(&mut self, steps: usize, seconds: f64) {
        self.braked = self.taken > 0 && self.stale as f64 > STALE_BRAKE * self.taken as f64;
        (self.taken, self.stale) = (0, 0);
        if seconds > 0.0 {
            self.rate = smooth(self.rate, steps as f64 / seconds);
        }
        if !self.deliveries.is_empty() {
            self.deliveries.sort_by(f64::total_cmp);
            let median = self.deliveries[self.deliveries.len() / 2];
            self.delivery = smooth(self.delivery, median);
            self.deliveries.clear();
        }
    }

    /// The next update's size: [`update_steps`] of the smoothed figures, under the ceiling,
    /// which moves with this update's stale batches (`current`: the size it waited for).
    pub fn next_size(
        &mut self,
        current: usize,
        batch_steps: usize,
        growth: u32,
        max_policy_lag: u64,
        offered: Option<usize>,
    ) -> usize {
        let (rate, delivery) = (self.rate.unwrap_or(f64::NAN), self.delivery.unwrap_or(f64::NAN));
        let target = update_steps(batch_steps, growth, max_policy_lag, offered, rate, delivery);
        let cap = batch_steps.saturating_mul(growth.max(1) as usize);
        let ceiling = match (self.braked, self.ceiling) {
            (true, _) => current * 4 / 5,
            (false, Some(c)) => c.saturating_add((c / 10).max(1)),
            (false, None) => cap,
        };
        let ceiling = ceiling.clamp(batch_steps, cap);
        self.ceiling = Some(ceiling);
        target.min(ceiling)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_fast_learner_waits_for_enough_steps_that_a_rollout_spans_fewer_than_the_lag_bound() {
        // 150k steps/s trained, 125-ms deliveries, lag 3: 150k × 0.125 / 2 = 9,375.
        assert_eq!(update_steps(4096, 4, 3, Some(32_768), 150_000.0, 0.125), 9375);
        // Capped by growth, and by what the fleet offers a version.
        assert_eq!(update_steps(4096, 4, 3, Some(1_000_000), 1e7, 0.125), 16_384);
        assert_eq!(update_steps(4096, 4, 3, Some(5_000), 1e7, 0.125), 5_000);
        // A slow learner (an update as long as a rollout) keeps the configured size.
        assert_eq!(update_steps(4096, 4, 3, Some(32_768), 50_000.0, 0.125), 4096);
        // Lag 1 or 0 leaves no pass to spare: one update a delivery.
        assert_eq!(update_steps(4096, 4, 1, Some(32_768), 100_000.0, 0.125), 12_500);
        assert_eq!(update_steps(4096, 4, 0, Some(32_768), 100_000.0, 0.125), 12_500);
    }

    #[test]
    fn a_small_fleet_unmeasured_figures_or_growth_one_keep_batch_steps() {
        assert_eq!(update_steps(4096, 4, 3, None, 150_000.0, 0.09), 4096, "not granted");
        assert_eq!(update_steps(4096, 1, 3, Some(32_768), 150_000.0, 0.09), 4096, "growth 1");
        for (rate, delivery) in [(f64::NAN, 0.09), (150_000.0, 0.0), (150_000.0, f64::INFINITY), (-1.0, 0.1)] {
            assert_eq!(update_steps(4096, 4, 3, Some(32_768), rate, delivery), 4096, "{rate} {delivery}");
        }
        // A fleet offering less than batch_steps never shrinks the update.
        assert_eq!(update_steps(4096, 4, 3, Some(1_000), 1e7, 1.0), 4096);
    }

    #[test]
    fn pace_measures_delivery_from_publication_and_smooths_it() {
        let t0 = Instant::now();
        let at = |ms| t0 + Duration::from_millis(ms);
        let mut p = Pace::default();
        p.published(1, at(0));
        p.published(2, at(100));
        p.arrived(1, at(80), false);
        p.arrived(1, at(90), false);
        p.arrived(2, at(190), false);
        p.arrived(7, at(190), false); // never published here: not measured
        p.updated(4096, 0.04);
        assert_eq!(p.delivery, Some(0.09), "the median of 80, 90 and 90 ms");
        assert_eq!(p.rate, Some(4096.0 / 0.04));
        // The next update's figures move the smoothed ones by 0.3 of the difference.
        p.arrived(2, at(300), false);
        p.updated(4096, 0.08);
        assert!((p.delivery.unwrap() - (0.09 + 0.3 * (0.2 - 0.09))).abs() < 1e-12);
        assert!((p.rate.unwrap() - (102_400.0 + 0.3 * (51_200.0 - 102_400.0))).abs() < 1e-6);
        // An update with no arrivals leaves the delivery as it was.
        let d = p.delivery;
        p.updated(4096, 0.04);
        assert_eq!(p.delivery, d);
    }

    #[test]
    fn stale_batches_lower_the_ceiling_and_clean_updates_raise_it_again() {
        let t0 = Instant::now();
        let mut p = Pace::default();
        p.published(1, t0);
        // 150k steps/s and 250-ms deliveries want 18,750 steps: the 4 × 4,096 cap.
        let arrive = |p: &mut Pace, stale: usize| {
            for k in 0..50 {
                p.arrived(1, t0 + std::time::Duration::from_millis(250), k < stale);
            }
        };
        arrive(&mut p, 0);
        p.updated(15_000, 0.1);
        assert_eq!(p.next_size(4096, 4096, 4, 3, Some(100_000)), 16_384);
        // 2 of 50 stale (4 %): a fifth off the size it waited for.
        arrive(&mut p, 2);
        p.updated(15_000, 0.1);
        assert_eq!(p.next_size(16_384, 4096, 4, 3, Some(100_000)), 13_107);
        // 1 of 50 (2 %) is not past the brake: the ceiling rises by a tenth.
        arrive(&mut p, 1);
        p.updated(15_000, 0.1);
        assert_eq!(p.next_size(13_107, 4096, 4, 3, Some(100_000)), 14_417);
        // Never below batch_steps, however often braked.
        for _ in 0..20 {
            arrive(&mut p, 50);
            p.updated(4096, 0.1);
            assert!(p.next_size(4096, 4096, 4, 3, Some(100_000)) >= 4096);
        }
    }
}
