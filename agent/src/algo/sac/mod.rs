//! SAC (Haarnoja et al. 2018) as Stable-Baselines3 runs it by default: a
//! tanh-squashed Gaussian actor, twin critics with their targets (clipped
//! double Q), and the entropy temperature `alpha` learned towards a target
//! entropy of `-dim(A)`. With the backtrack sampler filling the batch (IS
//! weights in `batch.weights`), BT SAC.
//!
//! Per update, in SB3's order:
//! 1. `alpha` steps on `-log alpha * (log pi(a|s) + H_target)`, `a` drawn
//!    fresh from the actor;
//! 2. both critics step towards `y = r + gamma (1 - terminated) (min_c
//!    Q'_c(s', a') - alpha log pi(a'|s'))` with `a' ~ pi(s')`;
//! 3. the actor steps on `alpha log pi(a|s) - min_c Q_c(s, a)` through the
//!    reparameterised `a` (critics detached);
//! 4. the critics' targets follow their schedule.
//!
//! `alpha` is the value before its step throughout, and steps at `actor_lr`
//! (SB3 uses one rate for all). SAC's settings are the config's `[sac]`
//! table ([`SacConfig`]), the TD settings the config's.

use std::path::Path;

use candle_core::{Device, Tensor, Var};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::algo::actor_critic::critic_step;
use crate::algo::learner::{
    self, restored, ActionBounds, Exploration, Family, Learner, Rows, RunPoint, Setup,
};
use crate::algo::noise::standard_normal;
use crate::algo::td::{self, check_columns, TdConfig, UpdateStats};
use crate::nets::adam::{Adam, AdamConfig};
use crate::nets::checkpoint::{self, Kind, Named, NetKind};
use crate::nets::host::read;
use crate::nets::policy::{check_rates_and_widths, Critic, NetSpec, Nets};
use crate::nets::target_net::{name_adam, name_net, Net, TargetNet, TargetUpdate};
use crate::nets::Mlp;
use crate::replay::{ActionSpec, Actions, Batch};
use crate::{Error, Result};

/// SAC as the registry lists it.
pub const SAC: Family = Family {
    name: "sac",
    about: "SAC: tanh-Gaussian actor, twin critics, learned entropy temperature",
    continuous: true,
    build: |s| Ok(Box::new(make(s, s.seed)?)),
    load: |s, path| restored(make(s, 0)?, Some(path), Sac::restore),
    table: "sac",
};

/// A fresh learner for the setup's env (vector observations only).
fn make(s: &Setup, seed: u64) -> Result<Sac> {
    if s.shape.image.is_some() {
        return Err(Error::Config(
            "sac learns from vector observations; use observation = \"state\"".into(),
        ));
    }
    Sac::new(s.shape.obs_dim, s.bounds()?, s.td, &s.settings()?, seed)
}

/// The log std of the actor's Gaussian is clipped to this range (SB3's).
const LOG_STD: (f32, f32) = (-20.0, 2.0);
/// Keeps `log(1 - tanh(u)^2)` finite where the tanh saturates (SB3's).
const SQUASH_EPS: f32 = 1e-6;

/// SAC's settings, the config's `[sac]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// Adam's learning rate for the actor and for `alpha`.
    pub actor_lr: f64,
    /// Adam's learning rate for the critics.
    pub critic_lr: f64,
    /// The actor's hidden widths.
    pub actor_hidden: Vec<usize>,
    /// Each critic's hidden widths; its input is [obs, action].
    pub critic_hidden: Vec<usize>,
    /// The temperature `alpha` at the start (SB3: 1.0).
    pub ent_coef_init: f64,
    /// Learn `alpha` (true, SB3's `ent_coef = "auto"`); false keeps it at
    /// `ent_coef_init`.
    pub learn_ent_coef: bool,
    /// The entropy `alpha` is tuned towards; absent: `-dim(A)`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_entropy: Option<f64>,
}

impl Default for SacConfig {
    /// The actor-critics' rates and widths (`agent/presets/sac.toml` has
    /// SB3's), SB3's temperature.
    fn default() -> Self {
        SacConfig {
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            actor_hidden: vec![256, 256],
            critic_hidden: vec![256, 256],
            ent_coef_init: 1.0,
            learn_ent_coef: true,
            target_entropy: None,
        }
    }
}

impl SacConfig {
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(m));
        let (actor, critic) = (&self.actor_hidden, &self.critic_hidden);
        check_rates_and_widths(self.actor_lr, self.critic_lr, actor, critic)?;
        if !(self.ent_coef_init > 0.0 && self.ent_coef_init.is_finite()) {
            return bad(format!(
                "ent_coef_init must be > 0, got {}",
                self.ent_coef_init
            ));
        }
        match self.target_entropy {
            Some(h) if !h.is_finite() => bad(format!("target_entropy must be finite, got {h}")),
            _ => Ok(()),
        }
    }
}

