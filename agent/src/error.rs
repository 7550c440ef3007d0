//! The crate's library error: one enum so that the CLI can `?` through every
//! layer (tensors, files, replay) and still match on the cause.

use crate::replay::ReplayError;

/// Errors of the learner library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("tensor error: {0}")]
    Candle(#[from] candle_core::Error),
    #[error("i/o error: {0}")]
    Io(#[from] std::io::Error),
    #[error("json error: {0}")]
    Json(#[from] serde_json::Error),
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// Inputs whose sizes disagree with the network or with each other.
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// A config the learner cannot run with.
    #[error("invalid learner config: {0}")]
    Config(String),
    /// A checkpoint that is missing a tensor or does not fit the network.
    #[error("bad checkpoint {path}: {msg}")]
    Checkpoint { path: String, msg: String },
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
