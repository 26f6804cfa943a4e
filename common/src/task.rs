//! The names a run and an evaluation go by: the training task presets and the paper's four
//! evaluation tasks. A leaf: it imports nothing of this crate, so config, env and eval can all
//! use it.

use serde::{Deserialize, Serialize};

/// The environment presets a run can name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Task {
    /// A rapier3d cart-pole: the PPO sanity task and fast smoke test.
    Cartpole,
    /// The NAO-sized biped in its standing pose; ankle-strategy residual actions.
    Stand,
    /// The biped walking with the model-based engine; ankle residuals on its targets.
    Walk,
    /// Paper: Joint Position Learning — standing, pushed, absolute ankle actions (eq. 1).
    Jpl,
    /// Paper: Walking Stabilisation Controller — standing in the walk-ready pose, pushed, ankle
    /// residuals (eq. 3).
    Wsc,
    /// Paper: Running Agent, No Priors — walking, sagittal pushes, hip residuals, survival reward.
    Ranp,
    /// Paper: Running Agent, Sagittal — walking, sagittal pushes, hip residuals, physics reward.
    Ras,
    /// Paper: Running Agent, Uniform — walking, pushes from α ∈ [−90°, 90°], physics reward.
    Rau,
}

impl Task {
    pub const ALL: [Task; 8] =
        [Task::Cartpole, Task::Stand, Task::Walk, Task::Jpl, Task::Wsc, Task::Ranp, Task::Ras, Task::Rau];

    pub fn name(self) -> &'static str {
        match self {
            Task::Cartpole => "cartpole",
            Task::Stand => "stand",
            Task::Walk => "walk",
            Task::Jpl => "jpl",
            Task::Wsc => "wsc",
            Task::Ranp => "ranp",
            Task::Ras => "ras",
            Task::Rau => "rau",
        }
    }
}

impl std::str::FromStr for Task {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Task::ALL.into_iter().find(|t| t.name().eq_ignore_ascii_case(s)).ok_or_else(|| {
            let known: Vec<_> = Task::ALL.iter().map(|t| t.name()).collect();
            format!("unknown task `{s}`; known tasks: {}", known.join(", "))
        })
    }
}

impl std::fmt::Display for Task {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The paper's four evaluation tasks: the walking robot pushed from one side.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EvalTask {
    /// T_S: pushes in the sagittal plane from behind (α = 0°).
    Sagittal,
    /// T_R: from the robot's right (α = +90°).
    Right,
    /// T_L: from the robot's left (α = −90°).
    Left,
    /// T_U: α uniform in [−90°, 90°], redrawn after each hit.
    Uniform,
}

impl EvalTask {
    pub const ALL: [EvalTask; 4] = [EvalTask::Sagittal, EvalTask::Right, EvalTask::Left, EvalTask::Uniform];

    pub fn name(self) -> &'static str {
        match self {
            EvalTask::Sagittal => "sagittal",
            EvalTask::Right => "right",
            EvalTask::Left => "left",
            EvalTask::Uniform => "uniform",
        }
    }

    /// The paper's label (T_S …).
    pub fn label(self) -> &'static str {
        match self {
            EvalTask::Sagittal => "T_S",
            EvalTask::Right => "T_R",
            EvalTask::Left => "T_L",
            EvalTask::Uniform => "T_U",
        }
    }
}

impl std::str::FromStr for EvalTask {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        EvalTask::ALL
            .into_iter()
            .find(|t| t.name().eq_ignore_ascii_case(s) || t.label().eq_ignore_ascii_case(s))
            .ok_or_else(|| {
                format!("unknown evaluation task `{s}`; known: sagittal (T_S), right (T_R), left (T_L), uniform (T_U)")
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn task_names_and_labels_parse() {
        for t in EvalTask::ALL {
            assert_eq!(t.name().parse::<EvalTask>().unwrap(), t);
            assert_eq!(t.label().parse::<EvalTask>().unwrap(), t);
        }
        assert!("diagonal".parse::<EvalTask>().is_err());
    }

    #[test]
    fn task_names_parse() {
        for t in Task::ALL {
            assert_eq!(t.name().parse::<Task>().unwrap(), t);
        }
        assert!("run".parse::<Task>().is_err());
    }
}
