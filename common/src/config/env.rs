//! The env section of the config: every environment's parameters, sent to actors as TOML.

use super::{CartPoleConfig, ConfigError, HumanoidConfig, NaoConfig};
use crate::task::Task;
use serde::{Deserialize, Serialize};

/// The env section: the cart-pole, the robot, and one table per humanoid task (each defaults to
/// its preset, `HumanoidConfig::preset`). Sent to actors as TOML.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    pub cartpole: CartPoleConfig,
    pub nao: NaoConfig,
    pub stand: HumanoidConfig,
    pub walk: HumanoidConfig,
    pub jpl: HumanoidConfig,
    pub wsc: HumanoidConfig,
    pub ranp: HumanoidConfig,
    pub ras: HumanoidConfig,
    pub rau: HumanoidConfig,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            cartpole: CartPoleConfig::default(),
            nao: NaoConfig::default(),
            stand: HumanoidConfig::preset(Task::Stand),
            walk: HumanoidConfig::preset(Task::Walk),
            jpl: HumanoidConfig::preset(Task::Jpl),
            wsc: HumanoidConfig::preset(Task::Wsc),
            ranp: HumanoidConfig::preset(Task::Ranp),
            ras: HumanoidConfig::preset(Task::Ras),
            rau: HumanoidConfig::preset(Task::Rau),
        }
    }
}

impl EnvConfig {
    /// The table of a humanoid task (`None` for the cart-pole).
    pub fn humanoid(&self, task: Task) -> Option<&HumanoidConfig> {
        Some(match task {
            Task::Cartpole => return None,
            Task::Stand => &self.stand,
            Task::Walk => &self.walk,
            Task::Jpl => &self.jpl,
            Task::Wsc => &self.wsc,
            Task::Ranp => &self.ranp,
            Task::Ras => &self.ras,
            Task::Rau => &self.rau,
        })
    }

    pub fn humanoid_mut(&mut self, task: Task) -> Option<&mut HumanoidConfig> {
        Some(match task {
            Task::Cartpole => return None,
            Task::Stand => &mut self.stand,
            Task::Walk => &mut self.walk,
            Task::Jpl => &mut self.jpl,
            Task::Wsc => &mut self.wsc,
            Task::Ranp => &mut self.ranp,
            Task::Ras => &mut self.ras,
            Task::Rau => &mut self.rau,
        })
    }

    /// Deterministic TOML of this section (field order is declaration order), part of the spec
    /// hash.
    pub fn canonical_toml(&self) -> String {
        toml::to_string(self).expect("env config is plain data and always serialises")
    }
}

impl EnvConfig {
    /// Every env's rules, the tasks' tables included (a resumed or warm-started run may switch
    /// to any of them).
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.cartpole.validate("env.cartpole")?;
        self.nao.validate("env.nao")?;
        for task in Task::ALL.into_iter().filter(|t| *t != Task::Cartpole) {
            let h = self.humanoid(task).expect("every task but the cart-pole has a humanoid table");
            h.validate(&format!("env.{task}"))?;
        }
        Ok(())
    }
}
