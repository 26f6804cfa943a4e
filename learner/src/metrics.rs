//! The one metrics schema of a PPO update. [`UpdateRecord`] is what the trainer measures; its
//! column table [`COLUMNS`] names every scalar once for each place it goes: the `progress.csv`
//! header (CleanRL/Baselines names, e.g. `losses/clipfrac`), the monitor's JSON keys and the
//! tracing fields (the proto field names, e.g. `clip_fraction`). The proto message converts to
//! and from the record here, so no reader indexes a row by position or guesses a name.

use pushback_common::proto;
use serde_json::json;

/// Why a batch was dropped instead of trained on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum DropReason {
    /// Its env spec hash differs from the learner's (another build or config).
    SpecMismatch,
    /// It failed validation (shapes, NaN, flags).
    Invalid,
    /// Its actor id is not registered (or was forgotten).
    UnknownActor,
    /// It claims a policy version the learner has not published.
    FutureVersion,
    /// Its message exceeded `learner.max_message_bytes`.
    TooLarge,
    /// The upload stream broke mid-message.
    Transport,
    /// The trainer queue stayed full for `learner.queue_wait_s`.
    QueueFull,
    /// Its policy version lags more than the mode allows.
    Stale,
}

impl DropReason {
    pub const ALL: [DropReason; 8] = [
        DropReason::SpecMismatch,
        DropReason::Invalid,
        DropReason::UnknownActor,
        DropReason::FutureVersion,
        DropReason::TooLarge,
        DropReason::Transport,
        DropReason::QueueFull,
        DropReason::Stale,
    ];

    /// The name on the wire (`DropCount.reason`), in the monitor and in logs.
    pub fn as_str(self) -> &'static str {
        match self {
            DropReason::SpecMismatch => "spec_mismatch",
            DropReason::Invalid => "invalid",
            DropReason::UnknownActor => "unknown_actor",
            DropReason::FutureVersion => "future_version",
            DropReason::TooLarge => "too_large",
            DropReason::Transport => "transport",
            DropReason::QueueFull => "queue_full",
            DropReason::Stale => "stale",
        }
    }
}

impl std::fmt::Display for DropReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Batches dropped so far, by reason.
pub type DropCounts = std::collections::BTreeMap<DropReason, u64>;

/// The wire form of drop counts.
pub fn drop_counts_proto(d: &DropCounts) -> Vec<proto::DropCount> {
    d.iter().map(|(r, &count)| proto::DropCount { reason: r.as_str().into(), count }).collect()
}

/// Everything measured about one PPO update.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct UpdateRecord {
    pub iteration: u64,
    pub timesteps: u64,
    pub policy_version: u64,
    pub episode_length_mean: f64,
    pub episode_length_p50: f64,
    pub episode_length_p95: f64,
    pub reward_mean: f64,
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clip_fraction: f64,
    pub explained_variance: f64,
    /// Global gradient norm before clipping, mean over the update's minibatches.
    pub grad_norm: f64,
    pub learning_rate: f64,
    /// Env steps of this update ÷ wall time since the previous one.
    pub steps_per_second: f64,
    /// Seconds since the learner started.
    pub time_elapsed: f64,
    /// Wall time of the PPO update itself, s.
    pub update_seconds: f64,
    pub connected_actors: u32,
    pub episodes: u64,
    pub policy_lag_min: f64,
    pub policy_lag_mean: f64,
    pub policy_lag_max: f64,
    /// Not every live actor's batch made it into the update (timeout, quorum).
    pub partial: bool,
    /// Trained steps ÷ falls over the last `core::FALL_WINDOW_UPDATES` updates (with no fall,
    /// the window's steps: a lower bound; `falls_window` says which).
    pub steps_per_fall: f64,
    /// Falls in that window.
    pub falls_window: u64,
    pub dropped_batches: DropCounts,
}

/// One scalar of [`UpdateRecord`] and its names.
pub struct Column {
    /// `progress.csv` header.
    pub csv: &'static str,
    /// Monitor JSON key, proto field and tracing field.
    pub key: &'static str,
    pub get: fn(&UpdateRecord) -> f64,
}

macro_rules! columns {
    ($($csv:literal => $field:ident),* $(,)?) => {
        &[$(Column { csv: $csv, key: stringify!($field), get: |r| r.$field as f64 }),*]
    };
}

