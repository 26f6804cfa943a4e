//! Checkpoints: `checkpoints/ckpt-<version>.safetensors` (weights, Adam state, normalisation)
//! plus `ckpt-<version>.json`, the manifest, written last. Each file goes to a temp name, is
//! fsynced, renamed and the directory fsynced, so a crash mid-write leaves either the previous
//! complete checkpoint or a manifest-less file that is never chosen. A manifest records the
//! byte length and FNV-1a hash of its tensors, and loading checks both.

use pushback_common::spec::Fnv1a;
use pushback_common::task::Task;
use pushback_common::tensors::TensorBag;
use serde::{Deserialize, Serialize};
use std::fs;
use std::path::{Path, PathBuf};

pub const FORMAT: u32 = 1;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: u32,
    pub task: Task,
    pub spec_hash: u64,
    pub policy_version: u64,
    pub timesteps: u64,
    pub iteration: u64,
    pub tensors_file: String,
    pub tensors_bytes: u64,
    pub tensors_fnv1a: u64,
    /// The push curriculum's state (`None`: off, or a checkpoint from before it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub curriculum: Option<crate::curriculum::CurriculumState>,
}

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing the checkpoint directory failed.
    #[error("checkpoint I/O at {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    /// No complete checkpoint exists in the directory.
    #[error("no complete checkpoint in {0}")]
    NoneFound(PathBuf),
    /// Checkpoints exist but not one of them loads (another format, torn or corrupt): starting
    /// afresh over them would lose the run, and pruning would delete each new checkpoint as
    /// soon as it was written (the old names sort newer).
    #[error(
        "{dir} holds {count} checkpoint(s) but none loads (newest: {newest}); pass --fresh to move them aside and start afresh"
    )]
    NoneLoads { dir: PathBuf, count: usize, newest: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io { path: path.to_path_buf(), source }
}

fn fnv(bytes: &[u8]) -> u64 {
    let mut h = Fnv1a::default();
    h.write(bytes);
    h.0
}

/// Writes `bytes` to `path` atomically: temp file, fsync, rename, fsync of the directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    crate::durable::write_atomic(path, bytes).map_err(io(path))
}

/// Saves one checkpoint and prunes all but the newest `keep` complete ones.
pub fn save(dir: &Path, state: &TensorBag, mut manifest: Manifest, keep: usize) -> Result<PathBuf, CheckpointError> {
    fs::create_dir_all(dir).map_err(io(dir))?;
    let stem = format!("ckpt-{:010}", manifest.policy_version);
    let bytes = state.to_bytes();
    manifest.format = FORMAT;
    manifest.tensors_file = format!("{stem}.safetensors");
    manifest.tensors_bytes = bytes.len() as u64;
    manifest.tensors_fnv1a = fnv(&bytes);
    write_atomic(&dir.join(&manifest.tensors_file), &bytes)?;
    let json = serde_json::to_vec_pretty(&manifest).expect("manifest is plain data");
    let path = dir.join(format!("{stem}.json"));
    write_atomic(&path, &json)?;
    prune(dir, keep)?;
    Ok(path)
}

/// Manifests in `dir`, newest version first (unparseable names skipped).
fn manifests(dir: &Path) -> Result<Vec<PathBuf>, CheckpointError> {
    let mut v: Vec<PathBuf> = match fs::read_dir(dir) {
        Ok(rd) => rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
                name.starts_with("ckpt-") && name.ends_with(".json")
            })
            .collect(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => {
            return Err(CheckpointError::Io { path: dir.into(), source: e });
        }
    };
    v.sort();
    v.reverse();
    Ok(v)
}

