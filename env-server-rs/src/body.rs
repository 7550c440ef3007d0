//! Request bodies: JSON only (415 otherwise), at most `max_body_bytes` (413),
//! an object (400 otherwise), read before anything changes.

use std::time::Duration;

use axum::body::Body;
use axum::http::{header, HeaderMap};
use serde_json::{Map, Value as Json};

use super::problem::ApiProblem;
use protocol::ProblemCode;

/// `application/json`, with at most `charset=utf-8` (JSON is UTF-8: RFC 8259).
fn is_json_type(value: &[u8]) -> bool {
    let text = String::from_utf8_lossy(value).to_ascii_lowercase();
    let mut parts = text.split(';');
    if parts.next().map(str::trim) != Some("application/json") {
        return false;
    }
    parts.all(|param| {
        let (name, charset) = param.trim().split_once('=').unwrap_or((param.trim(), ""));
        name.trim() == "charset" && charset.trim().trim_matches('"') == "utf-8"
    })
}

fn too_large(limit: u64) -> ApiProblem {
    ApiProblem::new(
        ProblemCode::BodyTooLarge,
        format!("the body is over {limit} bytes"),
    )
    .with("limit", limit)
}

/// The body as a JSON object; an empty body is `{}` where `allow_empty`.
pub(crate) async fn json_object(
    headers: &HeaderMap,
    body: Body,
    limit: u64,
    timeout: Duration,
    allow_empty: bool,
) -> Result<Map<String, Json>, ApiProblem> {
    // A non-JSON Content-Type is refused before the body is read: a browser can
    // send text/plain or form bodies to any origin without asking.
    let types: Vec<_> = headers.get_all(header::CONTENT_TYPE).iter().collect();
    if let Some(bad) = types.iter().find(|v| !is_json_type(v.as_bytes())) {
        let shown = String::from_utf8_lossy(bad.as_bytes()).into_owned();
        return Err(ApiProblem::new(
            ProblemCode::UnsupportedMediaType,
            format!("the body must be application/json, not {shown:?}"),
        ));
    }
    if let Some(length) = headers.get(header::CONTENT_LENGTH) {
        let length: u64 = std::str::from_utf8(length.as_bytes())
            .ok()
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| ApiProblem::invalid_request("bad Content-Length header"))?;
        if length > limit {
            return Err(too_large(limit));
        }
    }
    let read = axum::body::to_bytes(body, usize::try_from(limit).unwrap_or(usize::MAX));
    let read = if timeout.is_zero() {
        read.await
    } else {
        tokio::time::timeout(timeout, read).await.map_err(|_| {
            ApiProblem::new(
                ProblemCode::RequestTimeout,
                format!(
                    "the body did not arrive within {} s of the head",
                    timeout.as_secs_f64()
                ),
            )
        })?
    };
    let raw = read.map_err(|_| too_large(limit))?;
    if !raw.is_empty() && types.is_empty() {
        return Err(ApiProblem::new(
            ProblemCode::UnsupportedMediaType,
            "a body needs Content-Type: application/json",
        ));
    }
    if raw.is_empty() && allow_empty {
        return Ok(Map::new());
    }
    match serde_json::from_slice::<Json>(&raw) {
        Ok(Json::Object(object)) => Ok(object),
        Ok(_) => Err(ApiProblem::invalid_request(
            "the body must be a JSON object",
        )),
        Err(e) => Err(ApiProblem::invalid_request(format!(
            "the body is not valid JSON: {e}"
        ))),
    }
}
