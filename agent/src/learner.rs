//! The seam between the training loop and the learners: one value that
//! acts (greedy or exploring), updates on a batch, and saves and loads
//! itself, whichever family the algorithm's learner half names. The
//! sampler half is the replay buffer's business (`replay::build`).

use std::path::Path;

use rand::{Rng, RngExt};

use crate::actor_critic::{ActionBounds, ActorCritic, Variant};
use crate::config::{Exploration, LearnerKind, TrainConfig};
use crate::dqn::Dqn;
use crate::env::{ActionSpace, EnvShape};
use crate::net::ConvNet;
use crate::replay::{ActionSpec, Actions};
use crate::target_net::Net;
use crate::td::UpdateStats;
use crate::{Error, Result};

pub enum Learner {
    /// DQN, PER DQN, BT DQN, BT + PER DQN.
    Dqn(Dqn),
    /// The same on pixels: Table II's conv net (BatchNorm in training mode
    /// only for the online net inside `update`).
    ConvDqn(Dqn<ConvNet>),
    /// DDPG, PER DDPG, BT DDPG, TD3, BT TD3.
    ActorCritic(ActorCritic),
    /// The same on pixels: Table VI's conv actor and critics.
    ConvActorCritic(ActorCritic<ConvNet>),
}

impl Learner {
    /// A fresh learner for the config's algorithm on an env of `shape`;
    /// an algorithm that does not fit the env's action space is an error
    /// naming both.
    pub fn new(cfg: &TrainConfig, shape: &EnvShape) -> Result<Learner> {
        match (cfg.algo.learner(), &shape.action, shape.image) {
            (LearnerKind::Dqn, ActionSpace::Discrete { n, .. }, None) => Ok(Learner::Dqn(
                Dqn::new(shape.obs_dim, *n, &cfg.dqn_config(), cfg.seed)?,
            )),
            (LearnerKind::Dqn, ActionSpace::Discrete { n, .. }, Some(image)) => {
                Ok(Learner::ConvDqn(Dqn::pixels(
                    image,
                    shape.obs_dim,
                    *n,
                    &cfg.dqn_config(),
                    cfg.seed,
                )?))
            }
            (kind, ActionSpace::Box { low, high }, Some(image)) if kind.continuous() => {
                Ok(Learner::ConvActorCritic(ActorCritic::pixels(
                    variant(kind),
                    image,
                    shape.obs_dim,
                    ActionBounds::new(low.clone(), high.clone())?,
                    &cfg.actor_critic_config(),
                    cfg.seed,
                )?))
            }
            (kind, ActionSpace::Box { low, high }, None) if kind.continuous() => {
                Ok(Learner::ActorCritic(ActorCritic::new(
                    variant(kind),
                    shape.obs_dim,
                    ActionBounds::new(low.clone(), high.clone())?,
                    &cfg.actor_critic_config(),
                    cfg.seed,
                )?))
            }
            (_, space, _) => Err(mismatch(cfg, space)),
        }
    }

    /// Restores a learner saved by [`Learner::save`] for the same algorithm
    /// family and env.
    pub fn load(path: &Path, cfg: &TrainConfig, shape: &EnvShape) -> Result<Learner> {
        match (cfg.algo.learner(), &shape.action, shape.image) {
            (LearnerKind::Dqn, ActionSpace::Discrete { n, .. }, None) => Ok(Learner::Dqn(
                Dqn::load(path, shape.obs_dim, *n, &cfg.dqn_config())?,
            )),
            (LearnerKind::Dqn, ActionSpace::Discrete { n, .. }, Some(image)) => {
                let fresh = Dqn::pixels(image, shape.obs_dim, *n, &cfg.dqn_config(), 0)?;
                Ok(Learner::ConvDqn(fresh.restore(path)?))
            }
            (kind, ActionSpace::Box { low, high }, Some(image)) if kind.continuous() => {
                let fresh = ActorCritic::pixels(
                    variant(kind),
                    image,
                    shape.obs_dim,
                    ActionBounds::new(low.clone(), high.clone())?,
                    &cfg.actor_critic_config(),
                    0,
                )?;
                Ok(Learner::ConvActorCritic(fresh.restore(path)?))
            }
            (kind, ActionSpace::Box { low, high }, None) if kind.continuous() => {
                Ok(Learner::ActorCritic(ActorCritic::load(
                    path,
                    variant(kind),
                    shape.obs_dim,
                    ActionBounds::new(low.clone(), high.clone())?,
                    &cfg.actor_critic_config(),
                )?))
            }
            (_, space, _) => Err(mismatch(cfg, space)),
        }
    }

