//! Checkpoint files: named tensors in safetensors, written atomically.
//!
//! A checkpoint is one `.safetensors` file. Small scalars that belong with
//! the tensors (update counts, layer sizes) go in its header metadata as a
//! JSON string, so tensors and counters are committed by the same rename and
//! can never disagree. State that lives outside the learner (the loop's RNG,
//! replay position) goes in a JSON sidecar written with [`save_json`], which
//! is atomic on its own.
//!
//! Every write goes to a temporary file in the destination's directory, is
//! fsynced, then renamed over the destination (and the directory fsynced):
//! a kill -9 at any point leaves either the old file or the new one.

use std::collections::HashMap;
use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor, Var};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// The header metadata key holding the JSON written by [`save`].
pub const META_KEY: &str = "agent.meta";

/// Writes `tensors` and the JSON of `meta` to `path` atomically.
pub fn save<M: Serialize>(path: &Path, tensors: &[(String, Tensor)], meta: &M) -> Result<()> {
    let info = HashMap::from([(META_KEY.to_string(), serde_json::to_string(meta)?)]);
    let view = tensors.iter().map(|(n, t)| (n.as_str(), t));
    let bytes = safetensors::tensor::serialize(view, Some(info))
        .map_err(|e| checkpoint_error(path, e.to_string()))?;
    write_atomic(path, &bytes)
}

/// Reads a file written by [`save`]: its tensors (on the CPU) and its metadata.
pub fn load<M: DeserializeOwned>(path: &Path) -> Result<(HashMap<String, Tensor>, M)> {
    let bytes = fs::read(path)?;
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes)
        .map_err(|e| checkpoint_error(path, e.to_string()))?;
    let meta = header
        .metadata()
        .as_ref()
        .and_then(|m| m.get(META_KEY))
        .ok_or_else(|| checkpoint_error(path, format!("no {META_KEY} in the header")))?;
    let meta = serde_json::from_str(meta)?;
    let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)?;
    Ok((tensors, meta))
}

/// A learner's parameters and optimizer state by checkpoint name: one list
/// serves both saving and restoring, so the two cannot drift apart.
#[derive(Default)]
pub struct Named(Vec<(String, Var)>);

impl Named {
    pub fn push(&mut self, name: String, var: &Var) {
        self.0.push((name, var.clone()));
    }

    /// Sets each of these `Var`s whose name `keep` accepts from `src`'s of
    /// the same name: `src` is a learner built from the same setup.
    pub fn copy_from(&self, src: &Named, keep: impl Fn(&str) -> bool) -> Result<()> {
        if self.0.len() != src.0.len() {
            return Err(Error::Shape(format!(
                "{} tensors to copy from {}",
                self.0.len(),
                src.0.len()
            )));
        }
        for ((name, dst), (src_name, src)) in self.0.iter().zip(&src.0) {
            if name != src_name {
                return Err(Error::Shape(format!("{name} copied from {src_name}")));
            }
            if keep(name) {
                dst.set(src.as_tensor())?;
            }
        }
        Ok(())
    }

    /// Writes the tensors and `meta` to `path` (see [`save`]).
    pub fn save<M: Serialize>(&self, path: &Path, meta: &M) -> Result<()> {
        let tensors: Vec<(String, Tensor)> = self
            .0
            .iter()
            .map(|(n, v)| (n.clone(), v.as_tensor().clone()))
            .collect();
        save(path, &tensors, meta)
    }

    /// Sets every named `Var` from `tensors` (read from `path`), which must
    /// hold exactly these names with matching shapes.
    pub fn restore(&self, path: &Path, tensors: &HashMap<String, Tensor>) -> Result<()> {
        for (key, var) in &self.0 {
            let t = tensors
                .get(key)
                .ok_or_else(|| checkpoint_error(path, format!("missing tensor {key}")))?;
            var.set(t)
                .map_err(|e| checkpoint_error(path, format!("{key}: {e}")))?;
        }
        if tensors.len() != self.0.len() {
            return Err(checkpoint_error(
                path,
                format!("{} tensors, expected {}", tensors.len(), self.0.len()),
            ));
        }
        Ok(())
    }
}

