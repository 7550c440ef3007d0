//! TensorBoard event files: scalars written as TensorFlow `Event` protos in
//! TFRecord framing, which `tensorboard --logdir` reads as it reads
//! Stable-Baselines3's or PyTorch's `SummaryWriter`'s.
//!
//! Hand-written rather than a crate. The crates looked at:
//! `tensorboard-rs` (last release March 2022; protobuf 2, a major version
//! no longer maintained, and image 0.23, a second copy beside our 0.24),
//! `tboard` (two releases in January 2024, none since; prost 0.12 with a
//! prost-build step that needs `protoc` at build time), `tfrecord` (last
//! release September 2023; prost 0.12, num, itertools, noisy_float and
//! more). None is both kept up and light, and scalars need little: the
//! framing and three small messages, encoded by hand below. The one
//! dependency is the `crc32c` crate for the checksum (CRC-32C,
//! Castagnoli), hardware-accelerated where the CPU has it, with no
//! dependencies of its own but its build script's `rustc_version`, which
//! the workspace already builds.
//!
//! The format, for a reader:
//! - a file is a sequence of records, each `u64` LE data length, `u32` LE
//!   masked CRC-32C of those 8 bytes, the data, `u32` LE masked CRC-32C of
//!   the data ([`masked_crc`]);
//! - each record's data is an `Event`: `wall_time` (double, field 1),
//!   `step` (int64, field 2), then one of `file_version` (string, field 3;
//!   the first record of every file, `"brain.Event:2"`) or `summary`
//!   (message, field 5);
//! - a `Summary` is repeated `Value` (field 1), each `tag` (string,
//!   field 1) and `simple_value` (float, field 2).
//!
//! Files are named `events.out.tfevents.<unix secs>.<hostname>` as
//! TensorFlow names them (a suffix `.1`, `.2`, ... if that name is taken);
//! each writer starts a new file, and TensorBoard reads a directory's files
//! in name order as one run.
//!
//! A resumed run first drops from the older files what the killed process
//! logged after the checkpoint ([`trim_after`]), rather than leave it to
//! TensorBoard's purge of a restarted run, on which its readers differ
//! (the Python multiplexer purges at a second `SessionLog START`, the
//! older `EventAccumulator` at any, neither without one).

use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// The first record of every event file.
const FILE_VERSION: &str = "brain.Event:2";
// `Event`'s fields.
const STEP_FIELD: u64 = 2;
const FILE_VERSION_FIELD: u32 = 3;
const SUMMARY_FIELD: u32 = 5;

/// An open event file; records are buffered until [`EventWriter::flush`]
/// (and on drop).
pub struct EventWriter {
    out: BufWriter<File>,
    path: PathBuf,
}

