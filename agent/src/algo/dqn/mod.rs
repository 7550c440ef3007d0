//! The DQN learner shared by DQN, PER DQN and BT DQN (they differ only in
//! the sampler that fills the [`Batch`]).
//!
//! The TD target and its derivative are computed in plain Rust on the
//! network outputs, and backprop runs through the network only (from the
//! surrogate `sum(Q * dL/dQ)`, which has the same parameter gradients as the
//! loss): for batch 64 the loss head as tensor ops would cost more than its
//! arithmetic.
//!
//! The Q net is any [`Net`]: the Table I MLP on vector observations
//! (`Dqn`, i.e. `Dqn<Mlp>`), or Table II's conv net on pixels
//! (`Dqn<ConvNet>`, [`Dqn::pixels`]), whose BatchNorm runs in training mode
//! only in the online net's recorded pass of an update (`Net::forward_t`)
//! and in evaluation mode everywhere else (acting, target values, double
//! DQN's action choice).

use std::path::Path;

use candle_core::backprop::GradStore;
use candle_core::{Device, Tensor};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use crate::algo::learner::{self, restored, Exploration, Family, Learner, Rows, RunPoint, Setup};
use crate::algo::schedule::linear;
use crate::algo::td::{self, check_columns, TdConfig, UpdateStats};
use crate::nets::adam::Adam;
use crate::nets::checkpoint::{self, Kind, Named, NetKind};
use crate::nets::host::read_into;
use crate::nets::target_net::{Net, TargetNet, TargetUpdate};
use crate::nets::{ConvNet, ImageShape, Mlp};
use crate::replay::{ActionSpec, Actions, Batch};
use crate::{Error, Result};

/// DQN as the registry lists it: the MLP on vectors, Table II's conv net
/// where the observation has an image.
pub const DQN: Family = Family {
    name: "dqn",
    about: "DQN: one Q net and its target (discrete actions)",
    continuous: false,
    build: |s| make(s, None),
    load: |s, path| make(s, Some(path)),
    table: "dqn",
};

/// A fresh learner (`from` None, initialised from `seed`) or one restored
/// from its checkpoint file.
fn make(s: &Setup, from: Option<&Path>) -> Result<Box<dyn Learner>> {
    let (n, d, cfg) = (s.n_actions()?, s.shape.obs_dim, s.settings()?);
    let seed = if from.is_some() { 0 } else { s.seed };
    match s.shape.image {
        None => restored(Dqn::new(d, n, s.td, &cfg, seed)?, from, Dqn::restore),
        Some(image) => restored(
            Dqn::pixels(image, d, n, s.td, &cfg, seed)?,
            from,
            Dqn::restore,
        ),
    }
}

/// The DQN learner's own settings, the config's `[dqn]` table; the TD
/// settings are [`TdConfig`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DqnConfig {
    /// Adam's learning rate.
    pub lr: f64,
    /// Hidden layer widths of the MLP (Table I: `[256, 256]`); the conv net
    /// on pixels has Table II's instead.
    pub hidden: Vec<usize>,
    /// Pick `a'` with the online net, value it with the target net.
    pub double_dqn: bool,
    pub eps_start: f64,
    pub eps_end: f64,
    /// Fraction of the run over which epsilon goes linearly from start to end.
    pub eps_fraction: f64,
}

impl Default for DqnConfig {
    /// Tables I and III for classic control (lr 1e-4, 256-256, epsilon 1
    /// to 0 over the run).
    fn default() -> Self {
        DqnConfig {
            lr: 1e-4,
            hidden: vec![256, 256],
            double_dqn: false,
            eps_start: 1.0,
            eps_end: 0.0,
            eps_fraction: 1.0,
        }
    }
}

impl DqnConfig {
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(m));
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!("lr must be > 0, got {}", self.lr));
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("hidden must list at least one non-zero width".into());
        }
        for (name, v) in [("eps_start", self.eps_start), ("eps_end", self.eps_end)] {
            if !(0.0..=1.0).contains(&v) {
                return bad(format!("{name} must be in [0, 1], got {v}"));
            }
        }
        if !(self.eps_fraction > 0.0 && self.eps_fraction <= 1.0) {
            return bad(format!(
                "eps_fraction must be in (0, 1], got {}",
                self.eps_fraction
            ));
        }
        Ok(())
    }

    /// Epsilon at `progress` in [0, 1] (fraction of the run done).
    pub fn epsilon(&self, progress: f64) -> f64 {
        linear(self.eps_start, self.eps_end, progress / self.eps_fraction)
    }
}

