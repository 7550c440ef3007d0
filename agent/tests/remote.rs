//! The agent against servers it did not start, as a deployment runs them:
//! with a token, behind a forward proxy, of another protocol version. Real
//! env-servers and a real proxy (a small forwarding one, below).

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::Path;
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use common::*;
use protocol::local::{LocalServer, LocalServerBuilder};

/// 100 CartPole steps with one short evaluation and one checkpoint.
const SHORT: &[&str] = &[
    "learning_starts=50",
    "hidden=[16]",
    "eval_interval=100",
    "eval_episodes=1",
    "checkpoint_interval=100",
    "log_interval=100",
];

fn quiet() -> LocalServerBuilder {
    LocalServer::builder().arg("--log-level").arg("warning")
}

/// `cmd` without a token or a proxy from this process's environment.
fn clean(mut cmd: Command) -> Command {
    for var in [
        "ENV_SERVER_TOKEN",
        "ENV_SERVER_TOKEN_FILE",
        "HTTP_PROXY",
        "http_proxy",
        "ALL_PROXY",
        "all_proxy",
        "NO_PROXY",
        "no_proxy",
    ] {
        cmd.env_remove(var);
    }
    cmd
}

/// `agent train` for 100 steps against `url` only.
fn train(run: &Path, url: &str) -> Command {
    let mut cmd = clean(agent());
    cmd.args(["train", "--steps", "100", "--env-url", url, "--run-dir"])
        .arg(run)
        .args(sets(SHORT));
    cmd
}

fn run_err(cmd: &mut Command) -> String {
    let out: Output = cmd.output().expect("run the agent");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        !out.status.success(),
        "the agent should have failed:\n{stderr}"
    );
    stderr
}

/// A server started with a token: without one the agent says what to pass;
/// a wrong one is named as refused; the flag, the variable and the file
/// (with its trailing newline) all work, for `train` and `eval`.
#[test]
fn a_server_with_a_token_is_reached_with_the_token() {
    let server = quiet().token("s3cret").start().unwrap();
    let url = server.url();
    let dir = temp_dir("token");

    let err = run_err(&mut train(&dir.path().join("none"), url));
    assert!(
        err.contains(&format!(
            "the server at {url} wants a token: --env-token / ENV_SERVER_TOKEN"
        )),
        "{err}"
    );
    let err = run_err(train(&dir.path().join("wrong"), url).env("ENV_SERVER_TOKEN", "guess"));
    assert!(err.contains("refused the token"), "{err}");

    let file = dir.path().join("token");
    std::fs::write(&file, "s3cret\n").unwrap();
    let run = dir.path().join("run");
    run_ok(train(&run, url).arg("--env-token-file").arg(&file));
    assert!(latest_checkpoint(&run).is_some());
    let eval = || {
        let mut cmd = clean(agent());
        cmd.args(["eval", "--episodes", "1", "--env-url", url, "--checkpoint"])
            .arg(&run);
        cmd
    };
    run_ok(eval().env("ENV_SERVER_TOKEN", "s3cret"));
    run_ok(eval().args(["--env-token", "s3cret"]));
    run_ok(eval().env("ENV_SERVER_TOKEN_FILE", &file));
}

/// A forward proxy for plain HTTP: it reads one request in absolute form,
/// sends it on to 127.0.0.1 at the request's port (its "DNS": every name
/// is this machine), answers with `Connection: close`, and counts requests
/// and the Host headers it saw.
struct Proxy {
    url: String,
    requests: Arc<AtomicUsize>,
    hosts: Arc<Mutex<Vec<String>>>,
}

impl Proxy {
    fn start() -> Proxy {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let url = format!("http://{}", listener.local_addr().unwrap());
        let requests = Arc::new(AtomicUsize::new(0));
        let hosts = Arc::new(Mutex::new(Vec::new()));
        let (count, seen) = (requests.clone(), hosts.clone());
        std::thread::spawn(move || {
            for stream in listener.incoming().flatten() {
                let (count, seen) = (count.clone(), seen.clone());
                std::thread::spawn(move || {
                    if let Some(host) = forward(stream) {
                        count.fetch_add(1, Ordering::SeqCst);
                        seen.lock().unwrap().push(host);
                    }
                });
            }
        });
        Proxy {
            url,
            requests,
            hosts,
        }
    }

    fn requests(&self) -> usize {
        self.requests.load(Ordering::SeqCst)
    }
}

