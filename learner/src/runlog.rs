//! The run directory's CSV logs: `progress.csv` (one row per update, columns from
//! `metrics::COLUMNS`) and `episodes.csv` (one row per finished episode). Rows are appended and
//! flushed, so a resume continues the same files.

use pushback_common::trajectory::EpisodeRecord;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::Path;

pub struct CsvLog {
    out: BufWriter<File>,
}

impl CsvLog {
    /// Opens `path` for appending, writing `header` if the file is new or empty.
    pub fn open(path: &Path, header: &[&str]) -> std::io::Result<Self> {
        let fresh = std::fs::metadata(path).map(|m| m.len() == 0).unwrap_or(true);
        let f = OpenOptions::new().create(true).append(true).open(path)?;
        let mut log = CsvLog { out: BufWriter::new(f) };
        if fresh {
            writeln!(log.out, "{}", header.join(","))?;
            log.out.flush()?;
        }
        Ok(log)
    }

    pub fn row(&mut self, cells: &[String]) -> std::io::Result<()> {
        writeln!(self.out, "{}", cells.join(","))?;
        self.out.flush()
    }
}

pub const EPISODE_COLUMNS: &[&str] = &["timesteps", "actor_id", "length", "return", "end", "task"];

pub fn episode_row(timesteps: u64, actor: u64, e: &EpisodeRecord, task: &str) -> Vec<String> {
    vec![
        timesteps.to_string(),
        actor.to_string(),
        e.length.to_string(),
        format!("{}", e.episode_return),
        e.end.as_str().to_string(),
        task.to_string(),
    ]
}
