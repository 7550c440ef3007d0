//! Random shift, the image augmentation of DrQ and of DrQ-v2's DDPG from
//! pixels: each image of a learner batch is padded by `pad` pixels (its edge
//! repeated) and cropped back to its size at a random offset, so the nets see
//! the scene moved by up to `pad` pixels each way. `obs` and `next_obs` are
//! shifted independently; acting and evaluation see the frames as rendered.
//!
//! ```text
//! RandomShift::new(pad, shape)?.apply(&mut batch.pixels, &mut rng)
//! ```

use rand::{Rng, RngExt};

use crate::error::{Error, Result};
use crate::nets::ImageShape;

pub struct RandomShift {
    pad: usize,
    shape: ImageShape,
    /// One image: the source of the shift being written.
    scratch: Vec<u8>,
}

impl RandomShift {
    /// `pad` must leave a pixel of the image: less than its height and width.
    pub fn new(pad: usize, shape: ImageShape) -> Result<Self> {
        if pad == 0 || pad >= shape.height.min(shape.width) {
            return Err(Error::Config(format!(
                "random_shift must be in [1, {}) for {}x{} images, got {pad}",
                shape.height.min(shape.width),
                shape.height,
                shape.width
            )));
        }
        Ok(RandomShift {
            pad,
            shape,
            scratch: Vec::with_capacity(shape.len()),
        })
    }

    /// Shifts each image of `pixels` (uint8 HWC, back to back) by its own
    /// offset, drawn uniformly from `[-pad, pad]` in each direction.
    pub fn apply(&mut self, pixels: &mut [u8], rng: &mut impl Rng) {
        let pad = self.pad as i64;
        for image in pixels.chunks_exact_mut(self.shape.len()) {
            let dy = rng.random_range(-pad..=pad) as isize;
            let dx = rng.random_range(-pad..=pad) as isize;
            self.scratch.clear();
            self.scratch.extend_from_slice(image);
            shift(&self.scratch, image, self.shape, dy, dx);
        }
    }
}

/// `out[y][x] = src[y + dy][x + dx]`, coordinates clamped to the image (the
/// replicate padding); every channel moves together, stacked frames too.
fn shift(src: &[u8], out: &mut [u8], shape: ImageShape, dy: isize, dx: isize) {
    let (h, w, c) = (shape.height, shape.width, shape.channels);
    let row = w * c;
    let clamp = |v: usize, d: isize, n: usize| (v as isize + d).clamp(0, n as isize - 1) as usize;
    for y in 0..h {
        let from = &src[clamp(y, dy, h) * row..][..row];
        let to = &mut out[y * row..][..row];
        for x in 0..w {
            let sx = clamp(x, dx, w);
            to[x * c..(x + 1) * c].copy_from_slice(&from[sx * c..(sx + 1) * c]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_pcg::Pcg64;

    const SHAPE: ImageShape = ImageShape {
        height: 3,
        width: 4,
        channels: 2,
    };

    /// Pixel (y, x, ch) holds 100 y + 10 x + ch: every value names its place.
    fn image() -> Vec<u8> {
        let mut v = Vec::new();
        for y in 0..3 {
            for x in 0..4 {
                for ch in 0..2 {
                    v.push((100 * y + 10 * x + ch) as u8);
                }
            }
        }
        v
    }

    fn at(img: &[u8], y: usize, x: usize, ch: usize) -> u8 {
        img[(y * 4 + x) * 2 + ch]
    }

    #[test]
    fn a_shift_moves_the_scene_and_repeats_the_edge() {
        let src = image();
        let mut out = vec![0; src.len()];
        shift(&src, &mut out, SHAPE, 0, 0);
        assert_eq!(out, src);
        // The scene moves down 1 and right 2: out[y][x] = src[y - 1][x - 2].
        shift(&src, &mut out, SHAPE, -1, -2);
        assert_eq!(at(&out, 2, 3, 1), at(&src, 1, 1, 1));
        assert_eq!(at(&out, 1, 2, 0), at(&src, 0, 0, 0));
        // Past the top-left edge, the edge pixel repeats.
        assert_eq!(at(&out, 0, 0, 1), at(&src, 0, 0, 1));
        assert_eq!(at(&out, 0, 3, 0), at(&src, 0, 1, 0));
        assert_eq!(at(&out, 2, 1, 0), at(&src, 1, 0, 0));
        // And past the bottom-right one.
        shift(&src, &mut out, SHAPE, 5, 7);
        assert!(out
            .chunks(2)
            .all(|p| p == [at(&src, 2, 3, 0), at(&src, 2, 3, 1)]));
    }

    #[test]
    fn each_image_gets_its_own_offset_within_the_pad() {
        let (pad, n) = (2, 200);
        let src = image();
        let mut batch: Vec<u8> = src.iter().copied().cycle().take(n * src.len()).collect();
        let mut aug = RandomShift::new(pad, SHAPE).unwrap();
        aug.apply(&mut batch, &mut Pcg64::seed_from_u64(0));
        let mut seen = std::collections::BTreeSet::new();
        let mut shifted = vec![0; src.len()];
        for img in batch.chunks(src.len()) {
            // Which offset made it (on this image no two offsets coincide).
            let offsets: Vec<(isize, isize)> = (-2..=2)
                .flat_map(|dy| (-2..=2).map(move |dx| (dy, dx)))
                .filter(|&(dy, dx)| {
                    shift(&src, &mut shifted, SHAPE, dy, dx);
                    shifted == img
                })
                .collect();
            assert!(!offsets.is_empty(), "not a shift of at most {pad}: {img:?}");
            seen.extend(offsets);
        }
        // All 25 offsets are drawn over 200 images.
        assert_eq!(seen.len(), 25);
    }

    #[test]
    fn a_pad_that_leaves_no_pixel_is_a_config_error() {
        assert!(RandomShift::new(0, SHAPE).is_err());
        assert!(RandomShift::new(3, SHAPE).is_err());
        assert!(RandomShift::new(2, SHAPE).is_ok());
    }
}