    /// The checkpoint file a learner of this kind writes.
    pub fn file_name(kind: LearnerKind) -> &'static str {
        match kind {
            LearnerKind::Dqn => "dqn.safetensors",
            LearnerKind::Ddpg => "ddpg.safetensors",
            LearnerKind::Td3 => "td3.safetensors",
        }
    }

    pub fn action_spec(&self) -> ActionSpec {
        match self {
            Learner::Dqn(_) | Learner::ConvDqn(_) => ActionSpec::Discrete,
            Learner::ActorCritic(ac) => ActionSpec::Continuous {
                dim: ac.bounds().dim(),
            },
            Learner::ConvActorCritic(ac) => ActionSpec::Continuous {
                dim: ac.bounds().dim(),
            },
        }
    }

    /// Greedy actions of `rows` (normalised) observations, `pixels` their
    /// images (empty without): argmax Q, or the actor without noise.
    pub fn greedy(&self, obs: &[f32], pixels: &[u8], rows: usize) -> Result<Actions> {
        Ok(match self {
            Learner::Dqn(d) => Actions::Discrete(d.greedy(obs, rows)?),
            Learner::ConvDqn(d) => Actions::Discrete(d.greedy_on(obs, pixels, rows)?),
            Learner::ActorCritic(ac) => continuous(ac.bounds(), ac.greedy(obs, rows)?),
            Learner::ConvActorCritic(ac) => {
                continuous(ac.bounds(), ac.greedy_on(obs, pixels, rows)?)
            }
        })
    }

    /// Exploring actions, row `i` for actor `i`.
    pub fn explore(
        &mut self,
        obs: &[f32],
        pixels: &[u8],
        rows: usize,
        how: Exploration,
        rng: &mut dyn Rng,
    ) -> Result<Actions> {
        match (self, how) {
            (Learner::Dqn(d), Exploration::Epsilon(eps)) => {
                epsilon_greedy(d, obs, pixels, rows, eps, rng).map(Actions::Discrete)
            }
            (Learner::ConvDqn(d), Exploration::Epsilon(eps)) => {
                epsilon_greedy(d, obs, pixels, rows, eps, rng).map(Actions::Discrete)
            }
            (Learner::ActorCritic(ac), Exploration::Uniform) => {
                Ok(continuous(ac.bounds(), ac.uniform(rows, rng)))
            }
            (Learner::ConvActorCritic(ac), Exploration::Uniform) => {
                Ok(continuous(ac.bounds(), ac.uniform(rows, rng)))
            }
            (Learner::ActorCritic(ac), Exploration::Noise(sigma)) => {
                let a = ac.explore(obs, pixels, rows, sigma, rng)?;
                Ok(continuous(ac.bounds(), a))
            }
            (Learner::ConvActorCritic(ac), Exploration::Noise(sigma)) => {
                let a = ac.explore(obs, pixels, rows, sigma, rng)?;
                Ok(continuous(ac.bounds(), a))
            }
            (_, how) => Err(Error::Config(format!(
                "exploration {how:?} does not fit this learner"
            ))),
        }
    }

    /// Actor `actor`'s episode ended (its OU noise restarts).
    pub fn end_episode(&mut self, actor: usize) {
        match self {
            Learner::ActorCritic(ac) => ac.end_episode(actor),
            Learner::ConvActorCritic(ac) => ac.end_episode(actor),
            Learner::Dqn(_) | Learner::ConvDqn(_) => {}
        }
    }

    /// One update on the batch (IS weights applied); `td_errors` feed
    /// `Replay::update_priorities`.
    pub fn update(
        &mut self,
        batch: &crate::replay::Batch,
        rng: &mut dyn Rng,
    ) -> Result<UpdateStats> {
        match self {
            Learner::Dqn(d) => d.update(batch),
            Learner::ConvDqn(d) => d.update(batch),
            Learner::ActorCritic(ac) => ac.update(batch, rng),
            Learner::ConvActorCritic(ac) => ac.update(batch, rng),
        }
    }

    /// Learner updates so far (critic updates for DDPG / TD3).
    pub fn updates(&self) -> u64 {
        match self {
            Learner::Dqn(d) => d.updates(),
            Learner::ConvDqn(d) => d.updates(),
            Learner::ActorCritic(ac) => ac.updates(),
            Learner::ConvActorCritic(ac) => ac.updates(),
        }
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        match self {
            Learner::Dqn(d) => d.save(path),
            Learner::ConvDqn(d) => d.save(path),
            Learner::ActorCritic(ac) => ac.save(path),
            Learner::ConvActorCritic(ac) => ac.save(path),
        }
    }

    /// The DQN, for metrics only it has (the grid world's Q error).
    pub fn dqn(&self) -> Option<&Dqn> {
        match self {
            Learner::Dqn(d) => Some(d),
            Learner::ConvDqn(_) | Learner::ActorCritic(_) | Learner::ConvActorCritic(_) => None,
        }
    }
}

fn variant(kind: LearnerKind) -> Variant {
    match kind {
        LearnerKind::Td3 => Variant::Td3,
        _ => Variant::Ddpg,
    }
}

fn continuous(bounds: &ActionBounds, values: Vec<f32>) -> Actions {
    Actions::Continuous {
        dim: bounds.dim(),
        values,
    }
}

fn mismatch(cfg: &TrainConfig, space: &ActionSpace) -> Error {
    let wants = if cfg.algo.learner().continuous() {
        "a continuous (Box)"
    } else {
        "a Discrete"
    };
    Error::Config(format!(
        "{} needs {wants} action space, but {} has {space}",
        cfg.algo.name(),
        cfg.env_id
    ))
}

/// Per actor, a uniform action with probability `eps`, else the greedy one
/// (one forward pass for all greedy rows; none when every actor explores).
fn epsilon_greedy<N: Net>(
    dqn: &Dqn<N>,
    obs: &[f32],
    pixels: &[u8],
    rows: usize,
    eps: f64,
    rng: &mut dyn Rng,
) -> Result<Vec<u32>> {
    let explore: Vec<bool> = (0..rows).map(|_| rng.random::<f64>() < eps).collect();
    let mut actions = if explore.iter().any(|e| !e) {
        dqn.greedy_on(obs, pixels, rows)?
    } else {
        vec![0; rows]
    };
    for (a, &e) in actions.iter_mut().zip(&explore) {
        if e {
            *a = rng.random_range(0..dqn.n_actions() as u32);
        }
    }
    Ok(actions)
}
