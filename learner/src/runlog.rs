//! The run directory's CSV logs: `progress.csv` (one row per update, columns from
//! `metrics::COLUMNS`) and `episodes.csv` (one row per finished episode). Rows are appended and
//! flushed, so a resume continues the same files.

use pushback_common::trajectory::EpisodeRecord;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::Path;

pub struct CsvLog {
    out: BufWriter<File>,
    /// For each column of the file's own header, the index of its cell in a row (`None`: a
    /// column this build does not write); `None` when the file's header is this build's.
    order: Option<Vec<Option<usize>>>,
}

impl CsvLog {
    /// Opens `path` for appending, writing `header` if the file is new or empty. A file with
    /// another header (a run resumed by a build with more or fewer columns) keeps it: rows
    /// are written in its columns, by name, so every row stays as wide as its header.
    pub fn open(path: &Path, header: &[&str]) -> std::io::Result<Self> {
        let mut first = String::new();
        if let Ok(f) = File::open(path) {
            BufReader::new(f).read_line(&mut first)?;
        }
        let first = first.trim_end_matches(['\n', '\r']);
        let f = OpenOptions::new().create(true).append(true).open(path)?;
        let mut log = CsvLog { out: BufWriter::new(f), order: None };
        if first.is_empty() {
            writeln!(log.out, "{}", header.join(","))?;
            log.out.flush()?;
        } else if first != header.join(",") {
            let order: Vec<Option<usize>> = first.split(',').map(|h| header.iter().position(|c| *c == h)).collect();
            let left_out: Vec<&str> = header.iter().copied().filter(|c| !first.split(',').any(|h| h == *c)).collect();
            tracing::warn!(path = %path.display(), ?left_out, "the log keeps its own columns; these are not written to it");
            log.order = Some(order);
        }
        Ok(log)
    }

    pub fn row(&mut self, cells: &[String]) -> std::io::Result<()> {
        match &self.order {
            None => writeln!(self.out, "{}", cells.join(","))?,
            Some(order) => {
                let mapped: Vec<&str> =
                    order.iter().map(|i| i.and_then(|i| cells.get(i)).map_or("", |c| c.as_str())).collect();
                writeln!(self.out, "{}", mapped.join(","))?
            }
        }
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

/// Drops the rows of a CSV log that describe a history the resumed model does not have: those
/// whose `column` fails `keep` (and a torn last line a kill left), so a resumed run's logs stay
/// strictly increasing. Rewritten atomically and durably (`durable`); a missing file is left alone. Returns the rows
/// dropped.
pub fn truncate_log(path: &Path, column: &str, keep: impl Fn(f64) -> bool) -> std::io::Result<usize> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(e),
    };
    let mut lines = text.lines();
    let Some(header) = lines.next() else { return Ok(0) };
    let Some(col) = header.split(',').position(|h| h == column) else { return Ok(0) };
    let width = header.split(',').count();
    let (mut kept, mut dropped) = (vec![header], 0);
    for line in lines {
        let cells: Vec<&str> = line.split(',').collect();
        let ok = cells.len() == width && cells[col].parse::<f64>().is_ok_and(&keep);
        if ok { kept.push(line) } else { dropped += 1 }
    }
    if dropped > 0 {
        crate::durable::write_atomic(path, (kept.join("\n") + "\n").as_bytes())?;
    }
    Ok(dropped)
}

/// `YYYYMMDD-HHMMSS` of a Unix time, UTC (run directory names).
pub fn utc_stamp(unix_secs: u64) -> String {
    let days = (unix_secs / 86_400) as i64;
    let rem = unix_secs % 86_400;
    // Days to a civil date (Howard Hinnant's algorithm, proleptic Gregorian calendar).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}{month:02}{day:02}-{:02}{:02}{:02}", rem / 3600, rem / 60 % 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh scratch directory for one test.
    fn scratch(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("pushback-runlog-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn truncation_keeps_the_checkpointed_history_and_drops_torn_lines() {
        let dir = scratch("truncate");
        let p = dir.join("progress.csv");
        std::fs::write(&p, "iteration,timesteps\n1,10\n2,20\n3,30\n4,4").unwrap();
        assert_eq!(truncate_log(&p, "iteration", |i| i <= 2.0).unwrap(), 2);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "iteration,timesteps\n1,10\n2,20\n");
        assert_eq!(truncate_log(&p, "iteration", |i| i <= 2.0).unwrap(), 0);
        assert_eq!(truncate_log(&dir.join("missing.csv"), "iteration", |_| true).unwrap(), 0);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_log_with_an_older_header_keeps_its_columns() {
        let dir = scratch("header");
        let p = dir.join("progress.csv");
        std::fs::write(&p, "iteration,timesteps,gone\n1,10,x\n").unwrap();
        let mut log = CsvLog::open(&p, &["iteration", "timesteps", "new"]).unwrap();
        log.row(&["2".into(), "20".into(), "7".into()]).unwrap();
        drop(log);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "iteration,timesteps,gone\n1,10,x\n2,20,\n");
        let fresh = dir.join("fresh.csv");
        let mut log = CsvLog::open(&fresh, &["a", "b"]).unwrap();
        log.row(&["1".into(), "2".into()]).unwrap();
        drop(log);
        let mut log = CsvLog::open(&fresh, &["a", "b"]).unwrap();
        log.row(&["3".into(), "4".into()]).unwrap();
        drop(log);
        assert_eq!(std::fs::read_to_string(&fresh).unwrap(), "a,b\n1,2\n3,4\n");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn utc_stamps_match_known_dates() {
        assert_eq!(utc_stamp(0), "19700101-000000");
        // 2026-12-15 17:49:12 UTC and the leap day 2024-02-29 23:59:59.
        assert_eq!(utc_stamp(1_797_356_952), "20261215-174912");
        assert_eq!(utc_stamp(1_709_251_199), "20240229-235959");
    }
}
