//! TensorBoard event files (`<run>/tb/`): the scalars of `progress.csv`, one `Event` per update
//! with the env timesteps as its step, so `tensorboard --logdir runs` shows every run.
//!
//! The format is TensorFlow's: a TFRecord file (each record is its length as u64 little-endian,
//! the masked CRC32C of those 8 bytes, the payload, the masked CRC32C of the payload) of
//! `tensorflow.Event` protos. The three messages below carry only the fields we write, with
//! TensorFlow's field numbers, so any TensorBoard reads them.
//!
//! One file per run directory. A resumed learner first drops the events past its checkpoint
//! (and a record torn by a kill), as it does with the CSV logs, so steps never go back.

use prost::Message;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// `tensorflow.Event` (event.proto), reduced to what we write.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Event {
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    #[prost(int64, tag = "2")]
    pub step: i64,
    #[prost(oneof = "EventKind", tags = "3, 5")]
    pub what: Option<EventKind>,
}

#[derive(Clone, PartialEq, prost::Oneof)]
pub enum EventKind {
    /// The first event of every file: the format's version, "brain.Event:2".
    #[prost(string, tag = "3")]
    FileVersion(String),
    #[prost(message, tag = "5")]
    Summary(Summary),
}

/// `tensorflow.Summary` (summary.proto).
#[derive(Clone, PartialEq, prost::Message)]
pub struct Summary {
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

/// `tensorflow.Summary.Value` with its `simple_value` scalar. `optional`, so that a 0.0 is still
/// written: the field is a member of a oneof there, and an absent one would hide the point.
#[derive(Clone, PartialEq, prost::Message)]
pub struct SummaryValue {
    #[prost(string, tag = "1")]
    pub tag: String,
    #[prost(float, optional, tag = "2")]
    pub simple_value: Option<f32>,
}

pub const FILE_VERSION: &str = "brain.Event:2";

/// TFRecord's CRC: CRC32C, rotated right by 15 and offset, so a CRC of data holding CRCs stays
/// well distributed.
pub fn masked_crc(data: &[u8]) -> u32 {
    crc32c::crc32c(data).rotate_right(15).wrapping_add(0xa282_ead8)
}

/// One TFRecord around `payload`.
pub fn frame(payload: &[u8]) -> Vec<u8> {
    let len = (payload.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(payload.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(payload);
    out.extend_from_slice(&masked_crc(payload).to_le_bytes());
    out
}

/// Why a TFRecord stream stopped being valid, and where.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RecordError {
    #[error("record at byte {offset}: file ends inside it ({have} of {need} bytes)")]
    Truncated { offset: usize, have: usize, need: usize },
    #[error("record at byte {offset}: the length's CRC does not match")]
    LengthCrc { offset: usize },
    #[error("record at byte {offset}: the payload's CRC does not match")]
    PayloadCrc { offset: usize },
    #[error("record at byte {offset}: not an Event proto: {message}")]
    NotAnEvent { offset: usize, message: String },
}

/// Splits `bytes` into record payloads, checking both CRCs of every record. Returns the
/// payloads of the valid prefix (with their offsets) and the first error, if any.
pub fn split_records(bytes: &[u8]) -> (Vec<(usize, &[u8])>, Option<RecordError>) {
    let mut out = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let rest = &bytes[at..];
        if rest.len() < 12 {
            return (out, Some(RecordError::Truncated { offset: at, have: rest.len(), need: 12 }));
        }
        let len_bytes = &rest[..8];
        let crc = u32::from_le_bytes(rest[8..12].try_into().expect("4 bytes"));
        if crc != masked_crc(len_bytes) {
            return (out, Some(RecordError::LengthCrc { offset: at }));
        }
        let len = u64::from_le_bytes(len_bytes.try_into().expect("8 bytes"));
        let need = usize::try_from(len).ok().and_then(|l| l.checked_add(16)).unwrap_or(usize::MAX);
        if rest.len() < need {
            return (out, Some(RecordError::Truncated { offset: at, have: rest.len(), need }));
        }
        let payload = &rest[12..need - 4];
        let crc = u32::from_le_bytes(rest[need - 4..need].try_into().expect("4 bytes"));
        if crc != masked_crc(payload) {
            return (out, Some(RecordError::PayloadCrc { offset: at }));
        }
        out.push((at, payload));
        at += need;
    }
    (out, None)
}

/// Every event of a file, or the first invalid record's error: the strict reader tests use.
pub fn read_events(path: &Path) -> anyhow::Result<Vec<Event>> {
    let bytes = std::fs::read(path)?;
    let (records, err) = split_records(&bytes);
    if let Some(e) = err {
        return Err(e.into());
    }
    records
        .into_iter()
        .map(|(offset, p)| {
            Event::decode(p).map_err(|e| RecordError::NotAnEvent { offset, message: e.to_string() }.into())
        })
        .collect()
}

/// The scalars of an event, by tag.
pub fn scalars(e: &Event) -> Vec<(&str, f32)> {
    match &e.what {
        Some(EventKind::Summary(s)) => s.value.iter().filter_map(|v| Some((v.tag.as_str(), v.simple_value?))).collect(),
        _ => Vec::new(),
    }
}

/// The event file of one run directory, appended to and flushed per update.
pub struct EventLog {
    out: BufWriter<File>,
    path: PathBuf,
}

fn now() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// The run's event file in `dir`, if one exists (the first by name).
pub fn event_file(dir: &Path) -> std::io::Result<Option<PathBuf>> {
    let mut files: Vec<PathBuf> = match std::fs::read_dir(dir) {
        Ok(rd) => rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
                name.starts_with("events.out.tfevents.") && !name.ends_with(".tmp")
            })
            .collect(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e),
    };
    files.sort();
    Ok(files.into_iter().next())
}

