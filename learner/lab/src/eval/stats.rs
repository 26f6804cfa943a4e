//! The statistics of an evaluation: steps per fall with a bootstrap interval over streams, and
//! a mean with its percentile-bootstrap interval.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Steps per fall (all steps ÷ falls) with a 95% bootstrap interval over independent streams:
/// unlike the mean length of ended episodes it does not depend on how the budget is cut into
/// streams, and long survivors count fully.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepsPerFall {
    pub steps: u64,
    pub falls: u64,
    /// Σ steps ÷ Σ falls (`None` without a fall).
    pub value: Option<f64>,
    /// The interval's ends; `high` is `None` (unbounded) when resamples without a fall reach
    /// the 97.5th percentile.
    pub low: f64,
    pub high: Option<f64>,
    /// Without a fall: a 95% lower bound, steps ÷ 3 (the rule of three: zero events in n
    /// trials bound the rate below 3/n).
    pub lower_bound: Option<f64>,
}

impl StepsPerFall {
    /// The interval's lower end, or the lower bound when nothing fell.
    pub fn floor(&self) -> f64 {
        self.lower_bound.unwrap_or(self.low)
    }
}

pub fn steps_per_fall(streams: &[(u64, u32)], resamples: usize, seed: u64) -> StepsPerFall {
    let steps: u64 = streams.iter().map(|s| s.0).sum();
    let falls: u64 = streams.iter().map(|s| u64::from(s.1)).sum();
    if falls == 0 || streams.is_empty() {
        let bound = steps as f64 / 3.0;
        return StepsPerFall { steps, falls, value: None, low: bound, high: None, lower_bound: Some(bound) };
    }
    let units: Vec<(u64, u64)> = streams.iter().map(|s| (s.0, u64::from(s.1))).collect();
    let draws = super::rate::resampled_ratios(&units, resamples, seed);
    let at = |q: f64| draws[((q * (draws.len() - 1) as f64).round() as usize).min(draws.len() - 1)];
    let high = Some(at(0.975)).filter(|h| h.is_finite());
    StepsPerFall { steps, falls, value: Some(steps as f64 / falls as f64), low: at(0.025), high, lower_bound: None }
}

/// A mean with its 95% percentile-bootstrap interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeanCi {
    pub mean: f64,
    pub low: f64,
    pub high: f64,
}

/// The mean of `xs` and the 2.5th/97.5th percentiles of `resamples` bootstrap means (seeded).
/// `None` for an empty sample.
pub fn bootstrap_mean_ci(xs: &[f64], resamples: usize, seed: u64) -> Option<MeanCi> {
    if xs.is_empty() {
        return None;
    }
    let n = xs.len();
    let mean = xs.iter().sum::<f64>() / n as f64;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut means: Vec<f64> =
        (0..resamples.max(1)).map(|_| (0..n).map(|_| xs[rng.random_range(0..n)]).sum::<f64>() / n as f64).collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * (means.len() - 1) as f64).round() as usize).min(means.len() - 1)];
    Some(MeanCi { mean, low: at(0.025), high: at(0.975) })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 95% interval of an exponential sample's mean covers the true mean in 93–97% of trials.
    #[test]
    fn bootstrap_interval_covers_the_true_mean_about_95_percent_of_the_time() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let trials = 1000;
        let mut covered = 0;
        for t in 0..trials {
            // Mean 1 000 (like episode lengths), 200 samples.
            let xs: Vec<f64> = (0..200).map(|_| -1000.0 * (1.0 - rng.random::<f64>()).ln()).collect();
            let ci = bootstrap_mean_ci(&xs, 2000, t).unwrap();
            assert!(ci.low <= ci.mean && ci.mean <= ci.high);
            if ci.low <= 1000.0 && 1000.0 <= ci.high {
                covered += 1;
            }
        }
        let rate = covered as f64 / trials as f64;
        assert!((0.93..=0.97).contains(&rate), "coverage {rate}");
    }

    #[test]
    fn steps_per_fall_pools_streams_and_bounds_a_policy_that_never_falls() {
        let streams = vec![(1000, 2), (1000, 3), (1000, 5)];
        let s = steps_per_fall(&streams, 500, 1);
        assert_eq!(s.value, Some(300.0));
        assert!(s.low <= 300.0 && 300.0 <= s.high.unwrap(), "{s:?}");
        let none = steps_per_fall(&[(5000, 0), (5000, 0)], 500, 1);
        assert_eq!((none.value, none.lower_bound), (None, Some(10_000.0 / 3.0)));
        assert_eq!(none.floor(), 10_000.0 / 3.0);
        // One stream with all the falls: some resamples see none, so the interval is open above.
        let rare = steps_per_fall(&[(1000, 1), (1000, 0), (1000, 0), (1000, 0)], 500, 1);
        assert_eq!(rare.value, Some(4000.0));
        assert_eq!(rare.high, None);
    }

    #[test]
    fn empty_samples_have_no_interval_and_one_sample_is_its_own() {
        assert_eq!(bootstrap_mean_ci(&[], 100, 1), None);
        assert_eq!(bootstrap_mean_ci(&[5.0], 100, 1), Some(MeanCi { mean: 5.0, low: 5.0, high: 5.0 }));
    }
}
