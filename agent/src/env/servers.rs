//! The servers a run talks to, and the signals that end a run.
//!
//! A [`Servers`] owns its local child: dropping it (a normal exit, `?`, a
//! panic, a Ctrl-C that ends the run future) stops the server, and the
//! server's `--exit-with-parent` covers a SIGKILL of the agent. This is the
//! one place where clients are made.

use std::path::Path;

use anyhow::{bail, Context, Result};
use protocol::local::LocalServer;
use protocol::{Client, ProblemCode};

use super::replicas;

/// How a run reaches servers it did not start (`--env-url`, `--env-token`).
#[derive(Debug, Clone, Default)]
pub struct Remote {
    /// The servers' URLs; a name with several addresses is one server per address.
    pub urls: Vec<String>,
    /// The bearer token every one of them is sent.
    pub token: Option<String>,
}

/// The servers a run talks to; a local one lives as long as this value.
pub struct Servers {
    local: Option<LocalServer>,
    pub clients: Vec<Client>,
}

impl Servers {
    /// The `remote` servers, or a local server on a free loopback port when
    /// there are none (its stderr appended to `log_file` when given). Every
    /// server must accept the token and speak this agent's protocol version.
    /// `workers`: the most env worker processes the run's instances may ask
    /// for at once; a local server, the run's own, is started with room for
    /// them (its default cap, 4 per core, would refuse a 10-copy evaluation
    /// of a heavy env on 2 cores).
    pub async fn connect(
        remote: &Remote,
        log_file: Option<&Path>,
        workers: usize,
    ) -> Result<Servers> {
        let (local, clients) = if remote.urls.is_empty() {
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
            let cap = workers.max(4 * cores);
            let mut builder = LocalServer::builder()
                .arg("--log-level")
                .arg("warning")
                .arg("--max-worker-processes")
                .arg(cap.to_string());
            if let Some(path) = log_file {
                builder = builder.log_file(path);
            }
            let local = builder.start().context(
                "start the local env-server (is the project's .venv set up? `make run` does it)",
            )?;
            tracing::info!(url = local.url(), pid = local.pid(), "env-server started");
            let client = local.client()?;
            (Some(local), vec![client])
        } else {
            let builder = |url: &str| {
                let builder = Client::builder(url);
                match &remote.token {
                    Some(token) => builder.token(token),
                    None => builder,
                }
            };
            let mut clients = Vec::new();
            for url in &remote.urls {
                clients.extend(replicas::expand(url, builder).await?);
            }
            (None, clients)
        };
        for client in &clients {
            check(client, remote.token.is_some()).await?;
        }
        Ok(Servers { local, clients })
    }

    /// The local server's pid, when this run started one.
    pub fn local_pid(&self) -> Option<u32> {
        self.local.as_ref().map(LocalServer::pid)
    }

    pub fn local_url(&self) -> Option<&str> {
        self.local.as_ref().map(LocalServer::url)
    }
}

/// Reads the server's `/v1/info`: a 401 means a missing or refused token, and
/// a server of another major protocol version is refused.
async fn check(client: &Client, token_given: bool) -> Result<()> {
    let url = client.base_url();
    let info = match client.info().await {
        Ok(info) => info,
        Err(e) if e.code() == Some(&ProblemCode::Unauthorized) => {
            if token_given {
                bail!("the server at {url} refused the token given (401): check --env-token / ENV_SERVER_TOKEN");
            }
            bail!("the server at {url} wants a token: --env-token / ENV_SERVER_TOKEN (or --env-token-file)");
        }
        Err(e) => return Err(e).with_context(|| format!("GET {url}/v1/info")),
    };
    let (theirs, ours) = (&info.protocol_version, protocol::PROTOCOL_VERSION);
    if !protocol::same_major(theirs, ours) {
        bail!("the server at {url} speaks protocol version {theirs}, this agent {ours}: use a server and an agent of the same major version");
    }
    Ok(())
}

/// Resolves when the process gets Ctrl-C (SIGINT) or SIGTERM.
pub async fn shutdown_signal() -> &'static str {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => tokio::select! {
                _ = tokio::signal::ctrl_c() => "interrupted (Ctrl-C)",
                _ = term.recv() => "terminated (SIGTERM)",
            },
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
                "interrupted (Ctrl-C)"
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
        "interrupted (Ctrl-C)"
    }
}
