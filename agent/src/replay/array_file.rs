//! Safetensors files of plain 1-D arrays, streamed: the replay buffer's
//! checkpoint. A pixel buffer holds gigabytes of frames, so the arrays are
//! written from the buffer's own memory and read back into it, never
//! copied whole (as `checkpoint::save`, through candle tensors and one
//! serialised buffer, would do twice). The header is safetensors' own: a
//! JSON table of dtype, shape and byte range per array, with this crate's
//! metadata under [`checkpoint::META_KEY`]; any safetensors reader opens the file.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::nets::checkpoint::{self, META_KEY};
use crate::{Error, Result};

/// A number type an array may hold, with its safetensors dtype.
pub trait Element: bytemuck::Pod {
    /// Its safetensors dtype.
    const DTYPE: &'static str;
}

impl Element for u8 {
    const DTYPE: &'static str = "U8";
}
impl Element for u32 {
    const DTYPE: &'static str = "U32";
}
impl Element for u64 {
    const DTYPE: &'static str = "U64";
}
impl Element for f32 {
    const DTYPE: &'static str = "F32";
}
impl Element for f64 {
    const DTYPE: &'static str = "F64";
}

/// A borrowed array to write: its bytes (little-endian, as in memory here).
pub struct Array<'a> {
    dtype: &'static str,
    len: usize,
    bytes: Cow<'a, [u8]>,
}

impl<'a> Array<'a> {
    pub fn of<T: Element>(values: &'a [T]) -> Self {
        Array {
            dtype: T::DTYPE,
            len: values.len(),
            bytes: Cow::Borrowed(bytemuck::cast_slice(values)),
        }
    }

    /// An array made for the file (small bookkeeping, not rows).
    pub fn owned<T: Element>(values: Vec<T>) -> Array<'static> {
        Array {
            dtype: T::DTYPE,
            len: values.len(),
            bytes: Cow::Owned(bytemuck::cast_slice(&values).to_vec()),
        }
    }

    /// Booleans are one byte, 0 or 1 (safetensors' `BOOL`).
    pub fn bools(values: &'a [bool]) -> Self {
        Array {
            dtype: "BOOL",
            len: values.len(),
            bytes: Cow::Borrowed(bytemuck::cast_slice(values)),
        }
    }

    pub fn bytes(&self) -> usize {
        self.bytes.len()
    }

    /// Its bytes, as they will be written.
    #[cfg(test)]
    pub fn data(&self) -> &[u8] {
        &self.bytes
    }
}

#[derive(Serialize, Deserialize)]
struct Entry {
    dtype: String,
    shape: Vec<usize>,
    data_offsets: [usize; 2],
}

/// Writes `arrays` (names unique) and the JSON of `meta` to `path`
/// atomically ([`checkpoint::write_atomic_with`]); returns the file's size.
pub fn save<M: Serialize>(path: &Path, arrays: &[(&str, Array)], meta: &M) -> Result<u64> {
    let mut header = serde_json::Map::new();
    header.insert(
        "__metadata__".into(),
        serde_json::json!({ META_KEY: serde_json::to_string(meta)? }),
    );
    let mut offset = 0;
    for (name, a) in arrays {
        let entry = Entry {
            dtype: a.dtype.into(),
            shape: vec![a.len],
            data_offsets: [offset, offset + a.bytes.len()],
        };
        offset += a.bytes.len();
        if header
            .insert(name.to_string(), serde_json::to_value(entry)?)
            .is_some()
        {
            return Err(error(path, format!("array {name} twice")));
        }
    }
    let mut text = serde_json::to_vec(&header)?;
    // The data starts 8-byte aligned, as safetensors writers pad it.
    text.resize(text.len().next_multiple_of(8), b' ');
    checkpoint::write_atomic_with(path, |file| {
        let mut out = BufWriter::with_capacity(1 << 20, file);
        out.write_all(&(text.len() as u64).to_le_bytes())?;
        out.write_all(&text)?;
        for (_, a) in arrays {
            out.write_all(&a.bytes)?;
        }
        out.flush()
    })?;
    Ok((8 + text.len() + offset) as u64)
}

/// A file written by [`save`], open for reading its arrays one by one.
pub struct ArrayFile {
    path: PathBuf,
    file: BufReader<File>,
    data_start: u64,
    entries: HashMap<String, Entry>,
}

impl ArrayFile {
    /// Opens `path` and reads its header and metadata.
    pub fn open<M: DeserializeOwned>(path: &Path) -> Result<(ArrayFile, M)> {
        let mut file = BufReader::new(File::open(path)?);
        let mut n = [0u8; 8];
        file.read_exact(&mut n)?;
        let n = u64::from_le_bytes(n);
        if n > 100_000_000 {
            return Err(error(path, format!("a header of {n} bytes")));
        }
        let mut text = vec![0; n as usize];
        file.read_exact(&mut text)?;
        let mut header: BTreeMap<String, serde_json::Value> = serde_json::from_slice(&text)?;
        let meta = header
            .remove("__metadata__")
            .and_then(|m| m.get(META_KEY)?.as_str().map(str::to_owned))
            .ok_or_else(|| error(path, format!("no {META_KEY} in the header")))?;
        let meta = serde_json::from_str(&meta)?;
        let entries = header
            .into_iter()
            .map(|(k, v)| Ok((k, serde_json::from_value(v)?)))
            .collect::<Result<_>>()?;
        let reader = ArrayFile {
            path: path.to_path_buf(),
            file,
            data_start: 8 + n,
            entries,
        };
        Ok((reader, meta))
    }

