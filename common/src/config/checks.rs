//! The rules every section's `validate` is written in: each names the field it checks (the
//! section's path, e.g. `env.ras.push`, plus the key) and refuses NaN and infinities, so no
//! setting can turn into a NaN or an endless loop far from where it was written.

use super::ConfigError;

/// The field under checks: `at` is the section's path (empty for the top level).
pub(super) fn field(at: &str, key: &str) -> String {
    if at.is_empty() { key.to_string() } else { format!("{at}.{key}") }
}

fn refuse(at: &str, key: &str, reason: String) -> Result<(), ConfigError> {
    Err(ConfigError { field: field(at, key), reason })
}

/// Finite and greater than zero.
pub(super) fn positive(at: &str, key: &str, x: f64) -> Result<(), ConfigError> {
    if x.is_finite() && x > 0.0 { Ok(()) } else { refuse(at, key, format!("is {x}, it must be finite and positive")) }
}

/// Finite and not negative.
pub(super) fn non_negative(at: &str, key: &str, x: f64) -> Result<(), ConfigError> {
    if x.is_finite() && x >= 0.0 {
        Ok(())
    } else {
        refuse(at, key, format!("is {x}, it must be finite and at least 0"))
    }
}

/// Finite (any sign).
pub(super) fn finite(at: &str, key: &str, x: f64) -> Result<(), ConfigError> {
    if x.is_finite() { Ok(()) } else { refuse(at, key, format!("is {x}, it must be finite")) }
}

/// In `[lo, hi]` (and so finite).
pub(super) fn within(at: &str, key: &str, x: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
    if (lo..=hi).contains(&x) { Ok(()) } else { refuse(at, key, format!("is {x}, it must be in [{lo}, {hi}]")) }
}

/// A count of at least one.
pub(super) fn at_least_one(at: &str, key: &str, n: u64) -> Result<(), ConfigError> {
    if n >= 1 { Ok(()) } else { refuse(at, key, "is 0, it must be at least 1".into()) }
}

/// A `[min, max]` range of finite numbers with min ≤ max.
pub(super) fn range(at: &str, key: &str, r: [f32; 2]) -> Result<(), ConfigError> {
    if r.iter().all(|x| x.is_finite()) && r[0] <= r[1] {
        Ok(())
    } else {
        refuse(at, key, format!("is [{}, {}], it must be finite with min <= max", r[0], r[1]))
    }
}

/// A physics step that divides the control step a whole number of times (the envs step
/// `round(control_dt / physics_dt)` times per control step, so anything else would simulate
/// another duration than the one the controller and the reward assume).
pub(super) fn steps_divide(at: &str, physics_dt: f32, control_dt: f32) -> Result<(), ConfigError> {
    positive(at, "physics_dt", physics_dt.into())?;
    positive(at, "control_dt", control_dt.into())?;
    let ratio = f64::from(control_dt) / f64::from(physics_dt);
    let whole = ratio.round();
    if !(1.0..=1000.0).contains(&whole) || (ratio - whole).abs() > 1e-3 * whole {
        return refuse(
            at,
            "physics_dt",
            format!("is {physics_dt} s, it must divide control_dt ({control_dt} s) into 1 to 1000 whole physics steps"),
        );
    }
    Ok(())
}

/// Bytes a policy's weights take on the wire for `hidden` units, with the observation and
/// action sizes at their largest ([`MAX_OBS_DIM`], [`MAX_ACT_DIM`]): two hidden layers per
/// head, f32s, and a margin for names, shapes and the observation statistics.
pub(super) fn weights_bytes(hidden: u64) -> u64 {
    let (o, a, h) = (MAX_OBS_DIM as u64, MAX_ACT_DIM as u64, hidden);
    let actor = o * h + h + h * h + h + h * a + a + a;
    let critic = o * h + h + h * h + h + h + 1;
    4 * (actor + critic) + 4 * 4 * o + 64 * 1024
}

/// The largest observation any task has (the humanoid's is 39); `env` tests hold every task to it.
pub const MAX_OBS_DIM: usize = 64;
/// The largest action any task has (the hip strategy's is 10); `env` tests hold every task to it.
pub const MAX_ACT_DIM: usize = 16;
