//! A trained policy as `eval`, `render` (and later `distill`) load it: the newest complete
//! checkpoint of a run directory, its weights and observation statistics, and the run's config.

use crate::checkpoint::{self, Manifest};
use anyhow::{Context, bail};
use pushback_common::policy::{ObsNormalizer, PolicyParams, PolicySnapshot};
use pushback_common::task::Task;
use std::path::{Path, PathBuf};

/// The newest checkpoint of a run.
pub struct RunPolicy {
    pub manifest: Manifest,
    pub snapshot: PolicySnapshot,
}

impl RunPolicy {
    /// Loads from a run directory or its `checkpoints/` folder.
    pub fn load(dir: &Path) -> anyhow::Result<RunPolicy> {
        let ckpt = checkpoints_dir(dir);
        let (manifest, bag) =
            checkpoint::load_latest(&ckpt).with_context(|| format!("loading a policy from {}", dir.display()))?;
        let params = PolicyParams::from_bag(&bag).context("checkpoint tensors")?;
        let obs_norm = ObsNormalizer::read_from(&bag, params.spec.obs_dim).context("checkpoint normalisation")?;
        Ok(RunPolicy { manifest, snapshot: PolicySnapshot { params, obs_norm } })
    }

    /// Refuses a policy whose observation or action size differs from the env's.
    pub fn check_dims(&self, obs_dim: usize, act_dim: usize, task: Task) -> anyhow::Result<()> {
        let s = &self.snapshot.params.spec;
        if s.obs_dim != obs_dim || s.act_dim != act_dim {
            bail!(
                "checkpoint v{} has obs {} / act {}, task {task} has {obs_dim} / {act_dim}",
                self.manifest.policy_version,
                s.obs_dim,
                s.act_dim
            );
        }
        Ok(())
    }
}

/// `dir/checkpoints` when it exists, else `dir` itself.
fn checkpoints_dir(dir: &Path) -> PathBuf {
    let inner = dir.join("checkpoints");
    if inner.is_dir() { inner } else { dir.to_path_buf() }
}
