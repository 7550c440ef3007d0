//! The async HTTP client: one method per route of PROTOCOL.md.
//!
//! Only failures to connect are retried (the request never reached the
//! server, so retrying cannot step an env twice); any HTTP answer, 4xx or 5xx,
//! is returned as it is.

use std::borrow::Cow;
use std::fmt::Write as _;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use bytes::Bytes;
use reqwest::header::{HeaderValue, AUTHORIZATION, CONTENT_TYPE};
use reqwest::{Method, Url};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::proxy;
use crate::tensor::Tensor;
use crate::types::{
    CreateInstance, EnvSpec, EnvSummary, Health, Instance, QStar, Reset, ResetResult, ServerInfo,
    Step, StepResult, VectorStepResult,
};
use crate::value::Value;

/// Exponential backoff for connection failures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Retry {
    /// Retries after the first try.
    pub retries: u32,
    pub initial_backoff: Duration,
    pub max_backoff: Duration,
}

impl Default for Retry {
    fn default() -> Self {
        Retry {
            retries: 4,
            initial_backoff: Duration::from_millis(50),
            max_backoff: Duration::from_secs(1),
        }
    }
}

/// Settings of a [`Client`]; `Client::builder(url)`.
#[derive(Debug, Clone)]
pub struct ClientBuilder {
    base_url: String,
    token: Option<String>,
    timeout: Duration,
    connect_timeout: Duration,
    retry: Retry,
    pin: Option<SocketAddr>,
}

impl ClientBuilder {
    /// Bearer token for servers started with `--token`.
    pub fn token(mut self, token: impl Into<String>) -> Self {
        self.token = Some(token.into());
        self
    }

    /// Limit on each whole request (default 60 s: a vector step of heavy envs can be slow).
    pub fn timeout(mut self, timeout: Duration) -> Self {
        self.timeout = timeout;
        self
    }

    pub fn connect_timeout(mut self, timeout: Duration) -> Self {
        self.connect_timeout = timeout;
        self
    }

    pub fn retry(mut self, retry: Retry) -> Self {
        self.retry = retry;
        self
    }

    /// Connects to `addr` (directly, never through a proxy) whatever the
    /// URL's host name resolves to, while the URL and the Host header keep
    /// the name: one replica of a name with several addresses.
    pub fn pin(mut self, addr: SocketAddr) -> Self {
        self.pin = Some(addr);
        self
    }

    /// A proxy named by the standard environment variables is used for
    /// every server but a loopback or pinned one ([`proxy_for`](crate::proxy_for)).
    pub fn build(self) -> Result<Client> {
        let url = Url::parse(&self.base_url)
            .map_err(|e| Error::Url(format!("{}: {e}", self.base_url)))?;
        let mut http = reqwest::Client::builder()
            .connect_timeout(self.connect_timeout)
            .tcp_nodelay(true)
            // Below uvicorn's 5 s keep-alive, so a pooled connection is not
            // picked just as the server closes it.
            .pool_idle_timeout(Duration::from_secs(4));
        // Else reqwest's default follows the variables as `proxy::proxy_for` does.
        // A pinned client goes direct too: a proxy would resolve the name itself.
        if proxy::is_loopback(&url) || self.pin.is_some() {
            http = http.no_proxy();
        }
        if let (Some(addr), Some(host)) = (self.pin, url.host_str()) {
            http = http.resolve(host, addr);
        }
        let http = http.build().map_err(Error::Transport)?;
        let auth = match self.token {
            Some(token) => Some(
                HeaderValue::from_str(&format!("Bearer {token}"))
                    .map_err(|_| Error::decode("the token is not a valid header value"))?,
            ),
            None => None,
        };
        let base: Arc<str> = self.base_url.trim_end_matches('/').into();
        let name = match self.pin {
            Some(addr) => format!("{base} @ {addr}").into(),
            None => base.clone(),
        };
        Ok(Client {
            http,
            base,
            name,
            auth,
            timeout: self.timeout,
            retry: self.retry,
        })
    }
}

