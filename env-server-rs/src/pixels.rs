//! The image operations of the Python server's pixel observations, written
//! by hand after OpenCV's `resize(..., INTER_AREA)` and
//! `cvtColor(..., COLOR_RGB2GRAY)` on uint8 images (this crate does not
//! depend on OpenCV). The tests check them against values cv2 gave.

/// A uint8 image `[height, width, channels]`, row-major.
pub(crate) struct Image<'a> {
    pub data: &'a [u8],
    pub height: usize,
    pub width: usize,
    pub channels: usize,
}

/// cv2's INTER_AREA resize: area averaging when neither side grows; else
/// OpenCV's bilinear variant of it, in its fixed point (11 fraction bits).
pub(crate) fn resize_area(image: &Image, height: usize, width: usize) -> Vec<u8> {
    if image.height >= height && image.width >= width {
        average(image, height, width)
    } else {
        bilinear(image, height, width)
    }
}

/// OpenCV's fixed-point RGB to gray: Y = (4899 R + 9617 G + 1868 B + 2^13) >> 14.
pub(crate) fn rgb_to_gray(rgb: &[u8]) -> Vec<u8> {
    rgb.chunks_exact(3)
        .map(|p| {
            let y = p[0] as u32 * 4899 + p[1] as u32 * 9617 + p[2] as u32 * 1868 + 8192;
            (y >> 14) as u8
        })
        .collect()
}

/// For each output index, the source indices it covers and their shares
/// (OpenCV's `computeResizeAreaTab`).
fn area_weights(src: usize, dst: usize) -> Vec<Vec<(usize, f64)>> {
    let scale = src as f64 / dst as f64;
    (0..dst)
        .map(|d| {
            let f1 = d as f64 * scale;
            let f2 = f1 + scale;
            let cell = scale.min(src as f64 - f1);
            let s2 = (f2.floor() as usize).min(src - 1);
            let s1 = (f1.ceil() as usize).min(s2);
            let mut w = Vec::new();
            if s1 as f64 - f1 > 1e-3 {
                w.push((s1 - 1, (s1 as f64 - f1) / cell));
            }
            w.extend((s1..s2).map(|s| (s, 1.0 / cell)));
            if f2 - s2 as f64 > 1e-3 {
                w.push((s2, (f2 - s2 as f64).min(1.0).min(cell) / cell));
            }
            w
        })
        .collect()
}

fn average(image: &Image, height: usize, width: usize) -> Vec<u8> {
    let (rows, cols) = (
        area_weights(image.height, height),
        area_weights(image.width, width),
    );
    let c = image.channels;
    let mut out = Vec::with_capacity(height * width * c);
    for row in &rows {
        for col in &cols {
            for ch in 0..c {
                let mut sum = 0.0;
                for &(y, wy) in row {
                    for &(x, wx) in col {
                        sum += wy * wx * image.data[(y * image.width + x) * c + ch] as f64;
                    }
                }
                out.push(sum.round_ties_even().clamp(0.0, 255.0) as u8);
            }
        }
    }
    out
}

const COEF_SCALE: f32 = 2048.0;

/// For each output index, its two source indices and fixed-point weights, as
/// OpenCV's resize computes them in INTER_AREA's bilinear mode.
fn linear_weights(src: usize, dst: usize) -> Vec<[(usize, i64); 2]> {
    let inv_scale = dst as f64 / src as f64;
    let scale = 1.0 / inv_scale;
    (0..dst)
        .map(|d| {
            let mut s = (d as f64 * scale).floor() as usize;
            let mut f = ((d + 1) as f64 - (s + 1) as f64 * inv_scale) as f32;
            f = if f <= 0.0 { 0.0 } else { f - f.floor() };
            if s >= src - 1 {
                (s, f) = (src - 1, 0.0);
            }
            let fixed = |a: f32| (a * COEF_SCALE).round_ties_even() as i64;
            [(s, fixed(1.0 - f)), ((s + 1).min(src - 1), fixed(f))]
        })
        .collect()
}

