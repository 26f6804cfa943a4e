//! Whether a policy beats the walking engine on one task (EXPERIMENTS.md's rule, the demo's
//! verdict): their steps-per-fall intervals are disjoint and the policy still walks at 80 % of
//! the commanded speed.

use super::TaskResult;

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

pub fn verdict(baseline: &TaskResult, policy: &TaskResult) -> Verdict {
    let p = &policy.steps_per_fall;
    let floor = p.value.map_or_else(|| p.floor(), |_| p.low);
    let ceiling = baseline.steps_per_fall.high.unwrap_or(f64::INFINITY);
    let walks = policy.walking_speed >= 0.8 * policy.commanded_speed;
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
