//! Algorithm names: a learner times a sampler, named `[bt-][per-]LEARNER`
//! as the paper and the CLI name them (`dqn`, `per-dqn`, `bt-dqn`,
//! `bt-per-dqn`, `ddpg`, ..., `bt-per-td3`). A config holds the two halves
//! apart (`learner`, `sampler`); `algo = NAME` is an alias for both. A
//! `learner` names one of the learner families ([`LearnerKind`]).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::algo::learner::Family;
use crate::algo::FAMILIES;
use crate::env::ActionSpace;
use crate::replay::SamplerKind;
use crate::{Error, Result};

/// One learner with one sampler.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Algo {
    pub learner: LearnerKind,
    pub sampler: SamplerKind,
}

impl Algo {
    /// The name's prefix for the sampler.
    fn prefix(sampler: SamplerKind) -> &'static str {
        match sampler {
            SamplerKind::Uniform => "",
            SamplerKind::Per => "per-",
            SamplerKind::Bt => "bt-",
            SamplerKind::BtPer => "bt-per-",
        }
    }

    /// Every learner with every sampler, learner by learner.
    pub fn all() -> Vec<Algo> {
        FAMILIES
            .iter()
            .flat_map(|f| {
                let learner = LearnerKind::find(f.name).expect("listed");
                SamplerKind::ALL.map(|sampler| Algo { learner, sampler })
            })
            .collect()
    }
}

impl fmt::Display for Algo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}", Algo::prefix(self.sampler), self.learner.name())
    }
}

impl FromStr for Algo {
    type Err = crate::Error;

    fn from_str(name: &str) -> Result<Algo> {
        // The longest prefix first: `bt-per-` before `bt-`.
        let mut samplers = SamplerKind::ALL;
        samplers.sort_by_key(|s| std::cmp::Reverse(Algo::prefix(*s).len()));
        for sampler in samplers {
            if let Some(learner) = name.strip_prefix(Algo::prefix(sampler)) {
                if let Ok(learner) = LearnerKind::find(learner) {
                    return Ok(Algo { learner, sampler });
                }
            }
        }
        let names: Vec<String> = Algo::all().iter().map(Algo::to_string).collect();
        Err(crate::Error::Config(format!(
            "no algorithm {name:?}; there are {}",
            names.join(", ")
        )))
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_into_their_halves_and_back() {
        let all = Algo::all();
        assert_eq!(all.len(), 4 * FAMILIES.len());
        for algo in &all {
            assert_eq!(algo.to_string().parse::<Algo>().unwrap(), *algo);
        }
        let names: Vec<String> = all.iter().map(Algo::to_string).collect();
        for name in [
            "dqn",
            "per-dqn",
            "bt-dqn",
            "bt-per-dqn",
            "ddpg",
            "per-ddpg",
            "bt-ddpg",
            "bt-per-ddpg",
            "td3",
            "per-td3",
            "bt-td3",
            "bt-per-td3",
        ] {
            assert!(names.iter().any(|n| n == name), "{name} in {names:?}");
        }
        let bt_per_td3: Algo = "bt-per-td3".parse().unwrap();
        assert_eq!(
            (bt_per_td3.learner.name(), bt_per_td3.sampler),
            ("td3", SamplerKind::BtPer)
        );
        for bad in ["", "bt-", "per-bt-dqn", "dqn-bt", "a2c"] {
            let err = bad.parse::<Algo>().unwrap_err().to_string();
            assert!(err.contains("bt-per-td3"), "{bad}: {err}");
        }
    }
}
