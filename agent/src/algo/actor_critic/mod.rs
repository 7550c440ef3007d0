//! DDPG and TD3, the deterministic actor-critics: the actor `mu(s)` (its
//! tanh output rescaled to the action box) and the critics `Q(s, a)`, each
//! with its target copy and its Adam; acting with exploration noise; the
//! critic's TD step with IS weights (the backtrack TD loss when the batch
//! comes from the backtrack sampler); the deterministic policy gradient
//! step; checkpoints. The update is one function for both (`update.rs`):
//! DDPG is TD3 with one critic, no policy delay and no target smoothing, as
//! in Stable-Baselines3.
//!
//! As in the DQN learner, the TD head runs in Rust on the critic's outputs
//! and backprop starts from `sum(Q * dL/dQ)`.
//!
//! The nets (`nets::policy`) are MLPs on vector observations (`ActorCritic`, i.e.
//! `ActorCritic<Mlp>`) or Table VI's conv nets on pixels
//! (`ActorCritic<ConvNet>`, [`ActorCritic::pixels`]). BatchNorm runs in
//! training mode only in the online nets' recorded passes of an update (the
//! critic's TD step, the actor inside its policy-gradient step); acting,
//! target values and the critic inside the actor's loss run in evaluation
//! mode.

mod update;

pub(crate) use update::critic_step;

use std::path::Path;

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::algo::learner::{
    self, restored, ActionBounds, Exploration, Family, Learner, Rows, RunPoint, Setup,
};
use crate::algo::noise::{Noise, NoiseConfig};
use crate::algo::td::{check_columns, TdConfig, UpdateStats};
use crate::nets::checkpoint::{self, Kind, Named, NetKind};
use crate::nets::host::read;
use crate::nets::policy::{check_rates_and_widths, Critic, NetSpec, Nets};
use crate::nets::target_net::{TargetNet, TargetUpdate};
use crate::nets::{ConvNet, Mlp};
use crate::replay::{ActionSpec, Actions, Batch};
use crate::{Error, Result};

/// DDPG as the registry lists it.
pub const DDPG: Family = family(
    "ddpg",
    "DDPG (Algorithm 1 of the BT paper): one critic, actor and targets every update",
);

/// TD3 as the registry lists it.
pub const TD3: Family = family(
    "td3",
    "TD3: clipped double Q, target smoothing, the actor every policy_delay updates",
);

const fn family(name: &'static str, about: &'static str) -> Family {
    Family {
        name,
        about,
        continuous: true,
        build: |s| make(Variant::of(s.learner), s, None),
        load: |s, path| make(Variant::of(s.learner), s, Some(path)),
        table: "actor_critic",
    }
}

/// A fresh learner (`from` None, initialised from `seed`) or one restored
/// from its checkpoint file.
fn make(variant: Variant, s: &Setup, from: Option<&Path>) -> Result<Box<dyn Learner>> {
    let (bounds, dim, td) = (s.bounds()?, s.shape.obs_dim, s.td);
    let cfg = &s.settings()?;
    let seed = if from.is_some() { 0 } else { s.seed };
    match s.shape.image {
        None => {
            let fresh = ActorCritic::new(variant, dim, bounds, td, cfg, seed)?;
            restored(fresh, from, ActorCritic::restore)
        }
        Some(image) => {
            let fresh = ActorCritic::pixels(variant, image, dim, bounds, td, cfg, seed)?;
            restored(fresh, from, ActorCritic::restore)
        }
    }
}

/// Which actor-critic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// One critic, actor and targets every update (Algorithm 1).
    Ddpg,
    /// Two critics (clipped double Q), target policy smoothing, the actor
    /// and the targets every `policy_delay` updates.
    Td3,
}

impl Variant {
    /// The variant a family name stands for.
    fn of(learner: &str) -> Variant {
        if learner == TD3.name {
            Variant::Td3
        } else {
            Variant::Ddpg
        }
    }

    fn name(self) -> &'static str {
        match self {
            Variant::Ddpg => DDPG.name,
            Variant::Td3 => TD3.name,
        }
    }

    fn critics(self) -> usize {
        match self {
            Variant::Ddpg => 1,
            Variant::Td3 => 2,
        }
    }

    /// Critic updates per actor update: DDPG steps the actor every time.
    fn policy_delay(self, cfg: &ActorCriticConfig) -> u64 {
        match self {
            Variant::Ddpg => 1,
            Variant::Td3 => cfg.policy_delay,
        }
    }

    /// Whether the target actions get smoothing noise (TD3 only).
    fn smooths(self) -> bool {
        self == Variant::Td3
    }
}

