//! DDPG and TD3, the continuous-action learners. What they share lives
//! here: the actor `mu(s)` (an MLP whose tanh output is rescaled to the
//! action box) and the critics `Q(s, a)` (MLPs on `[obs, action]`), each
//! with its target copy and its Adam; acting with exploration noise; the
//! critic's TD step with IS weights (the backtrack TD loss when the batch
//! comes from the backtrack sampler); the deterministic policy gradient
//! step; checkpoints. What differs, the target and the schedule of the
//! actor and target updates, is in `ddpg.rs` (Algorithm 1) and `td3.rs`.
//!
//! As in the DQN learner, the TD head runs in Rust on the critic's outputs
//! and backprop starts from `sum(Q * dL/dQ)`.
//!
//! The nets are MLPs on vector observations (`ActorCritic`, i.e.
//! `ActorCritic<Mlp>`) or Table VI's conv nets on pixels
//! (`ActorCritic<ConvNet>`, [`ActorCritic::pixels`]): the critic takes
//! `[action, proprio]` beside the image features; with `shared_encoder`
//! the actor is a head on critic 0's stack. BatchNorm runs in training
//! mode only in the online nets' recorded passes of an update (the critic's
//! TD step, the actor inside its policy-gradient step); acting, target values
//! and the critic inside the actor's loss run in evaluation mode.

mod bounds;
mod ddpg;
mod td3;

use std::path::Path;

use candle_core::{Device, Tensor};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

pub use bounds::ActionBounds;

use crate::checkpoint::{self, Named};
use crate::net::{ConvNet, FirstHidden, HeadShape, ImageShape, Mlp, Output, TABLE_VII};
use crate::noise::{Noise, NoiseConfig};
use crate::replay::Batch;
use crate::target_net::{layer_sizes, ConvInput, Net, TargetNet};
use crate::td::{check_columns, Loss, TargetUpdate, UpdateStats};
use crate::{Error, Result};

/// Which actor-critic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// One critic, actor and targets every update (Algorithm 1).
    Ddpg,
    /// Two critics (clipped double Q), target policy smoothing, the actor
    /// and the targets every `policy_delay` updates.
    Td3,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ActorCriticConfig {
    pub gamma: f64,
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub actor_hidden: Vec<usize>,
    pub critic_hidden: Vec<usize>,
    /// The critic's per-sample TD loss.
    pub loss: Loss,
    /// Target schedule, counted in critic updates (DDPG) or in actor
    /// updates (TD3).
    pub target: TargetUpdate,
    /// Global gradient-norm clip of each optimizer, `None` for none.
    pub max_grad_norm: Option<f64>,
    pub noise: NoiseConfig,
    /// TD3: critic updates per actor update.
    pub policy_delay: u64,
    /// TD3: smoothing noise std and clip, in half action ranges.
    pub target_noise: f64,
    pub target_noise_clip: f64,
    /// Weight of the actor's penalty on its pre-tanh outputs `z`,
    /// `action_l2 * mean(z^2)` (0: Algorithm 1's loss). Keeps the tanh off
    /// its bounds, where its gradient vanishes: the actor settles where the
    /// critic's pull through `tanh'(z)` meets the penalty's `2 action_l2 z / dim`,
    /// so a large weight keeps the actions from the box's edges too.
    pub action_l2: f64,
    /// Pixels: the actor is a head on critic 0's conv features, detached,
    /// so that only the critic's TD loss trains the encoder (SAC-AE's and
    /// DrQ's actor); false is Table VI's actor with its own conv stack.
    pub shared_encoder: bool,
    /// Pixels: every head's first hidden layer is LayerNorm then tanh
    /// ([`FirstHidden::NormTanh`]); false is Table VI's ReLU.
    pub head_norm: bool,
}

impl ActorCriticConfig {
    fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(m));
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad(format!("gamma must be in [0, 1], got {}", self.gamma));
        }
        for (name, lr) in [("actor_lr", self.actor_lr), ("critic_lr", self.critic_lr)] {
            if !(lr.is_finite() && lr > 0.0) {
                return bad(format!("{name} must be positive, got {lr}"));
            }
        }
        if self.policy_delay == 0 {
            return bad("policy_delay must be at least 1".into());
        }
        if !(self.action_l2 >= 0.0 && self.action_l2.is_finite()) {
            return bad(format!("action_l2 must be >= 0, got {}", self.action_l2));
        }
        self.target.validate()
    }
}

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
            images: crate::net::images(pixels, rows, self.conv().input())?,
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