/// A handle to one env-server; cheap to clone (the connection pool is shared).
#[derive(Debug, Clone)]
pub struct Client {
    http: reqwest::Client,
    base: Arc<str>,
    /// `base`, and the address a pinned client connects to.
    name: Arc<str>,
    auth: Option<HeaderValue>,
    timeout: Duration,
    retry: Retry,
}

#[derive(Deserialize)]
struct EnvList {
    envs: Vec<EnvSummary>,
}

#[derive(Deserialize)]
struct InstanceList {
    instances: Vec<Instance>,
}

#[derive(Deserialize)]
struct Frame {
    frame: Tensor,
}

impl Client {
    /// `base_url` is the server's root, such as `http://127.0.0.1:8000`.
    pub fn builder(base_url: impl Into<String>) -> ClientBuilder {
        ClientBuilder {
            base_url: base_url.into(),
            token: None,
            timeout: Duration::from_secs(60),
            connect_timeout: Duration::from_secs(5),
            retry: Retry::default(),
            pin: None,
        }
    }

    pub fn new(base_url: impl Into<String>) -> Result<Client> {
        Client::builder(base_url).build()
    }

    /// The same server and pool with another request timeout.
    pub fn with_timeout(&self, timeout: Duration) -> Client {
        Client {
            timeout,
            ..self.clone()
        }
    }

    pub fn base_url(&self) -> &str {
        &self.base
    }

    /// The server as logs and records name it: the base URL, followed by
    /// the address for a pinned client (`http://env-server:8000 @
    /// 172.18.0.3:8000`), since a name's replicas share their URL.
    pub fn name(&self) -> &str {
        &self.name
    }

    pub async fn health(&self) -> Result<Health> {
        self.get("/v1/health").await
    }

    pub async fn info(&self) -> Result<ServerInfo> {
        self.get("/v1/info").await
    }

    pub async fn envs(&self) -> Result<Vec<EnvSummary>> {
        Ok(self.get::<EnvList>("/v1/envs").await?.envs)
    }

    pub async fn env(&self, env_id: &str) -> Result<EnvSpec> {
        self.get(&format!("/v1/envs/{}", segment(env_id))).await
    }

    pub async fn create_instance(&self, request: &CreateInstance) -> Result<Instance> {
        self.call(Method::POST, "/v1/instances", Some(json(request)?))
            .await
    }

    pub async fn instances(&self) -> Result<Vec<Instance>> {
        Ok(self.get::<InstanceList>("/v1/instances").await?.instances)
    }

    pub async fn instance(&self, instance_id: &str) -> Result<Instance> {
        self.get(&format!("/v1/instances/{}", segment(instance_id)))
            .await
    }

    pub async fn close_instance(&self, instance_id: &str) -> Result<()> {
        let path = format!("/v1/instances/{}", segment(instance_id));
        self.send(Method::DELETE, &path, None).await.map(drop)
    }

    pub async fn reset(&self, instance_id: &str, request: &Reset) -> Result<ResetResult> {
        let path = format!("/v1/instances/{}/reset", segment(instance_id));
        self.call(Method::POST, &path, Some(json(request)?)).await
    }

    /// Steps a single env.
    pub async fn step(&self, instance_id: &str, action: &Value) -> Result<StepResult> {
        self.post_step(instance_id, action).await
    }

    /// Steps a vector instance: `action` is batched, the result per copy.
    pub async fn step_vector(&self, instance_id: &str, action: &Value) -> Result<VectorStepResult> {
        self.post_step(instance_id, action).await
    }

    /// An RGB frame `[H, W, 3]` of copy `index` (0 for a single env).
    pub async fn render(&self, instance_id: &str, index: usize) -> Result<Tensor> {
        let path = format!(
            "/v1/instances/{}/render?index={index}",
            segment(instance_id)
        );
        Ok(self.get::<Frame>(&path).await?.frame)
    }

    pub async fn q_star(&self, instance_id: &str, gamma: f64) -> Result<QStar> {
        self.get(&format!(
            "/v1/instances/{}/q_star?gamma={gamma}",
            segment(instance_id)
        ))
        .await
    }