/// Header metadata of a SAC checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Meta {
    kind: Kind,
    actor_sizes: Vec<usize>,
    critic_sizes: Vec<usize>,
    updates: u64,
    /// The actor's Adam, each critic's, then alpha's (when learned).
    adam_steps: Vec<u64>,
}

/// The actor, the twin critics with their targets, the temperature, and
/// their optimizers.
pub struct Sac {
    td: TdConfig,
    target: TargetUpdate,
    obs_dim: usize,
    bounds: ActionBounds,
    /// `obs -> actor_hidden -> [mean, log std]` per action value.
    actor: Mlp,
    actor_adam: Adam,
    critics: Vec<TargetNet<Mlp>>,
    log_alpha: Var,
    /// `None` when alpha is fixed.
    alpha_adam: Option<Adam>,
    target_entropy: f64,
    updates: u64,
}

/// A reparameterised draw from the actor: the pre-tanh values `u`
/// (feature-major `[dim, rows]`) and `log pi` per row (`[1, rows]`).
struct Draw {
    u: Tensor,
    log_prob: Tensor,
}

impl Sac {
    /// A fresh learner: the actor from `seed`, critic `i` from `seed + 1 + i`.
    pub fn new(
        obs_dim: usize,
        bounds: ActionBounds,
        td: &TdConfig,
        cfg: &SacConfig,
        seed: u64,
    ) -> Result<Sac> {
        td.validate()?;
        cfg.validate()?;
        let dim = bounds.dim();
        let spec = NetSpec {
            obs_dim,
            action_dim: dim,
            actor_out: 2 * dim,
            critics: 2,
            actor_hidden: &cfg.actor_hidden,
            critic_hidden: &cfg.critic_hidden,
            actor_lr: cfg.actor_lr,
            critic_lr: cfg.critic_lr,
            max_grad_norm: td.max_grad_norm,
            shared_encoder: false,
            head_norm: false,
            seed,
        };
        // SAC's actor has no target: its copy in `Nets` is dropped.
        let Nets { actor, critics } = Nets::mlp(&spec)?;
        let log_alpha = Var::from_slice(&[cfg.ent_coef_init.ln() as f32], 1, &Device::Cpu)?;
        let alpha_adam = cfg
            .learn_ent_coef
            .then(|| {
                let adam = AdamConfig {
                    lr: cfg.actor_lr,
                    max_grad_norm: None,
                    ..AdamConfig::default()
                };
                Adam::new(vec![log_alpha.clone()], adam)
            })
            .transpose()?;
        Ok(Sac {
            td: td.clone(),
            target: td.target(),
            target_entropy: cfg.target_entropy.unwrap_or(-(dim as f64)),
            obs_dim,
            bounds,
            actor: actor.online,
            actor_adam: actor.adam,
            critics,
            log_alpha,
            alpha_adam,
            updates: 0,
        })
    }

    /// The temperature now.
    pub fn alpha(&self) -> Result<f32> {
        Ok(self.log_alpha.as_tensor().exp()?.to_vec1::<f32>()?[0])
    }

    /// `[mean; log std]` of `rows` observations, feature-major, log std clipped.
    fn gaussian(&self, out: &Tensor) -> Result<(Tensor, Tensor)> {
        let d = self.bounds.dim();
        let mean = out.narrow(0, 0, d)?;
        let log_std = out.narrow(0, d, d)?.clamp(LOG_STD.0, LOG_STD.1)?;
        Ok((mean, log_std))
    }

    /// Standard normal draws, feature-major `[dim, rows]`.
    fn noise(&self, rows: usize, rng: &mut dyn Rng) -> Result<Tensor> {
        let d = self.bounds.dim();
        let eps: Vec<f32> = (0..d * rows).map(|_| standard_normal(rng) as f32).collect();
        Ok(Tensor::from_vec(eps, (d, rows), &Device::Cpu)?)
    }

    /// `u = mean + std * eps` (feature-major, with the graph of `out`, the
    /// actor's output), and the `eps` and `log std` it was drawn with.
    fn reparameterise(&self, out: &Tensor, rng: &mut dyn Rng) -> Result<(Tensor, Tensor, Tensor)> {
        let (mean, log_std) = self.gaussian(out)?;
        let eps = self.noise(out.dim(1)?, rng)?;
        let u = (&mean + log_std.exp()?.mul(&eps)?)?;
        Ok((u, eps, log_std))
    }

