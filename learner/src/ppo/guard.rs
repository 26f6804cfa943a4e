//! Finite updates or none (issue #23). One batch whose numbers are finite but absurd (log-probs
//! of −100, a reward of 1e30) used to turn the policy head and its Adam moments into NaN in one
//! update, and the NaN weights were broadcast and checkpointed. An update now checks what it
//! computes and is refused, and rolled back, when a loss term, the gradient norm, a weight or an
//! Adam moment is not finite, or when a minibatch's approximate KL passes [`MAX_MINIBATCH_KL`].

use std::fmt;

/// The approximate KL (k3, nats, a minibatch's mean) above which an update is refused. PPO's
/// clip keeps a healthy update's KL in the hundredths (the usual `target_kl` is 0.01–0.05).
/// A mean of 10 nats takes one row in 256 whose log-prob is about 8 nats above the one it was
/// sampled with (k3 ≈ e^Δ), or many rows far off: a batch whose log-probs are not the policy's
/// own, not learning.
pub const MAX_MINIBATCH_KL: f64 = 10.0;

/// Why an update was refused.
#[derive(Clone, Debug, PartialEq)]
pub enum Refusal {
    /// This quantity became NaN or infinite.
    NonFinite(&'static str),
    /// A minibatch's approximate KL passed [`MAX_MINIBATCH_KL`].
    Kl(f64),
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Refusal::NonFinite(what) => write!(f, "non-finite {what}"),
            Refusal::Kl(kl) => write!(f, "approximate KL {kl:.3e} above the bound of {MAX_MINIBATCH_KL}"),
        }
    }
}

/// A PPO update that did not apply: refused (weights and Adam state are as before it), or
/// failed in candle.
#[derive(Debug)]
pub enum UpdateError {
    Refused(Refusal),
    Failed(candle_core::Error),
}

impl From<candle_core::Error> for UpdateError {
    fn from(e: candle_core::Error) -> Self {
        UpdateError::Failed(e)
    }
}

impl fmt::Display for UpdateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            UpdateError::Refused(r) => write!(f, "update refused and rolled back: {r}"),
            UpdateError::Failed(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for UpdateError {}

/// The first of a minibatch's diagnostics that makes it unusable, if any.
pub fn check_terms(policy_loss: f64, value_loss: f64, approx_kl: f64) -> Option<Refusal> {
    let named = [("policy loss", policy_loss), ("value loss", value_loss), ("approximate KL", approx_kl)];
    if let Some((what, _)) = named.iter().find(|(_, x)| !x.is_finite()) {
        return Some(Refusal::NonFinite(what));
    }
    (approx_kl > MAX_MINIBATCH_KL).then_some(Refusal::Kl(approx_kl))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn terms_are_refused_for_nan_infinity_and_a_runaway_kl_only() {
        assert_eq!(check_terms(0.1, 0.5, 0.01), None);
        assert_eq!(check_terms(f64::NAN, 0.5, 0.01), Some(Refusal::NonFinite("policy loss")));
        assert_eq!(check_terms(0.1, f64::INFINITY, 0.01), Some(Refusal::NonFinite("value loss")));
        assert_eq!(check_terms(0.1, 0.5, 11.0), Some(Refusal::Kl(11.0)));
        assert_eq!(check_terms(0.1, 0.5, MAX_MINIBATCH_KL), None, "the bound itself passes");
    }
}