fn bilinear(image: &Image, height: usize, width: usize) -> Vec<u8> {
    let (rows, cols) = (
        linear_weights(image.height, height),
        linear_weights(image.width, width),
    );
    let c = image.channels;
    let mut out = Vec::with_capacity(height * width * c);
    for row in &rows {
        for col in &cols {
            for ch in 0..c {
                let mut sum = 0i64;
                for &(y, wy) in row {
                    let across: i64 = col
                        .iter()
                        .map(|&(x, wx)| wx * image.data[(y * image.width + x) * c + ch] as i64)
                        .sum();
                    sum += wy * across;
                }
                out.push(((sum + (1 << 21)) >> 22).clamp(0, 255) as u8);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(got: &[u8], want: &[u8]) {
        assert_eq!(got.len(), want.len());
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!(
                g.abs_diff(*w) <= 1,
                "pixel {i}: {g}, cv2 {w}\n{got:?}\n{want:?}"
            );
        }
    }

    /// `(53 y + 29 x + 71 ch) % 256`, the image the cv2 calls below were given
    /// (`np.meshgrid(..., indexing="ij")`, as uint8).
    fn ramp(height: usize, width: usize, channels: usize) -> Vec<u8> {
        let mut data = Vec::new();
        for y in 0..height {
            for x in 0..width {
                for ch in 0..channels {
                    data.push(((y * 53 + x * 29 + ch * 71) % 256) as u8);
                }
            }
        }
        data
    }

    fn resized(h: usize, w: usize, c: usize, out_h: usize, out_w: usize) -> Vec<u8> {
        let data = ramp(h, w, c);
        let image = Image {
            data: &data,
            height: h,
            width: w,
            channels: c,
        };
        resize_area(&image, out_h, out_w)
    }

    #[test]
    fn downscale_by_a_fraction_averages_areas() {
        // cv2.resize(ramp(4, 6, 3), (4, 3), interpolation=cv2.INTER_AREA)
        let want = [
            23, 94, 165, 62, 133, 204, 110, 181, 124, 149, 177, 35, 89, 160, 188, 128, 199, 142,
            176, 119, 62, 215, 72, 101, 155, 162, 84, 194, 73, 80, 178, 57, 128, 89, 96, 167,
        ];
        close(&resized(4, 6, 3, 3, 4), &want);
    }

    #[test]
    fn downscale_by_two_averages_blocks() {
        // cv2.resize(ramp(6, 6, 1)[:, :, 0], (3, 3), interpolation=cv2.INTER_AREA)
        let want = [41, 99, 157, 147, 205, 135, 125, 55, 113];
        close(&resized(6, 6, 1, 3, 3), &want);
    }

    #[test]
    fn upscale_is_bilinear() {
        // cv2.resize(ramp(2, 3, 3), (4, 5), interpolation=cv2.INTER_AREA)
        let want = [
            0, 71, 142, 19, 90, 161, 39, 110, 181, 58, 129, 200, 0, 71, 142, 19, 90, 161, 39, 110,
            181, 58, 129, 200, 27, 98, 169, 46, 117, 188, 65, 136, 207, 85, 156, 227, 53, 124, 195,
            72, 143, 214, 92, 163, 234, 111, 182, 253, 53, 124, 195, 72, 143, 214, 92, 163, 234,
            111, 182, 253,
        ];
        close(&resized(2, 3, 3, 5, 4), &want);
    }

    #[test]
    fn one_side_up_one_down_is_bilinear_on_both() {
        // cv2.resize(ramp(4, 2, 1)[:, :, 0], (5, 2), interpolation=cv2.INTER_AREA)
        let want = [27, 27, 41, 56, 56, 133, 133, 147, 162, 162];
        close(&resized(4, 2, 1, 2, 5), &want);
    }

    #[test]
    fn gray_is_opencvs_fixed_point() {
        let rgb = [
            0, 0, 0, 255, 255, 255, 255, 0, 0, 0, 255, 0, 0, 0, 255, 12, 200, 97, 250, 3, 128,
        ];
        // cv2.cvtColor(np.array([rgb], np.uint8).reshape(1, 7, 3), cv2.COLOR_RGB2GRAY)
        assert_eq!(rgb_to_gray(&rgb), [0, 255, 76, 150, 29, 132, 91]);
    }
}
