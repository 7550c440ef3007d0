//! One error type for the whole crate, so callers can match on what went wrong
//! (a problem the server reported vs. a connection that failed).

use std::fmt;

use serde::{Deserialize, Serialize};

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The server answered with an `application/problem+json` body.
    #[error("{status} {code}: {detail}")]
    Problem {
        status: u16,
        code: ProblemCode,
        detail: String,
        /// The whole problem object, for the per-code members (`field`, `reason`, ...);
        /// boxed to keep `Result`s small on the hot path.
        body: Box<serde_json::Value>,
    },
    /// The server answered with an error status but no problem body.
    #[error("HTTP {status}: {body}")]
    Http { status: u16, body: String },
    /// No answer: connection refused or reset (after the retries), or the body was cut off.
    #[error("transport error: {0}")]
    Transport(#[source] reqwest::Error),
    /// The request ran past the client's timeout.
    #[error("request timed out: {0}")]
    Timeout(#[source] reqwest::Error),
    /// A body that is not JSON of the expected shape.
    #[error("invalid JSON body: {0}")]
    Json(#[from] serde_json::Error),
    /// Well-formed JSON that breaks the protocol's rules (tensor length, space mismatch, ...).
    #[error("decode error: {0}")]
    Decode(String),
    /// A server URL that does not parse.
    #[error("invalid server URL {0}")]
    Url(String),
    /// A local server could not be started or did not become ready.
    #[error("local env-server: {0}")]
    Launch(String),
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

impl Error {
    /// The problem code, when the server reported one.
    pub fn code(&self) -> Option<&ProblemCode> {
        match self {
            Error::Problem { code, .. } => Some(code),
            _ => None,
        }
    }

    /// A string member of the problem body, such as `field` or `reason`.
    pub fn problem_str(&self, member: &str) -> Option<&str> {
        match self {
            Error::Problem { body, .. } => body.get(member)?.as_str(),
            _ => None,
        }
    }

    pub(crate) fn decode(message: impl fmt::Display) -> Self {
        Error::Decode(message.to_string())
    }

    /// Reads an error response: a problem body, or the raw text when it is not one.
    pub(crate) fn from_response(status: u16, body: &[u8]) -> Self {
        if let Ok(value) = serde_json::from_slice::<serde_json::Value>(body) {
            if let Ok(problem) = Problem::deserialize(&value) {
                return Error::Problem {
                    status,
                    code: problem.code,
                    detail: problem.detail,
                    body: Box::new(value),
                };
            }
        }
        Error::Http {
            status,
            body: String::from_utf8_lossy(body).into_owned(),
        }
    }
}

/// An RFC 9457 problem body as the server writes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Problem {
    #[serde(rename = "type")]
    pub type_uri: String,
    pub title: String,
    pub status: u16,
    pub code: ProblemCode,
    pub detail: String,
    /// The per-code members (`field`, `env_id`, `limit`, ...).
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// The stable problem codes of PROTOCOL.md; `Unknown` keeps codes newer than this crate.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(from = "String", into = "String")]
pub enum ProblemCode {
    InvalidRequest,
    Unauthorized,
    NotFound,
    UnknownEnv,
    UnknownInstance,
    MethodNotAllowed,
    EpisodeEnded,
    NotReset,
    InstanceBroken,
    BodyTooLarge,
    UnsupportedMediaType,
    HostNotAllowed,
    InvalidKwargs,
    InvalidOptions,
    InvalidAction,
    PixelsUnsupported,
    NoQStar,
    TooManyInstances,
    EnvError,
    WorkerDied,
    InternalError,
    Unknown(String),
}

const CODES: [(ProblemCode, &str); 21] = [
    (ProblemCode::InvalidRequest, "invalid_request"),
    (ProblemCode::Unauthorized, "unauthorized"),
    (ProblemCode::NotFound, "not_found"),
    (ProblemCode::UnknownEnv, "unknown_env"),
    (ProblemCode::UnknownInstance, "unknown_instance"),
    (ProblemCode::MethodNotAllowed, "method_not_allowed"),
    (ProblemCode::EpisodeEnded, "episode_ended"),
    (ProblemCode::NotReset, "not_reset"),
    (ProblemCode::InstanceBroken, "instance_broken"),
    (ProblemCode::BodyTooLarge, "body_too_large"),
    (ProblemCode::UnsupportedMediaType, "unsupported_media_type"),
    (ProblemCode::HostNotAllowed, "host_not_allowed"),
    (ProblemCode::InvalidKwargs, "invalid_kwargs"),
    (ProblemCode::InvalidOptions, "invalid_options"),
    (ProblemCode::InvalidAction, "invalid_action"),
    (ProblemCode::PixelsUnsupported, "pixels_unsupported"),
    (ProblemCode::NoQStar, "no_q_star"),
    (ProblemCode::TooManyInstances, "too_many_instances"),
    (ProblemCode::EnvError, "env_error"),
    (ProblemCode::WorkerDied, "worker_died"),
    (ProblemCode::InternalError, "internal_error"),
];

impl ProblemCode {
    pub fn as_str(&self) -> &str {
        match self {
            ProblemCode::Unknown(code) => code,
            known => CODES
                .iter()
                .find(|(c, _)| c == known)
                .map(|(_, s)| *s)
                .unwrap_or_default(),
        }
    }
}

impl From<String> for ProblemCode {
    fn from(code: String) -> Self {
        CODES
            .iter()
            .find(|(_, s)| *s == code)
            .map(|(c, _)| c.clone())
            .unwrap_or(ProblemCode::Unknown(code))
    }
}

impl From<ProblemCode> for String {
    fn from(code: ProblemCode) -> Self {
        code.as_str().to_owned()
    }
}

impl fmt::Display for ProblemCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn invalid_action_problem() {
        let body = json!({"type": "urn:env-server:problem:invalid_action", "title": "Invalid action",
            "status": 422, "code": "invalid_action",
            "detail": "action[1] = 3.5 is above the box's high 1.0",
            "field": "action[1]", "value": 3.5, "reason": "out_of_bounds",
            "space": {"type": "discrete", "n": 2, "start": 0}});
        let err = Error::from_response(422, body.to_string().as_bytes());
        assert_eq!(err.code(), Some(&ProblemCode::InvalidAction));
        assert_eq!(err.problem_str("field"), Some("action[1]"));
        assert_eq!(err.problem_str("reason"), Some("out_of_bounds"));
        let Error::Problem {
            status,
            detail,
            body: kept,
            ..
        } = &err
        else {
            panic!("{err:?}")
        };
        assert_eq!(
            (*status, detail.as_str()),
            (422, "action[1] = 3.5 is above the box's high 1.0")
        );
        assert_eq!(**kept, body);
        assert_eq!(
            err.to_string(),
            "422 invalid_action: action[1] = 3.5 is above the box's high 1.0"
        );

        let problem: Problem = serde_json::from_value(body).unwrap();
        assert_eq!(problem.type_uri, "urn:env-server:problem:invalid_action");
        assert_eq!(problem.extra["value"], 3.5);
    }

    #[test]
    fn every_code_of_the_table_round_trips() {
        let table = [
            "invalid_request",
            "unauthorized",
            "not_found",
            "unknown_env",
            "unknown_instance",
            "method_not_allowed",
            "episode_ended",
            "not_reset",
            "instance_broken",
            "body_too_large",
            "unsupported_media_type",
            "host_not_allowed",
            "invalid_kwargs",
            "invalid_options",
            "invalid_action",
            "pixels_unsupported",
            "no_q_star",
            "too_many_instances",
            "env_error",
            "worker_died",
            "internal_error",
        ];
        for code in table {
            let parsed = ProblemCode::from(code.to_owned());
            assert!(!matches!(parsed, ProblemCode::Unknown(_)), "{code}");
            assert_eq!(parsed.as_str(), code);
        }
        let future = ProblemCode::from("rate_limited".to_owned());
        assert_eq!(future, ProblemCode::Unknown("rate_limited".into()));
        assert_eq!(serde_json::to_value(&future).unwrap(), "rate_limited");
    }

    #[test]
    fn non_problem_error_bodies() {
        let err = Error::from_response(502, b"<html>bad gateway</html>");
        assert!(
            matches!(&err, Error::Http { status: 502, body } if body.contains("bad gateway")),
            "{err:?}"
        );
        let err = Error::from_response(500, br#"{"error": "no code"}"#);
        assert!(matches!(err, Error::Http { status: 500, .. }));
        assert_eq!(err.code(), None);
    }
}
