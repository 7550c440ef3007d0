//! What an env looks like to the learners: its observation widths and its
//! action space, and actions encoded for the server.

use anyhow::{bail, ensure, Result};
use protocol::{Tensor, Value};

use crate::nets::conv::ImageShape;
use crate::replay::{ActionSpec, Actions, ObsLayout};

/// What the learner needs to know of an env: flat observation width, the
/// image beside it (if the observation has one) and its action space.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvShape {
    /// f32 values per observation (all of it, or the proprioceptive part
    /// beside the image).
    pub obs_dim: usize,
    pub image: Option<ImageShape>,
    pub action: ActionSpace,
}

impl EnvShape {
    /// What the replay buffer stores per observation.
    pub fn layout(&self) -> ObsLayout {
        ObsLayout {
            vector: self.obs_dim,
            pixels: self.image.map_or(0, |i| i.len()),
        }
    }
}

/// The env's action space, as the learners see it.
#[derive(Debug, Clone, PartialEq)]
pub enum ActionSpace {
    /// Indices `0..n`; the server's are `start..start + n`.
    Discrete { n: usize, start: i64 },
    /// A finite box, one `low`/`high` per action dimension.
    Box { low: Vec<f32>, high: Vec<f32> },
}

impl ActionSpace {
    pub(super) fn from_protocol(space: &protocol::Space) -> Result<ActionSpace> {
        match space {
            protocol::Space::Discrete { n, start } => Ok(ActionSpace::Discrete {
                n: *n as usize,
                start: *start,
            }),
            protocol::Space::Box { .. } => {
                let (low, high) = space.bounds_f32().expect("a box has bounds");
                ensure!(
                    low.iter().chain(&high).all(|x| x.is_finite()),
                    "the action box {low:?}..{high:?} is unbounded; the actor's tanh needs finite bounds"
                );
                Ok(ActionSpace::Box { low, high })
            }
            other => bail!("action space {other:?} is neither Discrete nor Box"),
        }
    }

    /// What the replay buffer stores per action.
    pub fn spec(&self) -> ActionSpec {
        match self {
            ActionSpace::Discrete { .. } => ActionSpec::Discrete,
            ActionSpace::Box { low, .. } => ActionSpec::Continuous { dim: low.len() },
        }
    }

    /// `rows` actions (a vector step) as the server's JSON value.
    pub(super) fn batch_value(
        &self,
        actions: &Actions,
        range: std::ops::Range<usize>,
    ) -> Result<Value> {
        let n = range.len();
        Ok(match (self, actions) {
            (ActionSpace::Discrete { start, .. }, Actions::Discrete(a)) => {
                let batch: Vec<i64> = a[range].iter().map(|&x| x as i64 + start).collect();
                Value::Tensor(Tensor::from_slice(&[n], &batch)?)
            }
            (ActionSpace::Box { .. }, Actions::Continuous { dim, values }) => Value::Tensor(
                Tensor::from_slice(&[n, *dim], &values[range.start * dim..range.end * dim])?,
            ),
            _ => bail!("actions do not fit the action space {self}"),
        })
    }
}

impl ActionSpace {
    /// The action of copy `copy` alone, for a single (unbatched) instance.
    pub(super) fn single_value(&self, actions: &Actions, copy: usize) -> Result<Value> {
        Ok(match (self, actions) {
            (ActionSpace::Discrete { start, .. }, Actions::Discrete(a)) => {
                Value::Int(a[copy] as i64 + start)
            }
            (ActionSpace::Box { .. }, Actions::Continuous { dim, values }) => Value::Tensor(
                Tensor::from_slice(&[*dim], &values[copy * dim..(copy + 1) * dim])?,
            ),
            _ => bail!("actions do not fit the action space {self}"),
        })
    }
}

impl std::fmt::Display for ActionSpace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ActionSpace::Discrete { n, .. } => write!(f, "Discrete({n})"),
            ActionSpace::Box { low, high } => {
                write!(f, "Box({},) in [{low:?}, {high:?}]", low.len())
            }
        }
    }
}
