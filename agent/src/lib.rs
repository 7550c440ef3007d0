//! The learner's library: replay buffers now, the BT DQN / BT DDPG learners
//! in later issues.

pub mod adam;
pub mod checkpoint;
pub mod config;
pub mod dqn;
pub mod env;
pub mod error;
pub mod eval;
mod inplace;
pub mod metrics;
pub mod net;
pub mod obs_norm;
pub mod plot;
pub mod presets;
pub mod progress;
pub mod q_error;
pub mod replay;
pub mod run_dir;
pub mod train;

pub use error::{Error, Result};
