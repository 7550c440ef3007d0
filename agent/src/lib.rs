//! The learner's library, by layer: `algo/` the algorithms (a learner
//! family, listed in [`algo::FAMILIES`]: DQN, DDPG, TD3, SAC) and what
//! they share; `replay/` the samplers (uniform, PER, backtrack, backtrack
//! x PER); `nets/` the nets, their targets, Adam and checkpoints; `env/`
//! the env-servers' client; `run/` the training loop, its config and run
//! directory, metrics and evaluation.

pub mod algo;
pub mod env;
pub mod error;
pub mod nets;
pub mod replay;
pub mod run;

pub use error::{Error, Result};
