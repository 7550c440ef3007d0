use indexmap::IndexMap;
use serde::{Deserialize, Serialize};

/// `GET /v1/health`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Health {
    pub status: String,
}

/// The protocol version this crate speaks, and the Rust server reports
/// (PROTOCOL.md; what each version added: protocol/CHANGELOG.md).
pub const PROTOCOL_VERSION: &str = "1.1";

/// Whether two protocol versions share their major number, the part before
/// the first `.` (`"1"` and `"1.2"` do; `"1"` and `"2"` do not). A minor
/// version only adds to the protocol, so a client accepts any server of its
/// major version, older or newer.
pub fn same_major(a: &str, b: &str) -> bool {
    let major = |v: &str| v.split('.').next().unwrap_or_default().trim().to_owned();
    major(a) == major(b)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_client_of_1_1_accepts_every_1_x_and_refuses_other_majors() {
        assert_eq!(PROTOCOL_VERSION, "1.1");
        for theirs in ["1", "1.0", "1.1", "1.7"] {
            assert!(same_major(theirs, PROTOCOL_VERSION), "{theirs} refused");
        }
        for theirs in ["2", "2.0", ""] {
            assert!(!same_major(theirs, PROTOCOL_VERSION), "{theirs:?} accepted");
        }
    }

    #[test]
    fn only_the_major_version_has_to_match() {
        assert!(same_major("1", PROTOCOL_VERSION));
        assert!(same_major("1.3", "1"));
        assert!(same_major("1.0", "1.7"));
        assert!(!same_major("2", "1"));
        assert!(!same_major("2.0", "1.9"));
        assert!(!same_major("11", "1"));
        assert!(!same_major("", "1"));
    }
}
