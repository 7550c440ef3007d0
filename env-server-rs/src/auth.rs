//! Who the server answers: the Host allowlist (421, against DNS rebinding)
//! and the bearer token (401), both checked before routing (PROTOCOL.md).

use axum::http::{header, HeaderMap, Request};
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
        let mut values = headers.get_all(header::HOST).iter();
        let (Some(value), None) = (values.next(), values.next()) else {
            // RFC 9112, 3.2: 400.
            let count = headers.get_all(header::HOST).iter().count();
            return Err(ApiProblem::invalid_request(format!(
                "a request needs exactly one Host header, not {count}"
            )));
        };
        // Compared in place: this runs on every request.
        let allowed = std::str::from_utf8(value.as_bytes())
            .ok()
            .and_then(split_host)
            .is_some_and(|(host, port)| {
                self.hosts
                    .iter()
                    .any(|(h, p)| h.eq_ignore_ascii_case(host) && (p.is_none() || *p == port))
            });
        if allowed {
            return Ok(());
        }
        let text = String::from_utf8_lossy(value.as_bytes()).into_owned();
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
fn parse_host(text: &str) -> Option<(String, Option<u16>)> {
    split_host(text).map(|(host, port)| (host.to_ascii_lowercase(), port))
}

/// As [`parse_host`], the host as written.
fn split_host(text: &str) -> Option<(&str, Option<u16>)> {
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
            None => (text, None),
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
    Some((host, port))
}

impl Access {
    /// Host first (the health check and the token included), then the token
    /// on every route but `/v1/health`. Called by the connection's service
    /// before routing (connections.rs): a middleware layer would box and
    /// clone the router's service per request.
    pub fn check<B>(&self, request: &Request<B>) -> Result<(), ApiProblem> {
        self.check_host(request.headers())?;
        if request.uri().path() == "/v1/health" {
            return Ok(());
        }
        self.authorize(request.headers())
    }
}
