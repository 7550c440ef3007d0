use serde::{Deserialize, Deserializer, Serialize};

use crate::tensor::Tensor;
use crate::value::Value;

/// Gymnasium's info dict; numpy arrays in it are tensor objects.
pub type Info = serde_json::Map<String, serde_json::Value>;

/// `POST /v1/instances/{id}/reset`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Reset {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<Seed>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub options: Option<serde_json::Value>,
}

impl Reset {
    pub fn seeded(seed: u64) -> Self {
        Reset {
            seed: Some(Seed::One(seed)),
            options: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Seed {
    /// Copy `i` of a vector instance gets `seed + i`.
    One(u64),
    /// One seed (or none) per copy.
    PerCopy(Vec<Option<u64>>),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResetResult {
    pub observation: Value,
    #[serde(default)]
    pub info: Info,
}

/// `POST /v1/instances/{id}/step`; borrows the action so stepping copies nothing.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Step<'a> {
    pub action: &'a Value,
}

/// The step result of a single env: exactly gymnasium's `step`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepResult {
    pub observation: Value,
    #[serde(with = "crate::float::lenient")]
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    #[serde(default)]
    pub info: Info,
}

impl StepResult {
    /// The episode is over: reset before stepping again.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// The step result of a vector instance. Where `autoreset[i]` is true, copy
/// `i` ignored its action and started a new episode: that step is no transition.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct VectorStepResult {
    pub observation: Value,
    #[serde(deserialize_with = "reward_tensor")]
    pub reward: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    pub autoreset: Vec<bool>,
    #[serde(default)]
    pub info: Info,
}

fn reward_tensor<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    Tensor::deserialize(d).map(|t| t.to_f64())
}