/// The columns of `progress.csv`, in file order. New columns go at the end, so files written
/// before them still parse by name.
pub const COLUMNS: &[Column] = columns![
    "iteration" => iteration,
    "timesteps" => timesteps,
    "policy_version" => policy_version,
    "eplenmean" => episode_length_mean,
    "eprewmean" => reward_mean,
    "losses/policy_loss" => policy_loss,
    "losses/value_loss" => value_loss,
    "losses/entropy" => entropy,
    "losses/approx_kl" => approx_kl,
    "losses/clipfrac" => clip_fraction,
    "losses/explained_variance" => explained_variance,
    "charts/learning_rate" => learning_rate,
    "charts/sps" => steps_per_second,
    "time_elapsed" => time_elapsed,
    "losses/grad_norm" => grad_norm,
    "charts/update_seconds" => update_seconds,
    "charts/steps_per_fall" => steps_per_fall,
    "charts/falls_window" => falls_window,
];

/// The column whose monitor/proto key is `key` (panics on a typo: keys are constants).
pub fn column(key: &str) -> &'static Column {
    COLUMNS.iter().find(|c| c.key == key).unwrap_or_else(|| panic!("no metrics column `{key}`"))
}

/// The `progress.csv` header.
pub fn csv_header() -> Vec<&'static str> {
    COLUMNS.iter().map(|c| c.csv).collect()
}

impl UpdateRecord {
    /// The `progress.csv` row, in [`COLUMNS`] order (whole numbers print without a fraction).
    pub fn csv_row(&self) -> Vec<String> {
        COLUMNS.iter().map(|c| (c.get)(self).to_string()).collect()
    }

    /// The monitor's JSON object: every column by its key, plus the lag and drop tables.
    pub fn to_json(&self) -> serde_json::Value {
        let mut m: serde_json::Map<String, serde_json::Value> =
            COLUMNS.iter().map(|c| (c.key.to_string(), json_number((c.get)(self)))).collect();
        m.insert("connected_actors".into(), json!(self.connected_actors));
        m.insert("episodes".into(), json!(self.episodes));
        m.insert("episode_length_p50".into(), json!(self.episode_length_p50));
        m.insert("episode_length_p95".into(), json!(self.episode_length_p95));
        m.insert(
            "policy_lag".into(),
            json!({"min": self.policy_lag_min, "mean": self.policy_lag_mean, "max": self.policy_lag_max}),
        );
        m.insert("partial".into(), json!(self.partial));
        let drops: serde_json::Map<String, serde_json::Value> =
            self.dropped_batches.iter().map(|(r, &n)| (r.as_str().to_string(), json!(n))).collect();
        m.insert("dropped_batches".into(), serde_json::Value::Object(drops));
        serde_json::Value::Object(m)
    }

    /// One `info` event with the headline figures, named as in [`COLUMNS`].
    pub fn log(&self) {
        tracing::info!(
            iteration = self.iteration,
            timesteps = self.timesteps,
            policy_version = self.policy_version,
            episode_length_mean = self.episode_length_mean,
            policy_loss = self.policy_loss,
            value_loss = self.value_loss,
            approx_kl = self.approx_kl,
            clip_fraction = self.clip_fraction,
            grad_norm = self.grad_norm,
            steps_per_second = self.steps_per_second,
            partial = self.partial,
            "update"
        );
    }
}

/// Whole numbers as JSON integers (counters read back with `as_u64`), others as floats.
fn json_number(v: f64) -> serde_json::Value {
    if v.fract() == 0.0 && v.abs() < 9.0e15 { json!(v as i64) } else { json!(v) }
}

impl From<&UpdateRecord> for proto::UpdateMetrics {
    fn from(r: &UpdateRecord) -> Self {
        proto::UpdateMetrics {
            iteration: r.iteration,
            timesteps: r.timesteps,
            policy_version: r.policy_version,
            steps_per_second: r.steps_per_second,
            episode_length_mean: r.episode_length_mean,
            episode_length_p50: r.episode_length_p50,
            episode_length_p95: r.episode_length_p95,
            reward_mean: r.reward_mean,
            policy_loss: r.policy_loss,
            value_loss: r.value_loss,
            entropy: r.entropy,
            approx_kl: r.approx_kl,
            clip_fraction: r.clip_fraction,
            explained_variance: r.explained_variance,
            connected_actors: r.connected_actors,
            dropped_batches: drop_counts_proto(&r.dropped_batches),
            policy_lag_min: r.policy_lag_min,
            policy_lag_mean: r.policy_lag_mean,
            policy_lag_max: r.policy_lag_max,
            learning_rate: r.learning_rate,
            episodes: r.episodes,
            partial: r.partial,
            update_seconds: r.update_seconds,
            grad_norm: r.grad_norm,
            time_elapsed: r.time_elapsed,
            steps_per_fall: r.steps_per_fall,
            falls_window: r.falls_window,
        }
    }
}

