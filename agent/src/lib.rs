//! The learner's library: replay buffers, the DQN family (DQN, PER DQN,
//! BT DQN) and the actor-critics (DDPG, PER DDPG, BT DDPG, TD3, BT TD3),
//! the training loop and its run directory.

pub mod actor_critic;
pub mod adam;
pub mod augment;
pub mod checkpoint;
pub mod config;
pub mod dqn;
pub mod env;
pub mod error;
pub mod eval;
mod inplace;
pub mod learner;
pub mod metrics;
pub mod net;
pub mod noise;
pub mod obs_norm;
pub mod plot;
pub mod presets;
pub mod progress;
pub mod q_error;
pub mod replay;
pub mod run_dir;
pub mod target_net;
pub mod td;
pub mod train;

pub use error::{Error, Result};
