//! What a learner family is. A family is its own module (its update,
//! checkpoint and settings, the config's `[TABLE]`) plus one line in the
//! `FAMILIES` list (`algo/mod.rs`); the config's `learner` names one
//! (`run::config::LearnerKind`), and the algorithm names, the checkpoint's
//! file name and the CLI's help read that list.

use std::path::Path;

use super::{Learner, Setup};
use crate::Result;

/// A learner family: how to build one for an env, and how to load one.
pub struct Family {
    /// The config's `learner` value and the checkpoint's file stem.
    pub name: &'static str,
    /// One line for `--help`.
    pub about: &'static str,
    /// Box actions (true) or Discrete ones (false).
    pub continuous: bool,
    /// A fresh learner.
    pub build: fn(&Setup) -> Result<Box<dyn Learner>>,
    /// A learner restored from its checkpoint file.
    pub load: fn(&Setup, &Path) -> Result<Box<dyn Learner>>,
    /// The config's table of the family's settings (`[dqn]`; DDPG and TD3
    /// share `[actor_critic]`).
    pub table: &'static str,
}
