//! Convolution as im2col + gemm, with its own backward, channels-last.
//!
//! candle's `conv2d` backward (a `conv_transpose2d` for the input gradient,
//! a transposed `conv2d` for the kernel's) made the Table II net's training
//! step 4.3x PyTorch's time. Here the forward copies every receptive field
//! into a row of a `[rows, k]` matrix (im2col) and multiplies it by the
//! kernel with candle's gemm; the backward is two more gemms and the
//! scatter-add back (col2im), skipped when the input needs no gradient (the
//! first layer, whose input is the image).
//!
//! Layouts: input `[B, H, W, C]` (NHWC, what the env-server sends), kernel
//! `[KH, KW, C, OC]` (HWIO), output `[B, OH, OW, OC]`, no padding, no
//! dilation, one stride for both axes. In NHWC a receptive field's row `ky`
//! is one contiguous run of `KW * C` values, so im2col is a few memcpys per
//! output pixel, and the gemm's `[rows, OC]` result is already the NHWC
//! output: no transpose anywhere.

use std::sync::Mutex;

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp2, Device, Layout, Shape, Tensor};

use crate::nets::host::with_f32;
use crate::nets::inplace;
use crate::{Error, Result};

/// `x [B, H, W, C] (*) w [KH, KW, C, OC] -> [B, OH, OW, OC]` with stride
/// `stride` and no padding, recorded for backprop through both arguments.
pub fn conv2d(x: &Tensor, w: &Tensor, stride: usize) -> Result<Tensor> {
    let g = Geom::new(x.dims(), w.dims(), stride)?;
    let op = Conv {
        g,
        cols: Mutex::new(None),
    };
    Ok(x.contiguous()?.apply_op2(&w.contiguous()?, op)?)
}

/// The sizes of one convolution.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Geom {
    b: usize,
    h: usize,
    w: usize,
    c: usize,
    kh: usize,
    kw: usize,
    oc: usize,
    stride: usize,
    oh: usize,
    ow: usize,
}

impl Geom {
    fn new(x: &[usize], w: &[usize], stride: usize) -> Result<Geom> {
        let bad =
            |why: &str| Error::Shape(format!("conv2d of {x:?} by {w:?}, stride {stride}: {why}"));
        let (&[b, h, wd, c], &[kh, kw, wc, oc]) = (x, w) else {
            return Err(bad("expected an NHWC input and an HWIO kernel"));
        };
        if wc != c {
            return Err(bad("the kernel's input channels differ from the input's"));
        }
        if stride == 0 || kh == 0 || kw == 0 || oc == 0 || b == 0 {
            return Err(bad("zero size or stride"));
        }
        if kh > h || kw > wd {
            return Err(bad("the kernel is larger than the image"));
        }
        Ok(Geom {
            b,
            h,
            w: wd,
            c,
            kh,
            kw,
            oc,
            stride,
            oh: (h - kh) / stride + 1,
            ow: (wd - kw) / stride + 1,
        })
    }

    /// Rows of the im2col matrix: one per output pixel.
    fn rows(&self) -> usize {
        self.b * self.oh * self.ow
    }

    /// Columns of the im2col matrix: one receptive field, `(ky, kx, c)` order.
    fn k(&self) -> usize {
        self.kh * self.kw * self.c
    }

    fn out_shape(&self) -> Shape {
        Shape::from((self.b, self.oh, self.ow, self.oc))
    }

    /// Calls `f(cols_offset, input_offset, len)` for every contiguous run an
    /// output pixel reads (row `ky` of its receptive field), in the order of
    /// the im2col matrix, whose every entry they cover once.
    fn for_each_run(&self, mut f: impl FnMut(usize, usize, usize)) {
        let run = self.kw * self.c;
        let k = self.k();
        let mut row = 0;
        for b in 0..self.b {
            for oy in 0..self.oh {
                for ox in 0..self.ow {
                    for ky in 0..self.kh {
                        let y = oy * self.stride + ky;
                        let src = ((b * self.h + y) * self.w + ox * self.stride) * self.c;
                        f(row + ky * run, src, run);
                    }
                    row += k;
                }
            }
        }
    }

