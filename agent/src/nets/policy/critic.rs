//! A net as a critic: its input is built from observations and actions,
//! host values or the actor's output tensor. For an MLP the input is
//! `[obs, action]`; for a conv net the images go through the stack and
//! `[action, proprio]` joins the features.

use candle_core::{Device, Tensor};

use crate::nets::target_net::{ConvInput, Net};
use crate::nets::{ConvNet, Mlp};
use crate::{Error, Result};

/// A net that can be a critic: its input from observations and actions.
pub trait Critic: Net {
    /// `rows` observations (`pixels` their images) with host actions of
    /// `dim` values each.
    fn with_actions(
        &self,
        obs: &[f32],
        pixels: &[u8],
        actions: &[f32],
        dim: usize,
        rows: usize,
    ) -> Result<Self::Input>;

    /// The actor's input with the actor's actions, feature-major `[dim,
    /// rows]` and carrying their graph (the policy gradient flows through).
    fn with_action_tensor(
        &self,
        actor_input: &Self::Input,
        actions_t: &Tensor,
    ) -> Result<Self::Input>;

    /// The actor's input for the same `rows` observations (`obs` their
    /// vectors) with host actions of `dim` values each: what that input
    /// holds (the images, a shared encoder's features) is not built again.
    fn beside_actor(
        &self,
        actor_input: &Self::Input,
        obs: &[f32],
        actions: &[f32],
        dim: usize,
        rows: usize,
    ) -> Result<Self::Input>;
}

/// `[rows, a_dim + b_dim]`: each row's `a` values, then its `b` values.
fn side_by_side(a: &[f32], a_dim: usize, b: &[f32], b_dim: usize, rows: usize) -> Result<Tensor> {
    if rows == 0 || a.len() != rows * a_dim || b.len() != rows * b_dim {
        return Err(Error::Shape(format!(
            "{} and {} values for {rows} rows of {a_dim} + {b_dim}",
            a.len(),
            b.len()
        )));
    }
    let mut x = Vec::with_capacity(rows * (a_dim + b_dim));
    for i in 0..rows {
        x.extend_from_slice(&a[i * a_dim..(i + 1) * a_dim]);
        x.extend_from_slice(&b[i * b_dim..(i + 1) * b_dim]);
    }
    Ok(Tensor::from_vec(x, (rows, a_dim + b_dim), &Device::Cpu)?)
}

impl Critic for Mlp {
    /// `[rows, obs_dim + dim]`: each row's observation, then its action.
    fn with_actions(
        &self,
        obs: &[f32],
        _pixels: &[u8],
        actions: &[f32],
        ad: usize,
        rows: usize,
    ) -> Result<Tensor> {
        side_by_side(obs, self.in_dim().saturating_sub(ad), actions, ad, rows)
    }

    fn with_action_tensor(&self, obs_t: &Tensor, actions_t: &Tensor) -> Result<Tensor> {
        Ok(Tensor::cat(&[&obs_t.t()?, actions_t], 0)?.t()?)
    }

    /// An MLP's input is the vectors alone: nothing to share.
    fn beside_actor(
        &self,
        _actor_input: &Tensor,
        obs: &[f32],
        actions: &[f32],
        ad: usize,
        rows: usize,
    ) -> Result<Tensor> {
        self.with_actions(obs, &[], actions, ad, rows)
    }
}

impl Critic for ConvNet {
    /// The images and `[action, proprio]` beside them.
    fn with_actions(
        &self,
        obs: &[f32],
        pixels: &[u8],
        actions: &[f32],
        ad: usize,
        rows: usize,
    ) -> Result<ConvInput> {
        Ok(ConvInput {
            images: crate::nets::images(pixels, rows, self.conv().input())?,
            extra: Some(actions_then_proprio(self, obs, actions, ad, rows)?),
            features: None,
        })
    }

    fn with_action_tensor(&self, actor_input: &ConvInput, actions_t: &Tensor) -> Result<ConvInput> {
        let a = actions_t.t()?;
        let extra = match &actor_input.extra {
            Some(proprio) => Tensor::cat(&[&a, proprio], 1)?,
            None => a.contiguous()?,
        };
        Ok(ConvInput {
            images: actor_input.images.clone(),
            extra: Some(extra),
            features: actor_input.features.clone(),
        })
    }

    /// The features are taken only by the stack that computed them.
    fn beside_actor(
        &self,
        actor_input: &ConvInput,
        obs: &[f32],
        actions: &[f32],
        ad: usize,
        rows: usize,
    ) -> Result<ConvInput> {
        Ok(ConvInput {
            images: actor_input.images.clone(),
            extra: Some(actions_then_proprio(self, obs, actions, ad, rows)?),
            features: actor_input.features.clone(),
        })
    }
}

/// `[rows, ad + proprio]`: a conv critic's vector beside its features.
fn actions_then_proprio(
    net: &ConvNet,
    obs: &[f32],
    actions: &[f32],
    ad: usize,
    rows: usize,
) -> Result<Tensor> {
    let od = net.extra_dim().saturating_sub(ad);
    side_by_side(actions, ad, obs, od, rows)
}
