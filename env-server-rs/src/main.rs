//! `env-server-rs serve`: the native environments of `env_server_rs::envs`
//! over the protocol, with the Python server's flags and readiness line.

use std::net::{IpAddr, SocketAddr};

use anyhow::{bail, Context as _};
use clap::{Parser, Subcommand};
use env_server_rs::{envs, shutdown_signal, Server};
use tracing_subscriber::EnvFilter;

#[derive(Parser)]
#[command(
    version,
    about = "Serve CartPole-v1, MountainCar-v0, Pendulum-v1 and RobotGridWorld-v0 natively"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serve until ctrl-c or SIGTERM.
    Serve(Serve),
}

#[derive(Parser)]
struct Serve {
    #[arg(long, default_value = "127.0.0.1")]
    host: IpAddr,
    /// 0 picks a free port (the readiness line says which).
    #[arg(long, default_value_t = 8000)]
    port: u16,
    /// Bearer token every route but /v1/health needs (prefer the variable: a
    /// command line shows in `ps`).
    #[arg(long, env = "ENV_SERVER_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Serve a non-loopback address without a token.
    #[arg(long)]
    insecure_no_token: bool,
    /// Another Host header answered (`host` or `host:port`); repeatable.
    #[arg(
        long = "allow-host",
        env = "ENV_SERVER_ALLOW_HOSTS",
        value_delimiter = ','
    )]
    allow_hosts: Vec<String>,
    #[arg(long, default_value_t = 64)]
    max_instances: usize,
    /// 1 makes clients use single instances instead of vector ones.
    #[arg(long, default_value_t = 256)]
    max_num_envs: usize,
    #[arg(long, default_value_t = 8 * 1024 * 1024)]
    max_body_bytes: u64,
    /// The budget: bytes the observations of all open instances hold together.
    #[arg(long, default_value_t = 256 << 20)]
    max_observation_bytes: u64,
    /// The budget: bytes of one step's answer (observations base64-encoded + 256 KiB).
    #[arg(long, default_value_t = 64 << 20)]
    max_response_bytes: u64,
    /// Seconds an unused instance lives; 0 never closes one (the Python server's flag).
    #[arg(long = "idle-timeout", value_name = "SECONDS", default_value_t = 600.0)]
    idle_timeout_s: f64,
    /// A request head must be whole within this of its first byte (of the
    /// connection, for its first request), else the connection is closed (0: never).
    #[arg(
        long = "header-timeout",
        value_name = "SECONDS",
        default_value_t = 10.0
    )]
    header_timeout_s: f64,
    /// Close a connection idle between requests this long; keep it above
    /// clients' pool idle timeouts (0: never).
    #[arg(
        long = "keep-alive-timeout",
        value_name = "SECONDS",
        default_value_t = 75.0
    )]
    keep_alive_timeout_s: f64,
    /// Most open connections; one more is answered too_many_connections (503)
    /// and closed (default: below the open-file limit).
    #[arg(long, value_name = "N", default_value_t = env_server_rs::default_max_connections() as u64,
          value_parser = clap::value_parser!(u64).range(1..))]
    max_connections: u64,
    /// A request body must arrive within this of its head, else 408 (0: never).
    #[arg(long = "body-timeout", value_name = "SECONDS", default_value_t = 30.0)]
    body_timeout_s: f64,
    /// Threads that serve connections and step light envs (heavy ones run on
    /// tokio's blocking pool whatever this is). One serves a few clients at
    /// least as fast: more run requests in parallel, but every request then
    /// wakes an idle one, which costs more CPU than serving it (docs/RUST_SERVER.md).
    #[arg(long, value_name = "N", default_value_t = 1,
          value_parser = clap::value_parser!(u16).range(1..))]
    worker_threads: u16,
    /// `error`, `warning`, `info` or `debug` (or a tracing filter; RUST_LOG wins).
    #[arg(long, default_value = "info")]
    log_level: String,
    /// Exit when the parent process dies (Linux), as the Python server does
    /// for protocol::local::LocalServer.
    #[arg(long)]
    exit_with_parent: bool,
}

fn main() -> anyhow::Result<()> {
    let Command::Serve(args) = Cli::parse().command;
    let level = args.log_level.replace("warning", "warn");
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(level)),
        )
        .with_writer(std::io::stderr)
        .init();
    if args.exit_with_parent {
        exit_with_parent();
    }
    let token = args.token.filter(|t| !t.is_empty());
    if !args.host.is_loopback() && token.is_none() {
        if !args.insecure_no_token {
            bail!(
                "--host {} is not loopback: set ENV_SERVER_TOKEN (or pass --insecure-no-token)",
                args.host
            );
        }
        tracing::warn!(
            "serving {} without a token: anyone who reaches it can use it",
            args.host
        );
    }
    let mut server = Server::new(envs::registry())
        .max_instances(args.max_instances)
        .max_num_envs(args.max_num_envs)
        .max_body_bytes(args.max_body_bytes)
        .max_observation_bytes(args.max_observation_bytes)
        .max_response_bytes(args.max_response_bytes)
        .header_timeout(seconds(args.header_timeout_s, "--header-timeout")?)
        .keep_alive_timeout(seconds(args.keep_alive_timeout_s, "--keep-alive-timeout")?)
        .max_connections(usize::try_from(args.max_connections)?)
        .body_timeout(seconds(args.body_timeout_s, "--body-timeout")?)
        .idle_timeout_s(args.idle_timeout_s)
        .token(token);
    for host in args.allow_hosts {
        server = server.allow_host(host);
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(args.worker_threads.into())
        .enable_all()
        .build()?;
    runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind(SocketAddr::new(args.host, args.port))
            .await
            .with_context(|| format!("binding {}:{}", args.host, args.port))?;
        let addr = listener.local_addr()?;
        let shown = match addr.ip() {
            IpAddr::V6(ip) => format!("[{ip}]"),
            ip => ip.to_string(),
        };
        // What protocol::local::LocalServer and the tests wait for.
        println!("env-server listening on http://{shown}:{}", addr.port());
        server.serve(listener, shutdown_signal()).await?;
        tracing::info!("stopped");
        Ok(())
    })
}

fn seconds(value: f64, flag: &str) -> anyhow::Result<std::time::Duration> {
    std::time::Duration::try_from_secs_f64(value)
        .with_context(|| format!("{flag} {value}: not a number of seconds >= 0"))
}

#[cfg(target_os = "linux")]
fn exit_with_parent() {
    // SAFETY: prctl with PR_SET_PDEATHSIG only sets this process's own signal.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) };
}

#[cfg(not(target_os = "linux"))]
fn exit_with_parent() {
    tracing::warn!("--exit-with-parent works on Linux only");
}