    /// `u` and `log pi(tanh(u))`: the Gaussian's density at `u` is that of
    /// `eps`, less `log std`, and the tanh's Jacobian is `1 - tanh(u)^2`.
    fn draw(&self, out: &Tensor, rng: &mut dyn Rng) -> Result<Draw> {
        let (u, eps, log_std) = self.reparameterise(out, rng)?;
        let half_log_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
        let gauss = ((eps.sqr()?.affine(-0.5, -half_log_2pi)?) - &log_std)?;
        let squash = u
            .tanh()?
            .sqr()?
            .affine(-1.0, 1.0 + SQUASH_EPS as f64)?
            .log()?;
        let log_prob = (gauss - squash)?.sum_keepdim(0)?;
        Ok(Draw { u, log_prob })
    }

    /// The actor's output on `rows` observations, without a graph.
    fn output(&self, obs: &[f32], rows: usize) -> Result<Tensor> {
        self.actor
            .forward_t_no_grad(&self.actor.input(obs, &[], rows)?)
    }

    /// A draw on the host: actions row-major in the box, and `log pi` per row.
    fn sample(&self, obs: &[f32], rows: usize, rng: &mut dyn Rng) -> Result<(Vec<f32>, Vec<f32>)> {
        let d = self.draw(&self.output(obs, rows)?, rng)?;
        Ok((
            self.bounds.scale_host(&read(&d.u)?, rows),
            read(&d.log_prob)?,
        ))
    }

    /// Exploring actions, row-major in the box: a draw whose `log pi` the
    /// env step does not need.
    fn act(&self, obs: &[f32], rows: usize, rng: &mut dyn Rng) -> Result<Vec<f32>> {
        let (u, _, _) = self.reparameterise(&self.output(obs, rows)?, rng)?;
        Ok(self.bounds.scale_host(&read(&u)?, rows))
    }

    /// `Q_c(s, a)` of the detached online critics on the actor's actions
    /// (feature-major, with their graph), the smaller per row: `[1, rows]`.
    fn min_q_on(&self, obs_t: &Tensor, actions_t: &Tensor) -> Result<Tensor> {
        let mut min: Option<Tensor> = None;
        for c in &self.critics {
            let q = c
                .online
                .forward_t_no_grad(&c.online.with_action_tensor(obs_t, actions_t)?)?;
            min = Some(match min {
                Some(m) => m.minimum(&q)?,
                None => q,
            });
        }
        Ok(min.expect("two critics"))
    }

    /// `min_c Q'_c(s', a') - alpha log pi(a'|s')`, `a' ~ pi(s')`, per row.
    fn soft_next_values(&self, batch: &Batch, alpha: f32, rng: &mut dyn Rng) -> Result<Vec<f32>> {
        let rows = batch.len();
        let (next_actions, next_log_prob) = self.sample(&batch.next_obs, rows, rng)?;
        let dim = self.bounds.dim();
        let mut min = vec![f32::INFINITY; rows];
        for c in &self.critics {
            let x = c
                .target
                .with_actions(&batch.next_obs, &[], &next_actions, dim, rows)?;
            let q = read(&c.target.forward_t_no_grad(&x)?)?;
            for (m, q) in min.iter_mut().zip(q) {
                *m = m.min(q);
            }
        }
        Ok(min
            .iter()
            .zip(&next_log_prob)
            .map(|(q, lp)| q - alpha * lp)
            .collect())
    }

    /// One update on the batch (the module doc's order).
    pub fn update(&mut self, batch: &Batch, rng: &mut dyn Rng) -> Result<UpdateStats> {
        self.check_batch(batch)?;
        let rows = batch.len();
        let alpha = self.alpha()?;
        let obs_t = self.actor.input(&batch.obs, &[], rows)?;
        let pi = self.draw(&self.actor.forward_t(&obs_t)?, rng)?;
        if let Some(adam) = &mut self.alpha_adam {
            let gap = pi.log_prob.detach().affine(1.0, self.target_entropy)?;
            let loss = self
                .log_alpha
                .as_tensor()
                .broadcast_mul(&gap)?
                .mean_all()?
                .neg()?;
            adam.step(&loss.backward()?)?;
        }

        let q_next = self.soft_next_values(batch, alpha, rng)?;
        let y = td::targets(self.td.gamma, batch, &q_next);
        let (mut loss, mean_q, td_errors) =
            critic_step(&mut self.critics[0], self.td.loss, batch, &y)?;
        loss += critic_step(&mut self.critics[1], self.td.loss, batch, &y)?.0;

        let a_t = self.bounds.scale_tensor(&pi.u)?;
        let actor_loss =
            (pi.log_prob.affine(alpha as f64, 0.0)? - self.min_q_on(&obs_t, &a_t)?)?.mean_all()?;
        self.actor_adam.step(&actor_loss.backward()?)?;

        self.updates += 1;
        for c in &self.critics {
            c.follow(&self.target, self.updates)?;
        }
        Ok(UpdateStats {
            loss: loss / 2.0,
            mean_q,
            td_errors,
            actor_loss: Some(actor_loss.to_scalar::<f32>()?),
        })
    }

