//! The convolutional nets: Table VII's image feature extractor (three
//! Conv2d + BatchNorm2d + ReLU layers) and an MLP head over it: Table II's
//! Q net here, Table VI's actor and critics in `policy::Nets::conv`.
//!
//! # Public API
//!
//! ```text
//! ImageShape { height, width, channels }     // one observation, HWC; channels = colours x frame stack
//! images(pixels: &[u8], rows, shape) -> Tensor   // uint8 HWC rows -> f32 [rows, H, W, C] in [0, 1]
//! ConvNet::q_net(shape, extra_dim, n_actions, seed)  // Table II: [conv, extra] -> 512 -> n_actions
//! ConvNet::new(shape, &TABLE_VII, extra_dim, &hidden, out_dim, Output, seed)  // any other head
//! ConvNet::on_encoder(net.conv(), head, seed)   // a head on another net's stack (shared_encoder)
//! net.forward(&images, extra: Option<&Tensor>, Mode::Train | Mode::Eval) -> [rows, out]  // recorded for backprop
//! net.forward_no_grad(&images, extra) -> [rows, out]   // Mode::Eval, no graph: acting, target values
//! net.conv().encode(&images) -> Features      // the stack's detached features, marked as its own
//! net.forward_known(&images, Some(&features), extra, mode: Option<Mode>)   // either pass, reusing them
//! net.vars()                 // trained parameters, for Adam
//! net.named_vars() / net.named_buffers() / net.named_state()   // checkpoint names (buffers: BatchNorm running stats)
//! net.copy_from(&src) / net.blend_from(&src, eta)   // target updates (parameters and running stats)
//! ```
//!
//! - **Images** are uint8 `[rows, H, W, C]`, the env-server's HWC layout
//!   with frame stacking concatenating channels, scaled by 1/255 on the way
//!   in by [`images`]. Activations stay channels-last (NHWC) throughout, so
//!   the flattened features are in `(y, x, channel)` order (PyTorch's NCHW
//!   flatten is a permutation of that: the same function class).
//! - **`extra`** is the vector concatenated beside the image features,
//!   `[rows, extra_dim]`: for the critic the action then the proprioceptive
//!   vector (`Tensor::cat(&[action, proprio], 1)`); for the actor the
//!   proprioceptive vector; `None` when `extra_dim` is 0.
//! - **Modes**: online nets `Mode::Train` in updates (batch statistics, the
//!   running statistics move), `forward_no_grad` (running statistics) for
//!   acting; target nets only `forward_no_grad`. `forward(.., Mode::Eval)`
//!   records a graph with the running statistics (e.g. the critic inside the
//!   actor's loss, if the caller wants it fixed).
//! - **Features** computed once serve every detached pass of a net on the
//!   same stack (the stack's weights name it): a shared-encoder actor's
//!   input carries them to critic 0 inside the actor's loss and, for the
//!   targets, from the target actor to the target critic.
//! - **Outputs**: Tables II and VI put a ReLU on the Q and critic outputs;
//!   as in `Mlp`, we leave them linear (a ReLU clamps values at 0). The actor's
//!   output is tanh, in [-1, 1], to be rescaled to the action bounds.
//! - **Convolutions** have no bias: BatchNorm's beta absorbs it (in training
//!   mode its gradient is exactly 0). Kernels are HWIO `[k, k, C_in, C_out]`,
//!   initialised like PyTorch's `Conv2d`, `U(-1/sqrt(fan_in), 1/sqrt(fan_in))`
//!   with `fan_in = k * k * C_in`, from a PCG stream seeded by `seed`; the
//!   head is an [`Mlp`] (its own init) seeded from the same stream.
//! - **Names**: `conv.{i}.weight`, `conv.{i}.bn.{weight,bias}`,
//!   `conv.{i}.bn.{running_mean,running_var}`, `head.layers.{j}.{weight,bias}`.
//!   `named_state()` is every tensor a checkpoint needs (vars then buffers);
//!   restore with `var.set(&tensor)` on each.

use candle_core::{DType, Device, Tensor, TensorId, Var};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

use super::batch_norm::{BatchNorm2d, Mode};
use super::im2col;
use super::mlp::{uniform, Blend, FirstHidden, Mlp};
use crate::{Error, Result};

