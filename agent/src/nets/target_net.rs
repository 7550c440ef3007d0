//! A trained network with its target copy and its optimizer: DQN's Q net
//! (an MLP, or Table II's conv net on pixels), DDPG's and TD3's actor and
//! critics; and how the target follows (`TargetUpdate`).

use candle_core::{Device, Tensor, Var};

use crate::nets::adam::{Adam, AdamConfig};
use crate::nets::checkpoint::Named;
use crate::nets::conv::{self, ConvNet};
use crate::nets::{Mlp, Mode};
use crate::{Error, Result};

/// How a target network follows its online one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TargetUpdate {
    /// `theta_target <- eta theta + (1 - eta) theta_target` every `every` updates
    /// (Algorithm 1, lines 13-14: `every` is its `value_update_interval`).
    Soft { eta: f64, every: u64 },
    /// Copy every `every` updates.
    Hard { every: u64 },
}

impl TargetUpdate {
    /// The blend rate to apply after the `count`-th update (1 = copy), or
    /// `None` when this update is not on the schedule.
    pub fn due(&self, count: u64) -> Option<f32> {
        match *self {
            TargetUpdate::Soft { eta, every } if count.is_multiple_of(every) => Some(eta as f32),
            TargetUpdate::Hard { every } if count.is_multiple_of(every) => Some(1.0),
            _ => None,
        }
    }
}

/// `rows` row-major observations of `obs_dim` values as a `[rows, obs_dim]` tensor.
pub fn obs_tensor(obs: &[f32], rows: usize, obs_dim: usize) -> Result<Tensor> {
    if rows == 0 || obs.len() != rows * obs_dim {
        return Err(Error::Shape(format!(
            "{} observation values for {rows} rows of {obs_dim}",
            obs.len()
        )));
    }
    Ok(Tensor::from_slice(obs, (rows, obs_dim), &Device::Cpu)?)
}

/// `[input, hidden..., output]`.
pub fn layer_sizes(input: usize, hidden: &[usize], output: usize) -> Vec<usize> {
    let mut sizes = Vec::with_capacity(hidden.len() + 2);
    sizes.push(input);
    sizes.extend_from_slice(hidden);
    sizes.push(output);
    sizes
}

/// What a learner needs of a net: its input from observation rows, a
/// feature-major forward pass with and without a graph, its parameters (for
/// Adam), its checkpoint state and the target blend.
pub trait Net {
    /// What [`Net::input`] builds from observation rows.
    type Input;

    /// `rows` observations: `vector` row-major f32 values, `pixels` their
    /// uint8 images (empty for an MLP).
    fn input(&self, vector: &[f32], pixels: &[u8], rows: usize) -> Result<Self::Input>;

    /// `[out, rows]`, contiguous, recorded for backprop (BatchNorm in
    /// training mode: only online nets in updates call this).
    fn forward_t(&self, x: &Self::Input) -> Result<Tensor>;

    /// `[out, rows]` without a graph (BatchNorm in evaluation mode: acting,
    /// target values).
    fn forward_t_no_grad(&self, x: &Self::Input) -> Result<Tensor>;

    /// Trained parameters by checkpoint name, in Adam's order.
    fn named_params(&self) -> Vec<(String, Var)>;

    /// Saved and target-updated but not trained (BatchNorm running stats).
    fn named_buffers(&self) -> Vec<(String, Var)>;

    /// `theta <- eta theta_src + (1 - eta) theta`, buffers included.
    fn blend_from(&self, src: &Self, eta: f32) -> Result<()>;

    /// The architecture a checkpoint must match.
    fn sizes(&self) -> Vec<usize>;
}

impl Net for Mlp {
    type Input = Tensor;

    fn input(&self, vector: &[f32], _pixels: &[u8], rows: usize) -> Result<Tensor> {
        obs_tensor(vector, rows, self.in_dim())
    }

    fn forward_t(&self, x: &Tensor) -> Result<Tensor> {
        Mlp::forward_t(self, x)
    }

    fn forward_t_no_grad(&self, x: &Tensor) -> Result<Tensor> {
        Mlp::forward_t_no_grad(self, x)
    }

    fn named_params(&self) -> Vec<(String, Var)> {
        self.named_vars()
            .map(|(n, v)| (n.to_string(), v.clone()))
            .collect()
    }

    fn named_buffers(&self) -> Vec<(String, Var)> {
        Vec::new()
    }

    fn blend_from(&self, src: &Mlp, eta: f32) -> Result<()> {
        Mlp::blend_from(self, src, eta)
    }

    fn sizes(&self) -> Vec<usize> {
        Mlp::sizes(self).to_vec()
    }
}

/// A conv net's input: the images in [0, 1] and the vector beside them.
pub struct ConvInput {
    pub images: Tensor,
    pub extra: Option<Tensor>,
    /// The images' features where a net on a borrowed stack built this
    /// input: the stack's owner, fed it, does not run the stack again.
    pub features: Option<conv::Features>,
}

