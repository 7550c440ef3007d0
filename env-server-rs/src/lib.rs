//! The server side of the protocol on axum: implement
//! [`Env`] for an environment, list it in a [`Registry`], and
//! [`serve`] it, or set limits and a token with [`Server`] first.
//!
//! ```no_run
//! # async fn run() -> std::io::Result<()> {
//! use env_server_rs::{envs, serve};
//! serve(envs::registry(), "127.0.0.1:8000".parse().unwrap()).await
//! # }
//! ```

mod action;
mod auth;
mod batch;
mod body;
mod budget;
mod connections;
mod deadlines;
mod encode;
mod env;
pub mod envs;
mod extract;
mod fields;
mod instance;
mod instances;
mod kwargs;
mod observation;
mod openapi;
mod pixels;
mod problem;
mod registry;
mod requests;
mod rng;
mod routes;
mod time_limit;
mod vector;

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tokio::net::TcpListener;

pub use connections::default_max_connections;
pub use env::{Env, EnvError, Transition};
pub use kwargs::Kwargs;
pub use problem::ApiProblem;
pub use registry::{EnvEntry, Registry};
pub use rng::EnvRng;

use protocol::types::{Limits, PROTOCOL_VERSION};

pub(crate) const AUTORESET_MODE: &str = "next_step";

/// Serves `registry` on `addr` with the default limits and no token until
/// ctrl-c or SIGTERM.
pub async fn serve(registry: Registry, addr: SocketAddr) -> std::io::Result<()> {
    let listener = TcpListener::bind(addr).await?;
    Server::new(registry)
        .serve(listener, shutdown_signal())
        .await
}

/// A server's settings: limits, token and the extra Host names it answers.
pub struct Server {
    registry: Registry,
    limits: Limits,
    token: Option<String>,
    allow_hosts: Vec<String>,
    max_observation_bytes: u64,
    max_response_bytes: u64,
    header_timeout: Duration,
    keep_alive_timeout: Duration,
    max_connections: usize,
    body_timeout: Duration,
}

impl Server {
    /// The Python server's default limits: 64 instances, 256 copies, 8 MiB
    /// bodies, 600 s idle, a budget of 256 MiB of observations and 64 MiB
    /// answers, request heads within 10 s, bodies within 30 s, idle
    /// connections closed after 75 s, connections below the open-file limit.
    pub fn new(registry: Registry) -> Self {
        Server {
            registry,
            limits: Limits {
                max_instances: 64,
                max_num_envs: 256,
                max_body_bytes: 8 * 1024 * 1024,
                idle_timeout_s: 600.0,
            },
            token: None,
            allow_hosts: Vec::new(),
            max_observation_bytes: budget::DEFAULT_MAX_OBSERVATION_BYTES,
            max_response_bytes: budget::DEFAULT_MAX_RESPONSE_BYTES,
            header_timeout: Duration::from_secs(10),
            keep_alive_timeout: Duration::from_secs(75),
            max_connections: connections::default_max_connections(),
            body_timeout: Duration::from_secs(30),
        }
    }

    pub fn max_instances(mut self, n: usize) -> Self {
        self.limits.max_instances = n;
        self
    }

    /// The most copies of a vector instance; 1 tells clients to use single instances.
    pub fn max_num_envs(mut self, n: usize) -> Self {
        self.limits.max_num_envs = n;
        self
    }

    pub fn max_body_bytes(mut self, n: u64) -> Self {
        self.limits.max_body_bytes = n;
        self
    }

    /// Instances unused this long are closed; 0 never closes them.
    pub fn idle_timeout_s(mut self, seconds: f64) -> Self {
        self.limits.idle_timeout_s = seconds;
        self
    }

    /// The most bytes the observations of all open instances hold together
    /// (copies x observation bytes, a frame stack included).
    pub fn max_observation_bytes(mut self, n: u64) -> Self {
        self.max_observation_bytes = n;
        self
    }