    /// The two step results differ only in how the body is read.
    async fn post_step<T: DeserializeOwned>(&self, instance_id: &str, action: &Value) -> Result<T> {
        let path = format!("/v1/instances/{}/step", segment(instance_id));
        self.call(Method::POST, &path, Some(json(&Step { action })?))
            .await
    }

    async fn get<T: DeserializeOwned>(&self, path: &str) -> Result<T> {
        self.call(Method::GET, path, None).await
    }

    async fn call<T: DeserializeOwned>(
        &self,
        method: Method,
        path: &str,
        body: Option<Bytes>,
    ) -> Result<T> {
        let bytes = self.send(method, path, body).await?;
        Ok(serde_json::from_slice(&bytes)?)
    }

    /// The body of a 2xx answer; any other answer becomes an error.
    async fn send(&self, method: Method, path: &str, body: Option<Bytes>) -> Result<Bytes> {
        let url = format!("{}{path}", self.base);
        let mut backoff = self.retry.initial_backoff;
        let mut attempt = 0;
        let response = loop {
            let mut request = self
                .http
                .request(method.clone(), &url)
                .timeout(self.timeout);
            if let Some(auth) = &self.auth {
                request = request.header(AUTHORIZATION, auth.clone());
            }
            if let Some(body) = &body {
                request = request
                    .header(CONTENT_TYPE, "application/json")
                    .body(body.clone());
            }
            match request.send().await {
                Ok(response) => break response,
                Err(e) if e.is_connect() && attempt < self.retry.retries => {
                    attempt += 1;
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(self.retry.max_backoff);
                }
                Err(e) => return Err(transport(e)),
            }
        };
        let status = response.status();
        let bytes = response.bytes().await.map_err(transport)?;
        if status.is_success() {
            Ok(bytes)
        } else {
            Err(Error::from_response(status.as_u16(), &bytes))
        }
    }
}

fn transport(e: reqwest::Error) -> Error {
    if e.is_timeout() {
        Error::Timeout(e)
    } else {
        Error::Transport(e)
    }
}

fn json<T: Serialize>(body: &T) -> Result<Bytes> {
    let mut buf = Vec::with_capacity(128);
    serde_json::to_writer(&mut buf, body)?;
    Ok(buf.into())
}

/// Percent-encodes one path segment (`dm_control/reacher/easy` -> `dm_control%2Freacher%2Feasy`).
fn segment(s: &str) -> Cow<'_, str> {
    let plain = |b: u8| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'.' | b'_' | b'~');
    if s.bytes().all(plain) {
        return Cow::Borrowed(s);
    }
    let mut out = String::with_capacity(s.len() + 8);
    for b in s.bytes() {
        if plain(b) {
            out.push(b as char);
        } else {
            let _ = write!(out, "%{b:02X}");
        }
    }
    Cow::Owned(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_are_percent_encoded() {
        assert_eq!(segment("CartPole-v1"), "CartPole-v1");
        assert_eq!(
            segment("dm_control/reacher/easy"),
            "dm_control%2Freacher%2Feasy"
        );
        assert_eq!(segment("a b?#%"), "a%20b%3F%23%25");
        assert_eq!(segment("é"), "%C3%A9");
    }

    #[tokio::test]
    async fn refused_connections_are_retried_then_reported() {
        // A port that was free a moment ago: nothing listens there.
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let retry = Retry {
            retries: 2,
            initial_backoff: Duration::from_millis(20),
            max_backoff: Duration::from_millis(40),
        };
        let client = Client::builder(format!("http://127.0.0.1:{port}/"))
            .retry(retry)
            .build()
            .unwrap();
        let started = std::time::Instant::now();
        let err = client.health().await.unwrap_err();
        assert!(matches!(err, Error::Transport(_)), "{err:?}");
        assert!(
            started.elapsed() >= Duration::from_millis(60),
            "two backoffs of 20 and 40 ms"
        );
    }
}
