//! Observation values from the server decoded into f32 rows and uint8
//! image rows, the layout the replay buffer and the nets take.

use anyhow::{bail, ensure, Result};
use protocol::{DType, ObservationConfig, ObservationMode, Tensor, Value};

use crate::nets::conv::ImageShape;

/// Observations of some rows, row-major: f32 vectors and, when the env
/// sends an image, its uint8 bytes (HWC, frame stack in the channels).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Observations {
    pub vector: Vec<f32>,
    /// Empty without an image.
    pub pixels: Vec<u8>,
}

impl Observations {
    pub(super) fn extend(&mut self, split: Split) {
        for row in split.vector {
            self.vector.extend(row);
        }
        for row in split.pixels {
            self.pixels.extend(row);
        }
    }
}

/// Splits an observation value of `n` copies into flat `f32` rows: tensors
/// by their leading axis, dict and tuple values concatenated per copy in
/// key order, a discrete observation as its index.
pub fn rows(value: &Value, n: usize) -> Result<Vec<Vec<f32>>> {
    Ok(match value {
        Value::Int(i) => {
            ensure!(n == 1, "an integer observation for {n} copies");
            vec![vec![*i as f32]]
        }
        Value::Tensor(t) => {
            let flat = t.to_f32();
            ensure!(
                n > 0 && flat.len() % n == 0,
                "observation of {} values does not split into {n} copies",
                flat.len()
            );
            flat.chunks(flat.len() / n).map(<[f32]>::to_vec).collect()
        }
        Value::Dict(entries) => concat_rows(entries.values(), n)?,
        Value::Tuple(items) => concat_rows(items.iter(), n)?,
    })
}

/// Whether the server puts a leading frame-stack axis on every array.
pub(super) fn stacked(observation: &ObservationConfig) -> bool {
    observation.mode != ObservationMode::State && observation.frame_stack > 1
}

/// An observation value of `n` copies split into f32 rows and uint8 image rows.
#[derive(Debug, Default)]
pub(super) struct Split {
    pub(super) vector: Vec<Vec<f32>>,
    /// One row per copy, empty without an image.
    pub(super) pixels: Vec<Vec<u8>>,
    pub(super) image: Option<ImageShape>,
}

/// Splits an observation of `n` copies (`batched`: a vector instance's
/// leading axis of `n`; `stacked`: a frame-stack axis next) into rows: the
/// uint8 tensor, if any, is the image (at most one), everything else goes
/// into the f32 rows exactly as [`rows`] would put it.
pub(super) fn split(value: &Value, n: usize, batched: bool, stacked: bool) -> Result<Split> {
    let mut out = Split {
        vector: vec![Vec::new(); n],
        ..Split::default()
    };
    walk(value, n, batched, stacked, &mut out)?;
    Ok(out)
}

fn walk(value: &Value, n: usize, batched: bool, stacked: bool, out: &mut Split) -> Result<()> {
    match value {
        Value::Tensor(t) if t.dtype() == DType::Uint8 => {
            ensure!(
                out.image.is_none(),
                "the observation has two uint8 images; the conv nets take one"
            );
            let (image, pixels) = image_rows(t, n, batched, stacked)?;
            out.image = Some(image);
            out.pixels = pixels;
        }
        Value::Dict(entries) => {
            for v in entries.values() {
                walk(v, n, batched, stacked, out)?;
            }
        }
        Value::Tuple(items) => {
            for v in items {
                walk(v, n, batched, stacked, out)?;
            }
        }
        other => {
            for (row, add) in out.vector.iter_mut().zip(rows(other, n)?) {
                row.extend(add);
            }
        }
    }
    Ok(())
}