    /// The most bytes of one step's answer (its observations base64-encoded,
    /// plus 256 KiB), checked when an instance is created.
    pub fn max_response_bytes(mut self, n: u64) -> Self {
        self.max_response_bytes = n;
        self
    }

    /// A request head must be whole within this of its first byte (of the
    /// connection, for its first request), else the connection is closed;
    /// zero: no deadline.
    pub fn header_timeout(mut self, timeout: Duration) -> Self {
        self.header_timeout = timeout;
        self
    }

    /// A connection idle this long between requests is closed; zero: never.
    pub fn keep_alive_timeout(mut self, timeout: Duration) -> Self {
        self.keep_alive_timeout = timeout;
        self
    }

    /// The most open connections; one more is answered
    /// `too_many_connections` (503) and closed. At least 1.
    pub fn max_connections(mut self, n: usize) -> Self {
        self.max_connections = n.max(1);
        self
    }

    /// A request's body must arrive within this of its head, else
    /// `request_timeout` (408); zero: no deadline.
    pub fn body_timeout(mut self, timeout: Duration) -> Self {
        self.body_timeout = timeout;
        self
    }

    /// Every route but `/v1/health` then needs `Authorization: Bearer <token>`.
    pub fn token(mut self, token: Option<String>) -> Self {
        self.token = token.filter(|t| !t.is_empty());
        self
    }

    /// A Host name (`host` or `host:port`) answered besides the loopback names
    /// and the listening address.
    pub fn allow_host(mut self, host: impl Into<String>) -> Self {
        self.allow_hosts.push(host.into());
        self
    }

    /// Serves on `listener` until `shutdown` completes, then lets open requests finish.
    pub async fn serve(
        self,
        listener: TcpListener,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) -> std::io::Result<()> {
        let addr = listener.local_addr()?;
        let mut hosts = self.allow_hosts;
        if !addr.ip().is_unspecified() {
            hosts.push(match addr.ip() {
                std::net::IpAddr::V6(ip) => format!("[{ip}]"),
                ip => ip.to_string(),
            });
        }
        let access = auth::Access::new(&hosts, self.token.as_deref())
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
        let mut info = serde_json::json!({
            "protocol_version": PROTOCOL_VERSION,
            "server_version": env!("CARGO_PKG_VERSION"),
            "versions": {"env-server-rs": env!("CARGO_PKG_VERSION")},
            "limits": self.limits,
            "auth_required": access.auth_required(),
            "autoreset_mode": AUTORESET_MODE,
        });
        let limits = &mut info["limits"];
        limits["max_connections"] = self.max_connections.into();
        limits["header_timeout_s"] = self.header_timeout.as_secs_f64().into();
        limits["body_timeout_s"] = self.body_timeout.as_secs_f64().into();
        limits["keep_alive_timeout_s"] = self.keep_alive_timeout.as_secs_f64().into();
        let openapi = openapi::document().map_err(std::io::Error::other)?;
        let budget = budget::Budget::new(
            self.max_observation_bytes,
            self.max_response_bytes,
            self.limits.max_instances,
        );
        let app = Arc::new(routes::App::new(
            self.registry,
            self.limits.clone(),
            budget,
            self.body_timeout,
            info,
            openapi,
        ));
        let router = routes::router(app.clone());
        let reaper = tokio::spawn(reap_forever(app.clone(), self.limits.idle_timeout_s));
        let deadlines = deadlines::Deadlines {
            header: self.header_timeout,
            keep_alive: self.keep_alive_timeout,
        };
        connections::serve(
            listener,
            router,
            Arc::new(access),
            deadlines,
            self.max_connections,
            shutdown,
        )
        .await;
        reaper.abort();
        Ok(())
    }
}

async fn reap_forever(app: Arc<routes::App>, timeout_s: f64) {
    if timeout_s <= 0.0 {
        return;
    }
    let period = Duration::from_secs_f64((timeout_s / 4.0).clamp(0.05, 5.0));
    loop {
        tokio::time::sleep(period).await;
        app.instances.reap(timeout_s).await;
    }
}

/// Completes on ctrl-c or, on unix, SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {}
        () = term => {}
    }
}
