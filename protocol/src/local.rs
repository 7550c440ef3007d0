//! Starts the project's Python env-server as a child process on a free port,
//! for tests, the demo and an agent that brings its own server.
//!
//! The child is stopped when the [`LocalServer`] is dropped (also while a test
//! unwinds) and, via `--exit-with-parent`, when this process dies without
//! dropping it.

use std::ffi::OsString;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use crate::client::{Client, ClientBuilder};
use crate::error::{Error, Result};

const READY_PREFIX: &str = "env-server listening on ";

/// How a [`LocalServer`] is started; `LocalServer::builder()`.
#[derive(Debug, Clone)]
pub struct LocalServerBuilder {
    python: Option<PathBuf>,
    program: Option<PathBuf>,
    args: Vec<OsString>,
    envs: Vec<(OsString, OsString)>,
    token: Option<String>,
    startup_timeout: Duration,
    log_file: Option<PathBuf>,
    port: u16,
}

impl LocalServerBuilder {
    /// The interpreter; by default `$ENV_SERVER_PYTHON`, else the workspace's
    /// `.venv/bin/python`, else `python3`.
    pub fn python(mut self, python: impl Into<PathBuf>) -> Self {
        self.python = Some(python.into());
        self
    }

    /// Runs this server program instead of `python -m env_server`, as
    /// `PROGRAM serve --host 127.0.0.1 --port N --exit-with-parent ARGS`
    /// (the Rust `env-server-rs` takes those flags).
    pub fn program(mut self, program: impl Into<PathBuf>) -> Self {
        self.program = Some(program.into());
        self
    }

    /// An extra argument to `env_server serve` (`--allow`, `--debug`, ...).
    pub fn arg(mut self, arg: impl Into<OsString>) -> Self {
        self.args.push(arg.into());
        self
    }

    pub fn env(mut self, key: impl Into<OsString>, value: impl Into<OsString>) -> Self {
        self.envs.push((key.into(), value.into()));
        self
    }

    /// Starts the server with `--token` (default: `$ENV_SERVER_TOKEN`, if set);
    /// [`LocalServer::client`] then sends it.
    pub fn token(mut self, token: impl Into<String>) -> Self {
        self.token = Some(token.into());
        self
    }

    /// How long to wait for the readiness line and a healthy `/v1/health` (default 60 s).
    pub fn startup_timeout(mut self, timeout: Duration) -> Self {
        self.startup_timeout = timeout;
        self
    }

    /// Listens on this port (default 0: a free one), e.g. where a server that
    /// was killed listened, to bring it back.
    pub fn port(mut self, port: u16) -> Self {
        self.port = port;
        self
    }

    /// Appends the server's stderr to this file instead of this process's stderr.
    pub fn log_file(mut self, path: impl Into<PathBuf>) -> Self {
        self.log_file = Some(path.into());
        self
    }

    /// Spawns the server and blocks until it answers `/v1/health`.
    pub fn start(self) -> Result<LocalServer> {
        let root = workspace_root();
        let python = self
            .python
            .or_else(|| std::env::var_os("ENV_SERVER_PYTHON").map(PathBuf::from))
            .or_else(|| {
                root.as_ref()
                    .map(|r| r.join(".venv/bin/python"))
                    .filter(|p| p.exists())
            })
            .unwrap_or_else(|| PathBuf::from("python3"));
        let mut command = Command::new(self.program.as_ref().unwrap_or(&python));
        if self.program.is_none() {
            command.args(["-m", "env_server"]);
        }
        let program = self.program.clone().unwrap_or_else(|| python.clone());
        command
            .args(["serve", "--host", "127.0.0.1", "--port"])
            .arg(self.port.to_string())
            .arg("--exit-with-parent")
            .args(&self.args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped());
        // The server also reads $ENV_SERVER_TOKEN; take it too, so `client()` sends it.
        let token = self.token.or_else(|| {
            std::env::var("ENV_SERVER_TOKEN")
                .ok()
                .filter(|t| !t.is_empty())
        });
        if let Some(token) = &token {
            command.args(["--token", token]);
        }
        // Headless rendering: MuJoCo through EGL, pygame (classic control) without a
        // display. One BLAS thread: the server's arrays are small, and OpenBLAS's
        // idle threads spin on the cores the learner needs.
        for (key, value) in [
            ("MUJOCO_GL", "egl"),
            ("SDL_VIDEODRIVER", "dummy"),
            ("OPENBLAS_NUM_THREADS", "1"),
        ] {
            if std::env::var_os(key).is_none() {
                command.env(key, value);
            }
        }
        // Run the checkout's sources even where the package is not installed.
        if let Some(src) = root
            .map(|r| r.join("env-server"))
            .filter(|src| src.join("env_server").is_dir())
        {
            let mut path = OsString::from(src);
            if let Some(old) = std::env::var_os("PYTHONPATH") {
                path.push(":");
                path.push(old);
            }
            command.env("PYTHONPATH", path);
        }
        command.envs(self.envs);
        match &self.log_file {
            Some(path) => command.stderr(
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(path)?,
            ),
            None => command.stderr(Stdio::inherit()),
        };

        let mut child = command
            .spawn()
            .map_err(|e| Error::Launch(format!("cannot run {}: {e}", program.display())))?;
        let stdout = child.stdout.take().expect("stdout is piped");
        // From here on, dropping `server` stops the child whatever fails.
        let mut server = LocalServer {
            child,
            url: String::new(),
            token,
        };
        let (ready_tx, ready_rx) = mpsc::channel();
        std::thread::Builder::new()
            .name("env-server-stdout".into())
            .spawn(move || forward_stdout(stdout, ready_tx))?;
        let deadline = Instant::now() + self.startup_timeout;
        server.url = match ready_rx.recv_timeout(self.startup_timeout) {
            Ok(url) => url,
            Err(mpsc::RecvTimeoutError::Timeout) => {
                return Err(Error::Launch(format!(
                    "no readiness line within {:?} from {}",
                    self.startup_timeout,
                    program.display()
                )))
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                let status = server.child.wait()?;
                return Err(Error::Launch(format!(
                    "{} exited ({status}) before it was ready; its stderr says why",
                    program.display()
                )));
            }
        };
        server.wait_healthy(deadline)?;
        Ok(server)
    }
}