/// A uint8 image tensor of `n` copies as HWC rows: `[H, W]` or `[H, W, C]`
/// per copy, after the frame-stack axis `k` when `stacked`, which moves into
/// the channels (frame-major: channel `s * C + c` is frame `s`'s colour `c`).
fn image_rows(
    t: &Tensor,
    n: usize,
    batched: bool,
    stacked: bool,
) -> Result<(ImageShape, Vec<Vec<u8>>)> {
    let shape = t.shape();
    let per = if batched {
        ensure!(shape.first() == Some(&n), "image {shape:?} for {n} copies");
        &shape[1..]
    } else {
        shape
    };
    let (k, h, w, c) = match (stacked, per) {
        (false, &[h, w]) => (1, h, w, 1),
        (false, &[h, w, c]) => (1, h, w, c),
        (true, &[k, h, w]) => (k, h, w, 1),
        (true, &[k, h, w, c]) => (k, h, w, c),
        _ => bail!("image of shape {per:?} per copy is not [(k,) H, W(, C)]"),
    };
    let image = ImageShape {
        height: h,
        width: w,
        channels: k * c,
    };
    let rows = t
        .bytes()
        .chunks_exact(image.len())
        .map(|frames| {
            if k == 1 {
                return frames.to_vec();
            }
            let mut hwc = vec![0u8; frames.len()];
            for (s, frame) in frames.chunks_exact(h * w * c).enumerate() {
                for (p, colours) in frame.chunks_exact(c).enumerate() {
                    let at = p * k * c + s * c;
                    hwc[at..at + c].copy_from_slice(colours);
                }
            }
            hwc
        })
        .collect();
    Ok((image, rows))
}

fn concat_rows<'a>(parts: impl Iterator<Item = &'a Value>, n: usize) -> Result<Vec<Vec<f32>>> {
    let mut out = vec![Vec::new(); n];
    for part in parts {
        for (row, add) in out.iter_mut().zip(rows(part, n)?) {
            row.extend(add);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_split_batched_values() {
        let t = Tensor::from_slice(&[2, 3], &[1f32, 2., 3., 4., 5., 6.]).unwrap();
        assert_eq!(
            rows(&Value::Tensor(t.clone()), 2).unwrap(),
            vec![vec![1., 2., 3.], vec![4., 5., 6.]]
        );
        let v = Tensor::from_slice(&[2], &[7f32, 8.]).unwrap();
        let d = Value::Dict(
            [
                ("a".to_string(), Value::Tensor(t)),
                ("b".to_string(), Value::Tensor(v)),
            ]
            .into_iter()
            .collect(),
        );
        assert_eq!(
            rows(&d, 2).unwrap(),
            vec![vec![1., 2., 3., 7.], vec![4., 5., 6., 8.]]
        );
        assert!(rows(&Value::Int(3), 2).is_err());
    }

    /// `both` with a frame stack of 2: the state goes to the f32 rows, the
    /// image's stack axis into its channels, frame-major.
    #[test]
    fn split_moves_images_apart_and_stacks_into_channels() {
        // 2 copies, k = 2 frames of 1 x 2 pixels, 1 grey channel.
        let px = Tensor::from_slice(&[2, 2, 1, 2], &[1u8, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        let state = Tensor::from_slice(&[2, 1], &[0.5f32, 1.5]).unwrap();
        let d = Value::Dict(
            [
                ("pixels".to_string(), Value::Tensor(px)),
                ("state".to_string(), Value::Tensor(state)),
            ]
            .into_iter()
            .collect(),
        );
        let s = split(&d, 2, true, true).unwrap();
        assert_eq!(s.vector, vec![vec![0.5], vec![1.5]]);
        assert_eq!(
            s.image,
            Some(ImageShape {
                height: 1,
                width: 2,
                channels: 2
            })
        );
        // Copy 0: frame 0 = [1, 2], frame 1 = [3, 4] -> pixel 0 (1, 3), pixel 1 (2, 4).
        assert_eq!(s.pixels, vec![vec![1, 3, 2, 4], vec![5, 7, 6, 8]]);
        // A single instance's RGB frame, no stack: kept as it is.
        let rgb = Tensor::from_slice(&[1, 2, 3], &[9u8, 8, 7, 6, 5, 4]).unwrap();
        let s = split(&Value::Tensor(rgb), 1, false, false).unwrap();
        assert_eq!(s.pixels, vec![vec![9, 8, 7, 6, 5, 4]]);
        assert_eq!(s.vector, vec![Vec::<f32>::new()]);
        assert_eq!(s.image.unwrap().channels, 3);
    }
}