/// Reads a checkpoint whose manifest parses and whose tensors match it; `None` otherwise.
fn load_one(dir: &Path, manifest_path: &Path) -> Option<(Manifest, TensorBag)> {
    let m: Manifest = serde_json::from_slice(&fs::read(manifest_path).ok()?).ok()?;
    if m.format != FORMAT {
        return None;
    }
    let bytes = fs::read(dir.join(&m.tensors_file)).ok()?;
    if bytes.len() as u64 != m.tensors_bytes || fnv(&bytes) != m.tensors_fnv1a {
        return None;
    }
    Some((m, TensorBag::from_bytes(&bytes).ok()?))
}

/// The newest complete checkpoint in `dir`: [`CheckpointError::NoneFound`] when there is no
/// manifest at all, [`CheckpointError::NoneLoads`] when there are some and none loads.
pub fn load_latest(dir: &Path) -> Result<(Manifest, TensorBag), CheckpointError> {
    let all = manifests(dir)?;
    for p in &all {
        if let Some(found) = load_one(dir, p) {
            return Ok(found);
        }
        tracing::warn!(manifest = %p.display(), "skipping incomplete or corrupt checkpoint");
    }
    match all.first() {
        None => Err(CheckpointError::NoneFound(dir.into())),
        Some(newest) => Err(CheckpointError::NoneLoads {
            dir: dir.into(),
            count: all.len(),
            newest: newest.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
        }),
    }
}

/// Removes temp files a killed write left behind (`*.tmp`); returns how many.
pub fn remove_stale_temps(dir: &Path) -> usize {
    let Ok(rd) = fs::read_dir(dir) else { return 0 };
    rd.flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "tmp"))
        .filter(|e| fs::remove_file(e.path()).is_ok())
        .count()
}

fn prune(dir: &Path, keep: usize) -> Result<(), CheckpointError> {
    for p in manifests(dir)?.into_iter().skip(keep) {
        if let Some(m) = fs::read(&p).ok().and_then(|b| serde_json::from_slice::<Manifest>(&b).ok()) {
            let _ = fs::remove_file(dir.join(m.tensors_file));
        }
        let _ = fs::remove_file(&p);
    }
    // Temp files of interrupted writes are garbage once a newer checkpoint is complete.
    remove_stale_temps(dir);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn manifest(v: u64) -> Manifest {
        Manifest {
            format: FORMAT,
            task: Task::Cartpole,
            spec_hash: 1,
            policy_version: v,
            timesteps: v * 100,
            iteration: v,
            tensors_file: String::new(),
            tensors_bytes: 0,
            tensors_fnv1a: 0,
            curriculum: None,
        }
    }

    fn bag(x: f32) -> TensorBag {
        let mut b = TensorBag::default();
        b.insert_f32("w", vec![2], vec![x, x]);
        b
    }

    #[test]
    fn newest_complete_wins_and_corrupt_is_skipped() {
        let dir = std::env::temp_dir().join(format!("pushback-ckpt-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        assert!(matches!(load_latest(&dir), Err(CheckpointError::NoneFound(_))));
        save(&dir, &bag(1.0), manifest(1), 5).unwrap();
        save(&dir, &bag(2.0), manifest(2), 5).unwrap();
        let (m, b) = load_latest(&dir).unwrap();
        assert_eq!((m.policy_version, b), (2, bag(2.0)));
        // Corrupt the newest tensors file: the previous checkpoint is chosen.
        fs::write(dir.join("ckpt-0000000002.safetensors"), b"garbage").unwrap();
        assert_eq!(load_latest(&dir).unwrap().0.policy_version, 1);
        // A tensors file without a manifest (crash before the manifest) is ignored.
        fs::write(dir.join("ckpt-0000000003.safetensors"), bag(3.0).to_bytes()).unwrap();
        assert_eq!(load_latest(&dir).unwrap().0.policy_version, 1);
        // Pruning keeps the newest `keep`.
        for v in 4..8 {
            save(&dir, &bag(v as f32), manifest(v), 2).unwrap();
        }
        assert_eq!(manifests(&dir).unwrap().len(), 2);
        let _ = fs::remove_dir_all(&dir);
    }
}