/// A running env-server child process.
#[derive(Debug)]
pub struct LocalServer {
    child: Child,
    url: String,
    token: Option<String>,
}

impl LocalServer {
    pub fn builder() -> LocalServerBuilder {
        LocalServerBuilder {
            python: None,
            program: None,
            args: Vec::new(),
            envs: Vec::new(),
            token: None,
            startup_timeout: Duration::from_secs(60),
            log_file: None,
            port: 0,
        }
    }

    /// Starts a server with the default settings.
    pub fn start() -> Result<LocalServer> {
        LocalServer::builder().start()
    }

    /// `http://127.0.0.1:PORT`.
    pub fn url(&self) -> &str {
        &self.url
    }

    pub fn token(&self) -> Option<&str> {
        self.token.as_deref()
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// A client builder for this server, with its token.
    pub fn client_builder(&self) -> ClientBuilder {
        let builder = Client::builder(&self.url);
        match &self.token {
            Some(token) => builder.token(token),
            None => builder,
        }
    }

    pub fn client(&self) -> Result<Client> {
        self.client_builder().build()
    }

    /// Ends the server abruptly (SIGKILL), as a crash would.
    pub fn kill(&mut self) -> Result<ExitStatus> {
        if let Some(status) = self.child.try_wait()? {
            return Ok(status);
        }
        self.child.kill()?;
        Ok(self.child.wait()?)
    }

    /// Asks the server to shut down (SIGTERM, so it closes its envs and
    /// worker processes), and kills it after `grace`.
    pub fn stop(&mut self, grace: Duration) -> Result<ExitStatus> {
        if let Some(status) = self.child.try_wait()? {
            return Ok(status);
        }
        // SAFETY: plain syscall on our own child's pid, which is not yet reaped.
        unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            if let Some(status) = self.child.try_wait()? {
                return Ok(status);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.kill()
    }

    fn wait_healthy(&mut self, deadline: Instant) -> Result<()> {
        let addr = self.url.trim_start_matches("http://").to_owned();
        loop {
            if health_ok(&addr) {
                return Ok(());
            }
            if let Some(status) = self.child.try_wait()? {
                return Err(Error::Launch(format!(
                    "the server exited ({status}) before /v1/health answered"
                )));
            }
            if Instant::now() > deadline {
                return Err(Error::Launch(format!(
                    "{} never answered /v1/health with 200",
                    self.url
                )));
            }
            std::thread::sleep(Duration::from_millis(25));
        }
    }
}

impl Drop for LocalServer {
    fn drop(&mut self) {
        let _ = self.stop(Duration::from_secs(5));
    }
}

/// Sends the URL from the readiness line, then passes the rest of stdout on.
fn forward_stdout(stdout: impl Read, ready: mpsc::Sender<String>) {
    let mut ready = Some(ready);
    for line in BufReader::new(stdout).lines() {
        let Ok(line) = line else { break };
        match line.strip_prefix(READY_PREFIX) {
            Some(url) if ready.is_some() => {
                let _ = ready.take().expect("checked").send(url.trim().to_owned());
            }
            _ => println!("{line}"),
        }
    }
}

/// A dependency-free `GET /v1/health` (the client is async; this runs before any runtime).
fn health_ok(addr: &str) -> bool {
    let attempt = || -> std::io::Result<bool> {
        let mut stream = TcpStream::connect(addr)?;
        stream.set_read_timeout(Some(Duration::from_secs(2)))?;
        let request =
            format!("GET /v1/health HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
        stream.write_all(request.as_bytes())?;
        let mut response = String::new();
        stream.read_to_string(&mut response)?;
        Ok(response.starts_with("HTTP/1.1 200") || response.starts_with("HTTP/1.0 200"))
    };
    attempt().unwrap_or(false)
}

/// The checkout: the first directory holding `env-server/env_server` or
/// `.venv/bin/python`, looking up from the current directory, then the
/// executable, then this crate's source.
fn workspace_root() -> Option<PathBuf> {
    let compiled = Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf();
    let starts = [
        std::env::current_dir().ok(),
        std::env::current_exe().ok(),
        Some(compiled),
    ];
    let is_root = |dir: &Path| {
        dir.join("env-server/env_server").is_dir() || dir.join(".venv/bin/python").exists()
    };
    starts.into_iter().flatten().find_map(|start| {
        start
            .ancestors()
            .find(|dir| is_root(dir))
            .map(Path::to_path_buf)
    })
}