/// One request through the proxy; its Host header when it was forwarded.
fn forward(client: TcpStream) -> Option<String> {
    let mut reader = BufReader::new(client.try_clone().ok()?);
    let mut line = String::new();
    reader.read_line(&mut line).ok()?;
    let mut parts = line.split_whitespace();
    let (method, target) = (parts.next()?, parts.next()?);
    let rest = target.strip_prefix("http://")?;
    let (authority, path) = rest.split_at(rest.find('/').unwrap_or(rest.len()));
    let port = authority.rsplit_once(':')?.1;
    let mut head = format!(
        "{method} {} HTTP/1.1\r\n",
        if path.is_empty() { "/" } else { path }
    );
    let (mut length, mut host) = (0, String::new());
    loop {
        let mut header = String::new();
        reader.read_line(&mut header).ok()?;
        if header == "\r\n" || header.is_empty() {
            break;
        }
        let (name, value) = header.split_once(':')?;
        let name = name.trim().to_ascii_lowercase();
        match name.as_str() {
            "content-length" => length = value.trim().parse().ok()?,
            "host" => host = value.trim().to_owned(),
            "connection" | "proxy-connection" => continue,
            _ => {}
        }
        head.push_str(&header);
    }
    head.push_str("Connection: close\r\n\r\n");
    let mut body = vec![0; length];
    reader.read_exact(&mut body).ok()?;
    let mut upstream = TcpStream::connect(("127.0.0.1", port.parse::<u16>().ok()?)).ok()?;
    upstream.write_all(head.as_bytes()).ok()?;
    upstream.write_all(&body).ok()?;
    let mut answer = Vec::new();
    upstream.read_to_end(&mut answer).ok()?;
    // The client must not reuse a connection this proxy is about to close.
    let status_end = answer.windows(2).position(|w| w == b"\r\n")? + 2;
    answer.splice(status_end..status_end, *b"Connection: close\r\n");
    let mut client = client;
    client.write_all(&answer).ok()?;
    Some(host)
}

/// HTTP_PROXY carries every request to a server named `envs.test`, a name
/// only the proxy can resolve, with the name in the Host header; a loopback
/// URL goes direct whatever HTTP_PROXY says; NO_PROXY takes a name off the
/// proxy (and `envs.test` then resolves nowhere).
#[test]
fn http_proxy_carries_every_request_but_loopback_ones() {
    let server = quiet()
        .arg("--allow-host")
        .arg("envs.test")
        .start()
        .unwrap();
    let port = server.url().rsplit_once(':').unwrap().1.to_owned();
    let named = format!("http://envs.test:{port}");
    let proxy = Proxy::start();
    let dir = temp_dir("proxy");

    let run = dir.path().join("proxied");
    run_ok(train(&run, &named).env("HTTP_PROXY", &proxy.url));
    let proxied = proxy.requests();
    // The instance requests, the 100 steps and the evaluation episode.
    assert!(proxied > 100, "{proxied} requests through the proxy");
    let hosts = proxy.hosts.lock().unwrap().clone();
    assert!(
        hosts.iter().all(|h| *h == format!("envs.test:{port}")),
        "{hosts:?}"
    );
    assert!(latest_checkpoint(&run).is_some());

    run_ok(train(&dir.path().join("direct"), server.url()).env("HTTP_PROXY", &proxy.url));
    assert_eq!(proxy.requests(), proxied, "a loopback server goes direct");

    let err = run_err(
        train(&dir.path().join("no-proxy"), &named)
            .env("HTTP_PROXY", &proxy.url)
            .env("NO_PROXY", "envs.test"),
    );
    assert!(err.contains("resolve envs.test"), "{err}");
    assert_eq!(proxy.requests(), proxied);
}

/// A server whose `/v1/info` says protocol version 2 (a plugin changes what
/// the real server reports) is refused, naming the server and both versions.
#[test]
fn a_server_of_another_protocol_version_is_refused() {
    let dir = temp_dir("version");
    std::fs::write(
        dir.path().join("protocol_two.py"),
        "import env_server.app\nenv_server.app.PROTOCOL_VERSION = \"2\"\n",
    )
    .unwrap();
    let sources = Path::new(env!("CARGO_MANIFEST_DIR")).join("../env-server");
    let mut path = std::ffi::OsString::from(dir.path());
    path.push(":");
    path.push(&sources);
    if let Some(old) = std::env::var_os("PYTHONPATH") {
        path.push(":");
        path.push(old);
    }
    let server = quiet()
        .env("PYTHONPATH", path)
        .env("ENV_SERVER_PLUGINS", "protocol_two")
        .start()
        .unwrap();
    let url = server.url();
    let err = run_err(&mut train(&dir.path().join("run"), url));
    assert!(
        err.contains(&format!(
            "the server at {url} speaks protocol version 2, this agent {}",
            protocol::PROTOCOL_VERSION
        )),
        "{err}"
    );
}

/// The Rust server declaring `max_num_envs: 1`: the agent plays its K = 4
/// actors and its evaluation in single instances (a vector instance of 4
/// would be refused), and the run completes.
#[test]
fn a_server_of_max_num_envs_1_gets_single_instances() {
    let server = e2e::rust_server()
        .arg("--max-num-envs")
        .arg("1")
        .start()
        .unwrap();
    let dir = temp_dir("single");
    let run = dir.path().join("run");
    let out = run_ok(train(&run, server.url()).args(sets(&["actors=4", "eval_episodes=3"])));
    let lines = metrics(&run);
    let evals = of_kind(&lines, "eval");
    assert!(
        !evals.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(evals
        .iter()
        .all(|e| e["mean_return"].as_f64().unwrap() > 0.0));
}