/// Online and target Q networks with their optimizer.
pub struct Dqn<N: Net = Mlp> {
    obs_dim: usize,
    n_actions: usize,
    td: TdConfig,
    target: TargetUpdate,
    cfg: DqnConfig,
    q: TargetNet<N>,
    net: NetKind,
    updates: u64,
    /// Reused buffers: network outputs and dL/dQ.
    scratch: Scratch,
}

#[derive(Default)]
struct Scratch {
    q: Vec<f32>,
    q_next: Vec<f32>,
    q_next_online: Vec<f32>,
    dq: Vec<f32>,
}

/// Header metadata of a DQN checkpoint (see `checkpoint.rs`); files written
/// before `kind` existed have `format` instead.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct DqnMeta {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    kind: Option<Kind>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    format: Option<String>,
    sizes: Vec<usize>,
    updates: u64,
    adam_steps: u64,
}

impl Dqn<Mlp> {
    /// A fresh learner; the target starts as a copy of the online net, whose
    /// initialisation is a function of `seed` alone.
    pub fn new(
        obs_dim: usize,
        n_actions: usize,
        td: &TdConfig,
        cfg: &DqnConfig,
        seed: u64,
    ) -> Result<Dqn> {
        td.validate()?;
        cfg.validate()?;
        let sizes = crate::nets::target_net::layer_sizes(obs_dim, &cfg.hidden, n_actions);
        let q = TargetNet::new(&sizes, seed, cfg.lr, td.max_grad_norm)?;
        Ok(Dqn::from_nets(obs_dim, n_actions, td, cfg, q, NetKind::Mlp))
    }

    /// Online Q values of `rows` observations: `rows * n_actions`, row-major.
    pub fn q_values(&self, obs: &[f32], rows: usize) -> Result<Vec<f32>> {
        self.q_values_on(obs, &[], rows)
    }

    /// Target-network Q values, same layout as [`Dqn::q_values`].
    pub fn target_q_values(&self, obs: &[f32], rows: usize) -> Result<Vec<f32>> {
        let q_t = self
            .q
            .target
            .forward_t_no_grad(&self.q.target.input(obs, &[], rows)?)?;
        rows_of(&q_t, rows, self.n_actions)
    }

    /// The greedy action of each row (the lowest index among ties).
    pub fn greedy(&self, obs: &[f32], rows: usize) -> Result<Vec<u32>> {
        self.greedy_on(obs, &[], rows)
    }

    /// Restores a learner saved by [`Dqn::save`]; `cfg` may change the
    /// hyperparameters but not the layer sizes.
    pub fn load(
        path: &Path,
        obs_dim: usize,
        n_actions: usize,
        td: &TdConfig,
        cfg: &DqnConfig,
    ) -> Result<Dqn> {
        Dqn::new(obs_dim, n_actions, td, cfg, 0)?.restore(path)
    }
}

impl Dqn<ConvNet> {
    /// Table II on pixels: Table VII's conv stack, 512, the action values;
    /// the `obs_dim` proprioceptive values (if any) join the conv features
    /// before the 512 layer. `cfg.hidden` is the MLP's and not used here.
    pub fn pixels(
        image: ImageShape,
        obs_dim: usize,
        n_actions: usize,
        td: &TdConfig,
        cfg: &DqnConfig,
        seed: u64,
    ) -> Result<Self> {
        td.validate()?;
        cfg.validate()?;
        let net = |seed| ConvNet::q_net(image, obs_dim, n_actions, seed);
        let q = TargetNet::from_nets(net(seed)?, net(seed)?, cfg.lr, td.max_grad_norm)?;
        Ok(Dqn::from_nets(
            obs_dim,
            n_actions,
            td,
            cfg,
            q,
            NetKind::Conv,
        ))
    }
}

impl<N: Net> Dqn<N> {
    fn from_nets(
        obs_dim: usize,
        n_actions: usize,
        td: &TdConfig,
        cfg: &DqnConfig,
        q: TargetNet<N>,
        net: NetKind,
    ) -> Self {
        Dqn {
            obs_dim,
            n_actions,
            td: td.clone(),
            target: td.target(),
            cfg: cfg.clone(),
            q,
            net,
            updates: 0,
            scratch: Scratch::default(),
        }
    }

    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    pub fn n_actions(&self) -> usize {
        self.n_actions
    }

    pub fn config(&self) -> &DqnConfig {
        &self.cfg
    }

