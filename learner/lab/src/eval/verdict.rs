//! Whether a policy beats the walking engine on one task (EXPERIMENTS.md's rule, the demo's
//! verdict): their steps-per-fall intervals are disjoint and the policy still walks at 80 % of
//! the commanded speed.

use super::TaskResult;
use super::rate::Figure;

/// The outcome of comparing a policy with the baseline on one task.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Verdict {
    /// Disjoint intervals, walking: at least `factor`× fewer falls.
    Beats { factor: f64 },
    /// Disjoint intervals, but slower than 80 % of the command.
    TooSlow,
    /// The intervals overlap.
    Overlap,
}

/// Bootstrap resamples of the figures a verdict compares.
const RESAMPLES: usize = 2000;

pub fn verdict(baseline: &TaskResult, policy: &TaskResult) -> Verdict {
    // The policy's pessimistic end (interval low end, or its one-sided bound) against the
    // baseline's optimistic one (a baseline that never fell has no finite ceiling).
    let floor = policy.figure(RESAMPLES).floor();
    let ceiling = match baseline.figure(RESAMPLES) {
        Figure::Estimate { high, .. } => high.unwrap_or(f64::INFINITY),
        Figure::Bound { .. } => f64::INFINITY,
    };
    let walks = policy.walks();
    match (floor > ceiling, walks) {
        (true, true) => Verdict::Beats { factor: floor / ceiling },
        (true, false) => Verdict::TooSlow,
        (false, _) => Verdict::Overlap,
    }
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Verdict::Beats { factor } => write!(
                f,
                "the policy beats the walking engine: at least {factor:.0}× fewer falls, intervals disjoint, still walking"
            ),
            Verdict::TooSlow => {
                f.write_str("the policy falls less but walks slower than 80 % of the command: not a win")
            }
            Verdict::Overlap => f.write_str("no clear win yet: the intervals overlap (train longer with --steps)"),
        }
    }
}