impl EventLog {
    /// Opens (or starts) the event file in `dir`. An existing file keeps only its valid records
    /// whose step is at most `keep_through` (the checkpoint's timesteps), rewritten atomically
    /// when anything goes. Returns the log and the number of records dropped.
    pub fn open(dir: &Path, keep_through: u64) -> anyhow::Result<(Self, usize)> {
        std::fs::create_dir_all(dir)?;
        let (path, dropped) = match event_file(dir)? {
            Some(path) => {
                let bytes = std::fs::read(&path)?;
                let (records, err) = split_records(&bytes);
                if let Some(e) = &err {
                    tracing::warn!(file = %path.display(), "event file: {e}; keeping the records before it");
                }
                let total = records.len() + usize::from(err.is_some());
                let kept: Vec<&[u8]> = records
                    .into_iter()
                    .filter(|(_, p)| Event::decode(*p).is_ok_and(|e| e.step >= 0 && e.step as u64 <= keep_through))
                    .map(|(_, p)| p)
                    .collect();
                let dropped = total - kept.len();
                if dropped > 0 {
                    let mut buf = Vec::with_capacity(bytes.len());
                    for p in &kept {
                        buf.extend_from_slice(&frame(p));
                    }
                    crate::durable::write_atomic(&path, &buf)?;
                }
                (path, dropped)
            }
            None => {
                let secs = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
                let path = dir.join(format!("events.out.tfevents.{secs}.pushback"));
                let first =
                    Event { wall_time: now(), step: 0, what: Some(EventKind::FileVersion(FILE_VERSION.into())) };
                std::fs::write(&path, frame(&first.encode_to_vec()))?;
                (path, 0)
            }
        };
        let f = OpenOptions::new().append(true).open(&path)?;
        Ok((EventLog { out: BufWriter::new(f), path }, dropped))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// One event at `step` holding every `(tag, value)` as a scalar summary.
    pub fn scalars<'a>(&mut self, step: u64, values: impl IntoIterator<Item = (&'a str, f64)>) -> std::io::Result<()> {
        let value = values
            .into_iter()
            .map(|(tag, v)| SummaryValue { tag: tag.to_string(), simple_value: Some(v as f32) })
            .collect();
        let e = Event { wall_time: now(), step: step as i64, what: Some(EventKind::Summary(Summary { value })) };
        self.out.write_all(&frame(&e.encode_to_vec()))?;
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmpdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pushback-tb-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// TFRecord's masked CRC32C of known inputs: CRC32C("123456789") is 0xE3069283 (the
    /// standard check value); the masking is TensorFlow's `crc32c::Mask`.
    #[test]
    fn crc_is_castagnoli_masked_as_tensorflow_does() {
        assert_eq!(crc32c::crc32c(b"123456789"), 0xE306_9283);
        // ((c >> 15) | (c << 17)) + 0xa282ead8 for that c, worked out by hand.
        assert_eq!(masked_crc(b"123456789"), 0xC78A_B0E5);
    }

    #[test]
    fn written_scalars_read_back_with_every_crc_checked() {
        let d = tmpdir("rw");
        let (mut log, dropped) = EventLog::open(&d, 0).unwrap();
        assert_eq!(dropped, 0);
        for step in 1..=5u64 {
            log.scalars(step * 100, [("charts/sps", step as f64), ("losses/clipfrac", 0.0)]).unwrap();
        }
        let events = read_events(log.path()).unwrap();
        assert_eq!(events.len(), 6);
        assert_eq!(events[0].what, Some(EventKind::FileVersion(FILE_VERSION.into())));
        assert_eq!(events[5].step, 500);
        assert_eq!(scalars(&events[5]), vec![("charts/sps", 5.0), ("losses/clipfrac", 0.0)]);
        // One flipped bit anywhere is caught, and the reader names the record.
        let path = log.path().to_path_buf();
        let mut bytes = std::fs::read(&path).unwrap();
        let last = bytes.len() - 10;
        bytes[last] ^= 0x10;
        std::fs::write(&path, &bytes).unwrap();
        let err = read_events(&path).unwrap_err().to_string();
        assert!(err.contains("CRC does not match"), "{err}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn reopening_drops_events_past_the_checkpoint_and_a_torn_record() {
        let d = tmpdir("resume");
        let (mut log, _) = EventLog::open(&d, 0).unwrap();
        for step in [10, 20, 30, 40] {
            log.scalars(step, [("x", step as f64)]).unwrap();
        }
        let path = log.path().to_path_buf();
        drop(log);
        // A kill mid-write leaves half a record.
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(&frame(b"half a record")[..9]).unwrap();
        drop(f);
        let (mut log, dropped) = EventLog::open(&d, 20).unwrap();
        assert_eq!(dropped, 3, "steps 30 and 40 and the torn record");
        log.scalars(30, [("x", 31.0)]).unwrap();
        let steps: Vec<i64> = read_events(&path).unwrap().iter().map(|e| e.step).collect();
        assert_eq!(steps, vec![0, 10, 20, 30]);
        assert_eq!(event_file(&d).unwrap(), Some(path));
        let _ = std::fs::remove_dir_all(&d);
    }
}