    /// Reads array `name` into `out` (resized to its length, keeping its
    /// allocation when large enough).
    pub fn read_into<T: Element>(&mut self, name: &str, out: &mut Vec<T>) -> Result<()> {
        let len = self.seek(name, T::DTYPE, size_of::<T>())?;
        out.clear();
        out.resize(len, T::zeroed());
        self.file.read_exact(bytemuck::cast_slice_mut(out))?;
        Ok(())
    }

    pub fn read<T: Element>(&mut self, name: &str) -> Result<Vec<T>> {
        let mut out = Vec::new();
        self.read_into(name, &mut out)?;
        Ok(out)
    }

    pub fn read_bools(&mut self, name: &str) -> Result<Vec<bool>> {
        let len = self.seek(name, "BOOL", 1)?;
        let mut bytes = vec![0u8; len];
        self.file.read_exact(&mut bytes)?;
        bytes
            .into_iter()
            .map(|b| match b {
                0 => Ok(false),
                1 => Ok(true),
                _ => Err(error(&self.path, format!("{name}: byte {b} is no bool"))),
            })
            .collect()
    }

    /// Whether the file holds array `name`.
    pub fn contains(&self, name: &str) -> bool {
        self.entries.contains_key(name)
    }

    /// Reads the u8 array `name` as `rows` rows of `row` bytes, handing each
    /// to `each` in order through one row's buffer (a large array is never
    /// held whole); `Err` before reading anything if it has another length.
    pub fn read_rows(
        &mut self,
        name: &str,
        rows: usize,
        row: usize,
        mut each: impl FnMut(usize, &[u8]) -> Result<()>,
    ) -> Result<()> {
        let len = self.seek(name, u8::DTYPE, 1)?;
        if len != rows * row {
            return Err(error(
                &self.path,
                format!("{name} holds {len} bytes, not {rows} rows of {row}"),
            ));
        }
        let mut buf = vec![0u8; row];
        for i in 0..rows {
            self.file.read_exact(&mut buf)?;
            each(i, &buf)?;
        }
        Ok(())
    }

    /// An error about this file's contents.
    pub fn corrupt(&self, msg: &str) -> Error {
        error(&self.path, msg.into())
    }

    /// Positions the reader at array `name`, checked to hold `dtype`; its length.
    fn seek(&mut self, name: &str, dtype: &str, size: usize) -> Result<usize> {
        let e = self
            .entries
            .get(name)
            .ok_or_else(|| error(&self.path, format!("no array {name}")))?;
        let [start, end] = e.data_offsets;
        if e.dtype != dtype || e.shape.len() != 1 || end < start || end - start != e.shape[0] * size
        {
            return Err(error(
                &self.path,
                format!("{name} is {} {:?}, not a {dtype} vector", e.dtype, e.shape),
            ));
        }
        self.file
            .seek(SeekFrom::Start(self.data_start + start as u64))?;
        Ok(e.shape[0])
    }
}

fn error(path: &Path, msg: String) -> Error {
    Error::Checkpoint {
        path: path.display().to_string(),
        msg,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Meta {
        next: u64,
    }

    /// What `save` writes is a safetensors file (the crate's own reader
    /// agrees), and reads back exactly.
    #[test]
    fn arrays_round_trip_and_are_safetensors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.safetensors");
        let floats = [1.5f32, -2.0, f32::MAX];
        let bytes = [7u8, 0, 255];
        let ids = [u64::MAX, 3];
        let flags = [true, false, true];
        let size = save(
            &path,
            &[
                ("floats", Array::of(&floats)),
                ("bytes", Array::of(&bytes)),
                ("ids", Array::of(&ids)),
                ("flags", Array::bools(&flags)),
                ("none", Array::of::<f64>(&[])),
            ],
            &Meta { next: 9 },
        )
        .unwrap();
        let raw = std::fs::read(&path).unwrap();
        assert_eq!(raw.len() as u64, size);
        let st = safetensors::SafeTensors::deserialize(&raw).unwrap();
        let floats_view = st.tensor("floats").unwrap();
        assert_eq!(floats_view.dtype(), safetensors::Dtype::F32);
        assert_eq!(floats_view.shape(), [3]);
        assert_eq!(
            st.tensor("flags").unwrap().dtype(),
            safetensors::Dtype::BOOL
        );
        assert_eq!(
            st.tensor("ids").unwrap().data(),
            bytemuck::cast_slice::<u64, u8>(&ids)
        );

        let (mut file, meta): (ArrayFile, Meta) = ArrayFile::open(&path).unwrap();
        assert_eq!(meta, Meta { next: 9 });
        // Any order.
        assert_eq!(file.read_bools("flags").unwrap(), flags);
        assert_eq!(file.read::<u64>("ids").unwrap(), ids);
        assert_eq!(file.read::<f32>("floats").unwrap(), floats);
        let mut reused = Vec::with_capacity(100);
        file.read_into::<u8>("bytes", &mut reused).unwrap();
        assert_eq!((reused.as_slice(), reused.capacity()), (&bytes[..], 100));
        assert!(file.read::<f64>("none").unwrap().is_empty());
        assert!(file.read::<u32>("floats").is_err(), "the dtype is checked");
        assert!(file.read::<u8>("missing").is_err());
        assert!(file.contains("bytes") && !file.contains("missing"));
        let mut rows = Vec::new();
        let mut rows_of = |i: usize, r: &[u8]| {
            rows.push((i, r.to_vec()));
            Ok(())
        };
        assert!(
            file.read_rows("bytes", 2, 2, &mut rows_of).is_err(),
            "4 != 3"
        );
        file.read_rows("bytes", 3, 1, &mut rows_of).unwrap();
        assert_eq!(rows, [(0, vec![7]), (1, vec![0]), (2, vec![255])]);
    }
}