/// The actor, the critic(s), their targets and optimizers, and the noise.
pub struct ActorCritic<N: Critic = Mlp> {
    variant: Variant,
    cfg: ActorCriticConfig,
    obs_dim: usize,
    bounds: ActionBounds,
    actor: TargetNet<N>,
    /// One for DDPG, two for TD3.
    critics: Vec<TargetNet<N>>,
    /// The checkpoint format.
    format: &'static str,
    noise: Noise,
    /// Critic updates so far.
    updates: u64,
    actor_updates: u64,
}

/// Header metadata of an actor-critic checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Meta {
    format: String,
    actor_sizes: Vec<usize>,
    critic_sizes: Vec<usize>,
    updates: u64,
    actor_updates: u64,
    /// The actor's Adam, then each critic's.
    adam_steps: Vec<u64>,
}

impl Variant {
    fn format(self) -> &'static str {
        match self {
            Variant::Ddpg => "agent.ddpg.v1",
            Variant::Td3 => "agent.td3.v1",
        }
    }

    /// A shared-encoder actor has no conv tensors of its own; normalised
    /// heads hold the same tensors as ReLU ones but compute another function.
    fn conv_format(self, cfg: &ActorCriticConfig) -> &'static str {
        match (self, cfg.shared_encoder, cfg.head_norm) {
            (Variant::Ddpg, false, false) => "agent.ddpg-conv.v1",
            (Variant::Td3, false, false) => "agent.td3-conv.v1",
            (Variant::Ddpg, true, false) => "agent.ddpg-conv-shared.v1",
            (Variant::Td3, true, false) => "agent.td3-conv-shared.v1",
            (Variant::Ddpg, false, true) => "agent.ddpg-conv-norm.v1",
            (Variant::Td3, false, true) => "agent.td3-conv-norm.v1",
            (Variant::Ddpg, true, true) => "agent.ddpg-conv-shared-norm.v1",
            (Variant::Td3, true, true) => "agent.td3-conv-shared-norm.v1",
        }
    }

    fn critics(self) -> usize {
        match self {
            Variant::Ddpg => 1,
            Variant::Td3 => 2,
        }
    }
}

impl ActorCritic<Mlp> {
    /// A fresh learner: the actor from `seed`, critic `i` from `seed + 1 + i`,
    /// each target a copy of its net.
    pub fn new(
        variant: Variant,
        obs_dim: usize,
        bounds: ActionBounds,
        cfg: &ActorCriticConfig,
        seed: u64,
    ) -> Result<ActorCritic> {
        cfg.validate()?;
        if cfg.shared_encoder || cfg.head_norm {
            return Err(Error::Config(
                "shared_encoder and head_norm need pixel observations (a conv encoder)".into(),
            ));
        }
        let dim = bounds.dim();
        let actor = TargetNet::new(
            &layer_sizes(obs_dim, &cfg.actor_hidden, dim),
            seed,
            cfg.actor_lr,
            cfg.max_grad_norm,
        )?;
        let critic_sizes = layer_sizes(obs_dim + dim, &cfg.critic_hidden, 1);
        let critics = (0..variant.critics() as u64)
            .map(|i| {
                TargetNet::new(
                    &critic_sizes,
                    seed + 1 + i,
                    cfg.critic_lr,
                    cfg.max_grad_norm,
                )
            })
            .collect::<Result<_>>()?;
        let format = variant.format();
        Ok(ActorCritic::from_nets(
            variant, obs_dim, bounds, cfg, actor, critics, format,
        ))
    }

    /// `mu(s)` of `rows` observations, row-major `[rows * dim]`, in the box.
    pub fn greedy(&self, obs: &[f32], rows: usize) -> Result<Vec<f32>> {
        self.greedy_on(obs, &[], rows)
    }

    /// `Q_c(s, a)` of the online critic `c`, one value per row.
    pub fn q_values(
        &self,
        c: usize,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
    ) -> Result<Vec<f32>> {
        self.q_values_on(c, obs, &[], actions, rows)
    }

    /// Restores a learner saved by [`ActorCritic::save`]; `cfg` may change
    /// hyperparameters but not layer sizes.
    pub fn load(
        path: &Path,
        variant: Variant,
        obs_dim: usize,
        bounds: ActionBounds,
        cfg: &ActorCriticConfig,
    ) -> Result<ActorCritic> {
        ActorCritic::new(variant, obs_dim, bounds, cfg, 0)?.restore(path)
    }
}