    pub fn online(&self) -> &N {
        &self.q.online
    }

    pub fn target(&self) -> &N {
        &self.q.target
    }

    pub fn adam(&self) -> &Adam {
        &self.q.adam
    }

    /// Gradient steps taken so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Online Q values (evaluation mode) of `rows` observations, `pixels`
    /// their images (empty for the MLP): `rows * n_actions`, row-major.
    pub fn q_values_on(&self, obs: &[f32], pixels: &[u8], rows: usize) -> Result<Vec<f32>> {
        let net = &self.q.online;
        let q_t = net.forward_t_no_grad(&net.input(obs, pixels, rows)?)?;
        rows_of(&q_t, rows, self.n_actions)
    }

    /// The greedy action of each row (the lowest index among ties).
    pub fn greedy_on(&self, obs: &[f32], pixels: &[u8], rows: usize) -> Result<Vec<u32>> {
        let q = self.q_values_on(obs, pixels, rows)?;
        Ok(q.chunks_exact(self.n_actions).map(argmax).collect())
    }

    /// One gradient step on the batch (IS weights applied), then the target
    /// update when its schedule says so. `td_errors` feed `Replay::update_priorities`.
    pub fn update(&mut self, batch: &Batch) -> Result<UpdateStats> {
        let (grads, stats) = self.gradients(batch)?;
        self.q.adam.step(&grads)?;
        self.updates += 1;
        self.q.follow(&self.target, self.updates)?;
        Ok(stats)
    }

    /// The loss's gradients for the online parameters, and the stats.
    fn gradients(&mut self, batch: &Batch) -> Result<(GradStore, UpdateStats)> {
        let rows = batch.len();
        let actions = self.check_batch(batch)?;
        let a_n = self.n_actions;
        let s = &mut self.scratch;

        // Network outputs are feature-major, `[n_actions, rows]`: the value of
        // action `a` in row `i` is at `a * rows + i`.
        let at = |a: usize, i: usize| a * rows + i;
        // Bootstrap values, no graph.
        let next = self
            .q
            .online
            .input(&batch.next_obs, &batch.next_pixels, rows)?;
        read_into(&self.q.target.forward_t_no_grad(&next)?, &mut s.q_next)?;
        if self.cfg.double_dqn {
            read_into(
                &self.q.online.forward_t_no_grad(&next)?,
                &mut s.q_next_online,
            )?;
        }

        let obs = self.q.online.input(&batch.obs, &batch.pixels, rows)?;
        let q_t = self.q.online.forward_t(&obs)?;
        read_into(&q_t, &mut s.q)?;

        // max_a' Q_target(s', a'), or Double DQN's Q_target(s', argmax_a' Q(s', a')).
        let q_next: Vec<f32> = (0..rows)
            .map(|i| {
                if self.cfg.double_dqn {
                    let pick = argmax_by(a_n, |a| s.q_next_online[at(a, i)]);
                    s.q_next[at(pick, i)]
                } else {
                    (0..a_n)
                        .map(|a| s.q_next[at(a, i)])
                        .fold(f32::NEG_INFINITY, f32::max)
                }
            })
            .collect();
        let y = td::targets(self.td.gamma, batch, &q_next);
        let q_sa: Vec<f32> = (0..rows).map(|i| s.q[at(actions[i] as usize, i)]).collect();
        let step = td::weighted(self.td.loss, &batch.weights, &y, &q_sa);
        // The loss's slope is in Q(s_i, a_i) alone.
        s.dq.clear();
        s.dq.resize(rows * a_n, 0.0);
        for (i, &act) in actions.iter().enumerate() {
            s.dq[at(act as usize, i)] = step.dq[i];
        }

        let dq = Tensor::from_slice(&s.dq, (a_n, rows), &Device::Cpu)?;
        let grads = q_t.mul(&dq)?.sum_all()?.backward()?;
        let stats = UpdateStats {
            loss: step.loss,
            mean_q: step.mean_q,
            td_errors: step.td_errors,
            actor_loss: None,
        };
        Ok((grads, stats))
    }

    /// What this learner's checkpoint holds.
    fn kind(&self) -> Kind {
        Kind::new("dqn", self.net)
    }

    /// The checkpoint names of everything `save` writes.
    fn named(&self) -> Named {
        let mut named = Named::default();
        self.q.name_into("", &mut named);
        named
    }

