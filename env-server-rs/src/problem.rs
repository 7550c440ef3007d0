//! Problems as the server sends them: RFC 9457 bodies with the stable codes of
//! PROTOCOL.md, each answered as `application/problem+json`.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde_json::{json, Map, Value as Json};

use protocol::{Problem, ProblemCode};

/// The status and title of each code (PROTOCOL.md's error table).
fn status_and_title(code: &ProblemCode) -> (u16, &'static str) {
    match code {
        ProblemCode::InvalidRequest => (400, "Invalid request"),
        ProblemCode::Unauthorized => (401, "Unauthorized"),
        ProblemCode::NotFound => (404, "Not found"),
        ProblemCode::UnknownEnv => (404, "Unknown environment"),
        ProblemCode::UnknownInstance => (404, "Unknown instance"),
        ProblemCode::MethodNotAllowed => (405, "Method not allowed"),
        ProblemCode::RequestTimeout => (408, "Request timeout"),
        ProblemCode::EpisodeEnded => (409, "Episode ended"),
        ProblemCode::NotReset => (409, "Instance not reset"),
        ProblemCode::InstanceBroken => (409, "Instance broken"),
        ProblemCode::BodyTooLarge => (413, "Body too large"),
        ProblemCode::OverBudget => (413, "Over budget"),
        ProblemCode::ResponseTooLarge => (413, "Response too large"),
        ProblemCode::UnsupportedMediaType => (415, "Unsupported media type"),
        ProblemCode::HostNotAllowed => (421, "Host not allowed"),
        ProblemCode::InvalidKwargs => (422, "Invalid kwargs"),
        ProblemCode::InvalidOptions => (422, "Invalid reset options"),
        ProblemCode::InvalidAction => (422, "Invalid action"),
        ProblemCode::PixelsUnsupported => (422, "Pixels unsupported"),
        ProblemCode::NoQStar => (422, "No Q*"),
        ProblemCode::QStarTooCostly => (422, "Q* too costly"),
        ProblemCode::TooManyInstances => (429, "Too many instances"),
        ProblemCode::BudgetFull => (429, "Budget full"),
        ProblemCode::EnvError => (500, "Environment error"),
        ProblemCode::WorkerDied => (500, "Worker died"),
        ProblemCode::InternalError | ProblemCode::Unknown(_) => (500, "Internal error"),
        ProblemCode::TooManyConnections => (503, "Too many connections"),
        ProblemCode::ShuttingDown => (503, "Shutting down"),
        ProblemCode::EnvTimeout => (504, "Environment timed out"),
    }
}

/// A problem the server answers with; build one with [`ApiProblem::new`] and
/// add the code's extra members with [`ApiProblem::with`]. Boxed: handlers
/// return it as their error, and a `Result` is as large as its error.
#[derive(Debug, Clone)]
pub struct ApiProblem(pub Box<Problem>);

impl ApiProblem {
    pub fn new(code: ProblemCode, detail: impl Into<String>) -> Self {
        let (status, title) = status_and_title(&code);
        ApiProblem(Box::new(Problem {
            type_uri: format!("urn:env-server:problem:{code}"),
            title: title.to_owned(),
            status,
            code,
            detail: detail.into(),
            extra: Map::new(),
        }))
    }

    pub fn with(mut self, member: &str, value: impl Into<Json>) -> Self {
        self.0.extra.insert(member.to_owned(), value.into());
        self
    }

    pub fn code(&self) -> &ProblemCode {
        &self.0.code
    }

    pub fn invalid_request(detail: impl Into<String>) -> Self {
        Self::new(ProblemCode::InvalidRequest, detail)
    }

    /// An `invalid_request` naming the field at fault.
    pub fn field(field: &str, detail: impl Into<String>) -> Self {
        Self::invalid_request(detail).with("field", field)
    }

    pub fn unknown_instance(instance_id: &str) -> Self {
        Self::new(
            ProblemCode::UnknownInstance,
            format!("no instance {instance_id}"),
        )
        .with("instance_id", instance_id)
    }

    pub fn internal(detail: impl Into<String>) -> Self {
        Self::new(ProblemCode::InternalError, detail)
    }
}

impl IntoResponse for ApiProblem {
    fn into_response(self) -> Response {
        let problem = *self.0;
        let status =
            StatusCode::from_u16(problem.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        let mut headers = Vec::new();
        match problem.code {
            ProblemCode::Unauthorized => {
                headers.push((header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer")))
            }
            ProblemCode::MethodNotAllowed => {
                let allowed = problem.extra.get("allowed").and_then(Json::as_array);
                let names: Vec<&str> = allowed
                    .into_iter()
                    .flatten()
                    .filter_map(Json::as_str)
                    .collect();
                if let Ok(value) = HeaderValue::from_str(&names.join(", ")) {
                    headers.push((header::ALLOW, value));
                }
            }
            _ => {}
        }
        let body = serde_json::to_vec(&problem).unwrap_or_else(|_| {
            json!({"type": "urn:env-server:problem:internal_error", "title": "Internal error",
                   "status": 500, "code": "internal_error", "detail": "unwritable problem"})
            .to_string()
            .into_bytes()
        });
        let mut response = (
            status,
            [(
                header::CONTENT_TYPE,
                HeaderValue::from_static("application/problem+json"),
            )],
            body,
        )
            .into_response();
        response.headers_mut().extend(headers);
        response
    }
}