impl ActorCritic<ConvNet> {
    /// Table VI on pixels: the actor is Table VII's conv stack, the
    /// `obs_dim` proprioceptive values beside its features, `actor_hidden`,
    /// then `dim` pre-tanh outputs (the tanh is the action box's); critic
    /// `i` the same stack with `[action, proprio]` beside the features,
    /// `critic_hidden`, then Q. With `shared_encoder` the actor's stack is
    /// critic 0's (its target actor's the target critic's). Seeds as in
    /// [`ActorCritic::new`].
    pub fn pixels(
        variant: Variant,
        image: ImageShape,
        obs_dim: usize,
        bounds: ActionBounds,
        cfg: &ActorCriticConfig,
        seed: u64,
    ) -> Result<Self> {
        cfg.validate()?;
        let dim = bounds.dim();
        let first = if cfg.head_norm {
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
        let critics: Vec<TargetNet<ConvNet>> = (0..variant.critics() as u64)
            .map(|i| {
                let make = || net(dim + obs_dim, &cfg.critic_hidden, 1, seed + 1 + i);
                TargetNet::from_nets(make()?, make()?, cfg.critic_lr, cfg.max_grad_norm)
            })
            .collect::<Result<_>>()?;
        let head = HeadShape {
            extra: obs_dim,
            hidden: &cfg.actor_hidden,
            out: dim,
            output: Output::Linear,
        };
        let actor_net = |critic: &ConvNet| -> Result<ConvNet> {
            if cfg.shared_encoder {
                Ok(ConvNet::on_encoder(critic.conv(), head, seed)?.with_first_hidden(first))
            } else {
                net(obs_dim, &cfg.actor_hidden, dim, seed)
            }
        };
        let actor = TargetNet::from_nets(
            actor_net(&critics[0].online)?,
            actor_net(&critics[0].target)?,
            cfg.actor_lr,
            cfg.max_grad_norm,
        )?;
        let format = variant.conv_format(cfg);
        Ok(ActorCritic::from_nets(
            variant, obs_dim, bounds, cfg, actor, critics, format,
        ))
    }
}

impl<N: Critic> ActorCritic<N> {
    fn from_nets(
        variant: Variant,
        obs_dim: usize,
        bounds: ActionBounds,
        cfg: &ActorCriticConfig,
        actor: TargetNet<N>,
        critics: Vec<TargetNet<N>>,
        format: &'static str,
    ) -> Self {
        ActorCritic {
            variant,
            cfg: cfg.clone(),
            obs_dim,
            noise: Noise::new(cfg.noise, bounds.dim()),
            bounds,
            actor,
            critics,
            format,
            updates: 0,
            actor_updates: 0,
        }
    }

    pub fn bounds(&self) -> &ActionBounds {
        &self.bounds
    }

    /// Critic updates so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    pub fn actor_updates(&self) -> u64 {
        self.actor_updates
    }

    /// `mu(s)` of `rows` observations (`pixels` their images, empty for the
    /// MLP), row-major `[rows * dim]`, in the box.
    pub fn greedy_on(&self, obs: &[f32], pixels: &[u8], rows: usize) -> Result<Vec<f32>> {
        self.policy(&self.actor.online, obs, pixels, rows)
    }

    /// `mu(s)` plus noise of `sigma` half ranges, clipped to the box; row `i`
    /// is actor `i` (its own OU process).
    pub fn explore(
        &mut self,
        obs: &[f32],
        pixels: &[u8],
        rows: usize,
        sigma: f64,
        rng: &mut dyn Rng,
    ) -> Result<Vec<f32>> {
        let mut actions = self.greedy_on(obs, pixels, rows)?;
        let d = self.bounds.dim();
        let mut eps = vec![0f32; d];
        for (i, row) in actions.chunks_exact_mut(d).enumerate() {
            self.noise.sample(i, sigma, rng, &mut eps);
            for ((a, e), h) in row.iter_mut().zip(&eps).zip(self.bounds.half()) {
                *a += e * h;
            }
        }
        self.bounds.clip(&mut actions);
        Ok(actions)
    }

    /// Uniform actions over the box (before learning starts).
    pub fn uniform(&self, rows: usize, rng: &mut dyn Rng) -> Vec<f32> {
        let (low, high) = (self.bounds.low(), self.bounds.high());
        (0..rows * low.len())
            .map(|k| {
                let j = k % low.len();
                low[j] + rng.random::<f32>() * (high[j] - low[j])
            })
            .collect()
    }

    /// Actor `actor`'s episode ended: its OU process restarts.
    pub fn end_episode(&mut self, actor: usize) {
        self.noise.reset(actor);
    }

