//! Who the server answers: the Host allowlist (421, against DNS rebinding)
//! and the bearer token (401), both checked before routing (PROTOCOL.md).

use std::sync::Arc;

use axum::extract::{Request, State};
use axum::http::{header, HeaderMap};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use subtle::ConstantTimeEq as _;

use super::problem::ApiProblem;
use protocol::ProblemCode;

/// The names loopback clients use, with any port.
const LOOPBACK_HOSTS: [&str; 3] = ["localhost", "127.0.0.1", "[::1]"];

pub(crate) struct Access {
    /// `(host, None)` answers any port, `(host, Some(port))` that port only.
    hosts: Vec<(String, Option<u16>)>,
    token: Option<Vec<u8>>,
}

impl Access {
    /// `allow` entries are `host` or `host:port` (a bare IPv6 address gets its `[]`).
    pub fn new(allow: &[String], token: Option<&str>) -> Result<Self, String> {
        let mut hosts: Vec<(String, Option<u16>)> = LOOPBACK_HOSTS
            .iter()
            .map(|h| (h.to_string(), None))
            .collect();
        for entry in allow {
            let entry = entry.trim();
            let entry = if entry.matches(':').count() > 1 && !entry.starts_with('[') {
                format!("[{entry}]")
            } else {
                entry.to_owned()
            };
            hosts.push(
                parse_host(&entry).ok_or_else(|| format!("{entry:?} is no host or host:port"))?,
            );
        }
        Ok(Access {
            hosts,
            token: token.map(|t| t.as_bytes().to_vec()),
        })
    }

    pub fn auth_required(&self) -> bool {
        self.token.is_some()
    }

    fn check_host(&self, headers: &HeaderMap) -> Result<(), ApiProblem> {
        let values: Vec<_> = headers.get_all(header::HOST).iter().collect();
        if values.len() != 1 {
            // RFC 9112, 3.2: 400.
            return Err(ApiProblem::invalid_request(format!(
                "a request needs exactly one Host header, not {}",
                values.len()
            )));
        }
        let text = String::from_utf8_lossy(values[0].as_bytes()).into_owned();
        let allowed = parse_host(&text).is_some_and(|(host, port)| {
            self.hosts
                .iter()
                .any(|(h, p)| *h == host && (p.is_none() || *p == port))
        });
        if allowed {
            return Ok(());
        }
        let detail =
            format!("this server does not answer to Host {text:?} (its --allow-host list)");
        Err(ApiProblem::new(ProblemCode::HostNotAllowed, detail).with("host", text))
    }

    fn authorize(&self, headers: &HeaderMap) -> Result<(), ApiProblem> {
        let Some(token) = &self.token else {
            return Ok(());
        };
        // `Bearer 1*SP token` (RFC 6750), the scheme in any case (RFC 9110, 11.1);
        // the token compared in constant time.
        let ok = headers.get_all(header::AUTHORIZATION).iter().any(|value| {
            let value = value.as_bytes();
            let split = value.iter().position(|&b| b == b' ').unwrap_or(value.len());
            let (scheme, rest) = value.split_at(split);
            let credentials = rest
                .iter()
                .position(|&b| b != b' ')
                .map_or(&[][..], |i| &rest[i..]);
            scheme.eq_ignore_ascii_case(b"bearer") && bool::from(credentials.ct_eq(token))
        });
        if ok {
            Ok(())
        } else {
            Err(ApiProblem::new(
                ProblemCode::Unauthorized,
                "a valid bearer token is required",
            ))
        }
    }
}

/// `name`, `name:port`, `[v6]` or `[v6]:port` as (lower-cased host, port).
pub(crate) fn parse_host(text: &str) -> Option<(String, Option<u16>)> {
    let text = text.to_ascii_lowercase();
    let (host, port) = if text.starts_with('[') {
        let end = text.find(']')?;
        let (host, rest) = text.split_at(end + 1);
        match rest {
            "" => (host, None),
            _ => (host, Some(rest.strip_prefix(':')?)),
        }
    } else {
        match text.split_once(':') {
            Some((host, port)) => (host, Some(port)),
            None => (text.as_str(), None),
        }
    };
    if host.is_empty() || host == "[]" || host.contains(['/', '?', '#', '@', ' ', '\t']) {
        return None;
    }
    let port = match port {
        None | Some("") => None,
        Some(p) if p.bytes().all(|b| b.is_ascii_digit()) => Some(p.parse::<u16>().ok()?),
        Some(_) => return None,
    };
    Some((host.to_owned(), port))
}

/// The middleware: Host first (the health check and the token included), then
/// the token on every route but `/v1/health`.
pub(crate) async fn guard(
    State(access): State<Arc<Access>>,
    request: Request,
    next: Next,
) -> Response {
    let checked = access.check_host(request.headers()).and_then(|()| {
        if request.uri().path() == "/v1/health" {
            Ok(())
        } else {
            access.authorize(request.headers())
        }
    });
    match checked {
        Ok(()) => next.run(request).await,
        Err(problem) => problem.into_response(),
    }
}