/// The actor-critics' own settings, the config's `[actor_critic]` table
/// (DDPG's and TD3's); the TD settings are [`TdConfig`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActorCriticConfig {
    /// Adam's learning rate for the actor (`--lr` sets it too).
    pub actor_lr: f64,
    /// Adam's learning rate for the critic(s) (`--lr` sets it too).
    pub critic_lr: f64,
    /// The actor's hidden widths (Table IV: [40, 30]; Table V: [256, 256]).
    pub actor_hidden: Vec<usize>,
    /// The critic's hidden widths; its input is [obs, action].
    pub critic_hidden: Vec<usize>,
    #[serde(flatten)]
    pub noise: NoiseConfig,
    /// TD3: critic updates per actor (and target) update.
    pub policy_delay: u64,
    /// TD3: std of the target policy smoothing noise, in half action ranges.
    pub target_noise: f64,
    /// TD3: the smoothing noise is clipped to +-this (half action ranges).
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
    /// (`FirstHidden::NormTanh`); false is Table VI's ReLU.
    #[serde(default)]
    pub head_norm: bool,
}

impl Default for ActorCriticConfig {
    /// Table V's widths, TD3's paper values for its own fields.
    fn default() -> Self {
        ActorCriticConfig {
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            actor_hidden: vec![256, 256],
            critic_hidden: vec![256, 256],
            noise: NoiseConfig::default(),
            policy_delay: 2,
            target_noise: 0.2,
            target_noise_clip: 0.5,
            action_l2: 0.0,
            shared_encoder: false,
            head_norm: false,
        }
    }
}

impl ActorCriticConfig {
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(m));
        let (actor, critic) = (&self.actor_hidden, &self.critic_hidden);
        check_rates_and_widths(self.actor_lr, self.critic_lr, actor, critic)?;
        if self.policy_delay == 0 {
            return bad("policy_delay must be at least 1".into());
        }
        for (name, v) in [
            ("target_noise", self.target_noise),
            ("target_noise_clip", self.target_noise_clip),
            ("action_l2", self.action_l2),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(format!("{name} must be >= 0, got {v}"));
            }
        }
        self.noise.validate()
    }
}

/// The actor, the critic(s), their targets and optimizers, and the noise.
pub struct ActorCritic<N: Critic = Mlp> {
    variant: Variant,
    td: TdConfig,
    /// Counted in actor updates (DDPG: every critic update).
    target: TargetUpdate,
    cfg: ActorCriticConfig,
    obs_dim: usize,
    bounds: ActionBounds,
    actor: TargetNet<N>,
    /// One for DDPG, two for TD3.
    critics: Vec<TargetNet<N>>,
    net: NetKind,
    noise: Noise,
    /// Critic updates so far.
    updates: u64,
    actor_updates: u64,
}

/// Header metadata of an actor-critic checkpoint; files written before
/// `kind` existed have `format` instead.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Meta {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    kind: Option<Kind>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    format: Option<String>,
    actor_sizes: Vec<usize>,
    critic_sizes: Vec<usize>,
    updates: u64,
    actor_updates: u64,
    /// The actor's Adam, then each critic's.
    adam_steps: Vec<u64>,
}

/// The nets' sizes, optimizers and seeds for `variant` on `cfg`.
fn net_spec<'a>(
    variant: Variant,
    obs_dim: usize,
    dim: usize,
    td: &TdConfig,
    cfg: &'a ActorCriticConfig,
    seed: u64,
) -> NetSpec<'a> {
    NetSpec {
        obs_dim,
        action_dim: dim,
        actor_out: dim,
        critics: variant.critics(),
        actor_hidden: &cfg.actor_hidden,
        critic_hidden: &cfg.critic_hidden,
        actor_lr: cfg.actor_lr,
        critic_lr: cfg.critic_lr,
        max_grad_norm: td.max_grad_norm,
        shared_encoder: cfg.shared_encoder,
        head_norm: cfg.head_norm,
        seed,
    }
}

impl ActorCritic<Mlp> {
    /// A fresh learner: the actor from `seed`, critic `i` from `seed + 1 + i`,
    /// each target a copy of its net.
    pub fn new(
        variant: Variant,
        obs_dim: usize,
        bounds: ActionBounds,
        td: &TdConfig,
        cfg: &ActorCriticConfig,
        seed: u64,
    ) -> Result<ActorCritic> {
        if cfg.shared_encoder || cfg.head_norm {
            return Err(Error::Config(
                "shared_encoder and head_norm need pixel observations (a conv encoder)".into(),
            ));
        }
        Self::with(
            variant,
            obs_dim,
            bounds,
            td,
            cfg,
            seed,
            Nets::mlp,
            NetKind::Mlp,
        )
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
        td: &TdConfig,
        cfg: &ActorCriticConfig,
    ) -> Result<ActorCritic> {
        ActorCritic::new(variant, obs_dim, bounds, td, cfg, 0)?.restore(path)
    }
}

