//! Request bodies: JSON only (415 otherwise), at most `max_body_bytes` (413),
//! an object (400 otherwise), read before anything changes.

use std::future::Future as _;
use std::task::Poll;
use std::time::Duration;

use axum::body::Body;
use axum::http::{header, HeaderMap};
use serde_json::{Map, Value as Json};

use super::problem::ApiProblem;
use protocol::ProblemCode;

/// `application/json`, with at most `charset=utf-8` (JSON is UTF-8: RFC 8259);
/// names and values in any case, read in place (this runs on every body).
fn is_json_type(value: &[u8]) -> bool {
    let mut parts = value.split(|&b| b == b';');
    if !parts
        .next()
        .is_some_and(|t| t.trim_ascii().eq_ignore_ascii_case(b"application/json"))
    {
        return false;
    }
    parts.all(|param| {
        let (name, charset) = match param.iter().position(|&b| b == b'=') {
            Some(i) => (&param[..i], &param[i + 1..]),
            None => (param, &b""[..]),
        };
        let mut charset = charset.trim_ascii();
        while let Some(inner) = charset.strip_prefix(b"\"") {
            charset = inner;
        }
        while let Some(inner) = charset.strip_suffix(b"\"") {
            charset = inner;
        }
        name.trim_ascii().eq_ignore_ascii_case(b"charset") && charset.eq_ignore_ascii_case(b"utf-8")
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
    let types = headers.get_all(header::CONTENT_TYPE);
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
    let mut read = std::pin::pin!(read);
    // A small body has mostly come with its head: read without arming a timer.
    let at_once = std::future::poll_fn(|cx| Poll::Ready(read.as_mut().poll(cx))).await;
    let read = match at_once {
        Poll::Ready(read) => read,
        Poll::Pending if timeout.is_zero() => read.await,
        Poll::Pending => tokio::time::timeout(timeout, read).await.map_err(|_| {
            ApiProblem::new(
                ProblemCode::RequestTimeout,
                format!(
                    "the body did not arrive within {} s of the head",
                    timeout.as_secs_f64()
                ),
            )
        })?,
    };
    let raw = read.map_err(|_| too_large(limit))?;
    if !raw.is_empty() && types.iter().next().is_none() {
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

#[cfg(test)]
mod tests {
    use super::is_json_type;

    #[test]
    fn json_with_at_most_a_utf8_charset_in_any_case() {
        for ok in [
            "application/json",
            " Application/JSON ",
            "application/json; charset=utf-8",
            "application/json;charset=\"UTF-8\"",
        ] {
            assert!(is_json_type(ok.as_bytes()), "{ok}");
        }
        for bad in [
            "text/plain",
            "application/jsonx",
            "application/json; charset=latin-1",
            "application/json; boundary=x",
            "application/json; charset",
            "",
        ] {
            assert!(!is_json_type(bad.as_bytes()), "{bad}");
        }
    }
}