/// One observation's image, height x width x channels (HWC).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageShape {
    pub height: usize,
    pub width: usize,
    /// Colour channels times the frame stack.
    pub channels: usize,
}

impl ImageShape {
    pub fn len(&self) -> usize {
        self.height * self.width * self.channels
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One Conv2d + BatchNorm2d + ReLU layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvLayer {
    pub out_channels: usize,
    pub kernel: usize,
    pub stride: usize,
}

/// Table VII (and Table II's first three layers).
pub const TABLE_VII: [ConvLayer; 3] = [
    ConvLayer {
        out_channels: 32,
        kernel: 8,
        stride: 4,
    },
    ConvLayer {
        out_channels: 64,
        kernel: 4,
        stride: 2,
    },
    ConvLayer {
        out_channels: 64,
        kernel: 3,
        stride: 1,
    },
];

/// Which convolution the stack runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ConvKernel {
    /// [`im2col::conv2d`], ours (the default).
    #[default]
    Im2col,
    /// candle's `conv2d` (NCHW, so permuted in and out): the reference that
    /// the benchmark and the tests compare with.
    Candle,
}

/// What the head's output goes through.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    Linear,
    Tanh,
}

/// uint8 HWC images, `rows` of them back to back, as f32 `[rows, H, W, C]`
/// in [0, 1] (`x / 255`, as PyTorch's `float() / 255`).
pub fn images(pixels: &[u8], rows: usize, shape: ImageShape) -> Result<Tensor> {
    if rows == 0 || pixels.len() != rows * shape.len() {
        return Err(Error::Shape(format!(
            "{} pixel values for {rows} images of {shape:?}",
            pixels.len()
        )));
    }
    let v: Vec<f32> = pixels.iter().map(|&p| p as f32 / 255.0).collect();
    Ok(Tensor::from_vec(
        v,
        (rows, shape.height, shape.width, shape.channels),
        &Device::Cpu,
    )?)
}

#[derive(Clone)]
struct Block {
    layer: ConvLayer,
    weight: Var,
    bn: BatchNorm2d,
}

/// The image feature extractor: `[rows, H, W, C] -> [rows, features]`.
/// A clone shares the weights and running statistics (candle's `Var`s).
#[derive(Clone)]
pub struct ConvStack {
    input: ImageShape,
    blocks: Vec<Block>,
    /// The last layer's output, `(height, width, channels)`.
    out: (usize, usize, usize),
    kernel: ConvKernel,
}

impl ConvStack {
    pub fn new(input: ImageShape, layers: &[ConvLayer], rng: &mut Pcg64) -> Result<ConvStack> {
        let (mut h, mut w, mut c) = (input.height, input.width, input.channels);
        if layers.is_empty() || input.is_empty() {
            return Err(Error::Config(format!(
                "a conv stack needs layers and a non-empty image, got {layers:?} on {input:?}"
            )));
        }
        let mut blocks = Vec::with_capacity(layers.len());
        for (i, &layer) in layers.iter().enumerate() {
            let ConvLayer {
                out_channels,
                kernel: k,
                stride,
            } = layer;
            if out_channels == 0 || k == 0 || stride == 0 || k > h || k > w {
                return Err(Error::Config(format!(
                    "conv layer {i} {layer:?} does not fit its {h}x{w}x{c} input"
                )));
            }
            let bound = 1.0 / ((k * k * c) as f64).sqrt();
            let weight = Var::from_tensor(&uniform(rng, (k, k, c, out_channels), bound)?)?;
            blocks.push(Block {
                layer,
                weight,
                bn: BatchNorm2d::new(out_channels)?.with_relu(),
            });
            (h, w, c) = ((h - k) / stride + 1, (w - k) / stride + 1, out_channels);
        }
        Ok(ConvStack {
            input,
            blocks,
            out: (h, w, c),
            kernel: ConvKernel::default(),
        })
    }

    pub fn input(&self) -> ImageShape {
        self.input
    }

    /// The length of the flattened feature vector.
    pub fn features(&self) -> usize {
        self.out.0 * self.out.1 * self.out.2
    }

    /// Recorded for backprop; `mode` is BatchNorm's.
    pub fn forward(&self, x: &Tensor, mode: Mode) -> Result<Tensor> {
        self.run(x, Some(mode))
    }