    /// `Q_c(s, a)` of the online critic `c` (evaluation mode), one value per row.
    pub fn q_values_on(
        &self,
        c: usize,
        obs: &[f32],
        pixels: &[u8],
        actions: &[f32],
        rows: usize,
    ) -> Result<Vec<f32>> {
        let net = &self.critics[c].online;
        let x = net.with_actions(obs, pixels, actions, self.bounds.dim(), rows)?;
        read(&net.forward_t_no_grad(&x)?)
    }

    /// One learner update on the batch: DDPG's Algorithm 1 lines 10-15, or
    /// TD3's. `rng` draws TD3's smoothing noise.
    pub fn update(&mut self, batch: &Batch, rng: &mut dyn Rng) -> Result<UpdateStats> {
        self.check_batch(batch)?;
        match self.variant {
            Variant::Ddpg => ddpg::update(self, batch),
            Variant::Td3 => td3::update(self, batch, rng),
        }
    }

    /// The actions of `net` (the actor or its target, evaluation mode) for
    /// row-major `obs`.
    fn policy(&self, net: &N, obs: &[f32], pixels: &[u8], rows: usize) -> Result<Vec<f32>> {
        self.policy_on(net, &net.input(obs, pixels, rows)?, rows)
    }

    fn policy_on(&self, net: &N, x: &N::Input, rows: usize) -> Result<Vec<f32>> {
        let z = read(&net.forward_t_no_grad(x)?)?;
        Ok(self.bounds.scale_host(&z, rows))
    }

    /// `mu_target(s')`, row-major, in the box, and the target actor's input
    /// (for [`ActorCritic::target_q`]).
    fn target_actions(&self, batch: &Batch) -> Result<(Vec<f32>, N::Input)> {
        let net = &self.actor.target;
        let x = net.input(&batch.next_obs, &batch.next_pixels, batch.len())?;
        Ok((self.policy_on(net, &x, batch.len())?, x))
    }

    /// `Q_target_c(s', a')`, one value per row; `actor_input` is
    /// [`ActorCritic::target_actions`]'.
    fn target_q(
        &self,
        c: usize,
        batch: &Batch,
        actions: &[f32],
        actor_input: &N::Input,
    ) -> Result<Vec<f32>> {
        let net = &self.critics[c].target;
        let (obs, dim, rows) = (&batch.next_obs, self.bounds.dim(), batch.len());
        let x = net.beside_actor(actor_input, obs, actions, dim, rows)?;
        read(&net.forward_t_no_grad(&x)?)
    }

    /// `y_i = r_i + gamma * (1 - terminated_i) * q_next_i`: truncation
    /// bootstraps, only termination stops it.
    fn td_targets(&self, batch: &Batch, q_next: &[f32]) -> Vec<f32> {
        let gamma = self.cfg.gamma as f32;
        (0..batch.len())
            .map(|i| {
                let boot = if batch.terminated[i] { 0.0 } else { q_next[i] };
                batch.rewards[i] + gamma * boot
            })
            .collect()
    }

    /// One Adam step of critic `c` on `mean_i(w_i * loss(y_i - Q_c(s_i, a_i)))`;
    /// returns that loss, the mean Q and the TD errors, all before the step.
    fn critic_step(&mut self, c: usize, batch: &Batch, y: &[f32]) -> Result<(f32, f32, Vec<f32>)> {
        let rows = batch.len();
        let (actions, dim) = batch.actions.as_continuous().expect("checked");
        let critic = &mut self.critics[c];
        let x = critic
            .online
            .with_actions(&batch.obs, &batch.pixels, actions, dim, rows)?;
        let q_t = critic.online.forward_t(&x)?;
        let q = read(&q_t)?;
        let inv_m = 1.0 / rows as f32;
        let (mut loss, mut sum_q) = (0f64, 0f64);
        let mut td_errors = Vec::with_capacity(rows);
        let mut dq = Vec::with_capacity(rows);
        for i in 0..rows {
            let td = y[i] - q[i];
            let w = batch.weights[i];
            let (l, slope) = self.cfg.loss.value_and_slope(td);
            loss += (w * l) as f64;
            sum_q += q[i] as f64;
            dq.push(-w * inv_m * slope);
            td_errors.push(td);
        }
        let dq = Tensor::from_vec(dq, (1, rows), &Device::Cpu)?;
        let grads = q_t.mul(&dq)?.sum_all()?.backward()?;
        critic.adam.step(&grads)?;
        Ok((
            (loss / rows as f64) as f32,
            (sum_q / rows as f64) as f32,
            td_errors,
        ))
    }

