use serde::{Deserialize, Serialize};

use crate::space::Space;

/// `POST /v1/instances`. Only `env_id` is required; build with
/// `CreateInstance::new(id).seed(1).num_envs(8)` or struct update syntax.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CreateInstance {
    pub env_id: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    #[serde(default, skip_serializing_if = "serde_json::Map::is_empty")]
    pub kwargs: serde_json::Map<String, serde_json::Value>,
    /// `None`: a single env with unbatched values; `Some(n)`: a vector instance.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num_envs: Option<usize>,
    #[serde(default)]
    pub vectorization: Vectorization,
    #[serde(default)]
    pub observation: ObservationConfig,
    #[serde(default)]
    pub tensor_encoding: TensorEncoding,
}

impl CreateInstance {
    pub fn new(env_id: impl Into<String>) -> Self {
        CreateInstance {
            env_id: env_id.into(),
            ..Default::default()
        }
    }

    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = Some(seed);
        self
    }

    pub fn kwarg(mut self, name: impl Into<String>, value: impl Into<serde_json::Value>) -> Self {
        self.kwargs.insert(name.into(), value.into());
        self
    }

    pub fn num_envs(mut self, n: usize) -> Self {
        self.num_envs = Some(n);
        self
    }

    pub fn vectorization(mut self, v: Vectorization) -> Self {
        self.vectorization = v;
        self
    }

    pub fn observation(mut self, o: ObservationConfig) -> Self {
        self.observation = o;
        self
    }

    pub fn tensor_encoding(mut self, e: TensorEncoding) -> Self {
        self.tensor_encoding = e;
        self
    }
}

/// How a vector instance steps its copies; `None` is what a single env reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Vectorization {
    #[default]
    Auto,
    Sync,
    Async,
    None,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TensorEncoding {
    /// `data` up to 32 elements, `b64` above.
    #[default]
    Auto,
    Json,
    Base64,
}

/// `CreateInstance.observation`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ObservationConfig {
    pub mode: ObservationMode,
    pub width: u32,
    pub height: u32,
    pub grayscale: bool,
    pub frame_stack: u32,
    /// Concatenate a dict observation's numeric entries into one float box.
    pub flatten: bool,
}

impl Default for ObservationConfig {
    fn default() -> Self {
        ObservationConfig {
            mode: ObservationMode::State,
            width: 84,
            height: 84,
            grayscale: false,
            frame_stack: 1,
            flatten: false,
        }
    }
}

impl ObservationConfig {
    /// RGB frames of `width` x `height` instead of the env's own observation.
    pub fn pixels(width: u32, height: u32) -> Self {
        ObservationConfig {
            mode: ObservationMode::Pixels,
            width,
            height,
            ..Default::default()
        }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObservationMode {
    #[default]
    State,
    Pixels,
    Both,
}

/// An instance as the server reports it. The spaces are those of one copy:
/// use `space.batch(n)` for the values of a vector instance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Instance {
    pub instance_id: String,
    pub env_id: String,
    /// The full resolved set, defaults filled in.
    pub kwargs: serde_json::Map<String, serde_json::Value>,
    pub num_envs: Option<usize>,
    pub vectorization: Vectorization,
    pub observation_space: Space,
    pub action_space: Space,
    pub max_episode_steps: Option<u64>,
    #[serde(with = "crate::float::range")]
    pub reward_range: (f64, f64),
    pub status: InstanceStatus,
    pub episode_steps: u64,
    pub created_at: f64,
    pub last_used_at: f64,
    pub idle_timeout_s: f64,
    pub autoreset_mode: String,
    /// As in [`EnvSpec`](crate::EnvSpec).
    #[serde(default)]
    pub render_fps: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InstanceStatus {
    NeedsReset,
    Running,
    Broken,
}