    /// Evaluation mode, no graph.
    pub fn forward_no_grad(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, None)
    }

    /// [`ConvStack::forward_no_grad`], marked as this stack's on these images.
    pub fn encode(&self, x: &Tensor) -> Result<Features> {
        Ok(Features {
            stack: self.id(),
            images: x.id(),
            values: self.forward_no_grad(x)?,
        })
    }

    /// Names the weights; a clone (a borrowed stack) has the same.
    fn id(&self) -> TensorId {
        self.blocks[0].weight.id()
    }

    /// `mode: None` is the detached evaluation pass.
    fn run(&self, x: &Tensor, mode: Option<Mode>) -> Result<Tensor> {
        let s = self.input;
        let rows = x.dims().first().copied().unwrap_or(0);
        if x.dims() != [rows, s.height, s.width, s.channels] || rows == 0 {
            return Err(Error::Shape(format!(
                "images {:?} for a conv stack on {s:?}",
                x.dims()
            )));
        }
        let mut h = x.clone();
        for b in &self.blocks {
            let w = match mode {
                Some(_) => b.weight.as_tensor().clone(),
                None => b.weight.as_tensor().detach(),
            };
            let y = match self.kernel {
                ConvKernel::Im2col => im2col::conv2d(&h, &w, b.layer.stride)?,
                ConvKernel::Candle => candle_conv2d(&h, &w, b.layer.stride)?,
            };
            h = match mode {
                Some(mode) => b.bn.forward(&y, mode)?,
                None => b.bn.forward_no_grad(&y)?,
            };
        }
        Ok(h.reshape((rows, self.features()))?)
    }

    /// `(name, var)`: `conv.{i}.weight`, `conv.{i}.bn.weight`, `conv.{i}.bn.bias`.
    pub fn named_vars(&self) -> Vec<(String, Var)> {
        let mut out = Vec::with_capacity(3 * self.blocks.len());
        for (i, b) in self.blocks.iter().enumerate() {
            out.push((format!("conv.{i}.weight"), b.weight.clone()));
            for (n, v) in b.bn.named_vars() {
                out.push((format!("conv.{i}.bn.{n}"), v.clone()));
            }
        }
        out
    }

    /// `(name, var)`: `conv.{i}.bn.running_mean`, `conv.{i}.bn.running_var`.
    pub fn named_buffers(&self) -> Vec<(String, Var)> {
        let mut out = Vec::with_capacity(2 * self.blocks.len());
        for (i, b) in self.blocks.iter().enumerate() {
            for (n, v) in b.bn.named_buffers() {
                out.push((format!("conv.{i}.bn.{n}"), v.clone()));
            }
        }
        out
    }
}

/// candle's `conv2d` on NHWC / HWIO tensors, permuted to its NCHW / OIHW.
fn candle_conv2d(x: &Tensor, w: &Tensor, stride: usize) -> Result<Tensor> {
    let x = x.permute((0, 3, 1, 2))?.contiguous()?;
    let w = w.permute((3, 2, 0, 1))?.contiguous()?;
    Ok(x.conv2d(&w, 0, stride, 1, 1)?
        .permute((0, 2, 3, 1))?
        .contiguous()?)
}

/// A [`ConvNet`]'s head: `extra` values beside the conv features, the
/// `hidden` layers, then `out` values through `output`.
#[derive(Debug, Clone, Copy)]
pub struct HeadShape<'a> {
    pub extra: usize,
    pub hidden: &'a [usize],
    pub out: usize,
    pub output: Output,
}

/// Images' features from a stack's detached evaluation pass, marked with
/// the stack that ran it and the images tensor it ran on, so that a pass of
/// another net on the same stack and images can take them instead of
/// running it again.
#[derive(Clone)]
pub struct Features {
    stack: TensorId,
    images: TensorId,
    values: Tensor,
}

/// Whose conv stack a [`ConvNet`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Encoder {
    /// Its own: trained, saved and blended with the head.
    Own,
    /// Another net's: run detached in evaluation mode; the owner trains,
    /// saves and blends it.
    Borrowed,
}

/// A conv stack, optionally a vector beside its features, and an MLP head.
pub struct ConvNet {
    conv: ConvStack,
    encoder: Encoder,
    head: Mlp,
    extra: usize,
    output: Output,
}

