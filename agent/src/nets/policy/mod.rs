//! The nets of the actor-critics, apart from their update rules: the
//! critic's input ([`Critic`]), and the construction of an actor and its
//! critics as MLPs on vectors or as Table VI's conv nets on pixels, where
//! the actor may be a head on critic 0's encoder (`shared_encoder`).

mod critic;

pub use critic::Critic;

use crate::nets::target_net::{layer_sizes, TargetNet};
use crate::nets::{ConvNet, FirstHidden, HeadShape, ImageShape, Mlp, Output, TABLE_VII};
use crate::{Error, Result};

/// Checks an actor-critic config's rates (> 0) and hidden widths (at least
/// one, none zero), by the config's names for them.
pub fn check_rates_and_widths(
    actor_lr: f64,
    critic_lr: f64,
    actor_hidden: &[usize],
    critic_hidden: &[usize],
) -> Result<()> {
    for (name, lr) in [("actor_lr", actor_lr), ("critic_lr", critic_lr)] {
        if !(lr.is_finite() && lr > 0.0) {
            return Err(Error::Config(format!("{name} must be > 0, got {lr}")));
        }
    }
    for (name, widths) in [
        ("actor_hidden", actor_hidden),
        ("critic_hidden", critic_hidden),
    ] {
        if widths.is_empty() || widths.contains(&0) {
            return Err(Error::Config(format!(
                "{name} must list at least one non-zero width"
            )));
        }
    }
    Ok(())
}

/// What the nets of an actor-critic are: sizes, optimizers, seeds.
#[derive(Debug, Clone)]
pub struct NetSpec<'a> {
    /// f32 values per observation (the proprioceptive part beside an image).
    pub obs_dim: usize,
    /// Action values per row, the critics' input beside the observation.
    pub action_dim: usize,
    /// The actor's outputs (`action_dim` for a deterministic actor; SAC's
    /// Gaussian has a mean and a log std per action value).
    pub actor_out: usize,
    pub critics: usize,
    pub actor_hidden: &'a [usize],
    pub critic_hidden: &'a [usize],
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub max_grad_norm: Option<f64>,
    /// Pixels: the actor is a head on critic 0's conv features.
    pub shared_encoder: bool,
    /// Pixels: every head's first hidden layer is LayerNorm then tanh.
    pub head_norm: bool,
    /// The actor from `seed`, critic `i` from `seed + 1 + i`.
    pub seed: u64,
}

/// An actor and its critics, each with its target copy and its Adam.
pub struct Nets<N: Critic> {
    pub actor: TargetNet<N>,
    pub critics: Vec<TargetNet<N>>,
}

impl Nets<Mlp> {
    /// The actor `obs -> actor_hidden -> actor_out`, critic `i`
    /// `[obs, action] -> critic_hidden -> Q`; each target a copy of its net.
    pub fn mlp(spec: &NetSpec) -> Result<Nets<Mlp>> {
        let actor = TargetNet::new(
            &layer_sizes(spec.obs_dim, spec.actor_hidden, spec.actor_out),
            spec.seed,
            spec.actor_lr,
            spec.max_grad_norm,
        )?;
        let critic_sizes = layer_sizes(spec.obs_dim + spec.action_dim, spec.critic_hidden, 1);
        let critics = (0..spec.critics as u64)
            .map(|i| {
                TargetNet::new(
                    &critic_sizes,
                    spec.seed + 1 + i,
                    spec.critic_lr,
                    spec.max_grad_norm,
                )
            })
            .collect::<Result<_>>()?;
        Ok(Nets { actor, critics })
    }
}

impl Nets<ConvNet> {
    /// Table VI on pixels: the actor is Table VII's conv stack, the
    /// `obs_dim` proprioceptive values beside its features, `actor_hidden`,
    /// then `actor_out` linear outputs; critic `i` the same stack with
    /// `[action, proprio]` beside the features, `critic_hidden`, then Q.
    /// With `shared_encoder` the actor's stack is critic 0's (its target
    /// actor's the target critic's).
    pub fn conv(spec: &NetSpec, image: ImageShape) -> Result<Nets<ConvNet>> {
        let first = if spec.head_norm {
            FirstHidden::NormTanh
        } else {
            FirstHidden::Relu
        };
        let net = |extra: usize, hidden: &[usize], out: usize, seed: u64| -> Result<ConvNet> {
            Ok(
                ConvNet::new(image, &TABLE_VII, extra, hidden, out, Output::Linear, seed)?
                    .with_first_hidden(first),
            )
        };
        let critics: Vec<TargetNet<ConvNet>> = (0..spec.critics as u64)
            .map(|i| {
                let extra = spec.action_dim + spec.obs_dim;
                let make = || net(extra, spec.critic_hidden, 1, spec.seed + 1 + i);
                TargetNet::from_nets(make()?, make()?, spec.critic_lr, spec.max_grad_norm)
            })
            .collect::<Result<_>>()?;
        let head = HeadShape {
            extra: spec.obs_dim,
            hidden: spec.actor_hidden,
            out: spec.actor_out,
            output: Output::Linear,
        };
        let actor_net = |critic: &ConvNet| -> Result<ConvNet> {
            if spec.shared_encoder {
                Ok(ConvNet::on_encoder(critic.conv(), head, spec.seed)?.with_first_hidden(first))
            } else {
                net(spec.obs_dim, spec.actor_hidden, spec.actor_out, spec.seed)
            }
        };
        let actor = TargetNet::from_nets(
            actor_net(&critics[0].online)?,
            actor_net(&critics[0].target)?,
            spec.actor_lr,
            spec.max_grad_norm,
        )?;
        Ok(Nets { actor, critics })
    }
}