    fn named(&self) -> Named {
        let mut named = Named::default();
        name_net("actor.online.", &self.actor, &mut named);
        name_adam("actor.", &self.actor, &self.actor_adam, &mut named);
        for (i, c) in self.critics.iter().enumerate() {
            c.name_into(&format!("critic{i}."), &mut named);
        }
        named.push("log_alpha".into(), &self.log_alpha);
        if let Some(adam) = &self.alpha_adam {
            named.push("alpha.adam.m".into(), &adam.first_moments()[0]);
            named.push("alpha.adam.v".into(), &adam.second_moments()[0]);
        }
        named
    }

    fn adams(&self) -> impl Iterator<Item = &Adam> {
        std::iter::once(&self.actor_adam)
            .chain(self.critics.iter().map(|c| &c.adam))
            .chain(&self.alpha_adam)
    }

    /// Writes the actor, the critics and their targets, alpha, every Adam's
    /// moments and the counters to one safetensors file, atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let meta = Meta {
            kind: Kind::new(SAC.name, NetKind::Mlp),
            actor_sizes: self.actor.sizes().to_vec(),
            critic_sizes: self.critics[0].online.sizes().to_vec(),
            updates: self.updates,
            adam_steps: self.adams().map(Adam::steps).collect(),
        };
        self.named().save(path, &meta)
    }

    /// This fresh learner with everything [`Sac::save`] wrote to `path`.
    pub fn restore(mut self, path: &Path) -> Result<Sac> {
        let (tensors, meta): (_, Meta) = checkpoint::load(path)?;
        checkpoint::check_kind(path, &meta.kind, &Kind::new(SAC.name, NetKind::Mlp))?;
        checkpoint::check_sizes(path, "actor", &meta.actor_sizes, self.actor.sizes())?;
        checkpoint::check_sizes(
            path,
            "critic",
            &meta.critic_sizes,
            self.critics[0].online.sizes(),
        )?;
        self.named().restore(path, &tensors)?;
        let adams = std::iter::once(&mut self.actor_adam)
            .chain(self.critics.iter_mut().map(|c| &mut c.adam))
            .chain(&mut self.alpha_adam);
        for (adam, &steps) in adams.zip(&meta.adam_steps) {
            adam.set_steps(steps);
        }
        self.updates = meta.updates;
        Ok(self)
    }

    fn check_batch(&self, b: &Batch) -> Result<()> {
        let d = self.bounds.dim();
        match b.actions.as_continuous() {
            Some((values, dim)) if dim == d => {
                check_columns(b, self.obs_dim, values.len(), b.len() * d)
            }
            _ => Err(Error::Shape(format!(
                "SAC needs continuous actions of {d} values"
            ))),
        }
    }
}

impl Learner for Sac {
    fn action_spec(&self) -> ActionSpec {
        ActionSpec::Continuous {
            dim: self.bounds.dim(),
        }
    }

    /// Uniform until learning starts (SB3's `learning_starts`), then the
    /// policy's own draws.
    fn exploration(&self, at: RunPoint) -> Exploration {
        if at.learning {
            Exploration::Policy
        } else {
            Exploration::Uniform
        }
    }

    /// `tanh(mean)`, in the box.
    fn greedy(&self, obs: Rows) -> Result<Actions> {
        let (mean, _) = self.gaussian(&self.output(obs.vector, obs.rows)?)?;
        let a = self
            .bounds
            .scale_host(&read(&mean.contiguous()?)?, obs.rows);
        Ok(learner::continuous(&self.bounds, a))
    }

    fn explore(&mut self, obs: Rows, how: Exploration, rng: &mut dyn Rng) -> Result<Actions> {
        let a = match how {
            Exploration::Uniform => self.bounds.uniform(obs.rows, rng),
            Exploration::Policy => self.act(obs.vector, obs.rows, rng)?,
            other => return Err(learner::unfit(other)),
        };
        Ok(learner::continuous(&self.bounds, a))
    }

    fn update(&mut self, batch: &Batch, rng: &mut dyn Rng) -> Result<UpdateStats> {
        Sac::update(self, batch, rng)
    }

    fn updates(&self) -> u64 {
        self.updates
    }

    fn save(&self, path: &Path) -> Result<()> {
        Sac::save(self, path)
    }

    fn named(&self) -> Named {
        Sac::named(self)
    }
}

#[cfg(test)]
mod tests;
