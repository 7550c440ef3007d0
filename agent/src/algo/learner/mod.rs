//! The seam between the training loop and the learners: a [`Learner`] acts
//! (greedy or exploring), updates on a batch, and saves itself; the loop
//! never knows which family it drives. The families are listed once, in
//! `algo::FAMILIES` ([`registry`] says what a family is); the
//! sampler half of an algorithm is the replay buffer's business
//! (`replay::build`).
//!
//! Why a trait object: the loop holds one learner for a whole run and makes
//! a few calls to it per env step, one indirect call each beside an update
//! of about a millisecond (docs/BENCHMARKS.md, the learner step), while a
//! new family is one file and one list entry instead of an arm in every
//! method of an enum. Each family is still generic over its nets
//! (`Dqn<Mlp>`, `Dqn<ConvNet>`), so the update itself is monomorphic.

mod bounds;
pub mod registry;

use std::path::Path;

use rand::Rng;
use serde::de::DeserializeOwned;

pub use bounds::ActionBounds;

use crate::algo::td::{TdConfig, UpdateStats};
use crate::env::{ActionSpace, EnvShape};
use crate::nets::checkpoint::Named;
use crate::replay::{ActionSpec, Actions, Batch};
use crate::{Error, Result};

pub use registry::Family;

/// One trainable agent: its nets, optimizers and counters.
pub trait Learner: Send {
    /// What the replay buffer stores per action.
    fn action_spec(&self) -> ActionSpec;

    /// How the actors pick their actions at `at`.
    fn exploration(&self, at: RunPoint) -> Exploration;

    /// Greedy actions: argmax Q, or the actor without noise.
    fn greedy(&self, obs: Rows) -> Result<Actions>;

    /// Exploring actions, row `i` for actor `i`.
    fn explore(&mut self, obs: Rows, how: Exploration, rng: &mut dyn Rng) -> Result<Actions>;

    /// Actor `actor`'s episode ended (an OU process restarts).
    fn end_episode(&mut self, _actor: usize) {}

    /// One update on the batch (IS weights applied); `td_errors` feed
    /// `Replay::update_priorities`. `rng` draws any noise the update needs.
    fn update(&mut self, batch: &Batch, rng: &mut dyn Rng) -> Result<UpdateStats>;

    /// Learner updates so far (critic updates for the actor-critics).
    fn updates(&self) -> u64;

    /// Writes nets, optimizer state and counters to one file, atomically.
    fn save(&self, path: &Path) -> Result<()>;

    /// Every tensor [`Learner::save`] writes, by checkpoint name.
    fn named(&self) -> Named;

    /// Online `Q(s, .)` of `rows` vector observations, row-major, for a
    /// learner that has one (the grid world's Q-error metric).
    fn q_values(&self, _obs: &[f32], _rows: usize) -> Option<Result<Vec<f32>>> {
        None
    }
}

/// A family's learner: `fresh`, or where `from` names a checkpoint, `fresh`
/// with what it holds read in by `restore` (the learner's own).
pub fn restored<L: Learner + 'static>(
    fresh: L,
    from: Option<&Path>,
    restore: fn(L, &Path) -> Result<L>,
) -> Result<Box<dyn Learner>> {
    Ok(Box::new(match from {
        Some(path) => restore(fresh, path)?,
        None => fresh,
    }))
}

/// Makes `actor`'s acting nets `learner`'s: every online net with its
/// BatchNorm statistics, not the targets nor Adam's moments, which acting
/// never reads. Both learners come from the same setup.
pub fn follow_for_acting(actor: &dyn Learner, learner: &dyn Learner) -> Result<()> {
    actor.named().copy_from(&learner.named(), |name| {
        !name.contains("target.") && !name.contains("adam.")
    })
}

/// Observations as a learner takes them: `rows` row-major f32 vectors
/// (normalised) and their uint8 images (`pixels`, empty without).
#[derive(Debug, Clone, Copy)]
pub struct Rows<'a> {
    pub vector: &'a [f32],
    pub pixels: &'a [u8],
    pub rows: usize,
}

/// Where the run is when the actors act.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunPoint {
    /// Fraction of the run done, in [0, 1].
    pub progress: f64,
    /// Env steps have reached `learning_starts`.
    pub learning: bool,
}

/// How the actors pick their actions this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Exploration {
    /// Epsilon-greedy with this epsilon (DQN).
    Epsilon(f64),
    /// Uniform over the action box (the actor-critics before learning starts).
    Uniform,
    /// The actor's action plus noise of this sigma (DDPG / TD3).
    Noise(f64),
    /// A sample of the stochastic policy (SAC).
    Policy,
}

/// What a family's `build` and `load` get: the env's shape, the TD
/// settings and the family's own table of the config.
pub struct Setup<'a> {
    /// The family's registry name.
    pub learner: &'static str,
    pub shape: &'a EnvShape,
    pub td: &'a TdConfig,
    /// The config's `[TABLE]` of the family ([`Family::table`]), every
    /// default filled in; the family reads it as its own type.
    pub table: toml::Table,
    /// Initialisation seed.
    pub seed: u64,
}

impl Setup<'_> {
    /// The family's table as its settings type.
    pub fn settings<T: DeserializeOwned>(&self) -> Result<T> {
        toml::Value::Table(self.table.clone())
            .try_into()
            .map_err(|e| Error::Config(format!("[{}]: {e}", self.learner)))
    }

    /// The env's action box; an error for a discrete env.
    pub fn bounds(&self) -> Result<ActionBounds> {
        match &self.shape.action {
            ActionSpace::Box { low, high } => ActionBounds::new(low.clone(), high.clone()),
            other => Err(Error::Config(format!("{other} is not a Box space"))),
        }
    }

    /// The number of discrete actions; an error for a Box env.
    pub fn n_actions(&self) -> Result<usize> {
        match &self.shape.action {
            ActionSpace::Discrete { n, .. } => Ok(*n),
            other => Err(Error::Config(format!("{other} is not a Discrete space"))),
        }
    }
}

/// Continuous actions of `bounds.dim()` values per row.
pub fn continuous(bounds: &ActionBounds, values: Vec<f32>) -> Actions {
    Actions::Continuous {
        dim: bounds.dim(),
        values,
    }
}

/// An exploration this learner does not know: the loop asked the wrong one.
pub fn unfit(how: Exploration) -> Error {
    Error::Config(format!("exploration {how:?} does not fit this learner"))
}
