//! Where generated proto types meet the domain types of [`crate::trajectory`]: conversion
//! only. `TryFrom` is where shape and value validation lives; the learner adds what needs its
//! state (actor ids, versions, spec hash).

use crate::ids::{ActorId, PolicyVersion};
use crate::proto;
use crate::trajectory::{Batch, EpisodeEnd, EpisodeRecord, MAX_MAGNITUDE};

/// A batch that cannot be used, and exactly why.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BatchError {
    /// A dimension field is zero.
    #[error("`{0}` must be positive")]
    ZeroDim(&'static str),
    /// A packed array has the wrong length for the declared dims.
    #[error(
        "`{field}` has {found} values, expected {expected} for n_steps={n_steps}, num_envs={num_envs}, obs_dim={obs_dim}, act_dim={act_dim}"
    )]
    Length {
        field: &'static str,
        expected: usize,
        found: usize,
        n_steps: usize,
        num_envs: usize,
        obs_dim: usize,
        act_dim: usize,
    },
    /// A value is NaN or infinite.
    #[error("`{field}`[{index}] is not finite ({value})")]
    NonFinite { field: &'static str, index: usize, value: f32 },
    /// A step is flagged both terminated and truncated.
    #[error("step {index} is flagged both terminated and truncated")]
    BothEnds { index: usize },
    /// An episode summary's `ending` is unset or not a known value.
    #[error("episode summary {index} has ending {ending}, expected 1 (terminated), 2 (truncated) or 3 (non_finite)")]
    EpisodeEnd { index: usize, ending: i32 },
    /// A finite value beyond [`MAX_MAGNITUDE`]: no observation, action, log-probability, value
    /// or reward of these tasks comes near it, and one such value would inflate the running
    /// observation or reward statistics for good.
    #[error("`{field}`[{index}] is {value}, beyond the bound of ±{MAX_MAGNITUDE:e}")]
    TooLarge { field: &'static str, index: usize, value: f32 },
    /// More episode summaries than env steps (at most one episode ends per env and step).
    #[error("{found} episode summaries for {max} env steps (at most one episode ends per env and step)")]
    TooManyEpisodes { found: usize, max: usize },
}

impl TryFrom<proto::TrajectoryBatch> for Batch {
    type Error = BatchError;

    fn try_from(m: proto::TrajectoryBatch) -> Result<Self, Self::Error> {
        let (t, e, o, a) = (m.n_steps as usize, m.num_envs as usize, m.obs_dim as usize, m.act_dim as usize);
        for (name, v) in [("n_steps", t), ("num_envs", e), ("obs_dim", o), ("act_dim", a)] {
            if v == 0 {
                return Err(BatchError::ZeroDim(name));
            }
        }
        let n_trunc = m.truncated.iter().filter(|&&x| x).count();
        let check_len = |field: &'static str, found: usize, expected: usize| {
            if found == expected {
                Ok(())
            } else {
                Err(BatchError::Length { field, expected, found, n_steps: t, num_envs: e, obs_dim: o, act_dim: a })
            }
        };
        check_len("observations", m.observations.len(), t * e * o)?;
        check_len("actions", m.actions.len(), t * e * a)?;
        check_len("log_probs", m.log_probs.len(), t * e)?;
        check_len("values", m.values.len(), t * e)?;
        check_len("rewards", m.rewards.len(), t * e)?;
        check_len("terminated", m.terminated.len(), t * e)?;
        check_len("truncated", m.truncated.len(), t * e)?;
        check_len("final_observations", m.final_observations.len(), e * o)?;
        check_len("truncated_observations", m.truncated_observations.len(), n_trunc * o)?;
        for (field, v) in [
            ("observations", &m.observations),
            ("actions", &m.actions),
            ("log_probs", &m.log_probs),
            ("values", &m.values),
            ("rewards", &m.rewards),
            ("final_observations", &m.final_observations),
            ("truncated_observations", &m.truncated_observations),
        ] {
            if let Some((index, &value)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
                return Err(BatchError::NonFinite { field, index, value });
            }
            if let Some((index, &value)) = v.iter().enumerate().find(|(_, x)| x.abs() > MAX_MAGNITUDE) {
                return Err(BatchError::TooLarge { field, index, value });
            }
        }
        if m.episodes.len() > t * e {
            return Err(BatchError::TooManyEpisodes { found: m.episodes.len(), max: t * e });
        }
        if let Some(index) = (0..t * e).find(|&i| m.terminated[i] && m.truncated[i]) {
            return Err(BatchError::BothEnds { index });
        }
        let mut episodes = Vec::with_capacity(m.episodes.len());
        for (index, ep) in m.episodes.into_iter().enumerate() {
            let end = episode_end(ep.ending).ok_or(BatchError::EpisodeEnd { index, ending: ep.ending })?;
            if !ep.episode_return.is_finite() {
                return Err(BatchError::NonFinite {
                    field: "episodes.episode_return",
                    index,
                    value: ep.episode_return,
                });
            }
            episodes.push(EpisodeRecord { length: ep.length, episode_return: ep.episode_return, end });
        }
        Ok(Batch {
            actor_id: ActorId(m.actor_id),
            policy_version: PolicyVersion(m.policy_version),
            spec_hash: m.spec_hash,
            num_envs: e,
            n_steps: t,
            obs_dim: o,
            act_dim: a,
            observations: m.observations,
            actions: m.actions,
            log_probs: m.log_probs,
            values: m.values,
            rewards: m.rewards,
            terminated: m.terminated,
            truncated: m.truncated,
            final_observations: m.final_observations,
            truncated_observations: m.truncated_observations,
            episodes,
            non_finite_steps: m.non_finite_steps,
        })
    }
}