/// Writes `value` as pretty JSON to `path` atomically (the loop's sidecar).
pub fn save_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut bytes = serde_json::to_vec_pretty(value)?;
    bytes.push(b'\n');
    write_atomic(path, &bytes)
}

pub fn load_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    Ok(serde_json::from_slice(&fs::read(path)?)?)
}

/// Temp file in the same directory, fsync, rename, fsync the directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |f| f.write_all(bytes))
}

/// [`write_atomic`] of what `write` writes into the temp file.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut File) -> std::io::Result<()>,
) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| checkpoint_error(path, "not a file path".into()))?
        .to_string_lossy();
    let tmp = dir.join(format!(".{name}.tmp.{}", std::process::id()));
    let written = (|| -> std::io::Result<()> {
        let mut f = File::create(&tmp)?;
        write(&mut f)?;
        f.sync_all()?;
        drop(f);
        fs::rename(&tmp, path)?;
        // The rename is durable only once the directory entry is on disk.
        File::open(&dir)?.sync_all()
    })();
    if written.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    Ok(written?)
}

/// What a learner file holds: the learner family and the options that
/// change its tensors or what they compute. The header records it; files
/// written before it existed carry a `format` string instead
/// ([`Kind::from_format`]).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Kind {
    /// The registry's name: `dqn`, `ddpg`, `td3`, `sac`.
    pub learner: String,
    pub net: NetKind,
    /// Pixels: the actor is a head on critic 0's conv stack.
    #[serde(default)]
    pub shared_encoder: bool,
    /// Pixels: the heads' first hidden layer is LayerNorm then tanh.
    #[serde(default)]
    pub head_norm: bool,
}

/// An MLP on vectors, or Table VII's conv stack under an MLP head.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NetKind {
    Mlp,
    Conv,
}

impl Kind {
    pub fn new(learner: &str, net: NetKind) -> Kind {
        Kind {
            learner: learner.into(),
            net,
            shared_encoder: false,
            head_norm: false,
        }
    }

    /// The kind an old `agent.<learner>[-conv[-shared][-norm]].v1` format
    /// string names.
    pub fn from_format(format: &str) -> Option<Kind> {
        let name = format.strip_prefix("agent.")?.strip_suffix(".v1")?;
        let mut parts = name.split('-');
        let learner = parts.next()?;
        if !["dqn", "ddpg", "td3"].contains(&learner) {
            return None;
        }
        let mut kind = Kind::new(learner, NetKind::Mlp);
        let rest: Vec<&str> = parts.collect();
        match rest.split_first() {
            None => return Some(kind),
            Some((&"conv", options)) => {
                kind.net = NetKind::Conv;
                for option in options {
                    match *option {
                        "shared" if !kind.shared_encoder => kind.shared_encoder = true,
                        "norm" if !kind.head_norm => kind.head_norm = true,
                        _ => return None,
                    }
                }
            }
            Some(_) => return None,
        }
        (learner != "dqn" || !(kind.shared_encoder || kind.head_norm)).then_some(kind)
    }
}

/// The kind a header names: its `kind`, else its old `format` string.
pub fn saved_kind(path: &Path, kind: &Option<Kind>, format: &Option<String>) -> Result<Kind> {
    match (kind, format) {
        (Some(k), _) => Ok(k.clone()),
        (None, Some(f)) => Kind::from_format(f)
            .ok_or_else(|| checkpoint_error(path, format!("unknown format {f:?}"))),
        (None, None) => Err(checkpoint_error(path, "the header names no learner".into())),
    }
}

/// A learner file must hold the kind of learner the config builds.
pub fn check_kind(path: &Path, saved: &Kind, want: &Kind) -> Result<()> {
    if saved != want {
        return Err(checkpoint_error(
            path,
            format!("holds {saved:?}, the config builds {want:?}"),
        ));
    }
    Ok(())
}

