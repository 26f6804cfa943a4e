//! Which batches the learner takes: the rules a batch that decoded and passed the wire's
//! validation must still pass against the learner's state (its spec, the actor's registration,
//! the rollout length published with the batch's version, the newest published version). Pure: the service looks the state
//! up, counts the refusal and turns it into a `Status`.

use crate::metrics::DropReason;
use pushback_common::ids::ActorId;
use pushback_common::spec::EnvSpec;
use pushback_common::trajectory::Batch;

/// The learner's side of the rules, read when the batch arrives.
pub struct Admission<'a> {
    pub spec: &'a EnvSpec,
    pub spec_hash: u64,
    /// The rollout length this batch must have (`None`: any: a sync batch of an older version,
    /// which the trainer drops as stale whatever its length).
    pub rollout_steps: Option<usize>,
    /// The newest published policy version.
    pub current_version: u64,
    /// The envs the batch's actor registered with (`None`: not registered).
    pub registered_envs: Option<usize>,
}

/// Why a batch was refused; its `Display` is the sentence the sender gets.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// Another build or config: the env spec hashes differ.
    #[error("batch spec hash {got:#018x} differs from the learner's {want:#018x} (task {task})")]
    SpecMismatch { got: u64, want: u64, task: String },
    /// Observation or action width differs from the task's.
    #[error("batch has obs_dim {obs} and act_dim {act}, the task {task} has {want_obs} and {want_act}")]
    Dims { obs: usize, act: usize, task: String, want_obs: usize, want_act: usize },
    /// The actor id is unknown (the learner may have restarted).
    #[error("{0} is not registered (the learner may have restarted); register again")]
    UnknownActor(ActorId),
    /// The batch's env count differs from the registration's.
    #[error("batch has num_envs {got}, {actor} registered with {want}")]
    Envs { got: usize, actor: ActorId, want: usize },
    /// The rollout length differs from the one published with the batch's policy version.
    #[error("batch has n_steps {got}, batches of policy version {version} have {want}")]
    Steps { got: usize, version: u64, want: usize },
    /// It claims a version the learner never published.
    #[error("batch claims policy version {got} but the newest is {newest}")]
    FutureVersion { got: u64, newest: u64 },
}

impl Refusal {
    /// How the refusal is counted.
    pub fn reason(&self) -> DropReason {
        match self {
            Refusal::SpecMismatch { .. } => DropReason::SpecMismatch,
            Refusal::Dims { .. } | Refusal::Envs { .. } | Refusal::Steps { .. } => DropReason::Invalid,
            Refusal::UnknownActor(_) => DropReason::UnknownActor,
            Refusal::FutureVersion { .. } => DropReason::FutureVersion,
        }
    }

    /// True when the batch is well formed but the learner's state refuses it (gRPC
    /// FAILED_PRECONDITION); false when the batch itself is wrong (INVALID_ARGUMENT).
    pub fn is_precondition(&self) -> bool {
        matches!(self, Refusal::SpecMismatch { .. } | Refusal::UnknownActor(_) | Refusal::FutureVersion { .. })
    }
}