impl EventWriter {
    /// Creates `dir` if needed and a new event file in it, starting with
    /// the `file_version` record (flushed, so TensorBoard sees the run).
    pub fn create(dir: &Path) -> io::Result<EventWriter> {
        std::fs::create_dir_all(dir)?;
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap_or_default();
        let base = format!("events.out.tfevents.{}.{}", now.as_secs(), hostname());
        let (file, path) = create_new(dir, &base)?;
        let mut w = EventWriter {
            out: BufWriter::new(file),
            path,
        };
        let mut event = event_head(0);
        string_field(&mut event, FILE_VERSION_FIELD, FILE_VERSION);
        w.record(&event)?;
        w.flush()?;
        Ok(w)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// One event at `step` holding every `(tag, value)` of `scalars`.
    pub fn scalars(&mut self, step: u64, scalars: &[(String, f32)]) -> io::Result<()> {
        if scalars.is_empty() {
            return Ok(());
        }
        let mut summary = Vec::new();
        for (tag, value) in scalars {
            let mut v = Vec::with_capacity(tag.len() + 8);
            string_field(&mut v, 1, tag);
            key(&mut v, 2, FIXED32);
            v.extend_from_slice(&value.to_le_bytes());
            bytes_field(&mut summary, 1, &v);
        }
        let mut event = event_head(step);
        bytes_field(&mut event, SUMMARY_FIELD, &summary);
        self.record(&event)
    }

    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// One TFRecord: length, its masked CRC, the data, its masked CRC.
    fn record(&mut self, data: &[u8]) -> io::Result<()> {
        let len = (data.len() as u64).to_le_bytes();
        self.out.write_all(&len)?;
        self.out.write_all(&masked_crc(&len).to_le_bytes())?;
        self.out.write_all(data)?;
        self.out.write_all(&masked_crc(data).to_le_bytes())
    }
}

/// Drops from every event file in `dir` the events after `step`, and from
/// its first record whose framing or CRC is broken on (what a kill cut
/// short), as a resumed run drops `metrics.jsonl`'s lines after its
/// checkpoint. A file is rewritten (beside it, then renamed over it) only
/// when something is dropped; no `dir` is nothing to do.
pub fn trim_after(dir: &Path, step: u64) -> io::Result<()> {
    let entries = match std::fs::read_dir(dir) {
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
        entries => entries?,
    };
    for entry in entries {
        let path = entry?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if !name.contains("tfevents") || !path.is_file() {
            continue;
        }
        let bytes = std::fs::read(&path)?;
        let mut kept = Vec::with_capacity(bytes.len());
        for (record, data) in whole_records(&bytes) {
            // An event that does not parse is not ours to judge: kept.
            if event_step(data).is_none_or(|s| s <= step) {
                kept.extend_from_slice(record);
            }
        }
        if kept.len() < bytes.len() {
            let tmp = dir.join("trim.tmp");
            std::fs::write(&tmp, &kept)?;
            std::fs::rename(&tmp, &path)?;
        }
    }
    Ok(())
}

/// The records at the start of `bytes` whose framing and CRCs are intact,
/// each as `(the whole record, its data)`; stops at the first that is not.
fn whole_records(bytes: &[u8]) -> Vec<(&[u8], &[u8])> {
    let u32_at = |b: &[u8]| u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    let mut out = Vec::new();
    let mut rest = bytes;
    while rest.len() >= 16 {
        let len_bytes = &rest[..8];
        if u32_at(&rest[8..12]) != masked_crc(len_bytes) {
            break;
        }
        let len = u64::from_le_bytes(len_bytes.try_into().expect("8 bytes"));
        let total = match usize::try_from(len).ok().and_then(|n| n.checked_add(16)) {
            Some(total) if total <= rest.len() => total,
            _ => break,
        };
        let data = &rest[12..total - 4];
        if u32_at(&rest[total - 4..total]) != masked_crc(data) {
            break;
        }
        out.push((&rest[..total], data));
        rest = &rest[total..];
    }
    out
}

/// An `Event`'s step (0 when it has none, as protobuf reads it); `None`
/// when it does not parse.
fn event_step(mut b: &[u8]) -> Option<u64> {
    while !b.is_empty() {
        let k = read_varint(&mut b)?;
        match (k >> 3, (k & 7) as u8) {
            (STEP_FIELD, VARINT) => return read_varint(&mut b),
            (_, VARINT) => {
                read_varint(&mut b)?;
            }
            (_, FIXED64) => b = b.get(8..)?,
            (_, FIXED32) => b = b.get(4..)?,
            (_, LEN) => {
                let n = usize::try_from(read_varint(&mut b)?).ok()?;
                b = b.get(n..)?;
            }
            _ => return None,
        }
    }
    Some(0)
}

fn read_varint(b: &mut &[u8]) -> Option<u64> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let (&byte, rest) = b.split_first()?;
        *b = rest;
        v |= u64::from(byte & 0x7f) << shift;
        if byte < 0x80 {
            return Some(v);
        }
    }
    None
}

