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
use serde::{Deserialize, Serialize};

use crate::adam::Adam;
use crate::checkpoint::{self, Named};
use crate::net::{ConvNet, ImageShape, Mlp, Output, TABLE_VII};
use crate::replay::Batch;
use crate::target_net::{Net, TargetNet};
use crate::td::check_columns;
pub use crate::td::{Loss, TargetUpdate, UpdateStats};
use crate::{Error, Result};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DqnConfig {
    pub gamma: f64,
    pub lr: f64,
    /// Hidden layer widths (Table I: `[256, 256]`).
    pub hidden: Vec<usize>,
    /// Pick `a'` with the online net, value it with the target net.
    pub double_dqn: bool,
    pub loss: Loss,
    pub target: TargetUpdate,
    /// Global gradient-norm clip, `None` for none.
    pub max_grad_norm: Option<f64>,
}

impl Default for DqnConfig {
    /// Tables I and III for classic control (gamma 0.99, lr 1e-4, 256-256);
    /// the target schedule is not in the paper: a soft update with
    /// eta = 0.005 every step. `presets.rs` owns the per-env choices.
    fn default() -> Self {
        DqnConfig {
            gamma: 0.99,
            lr: 1e-4,
            hidden: vec![256, 256],
            double_dqn: false,
            loss: Loss::Huber,
            target: TargetUpdate::Soft {
                eta: 0.005,
                every: 1,
            },
            max_grad_norm: None,
        }
    }
}

impl DqnConfig {
    fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(m));
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad(format!("gamma must be in [0, 1], got {}", self.gamma));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!("lr must be positive, got {}", self.lr));
        }
        self.target.validate()
    }
}

/// Online and target Q networks with their optimizer.
pub struct Dqn<N: Net = Mlp> {
    obs_dim: usize,
    n_actions: usize,
    cfg: DqnConfig,
    q: TargetNet<N>,
    /// The checkpoint format this kind of net writes.
    format: &'static str,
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

/// Header metadata of a DQN checkpoint (see `checkpoint.rs`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct DqnMeta {
    format: String,
    sizes: Vec<usize>,
    updates: u64,
    adam_steps: u64,
}

const FORMAT: &str = "agent.dqn.v1";
const CONV_FORMAT: &str = "agent.dqn-conv.v1";

impl Dqn<Mlp> {
    /// A fresh learner; the target starts as a copy of the online net, whose
    /// initialisation is a function of `seed` alone.
    pub fn new(obs_dim: usize, n_actions: usize, cfg: &DqnConfig, seed: u64) -> Result<Dqn> {
        cfg.validate()?;
        let sizes = crate::target_net::layer_sizes(obs_dim, &cfg.hidden, n_actions);
        let q = TargetNet::new(&sizes, seed, cfg.lr, cfg.max_grad_norm)?;
        Ok(Dqn::from_nets(obs_dim, n_actions, cfg, q, FORMAT))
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
    pub fn load(path: &Path, obs_dim: usize, n_actions: usize, cfg: &DqnConfig) -> Result<Dqn> {
        Dqn::new(obs_dim, n_actions, cfg, 0)?.restore(path)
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
        cfg: &DqnConfig,
        seed: u64,
    ) -> Result<Self> {
        cfg.validate()?;
        let net = |seed| {
            ConvNet::new(
                image,
                &TABLE_VII,
                obs_dim,
                &[512],
                n_actions,
                Output::Linear,
                seed,
            )
        };
        let q = TargetNet::from_nets(net(seed)?, net(seed)?, cfg.lr, cfg.max_grad_norm)?;
        Ok(Dqn::from_nets(obs_dim, n_actions, cfg, q, CONV_FORMAT))
    }
}

impl<N: Net> Dqn<N> {
    fn from_nets(
        obs_dim: usize,
        n_actions: usize,
        cfg: &DqnConfig,
        q: TargetNet<N>,
        format: &'static str,
    ) -> Self {
        Dqn {
            obs_dim,
            n_actions,
            cfg: cfg.clone(),
            q,
            format,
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
        self.q.follow(&self.cfg.target, self.updates)?;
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

        let gamma = self.cfg.gamma as f32;
        let inv_m = 1.0 / rows as f32;
        let mut td_errors = Vec::with_capacity(rows);
        let (mut loss, mut sum_q) = (0f64, 0f64);
        s.dq.clear();
        s.dq.resize(rows * a_n, 0.0);
        for (i, &act) in actions.iter().enumerate() {
            let boot = if batch.terminated[i] {
                0.0
            } else if self.cfg.double_dqn {
                let pick = argmax_by(a_n, |a| s.q_next_online[at(a, i)]);
                s.q_next[at(pick, i)]
            } else {
                (0..a_n)
                    .map(|a| s.q_next[at(a, i)])
                    .fold(f32::NEG_INFINITY, f32::max)
            };
            let y = batch.rewards[i] + gamma * boot;
            let k = at(act as usize, i);
            let q_sa = s.q[k];
            let td = y - q_sa;
            let w = batch.weights[i];
            // dL/dQ(s_i, a_i) = -(w_i / M) * dloss/dtd.
            let (l, dl) = self.cfg.loss.value_and_slope(td);
            loss += (w * l) as f64;
            sum_q += q_sa as f64;
            s.dq[k] = -w * inv_m * dl;
            td_errors.push(td);
        }

        let dq = Tensor::from_slice(&s.dq, (a_n, rows), &Device::Cpu)?;
        let grads = q_t.mul(&dq)?.sum_all()?.backward()?;
        let stats = UpdateStats {
            loss: (loss / rows as f64) as f32,
            mean_q: (sum_q / rows as f64) as f32,
            td_errors,
            actor_loss: None,
        };
        Ok((grads, stats))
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
            format: self.format.into(),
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
        checkpoint::check_format(path, &meta.format, self.format)?;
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

/// Copies a contiguous CPU f32 tensor into `out`, reusing its allocation.
fn read_into(t: &Tensor, out: &mut Vec<f32>) -> Result<()> {
    let (storage, layout) = t.storage_and_layout();
    let candle_core::Storage::Cpu(cpu) = &*storage else {
        return Err(Error::Shape("the learner runs on the CPU only".into()));
    };
    out.clear();
    out.extend_from_slice(crate::inplace::f32_slice(cpu, layout)?);
    Ok(())
}

#[cfg(test)]
mod tests;
