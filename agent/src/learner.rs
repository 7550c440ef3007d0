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
use crate::replay::{ActionSpec, Actions};
use crate::td::UpdateStats;
use crate::{Error, Result};

pub enum Learner {
    /// DQN, PER DQN, BT DQN, BT + PER DQN.
    Dqn(Dqn),
    /// DDPG, PER DDPG, BT DDPG, TD3, BT TD3.
    ActorCritic(ActorCritic),
}

impl Learner {
    /// A fresh learner for the config's algorithm on an env of `shape`;
    /// an algorithm that does not fit the env's action space is an error
    /// naming both.
    pub fn new(cfg: &TrainConfig, shape: &EnvShape) -> Result<Learner> {
        match (cfg.algo.learner(), &shape.action) {
            (LearnerKind::Dqn, ActionSpace::Discrete { n, .. }) => Ok(Learner::Dqn(Dqn::new(
                shape.obs_dim,
                *n,
                &cfg.dqn_config(),
                cfg.seed,
            )?)),
            (kind, ActionSpace::Box { low, high }) if kind.continuous() => {
                Ok(Learner::ActorCritic(ActorCritic::new(
                    variant(kind),
                    shape.obs_dim,
                    ActionBounds::new(low.clone(), high.clone())?,
                    &cfg.actor_critic_config(),
                    cfg.seed,
                )?))
            }
            (_, space) => Err(mismatch(cfg, space)),
        }
    }

    /// Restores a learner saved by [`Learner::save`] for the same algorithm
    /// family and env.
    pub fn load(path: &Path, cfg: &TrainConfig, shape: &EnvShape) -> Result<Learner> {
        match (cfg.algo.learner(), &shape.action) {
            (LearnerKind::Dqn, ActionSpace::Discrete { n, .. }) => Ok(Learner::Dqn(Dqn::load(
                path,
                shape.obs_dim,
                *n,
                &cfg.dqn_config(),
            )?)),
            (kind, ActionSpace::Box { low, high }) if kind.continuous() => {
                Ok(Learner::ActorCritic(ActorCritic::load(
                    path,
                    variant(kind),
                    shape.obs_dim,
                    ActionBounds::new(low.clone(), high.clone())?,
                    &cfg.actor_critic_config(),
                )?))
            }
            (_, space) => Err(mismatch(cfg, space)),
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
            Learner::Dqn(_) => ActionSpec::Discrete,
            Learner::ActorCritic(ac) => ActionSpec::Continuous {
                dim: ac.bounds().dim(),
            },
        }
    }

    /// Greedy actions of `rows` (normalised) observations: argmax Q, or the
    /// actor without noise.
    pub fn greedy(&self, obs: &[f32], rows: usize) -> Result<Actions> {
        Ok(match self {
            Learner::Dqn(d) => Actions::Discrete(d.greedy(obs, rows)?),
            Learner::ActorCritic(ac) => continuous(ac, ac.greedy(obs, rows)?),
        })
    }

    /// Exploring actions, row `i` for actor `i`.
    pub fn explore(
        &mut self,
        obs: &[f32],
        rows: usize,
        how: Exploration,
        rng: &mut dyn Rng,
    ) -> Result<Actions> {
        match (self, how) {
            (Learner::Dqn(d), Exploration::Epsilon(eps)) => {
                epsilon_greedy(d, obs, rows, eps, rng).map(Actions::Discrete)
            }
            (Learner::ActorCritic(ac), Exploration::Uniform) => {
                let a = ac.uniform(rows, rng);
                Ok(continuous(ac, a))
            }
            (Learner::ActorCritic(ac), Exploration::Noise(sigma)) => {
                let a = ac.explore(obs, rows, sigma, rng)?;
                Ok(continuous(ac, a))
            }
            (_, how) => Err(Error::Config(format!(
                "exploration {how:?} does not fit this learner"
            ))),
        }
    }

    /// Actor `actor`'s episode ended (its OU noise restarts).
    pub fn end_episode(&mut self, actor: usize) {
        if let Learner::ActorCritic(ac) = self {
            ac.end_episode(actor);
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
            Learner::ActorCritic(ac) => ac.update(batch, rng),
        }
    }

    /// Learner updates so far (critic updates for DDPG / TD3).
    pub fn updates(&self) -> u64 {
        match self {
            Learner::Dqn(d) => d.updates(),
            Learner::ActorCritic(ac) => ac.updates(),
        }
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        match self {
            Learner::Dqn(d) => d.save(path),
            Learner::ActorCritic(ac) => ac.save(path),
        }
    }

    /// The DQN, for metrics only it has (the grid world's Q error).
    pub fn dqn(&self) -> Option<&Dqn> {
        match self {
            Learner::Dqn(d) => Some(d),
            Learner::ActorCritic(_) => None,
        }
    }
}

fn variant(kind: LearnerKind) -> Variant {
    match kind {
        LearnerKind::Td3 => Variant::Td3,
        _ => Variant::Ddpg,
    }
}

fn continuous(ac: &ActorCritic, values: Vec<f32>) -> Actions {
    Actions::Continuous {
        dim: ac.bounds().dim(),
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
fn epsilon_greedy(
    dqn: &Dqn,
    obs: &[f32],
    rows: usize,
    eps: f64,
    rng: &mut dyn Rng,
) -> Result<Vec<u32>> {
    let explore: Vec<bool> = (0..rows).map(|_| rng.random::<f64>() < eps).collect();
    let mut actions = if explore.iter().any(|e| !e) {
        dqn.greedy(obs, rows)?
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
