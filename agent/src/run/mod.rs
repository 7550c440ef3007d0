//! A training run and what it leaves: the loop (`train`), its config
//! (`config`, `presets`), the run directory with its checkpoints
//! (`run_dir`), what it records (`metrics`, `plot`, `tensorboard`,
//! `timing`, `progress`, `q_error`), the observation normaliser and image
//! shift it applies (`obs_norm`, `augment`), and greedy evaluation
//! (`eval`).

pub mod augment;
pub mod config;
pub mod eval;
pub mod metrics;
pub mod obs_norm;
pub mod plot;
pub mod presets;
pub mod progress;
pub mod q_error;
pub mod run_dir;
pub mod tensorboard;
pub mod timing;
pub mod train;