impl ActorCritic<ConvNet> {
    /// Table VI on pixels ([`Nets::conv`]); seeds as in [`ActorCritic::new`].
    pub fn pixels(
        variant: Variant,
        image: crate::nets::ImageShape,
        obs_dim: usize,
        bounds: ActionBounds,
        td: &TdConfig,
        cfg: &ActorCriticConfig,
        seed: u64,
    ) -> Result<Self> {
        let conv = |spec: &NetSpec| Nets::conv(spec, image);
        Self::with(variant, obs_dim, bounds, td, cfg, seed, conv, NetKind::Conv)
    }
}

impl<N: Critic> ActorCritic<N> {
    /// The learner on the nets `nets` builds from the config's spec.
    #[allow(clippy::too_many_arguments)]
    fn with(
        variant: Variant,
        obs_dim: usize,
        bounds: ActionBounds,
        td: &TdConfig,
        cfg: &ActorCriticConfig,
        seed: u64,
        nets: impl FnOnce(&NetSpec) -> Result<Nets<N>>,
        net: NetKind,
    ) -> Result<Self> {
        td.validate()?;
        cfg.validate()?;
        let nets = nets(&net_spec(variant, obs_dim, bounds.dim(), td, cfg, seed))?;
        Ok(ActorCritic {
            variant,
            td: td.clone(),
            target: td.target(),
            cfg: cfg.clone(),
            obs_dim,
            noise: Noise::new(cfg.noise, bounds.dim()),
            bounds,
            actor: nets.actor,
            critics: nets.critics,
            net,
            updates: 0,
            actor_updates: 0,
        })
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

    /// One learner update on the batch (`update.rs`): DDPG's Algorithm 1
    /// lines 10-15, or TD3's. `rng` draws TD3's smoothing noise.
    pub fn update(&mut self, batch: &Batch, rng: &mut dyn Rng) -> Result<UpdateStats> {
        self.check_batch(batch)?;
        update::update(self, batch, rng)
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

    /// What this learner's checkpoint holds.
    fn kind(&self) -> Kind {
        Kind {
            shared_encoder: self.cfg.shared_encoder,
            head_norm: self.cfg.head_norm,
            ..Kind::new(self.variant.name(), self.net)
        }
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
            kind: Some(self.kind()),
            format: None,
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
        let saved = checkpoint::saved_kind(path, &meta.kind, &meta.format)?;
        checkpoint::check_kind(path, &saved, &ac.kind())?;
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

impl<N: Critic + Send + 'static> Learner for ActorCritic<N> {
    fn action_spec(&self) -> ActionSpec {
        ActionSpec::Continuous {
            dim: self.bounds.dim(),
        }
    }

    /// Uniform until learning starts, then the actor plus annealed noise.
    fn exploration(&self, at: RunPoint) -> Exploration {
        if at.learning {
            Exploration::Noise(self.cfg.noise.sigma_at(at.progress))
        } else {
            Exploration::Uniform
        }
    }

    fn greedy(&self, obs: Rows) -> Result<Actions> {
        let a = self.greedy_on(obs.vector, obs.pixels, obs.rows)?;
        Ok(learner::continuous(&self.bounds, a))
    }

    fn explore(&mut self, obs: Rows, how: Exploration, rng: &mut dyn Rng) -> Result<Actions> {
        let (vector, pixels, rows) = (obs.vector, obs.pixels, obs.rows);
        let a = match how {
            Exploration::Uniform => self.bounds.uniform(rows, rng),
            Exploration::Noise(sigma) => {
                ActorCritic::explore(self, vector, pixels, rows, sigma, rng)?
            }
            other => return Err(learner::unfit(other)),
        };
        Ok(learner::continuous(&self.bounds, a))
    }

    fn end_episode(&mut self, actor: usize) {
        ActorCritic::end_episode(self, actor)
    }

    fn update(&mut self, batch: &Batch, rng: &mut dyn Rng) -> Result<UpdateStats> {
        ActorCritic::update(self, batch, rng)
    }

    fn updates(&self) -> u64 {
        self.updates
    }

    fn save(&self, path: &Path) -> Result<()> {
        ActorCritic::save(self, path)
    }

    fn named(&self) -> Named {
        ActorCritic::<N>::named(self)
    }
}

#[cfg(test)]
mod tests;
