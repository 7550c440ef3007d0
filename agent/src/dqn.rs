//! The DQN learner shared by DQN, PER DQN and BT DQN (they differ only in
//! the sampler that fills the [`Batch`]).
//!
//! The TD target and its derivative are computed in plain Rust on the
//! network outputs, and backprop runs through the network only (from the
//! surrogate `sum(Q * dL/dQ)`, which has the same parameter gradients as the
//! loss): for batch 64 the loss head as tensor ops would cost more than its
//! arithmetic.

use std::path::Path;

use candle_core::backprop::GradStore;
use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::adam::{Adam, AdamConfig};
use crate::checkpoint;
use crate::net::Mlp;
use crate::replay::Batch;
use crate::{Error, Result};

/// The per-sample TD loss.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Loss {
    /// Huber with delta 1 (PyTorch's `SmoothL1Loss`).
    Huber,
    /// Squared error.
    Mse,
}

/// How the target network follows the online one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TargetUpdate {
    /// `theta_target <- eta theta + (1 - eta) theta_target` every `every` updates
    /// (Algorithm 1, line 14).
    Soft { eta: f64, every: u64 },
    /// Copy every `every` updates.
    Hard { every: u64 },
}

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
        match self.target {
            TargetUpdate::Soft { eta, every } => {
                if !(eta > 0.0 && eta <= 1.0) {
                    return bad(format!("soft target eta must be in (0, 1], got {eta}"));
                }
                if every == 0 {
                    return bad("target update interval must be at least 1".into());
                }
            }
            TargetUpdate::Hard { every: 0 } => {
                return bad("target update interval must be at least 1".into())
            }
            TargetUpdate::Hard { .. } => {}
        }
        Ok(())
    }
}

/// What one update measured.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateStats {
    /// The (IS-weighted) loss before the step.
    pub loss: f32,
    /// Mean of `Q(s_i, a_i)` over the batch, before the step.
    pub mean_q: f32,
    /// `y_i - Q(s_i, a_i)` per row, for `Replay::update_priorities`.
    pub td_errors: Vec<f32>,
}

/// Online and target Q networks with their optimizer.
pub struct Dqn {
    obs_dim: usize,
    n_actions: usize,
    cfg: DqnConfig,
    online: Mlp,
    target: Mlp,
    adam: Adam,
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

impl Dqn {
    /// A fresh learner; the target starts as a copy of the online net, whose
    /// initialisation is a function of `seed` alone.
    pub fn new(obs_dim: usize, n_actions: usize, cfg: &DqnConfig, seed: u64) -> Result<Dqn> {
        cfg.validate()?;
        let mut sizes = Vec::with_capacity(cfg.hidden.len() + 2);
        sizes.push(obs_dim);
        sizes.extend_from_slice(&cfg.hidden);
        sizes.push(n_actions);
        let online = Mlp::new(&sizes, seed)?;
        let target = Mlp::new(&sizes, seed)?;
        target.copy_from(&online)?;
        let adam = Adam::new(
            online.vars(),
            AdamConfig {
                lr: cfg.lr,
                max_grad_norm: cfg.max_grad_norm,
                ..AdamConfig::default()
            },
        )?;
        Ok(Dqn {
            obs_dim,
            n_actions,
            cfg: cfg.clone(),
            online,
            target,
            adam,
            updates: 0,
            scratch: Scratch::default(),
        })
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

    pub fn online(&self) -> &Mlp {
        &self.online
    }

    pub fn target(&self) -> &Mlp {
        &self.target
    }

    pub fn adam(&self) -> &Adam {
        &self.adam
    }

    /// Gradient steps taken so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Online Q values of `rows` observations: `rows * n_actions`, row-major.
    pub fn q_values(&self, obs: &[f32], rows: usize) -> Result<Vec<f32>> {
        let q_t = self
            .online
            .forward_t_no_grad(&self.obs_tensor(obs, rows)?)?;
        rows_of(&q_t, rows, self.n_actions)
    }

    /// Target-network Q values, same layout as [`Dqn::q_values`].
    pub fn target_q_values(&self, obs: &[f32], rows: usize) -> Result<Vec<f32>> {
        let q_t = self
            .target
            .forward_t_no_grad(&self.obs_tensor(obs, rows)?)?;
        rows_of(&q_t, rows, self.n_actions)
    }

    /// The greedy action of each row (the lowest index among ties).
    pub fn greedy(&self, obs: &[f32], rows: usize) -> Result<Vec<u32>> {
        let q = self.q_values(obs, rows)?;
        Ok(q.chunks_exact(self.n_actions).map(argmax).collect())
    }

    /// One gradient step on the batch (IS weights applied), then the target
    /// update when its schedule says so. `td_errors` feed `Replay::update_priorities`.
    pub fn update(&mut self, batch: &Batch) -> Result<UpdateStats> {
        let (grads, stats) = self.gradients(batch)?;
        self.adam.step(&grads)?;
        self.updates += 1;
        self.maybe_update_target()?;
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
        let next = Tensor::from_slice(&batch.next_obs, (rows, self.obs_dim), &Device::Cpu)?;
        read_into(&self.target.forward_t_no_grad(&next)?, &mut s.q_next)?;
        if self.cfg.double_dqn {
            read_into(&self.online.forward_t_no_grad(&next)?, &mut s.q_next_online)?;
        }

        let obs = Tensor::from_slice(&batch.obs, (rows, self.obs_dim), &Device::Cpu)?;
        let q_t = self.online.forward_t(&obs)?;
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
            let (l, dl) = match self.cfg.loss {
                Loss::Huber if td.abs() <= 1.0 => (0.5 * td * td, td),
                Loss::Huber => (td.abs() - 0.5, td.signum()),
                Loss::Mse => (td * td, 2.0 * td),
            };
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
        };
        Ok((grads, stats))
    }