impl ConvNet {
    /// Table II: Table VII's stack, the `extra` (proprioceptive) values
    /// beside its features, then 512, then the action values (linear).
    pub fn q_net(image: ImageShape, extra: usize, n_actions: usize, seed: u64) -> Result<ConvNet> {
        ConvNet::new(
            image,
            &TABLE_VII,
            extra,
            &[512],
            n_actions,
            Output::Linear,
            seed,
        )
    }

    pub fn new(
        image: ImageShape,
        layers: &[ConvLayer],
        extra: usize,
        hidden: &[usize],
        out: usize,
        output: Output,
        seed: u64,
    ) -> Result<ConvNet> {
        let mut rng = Pcg64::seed_from_u64(seed);
        let conv = ConvStack::new(image, layers, &mut rng)?;
        let head = HeadShape {
            extra,
            hidden,
            out,
            output,
        };
        ConvNet::with_conv(conv, Encoder::Own, head, rng.random())
    }

    /// A head on `conv`'s features, sharing its weights but not training
    /// them: its gradients stop at the features, its parameters and
    /// checkpoint tensors are the head's alone.
    pub fn on_encoder(conv: &ConvStack, head: HeadShape, seed: u64) -> Result<ConvNet> {
        ConvNet::with_conv(conv.clone(), Encoder::Borrowed, head, seed)
    }

    fn with_conv(conv: ConvStack, encoder: Encoder, h: HeadShape, seed: u64) -> Result<ConvNet> {
        let mut sizes = vec![conv.features() + h.extra];
        sizes.extend_from_slice(h.hidden);
        sizes.push(h.out);
        Ok(ConvNet {
            head: Mlp::new(&sizes, seed)?,
            conv,
            encoder,
            extra: h.extra,
            output: h.output,
        })
    }

    /// The same net with its head's first hidden layer going through `first`.
    pub fn with_first_hidden(mut self, first: FirstHidden) -> ConvNet {
        self.head = self.head.with_first_hidden(first);
        self
    }

    /// The same net running `kernel`'s convolution.
    pub fn with_kernel(mut self, kernel: ConvKernel) -> ConvNet {
        self.conv.kernel = kernel;
        self
    }

    pub fn conv(&self) -> &ConvStack {
        &self.conv
    }

    pub fn head(&self) -> &Mlp {
        &self.head
    }

    pub fn extra_dim(&self) -> usize {
        self.extra
    }

    pub fn out_dim(&self) -> usize {
        self.head.out_dim()
    }

    /// `images [rows, H, W, C]` (see [`images`]) and `extra [rows, extra_dim]`
    /// -> `[rows, out]`, recorded for backprop.
    pub fn forward(&self, images: &Tensor, extra: Option<&Tensor>, mode: Mode) -> Result<Tensor> {
        self.forward_known(images, None, extra, Some(mode))
    }

    /// Evaluation mode, no graph (acting, target values).
    pub fn forward_no_grad(&self, images: &Tensor, extra: Option<&Tensor>) -> Result<Tensor> {
        self.forward_known(images, None, extra, None)
    }

    /// [`ConvNet::forward`] in `Some(mode)`, [`ConvNet::forward_no_grad`]
    /// for `None`, taking the images' features from `known` where this
    /// net's stack computed them from these `images` and the pass runs the
    /// stack detached.
    pub fn forward_known(
        &self,
        images: &Tensor,
        known: Option<&Features>,
        extra: Option<&Tensor>,
        mode: Option<Mode>,
    ) -> Result<Tensor> {
        let features = match (mode, self.encoder) {
            (Some(mode), Encoder::Own) => self.conv.forward(images, mode)?,
            _ => match known {
                Some(f) if f.stack == self.conv.id() && f.images == images.id() => f.values.clone(),
                _ => self.conv.forward_no_grad(images)?,
            },
        };
        let x = self.head_input(features, extra)?;
        let y = match mode {
            Some(_) => self.head.forward(&x)?,
            None => self.head.forward_no_grad(&x)?,
        };
        self.finish(y)
    }

    /// Whether the stack is another net's (see [`ConvNet::on_encoder`]).
    pub fn borrows_encoder(&self) -> bool {
        self.encoder == Encoder::Borrowed
    }

