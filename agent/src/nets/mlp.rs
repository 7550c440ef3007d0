//! The MLP of Table I: `obs -> 256 -> 256 -> n_actions`, ReLU between layers.
//!
//! The paper's table also puts a ReLU on the output layer; we leave the output
//! linear, as every DQN does, because a ReLU there clamps Q at 0 and so cannot
//! represent the negative returns of LunarLander or a cost-per-step grid world.
//!
//! Parameters are candle `Var`s in a `VarMap` (named `layers.{i}.weight` and
//! `layers.{i}.bias`), initialised from a seeded PCG stream with PyTorch's
//! default `nn.Linear` init so that runs are reproducible and comparable with
//! a PyTorch baseline.

use candle_core::{DType, Device, InplaceOp2, Layout, Tensor, Var};
use candle_nn::{Init, Linear, VarBuilder, VarMap};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

use crate::nets::inplace;
use crate::{Error, Result};

/// What the first hidden layer's values go through.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FirstHidden {
    /// A ReLU, as every other hidden layer (Tables I, IV-VII).
    #[default]
    Relu,
    /// LayerNorm over the layer's units (no learned gain or bias), then tanh:
    /// SAC-AE's and DrQ's encoder output. Wide all-positive inputs (a conv
    /// stack's ReLU features) let one Adam step move a unit's value alike
    /// for every input; a ReLU unit pushed below zero for all of them never
    /// comes back, where the normalised layer keeps zero mean and unit
    /// variance in every row.
    NormTanh,
}

/// A ReLU MLP whose layer sizes are `sizes[0] -> ... -> sizes[last]`.
pub struct Mlp {
    sizes: Vec<usize>,
    first: FirstHidden,
    varmap: VarMap,
    /// `(name, var)` in layer order: weight then bias of layer 0, then layer 1, ...
    params: Vec<(String, Var)>,
    /// Layers over the `Var`s themselves: their ops are recorded for backprop.
    layers: Vec<Linear>,
    /// The same storage without the `Var` flag, so a forward pass builds no
    /// graph (target values, acting). In-place writes to the `Var`s show here.
    detached: Vec<Linear>,
}