    /// Writes online net, target net, Adam moments and the counters to one
    /// safetensors file, atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let meta = DqnMeta {
            kind: Some(self.kind()),
            format: None,
            sizes: self.q.online.sizes(),
            updates: self.updates,
            adam_steps: self.q.adam.steps(),
        };
        self.named().save(path, &meta)
    }

    /// This fresh learner with everything [`Dqn::save`] wrote to `path`
    /// (BatchNorm running statistics included); the config may change
    /// hyperparameters but not the net's sizes.
    pub fn restore(mut self, path: &Path) -> Result<Self> {
        let (tensors, meta): (_, DqnMeta) = checkpoint::load(path)?;
        let saved = checkpoint::saved_kind(path, &meta.kind, &meta.format)?;
        checkpoint::check_kind(path, &saved, &self.kind())?;
        checkpoint::check_sizes(path, "layer", &meta.sizes, &self.q.online.sizes())?;
        self.named().restore(path, &tensors)?;
        self.updates = meta.updates;
        self.q.adam.set_steps(meta.adam_steps);
        Ok(self)
    }

    /// Checks every column's length and the action indices; returns the actions.
    fn check_batch<'b>(&self, b: &'b Batch) -> Result<&'b [u32]> {
        let actions = b
            .actions
            .as_discrete()
            .ok_or_else(|| Error::Shape("DQN needs discrete actions".into()))?;
        check_columns(b, self.obs_dim, actions.len(), b.len())?;
        if let Some(a) = actions.iter().find(|&&a| a as usize >= self.n_actions) {
            return Err(Error::Shape(format!(
                "action {a} of {} actions",
                self.n_actions
            )));
        }
        Ok(actions)
    }
}

impl<N: Net + Send + 'static> Learner for Dqn<N> {
    fn action_spec(&self) -> ActionSpec {
        ActionSpec::Discrete
    }

    fn exploration(&self, at: RunPoint) -> Exploration {
        Exploration::Epsilon(self.cfg.epsilon(at.progress))
    }

    fn greedy(&self, obs: Rows) -> Result<Actions> {
        Ok(Actions::Discrete(
            self.greedy_on(obs.vector, obs.pixels, obs.rows)?,
        ))
    }

    /// Per actor, a uniform action with probability `eps`, else the greedy
    /// one (one forward pass for all greedy rows; none when every actor
    /// explores).
    fn explore(&mut self, obs: Rows, how: Exploration, rng: &mut dyn Rng) -> Result<Actions> {
        let Exploration::Epsilon(eps) = how else {
            return Err(learner::unfit(how));
        };
        let explore: Vec<bool> = (0..obs.rows).map(|_| rng.random::<f64>() < eps).collect();
        let mut actions = if explore.iter().any(|e| !e) {
            self.greedy_on(obs.vector, obs.pixels, obs.rows)?
        } else {
            vec![0; obs.rows]
        };
        for (a, &e) in actions.iter_mut().zip(&explore) {
            if e {
                *a = rng.random_range(0..self.n_actions as u32);
            }
        }
        Ok(Actions::Discrete(actions))
    }

    fn update(&mut self, batch: &Batch, _rng: &mut dyn Rng) -> Result<UpdateStats> {
        Dqn::update(self, batch)
    }

    fn updates(&self) -> u64 {
        self.updates
    }

    fn save(&self, path: &Path) -> Result<()> {
        Dqn::save(self, path)
    }

    fn named(&self) -> Named {
        Dqn::<N>::named(self)
    }

    fn q_values(&self, obs: &[f32], rows: usize) -> Option<Result<Vec<f32>>> {
        Some(self.q_values_on(obs, &[], rows))
    }
}

/// The index of the largest `value(i)`, `i < n` (the lowest among ties).
fn argmax_by(n: usize, value: impl Fn(usize) -> f32) -> usize {
    let mut best = 0;
    for i in 1..n {
        if value(i) > value(best) {
            best = i;
        }
    }
    best
}

fn argmax(row: &[f32]) -> u32 {
    argmax_by(row.len(), |i| row[i]) as u32
}

/// A feature-major `[n, rows]` network output as `rows * n` row-major values.
fn rows_of(q_t: &Tensor, rows: usize, n: usize) -> Result<Vec<f32>> {
    let mut cols = Vec::new();
    read_into(q_t, &mut cols)?;
    let mut out = Vec::with_capacity(rows * n);
    for i in 0..rows {
        out.extend((0..n).map(|a| cols[a * rows + i]));
    }
    Ok(out)
}

#[cfg(test)]
mod tests;
