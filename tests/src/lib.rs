//! Fixtures for the end-to-end tests. Each test starts its own real
//! env-server: a start costs about half a second here, so isolation is cheap,
//! and the [`Server`] guard stops it when the test ends, also when it panics.

use protocol::local::{LocalServer, LocalServerBuilder};
use protocol::{Client, Error, ProblemCode, Value};

/// A running server and a client for it.
pub struct Server {
    pub client: Client,
    pub local: LocalServer,
}

/// A builder for a server that only logs warnings and errors (test output stays readable).
pub fn quiet() -> LocalServerBuilder {
    LocalServer::builder().arg("--log-level").arg("warning")
}

pub fn start() -> Server {
    start_with(quiet())
}

/// The Rust server binary: `$ENV_SERVER_RS`, else the workspace's release
/// build (the Makefile builds it before the tests:
/// `cargo build --release -p env-server-rs`).
pub fn rust_server_program() -> std::path::PathBuf {
    let path = std::env::var_os("ENV_SERVER_RS")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/release/env-server-rs")
        });
    assert!(
        path.exists(),
        "no env-server-rs at {}: build it with `cargo build --release -p env-server-rs` (make test does), or set ENV_SERVER_RS",
        path.display()
    );
    path
}

/// A builder for the Rust server (env-server-rs) that only logs errors.
pub fn rust_server() -> LocalServerBuilder {
    LocalServer::builder()
        .program(rust_server_program())
        .arg("--log-level")
        .arg("error")
}

pub fn start_with(builder: LocalServerBuilder) -> Server {
    let local = builder.start().expect("start the Python env-server");
    let client = local.client().expect("build a client");
    Server { client, local }
}

/// The problem code of an error, panicking with the error when it is no problem.
pub fn code(err: &Error) -> &ProblemCode {
    err.code()
        .unwrap_or_else(|| panic!("expected a problem, got {err:?}"))
}

/// The elements of a tensor value as `f32`.
pub fn f32s(value: &Value) -> Vec<f32> {
    value
        .as_tensor()
        .unwrap_or_else(|| panic!("expected a tensor, got {value:?}"))
        .to_f32()
}

/// Whether a process is alive: neither gone nor a zombie waiting to be reaped
/// (an orphan's zombie may linger where nothing reaps it).
pub fn process_running(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state letter follows the parenthesised command name.
        Ok(stat) => stat
            .rsplit_once(')')
            .is_some_and(|(_, rest)| !matches!(rest.trim_start().chars().next(), Some('Z' | 'X'))),
        Err(_) => false,
    }
}

/// Creates an instance and returns its id.
pub async fn create(client: &Client, request: protocol::CreateInstance) -> String {
    client
        .create_instance(&request)
        .await
        .unwrap_or_else(|e| panic!("create {}: {e}", request.env_id))
        .instance_id
}