    fn head_input(&self, features: Tensor, extra: Option<&Tensor>) -> Result<Tensor> {
        let rows = features.dims()[0];
        match extra {
            None if self.extra == 0 => Ok(features),
            Some(e) if self.extra > 0 && e.dims() == [rows, self.extra] => {
                Ok(Tensor::cat(&[&features, &e.to_dtype(DType::F32)?], 1)?)
            }
            _ => Err(Error::Shape(format!(
                "the net takes [{rows}, {}] beside the images, got {:?}",
                self.extra,
                extra.map(Tensor::dims)
            ))),
        }
    }

    fn finish(&self, y: Tensor) -> Result<Tensor> {
        Ok(match self.output {
            Output::Linear => y,
            Output::Tanh => y.tanh()?,
        })
    }

    /// Trained parameters: the conv stack's (unless borrowed), then the
    /// head's (`head.` prefix).
    pub fn named_vars(&self) -> Vec<(String, Var)> {
        let mut out = match self.encoder {
            Encoder::Own => self.conv.named_vars(),
            Encoder::Borrowed => Vec::new(),
        };
        out.extend(
            self.head
                .named_vars()
                .map(|(n, v)| (format!("head.{n}"), v.clone())),
        );
        out
    }

    /// The parameters in the order of [`ConvNet::named_vars`] (for Adam).
    pub fn vars(&self) -> Vec<Var> {
        self.named_vars().into_iter().map(|(_, v)| v).collect()
    }

    /// BatchNorm running statistics (none if the stack is borrowed): saved,
    /// restored and target-updated, never trained.
    pub fn named_buffers(&self) -> Vec<(String, Var)> {
        match self.encoder {
            Encoder::Own => self.conv.named_buffers(),
            Encoder::Borrowed => Vec::new(),
        }
    }

    /// Everything a checkpoint holds: [`ConvNet::named_vars`] then
    /// [`ConvNet::named_buffers`].
    pub fn named_state(&self) -> Vec<(String, Var)> {
        let mut out = self.named_vars();
        out.extend(self.named_buffers());
        out
    }

    /// Copies every parameter and running statistic of `src` (same shapes).
    pub fn copy_from(&self, src: &ConvNet) -> Result<()> {
        self.blend_from(src, 1.0)
    }