/// TFRecord's checksum: CRC-32C rotated right by 15 bits plus a constant
/// (so a CRC of data that holds CRCs is not trivially related to them).
pub fn masked_crc(data: &[u8]) -> u32 {
    let crc = crc32c::crc32c(data);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// A new file named `base`, or `base.1`, `base.2`, ... when taken (two
/// writers in one second).
fn create_new(dir: &Path, base: &str) -> io::Result<(File, PathBuf)> {
    let mut n = 0u32;
    loop {
        let name = if n == 0 {
            base.to_string()
        } else {
            format!("{base}.{n}")
        };
        let path = dir.join(name);
        match OpenOptions::new().write(true).create_new(true).open(&path) {
            Ok(file) => return Ok((file, path)),
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists && n < 1000 => n += 1,
            Err(e) => return Err(e),
        }
    }
}

/// This machine's name for the file name (Linux's, else `$HOSTNAME`, else
/// `localhost`), kept to characters safe in a file name.
fn hostname() -> String {
    let name = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_default();
    let name: String = name
        .trim()
        .chars()
        .filter(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
        .collect();
    if name.is_empty() {
        "localhost".into()
    } else {
        name
    }
}

// Protobuf wire types.
const VARINT: u8 = 0;
const FIXED64: u8 = 1;
const LEN: u8 = 2;
const FIXED32: u8 = 5;

/// An `Event`'s `wall_time` (now) and `step`.
fn event_head(step: u64) -> Vec<u8> {
    let wall = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
        .as_secs_f64();
    let mut e = Vec::with_capacity(64);
    key(&mut e, 1, FIXED64);
    e.extend_from_slice(&wall.to_le_bytes());
    key(&mut e, 2, VARINT);
    varint(&mut e, step);
    e
}

fn key(out: &mut Vec<u8>, field: u32, wire: u8) {
    varint(out, u64::from(field) << 3 | u64::from(wire));
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push(v as u8 | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn bytes_field(out: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    key(out, field, LEN);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

fn string_field(out: &mut Vec<u8>, field: u32, s: &str) {
    bytes_field(out, field, s.as_bytes());
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The records of an event file, each checked: its length's CRC and
    /// its data's CRC, and nothing left over.
    fn read_records(path: &Path) -> Vec<Vec<u8>> {
        let bytes = std::fs::read(path).unwrap();
        let mut rest = &bytes[..];
        let mut records = Vec::new();
        let u32_at = |b: &[u8]| u32::from_le_bytes(b[..4].try_into().unwrap());
        while !rest.is_empty() {
            assert!(rest.len() >= 12, "a record's head cut short");
            let len_bytes = &rest[..8];
            let len = u64::from_le_bytes(len_bytes.try_into().unwrap()) as usize;
            assert_eq!(u32_at(&rest[8..]), masked_crc(len_bytes), "length CRC");
            rest = &rest[12..];
            assert!(rest.len() >= len + 4, "a record's data cut short");
            let (data, tail) = rest.split_at(len);
            assert_eq!(u32_at(tail), masked_crc(data), "data CRC");
            records.push(data.to_vec());
            rest = &tail[4..];
        }
        records
    }

    /// A protobuf message's fields as `(field, wire, payload)`: varints as
    /// their value's LE bytes, fixed and length-delimited fields as bytes.
    fn fields(mut b: &[u8]) -> Vec<(u32, u8, Vec<u8>)> {
        fn read_varint(b: &mut &[u8]) -> u64 {
            let (mut v, mut shift) = (0u64, 0);
            loop {
                let byte = b[0];
                *b = &b[1..];
                v |= u64::from(byte & 0x7f) << shift;
                if byte < 0x80 {
                    return v;
                }
                shift += 7;
            }
        }
        let mut out = Vec::new();
        while !b.is_empty() {
            let k = read_varint(&mut b);
            let (field, wire) = ((k >> 3) as u32, (k & 7) as u8);
            let n = match wire {
                VARINT => {
                    let v = read_varint(&mut b);
                    out.push((field, wire, v.to_le_bytes().to_vec()));
                    continue;
                }
                FIXED64 => 8,
                FIXED32 => 4,
                LEN => read_varint(&mut b) as usize,
                w => panic!("wire type {w}"),
            };
            out.push((field, wire, b[..n].to_vec()));
            b = &b[n..];
        }
        out
    }

    fn u64_of(payload: &[u8]) -> u64 {
        u64::from_le_bytes(payload.try_into().unwrap())
    }

    #[test]
    fn the_crc_is_tensorflows() {
        // CRC-32C's check value, and TFRecord's mask of it.
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        // ((crc >> 15) | (crc << 17)) + 0xa282ead8, worked out by hand.
        assert_eq!(masked_crc(b"123456789"), 0xc78a_b0e5);
    }

    #[test]
    fn scalars_read_back_with_their_framing_and_crcs() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("tb");
        let mut w = EventWriter::create(&dir).unwrap();
        let path = w.path().to_path_buf();
        let name = path.file_name().unwrap().to_str().unwrap().to_string();
        assert!(name.starts_with("events.out.tfevents."), "{name}");
        w.scalars(
            300,
            &[
                ("train/loss".into(), 0.25),
                ("perf/env_steps_per_s".into(), 1500.0),
            ],
        )
        .unwrap();
        w.scalars(1u64 << 40, &[("eval/mean_return".into(), -3.5)])
            .unwrap();
        w.scalars(400, &[]).unwrap();
        drop(w);

        let records = read_records(&path);
        assert_eq!(records.len(), 3);

        let first = fields(&records[0]);
        assert_eq!(first[0].0, 1);
        let wall = f64::from_le_bytes(first[0].2.clone().try_into().unwrap());
        assert!(wall > 1.5e9, "wall_time {wall}");
        assert_eq!((first[1].0, u64_of(&first[1].2)), (2, 0));
        assert_eq!(
            (first[2].0, first[2].2.as_slice()),
            (3, FILE_VERSION.as_bytes())
        );

        let scalars = |record: &[u8]| {
            let f = fields(record);
            assert_eq!(f[2].0, 5, "a summary");
            let values: Vec<(String, f32)> = fields(&f[2].2)
                .into_iter()
                .map(|(field, _, value)| {
                    assert_eq!(field, 1);
                    let v = fields(&value);
                    assert_eq!((v[0].0, v[1].0, v[1].1), (1, 2, FIXED32));
                    let tag = String::from_utf8(v[0].2.clone()).unwrap();
                    (tag, f32::from_le_bytes(v[1].2.clone().try_into().unwrap()))
                })
                .collect();
            (u64_of(&f[1].2), values)
        };
        assert_eq!(
            scalars(&records[1]),
            (
                300,
                vec![
                    ("train/loss".into(), 0.25),
                    ("perf/env_steps_per_s".into(), 1500.0)
                ]
            )
        );
        assert_eq!(
            scalars(&records[2]),
            (1u64 << 40, vec![("eval/mean_return".into(), -3.5)])
        );

        // A second writer in the same second gets a file of its own.
        let again = EventWriter::create(&dir).unwrap();
        assert_ne!(again.path(), path);
        assert_eq!(read_records(again.path()).len(), 1);
    }

    #[test]
    fn a_resume_trims_the_events_after_its_checkpoint_and_a_cut_record() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        trim_after(&dir.join("none"), 5).unwrap();
        let mut w = EventWriter::create(dir).unwrap();
        for step in [10, 20, 30] {
            w.scalars(step, &[("episode/return".into(), step as f32)])
                .unwrap();
        }
        let path = w.path().to_path_buf();
        drop(w);
        let whole = std::fs::read(&path).unwrap();
        // A kill in the middle of a record.
        let mut cut = whole.clone();
        cut.extend_from_slice(&whole[whole.len() - 20..whole.len() - 5]);
        std::fs::write(&path, &cut).unwrap();
        std::fs::write(dir.join("notes.txt"), "not an event file").unwrap();

        trim_after(dir, 20).unwrap();
        let steps: Vec<u64> = read_records(&path)
            .iter()
            .map(|r| u64_of(&fields(r)[1].2))
            .collect();
        assert_eq!(steps, vec![0, 10, 20]);
        let notes = std::fs::read_to_string(dir.join("notes.txt")).unwrap();
        assert_eq!(notes, "not an event file");
        assert!(!dir.join("trim.tmp").exists());

        // Nothing after the step: the file is left as it is.
        let before = std::fs::read(&path).unwrap();
        trim_after(dir, 20).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), before);
    }
}
