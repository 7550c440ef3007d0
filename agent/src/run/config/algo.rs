//! Algorithm names: a learner times a sampler, named `[bt-][per-]LEARNER`
//! as the paper and the CLI name them (`dqn`, `per-dqn`, `bt-dqn`,
//! `bt-per-dqn`, `ddpg`, ..., `bt-per-td3`). A config holds the two halves
//! apart (`learner`, `sampler`); `algo = NAME` is an alias for both.

use std::fmt;
use std::str::FromStr;

use crate::algo::learner::{LearnerKind, FAMILIES};
use crate::replay::SamplerKind;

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

    fn from_str(name: &str) -> crate::Result<Algo> {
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