    /// `theta <- eta * theta_src + (1 - eta) * theta` in place, for the
    /// parameters and the running statistics alike (a target net in
    /// evaluation mode normalises with its own running statistics, so they
    /// must follow the online net's).
    pub fn blend_from(&self, src: &ConvNet, eta: f32) -> Result<()> {
        let (dst, src) = (self.named_state(), src.named_state());
        let same = dst.len() == src.len()
            && dst
                .iter()
                .zip(&src)
                .all(|((a, x), (b, y))| a == b && x.shape() == y.shape());
        if !same {
            return Err(Error::Shape(
                "cannot blend conv nets of different architectures".into(),
            ));
        }
        for ((_, d), (_, s)) in dst.iter().zip(&src) {
            d.as_tensor().inplace_op2(s.as_tensor(), &Blend { eta })?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::adam::{Adam, AdamConfig};
    use crate::nets::checkpoint;

    const SMALL: [ConvLayer; 2] = [
        ConvLayer {
            out_channels: 4,
            kernel: 3,
            stride: 2,
        },
        ConvLayer {
            out_channels: 6,
            kernel: 3,
            stride: 1,
        },
    ];
    const IMAGE: ImageShape = ImageShape {
        height: 13,
        width: 11,
        channels: 2,
    };

    fn pixels(rows: usize, shape: ImageShape, seed: u64) -> Vec<u8> {
        let mut rng = Pcg64::seed_from_u64(seed);
        (0..rows * shape.len())
            .map(|_| rng.random::<u8>())
            .collect()
    }

    fn vals(t: &Tensor) -> Vec<f32> {
        t.flatten_all().unwrap().to_vec1().unwrap()
    }

    #[test]
    fn table_shapes_names_and_output_ranges() {
        let s = ImageShape {
            height: 84,
            width: 84,
            channels: 3,
        };
        let q = ConvNet::q_net(s, 0, 5, 0).unwrap();
        assert_eq!(q.conv().features(), 7 * 7 * 64);
        assert_eq!(q.head().sizes(), [3136, 512, 5]);
        let x = images(&pixels(2, s, 1), 2, s).unwrap();
        assert_eq!(q.forward_no_grad(&x, None).unwrap().dims(), [2, 5]);
        let names: Vec<String> = q.named_state().into_iter().map(|(n, _)| n).collect();
        assert_eq!(
            &names[..3],
            ["conv.0.weight", "conv.0.bn.weight", "conv.0.bn.bias"]
        );
        assert!(names.contains(&"head.layers.1.bias".to_string()));
        assert_eq!(
            &names[names.len() - 2..],
            ["conv.2.bn.running_mean", "conv.2.bn.running_var"]
        );
        assert_eq!(q.vars().len(), 9 + 4);

        let actor = ConvNet::new(s, &TABLE_VII, 0, &[256, 256], 3, Output::Tanh, 0).unwrap();
        assert_eq!(actor.head().sizes(), [3136, 256, 256, 3]);
        let a = actor.forward(&x, None, Mode::Train).unwrap();
        assert!(vals(&a).iter().all(|v| v.abs() <= 1.0));
        // A critic: the action and the proprioceptive vector beside the features.
        let critic = ConvNet::q_net(s, 3 + 2, 1, 0).unwrap();
        assert_eq!(critic.head().sizes(), [3136 + 5, 512, 1]);
        let extra = Tensor::zeros((2, 5), DType::F32, &Device::Cpu).unwrap();
        assert_eq!(
            critic.forward_no_grad(&x, Some(&extra)).unwrap().dims(),
            [2, 1]
        );
        assert!(
            critic.forward_no_grad(&x, None).is_err(),
            "the action is required"
        );
        assert!(q.forward_no_grad(&x, Some(&extra)).is_err());
        let wrong = images(&pixels(1, IMAGE, 0), 1, IMAGE).unwrap();
        assert!(q.forward_no_grad(&wrong, None).is_err());
        assert!(
            ConvNet::q_net(IMAGE, 0, 2, 0).is_err(),
            "Table VII needs at least 36x36"
        );
    }

    /// `extra` values beside the features, 8 hidden, 3 tanh outputs.
    fn tanh_head(extra: usize) -> HeadShape<'static> {
        HeadShape {
            extra,
            hidden: &[8],
            out: 3,
            output: Output::Tanh,
        }
    }

    /// A head on another net's stack runs that stack's weights (a change to
    /// the owner shows in its output), sends no gradient into them, and
    /// names only its head for Adam, checkpoints and blends.
    #[test]
    fn a_borrowed_stack_is_shared_but_not_trained_or_saved() {
        let owner = ConvNet::new(IMAGE, &SMALL, 0, &[8], 1, Output::Linear, 1).unwrap();
        let head = ConvNet::on_encoder(owner.conv(), tanh_head(2), 2).unwrap();
        let names: Vec<String> = head.named_state().into_iter().map(|(n, _)| n).collect();
        assert!(
            !names.is_empty() && names.iter().all(|n| n.starts_with("head.")),
            "{names:?}"
        );
        assert_eq!(head.head().sizes()[0], owner.conv().features() + 2);

        let x = images(&pixels(4, IMAGE, 3), 4, IMAGE).unwrap();
        let extra = Tensor::ones((4, 2), DType::F32, &Device::Cpu).unwrap();
        let y = head.forward(&x, Some(&extra), Mode::Train).unwrap();
        let grads = y.sum_all().unwrap().backward().unwrap();
        for (name, var) in owner.conv().named_vars() {
            assert!(
                grads.get(var.as_tensor()).is_none(),
                "{name} got a gradient"
            );
        }
        assert!(head
            .vars()
            .iter()
            .all(|v| grads.get(v.as_tensor()).is_some()));

        let w = &owner.conv().named_vars()[0].1;
        w.set(&w.as_tensor().affine(2.0, 0.1).unwrap()).unwrap();
        let moved = head.forward_no_grad(&x, Some(&extra)).unwrap();
        assert_ne!(
            vals(&moved),
            vals(&y),
            "the head does not see its owner's weights"
        );
    }

    /// Features a stack computed serve the detached passes of any net on
    /// that stack and the same images, bit for bit, and nothing else:
    /// another stack's net, other images and a recorded pass of the owner
    /// run their own.
    #[test]
    fn known_features_serve_only_their_stack_and_detached_passes() {
        let owner = ConvNet::new(IMAGE, &SMALL, 0, &[8], 1, Output::Linear, 1).unwrap();
        let other = ConvNet::new(IMAGE, &SMALL, 0, &[8], 1, Output::Linear, 2).unwrap();
        let head = ConvNet::on_encoder(owner.conv(), tanh_head(0), 3).unwrap();
        let x = images(&pixels(4, IMAGE, 3), 4, IMAGE).unwrap();
        let known = head.conv().encode(&x).unwrap();
        let y = images(&pixels(4, IMAGE, 4), 4, IMAGE).unwrap();
        for net in [&owner, &head, &other] {
            for images in [&x, &y] {
                let with = net.forward_known(images, Some(&known), None, None).unwrap();
                assert_eq!(
                    vals(&with),
                    vals(&net.forward_no_grad(images, None).unwrap())
                );
            }
        }
        // Had `other` taken them, its output would be its head on the owner's features.
        let like_other = HeadShape {
            out: 1,
            output: Output::Linear,
            ..tanh_head(0)
        };
        let borrowed = ConvNet::on_encoder(owner.conv(), like_other, 0).unwrap();
        borrowed.head().copy_from(other.head()).unwrap();
        assert_ne!(
            vals(&other.forward_no_grad(&x, None).unwrap()),
            vals(&borrowed.forward_no_grad(&x, None).unwrap())
        );

        let y = owner
            .forward_known(&x, Some(&known), None, Some(Mode::Train))
            .unwrap();
        let grads = y.sum_all().unwrap().backward().unwrap();
        for (name, var) in owner.conv().named_vars() {
            assert!(grads.get(var.as_tensor()).is_some(), "{name}: no gradient");
        }
    }

    #[test]
    fn images_scale_uint8_to_unit_range() {
        let s = ImageShape {
            height: 1,
            width: 2,
            channels: 2,
        };
        let x = images(&[0, 255, 51, 102], 1, s).unwrap();
        assert_eq!(x.dims(), [1, 1, 2, 2]);
        assert_eq!(vals(&x), [0.0, 1.0, 0.2, 0.4]);
        assert!(images(&[0, 1, 2], 1, s).is_err());
    }

    /// The whole net with our convolution and with candle's: same outputs,
    /// same gradients (so the benchmark compares like with like).
    #[test]
    fn im2col_and_candle_kernels_agree_on_the_whole_net() {
        let x = images(&pixels(3, IMAGE, 2), 3, IMAGE).unwrap();
        let mut grads = Vec::new();
        for kernel in [ConvKernel::Im2col, ConvKernel::Candle] {
            let net = ConvNet::new(IMAGE, &SMALL, 0, &[8], 2, Output::Linear, 9)
                .unwrap()
                .with_kernel(kernel);
            let y = net.forward(&x, None, Mode::Train).unwrap();
            let g = y.sum_all().unwrap().backward().unwrap();
            let mut all = vals(&y);
            for v in net.vars() {
                all.extend(vals(g.get(v.as_tensor()).unwrap()));
            }
            grads.push(all);
        }
        for (a, b) in grads[0].iter().zip(&grads[1]) {
            assert!((a - b).abs() <= 1e-4 * (1.0 + b.abs()), "{a} vs {b}");
        }
    }

    /// Running statistics are saved and restored: a fresh net (other seed)
    /// loaded from the file gives bit-identical evaluation outputs.
    #[test]
    fn checkpoint_round_trip_restores_running_stats_bit_identically() {
        let net = ConvNet::new(IMAGE, &SMALL, 1, &[8], 2, Output::Linear, 1).unwrap();
        let extra = Tensor::ones((4, 1), DType::F32, &Device::Cpu).unwrap();
        for seed in 0..3 {
            let x = images(&pixels(4, IMAGE, seed), 4, IMAGE).unwrap();
            net.forward(&x, Some(&extra), Mode::Train).unwrap();
        }
        let moved = vals(net.named_buffers()[0].1.as_tensor());
        assert!(
            moved.iter().any(|&m| m != 0.0),
            "training mode moved the running mean"
        );

        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let path = dir.join("net.safetensors");
        let tensors: Vec<(String, Tensor)> = net
            .named_state()
            .into_iter()
            .map(|(n, v)| (n, v.as_tensor().clone()))
            .collect();
        checkpoint::save(&path, &tensors, &0u8).unwrap();

        let fresh = ConvNet::new(IMAGE, &SMALL, 1, &[8], 2, Output::Linear, 2).unwrap();
        let x = images(&pixels(4, IMAGE, 7), 4, IMAGE).unwrap();
        let want = vals(&net.forward_no_grad(&x, Some(&extra)).unwrap());
        assert_ne!(
            vals(&fresh.forward_no_grad(&x, Some(&extra)).unwrap()),
            want
        );
        let (loaded, _): (std::collections::HashMap<String, Tensor>, u8) =
            checkpoint::load(&path).unwrap();
        assert_eq!(loaded.len(), fresh.named_state().len());
        for (name, var) in fresh.named_state() {
            var.set(&loaded[&name]).unwrap();
        }
        assert_eq!(
            vals(&fresh.forward_no_grad(&x, Some(&extra)).unwrap()),
            want
        );
    }

    #[test]
    fn blend_moves_parameters_and_running_stats() {
        let a = ConvNet::new(IMAGE, &SMALL, 0, &[8], 2, Output::Linear, 1).unwrap();
        let b = ConvNet::new(IMAGE, &SMALL, 0, &[8], 2, Output::Linear, 2).unwrap();
        let x = images(&pixels(4, IMAGE, 0), 4, IMAGE).unwrap();
        b.forward(&x, None, Mode::Train).unwrap();
        let before: Vec<Vec<f32>> = a
            .named_state()
            .iter()
            .map(|(_, v)| vals(v.as_tensor()))
            .collect();
        let src: Vec<Vec<f32>> = b
            .named_state()
            .iter()
            .map(|(_, v)| vals(v.as_tensor()))
            .collect();
        a.blend_from(&b, 0.25).unwrap();
        for (((_, v), old), s) in a.named_state().iter().zip(&before).zip(&src) {
            for ((g, o), s) in vals(v.as_tensor()).iter().zip(old).zip(s) {
                assert!((g - (0.25 * s + 0.75 * o)).abs() < 1e-6);
            }
        }
        a.copy_from(&b).unwrap();
        assert_eq!(
            vals(&a.forward_no_grad(&x, None).unwrap()),
            vals(&b.forward_no_grad(&x, None).unwrap())
        );
        let other = ConvNet::new(IMAGE, &SMALL, 0, &[9], 2, Output::Linear, 1).unwrap();
        assert!(a.copy_from(&other).is_err());
    }

    /// Smoke check: a tiny conv net regresses each image's mean brightness.
    #[test]
    fn learns_a_trivial_target() {
        let net = ConvNet::new(IMAGE, &SMALL, 0, &[16], 1, Output::Linear, 3).unwrap();
        let mut adam = Adam::new(
            net.vars(),
            AdamConfig {
                lr: 3e-3,
                ..Default::default()
            },
        )
        .unwrap();
        let rows = 16;
        let mut losses = Vec::new();
        for step in 0..150 {
            let px = pixels(rows, IMAGE, step % 8);
            let x = images(&px, rows, IMAGE).unwrap();
            let y: Vec<f32> = px
                .chunks_exact(IMAGE.len())
                .map(|img| img.iter().map(|&p| p as f32).sum::<f32>() / img.len() as f32 / 64.0)
                .collect();
            let y = Tensor::from_vec(y, (rows, 1), &Device::Cpu).unwrap();
            let q = net.forward(&x, None, Mode::Train).unwrap();
            let loss = q.sub(&y).unwrap().sqr().unwrap().mean_all().unwrap();
            losses.push(loss.to_scalar::<f32>().unwrap());
            adam.step(&loss.backward().unwrap()).unwrap();
        }
        let first: f32 = losses[..10].iter().sum::<f32>() / 10.0;
        let last: f32 = losses[losses.len() - 10..].iter().sum::<f32>() / 10.0;
        assert!(last < 0.05 * first, "loss {first} -> {last}");
    }
}
