//! Replacing a file so that a crash at any moment leaves the old content or the new one, never
//! a torn mix or an empty file: write a temp file beside it, fsync it, rename it over the old,
//! fsync the directory (the rename itself is only durable once the directory is).

use std::io::Write;
use std::path::Path;

/// The temp name `write_atomic` uses for `path` (`x.csv` → `x.csv.tmp`); the learner removes
/// such leftovers at start.
pub fn temp_path(path: &Path) -> std::path::PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Writes `bytes` to `path` atomically and durably.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let tmp = temp_path(path);
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)?;
    std::fs::File::open(dir)?.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rewrite_replaces_the_file_and_leaves_no_temp() {
        let dir = std::env::temp_dir().join(format!("pushback-durable-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("progress.csv");
        std::fs::write(&p, "old\n").unwrap();
        write_atomic(&p, b"new\n").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new\n");
        assert!(!temp_path(&p).exists());
        assert_eq!(temp_path(&p).file_name().unwrap(), "progress.csv.tmp");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
