//! What an evaluation task does to a walking task's env: pushes from its side, no time limit.

use super::{EnvConfig, PushDirection};
use crate::task::{EvalTask, Task};

impl EvalTask {
    pub fn direction(self) -> PushDirection {
        match self {
            EvalTask::Sagittal => PushDirection::Back,
            EvalTask::Right => PushDirection::Right,
            EvalTask::Left => PushDirection::Left,
            EvalTask::Uniform => PushDirection::Uniform,
        }
    }

    /// `env` with the walking `task`'s pushes coming from this side and no time limit (episodes
    /// end only at falls, as in the paper's evaluation). The push strength stays the task's.
    pub fn apply(self, task: Task, env: &EnvConfig) -> Result<EnvConfig, String> {
        let mut e = env.clone();
        let h = e.humanoid_mut(task).filter(|h| h.walk).ok_or_else(|| {
            format!("evaluation tasks push the walking robot; task {task} does not walk (use walk, ranp, ras or rau)")
        })?;
        h.push.enabled = true;
        h.push.direction = self.direction();
        h.time_limit_steps = u32::MAX;
        Ok(e)
    }
}
