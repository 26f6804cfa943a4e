//! A paired comparison of two evaluations over their streams. Evaluation gives every policy
//! the same pushes (common random numbers): stream k of every run is one env seeded
//! `Seed(seed).derive(task).derive(k)`, so its ball schedule, jitter and reset noise are the
//! same for the baseline and a policy until their robots' paths part. Comparing stream by
//! stream removes the push luck both share, which disjoint intervals cannot.

use serde::{Deserialize, Serialize};

/// The exact two-sided sign test of "the policy falls less than the baseline" over paired
/// streams.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Paired {
    /// Streams where the policy fell fewer times than the baseline, more times, and as often.
    pub wins: u32,
    pub losses: u32,
    pub ties: u32,
    /// Two-sided exact binomial p-value of wins against losses under "no difference" (ties
    /// dropped, as the sign test does).
    pub p_value: f64,
}

impl Paired {
    /// The policy falls less, at the 5 % level.
    pub fn policy_better(&self) -> bool {
        self.wins > self.losses && self.p_value < 0.05
    }

    pub fn cell(&self) -> String {
        format!("{}–{}–{} (p = {})", self.wins, self.ties, self.losses, format_p(self.p_value))
    }
}

fn format_p(p: f64) -> String {
    if p < 1e-4 { format!("{p:.0e}") } else { format!("{p:.4}") }
}

/// The sign test over streams `(steps, falls)` of the baseline and the policy, comparing each
/// pair's fall rates (falls ÷ steps; with equal steps, the falls). Streams of unequal length
/// still pair: stream k starts from the same seed in both, so they share the pushes of the
/// shorter one's span. `None` unless both ran the same number of streams, each of some steps.
pub fn sign_test(baseline: &[(u64, u32)], policy: &[(u64, u32)]) -> Option<Paired> {
    if baseline.is_empty() || baseline.len() != policy.len() || baseline.iter().chain(policy).any(|s| s.0 == 0) {
        return None;
    }
    let (mut wins, mut losses, mut ties) = (0u32, 0u32, 0u32);
    for (b, p) in baseline.iter().zip(policy) {
        // p.falls / p.steps against b.falls / b.steps, exactly in integers.
        let (pr, br) = (u128::from(p.1) * u128::from(b.0), u128::from(b.1) * u128::from(p.0));
        match pr.cmp(&br) {
            std::cmp::Ordering::Less => wins += 1,
            std::cmp::Ordering::Greater => losses += 1,
            std::cmp::Ordering::Equal => ties += 1,
        }
    }
    Some(Paired { wins, losses, ties, p_value: two_sided_binomial(wins.min(losses), wins + losses) })
}

/// P(X ≤ k or X ≥ n − k) for X ~ Binomial(n, ½), capped at 1.
fn two_sided_binomial(k: u32, n: u32) -> f64 {
    if n == 0 {
        return 1.0;
    }
    // Σ_{i ≤ k} C(n, i) / 2ⁿ, in logs.
    let ln_choose = |i: u32| -> f64 { (1..=i).map(|j| f64::from(n - i + j).ln() - f64::from(j).ln()).sum() };
    let tail: f64 = (0..=k).map(|i| (ln_choose(i) - f64::from(n) * std::f64::consts::LN_2).exp()).sum();
    (2.0 * tail).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sign_test_counts_streams_and_gives_exact_p_values() {
        let base = vec![(1000, 5); 16];
        let mut pol = vec![(1000, 1); 16];
        let all = sign_test(&base, &pol).unwrap();
        assert_eq!((all.wins, all.losses, all.ties), (16, 0, 0));
        assert!((all.p_value - 2.0 * 0.5f64.powi(16)).abs() < 1e-15);
        assert!(all.policy_better());
        // 12 wins, 4 losses: p = 2 · Σ_{i≤4} C(16, i) / 2¹⁶ = 2 · 2517 / 65536.
        for p in pol.iter_mut().take(4) {
            p.1 = 9;
        }
        let some = sign_test(&base, &pol).unwrap();
        assert_eq!((some.wins, some.losses), (12, 4));
        assert!((some.p_value - 2.0 * 2517.0 / 65536.0).abs() < 1e-12);
        assert!(!some.policy_better() || some.p_value < 0.05);
        // Ties drop out; an even split is no evidence.
        let tied = sign_test(&[(10, 1), (10, 2), (10, 3)], &[(10, 1), (10, 1), (10, 4)]).unwrap();
        assert_eq!((tied.wins, tied.losses, tied.ties, tied.p_value), (1, 1, 1, 1.0));
        assert!(!tied.policy_better());
        assert_eq!(tied.cell(), "1–1–1 (p = 1.0000)");
    }

    #[test]
    fn unpaired_streams_are_not_compared_and_unequal_ones_compare_rates() {
        assert_eq!(sign_test(&[(10, 1)], &[(10, 1), (10, 0)]), None);
        assert_eq!(sign_test(&[(10, 1)], &[(0, 0)]), None);
        assert_eq!(sign_test(&[], &[]), None);
        // Unequal lengths compare rates: 1 in 10 beats 3 in 20, and 2 in 20 ties 1 in 10.
        let r = sign_test(&[(20, 3), (10, 1)], &[(10, 1), (20, 2)]).unwrap();
        assert_eq!((r.wins, r.ties, r.losses), (1, 1, 0));
    }
}
