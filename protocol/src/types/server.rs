use indexmap::IndexMap;
use serde::{Deserialize, Serialize};

/// `GET /v1/health`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Health {
    pub status: String,
}

/// `GET /v1/info`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ServerInfo {
    pub protocol_version: String,
    pub server_version: String,
    /// Package versions; `None` when the package is not installed.
    pub versions: IndexMap<String, Option<String>>,
    pub limits: Limits,
    pub auth_required: bool,
    pub autoreset_mode: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    pub max_instances: usize,
    pub max_num_envs: usize,
    pub max_body_bytes: u64,
    pub idle_timeout_s: f64,
}