impl Mlp {
    /// Builds the network on the CPU, initialised deterministically from `seed`:
    /// weights and biases of a layer with `fan_in` inputs are drawn from
    /// `U(-1/sqrt(fan_in), 1/sqrt(fan_in))` (PyTorch's kaiming-uniform, a = sqrt(5)).
    pub fn new(sizes: &[usize], seed: u64) -> Result<Mlp> {
        if sizes.len() < 2 || sizes.contains(&0) {
            return Err(Error::Config(format!(
                "an MLP needs at least two non-zero layer sizes, got {sizes:?}"
            )));
        }
        let device = Device::Cpu;
        let mut varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &device);
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut layers = Vec::with_capacity(sizes.len() - 1);
        let mut names = Vec::with_capacity(2 * (sizes.len() - 1));
        for (i, w) in sizes.windows(2).enumerate() {
            let (fan_in, fan_out) = (w[0], w[1]);
            let lvb = vb.pp(format!("layers.{i}"));
            let weight = lvb.get_with_hints((fan_out, fan_in), "weight", Init::Const(0.0))?;
            let bias = lvb.get_with_hints(fan_out, "bias", Init::Const(0.0))?;
            let bound = 1.0 / (fan_in as f64).sqrt();
            let wname = format!("layers.{i}.weight");
            let bname = format!("layers.{i}.bias");
            varmap.set_one(&wname, uniform(&mut rng, (fan_out, fan_in), bound)?)?;
            varmap.set_one(&bname, uniform(&mut rng, fan_out, bound)?)?;
            layers.push(Linear::new(weight, Some(bias)));
            names.push(wname);
            names.push(bname);
        }
        let params = {
            let data = varmap.data().lock().expect("VarMap mutex poisoned");
            names
                .into_iter()
                .map(|n| {
                    let v = data[&n].clone();
                    (n, v)
                })
                .collect()
        };
        let detached = layers
            .iter()
            .map(|l| Linear::new(l.weight().detach(), l.bias().map(Tensor::detach)))
            .collect();
        Ok(Mlp {
            sizes: sizes.to_vec(),
            first: FirstHidden::Relu,
            varmap,
            params,
            layers,
            detached,
        })
    }

    /// The same net with its first hidden layer going through `first`.
    pub fn with_first_hidden(mut self, first: FirstHidden) -> Mlp {
        self.first = first;
        self
    }

    pub fn first_hidden(&self) -> FirstHidden {
        self.first
    }

    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    pub fn in_dim(&self) -> usize {
        self.sizes[0]
    }

    pub fn out_dim(&self) -> usize {
        self.sizes[self.sizes.len() - 1]
    }

    /// The `VarMap` holding the parameters.
    pub fn varmap(&self) -> &VarMap {
        &self.varmap
    }

    /// The layers over the `Var`s (their ops are recorded for backprop).
    pub fn layers(&self) -> &[Linear] {
        &self.layers
    }

    /// `(name, var)` pairs in a fixed order (layer by layer, weight then bias).
    pub fn named_vars(&self) -> impl Iterator<Item = (&str, &Var)> {
        self.params.iter().map(|(n, v)| (n.as_str(), v))
    }

    /// The parameters in the order of [`Mlp::named_vars`].
    pub fn vars(&self) -> Vec<Var> {
        self.params.iter().map(|(_, v)| v.clone()).collect()
    }

    /// Forward pass recorded for backprop: `[rows, in] -> [rows, out]` (a
    /// transposed view of [`Mlp::forward_t`]).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.forward_t(x)?.t()?)
    }

    /// Forward pass that records no graph (targets, acting).
    pub fn forward_no_grad(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.forward_t_no_grad(x)?.t()?)
    }

    /// Forward pass recorded for backprop, output feature-major:
    /// `[rows, in] -> [out, rows]`, contiguous.
    pub fn forward_t(&self, x: &Tensor) -> Result<Tensor> {
        run_t(&self.layers, self.first, x)
    }

    /// [`Mlp::forward_t`] without a graph.
    pub fn forward_t_no_grad(&self, x: &Tensor) -> Result<Tensor> {
        run_t(&self.detached, self.first, x)
    }

    /// Copies every parameter of `src` (same sizes) into this network.
    pub fn copy_from(&self, src: &Mlp) -> Result<()> {
        self.blend_from(src, 1.0)
    }

    /// `theta <- eta * theta_src + (1 - eta) * theta`, in place.
    pub fn blend_from(&self, src: &Mlp, eta: f32) -> Result<()> {
        if src.sizes != self.sizes {
            return Err(Error::Shape(format!(
                "cannot blend an MLP {:?} into one {:?}",
                src.sizes, self.sizes
            )));
        }
        for ((_, dst), (_, s)) in self.params.iter().zip(&src.params) {
            dst.as_tensor().inplace_op2(s.as_tensor(), &Blend { eta })?;
        }
        Ok(())
    }
}

/// Runs the layers feature-major, `h' = relu(W h + b)` on `h: [features, rows]`,
/// rather than as `Linear::forward`'s `x W^T + b`: candle's backward of a bias
/// broadcast over the leading (batch) dim is a strided reduction with two
/// integer divisions per element, and `W^T` adds a transpose to every weight
/// gradient; feature-major, the bias gradient is a contiguous last-dim sum and
/// the weight gradient comes out as `[out, in]` directly. About 25% off a
/// batch-64 forward and backward.
fn run_t(layers: &[Linear], first: FirstHidden, x: &Tensor) -> Result<Tensor> {
    let mut h = x.t()?;
    for (i, layer) in layers.iter().enumerate() {
        h = match (i, first) {
            (0, _) => h,
            (1, FirstHidden::NormTanh) => layer_norm_t(&h)?.tanh()?,
            _ => h.relu()?,
        };
        h = layer.weight().matmul(&h)?;
        if let Some(b) = layer.bias() {
            h = h.broadcast_add(&b.unsqueeze(1)?)?;
        }
    }
    Ok(h)
}

/// Each column of feature-major `h: [units, rows]` to zero mean and unit
/// variance (PyTorch's `LayerNorm` without its affine part, eps 1e-5).
fn layer_norm_t(h: &Tensor) -> Result<Tensor> {
    let centred = h.broadcast_sub(&h.mean_keepdim(0)?)?;
    let var = centred.sqr()?.mean_keepdim(0)?;
    Ok(centred.broadcast_div(&(var + 1e-5)?.sqrt()?)?)
}

