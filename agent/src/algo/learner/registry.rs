//! What a learner family is, and the config's name for one. A family is
//! its own module (its update, checkpoint and settings, the config's
//! `[TABLE]`) plus one line in the [`FAMILIES`] list (`algo/mod.rs`); the
//! algorithm names (`run::config::algo`), the checkpoint's file name and
//! the CLI's help read that list.

use std::fmt;
use std::path::Path;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::{Learner, Setup};
pub use crate::algo::FAMILIES;
use crate::env::ActionSpace;
use crate::{Error, Result};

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

/// A config's `learner`: one of [`FAMILIES`], by name.
#[derive(Clone, Copy)]
pub struct LearnerKind(&'static Family);

impl LearnerKind {
    pub fn find(name: &str) -> Result<LearnerKind> {
        FAMILIES
            .iter()
            .find(|f| f.name == name)
            .map(|f| LearnerKind(f))
            .ok_or_else(|| {
                let names: Vec<_> = FAMILIES.iter().map(|f| f.name).collect();
                Error::Config(format!(
                    "no learner {name:?}; there are {}",
                    names.join(", ")
                ))
            })
    }

    pub fn name(self) -> &'static str {
        self.0.name
    }

    pub fn family(self) -> &'static Family {
        self.0
    }

    /// The checkpoint file a learner of this family writes.
    pub fn file_name(self) -> String {
        format!("{}.safetensors", self.0.name)
    }

    /// Whether this family can act in `space`.
    pub fn fits(self, space: &ActionSpace) -> bool {
        self.0.continuous == matches!(space, ActionSpace::Box { .. })
    }
}

impl PartialEq for LearnerKind {
    fn eq(&self, other: &Self) -> bool {
        self.name() == other.name()
    }
}

impl Eq for LearnerKind {}

impl fmt::Debug for LearnerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl Serialize for LearnerKind {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for LearnerKind {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        LearnerKind::find(&name).map_err(serde::de::Error::custom)
    }
}