impl From<&proto::UpdateMetrics> for UpdateRecord {
    /// Drop reasons a newer learner may send that this build does not know are left out.
    fn from(m: &proto::UpdateMetrics) -> Self {
        let dropped_batches = m
            .dropped_batches
            .iter()
            .filter_map(|d| DropReason::ALL.into_iter().find(|r| r.as_str() == d.reason).map(|r| (r, d.count)))
            .collect();
        UpdateRecord {
            iteration: m.iteration,
            timesteps: m.timesteps,
            policy_version: m.policy_version,
            episode_length_mean: m.episode_length_mean,
            episode_length_p50: m.episode_length_p50,
            episode_length_p95: m.episode_length_p95,
            reward_mean: m.reward_mean,
            policy_loss: m.policy_loss,
            value_loss: m.value_loss,
            entropy: m.entropy,
            approx_kl: m.approx_kl,
            clip_fraction: m.clip_fraction,
            explained_variance: m.explained_variance,
            grad_norm: m.grad_norm,
            learning_rate: m.learning_rate,
            steps_per_second: m.steps_per_second,
            time_elapsed: m.time_elapsed,
            update_seconds: m.update_seconds,
            connected_actors: m.connected_actors,
            episodes: m.episodes,
            policy_lag_min: m.policy_lag_min,
            policy_lag_mean: m.policy_lag_mean,
            policy_lag_max: m.policy_lag_max,
            partial: m.partial,
            steps_per_fall: m.steps_per_fall,
            falls_window: m.falls_window,
            dropped_batches,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record() -> UpdateRecord {
        UpdateRecord {
            iteration: 3,
            timesteps: 12_288,
            policy_version: 3,
            episode_length_mean: 101.5,
            clip_fraction: 0.125,
            grad_norm: 0.75,
            steps_per_second: 2048.5,
            partial: true,
            dropped_batches: [(DropReason::Stale, 2), (DropReason::QueueFull, 1)].into_iter().collect(),
            ..Default::default()
        }
    }

    #[test]
    fn names_are_unique_and_rows_match_the_header() {
        let mut csv: Vec<_> = COLUMNS.iter().map(|c| c.csv).collect();
        let mut keys: Vec<_> = COLUMNS.iter().map(|c| c.key).collect();
        csv.sort();
        csv.dedup();
        keys.sort();
        keys.dedup();
        assert_eq!((csv.len(), keys.len()), (COLUMNS.len(), COLUMNS.len()));
        let r = record();
        let row = r.csv_row();
        assert_eq!(row.len(), csv_header().len());
        let cell = |key: &str| &row[COLUMNS.iter().position(|c| c.key == key).unwrap()];
        assert_eq!(cell("iteration"), "3");
        assert_eq!(cell("clip_fraction"), "0.125");
        assert_eq!(cell("episode_length_mean"), "101.5");
        assert_eq!(column("clip_fraction").csv, "losses/clipfrac");
    }

    #[test]
    fn proto_round_trip_and_json_keys() {
        let r = record();
        let back = UpdateRecord::from(&proto::UpdateMetrics::from(&r));
        assert_eq!(back, r);
        let j = r.to_json();
        for c in COLUMNS {
            assert!(j.get(c.key).is_some(), "{} missing from the monitor JSON", c.key);
        }
        assert_eq!(j["dropped_batches"]["stale"], 2);
        assert_eq!(j["grad_norm"], 0.75);
        assert_eq!(j["timesteps"].as_u64(), Some(12_288));
    }

    #[test]
    fn drop_reason_names_are_distinct() {
        let mut names: Vec<_> = DropReason::ALL.iter().map(|r| r.as_str()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), DropReason::ALL.len());
    }
}