    /// `x [B, H, W, C]` -> `cols [rows, k]`.
    fn im2col(&self, x: &[f32]) -> Vec<f32> {
        // The runs come in order and cover every entry: appended, not zeroed first.
        let mut cols = Vec::with_capacity(self.rows() * self.k());
        self.for_each_run(|dst, src, n| {
            debug_assert_eq!(dst, cols.len());
            cols.extend_from_slice(&x[src..src + n]);
        });
        cols
    }

    /// The adjoint of [`Geom::im2col`]: sums every column entry back into the
    /// input pixel it was copied from.
    fn col2im(&self, cols: &[f32]) -> Vec<f32> {
        let mut x = vec![0f32; self.b * self.h * self.w * self.c];
        self.for_each_run(|src, dst, n| {
            for (d, s) in x[dst..dst + n].iter_mut().zip(&cols[src..src + n]) {
                *d += s;
            }
        });
        x
    }
}

struct Conv {
    g: Geom,
    /// The forward's im2col matrix, kept for the kernel gradient (the op
    /// lives as long as the graph; without one it is dropped at once).
    cols: Mutex<Option<Vec<f32>>>,
}

impl CustomOp2 for Conv {
    fn name(&self) -> &'static str {
        "im2col-conv2d"
    }

    fn cpu_fwd(
        &self,
        x: &CpuStorage,
        x_l: &Layout,
        w: &CpuStorage,
        w_l: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = &self.g;
        let cols = CpuStorage::F32(g.im2col(inplace::f32_slice(x, x_l)?));
        if !w_l.is_contiguous() {
            candle_core::bail!("{}: the kernel must be contiguous", self.name());
        }
        let w_2d = Layout::contiguous_with_offset((g.k(), g.oc), w_l.start_offset());
        let out = cols.matmul(
            w,
            (1, g.rows(), g.oc, g.k()),
            &Layout::contiguous((g.rows(), g.k())),
            &w_2d,
        )?;
        if let CpuStorage::F32(cols) = cols {
            *self.cols.lock().expect("im2col cache poisoned") = Some(cols);
        }
        Ok((out, g.out_shape()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _out: &Tensor,
        grad_out: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let g = &self.g;
        let dy = grad_out.contiguous()?.reshape((g.rows(), g.oc))?;
        let dw = if w.track_op() {
            let cached = self.cols.lock().expect("im2col cache poisoned").take();
            // A second backward through the same graph recomputes it.
            let cols = match cached {
                Some(cols) => cols,
                None => with_f32(x, |x| g.im2col(x))?,
            };
            let cols = Tensor::from_vec(cols, (g.rows(), g.k()), &Device::Cpu)?;
            Some(cols.t()?.matmul(&dy)?.reshape(w.shape())?)
        } else {
            None
        };
        let dx = if x.track_op() {
            let w_2d = w.detach().reshape((g.k(), g.oc))?;
            let dcols = dy.matmul(&w_2d.t()?)?;
            let dx = with_f32(&dcols, |d| g.col2im(d))?;
            Some(Tensor::from_vec(dx, x.shape(), &Device::Cpu)?)
        } else {
            None
        };
        Ok((dx, dw))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::weighted_grads;
    use candle_core::Var;
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    fn random(rng: &mut Pcg64, shape: &[usize]) -> Tensor {
        let n = shape.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    fn assert_close(a: &Tensor, b: &Tensor, tol: f32, what: &str) {
        assert_eq!(a.dims(), b.dims(), "{what}");
        let a: Vec<f32> = a.flatten_all().unwrap().to_vec1().unwrap();
        let b: Vec<f32> = b.flatten_all().unwrap().to_vec1().unwrap();
        let scale = b.iter().fold(1f32, |m, x| m.max(x.abs()));
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!((x - y).abs() <= tol * scale, "{what}[{i}]: {x} vs {y}");
        }
    }

    /// Forward, input gradient and kernel gradient against candle's own
    /// `conv2d` (NCHW / OIHW, permuted), on the three Table II layer shapes
    /// and an odd one whose stride leaves pixels unread.
    #[test]
    fn matches_candle_conv2d_forward_and_gradients() {
        let mut rng = Pcg64::seed_from_u64(3);
        // (B, H, W, C, K, OC, stride)
        for (b, h, wd, c, k, oc, s) in [
            (2, 84, 84, 3, 8, 32, 4),
            (2, 20, 20, 32, 4, 64, 2),
            (3, 9, 9, 64, 3, 64, 1),
            (2, 11, 8, 5, 3, 7, 3),
        ] {
            let x = Var::from_tensor(&random(&mut rng, &[b, h, wd, c])).unwrap();
            let w = Var::from_tensor(&random(&mut rng, &[k, k, c, oc])).unwrap();
            let ours = conv2d(&x, &w, s).unwrap();
            let theirs = x
                .permute((0, 3, 1, 2))
                .unwrap()
                .contiguous()
                .unwrap()
                .conv2d(
                    &w.permute((3, 2, 0, 1)).unwrap().contiguous().unwrap(),
                    0,
                    s,
                    1,
                    1,
                )
                .unwrap()
                .permute((0, 2, 3, 1))
                .unwrap();
            let what = format!("{b}x{h}x{wd}x{c} k{k} oc{oc} s{s}");
            assert_close(&ours, &theirs, 1e-5, &format!("forward {what}"));
            // A loss with a different weight on every output.
            let r = random(&mut rng, ours.dims());
            let (g_ours, g_theirs) = (weighted_grads(&ours, &r), weighted_grads(&theirs, &r));
            for (v, name) in [(&x, "input"), (&w, "kernel")] {
                let a = g_ours.get(v.as_tensor()).unwrap();
                let t = g_theirs.get(v.as_tensor()).unwrap();
                assert_close(a, t, 1e-5, &format!("{name} gradient {what}"));
            }
        }
    }

    #[test]
    fn no_input_gradient_for_a_constant_input_and_repeatable_backward() {
        let mut rng = Pcg64::seed_from_u64(4);
        let x = random(&mut rng, &[1, 6, 6, 2]);
        let w = Var::from_tensor(&random(&mut rng, &[3, 3, 2, 4])).unwrap();
        let y = conv2d(&x, &w, 1).unwrap();
        assert_eq!(y.dims(), [1, 4, 4, 4]);
        let loss = y.sum_all().unwrap();
        let grads = loss.backward().unwrap();
        assert!(grads.get(&x).is_none());
        let dw = |grads: &candle_core::backprop::GradStore| -> Vec<f32> {
            let g = grads.get(w.as_tensor()).unwrap();
            g.flatten_all().unwrap().to_vec1().unwrap()
        };
        // The second backward has no cached im2col matrix and recomputes it.
        assert_eq!(dw(&grads), dw(&loss.backward().unwrap()));
    }

    #[test]
    fn rejects_bad_shapes() {
        let x = Tensor::zeros((1, 5, 5, 3), candle_core::DType::F32, &Device::Cpu).unwrap();
        for (w, s) in [((3, 3, 2, 4), 1), ((6, 6, 3, 4), 1), ((3, 3, 3, 4), 0)] {
            let w = Tensor::zeros(w, candle_core::DType::F32, &Device::Cpu).unwrap();
            assert!(conv2d(&x, &w, s).is_err());
        }
        let flat = x.flatten_all().unwrap();
        let w = Tensor::zeros((3, 3, 3, 4), candle_core::DType::F32, &Device::Cpu).unwrap();
        assert!(conv2d(&flat, &w, 1).is_err());
    }
}