/// Saved layer sizes must be those the config builds.
pub fn check_sizes(path: &Path, what: &str, saved: &[usize], built: &[usize]) -> Result<()> {
    if saved != built {
        return Err(checkpoint_error(
            path,
            format!("{what} sizes {saved:?}, the config gives {built:?}"),
        ));
    }
    Ok(())
}

fn checkpoint_error(path: &Path, msg: String) -> Error {
    Error::Checkpoint {
        path: path.display().to_string(),
        msg,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_tensors_and_meta() {
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path();
        let p = d.join("a.safetensors");
        let t = Tensor::from_slice(&[1f32, 2.5, -3.0, 4.0], (2, 2), &Device::Cpu).unwrap();
        let u = Tensor::from_slice(&[7u32], 1, &Device::Cpu).unwrap();
        let meta = serde_json::json!({"updates": 12, "name": "x"});
        save(&p, &[("w".into(), t.clone()), ("n".into(), u)], &meta).unwrap();
        let (got, m): (_, serde_json::Value) = load(&p).unwrap();
        assert_eq!(m, meta);
        assert_eq!(
            got["w"].to_vec2::<f32>().unwrap(),
            t.to_vec2::<f32>().unwrap()
        );
        assert_eq!(got["n"].to_vec1::<u32>().unwrap(), [7]);
        // Overwrite in place; no temp file is left behind.
        save(&p, &[("w".into(), t)], &1u8).unwrap();
        let (got, m): (HashMap<_, _>, u8) = load(&p).unwrap();
        assert_eq!((got.len(), m), (1, 1));
        let left: Vec<_> = fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left, ["a.safetensors"]);
    }

    #[test]
    fn old_format_strings_name_their_kind() {
        let conv = |learner: &str, shared_encoder, head_norm| Kind {
            net: NetKind::Conv,
            shared_encoder,
            head_norm,
            ..Kind::new(learner, NetKind::Mlp)
        };
        let cases = [
            ("agent.dqn.v1", Kind::new("dqn", NetKind::Mlp)),
            ("agent.dqn-conv.v1", conv("dqn", false, false)),
            ("agent.ddpg.v1", Kind::new("ddpg", NetKind::Mlp)),
            ("agent.td3.v1", Kind::new("td3", NetKind::Mlp)),
            ("agent.ddpg-conv.v1", conv("ddpg", false, false)),
            ("agent.td3-conv.v1", conv("td3", false, false)),
            ("agent.ddpg-conv-shared.v1", conv("ddpg", true, false)),
            ("agent.td3-conv-shared.v1", conv("td3", true, false)),
            ("agent.ddpg-conv-norm.v1", conv("ddpg", false, true)),
            ("agent.td3-conv-norm.v1", conv("td3", false, true)),
            ("agent.ddpg-conv-shared-norm.v1", conv("ddpg", true, true)),
            ("agent.td3-conv-shared-norm.v1", conv("td3", true, true)),
        ];
        for (format, kind) in cases {
            assert_eq!(Kind::from_format(format), Some(kind), "{format}");
        }
        for bad in [
            "agent.sac.v1",
            "agent.dqn-conv-shared.v1",
            "agent.td3-shared.v1",
            "agent.td3-conv-norm-norm.v1",
            "agent.td3.v2",
            "td3",
        ] {
            assert_eq!(Kind::from_format(bad), None, "{bad}");
        }
    }

    #[test]
    fn json_sidecar_and_errors() {
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path();
        let p = d.join("state.json");
        save_json(&p, &vec![1u64, 2, 3]).unwrap();
        assert_eq!(load_json::<Vec<u64>>(&p).unwrap(), [1, 2, 3]);
        // A file that is not a checkpoint is an error, not a panic.
        assert!(load::<u8>(&p).is_err());
        assert!(load::<u8>(&d.join("missing")).is_err());
    }
}