    /// One Adam step of the actor up the deterministic policy gradient:
    /// loss `-mean_i Q_0(s_i, mu(s_i))`, unweighted (Algorithm 1, line 12),
    /// plus `action_l2` times the mean square of the pre-tanh outputs.
    /// The critic runs on its detached weights, so only the actor gets
    /// gradients. Returns the loss before the step.
    fn actor_step(&mut self, batch: &Batch) -> Result<f32> {
        let rows = batch.len();
        let obs_t = self.actor.online.input(&batch.obs, &batch.pixels, rows)?;
        let z_t = self.actor.online.forward_t(&obs_t)?;
        let a_t = self.bounds.scale_tensor(&z_t)?;
        let critic = &self.critics[0].online;
        let x = critic.with_action_tensor(&obs_t, &a_t)?;
        let q_t = critic.forward_t_no_grad(&x)?;
        let mut loss = q_t.sum_all()?.affine(-1.0 / rows as f64, 0.0)?;
        if self.cfg.action_l2 > 0.0 {
            let penalty = z_t.sqr()?.mean_all()?.affine(self.cfg.action_l2, 0.0)?;
            loss = (loss + penalty)?;
        }
        let grads = loss.backward()?;
        self.actor.adam.step(&grads)?;
        self.actor_updates += 1;
        Ok(loss.to_scalar::<f32>()?)
    }

    /// Every target follows its net by the schedule, at update `count`.
    fn follow_targets(&self, count: u64) -> Result<()> {
        self.actor.follow(&self.cfg.target, count)?;
        for c in &self.critics {
            c.follow(&self.cfg.target, count)?;
        }
        Ok(())
    }

    fn named(&self) -> Named {
        let mut named = Named::default();
        self.actor.name_into("actor.", &mut named);
        for (i, c) in self.critics.iter().enumerate() {
            c.name_into(&format!("critic{i}."), &mut named);
        }
        named
    }

    /// Writes actor, critic(s), their targets, every Adam's moments and the
    /// counters to one safetensors file, atomically. The OU state is not
    /// saved: a resumed run starts fresh episodes, where it restarts anyway.
    pub fn save(&self, path: &Path) -> Result<()> {
        let meta = Meta {
            format: self.format.into(),
            actor_sizes: self.actor.online.sizes(),
            critic_sizes: self.critics[0].online.sizes(),
            updates: self.updates,
            actor_updates: self.actor_updates,
            adam_steps: std::iter::once(&self.actor)
                .chain(&self.critics)
                .map(|n| n.adam.steps())
                .collect(),
        };
        self.named().save(path, &meta)
    }

    /// This fresh learner with everything [`ActorCritic::save`] wrote to
    /// `path` (BatchNorm running statistics included); the config may change
    /// hyperparameters but not net sizes.
    pub fn restore(self, path: &Path) -> Result<Self> {
        let (tensors, meta): (_, Meta) = checkpoint::load(path)?;
        let mut ac = self;
        checkpoint::check_format(path, &meta.format, ac.format)?;
        checkpoint::check_sizes(path, "actor", &meta.actor_sizes, &ac.actor.online.sizes())?;
        checkpoint::check_sizes(
            path,
            "critic",
            &meta.critic_sizes,
            &ac.critics[0].online.sizes(),
        )?;
        ac.named().restore(path, &tensors)?;
        let nets = std::iter::once(&mut ac.actor).chain(&mut ac.critics);
        for (net, &steps) in nets.zip(&meta.adam_steps) {
            net.adam.set_steps(steps);
        }
        ac.updates = meta.updates;
        ac.actor_updates = meta.actor_updates;
        Ok(ac)
    }

    fn check_batch(&self, b: &Batch) -> Result<()> {
        let d = self.bounds.dim();
        let (values, dim) = b
            .actions
            .as_continuous()
            .ok_or_else(|| Error::Shape("DDPG and TD3 need continuous actions".into()))?;
        if dim != d {
            return Err(Error::Shape(format!(
                "batch actions have {dim} dimensions, the learner {d}"
            )));
        }
        check_columns(b, self.obs_dim, values.len(), b.len() * d)
    }
}

/// A contiguous CPU f32 tensor's values.
fn read(t: &Tensor) -> Result<Vec<f32>> {
    Ok(t.flatten_all()?.to_vec1::<f32>()?)
}

#[cfg(test)]
mod tests;
