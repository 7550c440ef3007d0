//! The server-wide budget (PROTOCOL.md, Budget): what the observations of all
//! open instances may hold together, and how large one step's answer may be.
//! Per-field limits alone let one create inside all of them ask for
//! gigabytes (256 copies of 1024 x 1024 frames stacked 16 deep).

use std::sync::atomic::{AtomicU64, Ordering};

use serde_json::{json, Value as Json};

use super::problem::ApiProblem;
use protocol::ProblemCode;
use protocol::Space;

/// The Python server's defaults: 256 MiB of observations, 64 MiB answers.
pub(crate) const DEFAULT_MAX_OBSERVATION_BYTES: u64 = 256 << 20;
pub(crate) const DEFAULT_MAX_RESPONSE_BYTES: u64 = 64 << 20;
/// What a step answer adds to its observations: base64 (4/3), and the
/// rewards, flags and infos of up to 256 copies.
const FRAMING_BYTES: u64 = 256 * 1024;

pub(crate) struct Budget {
    max_observation_bytes: u64,
    max_response_bytes: u64,
    max_instances: usize,
    observation_bytes: AtomicU64,
}

impl Budget {
    pub fn new(max_observation_bytes: u64, max_response_bytes: u64, max_instances: usize) -> Self {
        Budget {
            max_observation_bytes,
            max_response_bytes,
            max_instances,
            observation_bytes: AtomicU64::new(0),
        }
    }

    /// Takes an instance's observation bytes, or refuses as [`Budget::check`]
    /// does. The caller serialises reservations.
    pub fn reserve(&self, bytes: u64, instances: usize) -> Result<(), ApiProblem> {
        self.check(bytes, instances)?;
        self.observation_bytes.fetch_add(bytes, Ordering::SeqCst);
        Ok(())
    }

    /// Whether `bytes` more fit: `over_budget` (413) when they never could,
    /// `budget_full` (429) when they would once other instances are deleted.
    pub fn check(&self, bytes: u64, instances: usize) -> Result<(), ApiProblem> {
        let used = self.observation_bytes.load(Ordering::SeqCst);
        let cap = self.max_observation_bytes;
        let answer = answer_bytes(bytes);
        let refusal = if bytes > cap {
            Some((
                ProblemCode::OverBudget,
                format!("this create needs {bytes} observation bytes, more than the server's cap of {cap}"),
            ))
        } else if answer > self.max_response_bytes {
            Some((
                ProblemCode::OverBudget,
                format!(
                    "a step would answer about {answer} bytes of observations, more than the \
                     server's response cap of {}",
                    self.max_response_bytes
                ),
            ))
        } else if used + bytes > cap {
            Some((
                ProblemCode::BudgetFull,
                format!(
                    "this create needs {bytes} observation bytes; open instances hold {used} \
                     of the cap of {cap}"
                ),
            ))
        } else {
            None
        };
        match refusal {
            Some((code, detail)) => {
                Err(ApiProblem::new(code, detail)
                    .with("budget", self.shown(instances, Some(bytes))))
            }
            None => Ok(()),
        }
    }

    pub fn release(&self, bytes: u64) {
        self.observation_bytes.fetch_sub(bytes, Ordering::SeqCst);
    }

    /// `ServerInfo.budget` (no worker processes: this server starts none).
    pub fn to_json(&self, instances: usize) -> Json {
        self.shown(instances, None)
    }

    fn shown(&self, instances: usize, requested: Option<u64>) -> Json {
        let mut budget = json!({
            "observation_bytes": {
                "cap": self.max_observation_bytes,
                "used": self.observation_bytes.load(Ordering::SeqCst),
            },
            "instances": {"cap": self.max_instances, "used": instances},
            "response_bytes": {"cap": self.max_response_bytes},
        });
        if let Some(bytes) = requested {
            budget["observation_bytes"]["requested"] = json!(bytes);
            budget["instances"]["requested"] = json!(1);
            budget["response_bytes"]["requested"] = json!(answer_bytes(bytes));
        }
        budget
    }
}

fn answer_bytes(observation_bytes: u64) -> u64 {
    observation_bytes.div_ceil(3) * 4 + FRAMING_BYTES
}

/// Bytes one value of `space` holds as arrays (a discrete value as an int64).
pub(crate) fn space_bytes(space: &Space) -> u64 {
    let numel = |shape: &[usize]| shape.iter().product::<usize>() as u64;
    match space {
        Space::Discrete { .. } => 8,
        Space::Box { shape, dtype, .. } => numel(shape) * dtype.size() as u64,
        Space::MultiDiscrete { nvec, dtype, .. } => numel(nvec.shape()) * dtype.size() as u64,
        Space::MultiBinary { shape } => numel(shape),
        Space::Dict { spaces } => spaces.values().map(space_bytes).sum(),
        Space::Tuple { spaces } => spaces.iter().map(space_bytes).sum(),
    }
}