    fn maybe_update_target(&mut self) -> Result<()> {
        match self.cfg.target {
            TargetUpdate::Soft { eta, every } if self.updates.is_multiple_of(every) => {
                self.target.blend_from(&self.online, eta as f32)
            }
            TargetUpdate::Hard { every } if self.updates.is_multiple_of(every) => {
                self.target.copy_from(&self.online)
            }
            _ => Ok(()),
        }
    }

    /// Writes online net, target net, Adam moments and the counters to one
    /// safetensors file, atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut tensors = Vec::new();
        for (prefix, net) in [("online", &self.online), ("target", &self.target)] {
            for (name, var) in net.named_vars() {
                tensors.push((format!("{prefix}.{name}"), var.as_tensor().clone()));
            }
        }
        let names: Vec<&str> = self.online.named_vars().map(|(n, _)| n).collect();
        for (name, (m, v)) in names.iter().zip(
            self.adam
                .first_moments()
                .iter()
                .zip(self.adam.second_moments()),
        ) {
            tensors.push((format!("adam.m.{name}"), m.as_tensor().clone()));
            tensors.push((format!("adam.v.{name}"), v.as_tensor().clone()));
        }
        let meta = DqnMeta {
            format: FORMAT.into(),
            sizes: self.online.sizes().to_vec(),
            updates: self.updates,
            adam_steps: self.adam.steps(),
        };
        checkpoint::save(path, &tensors, &meta)
    }

    /// Restores a learner saved by [`Dqn::save`]; `cfg` may change the
    /// hyperparameters but not the layer sizes.
    pub fn load(path: &Path, obs_dim: usize, n_actions: usize, cfg: &DqnConfig) -> Result<Dqn> {
        let (tensors, meta): (_, DqnMeta) = checkpoint::load(path)?;
        let fail = |msg: String| Error::Checkpoint {
            path: path.display().to_string(),
            msg,
        };
        let mut dqn = Dqn::new(obs_dim, n_actions, cfg, 0)?;
        if meta.format != FORMAT {
            return Err(fail(format!(
                "format {:?}, expected {FORMAT:?}",
                meta.format
            )));
        }
        if meta.sizes != dqn.online.sizes() {
            return Err(fail(format!(
                "layer sizes {:?}, the config gives {:?}",
                meta.sizes,
                dqn.online.sizes()
            )));
        }
        let names: Vec<String> = dqn
            .online
            .named_vars()
            .map(|(n, _)| n.to_string())
            .collect();
        let mut slots = Vec::new();
        for (prefix, net) in [("online", &dqn.online), ("target", &dqn.target)] {
            for (name, var) in net.named_vars() {
                slots.push((format!("{prefix}.{name}"), var.clone()));
            }
        }
        for (i, name) in names.iter().enumerate() {
            slots.push((
                format!("adam.m.{name}"),
                dqn.adam.first_moments()[i].clone(),
            ));
            slots.push((
                format!("adam.v.{name}"),
                dqn.adam.second_moments()[i].clone(),
            ));
        }
        for (key, var) in &slots {
            let t = tensors
                .get(key)
                .ok_or_else(|| fail(format!("missing tensor {key}")))?;
            var.set(t).map_err(|e| fail(format!("{key}: {e}")))?;
        }
        if tensors.len() != slots.len() {
            return Err(fail(format!(
                "{} tensors, expected {}",
                tensors.len(),
                slots.len()
            )));
        }
        dqn.updates = meta.updates;
        dqn.adam.set_steps(meta.adam_steps);
        Ok(dqn)
    }

    fn obs_tensor(&self, obs: &[f32], rows: usize) -> Result<Tensor> {
        if rows == 0 || obs.len() != rows * self.obs_dim {
            return Err(Error::Shape(format!(
                "{} observation values for {rows} rows of {}",
                obs.len(),
                self.obs_dim
            )));
        }
        Ok(Tensor::from_slice(obs, (rows, self.obs_dim), &Device::Cpu)?)
    }

    /// Checks every column's length and the action indices; returns the actions.
    fn check_batch<'b>(&self, b: &'b Batch) -> Result<&'b [u32]> {
        let m = b.len();
        let actions = b
            .actions
            .as_discrete()
            .ok_or_else(|| Error::Shape("DQN needs discrete actions".into()))?;
        let cols = [
            ("obs", b.obs.len(), m * self.obs_dim),
            ("next_obs", b.next_obs.len(), m * self.obs_dim),
            ("actions", actions.len(), m),
            ("rewards", b.rewards.len(), m),
            ("terminated", b.terminated.len(), m),
            ("weights", b.weights.len(), m),
        ];
        if m == 0 || b.obs_dim != self.obs_dim {
            return Err(Error::Shape(format!(
                "batch of {m} rows of {} values, the learner takes {}",
                b.obs_dim, self.obs_dim
            )));
        }
        if let Some((name, got, want)) = cols.iter().find(|(_, g, w)| g != w) {
            return Err(Error::Shape(format!(
                "batch {name} has {got} values, expected {want}"
            )));
        }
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
