//! The servers a run talks to, and the signals that end a run.
//!
//! A [`Servers`] owns its local child: dropping it (a normal exit, `?`, a
//! panic, a Ctrl-C that ends the run future) stops the server, and the
//! server's `--exit-with-parent` covers a SIGKILL of the agent.

use std::path::Path;

use anyhow::{Context, Result};
use protocol::local::LocalServer;
use protocol::Client;

/// The servers a run talks to; a local one lives as long as this value.
pub struct Servers {
    local: Option<LocalServer>,
    pub clients: Vec<Client>,
}

impl Servers {
    /// The `urls` given, or a local server on a free loopback port when there
    /// are none (its stderr appended to `log_file` when given).
    pub fn connect(urls: &[String], log_file: Option<&Path>) -> Result<Servers> {
        if !urls.is_empty() {
            let clients = urls
                .iter()
                .map(|u| Client::new(u.as_str()).with_context(|| format!("client for {u}")))
                .collect::<Result<_>>()?;
            return Ok(Servers {
                local: None,
                clients,
            });
        }
        let mut builder = LocalServer::builder().arg("--log-level").arg("warning");
        if let Some(path) = log_file {
            builder = builder.log_file(path);
        }
        let local = builder.start().context(
            "start the local env-server (is the project's .venv set up? `make run` does it)",
        )?;
        tracing::info!(url = local.url(), pid = local.pid(), "env-server started");
        let clients = vec![local.client()?];
        Ok(Servers {
            local: Some(local),
            clients,
        })
    }

    /// The local server's pid, when this run started one.
    pub fn local_pid(&self) -> Option<u32> {
        self.local.as_ref().map(LocalServer::pid)
    }

    pub fn local_url(&self) -> Option<&str> {
        self.local.as_ref().map(LocalServer::url)
    }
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