/// Values drawn from `U(-bound, bound)` in order from `rng` (the conv nets share it).
pub(crate) fn uniform<S: Into<candle_core::Shape>>(
    rng: &mut Pcg64,
    shape: S,
    bound: f64,
) -> Result<Tensor> {
    let shape = shape.into();
    let values: Vec<f32> = (0..shape.elem_count())
        .map(|_| ((2.0 * rng.random::<f64>() - 1.0) * bound) as f32)
        .collect();
    Ok(Tensor::from_vec(values, shape, &Device::Cpu)?)
}

/// In-place `dst <- eta * src + (1 - eta) * dst`; `eta == 1` is an exact copy
/// (the conv nets use it for their target updates too).
pub(crate) struct Blend {
    pub(crate) eta: f32,
}

impl InplaceOp2 for Blend {
    fn name(&self) -> &'static str {
        "mlp-blend"
    }

    fn cpu_fwd(
        &self,
        dst: &mut candle_core::CpuStorage,
        dst_l: &Layout,
        src: &candle_core::CpuStorage,
        src_l: &Layout,
    ) -> candle_core::Result<()> {
        let d = inplace::f32_slice_mut(dst, dst_l)?;
        let s = inplace::f32_slice(src, src_l)?;
        inplace::same_len(self.name(), d.len(), s.len())?;
        if self.eta == 1.0 {
            d.copy_from_slice(s);
        } else {
            inplace::blend(d, s, self.eta, 1.0 - self.eta);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(m: &Mlp) -> Vec<Vec<f32>> {
        m.named_vars()
            .map(|(_, v)| v.as_tensor().flatten_all().unwrap().to_vec1().unwrap())
            .collect()
    }

    #[test]
    fn init_is_deterministic_per_seed_and_within_pytorch_bounds() {
        let a = Mlp::new(&[4, 256, 256, 2], 7).unwrap();
        let b = Mlp::new(&[4, 256, 256, 2], 7).unwrap();
        let c = Mlp::new(&[4, 256, 256, 2], 8).unwrap();
        assert_eq!(values(&a), values(&b));
        assert_ne!(values(&a), values(&c));
        let names: Vec<&str> = a.named_vars().map(|(n, _)| n).collect();
        assert_eq!(
            names,
            [
                "layers.0.weight",
                "layers.0.bias",
                "layers.1.weight",
                "layers.1.bias",
                "layers.2.weight",
                "layers.2.bias"
            ]
        );
        for ((_, v), fan_in) in a.named_vars().zip([4usize, 4, 256, 256, 256, 256]) {
            let vals: Vec<f32> = v.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
            let bound = 1.0 / (fan_in as f32).sqrt();
            assert!(vals.iter().all(|x| x.abs() <= bound));
            if vals.len() < 64 {
                continue;
            }
            // Uniform on [-b, b]: the spread must reach past half the bound.
            let max = vals.iter().fold(0f32, |m, x| m.max(x.abs()));
            assert!(
                max > 0.5 * bound,
                "values hug zero: max {max}, bound {bound}"
            );
        }
        assert_eq!(a.varmap().all_vars().len(), 6);
    }

    #[test]
    fn forward_shapes_and_relu_hidden_linear_output() {
        let m = Mlp::new(&[3, 5, 2], 1).unwrap();
        let x =
            Tensor::from_slice(&[1f32, -2.0, 0.5, 0.0, 1.0, -1.0], (2, 3), &Device::Cpu).unwrap();
        let q = m.forward(&x).unwrap();
        assert_eq!(q.dims(), [2, 2]);
        // Hand computation with the same parameters.
        let p = values(&m);
        let xs = [[1f32, -2.0, 0.5], [0.0, 1.0, -1.0]];
        let got: Vec<Vec<f32>> = q.to_vec2().unwrap();
        for (r, x) in xs.iter().enumerate() {
            let h: Vec<f32> = (0..5)
                .map(|j| (p[1][j] + (0..3).map(|k| p[0][j * 3 + k] * x[k]).sum::<f32>()).max(0.0))
                .collect();
            for a in 0..2 {
                let want = p[3][a] + (0..5).map(|j| p[2][a * 5 + j] * h[j]).sum::<f32>();
                assert!((got[r][a] - want).abs() < 1e-5, "{} vs {want}", got[r][a]);
            }
        }
        assert_eq!(
            m.forward_no_grad(&x).unwrap().to_vec2::<f32>().unwrap(),
            got,
            "the detached pass sees the same parameters"
        );
        // The feature-major pass computes what `Linear::forward` does.
        use candle_nn::Module;
        let mut h = m.layers()[0].forward(&x).unwrap();
        h = m.layers()[1].forward(&h.relu().unwrap()).unwrap();
        for (a, b) in h
            .to_vec2::<f32>()
            .unwrap()
            .iter()
            .flatten()
            .zip(got.iter().flatten())
        {
            assert!((a - b).abs() < 1e-6);
        }
    }

    #[test]
    fn a_norm_tanh_first_layer_is_layer_norm_then_tanh_by_hand() {
        let m = Mlp::new(&[3, 5, 4, 2], 1)
            .unwrap()
            .with_first_hidden(FirstHidden::NormTanh);
        let xs = [[1f32, -2.0, 0.5], [0.0, 1.0, -1.0]];
        let x = Tensor::from_slice(xs.as_flattened(), (2, 3), &Device::Cpu).unwrap();
        let got: Vec<Vec<f32>> = m.forward(&x).unwrap().to_vec2().unwrap();
        let p = values(&m);
        let dense = |w: &[f32], b: &[f32], h: &[f32]| -> Vec<f32> {
            b.iter()
                .enumerate()
                .map(|(j, bj)| {
                    bj + h
                        .iter()
                        .enumerate()
                        .map(|(k, hk)| w[j * h.len() + k] * hk)
                        .sum::<f32>()
                })
                .collect()
        };
        for (r, x) in xs.iter().enumerate() {
            let h = dense(&p[0], &p[1], x);
            let mean = h.iter().sum::<f32>() / 5.0;
            let var = h.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / 5.0;
            let h: Vec<f32> = h
                .iter()
                .map(|v| ((v - mean) / (var + 1e-5).sqrt()).tanh())
                .collect();
            let h: Vec<f32> = dense(&p[2], &p[3], &h).iter().map(|v| v.max(0.0)).collect();
            let want = dense(&p[4], &p[5], &h);
            for a in 0..2 {
                assert!(
                    (got[r][a] - want[a]).abs() < 1e-5,
                    "{} vs {}",
                    got[r][a],
                    want[a]
                );
            }
        }
        let detached: Vec<Vec<f32>> = m.forward_no_grad(&x).unwrap().to_vec2().unwrap();
        assert_eq!(detached, got);
        // A first layer that is negative for every input kills a ReLU net's
        // output; the normalised layer still passes the input on.
        let dead = Mlp::new(&[3, 5, 2], 2).unwrap();
        dead.params[1]
            .1
            .set(&Tensor::full(-100f32, 5, &Device::Cpu).unwrap())
            .unwrap();
        let rows = |m: &Mlp| m.forward(&x).unwrap().to_vec2::<f32>().unwrap();
        let out = rows(&dead);
        assert_eq!(
            out[0], out[1],
            "a dead first layer: the same output for every input"
        );
        let normed = dead.with_first_hidden(FirstHidden::NormTanh);
        let out = rows(&normed);
        assert_ne!(out[0], out[1]);
    }

    #[test]
    fn blend_and_copy_are_exact() {
        let a = Mlp::new(&[2, 3, 1], 1).unwrap();
        let b = Mlp::new(&[2, 3, 1], 2).unwrap();
        let (va, vb) = (values(&a), values(&b));
        a.blend_from(&b, 0.25).unwrap();
        for (got, (x, y)) in values(&a).iter().zip(va.iter().zip(&vb)) {
            for (g, (x, y)) in got.iter().zip(x.iter().zip(y)) {
                assert!((g - (0.25 * y + 0.75 * x)).abs() < 1e-7);
            }
        }
        a.copy_from(&b).unwrap();
        assert_eq!(values(&a), vb);
        assert!(a.copy_from(&Mlp::new(&[2, 4, 1], 0).unwrap()).is_err());
    }

    #[test]
    fn rejects_degenerate_sizes() {
        assert!(Mlp::new(&[4], 0).is_err());
        assert!(Mlp::new(&[4, 0, 2], 0).is_err());
    }
}