/// The domain end of a wire `ending`; `None` for unset (0) or unknown values.
fn episode_end(ending: i32) -> Option<EpisodeEnd> {
    match proto::EpisodeEnd::try_from(ending).ok()? {
        proto::EpisodeEnd::Unspecified => None,
        proto::EpisodeEnd::Terminated => Some(EpisodeEnd::Terminated),
        proto::EpisodeEnd::Truncated => Some(EpisodeEnd::Truncated),
        proto::EpisodeEnd::NonFinite => Some(EpisodeEnd::NonFinite),
    }
}

impl From<EpisodeEnd> for proto::EpisodeEnd {
    fn from(e: EpisodeEnd) -> Self {
        match e {
            EpisodeEnd::Terminated => proto::EpisodeEnd::Terminated,
            EpisodeEnd::Truncated => proto::EpisodeEnd::Truncated,
            EpisodeEnd::NonFinite => proto::EpisodeEnd::NonFinite,
        }
    }
}

impl From<&crate::spec::EnvSpec> for proto::EnvSpec {
    fn from(s: &crate::spec::EnvSpec) -> Self {
        proto::EnvSpec {
            task: s.task.clone(),
            obs_dim: s.obs_dim() as u32,
            act_dim: s.act_dim() as u32,
            spec_hash: s.hash(),
        }
    }
}

impl From<Batch> for proto::TrajectoryBatch {
    fn from(b: Batch) -> Self {
        proto::TrajectoryBatch {
            actor_id: b.actor_id.0,
            policy_version: b.policy_version.0,
            spec_hash: b.spec_hash,
            num_envs: b.num_envs as u32,
            n_steps: b.n_steps as u32,
            obs_dim: b.obs_dim as u32,
            act_dim: b.act_dim as u32,
            observations: b.observations,
            actions: b.actions,
            log_probs: b.log_probs,
            values: b.values,
            rewards: b.rewards,
            terminated: b.terminated,
            truncated: b.truncated,
            final_observations: b.final_observations,
            truncated_observations: b.truncated_observations,
            episodes: b
                .episodes
                .into_iter()
                .map(|e| proto::EpisodeSummary {
                    length: e.length,
                    episode_return: e.episode_return,
                    ending: proto::EpisodeEnd::from(e.end).into(),
                })
                .collect(),
            non_finite_steps: b.non_finite_steps,
            // Telemetry the actor sets after conversion; not part of the domain batch.
            env_steps_per_second: 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good() -> proto::TrajectoryBatch {
        let (t, e, o, a) = (3usize, 2usize, 4usize, 1usize);
        let mut truncated = vec![false; t * e];
        truncated[3] = true;
        proto::TrajectoryBatch {
            actor_id: 1,
            policy_version: 0,
            spec_hash: 9,
            num_envs: e as u32,
            n_steps: t as u32,
            obs_dim: o as u32,
            act_dim: a as u32,
            observations: vec![0.5; t * e * o],
            actions: vec![0.1; t * e * a],
            log_probs: vec![-1.0; t * e],
            values: vec![0.0; t * e],
            rewards: vec![1.0; t * e],
            terminated: vec![false; t * e],
            truncated,
            final_observations: vec![0.0; e * o],
            truncated_observations: vec![0.0; o],
            episodes: vec![proto::EpisodeSummary {
                length: 7,
                episode_return: 7.0,
                ending: proto::EpisodeEnd::Truncated.into(),
            }],
            non_finite_steps: 0,
            env_steps_per_second: 0.0,
        }
    }

    #[test]
    fn round_trip() {
        let b = Batch::try_from(good()).unwrap();
        assert_eq!(b.steps(), 6);
        assert_eq!(proto::TrajectoryBatch::from(b), good());
    }

    #[test]
    fn each_defect_is_named() {
        let mut m = good();
        m.observations.pop();
        assert!(matches!(Batch::try_from(m), Err(BatchError::Length { field: "observations", .. })));
        let mut m = good();
        m.rewards[2] = f32::NAN;
        assert!(matches!(Batch::try_from(m), Err(BatchError::NonFinite { field: "rewards", index: 2, .. })));
        let mut m = good();
        m.actions[0] = f32::INFINITY;
        assert!(matches!(Batch::try_from(m), Err(BatchError::NonFinite { field: "actions", .. })));
        let mut m = good();
        m.rewards[1] = 1e30;
        assert!(matches!(Batch::try_from(m), Err(BatchError::TooLarge { field: "rewards", index: 1, .. })));
        let mut m = good();
        m.observations[4] = -2e6;
        let e = Batch::try_from(m).unwrap_err();
        assert!(e.to_string().contains("`observations`[4] is -2000000, beyond the bound of ±1e6"), "{e}");
        let mut m = good();
        m.log_probs[0] = -MAX_MAGNITUDE;
        assert!(Batch::try_from(m).is_ok(), "the bound itself passes");
        let mut m = good();
        let one = m.episodes[0];
        m.episodes = vec![one; 7];
        assert_eq!(Batch::try_from(m), Err(BatchError::TooManyEpisodes { found: 7, max: 6 }));
        let mut m = good();
        m.truncated_observations.clear();
        assert!(matches!(Batch::try_from(m), Err(BatchError::Length { field: "truncated_observations", .. })));
        let mut m = good();
        m.terminated[3] = true;
        assert_eq!(Batch::try_from(m), Err(BatchError::BothEnds { index: 3 }));
        for ending in [0, 4, -1] {
            let mut m = good();
            m.episodes[0].ending = ending;
            assert_eq!(Batch::try_from(m), Err(BatchError::EpisodeEnd { index: 0, ending }));
        }
        let mut m = good();
        m.obs_dim = 0;
        assert_eq!(Batch::try_from(m), Err(BatchError::ZeroDim("obs_dim")));
    }
}
