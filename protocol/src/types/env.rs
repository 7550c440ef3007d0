use indexmap::IndexMap;
use serde::{Deserialize, Serialize};

use crate::space::Space;

/// One entry of `GET /v1/envs`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvSummary {
    pub id: String,
    pub source: Source,
    pub description: String,
    /// The only keyword arguments `CreateInstance::kwargs` may carry.
    pub kwargs: IndexMap<String, KwargSpec>,
    pub supports_pixels: bool,
    pub has_q_star: bool,
}

/// Where an env comes from; open, since a third-party server names its own
/// (`Other` keeps any name besides the Python server's three).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    Gymnasium,
    DmControl,
    Project,
    #[serde(untagged)]
    Other(String),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KwargSpec {
    #[serde(rename = "type")]
    pub kind: KwargType,
    pub default: serde_json::Value,
    pub description: String,
    /// Inclusive bounds, when the kwarg has them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub minimum: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub maximum: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub choices: Option<Vec<serde_json::Value>>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KwargType {
    Int,
    Float,
    Bool,
    Str,
    IntList,
    FloatList,
    /// A list of `[row, col]` pairs.
    Cells,
}

/// `GET /v1/envs/{env_id}`: the summary plus what needs the env built once.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvSpec {
    #[serde(flatten)]
    pub summary: EnvSummary,
    pub observation_space: Space,
    pub action_space: Space,
    /// `None` when there is no time limit.
    pub max_episode_steps: Option<u64>,
    #[serde(with = "crate::float::range")]
    pub reward_range: (f64, f64),
    /// gymnasium's `metadata["render_fps"]`; `None` when the env cannot render
    /// or declares none (or the server does not say).
    #[serde(default)]
    pub render_fps: Option<f64>,
}