/// The first rule `batch` breaks, in a fixed order: spec, shapes, registration, envs, rollout
/// length, version.
pub fn admit(batch: &Batch, a: &Admission) -> Result<(), Refusal> {
    let task = || a.spec.task.clone();
    if batch.spec_hash != a.spec_hash {
        return Err(Refusal::SpecMismatch { got: batch.spec_hash, want: a.spec_hash, task: task() });
    }
    if batch.obs_dim != a.spec.obs_dim() || batch.act_dim != a.spec.act_dim() {
        return Err(Refusal::Dims {
            obs: batch.obs_dim,
            act: batch.act_dim,
            task: task(),
            want_obs: a.spec.obs_dim(),
            want_act: a.spec.act_dim(),
        });
    }
    let Some(envs) = a.registered_envs else {
        return Err(Refusal::UnknownActor(batch.actor_id));
    };
    if batch.num_envs != envs {
        return Err(Refusal::Envs { got: batch.num_envs, actor: batch.actor_id, want: envs });
    }
    if let Some(want) = a.rollout_steps
        && batch.n_steps != want
    {
        return Err(Refusal::Steps { got: batch.n_steps, version: batch.policy_version.0, want });
    }
    if batch.policy_version.0 > a.current_version {
        return Err(Refusal::FutureVersion { got: batch.policy_version.0, newest: a.current_version });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use pushback_common::config::EnvConfig;
    use pushback_common::env::spec_for;
    use pushback_common::ids::PolicyVersion;
    use pushback_common::task::Task;
    use pushback_common::trajectory::BatchShape;

    fn setup() -> (EnvSpec, Batch) {
        let spec = spec_for(Task::Cartpole, &EnvConfig::default());
        let shape = BatchShape { n_steps: 16, num_envs: 2, obs_dim: spec.obs_dim(), act_dim: spec.act_dim() };
        let b = Batch::synthetic(ActorId(7), PolicyVersion(3), spec.hash(), shape);
        (spec, b)
    }

    fn admission(spec: &EnvSpec) -> Admission<'_> {
        Admission {
            spec,
            spec_hash: spec.hash(),
            rollout_steps: Some(16),
            current_version: 3,
            registered_envs: Some(2),
        }
    }

    #[test]
    fn a_batch_that_fits_is_admitted() {
        let (spec, b) = setup();
        assert_eq!(admit(&b, &admission(&spec)), Ok(()));
    }

    #[test]
    fn each_rule_refuses_with_its_reason_and_code() {
        let (spec, b) = setup();
        let refuse = |b: &Batch, a: &Admission| admit(b, a).expect_err("refused");

        let mut other = b.clone();
        other.spec_hash ^= 1;
        let r = refuse(&other, &admission(&spec));
        assert_eq!((r.reason(), r.is_precondition()), (DropReason::SpecMismatch, true));
        assert!(r.to_string().contains("spec hash"), "{r}");

        let mut wide = b.clone();
        wide.obs_dim += 1;
        let r = refuse(&wide, &admission(&spec));
        assert_eq!((r.reason(), r.is_precondition()), (DropReason::Invalid, false));
        assert!(r.to_string().contains("obs_dim"), "{r}");

        let r = refuse(&b, &Admission { registered_envs: None, ..admission(&spec) });
        assert_eq!((r.reason(), r.is_precondition()), (DropReason::UnknownActor, true));
        assert!(r.to_string().contains("register again"), "{r}");

        let r = refuse(&b, &Admission { registered_envs: Some(3), ..admission(&spec) });
        assert_eq!(r, Refusal::Envs { got: 2, actor: ActorId(7), want: 3 });
        assert_eq!(r.reason(), DropReason::Invalid);

        let r = refuse(&b, &Admission { rollout_steps: Some(32), ..admission(&spec) });
        assert_eq!(r, Refusal::Steps { got: 16, version: 3, want: 32 });
        assert!(r.to_string().contains("policy version 3 have 32"), "{r}");
        assert_eq!(admit(&b, &Admission { rollout_steps: None, ..admission(&spec) }), Ok(()));

        let r = refuse(&b, &Admission { current_version: 2, ..admission(&spec) });
        assert_eq!((r.reason(), r.is_precondition()), (DropReason::FutureVersion, true));
        // An older version is the trainer's business (staleness), not admission's.
        assert_eq!(admit(&b, &Admission { current_version: 9, ..admission(&spec) }), Ok(()));
    }

    #[test]
    fn the_first_broken_rule_is_the_one_reported() {
        let (spec, mut b) = setup();
        b.spec_hash ^= 1;
        b.policy_version = PolicyVersion(99);
        let r = admit(&b, &Admission { registered_envs: None, ..admission(&spec) }).unwrap_err();
        assert_eq!(r.reason(), DropReason::SpecMismatch);
    }
}
