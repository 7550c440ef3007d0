//! The learner's library: an algorithm is a learner family (`learner/`,
//! listed in [`FAMILIES`]: DQN, DDPG, TD3, SAC) times a sampler
//! (`replay/`: uniform, PER, backtrack, backtrack x PER); around them the
//! nets (`net/`, `policy/`), the env client (`env/`), the training loop and
//! its run directory.

pub mod actor_critic;
pub mod adam;
pub mod array_file;
pub mod augment;
pub mod checkpoint;
pub mod config;
pub mod dqn;
pub mod env;
pub mod error;
pub mod eval;
mod host;
mod inplace;
pub mod learner;
pub mod metrics;
pub mod net;
pub mod noise;
pub mod obs_norm;
pub mod plot;
pub mod policy;
pub mod presets;
pub mod progress;
pub mod q_error;
pub mod replay;
pub mod run_dir;
pub mod sac;
pub mod schedule;
pub mod target_net;
pub mod td;
pub mod tensorboard;
pub mod timing;
pub mod train;

pub use error::{Error, Result};

/// Every learner family, in the order `--help` lists them: a family is its
/// module above and one line here (`learner/registry.rs` says what a
/// family gives).
pub const FAMILIES: &[&learner::Family] = &[
    &dqn::DQN,
    &actor_critic::DDPG,
    &actor_critic::TD3,
    &sac::SAC,
];