impl ConvNet {
    /// `[out, rows]`, contiguous: `Some(mode)` recorded, `None` detached.
    fn forward_input(&self, x: &ConvInput, mode: Option<Mode>) -> Result<Tensor> {
        let y = self.forward_known(&x.images, x.features.as_ref(), x.extra.as_ref(), mode)?;
        Ok(y.t()?.contiguous()?)
    }
}

impl Net for ConvNet {
    type Input = ConvInput;

    /// The images scaled here, on the way in (`conv::images`); the buffer
    /// keeps them uint8.
    fn input(&self, vector: &[f32], pixels: &[u8], rows: usize) -> Result<ConvInput> {
        let extra = match self.extra_dim() {
            0 => None,
            d => Some(obs_tensor(vector, rows, d)?),
        };
        let images = conv::images(pixels, rows, self.conv().input())?;
        let features = if self.borrows_encoder() {
            Some(self.conv().encode(&images)?)
        } else {
            None
        };
        Ok(ConvInput {
            images,
            extra,
            features,
        })
    }

    fn forward_t(&self, x: &ConvInput) -> Result<Tensor> {
        self.forward_input(x, Some(Mode::Train))
    }

    fn forward_t_no_grad(&self, x: &ConvInput) -> Result<Tensor> {
        self.forward_input(x, None)
    }

    fn named_params(&self) -> Vec<(String, Var)> {
        self.named_vars()
    }

    fn named_buffers(&self) -> Vec<(String, Var)> {
        ConvNet::named_buffers(self)
    }

    fn blend_from(&self, src: &ConvNet, eta: f32) -> Result<()> {
        ConvNet::blend_from(self, src, eta)
    }

    /// The image (H, W, C), then the head's layer sizes.
    fn sizes(&self) -> Vec<usize> {
        let i = self.conv().input();
        let mut s = vec![i.height, i.width, i.channels];
        s.extend_from_slice(self.head().sizes());
        s
    }
}

pub struct TargetNet<N: Net = Mlp> {
    pub online: N,
    pub target: N,
    pub adam: Adam,
}

impl TargetNet<Mlp> {
    /// The online net initialised from `seed`, the target a copy of it.
    pub fn new(sizes: &[usize], seed: u64, lr: f64, max_grad_norm: Option<f64>) -> Result<Self> {
        TargetNet::from_nets(
            Mlp::new(sizes, seed)?,
            Mlp::new(sizes, seed)?,
            lr,
            max_grad_norm,
        )
    }
}

impl<N: Net> TargetNet<N> {
    /// `target` (any net of the same architecture) becomes a copy of
    /// `online`; Adam over `online`'s parameters.
    pub fn from_nets(online: N, target: N, lr: f64, max_grad_norm: Option<f64>) -> Result<Self> {
        target.blend_from(&online, 1.0)?;
        let params = online.named_params().into_iter().map(|(_, v)| v).collect();
        let adam = Adam::new(
            params,
            AdamConfig {
                lr,
                max_grad_norm,
                ..AdamConfig::default()
            },
        )?;
        Ok(TargetNet {
            online,
            target,
            adam,
        })
    }

    /// Blends or copies the target if the schedule says so after update `count`.
    pub fn follow(&self, schedule: &TargetUpdate, count: u64) -> Result<()> {
        match schedule.due(count) {
            Some(eta) => {
                let _t = crate::run::timing::span(crate::run::timing::Part::Target);
                self.target.blend_from(&self.online, eta)
            }
            None => Ok(()),
        }
    }

    /// Adds `{prefix}online.*`, `{prefix}target.*` (parameters and
    /// buffers), `{prefix}adam.m.*` and `{prefix}adam.v.*` to a checkpoint's
    /// tensors.
    pub fn name_into(&self, prefix: &str, named: &mut Named) {
        name_net(&format!("{prefix}online."), &self.online, named);
        name_net(&format!("{prefix}target."), &self.target, named);
        name_adam(prefix, &self.online, &self.adam, named);
    }
}

/// Adds `{prefix}NAME` for each of `net`'s parameters and buffers.
pub fn name_net<N: Net>(prefix: &str, net: &N, named: &mut Named) {
    for (name, var) in net.named_params().iter().chain(&net.named_buffers()) {
        named.push(format!("{prefix}{name}"), var);
    }
}

/// Adds `{prefix}adam.m.NAME` and `{prefix}adam.v.NAME`: the moments `adam`
/// keeps for `net`'s parameters.
pub fn name_adam<N: Net>(prefix: &str, net: &N, adam: &Adam, named: &mut Named) {
    let names = net.named_params().into_iter().map(|(n, _)| n);
    for ((name, m), v) in names.zip(adam.first_moments()).zip(adam.second_moments()) {
        named.push(format!("{prefix}adam.m.{name}"), m);
        named.push(format!("{prefix}adam.v.{name}"), v);
    }
}
